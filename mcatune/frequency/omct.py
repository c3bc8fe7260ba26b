"""OMCT-style frequency-response tests of washout + ideal platform, from the washout's own
linear model (path a).

The ten tests (:mod:`mcatune.frequency.omct_catalog`) at the twelve OMCT frequencies,
computed from :func:`mcatune.frequency.linear.linear_model` of the washout FMU (its CasADi
equations linearised at rest, every limit inactive) and an *ideal* platform (actual pose =
commanded pose), felt at the occupant's head. Path b, sinusoidal runs through the real
FMUs, is :func:`mcatune.frequency.sine_runs.omct_fmu`; both return an :class:`OmctResult`.
Only the washout's pose outputs ``x y z roll pitch yaw`` (the washout contract) are used, so
any washout FMU from mcatune's exporter works.

Choices (documented because OMCT leaves room):

- Rotational quantities are **angles**, as in OMCT (input the vehicle's angle, output the
  platform's angle at the head). For tests 1-3 angle/angle equals rate/rate exactly, so the
  gain is dimensionless; tests 7-8 are in (m/s^2)/rad, tests 9-10 in rad/(m/s^2). The
  platform angle is obtained from the angular velocity felt at the head (the body rate
  divided by j w), which equals the Euler-angle response to first order.
- In the rotational tests the vehicle's specific force stays at rest, (0, 0, G), by default:
  the vehicle rotates and nothing else, so test 7-8's output is the false specific force the
  platform's rotation creates through gravity (ideal gain 0). ``gravity_in_rotation_tests``
  instead feeds the specific force a vehicle rotating in gravity feels (f_y = +G theta for
  pitch, f_x = -G phi for roll, docs/conventions.md), for which the ideal test 7-8 gain is G.
- Phases are *natural*: continuous in frequency and anchored at the low-frequency asymptote
  of the transfer function (``90 deg x (zeros - poles at s = 0)``, +180 deg for a negative
  gain), so a 2nd-order high-pass starts at +180 deg and a low-pass at 0 deg.

Felt motion of an ideal platform, linearised about rest (pose small, head offset ``r`` in
the platform frame; :func:`mcatune.signals.kinematics.felt_motion` to first order)::

    w_felt = (pitch', roll', yaw')            alpha = w_felt'
    f_felt = a + G (-roll, pitch, 0) + alpha x r

Felt motion of an ideal platform, linearised about rest (pose small, head offset ``r`` in
the platform frame; :func:`mcatune.signals.kinematics.felt_motion` to first order), as
frequency responses (``s = j w``; the pose responses come from the state-space model, so a
channel that is improper, like the lever arm of the angular acceleration, is no problem)::

    w_felt = s (pitch, roll, yaw)            alpha = s w_felt
    f_felt = s^2 (x, y, z) + G (-roll, pitch, 0) + alpha x r
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mcatune.conventions import MOTION, POSE, G
from mcatune.errors import ConfigError
from mcatune.frequency.criteria import BOUNDS, Criteria, point_distances
from mcatune.frequency.linear import linear_model
from mcatune.frequency.lti import (
    LinearModel,
    as_linear_model,
    as_transfer_function,
    frequency_response,
)
from mcatune.frequency.omct_catalog import (
    GRAVITY_COUPLING,
    OMCT_FREQUENCIES_RAD_S,
    OmctTest,
    select_tests,
)
from mcatune.frequency.omct_result import OmctResult
from mcatune.models import DEFAULT_WASHOUT

PHASE_POINTS_PER_DECADE = 40
"""Density of the grid the phase is unwrapped on: a step of 6 % in frequency, so even a
damping ratio of 0.1 turns the phase by well under 180 deg between two points."""
LOW_FREQUENCY_FACTOR = 1e-2
"""The phase is anchored this factor below every pole and requested frequency."""
ORIGIN_POLE_RAD_S = 1e-6
"""Poles closer to the origin count as integrators (a repeated pole at 0 is computed as a
few ``1e-8`` ones); they set the low-frequency slope, not the grid's start."""


# -- the washout's linear model and the felt responses ------------------------------------


def washout_fmu_path(fmu_path: Path | str | None = None,
                     defaults: Mapping[str, float] | None = None) -> Path:
    """The washout FMU a model is derived from: ``fmu_path``, else the FMU ``defaults`` were
    read from (:func:`~mcatune.frequency.linear.washout_defaults` remembers it), else the
    project's default washout (built first if missing or stale)."""
    if fmu_path is not None:
        return Path(fmu_path)
    source = getattr(defaults, "fmu_path", None)
    if source is not None:
        return Path(source)
    # the exporter only when the default washout is asked for: measured 0.12-0.36 s of
    # imports (pymoca, antlr) that every evaluation worker would pay
    from mcatune.builder import ensure_fmu  # lazy: pymoca+antlr, 0.12-0.36 s

    return ensure_fmu(DEFAULT_WASHOUT)


def washout_linear_model(params: Mapping[str, float] | None = None, *,
                         defaults: Mapping[str, float] | None = None,
                         fmu_path: Path | str | None = None) -> LinearModel:
    """:func:`~mcatune.frequency.linear.linear_model` of the washout with ``params`` over
    ``defaults`` (the FMU's start values where both are silent)."""
    values = {**(defaults or {}), **(params or {})}
    return linear_model(washout_fmu_path(fmu_path, defaults), values)


def felt_responses(sys: LinearModel | Any, omega_rad_s: np.ndarray,
                   head_offset_m: Sequence[float] = (0.0, 0.0, 0.0),
                   channels: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """Vehicle motion -> motion felt at the head on an ideal platform, per channel.

    Keys ``"<in>-><out>"`` for every pair of :data:`~mcatune.conventions.MOTION` names (36),
    values the complex responses at ``omega_rad_s`` from the vehicle's deviation from rest
    (m/s^2, rad/s) to the felt deviation (specific force m/s^2, angular velocity rad/s,
    platform frame). ``sys`` is the washout's linear model (inputs ``f_x .. w_z``, outputs
    including ``x y z roll pitch yaw``): a :class:`~mcatune.frequency.lti.LinearModel` or
    a named ``control.StateSpace``. ``channels``: only these keys (the same values)."""
    sys = as_linear_model(sys)
    r = np.asarray(head_offset_m, dtype=float)
    if r.shape != (3,):
        raise ConfigError(f"head_offset_m must be a 3-vector, got {head_offset_m!r}")
    ins, outs = list(sys.input_labels), list(sys.output_labels)
    missing = [n for n in MOTION if n not in ins] + [n for n in POSE if n not in outs]
    if missing:
        raise ConfigError(f"{sys.name}: the washout's linear model lacks {', '.join(missing)} "
                          f"(the washout contract's inputs and pose outputs)")
    w = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
    s = 1j * w
    h = frequency_response(sys, w)
    wanted = None if channels is None else set(channels)
    out: dict[str, np.ndarray] = {}
    for u in MOTION:
        names = [n for n in MOTION if wanted is None or f"{u}->{n}" in wanted]
        if not names:
            continue
        j = ins.index(u)
        x, y, z, roll, pitch, yaw = (h[:, outs.index(n), j] for n in POSE)
        rates = [s * pitch, s * roll, s * yaw]
        al = [s * v for v in rates]
        for name in names:
            k = MOTION.index(name)
            if k == 0:
                v = s * s * x - G * roll + al[1] * r[2] - al[2] * r[1]
            elif k == 1:
                v = s * s * y + G * pitch + al[2] * r[0] - al[0] * r[2]
            elif k == 2:
                v = s * s * z + al[0] * r[1] - al[1] * r[0]
            else:
                v = rates[k - 3]
            out[f"{u}->{name}"] = v
    return out


def omct_test_response(test: OmctTest, felt: Mapping[str, np.ndarray], omega_rad_s: np.ndarray,
                  gravity_in_rotation_tests: bool = False) -> np.ndarray:
    """The complex response of one OMCT test (input and output as the test defines them:
    angles for rotations) from :func:`felt_responses` at the same frequencies."""
    s = 1j * np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
    h = np.array(felt[f"{test.input}->{test.output}"], dtype=complex)
    if test.input_kind == "angle":  # input angle theta: rate = s theta (+ gravity tilt)
        h = s * h
        if gravity_in_rotation_tests and test.input in GRAVITY_COUPLING:
            f_name, df_dangle = GRAVITY_COUPLING[test.input]
            h = h + df_dangle * felt[f"{f_name}->{test.output}"]
    if test.output_kind == "angle":  # output angle = felt rate / s
        h = h / s
    return h


def omct_responses(sys: LinearModel | Any, omega_rad_s: np.ndarray, *,
                   tests: Sequence[str | int] | None = None,
                   head_offset_m: Sequence[float] = (0.0, 0.0, 0.0),
                   gravity_in_rotation_tests: bool = False) -> dict[str, np.ndarray]:
    """One complex response per OMCT test (by id) at ``omega_rad_s``, ideal platform."""
    sel = select_tests(tests)
    channels = [f"{t.input}->{t.output}" for t in sel]
    if gravity_in_rotation_tests:
        channels += [f"{GRAVITY_COUPLING[t.input][0]}->{t.output}" for t in sel
                     if t.input_kind == "angle" and t.input in GRAVITY_COUPLING]
    felt = felt_responses(sys, omega_rad_s, head_offset_m, channels)
    return {t.id: omct_test_response(t, felt, omega_rad_s, gravity_in_rotation_tests)
            for t in sel}


# -- gain and natural phase ---------------------------------------------------------------


def phase_grid(omega_rad_s: np.ndarray, poles: np.ndarray,
               points_per_decade: int = PHASE_POINTS_PER_DECADE) -> np.ndarray:
    """A dense grid from far below every pole and requested frequency up to the highest
    requested one, containing ``omega_rad_s``: the support of :func:`natural_phase_deg`."""
    omega = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
    if np.any(omega <= 0) or not np.all(np.isfinite(omega)):
        raise ConfigError("frequencies must be positive and finite")
    mags = np.abs(np.atleast_1d(poles))
    mags = mags[mags > ORIGIN_POLE_RAD_S]
    w_lo = min(float(omega.min()), float(mags.min()) if mags.size else np.inf)
    w_lo *= LOW_FREQUENCY_FACTOR
    w_hi = float(omega.max())
    n = int(max(50, points_per_decade * np.log10(w_hi / w_lo)))
    return np.unique(np.concatenate([[w_lo / 10], np.geomspace(w_lo, w_hi, n), omega]))


def natural_phase_deg(grid: np.ndarray, response: np.ndarray) -> np.ndarray:
    """Unwrapped phase (deg) of ``response`` on ``grid`` (from :func:`phase_grid`), anchored
    at the low-frequency asymptote ``c (j w)^k``: ``90 k deg``, +180 deg for ``c < 0``. The
    integer ``k`` (zeros minus poles at s = 0) is the slope of the gain over the grid's first
    decade. A response that is zero everywhere has phase NaN. ``response`` may hold one
    response per row (the last axis on ``grid``)."""
    resp = np.asarray(response, dtype=complex)
    if resp.ndim > 1:  # one response per row, unwrapped together
        rows = resp.reshape(-1, resp.shape[-1])
        phase = np.degrees(np.unwrap(np.angle(rows), axis=-1))
        for r, row in enumerate(rows):
            phase[r] = _anchored(grid, row, phase[r])
        return phase.reshape(resp.shape)
    return _anchored(grid, resp, np.degrees(np.unwrap(np.angle(resp))))


def _anchored(grid: np.ndarray, resp: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """The unwrapped ``phase`` of one response shifted to its low-frequency anchor."""
    mag = np.abs(resp)
    if not np.any(mag > 0):
        return np.full(resp.shape, np.nan)
    k = int(np.round(np.log10(mag[1] / mag[0]) / np.log10(grid[1] / grid[0])))
    c = resp[1] / (1j * grid[1]) ** k
    phase0 = 90.0 * k + (180.0 if c.real < 0 else 0.0)
    return phase + 360.0 * np.round((phase0 - phase[1]) / 360.0)


def bode_points(response: np.ndarray, grid: np.ndarray, omega_rad_s: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Gain and natural phase (deg) at ``omega_rad_s`` (points of ``grid``) of a response
    evaluated on ``grid`` (or one per row); a zero response has gain 0 and phase NaN."""
    idx = np.searchsorted(grid, np.atleast_1d(omega_rad_s))
    phase = natural_phase_deg(grid, response)
    return np.abs(response[..., idx]), phase[..., idx]


def bode_data(tf: Any, omega_rad_s: Sequence[float] | np.ndarray,
              points_per_decade: int = 200) -> tuple[np.ndarray, np.ndarray]:
    """Gain and natural phase (deg) of a SISO system at ``omega_rad_s``
    (:func:`natural_phase_deg`): a :class:`~mcatune.frequency.lti.TransferFunction` or
    python-control transfer function (evaluated as polynomials), a
    :class:`~mcatune.frequency.lti.LinearModel` or ``control.StateSpace`` (by its state
    space)."""
    omega = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
    if isinstance(tf, LinearModel) or all(hasattr(tf, k) for k in "ABCD"):
        model = as_linear_model(tf)
        if (model.noutputs, model.ninputs) != (1, 1):
            raise ConfigError(f"bode_data needs a SISO system, {model.name} has "
                              f"{model.noutputs} outputs and {model.ninputs} inputs")
        grid = phase_grid(omega, model.poles(), points_per_decade)
        resp = model.frequency_response(grid)[:, 0, 0]
    else:
        siso = as_transfer_function(tf)
        grid = phase_grid(omega, siso.poles(), points_per_decade)
        resp = siso.frequency_response(grid)
    return bode_points(resp, grid, omega)


def nearest_branch_deg(phase_deg: np.ndarray | float, reference_deg: np.ndarray | float
                       ) -> np.ndarray:
    """``phase_deg`` shifted by the multiple of 360 deg that brings it closest to
    ``reference_deg`` (NaN reference: wrapped to (-180, 180])."""
    p = np.asarray(phase_deg, dtype=float)
    ref = np.asarray(reference_deg, dtype=float)
    ref = np.where(np.isfinite(ref), ref, 0.0)
    return p - 360.0 * np.round((p - ref) / 360.0)


def omct_model(
    params: Mapping[str, float] | None = None,
    *,
    tests: Sequence[str | int] | None = None,
    frequencies_rad_s: Sequence[float] | np.ndarray = OMCT_FREQUENCIES_RAD_S,
    head_offset_m: Sequence[float] = (0.0, 0.0, 0.0),
    gravity_in_rotation_tests: bool = False,
    defaults: Mapping[str, float] | None = None,
    fmu_path: Path | str | None = None,
    curve_points_per_decade: int = 40,
    linear: LinearModel | Any | None = None,
) -> OmctResult:
    """OMCT tests from the washout's linear model (path a): limits inactive, ideal platform,
    felt at ``head_offset_m`` (platform frame, m) from the platform's reference point.

    The model is ``linear`` if given (a :class:`~mcatune.frequency.lti.LinearModel` or a
    named ``control.StateSpace``), else :func:`washout_linear_model` of ``params`` over
    ``defaults`` for the washout FMU :func:`washout_fmu_path` picks. Raises
    :class:`~mcatune.frequency.linear.LinearModelUnavailable` for an FMU without equations
    and :class:`~mcatune.frequency.linear.ActiveLimitError` for a limit active at rest."""
    sel = select_tests(tests)
    sys = as_linear_model(linear) if linear is not None else washout_linear_model(
        params, defaults=defaults, fmu_path=fmu_path)
    omega = np.asarray(frequencies_rad_s, dtype=float)
    dense = curve_frequencies(omega, curve_points_per_decade)
    grid = phase_grid(np.concatenate([omega, dense]), sys.poles())
    responses = omct_responses(sys, grid, tests=[t.id for t in sel], head_offset_m=head_offset_m,
                               gravity_in_rotation_tests=gravity_in_rotation_tests)
    rows, curves = [], []
    for test in sel:
        resp = responses[test.id]
        rows.append(_frame(test, omega, *bode_points(resp, grid, omega)))
        curves.append(_frame(test, dense, *bode_points(resp, grid, dense)))
    return OmctResult(
        points=pd.concat(rows, ignore_index=True),
        source=f"model (linear model of {sys.name}, ideal platform)",
        parameters={k: float(v) for k, v in (params or {}).items()},
        curves=pd.concat(curves, ignore_index=True),
        notes=_notes(head_offset_m, gravity_in_rotation_tests),
    )


def curve_frequencies(omega_rad_s: np.ndarray, points_per_decade: int = 40) -> np.ndarray:
    """The dense grid of :func:`omct_model`'s curves: from half the lowest requested
    frequency to twice the highest."""
    omega = np.asarray(omega_rad_s, dtype=float)
    lo, hi = float(omega.min()) / 2, float(omega.max()) * 2
    return np.geomspace(lo, hi, max(2, int(points_per_decade * np.log10(hi / lo))))


class OmctPenalty:
    """``criteria_penalty(omct_model(params, defaults=defaults), criteria)`` per parameter
    set, without what the penalty does not read: no tables, no curves, the tests without a
    range left out, their bounds at the OMCT frequencies interpolated once, the responses
    of the pose outputs only and up to the highest OMCT frequency (the natural phase is
    unwrapped from the grid's low end, so the points' phases are those of the whole grid).
    The same grid, responses and distances as that path; the sum within 1e-12 of it
    (tests/test_frequency.py), at a fraction of its time (docs/frequency.md).

    ``params`` over ``defaults`` over the washout FMU's start values, as
    :func:`washout_linear_model`; the linear model at rest by the one-call
    :class:`~mcatune.frequency.linear.RestLinearisation`."""

    def __init__(self, criteria: Criteria, *, defaults: Mapping[str, float] | None = None,
                 fmu_path: Path | str | None = None, tests: Sequence[str | int] | None = None,
                 frequencies_rad_s: Sequence[float] | np.ndarray = OMCT_FREQUENCIES_RAD_S,
                 head_offset_m: Sequence[float] = (0.0, 0.0, 0.0),
                 gravity_in_rotation_tests: bool = False,
                 curve_points_per_decade: int = 40) -> None:
        self.criteria = criteria
        self.defaults = defaults
        self.fmu_path = washout_fmu_path(fmu_path, defaults)
        self.omega = np.asarray(frequencies_rad_s, dtype=float)
        self.support = np.concatenate([self.omega, curve_frequencies(
            self.omega, curve_points_per_decade)])
        self.head_offset_m = tuple(float(v) for v in head_offset_m)
        self.gravity = bool(gravity_in_rotation_tests)
        self.tests: list[str] = []
        bounds = []
        for test in select_tests(tests):
            b = criteria.bounds(test.id, self.omega)
            if any(np.any(np.isfinite(v)) for v in b.values()):  # else it adds 0
                self.tests.append(test.id)
                bounds.append(b)
        self.bounds = {k: np.concatenate([b[k] for b in bounds]) if bounds else np.zeros(0)
                       for k in BOUNDS}
        """Each bound of every point, test after test (as :func:`check` orders them)."""

    def __call__(self, params: Mapping[str, float] | None = None) -> float:
        """The penalty of ``params`` (0 when every point is in range)."""
        return self.of_model(washout_linear_model(params, defaults=self.defaults,
                                                  fmu_path=self.fmu_path))

    def of_model(self, sys: LinearModel | Any) -> float:
        """The penalty of a washout's linear model."""
        if not self.tests:
            return 0.0
        sys = as_linear_model(sys)
        missing = [n for n in MOTION if n not in sys.inputs] + [
            n for n in POSE if n not in sys.outputs]
        if not missing:
            sys = sys.subsystem(list(POSE), list(MOTION))
        grid = phase_grid(self.support, sys.poles())
        grid = grid[: int(np.searchsorted(grid, self.omega.max(), side="right"))]
        responses = omct_responses(sys, grid, tests=self.tests,
                                   head_offset_m=self.head_offset_m,
                                   gravity_in_rotation_tests=self.gravity)
        gain, phase = bode_points(np.array([responses[t] for t in self.tests]), grid,
                                  self.omega)
        return float(np.sum(point_distances(gain.ravel(), phase.ravel(), self.bounds)))


_PENALTIES: dict[tuple[int, int], OmctPenalty] = {}


def omct_penalty(params: Mapping[str, float] | None, criteria: Criteria, *,
                 defaults: Mapping[str, float] | None = None) -> float:
    """``OmctPenalty(criteria, defaults=defaults)(params)``, the penalty object kept per
    criteria and defaults object (an evaluator's), so its set-up is done once."""
    key = (id(criteria), id(defaults))
    found = _PENALTIES.get(key)
    if found is None or found.criteria is not criteria or found.defaults is not defaults:
        if len(_PENALTIES) > 16:
            _PENALTIES.clear()
        found = _PENALTIES[key] = OmctPenalty(criteria, defaults=defaults)
    return found(params)


def _frame(test: OmctTest, omega: np.ndarray, gain: np.ndarray, phase: np.ndarray
           ) -> pd.DataFrame:
    return pd.DataFrame({
        "test": test.id, "number": test.number, "label": test.label, "unit": test.unit,
        "frequency_rad_s": omega, "gain": gain, "phase_deg": phase,
    })


def _notes(head_offset_m: Sequence[float], gravity: bool) -> tuple[str, ...]:
    r = ", ".join(f"{v:g}" for v in head_offset_m)
    return (
        f"felt at the head, offset ({r}) m from the platform reference point",
        "rotations as angles; rotational tests with "
        + ("the gravity tilt of the vehicle's specific force" if gravity
           else "the vehicle's specific force held at rest (0, 0, g)"),
    )


__all__ = [
    "LOW_FREQUENCY_FACTOR", "ORIGIN_POLE_RAD_S", "PHASE_POINTS_PER_DECADE", "OmctPenalty",
    "bode_data", "bode_points", "curve_frequencies", "felt_responses", "natural_phase_deg",
    "nearest_branch_deg", "omct_model", "omct_penalty", "omct_responses", "omct_test_response",
    "phase_grid", "washout_fmu_path", "washout_linear_model",
]
