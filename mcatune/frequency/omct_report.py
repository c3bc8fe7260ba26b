"""Presentation of OMCT results: the Bode-style figure and the text the CLI prints.

The figure is a bare :class:`matplotlib.figure.Figure` (no pyplot, so no GUI backend; it
renders with Agg on ``savefig``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from mcatune.frequency.criteria import (
    Criteria,
    check,
    criteria_penalty,
    omct_frame,
    phase_distortion_deg,
    sinacori_fidelity,
)
from mcatune.frequency.omct_catalog import OmctTest
from mcatune.frequency.omct_result import OmctResult

if TYPE_CHECKING:
    from matplotlib.figure import Figure

APPROXIMATE_NOTE = (
    "ranges are APPROXIMATE placeholders, not the ICAO 9625 OMCT envelopes (not public here)"
)
COLUMNS = 5


def display_gain(test: OmctTest) -> tuple[float, str]:
    """The factor from a test's gain (SI: rad for angles) to the gain a figure shows, and
    its unit: angles in deg, as every plot shown to people (a cross-coupling test's
    (m/s^2)/(rad) is shown in (m/s^2)/(deg), its rad/(m/s^2) in deg/(m/s^2)); the
    frequency stays in rad/s, the OMCT's own unit of its twelve test frequencies."""
    factor = 1.0
    if test.output_kind != test.input_kind:
        factor = math.degrees(1.0) if test.output_kind == "angle" else math.radians(1.0)
    return factor, test.unit.replace("rad", "deg")


def plot_omct(result: OmctResult, criteria: Criteria | None = None) -> Figure:
    """Gain (top) and phase (bottom) against frequency (log) for each test of ``result``:
    the model curve as a line, the test points marked ``o`` in range (green), ``x`` out
    (red) or ``.`` without a range (grey), the ranges shaded; gains with angles in deg
    (:func:`display_gain`)."""
    # matplotlib only when a figure is drawn: importing it costs 0.3-0.7 s, which the
    # verdict (it imports this package for the criteria) would pay for nothing
    from matplotlib.figure import Figure

    tests = result.tests
    ncol = min(COLUMNS, max(1, len(tests)))
    nrow = 2 * math.ceil(len(tests) / ncol)
    fig = Figure(figsize=(3.3 * ncol, 2.3 * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False)
    chk = check(result, criteria) if criteria is not None else None
    for k, test in enumerate(tests):
        r, c = 2 * (k // ncol), k % ncol
        ax_g, ax_p = axes[r, c], axes[r + 1, c]
        pts = result.points[result.points["test"] == test.id]
        k_gain, gain_unit = display_gain(test)
        w = pts["frequency_rad_s"].to_numpy(dtype=float)
        phase_plot = (chk.loc[pts.index, "phase_checked_deg"] if chk is not None
                      else pts["phase_deg"])
        if result.curves is not None:
            cur = result.curves[result.curves["test"] == test.id]
            wc = cur["frequency_rad_s"].to_numpy(dtype=float)
            shift = (phase_plot - pts["phase_deg"]).to_numpy(dtype=float)
            ph_c = _on_branch(wc, cur["phase_deg"].to_numpy(dtype=float), w, shift)
            ax_g.plot(wc, k_gain * cur["gain"], color="0.5", lw=1, label="model")
            ax_p.plot(wc, ph_c, color="0.5", lw=1)
        if criteria is not None:
            _shade(ax_g, ax_p, criteria, test.id, w, pts["phase_deg"].to_numpy(dtype=float),
                   k_gain)
        status = (chk.loc[pts.index, "in_range"] if chk is not None
                  else pd.Series(pd.NA, index=pts.index, dtype="boolean"))
        for flag, marker, color in ((True, "o", "tab:green"), (False, "x", "tab:red"),
                                    (None, ".", "0.3")):
            sel = status.isna() if flag is None else (status.fillna(not flag) == flag)
            sel = sel.to_numpy(dtype=bool)
            ax_g.plot(w[sel], k_gain * pts["gain"].to_numpy()[sel], marker, color=color,
                      ms=5, ls="none")
            ax_p.plot(w[sel], phase_plot.to_numpy()[sel], marker, color=color, ms=5,
                      ls="none")
        for ax in (ax_g, ax_p):
            ax.set_xscale("log")
            ax.grid(True, which="both", lw=0.3)
        ax_g.set_title(test.label, fontsize=9)
        ax_g.set_ylabel(f"gain [{gain_unit}]", fontsize=8)
        ax_p.set_ylabel("phase [deg]", fontsize=8)
        ax_p.set_xlabel("frequency [rad/s]", fontsize=8)
        ax_g.set_ylim(bottom=0)
    for k in range(len(tests), (nrow // 2) * ncol):
        r, c = 2 * (k // ncol), k % ncol
        axes[r, c].set_visible(False)
        axes[r + 1, c].set_visible(False)
    title = f"OMCT-style tests - {result.source}"
    if criteria is not None:
        title += f"\nranges: {criteria.name}"
        if criteria.approximate:
            title += " - APPROXIMATE, not the ICAO 9625 envelopes"
        title += "; phase on the 360-deg branch closest to each range"
    fig.suptitle(title, fontsize=9)
    return fig


def _on_branch(wc: np.ndarray, phase: np.ndarray, w: np.ndarray, shift: np.ndarray
               ) -> np.ndarray:
    """The model's phase curve moved by the 360-deg shift of the nearest test point (in
    log frequency), broken (NaN) where the shift changes, so curve and points match."""
    if w.size == 0:
        return phase
    shift = np.where(np.isfinite(shift), shift, 0.0)
    idx = np.abs(np.log(wc)[:, None] - np.log(w)[None, :]).argmin(axis=1)
    out = phase + shift[idx]
    out[1:][np.diff(shift[idx]) != 0] = np.nan
    return out


def _shade(ax_g, ax_p, criteria: Criteria, test_id: str, w: np.ndarray,
           phase: np.ndarray, k_gain: float = 1.0) -> None:
    """The test's ranges shaded: gain (times ``k_gain``, :func:`display_gain`), phase."""
    rng = criteria.ranges.get(test_id)
    if rng is None:
        return
    grid = rng.frequency_rad_s
    lo, hi = k_gain * rng.gain_min, k_gain * rng.gain_max
    top = np.nanmax(np.concatenate([hi, lo, [0.0]])) * 1.2
    ax_g.fill_between(grid, np.where(np.isfinite(lo), lo, 0.0), np.where(np.isfinite(hi), hi, top),
                      where=np.isfinite(lo) | np.isfinite(hi), color="tab:green", alpha=0.15,
                      lw=0, step=None)
    plo, phi = rng.phase_min_deg, rng.phase_max_deg
    finite = np.isfinite(plo) | np.isfinite(phi)
    if np.any(finite):
        span = 180.0
        ax_p.fill_between(grid, np.where(np.isfinite(plo), plo, np.nanmin(plo) - span),
                          np.where(np.isfinite(phi), phi, np.nanmax(phi) + span),
                          where=finite, color="tab:green", alpha=0.15, lw=0)


def bode_text(result: OmctResult, criteria: Criteria | None = None) -> str:
    """The tests as text: one block per test (frequency, gain, phase, ranges, in/out and, for
    FMU runs, the model's values and the cause of a difference), then the Sinacori fidelity
    at 1 rad/s, the criteria penalty and the notes."""
    lines = [f"OMCT-style tests: {result.source}"]
    if result.parameters:
        lines.append("parameters: " + ", ".join(f"{k}={v:g}" for k, v in
                                                 sorted(result.parameters.items())))
    else:
        lines.append("parameters: the washout FMU's defaults")
    if criteria is not None:
        lines.append(f"ranges: {criteria.name}"
                     + (f" [{criteria.source}]" if criteria.source else ""))
        if criteria.approximate:
            lines.append(f"NOTE: {APPROXIMATE_NOTE}.")
    df = omct_frame(result, criteria)
    fmu = "gain_model" in df.columns
    for test in result.tests:
        grp = df[df["test"] == test.id]
        lines.append("")
        lines.append(f"Test {test.label}   (OMCT: {test.omct}; gain in {test.unit})")
        head = f"  {'w [rad/s]':>9} {'gain':>9} {'phase':>8}"
        if criteria is not None:
            head += f" {'gain range':>17} {'phase range':>15} {'':>3}"
        if fmu:
            head += f" {'model g':>9} {'model ph':>8}  cause"
        lines.append(head)
        for _, row in grp.iterrows():
            s = f"  {row['frequency_rad_s']:9.3f} {row['gain']:9.4g} {row['phase_deg']:8.1f}"
            if criteria is not None:
                s += (f" {_span(row['gain_min'], row['gain_max'], '.3g'):>17}"
                      f" {_span(row['phase_min_deg'], row['phase_max_deg'], '.0f'):>15}"
                      f" {_mark(row['in_range']):>3}")
            if fmu:
                s += (f" {row['gain_model']:9.4g} {row['phase_model_deg']:8.1f}"
                      f"  {row['cause']}")
            lines.append(s)
    fid = sinacori_fidelity(result)
    if fid:
        lines.append("")
        lines.append("Sinacori-style fidelity at 1 rad/s (high: gain 0.8-1 and phase < 10 deg; "
                     "medium: gain 0.4-1 and phase < 30 deg; low otherwise):")
        pts = result.points
        for test_id, band in fid.items():
            row = pts[(pts["test"] == test_id)
                      & np.isclose(pts["frequency_rad_s"], 1.0)]
            extra = ""
            if len(row):
                g = float(row["gain"].iloc[0])
                d = phase_distortion_deg(float(row["phase_deg"].iloc[0]))
                extra = f"  (gain {g:.3g}, phase distortion {d:.1f} deg)"
            lines.append(f"  {test_id:<6} {band}{extra}")
    if criteria is not None:
        chk = check(result, criteria)
        n_out = int((chk["in_range"] == False).sum())  # noqa: E712 (nullable booleans)
        n_chk = int(chk["in_range"].notna().sum())
        lines.append("")
        lines.append(f"{n_chk - n_out} of {n_chk} checked points in range; "
                     f"penalty {criteria_penalty(result, criteria):.4g} (0 = all in range)")
    if result.notes:
        lines.append("")
        lines.extend(f"note: {n}" for n in result.notes)
    return "\n".join(lines)


def _span(lo: float, hi: float, fmt: str) -> str:
    if not (np.isfinite(lo) or np.isfinite(hi)):
        return "-"
    a = format(lo, fmt) if np.isfinite(lo) else ""
    b = format(hi, fmt) if np.isfinite(hi) else ""
    return f"[{a}, {b}]"


def _mark(flag) -> str:
    if flag is pd.NA or flag is None:
        return ""
    return "in" if bool(flag) else "OUT"
