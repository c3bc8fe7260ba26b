"""Seeing one or more evaluations: vehicle vs felt per DoF, commanded and actual pose,
actuator lengths with their stroke ends (``simulate --plot``, ``compare``, the API's
``Evaluation.plot()``: :func:`plot_result`), and an indicators table as HTML (notebooks'
``_repr_html_``: :func:`result_html`). The evaluation stage does not draw: these functions
take its :class:`~mcatune.evaluation.results.EvaluationResult`.

Figures overlay any number of evaluations (one colour each) on the vehicle's signal; they
are drawn with the report's building blocks (:mod:`mcatune.report.plots`: page width, text
sizes, min/max envelopes, DoF labels and units, limit style), so they look like the
report's two-column (defaults | tuned) figures, which cannot show one or three sets.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure

import mcatune.report.plots as plots
from mcatune.conventions import MOTION, POSE, ROTATIONS
from mcatune.errors import ConfigError, RunError
from mcatune.evaluation.results import EvaluationResult
from mcatune.evaluation.workspace import WorkspaceLimits
from mcatune.files import write_whole
from mcatune.report.format import fmt
from mcatune.report.pages import esc, figure_html, page_html

PLOT_SUFFIXES = (".png", ".html")
POSE_SPAN = {"m": 0.02, "deg": 2.0}
"""Smallest y range of a pose plot (m, deg): a DoF that does not move looks flat."""


@dataclass(frozen=True)
class Curve:
    """One evaluation to draw: its label and result."""

    label: str
    result: EvaluationResult


def colors(n: int) -> list[str]:
    """One colour per evaluation: the report's tuned blue first, then its optimizer colours."""
    base = [plots.COLORS["after"], plots.COLORS["before"],
            *[c for c in plots.OPTIMIZER_COLORS if c != plots.COLORS["after"]]]
    return [base[i % len(base)] for i in range(n)]


def _span(lo: float, hi: float, span: float) -> tuple[float, float]:
    if hi - lo < span:
        mid = 0.5 * (hi + lo)
        lo, hi = mid - span / 2, mid + span / 2
    pad = 0.05 * (hi - lo)
    return lo - pad, hi + pad


def draw_felt(container: Any, curves: Sequence[Curve], dofs: Sequence[str] = MOTION) -> None:
    """Per DoF, the vehicle (black) and each curve's felt motion at the head."""
    axes = container.subplots(len(dofs), 1, sharex=True, squeeze=False)[:, 0]
    cols = colors(len(curves))
    r0 = curves[0].result
    for ax, dof in zip(axes, dofs, strict=True):
        j = MOTION.index(dof)
        conv = np.degrees if dof.startswith("w_") else (lambda v: v)
        v = conv(r0.vehicle[:, j])
        series = [conv(c.result.felt[:, j]) for c in curves]
        lo = min(float(np.min(v)), *(float(np.min(s)) for s in series))
        hi = max(float(np.max(v)), *(float(np.max(s)) for s in series))
        ax.plot(*plots.envelope(r0.time_s, v), color=plots.COLORS["vehicle"], lw=0.8)
        for c, s, col in zip(curves, series, cols, strict=True):
            ax.plot(*plots.envelope(c.result.time_s, s), color=col, lw=0.7)
        ax.set_ylim(*_span(lo, hi, plots.MIN_SPAN[dof[0]]))
        ax.set_ylabel(f"{plots.DOF_LABELS[dof]}\n[{plots.DOF_UNITS[dof]}]")
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title("vehicle (black) vs felt at the head")


def draw_pose(container: Any, curves: Sequence[Curve],
              pose_limits: dict[str, tuple[float, float]] | None = None) -> None:
    """Per pose DoF, each curve's commanded (dashed) and actual (solid) pose, with the
    platform's pose limits (red) where known."""
    axes = container.subplots(len(POSE), 1, sharex=True, squeeze=False)[:, 0]
    cols = colors(len(curves))
    limits = dict(pose_limits or {})
    for ax, dof in zip(axes, POSE, strict=True):
        j = POSE.index(dof)
        rot = dof in ROTATIONS
        conv = np.degrees if rot else (lambda v: v)
        unit = "deg" if rot else "m"
        values = []
        for c, col in zip(curves, cols, strict=True):
            cmd, act = conv(c.result.commanded_pose[:, j]), conv(c.result.actual_pose[:, j])
            ax.plot(*plots.envelope(c.result.time_s, cmd), color=col, lw=0.7,
                    ls=(0, (3, 2)), alpha=0.85)
            ax.plot(*plots.envelope(c.result.time_s, act), color=col, lw=0.8)
            values += [cmd, act]
        lo = min(float(np.min(v)) for v in values)
        hi = max(float(np.max(v)) for v in values)
        if dof in limits:
            for b in limits[dof]:
                b = float(conv(np.asarray(b)))
                ax.axhline(b, **plots.LIMIT_STYLE)
                lo, hi = min(lo, b), max(hi, b)
        ax.set_ylim(*_span(lo, hi, POSE_SPAN[unit]))
        ax.set_ylabel(f"{dof} [{unit}]")
        ax.grid(True, lw=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title("platform pose: commanded (dashed) and actual (solid)"
                      + ("; red: pose limits" if limits else ""))


def draw_actuators(container: Any, curves: Sequence[Curve],
                   range_m: tuple[float, float] | None = None) -> None:
    """Actuator lengths, one panel per curve, with the stroke ends (red)."""
    with_act = [c for c in curves if c.result.actuator_length_m.shape[1]]
    if not with_act:
        ax = container.subplots()
        ax.text(0.5, 0.5, "the platform reports no actuator lengths", ha="center",
                va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return
    axes = container.subplots(len(with_act), 1, sharex=True, sharey=True, squeeze=False)[:, 0]
    tab = matplotlib.colormaps["tab10"].colors
    for ax, c in zip(axes, with_act, strict=True):
        lengths = c.result.actuator_length_m
        for i in range(lengths.shape[1]):
            ax.plot(*plots.envelope(c.result.time_s, lengths[:, i]), color=tab[i % 10],
                    lw=0.7, label=f"{i + 1}")
        if range_m is not None:
            for b in range_m:
                ax.axhline(b, **plots.LIMIT_STYLE)
            pad = 0.08 * (range_m[1] - range_m[0])
            ax.set_ylim(range_m[0] - pad, range_m[1] + pad)
        use = getattr(c.result, "workspace_use", None)
        extra = f": {use.limit_time_s:.3g} s at a stroke end" if use is not None else ""
        ax.set_title(f"{c.label}{extra}")
        ax.set_ylabel("length [m]")
        ax.grid(True, lw=0.3)
    axes[0].legend(title="actuator", ncol=min(lengths.shape[1], 6), loc="upper right",
                   fontsize=6, title_fontsize=6)
    axes[-1].set_xlabel("time [s]" + ("; red: stroke ends" if range_m else ""))


def _legend(fig: Any, curves: Sequence[Curve]) -> None:
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=plots.COLORS["vehicle"], lw=1.2)]
    handles += [Line2D([], [], color=col, lw=1.2) for col in colors(len(curves))]
    fig.legend(handles, ["vehicle", *[c.label for c in curves]], loc="outside upper center",
               ncol=min(len(curves) + 1, 5), frameon=False)


def figures(curves: Sequence[Curve], limits: WorkspaceLimits | None = None
            ) -> list[tuple[str, Figure]]:
    """The three figures (felt, pose, actuators) with captions; ``limits``: a
    :class:`~mcatune.evaluation.workspace.WorkspaceLimits` (stroke ends, pose limits) or None."""
    range_m = getattr(limits, "actuator_range_m", None)
    pose_limits = dict(getattr(limits, "pose_limits", ()) or ())
    out = []
    with matplotlib.rc_context(plots.RC):
        fig = plots.new_figure(1.3 * len(MOTION) + 0.6)
        draw_felt(fig, curves)
        _legend(fig, curves)
        out.append(("Vehicle (black) against the motion felt at the head, per DoF; angular "
                    "velocity in deg/s.", fig))
        fig = plots.new_figure(1.2 * len(POSE) + 0.6)
        draw_pose(fig, curves, pose_limits)
        _legend(fig, curves)
        out.append(("Platform pose from neutral: commanded by the washout (dashed) and "
                    "reached by the platform (solid).", fig))
        n_act = max(1, sum(1 for c in curves if c.result.actuator_length_m.shape[1]))
        fig = plots.new_figure(1.0 + 1.7 * n_act)
        draw_actuators(fig, curves, range_m)
        out.append(("Actuator lengths with the stroke ends (red).", fig))
    return out


def plot_result(result: EvaluationResult, limits: WorkspaceLimits | None = None,
                label: str = "felt") -> Figure:
    """One evaluation on one tall figure: felt per DoF, pose, actuator lengths, with the
    platform's stroke ends and pose limits from ``limits`` (what the API's
    ``Evaluation.plot()`` returns)."""
    curves = [Curve(label, result)]
    range_m = getattr(limits, "actuator_range_m", None)
    pose_limits = dict(getattr(limits, "pose_limits", ()) or ())
    with matplotlib.rc_context(plots.RC):
        fig = Figure(figsize=(plots.WIDTH_IN, 18.0), layout="constrained")
        top, mid, bottom = fig.subfigures(3, 1, height_ratios=[6.6, 6.0, 2.6])
        draw_felt(top, curves)
        draw_pose(mid, curves, pose_limits)
        draw_actuators(bottom, curves, range_m)
    return fig


def check_plot_path(path: Path, force: bool = False) -> None:
    """A --plot file name: .png or .html, in an existing directory, new unless ``force``."""
    if path.suffix.lower() not in PLOT_SUFFIXES:
        raise ConfigError(f"--plot {path}: use a .png or .html file name")
    if path.exists() and not force:
        raise RunError(f"--plot {path} exists; choose another or add --force to replace it")
    if not path.parent.is_dir():
        raise ConfigError(f"--plot {path}: directory {path.parent} does not exist")


def save_plot(result: EvaluationResult, path: Path, title: str = "",
              limits: WorkspaceLimits | None = None) -> Path:
    """``.png``: :func:`plot_result`; ``.html``: the three figures (inline SVG) and the
    indicators table, in the report's style."""
    if path.suffix.lower() == ".png":
        fig = plot_result(result, limits)
        if title:
            fig.suptitle(title, fontsize=8)
        write_whole(path, lambda p: fig.savefig(p, dpi=130), chosen_by="--plot",
                    keep_suffix=True)
        return path
    figs = figures([Curve("felt", result)], limits)
    body = result_html(result) + "\n" + "\n".join(
        figure_html(f, cap, f"p{i}") for i, (cap, f) in enumerate(figs))
    write_whole(path, page_html(title or "mcatune simulation", "One evaluation: vehicle "
                                "trace through the washout and platform FMUs.", body),
                chosen_by="--plot")
    return path


def result_html(result: EvaluationResult) -> str:
    """An HTML fragment: fitness, fidelity, workspace figures and the indicators table
    (a notebook's ``_repr_html_`` of an evaluation)."""
    use = getattr(result, "workspace_use", None)
    facts = [("fitness", fmt(result.fitness, 6))]
    if getattr(result, "fidelity", None) is not None:
        facts.append(("fidelity (indicators only)", fmt(result.fidelity, 6)))
    if use is not None:
        facts += [("peak stroke used", fmt(use.peak_stroke_fraction, 3)),
                  ("time at a stroke end", f"{fmt(use.limit_time_s, 3)} s"),
                  ("workspace feasible", "yes" if use.feasible else "no")]
    if result.unproduced_dofs:
        facts.append(("not produced by the platform", ", ".join(result.unproduced_dofs)))
    ind = result.indicators
    head = "".join(f'<th style="text-align:right">{esc(c)}</th>' for c in ind.columns)
    rows = "".join(
        f"<tr><th>{esc(dof)}</th>"
        + "".join(f'<td style="text-align:right">{fmt(v, 4)}</td>' for v in row)
        + "</tr>" for dof, row in zip(ind.index, ind.to_numpy(dtype=float), strict=True))
    kv = "".join(f"<tr><th style='text-align:left'>{esc(k)}</th><td>{esc(v)}</td></tr>"
                 for k, v in facts)
    return (f"<div><table>{kv}</table><table><tr><th>DoF</th>{head}</tr>{rows}</table>"
            "<p style='font-size:0.85em;color:#555'>indicators per DoF "
            "(mcatune.evaluation.indicators)</p></div>")
