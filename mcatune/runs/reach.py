"""Does ``[search] free`` reach the channels the tuned set violates?

A run whose best set stays infeasible (or whose verdict flags the end stops, the stroke or a
false cue) may simply have no free parameter on the path that causes it: the optimizer
cannot mend a channel it is not allowed to touch. This module says so, in three steps, each
from the run's own FMUs rather than from names:

1. **Which washout channels drive each violation** (:func:`attribute`): the tuned set is
   re-simulated with one vehicle channel (f_x .. w_z) held at rest at a time, in an isolated
   worker; a channel drives the violation when, without it, the violation is gone or at
   most half as large. False cues are measured with the ablated run's felt motion against
   the *original* vehicle motion (a cue the washout makes on its own stays a cue).
2. **Which parameters act on each channel** (:func:`parameter_channels`): the washout's
   linear model (:mod:`mcatune.frequency.linear`, the FMU's own equations) is linearised at
   the defaults, and again with each parameter moved by 5 % of its span; a parameter acts
   on channel ``u`` when the transfer from ``u`` to the commanded pose changes. Parameters
   with no linear effect at rest (tilt and rate limits, inactive there) are placed by the
   DoF-suffix convention (docs/conventions.md) only when every parameter the linear model
   does place agrees with that convention on this FMU; otherwise they are "cannot tell".
3. **What neither settles** (a vendor FMU without a linear model, names that do not follow
   the convention) is probed through the FMUs (:func:`probe`): on the trace with only the
   driving channel excited, each unplaced parameter moved by 5 % of its span from its tuned
   value; it acts when a pose DoF the channel drives moves by more than
   :data:`PROBE_RTOL` of its peak. Where that fails too the line says "cannot tell": no
   line ever says "no free parameter reaches it" on a guess.

Why re-simulation and not a parameter sensitivity of the violation alone: a finite
difference at an infeasible optimum says whether the free parameters move the violation,
not which channel would mend it; the channel ablation names the channel, and the linear
model names the parameters that would act on it (what the line proposes to free).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from mcatune.conventions import MOTION, POSE, REST_VALUES
from mcatune.errors import McatuneError
from mcatune.evaluation.cues import (
    FALSE_CUE_ALLOWED_S,
    FORCE_CUES,
    ROTATION_CUES,
    cue_thresholds,
    false_cues,
)
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.evaluation.isolated import default_timeout_s, run_isolated
from mcatune.evaluation.missing_cues import MissingCueSpec
from mcatune.fmu.instance import load_model_description
from mcatune.fmu.parameters import tunable_parameters
from mcatune.runs.tune import prepare
from mcatune.signals.traces import trace_from_arrays

CHANNEL_NAMES: dict[str, str] = {**FORCE_CUES, **{k: v[0] for k, v in ROTATION_CUES.items()}}
"""A washout input channel (MOTION name) -> the DoF it carries: sway, surge, heave, pitch,
roll, yaw (docs/conventions.md)."""

NO_MISSING_CUES = MissingCueSpec(mode="off")
"""The probes' evaluations measure the workspace and the false cues alone: no missing-cue
reference (a bisection per evaluator) is found for them."""

DRIVE_SHARE = 0.5
"""A channel drives a violation when, held at rest, the violation is at most this share of
what it is with every channel (or within its allowance)."""

STEP_SHARE = 0.05
"""The parameter step of the linear-model comparison: this share of the parameter's span."""

CHANGE_RTOL = 1e-6
"""A transfer counts as changed by a parameter when it moves by more than this, relative
to its own peak gain over the frequency grid (rounding is ~1e-12)."""

PROBE_RTOL = 1e-3
"""Through the FMUs, a parameter acts on a channel when moving it changes a pose DoF the
channel drives by more than this share of that DoF's peak (a step of :data:`STEP_SHARE`
of a span on the channel's own path moves it by percents)."""

DRIVEN_SHARE = 0.1
"""A pose DoF is driven by the channel when its peak is at least this share of the largest
of its kind (translation, rotation): the second-order couplings (the tilt's 1 - cos on
heave, ~mm against the sway's decimetres) are left out."""

OMEGA_RAD_S = np.logspace(-2, 2, 25)
"""The frequency grid of the comparison (0.01 .. 100 rad/s)."""

EXCITED_SHARE = 0.01
"""A vehicle channel is ablated when its peak |value - rest| exceeds this share of its
perception threshold (a channel that is flat cannot drive anything)."""

_SUFFIX = re.compile(r"_([xyz])$")


@dataclass(frozen=True)
class Violation:
    """One violated figure of the tuned set on one trace, and the channels that drive it."""

    key: str  # "limits", "stroke", or "cue:<MOTION name>"
    what: str  # for people: "end stops 0.23 s", "false sway cues 6.47 s", ...
    trace: str  # the trace's label ("" for a run's only trace)
    value: float
    allowed: float  # the figure up to which it would not be a violation
    without: dict[str, float] = field(default_factory=dict)  # channel -> value without it
    drivers: tuple[str, ...] = ()  # channels that drive it (MOTION names)
    joint: bool = False  # no single channel halves it: the drivers are the ones that help


@dataclass(frozen=True)
class ParameterChannels:
    """Which channels each washout parameter acts on (None: cannot tell), and how known."""

    channels: dict[str, frozenset[str] | None]
    how: str  # "linear model", "linear model and names", or why nothing is known
    effect: dict[tuple[str, str], float] = field(default_factory=dict)
    """(parameter, channel) -> the largest relative change of that channel's transfer to
    the pose for a step of :data:`STEP_SHARE` of the span (linear model only)."""

    def reaching(self, channel: str) -> list[str]:
        """The parameters known to act on ``channel``, the largest linear effect first (those
        placed by name last, in the FMU's order)."""
        names = [p for p, c in self.channels.items() if c is not None and channel in c]
        return sorted(names, key=lambda p: -self.effect.get((p, channel), 0.0))


# ------------------------------------------------------------------------------ parameters


def convention_channel(name: str, description: str = "") -> str | None:
    """The channel docs/conventions.md gives a parameter by its suffix: rotation
    parameters (their description says "about X/Y/Z") name the rotation axis, the others
    the specific-force axis; None without a DoF suffix."""
    m = _SUFFIX.search(name)
    if m is None:
        return None
    return ("w_" if "about " in description.lower() else "f_") + m.group(1)


def parameter_channels(washout_fmu: Path | str, parameters: Sequence[Any]) -> ParameterChannels:
    """The channels each of ``parameters`` (:class:`~mcatune.fmu.parameters.Parameter`,
    every tunable one of the washout) acts on, from the FMU's linear model at the
    defaults (see the module docstring); "cannot tell" (None) for all when the FMU has no
    linear model or it cannot be linearised there."""
    # lazy: +0.06 s CPU on import (casadi): only when a violation is to be explained
    from mcatune.frequency.linear import frequency_response, linear_model

    defaults = {p.name: float(p.default) for p in parameters}
    try:
        base = linear_model(washout_fmu, defaults)
    except McatuneError as exc:
        return ParameterChannels({p.name: None for p in parameters},
                                 f"cannot tell: the washout's linear model is not available "
                                 f"({str(exc).splitlines()[0][:160]})")
    outs = [i for i, n in enumerate(base.output_labels) if n in POSE]
    ins = {n: i for i, n in enumerate(base.input_labels) if n in MOTION}
    h0 = frequency_response(base, OMEGA_RAD_S)[:, outs, :]
    linear: dict[str, frozenset[str]] = {}
    effect: dict[tuple[str, str], float] = {}
    for p in parameters:
        step = STEP_SHARE * (p.upper - p.lower)
        value = p.default + step if p.default + step <= p.upper else p.default - step
        try:
            h1 = frequency_response(linear_model(washout_fmu, {**defaults, p.name: value}),
                                    OMEGA_RAD_S)[:, outs, :]
        except McatuneError:
            continue  # e.g. a limit at its kink there: placed by name, if at all
        scale = np.maximum(np.abs(h0).max(axis=0), np.abs(h1).max(axis=0))  # (out, in)
        change = np.abs(h1 - h0).max(axis=0) / np.where(scale > 0, scale, np.inf)
        linear[p.name] = frozenset(n for n, j in ins.items() if change[:, j].max() > CHANGE_RTOL)
        effect.update({(p.name, n): float(change[:, j].max()) for n, j in ins.items()})
    placed = {p.name: convention_channel(p.name, p.description) for p in parameters}
    checked = [n for n, c in linear.items() if c and placed[n] is not None]
    agrees = bool(checked) and all(placed[n] in linear[n] for n in checked)
    channels: dict[str, frozenset[str] | None] = {}
    for p in parameters:
        c = linear.get(p.name)
        if c:
            channels[p.name] = c
        elif agrees and placed[p.name] is not None:
            channels[p.name] = frozenset({placed[p.name]})
        else:
            channels[p.name] = None
    how = ("the washout's linear model" + ("; the limits (no effect at rest) by the DoF suffix "
                                           "the others follow" if agrees else ""))
    return ParameterChannels(channels, how, effect)


# ------------------------------------------------------------------------------ channels


def excited_channels(vehicle: np.ndarray, thresholds: Mapping[str, float] | None) -> list[str]:
    """The vehicle channels worth holding at rest (peak |value - rest| above
    :data:`EXCITED_SHARE` of the perception threshold)."""
    th = cue_thresholds(thresholds)
    out = []
    for j, dof in enumerate(MOTION):
        peak = float(np.max(np.abs(vehicle[:, j] - REST_VALUES.get(dof, 0.0))))
        if peak > EXCITED_SHARE * th.get(dof, 0.0) and peak > 0:
            out.append(dof)
    return out


def _measures(result: Any, vehicle: np.ndarray, thresholds: Mapping[str, float] | None
              ) -> dict[str, float]:
    """The violation figures of one evaluation: time at a limit, peak stroke, false-cue
    time per channel (the felt motion of ``result`` against ``vehicle``)."""
    use = result.workspace_use
    out = {"limits": float(use.limit_time_s), "stroke": float(use.peak_stroke_fraction),
           "velocity": float(use.peak_velocity_fraction)}
    out.update({f"pose:{dof}": float(v) for dof, v in use.pose_fraction.items()})
    cues = false_cues(result.time_s, vehicle, result.felt, thresholds,
                      getattr(result, "washout_extra", None))
    out.update({f"cue:{dof}": float(c.duration_s) for dof, c in cues.items()})
    return out


@dataclass(frozen=True, eq=False)
class _Ablation:
    """The tuned set on each trace with each excited channel held at rest (a worker task:
    picklable, the FMUs loaded in the worker; hashed by identity: it holds arrays)."""

    setup: EvaluationSetup
    params: tuple[tuple[str, float], ...]
    traces: tuple[tuple[str, np.ndarray, np.ndarray, tuple[str, ...]], ...]
    thresholds: tuple[tuple[str, float], ...]

    def load(self) -> Any:
        return self

    def __call__(self, x: np.ndarray) -> dict[str, dict[str, dict[str, float]]]:
        th, params = dict(self.thresholds), dict(self.params)
        out: dict[str, dict[str, dict[str, float]]] = {}
        for label, time_s, motion, channels in self.traces:
            one = replace(self.setup, traces=(), envelope=None, missing_cues=NO_MISSING_CUES)
            per: dict[str, dict[str, float]] = {}
            for dof in channels:
                m = np.array(motion, dtype=float)
                m[:, MOTION.index(dof)] = REST_VALUES.get(dof, 0.0)
                with Evaluator(one, trace=trace_from_arrays(time_s, m, label or "trace"),
                               quiet=True) as ev:
                    per[dof] = _measures(ev.evaluate(params), motion, th)
            out[label] = per
        return out

    def close(self) -> None:
        pass


def attribute(setup: EvaluationSetup, tuned: Mapping[str, float],
              violated: Sequence[tuple[Violation, Any]],
              thresholds: Mapping[str, float] | None) -> list[Violation]:
    """Each violation with the channels that drive it. ``violated``: (the violation, the
    trace it is on: a :class:`~mcatune.signals.traces.Trace` as replayed). Raises
    McatuneError when the worker fails (the caller says it cannot tell)."""
    traces: dict[str, Any] = {}
    for v, trace in violated:
        traces.setdefault(v.trace, trace)
    jobs = []
    for label, trace in traces.items():
        chans = tuple(excited_channels(trace.motion, thresholds))
        jobs.append((label, np.asarray(trace.time_s), np.asarray(trace.motion), chans))
    duration_s = sum(float(t.duration_s) * max(1, len(j[3]))
                     for t, j in zip(traces.values(), jobs, strict=True))
    spec = _Ablation(setup, tuple(sorted(tuned.items())), tuple(jobs),
                     tuple(sorted(cue_thresholds(thresholds).items())))
    result = run_isolated(spec, timeout_s=3 * default_timeout_s(duration_s))
    if result.error is not None:
        raise McatuneError(f"the channel check failed ({result.failure}): {result.error}")
    out = []
    for v, _ in violated:
        per = result.value.get(v.trace, {})
        without = {dof: m[v.key] for dof, m in per.items()}
        allowed = v.allowed
        drivers = tuple(d for d, x in without.items()
                        if x <= allowed or x <= DRIVE_SHARE * v.value)
        joint = False
        if not drivers:  # several channels together: name those whose removal helps most
            helped = {d: x for d, x in without.items() if x < 0.9 * v.value}
            drivers, joint = tuple(sorted(helped, key=helped.__getitem__)), True
        out.append(replace(v, without=without, drivers=drivers, joint=joint))
    return out



@dataclass(frozen=True, eq=False)
class _Probe:
    """Finite differences through the FMUs (a worker task): on one trace with only
    ``channel`` excited, the tuned set and each parameter moved to its probe value; the
    largest change of the commanded pose relative to that pose DoF's peak, per parameter."""

    setup: EvaluationSetup
    params: tuple[tuple[str, float], ...]
    time_s: np.ndarray
    motion: np.ndarray
    channel: str
    moved: tuple[tuple[str, float], ...]  # (parameter, probe value)

    def load(self) -> Any:
        return self

    def __call__(self, x: np.ndarray) -> dict[str, float]:
        m = np.tile([REST_VALUES.get(dof, 0.0) for dof in MOTION], (len(self.time_s), 1))
        j = MOTION.index(self.channel)
        m[:, j] = np.asarray(self.motion)[:, j]
        one = replace(self.setup, traces=(), envelope=None, missing_cues=NO_MISSING_CUES)
        params = dict(self.params)
        with Evaluator(one, trace=trace_from_arrays(self.time_s, m, "probe"), quiet=True) as ev:
            pose0 = ev.evaluate(params).commanded_pose
            # the pose DoFs the channel drives (a peak of at least DRIVEN_SHARE of the largest
            # of its kind, translation or rotation), each against its own peak
            peak = np.abs(pose0).max(axis=0)
            group = np.repeat([peak[:3].max(), peak[3:].max()], 3)
            driven = (peak > 0) & (peak >= DRIVEN_SHARE * group)
            scale = np.where(driven, peak, np.inf)
            return {p: float(np.max(np.abs(ev.evaluate({**params, p: v}).commanded_pose
                                           - pose0) / scale)) for p, v in self.moved}

    def close(self) -> None:
        pass


def probe(setup: EvaluationSetup, tuned: Mapping[str, float], trace: Any, channel: str,
          parameters: Sequence[Any]) -> dict[str, bool]:
    """Whether each of ``parameters``, moved by :data:`STEP_SHARE` of its span from its
    tuned value (or default), changes the commanded pose the tuned set gives on ``trace``
    with only ``channel`` excited by more than :data:`PROBE_RTOL`: finite differences
    through the FMUs, for a washout whose linear model cannot place them. Raises
    McatuneError when the worker fails."""
    moved = []
    for p in parameters:
        v = float(tuned.get(p.name, p.default))
        step = STEP_SHARE * (p.upper - p.lower)
        moved.append((p.name, v + step if v + step <= p.upper else v - step))
    spec = _Probe(setup, tuple(sorted(tuned.items())), np.asarray(trace.time_s),
                  np.asarray(trace.motion), channel, tuple(moved))
    result = run_isolated(spec, timeout_s=3 * default_timeout_s(
        float(trace.duration_s) * (1 + len(moved))))
    if result.error is not None:
        raise McatuneError(f"the parameter probe failed ({result.failure}): {result.error}")
    return {p: change > PROBE_RTOL for p, change in result.value.items()}


# ------------------------------------------------------------------------------ a run


@dataclass(frozen=True)
class Finding:
    """What :func:`explain` found: a verdict line's level ("amber": a violated channel no
    free parameter reaches; "grey": cannot tell), its text and figures."""

    level: str
    text: str
    figures: dict[str, float] = field(default_factory=dict)


def _s(v: float) -> str:
    return "0 s" if v == 0 else f"{v:.3g} s"


def _figure(key: str, v: float) -> str:
    if key == "stroke":
        return f"{100 * v:.0f} % of the half stroke"
    if key == "velocity" or key.startswith("pose:"):
        return f"{100 * v:.0f} % of the limit"
    return _s(v)


def violations(d: Any) -> list[tuple[Violation, Any]]:
    """The tuned set's violated figures in a collected run (:class:`~mcatune.runs.results.
    ReportData`), each with the trace it is on: time at a limit (> 0), peak stroke (above
    ``max_stroke_fraction``, where no end stop already says it), peak actuator velocity
    (above ``max_velocity_fraction``), each pose DoF with a limit (above
    ``max_stroke_fraction`` of it), false-cue time per channel (above the verdict's green
    limit, or the objective's allowance in constraint mode)."""
    rows = [(t.label, t.trace, t.after) for t in d.per_trace] if len(d.per_trace) > 1 \
        else [("", d.trace, d.after)]
    ws, fc = d.config.workspace, d.config.false_cues
    allowed_cue = FALSE_CUE_ALLOWED_S
    if fc.mode == "constraint":
        allowed_cue = min(allowed_cue, float(fc.allowed_s))
    th = d.config.fitness.thresholds
    out: list[tuple[Violation, Any]] = []
    for label, trace, after in rows:
        use = after.workspace_use
        on = f" on {label}" if label else ""
        if use.measured and use.limit_time_s > 0:
            out.append((Violation("limits", f"the end stops{on}", label,
                                  float(use.limit_time_s), 0.0), trace))
        elif math.isfinite(use.peak_stroke_fraction) \
                and use.peak_stroke_fraction > ws.max_stroke_fraction:
            out.append((Violation("stroke", f"the peak stroke{on}", label,
                                  float(use.peak_stroke_fraction),
                                  float(ws.max_stroke_fraction)), trace))
        if math.isfinite(use.peak_velocity_fraction) \
                and use.peak_velocity_fraction > ws.max_velocity_fraction:
            out.append((Violation("velocity", f"the actuator velocity{on}", label,
                                  float(use.peak_velocity_fraction),
                                  float(ws.max_velocity_fraction)), trace))
        for dof, frac in use.pose_fraction.items():
            if math.isfinite(frac) and frac > ws.max_stroke_fraction:
                out.append((Violation(f"pose:{dof}", f"the {dof} pose limit{on}", label,
                                      float(frac), float(ws.max_stroke_fraction)), trace))
        for dof, c in false_cues(after.time_s, after.vehicle, after.felt, th,
                                 getattr(after, "washout_extra", None)).items():
            if c.duration_s > allowed_cue:
                out.append((Violation(f"cue:{dof}", f"the false {CHANNEL_NAMES[dof]} cues{on}",
                                      label, float(c.duration_s), allowed_cue), trace))
    return out


def explain(d: Any, setup: EvaluationSetup, parameters: Sequence[Any]) -> Finding | None:
    """The reach line of a collected run: None when nothing is violated or every channel
    that drives a violation has a free parameter on its path. ``setup``: the run's
    evaluation setup; ``parameters``: every tunable parameter of its washout."""
    found = violations(d)
    if not found:
        return None
    th = d.config.fitness.thresholds
    what = ", ".join(f"{v.what} ({_figure(v.key, v.value)})" for v, _ in found)
    try:
        attributed = attribute(setup, d.tuned_params, found, th)
    except McatuneError as exc:
        return Finding("grey", f"cannot tell which channel drives {what}: {exc}")
    free = list(d.config.free) if d.config.free is not None else [p.name for p in parameters]
    pc = parameter_channels(setup.washout_fmu, parameters)
    drivers: dict[str, list[Violation]] = {}
    for v in attributed:
        for c in v.drivers:
            drivers.setdefault(c, []).append(v)
    unattributed = [v for v in attributed if not v.drivers]
    traces = {v.trace: t for v, t in found}
    by_name = {p.name: p for p in parameters}
    lines, unreached, unknown = [], 0, 0
    for c, vs in drivers.items():
        known = [p for p in free if (pc.channels.get(p) or frozenset()) >= {c}]
        if known:
            continue
        cannot = [p for p in free if pc.channels.get(p, None) is None]
        how, propose = f"placed by {pc.how}", pc.reaching(c)
        if cannot:  # what the linear model and the names cannot settle: through the FMUs
            unplaced = [p for p in parameters if pc.channels.get(p.name) is None]
            try:
                acts = probe(setup, d.tuned_params, traces[vs[0].trace], c, unplaced)
            except McatuneError:
                acts = {}
            if acts:
                reached = [p for p in cannot if acts.get(p)]
                if reached:
                    continue
                cannot = [p for p in cannot if p not in acts]
                how = (f"probed through the FMUs on {vs[0].trace or 'the trace'} with {c} "
                       f"alone, each parameter moved by {STEP_SHARE:.0%} of its span"
                       + ("" if len(unplaced) == len(parameters)
                          else f"; the others placed by {pc.how}"))
                propose = [*propose, *(p for p in by_name if acts.get(p) and p not in propose)]
        name = f"{CHANNEL_NAMES[c]} ({c})"
        drives = ", ".join(
            f"{v.what} ({_figure(v.key, v.value)}; {_figure(v.key, v.without[c])} with {c} at "
            f"rest{', together with other channels' if v.joint else ''})" for v in vs)
        if cannot:
            unknown += 1
            lines.append(f"cannot tell whether [search] free reaches {name}, which drives "
                         f"{drives} ({pc.how}; not placed: {', '.join(cannot)})")
            continue
        unreached += 1
        lines.append(f"no parameter in [search] free acts on {name}, which drives {drives} "
                     f"({how})"
                     + (f": free one of {', '.join(propose)} to act on {CHANNEL_NAMES[c]}"
                        if propose else ": no parameter of this washout acts on it"))
    if unattributed and (unreached or unknown):
        lines.append("no channel held at rest reduces " + ", ".join(
            f"{v.what} ({_figure(v.key, v.value)})" for v in unattributed))
    if not lines:
        return None
    return Finding("amber" if unreached else "grey", "; ".join(lines),
                   {"unreached_channels": float(unreached), "unknown_channels": float(unknown),
                    "violations": float(len(found))})


def reach_finding(d: Any) -> Finding | None:
    """:func:`explain` of a collected run, computed once per ``d`` (the verdict of a run and
    its report read the same data): the run's setup and the washout's tunable parameters
    are read here. None when nothing is violated."""
    cached = getattr(d, "_reach_finding", _UNSET)
    if cached is not _UNSET:
        return cached
    found = None
    if violations(d):
        setup, _ = prepare(d.config)
        parameters = tunable_parameters(load_model_description(setup.washout_fmu))
        found = explain(d, setup, parameters)
    try:
        d._reach_finding = found
    except AttributeError:  # a frozen or slotted stand-in: computed again next time
        pass
    return found


_UNSET = object()
