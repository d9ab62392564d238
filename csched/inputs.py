"""Reading files a user hands to csched (policies, IC tables, TOML configs) without trusting them.

Only regular files are read (a FIFO, a device or a directory is refused without blocking), and
only up to a size limit, so `/dev/zero`, a named pipe or a huge download fails at once with one
line naming the file instead of hanging or exhausting memory.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import stat
import tomllib
import types
import typing
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO, TypeVar

from .errors import ConfigError, CschedError
from .params import show_value

PathError = Callable[[Path, str], CschedError]
"""Builds the error for a refused file from (path, reason); `PolicyFileError` is one."""

T = TypeVar("T")

MiB = 1 << 20
TOML_MAX_BYTES = 1 * MiB
"""A training or sweep config is a few kB; anything past this is not one."""


def config_error(path: Path, reason: str) -> CschedError:
    """The default refusal: a ConfigError whose message starts with the path."""
    return ConfigError(f"{path}: {reason}")


@contextmanager
def open_regular_file(
    path: str | Path, max_bytes: int, error: PathError = config_error
) -> Iterator[BinaryIO]:
    """A binary file object for `path`, which must be a regular file of at most `max_bytes`.

    For reading a large input in a stream (an IC table of a million rows) with the checks of
    `read_regular_file`; reads past `max_bytes` (a file that grows) are not prevented here, so
    count what you read when it matters.
    """
    path = Path(path)

    def fail(reason: str) -> CschedError:
        return error(path, reason)

    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise fail("no such file") from None
    except IsADirectoryError:
        raise fail("is a directory, not a file") from None
    except OSError as exc:
        raise fail(f"cannot open ({exc.strerror})") from exc
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise fail("is a directory, not a file")
        if not stat.S_ISREG(info.st_mode):
            raise fail("not a regular file (a pipe, socket or device is refused)")
        if info.st_size > max_bytes:
            raise fail(f"{info.st_size} bytes is over the {max_bytes} byte limit")
        fh = os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
    with fh:
        yield fh


def read_regular_file(path: str | Path, max_bytes: int, error: PathError = config_error) -> bytes:
    """The bytes of `path`, which must be a regular file of at most `max_bytes` bytes.

    Raises `error(path, reason)` for a missing, unreadable or special file, or one that is too
    large. The file is opened non-blocking, so a FIFO never hangs.
    """
    with open_regular_file(path, max_bytes, error) as fh:
        try:
            data = fh.read(max_bytes + 1)
        except OSError as exc:
            raise error(Path(path), f"cannot read ({exc.strerror})") from exc
    if len(data) > max_bytes:  # grew while we read it
        raise error(Path(path), f"over the {max_bytes} byte limit")
    return data


def read_toml(path: str | Path, max_bytes: int = TOML_MAX_BYTES) -> dict[str, Any]:
    """Parse a TOML file (stdlib tomllib) after `read_regular_file`; ConfigError names the file."""
    data = read_regular_file(path, max_bytes)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a UTF-8 text file") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from exc
    except RecursionError:  # tomllib recurses into nested arrays and inline tables
        raise ConfigError(f"{path}: not a config (arrays or tables nested too deep)") from None


def dataclass_from_table(cls: type[T], table: object, where: str) -> T:
    """Build the dataclass `cls` from a parsed TOML table, checking every key and value first.

    For `--config` files and sweep files: read the file with `read_toml`, then hand each table
    to this with `where` naming it for errors (e.g. ``f"{path} [cem]"``). Refused with a
    ConfigError naming `where` and the key: a key that is not a field of `cls`, a value of the
    wrong type (a bool for an int, a string for a float ...), a NaN or inf. Understood field
    types: bool, int, float (an integer is accepted), str, `X | None` (a TOML file cannot say
    None, so the key is simply left out), tuple[...] / list[...] of those (a TOML array), a
    nested dataclass (a sub-table), dict / Any (taken as parsed). Omitted keys keep the
    dataclass defaults; the range checks stay in `cls.__post_init__`, whose CschedError comes
    back as a ConfigError prefixed with `where`.

        doc = read_toml(path)
        cem = dataclass_from_table(MySettings, doc.get("cem", {}), f"{path} [cem]")
    """
    return _from_table(cls, table, where, "")


def _from_table(cls: type[T], table: object, where: str, prefix: str) -> T:
    """`dataclass_from_table` for the (sub-)table at key path `prefix` ("" for the top)."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    if not isinstance(table, dict):
        at = f" {prefix.rstrip('.')}" if prefix else ""
        raise ConfigError(f"{where}:{at} expected a table of {cls.__name__} settings")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(set(table) - set(names))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {', '.join(repr(prefix + k) for k in unknown)}; "
            f"{cls.__name__} takes {', '.join(names)}"
        )
    values = {k: _convert(v, hints[k], where, prefix + k) for k, v in table.items()}
    try:
        return cls(**values)
    except CschedError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def _convert(value: object, hint: Any, where: str, key: str) -> Any:
    """`value` (parsed TOML) at `key` as the field type `hint`, or a ConfigError naming the key."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is Any or hint is dict or origin is dict:
        return value
    if origin in (types.UnionType, typing.Union):
        options = [a for a in args if a is not type(None)]
        if len(options) == 1:
            return _convert(value, options[0], where, key)
        for option in options:
            with contextlib.suppress(ConfigError):
                return _convert(value, option, where, key)
        wanted = " or ".join(map(_type_name, options))
        raise ConfigError(f"{where}: {key} must be {wanted}, got {show_value(value)}")
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return _from_table(hint, value, where, f"{key}.")
    if origin in (tuple, list):
        if not isinstance(value, list):
            raise ConfigError(f"{where}: {key} must be an array, got {show_value(value)}")
        fixed = origin is tuple and bool(args) and args[-1] is not Ellipsis
        if fixed and len(args) != len(value):
            raise ConfigError(f"{where}: {key} must hold {len(args)} values, got {len(value)}")
        item_hints = args if fixed else (args[0] if args else Any,) * len(value)
        items = [
            _convert(v, h, where, f"{key}[{i}]")
            for i, (v, h) in enumerate(zip(value, item_hints, strict=True))
        ]
        return tuple(items) if origin is tuple else items
    if hint is bool:
        if isinstance(value, bool):
            return value
    elif hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
    elif hint is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            if not math.isfinite(value):
                raise ConfigError(f"{where}: {key} must be a finite number, got {value!r}")
            return float(value)
    elif hint is str:
        if isinstance(value, str):
            return value
    else:
        raise TypeError(f"dataclass_from_table cannot check a field of type {hint!r}")
    raise ConfigError(f"{where}: {key} must be {_type_name(hint)}, got {show_value(value)}")


def _type_name(hint: Any) -> str:
    names = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
    return names.get(hint, getattr(hint, "__name__", str(hint)))
