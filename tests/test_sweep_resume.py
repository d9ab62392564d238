"""A resumed sweep keeps a finished trial only when it checks out: result.json unedited (its own
digest), the policy a regular file whose sha256 and content digest are the ones recorded, and
loadable; a trial directory that is a symbolic link is refused before anything is written."""

from __future__ import annotations

import json

import pytest

from csched.artifact import load_policy
from csched.errors import ConfigError
from csched.trainer.sweep import read_sweep
from csched.trainer.sweep.cli import main
from csched.trainer.sweep.results import RESULT, finished_row, record_trial, trial_dir

SWEEP = """
budget = { generations = 1 }
[grid]
algorithm = ["cem"]
seed = [0, 1]
"""


def _outcome(policy_bytes: bytes) -> dict:
    bench = {"policy": {"failures": 57, "episodes": 350, "fail_rate": 57 / 350,
                        "mean_cost": 150.0, "switches_per_episode": 2.0}}  # fmt: skip
    summary = {"benchmark": bench, "updates": {"count": 1, "unit": "generation"}, "elapsed_s": 1}
    return {"status": "ok", "summary": summary, "wall_s": 2.0,
            "files": {"policy.pt": policy_bytes, "summary.json": b"{}"}}  # fmt: skip


@pytest.fixture
def finished(tmp_path, policy_file):
    """A sweep in tmp_path/out whose first trial finished (with `policy_file` as its policy)."""
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    sweep = read_sweep(path)
    out = tmp_path / "out"
    trial = sweep.trials[0]
    record_trial(out, trial, _outcome(policy_file.read_bytes()))
    return out, trial, path


def test_result_records_the_policy_digest_and_a_clean_resume_keeps_it(finished, policy_file):
    out, trial, _ = finished
    doc = json.loads((trial_dir(out, trial) / RESULT).read_text())
    art = load_policy(policy_file)
    assert (doc["policy_sha256"], doc["policy_digest"]) == (art.sha256, art.digest)
    row, problem = finished_row(out, trial)
    assert problem is None and row is not None and row["reused"] and row["failures"] == 57
    assert (row["policy_sha256"], row["policy_digest"]) == (art.sha256, art.digest)


def test_a_trial_whose_policy_does_not_load_is_recorded_as_failed(tmp_path):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text(SWEEP)
    trial = read_sweep(sweep).trials[0]
    row = record_trial(tmp_path / "out", trial, _outcome(b"garbage"))
    assert row["status"] == "failed" and row["error"].startswith("its policy does not load: ")
    assert finished_row(tmp_path / "out", trial) == (None, None)


def _garbage(directory):
    (directory / "policy.pt").write_bytes(b"not a policy")


def _symlink(directory):
    real = directory.parent.parent / "elsewhere.pt"
    (directory / "policy.pt").rename(real)
    (directory / "policy.pt").symlink_to(real)


def _other_policy(directory):
    import torch

    import csched as c

    torch.manual_seed(1)
    c.save_policy(directory / "policy.pt", c.SchedulerPolicy(), trainer={"algorithm": "other"})


def _edited_result(directory):
    doc = json.loads((directory / RESULT).read_text())
    doc["failures"] = 0
    (directory / RESULT).write_text(json.dumps(doc))


def _missing_digest(directory):  # a result.json of an older csched: no digest, so no trust
    doc = json.loads((directory / RESULT).read_text())
    del doc["digest"]
    (directory / RESULT).write_text(json.dumps(doc))


@pytest.mark.parametrize(
    ("tamper", "reason"),
    [
        (_garbage, "policy.pt"),
        (_symlink, "not a regular file"),
        (_other_policy, "is not the policy result.json recorded"),
        (_edited_result, "was edited"),
        (_missing_digest, "was edited"),
    ],
)
def test_a_tampered_trial_runs_again(finished, tamper, reason, capsys):
    out, trial, sweep = finished
    tamper(trial_dir(out, trial))
    row, problem = finished_row(out, trial)
    assert row is None and problem is not None and reason in problem
    assert main([str(sweep), "--out", str(out), "--list"]) == 0
    captured = capsys.readouterr()
    assert f"csched-sweep: trial {trial.id} runs again: " in captured.err
    assert all("to run" in line for line in captured.out.splitlines())


@pytest.mark.parametrize("which", ["trial", "trials"])
def test_a_symlinked_trial_directory_is_refused_and_nothing_is_written(finished, which, capsys):
    out, trial, sweep = finished
    target = out.parent / "outside"
    link = trial_dir(out, trial) if which == "trial" else out / "trials"
    link.rename(target)
    link.symlink_to(target, target_is_directory=True)
    before = sorted(p.name for p in target.rglob("*"))
    with pytest.raises(ConfigError, match="is a symbolic link"):
        finished_row(out, trial)
    assert main([str(sweep), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("csched-sweep: error: ") and str(link) in err[0]
    assert sorted(p.name for p in target.rglob("*")) == before  # nothing written through it
    assert link.is_symlink() and not (out / "results.json").exists()
