"""Axes, rotations, gravity and unit conversions: the one place they are defined.

Axes (the paper's): X right (sway), Y forward (surge), Z up (heave), right-handed.
Roll ``phi`` is the rotation about Y (forward), pitch ``theta`` about X (side), yaw
``psi`` about Z (up): positive roll puts the right side down, positive pitch the nose
up, positive yaw turns the nose left. Body-to-inertial rotation
``R = Rz(yaw) @ Rx(pitch) @ Ry(roll)``.

Specific force includes gravity: at rest, level, it reads (0, 0, +G). A platform at
rest tilted by pitch theta feels f_y = +G sin(theta); tilted by roll phi it feels
f_x = -G sin(phi). Units are SI inside (m, s, rad, m/s^2, rad/s); Hz only at the edges.

All functions accept scalars or arrays (angles of shape (n,), vectors of shape (n, 3))
and broadcast over the leading dimension.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

G = 9.80665
"""Standard gravity, m/s^2."""

TRANSLATIONS = ("x", "y", "z")
"""Translational DoFs: sway (X, right), surge (Y, forward), heave (Z, up)."""

ROTATIONS = ("roll", "pitch", "yaw")
"""Rotational DoFs: roll about Y, pitch about X, yaw about Z."""

POSE = TRANSLATIONS + ROTATIONS
SPECIFIC_FORCE = ("f_x", "f_y", "f_z")
ANGULAR_VELOCITY = ("w_x", "w_y", "w_z")
MOTION = SPECIFIC_FORCE + ANGULAR_VELOCITY
"""Columns of a motion signal: specific force (m/s^2) and angular velocity (rad/s)."""

REST_VALUES: dict[str, float] = {n: G if n == "f_z" else 0.0 for n in MOTION}
"""Each motion channel at rest, level and still: gravity on ``f_z`` (``gravity_in_body(0, 0)``),
the others 0. Perceptibility and false cues measure ``|signal - rest|`` (so the 1 g of f_z is
not a cue), the envelope holds an undeclared channel here; a DoF not listed rests at 0."""


def hz_to_rad_s(f_hz: ArrayLike) -> np.ndarray:
    """Frequency in Hz to rad/s."""
    return 2.0 * np.pi * np.asarray(f_hz, dtype=float)


def rad_s_to_hz(w_rad_s: ArrayLike) -> np.ndarray:
    """Frequency in rad/s to Hz."""
    return np.asarray(w_rad_s, dtype=float) / (2.0 * np.pi)


def _stack(rows: list[list[np.ndarray]]) -> np.ndarray:
    """Build (..., 3, 3) matrices from nested lists of broadcastable arrays."""
    arrays = np.broadcast_arrays(*[np.asarray(v, dtype=float) for row in rows for v in row])
    return np.stack(arrays, axis=-1).reshape(arrays[0].shape + (3, 3))


def rot_x(a: ArrayLike) -> np.ndarray:
    """Rotation about X (pitch) by ``a`` rad."""
    c, s = np.cos(a), np.sin(a)
    o, i = np.zeros_like(c), np.ones_like(c)
    return _stack([[i, o, o], [o, c, -s], [o, s, c]])


def rot_y(a: ArrayLike) -> np.ndarray:
    """Rotation about Y (roll) by ``a`` rad."""
    c, s = np.cos(a), np.sin(a)
    o, i = np.zeros_like(c), np.ones_like(c)
    return _stack([[c, o, s], [o, i, o], [-s, o, c]])


def rot_z(a: ArrayLike) -> np.ndarray:
    """Rotation about Z (yaw) by ``a`` rad."""
    c, s = np.cos(a), np.sin(a)
    o, i = np.zeros_like(c), np.ones_like(c)
    return _stack([[c, -s, o], [s, c, o], [o, o, i]])


def body_to_inertial(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> np.ndarray:
    """``R = Rz(yaw) Rx(pitch) Ry(roll)``: maps body-frame vectors to the inertial frame."""
    return rot_z(yaw) @ rot_x(pitch) @ rot_y(roll)


def euler_rates_to_body_rates(
    roll: ArrayLike, pitch: ArrayLike, euler_rates: ArrayLike
) -> np.ndarray:
    """Body angular velocity (w_x, w_y, w_z) from Euler-angle rates (roll', pitch', yaw').

    From ``R^T dR/dt = [w]x`` with ``R = Rz Rx Ry``:
    ``w = e_y roll' + Ry^T e_x pitch' + Ry^T Rx^T e_z yaw'``.
    """
    phi, theta = np.asarray(roll, float), np.asarray(pitch, float)
    rates = np.asarray(euler_rates, float)
    dphi, dtheta, dpsi = rates[..., 0], rates[..., 1], rates[..., 2]
    cphi, sphi, cth, sth = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    w_x = cphi * dtheta - sphi * cth * dpsi
    w_y = dphi + sth * dpsi
    w_z = sphi * dtheta + cphi * cth * dpsi
    return np.stack(np.broadcast_arrays(w_x, w_y, w_z), axis=-1)


def body_rates_to_euler_rates(
    roll: ArrayLike, pitch: ArrayLike, body_rates: ArrayLike
) -> np.ndarray:
    """Euler-angle rates (roll', pitch', yaw') from body angular velocity; the inverse of
    :func:`euler_rates_to_body_rates`, singular at pitch = +-90 deg."""
    phi, theta = np.asarray(roll, float), np.asarray(pitch, float)
    w = np.asarray(body_rates, float)
    w_x, w_y, w_z = w[..., 0], w[..., 1], w[..., 2]
    cphi, sphi, cth, sth = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
    dpsi = (-sphi * w_x + cphi * w_z) / cth
    dtheta = cphi * w_x + sphi * w_z
    dphi = w_y - sth * dpsi
    return np.stack(np.broadcast_arrays(dphi, dtheta, dpsi), axis=-1)


def inertial_to_body(
    v: np.ndarray, roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike
) -> np.ndarray:
    """``R^T v`` for inertial vectors v (n, 3), ``R = body_to_inertial(roll, pitch, yaw)``.

    The same as ``einsum("nji,nj->ni", body_to_inertial(...), v)`` (tested), written as
    the three elementary rotations ``Ry^T Rx^T Rz^T`` applied in turn because building the
    (n, 3, 3) matrices costs ~2 ms per 9,000 samples and this ~0.2 ms.
    """
    v = np.asarray(v, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    x1 = c * v[:, 0] + s * v[:, 1]  # Rz^T
    y1 = -s * v[:, 0] + c * v[:, 1]
    c, s = np.cos(pitch), np.sin(pitch)
    y2 = c * y1 + s * v[:, 2]  # Rx^T
    z2 = -s * y1 + c * v[:, 2]
    c, s = np.cos(roll), np.sin(roll)
    out = np.empty_like(v)
    out[:, 0] = c * x1 - s * z2  # Ry^T
    out[:, 1] = y2
    out[:, 2] = s * x1 + c * z2
    return out


def gravity_in_body(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike = 0.0) -> np.ndarray:
    """Specific force felt at rest in a frame of the given attitude: ``R^T (0, 0, G)``."""
    r = body_to_inertial(roll, pitch, yaw)
    return np.swapaxes(r, -1, -2) @ np.array([0.0, 0.0, G])


# --------------------------------------------------------------------------- other axis systems

DIRECTIONS: dict[str, tuple[int, float]] = {
    "right": (0, 1.0), "left": (0, -1.0),
    "forward": (1, 1.0), "back": (1, -1.0),
    "up": (2, 1.0), "down": (2, -1.0),
}
"""Where an axis can point, as (our axis index, sign): X right, Y forward, Z up."""

AXIS_SYSTEMS: dict[str, tuple[str, str, str]] = {
    "ours": ("right", "forward", "up"),
    "iso8855": ("forward", "left", "up"),
    "aerospace": ("forward", "right", "down"),
    "sae-j670": ("forward", "right", "down"),
}
"""Named axis systems: where their x, y and z axes point on the vehicle.

- ``ours``: the paper's (X right, Y forward, Z up), the module docstring.
- ``iso8855``: ISO 8855 vehicle axes (x forward, y left, z up), road-vehicle dynamics.
- ``aerospace``: aircraft body axes (x forward, y right, z down; roll p, pitch q, yaw r), as
  in JSBSim and X-Plane's body quantities.
- ``sae-j670``: the older SAE J670 vehicle axes, x forward, y right, z down (= aerospace).

All are right-handed, so angular velocities (rotations by the right-hand rule about each
system's own axes) convert with the same matrix as forces (:func:`axes_to_ours`).
"""


def axes_to_ours(directions: tuple[str, str, str] | list[str]) -> np.ndarray:
    """The 3x3 matrix ``M`` with ``v_ours = M @ v_source`` for a source whose x, y and z axes
    point in ``directions`` (e.g. ``("forward", "left", "up")``, see :data:`DIRECTIONS`).

    ``M`` is a signed permutation; ValueError unless the three directions name three
    different axes of a right-handed system (a left-handed one has no unambiguous rotation
    sign: give its angular velocities a ``scale`` instead).
    """
    if len(directions) != 3:
        raise ValueError(f"need 3 axis directions (x, y, z), got {list(directions)}")
    m = np.zeros((3, 3))
    for j, name in enumerate(directions):
        if name not in DIRECTIONS:
            raise ValueError(f"unknown axis direction {name!r}; use one of {', '.join(DIRECTIONS)}")
        i, sign = DIRECTIONS[name]
        if m[i].any():
            raise ValueError(f"axis directions {list(directions)} name one axis twice")
        m[i, j] = sign
    if round(float(np.linalg.det(m))) != 1:
        raise ValueError(f"axis directions {list(directions)} form a left-handed system")
    return m
