"""A policy with held selection for the runtime and SIL tests: models/dagger.pt with a
hysteresis margin of 0.25 (the margin docs/training.md measured), saved as a policy file."""

from __future__ import annotations

from pathlib import Path

import csched as c

MARGIN = 0.25
MODEL = Path(__file__).resolve().parents[1] / "models" / "dagger.pt"


def held_policy(directory: Path) -> Path:
    """models/dagger.pt with the margin, written to `directory`/held.pt."""
    art = c.load_policy(MODEL)
    art.hysteresis = MARGIN
    path = directory / "held.pt"
    art.save(path)
    return path


def held_rollout(artifact: c.PolicyArtifact, n: int) -> tuple[c.Trajectory, int]:
    """`c.rollout` of the held scheduler on the first `n` benchmark ICs, and at how many of its
    steps the held pick is not the plain argmax (so a test that passes has held)."""
    traj = c.rollout(c.benchmark_ics()[:n], artifact.scheduler(), None, artifact.plant)
    active = traj.active_mask()
    plain = c.PolicyScheduler(artifact.policy, plant=artifact.plant)
    return traj, int((plain(traj.states[:, :-1][active]) != traj.indices[active]).sum())
