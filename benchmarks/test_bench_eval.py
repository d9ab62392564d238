"""Evaluation speed: the 350-IC benchmark in one vectorised rollout vs one IC at a time, the
streaming evaluation's time per episode on a 10x larger set vs the 350-IC run, and a
trained-size policy's single-state call against the 10 ms control period (paper: < 1 %)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from side_by_side import timed_beside

import csched as c
from csched.evaluation import eval_time_us, evaluate_scheduler

LOOP_ICS = 10  # the per-IC loop is timed on a subset and scaled to 350
LARGE_ICS = 3_500  # four chunks of the streaming evaluation


def test_benchmark_rollout_vectorised_vs_per_ic(benchmark):
    ics = c.benchmark_ics()
    sched = c.PreferenceScheduler()

    def per_ic_loop() -> None:
        for i in range(LOOP_ICS):
            c.rollout(ics[i : i + 1], sched)

    best_s = timed_beside(
        benchmark, lambda: c.rollout(ics, sched), {"loop": per_ic_loop}, rounds=3, warmup_rounds=1
    )
    vectorised_s = benchmark.stats.stats.min
    loop_s = best_s["loop"] / LOOP_ICS * len(ics)
    ratio = loop_s / vectorised_s
    benchmark.extra_info.update(
        vectorised_s=round(vectorised_s, 3), per_ic_loop_s=round(loop_s, 2), speedup=round(ratio, 1)
    )
    print(
        f"\n350 ICs vectorised: {vectorised_s:.2f} s; one IC at a time: {loop_s:.1f} s; {ratio:.0f}x"
    )
    assert ratio >= 20, f"vectorised benchmark only {ratio:.1f}x faster than one IC at a time"


def _streaming(n: int) -> Callable[[], object]:
    """A streaming evaluation of n benchmark-box ICs (made beforehand: not timed)."""
    ics = c.box_ics(n, 5)
    return lambda: evaluate_scheduler(c.PreferenceScheduler(), ics, timing=False, progress=False)


def test_streaming_time_per_episode_vs_the_350_ic_run(benchmark):
    """The 10x larger set and the 350-IC run timed in the same rounds (side by side)."""
    best_s = timed_beside(
        benchmark, _streaming(LARGE_ICS), {"350": _streaming(c.BENCHMARK_N)}, rounds=2
    )
    small_s = best_s["350"] / c.BENCHMARK_N
    large_s = benchmark.stats.stats.min / LARGE_ICS
    ratio = large_s / small_s
    benchmark.extra_info.update(
        ms_per_episode_350=round(1e3 * small_s, 3),
        ms_per_episode_large=round(1e3 * large_s, 3),
        ratio=round(ratio, 2),
    )
    print(
        f"\nstreaming: {1e3 * small_s:.2f} ms/episode at 350 ICs, "
        f"{1e3 * large_s:.2f} at {LARGE_ICS}; ratio {ratio:.2f}"
    )
    assert ratio <= 1.2, f"time per episode {ratio:.2f}x the 350-IC run's"


def test_policy_call_share_of_the_period(benchmark):
    torch.manual_seed(0)
    sched = c.PolicyScheduler(c.SchedulerPolicy())
    state = c.benchmark_ics(1)
    benchmark.pedantic(sched, args=(state,), rounds=300, iterations=1, warmup_rounds=10)
    median_us = benchmark.stats.stats.median * 1e6
    period_us = c.DEFAULT_PLANT.period * 1e6
    benchmark.extra_info.update(
        median_us=round(median_us, 1), share_of_period_pct=round(100 * median_us / period_us, 2)
    )
    print(f"\npolicy call: {median_us:.0f} µs = {100 * median_us / period_us:.2f} % of the period")
    assert median_us < 0.05 * period_us, f"policy call {median_us:.0f} µs, over 5 % of the period"
    assert np.asarray(sched(state)).shape == (1,)


def test_eval_time_us_reports_the_call_pytest_benchmark_times(benchmark):
    """csched-eval's us/call figure (`eval_time_us`, in the rounds' setup) against
    pytest-benchmark's timing of the same single-state call, side by side."""
    sched, states = c.PreferenceScheduler(), c.benchmark_ics(10)
    reported: list[float] = []
    benchmark.pedantic(
        sched,
        args=(states[:1],),
        setup=lambda: reported.append(eval_time_us(sched, states, calls=20)),
        rounds=30,
        iterations=1,
    )
    timed_us = benchmark.stats.stats.median * 1e6
    figure_us = float(np.median(reported))
    benchmark.extra_info.update(eval_time_us=round(figure_us, 2), timed_us=round(timed_us, 2))
    assert 0.5 < figure_us / timed_us < 2.0, (figure_us, timed_us)
