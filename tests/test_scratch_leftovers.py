"""Scratch directories of a killed process are found by the pid and start time in their name and
removed (a live process's never); a SIGKILLed export's QEMU, build and staging directories go
with `csched-export --cleanup`, or with the next export."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from waiting import wait_for

from csched.export.cortexm import RUN_SCRATCH, missing_tools
from csched.export.pipeline import STAGE_PREFIX
from csched.scratch import remove_orphans, scratch_dir, scratch_dirs

PREFIX = "csched-test-"
HOLD = """
import sys, time
from csched.scratch import scratch_dir
with scratch_dir(sys.argv[1], sys.argv[2]) as path:
    print(path, flush=True)
    time.sleep(600)
"""


def _holder(directory: Path) -> tuple[subprocess.Popen, Path]:
    """A process holding a scratch directory in `directory`, and the directory."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD, PREFIX, str(directory)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    return proc, Path(proc.stdout.readline().strip())


def test_the_directory_of_a_killed_process_goes_and_a_live_ones_stays(tmp_path):
    live, kept = _holder(tmp_path)
    dead, left = _holder(tmp_path)
    try:
        assert kept.is_dir() and left.is_dir()
        dead.kill()
        dead.wait()
        assert left.is_dir()  # SIGKILL ran no `finally`
        assert remove_orphans(PREFIX, tmp_path) == [left]
        assert kept.is_dir() and not left.exists()
        assert {pid for _, pid, _ in scratch_dirs(PREFIX, tmp_path)} == {live.pid}
    finally:
        live.kill()
        live.wait()
    assert remove_orphans(PREFIX, tmp_path) == [kept]


def test_a_reused_pid_does_not_keep_a_dead_processs_directory(tmp_path):
    with scratch_dir(PREFIX, tmp_path) as mine:
        # the same pid with another start time: a process that has ended
        tag = mine.name.removeprefix(PREFIX).split("-", 1)[0]
        pid36, _ = tag.split(".")
        stale = tmp_path / f"{PREFIX}{pid36}.1-old"
        stale.mkdir()
        assert remove_orphans(PREFIX, tmp_path) == [stale]
        assert mine.is_dir()  # this process's own, in use
    assert not mine.exists()


def test_a_link_or_another_prefix_is_never_touched(tmp_path):
    target = tmp_path / "target"
    target.mkdir()
    (tmp_path / f"{PREFIX}1.1-link").symlink_to(target, target_is_directory=True)
    (tmp_path / "csched-testx-1.1-other").mkdir()
    assert remove_orphans(PREFIX, tmp_path) == []
    assert target.is_dir() and (tmp_path / "csched-testx-1.1-other").is_dir()


@pytest.mark.needs_tool
@pytest.mark.skipif(bool(missing_tools()), reason=f"needs {', '.join(missing_tools())}")
def test_a_sigkilled_export_leaves_nothing_after_cleanup(policy_file, tmp_path):
    """SIGKILL while QEMU runs the parity states: the staging directory in -o and the QEMU work
    directory in TMPDIR stay behind; `csched-export --cleanup -o DIR` removes both."""
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp), "CSCHED_EXPORT_CACHE": str(tmp_path / "cache")}
    script = str(Path(sys.executable).with_name("csched-export"))
    proc = subprocess.Popen(
        [script, str(policy_file), "--to", "c", "-o", str(out), "--states", "20000"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        wait_for(lambda: list(tmp.glob(f"{RUN_SCRATCH}*")), 600, "the QEMU run", poll_s=0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert list(tmp.glob(f"{RUN_SCRATCH}*")) and list(out.glob(f"{STAGE_PREFIX}*"))
    time.sleep(0.1)
    done = subprocess.run(
        [script, "--cleanup", "-o", str(out)], env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("removed ") >= 2, done.stdout
    assert not list(tmp.glob("csched-*")) and not list(out.glob(f"{STAGE_PREFIX}*"))
    again = subprocess.run(
        [script, "--cleanup", "-o", str(out)], env=env, capture_output=True, text=True, timeout=300
    )
    assert again.stdout.strip() == "nothing to clean up: no killed export left anything behind"
