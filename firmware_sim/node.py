"""The two SIL node programs, `python -m csched.firmware_sim.node {plant|scheduler} CONFIG.json`.

The harness writes CONFIG.json, starts each node as its own process and reads JSON lines from
its stdout: the scheduler prints {"event": "ready"} once its bus is open and {"event": "stats"}
when stopped with SIGTERM; the plant prints {"event": "episode"} as each episode finishes and
{"event": "done"} at the end. An expected error is {"event": "error"} and exit status 2.
The same builders run both nodes in one process for the `virtual` bus.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import csched as c
from csched.errors import CschedError, InputError
from csched.frames import INDEX_ID, STATE_ID
from csched.params import params_from_dict, params_to_dict
from csched.runtime import RealtimeOptions, make_backend, realtime_session
from csched.runtime.bus import BusConfig, open_bus
from csched.runtime.can_node import SchedulerNode

from .faults import FaultInjector, parse_faults
from .plant_node import EpisodeRecord, FirmwareConfig, PlantNode


@dataclass
class NodeConfig:
    """Everything both node programs need, as one JSON document."""

    bus: BusConfig
    policy: str
    backend: str = "torch"
    backend_options: dict[str, Any] = field(default_factory=dict)
    firmware: FirmwareConfig = field(default_factory=FirmwareConfig)
    plant: dict[str, Any] = field(default_factory=lambda: params_to_dict(c.DEFAULT_PLANT))
    gains: dict[str, Any] = field(default_factory=lambda: params_to_dict(c.DEFAULT_GAINS))
    ics: list[list[float]] = field(default_factory=list)
    faults: str = ""
    seed: int = 0
    scheduler_pid: int | None = None

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: str) -> NodeConfig:
        d = json.loads(text)
        d["bus"] = BusConfig(**d["bus"])
        d["firmware"] = FirmwareConfig(**d["firmware"])
        return cls(**d)


def scheduler_node(config: NodeConfig) -> SchedulerNode:
    """The scheduler node on its bus with the configured backend (loads the policy file)."""
    backend = make_backend(config.backend, config.policy, **config.backend_options)
    return SchedulerNode(open_bus(config.bus, (STATE_ID,)), backend)


def run_plant(
    config: NodeConfig, kill: Callable[[], None] | None = None
) -> Iterator[tuple[EpisodeRecord, dict[str, int]]]:
    """Run every IC on the plant node; yields each episode record with the fault counts so far."""
    injector = FaultInjector(parse_faults(config.faults), config.seed, kill)
    bus = open_bus(config.bus, (INDEX_ID,))
    try:
        node = PlantNode(
            bus,
            config.firmware,
            params_from_dict(c.PlantParams, config.plant),
            params_from_dict(c.ControllerGains, config.gains),
            injector,
        )
        for i, ic in enumerate(config.ics):
            yield node.run_episode(i, np.asarray(ic)), dict(injector.counts)
    finally:
        bus.shutdown()


def _emit(event: str, **data: Any) -> None:
    print(json.dumps({"event": event, **data}), flush=True)


def _kill_pid(pid: int | None) -> Callable[[], None]:
    def kill() -> None:
        if pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)

    return kill


def _serve_scheduler(config: NodeConfig) -> None:
    node = scheduler_node(config)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    realtime = config.firmware.mode == "realtime"
    options = RealtimeOptions(rt_priority=config.firmware.rt_priority, gc_freeze=realtime)
    try:
        with realtime_session(options) as report:
            _emit("ready", pid=os.getpid())
            stats = node.serve(stop)
    finally:
        node.bus.shutdown()
    _emit("stats", stats=stats.to_dict() | {"realtime": report})


def _serve_plant(config: NodeConfig) -> None:
    faults: dict[str, int] = {}
    for record, faults in run_plant(config, _kill_pid(config.scheduler_pid)):
        _emit("episode", record=record.to_dict(), faults=faults)
    _emit("done", faults=faults)


def main(argv: list[str] | None = None) -> int:
    """Entry point of a node process; see the module docstring."""
    args = sys.argv[1:] if argv is None else argv
    try:
        if len(args) != 2 or args[0] not in ("plant", "scheduler"):
            raise InputError("usage: python -m csched.firmware_sim.node {plant|scheduler} CONFIG")
        config = NodeConfig.from_json(Path(args[1]).read_text())
        (_serve_plant if args[0] == "plant" else _serve_scheduler)(config)
    except (CschedError, OSError, ValueError, TypeError, KeyError) as exc:
        _emit("error", message=str(exc))
        return 2
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
