"""Build a run's report: one self-contained HTML file (its figures inline PNG, no network
needed) and the same content as PDF; the figures are drawn on two cores and the PDF is
written by a helper process (:mod:`mcatune.report.render`).

The PDF is WeasyPrint's rendering of the HTML (:func:`mcatune.report.pages.write_pdf`: a
WeasyPrint that does not load or fails is a one-line error, no PDF is left behind), so the
verdict box, its false-cue lines and the shaded figures are the same in both.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cache, partial
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

import mcatune.report.plots as plots
from mcatune.conventions import MOTION, POSE, ROTATIONS
from mcatune.evaluation.cues import cue_thresholds, false_cue_samples
from mcatune.evaluation.indicators import METRICS
from mcatune.evaluation.parameters import declared_range
from mcatune.evaluation.vestibular import VESTIBULAR_MODEL
from mcatune.evaluation.workspace import RECORD_KEYS as WORKSPACE_RECORD_KEYS
from mcatune.evaluation.workspace import WORKSPACE_CONSTRAINT_OFFSET
from mcatune.files import WriteError
from mcatune.frequency.criteria import (
    SINACORI_SOURCE,
    check,
    criteria_penalty,
    phase_distortion_deg,
    sinacori_fidelity,
)
from mcatune.frequency.linear import washout_defaults
from mcatune.models import model_label
from mcatune.report import render
from mcatune.report.format import fmt
from mcatune.report.omct_plots import omct_jobs
from mcatune.runs.results import ReportData, collect, sha256_of
from mcatune.runs.run import Run
from mcatune.runs.verdict import (
    BOUND_TOLERANCE,
    RED,
    Verdict,
    fitness_text,
    verdict,
)

TEMPLATE = "report.html"
HTML_NAME = "report.html"
PDF_NAME = "report.pdf"

POSE_LABELS = {
    "x": "x  sway (right)", "y": "y  surge (forward)", "z": "z  heave (up)",
    "roll": "roll  (about Y)", "pitch": "pitch  (about X)", "yaw": "yaw  (about Z)",
}


def _duration(s: float) -> str:
    if not math.isfinite(s):
        return "-"
    return f"{s:.1f} s" if s < 120 else f"{s / 60:.1f} min"


@dataclass
class Report:
    """The rendered pieces: the template's context and the figures it embeds."""

    context: dict[str, Any]
    figures: list[tuple[str, str, Figure]] = field(default_factory=list)  # (key, caption, fig)
    """The figures, drawn (:func:`make_report`; empty from :func:`write_report`, whose
    figures are drawn and rendered in two processes, :mod:`mcatune.report.render`)."""


def _settings(d: ReportData) -> list[tuple[str, str]]:
    cfg = d.config
    spec = cfg.fitness
    budget = []
    if cfg.max_evaluations is not None:
        budget.append(f"{cfg.max_evaluations} evaluations")
    if cfg.max_time_s is not None:
        budget.append(f"{fmt(cfg.max_time_s)} s")
    weights = "equal" if not spec.weights else ", ".join(
        f"{k}={fmt(v)}" for k, v in spec.weights.items())
    t = d.trace
    rows = [
        ("run", f"{d.name}" + ("" if d.finished else "  (NOT finished)")),
        ("run directory", str(d.run_dir)),
    ]
    if d.multi:
        for tr, ts in zip(d.per_trace, (*cfg.traces, *cfg.validation), strict=True):
            rows.append((f"{tr.role} trace {tr.label}", _trace_setting(ts, tr.trace)))
            rows.append((f"{tr.role} trace {tr.label} sha256", sha256_of(ts.path)))
        rows.append(("aggregate", _aggregate_setting(cfg)))
    else:
        rows += [("trace", f"{cfg.trace_path}  ({t.duration_s:.1f} s, {t.n_samples} samples, "
                           f"dt {t.dt_s * 1000:.3g} ms)"),
                 ("trace sha256", d.trace_sha256)]
    rows += [
        ("optimizers", ", ".join(cfg.optimizers)),
        ("optimizer options", "; ".join(f"{k}: {dict(v)}" for k, v in
                                        cfg.optimizer_options.items()) or "defaults"),
        ("seed", str(cfg.seed)),
        ("budget per optimizer", " or ".join(budget) or "-"),
        ("execution", f"{cfg.executor}"
                      + (f", {cfg.n_workers} workers" if cfg.n_workers else "")
                      + (f", scheduler {cfg.scheduler}" if cfg.scheduler else "")),
        ("fitness", f"{spec.mode} combination of {', '.join(spec.metrics)} over "
                    f"{', '.join(spec.dofs)}; weights {weights}"),
        ("comparison", _comparison(spec)["setting"]),
        ("workspace", _workspace_setting(cfg.workspace)),
        ("false cues", _false_cue_setting(cfg.false_cues)),
        ("missing cues", _missing_cue_setting(cfg.missing_cues)),
        ("envelope", "none declared" if cfg.envelope is None else ", ".join(
            f"{k} [{fmt(lo)}, {fmt(hi)}]" for k, (lo, hi) in cfg.envelope.ranges().items())),
        ("head offset", "(" + ", ".join(fmt(v) for v in cfg.head_offset_m) + ") m"),
        ("RK4 sub-steps", f"washout {fmt(cfg.washout_solver_step_s)} s, platform "
                          f"{fmt(cfg.platform_solver_step_s)} s"),
        ("platform mapping", str(cfg.platform_mapping) if cfg.platform_mapping
         else "none (contract names)"),
    ]
    states = [o.state for o in d.optimizers]
    created = min((s.get("created", "") for s in states), default="")
    finished = max((s.get("finished", "") for s in states), default="")
    rows.append(("recorded", f"started {created or '-'}, finished {finished or '-'}"))
    rows.append(("report built", f"{d.created} with " + ", ".join(
        f"{k} {v}" for k, v in d.environment.items())))
    return rows


CUE_CAPTION = (" Shaded red: the false cues of the verdict and the objective (roll, pitch "
               "and yaw rate felt above the rotation threshold while the vehicle's stays "
               "below it; sway, surge and heave force felt above the force threshold against "
               "the vehicle's or without one); dotted: those thresholds.")


PERCEIVED_LABELS = ("perceived vehicle", "perceived seat")
"""Legend names of the perceived signals (``compare = "perceived"``)."""


def _comparison(spec: Any) -> dict[str, Any]:
    """What the indicators compared (``FitnessSpec.compare``), in words: the settings row,
    the sentence of the indicators section, and whether the perceived figure is shown."""
    if getattr(spec, "compare", "felt") == "perceived":
        return dict(perceived=True, compare="perceived",
                    setting="perceived motion (option B): the vehicle's and the seat's "
                            "motion at the head both through the vestibular models "
                            f"({VESTIBULAR_MODEL}: semicircular canals and otoliths, "
                            f"parameter set {getattr(spec, 'vestibular', '?')}, "
                            "docs/perception.md)",
                    text="the perceived motion: the vehicle's motion and the motion felt on "
                         "the seat, both passed through the same vestibular models "
                         "(semicircular canals, otoliths); the perception thresholds apply "
                         "to the perceived signals")
    return dict(perceived=False, compare="felt",
                setting="felt motion at the head against the vehicle's (option A, the "
                        "paper's comparison)",
                text="the vehicle's motion with the motion felt at the occupant's head "
                     "(the paper's option A)")


def _trace_setting(spec: Any, trace: Any) -> str:
    """One trace of a multi-trace run in words: file, window, fade-in, weight, mapping."""
    parts = [str(spec.path)]
    if spec.start_s is not None or spec.end_s is not None:
        lo = fmt(spec.start_s) if spec.start_s is not None else "start"
        hi = fmt(spec.end_s) if spec.end_s is not None else "end"
        parts.append(f"window {lo} to {hi} s")
    if spec.fade_in_s:
        parts.append(f"faded in over {fmt(spec.fade_in_s)} s"
                     + (" (lead-in)" if spec.prepend else ""))
    if spec.mapping is not None:
        parts.append(f"mapping {spec.mapping}")
    parts.append(f"weight {fmt(spec.weight)}")
    parts.append(f"{trace.duration_s:.1f} s, {trace.n_samples} samples, dt "
                 f"{trace.dt_s * 1000:.3g} ms")
    return "; ".join(parts)


def _aggregate_setting(cfg: Any) -> str:
    rule = {"mean": "weighted mean", "max": "maximum",
            "quantile": f"quantile {fmt(cfg.quantile)} (linear)"}.get(cfg.aggregate,
                                                                    cfg.aggregate)
    return (f"fidelity and indicators: {rule} over the tuning traces; workspace violation "
            "and time at a limit summed over them, peak fractions their maximum (a set "
            "infeasible on any trace is infeasible)")


def _per_trace(d: ReportData) -> dict[str, Any] | None:
    """The per-trace table of a run over several traces: tuning and validation traces,
    defaults against the tuned set, and each role's combination."""
    if not d.multi:
        return None

    def cells(before: Any, after: Any) -> dict[str, Any]:
        ub, ua = before.workspace_use, after.workspace_use
        cls = "better" if after.fidelity < before.fidelity - 1e-9 else (
            "worse" if after.fidelity > before.fidelity + 1e-9 else "")
        return dict(fid_before=fmt(before.fidelity, 4), fid_after=fmt(after.fidelity, 4),
                    fid_cls=cls,
                    limit_before=fmt(ub.limit_time_s, 3), limit_after=fmt(ua.limit_time_s, 3),
                    limit_cls="worse" if ua.limit_time_s > 0 else "",
                    stroke_before=fmt(ub.peak_stroke_fraction, 3),
                    stroke_after=fmt(ua.peak_stroke_fraction, 3),
                    stroke_cls="worse" if ua.peak_stroke_fraction >
                    d.config.workspace.max_stroke_fraction else "",
                    vel_before=fmt(ub.peak_velocity_fraction, 3),
                    vel_after=fmt(ua.peak_velocity_fraction, 3),
                    feasible_before="yes" if ub.feasible else "no",
                    feasible_after="yes" if ua.feasible else "no")

    groups = []
    for role in ("tuning", "validation"):
        rows = d.role(role)
        if not rows:
            continue
        out = [dict(label=t.label, weight=fmt(t.weight), duration=f"{t.trace.duration_s:.1f}",
                    **cells(t.before, t.after)) for t in rows]
        total = None
        if len(rows) > 1 and role in d.aggregates:
            b, a = d.aggregates[role]
            total = dict(label=f"{d.config.aggregate}"
                         + (f" {fmt(d.config.quantile)}" if d.config.aggregate == "quantile"
                            else ""),
                         weight="", duration=f"{sum(t.trace.duration_s for t in rows):.1f}",
                         **cells(b, a))
        groups.append(dict(role=role, rows=out, total=total))
    text = (f"{len(d.role('tuning'))} tuning trace(s), tuned together with one parameter set"
            + (f", and {len(d.role('validation'))} validation trace(s), not used for tuning: "
               "the defaults and the tuned set re-run on them" if d.role("validation") else "")
            + ". Fidelity per trace and the time with some actuator at a stroke end, the peak "
            "stroke and velocity used (shares of the half-stroke and of the velocity limit); "
            "the combination row is what the run optimised.")
    return dict(groups=groups, text=text)


def _false_cue_setting(spec: Any) -> str:
    """The ``[false_cues]`` rule in words (``docs/false-cues.md``)."""
    if spec.mode == "off":
        return "off: not in the fitness (the paper's objective); the verdict still judges them"
    what = (f"constraint (a set with more than {fmt(spec.allowed_s)} s of false cue on any "
            "channel of any trace ranks behind every set within it)"
            if spec.mode == "constraint" else
            f"penalty (weight {fmt(spec.weight)} x the time beyond {fmt(spec.allowed_s)} s, "
            "weighted by the size of the cue)")
    return what


def _missing_cue_setting(spec: Any) -> str:
    """The ``[missing_cues]`` rule in words (``docs/false-cues.md``, "Missing cues")."""
    if spec.mode == "off":
        return "off: not in the fitness; the verdict still judges them"
    beyond = {"baseline": " beyond what the hand-scaled baseline misses",
              "defaults": " beyond what the defaults miss", "none": ""}[spec.reference]
    rule = (f"more than {fmt(spec.allowed_s)} s of a vehicle motion never felt{beyond}, on "
            "any channel of any trace")
    if spec.mode == "constraint":
        return f"constraint (a set with {rule} ranks behind every set without)"
    return f"penalty (weight {fmt(spec.weight)} x the violation of {rule})"


def _workspace_setting(ws) -> str:
    """The run's ``[workspace]`` rule in words."""
    text = {"constraint": "constraint (a set at a limit or over the allowed stroke ranks "
                          "behind every one that is not)",
            "penalty": f"penalty (fitness + {fmt(ws.weight)} x violation)",
            "off": "off (fidelity only: end stops are not penalised)"}.get(ws.mode, ws.mode)
    return (f"{text}; allowed stroke use {ws.max_stroke_fraction:.0%}, velocity "
            f"{ws.max_velocity_fraction:.0%} of the limit")


def _parameters(d: ReportData) -> list[dict[str, Any]]:
    rows = []
    for p in d.space.parameters:
        default = d.default_params[p.name]
        tuned = d.tuned_params.get(p.name, math.nan)
        span = p.upper - p.lower
        at_bound = ""
        if span > 0 and math.isfinite(tuned):
            if tuned - p.lower <= BOUND_TOLERANCE * span:
                at_bound = "at lower bound"
            elif p.upper - tuned <= BOUND_TOLERANCE * span:
                at_bound = "at upper bound"
        rows.append(dict(
            name=p.name, unit="" if p.unit == "1" else p.unit, description=p.description,
            lower=fmt(p.lower), upper=fmt(p.upper), default=fmt(default), tuned=fmt(tuned),
            change=(fmt(tuned / default, 3) + "x") if default not in (0, 0.0) else "-",
            note=at_bound,
        ))
    return rows


def _fixed_changed(d: ReportData) -> list[tuple[str, str]]:
    """Fixed parameters the config set away from the FMU defaults."""
    try:
        fmu_defaults = washout_defaults(d.fmus[0].path)
    except Exception:
        return []
    outside = _declared_ranges(d.fmus[0].path, d.config.outside_range)
    rows = []
    for k, v in sorted(d.space.fixed.items()):
        if k not in fmu_defaults or math.isclose(v, fmu_defaults[k]):
            continue
        text = f"{fmt(v)} (FMU default {fmt(fmu_defaults.get(k))}"
        if k in outside:
            lo, hi = outside[k]
            text += (f"; outside its declared range {fmt(lo)}..{fmt(hi)}, set on purpose by "
                     "[search] outside_range")
        rows.append((k, text + ")"))
    return rows


def _declared_ranges(fmu: Path, names: Sequence[str]) -> dict[str, tuple[float, float]]:
    """The FMU's declared [min, max] of ``names`` (-inf/inf where it declares none)."""
    if not names:
        return {}
    import fmpy

    variables = {v.name: v for v in fmpy.read_model_description(str(fmu)).modelVariables}
    return {n: declared_range(variables[n]) for n in names if n in variables}


def _platform_parameters(d: ReportData) -> list[tuple[str, str]]:
    """Platform FMU parameters the config set (``[platform] parameters``)."""
    return [(k, fmt(v)) for k, v in sorted(d.config.platform_parameters.items())]


NO_CLEAR_DELAY = "no clear delay"


def _ed_text(value: float, delay_s: float) -> str:
    """An ED cell: the indicator, or "no clear delay" where the delay is undefined."""
    return NO_CLEAR_DELAY if math.isnan(delay_s) else fmt(value)


def _indicators(d: ReportData) -> dict[str, Any]:
    spec = d.config.fitness
    rows = []
    for dof in MOTION:
        cells = []
        for m in METRICS:
            b = float(d.indicators_before.loc[dof, m])
            a = float(d.indicators_after.loc[dof, m])
            cls = "better" if a < b - 1e-9 else ("worse" if a > b + 1e-9 else "")
            used = dof in spec.dofs and m in spec.metrics
            tb, ta = fmt(b), fmt(a)
            if m == "ED":
                tb = _ed_text(b, float(d.delays_before[dof]))
                ta = _ed_text(a, float(d.delays_after[dof]))
                if NO_CLEAR_DELAY in (tb, ta):
                    cls = ""
            cells.append(dict(before=tb, after=ta, cls=cls, used=used))
        rows.append(dict(dof=dof, label=plots.DOF_LABELS[dof], used=dof in spec.dofs,
                         cells=cells))
    ed_note = (f"ED = 1 + |delay| (s): the shift of the vehicle signal that best correlates "
               f"it (Pearson) with the felt signal, searched within +-{fmt(spec.ed_window_s)} "
               f"s; \"{NO_CLEAR_DELAY}\" where that correlation has no clear peak inside the "
               "window (a constant signal, or the best shift on the window's edge).")
    return dict(metrics=METRICS, rows=rows, fitness_metrics=spec.metrics, ed_note=ed_note,
                thresholds=_thresholds(d))


def _thresholds(d: ReportData) -> list[tuple[str, str]]:
    """The perception thresholds the indicators used, per DoF (empty: perception off)."""
    th = d.config.fitness.thresholds
    if not any(v > 0 for v in th.values()):
        return []
    return [(dof, f"{fmt(plots.display_value(dof, th[dof]), 3)} {plots.DOF_UNITS[dof]}")
            for dof in MOTION]


def _workspace(d: ReportData) -> dict[str, Any]:
    wb, wa = d.before.workspace(), d.after.workspace()
    ub, ua = d.before.workspace_use, d.after.workspace_use
    rows = []
    for i, name in enumerate(wb.index):
        rows.append(dict(name=name,
                         stroke_before=fmt(wb.loc[name, "stroke_fraction"], 3),
                         stroke_after=fmt(wa.loc[name, "stroke_fraction"], 3),
                         limit_before=fmt(wb.loc[name, "limit_time_s"], 3),
                         limit_after=fmt(wa.loc[name, "limit_time_s"], 3),
                         vel_before=fmt(ub.velocity_fraction[i], 3),
                         vel_after=fmt(ua.velocity_fraction[i], 3)))
    pose = []
    for j, dof in enumerate(POSE):
        conv = np.degrees if dof in ROTATIONS else (lambda v: v)
        unit = "deg" if dof in ROTATIONS else "m"
        produced = dof not in d.after.unproduced_dofs

        def peak(r, arr: str, j=j, conv=conv) -> str:
            v = float(np.max(np.abs(conv(getattr(r, arr)[:, j]))))
            return "0" if v < 1e-9 else fmt(v, 3)

        pose.append(dict(dof=POSE_LABELS[dof], unit=unit, produced=produced,
                         cmd_before=peak(d.before, "commanded_pose"),
                         act_before=peak(d.before, "actual_pose"),
                         cmd_after=peak(d.after, "commanded_pose"),
                         act_after=peak(d.after, "actual_pose")))
    have = bool(len(wb)) and np.isfinite(wb["stroke_fraction"].to_numpy(dtype=float)).any()
    rng = d.limits.actuator_range_m
    v_lim = d.limits.actuator_velocity_limit_m_s
    return dict(actuators=rows, pose=pose, have_actuators=have,
                unproduced=list(d.after.unproduced_dofs),
                limit_before=fmt(ub.limit_time_s, 3), limit_after=fmt(ua.limit_time_s, 3),
                range=f"{fmt(rng[0])} to {fmt(rng[1])} m" if rng else "unknown",
                velocity_limit=f"{fmt(v_lim, 3)} m/s" if v_lim else "unknown",
                max_stroke=fmt(d.config.workspace.max_stroke_fraction, 3),
                mode=d.config.workspace.mode,
                duration=f"{d.trace.duration_s:.1f} s")


def _omct(d: ReportData) -> dict[str, Any] | None:
    if d.omct is None:
        return None
    crit = d.omct.criteria
    out: dict[str, Any] = dict(criteria=crit.name, approximate=crit.approximate,
                               note=crit.note, source=d.omct.tuned.source,
                               reference=crit.reference, sinacori_source=SINACORI_SOURCE)
    fid = []
    both = {k: sinacori_fidelity(r) for k, r in (("before", d.omct.defaults),
                                                  ("after", d.omct.tuned))}
    for test in d.omct.tuned.tests:
        if test.id not in both["after"]:
            continue
        row = dict(test=test.label)
        for key, res in (("before", d.omct.defaults), ("after", d.omct.tuned)):
            pts = res.points
            p = pts[(pts["test"] == test.id) & np.isclose(pts["frequency_rad_s"], 1.0)]
            g = float(p["gain"].iloc[0]) if len(p) else math.nan
            ph = phase_distortion_deg(float(p["phase_deg"].iloc[0])) if len(p) else math.nan
            row[key] = f"{both[key][test.id]} (gain {fmt(g, 3)}, {fmt(ph, 3)} deg)"
        fid.append(row)
    out["fidelity"] = fid
    summary = []
    for key, res in (("defaults", d.omct.defaults), ("tuned", d.omct.tuned)):
        chk = check(res, crit)
        n_chk = int(chk["in_range"].notna().sum())
        n_in = int((chk["in_range"] == True).sum())  # noqa: E712 (nullable booleans)
        summary.append(dict(what=key, in_range=f"{n_in} of {n_chk}",
                            penalty=fmt(criteria_penalty(res, crit))))
    out["summary"] = summary
    out["notes"] = list(d.omct.tuned.notes)
    return out


PARETO_TABLE_ROWS = 60
"""Most front rows listed in the report (the chosen one always; all of them in front.csv)."""


def _pareto_limits(d: ReportData, objectives: tuple[str, ...]) -> dict[str, float]:
    """The allowed value of each objective that is a share of a platform limit."""
    ws = d.config.workspace
    allowed = {"peak_stroke_fraction": ws.max_stroke_fraction,
               "peak_pose_fraction": ws.max_stroke_fraction,
               "peak_velocity_fraction": ws.max_velocity_fraction}
    return {c: float(allowed[c]) for c in objectives[:2] if c in allowed}


def _pareto(d: ReportData) -> dict[str, Any] | None:
    """The Pareto section of a multi-objective run: text, figure, caption and front table."""
    p = d.pareto
    if p is None or len(p.objectives) < 2:
        return None
    a, b = p.objectives[:2]
    base = d.aggregates.get("tuning", (d.before, d.after))[0]
    defaults = {"fidelity": base.fidelity, "fitness": base.fitness,
                **base.workspace_use.to_record(),
                **(base.false_cue_use.to_record() if base.false_cue_use is not None else {})}

    def what(column: str) -> str:
        if column.startswith("false_cue"):
            return "false cues"
        if column.startswith("missing_cue"):
            return "missing cues"
        return "workspace use" if column in WORKSPACE_RECORD_KEYS else column

    heading = f"Trade-off: {what(a)} against {what(b)}"
    n_ok = int(p.evaluations["error"].isna().sum()) if "error" in p.evaluations else \
        len(p.evaluations)
    text = (("Provisional (the run is not finished): " if p.provisional else "")
            + f"{p.optimizer} kept {len(p.front)} non-dominated sets of "
            f"{len(p.evaluations)} evaluations ({len(p.evaluations) - n_ok} failed), "
            f"minimising {', '.join(p.objectives)}"
            + (f" under the constraint {p.violation} = 0" if p.violation else
               " with no workspace constraint (every set counts as feasible)") + ". ")
    row = p.front[p.front["eval"] == p.chosen] if p.chosen is not None else p.front.iloc[:0]
    if len(row):
        r = row.iloc[0]
        text += (f"The rule \"{p.select}\" chose evaluation {p.chosen}: {a} {fmt(r[a])}, "
                 f"{b} {fmt(r[b])}" + (f" ({p.note})" if p.note else "") + "; the other "
                 "sets of the front trade one for the other and can be picked by hand "
                 "(front.csv of the run).")
        if p.feasible is False:
            text += " No set was feasible: the chosen one is the least violating."
        if p.provisional:
            text += (" Until the run finishes, the tuned set shown elsewhere in this report "
                     "is the lowest fitness so far.")
    else:
        text += "No set of the front was chosen."
    if len(p.objectives) > 2:
        text += (f" The figure shows the first two of the {len(p.objectives)} objectives; "
                 "the table lists them all.")
    limits = _pareto_limits(d, p.objectives)
    fig = partial(plots.pareto_figure, p.evaluations, p.front, p.objectives, p.violation,
                  p.chosen, defaults, rule=p.select, note=p.note, limits=limits)
    caption = (f"{a} against {b} for every evaluation of {p.optimizer} (grey; red x: "
               "infeasible), the non-dominated sets joined by a step line (blue), the run's "
               "set (star, with the rule that chose it) and the defaults (orange)"
               + ("; dashed: the allowed share" if limits else "") + ".")
    cols = [*p.objectives, *([p.violation] if p.violation else []), "fitness"]
    cols = [c for c in dict.fromkeys(cols) if c in p.front.columns]
    shown = p.front
    if len(shown) > PARETO_TABLE_ROWS:
        shown = shown[(shown.index < PARETO_TABLE_ROWS) | (shown["eval"] == p.chosen)]
    table = dict(
        columns=cols,
        rows=[dict(eval=int(r["eval"]), chosen=int(r["eval"]) == p.chosen,
                   cells=[fmt(r[c], 5) for c in cols]) for _, r in shown.iterrows()],
        more=len(p.front) - len(shown),
    )
    return dict(text=text, figure=fig, caption=caption, key="pareto", table=table,
                heading=heading)


def _convergence(d: ReportData) -> list[dict[str, Any]]:
    rows = []
    for o in d.optimizers:
        reasons = o.state.get("stop_reasons") or {}
        rows.append(dict(
            name=o.name, best=o.name == d.best_optimizer,
            n=o.n_recorded, failed=o.n_failed, fitness=fitness_text(o.best_fitness),
            elapsed=_duration(o.elapsed_s), status=o.state.get("status", "?"),
            stop=", ".join(f"{k}: {v}" for k, v in reasons.items()) or "-",
            rate=fmt(o.n_recorded / o.elapsed_s, 3) if o.elapsed_s > 0 else "-",
        ))
    return rows


FigureJob = render.FigureJob


def make_report(d: ReportData) -> Report:
    """The template context and figures of a collected run, drawn and rendered here."""
    jobs, pareto = _figure_jobs(d)
    figures = [(key, caption, draw()) for key, caption, draw in jobs]
    images = {key: plots.png_img(plots.to_png(fig), f"figure {key}") for key, _, fig in figures}
    rep = Report(context=_context(d, jobs, pareto, images))
    rep.figures = figures
    return rep


def _figure_jobs(d: ReportData) -> tuple[list[FigureJob], dict[str, Any] | None]:
    """The report's figures, in the order the page shows them, not drawn yet (each a
    call), and the Pareto section (None for a single-objective run)."""
    names = d.space.names
    lower, upper = d.space.lower, d.space.upper
    default = np.array([d.default_params[n] for n in names])
    tuned = np.array([d.tuned_params[n] for n in names])
    units = [p.unit for p in d.space.parameters]
    figs: list[FigureJob] = []
    if names:
        figs.append(("parameters", "Tuned parameters within their search bounds (orange: "
                     "default, blue: tuned).",
                     partial(plots.parameters_figure, names, lower, upper, default, tuned,
                             units)))
    first = (f"Trace {d.per_trace[0].label} ({d.per_trace[0].role}; the other traces "
             "follow in the per-trace section). " if d.multi else "")
    perceived = getattr(d.config.fitness, "compare", "felt") == "perceived"
    th = d.config.fitness.thresholds
    cue_th = cue_thresholds(th)

    def cues(t: Any) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        return false_cue_samples(t.before, th), false_cue_samples(t.after, th)

    figs.append(("signals", first + "Vehicle (black) against felt motion at the head, per "
                 "DoF: defaults (left, orange) and tuned (right, blue). Angular velocity in "
                 "deg/s." + (" The indicators compared the perceived versions of these "
                             "signals (next figure)." if perceived else "") + CUE_CAPTION,
                 partial(plots.signals_figure, d.before.time_s, d.before.vehicle,
                         d.before.felt, d.after.felt,
                         fidelity=None if perceived else (d.before.fidelity, d.after.fidelity),
                         cues=cues(d), thresholds=cue_th)))
    if _comparison(d.config.fitness)["perceived"] and d.before.perceived_felt is not None \
            and d.after.perceived_felt is not None:
        figs.append(("perceived", first + "What the indicators compared: the vehicle's "
                     "motion (black) and the seat's felt motion, both through the vestibular "
                     "models (semicircular canals: perceived angular velocity; otoliths: "
                     "perceived specific force), defaults (left, orange) and tuned (right, "
                     "blue). Angular velocity in deg/s.",
                     partial(plots.signals_figure, d.before.time_s,
                             d.before.perceived_vehicle, d.before.perceived_felt,
                             d.after.perceived_felt,
                             fidelity=(d.before.fidelity, d.after.fidelity),
                             labels=PERCEIVED_LABELS)))
    runs = [(o.name, o.evaluations, o.elapsed_s) for o in d.optimizers]
    agg_before = d.aggregates.get("tuning", (d.before, d.after))[0]
    figs.append(("convergence", "Convergence of every optimizer of the run; dashed: the "
                 "defaults' fitness.", partial(plots.convergence_figure, runs,
                                               agg_before.fitness,
                                               WORKSPACE_CONSTRAINT_OFFSET)))
    ws = _workspace(d)
    max_stroke = d.config.workspace.max_stroke_fraction
    pose_limits = dict(d.limits.pose_limits)
    figs.append(("pose", "Platform pose against time: commanded by the washout (dashed) "
                 "and reached by the platform (solid), defaults (left) and tuned set "
                 "(right)" + ("; red: the platform's pose limits." if pose_limits else
                              "; the platform states no pose limits (its limits are the "
                              "actuators' strokes, below)."),
                 partial(plots.pose_figure, d.before.time_s,
                         (d.before.commanded_pose, d.after.commanded_pose),
                         (d.before.actual_pose, d.after.actual_pose),
                         pose_limits, d.after.unproduced_dofs)))
    if ws["have_actuators"]:
        margin_mm = d.limits.limit_margin_m * 1000
        figs.append(("actuators", first + "Actuator lengths against time, defaults (top) "
                     "and tuned "
                     "set (bottom): red lines the stroke ends, dashed orange the allowed "
                     f"stroke use ({max_stroke:.0%} of the half-stroke), shaded "
                     f"red where an actuator is within {margin_mm:g} mm of a "
                     "stroke end (on its end stop: the platform cannot follow the command).",
                     partial(
                         plots.actuator_figure,
                         d.before.time_s,
                         (d.before.actuator_length_m, d.after.actuator_length_m),
                         d.limits.actuator_range_m, max_stroke,
                         (d.before.workspace_use.limit_time_s,
                          d.after.workspace_use.limit_time_s),
                         d.limits.limit_margin_m)))
        figs.append(("workspace", "Workspace use per actuator: peak stroke used (1 = a "
                     "stroke end reached) and time spent at a stroke limit.",
                     partial(plots.workspace_figure, d.before.workspace(), d.after.workspace())))
    for t in d.per_trace[1:] if d.multi else []:
        key = f"trace:{t.role}:{t.label}"
        figs.append((f"{key}:signals", f"Trace {t.label} ({t.role}): vehicle (black) against "
                     "felt motion, defaults (left) and tuned (right)." + CUE_CAPTION,
                     partial(plots.signals_figure, t.before.time_s, t.before.vehicle,
                             t.before.felt, t.after.felt,
                             fidelity=(t.before.fidelity, t.after.fidelity),
                             cues=cues(t), thresholds=cue_th)))
        if ws["have_actuators"]:
            figs.append((f"{key}:actuators", f"Trace {t.label} ({t.role}): actuator lengths, "
                         "defaults (top) and tuned set (bottom), stroke ends red, the allowed "
                         "stroke use dashed orange.",
                         partial(
                             plots.actuator_figure,
                             t.before.time_s,
                             (t.before.actuator_length_m, t.after.actuator_length_m),
                             d.limits.actuator_range_m, max_stroke,
                             (t.before.workspace_use.limit_time_s,
                              t.after.workspace_use.limit_time_s),
                             d.limits.limit_margin_m)))
    pareto = _pareto(d)
    if pareto is not None:
        figs.append(("pareto", pareto.pop("caption"), pareto.pop("figure")))
    for key, fig in omct_jobs(d.omct.tuned, d.omct.criteria) if d.omct else []:
        figs.append((f"omct:{key}", "OMCT-style test of the tuned set (linear model, ideal "
                     "platform): line = model, markers = the 12 OMCT frequencies, green "
                     "o in range, red x out of range; shaded: the APPROXIMATE default ranges.",
                     fig))
    return figs, pareto


def _context(d: ReportData, figs: list[FigureJob], pareto: dict[str, Any] | None,
             images: dict[str, str]) -> dict[str, Any]:
    """The template's context: every section's text and tables, and ``images``, each
    figure's ``<img>`` element by key."""
    captions = {key: cap for key, cap, _ in figs}
    agg_before, agg_after = d.aggregates.get("tuning", (d.before, d.after))
    ws = _workspace(d)
    comparison = _comparison(d.config.fitness)
    comparison["perceived"] = any(key == "perceived" for key, _, _ in figs)
    per_trace_keys = [key for key, _, _ in figs if key.startswith("trace:")]
    b, a = agg_before.fitness, agg_after.fitness
    fb, fa = agg_before.fidelity, agg_after.fidelity
    base = d.baseline
    ref = base.fidelity if base is not None else fb  # the gain's reference (the verdict's)
    v = verdict(d)
    return dict(
        title=f"mcatune tuning report: {d.name}",
        washout_model=model_label(d.fmus[0].model_name or d.fmus[0].path.stem),
        name=d.name, finished=d.finished,
        verdict=_verdict(v),
        fitness_before=fitness_text(b), fitness_after=fitness_text(a),
        fidelity_before=fmt(fb, 5), fidelity_after=fmt(fa, 5),
        fitness_differs=not (math.isclose(b, fb) and math.isclose(a, fa)),
        recorded_best=fitness_text(d.recorded_best_fitness, 6),
        improvement=fmt(100 * (ref - fa) / (ref - 1), 3) if ref > 1 else "-",
        improvement_of="the hand-scaled baseline's" if base is not None else "the defaults'",
        baseline_fidelity=None if base is None else fmt(base.fidelity, 5),
        baseline_scale=None if base is None else fmt(base.scale, 3),
        success=v.overall != RED and fa < ref,
        best_optimizer=d.best_optimizer,
        n_evaluations=sum(o.n_recorded for o in d.optimizers),
        settings=_settings(d),
        fmus=[dict(role=f.role, path=str(f.path), sha256=f.sha256, model=f.model_name,
                   tool=f.generation_tool, generated=f.generated, guid=f.guid,
                   changed=f.changed_since_run) for f in d.fmus],
        parameters=_parameters(d), fixed_changed=_fixed_changed(d),
        platform_parameters=_platform_parameters(d),
        n_fixed=len(d.space.fixed),
        indicators=_indicators(d),
        comparison=comparison,
        workspace=ws,
        omct=_omct(d), omct_error=d.omct_error,
        omct_keys=[k for k, _, _ in figs if k.startswith("omct:")],
        convergence=_convergence(d),
        pareto=pareto,
        per_trace=_per_trace(d), per_trace_keys=per_trace_keys,
        indicators_scope=(f"{d.config.aggregate} over the {len(d.role('tuning'))} tuning "
                          "traces" if len(d.role("tuning")) > 1 else ""),
        images=images, captions=captions,
        notes=d.notes, config_text=d.config_text,
    )


VERDICT_WORDS = {
    "green": "nothing found wrong",
    "amber": "usable with care: see the amber lines",
    "red": "not fit for the platform as it stands: see the red lines",
}


def _verdict(v: Verdict) -> dict[str, Any]:
    return dict(overall=v.overall, words=VERDICT_WORDS[v.overall],
                checks=[dict(key=c.key, title=c.title, level=c.level, text=c.text)
                        for c in v.checks])


def render_html(rep: Report) -> str:
    """The report as one self-contained HTML document."""
    return _template().render(**rep.context)


@cache
def _template() -> Any:
    """The report's jinja2 template, compiled once per process."""
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(Path(__file__).parent)),
        autoescape=jinja2.select_autoescape(["html"]),
        trim_blocks=True, lstrip_blocks=True, undefined=jinja2.StrictUndefined,
    )
    return env.get_template(TEMPLATE)


def build_report(run_dir: str | Path, out_dir: str | Path, progress: render.Progress = None
                 ) -> tuple[Path, Path]:
    """Write ``report.html`` and ``report.pdf`` for the run in ``run_dir`` into ``out_dir``.

    Re-evaluates the defaults and the best parameters once each (in an isolated worker)."""
    with render.pdf_helper_ahead():  # WeasyPrint imported while the data are collected
        return write_report(collect(Run.open(run_dir)), out_dir, progress=progress)


def write_report(data: ReportData, out_dir: str | Path, chosen_by: str | None = None,
                 progress: render.Progress = None, parallel: bool = True
                 ) -> tuple[Path, Path]:
    """Write ``report.html`` and ``report.pdf`` of already collected report data, each
    whole (:func:`mcatune.files.write_whole`): a full disk leaves the previous report as
    it was and is one :class:`~mcatune.files.WriteError` naming the file (and
    ``chosen_by``, the option or key that chose ``out_dir``, when given). The figures are
    drawn on two cores and the PDF is written by a helper process when ``parallel``
    (:mod:`mcatune.report.render`); ``progress`` gets a line per stage."""
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriteError(out, exc, chosen_by) from exc
    jobs, pareto = _figure_jobs(data)
    context: dict[str, Any] = {}

    def prepare() -> None:
        """The page but its figures, made while the helper draws its share of them."""
        context.update(_context(data, jobs, pareto, {}))
        _template()

    def html(images: dict[str, str]) -> str:
        if not context:
            prepare()
        return render_html(Report(context={**context, "images": images}))

    html_path, pdf_path = out / HTML_NAME, out / PDF_NAME
    render.render_report_files(jobs, html, html_path, pdf_path, chosen_by, progress,
                               parallel=parallel, prepare=prepare)
    return html_path, pdf_path
