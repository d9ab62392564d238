"""`make demo`: the main job end to end, step by step, each step a csched command or API call."""

from __future__ import annotations

import csched as c


def baseline_table() -> None:
    """The single controllers and the preference heuristic on the 350-IC benchmark."""
    ics = c.benchmark_ics()
    print(f"benchmark: {len(ics)} ICs (seed {c.BENCHMARK_SEED}), 5 s each, cost T = 0.01 s")
    print(
        f"{'scheduler':<10} {'fail':>5} {'rate':>7} {'mean J':>8} {'J non-fail':>10} {'switches':>8}"
    )
    for sch in (
        c.ConstantScheduler(c.SM),
        c.ConstantScheduler(c.VF),
        c.ConstantScheduler(c.LQR),
        c.PreferenceScheduler(),
    ):
        s = c.summarize(c.rollout(ics, sch))
        print(
            f"{sch.name:<10} {s.failures:>5} {s.fail_rate:>7.1%} {s.mean_cost:>8.1f} "
            f"{s.mean_cost_nonfail:>10.2f} {s.switches_per_episode:>8.1f}"
        )


if __name__ == "__main__":
    baseline_table()
