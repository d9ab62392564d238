"""Trials as Ray tasks: at most N at a time, each in a fresh worker process (`max_calls=1`, so no
state, thread setting or leaked memory passes from one trial to the next), never retried.

A trial that raises comes back with its error; one whose worker dies (killed, out of memory)
or runs past the timeout is reported with what Ray saw, and the sweep goes on. Ctrl-C cancels
the running trials and re-raises, after every finished trial has been recorded."""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any

from csched.evaluation.ray_executor import ray_module
from csched.progress import progress_bar

from .results import FAILED
from .spec import Trial
from .trial import run_trial

Record = Callable[[Trial, dict[str, Any]], None]
"""Called with each trial and what its task returned (or a failure made from Ray's error)."""
Started = Callable[[Trial], None]
POLL_S = 1.0
"""How often the loop wakes to refresh progress and check timeouts."""


def failure(error: str, wall_s: float | None = None) -> dict[str, Any]:
    return {
        "status": FAILED,
        "error": error,
        "wall_s": None if wall_s is None else round(wall_s, 2),
    }


def _first_line(exc: BaseException) -> str:
    lines = [line.strip() for line in str(exc).strip().splitlines() if line.strip()]
    return lines[0] if lines else type(exc).__name__


def explain(ray: ModuleType, exc: BaseException) -> str:
    """Why Ray lost a trial, in one line."""
    errors = ray.exceptions
    if isinstance(exc, errors.OutOfMemoryError):
        return f"out of memory: Ray's memory monitor killed the trial ({_first_line(exc)})"
    if isinstance(exc, errors.WorkerCrashedError):
        return "killed: the trial's worker process died (a signal, a crash or the OOM killer)"
    if isinstance(exc, errors.TaskCancelledError):
        return "cancelled"
    if isinstance(exc, errors.RayTaskError):
        cause = exc.cause
        return f"{type(cause).__name__}: {cause}" if cause is not None else _first_line(exc)
    return f"{type(exc).__name__}: {_first_line(exc)}"


class Progress:
    """One line: trials done / running / failed (tqdm on stderr)."""

    def __init__(self, total: int, kept: int, enabled: bool) -> None:
        self.bar = progress_bar(total, "trials", "trial", enabled, dynamic_ncols=True)
        self.kept, self.done, self.failed, self.running = kept, 0, 0, 0
        self.show()

    def show(self, refresh: bool = True) -> None:
        kept = f" (+{self.kept} kept)" if self.kept else ""
        self.bar.set_postfix_str(
            f"done {self.done}{kept} / running {self.running} / failed {self.failed}",
            refresh=refresh,
        )

    def finished(self, status: str) -> None:
        self.done += 1
        self.failed += status == FAILED
        self.show(refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def run_trials(
    trials: Sequence[Trial],
    record: Record,
    started: Started,
    *,
    max_concurrent: int,
    cpus_per_trial: float,
    timeout_s: float | None = None,
    progress: Progress,
) -> None:
    """Run `trials` on the connected Ray cluster, calling `started` as each one is submitted
    and `record` as it ends."""
    ray = ray_module()
    task = ray.remote(num_cpus=cpus_per_trial, max_retries=0, max_calls=1)(run_trial)
    queue = deque(trials)
    running: dict[Any, tuple[Trial, float]] = {}

    def end(ref: Any, outcome: dict[str, Any]) -> None:
        trial, _ = running.pop(ref)
        record(trial, outcome)
        progress.running = len(running)
        progress.finished(outcome["status"])

    try:
        while queue or running:
            while queue and len(running) < max_concurrent:
                trial = queue.popleft()
                ref = task.options(name=f"trial {trial.id}").remote(
                    trial.id, trial.config.to_toml()
                )
                running[ref] = (trial, time.monotonic())
                started(trial)
            progress.running = len(running)
            progress.show()
            ready, _ = ray.wait(list(running), num_returns=1, timeout=POLL_S)
            for ref in ready:
                t0 = running[ref][1]
                try:
                    outcome = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    outcome = failure(explain(ray, exc), time.monotonic() - t0)
                end(ref, outcome)
            if timeout_s is None:
                continue
            now = time.monotonic()
            for ref, (_, t0) in list(running.items()):
                if now - t0 > timeout_s:
                    ray.cancel(ref, force=True)
                    end(ref, failure(f"killed: ran past the timeout of {timeout_s:g} s", now - t0))
    except BaseException:  # Ctrl-C, SIGTERM, or what Ray made of them: stop what runs
        for ref in running:
            ray.cancel(ref, force=True)
        raise
