"""A command's first step: start the run's worker processes before its own imports.

``mcatune tune CONFIG`` spends its first second importing (pydantic, pandas, the config
model, cma); a worker spends its first ~0.8 s the same way (numpy, fmpy, the evaluation's
modules) and then loads the FMUs. :func:`prestart_for_config` starts the workers the
config's ``[execution]`` table asks for at once, with nothing but the TOML read, so both
happen at the same time on the two cores; the run's pool takes them
(:func:`mcatune.fmu.spares.prestart_workers`). This module imports nothing heavy itself.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any, NoReturn


def workers_for(config_path: str | Path, executor: str | None = None,
                n_workers: int | None = None, scheduler: str | None = None) -> int:
    """How many local workers the run of ``config_path`` will have, from its TOML and the
    command's options alone (TuneConfig's rules: ``kind`` "process" by default with one
    worker per CPU, capped there; serial 1; dask, a scheduler or ``in_process`` 0). 0 when
    the file cannot be read: the config's own load reports that."""
    try:
        data = tomllib.loads(Path(config_path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return 0
    execution: Any = data.get("execution", {})
    if not isinstance(execution, dict):
        return 0
    kind = executor or execution.get("kind", "process")
    if scheduler or execution.get("scheduler") or kind not in ("serial", "process"):
        return 0
    if kind == "serial":
        return 0 if execution.get("in_process") is True else 1
    cpus = os.cpu_count() or 1
    n = n_workers if n_workers is not None else execution.get("n_workers", cpus)
    return min(n, cpus) if isinstance(n, int) and not isinstance(n, bool) and n >= 1 else 0


def prestart_for_config(config_path: str | Path, executor: str | None = None,
                        n_workers: int | None = None, scheduler: str | None = None) -> int:
    """Start the workers :func:`workers_for` counts; how many were started. A guess that
    turns out wrong (the config refused, another executor) costs idle processes, stopped
    at exit."""
    n = workers_for(config_path, executor, n_workers, scheduler)
    if not n:
        return 0
    from mcatune.fmu.spares import prestart_workers  # lazy: 0.1 s (numpy); cli.run's exit

    return prestart_workers(n)


def end_process(code: int) -> NoReturn:
    """End this command-line process with exit status ``code`` now, without the
    interpreter's teardown.

    What the teardown does that matters is done first, in its order: the threads that are
    not daemons are joined the way the interpreter joins them, by ``threading._shutdown``
    (the ``threading._register_atexit`` hooks first, so that an idle
    ``concurrent.futures.ThreadPoolExecutor`` worker is told to end instead of being waited
    for for ever; then every non-daemon thread, also those started meanwhile: a record's
    background fsync), the atexit handlers run (the
    workers asked to stop are waited for and reaped, their FMU folders and the temporary
    folders removed: ``weakref.finalize`` runs there too, logging is flushed), then
    stdout and stderr are flushed. What is skipped is freeing every module's objects one
    by one: measured on the 2 shared cores (load ~8), ``python -c "import pandas"`` ends
    0.37 s after its last line, 0.03 s with ``os._exit``; after ``mcatune tune`` of the
    demo (pandas, scipy, numpy, casadi, pydantic, fmpy loaded) 0.7-1.2 s against 0.07-0.1 s.
    Every file the project writes is whole and closed by then (:mod:`mcatune.files`, the
    records closed when their search finishes). Only for the console command
    (:func:`mcatune.cli.run`); :func:`mcatune.cli.main` returns its code to a caller."""
    import atexit
    import sys

    try:
        _join_threads()
        atexit._run_exitfuncs()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed pipe (| head), a closed stream
                pass
        os._exit(code if isinstance(code, int) and 0 <= code <= 255 else 1)


def _join_threads() -> None:
    """Join the non-daemon threads as the interpreter's exit does (Py_FinalizeEx calls
    ``threading._shutdown`` before the atexit handlers). It is private, so where a Python
    lacks it (or this is not the main thread, which it would not join from) the same
    steps by hand: the threading atexit hooks (concurrent.futures' tells its idle workers
    to end), then each non-daemon thread until none is left."""
    import threading

    shutdown = getattr(threading, "_shutdown", None)
    if shutdown is not None and threading.current_thread() is threading.main_thread():
        shutdown()
        return
    for hook in reversed(getattr(threading, "_threading_atexits", ())):
        hook()
    while True:
        left = [t for t in threading.enumerate() if t is not threading.current_thread()
                and t is not threading.main_thread() and not t.daemon and t.is_alive()]
        if not left:
            return
        for thread in left:
            thread.join()
