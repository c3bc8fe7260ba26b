"""Continuing a finished run (``mcatune continue``) and warm-starting a new one from another
run's best sets (``mcatune tune --warm-start``), through the command line on real FMUs."""

from __future__ import annotations

import csv
import io
import json
import shutil
from pathlib import Path

import pytest
from manoeuvres import short_surge

from mcatune.cli import main
from mcatune.runs.layout import EVALUATIONS_FILE, REPORT_HTML, summary_before_continue
from mcatune.runs.run import Run
from mcatune.tuning.records import SearchRecord

# Every test here reads a run its module's fixtures tune first.
pytestmark = pytest.mark.slow

N, K = 12, 8
OPTIMIZERS = ("cmaes", "ga")
TIMING = {"wall_time_s", "worker"}
"""The record columns that differ between two sessions computing the same thing."""


def _config(tmp: Path, trace: Path, *, name: str, n: int = N,
            free: str = '["ta_scale_y", "lpf_wn_y"]') -> Path:
    path = tmp / f"{name}.toml"
    path.write_text(f"""
[run]
name = "{name}"
output_dir = "{tmp / 'runs'}"
seed = 4

[trace]
path = "{trace}"

[search]
free = {free}

[fitness]
metrics = ["NPC"]
dofs = ["f_y"]

[optimizer]
names = {json.dumps(list(OPTIMIZERS))}
max_evaluations = {n}

[optimizer.options.ga]
population_size = 6

[execution]
kind = "serial"
""")
    return path


@pytest.fixture(scope="module")
def tmp(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("continue")
    short_surge(tmp / "short.csv")
    return tmp


@pytest.fixture(scope="module")
def finished(tmp) -> Path:
    """A finished run of N evaluations per optimizer (not to be changed: tests copy it)."""
    assert main(["tune", str(_config(tmp, tmp / "short.csv", name="base")), "--no-report",
                 "--no-progress"]) == 0
    return tmp / "runs" / "base"


@pytest.fixture(scope="module")
def longer(tmp) -> Path:
    """The same run started with a budget of N + K."""
    assert main(["tune", str(_config(tmp, tmp / "short.csv", name="long", n=N + K)),
                 "--no-report", "--no-progress"]) == 0
    return tmp / "runs" / "long"


def _rows(run: Path, optimizer: str) -> list[dict[str, str]]:
    text = (Run.open(run).record_dir(optimizer) / EVALUATIONS_FILE).read_text()
    return [{k: v for k, v in row.items() if k not in TIMING}
            for row in csv.DictReader(io.StringIO(text))]


def _copy(run: Path, where: Path) -> Path:
    out = where / "runs" / run.name
    shutil.copytree(run, out)
    return out


@pytest.mark.slow
def test_continue_appends_k_evaluations_and_equals_the_longer_run(finished, longer, tmp_path,
                                                                  capsys):
    run = _copy(finished, tmp_path)
    records = {o: Run.open(run).record_dir(o) / EVALUATIONS_FILE for o in OPTIMIZERS}
    before = {o: path.read_bytes() for o, path in records.items()}
    old_best = Run.open(run).summary.best_fitness
    capsys.readouterr()
    assert main(["continue", str(run), "--evaluations", str(K), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert f"continued by {K} evaluations per optimizer (cmaes {N} -> {N + K}" in out
    assert "verdict: " in out
    summary = Run.open(run).summary
    for o in OPTIMIZERS:
        after = records[o].read_bytes()
        assert after.startswith(before[o])  # the old rows byte for byte, appended to
        assert summary.optimizers[o]["n_evaluations"] == N + K
        # the same search as one started with the larger budget (replayed, then on)
        assert _rows(run, o) == _rows(longer, o)
    assert len(_rows(run, "cmaes")) == N + K
    assert summary.best_fitness <= old_best
    assert summary.best_fitness == Run.open(longer).summary.best_fitness
    assert summary.continued["evaluations"] == [K]
    assert summary.continued["before"][0]["best_fitness"] == old_best
    assert summary.verdict.level in ("green", "amber", "red")
    opened = Run.open(run)
    assert opened.config.max_evaluations == N + K and opened.budgets == {
        o: N + K for o in OPTIMIZERS}
    assert opened.continuations[-1]["status"] == "finished"
    assert summary_before_continue(run, 1).exists()


@pytest.mark.slow
def test_an_interrupted_continuation_resumes_without_repeating_evaluations(
        finished, longer, tmp_path, monkeypatch, capsys):
    run = _copy(finished, tmp_path)
    real = SearchRecord.append
    appended: list[tuple[float, ...]] = []

    def interrupted(self, x, *args, **kwargs):
        if len(appended) == 3:
            raise KeyboardInterrupt
        appended.append(tuple(float(v) for v in x))
        return real(self, x, *args, **kwargs)

    monkeypatch.setattr(SearchRecord, "append", interrupted)
    assert main(["continue", str(run), "--evaluations", str(K), "--no-progress"]) == 130
    assert "run the same command again" in capsys.readouterr().err
    assert not Run.open(run).finished  # not finished while it is being continued
    # another K does not continue it (the pending one is named)
    assert main(["continue", str(run), "--evaluations", str(K + 1), "--no-progress"]) == 2
    assert f"--evaluations {K}" in capsys.readouterr().err
    monkeypatch.setattr(SearchRecord, "append", real)
    resumed: list[tuple[float, ...]] = []

    def counted(self, x, *args, **kwargs):
        resumed.append(tuple(float(v) for v in x))
        return real(self, x, *args, **kwargs)

    monkeypatch.setattr(SearchRecord, "append", counted)
    assert main(["continue", str(run), "--evaluations", str(K), "--no-progress"]) == 0
    assert not set(resumed) & set(appended)  # nothing evaluated twice
    assert len(appended) + len(resumed) == sum(len(_rows(longer, o)) - len(_rows(finished, o))
                                               for o in OPTIMIZERS)
    for o in OPTIMIZERS:
        assert _rows(run, o) == _rows(longer, o)


@pytest.mark.slow
def test_a_pending_continuation_is_not_resumed_as_a_plain_run(finished, tmp_path):
    from mcatune.errors import RunError
    from mcatune.runs.continuation import begin

    run = Run.open(_copy(finished, tmp_path))
    setup, _, _ = Run.check(run.config)
    begin(run, K, setup)  # as if interrupted right after it began
    with pytest.raises(RunError, match=f"being continued by {K} evaluations"):
        Run.start(Run.open(run.directory).config)


def test_continuing_an_unfinished_run_is_refused(finished, tmp_path, capsys):
    cfg = Run.open(finished).config
    Run.create(cfg.replace(name="unfinished", output_dir=tmp_path))
    capsys.readouterr()
    assert main(["continue", str(tmp_path / "unfinished"), "--evaluations", "5"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not finished" in err[0] and "mcatune tune" in err[0]
    assert Run.open(tmp_path / "unfinished").continuations == []
    assert main(["continue", str(finished), "--evaluations", "0"]) == 2


@pytest.mark.slow
def test_warm_start_seeds_the_first_generation_and_is_reproducible(finished, tmp, capsys):
    config = _config(tmp, tmp / "short.csv", name="warm", n=8)
    best = Run.open(finished).summary.best_parameters
    runs = []
    for name in ("w1", "w2"):
        capsys.readouterr()
        assert main(["tune", str(config), "--name", name, "--warm-start", str(finished),
                     "--no-report", "--no-progress"]) == 0
        assert "warm start: 10 set(s) of run base" in capsys.readouterr().out
        runs.append(tmp / "runs" / name)
    for o in OPTIMIZERS:
        first = [r for r in _rows(runs[0], o) if r["batch"] == "1"]
        assert any(float(r["param:ta_scale_y"]) == best["ta_scale_y"]
                   and float(r["param:lpf_wn_y"]) == best["lpf_wn_y"] for r in first), o
        assert _rows(runs[0], o) == _rows(runs[1], o)
    summary = Run.open(runs[0]).summary
    assert summary.warm_start["source"] == str(finished.resolve())
    assert summary.warm_start["parameters"] == ["ta_scale_y", "lpf_wn_y"]
    opened = Run.open(runs[0])
    assert opened.warm_start["source_name"] == "base" and len(opened.warm_start["sets"]) == 10
    assert main(["verdict", str(runs[0])]) in (0, 1, 2)
    assert "warm start: 10 set(s) of run base" in capsys.readouterr().out


def test_bad_warm_starts_are_one_line_and_leave_no_folder(finished, tmp, tmp_path, capsys):
    out = tmp / "runs"
    names = set(p.name for p in out.iterdir())
    failing = Run.open(finished).config
    Run.create(failing.replace(name="failing", output_dir=tmp_path))
    space = Run.check(failing)[1]
    with SearchRecord.create(Run.open(tmp_path / "failing").record_dir("cmaes"), "x", space,
                             optimizer="cmaes", seed=1) as rec:
        rec.append([0.5, 10.0], float("inf"), error="the FMU failed")
    cases = {
        "missing": (str(tmp_path / "nothing"), "run directory not found"),
        "infeasible": (str(tmp_path / "failing"), "has no feasible set"),
        "no overlap": (str(finished), "none of this run's free parameters"),
    }
    for case, (source, message) in cases.items():
        free = '["tc_tilt_limit_y"]' if case == "no overlap" else '["ta_scale_y", "lpf_wn_y"]'
        config = _config(tmp, tmp / "short.csv", name="bad", free=free)
        capsys.readouterr()
        assert main(["tune", str(config), "--warm-start", source, "--no-report",
                     "--no-progress"]) == 2, case
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (case, err)
        assert set(p.name for p in out.iterdir()) == names, case


@pytest.mark.slow
def test_a_continued_run_that_had_a_report_gets_it_rebuilt(finished, tmp_path, monkeypatch):
    """The run writes no report (the report is a layer above it): mt.continue_run rebuilds
    it when the run had one, from the data the new verdict was computed from."""
    import mcatune.report.build as build
    from mcatune.api.runs import continue_run

    run = Run.open(_copy(finished, tmp_path / "with"))
    run.report_dir.mkdir()
    (run.report_dir / REPORT_HTML).write_text("<html>before</html>")
    written = []

    def fake_report(data, out, chosen_by=None, progress=None):  # HTML, PDF: test_report.py
        written.append((data.finished, data.run_dir, Path(out)))
        return Path(out) / REPORT_HTML, Path(out) / "report.pdf"

    monkeypatch.setattr(build, "write_report", fake_report)
    continued = continue_run(run.directory, 2, progress=False)
    assert continued.continuations[-1]["report"] is True
    assert written == [(True, run.directory, run.report_dir)]
    without = Run.open(_copy(finished, tmp_path / "without"))
    assert continue_run(without.directory, 2, progress=False).continuations[-1]["report"] \
        is False
    assert len(written) == 1  # no report before, none after


@pytest.mark.slow
def test_a_continuation_reads_each_record_file_once(finished, tmp_path):
    """Issue 26, goal 6: the resume reads the rows, the verdict after it takes the text the
    record's writer left (the file unchanged since), not the file again; the rows it
    shows are those a fresh read of the file gives."""
    import pandas as pd

    from mcatune.tuning import record_file

    run_dir = _copy(finished, tmp_path)
    folders = {o: str((run_dir / o).resolve()) for o in OPTIMIZERS}
    before = {o: record_file.DISK_READS.get(f, 0) for o, f in folders.items()}
    run = Run.open(run_dir).continue_by(K, progress=False)
    reads = {o: record_file.DISK_READS.get(f, 0) - before[o] for o, f in folders.items()}
    assert reads == {o: 1 for o in OPTIMIZERS}
    collected = {o.name: o.evaluations for o in run.collect().optimizers}
    assert {o: record_file.DISK_READS.get(f, 0) - before[o]
            for o, f in folders.items()} == reads  # collect() kept the verdict's data
    for o in OPTIMIZERS:
        fresh, problems = record_file.read_records(run_dir / o)
        assert problems == [] and len(fresh) == len(_rows(run_dir, o))
        pd.testing.assert_frame_equal(collected[o], fresh)
    assert len(collected["cmaes"]) == N + K
    assert record_file.DISK_READS[folders["cmaes"]] - before["cmaes"] == 2  # and that one


@pytest.mark.slow
def test_a_record_file_changed_after_its_writer_finished_is_read_again(finished, tmp_path):
    """The writer's text stands in for the file only while the file is as it left it."""
    from mcatune.tuning import record_file

    run_dir = _copy(finished, tmp_path)
    Run.open(run_dir).continue_by(K, progress=False)
    path = run_dir / "ga" / EVALUATIONS_FILE
    folder = str((run_dir / "ga").resolve())
    text = path.read_text()
    path.write_text(text + "not,a,row\n")  # changed behind the writer's back
    before = record_file.DISK_READS.get(folder, 0)
    rows, problems = record_file.read_records(run_dir / "ga")
    assert record_file.DISK_READS[folder] == before + 1
    assert len(rows) == len(_rows(run_dir, "ga")) - 1 and any("damaged" in p for p in problems)
