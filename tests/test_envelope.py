"""The envelope certificate (mcatune/evaluation/envelope.py, certifier.py) against closed
forms and the real FMUs."""

from __future__ import annotations

import math
from pathlib import Path

import control
import numpy as np
import pytest
from scipy.integrate import quad

from mcatune.builder import ensure_fmu
from mcatune.conventions import MOTION, G
from mcatune.errors import ConfigError
from mcatune.evaluation.certifier import EnvelopeCertifier, simulated_fraction
from mcatune.evaluation.envelope import (
    EnvelopeSpec,
    _lowpass2_l1,
    _lowpass2_rate,
    free_tilt_spread,
    impulse_norms,
    l1_norm,
)
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.signals.traces import save_trace, trace_from_arrays


@pytest.fixture(scope="module")
def setup(tmp_path_factory) -> EvaluationSetup:
    return EvaluationSetup(washout_fmu=ensure_fmu("MCATune.ClassicalWashout"),
                           platform_fmu=ensure_fmu("MCAPlatforms.Hexapod6DOF"),
                           trace_path=Path("unused.csv"))


# ---------------------------------------------------------------- 1. the L1 norm


@pytest.mark.parametrize("zeta", [0.2, 0.7, 1.0, 1.5])
def test_l1_norm_of_second_order_high_pass_matches_quadrature(zeta: float) -> None:
    """k s^2/(s^2 + 2 zeta wn s + wn^2) minus its feedthrough k: h = k d/dt of the
    low-pass's -wn^2... written out by hand and integrated by scipy's quad."""
    wn, k = 2.0, 0.8
    sys = control.tf([k, 0, 0], [1, 2 * zeta * wn, wn**2])

    def h(t: float) -> float:  # impulse response without the k delta(t) term
        if zeta < 1:
            wd = wn * math.sqrt(1 - zeta**2)
            a = zeta * wn
            # H - k = -k (2 zeta wn s + wn^2)/(s^2 + 2 zeta wn s + wn^2)
            return -k * math.exp(-a * t) * (2 * a * math.cos(wd * t)
                                             + (wn**2 - 2 * a * a) / wd * math.sin(wd * t))
        if zeta == 1:
            return -k * math.exp(-wn * t) * (2 * wn - wn**2 * t)
        r = math.sqrt(zeta**2 - 1)
        p1, p2 = -wn * (zeta - r), -wn * (zeta + r)
        # residues of -k (2 zeta wn s + wn^2)/((s - p1)(s - p2))
        c1 = -k * (2 * zeta * wn * p1 + wn**2) / (p1 - p2)
        c2 = -k * (2 * zeta * wn * p2 + wn**2) / (p2 - p1)
        return c1 * math.exp(p1 * t) + c2 * math.exp(p2 * t)

    # check the hand-written h against python-control once (so the reference is right)
    t = np.linspace(0, 5, 501)
    _, y = control.impulse_response(control.tf([-k * 2 * zeta * wn, -k * wn**2],
                                               [1, 2 * zeta * wn, wn**2]), t)
    assert np.allclose(y, [h(v) for v in t], atol=1e-6)
    expected = k + quad(lambda v: abs(h(v)), 0, 60, limit=400)[0]
    assert l1_norm(sys) == pytest.approx(expected, rel=2e-4)


def test_l1_norm_of_a_low_pass_is_its_dc_gain_without_overshoot() -> None:
    """A low-pass with a non-negative impulse response: ||h||_1 = H(0) exactly."""
    assert l1_norm(control.tf([3.0 * 4.0], [1, 4.0, 4.0])) == pytest.approx(3.0, rel=1e-4)


def test_coarsened_grid_matches_the_closed_form_with_far_fewer_samples() -> None:
    """h(t) = a exp(-p t) - b exp(-q t), poles 100x apart: the step doubles once the fast
    mode has died out: the L1 norm (one sign change, closed form) and the DC gain are
    within 1e-4 of the uniform grid's accuracy, on a twentieth of its samples."""
    a_, p_, b_, q_ = 20.0, 20.0, 0.5, 0.2
    t0 = math.log(a_ / b_) / (p_ - q_)  # the zero crossing

    def prim(t: float) -> float:  # an antiderivative of h
        return -a_ / p_ * math.exp(-p_ * t) + b_ / q_ * math.exp(-q_ * t)

    exact_l1 = (prim(t0) - prim(0.0)) + prim(t0)  # int_0^t0 h - int_t0^inf h
    exact_dc = a_ / p_ - b_ / q_
    a, b = np.diag([-p_, -q_]), np.array([[1.0], [1.0]])
    c, d = np.array([[a_, -b_]]), np.zeros((1, 1))
    coarse = impulse_norms(a, b, c, d, keep_response=True)
    uniform = impulse_norms(a, b, c, d, keep_response=True, uniform=True)
    for key, exact in (("l1", exact_l1), ("dc", exact_dc)):
        # the first step's trapezoidal error (|lambda| dt = 0.1 on a 400/s slope: <1e-3)
        # is the uniform grid's too; the coarse tail (|lambda| dt <= 1/20) adds < 1e-4
        err_c, err_u = abs(coarse[key][0, 0] - exact), abs(uniform[key][0, 0] - exact)
        assert err_u <= 1e-3 * abs(exact)
        assert err_c <= err_u + 1e-4 * abs(exact)
    # both parts of |h| are convex: the trapezoidal rule overestimates, a bound stays one
    assert coarse["l1"][0, 0] >= exact_l1
    assert coarse["t"].size * 20 < uniform["t"].size
    assert np.all(np.diff(coarse["t"]) > 0) and coarse["t"][-1] >= uniform["t"][-1] - 1e-9
    # the free-tilt spread on the coarse grid against the uniform one (same integrals)
    for grid in (coarse, uniform):
        grid["spread"] = free_tilt_spread(grid["h"][:, :, 0], d[:, 0], grid["l1"][:, 0],
                                          grid["t"], q_, 0.05, 0.01)
    assert coarse["spread"] == pytest.approx(uniform["spread"], rel=1e-4)


def test_block_and_mixed_norms_match_the_sampled_matrix_exponential() -> None:
    """impulse_norms splits the model into its independent blocks and mixes the outputs
    (``mix``) only where an input reaches several: against ``mix C expm(A t) B`` at every
    sample time (scipy), summed by the same trapezoidal weights. The model: three blocks
    in shuffled state order (one 2nd-order pair, one 3-state chain, one 1-state lag), an
    input feeding two blocks, one reaching two outputs, a state no output sees, a mixing
    matrix with a zero."""
    import scipy.linalg

    rng = np.random.default_rng(3)
    a = np.zeros((7, 7))
    a[np.ix_([0, 4], [0, 4])] = [[0.0, 1.0], [-4.0, -1.2]]  # block 1
    a[np.ix_([1, 5, 2], [1, 5, 2])] = [[-3.0, 0, 0], [1.0, -0.7, 0], [0, 0.5, -2.0]]
    a[3, 3] = -0.9  # block 3
    a[6, 6] = -5.0  # seen by no output
    b = np.zeros((7, 4))
    b[4, 0] = 2.0  # block 1 only
    b[1, 1] = 1.0  # block 2: reaches outputs 1 and 2
    b[3, 2], b[4, 2] = 0.7, -0.3  # blocks 1 and 3
    b[6, 3] = 1.0  # only the unseen state
    c = np.zeros((3, 7))
    c[0, 0] = 1.0
    c[1, 5], c[2, 2], c[2, 3] = 1.5, 1.0, -0.4
    d = rng.normal(size=(3, 4)) * (rng.random((3, 4)) < 0.5)
    mix = rng.normal(size=(5, 3))
    mix[1, 2] = 0.0
    r = impulse_norms(a, b, c, d, keep_response=True, mix=mix)
    ref = np.stack([mix @ c @ scipy.linalg.expm(a * t) @ b for t in r["t"]])
    assert r["h"].shape == ref.shape
    assert np.allclose(r["h"], ref, rtol=1e-10, atol=1e-13)
    w = r["w"]
    l1 = np.abs(mix @ d) + np.tensordot(w, np.abs(ref), axes=1) + np.abs(ref[-1]) / r["sigma"]
    assert np.allclose(r["l1"], l1, rtol=1e-10, atol=1e-14)
    assert np.allclose(r["dc"], mix @ d + np.tensordot(w, ref, axes=1), rtol=1e-10,
                       atol=1e-14)
    assert np.all(r["l1"][:, 3] == np.abs(mix @ d)[:, 3])  # the unseen state adds nothing
    # the identity mix is the model itself; a subset of the responses keeps its columns
    plain = impulse_norms(a, b, mix @ c, mix @ d, keep_response=[2, 0])
    assert np.allclose(plain["l1"], r["l1"], rtol=1e-12)
    assert np.allclose(plain["h"], r["h"][:, :, [2, 0]], rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("zeta", [0.15, 0.5, 0.9, 1.0, 1.4])
def test_low_pass_closed_forms_match_the_numerical_norms(zeta: float) -> None:
    """The tilt path's LPF: ||h||_1 and ||h'||_1 (its rate) in closed form."""
    wn = 3.0
    assert _lowpass2_l1(zeta) == pytest.approx(
        l1_norm(control.tf([wn**2], [1, 2 * zeta * wn, wn**2])), rel=2e-3)
    assert wn * _lowpass2_rate(zeta) == pytest.approx(
        l1_norm(control.tf([wn**2, 0], [1, 2 * zeta * wn, wn**2])), rel=2e-3)


# ---------------------------------------------------------------- 2. the worst case


@pytest.mark.parametrize("spec", [EnvelopeSpec(f_z=(G - 0.6, G + 0.4)),
                                  EnvelopeSpec(w_z=(-0.1, 0.25))],
                         ids=["heave", "yaw"])
def test_bang_bang_input_reaches_the_bound_on_a_linear_channel(setup, spec) -> None:
    cert = EnvelopeCertifier(setup, spec, Evaluator)
    params = {"thpf_wn_z": 2.0, "rhpf_wn_z": 0.7}
    trace = cert.worst_case_trace(params)
    # the trace stays inside the envelope (with rest) and uses only its ends
    for k, name in enumerate(MOTION):
        lo, hi = cert.ranges[name]
        assert np.all(trace.motion[:, k] >= lo - 1e-12)
        assert np.all(trace.motion[:, k] <= hi + 1e-12)
    result = cert.confirm(params)
    assert result.confirmed_stroke_fraction is not None
    assert 0.05 < result.bound_stroke_fraction < 0.9  # in the linear range, off the stops
    assert result.confirmed_stroke_fraction <= result.bound_stroke_fraction * (1 + 1e-3)
    assert result.confirmed_stroke_fraction == pytest.approx(
        result.bound_stroke_fraction, rel=0.01)


# ---------------------------------------------------------------- 3. random inputs


def smooth_random(rng: np.random.Generator, t: np.ndarray, lo: float, hi: float,
                  rest: float) -> np.ndarray:
    """A smooth signal inside [lo, hi]: a few random sines, squashed by tanh, faded in
    from rest."""
    x = np.zeros_like(t)
    for _ in range(5):
        w = rng.uniform(0.1, 6.0)
        x += rng.normal() * np.sin(w * t + rng.uniform(0, 2 * np.pi))
    x = np.tanh(1.5 * x / np.std(x))  # in (-1, 1), often near the ends
    mid, rad = 0.5 * (lo + hi), 0.5 * (hi - lo)
    fade = np.clip(t / 2.0, 0, 1)
    return rest + fade * (mid + rad * x - rest)


@pytest.mark.parametrize("spec, params", [
    (EnvelopeSpec(f_z=(G - 0.8, G + 0.8), w_x=(-0.02, 0.02), w_y=(-0.02, 0.02),
                  w_z=(-0.15, 0.15)), {}),
    (EnvelopeSpec(f_x=(-1.5, 1.5), f_y=(-2.0, 1.2), f_z=(G - 1.0, G + 1.0),
                  w_x=(-0.05, 0.05), w_y=(-0.05, 0.05), w_z=(-0.2, 0.2)),
     {"ta_scale_x": 0.3, "ta_scale_y": 0.3, "ta_scale_z": 0.3}),
], ids=["no-tilt", "all-channels"])
def test_random_inputs_inside_the_envelope_never_exceed_the_bound(setup, spec, params
                                                                  ) -> None:
    """Four smooth random signals per case (seeded): no actuator goes further, either way,
    than the bound (no-tilt: bound 1.07 of the half stroke, the signals reach ~0.34, the
    bang-bang input 0.91; all channels: bound 6.7, the signals ~0.7)."""
    cert = EnvelopeCertifier(setup, spec, Evaluator)
    bound = cert.bound(params)
    assert math.isfinite(bound.bound_stroke_fraction)
    rng = np.random.default_rng(7)
    t = np.arange(3001) * 0.01
    peaks = []
    for n in range(4):
        motion = np.column_stack([smooth_random(rng, t, *cert.ranges[c], rest)
                                  for c, rest in zip(MOTION, (0, 0, G, 0, 0, 0),
                                                     strict=True)])
        trace = trace_from_arrays(t, motion, f"random{n}")
        with Evaluator(setup, trace=trace, quiet=True) as ev:
            result = ev.evaluate(params)
        kin = cert.platform
        for i in range(len(kin.names)):
            for sign in (0, 1):
                peaks.append(simulated_fraction(kin, result, i, sign))
    assert max(peaks) > 0.05  # the signals do move the platform
    assert max(peaks) <= bound.bound_stroke_fraction


DEMO = EnvelopeSpec(f_x=(-6.0, 6.0), f_y=(-8.0, 5.0), f_z=(4.9, 14.7), w_z=(-0.5, 0.5))


def scaled(k: float) -> dict[str, float]:
    """benchmarks/envelope.py's scaled sets: TA scales and the yaw RA scale 0.5 k, tilt
    limits 0.02 rad."""
    p = {n: 0.5 * k for n in ("ta_scale_x", "ta_scale_y", "ta_scale_z", "ra_scale_z")}
    p.update(tc_tilt_limit_x=0.02, tc_tilt_limit_y=0.02)
    return p


def bang_random(rng: np.random.Generator, t: np.ndarray, lo: float, hi: float,
                rest: float) -> np.ndarray:
    """A bang-bang-like signal: at rest, then switching between the ends of [lo, hi] after
    random dwells (0.05 .. 4 s), now and then at a random level inside."""
    x = np.full_like(t, rest)
    i = int(rng.integers(1, 50))
    while i < len(t):
        n = max(1, int(rng.exponential(rng.choice([0.3, 1.5])) / 0.01) + 5)
        level = rng.choice([lo, hi]) if rng.random() < 0.85 else rng.uniform(lo, hi)
        x[i:i + n] = level
        i += n
    return x


@pytest.fixture(scope="module")
def demo(setup) -> EnvelopeCertifier:
    return EnvelopeCertifier(setup, DEMO, Evaluator)


def test_stopped_fixed_point_bounds_the_plain_iteration(demo, monkeypatch) -> None:
    """The rotation remainders' iteration stopped early at a verified post-fixed point
    (certifier.FIXED_POINT_TRY) never gives a smaller bound than the plain iteration to
    1e-12, and a near-feasible set's bound is the same to 1e-6; the coarsened impulse
    grid's bound is within 3e-4 of the uniform grid's."""
    import mcatune.evaluation.certifier as certifier

    sets = [{}, scaled(0.1), scaled(0.05), scaled(0.025)]
    stopped = [demo.bound(p).bound_stroke_fraction for p in sets]
    monkeypatch.setattr(certifier, "FIXED_POINT_TRY", 0.0)
    plain = [demo.bound(p).bound_stroke_fraction for p in sets]
    for s_, p_ in zip(stopped, plain, strict=True):
        assert s_ >= p_ * (1 - 1e-12)
        assert s_ == pytest.approx(p_, rel=1e-6 if p_ < 2 else 1e-3)
    uniform_norms = certifier.impulse_norms
    monkeypatch.setattr(certifier, "impulse_norms",
                        lambda *a, **k: uniform_norms(*a, **{**k, "uniform": True}))
    for s_, p in zip(stopped, sets, strict=True):
        assert s_ == pytest.approx(demo.bound(p).bound_stroke_fraction, rel=3e-4)


@pytest.mark.parametrize("k, linear", [(0.1, [False, False]), (0.05, [True, False]),
                                       (0.025, [True, True]), (0.01, [True, True])])
def test_tilt_regimes_on_the_demo_envelope(demo, k, linear) -> None:
    """The scaled sets: a tilt path is linear (its clamp and rate limiter provably
    inactive) once its low-passed force cannot reach the 0.02 rad limit (f_y's -8 m/s^2
    at k = 0.05 reaches 0.0204 rad), free (angle- or rate-bounded) otherwise."""
    model = demo._model(scaled(k))
    assert [p.linear for p in model.paths] == linear
    for p in model.paths:
        assert p.angle <= 0.02 and p.rate <= 0.0523599 + 1e-12


@pytest.mark.parametrize("label, params", [("defaults", {})] + [
    (f"k={k:g}", scaled(k)) for k in (0.1, 0.05, 0.025)] + [
    ("k=0.05 slow tilt", {**scaled(0.05), "lpf_wn_x": 1.0, "lpf_wn_y": 1.0,
                          "lpf_zeta_x": 0.5, "tc_tilt_scale_y": 1.6}),
    ("k=0.1 fast tilt", {**scaled(0.1), "rl_rate_limit_x": 0.2, "rl_rate_limit_y": 0.2,
                         "tc_tilt_limit_x": 0.1, "tc_tilt_limit_y": 0.1})])
@pytest.mark.slow
def test_no_input_inside_the_demo_envelope_exceeds_the_bound(setup, demo, label, params
                                                             ) -> None:
    """The bound against the simulated bang-bang worst case of its linear model and against
    eight random inputs (seeded: four smooth, four bang-bang-like) through the real washout
    and platform FMUs, on every actuator either way, with f_x and f_y in the envelope."""
    cert = demo.confirm(params)
    bound = cert.bound_stroke_fraction
    assert cert.confirmed_stroke_fraction <= bound
    rng = np.random.default_rng(11)
    t = np.arange(4001) * 0.01
    peaks = []
    for n in range(8):
        make = smooth_random if n < 4 else bang_random
        motion = np.column_stack([make(rng, t, *demo.ranges[c], rest)
                                  for c, rest in zip(MOTION, (0, 0, G, 0, 0, 0),
                                                     strict=True)])
        with Evaluator(setup, trace=trace_from_arrays(t, motion, f"r{n}"), quiet=True) as ev:
            result = ev.evaluate(params)
        kin = demo.platform
        peaks += [simulated_fraction(kin, result, i, sign)
                  for i in range(len(kin.names)) for sign in (0, 1)]
    assert max(peaks) > 0.02
    assert max(peaks) <= bound


# ---------------------------------------------------------------- 4. the table


@pytest.mark.parametrize("table, words", [
    ({"f_x": [3.0, -3.0]}, "min <= max"),
    ({"f_y": [float("nan"), 1.0]}, "finite"),
    ({"f_q": [0.0, 1.0]}, "unknown key"),
    ({"w_z": [0.0, float("inf")]}, "finite"),
    ({"f_x": [1.0]}, "f_x"),
])
def test_spec_rejects_bad_tables(table, words) -> None:
    with pytest.raises(ConfigError, match=words):
        EnvelopeSpec.from_table(table)
    with pytest.raises(ValueError):
        EnvelopeSpec.model_validate(table)


def test_spec_ranges_rest_and_traces(tmp_path) -> None:
    t = np.arange(201) * 0.01
    motion = np.tile([0.0, 0.0, G, 0.0, 0.0, 0.0], (201, 1))
    motion[:, 0] = 7.0 * np.sin(t)
    motion[:, 5] = -0.9 * t
    save_trace(trace_from_arrays(t, motion, "hard"), tmp_path / "hard.csv")
    spec = EnvelopeSpec.from_table({"f_x": [-6, 6], "traces": ["hard.csv"]})
    ranges = spec.ranges(tmp_path)
    assert ranges["f_x"] == pytest.approx((-6.0, 7.0), abs=1e-3)
    assert ranges["f_z"] == pytest.approx((G, G))
    assert ranges["w_z"] == pytest.approx((-1.8, 0.0))
    assert ranges["f_y"] == (0.0, 0.0)
    assert EnvelopeSpec().ranges() == {n: (r, r) for n, r in
                                      zip(MOTION, (0, 0, G, 0, 0, 0), strict=True)}


def test_certifier_linearisation_is_the_frequency_layers(demo) -> None:
    """The certifier's linearisation (the frequency layer's one call: rest point, Jacobians
    and limit operands composed) gives the step-by-step path's matrices exactly, and its
    errors where that raises."""
    from mcatune.frequency.linear import ActiveLimitError
    from mcatune.frequency.linear import linearise_exact as linearise

    for params in ({}, {"thpf_wn_x": 3.0, "ta_scale_y": 1.0, "rhpf_zeta_z": 0.9},
                   {**scaled(0.05), "lpf_wn_x": 1.0}):
        fast, ref = demo._linearise(params), linearise(demo.equations, params)
        for m in "ABCD":
            assert np.array_equal(np.asarray(getattr(fast, m)), np.asarray(getattr(ref, m)))
        assert list(fast.output_labels) == list(ref.output_labels)
    with pytest.raises(ActiveLimitError) as fast_err:
        demo._linearise({"rl_rate_limit_x": 0.0})
    with pytest.raises(ActiveLimitError) as ref_err:
        linearise(demo.equations, {"rl_rate_limit_x": 0.0})
    assert str(fast_err.value) == str(ref_err.value)


def test_adaptive_washout_is_refused_in_one_line(setup) -> None:
    from dataclasses import replace

    adaptive = replace(setup, washout_fmu=ensure_fmu("MCATune.AdaptiveWashout"))
    with pytest.raises(ConfigError, match="classical washout only") as info:
        EnvelopeCertifier(adaptive, EnvelopeSpec(f_x=(-1, 1)), Evaluator)
    assert "\n" not in str(info.value)


def test_record_columns_and_infeasible_defaults(setup) -> None:
    spec = EnvelopeSpec(f_x=(-6, 6), f_y=(-8, 5), f_z=(4.9, 14.7), w_z=(-0.5, 0.5))
    cert = EnvelopeCertifier(setup, spec, Evaluator).bound({})
    assert not cert.feasible and cert.violation > 0 and cert.margin < 0
    rec = cert.to_record()
    assert set(rec) == {"envelope_bound_stroke_fraction", "envelope_margin",
                        "envelope_violation", "envelope_feasible"}
    assert rec["envelope_feasible"] == 0.0
