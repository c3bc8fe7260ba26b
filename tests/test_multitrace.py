"""One parameter set for many manoeuvres: several traces per evaluation, their aggregate, the
config forms, records, resume and the final per-trace re-runs (docs/multitrace.md). The
aggregates are checked against single-trace evaluations made by separate evaluators and
against the formulas written out here."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mcatune.builder import ensure_fmu
from mcatune.cli import main
from mcatune.conventions import G
from mcatune.errors import ConfigError, TraceError
from mcatune.evaluation.cues import FalseCueSpec
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.evaluation.results import MultiTraceResult
from mcatune.evaluation.trace_specs import TraceSpec, aggregate_values
from mcatune.evaluation.workspace import WORKSPACE_CONSTRAINT_OFFSET, WorkspaceSpec
from mcatune.runs.layout import EVALUATIONS_FILE, FRONT_FILE
from mcatune.runs.run import Run, tune
from mcatune.runs.tune import KEEP, prepare
from mcatune.runs.tune_config import TuneConfig
from mcatune.signals.start import MidManoeuvreWarning, fade_in
from mcatune.signals.traces import save_trace, trace_from_arrays
from mcatune.tuning import record_file, records
from mcatune.tuning.executors import SerialExecutor, VectorSpec


def _motion(t: np.ndarray, amp: float, freq_hz: float) -> np.ndarray:
    """Surge-heave-yaw manoeuvre at rest at t = 0, amplitude ``amp`` m/s^2."""
    ramp = np.clip(t, 0, 1)
    m = np.zeros((len(t), 6))
    m[:, 1] = amp * np.sin(2 * np.pi * freq_hz * t) * ramp
    m[:, 0] = 0.3 * amp * np.sin(0.9 * t) * ramp
    m[:, 2] = G + 0.1 * amp * np.sin(3.0 * t) * ramp
    m[:, 5] = 0.05 * amp * np.sin(1.3 * t) * ramp
    return m


def _trace(name: str, amp: float, freq_hz: float, duration_s: float = 4.0):
    t = np.arange(int(round(duration_s / 0.01)) + 1) * 0.01
    return trace_from_arrays(t, _motion(t, amp, freq_hz), name)


@pytest.fixture(scope="module")
def fmus() -> dict[str, Path]:
    return {"washout": ensure_fmu("MCATune.ClassicalWashout"),
            "hexapod": ensure_fmu("MCAPlatforms.Hexapod6DOF")}


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """gentle and calm stay well inside the workspace with the washout defaults; hard
    (3 m/s^2 at 0.3 Hz) sits on a stroke end for 0.68 s, harder (6 m/s^2 at 0.25 Hz) for
    1.8 s."""
    d = tmp_path_factory.mktemp("traces")
    out = {}
    for name, amp, f in (("gentle", 0.5, 0.5), ("calm", 0.8, 0.35), ("hard", 3.0, 0.3),
                         ("harder", 6.0, 0.25)):
        out[name] = save_trace(_trace(name, amp, f), d / f"{name}.csv")
    return out


def _setup(fmus, specs, **kw) -> EvaluationSetup:
    return EvaluationSetup(fmus["washout"], fmus["hexapod"], specs[0].path, traces=tuple(specs),
                           **kw)


def _single(fmus, spec: TraceSpec, **kw):
    """The trace evaluated alone, by an evaluator of its own."""
    with Evaluator(_setup(fmus, [spec], **kw)) as ev:
        return ev.evaluate({})


def _type7_quantile(values, q):
    """Hyndman & Fan's definition 7, written out: linear between order statistics."""
    v = np.sort(np.asarray(values, dtype=float))
    h = q * (len(v) - 1)
    lo = int(math.floor(h))
    hi = min(lo + 1, len(v) - 1)
    return v[lo] + (h - lo) * (v[hi] - v[lo])


def test_aggregate_values_known_answers():
    v = [3.0, 1.0, 2.0]
    assert aggregate_values(v) == 2.0
    assert aggregate_values(v, [1, 1, 2]) == pytest.approx((3 + 1 + 4) / 4)
    assert aggregate_values(v, how="max") == 3.0
    assert aggregate_values(v, how="quantile", quantile=1.0) == 3.0
    assert aggregate_values(v, how="quantile", quantile=0.5) == 2.0  # the median
    assert aggregate_values(v, how="quantile", quantile=0.75) == 2.5  # between 2nd and 3rd
    assert math.isnan(aggregate_values([1.0, math.nan]))
    tables = np.arange(12.0).reshape(2, 2, 3)  # two traces' 2 x 3 tables
    np.testing.assert_array_equal(aggregate_values(tables, how="max"), tables[1])
    np.testing.assert_array_equal(aggregate_values(tables, [1, 3]),
                                  0.25 * tables[0] + 0.75 * tables[1])


@pytest.mark.parametrize("aggregate, quantile, weights, mode", [
    ("mean", 0.9, (1.0, 3.0, 2.0), "constraint"),
    ("mean", 0.9, (1.0, 1.0, 1.0), "penalty"),
    ("max", 0.9, (1.0, 1.0, 1.0), "constraint"),
    ("quantile", 0.6, (1.0, 1.0, 1.0), "penalty"),
])
def test_the_aggregate_equals_the_documented_combination_of_single_trace_evaluations(
        fmus, files, aggregate, quantile, weights, mode):
    names = ("gentle", "hard", "harder")
    specs = [TraceSpec(files[n], weight=w) for n, w in zip(names, weights, strict=True)]
    ws = WorkspaceSpec(mode=mode, weight=0.7)
    off = FalseCueSpec(mode="off")  # the workspace rule's combination alone (test_cues.py)
    singles = [_single(fmus, s, workspace=ws, false_cues=off) for s in specs]
    with Evaluator(_setup(fmus, specs, aggregate=aggregate, quantile=quantile,
                          workspace=ws, false_cues=off)) as ev:
        multi = ev({})
    assert isinstance(multi, MultiTraceResult)
    assert multi.labels == names
    fid = np.array([r.fidelity for r in singles])
    w = np.array(weights)
    expected = {"mean": float(np.sum(w * fid) / np.sum(w)), "max": float(fid.max()),
                "quantile": float(_type7_quantile(fid, quantile))}[aggregate]
    assert multi.fidelity == pytest.approx(expected, rel=1e-12)
    # each trace's own figures are those of the trace evaluated alone
    for label, single in zip(multi.labels, singles, strict=True):
        assert multi.results[label].fidelity == pytest.approx(single.fidelity, rel=1e-12)
        assert multi.results[label].workspace_use.violation == pytest.approx(
            single.workspace_use.violation, rel=1e-12, abs=1e-12)
    # the indicator table cell by cell, the same way
    cells = np.stack([r.indicators.to_numpy() for r in singles])
    for i in range(cells.shape[1]):
        for j in range(cells.shape[2]):
            v = cells[:, i, j]
            want = {"mean": np.sum(w * v) / np.sum(w), "max": v.max(),
                    "quantile": _type7_quantile(v, quantile)}[aggregate]
            assert multi.indicators.iat[i, j] == pytest.approx(want, rel=1e-12)
    # workspace: violations and times at a limit add up, peak fractions are the worst
    uses = [r.workspace_use for r in singles]
    assert uses[0].feasible and not uses[1].feasible and not uses[2].feasible
    assert multi.workspace_use.violation == pytest.approx(sum(u.violation for u in uses))
    assert multi.workspace_use.violation > max(u.violation for u in uses) + 0.5
    assert multi.workspace_use.limit_time_s == pytest.approx(sum(u.limit_time_s for u in uses))
    assert multi.workspace_use.limit_time_s > max(u.limit_time_s for u in uses) + 0.5
    assert multi.workspace_use.peak_stroke_fraction == max(u.peak_stroke_fraction for u in uses)
    assert not multi.workspace_use.feasible
    v = sum(u.violation for u in uses)
    want_fitness = (WORKSPACE_CONSTRAINT_OFFSET + v if mode == "constraint"
                    else expected + 0.7 * v)
    assert multi.fitness == pytest.approx(want_fitness, rel=1e-12)
    record = multi.per_trace["hard"]
    assert record["fidelity"] == singles[1].fidelity
    assert record["limit_time_s"] == singles[1].workspace_use.limit_time_s
    assert record["f_y.NPC"] == singles[1].indicators.loc["f_y", "NPC"]


def test_a_feasible_mean_does_not_hide_an_infeasible_trace(fmus, files):
    """The easy trace weighs 100 times the hard one: a mean of the per-trace fitnesses would
    rank the set ~100 times lower than an infeasible one; the run's fitness does not."""
    specs = [TraceSpec(files["gentle"], weight=100.0), TraceSpec(files["hard"], weight=1.0)]
    with Evaluator(_setup(fmus, specs)) as ev:
        multi = ev.evaluate_traces({})
    per_trace = [r.fitness for r in multi.results.values()]
    assert per_trace[0] < 2 and per_trace[1] > WORKSPACE_CONSTRAINT_OFFSET
    assert np.average(per_trace, weights=[100, 1]) < WORKSPACE_CONSTRAINT_OFFSET / 50
    # the rules' violations over both traces: the workspace's and the false cues'
    assert multi.constraint_violation == pytest.approx(
        multi.workspace_use.violation + multi.false_cue_use.violation, rel=1e-12)
    assert multi.fitness == WORKSPACE_CONSTRAINT_OFFSET + multi.constraint_violation
    assert multi.fidelity < 2  # the fidelity itself is the weighted mean


@pytest.mark.slow
def test_the_fmus_are_loaded_once_for_all_traces_and_evaluations(fmus, files, monkeypatch):
    import mcatune.evaluation.evaluate as evaluate_module

    made = []
    base = evaluate_module.FmuInstance

    class Counting(base):  # instrumentation: counts the instances, changes nothing
        def __init__(self, *args, **kwargs):
            made.append(args[1] if len(args) > 1 else kwargs.get("role"))
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(evaluate_module, "FmuInstance", Counting)
    specs = [TraceSpec(files[n]) for n in ("gentle", "calm", "hard")]
    setup = _setup(fmus, specs)
    with Evaluator(setup) as ev:
        first = [ev({"ta_scale_y": s}) for s in (0.2, 0.4, 0.6)]
    assert sorted(made) == ["platform", "washout"]
    monkeypatch.setattr(evaluate_module, "FmuInstance", base)
    # the same through an isolated worker: one worker runs every trace, same numbers
    from mcatune.fmu.parameters import Parameter
    from mcatune.tuning.space import SearchSpace

    space = SearchSpace((Parameter("ta_scale_y", 0.0, 1.0, 0.5),))
    with SerialExecutor() as ex:
        results = ex.map(VectorSpec(setup, space, KEEP), np.array([[0.2], [0.4], [0.6]]))
    assert len({r.worker for r in results}) == 1
    for r, ref in zip(results, first, strict=True):
        assert r.error is None and r.value["fitness"] == ref.fitness
        assert set(r.value["per_trace"]) == {"gentle", "calm", "hard"}
        assert r.value["per_trace"]["calm"]["fidelity"] == ref.results["calm"].fidelity


def test_windows_mappings_and_fade_ins_per_trace(fmus, tmp_path):
    """One setup, three ways of reading one manoeuvre; each trace's evaluation equals the
    evaluation of the trace made by hand."""
    t = np.arange(801) * 0.01
    m = _motion(t, 1.2, 0.4)
    m[:, 1] += 0.8  # starts mid-manoeuvre: 0.8 m/s^2 forward at t = 0
    native = save_trace(trace_from_arrays(t, m, "native"), tmp_path / "native.csv")
    # the same motion as another tool logs it: ISO 8855 axes (x forward, y left, z up), g,
    # deg/s, its own names and a time column in ms
    iso = pd.DataFrame({"t_ms": t * 1000, "ax": m[:, 1] / G, "ay": -m[:, 0] / G,
                        "az": m[:, 2] / G, "p": np.degrees(m[:, 4]),
                        "q": -np.degrees(m[:, 3]), "r": np.degrees(m[:, 5])})
    iso.to_csv(tmp_path / "logger.csv", index=False, float_format="%.17g")
    (tmp_path / "logger.toml").write_text(
        '[source]\nformat = "csv"\naxes = "iso8855"\n[columns]\n'
        'time = { column = "t_ms", unit = "ms" }\n'
        'f_x = { column = "ax", unit = "g" }\nf_y = { column = "ay", unit = "g" }\n'
        'f_z = { column = "az", unit = "g" }\nw_x = { column = "p", unit = "deg/s" }\n'
        'w_y = { column = "q", unit = "deg/s" }\nw_z = { column = "r", unit = "deg/s" }\n')
    specs = [TraceSpec(native, label="window", start_s=2.0, end_s=6.0),
             TraceSpec(tmp_path / "logger.csv", label="mapped", mapping=tmp_path / "logger.toml",
                       fade_in_s=1.0),
             TraceSpec(native, label="faded", fade_in_s=1.0)]
    with Evaluator(_setup(fmus, specs)) as ev:
        multi = ev.evaluate_traces({})
        assert ev.traces["window"].time_s[0] == 0.0 and ev.traces["window"].n_samples == 401
    plain = trace_from_arrays(t, m, "native")
    by_hand = {"window": trace_from_arrays(t[200:601] - 2.0, m[200:601], "w"),
               "faded": fade_in(plain, 1.0)}
    setup1 = EvaluationSetup(fmus["washout"], fmus["hexapod"], native)
    for label, trace in by_hand.items():
        with Evaluator(setup1, trace=trace) as ev:
            ref = ev.evaluate({})
        assert multi.results[label].fidelity == pytest.approx(ref.fidelity, rel=1e-12)
        np.testing.assert_allclose(multi.results[label].felt, ref.felt, rtol=0, atol=1e-12)
    # the mapped recording, faded in, is the native trace faded in (units and axes undone)
    np.testing.assert_allclose(multi.results["mapped"].vehicle, multi.results["faded"].vehicle,
                               rtol=0, atol=1e-9)
    assert multi.results["mapped"].fidelity == pytest.approx(multi.results["faded"].fidelity,
                                                             rel=1e-9)


# --------------------------------------------------------------------------- configs


def _config(files, out: Path, trace: dict, **changes) -> dict:
    cfg = {
        "run": {"name": "m", "output_dir": str(out), "seed": 3},
        "trace": trace,
        "search": {"free": ["ta_scale_y", "lpf_wn_y"], "bounds": {"lpf_wn_y": [0.5, 20.0]}},
        "fitness": {"metrics": ["NPC", "NAAD"], "dofs": ["f_y", "f_z"]},
        "optimizer": {"names": ["cmaes"], "max_evaluations": 16},
        "execution": {"kind": "serial"},
    }
    cfg.update(changes)
    return cfg


def test_the_config_forms(files, tmp_path):
    short = TuneConfig.from_tables(_config(files, tmp_path, {"path": str(files["hard"])}))
    assert short.labels == ("hard",) and short.trace_path == files["hard"]
    paths = TuneConfig.from_tables(_config(files, tmp_path, {
        "paths": [str(files["gentle"]), str(files["hard"]), str(files["hard"])],
        "weights": [1, 2, 3], "fade_in_s": 0.5}))
    assert paths.labels == ("gentle", "hard", "hard-2")
    assert [t.weight for t in paths.traces] == [1.0, 2.0, 3.0]
    assert all(t.fade_in_s == 0.5 for t in paths.traces)
    table = TuneConfig.from_tables(_config(files, tmp_path, {
        "aggregate": "quantile", "quantile": 0.75, "end_s": 3.0,
        "files": [{"path": str(files["gentle"]), "label": "g", "start_s": 1.0},
                  {"path": str(files["calm"]), "end_s": 2.5, "fade_in_s": 0.2}]},
        validation={"paths": [str(files["hard"])]}))
    g, c = table.traces
    assert (g.label, g.start_s, g.end_s, g.fade_in_s) == ("g", 1.0, 3.0, 0.0)
    assert (c.label, c.start_s, c.end_s, c.fade_in_s) == ("calm", None, 2.5, 0.2)
    assert (table.aggregate, table.quantile) == ("quantile", 0.75)
    assert [v.label for v in table.validation] == ["hard"]


@pytest.mark.parametrize("trace, message", [
    ({"path": "a.csv", "paths": ["b.csv"]}, r"\[trace\]: give one of path, paths and files"),
    ({"paths": ["a.csv", "b.csv"], "weights": [1]}, r"weights must be a list of 2 numbers"),
    ({"files": [{"path": "a.csv", "wieght": 2}]}, r"files\[0\]: unknown key\(s\) wieght"),
    ({"files": [{"path": "a.csv", "label": "x"}, {"path": "b.csv", "label": "x"}]},
     r"files\[1\]: label 'x' is already used by .*files\[0\]"),
    ({"paths": ["a.csv", "b.csv"], "weights": [1, 2], "aggregate": "max"},
     r"weights apply to aggregate = \"mean\" only"),
    ({"paths": ["a.csv"], "aggregate": "quantile", "quantile": 1.5}, r"quantile must be in"),
    ({"paths": ["a.csv"], "quantile": 0.5}, r"quantile goes with aggregate = \"quantile\""),
    ({"paths": ["a.csv"], "aggregate": "median"}, r"aggregate: expected how the traces' "
                                                  r'fitness combine: "mean", "max" or'),
    ({"files": [{"path": "a.csv", "label": "a.b"}]}, r"files\[0\]: .*label 'a.b' must use"),
    ({"files": [{"path": "a.csv", "label": "f_y"}]}, r"not be a DoF name"),
    ({"paths": ["a.csv"], "start_s": 3.0, "end_s": 2.0}, r"paths\[0\]: .*start_s .* before"),
    ({"paths": ["a.csv"], "fade_in_s": -1}, r"fade_in_s must be >= 0"),
    ({"paths": ["a.csv"], "weights": [0]}, r"weight must be > 0"),
    ({"paths": "a.csv"}, r"paths must be a non-empty list"),
    ({}, r"\[trace\] path is missing"),
])
def test_bad_trace_tables_are_one_line_config_errors(files, tmp_path, trace, message):
    with pytest.raises(ConfigError, match=message) as info:
        TuneConfig.from_tables(_config(files, tmp_path, trace), where="x.toml")
    assert "\n" not in str(info.value) and str(info.value).startswith("x.toml")


def _bad_row(tmp_path: Path) -> Path:
    bad = tmp_path / "bad.csv"
    bad.write_text("time,f_x,f_y,f_z,w_x,w_y,w_z\n0,0,0,9.8,0,0,0\n0.01,0,0,9.8,0,0,0\n"
                   "0.02,0,zero,9.8,0,0,0\n0.03,0,0,9.8,0,0,0\n")
    return bad


@pytest.mark.parametrize("which", ["missing", "bad_row", "window", "validation"])
def test_a_bad_second_trace_stops_the_run_before_anything_is_written(files, tmp_path, which):
    out = tmp_path / "out"
    trace = {"paths": [str(files["gentle"]), str(tmp_path / "nope.csv")]}
    changes = {}
    message = "nope.csv: no such trace file"
    if which == "bad_row":
        trace["paths"][1] = str(_bad_row(tmp_path))
        message = r"bad.csv: column 'f_y', data row 3 \(CSV line 4\): not a number: 'zero'"
    elif which == "window":
        trace = {"files": [{"path": str(files["gentle"])},
                           {"path": str(files["hard"]), "start_s": 5.0}]}
        message = r"hard.csv: start_s 5 s is outside the trace \(the trace runs from 0 to 4 s\)"
    elif which == "validation":
        trace = {"paths": [str(files["gentle"])]}
        changes = {"validation": {"paths": [str(_bad_row(tmp_path))]}}
        message = r"bad.csv: column 'f_y', data row 3"
    cfg = TuneConfig.from_tables(_config(files, out, trace, **changes))
    with pytest.raises(TraceError, match=message):
        tune(cfg, progress=False)
    assert not out.exists()


@pytest.mark.slow
def test_the_command_line_takes_several_traces_and_refuses_a_bad_one(files, tmp_path, capsys):
    config = tmp_path / "c.toml"
    config.write_text(
        f'[run]\nname = "cli"\noutput_dir = "{tmp_path / "runs"}"\n'
        f'[trace]\npath = "{files["calm"]}"\n'
        '[search]\nfree = ["ta_scale_y"]\n[fitness]\nmetrics = ["NPC"]\ndofs = ["f_y"]\n'
        '[optimizer]\nnames = ["montecarlo"]\nmax_evaluations = 4\n'
        '[execution]\nkind = "serial"\n')
    bad = _bad_row(tmp_path)
    code = main(["tune", str(config), "--trace", str(files["gentle"]), "--trace", str(bad),
                 "--no-report", "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0 and "bad.csv: column 'f_y', data row 3" in err
    assert not (tmp_path / "runs").exists()
    code = main(["tune", str(config), "--trace", str(files["gentle"]), "--trace",
                 str(files["hard"]), "--no-report", "--no-progress"])
    assert code == 0
    run = Run.open(tmp_path / "runs" / "cli")
    assert [t["label"] for t in run.summary.traces] == ["gentle", "hard"]
    df = record_file.read_evaluations(run.record_dir("montecarlo"))
    assert {"gentle.fidelity", "hard.limit_time_s"} <= set(df.columns)
    # resuming with other traces is refused (the config file alone is the same)
    run.summary_path.unlink()
    code = main(["tune", str(config), "--trace", str(files["calm"]), "--no-report",
                 "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "was started on other traces" in err


@pytest.mark.slow
def test_simulate_of_a_multi_trace_run_replays_every_trace(files, tmp_path, capsys):
    """``simulate --run`` replays every trace, labelled, and compares their combination
    (not one trace's fitness) with the run's aggregate (tests/test_simulate.py: more)."""
    config = tmp_path / "c.toml"
    config.write_text(
        f'[run]\nname = "two"\noutput_dir = "{tmp_path / "runs"}"\n'
        f'[trace]\npaths = ["{files["gentle"]}", "{files["hard"]}"]\n'
        '[search]\nfree = ["ta_scale_y"]\n[fitness]\nmetrics = ["NPC"]\ndofs = ["f_y"]\n'
        '[workspace]\nmode = "off"\n'
        '[optimizer]\nnames = ["montecarlo"]\nmax_evaluations = 3\n'
        '[execution]\nkind = "serial"\n')
    assert main(["tune", str(config), "--no-report", "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["simulate", "--run", str(tmp_path / "runs" / "two")]) == 0
    out = capsys.readouterr().out
    assert "2 traces: gentle (tuning), hard (tuning)" in out
    assert "== trace gentle (tuning" in out and "== trace hard (tuning" in out
    assert "recorded by the run (montecarlo): the same" in out


# --------------------------------------------------------------------------- runs


@pytest.mark.slow
def test_a_resumed_multi_trace_run_repeats_nothing(files, tmp_path, monkeypatch):
    trace = {"files": [{"path": str(files["gentle"])}, {"path": str(files["hard"]),
                                                          "weight": 2.0}]}
    whole = TuneConfig.from_tables(_config(files, tmp_path / "a", trace), config_text="x")
    reference = tune(whole, progress=False)
    calls = {"n": 0}
    original = records.SearchRecord.append

    def interrupting_append(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 7:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    cfg = TuneConfig.from_tables(_config(files, tmp_path / "b", trace), config_text="x")
    monkeypatch.setattr(records.SearchRecord, "append", interrupting_append)
    with pytest.raises(KeyboardInterrupt):
        tune(cfg, progress=False)
    assert len(record_file.read_evaluations(tmp_path / "b" / "m" / "cmaes")) == 6
    calls["n"] = -1000
    resumed = tune(cfg, progress=False)
    a = pd.read_csv(reference.record_dir("cmaes") / EVALUATIONS_FILE)
    b = pd.read_csv(resumed.record_dir("cmaes") / EVALUATIONS_FILE)
    assert calls["n"] == -1000 + len(a) - 6  # only the missing evaluations were computed
    assert resumed.best.fitness == reference.best.fitness
    assert {"gentle.fidelity", "hard.fidelity", "hard.workspace_violation",
            "gentle.f_y.NPC"} <= set(b.columns)
    cols = [c for c in a.columns if c not in ("wall_time_s", "worker")]
    pd.testing.assert_frame_equal(a[cols], b[cols])
    # the recorded aggregate is the documented combination of the recorded per-trace columns
    ok = b[b["error"].isna()]
    np.testing.assert_allclose(ok["fidelity"], (ok["gentle.fidelity"] + 2 * ok["hard.fidelity"])
                               / 3, rtol=1e-12)
    np.testing.assert_allclose(ok["workspace_violation"], ok["gentle.workspace_violation"]
                               + ok["hard.workspace_violation"], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(ok["peak_stroke_fraction"], np.maximum(
        ok["gentle.peak_stroke_fraction"], ok["hard.peak_stroke_fraction"]))


@pytest.mark.slow
def test_a_run_over_two_traces_is_reported_per_trace(fmus, files, tmp_path):
    config = tmp_path / "two.toml"
    config.write_text(
        f'[run]\nname = "m"\noutput_dir = "{tmp_path}"\nseed = 3\n'
        f'[trace]\npaths = ["{files["gentle"]}", "{files["hard"]}"]\n'
        f'[validation]\npaths = ["{files["calm"]}"]\n'
        '[search]\nfree = ["ta_scale_y", "lpf_wn_y"]\nbounds = { lpf_wn_y = [0.5, 20.0] }\n'
        '[fitness]\nmetrics = ["NPC", "NAAD"]\ndofs = ["f_y", "f_z"]\n'
        '[optimizer]\nnames = ["cmaes"]\nmax_evaluations = 16\n[execution]\nkind = "serial"\n')
    cfg = TuneConfig.from_toml(config)
    result = tune(cfg, progress=False)
    run = Run.open(tmp_path / "m")
    summary = run.summary.model_dump()
    best = run.best_record("cmaes")
    assert [t["label"] for t in summary["traces"]] == ["gentle", "hard"]
    assert [t["label"] for t in summary["validation"]] == ["calm"]
    assert set(best["per_trace"]) == {"gentle", "hard"}
    assert best["indicators"].keys() == {"f_y.NPC", "f_y.NAAD", "f_z.NPC", "f_z.NAAD"}
    tuned = summary["per_trace"]["tuning"]["tuned"]
    assert tuned["fitness"] == result.best.fitness == best["fitness"]
    for label in ("gentle", "hard"):
        assert tuned["per_trace"][label]["fidelity"] == best["per_trace"][label]["fidelity"]
        assert tuned["per_trace"][label]["workspace"] == best["per_trace"][label]["workspace"]
    # the re-runs on their own: defaults and tuned set, tuning and validation traces
    setup, space = prepare(cfg)
    defaults = {p.name: p.default for p in space.parameters}
    for role, specs in (("tuning", cfg.traces), ("validation", cfg.validation)):
        for which, params in (("defaults", defaults), ("tuned", result.best.parameters)):
            got = summary["per_trace"][role][which]
            for spec in specs:
                with Evaluator(EvaluationSetup(
                        setup.washout_fmu, setup.platform_fmu, spec.path,
                        fitness=setup.fitness, fixed_parameters=setup.fixed_parameters,
                        washout_solver_step_s=setup.washout_solver_step_s,
                        platform_solver_step_s=setup.platform_solver_step_s)) as ev:
                    ref = ev.evaluate(params)
                mine = got["per_trace"][spec.label]
                assert mine["fidelity"] == ref.fidelity
                assert mine["workspace"]["limit_time_s"] == ref.workspace_use.limit_time_s
                assert mine["indicators"]["f_y.NPC"] == ref.indicators.loc["f_y", "NPC"]
    assert summary["per_trace"]["tuning"]["defaults"]["workspace"]["workspace_feasible"] == 0.0
    assert summary["notes"] == []
    # the report: one row per trace, tuning and validation side by side, and the combination
    from mcatune.report.build import make_report, render_html
    from mcatune.report.format import fmt
    from mcatune.runs.results import collect

    # build_report's HTML (collect, make_report, render_html), without its PDF (seconds of
    # WeasyPrint; test_report checks the PDF of a report)
    html_path = tmp_path / "report.html"
    html_path.write_text(render_html(make_report(collect(run))), encoding="utf-8")
    rows = _table_rows(html_path.read_text(), "per-trace")
    by_label = {r[1]: r for r in rows}
    assert [r[1] for r in rows] == ["gentle", "hard", "mean", "calm"]
    assert [r[0] for r in rows] == ["tuning", "", "", "validation"]
    for role, label in (("tuning", "gentle"), ("tuning", "hard"), ("validation", "calm")):
        f = {w: summary["per_trace"][role][w]["per_trace"][label] for w in ("defaults", "tuned")}
        assert by_label[label][4] == f"{fmt(f['defaults']['fidelity'])} \u2192 " \
                                     f"{fmt(f['tuned']['fidelity'])}"
        limits = [f[w]["workspace"]["limit_time_s"] for w in ("defaults", "tuned")]
        assert by_label[label][5] == f"{fmt(limits[0], 3)} \u2192 {fmt(limits[1], 3)}"
    agg = summary["per_trace"]["tuning"]
    assert by_label["mean"][4] == (f"{fmt(agg['defaults']['fidelity'])} \u2192 "
                                   f"{fmt(agg['tuned']['fidelity'])}")
    # the verdict's end-stop line covers every trace; the hard trace's defaults are named
    verdict = html_path.read_text().split('class="check-limits"')[1].split("</tr>")[0]
    hit = [label for role in ("tuning", "validation")
           for label, f in summary["per_trace"][role]["tuned"]["per_trace"].items()
           if f["workspace"]["limit_time_s"] > 0]
    if hit:
        assert "lvl red" in verdict and all(f"{label} (" in verdict for label in hit)
    else:
        assert "lvl green" in verdict and "tuned set at a limit 0 s on all 3 traces" in verdict
    assert "defaults hard" in verdict
    figures = html_path.read_text().count("Trace hard (tuning): vehicle")
    assert figures == 1 and "Trace calm (validation): actuator lengths" in html_path.read_text()


def _table_rows(page: str, table_class: str) -> list[list[str]]:
    """The text of each cell of each data row of the table with class ``table_class``."""
    import html.parser

    class Rows(html.parser.HTMLParser):
        def __init__(self):
            super().__init__()
            self.rows, self.depth, self.cell, self.row = [], 0, None, None

        def handle_starttag(self, tag, attrs):
            if tag == "table":
                if self.depth or table_class in (dict(attrs).get("class") or "").split():
                    self.depth += 1
            elif self.depth and tag == "tr":
                self.row = []
            elif self.depth and tag == "td" and self.row is not None:
                self.cell = ""

        def handle_endtag(self, tag):
            if tag == "table" and self.depth:
                self.depth -= 1
            elif self.depth and tag == "td" and self.cell is not None:
                self.row.append(" ".join(self.cell.split()))
                self.cell = None
            elif self.depth and tag == "tr" and self.row:
                self.rows.append(self.row)
                self.row = None

        def handle_data(self, data):
            if self.cell is not None:
                self.cell += data

    parser = Rows()
    parser.feed(page)
    return parser.rows


@pytest.mark.slow
def test_a_multi_objective_run_on_aggregate_and_per_trace_columns(files, tmp_path):
    trace = {"paths": [str(files["gentle"]), str(files["hard"])]}
    cfg = TuneConfig.from_tables(_config(
        files, tmp_path, trace,
        optimizer={"names": ["nsga2"], "max_evaluations": 24,
                   "objectives": ["fidelity", "hard.peak_stroke_fraction"],
                   "options": {"nsga2": {"population_size": 8}}}), config_text="z")
    run = tune(cfg, progress=False)
    front = pd.read_csv(run.record_dir("nsga2") / FRONT_FILE)
    ev = record_file.read_evaluations(run.record_dir("nsga2"))
    assert list(front.columns[2:5]) == ["fidelity", "hard.peak_stroke_fraction",
                                        "constraint_violation"]
    chosen = front[front["chosen"] == 1].iloc[0]
    row = ev[ev["eval"] == chosen["eval"]].iloc[0]
    assert chosen["hard.peak_stroke_fraction"] == row["hard.peak_stroke_fraction"]
    best = run.best_record("nsga2")
    assert best["eval"] == int(chosen["eval"]) and set(best["per_trace"]) == {"gentle", "hard"}
    with pytest.raises(ConfigError, match=r"unknown column\(s\) 'other.fidelity'.*<trace>"):
        TuneConfig.from_tables(_config(files, tmp_path, trace, optimizer={
            "names": ["nsga2"], "objectives": ["fidelity", "other.fidelity"]}))


@pytest.mark.slow
def test_a_trace_that_starts_mid_manoeuvre_warns_once_per_run_and_is_noted(files, tmp_path):
    t = np.arange(301) * 0.01
    m = _motion(t, 1.0, 0.4)
    m[:, 1] += 1.5  # braking... forward 1.5 m/s^2 already at t = 0
    path = save_trace(trace_from_arrays(t, m, "late"), tmp_path / "late.csv")
    trace = {"files": [{"path": str(path)}, {"path": str(path), "label": "late_faded",
                                              "fade_in_s": 1.0}]}
    cfg = TuneConfig.from_tables(_config(files, tmp_path / "runs", trace), config_text="w")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tune(cfg, progress=False)
    mid = [w for w in caught if issubclass(w.category, MidManoeuvreWarning)]
    assert len(mid) == 1 and "trace 'late' starts mid-manoeuvre" in str(mid[0].message)
    late, faded = Run.open(tmp_path / "runs" / "m").summary.traces
    assert any("starts mid-manoeuvre" in n for n in late["notes"])
    assert not any("starts mid-manoeuvre" in n for n in faded["notes"])
    assert any(n.startswith("faded in over the first 1 s") for n in faded["notes"])


def test_the_bundled_multi_trace_config(fmus):
    """configs/aircraft_multi.toml: two tuning traces (one JSBSim CSV read as it is), one
    validation trace, windows and fade-ins as documented; the defaults reach an end stop on
    the doublet only (docs/multitrace.md)."""
    from mcatune.runs.tune import validation_setup

    root = Path(__file__).resolve().parents[1]
    cfg = TuneConfig.from_toml(root / "configs" / "aircraft_multi.toml")
    assert cfg.labels == ("c172_turn", "c172_doublet")
    assert [v.label for v in cfg.validation] == ["c172_climb_turn"]
    assert [(t.start_s, t.end_s, t.fade_in_s) for t in (*cfg.traces, *cfg.validation)] == [
        (None, 45.0, 2.0), (12.0, None, 2.0), (45.0, None, 2.0)]
    with warnings.catch_warnings():
        warnings.simplefilter("error", MidManoeuvreWarning)  # every window is faded in
        setup, space = prepare(cfg)
    defaults = {p.name: p.default for p in space.parameters}
    with Evaluator(setup) as ev:
        res = ev.evaluate_traces(defaults)
        assert ev.traces["c172_doublet"].dt_s == pytest.approx(0.05, rel=1e-4)
        assert ev.traces["c172_turn"].duration_s == pytest.approx(45.0)
    assert res.results["c172_turn"].workspace_use.limit_time_s == 0.0
    assert res.results["c172_doublet"].workspace_use.limit_time_s > 0.3
    assert res.fitness > WORKSPACE_CONSTRAINT_OFFSET
    with Evaluator(validation_setup(cfg, setup)) as ev:
        assert ev({}).workspace_use.feasible
