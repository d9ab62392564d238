"""The sweep file and the sweep's results, without Ray: checking (one line and exit 2 for a bad
file, nothing written), the layers of a trial's config, trial ids, the summary over seeds."""

import json
import socket
import time

import numpy as np
import pytest

from csched.metrics import mean_ci95
from csched.trainer.sweep import read_sweep
from csched.trainer.sweep.cli import main
from csched.trainer.sweep.results import counts, csv_text, document, format_table, trial_row

GOOD = """
budget = { generations = 3 }
[settings]
es = { popsize = 8, validation_ics = 20 }
[algorithms.cmaes]
es = { popsize = 12 }
[grid]
algorithm = ["cem", "cmaes"]
seed = [0, 1, 2]
"""


def write(tmp_path, text, name="sweep.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_grid_expands_in_order_with_every_layer(tmp_path):
    base = write(tmp_path, 'algorithm = "cem"\n[es]\nstd0 = 0.2\npopsize = 50\n', "base.toml")
    sweep = read_sweep(write(tmp_path, f'base = "{base.name}"\n' + GOOD))
    got = [(t.config.algorithm, t.config.seed) for t in sweep.trials]
    assert got == [(a, s) for a in ("cem", "cmaes") for s in (0, 1, 2)]
    cem, cmaes = sweep.trials[0].config, sweep.trials[3].config
    assert cem.es.std0 == 0.2  # from the base
    assert cem.es.popsize == 8 and cmaes.es.popsize == 12  # [settings] < [algorithms.cmaes]
    assert cem.budget.generations == 3 and cem.budget.seconds is None  # budget replaced whole
    assert [t.configuration for t in sweep.trials] == ["cem"] * 3 + ["cmaes"] * 3
    ids = [t.id for t in sweep.trials]
    assert len(set(ids)) == 6 and ids[0].startswith("cem-seed0-")


def test_trial_id_follows_the_resolved_config(tmp_path):
    first = read_sweep(write(tmp_path, GOOD)).trials[0].id
    assert read_sweep(write(tmp_path, GOOD)).trials[0].id == first  # stable
    changed = GOOD.replace("popsize = 8", "popsize = 9")
    assert read_sweep(write(tmp_path, changed)).trials[0].id != first


def test_budget_and_timeout_take_durations(tmp_path):
    text = 'algorithm = "cem"\nbudget = { seconds = "2m" }\ntimeout = "1.5h"\n'
    sweep = read_sweep(
        write(tmp_path, text.replace('algorithm = "cem"\n', "") + "[settings]\nalgorithm = 'cem'\n")
    )
    assert sweep.trials[0].config.budget.seconds == 120.0
    assert sweep.file.timeout_s == 5400.0
    assert [t.configuration for t in sweep.trials] == ["base"]


def test_nested_grid_keys(tmp_path):
    text = GOOD.replace("seed = [0, 1, 2]", "seed = [0]\n[grid.es]\nstd0 = [0.05, 0.1]")
    sweep = read_sweep(write(tmp_path, text))
    assert [t.config.es.std0 for t in sweep.trials] == [0.05, 0.1, 0.05, 0.1]
    assert sweep.trials[1].configuration == "cem es.std0=0.1"


BAD = {
    "unknown key": ("grdi = {}\n" + GOOD, "unknown key(s) 'grdi'"),
    "wrong type": ("cpus_per_trial = 'two'\n" + GOOD, "cpus_per_trial must be a number"),
    "nan in grid": (GOOD.replace("[settings]", "[grid.es]\nstd0 = [nan]\n[settings]"),
                    "grid.es.std0[0] must be a finite number"),
    "nan in a table": (GOOD.replace("popsize = 8,", "popsize = 8, std0 = inf,"),
                       "settings.es.std0 must be a finite number"),
    "unknown setting": (GOOD.replace("popsize = 8", "popsiz = 8"),
                        "[settings]: unknown setting es.popsiz"),
    "bad value": (GOOD.replace("popsize = 8", "popsize = 1"), "(trial algorithm=cem, seed=0): es.popsize"),
    "scalar grid": (GOOD.replace("seed = [0, 1, 2]", "seed = 3"),
                    "grid.seed must be a non-empty array"),
    "no algorithm": (GOOD.replace('algorithm = ["cem", "cmaes"]', ""), "no algorithm"),
    "no budget": (GOOD.replace("budget = { generations = 3 }", ""), "no budget"),
    "bad budget": (GOOD.replace("generations = 3", "generations = 0"), "budget.generations"),
    "unknown algorithm": (GOOD.replace("[algorithms.cmaes]", "[algorithms.cmae]"),
                          "[algorithms.cmae]: not an algorithm"),
    "duplicate trial": (GOOD.replace("seed = [0, 1, 2]", "seed = [1, 1]"), "same trial"),
    "missing base": ('base = "nope.toml"\n' + GOOD, "nope.toml: no such file"),
    "not toml": ("[grid\n", "not valid TOML"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_sweep_file_is_one_line_and_exit_2(tmp_path, capsys, case):
    text, expected = BAD[case]
    out = tmp_path / "out"
    assert main([str(write(tmp_path, text)), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("csched-sweep: error: "), err
    assert expected in err[0]
    assert not out.exists()


def test_a_bad_hyperparameter_key_is_refused_before_any_trial(tmp_path, capsys):
    text = (
        GOOD.replace('["cem", "cmaes"]', '["ppo"]')
        + "[algorithms.ppo]\nsb3 = { hyperparams = { n_stpes = 64 } }\n"
    )
    assert main([str(write(tmp_path, text)), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "sb3.hyperparams.n_stpes: PPO takes no such argument; did you mean n_steps?" in err


def test_list_prints_the_trials(tmp_path, capsys):
    assert main([str(write(tmp_path, GOOD)), "--out", str(tmp_path / "out"), "--list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 6 and all("to run" in line for line in lines)


def _outcome(failures, cost, status="ok"):
    bench = {"policy": {"failures": failures, "episodes": 350, "fail_rate": failures / 350,
                        "mean_cost": cost, "switches_per_episode": 2.0},
             "vf": {"failures": 55, "mean_cost": 173.9, "switches_per_episode": 0.0}}  # fmt: skip
    summary = {"benchmark": bench, "updates": {"count": 3, "unit": "generation"}, "elapsed_s": 1.0}
    if status != "ok":
        return {"status": status, "error": "ValueError: boom", "wall_s": 0.5}
    return {"status": "ok", "summary": summary, "wall_s": 2.0}


def test_summary_over_seeds_uses_mean_ci95_and_skips_failed_trials(tmp_path):
    sweep = read_sweep(write(tmp_path, GOOD))
    figures = [(46, 150.0), (50, 160.0), (43, 140.0), (60, 200.0), (None, None), (58, 190.0)]
    rows = [trial_row(t, _outcome(f, cst) if f is not None else _outcome(0, 0, "failed"))
            for t, (f, cst) in zip(sweep.trials, figures, strict=True)]  # fmt: skip
    doc = document(sweep, tmp_path, rows)
    cem, cmaes = doc["configurations"]
    mean, lo, hi = mean_ci95(np.array([46.0, 50.0, 43.0]))
    assert cem["failures"]["mean"] == mean and cem["failures"]["ci95"] == [lo, hi]
    assert (cem["ok"], cmaes["ok"], cmaes["failed"]) == (3, 2, 1)
    assert cmaes["failures"]["values"] == [60.0, 58.0]
    assert counts(rows) == {"trials": 6, "ok": 5, "failed": 1, "reused": 0, "unfinished": 0}
    table = format_table(doc)
    assert "46.3 [" in table and "failed: cmaes-seed1-" in table and "VF alone" in table
    (warning,) = [line for line in table.splitlines() if line.startswith("warning:")]
    assert "fewer than 3 seeds finished for cmaes (2)" in warning and "cem" not in warning
    lines = csv_text(sweep, rows).splitlines()
    assert lines[0].startswith("trial,configuration,algorithm,seed,status,failures")
    assert len(lines) == 7 and ",failed," in lines[5]
    json.dumps(doc)  # plain data


def _closed_loopback_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("address", ["closed", "no-port", "ray://"])
def test_a_bad_address_is_one_line_and_exit_2_within_seconds(tmp_path, capsys, address):
    if address == "closed":
        address = f"127.0.0.1:{_closed_loopback_port()}"
    out = tmp_path / "out"
    t0 = time.monotonic()
    assert main([str(write(tmp_path, GOOD)), "--out", str(out), "--address", address]) == 2
    assert time.monotonic() - t0 < 30
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"csched-sweep: error: --address {address}: "), err
    assert "no Ray head answers there" in err[-1] or "HOST:PORT" in err[-1]
    assert not out.exists()
