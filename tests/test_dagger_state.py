"""The DAgger run state beside the policy file: `--resume` continues the run itself (2 + 2
iterations give the network of 4, to the bit), and a damaged, foreign or mismatched state is
refused in one line that says how to go on."""

from __future__ import annotations

import csv
import shutil

import pytest
import torch
from test_train_dagger import dagger_config

import csched as c
from csched.errors import PolicyFileError
from csched.trainer.budget import Budget
from csched.trainer.cli import main
from csched.trainer.dagger import DAggerTrainer
from csched.trainer.dagger_state import read_state, state_path

CONFIG = dict(rollouts=4, label_every=50, epochs=3)
TIMING = ("elapsed_s", "label_s")


def _equal(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_resumed_run_is_the_run_it_continues_to_the_bit(tmp_path):
    config = dagger_config(**CONFIG)
    whole = DAggerTrainer(config).learn(Budget(generations=4))
    whole.save(tmp_path / "whole.pt")
    half = DAggerTrainer(config).learn(Budget(generations=2))
    half.save(tmp_path / "half.pt")
    assert state_path(tmp_path / "half.pt") == tmp_path / "half.pt.state"

    again = DAggerTrainer.load(tmp_path / "half.pt", config)
    assert again.iteration == 2 and again.continues_run
    assert "continuing the run" in again.resume_notes[0]
    again.learn(Budget(generations=2))
    again.save(tmp_path / "half.pt")

    rows = {r["iteration"]: r for r in whole.history}
    for row in again.history[-2:]:  # iterations 3 and 4: every figure the same
        assert {k: v for k, v in row.items() if k not in TIMING} == {
            k: v for k, v in rows[row["iteration"]].items() if k not in TIMING
        }
    assert whole.snapshot is not None and again.snapshot is not None
    assert _equal(whole.snapshot.network, again.snapshot.network)  # the last network
    a, b = c.load_policy(tmp_path / "whole.pt"), c.load_policy(tmp_path / "half.pt")
    assert _equal(a.policy.state_dict(), b.policy.state_dict())  # the kept one
    assert a.trainer["selected"] == b.trainer["selected"]
    assert a.trainer["samples"] == b.trainer["samples"] == len(again.snapshot.labels)
    assert b.trainer["generations"] == 4


def test_a_resumed_runs_log_reads_as_the_whole_runs(tmp_path):
    args = ["dagger", "--rollouts", "4", "--label-every", "50", "--label-horizon", "100",
            "--epochs", "3", "--validation-ics", "8", "--no-eval", "--no-progress"]  # fmt: skip
    whole, half = tmp_path / "whole.pt", tmp_path / "half.pt"
    assert main([*args, "--generations", "4", "--out", str(whole)]) == 0
    assert main([*args, "--generations", "2", "--out", str(half)]) == 0
    assert main([*args, "--generations", "2", "--resume", str(half), "--out", str(half)]) == 0

    def rows(path):
        with path.with_suffix(".train.csv").open(newline="") as fh:
            return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(fh)]

    assert [r["iteration"] for r in rows(half)] == ["1", "2", "3", "4"]
    assert rows(half) == rows(whole)
    assert _equal(c.load_policy(whole).policy.state_dict(), c.load_policy(half).policy.state_dict())


def test_a_damaged_earlier_log_loses_only_its_bad_rows(tmp_path):
    from types import SimpleNamespace

    from csched.trainer.training_log import TrainingLog

    earlier = tmp_path / "old.train.csv"
    earlier.write_bytes(b"iteration,agreement\n1,0.5\nx\xff,0.6\n3,0.7\n9,0.9\n")
    trainer = SimpleNamespace(log_fields=("iteration", "agreement"), x_key="iteration",
                              curve_keys=("agreement",), algorithm="dagger", seed=0,
                              continues_run=True, progress_start=lambda: 3)  # fmt: skip
    log = TrainingLog(tmp_path / "new.train.csv", commit_on_end=False, earlier=earlier)
    log.on_start(trainer)
    log.on_end(trainer)
    log.commit()
    with (tmp_path / "new.train.csv").open(newline="") as fh:
        assert [r["agreement"] for r in csv.DictReader(fh)] == ["0.5", "0.7"]


def test_without_its_state_a_resumed_run_says_it_restarts_the_data_set(tmp_path, capsys):
    args = ["dagger", "--generations", "1", "--rollouts", "3", "--label-every", "50",
            "--epochs", "2", "--validation-ics", "4", "--no-eval", "--no-progress"]  # fmt: skip
    out = tmp_path / "d.pt"
    assert main([*args, "--out", str(out)]) == 0
    state_path(out).unlink()
    capsys.readouterr()
    assert main([*args, "--resume", str(out), "--out", str(out)]) == 0
    assert "no run state beside" in capsys.readouterr().err
    assert state_path(out).exists()  # written again: the next resume continues this run
    capsys.readouterr()
    assert main([*args, "--resume", str(out), "--out", str(out)]) == 0
    assert "continuing the run in" in capsys.readouterr().err


@pytest.fixture
def saved(tmp_path):
    """A 2-iteration run's policy file; its state lies beside it."""
    config = dagger_config(**CONFIG)
    path = DAggerTrainer(config).learn(Budget(generations=2)).save(tmp_path / "d.pt")
    return path, config


def _rewrite(path, **fields) -> None:
    doc = torch.load(path, weights_only=True)
    torch.save({**doc, **fields}, path)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda p: p.write_bytes(p.read_bytes()[:2000]), "not a readable torch file"),
        (lambda p: _rewrite(p, format="csched-policy"), "format: must be one of"),
        (lambda p: _rewrite(p, policy_sha256="0" * 64), "another run of this policy file"),
        (lambda p: _rewrite(p, labels=torch.full((80,), 7)), "not a controller"),
        (lambda p: _rewrite(p, weights=torch.zeros(3)), "weights: must be"),
        (lambda p: _rewrite(p, weights=-torch.ones(80)), "negative loss weight"),
        (lambda p: _rewrite(p, rng="{}"), "not a PCG64 generator state"),
        (lambda p: _rewrite(p, batch_rng=torch.zeros(4, dtype=torch.uint8)), "not a torch gen"),
        (
            lambda p: _rewrite(p, iteration=10**15),
            "iteration: must be an integer from 1 to 1000000",
        ),
    ],
    ids=[
        "truncated",
        "foreign",
        "other-run",
        "label",
        "weights",
        "negative",
        "rng",
        "torch-rng",
        "iteration",
    ],
)
def test_a_damaged_or_mismatched_state_is_refused_naming_the_field(saved, change, message):
    path, config = saved
    state = state_path(path)
    change(state)
    with pytest.raises(PolicyFileError, match=message) as err:
        DAggerTrainer.load(path, config)
    assert str(state) in str(err.value) and "delete it to resume" in str(err.value)


def test_a_state_that_would_run_code_is_refused(saved):
    path, config = saved
    doc = torch.load(state_path(path), weights_only=True)
    torch.save({**doc, "best": {"payload": shutil.rmtree}}, state_path(path))
    with pytest.raises(PolicyFileError, match="could run code"):
        DAggerTrainer.load(path, config)


def test_the_cli_refuses_a_damaged_state_in_one_line(saved, capsys):
    path, _ = saved
    state_path(path).write_bytes(b"junk")
    args = ["dagger", "--generations", "1", "--resume", str(path), "--out", str(path)]
    assert main([*args, "--no-eval", "--no-progress"]) != 0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "delete it to resume" in err and "Traceback" not in err


def test_a_run_that_fine_tuned_last_leaves_no_state(saved):
    path, _ = saved
    tuned = DAggerTrainer.load(path, dagger_config(**CONFIG, finetune_generations=1))
    tuned.learn(Budget(generations=1)).save(path)
    assert tuned.history[-1]["driver"] == "cem"
    assert not state_path(path).exists()  # its CEM generations are no DAgger iterations


def test_the_state_is_read_back_as_written(saved):
    path, _ = saved
    art = c.load_policy(path)
    shapes = {k: tuple(v.shape) for k, v in art.policy.state_dict().items()}
    state = read_state(state_path(path), shapes, art.sha256)
    assert state.iteration == 2 and len(state.obs) == len(state.labels) == len(state.weights)
    assert state.best is not None and _equal(
        {k: v for k, v in state.best["network"].items()}, art.policy.state_dict()
    )
    assert (
        state.selected_row is not None
        and state.selected_row["iteration"] == state.best["iteration"]
    )
