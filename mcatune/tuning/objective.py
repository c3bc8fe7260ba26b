"""The batch objective: an optimizer's batch of vectors -> records first, the rest through
an executor, each result recorded as it arrives.

This is where execution meets storage: the record
(:class:`~mcatune.tuning.records.SearchRecord`) only writes and reads rows of plain
numbers; what a worker's result looks like (a number, a mapping, an
:class:`~mcatune.evaluation.evaluate.EvaluationResult`) is read here (:func:`fitness_of`,
:func:`columns_of`), and the executor is bound here (:func:`batch_objective`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from mcatune.fmu.processes import TaskResult, TaskSpec
from mcatune.tuning.executors import Executor
from mcatune.tuning.optimizers.base import BatchValues
from mcatune.tuning.pareto import check_known, objective_names, objective_values
from mcatune.tuning.record_file import CONSTRAINT_VIOLATION, FIDELITY, Evaluation, flatten
from mcatune.tuning.records import SearchRecord


def fitness_of(result: TaskResult) -> float:
    """Fitness of a task's value: a number, a mapping's or an object's ``fitness``.

    A failed task (``error`` set) and a NaN count as ``inf``.
    """
    if result.error is not None:
        return math.inf
    v = result.value
    if isinstance(v, Mapping):
        v = v["fitness"]
    elif hasattr(v, "fitness"):
        v = v.fitness
    f = float(v)
    return math.inf if math.isnan(f) else f


def indicators_of(result: TaskResult) -> dict[str, float]:
    """Indicator columns of a task's value: its ``indicators`` (key or attribute), flat.

    A mapping is flattened ("a.b" keys); a DataFrame (rows DoF, columns metric, as
    ``mcatune.evaluation.evaluate`` returns) gives one "<dof>.<metric>" column per cell.
    """
    v = result.value
    ind = v.get("indicators") if isinstance(v, Mapping) else getattr(v, "indicators", None)
    if hasattr(ind, "to_dict") and hasattr(ind, "columns"):
        ind = ind.to_dict(orient="index")
    return flatten(ind) if isinstance(ind, Mapping) else {}


def columns_of(result: TaskResult) -> dict[str, float]:
    """The recorded columns of a task's value: ``fidelity`` and the workspace figures
    (``workspace_use.to_record()``) where the value has them, then :func:`indicators_of`,
    then, for a multi-trace evaluation, its ``per_trace`` figures as ``<label>.<figure>``
    (:attr:`mcatune.evaluation.evaluate.MultiTraceResult.per_trace`)."""
    v = result.value

    def get(name: str) -> Any:
        return v.get(name) if isinstance(v, Mapping) else getattr(v, name, None)

    out: dict[str, float] = {}
    fidelity = get(FIDELITY)
    if fidelity is not None:
        out[FIDELITY] = float(fidelity)
    use = get("workspace_use")
    if use is not None:
        out.update(use.to_record())
    for name in ("false_cue_use", "missing_cue_use"):
        cues = get(name)
        if cues is not None:
            out.update(cues.to_record())
    envelope = get("envelope")
    if envelope is not None:
        out.update(envelope.to_record())
    violation = get("constraint_violation")
    if violation is not None:
        out[CONSTRAINT_VIOLATION] = float(violation)
    out.update(indicators_of(result))
    per_trace = get("per_trace")
    if isinstance(per_trace, Mapping):
        for label, figures in per_trace.items():
            out.update({f"{label}.{k}": float(x) for k, x in flatten(figures).items()})
    return out


def batch_objective(
    record: SearchRecord,
    executor: Executor,
    spec: TaskSpec,
    *,
    objectives: Sequence[str] | None = None,
    violation: str | None = None,
    fitness: Callable[[TaskResult], float] = fitness_of,
    columns: Callable[[TaskResult], Mapping[str, Any]] = columns_of,
) -> Callable[[np.ndarray], np.ndarray | BatchValues]:
    """A batch objective for ``minimize``: the record's rows first, the rest through
    ``executor``.

    Each result is recorded as it arrives; vectors already recorded (this session or an
    earlier one) or repeated within the batch are not evaluated again. Without
    ``objectives`` it returns the fitness per vector; with them (record column names,
    :data:`~mcatune.tuning.pareto.OBJECTIVE_COLUMNS`) a :class:`BatchValues` of those columns
    and of the ``violation`` column (None: every row feasible), NaN for a failed
    evaluation, for a multi-objective optimizer. A column that is unknown (NaN) for every
    successful evaluation of a batch is a RunError: the platform does not report it.
    """
    names = objective_names(objectives)

    def objective(X: np.ndarray) -> np.ndarray | BatchValues:
        batch = record.begin_batch()
        X = np.atleast_2d(np.asarray(X, dtype=float))
        rows: list[Evaluation | None] = [None] * len(X)
        todo: list[int] = []
        first: dict[tuple[float, ...], int] = {}
        repeats: list[tuple[int, int]] = []
        for i, x in enumerate(X):
            key = tuple(float(v) for v in x)
            hit = record.cached_evaluation(key)
            if hit is not None:
                rows[i] = hit
            elif key in first:
                repeats.append((i, first[key]))
            else:
                first[key] = i
                todo.append(i)

        def on_result(j: int, r: TaskResult) -> None:
            i = todo[j]
            rows[i] = record.append(
                X[i], fitness(r), indicators=columns(r) if r.error is None else None,
                wall_time_s=r.wall_time_s, worker=r.worker, error=r.error,
                failure=getattr(r, "failure", None))

        if todo:
            executor.map(spec, X[todo], on_result)
        for i, j in repeats:
            rows[i] = rows[j]
        record.count_evaluations(len(X))
        if names is None:
            return np.array([math.nan if e is None else e.fitness for e in rows])
        F, v = objective_values(rows, names, violation)
        check_known(rows, F, names, batch)
        return BatchValues(F, v)

    return objective
