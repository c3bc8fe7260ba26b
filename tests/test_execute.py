"""Executors: same results as in-process, order kept, objects loaded once per worker process,
evaluations isolated in worker processes (crash, hang and Ctrl-C with cheap analytic specs;
the FMU cases are in test_faults.py), loaded objects closed on eviction and at exit."""

from __future__ import annotations

import math
import os
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from analytic_spec import AnalyticSpec

from mcatune.errors import ConfigError, RunError
from mcatune.fmu import processes
from mcatune.fmu.parameters import Parameter
from mcatune.fmu.processes import (
    NATIVE_THREAD_VARIABLES,
    EvaluationTimeout,
    TaskResult,
    run_task,
)
from mcatune.tuning import executors
from mcatune.tuning.dask_executor import DaskExecutor, check_scheduler_address
from mcatune.tuning.executor_config import executor_from_config
from mcatune.tuning.executors import ProcessExecutor, SerialExecutor, VectorSpec
from mcatune.tuning.optimizers.testfunctions import rosenbrock, sphere
from mcatune.tuning.space import SearchSpace

X = np.random.default_rng(0).uniform(-2, 2, size=(24, 3))
EXPECTED = [rosenbrock(x) for x in X]
SPEC = AnalyticSpec("rosenbrock", sleep_s=0.02)


def _check(results, expect_workers):
    assert [r.value["fitness"] for r in results] == EXPECTED  # bit-identical, in order
    loads = defaultdict(set)
    for r in results:
        assert r.error is None and r.wall_time_s >= 0.02
        assert r.worker.endswith(f":{r.value['pid']}")
        loads[r.value["pid"]].add(r.value["load"])
    assert all(v == {1} for v in loads.values())  # each worker loaded the spec once
    assert len(loads) >= expect_workers
    return loads


@pytest.mark.slow
def test_serial_executor_runs_in_one_worker_process_in_order():
    arrived = []
    with SerialExecutor() as ex:
        results = ex.map(SPEC, X, on_result=lambda i, r: arrived.append(i))
        (pid,) = ex.worker_pids
    loads = _check(results, expect_workers=1)
    assert set(loads) == {pid} and pid != os.getpid()  # isolated from this process
    assert arrived == list(range(len(X)))
    assert not _alive(pid)  # closed with the executor


def test_serial_in_process_mode_runs_here():
    arrived = []
    with SerialExecutor(in_process=True) as ex:
        results = ex.map(SPEC, X, on_result=lambda i, r: arrived.append(i))
        assert ex.workers_started == 0
    assert [r.value["fitness"] for r in results] == EXPECTED
    assert arrived == list(range(len(X)))
    assert {r.value["pid"] for r in results} == {os.getpid()}


@pytest.mark.slow
def test_process_executor_matches_serial_and_loads_once_per_worker():
    arrived = []
    with ProcessExecutor(n_workers=2, max_tasks_per_child=None) as ex:
        results = ex.map(SPEC, X, on_result=lambda i, r: arrived.append(i))
        again = ex.map(SPEC, X[:4])  # same workers, objects still loaded
    loads = _check(results, expect_workers=2)
    assert os.getpid() not in loads
    assert sorted(arrived) == list(range(len(X)))
    assert {r.value["pid"] for r in again} <= set(loads)
    assert all(r.value["load"] == 1 for r in again)


@pytest.mark.slow
def test_process_workers_are_replaced_after_max_tasks_per_child():
    tasks = defaultdict(int)
    with ProcessExecutor(n_workers=2, max_tasks_per_child=5) as ex:
        for k in range(0, 24, 6):  # 4 batches of 6
            results = ex.map(AnalyticSpec("rosenbrock"), X[k : k + 6])
            assert [r.value["fitness"] for r in results] == EXPECTED[k : k + 6]
            assert all(r.value["load"] == 1 for r in results)  # each process loads once
            for r in results:
                tasks[r.value["pid"]] += 1
        started = ex.workers_started
    assert max(tasks.values()) <= 5  # no worker ran more than 5 tasks
    assert len(tasks) >= math.ceil(24 / 5) and started == len(tasks)


@pytest.mark.slow
def test_a_worker_whose_memory_grows_is_replaced():
    """Each task keeps 8 MiB: with a 30 MiB limit on the growth of the resident memory a
    worker runs at most 5 tasks (its first sets the baseline; 6 allows for memory the
    process already had) and the results are unaffected."""
    tasks = defaultdict(int)
    spec = AnalyticSpec("rosenbrock", leak_mib=8.0)
    with SerialExecutor(max_memory_growth_mib=30.0) as ex:
        results = ex.map(spec, X[:18])
        started = ex.workers_started
    assert [r.value["fitness"] for r in results] == EXPECTED[:18]
    for r in results:
        tasks[r.value["pid"]] += 1
    assert started == len(tasks) >= 3 and max(tasks.values()) <= 6
    with SerialExecutor() as ex:  # the default limit (500 MiB) leaves it alone
        ex.map(spec, X[:12])
        assert ex.workers_started == 1


@pytest.mark.slow
def test_dask_local_cluster_matches_serial():
    with DaskExecutor(n_workers=2) as ex:
        assert ex.n_workers == 2
        assert ex.client.run_on_scheduler(lambda dask_scheduler:
                                          dask_scheduler.allowed_failures) == 1
        addresses = list(ex.client.scheduler_info()["workers"])
        assert all(a.startswith("tcp://127.0.0.1:") for a in addresses)
        arrived = []
        results = ex.map(SPEC, X, on_result=lambda i, r: arrived.append(i))
    _check(results, expect_workers=2)
    assert sorted(arrived) == list(range(len(X)))
    assert ex.client is None


def test_model_errors_become_failed_results_other_errors_propagate():
    spec = AnalyticSpec("sphere", fail_above=1.0)
    ok, bad = run_task(spec, [0.5, 0.5]), run_task(spec, [2.0, 0.0])
    assert ok.error is None and ok.value["fitness"] == 0.5
    assert bad.value is None and bad.error.startswith("FmuError: analytic test failure")
    with pytest.raises(ConfigError, match="unknown analytic function"):
        run_task(AnalyticSpec("nope"), [0.0])
    with ProcessExecutor(n_workers=1) as ex:
        with pytest.raises(ConfigError, match="unknown analytic function") as info:
            ex.map(AnalyticSpec("nope"), X[:3])  # raised in the worker, again here
        assert any("in worker" in note for note in info.value.__notes__)
        assert ex.map(SPEC, X[:2])[1].value["fitness"] == EXPECTED[1]  # still usable


def test_vector_spec_passes_named_parameters_and_keeps_only_some_fields():
    space = SearchSpace((Parameter("b", 0, 5, 1), Parameter("a", 0, 5, 1)), {"c": 3.0})

    @_frozen
    class NamedSpec:
        def load(self):
            return lambda p: {"fitness": p["a"] * 100 + p["b"] * 10 + p["c"], "signals": [1] * 9}

    r = run_task(VectorSpec(NamedSpec(), space), [1.0, 2.0])
    assert r.value == {"fitness": 213.0}
    full = run_task(VectorSpec(NamedSpec(), space, keep=None), [1.0, 2.0])
    assert full.value["signals"] == [1] * 9


def _frozen(cls):
    from dataclasses import dataclass

    return dataclass(frozen=True)(cls)


def test_executor_from_config():
    assert isinstance(executor_from_config("serial"), SerialExecutor)
    with executor_from_config("process", n_workers=1) as ex:
        assert isinstance(ex, ProcessExecutor) and ex.n_workers == 1
        assert math.isclose(ex.map(SPEC, X[:1])[0].value["fitness"], EXPECTED[0])
    with pytest.raises(ConfigError, match="unknown executor 'mpi'"):
        executor_from_config("mpi")
    with pytest.raises(ConfigError, match="only used with the dask executor"):
        executor_from_config("serial", scheduler="tcp://127.0.0.1:1")
    with executor_from_config("serial", timeout_s=7.5) as ex:
        assert not ex.in_process and ex.timeout.limit_s(SPEC) == 7.5
    assert executor_from_config("serial", in_process=True).in_process
    with pytest.raises(ConfigError, match="in_process is only for the serial executor"):
        executor_from_config("process", in_process=True)
    with pytest.raises(ConfigError, match="timeout_s must be a positive number"):
        executor_from_config("serial", timeout_s=0)


@pytest.mark.slow
def test_unreachable_scheduler_is_a_config_error():
    with pytest.raises(ConfigError, match="cannot reach the dask scheduler at tcp://127.0.0.1:1"):
        DaskExecutor("tcp://127.0.0.1:1", connect_timeout_s=1)


@pytest.mark.parametrize("address", ["tcp://10.255.255.1:8786", "10.255.255.1:8786",
                                     "ws://192.0.2.7:8786", "tcp://[2001:db8::1]:8786",
                                     "tcp://scheduler.example:8786"])
def test_a_plain_scheduler_off_this_machine_is_refused_before_any_connection(address):
    """Whoever reaches a plain tcp:// scheduler can run code on its workers (issue 24,
    item 8): refused at once (an address that does not answer would take the 30-s connect
    timeout), unless allowed explicitly; loopback and tls:// pass the check."""
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match="refusing the dask scheduler at .*neither encrypted"):
        executor_from_config("dask", scheduler=address)
    assert time.monotonic() - t0 < 1.0
    check_scheduler_address(address, allow_remote_plain=True)  # explicitly allowed
    with pytest.raises(ConfigError, match="allow_remote_plain must be true or false"):
        executor_from_config("dask", scheduler=address, allow_remote_plain="yes")


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "127.0.0.2:1", "tcp://[::1]:1",
                                     "tcp://localhost:8786", "tls://10.0.0.5:8786"])
def test_loopback_and_tls_schedulers_pass_the_address_check(address):
    check_scheduler_address(address)


@dataclass(frozen=True)
class NativeThreadsSpec:
    """A task reporting the worker's native thread pools (threadpoolctl's view)."""

    def load(self):
        def report(x):
            from threadpoolctl import threadpool_info

            return {"pools": threadpool_info(), "env": os.environ.get("OPENBLAS_NUM_THREADS")}

        return report


def _blas_threads(results) -> list[int]:
    pools = [p for r in results for p in r.value["pools"] if p["user_api"] in ("blas", "openmp")]
    assert pools, "no native thread pool found in the worker: the check would be empty"
    return [p["num_threads"] for p in pools]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["process", "dask"])
def test_workers_run_native_thread_pools_single_threaded(kind, monkeypatch):
    """With nothing exported (as a user runs it), each worker's BLAS/OpenMP pools have one
    thread: n workers x n BLAS threads on n cores made a tuning slower than serial."""
    for name in NATIVE_THREAD_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    with executor_from_config(kind, n_workers=2) as ex:
        results = ex.map(NativeThreadsSpec(), np.zeros((4, 1)))
    assert all(r.error is None for r in results)
    assert set(_blas_threads(results)) == {1}
    assert {r.value["env"] for r in results} == {"1"}


# --- isolation: crash, hang, Ctrl-C, with analytic specs (cheap) -------------------------


def _alive(pid: int) -> bool:
    from mcatune.fmu.instance import pid_alive

    return pid_alive(pid)


SQUARES = np.array([[0.5], [3.0], [0.1], [4.0], [0.2]])  # sphere: 0.25, 9, 0.01, 16, 0.04
SPHERE = [sphere(x) for x in SQUARES]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["serial", "process"])
def test_a_crashing_task_is_a_failed_result_and_the_worker_is_replaced(kind):
    spec = AnalyticSpec("sphere", crash_above=5.0)
    with executor_from_config(kind, n_workers=2) as ex:
        results = ex.map(spec, SQUARES)
        crashed = [r for r in results if r.error is not None]
        assert [r.error for r in crashed] == ["worker crashed with SIGSEGV"] * 2
        assert [r.failure for r in crashed] == ["crash"] * 2
        assert [results[i].value for i in (1, 3)] == [None, None]
        assert [results[i].value["fitness"] for i in (0, 2, 4)] == [SPHERE[i] for i in (0, 2, 4)]
        dead = {int(r.worker.rsplit(":", 1)[1]) for r in crashed}
        assert not any(_alive(p) for p in dead)
        again = ex.map(AnalyticSpec("sphere"), SQUARES)  # the executor keeps working
        assert [r.value["fitness"] for r in again] == SPHERE
        assert ex.workers_started >= 3


@pytest.mark.slow
def test_a_hung_task_times_out_and_the_others_complete():
    spec = AnalyticSpec("sphere", hang_above=5.0)
    with ProcessExecutor(n_workers=2, timeout_s=1.5) as ex:
        results = ex.map(spec, SQUARES)
        assert [r.error for r in results] == [None, "timed out after 1.5 s", None,
                                              "timed out after 1.5 s", None]
        assert all(1.5 <= r.wall_time_s < 4.5 for r in results if r.failure == "timeout")
        hung = {int(r.worker.rsplit(":", 1)[1]) for r in results if r.error}
        assert not any(_alive(p) for p in hung)  # killed, not left spinning
        assert len(ex.worker_pids) <= 2


@pytest.mark.slow
def test_a_task_hung_before_anything_was_measured_gets_the_derived_limit():
    """The hung task starts under the first-evaluation limit (300 s); once the other
    worker's evaluations succeed, the limit is the 10 s floor, from the task's start."""
    with ProcessExecutor(n_workers=2) as ex:
        results = ex.map(AnalyticSpec("sphere", hang_above=5.0), SQUARES[[1, 0, 2, 4]])
    assert [r.error for r in results] == ["timed out after 10.0 s", None, None, None]
    assert 10.0 <= results[0].wall_time_s < 14.0


def test_the_default_timeout_is_derived_from_the_first_evaluations():
    t = EvaluationTimeout()
    spec = "a spec"
    assert t.limit_s(spec) == processes.FIRST_TIMEOUT_S  # nothing measured yet
    t.observe(spec, TaskResult(None, 5.0, "w", "timed out", "timeout"))  # failures: ignored
    assert t.limit_s(spec) == processes.FIRST_TIMEOUT_S
    for wall in (0.01, 2.0, 1.0, 0.5, 3.0, 100.0):  # only the first 5 count
        t.observe(spec, TaskResult({}, wall, "w"))
    assert t.limit_s(spec) == 20 * 1.0  # 20 x the median of 0.01, 2, 1, 0.5, 3
    quick = EvaluationTimeout()
    quick.observe(spec, TaskResult({}, 0.02, "w"))
    assert quick.limit_s(spec) == 10.0  # the floor
    assert quick.limit_s("another spec") == processes.FIRST_TIMEOUT_S  # per spec
    assert EvaluationTimeout(3.0).limit_s(spec) == 3.0


def test_a_crash_while_loading_is_a_run_error_naming_it():
    with ProcessExecutor(n_workers=1) as ex, pytest.raises(RunError) as info:
        ex.map(_CrashOnLoad(), SQUARES)
    assert str(info.value) == "a worker crashed with SIGSEGV while loading _CrashOnLoad"


@dataclass(frozen=True)
class _CrashOnLoad:
    def load(self):
        import ctypes

        ctypes.string_at(0)


_INTERRUPT_SCRIPT = """
import os, signal, sys, threading, time
import numpy as np
sys.path.insert(0, sys.argv[2])
from analytic_spec import AnalyticSpec
from mcatune.tuning.executor_config import executor_from_config

if __name__ == "__main__":
    ex = executor_from_config(sys.argv[1], n_workers=2)
    warm = ex.map(AnalyticSpec("sphere"), np.zeros((2, 1)))
    print("PIDS", *{r.value["pid"] for r in warm}, flush=True)
    threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT)).start()
    t0 = time.monotonic()
    try:
        ex.map(AnalyticSpec("sphere", hang_above=-1.0), np.zeros((4, 1)))
    except KeyboardInterrupt:
        print("INTERRUPTED", time.monotonic() - t0, flush=True)
        ex.close()
        sys.exit(130)
"""


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["serial", "process"])
def test_ctrl_c_during_a_hang_returns_within_seconds_and_kills_the_workers(tmp_path, kind):
    import subprocess
    import sys

    script = tmp_path / "interrupt.py"
    script.write_text(_INTERRUPT_SCRIPT)
    tests = str(Path(__file__).parent)
    proc = subprocess.run([sys.executable, str(script), kind, tests], capture_output=True,
                          text=True,
                          timeout=120, cwd=os.getcwd())
    assert proc.returncode == 130, proc.stderr
    lines = dict(line.split(" ", 1) for line in proc.stdout.splitlines())
    assert float(lines["INTERRUPTED"]) < 3.0  # the hang itself would last forever
    pids = [int(p) for p in lines["PIDS"].split()]
    assert pids and not any(_alive(p) for p in pids)


class _Closable:
    closed: list[int] = []

    def __init__(self, n: int) -> None:
        self.n = n

    def __call__(self, x):
        return {"fitness": float(self.n)}

    def close(self) -> None:
        _Closable.closed.append(self.n)


@dataclass(frozen=True)
class _ClosableSpec:
    n: int

    def load(self):
        return _Closable(self.n)


def test_evicted_and_cleared_objects_are_closed(monkeypatch):
    monkeypatch.setattr(processes, "_LOADED", type(processes._LOADED)())
    _Closable.closed = []
    for n in range(processes.MAX_LOADED_SPECS + 2):
        run_task(_ClosableSpec(n), [0.0])
    assert _Closable.closed == [0, 1]  # least recently used first, closed on eviction
    processes.clear_loaded()
    assert sorted(_Closable.closed) == list(range(processes.MAX_LOADED_SPECS + 2))
    space = SearchSpace((Parameter("a", 0, 1, 0),))
    _Closable.closed = []
    obj = VectorSpec(_ClosableSpec(7), space).load()
    assert obj([0.5]) == {"fitness": 7.0}
    # what a VectorSpec wraps is the cache's (other specs on it share it): closed by the
    # cache, when it drops it or at the worker's exit, not with the VectorSpec's object
    assert processes.loaded_object(_ClosableSpec(7)) is processes._LOADED[_ClosableSpec(7)]
    assert _Closable.closed == []
    processes.clear_loaded()
    assert _Closable.closed == [7]


# --- dask: what is shipped, and where the worker's spec then points ----------------------


def test_spec_paths_and_relocation_cover_every_file_of_an_evaluation_setup(tmp_path):
    """The FMUs, the platform mapping, the OMCT criteria and every trace (and its import
    mapping) are found; relocated, the setup names the new paths, stays consistent (the
    first trace is trace_path) and keeps what it does not relocate."""
    from mcatune.evaluation.evaluate import EvaluationSetup
    from mcatune.evaluation.trace_specs import TraceSpec
    from mcatune.tuning.dask_executor import relocate_spec, spec_paths

    a, b = tmp_path / "a.csv", tmp_path / "b.txt"
    traces = (TraceSpec(a, weight=2.0), TraceSpec(b, mapping=tmp_path / "imp.toml"))
    setup = EvaluationSetup(tmp_path / "w.fmu", tmp_path / "p.fmu", a,
                            platform_mapping=tmp_path / "map.toml", traces=traces,
                            omct_criteria=tmp_path / "crit.toml")
    spec = VectorSpec(setup, SearchSpace((Parameter("x", 0, 1, 0),)))
    names = ["w.fmu", "p.fmu", "a.csv", "map.toml", "crit.toml", "b.txt", "imp.toml"]
    assert sorted(spec_paths(spec)) == sorted(str(tmp_path / n) for n in names)
    where = {str(tmp_path / n): f"/elsewhere/{k}/{n}" for k, n in enumerate(names)}
    moved = relocate_spec(spec, where)
    assert sorted(spec_paths(moved)) == sorted(where.values())
    m = moved.inner
    assert m.washout_fmu == Path("/elsewhere/0/w.fmu") and isinstance(m.washout_fmu, Path)
    assert m.trace_path == m.traces[0].path == Path("/elsewhere/2/a.csv")
    assert [t.label for t in m.traces] == [t.label for t in setup.traces]
    assert m.traces[0].weight == 2.0 and m.traces[1].mapping == Path("/elsewhere/6/imp.toml")
    assert m.fitness is setup.fitness and moved.space is spec.space
    assert relocate_spec(spec, {}) is spec  # nothing to move: the same object
    assert hash(moved) != hash(spec) and moved == relocate_spec(spec, where)


def test_dask_only_options_are_refused_elsewhere():
    with pytest.raises(ConfigError, match="ship_files is only for the dask executor"):
        executor_from_config("process", ship_files=False)
    with pytest.raises(ConfigError, match="allowed_failures is only for the dask executor"):
        executor_from_config("serial", allowed_failures=2)
    with pytest.raises(ConfigError, match="allow_remote_plain is only for the dask executor"):
        executor_from_config("process", allow_remote_plain=True)
    with pytest.raises(ConfigError, match="allowed_failures must be an integer >= 0"):
        DaskExecutor("tcp://127.0.0.1:1", allowed_failures=-1)
    with pytest.raises(ConfigError, match="no_workers_timeout_s must be a positive number"):
        DaskExecutor("tcp://127.0.0.1:1", no_workers_timeout_s=0)


# --- the coordinator's own cost: what travels per task, and that results stay the same ---

PICKLED = {"n": 0}


@dataclass(frozen=True)
class _PickleCountingSpec(AnalyticSpec):
    """AnalyticSpec that counts how often it is pickled (in this process)."""

    def __getstate__(self):
        PICKLED["n"] += 1
        return dict(self.__dict__)


@pytest.mark.slow
def test_each_spec_travels_to_a_worker_once_and_an_evicted_one_is_loaded_again(tmp_path):
    """Tasks after a worker's first carry a token, not the pickled spec; a worker that
    dropped a spec (more than MAX_LOADED_SPECS in use) loads it again, and every result is
    the one of its own spec (told apart by the file each one reads)."""
    PICKLED["n"] = 0
    spec = _PickleCountingSpec("rosenbrock")
    with ProcessExecutor(n_workers=2) as ex:
        first = ex.map(spec, X)
        again = ex.map(spec, X)
        assert [r.value["fitness"] for r in first + again] == EXPECTED * 2
        # one pickling to look for __main__ in it, one per worker: not one per task
        assert PICKLED["n"] == 1 + ex.workers_started == 3
    files = []
    for k in range(processes.MAX_LOADED_SPECS + 2):
        files.append(tmp_path / f"data{k}.txt")
        files[-1].write_text(f"spec {k}\n")
    specs = [AnalyticSpec("sphere", data_file=f) for f in files]
    loads: dict[int, list[int]] = defaultdict(list)
    with SerialExecutor() as ex:
        for order in (range(len(specs)), range(len(specs)), [5, 5, 0, 5]):
            for k in order:
                (r,) = ex.map(specs[k], X[k : k + 1])
                assert r.value["fitness"] == sphere(X[k])
                assert r.value["data_path"] == str(files[k].resolve())  # its own spec
                loads[k].append(r.value["load"])
    n = len(specs)
    # round robin over more specs than a worker keeps: each use a fresh load
    assert [loads[k][:2] for k in range(n)] == [[k + 1, n + k + 1] for k in range(n)]
    # the four last used are kept: 5 is not loaded again, before or after 0 (dropped) is
    assert loads[5][2] == loads[5][3] == loads[5][1] and loads[0][2] == 2 * n + 1


def test_plain_tables_are_the_frame_value_for_value():
    import pandas as pd

    table = pd.DataFrame({"NPC": [1.1, np.nan, 1.0 / 3.0], "AAS": [np.inf, 2.5, -0.0]},
                         index=["f_x", "f_y", "w_z"])
    plain = executors.plain_table(table)
    np.testing.assert_equal(plain, table.to_dict(orient="index"))  # NaN equal to NaN
    assert list(plain) == ["f_x", "f_y", "w_z"] and list(plain["f_y"]) == ["NPC", "AAS"]
    assert all(type(v) is float for row in plain.values() for v in row.values())
    assert math.copysign(1.0, plain["w_z"]["AAS"]) == -1.0
    words = pd.DataFrame({"a": ["x"]})
    assert executors.plain_table(words) is words  # not numbers: left a frame
    assert executors.plain_table(1.5) == 1.5 and executors.plain_table(None) is None


@pytest.mark.slow
def test_a_tuning_through_workers_records_what_direct_evaluation_gives_bit_for_bit(tmp_path):
    """The paper's GA on the lap (3-DoF rig, 8 genes, 60 evaluations) through two isolated
    workers and the records, against the same GA calling the evaluator in this process and
    reading its full result (the indicator DataFrame, the WorkspaceUse): the same history,
    best vector and fitness, and each recorded row's figures equal, bit for bit, to those
    of the direct evaluation of its vector."""
    from mcatune.runs.tune import KEEP, prepare
    from mcatune.runs.tune_config import TuneConfig
    from mcatune.tuning.objective import batch_objective, columns_of
    from mcatune.tuning.optimizers import Budget, make_optimizer, minimize
    from mcatune.tuning.record_file import read_evaluations
    from mcatune.tuning.records import SearchRecord

    root = Path(__file__).resolve().parents[1]
    setup, space = prepare(TuneConfig.from_toml(root / "benchmarks/problems/lap_p8.toml"))
    full = VectorSpec(setup, space, keep=None).load()
    direct_columns: dict[tuple[float, ...], dict[str, float]] = {}

    def direct(X):
        out = []
        for x in X:
            result = full(x)
            direct_columns[tuple(map(float, x))] = columns_of(TaskResult(result, 0.0, "here"))
            out.append(result.fitness)
        return out

    budget = Budget(max_evaluations=60)
    reference = minimize(direct, make_optimizer("ga", space.lower, space.upper, seed=4), budget)
    with ProcessExecutor(n_workers=2) as ex, SearchRecord.create(
            tmp_path / "ga", "", space, optimizer="ga", seed=4) as rec:
        got = minimize(batch_objective(rec, ex, VectorSpec(setup, space, KEEP)),
                       make_optimizer("ga", space.lower, space.upper, seed=4), budget)
        rec.finish(got)
        rows = list(rec.evaluations)
    assert got.history == reference.history and got.f == reference.f
    assert np.array_equal(got.x, reference.x)
    assert len(rows) == len(direct_columns) and all(r.worker for r in rows)
    for r in rows:
        want = direct_columns[r.x]
        assert list(r.indicators) == list(want)  # same columns, same order
        np.testing.assert_equal(r.indicators, want)  # bit for bit (NaN equal to NaN)
    assert read_evaluations(tmp_path / "ga")["fitness"].min() == reference.f


@dataclass(frozen=True)
class _ModulesSpec:
    """A task that reports which of some modules its worker process has imported."""

    names: tuple[str, ...] = ("pandas", "pyarrow")

    def load(self):
        import sys

        return lambda x: {"fitness": 0.0, "imported": [n for n in self.names if n in sys.modules]}


@pytest.mark.slow
def test_a_tuning_worker_never_imports_pandas_and_sends_the_frames_figures():
    """The demo's evaluations and its final re-runs in a real worker process: pandas (and
    pyarrow, 0.38 s of CPU to import, docs/speed.md) are not in that worker's sys.modules
    afterwards; the indicator cells it sent back are those of the DataFrame the same
    evaluation gives here, bit for bit, and the re-run's full result reads as that frame."""
    from mcatune.runs.re_evaluation import BASELINE, TUNED, ReEvaluation
    from mcatune.runs.tune import KEEP, prepare
    from mcatune.runs.tune_config import TuneConfig

    root = Path(__file__).resolve().parents[1]
    setup, space = prepare(TuneConfig.from_toml(root / "benchmarks/problems/demo_cmaes150.toml"))
    rng = np.random.default_rng(2)
    X = space.lower + rng.random((3, space.dim)) * (space.upper - space.lower)
    full = VectorSpec(setup, space, keep=None).load()  # here, with pandas
    params = space.to_params(X[0])
    with SerialExecutor() as ex:
        got = ex.map(VectorSpec(setup, space, KEEP), X)
        rerun, baseline = ex.map(ReEvaluation.of(setup, params, params, baseline=True),
                                 [[TUNED], [BASELINE]])
        (probe,) = ex.map(_ModulesSpec(), [[0.0]])
    assert probe.error is None and probe.value["imported"] == []
    assert baseline.error is None and baseline.value["baseline"] is not None
    for x, r in zip(X, got, strict=True):
        here = full(x)
        assert r.error is None and r.value["fitness"] == here.fitness
        assert r.value["indicators"] == here.indicators.to_dict(orient="index")
    result = rerun.value["result"]
    assert result.fitness == full(X[0]).fitness
    assert result.indicators.equals(full(X[0]).indicators)
