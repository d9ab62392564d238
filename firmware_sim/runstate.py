"""What a cross-process SIL run leaves on the machine, recorded so a dead run can be cleaned up.

Each run writes a small state file (`<state dir>/<harness pid>.json`: the harness's pid and
start time, its network namespace, node pids, temp directory and partial files) before it
creates any of them, and removes it last. A harness killed with SIGKILL cannot clean up, so
every later run (and `csched-sil --cleanup`) looks for state files whose harness is gone and
removes what they name: it kills the recorded nodes still running (matched by pid and start
time, never by name), deletes the namespace and the temp directory, then the file. The state
directory is private to the user (mode 0700, owner checked): /run/csched-sil for root, else
$XDG_RUNTIME_DIR/csched-sil, else <tmp>/csched-sil-<uid>.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import stat
import subprocess
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from csched.errors import ConfigError
from csched.iofiles import atomic_write_text
from csched.scratch import alive, start_time

NAMESPACE_PREFIX = "csched-sil-"
TEMP_PREFIX = "csched-sil-"


def state_dir() -> Path:
    """The user's private directory of run state files, created (0700) and checked."""
    uid = os.geteuid()
    if uid == 0 and Path("/run").is_dir():
        base = Path("/run/csched-sil")
    elif os.environ.get("XDG_RUNTIME_DIR"):
        base = Path(os.environ["XDG_RUNTIME_DIR"]) / "csched-sil"
    else:
        base = Path(tempfile.gettempdir()) / f"csched-sil-{uid}"
    try:
        base.mkdir(mode=0o700, exist_ok=True)
        info = base.lstat()
    except OSError as exc:
        raise ConfigError(f"SIL run state directory {base}: {exc.strerror}") from exc
    if not stat.S_ISDIR(info.st_mode) or info.st_uid != uid or info.st_mode & 0o022:
        raise ConfigError(
            f"SIL run state directory {base} is not a directory owned by you and writable by "
            "you alone; remove it and run again"
        )
    return base


@dataclass
class RunState:
    """The state file of one run (see the module docstring)."""

    pid: int
    started: int | None
    temp_dir: str | None = None
    namespace: str | None = None
    nodes: list[tuple[int, int | None]] = field(default_factory=list)
    files: list[str] = field(default_factory=list)
    path: Path | None = None

    @classmethod
    def create(cls) -> RunState:
        """The state of this process's run, written at once."""
        pid = os.getpid()
        run = cls(pid, start_time(pid), path=state_dir() / f"{pid}.json")
        run.save()
        return run

    def save(self) -> None:
        if self.path is not None:
            doc = {k: v for k, v in asdict(self).items() if k != "path"}
            atomic_write_text(self.path, json.dumps(doc) + "\n")

    def add_node(self, pid: int) -> None:
        """Record a node process (before anything else can go wrong)."""
        self.nodes.append((pid, start_time(pid)))
        self.save()

    def remove(self) -> None:
        """The run cleaned up after itself: drop its state file."""
        if self.path is not None:
            self.path.unlink(missing_ok=True)

    @classmethod
    def load(cls, path: Path) -> RunState | None:
        try:
            doc: dict[str, Any] = json.loads(path.read_text())
            run = cls(**doc, path=path)
        except (OSError, ValueError, TypeError):
            return None
        run.nodes = [(int(p), s) for p, s in run.nodes]
        return run

    def clean(self) -> list[str]:
        """Remove what this (dead) run left; returns what was removed, one phrase each."""
        done = []
        for pid, started in self.nodes:
            if alive(pid, started):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
                done.append(f"node process {pid}")
        namespace = self.namespace or ""
        if namespace.startswith(NAMESPACE_PREFIX) and delete_namespace(namespace):
            done.append(f"network namespace {namespace}")
        temp = Path(self.temp_dir) if self.temp_dir else None
        if temp is not None and temp.name.startswith(TEMP_PREFIX) and temp.is_dir():
            shutil.rmtree(temp, ignore_errors=True)
            done.append(f"temp directory {temp}")
        for name in self.files:
            file = Path(name)
            if file.name.endswith(".part") and file.exists():
                file.unlink(missing_ok=True)
                done.append(f"partial file {file}")
        self.remove()
        return done


def delete_namespace(name: str) -> bool:
    """`ip netns del name`; True when a namespace was deleted."""
    if shutil.which("ip") is None:
        return False
    proc = subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=10)
    return proc.returncode == 0


def reap_dead_runs() -> list[str]:
    """Clean up after every recorded run whose harness is gone; what was removed, per run."""
    try:
        directory = state_dir()
    except ConfigError:
        return []
    out = []
    for path in sorted(directory.glob("*.json")):
        run = RunState.load(path)
        if run is None:
            path.unlink(missing_ok=True)
            continue
        if alive(run.pid, run.started):
            continue
        removed = run.clean()
        if removed:
            out.append(f"run of pid {run.pid}: " + ", ".join(removed))
    return out
