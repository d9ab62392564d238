"""Perturbed benchmarks: the docs/model.md §8 noise study and a mid-episode force pulse, both seeded.

Every scheduler sees exactly the same ICs and the same perturbations, so the cost change
against its own unperturbed run is a fair comparison. The perturbations are made chunk by
chunk (`AccelNoise`, `ForcePulses`), identical to the whole array whatever the chunk size.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

import csched as c

from .benchmark import EvalResult, Perturbation, evaluate
from .loading import LoadedScheduler
from .options import SCENARIO_SEED

NEAR_ORIGIN_FRACTION = 0.1
"""Noise-study ICs: uniform in this fraction of the benchmark box (|θ| <= 0.05 rad, ...)."""

NOISE_AMPLITUDE = (10.0, 20.0)
"""Uniform accel noise per substep: ±10 m/s² on ddx, ±20 rad/s² on ddθ (the authors' values)."""

PULSE_MAX_FORCE = 4.0  # N
PULSE_DURATION = (0.1, 0.3)  # s


def near_origin_ics(n: int = c.BENCHMARK_N, seed: int = c.BENCHMARK_SEED) -> np.ndarray:
    """n ICs uniform in NEAR_ORIGIN_FRACTION of the docs/model.md §8 box, from a fixed seed."""
    return NEAR_ORIGIN_FRACTION * c.benchmark_ics(n, seed)


class AccelNoise:
    """Seeded uniform (ddx, ddθ) noise per substep, made for any rows [start, stop) on demand.

    Row i is the same whichever chunk it is made in: the generator is advanced to it
    (one 64-bit draw per value), so the noise of a million episodes never exists at once.
    """

    def __init__(self, seed: int = SCENARIO_SEED, plant: c.PlantParams = c.DEFAULT_PLANT) -> None:
        self.seed, self.plant = seed, plant
        self.shape = (plant.episode_steps, plant.substeps, 2)

    def __call__(self, start: int, stop: int) -> np.ndarray:
        """(stop - start, steps, substeps, 2) noise of episodes start .. stop - 1."""
        bits = np.random.PCG64(self.seed)
        bits.advance(start * math.prod(self.shape))
        draw = np.random.Generator(bits).uniform(-1.0, 1.0, (stop - start, *self.shape))
        return draw * np.asarray(NOISE_AMPLITUDE)


def accel_noise(
    n: int, seed: int = SCENARIO_SEED, plant: c.PlantParams = c.DEFAULT_PLANT
) -> np.ndarray:
    """(n, steps, substeps, 2) uniform (ddx, ddθ) noise for `c.rollout(accel_noise=...)`."""
    return AccelNoise(seed, plant)(0, n)


class ForcePulses:
    """One force pulse per episode from mid-episode, random sign, magnitude U(0, 4] N, duration
    U(0.1, 0.3) s, seeded; the (rows, steps) forces of any rows made on demand."""

    def __init__(
        self, n: int, seed: int = SCENARIO_SEED, plant: c.PlantParams = c.DEFAULT_PLANT
    ) -> None:
        rng = np.random.default_rng(seed)
        self.plant = plant
        self.sign = rng.choice((-1.0, 1.0), n)
        self.magnitude = PULSE_MAX_FORCE * (1.0 - rng.uniform(0.0, 1.0, n))
        self.steps = np.rint(rng.uniform(*PULSE_DURATION, n) / plant.period).astype(int)

    def __call__(self, start: int, stop: int) -> np.ndarray:
        """(stop - start, steps) external force of episodes start .. stop - 1."""
        first = self.plant.episode_steps // 2
        k = np.arange(self.plant.episode_steps)[None, :]
        on = (k >= first) & (k < first + self.steps[start:stop, None])
        force = self.sign[start:stop] * self.magnitude[start:stop]
        return np.where(on, force[:, None], 0.0)


def force_pulses(
    n: int, seed: int = SCENARIO_SEED, plant: c.PlantParams = c.DEFAULT_PLANT
) -> np.ndarray:
    """(n, steps) external force of `ForcePulses` for `c.rollout(f_dist=...)`."""
    return ForcePulses(n, seed, plant)(0, n)


def compare(
    schedulers: Sequence[c.Scheduler | LoadedScheduler],
    ics: np.ndarray,
    progress: bool = True,
    **perturbation: Perturbation,
) -> tuple[list[EvalResult], list[EvalResult]]:
    """(clean, perturbed) results of every scheduler on the same ICs; timing only once.
    `perturbation`: `f_dist` and/or `accel_noise` of `evaluate_scheduler`."""
    clean = evaluate(schedulers, ics, timing=False, progress=progress)
    perturbed = evaluate(schedulers, ics, progress=progress, **perturbation)
    return clean, perturbed


def cost_change_pct(clean: EvalResult, perturbed: EvalResult) -> float:
    """Relative change of the mean cost J (with penalty) caused by the perturbation, in %."""
    return 100.0 * (perturbed.summary.mean_cost - clean.summary.mean_cost) / clean.summary.mean_cost


@dataclass(frozen=True)
class Scenario:
    """A perturbed benchmark: its own ICs, and what perturbs them (an `evaluate_scheduler`
    keyword and the seeded perturbation of n episodes)."""

    name: str
    ics_source: str
    """Where its ICs come from, as the results name it."""
    ics: Callable[[int, int], np.ndarray]
    """(n, IC seed) -> the scenario's ICs."""
    keyword: str
    make: Callable[[int, int], Perturbation]
    """(n episodes, scenario seed) -> the perturbation."""

    def perturbation(self, n: int, seed: int = SCENARIO_SEED) -> dict[str, Perturbation]:
        """The keyword arguments of `evaluate_scheduler` that perturb n episodes."""
        return {self.keyword: self.make(n, seed)}

    def study(
        self,
        schedulers: Sequence[c.Scheduler | LoadedScheduler],
        ics: np.ndarray | None = None,
        seed: int = SCENARIO_SEED,
        progress: bool = True,
    ) -> tuple[list[EvalResult], list[EvalResult]]:
        """(clean, perturbed) results of every scheduler on `ics` (default: the scenario's
        own), all perturbed alike (seeded)."""
        ics = self.ics(c.BENCHMARK_N, c.BENCHMARK_SEED) if ics is None else c.as_states(ics)
        return compare(schedulers, ics, progress, **self.perturbation(len(ics), seed))


NOISE = Scenario(
    "noise", "near-origin", near_origin_ics, "accel_noise", lambda _n, s: AccelNoise(s)
)
"""docs/model.md §8 noise study: near-origin ICs, the same seeded accel noise for all."""
DISTURBANCE = Scenario("disturbance", "benchmark", c.benchmark_ics, "f_dist", ForcePulses)
"""The benchmark ICs with one seeded force pulse per episode from mid-episode."""

noise_study = NOISE.study
disturbance_study = DISTURBANCE.study
