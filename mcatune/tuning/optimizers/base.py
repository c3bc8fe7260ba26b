"""The ask/tell interface every optimizer follows, the budget, and the driver loop.

An optimizer proposes a batch of parameter vectors (``ask``), is told their fitness
(``tell``, lower is better: the indicators are >= 1 with 1 perfect) and says when it
has nothing more to do (``stop``). ``minimize`` runs that loop against a batch
objective, so an executor can evaluate each batch in parallel, and ends it when the
budget (evaluations and/or wall time) or the optimizer says so. Optimizers never print;
progress goes to a callback.

A multi-objective optimizer (``n_objectives > 1``, a ``MultiObjectiveOptimizer``) is
told a (k, m) objective matrix and optionally a (k,) constraint violation instead
(``BatchValues``); ``minimize`` passes whichever the optimizer takes, so the scalar
optimizers see exactly what they always saw.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mcatune.errors import ConfigError


@dataclass(frozen=True)
class Budget:
    """Termination by number of evaluations and/or wall time (s); None means no limit.

    The time limit is checked between batches: a batch already being evaluated
    finishes. The evaluation limit is exact: a last batch is cut short to fit.
    """

    max_evaluations: int | None = None
    max_time_s: float | None = None

    def __post_init__(self) -> None:
        if self.max_evaluations is not None and self.max_evaluations < 0:
            raise ConfigError(f"max_evaluations must be >= 0, got {self.max_evaluations}")
        if self.max_time_s is not None and not self.max_time_s >= 0:
            raise ConfigError(f"max_time_s must be >= 0, got {self.max_time_s}")

    @property
    def bounded(self) -> bool:
        """True when at least one limit is set."""
        return self.max_evaluations is not None or self.max_time_s is not None

    def remaining(self, n_evaluations: int) -> int | None:
        """Evaluations left, or None when unlimited."""
        if self.max_evaluations is None:
            return None
        return max(self.max_evaluations - n_evaluations, 0)

    def exhausted(self, n_evaluations: int, elapsed_s: float) -> dict[str, Any]:
        """The limits reached, by name (empty: keep going)."""
        out: dict[str, Any] = {}
        if self.max_evaluations is not None and n_evaluations >= self.max_evaluations:
            out["max_evaluations"] = self.max_evaluations
        if self.max_time_s is not None and elapsed_s >= self.max_time_s:
            out["max_time_s"] = self.max_time_s
        return out


@dataclass
class OptimizeResult:
    """Best vector and fitness found, evaluations told, why it stopped, best-so-far history.

    ``history`` holds (n_evaluations, best fitness) each time the best improved.
    ``info`` holds optimizer-specific facts (e.g. how much of a grid was visited).
    """

    x: np.ndarray | None
    f: float
    n_evaluations: int
    stop_reasons: dict[str, Any] = field(default_factory=dict)
    elapsed_s: float = 0.0
    history: list[tuple[int, float]] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class MultiObjectiveResult(OptimizeResult):
    """A multi-objective run: every evaluation told, and the non-dominated ones.

    ``x``/``f`` are the best by (violation, first objective, the others), the
    ``"best_feasible"`` rule of ``mcatune.tuning.pareto``. ``evaluations_x`` (n, dim),
    ``evaluations_F`` (n, m) and ``evaluations_violation`` (n,; 0 feasible, inf for a
    failed evaluation) hold all evaluations in the order told; ``front`` indexes the
    non-dominated ones under constrained domination (``pareto.non_dominated``).
    """

    evaluations_x: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))
    evaluations_F: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))
    evaluations_violation: np.ndarray = field(default_factory=lambda: np.empty(0))
    front: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=int))

    @property
    def front_x(self) -> np.ndarray:
        """Parameter vectors of the non-dominated set."""
        return self.evaluations_x[self.front]

    @property
    def front_F(self) -> np.ndarray:
        """Objective vectors of the non-dominated set."""
        return self.evaluations_F[self.front]


@dataclass(frozen=True)
class BatchValues:
    """A multi-objective batch's values: objectives (k, m), optional violation (k,).

    A violation of 0 is feasible, > 0 infeasible by that much (e.g. seconds at a
    workspace limit); NaN or inf in a row (objective or violation) marks a failed
    evaluation. ``violation=None`` means every row is feasible.
    """

    F: ArrayLike
    violation: ArrayLike | None = None


@dataclass(frozen=True)
class Progress:
    """What a callback sees after each batch.

    For a multi-objective optimizer ``batch_f`` is the (k, m) objective matrix,
    ``batch_violation`` the (k,) violation, and ``best_f`` the first objective of the
    best by (violation, first objective).
    """

    n_evaluations: int
    n_batches: int
    best_f: float
    best_x: np.ndarray | None
    elapsed_s: float
    batch_x: np.ndarray
    batch_f: np.ndarray
    batch_violation: np.ndarray | None = None

    @property
    def evaluations_per_s(self) -> float:
        """Mean evaluation rate since the start."""
        return self.n_evaluations / self.elapsed_s if self.elapsed_s > 0 else math.nan


class Optimizer(ABC):
    """Base class: bounds, seed, best-so-far bookkeeping, the ask/tell protocol.

    Subclasses implement ``_ask(max_k)`` (return a (k, dim) array; honour ``max_k`` if
    they can), ``_tell(X, f)`` (called with the complete batch last asked) and
    optionally ``_stop()`` and ``info()``. When a budget cuts a batch short, ``tell``
    records the partial batch in the best-so-far but does not call ``_tell`` unless
    the subclass sets ``accepts_partial_batches``; the optimizer is then finished.
    """

    name: str = "optimizer"
    n_objectives: int = 1
    """Objectives per evaluation: 1 here (told a (k,) fitness); see MultiObjectiveOptimizer."""
    accepts_partial_batches: bool = False
    finite: bool = False
    """True when the optimizer ends by itself (a grid); others need a bounded budget."""

    def __init__(self, lower: ArrayLike, upper: ArrayLike, *, seed: int = 0) -> None:
        self.lower = np.asarray(lower, dtype=float).reshape(-1)
        self.upper = np.asarray(upper, dtype=float).reshape(-1)
        if self.lower.size == 0 and self.upper.size == 0:
            raise ConfigError("no free parameter to tune: [search] free: name at least one "
                              "parameter")
        if self.lower.shape != self.upper.shape or self.lower.size == 0:
            raise ConfigError(
                f"bounds must be two non-empty vectors of equal length, got "
                f"{self.lower.shape} and {self.upper.shape}"
            )
        if not np.all(np.isfinite(self.lower) & np.isfinite(self.upper)):
            raise ConfigError("bounds must be finite")
        bad = np.flatnonzero(~(self.lower < self.upper))
        if bad.size:
            i = int(bad[0])
            raise ConfigError(
                f"coordinate {i}: lower bound {self.lower[i]} must be below {self.upper[i]}"
            )
        self.dim = self.lower.size
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self.n_evaluations = 0
        self.n_batches = 0
        self.best_x: np.ndarray | None = None
        self.best_f = math.inf
        self.history: list[tuple[int, float]] = []
        self._asked: np.ndarray | None = None
        self._broken = False

    # --- protocol -------------------------------------------------------------------
    def ask(self, max_k: int | None = None) -> np.ndarray:
        """The next batch of vectors to evaluate, shape (k, dim), inside the bounds."""
        if self._asked is not None:
            raise RuntimeError(f"{self.name}: ask() called twice without tell()")
        X = np.atleast_2d(np.asarray(self._ask(max_k), dtype=float))
        if X.shape[1:] != (self.dim,):
            raise RuntimeError(f"{self.name}: _ask returned shape {X.shape}")
        self._asked = X
        return X.copy()

    def tell(self, X: ArrayLike, f: ArrayLike) -> None:
        """Report the fitness of the batch last asked (or of its first rows)."""
        f = np.asarray(f, dtype=float).reshape(-1)
        X = self._check_told(X, len(f), f"f {f.shape}")
        for xi, fi in zip(X, f, strict=True):
            self.n_evaluations += 1
            if fi < self.best_f:
                self.best_f = float(fi)
                self.best_x = xi.copy()
                self.history.append((self.n_evaluations, self.best_f))
        if self._end_batch(len(f)):
            self._tell(X, f)

    def _check_told(self, X: ArrayLike, k: int, what: str) -> np.ndarray:
        """X as a (k, dim) array after checking it is the batch last asked (or its head)."""
        if self._asked is None:
            raise RuntimeError(f"{self.name}: tell() without ask()")
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape != (k, self.dim) or k > len(self._asked):
            raise ValueError(f"{self.name}: tell got X {X.shape} and {what}")
        if not np.array_equal(X, self._asked[:k]):
            raise ValueError(f"{self.name}: tell() got vectors other than those asked")
        return X

    def _end_batch(self, k: int) -> bool:
        """Close the batch of k told rows; True when ``_tell`` should see it."""
        complete = k == len(self._asked)
        self._asked = None
        self.n_batches += 1
        if complete or self.accepts_partial_batches:
            return True
        self._broken = True
        return False

    def stop(self) -> dict[str, Any]:
        """Why the optimizer has finished by itself, by criterion (empty: not finished)."""
        if self._broken:
            return {"incomplete_batch": True}
        return self._stop()

    @property
    def result(self) -> OptimizeResult:
        """Best so far (stop reasons and elapsed time are filled in by ``minimize``)."""
        return OptimizeResult(
            x=None if self.best_x is None else self.best_x.copy(),
            f=self.best_f,
            n_evaluations=self.n_evaluations,
            history=list(self.history),
            info=self.info(),
        )

    def info(self) -> dict[str, Any]:
        """Optimizer-specific facts for the result (override)."""
        return {}

    warm_startable: bool = False
    """True when :meth:`warm_start` is implemented (a run's ``--warm-start``)."""

    def warm_start(self, X: ArrayLike) -> None:
        """Start from the sets ``X`` (k, dim; best first, inside the bounds) of an earlier
        run, before the first ``ask``: each optimizer takes what suits it (e.g. the GA its
        initial population, CMA-ES its mean). Deterministic: the same ``X`` and seed give
        the same search. Optimizers without one raise ConfigError."""
        raise ConfigError(f"the {self.name} optimizer does not take a warm start "
                          "(ga, cmaes, de, tpe and montecarlo do)")

    def _warm_sets(self, X: ArrayLike) -> np.ndarray:
        """``X`` checked for :meth:`warm_start`: (k >= 1, dim), clipped to the bounds."""
        if self.n_evaluations or self._asked is not None:
            raise RuntimeError(f"{self.name}: warm_start() after the first ask()")
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.ndim != 2 or X.shape[1] != self.dim or len(X) == 0:
            raise ConfigError(f"a warm start needs (k >= 1, {self.dim}) sets, got {X.shape}")
        if not np.all(np.isfinite(X)):
            raise ConfigError("a warm start's sets must be finite")
        return np.clip(X, self.lower, self.upper)

    # --- for subclasses -------------------------------------------------------------
    @abstractmethod
    def _ask(self, max_k: int | None) -> np.ndarray: ...

    @abstractmethod
    def _tell(self, X: np.ndarray, f: np.ndarray) -> None: ...

    def _stop(self) -> dict[str, Any]:
        return {}

    def _uniform(self, k: int) -> np.ndarray:
        """k vectors drawn uniformly within the bounds."""
        return self.lower + self.rng.random((k, self.dim)) * (self.upper - self.lower)


class MultiObjectiveOptimizer(Optimizer):
    """Base for optimizers told a (k, m) objective matrix and a (k,) constraint violation.

    Subclasses implement ``_ask(max_k)`` and ``_tell(X, F, violation)``. ``F`` reaches
    ``_tell`` as told; ``violation`` has 0 for feasible rows and ``inf`` for failed ones
    (any non-finite objective, or a NaN/inf violation), so a failed evaluation is the
    worst of all infeasible ones and never best. Every evaluation is kept, for the
    non-dominated set in the result. The best so far (``best_x``, ``best_f``,
    ``best_violation``, ``history``) is by (violation, first objective, the other
    objectives), the first told on a tie: the ``"best_feasible"`` rule of
    ``mcatune.tuning.pareto``.
    """

    def __init__(
        self, lower: ArrayLike, upper: ArrayLike, *, seed: int = 0, n_objectives: int = 2
    ) -> None:
        super().__init__(lower, upper, seed=seed)
        if isinstance(n_objectives, bool) or int(n_objectives) != n_objectives:
            raise ConfigError(f"n_objectives must be an integer, got {n_objectives!r}")
        if n_objectives < 2:
            raise ConfigError(
                f"n_objectives must be >= 2 for {self.name}, got {n_objectives}; "
                "use a single-objective optimizer for one"
            )
        self.n_objectives = int(n_objectives)
        self.best_violation = math.inf
        self._best_F = [math.inf] * self.n_objectives
        self._evaluated_x: list[np.ndarray] = []
        self._evaluated_F: list[np.ndarray] = []
        self._evaluated_v: list[np.ndarray] = []

    def tell(  # type: ignore[override]
        self, X: ArrayLike, F: ArrayLike, violation: ArrayLike | None = None
    ) -> None:
        """Report the objectives (k, m) and violations (k,) of the batch last asked."""
        from mcatune.tuning.pareto import violation_of  # lazy: +0.5 s (pandas, via pareto)

        F = np.asarray(F, dtype=float)
        k = len(F) if F.ndim else 0
        X = self._check_told(X, k, f"F {F.shape}")
        if F.shape != (k, self.n_objectives):
            raise ValueError(
                f"{self.name}: tell needs a ({k}, {self.n_objectives}) objective matrix, "
                f"got {F.shape}"
            )
        v = violation_of(F, violation)
        for xi, fi, vi in zip(X, F, v, strict=True):
            self.n_evaluations += 1
            if np.isfinite(vi) and (vi, *fi) < (self.best_violation, *self._best_F):
                self.best_violation = float(vi)
                self._best_F = [float(v) for v in fi]
                self.best_f = float(fi[0])
                self.best_x = xi.copy()
                self.history.append((self.n_evaluations, self.best_f))
        self._evaluated_x.append(X.copy())
        self._evaluated_F.append(F.copy())
        self._evaluated_v.append(v)
        if self._end_batch(k):
            self._tell(X, F, v)

    @abstractmethod
    def _tell(  # type: ignore[override]
        self, X: np.ndarray, F: np.ndarray, violation: np.ndarray
    ) -> None: ...

    @property
    def evaluations(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All told evaluations: X (n, dim), F (n, m), violation (n,; inf = failed)."""
        if not self._evaluated_x:
            return np.empty((0, self.dim)), np.empty((0, self.n_objectives)), np.empty(0)
        return (
            np.vstack(self._evaluated_x),
            np.vstack(self._evaluated_F),
            np.concatenate(self._evaluated_v),
        )

    @property
    def result(self) -> MultiObjectiveResult:
        """Best so far and the non-dominated set of every evaluation told."""
        from mcatune.tuning.pareto import non_dominated  # lazy: +0.5 s (pandas, via pareto)

        X, F, v = self.evaluations
        return MultiObjectiveResult(
            x=None if self.best_x is None else self.best_x.copy(),
            f=self.best_f,
            n_evaluations=self.n_evaluations,
            history=list(self.history),
            info=self.info(),
            evaluations_x=X,
            evaluations_F=F,
            evaluations_violation=v,
            front=non_dominated(F, v),
        )


ObjectiveBatch = Callable[[np.ndarray], Sequence[float] | np.ndarray | BatchValues]
Callback = Callable[[Progress], Any]


def _multi_values(values: Any, k: int, m: int) -> tuple[np.ndarray, np.ndarray | None]:
    """(F (k, m), violation (k,) or None) from what a multi-objective batch returned."""
    if isinstance(values, BatchValues):
        F, v = np.asarray(values.F, dtype=float), values.violation
    else:
        F, v = np.asarray(values, dtype=float), None
    if F.shape != (k, m):
        raise ValueError(
            f"objective_batch returned objectives of shape {F.shape} for {k} vectors "
            f"and {m} objectives"
        )
    if v is not None:
        v = np.asarray(v, dtype=float).reshape(-1)
        if v.shape != (k,):
            raise ValueError(f"objective_batch returned {v.size} violations for {k} vectors")
    return F, v


def minimize(
    objective_batch: ObjectiveBatch,
    optimizer: Optimizer,
    budget: Budget,
    callback: Callback | None = None,
    *,
    time_spent_s: float = 0.0,
) -> OptimizeResult:
    """Run ask/evaluate/tell until the budget or the optimizer stops; return the best.

    ``objective_batch(X)`` takes a (k, dim) array and returns k fitness values (lower is
    better; non-finite values count as failures and are never best). For a
    ``MultiObjectiveOptimizer`` it returns a (k, m) objective matrix or a
    ``BatchValues`` (matrix and violation), and the result is a
    ``MultiObjectiveResult``. ``callback``
    gets a ``Progress`` after each batch; a truthy return value stops the run.
    ``time_spent_s`` counts time already spent on this run before (a resumed run).
    """
    if not budget.bounded and not optimizer.finite:
        raise ConfigError(
            f"the {optimizer.name} optimizer needs a budget: set max_evaluations or max_time_s"
        )
    start = time.perf_counter()

    def elapsed() -> float:
        return time_spent_s + time.perf_counter() - start

    reasons: dict[str, Any] = {}
    while True:
        reasons = budget.exhausted(optimizer.n_evaluations, elapsed())
        own = optimizer.stop()
        if reasons:  # a batch cut short by the budget is not the optimizer's own reason
            own.pop("incomplete_batch", None)
        reasons.update(own)
        if reasons:
            break
        remaining = budget.remaining(optimizer.n_evaluations)
        X = optimizer.ask(remaining)
        if remaining is not None and len(X) > remaining:
            X = X[:remaining]
        violation: np.ndarray | None = None
        if isinstance(optimizer, MultiObjectiveOptimizer):
            f, violation = _multi_values(objective_batch(X), len(X), optimizer.n_objectives)
            optimizer.tell(X, f, violation)
        else:
            f = np.asarray(objective_batch(X), dtype=float).reshape(-1)
            if f.shape != (len(X),):
                raise ValueError(
                    f"objective_batch returned {f.shape[0]} values for {len(X)} vectors"
                )
            f = np.where(np.isnan(f), math.inf, f)
            optimizer.tell(X, f)
        if callback is not None:
            progress = Progress(
                n_evaluations=optimizer.n_evaluations,
                n_batches=optimizer.n_batches,
                best_f=optimizer.best_f,
                best_x=None if optimizer.best_x is None else optimizer.best_x.copy(),
                elapsed_s=elapsed(),
                batch_x=X,
                batch_f=f,
                batch_violation=violation,
            )
            if callback(progress):
                reasons = {"callback": True}
                break
    result = optimizer.result
    result.stop_reasons = reasons
    result.elapsed_s = elapsed()
    return result
