"""Noise study and force-pulse scenario: seeded, shared by all schedulers, reported in %."""

from __future__ import annotations

import json

import numpy as np
import pytest

import csched as c
from csched.evaluation import scenarios
from csched.evaluation.cli import main


def test_noise_is_seeded_and_bounded():
    a, b = scenarios.accel_noise(3, seed=4), scenarios.accel_noise(3, seed=4)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (3, 500, 10, 2)
    for axis, amplitude in enumerate(scenarios.NOISE_AMPLITUDE):
        peak = np.abs(a[..., axis]).max()
        assert 0.95 * amplitude < peak <= amplitude  # the full range is used, never exceeded
        assert abs(a[..., axis].mean()) < 0.01 * amplitude  # zero-mean
    assert not np.array_equal(a, scenarios.accel_noise(3, seed=5))


def test_force_pulse_is_one_mid_episode_pulse():
    f = scenarios.force_pulses(200, seed=2)
    assert f.shape == (200, 500)
    assert np.array_equal(f, scenarios.force_pulses(200, seed=2))
    on = f != 0
    assert np.all(on.sum(axis=1) >= 10) and np.all(on.sum(axis=1) <= 30)  # 0.1-0.3 s
    assert np.all(on.argmax(axis=1) == 250)
    peaks = np.abs(f).max(axis=1)
    assert np.all((peaks > 0.0) & (peaks <= 4.0)) and peaks.max() > 3.8 and peaks.min() < 0.2
    np.testing.assert_allclose(np.abs(f).max(axis=1), np.abs(f).sum(axis=1) / on.sum(axis=1))
    assert (f.sum(axis=1) > 0).any() and (f.sum(axis=1) < 0).any()


def test_near_origin_ics_are_a_tenth_of_the_box():
    ics = scenarios.near_origin_ics(50)
    assert np.all(np.abs(ics) <= [0.1, 0.25, 0.05, 0.125])


def _change_pct(
    ics: np.ndarray,
    sched: c.Scheduler,
    f_dist: np.ndarray | None = None,
    accel_noise: np.ndarray | None = None,
) -> float:
    """The cost change % computed apart from the evaluation pipeline: two whole-array rollouts."""
    clean = c.summarize(c.rollout(ics, sched)).mean_cost
    perturbed = c.summarize(c.rollout(ics, sched, f_dist=f_dist, accel_noise=accel_noise)).mean_cost
    return 100.0 * (perturbed - clean) / clean


def test_noise_study_raises_cost_for_every_scheduler():
    ics = scenarios.near_origin_ics(8)
    scheds = [c.ConstantScheduler(c.VF), c.ConstantScheduler(c.LQR)]
    clean, noisy = scenarios.noise_study(scheds, ics, progress=False)
    noise = scenarios.accel_noise(len(ics))
    for sched, q, p in zip(scheds, clean, noisy, strict=True):
        assert q.scheduler == p.scheduler == sched.name
        np.testing.assert_array_equal(q.ics, p.ics)
        change = scenarios.cost_change_pct(q, p)
        assert change == pytest.approx(_change_pct(ics, sched, accel_noise=noise), rel=1e-9)
        assert change > 1.0  # ±10 m/s² noise near the origin costs more than rounding


def test_cli_disturbance_reports_change(tmp_path, capsys):
    out = tmp_path / "d.json"
    argv = ["lqr", "vf", "--disturbance", "--n", "10", "--json", str(out), "-q", "--no-timing"]
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    scen = doc["scenario"]
    assert scen["name"] == "disturbance" and scen["seed"] == scenarios.SCENARIO_SEED
    assert [r["scheduler"] for r in scen["clean"]] == ["lqr", "vf"]
    ics, pulses = c.benchmark_ics(10), scenarios.force_pulses(10, seed=scenarios.SCENARIO_SEED)
    expected = {
        s.name: _change_pct(ics, s, f_dist=pulses)
        for s in (c.ConstantScheduler(c.LQR), c.ConstantScheduler(c.VF))
    }
    assert scen["cost_change_pct"] == pytest.approx(expected, rel=1e-9)
    assert all(v > 0.0 for v in expected.values())  # a pulse never helps these two
    assert "dJ %" in capsys.readouterr().out
