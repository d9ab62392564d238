"""Static interface of csched.firmware_sim (firmware_sim/__init__.py loads these names lazily)."""

from .compare import (
    Agreement,
    EpisodeComparison,
    SimEpisode,
    compare_episode,
    quantisation_cost,
    reference_episodes,
)
from .config import MODES, FirmwareConfig, SilOptions
from .faults import KINDS as FAULT_KINDS
from .faults import FaultInjector, FaultSpec, parse_faults
from .firmware import PlantNode
from .harness import run_sil
from .link import FirmwareLink
from .netns import loopback_namespace
from .node import NodeConfig, run_plant, scheduler_node
from .records import REJECT_KINDS, EpisodeRecord
from .report import SilReport
from .runstate import RunState, reap_dead_runs

__all__ = [
    "FAULT_KINDS",
    "MODES",
    "REJECT_KINDS",
    "Agreement",
    "EpisodeComparison",
    "EpisodeRecord",
    "FaultInjector",
    "FaultSpec",
    "FirmwareConfig",
    "FirmwareLink",
    "NodeConfig",
    "PlantNode",
    "RunState",
    "SilOptions",
    "SilReport",
    "SimEpisode",
    "compare_episode",
    "loopback_namespace",
    "parse_faults",
    "quantisation_cost",
    "reap_dead_runs",
    "reference_episodes",
    "run_plant",
    "run_sil",
    "scheduler_node",
]
