"""Ratios that hold on a busy machine: the compared calls are timed in the same rounds as the
benchmarked one, interleaved, so a load spike slows both sides alike."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any


def timed_beside(
    benchmark: Any,
    target: Callable[[], object],
    beside: dict[str, Callable[[], object]],
    rounds: int,
    number: int = 1,
    warmup_rounds: int = 0,
) -> dict[str, float]:
    """Benchmark `target` for `rounds` rounds; before each, time `number` calls of every
    `beside` function. Returns the fastest per-call seconds of each `beside` function (compare
    with `benchmark.stats.stats.min`, the target's fastest round)."""
    best = dict.fromkeys(beside, math.inf)

    def time_the_others() -> None:
        for name, fn in beside.items():
            t0 = time.perf_counter()
            for _ in range(number):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / number)

    benchmark.pedantic(
        target, setup=time_the_others, rounds=rounds, iterations=1, warmup_rounds=warmup_rounds
    )
    return best
