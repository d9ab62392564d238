"""`csched-train` end to end: every algorithm on a tiny budget writes a loadable artifact, a CSV log
and a learning-curve PNG; the summary matches the log; configs round-trip; bad input is one line
and exit 2; a killed run leaves the previous run's files as they were."""

from __future__ import annotations

import csv
import json
import os
import shlex
import signal
import socket
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
from waiting import wait_for

import csched as c
from csched.csnn import load_csnn
from csched.trainer.cli import main
from csched.trainer.config import ALGORITHMS
from csched.trainer.summary import beats, verdict

ES_TINY = shlex.split(
    "--generations 1 --popsize 4 --ics 2 --box-ics 0 --min-steps 20 --validation-ics 2 "
    "--validate-every 0 --init random"
)
SB3_TINY = shlex.split("--timesteps 48 --n-envs 2 --no-tensorboard")
DAGGER_TINY = shlex.split(
    "--generations 1 --rollouts 2 --label-every 100 --first net --epochs 1 --validation-ics 2 "
    "--label-horizon 50"
)
QUIET = ["--no-progress", "--no-eval"]
PPO_SMALL = ["--hyperparam", "n_steps=8", "--hyperparam", "batch_size=16"]
TINY = {
    "cem": ES_TINY,
    "cmaes": ES_TINY,
    "cem-force": ES_TINY,
    "ppo": ["--timesteps", "48", "--n-envs", "2", *PPO_SMALL],  # with TensorBoard
    "ppo-force": [*SB3_TINY, *PPO_SMALL],
    "a2c": SB3_TINY,
    "a2c-force": SB3_TINY,
    "dqn": SB3_TINY,
    "csnn": ["--trajectories", "6", "--generations", "1", "--validation-ics", "2"],
    "dagger": DAGGER_TINY,
}


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_every_algorithm_trains_saves_and_logs(algo, tmp_path, capsys):
    out = tmp_path / f"{algo}.pt"
    t0 = time.monotonic()
    rc = main([algo, "--out", str(out), "--seed", "3", *QUIET, "--json", "-", *TINY[algo]])
    wall = time.monotonic() - t0
    assert rc == 0
    printed = capsys.readouterr()
    summary = json.loads(printed.out)  # `--json -`: stdout is the JSON alone, the table on stderr
    count, unit = summary["updates"]["count"], summary["updates"]["unit"].removesuffix("s")
    counted = f"{count} {unit}" if count == 1 else f"{count} {unit}s"  # 1 epoch, 48 timesteps
    assert printed.err.startswith(f"csched-train {algo} (seed 3): {counted} in ")
    assert summary["algorithm"] == algo and summary["seed"] == 3
    assert summary["config"]["algorithm"] == algo
    if algo == "csnn":
        sched = load_csnn(out)
        assert sched.action_kind == "index" and sched.trainer["algorithm"] == "csnn"
        assert set(sched(c.benchmark_ics(5))) <= {0, 1, 2}
        trainer = sched.trainer
    else:
        art = c.load_policy(out)
        trainer = art.trainer
        assert art.action_kind == ("force" if algo.endswith("-force") else "index")
        assert art.policy.architecture["hidden"] == [64, 64]
    assert trainer["algorithm"] == algo and trainer["seed"] == 3
    assert trainer["config"] == summary["config"]
    assert 0 < trainer["elapsed_s"] <= wall
    rows = list(csv.DictReader((tmp_path / f"{algo}.train.csv").open()))
    assert rows and all(float(r["elapsed_s"]) > 0 for r in rows)
    assert (tmp_path / f"{algo}.curve.png").read_bytes()[:4] == b"\x89PNG"
    if algo == "ppo":
        assert list((tmp_path / "ppo_tb").rglob("events.out.tfevents.*"))
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_summary_table_and_json_match_the_logged_row_of_the_kept_candidate(tmp_path, capsys):
    out, doc = tmp_path / "cem.pt", tmp_path / "summary.json"
    more = shlex.split("--generations 3 --validate-every 2 --validation-ics 8")
    argv = ["cem", "--out", str(out), "--no-progress", "--json", str(doc), *ES_TINY, *more]
    assert main(argv) == 0
    table = capsys.readouterr().out
    summary = json.loads(doc.read_text())
    sel = summary["selected"]
    rows = {int(r["generation"]): r for r in csv.DictReader((tmp_path / "cem.train.csv").open())}
    row = rows[sel["generation"]]
    prefix = "val_" if sel["source"] == "mean" else "val_best_"
    assert float(row[prefix + "cost"]) == pytest.approx(sel["val_cost"], rel=1e-5)
    assert float(row[prefix + "fail_rate"]) == pytest.approx(sel["val_fail_rate"], rel=1e-5)
    assert sel["row"]["generation"] == sel["generation"]
    bench = summary["benchmark"]
    assert bench["vf"]["failures"] == 55 and bench["heuristic"]["failures"] == 51
    assert bench["beats_vf"] == (bench["policy"]["failures"] < 55)
    assert f"kept: generation {sel['generation']}" in table
    assert f"{bench['policy']['failures']} / 350" in table and "55 / 350" in table
    word = "beats" if bench["beats_heuristic"] else "does NOT beat"
    assert f"{word} the heuristic" in table
    assert set(bench["reference"]["schedule"].split(" -> ")) <= {"SM", "VF", "LQR"}


def test_verdict_on_equal_failures_names_the_costs_that_decide_it():
    def row(failures, cost):
        return {"failures": failures, "mean_cost": cost}

    bench = {"policy": row(51, 159.32), "vf": row(55, 173.94), "heuristic": row(51, 160.37)}
    bench |= {f"beats_{k}": beats(bench["policy"], bench[k]) for k in ("vf", "heuristic")}
    assert verdict(bench) == (
        "beats VF alone (51 < 55 failures); beats the heuristic "
        "(51 = 51 failures, mean J 159.32 < 160.37)"
    )
    bench["heuristic"] = row(51, 150.0)
    bench["beats_heuristic"] = beats(bench["policy"], bench["heuristic"])
    assert verdict(bench).endswith(
        "does NOT beat the heuristic (51 = 51 failures, mean J 159.32 > 150.00)"
    )


def _toml(tmp_path, text: str):
    path = tmp_path / "train.toml"
    path.write_text(text)
    return path


def test_config_round_trip_and_a_flag_overrides_the_config(tmp_path, capsys):
    assert main(["cem", "--print-config", *ES_TINY, "--seed", "4"]) == 0
    printed = capsys.readouterr().out
    config = _toml(tmp_path, printed)
    out = tmp_path / "p.pt"
    assert main(["--config", str(config), "--out", str(out), "--no-progress", "--no-eval"]) == 0
    capsys.readouterr()
    assert c.load_policy(out).trainer["config"] == tomllib.loads(printed)
    assert main(["--config", str(out), "--print-config"]) == 0
    assert capsys.readouterr().out == printed
    assert main(["--config", str(config), "--std0", "0.2", "--print-config"]) == 0
    changed = tomllib.loads(capsys.readouterr().out)
    assert changed["es"]["std0"] == 0.2
    assert {**changed["es"], "std0": None} == {**tomllib.loads(printed)["es"], "std0": None}
    assert main(["--config", str(config), "--budget", "2m", "--print-config"]) == 0
    assert tomllib.loads(capsys.readouterr().out)["budget"] == {"seconds": 120.0}


def test_presets_and_defaults(capsys):
    assert main(["cem", "--print-config"]) == 0
    recipe = tomllib.loads(capsys.readouterr().out)
    assert recipe["es"]["init"] == "heuristic" and recipe["es"]["std0"] == 0.05
    assert main(["cem", "--preset", "paper", "--print-config"]) == 0
    paper = tomllib.loads(capsys.readouterr().out)
    assert paper["es"]["std0"] == 2.5 and paper["es"]["init"] == "random"
    assert paper["curriculum"]["start"] == 0.02


@pytest.mark.parametrize(
    "argv, message",
    [
        (["cem"], "needs --budget"),
        (["cem", "--budget", "soon"], "bad duration"),
        (["cem", "--budget", "5"], "has no unit: give 5s, 5m or 5h"),
        (["cem", "--budget", "5"], "has no unit: give 5s, 5m or 5h"),
        (["cem", "--std0", "nan"], "--std0: must be a finite number > 0"),
        (["cem", "--seed", "-1"], "--seed: must be an integer >= 0"),
        (["cem", "--generations", "0"], "--generations: must be an integer >= 1"),
        (["cem", "--hidden", "16,x"], "--hidden: must be 1 to 8 comma-separated layer widths"),
        (["cem", "--generations", "1", "--resume", "missing.pt"], "no such file"),
        (["ppo", "--timesteps", "8", "--hyperparam", "oops"], "KEY=VALUE"),
        (["ppo", "--timesteps", "8", "--hyperparam", "bogus=1"], "bogus: PPO takes no such"),
        (["dqn", "--timesteps", "8", "--popsize", "4"], "--popsize does not apply to dqn"),
        (["csnn", "--hidden", "32,16"], "two hidden layers of one width"),
        (["--generations", "1"], "no algorithm"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, tmp_path, capsys):
    argv = [*argv, "--out", str(tmp_path / "x.pt"), "--no-progress"]
    argv = [a if a != "missing.pt" else str(tmp_path / a) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("csched-train: error:") and message in err[0]
    assert not (tmp_path / "x.pt").exists()


@pytest.mark.parametrize(
    "text, message",
    [
        ('algorithm = "cem"\n[es]\nstd0 = nan\n', "es.std0 must be a finite number"),
        ('algorithm = "cem"\n[es]\nbogus = 1\n', "unknown setting es.bogus"),
        ('algorithm = "cem"\nwho = 1\n', "unknown setting 'who'"),
        ('algorithm = "cem"\n[es]\npopsize = "many"\n', "es.popsize must be an integer"),
        ('algorithm = "cem"\n[budget]\nseconds = "soon"\n', "bad duration"),
        ("algorithm = [", "not valid TOML"),
    ],
)
def test_a_bad_config_file_is_one_line_naming_the_setting(text, message, tmp_path, capsys):
    config = _toml(tmp_path, text)
    assert main(["--config", str(config), "--print-config"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and str(config) in err[0]


def test_output_paths_are_checked_before_anything_heavy_is_imported(tmp_path):
    """--out naming a directory, or below a file, fails before torch is even imported."""
    afile = tmp_path / "afile"
    afile.write_text("")
    for out in (tmp_path, afile / "policy.pt"):
        code = (
            "import sys; from csched.trainer.cli import main; "
            f"rc = main(['cem', '--generations', '1', '--out', {str(out)!r}]); "
            "print(rc, 'torch' in sys.modules)"
        )
        res = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=120
        )
        assert res.stdout.split() == ["2", "False"], res.stderr
        assert res.stderr.count("\n") == 1 and "--out" in res.stderr


@pytest.mark.parametrize("address", ["closed", "garbage"])
def test_executor_ray_checks_ray_address_before_any_work(tmp_path, address):
    """A dead or malformed RAY_ADDRESS is one line and exit 2 before torch (or Ray) is imported,
    as fast as the command starts; loopback only."""
    if address == "closed":
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            address = f"127.0.0.1:{s.getsockname()[1]}"
    out = tmp_path / "p.pt"
    code = (
        "import sys; from csched.trainer.cli import main; "
        f"rc = main(['cem', '--executor', 'ray', '--workers', '2', '--out', {str(out)!r}]); "
        "print(rc, 'torch' in sys.modules, 'ray' in sys.modules)"
    )
    env = {**os.environ, "RAY_ADDRESS": address}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         timeout=120)  # fmt: skip
    assert res.stdout.split() == ["2", "False", "False"], res.stderr
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"csched-train: error: RAY_ADDRESS={address}: ")
    assert not out.exists()


def test_resume_continues_counts(tmp_path, capsys):
    first = tmp_path / "a.pt"
    assert main(["cem", "--out", str(first), "--no-progress", "--no-eval", *ES_TINY]) == 0
    second = tmp_path / "b.pt"
    rc = main(["cem", "--out", str(second), "--resume", str(first), "--std0", "0.01", *QUIET])
    assert rc == 0
    assert "resuming with es.std0 = 0.01 (was 0.05)" in capsys.readouterr().err
    a, b = c.load_policy(first), c.load_policy(second)
    assert b.trainer["generations"] == a.trainer["generations"] + 1  # the recorded budget again
    assert b.trainer["resumed_from"] == a.sha256
    assert b.trainer["config"]["es"]["popsize"] == 4  # the first run's settings carried over
    start = next(csv.DictReader((tmp_path / "b.train.csv").open()))  # the saved mean, validated
    assert int(start["generation"]) == a.trainer["generations"]
    for key in ("val_fail_rate", "val_cost"):
        assert float(start[key]) == pytest.approx(a.trainer["selected"][key], rel=1e-5)


def test_a_model_made_before_configs_were_recorded_resumes_with_flags(tmp_path, capsys):
    shipped = Path(__file__).resolve().parents[1] / "models" / "cem.pt"  # its config predates it
    assert main(["--config", str(shipped), "--print-config"]) == 2
    err = capsys.readouterr().err
    assert "records no training config" in err and "configs/" in err
    out = tmp_path / "more.pt"
    assert main(["cem", "--resume", str(shipped), "--out", str(out), *QUIET, *ES_TINY]) == 0
    art = c.load_policy(out)
    assert art.trainer["resumed_from"] == c.load_policy(shipped).sha256
    assert art.trainer["generations"] == c.load_policy(shipped).trainer["generations"] + 1


def test_resume_refuses_a_force_policy_for_an_index_trainer(force_policy_file, tmp_path, capsys):
    rc = main(
        [
            "cem",
            "--generations",
            "1",
            "--resume",
            str(force_policy_file),
            "--out",
            str(tmp_path / "x.pt"),
            "--no-progress",
        ]
    )
    assert rc == 2 and "cannot continue it" in capsys.readouterr().err


def test_a_killed_run_leaves_the_previous_policy_and_log_byte_identical(tmp_path, capsys):
    out = tmp_path / "p.pt"
    assert main(["cem", "--out", str(out), "--no-progress", "--no-eval", *ES_TINY]) == 0
    before = {p: p.read_bytes() for p in (out, tmp_path / "p.train.csv")}
    proc = _logging_run(["--no-eval", *ES_TINY], out, output=subprocess.DEVNULL)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    assert {p: p.read_bytes() for p in before} == before


def _logging_run(flags: list[str], out, output: int) -> subprocess.Popen:
    """A long `csched-train cem` writing `out`, once its log holds a few generations (stdout and
    stderr go to `output`); killed if that does not come."""
    argv = ["cem", "--out", str(out), "--no-progress", *flags, "--generations", "100000"]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            f"from csched.trainer.cli import main; raise SystemExit(main({argv!r}))",
        ],
        stdout=output,
        stderr=output,
        text=True,
    )

    def logged() -> bool:
        assert proc.poll() is None, "the training ended early"
        return any(
            p.name.startswith(f".{out.stem}.train.csv") and p.stat().st_size > 400
            for p in out.parent.iterdir()
        )

    try:
        wait_for(logged, 120, "a few logged generations")
    except BaseException:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        raise
    return proc


def test_sigterm_saves_the_best_so_far_skips_the_benchmark_and_exits_143(tmp_path):
    """A batch system's time limit (SIGTERM) ends a run as Ctrl-C does, with 128 + 15."""
    out = tmp_path / "p.pt"
    proc = _logging_run(ES_TINY, out, output=subprocess.PIPE)
    try:
        os.kill(proc.pid, signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    assert proc.returncode == 128 + signal.SIGTERM, stderr
    assert (
        stderr.strip().splitlines()[-1] == f"csched-train: terminated; best-so-far saved to {out}"
    )
    assert "Traceback" not in stderr and "benchmark:" not in stdout
    art = c.load_policy(out)
    assert art.trainer["stop_reasons"] == {"terminated": "SIGTERM"}
    with (tmp_path / "p.train.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) >= 2 and rows[-1]["val_fail_rate"]  # the last candidate was validated
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.curve.png", "p.pt", "p.train.csv"]


def test_hidden_widths_reach_the_artifact_export_and_the_c_header(tmp_path, capsys):
    from csched.export import generate_c_header

    out = tmp_path / "small.pt"
    assert main(["cem", "--hidden", "8,8", "--out", str(out), *QUIET, *ES_TINY]) == 0
    art = c.load_policy(out)
    assert art.policy.architecture["hidden"] == [8, 8]
    assert art.trainer["config"]["hidden"] == [8, 8]
    header = generate_c_header(art)
    assert "5-8-8-3" in header and "5-64-64-3" not in header
