"""mcatune: simulation-based tuning of motion cueing (washout) algorithms.

The scriptable API (:mod:`mcatune.api`, docs/api.md), imported on first use so that
``import mcatune`` stays light::

    import mcatune as mt

    ev = mt.evaluate({"ta_scale_y": 0.4}, "traces/lap_gt_car.csv")
    print(ev.fidelity, ev.limit_time_s.max())
    run = mt.tune("configs/demo.toml", name="scripted", max_evaluations=20)
    print(run.best)
"""

from __future__ import annotations

from typing import Any

from mcatune.version import __version__

_API = {
    "evaluate": "mcatune.api",
    "simulator": "mcatune.api", "tune": "mcatune.api", "open_run": "mcatune.api",
    "build": "mcatune.api", "fmu_dir": "mcatune.api", "as_trace": "mcatune.api",
    "Evaluation": "mcatune.api", "Simulator": "mcatune.api", "Run": "mcatune.runs.run",
    "Best": "mcatune.runs.run", "continue_run": "mcatune.api", "verdict": "mcatune.api",
    "TuneConfig": "mcatune.runs.tune", "FitnessSpec": "mcatune.evaluation.indicators",
    "WorkspaceSpec": "mcatune.evaluation.workspace", "DEFAULT_WASHOUT": "mcatune.models",
    "DEFAULT_PLATFORM": "mcatune.models",
}
__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    """``mt.evaluate`` and the rest of the API, imported when first used."""
    import importlib

    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'mcatune' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
