"""Optuna's tree-structured Parzen estimator (TPE) behind the ask/tell interface, in batches.

Why Optuna's TPE: a well-kept library sampler (Optuna, Akiba et al. 2019, "Optuna: a
next-generation hyperparameter optimization framework") meant for budgets of tens to a few
hundred evaluations, where an evolution strategy has barely adapted. TPE (Bergstra et al.
2011, "Algorithms for hyper-parameter optimization") splits the trials told so far into a
good and a bad group by a quantile of the fitness, fits a Parzen density to each and
proposes the candidate (of ``n_ei_candidates`` drawn from the good density) with the best
density ratio; the first ``n_startup_trials`` are uniform random. ``multivariate=True``
(Falkner et al. 2018) models the parameters jointly rather than one by one.

Batches: each ``ask`` returns ``batch_size`` trials of one Optuna study, asked one after
the other; with ``constant_liar=True`` the trials asked and not yet told count as bad ones
(Optuna's constant liar), so a batch spreads out instead of repeating one point, and the
executor evaluates the batch in parallel. Coordinates are normalised to [0, 1] (one
``FloatDistribution(0, 1)`` per parameter). A failed evaluation (non-finite fitness) is told
as a value worse than any finite one told so far, so TPE learns to avoid its region
(a failed trial would be ignored). Reproducible: the sampler is seeded with the optimizer's
seed and the trials of a batch are asked in order, in one thread.

The sampler's cost grows with the number of trials told (each proposal evaluates the
Parzen densities at every past trial): see ``docs/optimizers.md`` for the figures.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mcatune.errors import ConfigError
from mcatune.tuning.optimizers.base import Optimizer


class OptunaTPE(Optimizer):
    """Optuna's TPESampler (multivariate, constant liar) asked and told in batches."""

    name = "tpe"
    accepts_partial_batches = True

    def __init__(
        self,
        lower: ArrayLike,
        upper: ArrayLike,
        *,
        seed: int = 0,
        batch_size: int = 8,
        n_startup_trials: int = 10,
        n_ei_candidates: int = 24,
        multivariate: bool = True,
        constant_liar: bool = True,
    ) -> None:
        super().__init__(lower, upper, seed=seed)
        for label, v, low in (("batch_size", batch_size, 1),
                              ("n_startup_trials", n_startup_trials, 0),
                              ("n_ei_candidates", n_ei_candidates, 1)):
            if isinstance(v, bool) or int(v) != v or v < low:
                raise ConfigError(f"{label} must be an integer >= {low}, got {v!r}")
        for label, flag in (("multivariate", multivariate), ("constant_liar", constant_liar)):
            if not isinstance(flag, bool):
                raise ConfigError(f"{label} must be true or false, got {flag!r}")
        import optuna
        from optuna.distributions import FloatDistribution

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.batch_size = int(batch_size)
        self.n_startup_trials = int(n_startup_trials)
        self.n_ei_candidates = int(n_ei_candidates)
        self.multivariate = multivariate
        self.constant_liar = constant_liar
        with warnings.catch_warnings():  # multivariate and constant_liar are "experimental"
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            sampler = optuna.samplers.TPESampler(
                seed=self.seed, n_startup_trials=self.n_startup_trials,
                n_ei_candidates=int(n_ei_candidates), multivariate=multivariate,
                constant_liar=constant_liar)
        self.study = optuna.create_study(direction="minimize", sampler=sampler)
        self._distributions = {f"u{i}": FloatDistribution(0.0, 1.0) for i in range(self.dim)}
        self._trials: list[Any] = []
        self._worst_told = -math.inf

    warm_startable = True

    def warm_start(self, X: ArrayLike) -> None:
        """The best sets ``X`` (up to one batch) are enqueued as Optuna's first trials:
        evaluated first, then part of the history TPE models."""
        X = self._warm_sets(X)[: self.batch_size]
        U = np.clip((X - self.lower) / (self.upper - self.lower), 0.0, 1.0)
        for u in U:
            self.study.enqueue_trial({f"u{i}": float(v) for i, v in enumerate(u)},
                                     skip_if_exists=False)

    def _ask(self, max_k: int | None) -> np.ndarray:
        k = self.batch_size if max_k is None else max(1, min(self.batch_size, max_k))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self._trials = [self.study.ask(self._distributions) for _ in range(k)]
        U = np.array([[t.params[f"u{i}"] for i in range(self.dim)] for t in self._trials])
        return self.lower + np.clip(U, 0.0, 1.0) * (self.upper - self.lower)

    def _tell(self, X: np.ndarray, f: np.ndarray) -> None:
        import optuna

        finite = f[np.isfinite(f)]
        if finite.size:
            self._worst_told = max(self._worst_told, float(finite.max()))
        worst = self._worst_told if math.isfinite(self._worst_told) else 1.0
        for trial, value in zip(self._trials, f, strict=False):
            v = float(value) if math.isfinite(value) else worst + abs(worst) + 1.0
            self.study.tell(trial, v)
        for trial in self._trials[len(f):]:  # cut short by the budget: never evaluated
            self.study.tell(trial, state=optuna.trial.TrialState.FAIL)
        self._trials = []

    def info(self) -> dict[str, Any]:
        return {"batch_size": self.batch_size, "trials": len(self.study.trials),
                "n_startup_trials": self.n_startup_trials}
