"""Closed-loop rollouts and benchmark metrics."""

import numpy as np
import pytest
from hostile_files import MODELS

import csched as c
from csched import metrics


@pytest.fixture(scope="module")
def baselines():
    ics = c.benchmark_ics()
    return {i: c.summarize(c.rollout(ics, c.ConstantScheduler(i))) for i in range(3)}


def test_single_controllers_fail_at_the_papers_rates(baselines):
    # sanity check (docs/model.md §8): SM ~80 %, VF ~15 %, LQR ~21 % on the benchmark distribution
    assert baselines[c.SM].fail_rate == pytest.approx(0.80, abs=0.06)
    assert baselines[c.VF].fail_rate == pytest.approx(0.15, abs=0.04)
    assert baselines[c.LQR].fail_rate == pytest.approx(0.21, abs=0.04)
    assert all(s.switches_per_episode == 0 for s in baselines.values())


def test_reference_ic_lqr_falls_vf_survives():
    ic = c.REFERENCE_IC[None]
    assert c.rollout(ic, c.ConstantScheduler(c.LQR)).failed[0]
    assert not c.rollout(ic, c.ConstantScheduler(c.VF)).failed[0]


def test_cost_matches_hand_computation():
    states = np.zeros((2, 4, 4))
    states[:, :, 2] = [[0.1, 0.2, 0.3, 0.4], [0.5, 1.0, 2.0, 2.0]]
    forces = np.array([[1.0, 2.0, 3.0], [1.0, 1.0, 0.0]])
    tr = c.Trajectory(
        states, np.zeros((2, 3), np.int8), forces, np.array([3, 2]), np.array([False, True])
    )
    raw = metrics.raw_costs(tr)
    want0 = (5 * (0.01 + 0.04 + 0.09) + 0.01 * (1 + 4 + 9)) * 0.01 + 5 * 0.16
    want1 = (5 * (0.25 + 1.0) + 0.01 * 2) * 0.01 + 5 * 4.0
    np.testing.assert_allclose(raw, [want0, want1])
    # penalty: max(1000, 10 x median of the non-failed)
    assert metrics.failure_penalty(raw, tr.failed) == 1000.0
    assert metrics.failure_penalty(np.array([200.0, 5.0]), np.array([False, True])) == 2000.0
    s = c.summarize(tr)
    assert s.failures == 1 and s.mean_cost == pytest.approx((want0 + want1 + 1000) / 2)
    assert s.mean_cost_nonfail == pytest.approx(want0)


def test_switches_count_only_steps_run():
    idx = np.array([[0, 0, 1, 2, 2], [1, 0, 1, -1, -1]], np.int8)
    tr = c.Trajectory(
        np.zeros((2, 6, 4)), idx, np.zeros((2, 5)), np.array([5, 3]), np.array([False, True])
    )
    assert metrics.switches(tr).tolist() == [2, 2]


def test_force_policy_rollout_and_returns(force_policy_file):
    sched = c.load_policy(force_policy_file).scheduler()
    tr = c.rollout(c.benchmark_ics(5), sched, steps=20, weights=c.FORCE_WEIGHTS)
    assert np.all(tr.indices == -1) and np.all(np.abs(tr.forces) <= 4.0)
    assert tr.returns.shape == (5,) and np.all(np.isfinite(tr.returns))


def test_held_choice_keeps_the_running_controller_within_the_margin():
    z = np.array([[0.0, 1.0, 0.9], [0.0, 1.0, 0.5], [2.0, 1.0, 0.0], [0.0, 1.0, 0.9]], np.float32)
    prev = np.array([2, 2, c.NO_INDEX, 7])
    assert c.held_choice(z, prev, 0.25).tolist() == [2, 1, 0, 1]  # gap 0.1 held, 0.5 not
    assert c.held_choice(z, prev, 0.0).tolist() == z.argmax(axis=1).tolist()
    tie = np.array([[1.0, 1.0, 0.0]], np.float32)
    assert c.held_choice(tie, np.array([1]), 0.0).tolist() == [0]  # margin 0 is the argmax


def test_held_choice_compares_in_float32():
    # 1 + 2**-24 rounds to 1 in float32: the gap is 0, below any positive margin
    z = np.array([[1.0 + 2**-24, 1.0, 0.0]])
    assert c.held_choice(z, np.array([1]), 1e-9).tolist() == [1]


def test_a_held_policy_switches_less_and_starts_each_rollout_fresh():
    art = c.load_policy(MODELS / "dagger.pt")
    art.hysteresis = 0.0
    plain = art.scheduler()
    art.hysteresis = 1.0
    held = art.scheduler()
    ics = c.benchmark_ics(40)
    a, b = c.rollout(ics, plain), c.rollout(ics, held)
    assert c.switches(b).sum() < c.switches(a).sum()
    first = b.indices[:, 0]
    assert np.array_equal(first, a.indices[:, 0])  # step 0: no previous, the plain argmax
    again = c.rollout(ics, held)  # the same scheduler: its memory does not leak into new episodes
    assert np.array_equal(again.indices, b.indices)
    held.reset()
    assert held.memory.previous is None
