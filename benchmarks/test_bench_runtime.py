"""Runtime latency gates: per-call inference of every backend and one full tick, against the 10 ms
period, plus the ordering C < onnxruntime < torch measured side by side in the same run.

Gates are set so noise cannot trip them. Each round runs its states in REPEATS passes and a
state's sample is the fastest of its REPEATS calls: a preemption, a stolen vCPU slice or a burst
of load on the other core delays the calls of one stretch of time, not those of three passes
milliseconds apart, while a slower implementation slows all of them. The gated p99 is over those
samples (the input-dependent tail of the cost); the raw wall-clock p99 and max of every call
are reported beside it. The ordering compares medians of interleaved rounds.
pytest-benchmark has no percentiles (pytest-benchmark#92), so the figures come from
`csched.runtime.percentiles_us`; its own table shows one round (100 states) per row.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
import torch

import csched as c
from csched.runtime import RealtimeOptions, make_backend, percentiles_us, realtime_session

PERIOD_NS = round(c.DEFAULT_PLANT.period * 1e9)
INFERENCE_BUDGET_NS = {"c": PERIOD_NS // 100, "onnx": PERIOD_NS // 100, "torch": PERIOD_NS // 10}
"""p99 per `select` call: under 1 % of the control period for the deployment backends (C,
onnxruntime); torch, the development backend, within the 10 % its whole tick is allowed."""
TICK_BUDGET_NS = {"c": PERIOD_NS // 100, "onnx": PERIOD_NS // 10, "torch": PERIOD_NS // 10}
"""One full tick (observe + select + controller force) stays under 1 % of the period with the C
backend, under 10 % with the others."""
ROUNDS, PER_ROUND, REPEATS, WARM_CALLS = 30, 100, 3, 5
ORDER = ("c", "onnx", "torch")
"""Expected from fastest to slowest."""


@pytest.fixture(scope="module")
def artifact() -> c.PolicyArtifact:
    """A seeded 5-64-64-3 policy: the paper's architecture, so the cost is a trained one's."""
    torch.manual_seed(0)
    return c.PolicyArtifact(c.SchedulerPolicy(), trainer={"algorithm": "bench-seeded"})


@pytest.fixture(scope="module")
def backends(artifact, tmp_path_factory) -> dict:
    if shutil.which("gcc") is None:
        pytest.skip("needs gcc (apt install gcc)")
    work = tmp_path_factory.mktemp("runtime-bench")
    return {
        name: make_backend(name, artifact, **({} if name == "torch" else {"work_dir": work}))
        for name in ORDER
    }


@pytest.fixture(scope="module")
def states() -> list[np.ndarray]:
    """The first PER_ROUND benchmark initial conditions, one (4,) row per call."""
    return list(c.benchmark_ics()[:PER_ROUND])


def timed_round(call: Callable[[np.ndarray], object], states: list, sink: list) -> None:
    """Append the round's samples (ns) to `sink`: row 0 the fastest of REPEATS calls per state,
    rows 1.. every call's own time, one row per pass over the states."""
    clock = time.perf_counter_ns
    for s in states[:WARM_CALLS]:  # the first calls after pytest-benchmark's bookkeeping are cold
        call(s)
    out = np.empty((REPEATS + 1, len(states)), np.int64)
    for r in range(1, REPEATS + 1):  # passes over all states: a state's calls are a pass apart
        for i, s in enumerate(states):
            t0 = clock()
            call(s)
            out[r, i] = clock() - t0
    out[0] = out[1:].min(axis=0)
    sink.append(out)


@dataclass
class Latency:
    """Per-state samples by round, in ns (see `timed_round`)."""

    rounds: list[np.ndarray]

    def _row(self, row: slice | int) -> np.ndarray:
        return np.concatenate([r[row].ravel() for r in self.rounds])

    @property
    def p50_us(self) -> float:
        """Median of every call."""
        return percentiles_us(self._row(slice(1, None)))["p50"]

    @property
    def p99_us(self) -> float:
        """p99 over states of the fastest of REPEATS calls: what the gates use."""
        return percentiles_us(self._row(0))["p99"]

    def extra(self) -> dict[str, float]:
        every = percentiles_us(self._row(slice(1, None)))
        return {
            "calls": int(self._row(slice(1, None)).size),
            "p50_us": round(every["p50"], 2),
            "p99_gated_us": round(self.p99_us, 2),
            "p99_every_call_us": round(every["p99"], 2),
            "max_every_call_us": round(every["max"], 2),
        }


def measure(benchmark, call: Callable, states: list) -> Latency:
    """Warm up, then ROUNDS timed rounds through pytest-benchmark (or directly when disabled),
    with the garbage collector frozen and off, as FixedStepLoop runs by default."""
    for s in states[:50]:
        call(s)
    sink: list[np.ndarray] = []
    with realtime_session(RealtimeOptions(gc_freeze=True)):
        benchmark.pedantic(timed_round, args=(call, states, sink), rounds=ROUNDS, iterations=1)
        while len(sink) < ROUNDS:  # benchmarking disabled (xdist, --benchmark-disable)
            timed_round(call, states, sink)
    return Latency(sink)


def _tick(name: str, backend) -> Callable[[np.ndarray], float]:
    """observe + select + force as the runtime's plant loop runs it: the backend, then the core's
    single-state force (the compiled kernel)."""

    def tick(s: np.ndarray) -> float:
        return c.controller_force_one(s, backend.select(s))

    return tick


@pytest.mark.parametrize("name", ORDER)
def test_inference_p99_under_one_percent_of_the_period(benchmark, backends, states, latency, name):
    lat = measure(benchmark, backends[name].select, states)
    budget_ns = INFERENCE_BUDGET_NS[name]
    benchmark.extra_info.update(lat.extra() | {"budget_us": budget_ns / 1e3})
    latency.record(f"select[{name}]", lat.p50_us, lat.p99_us)
    assert lat.p99_us * 1e3 < budget_ns, (
        f"{name} select p99 {lat.p99_us:.1f} µs (fastest of 3 per state) exceeds "
        f"{budget_ns / 1e3:g} µs of the {PERIOD_NS / 1e6:g} ms period"
    )


@pytest.mark.parametrize("name", ORDER)
def test_full_tick_p99_under_its_share_of_the_period(benchmark, backends, states, latency, name):
    lat = measure(benchmark, _tick(name, backends[name]), states)
    budget_ns = TICK_BUDGET_NS[name]
    benchmark.extra_info.update(lat.extra() | {"budget_us": budget_ns / 1e3})
    latency.record(f"tick[{name}]", lat.p50_us, lat.p99_us)
    assert lat.p99_us * 1e3 < budget_ns, (
        f"{name} tick p99 {lat.p99_us:.1f} µs (fastest of 3 per state) exceeds "
        f"{100 * budget_ns / PERIOD_NS:g} % of the period ({budget_ns / 1e3:g} µs)"
    )


def test_backend_ordering_c_then_onnx_then_torch(benchmark, backends, states):
    sinks: dict[str, list[np.ndarray]] = {name: [] for name in ORDER}

    def interleaved() -> None:
        for name in ORDER:
            timed_round(backends[name].select, states, sinks[name])

    for name in ORDER:
        for s in states[:50]:
            backends[name].select(s)
    with realtime_session(RealtimeOptions(gc_freeze=True)):
        benchmark.pedantic(interleaved, rounds=10, iterations=1)
        while len(sinks["c"]) < 10:
            interleaved()
    medians = {name: Latency(sinks[name]).p50_us for name in ORDER}
    benchmark.extra_info.update({f"{name}_p50_us": round(v, 2) for name, v in medians.items()})
    assert medians["c"] < medians["onnx"] < medians["torch"], (
        f"expected C < onnxruntime < torch per call, measured medians (µs): {medians}"
    )
