"""The scheduler closed loop in real time against the local plant simulation (no bus).

Each tick observes the plant, asks the backend for an index (the timed step), applies that
controller's force and advances the plant one period (untimed: it stands for the physics).
Episodes run back to back from a set of initial conditions; a skipped tick holds the last force.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

import csched as c
from csched.errors import ConfigError

from .backends import Backend
from .clock import NS_PER_S, Clock, wait_until
from .loop import FixedStepLoop, LoopResult, Step, TickRecord


def inject_delay(step: Step, clock: Clock, delay_s: float, every: int) -> Step:
    """Wrap `step` so ticks k = every-1, 2*every-1, ... take `delay_s` longer (a stall test)."""
    if delay_s < 0 or every < 1:
        raise ConfigError(f"inject needs delay >= 0 and every >= 1, got {delay_s} s / {every}")
    delay_ns = round(delay_s * NS_PER_S)

    def delayed(k: int) -> int:
        if k % every == every - 1:
            wait_until(clock, clock.now_ns() + delay_ns, spin_ns=0)
        return step(k)

    return delayed


def injected_ticks(n_ticks: int, every: int) -> list[int]:
    """The ticks `inject_delay` stalls within the first `n_ticks`."""
    return list(range(every - 1, n_ticks, every))


class PlantSim:
    """The plant advanced one control period per tick; records each episode for `c.summarize`."""

    def __init__(
        self,
        ics: np.ndarray,
        plant: c.PlantParams = c.DEFAULT_PLANT,
        gains: c.ControllerGains = c.DEFAULT_GAINS,
    ) -> None:
        self.ics = c.as_states(ics)
        self.plant, self.gains = plant, gains
        self.episodes: list[tuple[np.ndarray, np.ndarray, np.ndarray, bool]] = []
        self._next_ic = 0
        self._start_episode()

    def _start_episode(self) -> None:
        self.state = self.ics[self._next_ic % len(self.ics)].reshape(1, 4).copy()
        self._next_ic += 1
        self._states = [self.state[0].copy()]
        self._indices: list[int] = []
        self._forces: list[float] = []
        self._force = 0.0
        self._index = -1

    def advance(self, index: int | None) -> None:
        """Apply controller `index` for one period (None: hold the last force), then step."""
        if index is not None:
            self._index = index
            self._force = float(c.controller_force(self.state, index, self.gains, self.plant)[0])
        self.state = c.step(self.state, self._force, self.plant)
        self._indices.append(self._index)
        self._forces.append(self._force)
        self._states.append(self.state[0].copy())
        fell = bool(c.failed(self.state, self.plant)[0])
        if fell or len(self._indices) >= self.plant.episode_steps:
            self.episodes.append(
                (np.array(self._states), np.array(self._indices), np.array(self._forces), fell)
            )
            self._start_episode()

    @property
    def partial_steps(self) -> int:
        """Steps of the episode still running (not in `trajectory`)."""
        return len(self._indices)

    def trajectory(self) -> c.Trajectory | None:
        """The finished episodes as one Trajectory (frozen after a failure), None if none."""
        if not self.episodes:
            return None
        n, k = len(self.episodes), self.plant.episode_steps
        states = np.empty((n, k + 1, 4))
        indices = np.full((n, k), -1, dtype=np.int8)
        forces = np.zeros((n, k))
        length = np.zeros(n, dtype=np.int64)
        fell = np.zeros(n, dtype=bool)
        for e, (s, idx, f, failed) in enumerate(self.episodes):
            steps = len(idx)
            states[e, : steps + 1] = s
            states[e, steps + 1 :] = s[-1]
            indices[e, :steps] = idx
            forces[e, :steps] = f
            length[e], fell[e] = steps, failed
        return c.Trajectory(states, indices, forces, length, fell)


@dataclass
class ClosedLoopResult:
    """The loop's timing record and the control outcome of the finished episodes."""

    loop: LoopResult
    sim: PlantSim
    summary: c.Summary | None
    inject_every: int | None = None

    @property
    def fallback_ticks(self) -> list[int]:
        """Ticks whose output was the fallback."""
        return [r.tick for r in self.loop.records if r.fallback]


def run_closed_loop(
    backend: Backend,
    loop: FixedStepLoop,
    duration_s: float,
    ics: np.ndarray | None = None,
    plant: c.PlantParams = c.DEFAULT_PLANT,
    gains: c.ControllerGains = c.DEFAULT_GAINS,
    inject_delay_s: float = 0.0,
    inject_every: int | None = None,
    on_tick: Callable[[TickRecord | None], None] | None = None,
) -> ClosedLoopResult:
    """Run `backend` against the plant for `duration_s` of real (loop-clock) time.

    The plant's substep is scaled so one plant period equals the loop period. `ics` default to
    the benchmark set; `on_tick` is called after every tick (progress bars).
    """
    plant = dataclasses.replace(plant, dt=loop.period_ns / NS_PER_S / plant.substeps)
    sim = PlantSim(c.benchmark_ics() if ics is None else ics, plant, gains)

    def step(k: int) -> int:
        return backend.select(sim.state[0])

    timed = (
        step
        if inject_every is None
        else inject_delay(step, loop.clock, inject_delay_s, inject_every)
    )

    def apply(k: int, output: int | None, record: TickRecord | None) -> None:
        sim.advance(output)
        if on_tick is not None:
            on_tick(record)

    result = loop.run(timed, apply, duration_s=duration_s, warm=lambda: step(-1))
    traj = sim.trajectory()
    summary = c.summarize(traj) if traj is not None else None
    return ClosedLoopResult(result, sim, summary, inject_every)
