"""The frequency layer's numpy linear models (mcatune.frequency.lti) against python-control,
the independent reference: frequency responses, poles, the poles a channel shows after
cancellation (the OMCT runs' settling time), L1 norms and Bode data, for the project's
washouts and the vestibular transfer functions; and the commands that never import
python-control or scipy.signal (issue 26)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pytest
from manoeuvres import short_surge

import mcatune as mt
from mcatune.builder import ensure_fmu
from mcatune.conventions import MOTION, POSE
from mcatune.errors import ConfigError
from mcatune.evaluation.envelope import impulse_norms, l1_norm
from mcatune.evaluation.vestibular import canal_transfer_function, otolith_transfer_function
from mcatune.frequency import bode_data, linear_model, washout_defaults
from mcatune.frequency.lti import LinearModel, TransferFunction, as_linear_model
from mcatune.frequency.sine_runs import _slowest_decay

OMEGA = np.geomspace(0.05, 100.0, 80)
TUNED = {"ta_scale_y": 0.7, "thpf_wn_y": 1.2, "thpf_zeta_y": 0.8, "thpf_wb_y": 0.2,
         "rhpf_wn_x": 0.3, "lpf_wn_y": 4.0, "lpf_zeta_y": 0.9, "rl_rate_limit_y": 0.1}
WASHOUTS = {  # (model, parameters): the AdaptiveWashout at rest is its frozen-gain filter
    "classical defaults": ("MCATune.ClassicalWashout", {}),
    "classical tuned": ("MCATune.ClassicalWashout", TUNED),
    "adaptive at rest": ("MCATune.AdaptiveWashout", {}),
    "coordinated adaptive": ("MCATune.CoordinatedAdaptiveWashout", {}),
}


@pytest.fixture(scope="module", params=sorted(WASHOUTS))
def washout(request) -> tuple[str, LinearModel]:
    model, params = WASHOUTS[request.param]
    fmu = ensure_fmu(model)
    return request.param, linear_model(fmu, {**washout_defaults(fmu), **params})


def _same_roots(got: np.ndarray, want: np.ndarray, rtol: float) -> None:
    """Equal multisets of complex numbers: each root of ``want`` matched to the nearest
    unused one of ``got`` within ``rtol`` of its magnitude (plus 1e-12)."""
    assert len(got) == len(want), (got, want)
    left = list(got)
    for w in want:
        k = int(np.argmin([abs(g - w) for g in left]))
        assert abs(left[k] - w) <= rtol * abs(w) + 1e-12, (w, left[k])
        del left[k]


# -- the washouts' linear models ----------------------------------------------------------


def test_frequency_response_equals_python_controls(washout):
    name, sys_ = washout
    ref = control.frequency_response(sys_.to_control(), OMEGA).complex  # (ny, nu, nw)
    got = np.moveaxis(sys_.frequency_response(OMEGA), 0, -1)
    scale = np.max(np.abs(ref), axis=-1, keepdims=True)  # each channel's peak
    assert np.max(np.abs(got - ref) / np.where(scale > 0, scale, 1.0)) < 1e-10, name
    nonzero = scale[..., 0] > 1e-9
    rel = np.abs(got - ref)[nonzero] / np.abs(ref)[nonzero]
    assert np.max(rel[np.abs(ref)[nonzero] > 1e-6 * scale[nonzero]]) < 1e-10, name


def test_the_block_frequency_response_is_one_dense_solve(washout):
    """The response by decoupled parts of A (state_blocks) equals C (jwI - A)^-1 B + D by one
    dense solve of all states, to 1e-12 of each channel's peak and 1e-10 relative where a
    channel is above 1e-6 of its peak (as python-control's below; both are rounding); the
    parts are a partition of the states with no A entry between two of them; a channel no
    part connects is exactly 0 in both."""
    from mcatune.frequency.lti import state_blocks

    name, sys_ = washout
    a, b, c, d = sys_.A, sys_.B, sys_.C, sys_.D
    m = 1j * OMEGA[:, None, None] * np.eye(a.shape[0]) - a
    dense = c @ np.linalg.solve(m, np.broadcast_to(b.astype(complex), (OMEGA.size, *b.shape)))
    dense = dense + d
    got = sys_.frequency_response(OMEGA)
    scale = np.max(np.abs(dense), axis=0)
    assert np.max(np.abs(got - dense) / np.where(scale > 0, scale, 1.0)) < 1e-12, name
    big = np.abs(dense) > 1e-6 * scale
    assert np.max(np.abs(got - dense)[big] / np.abs(dense)[big]) < 1e-10, name
    assert np.array_equal(got[:, scale == 0], dense[:, scale == 0])
    blocks = state_blocks(a)
    assert sorted(np.concatenate(blocks).tolist()) == list(range(a.shape[0]))
    label = np.empty(a.shape[0], dtype=int)
    for k, idx in enumerate(blocks):
        label[idx] = k
    rows, cols = np.nonzero(a)
    assert np.all(label[rows] == label[cols])
    if name.startswith("classical"):  # the axes fall apart: x, y (with their tilts), z, yaw
        assert sorted(idx.size for idx in blocks) == [3, 5, 11, 11]


def test_poles_equal_python_controls(washout):
    name, sys_ = washout
    _same_roots(sys_.poles(), control.poles(sys_.to_control()), 1e-10)


def test_the_round_trip_keeps_names_and_matrices(washout):
    _, sys_ = washout
    ss = sys_.to_control()
    assert isinstance(ss, control.StateSpace)
    assert ss.input_labels == sys_.input_labels and ss.output_labels == sys_.output_labels
    assert ss.state_labels == sys_.state_labels and ss.name == sys_.name
    back = as_linear_model(ss)
    for m in "ABCD":
        np.testing.assert_array_equal(getattr(back, m), getattr(sys_, m))
    assert back.inputs == sys_.inputs and back.outputs == sys_.outputs


def test_a_subsystem_by_names_is_python_controls_slice(washout):
    name, sys_ = washout
    sub = sys_.subsystem(list(POSE), list(MOTION))
    assert sub.outputs == POSE and sub.inputs == MOTION
    i = [sys_.outputs.index(n) for n in POSE]
    j = [sys_.inputs.index(n) for n in MOTION]
    ref = control.frequency_response(sys_.to_control()[i, j], OMEGA).complex
    got = np.moveaxis(sub.frequency_response(OMEGA), 0, -1)
    scale = np.max(np.abs(ref), axis=-1, keepdims=True)
    assert np.max(np.abs(got - ref) / np.where(scale > 0, scale, 1.0)) < 1e-10, name
    with pytest.raises(KeyError, match="no output 'nope'"):
        sys_.subsystem("nope", "f_x")


def test_settling_decay_is_the_slowest_stable_pole_python_control_finds(washout):
    """The sine runs' settling decay: the slowest stable pole of the whole washout (poles
    within 1e-6 of the imaginary axis, the integrators, left out), python-control's."""
    name, sys_ = washout
    real = np.real(control.poles(sys_.to_control()))
    assert not np.any(real > 1e-6), name
    want = float(np.min(-real[real < -1e-6]))
    assert _slowest_decay(sys_) == pytest.approx(want, rel=1e-10), name


def test_the_classical_washouts_slowest_pole_is_its_high_pass_break():
    """Independent fact: of the classical washout's filters the slowest is the translational
    high-pass's first-order break ``thpf_wb`` (0.3 rad/s at the defaults; 0.2 in TUNED),
    below every ``wn`` (second-order poles at -zeta wn, zeta = 1)."""
    fmu = ensure_fmu("MCATune.ClassicalWashout")
    p = washout_defaults(fmu)
    slow = min(min(p[f"thpf_wb_{a}"] for a in "xyz"),
               min(p[f"{f}_zeta_{a}"] * p[f"{f}_wn_{a}"] for f in ("thpf", "rhpf", "lpf")
                   for a in "xyz" if f"{f}_wn_{a}" in p))
    assert slow == p["thpf_wb_y"] == 0.3
    assert _slowest_decay(linear_model(fmu, p)) == pytest.approx(0.3, rel=1e-9)
    assert _slowest_decay(linear_model(fmu, {**p, **TUNED})) == pytest.approx(0.2, rel=1e-9)


def test_l1_norm_of_a_washout_channel_is_the_same_through_either_library():
    fmu = ensure_fmu("MCATune.ClassicalWashout")
    sys_ = linear_model(fmu, {**washout_defaults(fmu), **TUNED})
    siso = sys_.subsystem("y", "f_y")
    ss = control.ss(sys_.A, sys_.B[:, [1]], sys_.C[[sys_.outputs.index("y")], :],
                    sys_.D[[sys_.outputs.index("y")], [1]])
    want = float(impulse_norms(ss.A, ss.B, ss.C, ss.D)["l1"][0, 0])
    assert l1_norm(siso) == pytest.approx(want, rel=1e-10)
    assert l1_norm(ss) == pytest.approx(want, rel=1e-10)


# -- transfer functions --------------------------------------------------------------------

VESTIBULAR = {
    "canal": (canal_transfer_function(5.9, 80.0, 0.005), control.tf(
        [80.0 * 5.9, 0, 0], np.polymul(np.polymul([80.0, 1], [5.9, 1]), [0.005, 1]))),
    "otolith": (otolith_transfer_function(0.4, 13.2, 5.33, 0.66), control.tf(
        [0.4 * 13.2, 0.4], np.polymul([5.33, 1], [0.66, 1]))),
}


@pytest.mark.parametrize("name", sorted(VESTIBULAR))
def test_vestibular_transfer_functions_equal_python_controls(name):
    ours, ref = VESTIBULAR[name]
    assert isinstance(ours, TransferFunction)
    w = np.geomspace(1e-3, 1e3, 120)
    want = control.frequency_response(ref, w).complex.ravel()
    np.testing.assert_allclose(ours.frequency_response(w), want, rtol=1e-10, atol=0)
    _same_roots(ours.poles(), control.poles(ref), 1e-10)
    _same_roots(ours.zeros(), control.zeros(ref), 1e-10)
    # its state-space form is python-control's (scipy's tf2ss), response and L1 norm
    ss = ours.to_linear_model()
    np.testing.assert_allclose(ss.frequency_response(w)[:, 0, 0], want, rtol=1e-10, atol=0)
    ref_ss = control.ss(ref)
    l1_ref = float(impulse_norms(ref_ss.A, ref_ss.B, ref_ss.C, ref_ss.D)["l1"][0, 0])
    assert l1_norm(ours) == pytest.approx(l1_ref, rel=1e-10)
    assert l1_norm(ref) == pytest.approx(l1_ref, rel=1e-10)
    back = ours.to_control()
    np.testing.assert_array_equal(back.num[0][0], ours.num)
    np.testing.assert_array_equal(back.den[0][0], ours.den)


@pytest.mark.parametrize("name", sorted(VESTIBULAR))
def test_bode_data_of_ours_and_of_python_controls_agree(name):
    ours, ref = VESTIBULAR[name]
    w = np.geomspace(0.01, 100.0, 25)
    g_ref, p_ref = bode_data(ref, w)
    for sys_ in (ours, ours.to_linear_model()):
        g, p = bode_data(sys_, w)
        np.testing.assert_allclose(g, g_ref, rtol=1e-10)
        np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-8)
    # and python-control's own magnitude and phase, wrapped
    mag, phase, _ = control.frequency_response(ref, w)
    np.testing.assert_allclose(g_ref, np.ravel(mag), rtol=1e-10)
    wrapped = np.angle(np.exp(1j * np.radians(p_ref)))
    np.testing.assert_allclose(wrapped, np.angle(np.exp(1j * np.ravel(phase))), atol=1e-9)


def test_a_transfer_function_state_space_is_scipys_controllable_form():
    tf = TransferFunction([2.0, 3.0, 0.5], [4.0, 2.0, 1.0])  # proper with a direct term
    ss = tf.to_linear_model()
    ref = control.ss(control.tf([2.0, 3.0, 0.5], [4.0, 2.0, 1.0]))
    for m in "ABCD":
        np.testing.assert_allclose(getattr(ss, m), getattr(ref, m), rtol=1e-15, atol=1e-15)
    with pytest.raises(ValueError, match="improper"):
        TransferFunction([1.0, 0.0, 0.0], [1.0, 1.0]).to_linear_model()


# -- the API boundary ----------------------------------------------------------------------


def test_mt_linear_model_gives_python_control_the_same_model():
    fmu = ensure_fmu("MCATune.ClassicalWashout")
    ss = mt.linear_model("MCATune.ClassicalWashout", {"ta_scale_y": 0.5})
    ours = linear_model(fmu, {"ta_scale_y": 0.5})
    assert isinstance(ss, control.StateSpace) and ss.input_labels == ours.input_labels
    np.testing.assert_array_equal(ss.A, ours.A)
    np.testing.assert_array_equal(ss.D, ours.D)
    with pytest.raises(ConfigError, match="must end in .fmu"):
        mt.linear_model(Path("ClassicalWashout"))


# -- what the commands import --------------------------------------------------------------

HEAVY = ("control", "scipy.signal")
WATCH = ("import atexit, sys\n"
         "atexit.register(lambda: print('LOADED', sorted(m for m in {heavy!r} "
         "if m in sys.modules)))\n"
         "from mcatune.cli import main\n"
         "sys.exit(main(sys.argv[1:]))\n")


def _loaded(tmp: Path, *argv: str) -> list[str]:
    """The heavy modules a command left in ``sys.modules`` when it ended (fresh process,
    the user's environment)."""
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    done = subprocess.run([sys.executable, "-c", WATCH.format(heavy=HEAVY), *argv],
                          capture_output=True, text=True, cwd=tmp, env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    line = [x for x in done.stdout.splitlines() if x.startswith("LOADED ")][-1]
    return ast.literal_eval(line.removeprefix("LOADED "))


@pytest.mark.slow
def test_tune_with_its_verdict_and_report_never_import_python_control(tmp_path):
    """The verdict's OMCT tests run on the numpy model (its frequency table must be in the
    report), and neither command loads python-control or scipy.signal."""
    trace = short_surge(tmp_path / "short.csv", samples=201)
    cfg = tmp_path / "small.toml"
    cfg.write_text(f"""
[run]
name = "small"
output_dir = "{tmp_path / 'runs'}"
seed = 2

[trace]
path = "{trace}"

[search]
free = ["ta_scale_y", "lpf_wn_y"]

[optimizer]
names = ["montecarlo"]
max_evaluations = 4

[execution]
kind = "serial"
""")
    assert _loaded(tmp_path, "tune", str(cfg), "--no-progress", "--no-report") == []
    run_dir = tmp_path / "runs" / "small"
    assert _loaded(tmp_path, "report", str(run_dir), "--out", str(tmp_path / "rep")) == []
    html = (tmp_path / "rep" / "report.html").read_text()
    assert "surge" in html.lower() and "OMCT" in html
