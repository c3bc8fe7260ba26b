"""Transfer functions of the classical washout's linear channels, written by hand with
python-control: the independent reference the linear model derived from the FMU's own
equations (mcatune.frequency.linear) must equal (tests/test_linear_model.py).

A twin of ``MCATune.ClassicalWashout`` (mcatune/modelica/MCATune/ClassicalWashout.mo) for the
frequency domain: the same blocks, linearised about rest (vehicle specific force
``(0, 0, G)``, zero angular velocity, platform at neutral) with every limit inactive
(tilt limit, tilt rate limit, asin clamp) and small angles. Inputs are deviations from rest.
The parameter values come from the caller, and missing ones from the washout FMU's model
description (:func:`washout_defaults`): there is no Python copy of the parameter list.

Linearisation (axes of docs/conventions.md; ``s_*`` TA scales, ``r_*`` RA scales)::

    TA:    fs = (s_x f_x, s_y f_y, g + s_z (f_z - g))
    tilt:  tilt_roll  = -tc_x LPF_x(s) s_x f_x / (g (T s + 1))      roll  = -asin(f_x/g)
           tilt_pitch = +tc_y LPF_y(s) s_y f_y / (g (T s + 1))      pitch = +asin(f_y/g)
    RX:    roll' = r_y w_y,  pitch' = r_x w_x,  yaw' = r_z w_z       (identity at zero attitude)
           roll = RHPF_y(s)/s roll' + tilt_roll, pitch = RHPF_x(s)/s pitch' + tilt_pitch,
           yaw = RHPF_z(s)/s yaw'
    TX:    a_in = R(roll, pitch, yaw) fs - (0, 0, g)
                ~ (s_x f_x + g roll,  s_y f_y - g pitch,  s_z (f_z - g))
    THPF:  a = THPF(s) a_in,  position = a / s^2

``T`` is ``tilt_track_T``, the time constant of the saturated tracker that implements the
rate limiter without events (``1/(T s + 1)`` while the rate limit is inactive). Because TX
uses the commanded attitude, the tilt feeds back into the translational channel: for
``f_x -> a_x`` the factor is ``s_x THPF_x(s) (1 - tc_x LPF_x(s) / (T s + 1))``, not just
``s_x THPF_x(s)``; with ``tc = 1`` and unit LPF gain the translational channel receives only
the high-frequency complement of what the tilt delivers through gravity.

Filters (gains included)::

    THPF(s) = k s^3 / ((s + w_b)(s^2 + 2 zeta w_n s + w_n^2))   (w_b = 0: k s^2/(s^2 + ...))
    RHPF(s) = k s^2 / (s^2 + 2 zeta w_n s + w_n^2)
    LPF(s)  = k w_n^2 / (s^2 + 2 zeta w_n s + w_n^2)
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import control
import numpy as np

from mcatune.conventions import G
from mcatune.errors import ConfigError, FmuError
from mcatune.models import DEFAULT_WASHOUT

WASHOUT_MODEL = DEFAULT_WASHOUT
"""The Modelica class whose FMU these transfer functions describe."""

CHANNELS = (
    "f_x->a_x", "f_x->x", "f_x->tilt_roll", "f_x->roll",
    "f_y->a_y", "f_y->y", "f_y->tilt_pitch", "f_y->pitch",
    "f_z->a_z", "f_z->z",
    "w_x->pitch", "w_x->a_y", "w_x->y",
    "w_y->roll", "w_y->a_x", "w_y->x",
    "w_z->yaw",
)  # fmt: skip
"""Keys of :func:`washout_transfer_functions`: ``"<FMU input>-><FMU output>"``. Every pair
not listed is zero to first order."""


def washout_defaults(fmu_path: Path | str | None = None) -> dict[str, float]:
    """Start values of the washout FMU's tunable parameters, by name.

    Parameters
    ----------
    fmu_path
        The washout FMU. ``None``: the project's ``fmus/ClassicalWashout.fmu``, built from
        ``mcatune/modelica/`` first if missing or stale (``mcatune.builder.ensure_fmu``).

    Returns
    -------
    dict
        ``{name: start value}`` of every variable with ``causality="parameter"``.
    """
    from fmpy import read_model_description

    if fmu_path is None:
        from mcatune.builder import ensure_fmu

        fmu_path = ensure_fmu(WASHOUT_MODEL)
    fmu_path = Path(fmu_path)
    if not fmu_path.is_file():
        raise FmuError(f"washout FMU not found: {fmu_path}")
    md = read_model_description(str(fmu_path))
    return {
        v.name: float(v.start)
        for v in md.modelVariables
        if v.causality == "parameter" and v.start is not None
    }


def washout_transfer_functions(
    params: Mapping[str, float] | None = None,
    *,
    defaults: Mapping[str, float] | None = None,
    fmu_path: Path | str | None = None,
) -> dict[str, control.TransferFunction]:
    """Linear transfer functions of the classical washout, one per input -> output pair.

    Parameters
    ----------
    params
        Washout parameter values by FMU name (e.g. ``{"lpf_wn_y": 20.0}``); any parameter
        not given takes its value from ``defaults``.
    defaults
        Values for the parameters not in ``params``, normally
        :func:`washout_defaults` of the FMU. ``None``: read from ``fmu_path``.
    fmu_path
        The washout FMU to read ``defaults`` from when they are not given (see
        :func:`washout_defaults`).

    Returns
    -------
    dict
        ``{key: control.TransferFunction}`` for every key of :data:`CHANNELS`, continuous
        time, from the input deviation from rest (m/s^2 or rad/s) to the output (m, rad,
        m/s^2). Poles and zeros at the origin that cancel exactly (the double integrator
        after the high-pass) are removed, so every function is proper and, for positive
        break frequencies and dampings, stable.

    Raises
    ------
    ConfigError
        A name in ``params`` is not a washout parameter, or a needed parameter is missing.
    """
    base = dict(washout_defaults(fmu_path) if defaults is None else defaults)
    params = dict(params or {})
    unknown = sorted(set(params) - set(base))
    if unknown:
        raise ConfigError(f"not parameters of the washout: {', '.join(unknown)}")
    p = {**base, **params}

    def par(name: str) -> float:
        try:
            return float(p[name])
        except KeyError:
            raise ConfigError(f"washout parameter {name!r} has no value") from None

    s_int = _tf([1.0], [1.0, 0.0])  # 1/s
    track = _tf([1.0], [par("tilt_track_T"), 1.0])

    def thpf(axis: str) -> control.TransferFunction:
        k, wn, zeta, wb = (par(f"thpf_{n}_{axis}") for n in ("gain", "wn", "zeta", "wb"))
        return _tf([k, 0.0, 0.0, 0.0], np.polymul([1.0, wb], [1.0, 2 * zeta * wn, wn**2]))

    def rhpf(axis: str) -> control.TransferFunction:
        k, wn, zeta = (par(f"rhpf_{n}_{axis}") for n in ("gain", "wn", "zeta"))
        return _tf([k, 0.0, 0.0], [1.0, 2 * zeta * wn, wn**2])

    def lpf(axis: str) -> control.TransferFunction:
        k, wn, zeta = (par(f"lpf_{n}_{axis}") for n in ("gain", "wn", "zeta"))
        return _tf([k * wn**2], [1.0, 2 * zeta * wn, wn**2])

    out: dict[str, control.TransferFunction] = {}
    # Tilt: scaled force -> LPF -> TC (linearised asin, signs of docs/conventions.md) -> tracker.
    tilt_per_fs = {
        "x": -par("tc_tilt_scale_x") / G * lpf("x") * track,  # roll from f_x
        "y": +par("tc_tilt_scale_y") / G * lpf("y") * track,  # pitch from f_y
    }
    for axis, tilt_name, angle in (("x", "tilt_roll", "roll"), ("y", "tilt_pitch", "pitch")):
        s_ta = par(f"ta_scale_{axis}")
        tilt = _simplify(s_ta * tilt_per_fs[axis])
        out[f"f_{axis}->{tilt_name}"] = tilt
        out[f"f_{axis}->{angle}"] = tilt
        # TX: a_in_x = fs_x + g roll, a_in_y = fs_y - g pitch (both = fs (1 - tc LPF track)).
        sign = 1.0 if axis == "x" else -1.0
        a_in = s_ta + sign * G * tilt
        out[f"f_{axis}->a_{axis}"] = _simplify(thpf(axis) * a_in)
        out[f"f_{axis}->{axis}"] = _simplify(thpf(axis) * a_in * s_int * s_int)
    out["f_z->a_z"] = _simplify(par("ta_scale_z") * thpf("z"))
    out["f_z->z"] = _simplify(par("ta_scale_z") * thpf("z") * s_int * s_int)

    # Rotation: RA -> RX (identity at rest) -> RHPF -> 1/s; the angle couples into TX.
    pitch = _simplify(par("ra_scale_x") * rhpf("x") * s_int)
    roll = _simplify(par("ra_scale_y") * rhpf("y") * s_int)
    out["w_x->pitch"] = pitch
    out["w_x->a_y"] = _simplify(-G * thpf("y") * pitch)
    out["w_x->y"] = _simplify(-G * thpf("y") * pitch * s_int * s_int)
    out["w_y->roll"] = roll
    out["w_y->a_x"] = _simplify(G * thpf("x") * roll)
    out["w_y->x"] = _simplify(G * thpf("x") * roll * s_int * s_int)
    out["w_z->yaw"] = _simplify(par("ra_scale_z") * rhpf("z") * s_int)
    return {key: out[key] for key in CHANNELS}


def _tf(num: np.ndarray | list[float], den: np.ndarray | list[float]) -> control.TransferFunction:
    """A SISO transfer function from coefficient lists (highest power first), simplified."""
    return _simplify(control.tf(np.asarray(num, float), np.asarray(den, float)))


def _simplify(sys: control.TransferFunction | float) -> control.TransferFunction:
    """Cancel the common factors ``s^m`` of numerator and denominator (exact: they are
    trailing zero coefficients) and strip leading zeros; a zero numerator gives ``0/1``.

    python-control does not cancel when multiplying, and an uncancelled ``s^3 / s^2``
    would leave marginally stable modes in any state-space realisation."""
    if not isinstance(sys, control.TransferFunction):
        return control.tf([float(sys)], [1.0])
    num = np.trim_zeros(np.atleast_1d(np.squeeze(sys.num[0][0])).astype(float), "f")
    den = np.trim_zeros(np.atleast_1d(np.squeeze(sys.den[0][0])).astype(float), "f")
    if num.size == 0 or not np.any(num):
        return control.tf([0.0], [1.0])
    m = min(_trailing_zeros(num), _trailing_zeros(den))
    if m:
        num, den = num[:-m], den[:-m]
    lead = den[0]
    return control.tf(num / lead, den / lead)


def _trailing_zeros(c: np.ndarray) -> int:
    """Number of exactly zero lowest-order coefficients (the multiplicity of s = 0)."""
    nz = np.flatnonzero(c)
    return int(c.size - 1 - nz[-1]) if nz.size else int(c.size)
