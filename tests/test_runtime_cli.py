"""csched-run: a short real run writes the stats JSON; bad input is one line and exit 2."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import select
import signal
import struct
import subprocess
import sys
import termios
import time

import pytest

from csched.runtime.cli import main


def test_short_torch_run_prints_tables_and_writes_json(policy_file, tmp_path, capsys):
    out, ticks = tmp_path / "run.json", tmp_path / "ticks.csv"
    args = ["--duration", "0.3", "--json", str(out), "--ticks", str(ticks)]
    assert main([str(policy_file), "--backend", "torch", *args]) == 0
    text = capsys.readouterr().out
    assert "deadline stats  backend=torch" in text and "control" in text and "realtime" in text
    d = json.loads(out.read_text())
    assert d["ticks"] + d["skipped"] == 30 and d["period_ms"] == 10.0 and d["backend"] == "torch"
    assert {"p50", "p99", "max"} <= set(d["compute_us"]) and d["compute_us"]["p50"] > 0
    assert d["control"]["partial_episode_steps"] == 30 and d["control"]["episodes"] == 0
    rows = ticks.read_text().splitlines()[1:]
    assert len(rows) == d["ticks"]
    assert all(int(r.split(",")[1]) == int(r.split(",")[0]) * 10_000_000 for r in rows)


def test_inject_report_names_the_fallback_ticks(policy_file, tmp_path):
    out = tmp_path / "inject.json"
    args = [str(policy_file), "--backend", "torch", "--duration", "0.5", "--json", str(out)]
    assert main([*args, "--inject-delay-ms", "15", "--inject-every", "20"]) == 0
    d = json.loads(out.read_text())
    assert d["inject"]["ticks"] == 2
    # a 15 ms stall in a 10 ms period: the next tick starts >= 5 ms late, unless a loaded
    # machine overslept the stall past the next release, which is then skipped (both: null)
    nxt = d["inject"]["next_tick_lateness_us"]["p50"]
    assert (nxt is None and d["skipped"] >= 2) or nxt > 4_000
    assert {19, 39} <= set(d["fallback_ticks"])  # the stalls always miss; load may add others


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--inject-every", "5"], "go together"),
        (["--duration", "0"], "argument --duration: must be a finite number > 0"),
        (["--budget-ms", "-1"], "argument --budget-ms"),
        (["--inject-every", "0", "--inject-delay-ms", "5"], "argument --inject-every"),
        (["--max-misses", "0"], "argument --max-misses"),
        (["--rt-priority", "0"], "argument --rt-priority"),
        (["--cpu", "-1"], "argument --cpu"),
        (["--backend", "tpu"], "argument --backend: invalid choice"),
        (["--fallback", "PID"], "fallback must be"),
        (["--period-ms", "10", "--budget-ms", "20"], "budget must be"),
    ],
)
def test_bad_flags_are_one_line_errors(policy_file, capsys, extra, message):
    assert main([str(policy_file), "--backend", "torch", *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("csched-run: error:")


@pytest.mark.parametrize(
    ("flag", "make", "words"),
    [
        ("--json", lambda d: d, "is a directory"),
        ("--json", lambda d: d / "afile" / "run.json", "is not a directory"),
        ("--ticks", lambda d: d, "is a directory"),
        ("--work-dir", lambda d: d / "afile", "not a directory"),
    ],
)
def test_output_paths_are_checked_before_any_work(policy_file, tmp_path, capsys, flag, make, words):
    (tmp_path / "afile").write_text("")
    argv = [str(policy_file), "--backend", "torch", "--duration", "30", flag, str(make(tmp_path))]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"csched-run: error: {flag}") and words in err and err.count("\n") == 1


def test_json_dash_writes_the_stats_to_stdout(policy_file, capsys):
    assert main([str(policy_file), "--backend", "torch", "--duration", "0.1", "--json", "-"]) == 0
    captured = capsys.readouterr()
    d = json.loads(captured.out)
    assert d["ticks"] + d["skipped"] == 10 and "deadline stats" in captured.err


def test_missing_foreign_and_force_policies_are_refused(tmp_path, force_policy_file, capsys):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a policy")
    for path, message in (
        (tmp_path / "none.pt", "no such file"),
        (junk, "junk.pt: "),
        (force_policy_file, "index schedulers"),
    ):
        assert main([str(path), "--backend", "torch", "--duration", "0.1"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("csched-run: error:") and message in err


RUN = "from csched.runtime.cli import main; raise SystemExit(main())"


def _read_terminal(fd: int, timeout_s: float) -> bytes:
    """What the child wrote to its terminal within `timeout_s` (b"" once it has closed it)."""
    ready, _, _ = select.select([fd], [], [], timeout_s)
    if not ready:
        return b""
    try:
        return os.read(fd, 65536)
    except OSError:  # EIO: the child closed its end
        return b""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_a_killed_run_leaves_no_temp_dir(policy_file, tmp_path, sig):
    """The backend's build is removed once loaded, so nothing is on disk while the loop runs:
    SIGTERM ends the run through its one shutdown path (exit 143), and even SIGKILL leaves
    nothing in the temp directory. Standard error is a terminal, so the progress bar shows
    when the loop runs."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    argv = [str(policy_file), "--backend", "onnx", "--duration", "120"]
    terminal, child_end = pty.openpty()
    fcntl.ioctl(child_end, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # 120 columns
    proc = subprocess.Popen(
        [sys.executable, "-c", RUN, *argv],
        env={**os.environ, "TMPDIR": str(tmp)},
        stdout=subprocess.DEVNULL,
        stderr=child_end,
    )
    os.close(child_end)
    seen = b""
    try:
        deadline = time.monotonic() + 180
        while b"csched-run onnx" not in seen:  # the progress bar: the loop runs
            assert proc.poll() is None, seen.decode(errors="replace")
            assert time.monotonic() < deadline, "the loop never started"
            seen += _read_terminal(terminal, 0.2)
        proc.send_signal(sig)
        assert proc.wait(timeout=60) == (143 if sig == signal.SIGTERM else -signal.SIGKILL)
        while chunk := _read_terminal(terminal, 1.0):
            seen += chunk
    finally:
        proc.kill()
        os.close(terminal)
    left = {p.name for p in tmp.iterdir()} - {".ses"}  # .ses: written by `import onnxruntime`
    assert left == set()
    if sig == signal.SIGTERM:
        last = seen.decode(errors="replace").replace("\r", "\n").split("\n")
        assert [line for line in last if line.strip()][-1].strip() == (
            "csched-run: terminated by SIGTERM"
        )
