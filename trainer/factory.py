"""The trainer for a config: a fresh one, or one that continues from a saved file."""

from __future__ import annotations

import importlib
from pathlib import Path

from .base import Trainer
from .sections import TrainConfig

_CLASSES = {
    "es": ("es", "ESTrainer"),
    "sb3": ("sb3", "SB3Trainer"),
    "csnn": ("csnn", "CSNNTrainer"),
    "dagger": ("dagger", "DAggerTrainer"),
}


def trainer_class(family: str) -> type[Trainer]:
    """The class of a trainer family, imported on demand (SB3 is slow to import)."""
    module, name = _CLASSES[family]
    cls: type[Trainer] = getattr(importlib.import_module(f"{__package__}.{module}"), name)
    return cls


def make_trainer(config: TrainConfig, resume: str | Path | None = None) -> Trainer:
    """`config`'s trainer; with `resume`, it continues from that file (checked against it)."""
    cls = trainer_class(config.family)
    return cls.load(resume, config) if resume is not None else cls(config)
