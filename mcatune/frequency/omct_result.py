"""The result of OMCT-style tests (both paths, model and FMU runs): data only, so the
criteria, the figure and the text import it downwards (docs/frequency.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd

from mcatune.frequency.omct_catalog import OMCT_TESTS, OmctTest


@dataclass
class OmctResult:
    """Gain and phase of OMCT tests at their frequencies, from the model or from the FMUs.

    ``points`` has one row per (test, frequency): ``test`` (id), ``number``, ``label``,
    ``unit``, ``frequency_rad_s``, ``gain``, ``phase_deg`` and, for FMU runs, the diagnosis
    columns of :func:`~mcatune.frequency.sine_runs.omct_fmu`. ``curves`` holds the linear
    model on a dense grid (same first columns) for plotting. The points against criteria:
    :func:`~mcatune.frequency.criteria.omct_frame`; the figure:
    :func:`~mcatune.frequency.omct_report.plot_omct`.
    """

    points: pd.DataFrame
    source: str
    parameters: dict[str, float]
    curves: pd.DataFrame | None = None
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def tests(self) -> tuple[OmctTest, ...]:
        """The tests present, in OMCT order."""
        ids = set(self.points["test"])
        return tuple(t for t in OMCT_TESTS if t.id in ids)


__all__ = ["OmctResult"]
