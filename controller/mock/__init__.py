"""Mock machines that speak the real protocols, with fault injection."""

from .embroidery_machine import MockEmbroideryMachine
from .faults import NO_FAULTS, GrblFaults
from .grbl_sim import DEFAULT_SETTINGS, GrblSimulator
from .volume import FaultyFs, VolumeFaults

__all__ = [
    "DEFAULT_SETTINGS",
    "NO_FAULTS",
    "FaultyFs",
    "GrblFaults",
    "GrblSimulator",
    "MockEmbroideryMachine",
    "VolumeFaults",
]
