"""The verdict at the top of a report: can this tuned set go on a platform?

One line per check, each green, amber or red with the figure behind it (grey: could not be
checked, and why). The overall verdict is the worst line: green only when nothing is wrong.
The rules, as a person who has to put the set on a motion platform would judge it (the
tolerances are this project's choices, not published figures):

- **end stops**: red when the tuned set spends any time at a limit (an actuator on its
  end stop cannot move the platform: cues are lost and the motion jerks); the figure is
  the union over actuators (and the platform's limit flag and pose limits, where known);
  a run over several traces is checked on every tuning and validation trace, each named
  where it reaches a limit (and the stroke, velocity and pose lines take the worst trace);
- **peak stroke**: amber when the tuned set's peak stroke use exceeds the run's
  ``max_stroke_fraction`` (``[workspace]``);
- **actuator velocity**: red above the actuators' velocity rating, amber above the run's
  ``max_velocity_fraction`` or within 1 % of the limit (the servos saturate: the platform
  lags its command); grey where the limit is unknown;
- **pose limits** (platforms described in pose space): amber above
  ``max_stroke_fraction`` of a limit (time at a limit is in the end-stops line);
- **envelope** (only with ``[envelope]``): green "certified within the envelope" with the
  margin, red when the tuned set's worst case over every input inside the envelope reaches
  ``max_stroke_fraction`` (``docs/envelope.md``); the worst-case input simulated through
  the FMUs is quoted;
- **OMCT points in range**: amber when the tuned set has fewer OMCT points in range than
  the defaults, red when it has fewer than half as many; information only (grey) when the
  criteria are marked approximate or name no ``reference`` (the shipped ones are
  placeholders); grey when not computed (the reason is shown);
- **parameters at a bound**: amber when a tuned value lies within :data:`BOUND_TOLERANCE`
  of the search span from a bound (the optimum may lie outside the bounds);
- **still improving**: amber when an optimizer's best fitness improved by more than
  :data:`IMPROVING_RTOL` (relative) during the last :data:`TAIL_FRACTION` of its
  evaluations (a larger budget may help: the line names the ``mcatune continue`` command);
- **failed evaluations**: amber if any, red if most;
- **fidelity gain**: stated plainly (fidelity = the indicator combination alone), against
  the hand-scaled baseline (:mod:`mcatune.evaluation.baseline`: the defaults' scale factors
  times the largest factor that meets the workspace rule and any envelope) where the washout has
  scale factors: green from :data:`REQUIRED_GAIN` (25 %) of the baseline's distance to
  perfect removed, amber below ("not a real gain"); without a baseline amber when the
  tuned set is not better than the defaults. Amber too when one indicator cell carries
  most of the gain (more than half, and at least twice its equal share) on a channel
  nobody can feel (the vehicle's signal there below the perception threshold); on a
  channel the occupant feels the cell is named and the line stays green;
- **false rotation cues** and **false force cues** (:mod:`mcatune.evaluation.cues`, the definition
  the objective's ``[false_cues]`` rule uses too): the felt roll / pitch / yaw rate above
  the rotation threshold while the vehicle's own rate on that axis stays at or below it;
  the felt sway / surge / heave force above its threshold against the vehicle's force
  (opposite sign) or without one. The thresholds are the run's perception thresholds,
  else the defaults of :data:`mcatune.perception.PERCEPTION_THRESHOLDS`. Per axis and
  trace: green up to :data:`FALSE_CUE_AMBER_S` (0.5 s) in total, red when longer than
  :data:`FALSE_CUE_RED_SHARE` (25 %) of the trace with a peak above
  :data:`FALSE_CUE_RED_PEAK` (2) thresholds, amber between; each line gives the time, the
  share, the peak (and the tilt coordination's rate there) of the worst trace per axis,
  and the defaults' figures (``docs/false-cues.md``);
- **missing cues** (:mod:`mcatune.runs.verdict_cues`, the definition the objective's
  ``[missing_cues]`` rule uses too): a vehicle motion beyond its threshold for 0.5 s or
  more that the tuned set never lets the occupant feel, judged against the defaults'
  missed time + 0.5 s per axis and trace;
- **reproduced**: amber when re-evaluating the recorded best set does not reproduce its
  recorded fitness (the FMUs or the trace changed), or when the run is not finished;
- **what [search] free reaches** (only when something is violated and
  ``[search] free`` does not reach it, :mod:`mcatune.runs.reach`): amber when a channel
  that drives a violated end stop, stroke or false cue has no free parameter on its path
  (the line names the parameters that would act on it), grey when it cannot tell;
- **records** (only when something is wrong): amber when a record has damaged rows (a
  row cut short by a kill, left out: the report is built from the sound rows) or is empty
  (``docs/runs.md``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from mcatune.conventions import MOTION
from mcatune.evaluation.baseline import SCALE_MARK
from mcatune.evaluation.cues import (
    FALSE_CUE_ALLOWED_S,
    FORCE_CUES,
    ROTATION_CUES,
    FalseCue,
    false_cues_of,
)
from mcatune.evaluation.indicators import REST_VALUES
from mcatune.evaluation.workspace import combine
from mcatune.runs.reach import reach_finding
from mcatune.runs.verdict_cues import missing_cue_check, missing_cue_rows
from mcatune.runs.verdict_lines import (
    _RANK,
    AMBER,
    GREEN,
    GREY,
    RED,
    Check,
    Verdict,
    _motion,
    _pct,
    _s,
    fitness_text,
)

BOUND_TOLERANCE = 0.01
"""A tuned value within this fraction of the search span from a bound is 'at the bound'."""

TAIL_FRACTION = 0.2
"""The end of the budget examined for 'still improving': the last 20 % of evaluations."""

IMPROVING_RTOL = 1e-3
"""Relative improvement of the best fitness over the tail that counts as still improving."""

VELOCITY_SATURATION = 0.99
"""Peak velocity fraction from which the actuators count as running at their limit."""

REQUIRED_GAIN = 0.25
"""The share of the hand-scaled baseline's distance to perfect (fidelity - 1) a tuned set
must remove for a green gain line: a real gain over what scaling by hand gives."""

PERCEPTION_NOTE_TOL = 1.0
"""A vehicle channel whose peak |value| is at most this many thresholds is imperceptible."""


# ------------------------------------------------------------------------------ workspace


def _finite(values) -> bool:
    return bool(np.isfinite(np.asarray(values, dtype=float)).any())


def limit_check(before, after, duration_s: float) -> Check:
    """Time at a limit (any actuator at a stroke end, the platform's limit flag, a DoF at
    its pose limit) of the tuned set against the defaults', on the run's trace.

    ``before`` / ``after``: the :class:`mcatune.evaluation.workspace.WorkspaceUse` of the
    defaults and of the tuned set; ``duration_s``: the trace's length."""
    if not after.measured:
        return Check("limits", "end stops", GREY, "the platform reports no actuator lengths "
                     "with a stroke range, no limit flag and no pose limits: not checked")
    t_a, t_b = float(after.limit_time_s), float(before.limit_time_s)
    per = np.asarray(after.limit_time_per_actuator_s, dtype=float)
    hit = [i + 1 for i in range(per.size) if per[i] > 0]
    text = f"tuned set at a limit {_s(t_a)} of {duration_s:.1f} s"
    if hit:
        text += (f" (actuator{'s' if len(hit) > 1 else ''} {', '.join(map(str, hit))} on an "
                 f"end stop, up to {_s(float(np.nanmax(per)))} each)")
    text += f"; defaults {_s(t_b)}"
    return Check("limits", "end stops", RED if t_a > 0 else GREEN, text)


def limit_check_traces(rows: Sequence[Any]) -> Check:
    """The end-stops line over several traces (``rows``: :class:`mcatune.runs.results.
    TraceResult`): red when the tuned set is at a limit on any of them, naming each such
    trace with its time; the defaults' total for comparison."""
    if not any(t.after.workspace_use.measured for t in rows):
        return limit_check(rows[0].before.workspace_use, rows[0].after.workspace_use,
                           rows[0].trace.duration_s)
    hit = [t for t in rows if t.after.workspace_use.limit_time_s > 0]
    total = sum(t.trace.duration_s for t in rows)
    before = [t for t in rows if t.before.workspace_use.limit_time_s > 0]
    n = len(rows)
    if hit:
        text = "tuned set at a limit on " + ", ".join(
            f"{t.label} ({t.role}) {_s(t.after.workspace_use.limit_time_s)} of "
            f"{t.trace.duration_s:.1f} s" for t in hit)
        if len(hit) < n:
            text += f"; 0 s on the other {n - len(hit)} trace{'s' if n - len(hit) > 1 else ''}"
    else:
        text = f"tuned set at a limit 0 s on all {n} traces ({total:.1f} s)"
    text += "; defaults " + (", ".join(
        f"{t.label} {_s(t.before.workspace_use.limit_time_s)}" for t in before)
        if before else "0 s on every trace")
    return Check("limits", "end stops", RED if hit else GREEN, text)


def stroke_check(before, after, max_stroke_fraction: float) -> Check | None:
    """Peak stroke use against the allowed share (None: no actuator lengths)."""
    if not _finite(after.stroke_fraction):
        return None
    p_a, p_b = float(after.peak_stroke_fraction), float(before.peak_stroke_fraction)
    level = AMBER if p_a > max_stroke_fraction else GREEN
    return Check("stroke", "peak stroke", level,
                 f"tuned set uses {_pct(p_a)} of the half-stroke (allowed "
                 f"{_pct(max_stroke_fraction)}); defaults {_pct(p_b)}")


def velocity_check(before, after, velocity_limit_m_s: float | None,
                   max_velocity_fraction: float = 1.0) -> Check | None:
    """Peak actuator velocity against the actuators' velocity limit (None: the platform
    has no actuators; grey: the limit is unknown)."""
    if not np.size(after.velocity_fraction):
        return None
    if velocity_limit_m_s is None or not _finite(after.velocity_fraction):
        return Check("velocity", "actuator velocity", GREY,
                     "the actuators' velocity limit is unknown: not checked")
    v_a, v_b = float(after.peak_velocity_fraction), float(before.peak_velocity_fraction)
    if v_a > 1.0 + (1.0 - VELOCITY_SATURATION):
        level, what = RED, "above the actuators' rating"
    elif v_a > max_velocity_fraction:
        level, what = AMBER, f"above the allowed {_pct(max_velocity_fraction)}"
    elif v_a >= VELOCITY_SATURATION:
        level, what = AMBER, "at the limit: the servos saturate and the platform lags"
    else:
        level, what = GREEN, "below the limit"
    return Check("velocity", "actuator velocity", level,
                 f"tuned set peaks at {_pct(v_a)} of the {velocity_limit_m_s:.3g} m/s "
                 f"velocity limit ({what}); defaults {_pct(v_b)}")


def pose_check(before, after, max_stroke_fraction: float) -> Check | None:
    """Peak pose against the platform's pose limits, worst DoF (None: no pose limits)."""
    frac = {k: float(v) for k, v in after.pose_fraction.items() if math.isfinite(v)}
    if not frac:
        return None
    dof = max(frac, key=frac.__getitem__)
    peak = frac[dof]
    level = AMBER if peak > max_stroke_fraction else GREEN
    over = [k for k, v in frac.items() if v > max_stroke_fraction]
    b = float(before.pose_fraction.get(dof, math.nan))
    return Check("pose", "pose limits", level,
                 f"tuned set peaks at {_pct(peak)} of the {dof} limit (allowed "
                 f"{_pct(max_stroke_fraction)})"
                 + (f"; over it: {', '.join(over)}" if over else "")
                 + f"; defaults {_pct(b)} there")


# ------------------------------------------------------------------------------ OMCT


def omct_check(in_range: tuple[int, int, int] | None, reason: str = "",
               approximate: bool = False, unsourced: bool = False, source: str = "") -> Check:
    """OMCT points in range: ``in_range = (defaults in, tuned in, points checked)``;
    ``source``: the criteria's ``[criteria] reference``, quoted in the line. Approximate or
    unsourced criteria make the line information (grey), never amber or red."""
    if in_range is None:
        return Check("omct", "OMCT points in range", GREY,
                     f"not computed: {reason or 'no reason recorded'}")
    n_b, n_a, n = in_range
    figures = {"tuned_in_range": n_a, "defaults_in_range": n_b, "points": n}
    text = f"tuned set {n_a} of {n}, defaults {n_b} of {n}"
    if source.strip():
        text += f" (ranges' source: {source.strip()})"
    if approximate or unsourced:
        why = ("the criteria are marked approximate" if approximate
               else "the criteria file names no reference")
        return Check("omct", "OMCT points in range", GREY,
                     text + f" (information only: {why}; a criteria file with [criteria] "
                     "reference = \"<its source>\" and approximate = false makes this line "
                     "count)", figures)
    level = GREEN
    if n_a < n_b:
        level = RED if n_a < 0.5 * n_b else AMBER
    return Check("omct", "OMCT points in range", level, text, figures)


# ------------------------------------------------------------------------------ search


def bound_check(parameters: Sequence, tuned: Mapping[str, float],
                tolerance: float = BOUND_TOLERANCE) -> Check:
    """Tuned values within ``tolerance`` of the span from a bound (``parameters``: the
    search space's :class:`~mcatune.fmu.parameters.Parameter` objects)."""
    hits, off = [], []
    for p in parameters:
        v = float(tuned.get(p.name, math.nan))
        span = p.upper - p.lower
        if not math.isfinite(v) or span <= 0:
            continue
        if v - p.lower <= tolerance * span:
            if p.lower == 0.0 and SCALE_MARK in p.name.lower():
                off.append(f"{p.name} = {v:.4g}")  # a scale factor at 0: its channel is off
            else:
                hits.append(f"{p.name} = {v:.4g} (lower bound {p.lower:.4g})")
        elif p.upper - v <= tolerance * span:
            hits.append(f"{p.name} = {v:.4g} (upper bound {p.upper:.4g})")
    if not hits and not off:
        return Check("bounds", "parameters at a bound", GREEN,
                     f"none of {len(parameters)} within {_pct(tolerance)} of the span from "
                     "a bound")
    parts = []
    if hits:
        parts.append(f"{len(hits)} of {len(parameters)} at a bound: " + "; ".join(hits)
                     + " (the optimum may lie outside the bounds)")
    if off:
        parts.append("scale factors at 0, their channel switched off: " + "; ".join(off)
                     + " (the motion there is not cued at all: is that what the "
                     "simulator should do?)")
    return Check("bounds", "parameters at a bound", AMBER, "; ".join(parts))


def _tail_start(n: int, tail: float) -> int:
    """Evaluations before the tail of ``n`` (at least 1, at most n - 1)."""
    return min(n - 1, max(1, math.ceil((1.0 - tail) * n)))


def tail_improvement(best_fitness: Sequence[float], tail: float = TAIL_FRACTION) -> float:
    """Relative improvement of the best-so-far fitness over the last ``tail`` of the
    evaluations: ``(best before the tail - best at the end) / |best before the tail|``;
    inf when nothing had succeeded before the tail but something did after, 0 if too few."""
    best = np.asarray(best_fitness, dtype=float)
    if best.size < 2:
        return 0.0
    b0, b1 = float(best[_tail_start(best.size, tail) - 1]), float(np.min(best))
    if not math.isfinite(b1) or b1 >= b0:
        return 0.0
    if not math.isfinite(b0) or b0 == 0:
        return math.inf
    return (b0 - b1) / abs(b0)


def improving_check(runs: Sequence[tuple[str, pd.DataFrame]],
                    rtol: float = IMPROVING_RTOL, tail: float = TAIL_FRACTION,
                    run_dir: str = "") -> Check:
    """Optimizers whose best fitness still improved in the tail of their budget.

    ``runs``: (optimizer name, its evaluations table with a ``best_fitness`` column);
    ``run_dir``: the run's folder, named in the command that continues it."""
    still = []
    for name, ev in runs:
        if ev.empty or "best_fitness" not in ev:
            continue
        r = tail_improvement(ev["best_fitness"].to_numpy(dtype=float), tail)
        if r > rtol:
            n = len(ev)
            by = "from no success" if math.isinf(r) else f"by {_rel(r)}"
            still.append(f"{name} ({by} in its last {n - _tail_start(n, tail)} of {n} "
                         "evaluations)")
    if not still:
        return Check("improving", "converged", GREEN,
                     f"no optimizer improved by more than {_rel(rtol)} in the last "
                     f"{_pct(tail)} of its evaluations")
    n = max((len(ev) for _, ev in runs), default=0)
    more = f"mcatune continue {run_dir or 'RUN'} --evaluations {max(n // 2, 1)}"
    return Check("improving", "still improving", AMBER,
                 "; ".join(still) + f": a larger budget may help ({more} goes on from "
                 "where the run stopped)")


def _rel(r: float) -> str:
    return f"{100 * r:.2g} %"


def failed_check(runs: Sequence[tuple[str, int, int]]) -> Check:
    """Failed evaluations: ``runs`` = (optimizer name, evaluations, failed ones)."""
    n = sum(r[1] for r in runs)
    f = sum(r[2] for r in runs)
    if f == 0:
        return Check("failed", "failed evaluations", GREEN, f"none of {n}")
    share = f / n if n else 1.0
    per = ", ".join(f"{name} {k}" for name, _, k in runs if k)
    return Check("failed", "failed evaluations", RED if share > 0.5 else AMBER,
                 f"{f} of {n} ({_pct(share)}) failed: {per}")


# ------------------------------------------------------------------------------ fidelity


def gain_shares(spec, before: pd.DataFrame, after: pd.DataFrame) -> pd.Series:
    """Each fitness cell's share of the fidelity gain, largest first.

    The contribution of cell (DoF, metric) is the gain of replacing only that cell of the
    defaults' table by the tuned value: ``F(before) - F(before with the cell tuned)``
    (additive mode: these add up to the whole gain; multiplicative: in log F). The share is
    the contribution over the whole gain (> 1 when other cells got worse)."""
    log = spec.mode == "multiplicative"

    def f(table: pd.DataFrame) -> float:
        v = float(spec.combine(table))
        return math.log(v) if log else v

    total = f(before) - f(after)
    rows = {}
    for dof in spec.dofs:
        for m in spec.metrics:
            t = before.copy()
            t.loc[dof, m] = after.loc[dof, m]
            rows[(dof, m)] = (f(before) - f(t)) / total if total > 0 else math.nan
    s = pd.Series(rows, dtype=float)
    return s.sort_values(ascending=False)


def gain_check(spec, before: pd.DataFrame, after: pd.DataFrame, fidelity_before: float,
               fidelity_after: float, vehicle_peak: Mapping[str, float] | None = None,
               thresholds: Mapping[str, float] | None = None,
               felt_peak: Mapping[str, float] | None = None,
               defaults_limit_time_s: float = 0.0,
               baseline: tuple[float, float] | None = None) -> Check:
    """The fidelity gain stated plainly, flagged when absent or won on one cell.

    ``vehicle_peak`` / ``felt_peak``: peak |signal - rest| per DoF of the vehicle and of
    the defaults' felt motion (SI); ``thresholds``: perception threshold per DoF (SI, 0 =
    none), when the fitness has them; ``defaults_limit_time_s``: the defaults' time at a
    limit (their fidelity is then not a reference the platform can deliver);
    ``baseline``: (fidelity, scale) of the hand-scaled baseline
    (:mod:`mcatune.evaluation.baseline`), the reference when given: green asks for
    :data:`REQUIRED_GAIN` of its distance to perfect removed."""
    b, a = float(fidelity_before), float(fidelity_after)
    removed = 100 * (b - a) / (b - 1) if b > 1 else math.nan
    text = f"fidelity {b:.4g} (defaults) -> {a:.4g}"
    if math.isfinite(removed):
        text += f" ({removed:.3g} % of the distance to perfect removed)"
    if defaults_limit_time_s > 0:
        text += (f"; the defaults sit at a limit {_s(defaults_limit_time_s)}: their fidelity "
                 "is not one this platform can deliver")
    figures: dict[str, float] = {"fidelity_defaults": b, "fidelity_tuned": a}
    if baseline is not None:
        fb, k = float(baseline[0]), float(baseline[1])
        gain = (fb - a) / (fb - 1) if fb > 1 else math.nan
        figures.update(fidelity_baseline=fb, baseline_scale=k, gain_over_baseline=gain)
        text = (f"fidelity {a:.4g} against {fb:.4g} for the hand-scaled baseline (the "
                f"defaults' scale factors x {k:.3g}, the largest that meets the workspace "
                f"rule and any envelope without a false cue over "
                f"{_s(FALSE_CUE_ALLOWED_S)}): {_pct(gain) if math.isfinite(gain) else 'n/a'} "
                f"of its distance to perfect removed (green from {_pct(REQUIRED_GAIN)}); "
                + text)
        if not (math.isfinite(gain) and gain >= REQUIRED_GAIN):
            return Check("gain", "fidelity gain", AMBER,
                         text + "; not a real gain over what scaling by hand gives", figures)
        if not a < b:  # the defaults are more faithful: the gain is not theirs to share
            return Check("gain", "fidelity gain", GREEN, text, figures)
    elif not a < b:
        return Check("gain", "fidelity gain", AMBER, text + "; the tuned set is not better",
                     figures)
    shares = gain_shares(spec, before, after)
    n_cells = len(shares)
    top_share = float(shares.iloc[0]) if n_cells else math.nan
    limit = max(0.5, 2.0 / n_cells) if n_cells else math.inf
    figures["top_cell_share"] = top_share
    if not (n_cells and top_share > limit):
        return Check("gain", "fidelity gain", GREEN,
                     text + (f"; the largest single cell carries {_pct(top_share)}"
                             if n_cells > 1 else ""), figures)
    dof, metric = shares.index[0]
    text += (f"; {_pct(top_share)} of the gain comes from one cell: {dof} {metric} "
             f"{before.loc[dof, metric]:.4g} -> {after.loc[dof, metric]:.4g}")
    th = float((thresholds or {}).get(dof, 0.0))
    if th > 0 and vehicle_peak and dof in vehicle_peak:
        peak = float(vehicle_peak[dof])
        felt = float((felt_peak or {}).get(dof, math.nan))
        if peak > PERCEPTION_NOTE_TOL * th:
            return Check("gain", "fidelity gain", GREEN,
                         text + f" (vehicle peak {_motion(dof, peak)}, above the perception "
                         f"threshold {_motion(dof, th)}: a channel the occupant feels)",
                         figures)
        elif felt > th:
            text += (f": the vehicle's motion there stays below the perception threshold "
                     f"(peak {_motion(dof, peak)} vs {_motion(dof, th)}); the gain removes a "
                     f"false cue of the defaults (felt peak {_motion(dof, felt)})")
        else:
            text += (f", a channel nobody can feel (vehicle peak {_motion(dof, peak)}, felt "
                     f"{_motion(dof, felt)}, perception threshold {_motion(dof, th)})")
    return Check("gain", "fidelity gain", AMBER, text, figures)


def reproduced_check(finished: bool, recorded: float, re_evaluated: float,
                     changed: Sequence[str] = ()) -> Check:
    """Whether the report's tuned set is the run's final, reproduced result."""
    same = math.isclose(re_evaluated, recorded, rel_tol=1e-6, abs_tol=1e-9)
    problems = []
    if not finished:
        problems.append("the run is not finished (best set so far)")
    if not same:
        problems.append(f"re-evaluated fitness {fitness_text(re_evaluated, 6)} differs from "
                        f"the recorded {fitness_text(recorded, 6)}")
    problems += [f"the {c} changed since the run" for c in changed]
    if problems:
        return Check("reproduced", "reproduced", AMBER, "; ".join(problems))
    return Check("reproduced", "reproduced", GREEN,
                 "re-evaluating the best set gives the recorded fitness "
                 f"{fitness_text(recorded, 6)}")


# ------------------------------------------------------------------------------ false cues

FALSE_CUE_AMBER_S = FALSE_CUE_ALLOWED_S
"""A false cue lasting more than this in total on one axis of one trace is amber
(:data:`mcatune.evaluation.cues.FALSE_CUE_ALLOWED_S`, the objective's default allowance)."""

FALSE_CUE_RED_SHARE = 0.25
"""A false cue is red when it lasts more than this share of the trace ..."""

FALSE_CUE_RED_PEAK = 2.0
"""... and peaks above this many perception thresholds (where the indicators'
perceptibility, :func:`mcatune.evaluation.indicators.perceptibility`, counts a signal in full). Both
are this project's choices: a quarter of the ride felt wrong, and clearly felt."""


def cue_level(c: FalseCue) -> str:
    """Green up to :data:`FALSE_CUE_AMBER_S`; red beyond :data:`FALSE_CUE_RED_SHARE` of
    the trace with a peak above :data:`FALSE_CUE_RED_PEAK` thresholds; else amber."""
    if c.duration_s <= FALSE_CUE_AMBER_S:
        return GREEN
    if c.share > FALSE_CUE_RED_SHARE and c.peak > FALSE_CUE_RED_PEAK * c.threshold:
        return RED
    return AMBER


CueRow = tuple[str, Mapping[str, FalseCue], Mapping[str, FalseCue]]
"""One trace's false cues: (its name, "" for a run's only trace; the defaults'; the tuned
set's), per channel."""


def _cue_text(c: FalseCue) -> str:
    """One axis's figures: time, share, peak (force: against / without; rotation: the tilt
    coordination's rate)."""
    text = f"{_s(c.duration_s)} of {c.trace_s:.1f} s ({_pct(c.share)}"
    if c.duration_s > 0 and c.dof in FORCE_CUES:
        text += f"; {_s(c.against_s)} against, {_s(c.without_s)} without"
    text += ")"
    if c.duration_s > 0:
        text += f", peak {_motion(c.dof, c.peak)}"
        if math.isfinite(c.tilt_rate_peak):
            text += (f", tilt coordination rotating at up to "
                     f"{_motion(c.dof, c.tilt_rate_peak)} there")
    return text


def _false_cue_check(key: str, title: str, names: Mapping[str, str], rows: Sequence[CueRow],
                     what: str) -> Check:
    """The worst trace per axis (by level, then time), with the defaults' figures."""
    level = GREEN
    parts = []
    for dof, name in names.items():
        cues = [(label, after[dof], before[dof]) for label, before, after in rows]
        label, worst, base = max(cues, key=lambda c: (_RANK[cue_level(c[1])], c[1].duration_s))
        level = max(level, cue_level(worst), key=_RANK.__getitem__)
        if len(rows) > 1 and worst.duration_s == 0:
            part = f"{name} ({dof}) 0 s on all {len(rows)} traces"
            base = max((c[2] for c in cues), key=lambda b: b.duration_s)  # defaults' worst
        else:
            part = f"{name} ({dof})" + (f" on {label}" if len(rows) > 1 else "")
            part += f" {_cue_text(worst)}"
            if len(rows) > 1:
                part += (f", {_s(sum(c[1].duration_s for c in cues))} over all {len(rows)} "
                         "traces")
        part += f" (defaults {_s(base.duration_s)}"
        part += f", peak {_motion(dof, base.peak)})" if base.duration_s > 0 else ")"
        parts.append(part)
    th = sorted({_motion(dof, rows[0][2][dof].threshold) for dof in names})
    return Check(key, title, level, f"tuned set felt above {' / '.join(th)} {what}: "
                 + "; ".join(parts))


def false_rotation_check(rows: Sequence[CueRow]) -> Check:
    """False rotation cues of tilt coordination: the felt roll / pitch rate above the
    rotation threshold while the vehicle's own rate on that axis is below it, on each
    trace of ``rows``; the worst trace per axis is named. Levels: :func:`cue_level`."""
    return _false_cue_check("false_rotation", "false rotation cues",
                            {dof: name for dof, (name, _) in ROTATION_CUES.items()}, rows,
                            "while the vehicle's rate on that axis stays below it")


def false_force_check(rows: Sequence[CueRow]) -> Check:
    """False specific-force cues (the tilt return and the washout's overshoot): the felt
    f_x / f_y above the force threshold against the vehicle's force or without one, on
    each trace of ``rows``. Levels: :func:`cue_level`."""
    return _false_cue_check("false_force", "false force cues", FORCE_CUES, rows,
                            "against the vehicle's force or without one")


def false_cue_rows(d: Any) -> list[CueRow]:
    """Every trace's false cues of a collected run (tuning, then validation traces)."""
    th = d.config.fitness.thresholds
    rows = getattr(d, "per_trace", [])
    if len(rows) > 1:
        return [(f"{t.label} ({t.role})", false_cues_of(t.before, th), false_cues_of(t.after, th))
                for t in rows]
    return [("", false_cues_of(d.before, th), false_cues_of(d.after, th))]


# ------------------------------------------------------------------------------ a report


def omct_in_range(d) -> tuple[int, int, int] | None:
    """(defaults in range, tuned in range, points checked) of a collected run's OMCT."""
    if d.omct is None:
        return None
    # lazy: +0.06 s CPU on import (casadi; 1.3 s with python-control): the OMCT tests only
    from mcatune.frequency import check

    counts = []
    for res in (d.omct.defaults, d.omct.tuned):
        chk = check(res, d.omct.criteria)
        counts.append((int((chk["in_range"] == True).sum()),  # noqa: E712 (nullable)
                       int(chk["in_range"].notna().sum())))
    return counts[0][0], counts[1][0], counts[1][1]


def verdict(d) -> Verdict:
    """The verdict of a collected run (:class:`mcatune.runs.results.ReportData`)."""
    spec = d.config.fitness
    checks: list[Check] = []
    ws = d.config.workspace
    rows = getattr(d, "per_trace", [])
    if len(rows) > 1:

        wb = combine([t.before.workspace_use for t in rows])
        wa = combine([t.after.workspace_use for t in rows])
        checks.append(limit_check_traces(rows))
    else:
        wb, wa = d.before.workspace_use, d.after.workspace_use
        checks.append(limit_check(wb, wa, d.trace.duration_s))
    for c in (envelope_check(getattr(d.after, "envelope", None),
                             getattr(d, "envelope_confirmed", None),
                             getattr(d.before, "envelope", None)),
              stroke_check(wb, wa, ws.max_stroke_fraction),
              velocity_check(wb, wa, d.limits.actuator_velocity_limit_m_s,
                             ws.max_velocity_fraction),
              pose_check(wb, wa, ws.max_stroke_fraction)):
        if c is not None:
            checks.append(c)
    crit = d.omct.criteria if d.omct is not None else None
    approximate = bool(crit is not None and getattr(crit, "approximate", False))
    unsourced = bool(crit is not None and not getattr(crit, "reference", "").strip())
    checks.append(omct_check(omct_in_range(d), d.omct_error, approximate, unsourced,
                             getattr(crit, "reference", "") if crit is not None else ""))
    checks.append(bound_check(d.space.parameters, d.tuned_params))
    checks.append(improving_check([(o.name, o.evaluations) for o in d.optimizers],
                                  run_dir=str(d.run_dir)))
    checks.append(failed_check([(o.name, o.n_recorded, o.n_failed) for o in d.optimizers]))

    def peaks(which: str, attr: str) -> dict[str, float]:
        tuning = [t for t in rows if t.role == "tuning"] or None
        signals = ([getattr(getattr(t, which), attr) for t in tuning] if tuning
                   else [getattr(getattr(d, which), attr)])
        return {dof: max(float(np.max(np.abs(s[:, j] - REST_VALUES.get(dof, 0.0))))
                         for s in signals) for j, dof in enumerate(MOTION)}

    before, after = getattr(d, "aggregates", {}).get("tuning", (d.before, d.after))
    tuning_uses = [t.before.workspace_use for t in rows if t.role == "tuning"]
    limit_b = (sum(u.limit_time_s for u in tuning_uses) if len(tuning_uses) > 1
               else float(d.before.workspace_use.limit_time_s))
    checks.append(gain_check(spec, d.indicators_before, d.indicators_after,
                             before.fidelity, after.fidelity, peaks("before", "vehicle"),
                             spec.thresholds, peaks("before", "felt"),
                             limit_b if d.before.workspace_use.measured else 0.0,
                             None if getattr(d, "baseline", None) is None
                             else (d.baseline.fidelity, d.baseline.scale)))
    cue_rows = false_cue_rows(d)
    checks.append(false_rotation_check(cue_rows))
    checks.append(false_force_check(cue_rows))
    checks.append(missing_cue_check(*missing_cue_rows(d)))
    changed = [f"{f.role} FMU" for f in d.fmus if f.changed_since_run]
    checks.append(reproduced_check(d.finished, d.recorded_best_fitness, after.fitness,
                                   changed))
    damaged = records_check(getattr(d, "warnings", ()))
    if damaged is not None:
        checks.append(damaged)
    found = reach_finding(d)  # only when a channel is violated (mcatune.runs.reach)
    if found is not None:
        checks.append(Check("reach", "what [search] free reaches", found.level,
                            found.text, found.figures))
    return Verdict(tuple(checks))


def envelope_check(tuned: Any, confirmed: Any, defaults: Any = None) -> Check | None:
    """The envelope certificate (``[envelope]``; None when the run declares none): green
    "certified within the envelope" with the margin, red when the tuned set's worst case
    over the envelope reaches ``max_stroke_fraction`` of a half stroke. ``tuned`` /
    ``defaults``: their :class:`~mcatune.evaluation.envelope.EnvelopeCertificate` (the bound);
    ``confirmed``: the tuned set's, with its worst-case input simulated."""
    if tuned is None:
        return None
    figures = {"bound_stroke_fraction": tuned.bound_stroke_fraction, "margin": tuned.margin}
    text = (f"worst case over every input inside the envelope: {_pct(tuned.bound_stroke_fraction)}"
            f" of the half stroke ({tuned.binding})")
    sim = getattr(confirmed, "confirmed_stroke_fraction", None)
    if sim is not None:
        figures["simulated_stroke_fraction"] = sim
        text += f"; the worst-case input simulated through the FMUs reaches {_pct(sim)}"
        if sim < 0.5 * tuned.bound_stroke_fraction:
            text += (" (the bound is conservative here: where the tilt coordination can "
                     "reach its limits, its worst case is bounded by them, not simulated)")
    if defaults is not None:
        text += f"; defaults {_pct(defaults.bound_stroke_fraction)}"
    if tuned.feasible:
        return Check("envelope", "envelope", GREEN,
                     f"certified within the envelope (margin {_pct(tuned.margin)}): " + text,
                     figures)
    return Check("envelope", "envelope", RED,
                 "not certified: a manoeuvre inside the envelope can drive the platform "
                 f"beyond its allowed stroke (margin {_pct(tuned.margin)}): " + text, figures)


def records_check(warnings: Sequence[str]) -> Check | None:
    """Amber when the run's records are damaged (a torn last row, an empty record): the
    report is built from the sound rows only. None when they are sound."""
    if not warnings:
        return None
    return Check("records", "records", AMBER, "; ".join(warnings))
