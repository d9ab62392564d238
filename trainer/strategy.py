"""What the ES trainer needs of an evolution strategy: pycma's ask/tell shape, which `CEM` and
`CMAES` both have, so another strategy plugs in by having it too (no base class to inherit)."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np


class AskTellStrategy(Protocol):
    """An explicit ask/tell loop over flat parameter vectors that maximises fitness."""

    @property
    def generation(self) -> int:
        """Completed `tell` calls."""
        ...

    @property
    def mean(self) -> np.ndarray:
        """The centre of the search distribution (D,)."""
        ...

    def ask(self) -> np.ndarray:
        """A (popsize, D) batch of candidates to evaluate."""
        ...

    def tell(self, solutions: np.ndarray, fitness: np.ndarray) -> None:
        """Update from the asked `solutions` and their `fitness` (higher is better); refuses
        mismatched lengths with a TrainingError."""
        ...

    def stop(self) -> dict[str, str]:
        """Reasons to stop (empty: go on)."""
        ...

    @property
    def result(self) -> dict[str, Any]:
        """`xmean` (the policy to ship), `xbest` and `fbest` (the best candidate seen)."""
        ...

    def state(self) -> dict[str, float]:
        """Figures for the training log (`std_mean`, `noise`)."""
        ...
