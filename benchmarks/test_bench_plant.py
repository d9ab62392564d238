"""Batched plant throughput: N = 1000 envs in one vectorised control step vs one env at a time."""

import time

import numpy as np

import csched as c

N = 1000
LOOP_ENVS = 100  # the per-env loop is timed on a subset and scaled to N


def control_step(states: np.ndarray, index: np.ndarray) -> np.ndarray:
    """One 10 ms control period: controller force for each state's index, then the plant."""
    return c.step(states, c.controller_force(states, index))


def test_batched_vs_one_env_at_a_time(benchmark):
    rng = np.random.default_rng(0)
    states = c.benchmark_ics(N)
    index = rng.integers(0, 3, N)
    benchmark.pedantic(control_step, args=(states, index), rounds=50, iterations=1, warmup_rounds=3)
    batched_s = benchmark.stats.stats.median

    loops = []
    for _ in range(5):
        t0 = time.perf_counter()
        for i in range(LOOP_ENVS):
            control_step(states[i : i + 1], index[i : i + 1])
        loops.append((time.perf_counter() - t0) / LOOP_ENVS * N)
    loop_s = float(np.median(loops))

    ratio = loop_s / batched_s
    benchmark.extra_info.update(
        batched_env_steps_per_s=round(N / batched_s),
        loop_env_steps_per_s=round(N / loop_s),
        speedup=round(ratio, 1),
    )
    print(
        f"\nbatched: {N / batched_s:,.0f} env-steps/s; one at a time: {N / loop_s:,.0f}; {ratio:.0f}x"
    )
    assert ratio >= 100, f"batched plant only {ratio:.0f}x faster than the per-env loop (goal 100x)"
