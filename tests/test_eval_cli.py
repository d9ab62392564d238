"""`csched-eval` end to end: outputs, reproducibility, and one-line errors with exit 2."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import pytest
import torch
from test_eval_metrics import RESULT_KEYS

import csched as c
from csched.evaluation.cli import main
from csched.shutdown import Terminated

TIMING = ("eval_us_per_call", "rollout_s")


def run_json(tmp_path, *argv: str) -> dict:
    out = tmp_path / "r.json"
    assert main([*argv, "--json", str(out), "-q"]) == 0
    return json.loads(out.read_text())


def test_json_table_csv_and_plots(tmp_path, policy_file, capsys):
    out = tmp_path / "out"
    doc = run_json(tmp_path, "vf", "heuristic", str(policy_file), "--n", "12", "--out", str(out))
    table = capsys.readouterr().out
    names = [r["scheduler"] for r in doc["results"]]
    assert names == ["vf", "heuristic", "policy"]
    for name in names:
        assert name in table
    for r in doc["results"]:
        assert set(r) == RESULT_KEYS
        assert len(r["per_episode"]) == r["episodes"] == 12
        assert r["failures"] == sum(e["failed"] for e in r["per_episode"])
        assert r["eval_us_per_call"] > 0 and r["rollout_s"] > 0
        assert r["per_episode_csv"] == str(out / f"episodes_{r['scheduler']}.csv")
    assert [r["file"] for r in doc["results"]] == [None, None, str(policy_file)]
    digest = c.load_policy(policy_file).digest
    assert [r["digest"] for r in doc["results"]] == [None, None, digest]
    assert f"policy: {policy_file}, digest {digest}" in table
    assert doc["ics"] == {"source": "benchmark", "n": 12, "seed": c.BENCHMARK_SEED}
    for stem in ("vf", "heuristic", "policy"):
        for png in (f"reference_{stem}.png", f"ics_{stem}.png"):
            assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        rows = (out / f"episodes_{stem}.csv").read_text().splitlines()
        assert rows[0].startswith("x,dx,theta,dtheta,failed") and len(rows) == 13
    assert (out / "costs.png").stat().st_size > 1000
    assert not list(out.glob(".*.tmp"))


def test_default_set_is_the_benchmark_and_seeds_reproduce(tmp_path):
    a = run_json(tmp_path, "lqr", "--n", "10", "--seed", "7", "--no-timing")
    b = run_json(tmp_path, "lqr", "--n", "10", "--seed", "7", "--no-timing")
    d = run_json(tmp_path, "lqr", "--n", "10", "--no-timing")
    untimed = [{k: v for k, v in r.items() if k not in TIMING} for r in a["results"]]
    assert untimed == [{k: v for k, v in r.items() if k not in TIMING} for r in b["results"]]
    x0 = [e["x0"] for e in a["results"][0]["per_episode"]]
    np.testing.assert_array_equal(x0, c.benchmark_ics(10, 7))
    x0_default = [e["x0"] for e in d["results"][0]["per_episode"]]
    np.testing.assert_array_equal(x0_default, c.benchmark_ics(10))
    assert x0 != x0_default


def test_ic_file_is_used(tmp_path):
    ics = np.array([[0.0, 0.0, 0.05, 0.0], [0.5, 0.0, -0.3, 0.0]])
    c.save_ics(tmp_path / "ics.csv", ics)
    doc = run_json(tmp_path, "sm", "--ics", str(tmp_path / "ics.csv"), "--no-timing")
    assert [e["x0"] for e in doc["results"][0]["per_episode"]] == ics.tolist()


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("x,dx,theta\n0,0,0\n", "missing column(s) dtheta"),
        ("x,dx,theta,dtheta\n0,0,nan,0\n", "NaN"),
        ("x,dx,theta,dtheta\n0,zero,0,0\n", "not a number"),
        ("hello world\n", "missing column"),
        ("x,dx,theta,dtheta\n", "no initial conditions"),
    ],
)
def test_bad_ic_file_is_one_line_exit_2(tmp_path, capsys, content, needle):
    path = tmp_path / "bad.csv"
    path.write_text(content)
    assert main(["vf", "--ics", str(path), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("csched-eval: error:") and needle in err and "\n" not in err


def test_bad_schedulers_and_flags_exit_2(tmp_path, capsys):
    foreign = tmp_path / "foreign.pt"
    torch.save({"format": "someone-else", "weights": torch.zeros(3)}, foreign)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a torch file")
    cases = [
        (["nosuch"], "neither a built-in"),
        ([str(foreign)], "not a csched policy"),
        ([str(junk)], "junk.pt: "),
        (["vf", "--ics", str(tmp_path / "x.csv"), "--n", "3"], "--ics excludes"),
        (["vf", "--keep-trajectories"], "--keep-trajectories writes under --out"),
        (["vf", "--json", str(tmp_path)], "is a directory"),
        (["vf", "--out", str(junk)], "exists and is not a directory"),
    ]
    for argv, needle in cases:
        assert main([*argv, "-q"]) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("csched-eval: error:") and needle in err, (argv, err)
        assert "\n" not in err, err


@pytest.mark.parametrize(
    "argv",
    [
        ["--n", "0"],
        ["--n", "1e9"],
        ["--n", "5000000"],
        ["--seed", "-1"],
        ["--oracle-replan", "0"],
        ["--oracle-replan", "501"],
        ["--oracle-holds", "-1"],
        ["--chunk", "0"],
        ["--json-episodes", "-1"],
        ["--bogus"],
        ["--noise", "--disturbance"],
    ],
)
def test_bad_flags_are_one_line_exit_2_before_work(argv, capsys):
    assert main(["oracle", *argv, "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("csched-eval: error:") and "\n" not in err, err
    assert argv[0] in err or "unrecognized" in err


def test_json_to_stdout_puts_the_table_on_stderr(capsys):
    assert main(["lqr", "--n", "4", "--json", "-", "-q", "--no-timing"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["results"][0]["scheduler"] == "lqr" and len(doc["results"][0]["per_episode"]) == 4
    assert "mean J" in captured.err


def test_json_points_to_the_csv_beyond_the_episode_limit(tmp_path):
    out = tmp_path / "out"
    argv = ["lqr", "--n", "12", "--json-episodes", "11", "--out", str(out), "--no-timing"]
    (r,) = run_json(tmp_path, *argv)["results"]
    assert r["per_episode"] is None and r["episodes"] == 12
    rows = Path(r["per_episode_csv"]).read_text().splitlines()
    assert len(rows) == 13 and int(rows[1].split(",")[5]) > 0  # steps run
    (r,) = run_json(tmp_path, "lqr", "--n", "11", "--json-episodes", "11", "--no-timing")["results"]
    assert len(r["per_episode"]) == 11 and r["per_episode_csv"] is None


def test_keep_trajectories_writes_every_episode(tmp_path):
    out = tmp_path / "out"
    ics = c.benchmark_ics(9, seed=3)
    c.save_ics(tmp_path / "ics.csv", ics)
    argv = ["heuristic", "--ics", str(tmp_path / "ics.csv"), "--chunk", "4", "--out", str(out)]
    assert main([*argv, "--keep-trajectories", "--no-timing", "-q"]) == 0
    ref = c.rollout(ics, c.PreferenceScheduler())
    stored = out / "trajectories_heuristic"
    np.testing.assert_array_equal(np.load(stored / "ics.npy"), ics)
    for name in ("states", "indices", "forces", "length", "failed"):
        np.testing.assert_array_equal(
            np.load(stored / f"{name}.npy", mmap_mode="r"), getattr(ref, name), err_msg=name
        )
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize(
    "stop, status, line",
    [
        (KeyboardInterrupt, 130, "csched-eval: interrupted"),
        (lambda: Terminated(signal.SIGTERM), 143, "csched-eval: terminated"),
    ],
    ids=["ctrl-c", "sigterm"],
)
def test_a_signal_keeps_the_finished_schedulers(tmp_path, capsys, monkeypatch, stop, status, line):
    import csched.evaluation.command as command
    from csched.evaluation import evaluate_scheduler

    def interrupted_on_vf(entry, *args, **kwargs):
        if entry.name == "vf":
            raise stop()
        return evaluate_scheduler(entry, *args, **kwargs)

    monkeypatch.setattr(command, "evaluator", lambda args: interrupted_on_vf)
    out = tmp_path / "r.json"
    assert main(["lqr", "vf", "--n", "5", "--json", str(out), "-q", "--no-timing"]) == status
    doc = json.loads(out.read_text())
    assert [r["scheduler"] for r in doc["results"]] == ["lqr"] and doc["interrupted"] is True
    captured = capsys.readouterr()
    assert "interrupted: 1 of 2 schedulers" in captured.out
    assert captured.err.strip() == line


def test_a_held_policy_names_its_margin_below_the_table(tmp_path, capsys):
    art = c.load_policy(Path(__file__).resolve().parents[1] / "models" / "dagger.pt")
    art.hysteresis = 0.5
    art.save(tmp_path / "held.pt")
    art.hysteresis = 0.0
    art.save(tmp_path / "plain.pt")
    assert (
        main(
            [str(tmp_path / "held.pt"), str(tmp_path / "plain.pt"), "--n", "6", "-q", "--no-timing"]
        )
        == 0
    )
    table = capsys.readouterr().out
    assert f"held: {tmp_path / 'held.pt'}, digest " in table and "held selection 0.5" in table
    assert table.count("held selection") == 1  # the memoryless one says nothing
