"""A crashing, hanging or failing platform FMU never takes a run down (issue 14, phase 1).

The broken FMUs are built here (``tests/faulty_fmu``): our hexapod's modelDescription and
model sources, recompiled with an ``fmi2DoStep`` that segfaults, busy-loops or returns
fmi2Error after N steps in the process or while the commanded surge exceeds 0.15 m; or a
binary that is garbage, for another CPU, lacks fmi2DoStep or is missing; or a corrupt
zip member; or XML edits. The evaluations go through the real ``Evaluator`` and
``VectorSpec`` with the washout FMU, and through each executor.
"""

from __future__ import annotations

import gc
import os
import signal
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from faulty_fmu import build_faulty_fmu

from mcatune.builder import ensure_fmu
from mcatune.conventions import G
from mcatune.errors import FmuError
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.evaluation.missing_cues import MissingCueSpec
from mcatune.fmu import processes
from mcatune.fmu.instance import (
    FmuInstance,
    extraction_folders,
    pid_alive,
    remove_dead_process_folders,
)
from mcatune.fmu.parameters import Parameter
from mcatune.fmu.processes import loaded_object
from mcatune.signals.traces import save_trace, trace_from_arrays
from mcatune.tuning.executor_config import executor_from_config
from mcatune.tuning.executors import VectorSpec
from mcatune.tuning.space import SearchSpace

STEPS = 300  # trace steps per evaluation
SURGE_LIMIT_M = 0.15  # the parameter-dependent faults fire while |cmd_y| > this
SPACE = SearchSpace((Parameter("ta_scale_y", 0.0, 1.0, 0.5),))
X = np.array([[0.0], [0.75], [0.1], [1.0], [0.25], [0.5]])  # surge gains
SAFE = np.array([[0.0], [0.1], [0.25]])


@pytest.fixture(scope="session")
def trace_path(tmp_path_factory) -> Path:
    """3 s of surge (forward specific force) with some sway and yaw."""
    t = np.arange(STEPS + 1) * 0.01
    ramp = np.clip(t, 0, 1)
    motion = np.zeros((len(t), 6))
    motion[:, 0] = 1.0 * ramp * np.sin(1.3 * t)
    motion[:, 1] = 3.0 * ramp * np.sin(1.5 * t)
    motion[:, 2] = G
    motion[:, 5] = 0.2 * ramp * np.sin(0.5 * t)
    path = tmp_path_factory.mktemp("trace") / "surge.csv"
    save_trace(trace_from_arrays(t, motion, "surge"), path)
    return path


@pytest.fixture(scope="session")
def washout(tmp_path_factory) -> Path:
    """A copy of our washout FMU, taken once (the exporter may rebuild fmus/ meanwhile)."""
    import shutil

    copy = tmp_path_factory.mktemp("washout") / "ClassicalWashout.fmu"
    shutil.copy(ensure_fmu("MCATune.ClassicalWashout"), copy)
    return copy


FAULTY = {
    "faithful": dict(kind="faithful"),
    "crash_after": dict(kind="crash", after_steps=int(2.5 * STEPS)),  # 3rd run in a process
    "crash_surge": dict(kind="crash", input_name="cmd_y", input_above=SURGE_LIMIT_M),
    "hang_after": dict(kind="hang", after_steps=int(2.5 * STEPS)),
    "hang_surge": dict(kind="hang", input_name="cmd_y", input_above=SURGE_LIMIT_M),
    "error": dict(kind="error"),
}
for _kind in ("no_dostep", "garbage_so", "foreign_arch", "no_binary", "corrupt_member",
              "bad_crc_member", "not_a_zip"):
    FAULTY[_kind] = dict(kind=_kind)


@pytest.fixture(scope="session")
def original(tmp_path_factory) -> Path:
    """A copy of our hexapod FMU, taken once: every broken FMU of the session is made from
    it (the exporter may rebuild fmus/ meanwhile)."""
    import shutil

    copy = tmp_path_factory.mktemp("original") / "Hexapod6DOF.fmu"
    shutil.copy(ensure_fmu("MCAPlatforms.Hexapod6DOF"), copy)
    return copy


@pytest.fixture(scope="session")
def faulty(tmp_path_factory, original):
    """``faulty(name)``: the broken FMU ``name`` of :data:`FAULTY`, built on first use."""
    folder = tmp_path_factory.mktemp("faulty")
    built: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name not in built:
            built[name] = build_faulty_fmu(folder / f"{name}.fmu", **FAULTY[name],
                                           source=original)
        return built[name]

    return get


NO_REFERENCE = MissingCueSpec(reference="none")
"""The fault tests' missing-cue rule: no reference run. With one (the default: the
hand-scaled baseline, found by a bisection and simulated at an evaluator's first
evaluation) a worker runs the platform with other sets than the one it was sent: the
surge-dependent faults would fire in every worker (the defaults command 0.17 m of surge),
and the faults counted in steps per process would come an evaluation early."""


def _setup(washout, platform, trace_path, **options) -> EvaluationSetup:
    return EvaluationSetup(washout, platform, trace_path, missing_cues=NO_REFERENCE, **options)


def _spec(washout, platform, trace_path) -> VectorSpec:
    return VectorSpec(_setup(washout, platform, trace_path), SPACE)


@pytest.fixture(scope="session")
def reference(washout, faulty, trace_path):
    """Per surge gain of X: the faithful fitness and the peak commanded surge."""
    with Evaluator(_setup(washout, faulty("faithful"), trace_path)) as ev:
        results = [ev.evaluate(SPACE.to_params(x)) for x in X]
    peaks = [float(np.max(np.abs(r.commanded_pose[:-1, 1]))) for r in results]
    return {"fitness": [r.fitness for r in results], "surge_peak_m": peaks}


def _pid(result) -> int:
    return int(result.worker.rsplit(":", 1)[1])


@pytest.fixture(scope="module")
def dask_executor():
    ex = executor_from_config("dask", n_workers=2, timeout_s=4.0)
    yield ex
    ex.close()


def _executor(kind, request, **options):
    """A fresh local executor, or the module's dask cluster (fixed 4 s timeout)."""
    if kind == "dask":
        return _Borrowed(request.getfixturevalue("dask_executor"))
    return executor_from_config(kind, n_workers=2, **options)


class _Borrowed:
    """The shared dask executor in a ``with`` that does not close it."""

    def __init__(self, ex):
        self.ex = ex

    def __enter__(self):
        return self.ex

    def __exit__(self, *exc):
        return None


# --- the broken FMUs are what they claim -----------------------------------------------


@pytest.mark.slow
def test_the_faithful_copy_matches_the_original_bit_for_bit(washout, faulty, trace_path,
                                                            reference, original):
    with Evaluator(_setup(washout, original, trace_path)) as ev:
        fitness = [ev.evaluate(SPACE.to_params(x)).fitness for x in X]
    assert fitness == reference["fitness"]
    crash = [p > SURGE_LIMIT_M for p in reference["surge_peak_m"]]
    assert crash == [False, True, False, True, False, True]  # both kinds in X...
    assert min(abs(p - SURGE_LIMIT_M) for p in reference["surge_peak_m"]) > 0.03  # ...clearly


# --- crashes ---------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["serial", "process", "dask"])
def test_a_parameter_dependent_crash_fails_exactly_those_sets(kind, request, washout, faulty,
                                                              trace_path, reference):
    spec = _spec(washout, faulty("crash_surge"), trace_path)
    with _executor(kind, request) as ex:
        results = ex.map(spec, X)
        expected_crash = [p > SURGE_LIMIT_M for p in reference["surge_peak_m"]]
        for r, crash, fitness in zip(results, expected_crash, reference["fitness"], strict=True):
            if crash:
                assert (r.value, r.error, r.failure) == (None, "worker crashed with SIGSEGV",
                                                         "crash")
            else:
                assert r.error is None and r.value["fitness"] == fitness  # bit for bit
        again = ex.map(spec, SAFE)  # the executor goes on with the next batch
        assert [r.value["fitness"] for r in again] == [reference["fitness"][i] for i in (0, 2, 4)]
    crashed = {_pid(r) for r in results if r.error}
    assert not any(pid_alive(p) for p in crashed)
    assert not any(extraction_folders(p) for p in crashed)  # their FMU folders are gone


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["serial", "process", "dask"])
def test_a_crash_after_n_steps_fails_that_task_and_the_run_goes_on(kind, request, washout,
                                                                   faulty, trace_path,
                                                                   reference):
    """The FMU segfaults in its process's 751st step: the 3rd evaluation of each worker.

    Per worker process: at most two successes, at most one crash (it is its last task),
    and a process that crashed had made its two successes. In the order of the rows for
    the local executors (they send rows in order and do not retry), not for dask: it runs
    a crashed row once more, on the other dask worker, whose process may have evaluated
    later rows by then (its crash then comes before its successes in row order; under
    load the scheduler also puts a row on a busy worker now and then)."""
    spec = _spec(washout, faulty("crash_after"), trace_path)
    safe = np.zeros((6, 1))
    ref = reference["fitness"][0]
    with _executor(kind, request) as ex:
        results = ex.map(spec, safe)
        again = ex.map(spec, safe[:1])  # the next batch runs
        started = getattr(ex, "workers_started", None)
    assert again[0].error is None or again[0].error == "worker crashed with SIGSEGV"
    per_worker = defaultdict(list)
    for r in results:
        per_worker[_pid(r)].append(r.error)
        assert (r.error is None and r.value["fitness"] == ref) or \
            r.error == "worker crashed with SIGSEGV"
    for errors in per_worker.values():
        crashes = len(errors) - errors.count(None)
        assert crashes <= 1 and errors.count(None) == (2 if crashes else errors.count(None))
        assert errors.count(None) <= 2
    if kind != "dask":
        assert all(e is not None for errors in per_worker.values() for e in errors[2:])
    if kind == "serial":
        assert [r.error is None for r in results] == [True, True, False, True, True, False]
    if started is not None:  # each crashed worker was replaced by a new one
        assert started >= len(per_worker)


# --- hangs -----------------------------------------------------------------------------


@pytest.mark.slow
def test_a_hang_times_out_by_the_default_derived_from_the_first_evaluations(
        washout, faulty, trace_path, reference):
    """Two quick evaluations set the limit (the 10 s floor, or 20x their median on a machine
    so loaded that they took over 0.5 s); the third hangs and is stopped at that limit."""
    import statistics

    spec = _spec(washout, faulty("hang_after"), trace_path)
    with executor_from_config("serial") as ex:
        results = ex.map(spec, np.zeros((4, 1)))
    limit = max(processes.TIMEOUT_FLOOR_S, processes.TIMEOUT_MEDIAN_FACTOR
                * statistics.median([results[0].wall_time_s, results[1].wall_time_s]))
    assert [r.error for r in results] == [None, None, f"timed out after {limit:.1f} s", None]
    assert limit <= results[2].wall_time_s < limit + 5.0
    assert results[3].value["fitness"] == reference["fitness"][0]
    assert _pid(results[3]) != _pid(results[2])  # replaced
    assert not pid_alive(_pid(results[2]))


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["process", "dask"])
def test_a_parameter_dependent_hang_times_out_and_the_others_complete(
        kind, request, washout, faulty, trace_path, reference):
    spec = _spec(washout, faulty("hang_surge"), trace_path)
    with _executor(kind, request, timeout_s=4.0) as ex:
        results = ex.map(spec, X)
        again = ex.map(spec, SAFE)
    hang = [p > SURGE_LIMIT_M for p in reference["surge_peak_m"]]
    for r, hung, fitness in zip(results, hang, reference["fitness"], strict=True):
        if hung:
            assert (r.error, r.failure) == ("timed out after 4.0 s", "timeout")
            assert 4.0 <= r.wall_time_s < 9.0
        else:
            assert r.error is None and r.value["fitness"] == fitness
    assert [r.value["fitness"] for r in again] == [reference["fitness"][i] for i in (0, 2, 4)]
    assert not any(pid_alive(_pid(r)) for r in results if r.error)  # killed, not spinning


# --- FMU errors --------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["serial", "process", "dask"])
def test_fmi2error_on_every_step_fails_every_task_without_an_exception(
        kind, request, washout, faulty, trace_path):
    spec = _spec(washout, faulty("error"), trace_path)
    with _executor(kind, request) as ex:
        results = ex.map(spec, X)
        if kind != "dask":
            assert ex.workers_started <= 2  # nothing crashed: no worker replaced
    assert {r.error for r in results} == {"FmuError: co-simulation failed in error.fmu at "
                                          "t = 0 s"}
    assert {r.failure for r in results} == {"error"}
    assert all(r.value is None for r in results)


@pytest.mark.slow
def test_a_failing_step_through_the_instance_is_an_fmu_error(faulty):
    with FmuInstance(faulty("error")) as inst:
        inst.reset_and_initialize()
        with pytest.raises(FmuError) as info:
            inst.do_step(0.0, 0.01)
    assert str(info.value) == ("error.fmu: fmi2DoStep failed at t = 0 s (fmi2DoStep failed "
                               "with status 3 (error).)")


# --- Ctrl-C ------------------------------------------------------------------------------

_INTERRUPT_SCRIPT = """
import os, signal, sys, threading, time
from pathlib import Path
from mcatune.evaluation.evaluate import EvaluationSetup
from mcatune.evaluation.missing_cues import MissingCueSpec
from mcatune.fmu.parameters import Parameter
from mcatune.tuning.executor_config import executor_from_config
from mcatune.tuning.executors import VectorSpec
from mcatune.tuning.space import SearchSpace

if __name__ == "__main__":
    kind, washout, platform, trace = sys.argv[1:5]
    space = SearchSpace((Parameter("ta_scale_y", 0.0, 1.0, 0.5),))
    spec = VectorSpec(EvaluationSetup(Path(washout), Path(platform), Path(trace),
                                      missing_cues=MissingCueSpec(reference="none")), space)
    ex = executor_from_config(kind, n_workers=2)
    warm = ex.map(spec, [[0.0], [0.1]])
    assert all(r.error is None for r in warm), warm
    print("PIDS", *{r.worker.rsplit(":", 1)[1] for r in warm}, flush=True)
    threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT)).start()
    t0 = time.monotonic()
    try:
        ex.map(spec, [[1.0], [0.75], [1.0]])  # every one hangs; no timeout for 300 s
    except KeyboardInterrupt:
        ex.close()
        print("INTERRUPTED", time.monotonic() - t0 - 1.0, flush=True)
        sys.exit(130)
"""


@pytest.mark.slow
@pytest.mark.parametrize("kind, within_s", [("serial", 3.0), ("process", 3.0), ("dask", 15.0)])
def test_ctrl_c_during_a_hung_fmu_returns_within_seconds_and_leaves_no_worker(
        kind, within_s, tmp_path, washout, faulty, trace_path):
    script = tmp_path / "interrupt.py"
    script.write_text(_INTERRUPT_SCRIPT)
    args = [sys.executable, str(script), kind, str(washout), str(faulty("hang_surge")),
            str(trace_path)]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 130, proc.stderr[-2000:]
    lines = dict(line.split(" ", 1) for line in proc.stdout.splitlines() if " " in line)
    assert float(lines["INTERRUPTED"]) < within_s  # from the Ctrl-C to the exit code
    pids = [int(p) for p in lines["PIDS"].split()]
    # a worker whose coordinator is gone exits on its own within ~0.5 s (dask's isolated
    # evaluation processes learn it only when their dask worker dies): allow 5 s
    deadline = time.monotonic() + 5.0
    while any(pid_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert pids and not any(pid_alive(p) for p in pids)
    assert not any(extraction_folders(p) for p in pids)


# --- temp folders --------------------------------------------------------------------------


@pytest.mark.slow
def test_temp_folders_do_not_accumulate_over_crashes_and_hangs(washout, faulty, trace_path):
    """Counted per worker pid (other processes on this machine may extract FMUs too)."""
    seen: set[int] = set()
    with executor_from_config("process", n_workers=2, timeout_s=3.0) as ex:
        for name in ("crash_surge", "hang_surge", "crash_surge"):
            results = ex.map(_spec(washout, faulty(name), trace_path), X)
            dead = {_pid(r) for r in results if r.error}
            assert len(dead) == 3 and not any(extraction_folders(p) for p in dead)
            seen |= {_pid(r) for r in results}
        live = ex.worker_pids
        assert all(len(extraction_folders(p)) == 2 for p in live)  # washout + platform
        seen |= set(live)
    assert len(seen) >= 9 and not any(extraction_folders(p) for p in seen)


@pytest.mark.slow
def test_folders_are_removed_on_close_garbage_collection_and_exit(faulty, tmp_path):
    fmu = faulty("faithful")
    inst = FmuInstance(fmu)
    folder = inst.folder
    assert folder.is_dir() and folder.name.startswith(f"mcatune-fmu-{os.getpid()}-")
    inst.close()
    assert not folder.exists() and inst.closed
    inst = FmuInstance(fmu)
    folder = inst.folder
    del inst
    gc.collect()
    assert not folder.exists()
    code = ("import sys; from mcatune.fmu.instance import FmuInstance; "
            "inst = FmuInstance(sys.argv[1]); print(inst.folder)")  # exits without close
    out = subprocess.run([sys.executable, "-c", code, str(fmu)], capture_output=True,
                         text=True, check=True).stdout.strip()
    assert out and not Path(out).exists()


def test_a_killed_process_leaves_a_folder_that_the_next_start_removes(faulty):
    fmu = faulty("faithful")
    code = ("import os, signal, sys; from mcatune.fmu.instance import FmuInstance; "
            "inst = FmuInstance(sys.argv[1]); print(inst.folder, flush=True); "
            "os.kill(os.getpid(), signal.SIGKILL)")
    proc = subprocess.run([sys.executable, "-c", code, str(fmu)], capture_output=True,
                          text=True)
    assert proc.returncode == -signal.SIGKILL
    left = Path(proc.stdout.strip())
    assert left.is_dir()  # a killed process cannot clean up...
    code = ("import sys; from mcatune.fmu.instance import FmuInstance; "
            "FmuInstance(sys.argv[1]).close()")
    subprocess.run([sys.executable, "-c", code, str(fmu)], check=True)
    assert not left.exists()  # ...the next process's first FMU does


def test_only_the_folders_of_dead_processes_are_swept():
    import tempfile

    gone = subprocess.Popen(["true"])
    gone.wait()
    dead = Path(tempfile.mkdtemp(prefix=f"mcatune-fmu-{gone.pid}-"))
    ours = Path(tempfile.mkdtemp(prefix=f"mcatune-fmu-{os.getpid()}-"))
    try:
        assert remove_dead_process_folders() >= 1
        assert not dead.exists() and ours.is_dir()
    finally:
        ours.rmdir()


def test_evicted_evaluators_close_their_fmus(monkeypatch, washout, faulty, trace_path):
    monkeypatch.setattr(processes, "_LOADED", type(processes._LOADED)())
    mine = set(extraction_folders(os.getpid()))
    n = processes.MAX_LOADED_SPECS + 2
    for k in range(n):  # specs that differ only in the head offset
        setup = _setup(washout, faulty("faithful"), trace_path,
                       head_offset_m=(0.0, 0.0, 0.1 * k))
        loaded_object(VectorSpec(setup, SPACE))
    assert len(set(extraction_folders(os.getpid())) - mine) == 2 * processes.MAX_LOADED_SPECS
    processes.clear_loaded()
    assert set(extraction_folders(os.getpid())) - mine == set()


# --- broken binaries and XML ----------------------------------------------------------------

LOAD_ERRORS = {
    "no_dostep": "binaries/linux64/Hexapod6DOF.so lacks the FMI function fmi2DoStep",
    "garbage_so": "cannot load binaries/linux64/Hexapod6DOF.so (invalid ELF header)",
    "foreign_arch": "cannot load binaries/linux64/Hexapod6DOF.so (built for ",
    "no_binary": "no binary for this platform (binaries/linux64/Hexapod6DOF.so missing; it "
                 "has binaries for win64)",
    "corrupt_member": "cannot extract the FMU (Error -3 while decompressing data: invalid "
                      "block type)",
    "bad_crc_member": "cannot extract the FMU (Bad CRC-32 for file "
                      "'binaries/linux64/Hexapod6DOF.so')",
    "not_a_zip": "not a readable FMU (File is not a zip file)",
}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(LOAD_ERRORS))
def test_a_broken_binary_or_zip_is_a_one_line_fmu_error(name, faulty):
    fmu = faulty(name)
    cwd, mine = os.getcwd(), set(extraction_folders(os.getpid()))
    with pytest.raises(FmuError) as info:
        FmuInstance(fmu)
    message = str(info.value)
    assert message.startswith(f"{fmu}: {LOAD_ERRORS[name]}") and "\n" not in message
    assert os.getcwd() == cwd  # fmpy leaves the library folder as cwd when dlopen fails
    assert set(extraction_folders(os.getpid())) == mine  # nothing left behind


@pytest.mark.slow
@pytest.mark.parametrize("name", ["garbage_so", "corrupt_member"])
def test_a_broken_platform_stops_a_batch_with_that_error_not_a_crash(name, washout, faulty,
                                                                     trace_path):
    """Loading fails the same way for every parameter set: the coordinator gets the
    worker's FmuError (one line), not a failed result per task."""
    with executor_from_config("serial") as ex, pytest.raises(FmuError) as info:
        ex.map(_spec(washout, faulty(name), trace_path), X)
    assert str(info.value).startswith(f"{faulty(name)}: {LOAD_ERRORS[name]}")


XML_EDITS = {
    "renamed output": ({'name="y" valueReference="58"': 'name="surge" valueReference="58"'},
                       "has no y (output)"),
    "input made an output": ({
        'causality="input" variability="continuous">\n      <Real unit="m" start="0.0"/>\n'
        '    </ScalarVariable>\n    <ScalarVariable name="cmd_z"':
        'causality="output" variability="continuous">\n      <Real unit="m"/>\n'
        '    </ScalarVariable>\n    <ScalarVariable name="cmd_z"'}, "has no cmd_y (input)"),
    "unit mm": ({
        'surge (Y, forward), relative to neutral" causality="input" variability="continuous">'
        '\n      <Real unit="m"':
        'surge (Y, forward), relative to neutral" causality="input" variability="continuous">'
        '\n      <Real unit="mm"', '<Unit name="m"/>': '<Unit name="m"/>\n    <Unit name="mm"/>'},
        "cmd_y -> 'cmd_y': the FMU's unit is mm"),
}


@pytest.mark.parametrize("edit", list(XML_EDITS))
def test_xml_edits_of_names_causality_and_units_are_contract_errors(edit, tmp_path, washout,
                                                                    trace_path, original):
    replace, expected = XML_EDITS[edit]
    fmu = build_faulty_fmu(tmp_path / "edited.fmu", "original", xml_replace=replace,
                           source=original)
    with pytest.raises(FmuError) as info:
        Evaluator(_setup(washout, fmu, trace_path))
    assert str(fmu) in str(info.value) and expected in str(info.value)
