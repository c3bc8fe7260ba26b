"""The dask.distributed executor: isolated evaluations on a cluster's workers.

Each dask worker thread runs its tasks in an isolated worker process of its own (a
:class:`~mcatune.fmu.processes.WorkerPool` of one), so a crash or a hang never takes a dask
worker down, and the results are the same as with the local executors (docs/cluster.md has
the whole story and the measured costs):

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
- a crash of the isolated process (a segfault, or a kill from outside: the machine's OOM
  killer, an operator) is retried once, on another dask worker when there is one, before
  the evaluation is recorded as failed (the retry's "worker crashed with SIGSEGV", the
  same record as the local executors make): a set that did nothing wrong is not failed
  for a kill it did not cause (issue 24, item 7), and one that crashes its process every
  time costs two processes, no dask worker.
- a cluster left without workers for :data:`NO_WORKERS_TIMEOUT_S` ends the run with a
  RunError (it can be resumed) instead of waiting for ever.
- dask cannot stop a task that is running, so on Ctrl-C the coordinator cancels the
  batch and, for its own LocalCluster, closes the cluster (which ends the workers and,
  through the watchdog, their isolated processes); on an external scheduler a running
  evaluation goes on until it finishes or reaches its timeout.
- security (docs/cluster.md, "Running it safely"): a worker runs whatever it is sent, so
  a plain (unencrypted, unauthenticated) scheduler off this machine is refused before any
  connection unless explicitly allowed (:func:`plain_remote_problem`), and a ``tls://``
  scheduler is reached with dask's ``Security`` from the coordinator's certificate, its
  key and the cluster's CA (:func:`tls_problem` checks the files first, without
  connecting); the run config checks both when it is loaded (:func:`check_cluster`).

distributed is imported when an executor is built, not with this module.
"""

from __future__ import annotations

import atexit
import dataclasses
import hashlib
import ipaddress
import os
import ssl
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable, Mapping
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from mcatune.errors import ConfigError, RunError
from mcatune.fmu.processes import (
    FAILURE_CRASH,
    MAX_LOADED_SPECS,
    EvaluationTimeout,
    OnResult,
    TaskResult,
    TaskSpec,
    WorkerOptions,
    limit_native_threads,
)
from mcatune.tuning.executors import Executor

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
               files: tuple[ShippedFile, ...] = ()) -> tuple[TaskResult, str]:
    """Runs on a dask worker: the task, its shipped files' paths pointing at this worker's
    copies, in this thread's isolated worker process; its result and this dask worker's
    address (where a crash happened, so that its retry goes elsewhere)."""
    from distributed import get_worker

    if files:
        spec = _local_spec(spec, files)
    pool = getattr(_DASK_POOLS, "pool", None)
    if pool is None or getattr(_DASK_POOLS, "options", None) != options:
        if pool is not None:
            pool.close()
        pool = _DASK_POOLS.pool = options.pool(1)
        _DASK_POOLS.options = options
        atexit.register(pool.close)
    return pool.run(spec, [x], EvaluationTimeout(limit_s), None)[0], get_worker().address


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


PLAIN_PROTOCOLS = ("tcp", "ws", "ucx")
"""dask protocols without encryption or authentication (``tls``, ``wss`` have them)."""
TLS_PROTOCOLS = ("tls", "wss")
"""dask protocols that encrypt and authenticate (both ways) with dask's ``Security``."""
TLS_KEYS = ("tls_ca_file", "tls_cert_file", "tls_key_file")
"""The ``[execution]`` keys of the coordinator's TLS files (:func:`tls_problem`)."""


def scheduler_protocol(address: str) -> str:
    """The protocol of a dask address, lower case (``tcp`` when it names none)."""
    protocol, sep, _ = address.partition("://")
    return protocol.lower() if sep else "tcp"


def plain_remote_problem(address: str, allow_remote_plain: bool = False) -> str | None:
    """Why a plain-protocol scheduler (:data:`PLAIN_PROTOCOLS`; no protocol means tcp)
    whose host is not a loopback address or ``localhost`` is refused, unless
    ``allow_remote_plain``; None when it is not. Host names other than localhost are not
    resolved (no lookup, no connection)."""
    protocol = scheduler_protocol(address)
    if protocol not in PLAIN_PROTOCOLS or allow_remote_plain:
        return None
    rest = address.partition("://")[2] if "://" in address else address
    try:
        host = urlsplit(f"scheme://{rest}").hostname or ""
    except ValueError:
        host = ""
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:
        loopback = host.lower() == "localhost"
    if loopback:
        return None
    return (f"refusing the dask scheduler at {address}: {protocol}:// is neither encrypted "
            f"nor authenticated, and whoever reaches that port can run code on the workers; "
            f"use a scheduler on this machine (127.0.0.1), a tls:// address, or allow it "
            f"explicitly (allow_remote_plain) on a network you trust (docs/cluster.md)")


def check_scheduler_address(address: str, allow_remote_plain: bool = False) -> None:
    """Refuse (:class:`ConfigError`) a plain scheduler off this machine unless
    ``allow_remote_plain`` (:func:`plain_remote_problem`): whoever reaches such a
    scheduler's port can run code on its workers and read the FMUs shipped to them
    (docs/cluster.md)."""
    problem = plain_remote_problem(address, allow_remote_plain)
    if problem is not None:
        raise ConfigError(problem)


def _no_password() -> bytes:
    """An encrypted key is refused, not prompted for on the terminal."""
    return b""


def tls_problem(address: str | None, ca_file: str | Path | None = None,
                cert_file: str | Path | None = None,
                key_file: str | Path | None = None) -> tuple[str, str] | None:
    """What is wrong with the coordinator's TLS files for the scheduler at ``address``, as
    (the key of :data:`TLS_KEYS` or ``"scheduler"``, a line), or None. A ``tls://`` or
    ``wss://`` scheduler needs ``ca_file`` (the cluster's CA, which signed the
    scheduler's certificate) and ``cert_file`` (the coordinator's certificate, signed by
    that CA: dask's TLS is mutual, the scheduler checks it as the coordinator checks the
    scheduler's), and ``key_file`` unless the certificate's file holds the key; each file
    must exist and they must load into a TLS context (python's ssl: no connection, no
    password prompt). TLS files with another scheduler (or none) are a mistake too."""
    given = {k: v for k, v in zip(TLS_KEYS, (ca_file, cert_file, key_file), strict=True)
             if v is not None}
    tls = address is not None and scheduler_protocol(address) in TLS_PROTOCOLS
    if not tls:
        if given:
            where = f"a {scheduler_protocol(address)}:// scheduler" if address else "no scheduler"
            return (next(iter(given)), f"TLS files go with a tls:// scheduler address; this "
                    f"run has {where} (docs/cluster.md)")
        return None
    for name in TLS_KEYS[:2]:
        if name not in given:
            return (name, f"a {scheduler_protocol(address)}:// scheduler needs tls_ca_file "
                    "(the cluster's CA certificate) and tls_cert_file (this machine's "
                    "certificate signed by that CA; its key in tls_key_file or in the same "
                    "file), all PEM (docs/cluster.md)")
    for name, value in given.items():
        if not Path(value).is_file():
            return (name, f"no such file: {value}")
    try:
        context = ssl.create_default_context(ssl.Purpose.SERVER_AUTH, cafile=str(ca_file))
    except (ssl.SSLError, OSError, ValueError) as exc:
        return ("tls_ca_file", f"{ca_file} is not a PEM CA certificate ({exc})")
    try:
        context.load_cert_chain(str(cert_file), None if key_file is None else str(key_file),
                                password=_no_password)
    except (ssl.SSLError, OSError, ValueError) as exc:
        return ("tls_cert_file" if key_file is None else "tls_key_file",
                f"cannot load the certificate {cert_file} with its private key "
                f"{key_file or '(in the same file)'}: a PEM certificate and the unencrypted "
                f"PEM key that belongs to it are needed ({exc})")
    return None


def cluster_problem(address: str | None, allow_remote_plain: bool = False,
                    ca_file: str | Path | None = None, cert_file: str | Path | None = None,
                    key_file: str | Path | None = None) -> tuple[str, str] | None:
    """What is wrong with a run's cluster settings, as (the ``[execution]`` key, a line),
    or None: a plain scheduler off this machine not explicitly allowed
    (:func:`plain_remote_problem`), then the TLS files (:func:`tls_problem`). Checked when
    a config is loaded: no lookup, no connection, nothing on disk."""
    if address is not None:
        refused = plain_remote_problem(address, allow_remote_plain)
        if refused is not None:
            return ("scheduler", refused)
    return tls_problem(address, ca_file, cert_file, key_file)


def check_cluster(where: str, address: str | None, allow_remote_plain: bool = False,
                  ca_file: str | Path | None = None, cert_file: str | Path | None = None,
                  key_file: str | Path | None = None) -> None:
    """:func:`cluster_problem` as a :class:`ConfigError`, ``<where>: [execution] <key>:
    <line>`` (the run config's check)."""
    problem = cluster_problem(address, allow_remote_plain, ca_file, cert_file, key_file)
    if problem is not None:
        raise ConfigError(f"{where}: [execution] {problem[0]}: {problem[1]}")


def _security(ca_file: str | Path, cert_file: str | Path, key_file: str | Path | None) -> Any:
    """dask's ``Security`` for a client of a TLS cluster: the coordinator's certificate,
    the cluster's CA, encryption required."""
    from distributed.security import Security

    return Security(tls_ca_file=str(ca_file), tls_client_cert=str(cert_file),
                    tls_client_key=None if key_file is None else str(key_file),
                    require_encryption=True)


class DaskExecutor(Executor):
    """dask.distributed: a scheduler at ``address`` ("tcp://host:port", "tls://host:port"),
    or a LocalCluster.

    Without an address a LocalCluster is started on 127.0.0.1 with ``n_workers``
    single-threaded worker processes and no dashboard, and closed with the executor.
    Workers must be able to import ``mcatune`` (same environment on every node), nothing
    else: with ``ship_files`` (the default) the files a spec names (FMUs, traces,
    mappings) are sent to the workers, once each, and the workers evaluate their own
    copies. The scheduler's allowed-failures is set to ``allowed_failures``. Each task
    runs in an isolated process on its dask worker (see the module docstring). A plain
    (unencrypted, unauthenticated) scheduler address off this machine is refused before
    any connection unless ``allow_remote_plain`` (:func:`check_scheduler_address`); a
    ``tls://`` one is reached with dask's ``Security`` from ``tls_ca_file``,
    ``tls_cert_file`` and ``tls_key_file`` (:func:`tls_problem` checks them first).
    """

    def __init__(self, address: str | None = None, n_workers: int | None = None,
                 connect_timeout_s: float = 30.0, ship_files: bool = True,
                 allowed_failures: int = ALLOWED_FAILURES,
                 no_workers_timeout_s: float = NO_WORKERS_TIMEOUT_S,
                 allow_remote_plain: bool = False, tls_ca_file: str | Path | None = None,
                 tls_cert_file: str | Path | None = None,
                 tls_key_file: str | Path | None = None, **options: Any) -> None:
        if address is not None:
            check_scheduler_address(address, allow_remote_plain)
        problem = tls_problem(address, tls_ca_file, tls_cert_file, tls_key_file)
        if problem is not None:
            raise ConfigError(f"{problem[0]}: {problem[1]}")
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
            security = (None if tls_ca_file is None
                        else _security(tls_ca_file, tls_cert_file, tls_key_file))  # type: ignore[arg-type]
            try:
                self.client = Client(address, timeout=connect_timeout_s, security=security)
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
        crashed: dict[int, str] = {}
        """Rows whose isolated process died once, and the dask worker it died on."""

        def submit() -> None:
            while todo and len(pending) < slots:
                i = todo.popleft()
                elsewhere = None
                if i in crashed:  # its retry: on another worker if there is one
                    elsewhere = [a for a in self.client.nthreads() if a != crashed[i]] or None
                fut = self.client.submit(_dask_task, spec, rows[i], self.timeout.limit_s(spec),
                                         self.options, files, pure=False, workers=elsewhere,
                                         allow_other_workers=elsewhere is not None)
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
                        r, where = fut.result()
                        if r.failure == FAILURE_CRASH and i not in crashed:
                            crashed[i] = where  # killed from outside, say: once more
                            todo.appendleft(i)
                            continue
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
