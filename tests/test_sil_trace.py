"""Bus traces: a SIL run writes every frame with python-can's writers, and python-can's reader
(as any CAN tool would) finds exactly the frames the report counts."""

from __future__ import annotations

import os
import shutil
import uuid
from collections import Counter
from pathlib import Path

import can
import pytest

import csched as c
from csched.firmware_sim import FirmwareConfig, SilOptions, run_sil
from csched.runtime.can import (
    EPISODE_ID,
    INDEX_ID,
    STATE_ID,
    STATUS_ID,
    make_config,
    partial_path,
)

STEPS = 40


def _frames(path: Path) -> tuple[Counter[int], Counter[tuple[int, bool]]]:
    msgs = list(can.LogReader(path))
    assert all(not m.is_extended_id and not m.is_fd for m in msgs)
    return Counter(m.arbitration_id for m in msgs), Counter(
        (m.arbitration_id, m.is_rx) for m in msgs
    )


def _check_against_report(path: Path, d: dict, rx_flags: bool) -> None:
    ids, directions = _frames(path)
    statuses = sum(e["length"] for e in d["per_episode"])
    assert ids == {STATE_ID: d["frames"]["sent"], INDEX_ID: d["scheduler"]["answered"],
                   STATUS_ID: statuses, EPISODE_ID: len(d["per_episode"])}  # fmt: skip
    if rx_flags:  # the plant sends STATE, STATUS and EPISODE and receives INDEX
        assert directions[(STATE_ID, False)] == d["frames"]["sent"]
        assert directions[(EPISODE_ID, False)] == len(d["per_episode"])
        assert directions[(INDEX_ID, True)] == d["scheduler"]["answered"]
    assert not partial_path(path).exists()


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".trc"])
def test_a_virtual_run_writes_a_trace_standard_tools_read(policy_file, tmp_path, suffix):
    trace = tmp_path / f"bus{suffix}"
    opts = SilOptions(
        make_config("virtual", f"test-{uuid.uuid4().hex}"),
        firmware=FirmwareConfig(steps=STEPS),
        faults="drop:p=0.2",
        trace=trace,
    )
    report = run_sil(policy_file, c.benchmark_ics(3)[1:3], opts)
    d = report.to_dict()
    assert report.error is None and d["trace"] == str(trace)
    assert d["frames"]["sent"] == 2 * STEPS and d["fault_counts"]["drop"] > 0
    # the trace is the wire: it holds every INDEX the scheduler sent, dropped ones included
    assert d["frames"]["received"] == d["scheduler"]["answered"] - d["fault_counts"]["drop"]
    _check_against_report(trace, d, rx_flags=suffix in (".blf", ".asc"))


@pytest.mark.skipif(
    not (hasattr(os, "geteuid") and os.geteuid() == 0 and shutil.which("ip")),
    reason="needs root and iproute2 for a loopback-only network namespace (apt install iproute2)",
)
def test_the_plant_process_writes_the_trace_across_processes(policy_file, tmp_path):
    trace = tmp_path / "bus.blf"
    opts = SilOptions(
        make_config("udp_multicast"),
        netns=True,
        firmware=FirmwareConfig(steps=STEPS),
        trace=trace,
    )
    report = run_sil(policy_file, c.benchmark_ics(2), opts)
    assert report.error is None, report.error
    _check_against_report(trace, report.to_dict(), rx_flags=True)
