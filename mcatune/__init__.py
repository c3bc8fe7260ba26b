"""mcatune: simulation-based tuning of motion cueing (washout) algorithms.

The scriptable API (:mod:`mcatune.api`, docs/api.md), imported on first use so that
``import mcatune`` stays light::

    import mcatune as mt

    ev = mt.evaluate({"ta_scale_y": 0.4}, "traces/lap_gt_car.csv")
    print(ev.fidelity, ev.limit_time_s.max())
    run = mt.tune("configs/demo.toml", name="scripted", max_evaluations=20)
    print(run.best)

``mt.evaluate`` is also the name of the module :mod:`mcatune.evaluate` (Python binds a
submodule to its package's attribute of the same name when it is imported, whatever was
there). So the module itself is made callable: ``mt.evaluate(params, trace, ...)`` calls
:func:`mcatune.api.evaluate`, and ``mt.evaluate.Evaluator`` is still the module's class,
whichever is imported first.
"""

from __future__ import annotations

import sys
import types
from typing import Any

__version__ = "0.1.0"

_API = {
    "simulator": "mcatune.api", "tune": "mcatune.api", "open_run": "mcatune.api",
    "build": "mcatune.api", "fmu_dir": "mcatune.api", "as_trace": "mcatune.api",
    "Evaluation": "mcatune.api", "Simulator": "mcatune.api", "Run": "mcatune.runs",
    "Best": "mcatune.runs", "continue_run": "mcatune.api", "verdict": "mcatune.api",
    "TuneConfig": "mcatune.tuning.run", "FitnessSpec": "mcatune.indicators",
    "WorkspaceSpec": "mcatune.workspace", "DEFAULT_WASHOUT": "mcatune.models",
    "DEFAULT_PLATFORM": "mcatune.models",
}
__all__ = ["__version__", "evaluate", *_API]


class _CallableEvaluateModule(types.ModuleType):
    """The class :mod:`mcatune.evaluate` gets: calling it is :func:`mcatune.api.evaluate`."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        from mcatune.api import evaluate

        return evaluate(*args, **kwargs)


class _Package(types.ModuleType):
    """The package's own class: makes :mod:`mcatune.evaluate` callable as it is bound."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name == "evaluate" and type(value) is types.ModuleType:
            value.__class__ = _CallableEvaluateModule
        super().__setattr__(name, value)


def __getattr__(name: str) -> Any:
    """``mt.evaluate`` and the rest of the API, imported when first used."""
    import importlib

    if name == "evaluate":
        return importlib.import_module("mcatune.evaluate")  # bound (and made callable) here
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'mcatune' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


sys.modules[__name__].__class__ = _Package
if "mcatune.evaluate" in sys.modules:  # imported before this package finished (reload)
    sys.modules[__name__].evaluate = sys.modules["mcatune.evaluate"]
