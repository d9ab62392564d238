"""Per-inference latency of the exported policy, side by side: torch, onnxruntime, compiled C.

Goal: C <= 1 us per select on this machine; the paper's Python policy took ~33 us.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch
from side_by_side import timed_beside

import csched as c
from csched.export import CPolicy, build_shared, export_onnx, write_c_header
from csched.export.states import verification_states

C_SELECT_GOAL_NS = 1000.0
BATCH = 1000


SHIPPED = Path(__file__).resolve().parents[1] / "models" / "cem.pt"
"""The shipped CEM policy (5-64-64-3 ReLU): the figures docs/export.md quotes."""


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """models/cem.pt as torch scheduler, onnxruntime session and compiled C."""
    out = tmp_path_factory.mktemp("bench_export")
    art = c.load_policy(SHIPPED)
    torch.set_num_threads(1)  # one-sample forwards: threads only add contention
    cp = CPolicy(build_shared(write_c_header(art, out)))
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(
        str(export_onnx(art, out / "p.onnx", raw_state=True)),
        opts,
        providers=["CPUExecutionProvider"],
    )
    states = verification_states(BATCH)[:BATCH]
    return art.scheduler(), sess, cp, states


def _torch_call(sched, s1):
    return lambda: sched(s1)


def _ort_call(sess, s1):
    feed = {"state": s1.astype(np.float32)}
    return lambda: sess.run(["index"], feed)


def test_torch_single_sample(benchmark, setup):
    sched, _, _, states = setup
    benchmark(_torch_call(sched, states[:1]))
    benchmark.extra_info["us_per_inference"] = benchmark.stats.stats.median * 1e6


def test_onnxruntime_single_sample(benchmark, setup):
    _, sess, _, states = setup
    benchmark(_ort_call(sess, states[:1]))
    benchmark.extra_info["us_per_inference"] = benchmark.stats.stats.median * 1e6


def test_c_select_single_ctypes_call(benchmark, setup):
    _, _, cp, states = setup
    benchmark(cp.select, states[0])
    benchmark.extra_info["us_per_inference"] = benchmark.stats.stats.median * 1e6


def test_c_select_batched(benchmark, setup):
    """C per select through one ctypes call per 1000 states, with torch and onnxruntime single
    calls timed in the same rounds (side by side) for the ratios, and the C harness's own clock."""
    sched, sess, cp, states = setup
    single = {"torch": _torch_call(sched, states[:1]), "onnxruntime": _ort_call(sess, states[:1])}
    best_s = timed_beside(benchmark, lambda: cp.select_batch(states), single, rounds=50, number=20)
    c_us = benchmark.stats.stats.min / BATCH * 1e6
    torch_us, ort_us = (best_s[name] * 1e6 for name in single)
    harness_ns = min(cp.bench_ns(states, reps=1) for _ in range(50))  # min: code, not load
    benchmark.extra_info.update(
        c_us_per_select_batched=c_us,
        c_ns_per_select_harness=harness_ns,
        torch_us_single=torch_us,
        onnxruntime_us_single=ort_us,
        torch_over_c=torch_us / c_us,
        onnxruntime_over_c=ort_us / c_us,
    )
    assert harness_ns <= C_SELECT_GOAL_NS, f"C select {harness_ns:.0f} ns > {C_SELECT_GOAL_NS} ns"
    assert c_us < ort_us < torch_us, (c_us, ort_us, torch_us)
