"""Sweeps and the Ray executors on one local Ray instance of 2 CPUs (started once for the module,
bound to loopback, shut down at the end): a 4-trial sweep with a failing trial and its re-run, a
killed trial seen by a driver that joins with --address, `--executor ray` fitness against the
process pool, `csched-eval --executor ray` against the local run."""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from waiting import wait_for

import csched as c
from csched.evaluation.cli import main as eval_main
from csched.evaluation.ray_executor import RAY_SCRATCH, connect, ray_module
from csched.scratch import scratch_dirs
from csched.trainer.budget import Budget
from csched.trainer.cem import CEM
from csched.trainer.config import resolve_config
from csched.trainer.factory import make_trainer
from csched.trainer.population import PopulationEvaluator, get_flat
from csched.trainer.sections import ESSettings
from csched.trainer.sweep.cli import main as sweep_main
from csched.trainer.sweep.trial import SCRATCH

pytestmark = pytest.mark.slow
MODELS = Path(__file__).resolve().parents[1] / "models"

TINY_ES = """
[settings]
es = { popsize = 8, ics = 2, box_ics = 2, validation_ics = 20, init = "random", validate_every = 0 }
curriculum = { min_steps = 50 }
[algorithms.ppo]
sb3 = { n_envs = 1, tensorboard = false, validation_ics = 20, hyperparams = { n_steps = 64, batch_size = 1 } }
"""  # fmt: skip
"""Tiny ES trials; PPO refuses batch_size = 1 when it is built: a trial that raises."""
FOUR = (
    "budget = { generations = 2, timesteps = 2000 }\n"
    + TINY_ES
    + """
[grid]
algorithm = ["cem", "cmaes", "ppo", "cem-force"]
"""
)
LONG = "budget = { generations = 1000000 }\n" + TINY_ES + '[grid]\nalgorithm = ["cem"]\n'
"""One trial that runs until the test kills its worker."""


@pytest.fixture(scope="module")
def ray_address():
    session = connect(num_cpus=2)
    try:
        yield ray_module().get_runtime_context().gcs_address
    finally:
        session.close()


def _descendants(root: int) -> list[int]:
    """Every process below `root` (from /proc: these are the Ray processes this test started)."""
    parents: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            parents.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [root]
    while todo:
        kids = parents.get(todo.pop(), [])
        out += kids
        todo += kids
    return out


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode().strip()
    except OSError:
        return ""


def _listening(pids: list[int]) -> set[str]:
    """Local addresses of the TCP sockets these processes listen on (hex as in /proc/net)."""
    inodes = set()
    for pid in pids:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                target = os.readlink(fd)
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
        except OSError:
            continue
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in inodes:  # 0A: LISTEN
                found.add(cols[1].split(":")[0])
    return found


LOOPBACK_HEX = {"0100007F", "0000000000000000FFFF00000100007F", "00000000000000000000000001000000"}


def test_the_local_instance_listens_on_loopback_only(ray_address):
    assert ray_address.startswith("127.0.0.1:")
    addresses = _listening([os.getpid(), *_descendants(os.getpid())])
    assert addresses and addresses <= LOOPBACK_HEX, addresses


def test_the_local_instance_keeps_its_files_in_a_scratch_dir_and_runs_no_ui(ray_address):
    """Ray starts its API-server process (dashboard.py) and a dashboard agent unconditionally;
    with include_dashboard=False the server serves no UI and loads only the usage-statistics
    module, which RAY_USAGE_STATS_ENABLED=0 silences. The session files live in a scratch dir
    of this process (`csched.scratch`), not /tmp/ray, and go with the session."""
    mine = [path for path, owner, _ in scratch_dirs(RAY_SCRATCH, Path(tempfile.gettempdir()))
            if owner == os.getpid()]  # fmt: skip
    assert len(mine) == 1 and any(mine[0].glob("session_*")), mine
    commands = [_cmdline(p) for p in _descendants(os.getpid())]
    servers = [cmd for cmd in commands if "ray/dashboard/dashboard.py" in cmd]
    assert servers, commands
    for cmd in servers:
        assert "--disable-frontend" in cmd and "--modules-to-load=UsageStatsHead" in cmd, cmd
        assert f"--temp-dir={mine[0]}" in cmd and "--host=127.0.0.1" in cmd, cmd
    assert os.environ["RAY_USAGE_STATS_ENABLED"] == "0"


def _read(out: Path) -> dict:
    return json.loads((out / "results.json").read_text())


def test_four_trials_one_failing_then_a_rerun_keeps_the_finished_ones(tmp_path, ray_address,
                                                                    capsys):  # fmt: skip
    sweep = tmp_path / "four.toml"
    sweep.write_text(FOUR)
    out = tmp_path / "out"
    argv = [str(sweep), "--out", str(out), "--no-progress"]
    assert sweep_main(argv) == 1  # a trial failed; the sweep went on
    captured = capsys.readouterr()
    rows = _read(out)["trials"]
    assert [r["algorithm"] for r in rows] == ["cem", "cmaes", "ppo", "cem-force"]
    assert [r["status"] for r in rows] == ["ok", "ok", "failed", "ok"]
    assert "batch_size" in rows[2]["error"] and "Traceback" not in captured.err
    assert f"failed: {rows[2]['trial']}: " in captured.out
    assert len((out / "results.csv").read_text().splitlines()) == 1 + 4
    for row in (rows[0], rows[1], rows[3]):
        trial = out / "trials" / row["trial"]
        for name in ("policy.pt", "policy.train.csv", "policy.curve.png", "summary.json",
                     "config.toml", "trial.log", "result.json"):  # fmt: skip
            assert (trial / name).is_file(), (trial, name)
        art = c.load_policy(trial / "policy.pt")
        assert art.trainer["config"]["algorithm"] == row["algorithm"]
        assert art.trainer["command"].startswith("csched-train --config config.toml")
        bench = json.loads((trial / "summary.json").read_text())["benchmark"]["policy"]
        assert row["failures"] == bench["failures"] and 0 <= row["failures"] <= 350
    assert "batch_size" in (out / "trials" / rows[2]["trial"] / "trial.log").read_text()
    assert [(g["configuration"], g["ok"]) for g in _read(out)["configurations"]] == [
        ("cem", 1), ("cmaes", 1), ("ppo", 0), ("cem-force", 1)]  # fmt: skip
    assert (out / "failures.png").read_bytes()[:4] == b"\x89PNG"

    # a re-run keeps the finished trials untouched and runs the failed one again
    results = {r["trial"]: out / "trials" / r["trial"] / "result.json" for r in rows}
    before = {k: p.stat().st_mtime_ns for k, p in results.items() if k != rows[2]["trial"]}
    assert sweep_main(argv) == 1
    assert "4 trials: 3 finished before (kept), 1 to run" in capsys.readouterr().err
    again = _read(out)["trials"]
    assert [r["reused"] for r in again] == [True, True, False, True]
    assert [r["status"] for r in again] == ["ok", "ok", "failed", "ok"]
    assert {k: results[k].stat().st_mtime_ns for k in before} == before


def _trial_workers(prefix: str) -> list[int]:
    """This test's Ray workers running a trial whose id starts with `prefix` (found among this
    test's own processes by the title Ray gives them)."""
    return [p for p in _descendants(os.getpid()) if _cmdline(p).startswith(f"ray::trial {prefix}")]


def _running_trial(prefix: str, proc: subprocess.Popen, timeout_s: float) -> int:
    """The worker pid of trial `prefix` once it runs; the test fails if the driver `proc` ends
    first or nothing starts within `timeout_s`."""

    def started() -> list[int]:
        assert proc.poll() is None, f"the sweep ended before trial {prefix} ran"
        return _trial_workers(prefix)

    return wait_for(started, timeout_s, f"a running trial {prefix}", poll_s=0.5)[0]


def _kill_trial_worker(prefix: str, proc: subprocess.Popen, deadline_s: float) -> int:
    """SIGKILL the Ray worker running the trial whose id starts with `prefix`; its pid."""
    pid = _running_trial(prefix, proc, deadline_s)
    time.sleep(2.0)  # let it get going: a kill in training, not at start-up
    os.kill(pid, signal.SIGKILL)
    return pid


def _trial_dirs_of(pid: int) -> list[Path]:
    """The trial directories worker `pid` made in the temp dir (none once the sweep is over)."""
    where = Path(tempfile.gettempdir())
    return [path for path, owner, _ in scratch_dirs(SCRATCH, where) if owner == pid]


def _long_sweep(tmp_path: Path, ray_address: str, head: str = "") -> tuple[subprocess.Popen, Path]:
    """A `csched-sweep` driver of the LONG sweep (after `head`, top-level keys) joining the
    module's instance, and its --out."""
    sweep = tmp_path / "long.toml"
    sweep.write_text(head + LONG)
    out = tmp_path / "out"
    script = Path(sys.executable).with_name("csched-sweep")
    cmd = [str(script), str(sweep), "--out", str(out), "--address", ray_address, "--no-progress"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True), out


def _driven(
    proc: subprocess.Popen, act: Callable[[subprocess.Popen], int], timeout_s: float
) -> tuple[int, str, str]:
    """`act(proc)` (it returns the trial worker's pid), then the driver's end: (the pid, stdout,
    stderr). The driver is killed if the test fails first."""
    try:
        worker = act(proc)
        stdout, stderr = proc.communicate(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return worker, stdout, stderr


def test_a_killed_trial_is_reported_by_a_driver_joining_with_address(tmp_path, ray_address):
    proc, out = _long_sweep(tmp_path, ray_address)
    worker, stdout, stderr = _driven(proc, lambda p: _kill_trial_worker("cem-", p, 300), 300)
    assert proc.returncode == 1, stderr
    doc = _read(out)
    assert doc["ray"]["address"] == ray_address
    (row,) = doc["trials"]
    assert row["status"] == "failed" and row["error"].startswith("killed: "), row
    assert f"failed: {row['trial']}: killed: " in stdout and "Traceback" not in stderr
    recorded = json.loads((out / "trials" / row["trial"] / "result.json").read_text())
    assert recorded["status"] == "failed"  # recorded, and run again by the next run
    assert _trial_dirs_of(worker) == []  # the driver removed what the killed worker left


def test_a_trial_past_its_timeout_leaves_no_directory(tmp_path, ray_address):
    proc, out = _long_sweep(tmp_path, ray_address, head='timeout = "90s"\n')
    worker, _, stderr = _driven(proc, lambda p: _running_trial("cem-", p, 300), 300)
    assert proc.returncode == 1, stderr
    (row,) = _read(out)["trials"]
    assert row["error"] == "killed: ran past the timeout of 90 s", row
    assert _trial_dirs_of(worker) == []


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_a_stopped_sweep_cancels_its_trials_and_writes_what_it_has(tmp_path, ray_address, sig):
    """Ctrl-C, or a batch system's SIGTERM at its time limit, on the driver: the running trial is
    cancelled, the results are written with it as interrupted, and the exit status is 128 + sig."""
    proc, out = _long_sweep(tmp_path, ray_address)

    def stop(p: subprocess.Popen) -> int:
        worker = _running_trial("cem-", p, 300)
        os.kill(p.pid, sig)
        return worker

    worker, _, stderr = _driven(proc, stop, 120)
    assert proc.returncode == 128 + sig, stderr
    how = "interrupted" if sig == signal.SIGINT else "terminated"
    assert stderr.strip().splitlines()[-1] == (
        f"{how}; 0 finished trials kept in {out}; run the same command to go on".join(
            ["csched-sweep: ", ""]
        )
    )
    assert "Traceback" not in stderr
    doc = _read(out)
    assert doc["interrupted"] is True and doc["stopped_by"] == signal.Signals(sig).name
    assert [r["status"] for r in doc["trials"]] == ["interrupted"]
    wait_for(lambda: not _trial_workers("cem-"), 60, "the cancelled trial's worker to end")
    assert _trial_dirs_of(worker) == []  # removed by the driver on its way out


def _generation() -> tuple[np.ndarray, np.ndarray, dict]:
    torch.manual_seed(0)
    policy = c.SchedulerPolicy()
    solutions = CEM(get_flat(policy), ESSettings(popsize=20, std0=0.3), seed=0).ask()
    return solutions, c.radius_ics(6, 0.5, np.random.default_rng(0)), policy.architecture


def test_executor_ray_gives_the_fitness_of_the_process_pool(ray_address):
    solutions, ics, arch = _generation()
    results = {}
    for executor, workers in (("process", 1), ("process", 2), ("ray", 2)):
        evaluate = PopulationEvaluator(arch, workers=workers, fail_penalty=10.0, executor=executor)
        try:
            results[executor, workers] = evaluate(solutions, ics, 300, 0.5)
        finally:
            evaluate.close()
    reference = results["process", 2]
    for key, got in results.items():
        assert np.array_equal(got.fitness, reference.fitness), key
        assert np.array_equal(got.fail_rate, reference.fail_rate), key
    assert ray_module().is_initialized()  # the pool used the module's instance and left it up


def test_a_pool_that_cannot_get_its_cpus_says_so(ray_address, monkeypatch):
    from csched.trainer import ray_pool
    from csched.trainer.errors import TrainingError

    with pytest.raises(ray_pool.TrainingConfigError, match="needs 3 CPUs; the Ray cluster has 2"):
        ray_pool.RayPool(3)
    holder = ray_pool.RayPool(2)  # both CPUs held
    monkeypatch.setattr(ray_pool, "ACTOR_START_S", 2.0)
    try:
        with pytest.raises(TrainingError, match="1 of 1 Ray workers did not start within 2 s"):
            ray_pool.RayPool(1)
    finally:
        holder.shutdown()


def test_training_with_executor_ray_follows_the_same_path(ray_address):
    """`es.executor = "ray"` (csched-train --executor ray) through the ES trainer: the same
    fitness every generation and the same weights as in-process."""
    runs = {}
    for executor in ("process", "ray"):
        overrides = {"algorithm": "cem", "es.popsize": 8, "es.ics": 2, "es.box_ics": 2,
                     "es.validation_ics": 20, "es.init": "random", "es.executor": executor}  # fmt: skip
        trainer = make_trainer(resolve_config(overrides=overrides))
        runs[executor] = trainer.learn(Budget(generations=3))
    keys = ("fitness_mean", "fitness_best", "fitness_elite", "fail_rate")
    a, b = ([[r[k] for k in keys] for r in runs[e].history] for e in ("process", "ray"))
    assert len(a) == 3 and a == b
    wa, wb = runs["process"].policy.state_dict(), runs["ray"].policy.state_dict()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_csched_eval_executor_ray_gives_the_local_figures(tmp_path, ray_address):
    docs = {}
    for executor in ("local", "ray"):
        target = tmp_path / f"{executor}.json"
        argv = [str(MODELS / "cem.pt"), "heuristic", "--n", "300", "--chunk", "128", "--no-timing",
                "-q", "--executor", executor, "--json", str(target)]  # fmt: skip
        assert eval_main(argv) == 0
        doc = json.loads(target.read_text())
        for result in doc["results"]:
            result.pop("rollout_s", None)
        docs[executor] = doc
    assert docs["ray"] == docs["local"]
