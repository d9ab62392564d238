"""Which kernel variant each dense-layer shape gets: the fewest target instructions measured by
`scripts/measure_kernels.py` (Cortex-M4F under QEMU, the export's flags) within a flash budget.

The table (`kernel_table.json`) lists, per measured shape, each variant's instructions per call
and text bytes. A shape not in it takes the best variant of the nearest measured shape (in log
n_in, log n_out), narrowed to fit the layer.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

from .kernels import Variant

TABLE_PATH = Path(__file__).with_name("kernel_table.json")
TEXT_BUDGET = 1024
"""Most bytes of code one layer's kernel may take (the weights come on top)."""


@functools.lru_cache(maxsize=1)
def kernel_table() -> dict[tuple[int, int], list[dict[str, int]]]:
    """{(n_in, n_out): [{"block", "unroll", "instructions", "text"}, ...]} as measured."""
    raw = json.loads(TABLE_PATH.read_text())
    return {(int(r["n_in"]), int(r["n_out"])): r["variants"] for r in raw["shapes"]}


def best_measured(rows: list[dict[str, int]], budget: int = TEXT_BUDGET) -> Variant:
    """The variant with the fewest instructions among those within `budget` bytes of text."""
    fit = [r for r in rows if r["text"] <= budget] or rows
    top = min(fit, key=lambda r: (r["instructions"], r["text"]))
    return Variant(int(top["block"]), int(top["unroll"]))


def choose_variant(n_in: int, n_out: int) -> Variant:
    """The measured best variant for this shape (or the nearest measured one's, narrowed)."""
    table = kernel_table()
    if (n_in, n_out) in table:
        return best_measured(table[n_in, n_out])

    def distance(shape: tuple[int, int]) -> float:
        return abs(math.log(shape[0] / n_in)) + abs(math.log(shape[1] / n_out))

    v = best_measured(table[min(table, key=distance)])
    return Variant(min(v.block, n_out), min(v.unroll, n_in))
