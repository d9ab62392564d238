"""Optional OS measures for a steadier loop: CPU affinity, real-time priority, a frozen, disabled GC.

Each is applied only when asked for and only where the OS permits; `realtime_session` reports
what it did or why the OS refused, and restores the previous settings on exit.
"""

from __future__ import annotations

import gc
import os
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass

from csched.errors import ConfigError


@dataclass(frozen=True)
class RealtimeOptions:
    """`cpu`: pin the process to that CPU; `rt_priority`: SCHED_FIFO priority 1..99;
    `gc_freeze`: gc.freeze() + gc.disable() while the loop runs (no collection pauses)."""

    cpu: int | None = None
    rt_priority: int | None = None
    gc_freeze: bool = True

    def __post_init__(self) -> None:
        if self.cpu is not None and self.cpu < 0:
            raise ConfigError(f"cpu must be >= 0, got {self.cpu}")
        if self.rt_priority is not None and not 1 <= self.rt_priority <= 99:
            raise ConfigError(f"rt_priority must be 1..99 (SCHED_FIFO), got {self.rt_priority}")


def _pin(cpu: int, stack: ExitStack) -> str:
    if not hasattr(os, "sched_setaffinity"):
        return "refused: this OS has no sched_setaffinity"
    before = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError as exc:
        return f"refused: cpu {cpu}: {exc.strerror}"
    stack.callback(os.sched_setaffinity, 0, before)
    return f"pinned to cpu {cpu}"


def _prioritise(priority: int, stack: ExitStack) -> str:
    if not hasattr(os, "sched_setscheduler"):
        return "refused: this OS has no sched_setscheduler"
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return f"refused: SCHED_FIFO {priority}: {exc.strerror} (needs root or CAP_SYS_NICE)"
    stack.callback(os.sched_setscheduler, 0, policy, param)
    return f"SCHED_FIFO priority {priority}"


def _freeze_gc(stack: ExitStack) -> str:
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()

    def restore() -> None:
        gc.unfreeze()
        if was_enabled:
            gc.enable()

    stack.callback(restore)
    return "frozen and disabled"


@contextmanager
def realtime_session(options: RealtimeOptions) -> Iterator[dict[str, str]]:
    """Apply `options` for the duration of the block; yields {"affinity", "priority", "gc"}."""
    with ExitStack() as stack:
        report = {
            "affinity": "not requested" if options.cpu is None else _pin(options.cpu, stack),
            "priority": "not requested"
            if options.rt_priority is None
            else _prioritise(options.rt_priority, stack),
            "gc": _freeze_gc(stack) if options.gc_freeze else "not requested",
        }
        yield report
