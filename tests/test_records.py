"""Run records: rows appended as they happen, never overwritten, resume without re-evaluating."""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest
from analytic_spec import AnalyticSpec

from mcatune.errors import RunError
from mcatune.evaluation.workspace import RECORD_KEYS, WorkspaceLimits, WorkspaceSpec, measure
from mcatune.fmu.parameters import Parameter
from mcatune.fmu.processes import TaskResult
from mcatune.tuning import pareto
from mcatune.tuning.durable import write_json
from mcatune.tuning.executors import SerialExecutor
from mcatune.tuning.objective import batch_objective, columns_of, fitness_of, indicators_of
from mcatune.tuning.optimizers import Budget, make_optimizer, minimize
from mcatune.tuning.optimizers.testfunctions import shifted_quadratic
from mcatune.tuning.record_file import (
    FIGURE_COLUMNS,
    RecordWarning,
    read_evaluations,
    read_records,
)
from mcatune.tuning.records import SearchRecord
from mcatune.tuning.space import SearchSpace

SPACE = SearchSpace(
    (Parameter("tilt", 0.0, 0.35, 0.17, "rad"), Parameter("lpf_wn", 0.0, 62.8, 3.0, "rad/s")),
    {"scale": 0.5},
)
CONFIG = '[tune]\noptimizer = "ga"\nseed = 3\n'
CALLS = {"n": 0}


class Interrupted(Exception):
    pass


@dataclass(frozen=True)
class CountingSpec:
    """Shifted quadratic with indicator columns; raises after ``fail_after`` real calls."""

    fail_after: int | None = None

    def load(self):
        def evaluate(x):
            if self.fail_after is not None and CALLS["n"] >= self.fail_after:
                raise Interrupted(f"interrupted after {CALLS['n']} evaluations")
            CALLS["n"] += 1
            u = SPACE.to_unit(x)
            f = shifted_quadratic(u, [0.2, 0.9])
            return {"fitness": f, "indicators": {"y": {"NPC": f, "NAAD": 2 * f}}}

        return evaluate


def _run(directory, spec, *, resume=False, n=300, optimizer="ga", seed=3, **options):
    CALLS["n"] = 0
    if resume:
        record = SearchRecord.resume(directory, SPACE, CONFIG)
    else:
        record = SearchRecord.create(directory, CONFIG, SPACE, optimizer=optimizer, seed=seed)
    with record:
        opt = make_optimizer(optimizer, SPACE.lower, SPACE.upper, seed=record.seed, **options)
        # in this process: the tests count the real calls through CALLS
        executor = SerialExecutor(in_process=True)
        res = minimize(batch_objective(record, executor, spec), opt, Budget(max_evaluations=n))
        record.finish(res)
    return res, CALLS["n"]


def _rows(directory):
    with open(directory / "evaluations.csv", newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("optimizer", ["ga", "cmaes", "montecarlo"])
def test_interrupted_run_resumes_without_repeating_evaluations(tmp_path, optimizer):
    ref, n_ref = _run(tmp_path / "ref", CountingSpec(), optimizer=optimizer)
    with pytest.raises(Interrupted):
        _run(tmp_path / "cut", CountingSpec(fail_after=37), optimizer=optimizer)
    state = json.loads((tmp_path / "cut" / "state.json").read_text())
    assert state["status"] == "running" and state["n_recorded"] == 37
    assert len(_rows(tmp_path / "cut")) == 37  # every finished evaluation is on disk

    res, n_new = _run(tmp_path / "cut", CountingSpec(), resume=True, optimizer=optimizer)
    assert n_new == n_ref - 37  # the 37 recorded ones were not computed again
    assert res.f == ref.f and np.array_equal(res.x, ref.x)
    assert res.n_evaluations == ref.n_evaluations == 300
    assert res.history == ref.history
    a, b = _rows(tmp_path / "ref"), _rows(tmp_path / "cut")
    keys = ["eval", "batch", "fitness", "best_fitness", "param:tilt", "param:lpf_wn", "y.NPC"]
    assert [[r[k] for k in keys] for r in a] == [[r[k] for k in keys] for r in b]
    state = json.loads((tmp_path / "cut" / "state.json").read_text())
    assert state["status"] == "finished" and state["sessions"] == 2


def test_rows_columns_and_best(tmp_path):
    res, n_real = _run(tmp_path / "r", CountingSpec(), n=120)
    df = read_evaluations(tmp_path / "r")
    assert list(df.columns[:9]) == [
        "eval",
        "optimizer",
        "batch",
        "wall_time_s",
        "worker",
        "error",
        "failure",
        "fitness",
        "best_fitness",
    ]
    assert list(df.columns[9:]) == ["param:tilt", "param:lpf_wn", "y.NPC", "y.NAAD"]
    assert len(df) == n_real and df["eval"].tolist() == list(range(n_real))
    assert (df["optimizer"] == "ga").all() and df["batch"].iloc[0] == 1
    np.testing.assert_array_equal(df["best_fitness"], np.minimum.accumulate(df["fitness"]))
    np.testing.assert_array_equal(df["y.NAAD"], 2 * df["fitness"])
    # the file holds the optimizer's exact vectors and fitness (repr round trip)
    best_row = df.loc[df["fitness"].idxmin()]
    assert best_row["fitness"] == res.f
    assert [best_row["param:tilt"], best_row["param:lpf_wn"]] == res.x.tolist()
    best = json.loads((tmp_path / "r" / "best.json").read_text())
    assert best["fitness"] == res.f
    assert best["params"] == {"tilt": res.x[0], "lpf_wn": res.x[1], "scale": 0.5}
    assert best["indicators"] == {"y.NPC": res.f, "y.NAAD": 2 * res.f}


def test_repeated_vectors_are_evaluated_once(tmp_path):
    res, n_real = _run(tmp_path / "r", CountingSpec(), n=400, mutation_probability=0.0)
    rows = _rows(tmp_path / "r")
    vectors = [(r["param:tilt"], r["param:lpf_wn"]) for r in rows]
    assert len(set(vectors)) == len(vectors) == n_real
    assert n_real < res.n_evaluations == 400  # GA clones without mutation were not re-run


def test_a_finished_run_is_never_overwritten_or_appended(tmp_path):
    _run(tmp_path / "r", CountingSpec(), n=40)
    before = (tmp_path / "r" / "evaluations.csv").read_bytes()
    with pytest.raises(RunError, match=r"run r finished on .*choose another name"):
        SearchRecord.create(tmp_path / "r", CONFIG, SPACE, optimizer="ga", seed=3)
    with pytest.raises(RunError, match="finished"):
        SearchRecord.resume(tmp_path / "r", SPACE, CONFIG)
    with pytest.raises(RunError, match="finished"):
        SearchRecord.open(tmp_path / "r", CONFIG, SPACE, optimizer="ga", seed=3)
    assert (tmp_path / "r" / "evaluations.csv").read_bytes() == before


def test_create_refuses_an_unfinished_run_and_open_resumes_it(tmp_path):
    with pytest.raises(Interrupted):
        _run(tmp_path / "r", CountingSpec(fail_after=5))
    with pytest.raises(RunError, match="did not finish .*5 evaluations recorded.*resume"):
        SearchRecord.create(tmp_path / "r", CONFIG, SPACE, optimizer="ga", seed=3)
    with pytest.raises(RunError, match="config of run r changed"):
        SearchRecord.resume(tmp_path / "r", SPACE, CONFIG + "# edited\n")
    with pytest.raises(RunError, match="same ones"):
        SearchRecord.open(tmp_path / "r", CONFIG, SPACE, optimizer="ga", seed=4)
    other = SearchSpace(SPACE.parameters[::-1], SPACE.fixed)
    with pytest.raises(RunError, match="free parameters"):
        SearchRecord.resume(tmp_path / "r", other, CONFIG)
    with SearchRecord.open(tmp_path / "r", CONFIG, SPACE, optimizer="ga", seed=3) as rec:
        assert len(rec.evaluations) == 5
        assert rec.cached(rec.evaluations[3].x) == rec.evaluations[3].fitness
        with pytest.raises(RunError, match="in use by another process"):
            SearchRecord.resume(tmp_path / "r", SPACE, CONFIG)


def _last_row_cut(path, how: str) -> str:
    """Cut the file inside its last row as a kill mid-write would (a prefix of it)."""
    text = path.read_text()
    start = text.rstrip("\n").rfind("\n") + 1
    row = text[start:]
    keep = {"mid-row": 5, "inside-last-field": len(row) - 3,
            "at-a-field-end": row.rfind(","), "no-line-end": len(row) - 1}[how]
    path.write_text(text[:start + keep])
    return row


@pytest.mark.parametrize("how", ["mid-row", "inside-last-field", "at-a-field-end",
                                 "no-line-end"])
def test_a_torn_last_row_is_found_however_it_was_cut_and_dropped_on_resume(tmp_path, how):
    """A kill mid-write leaves a prefix of the last row; the row checksum finds it whether
    the cut is mid-row, inside the last field (the field count is still right), exactly
    at a field's end, or only the line end is missing (that row is whole and kept)."""
    with pytest.raises(Interrupted):
        _run(tmp_path / "r", CountingSpec(fail_after=10))
    path = tmp_path / "r" / "evaluations.csv"
    whole = _last_row_cut(path, how)
    keep = -1 if how == "no-line-end" else 0
    df, notes = read_records(tmp_path / "r")
    if keep == -1:  # only the newline is gone: the row's checksum still matches
        assert len(df) == 10 and notes == []
    else:
        assert len(df) == 9 and len(notes) == 1 and "row 11" in notes[0]
    expected = (r"row 11 is damaged .*: dropped; its vector is evaluated again" if keep != -1
                else r"last row \(line 11\) had no line end .* kept")
    with pytest.warns(RecordWarning, match=expected):
        with SearchRecord.resume(tmp_path / "r", SPACE, CONFIG) as rec:
            assert len(rec.evaluations) == (10 if keep == -1 else 9)
            rec.append([0.123, 4.56], 2.5)
    rows = _rows(tmp_path / "r")
    assert len(rows) == (11 if keep == -1 else 10)
    assert rows[-1]["param:tilt"] == "0.123"  # appended on a line of its own
    assert read_records(tmp_path / "r")[1] == []
    if keep == -1:
        assert path.read_text().count(whole.rstrip("\n")) == 1


def test_a_damaged_row_before_the_last_is_dropped_on_resume_and_left_out_by_readers(tmp_path):
    with pytest.raises(Interrupted):
        _run(tmp_path / "r", CountingSpec(fail_after=10))
    path = tmp_path / "r" / "evaluations.csv"
    lines = path.read_text().splitlines(keepends=True)
    lines[4] = lines[4].replace(",ga,", ",gb,", 1)  # an altered row: checksum mismatch
    path.write_text("".join(lines))
    df, notes = read_records(tmp_path / "r")
    assert len(df) == 9 and 3 not in df["eval"].tolist()
    crc = (tmp_path / "r" / "evaluations.crc32").read_text().split()[4]
    assert notes == [f"{tmp_path.name}/r: row 5 of evaluations.csv is damaged (checksum "
                     f"{crc!r} does not match the row) and left out"]


def test_a_damaged_row_before_the_last_is_dropped_and_the_rows_after_it_kept(tmp_path):
    """An altered row, a header altered inside an indicator name: resume keeps the other
    rows as they were, drops that row (its vector evaluated again) and says so."""
    with pytest.raises(Interrupted):
        _run(tmp_path / "r", CountingSpec(fail_after=10))
    path = tmp_path / "r" / "evaluations.csv"
    lines = path.read_text().splitlines(keepends=True)
    original = list(lines)
    lines[0] = lines[0].replace("y.NPC", "y.NPX")
    lines[4] = lines[4].replace(",ga,", ",gb,", 1)
    path.write_text("".join(lines))
    with pytest.warns(RecordWarning) as caught:
        with SearchRecord.resume(tmp_path / "r", SPACE, CONFIG) as rec:
            assert [e.index for e in rec.evaluations] == [0, 1, 2, 4, 5, 6, 7, 8, 9]
            assert rec.append([0.123, 4.56], 2.5).index == 10  # the number 3 not reused
    said = [str(w.message) for w in caught]
    assert len(said) == 2 and "line 1 (the header) does not match its checksum" in said[0]
    assert f"{path}: row 5 is damaged (checksum" in said[1]
    after = path.read_text().splitlines(keepends=True)
    assert after[1:10] == original[1:4] + original[5:]


def test_a_sound_record_reads_as_pandas_reads_the_file_and_a_damaged_one_less_its_row(
        tmp_path):
    """read_records hands a sound file to pandas as it is; with a damaged row it reads the
    other rows the same, value for value."""
    with pytest.raises(Interrupted):
        _run(tmp_path / "r", CountingSpec(fail_after=12))
    path = tmp_path / "r" / "evaluations.csv"
    df, notes = read_records(tmp_path / "r")
    assert notes == [] and len(df) == 12
    pd.testing.assert_frame_equal(df, pd.read_csv(path))
    lines = path.read_text().splitlines(keepends=True)
    lines[3] = lines[3].replace(",ga,", ",gb,", 1)
    path.write_text("".join(lines))
    damaged, notes = read_records(tmp_path / "r")
    assert len(notes) == 1 and "row 4" in notes[0]
    pd.testing.assert_frame_equal(damaged.reset_index(drop=True),
                                  df.drop(index=2).reset_index(drop=True))


def test_a_record_of_the_format_before_the_failure_column_is_a_one_line_error(tmp_path):
    """One record format: a header without ``failure`` (before 0.1.0) is not rewritten, it
    is a RunError naming the columns."""
    with pytest.raises(Interrupted):
        _run(tmp_path / "r", CountingSpec(fail_after=3))
    path = tmp_path / "r" / "evaluations.csv"
    rows = list(csv.reader(path.read_text().splitlines()))
    path.write_text("".join(",".join(r[:6] + r[7:]) + "\n" for r in rows))
    with pytest.raises(RunError, match=r"columns \[.*'error', 'fitness'.*\] do not match"):
        SearchRecord.resume(tmp_path / "r", SPACE, CONFIG)
    with pytest.raises(RunError, match="do not match"):
        read_records(tmp_path / "r")


def test_a_crash_between_a_rewrites_two_replacements_loses_nothing(tmp_path):
    """A new column rewrites the CSV, then its checksum file; a crash between the two
    leaves the new CSV beside the old header's checksums: the rows are then checked by
    field count, all resume, and get their checksums."""
    d = tmp_path / "r"
    with SearchRecord.create(d, CONFIG, SPACE, optimizer="x", seed=0) as rec:
        rec.append([0.1, 1.0], 1.5, indicators={"y.NPC": 1.5})
        rec.append([0.2, 2.0], 1.4, indicators={"y.NPC": 1.4})
        old_crc = (d / "evaluations.crc32").read_text()
        rec.append([0.3, 3.0], 1.3, indicators={"y.NPC": 1.3, "y.AAS": 0.5})  # a rewrite
    (d / "evaluations.crc32").write_text(old_crc)  # as if killed before its replacement
    df, notes = read_records(d)
    assert notes == [] and df["y.AAS"].isna().tolist() == [True, True, False]
    with SearchRecord.resume(d, SPACE, CONFIG) as rec:
        assert [e.fitness for e in rec.evaluations] == [1.5, 1.4, 1.3]
    assert (d / "evaluations.crc32").read_text() != old_crc
    assert read_records(d)[1] == []


def test_empty_and_header_only_records_are_reported(tmp_path):
    d = tmp_path / "r"
    d.mkdir()
    (d / "evaluations.csv").write_text("")
    assert read_records(d)[1] == ["tmp_path_name/r: evaluations.csv is empty (not even its "
                                  "header)".replace("tmp_path_name", tmp_path.name)]
    with SearchRecord.create(tmp_path / "h", CONFIG, SPACE, optimizer="x", seed=0):
        pass
    df, notes = read_records(tmp_path / "h")
    assert df.empty and notes == [f"{tmp_path.name}/h: evaluations.csv holds no evaluation "
                                  "(header only)"]


def test_new_indicator_column_rewrites_the_header_and_failures_are_recorded(tmp_path):
    with SearchRecord.create(tmp_path / "r", CONFIG, SPACE, optimizer="x", seed=0) as rec:
        rec.append([0.1, 1.0], 1.5, indicators={"y.NPC": 1.5})
        rec.append([0.2, 2.0], math.inf, error="FmuError: singular\nJacobian")
        rec.append([0.3, 3.0], 1.2, indicators={"y.NPC": 1.2, "x.NPC": 1.1})
    df = read_evaluations(tmp_path / "r")
    assert list(df.columns[-3:]) == ["param:lpf_wn", "y.NPC", "x.NPC"]
    assert math.isnan(df["x.NPC"][0]) and df["x.NPC"][2] == 1.1
    assert df["fitness"][1] == math.inf and df["error"][1] == "FmuError: singular Jacobian"
    assert df["best_fitness"].tolist() == [1.5, 1.5, 1.2]


def test_failed_tasks_count_as_infinite_fitness(tmp_path):
    spec = AnalyticSpec("sphere", fail_above=50.0)
    space = SearchSpace((Parameter("a", -10, 10, 0), Parameter("b", -10, 10, 0)))
    with SearchRecord.create(tmp_path / "r", CONFIG, space, optimizer="montecarlo", seed=1) as rec:
        opt = make_optimizer("montecarlo", space.lower, space.upper, seed=1)
        res = minimize(batch_objective(rec, SerialExecutor(), spec), opt,
                       Budget(max_evaluations=60))
        rec.finish(res)
    df = read_evaluations(tmp_path / "r")
    failed = df["error"].notna()
    assert failed.any() and (~failed).any()
    assert (df.loc[failed, "fitness"] == math.inf).all()
    assert (df["param:a"] ** 2 + df["param:b"] ** 2 > 50)[failed].all()
    assert res.f < 50


def test_fitness_and_indicators_from_the_evaluation_result_shapes():
    table = pd.DataFrame({"NPC": [1.1, 1.2], "AAS": [1.3, 1.4]}, index=["f_y", "w_z"])

    class Result:
        fitness = 1.25
        indicators = table

    r = TaskResult(Result(), 0.1, "h:1")
    assert fitness_of(r) == 1.25
    assert indicators_of(r) == {"f_y.NPC": 1.1, "f_y.AAS": 1.3, "w_z.NPC": 1.2, "w_z.AAS": 1.4}
    assert fitness_of(TaskResult(2.0, 0.1, "h:1")) == 2.0
    assert fitness_of(TaskResult(float("nan"), 0.1, "h:1")) == math.inf
    assert fitness_of(TaskResult(None, 0.1, "h:1", error="FmuError: x")) == math.inf


@dataclass(frozen=True)
class WorkspaceSpecLike:
    """CountingSpec's quadratic as fidelity, plus real workspace figures (``measure`` on a
    stroke that grows with ``tilt``): infeasible above tilt = 0.9 * 0.35."""

    def load(self):
        t = np.linspace(0.0, 1.0, 101)
        limits = WorkspaceLimits(actuator_range_m=(-1.0, 1.0))

        def evaluate(x):
            fidelity = 1.0 + shifted_quadratic(SPACE.to_unit(x), [0.2, 0.9])
            length = (x[0] / 0.35) * np.sin(np.pi * t)[:, None]
            use = measure(t, limits, WorkspaceSpec(), length_m=length)
            return {"fitness": WorkspaceSpec().fitness(fidelity, use), "fidelity": fidelity,
                    "workspace_use": use, "indicators": {"y": {"NPC": fidelity}}}

        return evaluate


def test_fidelity_and_workspace_figures_are_recorded_and_in_best_json(tmp_path):
    res, _ = _run(tmp_path / "w", WorkspaceSpecLike(), n=60, optimizer="montecarlo")
    df = read_evaluations(tmp_path / "w")
    assert list(df.columns[11:]) == [*FIGURE_COLUMNS, "y.NPC"]
    assert FIGURE_COLUMNS[:1] == ("fidelity",) and set(RECORD_KEYS) < set(FIGURE_COLUMNS)
    np.testing.assert_allclose(df["peak_stroke_fraction"], df["param:tilt"] / 0.35, rtol=1e-12)
    feasible = df["peak_stroke_fraction"] <= 0.9
    assert feasible.any() and (~feasible).any()
    assert (df["workspace_feasible"] == feasible.astype(float)).all()
    assert (df.loc[feasible, "fitness"] == df.loc[feasible, "fidelity"]).all()
    assert (df.loc[~feasible, "fitness"] > 1e6).all()
    np.testing.assert_allclose(df["workspace_violation"][~feasible],
                               df["peak_stroke_fraction"][~feasible] - 0.9, rtol=1e-9)
    best = json.loads((tmp_path / "w" / "best.json").read_text())
    row = df.loc[df["fitness"].idxmin()]
    assert best["fitness"] == res.f == row["fitness"] and best["fidelity"] == row["fidelity"]
    assert best["workspace"]["peak_stroke_fraction"] == row["peak_stroke_fraction"] <= 0.9
    assert best["workspace"]["limit_time_s"] == 0.0
    assert best["workspace"]["peak_pose_fraction"] is None  # unknown: null, not NaN
    assert best["indicators"] == {"y.NPC": row["y.NPC"]}


def test_old_records_without_the_figure_columns_load_and_resume(tmp_path):
    """A run recorded before fidelity and the workspace figures existed resumes; the new
    columns are added and the old rows read as unknown."""
    with pytest.raises(Interrupted):
        _run(tmp_path / "old", CountingSpec(fail_after=20), optimizer="montecarlo")
    header = _rows(tmp_path / "old")[0].keys()
    assert "fidelity" not in header
    _run(tmp_path / "old", WorkspaceSpecLike(), resume=True, n=40, optimizer="montecarlo")
    df = read_evaluations(tmp_path / "old")
    assert len(df) == 40 and set(FIGURE_COLUMNS) <= set(df.columns)
    assert df["fidelity"][:20].isna().all() and df["fidelity"][20:].notna().all()
    with SearchRecord.open(tmp_path / "old2", CONFIG, SPACE, optimizer="x", seed=0) as rec:
        rec.append([0.1, 1.0], 1.5, indicators={"y.NPC": 1.5})
        assert math.isnan(rec.evaluations[0].fidelity) and rec.evaluations[0].workspace == {}


def test_columns_of_an_evaluation_result_put_fidelity_and_workspace_first():
    t = np.linspace(0, 1, 11)
    use = measure(t, WorkspaceLimits(actuator_range_m=(0.0, 1.0)), WorkspaceSpec(),
                  length_m=np.full((11, 2), 0.5))
    table = pd.DataFrame({"NPC": [1.1]}, index=["f_y"])

    class Result:
        fitness = 1.25
        fidelity = 1.2
        workspace_use = use
        indicators = table

    cols = columns_of(TaskResult(Result(), 0.1, "h:1"))
    assert list(cols) == [*FIGURE_COLUMNS, "f_y.NPC"]
    assert cols["fidelity"] == 1.2 and cols["peak_stroke_fraction"] == 0.0
    assert cols["workspace_feasible"] == 1.0 and cols["f_y.NPC"] == 1.1


# --- multi-objective records ------------------------------------------------------------

OBJECTIVES = ("fidelity", "peak_stroke_fraction")


@dataclass(frozen=True)
class TradeOffSpec:
    """Fidelity 1 + |u - (0.95, 0.5)|^2 (u the unit vector) against the stroke fraction
    u_tilt, from ``measure`` on a stroke that grows with tilt: the fidelity optimum lies
    beyond the 0.9 limit, so the feasible front runs from u_tilt = 0 to 0.9, where
    ``best_feasible`` must end. Sets with lpf_wn above ``fail_above`` (unit) fail."""

    fail_after: int | None = None
    fail_above: float = 2.0

    def load(self):
        from mcatune.errors import FmuError

        t = np.linspace(0.0, 1.0, 101)
        limits = WorkspaceLimits(actuator_range_m=(-1.0, 1.0))

        def evaluate(x):
            if self.fail_after is not None and CALLS["n"] >= self.fail_after:
                raise Interrupted(f"interrupted after {CALLS['n']} evaluations")
            CALLS["n"] += 1
            u = SPACE.to_unit(x)
            if u[1] > self.fail_above:
                raise FmuError("solver diverged")
            fidelity = shifted_quadratic(u, [0.95, 0.5])
            use = measure(t, limits, WorkspaceSpec(), length_m=u[0] * np.sin(np.pi * t)[:, None])
            return {"fitness": WorkspaceSpec().fitness(fidelity, use), "fidelity": fidelity,
                    "workspace_use": use, "indicators": {"y": {"NPC": fidelity}}}

        return evaluate


def _run_mo(directory, spec, *, resume=False, n=160, rule="best_feasible",
            violation="workspace_violation", objectives=OBJECTIVES):
    CALLS["n"] = 0
    if resume:
        record = SearchRecord.resume(directory, SPACE, CONFIG)
    else:
        record = SearchRecord.create(directory, CONFIG, SPACE, optimizer="nsga2", seed=3)
    with record:
        opt = make_optimizer("nsga2", SPACE.lower, SPACE.upper, seed=record.seed,
                             n_objectives=len(objectives), population_size=16)
        objective = batch_objective(record, SerialExecutor(in_process=True), spec,
                                     objectives=objectives, violation=violation)
        res = minimize(objective, opt, Budget(max_evaluations=n))
        selection = record.finish(res, objectives=objectives, rule=rule, violation=violation)
    return res, selection, CALLS["n"]


def _dominated_by_definition(F):
    """Row j is dominated when some row is <= in every column and < in one (brute force)."""
    le = (F[:, None, :] <= F[None, :, :]).all(axis=-1)
    lt = (F[:, None, :] < F[None, :, :]).any(axis=-1)
    return (le & lt).any(axis=0)


def test_multi_objective_finish_writes_the_front_and_the_best_feasible_row(tmp_path):
    res, selection, n_real = _run_mo(tmp_path / "m", TradeOffSpec(fail_above=0.95))
    df = read_evaluations(tmp_path / "m")
    assert len(df) == n_real and df["error"].notna().any()  # some sets failed
    ok = df["error"].isna()
    feasible = df[ok & (df["workspace_violation"] == 0.0)]
    assert (feasible["peak_stroke_fraction"] <= 0.9).all() and len(feasible) < ok.sum()
    # the front, independently: non-dominated among the feasible rows
    F = feasible[list(OBJECTIVES)].to_numpy()
    expected = set(feasible["eval"][~_dominated_by_definition(F)])
    front = pd.read_csv(tmp_path / "m" / "front.csv")
    assert set(front["eval"]) == expected == set(selection["front"])
    assert selection["front_size"] == len(front) >= 3
    np.testing.assert_array_equal(front["fidelity"], np.sort(front["fidelity"]))
    by_eval = df.set_index("eval")
    for col in (*OBJECTIVES, "workspace_violation", "fitness", "param:tilt", "param:lpf_wn"):
        np.testing.assert_array_equal(front[col], by_eval.loc[front["eval"], col])
    # best_feasible: the lowest fidelity among the feasible rows, and it is marked
    chosen = int(feasible.loc[feasible["fidelity"].idxmin(), "eval"])
    assert selection["eval"] == chosen and selection["feasible"]
    assert front.loc[front["chosen"] == 1, "eval"].tolist() == [chosen]
    # analytic: the feasible front ends at the 0.9 limit, where fidelity is 1 + 0.05^2
    row = by_eval.loc[chosen]
    assert 0.8 < row["peak_stroke_fraction"] <= 0.9
    assert row["fidelity"] < 1.0 + 0.15**2 + 0.1**2
    best = json.loads((tmp_path / "m" / "best.json").read_text())
    assert best["eval"] == chosen and best["fitness"] == row["fitness"] == row["fidelity"]
    assert best["params"] == {"tilt": row["param:tilt"], "lpf_wn": row["param:lpf_wn"],
                              "scale": 0.5}
    assert best["selection"]["rule"] == "best_feasible" and best["selection"]["feasible"]
    state = json.loads((tmp_path / "m" / "state.json").read_text())
    assert state["selection"]["eval"] == chosen and state["status"] == "finished"
    # the knee rule on the same rows, as pareto computes it from the file
    knee_sel = pareto.select_records(df, "knee", list(OBJECTIVES))
    assert knee_sel.index in expected


def test_multi_objective_resume_repeats_nothing_and_tells_the_same_vectors(tmp_path):
    ref, ref_sel, n_ref = _run_mo(tmp_path / "ref", TradeOffSpec())
    with pytest.raises(Interrupted):
        _run_mo(tmp_path / "cut", TradeOffSpec(fail_after=41))
    assert not (tmp_path / "cut" / "front.csv").exists()
    res, sel, n_new = _run_mo(tmp_path / "cut", TradeOffSpec(), resume=True)
    assert n_new == n_ref - 41
    # the optimizer was told bit-identical objective vectors, cached ones included
    np.testing.assert_array_equal(res.evaluations_x, ref.evaluations_x)
    np.testing.assert_array_equal(res.evaluations_F, ref.evaluations_F)
    np.testing.assert_array_equal(res.evaluations_violation, ref.evaluations_violation)
    assert sel == ref_sel
    assert (tmp_path / "cut" / "front.csv").read_bytes() == \
        (tmp_path / "ref" / "front.csv").read_bytes()
    a, b = (json.loads((tmp_path / d / "best.json").read_text()) for d in ("ref", "cut"))
    assert {k: v for k, v in a.items() if k != "updated"} == \
        {k: v for k, v in b.items() if k != "updated"}


def test_multi_objective_selection_names_rows_by_eval_after_a_row_was_dropped(tmp_path):
    """A row dropped on resume leaves its ``eval`` number missing: the selection in
    state.json, best.json and front.csv name the chosen row by its ``eval`` all the same."""
    with pytest.raises(Interrupted):
        _run_mo(tmp_path / "m", TradeOffSpec(fail_after=41))
    path = tmp_path / "m" / "evaluations.csv"
    lines = path.read_text().splitlines(keepends=True)
    lines[2] = lines[2].replace(",nsga2,", ",nsgaX,", 1)  # eval 1 damaged
    path.write_text("".join(lines))
    with pytest.warns(RecordWarning, match="row 3 is damaged"):
        res, selection, _ = _run_mo(tmp_path / "m", TradeOffSpec(), resume=True)
    df = read_evaluations(tmp_path / "m")
    assert 1 not in df["eval"].tolist() and df["eval"].max() == len(df)
    front = pd.read_csv(tmp_path / "m" / "front.csv")
    chosen = front.loc[front["chosen"] == 1, "eval"].tolist()
    assert chosen == [selection["eval"]]
    assert set(front["eval"]) == set(selection["front"])
    best = json.loads((tmp_path / "m" / "best.json").read_text())
    row = df.set_index("eval").loc[selection["eval"]]
    assert best["eval"] == selection["eval"] and best["fitness"] == row["fitness"]
    state = json.loads((tmp_path / "m" / "state.json").read_text())
    assert state["selection"]["eval"] == selection["eval"]


def test_cached_and_repeated_vectors_get_their_objective_vectors_back(tmp_path):
    CALLS["n"] = 0
    with SearchRecord.create(tmp_path / "c", CONFIG, SPACE, optimizer="nsga2", seed=0) as rec:
        objective = batch_objective(rec, SerialExecutor(in_process=True),
                                    TradeOffSpec(fail_above=0.5), objectives=OBJECTIVES,
                                    violation="workspace_violation")
        X1 = np.array([[0.1, 10.0], [0.34, 20.0], [0.2, 50.0]])  # the last one fails
        first = objective(X1)
        assert CALLS["n"] == 3
        F1, v1 = np.asarray(first.F), np.asarray(first.violation)
        u = SPACE.to_unit(X1[0])
        assert F1[0].tolist() == [shifted_quadratic(u, [0.95, 0.5]), X1[0, 0] / 0.35]
        assert v1[0] == 0.0 and v1[1] > 0.0  # 0.34 / 0.35 of the stroke is beyond 0.9
        assert np.isnan(F1[2]).all() and np.isnan(v1[2])
        X2 = np.array([X1[1], [0.05, 5.0], [0.05, 5.0], X1[0], X1[2]])
        second = objective(X2)
        assert CALLS["n"] == 4  # only the new vector, once
        F2, v2 = np.asarray(second.F), np.asarray(second.violation)
        np.testing.assert_array_equal(F2[[0, 3]], F1[[1, 0]])
        np.testing.assert_array_equal(v2[[0, 3]], v1[[1, 0]])
        np.testing.assert_array_equal(F2[1], F2[2])
        assert np.isnan(F2[4]).all() and np.isnan(v2[4])
        assert len(rec.evaluations) == 4
        assert rec.cached_evaluation(X1[1]).indicators["peak_stroke_fraction"] == F1[1, 1]
        fit = batch_objective(rec, SerialExecutor(in_process=True), TradeOffSpec(),
                            objectives=("fitness", "limit_time_s"))(X1[:2])
        assert fit.violation is None and np.asarray(fit.F)[1, 0] > 1e6  # the constraint offset
        assert CALLS["n"] == 4


def test_bad_or_unknown_objective_columns(tmp_path):
    from mcatune.errors import ConfigError

    with SearchRecord.create(tmp_path / "u", CONFIG, SPACE, optimizer="nsga2", seed=0) as rec:
        with pytest.raises(ConfigError, match=r"unknown column\(s\) 'fidelty' \(choose from "):
            batch_objective(rec, SerialExecutor(in_process=True), TradeOffSpec(),
                          objectives=("fidelty", "peak_stroke_fraction"))
        with pytest.raises(ConfigError, match="'workspace_feasible'"):
            batch_objective(rec, SerialExecutor(in_process=True), TradeOffSpec(),
                          objectives=("fidelity", "workspace_feasible"))
        objective = batch_objective(rec, SerialExecutor(in_process=True), TradeOffSpec(),
                                  objectives=("fidelity", "peak_pose_fraction"))
        with pytest.raises(RunError, match=r"'peak_pose_fraction' is unknown \(NaN\) for all 2 "
                                           "successful evaluations of batch 1"):
            objective(np.array([[0.1, 1.0], [0.2, 2.0]]))


def test_write_json_is_valid_json_with_non_finite_numbers_as_null(tmp_path):
    data = {"a": math.nan, "b": [math.inf, -math.inf, 1.5], "c": np.float64("nan"),
            "d": np.array([1.0, np.nan]), "e": (np.int64(3), True, None), "f": tmp_path}
    path = tmp_path / "x.json"
    path.write_text("old")
    write_json(path, data)
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text, parse_constant=lambda c: pytest.fail(f"invalid token {c}"))
    assert back == {"a": None, "b": [None, None, 1.5], "c": None, "d": [1.0, None],
                    "e": [3, True, None], "f": str(tmp_path)}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json"]  # no temporary left


def test_state_and_best_reach_the_disk_in_the_background_and_a_failed_write_is_raised(
        tmp_path):
    """The per-batch state and best.json are written by the record's background thread:
    after ``sync`` (and after close) the files on disk are the newest; a write that fails
    there (a folder where the file goes) is raised on the record's own thread."""
    d = tmp_path / "r"
    with SearchRecord.create(d, CONFIG, SPACE, optimizer="ga", seed=3) as rec:
        for k in range(4):
            rec.begin_batch()
            rec.append(np.array([0.1 * k, 1.0]), 2.0 - 0.25 * k, indicators={"y.NPC": 1.0})
            rec.count_evaluations(1)
            rec.sync()
            state = json.loads((d / "state.json").read_text())
            assert state["n_evaluations"] == state["n_recorded"] == k + 1
            assert json.loads((d / "best.json").read_text())["fitness"] == 2.0 - 0.25 * k
        blocker = d / "state.json"  # a folder where the state goes: the rename fails
        blocker.unlink()
        blocker.mkdir()
        rec.count_evaluations(1)  # handed over; fails in the background
        with pytest.raises(OSError, match="state.json"):
            rec.sync()
        blocker.rmdir()
        rec.count_evaluations(1)
    state = json.loads((d / "state.json").read_text())
    assert state["n_evaluations"] == 6 and state["n_recorded"] == 4
    rows = _rows(d)
    # floats written with repr, numpy scalars as plain floats: read back bit for bit
    assert [r["param:tilt"] for r in rows] == [repr(0.1 * k) for k in range(4)]
    assert [float(r["fitness"]) for r in rows] == [2.0 - 0.25 * k for k in range(4)]


def test_rows_of_unusual_floats_read_back_the_same(tmp_path):
    d = tmp_path / "u"
    values = [math.nan, math.inf, -0.0, 1e-310, np.float64(0.1) + np.float64(0.2)]
    with SearchRecord.create(d, CONFIG, SPACE, optimizer="ga", seed=3) as rec:
        for v in values:
            rec.append([0.2, float(v) if math.isfinite(v) else 1.0], 1.5,
                       indicators={"y.NPC": v, "y.AAS": np.float32(0.5)})
    rows = _rows(d)
    assert [r["y.NPC"] for r in rows] == [repr(float(v)) for v in values]
    assert {r["y.AAS"] for r in rows} == {"0.5"}
    with SearchRecord.resume(d, SPACE, CONFIG) as again:
        got = [e.indicators["y.NPC"] for e in again.evaluations]
    np.testing.assert_equal(got, [float(v) for v in values])
    assert math.copysign(1.0, got[2]) == -1.0


@pytest.mark.slow
def test_a_record_left_open_still_reaches_the_disk_when_the_process_exits(tmp_path):
    """The background writes are drained at interpreter exit (a script that never closes
    its record still leaves its state and best on disk)."""
    import subprocess
    import sys

    code = ("import sys\nfrom pathlib import Path\n"
            "from mcatune.fmu.parameters import Parameter\n"
            "from mcatune.tuning.space import SearchSpace\n"
            "from mcatune.tuning.records import SearchRecord\n"
            "space = SearchSpace((Parameter('a', 0, 1, 0.5),))\n"
            "rec = SearchRecord.create(Path(sys.argv[1]), '', space, optimizer='x', seed=1)\n"
            "for k in range(3):\n"
            "    rec.begin_batch()\n"
            "    rec.append([0.1 * k], 1.5 - 0.1 * k)\n"
            "    rec.count_evaluations(1)\n")
    subprocess.run([sys.executable, "-c", code, str(tmp_path / "r")], check=True)
    state = json.loads((tmp_path / "r" / "state.json").read_text())
    assert state["n_evaluations"] == state["n_recorded"] == 3
    assert json.loads((tmp_path / "r" / "best.json").read_text())["fitness"] == 1.5 - 0.2


def _finished_record(directory, n: int = 12) -> None:
    """A finished record of ``n`` evaluations, some with quoted errors (commas)."""
    spec = AnalyticSpec("sphere", fail_above=50.0)
    space = SearchSpace((Parameter("a", -10, 10, 0), Parameter("b", -10, 10, 0)))
    with SearchRecord.create(directory, CONFIG, space, optimizer="montecarlo", seed=1) as rec:
        opt = make_optimizer("montecarlo", space.lower, space.upper, seed=1)
        with SerialExecutor(in_process=True) as ex:
            rec.finish(minimize(batch_objective(rec, ex, spec), opt, Budget(max_evaluations=n)))


def test_the_writers_text_stands_in_for_one_read_of_an_unchanged_file(tmp_path):
    """What a finished record's writer hands on is the file's text as read_text gives it
    (the csv writer's "\\r\\n" line ends included): the same frame as a read from disk; it is
    used once, and a file changed since is read from disk."""
    from mcatune.tuning import record_file

    d = tmp_path / "r"
    _finished_record(d)
    key = str(d.resolve())
    assert record_file._WRITTEN[key][1] == (d / "evaluations.csv").read_text()
    assert record_file._WRITTEN[key][2] == (d / "evaluations.crc32").read_text()
    before = record_file.DISK_READS.get(key, 0)
    handed, problems = read_records(d)
    assert record_file.DISK_READS.get(key, 0) == before and problems == []
    fresh, _ = read_records(d)  # used once: now from the file
    assert record_file.DISK_READS[key] == before + 1
    pd.testing.assert_frame_equal(handed, fresh)
    _finished_record(tmp_path / "s")
    path = tmp_path / "s" / "evaluations.csv"
    time.sleep(0.05)  # past the file system's timestamp tick (a few ms): see remember_written
    path.write_text(path.read_text().replace("montecarlo", "montecarlX", 1))  # same size
    _, problems = read_records(tmp_path / "s")
    assert record_file.DISK_READS[str((tmp_path / "s").resolve())] == 1
    assert any("damaged" in p for p in problems)  # the altered row, seen from the file


def test_only_the_last_records_texts_are_kept(tmp_path):
    from mcatune.tuning import record_file

    for k in range(record_file.WRITTEN_KEPT + 3):
        _finished_record(tmp_path / f"r{k}", n=3)
    kept = [k for k in range(record_file.WRITTEN_KEPT + 3)
            if str((tmp_path / f"r{k}").resolve()) in record_file._WRITTEN]
    assert kept == list(range(3, record_file.WRITTEN_KEPT + 3))
