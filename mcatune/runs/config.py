"""The building blocks of the run config's schema (:class:`mcatune.runs.tune_config.TuneConfig`
is the schema; ``docs/config.md`` lists every table and key): the checked value types, the
key each field comes from, the trace tables' forms, and the one formatter that turns
pydantic's errors into one line naming the file, the key path and what was expected, e.g.
``configs/x.toml: [optimizer] max_evaluations: expected an integer >= 1, got "ten"``.

Types are strict: ``3.7`` is not an integer and ``"10"`` is not a number (an integer is
accepted where a number is expected); NaN and infinities are refused where a number is
finite by meaning. A field's ``description`` is what its error says was expected.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import AfterValidator, BeforeValidator, Field, ValidationError
from pydantic_core import PydanticCustomError

from mcatune.errors import ConfigError
from mcatune.evaluation.trace_specs import TraceSpec
from mcatune.tuning.optimizers import MULTI_OBJECTIVE_OPTIMIZERS, OPTIMIZERS

RUN_NAME_PATTERN = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9._-]*$")
"""A plain run name: letters, digits, ``-``, ``_`` and ``.``, not starting with a dot."""

EXECUTOR_KINDS = ("serial", "process", "dask")
AUTO_OPTIMIZER = "auto"
"""``[optimizer] names`` when none is given: the measured best for the problem's size."""


def check_run_name(name: Any) -> str:
    """``name`` if it is a plain folder name, else a ValueError saying which rule it breaks:
    a run and every file of it stay inside ``<output_dir>/<name>/``."""
    if not isinstance(name, str):
        raise ValueError("a run name (a string)")
    if not name:
        raise ValueError("a run name, not an empty string")
    if name in (".", ".."):
        raise ValueError(f"a plain run name, not {name!r}")
    if "/" in name or "\\" in name:
        raise ValueError("a plain run name without a path separator (/ or \\); put the "
                         "folder in output_dir")
    if name.startswith("."):
        raise ValueError("a run name that does not start with '.'")
    if not RUN_NAME_PATTERN.match(name):
        bad = sorted({c for c in name if not re.match(r"[A-Za-z0-9._-]", c)})
        raise ValueError("a run name of letters, digits, '-', '_' and '.' only (not "
                         + " ".join(repr(c) for c in bad) + ")")
    return name


def outside_range_without_value(names: Sequence[str] | None,
                                values: Mapping[str, Any] | None) -> str:
    """What is wrong with ``[search] outside_range`` (empty: nothing): each name it lists
    is an opt-in for the value ``[search] values`` fixes it at, so it must have one, once."""
    names = list(names or ())
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        return f"each name once ({', '.join(repeated)} given twice)"
    missing = [n for n in names if n not in (values or {})]
    if missing:
        return (f"names with a value in [search] values ({', '.join(missing)} has none: "
                "outside_range only lets a fixed value lie outside its declared range)")
    return ""


def _optimizer_names(names: tuple[str, ...]) -> tuple[str, ...]:
    known = [*OPTIMIZERS, *MULTI_OBJECTIVE_OPTIMIZERS]
    if names == (AUTO_OPTIMIZER,):  # chosen by the problem's size when the space is known
        return names
    if not names:
        raise ValueError(f"at least one optimizer name ({', '.join(known)})")
    for name in names:
        if name not in known:
            raise ValueError(f"names of known optimizers ({', '.join(known)}); "
                             f"{name!r} is not one")
    if len(set(names)) != len(names):
        raise ValueError("each optimizer once")
    return names


MAX_BOUND_MAGNITUDE = 1e12
"""The largest magnitude of a search bound: no washout parameter (a gain, a frequency in
rad/s, a time in s, a limit in m/s^2) is near it; beyond it a bound is a typo."""
MIN_RELATIVE_SPAN = 1e6 * float(np.finfo(float).eps)
"""The smallest span of a search bound relative to its magnitude (2.2e-10): below it the
optimizer's coordinates round to a handful of representable numbers."""
MIN_SPAN = 1e-12
"""The smallest absolute span of a search bound (no parameter is tuned finer)."""


def _pair(value: tuple[float, float]) -> tuple[float, float]:
    lo, hi = float(value[0]), float(value[1])
    if not lo < hi:
        raise ValueError("[lower, upper] with lower < upper")
    if max(abs(lo), abs(hi)) > MAX_BOUND_MAGNITUDE:
        raise ValueError(f"[lower, upper] within +-{MAX_BOUND_MAGNITUDE:g}")
    if hi - lo <= MIN_RELATIVE_SPAN * max(abs(lo), abs(hi)) or hi - lo < MIN_SPAN:
        raise ValueError(f"[lower, upper] with a span above float resolution (upper - lower "
                         f">= {MIN_SPAN:g} and > {MIN_RELATIVE_SPAN:.1e} x the larger "
                         "magnitude)")
    return lo, hi


def as_tuple(value: Any) -> Any:
    """A TOML list (or a Python list) as a tuple; a string as a tuple of one where a list
    of names is expected is left to the caller."""
    return tuple(value) if isinstance(value, list) else value


def _names(value: Any) -> Any:
    """A name or a list of names as a tuple."""
    return (value,) if isinstance(value, str) else as_tuple(value)


def as_path(value: Any) -> Any:
    """A string as a Path (a Python caller may give either)."""
    return Path(value) if isinstance(value, str) else value


def _scheduler_address(value: str) -> str:
    if not SCHEDULER_PATTERN.match(value):
        raise ValueError("a dask scheduler address such as tcp://host:8786")
    return value


SCHEDULER_PATTERN = re.compile(
    r"^(?:[a-z][a-z0-9+]*://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):\d{1,5}$")
"""A dask scheduler address: an optional protocol, a host (name, IPv4 or [IPv6]) and a
port, e.g. ``tcp://10.0.0.5:8786`` or ``localhost:8786``."""

MAX_COUNT = 1_000_000_000
"""The largest count of the config (evaluations, failures, tasks per worker)."""
MAX_SEED = 2**32 - 1
"""The largest seed (what every optimizer's generator takes)."""
DAY_S = 86_400.0
"""The longest timeout of one evaluation (``[execution] timeout_s``, ``first_timeout_s``)."""
MAX_RUN_TIME_S = 366 * DAY_S
"""The longest time budget of a run (``[optimizer] max_time_s``)."""
MAX_SOLVER_STEP_S = 1.0
"""The longest solver step: a washout or platform solved at steps over 1 s follows no
motion cue (their dynamics are 0.1 to 10 Hz); the trace's own step bounds it too (prepare)."""
MAX_WEIGHT = 1e12
"""The largest weight of a penalty or objective term."""
MAX_MEMORY_MIB = 2.0**30
"""The largest memory figure in MiB (1 PiB)."""

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Offset = Annotated[float, Field(ge=-100, le=100, allow_inf_nan=False)]
"""A head offset in m (no simulator's head sits 100 m from its platform's centre)."""
Weight = Annotated[float, Field(ge=0, le=MAX_WEIGHT, allow_inf_nan=False)]
Timeout = Annotated[float, Field(gt=0, le=DAY_S, allow_inf_nan=False)]
RunTime = Annotated[float, Field(gt=0, le=MAX_RUN_TIME_S, allow_inf_nan=False)]
MemoryMiB = Annotated[float, Field(gt=0, le=MAX_MEMORY_MIB, allow_inf_nan=False)]
Count = Annotated[int, Field(ge=1, le=MAX_COUNT)]
NonNegativeInt = Annotated[int, Field(ge=0, le=MAX_COUNT)]
Seed = Annotated[int, Field(ge=0, le=MAX_SEED)]
SolverStep = Annotated[float, Field(gt=0, le=MAX_SOLVER_STEP_S, allow_inf_nan=False)]
Text = Annotated[str, Field(min_length=1)]
SchedulerAddress = Annotated[Text, AfterValidator(_scheduler_address)]
RunName = Annotated[str, AfterValidator(check_run_name)]
Pair = Annotated[tuple[Finite, Finite], BeforeValidator(as_tuple), AfterValidator(_pair)]
Names = Annotated[tuple[Text, ...], BeforeValidator(as_tuple)]

OptimizerNames = Annotated[tuple[Text, ...], BeforeValidator(_names),
                           AfterValidator(_optimizer_names)]
PathValue = Annotated[Path, BeforeValidator(as_path)]
Step = Annotated[SolverStep | None, BeforeValidator(lambda v: None if v == "fmu" else v)]
"""A solver step in s; ``"fmu"`` in the config (None here): the FMU's own step."""


def key(where: str, default: Any = ..., description: str = "", **kw: Any) -> Any:
    """A TuneConfig field read from the config key ``where`` (``"table.key"``, or
    ``"table"`` for a field that is a whole table); ``description`` is what its error says
    was expected and what ``docs/config.md`` lists."""
    return Field(default, description=description, json_schema_extra={"key": where}, **kw)


# --- the trace tables ([trace], [validation]) -----------------------------------------

TRACE_ENTRY_KEYS = tuple(f.name for f in dataclasses.fields(TraceSpec))
"""Keys of one ``[[trace.files]]`` (or ``[[validation.files]]``) entry: a TraceSpec's."""
TRACE_DEFAULT_KEYS = tuple(k for k in TRACE_ENTRY_KEYS if k not in ("path", "label", "weight"))
"""Per-trace keys that may also stand in ``[trace]`` itself, for every trace of it."""
TRACE_FORMS = {"path": "one file", "paths": "a list of files (with optional weights)",
               "files": "[[<table>.files]] entries, one per trace"}
"""The three ways to give a table's traces (exactly one of them)."""
TRACE_KEYS = (*TRACE_FORMS, "label", "weights", *TRACE_DEFAULT_KEYS)
"""The trace keys of ``[trace]`` and ``[validation]``."""


def _path(value: str, base: Path) -> Path:
    p = Path(value)
    return p if p.is_absolute() else (base / p)


def trace_specs(table: Mapping[str, Any], section: str, base_dir: Path, where: str
                ) -> tuple[TraceSpec, ...]:
    """The traces of a ``[trace]`` or ``[validation]`` table (``docs/multitrace.md``):
    ``path = "a.csv"``, ``paths = [...]`` (with optional ``weights``) or ``[[<section>.files]]``
    entries; ``mapping``, ``start_s``, ``end_s``, ``fade_in_s``, ``prepend`` in the table
    apply to every trace, an entry's own keys win. Paths relative to ``base_dir``."""
    here = f"{where} [{section}]"
    forms = [k for k in TRACE_FORMS if k in table]
    if not forms:
        raise ConfigError(f"{here}: give the traces as path = \"...\", paths = [...] or "
                          f"[[{section}.files]] entries")
    if len(forms) > 1:
        raise ConfigError(f"{here}: give one of path, paths and files, not "
                          f"{' and '.join(forms)}")
    form = forms[0]
    if "label" in table and form != "path":
        raise ConfigError(f"{here}: label goes with path; with {form}, give each file its "
                          "label in [[" + section + ".files]]")
    if "weights" in table and form != "paths":
        raise ConfigError(f"{here}: weights goes with paths; with {form}, give weight per file"
                          if form == "files" else f"{here}: weights goes with paths")
    defaults = {k: table[k] for k in TRACE_DEFAULT_KEYS if k in table}
    entries: list[tuple[str, dict[str, Any]]] = []
    if form == "path":
        entries.append((f"{here} path", {"path": table["path"],
                                         **({"label": table["label"]} if "label" in table
                                            else {})}))
    elif form == "paths":
        paths = table["paths"]
        if isinstance(paths, str) or not isinstance(paths, Sequence) or not paths:
            raise ConfigError(f"{here}: paths must be a non-empty list of file names, got "
                              f"{paths!r}")
        weights = table.get("weights")
        if weights is not None and (isinstance(weights, str) or not isinstance(weights, Sequence)
                                    or len(weights) != len(paths)):
            raise ConfigError(f"{here}: weights must be a list of {len(paths)} numbers (one "
                              f"per path), got {weights!r}")
        for i, path in enumerate(paths):
            entry = {"path": path}
            if weights is not None:
                entry["weight"] = weights[i]
            entries.append((f"{here} paths[{i}]", entry))
    else:
        files = table["files"]
        if isinstance(files, Mapping) or not isinstance(files, Sequence) or not files:
            raise ConfigError(f"{here}: files must be [[{section}.files]] tables, one per trace")
        for i, entry in enumerate(files):
            at = f"{here} files[{i}]"
            if not isinstance(entry, Mapping):
                raise ConfigError(f"{at}: must be a table (path = ..., ...), got {entry!r}")
            unknown = sorted(set(entry) - set(TRACE_ENTRY_KEYS))
            if unknown:
                raise ConfigError(f"{at}: unknown key(s) {', '.join(unknown)} "
                                  f"(known: {', '.join(TRACE_ENTRY_KEYS)})")
            if "path" not in entry:
                raise ConfigError(f"{at}: path is missing")
            entries.append((at, dict(entry)))
    specs = []
    given_labels: dict[str, str] = {}
    for at, entry in entries:
        merged = {**defaults, **entry}
        for name in ("path", "mapping"):
            if name in merged and not isinstance(merged[name], str):
                raise ConfigError(f"{at}: {name} must be a file name, got {merged[name]!r}")
        if "prepend" in merged and not isinstance(merged["prepend"], bool):
            raise ConfigError(f"{at}: prepend must be true or false, got {merged['prepend']!r}")
        for name in ("weight", "start_s", "end_s", "fade_in_s"):
            value = merged.get(name)
            if value is not None and (isinstance(value, bool) or not isinstance(
                    value, int | float) or not math.isfinite(value)):
                raise ConfigError(f"{at}: {name} must be a finite number, got {value!r}")
        if "label" in merged:
            label = merged["label"]
            if not isinstance(label, str):
                raise ConfigError(f"{at}: label must be a string, got {label!r}")
            if label in given_labels:
                raise ConfigError(f"{at}: label {label!r} is already used by "
                                  f"{given_labels[label]}")
            given_labels[label] = at
        mapping = merged.get("mapping")
        try:
            specs.append(TraceSpec(
                path=_path(merged["path"], base_dir), label=merged.get("label", ""),
                weight=merged.get("weight", 1.0), start_s=merged.get("start_s"),
                end_s=merged.get("end_s"),
                mapping=_path(mapping, base_dir) if mapping else None,
                fade_in_s=merged.get("fade_in_s", 0.0), prepend=merged.get("prepend", False)))
        except ConfigError as exc:
            raise ConfigError(f"{at}: {exc}") from None
    return tuple(specs)


def as_specs(value: Any) -> tuple[TraceSpec, ...]:
    """Traces given programmatically: TraceSpecs, paths, or the plain dicts of
    :meth:`TraceSpec.describe` (a run's ``traces.json``)."""
    if value is None:
        return ()
    if isinstance(value, str | Path | TraceSpec | Mapping):
        value = [value]
    out = []
    for v in value:
        if isinstance(v, TraceSpec):
            out.append(v)
        elif isinstance(v, Mapping):
            out.append(TraceSpec(**{k: v[k] for k in TRACE_ENTRY_KEYS
                                    if k in v and v[k] is not None}))
        else:
            out.append(TraceSpec(Path(v)))
    return tuple(out)


def trace_entry(spec: TraceSpec) -> dict[str, Any]:
    """One trace as a resolved ``[[trace.files]]`` entry: every setting, the paths
    absolute (None: left out)."""
    out: dict[str, Any] = {"path": str(Path(spec.path).resolve()), "label": spec.label,
                           "weight": float(spec.weight)}
    for name in ("start_s", "end_s"):
        if getattr(spec, name) is not None:
            out[name] = float(getattr(spec, name))
    if spec.mapping is not None:
        out["mapping"] = str(Path(spec.mapping).resolve())
    out["fade_in_s"] = float(spec.fade_in_s)
    out["prepend"] = bool(spec.prepend)
    return out


# --- errors as one line -------------------------------------------------------------


def show(value: Any) -> str:
    """A value as the config would spell it (TOML-like: strings in double quotes)."""
    try:
        return json.dumps(value, default=str)
    except (TypeError, ValueError):
        return repr(value)


def walk(data: Any, loc: Sequence[Any]) -> tuple[list[str], Any]:
    """Follow ``loc`` through nested mappings: the key path up to the first non-mapping,
    and the value there."""
    path: list[str] = []
    node = data
    for part in loc:
        if isinstance(node, Mapping) and part in node:
            path.append(str(part))
            node = node[part]
        else:
            break
    return path, node


def expected(err: Mapping[str, Any], description: str) -> str:
    """What an error says was expected: a validator's own words, else the field's
    description, else pydantic's message."""
    if err["type"] in ("value_error", "assertion_error"):
        text = str(err.get("ctx", {}).get("error", err["msg"]))
        return text.removeprefix("Value error, ")
    return description or str(err["msg"]).lower()


def first_problem(exc: ValidationError) -> dict[str, Any]:
    """The first of pydantic's errors."""
    return dict(exc.errors(include_url=False)[0])


def one_line(text: str) -> str:
    """A message on one line (a value with a newline in it is shown escaped)."""
    return text.replace("\r", "\\r").replace("\n", "\\n")


def plain(value: Any) -> Any:
    """numpy scalars as Python numbers, in containers too (a Python caller's values)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(plain(v) for v in value)
    return value


def without_none(value: Any) -> Any:
    """``value`` with the None entries of its tables left out (TOML has no null: a key
    left out takes its default, which is None where None is a setting)."""
    if isinstance(value, dict):
        return {k: without_none(v) for k, v in value.items() if v is not None}
    return value


def problem(text: str, table: str, at: str) -> PydanticCustomError:
    """An error said as is, at ``[table] at`` (a key below the field's own)."""
    return PydanticCustomError("config_problem", "{problem}",
                               {"problem": text, "table": table, "at": at})
