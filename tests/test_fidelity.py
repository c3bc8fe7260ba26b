"""Multi-fidelity screening (mcatune.tuning.fidelity): the decimated trace, the selection
policies, the screening objective's invariants, the cheap fidelity against the full one
through the real FMUs, and a screened tuning whose recorded best is a full evaluation."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from manoeuvres import smooth_manoeuvre

from mcatune.builder import ensure_fmu
from mcatune.errors import ConfigError
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.evaluation.trace_specs import TraceSpec
from mcatune.signals.traces import save_trace
from mcatune.tuning.executors import SerialExecutor, VectorSpec
from mcatune.tuning.fidelity import (
    CHEAP_AGREEMENT_RELATIVE,
    CheapSetup,
    ScreeningObjective,
    ScreeningSpec,
    decimated_trace,
    screening_objective,
    select_full,
)
from mcatune.tuning.objective import batch_objective
from mcatune.tuning.optimizers import Budget, make_optimizer, minimize
from mcatune.tuning.records import SearchRecord
from mcatune.tuning.space import search_space_from_fmu

_manoeuvre = smooth_manoeuvre


@pytest.fixture(scope="module")
def setup(tmp_path_factory) -> EvaluationSetup:
    path = tmp_path_factory.mktemp("trace") / "manoeuvre.csv"
    save_trace(_manoeuvre(), path)
    return EvaluationSetup(ensure_fmu("MCATune.ClassicalWashout"),
                           ensure_fmu("MCAPlatforms.Rig3DOF"), path)


# --------------------------------------------------------------------------- pure parts


def test_the_decimated_trace_keeps_every_nth_sample_unfiltered():
    trace = _manoeuvre(duration_s=1.0)  # 101 samples
    assert decimated_trace(trace, 1) is trace
    for k in (2, 3):
        d = decimated_trace(trace, k)
        np.testing.assert_allclose(d.time_s, trace.time_s[::k], rtol=0, atol=1e-12)  # snapped
        np.testing.assert_array_equal(d.motion, trace.motion[::k])
        assert d.dt_s == pytest.approx(k * trace.dt_s, rel=1e-12)
        assert any("screening" in n for n in d.notes)
    with pytest.raises(ConfigError, match="decimation 60 leaves 2 sample"):
        decimated_trace(trace, 60)


@pytest.mark.parametrize("table, message", [
    ({"decimation": 0}, "decimation must be an integer >= 1"),
    ({"decimation": 2.0}, "decimation must be an integer"),
    ({"washout_solver_step_s": -0.01}, "washout_solver_step_s must be a positive"),
    ({"platform_solver_step_s": 0}, "platform_solver_step_s must be a positive"),
    ({"policy": "best"}, "policy must be one of improving, top_k"),
    ({"margin": -1e-3}, "margin must be a number >= 0"),
    ({"top_k": 0}, "top_k must be an integer >= 1"),
    ({"decimaton": 2}, "unknown key.*decimaton"),
])
def test_bad_screening_tables_are_one_line_config_errors(table, message):
    with pytest.raises(ConfigError, match=message) as info:
        ScreeningSpec.from_table(table)
    assert "\n" not in str(info.value) and "[screening]" in str(info.value)


def test_the_selection_policies():
    improving = ScreeningSpec(margin=1e-3)
    f = np.array([0.9, 1.0005, 1.002, np.nan, np.inf, 1.0])
    # before any full value: every candidate whose cheap evaluation worked, and the failed
    np.testing.assert_array_equal(select_full(f, math.inf, improving), np.arange(6))
    # then: at most 1.001 (best 1.0 plus the margin), and the failed ones
    np.testing.assert_array_equal(select_full(f, 1.0, improving), [0, 1, 3, 4, 5])
    top2 = ScreeningSpec(policy="top_k", top_k=2)
    np.testing.assert_array_equal(select_full(np.array([3.0, 1.0, 2.0, np.nan]), 0.5, top2),
                                  [1, 2, 3])


def _sphere(X: np.ndarray) -> np.ndarray:
    return 1.0 + np.sum((np.atleast_2d(X) - 0.3) ** 2, axis=1)


def _rough(X: np.ndarray) -> np.ndarray:
    """The sphere with a relative error of up to 1 % (a cheap fidelity's)."""
    X = np.atleast_2d(X)
    return _sphere(X) * (1.0 + 0.01 * np.sin(40.0 * X[:, 0]))


class _Counted:
    def __init__(self, fn):
        self.fn, self.rows = fn, []

    def __call__(self, X):
        self.rows.extend(np.atleast_2d(X).tolist())
        return self.fn(X)


@pytest.mark.parametrize("method", ["ga", "cmaes"])
def test_with_improving_screening_the_optimizers_best_is_a_full_value(method):
    full, cheap = _Counted(_sphere), _Counted(_rough)
    obj = ScreeningObjective(full, cheap, ScreeningSpec())
    opt = make_optimizer(method, np.zeros(4), np.ones(4), seed=3)
    res = minimize(obj, opt, Budget(max_evaluations=400))
    assert len(cheap.rows) == obj.n_cheap == res.n_evaluations == 400
    assert len(full.rows) == obj.n_full < obj.n_cheap  # screening screened
    # the optimizer's best is the screening's best full value, and recomputing it agrees
    assert res.f == obj.best_f == pytest.approx(float(_sphere(res.x)[0]), abs=0.0)
    np.testing.assert_array_equal(res.x, obj.best_x)
    assert res.f < 1.01  # it still optimises


def test_top_k_evaluates_k_per_batch_and_failed_cheap_values_fall_back_to_full():
    def cheap(X):
        f = _rough(X)
        f[np.atleast_2d(X)[:, 1] > 0.8] = np.inf  # the cheap evaluation "blows up" there
        return f

    obj = ScreeningObjective(_sphere, cheap, ScreeningSpec(policy="top_k", top_k=2))
    rng = np.random.default_rng(0)
    X = rng.random((20, 3))
    told = obj(X)
    failed = X[:, 1] > 0.8
    assert failed.sum() >= 2 and obj.n_fallback == failed.sum()
    assert obj.n_full == 2 + failed.sum()
    np.testing.assert_array_equal(told[failed], _sphere(X[failed]))
    best2 = np.argsort(np.where(failed, np.inf, _rough(X)))[:2]
    np.testing.assert_array_equal(told[best2], _sphere(X[best2]))
    rest = np.setdiff1d(np.arange(20), np.union1d(best2, np.flatnonzero(failed)))
    np.testing.assert_array_equal(told[rest], _rough(X[rest]))


# --------------------------------------------------------------------------- real FMUs


def test_the_cheap_fidelity_agrees_with_the_full_one_within_its_tolerance(setup):
    cheap_setup = CheapSetup(setup)
    sets = [{}, {"ta_scale_x": 0.4, "ta_scale_y": 0.3, "lpf_wn_x": 20.0},
            {"tc_tilt_scale_y": 0.5, "lpf_gain_y": 0.6, "rl_rate_limit_y": 0.1}]
    with Evaluator(setup) as full, cheap_setup.load() as cheap:
        assert cheap.trace.n_samples == (full.trace.n_samples - 1) // 4 + 1
        assert cheap.trace.dt_s == pytest.approx(0.04, rel=1e-9)
        assert cheap.setup.platform_solver_step_s == 0.02
        for params in sets:
            f, c = full.evaluate(params), cheap.evaluate(params)
            assert c.parameters["solver_step_s"] == 0.01  # the washout's
            assert f.workspace_use.feasible == c.workspace_use.feasible
            assert abs(c.fidelity - f.fidelity) <= CHEAP_AGREEMENT_RELATIVE * f.fidelity
            assert c.fidelity != f.fidelity  # a different evaluation, not the same one


def test_the_cheap_fidelity_needs_a_single_trace(setup, tmp_path):
    other = tmp_path / "other.csv"
    save_trace(_manoeuvre(duration_s=4.0), other)
    multi = EvaluationSetup(setup.washout_fmu, setup.platform_fmu, setup.trace_path,
                            traces=(TraceSpec(setup.trace_path), TraceSpec(other)))
    with pytest.raises(ConfigError, match=r"\[screening\] works on one trace; this run has 2"):
        CheapSetup(multi)


def test_a_screened_tuning_records_only_full_evaluations_and_its_best_is_one(setup,
                                                                            tmp_path: Path):
    free = ["ta_scale_x", "ta_scale_y", "lpf_wn_x", "tc_tilt_scale_y"]
    space = search_space_from_fmu(setup.washout_fmu, free=free)
    spec = VectorSpec(setup, space)
    with SerialExecutor(in_process=True) as ex, \
            SearchRecord.open(tmp_path / "run", "# test\n", space, optimizer="ga",
                              seed=1) as rec:
        obj = screening_objective(batch_objective(rec, ex, spec), ex, spec, ScreeningSpec())
        res = minimize(obj, make_optimizer("ga", space.lower, space.upper, seed=1),
                       Budget(max_evaluations=60))
        rec.finish(res)
        recorded = [e.fitness for e in rec.evaluations]
        vectors = {e.x for e in rec.evaluations}
    # the full evaluations asked for, each recorded once (a repeated vector comes from
    # the record), and none of the cheap ones
    assert obj.n_cheap == 60 and len(vectors) == len(recorded) <= obj.n_full < 60
    best = min(recorded)
    assert res.f == obj.best_f == best
    with Evaluator(setup) as full:  # a fresh full-fidelity evaluation of the best set
        again = full.evaluate(space.to_params(obj.best_x)).fitness
    assert again == best


# ------------------------------------------------------------------ through the run config


def _screened_config(trace: Path, out: Path, extra: str = "") -> Path:
    cfg = out / "screened.toml"
    cfg.write_text(f"""
[run]
name = "screened"
output_dir = "{out.as_posix()}/runs"
seed = 4
[trace]
path = "{trace.as_posix()}"
[platform]
fmu = "MCAPlatforms.Rig3DOF"
[search]
free = ["ta_scale_x", "ta_scale_y", "lpf_wn_x", "tc_tilt_scale_y"]
[optimizer]
names = ["ga"]
max_evaluations = 40
[execution]
kind = "serial"
[screening]
decimation = 2
{extra}""", encoding="utf-8")
    return cfg


@pytest.mark.slow
def test_a_screening_table_in_a_run_config_tunes_and_its_best_is_the_full_value(setup,
                                                                               tmp_path):
    from mcatune.cli import main
    from mcatune.runs.run import Run

    cfg = _screened_config(Path(setup.trace_path), tmp_path)
    assert main(["tune", str(cfg), "--no-report", "--no-progress"]) == 0
    run = Run.open(tmp_path / "runs" / "screened")
    summary = run.summary
    counts = summary.optimizers["ga"]["screening"]
    assert counts["cheap"] == 40 and 0 < counts["full"] < 40
    assert "[screening]" in run.config_text  # part of the run's identity
    with Evaluator(setup) as ev:  # the full fidelity, independently of the run
        full = ev.evaluate(summary.best_parameters).fitness
    assert summary.best_fitness == full
    # run again: a finished run is never overwritten
    before = run.summary_path.read_bytes()
    assert main(["tune", str(cfg), "--no-report", "--no-progress"]) == 2
    assert run.summary_path.read_bytes() == before


def test_a_bad_screening_key_in_a_run_config_is_one_line_exit_2(setup, tmp_path, capsys):
    from mcatune.cli import main

    cfg = _screened_config(Path(setup.trace_path), tmp_path, "decimatoin = 3\n")
    assert main(["tune", str(cfg), "--no-report"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "[screening] decimatoin: unknown key" in err[0]
    assert not (tmp_path / "runs").exists()


@pytest.mark.slow
def test_an_interrupted_screened_run_resumes_to_the_same_records(setup, tmp_path,
                                                                 monkeypatch):
    """The cheap values are not recorded: a resumed run recomputes them (deterministic) and
    takes the full ones from the records, so it ends as the uninterrupted run does."""
    from mcatune.runs.run import Run, tune
    from mcatune.runs.tune_config import TuneConfig
    from mcatune.tuning.record_file import read_evaluations

    def config(folder: Path) -> TuneConfig:
        folder.mkdir()
        return TuneConfig.from_toml(_screened_config(Path(setup.trace_path), folder))

    reference = tune(config(tmp_path / "a"), progress=False)
    calls = {"n": 0}
    original = SearchRecord.append

    def interrupting_append(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 8:
            raise KeyboardInterrupt
        return original(self, *args, **kwargs)

    cfg = config(tmp_path / "b")
    monkeypatch.setattr(SearchRecord, "append", interrupting_append)
    with pytest.raises(KeyboardInterrupt):
        tune(cfg, progress=False)
    assert len(read_evaluations(Run.open(cfg.run_dir).record_dir("ga"))) == 7
    calls["n"] = -1000
    resumed = tune(cfg, progress=False)
    a = read_evaluations(reference.record_dir("ga"))
    b = read_evaluations(resumed.record_dir("ga"))
    assert calls["n"] == -1000 + len(a) - 7  # only the missing full evaluations
    assert resumed.best.fitness == reference.best.fitness
    cols = ["fitness", "best_fitness", *[c for c in a.columns if c.startswith("param:")]]
    assert len(cols) == 6 and a[cols].equals(b[cols])
