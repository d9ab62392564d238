"""Evaluation speed: the 350-IC benchmark in one vectorised rollout vs one IC at a time, and a
trained-size policy's single-state call against the 10 ms control period (paper: < 1 %)."""

from __future__ import annotations

import time

import numpy as np
import torch

import csched as c

LOOP_ICS = 10  # the per-IC loop is timed on a subset and scaled to 350


def test_benchmark_rollout_vectorised_vs_per_ic(benchmark):
    ics = c.benchmark_ics()
    sched = c.PreferenceScheduler()
    benchmark.pedantic(c.rollout, args=(ics, sched), rounds=3, iterations=1, warmup_rounds=1)
    vectorised_s = benchmark.stats.stats.median
    t0 = time.perf_counter()
    for i in range(LOOP_ICS):
        c.rollout(ics[i : i + 1], sched)
    loop_s = (time.perf_counter() - t0) / LOOP_ICS * len(ics)
    ratio = loop_s / vectorised_s
    benchmark.extra_info.update(
        vectorised_s=round(vectorised_s, 3), per_ic_loop_s=round(loop_s, 2), speedup=round(ratio, 1)
    )
    print(
        f"\n350 ICs vectorised: {vectorised_s:.2f} s; one IC at a time: {loop_s:.1f} s; {ratio:.0f}x"
    )
    assert ratio >= 20, f"vectorised benchmark only {ratio:.1f}x faster than one IC at a time"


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
