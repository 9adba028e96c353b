"""Input and output files: Gmsh MSH 2.2 meshes (:mod:`.gmsh22`), XDMF time series (:mod:`.xdmf`)."""
