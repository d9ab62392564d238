"""SB3 actors and Q-networks convert into a plain `SchedulerPolicy` with identical outputs; the
success curriculum drives the VecEnv."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import csched as c
from csched.trainer.budget import Budget
from csched.trainer.sb3 import SB3Trainer, load_into_model, to_scheduler_policy


def _model(algo: str):
    hp = {"n_steps": 8, "batch_size": 16} if algo == "ppo" else None
    tr = SB3Trainer(algo, seed=0, n_envs=2, hyperparams=hp)
    return tr, tr._make_model(Budget(timesteps=100))


def _obs(n: int = 500) -> torch.Tensor:
    states = c.benchmark_ics(n, seed=1)
    return torch.from_numpy(c.observe(states))


@pytest.mark.parametrize("algo", ["ppo", "a2c", "dqn"])
def test_converted_policy_matches_the_sb3_network(algo):
    _, model = _model(algo)
    obs = _obs()
    with torch.no_grad():
        if algo == "dqn":
            ref = model.q_net(obs)
        else:
            ref = model.policy.action_net(model.policy.mlp_extractor.forward_actor(obs))
    policy = to_scheduler_policy(model)
    assert policy.architecture == {"n_in": 5, "hidden": [64, 64], "n_out": 3, "activation": "relu"}
    with torch.no_grad():
        torch.testing.assert_close(policy(obs), ref)
    actions, _ = model.predict(obs.numpy(), deterministic=True)
    np.testing.assert_array_equal(policy(obs).argmax(1).numpy(), actions)


def test_resume_copies_weights_into_the_sb3_network():
    _, model = _model("ppo")
    torch.manual_seed(7)
    saved = c.SchedulerPolicy()
    load_into_model(model, saved)
    with torch.no_grad():
        torch.testing.assert_close(to_scheduler_policy(model)(_obs(50)), saved(_obs(50)))


def test_force_actor_converts_to_a_force_policy():
    tr = SB3Trainer("ppo-force", seed=0, n_envs=2, hyperparams={"n_steps": 8, "batch_size": 16})
    model = tr._make_model(Budget(timesteps=100))
    policy = to_scheduler_policy(model)
    assert policy.sizes[-1] == 1
    obs = _obs(50)
    with torch.no_grad():
        mean = model.policy.action_net(model.policy.mlp_extractor.forward_actor(obs))
        torch.testing.assert_close(policy(obs), mean)


def test_curriculum_callback_raises_difficulty_when_episodes_succeed():
    from csched.trainer.curriculum import SuccessCurriculum

    tr = SB3Trainer("a2c", seed=0, n_envs=4, curriculum=SuccessCurriculum(window=4, promote=0.5),
                    validate_every=0)  # fmt: skip
    tr.learn(Budget(timesteps=4 * 505))  # every env finishes one 500-step episode
    assert tr.curriculum.difficulty in (pytest.approx(0.2), pytest.approx(0.05))
    np.testing.assert_allclose(tr.model.get_env().difficulty, tr.curriculum.difficulty)
    assert tr.trainer_info()["timesteps"] >= 4 * 505


def test_resume_starts_from_the_saved_weights_and_continues_counts(tmp_path):
    first = SB3Trainer("a2c", seed=0, n_envs=2, validate_every=0)
    first.learn(Budget(timesteps=40))
    art = first.save(tmp_path / "a2c.pt")
    back = c.load_policy(art.path)
    resumed = {**back.trainer, "difficulty": 0.3, "sha256": back.sha256}
    second = SB3Trainer("a2c", seed=1, n_envs=2, init_policy=back.policy, resumed=resumed,
                        validate_every=0)  # fmt: skip
    assert second.curriculum.difficulty == 0.3
    model = second._make_model(Budget(timesteps=40))
    with torch.no_grad():
        torch.testing.assert_close(to_scheduler_policy(model)(_obs(20)), back.policy(_obs(20)))
    second.model = model
    second.learn(Budget(timesteps=40))
    info = second.trainer_info()
    assert info["timesteps"] >= back.trainer["timesteps"] + 40
    assert info["resumed_from"] == back.sha256
