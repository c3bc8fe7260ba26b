"""The virtual platforms (mcatune/modelica/MCAPlatforms), run as built FMUs.

Independent checks: inverse kinematics recomputed in numpy from the FMU's geometry
parameters, the pose the servo must settle on, the analytic step response of the linear
servo, the stroke and velocity limits.
"""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from mcatune.builder import ensure_fmu
from mcatune.conventions import POSE, body_to_inertial

H = 0.01  # communication step, s
CMD = tuple("cmd_" + d for d in POSE)


class Platform:
    """One FMU instance, reset for every run (docs/running-fmus.md)."""

    def __init__(self, model: str, inputs: tuple[str, ...] = CMD):
        self.inputs = inputs
        path = ensure_fmu(model)
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(str(path)),
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName="test")
        self.fmu.instantiate()
        self.fresh = True

    def run(self, cmd, t_end: float, params: dict | None = None) -> dict[str, np.ndarray]:
        """Hold ``cmd`` (contract order, or a function of t) for ``t_end`` s; outputs at
        t = 0, H, 2H...; ``t`` is the time."""
        f = self.fmu
        if not self.fresh:
            f.reset()
        self.fresh = False
        if params:
            f.setReal([self.vr[k] for k in params], list(params.values()))
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        ivr = [self.vr[n] for n in self.inputs]
        ovr = [self.vr[n] for n in self.outputs]
        n = int(round(t_end / H))
        out = np.empty((n + 1, len(ovr)))
        value = cmd if callable(cmd) else (lambda t: cmd)
        f.setReal(ivr, list(value(0.0)))
        out[0] = f.getReal(ovr)
        for k in range(n):
            f.setReal(ivr, list(value(k * H)))
            f.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
            out[k + 1] = f.getReal(ovr)
        res = dict(zip(self.outputs, out.T, strict=True))
        res["t"] = np.arange(n + 1) * H
        return res

    def get(self, *names: str) -> list[float]:
        return list(self.fmu.getReal([self.vr[n] for n in names]))

    def legs(self, res: dict, kind: str = "l") -> np.ndarray:
        n = sum(1 for o in self.outputs if o.startswith("l_"))
        return np.array([res[f"{kind}_{i}"] for i in range(1, n + 1)])


@pytest.fixture(scope="module")
def hexapod() -> Platform:
    return Platform("MCAPlatforms.Hexapod6DOF")


@pytest.fixture(scope="module")
def rig() -> Platform:
    return Platform("MCAPlatforms.Rig3DOF")


# ------------------------------------------------------------------ numpy references


def hexapod_joints(r_base, r_top, gamma_base, gamma_top):
    """Base and top joints: pairs centred 90, 210, 330 deg from +X (the first pair
    forward); the top pairs sit between the base pairs, 60 deg away."""
    centre = np.pi / 2 + np.deg2rad([0, 0, 120, 120, 240, 240])
    side = np.array([-1, 1, -1, 1, -1, 1])
    tb = centre + side * gamma_base
    tp = centre + side * (np.pi / 3 - gamma_top)
    b = np.c_[r_base * np.cos(tb), r_base * np.sin(tb), np.zeros(6)]
    p = np.c_[r_top * np.cos(tp), r_top * np.sin(tp), np.zeros(6)]
    return b, p


def hexapod_ik(pose, geometry) -> np.ndarray:
    """l_i = |T + R p_i - b_i|, T = (x, y, z + h_neutral), R = Rz Rx Ry (conventions)."""
    r_base, r_top, gamma_base, gamma_top, h_neutral = geometry
    b, p = hexapod_joints(r_base, r_top, gamma_base, gamma_top)
    rot = body_to_inertial(pose[3], pose[4], pose[5])
    t = np.array([pose[0], pose[1], pose[2] + h_neutral])
    return np.linalg.norm(t + p @ rot.T - b, axis=1)


def geometry(hexapod: Platform):
    return hexapod.get("r_base", "r_top", "gamma_base", "gamma_top", "h_neutral")


def servo_step(t, w, zeta):
    """Unit step response of s^2 + 2 zeta w s + w^2 (zeta <= 1)."""
    if zeta == 1.0:
        return 1 - (1 + w * t) * np.exp(-w * t)
    wd = w * np.sqrt(1 - zeta**2)
    return 1 - np.exp(-zeta * w * t) * (np.cos(wd * t) + zeta * w / wd * np.sin(wd * t))


# ------------------------------------------------------------------ hexapod


def test_hexapod_geometry_defaults_match_its_workspace(hexapod):
    """The default geometry reaches the MOOG-class excursions (docs/domain.md) within 10 %."""
    g = geometry(hexapod)
    l_min, l_max = hexapod.get("l_min", "l_max")
    assert np.allclose(hexapod_ik(np.zeros(6), g), hexapod.get("l_neutral"), atol=1e-12)
    # heave +0.178 m and roll 21 deg must lie inside the stroke, +0.21 m / 25 deg outside
    for dof, inside, outside in ((2, 0.178 * 0.9, 0.21), (3, np.deg2rad(21) * 0.9,
                                                          np.deg2rad(25))):
        pose = np.zeros(6)
        pose[dof] = inside
        assert l_min < hexapod_ik(pose, g).min() and hexapod_ik(pose, g).max() < l_max
        pose[dof] = outside
        assert hexapod_ik(pose, g).max() > l_max


def test_hexapod_neutral_command_stays_neutral(hexapod):
    res = hexapod.run(np.zeros(6), 2.0)
    for name in POSE:
        assert np.abs(res[name]).max() < 1e-12, name
    legs = hexapod.legs(res)
    assert np.abs(legs - hexapod.get("l_neutral")[0]).max() < 1e-12
    assert np.abs(hexapod.legs(res, "v")).max() < 1e-12
    assert hexapod.legs(res, "limit_time").max() == 0.0


def test_hexapod_inverse_then_forward_kinematics_round_trip(hexapod):
    """Hold random poses inside the workspace: the actual pose settles on the command, and
    the FMU's actuator lengths equal numpy's inverse kinematics of its actual pose."""
    rng = np.random.default_rng(4)
    g = geometry(hexapod)
    l_min, l_max = hexapod.get("l_min", "l_max")
    poses = []
    while len(poses) < 12:
        pose = rng.uniform(-1, 1, 6) * [0.12, 0.12, 0.1, 0.15, 0.15, 0.15]
        lengths = hexapod_ik(pose, g)
        if lengths.min() > l_min + 0.01 and lengths.max() < l_max - 0.01:
            poses.append(pose)
    for pose in poses:
        res = hexapod.run(pose, 3.0)
        actual = np.array([res[n][-1] for n in POSE])
        assert np.abs(actual - pose).max() < 1e-9, pose
        assert np.abs(hexapod.legs(res)[:, -1] - hexapod_ik(actual, g)).max() < 1e-9
        assert hexapod.legs(res, "limit_time")[:, -1].max() == 0.0


@pytest.mark.parametrize("w, zeta", [(40.0, 1.0), (25.0, 0.7)])
def test_hexapod_small_step_follows_the_servo_response(hexapod, w, zeta):
    """A small step in all six DoFs (no limit reached): every actuator follows the step
    response of its second-order servo exactly, which also needs the pose to move through
    the right Jacobian (l_dot = J q_dot)."""
    step = np.array([1e-3, -1e-3, 1e-3, 1e-3, -1e-3, 1e-3])
    res = hexapod.run(step, 1.0, params={"servo_w": w, "servo_zeta": zeta})
    g = geometry(hexapod)
    l0 = hexapod_ik(np.zeros(6), g)
    delta = hexapod_ik(step, g) - l0
    expected = l0[:, None] + delta[:, None] * servo_step(res["t"], w, zeta)[None, :]
    assert np.abs(hexapod.legs(res) - expected).max() < 1e-6 * np.abs(delta).max()
    # settled within 2 % after six time constants 1/(zeta w) of the servo
    late = res["t"] > 6.0 / (zeta * w)
    assert np.abs(np.array([res[n] for n in POSE])[:, late] - step[:, None]).max() \
        < 0.02 * np.abs(step).max()


def test_hexapod_out_of_range_command_saturates_at_the_stroke(hexapod):
    l_min, l_max, margin = hexapod.get("l_min", "l_max", "limit_margin")
    res = hexapod.run([0.0, 0.0, 0.5, 0.0, 0.0, 0.0], 3.0)  # heave far beyond +0.19 m
    legs = hexapod.legs(res)
    assert np.isfinite(legs).all()
    assert legs.max() <= l_max + 1e-12
    assert np.abs(legs[:, -1] - l_max).max() < 1e-9
    # the pose ends where all six legs are at l_max: pure heave, z from the geometry
    g = geometry(hexapod)
    b, p = hexapod_joints(*g[:4])
    horizontal = np.hypot(*(p - b)[0, :2])
    assert res["z"][-1] == pytest.approx(np.sqrt(l_max**2 - horizontal**2) - g[4], abs=1e-9)
    # limit_time counts the time spent within the margin of the stroke end
    at_limit = legs >= l_max - margin
    expected = at_limit[:, :-1].sum(axis=1) * 0.01
    assert np.abs(hexapod.legs(res, "limit_time")[:, -1] - expected).max() <= 0.011
    assert hexapod.legs(res, "limit_time")[:, -1].min() > 2.0


def test_hexapod_command_far_outside_stays_finite_and_inside_the_stroke(hexapod):
    l_min, l_max = hexapod.get("l_min", "l_max")
    for cmd in ([10.0, -10.0, 10.0, 3.0, 3.0, 3.0], [0.0, 0.0, 0.0, 0.0, 0.6, 0.0]):
        res = hexapod.run(cmd, 3.0)
        legs = hexapod.legs(res)
        assert all(np.isfinite(res[n]).all() for n in hexapod.outputs)
        assert legs.max() <= l_max + 1e-12 and legs.min() >= l_min - 1e-12
    # pitch 0.6 rad: legs 3 and 6 stay inside the stroke, and their limit output says so
    limit = hexapod.legs(res, "limit_time")[:, -1]
    assert limit[[2, 5]].max() == 0.0 and limit[[0, 1, 3, 4]].min() > 2.0


def test_hexapod_velocity_and_acceleration_never_exceed_their_limits(hexapod):
    v_max, a_max = hexapod.get("v_max", "a_max")
    # a fast, large sinusoid: demands far more than v_max and a_max
    res = hexapod.run(lambda t: [0.0, 0.2 * np.sin(2 * np.pi * 1.5 * t), 0.0, 0.0,
                                 0.1 * np.sin(2 * np.pi * 1.5 * t), 0.0], 3.0)
    v = hexapod.legs(res, "v")
    assert np.abs(v).max() <= v_max * (1 + 1e-9)
    assert np.abs(v).max() > 0.99 * v_max  # the limit was actually reached
    assert np.abs(np.diff(hexapod.legs(res), axis=1)).max() / H <= v_max * (1 + 1e-9)
    assert np.abs(np.diff(v, axis=1)).max() / H <= a_max * (1 + 1e-9)


# ------------------------------------------------------------------ 3-DoF rig


def rig_ik(z, roll, pitch, rig: Platform) -> np.ndarray:
    """Vertical actuators: l_i = l_neutral + z + (Rx(pitch) Ry(roll) p_i)_z."""
    x_front, y_front, y_rear, l_neutral = rig.get("x_front", "y_front", "y_rear", "l_neutral")
    p = np.array([[-x_front, y_front, 0.0], [x_front, y_front, 0.0], [0.0, -y_rear, 0.0]])
    rot = body_to_inertial(roll, pitch, 0.0)
    return l_neutral + z + (p @ rot.T)[:, 2]


def test_rig_tracks_heave_roll_pitch_and_ignores_the_rest(rig):
    cmd = [0.1, -0.1, 0.03, 0.05, -0.06, 0.3]  # x, y, yaw commanded but not producible
    res = rig.run(cmd, 2.0)
    for name in ("x", "y", "yaw"):
        assert np.abs(res[name]).max() == 0.0
    for name, value in zip(("z", "roll", "pitch"), cmd[2:5], strict=True):
        assert res[name][-1] == pytest.approx(value, abs=1e-9)
    actual = [res[n][-1] for n in ("z", "roll", "pitch")]
    assert np.abs(rig.legs(res)[:, -1] - rig_ik(*actual, rig)).max() < 1e-12


def test_rig_neutral_and_servo_time_constant(rig):
    res = rig.run(np.zeros(6), 1.0)
    assert np.abs(rig.legs(res) - rig.get("l_neutral")[0]).max() < 1e-12
    w, zeta = rig.get("servo_w", "servo_zeta")
    assert 2 * zeta / w == pytest.approx(0.03)  # docs/domain.md: servo time constant ~0.03 s
    res = rig.run([0, 0, 2e-3, 0, 0, 0], 0.5)  # small heave step
    response = (rig.legs(res) - rig.get("l_neutral")[0]) / 2e-3
    assert np.abs(response - servo_step(res["t"], w, zeta)).max() < 1e-6


def test_rig_saturates_at_its_stroke_and_velocity(rig):
    l_neutral, stroke, v_max = rig.get("l_neutral", "stroke", "v_max")
    assert stroke / 2 == pytest.approx(0.1) and v_max == pytest.approx(0.28)
    res = rig.run([0, 0, 0, 0.5, 0, 0], 2.0)  # roll far beyond the rig's ~9.6 deg
    legs = rig.legs(res)
    assert legs[0, -1] == pytest.approx(l_neutral + stroke / 2, abs=1e-9)  # left up
    assert legs[1, -1] == pytest.approx(l_neutral - stroke / 2, abs=1e-9)  # right down
    assert legs[2, -1] == pytest.approx(l_neutral, abs=1e-9)
    x_front = rig.get("x_front")[0]
    assert res["roll"][-1] == pytest.approx(np.arcsin(stroke / 2 / x_front), abs=1e-9)
    limit = rig.legs(res, "limit_time")[:, -1]
    assert limit[0] > 1.0 and limit[1] > 1.0 and limit[2] == 0.0
    assert np.abs(rig.legs(res, "v")).max() <= v_max * (1 + 1e-9)


# ------------------------------------------------------------------ vendor-like hexapod


def test_vendor_like_limit_flag_is_set_exactly_while_a_leg_is_at_a_stroke_end():
    """motion_limit_active (the 0/1 flag a vendor FMU may offer) against the legs: 1 at the
    samples where some leg is within limit_margin of l_min or l_max, else 0."""
    vendor = Platform("MCAPlatforms.VendorLikeHexapod",
                      ("sway_sp_mm", "surge_sp_mm", "heave_sp_mm", "roll_sp_deg",
                       "pitch_sp_deg", "yaw_sp_deg"))
    l_min, l_max, margin = vendor.get("l_min", "l_max", "limit_margin")
    # pitch up far beyond the stroke for 1.5 s, then back to neutral
    res = vendor.run(lambda t: [0, 0, 0, 0, 35.0 if t < 1.5 else 0.0, 0], 3.0)
    legs = np.array([res[f"leg{i}_len_mm"] for i in range(1, 7)]) / 1000
    expected = ((legs >= l_max - margin) | (legs <= l_min + margin)).any(axis=0)
    np.testing.assert_array_equal(res["motion_limit_active"], expected.astype(float))
    assert 0.5 < expected.mean() * 3.0 < 1.5 and not expected[0] and not expected[-1]


# ------------------------------------------------------------------ leg-space formulation


def _busy_command(t):
    """All six DoFs moving, large enough to reach the velocity, acceleration and stroke
    limits now and then."""
    return [0.15 * np.sin(2.1 * t), 0.18 * np.sin(1.3 * t + 1), 0.12 * np.sin(2.9 * t + 2),
            0.25 * np.sin(1.7 * t + 3), 0.2 * np.sin(2.3 * t + 4), 0.3 * np.sin(0.9 * t + 5)]


@pytest.mark.parametrize("model, reference", [
    ("MCAPlatforms.Hexapod6DOF", "MCAPlatforms.Hexapod6DOFPoseSpace"),
    ("MCAPlatforms.Rig3DOF", "MCAPlatforms.Rig3DOFPoseSpace"),
])
def test_leg_space_platform_behaves_as_the_pose_space_reference(model, reference):
    """The leg-space models (actuator states, pose by Newton forward kinematics) against the
    reference that integrates J(q) der(q) = l_dot: the same poses, lengths, velocities and
    limit times over a run that reaches every limit, at 1 ms RK4 sub-steps."""
    new, ref = Platform(model), Platform(reference)
    assert new.outputs == ref.outputs
    params = {"solver_step_s": 1e-3}
    a, b = new.run(_busy_command, 6.0, params), ref.run(_busy_command, 6.0, params)
    legs = new.legs(a)
    l_min, l_max = new.get("l_min", "l_max")
    assert legs.max() > l_max - 1e-6 or legs.min() < l_min + 1e-6  # a stroke end reached
    assert new.legs(a, "limit_time")[:, -1].max() > 0.1
    for name in new.outputs:
        tol = 2e-3 if name.startswith("limit_time") else 1e-7
        assert np.abs(a[name] - b[name]).max() < tol, name


def test_hexapod_pose_is_the_forward_kinematics_of_its_legs_at_every_step(hexapod):
    """Newton's solution is converged at every output: numpy's inverse kinematics of the
    reported pose gives the reported actuator lengths."""
    res = hexapod.run(_busy_command, 3.0)
    g = geometry(hexapod)
    poses = np.array([res[n] for n in POSE]).T
    legs = hexapod.legs(res).T
    worst = max(np.abs(hexapod_ik(pose, g) - lengths).max()
                for pose, lengths in zip(poses, legs, strict=True))
    assert worst < 1e-10


def test_hexapod_reset_reproduces_a_run_exactly(hexapod):
    """The forward kinematics starts from the neutral pose after a reset (its warm start
    is part of the FMU's state), so a repeated run is bit-for-bit the same."""
    first = hexapod.run(_busy_command, 2.0)
    second = hexapod.run(_busy_command, 2.0)
    for name in hexapod.outputs:
        np.testing.assert_array_equal(first[name], second[name])


# ------------------------------------------------------------------ fewer operations per step

TUNED = {
    "ta_scale_x": 0.38774525599668913, "ta_scale_y": 0.13199251603962386,
    "thpf_wn_x": 6.232899103824542, "thpf_wn_y": 9.780631578891244,
    "lpf_wn_x": 33.996843747627835, "lpf_wn_y": 40.62799071730516,
    "tc_tilt_scale_x": 0.031878554819980434, "tc_tilt_scale_y": 1.4668520954389217,
}
"""A feasible set of the demo's genes (benchmarks/_setups.py TUNED: the best of a CMA-ES run
of configs/demo.toml), beside the washout's defaults, which reach the stroke ends."""


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:trace .* starts mid-manoeuvre")
@pytest.mark.parametrize("trace", ["lap_gt_car.csv", "aircraft_c172_turns_climb.csv"])
def test_default_builds_at_10_ms_keep_the_fitness_of_1_ms_rk4_sub_steps(trace, tmp_path):
    """The project's default builds (ClassicalWashout with the explicit midpoint rule, the
    hexapod with RK4, mdl_ode_pre once per sub-step, interpolated at the middle) at the 10 ms
    sub-steps of a tuning against RK4 builds at 1 ms sub-steps in both FMUs, with the demo's
    objective terms (workspace and false cues as constraints): the fitness within 1e-4
    relative (issue 26), the fidelity within 1e-4 too, the feasibility the same, for the
    washout's defaults and a tuned set."""
    from pathlib import Path

    from mcatune.builder import BuildOptions, build_fmu
    from mcatune.evaluation.cues import FalseCueSpec
    from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
    from mcatune.evaluation.workspace import WorkspaceSpec

    path = Path(__file__).parents[1] / "traces" / trace
    rk4 = {m: build_fmu(m, out_dir=tmp_path, options=BuildOptions(rk_order=4))
           for m in ("MCATune.ClassicalWashout", "MCAPlatforms.Hexapod6DOF")}
    default = {m: ensure_fmu(m) for m in rk4}

    def setup(fmus, step_s):
        return EvaluationSetup(
            washout_fmu=fmus["MCATune.ClassicalWashout"],
            platform_fmu=fmus["MCAPlatforms.Hexapod6DOF"], trace_path=path,
            washout_solver_step_s=step_s, platform_solver_step_s=step_s,
            workspace=WorkspaceSpec(mode="constraint", max_stroke_fraction=0.9),
            false_cues=FalseCueSpec(mode="constraint", allowed_s=0.25))

    with Evaluator(setup(rk4, 1e-3)) as ref_ev, Evaluator(setup(default, 1e-2)) as ev:
        for params in ({}, TUNED):
            ref, res = ref_ev.evaluate(params), ev.evaluate(params)
            assert abs(res.fitness - ref.fitness) <= 1e-4 * abs(ref.fitness)
            assert abs(res.fidelity - ref.fidelity) <= 1e-4 * abs(ref.fidelity)
            assert res.workspace_use.feasible == ref.workspace_use.feasible
            assert np.abs(res.actual_pose - ref.actual_pose).max() < 2e-3  # m or rad


def test_hexapod_forward_kinematics_converged_with_interpolated_commands(hexapod):
    """Driven as the evaluation drives it (the command's slope set every step, so the
    inverse kinematics is interpolated at the middle of each sub-step and the step's start
    reuses the previous end), the pose still is the forward kinematics of the legs at every
    step, and the run follows the held-command one closely."""
    from mcatune.fmu.instance import FmuInstance
    from mcatune.fmu.master import run_single

    t = np.arange(0.0, 3.0 + H / 2, H)
    cmd = np.array([_busy_command(x) for x in t])
    with FmuInstance(ensure_fmu("MCAPlatforms.Hexapod6DOF")) as inst:
        assert inst.can_interpolate_inputs
        inst.reset_and_initialize({"solver_step_s": H}, dict(zip(CMD, cmd[0], strict=True)))
        names = [*POSE, *(f"l_{i}" for i in range(1, 7))]
        out = run_single(inst, t, cmd, CMD, names)
    g = geometry(hexapod)
    worst = max(np.abs(hexapod_ik(row[:6], g) - row[6:]).max() for row in out)
    assert worst < 1e-10
    assert np.ptp(out[:, 5]) > 0.3  # yaw moved


# ------------------------------------------------------------------ the chord iterations

def _ik_residual(out: np.ndarray, g) -> np.ndarray:
    """Per row of (pose, six lengths): the largest |IK(pose) - length| (numpy)."""
    return np.array([np.abs(hexapod_ik(row[:6], g) - row[6:12]).max() for row in out])


def _drive_hexapod(cmd: np.ndarray, t: np.ndarray, params: dict | None = None) -> np.ndarray:
    """The hexapod driven as the evaluation drives it (commands interpolated in each step);
    rows of (pose, six lengths)."""
    from mcatune.fmu.instance import FmuInstance
    from mcatune.fmu.master import run_single

    with FmuInstance(ensure_fmu("MCAPlatforms.Hexapod6DOF")) as inst:
        inst.reset_and_initialize({"solver_step_s": H, **(params or {})},
                                  dict(zip(CMD, cmd[0], strict=True)))
        return run_single(inst, t, cmd, CMD, [*POSE, *(f"l_{i}" for i in range(1, 7))])


def test_hexapod_forward_kinematics_converged_with_jumping_commands(hexapod):
    """The shell keeps the loop's Jacobian from solve to solve (chord iterations) and stops
    on the residual at the current pose alone. Commands that jump between far corners of
    the workspace every 0.25 s (the servos at their velocity and acceleration limits, the
    legs on their end stops, a pose that moves fast for the kept Jacobian), then the same
    with another geometry on the same instance: the reported pose is the forward kinematics
    of the reported lengths (numpy's inverse kinematics) within 1e-10 at every step."""
    rng = np.random.default_rng(26)
    t = np.arange(0.0, 6.0 + H / 2, H)
    corners = rng.uniform(-1, 1, (24, 6)) * np.array([0.3, 0.3, 0.25, 0.4, 0.4, 0.5])
    cmd = corners[np.minimum((t / 0.25).astype(int), len(corners) - 1)]
    out = _drive_hexapod(cmd, t)
    assert np.ptp(out[:, 3:6], axis=0).min() > 0.2  # every angle swept
    dl = np.abs(np.diff(out[:, 6:12], axis=0)).max()
    assert dl > 0.2 * 0.25 * H  # legs moving at a good part of v_max in some step
    assert _ik_residual(out, geometry(hexapod)).max() < 1e-10
    other = {"r_top": 0.7, "h_neutral": 0.9}
    out2 = _drive_hexapod(cmd, t, other)
    g2 = (1.0, 0.7, 0.2617993877991494, 0.08726646259971647, 0.9)
    assert _ik_residual(out2, g2).max() < 1e-10
    assert np.abs(out2[:, :6] - out[:, :6]).max() > 1e-3  # the geometry did change the run


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:trace .* starts mid-manoeuvre")
@pytest.mark.parametrize("trace", ["lap_gt_car.csv", "aircraft_c172_turns_climb.csv"])
def test_hexapod_forward_kinematics_converged_on_the_bundled_traces(hexapod, trace):
    """The washout's commands of a bundled trace (its defaults, which drive the legs onto
    their end stops, and a tuned set), 10 ms steps: the pose is the forward kinematics of
    the lengths within 1e-10 at every step."""
    from pathlib import Path

    from mcatune.conventions import MOTION
    from mcatune.fmu.instance import FmuInstance
    from mcatune.fmu.master import run_single
    from mcatune.signals.traces import load_trace

    tr = load_trace(Path(__file__).parents[1] / "traces" / trace)
    t = tr.time_s - tr.time_s[0]
    g = geometry(hexapod)
    for params in ({}, TUNED):
        with FmuInstance(ensure_fmu("MCATune.ClassicalWashout")) as inst:
            inst.reset_and_initialize({"solver_step_s": H, **params},
                                      dict(zip(MOTION, tr.motion[0], strict=True)))
            cmd = run_single(inst, t, tr.motion, MOTION, list(POSE))
        out = _drive_hexapod(cmd, t)
        assert _ik_residual(out, g).max() < 1e-10
