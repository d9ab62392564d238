"""CEM / CMA-ES ask-tell, the batched population rollout, and short ES runs that must learn."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import csched as c
from csched.trainer.budget import Budget, parse_duration
from csched.trainer.cem import CEM
from csched.trainer.cmaes import CMAES
from csched.trainer.config import TrainConfig, resolve_config
from csched.trainer.curriculum import GenerationCurriculum, SuccessCurriculum
from csched.trainer.errors import TrainingConfigError, TrainingError
from csched.trainer.es import ESTrainer
from csched.trainer.population import PopulationEvaluator, PopulationScheduler, get_flat, set_flat
from csched.trainer.sections import CurriculumSettings, ESSettings, SuccessCurriculumSettings


def es_config(algorithm: str = "cem", seed: int = 0, **sections: dict) -> TrainConfig:
    """A small ES config: random init, 3 radius ICs, short episodes, no validation."""
    es = {
        "ics": 3,
        "box_ics": 0,
        "init": "random",
        "validate_every": 0,
        "validation_ics": 0,
        "popsize": 8,
        **sections.pop("es", {}),
    }
    cur = {"start": 0.02, "min_steps": 60, "full_length_at": 1.0, **sections.pop("curriculum", {})}
    return resolve_config(
        overrides={"algorithm": algorithm, "seed": seed, "es": es, "curriculum": cur, **sections}
    )


def _thetas(p: int, seed: int = 0) -> np.ndarray:
    torch.manual_seed(seed)
    return np.stack(
        [
            get_flat(c.SchedulerPolicy())
            + 0.3 * np.random.default_rng(i).standard_normal(get_flat(c.SchedulerPolicy()).size)
            for i in range(p)
        ]
    )


def test_population_scheduler_matches_each_individual_policy():
    thetas = _thetas(4)
    ics = c.radius_ics(3, 0.6, np.random.default_rng(1))
    arch = c.SchedulerPolicy().architecture
    ev = PopulationEvaluator(arch)(thetas, ics, 80, 0.6)
    sched = PopulationScheduler(thetas, arch, 3)
    batched = sched(np.tile(ics, (4, 1))).reshape(4, 3)
    for i, theta in enumerate(thetas):
        single = c.PolicyScheduler(set_flat(c.SchedulerPolicy(), theta))
        traj = c.rollout(ics, single, steps=80, weights=c.SCHEDULER_WEIGHTS, difficulty=0.6)
        assert traj.returns.mean() == pytest.approx(ev.fitness[i], rel=1e-9, abs=1e-12)
        np.testing.assert_array_equal(batched[i], single(ics))


def test_flat_round_trip_and_wrong_length():
    policy = c.SchedulerPolicy()
    theta = get_flat(policy)
    assert theta.size == 5 * 64 + 64 + 64 * 64 + 64 + 64 * 3 + 3
    np.testing.assert_allclose(get_flat(set_flat(c.SchedulerPolicy(), theta)), theta, atol=1e-7)
    with pytest.raises(TrainingError, match="length 4739"):  # a runtime check, not a setting
        set_flat(policy, theta[:-1])


@pytest.mark.parametrize(
    "make",
    [
        lambda x0: CEM(x0, ESSettings(popsize=20, std0=1.0), seed=0),
        lambda x0: CMAES(x0, ESSettings(popsize=20, sigma0=1.0), seed=0),
    ],
)
def test_strategies_climb_a_quadratic(make):
    es = make(np.full(10, 3.0))
    start = -np.sum(es.mean**2)
    for _ in range(40):
        x = es.ask()
        es.tell(x, -np.sum(x**2, axis=1))
    assert -np.sum(es.mean**2) > start / 10


def test_tell_refuses_wrong_lengths():
    es = CEM(np.zeros(3), ESSettings(popsize=4))
    x = es.ask()
    with pytest.raises(TrainingError, match="3 fitness values for 4"):
        es.tell(x, np.zeros(3))
    with pytest.raises(TrainingError, match="NaN"):
        es.tell(x, np.array([0, 1, np.nan, 2]))


def test_setting_errors_are_config_errors_and_runtime_errors_are_not():
    assert issubclass(TrainingConfigError, c.ConfigError)
    assert not issubclass(TrainingError, c.ConfigError)
    assert issubclass(TrainingError, c.CschedError)
    with pytest.raises(
        TrainingConfigError, match=r"ESSettings.popsize must be an integer 2 \.\. 10000, got 1"
    ):
        CEM(np.zeros(3), ESSettings(popsize=1))


def test_cem_stop_reports_convergence():
    es = CEM(np.zeros(2), ESSettings(popsize=4, std0=1e-3, extra_noise=1e-3, std_floor=1e-3))
    x = es.ask()
    es.tell(x, np.zeros(4))
    es.std[:] = 1e-3
    assert "converged" in es.stop()


def test_budget_and_curricula():
    assert parse_duration("10m") == 600 and parse_duration("1.5h") == 5400
    with pytest.raises(TrainingConfigError):
        parse_duration("ten minutes")
    with pytest.raises(TrainingConfigError):
        Budget()
    assert Budget(generations=3).reasons(0.0, 3) == {"generations": "3 >= 3"}
    g = GenerationCurriculum(CurriculumSettings(start=0.02, every=100))
    assert g.difficulty(0) == 0.02 and g.difficulty(250) == pytest.approx(0.12)
    assert g.difficulty(10**6) == 1.0
    s = SuccessCurriculum(SuccessCurriculumSettings(window=4))
    assert s.update([True] * 4) == pytest.approx(0.2)
    assert s.update([False] * 4) == pytest.approx(0.15)


def _learn(seed: int, generations: int = 4) -> ESTrainer:
    cfg = es_config(seed=seed, es={"popsize": 12, "std0": 0.3, "extra_noise": 1e-3})
    return ESTrainer(cfg).learn(Budget(generations=generations))


def test_same_seed_same_result_and_other_seed_differs():
    a, b, other = _learn(3), _learn(3), _learn(4)
    np.testing.assert_array_equal(get_flat(a.policy), get_flat(b.policy))
    assert [r["fitness_mean"] for r in a.history] == [r["fitness_mean"] for r in b.history]
    assert not np.array_equal(get_flat(a.policy), get_flat(other.policy))


@pytest.mark.parametrize("strategy", ["cem", "cmaes"])
def test_fitness_improves_over_the_first_generations(strategy):
    es = {"popsize": 16, "std0": 0.3, "extra_noise": 1e-3, "sigma0": 0.3, "ics": 4}
    cur = {"start": 0.3, "step": 0.0, "min_steps": 100}
    tr = ESTrainer(es_config(strategy, es=es, curriculum=cur))
    tr.learn(Budget(generations=6))
    fit = [r["fitness_mean"] for r in tr.history]
    assert np.mean(fit[-2:]) > fit[0]


def test_tiny_cem_beats_its_random_initial_policy_on_easy_ics():
    easy = c.radius_ics(12, 0.3, np.random.default_rng(5))
    es = {"popsize": 16, "std0": 0.3, "extra_noise": 1e-3, "ics": 6}
    tr = ESTrainer(
        es_config(seed=1, es=es, curriculum={"start": 0.3, "step": 0.0, "min_steps": 150})
    )
    torch.manual_seed(1)  # the trainer's own seeded initial policy
    init_policy = c.SchedulerPolicy()
    initial = c.rollout(
        easy, c.PolicyScheduler(init_policy), steps=150, weights=c.SCHEDULER_WEIGHTS
    )
    tr.learn(Budget(generations=6))
    trained = c.rollout(easy, c.PolicyScheduler(tr.policy), steps=150, weights=c.SCHEDULER_WEIGHTS)
    assert trained.returns.mean() > initial.returns.mean()


def test_callback_false_and_ctrl_c_stop_cleanly_and_keep_a_policy():
    tr = ESTrainer(es_config(es={"std0": 0.3}))
    tr.learn(Budget(generations=50), lambda t, r: r["generation"] < 2)
    assert tr.generation == 2 and "callback" in tr.stop_reasons

    def interrupt(trainer, record):
        raise KeyboardInterrupt

    tr2 = ESTrainer(es_config("cmaes"))
    tr2.learn(Budget(generations=50), interrupt)
    assert tr2.stop_reasons == {"interrupted": "Ctrl-C"} and tr2.generation == 1
    assert np.isfinite(get_flat(tr2.policy)).all()


def test_the_kept_candidate_is_a_validated_logged_one_and_resume_continues(tmp_path):
    cfg = es_config(es={"std0": 0.3, "validate_every": 2, "validation_ics": 4})
    tr = ESTrainer(cfg)
    tr.learn(Budget(generations=3))  # generation 3 is not a multiple of 2: validated at the end
    assert [("val_fail_rate" in r) for r in tr.history] == [False, True, True]
    scored = [
        (r[p + "fail_rate"], r[p + "cost"], r["generation"], src)
        for r in tr.history
        if "val_fail_rate" in r
        for p, src in (("val_", "mean"), ("val_best_", "individual"))
    ]
    best = min(scored, key=lambda t: (t[0], t[1]))
    info = tr.trainer_info()
    assert (info["selected"]["val_fail_rate"], info["selected"]["val_cost"]) == best[:2]
    assert info["selected"]["generation"] == best[2] and info["generations"] == 3
    row = tr.selected_record()
    prefix = "val_" if info["selected"]["source"] == "mean" else "val_best_"
    assert row[prefix + "cost"] == info["selected"]["val_cost"]
    path = tr.save(tmp_path / "p.pt")
    assert c.load_policy(path).trainer["config"] == cfg.to_dict()
    resumed = ESTrainer.load(
        path, es_config(es={"std0": 0.05, "validate_every": 2, "validation_ics": 4})
    )
    back = c.load_policy(path)
    np.testing.assert_allclose(resumed.strategy.mean, get_flat(back.policy))
    assert resumed.resume_changes == {"es.std0": (0.3, 0.05)}
    resumed.learn(Budget(generations=1))
    assert resumed.trainer_info()["generations"] == 4
    assert resumed.trainer_info()["resumed_from"] == back.sha256


def test_load_says_what_differs(tmp_path, force_policy_file):
    path = ESTrainer(es_config()).save(tmp_path / "p.pt")
    with pytest.raises(
        TrainingConfigError, match=r"hidden widths 64,64, and the config asks for 16"
    ):
        ESTrainer.load(path, es_config(hidden=[16]))
    with pytest.raises(TrainingConfigError, match="'force' policy, and cem trains 'index'"):
        ESTrainer.load(force_policy_file, es_config())
    from csched.trainer.sb3 import SB3Trainer

    with pytest.raises(TrainingConfigError, match="made by cem, and SB3Trainer trains ppo"):
        SB3Trainer.load(path)


def test_hidden_widths_reach_the_policy_and_the_population():
    tr = ESTrainer(es_config(hidden=[16, 16], es={"popsize": 4}))
    tr.learn(Budget(generations=1))
    assert tr.policy.architecture["hidden"] == [16, 16]
    assert get_flat(tr.policy).size == 5 * 16 + 16 + 16 * 16 + 16 + 16 * 3 + 3


def test_workers_split_the_population_with_the_same_fitness():
    thetas = _thetas(4)
    ics = c.radius_ics(2, 0.5, np.random.default_rng(2))
    arch = c.SchedulerPolicy().architecture
    one = PopulationEvaluator(arch)(thetas, ics, 40, 0.5)
    ev = PopulationEvaluator(arch, workers=2)
    try:
        two = ev(thetas, ics, 40, 0.5)
    finally:
        ev.close()
    np.testing.assert_allclose(two.fitness, one.fitness, rtol=1e-12)
