"""Paired comparison of two schedulers run on the same ICs: which ICs one holds and the other
loses, McNemar's exact test on those, and a bootstrap CI of the mean J difference over ICs.

Two schedulers' failure counts on one IC set differ partly by chance; on the same ICs the
question is narrower and sharper: of the ICs where exactly one of them fails, does one side win
more often than a fair coin would give (McNemar's exact test: a binomial test of the discordant
pairs at p = 1/2)? The J difference is resampled by IC (the pairs stay together).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from csched.metrics import format_mean_ci

BOOTSTRAP_SAMPLES = 10_000
BOOTSTRAP_SEED = 0
"""The resampling is seeded, so a report's interval is the same on every run."""
BOOTSTRAP_MAX_ICS = 20_000
"""Above this many ICs the interval is the normal one (mean ± 1.96 standard errors): there the
two agree, and resampling N ICs 10 000 times would take minutes."""
_BLOCK_VALUES = 4_000_000
"""Resampled indices drawn at once (32 MB)."""


@dataclass(frozen=True)
class PairedComparison:
    """Scheduler `a` against `b` on the same `episodes` ICs.

    `a_only` counts the ICs `a` holds and `b` loses, `b_only` the reverse; `p_value` is McNemar's
    exact two-sided p on those discordant ICs (1.0 when there are none); `j_diff` is mean J of
    `a` minus mean J of `b` (negative: `a` is cheaper) with its paired bootstrap 95 % CI.
    """

    a: str
    b: str
    episodes: int
    a_only: int
    b_only: int
    both_failed: int
    p_value: float
    j_diff: float
    j_diff_ci95: tuple[float, float]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self) | {"j_diff_ci95": list(self.j_diff_ci95)}


def mcnemar_exact(a_only: int, b_only: int) -> float:
    """Two-sided exact p-value of McNemar's test from the two discordant counts."""
    if a_only + b_only == 0:
        return 1.0
    from scipy.stats import binomtest  # seconds to import: only when a test is asked for

    return float(binomtest(a_only, a_only + b_only, 0.5).pvalue)


def bootstrap_mean_ci(
    diff: np.ndarray, samples: int = BOOTSTRAP_SAMPLES, seed: int = BOOTSTRAP_SEED
) -> tuple[float, float]:
    """Percentile 95 % interval of the mean of `diff`, resampling its entries with replacement
    (the normal interval above `BOOTSTRAP_MAX_ICS` entries)."""
    n = diff.size
    if n > BOOTSTRAP_MAX_ICS:
        half = 1.96 * float(diff.std(ddof=1)) / np.sqrt(n)
        return float(diff.mean()) - half, float(diff.mean()) + half
    rng = np.random.default_rng(seed)
    means = np.empty(samples)
    block = max(1, _BLOCK_VALUES // max(n, 1))
    for start in range(0, samples, block):
        stop = min(samples, start + block)
        means[start:stop] = diff[rng.integers(0, n, size=(stop - start, n))].mean(axis=1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(lo), float(hi)


def compare_pair(
    a: str,
    failed_a: np.ndarray,
    cost_a: np.ndarray,
    b: str,
    failed_b: np.ndarray,
    cost_b: np.ndarray,
    samples: int = BOOTSTRAP_SAMPLES,
) -> PairedComparison:
    """`a` against `b` from their per-IC outcomes and costs J (with each one's failure penalty),
    row i of each being the same IC."""
    failed_a, failed_b = np.asarray(failed_a, dtype=bool), np.asarray(failed_b, dtype=bool)
    if failed_a.shape != failed_b.shape or failed_a.size == 0:
        raise ValueError(f"{a} and {b} must be run on the same, non-empty IC set")
    a_only = int((~failed_a & failed_b).sum())
    b_only = int((failed_a & ~failed_b).sum())
    diff = np.asarray(cost_a, dtype=float) - np.asarray(cost_b, dtype=float)
    return PairedComparison(
        a,
        b,
        int(failed_a.size),
        a_only,
        b_only,
        int((failed_a & failed_b).sum()),
        mcnemar_exact(a_only, b_only),
        float(diff.mean()),
        bootstrap_mean_ci(diff, samples),
    )


def compare_all(
    runs: Sequence[tuple[str, np.ndarray, np.ndarray]], samples: int = BOOTSTRAP_SAMPLES
) -> list[PairedComparison]:
    """Every pair of `(name, failed, cost)` runs on the same ICs, in the order given."""
    return [
        compare_pair(*first, *second, samples=samples)
        for first, second in itertools.combinations(runs, 2)
    ]


def format_comparisons(comparisons: Sequence[PairedComparison]) -> str:
    """One line a pair: ICs each side alone holds, McNemar's p, the J difference and its CI."""
    head = ["A", "B", "A holds, B fails", "B holds, A fails", "McNemar p", "J(A) - J(B) [95% CI]"]
    rows = [head]
    for cmp in comparisons:
        lo, hi = cmp.j_diff_ci95
        rows.append(
            [
                cmp.a,
                cmp.b,
                str(cmp.a_only),
                str(cmp.b_only),
                f"{cmp.p_value:.3g}",
                format_mean_ci(cmp.j_diff, lo, hi, signed=True),
            ]
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = [
        "  ".join(
            v.ljust(w) if i < 2 else v.rjust(w)
            for i, (v, w) in enumerate(zip(row, widths, strict=True))
        )
        for row in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append(
        "Paired over the same ICs: McNemar's exact test on the ICs only one side holds; the J "
        f"difference's CI resamples ICs ({BOOTSTRAP_SAMPLES} bootstrap samples, seeded)."
    )
    return "\n".join(lines)
