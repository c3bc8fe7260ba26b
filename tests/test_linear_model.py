"""The washout's linear model derived from its FMU's own equations (mcatune.frequency.linear)
against the hand-written transfer functions of tests/washout_reference.py (the independent
reference), the OMCT tests built on it against a transfer-function composition of that
reference, a platform with an output loop against its servo's closed form, the errors
(active limit, no equations, not at rest), and frequency/ as an import DAG."""

from __future__ import annotations

import ast
import subprocess
import sys
import zipfile
from pathlib import Path

import control
import numpy as np
import pytest
import washout_reference as ref

from mcatune import build_hash
from mcatune.builder import build, ensure_fmu
from mcatune.conventions import MOTION, G
from mcatune.errors import ConfigError
from mcatune.frequency import (
    OMCT_TESTS,
    ActiveLimitError,
    LinearModelUnavailable,
    bode_data,
    frequency_response,
    has_linear_model,
    linear_model,
    omct_fmu,
    omct_model,
    washout_defaults,
)
from mcatune.frequency.omct_catalog import GRAVITY_COUPLING

GRID = np.geomspace(0.05, 100.0, 60)
"""Below 0.05 rad/s the responses of the 3rd-order high-passes fall under 1e-7 and the
state-space evaluation loses relative digits to cancellation (1e-8 at 0.01 rad/s)."""
REFERENCE_OUTPUTS = ("x", "y", "z", "roll", "pitch", "yaw", "a_x", "a_y", "a_z", "tilt_roll",
                     "tilt_pitch")


@pytest.fixture(scope="module")
def washout_fmu() -> Path:
    return ensure_fmu("MCATune.ClassicalWashout")


@pytest.fixture(scope="module")
def defaults(washout_fmu) -> dict[str, float]:
    return washout_defaults(washout_fmu)


def _random_parameters(seed: int) -> dict[str, float]:
    """A parameter set away from the defaults, every filter active and every limit > 0."""
    rng = np.random.default_rng(seed)
    p: dict[str, float] = {}
    for ax in "xyz":
        p[f"ta_scale_{ax}"] = rng.uniform(0.1, 1.0)
        p[f"ra_scale_{ax}"] = rng.uniform(0.1, 1.0)
        p[f"thpf_wn_{ax}"] = rng.uniform(0.3, 5.0)
        p[f"thpf_zeta_{ax}"] = rng.uniform(0.3, 1.5)
        p[f"thpf_gain_{ax}"] = rng.uniform(0.5, 1.0)
        p[f"rhpf_wn_{ax}"] = rng.uniform(0.1, 3.0)
        p[f"rhpf_zeta_{ax}"] = rng.uniform(0.3, 1.5)
        p[f"rhpf_gain_{ax}"] = rng.uniform(0.5, 1.0)
    p["thpf_wb_x"], p["thpf_wb_y"], p["thpf_wb_z"] = rng.uniform(0.05, 1.0), 0.0, 0.7
    for ax in "xy":
        p[f"lpf_wn_{ax}"] = rng.uniform(1.0, 20.0)
        p[f"lpf_zeta_{ax}"] = rng.uniform(0.3, 1.5)
        p[f"lpf_gain_{ax}"] = rng.uniform(0.5, 1.0)
        p[f"tc_tilt_scale_{ax}"] = rng.uniform(0.5, 1.5)
        p[f"tc_tilt_limit_{ax}"] = rng.uniform(0.05, 0.3)
        p[f"rl_rate_limit_{ax}"] = rng.uniform(0.02, 0.2)
    return p


@pytest.mark.parametrize("params", [{}, _random_parameters(7)], ids=["defaults", "random"])
def test_derived_model_equals_the_hand_written_transfer_functions(washout_fmu, defaults,
                                                                  params):
    sys_ = linear_model(washout_fmu, params)
    assert list(sys_.input_labels) == list(MOTION)
    assert set(REFERENCE_OUTPUTS) <= set(sys_.output_labels)
    tfs = ref.washout_transfer_functions(params, defaults=defaults)
    h = frequency_response(sys_, GRID)
    ins, outs = list(sys_.input_labels), list(sys_.output_labels)
    for inp in MOTION:
        for out in REFERENCE_OUTPUTS:
            got = h[:, outs.index(out), ins.index(inp)]
            key = f"{inp}->{out}"
            if key in tfs:
                want = np.squeeze(tfs[key](1j * GRID))
                err = np.max(np.abs(got - want) / np.abs(want))
                assert err < 1e-9, f"{key}: relative error {err:.2e}"
            else:  # the reference says zero to first order
                assert np.max(np.abs(got)) < 1e-12, key


def test_bode_data_of_the_reference_and_of_the_derived_channel_agree(washout_fmu, defaults):
    """Gain and natural phase (anchoring, unwrapping) of one channel both ways."""
    params = _random_parameters(3)
    tf = ref.washout_transfer_functions(params, defaults=defaults)["f_y->y"]
    sys_ = linear_model(washout_fmu, params)
    j, i = list(sys_.input_labels).index("f_y"), list(sys_.output_labels).index("y")
    siso = control.ss(sys_.A, sys_.B[:, [j]], sys_.C[[i], :], sys_.D[[i], [j]])
    w = np.geomspace(0.1, 20.0, 12)
    g_ref, p_ref = bode_data(tf, w)
    g, p = bode_data(siso, w)
    np.testing.assert_allclose(g, g_ref, rtol=1e-9)
    np.testing.assert_allclose(p, p_ref, atol=1e-6)


def _reference_test_tfs(params, defaults, head, gravity) -> dict[str, control.TransferFunction]:
    """The OMCT tests composed from the reference transfer functions with python-control
    algebra (the pre-derivation path): felt = s^2 pose + G tilt + alpha x r, angles by 1/s."""
    w = ref.washout_transfer_functions(params, defaults=defaults)
    s = control.tf("s")
    zero = control.tf([0.0], [1.0])

    def get(key):
        return w.get(key, zero)

    r = np.asarray(head, dtype=float)
    felt = {}
    for u in MOTION:
        x, y, z = get(f"{u}->x"), get(f"{u}->y"), get(f"{u}->z")
        roll, pitch, yaw = get(f"{u}->roll"), get(f"{u}->pitch"), get(f"{u}->yaw")
        rates = [s * pitch, s * roll, s * yaw]
        al = [s * v for v in rates]
        f = [s * s * x - G * roll + al[1] * r[2] - al[2] * r[1],
             s * s * y + G * pitch + al[2] * r[0] - al[0] * r[2],
             s * s * z + al[0] * r[1] - al[1] * r[0]]
        for name, v in zip(MOTION, f + rates, strict=True):
            felt[f"{u}->{name}"] = v
    out = {}
    for test in OMCT_TESTS:
        h = felt[f"{test.input}->{test.output}"]
        if test.input_kind == "angle":
            h = s * h
            if gravity and test.input in GRAVITY_COUPLING:
                f_name, df = GRAVITY_COUPLING[test.input]
                h = h + df * felt[f"{f_name}->{test.output}"]
        if test.output_kind == "angle":
            h = h / s
        out[test.id] = h
    return out


@pytest.mark.parametrize("head, gravity", [((0, 0, 0), False), ((0.1, 0.2, 0.9), True)])
def test_omct_model_equals_the_reference_composition(washout_fmu, defaults, head, gravity):
    params = _random_parameters(11)
    res = omct_model(params, fmu_path=washout_fmu, head_offset_m=head,
                     gravity_in_rotation_tests=gravity)
    tfs = _reference_test_tfs(params, defaults, head, gravity)
    for test in OMCT_TESTS:
        pts = res.points[res.points["test"] == test.id]
        w = pts["frequency_rad_s"].to_numpy()
        want = np.array([complex(np.squeeze(tfs[test.id](1j * wi))) for wi in w])
        np.testing.assert_allclose(pts["gain"], np.abs(want), rtol=1e-8, err_msg=test.id)
        # the natural phase is the reference's angle on some 360-deg branch
        diff = (pts["phase_deg"].to_numpy() - np.degrees(np.angle(want)) + 180) % 360 - 180
        assert np.max(np.abs(diff)) < 1e-6, test.id


def test_natural_phase_anchors_high_and_low_passes(washout_fmu):
    res = omct_model(fmu_path=washout_fmu, tests=["pitch", "surge_to_pitch"],
                     frequencies_rad_s=[0.1, 100.0])
    pitch = res.points[res.points["test"] == "pitch"]["phase_deg"].to_numpy()
    tilt = res.points[res.points["test"] == "surge_to_pitch"]["phase_deg"].to_numpy()
    # angle/angle through a 2nd-order high-pass: +180 deg far below its break, 0 far above
    assert 90 < pitch[0] <= 180 and abs(pitch[1]) < 10
    # force -> tilt (a low-pass with a 1/(T s + 1) tracker): 0 deg at low frequency, lagging
    assert abs(tilt[0]) < 10 and tilt[1] < -90


def test_an_active_limit_is_named(washout_fmu):
    with pytest.raises(ActiveLimitError, match="rl_rate_limit_x") as exc:
        linear_model(washout_fmu, {"rl_rate_limit_x": 0.0})
    assert "\n" not in str(exc.value)
    with pytest.raises(ActiveLimitError, match="tc_tilt_limit_y"):
        linear_model(washout_fmu, {"tc_tilt_limit_y": 0.0})


def _finite_difference_model(eq, parameters, step=1e-6):
    """A, B, C, D by central differences of the FMU's equations at their rest point (the
    state ``init`` gives with the inputs at rest): independent of CasADi's derivatives."""
    p = eq.parameter_vector(parameters)
    u0 = eq.rest_inputs()
    x0 = np.asarray(eq.init(u0, p, 0.0)[0], dtype=float).ravel()
    z = np.zeros(0)

    def f(x, u):
        dx, y, _ = eq.model(x, u, p, 0.0, z)
        return np.concatenate([np.asarray(dx, float).ravel(), np.asarray(y, float).ravel()])

    def jac(point, other, first):
        cols = []
        for k in range(point.size):
            h = step * max(1.0, abs(point[k]))
            e = np.zeros(point.size)
            e[k] = h
            hi = f(point + e, other) if first else f(other, point + e)
            lo = f(point - e, other) if first else f(other, point - e)
            cols.append((hi - lo) / (2 * h))
        return np.array(cols).T

    jx, ju = jac(x0, u0, True), jac(u0, x0, False)
    nx = x0.size
    return jx[:nx], ju[:nx], jx[nx:], ju[nx:]


@pytest.mark.parametrize("model, params", [
    ("MCATune.ClassicalWashout", {}), ("MCATune.ClassicalWashout", _random_parameters(3)),
    ("MCATune.ClassicalWashout", _random_parameters(11)), ("MCATune.AdaptiveWashout", {}),
    ("MCATune.CoordinatedAdaptiveWashout", {})])
def test_one_call_linearisation_is_the_step_by_step_path_and_the_finite_differences(
        model, params):
    """RestLinearisation (the rest point, its checks and the Jacobians in one CasADi call,
    what linear_model, the certifier, the OMCT penalty and the reach use) gives the
    step-by-step path's matrices bit for bit, and agrees with central differences of the
    FMU's equations (an independent derivative) to 1e-6."""
    from mcatune.frequency.linear import RestLinearisation, linearise_exact, load_equations

    eq = load_equations(ensure_fmu(model))
    fast = RestLinearisation.for_equations(eq)(params)
    assert fast is not None  # the one call decided: no limit near at rest
    exact = linearise_exact(eq, params)
    for m in "ABCD":
        np.testing.assert_array_equal(getattr(fast, m), getattr(exact, m), err_msg=m)
    assert (fast.inputs, fast.outputs, fast.states, fast.name) == (
        exact.inputs, exact.outputs, exact.states, exact.name)
    for m, fd in zip("ABCD", _finite_difference_model(eq, params), strict=True):
        np.testing.assert_allclose(getattr(fast, m), fd, rtol=1e-6, atol=1e-6, err_msg=m)


def test_one_call_linearisation_leaves_limits_and_loops_to_the_exact_path(washout_fmu):
    """Where a limit is active at rest the one call returns None and linear_model raises the
    step-by-step path's error; a platform with an output loop has no one-call
    linearisation; threads sharing one get each their own parameter set's model."""
    from concurrent.futures import ThreadPoolExecutor

    from mcatune.frequency.linear import RestLinearisation, linearise_exact, load_equations

    eq = load_equations(washout_fmu)
    fast = RestLinearisation.for_equations(eq)
    assert fast is RestLinearisation.for_equations(eq)  # one per equations
    assert fast({"rl_rate_limit_x": 0.0}) is None
    assert fast({"tc_tilt_limit_y": 0.0}) is None
    assert RestLinearisation.for_equations(load_equations(ensure_fmu("MCAPlatforms.Rig3DOF"))
                                           ) is None
    sets = [_random_parameters(seed) for seed in range(8)]
    expected = [linearise_exact(eq, p).A for p in sets]
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda k: fast(sets[k % 8]).A, range(64)))
    for k, a in enumerate(got):
        np.testing.assert_array_equal(a, expected[k % 8])


def test_bad_parameters_and_a_point_that_is_not_rest(washout_fmu):
    with pytest.raises(ConfigError, match="not parameters of MCATune.ClassicalWashout: thpf_wn"):
        linear_model(washout_fmu, {"thpf_wn": 1.0})
    # free fall (f_z = 0) is no equilibrium: the heave high-pass sees a 1 g step
    with pytest.raises(ConfigError, match="not at rest"):
        linear_model(washout_fmu, inputs={"f_z": 0.0})
    # the shell's step is not a parameter of the equations and is ignored
    a = linear_model(washout_fmu, {"solver_step_s": 0.001})
    b = linear_model(washout_fmu)
    np.testing.assert_array_equal(a.A, b.A)


def test_every_exporter_fmu_carries_its_equations_and_they_are_in_the_build_hash(washout_fmu):
    from mcatune.frequency import linear

    assert has_linear_model(washout_fmu)
    assert linear.RESOURCE == build.LINEAR_RESOURCE and linear.FORMAT == build.LINEAR_FORMAT
    assert Path(build.__file__).resolve() in build_hash.EXPORTER_SOURCES
    with zipfile.ZipFile(washout_fmu) as zf:
        assert build.LINEAR_RESOURCE in zf.namelist()


def test_a_platform_with_an_output_loop_linearises_to_its_servo():
    """Rig3DOF: pose from actuator lengths by a Newton-solved loop (implicit-function
    theorem here); each actuator is w^2/(s^2 + 2 zeta w s + w^2) and the kinematics cancel,
    so commanded -> actual (z, roll, pitch) is that servo on the diagonal."""
    fmu = ensure_fmu("MCAPlatforms.Rig3DOF")
    sys_ = linear_model(fmu)
    p = washout_defaults(fmu)
    wn, zeta = p["servo_w"], p["servo_zeta"]
    s = 1j * GRID
    servo = wn**2 / (s * s + 2 * zeta * wn * s + wn**2)
    h = frequency_response(sys_, GRID)
    ins, outs = list(sys_.input_labels), list(sys_.output_labels)
    for cmd in ("cmd_z", "cmd_roll", "cmd_pitch"):
        for out in ("z", "roll", "pitch"):
            got = h[:, outs.index(out), ins.index(cmd)]
            if cmd == f"cmd_{out}":
                np.testing.assert_allclose(got, servo, rtol=1e-9, err_msg=out)
            else:
                assert np.max(np.abs(got)) < 1e-12, (cmd, out)


def test_an_fmu_without_equations_says_so_and_omct_runs_through_the_fmu(washout_fmu, tmp_path):
    bare = tmp_path / "NoEquations.fmu"
    with zipfile.ZipFile(washout_fmu) as src, zipfile.ZipFile(bare, "w") as dst:
        for item in src.infolist():
            if item.filename != build.LINEAR_RESOURCE:
                dst.writestr(item, src.read(item.filename))
    assert not has_linear_model(bare)
    with pytest.raises(LinearModelUnavailable, match="no linear model") as exc:
        linear_model(bare)
    assert "\n" not in str(exc.value)
    res = omct_fmu(None, bare, tests=["pitch"], frequencies_rad_s=[1.0])
    row = res.points.iloc[0]
    assert row["cause"] == "no linear model"
    assert np.isnan(row["gain_model"])
    assert any("no linear model" in n for n in res.notes)
    # the run itself is the real FMU's: it agrees with the linear model of the full FMU
    model = omct_model(fmu_path=washout_fmu, tests=["pitch"], frequencies_rad_s=[1.0])
    assert row["gain"] == pytest.approx(model.points["gain"].iloc[0], rel=0.01)


# -- frequency/ as a DAG ------------------------------------------------------------------

FREQUENCY = Path(__file__).resolve().parents[1] / "mcatune" / "frequency"


def _runtime_imports(path: Path) -> list[tuple[str, tuple[str, ...]]]:
    """(module, names) of every ``mcatune.frequency`` import of a file that runs (at module
    level or in a function), skipping ``if TYPE_CHECKING:`` blocks."""
    tree = ast.parse(path.read_text())
    out: list[tuple[str, tuple[str, ...]]] = []

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and "TYPE_CHECKING" in ast.unparse(child.test):
                for sub in child.orelse:
                    visit(sub)
                continue
            if isinstance(child, ast.ImportFrom):
                mod = child.module or ""
                if child.level:
                    mod = "mcatune.frequency" + (f".{mod}" if mod else "")
                if mod.startswith("mcatune.frequency"):
                    out.append((mod, tuple(a.name for a in child.names)))
            elif isinstance(child, ast.Import):
                out.extend((a.name, ()) for a in child.names
                           if a.name.startswith("mcatune.frequency"))
            visit(child)

    visit(tree)
    return out


def test_frequency_modules_form_a_dag_without_private_imports():
    modules = sorted(p.stem for p in FREQUENCY.glob("*.py") if p.stem != "__init__")
    graph: dict[str, set[str]] = {}
    for name in modules:
        deps = set()
        for mod, names in _runtime_imports(FREQUENCY / f"{name}.py"):
            target = mod.removeprefix("mcatune.frequency").lstrip(".")
            assert target, f"{name} imports the package itself"
            deps.add(target.split(".")[0])
            private = [n for n in names if n.startswith("_")]
            assert not private, f"{name} imports private {private} from {mod}"
        graph[name] = deps
    order: list[str] = []
    state: dict[str, int] = {}

    def walk(n: str, path: tuple[str, ...]) -> None:
        if state.get(n) == 2:
            return
        assert state.get(n) != 1, f"import cycle: {' -> '.join(path + (n,))}"
        state[n] = 1
        for d in sorted(graph[n]):
            walk(d, path + (n,))
        state[n] = 2
        order.append(n)

    for n in modules:
        walk(n, ())
    assert order.index("linear") < order.index("omct") < order.index("sine_runs")
    assert order.index("omct_result") < order.index("criteria") < order.index("omct_report")
    assert "omct_report" not in graph["omct"]  # the model path does not import the figure


@pytest.mark.parametrize("module", sorted(p.stem for p in FREQUENCY.glob("*.py")
                                          if p.stem != "__init__"))
@pytest.mark.slow
def test_each_frequency_module_imports_alone(module):
    proc = subprocess.run([sys.executable, "-c", f"import mcatune.frequency.{module}"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]


def test_the_penalty_path_uses_the_washout_the_defaults_came_from(washout_fmu):
    """The evaluator calls ``omct_model(genes, defaults=washout_defaults(its FMU))``: the
    defaults remember their FMU (also through pickling, for worker processes), so another
    washout gets its own model, not the classical one's."""
    import pickle

    adaptive = ensure_fmu("MCATune.AdaptiveWashout")
    d = pickle.loads(pickle.dumps(washout_defaults(adaptive)))
    assert Path(d.fmu_path) == Path(adaptive)
    via_defaults = omct_model({}, defaults=d, tests=["pitch", "surge"])
    direct = omct_model(fmu_path=adaptive, tests=["pitch", "surge"])
    classical = omct_model(fmu_path=washout_fmu, tests=["pitch", "surge"])
    np.testing.assert_array_equal(via_defaults.points["gain"], direct.points["gain"])
    assert np.max(np.abs(direct.points["gain"] - classical.points["gain"])) > 1e-3
    assert "AdaptiveWashout" in direct.source
