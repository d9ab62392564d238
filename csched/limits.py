"""The sizes a policy or CSNN file may hold, and the parameter counts they bound (no torch, so a
trainer checks a config's widths against them before anything is imported or allocated)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

MAX_HIDDEN_LAYERS = 8
MAX_WIDTH = 4096
MAX_PARAMETERS = 1_000_000
"""Weights and biases of the whole file (all nets of a CSNN file together)."""
MAX_METADATA_INT = 2**63 - 1
"""The largest integer a file's metadata holds (signed 64-bit: a training seed, a count)."""


def parameter_count(sizes: Sequence[int]) -> int:
    """Weights and biases of an MLP with these layer sizes."""
    return sum(a * b + b for a, b in itertools.pairwise(sizes))


def net_parameter_count(hidden: int) -> int:
    """Weights and biases of one CSNN CostToGoNet of this width (the scale buffer not counted)."""
    return (4 * hidden + hidden) + (hidden * hidden + hidden) + (hidden + 1) + (4 + 1)
