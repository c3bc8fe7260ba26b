"""The run folder (mcatune.runs.run.Run): nothing written before the config is valid, names
stay inside the output folder, the resolved config read back, records and best, the report
inside the run, damaged records reported."""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

import pytest
from manoeuvres import short_surge

from mcatune.cli import main
from mcatune.errors import McatuneError, RunError
from mcatune.fmu.parameters import Parameter
from mcatune.runs.layout import CONFIG_FILE, EVALUATIONS_FILE, REPORT_HTML
from mcatune.runs.results import collect
from mcatune.runs.run import RESOLVED_HEADER, Run, resolved_toml, tune
from mcatune.runs.summary import RunSummary
from mcatune.runs.tune_config import TuneConfig
from mcatune.tuning.record_file import read_evaluations
from mcatune.tuning.records import SearchRecord
from mcatune.tuning.space import SearchSpace

# Every test here reads a run its module's fixtures tune first.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def trace_path(tmp_path_factory) -> Path:
    return short_surge(tmp_path_factory.mktemp("trace") / "short.csv")


def _tables(trace_path: Path, out: Path, name: str = "r", n: int = 3) -> dict:
    return {
        "run": {"name": name, "output_dir": str(out), "seed": 2},
        "trace": {"path": str(trace_path)},
        "search": {"free": ["ta_scale_y"]},
        "fitness": {"metrics": ["NPC"], "dofs": ["f_y"]},
        "optimizer": {"names": ["montecarlo"], "max_evaluations": n},
        "execution": {"kind": "serial"},
    }


@pytest.fixture(scope="module")
def finished(trace_path, tmp_path_factory) -> Path:
    """A finished two-optimizer run, from a TuneConfig built in Python (no config file)."""
    out = tmp_path_factory.mktemp("runs")
    cfg = TuneConfig(name="py", trace_path=trace_path, output_dir=out, free=("ta_scale_y",),
                     optimizers=("montecarlo", "ga"), max_evaluations=4, executor="serial",
                     seed=5)
    tune(cfg, progress=False)
    return out / "py"


REJECTED = {
    "unknown optimizer": ("optimizer", {"names": ["simplex"]}, "'simplex' is not one"),
    "negative budget": ("optimizer", {"max_evaluations": -3}, "expected an integer >= 1"),
    "missing mapping": ("platform", {"mapping": "no_such_mapping.toml"},
                        "mapping file not found"),
    "washout as platform": ("platform", {"fmu": "MCATune.ClassicalWashout"},
                            "does not fulfil the platform contract"),
    "unknown parameter": ("search", {"free": ["ta_scale_yy"]}, "ta_scale_yy"),
    "bad optimizer option": ("optimizer", {"options": {"montecarlo": {"sigma": 1.0}}},
                             r"optimizer.options.montecarlo"),
}


@pytest.mark.parametrize("case", list(REJECTED))
def test_a_rejected_config_leaves_no_folder_and_the_name_then_works(trace_path, tmp_path,
                                                                    case):
    table, values, message = REJECTED[case]
    out = tmp_path / "out"
    bad = _tables(trace_path, out)
    bad[table] = {**bad.get(table, {}), **values}
    with pytest.raises(McatuneError, match=message):
        tune(TuneConfig.from_tables(bad, base_dir=tmp_path, config_text="bad"), progress=False)
    assert not out.exists()
    run = tune(TuneConfig.from_tables(_tables(trace_path, out), base_dir=tmp_path,
                                    config_text="good"), progress=False)
    assert run.directory == out / "r" and run.finished and Run.open(out / "r").finished
    assert sorted(p.name for p in out.iterdir()) == ["r"]  # no temporary folder left


def test_a_crash_while_the_folder_is_made_leaves_nothing_under_the_name(trace_path, tmp_path,
                                                                        monkeypatch):
    import os

    out = tmp_path / "out"
    cfg = TuneConfig.from_tables(_tables(trace_path, out), base_dir=tmp_path)

    def failing_rename(*args):
        raise OSError("disk full")

    monkeypatch.setattr(os, "rename", failing_rename)
    with pytest.raises(RunError, match=r"cannot create run r: writing .*out/r failed \(disk "
                                       r"full\); \[run\] output_dir = "):
        Run.create(cfg)
    assert list(out.iterdir()) == []
    monkeypatch.undo()
    run = Run.create(cfg)
    assert run.directory == out / "r" and Run.open(out / "r").config_path.exists()


@pytest.mark.slow
def test_a_tune_config_built_in_python_gets_its_resolved_config(finished, trace_path):
    text = Run.open(finished).config_text
    assert text.startswith(RESOLVED_HEADER)
    data = tomllib.loads(text)
    assert data["trace"]["files"][0]["path"] == str(trace_path.resolve())
    assert Path(data["run"]["output_dir"]).is_absolute()
    assert data["optimizer"]["names"] == ["montecarlo", "ga"]
    run = Run.open(finished)
    assert run.finished and run.config.name == "py" and run.config.seed == 5
    assert run.config.traces[0].path == trace_path.resolve()
    assert resolved_toml(run.config) == text  # read back to the same config
    moved = finished.parent / "moved" / "py"  # a copied run folder is read where it is
    shutil.copytree(finished, moved)
    assert Run.open(moved).config.output_dir == moved.parent


@pytest.mark.slow
def test_evaluations_and_best_of_every_optimizer(finished):
    run = Run.open(finished)
    ev = run.evaluations
    parts = [read_evaluations(run.record_dir(n)) for n in ("montecarlo", "ga")]
    assert len(ev) == sum(len(p) for p in parts) and set(ev["optimizer"]) == {"montecarlo",
                                                                              "ga"}
    summary = run.summary
    best = run.best
    assert best is not None and best.fitness == summary.best_fitness == ev["fitness"].min()
    assert best.optimizer == summary.best_optimizer
    assert best.parameters == summary.best_parameters
    assert run.warnings == []
    for name in ("montecarlo", "ga"):  # each optimizer's own best, from its record
        own = run.optimizer_best(name)
        assert own.fitness == run.best_record(name)["fitness"] >= best.fitness
        assert run.state(name)["status"] == "finished"


def test_the_summary_is_one_model_written_and_read_through_the_run(finished, tmp_path):
    """summary.json is a RunSummary: the verdict and the baseline are fields of it; a key
    it does not declare, or a missing one, is a one-line RunError naming the file."""
    run = Run.open(finished)
    summary = run.summary
    assert isinstance(summary, RunSummary) and summary.name == "py"
    assert summary.verdict is not None and summary.verdict.level in ("green", "amber", "red")
    assert run.verdict() == summary.verdict.model_dump()
    assert set(summary.optimizers) == {"montecarlo", "ga"}
    assert RunSummary.model_validate(summary.model_dump()) == summary  # a round trip
    copy = tmp_path / "runs" / "py"
    shutil.copytree(finished, copy)
    broken = Run.open(copy)
    broken.summary.model_copy(update={"best_fitness": 1.0}).write(broken.summary_path)
    assert Run.open(copy).summary.best_fitness == 1.0
    text = broken.summary_path.read_text()
    broken.summary_path.write_text(text.replace('"name":', '"nom":', 1))
    with pytest.raises(RunError, match=r"summary.json: not a run summary \((name|nom): "):
        _ = Run.open(copy).summary


def test_best_is_none_without_a_successful_evaluation(tmp_path):
    cfg = TuneConfig(name="f", trace_path=tmp_path / "t.csv", output_dir=tmp_path,
                     optimizers=("montecarlo",))
    (tmp_path / "f").mkdir()
    (tmp_path / "f" / CONFIG_FILE).write_text(resolved_toml(cfg))
    space = SearchSpace((Parameter("a", 0.0, 1.0, 0.5),))
    with SearchRecord.create(tmp_path / "f" / "montecarlo", "x", space, optimizer="montecarlo",
                             seed=1) as rec:
        rec.append([0.2], float("inf"), error="FmuError: diverged")
    run = Run.open(tmp_path / "f")
    assert not run.finished and run.best is None and len(run.evaluations) == 1


def test_resuming_takes_other_execution_settings_but_not_another_config(trace_path,
                                                                        tmp_path):
    out = tmp_path / "out"
    tables = _tables(trace_path, out)
    first = Run.create(TuneConfig.from_tables(tables, base_dir=tmp_path))
    other = {**tables, "run": {**tables["run"], "seed": 7}}
    assert Run.create(TuneConfig.from_tables(other, base_dir=tmp_path)).config.seed == 7
    assert tomllib.loads(Run.open(out / "r").config_text)["run"]["seed"] == 7
    # (a folder whose run never reached its first record is made anew); now one that did:
    first = Run.create(TuneConfig.from_tables(tables, base_dir=tmp_path))
    space = SearchSpace((Parameter("ta_scale_y", 0.0, 1.0, 0.5),))
    with SearchRecord.create(first.record_dir("montecarlo"), first.config_text, space,
                             optimizer="montecarlo", seed=2) as rec:
        rec.append([0.3], 1.5)
    more_workers = {**tables, "execution": {"kind": "process", "n_workers": 2}}
    run = Run.start(TuneConfig.from_tables(more_workers, base_dir=tmp_path))
    assert run.directory == out / "r"
    bigger = {**tables, "optimizer": {"names": ["montecarlo"], "max_evaluations": 9}}
    with pytest.raises(RunError, match="exists with another config"):
        Run.start(TuneConfig.from_tables(bigger, base_dir=tmp_path))
    with pytest.raises(RunError, match="exists and did not finish"):
        Run.create(TuneConfig.from_tables(tables, base_dir=tmp_path))


@pytest.mark.slow
def test_reports_stay_inside_their_run_folder(trace_path, tmp_path, capsys):
    """Two runs named alike in two output folders: each report lands in its own run."""
    paths = []
    for k in (1, 2):
        out = tmp_path / f"out{k}"
        config = tmp_path / f"c{k}.toml"
        config.write_text(f'[run]\nname = "same"\noutput_dir = "{out}"\nseed = {k}\n'
                          f'[trace]\npath = "{trace_path}"\n[search]\nfree = ["ta_scale_y"]\n'
                          '[fitness]\nmetrics = ["NPC"]\ndofs = ["f_y"]\n'
                          '[optimizer]\nnames = ["montecarlo"]\nmax_evaluations = 3\n'
                          '[execution]\nkind = "serial"\n')
        assert main(["tune", str(config), "--no-progress"]) == 0
        paths.append(Run.open(out / "same").report_dir / REPORT_HTML)
    capsys.readouterr()
    assert all(p.exists() for p in paths) and paths[0].read_bytes() != paths[1].read_bytes()
    assert not (tmp_path / "reports").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c1.toml", "c2.toml", "out1",
                                                          "out2"]
    (paths[0].parent / "report.html").unlink()
    assert main(["report", str(tmp_path / "out1" / "same")]) == 0
    assert paths[0].exists()
    assert f"report: {paths[0]}" in capsys.readouterr().out


@pytest.mark.slow
def test_a_report_of_a_damaged_record_says_so(finished, tmp_path):
    from mcatune.runs.verdict import AMBER, verdict

    copy = tmp_path / "runs" / "py"
    shutil.copytree(finished, copy)
    path = Run.open(copy).record_dir("ga") / EVALUATIONS_FILE
    text = path.read_text()
    n_rows = text.count("\n") - 1
    path.write_text(text[:-7])  # the last row cut inside its last field
    d = collect(Run.open(copy))
    assert len(d.warnings) == 1 and f"row {n_rows + 1} of evaluations.csv is damaged" in \
        d.warnings[0]
    ga = next(o for o in d.optimizers if o.name == "ga")
    assert ga.n_recorded == n_rows - 1
    line = verdict(d).by_key("records")
    assert line.level == AMBER and "damaged" in line.text
    assert "records" not in [c.key for c in verdict(collect(Run.open(finished))).checks]


@pytest.mark.slow
def test_a_platform_that_crashes_during_the_report_is_one_line(finished, tmp_path, capsys):
    """The report re-evaluates in an isolated worker: a platform FMU that segfaults after
    a few steps ends ``mcatune report`` with one line (exit 2), not with the process."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from faulty_fmu import build_faulty_fmu

    crash = build_faulty_fmu(tmp_path / "crash.fmu", kind="crash", after_steps=20)
    copy = tmp_path / "runs" / "py"
    shutil.copytree(finished, copy)
    config = Run.open(copy).config_path
    text = config.read_text()
    assert text.count('fmu = "MCAPlatforms.Hexapod6DOF"') == 1
    config.write_text(text.replace('fmu = "MCAPlatforms.Hexapod6DOF"', f'fmu = "{crash}"'))
    assert main(["report", str(copy)]) == 2
    # the report's progress lines ("report: ...") come first; the failure is one line
    err = [line for line in capsys.readouterr().err.splitlines()
           if not line.startswith("report: ")]
    assert len(err) == 1 and err[0].startswith(
        "mcatune: error: the report's re-evaluation of the defaults and the tuned set on the "
        "tuning traces failed (crash): worker crashed with SIGSEGV (washout "
        "ClassicalWashout.fmu, platform crash.fmu)")
    assert not Run.open(copy).report_dir.exists()


@pytest.mark.slow
def test_the_demo_tunes_a_fresh_run_and_reports_inside_it(trace_path, tmp_path, capsys):
    from mcatune.demo import fresh_run_name, run_demo

    config = tmp_path / "demo.toml"
    config.write_text(f'[run]\nname = "demo"\noutput_dir = "out"\n[trace]\npath = '
                      f'"{trace_path}"\n[search]\nfree = ["ta_scale_y"]\n[fitness]\n'
                      'metrics = ["NPC"]\ndofs = ["f_y"]\n[optimizer]\nnames = ["montecarlo"]\n'
                      'max_evaluations = 3\n[execution]\nkind = "serial"\n')
    report = run_demo(config, progress=False)
    capsys.readouterr()
    (run_dir,) = (tmp_path / "out").iterdir()
    assert run_dir.name.startswith("demo-") and Run.open(run_dir).finished
    assert report == run_dir / "report" and (report / "report.html").exists()
    taken = fresh_run_name(tmp_path / "out")
    (tmp_path / "out" / taken).mkdir()
    assert not (tmp_path / "out" / fresh_run_name(tmp_path / "out")).exists()


def test_a_folder_of_something_else_is_not_taken_for_a_run(trace_path, tmp_path):
    out = tmp_path / "out"
    (out / "r").mkdir(parents=True)
    (out / "r" / "notes.txt").write_text("mine")
    cfg = TuneConfig(name="r", trace_path=trace_path, output_dir=out, free=("ta_scale_y",),
                     optimizers=("montecarlo",), max_evaluations=3, executor="serial")
    for make in (Run.start, Run.create):
        with pytest.raises(RunError, match="exists and is not an empty directory"):
            make(cfg)  # a file of another kind: not a run that never recorded
    assert sorted(p.name for p in (out / "r").iterdir()) == ["notes.txt"]


def test_a_run_folder_without_a_resolved_config_is_one_line(finished, tmp_path):
    """There is one run-folder format (0.1.0): a config.toml that Run.create did not write
    (no resolved header) is a RunError naming the file, not a guess at its paths."""
    copy = tmp_path / "runs" / "py"
    shutil.copytree(finished, copy)
    config = Run.open(copy).config_path
    config.write_text(config.read_text().split("\n", 1)[1])
    with pytest.raises(RunError, match=r"config.toml: not a resolved run config"):
        Run.open(copy)


GENES_12 = ("ta_scale_x", "ta_scale_y", "ta_scale_z", "lpf_wn_x", "lpf_wn_y", "thpf_wn_x",
            "thpf_wn_y", "thpf_wn_z", "thpf_zeta_x", "thpf_zeta_y", "thpf_zeta_z", "lpf_zeta_x")


@pytest.mark.parametrize("free, budget, method, options", [
    (("ta_scale_y", "lpf_wn_y"), 400, "cmaes", {"sigma0": 0.25}),
    (GENES_12, 150, "cmaes", {"sigma0": 0.25}),
    (GENES_12, 1111, "ga", {"population_size": 20, "mutation_probability": 0.2,
                            "elitism_rate": 0.2, "survival_rate": 0.4}),
])
def test_without_optimizer_names_the_measured_default_is_chosen_and_recorded(
        trace_path, tmp_path, free, budget, method, options):
    """No [optimizer] names: the optimizer docs/optimizers.md's time-to-quality table gives
    for the run's number of free genes and budget (CMA-ES up to 8 genes; above, CMA-ES up
    to 180 evaluations, else the paper's GA with its Table 7 settings), written into the
    resolved config, so the run reads back (and resumes) as that optimizer."""
    tables = _tables(trace_path, tmp_path, name="auto")
    tables["search"]["free"] = list(free)
    tables["optimizer"] = {"max_evaluations": budget}
    cfg = TuneConfig.from_tables(tables)
    assert cfg.optimizers == ("auto",)
    run = Run.create(cfg)
    assert run.config.optimizers == (method,)
    assert run.config.optimizer_options == {method: options}
    again = Run.open(run.directory)
    assert again.config.optimizers == (method,)
    assert again.config.optimizer_options == {method: options}
    # a config's own options for the chosen optimizer win key by key; names given win
    tables["optimizer"]["options"] = {method: {next(iter(options)): options[
        next(iter(options))]}}
    assert Run.check(TuneConfig.from_tables({**tables, "run": {**tables["run"],
                                                             "name": "auto2"}}))[2] \
        .optimizers == (method,)
    tables["optimizer"] = {"names": ["montecarlo"], "max_evaluations": budget}
    assert Run.check(TuneConfig.from_tables(tables))[2].optimizers == ("montecarlo",)


def _enveloped(trace_path: Path, out: Path, tmp_path: Path, name: str) -> TuneConfig:
    """A short serial run whose verdict needs the baseline and the envelope confirmation
    (the envelope: the trace's own ranges)."""
    tables = _tables(trace_path, out, name)
    tables["envelope"] = {"traces": [str(trace_path)]}
    return TuneConfig.from_tables(tables, base_dir=tmp_path)


def test_a_verdict_written_later_is_the_one_written_at_once(trace_path, tmp_path):
    """``execute(verdict=False)`` re-runs the two sets for the summary without the
    baseline and the envelope confirmation; ``Run.verdict`` finds them later: the same
    level, the same lines with the same figures and the same baseline as the run of the
    same config judged at once."""
    out = tmp_path / "out"
    at_once = Run.start(_enveloped(trace_path, out, tmp_path, "a")).execute(progress=False)
    later = Run.start(_enveloped(trace_path, out, tmp_path, "b")).execute(progress=False,
                                                                          verdict=False)
    assert later.summary.verdict is None and later.summary.baseline is None
    assert later.summary.best_parameters == at_once.summary.best_parameters
    assert later.summary.per_trace == at_once.summary.per_trace  # the summary's figures
    assert at_once.summary.baseline is not None
    verdict = Run.open(later.directory).verdict()
    assert verdict == at_once.summary.verdict.model_dump()
    assert verdict["lines"]
    assert Run.open(later.directory).summary.baseline == at_once.summary.baseline


def test_re_runs_stand_in_only_for_their_own_setup_sets_and_baseline(trace_path, tmp_path,
                                                                      finished):
    """The final re-runs (:class:`ReEvaluated`) are used by a verdict only for the same
    setup, the same two sets and, for the tuning traces, with the baseline and the
    envelope confirmation; without them (``verdict=False``) they are the same two
    evaluations. ``collect`` given another setup's re-runs re-evaluates its own."""
    from dataclasses import replace

    import numpy as np

    from mcatune.runs.re_evaluation import re_evaluate
    from mcatune.runs.tune import prepare
    from mcatune.tuning.executors import SerialExecutor

    cfg = _enveloped(trace_path, tmp_path / "out", tmp_path, "s")
    setup, space = prepare(cfg)
    defaults = space.to_params(np.array([p.default for p in space.parameters], dtype=float))
    tuned = {**defaults, "ta_scale_y": 0.3}
    with SerialExecutor() as ex:
        full = re_evaluate(ex, setup, defaults, tuned, True)
        bare = re_evaluate(ex, setup, defaults, tuned, False)
    assert bare.baseline is None and bare.tuned.value["confirmed"] is None
    assert full.baseline.value["baseline"] is not None
    assert full.tuned.value["confirmed"] is not None
    for a, b in ((bare.defaults, full.defaults), (bare.tuned, full.tuned)):
        assert a.value["result"].fitness == b.value["result"].fitness
    assert full.matches(setup, defaults, tuned, True) and full.matches(setup, defaults, tuned)
    assert bare.matches(setup, defaults, tuned, False)
    assert not bare.matches(setup, defaults, tuned, True)
    assert not full.matches(setup, tuned, tuned, True)  # other defaults
    assert not full.matches(setup, defaults, defaults, True)  # another tuned set
    other = replace(setup, head_offset_m=(0.3, 0.2, 1.0))
    assert not full.matches(other, defaults, tuned, True)

    run = Run.open(finished)
    own_setup, _, _ = run.check(run.config)
    data = collect(run)
    foreign_setup = replace(own_setup, head_offset_m=(0.3, 0.2, 1.0))
    with SerialExecutor() as ex:
        foreign = re_evaluate(ex, foreign_setup, data.default_params, data.tuned_params, True)
    assert foreign.tuned.value["result"].fitness != data.after.fitness  # a real difference
    given = collect(run, {"tuning": foreign})
    assert given.after.fitness == data.after.fitness
    assert given.before.fitness == data.before.fitness
