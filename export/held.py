"""What a held scheduler remembers between calls: the index it returned last for each episode of
the batch (NO_INDEX after construction, after `reset()` and when the batch size changes)."""

from __future__ import annotations

import numpy as np

from csched.schedulers import NO_INDEX


class HeldMemory:
    """The previous indices `held_choice` / `<p>_select_held` take, one per episode."""

    def __init__(self) -> None:
        self.previous: np.ndarray | None = None

    def reset(self) -> None:
        """Forget: the next call starts every episode from the plain argmax."""
        self.previous = None

    def last(self, n: int) -> np.ndarray:
        """The previous indices for a batch of `n` episodes (NO_INDEX for new episodes)."""
        if self.previous is None or len(self.previous) != n:
            self.previous = np.full(n, NO_INDEX, np.int64)
        return self.previous

    def keep(self, index: np.ndarray) -> np.ndarray:
        """Remember `index` for the next call and return a copy the caller may change."""
        self.previous = np.asarray(index, np.int64)
        return self.previous.copy()
