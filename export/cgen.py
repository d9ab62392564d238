"""Python values as C99 text: identifiers checked against C rules, float literals, const arrays.

>>> c_float(0.5)
'0.5f'
>>> c_float(-3.0)
'-3.0f'
>>> print(c_array("static const float", "w", [1.0, 2.5]))
static const float w[2] = {
    1.0f, 2.5f
};
>>> print(c_array("static const int8_t", "q", [1, -2], (2, 1), fmt=c_int))
static const int8_t q[2][1] = {
    {
        1
    },
    {
        -2
    }
};
>>> check_prefix("csched_policy")
'csched_policy'
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable

import numpy as np

from csched.errors import ConfigError

C_RESERVED = frozenset(
    [
        "auto",
        "break",
        "case",
        "char",
        "const",
        "continue",
        "default",
        "do",
        "double",
        "else",
        "enum",
        "extern",
        "float",
        "for",
        "goto",
        "if",
        "inline",
        "int",
        "long",
        "register",
        "restrict",
        "return",
        "short",
        "signed",
        "sizeof",
        "static",
        "struct",
        "switch",
        "typedef",
        "union",
        "unsigned",
        "void",
        "volatile",
        "while",
        "_Bool",
        "_Complex",
        "_Imaginary",
        "_Alignas",
        "_Alignof",
        "_Atomic",
        "_Generic",
        "_Noreturn",
        "_Static_assert",
        "_Thread_local",
        "alignas",
        "alignof",
        "and",
        "and_eq",
        "asm",
        "bitand",
        "bitor",
        "bool",
        "catch",
        "char16_t",
        "char32_t",
        "class",
        "compl",
        "const_cast",
        "constexpr",
        "decltype",
        "delete",
        "dynamic_cast",
        "explicit",
        "export",
        "false",
        "friend",
        "mutable",
        "namespace",
        "new",
        "noexcept",
        "not",
        "not_eq",
        "nullptr",
        "operator",
        "or",
        "or_eq",
        "private",
        "protected",
        "public",
        "reinterpret_cast",
        "static_assert",
        "static_cast",
        "template",
        "this",
        "thread_local",
        "throw",
        "true",
        "try",
        "typeid",
        "typename",
        "using",
        "virtual",
        "wchar_t",
        "xor",
        "xor_eq",
        "main",
        "errno",
        "assert",
        "math",
        "NAN",
        "INFINITY",
    ]
)
"""C99 and C++ keywords plus names a header must not shadow."""

_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
FORMATS = ("c", "onnx", "bundle", "all")
"""What `csched-export --to` writes: the C header, the ONNX model, a bundle, or all of them."""
DEFAULT_PREFIX = "csched_policy"
"""The C prefix and file stem when the user gives none."""
MAX_PREFIX = 31
"""C99 guarantees 31 significant characters for external identifiers; stay inside that."""


DEFAULT_PREFIX = "csched_policy"
"""The C prefix and file stem of an export unless the user names one."""


def check_prefix(prefix: str) -> str:
    """Return `prefix` if it is a usable C identifier stem, else raise ConfigError saying why."""
    if not _IDENT.match(prefix):
        raise ConfigError(
            f"prefix {prefix!r} is not a C identifier: use letters, digits and '_', "
            "not starting with a digit"
        )
    if prefix in C_RESERVED:
        raise ConfigError(f"prefix {prefix!r} is a C/C++ reserved word; choose another name")
    if prefix.startswith("__") or (prefix[0] == "_" and prefix[1:2].isupper()):
        raise ConfigError(f"prefix {prefix!r} is reserved for the implementation (leading _)")
    if len(prefix) > MAX_PREFIX - 10:
        raise ConfigError(f"prefix {prefix!r} is too long (at most {MAX_PREFIX - 10} characters)")
    return prefix


def c_float(value: float) -> str:
    """A float32 value as the shortest C literal that round-trips (with an `f` suffix)."""
    v = np.float32(value)
    if not np.isfinite(v):
        raise ConfigError(f"cannot write the non-finite value {value!r} into C")
    text = np.format_float_positional(v, unique=True, trim="0")
    if len(text) > 14:
        text = np.format_float_scientific(v, unique=True, trim="0")
    if "." not in text and "e" not in text:
        text += ".0"
    return text + "f"


def c_float_or_special(value: float) -> str:
    """Like `c_float`, but NaN and +-inf become <math.h>'s NAN, INFINITY, -INFINITY (test programs).

    >>> [c_float_or_special(v) for v in (0.25, float("nan"), float("-inf"))]
    ['0.25f', 'NAN', '-INFINITY']
    """
    if math.isnan(value):
        return "NAN"
    if math.isinf(value):
        return "INFINITY" if value > 0 else "-INFINITY"
    return c_float(value)


def c_int(value: float) -> str:
    """An integer literal (of an integral value, e.g. an int8 weight)."""
    return str(int(value))


def c_array(
    decl: str,
    name: str,
    values: Iterable[float],
    shape: tuple[int, ...] | None = None,
    per_line: int = 6,
    fmt: Callable[[float], str] = c_float,
) -> str:
    """`decl name[d0] = {...};` or, for a 2-D shape, `decl name[d0][d1] = {{...}, ...};` (row-major)."""
    items = [fmt(v) for v in values]
    dims = shape if shape is not None else (len(items),)
    if len(dims) not in (1, 2) or int(np.prod(dims)) != len(items):
        raise ConfigError(f"{name}: {len(items)} values do not fill shape {dims}")

    def block(row: list[str], indent: str) -> str:
        return ",\n".join(
            indent + ", ".join(row[i : i + per_line]) for i in range(0, len(row), per_line)
        )

    dim_text = "".join(f"[{d}]" for d in dims)
    if len(dims) == 1:
        return f"{decl} {name}{dim_text} = {{\n{block(items, '    ')}\n}};"
    width = dims[1]
    rows = [items[r * width : (r + 1) * width] for r in range(dims[0])]
    body = ",\n".join(f"    {{\n{block(row, '        ')}\n    }}" for row in rows)
    return f"{decl} {name}{dim_text} = {{\n{body}\n}};"


def c_string(text: str) -> str:
    """A C string literal (ASCII; quotes and backslashes escaped)."""
    safe = text.encode("ascii", "replace").decode().replace("\\", "\\\\").replace('"', '\\"')
    return f'"{safe}"'
