"""OMCT tests through the real FMUs (path b): one sinusoidal run per test and frequency.

For each point the vehicle input of the test is a sine at the test frequency (all other
inputs at rest, f = (0, 0, G)); the washout FMU alone (platform ideal: the felt motion comes
from the *commanded* pose) or washout -> platform FMU (Gauss-Seidel, the project's master
loop) is run, the motion felt at the head is computed with
:func:`mcatune.signals.kinematics.felt_motion`, and gain and phase come from least-squares sine fits
(sine, cosine, offset and linear trend) of input and output over whole periods after the
transient has decayed.

Run length. The transient decays with the slowest pole ``sigma`` of the washout's linear model;
the run settles for ``(ln(1/settle_tol) + ln(peak gain / gain at w)) / sigma`` (plus
``platform_settle_s`` with a platform), rounded up to whole periods, then fits over at least
one whole period and ``min_window_s``. The step is ``period / steps_per_period`` or less
(``max_step_s``), so the numerical derivatives of the pose (second order, error
``(w h)^2 / 6`` at most) and the linear input interpolation (``(w h)^2 / 12``) stay below
0.2 %.

Amplitudes (:class:`SmallSignal`). Per point, the linear model predicts the commanded pose,
its rates and accelerations, and the tilt and tilt rate per unit input; the amplitude is the
nominal one (1 m/s^2, 0.05 rad) reduced until each stays below its bound: half the
washout's tilt limit and tilt-rate limit, and a small platform motion (0.05 m, 0.1 m/s,
1 m/s^2, 0.05 rad, 0.2 rad/s, 2 rad/s^2: a fraction of a MOOG 6DOF2000E-class workspace),
which keeps every limit inactive and the small-angle linearisation accurate (< 0.05 %).

Platform. The platform FMU is driven through its contract binding
(:meth:`mcatune.fmu.binding.PlatformBinding.run`, the same code as ``evaluate()``): only the
mapping's commanded DoFs are sent, with its scales and offsets, the platform starts at the
FMU values of the neutral pose, and its outputs are decoded back to the contract pose (a DoF
the platform does not produce reads 0).

Without a linear model (an FMU not built by mcatune's exporter, or a limit active at rest:
:mod:`mcatune.frequency.linear`) the runs still happen: nominal amplitudes, a fixed settling
time (``RunSettings.no_model_settle_s``), no model columns, ``cause`` ``"no linear model"``
unless a limit is seen, and the reason in the notes.

Diagnosis (column ``cause``). ``"limit: ..."`` when, over the fitted window, a tilt or
tilt-rate limit of the washout was reached or a platform actuator spent time at a limit
(``limit_time_i`` grew); otherwise ``"washout"`` when the washout alone differs from the
model, ``"platform lacks <DoFs>"`` when the washout commands a DoF the platform does not
produce, ``"platform dynamics"`` when the washout alone agrees but the platform's response
does not, ``"none"`` when the FMUs agree with the linear model (``Agreement``: 1 % gain, 2 deg).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from mcatune.conventions import MOTION, POSE, G, gravity_in_body
from mcatune.fmu.binding import PlatformBinding, bind_platform
from mcatune.fmu.instance import FmuInstance
from mcatune.fmu.master import run_single
from mcatune.frequency.linear import (
    ActiveLimitError,
    LinearModelUnavailable,
    washout_defaults,
)
from mcatune.frequency.lti import LinearModel, frequency_response
from mcatune.frequency.omct import nearest_branch_deg, omct_model, washout_linear_model
from mcatune.frequency.omct_catalog import (
    GRAVITY_COUPLING,
    OMCT_FREQUENCIES_RAD_S,
    OmctTest,
    select_tests,
)
from mcatune.frequency.omct_result import OmctResult
from mcatune.signals.kinematics import felt_motion

TILTS = ("tilt_roll", "tilt_pitch")
TILT_LIMITS = {"tilt_roll": ("tc_tilt_limit_x", "rl_rate_limit_x"),
               "tilt_pitch": ("tc_tilt_limit_y", "rl_rate_limit_y")}
"""Tilt outputs of the classical washout and the parameters that limit them (used when a
washout has them: amplitude bounds and the limit diagnosis)."""
REST = np.array([0.0, 0.0, G, 0.0, 0.0, 0.0])
"""Vehicle at rest, MOTION order."""


@dataclass(frozen=True)
class SmallSignal:
    """Bounds that keep a sinusoidal test linear (see the module docstring)."""

    force_m_s2: float = 1.0
    angle_rad: float = 0.05
    limit_fraction: float = 0.5
    position_m: float = 0.05
    velocity_m_s: float = 0.1
    acceleration_m_s2: float = 1.0
    attitude_rad: float = 0.05
    rate_rad_s: float = 0.2
    angular_acceleration_rad_s2: float = 2.0


@dataclass(frozen=True)
class Agreement:
    """When an FMU point agrees with the model: ``|g - g_m| <= gain_rtol g_m + gain_atol
    scale`` (``scale`` = 1, G or 1/G by test) and ``|phase - phase_m| <= phase_deg`` (phase
    not compared where ``g_m < 10 gain_atol scale``)."""

    gain_rtol: float = 0.01
    phase_deg: float = 2.0
    gain_atol: float = 1e-3

    def agrees(self, test: OmctTest, g: float, p: float, g_m: float, p_m: float) -> bool:
        atol = self.gain_atol * test.scale
        if not (np.isfinite(g) and np.isfinite(g_m)):
            return False
        if abs(g - g_m) > self.gain_rtol * g_m + atol:
            return False
        return g_m < 10 * atol or abs(p - p_m) <= self.phase_deg


@dataclass(frozen=True)
class RunSettings:
    """Time grid and run length of the sinusoidal runs (see the module docstring)."""

    steps_per_period: int = 64
    max_step_s: float = 0.01
    settle_tol: float = 1e-4
    min_window_s: float = 2.0
    platform_settle_s: float = 2.0
    max_settle_s: float = 300.0
    no_model_settle_s: float = 60.0


def fit_sine(time_s: np.ndarray, y: np.ndarray, omega_rad_s: float) -> tuple[complex, float]:
    """Phasor ``Y`` of ``y ~ Re(Y exp(j w t)) + c + d t`` by least squares, and the rms of
    the residual relative to the fitted amplitude's rms (harmonics, noise, transients)."""
    t = np.asarray(time_s, dtype=float)
    tc = t - t.mean()
    a = np.column_stack([np.cos(omega_rad_s * t), np.sin(omega_rad_s * t), np.ones_like(t), tc])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    phasor = complex(coef[0], -coef[1])
    resid = y - a @ coef
    amp_rms = abs(phasor) / math.sqrt(2.0)
    rel = float(np.sqrt(np.mean(resid**2)) / amp_rms) if amp_rms > 0 else math.inf
    return phasor, rel


def _limit_series(rec) -> np.ndarray:
    """(n, N) time at a limit per actuator from a decoded platform record (or empty)."""
    lt = getattr(rec, "limit_time_s", None)
    if lt is None:
        return np.zeros((len(rec.pose), 0))
    lt = np.asarray(lt, dtype=float)
    return lt if lt.ndim == 2 and lt.shape[0] == len(rec.pose) else np.zeros((len(rec.pose), 0))


def omct_fmu(
    params: Mapping[str, float] | None,
    washout_fmu: Path | str,
    platform_fmu: Path | str | None = None,
    head_offset_m: Sequence[float] = (0.0, 0.0, 0.0),
    *,
    tests: Sequence[str | int] | None = None,
    frequencies_rad_s: Sequence[float] | np.ndarray = OMCT_FREQUENCIES_RAD_S,
    platform_mapping: Path | str | None = None,
    platform_parameters: Mapping[str, float] | None = None,
    gravity_in_rotation_tests: bool = False,
    small: SmallSignal = SmallSignal(),
    agreement: Agreement = Agreement(),
    settings: RunSettings = RunSettings(),
) -> OmctResult:
    """OMCT tests by sinusoidal runs through the washout FMU (and the platform FMU).

    ``platform_fmu=None``: washout alone, platform ideal (felt from the commanded pose).
    ``platform_mapping``: the platform's contract mapping (TOML path; None: our names), used
    through :meth:`~mcatune.fmu.binding.PlatformBinding.run` like ``evaluate()``.
    ``platform_parameters`` are set on the platform FMU after the mapping's own ones.
    ``head_offset_m``: the head relative to the platform's reference point (platform frame,
    m). Columns added to :class:`OmctResult` ``points``: ``gain_model phase_model_deg``
    (path a; NaN without a linear model), ``gain_washout phase_washout_deg`` (felt from the
    commanded pose), ``agrees_model``, ``cause``, ``amplitude`` (test input units: m/s^2 or
    rad), ``amplitude_bound`` (what limited it), ``step_s``, ``duration_s``, ``residual``.
    """
    params = {k: float(v) for k, v in (params or {}).items()}
    sel = select_tests(tests)
    omega = np.asarray(frequencies_rad_s, dtype=float)
    defaults = washout_defaults(washout_fmu)
    p_all = {**defaults, **params}
    no_model = ""
    try:
        sys = washout_linear_model(params, defaults=defaults, fmu_path=washout_fmu)
    except (LinearModelUnavailable, ActiveLimitError) as exc:
        sys, no_model = None, str(exc)
    model = None
    sigma = -1.0
    if sys is not None:
        sigma = _slowest_decay(sys)
        model = omct_model(
            params, tests=[t.id for t in sel], frequencies_rad_s=omega,
            head_offset_m=head_offset_m, gravity_in_rotation_tests=gravity_in_rotation_tests,
            linear=sys,
        )
    rows = []
    washout = FmuInstance(washout_fmu, "omct_washout")
    platform = binding = None
    try:
        record = POSE + tuple(n for n in TILTS if n in washout.variables)
        if platform_fmu is not None:
            platform = FmuInstance(platform_fmu, "omct_platform")
            binding = bind_platform(platform, Path(platform_mapping) if platform_mapping
                                    else None)
        run = _Run(washout, platform, binding, dict(platform_parameters or {}), params, p_all,
                   tuple(head_offset_m), gravity_in_rotation_tests, agreement, settings, record)
        for test in sel:
            if model is not None:
                mp = model.points[model.points["test"] == test.id]
                dense = model.curves[model.curves["test"] == test.id]
                peak = float(np.nanmax(dense["gain"])) if len(dense) else 1.0
            for k, w in enumerate(omega):
                if model is None:
                    g_m = p_m = math.nan
                    amp = small.force_m_s2 if test.input_kind == "force" else small.angle_rad
                    rows.append(run.point(test, float(w), amp, "nominal (no linear model)",
                                          g_m, p_m, 1.0, -1.0))
                    continue
                g_m = float(mp["gain"].iloc[k])
                p_m = float(mp["phase_deg"].iloc[k])
                amp, bound = _amplitude(test, float(w), sys, p_all, small,
                                        gravity_in_rotation_tests)
                rows.append(run.point(test, float(w), amp, bound, g_m, p_m, peak, sigma))
    finally:
        washout.close()
        if platform is not None:
            platform.close()
    source = ("FMU: washout alone, ideal platform (felt from the commanded pose)"
              if platform_fmu is None else
              f"FMU: washout {Path(washout_fmu).name} -> platform {Path(platform_fmu).name}")
    notes = (model.notes if model is not None else ()) + (
        "sine fits over whole periods after the transient; amplitudes kept small "
        f"(<= {small.limit_fraction:g} of the tilt and tilt-rate limits, platform motion "
        f"<= {small.position_m:g} m, {small.attitude_rad:g} rad)",
        f"agreement with the model: {100 * agreement.gain_rtol:g} % gain, "
        f"{agreement.phase_deg:g} deg phase",
    )
    if no_model:
        notes += (f"no linear model, so no model columns: {no_model}",)
    return OmctResult(
        points=pd.DataFrame(rows), source=source, parameters=params,
        curves=model.curves if model is not None else None, notes=notes,
    )


def _slowest_decay(sys: LinearModel) -> float:
    """Decay rate (1/s) of the washout's slowest pole, an eigenvalue of its linear model:
    what a sine run waits out before its fit. The whole model's, not only the test's
    channel's: at a finite amplitude the FMU excites, at second order, states a channel does
    not show to first order (an adaptive washout's gains), and the longer wait costs only
    run time. Poles within 1e-6 of the imaginary axis are left out (the washout's
    integrators, which the pose shows at most as an offset or trend, both part of the sine
    fit). 0 when a pole is unstable."""
    real = sys.poles().real
    if np.any(real > 1e-6):
        return 0.0
    real = real[real < -1e-6]
    return float(np.min(-real)) if real.size else math.inf


def _input_phasors(test: OmctTest, w: float, gravity: bool) -> dict[str, complex]:
    """Washout input phasors (deviation from rest) per unit test input."""
    if test.input_kind == "force":
        return {test.input: 1.0}
    u = {test.input: 1j * w}
    if gravity and test.input in GRAVITY_COUPLING:
        f_name, df = GRAVITY_COUPLING[test.input]
        u[f_name] = df
    return u


def _amplitude(test: OmctTest, w: float, sys: LinearModel, p: Mapping[str, float],
               small: SmallSignal, gravity: bool) -> tuple[float, str]:
    """Largest input amplitude <= nominal keeping the signals the linear model predicts
    within ``small``, and what bounded it."""
    nominal = small.force_m_s2 if test.input_kind == "force" else small.angle_rad
    u = _input_phasors(test, w, gravity)
    h = frequency_response(sys, np.array([w]))[0]
    ins, outs = list(sys.input_labels), list(sys.output_labels)

    def amp(out: str) -> float:
        j = outs.index(out)
        return abs(sum(h[j, ins.index(name)] * ui for name, ui in u.items()))

    frac = small.limit_fraction
    caps: list[tuple[float, float, str]] = []  # (per-unit peak, bound, name)
    for out in ("x", "y", "z"):
        a = amp(out)
        caps += [(a, small.position_m, f"platform {out}"),
                 (a * w, small.velocity_m_s, f"platform {out} velocity"),
                 (a * w * w, small.acceleration_m_s2, f"platform {out} acceleration")]
    for out in ("roll", "pitch", "yaw"):
        a = amp(out)
        caps += [(a, small.attitude_rad, f"platform {out}"),
                 (a * w, small.rate_rad_s, f"platform {out} rate"),
                 (a * w * w, small.angular_acceleration_rad_s2, f"platform {out} acceleration")]
    for tilt, (lim, rate) in TILT_LIMITS.items():
        if tilt in outs and lim in p and rate in p:
            a = amp(tilt)
            caps += [(a, frac * p[lim], f"washout {tilt} limit"),
                     (a * w, frac * p[rate], f"washout {tilt} rate limit")]
    best, why = nominal, "nominal"
    for peak, limit, name in caps:
        if peak > 1e-12 and limit > 0 and limit / peak < best:
            best, why = limit / peak, name
    return best, why


def _signals(test: OmctTest, t: np.ndarray, w: float, amp: float, gravity: bool) -> np.ndarray:
    """Vehicle motion (n, 6) for a test: rest plus the sine of the test's input."""
    u = np.tile(REST, (t.size, 1))
    col = MOTION.index(test.input)
    if test.input_kind == "force":
        u[:, col] += amp * np.sin(w * t)
        return u
    angle = amp * np.sin(w * t)
    u[:, col] = amp * w * np.cos(w * t)
    if gravity and test.input in GRAVITY_COUPLING:
        zero = np.zeros_like(t)
        roll, pitch = (zero, angle) if test.input == "w_x" else (angle, zero)
        u[:, :3] = gravity_in_body(roll, pitch, zero)
    return u


def _response(test: OmctTest, t: np.ndarray, w: float, u: np.ndarray, felt: np.ndarray
              ) -> tuple[complex, float]:
    """Measured H (test units) and the output fit's relative residual."""
    u_ph, _ = fit_sine(t, u[:, MOTION.index(test.input)], w)
    y_ph, res = fit_sine(t, felt[:, MOTION.index(test.output)], w)
    if test.input_kind == "angle":
        u_ph /= 1j * w
    if test.output_kind == "angle":
        y_ph /= 1j * w
    return y_ph / u_ph, res


@dataclass
class _Run:
    """What every point of one :func:`omct_fmu` call shares."""

    washout: FmuInstance
    platform: FmuInstance | None
    binding: PlatformBinding | None
    plat_params: dict[str, float]
    params: dict[str, float]
    p_all: dict[str, float]
    head: tuple[float, ...]
    gravity: bool
    agreement: Agreement
    settings: RunSettings
    record: tuple[str, ...]

    def point(self, test: OmctTest, w: float, amp: float, bound: str, g_m: float, p_m: float,
              peak: float, sigma: float) -> dict:
        """Run one (test, frequency) point and return its row (``sigma < 0``: no model)."""
        return _run_point(self, test, w, amp, bound, g_m, p_m, peak, sigma)


def _settle_s(cfg: RunSettings, g_m: float, peak: float, sigma: float, platform: bool
              ) -> float:
    """Settling time before the fit window (module docstring)."""
    if sigma < 0:
        settle = cfg.no_model_settle_s
    elif sigma > 0:
        ratio = peak / g_m if g_m > 0 else 1e6
        settle = (math.log(1 / cfg.settle_tol) + math.log(max(1.0, ratio))) / sigma
    else:
        settle = cfg.max_settle_s
    if platform:
        settle += cfg.platform_settle_s
    return min(max(settle, 1.0), cfg.max_settle_s)


def _run_point(r: _Run, test: OmctTest, w: float, amp: float, bound: str, g_m: float,
               p_m: float, peak: float, sigma: float) -> dict:
    cfg = r.settings
    period = 2 * math.pi / w
    m = max(int(cfg.steps_per_period), math.ceil(period / cfg.max_step_s))
    h = period / m
    n_settle = math.ceil(_settle_s(cfg, g_m, peak, sigma, r.platform is not None) / period)
    n_win = max(1, math.ceil(cfg.min_window_s / period))
    n = (n_settle + n_win) * m
    t = np.arange(n + 1) * h
    u = _signals(test, t, w, amp, r.gravity)
    r.washout.reset_and_initialize(r.params, dict(zip(MOTION, u[0], strict=True)), 0.0)
    if r.platform is None:
        wrec = run_single(r.washout, t, u, MOTION, r.record)
        prec = None
    else:
        wrec, prec = r.binding.run(r.washout, r.platform, t, u, MOTION, r.record,
                                   r.plat_params)
    i0 = n_settle * m
    win = slice(i0, n)
    felt_cmd = felt_motion(t, wrec[:, :6], r.head)
    h_w, res_w = _response(test, t[win], w, u[win], felt_cmd[win])
    limits = _washout_limits(dict(zip(r.record[6:], wrec[win, 6:].T, strict=True)), h,
                             r.p_all)
    lacking: list[str] = []
    if prec is not None:
        felt_act = felt_motion(t, np.asarray(prec.pose, dtype=float), r.head)
        h_f, res_f = _response(test, t[win], w, u[win], felt_act[win])
        lt = _limit_series(prec)
        if lt.shape[1] and np.max(lt[n] - lt[i0]) > 0:
            limits.append("platform actuator at a limit")
        lacking = [d for d in r.binding.unproduced_dofs
                   if np.ptp(wrec[win, POSE.index(d)]) > 1e-9]
    else:
        h_f, res_f = h_w, res_w
    g_w, p_w = abs(h_w), float(nearest_branch_deg(np.degrees(np.angle(h_w)), p_m))
    g_f, p_f = abs(h_f), float(nearest_branch_deg(np.degrees(np.angle(h_f)), p_m))
    washout_ok = r.agreement.agrees(test, g_w, p_w, g_m, p_m)
    final_ok = r.agreement.agrees(test, g_f, p_f, g_m, p_m)
    if limits:
        cause = "limit: " + ", ".join(limits)
    elif sigma < 0:
        cause = "no linear model"
    elif not washout_ok:
        cause = "washout"
    elif not final_ok and lacking:
        cause = "platform lacks " + ", ".join(lacking)
    elif not final_ok:
        cause = "platform dynamics"
    else:
        cause = "none"
    return {
        "test": test.id, "number": test.number, "label": test.label, "unit": test.unit,
        "frequency_rad_s": w, "gain": g_f, "phase_deg": p_f,
        "gain_model": g_m, "phase_model_deg": p_m, "gain_washout": g_w,
        "phase_washout_deg": p_w, "agrees_model": bool(final_ok), "cause": cause,
        "amplitude": amp, "amplitude_bound": bound, "step_s": h, "duration_s": float(t[-1]),
        "residual": res_f,
    }


def _washout_limits(tilts: Mapping[str, np.ndarray], h: float, p: Mapping[str, float]
                    ) -> list[str]:
    """Tilt and tilt-rate limits the washout reached over a window (the tilts it records,
    when their limit parameters exist)."""
    out = []
    for name, series in tilts.items():
        lim_name, rate_name = TILT_LIMITS[name]
        if lim_name not in p or rate_name not in p:
            continue
        lim, rlim = p[lim_name], p[rate_name]
        rate = np.gradient(series, h)
        if lim > 0 and np.max(np.abs(series)) >= 0.98 * lim:
            out.append(f"washout {name} limit")
        if rlim > 0 and np.max(np.abs(rate)) >= 0.98 * rlim:
            out.append(f"washout {name} rate limit")
    return out
