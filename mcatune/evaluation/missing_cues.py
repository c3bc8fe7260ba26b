"""Missing cues: what the vehicle does above a perception threshold that the occupant never
feels, one definition for the objective and the verdict (``docs/false-cues.md``, "Missing
cues").

A washout that turns a channel down far enough removes the cue without setting any gain to
0: a 29 deg/s turn felt at 1.5 deg/s, under the 3 deg/s threshold, is a turn nobody in the
seat notices, and the indicators hardly see it when it is a few seconds of a long trace.
Per channel, with the run's perception threshold ``th``
(:func:`~mcatune.evaluation.cues.cue_thresholds`), signals taken from their rest value (f_z - g):

- an **episode** is a stretch of at least :data:`MISSING_CUE_MIN_S` in which the vehicle's
  signal stays beyond ``th`` on one side (positive or negative); it depends on the vehicle
  only, so every set's episodes of a trace are the same;
- a set's **level** in an episode is the highest felt signal, on the vehicle's side, held
  for :data:`MISSING_CUE_FELT_S` (a window may start anywhere in the episode), as a share
  ``p`` of ``th``; the episode is **felt** when ``p >= 1``. A washout's high-pass filters
  cue the onset of a motion and then wash it out by design: an onset held above ``th`` for
  0.2 s is a cue; one that crosses it for a sample is not;
- an episode is **lost** when the set misses it and the reference set (below) feels it;
  the lost episodes' whole duration is the **missed time** (a turn felt at 90 % of the
  threshold is a turn nobody feels), their **deficit** the duration times ``1 - p`` and
  their **excess** the vehicle's ``sum((|vehicle| / th - 1) dt)`` (threshold-seconds, as
  for a false cue: a 29 deg/s turn missed weighs nearly ten times a 3 deg/s one).

**The reference.** Some motions no washout of the family renders (the slow load factor of
an aircraft's turn through a heave high-pass; a yaw ramp through a second-order high-pass:
its steady output is 0): judged against every episode, every set would be infeasible on
such traces. So an episode counts only where a reference set feels it: by default
(``reference = "baseline"``) the hand-scaled baseline of the set the run starts from (the
free parameters' defaults and ``[search] fixed``, every scale factor times the largest
``k`` that meets the workspace rule without a false cue over 0.5 s,
:mod:`mcatune.evaluation.baseline`): a tuning may not lose a cue that scaling by hand gives.
``"defaults"`` takes the start set unscaled (and is what validation traces use: no baseline
is found there); ``"none"`` counts every missed episode. The verdict judges the same way
(its ``missing_cues`` line) and names the episodes the reference misses as well.

Per channel and trace the violation is ``(missed - allowed_s) x (1 + mean excess) x mean
deficit`` (the means per second of missed time): zero within the allowance, as for false
cues, and falling to zero as the lost episodes' felt level rises to the threshold, so an
optimizer sees the way back to a cue. ``[missing_cues] mode`` makes it a constraint
(default), a penalty or nothing.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import Field

from mcatune.conventions import MOTION, REST_VALUES
from mcatune.evaluation.cues import (
    CUE_CHANNELS,
    FALSE_CUE_ALLOWED_S,
    CueRuleSpec,
    CueUse,
    cue_thresholds,
)

MISSING_CUE_MIN_S = 0.5
"""The shortest episode that can be missed (s): shorter motions are felt at or below the
thresholds used here (the same literature as
:data:`~mcatune.evaluation.cues.FALSE_CUE_ALLOWED_S`: detection thresholds rise as the
stimulus shortens), so a brief excursion beyond ``th`` is not a motion the occupant
would miss. A project tolerance, the same figure as the false cues' allowance."""

MISSING_CUE_FELT_S = 0.2
"""How long the felt signal must stay beyond ``th`` for an episode to count as felt (s): a
washed-out onset that crosses the threshold for one sample is not a cue a person notices
(detection thresholds rise as stimuli shorten; the same literature as
:data:`MISSING_CUE_MIN_S`). A project tolerance: the level an episode is felt at is the
highest one held this long."""

MISSING_CUE_ALLOWED_S = FALSE_CUE_ALLOWED_S
"""The missed time per channel and trace within which a missing cue is tolerated (the
verdict's green limit and the objective's default allowance)."""

REFERENCES = ("baseline", "defaults", "none")


class MissingCueSpec(CueRuleSpec):
    """How missing cues enter the objective: the ``[missing_cues]`` table of a run config
    (module docstring): a cue rule's mode, allowance and weight, and the reference."""

    reference: Literal["baseline", "defaults", "none"] = Field(
        "baseline", description='"baseline" (default: the episodes the hand-scaled baseline '
                                'feels), "defaults" or "none" (every episode)')


@dataclass(frozen=True)
class MissingCue:
    """The missing cues of one channel of one evaluation, judged against a reference (SI
    units; module docstring).

    ``missed_s`` the lost episodes' whole duration (missed by this set, felt by the
    reference; every missed episode without one), ``deficit_s`` their duration weighted
    by ``1 - p``, ``excess_s`` their vehicle excess (threshold-seconds), ``shared_s`` the
    episodes the reference misses as well (not counted); of the longest lost episode:
    ``longest_s``, its start ``start_s``, the vehicle's peak ``vehicle_peak`` and the felt
    level held on its side ``felt_peak`` (0 when felt the other way only)."""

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
    shared_s: float = 0.0

    @property
    def duration_s(self) -> float:
        """The missed time (what :class:`~mcatune.evaluation.cues.CueUse` sums)."""
        return self.missed_s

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


@dataclass(frozen=True, eq=False)
class Episodes:
    """The episodes of one channel (module docstring) and how one set's felt signal met
    them: sample spans, the felt level held on each one's side as a share of ``th``
    (``level``), the vehicle's excess (threshold-seconds) and peak. The episodes depend on
    the vehicle's signal only, so two sets' episodes of one trace pair up one to one."""

    dof: str
    threshold: float
    trace_s: float
    dt_s: float
    start_s: float
    spans: np.ndarray  # (k, 2) sample indices [start, stop)
    level: np.ndarray  # (k,)
    excess_s: np.ndarray  # (k,)
    vehicle_peak: np.ndarray  # (k,)

    @property
    def felt(self) -> np.ndarray:
        """Per episode: whether it was felt (a level of at least 1)."""
        return self.level >= 1.0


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


def held(x: np.ndarray, n: int) -> np.ndarray:
    """Per sample ``i``: the least of ``x[i:i + n]`` (-inf where the trace ends first): the
    level held for ``n`` samples from ``i``."""
    if n <= 1:
        return x
    padded = np.concatenate((x, np.full(n - 1, -np.inf)))
    return np.lib.stride_tricks.sliding_window_view(padded, n).min(axis=1)


def channel_episodes(time_s: np.ndarray, vehicle: np.ndarray, felt: np.ndarray, dof: str,
                     threshold: float) -> Episodes:
    """The :class:`Episodes` of one channel (1-D absolute signals, SI)."""
    t = np.asarray(time_s, dtype=float)
    trace_s = float(t[-1] - t[0]) if t.size > 1 else 0.0
    dt = trace_s / (t.size - 1) if t.size > 1 else 0.0
    none = np.zeros((0, 2), dtype=int)
    empty = Episodes(dof, float(threshold), trace_s, dt, float(t[0]) if t.size else 0.0,
                     none, np.zeros(0), np.zeros(0), np.zeros(0))
    if t.size < 2:
        return empty
    rest = REST_VALUES.get(dof, 0.0)
    v = np.asarray(vehicle, dtype=float) - rest
    f = np.asarray(felt, dtype=float) - rest
    side = np.sign(v)
    sv = side * v  # |v|; NaN stays NaN and is never beyond
    spans = episodes(side, sv > threshold)
    spans = spans[(spans[:, 1] - spans[:, 0]) >= math.ceil(MISSING_CUE_MIN_S / dt - 1e-9)]
    if len(spans) == 0:
        return empty
    # the felt signal on the vehicle's side (NaN: not felt), held for MISSING_CUE_FELT_S;
    # a window may start anywhere in the episode
    sf = np.nan_to_num(side * f, nan=-np.inf)
    lasting = held(sf, max(1, math.ceil(MISSING_CUE_FELT_S / dt - 1e-9)))
    level = np.maximum(_per_span(np.maximum, lasting, spans), 0.0) / threshold
    d = (spans[:, 1] - spans[:, 0]) * dt
    excess = _per_span(np.add, sv, spans) / threshold * dt - d
    return Episodes(dof, float(threshold), trace_s, dt, float(t[0]), spans, level, excess,
                    _per_span(np.maximum, sv, spans))


def judge(tuned: Episodes, reference: Episodes | None = None) -> MissingCue:
    """The :class:`MissingCue` of ``tuned`` against ``reference`` (the same trace and
    channel): the episodes it misses that the reference feels (all it misses without one)."""
    missed = ~tuned.felt
    lost = missed & reference.felt if reference is not None else missed
    shared = missed & ~lost
    d = (tuned.spans[:, 1] - tuned.spans[:, 0]) * tuned.dt_s
    base = MissingCue(tuned.dof, tuned.threshold, tuned.trace_s,
                      shared_s=float(np.sum(d[shared])))
    if not lost.any():
        return base
    w = int(np.flatnonzero(lost)[np.argmax(d[lost])])
    return dataclasses.replace(
        base, missed_s=float(np.sum(d[lost])),
        deficit_s=float(np.sum(d[lost] * (1.0 - tuned.level[lost]))),
        n_episodes=int(lost.sum()), excess_s=float(np.sum(tuned.excess_s[lost])),
        longest_s=float(d[w]), start_s=tuned.start_s + tuned.spans[w, 0] * tuned.dt_s,
        vehicle_peak=float(tuned.vehicle_peak[w]),
        felt_peak=float(tuned.level[w]) * tuned.threshold)


def missing_cue(time_s: np.ndarray, vehicle: np.ndarray, felt: np.ndarray, dof: str,
                threshold: float, reference: Episodes | None = None) -> MissingCue:
    """The :class:`MissingCue` of one channel (1-D absolute signals, SI) against
    ``reference`` (:func:`judge`)."""
    return judge(channel_episodes(time_s, vehicle, felt, dof, threshold), reference)


def channels_episodes(time_s: np.ndarray, vehicle: np.ndarray, felt: np.ndarray,
                      thresholds: Mapping[str, float] | None = None) -> dict[str, Episodes]:
    """The :class:`Episodes` of one evaluation's signals ((n, 6) MOTION order), per channel
    of :data:`~mcatune.evaluation.cues.CUE_CHANNELS`."""
    th = cue_thresholds(thresholds)
    return {dof: channel_episodes(time_s, vehicle[:, MOTION.index(dof)],
                                  felt[:, MOTION.index(dof)], dof, th[dof])
            for dof in CUE_CHANNELS}


def episodes_of(result: Any, thresholds: Mapping[str, float] | None = None
                ) -> dict[str, Episodes]:
    """:func:`channels_episodes` of an
    :class:`~mcatune.evaluation.evaluate.EvaluationResult`."""
    return channels_episodes(result.time_s, result.vehicle, result.felt, thresholds)


def missing_cues(time_s: np.ndarray, vehicle: np.ndarray, felt: np.ndarray,
                 thresholds: Mapping[str, float] | None = None,
                 reference: Mapping[str, Episodes] | None = None) -> dict[str, MissingCue]:
    """The missing cues of one evaluation's signals ((n, 6) MOTION order), per channel,
    against ``reference`` (the reference set's :class:`Episodes` per channel, or None)."""
    tuned = channels_episodes(time_s, vehicle, felt, thresholds)
    return {dof: judge(e, reference[dof] if reference is not None else None)
            for dof, e in tuned.items()}


def missing_cues_of(result: Any, thresholds: Mapping[str, float] | None = None,
                    reference: Any = None) -> dict[str, MissingCue]:
    """:func:`missing_cues` of an :class:`~mcatune.evaluation.evaluate.EvaluationResult`
    against ``reference`` (another result of the same trace, or None)."""
    ref = episodes_of(reference, thresholds) if reference is not None else None
    return missing_cues(result.time_s, result.vehicle, result.felt, thresholds, ref)


RECORD_KEYS = ("missing_cue_violation", "missing_cue_feasible", "missing_cue_time_s",
               *(f"missing_cue.{dof}_s" for dof in CUE_CHANNELS))
"""Keys of :meth:`MissingCueUse.to_record` (columns of ``evaluations.csv``): the set's
figures, then the missed time per channel (summed over the traces)."""


@dataclass(frozen=True)
class MissingCueUse(CueUse):
    """The missing cues of one evaluation, or of one set over several traces, each judged
    against its reference and each trace against ``allowed_s`` per channel; ``reference``
    whether they were judged against a reference set."""

    cues: tuple[Mapping[str, MissingCue], ...]  # one mapping per trace
    allowed_s: float = MISSING_CUE_ALLOWED_S
    reference: bool = False
    note: str = ""
    """Why a reference the rule asks for is missing ("": it is not)."""

    def to_record(self) -> dict[str, float]:
        """Flat float columns for the records (:data:`RECORD_KEYS`)."""
        out = {"missing_cue_violation": self.violation,
               "missing_cue_feasible": 1.0 if self.feasible else 0.0,
               "missing_cue_time_s": float(sum(self.time_s(d) for d in CUE_CHANNELS))}
        out.update({f"missing_cue.{dof}_s": self.time_s(dof) for dof in CUE_CHANNELS})
        return out


def combine_missing(uses: Sequence[MissingCueUse | None]) -> MissingCueUse | None:
    """One set's missing cues over several traces."""
    if not uses or any(u is None for u in uses):
        return None
    return MissingCueUse(tuple(c for u in uses for c in u.cues), uses[0].allowed_s,
                         reference=all(u.reference for u in uses),
                         note=next((u.note for u in uses if u.note), ""))
