"""`csched-node BUNDLE` and `csched-node --plant BUNDLE` as two processes on udp_multicast in a
loopback-only network namespace made for the test; shared by the node and the install tests."""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from csched.firmware_sim.netns import loopback_namespace

READY_TIMEOUT_S = 240.0


def _lines(stream: Any, into: queue.Queue) -> None:
    for line in stream:
        into.put(line)
    into.put(None)


def run_pair(
    node: Sequence[str], bundle: Path, plant_args: Sequence[str], env: dict[str, str] | None = None
) -> tuple[dict[str, Any], dict[str, Any], list[str]]:
    """(plant JSON, scheduler statistics JSON, scheduler stderr lines): the scheduler node is
    started, awaited until ready, the plant runs to its end, then SIGTERM stops the scheduler."""
    bus = ["--interface", "udp_multicast"]
    with loopback_namespace() as inside:
        sched = subprocess.Popen(
            [*inside, *node, str(bundle), *bus, "--status-every", "0.5"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        try:
            lines: queue.Queue = queue.Queue()
            reader = threading.Thread(target=_lines, args=(sched.stderr, lines), daemon=True)
            reader.start()
            seen: list[str] = []
            while not any("ready" in line for line in seen):
                line = lines.get(timeout=READY_TIMEOUT_S)
                assert line is not None, "the scheduler node ended before it was ready: " + "".join(
                    seen
                )
                seen.append(line)
            plant = subprocess.run(
                [*inside, *node, "--plant", str(bundle), *bus, *plant_args],
                capture_output=True,
                text=True,
                timeout=600,
                env=env,
            )
            assert plant.returncode == 0, plant.stderr
            sched.send_signal(signal.SIGTERM)
            out = sched.stdout.read() if sched.stdout else ""
            assert sched.wait(timeout=60) == 0
            reader.join(timeout=10)
            while (line := lines.get_nowait() if not lines.empty() else None) is not None:
                seen.append(line)
        finally:
            if sched.poll() is None:
                sched.kill()
                sched.wait()
    return json.loads(plant.stdout), json.loads(out), seen
