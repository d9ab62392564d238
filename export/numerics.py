"""float32 arithmetic as the generated C does it, in numpy: the dense layer summed in the C's
order, with one rounding per multiply-add (fmaf, `P_FUSED` 1) or two (0).

A fused multiply-add is emulated exactly: the product of two float32 is exact in float64; the
float64 sum is rounded to odd (its last bit set when inexact), then rounded once to float32.
Rounding to odd with 53 >= 24 + 2 bits makes the double rounding correct (Boldo and Melquiond,
"Emulation of FMA and correctly rounded sums: proved algorithms using rounding to odd", 2008).

>>> a, b, c = np.float32(1 + 2**-12), np.float32(1 + 2**-12), np.float32(-1)
>>> float(fma32(a, b, c)) == 2**-11 + 2**-24
True
>>> float(a * b + c) == 2**-11 + 2**-24   # two roundings lose the 2**-24
False
"""

from __future__ import annotations

import numpy as np


def fma32(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """a * b + c rounded once to float32 (what fmaf and VFMA give), elementwise."""
    p = np.asarray(a, np.float64) * np.asarray(b, np.float64)  # exact
    c64 = np.asarray(c, np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        s = p + c64
        # TwoSum: the exact rounding error of s
        bb = s - p
        err = (p - (s - bb)) + (c64 - bb)
        bits = s.view(np.int64) if s.ndim else np.array(s).view(np.int64)
        inexact = (err != 0) & np.isfinite(s) & ((bits & 1) == 0)
        # round to odd: move an even, inexact s one ulp toward the exact value
        toward = np.where(err > 0, np.inf, -np.inf)
        s = np.where(inexact, np.nextafter(s, toward), s)
    return np.asarray(s, np.float64).astype(np.float32)


def dense32(h: np.ndarray, weight: np.ndarray, bias: np.ndarray, fused: bool) -> np.ndarray:
    """(N, out) float32: per output, bias then + w[o][i] h[i] for i = 0, 1, ... in order."""
    x = np.asarray(h, np.float32)
    w = np.asarray(weight, np.float32)
    acc = np.broadcast_to(np.asarray(bias, np.float32), (len(x), w.shape[0])).copy()
    for i in range(w.shape[1]):
        xi = x[:, i : i + 1]
        acc = fma32(w[:, i], xi, acc) if fused else acc + w[:, i] * xi
    return acc
