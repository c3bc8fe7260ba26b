"""The scriptable API (``import mcatune as mt``): the same numbers as the evaluation and
run layers it wraps, labelled; names and paths resolve alike; the README's Python example
runs as printed and prints what the README shows."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import mcatune as mt
from mcatune.builder import ensure_fmu
from mcatune.conventions import MOTION, POSE, G
from mcatune.errors import ConfigError, RunError, TraceError
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.evaluation.trace_specs import WASHOUT_EXTRA
from mcatune.signals.traces import load_trace, save_trace, trace_from_arrays

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def _manoeuvre(duration_s: float = 6.0, dt_s: float = 0.01):
    t = np.arange(int(round(duration_s / dt_s)) + 1) * dt_s
    ramp = np.clip(t, 0, 1)
    m = np.zeros((len(t), 6))
    m[:, 0] = -1.5 * ramp * np.sin(0.8 * t)
    m[:, 1] = 2.0 * ramp * np.sin(1.3 * t + 0.4)
    m[:, 2] = G + 0.3 * ramp * np.sin(4.0 * t)
    m[:, 3] = 0.02 * ramp * np.sin(1.1 * t)
    m[:, 4] = 0.03 * ramp * np.sin(0.9 * t)
    m[:, 5] = 0.2 * ramp * np.sin(0.5 * t)
    return trace_from_arrays(t, m, "manoeuvre")


@pytest.fixture(scope="module")
def fmus() -> dict[str, Path]:
    return {"washout": ensure_fmu(mt.DEFAULT_WASHOUT), "platform": ensure_fmu(mt.DEFAULT_PLATFORM)}


@pytest.fixture(scope="module")
def trace_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("api") / "manoeuvre.csv"
    save_trace(_manoeuvre(), path)
    return path


@pytest.fixture(scope="module")
def defaults(trace_path) -> mt.Evaluation:
    return mt.evaluate({}, trace_path)


def test_import_mcatune_loads_no_numerical_library():
    code = ("import sys, mcatune; print(sorted(m for m in ('numpy', 'pandas', 'fmpy', 'casadi',"
            " 'mcatune.evaluation.evaluate', 'mcatune.api') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"


def test_defaults_equal_the_evaluator_built_by_hand(fmus, trace_path, defaults):
    setup = EvaluationSetup(fmus["washout"], fmus["platform"], trace_path)
    with Evaluator(setup) as ev:
        ref = ev.evaluate({})
    assert abs(defaults.fidelity - ref.fidelity) <= 1e-12
    assert abs(defaults.fitness - ref.fitness) <= 1e-12 * max(1.0, abs(ref.fitness))
    np.testing.assert_allclose(defaults.felt.to_numpy(), ref.felt, rtol=0, atol=1e-12)
    np.testing.assert_allclose(defaults.actual_pose.to_numpy(), ref.actual_pose, rtol=0,
                               atol=1e-12)
    pd.testing.assert_frame_equal(defaults.indicators, ref.indicators, rtol=0, atol=1e-12)


def test_signals_are_labelled_with_time_index_and_names(trace_path, defaults):
    trace = load_trace(trace_path)
    for frame, columns in ((defaults.vehicle, MOTION), (defaults.felt, MOTION),
                           (defaults.commanded_pose, POSE), (defaults.actual_pose, POSE),
                           (defaults.washout_signals, WASHOUT_EXTRA)):
        assert list(frame.columns) == list(columns)
        assert frame.index.name == "time_s"
        np.testing.assert_array_equal(frame.index.to_numpy(), trace.time_s)
    np.testing.assert_array_equal(defaults.vehicle.to_numpy(), trace.motion)
    actuators = [f"actuator {i}" for i in range(1, 7)]
    assert list(defaults.actuator_length_m.columns) == actuators
    assert list(defaults.actuator_velocity_m_s.columns) == actuators
    # per-actuator figures: one shape and one index wherever limit_time_s appears
    assert list(defaults.limit_time_s.index) == actuators
    assert list(defaults.workspace.index) == actuators
    pd.testing.assert_series_equal(defaults.limit_time_s, defaults.workspace["limit_time_s"])
    np.testing.assert_array_equal(defaults.limit_time_s.to_numpy(),
                                  defaults.workspace_use.limit_time_per_actuator_s)
    # the time at any stroke end is at least each actuator's and at most their sum
    assert defaults.limit_time_s.max() <= defaults.any_limit_time_s + 1e-12
    assert defaults.any_limit_time_s <= defaults.limit_time_s.sum() + 1e-12
    # the velocity table is the derivative of the length table
    length = defaults.actuator_length_m.to_numpy()
    dl = np.gradient(length, trace.time_s, axis=0)
    vel = defaults.actuator_velocity_m_s.to_numpy()
    assert np.max(np.abs(dl[5:-5] - vel[5:-5])) < 0.02 * max(np.max(np.abs(vel)), 1e-3)
    both = defaults.to_frame()
    assert both.index.name == "time_s" and ("felt", "f_y") in both.columns


def test_plot_draws_the_platform_s_stroke_ends(defaults):
    fig = defaults.plot()
    lo, hi = defaults.limits.actuator_range_m
    flat = {float(line.get_ydata()[0]) for ax in fig.get_axes() for line in ax.get_lines()
            if len(set(np.asarray(line.get_ydata(), dtype=float))) == 1}
    assert {lo, hi} <= flat  # the stroke ends, from the platform the evaluation ran on
    length = defaults.actuator_length_m.to_numpy()
    assert lo - 1e-9 <= length.min() and length.max() <= hi + 1e-9


def test_a_trace_at_rest_is_a_perfect_match(tmp_path):
    t = np.arange(301) * 0.01
    m = np.zeros((len(t), 6))
    m[:, 2] = G
    ev = mt.evaluate(None, pd.DataFrame(m, index=pd.Index(t, name="time_s"), columns=MOTION))
    # 1 is a perfect match for every indicator and for their combination (docs/indicators.md)
    assert ev.fidelity == pytest.approx(1.0, abs=1e-12)
    assert ev.fitness == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(ev.indicators.to_numpy(), 1.0, atol=1e-12)
    assert ev.feasible and ev.any_limit_time_s == 0.0 and (ev.limit_time_s == 0.0).all()
    np.testing.assert_allclose(ev.felt.to_numpy(), m, atol=1e-9)  # gravity, level
    np.testing.assert_allclose(ev.actual_pose.to_numpy(), 0.0, atol=1e-9)


def test_model_names_and_fmu_paths_give_the_same_result(fmus, trace_path, defaults,
                                                        tmp_path, monkeypatch):
    local = tmp_path / "fmus"
    local.mkdir()
    shutil.copy(fmus["washout"], local / "MyWashout.fmu")
    monkeypatch.chdir(tmp_path)
    by_path = mt.evaluate({}, trace_path, washout="fmus/MyWashout.fmu",
                          platform=fmus["platform"])
    by_str = mt.evaluate({}, str(trace_path), washout=str(fmus["washout"]),
                         platform=mt.DEFAULT_PLATFORM)
    for other in (by_path, by_str):
        assert other.fitness == defaults.fitness and other.fidelity == defaults.fidelity
        np.testing.assert_array_equal(other.felt.to_numpy(), defaults.felt.to_numpy())
    with pytest.raises(ConfigError, match=r"FMU not found: .*Missing\.fmu"):
        mt.evaluate({}, trace_path, washout="fmus/Missing.fmu")
    with pytest.raises(ConfigError, match="must end in .fmu"):
        mt.evaluate({}, trace_path, washout=Path("fmus"))


def test_a_dataframe_trace_gives_the_file_s_result(trace_path, defaults):
    frame = load_trace(trace_path).to_frame()  # a "time" column
    assert mt.evaluate({}, frame).fitness == defaults.fitness
    again = mt.evaluate({}, defaults.vehicle)  # a time index, as results carry
    np.testing.assert_array_equal(again.felt.to_numpy(), defaults.felt.to_numpy())
    with pytest.raises(TraceError, match="missing column.*w_z"):
        mt.evaluate({}, frame.drop(columns="w_z"))
    with pytest.raises(TraceError, match="no 'time' column"):
        mt.evaluate({}, frame.drop(columns="time"))


def test_parameters_change_the_result_and_a_typo_is_named(trace_path, defaults):
    with mt.simulator(trace_path) as sim:
        assert "ta_scale_y" in sim.parameter_names
        same = sim({})
        other = sim({"ta_scale_y": 0.3})
        with pytest.raises(ConfigError, match="ta_scale_yy.*did you mean ta_scale_y"):
            sim({"ta_scale_yy": 0.3})
    assert same.fitness == defaults.fitness
    assert other.parameters["ta_scale_y"] == 0.3 and other.fidelity != defaults.fidelity
    assert not np.allclose(other.commanded_pose["y"], defaults.commanded_pose["y"])
    np.testing.assert_array_equal(other.vehicle.to_numpy(), defaults.vehicle.to_numpy())


@pytest.mark.slow
def test_no_api_name_is_shadowed_by_a_module_of_the_package():
    """Importing a subpackage binds it to the package's attribute of the same name, which
    would hide an API function of that name (``mcatune.report``, ``mcatune.demo``): after
    every module of mcatune is imported, each ``mt.<name>`` is still the API's."""
    code = """
import importlib, pkgutil, types, mcatune as mt
for m in pkgutil.walk_packages(mt.__path__, "mcatune."):
    if m.name != "mcatune.__main__":
        importlib.import_module(m.name)
print(sorted(n for n in mt._API if isinstance(getattr(mt, n), types.ModuleType)))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]"
    assert callable(mt.evaluate) and callable(mt.write_report) and callable(mt.build)


@pytest.mark.slow
def test_simulate_isolated_or_not_gives_the_evaluation_s_numbers(trace_path, tmp_path):
    direct = mt.evaluate({"ta_scale_y": 0.3}, trace_path)
    inside = mt.simulate(trace=trace_path, values={"ta_scale_y": 0.3}, isolated=False)
    apart = mt.simulate(trace=trace_path, values={"ta_scale_y": 0.3}, out=tmp_path / "sim")
    for sim in (inside, apart):
        (one,) = sim.traces
        assert one.role == "tuning" and sim.fitness == direct.fitness
        np.testing.assert_array_equal(one.evaluation.felt.to_numpy(), direct.felt.to_numpy())
        assert sim.parameters["ta_scale_y"] == 0.3 and sim.recorded_fitness is None
    assert apart.traces[0].out == tmp_path / "sim"
    written = json.loads((tmp_path / "sim" / "result.json").read_text())
    assert written["fitness"] == direct.fitness
    # the false cues the objective and the verdict judge, channel by channel
    cues = written["false_cues"]
    (expected,) = direct.raw.false_cue_use.cues
    table = direct.false_cues
    assert set(cues["channels"]) == set(expected) == set(table.index) == set(MOTION)
    dt_s = float(np.diff(direct.felt.index[:2])[0])
    for dof, c in expected.items():
        assert cues["channels"][dof]["duration_s"] == c.duration_s == table.loc[dof, "duration_s"]
        assert 0.0 <= c.longest_s <= c.duration_s <= direct.felt.index[-1] + dt_s
        assert c.against_s + c.without_s == pytest.approx(c.duration_s)
    assert cues["feasible"] == all(c["duration_s"] <= cues["allowed_s"]
                                   for c in cues["channels"].values())
    assert written["constraint_violation"] >= 0.0 and written["envelope"] is None
    assert "ta_scale_y=0.3" in apart.description
    with pytest.raises(ConfigError, match="simulate needs --trace"):
        mt.simulate()


def test_bode_inspect_and_trace_return_what_the_commands_print(fmus, trace_path):
    b = mt.bode({"lpf_wn_y": 3.0}, tests=["surge"])
    assert b.parameters["lpf_wn_y"] == 3.0
    assert "Test 4 surge" in b.text() and "lpf_wn_y=3" in b.text()
    assert len(b.result.tests) == 1 and b.plot is None
    found = mt.inspect(fmus["platform"])
    assert found.kind == "platform" and found.ok and "fulfils" in found.text
    washout = mt.inspect(fmus["washout"])
    assert washout.kind == "washout" and "ta_scale_y" in washout.text
    summary = mt.trace(trace_path)
    assert summary.startswith("trace manoeuvre: 6 s, 601 samples, dt 0.01 s (100 Hz)")


def _config(trace_path: Path, out: Path) -> dict:
    return {
        "run": {"name": "api", "output_dir": str(out), "seed": 2},
        "trace": {"path": str(trace_path)},
        "search": {"free": ["ta_scale_y", "lpf_wn_y"], "bounds": {"lpf_wn_y": [0.5, 20.0]}},
        "fitness": {"metrics": ["NPC", "NAAD"], "dofs": ["f_y"]},
        "optimizer": {"names": ["ga"], "max_evaluations": 16},
        "workspace": {"mode": "off"},
        "execution": {"kind": "serial"},
    }


@pytest.mark.slow
def test_tune_returns_its_run_and_the_best_set_re_evaluates_to_its_fitness(trace_path,
                                                                            tmp_path):
    run = mt.tune(_config(trace_path, tmp_path), progress=False, max_evaluations=12)
    assert run.directory == (tmp_path / "api").resolve() and run.finished
    assert run.optimizers == ["ga"]
    evals = run.evaluations
    assert set(evals["optimizer"]) == {"ga"} and 0 < len(evals) <= 12
    best = run.best
    assert best.optimizer == "ga"
    assert best.fitness == pytest.approx(evals["fitness"].min(), rel=1e-12)
    assert 0.5 <= best.parameters["lpf_wn_y"] <= 20.0
    # independent: the evaluation layer on the recorded set, with the run's fitness spec
    spec = mt.FitnessSpec(metrics=("NPC", "NAAD"), dofs=("f_y",))
    again = mt.evaluate(best.parameters, trace_path, fitness=spec,
                        workspace=mt.WorkspaceSpec(mode="off"))
    assert again.fitness == pytest.approx(best.fitness, rel=1e-9)
    opened = mt.open_run(run.directory)
    assert opened.best == best and opened.summary.name == "api"
    with pytest.raises(RunError, match="finished"):
        mt.tune(_config(trace_path, tmp_path), progress=False)


def test_bad_arguments_are_one_line_errors(tmp_path):
    with pytest.raises(ConfigError, match="a config must be a TOML path, a dict or a "
                                          "TuneConfig, got int"):
        mt.tune(42)
    with pytest.raises(ConfigError, match="config file not found"):
        mt.tune(tmp_path / "none.toml")
    with pytest.raises(RunError, match="run directory not found"):
        mt.open_run(tmp_path / "none")
    with pytest.raises(RunError, match="not a run directory"):
        mt.open_run(tmp_path)
    with pytest.raises(TraceError, match="a trace must be a file path, a Trace or a pandas "
                                         "DataFrame, got list"):
        mt.evaluate({}, [1, 2, 3])


GUARD_SCRIPT = """from mcatune.api.runs import unguarded_main_call
print(unguarded_main_call())
def f():
    return unguarded_main_call()
print(f())
if __name__ == "__main__":
    print(unguarded_main_call())
    print(f())
"""


@pytest.mark.slow
def test_an_unguarded_script_is_told_before_a_local_dask_cluster_starts(trace_path, tmp_path):
    script = tmp_path / "s.py"
    script.write_text(GUARD_SCRIPT)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         check=True, cwd=tmp_path)
    assert out.stdout.splitlines() == ["s.py line 2", "s.py line 5", "None", "None"]
    cfg = _config(trace_path, tmp_path / "runs")
    cfg["execution"] = {"kind": "dask", "n_workers": 1}
    script.write_text(f"import mcatune as mt\nmt.tune({cfg!r}, progress=False)\n")
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          cwd=tmp_path, timeout=120)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines()[-1] == (
        "mcatune.errors.ConfigError: s.py line 2: a local dask cluster starts its workers by "
        "importing this script again; put the script's calls under "
        "`if __name__ == \"__main__\":`")
    assert not (tmp_path / "runs").exists()  # refused before anything was written


# --- the README's Python example ----------------------------------------------------------

def _readme_blocks(kind: str) -> list[str]:
    text = README.read_text(encoding="utf-8")
    return re.findall(rf"^```{kind}\n(.*?)^```", text, flags=re.S | re.M)


NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


@pytest.mark.slow
def test_the_readme_python_example_runs_as_printed_and_prints_what_it_shows(tmp_path):
    code = _readme_blocks("python")
    assert len(code) == 1, "the README has one Python example"
    shown = [b for b in _readme_blocks("text") if "fidelity" in b]
    assert len(shown) == 1, "the README shows the example's output in a ```text block"
    script = tmp_path / "readme_example.py"
    script.write_text(code[0], encoding="utf-8")
    proc = subprocess.run([sys.executable, str(script)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    printed = proc.stdout.strip().splitlines()
    run_dirs = [Path(ROOT, m) for m in re.findall(r"run folder (\S+)", proc.stdout)]
    try:
        assert proc.returncode == 0, proc.stderr[-2000:]
        expected = shown[0].strip().splitlines()
        assert len(printed) == len(expected), proc.stdout
        for got, want in zip(printed, expected, strict=True):
            # the same words, a number wherever the README shows one (the run's name holds
            # its date and time)
            parts = NUMBER.split(want)
            pattern = NUMBER.pattern.join(re.escape(p) for p in parts)
            pattern = re.sub(r"\\\(\w+\\\)", r"\\(\\w+\\)", pattern)  # "(cmaes)": any optimizer
            assert re.fullmatch(pattern, got), (got, want)
        # the evaluation's figures are deterministic: exactly the README's
        assert printed[0] == expected[0]
        first = mt.evaluate({"ta_scale_y": 0.4}, ROOT / "traces" / "lap_gt_car.csv")
        assert f"{first.fidelity:.3f}" in printed[0]
        assert f"{first.any_limit_time_s:.1f} s" in printed[0]
        assert len(run_dirs) == 1 and mt.open_run(run_dirs[0]).finished
        assert f"{mt.open_run(run_dirs[0]).summary.best_fitness:.3f}" in printed[1]
    finally:
        for d in run_dirs:
            if d.name.startswith("scripted-") and d.is_dir():
                shutil.rmtree(d)
