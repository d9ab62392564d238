"""One callback system for every trainer: `on_update` returning False stops training cleanly."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from tqdm.auto import tqdm

from .budget import Budget

Record = dict[str, Any]


class Callback:
    """Hooks called by `learn`: start, one record per update (ES generation / SB3 rollout), end."""

    def on_start(self, trainer: Any) -> None:
        """Before the first update."""

    def on_update(self, trainer: Any, record: Record) -> bool:
        """After each update; return False to stop training (best-so-far is kept)."""
        return True

    def on_end(self, trainer: Any) -> None:
        """After the last update, also after Ctrl-C."""


class CallbackList(Callback):
    """Several callbacks as one; training stops if any of them returns False."""

    def __init__(self, callbacks: Sequence[Callback]) -> None:
        self.callbacks = list(callbacks)

    def on_start(self, trainer: Any) -> None:
        for cb in self.callbacks:
            cb.on_start(trainer)

    def on_update(self, trainer: Any, record: Record) -> bool:
        return all([cb.on_update(trainer, record) is not False for cb in self.callbacks])

    def on_end(self, trainer: Any) -> None:
        for cb in self.callbacks:
            cb.on_end(trainer)


class FunctionCallback(Callback):
    """Wrap `fn(trainer, record) -> bool | None` (None means go on)."""

    def __init__(self, fn: Callable[[Any, Record], bool | None]) -> None:
        self.fn = fn

    def on_update(self, trainer: Any, record: Record) -> bool:
        return self.fn(trainer, record) is not False


def as_callback(callback: Callback | Callable | Sequence[Callback] | None) -> Callback:
    """None, a Callback, a list of them, or a plain function -> one Callback."""
    if callback is None:
        return Callback()
    if isinstance(callback, Callback):
        return callback
    if isinstance(callback, (list, tuple)):
        return CallbackList([as_callback(cb) for cb in callback])
    return FunctionCallback(callback)


class ProgressBar(Callback):
    """tqdm on stderr: the budget's progress with the score, difficulty and elapsed time."""

    def __init__(self, budget: Budget, score_key: str, disable: bool = False) -> None:
        total, self.unit = budget.progress_total()
        self.total = int(total)
        self.score_key = score_key
        self.disable = disable
        self.bar: tqdm | None = None
        self._done = 0
        self._t0 = 0.0

    def on_start(self, trainer: Any) -> None:
        self._t0 = time.perf_counter()
        self.bar = tqdm(
            total=self.total,
            unit=self.unit,
            file=sys.stderr,
            disable=self.disable,
            desc=getattr(trainer, "algorithm", "train"),
            dynamic_ncols=True,
        )

    def on_update(self, trainer: Any, record: Record) -> bool:
        if self.bar is None:
            return True
        key = {"gen": trainer.x_key, "step": "timesteps"}.get(self.unit)
        now = min(int(record[key]) if key else int(time.perf_counter() - self._t0), self.total)
        if now > self._done:
            self.bar.update(now - self._done)
            self._done = now
        score = record.get(self.score_key)
        self.bar.set_postfix(
            {
                self.score_key: "-" if score is None else f"{score:.3f}",
                "difficulty": f"{record.get('difficulty', float('nan')):.2f}",
                "elapsed": f"{record.get('elapsed_s', 0.0):.0f}s",
            },
            refresh=False,
        )
        return True

    def on_end(self, trainer: Any) -> None:
        if self.bar is not None:
            self.bar.close()
