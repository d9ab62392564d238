"""The compile cache: host libraries built from generated headers, reused only when provably ours.

A library runs code in this process when loaded, so an entry is used only if

- its directory and every directory above it can be written by nobody but you (or root; a
  world-writable directory above it needs the sticky bit, like /tmp), and the cache directory
  itself belongs to you: it is made with mode 0700 and refused when group or others may write;
- the library and its record (`<name>.json` beside it) are regular files of yours that nobody
  else may write;
- the record names the same key (a hash of the C source, the compiler and its flags) and the
  same C source hash, and the library's own sha256 matches the one recorded when it was built.

Anything else is a miss: the entry is rebuilt over. The cache is bounded in bytes; the entries
used least recently go first. Location: `$CSCHED_EXPORT_CACHE`, else `$XDG_CACHE_HOME/csched/export`,
else `~/.cache/csched/export`.
"""

from __future__ import annotations

import json
import os
import shutil
import stat
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from csched.errors import ConfigError, OperationError
from csched.iofiles import sha256_file
from csched.shutdown import deferred_signals

CACHE_ENV = "CSCHED_EXPORT_CACHE"
"""Environment variable overriding where compiled libraries are cached."""
MAX_CACHE_BYTES = 32 * 2**20
"""The default cache holds at most this many bytes of libraries and records."""
STALE_BUILD_S = 3600.0
"""A build directory this old was left by a killed process and is removed."""
_BUILD_PREFIX = ".build-"
_FIX = "set CSCHED_EXPORT_CACHE to a directory only you can write, or pass --no-cache"


def default_cache_dir() -> Path:
    """`$CSCHED_EXPORT_CACHE` (absolute, else ConfigError), else `$XDG_CACHE_HOME/csched/export`,
    else `~/.cache/csched/export`."""
    override = os.environ.get(CACHE_ENV)
    if override:
        if not os.path.isabs(override):  # it would name a different directory in each cwd
            raise ConfigError(
                f"{CACHE_ENV}={override!r} is a relative path; set it to an absolute one "
                f"(e.g. {CACHE_ENV}=$PWD/{override})"
            )
        return Path(override)
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if os.path.isabs(xdg) else Path.home() / ".cache"  # XDG: relative = unset
    return base / "csched" / "export"


def _others_may_write(st: os.stat_result) -> bool:
    return bool(st.st_mode & (stat.S_IWGRP | stat.S_IWOTH))


def check_private_dir(directory: Path, what: str = "compile cache", fix: str = _FIX) -> None:
    """Raise OperationError unless `directory` (resolved) is yours, and it and every directory
    above it can be written by nobody else (root may own the ones above; sticky ones may be
    world-writable). `what` names the directory in the message, `fix` says what to do."""
    uid = os.geteuid()
    real = directory.resolve(strict=True)
    st = real.stat()
    if not stat.S_ISDIR(st.st_mode):
        raise OperationError(f"{what} {real} is not a directory; {fix}")
    if st.st_uid != uid:
        raise OperationError(
            f"{what} {real} belongs to uid {st.st_uid}, not to you (uid {uid}); {fix}"
        )
    if _others_may_write(st):
        raise OperationError(
            f"{what} {real} can be written by group or others (mode "
            f"{stat.S_IMODE(st.st_mode):04o}): chmod 700 {real}, or {fix}"
        )
    for parent in real.parents:
        pst = parent.stat()
        if pst.st_uid not in (0, uid):
            raise OperationError(
                f"{what} {real}: {parent} above it belongs to uid {pst.st_uid}; {fix}"
            )
        if _others_may_write(pst) and not pst.st_mode & stat.S_ISVTX:
            raise OperationError(
                f"{what} {real}: {parent} above it can be written by others "
                f"(mode {stat.S_IMODE(pst.st_mode):04o}) and is not sticky; {fix}"
            )


def private_file(path: Path) -> bool:
    """A regular file (not a link) of yours that nobody else may write."""
    try:
        st = path.lstat()
    except OSError:
        return False
    return stat.S_ISREG(st.st_mode) and st.st_uid == os.geteuid() and not _others_may_write(st)


@dataclass(frozen=True)
class Entry:
    """One cached library: `lib<prefix>-<key[:24]>.so` and its record `<same>.json`."""

    library: Path

    @property
    def record(self) -> Path:
        return self.library.with_suffix(".json")

    def size(self) -> int:
        total = 0
        for path in (self.library, self.record):
            with suppress(OSError):
                total += path.lstat().st_size
        return total

    def last_use(self) -> float:
        try:
            return self.record.lstat().st_mtime
        except OSError:
            return 0.0

    def remove(self) -> None:
        for path in (self.library, self.record):
            path.unlink(missing_ok=True)


class CompileCache:
    """Libraries keyed by (C source, compiler, flags) in one private directory; see the module doc.

    `max_bytes=None` never evicts (a directory the caller chose, e.g. a runtime work dir).
    """

    def __init__(
        self, root: str | Path | None = None, max_bytes: int | None = MAX_CACHE_BYTES
    ) -> None:
        self.root = Path(root) if root is not None else default_cache_dir()
        self.max_bytes = max_bytes

    def open(self) -> Path:
        """Create the directory (mode 0700) if needed and check it; returns it."""
        try:
            self.root.mkdir(mode=0o700, parents=True, exist_ok=True)
        except OSError as exc:
            raise OperationError(
                f"cannot create the compile cache {self.root} ({exc.strerror}); {_FIX}"
            ) from exc
        check_private_dir(self.root)
        return self.root

    def entry(self, prefix: str, key: str) -> Entry:
        return Entry(self.root / f"lib{prefix}-{key[:24]}.so")

    def lookup(self, prefix: str, key: str, source_sha256: str) -> Path | None:
        """The verified library for `key`, or None (a missing, foreign or altered entry)."""
        entry = self.entry(prefix, key)
        if not (private_file(entry.library) and private_file(entry.record)):
            return None
        try:
            record = json.loads(entry.record.read_text())
            ok = (
                isinstance(record, dict)
                and record.get("key") == key
                and record.get("source_sha256") == source_sha256
                and record.get("library_sha256") == sha256_file(entry.library)
            )
        except (OSError, ValueError):
            ok = False
        if not ok:
            return None
        os.utime(entry.record)  # last use, for the eviction order
        return entry.library

    @contextmanager
    def build_dir(self) -> Iterator[Path]:
        """A private scratch directory inside the cache (same file system: the move is atomic)."""
        path: Path | None = None
        try:
            with deferred_signals():  # a signal before `path` is set would leave it behind
                path = Path(tempfile.mkdtemp(prefix=_BUILD_PREFIX, dir=self.root))
            yield path
        finally:
            if path is not None:
                shutil.rmtree(path, ignore_errors=True)

    def store(
        self, built: Path, prefix: str, key: str, source_sha256: str, about: dict[str, Any]
    ) -> Path:
        """Move the library `built` in, with its record; evict beyond the bound. Returns its path."""
        entry = self.entry(prefix, key)
        record = {
            "key": key,
            "source_sha256": source_sha256,
            "library_sha256": sha256_file(built),
            **about,
        }
        tmp_record = built.with_suffix(".json")
        tmp_record.write_text(json.dumps(record, indent=2) + "\n")
        for path in (built, tmp_record):
            os.chmod(path, 0o600)
        entry.record.unlink(missing_ok=True)  # never a new library beside an old record
        os.replace(built, entry.library)
        os.replace(tmp_record, entry.record)
        self.evict(keep=entry)
        return entry.library

    def entries(self) -> list[Entry]:
        return [Entry(p) for p in self.root.glob("lib*.so") if private_file(p)]

    def evict(self, keep: Entry | None = None) -> None:
        """Drop the least recently used entries until the cache fits; remove stale build dirs."""
        now = time.time()
        for scratch in self.root.glob(f"{_BUILD_PREFIX}*"):
            with suppress(OSError):
                if now - scratch.lstat().st_mtime > STALE_BUILD_S:
                    shutil.rmtree(scratch, ignore_errors=True)
        if self.max_bytes is None:
            return
        entries = sorted(self.entries(), key=Entry.last_use)
        total = sum(e.size() for e in entries)
        for old in entries:
            if total <= self.max_bytes:
                break
            if old == keep:
                continue
            total -= old.size()
            old.remove()
