"""Every training setting in one typed tree (`TrainConfig`): read from TOML, overridden by flags,
printed back as TOML and recorded in the artifact, so any run can be repeated from its file.

A setting is declared once (type, bounds, default, flag, help); the `csched-train` flags, the
TOML checks and the printed config all come from that declaration. Resolution, lowest first:
built-in defaults < the trainer family's and algorithm's defaults < `--preset` < `--config` file
< flags. A budget (seconds / generations / timesteps) is replaced as a whole by the last layer
that sets any of it.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from collections.abc import Callable, Container, Iterator, Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from csched.cli import finite_float, int_in

from .budget import parse_duration
from .errors import TrainingConfigError

ES_ALGOS = ("cem", "cmaes", "cem-force")
SB3_ALGOS = ("ppo", "a2c", "dqn", "ppo-force", "a2c-force")
ALGORITHMS = (*ES_ALGOS, *SB3_ALGOS, "csnn", "dagger")
FAMILY = {**dict.fromkeys(ES_ALGOS, "es"), **dict.fromkeys(SB3_ALGOS, "sb3"),
          "csnn": "csnn", "dagger": "dagger"}  # fmt: skip
"""Which trainer class runs each algorithm."""

INITS = ("random", "heuristic")
"""Where an ES search starts: the seeded random MLP, or an imitation of the preference rule."""


@dataclass(frozen=True)
class Spec:
    """What one setting accepts: a kind, bounds or choices, its flag (None: config file only)."""

    kind: str  # "int", "float", "bool", "str", "ints" (a width list), "table", "seconds"
    help: str
    flag: str | None = None
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()
    optional: bool = False

    def parse_flag(self, text: str) -> Any:
        """The argparse `type` of this setting's flag (refuses NaN, inf and out-of-range)."""
        return self._flag_type()(text)

    def _flag_type(self) -> Callable[[str], Any]:
        if self.kind == "int":
            return int_in(_int_or_none(self.low), _int_or_none(self.high))
        if self.kind == "float":
            return finite_float(self.low, self.high, low_open=self.low_open)
        if self.kind == "ints":
            return parse_widths
        if self.kind == "seconds":
            return parse_duration_flag
        return str

    def check(self, value: Any, where: str) -> Any:
        """`value` from a config file or the Python API, checked and normalised; else an error."""
        if value is None and self.optional:
            return None
        kind = self.kind
        if kind == "bool":
            if not isinstance(value, bool):
                raise _bad(where, "must be true or false", value)
            return value
        if kind == "str":
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                raise _bad(where, f"must be one of {', '.join(self.choices)}", value)
            return value
        if kind == "ints":
            if isinstance(value, str):
                return _arg_error(where, parse_widths, value)
            ok = isinstance(value, list | tuple) and len(value) > 0
            if not ok or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1
                                 for v in value):  # fmt: skip
                raise _bad(where, "must be a non-empty list of layer widths >= 1", value)
            return tuple(int(v) for v in value)
        if kind == "table":
            if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
                raise _bad(where, "must be a table of NAME = value", value)
            return {k: _plain_value(v, f"{where}.{k}") for k, v in value.items()}
        if kind == "seconds" and isinstance(value, str):
            return _arg_error(where, parse_duration_flag, value)
        number = value if kind != "int" else _as_int(value, where)
        if isinstance(number, bool) or not isinstance(number, int | float):
            raise _bad(where, "must be a number", value)
        parse = finite_float(self.low, self.high, low_open=self.low_open)
        checked = _arg_error(where, parse, repr(float(number)))
        return int(number) if kind == "int" else float(checked)


def _int_or_none(v: float | None) -> int | None:
    return None if v is None else int(v)


def _as_int(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _bad(where, "must be an integer", value)
    return value


def _bad(where: str, what: str, value: Any) -> TrainingConfigError:
    return TrainingConfigError(f"{where} {what}, got {value!r}")


def _arg_error(where: str, parse: Callable[[str], Any], text: str) -> Any:
    try:
        return parse(text)
    except argparse.ArgumentTypeError as exc:
        raise TrainingConfigError(f"{where} {exc}") from exc


def _plain_value(value: Any, where: str) -> Any:
    """A TOML-representable scalar or list (SB3 hyperparameter values)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise _bad(where, "must be finite", value)
    if isinstance(value, bool | int | float | str):
        return value
    if isinstance(value, list):
        return [_plain_value(v, where) for v in value]
    raise _bad(where, "must be a number, string, boolean or list", value)


def parse_widths(text: str) -> tuple[int, ...]:
    """'16,16' -> (16, 16): hidden-layer widths, each >= 1."""
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or not all(re.fullmatch(r"\d+", p) and int(p) >= 1 for p in parts):
        raise argparse.ArgumentTypeError(
            f"must be comma-separated layer widths >= 1 such as 16,16, got {text!r}"
        )
    return tuple(int(p) for p in parts)


def parse_duration_flag(text: str) -> float:
    """`parse_duration` as an argparse type."""
    try:
        return parse_duration(text)
    except TrainingConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def setting(default: Any, kind: str, help: str, **spec: Any) -> Any:
    """A dataclass field carrying its `Spec`."""
    return field(default=default, metadata={"spec": Spec(kind, help, **spec)})


# --- the sections ---------------------------------------------------------------------------
VALIDATE_EVERY = "validate the current candidate every N updates (0: only at the end)"
VALIDATION_ICS = "validation ICs (benchmark box, seed 777) that pick the policy to save"


@dataclass(frozen=True)
class BudgetSettings:
    """Limits of the run; the first reached ends it. ES generations, CSNN epochs and DAgger
    iterations all count as `generations`."""

    seconds: float | None = setting(None, "seconds", "wall time, e.g. 90s, 10m, 1.5h",
                                    flag="--budget", low=0, low_open=True, optional=True)  # fmt: skip
    generations: int | None = setting(None, "int", "ES generations, CSNN epochs or DAgger "
                                      "iterations", flag="--generations", low=1, optional=True)  # fmt: skip
    timesteps: int | None = setting(None, "int", "environment steps (control periods)",
                                    flag="--timesteps", low=1, optional=True)  # fmt: skip


@dataclass(frozen=True)
class ESSettings:
    """CEM / CMA-ES (and DAgger's optional CEM fine-tune): population, noise, ICs, selection."""

    popsize: int = setting(100, "int", "population size", flag="--popsize", low=2)
    elite_frac: float = setting(0.25, "float", "CEM elite fraction", flag="--elite-frac", low=0,
                                high=1, low_open=True)  # fmt: skip
    std0: float = setting(0.05, "float", "CEM initial std", flag="--std0", low=0, low_open=True)
    extra_noise: float = setting(0.001, "float", "CEM extra variance at generation 0",
                                 flag="--extra-noise", low=0)  # fmt: skip
    noise_decay: float = setting(0.99, "float", "CEM extra variance factor per generation",
                                 low=0, high=1, low_open=True)  # fmt: skip
    noise_floor: float = setting(1e-3, "float", "CEM extra variance floor", low=0)
    std_floor: float = setting(1e-3, "float", "CEM std floor", low=0, low_open=True)
    sigma0: float = setting(0.05, "float", "CMA-ES initial step size", flag="--sigma0", low=0,
                            low_open=True)  # fmt: skip
    full_cma: bool = setting(False, "bool", "CMA-ES full covariance (slow at 4.7k weights)",
                             flag="--full-cma")  # fmt: skip
    ics: int = setting(5, "int", "radius-sampled ICs per generation", flag="--ics", low=0)
    box_ics: int = setting(15, "int", "extra ICs per generation from the benchmark box",
                           flag="--box-ics", low=0)  # fmt: skip
    fail_penalty: float = setting(10.0, "float", "subtracted from an episode's return when it "
                                  "fails (fitness only)", flag="--fail-penalty", low=0)  # fmt: skip
    init: str = setting("heuristic", "str", "start from the seeded random MLP or an imitation of "
                        "the heuristic", flag="--init", choices=INITS)  # fmt: skip
    workers: int = setting(1, "int", "processes sharing the population", flag="--workers", low=1)
    executor: str = setting("process", "str", "where the workers run: local processes, or Ray "
                            "actors (RAY_ADDRESS joins a cluster)", flag="--executor",
                            choices=("process", "ray"))  # fmt: skip
    validate_every: int = setting(10, "int", VALIDATE_EVERY, flag="--validate-every", low=0)
    validation_ics: int = setting(1000, "int", VALIDATION_ICS, flag="--validation-ics", low=0)


@dataclass(frozen=True)
class CurriculumSettings:
    """The ES curriculum of docs/model.md §6: c(g) = min(max, start + step * floor(g / every))."""

    start: float = setting(1.0, "float", "difficulty at generation 0", flag="--curriculum-start",
                           low=0, high=1, low_open=True)  # fmt: skip
    step: float = setting(0.05, "float", "difficulty added every `every` generations",
                          flag="--curriculum-step", low=0, high=1)  # fmt: skip
    every: int = setting(100, "int", "generations per curriculum step", flag="--curriculum-every",
                         low=1)  # fmt: skip
    max: float = setting(1.0, "float", "highest difficulty", low=0, high=1, low_open=True)
    min_steps: int = setting(100, "int", "shortest early episode (control steps)",
                             flag="--min-steps", low=1)  # fmt: skip
    full_length_at: float = setting(0.5, "float", "difficulty from which episodes are full length",
                                    low=0, high=1)  # fmt: skip


@dataclass(frozen=True)
class SB3Settings:
    """stable-baselines3 PPO / A2C / DQN (docs/model.md §7 settings per algorithm)."""

    n_envs: int = setting(4, "int", "parallel envs", flag="--n-envs", low=1)
    tensorboard: bool = setting(True, "bool", "write TensorBoard logs to <out>_tb/",
                                flag="--tensorboard")  # fmt: skip
    hyperparams: dict[str, Any] = field(
        default_factory=dict,
        metadata={"spec": Spec("table", "SB3 constructor arguments (--hyperparam KEY=VALUE)")},
    )
    validate_every: int = setting(10, "int", VALIDATE_EVERY, flag="--validate-every", low=0)
    validation_ics: int = setting(100, "int", VALIDATION_ICS, flag="--validation-ics", low=0)


@dataclass(frozen=True)
class SuccessCurriculumSettings:
    """The SB3 curriculum of docs/model.md §6: raise c when episodes survive, lower it when not."""

    start: float = setting(0.10, "float", "difficulty at the start", low=0, high=1, low_open=True)
    up: float = setting(0.10, "float", "raise by", low=0, high=1)
    down: float = setting(0.05, "float", "lower by", low=0, high=1)
    window: int = setting(100, "int", "episodes judged", low=1)
    promote: float = setting(0.8, "float", "survival share that raises c", low=0, high=1)
    demote: float = setting(0.4, "float", "survival share that lowers c", low=0, high=1)
    low: float = setting(0.05, "float", "lowest difficulty", low=0, high=1, low_open=True)
    high: float = setting(1.0, "float", "highest difficulty", low=0, high=1, low_open=True)


@dataclass(frozen=True)
class CSNNSettings:
    """The CSNN baseline: data per controller and the cost-to-go discount."""

    trajectories: int = setting(5000, "int", "random episodes per controller",
                                flag="--trajectories", low=1)  # fmt: skip
    delta: float = setting(0.5, "float", "discount of the cost-to-go", low=0, high=1,
                           low_open=True)  # fmt: skip
    validate_every: int = setting(5, "int", VALIDATE_EVERY, flag="--validate-every", low=0)
    validation_ics: int = setting(100, "int", VALIDATION_ICS, flag="--validation-ics", low=0)


@dataclass(frozen=True)
class DAggerSettings:
    """Oracle distillation: roll out the net, label its states with the oracle, refit, repeat."""

    rollouts: int = setting(200, "int", "ICs (benchmark box) rolled out per iteration",
                            flag="--rollouts", low=1)  # fmt: skip
    hard_rollouts: int = setting(0, "int", "extra ICs per iteration from the hard pool (VF "
                                 "fails, the oracle holds)", flag="--hard-rollouts", low=0)  # fmt: skip
    hard_pool: int = setting(2000, "int", "box ICs searched once for the hard pool", low=1)
    label_every: int = setting(10, "int", "label every k-th visited state of an episode",
                               flag="--label-every", low=1)  # fmt: skip
    label_horizon: int = setting(500, "int", "oracle look-ahead at least this many steps "
                                 "(up to the episode end)", flag="--label-horizon", low=1)  # fmt: skip
    first: str = setting("net", "str", "who drives iteration 1: the fresh net, or the oracle "
                         "(behaviour cloning)", flag="--first", choices=("net", "oracle"))  # fmt: skip
    epochs: int = setting(30, "int", "passes over the aggregated data per refit",
                          flag="--epochs", low=1)  # fmt: skip
    lr: float = setting(1e-3, "float", "Adam learning rate", flag="--lr", low=0, low_open=True)
    batch_size: int = setting(512, "int", "minibatch size", low=1)
    critical_weight: float = setting(20.0, "float", "loss weight of a critical state (another "
                                     "controller now fails where the oracle's choice holds)",
                                     flag="--critical-weight", low=0, low_open=True)  # fmt: skip
    noise: float = setting(0.05, "float", "std of the noise added to each minibatch's "
                           "observations (smooth boundaries: fewer switches)", flag="--noise", low=0)  # fmt: skip
    finetune_generations: int = setting(0, "int", "CEM generations from the distilled net "
                                        "([es] settings)", flag="--finetune", low=0)  # fmt: skip
    validation_ics: int = setting(1000, "int", VALIDATION_ICS, flag="--validation-ics", low=0)
    max_switches: float = setting(5.0, "float", "keep the best validated network among those "
                                  "within this many switches per episode", flag="--max-switches",
                                  low=0)  # fmt: skip
    reference_switches: float = setting(4.0, "float", "keep first the networks that hold the "
                                        "reference IC (theta0 = 0.5 rad) within this many "
                                        "switches", flag="--reference-switches", low=0)  # fmt: skip
    hysteresis: float = setting(0.25, "float", "held-selection margin the network is validated "
                                "and saved with (c.held_choice; 0: the plain argmax)",
                                flag="--hysteresis", low=0, high=100)  # fmt: skip
    oracle_replan: int = setting(10, "int", "oracle: control steps between decisions (the "
                                 "evaluation's oracle, see docs)", low=1)  # fmt: skip
    oracle_holds: int = setting(3, "int", "oracle: longest hold, in replan units", low=0)
    oracle_bases: str = setting("vf,lqr", "str", "oracle: what a plan ends with",
                                choices=("vf,lqr", "heuristic,vf,lqr"))  # fmt: skip


SECTIONS: dict[str, type] = {
    "budget": BudgetSettings,
    "es": ESSettings,
    "curriculum": CurriculumSettings,
    "sb3": SB3Settings,
    "success_curriculum": SuccessCurriculumSettings,
    "csnn": CSNNSettings,
    "dagger": DAggerSettings,
}
USED_SECTIONS = {
    "es": ("budget", "es", "curriculum"),
    "sb3": ("budget", "sb3", "success_curriculum"),
    "csnn": ("budget", "csnn"),
    "dagger": ("budget", "dagger", "es", "curriculum"),
}
"""The sections each trainer family reads (and the resolved config records)."""

TOP: dict[str, Spec] = {
    "algorithm": Spec("str", "what to train", choices=ALGORITHMS),
    "seed": Spec("int", "random seed (>= 0)", flag="--seed", low=0),
    "hidden": Spec("ints", "hidden-layer widths, e.g. 16,16", flag="--hidden"),
}
TOP_DEFAULTS: dict[str, Any] = {"seed": 0, "hidden": (64, 64)}

SB3_DEFAULTS: dict[str, dict[str, Any]] = {
    "ppo": {"n_envs": 4, "hyperparams": {"n_steps": 1024}},
    "a2c": {"n_envs": 8},
    "dqn": {
        "n_envs": 16,
        "hyperparams": {
            "buffer_size": 1_000_000,
            "learning_starts": 50_000,
            "batch_size": 128,
            "tau": 0.005,
            "train_freq": 2,
            "exploration_fraction": 0.1,
            "exploration_final_eps": 0.05,
        },
    },
}
"""docs/model.md §7's settings per SB3 algorithm (the force variants share their base's)."""

FAMILY_DEFAULTS: dict[str, dict[str, Any]] = {
    "csnn": {"hidden": (128, 128), "budget": {"generations": 30}},
    "dagger": {"budget": {"generations": 32}},
}
"""Defaults that differ by trainer family (a CSNN run is 30 epochs, a DAgger run 32 iterations)."""

PRESETS: dict[str, dict[str, Any]] = {
    "recipe": {},
    "paper": {
        "es": {"std0": 2.5, "extra_noise": 0.5, "sigma0": 1.5, "ics": 10, "box_ics": 0,
               "fail_penalty": 0.0, "init": "random", "validation_ics": 100},
        "curriculum": {"start": 0.02, "step": 0.05, "every": 100, "min_steps": 500},
    },
}  # fmt: skip
"""`recipe` (the defaults): what reaches the benchmark in minutes on two cores. `paper`: the
authors' CEM / CMA-ES settings (docs/model.md §6-7), which need hours; SB3 and CSNN defaults
are the paper's already."""


def _section_specs(cls: type) -> dict[str, Spec]:
    return {f.name: f.metadata["spec"] for f in fields(cls)}


@dataclass(frozen=True)
class TrainConfig:
    """The resolved settings of one training run (build with `resolve_config`)."""

    algorithm: str
    seed: int = 0
    hidden: tuple[int, ...] = (64, 64)
    budget: BudgetSettings = field(default_factory=BudgetSettings)
    es: ESSettings = field(default_factory=ESSettings)
    curriculum: CurriculumSettings = field(default_factory=CurriculumSettings)
    sb3: SB3Settings = field(default_factory=SB3Settings)
    success_curriculum: SuccessCurriculumSettings = field(default_factory=SuccessCurriculumSettings)
    csnn: CSNNSettings = field(default_factory=CSNNSettings)
    dagger: DAggerSettings = field(default_factory=DAggerSettings)

    @property
    def family(self) -> str:
        return FAMILY[self.algorithm]

    @property
    def action_kind(self) -> str:
        return "force" if self.algorithm.endswith("-force") else "index"

    def to_dict(self) -> dict[str, Any]:
        """The settings this run uses, as plain TOML-able data (unset budget limits left out)."""
        out: dict[str, Any] = {"algorithm": self.algorithm, "seed": self.seed,
                               "hidden": list(self.hidden)}  # fmt: skip
        for name in USED_SECTIONS[self.family]:
            section = getattr(self, name)
            out[name] = {f.name: _plain(getattr(section, f.name)) for f in fields(section)
                         if getattr(section, f.name) is not None}  # fmt: skip
        return out

    def to_toml(self) -> str:
        return to_toml(self.to_dict())

    def changes_from(self, other: TrainConfig) -> dict[str, tuple[Any, Any]]:
        """{dotted key: (other's value, this value)} for every setting that differs."""
        mine, theirs = flatten(self.to_dict(), SECTIONS), flatten(other.to_dict(), SECTIONS)
        keys = sorted(set(mine) | set(theirs))
        return {k: (theirs.get(k), mine.get(k)) for k in keys if mine.get(k) != theirs.get(k)}


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def flatten(
    table: Mapping[str, Any], opened: Container[str] | None = None, prefix: str = ""
) -> dict[str, Any]:
    """{'es': {'std0': 0.1}, 'seed': 1} -> {'es.std0': 0.1, 'seed': 1}: dotted keys at any depth.

    With `opened`, only the tables of those names are opened (a config's sections: the
    sb3.hyperparams table stays one value); arrays are always values."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        if isinstance(value, Mapping) and (opened is None or key in opened):
            out.update(flatten(value, opened, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


# --- resolution -----------------------------------------------------------------------------
def nest(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """{'es.std0': 0.1, 'seed': 1} or nested dicts -> nested dicts (what `resolve_config` layers)."""
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        section, dot, name = key.partition(".")
        if dot:
            out.setdefault(section, {})[name] = value
        elif isinstance(value, Mapping) and key in SECTIONS:
            out.setdefault(key, {}).update(value)
        else:
            out[key] = value
    return out


def _check_layer(layer: Mapping[str, Any], source: str) -> dict[str, Any]:
    """Unknown sections or keys are refused, naming the key and what is allowed."""
    for key, value in layer.items():
        if key in SECTIONS:
            if not isinstance(value, Mapping):
                raise TrainingConfigError(f"{source}: [{key}] must be a table")
            allowed = _section_specs(SECTIONS[key])
            unknown = sorted(set(value) - set(allowed))
            if unknown:
                raise TrainingConfigError(
                    f"{source}: unknown setting {key}.{unknown[0]}; [{key}] takes "
                    + ", ".join(allowed)
                )
        elif key not in TOP:
            raise TrainingConfigError(
                f"{source}: unknown setting {key!r}; the top level takes "
                + ", ".join(TOP)
                + " and the tables "
                + ", ".join(f"[{s}]" for s in SECTIONS)
            )
    return dict(layer)


def _merge(base: dict[str, Any], layer: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in layer.items():
        if key == "budget":
            out["budget"] = dict(value)  # a budget is replaced as a whole
        elif key in SECTIONS:
            merged = dict(out.get(key, {}))
            for name, v in value.items():
                if isinstance(v, Mapping) and isinstance(merged.get(name), Mapping):
                    merged[name] = {**merged[name], **v}
                else:
                    merged[name] = v
            out[key] = merged
        else:
            out[key] = value
    return out


def algorithm_defaults(algorithm: str) -> dict[str, Any]:
    """The layer of defaults that depends on the algorithm (SB3 settings, CSNN widths)."""
    layer = dict(FAMILY_DEFAULTS.get(FAMILY[algorithm], {}))
    base = algorithm.removesuffix("-force")
    if base in SB3_DEFAULTS:
        layer["sb3"] = SB3_DEFAULTS[base]
    return layer


def resolve_config(
    file_layer: Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
    preset: str = "recipe",
    source: str = "config",
) -> TrainConfig:
    """Defaults < algorithm defaults < preset < `file_layer` < `overrides` -> a checked config.

    `overrides` takes dotted keys ('es.std0') or nested tables; 'algorithm' may come from either.
    """
    if preset not in PRESETS:
        raise TrainingConfigError(f"unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
    file_layer = _check_layer(file_layer or {}, source)
    flags = _check_layer(nest(overrides or {}), "overrides")
    algorithm = flags.get("algorithm", file_layer.get("algorithm"))
    if algorithm is None:
        raise TrainingConfigError(
            "no algorithm: give ALGO (" + ", ".join(ALGORITHMS) + ") or algorithm = in --config"
        )
    algorithm = TOP["algorithm"].check(algorithm, "algorithm")
    merged: dict[str, Any] = dict(TOP_DEFAULTS)
    for layer in (algorithm_defaults(algorithm), PRESETS[preset], file_layer, flags):
        merged = _merge(merged, layer)
    merged["algorithm"] = algorithm
    return _build(merged, source)


def _build(d: Mapping[str, Any], source: str) -> TrainConfig:
    top = {k: TOP[k].check(d[k], f"{source}: {k}") for k in TOP if k in d}
    sections = {}
    for name, cls in SECTIONS.items():
        values = d.get(name, {})
        specs = _section_specs(cls)
        sections[name] = cls(**{k: specs[k].check(v, f"{source}: {name}.{k}")
                                for k, v in values.items()})  # fmt: skip
    config = TrainConfig(**top, **sections)
    _check_consistency(config, source)
    return config


def _check_consistency(cfg: TrainConfig, source: str) -> None:
    """Rules across settings (each value alone was checked already)."""
    if cfg.family in ("es", "dagger") and cfg.es.ics + cfg.es.box_ics < 1:
        raise TrainingConfigError(f"{source}: each generation needs an IC (es.ics + es.box_ics)")
    if cfg.family == "csnn" and (len(cfg.hidden) != 2 or cfg.hidden[0] != cfg.hidden[1]):
        raise TrainingConfigError(
            f"{source}: csnn nets have two hidden layers of one width (e.g. 128,128), "
            f"got {','.join(map(str, cfg.hidden))}"
        )
    if cfg.algorithm == "dqn-force":
        raise TrainingConfigError(f"{source}: DQN has no continuous (force) variant")
    sc = cfg.success_curriculum
    if not sc.low <= sc.start <= sc.high:
        raise TrainingConfigError(f"{source}: success_curriculum needs low <= start <= high")
    cur = cfg.curriculum
    if cur.start > cur.max:
        raise TrainingConfigError(f"{source}: curriculum.start must be <= curriculum.max")
    if cfg.family == "es" and cfg.es.init == "heuristic" and cfg.action_kind == "force":
        raise TrainingConfigError(
            f"{source}: es.init = heuristic needs an index policy; use init = random for "
            f"{cfg.algorithm}"
        )


def config_from_artifact(trainer: Mapping[str, Any], source: str) -> TrainConfig:
    """The resolved config recorded in an artifact's `trainer` field (recorded values win over
    today's defaults, so a changed default never changes what a file says it was made with)."""
    if not records_config(trainer):
        raise TrainingConfigError(
            f"{source}: records no training config (made before configs were recorded); "
            "give the settings as flags or --config FILE.toml (configs/ holds those of "
            "csched's shipped models)"
        )
    return resolve_config(dict(trainer["config"]), source=source)


def records_config(trainer: Mapping[str, Any]) -> bool:
    """Whether an artifact's `trainer` field holds a resolved config (files made before configs
    were recorded hold none, or their trainer's own settings without an `algorithm`)."""
    recorded = trainer.get("config")
    return isinstance(recorded, Mapping) and "algorithm" in recorded


def recorded_trainer(path: str | Path) -> dict[str, Any]:
    """The `trainer` field of a policy or CSNN file (the file fully checked on the way)."""
    import csched as c
    from csched.artifact import read_torch_file
    from csched.csnn import FORMAT_NAME as CSNN_FORMAT
    from csched.csnn import load_csnn

    raw, _ = read_torch_file(path)
    if isinstance(raw, dict) and raw.get("format") == CSNN_FORMAT:
        return dict(load_csnn(path).trainer)
    return dict(c.load_policy(path).trainer)


def config_layer_from_file(path: str | Path, missing_ok: bool = False) -> dict[str, Any] | None:
    """A `--config` file: TOML, or a policy / CSNN file (.pt) whose recorded config is reused.

    With `missing_ok`, a .pt file that records no config gives None instead of an error."""
    from csched.inputs import read_toml

    path = Path(path)
    if path.suffix != ".pt":
        return read_toml(path)
    trainer = recorded_trainer(path)
    if missing_ok and not records_config(trainer):
        return None
    return config_from_artifact(trainer, str(path)).to_dict()


# --- flags ----------------------------------------------------------------------------------
def _flag_targets() -> dict[str, list[tuple[str | None, str, Spec]]]:
    """flag -> [(section or None for top level, key, spec)] (one flag may serve several
    families' sections, e.g. --validation-ics)."""
    out: dict[str, list[tuple[str | None, str, Spec]]] = {}
    for key, spec in TOP.items():
        if spec.flag:
            out.setdefault(spec.flag, []).append((None, key, spec))
    for name, cls in SECTIONS.items():
        for key, spec in _section_specs(cls).items():
            if spec.flag:
                out.setdefault(spec.flag, []).append((name, key, spec))
    return out


FLAGS = _flag_targets()


def _dest(flag: str) -> str:
    return "set_" + flag.lstrip("-").replace("-", "_")


def add_setting_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per declared setting (defaults come from the config, so they are not set here)."""
    groups: dict[str, argparse._ArgumentGroup] = {}
    titles = {
        None: "general",
        "budget": "budget (the first limit reached ends training; any of them replaces the "
        "config's budget)",
        "es": "evolution strategies (cem, cmaes, cem-force; dagger --finetune)",
        "curriculum": "ES curriculum",
        "sb3": "stable-baselines3 (ppo, a2c, dqn, ppo-force, a2c-force)",
        "csnn": "csnn",
        "dagger": "dagger",
    }
    for flag, targets in FLAGS.items():
        section, _, spec = targets[0]
        title = titles.get(section, "general") if len(targets) == 1 else "selection"
        group = groups.get(title) or parser.add_argument_group(title)
        groups[title] = group
        kw: dict[str, Any] = {"dest": _dest(flag), "default": None, "help": spec.help}
        if spec.kind == "bool":
            kw["action"] = argparse.BooleanOptionalAction
        elif spec.choices:
            kw["choices"] = spec.choices
        else:
            kw["type"] = spec._flag_type()
            kw["metavar"] = spec.kind.upper() if spec.kind != "seconds" else "TIME"
        group.add_argument(flag, **kw)
    groups["stable-baselines3 (ppo, a2c, dqn, ppo-force, a2c-force)"].add_argument(
        "--hyperparam",
        action="append",
        default=[],
        type=parse_hyperparam,
        metavar="KEY=VALUE",
        help="set an SB3 constructor argument, e.g. n_steps=256 (repeatable)",
    )


def parse_hyperparam(text: str) -> tuple[str, Any]:
    """'n_steps=256' -> ('n_steps', 256): the value read as JSON when it can be."""
    key, sep, value = text.partition("=")
    if not sep or not re.fullmatch(r"[A-Za-z_]\w*", key.strip()):
        raise argparse.ArgumentTypeError(f"needs KEY=VALUE, got {text!r}")
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError:
        parsed = value
    if (isinstance(parsed, float) and not math.isfinite(parsed)) or isinstance(parsed, dict):
        raise argparse.ArgumentTypeError(f"{key.strip()}: needs a finite number, string, "
                                         f"boolean or list, got {value!r}")  # fmt: skip
    return key.strip(), parsed


def flag_overrides(args: argparse.Namespace, algorithm: str | None) -> dict[str, Any]:
    """The settings given as flags, as dotted overrides for `resolve_config`.

    A flag is placed in the section the algorithm uses; a flag that applies to none of them
    (say --popsize for dqn) is refused, naming the flag."""
    out: dict[str, Any] = {}
    used = USED_SECTIONS[FAMILY[algorithm]] if algorithm else tuple(SECTIONS)
    for flag, targets in FLAGS.items():
        value = getattr(args, _dest(flag), None)
        if value is None:
            continue
        hits = [(s, k) for s, k, _ in targets if s is None or s in used]
        hits.sort(key=lambda hit: used.index(hit[0]) if hit[0] else -1)  # own section first
        if not hits:
            raise TrainingConfigError(f"{flag} does not apply to {algorithm}")
        section, key = hits[0]
        out[key if section is None else f"{section}.{key}"] = value
    if args.hyperparam:
        if algorithm and FAMILY[algorithm] != "sb3":
            raise TrainingConfigError(f"--hyperparam does not apply to {algorithm}")
        out["sb3.hyperparams"] = dict(args.hyperparam)
    return out


# --- TOML out -------------------------------------------------------------------------------
def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise TrainingConfigError(f"cannot write {value} to TOML")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # a valid TOML basic string
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return (
            "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
        )
    raise TrainingConfigError(f"cannot write {type(value).__name__} to TOML")


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def to_toml(d: Mapping[str, Any]) -> str:
    """Top-level keys, then one [table] per section (tables of tables as inline tables)."""
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for name, table in d.items():
        if isinstance(table, dict):
            lines += ["", f"[{_toml_key(name)}]"]
            lines += [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def describe(config: TrainConfig) -> Iterator[str]:
    """`key = value` lines of the resolved config (for logs)."""
    for key, value in flatten(config.to_dict(), SECTIONS).items():
        yield f"{key} = {_toml_value(value)}"


def with_settings(config: TrainConfig, **sections: Mapping[str, Any]) -> TrainConfig:
    """A copy with some section values replaced (checked like a config file)."""
    merged = _merge(config.to_dict(), {k: dict(v) for k, v in sections.items()})
    return _build(merged, "settings")
