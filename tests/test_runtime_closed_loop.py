"""The closed loop on a FakeClock: same physics as `c.rollout`, skipped ticks hold the force,
injected stalls fall back on exactly those ticks."""

from __future__ import annotations

import numpy as np
import pytest
from held_policy import held_policy, held_rollout

import csched as c
from csched.errors import ConfigError
from csched.runtime import (
    EpisodeRunner,
    FakeClock,
    FixedStepLoop,
    inject_delay,
    injected_ticks,
    make_backend,
    run_closed_loop,
)

MS = 1_000_000


class ConstantBackend:
    """Always one controller; optionally takes fake time per call."""

    name = "constant"

    def __init__(self, index: int, clock: FakeClock | None = None, cost_ns: int = 0) -> None:
        self.index, self.clock, self.cost_ns = index, clock, cost_ns

    def select(self, state) -> int:
        if self.clock is not None:
            self.clock.advance(self.cost_ns)
        return self.index


class CountingBackend(ConstantBackend):
    """A constant backend that counts its resets and the selects since the last one."""

    def __init__(self, index: int) -> None:
        super().__init__(index)
        self.resets: list[int] = []
        self.selects = 0

    def reset(self) -> None:
        self.resets.append(self.selects)
        self.selects = 0

    def select(self, state) -> int:
        self.selects += 1
        return super().select(state)


def test_the_backend_is_reset_at_the_start_of_the_run_and_of_every_episode():
    backend = CountingBackend(c.LQR)
    ics = np.array([[0.0, 0.0, 0.05, 0.0], [0.0, 0.0, 2.0, 0.0], [0.0, 0.0, 0.1, 0.0]])
    res = run_closed_loop(backend, FixedStepLoop(0.01, clock=FakeClock()), 6.0, ics)
    episodes = [o.steps for o in res.sim.outcomes]
    assert episodes == [500, 0]  # the second IC starts failed: a 0-step episode
    # before the run, after episode 1 (its 500 ticks, each with a warm-up select), after the
    # 0-step episode 2 (the warm-up of the tick that found it failed)
    assert backend.resets == [0, 2 * 500, 2 * 1]


def test_a_held_backend_in_the_closed_loop_applies_rollouts_indices(tmp_path):
    """Episodes back to back, each from the plain argmax: the applied indices are those of
    `c.rollout` of the held scheduler, step for step."""
    policy = held_policy(tmp_path)
    art = c.load_policy(policy)
    ref, holds = held_rollout(art, 3)
    assert holds > 0
    res = run_closed_loop(
        make_backend("torch", policy), FixedStepLoop(0.01, clock=FakeClock()),
        float(ref.length.sum() + 1) / 100, c.benchmark_ics()[:3], art.plant, art.gains,
        keep_trajectories=True,
    )  # fmt: skip
    assert len(res.sim.trajectories) == 3
    for ep, traj in enumerate(res.sim.trajectories):
        assert traj.indices[0].tolist() == ref.indices[ep].tolist(), f"episode {ep}"


def test_the_plant_loop_reproduces_rollout_episode_by_episode():
    ics = c.benchmark_ics()[:3]
    sim = EpisodeRunner(ics, keep_trajectories=True)
    for _ in range(3 * c.DEFAULT_PLANT.episode_steps):
        if len(sim.outcomes) == 3:
            break
        sim.advance(c.VF)
    ref = c.rollout(ics, c.ConstantScheduler(c.VF))
    ref_summary = c.summarize(ref)
    for i, traj in enumerate(sim.trajectories):
        assert traj.length[0] == ref.length[i] and traj.failed[0] == ref.failed[i]
        np.testing.assert_allclose(traj.states[0], ref.states[i], rtol=0, atol=1e-12)
        assert sim.outcomes[i].cost == pytest.approx(ref_summary.raw[i], rel=1e-12)
        assert sim.outcomes[i].switches == ref_summary.switches[i] == 0
    summary = sim.summary()
    assert summary is not None and summary.failures == ref_summary.failures
    assert summary.mean_cost == pytest.approx(ref_summary.mean_cost, rel=1e-12)


def test_a_finished_episode_leaves_only_its_outcome():
    sim = EpisodeRunner(c.benchmark_ics()[:2])
    for _ in range(2 * c.DEFAULT_PLANT.episode_steps):
        sim.advance(c.LQR)
    assert len(sim.outcomes) >= 1 and sim.trajectories == []
    assert len(sim.plant.states) == sim.partial_steps + 1  # only the running episode's states


def test_holding_repeats_the_last_force_and_an_ic_past_the_limit_ends_at_once():
    sim = EpisodeRunner(np.array([[0.0, 0.0, 0.3, 0.0], [0.0, 0.0, 2.0, 0.0]]))
    sim.advance(c.LQR)
    sim.advance(None)
    assert sim.plant.forces[0] == sim.plant.forces[1] != 0.0
    assert sim.plant.indices == [c.LQR, c.LQR]
    while len(sim.outcomes) < 2:
        sim.advance(c.LQR)
    assert sim.outcomes[1].steps == 0 and sim.outcomes[1].failed
    assert sim.outcomes[0].steps == c.DEFAULT_PLANT.episode_steps


def test_closed_loop_runs_one_plant_period_per_release_including_skipped_ones():
    clock = FakeClock()
    loop = FixedStepLoop(0.01, clock=clock, max_misses=10)
    backend = ConstantBackend(c.LQR, clock, 20_000)
    res = run_closed_loop(
        backend, loop, 1.0, c.benchmark_ics()[:1], inject_delay_s=0.025, inject_every=40
    )
    assert res.loop.skipped == 2  # ticks 39 and 79 overran by 2.5 periods
    assert len(res.loop.records) + res.loop.skipped == 100
    steps = sum(o.steps for o in res.sim.outcomes) + res.sim.partial_steps
    assert steps == 100


def test_injected_stalls_fall_back_exactly_there_and_the_schedule_stays_put():
    clock = FakeClock()
    loop = FixedStepLoop(0.01, clock=clock, max_misses=3)
    res = run_closed_loop(
        ConstantBackend(c.LQR, clock, 30_000),
        loop,
        6.0,
        np.array([[0.0, 0.0, 0.05, 0.0]]),
        inject_delay_s=0.015,
        inject_every=50,
    )
    assert res.fallback_ticks == injected_ticks(600, 50)
    assert res.loop.faults == 0 and res.loop.skipped == 0
    assert all(r.release_ns == res.loop.t0_ns + r.tick * 10 * MS for r in res.loop.records)
    assert res.summary is not None and res.summary.episodes == 1 and res.summary.failures == 0
    assert res.sim.partial_steps == 100


def test_inject_delay_only_on_its_ticks():
    clock = FakeClock(read_cost_ns=1)
    step = inject_delay(lambda k: 0, clock, 0.002, 3)
    times = []
    for k in range(7):
        t = clock.now_ns()
        step(k)
        times.append(clock.now_ns() - t)
    assert [k for k, dt in enumerate(times) if dt >= 2 * MS] == [2, 5]
    with pytest.raises(ConfigError):
        inject_delay(lambda k: 0, clock, 0.001, 0)
