"""Differential evolution, DE/rand/1/bin (Storn & Price 1997), written as ask/tell.

Why not ``scipy.optimize.differential_evolution``: it owns the loop. Its ``workers=``
map and ``vectorized=True`` do hand over whole generations, but the budget, the run
record, resuming and stopping would then have to live inside a callable that scipy
calls, and stopping mid-run means raising through scipy. DE/rand/1/bin is a few lines,
so it is implemented here with scipy's defaults where they apply: generation-
synchronous ("deferred") updating as scipy uses with ``workers``, population
``15 * dim``, crossover 0.7, mutation factor dithered in [0.5, 1) per generation,
Latin-hypercube initial population, out-of-bounds components redrawn uniformly.
Convergence is ``std(f) <= atol + tol * |mean(f)|`` as in scipy, but with ``tol = 0``
and ``atol = 1e-10`` by default instead of scipy's ``tol = 0.01``: the indicators are
>= 1, so scipy's relative test would stop once the population's fitness spread falls
below ~0.01, the size of the differences that matter here (paper Tables 3-8).

Works in normalised [0, 1] coordinates.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mcatune.errors import ConfigError
from mcatune.tuning.optimizers.base import Optimizer


def _latin_hypercube(d: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """n Latin-hypercube points in [0, 1)^d drawn from ``rng`` (scipy.stats imported here:
    at module level it cost every ``mcatune tune`` ~0.5 s of CPU at start-up, DE or not)."""
    from scipy.stats import qmc

    try:
        sampler = qmc.LatinHypercube(d=d, rng=rng)  # scipy >= 1.15
    except TypeError:
        sampler = qmc.LatinHypercube(d=d, seed=rng)
    return sampler.random(n)


class DifferentialEvolution(Optimizer):
    """DE/rand/1/bin with deferred (per-generation) selection."""

    name = "de"

    def __init__(
        self,
        lower: ArrayLike,
        upper: ArrayLike,
        *,
        seed: int = 0,
        population_size: int | None = None,
        mutation: float | tuple[float, float] = (0.5, 1.0),
        crossover: float = 0.7,
        tol: float = 0.0,
        atol: float = 1e-10,
    ) -> None:
        super().__init__(lower, upper, seed=seed)
        n = 15 * self.dim if population_size is None else int(population_size)
        if n < 4:
            raise ConfigError(f"DE needs a population of at least 4, got {n}")
        if not 0.0 <= crossover <= 1.0:
            raise ConfigError(f"crossover must lie in [0, 1], got {crossover}")
        m = (mutation, mutation) if np.isscalar(mutation) else tuple(mutation)  # type: ignore[arg-type]
        if len(m) != 2 or not 0.0 <= m[0] <= m[1] <= 2.0:
            raise ConfigError(f"mutation must be a number or a range within [0, 2], got {mutation}")
        self.population_size = n
        self.mutation = (float(m[0]), float(m[1]))
        self.crossover = float(crossover)
        self.tol = float(tol)
        self.atol = float(atol)
        self.generation = 0
        self.population_u = _latin_hypercube(self.dim, n, self.rng)
        self.population_f = np.full(n, np.inf)
        self._trial_u = self.population_u.copy()
        self._initialised = False

    warm_startable = True

    def warm_start(self, X: ArrayLike) -> None:
        """The best sets ``X`` replace the first members of the initial (Latin-hypercube)
        population, up to half of it."""
        X = self._warm_sets(X)[: max(1, self.population_size // 2)]
        U = (X - self.lower) / (self.upper - self.lower)
        self.population_u[: len(U)] = np.clip(U, 0.0, 1.0)
        self._trial_u = self.population_u.copy()

    def _to_x(self, U: np.ndarray) -> np.ndarray:
        return self.lower + U * (self.upper - self.lower)

    def _ask(self, max_k: int | None) -> np.ndarray:
        if self._initialised:
            self._trial_u = self._trials()
        return self._to_x(self._trial_u)

    def _trials(self) -> np.ndarray:
        """One trial vector per member: rand/1 mutation, binomial crossover, bounds."""
        n, d = self.population_size, self.dim
        lo, hi = self.mutation
        factor = lo + (hi - lo) * self.rng.random() if hi > lo else lo
        trials = np.empty_like(self.population_u)
        for i in range(n):
            others = np.delete(np.arange(n), i)
            r1, r2, r3 = self.rng.choice(others, size=3, replace=False)
            mutant = self.population_u[r1] + factor * (
                self.population_u[r2] - self.population_u[r3]
            )
            cross = self.rng.random(d) < self.crossover
            cross[self.rng.integers(d)] = True
            trials[i] = np.where(cross, mutant, self.population_u[i])
        outside = (trials < 0.0) | (trials > 1.0)
        trials[outside] = self.rng.random(int(outside.sum()))
        return trials

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        if not self._initialised:
            self.population_f = f.copy()
            self._initialised = True
        else:
            better = f <= self.population_f
            self.population_u[better] = self._trial_u[better]
            self.population_f[better] = f[better]
        self.generation += 1

    def _stop(self) -> dict[str, Any]:
        f = self.population_f
        if not self._initialised or not np.all(np.isfinite(f)):
            return {}
        if np.std(f) <= self.atol + self.tol * abs(np.mean(f)):
            return {"de_converged": float(np.std(f))}
        return {}

    def info(self) -> dict[str, Any]:
        return {"generations": self.generation, "population_size": self.population_size}
