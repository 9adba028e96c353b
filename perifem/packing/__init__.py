"""Seeded random initial placements of grains (:mod:`.random_2d`)."""
