"""The executor a run's config names: serial, a local process pool, or dask."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

from mcatune.errors import ConfigError
from mcatune.fmu.processes import WorkerOptions
from mcatune.tuning.dask_executor import ALLOWED_FAILURES, DaskExecutor
from mcatune.tuning.executors import Executor, ProcessExecutor, SerialExecutor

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
    allow_remote_plain: bool | None = None,
    tls_ca_file: str | Path | None = None,
    tls_cert_file: str | Path | None = None,
    tls_key_file: str | Path | None = None,
    connect_timeout_s: float | None = None,
    **options: Any,
) -> Executor:
    """Build an executor from a run's config (``scheduler`` implies dask).

    ``timeout_s``: the per-evaluation limit in seconds (None: derived from the first
    evaluations, see the module docstring); ``in_process``: serial only, evaluate in this
    process (debugging, no isolation, no timeout); ``ship_files`` (default True) and
    ``allowed_failures`` (default :data:`ALLOWED_FAILURES`) and ``allow_remote_plain``
    (default False: a plain tcp:// scheduler off this machine is refused; False is
    accepted with any executor) and the TLS files of a ``tls://`` scheduler
    (``tls_ca_file``, ``tls_cert_file``, ``tls_key_file``) and ``connect_timeout_s``
    (default 30 s, to reach the scheduler): dask only, see
    :class:`DaskExecutor`; ``options``: the other :class:`WorkerOptions`
    (``first_timeout_s``, ``load_timeout_s``, ``max_memory_growth_mib``).
    """
    dask = scheduler is not None or kind == "dask"
    if scheduler is not None and kind not in ("dask", "process"):
        raise ConfigError(f"a scheduler address is only used with the dask executor, not {kind!r}")
    if in_process and kind != "serial":
        raise ConfigError(f"in_process is only for the serial executor, not {kind!r}")
    for name, value in (("ship_files", ship_files), ("allowed_failures", allowed_failures),
                        ("allow_remote_plain", allow_remote_plain or None),
                        ("tls_ca_file", tls_ca_file), ("tls_cert_file", tls_cert_file),
                        ("tls_key_file", tls_key_file),
                        ("connect_timeout_s", connect_timeout_s)):
        if value is not None and not dask:
            raise ConfigError(f"{name} is only for the dask executor, not {kind!r}")
    for name, value in (("ship_files", ship_files), ("allow_remote_plain", allow_remote_plain)):
        if value is not None and not isinstance(value, bool):
            raise ConfigError(f"{name} must be true or false, got {value!r}")
    unknown = sorted(set(options) - {f.name for f in fields(WorkerOptions)})
    if unknown:
        raise ConfigError(f"unknown executor option(s): {', '.join(unknown)}")
    options = {**options, "timeout_s": timeout_s, "max_tasks_per_child": max_tasks_per_child}
    if dask:
        return DaskExecutor(scheduler, n_workers,
                            ship_files=True if ship_files is None else ship_files,
                            allowed_failures=(ALLOWED_FAILURES if allowed_failures is None
                                              else allowed_failures),
                            allow_remote_plain=bool(allow_remote_plain),
                            tls_ca_file=tls_ca_file, tls_cert_file=tls_cert_file,
                            tls_key_file=tls_key_file,
                            connect_timeout_s=30.0 if connect_timeout_s is None
                            else connect_timeout_s, **options)
    if kind == "serial":
        return SerialExecutor(in_process, **options)
    if kind == "process":
        return ProcessExecutor(n_workers, **options)
    raise ConfigError(f"unknown executor {kind!r}; choose one of {', '.join(EXECUTORS)}")
