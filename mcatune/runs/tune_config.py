"""The resolved configuration of a tuning run (:class:`TuneConfig`): the TOML file's tables
checked by :mod:`mcatune.runs.config` and resolved against the config's folder (FMU and
trace paths, defaults, the optimizers' options)."""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcatune.errors import ConfigError
from mcatune.evaluation.cues import FalseCueSpec
from mcatune.evaluation.envelope import EnvelopeSpec
from mcatune.evaluation.evaluate import (
    DEFAULT_AGGREGATE,
    DEFAULT_PLATFORM_SOLVER_STEP_S,
    DEFAULT_QUANTILE,
    DEFAULT_WASHOUT_SOLVER_STEP_S,
    TraceSpec,
    check_aggregate,
    same_path,
    unique_labels,
)
from mcatune.evaluation.indicators import FitnessSpec
from mcatune.evaluation.workspace import WorkspaceSpec
from mcatune.models import DEFAULT_PLATFORM, DEFAULT_WASHOUT
from mcatune.runs.config import check_tune_config, validate_config
from mcatune.tuning.fidelity import ScreeningSpec
from mcatune.tuning.optimizers import (
    MULTI_OBJECTIVE_OPTIMIZERS,
)
from mcatune.tuning.pareto import SELECTION_RULES
from mcatune.tuning.store import (
    CONSTRAINT_VIOLATION,
    OBJECTIVE_COLUMNS,
)

PROJECT_ROOT = Path(__file__).resolve().parents[2]
"""The checkout (only to read run folders written before the resolved config.toml)."""
DEFAULT_OBJECTIVES = ("fidelity", "peak_stroke_fraction")
"""What a multi-objective run trades by default: fidelity against the stroke it takes."""
DEFAULT_SELECT = "best_feasible"
VIOLATION_COLUMN = CONSTRAINT_VIOLATION

TRACE_FILE_KEYS = ("path", "label", "weight", "mapping", "start_s", "end_s", "fade_in_s",
                   "prepend")
"""Keys of one ``[[trace.files]]`` (or ``[[validation.files]]``) entry."""
TRACE_DEFAULT_KEYS = ("mapping", "start_s", "end_s", "fade_in_s", "prepend")
"""Per-trace keys that may also stand in ``[trace]`` itself, for every trace of it."""
TRACE_KEYS = ("path", "paths", "files", "label", "weights", *TRACE_DEFAULT_KEYS)
TRACES_FILE = "traces.json"
"""The run's traces as it started (``<run>/traces.json``): a resume must use the same."""

def _check_keys(table: Mapping[str, Any], known: Sequence[str], where: str) -> None:
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)} "
                          f"(known: {', '.join(known)})")


def resolve_fmu(spec: str, base: Path) -> Path:
    """An FMU from a config value: a path to a ``.fmu`` file (relative to the config), or
    a Modelica class name of ``mcatune/modelica/``, built on first use."""
    if spec.endswith(".fmu"):
        path = Path(spec)
        path = path if path.is_absolute() else (base / path)
        if not path.exists():
            hint = ""
            from mcatune.builder.build import DEFAULT_MODELICA_DIR

            if DEFAULT_MODELICA_DIR.is_dir():
                from mcatune.builder.model import mo_files

                if any(f.stem == path.stem for f in mo_files(DEFAULT_MODELICA_DIR)):
                    hint = (f" (it is one of ours: build it with "
                            f"`mcatune build <Package>.{path.stem}`)")
            raise ConfigError(f"FMU not found: {path}{hint}")
        return path.resolve()
    from mcatune.builder import ensure_fmu

    return ensure_fmu(spec)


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
    forms = [k for k in ("path", "paths", "files") if k in table]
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
            _check_keys(entry, TRACE_FILE_KEYS, at)
            if "path" not in entry:
                raise ConfigError(f"{at}: path is missing")
            entries.append((at, dict(entry)))
    specs = []
    given_labels: dict[str, str] = {}
    for at, entry in entries:
        merged = {**defaults, **entry}
        for key in ("path", "mapping"):
            if key in merged and not isinstance(merged[key], str):
                raise ConfigError(f"{at}: {key} must be a file name, got {merged[key]!r}")
        if "prepend" in merged and not isinstance(merged["prepend"], bool):
            raise ConfigError(f"{at}: prepend must be true or false, got {merged['prepend']!r}")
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


def _as_specs(value: Any) -> tuple[TraceSpec, ...]:
    """Traces given programmatically (an override): TraceSpecs, paths, or the plain dicts
    of :meth:`TraceSpec.describe` (a summary's ``traces``)."""
    if value is None:
        return ()
    if isinstance(value, (str, Path, TraceSpec, Mapping)):
        value = [value]
    out = []
    keys = {"path", "label", "weight", "start_s", "end_s", "mapping", "fade_in_s", "prepend"}
    for v in value:
        if isinstance(v, TraceSpec):
            out.append(v)
        elif isinstance(v, Mapping):
            out.append(TraceSpec(**{k: v[k] for k in keys if k in v and v[k] is not None}))
        else:
            out.append(TraceSpec(Path(v)))
    return tuple(out)


AUTO_OPTIMIZER = "auto"
"""``[optimizer] names`` when none is given: the measured best for the problem's size."""


@dataclass(frozen=True)
class TuneConfig:
    """A tuning run's settings; :meth:`from_toml` reads and checks a config file."""

    name: str
    trace_path: Path
    """The first tuning trace's file (the only one of a single-trace run)."""
    output_dir: Path = field(default_factory=lambda: Path.cwd() / "runs")
    """Where the run folder goes; default the current directory's ``runs/``."""
    seed: int = 1
    washout_fmu: str = DEFAULT_WASHOUT
    washout_solver_step_s: float | None = DEFAULT_WASHOUT_SOLVER_STEP_S
    platform_fmu: str = DEFAULT_PLATFORM
    platform_solver_step_s: float | None = DEFAULT_PLATFORM_SOLVER_STEP_S
    platform_mapping: Path | None = None
    head_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    platform_parameters: Mapping[str, float] = field(default_factory=dict)
    """Platform FMU parameter values by name (``[platform] parameters``), e.g. its stroke
    and speed limit; checked against the platform FMU (names and declared ranges)."""
    free: tuple[str, ...] | None = None
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    values: Mapping[str, float] = field(default_factory=dict)
    outside_range: tuple[str, ...] = ()
    """Names in ``values`` allowed outside the washout FMU's declared range
    (``[search] outside_range``, an explicit opt-in; the summary lists them)."""
    fitness: FitnessSpec = field(default_factory=FitnessSpec)
    optimizers: tuple[str, ...] = (AUTO_OPTIMIZER,)
    max_evaluations: int | None = 200
    max_time_s: float | None = None
    optimizer_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    objectives: tuple[str, ...] = DEFAULT_OBJECTIVES
    select: str = DEFAULT_SELECT
    executor: str = "process"
    n_workers: int | None = None
    scheduler: str | None = None
    max_tasks_per_child: int | None = None
    omct_criteria: Path | None = None
    omct_weight: float = 0.0
    omct_mode: str = "penalty"
    workspace: WorkspaceSpec = field(default_factory=WorkspaceSpec)
    base_dir: Path = field(default_factory=Path.cwd)
    """Where the config's relative paths start (the config file's folder)."""
    config_text: str = ""
    traces: tuple[TraceSpec, ...] = ()
    """The tuning traces (``[trace]``); empty: the one at ``trace_path``. A ``trace_path``
    other than the first trace's (e.g. ``dataclasses.replace(cfg, trace_path=p)``) makes a
    single-trace config on that file."""
    aggregate: str = DEFAULT_AGGREGATE
    quantile: float = DEFAULT_QUANTILE
    validation: tuple[TraceSpec, ...] = ()
    """Traces not tuned on (``[validation]``): the defaults and the tuned set are re-run on
    them at the end of the run."""
    timeout_s: float | None = None
    first_timeout_s: float | None = None
    in_process: bool = False
    max_memory_growth_mib: float | None = None
    ship_files: bool | None = None
    """dask only: send the FMUs and traces to the workers (default true)."""
    allowed_failures: int | None = None
    """dask only: how often a task may lose its worker before it is a failed evaluation."""
    false_cues: FalseCueSpec = field(default_factory=FalseCueSpec)
    """How false cues enter the fitness (``[false_cues]``: :class:`mcatune.evaluation.cues.FalseCueSpec`,
    the same model the config file is checked with)."""
    envelope: EnvelopeSpec | None = None
    """The vehicle's envelope (``[envelope]``, :class:`mcatune.evaluation.envelope.EnvelopeSpec`, with
    every channel's range resolved: the ranges of its traces joined in), or None: no
    envelope certificate."""
    screening: ScreeningSpec | None = None
    """Multi-fidelity screening (``[screening]``, opt-in; :mod:`mcatune.tuning.fidelity`):
    None evaluates every candidate at full fidelity."""

    def __post_init__(self) -> None:
        check_tune_config({f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        object.__setattr__(self, "output_dir", Path(self.output_dir))
        object.__setattr__(self, "base_dir", Path(self.base_dir))
        object.__setattr__(self, "outside_range", tuple(self.outside_range))
        object.__setattr__(self, "platform_parameters",
                           {k: float(v) for k, v in dict(self.platform_parameters).items()})
        traces = _as_specs(self.traces)
        if not traces or not same_path(traces[0].path, self.trace_path):
            traces = (TraceSpec(Path(self.trace_path)),)
        validation = _as_specs(self.validation)
        labelled = unique_labels((*traces, *validation))  # unique over both, for reports
        object.__setattr__(self, "traces", labelled[:len(traces)])
        if self.screening is not None and len(self.traces) > 1:
            raise ConfigError(f"[screening] works on one trace; this run has "
                              f"{len(self.traces)} (remove [screening] or tune on one trace)")
        object.__setattr__(self, "validation", labelled[len(traces):])
        check_aggregate(self.aggregate, self.quantile, [t.weight for t in self.traces])
        if self.validation:
            check_aggregate(self.aggregate, self.quantile, [t.weight for t in self.validation],
                            "[validation]")

    @property
    def run_dir(self) -> Path:
        return self.output_dir / self.name

    @property
    def labels(self) -> tuple[str, ...]:
        """The tuning traces' labels, in order."""
        return tuple(t.label for t in self.traces)

    @property
    def violation_column(self) -> str | None:
        """The record column a multi-objective run treats as its constraint violation:
        the summed violations of the rules in ``constraint`` mode (workspace, false cues),
        else none (all rows feasible)."""
        constrained = "constraint" in (self.workspace.mode, self.false_cues.mode)
        return VIOLATION_COLUMN if constrained else None

    @classmethod
    def from_toml(cls, path: str | Path, **overrides: Any) -> TuneConfig:
        path = Path(path)
        if not path.exists():
            raise ConfigError(f"config file not found: {path}")
        text = path.read_text(encoding="utf-8")
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: invalid TOML ({exc})") from exc
        return cls.from_dict(data, base_dir=path.resolve().parent, config_text=text,
                             where=str(path), **overrides)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base_dir: Path | None = None,
                  config_text: str = "", where: str = "config", **overrides: Any
                  ) -> TuneConfig:
        """A config from its tables (a parsed TOML), checked by the schema
        (:mod:`mcatune.runs.config`) first; relative paths start at ``base_dir`` (default the
        current directory); ``overrides`` replace fields (None: not given)."""
        base_dir = Path.cwd() if base_dir is None else Path(base_dir)
        validate_config(data, where)
        run, trace = data.get("run", {}), data.get("trace", {})
        wash, plat = data.get("washout", {}), data.get("platform", {})
        search, opt = data.get("search", {}), data.get("optimizer", {})
        exe = data.get("execution", {})
        freq = data.get("frequency", {})
        criteria = freq.get("criteria", "default")
        given = overrides.get("traces")
        if given is not None and not isinstance(given, (str, Path)) and given and all(
                isinstance(v, (str, Path)) for v in given):
            # files named on the command line: like [trace] paths, with the table's defaults
            table = {k: trace[k] for k in TRACE_DEFAULT_KEYS if k in trace}
            table["paths"] = [str(Path(v).absolute()) for v in given]
            overrides = {**overrides, "traces": trace_specs(table, "trace", base_dir,
                                                            f"{where} (--trace)")}
        if not any(k in trace for k in ("path", "paths", "files")) and \
                overrides.get("traces") is None and overrides.get("trace_path") is None:
            raise ConfigError(f"{where}: [trace] path is missing (or paths = [...], or "
                              "[[trace.files]])")
        traces = (trace_specs(trace, "trace", base_dir, where)
                  if any(k in trace for k in ("path", "paths", "files")) else ())
        validation = (trace_specs(data["validation"], "validation", base_dir, where)
                      if "validation" in data else ())
        aggregate = trace.get("aggregate", DEFAULT_AGGREGATE)
        quantile = trace.get("quantile", DEFAULT_QUANTILE)
        if "quantile" in trace and aggregate != "quantile":
            raise ConfigError(f"{where} [trace] quantile goes with aggregate = \"quantile\"")
        check_aggregate(aggregate, quantile, [t.weight for t in traces], f"{where} [trace]")
        free = search.get("free", "all")
        if isinstance(free, str):
            if free != "all":
                raise ConfigError(f"{where}: [search] free must be \"all\" or a list of names")
            free = None
        bounds = {}
        for name, pair in search.get("bounds", {}).items():
            if not (isinstance(pair, Sequence) and len(pair) == 2):
                raise ConfigError(f"{where}: [search.bounds] {name} must be [lower, upper]")
            bounds[name] = (float(pair[0]), float(pair[1]))
        names = opt.get("names", [AUTO_OPTIMIZER])
        names = [names] if isinstance(names, str) else list(names)
        options = opt.get("options", {})
        unknown_opt = sorted(set(options) - set(names))
        if unknown_opt and names != [AUTO_OPTIMIZER]:
            raise ConfigError(f"{where}: [optimizer.options] for optimizer(s) not run: "
                              f"{', '.join(unknown_opt)}")
        labels = [t.label for t in unique_labels(_as_specs(overrides.get("traces"))
                                                 or traces)]
        objectives, select = _pareto_keys(opt, names, options, where, labels)
        mapping = plat.get("mapping") or None
        max_eval = opt.get("max_evaluations", 200 if "max_time_s" not in opt else None)
        kwargs: dict[str, Any] = dict(
            name=str(run.get("name", Path(where).stem)),
            trace_path=traces[0].path if traces else Path("none"),
            traces=traces,
            aggregate=str(aggregate),
            quantile=float(quantile),
            validation=validation,
            output_dir=(_path(run["output_dir"], base_dir) if "output_dir" in run
                        else Path.cwd() / "runs"),
            seed=int(run.get("seed", 1)),
            washout_fmu=str(wash.get("fmu", DEFAULT_WASHOUT)),
            washout_solver_step_s=_step(wash.get("solver_step_s",
                                                 DEFAULT_WASHOUT_SOLVER_STEP_S)),
            platform_solver_step_s=_step(plat.get("solver_step_s",
                                                  DEFAULT_PLATFORM_SOLVER_STEP_S)),
            platform_fmu=str(plat.get("fmu", DEFAULT_PLATFORM)),
            platform_mapping=_path(mapping, base_dir) if mapping else None,
            head_offset_m=tuple(float(v) for v in plat.get("head_offset_m", (0, 0, 0))),
            platform_parameters={k: float(v) for k, v in plat.get("parameters", {}).items()},
            free=tuple(free) if free is not None else None,
            bounds=bounds,
            values={k: float(v) for k, v in search.get("values", {}).items()},
            outside_range=tuple(search.get("outside_range", ())),
            fitness=FitnessSpec.from_dict(_fitness_table(data.get("fitness", {}))),
            optimizers=tuple(names),
            max_evaluations=None if max_eval is None else int(max_eval),
            max_time_s=opt.get("max_time_s"),
            optimizer_options={k: dict(v) for k, v in options.items()},
            objectives=objectives,
            select=select,
            executor=str(exe.get("kind", "process")),
            n_workers=exe.get("n_workers"),
            scheduler=exe.get("scheduler") or None,
            max_tasks_per_child=exe.get("max_tasks_per_child"),
            timeout_s=exe.get("timeout_s"),
            first_timeout_s=exe.get("first_timeout_s"),
            in_process=exe.get("in_process", False),
            max_memory_growth_mib=exe.get("max_memory_growth_mib"),
            ship_files=exe.get("ship_files"),
            allowed_failures=exe.get("allowed_failures"),
            omct_criteria=None if criteria == "default" else _path(criteria, base_dir),
            omct_weight=float(freq.get("weight", 0.0)),
            omct_mode=str(freq.get("mode", "penalty")),
            workspace=WorkspaceSpec.from_dict(data.get("workspace", {}),
                                              where=f"{where} [workspace]"),
            false_cues=FalseCueSpec.model_validate(data.get("false_cues", {})),
            envelope=(_resolved_envelope(data["envelope"], base_dir, f"{where} [envelope]")
                      if "envelope" in data else None),
            screening=(ScreeningSpec.from_table(data["screening"], f"{where} [screening]")
                       if "screening" in data else None),
            base_dir=base_dir,
            config_text=config_text,
        )
        for key, value in overrides.items():
            if value is None:
                continue
            if key not in kwargs:
                raise ConfigError(f"unknown override {key!r}")
            if key in ("traces", "validation"):
                value = _as_specs(value)
            kwargs[key] = Path(value) if isinstance(kwargs[key], Path) else value
        if overrides.get("traces") is not None and overrides.get("trace_path") is None:
            kwargs["trace_path"] = kwargs["traces"][0].path
        if kwargs["max_evaluations"] is None and kwargs["max_time_s"] is None:
            raise ConfigError(f"{where}: [optimizer] needs max_evaluations or max_time_s")
        try:
            return cls(**kwargs)
        except ConfigError as exc:  # an override the file did not check
            raise ConfigError(f"{where}: {exc}") from None


def _resolved_envelope(table: Mapping[str, Any], base_dir: Path, where: str) -> EnvelopeSpec:
    """An ``[envelope]`` table with its traces' ranges joined in: every channel explicit,
    so the run's recorded config does not depend on those files any more."""
    ranges = EnvelopeSpec.from_table(table, where).ranges(base_dir)
    return EnvelopeSpec(**ranges)


def _step(value: Any) -> float | None:
    """A ``solver_step_s`` value: ``"fmu"`` is the FMU's own step (None)."""
    return None if value == "fmu" else float(value)


def _pareto_keys(opt: Mapping[str, Any], names: Sequence[str], options: Mapping[str, Any],
                 where: str, labels: Sequence[str] = ()) -> tuple[tuple[str, ...], str]:
    """``[optimizer] objectives`` and ``select``, checked against the optimizers named; a
    multi-trace run may also name one trace's figure, ``<label>.<column>``."""
    here = f"{where} [optimizer]"
    multi = [n for n in names if n in MULTI_OBJECTIVE_OPTIMIZERS]
    given = [k for k in ("objectives", "select") if k in opt]
    if given and not multi:
        verb = "apply" if len(given) > 1 else "applies"
        raise ConfigError(f"{here} {' and '.join(given)} {verb} only to multi-objective "
                          f"optimizers ({', '.join(MULTI_OBJECTIVE_OPTIMIZERS)}), none of "
                          "which is in names")
    objectives = opt.get("objectives", list(DEFAULT_OBJECTIVES))
    if isinstance(objectives, str) or not isinstance(objectives, Sequence) or not all(
            isinstance(o, str) for o in objectives):
        raise ConfigError(f"{here} objectives must be a list of record column names, "
                          f"got {objectives!r}")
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
        raise ConfigError(f"{here} objectives: {', '.join(map(repr, repeated))} given twice")
    if multi and len(objectives) < 2:
        raise ConfigError(f"{here} objectives: a multi-objective optimizer needs at least 2, "
                          f"got {len(objectives)}")
    select = opt.get("select", DEFAULT_SELECT)
    if select not in SELECTION_RULES:
        raise ConfigError(f"{here} select must be one of {', '.join(SELECTION_RULES)}, "
                          f"got {select!r}")
    for name in multi:
        if "n_objectives" in options.get(name, {}):
            raise ConfigError(f"{where} [optimizer.options.{name}] n_objectives is set by "
                              "[optimizer] objectives; remove it")
    return tuple(objectives), str(select)


def _fitness_table(table: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(table)
    for key in ("metrics", "dofs"):
        if key in out:
            out[key] = tuple(out[key])
    return out
