"""The CSNN baseline: datasets, cost-to-go nets, the argmin rule, its own safe file format."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

import csched as c
from csched.csnn import load_csnn
from csched.errors import PolicyFileError
from csched.trainer.budget import Budget
from csched.trainer.config import resolve_config
from csched.trainer.csnn import CSNNTrainer, discounted_costs, make_dataset


def csnn_config(**csnn):
    settings = {"trajectories": 30, "validate_every": 0, "validation_ics": 0, **csnn}
    return resolve_config(overrides={"algorithm": "csnn", "csnn": settings})


def test_discounted_cost_to_go_recursion():
    traj = c.rollout(c.benchmark_ics(2), c.ConstantScheduler(c.LQR), steps=5)
    g = discounted_costs(traj, 0.5)
    q = (traj.states**2) @ np.array([1.0, 1.0, 5.0, 1.0])
    np.testing.assert_allclose(g[:, 0], q[:, 0] + 0.5 * g[:, 1])
    np.testing.assert_allclose(g[:, -1], 2.0 * q[:, -1])
    x, y = make_dataset(c.VF, 4, np.random.default_rng(0), samples_per_trajectory=3, steps=20)
    assert x.shape == (12, 4) and y.shape == (12,) and (y > 0).all()


def test_trains_saves_and_loads_as_an_index_scheduler(tmp_path):
    tr = CSNNTrainer(csnn_config(), steps=100)
    tr.learn(Budget(generations=3))
    assert tr.epoch == 3
    path = tr.save(tmp_path / "csnn.pt")
    back = load_csnn(path)
    states = c.benchmark_ics(40, seed=3)
    np.testing.assert_array_equal(back(states), tr.scheduler()(states))
    np.testing.assert_array_equal(back(states), np.argmin(back.costs(states), axis=1))
    assert back.name == "csnn" and back.action_kind == "index"
    assert back.trainer["config"]["csnn"]["trajectories"] == 30
    traj = c.rollout(states[:3], back, steps=10)
    assert set(np.unique(traj.indices)) <= {0, 1, 2}


def test_hidden_width_and_resume(tmp_path):
    tr = CSNNTrainer(resolve_config(overrides={"algorithm": "csnn", "hidden": [16, 16],
                                               "csnn": {"trajectories": 10, "validation_ics": 4}}),
                     steps=50)  # fmt: skip
    tr.learn(Budget(generations=2))
    path = tr.save(tmp_path / "csnn16.pt")
    assert load_csnn(path).nets[0].hidden == 16
    again = CSNNTrainer.load(path)
    assert again.epoch == 2 and again.resumed_from == load_csnn(path).sha256
    again.steps = 50
    again.learn(Budget(generations=1))
    assert again.trainer_info()["generations"] == 3
    assert again.trainer_info()["elapsed_s"] > tr.trainer_info()["elapsed_s"]  # the first run's too


def test_load_csnn_refuses_foreign_and_code_carrying_files(tmp_path, policy_file):
    with pytest.raises(PolicyFileError, match="not a CSNN file"):
        load_csnn(policy_file)
    evil = tmp_path / "evil.pt"
    torch.save({"format": "csched-csnn", "payload": pickle.loads(pickle.dumps(Budget(1.0)))}, evil)
    with pytest.raises(PolicyFileError, match="refused"):
        load_csnn(evil)
    with pytest.raises(PolicyFileError, match="no such file"):
        load_csnn(tmp_path / "missing.pt")
    (tmp_path / "junk.pt").write_bytes(b"not torch")
    with pytest.raises(PolicyFileError, match="not a readable"):
        load_csnn(tmp_path / "junk.pt")
