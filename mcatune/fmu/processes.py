"""Run calls in isolated worker processes: our process pool, with per-task time limits and
crash reporting.

A task is ``run_task(spec, x)``. ``spec`` is a small picklable, hashable (frozen
dataclass) description of a costly worker-side object, e.g. "the washout and platform
FMUs with this trace and these indicator settings"; ``spec.load()`` builds it (loads
the FMUs) and returns a callable ``obj(x) -> value``. Each worker process keeps the
objects it loaded in a module-level cache keyed by ``spec``, so the FMUs load once per
worker process, not once per evaluation; an object dropped from the cache, or still
there when the worker exits, is closed (``obj.close()`` when it has one). ``run_task``
lives in this importable module because dask pickles functions defined in ``__main__``
by value and ctypes handles cannot be pickled (docs/running-fmus.md).

This module sits in the fmu layer so that every stage that runs an FMU can isolate it:
the tuner's executors (:mod:`mcatune.tuning.executors`), ``mcatune simulate``
(:mod:`mcatune.evaluation.isolated`) and ``mcatune inspect`` (:mod:`mcatune.fmu.probe`,
through :func:`run_isolated`).

Isolation. An FMU is native code: it can crash the process (SIGSEGV), hang in
``fmi2DoStep`` or spin at full CPU, and Python can neither catch the first nor
interrupt the second. So a :class:`WorkerPool` sends tasks, one at a time, to worker
processes of its own (fresh interpreters started with ``subprocess``, set up like
multiprocessing's "spawn" children, talking over a socket pair) that it can kill. It
waits on the workers' sockets with a deadline per task
(``multiprocessing.connection.wait``), so:

- a worker that dies (a signal, an exit) during an evaluation is reaped and replaced;
  its task returns a failed :class:`TaskResult` ("worker crashed with SIGSEGV") while
  the other tasks of the batch go on;
- an evaluation still running at its deadline is killed (SIGKILL to the worker's process
  group) and replaced; its task returns "timed out after 12.0 s";
- KeyboardInterrupt (Ctrl-C) or any other exception in the coordinator kills the busy
  workers at once and propagates: Ctrl-C returns within a second whatever the FMU does.
  Workers ignore SIGINT (they are in their own session, so a terminal's Ctrl-C does not
  reach them anyway) and end themselves when their coordinator is gone (a watchdog
  thread checks the parent pid twice a second: a coordinator killed with SIGKILL leaves
  no worker spinning);
- the FMU extraction folders of a killed worker are removed by its pid
  (:func:`mcatune.fmu.instance.remove_process_folders`).

A crash or a timeout while a worker *loads* a spec (e.g. in ``fmi2Instantiate``) does not
depend on the parameters, so it raises :class:`~mcatune.errors.RunError` instead of
failing every task; the load has its own limit, ``load_timeout_s`` (default 300 s).

Evaluation timeout (``timeout_s``). A fixed number of seconds, or None (the default) for
one derived from the evaluations themselves: ``max(10 s, 20 x the median wall time of the
first 5 successful evaluations of that spec)``; until the first one has succeeded, the
limit is ``first_timeout_s`` (300 s: a slow vendor FMU may take minutes for a long
trace, and nothing is known yet; a caller that knows the trace can pass less). An
evaluation already running when the limit becomes known gets the new limit from its
start. The wall time is measured in the worker, without the load. Ten seconds and twenty
times leave room for a loaded machine (benchmarks/results: the 90-s lap evaluates in 44 ms,
so the floor applies) while a hung evaluation costs seconds, not the run.

A task that fails with a ``McatuneError`` (e.g. an FMU error at a platform
singularity) returns a ``TaskResult`` with ``error`` set and ``value`` None, so one bad
parameter set does not end a run; any other exception in a task (or in loading a spec)
is a bug and is raised again in the coordinator, with the worker's traceback as a note.
``TaskResult.failure`` says which kind of failure it was: ``"error"`` (the model
raised), ``"crash"`` or ``"timeout"``.

Every worker runs its native thread pools (BLAS, OpenMP) with one thread
(:func:`limit_native_threads`): an evaluation is single-threaded work, and n workers
each starting as many BLAS threads as there are cores fight over them (measured on 2
cores: a CMA-ES tuning ran 4x slower per evaluation than serial). A worker is replaced
once its resident memory has grown by ``max_memory_growth_mib`` (default 500 MiB) since
its first evaluation, in case an FMU leaks on reset, and, if set, after
``max_tasks_per_child`` tasks (default: no limit). Not by a count by default: starting a
worker and loading the FMUs takes 1-2 s (measured on the 2 shared cores here), the price
of 30-40 evaluations of the 90-s lap, and our FMUs do not leak
(benchmarks/results/evaluation.json: no growth over 10,000 evaluations).

Overhead of the isolation, measured on the 2 shared cores here: ~0.25 ms per task
(socket round trip and pickling), against 44 ms for an evaluation of the 90-s lap.

Why our own pool and not pebble's ``ProcessPool`` (per-task timeouts, exit codes of
expired workers, ``max_tasks``), measured (benchmarks/pool.py, results/pool.md; 2 shared
cores, load 11): pebble cannot start in a daemonic process (a dask worker under its
nanny: "daemonic processes are not allowed to have children"); it has one timeout per
task fixed at submission (no separate load limit, no limit tightened once derived), no
memory recycling, no parent watch; and its spawn runs the coordinator's main script in
every new worker: 40 demo evaluations on 2 workers from cold 18.6 s against 9.1 s,
replacing a crashed worker 15.8 s against 1.0 s. It queues tasks ahead (0.45 against
0.7-2.6 ms per task, 1-3 % of an evaluation); warm batches are even (2.38 against 2.66 s).

Workers need no special settings under dask (no daemon-process restriction applies: the
isolated processes are not multiprocessing children). Platform: the workers pass a socket
file descriptor to the child process (POSIX only, like the FMUs this project builds).
"""

from __future__ import annotations

import atexit
import os
import signal
import socket
import statistics
import subprocess
import sys
import time
import weakref
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, fields, is_dataclass
from multiprocessing import connection as mp_connection
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from mcatune.errors import ConfigError, McatuneError, RunError


class TaskSpec(Protocol, Hashable):
    """What ``run_task`` needs: picklable, hashable, and able to build the worker object."""

    def load(self) -> Callable[[np.ndarray], Any]: ...


FAILURE_ERROR, FAILURE_CRASH, FAILURE_TIMEOUT = "error", "crash", "timeout"


@dataclass(frozen=True)
class TaskResult:
    """One evaluation: the object's return value, its wall time, where it ran, any error.

    ``error`` is one line ("FmuError: ...", "worker crashed with SIGSEGV", "timed out
    after 12.0 s"); ``failure`` is its kind (``"error"``, ``"crash"``, ``"timeout"``).
    """

    value: Any
    wall_time_s: float
    worker: str
    error: str | None = None
    failure: str | None = None


MAX_LOADED_SPECS = 4
"""Loaded objects a worker keeps (least recently used dropped, and closed, first); a *light*
object (``light = True``: one that holds none of its own, only looks another up here, e.g.
:class:`~mcatune.tuning.executors.VectorSpec`'s) does not count, up to
:data:`MAX_LIGHT_OBJECTS` of them."""
MAX_LIGHT_OBJECTS = 16

_LOADED: OrderedDict[Hashable, Callable[[np.ndarray], Any]] = OrderedDict()
_DROPS = [0]
"""How many loaded objects this process has dropped (a worker's per-token shortcut to its
object holds while this is unchanged)."""


def worker_id(pid: int | None = None) -> str:
    """This process (or process ``pid`` on this host) as ``host:pid``."""
    return f"{socket.gethostname()}:{os.getpid() if pid is None else pid}"


def close_object(obj: Any) -> None:
    """``obj.close()`` when it has one (a loaded object dropped or at exit)."""
    close = getattr(obj, "close", None)
    if callable(close):
        close()


def loaded_object(spec: TaskSpec) -> Callable[[np.ndarray], Any]:
    """The object ``spec.load()`` built in this process, building it the first time."""
    obj = _LOADED.get(spec)
    if obj is None:
        obj = spec.load()
        _LOADED[spec] = obj
        heavy = [k for k, o in _LOADED.items() if not getattr(o, "light", False)]
        light = [k for k in _LOADED if k not in set(heavy)]
        for key in heavy[:max(0, len(heavy) - MAX_LOADED_SPECS)] + light[
                :max(0, len(light) - MAX_LIGHT_OBJECTS)]:  # the least recently used
            _DROPS[0] += 1
            close_object(_LOADED.pop(key))
    else:
        _LOADED.move_to_end(spec)
    return obj


def clear_loaded() -> None:
    """Close and forget the objects loaded in this process."""
    while _LOADED:
        _DROPS[0] += 1
        try:
            close_object(_LOADED.popitem(last=False)[1])
        except Exception:  # a broken FMU may fail to terminate; the rest still closes
            pass


atexit.register(clear_loaded)

NATIVE_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                           "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
"""Environment variables that size native thread pools, set to 1 in every worker."""

_THREAD_LIMITS: list[Any] = []


def limit_native_threads() -> None:
    """One thread per native pool in this (worker) process, whatever the environment.

    threadpoolctl resizes the pools of the libraries already loaded (numpy's BLAS is, by
    the time a spawned worker runs its initialiser); the variables cover libraries
    loaded later, e.g. by an FMU. Idempotent.
    """
    from threadpoolctl import threadpool_limits

    os.environ.update({name: "1" for name in NATIVE_THREAD_VARIABLES})
    if not _THREAD_LIMITS:
        _THREAD_LIMITS.append(threadpool_limits(limits=1))


def _evaluate(obj: Callable[[np.ndarray], Any], x: Sequence[float] | np.ndarray) -> TaskResult:
    start = time.perf_counter()
    try:
        value = obj(np.asarray(x, dtype=float))
    except McatuneError as exc:
        message = " ".join(f"{type(exc).__name__}: {exc}".split())
        return TaskResult(None, time.perf_counter() - start, worker_id(), message,
                          FAILURE_ERROR)
    return TaskResult(value, time.perf_counter() - start, worker_id())


def run_task(spec: TaskSpec, x: Sequence[float] | np.ndarray) -> TaskResult:
    """Evaluate ``x`` with the object ``spec`` describes, loaded once per process (in
    this process: no isolation)."""
    return _evaluate(loaded_object(spec), x)


OnResult = Callable[[int, TaskResult], None]

# --- timeouts ---------------------------------------------------------------------------

TIMEOUT_FLOOR_S = 10.0
TIMEOUT_MEDIAN_FACTOR = 20.0
TIMEOUT_SAMPLES = 5
FIRST_TIMEOUT_S = 300.0
LOAD_TIMEOUT_S = 300.0


class EvaluationTimeout:
    """The per-evaluation time limit: fixed (``timeout_s``), or derived per spec from the
    first successful evaluations (see the module docstring). Keyed by whatever stands for
    the spec: the spec itself (dask), or the small token a local pool gives each spec."""

    def __init__(self, timeout_s: float | None = None, first_timeout_s: float = FIRST_TIMEOUT_S
                 ) -> None:
        for name, value in (("timeout_s", timeout_s), ("first_timeout_s", first_timeout_s)):
            if value is not None and not (float(value) > 0):
                raise ConfigError(f"{name} must be a positive number of seconds, got {value!r}")
        self.timeout_s = None if timeout_s is None else float(timeout_s)
        self.first_timeout_s = float(first_timeout_s)
        self._samples: dict[Hashable, list[float]] = {}

    def limit_s(self, spec: Hashable) -> float:
        """Seconds an evaluation of ``spec`` may take now."""
        if self.timeout_s is not None:
            return self.timeout_s
        samples = self._samples.get(spec)
        if not samples:
            return self.first_timeout_s
        return max(TIMEOUT_FLOOR_S, TIMEOUT_MEDIAN_FACTOR * statistics.median(samples))

    def observe(self, spec: Hashable, result: TaskResult) -> None:
        """Learn from a finished evaluation (successful ones only, the first few)."""
        if result.error is None:
            samples = self._samples.setdefault(spec, [])
            if len(samples) < TIMEOUT_SAMPLES:
                samples.append(float(result.wall_time_s))


# --- worker processes ---------------------------------------------------------------------

_BOOT = """\
import os, sys
from multiprocessing import connection, spawn
fd, parent = int(sys.argv[1]), int(sys.argv[2])
conn = connection.Connection(fd)
try:
    setup = conn.recv()
except (EOFError, OSError):
    sys.exit(0)
preload = setup.pop("mcatune_preload", ())
os.environ["MCATUNE_WORKER_BOOTING"] = "1"
spawn.prepare(setup)
del os.environ["MCATUNE_WORKER_BOOTING"]
from mcatune.fmu.worker_main import import_modules, serve
import_modules(preload)
serve(conn, parent)
sys.stdout.flush(); sys.stderr.flush()
os._exit(0)
"""
"""The child's first code: take the parent's sys.path and cwd (and, when a spec needs
it, its main module) the way multiprocessing's spawn children do, then serve tasks. Once
its loop has closed the loaded objects it leaves without the interpreter's teardown
(``os._exit``; 0.1-0.3 s of freeing modules the coordinator would wait for). A worker
started ahead (:func:`mcatune.fmu.spares.prestart_workers`) first imports the modules it
was given, while its coordinator is still busy with its own start-up. The loop it then
runs is :func:`mcatune.fmu.worker_main.serve`."""


def _remove_folders(pid: int) -> None:
    # lazy: fmpy (0.15 s) is not needed to start a worker, only to clean up after one
    from mcatune.fmu.instance import remove_process_folders

    remove_process_folders(pid)


def _refers_to_main(spec: Any) -> bool:
    """Whether unpickling ``spec`` needs the coordinator's ``__main__`` module (a spec
    class defined in a script): only then does a worker run that script's top level."""
    import pickle

    try:
        return b"__main__" in pickle.dumps(spec)
    except Exception:
        return False


STOP_GRACE_S = 5.0


def _signal_name(returncode: int) -> str:
    if returncode < 0:
        try:
            return signal.Signals(-returncode).name
        except ValueError:
            return f"signal {-returncode}"
    return f"exit code {returncode}"


def _crash_reason(returncode: int) -> str:
    if returncode < 0:
        return f"worker crashed with {_signal_name(returncode)}"
    return f"worker exited with code {returncode}"


def _fmu_files(spec: Any, depth: int = 0) -> list[str]:
    """The FMU file names a spec refers to (for messages), searched through dataclasses."""
    if depth > 3 or not is_dataclass(spec):
        return []
    out: list[str] = []
    for f in fields(spec):
        value = getattr(spec, f.name, None)
        if isinstance(value, (str, Path)) and str(value).endswith(".fmu"):
            out.append(Path(value).name)
        elif is_dataclass(value):
            out += _fmu_files(value, depth + 1)
    return out


def _spec_label(spec: Any) -> str:
    files = _fmu_files(spec)
    return ", ".join(files) if files else type(spec).__name__


class _Worker:
    """One worker process as the coordinator sees it: its socket and current task."""

    def __init__(self, with_main: bool, preload: Sequence[str] = ()) -> None:
        from multiprocessing import Pipe

        if os.environ.get("MCATUNE_WORKER_BOOTING"):
            raise RuntimeError(
                "an mcatune executor was started while a worker imported the main script: "
                "put the script's main code under `if __name__ == \"__main__\":`")
        ours, theirs = Pipe(duplex=True)
        env = {**os.environ, **{name: "1" for name in NATIVE_THREAD_VARIABLES}}
        fd = theirs.fileno()
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _BOOT, str(fd), str(os.getpid())],
            pass_fds=(fd,), env=env, start_new_session=True,
        )
        theirs.close()
        self.conn = ours
        self.pid = self.proc.pid
        try:
            self._setup(with_main, preload)
        except BaseException:  # e.g. Ctrl-C while starting: leave no orphan
            self.kill()
            raise

    def _setup(self, with_main: bool, preload: Sequence[str] = ()) -> None:
        from multiprocessing import spawn

        self.tasks_done = 0
        self.rss_first_mib: float | None = None
        self.rss_mib = 0.0
        self.specs: set[Hashable] = set()
        self.stamps: dict[int, Hashable] = {}  # per token preloaded: its files' state
        self.fingerprint: tuple[str, int, int] | None = None  # a spare's: _fingerprint()
        self.task: int | None = None
        self.spec: Hashable | None = None
        self.running = False
        self.sent_at = self.started_at = 0.0
        self.limit_s = 0.0
        self.deadline = float("inf")
        setup = spawn.get_preparation_data("mcatune-worker")
        setup.pop("authkey", None)  # not needed, and not picklable outside multiprocessing
        if not with_main:
            setup.pop("init_main_from_path", None)
            setup.pop("init_main_from_name", None)
        self.with_main = with_main
        if preload:
            setup["mcatune_preload"] = tuple(preload)
        self.conn.send(setup)

    @property
    def busy(self) -> bool:
        return self.task is not None

    def send(self, task: int, token: int, spec: Hashable, x: np.ndarray,
             load_timeout_s: float, limit_s: float) -> None:
        """Send a task (``spec`` itself only with the first task of its ``token``). If
        this worker has loaded the spec before, the evaluation's clock starts now; else at
        its "started" message, with the load limit until then."""
        self.task, self.spec = task, token
        self.sent_at = time.monotonic()
        self.running = token in self.specs
        if self.running:
            self.started_at, self.limit_s = self.sent_at, limit_s
            self.deadline = self.sent_at + limit_s
        else:
            self.deadline = self.sent_at + load_timeout_s
        self.specs.add(token)
        self.conn.send((token, None if self.running else spec, x))

    def idle(self) -> None:
        self.task, self.spec, self.running, self.deadline = None, None, False, float("inf")

    def kill(self) -> int:
        """SIGKILL the worker's process group, reap it, remove its FMU folders; returns
        the exit code (negative: the signal)."""
        try:
            os.killpg(self.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        return self._reap()

    def stop(self) -> None:
        """Ask the worker to close its objects and exit; kill it if it does not."""
        self.ask_to_stop()
        self.finish_stop(time.monotonic() + STOP_GRACE_S)

    def ask_to_stop(self) -> None:
        """Ask the worker to close its objects and exit (:meth:`finish_stop` waits)."""
        try:
            self.conn.send(None)
        except OSError:
            pass

    def finish_stop(self, deadline: float) -> None:
        """Wait for a worker asked to stop until ``deadline`` (monotonic), then kill it."""
        try:
            self.proc.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
        self.kill()

    def dead_code(self) -> int:
        """The exit code of a worker whose socket closed (killed if it lingers)."""
        try:
            self.proc.wait(STOP_GRACE_S)
        except subprocess.TimeoutExpired:
            pass
        return self.kill()

    def _reap(self) -> int:
        code = self.proc.wait()
        self.conn.close()
        _remove_folders(self.pid)
        return code


_STOPPING: list[_Worker] = []
"""Workers asked to stop whose exit is not waited for yet (:meth:`WorkerPool.stop_later`)."""


def finish_stopping() -> None:
    """Wait for the workers asked to stop by :meth:`WorkerPool.stop_later` (within one
    grace period, then killed): none is left running. Also at this process's exit."""
    deadline = time.monotonic() + STOP_GRACE_S
    while _STOPPING:
        _STOPPING.pop().finish_stop(deadline)


atexit.register(finish_stopping)


def _stop_all(workers: list[_Worker]) -> None:
    """Stop the workers together: each is asked first, then each is waited for (they close
    their FMUs at the same time, not one after the other), within one grace period."""
    for w in workers:
        w.ask_to_stop()
    deadline = time.monotonic() + STOP_GRACE_S
    for w in list(workers):
        w.finish_stop(deadline)
    workers.clear()


# --- workers started ahead -----------------------------------------------------------

_SPARES: list[_Worker] = []
"""Idle workers of this process that belong to no pool yet (:mod:`mcatune.fmu.spares`:
:func:`preload`); the next pool that needs a worker takes one (:meth:`WorkerPool.
_free_worker`), one with the spec already loaded first. Stopped at exit."""
_TOKENS: dict[Hashable, int] = {}
"""Each spec this process has sent to a worker, by the small number that stands for it
with the workers (hashing a spec of nested dataclasses costs ~28 us each time): one
numbering for the process, so a worker keeps its loaded specs when a pool takes it."""
_WITH_MAIN: dict[int, bool] = {}
"""Per token: whether unpickling the spec needs the coordinator's ``__main__``."""


def _token(spec: Hashable) -> int:
    token = _TOKENS.get(spec)
    if token is None:
        token = _TOKENS[spec] = len(_TOKENS)
        _WITH_MAIN[token] = _refers_to_main(spec)
    return token


def _fingerprint() -> tuple[str, int, int]:
    """What a worker takes from its coordinator when it starts (the current folder, the
    environment, ``sys.path``): a spare started under other ones is not taken."""
    return (os.getcwd(), hash(frozenset(os.environ.items())), hash(tuple(sys.path)))


def _drop_unfit_spares() -> None:
    """Stop the spares that died or were started under another folder or environment."""
    now = _fingerprint()
    for w in list(_SPARES):
        if w.proc.poll() is not None or w.fingerprint != now:
            _SPARES.remove(w)
            w.kill()


def _take_spare(token: int) -> _Worker | None:
    """A live spare worker for ``token`` (one that has it loaded first), or None."""
    _drop_unfit_spares()
    idle = [w for w in _SPARES if not w.busy]  # not one whose preload is not waited for
    for w in sorted(idle, key=lambda w: token not in w.specs):
        _SPARES.remove(w)
        return w
    return None


class WorkerPool:
    """Up to ``n_workers`` isolated worker processes running one task each at a time."""

    def __init__(self, n_workers: int, load_timeout_s: float,
                 max_tasks_per_child: int | None = None,
                 max_memory_growth_mib: float | None = None) -> None:
        self.n_workers = n_workers
        self.load_timeout_s = load_timeout_s
        self.max_tasks_per_child = max_tasks_per_child
        self.max_memory_growth_mib = max_memory_growth_mib
        self.workers: list[_Worker] = []
        self.workers_started = 0
        """Workers this pool started or took from the spares (:mod:`mcatune.fmu.spares`)."""
        self._finalizer = weakref.finalize(self, _stop_all, self.workers)

    def _free_worker(self, token: int, with_main: bool) -> _Worker | None:
        """An idle worker for the spec of ``token`` (one that has it loaded first), a new
        one if the pool is not full, or None."""
        idle = [w for w in self.workers if not w.busy]
        fit = [w for w in idle if w.with_main or not with_main]
        for w in fit:
            if token in w.specs:
                return w
        if fit:
            return fit[0]
        if idle and len(self.workers) >= self.n_workers:
            self.workers.remove(idle[0])  # booted without the main script this spec needs
            idle[0].stop()
        if len(self.workers) < self.n_workers:
            w = (None if with_main else _take_spare(token)) or _Worker(with_main)
            self.workers.append(w)
            self.workers_started += 1
            return w
        return None

    def _drop(self, w: _Worker, kill: bool = True) -> int:
        self.workers.remove(w)
        return w.kill() if kill else w.dead_code()

    def run(self, spec: TaskSpec, rows: Sequence[np.ndarray], timeout: EvaluationTimeout,
            on_result: OnResult | None) -> list[TaskResult]:
        """Evaluate ``rows`` with ``spec``; results in the order of ``rows``. A worker that
        delivers a result is sent its next task before ``on_result`` runs, so the records
        (a row, a checksum, now and then a best.json) are written while it evaluates. The
        timeout is asked and told by the spec's token (:data:`_TOKENS`)."""
        out: list[TaskResult | None] = [None] * len(rows)
        pending = deque(range(len(rows)))
        token = _token(spec)
        with_main = _WITH_MAIN[token]

        def dispatch() -> None:
            limit_s = timeout.limit_s(token)
            while pending:
                w = self._free_worker(token, with_main)
                if w is None:
                    break
                i = pending.popleft()
                w.send(i, token, spec, rows[i], self.load_timeout_s, limit_s)

        def finish(w: _Worker, result: TaskResult, alive: bool = True) -> None:
            i = w.task
            assert i is not None
            w.idle()
            timeout.observe(token, result)
            out[i] = result
            if alive:
                w.tasks_done += 1
                if self._worn_out(w):
                    self.workers.remove(w)
                    w.stop()
            dispatch()  # the worker gets its next task before this result is recorded
            if on_result is not None:
                on_result(i, result)

        try:
            while pending or any(w.busy for w in self.workers):
                dispatch()
                busy = [w for w in self.workers if w.busy]
                wait_s = max(0.0, min(w.deadline for w in busy) - time.monotonic())
                ready = set(mp_connection.wait([w.conn for w in busy], timeout=wait_s))
                for w in busy:
                    if w.conn in ready:
                        self._receive(w, spec, token, timeout, finish)
                limit_s = timeout.limit_s(token)
                for w in self.workers:
                    if w.busy and w.running and w.limit_s != limit_s:  # the limit is known
                        w.limit_s, w.deadline = limit_s, w.started_at + limit_s
                now = time.monotonic()
                for w in [w for w in self.workers if w.busy and now >= w.deadline]:
                    self._expire(w, spec, finish)
        except BaseException as exc:
            # Ctrl-C: every worker goes; another exception: the busy ones (their tasks are
            # abandoned), so the pool is clean for the next batch.
            for w in [w for w in self.workers if w.busy or isinstance(exc, KeyboardInterrupt)]:
                self._drop(w)
            raise
        assert all(r is not None for r in out)
        return out  # type: ignore[return-value]

    def _worn_out(self, w: _Worker) -> bool:
        """Whether ``w`` ran its task quota or grew past the memory limit."""
        count, growth = self.max_tasks_per_child, self.max_memory_growth_mib
        if count is not None and w.tasks_done >= count:
            return True
        first = w.rss_first_mib
        return growth is not None and first is not None and w.rss_mib - first > growth

    def _receive(self, w: _Worker, spec: TaskSpec, token: int, timeout: EvaluationTimeout,
                 finish: Callable[..., None]) -> None:
        """Handle what worker ``w`` sent: started, done, an exception, or its death."""
        try:
            message = w.conn.recv()
        except (EOFError, OSError):
            code = self._drop(w, kill=False)
            if not w.running:
                raise RunError(f"a worker {_crash_reason(code).removeprefix('worker ')} while "
                               f"loading {_spec_label(spec)}") from None
            wall = time.monotonic() - w.started_at
            finish(w, TaskResult(None, wall, worker_id(w.pid), _crash_reason(code),
                                 FAILURE_CRASH), alive=False)
            return
        if message[0] == "started":
            w.running = True
            w.started_at = time.monotonic()
            w.limit_s = timeout.limit_s(token)
            w.deadline = w.started_at + w.limit_s
        elif message[0] == "done":
            _, result, w.rss_mib = message
            if w.rss_first_mib is None:
                w.rss_first_mib = w.rss_mib
            finish(w, result)
        else:  # "raise": the task raised something other than a McatuneError
            _, exc, text = message
            w.idle()
            if text:
                exc.add_note(f"in worker {worker_id(w.pid)}:\n{text.rstrip()}")
            raise exc

    def _expire(self, w: _Worker, spec: TaskSpec, finish: Callable[..., None]) -> None:
        """Kill worker ``w``, whose task ran past its deadline."""
        self._drop(w)
        if not w.running:
            raise RunError(f"loading {_spec_label(spec)} in a worker timed out after "
                           f"{self.load_timeout_s:.1f} s")
        finish(w, TaskResult(None, time.monotonic() - w.started_at, worker_id(w.pid),
                             f"timed out after {w.limit_s:.1f} s", FAILURE_TIMEOUT), alive=False)

    @property
    def worker_pids(self) -> list[int]:
        """The pids of the live worker processes."""
        return [w.pid for w in self.workers]

    def close(self) -> None:
        """Stop the workers (idempotent; also done when the pool is garbage)."""
        self._finalizer()

    def stop_later(self) -> None:
        """Ask every worker to stop, and leave the wait for their exit to
        :func:`finish_stopping`: they close their FMUs and exit (~0.1 s each, measured)
        while this process goes on, e.g. with the verdict after a tuning. The pool is
        empty afterwards (a later task starts a worker)."""
        finish_stopping()
        for w in self.workers:
            w.ask_to_stop()
        _STOPPING.extend(self.workers)
        self.workers.clear()

    def kill_all(self) -> None:
        """SIGKILL every worker at once."""
        for w in list(self.workers):
            self._drop(w)


MAX_MEMORY_GROWTH_MIB = 500.0


@dataclass(frozen=True)
class WorkerOptions:
    """How worker processes run tasks (see the module docstring): the evaluation limit
    ``timeout_s`` (None: derived) and ``first_timeout_s`` before anything is measured, the
    load limit, and when a worker is replaced (task count, memory growth)."""

    timeout_s: float | None = None
    first_timeout_s: float = FIRST_TIMEOUT_S
    load_timeout_s: float = LOAD_TIMEOUT_S
    max_tasks_per_child: int | None = None
    max_memory_growth_mib: float | None = MAX_MEMORY_GROWTH_MIB

    def __post_init__(self) -> None:
        for name in ("timeout_s", "first_timeout_s", "load_timeout_s", "max_memory_growth_mib"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, (int, float)) and value > 0):
                raise ConfigError(f"{name} must be a positive number of "
                                  f"{'MiB' if name.endswith('mib') else 'seconds'}, "
                                  f"got {value!r}")
        n = self.max_tasks_per_child
        if n is not None and not (isinstance(n, int) and n >= 1):
            raise ConfigError(f"max_tasks_per_child must be an integer >= 1, got {n!r}")

    def pool(self, n_workers: int) -> WorkerPool:
        """A pool of up to ``n_workers`` workers run with these options."""
        return WorkerPool(n_workers, float(self.load_timeout_s), self.max_tasks_per_child,
                     self.max_memory_growth_mib)

    def timeout(self) -> EvaluationTimeout:
        """The evaluation limit these options set."""
        return EvaluationTimeout(self.timeout_s, self.first_timeout_s)


def run_isolated(spec: TaskSpec, x: Sequence[float] | np.ndarray = (), *,
                 timeout_s: float, load_timeout_s: float = LOAD_TIMEOUT_S) -> TaskResult:
    """One call ``spec.load()(x)`` in a fresh worker process, killed at ``timeout_s`` (the
    load has ``load_timeout_s``): a crash, a hang or a model error is a failed
    :class:`TaskResult`; a crash or hang while loading raises :class:`RunError`."""
    pool = WorkerOptions(timeout_s=timeout_s, load_timeout_s=load_timeout_s).pool(1)
    try:
        return pool.run(spec, [np.asarray(x, dtype=float)], EvaluationTimeout(timeout_s),
                        None)[0]
    finally:
        pool.close()
