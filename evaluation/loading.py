"""Scheduler specs to schedulers: built-in names, policy files and CSNN files, with their provenance.

`load_schedulers(["vf", "models/cem.pt"])` gives one `LoadedScheduler` per spec: the scheduler
itself, the file it came from, and for a policy file the content digest it was loaded with, so
a report can say exactly which weights produced its numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import csched as c
from csched.artifact import load_policy_file
from csched.errors import ConfigError

from .options import BUILTIN_NAMES, check_spec
from .oracle import OracleScheduler

BUILTINS: dict[str, Callable[[], c.Scheduler]] = dict(
    zip(
        BUILTIN_NAMES,
        (
            lambda: c.ConstantScheduler(c.SM),
            lambda: c.ConstantScheduler(c.VF),
            lambda: c.ConstantScheduler(c.LQR),
            c.PreferenceScheduler,
            OracleScheduler,
        ),
        strict=True,
    )
)
"""Built-in scheduler names -> factories."""


@dataclass
class LoadedScheduler:
    """A scheduler and where it came from: for a file its `path` and the content `digest` it
    was loaded with (`PolicyArtifact.digest`, `CSNNScheduler.digest`: weights and metadata)."""

    scheduler: c.Scheduler
    spec: str
    path: Path | None = None
    digest: str | None = None

    @property
    def name(self) -> str:
        return self.scheduler.name

    @classmethod
    def of(cls, entry: c.Scheduler | LoadedScheduler) -> LoadedScheduler:
        """`entry` itself, or a bare scheduler with no file behind it."""
        return entry if isinstance(entry, LoadedScheduler) else cls(entry, entry.name)


def load_scheduler(spec: str, oracle: dict[str, Any] | None = None) -> LoadedScheduler:
    """A built-in name (sm, vf, lqr, heuristic, oracle), a policy.pt or a CSNN file, loaded
    (a file by its `format` field, with the checks of `c.load_policy` / `c.load_csnn`).

    `oracle` holds OracleScheduler options (replan, holds, progress ...).
    Raises ConfigError for an unknown name, PolicyFileError for a bad or foreign file.
    """
    key = spec.lower()
    if key == "oracle":
        return LoadedScheduler(OracleScheduler(**(oracle or {})), spec)
    if key in BUILTINS:
        return LoadedScheduler(BUILTINS[key](), spec)
    check_spec(spec)
    path = Path(spec)
    loaded = load_policy_file(path)
    sched = loaded if isinstance(loaded, c.CSNNScheduler) else loaded.scheduler()
    return LoadedScheduler(sched, spec, path, loaded.digest or None)


def load_schedulers(
    specs: Sequence[str], oracle: dict[str, Any] | None = None
) -> list[LoadedScheduler]:
    """`load_scheduler` for each spec; repeated names get a -2, -3 ... suffix so reports stay apart."""
    if not specs:
        raise ConfigError("give at least one scheduler")
    out: list[LoadedScheduler] = []
    seen: dict[str, int] = {}
    for spec in specs:
        loaded = load_scheduler(spec, oracle)
        sched = loaded.scheduler
        seen[sched.name] = seen.get(sched.name, 0) + 1
        if seen[sched.name] > 1:
            sched.name = f"{sched.name}-{seen[sched.name]}"
        out.append(loaded)
    return out
