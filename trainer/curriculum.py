"""Curricula of docs/model.md §6: difficulty by generation for the ES trainers, by success rate for
SB3. Their settings are the [curriculum] and [success_curriculum] sections."""

from __future__ import annotations

from collections import deque

import numpy as np

from .sections import CurriculumSettings, SuccessCurriculumSettings


class GenerationCurriculum:
    """c(g) = min(max, start + step * floor(g / every)); the authors used every = 100.

    Episodes grow linearly from `min_steps` to full length until c reaches `full_length_at`
    (short episodes are enough while the ICs are small, and make early generations cheap).
    """

    def __init__(self, settings: CurriculumSettings | None = None) -> None:
        self.settings = settings or CurriculumSettings()

    def difficulty(self, generation: int) -> float:
        s = self.settings
        return float(min(s.max, s.start + s.step * (generation // s.every)))

    def episode_steps(self, difficulty: float, full: int) -> int:
        """Episode length at this difficulty (<= full)."""
        s = self.settings
        frac = min(1.0, difficulty / s.full_length_at) if s.full_length_at > 0 else 1.0
        return int(min(full, max(min(s.min_steps, full), round(full * frac))))


class SuccessCurriculum:
    """Raise c by `up` when >= `promote` of the last `window` episodes survived, lower by `down`
    when <= `demote` did (docs/model.md §6: start 0.10, +0.10, -0.05)."""

    def __init__(self, settings: SuccessCurriculumSettings | None = None) -> None:
        self.settings = settings = settings or SuccessCurriculumSettings()
        self.difficulty = settings.start
        self._recent: deque[bool] = deque(maxlen=settings.window)

    def update(self, successes: np.ndarray | list[bool]) -> float:
        """Feed finished episodes' success flags; returns the (possibly changed) difficulty."""
        s = self.settings
        self._recent.extend(bool(x) for x in successes)
        if len(self._recent) < s.window:
            return self.difficulty
        rate = sum(self._recent) / len(self._recent)
        new = self.difficulty
        if rate >= s.promote:
            new = min(s.high, self.difficulty + s.up)
        elif rate <= s.demote:
            new = max(s.low, self.difficulty - s.down)
        if new != self.difficulty:
            self.difficulty = round(new, 6)
            self._recent.clear()
        return self.difficulty

    @property
    def success_rate(self) -> float:
        return sum(self._recent) / len(self._recent) if self._recent else float("nan")
