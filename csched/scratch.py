"""Temporary directories named for the process that made them, so a killed process's are found.

`scratch_dir(prefix)` makes `<prefix><pid>.<start>-<random>` (the pid and the kernel's start time
of the process, in base 36: together they name one process, a reused pid does not match) and removes it
however the block ends. A SIGKILL, or Ray killing a trial's worker, runs no `finally`;
`remove_orphans(prefix)` removes the directories of that prefix, of this user, whose process is
gone. Commands call it when they start (and `--cleanup` where a command has one).
"""

from __future__ import annotations

import os
import re
import shutil
import stat
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .shutdown import deferred_signals


def start_time(pid: int) -> int | None:
    """The kernel's start time of process `pid` (clock ticks since boot), None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()
    return int(fields[19])  # field 22 of stat(5); fields[0] is field 3


def alive(pid: int, started: int | None) -> bool:
    """True when process `pid` runs and is the one that started at `started`."""
    now = start_time(pid)
    return now is not None and (started is None or now == started)


def _base36(n: int) -> str:
    digits = "0123456789abcdefghijklmnopqrstuvwxyz"
    out = ""
    while True:
        n, r = divmod(n, 36)
        out = digits[r] + out
        if not n:
            return out


def _owner_tag() -> str:
    """`<pid>.<start>-` in base 36: short, as Ray's socket paths inside must stay < 108 bytes."""
    pid = os.getpid()
    return f"{_base36(pid)}.{_base36(start_time(pid) or 0)}-"


def make_scratch_dir(prefix: str, directory: str | Path | None = None) -> Path:
    """A new private (0700) directory `<prefix><pid>.<start>-...` in `directory` (default: the
    system's temp dir); the caller removes it (`scratch_dir` does so itself)."""
    return Path(tempfile.mkdtemp(prefix=prefix + _owner_tag(), dir=directory))


@contextmanager
def scratch_dir(prefix: str, directory: str | Path | None = None) -> Iterator[Path]:
    """`make_scratch_dir`, removed when the block ends."""
    path: Path | None = None
    try:
        with deferred_signals():  # a signal before `path` is set would leave it behind
            path = make_scratch_dir(prefix, directory)
        yield path
    finally:
        if path is not None:
            shutil.rmtree(path, ignore_errors=True)


def scratch_dirs(prefix: str, directory: Path) -> Iterator[tuple[Path, int, int]]:
    """The scratch directories of `prefix` in `directory` that are this user's, with the pid
    and start time that made each."""
    pattern = re.compile(re.escape(prefix) + r"([0-9a-z]+)\.([0-9a-z]+)-")
    uid = os.geteuid()
    try:
        names = sorted(os.listdir(directory))
    except OSError:
        return
    for name in names:
        match = pattern.match(name)
        if match is None:
            continue
        path = directory / name
        try:
            st = path.lstat()
        except OSError:
            continue
        if stat.S_ISDIR(st.st_mode) and st.st_uid == uid:
            yield path, int(match[1], 36), int(match[2], 36)


def remove_orphans(
    prefix: str, directory: str | Path | None = None, wait_s: float = 0.0
) -> list[Path]:
    """Remove the scratch directories of `prefix` in `directory` (default: the temp dir) whose
    process is gone; returns them. `wait_s` gives processes just killed that long to die."""
    where = Path(directory) if directory is not None else Path(tempfile.gettempdir())
    deadline = time.monotonic() + wait_s
    removed: list[Path] = []
    while True:
        living = 0
        for path, pid, started in scratch_dirs(prefix, where):
            if alive(pid, started or None):  # in use (this process's own never counts as waiting)
                living += pid != os.getpid()
                continue
            shutil.rmtree(path, ignore_errors=True)
            removed.append(path)
        if not living or time.monotonic() >= deadline:
            return removed
        time.sleep(0.1)
