"""The streaming benchmark: chunked runs give the one-shot figures, perturbations made per chunk
equal the whole arrays, the oracle restarts per chunk, and memory stays flat in the ICs."""

from __future__ import annotations

import dataclasses
import tracemalloc

import numpy as np
import pytest

import csched as c
from csched.errors import ConfigError, OperationError
from csched.evaluation import (
    AUTHORS_COST,
    AccelNoise,
    ForcePulses,
    OracleScheduler,
    TrajectoryWriter,
    evaluate,
    evaluate_scheduler,
    summarize_episodes,
)
from csched.evaluation.scenarios import accel_noise, force_pulses

SHORT = dataclasses.replace(c.DEFAULT_PLANT, episode_steps=60)


def assert_same_summary(got: c.Summary, want: c.Summary) -> None:
    for field in dataclasses.fields(c.Summary):
        a, b = getattr(got, field.name), getattr(want, field.name)
        np.testing.assert_array_equal(a, b, err_msg=field.name)


@pytest.mark.parametrize("chunk", [2, 7, 50, 64])
def test_chunked_figures_equal_the_one_shot_rollout(chunk):
    ics = c.benchmark_ics(50, seed=11)
    sched = c.PreferenceScheduler()
    traj = c.rollout(ics, sched)
    r = evaluate_scheduler(sched, ics, chunk_size=chunk, timing=False, progress=False)
    assert_same_summary(r.summary, c.summarize(traj))
    assert_same_summary(r.authors, c.summarize(traj, AUTHORS_COST))
    np.testing.assert_array_equal(r.length, traj.length)
    assert r.trajectory is None and r.rollout_s > 0
    assert 0 < r.summary.failures < 50  # both outcomes occur, so the penalty is exercised


def test_one_episode_chunks_agree_to_the_last_bits():
    """A (1, 4) @ (4,) product of the terminal cost takes another BLAS path than (N, 4) @ (4,)."""
    ics = c.benchmark_ics(20, seed=11)
    want = c.summarize(c.rollout(ics, c.PreferenceScheduler()))
    r = evaluate_scheduler(c.PreferenceScheduler(), ics, chunk_size=1, timing=False, progress=False)
    np.testing.assert_array_equal(r.summary.failed, want.failed)
    np.testing.assert_array_equal(r.summary.switches, want.switches)
    np.testing.assert_allclose(r.summary.costs, want.costs, rtol=1e-14)


def test_kept_trajectories_are_the_one_shot_ones():
    ics = c.benchmark_ics(10, seed=2)
    (r,) = evaluate([c.ConstantScheduler(c.VF)], ics, chunk_size=3, keep_trajectories=True,
                    timing=False, progress=False)  # fmt: skip
    want = c.rollout(ics, c.ConstantScheduler(c.VF))
    assert r.trajectory is not None
    for name in ("states", "indices", "forces", "length", "failed"):
        np.testing.assert_array_equal(getattr(r.trajectory, name), getattr(want, name))


def test_summary_of_episodes_handles_all_failed():
    s = summarize_episodes(np.array([2.0, 3.0]), np.array([True, True]), np.array([1, 0]))
    assert s.failures == 2 and np.isnan(s.mean_cost_nonfail)
    assert s.costs.tolist() == [1002.0, 1003.0]  # the 1000 floor when nothing held


def test_perturbations_made_per_chunk_equal_the_whole_array():
    noise, whole = AccelNoise(seed=4, plant=SHORT), accel_noise(9, seed=4, plant=SHORT)
    np.testing.assert_array_equal(np.concatenate([noise(0, 4), noise(4, 5), noise(5, 9)]), whole)
    np.testing.assert_array_equal(noise(3, 7), whole[3:7])
    pulses, all_f = ForcePulses(9, seed=4), force_pulses(9, seed=4)
    np.testing.assert_array_equal(np.concatenate([pulses(0, 2), pulses(2, 9)]), all_f)


def test_noise_run_in_chunks_equals_one_rollout_with_the_whole_array():
    ics = c.benchmark_ics(9, seed=5) * 0.1
    sched = c.ConstantScheduler(c.LQR)
    want = c.summarize(c.rollout(ics, sched, plant=SHORT, accel_noise=accel_noise(9, 3, SHORT)))
    r = evaluate_scheduler(sched, ics, accel_noise=AccelNoise(3, SHORT), chunk_size=4,
                           plant=SHORT, timing=False, progress=False)  # fmt: skip
    assert_same_summary(r.summary, want)


def test_whole_array_perturbation_must_match_the_ics():
    with pytest.raises(ConfigError, match="f_dist has 3 rows for 4 ICs"):
        evaluate_scheduler(c.ConstantScheduler(c.LQR), c.benchmark_ics(4), f_dist=np.zeros((3, 500)),
                           timing=False, progress=False)  # fmt: skip


def test_oracle_is_reset_for_every_chunk():
    ics = c.benchmark_ics()[[0, 19, 1, 2, 29]]
    oracle = OracleScheduler(replan=20, holds=1, plant=SHORT, progress=False)
    want = c.rollout(ics, oracle, plant=SHORT)
    r = evaluate_scheduler(oracle, ics, chunk_size=2, keep_trajectories=True, plant=SHORT,
                           timing=False, progress=False)  # fmt: skip
    assert r.trajectory is not None
    np.testing.assert_array_equal(r.trajectory.indices, want.indices)
    assert_same_summary(r.summary, c.summarize(want))


def test_trajectory_writer_refuses_gaps_and_leaves_nothing_behind(tmp_path):
    ics = c.benchmark_ics(4)
    traj = c.rollout(ics[:2], c.ConstantScheduler(c.LQR), plant=SHORT)
    with (
        pytest.raises(OperationError, match="2 of 4 episodes"),
        TrajectoryWriter(tmp_path / "t", ics, SHORT.episode_steps) as w,
    ):
        w.write(0, traj)
    with (
        pytest.raises(ConfigError, match="out of order"),
        TrajectoryWriter(tmp_path / "t", ics, SHORT.episode_steps) as w,
    ):
        w.write(2, traj)
    assert list(tmp_path.iterdir()) == []


def peak_bytes(n: int) -> int:
    """Peak traced allocation of a full-length streaming evaluation of n ICs."""
    ics = c.benchmark_ics(n, seed=1)
    tracemalloc.start()
    try:
        evaluate_scheduler(c.ConstantScheduler(c.LQR), ics, timing=False, progress=False)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_peak_memory_is_flat_in_the_number_of_ics():
    peak_bytes(10)  # warm-up: one-time allocations (a kernel's compilation) are not the ICs' share
    small, large = peak_bytes(2_000), peak_bytes(20_000)
    # one-shot, the trajectories alone would be 10x: 20,000 x 501 x 4 x 8 B = 320 MB
    assert large < 1.5 * small, (
        f"peak {large / 1e6:.0f} MB for 20k ICs, {small / 1e6:.0f} MB for 2k"
    )


def test_a_held_scheduler_is_reset_per_chunk_even_behind_a_wrapper():
    """Any scheduler with a plain reset() (held selection, or a wrapper of one) is reset as the
    oracle is: chunked figures equal the one-shot figures, and the timing calls work too."""
    from hostile_files import MODELS

    from csched.runtime.can import QuantisedScheduler

    art = c.load_policy(MODELS / "dagger.pt")
    assert art.hysteresis > 0
    ics = c.benchmark_ics(24)
    wrapped = QuantisedScheduler(art.scheduler())
    whole = evaluate_scheduler(wrapped, ics, chunk_size=24)
    chunked = evaluate_scheduler(wrapped, ics, chunk_size=8)
    assert whole.summary.mean_cost == pytest.approx(chunked.summary.mean_cost)
    assert whole.summary.switches_per_episode == chunked.summary.switches_per_episode
