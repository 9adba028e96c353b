"""Bond-based peridynamics (PMB) on distributed node clouds: bonds, PETSc bond operator, explicit stepping."""
from perifem.pd.bonds import Bonds, find_bonds, polygon_segment_filter
from perifem.pd.history import EnergyHistory
from perifem.pd.integrator import (BlowUpError, State, VelocityVerlet, sharp_time_step,
                                   silling_askari_time_step)
from perifem.pd.material import PMB
from perifem.pd.operator import BondOperator

__all__ = ["Bonds", "BlowUpError", "BondOperator", "EnergyHistory", "PMB", "State", "VelocityVerlet",
           "find_bonds", "polygon_segment_filter", "sharp_time_step", "silling_askari_time_step"]
