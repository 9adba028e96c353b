"""Grain meshes: Gmsh reference grains (:mod:`.grain`), many-grain assembly (:mod:`.assembly`), DOLFINx P1 data (:mod:`.fem`), node clouds (:mod:`.nodes`)."""
