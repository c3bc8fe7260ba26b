"""Executors: evaluate a batch of parameter vectors, serially or in a local pool of isolated
worker processes, and the vector spec the tuner sends them.

An :class:`Executor` maps ``run_task(spec, x)`` over a batch (the task, the worker
processes, their time limits and crash reporting: :mod:`mcatune.fmu.processes`). No
evaluation runs in the coordinating process unless asked (``SerialExecutor(in_process=True)``,
for debugging): the serial executor is a pool of one. dask is :mod:`.dask_executor`; the
executor a run's config names is built by
:func:`mcatune.tuning.executor_config.executor_from_config`.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mcatune.errors import ConfigError
from mcatune.evaluation.indicators import IndicatorTable, stored_table
from mcatune.fmu.processes import (
    OnResult,
    TaskResult,
    TaskSpec,
    WorkerOptions,
    loaded_object,
    run_task,
)
from mcatune.tuning.space import SearchSpace


class Executor(ABC):
    """Evaluates a batch: ``map(spec, X)`` -> results in the order of ``X``.

    ``on_result(i, result)`` is called in the parent as each result arrives (in
    completion order), so results can be recorded as they happen. A crash, a timeout or
    a model error is a failed result, not an exception; if a task raises anything else
    (a bug), the remaining ones are abandoned and the exception propagates.
    """

    n_workers: int = 1

    @abstractmethod
    def map(
        self,
        spec: TaskSpec,
        X: Sequence[Sequence[float]] | np.ndarray,
        on_result: OnResult | None = None,
    ) -> list[TaskResult]: ...

    def close(self) -> None:  # noqa: B027 - most executors have nothing to release
        """Release workers (idempotent)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _PoolExecutor(Executor):
    """An executor over a :class:`~mcatune.fmu.processes.WorkerPool` of isolated workers."""

    def __init__(self, n_workers: int, options: WorkerOptions) -> None:
        self.n_workers = n_workers
        self.options = options
        self.timeout = options.timeout()
        self._pool = options.pool(n_workers)

    @property
    def workers_started(self) -> int:
        """Worker processes started so far (replacements and recycling included)."""
        return self._pool.workers_started

    @property
    def worker_pids(self) -> list[int]:
        """The pids of the live worker processes."""
        return self._pool.worker_pids

    def map(self, spec: TaskSpec, X: Any, on_result: OnResult | None = None) -> list[TaskResult]:
        rows = [np.asarray(x, dtype=float) for x in X]
        return self._pool.run(spec, rows, self.timeout, on_result)

    def close_later(self) -> None:
        """Ask the workers to stop without waiting for them
        (:meth:`~mcatune.fmu.processes.WorkerPool.stop_later`;
        :func:`~mcatune.fmu.processes.finish_stopping` waits)."""
        self._pool.stop_later()

    def close(self) -> None:
        self._pool.close()


class SerialExecutor(_PoolExecutor):
    """One task after another, in one isolated worker process (the default), or in this
    process with ``in_process=True`` (debugging: no isolation, no timeout). The other
    keywords are :class:`WorkerOptions`."""

    def __init__(self, in_process: bool = False, **options: Any) -> None:
        super().__init__(1, WorkerOptions(**options))
        self.in_process = bool(in_process)

    def map(self, spec: TaskSpec, X: Any, on_result: OnResult | None = None) -> list[TaskResult]:
        if not self.in_process:
            return super().map(spec, X, on_result)
        out = []
        for i, x in enumerate(X):
            r = run_task(spec, x)
            if on_result is not None:
                on_result(i, r)
            out.append(r)
        return out


class ProcessExecutor(_PoolExecutor):
    """A local pool of ``n_workers`` isolated worker processes (default: one per CPU);
    the keywords are :class:`WorkerOptions`."""

    def __init__(self, n_workers: int | None = None, **options: Any) -> None:
        n = (os.cpu_count() or 1) if n_workers is None else n_workers
        if not (isinstance(n, int) and n >= 1):
            raise ConfigError(f"n_workers must be an integer >= 1, got {n_workers!r}")
        super().__init__(n, WorkerOptions(**options))


@dataclass(frozen=True)
class VectorSpec:
    """Adapts a spec whose object takes a parameter dict to one that takes a vector ``x``.

    The loaded object calls ``inner(space.to_params(x))`` (free + fixed parameters by
    name) and, when ``keep`` names attributes, returns only those as a dict (e.g. the
    fitness and the indicator table, not the time signals: results travel back from
    the workers by pickle), a table (a pandas DataFrame) as plain nested dicts of
    floats, ``{row: {column: value}}`` (:func:`plain_table`): what the records read from
    it, for a fraction of the cost of pickling the frame and reading it back (the lap's
    indicator table: unpickling and reading the columns took the coordinator 0.70 ms per
    evaluation as a frame, 0.08 ms as dicts; docs/tuning-loop.md).

    The inner object is the worker cache's (:func:`~mcatune.fmu.processes.loaded_object`
    of ``inner``, looked up per call): other specs on the same inner spec (the run's final
    re-runs, :mod:`mcatune.runs.re_evaluation`) use the FMUs this one loaded.
    """

    inner: TaskSpec
    space: SearchSpace
    keep: tuple[str, ...] | None = ("fitness", "fidelity", "indicators", "workspace_use")

    def load(self) -> Callable[[np.ndarray], Any]:
        loaded_object(self.inner)  # loaded now: a load failure is the load's, not a task's
        return _VectorObject(self.inner, self.space, self.keep)


def plain_table(value: Any) -> Any:
    """A pandas DataFrame or an :class:`~mcatune.evaluation.indicators.IndicatorTable` as
    ``{row: {column: float}}`` (the same as ``to_dict(orient="index")``, value for value, in
    an eighth of the time); anything else, and a frame with cells that are not numbers, as
    it is (a frame)."""
    if isinstance(value, IndicatorTable):
        return value.to_dict()
    if not (hasattr(value, "to_numpy") and hasattr(value, "columns")
            and hasattr(value, "index")):
        return value
    try:
        rows = value.to_numpy(dtype=float).tolist()
    except (TypeError, ValueError):
        return value
    columns = list(value.columns)
    return {i: dict(zip(columns, row, strict=True))
            for i, row in zip(value.index, rows, strict=True)}


def kept(result: Any, keep: tuple[str, ...]) -> dict[str, Any]:
    """What a :class:`VectorSpec` with ``keep`` sends back of ``result`` (an evaluation
    result or a mapping): those attributes, tables as plain dicts (:func:`plain_table`)."""
    if isinstance(result, Mapping):
        found = {k: result[k] for k in keep if k in result}
    else:
        found = {}
        for k in keep:  # a table as held (numpy cells in a worker: no DataFrame, no pandas)
            try:
                found[k] = stored_table(result, k)
            except AttributeError:
                pass
    return {k: plain_table(v) for k, v in found.items()}


class _VectorObject:
    """What :meth:`VectorSpec.load` returns: callable with ``x``; the inner object is the
    worker cache's (it closes it when it drops it)."""

    light = True  # holds nothing of its own (MAX_LOADED_SPECS does not count it)

    def __init__(self, inner: TaskSpec, space: SearchSpace, keep: tuple[str, ...] | None
                 ) -> None:
        self.inner, self.space, self.keep = inner, space, keep

    def __call__(self, x: np.ndarray) -> Any:
        result = loaded_object(self.inner)(self.space.to_params(x))
        return result if self.keep is None else kept(result, self.keep)

