"""The plant's episode flags, declared once for csched-sil and csched-node --plant: which ICs
(a CSV or the first N of the benchmark) and how many control periods each episode runs."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

import csched as c
from csched import cli

if TYPE_CHECKING:
    import numpy as np

MAX_STEPS = 100_000
"""`--steps` at most: 1000 s of plant time per episode."""


def add_episode_flags(p: argparse.ArgumentParser, scope: str = "") -> None:
    """`--ics CSV` or `--n N` (default 50), and `--steps`; `scope` prefixes each help text."""
    src = p.add_mutually_exclusive_group()
    src.add_argument("--ics", type=Path, help=f"{scope}initial conditions CSV (x,dx,theta,dtheta)")
    src.add_argument(
        "--n",
        type=cli.int_in(1, c.BENCHMARK_N),
        default=50,
        help=f"{scope}the first N benchmark ICs (1..{c.BENCHMARK_N}, default 50)",
    )
    p.add_argument(
        "--steps",
        type=cli.int_in(1, MAX_STEPS),
        help=f"{scope}control periods per episode (default: 500 = 5 s)",
    )


def episode_ics(args: argparse.Namespace) -> np.ndarray:
    """The ICs the episode flags name."""
    return c.load_ics(args.ics) if args.ics is not None else c.benchmark_ics()[: args.n]
