"""The coordinated adaptive washout (MCATune.AdaptiveWashout) through its built FMU: rest,
its linear limit against the closed form derived in docs/adaptive-washout.md (python-control),
its identity with ClassicalWashout when nothing adapts, the analytic steady state of the
adaptation, its bounds on the lap, and a tuning with configs/adaptive.toml through the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import control
import fmpy
import numpy as np
import pytest
from scipy.optimize import brentq

from mcatune.builder import BuildOptions, build_fmu, ensure_fmu
from mcatune.cli import main
from mcatune.conventions import MOTION, G, body_rates_to_euler_rates, body_to_inertial
from mcatune.fmu.instance import FmuInstance
from mcatune.fmu.master import run_single
from mcatune.fmu.parameters import tunable_parameters
from mcatune.fmu.washout_info import WASHOUT_OUTPUTS_EXTRA, describe_washout, is_washout
from mcatune.runs.run import Run
from mcatune.signals.traces import load_trace
from mcatune.tuning.space import search_space_from_fmu

ROOT = Path(__file__).resolve().parents[1]
H = 0.01  # communication step, s
POSE = ("x", "y", "z", "roll", "pitch", "yaw")
GAINS = ("gain_tx", "gain_ty", "gain_tz", "gain_rx", "gain_ry", "gain_rz")
OUTPUTS = POSE + WASHOUT_OUTPUTS_EXTRA + GAINS
REST = np.array([0.0, 0.0, G, 0.0, 0.0, 0.0])
SHARED = (  # parameters the adaptive washout shares with the classical one, same meaning
    [f"ta_scale_{a}" for a in "xyz"] + [f"ra_scale_{a}" for a in "xyz"]
    + [f"lpf_{n}_{a}" for n in ("wn", "gain", "zeta") for a in "xy"]
    + [f"tc_tilt_{n}_{a}" for n in ("limit", "scale") for a in "xy"]
    + [f"rl_rate_limit_{a}" for a in "xy"]
)
NO_ADAPTATION = {f"{c}_rate_{a}": 0.0 for c in ("tw", "rw") for a in "xyz"}
FAST_ADAPTATION = ({f"{c}_rate_{a}": 20.0 for c in ("tw", "rw") for a in "xyz"}
                   | {f"tw_w_pos_{a}": 100.0 for a in "xyz"})


@pytest.fixture(scope="module")
def fmu_path() -> Path:
    return ensure_fmu("MCATune.AdaptiveWashout")


@pytest.fixture(scope="module")
def washout(fmu_path):
    with FmuInstance(fmu_path, "adaptive_test") as w:
        yield w


@pytest.fixture(scope="module")
def lap():
    tr = load_trace(ROOT / "traces" / "lap_gt_car.csv")
    return np.asarray(tr.time_s, dtype=float), np.asarray(tr.motion, dtype=float)


def held(w: FmuInstance, u: np.ndarray, params: dict[str, float]) -> dict[str, np.ndarray]:
    """Outputs at t = k H for inputs u[k] (MOTION order) held on [k H, (k+1) H)."""
    w.reset_and_initialize(params, dict(zip(MOTION, u[0], strict=True)), 0.0)
    vr_in, vr_out = list(w.vr(MOTION)), list(w.vr(OUTPUTS))
    f = w._fmu
    y = np.empty((len(u) + 1, len(OUTPUTS)))
    f.setReal(vr_in, list(u[0]))
    y[0] = f.getReal(vr_out)
    for k in range(len(u)):
        f.setReal(vr_in, list(u[k]))
        f.doStep(k * H, H)
        y[k + 1] = f.getReal(vr_out)
    return dict(zip(OUTPUTS, y.T, strict=True))


def interpolated(w: FmuInstance, t: np.ndarray, u: np.ndarray, params: dict[str, float]
                 ) -> dict[str, np.ndarray]:
    """Outputs at the trace's times, inputs interpolated linearly (as in a tuning)."""
    w.reset_and_initialize(params, dict(zip(MOTION, u[0], strict=True)), float(t[0]))
    return dict(zip(OUTPUTS, run_single(w, t, u, MOTION, OUTPUTS).T, strict=True))


def test_interface_parameters_and_search_space(fmu_path):
    md = fmpy.read_model_description(str(fmu_path))
    assert is_washout(md)
    text = describe_washout(fmu_path)
    assert "MCATune.AdaptiveWashout" in text and "tw_w_pos_y" in text
    assert "other outputs (not part of the washout interface): " + ", ".join(GAINS) in text
    params = {p.name: p for p in tunable_parameters(md)}
    classical = {p.name: p for p in tunable_parameters(
        fmpy.read_model_description(str(ensure_fmu("MCATune.ClassicalWashout"))))}
    for name in SHARED:  # same bounds, default and unit as the classical washout
        a, c = params[name], classical[name]
        assert (a.lower, a.upper, a.default, a.unit) == (c.lower, c.upper, c.default, c.unit)
    adaptive = [n for n in params if n.startswith(("tw_", "rw_"))]
    assert len(adaptive) == 39 and len(params) == 39 + len(SHARED)
    for p in params.values():
        assert p.lower < p.upper and p.lower <= p.default <= p.upper, p
        assert p.unit and p.description, p
    for a in "xyz":  # every cost weight and adaptation rate is a bounded gene
        for n in ("rate", "w_pos", "w_vel", "w_gain"):
            assert params[f"tw_{n}_{a}"].lower == 0.0
        for n in ("rate", "w_ang", "w_gain"):
            assert params[f"rw_{n}_{a}"].lower == 0.0
    fixed = {v.name for v in md.modelVariables
             if v.causality == "parameter" and v.variability == "fixed"}
    assert fixed == {"solver_step_s", "tilt_track_T", "tw_norm_q", "rw_norm_q"}
    space = search_space_from_fmu(fmu_path)
    assert space.dim == len(params) and "tw_norm_q" not in space.names


@pytest.mark.parametrize("params", [{}, FAST_ADAPTATION], ids=["defaults", "fast"])
def test_at_rest_it_commands_neutral_for_the_whole_run(washout, params):
    u = np.tile(REST, (int(30 / H), 1))
    out = held(washout, u, params)
    for name in POSE + WASHOUT_OUTPUTS_EXTRA:
        assert np.max(np.abs(out[name])) == 0.0, name
    for name in GAINS:
        assert np.all(out[name] == 1.0), name


# --- the linear limit -------------------------------------------------------------------

LINEAR = {  # adaptation off, gains away from 1, every limit inactive
    **NO_ADAPTATION,
    "ta_scale_x": 0.6, "ta_scale_y": 0.7, "ta_scale_z": 0.4,
    "ra_scale_x": 0.8, "ra_scale_y": 0.9, "ra_scale_z": 0.5,
    "tw_wn_x": 1.5, "tw_wn_y": 2.2, "tw_wn_z": 3.0,
    "tw_zeta_x": 0.8, "tw_zeta_y": 1.1, "tw_zeta_z": 0.9,
    "tw_gain0_x": 0.9, "tw_gain0_y": 0.75, "tw_gain0_z": 0.6,
    "rw_wn_x": 0.4, "rw_wn_y": 0.7, "rw_wn_z": 0.3,
    "rw_zeta_x": 0.9, "rw_zeta_y": 1.2, "rw_zeta_z": 0.7,
    "rw_gain0_x": 0.85, "rw_gain0_y": 0.95, "rw_gain0_z": 0.7,
    "tc_tilt_scale_x": 0.8, "tc_tilt_scale_y": 1.2,
    "lpf_wn_x": 4.0, "lpf_wn_y": 2.5, "lpf_gain_x": 0.9, "lpf_gain_y": 0.8,
    "lpf_zeta_x": 0.9, "lpf_zeta_y": 1.0,
    "tc_tilt_limit_x": 0.349, "tc_tilt_limit_y": 0.349,
    "rl_rate_limit_x": 0.26, "rl_rate_limit_y": 0.26,
}


def closed_form(p: dict[str, float]) -> dict[str, control.TransferFunction]:
    """The transfer functions of docs/adaptive-washout.md ("Linear limit"), input deviation
    from rest -> output, written out here from the equations (not from the FMU)."""
    s = control.tf("s")
    track = 1 / (p["tilt_track_T"] * s + 1)

    def h2(c: str, a: str) -> control.TransferFunction:  # 1 / (s^2 + 2 zeta wn s + wn^2)
        wn, zeta = p[f"{c}_wn_{a}"], p[f"{c}_zeta_{a}"]
        return 1 / (s**2 + 2 * zeta * wn * s + wn**2)

    def lpf(a: str) -> control.TransferFunction:
        wn, zeta = p[f"lpf_wn_{a}"], p[f"lpf_zeta_{a}"]
        return p[f"lpf_gain_{a}"] * wn**2 / (s**2 + 2 * zeta * wn * s + wn**2)

    def translation(a: str, a_in: control.TransferFunction) -> dict[str, control.TransferFunction]:
        pos = p[f"tw_gain0_{a}"] * h2("tw", a) * a_in
        return {a: pos, f"a_{a}": s**2 * pos}

    out: dict[str, dict[str, control.TransferFunction]] = {}
    tilt_roll = -p["tc_tilt_scale_x"] / G * lpf("x") * track * p["ta_scale_x"]
    tilt_pitch = p["tc_tilt_scale_y"] / G * lpf("y") * track * p["ta_scale_y"]
    out["f_x"] = {"tilt_roll": tilt_roll, "roll": tilt_roll,
                  **translation("x", p["ta_scale_x"] + G * tilt_roll)}
    out["f_y"] = {"tilt_pitch": tilt_pitch, "pitch": tilt_pitch,
                  **translation("y", p["ta_scale_y"] - G * tilt_pitch)}
    out["f_z"] = translation("z", p["ta_scale_z"] + 0 * s)
    pitch = p["rw_gain0_x"] * p["ra_scale_x"] * s * h2("rw", "x")
    roll = p["rw_gain0_y"] * p["ra_scale_y"] * s * h2("rw", "y")
    out["w_x"] = {"pitch": pitch, **translation("y", -G * pitch)}
    out["w_y"] = {"roll": roll, **translation("x", G * roll)}
    out["w_z"] = {"yaw": p["rw_gain0_z"] * p["ra_scale_z"] * s * h2("rw", "z")}
    return {f"{i}->{o}": control.minreal(tf, verbose=False)
            for i, d in out.items() for o, tf in d.items()}


def zoh_response(tf: control.TransferFunction, u: np.ndarray) -> np.ndarray:
    """Output at t = k H, k = 0..n, of the system driven by u[k] held over each step."""
    d = control.c2d(control.ss(tf), H, method="zoh")
    a, b, c, dd = (np.asarray(m) for m in (d.A, d.B, d.C, d.D))
    x = np.zeros(a.shape[0])
    y = np.empty(len(u) + 1)
    y[0] = dd.item() * u[0]
    for k, uk in enumerate(u):
        x = a @ x + b[:, 0] * uk
        y[k + 1] = (c @ x).item() + dd.item() * uk
    return y


def chirp(t: np.ndarray, amplitude: float, w0: float = 0.1, w1: float = 15.0) -> np.ndarray:
    """Logarithmic sweep from w0 to w1 rad/s over t, starting at zero."""
    k = np.log(w1 / w0) / t[-1]
    return amplitude * np.sin(w0 * (np.exp(k * t) - 1.0) / k)


@pytest.mark.parametrize("inp", MOTION)
def test_linear_limit_matches_its_closed_form(washout, fmu_path, inp):
    defaults = {p.name: p.default for p in tunable_parameters(
        fmpy.read_model_description(str(fmu_path)))}
    p = {**defaults, "tilt_track_T": 0.01, **LINEAR}
    t = np.arange(int(30 / H)) * H
    dev = chirp(t, 0.01)  # m/s^2 or rad/s: second-order terms below 1e-6 of the peak
    u = np.tile(REST, (len(t), 1))
    u[:, MOTION.index(inp)] += dev
    out = held(washout, u, LINEAR)
    tfs = {k: v for k, v in closed_form(p).items() if k.startswith(inp + "->")}
    assert tfs
    peaks = []
    for key, tf in tfs.items():
        expected = zoh_response(tf, dev)
        got = out[key.split("->")[1]]
        peak = np.max(np.abs(expected))
        assert peak > 0, key
        err = np.max(np.abs(got - expected)) / peak
        assert err < 1e-4, f"{key}: relative error {err:.2e}"
        peaks.append(peak)
    silent = [o for o in POSE if f"{inp}->{o}" not in tfs]  # no first-order path: only
    for o in silent:  # second-order terms (amplitude^2 = 1e-4) remain
        assert np.max(np.abs(out[o])) < 1e-2 * max(peaks), o
    for name in GAINS:
        assert np.all(out[name] == LINEAR.get(f"{'tw' if name[5] == 't' else 'rw'}_gain0_"
                                              f"{name[-1]}", 1.0))


def test_without_adaptation_it_is_the_classical_washout_with_second_order_high_passes(
        washout, lap, tmp_path):
    """On the lap (large signals, tilt and rate limits active) the adaptive washout with its
    rates at 0 and the classical one with thpf_wb = 0 and the same filters agree (both
    with RK4: the classical one's default build uses the midpoint rule, docs/exporter.md)."""
    t, u = lap
    genes = {**LINEAR, "tc_tilt_limit_x": 0.1745, "rl_rate_limit_y": 0.0524, "solver_step_s": H}
    adaptive = interpolated(washout, t, u, genes)
    classical_params = {k: v for k, v in genes.items() if k in SHARED or k == "solver_step_s"}
    for a in "xyz":
        classical_params |= {f"thpf_wn_{a}": genes[f"tw_wn_{a}"],
                             f"thpf_zeta_{a}": genes[f"tw_zeta_{a}"],
                             f"thpf_gain_{a}": genes[f"tw_gain0_{a}"], f"thpf_wb_{a}": 0.0,
                             f"rhpf_wn_{a}": genes[f"rw_wn_{a}"],
                             f"rhpf_zeta_{a}": genes[f"rw_zeta_{a}"],
                             f"rhpf_gain_{a}": genes[f"rw_gain0_{a}"]}
    classical_rk4 = build_fmu("MCATune.ClassicalWashout", out_dir=tmp_path,
                              options=BuildOptions(rk_order=4))
    with FmuInstance(classical_rk4, "classical") as c:
        c.reset_and_initialize(classical_params, dict(zip(MOTION, u[0], strict=True)), 0.0)
        names = POSE + WASHOUT_OUTPUTS_EXTRA
        classical = run_single(c, t, u, MOTION, names)
    assert np.max(np.abs(adaptive["tilt_roll"])) == pytest.approx(0.1745, rel=1e-3)  # limited
    for i, name in enumerate(names):
        peak = np.max(np.abs(classical[:, i]))
        assert peak > 0
        assert np.max(np.abs(adaptive[name] - classical[:, i])) <= 1e-9 * peak, name


def test_its_linear_model_is_the_frozen_gain_filter_whatever_the_adaptation(fmu_path):
    """Linearised at rest (mcatune.frequency.linear, from the FMU's own equations) with the
    adaptation on, the adaptive washout is the classical one with second-order high-passes:
    what drives the gains is a product of signals, so the gains do not move to first order
    (docs/adaptive-washout.md). Also the channels the gains drive: pose, a_*, gains."""
    from mcatune.frequency.linear import frequency_response, linear_model

    genes = {**{k: v for k, v in LINEAR.items() if "_rate_" not in k},
             **FAST_ADAPTATION, "tw_w_vel_y": 30.0, "rw_w_ang_x": 50.0}
    adaptive = linear_model(fmu_path, genes)
    classical_params = {k: v for k, v in genes.items() if k in SHARED}
    for a in "xyz":
        classical_params |= {f"thpf_wn_{a}": genes[f"tw_wn_{a}"],
                             f"thpf_zeta_{a}": genes[f"tw_zeta_{a}"],
                             f"thpf_gain_{a}": genes[f"tw_gain0_{a}"], f"thpf_wb_{a}": 0.0,
                             f"rhpf_wn_{a}": genes[f"rw_wn_{a}"],
                             f"rhpf_zeta_{a}": genes[f"rw_zeta_{a}"],
                             f"rhpf_gain_{a}": genes[f"rw_gain0_{a}"]}
    classical = linear_model(ensure_fmu("MCATune.ClassicalWashout"), classical_params)
    assert tuple(adaptive.input_labels) == tuple(classical.input_labels) == MOTION
    w = np.geomspace(0.05, 50.0, 40)
    ha, hc = frequency_response(adaptive, w), frequency_response(classical, w)
    names = POSE + WASHOUT_OUTPUTS_EXTRA
    ia = [list(adaptive.output_labels).index(n) for n in names]
    ic = [list(classical.output_labels).index(n) for n in names]
    diff = np.abs(ha[:, ia, :] - hc[:, ic, :])
    peak = np.max(np.abs(hc[:, ic, :]), axis=0)  # per output and input
    assert np.all(diff <= 1e-9 * np.maximum(peak, 1e-12)[None]), float(diff.max())
    gains = [list(adaptive.output_labels).index(n) for n in GAINS]
    assert np.max(np.abs(ha[:, gains, :])) == 0.0  # no first-order path into the gains


def test_sustained_force_settles_at_the_analytic_gain(washout):
    """A held surge force, tilt off: the frozen filter would hold y = gain0 u / wn^2; the
    adaptation trades the displacement cost against the gain cost. At rest p = 0 and e = u,
    so dJ/dth = 0 reads sech^2(th) (1 + tanh th) w_pos u^2 / wn^4 + w_gain th = 0."""
    u_y, wn, w_pos, w_gain = 2.0, 2.0, 20.0, 1.0
    params = {"ta_scale_y": 1.0, "lpf_gain_y": 0.0, "tw_wn_y": wn, "tw_gain0_y": 1.0,
              "tw_rate_y": 2.0, "tw_w_pos_y": w_pos, "tw_w_vel_y": 1.0, "tw_w_gain_y": w_gain}
    u = np.tile(REST, (int(80 / H), 1))
    u[:, 1] = u_y
    out = held(washout, u, params)

    def dj(th: float) -> float:
        return (1 - math.tanh(th) ** 2) * (1 + math.tanh(th)) * w_pos * u_y**2 / wn**4 + w_gain * th

    th = brentq(dj, -10.0, 0.0)
    gain = 1 + math.tanh(th)
    assert 0.2 < gain < 0.9  # the adaptation matters
    assert out["gain_ty"][-1] == pytest.approx(gain, rel=1e-5)
    assert out["y"][-1] == pytest.approx(gain * u_y / wn**2, rel=1e-5)
    frozen = held(washout, u, params | {"tw_rate_y": 0.0})
    assert frozen["y"][-1] == pytest.approx(u_y / wn**2, rel=1e-5)


@pytest.mark.slow
def test_bounds_hold_on_the_lap_with_large_adaptation_rates(washout, lap):
    t, u = lap
    genes = {**FAST_ADAPTATION, "solver_step_s": H}
    out = interpolated(washout, t, u, genes)
    frozen = interpolated(washout, t, u, {**NO_ADAPTATION, "solver_step_s": H})
    for name in OUTPUTS:
        assert np.all(np.isfinite(out[name])), name
    for name in GAINS:  # gain0 = 1 (default): the gains stay in (0, 2)
        g = out[name]
        assert np.all((g > 0.0) & (g < 2.0)), name
    assert min(out["gain_tx"].min(), out["gain_ty"].min()) < 0.2  # it adapts hard
    # tilt: within its limit, its rate within the rate limit (the classical parameters)
    for tilt in ("tilt_roll", "tilt_pitch"):
        assert np.max(np.abs(out[tilt])) <= 0.174533 + 1e-12
        assert np.max(np.abs(np.diff(out[tilt]))) <= 0.0523599 * H * (1 + 1e-9)
    # the translational channel is x = h * (gain a_in), h >= 0 with integral 1/wn^2 (zeta =
    # 1), so |x| <= max |gain a_in| / wn^2, a_in from the inputs and the commanded attitude
    fs = 0.5 * u[:, :3]  # TA at the default scales 0.5; z scales the deviation from 1 g
    fs[:, 2] += 0.5 * G
    a_in = np.array([body_to_inertial(ro, pi, ya) @ f for ro, pi, ya, f in
                     zip(out["roll"], out["pitch"], out["yaw"], fs, strict=True)])
    a_in[:, 2] -= G
    for i, (axis, gain, wn) in enumerate((("x", "gain_tx", 2.0), ("y", "gain_ty", 2.0),
                                          ("z", "gain_tz", 2.5))):
        bound = np.max(np.abs(out[gain] * a_in[:, i])) / wn**2
        assert np.max(np.abs(out[axis])) <= 1.01 * bound, axis
        assert np.max(np.abs(out[axis])) < 0.7 * np.max(np.abs(frozen[axis])), axis
    # rotation: yaw = h * (gain r_in), h of s / (s + wn)^2 has L1 norm 2 / (e wn)
    rates = np.array([body_rates_to_euler_rates(ro, pi, 0.5 * w) for ro, pi, w in
                      zip(out["roll"], out["pitch"], u[:, 3:], strict=True)])
    bound = 2 / (math.e * 0.5) * np.max(np.abs(out["gain_rz"] * rates[:, 2]))
    assert np.max(np.abs(out["yaw"])) <= 1.01 * bound


# --- through the pipeline ---------------------------------------------------------------


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    """configs/adaptive.toml with a small budget, serial, its run written under tmp."""
    tmp = tmp_path_factory.mktemp("adaptive_run")
    text = (ROOT / "configs" / "adaptive.toml").read_text()
    text = text.replace('output_dir = "../runs"', f'output_dir = "{tmp / "runs"}"')
    text = text.replace('"../traces/', f'"{ROOT / "traces"}/')
    text = text.replace('kind = "process"', 'kind = "serial"')
    cfg = tmp / "adaptive.toml"
    cfg.write_text(text)
    code = main(["tune", str(cfg), "--max-evaluations", "10", "--no-progress",
                 "--report-dir", str(tmp / "report")])
    assert code == 0
    return tmp


@pytest.mark.slow
def test_tuning_with_the_adaptive_config_runs_end_to_end(tuned, tmp_path, capsys):
    run_dir = tuned / "runs" / "adaptive"
    summary = Run.open(run_dir).summary
    best = summary.best_parameters
    assert "tw_rate_y" in best and "thpf_wn_y" not in best
    assert math.isfinite(summary.best_fitness)
    html = (tuned / "report" / "report.html").read_text()
    assert "AdaptiveWashout" in html and "tw_w_pos_y" in html
    assert "adaptive washout (mcatune variant; see docs/adaptive-washout.md)" in html
    assert (tuned / "report" / "report.pdf").read_bytes().startswith(b"%PDF")
    out = tmp_path / "tuned.json"
    assert main(["export", str(run_dir), "--format", "json", "--out", str(out)]) == 0
    values = {r["name"]: r["value"] for r in json.loads(out.read_text())["parameters"]}
    assert {k: values[k] for k in best} == best
    fmu = tmp_path / "AdaptiveTuned.fmu"
    assert main(["export", str(run_dir), "--format", "fmu", "--out", str(fmu)]) == 0
    starts = {v.name: float(v.start) for v in fmpy.read_model_description(str(fmu)).modelVariables
              if v.causality == "parameter" and v.name in best}
    assert starts == best
