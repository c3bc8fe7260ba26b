"""Run evaluations in isolated worker processes: serial (one worker), a local pool, or dask.

A task is ``run_task(spec, x)``. ``spec`` is a small picklable, hashable (frozen
dataclass) description of a costly worker-side object, e.g. "the washout and platform
FMUs with this trace and these indicator settings"; ``spec.load()`` builds it (loads
the FMUs) and returns a callable ``obj(x) -> value``. Each worker process keeps the
objects it loaded in a module-level cache keyed by ``spec``, so the FMUs load once per
worker process, not once per evaluation; an object dropped from the cache, or still
there when the worker exits, is closed (``obj.close()`` when it has one). ``run_task``
lives in this importable module because dask pickles functions defined in ``__main__``
by value and ctypes handles cannot be pickled (docs/running-fmus.md).

Isolation. An FMU is native code: it can crash the process (SIGSEGV), hang in
``fmi2DoStep`` or spin at full CPU, and Python can neither catch the first nor
interrupt the second. So no evaluation runs in the coordinating process unless asked
(``SerialExecutor(in_process=True)``, for debugging): every executor sends tasks, one at
a time, to worker processes of its own (fresh interpreters started with
``subprocess``, set up like multiprocessing's "spawn" children, talking over a socket
pair) that the coordinator can kill. The coordinator waits on the workers' sockets with
a deadline per task (``multiprocessing.connection.wait``), so:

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
times leave room for a loaded machine (benchmarks/results: the 90-s lap evaluates in 44 ms, so
the floor applies) while a hung evaluation costs seconds, not the run.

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

dask: each dask worker thread runs its tasks in such an isolated worker process of its
own, so a crash or a hang never takes a dask worker down, and the results are the same as
with the local executors (docs/cluster.md has the whole story and the measured costs):

- files: the coordinator sends the files a spec names (FMUs, traces, mappings:
  :func:`spec_paths`) to the workers, each file once, as a worker plugin keyed by its
  sha256 that the scheduler keeps and hands to every worker, also one that joins or is
  restarted later; a worker writes it to ``<its local directory>/mcatune-files/<sha256>/
  <name>`` and evaluates the spec with its paths pointing there (:func:`relocate_spec`).
  Workers need mcatune installed, not the coordinator's filesystem.
- one task per worker thread at a time: the coordinator submits a batch's rows as
  threads become free (not the whole batch at once), each with the evaluation limit
  known at that moment, so a dask worker holds only the evaluations it is running.
- a lost worker (killed, its machine gone): dask runs its evaluations again on another
  worker; the coordinator records each evaluation once, when its result arrives. dask
  counts, per task, the workers that died while running it; past the scheduler's
  ``allowed-failures`` (set to :data:`ALLOWED_FAILURES` = 1 by the executor, on its
  LocalCluster or, through ``run_on_scheduler``, on an external scheduler) the task is a
  failed evaluation ("2 dask workers died while running it", failure ``"crash"``, not
  retried on resume) instead of taking the next worker down. Since an evaluation runs in
  an isolated process, a crashing FMU costs no dask worker at all; what can still kill a
  worker under a task (the OOM killer choosing the worker, a lost node) is rare, so one
  retry is enough for chance and a task that does it every time costs two workers
  (which their nannies restart). Submitting one task per thread is what keeps the count
  honest: with a whole batch queued, the tasks waiting on a dying worker are charged too.
- a cluster left without workers for :data:`NO_WORKERS_TIMEOUT_S` ends the run with a
  RunError (it can be resumed) instead of waiting for ever.
- dask cannot stop a task that is running, so on Ctrl-C the coordinator cancels the
  batch and, for its own LocalCluster, closes the cluster (which ends the workers and,
  through the watchdog, their isolated processes); on an external scheduler a running
  evaluation goes on until it finishes or reaches its timeout.

Workers need no special dask settings (no daemon-process restriction applies: the
isolated processes are not multiprocessing children).

Platform: the workers pass a socket file descriptor to the child process (POSIX only,
like the FMUs this project builds).
"""

from __future__ import annotations

import atexit
import dataclasses
import hashlib
import os
import signal
import socket
import statistics
import subprocess
import sys
import threading
import time
import traceback
import weakref
from abc import ABC, abstractmethod
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, fields, is_dataclass
from multiprocessing import connection as mp_connection
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from mcatune.errors import ConfigError, McatuneError, RunError
from mcatune.tuning.space import SearchSpace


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
"""Loaded objects a worker keeps (least recently used dropped, and closed, first)."""

_LOADED: OrderedDict[Hashable, Callable[[np.ndarray], Any]] = OrderedDict()
_DROPS = [0]
"""How many loaded objects this process has dropped (a worker's per-token shortcut to its
object holds while this is unchanged)."""


def worker_id(pid: int | None = None) -> str:
    """This process (or process ``pid`` on this host) as ``host:pid``."""
    return f"{socket.gethostname()}:{os.getpid() if pid is None else pid}"


def _close(obj: Any) -> None:
    close = getattr(obj, "close", None)
    if callable(close):
        close()


def loaded_object(spec: TaskSpec) -> Callable[[np.ndarray], Any]:
    """The object ``spec.load()`` built in this process, building it the first time."""
    obj = _LOADED.get(spec)
    if obj is None:
        obj = spec.load()
        _LOADED[spec] = obj
        while len(_LOADED) > MAX_LOADED_SPECS:
            _DROPS[0] += 1
            _close(_LOADED.popitem(last=False)[1])
    else:
        _LOADED.move_to_end(spec)
    return obj


def clear_loaded() -> None:
    """Close and forget the objects loaded in this process."""
    while _LOADED:
        _DROPS[0] += 1
        try:
            _close(_LOADED.popitem(last=False)[1])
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
os.environ["MCATUNE_WORKER_BOOTING"] = "1"
spawn.prepare(setup)
del os.environ["MCATUNE_WORKER_BOOTING"]
from mcatune.tuning.executors import _worker_main
_worker_main(conn, parent)
sys.stdout.flush(); sys.stderr.flush()
os._exit(0)
"""
"""The child's first code: take the parent's sys.path and cwd (and, when a spec needs
it, its main module) the way multiprocessing's spawn children do, then serve tasks. Once
its loop has closed the loaded objects it leaves without the interpreter's teardown
(``os._exit``; 0.1-0.3 s of freeing modules the coordinator would wait for)."""


def _refers_to_main(spec: Any) -> bool:
    """Whether unpickling ``spec`` needs the coordinator's ``__main__`` module (a spec
    class defined in a script): only then does a worker run that script's top level."""
    import pickle

    try:
        return b"__main__" in pickle.dumps(spec)
    except Exception:
        return False


WATCHDOG_PERIOD_S = 0.5
STOP_GRACE_S = 5.0


def _watch_parent(parent_pid: int) -> None:
    """End this worker once its coordinator is gone (even if the main thread is stuck
    in native code), removing its FMU folders first."""
    while True:
        time.sleep(WATCHDOG_PERIOD_S)
        if os.getppid() != parent_pid:
            try:
                if "mcatune.fmu.instance" in sys.modules:
                    sys.modules["mcatune.fmu.instance"].remove_process_folders(os.getpid())
            finally:
                os._exit(70)


def _portable_exception(exc: BaseException) -> tuple[BaseException, str]:
    """``exc`` if it pickles (else a RunError with its text), and its traceback."""
    import pickle

    text = "".join(traceback.format_exception(exc))
    try:
        pickle.loads(pickle.dumps(exc))
        return exc, text
    except Exception:
        return RunError(f"{type(exc).__name__}: {exc}"), text


def _worker_main(conn: mp_connection.Connection, parent_pid: int) -> None:
    """A worker's loop: receive ``(token, spec, x)``, the spec itself only the first time
    the coordinator sends this worker that token (``None`` after: pickling a spec and
    reading it back cost ~0.3 ms, hashing it for the cache 28 us, each time); answer
    ``("started",)`` when it had to load the spec (so the coordinator can tell a load from
    an evaluation, which have separate time limits), then ``("done", TaskResult)``; or
    ``("raise", exc, traceback)``. ``None`` or a closed socket ends it; the loaded objects
    are closed on the way out."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    limit_native_threads()
    specs: dict[int, Any] = {}
    objects: dict[int, tuple[Callable[[np.ndarray], Any], int]] = {}
    try:
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                break
            if message is None:
                break
            token, payload, x = message
            try:
                if payload is not None:
                    specs[token] = payload
                spec = specs[token]
                known = objects.get(token)
                if known is not None and known[1] == _DROPS[0]:  # still loaded
                    obj = known[0]
                else:
                    fresh = spec not in _LOADED
                    obj = loaded_object(spec)
                    objects[token] = (obj, _DROPS[0])
                    if fresh:
                        conn.send(("started",))
                result = _evaluate(obj, x)
            except Exception as exc:
                conn.send(("raise", *_portable_exception(exc)))
                continue
            try:
                conn.send(("done", result, _rss_mib()))
            except Exception as exc:  # an unpicklable value
                conn.send(("raise", RunError(f"the task's result cannot be sent back: {exc}"),
                           ""))
    finally:
        clear_loaded()


def _rss_mib() -> float:
    """This process's resident memory now (MiB): /proc/self/statm on Linux, else the peak
    (``ru_maxrss``; on Linux the peak would not do: it survives ``exec`` and so starts at
    the coordinator's size)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        import resource

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak / 2**20 if sys.platform == "darwin" else peak / 1024.0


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

    def __init__(self, with_main: bool) -> None:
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
            self._setup(with_main)
        except BaseException:  # e.g. Ctrl-C while starting: leave no orphan
            self.kill()
            raise

    def _setup(self, with_main: bool) -> None:
        from multiprocessing import spawn

        self.tasks_done = 0
        self.rss_first_mib: float | None = None
        self.rss_mib = 0.0
        self.specs: set[Hashable] = set()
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
        from mcatune.fmu.instance import remove_process_folders

        remove_process_folders(self.pid)
        return code


def _stop_all(workers: list[_Worker]) -> None:
    """Stop the workers together: each is asked first, then each is waited for (they close
    their FMUs at the same time, not one after the other), within one grace period."""
    for w in workers:
        w.ask_to_stop()
    deadline = time.monotonic() + STOP_GRACE_S
    for w in list(workers):
        w.finish_stop(deadline)
    workers.clear()


class _Pool:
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
        self._tokens: dict[Hashable, int] = {}
        self._with_main: dict[int, bool] = {}
        """Each spec this pool has run, by a small number standing for it with the workers
        and in the timeout (hashing a spec of nested dataclasses costs ~28 us each time)."""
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
            w = _Worker(with_main)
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
        timeout is asked and told by the spec's token (:attr:`_tokens`)."""
        out: list[TaskResult | None] = [None] * len(rows)
        pending = deque(range(len(rows)))
        token = self._tokens.get(spec)
        if token is None:
            token = self._tokens[spec] = len(self._tokens)
            self._with_main[token] = _refers_to_main(spec)
        with_main = self._with_main[token]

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

    def close(self) -> None:
        self._finalizer()

    def kill_all(self) -> None:
        for w in list(self.workers):
            self._drop(w)


# --- executors ----------------------------------------------------------------------------


class Executor(ABC):
    """Evaluates a batch: ``map(spec, X)`` -> results in the order of ``X``.

    ``on_result(i, result)`` is called in the parent as each result arrives (in
    completion order), so results can be recorded as they happen. A crash, a timeout or
    a model error is a failed result, not an exception; if a task raises anything else
    (a bug), the remaining ones are abandoned and the exception propagates.
    """

    n_workers: int = 1

    @abstractmethod
    def map(
        self,
        spec: TaskSpec,
        X: Sequence[Sequence[float]] | np.ndarray,
        on_result: OnResult | None = None,
    ) -> list[TaskResult]: ...

    def close(self) -> None:  # noqa: B027 - most executors have nothing to release
        """Release workers (idempotent)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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

    def pool(self, n_workers: int) -> _Pool:
        return _Pool(n_workers, float(self.load_timeout_s), self.max_tasks_per_child,
                     self.max_memory_growth_mib)

    def timeout(self) -> EvaluationTimeout:
        return EvaluationTimeout(self.timeout_s, self.first_timeout_s)


class _PoolExecutor(Executor):
    """An executor over a :class:`_Pool` of isolated workers."""

    def __init__(self, n_workers: int, options: WorkerOptions) -> None:
        self.n_workers = n_workers
        self.options = options
        self.timeout = options.timeout()
        self._pool = options.pool(n_workers)

    @property
    def workers_started(self) -> int:
        """Worker processes started so far (replacements and recycling included)."""
        return self._pool.workers_started

    @property
    def worker_pids(self) -> list[int]:
        """The pids of the live worker processes."""
        return [w.pid for w in self._pool.workers]

    def map(self, spec: TaskSpec, X: Any, on_result: OnResult | None = None) -> list[TaskResult]:
        rows = [np.asarray(x, dtype=float) for x in X]
        return self._pool.run(spec, rows, self.timeout, on_result)

    def close(self) -> None:
        self._pool.close()


class SerialExecutor(_PoolExecutor):
    """One task after another, in one isolated worker process (the default), or in this
    process with ``in_process=True`` (debugging: no isolation, no timeout). The other
    keywords are :class:`WorkerOptions`."""

    def __init__(self, in_process: bool = False, **options: Any) -> None:
        super().__init__(1, WorkerOptions(**options))
        self.in_process = bool(in_process)

    def map(self, spec: TaskSpec, X: Any, on_result: OnResult | None = None) -> list[TaskResult]:
        if not self.in_process:
            return super().map(spec, X, on_result)
        out = []
        for i, x in enumerate(X):
            r = run_task(spec, x)
            if on_result is not None:
                on_result(i, r)
            out.append(r)
        return out


class ProcessExecutor(_PoolExecutor):
    """A local pool of ``n_workers`` isolated worker processes (default: one per CPU);
    the keywords are :class:`WorkerOptions`."""

    def __init__(self, n_workers: int | None = None, **options: Any) -> None:
        n = (os.cpu_count() or 1) if n_workers is None else n_workers
        if not (isinstance(n, int) and n >= 1):
            raise ConfigError(f"n_workers must be an integer >= 1, got {n_workers!r}")
        super().__init__(n, WorkerOptions(**options))


# --- files shipped to dask workers -----------------------------------------------------

SHIPPED_DIR = "mcatune-files"
"""Folder, under a dask worker's own local directory, of the files shipped to it: one
sub-folder per file named by its sha256, holding the file under its own name."""

_PLUGIN_PREFIX = "mcatune-file-"


def _path_valued(f: Any, value: Any) -> bool:
    """Whether field ``f`` holding ``value`` names a file: a Path, or a str in a field
    annotated as a path."""
    return isinstance(value, Path) or (isinstance(value, str) and "Path" in str(f.type))


def spec_paths(spec: Any, depth: int = 0) -> list[str]:
    """Every path a spec refers to (Path values, and str values of fields annotated as
    paths), searched through dataclasses, tuples and lists, in order, without repeats."""
    out: list[str] = []
    if depth > 6:
        return out

    def add(values: list[str]) -> None:
        out.extend(v for v in values if v not in out)

    if is_dataclass(spec) and not isinstance(spec, type):
        for f in fields(spec):
            if not f.init:
                continue
            value = getattr(spec, f.name, None)
            if _path_valued(f, value):
                add([str(value)])
            else:
                add(spec_paths(value, depth + 1))
    elif isinstance(spec, (tuple, list)):
        for item in spec:
            add([str(item)] if isinstance(item, Path) else spec_paths(item, depth + 1))
    return out


def relocate_spec(spec: Any, where: Mapping[str, str], depth: int = 0) -> Any:
    """``spec`` with each path ``p`` that ``where`` names replaced by ``where[p]`` (the
    same type: Path or str), rebuilt with :func:`dataclasses.replace` so each dataclass
    checks itself again; untouched parts are the same objects."""
    if depth > 6:
        return spec
    if is_dataclass(spec) and not isinstance(spec, type):
        changes: dict[str, Any] = {}
        for f in fields(spec):
            if not f.init:
                continue
            value = getattr(spec, f.name, None)
            if _path_valued(f, value):
                if str(value) in where:
                    new = where[str(value)]
                    changes[f.name] = Path(new) if isinstance(value, Path) else new
            else:
                new = relocate_spec(value, where, depth + 1)
                if new is not value:
                    changes[f.name] = new
        return dataclasses.replace(spec, **changes) if changes else spec
    if isinstance(spec, (tuple, list)):
        items = [Path(where[str(item)]) if isinstance(item, Path) and str(item) in where
                 else relocate_spec(item, where, depth + 1) for item in spec]
        if any(a is not b for a, b in zip(items, spec, strict=True)):
            return type(spec)(items)
    return spec


ShippedFile = tuple[str, str, str]
"""(the path as the coordinator's spec names it, the file's sha256, its name)."""


def _file_plugin(sha256: str, name: str, data: bytes) -> Any:
    """A dask worker plugin carrying one file's bytes; on every worker, also one that
    joins later, it writes them to ``<local directory>/mcatune-files/<sha256>/<name>``.
    The scheduler keeps it (and sends it to each new worker), so the file survives the
    loss of any worker. Built here so that importing this module does not import
    distributed."""
    from distributed import WorkerPlugin

    class McatuneFile(WorkerPlugin):
        idempotent = True  # registering the same file again changes nothing

        def __init__(self) -> None:
            self.sha256, self.name, self.data = sha256, name, data

        def setup(self, worker: Any) -> None:
            self.write(worker)

        def write(self, worker: Any) -> Path:
            return _write_shipped(Path(worker.local_directory), self.sha256, self.name,
                                  self.data)

    return McatuneFile()


def _write_shipped(local_dir: Path, sha256: str, name: str, data: bytes | None) -> Path:
    """The shipped file's path on this worker, written (atomically) if missing."""
    path = local_dir / SHIPPED_DIR / sha256 / name
    if path.is_file():
        return path
    if data is None:
        raise RunError(f"{name} was not shipped to this dask worker (no plugin "
                       f"{_PLUGIN_PREFIX}{sha256[:16]}...)")
    if hashlib.sha256(data).hexdigest() != sha256:
        raise RunError(f"{name}: the shipped bytes do not match their sha256")
    path.parent.mkdir(parents=True, exist_ok=True)
    part = path.with_name(f".{name}.{os.getpid()}.{threading.get_ident()}.part")
    part.write_bytes(data)
    os.replace(part, path)
    return path


_RELOCATED: OrderedDict[tuple[Hashable, tuple[ShippedFile, ...]], Any] = OrderedDict()
_RELOCATED_LOCK = threading.Lock()


def _local_spec(spec: TaskSpec, files: tuple[ShippedFile, ...]) -> TaskSpec:
    """On a dask worker: ``spec`` with its shipped files' paths pointing at this worker's
    copies (written from the plugins on first use if the plugin's setup has not)."""
    key = (spec, files)
    with _RELOCATED_LOCK:
        local = _RELOCATED.get(key)
    if local is not None:
        return local
    from distributed import get_worker

    worker = get_worker()
    where = {}
    for original, sha256, name in files:
        plugin = worker.plugins.get(_PLUGIN_PREFIX + sha256)
        where[original] = str(_write_shipped(Path(worker.local_directory), sha256, name,
                                             getattr(plugin, "data", None)))
    local = relocate_spec(spec, where)
    with _RELOCATED_LOCK:
        _RELOCATED[key] = local
        while len(_RELOCATED) > 4 * MAX_LOADED_SPECS:
            _RELOCATED.popitem(last=False)
    return local


_DASK_POOLS = threading.local()


def _dask_task(spec: TaskSpec, x: np.ndarray, limit_s: float, options: WorkerOptions,
               files: tuple[ShippedFile, ...] = ()) -> TaskResult:
    """Runs on a dask worker: the task, its shipped files' paths pointing at this worker's
    copies, in this thread's isolated worker process."""
    if files:
        spec = _local_spec(spec, files)
    pool = getattr(_DASK_POOLS, "pool", None)
    if pool is None or getattr(_DASK_POOLS, "options", None) != options:
        if pool is not None:
            pool.close()
        pool = _DASK_POOLS.pool = options.pool(1)
        _DASK_POOLS.options = options
        atexit.register(pool.close)
    return pool.run(spec, [x], EvaluationTimeout(limit_s), None)[0]


ALLOWED_FAILURES = 1
"""dask's ``distributed.scheduler.allowed-failures`` as the executor sets it: a task
running on a dask worker that dies is run again elsewhere, until workers have died
under it more than this many times; then it is a failed evaluation (``"crash"``). See
the module docstring."""


NO_WORKERS_TIMEOUT_S = 120.0
"""A batch waiting on a cluster that has had no workers this long (all lost, none
restarted) ends the run with a RunError (resumable) instead of waiting for ever."""
WAIT_POLL_S = 2.0
"""How often a waiting batch checks that the cluster still has workers."""


def _allowed_failures_setter(n: int) -> Callable[..., int]:
    """A function for ``client.run_on_scheduler`` that sets the scheduler's
    allowed-failures to ``n`` and returns the value it had (a closure, so it travels by
    value: the scheduler need not import mcatune)."""

    def set_allowed_failures(dask_scheduler: Any = None) -> int:
        old = int(dask_scheduler.allowed_failures)
        dask_scheduler.allowed_failures = n
        return old

    return set_allowed_failures


class DaskExecutor(Executor):
    """dask.distributed: a scheduler at ``address`` ("tcp://host:port"), or a LocalCluster.

    Without an address a LocalCluster is started on 127.0.0.1 with ``n_workers``
    single-threaded worker processes and no dashboard, and closed with the executor.
    Workers must be able to import ``mcatune`` (same environment on every node), nothing
    else: with ``ship_files`` (the default) the files a spec names (FMUs, traces,
    mappings) are sent to the workers, once each, and the workers evaluate their own
    copies. The scheduler's allowed-failures is set to ``allowed_failures``. Each task
    runs in an isolated process on its dask worker (see the module docstring).
    """

    def __init__(self, address: str | None = None, n_workers: int | None = None,
                 connect_timeout_s: float = 30.0, ship_files: bool = True,
                 allowed_failures: int = ALLOWED_FAILURES,
                 no_workers_timeout_s: float = NO_WORKERS_TIMEOUT_S, **options: Any) -> None:
        import dask
        from distributed import Client, LocalCluster

        if not (isinstance(allowed_failures, int) and allowed_failures >= 0):
            raise ConfigError(f"allowed_failures must be an integer >= 0, got "
                              f"{allowed_failures!r}")
        if not (isinstance(no_workers_timeout_s, (int, float)) and no_workers_timeout_s > 0):
            raise ConfigError(f"no_workers_timeout_s must be a positive number of seconds, "
                              f"got {no_workers_timeout_s!r}")
        self.options = WorkerOptions(**options)
        self.timeout = self.options.timeout()
        self.ship_files = bool(ship_files)
        self.allowed_failures = allowed_failures
        self.no_workers_timeout_s = float(no_workers_timeout_s)
        self._cluster = None
        self.client = None
        self._shipped: dict[str, tuple[str, str] | None] = {}
        self._shipments: dict[Hashable, tuple[ShippedFile, ...]] = {}
        if address is None:
            with dask.config.set({"distributed.scheduler.allowed-failures": allowed_failures}):
                self._cluster = LocalCluster(
                    n_workers=int(n_workers or os.cpu_count() or 1),
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                )
            self.client = Client(self._cluster, timeout=connect_timeout_s)
        else:
            try:
                self.client = Client(address, timeout=connect_timeout_s)
            except OSError as exc:
                raise ConfigError(f"cannot reach the dask scheduler at {address}: {exc}") from exc
            try:
                self.client.run_on_scheduler(_allowed_failures_setter(allowed_failures))
            except Exception as exc:  # e.g. a scheduler that refuses to run functions
                import warnings

                warnings.warn(f"could not set allowed-failures = {allowed_failures} on the "
                              f"dask scheduler at {address} ({exc}); start it with "
                              f"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="
                              f"{allowed_failures}", stacklevel=2)
        self.client.register_plugin(_native_thread_plugin(), name="mcatune-native-threads")
        threads = self.client.nthreads()
        self.n_workers = max(int(sum(threads.values())), 1)

    def shipment(self, spec: TaskSpec) -> tuple[ShippedFile, ...]:
        """The files of ``spec`` sent to the workers (each file's bytes once per
        executor, as a worker plugin: :func:`_file_plugin`), as (path in the spec,
        sha256, name); a path that is not a file here (a folder, a missing optional file)
        is left as it is."""
        if not self.ship_files:
            return ()
        known = self._shipments.get(spec)
        if known is not None:
            return known
        out = []
        for original in spec_paths(spec):
            if original not in self._shipped:
                path = Path(original)
                if not path.is_file():
                    self._shipped[original] = None
                else:
                    data = path.read_bytes()
                    sha256 = hashlib.sha256(data).hexdigest()
                    if not any(v is not None and v[0] == sha256
                               for v in self._shipped.values()):
                        self.client.register_plugin(_file_plugin(sha256, path.name, data),
                                                    name=_PLUGIN_PREFIX + sha256)
                    self._shipped[original] = (sha256, path.name)
            entry = self._shipped[original]
            if entry is not None:
                out.append((original, *entry))
        self._shipments[spec] = shipped = tuple(out)
        return shipped

    def map(self, spec: TaskSpec, X: Any, on_result: OnResult | None = None) -> list[TaskResult]:
        """Submit the rows one per free worker thread (module docstring: a lost worker
        then costs only the evaluations it was running), each with the limit known when
        it is submitted; results in the order of ``X``."""
        from distributed import KilledWorker, wait

        rows = [np.asarray(x, dtype=float) for x in X]
        n = len(rows)
        if n == 0:
            return []
        files = self.shipment(spec)
        todo = deque(range(n))
        index: dict[Any, tuple[int, float]] = {}
        pending: set[Any] = set()
        out: list[TaskResult | None] = [None] * n
        slots = self._slots()
        no_workers_since: float | None = None

        def submit() -> None:
            while todo and len(pending) < slots:
                i = todo.popleft()
                fut = self.client.submit(_dask_task, spec, rows[i], self.timeout.limit_s(spec),
                                         self.options, files, pure=False)
                index[fut.key] = (i, time.monotonic())
                pending.add(fut)

        try:
            submit()
            while pending:
                try:
                    done, pending = wait(pending, timeout=WAIT_POLL_S,
                                         return_when="FIRST_COMPLETED")
                except TimeoutError:
                    no_workers_since = self._check_workers(no_workers_since)
                    slots = self._slots()
                    submit()
                    continue
                for fut in done:
                    i, submitted = index.pop(fut.key)
                    try:
                        r = fut.result()
                    except KilledWorker as exc:
                        r = TaskResult(None, time.monotonic() - submitted,
                                       str(getattr(exc.last_worker, "address", "?")),
                                       f"{exc.allowed_failures + 1} dask workers died while "
                                       f"running it (allowed-failures = "
                                       f"{exc.allowed_failures})", FAILURE_CRASH)
                    self.timeout.observe(spec, r)
                    out[i] = r
                    if on_result is not None:
                        on_result(i, r)
                submit()
        except BaseException as exc:
            self.client.cancel(list(pending))
            if isinstance(exc, KeyboardInterrupt) and self._cluster is not None:
                self.close()  # ends the workers, and their isolated processes with them
            raise
        return out  # type: ignore[return-value]

    def _slots(self) -> int:
        """Tasks in flight at once: the cluster's worker threads now (at least 1)."""
        self.n_workers = max(int(sum(self.client.nthreads().values())), 1)
        return self.n_workers

    def _check_workers(self, since: float | None) -> float | None:
        """While a batch waits: None if the cluster has workers, else since when it has
        had none; a RunError once that is :attr:`no_workers_timeout_s` ago."""
        if sum(self.client.nthreads().values()) > 0:
            return None
        now = time.monotonic()
        if since is None:
            return now
        if now - since >= self.no_workers_timeout_s:
            raise RunError(f"the dask cluster has had no workers for "
                           f"{now - since:.0f} s; start workers and resume the run")
        return since

    def close(self) -> None:
        if getattr(self, "client", None) is not None:
            self.client.close()
            self.client = None
        if getattr(self, "_cluster", None) is not None:
            self._cluster.close()
            self._cluster = None


def _native_thread_plugin() -> Any:
    """A dask worker plugin running :func:`limit_native_threads` on every worker, also on
    workers that join later (dask's nanny sets the variables for the workers it spawns,
    but not for a worker started without one). Built here so that importing this module
    does not import distributed."""
    from distributed import WorkerPlugin

    class NativeThreadLimit(WorkerPlugin):
        idempotent = True  # once per worker, not again with every executor that connects

        def setup(self, worker: Any) -> None:
            limit_native_threads()

    return NativeThreadLimit()


@dataclass(frozen=True)
class VectorSpec:
    """Adapts a spec whose object takes a parameter dict to one that takes a vector ``x``.

    The loaded object calls ``inner(space.to_params(x))`` (free + fixed parameters by
    name) and, when ``keep`` names attributes, returns only those as a dict (e.g. the
    fitness and the indicator table, not the time signals: results travel back from
    the workers by pickle), a table (a pandas DataFrame) as plain nested dicts of
    floats, ``{row: {column: value}}`` (:func:`plain_table`): what the records read from
    it, for a fraction of the cost of pickling the frame and reading it back (the lap's
    indicator table: unpickling and reading the columns took the coordinator 0.70 ms per
    evaluation as a frame, 0.08 ms as dicts; docs/tuning-loop.md).
    """

    inner: TaskSpec
    space: SearchSpace
    keep: tuple[str, ...] | None = ("fitness", "fidelity", "indicators", "workspace_use")

    def load(self) -> Callable[[np.ndarray], Any]:
        return _VectorObject(self.inner.load(), self.space, self.keep)


def plain_table(value: Any) -> Any:
    """A pandas DataFrame as ``{row: {column: float}}`` (the same as
    ``to_dict(orient="index")``, value for value, in an eighth of the time); anything else,
    and a frame with cells that are not numbers, as it is (a frame)."""
    if not (hasattr(value, "to_numpy") and hasattr(value, "columns")
            and hasattr(value, "index")):
        return value
    try:
        rows = value.to_numpy(dtype=float).tolist()
    except (TypeError, ValueError):
        return value
    columns = list(value.columns)
    return {i: dict(zip(columns, row, strict=True))
            for i, row in zip(value.index, rows, strict=True)}


class _VectorObject:
    """What :meth:`VectorSpec.load` returns: callable with ``x``, closes the inner object."""

    def __init__(self, obj: Any, space: SearchSpace, keep: tuple[str, ...] | None) -> None:
        self.obj, self.space, self.keep = obj, space, keep

    def __call__(self, x: np.ndarray) -> Any:
        result = self.obj(self.space.to_params(x))
        keep = self.keep
        if keep is None:
            return result
        if isinstance(result, Mapping):
            kept = {k: result[k] for k in keep if k in result}
        else:
            kept = {k: getattr(result, k) for k in keep if hasattr(result, k)}
        return {k: plain_table(v) for k, v in kept.items()}

    def close(self) -> None:
        _close(self.obj)


EXECUTORS = ("serial", "process", "dask")


def executor_from_config(
    kind: str = "process",
    n_workers: int | None = None,
    scheduler: str | None = None,
    max_tasks_per_child: int | None = None,
    timeout_s: float | None = None,
    in_process: bool = False,
    ship_files: bool | None = None,
    allowed_failures: int | None = None,
    **options: Any,
) -> Executor:
    """Build an executor from a run's config (``scheduler`` implies dask).

    ``timeout_s``: the per-evaluation limit in seconds (None: derived from the first
    evaluations, see the module docstring); ``in_process``: serial only, evaluate in this
    process (debugging, no isolation, no timeout); ``ship_files`` (default True) and
    ``allowed_failures`` (default :data:`ALLOWED_FAILURES`): dask only, see
    :class:`DaskExecutor`; ``options``: the other :class:`WorkerOptions`
    (``first_timeout_s``, ``load_timeout_s``, ``max_memory_growth_mib``).
    """
    dask = scheduler is not None or kind == "dask"
    if scheduler is not None and kind not in ("dask", "process"):
        raise ConfigError(f"a scheduler address is only used with the dask executor, not {kind!r}")
    if in_process and kind != "serial":
        raise ConfigError(f"in_process is only for the serial executor, not {kind!r}")
    for name, value in (("ship_files", ship_files), ("allowed_failures", allowed_failures)):
        if value is not None and not dask:
            raise ConfigError(f"{name} is only for the dask executor, not {kind!r}")
    if ship_files is not None and not isinstance(ship_files, bool):
        raise ConfigError(f"ship_files must be true or false, got {ship_files!r}")
    unknown = sorted(set(options) - {f.name for f in fields(WorkerOptions)})
    if unknown:
        raise ConfigError(f"unknown executor option(s): {', '.join(unknown)}")
    options = {**options, "timeout_s": timeout_s, "max_tasks_per_child": max_tasks_per_child}
    if dask:
        return DaskExecutor(scheduler, n_workers,
                            ship_files=True if ship_files is None else ship_files,
                            allowed_failures=(ALLOWED_FAILURES if allowed_failures is None
                                              else allowed_failures), **options)
    if kind == "serial":
        return SerialExecutor(in_process, **options)
    if kind == "process":
        return ProcessExecutor(n_workers, **options)
    raise ConfigError(f"unknown executor {kind!r}; choose one of {', '.join(EXECUTORS)}")


# --- a cheap spec for tests and smoke runs ------------------------------------------

_ANALYTIC_LOADS = 0


@dataclass(frozen=True)
class AnalyticSpec:
    """A spec whose "costly" object is an analytic function (sphere, rosenbrock...).

    The loaded object returns ``{"fitness": f(x), "pid": os.getpid(), "load": n}`` with
    ``n`` the number of AnalyticSpec loads so far in that process, so tests can check
    that each worker loaded once. ``sleep_s`` makes each call take time, ``fail_above``
    makes calls with ``f(x) > fail_above`` fail with an FmuError (a failed simulation),
    ``crash_above`` makes them crash the process (a real SIGSEGV, a read at address 0),
    ``hang_above`` makes them spin forever (a busy loop holding the GIL) and ``leak_mib``
    makes each call keep that much memory (a leaking model). ``kill_parent_above`` makes
    them SIGKILL the process's parent: on dask the dask worker, standing in for a fault
    that takes a whole worker down (the machine's OOM killer choosing it, a lost node);
    with the local executors the parent is the coordinator, so it is for dask tests
    only. ``data_file``: a file read when loading (a trace, say); each value then has
    ``data_path`` (the path opened, after any relocation) and ``data_sha256``.
    """

    function: str = "sphere"
    sleep_s: float = 0.0
    fail_above: float | None = None
    crash_above: float | None = None
    hang_above: float | None = None
    leak_mib: float = 0.0
    kill_parent_above: float | None = None
    data_file: Path | None = None

    def load(self) -> Callable[[np.ndarray], dict[str, Any]]:
        global _ANALYTIC_LOADS
        from mcatune.tuning.optimizers.testfunctions import FUNCTIONS

        if self.function not in FUNCTIONS:
            raise ConfigError(f"unknown analytic function {self.function!r}")
        _ANALYTIC_LOADS += 1
        fn, load_number, pid = FUNCTIONS[self.function], _ANALYTIC_LOADS, os.getpid()
        spec = self
        leaked: list[bytes] = []
        data: dict[str, str] = {}
        if self.data_file is not None:
            data["data_path"] = str(Path(self.data_file).resolve())
            data["data_sha256"] = hashlib.sha256(Path(self.data_file).read_bytes()).hexdigest()

        def evaluate(x: np.ndarray) -> dict[str, Any]:
            from mcatune.errors import FmuError

            if spec.sleep_s:
                time.sleep(spec.sleep_s)
            if spec.leak_mib:
                leaked.append(b"\x01" * int(spec.leak_mib * 2**20))
            f = fn(x)
            if spec.crash_above is not None and f > spec.crash_above:
                import ctypes

                ctypes.string_at(0)
            if spec.hang_above is not None and f > spec.hang_above:
                while True:
                    pass
            if spec.kill_parent_above is not None and f > spec.kill_parent_above:
                os.kill(os.getppid(), signal.SIGKILL)
                time.sleep(60.0)  # the watchdog ends this process once the parent is gone
            if spec.fail_above is not None and f > spec.fail_above:
                raise FmuError(f"analytic test failure: f = {f} > {spec.fail_above}")
            return {"fitness": f, "pid": pid, "load": load_number, **data}

        return evaluate
