"""Named washout parameter sets: a run's best (overall or one optimizer's), a parameter file
(TOML or JSON) or the washout FMU's defaults, each complete (every tunable parameter) and
checked against the washout FMU's parameter names and ranges.

A parameter file is one of:

- the JSON this package exports (``{"parameters": [{"name": ..., "value": ...}, ...]}``);
- a mapping ``{"parameters": {name: value}}`` (JSON) or a ``[parameters]`` table (TOML);
- a flat mapping ``name = value`` (TOML) or ``{name: value}`` (JSON).

Names the file does not give keep the FMU's defaults.
"""

from __future__ import annotations

import difflib
import json
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcatune.errors import ConfigError, FmuError, RunError
from mcatune.fmu.parameters import Parameter, tunable_parameters
from mcatune.models import DEFAULT_WASHOUT
from mcatune.runs.run import Run
from mcatune.runs.tune_config import resolve_fmu

DEFAULTS = "defaults"
"""The word that names the washout FMU's own defaults as a parameter set."""

PARAMETER_FILE_SUFFIXES = (".toml", ".json")


@dataclass(frozen=True)
class ParameterSet:
    """A complete washout parameter set with where it came from.

    ``values`` has every tunable parameter of ``washout_fmu`` (``parameters`` describes
    them: unit, declared range, default, description). For a run, ``free`` and
    ``search_bounds`` are what the run searched, ``fitness`` what it recorded for this set
    and ``config`` the run's config (trace, platform, fitness, solver steps)."""

    label: str
    source: str
    values: dict[str, float]
    parameters: tuple[Parameter, ...]
    washout_fmu: Path
    free: tuple[str, ...] = ()
    search_bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    fitness: float | None = None
    config: Any = None  # TuneConfig of a run
    optimizer: str | None = None
    run_dir: Path | None = None

    @property
    def defaults(self) -> dict[str, float]:
        """The washout FMU's defaults, by name."""
        return {p.name: p.default for p in self.parameters}

    @property
    def changed(self) -> dict[str, float]:
        """The values that differ from the FMU's defaults."""
        d = self.defaults
        return {k: v for k, v in self.values.items() if v != d.get(k)}


def washout_parameters(washout_fmu: Path) -> tuple[Parameter, ...]:
    """The washout FMU's tunable parameters (name, range, default, unit, description)."""
    import fmpy

    path = Path(washout_fmu)
    if not path.is_file():
        raise FmuError(f"FMU not found: {path}")
    try:
        md = fmpy.read_model_description(str(path))
    except Exception as exc:  # fmpy raises bare Exceptions for malformed files
        raise FmuError(f"cannot read the model description of {path}: {exc}") from exc
    params = tuple(tunable_parameters(md))
    if not params:
        raise FmuError(f"{path} has no tunable Real parameters with finite min and max")
    return params


def default_washout_fmu() -> Path:
    """The project's washout FMU (built from mcatune/modelica/ if missing)."""
    from mcatune.builder import (
        ensure_fmu,  # lazy: +0.5 s on import (casadi, pymoca): only to build an FMU
    )

    return ensure_fmu(DEFAULT_WASHOUT)


def complete_values(given: Mapping[str, float], parameters: tuple[Parameter, ...],
                    where: str) -> dict[str, float]:
    """Defaults updated with ``given``; an unknown name or a value outside its declared
    range is a ConfigError naming ``where``."""
    by_name = {p.name: p for p in parameters}
    unknown = [n for n in given if n not in by_name]
    if unknown:
        hints = []
        for n in unknown:
            close = difflib.get_close_matches(n, list(by_name), n=3)
            hints.append(f"{n} (did you mean {', '.join(repr(c) for c in close)}?)"
                         if close else n)
        raise ConfigError(f"{where}: unknown washout parameter(s) {'; '.join(hints)}")
    out = {p.name: p.default for p in parameters}
    for name, value in given.items():
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: {name} = {value!r} is not a number") from None
        p = by_name[name]
        if not math.isfinite(v) or not p.lower <= v <= p.upper:
            raise ConfigError(f"{where}: {name} = {v!r} lies outside its range "
                              f"[{p.lower:g}, {p.upper:g}]")
        out[name] = v
    return out


def defaults_set(washout_fmu: Path | None = None) -> ParameterSet:
    """The washout FMU's own defaults."""
    fmu = Path(washout_fmu) if washout_fmu else default_washout_fmu()
    params = washout_parameters(fmu)
    return ParameterSet(label=DEFAULTS, source=f"defaults of {fmu.name}",
                        values={p.name: p.default for p in params}, parameters=params,
                        washout_fmu=fmu)


def _read_mapping(path: Path) -> Mapping[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        kind = "TOML" if path.suffix == ".toml" else "JSON"
        raise ConfigError(f"{path}: invalid {kind} ({exc})") from None
    if not isinstance(data, Mapping):
        raise ConfigError(f"{path}: expected a table of parameter values")
    return data


def parameter_values_of(data: Mapping[str, Any], where: str) -> dict[str, Any]:
    """The ``name -> value`` pairs of a parameter file's content (formats in the module
    docstring)."""
    table = data.get("parameters", data)
    if isinstance(table, list):  # our JSON export: a list of {name, value, ...}
        out = {}
        for i, row in enumerate(table):
            if not (isinstance(row, Mapping) and "name" in row and "value" in row):
                raise ConfigError(f"{where}: parameters[{i}] needs a name and a value")
            out[str(row["name"])] = row["value"]
        return out
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: 'parameters' must be a table or a list")
    nested = [k for k, v in table.items() if isinstance(v, Mapping | list)]
    if nested:
        raise ConfigError(f"{where}: {nested[0]!r} is a table, not a parameter value "
                          "(give name = value pairs, optionally under [parameters])")
    return dict(table)


def load_parameter_file(path: str | Path, washout_fmu: Path | None = None) -> ParameterSet:
    """A parameter set from a TOML or JSON file (formats in the module docstring)."""
    path = Path(path)
    if path.suffix not in PARAMETER_FILE_SUFFIXES:
        raise ConfigError(f"{path}: a parameter file must be .toml or .json")
    if not path.is_file():
        raise ConfigError(f"parameter file not found: {path}")
    fmu = Path(washout_fmu) if washout_fmu else default_washout_fmu()
    params = washout_parameters(fmu)
    given = parameter_values_of(_read_mapping(path), str(path))
    values = complete_values(given, params, str(path))
    return ParameterSet(label=path.stem, source=f"file {path}", values=values,
                        parameters=params, washout_fmu=fmu)


def run_best_set(run_dir: str | Path, optimizer: str | None = None) -> ParameterSet:
    """The best set of a run (its summary's; of an unfinished run, the best optimizer's so
    far), or of one of its optimizers. The run's config comes with it."""
    run = Run.open(run_dir)
    cfg = run.config
    if optimizer is not None and optimizer not in cfg.optimizers:
        raise ConfigError(f"run {run.name} has no optimizer {optimizer!r} (its "
                          f"optimizers: {', '.join(cfg.optimizers)})")
    best = run.best if optimizer is None else run.optimizer_best(optimizer)
    if best is None:
        who = f"optimizer {optimizer} of run {run.name}" if optimizer else f"run {run.name}"
        raise RunError(f"{who} has no recorded evaluation yet")
    washout = resolve_fmu(cfg.washout_fmu, cfg.base_dir)
    params = washout_parameters(washout)
    values = complete_values(best.parameters, params, f"run {run.name}")
    declared = {p.name: (p.lower, p.upper) for p in params}
    free = tuple(cfg.free) if cfg.free is not None else tuple(declared)
    bounds = {n: tuple(cfg.bounds.get(n, declared[n])) for n in free if n in declared}
    summary = run.summary
    label = run.name if summary is not None and best.optimizer == summary.best_optimizer \
        else f"{run.name}:{best.optimizer}"
    return ParameterSet(label=label, source=f"run {run.directory} ({best.optimizer})",
                        values=values, parameters=params, washout_fmu=washout, free=free,
                        search_bounds=bounds, fitness=best.fitness, config=cfg,
                        optimizer=best.optimizer, run_dir=run.directory)


def parameter_set(spec: str | Path, washout_fmu: Path | None = None,
                  optimizer: str | None = None) -> ParameterSet:
    """A run directory, a parameter file (.toml/.json) or "defaults" as a parameter set.

    ``washout_fmu`` is the washout the file's and the defaults' names are checked against
    (default: the project's); a run brings its own."""
    text = str(spec)
    if text == DEFAULTS:
        return defaults_set(washout_fmu)
    path = Path(text)
    if path.is_dir():
        return run_best_set(path, optimizer)
    if path.suffix in PARAMETER_FILE_SUFFIXES:
        return load_parameter_file(path, washout_fmu)
    raise RunError(f"run directory not found: {text} (expected a run directory, a "
                   f"parameter file .toml/.json or {DEFAULTS!r})")
