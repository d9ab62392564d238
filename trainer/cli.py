"""`csched-train ALGO --out policy.pt`: train a scheduler (or force baseline) and write the artifact,
its CSV training log and learning-curve PNG; Ctrl-C or SIGTERM stops cleanly and still saves
the best-so-far.

Settings come from the defaults (the recipe), `--preset`, `--config FILE.toml` and the flags, in
that order; `--print-config` prints the resolved config as TOML and exits."""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from csched import cli
from csched.iofiles import check_regular_target

from .budget import Budget
from .callbacks import ProgressBar
from .config import resolve_config
from .errors import TrainingConfigError
from .flags import add_setting_flags, flag_overrides
from .recorded_config import config_layer_from_file
from .sections import ALGORITHMS, PRESETS, TrainConfig
from .training_log import TrainingLog

PROG = "csched-train"


def _parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(
        prog=PROG,
        description="Train a controller scheduler and save it as a csched policy artifact.",
        epilog="The defaults are a recipe that beats VF alone and the heuristic in 5 minutes: "
        f"{PROG} cem --budget 5m --out policy.pt",
    )
    p.add_argument(
        "algorithm",
        nargs="?",
        choices=ALGORITHMS,
        metavar="ALGO",
        help=", ".join(ALGORITHMS) + " (or algorithm = in --config)",
    )
    p.add_argument("--out", help="output file (policy.pt)")
    p.add_argument(
        "--config",
        type=Path,
        metavar="FILE",
        help="settings from a TOML file (or the config recorded in a policy .pt); "
        "flags override it",
    )
    p.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default="recipe",
        help="recipe (default): minutes on two cores; paper: the authors' settings",
    )
    p.add_argument(
        "--print-config", action="store_true", help="print the resolved config as TOML and exit"
    )
    p.add_argument(
        "--resume",
        type=Path,
        help="continue from this saved policy (its config unless --config is given)",
    )
    p.add_argument("--log-dir", help="where the CSV/PNG logs go (default: beside --out)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-eval", action="store_true", help="skip the final benchmark evaluation")
    cli.add_json_option(p, "the summary")
    add_setting_flags(p)
    return p


def resolve(args: argparse.Namespace) -> TrainConfig:
    """The run's config: --preset < --config (else the config --resume's file records, when it
    is of the same algorithm) < the flags."""
    layer, source = None, "settings"
    if args.config:
        layer, source = config_layer_from_file(args.config), str(args.config)
    elif args.resume:
        layer, source = config_layer_from_file(args.resume, missing_ok=True), str(args.resume)
        if layer and args.algorithm and layer.get("algorithm") != args.algorithm:
            layer = None
    algorithm = args.algorithm or (layer or {}).get("algorithm")
    overrides = flag_overrides(args, algorithm, source)
    if args.algorithm:
        overrides["algorithm"] = args.algorithm
    return resolve_config(layer, overrides, args.preset, source=source)


def _main(argv: Sequence[str] | None) -> int:
    args = _parser().parse_args(argv)
    json_target = cli.check_json_option(args.json)
    config = resolve(args)
    if args.print_config:
        sys.stdout.write(config.to_toml())
        return 0
    if not args.out:
        raise TrainingConfigError("--out is required: the policy file to write")
    out = cli.output_file(args.out, "--out")
    log_dir = cli.output_dir(args.log_dir, "--log-dir") if args.log_dir else out.parent
    log_csv, log_png = log_dir / f"{out.stem}.train.csv", log_dir / f"{out.stem}.curve.png"
    for path in (log_csv, log_png):  # a FIFO there would stop the run only after training
        check_regular_target(path)
    if config.family == "es" and config.es.executor == "ray":  # before torch builds anything
        from csched.ray_address import check_address

        check_address()
    b = config.budget
    budget = Budget(b.seconds, b.generations, b.timesteps)

    from .factory import make_trainer

    trainer = make_trainer(config, args.resume)
    trainer.command = shlex.join([PROG, *(sys.argv[1:] if argv is None else argv)])
    if config.family == "sb3":
        trainer.tensorboard = (  # type: ignore[attr-defined]
            str(log_dir / f"{out.stem}_tb") if config.sb3.tensorboard else None
        )
    for key, (old, new) in trainer.resume_changes.items():
        print(f"{PROG}: resuming with {key} = {new} (was {old})", file=sys.stderr)
    for note in trainer.resume_notes:
        print(f"{PROG}: {note}", file=sys.stderr)
    earlier = None
    if args.resume:  # the resumed file's log, found as this run finds its own
        earlier = (Path(args.log_dir) if args.log_dir else args.resume.parent) / (
            f"{args.resume.stem}.train.csv"
        )
    log = TrainingLog(log_csv, log_png, commit_on_end=False, earlier=earlier)
    try:
        trainer.learn(budget, [log, ProgressBar(budget, disable=args.no_progress)])
        saved = trainer.save(out)
        log.commit()
    finally:
        log.discard()
    from .summary import format_summary, summarize_run

    terminated = trainer.stop_reasons.get("terminated")  # then the benchmark is not run
    evaluate = not args.no_eval and terminated is None
    doc = summarize_run(trainer, saved, log.csv_path, log.png_path, evaluate=evaluate)
    doc["config"] = config.to_dict()
    print(format_summary(doc, _validation_ics(config)), file=cli.text_output(json_target))
    cli.write_json(json_target, doc)
    if trainer.stopped_by_signal():
        how = "terminated" if terminated else "interrupted"
        print(f"{PROG}: {how}; best-so-far saved to {out}", file=sys.stderr)
    if terminated:
        return 128 + signal.Signals[terminated]
    return cli.EXIT_INTERRUPTED if "interrupted" in trainer.stop_reasons else 0


def _validation_ics(config: TrainConfig) -> int:
    section: Any = getattr(config, config.family)
    return int(section.validation_ics)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `csched-train`."""
    return cli.run_cli(PROG, _main, argv)
