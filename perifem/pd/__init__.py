"""Bond-based (PMB) and state-based (LPS) peridynamics on distributed node clouds: bonds, PETSc bond operator, explicit stepping."""
from perifem.pd.bonds import Bonds, find_bonds, polygon_segment_filter
from perifem.pd.history import EnergyHistory
from perifem.pd.integrator import (BlowUpError, State, VelocityVerlet, sharp_time_step,
                                   silling_askari_time_step)
from perifem.pd.lps import LPS, StateOperator
from perifem.pd.material import PMB
from perifem.pd.operator import BondOperator

__all__ = ["Bonds", "BlowUpError", "BondOperator", "EnergyHistory", "LPS", "PMB", "State",
           "StateOperator", "VelocityVerlet",
           "find_bonds", "polygon_segment_filter", "sharp_time_step", "silling_askari_time_step"]
