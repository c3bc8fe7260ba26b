"""The verdict's lines and their levels (:class:`Check`, :class:`Verdict`) and how their
figures are written, shared by the verdict's modules (:mod:`mcatune.runs.verdict`,
:mod:`mcatune.runs.verdict_cues`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from mcatune.evaluation.workspace import WORKSPACE_CONSTRAINT_OFFSET

GREEN, AMBER, RED, GREY = "green", "amber", "red", "grey"
LEVELS = (GREEN, AMBER, RED, GREY)
"""Check levels; grey = not checked (the line says why) and does not change the overall."""

_RANK = {GREY: 0, GREEN: 1, AMBER: 2, RED: 3}

@dataclass(frozen=True)
class Check:
    """One line of the verdict: what was checked, its level, and the figure behind it."""

    key: str
    title: str
    level: str
    text: str
    figures: Mapping[str, float] = field(default_factory=dict)
    """The numbers behind the line (SI units, names with their unit), for machines."""

    def __post_init__(self) -> None:
        if self.level not in LEVELS:
            raise ValueError(f"check {self.key}: unknown level {self.level!r}")

    def to_dict(self) -> dict[str, Any]:
        """The line as plain JSON values: key, title, level, text, figures."""
        return {"key": self.key, "title": self.title, "level": self.level,
                "text": self.text, "figures": {k: _json_number(v)
                                                for k, v in self.figures.items()}}


@dataclass(frozen=True)
class Verdict:
    """The checks of one report, in display order."""

    checks: tuple[Check, ...]

    @property
    def overall(self) -> str:
        """The worst level of the checks (grey lines do not count); green if none."""
        worst = max((_RANK[c.level] for c in self.checks), default=_RANK[GREEN])
        return {1: GREEN, 2: AMBER, 3: RED}.get(worst, GREEN)

    def by_key(self, key: str) -> Check:
        for c in self.checks:
            if c.key == key:
                return c
        raise KeyError(key)

    def flagged(self) -> list[Check]:
        """The amber and red lines."""
        return [c for c in self.checks if c.level in (AMBER, RED)]

    def to_dict(self) -> dict[str, Any]:
        """``{"level": overall, "lines": [line.to_dict(), ...]}``: what the run's summary
        records as ``verdict`` (``docs/report.md``)."""
        return {"level": self.overall, "lines": [c.to_dict() for c in self.checks]}


def _json_number(value: Any) -> float | None:
    """A figure as JSON allows it: a float, None for NaN or infinity."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def fitness_text(v: float, digits: int = 5) -> str:
    """A fitness for people: an infeasible one (``constraint`` mode: offset + violation)
    is shown as such, not as "1e+06"."""
    if math.isfinite(v) and v >= WORKSPACE_CONSTRAINT_OFFSET:
        return f"infeasible (1e6 + violation {v - WORKSPACE_CONSTRAINT_OFFSET:.3g})"
    return "-" if math.isnan(v) else f"{v:.{digits}g}"


def _motion(dof: str, v: float) -> str:
    """A MOTION value with its unit: m/s^2, or deg/s for angular rates."""
    if dof.startswith("w_"):
        return f"{math.degrees(v):.3g} deg/s"
    return f"{v:.3g} m/s²"


def _pct(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{100 * v:.0f} %"


def _s(v: float) -> str:
    return "-" if not math.isfinite(v) else ("0 s" if v == 0 else f"{v:.3g} s")
