"""The re-runs of the washout defaults and the tuned set at the end of a run: once, for both
the run's summary and its verdict.

A run ends by re-running its defaults and its tuned set on every tuning and validation
trace (the summary's ``per_trace`` figures); its verdict and report need the same two
evaluations again with their signals, the hand-scaled baseline (whose first evaluation, at
scale 1, *is* the defaults) and, with ``[envelope]``, the tuned set's certificate
confirmed by simulation. They used to be computed twice, in two worker processes, the
second loading the FMUs anew. Now :func:`re_evaluate` sends one task per set to the run's
own executor, and the baseline's bisection as a third (so that the summary's defaults
figures are one evaluation of their own, whatever the baseline does), on the
evaluator its workers have loaded already (the evaluation setup's loaded object is shared:
:func:`~mcatune.fmu.processes.loaded_object`): a pool of two runs them side by side. The
run keeps what they return (:class:`ReEvaluated`, the full results, signals included) and
hands it to the verdict (:func:`mcatune.runs.results.collect`), which uses it only for the
same setup and the same two parameter sets (:meth:`ReEvaluated.matches`); else it
re-evaluates in a worker of its own, as a report of a run read back from its folder does.
A run executed with ``verdict=False`` re-runs only the two sets (the summary's figures):
the baseline and the confirmation are the verdict's, found when it is computed later
(:meth:`mcatune.runs.run.Run.verdict`), from the same evaluations.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.fmu.processes import TaskResult, loaded_object

DEFAULTS, TUNED, BASELINE = 0.0, 1.0, 2.0
"""The tasks of a :class:`ReEvaluation` (its ``x``): the defaults, the tuned set (with its
envelope certificate confirmed) and the hand-scaled baseline."""


def _items(params: Mapping[str, float]) -> tuple[tuple[str, float], ...]:
    return tuple(sorted((str(k), float(v)) for k, v in params.items()))


@dataclass(frozen=True)
class ReEvaluation:
    """The worker task of the final re-runs: ``x = [DEFAULTS]`` evaluates the defaults,
    ``x = [TUNED]`` the tuned set (and confirms its envelope certificate when
    ``baseline``), each on every trace of ``setup``, returning the full result, signals
    included; ``x = [BASELINE]`` finds the hand-scaled baseline."""

    setup: EvaluationSetup
    defaults: tuple[tuple[str, float], ...]
    tuned: tuple[tuple[str, float], ...]
    baseline: bool = False
    """Whether to find the hand-scaled baseline and confirm the certificate (the tuning
    traces)."""

    @classmethod
    def of(cls, setup: EvaluationSetup, defaults: Mapping[str, float],
           tuned: Mapping[str, float], baseline: bool) -> ReEvaluation:
        return cls(setup, _items(defaults), _items(tuned), bool(baseline))

    def load(self) -> Callable[[np.ndarray], dict[str, Any]]:
        # the evaluator the run's tasks use (VectorSpec shares it): no second FMU load
        loaded_object(self.setup)
        return _ReEvaluator(self)


class _ReEvaluator:
    """What :meth:`ReEvaluation.load` returns (the evaluator is the worker cache's, looked
    up per call)."""

    light = True  # holds nothing of its own (MAX_LOADED_SPECS does not count it)

    def __init__(self, spec: ReEvaluation) -> None:
        self.spec = spec

    def __call__(self, x: np.ndarray) -> dict[str, Any]:
        spec = self.spec
        ev: Evaluator = loaded_object(spec.setup)
        one = len(spec.setup.traces) == 1
        evaluate = ev.evaluate if one else ev.evaluate_traces
        out: dict[str, Any] = {"limits": ev.workspace_limits,
                               "traces": {label: ev.traces[label] for label in ev.labels}}
        if float(x[0]) == BASELINE:
            return {"baseline": ev.hand_baseline(dict(spec.defaults))}
        if float(x[0]) == TUNED:
            tuned = dict(spec.tuned)
            out["result"] = evaluate(tuned)
            out["confirmed"] = ev.confirm_certificate(tuned) if spec.baseline else None
            return out
        out["result"] = evaluate(dict(spec.defaults))
        return out


@dataclass
class ReEvaluated:
    """The tasks' results of one :class:`ReEvaluation` (TaskResults: a failed one has its
    ``error``; ``baseline`` None when the spec finds none)."""

    spec: ReEvaluation
    defaults: TaskResult
    tuned: TaskResult
    baseline: TaskResult | None = None

    @property
    def results(self) -> tuple[TaskResult, ...]:
        """Every task's result."""
        return (self.defaults, self.tuned) + ((self.baseline,) if self.baseline else ())

    def matches(self, setup: EvaluationSetup, defaults: Mapping[str, float],
                tuned: Mapping[str, float], baseline: bool | None = None) -> bool:
        """Whether these are the re-runs of ``setup`` with these two sets, every task
        succeeded, and (``baseline`` given) with the hand-scaled baseline and the envelope
        confirmation or without them: re-runs made without (a run executed with
        ``verdict=False``) do not stand in for a verdict's that needs them."""
        return (all(r.error is None for r in self.results)
                and self.spec.setup == setup and self.spec.defaults == _items(defaults)
                and self.spec.tuned == _items(tuned)
                and (baseline is None or self.spec.baseline == bool(baseline)))


def re_evaluate(executor: Any, setup: EvaluationSetup, defaults: Mapping[str, float],
                tuned: Mapping[str, float], baseline: bool) -> ReEvaluated:
    """The defaults and the tuned set on every trace of ``setup`` through ``executor``, and
    the hand-scaled baseline when ``baseline`` (one task each: side by side on a pool)."""
    spec = ReEvaluation.of(setup, defaults, tuned, baseline)
    tasks = [[DEFAULTS], [TUNED]] + ([[BASELINE]] if spec.baseline else [])
    first, second, *third = executor.map(spec, np.array(tasks))
    return ReEvaluated(spec, first, second, third[0] if third else None)
