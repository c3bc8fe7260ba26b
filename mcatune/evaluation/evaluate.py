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
import re
import time
import warnings
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mcatune.conventions import MOTION, POSE
from mcatune.errors import ConfigError, McatuneError, TraceError
from mcatune.evaluation.cues import FalseCueSpec, FalseCueUse, false_cues
from mcatune.evaluation.envelope import EnvelopeCertificate, EnvelopeSpec
from mcatune.evaluation.indicators import FitnessSpec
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
    MIN_SAMPLES,
    Trace,
    TraceWarning,
    load_trace,
    trace_from_arrays,
)

WASHOUT_INPUTS = MOTION
WASHOUT_POSE = POSE
WASHOUT_EXTRA = ("a_x", "a_y", "a_z", "tilt_roll", "tilt_pitch")
DEFAULT_HEAD_OFFSET_M = (0.0, 0.0, 0.0)
OMCT_MODES = ("penalty", "constraint")
OMCT_CONSTRAINT_OFFSET = 1000.0
"""Added to the fitness of a candidate outside the OMCT ranges in "constraint" mode, so
every candidate inside them ranks first while the outside ones stay ordered (below the
workspace constraint's offset, :data:`mcatune.evaluation.workspace.WORKSPACE_CONSTRAINT_OFFSET`)."""
DEFAULT_WASHOUT_SOLVER_STEP_S = 0.01
DEFAULT_PLATFORM_SOLVER_STEP_S = 0.01
"""RK4 sub-steps inside the FMUs (``solver_step_s``) for tuning: one per 10 ms trace sample.
Measured on the 90 s lap against 1 ms in both (``benchmarks/evaluation.py``,
``benchmarks/substeps.py``, docs/speed.md): the fidelity moves by 2.0e-5 (hexapod) and
6.5e-5 (3-DoF rig) relative with the washout defaults, 4.3e-6 and 6.0e-6 with a feasible
tuned set; a hexapod evaluation costs 13.4 ms of CPU. Applied when the FMU has
``solver_step_s``."""


AGGREGATES = ("mean", "max", "quantile")
"""How per-trace figures combine (:func:`aggregate_values`)."""
DEFAULT_AGGREGATE = "mean"
DEFAULT_QUANTILE = 0.9
"""The ``quantile`` aggregate's default level: the fidelity 90 % of the (tuning) traces
reach or beat, a worst case that one odd trace cannot dominate alone. Our choice."""
LABEL_PATTERN = re.compile(r"^[A-Za-z0-9_-]+$")
"""A trace label: letters, digits, ``_`` and ``-`` (it prefixes record columns, "label.x")."""


def _finite(value: object, what: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise ConfigError(f"{where}: {what} must be a finite number, got {value!r}")
    return float(value)


def label_from_stem(stem: str) -> str:
    """A trace label from a file stem: characters outside :data:`LABEL_PATTERN` become
    ``_``; a stem that names a DoF (``f_x``...) gets ``_trace`` (labels prefix record
    columns, where ``f_x.NAAD`` is an indicator cell)."""
    label = re.sub(r"[^A-Za-z0-9_-]", "_", stem) or "trace"
    return f"{label}_trace" if label in MOTION else label


@dataclass(frozen=True)
class TraceSpec:
    """One trace of a setup: the file, how to read it, which part of it, its weight.

    ``mapping``: an import mapping TOML (a recording from another tool,
    :func:`mcatune.signals.importers.import_trace`; without one the format is detected,
    our own files and JSBSim/X-Plane output need none); ``start_s``/``end_s``: the time
    window kept (on the file's clock after import, both ends included; None: the file's
    first/last sample), shifted to start at 0; ``fade_in_s`` (> 0): the window faded in
    from rest over that time (``prepend``: as a lead-in before it), for a trace that starts
    mid-manoeuvre
    (:func:`mcatune.signals.start.prepare_start`); ``weight``: its share in a ``mean``
    aggregate; ``label``: its name in records and reports (default: from the file stem).
    """

    path: Path
    label: str = ""
    weight: float = 1.0
    start_s: float | None = None
    end_s: float | None = None
    mapping: Path | None = None
    fade_in_s: float = 0.0
    prepend: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))
        if self.mapping is not None:
            object.__setattr__(self, "mapping", Path(self.mapping))
        where = f"trace {self.path}"
        if not self.label:
            object.__setattr__(self, "label", label_from_stem(self.path.stem))
        elif not LABEL_PATTERN.match(self.label) or self.label in MOTION:
            raise ConfigError(f"{where}: label {self.label!r} must use letters, digits, _ "
                              f"and - only and not be a DoF name ({', '.join(MOTION)})")
        weight = _finite(self.weight, "weight", where)
        if not weight > 0:
            raise ConfigError(f"{where}: weight must be > 0, got {self.weight!r}")
        for key in ("start_s", "end_s"):
            value = getattr(self, key)
            if value is not None:
                object.__setattr__(self, key, _finite(value, key, where))
        if self.start_s is not None and self.end_s is not None \
                and not self.start_s < self.end_s:
            raise ConfigError(f"{where}: start_s ({self.start_s} s) must be before end_s "
                              f"({self.end_s} s)")
        fade = _finite(self.fade_in_s, "fade_in_s", where)
        if fade < 0:
            raise ConfigError(f"{where}: fade_in_s must be >= 0 s, got {self.fade_in_s!r}")
        object.__setattr__(self, "weight", weight)
        object.__setattr__(self, "fade_in_s", fade)
        object.__setattr__(self, "prepend", bool(self.prepend))

    def load(self, quiet: bool = False) -> Trace:
        """The trace as an evaluation replays it: imported, cut to the window, faded in (or,
        without a fade-in, checked for a mid-manoeuvre start: a
        :class:`~mcatune.signals.start.MidManoeuvreWarning` and a note). ``quiet``: no
        warnings (a worker process; the coordinator warned once when it checked the run)."""
        from mcatune.signals.importers import import_trace
        from mcatune.signals.start import prepare_start

        with warnings.catch_warnings():
            if quiet:
                warnings.simplefilter("ignore", TraceWarning)
            trace = import_trace(self.path, self.mapping)
            trace = window(trace, self.start_s, self.end_s, str(self.path))
            return prepare_start(trace, self.fade_in_s, self.prepend)

    def describe(self) -> dict[str, object]:
        """The spec as plain values (for summaries and the run's ``traces.json``)."""
        return {"label": self.label, "path": str(self.path), "weight": self.weight,
                "start_s": self.start_s, "end_s": self.end_s,
                "mapping": None if self.mapping is None else str(self.mapping),
                "fade_in_s": self.fade_in_s, "prepend": self.prepend}


def window(trace: Trace, start_s: float | None, end_s: float | None, where: str = ""
           ) -> Trace:
    """The samples of ``trace`` with ``start_s <= t <= end_s`` (None: no limit), time shifted
    to start at 0, with a note; a window outside the trace, or with fewer than 3 samples, is
    a TraceError."""
    if start_s is None and end_s is None:
        return trace
    t = trace.time_s
    where = where or f"trace '{trace.name}'"
    tol = 1e-6 * trace.dt_s
    lo = t[0] if start_s is None else start_s
    hi = t[-1] if end_s is None else end_s
    span = f"the trace runs from {t[0]:.6g} to {t[-1]:.6g} s"
    if lo < t[0] - tol or lo > t[-1]:
        raise TraceError(f"{where}: start_s {lo:.6g} s is outside the trace ({span})")
    if hi > t[-1] + tol or hi < t[0]:
        raise TraceError(f"{where}: end_s {hi:.6g} s is outside the trace ({span})")
    keep = (t >= lo - tol) & (t <= hi + tol)
    if int(keep.sum()) < MIN_SAMPLES:
        raise TraceError(f"{where}: the window {lo:.6g}-{hi:.6g} s holds {int(keep.sum())} "
                         f"sample(s); a trace needs at least {MIN_SAMPLES}")
    kept = t[keep]
    note = f"window {lo:.6g}-{hi:.6g} s of {t[0]:.6g}-{t[-1]:.6g} s" + (
        f"; time shifted by {-kept[0]:+.6g} s to start at 0" if kept[0] != 0 else "")
    return trace_from_arrays(kept - kept[0], trace.motion[keep], trace.name,
                             trace.notes + (note,))


def unique_labels(specs: Sequence[TraceSpec]) -> tuple[TraceSpec, ...]:
    """The specs with labels made unique: a repeated label gets ``-2``, ``-3``... in order
    (a label the user gave twice is a ConfigError)."""
    from dataclasses import replace

    seen: set[str] = set()
    out = []
    for spec in specs:
        label, k = spec.label, 1
        while label in seen:
            k += 1
            label = f"{spec.label}-{k}"
        seen.add(label)
        out.append(spec if label == spec.label else replace(spec, label=label))
    return tuple(out)


def check_aggregate(aggregate: str, quantile: float, weights: Sequence[float],
                    where: str = "[trace]") -> None:
    """ConfigError unless ``aggregate`` is known, ``quantile`` in [0, 1], and the weights
    are all equal for ``max`` and ``quantile`` (weights belong to the mean)."""
    if aggregate not in AGGREGATES:
        raise ConfigError(f"{where} aggregate must be one of {', '.join(AGGREGATES)}, got "
                          f"{aggregate!r}")
    q = _finite(quantile, "quantile", where)
    if not 0.0 <= q <= 1.0:
        raise ConfigError(f"{where} quantile must be in [0, 1], got {quantile!r}")
    if aggregate != "mean" and len(set(weights)) > 1:
        raise ConfigError(f"{where} weights apply to aggregate = \"mean\" only, not "
                          f"{aggregate!r}: remove them or use the mean")


def aggregate_values(values: Sequence[float] | np.ndarray, weights: Sequence[float] | None = None,
                     how: str = DEFAULT_AGGREGATE, quantile: float = DEFAULT_QUANTILE
                     ) -> np.ndarray | float:
    """Combine per-trace values (axis 0; any trailing shape, e.g. indicator tables).

    ``mean``: ``sum_i w_i v_i / sum_i w_i`` (weights default 1); ``max``: the largest;
    ``quantile``: numpy's default linear interpolation between order statistics
    (``numpy.quantile(method="linear")``, definition 7 of Hyndman & Fan 1996, "Sample
    quantiles in statistical packages", as numpy's documentation lists them: with n traces
    the sorted value at position ``q (n - 1)``, interpolated; q = 1 is the max, q = 0.5 of 3
    traces the median). NaN propagates.
    """
    v = np.asarray(values, dtype=float)
    if how == "mean":
        w = np.ones(len(v)) if weights is None else np.asarray(weights, dtype=float)
        w = w.reshape((-1,) + (1,) * (v.ndim - 1))
        out = np.sum(w * v, axis=0) / float(np.sum(w))
    elif how == "max":
        out = np.max(v, axis=0)
    elif how == "quantile":
        out = np.quantile(v, quantile, axis=0)
    else:
        raise ConfigError(f"aggregate must be one of {', '.join(AGGREGATES)}, got {how!r}")
    return float(out) if np.ndim(out) == 0 else out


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
    :data:`mcatune.evaluation.vestibular.VESTIBULAR_MODEL`, built here, on the coordinator, if missing,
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
            from mcatune.builder import ensure_fmu
            from mcatune.evaluation.vestibular import VESTIBULAR_MODEL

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


@dataclass
class EvaluationResult:
    """Signals, per-DoF indicators, fidelity, fitness and workspace use of one evaluation.

    ``fidelity`` is the indicators' combination alone; ``fitness`` what the optimizer
    minimises (fidelity + OMCT terms, then the workspace rule of ``setup.workspace``).
    """

    parameters: dict[str, float]
    time_s: np.ndarray
    vehicle: np.ndarray  # (n, 6) MOTION order
    felt: np.ndarray  # (n, 6) MOTION order
    commanded_pose: np.ndarray  # (n, 6) POSE order
    actual_pose: np.ndarray  # (n, 6) POSE order
    washout_extra: np.ndarray  # (n, 5) WASHOUT_EXTRA order
    actuator_length_m: np.ndarray  # (n, N)
    actuator_velocity_m_s: np.ndarray  # (n, N)
    limit_time_s: np.ndarray  # (N,) time at a limit per actuator as the platform reports it
    indicators: pd.DataFrame  # rows DoF, columns metric
    fidelity: float
    fitness: float
    workspace_use: WorkspaceUse
    timings_s: dict[str, float]
    unproduced_dofs: tuple[str, ...] = ()
    omct_penalty: float | None = None
    trace_label: str = ""
    comparison: str = "felt"
    """What the indicators compared: "felt" (vehicle vs felt) or "perceived" (both through
    the vestibular models; ``FitnessSpec.compare``)."""
    perceived_vehicle: np.ndarray | None = None  # (n, 6) MOTION order, "perceived" only
    perceived_felt: np.ndarray | None = None  # (n, 6) MOTION order, "perceived" only
    false_cue_use: FalseCueUse | None = None
    """The false cues felt (:mod:`mcatune.evaluation.cues`), as the fitness saw them."""
    constraint_violation: float = 0.0
    """The sum of the violations of the rules in constraint mode (0: feasible)."""
    envelope: EnvelopeCertificate | None = None
    """The set's envelope certificate (``[envelope]``; one per set, the same on every
    trace)."""

    @property
    def compared(self) -> tuple[np.ndarray, np.ndarray]:
        """The two (n, 6) signals the indicators compared: (vehicle, felt), or their
        perceived versions with ``comparison = "perceived"``."""
        if self.comparison == "perceived":
            return self.perceived_vehicle, self.perceived_felt
        return self.vehicle, self.felt

    @property
    def stroke_fraction(self) -> np.ndarray:
        """(N,) peak |l - l_mid| / half stroke (``workspace_use.stroke_fraction``)."""
        return self.workspace_use.stroke_fraction

    @property
    def peak_stroke_fraction(self) -> float:
        return self.workspace_use.peak_stroke_fraction

    def signals(self) -> pd.DataFrame:
        """Vehicle, felt (and, with ``comparison = "perceived"``, their perceived versions
        ``perceived_vehicle_*``, ``perceived_felt_*``), commanded and actual signals as one
        table (columns prefixed)."""
        cols = {"time": self.time_s}
        for i, name in enumerate(MOTION):
            cols[f"vehicle_{name}"] = self.vehicle[:, i]
            cols[f"felt_{name}"] = self.felt[:, i]
        if self.perceived_vehicle is not None and self.perceived_felt is not None:
            for i, name in enumerate(MOTION):
                cols[f"perceived_vehicle_{name}"] = self.perceived_vehicle[:, i]
                cols[f"perceived_felt_{name}"] = self.perceived_felt[:, i]
        for i, name in enumerate(POSE):
            cols[f"cmd_{name}"] = self.commanded_pose[:, i]
            cols[f"actual_{name}"] = self.actual_pose[:, i]
        for i, name in enumerate(WASHOUT_EXTRA):
            cols[f"washout_{name}"] = self.washout_extra[:, i]
        for i in range(self.actuator_length_m.shape[1]):
            cols[f"l_{i + 1}"] = self.actuator_length_m[:, i]
        return pd.DataFrame(cols)

    def workspace(self) -> pd.DataFrame:
        """Per actuator: peak stroke fraction, time at a stroke end (from the recorded
        lengths, ``workspace_use``), peak velocity fraction, and the time at a limit the
        platform itself reports (its ``limit_time_i`` outputs, NaN when it has none)."""
        use = self.workspace_use
        n = len(use.stroke_fraction)
        reported = np.asarray(self.limit_time_s, dtype=float)
        return pd.DataFrame(
            {"stroke_fraction": use.stroke_fraction,
             "limit_time_s": use.limit_time_per_actuator_s,
             "velocity_fraction": use.velocity_fraction,
             "reported_limit_time_s": reported if reported.shape == (n,) else np.nan},
            index=pd.Index([f"actuator {i + 1}" for i in range(n)], name="actuator"),
        )

    def record(self) -> dict[str, float]:
        """The figures a run records for this trace: fidelity, the workspace figures and
        the indicator cells ("<dof>.<metric>"), as one flat dict."""
        out = {"fidelity": float(self.fidelity), **self.workspace_use.to_record()}
        if self.false_cue_use is not None:
            out.update(self.false_cue_use.to_record())
        for dof, row in self.indicators.iterrows():
            for metric, value in row.items():
                out[f"{dof}.{metric}"] = float(value)
        return out

    def plot(self, limits: WorkspaceLimits | None = None):
        """Felt vs vehicle per DoF, pose and actuator lengths on one figure
        (:func:`mcatune.report.result_view.plot_result`; ``limits``: the platform's, e.g.
        ``Evaluator.workspace_limits``, to draw the stroke ends)."""
        from mcatune.report.result_view import plot_result

        return plot_result(self, limits)

    def _repr_html_(self) -> str:
        from mcatune.report.result_view import result_html

        return result_html(self)


@dataclass
class MultiTraceResult:
    """One parameter set over several traces: each trace's :class:`EvaluationResult` and
    their combination (module docstring; ``docs/multitrace.md``).

    ``fidelity``, ``indicators`` and ``workspace_use`` are the aggregates; ``fitness`` what
    the optimizer minimises; ``results`` by trace label, in the setup's order.
    """

    parameters: dict[str, float]
    results: dict[str, EvaluationResult]
    weights: dict[str, float]
    aggregate: str
    quantile: float
    fidelity: float
    fitness: float
    indicators: pd.DataFrame
    workspace_use: WorkspaceUse
    timings_s: dict[str, float]
    omct_penalty: float | None = None
    false_cue_use: FalseCueUse | None = None
    """Every trace's false cues, against the allowance per trace (:mod:`mcatune.evaluation.cues`)."""
    constraint_violation: float = 0.0
    """The sum of the violations of the rules in constraint mode (0: feasible)."""
    envelope: EnvelopeCertificate | None = None
    """The set's envelope certificate (``[envelope]``)."""

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(self.results)

    @property
    def unproduced_dofs(self) -> tuple[str, ...]:
        first = next(iter(self.results.values()))
        return first.unproduced_dofs

    @property
    def per_trace(self) -> dict[str, dict[str, float]]:
        """Per trace label, the figures recorded for it (:meth:`EvaluationResult.record`):
        what a run writes as the ``<label>.<figure>`` columns."""
        return {label: r.record() for label, r in self.results.items()}

    def table(self) -> pd.DataFrame:
        """One row per trace (and the aggregate last): weight, fidelity, fitness on its own,
        workspace violation, feasible, time at a limit, peak stroke and velocity fractions."""
        rows = {}
        for label, r in self.results.items():
            u = r.workspace_use
            rows[label] = [self.weights[label], r.fidelity, r.fitness, u.violation,
                           u.feasible, u.limit_time_s, u.peak_stroke_fraction,
                           u.peak_velocity_fraction]
        u = self.workspace_use
        rows[f"({self.aggregate_name})"] = [math.nan, self.fidelity, self.fitness,
                                            u.violation, u.feasible, u.limit_time_s,
                                            u.peak_stroke_fraction, u.peak_velocity_fraction]
        return pd.DataFrame.from_dict(
            rows, orient="index",
            columns=["weight", "fidelity", "fitness", "workspace_violation", "feasible",
                     "limit_time_s", "peak_stroke_fraction", "peak_velocity_fraction"])

    @property
    def aggregate_name(self) -> str:
        """``mean``, ``max`` or ``quantile 0.9``."""
        return f"quantile {self.quantile:g}" if self.aggregate == "quantile" else self.aggregate

    def _repr_html_(self) -> str:
        return self.table().to_html(float_format=lambda v: f"{v:.4g}")


SETTABLE_VARIABILITIES = ("fixed", "tunable")


def check_platform_parameters(variables: Mapping[str, object], values: Mapping[str, float],
                              fmu_name: str, where: str = "[platform] parameters"
                              ) -> dict[str, float]:
    """``values`` as floats if each names a settable Real parameter of the platform FMU
    (causality ``parameter``; its ``variables`` by name, fmpy's) and lies inside its
    declared range; else one ConfigError naming the key and the FMU. ``solver_step_s`` is
    refused here: it is ``[platform] solver_step_s``."""
    settable = [n for n, v in variables.items()
                if getattr(v, "causality", None) == "parameter"
                and getattr(v, "variability", None) in SETTABLE_VARIABILITIES
                and getattr(v, "type", "Real") in ("Real", "Float64", "Float32")
                and n != "solver_step_s"]
    out: dict[str, float] = {}
    for name, value in values.items():
        if name == "solver_step_s":
            raise ConfigError(f"{where}: solver_step_s is set by [platform] solver_step_s, "
                              "not here")
        if name not in settable:
            import difflib

            close = difflib.get_close_matches(name, settable)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ConfigError(f"{where}: {name!r} is not a parameter of {fmu_name}{hint}; "
                              f"its parameters: {', '.join(settable) or 'none'}")
        v = _finite(value, name, where)
        lo, hi = declared_range(variables[name])
        if not lo <= v <= hi:
            raise ConfigError(f"{where}: {name} = {v:g} is outside its declared range "
                              f"[{lo:g}, {hi:g}] ({fmu_name})")
        out[name] = v
    return out


def _bound(value: object, default: float) -> float:
    return default if value in (None, "") else float(value)  # type: ignore[arg-type]


def declared_range(variable: object) -> tuple[float, float]:
    """A model variable's declared [min, max] (fmpy's; -inf/inf where it declares none)."""
    return (_bound(getattr(variable, "min", None), -math.inf),
            _bound(getattr(variable, "max", None), math.inf))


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
               envelope: EnvelopeCertificate | None = None) -> tuple[float, float]:
    """(penalty, constraint violation) of the workspace and false-cue rules, each a
    penalty, a constraint or off (``[workspace]``, ``[false_cues]``); the envelope
    certificate's violation is part of the workspace rule (its mode, its weight)."""
    penalty, violation = setup.workspace.terms(use)
    if envelope is not None and envelope.violation > 0:
        if setup.workspace.mode == "constraint":
            violation += envelope.violation
        elif setup.workspace.mode == "penalty":
            penalty += setup.workspace.weight * envelope.violation
    if cues is not None:
        cue_penalty, cue_violation = setup.false_cues.fitness_term(cues)
        penalty, violation = penalty + cue_penalty, violation + cue_violation
    return penalty, violation


def set_fitness(setup: EvaluationSetup, objective: float, use: WorkspaceUse,
                cues: FalseCueUse | None, envelope: EnvelopeCertificate | None = None
                ) -> tuple[float, float]:
    """(what the optimizer minimises, the summed constraint violation): ``objective``
    (fidelity and OMCT terms) with the rules of :func:`combined_terms`
    (:func:`mcatune.evaluation.workspace.constrained_fitness`: a set violating a constraint ranks
    behind every set violating none)."""
    penalty, violation = combined_terms(setup, use, cues, envelope)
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
    value, violation = set_fitness(setup, with_omct(setup, fidelity, penalty), use, cues,
                                   results[0].envelope)
    return fidelity, float(value), use, cues, violation

class Evaluator:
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
            from mcatune.frequency import load_criteria, washout_defaults, washout_linear_model

            self._omct = (load_criteria(setup.omct_criteria), washout_defaults(setup.washout_fmu))
            try:  # fail here, once, rather than on every evaluation
                washout_linear_model(defaults=self._omct[1])
            except McatuneError as exc:
                self.close()
                raise ConfigError(f"[frequency] OMCT in the fitness needs the washout's linear "
                                  f"model, and {setup.washout_fmu.name} has none: {exc}") from exc
        self._perceiver = None
        self._perceived_vehicle: dict[str, np.ndarray] = {}
        """The trace's perceived motion by label, computed once (option B)."""
        if setup.fitness.compare == "perceived":
            try:
                for replay in self._replays.values():
                    self._vehicle_perceived(replay)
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
                raise ConfigError(f"washout parameter {name} = {value!r} is outside its "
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
            from mcatune.evaluation.envelope import EnvelopeCertifier

            self._certifier = EnvelopeCertifier(dataclasses.replace(self.setup, envelope=None),
                                                self.setup.envelope)
        return self._certifier.bound(params)

    def confirm_certificate(self, params: Mapping[str, float]) -> EnvelopeCertificate | None:
        """The certificate with its worst-case input simulated through the FMUs."""
        if self.certificate(params) is None:
            return None
        return self._certifier.confirm(self._all_parameters(params))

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
        first = next(iter(results.values())).indicators
        cells = aggregate_values(np.stack([r.indicators.to_numpy(dtype=float)
                                           for r in results.values()]), w, how, q)
        timings: dict[str, float] = {}
        for r in results.values():
            for k, v in r.timings_s.items():
                timings[k] = timings.get(k, 0.0) + v
        return MultiTraceResult(
            parameters=all_params, results=results, weights=weights, aggregate=how,
            quantile=q, fidelity=float(fidelity), fitness=float(value),
            indicators=pd.DataFrame(cells, index=first.index, columns=first.columns),
            workspace_use=use, timings_s=timings, omct_penalty=penalty,
            false_cue_use=cues, constraint_violation=violation, envelope=certificate)

    def _run(self, all_params: dict[str, float], replay: _Replay, fitness: FitnessSpec | None,
             penalty: float | None, certificate: EnvelopeCertificate | None = None
             ) -> EvaluationResult:
        setup = self.setup
        time_s, inputs = replay.time, replay.inputs
        t0 = time.perf_counter()
        first = dict(zip(WASHOUT_INPUTS, inputs[0], strict=True))
        self.washout.reset_and_initialize(all_params, first, float(time_s[0]))
        washout_record, rec = self.binding.run(self.washout, self.platform, time_s, inputs,
                                               WASHOUT_INPUTS, self._wrec,
                                               self._platform_parameters, self._engine)
        t1 = time.perf_counter()
        felt = felt_motion(time_s, rec.pose, setup.head_offset_m)
        t2 = time.perf_counter()
        spec = fitness or setup.fitness
        timings = {"fmu_stepping": t1 - t0, "kinematics": t2 - t1}
        perceived_vehicle = perceived_felt = None
        compared = (inputs, felt)
        if spec.compare == "perceived":
            perceived_vehicle = self._vehicle_perceived(replay)
            perceived_felt = self._perceiver_instance().perceive(time_s, felt, self._engine)
            compared = (perceived_vehicle, perceived_felt)
            now = time.perf_counter()
            timings["perception"] = now - t2
            t2 = now
        table = spec.table(compared[0], compared[1], replay.trace.dt_s)
        fidelity = spec.combine(table)
        t3 = time.perf_counter()
        use = measure(time_s, self.workspace_limits, setup.workspace,
                      length_m=rec.length_m, velocity_m_s=rec.velocity_m_s,
                      reported_limit_time_s=rec.limit_time_s, pose=rec.pose,
                      limit_flag=rec.limit_flag)
        cues = FalseCueUse((false_cues(time_s, inputs, felt, spec.thresholds),),
                           setup.false_cues.allowed_s)
        value, violation = set_fitness(setup, self._with_omct(fidelity, penalty), use, cues,
                                       certificate)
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
        )

    def _perceiver_instance(self):
        """The vestibular FMU, loaded on first use (option B)."""
        if self._perceiver is None:
            from mcatune.evaluation.vestibular import Perceiver

            self._perceiver = Perceiver(self.setup.vestibular_fmu)
        return self._perceiver

    def _vehicle_perceived(self, replay: _Replay) -> np.ndarray:
        """The trace's perceived motion, computed once per trace and kept."""
        if replay.label not in self._perceived_vehicle:
            self._perceived_vehicle[replay.label] = self._perceiver_instance().perceive(
                replay.time, replay.inputs, self._engine)
        return self._perceived_vehicle[replay.label]

    def _omct_penalty(self, params: Mapping[str, float]) -> float:
        """Distance of the washout's OMCT points (python-control model, limits inactive)
        from the criteria ranges: 0 inside (``frequency.criteria_penalty``)."""
        from mcatune.frequency import criteria_penalty, omct_model

        criteria, defaults = self._omct
        genes = {k: v for k, v in params.items() if k in defaults and k != "solver_step_s"}
        return float(criteria_penalty(omct_model(genes, defaults=defaults), criteria))

    def close(self) -> None:
        self.washout.close()
        self.platform.close()
        if getattr(self, "_perceiver", None) is not None:
            self._perceiver.close()

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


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
    from mcatune.builder import ensure_fmu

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
