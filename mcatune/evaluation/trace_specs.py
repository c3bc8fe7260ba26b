"""The traces an evaluation replays (:class:`TraceSpec`: a file, its import mapping, a time
window, a fade-in, a weight; labels that prefix record columns), the names of the
washout's inputs and outputs, and how per-trace figures combine (:func:`aggregate_values`)."""


from __future__ import annotations

import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mcatune.conventions import MOTION, POSE
from mcatune.errors import ConfigError, TraceError
from mcatune.signals.importers import import_trace
from mcatune.signals.start import prepare_start
from mcatune.signals.traces import (
    MIN_SAMPLES,
    Trace,
    TraceWarning,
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


def finite_number(value: object, what: str, where: str) -> float:
    """``value`` as a float; a ConfigError naming ``where`` and ``what`` unless finite."""
    """``value`` as a float; a ConfigError naming ``where`` and ``what`` unless finite."""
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
        weight = finite_number(self.weight, "weight", where)
        if not weight > 0:
            raise ConfigError(f"{where}: weight must be > 0, got {self.weight!r}")
        for key in ("start_s", "end_s"):
            value = getattr(self, key)
            if value is not None:
                object.__setattr__(self, key, finite_number(value, key, where))
        if self.start_s is not None and self.end_s is not None \
                and not self.start_s < self.end_s:
            raise ConfigError(f"{where}: start_s ({self.start_s} s) must be before end_s "
                              f"({self.end_s} s)")
        fade = finite_number(self.fade_in_s, "fade_in_s", where)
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
    q = finite_number(quantile, "quantile", where)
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
