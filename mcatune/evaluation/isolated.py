"""One evaluation in an isolated worker, for ``mcatune simulate``; a crash or hang located.

``simulate`` is a single evaluation, but a vendor FMU is native code that can crash the
process (SIGSEGV) or hang in ``fmi2DoStep``, so it runs the way the tuner's evaluations
do: in a worker process of its own (:func:`~mcatune.fmu.processes.run_isolated`)
with a time limit, :func:`default_timeout_s` unless given. A failure becomes one line
naming the FMUs, the failure and the parameter set (:class:`SimulationFailed`).

Where it failed. An FMU error (``fmi2Error``) names the FMU and the time itself (the C
master loop reports the step). A crash or a hang inside the C loop leaves nothing
behind, so the same evaluation is run once more, in a fresh worker, with the master loop
in Python (``Evaluator(use_c_loop=False)``, the same algorithm; ~10x slower, 0.4 s for
90 s of trace with our FMUs) and each FMU call marked beforehand in a shared file
(:class:`~mcatune.fmu.probe.ProgressMarker`): after a crash the marker names the FMU,
the call and the time; a call that has not returned for :data:`STALL_S` is a hang there
(that worker is killed at once). A failure that does not repeat (an FMU that crashes only
after many runs in one process) is reported without a time.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mcatune.errors import ConfigError, FmuError, RunError
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.fmu.probe import ProgressMarker
from mcatune.fmu.processes import EvaluationTimeout, WorkerOptions, WorkerPool, run_isolated
from mcatune.signals.traces import load_trace

TIMEOUT_FLOOR_S = 60.0
REAL_TIME_SHARE = 0.5
"""Default limit: max(60 s, the trace's duration / 0.5). A platform or washout FMU that
runs slower than half real time cannot drive a simulator; ours run ~2,000x faster than
real time (docs/running-fmus.md), so the limit only ever ends a hang."""
LOAD_TIMEOUT_S = 120.0
"""Limit of starting the worker and loading both FMUs."""
STALL_S = 3.0
"""In the re-run that locates a hang: an FMU call this long without returning is hung
(the Python master loop makes ~20,000 FMU calls per second with our FMUs)."""

WASHOUT, PLATFORM = 1, 2
CALL_NAMES = {"reset": "fmi2Reset", "setupExperiment": "fmi2SetupExperiment",
              "enterInitializationMode": "fmi2EnterInitializationMode",
              "exitInitializationMode": "fmi2ExitInitializationMode",
              "setReal": "fmi2SetReal", "getReal": "fmi2GetReal",
              "setRealInputDerivatives": "fmi2SetRealInputDerivatives",
              "doStep": "fmi2DoStep"}
"""fmpy's FMU2Slave methods the re-run marks, with the FMI function each calls."""
_CODES = {name: i for i, name in enumerate(CALL_NAMES)}
_FUNCTIONS = list(CALL_NAMES.values())


class SimulationFailed(RunError):
    """The evaluation crashed, hung or failed in the worker (one line, see the module
    docstring); ``failure`` is "crash", "timeout" or "error"."""

    def __init__(self, message: str, failure: str | None = None) -> None:
        super().__init__(message)
        self.failure = failure


def default_timeout_s(trace_duration_s: float) -> float:
    """The limit of one ``simulate`` evaluation (see :data:`REAL_TIME_SHARE`)."""
    return max(TIMEOUT_FLOOR_S, float(trace_duration_s) / REAL_TIME_SHARE)


# ------------------------------------------------------------------ the worker side


@dataclass(frozen=True)
class SimulationSpec:
    """One evaluation of ``setup`` with ``parameters``; with ``progress`` (a marker file)
    the master loop runs in Python with every FMU call marked."""

    setup: EvaluationSetup
    parameters: tuple[tuple[str, float], ...]
    progress: str | None = None

    def load(self) -> Callable[[np.ndarray], dict[str, Any]]:
        return _Simulation(Evaluator(self.setup, use_c_loop=self.progress is None), self)


class _Simulation:
    def __init__(self, evaluator: Any, spec: SimulationSpec) -> None:
        self.evaluator, self.spec = evaluator, spec
        self.marker = ProgressMarker(spec.progress) if spec.progress else None
        if self.marker is not None:
            for who, instance in ((WASHOUT, evaluator.washout), (PLATFORM, evaluator.platform)):
                instance._fmu = _MarkedSlave(instance._fmu, self.marker, who,
                                             instance.path.name)

    def __call__(self, x: np.ndarray) -> dict[str, Any]:
        result = self.evaluator.evaluate(dict(self.spec.parameters))
        return {"result": result, "limits": self.evaluator.workspace_limits}

    def close(self) -> None:
        try:
            self.evaluator.close()
        finally:
            if self.marker is not None:
                self.marker.close()


class _MarkedSlave:
    """An fmpy ``FMU2Slave`` whose marked calls (:data:`CALL_NAMES`) write (FMU, call,
    time, under way) to the marker before and after; an exception from one becomes an
    :class:`FmuError` naming the FMU, the call and the time."""

    def __init__(self, slave: Any, marker: ProgressMarker, who: int, label: str) -> None:
        self._slave, self._marker, self._who, self._label = slave, marker, who, label
        self._t = 0.0

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._slave, name)
        code = _CODES.get(name)
        if code is None or not callable(attr):
            return attr

        def call(*args: Any, **kwargs: Any) -> Any:
            if name == "doStep":
                self._t = float(kwargs.get("currentCommunicationPoint", args[0] if args
                                           else self._t))
            self._marker.mark(self._who, code, self._t, True)
            try:
                out = attr(*args, **kwargs)
            except Exception as exc:
                raise FmuError(f"{self._label}: {CALL_NAMES[name]} failed at t = "
                               f"{self._t:.4g} s ({' '.join(str(exc).split())})") from exc
            self._marker.mark(self._who, code, self._t, False)
            return out

        return call


# ------------------------------------------------------------------ the coordinator side


def simulate_isolated(setup: Any, parameters: Mapping[str, float],
                      timeout_s: float | None = None, parameter_text: str = "",
                      locate: bool = True) -> tuple[Any, Any]:
    """Evaluate ``parameters`` on ``setup`` in an isolated worker; returns the
    :class:`~mcatune.evaluation.evaluate.EvaluationResult` and the workspace limits used. A crash, a
    hang or an FMU error raises :class:`SimulationFailed`, one line naming the FMUs, the
    failure (located when ``locate``, module docstring) and ``parameter_text``; a problem
    while loading the FMUs raises as it would in this process."""
    if timeout_s is None:
        timeout_s = default_timeout_s(load_trace(setup.trace_path).duration_s)
    elif not (timeout_s > 0 and np.isfinite(timeout_s)):
        raise ConfigError(f"--timeout must be a positive number of seconds, got {timeout_s}")
    params = tuple(sorted((k, float(v)) for k, v in parameters.items()))
    spec = SimulationSpec(setup, params)
    result = run_isolated(spec, timeout_s=timeout_s, load_timeout_s=LOAD_TIMEOUT_S)
    if result.error is None:
        return result.value["result"], result.value["limits"]
    if result.failure == "error":
        what = result.error.split(": ", 1)[1] if result.error.startswith(
            ("FmuError: ", "ConfigError: ", "TraceError: ")) else result.error
        if result.error.startswith("ConfigError: "):
            raise ConfigError(what)
    else:
        what = result.error.removeprefix("worker ")
        if locate:
            where, note = locate_failure(setup, params, max(30.0, 10.0 * result.wall_time_s))
            hung = ", hung" if result.failure == "timeout" else ""
            what += f"{hung} in {where} ({note})" if where else f" ({note})"
    context = (f"washout {Path(setup.washout_fmu).name}, platform "
               f"{Path(setup.platform_fmu).name}, trace {Path(setup.trace_path).name}")
    tail = f"; parameters: {parameter_text}" if parameter_text else ""
    raise SimulationFailed(f"simulation failed: {what} ({context}){tail}", result.failure)


def locate_failure(setup: Any, parameters: tuple[tuple[str, float], ...],
                   budget_s: float) -> tuple[str | None, str]:
    """Run the evaluation again with the Python master loop and marked FMU calls (module
    docstring): where it crashed or hung ("X.fmu's fmi2DoStep at t = 1.2 s", None when
    it did not repeat) and how that was found."""
    labels = {WASHOUT: Path(setup.washout_fmu).name, PLATFORM: Path(setup.platform_fmu).name}
    marker = ProgressMarker.create()
    spec = SimulationSpec(setup, parameters, str(marker))
    pool = WorkerOptions(timeout_s=budget_s, load_timeout_s=LOAD_TIMEOUT_S).pool(1)
    box: dict[str, Any] = {}

    def run() -> None:
        try:
            box["result"] = pool.run(spec, [np.zeros(0)], EvaluationTimeout(budget_s), None)[0]
        except BaseException as exc:  # noqa: BLE001 - reported below, never raised
            box["error"] = exc

    thread = threading.Thread(target=run, name="mcatune-locate", daemon=True)
    stalled = None
    try:
        thread.start()
        last, since = None, time.monotonic()
        while thread.is_alive():
            thread.join(0.2)
            mark = ProgressMarker.read(marker)
            now = time.monotonic()
            if mark != last:
                last, since = mark, now
            elif mark is not None and mark[4] and now - since > STALL_S:
                stalled = mark
                _kill_workers(pool)
                thread.join()
        mark = ProgressMarker.read(marker)
    except BaseException:
        _kill_workers(pool)
        raise
    finally:
        thread.join(5.0)
        pool.close()
        marker.unlink(missing_ok=True)

    def at(m: tuple[int, int, int, float, bool]) -> str:
        _, who, code, t, _ = m
        function = _FUNCTIONS[code] if 0 <= code < len(_FUNCTIONS) else "an FMU call"
        return f"{labels.get(who, 'an FMU')}'s {function} at t = {t:.4g} s"

    if stalled is not None:
        return at(stalled), f"located by a re-run: no return for {STALL_S:g} s"
    result = box.get("result")
    if result is None:
        error = box.get("error")
        text = " ".join(str(error).split()) if error is not None else "it did not complete"
        return None, f"not located: the re-run failed to run ({text})"
    if result.failure == "crash" and mark is not None and mark[4]:
        return at(mark), "located by a re-run"
    if result.failure is None:
        return None, "not located: a re-run with the Python master loop did not fail"
    return None, f"not located: the re-run ended with {result.error}"


def _kill_workers(pool: WorkerPool) -> None:
    """SIGKILL the pool's worker processes (their own process groups)."""
    for pid in list(pool.worker_pids):
        try:
            os.killpg(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
