"""Missing cues: what the vehicle does above a perception threshold that the occupant never
feels, one definition for the objective and the verdict (``docs/false-cues.md``, "Missing
cues").

A washout that turns a channel down far enough removes the cue without setting any gain to
0: a 29 deg/s turn felt at 1.5 deg/s, under the 3 deg/s threshold, is a turn nobody in the
seat notices, and the indicators hardly see it when it is a few seconds of a long trace.
Per channel, with the run's perception threshold ``th``
(:func:`~mcatune.evaluation.cues.cue_thresholds`), signals taken from their rest value (f_z - g):

- an **episode** is a stretch of at least :data:`MISSING_CUE_MIN_S` in which the vehicle's
  signal stays beyond ``th`` on one side (positive or negative);
- it is **missed** when the felt signal, on that side, peaks at ``p x th`` with ``p < 1``
  during it: the whole episode is missed time (a turn felt at 90 % of the threshold is a
  turn nobody feels); its **deficit** is its duration times ``1 - p`` (felt at half the
  threshold: half its time; not at all, or the other way: all of it), and its **excess**
  the vehicle's ``sum((|vehicle| / th - 1) dt)`` (threshold-seconds, as for a false cue: a
  29 deg/s turn missed weighs nearly ten times a 3 deg/s one).

A washout's high-pass filters cue the onset of a motion and then wash it out by design; an
onset felt above ``th`` is a cue, so an episode counts as felt as soon as any sample of it
is. What this rule flags is a motion never felt at all.

**The reference.** Some motions no washout of the family renders (the slow load factor of
an aircraft's turn through a heave high-pass; a yaw ramp through a second-order high-pass:
its steady output is 0). The allowance per channel and trace is therefore ``allowed_s``
beyond the missed time of the run's reference set, its defaults (``reference =
"defaults"``: the washout's defaults with ``[search] fixed``, the set the run starts from):
a tuning may not lose a cue that set gives. ``reference = "none"`` judges against
``allowed_s`` alone. The verdict
judges the same way (its ``missing_cues`` line; the figures of both sets are in its text).

The violation of a channel beyond its allowance is ``(missed - allowance) x (1 + mean
excess) x mean deficit`` (the means per second of missed time): zero at the allowance, as
for false cues, and falling to zero as the felt peak of the missed episodes rises to the
threshold, so an optimizer sees the way back to a cue. ``[missing_cues] mode`` makes it a
constraint (default), a penalty or nothing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mcatune.conventions import MOTION, REST_VALUES
from mcatune.evaluation.cues import (
    CUE_CHANNELS,
    FALSE_CUE_ALLOWED_S,
    cue_thresholds,
)
from mcatune.evaluation.workspace import rule_terms

MISSING_CUE_MIN_S = 0.5
"""The shortest episode that can be missed (s): shorter motions are felt at or below the
thresholds used here (the same literature as
:data:`~mcatune.evaluation.cues.FALSE_CUE_ALLOWED_S`: detection thresholds rise as the
stimulus shortens), so a brief excursion beyond ``th`` is not a motion the occupant
would miss. A project tolerance, the same figure as the false cues' allowance."""

MISSING_CUE_ALLOWED_S = FALSE_CUE_ALLOWED_S
"""The missed time per channel and trace within which a missing cue is tolerated (the
verdict's green limit and the objective's default allowance)."""

REFERENCES = ("baseline", "defaults", "none")


class MissingCueSpec(BaseModel):
    """How missing cues enter the objective: the ``[missing_cues]`` table of a run config
    (module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    mode: Literal["constraint", "penalty", "off"] = Field(
        "constraint", description='"constraint" (default), "penalty" or "off"')
    allowed_s: float = Field(MISSING_CUE_ALLOWED_S, ge=0.0, le=1e6, allow_inf_nan=False,
                             description="a number of seconds >= 0")
    weight: float = Field(1.0, ge=0.0, le=1e6, allow_inf_nan=False,
                          description="a number >= 0 (penalty mode)")
    reference: Literal["baseline", "defaults", "none"] = Field(
        "baseline", description='"baseline" (default: what the hand-scaled baseline misses '
                                'is allowed too), "defaults" or "none"')

    def fitness_term(self, use: MissingCueUse) -> tuple[float, float]:
        """(penalty added to the objective, constraint violation) of ``use``."""
        return rule_terms(self.mode, self.weight, use.violation)


@dataclass(frozen=True)
class MissingCue:
    """The missing cues of one channel of one evaluation (SI units; module docstring).

    ``missed_s`` the missed episodes' whole duration, ``deficit_s`` their duration weighted
    by ``1 - p``, ``excess_s`` their vehicle excess (threshold-seconds);
    of the longest missed episode: ``longest_s``, its start ``start_s``, the vehicle's peak
    ``vehicle_peak`` and the felt peak on its side ``felt_peak`` (0 when felt the other way
    only)."""

    dof: str
    threshold: float
    trace_s: float
    missed_s: float = 0.0
    deficit_s: float = 0.0
    n_episodes: int = 0
    excess_s: float = 0.0
    longest_s: float = 0.0
    start_s: float = math.nan
    vehicle_peak: float = 0.0
    felt_peak: float = 0.0

    @property
    def share(self) -> float:
        """The missed time as a share of the trace."""
        return self.missed_s / self.trace_s if self.trace_s > 0 else math.nan

    def violation(self, allowed_s: float = MISSING_CUE_ALLOWED_S) -> float:
        """``(missed - allowed) x (1 + mean excess) x mean deficit`` beyond the
        allowance, else 0."""
        over = self.missed_s - allowed_s
        if over <= 0 or self.missed_s <= 0:
            return 0.0
        return over * (1.0 + self.excess_s / self.missed_s) * (self.deficit_s / self.missed_s)


def episodes(side: np.ndarray, beyond: np.ndarray) -> np.ndarray:
    """(start, stop) sample indices of each run of samples ``beyond`` a threshold on one
    ``side`` (a change of side starts a new run), shape (k, 2)."""
    key = np.where(beyond, side, 0.0)
    change = np.flatnonzero(np.diff(np.concatenate(([0.0], key, [0.0]))) != 0)
    spans = np.stack((change[:-1], change[1:]), axis=1)
    return spans[key[spans[:, 0]] != 0] if spans.size else spans.reshape(0, 2)


def _per_span(ufunc: np.ufunc, x: np.ndarray, spans: np.ndarray) -> np.ndarray:
    """``ufunc.reduceat`` of ``x`` over each [start, stop) of ``spans`` (one pass)."""
    padded = np.concatenate((x, [0.0]))
    return ufunc.reduceat(padded, spans.ravel())[::2]


def missing_cue(time_s: np.ndarray, vehicle: np.ndarray, felt: np.ndarray, dof: str,
                threshold: float) -> MissingCue:
    """The :class:`MissingCue` of one channel (1-D absolute signals, SI)."""
    t = np.asarray(time_s, dtype=float)
    trace_s = float(t[-1] - t[0]) if t.size > 1 else 0.0
    if t.size < 2:
        return MissingCue(dof, float(threshold), trace_s)
    dt = trace_s / (t.size - 1)
    rest = REST_VALUES.get(dof, 0.0)
    v = np.asarray(vehicle, dtype=float) - rest
    f = np.asarray(felt, dtype=float) - rest
    min_samples = max(1, math.ceil(MISSING_CUE_MIN_S / dt - 1e-9))
    side = np.sign(v)
    sv = side * v  # |v|; NaN stays NaN and is never beyond
    spans = episodes(side, sv > threshold)
    spans = spans[(spans[:, 1] - spans[:, 0]) >= min_samples]
    if len(spans) == 0:
        return MissingCue(dof, float(threshold), trace_s)
    # the felt signal on each episode's side; a NaN felt sample is not felt
    sf = np.nan_to_num(side * f, nan=0.0)
    p = np.maximum(_per_span(np.maximum, sf, spans), 0.0) / threshold
    keep = p < 1.0
    if not keep.any():
        return MissingCue(dof, float(threshold), trace_s)
    spans, p = spans[keep], p[keep]
    d = (spans[:, 1] - spans[:, 0]) * dt
    excess = _per_span(np.add, sv, spans) / threshold * dt - d
    w = int(np.argmax(d))
    a, b = spans[w]
    return MissingCue(dof, float(threshold), trace_s, float(np.sum(d)),
                      float(np.sum(d * (1.0 - p))), len(d), float(np.sum(excess)), float(d[w]),
                      float(t[a]), float(np.max(sv[a:b])), float(p[w]) * threshold)


def missing_cues(time_s: np.ndarray, vehicle: np.ndarray, felt: np.ndarray,
                 thresholds: Mapping[str, float] | None = None) -> dict[str, MissingCue]:
    """The missing cues of one evaluation's signals ((n, 6) MOTION order), per channel of
    :data:`~mcatune.evaluation.cues.CUE_CHANNELS`."""
    th = cue_thresholds(thresholds)
    return {dof: missing_cue(time_s, vehicle[:, MOTION.index(dof)],
                             felt[:, MOTION.index(dof)], dof, th[dof])
            for dof in CUE_CHANNELS}


def missing_cues_of(result: Any, thresholds: Mapping[str, float] | None = None
                    ) -> dict[str, MissingCue]:
    """:func:`missing_cues` of an :class:`~mcatune.evaluation.evaluate.EvaluationResult`."""
    return missing_cues(result.time_s, result.vehicle, result.felt, thresholds)


def allowance(allowed_s: float, reference: MissingCue | None) -> float:
    """A channel's allowance: ``allowed_s`` beyond the reference's missed time."""
    return allowed_s + (reference.missed_s if reference is not None else 0.0)


RECORD_KEYS = ("missing_cue_violation", "missing_cue_feasible", "missing_cue_time_s",
               *(f"missing_cue.{dof}_s" for dof in CUE_CHANNELS))
"""Keys of :meth:`MissingCueUse.to_record` (columns of ``evaluations.csv``): the set's
figures, then the missed time per channel (summed over the traces)."""


@dataclass(frozen=True)
class MissingCueUse:
    """The missing cues of one evaluation, or of one set over several traces, each trace
    against its allowance per channel (``references``: the reference set's missing cues
    per trace, or None)."""

    cues: tuple[Mapping[str, MissingCue], ...]  # one mapping per trace
    references: tuple[Mapping[str, MissingCue], ...] | None = None
    allowed_s: float = MISSING_CUE_ALLOWED_S
    violation: float = field(init=False)

    def __post_init__(self) -> None:
        if self.references is not None and len(self.references) != len(self.cues):
            raise ValueError("one reference per trace")
        object.__setattr__(self, "violation", float(sum(
            c.violation(self.allowance(i, dof)) for i, trace in enumerate(self.cues)
            for dof, c in trace.items())))

    def allowance(self, trace: int, dof: str) -> float:
        """The allowance of one channel on one trace (:func:`allowance`)."""
        ref = self.references[trace].get(dof) if self.references is not None else None
        return allowance(self.allowed_s, ref)

    @property
    def feasible(self) -> bool:
        return self.violation == 0.0

    def time_s(self, dof: str) -> float:
        """The missed time of one channel, summed over the traces."""
        return float(sum(trace[dof].missed_s for trace in self.cues))

    def to_record(self) -> dict[str, float]:
        """Flat float columns for the records (:data:`RECORD_KEYS`)."""
        out = {"missing_cue_violation": self.violation,
               "missing_cue_feasible": 1.0 if self.feasible else 0.0,
               "missing_cue_time_s": float(sum(self.time_s(d) for d in CUE_CHANNELS))}
        out.update({f"missing_cue.{dof}_s": self.time_s(dof) for dof in CUE_CHANNELS})
        return out


def combine_missing(uses: Sequence[MissingCueUse | None]) -> MissingCueUse | None:
    """One set's missing cues over several traces (each trace its own allowance)."""
    if not uses or any(u is None for u in uses):
        return None
    refs = [u.references for u in uses]
    return MissingCueUse(tuple(c for u in uses for c in u.cues),
                         None if any(r is None for r in refs)
                         else tuple(r for rr in refs for r in rr), uses[0].allowed_s)
