"""One CEM generation (population 100 x 10 ICs x 500 steps, one core) in the batched population
rollout: with the compiled kernel against the numpy plant, side by side, and against the same
episodes evaluated one at a time in a Python loop (a few timed, then scaled)."""

from __future__ import annotations

import os
import time

import numpy as np
import torch

import csched as c
from csched import kernel
from csched.trainer.cem import CEM
from csched.trainer.population import PopulationEvaluator, get_flat, set_flat
from csched.trainer.sections import ESSettings

POP, ICS, STEPS = 100, 10, 500
LOOP_EPISODES = 4
KERNEL_GATE = 2.4
"""The kernel generation is at least this many times faster than the numpy plant's."""


def _generation_inputs() -> tuple[np.ndarray, np.ndarray, dict]:
    torch.manual_seed(0)
    policy = c.SchedulerPolicy()
    solutions = CEM(get_flat(policy), ESSettings(popsize=POP, std0=0.3), seed=0).ask()
    ics = c.radius_ics(ICS, 0.1, np.random.default_rng(0))  # small ICs: episodes run all 500 steps
    return solutions, ics, policy.architecture


def _loop_seconds_per_step(solutions: np.ndarray, ics: np.ndarray) -> float:
    """The authors' way: one episode at a time, a Python loop over its control steps."""
    policy = c.SchedulerPolicy()
    steps, t0 = 0, time.perf_counter()
    for e in range(LOOP_EPISODES):
        sched = c.PolicyScheduler(set_flat(policy, solutions[e]))
        traj = c.rollout(ics[e % ICS][None], sched, steps=STEPS, weights=c.SCHEDULER_WEIGHTS)
        steps += int(traj.length[0])
    return (time.perf_counter() - t0) / steps


def test_cem_generation_batched_vs_python_loop(benchmark):
    torch.set_num_threads(1)
    solutions, ics, arch = _generation_inputs()
    evaluate = PopulationEvaluator(arch)
    result = benchmark.pedantic(
        evaluate, args=(solutions, ics, STEPS, 0.1), rounds=2, iterations=1, warmup_rounds=0
    )
    assert result.fitness.shape == (POP,) and np.isfinite(result.fitness).all()
    batched_gen_s = benchmark.stats.stats.min
    loop_step_s = _loop_seconds_per_step(solutions, ics)
    episodes = POP * ICS
    loop_gen_s = loop_step_s * STEPS * episodes
    speedup = loop_gen_s / batched_gen_s
    benchmark.extra_info.update(
        {
            "population": POP,
            "ics": ICS,
            "steps": STEPS,
            "batched_seconds_per_generation": round(batched_gen_s, 3),
            "batched_ms_per_episode": round(1e3 * batched_gen_s / episodes, 3),
            "loop_ms_per_episode": round(1e3 * loop_step_s * STEPS, 2),
            "loop_seconds_per_generation_scaled": round(loop_gen_s, 1),
            "speedup_per_episode": round(speedup, 1),
        }
    )
    assert speedup >= 40, f"batched generation only {speedup:.1f}x faster than the Python loop"


def test_cem_generation_kernel_vs_numpy_plant(benchmark):
    torch.set_num_threads(1)
    kernel.warm_up()
    solutions, ics, arch = _generation_inputs()
    evaluate = PopulationEvaluator(arch)
    wall: dict[bool, list[float]] = {True: [], False: []}
    cpu: dict[bool, list[float]] = {True: [], False: []}
    results = {}

    def generation(on: bool) -> None:
        with kernel.use_kernel(on):
            w0, c0 = time.perf_counter(), time.thread_time()
            results[on] = evaluate(solutions, ics, STEPS, 0.1)
            cpu[on].append(time.thread_time() - c0)
            wall[on].append(time.perf_counter() - w0)

    def side_by_side() -> None:  # alternate, so both paths see the same machine
        generation(True)
        generation(False)

    benchmark.pedantic(side_by_side, rounds=3, iterations=1)
    kernel_s, numpy_s = min(wall[True]), min(wall[False])
    ratio, cpu_ratio = numpy_s / kernel_s, min(cpu[False]) / min(cpu[True])
    load = round(os.getloadavg()[0], 2)
    np.testing.assert_allclose(results[True].fitness, results[False].fitness, rtol=0, atol=1e-12)
    benchmark.extra_info.update(
        kernel_seconds_per_generation=round(kernel_s, 3),
        numpy_seconds_per_generation=round(numpy_s, 3),
        speedup=round(ratio, 2),
        kernel_cpu_seconds=round(min(cpu[True]), 3),
        numpy_cpu_seconds=round(min(cpu[False]), 3),
        cpu_speedup=round(cpu_ratio, 2),
        load_average=load,
    )
    print(
        f"\nCEM generation: kernel {kernel_s:.3f} s, numpy plant {numpy_s:.3f} s: {ratio:.2f}x "
        f"(CPU time {cpu_ratio:.2f}x; load {load})"
    )
    assert ratio >= KERNEL_GATE, f"kernel generation only {ratio:.2f}x faster than numpy's"
