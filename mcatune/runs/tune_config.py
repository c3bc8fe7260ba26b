"""The run config's schema and a tuning run's resolved settings: :class:`TuneConfig`, a
pydantic model whose fields are every key of every table of a run config TOML, declared
once (``docs/config.md`` is generated from it: :func:`config_reference`).

Each field names the config key it is read from (``key("optimizer.max_evaluations", ...)``
in :mod:`mcatune.runs.config`); the tables a file gives are mapped onto the fields, checked
and resolved in one step of the model (:meth:`TuneConfig._resolve`: paths against the
config's folder, the file's defaults, the traces' forms, the envelope's trace ranges), and
:meth:`TuneConfig.model_dump` gives the tables back, every setting explicit and every path
absolute: a run's ``config.toml`` is :meth:`TuneConfig.to_toml` (tomli-w), and it reads back
to an equal config. A bad value is one line naming the file and the key path
(``x.toml: [run] seed: expected an integer >= 0, got -1``); built in Python, the field and
its key (``TuneConfig seed ([run] seed): ...``).

What the schema leaves to the stages that own the meaning (each with one-line errors):
parameter names and ranges (checked against the washout FMU by ``prepare``), ``[platform]
parameters`` (names and declared ranges, against the platform FMU), the FMU contracts.
"""

from __future__ import annotations

import dataclasses
import os
import tomllib
import typing
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

import tomli_w
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    InstanceOf,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    field_serializer,
    field_validator,
    model_serializer,
    model_validator,
)

from mcatune.build_hash import DEFAULT_MODELICA_DIR, mo_files
from mcatune.errors import ConfigError, McatuneError
from mcatune.evaluation.cues import FalseCueSpec
from mcatune.evaluation.envelope import EnvelopeSpec
from mcatune.evaluation.evaluate import same_path
from mcatune.evaluation.fitness_spec import FitnessSpec
from mcatune.evaluation.missing_cues import MissingCueSpec
from mcatune.evaluation.trace_specs import (
    DEFAULT_AGGREGATE,
    DEFAULT_PLATFORM_SOLVER_STEP_S,
    DEFAULT_QUANTILE,
    DEFAULT_WASHOUT_SOLVER_STEP_S,
    TraceSpec,
    check_aggregate,
    unique_labels,
)
from mcatune.evaluation.workspace import WorkspaceSpec
from mcatune.fmu.freshness import ensure_fmu
from mcatune.models import DEFAULT_PLATFORM, DEFAULT_WASHOUT
from mcatune.runs.config import (
    AUTO_OPTIMIZER,
    TRACE_DEFAULT_KEYS,
    TRACE_FORMS,
    TRACE_KEYS,
    Count,
    Finite,
    MemoryMiB,
    Names,
    NonNegativeInt,
    Offset,
    OptimizerNames,
    Pair,
    PathValue,
    RunName,
    RunTime,
    SchedulerAddress,
    Seed,
    Step,
    Text,
    Timeout,
    Weight,
    as_specs,
    as_tuple,
    expected,
    first_problem,
    key,
    one_line,
    outside_range_without_value,
    plain,
    problem,
    show,
    trace_entry,
    trace_specs,
    walk,
    without_none,
)
from mcatune.tuning.dask_executor import TLS_KEYS, check_cluster
from mcatune.tuning.fidelity import ScreeningSpec
from mcatune.tuning.optimizers import (
    MULTI_OBJECTIVE_OPTIMIZERS,
    default_method,
    default_options,
    option_model,
    option_problem,
)
from mcatune.tuning.pareto import OBJECTIVE_COLUMNS, SELECTION_RULES
from mcatune.tuning.record_file import CONSTRAINT_VIOLATION

PROJECT_ROOT = Path(__file__).resolve().parents[2]
"""The checkout (the demo's configs)."""
DEFAULT_OBJECTIVES = ("fidelity", "peak_stroke_fraction")
"""What a multi-objective run trades by default: fidelity against the stroke it takes."""
DEFAULT_SELECT = "best_feasible"
VIOLATION_COLUMN = CONSTRAINT_VIOLATION
DEFAULT_MAX_EVALUATIONS = 200
"""``[optimizer] max_evaluations`` when the config gives no budget at all."""


def resolve_fmu(spec: str, base: Path) -> Path:
    """An FMU from a config value: a path to a ``.fmu`` file (relative to the config), or
    a Modelica class name of ``mcatune/modelica/``, built on first use."""
    if spec.endswith(".fmu"):
        path = Path(spec)
        path = path if path.is_absolute() else (base / path)
        if not path.exists():
            hint = ""
            if DEFAULT_MODELICA_DIR.is_dir() and any(
                    f.stem == path.stem for f in mo_files(DEFAULT_MODELICA_DIR)):
                hint = (f" (it is one of ours: build it with "
                        f"`mcatune build <Package>.{path.stem}`)")
            raise ConfigError(f"FMU not found: {path}{hint}")
        return path.resolve()
    return ensure_fmu(spec)


class ConfigWarning(UserWarning):
    """A config value the run changes to one it can use (said once, when it is read)."""


def usable_workers(executor: str, scheduler: str | None) -> int | None:
    """The most workers ``executor`` can use here: the machine's CPUs for a process pool
    or a local dask cluster (each worker a process busy on one evaluation), None where the
    cluster decides (a dask scheduler) or the count does nothing (serial)."""
    if executor == "process" or (executor == "dask" and scheduler is None):
        return os.cpu_count() or 1
    return None


def _fmu_value(spec: str, base: Path) -> str:
    if spec.endswith(".fmu"):
        p = Path(spec)
        return str((p if p.is_absolute() else base / p).resolve())
    return spec


class TuneConfig(BaseModel):
    """A tuning run's settings: the run config's schema (every key of every table, with
    its type, range and default) and, once validated, the run's resolved settings.

    Read a file with :meth:`from_toml`, its parsed tables with :meth:`from_tables` (or
    ``TuneConfig.model_validate(tables, context=...)``); build one in Python with field
    names (``TuneConfig(name="x", trace_path=p, max_evaluations=50)``) and change one with
    :meth:`replace`: the same checks run every way."""

    model_config = ConfigDict(frozen=True, strict=True, extra="forbid",
                              arbitrary_types_allowed=True)

    base_dir: PathValue = Field(default_factory=Path.cwd, exclude=True, description=(
        "where the config's relative paths start (the config file's folder)"))
    config_text: str = Field("", exclude=True, description="the config file's text")
    name: RunName = key("run.name", description="a plain run name")
    output_dir: PathValue = key("run.output_dir", default_factory=lambda: Path.cwd() / "runs",
                                description="a folder name (relative to the config)")
    seed: Seed = key("run.seed", 1, "an integer >= 0 (at most 4294967295)")
    trace_path: PathValue | None = Field(None, exclude=True, description=(
        "the first tuning trace's file; another file than the first trace's makes a "
        "single-trace config on it"))
    traces: tuple[InstanceOf[TraceSpec], ...] = key(
        "trace", (), "the tuning traces: path = \"...\", paths = [...] or [[trace.files]]")
    aggregate: Literal["mean", "max", "quantile"] = key(
        "trace.aggregate", DEFAULT_AGGREGATE, 'how the traces\' fitness combine: "mean", '
        '"max" or "quantile"')
    quantile: Finite = key("trace.quantile", DEFAULT_QUANTILE,
                           'a number in [0, 1] (with aggregate = "quantile")')
    validation: tuple[InstanceOf[TraceSpec], ...] = key(
        "validation", (), "traces not tuned on, re-run at the end (the forms of [trace])")
    washout_fmu: Text = key("washout.fmu", DEFAULT_WASHOUT,
                            "a .fmu file name or a Modelica class name")
    washout_solver_step_s: Step = key(
        "washout.solver_step_s", DEFAULT_WASHOUT_SOLVER_STEP_S,
        'a number of seconds > 0 (at most 1 and the trace\'s step; or "fmu": the FMU\'s own)')
    platform_fmu: Text = key("platform.fmu", DEFAULT_PLATFORM,
                             "a .fmu file name or a Modelica class name")
    platform_mapping: PathValue | None = key("platform.mapping", None,
                                             "a mapping file: TOML, or SSP .ssm/.ssv")
    head_offset_m: Annotated[tuple[Offset, Offset, Offset], BeforeValidator(as_tuple)] = key(
        "platform.head_offset_m", (0.0, 0.0, 0.0), "[x, y, z]: three numbers in m (within "
        "+-100)")
    platform_solver_step_s: Step = key(
        "platform.solver_step_s", DEFAULT_PLATFORM_SOLVER_STEP_S,
        'a number of seconds > 0 (at most 1 and the trace\'s step; or "fmu": the FMU\'s own)')
    platform_parameters: dict[str, Finite] = key(
        "platform.parameters", {}, "a number per platform FMU parameter, e.g. { stroke = 0.4 }")
    free: Names | None = key(
        "search.free", None, '"all" or a list of parameter names')
    bounds: dict[str, Pair] = key("search.bounds", {},
                                  "[lower, upper] per parameter: two numbers, lower < upper")
    values: dict[str, Finite] = key("search.values", {}, "a number per parameter")
    outside_range: Names = key(
        "search.outside_range", (),
        "a list of parameter names, each with a number in [search] values")
    fitness: FitnessSpec = key("fitness", default_factory=FitnessSpec,
                               description="the fitness (FitnessSpec)")
    optimizers: OptimizerNames = key("optimizer.names", (AUTO_OPTIMIZER,),
                                     'a list of optimizer names (or "auto")')
    max_evaluations: Count | None = key("optimizer.max_evaluations", DEFAULT_MAX_EVALUATIONS,
                                        "an integer >= 1 (at most 1000000000)")
    max_time_s: RunTime | None = key("optimizer.max_time_s", None,
                                     "a number of seconds > 0 (at most 366 days, 31622400)")
    optimizer_options: dict[str, dict[str, Any]] = key(
        "optimizer.options", {}, "a table of options per optimizer")
    objectives: Annotated[Any, BeforeValidator(as_tuple)] = key(
        "optimizer.objectives", DEFAULT_OBJECTIVES,
        "a list of record column names (multi-objective optimizers; checked with the traces' "
        "labels)")
    select: Any = key("optimizer.select", DEFAULT_SELECT,
                      f"one of {', '.join(SELECTION_RULES)} (multi-objective optimizers)")
    executor: Literal["serial", "process", "dask"] = key(
        "execution.kind", "process", 'one of "serial", "process", "dask"')
    n_workers: Count | None = key(
        "execution.n_workers", None, "an integer >= 1 (leave it out for one worker per CPU; "
        "more than the CPUs are capped)")
    scheduler: SchedulerAddress | None = key(
        "execution.scheduler", None, "a dask scheduler address such as tcp://host:8786")
    max_tasks_per_child: Count | None = key("execution.max_tasks_per_child", None,
                                            "an integer >= 1 (at most 1000000000)")
    timeout_s: Timeout | None = key("execution.timeout_s", None,
                                    "a number of seconds > 0 (at most a day, 86400)")
    first_timeout_s: Timeout | None = key("execution.first_timeout_s", None,
                                          "a number of seconds > 0 (at most a day, 86400)")
    in_process: bool = key("execution.in_process", False, "true or false")
    max_memory_growth_mib: MemoryMiB | None = key("execution.max_memory_growth_mib", None,
                                                  "a number of MiB > 0 (at most 2^30)")
    ship_files: bool | None = key("execution.ship_files", None,
                                  "true or false")
    allowed_failures: NonNegativeInt | None = key(
        "execution.allowed_failures", None, "an integer >= 0 (at most 1000000000)")
    allow_remote_plain: bool = key("execution.allow_remote_plain", False, "true or false")
    tls_ca_file: PathValue | None = key("execution.tls_ca_file", None, "a PEM file name")
    tls_cert_file: PathValue | None = key("execution.tls_cert_file", None, "a PEM file name")
    tls_key_file: PathValue | None = key("execution.tls_key_file", None, "a PEM file name")
    omct_criteria: PathValue | None = key(
        "frequency.criteria", None, 'a criteria TOML file name or "default"')
    omct_weight: Weight = key("frequency.weight", 0.0, "a number >= 0 (at most 1e12)")
    omct_mode: Literal["penalty", "constraint"] = key("frequency.mode", "penalty",
                                                      '"penalty" or "constraint"')
    workspace: WorkspaceSpec = key("workspace", default_factory=WorkspaceSpec,
                                   description="the workspace rule (WorkspaceSpec)")
    false_cues: FalseCueSpec = key("false_cues", default_factory=FalseCueSpec,
                                   description="the false-cue rule (FalseCueSpec)")
    missing_cues: MissingCueSpec = key("missing_cues", default_factory=MissingCueSpec,
                                       description="the missing-cue rule (MissingCueSpec)")
    envelope: EnvelopeSpec | None = key(
        "envelope", None, "the vehicle's envelope (EnvelopeSpec), every channel resolved")
    screening: InstanceOf[ScreeningSpec] | None = key(
        "screening", None, "multi-fidelity screening (ScreeningSpec; opt-in)")

    _source: str = PrivateAttr("TuneConfig")

    # --- checks and resolution ------------------------------------------------------

    @model_validator(mode="before")
    @classmethod
    def _resolve(cls, data: Any, info: ValidationInfo) -> Any:
        """The tables of a config file as fields (``context={"tables": True, ...}``:
        :func:`fields_from_tables`), or a Python caller's values with numpy scalars as
        Python numbers and traces in any form (:func:`~mcatune.runs.config.as_specs`)."""
        context = info.context or {}
        if context.get("tables"):
            data = fields_from_tables(data, context)
        if not isinstance(data, Mapping):
            return data
        data = {k: plain(v) for k, v in data.items()}
        for name in ("traces", "validation"):
            given = data.get(name)
            if name in data and not (isinstance(given, tuple)
                                     and all(isinstance(t, TraceSpec) for t in given)):
                data[name] = as_specs(given)
        if data.get("free") == "all":
            data["free"] = None
        if data.get("omct_criteria") == "default":
            data["omct_criteria"] = None
        return data

    @field_validator("free")
    @classmethod
    def _some_free(cls, value: tuple[str, ...] | None, info: ValidationInfo
                   ) -> tuple[str, ...] | None:
        """A file names at least one free parameter (in Python, ``free=()`` fixes every
        parameter: a simulation of one set)."""
        if value == () and (info.context or {}).get("tables"):
            raise problem('name at least one parameter (or "all": every tunable one); an '
                          "empty list leaves nothing to tune", "search", "free")
        return value

    @field_validator("outside_range")
    @classmethod
    def _outside_range_has_values(cls, value: tuple[str, ...], info: ValidationInfo
                                  ) -> tuple[str, ...]:
        missing = outside_range_without_value(value, info.data.get("values"))
        if missing:
            raise ValueError(missing)
        return value

    @field_validator("optimizer_options")
    @classmethod
    def _options_per_optimizer(cls, value: dict[str, dict[str, Any]], info: ValidationInfo
                               ) -> dict[str, dict[str, Any]]:
        """Each optimizer's options against its declared types (:func:`option_model`)."""
        for name, options in value.items():
            try:
                option_model(name).model_validate(options)
            except ConfigError as exc:  # not an optimizer
                raise problem(str(exc), "optimizer.options", name) from None
            except ValidationError as exc:
                option, text = option_problem(exc, name)
                raise problem(text, f"optimizer.options.{name}", option) from None
        return {k: dict(v) for k, v in value.items()}

    @model_validator(mode="after")
    def _check(self, info: ValidationInfo) -> TuneConfig:
        """The rules across keys; the traces made consistent (``trace_path``, labels)."""
        where = (info.context or {}).get("where", "TuneConfig")
        self._source = where
        if self.max_evaluations is None and self.max_time_s is None:
            raise ConfigError(f"{where}: [optimizer] needs max_evaluations or max_time_s")
        if self.in_process and self.executor != "serial":
            raise ConfigError(f'{where}: [execution] in_process is only for kind = "serial"')
        usable = usable_workers(self.executor, self.scheduler)
        if self.n_workers is not None and usable is not None and self.n_workers > usable:
            warnings.warn(f"{where}: [execution] n_workers = {self.n_workers} is more than "
                          f"this machine's {usable} CPU(s) can run; using {usable}",
                          ConfigWarning, stacklevel=2)
            object.__setattr__(self, "n_workers", usable)
        traces = self.traces
        if self.trace_path is None and not traces:
            raise ConfigError(f"{where}: [trace] path is missing (or paths = [...], or "
                              "[[trace.files]])")
        if not traces or (self.trace_path is not None
                          and not same_path(traces[0].path, self.trace_path)):
            traces = (TraceSpec(Path(self.trace_path)),)  # type: ignore[arg-type]
        labelled = unique_labels((*traces, *self.validation))  # unique over both
        object.__setattr__(self, "traces", labelled[:len(traces)])
        object.__setattr__(self, "validation", labelled[len(traces):])
        object.__setattr__(self, "trace_path", self.traces[0].path)
        if self.screening is not None and len(self.traces) > 1:
            raise ConfigError(f"{where}: [screening] works on one trace; this run has "
                              f"{len(self.traces)} (remove [screening] or tune on one trace)")
        try:
            check_aggregate(self.aggregate, self.quantile, [t.weight for t in self.traces])
            if self.validation:
                check_aggregate(self.aggregate, self.quantile,
                                [t.weight for t in self.validation], "[validation]")
        except ConfigError as exc:
            raise ConfigError(f"{where} {exc}") from None
        self._check_pareto(where)
        return self

    @model_validator(mode="after")
    def _check_cluster(self, info: ValidationInfo) -> TuneConfig:
        """The scheduler's safety and its TLS files (docs/cluster.md), before any connection."""
        check_cluster((info.context or {}).get("where", "TuneConfig"), self.scheduler,
                      self.allow_remote_plain, *(getattr(self, k) for k in TLS_KEYS))
        return self

    def _check_pareto(self, where: str) -> None:
        """``objectives`` and ``select`` against the optimizers named; a multi-trace run
        may also name one trace's figure, ``<label>.<column>``."""
        here = f"{where} [optimizer]"
        multi = [n for n in self.optimizers if n in MULTI_OBJECTIVE_OPTIMIZERS]
        labels = self.labels
        if not isinstance(self.objectives, tuple) or not all(
                isinstance(o, str) for o in self.objectives):
            raise ConfigError(f"{here} objectives must be a list of record column names, "
                              f"got {self.objectives!r}")
        objectives = list(self.objectives)
        per_trace = ([f"{label}.{c}" for label in labels for c in OBJECTIVE_COLUMNS
                      if c != "fitness"] if len(labels) > 1 else [])
        unknown = [o for o in objectives if o not in OBJECTIVE_COLUMNS and o not in per_trace]
        if unknown:
            more = (f", or <trace>.<column> with a trace of {', '.join(labels)}"
                    if len(labels) > 1 else "")
            raise ConfigError(f"{here} objectives: unknown column(s) "
                              f"{', '.join(map(repr, unknown))} (choose from "
                              f"{', '.join(OBJECTIVE_COLUMNS)}{more})")
        repeated = sorted({o for o in objectives if objectives.count(o) > 1})
        if repeated:
            raise ConfigError(f"{here} objectives: {', '.join(map(repr, repeated))} given "
                              "twice")
        if multi and len(objectives) < 2:
            raise ConfigError(f"{here} objectives: a multi-objective optimizer needs at "
                              f"least 2, got {len(objectives)}")
        if not isinstance(self.select, str) or self.select not in SELECTION_RULES:
            raise ConfigError(f"{here} select must be one of {', '.join(SELECTION_RULES)}, "
                              f"got {self.select!r}")
        for name in multi:
            if "n_objectives" in self.optimizer_options.get(name, {}):
                raise ConfigError(f"{where} [optimizer.options.{name}] n_objectives is set "
                                  "by [optimizer] objectives; remove it")

    # --- the resolved tables --------------------------------------------------------

    @field_serializer("output_dir", "platform_mapping", *TLS_KEYS)
    def _absolute(self, value: Path | None) -> str | None:
        return None if value is None else str(Path(value).resolve())

    @field_serializer("omct_criteria")
    def _criteria(self, value: Path | None) -> str:
        return "default" if value is None else str(Path(value).resolve())

    @field_serializer("washout_fmu", "platform_fmu")
    def _fmu(self, value: str) -> str:
        return _fmu_value(value, Path(self.base_dir))

    @field_serializer("washout_solver_step_s", "platform_solver_step_s")
    def _step(self, value: float | None) -> float | str:
        return "fmu" if value is None else float(value)

    @field_serializer("free")
    def _free(self, value: tuple[str, ...] | None) -> str | list[str]:
        return "all" if value is None else list(value)

    @field_serializer("traces", "validation")
    def _traces(self, value: tuple[TraceSpec, ...]) -> list[dict[str, Any]]:
        return [trace_entry(t) for t in value]

    @field_serializer("screening")
    def _screening(self, value: ScreeningSpec | None) -> dict[str, Any] | None:
        return None if value is None else dataclasses.asdict(value)

    @field_serializer("envelope")
    def _envelope(self, value: EnvelopeSpec | None) -> dict[str, Any] | None:
        if value is None:
            return None
        return {k: [float(v[0]), float(v[1])] for k, v in
                value.model_dump(exclude={"traces"}).items() if v is not None}

    @model_serializer(mode="wrap")
    def _tables(self, handler: Any) -> dict[str, Any]:
        """The config's tables: each field at its key, None left out (the key's default),
        ``objectives`` and ``select`` only with a multi-objective optimizer."""
        flat = handler(self)
        if not isinstance(flat, dict) or set(flat) - set(FIELD_KEYS):
            return flat
        if not any(n in MULTI_OBJECTIVE_OPTIMIZERS for n in self.optimizers):
            flat.pop("objectives", None)
            flat.pop("select", None)
        if tuple(self.optimizers) != (AUTO_OPTIMIZER,) and "optimizer_options" in flat:
            # an override chose other optimizers: options of those not run do nothing
            flat["optimizer_options"] = {k: v for k, v in flat["optimizer_options"].items()
                                         if k in self.optimizers}
        tables: dict[str, Any] = {}
        for name, value in flat.items():
            value = without_none(value)
            if value is None:
                continue
            table, _, sub = FIELD_KEYS[name].partition(".")
            if name in ("traces", "validation"):
                if value:
                    tables.setdefault(table, {})["files"] = value
            elif sub:
                tables.setdefault(table, {})[sub] = value
            else:
                tables[table] = value
        if self.aggregate != "quantile":
            tables["trace"].pop("quantile", None)
        return tables

    def to_toml(self, header: str = "") -> str:
        """The resolved config as TOML (tomli-w), after an optional header line: what a
        run's ``config.toml`` holds; :meth:`from_toml` reads it back to an equal config."""
        text = tomli_w.dumps(self.model_dump(mode="json"))
        return f"{header}\n{text}" if header else text

    def __eq__(self, other: object) -> bool:
        """Equal settings (the resolved tables); where it was read from does not count."""
        return type(other) is type(self) and self.model_dump() == other.model_dump()  # type: ignore[union-attr]

    def __hash__(self) -> int:
        return hash(self.to_toml())

    # --- reading and changing -------------------------------------------------------

    @classmethod
    def from_toml(cls, path: str | Path, **overrides: Any) -> TuneConfig:
        """The config file at ``path``; ``overrides`` replace fields (None: not given)."""
        path = Path(path)
        if not path.exists():
            raise ConfigError(f"config file not found: {path}")
        text = path.read_text(encoding="utf-8")
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: invalid TOML ({exc})") from exc
        return cls.from_tables(data, base_dir=path.resolve().parent, config_text=text,
                               where=str(path), **overrides)

    @classmethod
    def from_tables(cls, data: Mapping[str, Any], base_dir: Path | None = None,
                    config_text: str = "", where: str = "config", **overrides: Any
                    ) -> TuneConfig:
        """A config from its tables (a parsed TOML): ``model_validate`` with the tables'
        context; relative paths start at ``base_dir`` (default the current directory);
        ``overrides`` replace fields (None: not given). A bad value is a ConfigError of
        one line naming ``where`` and the key."""
        context = {"tables": True, "where": where, "config_text": config_text,
                   "base_dir": Path.cwd() if base_dir is None else Path(base_dir),
                   "overrides": {k: v for k, v in overrides.items() if v is not None}}
        try:
            return cls.model_validate(data, context=context)
        except ValidationError as exc:
            raise ConfigError(file_error(exc, data, context)) from None
        except McatuneError as exc:  # a spec's or a trace's own check: said after the file
            text = one_line(str(exc))
            if not text.startswith(where):
                text = f"{where}: {text}"
            raise ConfigError(text) from None

    def replace(self, **changes: Any) -> TuneConfig:
        """This config with ``changes`` (field names), checked again like a new one."""
        fields = {name: getattr(self, name) for name in type(self).model_fields}
        if "traces" in changes and "trace_path" not in changes:
            fields["trace_path"] = None
        new = type(self)(**{**fields, **changes})
        new._source = self._source
        return new

    @property
    def source(self) -> str:
        """Where the config was read from (its file), for errors found later (prepare)."""
        return self._source

    def with_optimizer_for(self, n_free: int) -> TuneConfig:
        """``names = "auto"`` (the default) resolved once the search space is known: the
        optimizer and options the time-to-quality benchmark found best for ``n_free`` free
        parameters and this budget (:func:`~mcatune.tuning.optimizers.default_method`,
        docs/optimizers.md); the config's own options for it win key by key. A config that
        names its optimizers is returned as it is."""
        if tuple(self.optimizers) != (AUTO_OPTIMIZER,):
            return self
        budget = self.max_evaluations if self.max_time_s is None else None
        method = default_method(n_free, budget, self.envelope is not None)
        options = {**default_options(method, n_free),
                   **self.optimizer_options.get(method, {})}
        return self.replace(optimizers=(method,), optimizer_options={method: options})

    @property
    def run_dir(self) -> Path:
        return self.output_dir / self.name

    @property
    def labels(self) -> tuple[str, ...]:
        """The tuning traces' labels, in order."""
        return tuple(t.label for t in self.traces)

    @property
    def violation_column(self) -> str | None:
        """The record column a multi-objective run treats as its constraint violation: the
        summed violations of the rules in ``constraint`` mode (workspace, cues), or None."""
        modes = {self.workspace.mode, self.false_cues.mode, self.missing_cues.mode}
        return VIOLATION_COLUMN if "constraint" in modes else None


def _checked_init(self: TuneConfig, /, **data: Any) -> None:
    """``TuneConfig(**fields)``: pydantic's validation, its error one line naming the field
    and its config key (a ConfigError)."""
    try:
        self.__pydantic_validator__.validate_python(data, self_instance=self)
    except ValidationError as exc:
        raise ConfigError(python_error(exc, data)) from None


# Set after the class is built, so that pydantic's schema has no custom __init__ and
# model_validate keeps its context (the tables' form); a call in Python comes here.
TuneConfig.__init__ = _checked_init  # type: ignore[method-assign]

FIELD_KEYS: dict[str, str] = {
    name: info.json_schema_extra["key"]  # type: ignore[index]
    for name, info in TuneConfig.model_fields.items()
    if isinstance(info.json_schema_extra, dict)}
"""The config key of each field (``"table.key"``, or ``"table"`` for a whole table)."""

TABLES: dict[str, dict[str, str]] = {}
"""Each table's keys and the field each is read into (``"*"``: a whole-table field)."""
for _name, _where in FIELD_KEYS.items():
    _table, _, _sub = _where.partition(".")
    TABLES.setdefault(_table, {})[_sub or "*"] = _name
WHOLE_TABLES = {t: keys["*"] for t, keys in TABLES.items() if "*" in keys}
"""Tables read whole into one field (a spec, or the traces)."""
TRACE_TABLES = ("trace", "validation")


def table_keys(table: str) -> tuple[str, ...]:
    """The keys ``[table]`` accepts."""
    keys = [k for k in TABLES[table] if k != "*"]
    if table in TRACE_TABLES:
        keys = [*TRACE_KEYS, *keys]
    elif table in WHOLE_TABLES:
        model = field_class(WHOLE_TABLES[table])
        if model is not None and issubclass(model, BaseModel):
            keys = list(model.model_fields)
        elif dataclasses.is_dataclass(model):
            keys = [f.name for f in dataclasses.fields(model)]
    return tuple(keys)


def field_class(field: str) -> type | None:
    """The class a field holds (``FitnessSpec`` for ``fitness``, ``ScreeningSpec`` for
    ``screening``), None for a plain value."""
    todo = [TuneConfig.model_fields[field].annotation]
    while todo:
        arg = todo.pop(0)
        if typing.get_origin(arg) is Annotated:
            todo.insert(0, typing.get_args(arg)[0])
        elif isinstance(arg, type) and arg is not type(None) and (
                issubclass(arg, BaseModel) or dataclasses.is_dataclass(arg)):
            return arg
        else:
            todo.extend(typing.get_args(arg))
    return None


# --- the file's tables as fields ----------------------------------------------------


def fields_from_tables(data: Any, context: Mapping[str, Any]) -> dict[str, Any]:
    """The fields of a config file's tables: each key into its field, unknown tables and
    keys refused, relative paths resolved against ``context["base_dir"]``, the traces'
    forms read, the envelope's trace ranges joined in, the file's defaults (the file's
    stem as run name; no evaluation budget once a time budget is given), then
    ``context["overrides"]``."""
    where, base = context.get("where", "config"), Path(context.get("base_dir") or Path.cwd())
    overrides = dict(context.get("overrides") or {})
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected tables (a parsed TOML), got {show(data)}")
    out: dict[str, Any] = {"base_dir": base, "config_text": context.get("config_text", "")}
    for table, content in data.items():
        if table not in TABLES:
            raise ConfigError(f"{where}: [{table}]: unknown table (known: "
                              f"{', '.join('[' + t + ']' for t in TABLES)})")
        if not isinstance(content, Mapping):
            raise ConfigError(f"{where}: [{table}]: expected a table (key = value lines), "
                              f"got {show(content)}")
        known = table_keys(table)
        for name in content:
            if name not in known:
                raise ConfigError(f"{where}: [{table}] {name}: unknown key (known: "
                                  f"{', '.join(known)})")
        if table in WHOLE_TABLES and table not in TRACE_TABLES:
            out[WHOLE_TABLES[table]] = dict(content)
            continue
        for name, value in content.items():
            if name in TABLES[table]:
                out[TABLES[table][name]] = value
    for name in ("output_dir", "platform_mapping", "omct_criteria", *TLS_KEYS):
        value = out.get(name)
        if isinstance(value, str) and value and value != "default":
            out[name] = base / value if not Path(value).is_absolute() else Path(value)
    trace = dict(data.get("trace") or {})
    given = overrides.get("traces")
    if given is not None and not isinstance(given, str | Path) and given and all(
            isinstance(v, str | Path) for v in given):
        # files named on the command line: like [trace] paths, with the table's defaults
        table = {k: trace[k] for k in TRACE_DEFAULT_KEYS if k in trace}
        table["paths"] = [str(Path(v).absolute()) for v in given]
        overrides["traces"] = trace_specs(table, "trace", base, f"{where} (--trace)")
    if any(k in trace for k in TRACE_FORMS):
        out["traces"] = trace_specs(trace, "trace", base, where)
    elif overrides.get("traces") is None and overrides.get("trace_path") is None:
        raise ConfigError(f"{where}: [trace] path is missing (or paths = [...], or "
                          "[[trace.files]])")
    if "quantile" in trace and trace.get("aggregate", DEFAULT_AGGREGATE) != "quantile":
        raise ConfigError(f"{where} [trace] quantile goes with aggregate = \"quantile\"")
    if "validation" in data:
        out["validation"] = trace_specs(data["validation"], "validation", base, where)
    optimizer = data.get("optimizer") or {}
    if "max_time_s" in optimizer and "max_evaluations" not in optimizer:
        out["max_evaluations"] = None
    names = optimizer.get("names", (AUTO_OPTIMIZER,))
    names = [names] if isinstance(names, str) else list(names) if isinstance(
        names, list | tuple) else []
    if not all(isinstance(n, str) for n in names):
        names = []  # not names: the schema says so
    not_run = sorted(set(optimizer.get("options") or {}) - set(names)) if isinstance(
        optimizer.get("options"), Mapping) else []
    if not_run and names and names != [AUTO_OPTIMIZER]:
        raise ConfigError(f"{where}: [optimizer.options] for optimizer(s) not run: "
                          f"{', '.join(not_run)}")
    given_pareto = [k for k in ("objectives", "select") if k in optimizer]
    if given_pareto and names and not any(n in MULTI_OBJECTIVE_OPTIMIZERS for n in names):
        verb = "apply" if len(given_pareto) > 1 else "applies"
        raise ConfigError(f"{where} [optimizer] {' and '.join(given_pareto)} {verb} only to "
                          f"multi-objective optimizers ({', '.join(MULTI_OBJECTIVE_OPTIMIZERS)}"
                          "), none of which is in names")
    if isinstance(out.get("envelope"), Mapping):
        try:
            spec = EnvelopeSpec.model_validate(out["envelope"])
        except ValidationError:
            pass  # said by the model's own check, one line naming the key
        else:  # every channel explicit: the recorded config needs no trace file
            try:
                out["envelope"] = EnvelopeSpec(**spec.ranges(base))
            except McatuneError as exc:
                raise ConfigError(f"{where}: [envelope] traces: {exc}") from None
    if isinstance(out.get("screening"), Mapping):
        out["screening"] = ScreeningSpec.from_table(out["screening"], f"{where} [screening]")
    out.setdefault("name", Path(where).stem)
    for name, value in overrides.items():
        if name not in TuneConfig.model_fields or name in ("base_dir", "config_text"):
            raise ConfigError(f"unknown override {name!r}")
        out[name] = value
    if overrides.get("traces") is not None and overrides.get("trace_path") is None:
        out["trace_path"] = None
    return out


# --- errors -------------------------------------------------------------------------


def _key_path(field: str, sub: list[str]) -> tuple[str, str]:
    """``("[optimizer]", "max_evaluations")`` for a field and the keys below it."""
    where = FIELD_KEYS.get(field, field)
    table, _, name = where.partition(".")
    return f"[{table}]", ".".join([name, *sub] if name else sub)


def _error_parts(exc: ValidationError, data: Mapping[str, Any]
                 ) -> tuple[str, str, str, str]:
    """(field, table, key path, what is wrong) of the first error."""
    err = first_problem(exc)
    loc = [str(p) for p in err["loc"]]
    field = loc[0] if loc else ""
    path, value = walk(data, loc)
    table, name = _key_path(field, path[1:] if path else loc[1:2])
    ctx = err.get("ctx") or {}
    if err["type"] == "config_problem":
        if ctx.get("table"):
            table, name = f"[{ctx['table']}]", str(ctx.get("at") or "")
        return field, table, name, str(ctx.get("problem", err["msg"]))
    if err["type"] == "extra_forbidden":
        if len(loc) == 1:
            return field, "", field, f"unknown field (known: {', '.join(FIELD_KEYS)})"
        model = _model_at(field)
        known = f" (known: {', '.join(model.model_fields)})" if model else ""
        return field, table, name, f"unknown key{known}"
    info = TuneConfig.model_fields.get(field)
    description = info.description if info is not None else ""
    model = _model_at(field)
    if model is not None and len(loc) > 1 and loc[1] in model.model_fields:
        description = model.model_fields[loc[1]].description or ""
    return field, table, name, f"expected {expected(err, description or '')}, got {show(value)}"


def _model_at(field: str) -> type[BaseModel] | None:
    """The model of a whole-table field (FitnessSpec, WorkspaceSpec, ...), else None."""
    if field not in TuneConfig.model_fields:
        return None
    model = field_class(field)
    return model if model is not None and issubclass(model, BaseModel) else None


def python_error(exc: ValidationError, data: Mapping[str, Any]) -> str:
    """A TuneConfig built in Python: ``TuneConfig seed ([run] seed): expected ...``."""
    field, table, name, text = _error_parts(exc, data)
    if not table:
        return one_line(f"TuneConfig {field}: {text}")
    return one_line(f"TuneConfig {field} ({table} {name}): {text}")


def file_error(exc: ValidationError, data: Mapping[str, Any], context: Mapping[str, Any]
               ) -> str:
    """A config file's: ``x.toml: [run] seed: expected an integer >= 0, got -1`` (an
    override's is said as a field's, after the file's name)."""
    where = context["where"]
    try:
        flat = fields_from_tables(data, context)
    except ConfigError:
        flat = {}
    err = first_problem(exc)
    field = str(err["loc"][0]) if err["loc"] else ""
    if field in (context.get("overrides") or {}):
        return f"{where}: {python_error(exc, flat)}"
    _, table, name, text = _error_parts(exc, flat)
    return one_line(f"{where}: {table} {name}: {text}" if name else f"{where}: {table}: {text}")
