"""The SIL's memory does not grow with the trajectories: the pure-simulation reference runs in
chunks yet equals one rollout, the quantisation study likewise, and the report keeps summaries
(of at most `max_episodes` episodes) while its totals cover every episode."""

from __future__ import annotations

import uuid

import numpy as np
import pytest

import csched as c
from csched.firmware_sim import FirmwareConfig, SilOptions, run_sil
from csched.firmware_sim.compare import quantisation_cost, reference_episodes
from csched.runtime.can import QuantisedScheduler, make_config


def test_the_chunked_reference_equals_one_rollout(policy_file):
    art = c.load_policy(policy_file)
    ics = c.benchmark_ics(70)
    full = c.rollout(ics, art.scheduler(), 60, art.plant, art.gains)
    costs = c.raw_costs(full)
    episodes = list(reference_episodes(art, ics, 60, chunk=16))
    assert len(episodes) == 70
    for i, ep in enumerate(episodes):
        assert np.array_equal(ep.indices, full.indices[i, : full.length[i]])
        assert ep.failed == full.failed[i] and ep.cost == costs[i]


def test_the_chunked_quantisation_study_equals_the_whole(policy_file, monkeypatch):
    from csched.firmware_sim import compare

    art = c.load_policy(policy_file)
    ics = c.benchmark_ics(40)
    whole = quantisation_cost(art, ics, 80)
    monkeypatch.setattr(compare, "CHUNK", 7)
    chunked = quantisation_cost(art, ics, 80)
    assert chunked["decisions"] == whole["decisions"] > 0
    assert chunked["decision_flips"] == whole["decision_flips"]
    assert chunked["episodes_changed"] == whole["episodes_changed"]
    for name in ("float", "frames"):
        assert chunked[name]["failures"] == whole[name]["failures"]
        assert chunked[name]["mean_cost"] == pytest.approx(whole[name]["mean_cost"], rel=1e-12)


def test_the_report_lists_at_most_max_episodes_and_counts_them_all(policy_file):
    opts = SilOptions(
        make_config("virtual", f"test-{uuid.uuid4().hex}"),
        firmware=FirmwareConfig(steps=20),
        max_episodes=2,
        keep_trajectories=True,
    )
    report = run_sil(policy_file, c.benchmark_ics(5), opts)
    d = report.to_dict()
    assert d["complete"] and d["episodes"] == 5 and d["per_episode_omitted"] == 3
    assert [e["episode"] for e in d["per_episode"]] == [0, 1] and len(report.records) == 2
    assert d["agreement_with_sim"]["episodes"] == 5
    art = c.load_policy(policy_file)
    quantised = c.rollout(c.benchmark_ics(5), QuantisedScheduler(art.scheduler()), 20)
    assert d["frames"]["sent"] == int(quantised.length.sum())  # every episode's frames


def test_mean_j_equals_csched_eval_for_an_exact_run():
    """SIL's mean J carries the benchmark's failure penalty: on ICs where every SIL episode is
    exact it is csched-eval's mean J on the same ICs (IC 0 fails for dagger.pt: the penalty counts)."""
    from pathlib import Path

    from csched.evaluation import evaluate_scheduler, load_scheduler

    policy = Path(__file__).resolve().parents[1] / "models" / "dagger.pt"
    ics = c.benchmark_ics()[:4]
    report = run_sil(policy, ics, SilOptions(make_config("virtual", f"t-{uuid.uuid4().hex}")))
    a = report.to_dict()["agreement_with_sim"]
    assert a["exact"] == 4 and report.totals["failures"] >= 1
    evaluated = evaluate_scheduler(load_scheduler(str(policy)), ics, progress=False, timing=False)
    assert a["mean_cost"] == pytest.approx(evaluated.summary.mean_cost, rel=1e-9)
