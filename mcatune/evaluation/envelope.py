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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError, field_validator

from mcatune.conventions import MOTION, REST_VALUES, G
from mcatune.errors import ConfigError
from mcatune.evaluation.trace_specs import TraceSpec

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


def scaled_interval(k: float, a: tuple[float, float]) -> tuple[float, float]:
    """The interval ``a`` times ``k``."""
    return _iv(k * a[0], k * a[1])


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
    w_z), each written so that the terms that cancel at rest cancel exactly.

    Interval arithmetic on (lo, hi) pairs written out with local functions: the
    certifier's fixed point calls this ~12 times per parameter set (it was 0.1 ms a call
    through the helpers above; the operations and their order are theirs)."""
    def mul(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float]:
        p0, p1, p2, p3 = a[0] * b[0], a[0] * b[1], a[1] * b[0], a[1] * b[1]
        return (min(p0, p1, p2, p3), max(p0, p1, p2, p3))

    def neg(a: tuple[float, float]) -> tuple[float, float]:  # scaled_interval(-1, a)
        lo, hi = -a[0], -a[1]
        return (lo, hi) if lo <= hi else (hi, lo)

    def add(*ivs: tuple[float, float]) -> tuple[float, float]:
        lo = hi = 0
        for a in ivs:
            lo += a[0]
            hi += a[1]
        return (lo, hi)

    half_pi = 0.5 * math.pi
    terms = []
    for bound in attitude_bound_rad:  # _angle_terms: sin a, cos a - 1, sin a - a
        b = min(bound, half_pi)
        sin_b = math.sin(b)
        terms.append(((-sin_b, sin_b), (math.cos(b) - 1.0, 0.0), (sin_b - b, b - sin_b)))
    (phi_s, phi_c1, phi_sa), (th_s, th_c1, th_sa), (psi_s, psi_c1, _) = terms
    vx, vy, vz = force["x"], force["y"], force["z"]
    vz_g = (vz[0] - G, vz[1] - G)
    one_phi = add((1.0, 1.0), phi_c1)
    neg_phi_s, neg_th_s = neg(phi_s), neg(th_s)
    a_x = add(mul(one_phi, vx), mul(phi_s, vz))
    a_z = add(mul(neg_phi_s, vx), mul(one_phi, vz))
    b_y = add(mul(add((1.0, 1.0), th_c1), vy), mul(neg_th_s, a_z))
    az_g = add(mul(neg_phi_s, vx), mul(phi_c1, vz), vz_g)
    rho_x = add(mul(psi_c1, a_x), mul(neg(psi_s), b_y), mul(phi_c1, vx), mul(phi_s, vz_g),
                scaled_interval(G, phi_sa))
    rho_y = add(mul(psi_s, a_x), mul(psi_c1, b_y), mul(th_c1, vy), mul(neg_th_s, az_g),
                scaled_interval(-G, th_sa))
    rho_z = add(mul(th_s, vy), mul(th_c1, a_z), mul(neg_phi_s, vx), mul(phi_c1, vz))
    wx, wz = rate["x"], rate["z"]
    cos_th = math.cos(min(attitude_bound_rad[1], half_pi))
    inv_c = (1.0, 1.0 / cos_th if cos_th > 0 else math.inf)
    rho_pitch_rate = add(mul(phi_c1, wx), mul(phi_s, wz))
    rho_yaw_rate = mul(add(mul(neg_phi_s, wx), mul(_iv(phi_c1[0], -th_c1[0]), wz)), inv_c)
    rho_roll_rate = mul(neg_th_s, add(wz, rho_yaw_rate))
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
    life = math.log(1.0 / IMPULSE_INACTIVE) / decay  # when each mode has so decayed
    order = np.argsort(-speed, kind="stable")
    # the poles too fast for a step: the first ones by speed; their latest decay time
    speed_sorted = speed[order].tolist()
    latest = np.maximum.accumulate(life[order]).tolist()
    earliest = float(np.min(life))
    out = [(0.0, dt0)]
    dt = dt0
    while 2.0 * dt <= dt_cap:
        n_fast = sum(1 for v in speed_sorted if v * 2.0 * dt * IMPULSE_COARSE_STEPS_PER_RAD > 1.0)
        start = latest[n_fast - 1] if n_fast else 0.0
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


def _states(phi: np.ndarray, x0: np.ndarray, n: int, powers: list[np.ndarray] | None = None,
            level: int = 0) -> np.ndarray:
    """``phi^k x0`` for ``k = 0 .. n-1``, state-major (``(..., states, n, inputs)``; leading
    dimensions: a stack of independent systems), by doubling: log2(n) matrix products (one
    BLAS call each per system) instead of n small ones. ``powers``: ``phi0^(2^i)`` so far,
    ``phi`` being ``powers[level]``; the squares are taken from it (and added to it), so the
    stretches of a coarsening grid share them."""
    *lead, n_x, n_u = x0.shape
    out = np.empty((*lead, n_x, n, n_u))
    out[..., 0, :] = x0
    flat = out.reshape(*lead, n_x, n * n_u)
    m, p, i = 1, phi, level
    while m < n:
        k = min(m, n - m)
        np.matmul(p, flat[..., :k * n_u], out=flat[..., m * n_u:(m + k) * n_u])
        m += k
        i += 1
        if powers is None:
            p = p @ p
        else:
            if len(powers) <= i:
                powers.append(powers[-1] @ powers[-1])
            p = powers[i]
    return out


@dataclass(frozen=True)
class _Structure:
    """The independent sub-systems of ``x' = A x + B u, y = C x`` and which outputs each
    input's response reaches, from where A, B, C are non-zero (:func:`_structure`).

    The sub-systems are the connected components of the graph of states, inputs and
    outputs; they are stacked, padded to the largest (index ``n`` of a padded axis points at
    an appended zero row or column): ``states (nb, s)`` (numbered among the kept states),
    ``cols (nb, k)``, ``rows (nb, r)``. ``single``: the inputs whose response reaches one
    output (block, local row, local column, input, output); ``multi``: the others, with the
    local rows reached (padded with ``r``, a zero row of the response) and the outputs they
    are."""

    keep: np.ndarray  # (n_x,) the states kept
    states: np.ndarray
    cols: np.ndarray
    rows: np.ndarray
    place: dict[int, tuple[int, int]]  # input -> (block, local column)
    single: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    multi: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


_STRUCTURES: dict[bytes, _Structure] = {}


def _structure(pattern: np.ndarray, b_on: np.ndarray, c_on: np.ndarray) -> _Structure:
    """:class:`_Structure` of the non-zero patterns (the states no input reaches or no
    output sees left out), kept per pattern (a parameter set changes the values, seldom the
    pattern)."""
    key = b"".join((np.array(pattern.shape + b_on.shape + c_on.shape).tobytes(),
                    pattern.tobytes(), b_on.tobytes(), c_on.tobytes()))
    if key in _STRUCTURES:
        return _STRUCTURES[key]
    n_x, n_u = b_on.shape
    n_y = c_on.shape[0]
    n = n_x + n_u + n_y
    # states that no input reaches or no output sees are left out
    keep = reachable(pattern, b_on.any(axis=1)) & reachable(pattern.T, c_on.any(axis=0))
    pattern = pattern & keep[:, None] & keep[None, :]
    b_on, c_on = b_on & keep[:, None], c_on & keep[None, :]
    graph = np.zeros((n, n), dtype=bool)
    graph[:n_x, :n_x] = pattern
    graph[:n_x, n_x:n_x + n_u] = b_on
    graph[n_x + n_u:, :n_x] = c_on
    graph |= graph.T
    left = np.ones(n, dtype=bool)
    blocks = []
    while left.any():
        start = np.zeros(n, dtype=bool)
        start[int(np.argmax(left))] = True
        comp = reachable(graph, start)
        left &= ~comp
        idx = np.flatnonzero((comp[:n_x] & keep)[keep])  # numbered among the kept
        cols = np.flatnonzero(comp[n_x:n_x + n_u])
        rows = np.flatnonzero(comp[n_x + n_u:])
        if idx.size and cols.size and rows.size:
            blocks.append((idx, cols, rows))
    size = [max((len(b[i]) for b in blocks), default=1) for i in range(3)]

    def padded(i: int, fill: int) -> np.ndarray:
        out = np.full((len(blocks), size[i]), fill, dtype=np.intp)
        for j, b in enumerate(blocks):
            out[j, :len(b[i])] = b[i]
        return out

    single: list[tuple[int, int, int, int, int]] = []
    multi: list[tuple[int, list[int], int, int, list[int]]] = []
    place: dict[int, tuple[int, int]] = {}
    for j, (idx, cols, rows) in enumerate(blocks):
        # the block's rows each column's response reaches: the states reachable from its
        # column of B
        full = np.flatnonzero(keep)[idx]
        local = pattern[np.ix_(full, full)]
        for k, col in enumerate(cols):
            place[int(col)] = (j, k)
            reached = reachable(local, b_on[full, col])
            outs = np.flatnonzero(c_on[np.ix_(rows, full)][:, reached].any(axis=1))
            if outs.size == 1:
                single.append((j, int(outs[0]), k, int(col), int(rows[outs[0]])))
            elif outs.size:
                multi.append((j, outs.tolist(), k, int(col), rows[outs].tolist()))
    width = max((len(m[1]) for m in multi), default=1)
    multi_rows = np.full((len(multi), width), size[2], dtype=np.intp)
    multi_outs = np.full((len(multi), width), n_y, dtype=np.intp)
    for i, m in enumerate(multi):
        multi_rows[i, :len(m[1])] = m[1]
        multi_outs[i, :len(m[4])] = m[4]
    out = _Structure(
        keep, padded(0, int(keep.sum())), padded(1, n_u), padded(2, n_y), place,
        tuple(np.array([v[i] for v in single], dtype=np.intp) for i in range(5)),
        (np.array([m[0] for m in multi], dtype=np.intp), multi_rows,
         np.array([m[2] for m in multi], dtype=np.intp),
         np.array([m[3] for m in multi], dtype=np.intp), multi_outs))
    if len(_STRUCTURES) > 32:
        _STRUCTURES.clear()
    _STRUCTURES[key] = out
    return out


def _pair_norms(h: np.ndarray, w: np.ndarray, sigma: float
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(L1 with the exponential tail, DC part, finite) of each response of ``h`` (..., n_t)
    on the trapezoidal weights ``w``; a response that has not decayed to 1e-3 of its peak
    by the horizon is not finite (``inf``)."""
    absh = np.abs(h)
    l1_h = absh @ w
    dc_h = h @ w
    last = absh[..., -1]
    decayed = last <= 1e-3 * absh.max(axis=-1) + 1e-12
    return np.where(decayed, l1_h + last / sigma, math.inf), dc_h, decayed


def impulse_norms(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray,
                  keep_response: bool | Sequence[int] = False, uniform: bool = False,
                  mix: np.ndarray | None = None) -> dict[str, Any]:
    """DC gains ``H(0)`` and L1 norms ``|D| + int |h| dt`` of every input/output pair of a
    continuous state-space model, from its impulse response sampled exactly
    (``expm(A dt)``) and integrated by the trapezoidal rule.

    ``mix`` (rows x outputs): the outputs are ``mix (C x + D u)`` (the certifier's platform
    rows, the Jacobian times the pose); None: the identity. An input whose response reaches
    one output of ``C`` has the L1 norms of that output times ``|mix|`` (exact: ``|m h| =
    |m| |h|``), so only the inputs that reach several are mixed sample by sample.

    States that no input reaches or no output sees are dropped first (structurally); the
    poles at 0 left (the washout's integrators behind its high-passes) are cancelled by
    zeros and not excited. The horizon is 25 time constants of the slowest other pole
    (at most 600 s); what is left at the end is added as an exponential tail at that rate.
    A pole in the right half-plane (or a response that has not decayed) gives ``inf``.

    The step starts at ``min(0.01 s, 1 / (10 |lambda|max))`` and doubles once the poles
    too fast for the doubled step have decayed to 1e-6 of their start (:func:`_coarsening`;
    ``uniform``: one step throughout, what the worst-case trace samples): the slow tail
    takes a few hundred samples instead of thousands (the demo's model: 8,335 -> ~600,
    the L1 norms within 1e-4, benchmarks/evaluation.py). The states are propagated per
    connected component of ``A`` (the washout's channels: blocks of 3-8 states instead of
    one 28-state system; ``expm`` of the whole ``A`` is block-diagonal, so the same grid
    and transition matrices). ``t``: the sample times; ``w``: their trapezoidal weights;
    ``h`` (``keep_response``: True, or the input columns to keep): the sampled response
    ``(n_t, rows, inputs)`` without the feedthrough."""
    a, b, c, d = (np.asarray(m, dtype=float) for m in (a, b, c, d))
    n_out, n_in = d.shape
    mix = np.eye(n_out) if mix is None else np.asarray(mix, dtype=float)
    dc = mix @ d
    l1 = np.abs(dc)
    n_x = a.shape[0]
    st = _structure(np.abs(a) > 0, np.abs(b) > 0, np.abs(c) > 0)
    if not len(st.states):
        return {"dc": dc, "l1": l1, "dt": IMPULSE_DT_MAX_S, "h": None, "stable": True,
                "sigma": 1.0, "t": None, "w": None}
    a, b, c = a[np.ix_(st.keep, st.keep)], b[st.keep], c[:, st.keep]
    n_x = a.shape[0]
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

    # expm of the whole (kept) A: block-diagonal up to the order of the states, so each
    # block's transition matrix is its slice, the one the whole system would use
    phi = scipy.linalg.expm(a * dt)
    sizes, times = [], []
    for j, (start, step) in enumerate(stretches):
        end = stretches[j + 1][0] if j + 1 < len(stretches) else start + step * math.ceil(
            (horizon - start) / step - 1e-9)
        sizes.append(int(round((end - start) / step)) + (j + 1 == len(stretches)))
        times.append(start + step * np.arange(sizes[-1]))
    t = np.concatenate(times) if len(times) > 1 else times[0]
    n_t = t.size if not uniform else min(t.size, n_steps + 1)
    t = t[:n_t]
    gaps = np.diff(t)
    w = np.empty(t.size)
    w[0], w[-1] = 0.5 * gaps[0], 0.5 * gaps[-1]
    w[1:-1] = 0.5 * (gaps[:-1] + gaps[1:])
    # the transition matrix per block (blocks, states, states), padded with zero rows and
    # columns (their states stay 0), and its squares: a stretch whose step is 2^j the first
    # starts from the j-th
    ext = np.zeros((n_x + 1, n_x + 1))
    ext[:n_x, :n_x] = phi
    powers = [ext[st.states[:, :, None], st.states[:, None, :]]]
    levels, level = [], 0
    for _, step in stretches:
        while step > dt * (1 + 1e-12):  # the doubled step
            dt *= 2.0
            level += 1
        levels.append(level)
    n_mix = mix.shape[0]
    l1_h = np.zeros_like(l1)
    dc_h = np.zeros_like(dc)
    h = None
    stable = True
    wanted = list(range(n_in)) if keep_response is True else list(keep_response or [])
    # the stacked blocks' responses (blocks, rows + a zero row, n_t, columns)
    b_ext = np.zeros((n_x + 1, n_in + 1))
    b_ext[:n_x, :n_in] = b
    c_ext = np.zeros((n_out + 1, n_x + 1))
    c_ext[:n_out, :n_x] = c
    x = b_ext[st.states[:, :, None], st.cols[:, None, :]]
    rows_z = np.hstack([st.rows, np.full((len(st.rows), 1), n_out)])  # + a zero row
    c_blk = c_ext[rows_z[:, :, None], st.states[:, None, :]]
    parts, left = [], n_t
    for size, level in zip(sizes, levels, strict=True):
        while len(powers) <= level:
            powers.append(powers[-1] @ powers[-1])
        xs = _states(powers[level], x, size, powers, level)
        x = powers[level] @ xs[..., -1, :]
        y = (c_blk @ xs.reshape(*xs.shape[:2], -1)).reshape(*c_blk.shape[:2], size,
                                                            x.shape[-1])
        parts.append(y[:, :, :left])
        left -= size
        if left <= 0:
            break
    y = np.concatenate(parts, axis=2) if len(parts) > 1 else parts[0]
    blk, row, col, inp, out = st.single
    if blk.size:  # one output of C: the mixed rows are multiples of it
        l1_k, dc_k, ok = _pair_norms(y[blk, row, :, col], w, sigma)
        m = mix[:, out]
        l1_h[:, inp] = np.where(m == 0, 0.0, np.abs(m) * l1_k)
        dc_h[:, inp] = m * dc_k
        stable = bool(np.all(ok | (m == 0)))
    blk, rows, col, inp, outs = st.multi
    if blk.size:  # mixed sample by sample: (inputs, mixed rows, n_t)
        mix_ext = np.hstack([mix, np.zeros((n_mix, 1))])
        mixed = mix_ext[:, outs].transpose(1, 0, 2) @ y[blk[:, None], rows, :, col[:, None]]
        l1_m, dc_m, ok = _pair_norms(mixed, w, sigma)
        l1_h[:, inp], dc_h[:, inp] = l1_m.T, dc_m.T
        stable = stable and bool(np.all(ok))
    if wanted:
        mix_ext = np.hstack([mix, np.zeros((n_mix, 1))])
        h = np.zeros((len(wanted), n_mix, n_t))
        for i, inp in enumerate(wanted):
            if inp in st.place:
                j, k = st.place[inp]
                h[i] = mix_ext[:, st.rows[j]] @ y[j, :-1, :, k]
        h = h.transpose(2, 1, 0)  # (n_t, rows, inputs)
    return {"dc": dc + dc_h, "l1": l1 + l1_h, "dt": float(t[1] - t[0]),
            "stable": stable, "h": h, "sigma": sigma, "t": t, "w": w}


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
