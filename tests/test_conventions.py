"""The conventions module: rotations, Euler-rate transforms, gravity signs (docs/conventions.md)."""

from __future__ import annotations

import numpy as np
import pytest

from mcatune.conventions import (
    MOTION,
    POSE,
    REST_VALUES,
    G,
    body_rates_to_euler_rates,
    body_to_inertial,
    euler_rates_to_body_rates,
    gravity_in_body,
    hz_to_rad_s,
    rad_s_to_hz,
    rot_x,
    rot_y,
    rot_z,
)

RNG = np.random.default_rng(20160603)
ANGLES = RNG.uniform(-1.2, 1.2, size=(50, 3))  # roll, pitch, yaw; pitch well inside +-90 deg
E_X, E_Y, E_Z = np.eye(3)


def _vee(skew: np.ndarray) -> np.ndarray:
    """(w_x, w_y, w_z) of a skew matrix [w]x."""
    return np.stack([skew[..., 2, 1], skew[..., 0, 2], skew[..., 1, 0]], axis=-1)


def test_names_and_order():
    assert POSE == ("x", "y", "z", "roll", "pitch", "yaw")
    assert MOTION == ("f_x", "f_y", "f_z", "w_x", "w_y", "w_z")
    assert G == 9.80665


@pytest.mark.parametrize("rot", [rot_x, rot_y, rot_z])
def test_elementary_rotations_orthonormal_proper(rot):
    r = rot(ANGLES[:, 0])
    assert r.shape == (50, 3, 3)
    np.testing.assert_allclose(
        r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-14)


def test_elementary_rotations_right_handed():
    q = np.pi / 2
    np.testing.assert_allclose(rot_z(q) @ E_X, E_Y, atol=1e-15)  # about Z: X -> Y
    np.testing.assert_allclose(rot_x(q) @ E_Y, E_Z, atol=1e-15)  # about X: Y -> Z
    np.testing.assert_allclose(rot_y(q) @ E_Z, E_X, atol=1e-15)  # about Y: Z -> X


def test_body_to_inertial_is_rz_rx_ry():
    roll, pitch, yaw = ANGLES.T
    r = body_to_inertial(roll, pitch, yaw)
    for k in range(len(roll)):
        expected = rot_z(yaw[k]) @ rot_x(pitch[k]) @ rot_y(roll[k])
        np.testing.assert_allclose(r[k], expected, atol=1e-15)
    np.testing.assert_allclose(
        r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-14)


def test_positive_angles_mean_what_design_says():
    a = 0.3
    assert (body_to_inertial(a, 0.0, 0.0) @ E_X)[2] < 0  # roll: right side goes down
    assert (body_to_inertial(0.0, a, 0.0) @ E_Y)[2] > 0  # pitch: nose goes up
    assert (body_to_inertial(0.0, 0.0, a) @ E_Y)[0] < 0  # yaw: nose turns left (-X)


def test_scalar_input_gives_single_matrix():
    assert body_to_inertial(0.1, 0.2, 0.3).shape == (3, 3)
    np.testing.assert_allclose(body_to_inertial(0.0, 0.0, 0.0), np.eye(3))


def _euler_history(t):
    """A smooth attitude history and its analytic rates."""
    ang = np.stack(
        [0.4 * np.sin(1.3 * t), 0.5 * np.sin(0.7 * t + 0.2), 1.1 * np.cos(0.9 * t)], axis=-1
    )
    rates = np.stack(
        [
            0.4 * 1.3 * np.cos(1.3 * t),
            0.5 * 0.7 * np.cos(0.7 * t + 0.2),
            -1.1 * 0.9 * np.sin(0.9 * t),
        ],
        axis=-1,
    )
    return ang, rates


def test_euler_rates_to_body_rates_matches_rotation_derivative():
    # w = vee(R^T dR/dt), dR/dt by a central difference of R itself (independent of the
    # closed form in conventions.py).
    t = np.linspace(0.0, 8.0, 41)
    h = 1e-6
    ang, rates = _euler_history(t)
    ang_p, _ = _euler_history(t + h)
    ang_m, _ = _euler_history(t - h)
    r = body_to_inertial(*ang.T)
    dr = (body_to_inertial(*ang_p.T) - body_to_inertial(*ang_m.T)) / (2 * h)
    omega = np.swapaxes(r, -1, -2) @ dr
    np.testing.assert_allclose(omega, -np.swapaxes(omega, -1, -2), atol=1e-8)  # skew
    w = euler_rates_to_body_rates(ang[:, 0], ang[:, 1], rates)
    np.testing.assert_allclose(w, _vee(omega), atol=1e-8)


def test_single_axis_rates():
    # At zero attitude each Euler rate is the body rate about its own axis.
    np.testing.assert_allclose(euler_rates_to_body_rates(0.0, 0.0, [1.0, 0, 0]), [0, 1, 0])
    np.testing.assert_allclose(euler_rates_to_body_rates(0.0, 0.0, [0, 1.0, 0]), [1, 0, 0])
    np.testing.assert_allclose(euler_rates_to_body_rates(0.0, 0.0, [0, 0, 1.0]), [0, 0, 1])


def test_rate_transforms_are_inverses():
    rates = RNG.normal(size=(50, 3))
    roll, pitch = ANGLES[:, 0], ANGLES[:, 1]
    w = euler_rates_to_body_rates(roll, pitch, rates)
    np.testing.assert_allclose(body_rates_to_euler_rates(roll, pitch, w), rates, atol=1e-12)
    np.testing.assert_allclose(
        euler_rates_to_body_rates(roll, pitch, body_rates_to_euler_rates(roll, pitch, rates)),
        rates,
        atol=1e-12,
    )


def test_gravity_in_body_signs():
    th = np.deg2rad(10.0)
    np.testing.assert_allclose(gravity_in_body(0.0, 0.0), [0, 0, G], atol=1e-15)
    np.testing.assert_allclose(
        gravity_in_body(0.0, th), [0, G * np.sin(th), G * np.cos(th)], atol=1e-14
    )  # pitch: f_y = +g sin(theta)
    np.testing.assert_allclose(
        gravity_in_body(th, 0.0), [-G * np.sin(th), 0, G * np.cos(th)], atol=1e-14
    )  # roll: f_x = -g sin(phi)
    # yaw does not change what gravity feels like; the magnitude is always G
    g = gravity_in_body(ANGLES[:, 0], ANGLES[:, 1], ANGLES[:, 2])
    np.testing.assert_allclose(g, gravity_in_body(ANGLES[:, 0], ANGLES[:, 1]), atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(g, axis=-1), G, rtol=1e-14)


def test_rest_values_are_the_level_still_platform_and_the_only_definition():
    """REST_VALUES is what a level platform at rest feels (gravity_in_body, no rotation),
    the exporter's rest input start agrees, and the evaluation's modules use this one dict
    (not copies that could drift)."""
    from mcatune.builder.model import REST_INPUT_STARTS
    from mcatune.evaluation import cues, envelope, indicators

    assert list(REST_VALUES) == list(MOTION)
    np.testing.assert_array_equal([REST_VALUES[n] for n in MOTION[:3]], gravity_in_body(0, 0))
    assert [REST_VALUES[n] for n in MOTION[3:]] == [0.0, 0.0, 0.0]
    for name, (_, start) in REST_INPUT_STARTS.items():
        assert REST_VALUES[name] == start
    assert cues.REST_VALUES is indicators.REST_VALUES is envelope.REST_VALUES is REST_VALUES


def test_tilt_coordination_inverts_gravity():
    # pitch = asin(f_y/g), roll = -asin(f_x/g) reproduce the sustained f_y, f_x
    # (docs/conventions.md).
    f_x, f_y = 1.2, -0.7
    np.testing.assert_allclose(gravity_in_body(0.0, np.arcsin(f_y / G))[1], f_y)
    np.testing.assert_allclose(gravity_in_body(-np.arcsin(f_x / G), 0.0)[0], f_x)


def test_frequency_conversions():
    np.testing.assert_allclose(hz_to_rad_s(1.0), 2 * np.pi)
    np.testing.assert_allclose(rad_s_to_hz(hz_to_rad_s([0.1, 10.0])), [0.1, 10.0])
