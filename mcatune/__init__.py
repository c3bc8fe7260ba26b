"""mcatune: simulation-based tuning of motion cueing (washout) algorithms.

The scriptable API (:mod:`mcatune.api`, docs/api.md), imported on first use so that
``import mcatune`` stays light::

    import mcatune as mt

    ev = mt.evaluate({"ta_scale_y": 0.4}, mt.examples.trace("lap_gt_car"))
    print(ev.fidelity, ev.limit_time_s.max())
    run = mt.tune(mt.examples.config("demo"), name="scripted", max_evaluations=20)
    print(run.best)

``mt.examples`` (:mod:`mcatune.examples`) holds the bundled traces and configs, from any
folder; a file of your own is named by its path instead (``"traces/lap_gt_car.csv"``).
"""

from __future__ import annotations

from typing import Any

from mcatune.version import __version__


def _names(module: str, *names: str) -> dict[str, str]:
    return dict.fromkeys(names, module)


_API = {
    **_names("mcatune.api.evaluation", "evaluate", "simulator", "resolve_fmu", "Evaluation",
             "Simulator"),
    **_names("mcatune.api.simulation", "simulate", "Simulation", "SimulatedTrace"),
    **_names("mcatune.api.traces", "as_trace", "trace"),
    **_names("mcatune.api.building", "build", "build_fmus", "fmu_dir"),
    **_names("mcatune.api.inspection", "inspect", "mapping_template", "Inspection"),
    **_names("mcatune.api.frequency", "bode", "Bode", "linear_model"),
    **_names("mcatune.api.runs", "load_config", "tune", "open_run", "continue_run", "verdict",
             "write_report"),
    **_names("mcatune.api.delivery", "export", "compare", "sensitivity"),
    **_names("mcatune.demo", "run_demo"),
    **_names("mcatune.runs.run", "Run", "Best"),
    **_names("mcatune.runs.tune_config", "TuneConfig"),
    **_names("mcatune.evaluation.fitness_spec", "FitnessSpec"),
    **_names("mcatune.evaluation.workspace", "WorkspaceSpec"),
    **_names("mcatune.models", "DEFAULT_WASHOUT", "DEFAULT_PLATFORM"),
}
"""Every name of ``mt.<name>`` and the module it is imported from on first use. No name
may be that of a subpackage or module of mcatune (``report``, ``demo``, ``builder``...):
importing one binds it to the package's attribute, which would shadow the function."""
__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    """``mt.evaluate`` and the rest of the API, imported when first used."""
    import importlib

    if name == "examples":  # the bundled traces and configs: a subpackage, data only
        return importlib.import_module("mcatune.examples")
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'mcatune' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__) | {"examples"})
