"""Clocks for the fixed-step loop, in integer nanoseconds so an absolute schedule never drifts.

`MonotonicClock` is the real one (sleep, then spin for precision); `FakeClock` is deterministic:
time moves only when the code under test sleeps, spins or calls `advance` (the loop's tests).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol, runtime_checkable

from csched.errors import ConfigError

NS_PER_S = 1_000_000_000


@runtime_checkable
class Clock(Protocol):
    """A monotonic time source the loop can wait on."""

    def now_ns(self) -> int:
        """Monotonic time in nanoseconds."""
        ...

    def sleep_ns(self, duration_ns: int) -> None:
        """Block for about `duration_ns` (may oversleep, as an OS sleep does)."""
        ...


def wait_until(
    clock: Clock, target_ns: int, spin_ns: int, warm: Callable[[], object] | None = None
) -> int:
    """Sleep until `spin_ns` before `target_ns`, call `warm`, then spin; returns the wake-up time.

    Returns at once (without waiting or warming) when `target_ns` is already past.
    """
    remaining = target_ns - clock.now_ns()
    if remaining <= 0:
        return clock.now_ns()
    if remaining > spin_ns:
        clock.sleep_ns(remaining - spin_ns)
    if warm is not None:
        warm()
    now = clock.now_ns()
    while now < target_ns:
        now = clock.now_ns()
    return now


class MonotonicClock:
    """The OS monotonic clock (`time.perf_counter_ns`, CLOCK_MONOTONIC on Linux)."""

    def now_ns(self) -> int:
        return time.perf_counter_ns()

    def sleep_ns(self, duration_ns: int) -> None:
        if duration_ns > 0:
            time.sleep(duration_ns / NS_PER_S)


class FakeClock:
    """Deterministic time: every clock read costs `read_cost_ns`, every sleep oversleeps by
    `oversleep_ns`; `advance` stands in for computation. Used to test loop logic exactly."""

    def __init__(self, start_ns: int = 0, read_cost_ns: int = 1_000, oversleep_ns: int = 0) -> None:
        if read_cost_ns < 1:
            raise ConfigError("FakeClock.read_cost_ns must be >= 1, or a spin would never end")
        self.t = int(start_ns)
        self.read_cost_ns = int(read_cost_ns)
        self.oversleep_ns = int(oversleep_ns)
        self.sleeps: list[int] = []

    def now_ns(self) -> int:
        self.t += self.read_cost_ns
        return self.t

    def sleep_ns(self, duration_ns: int) -> None:
        self.sleeps.append(int(duration_ns))
        self.t += max(0, int(duration_ns)) + self.oversleep_ns

    def advance(self, duration_ns: int) -> None:
        """Let `duration_ns` pass, as a computation would."""
        self.t += int(duration_ns)
