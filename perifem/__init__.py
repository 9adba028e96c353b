"""perifem: granular entanglement metrics and PeriDEM bulk simulation on DOLFINx/PETSc."""
__version__ = "0.1.0"
