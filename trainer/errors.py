"""Errors of the trainers: subclasses of the core hierarchy, so every CLI prints one line and exits 2."""

from __future__ import annotations

from csched.errors import ConfigError


class TrainingError(ConfigError):
    """A training run cannot start or continue as configured (bad budget, size, resume file...)."""
