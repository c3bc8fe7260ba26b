"""The report's OMCT-style Bode figures: two tests per figure, each a gain and a phase
panel against frequency on a log axis (the model's curve, the twelve test points, the
criteria's ranges shaded), drawn by :func:`mcatune.frequency.omct_report.plot_omct` in the
report's size and style.

Their log axes carry about thirty minor ticks each: as matplotlib ``Tick`` objects (five
artists apiece) they were a third of these figures' drawing time, so the report draws the
same marks as one line of tick markers per axis (:func:`minor_ticks_as_marks`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from typing import TYPE_CHECKING

import matplotlib
import numpy as np
from matplotlib import markers
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import NullLocator

from mcatune.report.figure_size import announce_size
from mcatune.report.plots import RC, WIDTH_IN, grid_layout

if TYPE_CHECKING:  # types only (the import is lazy in omct_figure)
    from mcatune.frequency.criteria import Criteria
    from mcatune.frequency.omct_result import OmctResult

OMCT_HEIGHT_IN = 3.6
"""Height of an OMCT figure (it is the report's width)."""

OMCT_GROUPS: tuple[tuple[str, ...], ...] = (
    ("pitch", "roll"), ("yaw", "heave"), ("surge", "sway"),
    ("pitch_to_surge", "roll_to_sway"), ("surge_to_pitch", "sway_to_roll"),
)
"""OMCT tests shown two per figure, so each figure stays legible at the page width."""


def omct_jobs(result: OmctResult, criteria: Criteria | None
              ) -> list[tuple[str, Callable[[], Figure]]]:
    """The OMCT-style Bode plots of ``result``, two tests per figure: (key, a call that
    draws the figure) per group of :data:`OMCT_GROUPS` that has test points."""
    tests = set(result.points["test"])
    return [(" / ".join(group), partial(omct_figure, result, criteria, group))
            for group in OMCT_GROUPS if tests & set(group)]


def omct_figures(result: OmctResult, criteria: Criteria | None) -> list[tuple[str, Figure]]:
    """The OMCT-style Bode plots of ``result``, two tests per figure, drawn."""
    return [(key, draw()) for key, draw in omct_jobs(result, criteria)]


def omct_figure(result: OmctResult, criteria: Criteria | None, group: Sequence[str]
                ) -> Figure:
    """The Bode plots of the tests of ``group`` (ids of :data:`OMCT_GROUPS`)."""
    announce_size(WIDTH_IN, OMCT_HEIGHT_IN)
    # Importing any mcatune.frequency module runs the package's __init__ (CasADi, the
    # criteria's models, the FMU binding): 0.17 s of a cold import after pandas, which every
    # user of the result views (simulate --plot, the API) would pay.
    from mcatune.frequency.omct_report import plot_omct  # lazy: mcatune.frequency, 0.17 s
    from mcatune.frequency.omct_result import OmctResult  # lazy: the same package import

    pts = result.points[result.points["test"].isin(group)]
    cur = None
    if result.curves is not None:
        cur = result.curves[result.curves["test"].isin(group)]
    sub = OmctResult(points=pts.reset_index(drop=True), source=result.source,
                     parameters=result.parameters,
                     curves=None if cur is None else cur.reset_index(drop=True),
                     notes=result.notes)
    with matplotlib.rc_context(RC):
        fig = plot_omct(sub, criteria)
        fig.set_size_inches(WIDTH_IN, OMCT_HEIGHT_IN)
        for ax in fig.axes:
            ax.grid(False, which="minor")
            ax.grid(True, which="major", lw=0.3)
            ax.title.set_fontsize(8)
            minor_ticks_as_marks(ax)
        title = "tuned set, linear model, ideal platform"
        if criteria is not None:
            title += "; shaded: " + ("APPROXIMATE ranges (not ICAO 9625)"
                                     if getattr(criteria, "approximate", False)
                                     else f"ranges {criteria.name}")
        fig.suptitle(title, fontsize=7, color="0.3")
        shape = fig.axes[0].get_subplotspec().get_gridspec().get_geometry()
        grid_layout(fig, np.array(fig.axes).reshape(shape))
    return fig


def minor_ticks_as_marks(ax: Axes) -> None:
    """Draw the x axis's minor ticks of ``ax`` as one line of tick markers and remove them
    as ``Tick`` objects: the same marks (position, length, width, colour, direction as
    the rc settings give a bottom minor tick), at one artist per axis instead of five per
    tick. For axes whose view no longer changes (call after the limits are set)."""
    axis = ax.xaxis
    if not axis.get_tick_params(which="minor").get("bottom", True):
        return
    lo, hi = sorted(ax.get_xlim())
    locs = np.asarray(axis.get_minorticklocs(), dtype=float)
    locs = locs[(locs >= lo) & (locs <= hi)]
    axis.set_minor_locator(NullLocator())
    if locs.size == 0:
        return
    rc = matplotlib.rcParams
    direction = rc["xtick.direction"]
    marker = {"out": markers.TICKDOWN, "in": markers.TICKUP}.get(direction, "|")
    size = rc["xtick.minor.size"] * (2 if direction == "inout" else 1)
    ax.add_line(Line2D(locs, np.zeros_like(locs), transform=ax.get_xaxis_transform(),
                       linestyle="none", marker=marker, markersize=size,
                       markeredgewidth=rc["xtick.minor.width"], color=rc["xtick.color"],
                       clip_on=False, zorder=2.5, label="_minor ticks"))
