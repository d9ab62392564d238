"""DAgger: the states the network visits are labelled by the oracle, the network learns them, and
the distilled policy saves, reloads and continues like any other trainer's."""

from __future__ import annotations

import math
import signal
import tomllib

import numpy as np
import pytest
import torch
from hostile_files import MODELS

import csched as c
from csched.evaluation import OracleScheduler
from csched.shutdown import Terminated
from csched.trainer.budget import Budget
from csched.trainer.callbacks import Callback
from csched.trainer.cli import main
from csched.trainer.config import TrainConfig, resolve_config
from csched.trainer.dagger import DAggerTrainer
from csched.trainer.dagger_state import state_path
from csched.trainer.errors import TrainingConfigError


def dagger_config(seed: int = 0, **dagger: object) -> TrainConfig:
    settings = {"rollouts": 6, "label_every": 25, "label_horizon": 100, "epochs": 20,
                "validation_ics": 8, **dagger}  # fmt: skip
    return resolve_config(overrides={"algorithm": "dagger", "seed": seed, "dagger": settings})


def test_agreement_with_the_oracle_improves_from_iteration_1_to_3():
    tr = DAggerTrainer(dagger_config(first="net"))
    tr.learn(Budget(generations=3))
    agreement = [r["agreement"] for r in tr.history]
    assert [r["iteration"] for r in tr.history] == [1, 2, 3]
    assert agreement[2] > agreement[0] + 0.1
    assert all(r["fit_agreement"] > 0.5 for r in tr.history)
    assert tr.history[-1]["samples"] == sum(r["new_samples"] for r in tr.history)


def test_labels_are_the_oracles_choice_on_the_visited_states():
    tr = DAggerTrainer(dagger_config(first="net", rollouts=3, label_horizon=500))
    states, labels, critical = tr.gather("net")  # every label looks 500 steps ahead
    assert len(states) == len(labels) == len(critical) > 0 and set(np.unique(labels)) <= {0, 1, 2}
    d = tr.settings
    oracle = OracleScheduler(d.oracle_replan, d.oracle_holds, tuple(d.oracle_bases.split(",")),
                             progress=False)  # fmt: skip
    k = 5  # a few states, labelled one at a time with the full episode ahead
    again = [int(oracle.choose(s[None], c.DEFAULT_PLANT.episode_steps)[0]) for s in states[:k]]
    assert labels[:k].tolist() == again


def test_first_iteration_driven_by_the_oracle_and_no_heuristic_warm_start():
    torch.manual_seed(0)
    fresh = c.SchedulerPolicy()
    tr = DAggerTrainer(dagger_config(first="oracle"))
    for a, b in zip(fresh.parameters(), tr.policy.parameters(), strict=True):
        torch.testing.assert_close(a, b)  # the seeded random MLP, not an imitation
    tr.learn(Budget(generations=2))
    assert [r["driver"] for r in tr.history] == ["oracle", "net"]


def test_save_load_and_hidden_widths(tmp_path):
    tr = DAggerTrainer(resolve_config(overrides={"algorithm": "dagger", "hidden": [16, 16],
                                                 "dagger": {"rollouts": 3, "label_every": 50,
                                                            "first": "net", "epochs": 5,
                                                            "validation_ics": 4}}))  # fmt: skip
    tr.learn(Budget(generations=1))
    path = tr.save(tmp_path / "d.pt")
    art = c.load_policy(path)
    assert art.policy.architecture["hidden"] == [16, 16]
    assert art.trainer["algorithm"] == "dagger" and art.trainer["generations"] == 1
    obs = c.observe(c.benchmark_ics(20))
    np.testing.assert_array_equal(tr.predict(obs), art.scheduler()(c.benchmark_ics(20)))
    state_path(path).unlink()  # the weights alone (tests/test_dagger_state.py: the whole run)
    again = DAggerTrainer.load(path)
    assert again.iteration == 1 and again.driver() == "net" and not again.continues_run
    with pytest.raises(TrainingConfigError, match="hidden widths 16,16"):
        DAggerTrainer.load(path, dagger_config())
    # resumed, the saved network is validated first and competes: the run never ends worse
    again.learn(Budget(generations=2))
    start = again.history[0]
    assert start["iteration"] == 1 and start["val_fail_rate"] == art.trainer["selected"][
        "val_fail_rate"]  # fmt: skip
    assert [r["iteration"] for r in again.history] == [1, 2, 3]
    assert again.keeper.best is not None and again.keeper.best["key"] <= again.rank(start)


def test_hidden_widths_reach_the_export_and_the_c_header(tmp_path):
    from csched.export import generate_c_header

    out = tmp_path / "d16.pt"
    assert main(["dagger", "--hidden", "16,16", "--generations", "1", "--rollouts", "2",
                 "--label-every", "50", "--epochs", "2", "--validation-ics", "2",
                 "--out", str(out), "--no-progress", "--no-eval"]) == 0  # fmt: skip
    art = c.load_policy(out)
    assert art.policy.architecture["hidden"] == [16, 16]
    assert art.trainer["config"]["hidden"] == [16, 16]
    assert [p.shape[0] for p in art.policy.parameters() if p.ndim == 2] == [16, 16, 3]
    header = generate_c_header(art)
    assert "Network: 5-16-16-3 relu" in header and "5-64-64-3" not in header


def test_same_seed_and_iterations_give_the_same_network():
    nets = []
    for seed in (0, 0, 1):
        tr = DAggerTrainer(dagger_config(seed, rollouts=3, label_every=50, epochs=3))
        tr.learn(Budget(generations=2))
        nets.append(torch.cat([p.detach().flatten() for p in tr.policy.parameters()]))
    torch.testing.assert_close(nets[0], nets[1], rtol=0, atol=0)
    assert not torch.equal(nets[0], nets[2])


def test_hard_rollouts_come_from_ics_vf_fails_and_the_oracle_holds():
    tr = DAggerTrainer(dagger_config(rollouts=4, hard_rollouts=5, hard_pool=150))
    pool = tr.hard_pool()
    assert 0 < len(pool) < 150 and pool is tr.hard_pool()  # searched once
    assert c.rollout(pool, c.ConstantScheduler(c.VF)).failed.all()
    tr.oracle.reset(progress=False)
    assert not c.rollout(pool, tr.oracle).failed.any()
    ics = tr.rollout_ics()
    assert len(ics) == 4 + 5
    assert all((pool == ic).all(axis=1).any() for ic in ics[4:])


def test_optional_cem_finetune_logs_its_generations_and_keeps_the_better_policy():
    cfg = resolve_config(overrides={
        "algorithm": "dagger",
        "dagger": {"rollouts": 3, "label_every": 50, "first": "net", "epochs": 5,
                   "validation_ics": 6, "finetune_generations": 2},
        "es": {"popsize": 4, "ics": 2, "box_ics": 0, "validate_every": 1},
        "curriculum": {"min_steps": 20},
    })  # fmt: skip
    tr = DAggerTrainer(cfg)
    tr.learn(Budget(generations=1))
    assert [(r["iteration"], r["driver"]) for r in tr.history] == [(1, "net"), (2, "cem"),
                                                                    (3, "cem")]  # fmt: skip
    kept = tr.keeper.best
    logged = {(r[p + "fail_rate"], r[p + "cost"]) for r in tr.history
              for p in ("val_", "val_best_") if p + "cost" in r}  # fmt: skip
    assert (kept["val_fail_rate"], kept["val_cost"]) in logged


def test_the_switch_budget_ranks_before_failures():
    tr = DAggerTrainer(dagger_config(max_switches=5.0))
    calm = {"val_fail_rate": 0.2, "val_cost": 9.0, "val_switches": 3.0}
    busy = {"val_fail_rate": 0.1, "val_cost": 1.0, "val_switches": 12.0}
    assert tr.rank(calm) < tr.rank(busy)
    assert tr.rank({**busy, "val_switches": 4.0}) < tr.rank(calm)


def test_a_flag_several_sections_declare_goes_to_daggers_own(capsys):
    assert main(["dagger", "--validation-ics", "700", "--print-config"]) == 0
    printed = tomllib.loads(capsys.readouterr().out)
    assert printed["dagger"]["validation_ics"] == 700
    assert printed["es"]["validation_ics"] == 1000  # the [es] default, untouched


def test_critical_states_weigh_more_and_their_label_survives():
    tr = DAggerTrainer(dagger_config(rollouts=4, hard_rollouts=6, hard_pool=150,
                                     critical_weight=20.0, epochs=1))  # fmt: skip
    tr.learn(Budget(generations=1))
    states, labels, critical = tr.gather("net")
    assert critical.any() and not critical.all()
    again, _ = tr.label(states, c.DEFAULT_PLANT.episode_steps)
    np.testing.assert_array_equal(again, tr.oracle.choose(states, c.DEFAULT_PLANT.episode_steps))
    weights = tr.weights[-1].numpy()
    assert set(np.unique(weights)) == {1.0, 20.0}
    assert tr.history[-1]["critical"] == int((weights == 20.0).sum())
    tr.oracle.reset(progress=False)  # a critical state is one the oracle's plan holds
    assert not c.rollout(states[critical], tr.oracle).failed.any()


def test_a_network_that_fails_or_chatters_on_the_reference_ic_ranks_after_one_that_holds_it():
    tr = DAggerTrainer(dagger_config(reference_switches=4.0))
    held = {"val_fail_rate": 0.2, "val_cost": 9.0, "val_switches": 3.0, "val_ref_switches": 4.0}
    assert tr.rank(held) < tr.rank({**held, "val_fail_rate": 0.1, "val_ref_switches": 16.0})
    assert tr.rank(held) < tr.rank({**held, "val_fail_rate": 0.1, "val_ref_switches": math.inf})
    val = tr.validate()
    assert tr.keeper.best and "val_ref_switches" in val  # the reference IC is rolled out


@pytest.mark.parametrize(
    "stop, reasons",
    [
        (KeyboardInterrupt, {"interrupted": "Ctrl-C"}),
        (lambda: Terminated(signal.SIGTERM), {"terminated": "SIGTERM"}),
    ],
    ids=["ctrl-c", "sigterm"],
)
def test_a_signal_ends_the_run_like_a_stop_reason_and_keeps_the_best_validated_network(
    stop, reasons
):
    events: list[str] = []

    class Interrupting(Callback):
        def on_start(self, trainer) -> None:
            events.append("start")

        def on_update(self, trainer, record) -> bool:
            if record["iteration"] == 2:
                raise stop()
            return True

        def on_end(self, trainer) -> None:
            events.append("end")

    tr = DAggerTrainer(dagger_config(rollouts=3, label_every=50, epochs=2, finetune_generations=2))
    tr.learn(Budget(generations=10), Interrupting())
    assert tr.stop_reasons == reasons and tr.iteration == 2 and tr.stopped_by_signal()
    assert events == ["start", "end"] and tr.elapsed_s > 0
    assert all(r.get("driver") != "cem" for r in tr.history)  # no fine-tune after the signal
    best = tr.keeper.best
    assert best is not None
    for name, weights in tr.policy.state_dict().items():
        torch.testing.assert_close(weights, best["payload"][name], rtol=0, atol=0)


def test_the_network_is_validated_and_saved_with_its_held_selection(tmp_path):
    tr = DAggerTrainer(dagger_config(hysteresis=1.5))
    tr.policy.load_state_dict(c.load_policy(MODELS / "dagger.pt").policy.state_dict())
    val = tr.validate()  # a network that switches, so held and plain differ
    held = c.summarize(c.rollout(tr.validation_set, tr.scheduler(held=True)))
    plain = c.summarize(c.rollout(tr.validation_set, tr.scheduler()))
    assert val["val_switches"] == pytest.approx(held.switches_per_episode)
    assert held.switches_per_episode < plain.switches_per_episode
    art = c.load_policy(tr.save(tmp_path / "held.pt"))
    assert art.hysteresis == 1.5 and art.trainer["config"]["dagger"]["hysteresis"] == 1.5
    zero = DAggerTrainer(dagger_config(hysteresis=0.0))
    assert c.load_policy(zero.save(tmp_path / "plain.pt")).hysteresis == 0.0
