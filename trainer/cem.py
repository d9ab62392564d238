"""Cross-entropy method with a diagonal Gaussian and decaying extra noise (docs/model.md §7, paper eqs. 2-4),
as an explicit ask/tell strategy (maximises fitness). Its settings are the [es] section's
(`ESSettings`: the recipe's defaults; the paper's are `--preset paper`)."""

from __future__ import annotations

import numpy as np

from .errors import TrainingError
from .sections import ESSettings


class CEM:
    """mean/std of a diagonal Gaussian; `tell` refits them to the elite (uniform weights) and adds
    the extra variance Z_t = max(noise * decay^t, floor) that keeps the search from collapsing."""

    def __init__(
        self, mean0: np.ndarray, settings: ESSettings | None = None, seed: int = 0
    ) -> None:
        self.settings = settings = settings or ESSettings()
        self.n_elite = max(1, round(settings.popsize * settings.elite_frac))
        self.mean = np.asarray(mean0, dtype=np.float64).copy()
        self.std = np.full_like(self.mean, settings.std0)
        self.generation = 0
        self.rng = np.random.default_rng(seed)
        self.best_x: np.ndarray = self.mean.copy()
        self.best_f = -np.inf
        self._asked: np.ndarray | None = None

    @property
    def noise(self) -> float:
        """The extra variance added at the current generation."""
        c = self.settings
        return max(c.extra_noise * c.noise_decay**self.generation, c.noise_floor)

    def ask(self) -> np.ndarray:
        """A (popsize, D) batch of candidates drawn from N(mean, diag(std^2))."""
        eps = self.rng.standard_normal((self.settings.popsize, self.mean.size))
        self._asked = self.mean + self.std * eps
        return self._asked

    def tell(self, solutions: np.ndarray, fitness: np.ndarray) -> None:
        """Refit to the best `n_elite` of `solutions` by `fitness` (higher is better)."""
        solutions = np.asarray(solutions, dtype=np.float64)
        fitness = np.asarray(fitness, dtype=np.float64)
        if solutions.ndim != 2 or solutions.shape[1] != self.mean.size:
            raise TrainingError(
                f"tell needs solutions of shape (P, {self.mean.size}), got {solutions.shape}"
            )
        if fitness.shape != (solutions.shape[0],):
            raise TrainingError(
                f"tell got {fitness.size} fitness values for {solutions.shape[0]} solutions"
            )
        if not np.all(np.isfinite(fitness)):
            raise TrainingError("tell got NaN or inf fitness values")
        elite = np.argsort(-fitness, kind="stable")[: self.n_elite]
        if fitness[elite[0]] > self.best_f:
            self.best_f = float(fitness[elite[0]])
            self.best_x = solutions[elite[0]].copy()
        chosen = solutions[elite]
        self.mean = chosen.mean(axis=0)
        var = chosen.var(axis=0) + self.noise
        self.std = np.maximum(np.sqrt(var), self.settings.std_floor)
        self.generation += 1

    def stop(self) -> dict[str, str]:
        """Reasons to stop (empty: go on): the distribution has collapsed onto its floor."""
        c = self.settings
        if self.noise <= c.noise_floor and float(self.std.max()) <= c.std_floor * 1.0001:
            return {"converged": f"std at its floor {c.std_floor}"}
        return {}

    @property
    def result(self) -> dict:
        """The current mean (the policy to ship) and the best candidate seen."""
        return {"xmean": self.mean.copy(), "xbest": self.best_x.copy(), "fbest": self.best_f}

    def state(self) -> dict:
        """Summary statistics for the training log."""
        return {"std_mean": float(self.std.mean()), "noise": self.noise}
