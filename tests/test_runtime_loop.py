"""FixedStepLoop logic on a deterministic FakeClock: schedule, lateness, enforcement, skips, faults."""

from __future__ import annotations

import gc

import pytest

import csched as c
from csched.errors import ConfigError
from csched.runtime import (
    FakeClock,
    FixedStepLoop,
    RealtimeOptions,
    realtime_session,
    resolve_fallback,
    wait_until,
)

MS = 1_000_000
US = 1_000


def scripted(clock: FakeClock, compute_ns, outputs=lambda k: k % 3):
    """A step that takes compute_ns(k) of fake time and answers outputs(k)."""

    def step(k: int) -> int:
        clock.advance(compute_ns(k))
        return outputs(k)

    return step


def test_releases_follow_the_absolute_schedule_and_spin_keeps_lateness_tiny():
    clock = FakeClock(start_ns=123, read_cost_ns=1 * US)
    loop = FixedStepLoop(0.01, clock=clock, spin_s=300e-6)
    res = loop.run(scripted(clock, lambda k: 50 * US), ticks=100)
    assert [r.release_ns for r in res.records] == [res.t0_ns + k * 10 * MS for k in range(100)]
    assert all(0 <= r.lateness_ns <= 1 * US for r in res.records)
    assert all(r.met and not r.fault for r in res.records)
    assert res.skipped == 0 and res.faults == 0 and res.stop_reason == "completed"
    # each sleep stops the spin window short of the release
    assert all(290 * US < s < 10 * MS - 300 * US + 10 * US for s in clock.sleeps)


def test_warm_runs_untimed_after_each_sleep_before_the_release():
    clock = FakeClock(read_cost_ns=1 * US)
    warmed: list[int] = []
    loop = FixedStepLoop(0.01, clock=clock, spin_s=300e-6)
    res = loop.run(
        scripted(clock, lambda k: 2 * MS if k == 2 else 50 * US),
        ticks=5,
        warm=lambda: (warmed.append(clock.t), clock.advance(100 * US)),
    )
    assert len(warmed) == 5
    assert all(r.met and r.lateness_ns <= 1 * US for r in res.records)  # inside the spin window
    assert all(r.compute_ns < 60 * US for r in res.records if r.tick != 2)  # warm-up not timed
    for t, r in zip(warmed, res.records, strict=True):
        assert r.release_ns - 300 * US <= t < r.release_ns
    late = FakeClock()
    assert wait_until(late, 0, 0, warm=lambda: pytest.fail("no warm-up once the release passed"))


def test_reset_runs_once_untimed_before_the_first_release():
    clock = FakeClock()
    loop = FixedStepLoop(0.01, clock=clock)
    calls: list[str] = []
    res = loop.run(lambda k: calls.append(f"step {k}") or 0, ticks=2,
                   reset=lambda: calls.append("reset"))  # fmt: skip
    assert calls == ["reset", "step 0", "step 1"] and len(res.records) == 2


def test_oversleep_beyond_the_spin_window_shows_as_lateness_without_drift():
    clock = FakeClock(read_cost_ns=1 * US, oversleep_ns=500 * US)
    loop = FixedStepLoop(0.01, clock=clock, spin_s=300e-6)
    res = loop.run(scripted(clock, lambda k: 100 * US), ticks=50)
    late = [r.lateness_ns for r in res.records]
    assert all(195 * US <= x <= 205 * US for x in late)
    assert max(late) - min(late) <= 2 * US  # constant, not accumulating
    assert res.records[-1].release_ns == res.t0_ns + 49 * 10 * MS


def test_ticks_csv_has_one_row_per_tick_on_the_exact_schedule():
    clock = FakeClock()
    res = FixedStepLoop(0.01, clock=clock).run(scripted(clock, lambda k: 5 * US), ticks=4)
    header, *rows = res.ticks_csv().splitlines()
    assert header.startswith("tick,release_ns,start_ns") and len(rows) == 4
    assert [int(r.split(",")[1]) for r in rows] == [0, 10 * MS, 20 * MS, 30 * MS]
    assert int(rows[2].split(",")[5]) == 5 * US + clock.read_cost_ns  # the end-time read


def test_wait_until_returns_at_once_when_the_target_has_passed():
    clock = FakeClock(start_ns=10 * MS)
    assert wait_until(clock, 5 * MS, spin_ns=0) >= 10 * MS
    assert clock.sleeps == []


def test_injected_stalls_fall_back_on_exactly_those_ticks_and_the_schedule_recovers():
    clock = FakeClock()
    loop = FixedStepLoop(0.01, clock=clock, max_misses=3)
    res = loop.run(
        scripted(clock, lambda k: 15 * MS if k % 50 == 49 else 80 * US, lambda k: 2), ticks=300
    )
    stalled = [49, 99, 149, 199, 249, 299]
    assert [r.tick for r in res.records if r.fallback] == stalled
    assert res.skipped == 0 and res.faults == 0
    by_tick = {r.tick: r for r in res.records}
    for k in stalled[:-1]:
        nxt, after = by_tick[k + 1], by_tick[k + 2]
        assert 4.9 * MS < nxt.lateness_ns < 5.1 * MS and nxt.met  # late but within its deadline
        assert after.lateness_ns < 10 * US  # back on t0 + k*T
    assert all(r.release_ns == res.t0_ns + r.tick * 10 * MS for r in res.records)


def test_hold_repeats_the_last_output_and_starts_from_the_initial_index():
    clock = FakeClock()
    loop = FixedStepLoop(0.01, clock=clock, fallback="hold", initial_index=c.LQR, max_misses=9)
    miss = {0, 4, 5}
    res = loop.run(
        scripted(clock, lambda k: 12 * MS if k in miss else 10 * US, lambda k: k % 2), ticks=7
    )
    assert [r.selected for r in res.records] == [0, 1, 0, 1, 0, 1, 0]
    assert [r.output for r in res.records] == [c.LQR, 1, 0, 1, 1, 1, 0]


def test_a_named_safe_controller_replaces_missed_outputs():
    clock = FakeClock()
    loop = FixedStepLoop(0.01, 0.002, clock=clock, fallback="LQR", max_misses=9)
    res = loop.run(scripted(clock, lambda k: 3 * MS if k == 2 else 1 * MS, lambda k: 0), ticks=5)
    assert [r.output for r in res.records] == [0, 0, c.LQR, 0, 0]
    assert [r.met for r in res.records] == [True, True, False, True, True]


def test_overruns_skip_whole_periods_instead_of_queueing_them():
    clock = FakeClock()
    applied: list[tuple[int, int | None]] = []
    loop = FixedStepLoop(0.01, clock=clock, max_misses=5)
    res = loop.run(
        scripted(clock, lambda k: 25 * MS if k == 3 else 10 * US),
        lambda k, out, rec: applied.append((k, out)),
        ticks=10,
    )
    ran = [r.tick for r in res.records]
    assert ran == [0, 1, 2, 3, 5, 6, 7, 8, 9]
    assert res.skipped == 1 and res.records[4].skipped_before == 1
    assert (4, None) in applied and [k for k, _ in applied] == list(range(10))
    assert 4.9 * MS < res.records[4].lateness_ns < 5.1 * MS


def test_k_consecutive_misses_raise_one_fault_and_a_met_deadline_clears_it():
    clock = FakeClock()
    loop = FixedStepLoop(0.01, 0.001, clock=clock, max_misses=3)
    miss = {2, 3, 4, 5, 8, 9, 12, 13, 14}
    res = loop.run(scripted(clock, lambda k: 2 * MS if k in miss else 10 * US), ticks=16)
    assert [r.tick for r in res.records if r.fault] == [4, 5, 14]
    assert res.faults == 2 and res.fault_ticks == [4, 14]


def test_k_equal_one_makes_every_miss_a_fault():
    clock = FakeClock()
    loop = FixedStepLoop(0.01, clock=clock, max_misses=1)
    res = loop.run(scripted(clock, lambda k: 15 * MS if k % 50 == 49 else 10 * US), ticks=200)
    assert res.faults == 4 and [r.tick for r in res.records if r.fault] == [49, 99, 149, 199]


def test_skipped_periods_count_towards_the_k_rule():
    clock = FakeClock()
    loop = FixedStepLoop(0.01, clock=clock, max_misses=3, stop_on_fault=True)
    res = loop.run(scripted(clock, lambda k: 35 * MS if k == 1 else 10 * US), ticks=10)
    assert res.skipped == 2 and res.faults == 1 and res.fault_ticks == [1]
    assert res.stop_reason == "fault" and [r.tick for r in res.records] == [0, 1]


def test_an_overrun_into_skipped_releases_raises_a_fault_the_next_tick_clears():
    clock = FakeClock()
    loop = FixedStepLoop(0.01, clock=clock, max_misses=2)
    res = loop.run(scripted(clock, lambda k: 25 * MS if k % 50 == 49 else 10 * US), ticks=200)
    assert res.fault_ticks == [49, 99, 149] and res.skipped == 3  # tick 199: nothing left to skip
    assert not any(r.fault for r in res.records)  # the tick after each skip met its deadline


def test_apply_returning_false_stops_the_loop():
    clock = FakeClock()
    res = FixedStepLoop(clock=clock).run(
        scripted(clock, lambda k: 10 * US), lambda k, out, rec: k < 4, ticks=100
    )
    assert len(res.records) == 5 and res.stop_reason == "stopped by apply"


def test_apply_can_stop_the_loop_on_a_skipped_release():
    clock = FakeClock()
    res = FixedStepLoop(clock=clock, max_misses=9).run(
        scripted(clock, lambda k: 25 * MS if k == 1 else 10 * US),
        lambda k, out, rec: out is not None,
        ticks=10,
    )
    assert [r.tick for r in res.records] == [0, 1] and res.stop_reason == "stopped by apply"
    assert res.skipped == 1  # only the skipped release that was applied (tick 2) counts


def test_duration_sets_the_number_of_releases():
    clock = FakeClock()
    loop = FixedStepLoop(0.005, clock=clock)
    assert len(loop.run(scripted(clock, lambda k: 0), duration_s=0.5).records) == 100


@pytest.mark.parametrize(
    "kwargs",
    [
        {"period_s": 0},
        {"budget_s": 0.02},
        {"budget_s": 0},
        {"max_misses": 0},
        {"spin_s": -1},
        {"fallback": "PID"},
        {"fallback": 7},
        {"initial_index": 3},
    ],
)
def test_bad_settings_are_config_errors(kwargs):
    with pytest.raises(ConfigError):
        FixedStepLoop(**kwargs)


def test_run_needs_exactly_one_length():
    loop = FixedStepLoop(clock=FakeClock())
    with pytest.raises(ConfigError):
        loop.run(lambda k: 0)
    with pytest.raises(ConfigError):
        loop.run(lambda k: 0, ticks=1, duration_s=1)


def test_fallback_names_and_indices():
    assert resolve_fallback("hold") is None
    assert resolve_fallback("lqr") == c.LQR
    assert resolve_fallback("1") == c.VF
    assert resolve_fallback(0) == c.SM


def test_realtime_session_freezes_gc_and_restores_it():
    assert gc.isenabled()
    with realtime_session(RealtimeOptions(gc_freeze=True)) as report:
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        assert report["gc"] == "frozen and disabled"
        assert report["affinity"] == report["priority"] == "not requested"
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_a_refused_affinity_is_reported_not_raised():
    import os

    before = os.sched_getaffinity(0)
    with realtime_session(RealtimeOptions(cpu=4096, gc_freeze=False)) as report:
        assert report["affinity"].startswith("refused: cpu 4096")
    assert os.sched_getaffinity(0) == before


def test_loop_reports_its_realtime_settings():
    clock = FakeClock()
    res = FixedStepLoop(clock=clock, realtime=RealtimeOptions(gc_freeze=False)).run(
        lambda k: 0, ticks=1
    )
    assert res.realtime == {
        "affinity": "not requested",
        "priority": "not requested",
        "gc": "not requested",
    }
