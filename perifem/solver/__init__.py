"""Coupled PeriDEM runs: scene -> grains (:mod:`.build`) -> models -> time stepping -> output."""
