"""OMCT-style frequency checks: Bode data against closed forms, the linear model (path a)
against sinusoidal runs through the real washout FMU and a servo platform FMU (path b),
criteria, penalty, Sinacori fidelity, figure and text."""

from __future__ import annotations

import io
import math
from pathlib import Path

import control
import numpy as np
import pandas as pd
import pytest

from mcatune.builder import build_fmu, ensure_fmu
from mcatune.conventions import G
from mcatune.errors import ConfigError
from mcatune.frequency import (
    OMCT_FREQUENCIES_RAD_S,
    OmctResult,
    bode_data,
    bode_text,
    check,
    criteria_penalty,
    fit_sine,
    load_criteria,
    omct_fmu,
    omct_frame,
    omct_model,
    omct_responses,
    plot_omct,
    sinacori_fidelity,
    washout_defaults,
    washout_linear_model,
)
from mcatune.frequency.criteria import sinacori_class
from mcatune.frequency.sine_runs import SmallSignal

W = OMCT_FREQUENCIES_RAD_S
SERVO_W, SERVO_ZETA = 20.0, 0.7

# A tuned-looking set away from the defaults (every filter active, limits generous).
TUNED = {
    "ta_scale_x": 0.6, "ta_scale_y": 0.7, "ra_scale_x": 0.8, "ra_scale_y": 0.6,
    "thpf_wn_x": 1.5, "thpf_wn_y": 1.2, "thpf_zeta_y": 0.8, "thpf_wb_y": 0.2,
    "rhpf_wn_x": 0.3, "rhpf_wn_y": 0.6, "lpf_wn_x": 5.0, "lpf_wn_y": 4.0, "lpf_zeta_y": 0.9,
    "rl_rate_limit_x": 0.1, "rl_rate_limit_y": 0.1,
}


@pytest.fixture(scope="module")
def washout_fmu() -> Path:
    return ensure_fmu("MCATune.ClassicalWashout")


@pytest.fixture(scope="module")
def defaults(washout_fmu) -> dict[str, float]:
    return washout_defaults(washout_fmu)


def _servo_platform_source() -> str:
    """A contract-conforming platform: each pose DoF follows its command through
    w^2/(s^2 + 2 zeta w s + w^2), the command clamped to +-stroke; written without arrays or
    for-loops (the exporter handles those badly, see the report)."""
    dofs = ("x", "y", "z", "roll", "pitch", "yaw")
    lines = [
        'package OmctTestPlatforms "platforms for tests/test_frequency.py"',
        '  model ServoPlatform "per-DoF second-order servo with a command clamp"',
        f'    parameter Real servo_w(unit = "rad/s", min = 1, max = 500) = {SERVO_W};',
        f"    parameter Real servo_zeta(min = 0.1, max = 3) = {SERVO_ZETA};",
        "    parameter Real stroke(min = 1e-6, max = 10) = 1.0;",
    ]
    for i, n in enumerate(dofs, 1):
        lines += [
            f"    input Real cmd_{n};",
            f"    output Real {n}(start = 0, fixed = true);",
            f"    output Real l_{i};",
            f"    output Real v_{i}(start = 0, fixed = true);",
            f"    output Real limit_time_{i}(start = 0, fixed = true);",
        ]
    lines.append("  equation")
    for i, n in enumerate(dofs, 1):
        lines += [
            f"    der({n}) = v_{i};",
            f"    der(v_{i}) = servo_w^2*(min(max(cmd_{n}, -stroke), stroke) - {n})"
            f" - 2*servo_zeta*servo_w*v_{i};",
            f"    der(limit_time_{i}) = if abs(cmd_{n}) >= stroke then 1 else 0;",
            f"    l_{i} = {n};",
        ]
    lines += ["  end ServoPlatform;", "end OmctTestPlatforms;", ""]
    return "\n".join(lines)


@pytest.fixture(scope="module")
def servo_fmu(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("omct_platform")
    (root / "OmctTestPlatforms").mkdir()
    (root / "OmctTestPlatforms" / "package.mo").write_text(_servo_platform_source())
    return build_fmu("OmctTestPlatforms.ServoPlatform", root, root)


def _servo(w: np.ndarray) -> np.ndarray:
    s = 1j * np.asarray(w)
    return SERVO_W**2 / (s * s + 2 * SERVO_ZETA * SERVO_W * s + SERVO_W**2)


def _phase_diff(a, b) -> np.ndarray:
    return (np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0


# -- path a: Bode data and the linear model -----------------------------------------------


def test_bode_data_first_and_second_order_high_pass_match_closed_forms():
    w0, zeta = 0.7, 0.6
    s = control.tf("s")
    g1, p1 = bode_data(s / (s + w0), W)
    np.testing.assert_allclose(g1, W / np.sqrt(W**2 + w0**2), rtol=1e-12)
    np.testing.assert_allclose(p1, 90.0 - np.degrees(np.arctan(W / w0)), atol=1e-9)
    g2, p2 = bode_data(s**2 / (s**2 + 2 * zeta * w0 * s + w0**2), W)
    np.testing.assert_allclose(g2, W**2 / np.abs(w0**2 - W**2 + 2j * zeta * w0 * W), rtol=1e-12)
    expected = 180.0 - np.degrees(np.arctan2(2 * zeta * w0 * W, w0**2 - W**2))
    np.testing.assert_allclose(p2, expected, atol=1e-9)
    # natural phase of a negative low-pass starts at +180 deg and falls continuously
    g3, p3 = bode_data(-3.0 / (s + 1.0), np.array([1e-3, 1.0, 100.0]))
    np.testing.assert_allclose(g3, 3 / np.sqrt(1 + np.array([1e-6, 1.0, 1e4])), rtol=1e-12)
    np.testing.assert_allclose(p3, 180.0 - np.degrees(np.arctan([1e-3, 1.0, 100.0])), atol=1e-9)


def test_model_dc_gains_follow_tilt_signs_and_scales(defaults):
    sys = washout_linear_model(TUNED, defaults=defaults)
    w_dc = np.array([1e-4])  # far below every pole: the DC gain to within 1e-3
    h = {k: complex(v[0]) for k, v in omct_responses(sys, w_dc).items()}
    # A sustained force is delivered by the tilt alone: felt gain = TA scale, tilt = scale/G,
    # pitch = +asin(f_y/g), roll = -asin(f_x/g) (docs/conventions.md).
    assert h["surge"] == pytest.approx(TUNED["ta_scale_y"], rel=1e-3)
    assert h["sway"] == pytest.approx(TUNED["ta_scale_x"], rel=1e-3)
    assert h["surge_to_pitch"] == pytest.approx(TUNED["ta_scale_y"] / G, rel=1e-3)
    assert h["sway_to_roll"] == pytest.approx(-TUNED["ta_scale_x"] / G, rel=1e-3)
    # rotations are washed out; at high frequency the rotation gain tends to the RA scale
    assert abs(h["pitch"]) < 1e-6
    g, _ = bode_data(control.ss(sys.A, sys.B[:, [3]], sys.C[[4], :], sys.D[[4], [3]]), [1e4])
    assert g[0] * 1e4 == pytest.approx(TUNED["ra_scale_x"], rel=1e-3)  # w_x -> pitch: k/s


def test_head_offset_adds_the_lever_arm_of_the_angular_acceleration(defaults):
    r_z = 0.9
    sys = washout_linear_model(TUNED, defaults=defaults)
    h0 = omct_responses(sys, W, tests=["pitch", "pitch_to_surge"])
    hr = omct_responses(sys, W, tests=["pitch_to_surge"], head_offset_m=(0, 0, r_z))
    s = 1j * W
    # head above the pivot: a nose-up angular acceleration moves it backwards, f_y -= r_z alpha
    np.testing.assert_allclose(hr["pitch_to_surge"] - h0["pitch_to_surge"],
                               -r_z * s**2 * h0["pitch"], rtol=1e-9, atol=1e-12)


# -- path b: sinusoidal runs through the FMUs ---------------------------------------------


def test_fit_sine_recovers_phasor_with_offset_and_trend():
    t = np.arange(0, 4 * math.pi, 0.01)
    y = 0.7 * np.cos(2.0 * t + 0.4) + 3.0 - 0.05 * t
    ph, res = fit_sine(t, y, 2.0)
    assert abs(ph - 0.7 * np.exp(0.4j)) < 1e-10
    assert res < 1e-9


@pytest.mark.slow
def test_washout_fmu_alone_matches_the_model(washout_fmu):
    tests = ["pitch", "surge", "pitch_to_surge", "sway_to_roll"]
    res = omct_fmu(TUNED, washout_fmu, tests=tests)
    df = res.points
    assert len(df) == len(tests) * len(W)
    np.testing.assert_allclose(df["gain"], df["gain_model"], rtol=0.01)
    assert np.max(np.abs(_phase_diff(df["phase_deg"], df["phase_model_deg"]))) < 2.0
    assert (df["cause"] == "none").all(), df.loc[df["cause"] != "none", ["test", "cause"]]
    # the small-signal rule kept the tilt rate below half its limit
    assert (df["amplitude"] > 0).all()


@pytest.mark.slow
def test_head_offset_through_the_fmu_matches_the_model(washout_fmu):
    w = np.array([0.398, 2.512, 10.0])
    head = (0.1, 0.2, 0.9)
    res = omct_fmu(TUNED, washout_fmu, head_offset_m=head, tests=["pitch_to_surge", "sway"],
                   frequencies_rad_s=w)
    df = res.points
    np.testing.assert_allclose(df["gain"], df["gain_model"], rtol=0.01)
    assert np.max(np.abs(_phase_diff(df["phase_deg"], df["phase_model_deg"]))) < 2.0


@pytest.mark.slow
def test_platform_dynamics_are_named_as_the_cause(washout_fmu, servo_fmu):
    res = omct_fmu(TUNED, washout_fmu, servo_fmu, tests=["pitch", "sway"])
    df = res.points
    p = _servo(df["frequency_rad_s"].to_numpy())
    # washout + servo platform = model x servo (linear, every pose DoF through the same servo)
    np.testing.assert_allclose(df["gain"], df["gain_model"] * np.abs(p), rtol=0.01)
    expected_phase = df["phase_model_deg"] + np.degrees(np.angle(p))
    assert np.max(np.abs(_phase_diff(df["phase_deg"], expected_phase))) < 2.0
    # the washout's own commanded motion still agrees with the model
    np.testing.assert_allclose(df["gain_washout"], df["gain_model"], rtol=0.01)
    lag = -np.degrees(np.angle(p))
    assert (df.loc[lag > 4.0, "cause"] == "platform dynamics").all()
    assert (df.loc[lag < 1.0, "cause"] == "none").all()
    assert (df.loc[lag > 4.0, "agrees_model"] == False).all()  # noqa: E712
    assert "platform dynamics" in bode_text(res)


@pytest.mark.slow
def test_limits_are_named_as_the_cause(washout_fmu, servo_fmu):
    # platform: a 0.005 rad clamp; the commanded pitch is 0.001 rad at 0.1 rad/s, 0.02 at 1
    res = omct_fmu(None, washout_fmu, servo_fmu, tests=["pitch"],
                   frequencies_rad_s=[0.1, 1.0], platform_parameters={"stroke": 0.005})
    causes = list(res.points["cause"])
    assert causes[0] in ("none", "platform dynamics")
    assert causes[1].startswith("limit") and "platform actuator" in causes[1]
    # washout: amplitude chosen for 4x the tilt-rate limit
    res = omct_fmu({"rl_rate_limit_y": 0.01}, washout_fmu, tests=["surge_to_pitch"],
                   frequencies_rad_s=[1.0], small=SmallSignal(limit_fraction=4.0))
    cause = res.points["cause"].iloc[0]
    assert cause.startswith("limit") and "tilt_pitch rate limit" in cause


# -- criteria, penalty, fidelity, presentation --------------------------------------------


def test_default_criteria_are_marked_approximate():
    crit = load_criteria()
    assert crit.approximate
    assert "not public" in crit.note
    assert set(crit.ranges) == {
        "pitch", "roll", "yaw", "surge", "sway", "heave", "pitch_to_surge", "roll_to_sway",
        "surge_to_pitch", "sway_to_roll",
    }
    text = bode_text(omct_model(tests=["pitch"]), crit)
    assert "APPROXIMATE" in text


def test_parameter_set_outside_a_range_is_reported_out(defaults):
    crit = load_criteria()
    ok = omct_model(tests=["pitch"], defaults=defaults)
    assert check(ok, crit)["in_range"].all()
    assert criteria_penalty(ok, crit) == 0.0
    bad = omct_model({"ra_scale_x": 0.1}, tests=["pitch"], defaults=defaults)
    chk = check(bad, crit)
    hi = chk[chk["frequency_rad_s"] >= 2.5]
    assert not hi["in_range"].any()
    # documented distance: relative gain shortfall (phases are in range here)
    np.testing.assert_allclose(hi["distance"], (hi["gain_min"] - hi["gain"]) / hi["gain_min"])
    assert criteria_penalty(bad, crit) == pytest.approx(chk["distance"].sum())
    assert criteria_penalty(bad, crit) > 0
    frame = omct_frame(bad, crit)
    assert list(frame.columns[:7]) == ["test", "number", "label", "unit", "frequency_rad_s",
                                       "gain", "phase_deg"]
    assert (frame["in_range"] == chk["in_range"]).all()
    assert "OUT" in bode_text(bad, crit)
    assert omct_frame(bad)["in_range"].isna().all()


def _random_set(seed: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    p = {}
    for ax in "xyz":
        p[f"ta_scale_{ax}"], p[f"ra_scale_{ax}"] = rng.uniform(0.1, 1.0, 2)
        p[f"thpf_wn_{ax}"], p[f"rhpf_wn_{ax}"] = rng.uniform(0.3, 5.0), rng.uniform(0.1, 3.0)
        p[f"thpf_zeta_{ax}"], p[f"rhpf_zeta_{ax}"] = rng.uniform(0.3, 1.5, 2)
    for ax in "xy":
        p[f"lpf_wn_{ax}"], p[f"lpf_zeta_{ax}"] = rng.uniform(1.0, 20.0), rng.uniform(0.3, 1.5)
    return p


def test_the_evaluations_omct_penalty_is_the_reports(defaults, tmp_path):
    """OmctPenalty (the evaluation's penalty: no tables, no curves, tests without a range
    left out, responses up to the highest OMCT frequency) is criteria_penalty of omct_model
    (what the report shows) within 1e-12, for the defaults, a tuned set and random sets,
    the shipped criteria and a file that bounds two tests only, with a head offset and
    the gravity tilt too; and omct_penalty keeps one per criteria and defaults."""
    from mcatune.frequency import OmctPenalty, omct_penalty

    f = tmp_path / "two.toml"
    f.write_text('[criteria]\napproximate = true\nreference = "hand-made"\n'
                 '[tests.pitch]\nfrequencies_rad_s = [0.1, 10.0]\n'
                 "gain_min = [0.5, 0.8]\ngain_max = [1.0, 1.0]\n"
                 "phase_min_deg = [nan, -10.0]\nphase_max_deg = [nan, 10.0]\n"
                 '[tests.surge]\nfrequencies_rad_s = [1.0]\ngain_min = [0.9]\n')
    sets = [{}, TUNED, _random_set(1), _random_set(2), _random_set(3)]
    for crit in (load_criteria(), load_criteria(f)):
        for kw in ({}, {"head_offset_m": (0.1, -0.2, 0.9), "gravity_in_rotation_tests": True}):
            penalty = OmctPenalty(crit, defaults=defaults, **kw)
            for params in sets:
                want = criteria_penalty(omct_model(params, defaults=defaults, **kw), crit)
                got = penalty(params)
                assert want > 0
                assert got == pytest.approx(want, rel=1e-12, abs=1e-12), (params, kw)
    crit = load_criteria()
    assert omct_penalty(TUNED, crit, defaults=defaults) == pytest.approx(
        criteria_penalty(omct_model(TUNED, defaults=defaults), crit), rel=1e-12)
    inside = criteria_penalty(omct_model({}, tests=["pitch"], defaults=defaults), crit)
    assert inside == 0.0 and OmctPenalty(crit, defaults=defaults, tests=["pitch"])({}) == 0.0
    from mcatune.frequency import felt_responses

    sys_ = washout_linear_model(TUNED, defaults=defaults)
    full = felt_responses(sys_, W, (0.1, -0.2, 0.9))
    part = felt_responses(sys_, W, (0.1, -0.2, 0.9), channels=["f_x->f_x", "w_y->f_z",
                                                               "w_z->w_z"])
    assert sorted(part) == ["f_x->f_x", "w_y->f_z", "w_z->w_z"] and len(full) == 36
    for k, v in part.items():
        np.testing.assert_array_equal(v, full[k])


def test_criteria_file_interpolates_in_log_frequency_and_checks_its_input(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text(
        '[criteria]\nname = "mine"\napproximate = false\nreference = "hand-made"\n'
        '[tests.pitch]\nfrequencies_rad_s = [0.1, 10.0]\n'
        "gain_min = [0.0, 0.4]\ngain_max = [1.0, 1.0]\n"
        "phase_min_deg = [nan, -30.0]\nphase_max_deg = [nan, 30.0]\n"
    )
    crit = load_criteria(f)
    assert not crit.approximate
    b = crit.bounds("pitch", np.array([1.0, 10.0, 20.0]))
    np.testing.assert_allclose(b["gain_min"], [0.2, 0.4, np.nan])  # halfway in log(w)
    assert np.isnan(b["phase_min_deg"][0]) and b["phase_min_deg"][1] == -30.0
    # a phase of 350 deg is -10 deg on the branch closest to [-30, 30]
    pts = pd.DataFrame({"test": "pitch", "number": 1, "label": "p", "unit": "1",
                        "frequency_rad_s": [10.0, 10.0], "gain": [0.5, 0.5],
                        "phase_deg": [350.0, 60.0]})
    chk = check(OmctResult(pts, "hand-made", {}), crit)
    assert list(chk["in_range"]) == [True, False]
    assert chk["distance"].iloc[1] == pytest.approx(30.0 / 90.0)
    head = '[criteria]\napproximate = true\nreference = "hand-made"\n'
    f.write_text(head + '[tests.pitchy]\nfrequencies_rad_s = [1.0]\ngain_min = [0.1]\n')
    with pytest.raises(ConfigError, match="unknown OMCT test"):
        load_criteria(f)
    f.write_text(head
                 + '[tests.pitch]\nfrequencies_rad_s = [1.0]\ngain_min = [2.0]\ngain_max = [1]\n')
    with pytest.raises(ConfigError, match="gain_min > gain_max"):
        load_criteria(f)


def test_sinacori_bands():
    assert sinacori_class(0.9, 5.0) == "high"
    assert sinacori_class(0.9, 20.0) == "medium"
    assert sinacori_class(0.5, 5.0) == "medium"
    assert sinacori_class(0.3, 5.0) == "low"
    assert sinacori_class(0.9, 40.0) == "low"
    pts = pd.DataFrame({
        "test": ["pitch", "roll", "surge"], "number": [1, 2, 4], "label": "", "unit": "1",
        "frequency_rad_s": [1.0, 1.0, 1.0], "gain": [0.95, 0.6, 0.95],
        "phase_deg": [355.0, -20.0, 45.0],
    })
    assert sinacori_fidelity(OmctResult(pts, "hand-made", {})) == {
        "pitch": "high", "roll": "medium", "surge": "low"}


@pytest.mark.slow
def test_plot_marks_points_in_and_out(defaults):
    crit = load_criteria()
    res = omct_model({"ra_scale_x": 0.1}, tests=["pitch", "surge", "heave"], defaults=defaults)
    fig = plot_omct(res, crit)
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == 6
    n_out = int((check(res, crit)["in_range"] == False).sum())  # noqa: E712
    n_x = sum(len(line.get_xdata()) for ax in visible[:3] for line in ax.get_lines()
              if line.get_marker() == "x")
    assert n_out > 0 and n_x == n_out
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    assert buf.getvalue()[:8] == b"\x89PNG\r\n\x1a\n"


# -- the platform binding: a 3-DoF mapping, offsets ---------------------------------------

RIG3_MAPPING = """
[platform]
name = "Rig3DOF driven in z, roll and pitch only"
actuators = 3
dofs = ["z", "roll", "pitch"]

[inputs]
cmd_z = {cmd_z}
cmd_roll = "cmd_roll"
cmd_pitch = "cmd_pitch"

[outputs]
z = {z}
roll = "roll"
pitch = "pitch"

[actuators]
l = "l_{{i}}"
v = "v_{{i}}"
limit_time = "limit_time_{{i}}"
"""


@pytest.mark.slow
def test_a_three_dof_mapping_with_offsets_drives_the_rig_through_the_binding(washout_fmu,
                                                                             tmp_path):
    """omct_fmu sends only the mapping's commanded DoFs with its offsets. The rig's legs are
    vertical, so its kinematics do not change with heave: a heave offset (on the command
    and, the same, on the feedback) moves the operating point 2 cm up and leaves every
    small-signal gain and phase unchanged; the identity mapping (all six DoFs, the rig
    ignores x, y, yaw) gives the same numbers as the three-DoF one."""
    rig = ensure_fmu("MCAPlatforms.Rig3DOF")
    plain = tmp_path / "rig3.toml"
    plain.write_text(RIG3_MAPPING.format(cmd_z='"cmd_z"', z='"z"'))
    shifted = tmp_path / "rig3_offset.toml"
    shifted.write_text(RIG3_MAPPING.format(cmd_z='{ name = "cmd_z", offset = 0.02 }',
                                           z='{ name = "z", offset = 0.02 }'))
    kw = dict(tests=["heave", "pitch", "surge"], frequencies_rad_s=[0.631, 2.512])
    runs = {name: omct_fmu(TUNED, washout_fmu, rig, platform_mapping=m, **kw).points
            for name, m in (("plain", plain), ("offset", shifted), ("identity", None))}
    a, b, c = runs["plain"], runs["offset"], runs["identity"]
    np.testing.assert_allclose(b["gain"], a["gain"], rtol=1e-6)
    np.testing.assert_allclose(b["phase_deg"], a["phase_deg"], atol=1e-4)
    np.testing.assert_allclose(c["gain"], a["gain"], rtol=1e-12)
    # heave and pitch are produced: the rig's fast servo keeps them within 1 % of the model
    hp = a[a["test"] != "surge"]
    np.testing.assert_allclose(hp["gain"], hp["gain_model"], rtol=0.01)
    # surge needs y, which the rig lacks: named as the cause where it matters
    surge = a[a["test"] == "surge"]
    assert (surge["cause"] == "platform lacks y").any(), surge["cause"].tolist()


@pytest.mark.slow
def test_the_same_three_dof_mapping_with_offsets_through_evaluate_and_inspect(tmp_path):
    """The mapping of the test above through evaluate() and inspect: through
    evaluate() the heave offset on command and feedback cancels (the same actual pose as
    without it once the rig has settled on its offset neutral), and inspect, which steps the
    binary with the same mapping's scales and offsets, passes the plain mapping and names
    the offset one's start off its neutral."""
    from mcatune.evaluation.evaluate import evaluate
    from mcatune.fmu.inspection import inspect_platform
    from mcatune.fmu.mapping import load_mapping
    from mcatune.signals.traces import save_trace, trace_from_arrays

    rig = ensure_fmu("MCAPlatforms.Rig3DOF")
    washout = ensure_fmu("MCATune.ClassicalWashout")
    plain = tmp_path / "rig3.toml"
    plain.write_text(RIG3_MAPPING.format(cmd_z='"cmd_z"', z='"z"'))
    shifted = tmp_path / "rig3_offset.toml"
    shifted.write_text(RIG3_MAPPING.format(cmd_z='{ name = "cmd_z", offset = 0.02 }',
                                           z='{ name = "z", offset = 0.02 }'))
    t = np.arange(601) * 0.01
    motion = np.zeros((t.size, 6))
    motion[:, 2] = 9.80665 + 1.0 * np.sin(1.3 * t) * np.clip(t / 1.0, 0, 1)
    motion[:, 3] = 0.05 * np.sin(0.9 * t) * np.clip(t / 1.0, 0, 1)
    trace = save_trace(trace_from_arrays(t, motion, "heave_roll"), tmp_path / "hr.csv")
    a = evaluate({}, trace, washout, rig, platform_mapping=plain)
    b = evaluate({}, trace, washout, rig, platform_mapping=shifted)
    assert np.max(np.abs(a.actual_pose[:, 2])) > 1e-3  # the heave channel moves
    # The rig's own state starts at its z = 0, which this mapping calls 2 cm below neutral:
    # it reads -0.02 at t = 0, its servo pulls it onto the commanded neutral, and from then
    # on the offset cancels exactly.
    assert b.actual_pose[0, 2] == pytest.approx(-0.02, abs=1e-12)
    settled = t >= 0.5
    np.testing.assert_allclose(b.actual_pose[settled], a.actual_pose[settled], atol=1e-9)
    _, problems = inspect_platform(rig, load_mapping(plain))
    assert problems == [], problems
    # inspect sees the same start transient and names it: this rig does not sit at the
    # neutral this mapping declares
    _, problems = inspect_platform(rig, load_mapping(shifted))
    assert len(problems) == 1 and "at rest (neutral commanded) z moves to 20 mm" in problems[0]


@pytest.mark.parametrize("old, new, message", [
    ("gain_min      = [0.0, 0.0, 0.0, 0.05", 'gain_min      = ["a", 0.0, 0.0, 0.05',
     "[tests.pitch] gain_min[0]: expected a number (nan for no bound), got 'a'"),
    ("approximate = true", 'approximate = "maybe"',
     "[criteria] approximate: expected true or false, got 'maybe'"),
    ("[tests.pitch]", "[tests.pitch]\ncolour = 1", "[tests.pitch] colour: unknown key"),
])
def test_a_criteria_file_with_a_wrong_type_is_one_line(tmp_path, old, new, message):
    """The criteria TOML is checked by its schema: a wrong type or an unknown key is one
    ConfigError naming the file, the table, the key (and index) and the value."""
    from mcatune.frequency.criteria import DEFAULT_CRITERIA_PATH

    text = DEFAULT_CRITERIA_PATH.read_text()
    assert old in text
    path = tmp_path / "c.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(ConfigError) as exc:
        load_criteria(path)
    assert str(exc.value) == f"{path}: {message}"
