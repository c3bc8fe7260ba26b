"""Start-up (issue 26, goal 2): the FMUs' freshness without the exporter, cma without what it
does not need, workers started ahead and taken by the run's pool, the load check done by
the run's own workers.

Independent facts: the versions of casadi and pymoca the exporter imports, for the hash
read from their metadata; a CMA-ES run in a process where cma was imported with everything (its
candidates must be the same); the pid of the process that evaluated (the spare started
ahead, not a new one); what ``sys.modules`` holds in a fresh interpreter.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from analytic_spec import AnalyticSpec
from manoeuvres import short_surge

from mcatune import build_hash
from mcatune.api.startup import workers_for
from mcatune.builder import build as builder
from mcatune.fmu import processes, spares
from mcatune.models import PROJECT_MODELS
from mcatune.tuning.executors import SerialExecutor

REPO = Path(__file__).resolve().parents[1]


def _python(code: str) -> str:
    env = {**os.environ, "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_the_freshness_check_reads_the_tool_versions_the_builder_imports():
    """The hash without the exporter reads casadi's and pymoca's versions from their
    metadata; the exporter runs the imported modules: the two must be the same versions,
    or every FMU would look stale (or, worse, fresh after an upgrade)."""
    import casadi
    import pymoca

    assert build_hash.tool_version("casadi") == casadi.__version__
    assert build_hash.tool_version("pymoca") == pymoca.__version__
    assert Path(builder.__file__).resolve() in build_hash.EXPORTER_SOURCES
    for model in PROJECT_MODELS:  # a non-default build hashes apart from the default one
        assert builder.source_hash(model, build_hash.DEFAULT_MODELICA_DIR) != \
            builder.source_hash(model, build_hash.DEFAULT_MODELICA_DIR, builder.LEGACY_BUILD)


def test_a_stale_or_foreign_fmu_is_not_fresh(tmp_path):
    model = "MCAPlatforms.Rig3DOF"
    built = builder.ensure_fmu(model)
    shutil.copy(built, tmp_path / built.name)
    assert build_hash.is_up_to_date(model, out_dir=tmp_path)
    stale = tmp_path / "stale"
    stale.mkdir()
    with zipfile.ZipFile(built) as src, zipfile.ZipFile(stale / built.name, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == build_hash.BUILD_INFO:
                data = json.dumps({**json.loads(data), "source_hash": "0" * 64}).encode()
            dst.writestr(item, data)
    assert not build_hash.is_up_to_date(model, out_dir=stale)
    assert not builder.is_up_to_date(model, out_dir=stale)  # the builder agrees
    assert not build_hash.is_up_to_date(model, out_dir=tmp_path / "missing")


def test_resolving_a_fresh_fmu_imports_no_exporter():
    out = _python("""
        import sys
        from mcatune.runs.tune_config import resolve_fmu
        path = resolve_fmu("MCAPlatforms.Hexapod6DOF", None)
        print(path)
        print(sorted(m for m in ("casadi", "pymoca", "mcatune.builder") if m in sys.modules))
    """).splitlines()
    assert out == [str(builder.ensure_fmu("MCAPlatforms.Hexapod6DOF")), "[]"]


def test_cma_without_its_extras_asks_the_same_candidates():
    """cma imported without matplotlib and scipy.stats (what CMAES does) draws the same
    candidates as cma imported after both, in another process."""
    code = """
        import sys
        {pre}
        from mcatune.tuning.optimizers.cmaes import CMAES
        opt = CMAES([0.0] * 4, [1.0, 2.0, 3.0, 4.0], seed=5)
        for _ in range(3):
            X = opt.ask()
            opt.tell(X, [float(sum((x - 1.0) ** 2)) for x in X])
        print(repr(opt.ask().round(12).tolist()))
        print(sorted(m for m in ("matplotlib", "scipy.stats") if m in sys.modules))
    """
    light = _python(code.format(pre="")).splitlines()
    full = _python(code.format(pre="import matplotlib.pyplot, scipy.stats")).splitlines()
    assert light[0] == full[0]
    assert light[1] == "[]" and full[1] == "['matplotlib', 'scipy.stats']"


def test_a_pool_takes_the_worker_started_ahead():
    spares.prestart_workers(1)
    (spare,) = [w.pid for w in processes._SPARES]
    with SerialExecutor() as ex:
        results = ex.map(AnalyticSpec("sphere"), np.eye(3))
        assert ex.workers_started == 1
    assert {r.value["pid"] for r in results} == {spare}
    assert [r.value["fitness"] for r in results] == [1.0, 1.0, 1.0]
    assert spares.spare_workers() == 0


def test_a_preloaded_spec_is_not_loaded_again_and_a_new_stamp_reloads():
    spec = AnalyticSpec("rosenbrock")
    spares.preload(spec, 1, stamp="a").wait()
    (first,) = [w.pid for w in processes._SPARES]
    spares.preload(spec, 1, stamp="a").wait()  # the same files: the same worker
    assert [w.pid for w in processes._SPARES] == [first]
    spares.preload(spec, 1, stamp="b").wait()  # a changed file: a fresh worker
    (second,) = [w.pid for w in processes._SPARES]
    assert second != first
    with SerialExecutor() as ex:
        (result,) = ex.map(spec, [np.ones(2)])
    assert result.value["pid"] == second and result.value["load"] == 1
    assert result.value["fitness"] == 0.0  # rosenbrock's minimum at (1, 1)


def test_a_spec_that_fails_to_load_fails_the_preload_and_leaves_no_spare():
    from mcatune.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown analytic function"):
        spares.preload(AnalyticSpec("nonesuch"), 1).wait()
    assert spares.spare_workers() == 0


def test_a_spare_started_in_another_folder_is_not_taken(tmp_path, monkeypatch):
    spares.prestart_workers(1)
    (old,) = [w.pid for w in processes._SPARES]
    monkeypatch.chdir(tmp_path)
    with SerialExecutor() as ex:
        (result,) = ex.map(AnalyticSpec("sphere"), [np.zeros(2)])
    assert result.value["pid"] != old
    assert spares.spare_workers() == 0


@pytest.mark.parametrize(("execution", "options", "expected"), [
    ('kind = "serial"', {}, 1),
    ('kind = "serial"\nin_process = true', {}, 0),
    ('kind = "process"\nn_workers = 1', {}, 1),
    ("", {}, min(os.cpu_count() or 1, 99)),
    ('kind = "process"\nn_workers = 64', {}, os.cpu_count() or 1),
    ('kind = "dask"', {}, 0),
    ('kind = "process"', {"scheduler": "tcp://127.0.0.1:1"}, 0),
    ('kind = "serial"', {"executor": "process", "n_workers": 1}, 1),
    ('kind = "process"', {"executor": "serial"}, 1),
])
def test_workers_for_reads_the_execution_table_and_the_options(tmp_path, execution, options,
                                                               expected):
    config = tmp_path / "c.toml"
    config.write_text(f"[run]\nname = 'x'\n\n[execution]\n{execution}\n")
    assert workers_for(config, **options) == expected
    assert workers_for(tmp_path / "missing.toml") == 0


@pytest.mark.slow
def test_the_load_check_is_the_first_load_of_the_runs_own_worker(tmp_path):
    """Run.check loads the run's evaluation object in the worker that then evaluates: the
    records name that worker only, and it is not started again."""
    from mcatune.runs.run import Run
    from mcatune.runs.tune_config import TuneConfig

    trace = short_surge(tmp_path / "short.csv", samples=201)
    cfg = TuneConfig(name="r", trace_path=trace, output_dir=tmp_path / "out",
                     free=("ta_scale_y",), optimizers=("montecarlo",), max_evaluations=4,
                     executor="serial", seed=3)
    run = Run.start(cfg)
    (checked,) = [w for w in processes._SPARES]
    assert len(checked.specs) == 1 and not checked.busy  # loaded, waiting for the pool
    run.execute(progress=False, verdict=False)
    workers = set(run.evaluations["worker"])
    assert workers == {processes.worker_id(checked.pid)}
    assert spares.spare_workers() == 0


@pytest.mark.slow
def test_the_console_command_ends_at_once_with_its_work_done(tmp_path):
    """``mcatune`` (cli.run) ends without the interpreter's teardown: its exit status is
    main's, what it printed is all there, its files are whole, and the workers it started
    were waited for (their pids, from the records, and any worker whose command line names
    the command as its coordinator, name no process at the instant it ended: its output
    goes to files, not to pipes the workers would hold open). The run waits for its own
    workers (Run.execute); what only the exit's atexit step stops is covered by
    test_end_process_joins_every_thread_runs_atexit_and_leaves_no_worker."""
    command = Path(sys.executable).parent / "mcatune"
    trace = short_surge(tmp_path / "short.csv", samples=201)
    config = tmp_path / "c.toml"
    config.write_text(f"""
[run]
name = "r"
output_dir = "{tmp_path / 'out'}"
seed = 2
[trace]
path = "{trace}"
[search]
free = ["ta_scale_y"]
[optimizer]
names = ["montecarlo"]
max_evaluations = 6
[execution]
kind = "process"
n_workers = 2
""")
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    done = _run_to_files([str(command), "tune", str(config), "--no-report", "--no-progress"],
                         tmp_path, env)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1].startswith("verdict: ")
    run = tmp_path / "out" / "r"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["verdict"]["level"] in ("green", "amber", "red")
    rows = (run / "montecarlo" / "evaluations.csv").read_text().splitlines()
    assert len(rows) == 7  # the header and six rows, each line whole
    header = rows[0].split(",")
    pids = {int(r.split(",")[header.index("worker")].rsplit(":", 1)[1]) for r in rows[1:]}
    assert pids
    assert not [pid for pid in pids if _exists(pid)]  # at the instant the command ended
    assert _workers_of(done.pid) == []
    failed = subprocess.run([str(command), "tune", str(tmp_path / "none.toml")], env=env,
                            capture_output=True, text=True, timeout=120)
    assert failed.returncode == 2 and failed.stderr.count("\n") == 1


def _run_to_files(args: list[str], folder: Path, env: dict[str, str] | None = None,
                  timeout_s: float = 300) -> subprocess.CompletedProcess:
    """``args`` run with stdout and stderr in files, not pipes: a worker process inherits
    them, and reading a pipe to its end would wait for every worker to exit as well, so a
    command that left its workers running would look as if it had waited for them. This
    returns the moment the command's own process has exited."""
    with open(folder / "stdout.txt", "w+") as out, open(folder / "stderr.txt", "w+") as err:
        proc = subprocess.Popen(args, env=env, stdout=out, stderr=err, text=True)
        try:
            code = proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            raise
        out.seek(0)
        err.seek(0)
        done = subprocess.CompletedProcess(args, code, out.read(), err.read())
        done.pid = proc.pid  # type: ignore[attr-defined]
        return done


def _workers_of(pid: int) -> list[int]:
    """The worker processes (zombies too) started by the process ``pid``, found by their
    command line (``python -c <boot> <fd> <coordinator's pid>``,
    :data:`mcatune.fmu.processes._BOOT`), wherever they were reparented."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if len(argv) >= 5 and argv[1] == b"-c" and b"worker_main" in argv[2] \
                and argv[4] == str(pid).encode():
            found.append(int(entry.name))
    return found


def _exists(pid: int) -> bool:
    """Whether ``pid`` names a process, a zombie too (one nobody reaped)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


_END_PROCESS_SCRIPT = """
import atexit, sys, threading, time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from mcatune.api.startup import end_process
from mcatune.fmu import processes, spares

out = Path(sys.argv[1])
pool = ThreadPoolExecutor(2)
pool.submit(time.sleep, 0.01).result()  # an idle worker thread, not a daemon, left open
def late():
    time.sleep(0.5)
    (out / "thread.txt").write_text("done")
threading.Thread(target=late).start()  # still running when the process is ended
atexit.register(lambda: (out / "atexit.txt").write_text(str((out / "thread.txt").exists())))
spares.prestart_workers(2)  # not taken by any pool: stopped by the atexit step
print("SPARES", *[w.pid for w in processes._SPARES])
print("last line", end="")
end_process(3)
"""


@pytest.mark.slow
def test_end_process_joins_every_thread_runs_atexit_and_leaves_no_worker(tmp_path):
    """The console command's exit (:func:`mcatune.api.startup.end_process`) with an idle
    ThreadPoolExecutor (its worker is not a daemon: joining it by hand, before
    concurrent.futures' threading-atexit hook tells it to end, waits for ever), a thread
    still running, an atexit handler and two spare workers nobody took: it ends with its
    code, the thread finished before the atexit handler ran (the interpreter's order), what
    it printed is there, and the spares were stopped and reaped before the process ended
    (their pids name no process, not even a zombie, at that instant)."""
    script = tmp_path / "end.py"
    script.write_text(_END_PROCESS_SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}
    done = _run_to_files([sys.executable, str(script), str(tmp_path)], tmp_path, env,
                         timeout_s=60)
    assert done.returncode == 3, done.stderr
    lines = done.stdout.splitlines()
    assert lines[-1] == "last line"
    pids = [int(p) for p in lines[0].split()[1:]]
    assert len(pids) == 2
    assert not [pid for pid in pids if _exists(pid)]
    assert (tmp_path / "thread.txt").read_text() == "done"
    assert (tmp_path / "atexit.txt").read_text() == "True"
