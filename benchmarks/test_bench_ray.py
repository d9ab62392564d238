"""The cost of Ray for ES population evaluation: one paper-size CEM generation (population 100 x
10 ICs x 500 steps) in-process, on 1 Ray actor and on 2, side by side in one run on a local
instance on this 2-core machine (loopback, no dashboard), plus the round trip of an empty task.

Figures: the ratio of each Ray generation to the in-process one, the overhead per task
(Ray with 1 worker minus in-process: shipping the 100 x 4 675 weights and the result back),
and the empty-task round trip. docs/sweep.md projects the paper-scale comparison from them."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
import torch

import csched as c
from csched import kernel
from csched.evaluation.ray_executor import connect, ray_module
from csched.trainer.cem import CEM
from csched.trainer.population import PopulationEvaluator, get_flat
from csched.trainer.ray_pool import RayPool
from csched.trainer.sections import ESSettings

POP, ICS, STEPS = 100, 10, 500
ROUNDS = 3
OVERHEAD_GATE_MS = 250.0
"""Ray's added time per generation task stays under this (a generation takes about a second)."""
EMPTY_TASKS = 50


@pytest.fixture(scope="module")
def ray_session():
    # 3 logical CPUs: the 1-actor and the 2-actor pools live side by side (an actor holds its
    # CPU while idle); at most 2 actors compute at once, on the 2 cores
    session = connect(num_cpus=3)
    yield session
    session.close()


def _generation() -> tuple[np.ndarray, np.ndarray, dict]:
    torch.manual_seed(0)
    policy = c.SchedulerPolicy()
    solutions = CEM(get_flat(policy), ESSettings(popsize=POP, std0=0.3), seed=0).ask()
    ics = c.radius_ics(ICS, 0.1, np.random.default_rng(0))  # small ICs: episodes run 500 steps
    return solutions, ics, policy.architecture


def _empty_round_trip_ms() -> float:
    """Median wall time of a task that does nothing on a warm actor (Ray's floor per task)."""
    pool = RayPool(1)
    try:
        pool.submit(int, 0).result()
        times = []
        for _ in range(EMPTY_TASKS):
            t0 = time.perf_counter()
            pool.submit(int, 0).result()
            times.append(time.perf_counter() - t0)
    finally:
        pool.shutdown()
    return 1000.0 * float(np.median(times))


def test_population_evaluation_in_process_vs_ray(benchmark, ray_session):
    torch.set_num_threads(1)
    kernel.warm_up()
    solutions, ics, arch = _generation()
    evaluators = {
        "in-process": PopulationEvaluator(arch),
        "ray-1": PopulationEvaluator(arch, workers=1, executor="ray"),
        "ray-2": PopulationEvaluator(arch, workers=2, executor="ray"),
    }
    wall: dict[str, list[float]] = {k: [] for k in evaluators}
    results = {}
    try:
        for name, evaluate in evaluators.items():  # warm-up: actor start, imports, JIT cache
            results[name] = evaluate(solutions, ics, STEPS, 0.1)

        def side_by_side() -> None:  # interleaved, so every variant sees the same machine
            for name, evaluate in evaluators.items():
                t0 = time.perf_counter()
                evaluate(solutions, ics, STEPS, 0.1)
                wall[name].append(time.perf_counter() - t0)

        benchmark.pedantic(side_by_side, rounds=ROUNDS, iterations=1)
    finally:
        for evaluate in evaluators.values():
            evaluate.close()
    empty_ms = _empty_round_trip_ms()
    for name in ("ray-1", "ray-2"):
        assert np.array_equal(results[name].fitness, results["in-process"].fitness), name
    best = {k: min(v) for k, v in wall.items()}
    base = best["in-process"]
    overhead_ms = 1000.0 * (best["ray-1"] - base)
    load = round(os.getloadavg()[0], 2)
    benchmark.extra_info.update(
        in_process_s=round(base, 3),
        ray1_s=round(best["ray-1"], 3),
        ray2_s=round(best["ray-2"], 3),
        ray1_ratio=round(best["ray-1"] / base, 3),
        ray2_ratio=round(best["ray-2"] / base, 3),
        overhead_per_task_ms=round(overhead_ms, 1),
        empty_task_ms=round(empty_ms, 2),
        load_average=load,
    )
    print(
        f"\nCEM generation ({POP} x {ICS} ICs x {STEPS} steps): in-process {base:.3f} s, "
        f"Ray 1 worker {best['ray-1']:.3f} s ({best['ray-1'] / base:.2f}x), "
        f"Ray 2 workers {best['ray-2']:.3f} s ({best['ray-2'] / base:.2f}x); "
        f"overhead {overhead_ms:.0f} ms a task, empty task {empty_ms:.1f} ms (load {load})"
    )
    assert overhead_ms < OVERHEAD_GATE_MS, f"Ray adds {overhead_ms:.0f} ms a generation task"
    assert ray_module().is_initialized()
