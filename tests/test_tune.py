"""Tuning runs from a config: the real pipeline on a short trace, serial executor."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mcatune.conventions import G
from mcatune.errors import ConfigError, RunError, TraceError
from mcatune.runs.run import Run, tune
from mcatune.runs.tune_config import TuneConfig
from mcatune.signals.traces import save_trace, trace_from_arrays
from mcatune.tuning import record_file, records

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def trace_path(tmp_path_factory) -> Path:
    t = np.arange(401) * 0.01
    motion = np.zeros((len(t), 6))
    motion[:, 1] = 2.0 * np.sin(1.5 * t) * np.clip(t, 0, 1)
    motion[:, 2] = G
    path = tmp_path_factory.mktemp("trace") / "short.csv"
    save_trace(trace_from_arrays(t, motion, "short"), path)
    return path


def _config(trace_path: Path, out: Path, **changes) -> dict:
    cfg = {
        "run": {"name": "t", "output_dir": str(out), "seed": 3},
        "trace": {"path": str(trace_path)},
        "search": {"free": ["ta_scale_y", "lpf_wn_y"], "bounds": {"lpf_wn_y": [0.5, 20.0]}},
        "fitness": {"metrics": ["NPC", "NAAD"], "dofs": ["f_y"]},
        "optimizer": {"names": ["ga"], "max_evaluations": 24},
        "execution": {"kind": "serial"},
    }
    for section, values in changes.items():
        cfg.setdefault(section, {}).update(values)
    return cfg


@pytest.mark.slow
def test_a_run_records_every_evaluation_and_improves_on_the_defaults(trace_path, tmp_path):
    from mcatune.evaluation.evaluate import Evaluator
    from mcatune.runs.tune import prepare

    cfg = TuneConfig.from_tables(_config(trace_path, tmp_path), config_text="x")
    run = tune(cfg, progress=False)
    best = run.best
    # the defaults' fitness, independently of the run: the evaluator on the washout's
    # defaults (the free parameters at their declared defaults)
    setup, space = prepare(cfg)
    with Evaluator(setup) as ev:
        defaults = ev.evaluate({p.name: p.default for p in space.parameters}).fitness
        again = ev.evaluate(best.parameters).fitness
    assert best.fitness < defaults
    assert again == best.fitness
    opened = Run.open(tmp_path / "t")
    ev = record_file.read_evaluations(opened.record_dir("ga"))
    assert opened.state("ga")["n_evaluations"] == 24  # the budget; repeats served from the file
    assert 0 < len(ev) <= 24 and ev["eval"].tolist() == list(range(len(ev)))
    assert set(best.parameters) >= {"ta_scale_y", "lpf_wn_y", "ta_scale_x"}
    assert best.fitness == pytest.approx(ev["fitness"].min())
    assert 0.5 <= best.parameters["lpf_wn_y"] <= 20.0
    assert np.all(np.diff(ev["best_fitness"].to_numpy()) <= 0)
    assert opened.summary.best_optimizer == "ga" == best.optimizer


@pytest.mark.slow
def test_a_finished_run_is_never_overwritten(trace_path, tmp_path):
    cfg = TuneConfig.from_tables(_config(trace_path, tmp_path), config_text="x")
    tune(cfg, progress=False)
    files = {p: p.read_bytes() for p in (tmp_path / "t").rglob("*") if p.is_file()}
    with pytest.raises(RunError, match="never overwritten"):
        tune(cfg, progress=False)
    assert {p: p.read_bytes() for p in (tmp_path / "t").rglob("*") if p.is_file()} == files


@pytest.mark.slow
def test_an_interrupted_run_resumes_without_repeating_evaluations(
    trace_path, tmp_path, monkeypatch
):
    whole = TuneConfig.from_tables(_config(trace_path, tmp_path / "a"), config_text="x")
    reference = tune(whole, progress=False)

    calls = {"n": 0}
    original = records.SearchRecord.append

    def interrupting_append(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 11:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    cfg = TuneConfig.from_tables(_config(trace_path, tmp_path / "b"), config_text="x")
    monkeypatch.setattr(records.SearchRecord, "append", interrupting_append)
    with pytest.raises(KeyboardInterrupt):
        tune(cfg, progress=False)
    assert len(record_file.read_evaluations(Run.open(cfg.run_dir).record_dir("ga"))) == 10
    calls["n"] = -1000
    resumed = tune(cfg, progress=False)
    a = record_file.read_evaluations(reference.record_dir("ga"))
    b = record_file.read_evaluations(resumed.record_dir("ga"))
    assert calls["n"] == -1000 + len(a) - 10  # only the missing evaluations were computed
    assert resumed.best.fitness == reference.best.fitness
    cols = [c for c in a.columns if c not in ("wall_time_s", "worker")]
    pd.testing.assert_frame_equal(a[cols], b[cols])


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"search": {"free": ["ta_scal_y"]}}, "ta_scal_y.*ta_scale_y"),
        ({"search": {"bounds": {"lpf_wn_y": [20.0, 0.5]}}}, "lpf_wn_y.*20.*0.5"),
        ({"optimizer": {"names": ["simplex"]}}, r"\[optimizer\] names: .*'simplex' is not "
                                                r"one"),
        ({"fitness": {"metrics": ["XYZ"]}}, "XYZ"),
        ({"execution": {"cores": 2}}, r"\[execution\] cores: unknown key \(known: kind, "),
        ({"execution": {"timeout_s": "10"}},
         r"\[execution\] timeout_s: expected a number of seconds > 0 \(at most a day, 86400\), "
         r"got \"10\""),
        ({"execution": {"kind": "process", "in_process": True}},
         r"\[execution\] in_process is only for kind = \"serial\""),
        ({"execution": {"max_tasks_per_child": 0}},
         r"\[execution\] max_tasks_per_child: expected an integer >= 1 \(at most 1000000000\), "
         r"got 0"),
    ],
)
def test_bad_configs_are_clear_errors(trace_path, tmp_path, changes, message):
    with pytest.raises(ConfigError, match=message):
        cfg = TuneConfig.from_tables(_config(trace_path, tmp_path, **changes))
        tune(cfg, progress=False)
    assert not (tmp_path / "t").exists()


def test_a_bad_trace_stops_the_run_before_anything_is_written(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("time,f_x,f_y,f_z,w_x,w_y,w_z\n0,0,0,9.8,0,0,0\n0.01,0,nan,9.8,0,0,0\n0.02,0,0,9.8,0,0,0\n")
    cfg = TuneConfig.from_tables(_config(bad, tmp_path / "out"))
    with pytest.raises(TraceError, match="f_y"):
        tune(cfg, progress=False)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "workspace, message",
    [
        ({"mode": "hard"}, r"\[workspace\] mode: expected one of constraint, penalty, off"),
        ({"max_stroke_fraction": 1.2}, r"\[workspace\] max_stroke_fraction: expected a number "
                                       r"in \(0, 1\]"),
        ({"weight": -1}, r"\[workspace\] weight: expected a number >= 0"),
        ({"pose_limits": {"surge": 0.3}}, r"\[workspace\] pose_limits: unknown DoF\(s\) surge"),
        ({"margin": 0.1}, r"\[workspace\] margin: unknown key"),
    ],
)
def test_bad_workspace_tables_are_one_line_config_errors(trace_path, tmp_path, workspace,
                                                         message):
    with pytest.raises(ConfigError, match=message) as info:
        TuneConfig.from_tables(_config(trace_path, tmp_path, workspace=workspace))
    assert "\n" not in str(info.value) and str(info.value).startswith("config")
    assert "[workspace]" in str(info.value)


@pytest.mark.slow
def test_the_demo_config_tunes_to_a_set_that_never_reaches_a_stroke_end(tmp_path):
    """configs/lap_gt_car.toml on the bundled lap (its washout defaults sit on the stops for most of
    the lap), CMA-ES at a reduced budget: the best set never reaches a stroke end and keeps
    within max_stroke_fraction, re-evaluated independently of the records."""
    from mcatune.evaluation.evaluate import Evaluator
    from mcatune.runs.tune import prepare

    cfg = TuneConfig.from_toml(ROOT / "configs" / "lap_gt_car.toml", name="demo_ws",
                               output_dir=tmp_path, optimizers=("cmaes",),
                               max_evaluations=60, executor="serial")
    assert cfg.workspace.mode == "constraint" and cfg.workspace.max_stroke_fraction == 0.9
    run = tune(cfg, progress=False)
    setup, space = prepare(cfg)
    defaults = {p.name: p.default for p in space.parameters}
    with Evaluator(setup) as ev:
        before = ev.evaluate(defaults).workspace_use
        best = ev.evaluate(run.best.parameters)
    assert before.limit_time_s > 10.0  # the problem: the defaults park the platform
    use = best.workspace_use
    assert use.limit_time_s == 0.0
    assert use.peak_stroke_fraction <= cfg.workspace.max_stroke_fraction
    assert use.feasible and best.fitness == best.fidelity == run.best.fitness
    summary = Run.open(tmp_path / "demo_ws").summary
    assert summary.best_fidelity == best.fidelity
    assert summary.best_workspace["limit_time_s"] == 0.0
    df = record_file.read_evaluations(tmp_path / "demo_ws" / "cmaes")
    assert {"fidelity", "workspace_violation", "limit_time_s", "peak_stroke_fraction",
            "peak_velocity_fraction"} <= set(df.columns)
    assert (df["workspace_feasible"] == 0.0).any()  # the search did meet infeasible sets


@pytest.mark.parametrize(
    "optimizer, message",
    [
        ({"objectives": ["fidelity", "stroke"]},
         r"\[optimizer\] objectives: unknown column\(s\) 'stroke' \(choose from fitness, "
         r"fidelity, workspace_violation, limit_time_s"),
        ({"objectives": ["fidelity"]}, r"objectives: a multi-objective optimizer needs at "
                                       r"least 2, got 1"),
        ({"objectives": "fidelity"}, "objectives must be a list of record column names"),
        ({"objectives": ["fidelity", "fidelity"]}, "objectives: 'fidelity' given twice"),
        ({"objectives": ["fidelity", "workspace_feasible"]}, "'workspace_feasible'"),
        ({"select": "kne"}, r"\[optimizer\] select must be one of best_feasible, knee, "
                            "got 'kne'"),
        ({"select": 3}, "select must be one of best_feasible, knee, got 3"),
        ({"names": ["cmaes"], "select": "knee"},
         r"\[optimizer\] select applies only to multi-objective optimizers \(nsga2\)"),
        ({"names": ["ga"], "objectives": ["fidelity", "limit_time_s"], "select": "knee"},
         "objectives and select apply only"),
        ({"options": {"nsga2": {"n_objectives": 3}}},
         r"\[optimizer.options.nsga2\] n_objectives is set by \[optimizer\] objectives"),
    ],
)
def test_bad_objectives_and_select_are_one_line_config_errors(trace_path, tmp_path, optimizer,
                                                              message):
    table = {"names": ["nsga2"], **optimizer}
    with pytest.raises(ConfigError, match=message) as info:
        TuneConfig.from_tables(_config(trace_path, tmp_path, optimizer=table))
    assert "\n" not in str(info.value) and str(info.value).startswith("config [optimizer")


def test_objectives_select_and_violation_column_from_the_config(trace_path, tmp_path):
    cfg = TuneConfig.from_tables(_config(trace_path, tmp_path, optimizer={"names": ["nsga2"]}))
    assert cfg.objectives == ("fidelity", "peak_stroke_fraction")
    assert cfg.select == "best_feasible" and cfg.violation_column == "constraint_violation"
    penalty = {"names": ["nsga2"], "objectives": ["fitness", "limit_time_s",
                                                  "peak_velocity_fraction"], "select": "knee"}
    cfg = TuneConfig.from_tables(_config(trace_path, tmp_path, workspace={"mode": "penalty"},
                                       optimizer=penalty))
    assert cfg.objectives == ("fitness", "limit_time_s", "peak_velocity_fraction")
    # the false-cue rule is still a constraint (its default)
    assert cfg.select == "knee" and cfg.violation_column == "constraint_violation"
    cfg = TuneConfig.from_tables(_config(trace_path, tmp_path, workspace={"mode": "penalty"},
                                       false_cues={"mode": "penalty"}, optimizer=penalty))
    assert cfg.violation_column == "constraint_violation"  # the missing-cue rule is one
    cfg = TuneConfig.from_tables(_config(trace_path, tmp_path, workspace={"mode": "penalty"},
                                       false_cues={"mode": "penalty"},
                                       missing_cues={"mode": "off"}, optimizer=penalty))
    assert cfg.violation_column is None  # no rule is a constraint: every row feasible


# ------------------------------------------------------------- failed evaluations (part C)


@pytest.fixture(scope="module")
def broken_platforms(tmp_path_factory) -> dict[str, Path]:
    """Our hexapod recompiled to crash (SIGSEGV) while the commanded surge exceeds 0.15 m,
    and to fail every step (fmi2Error): tests/faulty_fmu."""
    import shutil
    import sys

    sys.path.insert(0, str(ROOT / "tests"))
    from faulty_fmu import build_faulty_fmu

    from mcatune.builder import ensure_fmu

    d = tmp_path_factory.mktemp("broken")
    source = shutil.copy(ensure_fmu("MCAPlatforms.Hexapod6DOF"), d / "Hexapod6DOF.fmu")
    return {
        "crash": build_faulty_fmu(d / "crash.fmu", kind="crash", input_name="cmd_y",
                                  input_above=0.15, source=Path(source)),
        "error": build_faulty_fmu(d / "error.fmu", kind="error", source=Path(source)),
    }


def _broken_config(trace_path, out, platform: Path, n: int) -> dict:
    return _config(trace_path, out, search={"free": ["ta_scale_y"], "bounds": {}},
                   platform={"fmu": str(platform)},
                   optimizer={"names": ["montecarlo"], "max_evaluations": n})


@pytest.mark.slow
def test_a_crashed_vector_is_recorded_as_such_and_not_evaluated_again_on_resume(
        trace_path, tmp_path, monkeypatch, broken_platforms):
    """On the 4-s trace the commanded surge grows with ta_scale_y and passes 0.15 m near
    0.45: the sets above crash their worker; they are recorded (failure "crash", fitness
    inf) and a resumed run takes them from the records."""
    whole = TuneConfig.from_tables(_broken_config(trace_path, tmp_path / "a",
                                                broken_platforms["crash"], 10), config_text="c")
    first = tune(whole, progress=False)
    a = record_file.read_evaluations(first.record_dir("montecarlo"))
    crashed = a["failure"] == "crash"
    assert crashed.any() and (~crashed).any()
    assert (a.loc[crashed, "error"] == "worker crashed with SIGSEGV").all()
    assert (a.loc[crashed, "fitness"] == math.inf).all()
    assert a.loc[~crashed, "failure"].isna().all()  # empty for a success
    assert a.loc[~crashed, "param:ta_scale_y"].max() < a.loc[crashed, "param:ta_scale_y"].min()
    assert first.state("montecarlo")["failures"] == {"crash": int(crashed.sum())}
    # the start set (ta_scale_y at its default 0.5) crashes too, and with it the missing-cue
    # rule's reference: the run says so and judges against the allowance alone, instead
    # of failing every candidate at its worker's first evaluation
    assert any("missing-cue rule's reference" in n and "SIGSEGV" in n
               for n in first.summary.notes)

    first_crash = int(np.argmax(crashed.to_numpy()))
    stop_at = first_crash + 2  # interrupt after the first crashed row is on disk
    calls = {"n": 0}
    original = records.SearchRecord.append

    def interrupting_append(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == stop_at + 1:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    cfg = TuneConfig.from_tables(_broken_config(trace_path, tmp_path / "b",
                                              broken_platforms["crash"], 10), config_text="c")
    monkeypatch.setattr(records.SearchRecord, "append", interrupting_append)
    with pytest.raises(KeyboardInterrupt):
        tune(cfg, progress=False)
    calls["n"] = -1000
    b = record_file.read_evaluations(tune(cfg, progress=False).record_dir("montecarlo"))
    assert calls["n"] == -1000 + len(a) - stop_at  # the recorded crash was not re-run
    cols = ["eval", "error", "failure", "fitness", "param:ta_scale_y", "fidelity"]
    pd.testing.assert_frame_equal(a[cols], b[cols])


@pytest.mark.slow
def test_no_successful_evaluation_is_a_one_line_error_and_stays_one(trace_path, tmp_path,
                                                                    broken_platforms):
    cfg = TuneConfig.from_tables(_broken_config(trace_path, tmp_path, broken_platforms["error"],
                                              5), config_text="e")
    for _ in range(2):  # the rerun finds the finished optimizer and no best set
        with pytest.raises(RunError, match=r"run t: no successful evaluation \(montecarlo: 5 "
                                           r"evaluation\(s\), failures error 5\)") as info:
            tune(cfg, progress=False)
        assert "\n" not in str(info.value)
    run = Run.open(tmp_path / "t")
    sub = run.record_dir("montecarlo")
    assert run.best_record("montecarlo") is None and not run.finished and run.best is None
    state = run.state("montecarlo")
    assert state["status"] == "finished" and state["failures"] == {"error": 5}
    assert state["note"] == "no successful evaluation: 5 recorded, all failed"
    df = record_file.read_evaluations(sub)
    assert (df["failure"] == "error").all() and df["error"].str.startswith("FmuError").all()


def test_a_zero_budget_is_refused_before_anything_is_written(trace_path, tmp_path, capsys):
    from mcatune.cli import main

    config = tmp_path / "zero.toml"
    config.write_text(f'[run]\nname = "zero"\noutput_dir = "{tmp_path / "out"}"\n'
                      f'[trace]\npath = "{trace_path}"\n[search]\nfree = ["ta_scale_y"]\n'
                      '[optimizer]\nnames = ["cmaes"]\nmax_evaluations = 0\n'
                      '[execution]\nkind = "serial"\n')
    assert main(["tune", str(config), "--no-report", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"mcatune: error: {config}: [optimizer] max_evaluations: expected an "
                   "integer >= 1 (at most 1000000000), got 0")
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_execution_settings_reach_the_executor(trace_path, tmp_path):
    """[execution] timeout_s and in_process from the config: an evaluation in this process
    (no worker) whose records name this process as the worker."""
    import os
    import socket

    cfg = TuneConfig.from_tables(_config(trace_path, tmp_path, execution={
        "kind": "serial", "in_process": True, "timeout_s": 30.0},
        optimizer={"max_evaluations": 4}), config_text="x")
    assert (cfg.in_process, cfg.timeout_s, cfg.max_tasks_per_child) == (True, 30.0, None)
    tune(cfg, progress=False)
    df = record_file.read_evaluations(tmp_path / "t" / "ga")
    assert (df["worker"] == f"{socket.gethostname()}:{os.getpid()}").all()


@pytest.fixture(scope="module")
def fixed_fmus(tmp_path_factory) -> dict:
    """Copies of the washout and the hexapod FMU, as ``[washout]``/``[platform]`` tables:
    runs compared bit for bit must not see an FMU rebuilt between them (a source edited
    meanwhile)."""
    import shutil

    from mcatune.builder import ensure_fmu

    folder = tmp_path_factory.mktemp("fmus")
    out = {}
    for table, model in (("washout", "MCATune.ClassicalWashout"),
                         ("platform", "MCAPlatforms.Hexapod6DOF")):
        path = ensure_fmu(model)
        out[table] = {"fmu": str(shutil.copy(path, folder / path.name))}
    return out


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["serial", "process"])
def test_the_verdict_takes_the_runs_own_final_re_runs(trace_path, tmp_path, kind, fixed_fmus):
    """The run's final re-runs of the defaults and the tuned set (two tasks through its
    executor, side by side in a pool of two) are what its verdict shows: the same signals,
    figures and baseline, bit for bit, as the report of the run read back from its folder,
    which re-evaluates both in an isolated worker of its own."""
    from mcatune.runs.results import collect

    cfg = TuneConfig.from_tables(_config(trace_path, tmp_path, execution={
        "kind": kind, "n_workers": 2}, **fixed_fmus), config_text="x")
    run = tune(cfg, progress=False)
    mine = run.collect()  # what the verdict was computed from
    fresh = collect(Run.open(tmp_path / "t"))  # re-evaluated anew
    assert run.summary.verdict is not None
    assert mine.from_run and not fresh.from_run
    for which in ("before", "after"):
        a, b = getattr(mine, which), getattr(fresh, which)
        assert a.fitness == b.fitness and a.fidelity == b.fidelity
        for name in ("felt", "actual_pose", "actuator_length_m", "actuator_velocity_m_s"):
            assert np.array_equal(getattr(a, name), getattr(b, name))
        pd.testing.assert_frame_equal(a.indicators, b.indicators)
    assert mine.before.parameters == fresh.before.parameters
    assert mine.after.fitness == run.summary.best_fitness  # the tuned set, as recorded
    assert mine.baseline.to_dict() == fresh.baseline.to_dict()
    assert mine.limits == fresh.limits
    figures = run.summary.per_trace["tuning"]
    assert figures["defaults"]["fitness"] == fresh.before.fitness
    assert figures["tuned"]["fitness"] == fresh.after.fitness


@pytest.mark.slow
def test_a_pool_of_two_gives_the_serial_runs_records_and_summary(trace_path, tmp_path,
                                                                 fixed_fmus):
    """The same seed through one worker and through two: the same vectors asked batch by
    batch, the same figures, the same set and summary figures, bit for bit (only the
    arrival order within a batch, the timings and the workers differ)."""
    runs = {}
    for kind in ("serial", "process"):
        cfg = TuneConfig.from_tables(_config(trace_path, tmp_path / kind, execution={
            "kind": kind, "n_workers": 2}, **fixed_fmus), config_text="x")
        runs[kind] = tune(cfg, progress=False)
    rows = {}
    for kind, run in runs.items():
        ev = record_file.read_evaluations(run.record_dir("ga"))
        ev = ev.drop(columns=["eval", "wall_time_s", "worker", "best_fitness"])
        rows[kind] = ev.sort_values([c for c in ev.columns if c.startswith("param:")]
                                    + ["batch"], kind="stable").reset_index(drop=True)
    pd.testing.assert_frame_equal(rows["serial"], rows["process"])
    a, b = runs["serial"].summary, runs["process"].summary
    assert a.best_parameters == b.best_parameters and a.best_fitness == b.best_fitness
    assert a.per_trace == b.per_trace and a.baseline == b.baseline
    # every verdict line but "still improving", which reads the rows in the order they
    # arrived (the pool's last batch arrives in another order: noted in docs/speed.md)
    serial, pool = ([line for line in s.verdict.lines if line["key"] != "improving"]
                    for s in (a, b))
    assert serial == pool and len(serial) == len(a.verdict.lines) - 1
