"""The envelope certificate: the worst case over every input inside a declared envelope.

A run config's optional ``[envelope]`` table declares the range the vehicle can produce on
each motion channel (``f_x .. w_z``, SI, ``f_z`` with gravity; a channel not given is held
at rest). For a washout parameter set, :class:`EnvelopeCertifier` bounds every actuator's
excursion over *every* input signal inside that envelope, and says whether any actuator (or,
on a platform without actuator outputs, any pose DoF) could reach ``max_stroke_fraction``
of its half stroke. ``docs/envelope.md`` has the method, its assumptions and the figures.

The method, in short:

- For a stable LTI map with impulse response h, the largest output over inputs ``u`` in
  ``[a, b]`` (``m = (a+b)/2``, ``r = (b-a)/2``) is ``m H(0) + r ||h||_1``; it is reached at
  time T by the bang-bang input ``u(t) = m + r sign(h(T - t))``. Several inputs add.
- The washout's linear model comes from its FMU's own equations
  (:mod:`mcatune.frequency.linear`). The tilt coordination (asin, angle and rate limits)
  stays in it where the envelope provably keeps both limits inactive (the asin's sector and
  the tracker's lag then enter as a small bounded input); elsewhere it is cut out and its
  output is a free signal bounded in angle and rate (:func:`free_tilt_spread`). The
  rotations of TX and RX (the
  commanded attitude turns the force vector and the rate vector) are bounded by interval
  arithmetic on their exact remainders, fed in as further bounded inputs.
- The platform's inverse kinematics near neutral, ``l = l0 + J q + q'Hq/2``, and its
  servo's overshoot (the total variation of its step response) are measured from the
  platform FMU itself by small constant poses, so a vendor's FMU can be dropped in.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError, field_validator

from mcatune.conventions import MOTION, G
from mcatune.errors import ConfigError
from mcatune.evaluation.cues import REST_VALUES as REST_OF
from mcatune.evaluation.trace_specs import TraceSpec

REST_VALUES: dict[str, float] = {n: REST_OF.get(n, 0.0) for n in MOTION}
"""Each motion channel at rest: level and still, gravity in f_z."""

ENVELOPE_KEYS = (*MOTION, "traces")
"""Keys of the ``[envelope]`` table."""

SUPPORTED_WASHOUT = "ClassicalWashout"
TILT_OUTPUTS = ("tilt_roll", "tilt_pitch")
TILT_AXES = ("x", "y")  # tilt_roll from f_x, tilt_pitch from f_y
TILT_PATH_PREFIXES = ("lpf_", "tc_", "rl_")
"""Parameters of the tilt path only; the cut linear model does not depend on them, so they
are linearised at their start values (a rate limit of 0 would otherwise have no model)."""
SCALE_PARAMETERS = ("ta_scale_x", "ta_scale_y", "ta_scale_z",
                    "ra_scale_x", "ra_scale_y", "ra_scale_z")

PROBE_STEP = 1e-3
"""Pose probe (m and rad) for the platform's Jacobian and Hessian."""
PROBE_HOLD_S = 1.0
PROBE_DT_S = 0.01
SETTLE_TOL_M = 1e-9
IMPULSE_DT_MAX_S = 0.01
IMPULSE_STEPS_PER_RAD = 10.0
"""The impulse response is sampled at ``min(0.01 s, 1 / (10 |lambda|max))``, doubled as
the fast poles die out (:func:`impulse_norms`)."""
IMPULSE_INACTIVE = 1e-6
"""A pole whose mode has decayed to this fraction of its start no longer sets the step."""
IMPULSE_DT_COARSE_MAX_S = 0.5
IMPULSE_COARSE_STEPS_PER_RAD = 20.0
"""A doubled step keeps ``|lambda| dt <= 1/20`` for every pole still active."""
HORIZON_TIME_CONSTANTS = 25.0
HORIZON_MAX_S = 600.0
WORST_CASE_MAX_S = 150.0
WORST_CASE_HOLD_S = 2.0
"""The worst-case trace ends this long after its peak time (the servo's lag)."""


# ---------------------------------------------------------------------------- the table


def _pair_message(pair: tuple[float, float]) -> str | None:
    lo, hi = pair
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return "two finite numbers [min, max]"
    if lo > hi:
        return "[min, max] with min <= max"
    if max(abs(lo), abs(hi)) > MAX_ENVELOPE:
        return f"[min, max] within +-{MAX_ENVELOPE:g} (m/s^2 or rad/s)"
    return None


MAX_ENVELOPE = 1e4
"""The largest envelope bound, m/s^2 or rad/s (1000 g; no vehicle's motion is near it)."""


class EnvelopeSpec(BaseModel):
    """The ``[envelope]`` table: per motion channel ``[min, max]`` (SI, ``f_z`` with
    gravity), and ``traces`` whose ranges are joined to them. Checked when built: unknown
    keys, NaN/inf and min > max are refused (pydantic's ValidationError, a ValueError;
    :meth:`from_table` gives a one-line ConfigError)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    f_x: tuple[float, float] | None = None
    f_y: tuple[float, float] | None = None
    f_z: tuple[float, float] | None = None
    w_x: tuple[float, float] | None = None
    w_y: tuple[float, float] | None = None
    w_z: tuple[float, float] | None = None
    traces: tuple[str, ...] = ()

    @field_validator(*MOTION)
    @classmethod
    def _check_pair(cls, value: tuple[float, float] | None, info: Any
                    ) -> tuple[float, float] | None:
        if value is None:
            return None
        problem = _pair_message(value)
        if problem:
            raise ValueError(problem)
        return (float(value[0]), float(value[1]))

    @classmethod
    def from_table(cls, table: Mapping[str, Any], where: str = "[envelope]") -> EnvelopeSpec:
        """Read a parsed ``[envelope]`` table; the first problem as a one-line ConfigError
        naming the key."""
        if not isinstance(table, Mapping):
            raise ConfigError(f"{where} must be a table")
        try:
            return cls.model_validate(dict(table))
        except ValidationError as exc:
            err = exc.errors(include_url=False)[0]
            key = str(err["loc"][0]) if err["loc"] else ""
            if err["type"] == "extra_forbidden":
                raise ConfigError(f"{where} {key}: unknown key (known: "
                                  f"{', '.join(ENVELOPE_KEYS)})") from None
            text = str(err.get("ctx", {}).get("error", err["msg"])).removeprefix(
                "Value error, ")
            raise ConfigError(f"{where} {key}: {text} (got {table.get(key)!r})") from None

    def ranges(self, base_dir: Path | None = None) -> dict[str, tuple[float, float]]:
        """Every MOTION channel's ``(min, max)``: the pair given, joined with the range of
        each of ``traces`` (paths relative to ``base_dir``); a channel with neither is held
        at its rest value (``f_z = G``, the others 0)."""
        out: dict[str, tuple[float, float]] = {}
        for name in MOTION:
            pair = getattr(self, name)
            out[name] = pair if pair is not None else None  # type: ignore[assignment]
        for text in self.traces:
            path = Path(text)
            if base_dir is not None and not path.is_absolute():
                path = Path(base_dir) / path
            motion = TraceSpec(path).load(quiet=True).motion
            for k, name in enumerate(MOTION):
                lo, hi = float(np.min(motion[:, k])), float(np.max(motion[:, k]))
                old = out[name]
                out[name] = (lo, hi) if old is None else (min(old[0], lo), max(old[1], hi))
        return {n: out[n] if out[n] is not None else (REST_VALUES[n], REST_VALUES[n])
                for n in MOTION}


# ---------------------------------------------------------------------------- the result


@dataclass(frozen=True)
class EnvelopeCertificate:
    """The certificate of one parameter set (fractions of the half stroke, or of a pose
    limit on a platform without actuator outputs)."""

    feasible: bool
    bound_stroke_fraction: float
    margin: float
    violation: float
    binding: str
    confirmed_stroke_fraction: float | None = None

    def to_record(self) -> dict[str, float]:
        """Flat columns for a run's ``evaluations.csv``."""
        return {"envelope_bound_stroke_fraction": float(self.bound_stroke_fraction),
                "envelope_margin": float(self.margin),
                "envelope_violation": float(self.violation),
                "envelope_feasible": 1.0 if self.feasible else 0.0}


# ---------------------------------------------------------------------------- intervals


def _iv(lo: float, hi: float) -> tuple[float, float]:
    return (min(lo, hi), max(lo, hi))


def _add(*ivs: tuple[float, float]) -> tuple[float, float]:
    return (sum(i[0] for i in ivs), sum(i[1] for i in ivs))


def _mul(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
    p = (a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1])
    return (min(p), max(p))


def scaled_interval(k: float, a: tuple[float, float]) -> tuple[float, float]:
    """The interval ``a`` times ``k``."""
    return _iv(k * a[0], k * a[1])


def _angle_terms(bound_rad: float) -> dict[str, tuple[float, float]]:
    """Ranges over ``|a| <= bound``: sin a, cos a - 1, sin a - a (bound < pi/2)."""
    b = min(bound_rad, 0.5 * math.pi)
    return {"s": (-math.sin(b), math.sin(b)), "c1": (math.cos(b) - 1.0, 0.0),
            "s_a": (math.sin(b) - b, b - math.sin(b))}


def rotation_remainders(attitude_bound_rad: tuple[float, float, float],
                        force: Mapping[str, tuple[float, float]],
                        rate: Mapping[str, tuple[float, float]]
                        ) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """Ranges of what the linear model leaves out of TX and RX (ClassicalWashout.mo).

    ``attitude_bound_rad``: |roll|, |pitch|, |yaw| bounds of the commanded attitude;
    ``force``: the TA-scaled specific force ranges ``x y z`` (z absolute, about G);
    ``rate``: the RA-scaled rate ranges ``x y z``. Returns the ranges of
    ``R fs - G e_z - (fs_x + G roll, fs_y - G pitch, fs_z - G)`` (x, y, z) and of the Euler
    rates minus the scaled rates (pitch rate from w_x, roll rate from w_y, yaw rate from
    w_z), each written so that the terms that cancel at rest cancel exactly."""
    phi, th, psi = (_angle_terms(b) for b in attitude_bound_rad)
    vx, vy, vz = force["x"], force["y"], force["z"]
    vz_g = (vz[0] - G, vz[1] - G)
    a_x = _add(_mul(_add((1.0, 1.0), phi["c1"]), vx), _mul(phi["s"], vz))
    a_z = _add(_mul(scaled_interval(-1.0, phi["s"]), vx), _mul(_add((1.0, 1.0), phi["c1"]), vz))
    b_y = _add(_mul(_add((1.0, 1.0), th["c1"]), vy), _mul(scaled_interval(-1.0, th["s"]), a_z))
    az_g = _add(_mul(scaled_interval(-1.0, phi["s"]), vx), _mul(phi["c1"], vz), vz_g)
    rho_x = _add(_mul(psi["c1"], a_x), _mul(scaled_interval(-1.0, psi["s"]), b_y),
                 _mul(phi["c1"], vx), _mul(phi["s"], vz_g), scaled_interval(G, phi["s_a"]))
    rho_y = _add(_mul(psi["s"], a_x), _mul(psi["c1"], b_y), _mul(th["c1"], vy),
                 _mul(scaled_interval(-1.0, th["s"]), az_g), scaled_interval(-G, th["s_a"]))
    rho_z = _add(_mul(th["s"], vy), _mul(th["c1"], a_z),
                 _mul(scaled_interval(-1.0, phi["s"]), vx), _mul(phi["c1"], vz))
    wx, wz = rate["x"], rate["z"]
    cos_th = math.cos(min(attitude_bound_rad[1], 0.5 * math.pi))
    inv_c = (1.0, 1.0 / cos_th if cos_th > 0 else math.inf)
    rho_pitch_rate = _add(_mul(phi["c1"], wx), _mul(phi["s"], wz))
    rho_yaw_rate = _mul(_add(_mul(scaled_interval(-1.0, phi["s"]), wx),
                             _mul(_iv(phi["c1"][0], -th["c1"][0]), wz)), inv_c)
    rho_roll_rate = _mul(scaled_interval(-1.0, th["s"]), _add(wz, rho_yaw_rate))
    return [rho_x, rho_y, rho_z], [rho_pitch_rate, rho_roll_rate, rho_yaw_rate]


# ---------------------------------------------------------------------------- L1 norms


def reachable(adjacency: np.ndarray, start: np.ndarray) -> np.ndarray:
    """States reachable from ``start`` along ``adjacency[i, j]`` (j -> i)."""
    seen = start.copy()
    frontier = start.copy()
    while frontier.any():
        new = adjacency[:, frontier].any(axis=1) & ~seen
        seen |= new
        frontier = new
    return seen


def _coarsening(moving: np.ndarray, dt0: float, horizon: float) -> list[tuple[float, float]]:
    """(start time, step) of each stretch of the sampling grid: ``dt0`` from 0, doubled from
    the time every pole too fast for the doubled step (``|lambda| dt > 1/20``) has decayed
    to :data:`IMPULSE_INACTIVE` of its start (``ln(1/eps)/sigma``), up to
    :data:`IMPULSE_DT_COARSE_MAX_S` and at least 64 samples of the horizon; never before
    the fastest pole has so decayed."""
    speed, decay = np.abs(moving), -moving.real
    dt_cap = max(dt0, min(IMPULSE_DT_COARSE_MAX_S, horizon / 64.0))
    earliest = math.log(1.0 / IMPULSE_INACTIVE) / float(np.max(decay))
    out = [(0.0, dt0)]
    dt = dt0
    while 2.0 * dt <= dt_cap:
        fast = speed * 2.0 * dt * IMPULSE_COARSE_STEPS_PER_RAD > 1.0
        start = float(np.max(math.log(1.0 / IMPULSE_INACTIVE) / decay[fast])) if fast.any() \
            else 0.0
        # never before the fastest mode has died out: the start of a response (its largest
        # curvature, e.g. t exp(-t) of a double pole) keeps the first step
        start = max(start, out[-1][0], earliest)
        if start >= horizon:
            break
        # the stretch before ends on its own grid
        prev_start, prev_dt = out[-1]
        start = prev_start + prev_dt * math.ceil((start - prev_start) / prev_dt - 1e-9)
        dt *= 2.0
        if start == prev_start:
            out[-1] = (start, dt)
        else:
            out.append((start, dt))
    return out


def _states(phi: np.ndarray, x0: np.ndarray, n: int) -> np.ndarray:
    """``phi^k x0`` for ``k = 0 .. n-1``, state-major (``(states, n, inputs)``), by
    doubling: log2(n) matrix products (one BLAS call each) instead of n small ones."""
    n_x, n_u = x0.shape
    out = np.empty((n_x, n, n_u))
    out[:, 0] = x0
    flat = out.reshape(n_x, n * n_u)
    m, p = 1, phi
    while m < n:
        k = min(m, n - m)
        np.matmul(p, flat[:, :k * n_u], out=flat[:, m * n_u:(m + k) * n_u])
        m += k
        p = p @ p
    return out


def impulse_norms(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray,
                  keep_response: bool = False, uniform: bool = False) -> dict[str, Any]:
    """DC gains ``H(0)`` and L1 norms ``|D| + int |h| dt`` of every input/output pair of a
    continuous state-space model, from its impulse response sampled exactly
    (``expm(A dt)``) and integrated by the trapezoidal rule.

    States that no input reaches or no output sees are dropped first (structurally); the
    poles at 0 left (the washout's integrators behind its high-passes) are cancelled by
    zeros and not excited. The horizon is 25 time constants of the slowest other pole
    (at most 600 s); what is left at the end is added as an exponential tail at that rate.
    A pole in the right half-plane (or a response that has not decayed) gives ``inf``.

    The step starts at ``min(0.01 s, 1 / (10 |lambda|max))`` and doubles once the poles
    too fast for the doubled step have decayed to 1e-6 of their start (:func:`_coarsening`;
    ``uniform``: one step throughout, what the worst-case trace samples): the slow tail
    takes a few hundred samples instead of thousands (the demo's model: 8,335 -> ~600,
    the L1 norms within 1e-4, benchmarks/evaluation.py). ``t``: the sample times;
    ``w``: their trapezoidal weights."""
    a, b, c, d = (np.asarray(m, dtype=float) for m in (a, b, c, d))
    n_out, n_in = d.shape
    dc = d.copy()
    l1 = np.abs(d)
    if a.shape[0]:
        pattern = np.abs(a) > 0
        reach = reachable(pattern, (np.abs(b) > 0).any(axis=1))
        see = reachable(pattern.T, (np.abs(c) > 0).any(axis=0))
        keep = reach & see
        a, b, c = a[np.ix_(keep, keep)], b[keep], c[:, keep]
    if a.shape[0] == 0:
        return {"dc": dc, "l1": l1, "dt": IMPULSE_DT_MAX_S, "h": None, "stable": True,
                "sigma": 1.0, "t": None, "w": None}
    lam = np.linalg.eigvals(a)
    moving = lam[np.abs(lam) > 1e-8]
    if moving.size and np.max(moving.real) >= -1e-12:
        inf = np.full_like(dc, math.inf)
        return {"dc": inf, "l1": inf, "dt": IMPULSE_DT_MAX_S, "h": None, "stable": False,
                "sigma": 1.0, "t": None, "w": None}
    sigma = float(np.min(-moving.real)) if moving.size else 1.0
    w_max = float(np.max(np.abs(moving))) if moving.size else 1.0
    dt = min(IMPULSE_DT_MAX_S, 1.0 / (IMPULSE_STEPS_PER_RAD * w_max))
    horizon = min(HORIZON_MAX_S, HORIZON_TIME_CONSTANTS / sigma)
    n_steps = int(math.ceil(horizon / dt))
    stretches = [(0.0, dt)] if uniform or not moving.size else _coarsening(moving, dt, horizon)
    import scipy.linalg  # with the linear model: the config schema imports this module

    phi = scipy.linalg.expm(a * dt)
    x = b.copy()
    parts, times = [], []
    for j, (start, step) in enumerate(stretches):
        while step > dt * (1 + 1e-12):  # the doubled step's transition, squared
            phi = phi @ phi
            dt *= 2.0
        end = stretches[j + 1][0] if j + 1 < len(stretches) else start + step * math.ceil(
            (horizon - start) / step - 1e-9)
        n = int(round((end - start) / step)) + (j + 1 == len(stretches))
        xs = _states(phi, x, n)
        x = phi @ xs[:, -1]
        parts.append((c @ xs.reshape(xs.shape[0], -1)).reshape(n_out, n, n_in))
        times.append(start + step * np.arange(n))
    h = np.moveaxis(np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0], 1, 0)
    t = np.concatenate(times) if len(times) > 1 else times[0]
    if uniform:
        h, t = h[: n_steps + 1], t[: n_steps + 1]
    gaps = np.diff(t)
    w = np.empty(t.size)
    w[0], w[-1] = 0.5 * gaps[0], 0.5 * gaps[-1]
    w[1:-1] = 0.5 * (gaps[:-1] + gaps[1:])
    absh = np.abs(h)
    l1_h = np.tensordot(w, absh, axes=1)
    dc_h = np.tensordot(w, h, axes=1)
    tail = absh[-1] / sigma
    peak = absh.max(axis=0)
    stable = bool(np.all(absh[-1] <= 1e-3 * peak + 1e-12))
    if not stable:
        l1_h = np.where(absh[-1] <= 1e-3 * peak + 1e-12, l1_h, math.inf)
    return {"dc": dc + dc_h, "l1": l1 + l1_h + tail, "dt": float(t[1] - t[0]),
            "stable": stable, "h": h if keep_response else None, "sigma": sigma,
            "t": t, "w": w}


def l1_norm(sys: Any) -> float:
    """L1 norm (``|D| + int |h| dt``) of a stable SISO system (a numpy or python-control
    state space or transfer function), by :func:`impulse_norms` on its state-space form."""
    from mcatune.frequency.lti import (
        as_linear_model,  # lazy: the config schema imports this; +0.04 s (CasADi)
    )

    ss = as_linear_model(sys)
    return float(impulse_norms(ss.A, ss.B, ss.C, ss.D)["l1"][0, 0])


def _lowpass2_l1(zeta: float) -> float:
    """L1 norm of ``wn^2/(s^2 + 2 zeta wn s + wn^2)``: the total variation of its step
    response, ``(1 + q)/(1 - q)`` with ``q = exp(-pi zeta / sqrt(1 - zeta^2))`` (1 when
    ``zeta >= 1``: no overshoot)."""
    if zeta >= 1.0:
        return 1.0
    if zeta <= 0.0:
        return math.inf
    q = math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))
    return (1.0 + q) / (1.0 - q)


def _lowpass2_rate(zeta: float) -> float:
    """L1 norm of ``s wn^2/(s^2 + 2 zeta wn s + wn^2)`` over ``wn``: the total variation of
    the low-pass's impulse response h (``h(0) = 0``), twice the sum of its extrema
    ``wn exp(-zeta (acos(zeta) + k pi)/sqrt(1 - zeta^2))`` when ``zeta < 1``, twice its one
    peak otherwise. Bounds ``|dy/dt|`` by this times ``wn`` times the input's half range (the
    input's midpoint drops out: ``int h' = 0``)."""
    if zeta <= 0.0:
        return math.inf
    if zeta < 1.0:
        root = math.sqrt(1.0 - zeta * zeta)
        q = math.exp(-math.pi * zeta / root)
        return 2.0 * math.exp(-zeta * math.acos(zeta) / root) / (1.0 - q)
    if zeta == 1.0:
        return 2.0 / math.e
    r = math.sqrt(zeta * zeta - 1.0)
    a1, a2 = zeta - r, zeta + r  # poles over wn; h/wn = (exp(-a1 t) - exp(-a2 t))/(2 r)
    t = math.log(a2 / a1) / (a2 - a1)
    return (math.exp(-a1 * t) - math.exp(-a2 * t)) / r


@dataclass(frozen=True)
class TiltPath:
    """What the envelope lets one tilt path (LPF, TC, RL) do, for any input inside it.

    ``u_max``: bound of |LPF output / g|; ``reach``: of the TC output before its clamp;
    ``slope``: of the TC output's rate; ``linear``: the TC clamp and the rate limiter are
    provably never active (``reach < limit``, ``slope <= rate_limit``), so the path is the
    LPF, the asin and the tracker's lag ``1/(T s + 1)`` exactly; then the tilt is the linear
    ``-/+ scale LPF/g`` plus a signal of at most ``deviation`` (asin's sector and the lag).
    Otherwise the tilt is a signal with ``|tilt| <= angle`` and ``|d tilt/dt| <= rate``,
    starting at 0."""

    linear: bool
    angle: float
    rate: float
    u_max: float
    reach: float
    slope: float

    def deviation(self, track_t: float, scale: float) -> float:
        """Bound of ``tilt - tc_lin`` on the linear path: ``scale (asin(u) - u)`` (asin lies
        between u and ``u asin(u_max)/u_max``) plus the lag ``T s/(T s + 1)`` of the TC
        output, at most ``T slope``."""
        return abs(scale) * (math.asin(self.u_max) - self.u_max) + track_t * self.slope


def tilt_path(values: Mapping[str, float], axis: str, mid: float, rad: float) -> TiltPath:
    """The tilt path of ``axis`` (``x``: f_x -> roll, ``y``: f_y -> pitch) for a force
    deviation in ``mid +- rad`` (unscaled, m/s^2) and the washout's parameter ``values``.

    The LPF is driven by the TA-scaled force only (no feedback), so over the envelope
    ``|lpf| <= k (|m| + r ||h||_1)`` and ``|d lpf/dt| <= k r wn TV(h)`` (closed forms); the
    TC output ``scale asin(lpf/g)`` is then at most ``scale asin(u_max)`` and changes at most
    ``scale |d lpf/dt| / g / sqrt(1 - u_max^2)`` per second. The tracker (``der(x) =
    clamp((u - x)/T, +-rate_limit)``) has ``|x| <= limit`` and ``|der x| <= min(rate_limit,
    max |du/dt|)`` from rest, active or not; it is linear when ``max |du/dt| <= rate_limit``
    (``1/(T s + 1)`` keeps ``|der x| <= max |du/dt|``: the linear solution never meets the
    clamp, so it is the solution)."""
    s_ta = abs(values[f"ta_scale_{axis}"])
    f_mid, f_rad = s_ta * abs(mid), s_ta * rad
    gain = abs(values[f"lpf_gain_{axis}"])
    zeta = float(values[f"lpf_zeta_{axis}"])
    wn = abs(values[f"lpf_wn_{axis}"])
    scale = abs(values[f"tc_tilt_scale_{axis}"])
    limit = max(float(values[f"tc_tilt_limit_{axis}"]), 0.0)
    rate_limit = max(float(values[f"rl_rate_limit_{axis}"]), 0.0)
    moving = gain * f_rad
    u_max = (gain * f_mid + (moving * _lowpass2_l1(zeta) if moving else 0.0)) / G
    du_max = moving * wn * _lowpass2_rate(zeta) / G if moving and wn else 0.0
    if u_max < 1.0:
        reach = scale * math.asin(u_max)
        slope = scale * du_max / math.sqrt(1.0 - u_max * u_max) if scale and du_max else 0.0
    else:
        reach, slope = scale * 0.5 * math.pi, (math.inf if scale and du_max else 0.0)
    linear = bool(u_max < 1.0 and 0.0 < limit and reach < limit and 0.0 < rate_limit
                  and slope <= rate_limit)
    return TiltPath(linear, min(limit, reach), min(rate_limit, slope), u_max, reach, slope)


def free_tilt_spread(h: np.ndarray | None, d: np.ndarray, l1: np.ndarray,
                     t: np.ndarray | float, sigma: float, angle: float, rate: float
                     ) -> np.ndarray:
    """Bound of ``|y(t)|`` for every row of ``y = G x`` over the signals x with ``x(0) = 0``,
    ``|x| <= angle`` and ``|dx/dt| <= rate``: ``h`` ``(n_t, rows)`` the sampled impulse
    response of G without its feedthrough ``d``, at the times ``t`` (or spaced ``t``
    seconds) and decaying at ``sigma``; ``l1`` its L1 norms (with ``|d|``).

    With S the step response of G (``S(0-) = 0``) and any W of bounded variation
    (``W(0-) = 0``, ``W -> 0``), integration by parts gives ``y(t) = int x d(S - W) -
    int W x' dtau``, so ``|y| <= angle TV(S - W) + rate ||W||_1``. ``W = 0`` is the angle
    bound ``angle ||g||_1``; ``W = S - S(inf)`` (for ``tau >= 0``) the rate bound ``angle
    |G(0)| + rate ||S - G(0)||_1``; the smaller is taken per row. (Clipped ``W`` in between
    never won on the demo envelope and cost 2 ms a level, so they are not tried.)"""
    rows = d.shape[0]
    if angle <= 0.0 or rate <= 0.0:  # the tilt stays at its start, 0
        return np.zeros(rows)
    by_angle = angle * l1
    if h is None:
        return np.minimum(by_angle, angle * np.abs(d))
    times = np.arange(h.shape[0]) * t if np.ndim(t) == 0 else np.asarray(t, dtype=float)
    gaps = np.diff(times)
    step = np.empty_like(h)  # the step response by the trapezoidal rule
    step[0] = d
    np.cumsum(0.5 * (h[1:] + h[:-1]) * gaps[:, None], axis=0, out=step[1:])
    step[1:] += d
    final = step[-1] + h[-1] / sigma  # with the exponential tail's area
    dev = np.abs(step - final)
    w = np.empty(times.size)
    w[0], w[-1] = 0.5 * gaps[0], 0.5 * gaps[-1]
    w[1:-1] = 0.5 * (gaps[:-1] + gaps[1:])
    wl1 = w @ dev + np.abs(h[-1]) / sigma**2
    by_rate = angle * np.abs(final) + rate * wl1
    return np.minimum(by_angle, by_rate)


# ---------------------------------------------------------------------------- platform
