"""File output: atomic writes (a temporary file beside the target, then a rename) and strict JSON.

A target that exists as anything but a regular file (a device node, a FIFO, a socket, or a
link to one) is refused, never replaced; a full disk is one `DiskFullError` naming the file.
"""

from __future__ import annotations

import errno
import hashlib
import io
import math
import os
import stat
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import ConfigError, DiskFullError

DISK_FULL = (errno.ENOSPC, errno.EDQUOT)
"""The errnos of a write that found no room: the file system is full, or the quota spent."""
_KINDS = (
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISSOCK, "a socket"),
)


def special_file_kind(path: str | Path) -> str | None:
    """What `path` is when it exists as no regular file or directory (following links): "a FIFO",
    "a character device", ...; None for a regular file, a directory or nothing."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None
    return next((kind for test, kind in _KINDS if test(mode)), None)


def check_regular_target(path: str | Path, what: str = "") -> None:
    """Raise ConfigError when `path` is a device node, FIFO or socket: a file written over it
    would replace (destroy) the node, so csched never does. `what` prefixes the message."""
    kind = special_file_kind(path)
    if kind is not None:
        raise ConfigError(
            f"{what or path}: is {kind}, not a regular file; csched replaces its outputs "
            "atomically and never over a device or FIFO: give the path of a regular file"
        )


def is_disk_full(exc: BaseException) -> bool:
    """True for a DiskFullError, or an OSError of a full file system or a spent quota."""
    return isinstance(exc, DiskFullError) or (isinstance(exc, OSError) and exc.errno in DISK_FULL)


def _umask() -> int:
    """The process umask (read by setting and restoring it, once, at import)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _umask()


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path; on success it replaces `path`, on error it is removed.

    Raises ConfigError for a target that is a device node or FIFO (`check_regular_target`),
    DiskFullError when the disk fills up while the temporary file is written.
    """
    target = Path(path)
    check_regular_target(target)
    directory = target.parent if str(target.parent) else Path(".")
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        if is_disk_full(exc):
            raise DiskFullError(target) from None
        raise ConfigError(f"cannot write to {directory}: {exc.strerror}") from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if tmp_path.exists():
            os.chmod(tmp_path, 0o666 & ~_UMASK)  # mkstemp's 0600 would hide outputs from others
        os.replace(tmp_path, target)
    except OSError as exc:
        if is_disk_full(exc) and exc.filename in (None, str(tmp_path)):  # not another file's
            raise DiskFullError(target) from None
        raise
    finally:
        tmp_path.unlink(missing_ok=True)


def atomic_write(path: str | Path, writer: Callable[[Path], object]) -> None:
    """Call `writer(tmp_path)` and move the result onto `path` atomically."""
    with atomic_path(path) as tmp:
        writer(tmp)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write text atomically."""
    atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write bytes atomically."""
    atomic_write(path, lambda tmp: tmp.write_bytes(data))


def discard_stdout() -> None:
    """Point file descriptor 1 at /dev/null and flush: what standard output still buffers (it
    could not be written: a full disk) goes nowhere, and the exit raises no second error."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.close(devnull)
    sys.stdout.flush()


def flush_stdout() -> None:
    """Flush standard output; DiskFullError("standard output") when it has no room (`> /dev/full`,
    a full disk), what it buffered then discarded so the exit raises no second error."""
    try:
        sys.stdout.flush()
    except OSError as exc:
        if not is_disk_full(exc):
            raise
        discard_stdout()
        raise DiskFullError("standard output") from None


def _stdout_is_full() -> bool:
    """Whether standard output is /dev/full or a file on a file system without a buffer's room."""
    try:
        st = os.fstat(1)
        if stat.S_ISCHR(st.st_mode):
            return st.st_rdev == os.makedev(1, 7)  # /dev/full
        if stat.S_ISREG(st.st_mode):
            fs = os.fstatvfs(1)
            return fs.f_bavail * fs.f_frsize < io.DEFAULT_BUFFER_SIZE
    except OSError:
        pass
    return False


def full_disk_path(exc: OSError) -> str:
    """The file a full-disk OSError was about: its file name, else standard output when that is
    where no room is left (then discarded), else 'an output file'."""
    if exc.filename is not None:
        return str(exc.filename)
    if _stdout_is_full():
        discard_stdout()
        return "standard output"
    return "an output file"


def json_safe(obj: object) -> object:
    """A copy of nested dicts/lists/tuples with NaN/inf floats as None (strict JSON has neither)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


def sha256_file(path: str | Path) -> str:
    """The sha256 of a file's bytes (hex), read in blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 16), b""):
            h.update(block)
    return h.hexdigest()
