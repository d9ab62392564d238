"""One callback system for every trainer: `on_update` returning False stops training cleanly."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from csched.progress import progress_bar

from .budget import Budget

if TYPE_CHECKING:
    from tqdm import tqdm

    from .base import Trainer

Record = dict[str, Any]


class Callback:
    """Hooks called by `learn`: start, one record per update (generation, rollout, iteration), end."""

    def on_start(self, trainer: Trainer) -> None:
        """Before the first update."""

    def on_update(self, trainer: Trainer, record: Record) -> bool:
        """After each update; return False to stop training (best-so-far is kept)."""
        return True

    def on_end(self, trainer: Trainer) -> None:
        """After the last update, also after Ctrl-C or SIGTERM."""


class CallbackList(Callback):
    """Several callbacks as one; training stops if any of them returns False."""

    def __init__(self, callbacks: Sequence[Callback]) -> None:
        self.callbacks = list(callbacks)

    def on_start(self, trainer: Trainer) -> None:
        for cb in self.callbacks:
            cb.on_start(trainer)

    def on_update(self, trainer: Trainer, record: Record) -> bool:
        return all([cb.on_update(trainer, record) is not False for cb in self.callbacks])

    def on_end(self, trainer: Trainer) -> None:
        for cb in self.callbacks:
            cb.on_end(trainer)


class FunctionCallback(Callback):
    """Wrap `fn(trainer, record) -> bool | None` (None means go on)."""

    def __init__(self, fn: Callable[[Trainer, Record], bool | None]) -> None:
        self.fn = fn

    def on_update(self, trainer: Trainer, record: Record) -> bool:
        return self.fn(trainer, record) is not False


CallbackLike = Callback | Callable[["Trainer", Record], bool | None] | Sequence[Callback] | None
"""What `learn(budget, callback)` accepts: None, a Callback, a list of them, or a function."""


def as_callback(callback: CallbackLike) -> Callback:
    """None, a Callback, a list of them, or a plain function -> one Callback."""
    if callback is None:
        return Callback()
    if isinstance(callback, Callback):
        return callback
    if isinstance(callback, list | tuple):
        return CallbackList([as_callback(cb) for cb in callback])
    if callable(callback):
        return FunctionCallback(callback)
    raise TypeError(
        f"a callback must be a Callback, a list of them or a function, not {callback!r}"
    )


UNITS = {"generation": "gen", "epoch": "epoch", "iteration": "iter", "timesteps": "step"}
"""Progress-bar unit per trainer update counter (`Trainer.x_key`)."""


def _clock(seconds: float) -> str:
    m, s = divmod(round(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class ProgressBar(Callback):
    """tqdm on stderr counting the trainer's updates (ES generations, SB3 timesteps, DAgger
    iterations, CSNN epochs) against the budget's limit in that unit, with the score, the
    difficulty, and the elapsed time against the time budget."""

    def __init__(self, budget: Budget, disable: bool = False) -> None:
        self.budget = budget
        self.disable = disable
        self.bar: tqdm | None = None
        self._done = 0
        self._t0 = 0.0

    def on_start(self, trainer: Trainer) -> None:
        self._t0 = time.perf_counter()
        self.key = trainer.x_key
        self.score_key = trainer.score_key
        limit = self.budget.timesteps if self.key == "timesteps" else self.budget.generations
        self.total = limit
        self._start = int(getattr(trainer, "progress_start", lambda: 0)())
        self.bar = progress_bar(
            limit,
            getattr(trainer, "algorithm", "train"),
            UNITS.get(self.key, self.key),
            not self.disable,
            dynamic_ncols=True,
        )

    def on_update(self, trainer: Trainer, record: Record) -> bool:
        if self.bar is None or self.key not in record:
            return True
        now = int(record[self.key]) - self._start
        if self.total is not None:
            now = min(now, self.total)
        if now > self._done:
            self.bar.update(now - self._done)
            self._done = now
        score = record.get(self.score_key)
        elapsed = _clock(time.perf_counter() - self._t0)
        if self.budget.seconds is not None:
            elapsed += f"/{_clock(self.budget.seconds)}"
        post = {self.score_key: "-" if score is None else f"{score:.3f}"}
        if record.get("difficulty") is not None:
            post["difficulty"] = f"{record['difficulty']:.2f}"
        post["time"] = elapsed
        self.bar.set_postfix(post, refresh=True)
        return True

    def on_end(self, trainer: Trainer) -> None:
        if self.bar is not None:
            self.bar.close()
