"""The report's figures (bare matplotlib Figures, no pyplot) and their inline-SVG rendering.

Figures are drawn at the width they are shown (about 7 in: an A4 page less margins), so
the text keeps its size in the PDF. Long signals are downsampled for display with M4
(tsdownsample: the first, last, smallest and largest sample of each pixel-wide bin; Jugel
et al., "M4: a visualization-oriented time series data aggregation", VLDB 2014), which
keeps every peak and draws the same pixels as the raw signal.

The report embeds its figures as PNG (:func:`to_png`, :func:`png_img`) in both the HTML
and the PDF: one rendering per figure, and WeasyPrint draws an image in a fraction of the
time it takes to draw an SVG of thousands of nodes (docs/report.md, "How fast").
``compare`` and ``sensitivity`` pages keep inline SVG (:func:`to_svg`).
"""

from __future__ import annotations

import base64
import io
import math
import re
import textwrap
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from mcatune.conventions import MOTION, POSE, ROTATIONS
from mcatune.evaluation.indicators import REST_VALUES
from mcatune.report.figure_size import announce_size

WIDTH_IN = 7.0
"""Width of every figure (in): the text width of an A4 page with 15 mm margins."""

DPI = 200
"""Resolution of the report's PNG figures (dots per inch at their printed width, 7 in):
twice a screen's 96 px/in, and a printed line of 0.7 pt is 2 dots wide."""

MAX_POINTS = 5600
"""Most points per plotted line: M4's four points per bin, one bin per pixel column of a
figure's whole width at :data:`DPI` (7 in x 200 dpi = 1400 columns; a panel is narrower,
so each of its columns holds one bin or more)."""

DOF_LABELS: dict[str, str] = {
    "f_x": "f_x  sway (X, right)",
    "f_y": "f_y  surge (Y, forward)",
    "f_z": "f_z  heave (Z, up)",
    "w_x": "w_x  pitch rate (about X)",
    "w_y": "w_y  roll rate (about Y)",
    "w_z": "w_z  yaw rate (about Z)",
}
"""Axis meaning of each MOTION channel (mcatune.conventions: X right, Y forward, Z up)."""

DOF_UNITS: dict[str, str] = {d: ("m/s²" if d.startswith("f_") else "deg/s") for d in MOTION}
"""Units shown in the plots: specific force in m/s², angular velocity in deg/s."""

MIN_SPAN = {"f": 0.5, "w": 2.0}
"""Smallest y range of a signal plot: 0.5 m/s^2 (specific force), 2 deg/s (rates), about
three times the perception thresholds (0.17 m/s^2, ~1 deg/s), so a flat channel looks flat."""

COLORS = {"vehicle": "black", "before": "tab:orange", "after": "tab:blue"}
CUE_COLOR = "tab:red"
"""Shading of the samples the verdict counts as false cues."""
OPTIMIZER_COLORS = ("tab:blue", "tab:green", "tab:purple", "tab:red", "tab:brown", "tab:cyan")

RC = {
    "svg.fonttype": "none",
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 7,
    "font.family": "DejaVu Sans",
}
"""Text stays text in the SVG (smaller files, selectable); sizes for a 7-in-wide figure."""


_ROUND = re.compile(r"(\d+\.\d\d)\d+")


def to_svg(fig: Figure, salt: str) -> str:
    """The figure as an inline ``<svg>`` element: no XML prolog, DOCTYPE or metadata (no
    external references), coordinates rounded to 0.01 pt, ids salted to stay unique."""
    buf = io.StringIO()
    with matplotlib.rc_context({**RC, "svg.hashsalt": salt}):
        fig.savefig(buf, format="svg", metadata={"Date": None, "Creator": None,
                                                 "Format": None, "Type": None})
    svg = buf.getvalue()
    svg = svg[svg.index("<svg"):]
    svg = re.sub(r"<metadata>.*?</metadata>\s*", "", svg, flags=re.S)
    svg = re.sub(r'="([^"]*)"', lambda m: '="' + _ROUND.sub(r"\1", m.group(1)) + '"', svg)
    svg = svg.replace('id="', f'id="{salt}-').replace('href="#', f'href="#{salt}-')
    svg = svg.replace("url(#", f"url(#{salt}-")
    return svg


def to_png(fig: Figure, dpi: float = DPI) -> bytes:
    """The figure as a PNG of ``dpi`` dots per inch, opaque white (RGB, no alpha channel:
    WeasyPrint re-encodes a PNG's alpha as a second image, 30 % more PDF time). A figure
    of :func:`new_figure` is drawn on its own canvas, at the resolution it was laid out at,
    so the text sizes measured for its layout are reused (matplotlib caches them per
    renderer and dpi)."""
    from PIL import Image

    with matplotlib.rc_context(RC):
        old_dpi = fig.dpi
        canvas = _agg_canvas(fig, dpi)
        try:
            fig.patch.set_facecolor("white")
            canvas.draw()
            rgba = np.asarray(canvas.buffer_rgba())
        finally:
            if old_dpi != dpi:
                fig.dpi = old_dpi
    buf = io.BytesIO()
    # compress_level 3: 1.6x faster than the default 6 for 8 % more bytes (the demo's figures)
    Image.fromarray(rgba[..., :3]).save(buf, format="PNG", compress_level=3)
    return buf.getvalue()


def _agg_canvas(fig: Figure, dpi: float) -> Any:
    """The figure's Agg canvas at ``dpi`` (its own if it has one, else a new one)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    if fig.dpi != dpi:
        fig.dpi = dpi
    canvas = fig.canvas
    return canvas if isinstance(canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)


def png_img(png: bytes, alt: str, dpi: float = DPI) -> str:
    """An ``<img>`` element holding ``png`` inline (a ``data:`` URI: the page needs no other
    file), sized to its width in inches at ``dpi`` (the CSS scales it to the page)."""
    from PIL import Image

    with Image.open(io.BytesIO(png)) as im:
        size_px = im.size
    data = base64.b64encode(png).decode("ascii")
    return img_element(f"data:image/png;base64,{data}", size_px, alt, dpi)


def img_element(src: str, size_px: tuple[int, int], alt: str, dpi: float = DPI) -> str:
    """The ``<img>`` element of :func:`png_img` for an image of ``size_px`` at ``src``."""
    w_px, h_px = size_px
    w_in, h_in = w_px / dpi, h_px / dpi
    return (f'<img src="{src}" alt="{_attr(alt)}" '
            f'style="aspect-ratio: {w_px} / {h_px}" width="{round(96 * w_in)}" '
            f'height="{round(96 * h_in)}">')


def _attr(text: str) -> str:
    return (text.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;")
            .replace(">", "&gt;"))


def new_figure(height_in: float) -> Figure:
    """A figure of the report's width, constrained layout, on an Agg canvas at the PNG's
    :data:`DPI` (laid out and drawn at one resolution: :func:`to_png`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    announce_size(WIDTH_IN, height_in)
    with matplotlib.rc_context(RC):
        fig = Figure(figsize=(WIDTH_IN, height_in), layout="constrained", dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


EDGE_PAD_PT = 3.0
"""Space left between the outermost text and the figure's edge (pt)."""
GAP_PAD_PT = 5.0
"""Space left between the texts of two neighbouring panels (pt)."""


def grid_layout(fig: Figure, axes: np.ndarray, legend: Any = None) -> None:
    """Place the panels of ``axes`` (rows x columns, as ``subplots`` made them) with
    margins measured from the texts the panels will draw: tick labels (their strings from
    the locators and formatters), axis labels, titles, offset texts, and ``legend`` (a
    figure legend, put on top). One pass over short strings: constrained layout finds the
    same margins by laying out every panel twice before drawing it, which made it two
    thirds of the twelve-panel figures' time (docs/report.md, "How fast"); the report's
    tests draw these figures at small, unit and large values and check that no label
    touches a neighbour's."""
    fig.set_layout_engine(None)
    renderer = _agg_canvas(fig, DPI).get_renderer()
    # up to three passes, a margin never shrinking: the locators choose their ticks for
    # the panel's size, which a pass changes ("0.05" may become "0.025")
    floor: tuple[np.ndarray, ...] | None = None
    for _ in range(3):
        room = _place(fig, axes, legend, renderer, floor)
        if floor is not None and all(np.array_equal(a, b) for a, b in zip(room, floor,
                                                                        strict=True)):
            break
        floor = room


def _place(fig: Figure, axes: np.ndarray, legend: Any, renderer: Any,
           floor: tuple[np.ndarray, ...] | None) -> tuple[np.ndarray, ...]:
    """One pass of :func:`grid_layout`: the room (pt) left of each column, under and over
    each row, at least ``floor`` (the previous pass's)."""
    pt = fig.dpi / 72.0  # pixels per point
    rc = matplotlib.rcParams
    n_rows, n_cols = axes.shape

    def size_pt(text: str, fontsize: float) -> tuple[float, float]:
        if not text:
            return 0.0, 0.0
        from matplotlib.font_manager import FontProperties

        prop = FontProperties(size=fontsize)
        # a line is at least as tall as "lp" (ascender and descender), as matplotlib's
        # Text lays it out: "1" or "actuator" alone measure shorter than they are drawn
        w, h = 0.0, renderer.get_text_width_height_descent("lp", prop, ismath=False)[1] / pt
        lines = text.split("\n")
        for line in lines:
            lw, lh, _ = renderer.get_text_width_height_descent(
                line, prop, ismath="$" in line)
            w, h = max(w, lw / pt), max(h, lh / pt)
        return w, h * (1 + 1.2 * (len(lines) - 1))

    def ticks(axis: Any) -> tuple[list[str], str]:
        lo, hi = sorted(axis.get_view_interval())
        span = (hi - lo) * 1e-9
        locs = axis.get_majorticklocs()
        formatter = axis.get_major_formatter()
        labels = formatter.format_ticks(locs)  # all of them, as the axis formats them
        return ([t for v, t in zip(locs, labels, strict=True) if lo - span <= v <= hi + span],
                formatter.get_offset())

    tick_room = rc["ytick.major.size"] + rc["ytick.major.pad"]
    left = np.zeros(n_cols)
    below = np.zeros(n_rows)  # room under each row: x tick labels, x label
    above = np.zeros(n_rows)  # room over each row: title, offset text
    for r in range(n_rows):
        for c in range(n_cols):
            ax = axes[r, c]
            if not ax.get_visible():
                continue
            y_labels, y_offset = ticks(ax.yaxis)
            fs_y = rc["ytick.labelsize"]
            fs_y = fs_y if isinstance(fs_y, (int, float)) else rc["font.size"]
            # one digit more than measured: drawn at its final size, a panel's locator may
            # choose a finer step ("0.02" -> "0.025")
            if not ax.yaxis.get_tick_params(which="major").get("labelleft", True):
                y_labels = []  # a shared y axis's inner panel: no tick labels drawn
            w_ticks = max((size_pt(t, fs_y)[0] for t in y_labels), default=0.0)
            w_ticks += size_pt("0", fs_y)[0] if y_labels else 0.0
            label = ax.yaxis.label.get_text()
            w_label = size_pt(label, ax.yaxis.label.get_fontsize())[1]
            left[c] = max(left[c], w_ticks + tick_room
                          + (w_label + rc["axes.labelpad"] if label else 0.0))
            x_on = ax.xaxis.get_tick_params(which="major").get("labelbottom", True)
            room = 0.0
            if x_on:
                x_labels, _ = ticks(ax.xaxis)
                room = max((size_pt(t, fs_y)[1] for t in x_labels), default=0.0) + tick_room
            if ax.xaxis.label.get_text() and x_on:
                room += size_pt(ax.xaxis.label.get_text(),
                                ax.xaxis.label.get_fontsize())[1] + rc["axes.labelpad"]
            below[r] = max(below[r], room)
            top = size_pt(y_offset, fs_y)[1]
            if ax.title.get_text():
                top = max(top, size_pt(ax.title.get_text(), ax.title.get_fontsize())[1]
                          + rc["axes.titlepad"])
            above[r] = max(above[r], top)
    if floor is not None:
        left, below, above = (np.maximum(a, b) for a, b in zip((left, below, above), floor,
                                                              strict=True))
    w_in, h_in = fig.get_size_inches()
    top_pt = EDGE_PAD_PT + above[0]
    if legend is not None:
        top_pt += legend.get_window_extent(renderer).height / pt + GAP_PAD_PT
    if fig._suptitle is not None and fig._suptitle.get_text():
        top_pt += fig._suptitle.get_window_extent(renderer).height / pt + GAP_PAD_PT
    bottom_pt = EDGE_PAD_PT + below[-1]
    left_pt = EDGE_PAD_PT + left[0]
    right_pt = EDGE_PAD_PT + 4.0  # half of a last tick label centred on the right edge
    col_gap = max([GAP_PAD_PT + g for g in left[1:]], default=0.0)
    row_gap = max([GAP_PAD_PT + below[r] + above[r + 1] for r in range(n_rows - 1)],
                  default=0.0)
    width_pt = w_in * 72 - left_pt - right_pt
    height_pt = h_in * 72 - top_pt - bottom_pt
    ax_w = (width_pt - (n_cols - 1) * col_gap) / n_cols
    ax_h = (height_pt - (n_rows - 1) * row_gap) / n_rows
    fig.subplots_adjust(left=left_pt / (w_in * 72), right=1 - right_pt / (w_in * 72),
                        bottom=bottom_pt / (h_in * 72), top=1 - top_pt / (h_in * 72),
                        wspace=col_gap / ax_w if n_cols > 1 else 0.0,
                        hspace=row_gap / ax_h if n_rows > 1 else 0.0)
    if legend is not None:
        legend.set_bbox_to_anchor((0.5, 1 - EDGE_PAD_PT / (h_in * 72)), fig.transFigure)
        legend.set_loc("upper center")
    return left, below, above


def envelope(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS
             ) -> tuple[np.ndarray, np.ndarray]:
    """At most ``max_points`` samples of ``(t, y)`` for display, in time order: M4
    (tsdownsample's ``M4Downsampler``) keeps the first, last, smallest and largest sample
    of each of ``max_points // 4`` equal bins, so every bin's extremes (and the whole
    signal's) are drawn. A signal of ``max_points`` samples or fewer is returned as it is."""
    n = len(t)
    if n <= max_points:
        return t, y
    idx = _downsample_indices(np.asarray(y, dtype=float), max_points)
    return t[idx], y[idx]


def _downsample_indices(y: np.ndarray, max_points: int) -> np.ndarray:
    """The M4 selection of ``y`` (indices, ascending). Non-finite samples would make a
    bin's extremes undefined: they are kept, every one, where the signal has any."""
    from tsdownsample import M4Downsampler, NaNM4Downsampler  # lazy: Rust extension, 25 ms

    n_out = max(4, max_points - max_points % 4)
    y = np.ascontiguousarray(y)
    m4 = M4Downsampler() if np.isfinite(y).all() else NaNM4Downsampler()
    # a bin's first sample may be its min or max too: each sample once
    return np.unique(np.asarray(m4.downsample(y, n_out=n_out), dtype=np.intp))


def _display(dof: str, values: np.ndarray) -> np.ndarray:
    """Angular velocity in deg/s for plots, specific force unchanged."""
    return np.degrees(values) if dof.startswith("w_") else values


def display_value(dof: str, value: float) -> float:
    """One MOTION value in the report's units (:data:`DOF_UNITS`)."""
    return float(_display(dof, np.asarray(value, dtype=float)))


def parameters_figure(names: Sequence[str], lower: np.ndarray, upper: np.ndarray,
                      default: np.ndarray, tuned: np.ndarray, units: Sequence[str]) -> Figure:
    """Each free parameter's default and tuned value as a position within its bounds."""
    n = len(names)
    with matplotlib.rc_context(RC):
        fig = new_figure(0.8 + 0.32 * n)
        ax = fig.subplots()
        span = np.where(upper > lower, upper - lower, 1.0)
        u_def = (default - lower) / span
        u_tun = (tuned - lower) / span
        y = np.arange(n)[::-1]
        ax.hlines(y, 0, 1, color="0.85", lw=6)
        ax.plot(np.clip(u_def, 0, 1), y, "o", color=COLORS["before"], label="default")
        ax.plot(u_tun, y, "D", color=COLORS["after"], label="tuned")
        for yi, ud, ut in zip(y, u_def, u_tun, strict=True):
            ax.annotate("", xy=(ut, yi), xytext=(np.clip(ud, 0, 1), yi),
                        arrowprops=dict(arrowstyle="->", color="0.4", lw=0.8))
        ax.set_yticks(y, [f"{nm} [{u}]" if u and u != "1" else nm
                          for nm, u in zip(names, units, strict=True)])
        ax.set_xlim(-0.03, 1.03)
        ax.set_ylim(-0.7, n - 0.3)
        ax.set_xticks([0, 0.25, 0.5, 0.75, 1.0], ["lower", "25 %", "50 %", "75 %", "upper"])
        ax.set_xlabel("position within the search bounds")
        ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, frameon=False,
                  borderaxespad=0.2)
        ax.grid(True, axis="x", lw=0.3)
    return fig


def signals_figure(time_s: np.ndarray, vehicle: np.ndarray, felt_before: np.ndarray,
                   felt_after: np.ndarray, dofs: Sequence[str] = MOTION,
                   fidelity: tuple[float, float] | None = None,
                   labels: tuple[str, str] = ("vehicle", "felt"),
                   cues: tuple[Mapping[str, np.ndarray], Mapping[str, np.ndarray]] | None = None,
                   thresholds: Mapping[str, float] | None = None) -> Figure:
    """Per DoF: vehicle and felt signal with the defaults (left) and tuned (right);
    ``fidelity``: (defaults, tuned), shown in the column titles; ``labels``: what the two
    signals are called in the legend (the perceived signals of ``compare = "perceived"``:
    ``("perceived vehicle", "perceived seat")``); ``cues``: (defaults, tuned) boolean
    samples per DoF shaded red (the verdict's false cues,
    :func:`mcatune.evaluation.cues.false_cue_samples`), with ``thresholds`` (SI) drawn as
    dotted lines on those DoFs."""
    with matplotlib.rc_context(RC):
        fig = new_figure(1.45 * len(dofs) + 0.4)
        axes = fig.subplots(len(dofs), 2, sharex=True, squeeze=False)
        for r, dof in enumerate(dofs):
            j = MOTION.index(dof)
            v = _display(dof, vehicle[:, j])
            rows = (felt_before, felt_after)
            lo = min(float(np.min(v)), *(float(np.min(_display(dof, f[:, j]))) for f in rows))
            hi = max(float(np.max(v)), *(float(np.max(_display(dof, f[:, j]))) for f in rows))
            span = MIN_SPAN[dof[0]]
            if hi - lo < span:  # numerical noise must not look like a signal
                mid = 0.5 * (hi + lo)
                lo, hi = mid - span / 2, mid + span / 2
            pad = 0.05 * (hi - lo)
            for c, (felt, key) in enumerate(zip(rows, ("before", "after"), strict=True)):
                ax = axes[r, c]
                ax.plot(*envelope(time_s, v), color=COLORS["vehicle"], lw=0.7,
                        label=labels[0])
                ax.plot(*envelope(time_s, _display(dof, felt[:, j])), color=COLORS[key],
                        lw=0.7, label=labels[1])
                ax.set_ylim(lo - pad, hi + pad)
                ax.grid(True, lw=0.3)
                if cues is not None and dof in cues[c]:
                    tb, mb = _binned_any(time_s, np.asarray(cues[c][dof], dtype=bool))
                    ax.fill_between(tb, 0, 1, where=mb, step="post", color=CUE_COLOR,
                                    alpha=0.22, lw=0, transform=ax.get_xaxis_transform())
                    if thresholds and dof in thresholds:
                        th = display_value(dof, thresholds[dof])
                        rest = display_value(dof, REST_VALUES.get(dof, 0.0))
                        for y in (rest + th, rest - th):
                            ax.axhline(y, color="0.45", lw=0.6, ls=":")
                if c == 0:
                    ax.set_ylabel(f"{DOF_LABELS[dof]}\n[{DOF_UNITS[dof]}]")
                if r == 0:
                    what = "defaults" if key == "before" else "tuned"
                    f_txt = f" (fidelity {fidelity[c]:.4g})" if fidelity else ""
                    ax.set_title(f"{what}{f_txt}")
                if r == len(dofs) - 1:
                    ax.set_xlabel("time [s]")
        handles = [Line2D([], [], color=COLORS[k], lw=1.2) for k in ("vehicle", "before", "after")]
        names = [labels[0], f"{labels[1]} with the defaults", f"{labels[1]} with the tuned set"]
        if cues is not None:
            handles.append(Patch(color=CUE_COLOR, alpha=0.22, lw=0))
            names.append("false cue")
        legend = fig.legend(handles, names, loc="outside upper center", ncol=len(names),
                            frameon=False)
        grid_layout(fig, axes, legend)
    return fig


POSE_LABELS: dict[str, str] = {
    "x": "x  sway", "y": "y  surge", "z": "z  heave",
    "roll": "roll", "pitch": "pitch", "yaw": "yaw",
}

ACTUATOR_COLORS = ("tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:cyan",
                   "tab:olive", "tab:gray")
"""Actuator line colours: none red or orange, the colours of the limits drawn with them."""

LIMIT_STYLE = dict(color="tab:red", lw=0.9)
ALLOWED_STYLE = dict(color="tab:orange", lw=0.8, ls=(0, (4, 3)))


def _pose_display(dof: str, values: np.ndarray) -> np.ndarray:
    return np.degrees(values) if dof in ROTATIONS else values


def pose_figure(time_s: np.ndarray, commanded: tuple[np.ndarray, np.ndarray],
                actual: tuple[np.ndarray, np.ndarray],
                pose_limits: dict[str, tuple[float, float]] | None = None,
                unproduced: Sequence[str] = ()) -> Figure:
    """Per pose DoF: commanded (dashed) and actual (solid) platform pose, defaults (left)
    and tuned (right), with the platform's pose limits (red) where known. ``commanded``
    and ``actual``: (defaults, tuned) arrays (n, 6) in POSE order, m and rad;
    ``pose_limits``: {DoF: (lower, upper)} about neutral, m and rad."""
    limits = dict(pose_limits or {})
    with matplotlib.rc_context(RC):
        fig = new_figure(1.25 * len(POSE) + 0.5)
        axes = fig.subplots(len(POSE), 2, sharex=True, squeeze=False)
        for r, dof in enumerate(POSE):
            j = POSE.index(dof)
            series = [_pose_display(dof, a[:, j]) for a in (*commanded, *actual)]
            lo = min(float(np.min(v)) for v in series)
            hi = max(float(np.max(v)) for v in series)
            lim = limits.get(dof)
            lim_d: list[float] = []
            if lim is not None:
                lim_d = [float(_pose_display(dof, np.asarray(v))) for v in lim]
                lo, hi = min(lo, *lim_d), max(hi, *lim_d)
            span = 2.0 if dof in ROTATIONS else 0.02  # deg, m: a flat DoF looks flat
            if hi - lo < span:
                mid = 0.5 * (hi + lo)
                lo, hi = mid - span / 2, mid + span / 2
            pad = 0.06 * (hi - lo)
            for c, key in enumerate(("before", "after")):
                ax = axes[r, c]
                ax.plot(*envelope(time_s, _pose_display(dof, commanded[c][:, j])),
                        color=COLORS[key], lw=0.7, ls=(0, (3, 2)), alpha=0.8,
                        label="commanded")
                ax.plot(*envelope(time_s, _pose_display(dof, actual[c][:, j])),
                        color=COLORS[key], lw=0.8, label="actual")
                for v in lim_d:
                    ax.axhline(v, label="pose limit", **LIMIT_STYLE)
                ax.set_ylim(lo - pad, hi + pad)
                ax.grid(True, lw=0.3)
                if c == 0:
                    unit = "deg" if dof in ROTATIONS else "m"
                    extra = "\n(not produced)" if dof in unproduced else ""
                    ax.set_ylabel(f"{POSE_LABELS[dof]} [{unit}]{extra}")
                if r == 0:
                    ax.set_title("defaults" if key == "before" else "tuned set")
                if r == len(POSE) - 1:
                    ax.set_xlabel("time [s]")
        handles = [Line2D([], [], color="0.3", lw=0.8, ls=(0, (3, 2))),
                   Line2D([], [], color="0.3", lw=0.8)]
        labels = ["commanded (washout output)", "actual (platform)"]
        if limits:
            handles.append(Line2D([], [], **LIMIT_STYLE))
            labels.append("pose limit")
        legend = fig.legend(handles, labels, loc="outside upper center", ncol=len(labels),
                            frameon=False)
        grid_layout(fig, axes, legend)
    return fig


def _binned_any(time_s: np.ndarray, mask: np.ndarray, max_points: int = MAX_POINTS // 4
                ) -> tuple[np.ndarray, np.ndarray]:
    """A boolean time series reduced to at most ``max_points`` bins, True where any
    sample of the bin is: (each bin's start time, its value), for a step fill."""
    n = len(time_s)
    if n <= max_points:
        return time_s, mask
    edges = np.linspace(0, n, max_points + 1).astype(int)
    return time_s[edges[:-1]], np.logical_or.reduceat(mask, edges[:-1])


def actuator_figure(time_s: np.ndarray, lengths_m: tuple[np.ndarray, np.ndarray],
                    range_m: tuple[float, float] | None, max_stroke_fraction: float,
                    limit_time_s: tuple[float, float] | None = None,
                    limit_margin_m: float = 0.001) -> Figure:
    """Actuator lengths against time, defaults (top) and tuned (bottom), with the stroke
    ends (red), the allowed stroke use (orange dashed, ``max_stroke_fraction`` of the
    half-stroke about mid-stroke) and, shaded red, the times some actuator is within
    ``limit_margin_m`` of a stroke end. ``lengths_m``: (defaults, tuned), (n, N) each."""
    n_act = lengths_m[0].shape[1]
    with matplotlib.rc_context(RC):
        fig = new_figure(4.6)
        axes = fig.subplots(2, 1, sharex=True, sharey=True)
        colors = ACTUATOR_COLORS
        for ax, key, length, k in zip(axes, ("before", "after"), lengths_m, (0, 1),
                                      strict=True):
            for i in range(n_act):
                ax.plot(*envelope(time_s, length[:, i]), color=colors[i % len(colors)], lw=0.7,
                        label=f"actuator {i + 1}")
            title = "defaults" if key == "before" else "tuned set"
            if range_m is not None:
                lo, hi = range_m
                mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
                ax.axhline(lo, label="stroke end", **LIMIT_STYLE)
                ax.axhline(hi, label="stroke end", **LIMIT_STYLE)
                for sign in (-1, 1):
                    ax.axhline(mid + sign * max_stroke_fraction * half,
                               label="allowed stroke use", **ALLOWED_STYLE)
                at = ((length >= hi - limit_margin_m) | (length <= lo + limit_margin_m))
                t_b, v_b = _binned_any(time_s, at.any(axis=1))
                ax.fill_between(t_b, 0, 1, where=v_b, step="post", color="tab:red",
                                alpha=0.18, lw=0, transform=ax.get_xaxis_transform(),
                                label="at a stroke end")
                pad = 0.08 * (hi - lo)
                ax.set_ylim(lo - pad, hi + pad)
            if limit_time_s is not None:
                title += f": {limit_time_s[k]:.3g} s at a stroke limit"
            ax.set_title(title)
            ax.set_ylabel("actuator length [m]")
            ax.grid(True, lw=0.3)
        axes[-1].set_xlabel("time [s]")
        handles = [Line2D([], [], color=colors[i % len(colors)], lw=1.0) for i in range(n_act)]
        labels = [f"{i + 1}" for i in range(n_act)]
        if range_m is not None:
            handles += [Line2D([], [], **LIMIT_STYLE), Line2D([], [], **ALLOWED_STYLE),
                        Patch(color="tab:red", alpha=0.18)]
            labels += ["stroke end", f"allowed ({max_stroke_fraction:.0%})",
                       "at a stroke end"]
        legend = fig.legend(handles, labels, loc="outside upper center",
                            ncol=min(len(labels), 10), frameon=False, title="actuator",
                            title_fontsize=7)
        grid_layout(fig, np.asarray(axes).reshape(2, 1), legend)
    return fig


def convergence_figure(runs: Iterable[tuple[str, pd.DataFrame, float]],
                       default_fitness: float | None = None,
                       infeasible_from: float = math.inf) -> Figure:
    """Best fitness so far against evaluations (left) and time (right), per optimizer.

    ``runs``: (optimizer name, its evaluations table, its elapsed time s). The time of
    evaluation k is estimated as ``elapsed * cumsum(wall_time)_k / sum(wall_time)`` (the
    record holds each evaluation's duration, not its finishing time). A fitness at or above
    ``infeasible_from`` (the workspace constraint's offset) is an infeasible candidate: it
    is marked with an x on the top edge instead of stretching the axis to 1e6, and the
    best-so-far line starts at the first feasible one."""
    with matplotlib.rc_context(RC):
        fig = new_figure(2.9)
        ax_n, ax_t = fig.subplots(1, 2, sharey=True)
        tops: list[float] = []
        bottoms: list[float] = []
        any_infeasible = False
        for k, (name, ev, elapsed) in enumerate(runs):
            if ev.empty:
                continue
            color = OPTIMIZER_COLORS[k % len(OPTIMIZER_COLORS)]
            n = np.arange(1, len(ev) + 1)
            f = ev["fitness"].to_numpy(dtype=float)
            best = ev["best_fitness"].to_numpy(dtype=float)
            wall = ev["wall_time_s"].to_numpy(dtype=float)
            wall = np.where(np.isfinite(wall), wall, 0.0)
            cum = np.cumsum(wall)
            t = elapsed * cum / cum[-1] if cum[-1] > 0 and math.isfinite(elapsed) else cum
            bad = ~(f < infeasible_from)
            best = np.where(best < infeasible_from, best, np.nan)
            any_infeasible |= bool(bad.any())
            ax_n.plot(n[~bad], f[~bad], ".", color=color, ms=2, alpha=0.35)
            if bad.any():
                ax_n.plot(n[bad], np.ones(int(bad.sum())), "x", color=color, ms=2.5,
                          alpha=0.5, transform=ax_n.get_xaxis_transform(), clip_on=False,
                          label="_infeasible")
            ax_n.step(n, best, where="post", color=color, lw=1.3, label=name)
            ax_t.step(t, best, where="post", color=color, lw=1.3, label=name)
            finite = best[np.isfinite(best)]
            if finite.size:
                tops.append(float(finite[0]))
                bottoms.append(float(finite.min()))
        if default_fitness is not None and default_fitness < infeasible_from:
            for ax in (ax_n, ax_t):
                ax.axhline(default_fitness, color=COLORS["before"], ls="--", lw=1,
                           label="defaults")
            tops.append(default_fitness)
        if tops:
            lo, hi = min(bottoms or tops), max(tops)
            pad = 0.06 * (hi - lo) if hi > lo else 0.1
            ax_n.set_ylim(lo - pad, hi + pad)
        ax_n.set_xlabel("evaluations")
        ax_t.set_xlabel("time [s] (estimated from evaluation times)")
        ax_n.set_ylabel("fitness (1 = perfect)")
        for ax in (ax_n, ax_t):
            ax.grid(True, lw=0.3)
        handles, labels = ax_n.get_legend_handles_labels()
        if any_infeasible:
            handles.append(Line2D([], [], color="0.3", marker="x", ls="none", ms=4))
            labels.append("infeasible (top edge)")
        if default_fitness is not None and not default_fitness < infeasible_from:
            handles.append(Line2D([], [], color=COLORS["before"], ls="--", lw=1))
            labels.append("defaults: infeasible")
        ax_n.legend(handles, labels, loc="upper right")
        ax_n.set_title("best so far (line), each evaluation (dots)")
        ax_t.set_title("best so far against time")
        grid_layout(fig, np.array([[ax_n, ax_t]]))
    return fig


OBJECTIVE_LABELS = {
    "fidelity": "fidelity (1 = perfect)",
    "fitness": "fitness (1 = perfect)",
    "peak_stroke_fraction": "peak stroke [fraction of the half-stroke]",
    "peak_velocity_fraction": "peak velocity [fraction of the limit]",
    "peak_pose_fraction": "peak pose [fraction of the limit]",
    "limit_time_s": "time at a limit [s]",
    "workspace_violation": "workspace violation",
}
"""Axis labels of the record columns a multi-objective run may minimise."""


def pareto_figure(evaluations: pd.DataFrame, front: pd.DataFrame,
                  objectives: Sequence[str], violation: str | None = None,
                  chosen: int | None = None,
                  defaults: dict[str, float] | None = None, *,
                  rule: str = "", note: str = "",
                  limits: dict[str, float] | None = None) -> Figure:
    """The first two objectives of a multi-objective run, one against the other.

    Every successful evaluation is a grey dot, an infeasible one (``violation`` > 0) a red
    x; failed ones (an error, or a non-finite objective or violation) are left out and
    counted in the title. The non-dominated set (``front``, rows of ``front.csv``) is
    joined by a step line, the edge of the region it dominates (both objectives
    minimised); the set the run chose (``chosen``, an ``eval``) is a star annotated with
    the selection ``rule`` and its ``note``; ``defaults`` {column: value} marks the washout
    defaults; ``limits`` {column: value} draws the allowed value of an objective (e.g. the
    share of the stroke a feasible set may use) as a dashed line. With three or more
    objectives the first two are plotted and the title says so."""
    a, b = objectives[0], objectives[1]
    with matplotlib.rc_context(RC):
        fig = new_figure(3.9)
        ax = fig.subplots()
        ev = evaluations
        n_failed = 0
        if not ev.empty and {a, b} <= set(ev.columns):
            x, y = ev[a].to_numpy(dtype=float), ev[b].to_numpy(dtype=float)
            ok = np.isfinite(x) & np.isfinite(y)
            if "error" in ev:
                ok &= ev["error"].isna().to_numpy()
            bad = np.zeros_like(ok)
            if violation and violation in ev:
                v = ev[violation].to_numpy(dtype=float)
                ok &= np.isfinite(v)
                bad = v > 0
            n_failed = int((~ok).sum())
            ax.plot(x[ok & ~bad], y[ok & ~bad], "o", color="0.6", ms=2.5, mew=0, alpha=0.7,
                    label="evaluations")
            if (ok & bad).any():
                ax.plot(x[ok & bad], y[ok & bad], "x", color="tab:red", ms=3, mew=0.7,
                        alpha=0.5, label="infeasible evaluations")
        f = front.sort_values([a, b], kind="stable")
        ax.step(f[a], f[b], where="post", color=COLORS["after"], lw=1.1, label="front")
        ax.plot(f[a], f[b], "o", color=COLORS["after"], ms=3.2, label="_front points")
        if defaults and math.isfinite(defaults.get(a, math.nan)) and \
                math.isfinite(defaults.get(b, math.nan)):
            ax.plot([defaults[a]], [defaults[b]], "D", color=COLORS["before"], ms=5,
                    label="defaults")
        for col, value in (limits or {}).items():
            label = f"allowed {col} ({value:g})"
            if col == b:
                ax.axhline(value, color="tab:orange", ls="--", lw=0.9, label=label)
            elif col == a:
                ax.axvline(value, color="tab:orange", ls="--", lw=0.9, label=label)
        if chosen is not None and (front["eval"] == chosen).any():
            row = front[front["eval"] == chosen].iloc[0]
            cx, cy = float(row[a]), float(row[b])
            ax.plot([cx], [cy], "*", color="tab:red", mec="black", mew=0.5, ms=12,
                    zorder=5, label="the run's set")
            text = f"{rule}: {note}" if note else f"{rule}: evaluation {chosen}"
            ax.annotate("\n".join(textwrap.wrap(text, 46)), (cx, cy), xytext=(14, 12),
                        textcoords="offset points", fontsize=6.5, zorder=6,
                        arrowprops=dict(arrowstyle="-", lw=0.5, color="0.3"),
                        bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="0.6", lw=0.5))
        ax.set_xlabel(OBJECTIVE_LABELS.get(a, a))
        ax.set_ylabel(OBJECTIVE_LABELS.get(b, b))
        title = f"{a} against {b}"
        if len(objectives) > 2:
            title += (f": the first 2 of {len(objectives)} objectives "
                      f"({', '.join(objectives[2:])} not shown)")
        if n_failed:
            title += f"; {n_failed} failed evaluation(s) not shown"
        ax.set_title(title)
        ax.grid(True, lw=0.3)
        fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=4,
                   frameon=False)
    return fig


def workspace_figure(before: pd.DataFrame, after: pd.DataFrame) -> Figure:
    """Per actuator: peak stroke fraction and time at a stroke limit, defaults vs tuned."""
    with matplotlib.rc_context(RC):
        fig = new_figure(2.5)
        ax_s, ax_l = fig.subplots(1, 2)
        labels = [str(i).replace("actuator ", "") for i in before.index]
        x = np.arange(len(labels))
        w = 0.38
        for ax, col, ylabel in ((ax_s, "stroke_fraction", "peak stroke used [fraction]"),
                                (ax_l, "limit_time_s", "time at a stroke limit [s]")):
            ax.bar(x - w / 2, before[col].to_numpy(dtype=float), w, color=COLORS["before"],
                   label="defaults")
            ax.bar(x + w / 2, after[col].to_numpy(dtype=float), w, color=COLORS["after"],
                   label="tuned")
            ax.set_xticks(x, labels)
            ax.set_xlabel("actuator")
            ax.set_ylabel(ylabel)
            ax.grid(True, axis="y", lw=0.3)
        ax_s.axhline(1.0, color="tab:red", lw=0.8, ls="--")
        peak = np.nanmax(np.r_[before["stroke_fraction"], after["stroke_fraction"], 0.0])
        ax_s.set_ylim(0, max(1.0, float(peak)) * 1.08)
        t_max = np.nanmax(np.r_[before["limit_time_s"], after["limit_time_s"], 0.0])
        ax_l.set_ylim(0, max(1.0, float(t_max)) * 1.08)
        legend = fig.legend(*ax_s.get_legend_handles_labels(), loc="outside upper center",
                            ncol=2, frameon=False)
        grid_layout(fig, np.array([[ax_s, ax_l]]), legend)
    return fig
