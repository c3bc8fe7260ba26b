"""The envelope certifier of a run setup (:class:`EnvelopeCertifier`): the washout's
equations loaded and linearised, the platform's kinematics measured from its own FMU
(:func:`measure_platform`), then a certificate per parameter set (the bounds of
:mod:`mcatune.evaluation.envelope`), confirmed by simulating the worst-case input."""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from mcatune.conventions import MOTION, POSE, G
from mcatune.errors import ConfigError
from mcatune.evaluation.envelope import (
    PROBE_DT_S,
    PROBE_HOLD_S,
    PROBE_STEP,
    REST_VALUES,
    SCALE_PARAMETERS,
    SETTLE_TOL_M,
    SUPPORTED_WASHOUT,
    TILT_AXES,
    TILT_OUTPUTS,
    TILT_PATH_PREFIXES,
    WORST_CASE_HOLD_S,
    WORST_CASE_MAX_S,
    EnvelopeCertificate,
    EnvelopeSpec,
    TiltPath,
    free_tilt_spread,
    impulse_norms,
    reachable,
    rotation_remainders,
    scaled_interval,
    tilt_path,
)
from mcatune.evaluation.missing_cues import MissingCueSpec
from mcatune.evaluation.parameters import check_platform_parameters
from mcatune.signals.traces import Trace, trace_from_arrays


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


def measure_platform(evaluator: Any, setup: Any) -> PlatformKinematics:
    """Drive the platform FMU alone with small constant poses (each held until settled) and
    read its actuator lengths (or its pose): J by central differences, H by second
    differences, the servo's overshoot from the first steps."""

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


FIXED_POINT_TRY = 1e-5
"""The rotation remainders' iteration tries to stop once a pass changes the attitude bounds
by less than this (relative; :meth:`EnvelopeCertifier._bounds`)."""


class EnvelopeCertifier:
    """Certificates for one run setup and envelope: the washout's equations loaded and the
    platform's kinematics measured once (``__init__``), then :meth:`bound` per candidate
    (the linear model only) and :meth:`confirm` (plus a simulation of the worst case)."""

    def __init__(self, setup: Any, spec: EnvelopeSpec,
                 evaluator: Callable[..., Any], base_dir: Path | None = None) -> None:
        """``evaluator``: what runs the simulations, called as ``evaluator(setup,
        trace=..., quiet=True)`` and used as a context manager (the evaluation's
        ``Evaluator``, passed in because that class certifies with this one)."""
        self.setup = setup
        self.spec = spec
        self._evaluator = evaluator
        # lazy: mcatune.frequency.linear brings CasADi and the OMCT criteria's models
        # (0.17 s of a cold import after pandas, -X importtime), and the run config's
        # schema imports this module for EnvelopeSpec.
        from mcatune.frequency.linear import (
            load_equations,  # lazy: CasADi and the criteria, 0.17 s cold
        )

        self.equations = load_equations(setup.washout_fmu)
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
        from mcatune.frequency.linear import (
            linearise,  # lazy: CasADi and the criteria, 0.17 s cold
        )

        plain = self._cut(linearise(self.equations, self._tilt_free({})))
        unit = self._cut(linearise(self.equations, self._tilt_free(self._unit_scales({}))))
        scales = np.array([self._starts[k] for k in SCALE_PARAMETERS])
        if not (np.allclose(plain["b_u"], unit["b_u"] * scales, rtol=0, atol=1e-12)
                and np.allclose(plain["a"], unit["a"], rtol=0, atol=1e-12)):
            raise ConfigError(f"{setup.washout_fmu.name}: its scale factors do not enter as "
                              f"input gains; the envelope certificate supports the "
                              f"classical washout only")
        # the frequency layer's one-call linearisation at rest (RestLinearisation), its
        # exact path where a limit needs a closer look
        self._linearise = partial(linearise, self.equations)
        rest = np.tile([REST_VALUES[n] for n in MOTION], (3, 1))
        trace = trace_from_arrays(np.arange(3) * 0.01, rest, "rest")
        with evaluator(setup, trace=trace, quiet=True) as ev:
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
            upstream = reachable(pattern.T, start)
            upstream[k] = False
            downstream = reachable(pattern, start)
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
        paths = [tilt_path(values, axis, self._mid[k], self._rad[k])
                 for axis, k in zip(TILT_AXES, (0, 1), strict=True)]
        linear = (paths[0].linear, paths[1].linear)
        cut = self._cut(self._linearise(self._unit_scales(self._tilt_free(given, linear))),
                        linear)
        kin = self.platform
        scales = np.array([values[k] for k in SCALE_PARAMETERS])
        b_all = np.hstack([cut["b_u"] * scales, cut["b_t"], cut["b_inj"]])
        d_pose = np.hstack([cut["d_u"] * scales, cut["d_t"], cut["d_u"]])
        mix = np.vstack([np.eye(len(POSE)), kin.jacobian])  # pose rows, platform rows
        d_all = mix @ d_pose
        n_in = len(MOTION)
        # the free tilt axes' columns are the responses free_tilt_spread needs
        kept = [n_in + j for j, lin in enumerate(linear) if not lin]
        norms = impulse_norms(cut["a"], b_all, cut["c"], d_pose,
                              True if keep_response else (kept or False), uniform=keep_response,
                              mix=mix)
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
            h = None if norms["h"] is None else norms["h"][
                :, :, n_in + j if keep_response else kept.index(n_in + j)]
            spread = spread + free_tilt_spread(h, d_all[:, n_in + j], norms["l1"][:, n_in + j],
                                               norms["t"], norms["sigma"], path.angle,
                                               path.rate)
        scales = {k: values[k] for k in SCALE_PARAMETERS}
        return _Model(norms["dc"], norms["l1"], norms["h"] if keep_response else None,
                      norms["dt"], (tilt_rad[0], tilt_rad[1]), spread, scales, tuple(paths))

    def _bounds(self, model: _Model) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Lower and upper bounds of every row (pose, then platform outputs, as deviations
        from neutral) and the input ranges (mid, radius) per column."""
        s = model.scales
        force = {ax: scaled_interval(s[f"ta_scale_{ax}"], (self.ranges[f"f_{ax}"][0] - REST_VALUES[
            f"f_{ax}"], self.ranges[f"f_{ax}"][1] - REST_VALUES[f"f_{ax}"])) for ax in "xyz"}
        force["z"] = (G + force["z"][0], G + force["z"][1])
        rate = {ax: scaled_interval(s[f"ra_scale_{ax}"], self.ranges[f"w_{ax}"]) for ax in "xyz"}
        n_in = len(MOTION)
        mid = np.zeros(model.dc.shape[1])
        rad = np.zeros(model.dc.shape[1])
        mid[:n_in], rad[:n_in] = self._mid, self._rad
        rad[n_in:n_in + 2] = model.tilt_rad
        inj = slice(n_in + 2, n_in + 8)
        att_idx = [POSE.index(p) for p in ("roll", "pitch", "yaw")]
        inf = np.full(model.dc.shape[0], math.inf)

        def rows(m: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            with np.errstate(invalid="ignore"):
                centre = model.dc @ m
                spread = model.l1 @ r + model.tilt_spread
            return centre - spread, centre + spread

        # The attitude rows of rows() with the injection columns free: the fixed point
        # below works on these 3 x 6 numbers in plain floats (~12 passes of a dozen numpy
        # calls each were 0.5-0.9 ms of the certificate)
        fixed = inj.start
        with np.errstate(invalid="ignore"):
            base_c = (model.dc[att_idx, :fixed] @ mid[:fixed]).tolist()
            base_s = (model.l1[att_idx, :fixed] @ rad[:fixed]
                      + model.tilt_spread[att_idx]).tolist()
        dc_inj, l1_inj = model.dc[att_idx, inj].tolist(), model.l1[att_idx, inj].tolist()

        def attitude(m: list[float], r: list[float]) -> list[float]:
            """The commanded attitude's bounds (|roll|, |pitch|, |yaw|) with the injections'
            midpoints ``m`` and radii ``r`` (NaN where a bound is; as np.maximum)."""
            out = []
            for c, w, dc_i, l1_i in zip(base_c, base_s, dc_inj, l1_inj, strict=True):
                for a, x in zip(dc_i, m, strict=True):
                    c += a * x
                for a, x in zip(l1_i, r, strict=True):
                    w += a * x
                lo, hi = abs(c - w), abs(c + w)
                out.append(math.nan if lo != lo or hi != hi else max(lo, hi))
            return out

        def injections(att: list[float]) -> tuple[list[float], list[float]]:
            trans, rot = rotation_remainders(tuple(att), force, rate)
            ivs = trans + rot  # columns: f_x f_y f_z w_x w_y w_z injections
            return [0.5 * (a + b) for a, b in ivs], [0.5 * (b - a) for a, b in ivs]

        def usable(att: Sequence[float]) -> bool:
            return all(math.isfinite(v) for v in att) and att[1] < 0.5 * math.pi

        def close(a: list[float], b: list[float]) -> bool:  # np.allclose(rtol 1e-12, atol 1e-15)
            return all(x == y or abs(x - y) <= 1e-15 + 1e-12 * abs(y)
                       for x, y in zip(a, b, strict=True))

        # The least fixed point of att -> attitude(injections(att)), from att = 0: the map is
        # monotone (wider attitude bounds widen every remainder's interval and so every
        # row's bound), so any att with attitude(injections(att)) <= att bounds the least
        # fixed point from above and gives valid bounds. The plain iteration converges
        # linearly (x0.37 a pass on the demo: 30 passes to 1e-12). Once a pass changes the
        # bounds by less than 1e-5 (relative), the iterate raised by its geometric tail
        # (last change x q/(1-q), q 1.5x the observed ratio) is tried, and kept if it
        # passes that test: ~10 passes, the bounds at most ~1e-5 (relative) wider.
        m_inj, r_inj = mid[inj].tolist(), rad[inj].tolist()
        history = [attitude(m_inj, r_inj)]
        for _ in range(60):
            att = history[-1]
            if not usable(att):
                return -inf, inf, rad
            if len(history) >= 3:
                step = max(abs(x - y) for x, y in zip(history[-1], history[-2], strict=True))
                before = max(abs(x - y) for x, y in zip(history[-2], history[-3],
                                                        strict=True))
                scale = max(abs(v) for v in att) or 1.0
                if step <= FIXED_POINT_TRY * scale and step < before:
                    q = min(0.95, 1.5 * step / before)
                    guess = [v + (step * q / (1.0 - q) + 1e-12 * scale) for v in att]
                    if usable(guess):
                        m_g, r_g = injections(guess)
                        if all(a <= g for a, g in zip(attitude(m_g, r_g), guess, strict=True)):
                            m_inj, r_inj = m_g, r_g
                            break
            m_new, r_new = injections(att)
            done = close(m_new, m_inj) and close(r_new, r_inj)
            m_inj, r_inj = m_new, r_new
            history.append(attitude(m_inj, r_inj))
            if done:
                break
        mid[inj], rad[inj] = m_inj, r_inj
        lo, hi = rows(mid, rad)
        if not usable(np.maximum(np.abs(lo[att_idx]), np.abs(hi[att_idx]))):
            return -inf, inf, rad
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
        trace, i, sign_idx, up, down = self._worst(parameters)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # the worst case's peak alone: no missing-cue reference to find for it
            quiet = replace(self.setup, missing_cues=MissingCueSpec(mode="off"))
            with self._evaluator(quiet, trace=trace, quiet=True) as ev:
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
