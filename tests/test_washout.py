"""The classical washout, through its built FMU (MCATune.ClassicalWashout, run by fmpy), against
analytic steady states, the conventions of docs/conventions.md and the hand-written
transfer functions of tests/washout_reference.py."""

from __future__ import annotations

import shutil
from pathlib import Path

import control
import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from washout_reference import CHANNELS, washout_transfer_functions

from mcatune.builder import ensure_fmu
from mcatune.conventions import (
    ANGULAR_VELOCITY,
    MOTION,
    SPECIFIC_FORCE,
    G,
    body_rates_to_euler_rates,
    body_to_inertial,
    gravity_in_body,
)
from mcatune.frequency import washout_defaults

H = 0.01  # communication step, s
OUTPUTS = ("x", "y", "z", "roll", "pitch", "yaw", "a_x", "a_y", "a_z", "tilt_roll", "tilt_pitch")

TABLE1 = (
    [f"ta_scale_{a}" for a in "xyz"]
    + [f"ra_scale_{a}" for a in "xyz"]
    + [f"thpf_{n}_{a}" for n in ("wn", "gain", "zeta") for a in "xyz"]
    + [f"rhpf_{n}_{a}" for n in ("wn", "gain", "zeta") for a in "xyz"]
    + [f"tc_tilt_{n}_{a}" for n in ("limit", "scale") for a in "xy"]
    + [f"rl_rate_limit_{a}" for a in "xy"]
    + [f"lpf_{n}_{a}" for n in ("wn", "gain", "zeta") for a in "xy"]
)


class Fmu:
    """One FMU instance, reset per run; inputs held over each communication step."""

    def __init__(self, path: Path) -> None:
        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.outputs = [v.name for v in self.md.modelVariables if v.causality == "output"]
        self.inputs = [v.name for v in self.md.modelVariables if v.causality == "input"]
        self._dir = extract(str(path))
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self._dir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName="test",
        )
        self.fmu.instantiate()
        self._fresh = True

    def run(self, u: dict[str, np.ndarray], params: dict[str, float] | None = None,
            rest: dict[str, float] | None = None) -> dict[str, np.ndarray]:
        """Outputs at t = k H, k = 0..n, for inputs u[k] held on [k H, (k+1) H); inputs not in
        ``u`` take their ``rest`` value."""
        f = self.fmu
        if not self._fresh:
            f.reset()
        self._fresh = False
        f.setupExperiment(startTime=0.0)
        if params:
            f.setReal([self.vr[k] for k in params], [float(v) for v in params.values()])
        f.enterInitializationMode()
        f.exitInitializationMode()
        n = len(next(iter(u.values())))
        rest = rest or {}
        u_all = np.array([u[k] if k in u else np.full(n, rest.get(k, 0.0)) for k in self.inputs])
        in_vr = [self.vr[k] for k in self.inputs]
        out_vr = [self.vr[k] for k in self.outputs]
        y = np.empty((n + 1, len(out_vr)))
        f.setReal(in_vr, list(u_all[:, 0]))
        y[0] = f.getReal(out_vr)
        for k in range(n):
            f.setReal(in_vr, list(u_all[:, k]))
            f.doStep(currentCommunicationPoint=k * H, communicationStepSize=H)
            y[k + 1] = f.getReal(out_vr)
        return {name: y[:, i] for i, name in enumerate(self.outputs)}

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self._dir, ignore_errors=True)


REST = {"f_z": G}


@pytest.fixture(scope="module")
def fmu_path() -> Path:
    return ensure_fmu("MCATune.ClassicalWashout")


@pytest.fixture(scope="module")
def washout(fmu_path):
    w = Fmu(fmu_path)
    yield w
    w.close()


@pytest.fixture(scope="module")
def defaults(fmu_path) -> dict[str, float]:
    return washout_defaults(fmu_path)


def run(washout: Fmu, t_end: float, u: dict[str, np.ndarray] | None = None, **params):
    n = int(round(t_end / H))
    u = u or {"f_z": np.full(n, G)}
    return washout.run(u, params, rest=REST)


def step(n: int, value: float) -> np.ndarray:
    return np.full(n, value)


# ---------------------------------------------------------------- declarations


def test_table1_parameters_are_tunable_with_bounds_units_descriptions(fmu_path):
    md = read_model_description(str(fmu_path))
    par = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    genes = TABLE1 + [f"thpf_wb_{a}" for a in "xyz"]
    assert len(TABLE1) == 36
    assert set(genes) <= set(par)
    # the only other free parameters: the tracker constant and the exporter's RK4 step
    assert set(par) - set(genes) == {"tilt_track_T", "solver_step_s"}
    # numerical settings are exported as fixed, so the tuner never takes them for genes
    assert par["tilt_track_T"].variability == "fixed"
    assert par["solver_step_s"].variability == "fixed"
    for name in genes + ["tilt_track_T"]:
        v = par[name]
        assert v.variability == ("fixed" if name == "tilt_track_T" else "tunable"), name
        assert v.unit and v.description, name
        assert float(v.min) <= float(v.start) <= float(v.max), name
    for a in "xy":  # the paper's experiment (section 4.1) must fit in the bounds
        assert float(par[f"lpf_wn_{a}"].max) >= 2 * np.pi * 10 - 1e-3
        assert float(par[f"tc_tilt_limit_{a}"].min) == 0.0
        assert float(par[f"tc_tilt_limit_{a}"].max) == pytest.approx(np.radians(20), abs=1e-5)
        assert par[f"tc_tilt_limit_{a}"].unit == "rad"
    assert par["thpf_wn_x"].unit == "rad/s"
    assert [v.name for v in md.modelVariables if v.causality == "input"] == list(MOTION)
    assert {v.name for v in md.modelVariables if v.causality == "output"} == set(OUTPUTS)


@pytest.mark.slow
def test_modelica_conventions_match_python(tmp_path):
    path = ensure_fmu("MCATune.Tests.ConventionsCheck", out_dir=tmp_path)
    fmu = Fmu(path)
    try:
        rng = np.random.default_rng(1)
        n = 50
        ang = rng.uniform(-1.2, 1.2, (n, 3))
        vec = rng.normal(size=(n, 3))
        rate = rng.normal(size=(n, 3))
        u = {"roll": ang[:, 0], "pitch": ang[:, 1], "yaw": ang[:, 2]}
        u |= {f"v_{a}": vec[:, i] for i, a in enumerate("xyz")}
        u |= {f"w_{a}": rate[:, i] for i, a in enumerate("xyz")}
        out = fmu.run(u)
    finally:
        fmu.close()
    # output k + 1 was computed with input k
    r = np.stack([out[f"r_{a}"][1:] for a in "xyz"], axis=1)
    e = np.stack([out[f"{a}_rate"][1:] for a in ("roll", "pitch", "yaw")], axis=1)
    r_py = (body_to_inertial(ang[:, 0], ang[:, 1], ang[:, 2]) @ vec[:, :, None])[:, :, 0]
    e_py = body_rates_to_euler_rates(ang[:, 0], ang[:, 1], rate)
    np.testing.assert_allclose(r, r_py, atol=1e-12)
    np.testing.assert_allclose(e, e_py, atol=1e-11)


# ---------------------------------------------------------------- time domain


@pytest.mark.parametrize("ta_scale_z", [0.5, 0.3, 1.0])
def test_rest_keeps_pose_neutral(washout, ta_scale_z):
    out = run(washout, 10.0, ta_scale_z=ta_scale_z)
    for name in OUTPUTS:
        assert np.max(np.abs(out[name])) < 1e-12, name


def test_sustained_surge_force_returns_to_neutral_and_tilts(washout, defaults):
    n = int(40 / H)
    f_y = 2.0
    out = run(washout, 40.0, {"f_y": step(n, f_y), "f_z": step(n, G)})
    s_y = defaults["ta_scale_y"]
    limit, rate = defaults["tc_tilt_limit_y"], defaults["rl_rate_limit_y"]
    tilt = out["tilt_pitch"]
    target = np.arcsin(s_y * f_y / G)
    assert target < limit  # the limit is not what this test is about
    assert np.max(np.abs(out["y"])) > 0.01  # a real surge cue ...
    assert abs(out["y"][-1]) < 1e-3  # ... washed out (3rd-order THPF)
    assert abs(tilt[-1] - target) < 1e-5
    assert np.max(np.abs(tilt)) <= limit + 1e-12
    assert np.max(np.abs(np.diff(tilt))) / H <= rate * (1 + 1e-9)
    # rate limited: reaching the target takes at least target / rate
    assert np.argmax(tilt > 0.99 * target) * H >= 0.99 * target / rate
    # no roll tilt, no sway; heave only from the second-order TX term fs_y sin(pitch) +
    # g (cos(pitch) - 1) ~ 0.05 m/s^2 during the tilt, washed out
    assert np.max(np.abs(out["tilt_roll"])) < 1e-14
    assert np.max(np.abs(out["x"])) < 1e-12
    assert np.max(np.abs(out["z"])) < 1e-2
    assert abs(out["z"][-1]) < 1e-4


@pytest.mark.parametrize("axis", ["x", "y"])
def test_large_sustained_force_saturates_tilt_at_limit(washout, axis):
    n = int(30 / H)
    limit, rate = 0.2, 0.07
    params = {f"tc_tilt_limit_{axis}": limit, f"rl_rate_limit_{axis}": rate,
              f"ta_scale_{axis}": 1.0}
    u = {f"f_{axis}": step(n, 6.0), "f_z": step(n, G)}
    out = washout.run(u, params, rest=REST)
    tilt = out["tilt_roll" if axis == "x" else "tilt_pitch"]
    assert np.arcsin(6.0 / G) > limit
    assert np.max(np.abs(tilt)) <= limit + 1e-12
    assert abs(abs(tilt[-1]) - limit) < 1e-9
    assert np.max(np.abs(np.diff(tilt))) / H <= rate * (1 + 1e-9)
    # the 3rd-order THPF also washes out the part the limited tilt cannot deliver
    assert abs(out[axis][-1]) < 2e-3


@pytest.mark.parametrize("axis", ["x", "y"])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_tilt_cue_reproduces_the_force_and_agrees_with_translation(washout, defaults, axis,
                                                                    sign):
    """The specific force felt on the commanded platform (docs/conventions.md:
    R^T (a + g e_z)) keeps the vehicle's sign from the onset (translation) through the
    hand-over to the sustained tilt: a sign slip in the tilt would make the two cues fight."""
    n = int(40 / H)
    f = sign * 1.5
    out = run(washout, 40.0, {f"f_{axis}": step(n, f), "f_z": step(n, G)})
    i = "xyz".index(axis)
    s = defaults[f"ta_scale_{axis}"]
    acc = np.stack([out["a_x"], out["a_y"], out["a_z"]], axis=1)
    r = body_to_inertial(out["roll"], out["pitch"], out["yaw"])
    felt = (np.swapaxes(r, -1, -2) @ (acc + [0.0, 0.0, G])[:, :, None])[:, :, 0]
    # defaults: the felt force dips to ~0.14 s f while translation hands over to tilt; with
    # the tilt sign flipped it reverses (to ~ -1.1 s f) and the surge excursion triples
    assert np.all(np.sign(felt[1:, i]) == np.sign(f))
    assert abs(felt[1, i]) > 0.9 * s * abs(f)  # onset: the translational cue
    # steady state: the pose alone (gravity) gives the scaled force, with the right sign
    g_body = gravity_in_body(out["roll"][-1], out["pitch"][-1], out["yaw"][-1])
    assert g_body[i] == pytest.approx(s * f, rel=1e-5)
    assert felt[-1, i] == pytest.approx(s * f, rel=1e-4)
    tilt = out["tilt_roll" if axis == "x" else "tilt_pitch"][-1]
    assert np.sign(tilt) == (-np.sign(f) if axis == "x" else np.sign(f))


def test_second_order_filter_leaves_offset_third_order_returns(washout):
    """Tilt off: a 2nd-order THPF (w_b = 0) leaves the offset k s f / w_n^2 (docs/domain.md:
    2 m/s^2 at 2.5 rad/s gives 0.32 m); with w_b > 0 the platform returns to neutral."""
    n = int(40 / H)
    u = {"f_y": step(n, 2.0), "f_z": step(n, G)}
    common = {"tc_tilt_scale_y": 0.0, "ta_scale_y": 1.0, "thpf_gain_y": 1.0,
              "thpf_wn_y": 2.5, "thpf_zeta_y": 1.0}
    second = washout.run(u, common | {"thpf_wb_y": 0.0}, rest=REST)
    third = washout.run(u, common | {"thpf_wb_y": 0.3}, rest=REST)
    assert second["y"][-1] == pytest.approx(2.0 / 2.5**2, rel=1e-6)
    assert np.max(np.abs(second["tilt_pitch"])) == 0.0
    assert abs(third["y"][-1]) < 2e-3
    assert np.max(third["y"]) > 0.1


# ---------------------------------------------------------------- frequency domain

# distinct values per axis, so that a swapped parameter or channel shows
LINEAR_PARAMS = {
    "ta_scale_x": 0.6, "ta_scale_y": 0.7, "ta_scale_z": 0.4,
    "ra_scale_x": 0.8, "ra_scale_y": 0.55, "ra_scale_z": 0.45,
    "thpf_wn_x": 1.5, "thpf_wn_y": 2.2, "thpf_wn_z": 3.0,
    "thpf_gain_x": 0.9, "thpf_gain_y": 0.75, "thpf_gain_z": 0.95,
    "thpf_zeta_x": 0.8, "thpf_zeta_y": 1.1, "thpf_zeta_z": 0.7,
    "thpf_wb_x": 0.2, "thpf_wb_y": 0.4, "thpf_wb_z": 0.0,
    "rhpf_wn_x": 0.7, "rhpf_wn_y": 0.4, "rhpf_wn_z": 0.9,
    "rhpf_gain_x": 0.85, "rhpf_gain_y": 0.95, "rhpf_gain_z": 0.7,
    "rhpf_zeta_x": 0.9, "rhpf_zeta_y": 1.2, "rhpf_zeta_z": 0.75,
    "tc_tilt_scale_x": 0.8, "tc_tilt_scale_y": 1.2,
    "lpf_wn_x": 4.0, "lpf_wn_y": 2.5, "lpf_gain_x": 0.9, "lpf_gain_y": 0.8,
    "lpf_zeta_x": 0.9, "lpf_zeta_y": 1.0,
    # limits inactive
    "tc_tilt_limit_x": 0.349, "tc_tilt_limit_y": 0.349,
    "rl_rate_limit_x": 0.26, "rl_rate_limit_y": 0.26,
}


def chirp(t: np.ndarray, amplitude: float, w0: float = 0.1, w1: float = 15.0) -> np.ndarray:
    """Logarithmic sweep from w0 to w1 rad/s over t, starting at zero."""
    k = np.log(w1 / w0) / t[-1]
    return amplitude * np.sin(w0 * (np.exp(k * t) - 1.0) / k)


def zoh_response(tf: control.TransferFunction, u: np.ndarray) -> np.ndarray:
    """Output at t = (k+1) H of the continuous system driven by u[k] held over each step
    (exact ZOH discretisation); y[0] = D u[0]."""
    d = control.c2d(control.ss(tf), H, method="zoh")
    a, b, c, dd = (np.asarray(m) for m in (d.A, d.B, d.C, d.D))
    x = np.zeros(a.shape[0])
    y = np.empty(len(u) + 1)
    y[0] = (dd @ [u[0]]).item()
    for k, uk in enumerate(u):
        x = a @ x + b[:, 0] * uk
        y[k + 1] = (c @ x).item() + dd.item() * uk
    return y


@pytest.mark.parametrize("inp", SPECIFIC_FORCE + ANGULAR_VELOCITY)
def test_linear_channels_match_transfer_functions(washout, defaults, inp):
    t = np.arange(int(30 / H)) * H
    amplitude = 0.01  # m/s^2 or rad/s: asin and attitude nonlinearities below 1e-6
    u_dev = chirp(t, amplitude)
    u = {inp: u_dev + (G if inp == "f_z" else 0.0)}
    if inp != "f_z":
        u["f_z"] = np.full(len(t), G)
    out = washout.run(u, LINEAR_PARAMS, rest=REST)
    tfs = washout_transfer_functions(LINEAR_PARAMS, defaults=defaults)
    keys = [k for k in CHANNELS if k.startswith(inp + "->")]
    assert keys
    for key in keys:
        expected = zoh_response(tfs[key], u_dev)
        got = out[key.split("->")[1]]
        scale = np.max(np.abs(expected))
        assert scale > 0, key
        err = np.max(np.abs(got - expected)) / scale
        assert err < 1e-4, f"{key}: relative error {err:.2e}"


def sine_amplitude(washout: Fmu, inp: str, output: str, w: float, params: dict) -> float:
    """Steady-state amplitude of ``output`` for a small sine on ``inp`` (least squares fit
    over the last 10 s of 50 s)."""
    t = np.arange(int(50 / H)) * H
    u = {inp: 0.01 * np.sin(w * t), "f_z": np.full(len(t), G)}
    y = washout.run(u, params, rest=REST)[output][1:]
    tail = t >= 40.0
    tt = t[tail] + H  # output k + 1 is at (k + 1) H
    basis = np.stack([np.sin(w * tt), np.cos(w * tt), np.ones_like(tt)], axis=1)
    (a, b, _), *_ = np.linalg.lstsq(basis, y[tail], rcond=None)
    return float(np.hypot(a, b)) / 0.01


@pytest.mark.parametrize(
    "inp, output, w, name, old, new",
    [
        ("f_y", "y", 2.0, "thpf_wn_y", 2.0, 3.0),  # stiffer washout: less surge
        ("f_y", "tilt_pitch", 2 * np.pi, "lpf_wn_y", 3.0, 10.0),  # the paper's 1 Hz input
        ("w_x", "pitch", 0.5, "rhpf_wn_x", 0.5, 0.2),  # lower break: more pitch
        ("f_x", "x", 1.0, "thpf_zeta_x", 1.0, 0.5),
    ],
)
def test_parameter_change_moves_response_as_transfer_function_predicts(
    washout, defaults, inp, output, w, name, old, new
):
    base = {"rl_rate_limit_x": 0.26, "rl_rate_limit_y": 0.26}
    key = f"{inp}->{output}"
    tf_old = washout_transfer_functions(base | {name: old}, defaults=defaults)[key]
    tf_new = washout_transfer_functions(base | {name: new}, defaults=defaults)[key]
    predicted = abs(tf_new(1j * w)) / abs(tf_old(1j * w))
    measured = (sine_amplitude(washout, inp, output, w, base | {name: new})
                / sine_amplitude(washout, inp, output, w, base | {name: old}))
    assert abs(predicted - 1.0) > 0.05  # the change matters
    assert np.sign(measured - 1.0) == np.sign(predicted - 1.0)
    assert measured == pytest.approx(predicted, rel=2e-3)


def test_corners_of_the_search_space_stay_finite(washout, fmu_path):
    """Every parameter at its min or max (random corners, incl. LPF at 10 Hz and zero tilt
    limit) under the paper's section 4.1 input plus rotation gives finite, bounded tilt."""
    md = read_model_description(str(fmu_path))
    genes = [v for v in md.modelVariables
             if v.causality == "parameter" and v.name not in ("solver_step_s", "tilt_track_T")]
    rng = np.random.default_rng(7)
    t = np.arange(int(10 / H)) * H
    u = {"f_y": 3.0 * np.sin(2 * np.pi * t), "f_x": 2.0 * np.sin(0.7 * t),
         "f_z": G + np.sin(3 * t), "w_x": 0.2 * np.sin(t), "w_y": 0.2 * np.cos(1.3 * t),
         "w_z": np.full(len(t), 0.3)}
    for _ in range(12):
        params = {v.name: float(v.min if rng.random() < 0.5 else v.max) for v in genes}
        out = washout.run(u, params, rest=REST)
        for name in OUTPUTS:
            assert np.all(np.isfinite(out[name])), (name, params)
        assert np.max(np.abs(out["tilt_pitch"])) <= params["tc_tilt_limit_y"] + 1e-12
        assert np.max(np.abs(out["tilt_roll"])) <= params["tc_tilt_limit_x"] + 1e-12
