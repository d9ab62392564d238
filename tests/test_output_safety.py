"""Outputs that must not destroy anything: a device node or FIFO given as any CLI output path is
refused in one line (never replaced), and a full disk is one `csched-<verb>: error:` line naming
the path, with no partial output and no empty directory left (on a small tmpfs of the test's
own; standard output on a full-device node of the test's own)."""

from __future__ import annotations

import importlib
import json
import os
import stat
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from csched.errors import ConfigError, DiskFullError
from csched.iofiles import atomic_write_text

FULL_MAJOR, FULL_MINOR = 1, 7
"""The Linux memory device that answers every write with ENOSPC (/dev/full)."""
NULL_MAJOR, NULL_MINOR = 1, 3


def _node(path: Path, kind: str) -> Path:
    """A FIFO, or a character device like /dev/null (root only), at `path`: the test's own."""
    if kind == "fifo":
        os.mkfifo(path)
    else:
        try:
            os.mknod(path, 0o666 | stat.S_IFCHR, os.makedev(NULL_MAJOR, NULL_MINOR))
        except PermissionError:
            pytest.skip("optional: making a device node needs root (CAP_MKNOD)")
    return path


def _is_node(path: Path, kind: str) -> bool:
    mode = os.lstat(path).st_mode
    return stat.S_ISFIFO(mode) if kind == "fifo" else stat.S_ISCHR(mode)


def _one_error_line(capsys, prog: str) -> str:
    err = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    errors = [line for line in err if line.startswith(f"{prog}: error: ")]
    assert len(errors) == 1 and not any("Traceback" in line for line in err), err
    return errors[0]


# (module, prog, argv with NODE for the node's path); every flag that names an output file
CASES = [
    ("csched.evaluation.cli", "csched-eval", ["sm", "--n", "3", "--json", "NODE"]),
    ("csched.trainer.cli", "csched-train", ["cem", "--out", "NODE"]),
    ("csched.trainer.cli", "csched-train", ["cem", "--out", "DIR/p.pt", "--json", "NODE"]),
    ("csched.export.cli", "csched-export", ["POLICY", "-o", "DIR", "--json", "NODE"]),
    ("csched.runtime.cli", "csched-run", ["POLICY", "--json", "NODE"]),
    ("csched.runtime.cli", "csched-run", ["POLICY", "--ticks", "NODE"]),
    ("csched.firmware_sim.cli", "csched-sil", ["POLICY", "--n", "1", "--json", "NODE"]),
    ("csched.firmware_sim.cli", "csched-sil", ["POLICY", "--n", "1", "--trace", "NODE.log"]),
    ("csched.trainer.sweep.cli", "csched-sweep", ["SWEEP", "--out", "DIR", "--json", "NODE"]),
]


@pytest.mark.parametrize("kind", ["fifo", "device"])
@pytest.mark.parametrize(
    ("module", "prog", "argv"), CASES, ids=lambda v: " ".join(v) if isinstance(v, list) else v
)
def test_a_node_as_an_output_path_is_refused_and_left_as_it_was(
    tmp_path, capsys, policy_file, module, prog, argv, kind
):
    node_name = "node.log" if "NODE.log" in argv else "node"
    node = _node(tmp_path / node_name, kind)
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('budget = { generations = 1 }\n[grid]\nalgorithm = ["cem"]\n')
    subs = {"NODE": str(node), "NODE.log": str(node), "POLICY": str(policy_file),
            "SWEEP": str(sweep)}  # fmt: skip
    args = [subs.get(a, a.replace("DIR", str(tmp_path / "out"))) for a in argv]
    main = importlib.import_module(module).main
    assert main(args) == 2
    line = _one_error_line(capsys, prog)
    assert str(node) in line and ("FIFO" in line or "character device" in line), line
    assert _is_node(node, kind)
    assert not (tmp_path / "out").exists()  # refused before any work


DERIVED = [
    ("csched.trainer.cli", "csched-train", ["cem", "--out", "OUT/p.pt"], "p.train.csv"),
    ("csched.trainer.cli", "csched-train", ["cem", "--out", "OUT/p.pt"], "p.curve.png"),
    ("csched.evaluation.cli", "csched-eval", ["sm", "--n", "3", "--out", "OUT"], "episodes_sm.csv"),
    ("csched.evaluation.cli", "csched-eval", ["sm", "--n", "3", "--out", "OUT"], "costs.png"),
    ("csched.trainer.sweep.cli", "csched-sweep", ["SWEEP", "--out", "OUT"], "results.json"),
]


@pytest.mark.parametrize(("module", "prog", "argv", "name"), DERIVED, ids=lambda v: str(v))
def test_a_fifo_where_a_derived_output_lands_is_refused_before_work(
    tmp_path, capsys, module, prog, argv, name
):
    """Files a command names itself (the training log, the eval CSVs and plots, the sweep's
    results) are checked with the flag's path, not only when written at the end."""
    out = tmp_path / "out"
    out.mkdir()
    fifo = _node(out / name, "fifo")
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('budget = { generations = 1 }\n[grid]\nalgorithm = ["cem"]\n')
    args = [a.replace("OUT", str(out)).replace("SWEEP", str(sweep)) for a in argv]
    assert importlib.import_module(module).main(args) == 2
    assert f"{fifo}: is a FIFO" in _one_error_line(capsys, prog)
    assert sorted(p.name for p in out.iterdir()) == [name] and _is_node(fifo, "fifo")


def test_export_refuses_a_fifo_where_a_file_would_land(tmp_path, capsys, policy_file):
    from csched.export.cli import main

    out = tmp_path / "out"
    out.mkdir()
    os.mkfifo(out / "csched_policy.h")
    assert main([str(policy_file), "--to", "c", "-o", str(out), "--no-verify"]) == 2
    assert "csched_policy.h: is a FIFO" in _one_error_line(capsys, "csched-export")
    assert _is_node(out / "csched_policy.h", "fifo")


def test_atomic_writes_never_replace_a_node(tmp_path):
    fifo = _node(tmp_path / "fifo", "fifo")
    with pytest.raises(ConfigError, match="is a FIFO, not a regular file"):
        atomic_write_text(fifo, "x")
    assert _is_node(fifo, "fifo") and sorted(p.name for p in tmp_path.iterdir()) == ["fifo"]


# --- a full disk ------------------------------------------------------------------------------
TMPFS_BYTES = 64 * 1024
LEFT_BYTES = 4 * 1024
"""Room left on the test's tmpfs: less than any output of these commands needs."""


@pytest.fixture
def full_disk(tmp_path) -> Iterator[Path]:
    """A directory on a tmpfs of the test's own with only LEFT_BYTES free (unmounted after)."""
    mount = tmp_path / "full"
    mount.mkdir()
    made = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={TMPFS_BYTES},mode=0755", "tmpfs", str(mount)],
        capture_output=True,
    )
    if made.returncode != 0:
        pytest.skip("optional: mounting a small tmpfs needs root (CAP_SYS_ADMIN)")
    try:
        (mount / "filler").write_bytes(b"\0" * (TMPFS_BYTES - LEFT_BYTES))
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=True)


def _left(full: Path) -> list[str]:
    """Everything on the full disk besides the filler, hidden files and directories too."""
    return sorted(str(p.relative_to(full)) for p in full.rglob("*") if p.name != "filler")


def _says_disk_full(line: str, path: Path | str) -> None:
    assert f"{path}: the disk is full (no space left on device)" in line, line


def test_atomic_write_on_a_full_disk_names_the_file_and_leaves_nothing(full_disk):
    with pytest.raises(DiskFullError, match="the disk is full") as err:
        atomic_write_text(full_disk / "sub" / "big.txt", "x" * 100_000)
    assert err.value.path == str(full_disk / "sub" / "big.txt")
    assert _left(full_disk) == ["sub"]  # the directory the path asked for; no temp file


def test_eval_out_and_json_on_a_full_disk(full_disk, capsys):
    from csched.evaluation.cli import main

    out, doc = full_disk / "ev", full_disk / "ev.json"
    args = ["sm", "--n", "20", "--no-timing", "-q", "--out", str(out), "--json", str(doc)]
    assert main(args) == 2
    line = _one_error_line(capsys, "csched-eval")
    assert "the disk is full" in line
    assert _left(full_disk) == []  # no CSV of a run whose JSON could not be written


def test_eval_trajectories_on_a_full_disk(full_disk, capsys):
    from csched.evaluation.cli import main

    out = full_disk / "ev"
    assert (
        main(["sm", "--n", "20", "--no-timing", "-q", "--out", str(out), "--keep-trajectories"])
        == 2
    )
    _says_disk_full(_one_error_line(capsys, "csched-eval"), out / "trajectories_sm")
    assert _left(full_disk) == []


def test_export_on_a_full_disk_leaves_no_directory(full_disk, capsys, policy_file):
    from csched.export.cli import main

    out = full_disk / "exp"
    assert main([str(policy_file), "--to", "c", "-o", str(out), "--no-verify"]) == 2
    _says_disk_full(_one_error_line(capsys, "csched-export"), out)
    assert _left(full_disk) == []


def test_train_out_on_a_full_disk(full_disk, capsys):
    from csched.trainer.cli import main

    out = full_disk / "p.pt"
    args = ["cem", "--generations", "1", "--popsize", "4", "--ics", "1", "--box-ics", "0",
            "--validation-ics", "0", "--no-eval", "--no-progress", "--out", str(out)]  # fmt: skip
    assert main(args) == 2
    _says_disk_full(_one_error_line(capsys, "csched-train"), out)
    assert _left(full_disk) == []


def test_sil_trace_and_json_on_a_full_disk(full_disk, capsys, policy_file):
    from csched.firmware_sim.cli import main

    trace, doc = full_disk / "bus.log", full_disk / "sil.json"
    args = [
        str(policy_file),
        "--n",
        "1",
        "--no-progress",
        "--trace",
        str(trace),
        "--json",
        str(doc),
    ]
    assert main(args) == 2
    assert "the disk is full" in _one_error_line(capsys, "csched-sil")
    left = _left(full_disk)
    assert left in ([], ["sil.json"]), left  # no partial trace
    if left:  # the report of a run the full disk ended: it says so, and names no lost trace
        report = json.loads(doc.read_text())
        assert report["complete"] is False and "the disk is full" in report["error"]
        assert report["trace"] is None or trace.exists()


def test_stdout_on_a_full_device_is_one_line(tmp_path):
    full = tmp_path / "full"
    try:
        os.mknod(full, 0o666 | stat.S_IFCHR, os.makedev(FULL_MAJOR, FULL_MINOR))
    except PermissionError:
        pytest.skip("optional: making a device node needs root (CAP_MKNOD)")
    code = "from csched.evaluation.cli import main; raise SystemExit(main())"
    with full.open("w") as stdout:
        proc = subprocess.run(
            [sys.executable, "-c", code, "sm", "--n", "3", "--no-timing", "-q"],
            stdout=stdout,
            stderr=subprocess.PIPE,
            text=True,
            timeout=600,
        )
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2, proc.stderr
    assert err == [
        "csched-eval: error: standard output: the disk is full (no space left on device); "
        "free some space or write somewhere else"
    ]
