"""Multi-fidelity screening (issue 17), opt-in: a cheap evaluation of every candidate first,
the full evaluation only of those that may be a new best.

The cheap fidelity replays every ``decimation``-th sample of the trace (no filter: the
indicators then compare the same samples of the vehicle motion as the full evaluation
does, only fewer of them) with RK4 sub-steps of ``washout_solver_step_s`` and
``platform_solver_step_s`` (defaults: every 4th sample, 25 Hz on a 100 Hz trace, the
washout at 10 ms and the platform at 20 ms). Measured on the GT-car lap with the 3-DoF rig,
18 free genes (``benchmarks/multi_fidelity.py``, docs/optimizers.md "Multi-fidelity"): 0.53
of the full evaluation's CPU time, the fidelity within a median 5e-4 (relative) of the full
one near the best known set, Spearman rank correlation of the fitness 0.9994 there and 0.98
further out, no failure on 400 sets (a 20 ms washout sub-step blows up on 6.5 % of
uniformly random sets, and the optimizers went there often). The GA with this screening
reached the quality of the plain GA's 1,111 evaluations after a median 442
full-evaluation equivalents (5 of 5 seeds) instead of 1,091 (3 of 5).

What the optimizer is told per candidate (:class:`ScreeningObjective`): the full value
when the candidate was evaluated at full fidelity, else the cheap value. Which candidates
get the full evaluation (``policy``):

- ``improving`` (default): every candidate whose cheap value is at most the best full value
  so far times ``1 + margin``, and every candidate of the first batch (before any full value
  exists). Since a candidate told its cheap value has a cheap value above the best full
  value, the optimizer's best is always a full value.
- ``top_k``: the ``top_k`` best cheap values of each batch.

A candidate whose cheap evaluation fails is evaluated at full fidelity. Only full
evaluations reach the run's records, so the best set, its fitness and everything reported
are full-fidelity values; the final best never rests on a cheap value.

Entry point for the tuning loop: :func:`screening_objective` wraps the recording batch
objective of :func:`mcatune.tuning.objective.batch_objective`; the config table is read by
:meth:`ScreeningSpec.from_table`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from mcatune.errors import ConfigError
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.evaluation.workspace import WORKSPACE_CONSTRAINT_OFFSET
from mcatune.signals.traces import MIN_SAMPLES, Trace, trace_from_arrays
from mcatune.tuning.executors import VectorSpec
from mcatune.tuning.objective import fitness_of

POLICIES = ("improving", "top_k")
DEFAULT_DECIMATION = 4
DEFAULT_WASHOUT_SOLVER_STEP_S = 0.01
DEFAULT_PLATFORM_SOLVER_STEP_S = 0.02
DEFAULT_MARGIN = 1e-3
"""The ``improving`` policy's allowance for the cheap value's error (relative): twice the
median error of the default cheap fidelity near the best known set (5e-4 on the 18-gene
lap); our choice, the value the benchmark ran with."""
DEFAULT_TOP_K = 2
CHEAP_AGREEMENT_RELATIVE = 1e-3
"""What the cheap fidelity is held to (tests): its fidelity within this fraction of the
full evaluation's on a smooth trace; measured on the lap, median 2e-4 to 5e-4 (every 4th
sample) and 3e-5 to 9e-5 (every 2nd), largest near the best known set 2e-3 and 5e-4."""
MAX_DECIMATION = 1000
"""The largest decimation (beyond it a trace keeps a handful of samples)."""
MAX_STEP_S = 1.0
"""The longest cheap solver step (as ``[washout] solver_step_s``)."""
MAX_MARGIN = 1e6
"""The largest relative margin (beyond it every candidate passes the screen)."""
MAX_TOP_K = 1_000_000
"""The largest top_k."""
DESCRIPTIONS = {
    "decimation": f"an integer >= 1 (keep every n-th trace sample; at most {MAX_DECIMATION})",
    "washout_solver_step_s": f"a number of seconds > 0 (at most {MAX_STEP_S:g})",
    "platform_solver_step_s": f"a number of seconds > 0 (at most {MAX_STEP_S:g})",
    "policy": f"one of {', '.join(POLICIES)}",
    "margin": f"a number >= 0 (relative; at most {MAX_MARGIN:g})",
    "top_k": f"an integer >= 1 (at most {MAX_TOP_K})",
}
"""What each ``[screening]`` key expects (``docs/config.md``)."""
KEYS = ("decimation", "washout_solver_step_s", "platform_solver_step_s", "policy", "margin",
        "top_k")


@dataclass(frozen=True)
class ScreeningSpec:
    """The cheap fidelity and the policy of multi-fidelity screening (module docstring)."""

    decimation: int = DEFAULT_DECIMATION
    washout_solver_step_s: float = DEFAULT_WASHOUT_SOLVER_STEP_S
    platform_solver_step_s: float = DEFAULT_PLATFORM_SOLVER_STEP_S
    policy: str = "improving"
    margin: float = DEFAULT_MARGIN
    top_k: int = DEFAULT_TOP_K

    def __post_init__(self) -> None:
        where = "[screening]"
        d = self.decimation
        if isinstance(d, bool) or not isinstance(d, int) or not 1 <= d <= MAX_DECIMATION:
            raise ConfigError(f"{where} decimation must be an integer >= 1 (keep every n-th "
                              f"trace sample; at most {MAX_DECIMATION}), got {d!r}")
        for key in ("washout_solver_step_s", "platform_solver_step_s"):
            step = getattr(self, key)
            if isinstance(step, bool) or not isinstance(step, (int, float)) \
                    or not math.isfinite(step) or not 0 < step <= MAX_STEP_S:
                raise ConfigError(f"{where} {key} must be a positive number of seconds (at "
                                  f"most {MAX_STEP_S:g}), got {step!r}")
            object.__setattr__(self, key, float(step))
        if self.policy not in POLICIES:
            raise ConfigError(f"{where} policy must be one of {', '.join(POLICIES)}, got "
                              f"{self.policy!r}")
        m = self.margin
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not math.isfinite(m) \
                or not 0 <= m <= MAX_MARGIN:
            raise ConfigError(f"{where} margin must be a number >= 0 (relative, at most "
                              f"{MAX_MARGIN:g}), got {m!r}")
        k = self.top_k
        if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= MAX_TOP_K:
            raise ConfigError(f"{where} top_k must be an integer >= 1 (at most {MAX_TOP_K}), "
                              f"got {k!r}")
        object.__setattr__(self, "margin", float(m))

    @classmethod
    def from_table(cls, table: Mapping[str, Any], where: str = "[screening]"
                   ) -> ScreeningSpec:
        """The spec from a config table (missing keys: the defaults; an unknown key is a
        ConfigError naming it)."""
        unknown = sorted(set(table) - set(KEYS))
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)} (known: "
                              f"{', '.join(KEYS)})")
        return cls(**dict(table))


def decimated_trace(trace: Trace, decimation: int) -> Trace:
    """Every ``decimation``-th sample of ``trace`` from the first (no filter), with a note;
    the trace itself for 1. Fewer than :data:`MIN_SAMPLES` samples left is a ConfigError."""
    if decimation == 1:
        return trace
    t, m = trace.time_s[::decimation], trace.motion[::decimation]
    if len(t) < MIN_SAMPLES:
        raise ConfigError(f"[screening] decimation {decimation} leaves {len(t)} sample(s) of "
                          f"trace '{trace.name}' ({trace.n_samples}); at least {MIN_SAMPLES} "
                          "are needed")
    return trace_from_arrays(t, m, trace.name, (*trace.notes,
                                                f"every {decimation}th sample (screening)"))


@dataclass(frozen=True)
class CheapSetup:
    """The cheap fidelity of a single-trace :class:`EvaluationSetup`: picklable and
    hashable like the setup, so a worker builds its evaluator from it (:meth:`load`)."""

    setup: EvaluationSetup
    decimation: int = DEFAULT_DECIMATION
    washout_solver_step_s: float = DEFAULT_WASHOUT_SOLVER_STEP_S
    platform_solver_step_s: float = DEFAULT_PLATFORM_SOLVER_STEP_S

    def __post_init__(self) -> None:
        if len(self.setup.traces) != 1:
            raise ConfigError(f"[screening] works on one trace; this run has "
                              f"{len(self.setup.traces)} ({', '.join(self.setup.labels)})")

    def load(self) -> Evaluator:
        """An evaluator on the decimated trace with the coarser sub-steps."""
        trace = decimated_trace(self.setup.traces[0].load(quiet=True), self.decimation)
        setup = replace(self.setup, washout_solver_step_s=self.washout_solver_step_s,
                        platform_solver_step_s=self.platform_solver_step_s)
        return Evaluator(setup, trace=trace, quiet=True)


def select_full(cheap_f: np.ndarray, best_full_f: float, spec: ScreeningSpec) -> np.ndarray:
    """Indices of the batch to evaluate at full fidelity, from its cheap values (non-finite:
    the cheap evaluation failed, always chosen) and the best full value so far."""
    f = np.asarray(cheap_f, dtype=float).reshape(-1)
    failed = ~np.isfinite(f)
    if spec.policy == "top_k":
        ok = np.flatnonzero(~failed)
        chosen = ok[np.argsort(f[ok], kind="stable")[: spec.top_k]]
    elif math.isfinite(best_full_f):
        # an infeasible best is offset + violation: the margin applies to the violation,
        # not to the offset (else every infeasible candidate would pass the bar)
        base = WORKSPACE_CONSTRAINT_OFFSET if best_full_f >= WORKSPACE_CONSTRAINT_OFFSET else 0.0
        bar = best_full_f + spec.margin * abs(best_full_f - base)
        chosen = np.flatnonzero(~failed & (f <= bar))
    else:
        chosen = np.flatnonzero(~failed)
    return np.union1d(chosen, np.flatnonzero(failed)).astype(int)


BatchFn = Callable[[np.ndarray], Any]


class ScreeningObjective:
    """A batch objective for ``minimize`` that screens (module docstring).

    ``full(X)`` evaluates (and records) at full fidelity, ``cheap(X)`` at the cheap one;
    both return one fitness per row (non-finite: failed). Counts: ``n_cheap``, ``n_full``,
    ``n_fallback`` (full evaluations because the cheap one failed); ``best_f``/``best_x``:
    the best full value and its vector."""

    def __init__(self, full: BatchFn, cheap: BatchFn, spec: ScreeningSpec) -> None:
        self.full, self.cheap, self.spec = full, cheap, spec
        self.n_cheap = self.n_full = self.n_fallback = 0
        self.best_f = math.inf
        self.best_x: np.ndarray | None = None

    def __call__(self, X: np.ndarray) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        cheap = np.asarray(self.cheap(X), dtype=float).reshape(-1)
        if cheap.shape != (len(X),):
            raise ValueError(f"the cheap objective returned {cheap.size} values for "
                             f"{len(X)} vectors")
        self.n_cheap += len(X)
        idx = select_full(cheap, self.best_f, self.spec)
        told = cheap.copy()
        if idx.size:
            full = np.asarray(self.full(X[idx]), dtype=float).reshape(-1)
            self.n_full += idx.size
            self.n_fallback += int(np.sum(~np.isfinite(cheap[idx])))
            told[idx] = full
            finite = np.isfinite(full)
            if finite.any():
                j = int(np.argmin(np.where(finite, full, math.inf)))
                if full[j] < self.best_f:
                    self.best_f, self.best_x = float(full[j]), X[idx[j]].copy()
        return np.where(np.isnan(told), math.inf, told)

    def counts(self) -> dict[str, int]:
        """Evaluations by fidelity (for the run's summary)."""
        return {"cheap": self.n_cheap, "full": self.n_full, "fallback": self.n_fallback}


def executor_batch(executor: Any, spec: Any) -> BatchFn:
    """``X -> fitness per row`` through an executor's ``map`` (nothing recorded; a failed
    task is ``inf``): how the cheap fidelity runs in the tuning loop."""

    def batch(X: np.ndarray) -> np.ndarray:
        return np.array([fitness_of(r) for r in executor.map(spec, X)], dtype=float)

    return batch


def screening_objective(full_objective: BatchFn, executor: Any, vector_spec: Any,
                        screening: ScreeningSpec) -> ScreeningObjective:
    """The tuning loop's entry point: ``full_objective`` is the recording batch objective
    of the run (``batch_objective(rec, executor, spec)``), ``vector_spec`` its
    :class:`~mcatune.tuning.executors.VectorSpec`; the cheap evaluations go through the same
    executor with the cheap spec and are not recorded."""

    cheap_spec = VectorSpec(CheapSetup(vector_spec.inner, screening.decimation,
                                       screening.washout_solver_step_s,
                                       screening.platform_solver_step_s),
                            vector_spec.space, ("fitness",))
    return ScreeningObjective(full_objective, executor_batch(executor, cheap_spec), screening)
