"""`csched-train ALGO --out policy.pt`: train a scheduler (or force baseline) and write the artifact,
its CSV training log and learning-curve PNG; Ctrl-C stops cleanly and still saves the best-so-far."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import csched as c
from csched.cli import EXIT_INTERRUPTED, run_cli

from .budget import Budget, parse_duration
from .callbacks import ProgressBar
from .errors import TrainingError
from .training_log import TrainingLog

ES_ALGOS = ("cem", "cmaes", "cem-force")
SB3_ALGOS = ("ppo", "a2c", "dqn", "ppo-force", "a2c-force")
ALGORITHMS = (*ES_ALGOS, *SB3_ALGOS, "csnn")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="csched-train",
        description="Train a controller scheduler and save it as a csched policy artifact.",
    )
    p.add_argument("algorithm", choices=ALGORITHMS, metavar="ALGO", help=", ".join(ALGORITHMS))
    p.add_argument("--out", required=True, type=Path, help="output file (policy.pt)")
    lim = p.add_argument_group("budget (the first limit reached ends training)")
    lim.add_argument("--budget", type=parse_duration, help="wall time, e.g. 90s, 10m, 1.5h")
    lim.add_argument("--generations", type=int, help="ES generations")
    lim.add_argument("--timesteps", type=int, help="environment steps (control periods)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--resume", type=Path, help="start from this saved policy")
    p.add_argument("--log-dir", type=Path, help="where the CSV/PNG logs go (default: beside --out)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-eval", action="store_true", help="skip the final benchmark evaluation")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    es = p.add_argument_group("evolution strategies (cem, cmaes, cem-force)")
    es.add_argument("--popsize", type=int, default=100)
    es.add_argument("--ics", type=int, default=10, help="radius-sampled ICs per generation")
    es.add_argument("--box-ics", type=int, default=0, help="extra ICs from the benchmark box")
    es.add_argument("--std0", type=float, default=2.5, help="CEM initial std")
    es.add_argument("--extra-noise", type=float, default=0.5, help="CEM extra variance")
    es.add_argument("--elite-frac", type=float, default=0.25, help="CEM elite fraction")
    es.add_argument("--sigma0", type=float, default=1.5, help="CMA-ES initial step size")
    es.add_argument("--full-cma", action="store_true", help="full covariance (slow at 4.7k)")
    es.add_argument("--curriculum-start", type=float, default=0.02)
    es.add_argument("--curriculum-step", type=float, default=0.05)
    es.add_argument("--curriculum-every", type=int, default=100, help="generations per step")
    es.add_argument("--min-steps", type=int, default=500, help="shortest early episode")
    es.add_argument("--validate-every", type=int, default=10)
    es.add_argument("--validation-ics", type=int, default=100, help="best-so-far selection set")
    es.add_argument("--workers", type=int, default=1, help="processes sharing the population")
    es.add_argument(
        "--fail-penalty",
        type=float,
        default=0.0,
        help="subtracted from an episode's return when it fails (fitness only)",
    )
    es.add_argument(
        "--init",
        choices=("random", "heuristic"),
        default="random",
        help="start from the seeded random MLP or an imitation of the heuristic",
    )
    sb = p.add_argument_group("stable-baselines3 (ppo, a2c, dqn, ppo-force, a2c-force)")
    sb.add_argument("--n-envs", type=int, help="parallel envs (default per algorithm)")
    sb.add_argument("--no-tensorboard", action="store_true")
    sb.add_argument(
        "--hyperparam",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override an SB3 constructor argument, e.g. n_steps=256 (repeatable)",
    )
    cs = p.add_argument_group("csnn")
    cs.add_argument("--trajectories", type=int, default=5000, help="per controller")
    cs.add_argument("--epochs", type=int, default=30)
    return p


def _budget(args: argparse.Namespace) -> Budget:
    """The limits given; csnn counts epochs as generations and defaults to --epochs."""
    if args.algorithm == "csnn" and not (args.budget or args.generations or args.timesteps):
        return Budget(generations=args.epochs)
    return Budget(args.budget, args.generations, args.timesteps)


def _hyperparams(pairs: list[str]) -> dict[str, Any]:
    """KEY=VALUE strings -> dict, values parsed as JSON when they can be (numbers, true, null)."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise TrainingError(f"--hyperparam needs KEY=VALUE, got {pair!r}")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def _es_trainer(args: argparse.Namespace, resume: c.PolicyArtifact | None) -> Any:
    from .cem import CEMConfig
    from .cmaes import CMAESConfig
    from .curriculum import GenerationCurriculum
    from .es import ESConfig, ESTrainer

    strategy = args.algorithm.removesuffix("-force")
    kind = "force" if args.algorithm.endswith("-force") else "index"
    if strategy == "cem":
        cfg: Any = CEMConfig(args.popsize, args.elite_frac, args.std0, args.extra_noise)
    else:
        cfg = CMAESConfig(args.popsize, args.sigma0, not args.full_cma)
    curriculum = GenerationCurriculum(
        args.curriculum_start, args.curriculum_step, args.curriculum_every,
        min_steps=args.min_steps,
    )  # fmt: skip
    config = ESConfig(args.ics, args.box_ics, curriculum, args.validate_every,
                      args.validation_ics, args.workers, args.init, args.fail_penalty)  # fmt: skip
    return ESTrainer(strategy, kind, cfg, config, args.seed, *_resume_parts(resume, kind))


def _resume_parts(resume: c.PolicyArtifact | None, kind: str) -> tuple[Any, Any]:
    if resume is None:
        return None, None
    if resume.action_kind != kind:
        raise TrainingError(
            f"{resume.path}: a {resume.action_kind!r} policy cannot resume a {kind!r} trainer"
        )
    return resume.policy, {**resume.trainer, "sha256": resume.sha256}


def _build(args: argparse.Namespace, resume: c.PolicyArtifact | None) -> Any:
    if args.algorithm in ES_ALGOS:
        return _es_trainer(args, resume)
    if args.algorithm in SB3_ALGOS:
        from .sb3 import SB3Trainer

        kind = "force" if args.algorithm.endswith("-force") else "index"
        policy, resumed = _resume_parts(resume, kind)
        return SB3Trainer(
            args.algorithm, args.seed, n_envs=args.n_envs, init_policy=policy,
            tensorboard=None if args.no_tensorboard else _log_path(args, "_tb"),
            hyperparams=_hyperparams(args.hyperparam), resumed=resumed,
        )  # fmt: skip
    from .csnn import CSNNTrainer

    if resume is not None:
        raise TrainingError("csnn cannot resume from a policy file")
    return CSNNTrainer(args.seed, trajectories=args.trajectories)


def _log_path(args: argparse.Namespace, suffix: str) -> Path:
    directory = args.log_dir or args.out.parent
    return directory / f"{args.out.stem}{suffix}"


def _benchmark(saved: Any) -> dict[str, Any]:
    """Figures on the 350-IC benchmark and the reference-trajectory schedule."""
    sched = saved.scheduler() if isinstance(saved, c.PolicyArtifact) else saved
    kw = {"plant": saved.plant, "gains": saved.gains}
    s = c.summarize(c.rollout(c.benchmark_ics(), sched, **kw))
    ref = c.rollout(c.REFERENCE_IC[None, :], sched, **kw)
    return {
        "fail_rate": float(s.fail_rate),
        "failures": int(s.failures),
        "mean_cost": float(s.mean_cost),
        "switches_per_episode": float(s.switches_per_episode),
        "reference_schedule": _schedule(ref.indices[0, : int(ref.length[0])]),
    }


def _schedule(indices: Any) -> str:
    """'SM -> VF -> LQR' from an index sequence (runs collapsed)."""
    names = [c.CONTROLLERS[int(i)] for i in indices if i >= 0]
    runs = [n for k, n in enumerate(names) if k == 0 or names[k - 1] != n]
    return " -> ".join(runs) if runs else "(force policy)"


def _main(argv: Sequence[str] | None) -> int:
    args = _parser().parse_args(argv)
    budget = _budget(args)
    resume = c.load_policy(args.resume) if args.resume else None
    trainer = _build(args, resume)
    trainer.command = shlex.join(["csched-train", *(sys.argv[1:] if argv is None else argv)])
    log = TrainingLog(_log_path(args, ".train.csv"), _log_path(args, ".curve.png"))
    progress = ProgressBar(budget, trainer.score_key, disable=args.no_progress)
    trainer.learn(budget, [log, progress])
    saved = trainer.save(args.out)
    summary: dict[str, Any] = {
        "algorithm": args.algorithm,
        "out": str(args.out),
        "log": str(log.csv_path),
        "curve": str(log.png_path),
        **{k: v for k, v in trainer.trainer_info().items() if k != "config"},
    }
    if not args.no_eval:
        summary["benchmark"] = _benchmark(saved)
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        for key, value in summary.items():
            print(f"{key:>22}: {value}")
    interrupted = "interrupted" in trainer.stop_reasons
    if interrupted:
        print(f"csched-train: interrupted; best-so-far saved to {args.out}", file=sys.stderr)
    return EXIT_INTERRUPTED if interrupted else 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_cli("csched-train", _main, argv)
