"""A trace's start: does it begin mid-manoeuvre, and a fade-in that makes it begin at rest.

The washout starts from neutral (filters at rest, platform level) and takes its inputs as
deviations from rest: ``f = (0, 0, G)``, ``w = 0``. A trace that starts with a sustained
specific force or rotation (a recording cut from a longer run, a car already braking, an
aircraft in a turn) is a step at t = 0 for the washout's high-pass filters: the platform
surges and tilts in the first seconds although the vehicle's motion did not change, a
false cue. Two treatments were considered:

- starting the washout at the trace's initial steady state (its filter states set so that
  the first sample is "no change"): the FMU has no inputs for its internal states, so this
  would need a washout-specific initialisation in the Modelica model; not done;
- a fade-in of the inputs (:func:`fade_in`), done: the trace is blended from the
  rest-equivalent ``(0, 0, G, 0, 0, 0)`` to itself over ``duration_s`` along the quintic
  smootherstep ``s(u) = 10 u^3 - 15 u^4 + 6 u^5`` (value, slope and curvature continuous at
  both ends, so the fade adds no jerk step), or, with ``prepend=True``, a lead-in of that
  length is put before the trace, rising from rest to its first sample, and the recorded
  samples are kept unchanged (shifted by ``duration_s``).

:func:`starts_mid_manoeuvre` says whether a trace needs it: the initial value of each
channel (the intercept of a straight-line fit over the first ``window_s``, so a sine that
starts at 0 with its full slope is "at rest", and sample noise averages out) is compared
with rest, per DoF, against the perception thresholds
(:data:`mcatune.perception.PERCEPTION_THRESHOLDS`): an initial deviation a person would feel
is a false cue when the washout turns it into a transient.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping

import numpy as np

from mcatune.conventions import MOTION, G
from mcatune.errors import ConfigError
from mcatune.perception import PERCEPTION_THRESHOLDS
from mcatune.signals.traces import Trace, TraceWarning, trace_from_arrays

REST = np.array([0.0, 0.0, G, 0.0, 0.0, 0.0])
"""The rest-equivalent motion in MOTION order: gravity on f_z, zeros elsewhere."""

INITIAL_WINDOW_S = 0.1
"""Default length of the start over which the initial value is fitted (s)."""

UNITS = {"f_x": "m/s^2", "f_y": "m/s^2", "f_z": "m/s^2",
         "w_x": "rad/s", "w_y": "rad/s", "w_z": "rad/s"}


class MidManoeuvreWarning(TraceWarning):
    """A trace starts mid-manoeuvre and is used without a fade-in."""


def smootherstep(u: np.ndarray) -> np.ndarray:
    """``10 u^3 - 15 u^4 + 6 u^5`` on [0, 1] (clipped outside): 0 -> 1 with zero first and
    second derivatives at both ends."""
    u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u))


def initial_values(trace: Trace, window_s: float = INITIAL_WINDOW_S) -> np.ndarray:
    """Each channel's value at the first sample, from a straight line fitted over the first
    ``window_s`` (at least 3 samples), in MOTION order."""
    if not window_s > 0:
        raise ConfigError(f"window_s must be > 0 s, got {window_s}")
    n = max(3, min(trace.n_samples, int(round(window_s / trace.dt_s)) + 1))
    t = trace.time_s[:n] - trace.time_s[0]
    design = np.column_stack([np.ones(n), t])
    coef, *_ = np.linalg.lstsq(design, trace.motion[:n], rcond=None)
    return coef[0]


def starts_mid_manoeuvre(
    trace: Trace,
    thresholds: Mapping[str, float] | None = None,
    window_s: float = INITIAL_WINDOW_S,
) -> str | None:
    """Why the trace starts mid-manoeuvre, or None if it starts at rest.

    A channel counts when its initial value (:func:`initial_values`) differs from rest by
    more than its threshold (default: :data:`mcatune.perception.PERCEPTION_THRESHOLDS`).
    The reason names each such channel with its value, rest and threshold, and the remedy.
    """
    th = {**PERCEPTION_THRESHOLDS, **dict(thresholds or {})}
    x0 = initial_values(trace, window_s)
    found = []
    for j, c in enumerate(MOTION):
        dev = float(x0[j] - REST[j])
        if abs(dev) > th[c]:
            rest = f" (rest {REST[j]:.4g})" if REST[j] else ""
            found.append(f"{c} = {x0[j]:.4g} {UNITS[c]}{rest}, {abs(dev) / th[c]:.1f}x the "
                         f"threshold {th[c]:.3g}")
    if not found:
        return None
    return ("starts mid-manoeuvre: at t = 0 " + "; ".join(found) + ". The washout starts "
            "from neutral, so this is a step for its filters (a false cue in the first "
            "seconds): fade the inputs in (fade_in, mcatune trace --fade-in S)")


def fade_in(trace: Trace, duration_s: float, prepend: bool = False) -> Trace:
    """The trace faded in from rest over ``duration_s`` (module docstring).

    ``prepend=False``: ``m(t) = rest + s(u) (m(t) - rest)``, ``u = (t - t0) / duration_s``;
    the first sample is exactly rest, samples from ``t0 + duration_s`` on are unchanged.
    ``prepend=True``: ``round(duration_s / dt)`` lead-in samples go from rest to the first
    sample, then the trace, unchanged, starting ``duration_s`` later. ``duration_s = 0``
    returns the trace itself. A note says what was done.
    """
    if not (np.isfinite(duration_s) and duration_s >= 0):
        raise ConfigError(f"fade-in duration must be a finite number of seconds >= 0, got "
                          f"{duration_s}")
    if duration_s == 0:
        return trace
    t, m, dt = trace.time_s, trace.motion, trace.dt_s
    if prepend:
        n_lead = int(round(duration_s / dt))
        if n_lead < 1:
            raise ConfigError(f"fade-in {duration_s} s is shorter than one step ({dt:g} s)")
        s = smootherstep(np.arange(n_lead) / n_lead)[:, None]
        lead = REST + s * (m[0] - REST)
        time = t[0] + dt * np.arange(n_lead + trace.n_samples)
        motion = np.vstack([lead, m])
        note = (f"faded in: {n_lead} lead-in samples ({n_lead * dt:.6g} s) rise from rest "
                "(0, 0, G, 0, 0, 0) to the first sample (smootherstep); the recorded "
                f"samples follow, {n_lead * dt:.6g} s later")
    else:
        if duration_s > trace.duration_s:
            raise ConfigError(f"fade-in {duration_s} s is longer than the trace "
                              f"({trace.duration_s:.6g} s)")
        s = smootherstep((t - t[0]) / duration_s)[:, None]
        time, motion = t, REST + s * (m - REST)
        note = (f"faded in over the first {duration_s:.6g} s: blended from rest "
                "(0, 0, G, 0, 0, 0) to the recorded motion (smootherstep)")
    return trace_from_arrays(time, motion, trace.name, trace.notes + (note,))


def prepare_start(trace: Trace, fade_in_s: float = 0.0, prepend: bool = False) -> Trace:
    """What an evaluation should replay: the trace faded in over ``fade_in_s`` (> 0), or,
    without a fade-in, the trace itself with a :class:`MidManoeuvreWarning` (and a note) if
    it starts mid-manoeuvre. The run config's ``[trace] fade_in_s`` is meant to land here."""
    if fade_in_s:
        return fade_in(trace, fade_in_s, prepend=prepend)
    reason = starts_mid_manoeuvre(trace)
    if reason is None:
        return trace
    warnings.warn(f"trace '{trace.name}' {reason}", MidManoeuvreWarning, stacklevel=2)
    return Trace(trace.time_s, trace.motion, trace.name, trace.notes + (reason,))
