"""The compiled kernel against the numpy reference: plant, controllers, rewards, rollouts, the
VecEnv simulator and the oracle's candidate simulation, in and beyond the benchmark box, at the
walls, with clipped forces and failing states (max abs difference <= 1e-12)."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import csched as c
from csched import kernel
from csched.errors import ConfigError
from csched.evaluation.oracle import OracleScheduler
from csched.trainer.batch import CartPoleBatch

TOL = 1e-12
SETTINGS = settings(max_examples=200, derandomize=True, deadline=None, database=None)
P = c.DEFAULT_PLANT
ONSET = P.wall_onset * P.x_max


def _axis(low: float, high: float, special: list[float]) -> st.SearchStrategy[float]:
    """Floats over [low, high] (wider than the benchmark box) plus the edges that branch."""
    return st.one_of(
        st.floats(low, high, allow_nan=False), st.sampled_from(special + [-v for v in special])
    )


X = _axis(-3.0, 3.0, [0.0, ONSET, math.nextafter(ONSET, 3.0), P.x_max, 2.2])
DX = _axis(-4.0, 4.0, [0.0, P.v_max, 3.5])
TH = _axis(-4.0, 4.0, [0.0, 0.5, math.pi / 2 - 1e-4, math.pi / 2, P.theta_fail + 1e-9, 3.0])
DTH = _axis(-15.0, 15.0, [0.0, P.dtheta_max, 12.0])
FORCE = _axis(-10.0, 10.0, [0.0, P.f_max, 4.5])
STATE = st.tuples(X, DX, TH, DTH).map(np.array)


def _numpy(fn, *args, **kwargs):
    with kernel.use_kernel(False):
        return fn(*args, **kwargs)


def _random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """States in and beyond the box: a share at the walls, beyond the rate limits, failing."""
    s = rng.uniform([-2.5, -3.5, -2.0, -14.0], [2.5, 3.5, 2.0, 14.0], (n, 4))
    wall = rng.random(n) < 0.2
    s[wall, 0] = rng.choice([-1.0, 1.0], wall.sum()) * rng.uniform(ONSET - 0.01, 2.2, wall.sum())
    return s


class Fixed:
    """A scheduler replaying a per-step (K, N) index or force table."""

    name = "fixed"

    def __init__(self, table: np.ndarray, action_kind: str = "index") -> None:
        self.table, self.action_kind, self.k = table, action_kind, 0

    def __call__(self, states: np.ndarray) -> np.ndarray:
        self.k += 1
        return self.table[self.k - 1]


def _assert_same_trajectory(got: c.Trajectory, want: c.Trajectory) -> None:
    np.testing.assert_allclose(got.states, want.states, rtol=0, atol=TOL)
    np.testing.assert_allclose(got.forces, want.forces, rtol=0, atol=TOL)
    np.testing.assert_array_equal(got.indices, want.indices)
    np.testing.assert_array_equal(got.length, want.length)
    np.testing.assert_array_equal(got.failed, want.failed)
    if want.returns is None:
        assert got.returns is None
    else:
        assert got.returns is not None
        np.testing.assert_allclose(got.returns, want.returns, rtol=0, atol=TOL)


@SETTINGS
@given(STATE, FORCE)
def test_step_one_matches_the_numpy_plant(state, force):
    want = _numpy(c.step_one, state, force)
    got = c.step_one(state, force)
    assert np.abs(got - want).max() <= TOL
    assert np.abs(got - np.array(c.plant.reference_step(tuple(state), force))).max() <= TOL


@SETTINGS
@given(STATE, st.integers(-2, 4))
def test_controller_force_one_matches_the_numpy_controllers(state, index):
    want = float(c.controller_force(state[None], index)[0])
    got = c.controller_force_one(state, index)
    assert abs(got - want) <= TOL
    assert abs(got) <= P.f_max and (got == 0.0 or 0 <= index <= 2)


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.integers(2, 150), st.sampled_from(["index", "force"]))
def test_one_control_step_of_a_batch_matches_numpy(seed, n, kind):
    rng = np.random.default_rng(seed)
    s = _random_states(rng, n)
    if kind == "index":
        table = rng.integers(0, 3, (1, n))
    else:
        table = rng.uniform(-1.5 * P.f_max, 1.5 * P.f_max, (1, n))
    w = c.SCHEDULER_WEIGHTS if kind == "index" else c.FORCE_WEIGHTS
    got = c.rollout(s, Fixed(table, kind), steps=1, weights=w, difficulty=0.7)
    want = _numpy(c.rollout, s, Fixed(table, kind), steps=1, weights=w, difficulty=0.7)
    _assert_same_trajectory(got, want)


@pytest.mark.parametrize("kind", ["index", "force"])
@pytest.mark.parametrize("extras", ["none", "f_dist", "accel_noise", "both"])
def test_rollouts_with_disturbances_noise_and_failures_match_numpy(kind, extras):
    rng = np.random.default_rng(7)
    n, k = 40, 120
    ics = np.concatenate([c.benchmark_ics(n - 2), [[0.0, 0.0, 1.2, 4.0], [1.95, 2.5, 0.3, 1.0]]])
    table = rng.integers(0, 3, (k, n)) if kind == "index" else rng.uniform(-6, 6, (k, n))
    f_dist = rng.uniform(-3, 3, (n, k)) if extras in ("f_dist", "both") else None
    noise = rng.normal(0, 2, (n, k, P.substeps, 2)) if extras in ("accel_noise", "both") else None
    for w in (None, c.SCHEDULER_WEIGHTS, c.FORCE_WEIGHTS):
        args = dict(steps=k, f_dist=f_dist, accel_noise=noise, weights=w, difficulty=0.4)
        got = c.rollout(ics, Fixed(table, kind), **args)
        want = _numpy(c.rollout, ics, Fixed(table, kind), **args)
        _assert_same_trajectory(got, want)
        assert got.failed[-2]  # the falling IC fails in both


def test_shipped_schedulers_give_identical_benchmark_trajectories():
    ics = c.benchmark_ics(120)
    for sched in (c.ConstantScheduler(c.SM), c.ConstantScheduler(c.LQR), c.PreferenceScheduler()):
        got = c.rollout(ics, sched, weights=c.SCHEDULER_WEIGHTS)
        want = _numpy(c.rollout, ics, sched, weights=c.SCHEDULER_WEIGHTS)
        _assert_same_trajectory(got, want)
        np.testing.assert_array_equal(got.states, want.states)  # the plant is bit-exact here


def test_other_plant_and_gains_are_honoured():
    heavy = dataclasses.replace(P, M=0.8, f_max=6.0, substeps=4, wall_onset=0.9, dt=2.5e-3)
    gains = dataclasses.replace(c.ControllerGains(), lqr=(-3.0, -4.0, -28.0, -5.0), sm_phi=0.3)
    ics = c.benchmark_ics(30)
    for i in range(3):
        args = dict(plant=heavy, gains=gains, weights=c.SCHEDULER_WEIGHTS)
        got = c.rollout(ics, c.ConstantScheduler(i), **args)
        want = _numpy(c.rollout, ics, c.ConstantScheduler(i), **args)
        _assert_same_trajectory(got, want)
    s = ics[3]
    assert np.abs(c.step_one(s, 5.0, heavy) - _numpy(c.step_one, s, 5.0, heavy)).max() <= TOL
    assert (
        abs(
            c.controller_force_one(s, 2, gains, heavy)
            - _numpy(c.controller_force_one, s, 2, gains, heavy)
        )
        <= TOL
    )


@pytest.mark.parametrize("kind", ["index", "force"])
def test_vecenv_simulator_matches_numpy(kind):
    a, b = CartPoleBatch(48, kind, 0.8, seed=3), CartPoleBatch(48, kind, 0.8, seed=3)
    a.reset(), b.reset()
    a.set_difficulty(0.5, np.arange(10))
    b.set_difficulty(0.5, np.arange(10))
    rng = np.random.default_rng(1)
    for _ in range(250):
        act = rng.integers(0, 3, 48) if kind == "index" else rng.uniform(-1.5, 1.5, 48)
        got, want = a.step(act), _numpy(b.step, act)
        for field in ("obs", "terminated", "truncated", "force", "index"):
            np.testing.assert_array_equal(getattr(got, field), getattr(want, field))
        np.testing.assert_allclose(got.states, want.states, rtol=0, atol=TOL)
        np.testing.assert_allclose(got.reward, want.reward, rtol=0, atol=TOL)
        done = got.terminated | got.truncated
        if done.any():
            a.reset(done), b.reset(done)


def test_vecenv_refuses_a_bad_index_and_changes_nothing():
    env = CartPoleBatch(4, "index", seed=0)
    env.reset()
    before = env.states.copy()
    with pytest.raises(ConfigError, match="controller indices"):
        env.step(np.array([0, 1, 3, 2]))
    np.testing.assert_array_equal(env.states, before)
    assert np.isnan(env.v_prev).all()


def test_oracle_candidate_simulation_matches_numpy():
    oracle = OracleScheduler(progress=False)
    n_cand = len(oracle.candidates)
    states = np.concatenate([c.benchmark_ics(12), _random_states(np.random.default_rng(2), 4)])
    s = np.repeat(states, n_cand, axis=0)
    cand = np.tile(np.arange(n_cand), len(states))
    for steps in (1, 37, 300):
        got = oracle.simulate(s, cand, steps)
        want = _numpy(oracle.simulate, s, cand, steps)
        assert np.abs(got - want).max() <= TOL
    assert (got >= 1e12 - 300).any() and (got < 1e3).any()  # failing and surviving plans


def test_oracle_plans_the_same_with_and_without_the_kernel():
    short = dataclasses.replace(P, episode_steps=120)
    ics = c.benchmark_ics(6, seed=11)
    got = c.rollout(ics, OracleScheduler(replan=20, holds=2, plant=short, progress=False))
    want = _numpy(c.rollout, ics, OracleScheduler(replan=20, holds=2, plant=short, progress=False))
    _assert_same_trajectory(got, want)


def test_single_state_input_errors():
    for fn in (c.step_one, lambda s, f: _numpy(c.step_one, s, f)):
        with pytest.raises(c.InputError, match="NaN"):
            fn([0.0, 0.0, math.inf, 0.0], 1.0)
        with pytest.raises(c.InputError, match="shape"):
            fn([0.0, 0.0, 0.0], 1.0)
    assert math.isnan(c.controller_force_one([0.0, math.nan, 0.0, 0.0], c.LQR))
    assert c.controller_force_one([0.0, math.nan, 0.0, 0.0], 5) == 0.0


def test_the_switch():
    assert kernel.enabled()
    with kernel.use_kernel(False):
        assert not kernel.enabled()
        with kernel.use_kernel(True):
            assert kernel.enabled()
        assert not kernel.enabled()
    assert kernel.enabled()
    code = "import csched.kernel as k, sys; print(k.enabled(), 'numba' in sys.modules)"
    env = dict(os.environ, **{kernel.ENV_VAR: "0"})
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.stdout.split() == ["False", "False"]  # off, and numba never imported


def test_disturbance_arrays_broadcast_as_in_numpy_and_bad_shapes_are_refused():
    ics = c.benchmark_ics(5)
    f_dist = np.random.default_rng(0).uniform(-2, 2, (1, 300))  # one pulse train for all ICs
    args = dict(steps=200, f_dist=f_dist)
    _assert_same_trajectory(
        c.rollout(ics, c.ConstantScheduler(c.VF), **args),
        _numpy(c.rollout, ics, c.ConstantScheduler(c.VF), **args),
    )
    with pytest.raises(c.InputError, match="f_dist must have shape"):
        c.rollout(ics, c.ConstantScheduler(c.VF), steps=200, f_dist=np.zeros((3, 300)))
    with pytest.raises(c.InputError, match="accel_noise must have shape"):
        c.rollout(ics, c.ConstantScheduler(c.VF), steps=200, accel_noise=np.zeros((5, 9, 10, 2)))
