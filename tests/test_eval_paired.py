"""The paired comparison of two schedulers on the same ICs, on cases small enough to count by
hand, and `csched-eval --compare` on a real run."""

from __future__ import annotations

import json

import numpy as np
import pytest

from csched.evaluation.cli import main
from csched.evaluation.paired import (
    bootstrap_mean_ci,
    compare_all,
    compare_pair,
    format_comparisons,
    mcnemar_exact,
)

# six ICs: A holds 0, 1, 3 where B fails; B holds 2 where A fails; both fail 4; both hold 5
FAILED_A = np.array([False, False, True, False, True, False])
FAILED_B = np.array([True, True, False, True, True, False])


def test_discordant_counts_and_mcnemar_by_hand():
    cmp = compare_pair("a", FAILED_A, np.zeros(6), "b", FAILED_B, np.full(6, 2.0))
    assert (cmp.a_only, cmp.b_only, cmp.both_failed, cmp.episodes) == (3, 1, 1, 6)
    # 3 of 4 discordant pairs for A: P(X <= 1) + P(X >= 3) for X ~ B(4, 1/2) = (1+4+4+1)/16
    assert cmp.p_value == pytest.approx(10 / 16)
    assert mcnemar_exact(4, 0) == pytest.approx(2 / 16)
    assert mcnemar_exact(0, 0) == 1.0
    # every IC costs A 2 less than B: the difference and its interval are exactly -2
    assert cmp.j_diff == pytest.approx(-2.0)
    assert cmp.j_diff_ci95 == pytest.approx((-2.0, -2.0))


def test_bootstrap_interval_is_seeded_and_brackets_the_mean():
    diff = np.array([0.0, 0.0, 0.0, 10.0])
    lo, hi = bootstrap_mean_ci(diff)
    assert (lo, hi) == bootstrap_mean_ci(diff)
    assert 0.0 <= lo < 2.5 < hi <= 10.0
    big = np.random.default_rng(1).normal(3.0, 1.0, 50_000)  # the normal interval beyond 20 000
    lo, hi = bootstrap_mean_ci(big)
    assert lo < big.mean() < hi and hi - lo == pytest.approx(2 * 1.96 / np.sqrt(big.size), rel=0.02)


def test_every_pair_in_order_and_table():
    runs = [("a", FAILED_A, np.zeros(6)), ("b", FAILED_B, np.ones(6)), ("c", FAILED_B, np.ones(6))]
    comparisons = compare_all(runs)
    assert [(x.a, x.b) for x in comparisons] == [("a", "b"), ("a", "c"), ("b", "c")]
    same = comparisons[2]
    assert (same.a_only, same.b_only, same.p_value, same.j_diff) == (0, 0, 1.0, 0.0)
    table = format_comparisons(comparisons)
    assert "A holds, B fails" in table and "McNemar p" in table
    with pytest.raises(ValueError, match="same"):
        compare_pair("a", FAILED_A, np.zeros(6), "b", FAILED_B[:5], np.zeros(5))


def test_cli_compare_matches_the_per_episode_rows(tmp_path, capsys):
    out = tmp_path / "r.json"
    argv = ["vf", "lqr", "--n", "40", "--compare", "--no-timing", "-q", "--json", str(out)]
    assert main(argv) == 0
    assert "McNemar p" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    (cmp,) = doc["comparisons"]
    vf, lqr = doc["results"]
    f_vf = np.array([e["failed"] for e in vf["per_episode"]])
    f_lqr = np.array([e["failed"] for e in lqr["per_episode"]])
    assert (cmp["a"], cmp["b"]) == ("vf", "lqr")
    assert cmp["a_only"] == int((~f_vf & f_lqr).sum())
    assert cmp["b_only"] == int((f_vf & ~f_lqr).sum())
    assert cmp["j_diff"] == pytest.approx(vf["mean_cost"] - lqr["mean_cost"])
    lo, hi = cmp["j_diff_ci95"]
    assert lo <= cmp["j_diff"] <= hi


def test_cli_compare_needs_two_schedulers(capsys):
    assert main(["vf", "--compare"]) == 2
    assert "--compare needs at least two schedulers" in capsys.readouterr().err
