"""What a csched policy file may hold, checked before anything is built from it.

One reader for every policy format (`csched-policy`, index or force, and `csched-csnn`):
`read_policy_file(path, formats)` takes a file through these steps, each refusing with a
`PolicyFileError` that names the file and the field:

1. a regular file (a FIFO or device is refused without blocking) of at most MAX_FILE_BYTES;
2. a zip of uncompressed entries whose CRCs check (`zipfile.testzip`), before torch sees it;
3. a bounded pickle whose opcodes build no tuple too large to hash (read without building
   anything), then `torch.load(weights_only=True)`: plain data and tensors only, never code;
4. the top-level keys and the type of each value, touching nothing nested;
5. each field, sizes before contents: bounded architecture, parameters in their physical
   ranges, metadata bounded in values, depth and characters (a shared-reference
   "billion laughs" structure is refused, not walked), tensors float32 of exactly the
   architecture's shapes, finite;
6. the digest of the contents (format version 2 on), so a changed weight or field is refused.

docs/core.md ("What a policy file may hold") lists the limits.
"""

from __future__ import annotations

import hashlib
import io
import itertools
import json
import pickle
import pickletools
import zipfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, TypeVar

import torch

from .errors import ConfigError, PolicyFileError
from .inputs import MiB, read_regular_file
from .iofiles import atomic_write_bytes
from .limits import (
    MAX_HIDDEN_LAYERS,
    MAX_METADATA_INT,
    MAX_PARAMETERS,
    MAX_WIDTH,
    parameter_count,
)
from .params import (
    GAIN_RANGES,
    PLANT_RANGES,
    ControllerGains,
    PlantParams,
    Range,
    params_to_dict,
    show_value,
)

T = TypeVar("T")

MAX_FILE_BYTES = 16 * MiB
"""A 5-64-64-3 policy is 23 kB, the three CSNN nets 217 kB; MAX_PARAMETERS floats are 4 MB."""
MAX_ZIP_ENTRIES = 256
MAX_PICKLE_BYTES = 512 * 1024
"""The pickle (data.pkl) holds the structure and metadata; tensors are separate zip entries."""
MAX_TUPLE_ITEMS = 100_000
"""A tuple, expanded through shared references, holds at most this many items (see _check_tuples)."""
MAX_LABEL_CHARS = 64
"""`format`, `created`, `csched_version`, `action_kind`, activation names."""
MAX_METADATA_VALUES = 10_000
"""Values in `trainer` (every dict, list, key and scalar counts; a shared one each time)."""
MAX_METADATA_DEPTH = 8
MAX_STRING_CHARS = 4096
MAX_METADATA_CHARS = 64 * 1024
DIGEST_FIELD = "digest"
DIGEST_SCHEME = "csched-digest-v1"
"""Names the canonical encoding hashed into `digest` (see `content_digest`)."""


def read_torch_file(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> tuple[Any, bytes]:
    """Load a torch file with weights_only=True after the file and zip checks; (object, bytes).

    Raises PolicyFileError for a missing, special, unreadable or over `max_bytes` file, junk
    bytes, a zip entry whose CRC fails (a damaged file), or a pickle whose loading could run code.
    """
    path = Path(path)
    data = read_regular_file(path, max_bytes, PolicyFileError)
    check_archive(path, data)
    try:
        return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True), data
    except pickle.UnpicklingError as exc:
        if "GLOBAL" not in str(exc):  # malformed pickles also surface as UnpicklingError
            raise PolicyFileError(
                path, "not a readable torch file (corrupt or another format)"
            ) from None
        raise PolicyFileError(
            path,
            "refused: it holds Python objects beyond tensors and plain data, and loading it "
            "could run code (a csched policy never does)",
        ) from None
    except Exception:
        raise PolicyFileError(
            path, "not a readable torch file (truncated, corrupt, or another format)"
        ) from None


def check_archive(path: Path, data: bytes) -> None:
    """torch's zip layout: few entries, stored, unencrypted, CRCs intact, a bounded pickle.

    Run on a file's bytes before torch.load, and by the savers on what they are about to write.
    """
    if not data.startswith(b"PK\x03\x04"):
        raise PolicyFileError(path, "not a readable torch file (not torch's zip format)")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            entries = archive.infolist()
            if len(entries) > MAX_ZIP_ENTRIES:
                raise PolicyFileError(
                    path, f"{len(entries)} zip entries is over the limit of {MAX_ZIP_ENTRIES}"
                )
            for entry in entries:
                if entry.compress_type != zipfile.ZIP_STORED or entry.flag_bits & 0x1:
                    raise PolicyFileError(
                        path,
                        f"zip entry {entry.filename!r} is compressed or encrypted "
                        "(torch writes neither)",
                    )
                if entry.file_size > len(data):
                    raise PolicyFileError(path, f"zip entry {entry.filename!r} is truncated")
            bad = archive.testzip()
            if bad is not None:
                raise PolicyFileError(
                    path,
                    f"damaged: the CRC of zip entry {bad!r} does not match its contents "
                    "(the file changed after it was written; get a fresh copy)",
                )
            for entry in entries:
                if entry.filename.rsplit("/", 1)[-1] == "data.pkl":
                    if entry.file_size > MAX_PICKLE_BYTES:
                        raise PolicyFileError(
                            path, f"{entry.filename}: {entry.file_size} bytes of pickle is over "
                            f"the limit of {MAX_PICKLE_BYTES}",
                        )  # fmt: skip
                    _check_tuples(path, entry.filename, archive.read(entry))
    except PolicyFileError:
        raise
    except Exception:
        raise PolicyFileError(
            path, "not a readable torch file (truncated or corrupt zip archive)"
        ) from None


_PUT_OPS = {"PUT", "BINPUT", "LONG_BINPUT", "MEMOIZE"}
_GET_OPS = {"GET", "BINGET", "LONG_BINGET"}
_TUPLE_OPS = {"TUPLE", "TUPLE1", "TUPLE2", "TUPLE3", "EMPTY_TUPLE"}
_EFFECTS: dict[str, tuple[int, int, int, bool]] = {
    op.name: (
        op.stack_before.index(pickletools.markobject)
        if pickletools.markobject in op.stack_before
        else -1,
        len(op.stack_before),
        len(op.stack_after),
        op.name in _TUPLE_OPS,
    )
    for op in pickletools.opcodes
}
"""Opcode -> (items below its mark or -1 when it takes none, items it pops, pushes, builds a tuple)."""


def _check_tuples(path: Path, name: str, pickle_bytes: bytes) -> None:
    """Refuse a pickle whose tuples, built from shared references, expand beyond MAX_TUPLE_ITEMS.

    Unpickling hashes a tuple used as a dict key, and Python hashes a tuple by walking it
    whole: a few hundred bytes of tuples of four references to one tuple, 40 deep, would hang
    inside torch.load itself, before any schema could look. So the opcodes are read first
    (pickletools, no object built) with each stack value's size tracked as the tuple it
    expands to; lists and dicts count 1 (they cannot be hashed; their size is bounded after
    loading, by the metadata limits).
    """
    stack: list[int] = []
    marks: list[list[int]] = []
    memo: dict[int, int] = {}
    try:
        for op, arg, _ in pickletools.genops(pickle_bytes):
            kind = op.name
            if kind == "MARK":
                marks.append(stack)
                stack = []
            elif kind in _PUT_OPS:
                memo[arg if isinstance(arg, int) else len(memo)] = stack[-1]
            elif kind in _GET_OPS:
                stack.append(memo[arg])  # type: ignore[index]
            else:
                mark_at, n_before, n_after, is_tuple = _EFFECTS[kind]
                items: Sequence[int] = ()
                if mark_at >= 0:
                    items, stack = stack, marks.pop()
                    if mark_at:
                        del stack[-mark_at:]
                elif n_before:
                    items = stack[-n_before:]
                    del stack[-n_before:]
                size = 1 + sum(items) if is_tuple else 1
                if size > MAX_TUPLE_ITEMS:
                    raise PolicyFileError(
                        path, f"{name}: a tuple built from shared references expands to more "
                        f"than {MAX_TUPLE_ITEMS} items (a 'billion laughs' that would take for "
                        "ever to hash)",
                    )  # fmt: skip
                stack.extend([size] * n_after)
    except PolicyFileError:
        raise
    except Exception:
        raise PolicyFileError(path, f"not a readable torch file ({name} is malformed)") from None


_DEFAULT_PLANT = params_to_dict(PlantParams())
_DEFAULT_GAINS = params_to_dict(ControllerGains())
PROVENANCE_FIELDS: dict[str, type] = {
    "plant": dict,
    "gains": dict,
    "trainer": dict,
    "created": str,
    "csched_version": str,
}
"""The fields every format carries about where its policy comes from: the plant and gains it
was made for, the trainer's metadata, when and by which csched; a version-1 file may lack them."""


class Checker:
    """Field checks for one file; each failure is a PolicyFileError '<path>: <field>: <reason>'."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, where: str, reason: str) -> PolicyFileError:
        """The error to raise for `where` (a field path such as `plant.dt`)."""
        return PolicyFileError(self.path, f"{where}: {reason}")

    def table(self, value: object, where: str, keys: Sequence[str]) -> dict[str, Any]:
        """A dict with exactly `keys` (string keys only), its values untouched."""
        if not isinstance(value, dict):
            raise self.fail(where, f"must be a dict, got {show_value(value)}")
        if len(value) > 4 * len(keys) + 8 or not all(isinstance(k, str) for k in value):
            raise self.fail(where, f"must hold the keys {', '.join(keys)}")
        unknown = [show_value(k) for k in value if k not in keys]
        if unknown:
            raise self.fail(where, f"unknown key(s) {', '.join(unknown[:5])}")
        missing = [k for k in keys if k not in value]
        if missing:
            raise self.fail(where, f"missing key(s) {', '.join(missing)}")
        return value

    def integer(self, value: object, where: str, low: int, high: int | None = None) -> int:
        """A Python int (not a bool) within [low, high]."""
        if type(value) is not int:
            raise self.fail(where, f"must be an integer, got {show_value(value)}")
        if value < low or (high is not None and value > high):
            bound = f"from {low} to {high}" if high is not None else f">= {low}"
            raise self.fail(where, f"must be an integer {bound}, got {show_value(value)}")
        return value

    def label(self, value: object, where: str, choices: Sequence[str] | None = None) -> str:
        """A short string (at most MAX_LABEL_CHARS), one of `choices` when given."""
        if not isinstance(value, str) or len(value) > MAX_LABEL_CHARS:
            raise self.fail(
                where,
                f"must be a string of at most {MAX_LABEL_CHARS} characters, "
                f"got {show_value(value)}",
            )
        if choices is not None and value not in choices:
            raise self.fail(where, f"must be one of {', '.join(choices)}, got {value!r}")
        return value

    def names(self, value: object, where: str, expected: Sequence[str], what: str) -> list[str]:
        """A list of strings equal to `expected` (the controller order, the observation names)."""
        if (
            isinstance(value, list | tuple)
            and len(value) == len(expected)
            and all(isinstance(v, str) for v in value)
            and list(value) == list(expected)
        ):
            return list(expected)
        got = (
            "[" + ", ".join(show_value(v) for v in value) + "]"
            if isinstance(value, list | tuple) and len(value) <= 8
            else show_value(value)
        )
        raise self.fail(where, f"{what} {got} differs from {list(expected)}")

    def params(self, cls: type[T], value: object, where: str) -> T:
        """A PlantParams or ControllerGains from its dict: every field present and in range."""
        ranges = {"PlantParams": PLANT_RANGES, "ControllerGains": GAIN_RANGES}[cls.__name__]
        defaults = {f.name: f.default for f in fields(cls)}  # type: ignore[arg-type]
        table = self.table(value, where, list(defaults))
        values = {
            name: self._param(table[name], f"{where}.{name}", ranges[name], default)
            for name, default in defaults.items()
        }
        try:
            return cls(**values)
        except ConfigError as exc:  # a rule across fields (the control period)
            raise self.fail(where, str(exc)) from None

    def _param(self, value: object, where: str, rng: Range, default: object) -> Any:
        if isinstance(default, tuple):
            if not isinstance(value, list | tuple) or len(value) != len(default):
                raise self.fail(where, f"must be a list of {len(default)} numbers")
            for i, item in enumerate(value):
                self._in_range(item, f"{where}[{i}]", rng)
            return tuple(value)
        return self._in_range(value, where, rng)

    def _in_range(self, value: object, where: str, rng: Range) -> Any:
        plain = type(value) is int if rng.integer else type(value) in (int, float)
        problem = (
            rng.problem(value) if plain else f"must be {rng.describe()}, got {show_value(value)}"
        )
        if problem is not None:
            raise self.fail(where, problem)
        return value

    def provenance(self, raw: Mapping[str, Any]) -> dict[str, Any]:
        """The PROVENANCE_FIELDS checked: plant and gains (the defaults where absent) as params,
        trainer as metadata, created and csched_version as labels."""
        return {
            "plant": self.params(PlantParams, raw.get("plant", _DEFAULT_PLANT), "plant"),
            "gains": self.params(ControllerGains, raw.get("gains", _DEFAULT_GAINS), "gains"),
            "created": self.label(raw.get("created", ""), "created"),
            "csched_version": self.label(raw.get("csched_version", ""), "csched_version"),
            "trainer": self.metadata(raw.get("trainer", {}), "trainer"),
        }

    def metadata(self, value: object, where: str) -> dict[str, Any]:
        """A plain copy of a metadata dict, refused when over the metadata limits."""
        if not isinstance(value, dict):
            raise self.fail(where, f"must be a dict, got {show_value(value)}")
        return _MetadataWalk(self, where).copy(value, where, 0)  # type: ignore[no-any-return]

    def tensors(
        self, value: object, where: str, shapes: Mapping[str, tuple[int, ...]]
    ) -> dict[str, torch.Tensor]:
        """Exactly the named tensors, dense float32 of the given shapes, finite; owned copies."""
        if not isinstance(value, dict):
            raise self.fail(where, f"must be a dict of tensors, got {show_value(value)}")
        if len(value) > 2 * len(shapes) + 8 or not all(isinstance(k, str) for k in value):
            raise self.fail(where, f"must hold the tensors {', '.join(shapes)}")
        extra = [show_value(k) for k in value if k not in shapes]
        missing = [k for k in shapes if k not in value]
        if extra or missing:
            said = [f"unexpected {', '.join(extra[:5])}"] if extra else []
            said += [f"missing {', '.join(missing[:5])}"] if missing else []
            raise self.fail(where, f"the weights do not match the architecture ({'; '.join(said)})")
        out = {}
        for name, shape in shapes.items():
            out[name] = self._tensor(value[name], f"{where}[{name!r}]", shape)
        return out

    def _tensor(self, t: object, where: str, shape: tuple[int, ...]) -> torch.Tensor:
        if not isinstance(t, torch.Tensor):
            raise self.fail(where, f"must be a tensor, got {show_value(t)}")
        if t.layout != torch.strided or t.is_quantized or t.device.type != "cpu":
            raise self.fail(where, "must be a dense CPU tensor (sparse or quantized refused)")
        if t.dtype != torch.float32:
            dtype = str(t.dtype).removeprefix("torch.")
            raise self.fail(where, f"has dtype {dtype}; weights must be float32")
        if tuple(t.shape) != shape:
            raise self.fail(
                where,
                f"has shape {tuple(t.shape)}, the architecture needs {shape}: "
                "the weights do not match the architecture",
            )
        if not bool(torch.isfinite(t).all()):
            raise self.fail(where, "contains NaN or inf")
        return t.detach().clone(memory_format=torch.contiguous_format)


@dataclass
class _MetadataWalk:
    """One bounded walk over a metadata tree: depth-limited recursion, every visit counted."""

    checker: Checker
    root: str
    values: int = 0
    chars: int = 0
    seen: set[int] = field(default_factory=set)
    shared: bool = False

    def copy(self, value: object, where: str, depth: int) -> Any:
        self.values += 1
        if self.values > MAX_METADATA_VALUES:
            why = (
                " (it repeats references to the same containers: a 'billion laughs' structure)"
                if self.shared
                else ""
            )
            raise self.checker.fail(self.root, f"holds more than {MAX_METADATA_VALUES} values{why}")
        if value is None or isinstance(value, bool | float):
            return value
        if isinstance(value, int):
            if abs(value) > MAX_METADATA_INT:
                raise self.checker.fail(where, "an integer beyond 64 bits")
            return value
        if isinstance(value, str):
            return self._string(value, where)
        if not isinstance(value, dict | list | tuple):
            raise self.checker.fail(
                where,
                f"holds {show_value(value)}; metadata holds only dicts, lists, "
                "strings, numbers, booleans and None",
            )
        if depth >= MAX_METADATA_DEPTH:
            raise self.checker.fail(where, f"nested deeper than {MAX_METADATA_DEPTH} levels")
        if id(value) in self.seen:
            self.shared = True
        self.seen.add(id(value))
        if isinstance(value, dict):
            out = {}
            for key, item in value.items():
                if not isinstance(key, str):
                    raise self.checker.fail(
                        where, f"has the key {show_value(key)}; keys are strings"
                    )
                self._string(key, where)
                out[key] = self.copy(item, _child(where, key), depth + 1)
            return out
        return [self.copy(item, f"{where}[{i}]", depth + 1) for i, item in enumerate(value)]

    def _string(self, text: str, where: str) -> str:
        if len(text) > MAX_STRING_CHARS:
            raise self.checker.fail(
                where, f"a string of {len(text)} characters, over the limit of {MAX_STRING_CHARS}"
            )
        self.chars += len(text)
        if self.chars > MAX_METADATA_CHARS:
            raise self.checker.fail(self.root, f"holds more than {MAX_METADATA_CHARS} characters")
        return text


def _child(where: str, key: str) -> str:
    return (
        f"{where}.{key}" if key.isidentifier() and len(key) <= 40 else f"{where}[{show_value(key)}]"
    )


def plain_metadata(value: Mapping[str, Any], where: str = "trainer") -> dict[str, Any]:
    """A plain, unshared copy of metadata about to be saved; numpy scalars become Python numbers.

    Raises ConfigError when it could not be read back (a tensor, an object, over a limit).
    """

    def plain(v: Any) -> Any:
        if isinstance(v, Mapping):
            return {str(k) if not isinstance(k, str) else k: plain(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [plain(x) for x in v]
        if hasattr(v, "item") and not isinstance(v, torch.Tensor) and getattr(v, "ndim", 1) == 0:
            return v.item()  # numpy scalar
        return v

    copy = plain(value)
    try:
        return Checker(Path("<unsaved>")).metadata(copy, where)
    except PolicyFileError as exc:
        raise ConfigError(f"cannot save the policy: {exc.reason}") from None


def content_digest(doc: Mapping[str, Any]) -> str:
    """sha256 (hex) of the canonical encoding of a policy file's dict, its `digest` left out.

    The encoding (scheme `csched-digest-v1`): the dict as JSON with sorted keys, separators
    "," and ":", ASCII only, tuples as lists, NaN/inf as the tokens NaN/Infinity, and every
    tensor replaced by {"__tensor__": sha256 of its C-order little-endian bytes, "dtype":
    "float32", "shape": [...]}; the hash covers the bytes `csched-digest-v1\\n` + that JSON.
    Weights and metadata alike, so any changed value changes the digest.
    """
    budget = [4 * MAX_METADATA_VALUES + 4096]

    def canon(v: Any, depth: int) -> Any:
        budget[0] -= 1
        if budget[0] < 0 or depth > MAX_METADATA_DEPTH + 4:
            raise ValueError("too large or too deep for a policy file")
        if isinstance(v, torch.Tensor):
            t = v.detach().contiguous().cpu()
            arr = t.numpy()
            raw = arr.astype(arr.dtype.newbyteorder("<"), copy=False).tobytes(order="C")
            dtype = str(t.dtype).removeprefix("torch.")
            return {
                "__tensor__": hashlib.sha256(raw).hexdigest(),
                "dtype": dtype,
                "shape": list(t.shape),
            }
        if isinstance(v, Mapping):
            return {str(k): canon(x, depth + 1) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [canon(x, depth + 1) for x in v]
        return v

    body = {k: canon(v, 1) for k, v in doc.items() if k != DIGEST_FIELD}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(f"{DIGEST_SCHEME}\n{text}".encode("ascii")).hexdigest()


@dataclass(frozen=True)
class FileFormat:
    """One policy-file format: its `format` name, the version this csched writes, its fields.

    `fields` maps each top-level key of the format's own (besides format, version, digest and
    the PROVENANCE_FIELDS every format carries, which a version-1 file may lack) to the type its
    value must have; `check` validates the fields (the top level already checked) and returns
    what the loader builds from.
    """

    name: str
    version: int
    label: str
    fields: Mapping[str, type | tuple[type, ...]]
    check: Callable[[Checker, dict[str, Any]], dict[str, Any]]
    optional: Mapping[str, type | tuple[type, ...]] = field(default_factory=dict)
    """Fields a file may leave out at any version (written only when they differ from their
    default, so files without them stay as they were)."""

    @property
    def schema(self) -> dict[str, type | tuple[type, ...]]:
        """Every top-level field (digest aside) and its type: the format's own, then provenance."""
        return {**self.fields, **self.optional, **PROVENANCE_FIELDS}


@dataclass(frozen=True)
class PolicyFile:
    """A file that passed its format's schema: checked fields, its digest and its bytes' sha256.

    `digest_stored` is False for a version-1 file, which carries none: its digest is computed
    from its contents (after the zip CRCs checked), so it names the same contents either way.
    """

    path: Path
    format: FileFormat
    version: int
    fields: dict[str, Any]
    digest: str
    digest_stored: bool
    sha256: str


def write_policy_file(path: str | Path, doc: dict[str, Any], fmt: FileFormat) -> bytes:
    """Write `doc` as a file of format `fmt`, atomically, once it passes the checks a reader
    makes (so it always loads back); returns the bytes written.

    Raises ConfigError, before anything is written, when the file would be refused (NaN
    weights, metadata over the limits)."""
    buf = io.BytesIO()
    try:
        fmt.check(Checker(Path(path)), doc)
        torch.save(doc, buf)
        check_archive(Path(path), buf.getvalue())
    except PolicyFileError as exc:
        raise ConfigError(f"{path}: not saved: {exc.reason}") from None
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    return data


def read_policy_file(path: str | Path, formats: Sequence[FileFormat]) -> PolicyFile:
    """Read `path` as one of `formats`, checking everything before anything is built.

    Raises PolicyFileError naming the file and the field for any defect (see the module doc).
    """
    path = Path(path)
    raw, data = read_torch_file(path)
    wanted = " or ".join(repr(f.name) for f in formats)
    if not isinstance(raw, dict):
        raise PolicyFileError(path, f"not a {formats[0].label} (the file holds no dict)")
    name = raw.get("format")
    fmt = next((f for f in formats if isinstance(name, str) and name == f.name), None)
    if fmt is None and "format" not in raw:
        keys = ", ".join(show_value(k) for k in itertools.islice(raw, 3))
        held = f"keys {keys}{', ...' if len(raw) > 3 else ''}; a state_dict?" if raw else "empty"
        raise PolicyFileError(
            path,
            f"not a {formats[0].label}: a plain torch dict with no 'format' field ({held}), "
            f"expected format {wanted}; csched-train and csched.save_policy write such files",
        )
    if fmt is None:
        raise PolicyFileError(
            path, f"not a {formats[0].label} (format {show_value(name)}, expected {wanted})"
        )
    check = Checker(path)
    version = raw.get("version")
    if type(version) is not int or version < 1:
        raise check.fail("version", f"must be an integer >= 1, got {show_value(version)}")
    if version > fmt.version:
        raise PolicyFileError(
            path,
            f"format version {version} is newer than this csched reads ({fmt.version}); "
            "upgrade csched",
        )
    allowed = {"format", "version", *fmt.schema} | ({DIGEST_FIELD} if version >= 2 else set())
    unknown = [show_value(k) for k in raw if k not in allowed]
    if unknown:
        raise PolicyFileError(
            path, f"unknown field(s) {', '.join(unknown[:5])} in a version-{version} {fmt.label}"
        )
    required = set(fmt.fields if version == 1 else fmt.schema) - set(fmt.optional)
    required |= {DIGEST_FIELD} if version >= 2 else set()
    missing = sorted(required - set(raw))
    if missing:
        raise PolicyFileError(path, f"missing field(s): {', '.join(missing)}")
    for key, kind in fmt.schema.items():
        if key in raw and not isinstance(raw[key], kind):
            names = kind if isinstance(kind, tuple) else (kind,)
            expected = " or ".join(_TYPE_NAMES.get(k, k.__name__) for k in names)
            raise check.fail(key, f"must be {expected}, got {show_value(raw[key])}")
    stored = raw.get(DIGEST_FIELD)
    if version >= 2 and not (
        isinstance(stored, str)
        and len(stored) == 64
        and all(ch in "0123456789abcdef" for ch in stored)
    ):
        raise check.fail(
            DIGEST_FIELD, f"must be 64 lower-case hex digits, got {show_value(stored)}"
        )
    checked = fmt.check(check, raw)
    digest = content_digest(raw)
    if version >= 2 and stored != digest:
        raise check.fail(
            DIGEST_FIELD,
            "the contents do not match the file's digest: it was changed after it was saved "
            "(weights or metadata edited, or damaged); get a fresh copy",
        )
    return PolicyFile(
        path, fmt, version, checked, digest, version >= 2, hashlib.sha256(data).hexdigest()
    )


def mlp_sizes(c: Checker, hidden: object, where: str, n_in: int, n_out: int) -> list[int]:
    """Layer sizes [n_in, *hidden, n_out], refusing bad widths and the parameter count first.

    The count is computed from the integers alone (no allocation), with widths capped so a
    huge integer cannot make it expensive.
    """
    if not isinstance(hidden, list | tuple):
        raise c.fail(where, f"must be a list of layer widths, got {show_value(hidden)}")
    if len(hidden) > MAX_HIDDEN_LAYERS:
        raise c.fail(where, f"{len(hidden)} hidden layers is over the limit of {MAX_HIDDEN_LAYERS}")
    widths = [c.integer(h, f"{where}[{i}]", 1) for i, h in enumerate(hidden)]
    capped = [n_in, *(min(w, MAX_PARAMETERS + 1) for w in widths), n_out]
    count = parameter_count(capped)
    if count > MAX_PARAMETERS:
        shown = "[" + ", ".join(show_value(w) for w in widths) + "]"
        raise c.fail(
            where,
            f"{shown} makes {'more than ' if capped[1:-1] != widths else ''}{count:,} "
            f"parameters, over the limit of {MAX_PARAMETERS:,}",
        )
    for i, w in enumerate(widths):
        if w > MAX_WIDTH:
            raise c.fail(f"{where}[{i}]", f"width {w} is over the limit of {MAX_WIDTH}")
    return [n_in, *widths, n_out]


_TYPE_NAMES: dict[type, str] = {dict: "a dict", list: "a list", tuple: "a tuple", str: "a string"}
