"""Embroidery machines: FAT-safe names, verified delivery to USB volumes, the operator's session."""

from .delivery import MACHINE_FORMATS, DeliveryReceipt, deliver
from .names import check_fat_name, is_short_name, to_short_name
from .service import EmbroideryService
from .session import ColourBlock, MachineSession, Stage, blocks_from_counts, blocks_from_design

__all__ = [
    "MACHINE_FORMATS",
    "ColourBlock",
    "DeliveryReceipt",
    "EmbroideryService",
    "MachineSession",
    "Stage",
    "blocks_from_counts",
    "blocks_from_design",
    "check_fat_name",
    "deliver",
    "is_short_name",
    "to_short_name",
]
