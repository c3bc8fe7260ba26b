"""The run config's schema: every table and key a run config TOML accepts, with its type
and range, checked by pydantic v2 before anything else reads the file (``docs/runs.md``).

One formatter turns pydantic's errors into one line naming the file, the key path and what
was expected, e.g. ``configs/x.toml: [optimizer] max_evaluations: expected an integer >= 1,
got "ten"``. The same field types check a :class:`~mcatune.runs.tune.TuneConfig` built in
Python (:func:`check_tune_config`, called from its ``__post_init__``), so the two paths
cannot disagree.

What the schema checks: unknown tables and keys, types (strict: ``3.7`` is not an integer
and ``"10"`` is not a number; an integer is accepted where a number is expected), ranges
(budgets >= 1, steps and timeouts > 0, weights >= 0, bounds lower < upper) and plain run
names (:func:`check_run_name`). What it leaves to the specs that own the meaning, which give
one-line errors of their own: the trace tables' forms (``[trace]``, ``[validation]``:
:func:`mcatune.runs.tune.trace_specs`), the ``[workspace]`` values
(:class:`~mcatune.evaluation.workspace.WorkspaceSpec`), metric and DoF names
(:class:`~mcatune.evaluation.indicators.FitnessSpec`), multi-objective columns and rules, optimizer
options (checked by building each optimizer before the run folder exists), parameter
names (checked against the washout FMU by ``prepare``) and ``[platform] parameters``
(names and declared ranges, checked against the platform FMU by ``prepare``).
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)

from mcatune.errors import ConfigError
from mcatune.evaluation.cues import FalseCueSpec
from mcatune.evaluation.envelope import EnvelopeSpec

RUN_NAME_PATTERN = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9._-]*$")
"""A plain run name: letters, digits, ``-``, ``_`` and ``.``, not starting with a dot."""

EXECUTOR_KINDS = ("serial", "process", "dask")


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


def _optimizer_names(value: Any) -> Any:
    from mcatune.tuning.optimizers import MULTI_OBJECTIVE_OPTIMIZERS, OPTIMIZERS

    known = [*OPTIMIZERS, *MULTI_OBJECTIVE_OPTIMIZERS]
    names = [value] if isinstance(value, str) else list(value)
    if names == ["auto"]:  # chosen by the problem's size when the search space is known
        return value
    if not names:
        raise ValueError(f"at least one optimizer name ({', '.join(known)})")
    for name in names:
        if name not in known:
            raise ValueError(f"names of known optimizers ({', '.join(known)}); "
                             f"{name!r} is not one")
    if len(set(names)) != len(names):
        raise ValueError("each optimizer once")
    return value


def _pair(value: Any) -> Any:
    lo, hi = value
    if not lo < hi:
        raise ValueError("[lower, upper] with lower < upper")
    return value


def _desc(text: str) -> Any:
    return Field(default=None, description=text)


Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Count = Annotated[int, Field(ge=1)]
Text = Annotated[str, Field(min_length=1)]

SCHEDULER_PATTERN = re.compile(
    r"^(?:[a-z][a-z0-9+]*://)?(?:\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):\d{1,5}$")
"""A dask scheduler address: an optional protocol, a host (name, IPv4 or [IPv6]) and a
port, e.g. ``tcp://10.0.0.5:8786`` or ``localhost:8786``."""


def _scheduler_address(value: str) -> str:
    if not SCHEDULER_PATTERN.match(value):
        raise ValueError("a dask scheduler address such as tcp://host:8786")
    return value


SchedulerAddress = Annotated[Text, AfterValidator(_scheduler_address)]
RunName = Annotated[str, AfterValidator(check_run_name)]
Pair = Annotated[list[Finite], Field(min_length=2, max_length=2), AfterValidator(_pair)]
OptimizerNames = Annotated[Text | list[Text], AfterValidator(_optimizer_names)]


class _Table(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid")


class RunTable(_Table):
    name: RunName | None = _desc("a plain run name")
    output_dir: Text | None = _desc("a folder name (relative to the config)")
    seed: Annotated[int, Field(ge=0)] | None = _desc("an integer >= 0")


class _Traces(_Table):
    """The trace keys (their values are checked by ``trace_specs`` and ``TraceSpec``)."""

    path: Any = None
    paths: Any = None
    files: Any = None
    label: Any = None
    weights: Any = None
    mapping: Any = None
    start_s: Any = None
    end_s: Any = None
    fade_in_s: Any = None
    prepend: Any = None


class TraceTable(_Traces):
    aggregate: Any = None
    quantile: Any = None


class ValidationTable(_Traces):
    pass


Step = Positive | Literal["fmu"]


class WashoutTable(_Table):
    fmu: Text | None = _desc("a .fmu file name or a Modelica class name")
    solver_step_s: Step | None = _desc('a number of seconds > 0 (or "fmu": the FMU\'s own)')


class PlatformTable(_Table):
    fmu: Text | None = _desc("a .fmu file name or a Modelica class name")
    mapping: Text | None = _desc("a mapping TOML file name")
    head_offset_m: Annotated[list[Finite], Field(min_length=3, max_length=3)] | None = \
        _desc("[x, y, z]: three numbers in m")
    solver_step_s: Step | None = _desc('a number of seconds > 0 (or "fmu": the FMU\'s own)')
    parameters: dict[str, Finite] | None = _desc(
        "a number per platform FMU parameter, e.g. { stroke = 0.4 }")


class SearchTable(_Table):
    free: Literal["all"] | list[Text] | None = _desc('"all" or a list of parameter names')
    bounds: dict[str, Pair] | None = _desc(
        "[lower, upper] per parameter: two numbers, lower < upper")
    values: dict[str, Finite] | None = _desc("a number per parameter")
    outside_range: list[Text] | None = _desc(
        "a list of parameter names, each with a number in [search] values")

    @model_validator(mode="after")
    def _outside_range_has_values(self) -> SearchTable:
        missing = outside_range_without_value(self.outside_range, self.values)
        if missing:
            raise ValueError(missing)
        return self


class FitnessTable(_Table):
    metrics: Text | list[Text] | None = _desc("a list of metric names")
    dofs: Text | list[Text] | None = _desc("a list of DoF names")
    weights: dict[str, NonNegative] | None = _desc("a number >= 0 per DoF, metric or "
                                                   "'dof.metric'")
    mode: Text | None = _desc("a combination mode name")
    ed_window_s: Positive | None = _desc("a number of seconds > 0")
    thresholds: Literal["off"] | dict[str, NonNegative] | None = _desc(
        '"off" or a number >= 0 per DoF')
    compare: Literal["felt", "perceived"] | None = _desc('"felt" or "perceived"')


class OptimizerTable(_Table):
    names: OptimizerNames | None = _desc("a list of optimizer names")
    max_evaluations: Count | None = _desc("an integer >= 1")
    max_time_s: Positive | None = _desc("a number of seconds > 0")
    options: dict[str, dict[str, Any]] | None = _desc("a table of options per optimizer")
    objectives: Any = None
    select: Any = None


class ExecutionTable(_Table):
    kind: Literal["serial", "process", "dask"] | None = _desc(
        'one of "serial", "process", "dask"')
    n_workers: Count | None = _desc("an integer >= 1 (leave it out for one worker per CPU)")
    scheduler: SchedulerAddress | None = _desc(
        "a dask scheduler address such as tcp://host:8786")
    max_tasks_per_child: Count | None = _desc("an integer >= 1")
    timeout_s: Positive | None = _desc("a number of seconds > 0")
    first_timeout_s: Positive | None = _desc("a number of seconds > 0")
    in_process: bool | None = _desc("true or false")
    max_memory_growth_mib: Positive | None = _desc("a number of MiB > 0")
    ship_files: bool | None = _desc("true or false")
    allowed_failures: Annotated[int, Field(ge=0)] | None = _desc("an integer >= 0")


class FrequencyTable(_Table):
    criteria: Text | None = _desc('a criteria TOML file name or "default"')
    weight: NonNegative | None = _desc("a number >= 0")
    mode: Literal["penalty", "constraint"] | None = _desc('"penalty" or "constraint"')


class WorkspaceTable(_Table):
    """The keys of ``[workspace]`` (values checked by :class:`WorkspaceSpec`)."""

    mode: Any = None
    max_stroke_fraction: Any = None
    max_velocity_fraction: Any = None
    weight: Any = None
    pose_limits: Any = None


class ScreeningTable(_Table):
    """The keys of ``[screening]`` (values checked by
    :class:`mcatune.tuning.fidelity.ScreeningSpec`)."""

    decimation: Any = None
    washout_solver_step_s: Any = None
    platform_solver_step_s: Any = None
    policy: Any = None
    margin: Any = None
    top_k: Any = None


class RunConfigFile(_Table):
    """A run config TOML: its tables."""

    run: RunTable | None = None
    trace: TraceTable | None = None
    validation: ValidationTable | None = None
    washout: WashoutTable | None = None
    platform: PlatformTable | None = None
    search: SearchTable | None = None
    fitness: FitnessTable | None = None
    optimizer: OptimizerTable | None = None
    execution: ExecutionTable | None = None
    frequency: FrequencyTable | None = None
    workspace: WorkspaceTable | None = None
    screening: ScreeningTable | None = None
    false_cues: FalseCueSpec | None = None
    envelope: EnvelopeSpec | None = None

    @model_validator(mode="after")
    def _in_process_is_serial(self) -> RunConfigFile:
        exe = self.execution
        if exe is not None and exe.in_process and (exe.kind or "process") != "serial":
            raise ValueError('[execution] in_process is only for kind = "serial"')
        return self


TABLES: dict[str, type[_Table]] = {
    name: info.annotation.__args__[0]  # type: ignore[union-attr]
    for name, info in RunConfigFile.model_fields.items()
}
"""Each table's model by name."""


def table_keys(table: str) -> tuple[str, ...]:
    """The keys ``[table]`` accepts."""
    return tuple(TABLES[table].model_fields)


# --- errors as one line -------------------------------------------------------------


def show(value: Any) -> str:
    """A value as the config would spell it (TOML-like: strings in double quotes)."""
    try:
        return json.dumps(value, default=str)
    except (TypeError, ValueError):
        return repr(value)


def _describe(model: type[BaseModel], name: str) -> str:
    info = model.model_fields.get(name)
    return (info.description or "") if info is not None else ""


def _walk(data: Any, loc: Sequence[Any]) -> tuple[list[str], Any]:
    """Follow ``loc`` through the tables: the key path up to the first list, the value."""
    path: list[str] = []
    node = data
    for part in loc:
        if isinstance(node, Mapping) and part in node:
            path.append(str(part))
            node = node[part]
        else:
            break
    return path, node


def _expected(err: Mapping[str, Any], model: type[BaseModel], field: str) -> str:
    if err["type"] in ("value_error", "assertion_error"):
        text = str(err.get("ctx", {}).get("error", err["msg"]))
        return text.removeprefix("Value error, ")
    return _describe(model, field) or err["msg"].lower()


def format_validation_error(exc: ValidationError, data: Mapping[str, Any], where: str) -> str:
    """The first of pydantic's errors of a run config as one line: file, key path, what was
    expected, what was given."""
    err = exc.errors(include_url=False)[0]
    loc = list(err["loc"])
    if not loc:  # a model-level rule
        return f"{where}: {_expected(err, RunConfigFile, '')}"
    table = str(loc[0])
    if err["type"] == "extra_forbidden" and len(loc) == 1:
        return (f"{where}: [{table}]: unknown table (known: "
                f"{', '.join('[' + t + ']' for t in TABLES)})")
    model = TABLES.get(table)
    if model is SearchTable and len(loc) == 1 and err["type"] == "value_error":
        # the table's one rule across keys (outside_range against values)
        return (f"{where}: [search] outside_range: expected {_expected(err, model, '')}, "
                f"got {show(data[table].get('outside_range'))}")
    if model is None or len(loc) == 1:
        return (f"{where}: [{table}]: expected a table (key = value lines), got "
                f"{show(data.get(table))}")
    key = str(loc[1])
    if err["type"] == "extra_forbidden" and len(loc) == 2:
        return (f"{where}: [{table}] {key}: unknown key (known: "
                f"{', '.join(model.model_fields)})")
    path, value = _walk(data, loc)
    return (f"{where}: [{table}] {'.'.join(path[1:]) or key}: "
            f"expected {_expected(err, model, key)}, got {show(value)}")


def validate_config(data: Mapping[str, Any], where: str) -> RunConfigFile:
    """The run config ``data`` (a parsed TOML) checked by the schema; a ConfigError of one
    line on the first problem."""
    try:
        return RunConfigFile.model_validate(dict(data))
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, data, where)) from None


# --- the same checks for a TuneConfig built in Python -------------------------------

FIELD_KEYS: dict[str, str] = {
    "name": "[run] name",
    "seed": "[run] seed",
    "washout_solver_step_s": "[washout] solver_step_s",
    "platform_solver_step_s": "[platform] solver_step_s",
    "head_offset_m": "[platform] head_offset_m",
    "platform_parameters": "[platform] parameters",
    "outside_range": "[search] outside_range",
    "bounds": "[search] bounds",
    "values": "[search] values",
    "optimizers": "[optimizer] names",
    "max_evaluations": "[optimizer] max_evaluations",
    "max_time_s": "[optimizer] max_time_s",
    "executor": "[execution] kind",
    "n_workers": "[execution] n_workers",
    "scheduler": "[execution] scheduler",
    "max_tasks_per_child": "[execution] max_tasks_per_child",
    "timeout_s": "[execution] timeout_s",
    "first_timeout_s": "[execution] first_timeout_s",
    "in_process": "[execution] in_process",
    "max_memory_growth_mib": "[execution] max_memory_growth_mib",
    "ship_files": "[execution] ship_files",
    "allowed_failures": "[execution] allowed_failures",
    "omct_weight": "[frequency] weight",
    "omct_mode": "[frequency] mode",
}
"""Which config key each checked TuneConfig field comes from (named in its errors)."""


class TuneConfigFields(BaseModel):
    """The checked fields of a TuneConfig, with the config file's types."""

    model_config = ConfigDict(strict=True, extra="ignore")

    name: RunName = Field(description="a plain run name")
    seed: Annotated[int, Field(ge=0)] = Field(description="an integer >= 0")
    washout_solver_step_s: Positive | None = Field(description="a number of seconds > 0")
    platform_solver_step_s: Positive | None = Field(description="a number of seconds > 0")
    head_offset_m: Annotated[list[Finite], Field(min_length=3, max_length=3)] = Field(
        description="[x, y, z]: three numbers in m")
    bounds: dict[str, Pair] = Field(
        description="[lower, upper] per parameter: two numbers, lower < upper")
    values: dict[str, Finite] = Field(description="a number per parameter")
    platform_parameters: dict[str, Finite] = Field(
        description="a number per platform FMU parameter")
    outside_range: list[Text] = Field(description="a list of parameter names")
    optimizers: OptimizerNames = Field(description="a list of optimizer names")
    max_evaluations: Count | None = Field(description="an integer >= 1")
    max_time_s: Positive | None = Field(description="a number of seconds > 0")
    executor: Literal["serial", "process", "dask"] = Field(
        description='one of "serial", "process", "dask"')
    n_workers: Count | None = Field(
        description="an integer >= 1 (None for one worker per CPU)")
    scheduler: SchedulerAddress | None = Field(
        description="a dask scheduler address such as tcp://host:8786")
    max_tasks_per_child: Count | None = Field(description="an integer >= 1")
    timeout_s: Positive | None = Field(description="a number of seconds > 0")
    first_timeout_s: Positive | None = Field(description="a number of seconds > 0")
    in_process: bool = Field(description="true or false")
    max_memory_growth_mib: Positive | None = Field(description="a number of MiB > 0")
    ship_files: bool | None = Field(description="true or false")
    allowed_failures: Annotated[int, Field(ge=0)] | None = Field(
        description="an integer >= 0")
    omct_weight: NonNegative = Field(description="a number >= 0")
    omct_mode: Literal["penalty", "constraint"] = Field(description='"penalty" or "constraint"')


def _plain(value: Any) -> Any:
    """Tuples as lists, numpy scalars as Python numbers (the file's types)."""
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if hasattr(value, "item") and not isinstance(value, bool | int | float | str):
        try:
            return value.item()
        except (TypeError, ValueError):
            return value
    return value


def check_tune_config(fields: Mapping[str, Any], where: str = "TuneConfig") -> None:
    """ConfigError (one line: the field, its config key, what was expected) when a field of
    a TuneConfig breaks the schema; also when it has neither budget."""
    data = {k: _plain(fields[k]) for k in TuneConfigFields.model_fields if k in fields}
    try:
        TuneConfigFields.model_validate(data)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        field = str(err["loc"][0])
        path, value = _walk(data, err["loc"])
        key = FIELD_KEYS.get(field, field)
        sub = "." + ".".join(path[1:]) if len(path) > 1 else ""
        raise ConfigError(f"{where} {field} ({key}{sub}): expected "
                          f"{_expected(err, TuneConfigFields, field)}, got {show(value)}"
                          ) from None
    missing = outside_range_without_value(data.get("outside_range"), data.get("values"))
    if missing:
        raise ConfigError(f"{where} outside_range ([search] outside_range): expected {missing}, "
                          f"got {show(data.get('outside_range'))}")
    if fields.get("max_evaluations") is None and fields.get("max_time_s") is None:
        raise ConfigError(f"{where}: [optimizer] needs max_evaluations or max_time_s")
    if fields.get("in_process") and fields.get("executor") != "serial":
        raise ConfigError(f'{where}: [execution] in_process is only for kind = "serial"')

