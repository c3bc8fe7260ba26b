"""One fitness evaluation end to end: trace -> washout FMU -> platform FMU -> occupant
kinematics -> indicators, through the real FMUs built from mcatune/modelica/."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from manoeuvres import smooth_manoeuvre

from mcatune.builder import ensure_fmu
from mcatune.conventions import MOTION, POSE, G
from mcatune.errors import ConfigError, FmuError
from mcatune.evaluation.cues import FalseCueSpec
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator, evaluate
from mcatune.evaluation.fitness_spec import FitnessSpec
from mcatune.fmu.binding import bind_platform
from mcatune.fmu.instance import FmuInstance
from mcatune.fmu.master import Link, run_coupled
from mcatune.report.result_view import plot_result, result_html
from mcatune.signals.traces import save_trace, trace_from_arrays

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def fmus() -> dict[str, Path]:
    return {
        "washout": ensure_fmu("MCATune.ClassicalWashout"),
        "hexapod": ensure_fmu("MCAPlatforms.Hexapod6DOF"),
        "rig": ensure_fmu("MCAPlatforms.Rig3DOF"),
        "vendor": ensure_fmu("MCAPlatforms.VendorLikeHexapod"),
    }


_manoeuvre = smooth_manoeuvre


@pytest.fixture(scope="module")
def trace_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("trace") / "manoeuvre.csv"
    save_trace(_manoeuvre(), path)
    return path


def _setup(fmus, trace_path, platform="hexapod", **kw) -> EvaluationSetup:
    return EvaluationSetup(fmus["washout"], fmus[platform], trace_path, **kw)


def test_end_to_end_indicators_are_finite_at_least_one_and_deterministic(fmus, trace_path):
    with Evaluator(_setup(fmus, trace_path)) as ev:
        first = ev.evaluate({"ta_scale_y": 0.4})
        second = ev.evaluate({"ta_scale_y": 0.4})
        other = ev.evaluate({"ta_scale_y": 0.8})
    table = first.indicators
    assert list(table.index) == list(MOTION)
    assert np.all(np.isfinite(table.to_numpy())) and np.all(table.to_numpy() >= 1.0)
    assert first.fitness >= 1.0 and np.isfinite(first.fitness)
    assert first.fitness == second.fitness
    np.testing.assert_array_equal(first.felt, second.felt)
    assert other.fitness != first.fitness
    assert first.felt.shape == first.vehicle.shape == (len(first.time_s), 6)
    assert set(first.timings_s) == {"fmu_stepping", "kinematics", "indicators", "workspace"}


def test_vehicle_at_rest_feels_gravity_and_platform_stays_neutral(fmus, tmp_path):
    t = np.arange(301) * 0.01
    motion = np.zeros((len(t), 6))
    motion[:, 2] = G
    path = tmp_path / "rest.csv"
    save_trace(trace_from_arrays(t, motion, "rest"), path)
    with Evaluator(_setup(fmus, path)) as ev:
        res = ev.evaluate({})
    assert np.max(np.abs(res.actual_pose)) < 1e-9
    np.testing.assert_allclose(res.felt, motion, atol=1e-6)
    assert np.all(np.isfinite(res.indicators.to_numpy()))
    assert res.limit_time_s.max() == 0.0
    assert res.workspace_use.limit_time_s == 0.0 and res.workspace_use.feasible
    assert res.fitness == res.fidelity


def test_c_master_loop_equals_the_python_loop(fmus, trace_path):
    with Evaluator(_setup(fmus, trace_path)) as fast, \
            Evaluator(_setup(fmus, trace_path), use_c_loop=False) as slow:
        a, b = fast.evaluate({}), slow.evaluate({})
    np.testing.assert_array_equal(a.actual_pose, b.actual_pose)
    np.testing.assert_array_equal(a.commanded_pose, b.commanded_pose)
    assert a.fitness == b.fitness


def test_gauss_seidel_platform_sees_the_washout_output_of_the_same_step(fmus, trace_path):
    """The actual pose lags the command by the servo's own lag 2 zeta / w only; a Jacobi
    coupling would add one communication step (10 ms)."""
    trace = _manoeuvre(4.0)
    with FmuInstance(fmus["washout"]) as w, FmuInstance(fmus["hexapod"]) as p:
        binding = bind_platform(p)
        w.reset_and_initialize({}, dict(zip(MOTION, trace.motion[0], strict=True)))
        p.reset_and_initialize({"servo_w": 500.0, "servo_zeta": 0.5, "v_max": 5.0,
                                "a_max": 100.0, "solver_step_s": 1e-4})
        link = Link(binding.commanded_dofs, binding.input_names, binding.input_scale)
        run = run_coupled(w, p, trace.time_s, trace.motion, MOTION, link, POSE,
                          binding.record_names)
    cmd = run.washout
    actual = binding.decode(run.platform).pose
    # least-squares delay d in actual(t) ~ cmd(t - d) ~ cmd(t) - d cmd'(t), per DoF
    rate = np.gradient(cmd, trace.dt_s, axis=0)
    keep = slice(50, None)
    d = -np.sum((actual - cmd)[keep] * rate[keep], axis=0) / np.sum(rate[keep] ** 2, axis=0)
    servo_lag_s = 2 * 0.5 / 500.0
    np.testing.assert_allclose(d, servo_lag_s, atol=0.5e-3)


def test_vendor_fmu_with_other_names_gives_our_platform_result(fmus, trace_path):
    ours = evaluate({}, trace_path, fmus["washout"], fmus["hexapod"])
    vendor = evaluate({}, trace_path, fmus["washout"], fmus["vendor"],
                      platform_mapping=ROOT / "fmus" / "vendor_example.toml")
    np.testing.assert_allclose(vendor.actual_pose, ours.actual_pose, atol=1e-9)
    np.testing.assert_allclose(vendor.actuator_length_m, ours.actuator_length_m, atol=1e-9)
    assert vendor.fitness == pytest.approx(ours.fitness, rel=1e-9)
    assert vendor.fidelity == pytest.approx(ours.fidelity, rel=1e-9)
    np.testing.assert_allclose(vendor.workspace_use.stroke_fraction,
                               ours.workspace_use.stroke_fraction, rtol=1e-9)


def test_three_dof_rig_reports_the_dofs_it_cannot_produce(fmus, trace_path):
    res = evaluate({}, trace_path, fmus["washout"], fmus["rig"])
    assert res.unproduced_dofs == ("x", "y", "yaw")
    for dof in ("x", "y", "yaw"):
        assert np.all(res.actual_pose[:, POSE.index(dof)] == 0.0)
    assert np.max(np.abs(res.commanded_pose[:, POSE.index("y")])) > 1e-3
    assert res.actuator_length_m.shape[1] == 3


def test_workspace_use_matches_actuator_lengths(fmus, trace_path):
    with Evaluator(_setup(fmus, trace_path)) as ev:
        res = ev.evaluate({})
        lo, hi = ev.binding.actuator_range_m
    expected = np.max(np.abs(res.actuator_length_m - 0.5 * (lo + hi)), axis=0) / (0.5 * (hi - lo))
    np.testing.assert_allclose(res.stroke_fraction, expected)
    assert np.all(res.stroke_fraction <= 1.0 + 1e-9)
    ws = res.workspace()
    np.testing.assert_array_equal(ws["stroke_fraction"], res.workspace_use.stroke_fraction)
    np.testing.assert_array_equal(ws["reported_limit_time_s"], res.limit_time_s)


def test_fitness_spec_selects_dofs_and_metrics(fmus, trace_path):
    spec = FitnessSpec(metrics=("NPC",), dofs=("f_y",))
    with Evaluator(_setup(fmus, trace_path, fitness=spec)) as ev:
        res = ev.evaluate({})
    assert res.fidelity == pytest.approx(res.indicators.loc["f_y", "NPC"])


def test_unknown_parameter_is_named_with_a_suggestion(fmus, trace_path):
    with Evaluator(_setup(fmus, trace_path)) as ev:
        with pytest.raises(ConfigError, match=r"ta_scal_y \(did you mean ta_scale_y"):
            ev.evaluate({"ta_scal_y": 0.5})


def test_a_washout_fmu_without_the_contract_variables_is_refused(fmus, trace_path):
    bad = dataclasses.replace(_setup(fmus, trace_path), washout_fmu=fmus["rig"])
    with pytest.raises(ConfigError, match="lacks .*f_x"):
        Evaluator(bad)


def test_a_platform_fmu_without_the_contract_is_refused(fmus, trace_path):
    bad = dataclasses.replace(_setup(fmus, trace_path), platform_fmu=fmus["washout"])
    with pytest.raises(FmuError, match="does not fulfil the platform contract"):
        Evaluator(bad)


def test_python_loop_runs_the_same_algorithm_without_a_compiler(fmus):
    trace = _manoeuvre(2.0)
    with FmuInstance(fmus["washout"]) as w, FmuInstance(fmus["hexapod"]) as p:
        binding = bind_platform(p)
        link = Link(binding.commanded_dofs, binding.input_names, binding.input_scale)
        out = []
        for engine in ("c", "python"):
            w.reset_and_initialize({}, dict(zip(MOTION, trace.motion[0], strict=True)))
            p.reset_and_initialize()
            out.append(run_coupled(w, p, trace.time_s, trace.motion, MOTION, link, POSE,
                                   binding.record_names, engine))
    np.testing.assert_array_equal(out[0].platform, out[1].platform)


def test_omct_ranges_as_a_penalty_or_a_constraint(fmus, trace_path):
    from mcatune.frequency import criteria_penalty, load_criteria, omct_model, washout_defaults

    params = {"lpf_wn_y": 6.0, "tc_tilt_scale_y": 1.2}
    expected = criteria_penalty(omct_model(params, defaults=washout_defaults(fmus["washout"])),
                                load_criteria())
    assert expected > 0  # the default washout is outside the approximate default ranges
    off = FalseCueSpec(mode="off")  # the OMCT terms alone (this set's tilt gives false cues)
    with Evaluator(_setup(fmus, trace_path, false_cues=off)) as plain:
        base = plain.evaluate(params)
    with Evaluator(_setup(fmus, trace_path, omct_weight=0.5, false_cues=off)) as ev:
        penalised = ev.evaluate(params)
    with Evaluator(_setup(fmus, trace_path, omct_mode="constraint", false_cues=off)) as ev:
        constrained = ev.evaluate(params)
    assert base.omct_penalty is None
    assert penalised.omct_penalty == pytest.approx(expected)
    assert penalised.fitness == pytest.approx(base.fitness + 0.5 * expected)
    assert constrained.fitness == pytest.approx(base.fitness + 1000.0)
    assert constrained.fidelity == base.fidelity == base.fitness  # feasible workspace
    with pytest.raises(ConfigError, match="omct_mode"):
        _setup(fmus, trace_path, omct_mode="soft")


def test_a_result_plots_itself_with_the_expected_axes(fmus, trace_path):
    with Evaluator(_setup(fmus, trace_path)) as ev:
        res = ev.evaluate({"ta_scale_y": 0.4})
        limits = ev.workspace_limits
    fig = plot_result(res, limits)  # presentation is the report's, not the result's
    axes = fig.get_axes()
    assert len(axes) == len(MOTION) + len(POSE) + 1  # felt per DoF, pose per DoF, lengths
    felt, pose, lengths = axes[:6], axes[6:12], axes[12]
    from mcatune.report.plots import DOF_LABELS

    assert [a.get_ylabel().split("\n")[0] for a in felt] == [DOF_LABELS[d] for d in MOTION]
    assert all(a.get_xlabel() == "" for a in felt[:-1]) and felt[-1].get_xlabel() == "time [s]"
    units = ["deg" if d in ("roll", "pitch", "yaw") else "m" for d in POSE]
    assert [a.get_ylabel() for a in pose] == [f"{d} [{u}]" for d, u in zip(POSE, units,
                                                                            strict=True)]
    # the actuator panel: one line per actuator, then the two stroke ends at the platform's
    lines = lengths.get_lines()
    n_act = res.actuator_length_m.shape[1]
    assert len(lines) == n_act + 2
    ends = sorted(float(line.get_ydata()[0]) for line in lines[n_act:])
    assert ends == sorted(limits.actuator_range_m)
    # the drawn lengths span what the platform did (the envelope keeps min and max)
    y = np.concatenate([np.asarray(line.get_ydata(), float) for line in lines[:n_act]])
    assert y.min() == pytest.approx(res.actuator_length_m.min())
    assert y.max() == pytest.approx(res.actuator_length_m.max())


def test_a_result_shows_as_an_html_table_of_its_indicators(fmus, trace_path):
    import html.parser

    with Evaluator(_setup(fmus, trace_path)) as ev:
        res = ev.evaluate({})
    page = result_html(res)

    class Cells(html.parser.HTMLParser):
        def __init__(self):
            super().__init__()
            self.rows, self._row, self._in = [], None, False

        def handle_starttag(self, tag, attrs):
            if tag == "tr":
                self._row = []
            elif tag in ("td", "th"):
                self._in = True

        def handle_endtag(self, tag):
            if tag == "tr":
                self.rows.append(self._row)
            elif tag in ("td", "th"):
                self._in = False

        def handle_data(self, data):
            if self._in and self._row is not None:
                self._row.append(data)

    parser = Cells()
    parser.feed(page)
    table = {r[0]: r[1:] for r in parser.rows if r and r[0] in MOTION}
    assert set(table) == set(res.indicators.index)
    for dof, cells in table.items():
        assert [float(c) for c in cells] == pytest.approx(
            res.indicators.loc[dof].to_numpy(dtype=float), rel=1e-3)
    facts = {r[0]: r[1] for r in parser.rows if len(r) == 2}
    assert float(facts["fitness"]) == pytest.approx(res.fitness, rel=1e-5)


def test_omct_in_the_fitness_without_a_linear_model_fails_once_at_setup(fmus, trace_path,
                                                                       tmp_path):
    """A washout FMU without its equations (a vendor's) cannot give the OMCT penalty: one
    ConfigError when the evaluator is built, not an inf fitness on every evaluation."""
    import zipfile

    from mcatune.builder import build

    bare = tmp_path / "NoEquations.fmu"
    with zipfile.ZipFile(fmus["washout"]) as src, zipfile.ZipFile(bare, "w") as dst:
        for item in src.infolist():
            if item.filename != build.LINEAR_RESOURCE:
                dst.writestr(item, src.read(item.filename))
    setup = dataclasses.replace(_setup(fmus, trace_path), washout_fmu=bare, omct_weight=0.1)
    with pytest.raises(ConfigError, match="needs the washout's linear model") as exc:
        setup.load()
    assert "\n" not in str(exc.value)
    with dataclasses.replace(setup, washout_fmu=fmus["washout"]).load() as ev:
        assert ev({}).fitness > 1.0  # the full FMU has the model: the penalty is computed


def test_a_parameter_outside_its_declared_range_is_refused_like_in_a_config(fmus, trace_path):
    """evaluate() checks values as a config is checked: outside the FMU's declared
    [min, max] (or NaN) is one ConfigError naming the parameter and the range; the bounds
    themselves pass; the Evaluator itself still takes a deliberate value outside."""
    from fmpy import read_model_description

    var = {v.name: v for v in read_model_description(str(fmus["washout"])).modelVariables}
    lo, hi = float(var["ta_scale_y"].min), float(var["ta_scale_y"].max)
    for bad in (lo - 3.0, hi + 0.5, float("nan")):
        with pytest.raises(ConfigError, match=r"ta_scale_y = .* outside its declared "
                                              rf"range \[{lo:g}, {hi:g}\]"):
            evaluate({"ta_scale_y": bad}, trace_path, fmus["washout"], fmus["hexapod"])
    assert evaluate({"ta_scale_y": lo}, trace_path, fmus["washout"],
                    fmus["hexapod"]).fitness >= 1.0
    with _setup(fmus, trace_path).load() as ev:  # a script's deliberate value, as before
        assert ev({"ta_scale_y": hi + 0.5}).fitness >= 1.0


@pytest.mark.slow
def test_the_default_build_flags_change_no_number_of_an_evaluation(fmus, trace_path,
                                                                  tmp_path):
    """The default build (-funroll-loops, and -flto with GCC) against the flags before them
    (-O2 -fno-math-errno, no LTO): the same washout and hexapod FMU outputs, felt motion and
    fitness, bit for bit (neither flag lets the compiler reassociate or contract)."""
    from mcatune.builder import DEFAULT_BUILD, BuildOptions, build_fmu
    from mcatune.builder.build import DEFAULT_MODELICA_DIR

    before = BuildOptions(cflags=("-O2", "-fno-math-errno"), lto=False)
    assert before != DEFAULT_BUILD
    old = {k: build_fmu(m, DEFAULT_MODELICA_DIR, tmp_path, options=before)
           for k, m in (("washout", "MCATune.ClassicalWashout"),
                        ("hexapod", "MCAPlatforms.Hexapod6DOF"))}
    params = {"ta_scale_x": 0.6, "thpf_wn_y": 2.0}
    with Evaluator(_setup(fmus, trace_path)) as new_ev, \
            Evaluator(_setup(old, trace_path)) as old_ev:
        a, b = new_ev.evaluate(params), old_ev.evaluate(params)
    np.testing.assert_array_equal(a.commanded_pose, b.commanded_pose)
    np.testing.assert_array_equal(a.washout_extra, b.washout_extra)
    np.testing.assert_array_equal(a.actual_pose, b.actual_pose)
    np.testing.assert_array_equal(a.actuator_length_m, b.actuator_length_m)
    np.testing.assert_array_equal(a.felt, b.felt)
    assert a.fitness == b.fitness and np.ptp(a.actual_pose[:, 0]) > 0.01


def test_a_process_that_runs_evaluations_keeps_its_freed_memory():
    """After the C loop is loaded (mcatune.fmu.master.loop_library, which sets glibc's
    allocation thresholds), a freed 24 MB array is reused without fresh pages: few minor
    page faults for allocating it again (with glibc's defaults, the hexapod's evaluation of
    the 90 s lap took ~1,000 fresh pages every time). In a fresh process."""
    import resource
    import subprocess
    import sys

    code = (
        "import resource, numpy as np\n"
        "from mcatune.fmu.master import loop_library\n"
        "loop_library()\n"
        "a = np.ones(3_000_000); del a\n"
        "before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
        "b = np.ones(3_000_000)\n"
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    pages = 3_000_000 * 8 // resource.getpagesize()
    assert int(out.split()[-1]) < 0.05 * pages


def test_an_evaluation_runs_blas_on_one_thread_and_gives_it_back(fmus, trace_path):
    """Evaluator.evaluate limits numpy's BLAS to one thread while it runs (its products are
    small; split over threads they wait for each other on a busy host) and restores the
    limit after; the numbers are those of the unlimited call."""
    from threadpoolctl import ThreadpoolController

    seen = []

    class Spy(FitnessSpec):
        """A fitness whose table (its cells) records the BLAS threads in force when it runs."""

        def cells(self, vehicle, felt, dt_s):
            seen.append([lib["num_threads"] for lib in ThreadpoolController().info()
                         if lib["user_api"] == "blas" and "numpy" in lib["filepath"]])
            return super().cells(vehicle, felt, dt_s)

    def blas_threads() -> list[int]:  # numpy's (the limit covers it)
        return [lib["num_threads"] for lib in ThreadpoolController().info()
                if lib["user_api"] == "blas" and "numpy" in lib["filepath"]]

    # two threads in force (the test may run with OPENBLAS_NUM_THREADS=1)
    with ThreadpoolController().limit(limits=2, user_api="blas"), \
            Evaluator(_setup(fmus, trace_path)) as ev:
        before = blas_threads()
        limited = ev.evaluate({"ta_scale_y": 0.4}, fitness=Spy())
        after = blas_threads()
        raw = Evaluator.evaluate.__wrapped__(ev, {"ta_scale_y": 0.4})
    assert before and all(n == 2 for n in before)
    assert seen and all(n == 1 for n in seen[0])
    assert after == before
    assert limited.fitness == raw.fitness
    assert np.array_equal(limited.felt, raw.felt)


def test_the_one_thread_limit_is_shared_by_evaluations_running_at_once():
    """Two evaluations overlapping: one on this thread, one started in another thread while
    the first runs and ending before it. The limit stays in force until the last one ends
    (the second's end does not restore it), and the limit of before is back after. (The
    first is on the main thread: OpenBLAS ignores a thread count set from another one.)"""
    import threading

    from threadpoolctl import ThreadpoolController

    from mcatune.evaluation.evaluate import _one_blas_thread

    def blas_threads() -> list[int]:  # numpy's (the limit covers it)
        return [lib["num_threads"] for lib in ThreadpoolController().info()
                if lib["user_api"] == "blas" and "numpy" in lib["filepath"]]

    seen: dict[str, list[int]] = {}

    @_one_blas_thread
    def short_one() -> None:
        seen["short"] = blas_threads()

    @_one_blas_thread
    def long_one() -> None:  # enters first, leaves last
        worker = threading.Thread(target=short_one)
        worker.start()
        worker.join(10)
        seen["long, after the short one left"] = blas_threads()

    with ThreadpoolController().limit(limits=2, user_api="blas"):
        before = blas_threads()
        long_one()
        after = blas_threads()
    assert before and all(n == 2 for n in before)
    assert all(n == 1 for n in seen["short"])
    assert all(n == 1 for n in seen["long, after the short one left"])
    assert after == before
