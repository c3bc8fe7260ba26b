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
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError, field_validator

from mcatune.conventions import MOTION, POSE, G
from mcatune.errors import ConfigError
from mcatune.evaluation.indicators import REST_VALUES as REST_OF

if TYPE_CHECKING:
    from mcatune.evaluation.evaluate import EvaluationSetup
    from mcatune.frequency.linear import Equations
    from mcatune.signals.traces import Trace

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
"""The impulse response is sampled at ``min(0.01 s, 1 / (10 |lambda|max))``."""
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
    return None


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
            from mcatune.evaluation.evaluate import TraceSpec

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


def _scale(k: float, a: tuple[float, float]) -> tuple[float, float]:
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
    a_z = _add(_mul(_scale(-1.0, phi["s"]), vx), _mul(_add((1.0, 1.0), phi["c1"]), vz))
    b_y = _add(_mul(_add((1.0, 1.0), th["c1"]), vy), _mul(_scale(-1.0, th["s"]), a_z))
    az_g = _add(_mul(_scale(-1.0, phi["s"]), vx), _mul(phi["c1"], vz), vz_g)
    rho_x = _add(_mul(psi["c1"], a_x), _mul(_scale(-1.0, psi["s"]), b_y),
                 _mul(phi["c1"], vx), _mul(phi["s"], vz_g), _scale(G, phi["s_a"]))
    rho_y = _add(_mul(psi["s"], a_x), _mul(psi["c1"], b_y), _mul(th["c1"], vy),
                 _mul(_scale(-1.0, th["s"]), az_g), _scale(-G, th["s_a"]))
    rho_z = _add(_mul(th["s"], vy), _mul(th["c1"], a_z),
                 _mul(_scale(-1.0, phi["s"]), vx), _mul(phi["c1"], vz))
    wx, wz = rate["x"], rate["z"]
    cos_th = math.cos(min(attitude_bound_rad[1], 0.5 * math.pi))
    inv_c = (1.0, 1.0 / cos_th if cos_th > 0 else math.inf)
    rho_pitch_rate = _add(_mul(phi["c1"], wx), _mul(phi["s"], wz))
    rho_yaw_rate = _mul(_add(_mul(_scale(-1.0, phi["s"]), wx),
                             _mul(_iv(phi["c1"][0], -th["c1"][0]), wz)), inv_c)
    rho_roll_rate = _mul(_scale(-1.0, th["s"]), _add(wz, rho_yaw_rate))
    return [rho_x, rho_y, rho_z], [rho_pitch_rate, rho_roll_rate, rho_yaw_rate]


# ---------------------------------------------------------------------------- L1 norms


def _reach(adjacency: np.ndarray, start: np.ndarray) -> np.ndarray:
    """States reachable from ``start`` along ``adjacency[i, j]`` (j -> i)."""
    seen = start.copy()
    frontier = start.copy()
    while frontier.any():
        new = adjacency[:, frontier].any(axis=1) & ~seen
        seen |= new
        frontier = new
    return seen


def impulse_norms(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray,
                  keep_response: bool = False) -> dict[str, Any]:
    """DC gains ``H(0)`` and L1 norms ``|D| + int |h| dt`` of every input/output pair of a
    continuous state-space model, from its impulse response sampled exactly
    (``expm(A dt)``) and integrated by the trapezoidal rule.

    States that no input reaches or no output sees are dropped first (structurally); the
    poles at 0 left (the washout's integrators behind its high-passes) are cancelled by
    zeros and not excited. The horizon is 25 time constants of the slowest other pole
    (at most 600 s); what is left at the end is added as an exponential tail at that rate.
    A pole in the right half-plane (or a response that has not decayed) gives ``inf``."""
    a, b, c, d = (np.asarray(m, dtype=float) for m in (a, b, c, d))
    n_out, n_in = d.shape
    dc = d.copy()
    l1 = np.abs(d)
    if a.shape[0]:
        pattern = np.abs(a) > 0
        reach = _reach(pattern, (np.abs(b) > 0).any(axis=1))
        see = _reach(pattern.T, (np.abs(c) > 0).any(axis=0))
        keep = reach & see
        a, b, c = a[np.ix_(keep, keep)], b[keep], c[:, keep]
    if a.shape[0] == 0:
        return {"dc": dc, "l1": l1, "dt": IMPULSE_DT_MAX_S, "h": None, "stable": True,
                "sigma": 1.0}
    lam = np.linalg.eigvals(a)
    moving = lam[np.abs(lam) > 1e-8]
    if moving.size and np.max(moving.real) >= -1e-12:
        inf = np.full_like(dc, math.inf)
        return {"dc": inf, "l1": inf, "dt": IMPULSE_DT_MAX_S, "h": None, "stable": False,
                "sigma": 1.0}
    sigma = float(np.min(-moving.real)) if moving.size else 1.0
    w_max = float(np.max(np.abs(moving))) if moving.size else 1.0
    dt = min(IMPULSE_DT_MAX_S, 1.0 / (IMPULSE_STEPS_PER_RAD * w_max))
    horizon = min(HORIZON_MAX_S, HORIZON_TIME_CONSTANTS / sigma)
    n_steps = int(math.ceil(horizon / dt))
    block = 128
    n_blocks = int(math.ceil((n_steps + 1) / block))
    import scipy.linalg  # with the linear model: the config schema imports this module

    phi = scipy.linalg.expm(a * dt)
    # M_k = C Phi^k for k < block; the state at block starts X_s = Phi^(block s) B
    powers = np.empty((block, *c.shape))
    p = c.copy()
    for k in range(block):
        powers[k] = p
        p = p @ phi
    phi_block = np.linalg.matrix_power(phi, block)
    x = b.copy()
    h = np.empty((n_blocks * block, n_out, n_in))
    for s in range(n_blocks):
        h[s * block:(s + 1) * block] = powers @ x
        x = phi_block @ x
    h = h[: n_steps + 1]
    absh = np.abs(h)
    l1_h = dt * (absh.sum(axis=0) - 0.5 * (absh[0] + absh[-1]))
    dc_h = dt * (h.sum(axis=0) - 0.5 * (h[0] + h[-1]))
    tail = absh[-1] / sigma
    peak = absh.max(axis=0)
    stable = bool(np.all(absh[-1] <= 1e-3 * peak + 1e-12))
    if not stable:
        l1_h = np.where(absh[-1] <= 1e-3 * peak + 1e-12, l1_h, math.inf)
    out = {"dc": dc + dc_h, "l1": l1 + l1_h + tail, "dt": dt, "stable": stable,
           "h": h if keep_response else None, "sigma": sigma}
    return out


def l1_norm(sys: Any) -> float:
    """L1 norm (``|D| + int |h| dt``) of a stable SISO python-control system, by
    :func:`impulse_norms` on its state-space form."""
    import control

    ss = control.ss(sys)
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


def free_tilt_spread(h: np.ndarray | None, d: np.ndarray, l1: np.ndarray, dt: float,
                     sigma: float, angle: float, rate: float) -> np.ndarray:
    """Bound of ``|y(t)|`` for every row of ``y = G x`` over the signals x with ``x(0) = 0``,
    ``|x| <= angle`` and ``|dx/dt| <= rate``: ``h`` ``(n_t, rows)`` the sampled impulse
    response of G without its feedthrough ``d``, spaced ``dt`` and decaying at ``sigma``;
    ``l1`` its L1 norms (with ``|d|``).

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
    step = np.cumsum(h, axis=0)
    step -= 0.5 * (h + h[0])
    step *= dt
    step += d  # the step response by the trapezoidal rule
    final = step[-1] + h[-1] / sigma  # with the exponential tail's area
    dev = np.abs(step - final)
    wl1 = dt * (dev.sum(axis=0) - 0.5 * (dev[0] + dev[-1])) + np.abs(h[-1]) / sigma**2
    by_rate = angle * np.abs(final) + rate * wl1
    return np.minimum(by_angle, by_rate)


# ---------------------------------------------------------------------------- platform


@dataclass(frozen=True)
class PlatformKinematics:
    """The platform near neutral, measured from its FMU: outputs ``o = o0 + J q + q'H q/2``
    (``o``: actuator lengths, or the pose itself on a platform without actuator outputs)."""

    kind: str  # "actuator" or "pose"
    names: tuple[str, ...]
    neutral: np.ndarray  # (N,)
    jacobian: np.ndarray  # (N, 6) per POSE DoF
    hessian: np.ndarray  # (N, 6, 6)
    servo_factor: float  # total variation / final value of the step response (>= 1)
    lower: np.ndarray  # (N,) limits (stroke ends, or pose limits)
    upper: np.ndarray  # (N,)


def _probe_poses(step: float) -> tuple[np.ndarray, list[tuple[str, int, int]]]:
    poses = [np.zeros(6)]
    tags: list[tuple[str, int, int]] = [("0", -1, -1)]
    for k in range(6):
        for sign, tag in ((1.0, "+"), (-1.0, "-")):
            q = np.zeros(6)
            q[k] = sign * step
            poses.append(q)
            tags.append((tag, k, -1))
    for k in range(6):
        for m in range(k + 1, 6):
            q = np.zeros(6)
            q[k] = q[m] = step
            poses.append(q)
            tags.append(("++", k, m))
    return np.array(poses), tags


def measure_platform(evaluator: Any, setup: EvaluationSetup) -> PlatformKinematics:
    """Drive the platform FMU alone with small constant poses (each held until settled) and
    read its actuator lengths (or its pose): J by central differences, H by second
    differences, the servo's overshoot from the first steps."""
    from mcatune.evaluation.evaluate import check_platform_parameters

    binding = evaluator.binding
    limits = evaluator.workspace_limits
    params = check_platform_parameters(evaluator.platform.variables,
                                       dict(setup.platform_parameters),
                                       setup.platform_fmu.name)
    if setup.platform_solver_step_s and "solver_step_s" in evaluator.platform.variables:
        params["solver_step_s"] = setup.platform_solver_step_s
    poses, tags = _probe_poses(PROBE_STEP)
    per = int(round(PROBE_HOLD_S / PROBE_DT_S))
    commands = np.repeat(poses, per, axis=0)
    commands = np.vstack([commands, commands[-1:]])
    time_s = np.arange(len(commands)) * PROBE_DT_S
    signals = binding.drive(evaluator.platform, time_s, commands, params)
    lengths = np.asarray(signals.length_m, dtype=float)
    if limits.actuator_range_m is not None and lengths.size and np.all(np.isfinite(lengths)):
        kind, record = "actuator", lengths
        n = lengths.shape[1]
        names = tuple(f"leg {i + 1}" for i in range(n))
        lo, hi = limits.actuator_range_m
        lower, upper = np.full(n, lo), np.full(n, hi)
    elif limits.pose_limits:
        kind = "pose"
        dofs = [d for d, _ in limits.pose_limits]
        idx = [POSE.index(d) for d in dofs]
        record = np.asarray(signals.pose, dtype=float)[:, idx]
        names = tuple(dofs)
        lower = np.array([lim[0] for _, lim in limits.pose_limits])
        upper = np.array([lim[1] for _, lim in limits.pose_limits])
    else:
        raise ConfigError(f"{setup.platform_fmu.name}: the envelope certificate needs "
                          f"actuator lengths with a stroke range, or pose limits; the "
                          f"platform reports neither")
    ends = np.arange(1, len(poses) + 1) * per  # the sample at the end of each hold
    values = record[ends]
    settle = np.abs(record[ends] - record[ends - per // 10])
    if np.max(settle) > SETTLE_TOL_M:
        raise ConfigError(f"{setup.platform_fmu.name}: the platform does not settle within "
                          f"{PROBE_HOLD_S:g} s on a {PROBE_STEP:g} step (moved "
                          f"{np.max(settle):.3g} in its last 0.1 s)")
    o0 = values[0]
    jac = np.zeros((record.shape[1], 6))
    hess = np.zeros((record.shape[1], 6, 6))
    plus, minus, pair = {}, {}, {}
    for v, (tag, k, m) in zip(values, tags, strict=True):
        if tag == "+":
            plus[k] = v
        elif tag == "-":
            minus[k] = v
        elif tag == "++":
            pair[(k, m)] = v
    h = PROBE_STEP
    for k in range(6):
        jac[:, k] = (plus[k] - minus[k]) / (2 * h)
        hess[:, k, k] = (plus[k] - 2 * o0 + minus[k]) / h**2
    for (k, m), v in pair.items():
        hess[:, k, m] = hess[:, m, k] = (v - plus[k] - plus[m] + o0) / h**2
    # servo overshoot: total variation over final change of each first-step response
    factor = 1.0
    for j in range(1, 13):
        seg = record[j * per: (j + 1) * per + 1]
        change = np.abs(seg[-1] - seg[0])
        tv = np.abs(np.diff(seg, axis=0)).sum(axis=0)
        big = change > 0.1 * max(float(np.max(change)), 1e-15)
        if big.any():
            factor = max(factor, float(np.max(tv[big] / change[big])))
    return PlatformKinematics(kind, names, o0, jac, hess, factor, lower, upper)


# ---------------------------------------------------------------------------- certifier


@dataclass
class _Model:
    """The cut linear model of one parameter set and its per-pair norms."""

    dc: np.ndarray  # (6 + N, 14) pose rows then platform rows; columns u, tilt, inj
    l1: np.ndarray
    h: np.ndarray | None
    dt: float
    tilt_rad: tuple[float, float]  # linear axes: bound of tilt - tc_lin; free axes: 0
    tilt_spread: np.ndarray  # (6 + N,) the free axes' tilt, bounded per row
    scales: dict[str, float]
    paths: tuple[TiltPath, TiltPath]


class EnvelopeCertifier:
    """Certificates for one run setup and envelope: the washout's equations loaded and the
    platform's kinematics measured once (``__init__``), then :meth:`bound` per candidate
    (the linear model only) and :meth:`confirm` (plus a simulation of the worst case)."""

    def __init__(self, setup: EvaluationSetup, spec: EnvelopeSpec,
                 base_dir: Path | None = None) -> None:
        from mcatune.evaluation.evaluate import Evaluator
        from mcatune.signals.traces import trace_from_arrays

        self.setup = setup
        self.spec = spec
        # Imported here: mcatune.frequency.linear brings python-control and CasADi (2.7 s of
        # a cold import, measured with -X importtime), and the run config's schema imports
        # this module for EnvelopeSpec.
        from mcatune.frequency.linear import load_equations

        self.equations: Equations = load_equations(setup.washout_fmu)
        name = self.equations.model_name
        if name.rsplit(".", 1)[-1] != SUPPORTED_WASHOUT:
            raise ConfigError(f"[envelope]: the envelope certificate supports the classical "
                              f"washout only (MCATune.{SUPPORTED_WASHOUT}), not {name}")
        ranges = spec.ranges(base_dir)
        # a trace starts at rest, so the rest value is always among the inputs
        self.ranges: dict[str, tuple[float, float]] = {
            n: (min(lo, REST_VALUES[n]), max(hi, REST_VALUES[n]))
            for n, (lo, hi) in ranges.items()}
        dev = np.array([[lo - REST_VALUES[n], hi - REST_VALUES[n]]
                        for n, (lo, hi) in self.ranges.items()])
        self._mid = 0.5 * (dev[:, 0] + dev[:, 1])
        self._rad = 0.5 * (dev[:, 1] - dev[:, 0])
        self.max_stroke_fraction = float(setup.workspace.max_stroke_fraction)
        self._starts = dict(self.equations.parameters)
        # The TA/RA scales enter B only (column by column): the model is linearised with
        # them at 1, which gives the inputs of the THPF/RHPF chains (where the rotation
        # remainders are injected); the scales are applied afterwards. Checked here once.
        from mcatune.frequency.linear import linearise

        plain = self._cut(linearise(self.equations, self._tilt_free({})))
        unit = self._cut(linearise(self.equations, self._tilt_free(self._unit_scales({}))))
        scales = np.array([self._starts[k] for k in SCALE_PARAMETERS])
        if not (np.allclose(plain["b_u"], unit["b_u"] * scales, rtol=0, atol=1e-12)
                and np.allclose(plain["a"], unit["a"], rtol=0, atol=1e-12)):
            raise ConfigError(f"{setup.washout_fmu.name}: its scale factors do not enter as "
                              f"input gains; the envelope certificate supports the "
                              f"classical washout only")
        rest = np.tile([REST_VALUES[n] for n in MOTION], (3, 1))
        trace = trace_from_arrays(np.arange(3) * 0.01, rest, "rest")
        with Evaluator(setup, trace=trace, quiet=True) as ev:
            self.platform = measure_platform(ev, setup)

    # -- the linear model ---------------------------------------------------------------
    def _tilt_free(self, parameters: Mapping[str, float],
                   linear: tuple[bool, bool] = (False, False)) -> dict[str, float]:
        """Parameters for the linearisation: the tilt path's at their starts, except on the
        ``linear`` axes (whose tilt stays in the model)."""
        kept = tuple(f"_{ax}" for ax, lin in zip(TILT_AXES, linear, strict=True) if lin)
        return {k: float(v) for k, v in parameters.items()
                if k != "solver_step_s" and not (k.startswith(TILT_PATH_PREFIXES)
                                                 and not (kept and k.endswith(kept)))}

    @staticmethod
    def _unit_scales(parameters: Mapping[str, float]) -> dict[str, float]:
        return {**parameters, **{k: 1.0 for k in SCALE_PARAMETERS}}

    def _cut(self, sys: Any, linear: tuple[bool, bool] = (False, False)
             ) -> dict[str, np.ndarray]:
        """The tilt states (what ``tilt_roll``/``tilt_pitch`` read) turned into inputs.

        On a ``linear`` axis the tilt state is replaced by the TC's linear output
        ``tc_lin`` (a row of the LPF states: ``-A[x, :]/A[x, x]``), so the tilt's input
        column then takes the deviation ``tilt - tc_lin`` only; the LPF states (those the
        tilt state depends on) are kept out of the injection columns ``b_inj`` (the rotation
        remainders enter TX's output, not the LPF). ``track_t``: the tracker's ``T``."""
        a, b = np.asarray(sys.A, dtype=float), np.asarray(sys.B, dtype=float)
        c, d = np.asarray(sys.C, dtype=float), np.asarray(sys.D, dtype=float)
        outputs = list(sys.output_labels)
        tilt_states = []
        for out in TILT_OUTPUTS:
            row = c[outputs.index(out)]
            k = int(np.argmax(np.abs(row)))
            if not (abs(row[k] - 1.0) < 1e-12 and np.sum(np.abs(row)) - 1.0 < 1e-12
                    and np.all(d[outputs.index(out)] == 0)):
                raise ConfigError(f"{self.setup.washout_fmu.name}: {out} is not a state of "
                                  f"the washout; the certificate cannot cut the tilt path")
            tilt_states.append(k)
        keep = np.ones(a.shape[0], dtype=bool)
        keep[tilt_states] = False
        pose = [outputs.index(p) for p in POSE]
        a_k, b_t = a[np.ix_(keep, keep)].copy(), a[keep][:, tilt_states]
        c_k, d_t = c[pose][:, keep].copy(), c[pose][:, tilt_states]
        b_inj = b[keep].copy()
        track_t = [math.nan, math.nan]
        pattern = np.abs(a) > 0
        for j, (k, lin) in enumerate(zip(tilt_states, linear, strict=True)):
            if not lin:
                continue
            start = np.zeros(a.shape[0], dtype=bool)
            start[k] = True
            upstream = _reach(pattern.T, start)
            upstream[k] = False
            downstream = _reach(pattern, start)
            if not (a[k, k] < 0 and np.all(b[k] == 0) and not (upstream & downstream).any()
                    and not upstream[tilt_states].any()):
                raise ConfigError(f"{self.setup.washout_fmu.name}: its tilt path is not a "
                                  f"feed-forward filter ending in a first-order tracker")
            track_t[j] = -1.0 / a[k, k]
            tc_row = -a[k, keep] / a[k, k]
            a_k += np.outer(b_t[:, j], tc_row)
            c_k += np.outer(d_t[:, j], tc_row)
            b_inj[upstream[keep]] = 0.0
        return {"a": a_k, "b_u": b[keep], "b_t": b_t, "c": c_k, "d_u": d[pose],
                "d_t": d_t, "b_inj": b_inj, "track_t": np.array(track_t)}

    def _model(self, parameters: Mapping[str, float], keep_response: bool = False) -> _Model:
        given = {**dict(self.setup.fixed_parameters),
                 **{k: float(v) for k, v in parameters.items()}}
        given.pop("solver_step_s", None)
        values = {**self._starts, **given}
        from mcatune.frequency.linear import linearise

        paths = [tilt_path(values, axis, self._mid[k], self._rad[k])
                 for axis, k in zip(TILT_AXES, (0, 1), strict=True)]
        linear = (paths[0].linear, paths[1].linear)
        cut = self._cut(linearise(self.equations, self._unit_scales(
            self._tilt_free(given, linear))), linear)
        kin = self.platform
        scales = np.array([values[k] for k in SCALE_PARAMETERS])
        b_all = np.hstack([cut["b_u"] * scales, cut["b_t"], cut["b_inj"]])
        d_pose = np.hstack([cut["d_u"] * scales, cut["d_t"], cut["d_u"]])
        c_all = np.vstack([cut["c"], kin.jacobian @ cut["c"]])
        d_all = np.vstack([d_pose, kin.jacobian @ d_pose])
        free = not all(linear)
        norms = impulse_norms(cut["a"], b_all, c_all, d_all, keep_response or free)
        n_in = len(MOTION)
        tilt_rad = []
        spread = np.zeros(d_all.shape[0])
        for j, (axis, path) in enumerate(zip(TILT_AXES, paths, strict=True)):
            if path.linear:
                tilt_rad.append(path.deviation(float(cut["track_t"][j]),
                                               values[f"tc_tilt_scale_{axis}"]))
                continue
            tilt_rad.append(0.0)
            if not norms["stable"]:
                spread = spread + math.inf
                continue
            h = None if norms["h"] is None else norms["h"][:, :, n_in + j]
            spread = spread + free_tilt_spread(h, d_all[:, n_in + j], norms["l1"][:, n_in + j],
                                               norms["dt"], norms["sigma"], path.angle,
                                               path.rate)
        scales = {k: values[k] for k in SCALE_PARAMETERS}
        return _Model(norms["dc"], norms["l1"], norms["h"] if keep_response else None,
                      norms["dt"], (tilt_rad[0], tilt_rad[1]), spread, scales, tuple(paths))

    def _bounds(self, model: _Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lower and upper bounds of every row (pose, then platform outputs, as deviations
        from neutral) and the input ranges (mid, radius) per column."""
        s = model.scales
        force = {ax: _scale(s[f"ta_scale_{ax}"], (self.ranges[f"f_{ax}"][0] - REST_VALUES[
            f"f_{ax}"], self.ranges[f"f_{ax}"][1] - REST_VALUES[f"f_{ax}"])) for ax in "xyz"}
        force["z"] = (G + force["z"][0], G + force["z"][1])
        rate = {ax: _scale(s[f"ra_scale_{ax}"], self.ranges[f"w_{ax}"]) for ax in "xyz"}
        n_in = len(MOTION)
        mid = np.zeros(model.dc.shape[1])
        rad = np.zeros(model.dc.shape[1])
        mid[:n_in], rad[:n_in] = self._mid, self._rad
        rad[n_in:n_in + 2] = model.tilt_rad
        inj = slice(n_in + 2, n_in + 8)
        att_idx = [POSE.index(p) for p in ("roll", "pitch", "yaw")]
        lo = hi = np.zeros(model.dc.shape[0])
        for _ in range(50):
            with np.errstate(invalid="ignore"):
                centre = model.dc @ mid
                spread = model.l1 @ rad + model.tilt_spread
            lo, hi = centre - spread, centre + spread
            att = tuple(float(max(abs(lo[i]), abs(hi[i]))) for i in att_idx)
            if not all(math.isfinite(v) for v in att) or att[1] >= 0.5 * math.pi:
                inf = np.full(model.dc.shape[0], math.inf)
                return -inf, inf, rad
            trans, rot = rotation_remainders(att, force, rate)
            ivs = trans + rot  # columns: f_x f_y f_z w_x w_y w_z injections
            new_mid = np.array([0.5 * (a + b) for a, b in ivs])
            new_rad = np.array([0.5 * (b - a) for a, b in ivs])
            done = np.allclose(new_mid, mid[inj], rtol=1e-12, atol=1e-15) and \
                np.allclose(new_rad, rad[inj], rtol=1e-12, atol=1e-15)
            mid[inj], rad[inj] = new_mid, new_rad
            if done:
                break
        return lo, hi, np.vstack([mid, rad])

    def _fractions(self, parameters: Mapping[str, float], keep_response: bool = False
                   ) -> tuple[np.ndarray, np.ndarray, _Model, np.ndarray, np.ndarray]:
        model = self._model(parameters, keep_response)
        lo, hi, _ = self._bounds(model)
        kin = self.platform
        lo_p, hi_p = lo[6:].copy(), hi[6:].copy()
        if kin.kind == "actuator":
            # second-order remainder of the kinematics, q'Hq/2 over the pose bounds
            q = np.maximum(np.abs(lo[:6]), np.abs(hi[:6]))
            outer = np.outer(q, q)
            h = kin.hessian
            diag = np.eye(6, dtype=bool)
            with np.errstate(invalid="ignore"):
                r_hi = 0.5 * np.sum(np.where(diag, np.maximum(h, 0.0), np.abs(h)) * outer,
                                    axis=(1, 2))
                r_lo = 0.5 * np.sum(np.where(diag, np.minimum(h, 0.0), -np.abs(h)) * outer,
                                    axis=(1, 2))
            lo_p, hi_p = lo_p + r_lo, hi_p + r_hi
        centre, spread = 0.5 * (lo_p + hi_p), 0.5 * (hi_p - lo_p) * kin.servo_factor
        lo_p, hi_p = centre - spread, centre + spread
        if kin.kind == "actuator":
            mid = 0.5 * (kin.lower + kin.upper)
            half = 0.5 * (kin.upper - kin.lower)
            up = (kin.neutral + hi_p - mid) / half
            down = (mid - kin.neutral - lo_p) / half
        else:
            up = (kin.neutral + hi_p) / kin.upper
            down = (kin.neutral + lo_p) / kin.lower
        return up, down, model, lo, hi

    def bound(self, parameters: Mapping[str, float]) -> EnvelopeCertificate:
        """The certificate from the linear model only (cheap: one linearisation and the
        impulse responses of the cut model)."""
        up, down, _, _, _ = self._fractions(parameters)
        return self._certificate(up, down)

    def _certificate(self, up: np.ndarray, down: np.ndarray,
                     confirmed: float | None = None) -> EnvelopeCertificate:
        both = np.vstack([up, down])
        both = np.where(np.isnan(both), math.inf, both)
        sign, i = np.unravel_index(int(np.argmax(both)), both.shape)
        worst = float(both[sign, i])
        msf = self.max_stroke_fraction
        name = self.platform.names[i]
        if self.platform.kind == "actuator":
            binding = f"{name} ({'extension' if sign == 0 else 'retraction'})"
        else:
            binding = f"{name} ({'positive' if sign == 0 else 'negative'})"
        return EnvelopeCertificate(
            feasible=bool(worst < msf), bound_stroke_fraction=worst,
            margin=1.0 - worst / msf, violation=max(0.0, worst - msf), binding=binding,
            confirmed_stroke_fraction=confirmed)

    # -- the worst case -------------------------------------------------------------------
    def _worst(self, parameters: Mapping[str, float]) -> tuple[Trace, int, int, np.ndarray,
                                                               np.ndarray]:
        from mcatune.signals.traces import trace_from_arrays

        up, down, model, _, _ = self._fractions(parameters, keep_response=True)
        both = np.vstack([up, down])
        both = np.where(np.isnan(both), math.inf, both)
        sign_idx, i = np.unravel_index(int(np.argmax(both)), both.shape)
        if not np.isfinite(both).all() or model.h is None:
            raise ConfigError("the worst case needs a stable washout model with a finite "
                              "bound")
        sign = 1.0 if sign_idx == 0 else -1.0
        h = model.h[:, 6 + i, : len(MOTION)]  # (n_t, 6) the platform output's responses
        dt = model.dt
        t_peak = min(WORST_CASE_MAX_S, dt * (h.shape[0] - 1))
        trace_dt = 0.01
        n_peak = int(round(t_peak / trace_dt))
        n_total = n_peak + int(round(WORST_CASE_HOLD_S / trace_dt))
        t = np.arange(n_total + 1) * trace_dt
        lag = np.clip(t_peak - t, 0.0, None)  # T - t; after T the last value is held
        motion = np.tile([REST_VALUES[n] for n in MOTION], (len(t), 1))
        grid = np.arange(h.shape[0]) * dt
        for j, name in enumerate(MOTION):
            if self._rad[j] == 0 and self._mid[j] == 0:
                continue
            hj = np.interp(lag, grid, h[:, j])
            motion[1:, j] = REST_VALUES[name] + self._mid[j] + \
                sign * self._rad[j] * np.sign(hj[1:])
        return trace_from_arrays(t, motion, "envelope worst case"), int(i), int(sign_idx), \
            up, down

    def worst_case_trace(self, parameters: Mapping[str, float]) -> Trace:
        """The bang-bang input that drives the binding actuator (and sign) of the linear
        bound to its peak at the end of the trace less 2 s: every channel at an end of its
        envelope (or its midpoint where its response is 0), starting from rest."""
        return self._worst(parameters)[0]

    def confirm(self, parameters: Mapping[str, float]) -> EnvelopeCertificate:
        """:meth:`bound`, with the peak the worst-case trace reaches on the binding actuator
        (and sign) when simulated through the real washout and platform FMUs."""
        from mcatune.evaluation.evaluate import Evaluator

        trace, i, sign_idx, up, down = self._worst(parameters)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with Evaluator(self.setup, trace=trace, quiet=True) as ev:
                result = ev.evaluate(parameters)
        peak = simulated_fraction(self.platform, result, i, sign_idx)
        return self._certificate(up, down, peak)


def simulated_fraction(kin: PlatformKinematics, result: Any, i: int, sign_idx: int) -> float:
    """The peak fraction a simulated evaluation reached on output ``i`` of ``kin`` in one
    direction (0: extension/positive, 1: retraction/negative)."""
    if kin.kind == "actuator":
        length = np.asarray(result.actuator_length_m, dtype=float)[:, i]
        mid = 0.5 * (kin.lower[i] + kin.upper[i])
        half = 0.5 * (kin.upper[i] - kin.lower[i])
        dev = (length - mid) / half
        return float(np.max(dev) if sign_idx == 0 else np.max(-dev))
    q = np.asarray(result.actual_pose, dtype=float)[:, POSE.index(kin.names[i])]
    return float(np.max(q / kin.upper[i]) if sign_idx == 0 else np.max(q / kin.lower[i]))
