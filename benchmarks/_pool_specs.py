"""Specs for benchmarks/pool.py in an importable module (not ``__main__``), so that neither
pool has to run the benchmark script in its workers to unpickle them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Sphere:
    """A call that costs nothing (the pool's own cost per task), or that crashes (a real
    SIGSEGV) or hangs (a busy loop holding the GIL) above a value."""

    crash_above: float | None = None
    hang_above: float | None = None

    def load(self) -> Any:
        def call(x: np.ndarray) -> float:
            f = float(np.sum(np.asarray(x) ** 2))
            if self.crash_above is not None and f > self.crash_above:
                import ctypes

                ctypes.string_at(0)
            if self.hang_above is not None and f > self.hang_above:
                while True:
                    pass
            return f

        return call


def pebble_worker_init() -> None:
    """pebble's worker initializer: a session of its own (as our workers have, for
    ``killpg`` and to keep a terminal's Ctrl-C away; with the kernel's autogroup
    scheduling it also gives the worker a CPU share of its own on a loaded machine), and
    one native thread."""
    import os

    from mcatune.fmu.processes import limit_native_threads

    os.setsid()
    limit_native_threads()
