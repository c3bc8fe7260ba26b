"""One fitness evaluation: a parameter set, replayed over a trace through the washout FMU
and the platform FMU, felt at the occupant's head and scored by the paper's indicators.

Two numbers come out: ``fidelity``, the indicators' combination alone (the paper's
objective), and ``fitness``, what the optimizer minimises: fidelity, plus the OMCT terms
(``[frequency]``), with the workspace rule applied last (``[workspace]``,
:mod:`mcatune.evaluation.workspace`): a set that parks the platform on its stops does not win.

:class:`Evaluator` loads the FMUs once and resets them per call (the fast path a worker
keeps); :func:`evaluate` is the one-shot convenience for scripts.

Several traces, one parameter set (``docs/multitrace.md``). A setup may name several traces
(:class:`TraceSpec`: a file, its import mapping, a time window, a fade-in, a weight); one
:class:`Evaluator` loads the FMUs once and replays every trace with them
(:meth:`Evaluator.evaluate_traces`, a :class:`MultiTraceResult`). The traces combine so that
a good mean cannot hide a bad trace:

- ``fidelity`` = the aggregate (``mean`` weighted, ``max``, or ``quantile``) of the
  per-trace fidelities (:func:`aggregate_values`); the indicator table cell by cell the same
  way;
- the workspace figures: violation and time at a limit summed over the traces, peak
  fractions the maximum over them (:func:`mcatune.evaluation.workspace.combine`); feasible only if
  every trace is;
- ``fitness`` = the aggregate fidelity + the OMCT terms (the parameters', computed once),
  with the workspace rule applied to the combined figures: in ``constraint`` mode a set
  infeasible on any trace gets the offset + the summed violation.

What the indicators compare (``FitnessSpec.compare``, ``docs/perception.md``): ``"felt"``
(default, the paper's option A), the felt motion at the head against the trace;
``"perceived"`` (option B), both passed through the vestibular models first
(:mod:`mcatune.evaluation.vestibular`): the trace's perceived motion is computed once per trace and
kept, the felt motion's per evaluation (one run of the vestibular FMU in a C loop). The
result then carries both perceived signals (``perceived_vehicle``, ``perceived_felt``) and
``comparison = "perceived"``; the perception thresholds apply to the perceived signals.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mcatune.errors import ConfigError, McatuneError
from mcatune.evaluation.certifier import EnvelopeCertifier
from mcatune.evaluation.cues import FalseCueSpec, FalseCueUse, false_cues
from mcatune.evaluation.envelope import EnvelopeCertificate, EnvelopeSpec
from mcatune.evaluation.fitness_spec import FitnessSpec
from mcatune.evaluation.indicators import IndicatorTable, stored_table
from mcatune.evaluation.missing_cues import (
    Episodes,
    MissingCueSpec,
    MissingCueUse,
    combine_missing,
    missing_cues,
)
from mcatune.evaluation.parameters import check_platform_parameters, declared_range
from mcatune.evaluation.reference import MissingCueReference
from mcatune.evaluation.results import EvaluationResult, MultiTraceResult
from mcatune.evaluation.trace_specs import (
    DEFAULT_AGGREGATE,
    DEFAULT_HEAD_OFFSET_M,
    DEFAULT_PLATFORM_SOLVER_STEP_S,
    DEFAULT_QUANTILE,
    DEFAULT_WASHOUT_SOLVER_STEP_S,
    OMCT_CONSTRAINT_OFFSET,
    OMCT_MODES,
    WASHOUT_EXTRA,
    WASHOUT_INPUTS,
    WASHOUT_POSE,
    TraceSpec,
    aggregate_values,
    check_aggregate,
    unique_labels,
)
from mcatune.evaluation.vestibular import VESTIBULAR_MODEL, Perceiver
from mcatune.evaluation.vestibular_sets import vestibular_set
from mcatune.evaluation.workspace import (
    WorkspaceLimits,
    WorkspaceSpec,
    WorkspaceUse,
    combine,
    constrained_fitness,
    measure,
)
from mcatune.fmu.binding import PlatformBinding, bind_platform
from mcatune.fmu.instance import FmuInstance
from mcatune.models import DEFAULT_PLATFORM, DEFAULT_WASHOUT
from mcatune.signals.kinematics import felt_motion
from mcatune.signals.traces import (
    Trace,
    load_trace,
)


@dataclass(frozen=True)
class EvaluationSetup:
    """Everything an evaluation needs besides the parameters; small and picklable, so a
    worker process can rebuild its :class:`Evaluator` from it."""

    washout_fmu: Path
    platform_fmu: Path
    trace_path: Path
    platform_mapping: Path | None = None
    fitness: FitnessSpec = field(default_factory=FitnessSpec)
    head_offset_m: tuple[float, float, float] = DEFAULT_HEAD_OFFSET_M
    washout_solver_step_s: float | None = DEFAULT_WASHOUT_SOLVER_STEP_S
    platform_solver_step_s: float | None = DEFAULT_PLATFORM_SOLVER_STEP_S
    fixed_parameters: tuple[tuple[str, float], ...] = ()
    omct_criteria: Path | None = None
    omct_weight: float = 0.0
    omct_mode: str = "penalty"
    workspace: WorkspaceSpec = field(default_factory=WorkspaceSpec)
    false_cues: FalseCueSpec = field(default_factory=FalseCueSpec)
    """How false cues enter the fitness (``[false_cues]``, :mod:`mcatune.evaluation.cues`)."""
    missing_cues: MissingCueSpec = field(default_factory=MissingCueSpec)
    """How missing cues enter the fitness (``[missing_cues]``,
    :mod:`mcatune.evaluation.missing_cues`)."""
    reference_defaults: tuple[tuple[str, float], ...] | None = None
    """The set a run starts from, which its hand-scaled baseline scales
    (:mod:`mcatune.evaluation.baseline`): the free parameters' defaults and the fixed
    values (None: ``fixed_parameters``; ``mcatune simulate``, which fixes every value of
    the set it replays, gives its config's here). The missing-cue rule's reference is that
    baseline (``[missing_cues] reference``)."""
    reference_parameters: tuple[tuple[str, float], ...] | None = None
    """That reference set itself where it is known (``mcatune simulate --run``: the run's
    own baseline, found over all its tuning traces; None: found by bisection here)."""
    envelope: EnvelopeSpec | None = None
    """The vehicle's envelope (``[envelope]``, every channel's range resolved; None: no
    certificate): each set's worst case over it joins the workspace rule
    (:mod:`mcatune.evaluation.envelope`)."""
    traces: tuple[TraceSpec, ...] = ()
    aggregate: str = DEFAULT_AGGREGATE
    quantile: float = DEFAULT_QUANTILE
    platform_parameters: tuple[tuple[str, float], ...] = ()
    """Platform FMU parameter values (``[platform] parameters``, e.g. its stroke), set at
    every reset; the workspace figures use the limits they give (:class:`Evaluator`)."""
    vestibular_fmu: Path | None = None
    """The vestibular FMU of ``fitness.compare = "perceived"`` (None: the project's
    :data:`mcatune.models.VESTIBULAR_MODEL`, built here, on the coordinator, if missing,
    so that worker processes only load it)."""

    def __post_init__(self) -> None:
        if self.omct_mode not in OMCT_MODES:
            raise ConfigError(f"omct_mode must be one of {', '.join(OMCT_MODES)}, "
                              f"got {self.omct_mode!r}")
        if not (self.omct_weight >= 0):
            raise ConfigError(f"omct_weight must be >= 0, got {self.omct_weight!r}")
        traces = tuple(self.traces)
        if not traces or not same_path(traces[0].path, self.trace_path):
            # no traces, or a trace_path other than the first trace's (e.g. replace(setup,
            # trace_path=p)): a single-trace setup on trace_path
            traces = (TraceSpec(Path(self.trace_path)),)
        object.__setattr__(self, "traces", unique_labels(traces))
        check_aggregate(self.aggregate, self.quantile, [t.weight for t in self.traces])
        if self.vestibular_fmu is not None:
            object.__setattr__(self, "vestibular_fmu", Path(self.vestibular_fmu))
        elif self.fitness.compare == "perceived":
            from mcatune.builder import ensure_fmu  # lazy: +0.2 s (pymoca, casadi)

            object.__setattr__(self, "vestibular_fmu", ensure_fmu(VESTIBULAR_MODEL))

    @property
    def labels(self) -> tuple[str, ...]:
        """The traces' labels, in order."""
        return tuple(t.label for t in self.traces)

    def load(self) -> Evaluator:
        """The worker-side object: the FMUs loaded once, every trace ready (quietly: the
        coordinator has warned)."""
        return Evaluator(self, quiet=True)


def same_path(a: Path | str, b: Path | str) -> bool:
    """Whether two paths name the same file (compared resolved)."""
    return Path(a) == Path(b) or Path(a).resolve() == Path(b).resolve()



_BLAS: list[Any] = []
_BLAS_LOCK = threading.Lock()
_BLAS_HELD: list[Any] = [0, None]  # evaluations running, the limit they share


def _one_blas_thread(method: Any) -> Any:
    """Run ``method`` with numpy's BLAS on one thread (threadpoolctl; ~10 us a call).

    An evaluation's products are small (the workspace integrals are (6, n) by n, the
    certificate's norms (72, ~1,000) by ~1,000): above OpenBLAS's thresholds they are split
    over its threads, which on a busy host wait for each other. Measured as a user runs a
    serial tuning (nothing exported), the envelope certificate took 29 ms of CPU per set
    at load ~10 with the products of before and 2 threads (benchmarks/envelope.py); worker
    processes run one thread already (:func:`mcatune.fmu.processes.limit_native_threads`).
    The limit is process-wide: evaluations running at once in several threads share one
    (the first sets it, the last restores it). It covers the BLAS libraries loaded when the
    first evaluation starts (numpy's; not one loaded later, e.g. scipy's, whose calls here
    are the certificate's 28 x 28 ``expm``, below any threshold)."""
    import functools

    @functools.wraps(method)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with _BLAS_LOCK:
            if not _BLAS:
                from threadpoolctl import ThreadpoolController

                _BLAS.append(ThreadpoolController())
            if _BLAS_HELD[0] == 0:
                _BLAS_HELD[1] = _BLAS[0].limit(limits=1, user_api="blas")
            _BLAS_HELD[0] += 1
        try:
            return method(*args, **kwargs)
        finally:
            with _BLAS_LOCK:
                _BLAS_HELD[0] -= 1
                if _BLAS_HELD[0] == 0:
                    _BLAS_HELD[1].restore_original_limits()
                    _BLAS_HELD[1] = None

    return wrapper


class _WithParameters:
    """A platform FMU instance whose resets apply ``parameters`` first (a reset's own
    parameters win): what :func:`bind_platform` is given, so the limits it reads after an
    initialisation are those in force."""

    def __init__(self, instance: FmuInstance, parameters: Mapping[str, float]) -> None:
        self._instance = instance
        self._parameters = dict(parameters)

    def __getattr__(self, name: str) -> object:
        return getattr(self._instance, name)

    def reset_and_initialize(self, parameters: Mapping[str, float] | None = None,
                             inputs: Mapping[str, float] | None = None,
                             start_time: float = 0.0) -> None:
        self._instance.reset_and_initialize({**self._parameters, **(parameters or {})},
                                            inputs, start_time)


class _Replay:
    """One trace ready for the master loop: its time grid and inputs as the C loop wants."""

    def __init__(self, label: str, trace: Trace) -> None:
        self.label = label
        self.trace = trace
        self.time = np.asarray(trace.time_s, dtype=float)  # uniform: traces.py snaps it
        self.inputs = np.ascontiguousarray(trace.motion, dtype=float)
        self.missing_reference: dict[tuple, dict[str, Episodes]] = {}




def with_omct(setup: EvaluationSetup, fidelity: float, penalty: float | None) -> float:
    """Fidelity plus the OMCT terms (``[frequency]``): weight x penalty, and in
    "constraint" mode the offset when outside the ranges."""
    value = fidelity
    if penalty is not None:
        value += setup.omct_weight * penalty
        if setup.omct_mode == "constraint" and penalty > 0:
            value += OMCT_CONSTRAINT_OFFSET
    return value


def combined_terms(setup: EvaluationSetup, use: WorkspaceUse, cues: FalseCueUse | None,
                   envelope: EnvelopeCertificate | None = None,
                   missing: MissingCueUse | None = None) -> tuple[float, float]:
    """(penalty, constraint violation) of the workspace, false-cue and missing-cue rules,
    each a penalty, a constraint or off (``[workspace]``, ``[false_cues]``,
    ``[missing_cues]``); the envelope certificate's violation is part of the workspace rule
    (its mode, its weight)."""
    penalty, violation = setup.workspace.terms(use)
    if envelope is not None and envelope.violation > 0:
        if setup.workspace.mode == "constraint":
            violation += envelope.violation
        elif setup.workspace.mode == "penalty":
            penalty += setup.workspace.weight * envelope.violation
    if cues is not None:
        cue_penalty, cue_violation = setup.false_cues.fitness_term(cues)
        penalty, violation = penalty + cue_penalty, violation + cue_violation
    if missing is not None:
        cue_penalty, cue_violation = setup.missing_cues.fitness_term(missing)
        penalty, violation = penalty + cue_penalty, violation + cue_violation
    return penalty, violation


def set_fitness(setup: EvaluationSetup, objective: float, use: WorkspaceUse,
                cues: FalseCueUse | None, envelope: EnvelopeCertificate | None = None,
                missing: MissingCueUse | None = None) -> tuple[float, float]:
    """(what the optimizer minimises, the summed constraint violation): ``objective``
    (fidelity and OMCT terms) with the rules of :func:`combined_terms`
    (:func:`mcatune.evaluation.workspace.constrained_fitness`: a set violating a constraint ranks
    behind every set violating none)."""
    penalty, violation = combined_terms(setup, use, cues, envelope, missing)
    return constrained_fitness(objective + penalty, violation), violation


def combine_cues(results: Sequence[EvaluationResult]) -> FalseCueUse | None:
    """One set's false cues over several traces (each trace against its own allowance)."""
    uses = [r.false_cue_use for r in results]
    if any(u is None for u in uses):
        return None
    return FalseCueUse(tuple(c for u in uses for c in u.cues), uses[0].allowed_s)


def combine_traces(setup: EvaluationSetup, results: Sequence[EvaluationResult],
                   weights: Sequence[float] | None = None, penalty: float | None = None
                   ) -> tuple[float, float, WorkspaceUse]:
    """(fidelity, fitness, workspace use) of one set's results on several traces:
    :func:`combine_results` without the false cues and the violation."""
    return combine_results(setup, results, weights, penalty)[:3]


def combine_results(setup: EvaluationSetup, results: Sequence[EvaluationResult],
                    weights: Sequence[float] | None = None, penalty: float | None = None
                    ) -> tuple[float, float, WorkspaceUse, FalseCueUse | None, float]:
    """(fidelity, fitness, workspace use, false cues, constraint violation) of one parameter
    set's results on several traces, combined as a run combines them
    (``docs/multitrace.md``): the aggregate of the fidelities, the OMCT terms, the rules on
    the combined use and every trace's false cues. ``weights``: the
    setup's trace weights; ``penalty``: the results' OMCT penalty (one per set)."""
    if weights is None:
        weights = [spec.weight for spec in setup.traces]
    if penalty is None:
        penalty = results[0].omct_penalty
    fidelity = float(aggregate_values([r.fidelity for r in results], list(weights),
                                      setup.aggregate, setup.quantile))
    use = combine([r.workspace_use for r in results])
    cues = combine_cues(results)
    missing = combine_missing([r.missing_cue_use for r in results])
    value, violation = set_fitness(setup, with_omct(setup, fidelity, penalty), use, cues,
                                   results[0].envelope, missing)
    return fidelity, float(value), use, cues, violation


class Evaluator(MissingCueReference):
    """Holds one instance of each FMU for the life of a process; call it per candidate.

    Every trace of the setup is loaded once (``trace``: use this one instead, a
    single-trace evaluator). :meth:`evaluate` runs one trace (the first by default),
    :meth:`evaluate_traces` all of them with the same FMU instances; calling the evaluator
    does the first for a single-trace setup and the second otherwise (what a worker runs).
    """

    def __init__(self, setup: EvaluationSetup, trace: Trace | None = None,
                 use_c_loop: bool = True, quiet: bool = False) -> None:
        self.setup = setup
        if trace is not None:
            replays = [_Replay(setup.traces[0].label, trace)]
        else:
            replays = [_Replay(spec.label, spec.load(quiet=quiet)) for spec in setup.traces]
        self._replays: dict[str, _Replay] = {r.label: r for r in replays}
        self.traces: dict[str, Trace] = {r.label: r.trace for r in replays}
        """The traces as replayed (windowed, faded in), by label."""
        self.trace = replays[0].trace
        """The first trace (the only one of a single-trace setup)."""
        self.washout = FmuInstance(setup.washout_fmu, "washout")
        try:
            self.platform = FmuInstance(setup.platform_fmu, "platform")
            self._platform_parameters: dict[str, float] = check_platform_parameters(
                self.platform.variables, dict(setup.platform_parameters),
                setup.platform_fmu.name)
            if setup.platform_solver_step_s and "solver_step_s" in self.platform.variables:
                self._platform_parameters["solver_step_s"] = setup.platform_solver_step_s
            # bound with the run's parameters in force: the limits it reads (stroke ends,
            # speed) are those the platform runs with, not the FMU's defaults
            self.binding: PlatformBinding = bind_platform(
                _WithParameters(self.platform, self._platform_parameters),
                setup.platform_mapping)
        except Exception:
            self.washout.close()
            if hasattr(self, "platform"):
                self.platform.close()
            raise
        self._check_washout()
        self._certifier: Any = None
        self.parameter_names = tuple(self.washout.names("parameter"))
        self._wrec = WASHOUT_POSE + WASHOUT_EXTRA
        self._engine = "c" if use_c_loop else "python"
        # The platform's limits the workspace figures use: the binding's, with the
        # [workspace] pose_limits overrides.
        b = self.binding
        self.workspace_limits = WorkspaceLimits(
            b.actuator_range_m, b.actuator_velocity_limit_m_s, b.limit_margin_m, b.pose_limits
        ).with_pose_limits(setup.workspace.pose_limits)
        self._omct = None
        if setup.omct_weight > 0 or setup.omct_mode == "constraint":
            from mcatune.frequency import (  # lazy: +0.06 s CPU (casadi)
                load_criteria,
                washout_defaults,
                washout_linear_model,
            )

            self._omct = (load_criteria(setup.omct_criteria), washout_defaults(setup.washout_fmu))
            try:  # fail here, once, rather than on every evaluation
                washout_linear_model(defaults=self._omct[1])
            except McatuneError as exc:
                self.close()
                raise ConfigError(f"[frequency] OMCT in the fitness needs the washout's linear "
                                  f"model, and {setup.washout_fmu.name} has none: {exc}") from exc
        self._perceiver = None
        self._init_reference()
        self._perceived_vehicle: dict[tuple[str, str], np.ndarray] = {}
        """The trace's perceived motion by (label, vestibular set), computed once (option B)."""
        if setup.fitness.compare == "perceived":
            try:
                for replay in self._replays.values():
                    self._vehicle_perceived(replay, setup.fitness.vestibular)
            except Exception:
                self.close()
                raise

    @property
    def labels(self) -> tuple[str, ...]:
        """The traces' labels, in the setup's order."""
        return tuple(self._replays)

    def _check_washout(self) -> None:
        needed = set(WASHOUT_INPUTS) | set(WASHOUT_POSE) | set(WASHOUT_EXTRA)
        missing = sorted(needed - set(self.washout.variables))
        if missing:
            raise ConfigError(
                f"{self.washout.path.name}: the washout FMU lacks {', '.join(missing)}"
            )

    def check_parameters(self, params: Mapping[str, float]) -> None:
        unknown = [n for n in params if n not in self.parameter_names]
        if unknown:
            import difflib

            def hint(n: str) -> str:
                close = difflib.get_close_matches(n, self.parameter_names)
                return f"{n} (did you mean {', '.join(close)}?)" if close else n

            hints = [hint(n) for n in unknown]
            raise ConfigError(f"unknown washout parameter(s): {'; '.join(hints)}")

    def check_ranges(self, params: Mapping[str, float],
                     outside_range: Collection[str] = ()) -> None:
        """Values inside the FMU's declared ranges, as a config's are: what the public
        :func:`evaluate` and ``mt.evaluate`` check (a search space is checked when it is
        built). ``outside_range`` names parameters that may lie outside on purpose (a
        config's ``[search] outside_range``, e.g. a rate limit that must not act); they must
        still be known and finite."""
        self.check_parameters(params)
        self.check_parameters(dict.fromkeys(outside_range, 0.0))
        for name, value in params.items():
            if name in outside_range and math.isfinite(float(value)):
                continue
            lo, hi = self._declared_range(name)
            if not (lo <= float(value) <= hi):
                raise ConfigError(f"washout parameter {name} = {float(value)!r} is outside its "
                                  f"declared range [{lo:g}, {hi:g}] "
                                  f"({self.setup.washout_fmu.name})")

    def _declared_range(self, name: str) -> tuple[float, float]:
        """The FMU's min/max of a parameter (unbounded sides are infinite; NaN is never
        inside)."""
        ranges = self.__dict__.setdefault("_ranges", {})
        if name not in ranges:
            ranges[name] = declared_range(self.washout.variables[name])
        return ranges[name]

    def __call__(self, params: Mapping[str, float]) -> EvaluationResult | MultiTraceResult:
        if len(self._replays) == 1:
            return self.evaluate(params)
        return self.evaluate_traces(params)

    def _all_parameters(self, params: Mapping[str, float]) -> dict[str, float]:
        setup = self.setup
        all_params = {**dict(setup.fixed_parameters), **{k: float(v) for k, v in params.items()}}
        self.check_parameters(all_params)
        if setup.washout_solver_step_s and "solver_step_s" in self.washout.variables:
            all_params.setdefault("solver_step_s", setup.washout_solver_step_s)
        return all_params

    def _with_omct(self, fidelity: float, penalty: float | None) -> float:
        return with_omct(self.setup, fidelity, penalty)

    def _replay(self, trace: str | int | None) -> _Replay:
        if trace is None:
            return next(iter(self._replays.values()))
        if isinstance(trace, int):
            return list(self._replays.values())[trace]
        if trace not in self._replays:
            raise ConfigError(f"no trace labelled {trace!r} (labels: "
                              f"{', '.join(self._replays)})")
        return self._replays[trace]

    @_one_blas_thread
    def evaluate(self, params: Mapping[str, float], fitness: FitnessSpec | None = None,
                 trace: str | int | None = None) -> EvaluationResult:
        """One trace (its label or index; default the first) with ``params``."""
        all_params = self._all_parameters(params)
        penalty = self._omct_penalty(all_params) if self._omct is not None else None
        return self._run(all_params, self._replay(trace), fitness, penalty,
                         self.certificate(all_params))

    def certificate(self, params: Mapping[str, float]) -> EnvelopeCertificate | None:
        """The envelope certificate of a full parameter set (None without ``[envelope]``);
        the certifier (its linear model, the platform's kinematics) is built on first
        use, with FMU instances of its own."""
        if self.setup.envelope is None:
            return None
        if self._certifier is None:
            self._certifier = envelope_certifier(self.setup)
        return self._certifier.bound(params)

    def confirm_certificate(self, params: Mapping[str, float]) -> EnvelopeCertificate | None:
        """The certificate with its worst-case input simulated through the FMUs."""
        if self.certificate(params) is None:
            return None
        return self._certifier.confirm(self._all_parameters(params))

    @_one_blas_thread
    def evaluate_traces(self, params: Mapping[str, float], fitness: FitnessSpec | None = None
                        ) -> MultiTraceResult:
        """Every trace with ``params``, the same FMU instances reset per trace, and their
        combination (module docstring). An FMU error on one trace fails the evaluation,
        with the trace's label in the message."""
        setup = self.setup
        all_params = self._all_parameters(params)
        penalty = self._omct_penalty(all_params) if self._omct is not None else None
        certificate = self.certificate(all_params)
        results: dict[str, EvaluationResult] = {}
        for replay in self._replays.values():
            try:
                results[replay.label] = self._run(all_params, replay, fitness, penalty,
                                                  certificate)
            except McatuneError as exc:
                raise type(exc)(f"trace {replay.label}: {exc}") from exc
        weights = {spec.label: spec.weight for spec in setup.traces}
        if len(weights) != len(results):  # an evaluator built on an explicit trace
            weights = {label: 1.0 for label in results}
        w = [weights[label] for label in results]
        how, q = setup.aggregate, setup.quantile
        fidelity, value, use, cues, violation = combine_results(
            setup, list(results.values()), w, penalty)
        tables = [IndicatorTable.of(stored_table(r)) for r in results.values()]
        cells = aggregate_values(np.stack([t.values for t in tables]), w, how, q)
        timings: dict[str, float] = {}
        for r in results.values():
            for k, v in r.timings_s.items():
                timings[k] = timings.get(k, 0.0) + v
        return MultiTraceResult(
            parameters=all_params, results=results, weights=weights, aggregate=how,
            quantile=q, fidelity=float(fidelity), fitness=float(value),
            indicators=IndicatorTable(cells, tables[0].dofs, tables[0].metrics),
            workspace_use=use, timings_s=timings, omct_penalty=penalty,
            false_cue_use=cues, constraint_violation=violation, envelope=certificate,
            missing_cue_use=combine_missing([r.missing_cue_use for r in results.values()]))

    def _run(self, all_params: dict[str, float], replay: _Replay, fitness: FitnessSpec | None,
             penalty: float | None, certificate: EnvelopeCertificate | None = None
             ) -> EvaluationResult:
        setup = self.setup
        time_s, inputs = replay.time, replay.inputs
        spec = fitness or setup.fitness
        t0 = time.perf_counter()
        washout_record, rec = self._simulate(all_params, replay)
        t1 = time.perf_counter()
        felt = felt_motion(time_s, rec.pose, setup.head_offset_m)
        t2 = time.perf_counter()
        timings = {"fmu_stepping": t1 - t0, "kinematics": t2 - t1}
        perceived_vehicle = perceived_felt = None
        compared = (inputs, felt)
        if spec.compare == "perceived":
            perceived_vehicle = self._vehicle_perceived(replay, spec.vestibular)
            perceived_felt = self._perceiver_instance().perceive(
                time_s, felt, self._engine, parameters=vestibular_set(spec.vestibular).parameters())
            compared = (perceived_vehicle, perceived_felt)
            now = time.perf_counter()
            timings["perception"] = now - t2
            t2 = now
        table = spec.cells(compared[0], compared[1], replay.trace.dt_s)
        fidelity = spec.combine(table)
        t3 = time.perf_counter()
        use = measure(time_s, self.workspace_limits, setup.workspace,
                      length_m=rec.length_m, velocity_m_s=rec.velocity_m_s,
                      reported_limit_time_s=rec.limit_time_s, pose=rec.pose,
                      limit_flag=rec.limit_flag)
        cues = FalseCueUse((false_cues(time_s, inputs, felt, spec.thresholds),),
                           setup.false_cues.allowed_s)
        # after this set's own run (its records are arrays of their own): a reference found
        # now, on a worker's first set, runs the FMUs after it, so a set that fails, fails
        # as itself
        reference = self._missing_reference(replay, spec.thresholds)
        missing = MissingCueUse((missing_cues(time_s, inputs, felt, spec.thresholds,
                                              reference),), setup.missing_cues.allowed_s,
                                reference=reference is not None,
                                note=self.missing_reference_note())
        value, violation = set_fitness(setup, self._with_omct(fidelity, penalty), use, cues,
                                       certificate, missing)
        t4 = time.perf_counter()
        return EvaluationResult(
            parameters=dict(all_params),
            time_s=time_s,
            vehicle=inputs,
            felt=felt,
            commanded_pose=washout_record[:, :6],
            actual_pose=rec.pose,
            washout_extra=washout_record[:, 6:],
            actuator_length_m=rec.length_m,
            actuator_velocity_m_s=rec.velocity_m_s,
            limit_time_s=rec.limit_time_s[-1],
            indicators=table,
            fidelity=float(fidelity),
            fitness=float(value),
            workspace_use=use,
            timings_s={**timings, "indicators": t3 - t2, "workspace": t4 - t3},
            unproduced_dofs=self.binding.unproduced_dofs,
            omct_penalty=penalty,
            trace_label=replay.label,
            comparison=spec.compare,
            perceived_vehicle=perceived_vehicle,
            perceived_felt=perceived_felt,
            false_cue_use=cues,
            constraint_violation=violation,
            envelope=certificate,
            missing_cue_use=missing,
        )

    def _simulate(self, all_params: dict[str, float], replay: _Replay) -> tuple[Any, Any]:
        """(the washout's recorded outputs, the platform's record) of one replay."""
        first = dict(zip(WASHOUT_INPUTS, replay.inputs[0], strict=True))
        self.washout.reset_and_initialize(all_params, first, float(replay.time[0]))
        return self.binding.run(self.washout, self.platform, replay.time, replay.inputs,
                                WASHOUT_INPUTS, self._wrec, self._platform_parameters,
                                self._engine)

    def _perceiver_instance(self):
        """The vestibular FMU, loaded on first use (option B)."""
        if self._perceiver is None:
            self._perceiver = Perceiver(self.setup.vestibular_fmu)
        return self._perceiver

    def _vehicle_perceived(self, replay: _Replay, vestibular: str) -> np.ndarray:
        """The trace's perceived motion under a vestibular set, computed once and kept."""
        key = (replay.label, vestibular)
        if key not in self._perceived_vehicle:
            self._perceived_vehicle[key] = self._perceiver_instance().perceive(
                replay.time, replay.inputs, self._engine,
                parameters=vestibular_set(vestibular).parameters())
        return self._perceived_vehicle[key]

    def _omct_penalty(self, params: Mapping[str, float]) -> float:
        """Distance of the washout's OMCT points (linear model, limits inactive)
        from the criteria ranges: 0 inside (``frequency.criteria_penalty``)."""
        from mcatune.frequency import omct_penalty  # lazy: +0.06 s CPU (casadi)

        criteria, defaults = self._omct
        genes = {k: v for k, v in params.items() if k in defaults and k != "solver_step_s"}
        return omct_penalty(genes, criteria, defaults=defaults)

    def close(self) -> None:
        self.washout.close()
        self.platform.close()
        if getattr(self, "_perceiver", None) is not None:
            self._perceiver.close()

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def envelope_certifier(setup: EvaluationSetup) -> EnvelopeCertifier:
    """The certifier of ``setup``'s ``[envelope]`` (its own FMU instances, run by
    :class:`Evaluator`)."""
    if setup.envelope is None:
        raise ConfigError("the setup has no [envelope] to certify against")
    return EnvelopeCertifier(dataclasses.replace(setup, envelope=None), setup.envelope,
                             Evaluator)


def evaluate(
    params: Mapping[str, float],
    trace: Trace | Path | str,
    washout_fmu: Path | str | None = None,
    platform_fmu: Path | str | None = None,
    platform_mapping: Path | str | None = None,
    fitness: FitnessSpec | None = None,
    head_offset_m: tuple[float, float, float] = DEFAULT_HEAD_OFFSET_M,
    workspace: WorkspaceSpec | None = None,
) -> EvaluationResult:
    """Evaluate one parameter set (builds our FMUs first if they are missing)."""
    from mcatune.builder import ensure_fmu  # lazy: +0.2 s (pymoca, casadi)

    washout_fmu = Path(washout_fmu) if washout_fmu else ensure_fmu(DEFAULT_WASHOUT)
    platform_fmu = Path(platform_fmu) if platform_fmu else ensure_fmu(DEFAULT_PLATFORM)
    trace_obj = trace if isinstance(trace, Trace) else load_trace(trace)
    setup = EvaluationSetup(
        washout_fmu=washout_fmu,
        platform_fmu=platform_fmu,
        trace_path=Path(getattr(trace_obj, "name", "trace")),
        platform_mapping=Path(platform_mapping) if platform_mapping else None,
        fitness=fitness or FitnessSpec(),
        head_offset_m=head_offset_m,
        workspace=workspace or WorkspaceSpec(),
    )
    with Evaluator(setup, trace=trace_obj) as ev:
        ev.check_ranges(params)
        return ev.evaluate(params)
