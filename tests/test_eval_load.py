"""Scheduler specs: built-ins, policy files, CSNN files routed to their loader, foreign files."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

import csched as c
from csched.csnn import CSNNScheduler
from csched.errors import ConfigError, PolicyFileError
from csched.evaluation import eval_time_us, load_scheduler, load_schedulers

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.mark.parametrize(
    ("spec", "name", "index"),
    [
        ("sm", "sm", c.SM),
        ("VF", "vf", c.VF),
        ("lqr", "lqr", c.LQR),
        ("heuristic", "heuristic", None),
    ],
)
def test_builtins(spec, name, index):
    loaded = load_scheduler(spec)
    sched = loaded.scheduler
    assert (loaded.path, loaded.digest) == (None, None)
    assert sched.name == name and sched.action_kind == "index"
    states = c.benchmark_ics()
    picked = sched(states)
    if index is None:  # the hand-made rule, which switches between controllers
        np.testing.assert_array_equal(picked, c.PreferenceScheduler()(states))
        assert len(np.unique(picked)) > 1
    else:  # a single-controller baseline: its one index, in every state
        assert picked.tolist() == [index] * len(states)


def test_policy_file_and_repeated_names(policy_file, force_policy_file):
    loaded = load_schedulers([str(policy_file), str(policy_file), str(force_policy_file)])
    assert [e.path for e in loaded] == [policy_file, policy_file, force_policy_file]
    a, b, f = (e.scheduler for e in loaded)
    assert (a.name, b.name, f.name) == ("policy", "policy-2", "force")
    assert f.action_kind == "force"
    states = c.benchmark_ics(5)
    np.testing.assert_array_equal(a(states), c.load_policy(policy_file).scheduler()(states))


def test_files_carry_their_path_and_the_digest_they_were_loaded_with(tmp_path):
    path = tmp_path / "net.pt"
    shutil.copyfile(MODELS / "csnn.pt", path)
    csnn, cem = load_schedulers([str(path), str(MODELS / "cem.pt")])
    assert (csnn.name, csnn.path, cem.path) == ("net", path, MODELS / "cem.pt")
    assert csnn.digest == c.load_csnn(path).digest
    assert cem.digest == c.load_policy(MODELS / "cem.pt").digest
    assert all(len(e.digest or "") == 64 for e in (csnn, cem)) and csnn.digest != cem.digest


def test_foreign_and_missing(tmp_path):
    foreign = tmp_path / "f.pt"
    torch.save([1, 2, 3], foreign)
    with pytest.raises(PolicyFileError, match="not a csched policy"):
        load_scheduler(str(foreign))
    with pytest.raises(ConfigError, match="neither a built-in"):
        load_scheduler(str(tmp_path / "missing.pt"))
    with pytest.raises(ConfigError, match="at least one"):
        load_schedulers([])


class _Counting:
    """An index scheduler that records the batch shape of every call and every reset."""

    name, action_kind = "counting", "index"

    def __init__(self) -> None:
        self.shapes: list[tuple[int, ...]] = []
        self.resets = 0

    def reset(self) -> None:
        self.resets += 1

    def __call__(self, states: np.ndarray) -> np.ndarray:
        self.shapes.append(states.shape)
        return np.zeros(len(states), dtype=np.int64)


def test_eval_time_times_single_states_after_a_reset_each():
    """What `eval_time_us` times (its figures are benchmarks/test_bench_eval.py's): one warm-up,
    then `calls` single-state calls, each after a reset, as a controller makes them."""
    sched = _Counting()
    us = eval_time_us(sched, c.benchmark_ics(10), calls=20, budget_s=60.0)
    assert sched.shapes == [(1, 4)] * 21 and sched.resets == 21 and us > 0


def test_shipped_csnn_and_cem_load_by_format():
    csnn, cem = (
        e.scheduler for e in load_schedulers([str(MODELS / "csnn.pt"), str(MODELS / "cem.pt")])
    )
    assert isinstance(csnn, CSNNScheduler) and csnn.name == "csnn"
    assert isinstance(cem, c.PolicyScheduler) and cem.name == "cem"
    states = c.benchmark_ics()
    np.testing.assert_array_equal(csnn(states), c.load_csnn(MODELS / "csnn.pt")(states))
    np.testing.assert_array_equal(cem(states), c.load_policy(MODELS / "cem.pt").scheduler()(states))
    for sched in (csnn, cem):  # trained schedulers switch: each picks all three controllers
        assert np.unique(sched(states)).tolist() == [0, 1, 2]
