"""False cues: what the occupant feels that the vehicle does not do, one definition for the
objective and the verdict (``docs/false-cues.md``).

Per channel, with the run's perception threshold ``th`` (``[fitness] thresholds``, else the
defaults of :data:`mcatune.perception.PERCEPTION_THRESHOLDS`), signals taken relative to
their rest value (f_z - g):

- **rotation** (w_x pitch, w_y roll, w_z yaw): the felt rate above ``th`` while the
  vehicle's rate on that axis is at or below it (tilt coordination felt as a rotation, a
  high-pass overshoot after the vehicle stops rotating);
- **specific force** (f_x sway, f_y surge, f_z heave): the felt force above ``th`` and
  either against the vehicle's (opposite sign, the vehicle's above ``th`` too: the tilt
  return, a high-pass overshoot) or without one (the vehicle's at or below ``th``).

"Above" starts at ``th x (1 + FALSE_CUE_RTOL)``. Each channel gives its flagged time, the
time against / without, the peak, and the **excess**: the flagged time weighted by how far
above the threshold it is, ``sum((|felt| / th - 1) dt)`` (threshold-seconds), so that a cue
at twice the threshold counts twice a cue just above it.

In the objective (:class:`FalseCueSpec`, the ``[false_cues]`` table) a channel is within
its allowance while its flagged time is at most ``allowed_s`` (default
:data:`FALSE_CUE_ALLOWED_S`, the verdict's green limit); beyond it, its violation is
``(time - allowed_s) x (1 + mean excess)``: zero at the allowance, growing with both the
time and the size of the cue. ``mode = "constraint"`` (default) ranks a set with any
violation behind every set without (as the workspace rule does); ``"penalty"`` adds
``weight x violation`` to the fitness; ``"off"`` is the paper's objective.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mcatune.conventions import MOTION, REST_VALUES
from mcatune.evaluation.workspace import rule_terms
from mcatune.perception import PERCEPTION_THRESHOLDS

ROTATION_CUES: dict[str, tuple[str, int | None]] = {
    "w_y": ("roll", 3), "w_x": ("pitch", 4), "w_z": ("yaw", None)}
"""Rotation channels: MOTION channel -> (its name, the washout output column of its tilt
angle in :data:`mcatune.evaluation.evaluate.WASHOUT_EXTRA`, None where no tilt drives it)."""

FORCE_CUES: dict[str, str] = {"f_x": "sway", "f_y": "surge", "f_z": "heave"}
"""Specific-force channels: MOTION channel -> its name."""

CUE_CHANNELS = (*ROTATION_CUES, *FORCE_CUES)

FALSE_CUE_ALLOWED_S = 0.5
"""The flagged time per channel and trace within which a false cue is tolerated (the
verdict's green limit and the objective's default allowance). A tolerance of this project
against flagging isolated samples, NOT a perceptual figure: short motions are felt at or
below the thresholds used here (Benson, Spencer & Stott 1986, Aviat. Space Environ. Med.
57: 1088-1096, found the fore-aft detection threshold rising with stimulus duration from
0.98 to 6.96 s; Soyka et al. 2012, Exp. Brain Res. 220: 89-99, yaw thresholds falling from
about 2 deg/s for 6.7 s motions to 0.8 deg/s for 0.3 s ones)."""

FALSE_CUE_RTOL = 0.01
"""A felt signal counts as above a threshold from ``threshold x (1 + FALSE_CUE_RTOL)``: the
classical washout's default tilt-rate limit equals the rotation threshold (3 deg/s), and a
tilt running at that limit reads up to 0.03 % above it in the felt rate (measured on the
bundled lap), which is a tilt at the threshold, not above it."""

FALSE_CUE_MODES = ("constraint", "penalty", "off")
DEFAULT_FALSE_CUE_WEIGHT = 1.0


class CueRuleSpec(BaseModel):
    """A cue rule's table in a run config: its mode, allowance and penalty weight (the
    false cues' :class:`FalseCueSpec`, the missing cues'
    :class:`mcatune.evaluation.missing_cues.MissingCueSpec`)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    mode: Literal["constraint", "penalty", "off"] = Field(
        "constraint", description='"constraint" (default), "penalty" or "off"')
    allowed_s: float = Field(FALSE_CUE_ALLOWED_S, ge=0.0, le=1e6, allow_inf_nan=False,
                             description="a number of seconds >= 0")
    weight: float = Field(DEFAULT_FALSE_CUE_WEIGHT, ge=0.0, le=1e6, allow_inf_nan=False,
                          description="a number >= 0 (penalty mode)")

    def fitness_term(self, use: CueUse) -> tuple[float, float]:
        """(penalty added to the objective, constraint violation) of ``use``."""
        return rule_terms(self.mode, self.weight, use.violation)


class FalseCueSpec(CueRuleSpec):
    """How false cues enter the objective: the ``[false_cues]`` table of a run config (the
    same model is the config's field; module docstring)."""


@dataclass(frozen=True)
class FalseCue:
    """A false cue on one channel of one evaluation (SI units; module docstring).

    ``duration_s`` = samples flagged x the sample interval; ``peak`` the largest felt
    |value - rest| among them; ``excess_s`` the flagged time weighted by the excess over
    the threshold (threshold-seconds); ``tilt_rate_peak`` (roll, pitch) the tilt
    coordination's largest |rate| among them (NaN: the washout gives no tilt angle)."""

    dof: str
    threshold: float
    trace_s: float
    duration_s: float
    peak: float
    longest_s: float
    against_s: float = 0.0
    without_s: float = 0.0
    tilt_rate_peak: float = math.nan
    excess_s: float = 0.0

    @property
    def share(self) -> float:
        """The flagged time as a share of the trace."""
        return self.duration_s / self.trace_s if self.trace_s > 0 else math.nan

    def violation(self, allowed_s: float = FALSE_CUE_ALLOWED_S) -> float:
        """``(duration - allowed) x (1 + mean excess)`` beyond the allowance, else 0."""
        over = self.duration_s - allowed_s
        if over <= 0 or self.duration_s <= 0:
            return 0.0
        return over * (1.0 + self.excess_s / self.duration_s)


def cue_thresholds(thresholds: Mapping[str, float] | None = None) -> dict[str, float]:
    """The perception threshold of each cue channel: the run's (``[fitness]
    thresholds``) where positive, else the default of
    :data:`mcatune.perception.PERCEPTION_THRESHOLDS` (a fitness without thresholds does
    not make a false cue imperceptible)."""
    given = thresholds or {}
    return {dof: float(given[dof]) if float(given.get(dof, 0.0)) > 0
            else float(PERCEPTION_THRESHOLDS[dof]) for dof in CUE_CHANNELS}


def false_cue_masks(vehicle: np.ndarray, felt: np.ndarray, dof: str, threshold: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(flagged samples, of which against the vehicle's) of one channel (1-D signals, SI,
    absolute: the rest value is removed here)."""
    rest = REST_VALUES.get(dof, 0.0)
    v = np.asarray(vehicle, dtype=float) - rest
    f = np.asarray(felt, dtype=float) - rest
    felt_above = np.abs(f) > threshold * (1.0 + FALSE_CUE_RTOL)
    quiet = np.abs(v) <= threshold
    if dof in ROTATION_CUES:
        return felt_above & quiet, np.zeros(f.shape, dtype=bool)
    # np.sign(f) != np.sign(v), written with comparisons (the same for every value, NaN
    # included): np.sign is ~40 us on 9,001 samples, 0.25 ms of an evaluation's false cues
    differ = ((f > 0) != (v > 0)) | ((f < 0) != (v < 0)) | np.isnan(f) | np.isnan(v)
    against = felt_above & ~quiet & differ
    return (felt_above & quiet) | against, against


def _longest(mask: np.ndarray) -> int:
    """The longest run of True samples."""
    if not mask.any():
        return 0
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return int(np.max(np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)))


def false_cue(time_s: np.ndarray, vehicle: np.ndarray, felt: np.ndarray, dof: str,
              threshold: float, tilt_rad: np.ndarray | None = None) -> FalseCue:
    """The :class:`FalseCue` of one channel: ``vehicle``/``felt`` its 1-D signals (SI),
    ``tilt_rad`` the tilt coordination's angle on that axis (roll and pitch)."""
    t = np.asarray(time_s, dtype=float)
    trace_s = float(t[-1] - t[0]) if t.size > 1 else 0.0
    dt = trace_s / (t.size - 1) if t.size > 1 else 0.0
    mask, against = false_cue_masks(vehicle, felt, dof, threshold)
    n, n_against = int(mask.sum()), int(against.sum())
    f = np.abs(np.asarray(felt, dtype=float) - REST_VALUES.get(dof, 0.0))
    flagged = f[mask] if n else f[:0]
    tilt_peak = math.nan
    if tilt_rad is not None and t.size > 1 and np.isfinite(tilt_rad).all():
        rate = np.abs(np.gradient(np.asarray(tilt_rad, dtype=float), t))
        tilt_peak = float(rate[mask].max()) if n else 0.0
    return FalseCue(dof, float(threshold), trace_s, n * dt,
                    float(flagged.max()) if n else 0.0, _longest(mask) * dt,
                    n_against * dt, (n - n_against) * dt, tilt_peak,
                    float(np.sum(flagged / threshold - 1.0) * dt) if n else 0.0)


def false_cues(time_s: np.ndarray, vehicle: np.ndarray, felt: np.ndarray,
               thresholds: Mapping[str, float] | None = None,
               washout_extra: np.ndarray | None = None) -> dict[str, FalseCue]:
    """The false cues of one evaluation's signals ((n, 6) MOTION order; ``washout_extra``
    the washout's extra outputs, for the tilt rates), per channel of :data:`CUE_CHANNELS`;
    ``thresholds``: :func:`cue_thresholds`'s input."""
    th = cue_thresholds(thresholds)
    out = {}
    for dof in CUE_CHANNELS:
        j = MOTION.index(dof)
        tilt = None
        column = ROTATION_CUES.get(dof, (None, None))[1]
        if column is not None and washout_extra is not None and np.ndim(washout_extra) == 2 \
                and np.shape(washout_extra)[1] > column:
            tilt = np.asarray(washout_extra)[:, column]
        out[dof] = false_cue(time_s, vehicle[:, j], felt[:, j], dof, th[dof], tilt)
    return out


def false_cues_of(result: Any, thresholds: Mapping[str, float] | None = None
                  ) -> dict[str, FalseCue]:
    """:func:`false_cues` of an :class:`~mcatune.evaluation.evaluate.EvaluationResult`."""
    return false_cues(result.time_s, result.vehicle, result.felt, thresholds,
                      getattr(result, "washout_extra", None))


def false_cue_samples(result: Any, thresholds: Mapping[str, float] | None = None
                      ) -> dict[str, np.ndarray]:
    """The samples of one evaluation flagged as a false cue, per channel (the report shades
    them in its signal figure); the same rules as :func:`false_cues`."""
    th = cue_thresholds(thresholds)
    return {dof: false_cue_masks(result.vehicle[:, MOTION.index(dof)],
                                 result.felt[:, MOTION.index(dof)], dof, th[dof])[0]
            for dof in CUE_CHANNELS}


RECORD_KEYS = ("false_cue_violation", "false_cue_feasible", "false_cue_time_s",
               "false_cue_worst_s", *(f"false_cue.{dof}_s" for dof in CUE_CHANNELS))
"""Keys of :meth:`FalseCueUse.to_record` (columns of a run's ``evaluations.csv``): the
set's figures, then the flagged time per channel (summed over the traces)."""


@dataclass(frozen=True)
class CueUse:
    """A cue rule's figures of one evaluation, or of one set over several traces: per
    trace and channel a cue with ``duration_s`` and ``violation(allowed_s)``, against an
    allowance per channel and trace (small: no time signals). The false cues'
    (:class:`FalseCueUse`) and the missing cues'
    (:class:`mcatune.evaluation.missing_cues.MissingCueUse`)."""

    cues: tuple[Mapping[str, Any], ...]  # one mapping per trace
    allowed_s: float = FALSE_CUE_ALLOWED_S
    violation: float = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "violation", float(sum(
            c.violation(self.allowed_s) for trace in self.cues for c in trace.values())))

    @property
    def feasible(self) -> bool:
        return self.violation == 0.0

    def time_s(self, dof: str) -> float:
        """The flagged (or missed) time of one channel, summed over the traces."""
        return float(sum(trace[dof].duration_s for trace in self.cues))


@dataclass(frozen=True)
class FalseCueUse(CueUse):
    """The false cues of one evaluation, or of one set over several traces."""

    cues: tuple[Mapping[str, FalseCue], ...]  # one mapping per trace

    @property
    def worst_s(self) -> float:
        """The longest flagged time of any channel on any trace."""
        return max((c.duration_s for trace in self.cues for c in trace.values()), default=0.0)

    def to_record(self) -> dict[str, float]:
        """Flat float columns for the records (:data:`RECORD_KEYS`)."""
        out = {"false_cue_violation": self.violation,
               "false_cue_feasible": 1.0 if self.feasible else 0.0,
               "false_cue_time_s": float(sum(self.time_s(d) for d in CUE_CHANNELS)),
               "false_cue_worst_s": self.worst_s}
        out.update({f"false_cue.{dof}_s": self.time_s(dof) for dof in CUE_CHANNELS})
        return out


def measure_false_cues(results: Sequence[Any], thresholds: Mapping[str, float] | None,
                       allowed_s: float = FALSE_CUE_ALLOWED_S) -> FalseCueUse:
    """The :class:`FalseCueUse` of one set's evaluation results (one per trace)."""
    return FalseCueUse(tuple(false_cues_of(r, thresholds) for r in results), allowed_s)
