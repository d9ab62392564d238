"""CMA-ES through pycma's ask/tell (docs/model.md §7; the paper's sigma0 1.5 is `--preset paper`);
separable unless `full_cma`, since a full covariance over the ~4.7k policy parameters is too slow
to update. Its settings are the [es] section's (`ESSettings`)."""

from __future__ import annotations

import numpy as np

from .errors import TrainingError
from .sections import ESSettings


class CMAES:
    """pycma's CMAEvolutionStrategy behind the same ask/tell/stop as `CEM` (maximises fitness)."""

    def __init__(
        self, mean0: np.ndarray, settings: ESSettings | None = None, seed: int = 0
    ) -> None:
        import cma

        self.settings = settings = settings or ESSettings()
        opts = {
            "popsize": settings.popsize,
            "seed": int(seed) % (2**31 - 1) + 1,
            "CMA_diagonal": not settings.full_cma,  # pycma's name for separable CMA-ES
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
            "maxiter": np.inf,
            "tolfun": 0,
            "tolx": 0,
            "tolflatfitness": np.inf,
            "tolstagnation": np.inf,
        }
        self.es = cma.CMAEvolutionStrategy(
            np.asarray(mean0, dtype=np.float64), settings.sigma0, opts
        )
        self.best_x = np.asarray(mean0, dtype=np.float64).copy()
        self.best_f = -np.inf

    @property
    def generation(self) -> int:
        return int(self.es.countiter)

    @property
    def mean(self) -> np.ndarray:
        return np.asarray(self.es.mean, dtype=np.float64)

    def ask(self) -> np.ndarray:
        return np.asarray(self.es.ask(), dtype=np.float64)

    def tell(self, solutions: np.ndarray, fitness: np.ndarray) -> None:
        """pycma minimises: it is told -fitness."""
        fitness = np.asarray(fitness, dtype=np.float64)
        if len(fitness) != len(solutions):
            raise TrainingError(
                f"tell got {len(fitness)} fitness values for {len(solutions)} solutions"
            )
        best = int(np.argmax(fitness))
        if fitness[best] > self.best_f:
            self.best_f = float(fitness[best])
            self.best_x = np.asarray(solutions[best], dtype=np.float64).copy()
        self.es.tell(list(np.asarray(solutions)), list(-fitness))

    def stop(self) -> dict[str, str]:
        return {str(k): str(v) for k, v in self.es.stop().items()}

    @property
    def result(self) -> dict:
        return {"xmean": self.mean, "xbest": self.best_x.copy(), "fbest": self.best_f}

    def state(self) -> dict:
        return {
            "std_mean": float(self.es.sigma * np.mean(self.es.sm.variances**0.5)),
            "noise": float(self.es.sigma),
        }
