"""The fixed-step loop: releases on an absolute schedule, measures every deadline, enforces it.

Tick k is released at t0 + k*T on a monotonic clock, so a late tick never shifts the others.
Per tick the loop times `step(k) -> index` and checks the deadline (release + budget). A miss
replaces that tick's output by the fallback (hold the last output, or a named safe controller);
K consecutive missed periods raise a fault. An overrun never queues work: releases whose whole
period has already passed are skipped and counted.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from csched.errors import ConfigError
from csched.params import CONTROLLERS, VF

from .clock import NS_PER_S, Clock, MonotonicClock, wait_until
from .realtime import RealtimeOptions, realtime_session
from .stats import DeadlineStats

HOLD = "hold"
"""Fallback that repeats the last output (the initial index before any output)."""

Step = Callable[[int], int]
"""`step(k) -> controller index` for tick k: the timed work (observe + select)."""

Apply = Callable[[int, "int | None", "TickRecord | None"], "bool | None"]
"""`apply(k, output, record)` after each tick, untimed; output and record are None for a skipped
tick (the actuator holds its last command). Returning False stops the loop."""


def resolve_fallback(spec: str | int) -> int | None:
    """ "hold" -> None; a controller name ("LQR") or index (2) -> that index."""
    if isinstance(spec, str) and spec.lower() == HOLD:
        return None
    if isinstance(spec, str) and spec.isdigit():
        spec = int(spec)
    if isinstance(spec, str) and spec.upper() in CONTROLLERS:
        return CONTROLLERS.index(spec.upper())
    if isinstance(spec, int) and spec in range(len(CONTROLLERS)):
        return spec
    raise ConfigError(
        f"fallback must be {HOLD!r}, a controller name ({', '.join(CONTROLLERS)}) "
        f"or an index 0..{len(CONTROLLERS) - 1}, got {spec!r}"
    )


@dataclass(slots=True)
class TickRecord:
    """What happened at one executed tick (times in ns on the loop's clock)."""

    tick: int
    release_ns: int
    start_ns: int
    end_ns: int
    selected: int
    output: int
    met: bool
    fault: bool
    skipped_before: int = 0

    @property
    def lateness_ns(self) -> int:
        """Release jitter: how long after its release the tick started."""
        return self.start_ns - self.release_ns

    @property
    def compute_ns(self) -> int:
        """Time spent in `step`."""
        return self.end_ns - self.start_ns

    @property
    def fallback(self) -> bool:
        """True when the output is the fallback rather than the step's own answer."""
        return not self.met


@dataclass
class LoopResult:
    """Every executed tick plus the counters; `stats()` summarises them. `fault_ticks` are the
    ticks whose miss (or overrun into skipped releases) raised a fault."""

    records: list[TickRecord]
    period_ns: int
    budget_ns: int
    t0_ns: int
    skipped: int
    fault_ticks: list[int]
    stop_reason: str
    realtime: dict[str, str] = field(default_factory=dict)

    @property
    def faults(self) -> int:
        """How many times a run of K missed periods raised a fault."""
        return len(self.fault_ticks)

    def ticks_csv(self) -> str:
        """One row per executed tick, times in ns from t0 (release = tick * period exactly)."""
        rows = [
            "tick,release_ns,start_ns,end_ns,lateness_ns,compute_ns,selected,output,met,fault,"
            "skipped_before"
        ]
        rows += [
            f"{r.tick},{r.release_ns - self.t0_ns},{r.start_ns - self.t0_ns},"
            f"{r.end_ns - self.t0_ns},{r.lateness_ns},{r.compute_ns},{r.selected},{r.output},"
            f"{int(r.met)},{int(r.fault)},{r.skipped_before}"
            for r in self.records
        ]
        return "\n".join(rows) + "\n"

    def stats(self, backend: str = "") -> DeadlineStats:
        """Deadline statistics of this run."""
        return DeadlineStats.from_samples(
            lateness_ns=[r.lateness_ns for r in self.records],
            compute_ns=[r.compute_ns for r in self.records],
            misses=sum(not r.met for r in self.records),
            skipped=self.skipped,
            faults=self.faults,
            period_ns=self.period_ns,
            budget_ns=self.budget_ns,
            backend=backend,
        )


class FixedStepLoop:
    """Run a step every `period_s` on an absolute schedule with deadline enforcement.

    `budget_s` is the relative deadline (output ready by release + budget; default: the period).
    `fallback` is "hold" or a controller name/index; `initial_index` is what "hold" gives before
    any output. `max_misses` K consecutive missed periods (over-budget ticks and skipped releases)
    raise a fault; with `stop_on_fault` the run then ends. `spin_s` is how long before a release
    the loop stops sleeping and spins on the clock: 1 ms by default, which absorbs the wake-up
    latency of a loaded virtual machine at the cost of up to 10 % of one core.
    """

    def __init__(
        self,
        period_s: float = 0.01,
        budget_s: float | None = None,
        *,
        fallback: str | int = HOLD,
        initial_index: int = VF,
        max_misses: int = 3,
        stop_on_fault: bool = False,
        spin_s: float = 1e-3,
        clock: Clock | None = None,
        realtime: RealtimeOptions | None = None,
    ) -> None:
        if not period_s > 0:
            raise ConfigError(f"period must be > 0 s, got {period_s!r}")
        budget_s = period_s if budget_s is None else budget_s
        if not 0 < budget_s <= period_s:
            raise ConfigError(f"budget must be in (0, period = {period_s} s], got {budget_s!r}")
        if max_misses < 1:
            raise ConfigError(f"max_misses (K) must be >= 1, got {max_misses}")
        if not 0 <= spin_s <= period_s:
            raise ConfigError(f"spin must be in [0, period], got {spin_s!r} s")
        if initial_index not in range(len(CONTROLLERS)):
            raise ConfigError(f"initial_index must be 0..{len(CONTROLLERS) - 1}")
        self.period_ns = round(period_s * NS_PER_S)
        self.budget_ns = round(budget_s * NS_PER_S)
        self.spin_ns = round(spin_s * NS_PER_S)
        self.fallback = resolve_fallback(fallback)
        self.initial_index = initial_index
        self.max_misses = max_misses
        self.stop_on_fault = stop_on_fault
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.realtime = realtime if realtime is not None else RealtimeOptions()

    def _enters_fault(self, run_before: int, run_after: int) -> bool:
        """True when a run of missed periods reaches K with this update."""
        return run_before < self.max_misses <= run_after

    def ticks_for(self, duration_s: float) -> int:
        """How many releases fall in `duration_s`."""
        return max(0, round(duration_s * NS_PER_S / self.period_ns))

    def run(
        self,
        step: Step,
        apply: Apply | None = None,
        *,
        ticks: int | None = None,
        duration_s: float | None = None,
        warm: Callable[[], object] | None = None,
    ) -> LoopResult:
        """Run `ticks` releases (or `duration_s` worth); the first release is one period from now.

        `warm` (untimed) runs after each sleep, before the spin: a dry call of the step there
        reloads the code and weights a 10 ms sleep let go cold (on this VM the first call after
        a sleep costs ~35 µs instead of ~2 µs for the C backend).
        """
        if (ticks is None) == (duration_s is None):
            raise ConfigError("give exactly one of ticks or duration_s")
        n_ticks = ticks if ticks is not None else self.ticks_for(duration_s or 0.0)
        if n_ticks < 0:
            raise ConfigError(f"ticks must be >= 0, got {n_ticks}")
        with realtime_session(self.realtime) as report:
            result = self._run(step, apply, n_ticks, warm)
        result.realtime = report
        return result

    def _run(
        self, step: Step, apply: Apply | None, n_ticks: int, warm: Callable[[], object] | None
    ) -> LoopResult:
        clock, period = self.clock, self.period_ns
        records: list[TickRecord] = []
        t0 = clock.now_ns() + period
        last_output = self.initial_index
        run = skipped = skipped_before = 0
        fault_ticks: list[int] = []
        reason = "completed"
        k = 0
        while k < n_ticks:
            release = t0 + k * period
            start = wait_until(clock, release, self.spin_ns, warm)
            selected = int(step(k))
            end = clock.now_ns()
            met = end - release <= self.budget_ns
            if self._enters_fault(run, 0 if met else run + 1):
                fault_ticks.append(k)
            run = 0 if met else run + 1
            fallback = last_output if self.fallback is None else self.fallback
            output = selected if met else fallback
            last_output = output
            fault = run >= self.max_misses
            record = TickRecord(
                k, release, start, end, selected, output, met, fault, skipped_before
            )
            records.append(record)
            if apply is not None and apply(k, output, record) is False:
                reason = "stopped by apply"
                break
            nxt = min(max(k + 1, (clock.now_ns() - t0) // period), n_ticks)
            skipped_before = nxt - k - 1
            skipped += skipped_before
            if apply is not None and any(apply(j, None, None) is False for j in range(k + 1, nxt)):
                reason = "stopped by apply"
                break
            if self._enters_fault(run, run + skipped_before):
                fault_ticks.append(k)
            run += skipped_before
            if self.stop_on_fault and run >= self.max_misses:
                reason = "fault"
                break
            k = nxt
        return LoopResult(records, period, self.budget_ns, t0, skipped, fault_ticks, reason)
