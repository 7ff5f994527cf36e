"""Mock machines that speak the real protocols, with fault injection."""

from .faults import NO_FAULTS, GrblFaults
from .grbl_sim import DEFAULT_SETTINGS, GrblSimulator

__all__ = ["DEFAULT_SETTINGS", "NO_FAULTS", "GrblFaults", "GrblSimulator"]
