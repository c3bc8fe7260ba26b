"""Monte-Carlo search (paper section 3): independent uniform draws within the bounds."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from mcatune.errors import ConfigError
from mcatune.tuning.optimizers.base import Optimizer


class MonteCarlo(Optimizer):
    """Uniform random sampling of the box, ``batch_size`` points per batch, seeded."""

    name = "montecarlo"
    accepts_partial_batches = True

    def __init__(
        self, lower: ArrayLike, upper: ArrayLike, *, seed: int = 0, batch_size: int = 20
    ) -> None:
        super().__init__(lower, upper, seed=seed)
        if batch_size < 1:
            raise ConfigError(f"batch_size must be >= 1, got {batch_size}")
        self.batch_size = int(batch_size)

    warm_startable = True

    def warm_start(self, X: ArrayLike) -> None:
        """The sets ``X`` are evaluated first (the first batch begins with them)."""
        self._seeds = self._warm_sets(X)[: self.batch_size]

    def _ask(self, max_k: int | None) -> np.ndarray:
        k = self.batch_size if max_k is None else min(self.batch_size, max_k)
        X = self._uniform(k)
        seeds, self._seeds = getattr(self, "_seeds", None), None
        if seeds is not None:
            n = min(len(seeds), k)
            X[:n] = seeds[:n]
        return X

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        pass
