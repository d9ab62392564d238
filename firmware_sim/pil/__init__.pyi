"""Static interface of csched.firmware_sim.pil (firmware_sim/pil/__init__.py loads these names lazily)."""

from .board import BootInfo, QemuBoard, Session, booted
from .build import Firmware, build_firmware, firmware_sources, generate_codec
from .session import BACKEND, check_options, pil_bus, pil_episodes
from .target import REJECT_KINDS, scheduler_stats, target_summary

__all__ = [
    "BACKEND",
    "REJECT_KINDS",
    "BootInfo",
    "Firmware",
    "QemuBoard",
    "Session",
    "booted",
    "build_firmware",
    "check_options",
    "firmware_sources",
    "generate_codec",
    "pil_bus",
    "pil_episodes",
    "scheduler_stats",
    "target_summary",
]
