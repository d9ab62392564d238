"""The two SIL nodes as separate processes (socketcan, udp_multicast in a namespace, slcan).

Each node is `python -m csched.firmware_sim.node`, started in its own session and recorded in
the run's state file at once; it dies with the harness (PR_SET_PDEATHSIG). Every wait is
bounded, and the nodes are stopped by pid, the plant first, then the scheduler (one SIGTERM,
its stats, its own exit; SIGKILL only if it hangs), so a dead or stuck node ends the run with
an error instead of a hang. Stopping runs with termination signals held back, so a SIGTERM
during clean-up cannot cut it short.
"""

from __future__ import annotations

import json
import os
import queue
import shutil
import subprocess
import sys
import tempfile
import threading
from collections.abc import Generator
from contextlib import ExitStack
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from csched.errors import OperationError
from csched.shutdown import deferred_signals

from .child import ChildProcess
from .netns import loopback_namespace, namespace_name
from .node import NodeConfig
from .records import EpisodeRecord
from .report import SilReport
from .runstate import TEMP_PREFIX, RunState

STOP_TIMEOUT_S = 5.0
"""How long a node gets to report (its stats, its exit status) once asked to stop."""
EXIT_TIMEOUT_S = 30.0
"""How long a stopping node gets to exit on its own before SIGKILL (a loaded machine is slow)."""
Episode = tuple[EpisodeRecord, dict[str, int]]
"""A finished episode and the fault counts so far, as the plant node reports them."""


class NodeProcess(ChildProcess):
    """One node program: its JSON-line events on a queue, stderr in a file, stopped by pid."""

    def __init__(self, argv: list[str], name: str, stderr: Path) -> None:
        self.name = name
        self.stderr = stderr
        self.events: queue.Queue[dict[str, Any] | None] = queue.Queue()
        fd = os.open(stderr, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o600)
        try:
            self.proc = subprocess.Popen(
                argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=fd, text=True,
                start_new_session=True,
            )  # fmt: skip
        finally:
            os.close(fd)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(event, dict):
                self.events.put(event)
        self.events.put(None)

    def _tail(self) -> str:
        try:
            text = self.stderr.read_text(errors="replace")
        except OSError:
            return ""
        lines = [ln for ln in text.strip().splitlines() if ln.strip()]
        return lines[-1] if lines else ""

    def next_event(self, timeout_s: float) -> dict[str, Any]:
        """The next event; OperationError when the node exits, reports an error or times out."""
        try:
            event = self.events.get(timeout=timeout_s)
        except queue.Empty:
            raise OperationError(f"{self.name} node sent nothing for {timeout_s:.0f} s") from None
        if event is None:
            code = self.wait(STOP_TIMEOUT_S)
            tail = self._tail()
            raise OperationError(
                f"{self.name} node exited with status {code}" + (f": {tail}" if tail else "")
            )
        if event.get("event") == "error":
            raise OperationError(f"{self.name} node: {event.get('message')}")
        return event

    def tell(self, message: dict[str, Any]) -> None:
        """Send the node one JSON line on its stdin (a node that is gone cannot read it)."""
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write(json.dumps(message) + "\n")
            self.proc.stdin.flush()
        except OSError:
            pass  # its exit is what next_event reports

    def stop(self, grace_s: float = 0.0) -> int | None:
        """Wait `grace_s` for the node to exit on its own, then SIGTERM (unless sent already),
        wait, SIGKILL if needed; returns the exit status."""
        code = self.wait(grace_s) if grace_s > 0 else self.proc.poll()
        return code if code is not None else self.end(EXIT_TIMEOUT_S)


def _stop_scheduler(sched: NodeProcess, report: SilReport) -> None:
    """One SIGTERM, then its stats, then its own exit (no second signal: one arriving while the
    interpreter shuts down would kill it mid-exit)."""
    if sched.proc.poll() is None:
        sched.terminate()
        try:
            while (event := sched.next_event(EXIT_TIMEOUT_S)).get("event") != "stats":
                pass
            report.scheduler = event["stats"]
        except OperationError:
            pass
    report.scheduler_exit = sched.stop()


def run_processes(
    report: SilReport,
    config: NodeConfig,
    ics: np.ndarray,
    timeout_s: float,
    run: RunState,
) -> Generator[Episode, None, None]:
    """Start both nodes (in a fresh loopback-only namespace with `netns`), yield each episode
    the plant reports, and stop and remove everything on the way out."""
    opts = report.options
    stack = ExitStack()
    sched: NodeProcess | None = None
    plant: NodeProcess | None = None
    done = False
    try:
        work = Path(tempfile.mkdtemp(prefix=TEMP_PREFIX))
        stack.callback(shutil.rmtree, work, ignore_errors=True)
        run.temp_dir = str(work)
        run.save()
        prefix: list[str] = []
        if opts.netns:
            run.namespace = namespace_name()
            run.save()
            prefix = stack.enter_context(loopback_namespace(run.namespace))
        else:
            opts.bus.check()
        np.save(work / "ics.npy", ics)
        config = replace(config, ics_path=str(work / "ics.npy"), parent_pid=os.getpid())
        cmd = [*prefix, sys.executable, "-m", "csched.firmware_sim.node"]
        (work / "node.json").write_text(config.to_json())
        sched = NodeProcess(
            [*cmd, "scheduler", str(work / "node.json")], "scheduler", work / "scheduler.err"
        )
        run.add_node(sched.proc.pid)
        plant = NodeProcess([*cmd, "plant", str(work / "node.json")], "plant", work / "plant.err")
        run.add_node(plant.proc.pid)
        # both start up side by side; the plant begins once the scheduler listens
        ready = sched.next_event(opts.start_timeout_s)
        plant.next_event(opts.start_timeout_s)
        plant.tell({"event": "start", "scheduler_pid": ready.get("pid")})
        while True:
            first = report.finished == 0
            event = plant.next_event(timeout_s + opts.start_timeout_s * first)
            if event.get("event") == "done":
                report.fault_counts = event.get("faults", {})
                done = True
                break
            if event.get("event") == "episode":
                yield EpisodeRecord.from_dict(event["record"]), event.get("faults", {})
    finally:
        with deferred_signals():  # the whole clean-up runs, whatever arrives meanwhile
            if plant is not None:
                plant.stop(grace_s=EXIT_TIMEOUT_S if done else 0.0)
            if sched is not None:
                _stop_scheduler(sched, report)
            stack.close()
