"""csched firmware_sim: software-in-the-loop over CAN. The plant node (1 kHz plant, 100 Hz
firmware with hold / safe fallback and frame checks), fault injection, the loopback-only network
namespace, and the `csched-sil` harness that runs both nodes and compares with `c.rollout`.

    report = run_sil("models/cem.pt", c.benchmark_ics()[:50],
                     SilOptions(make_config("udp_multicast"), netns=True))
    print(report.to_dict()["agreement_with_sim"])
"""

from .compare import EpisodeComparison, agreement_summary, compare_episode, quantisation_cost
from .faults import KINDS as FAULT_KINDS
from .faults import FaultInjector, FaultSpec, parse_faults
from .harness import SilOptions, SilReport, run_sil
from .netns import loopback_namespace
from .node import NodeConfig, run_plant, scheduler_node
from .plant_node import EpisodeRecord, FirmwareConfig, PlantNode

__all__ = [
    "FAULT_KINDS",
    "EpisodeComparison",
    "EpisodeRecord",
    "FaultInjector",
    "FaultSpec",
    "FirmwareConfig",
    "NodeConfig",
    "PlantNode",
    "SilOptions",
    "SilReport",
    "agreement_summary",
    "compare_episode",
    "loopback_namespace",
    "parse_faults",
    "quantisation_cost",
    "run_plant",
    "run_sil",
    "scheduler_node",
]
