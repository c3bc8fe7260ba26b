"""A cheap spec for the executor tests: an analytic function standing in for the FMUs,
with faults on demand (a model error, a real SIGSEGV, a hang, a leak, a killed parent).

Imported by the tests as ``analytic_spec`` (pytest puts tests/ on ``sys.path``); the worker
processes find it the same way (they take the coordinator's ``sys.path``), and the
``dask worker`` processes of tests/test_distributed.py through ``PYTHONPATH``.
"""

from __future__ import annotations

import hashlib
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mcatune.errors import ConfigError, FmuError
from mcatune.tuning.optimizers.testfunctions import FUNCTIONS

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
    only. ``kill_once_above`` with ``kill_once_marker`` (a file path): the first call above
    the value creates the file and SIGKILLs its own process (a process killed from outside
    by no fault of the set: the OOM killer, an operator); calls after it, in any process,
    run normally. ``data_file``: a file read when loading (a trace, say); each value then has
    ``data_path`` (the path opened, after any relocation) and ``data_sha256``.
    """

    function: str = "sphere"
    sleep_s: float = 0.0
    fail_above: float | None = None
    crash_above: float | None = None
    hang_above: float | None = None
    leak_mib: float = 0.0
    kill_parent_above: float | None = None
    kill_once_above: float | None = None
    kill_once_marker: str = ""
    data_file: Path | None = None

    def load(self) -> Callable[[np.ndarray], dict[str, Any]]:
        global _ANALYTIC_LOADS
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
            if spec.kill_once_above is not None and f > spec.kill_once_above:
                try:
                    with open(spec.kill_once_marker, "x"):
                        pass
                except FileExistsError:
                    pass
                else:
                    os.kill(os.getpid(), signal.SIGKILL)
            if spec.fail_above is not None and f > spec.fail_above:
                raise FmuError(f"analytic test failure: f = {f} > {spec.fail_above}")
            return {"fitness": f, "pid": pid, "load": load_number, **data}

        return evaluate
