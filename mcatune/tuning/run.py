"""A tuning run: read the TOML config, build the FMUs if needed, search the washout's
parameters with one or more optimizers, record every evaluation, resume when interrupted.

Run directory ``<output_dir>/<name>/``: ``config.toml`` (the config as given),
``traces.json`` (the traces as the run started; a resume must use the same), one
sub-directory per optimizer (a :class:`~mcatune.tuning.store.RunRecord`: ``evaluations.csv``,
``state.json``, ``best.json``) and ``summary.json`` (the best of all optimizers, with its
fidelity and workspace figures, the traces, and the defaults and the tuned set re-run per
trace).

Traces (``docs/multitrace.md``): ``[trace] path = "..."``, or ``paths = [...]`` (with
``weights``), or ``[[trace.files]]`` tables (``label``, ``weight``, ``mapping``,
``start_s``, ``end_s``, ``fade_in_s``, ``prepend``); ``aggregate`` (``mean``, ``max``,
``quantile`` with ``quantile``) says how the tuning traces combine into one fitness
(:meth:`mcatune.evaluate.Evaluator.evaluate_traces`). ``[validation]`` lists traces not
tuned on, on which the defaults and the tuned set are re-run at the end.

``[execution]``: ``kind`` (serial, process, dask), ``n_workers``, ``scheduler``,
``max_tasks_per_child`` (default none: workers are replaced on memory growth), and the
isolation settings of :func:`~mcatune.tuning.executors.executor_from_config`:
``timeout_s`` (per evaluation; default derived from the first evaluations),
``first_timeout_s``, ``in_process`` (serial only, for debugging) and
``max_memory_growth_mib``. A run in which no evaluation succeeded (or a budget of 0) ends
with a one-line RunError, the failures counted by kind in each optimizer's ``state.json``,
and no ``best.json``.

``[platform] parameters`` sets platform FMU parameters (e.g. its stroke; the workspace
figures use the limits they give); ``[search] outside_range`` lets the listed
``[search] values`` lie outside the washout FMU's declared range (an explicit opt-in,
listed in the summary). Both: ``docs/runs.md``.

The ``[workspace]`` table (:class:`~mcatune.workspace.WorkspaceSpec`, ``docs/workspace.md``)
says how the platform's workspace use enters the fitness; by default a candidate that
reaches a stroke end or uses more than 90 % of the stroke ranks behind every one that does
not (``mode = "constraint"``).

A multi-objective optimizer (``nsga2``, ``docs/multiobjective.md``) minimises the record
columns ``[optimizer] objectives`` (default fidelity and peak stroke fraction) with the
workspace violation as its constraint when ``[workspace] mode = "constraint"``; the rule
``[optimizer] select`` (``best_feasible`` or ``knee``) then picks the one set the run
reports, from the records; the optimizer's sub-directory gets a ``front.csv``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcatune.config import check_tune_config, validate_config
from mcatune.cues import FalseCueSpec
from mcatune.envelope import EnvelopeSpec
from mcatune.errors import ConfigError, McatuneError, RunError
from mcatune.evaluate import (
    DEFAULT_AGGREGATE,
    DEFAULT_PLATFORM_SOLVER_STEP_S,
    DEFAULT_QUANTILE,
    DEFAULT_WASHOUT_SOLVER_STEP_S,
    EvaluationSetup,
    TraceSpec,
    check_aggregate,
    same_path,
    unique_labels,
)
from mcatune.indicators import FitnessSpec
from mcatune.models import DEFAULT_PLATFORM, DEFAULT_WASHOUT
from mcatune.tuning.executors import VectorSpec, executor_from_config
from mcatune.tuning.fidelity import ScreeningSpec, screening_objective
from mcatune.tuning.objective import batch_objective, columns_of
from mcatune.tuning.optimizers import (
    MULTI_OBJECTIVE_OPTIMIZERS,
    Budget,
    default_method,
    default_options,
    make_optimizer,
    minimize,
)
from mcatune.tuning.optimizers.progress import ProgressBar
from mcatune.tuning.pareto import SELECTION_RULES
from mcatune.tuning.space import SearchSpace, search_space_from_fmu
from mcatune.tuning.store import (
    CONSTRAINT_VIOLATION,
    OBJECTIVE_COLUMNS,
    STATE_FILE,
    SearchRecord,
    sha256_of,
    write_json,
)
from mcatune.workspace import RECORD_KEYS as WORKSPACE_RECORD_KEYS
from mcatune.workspace import WorkspaceSpec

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
            from mcatune.export.build import DEFAULT_MODELICA_DIR

            if DEFAULT_MODELICA_DIR.is_dir():
                from mcatune.export.model import mo_files

                if any(f.stem == path.stem for f in mo_files(DEFAULT_MODELICA_DIR)):
                    hint = (f" (it is one of ours: build it with "
                            f"`mcatune build <Package>.{path.stem}`)")
            raise ConfigError(f"FMU not found: {path}{hint}")
        return path.resolve()
    from mcatune.export import ensure_fmu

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
    """How false cues enter the fitness (``[false_cues]``: :class:`mcatune.cues.FalseCueSpec`,
    the same model the config file is checked with)."""
    envelope: EnvelopeSpec | None = None
    """The vehicle's envelope (``[envelope]``, :class:`mcatune.envelope.EnvelopeSpec`, with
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
        (:mod:`mcatune.config`) first; relative paths start at ``base_dir`` (default the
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


@dataclass
class TuneResult:
    """What a run found, per optimizer and overall."""

    run_dir: Path
    space: SearchSpace
    best_parameters: dict[str, float]
    best_fitness: float
    best_optimizer: str
    per_optimizer: dict[str, dict[str, Any]]


def _resolved(spec: TraceSpec) -> TraceSpec:
    """The spec with absolute paths (workers may run elsewhere)."""
    return dataclasses.replace(spec, path=spec.path.resolve(),
                               mapping=None if spec.mapping is None else spec.mapping.resolve())


def prepare(config: TuneConfig) -> tuple[EvaluationSetup, SearchSpace]:
    """Build or locate the FMUs, check every trace (tuning and validation: a bad file is a
    TraceError naming file, column and row; a trace that starts mid-manoeuvre without a
    fade-in warns here, once) and the search space."""
    traces = tuple(_resolved(t) for t in config.traces)
    for spec in (*traces, *config.validation):
        spec.load()  # fail early, with the trace's own message
    washout = resolve_fmu(config.washout_fmu, config.base_dir)
    platform = resolve_fmu(config.platform_fmu, config.base_dir)
    _check_platform(platform, config.platform_mapping)
    platform_parameters = _checked_platform_parameters(config, platform)
    space = _search_space(config, washout)
    setup = EvaluationSetup(
        washout_fmu=washout,
        platform_fmu=platform,
        trace_path=traces[0].path,
        platform_mapping=config.platform_mapping,
        fitness=config.fitness,
        head_offset_m=config.head_offset_m,
        washout_solver_step_s=config.washout_solver_step_s,
        platform_solver_step_s=config.platform_solver_step_s,
        fixed_parameters=tuple(sorted(space.fixed.items())),
        omct_criteria=config.omct_criteria,
        omct_weight=config.omct_weight,
        omct_mode=config.omct_mode,
        workspace=config.workspace,
        false_cues=config.false_cues,
        envelope=config.envelope,
        traces=traces,
        aggregate=config.aggregate,
        quantile=config.quantile,
        platform_parameters=tuple(sorted(platform_parameters.items())),
    )
    if config.envelope is not None:
        _check_envelope(setup)
    return setup, space


def _check_envelope(setup: EvaluationSetup) -> None:
    """Build the envelope certifier once, here, so that a washout or platform it cannot
    certify (a washout other than the classical one, a platform without actuator outputs
    or pose limits) is one line before the run starts, not a failure of every evaluation
    in the workers."""
    from mcatune.envelope import EnvelopeCertifier  # brings the linear model: only if asked

    try:
        EnvelopeCertifier(dataclasses.replace(setup, envelope=None), setup.envelope)
    except McatuneError as exc:
        raise ConfigError(f"[envelope]: {exc}".replace("[envelope]: [envelope]: ",
                                                        "[envelope]: ")) from None


def _checked_platform_parameters(config: TuneConfig, platform: Path) -> dict[str, float]:
    """``[platform] parameters`` checked against the platform FMU: each a settable Real
    parameter of it, inside its declared range (one ConfigError naming key and FMU)."""
    if not config.platform_parameters:
        return {}
    from mcatune.evaluate import check_platform_parameters
    from mcatune.fmu.instance import load_model_description

    md = load_model_description(platform)
    return check_platform_parameters({v.name: v for v in md.modelVariables},
                                     config.platform_parameters, platform.name)


def _search_space(config: TuneConfig, washout: Path) -> SearchSpace:
    """The search space of the config on the washout FMU; the values of
    ``[search] outside_range`` are fixed as given, whatever the declared range (each must
    be a fixed tunable parameter of the FMU)."""
    outside = {n: float(config.values[n]) for n in config.outside_range}
    inside = {k: v for k, v in config.values.items() if k not in outside}
    space = search_space_from_fmu(washout, free=config.free, bounds=config.bounds,
                                  values=inside)
    for name in outside:
        if name in space.names:
            raise ConfigError(f"[search] outside_range: {name!r} is a free parameter (a "
                              "fixed value goes outside its range, not a search)")
        if name not in space.fixed:
            import difflib

            close = difflib.get_close_matches(name, list(space.fixed))
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ConfigError(f"[search] outside_range: {name!r} is not a tunable parameter "
                              f"of {washout.name}{hint}")
    if not outside:
        return space
    return SearchSpace(space.parameters, {**space.fixed, **outside})


def outside_range_facts(config: TuneConfig, washout: Path) -> dict[str, dict[str, Any]]:
    """Per ``[search] outside_range`` name: the value fixed, the FMU's declared range and
    whether the value lies outside it (the summary's ``outside_range``)."""
    if not config.outside_range:
        return {}
    from mcatune.fmu.instance import load_model_description
    from mcatune.tuning.space import tunable_parameters

    declared = {p.name: p for p in tunable_parameters(load_model_description(washout))}
    out = {}
    for name in config.outside_range:
        p, v = declared[name], float(config.values[name])
        out[name] = {"value": v, "declared_range": [p.lower, p.upper],
                     "outside": not p.lower <= v <= p.upper}
    return out


def _check_platform(platform: Path, mapping: Path | None) -> None:
    """The platform FMU against the platform contract under the config's mapping (read
    here: a missing or bad mapping file is named now, not in a worker)."""
    from mcatune.fmu.contract import load_mapping, require_platform_fmu

    require_platform_fmu(platform, load_mapping(mapping) if mapping is not None else None)


def with_measured_optimizer(config: TuneConfig, space: SearchSpace) -> TuneConfig:
    """``config`` with ``[optimizer] names = "auto"`` (the default) replaced by the optimizer
    and options the time-to-quality benchmark found best for this many free parameters and
    this budget (:func:`~mcatune.tuning.optimizers.default_method`, docs/optimizers.md); the
    config's own options for that optimizer win key by key. Other configs are unchanged."""
    if tuple(config.optimizers) != (AUTO_OPTIMIZER,):
        return config
    budget = config.max_evaluations if config.max_time_s is None else None
    method = default_method(space.dim, budget)
    options = {**default_options(method, space.dim),
               **config.optimizer_options.get(method, {})}
    return dataclasses.replace(config, optimizers=(method,),
                               optimizer_options={method: options})


def check_optimizers(config: TuneConfig, space: SearchSpace) -> None:
    """Build each optimizer of the run once, as the run will (its options checked)."""
    for name in config.optimizers:
        options = dict(config.optimizer_options.get(name, {}))
        if name in MULTI_OBJECTIVE_OPTIMIZERS:
            options["n_objectives"] = len(config.objectives)
        try:
            make_optimizer(name, space.lower, space.upper, seed=config.seed, **options)
        except ConfigError as exc:
            raise ConfigError(f"[optimizer.options.{name}]: {exc}") from None


def validation_setup(config: TuneConfig, setup: EvaluationSetup) -> EvaluationSetup | None:
    """``setup`` on the config's validation traces instead of its tuning traces (None when
    the config has none)."""
    if not config.validation:
        return None
    traces = tuple(_resolved(t) for t in config.validation)
    return dataclasses.replace(setup, trace_path=traces[0].path, traces=traces)


KEEP = ("fitness", "fidelity", "indicators", "workspace_use", "per_trace", "false_cue_use",
        "constraint_violation", "envelope")
"""What a worker sends back per evaluation: the figures, no time signals."""


def executor_for(config: TuneConfig) -> Any:
    """The executor of a run's ``[execution]`` table, isolation settings included."""
    options = {k: getattr(config, k) for k in ("first_timeout_s", "max_memory_growth_mib")
               if getattr(config, k) is not None}
    return executor_from_config(config.executor, config.n_workers, config.scheduler,
                                config.max_tasks_per_child, timeout_s=config.timeout_s,
                                in_process=bool(config.in_process),
                                ship_files=config.ship_files,
                                allowed_failures=config.allowed_failures, **options)


def traces_record(config: TuneConfig) -> dict[str, Any]:
    """The run's traces as plain values (``traces.json``; a resume must match it)."""
    return {"traces": [_resolved(t).describe() for t in config.traces],
            "validation": [_resolved(t).describe() for t in config.validation],
            "aggregate": config.aggregate, "quantile": config.quantile}


def _trace_info(specs: Sequence[TraceSpec]) -> list[dict[str, Any]]:
    """Per trace: its spec, file hash, duration, samples and notes (as replayed)."""
    out = []
    for spec in specs:
        spec = _resolved(spec)
        trace = spec.load(quiet=True)
        out.append({**spec.describe(), "sha256": sha256_of(spec.path),
                    "duration_s": trace.duration_s, "n_samples": trace.n_samples,
                    "dt_s": trace.dt_s, "notes": list(trace.notes)})
    return out


def tune(config: TuneConfig, progress: bool = True) -> TuneResult:
    """Run (or resume) the tuning described by ``config``.

    Everything is checked before the run folder exists (:meth:`mcatune.runs.Run.start`);
    each optimizer runs to its budget; an interrupted run is resumed by running the same
    config again (recorded evaluations are not repeated); a finished run is never
    overwritten. At the end the washout defaults and the run's set are re-run on every
    tuning and validation trace (``summary.json`` ``per_trace``).
    """
    from mcatune.runs import Run

    return Run.start(config).execute(progress)


def execute(config: TuneConfig, run_dir: Path, setup: EvaluationSetup, space: SearchSpace,
            progress: bool = True, *, budgets: Mapping[str, int] | None = None,
            warm_start: Any = None, extra: Mapping[str, Any] | None = None) -> TuneResult:
    """The optimizers of a checked run whose folder exists (:class:`mcatune.runs.Run`),
    then ``summary.json``. ``budgets``: per optimizer, an evaluation budget that replaces
    the config's (a continuation, :mod:`mcatune.tuning.continuation`); ``warm_start``: a
    (k, dim) array of sets every optimizer starts from; ``extra``: more summary entries
    (``warm_start``, ``continued``)."""
    from mcatune.runs import SUMMARY_FILE, resolved_toml

    summary_path = run_dir / SUMMARY_FILE
    info = {"traces": _trace_info(config.traces), "validation": _trace_info(config.validation)}
    spec = VectorSpec(setup, space, KEEP)
    text = resolved_toml(config)
    per_optimizer: dict[str, dict[str, Any]] = {}
    with executor_for(config) as executor:
        for name in config.optimizers:
            budget = (Budget(int(budgets[name]), None) if budgets and name in budgets
                      else Budget(config.max_evaluations, config.max_time_s))
            per_optimizer[name] = _run_one(config, run_dir, name, space, spec, executor,
                                           progress, text, budget, warm_start)
        ok = {n: o for n, o in per_optimizer.items() if o.get("parameters")}
        if not ok:
            raise RunError(_no_success_message(config, per_optimizer))
        best_name = min(ok, key=lambda n: ok[n]["fitness"])
        best = per_optimizer[best_name]
        final = _final_evaluations(config, setup, space, executor, best["parameters"])
    notes = _final_notes(final, best["fitness"])
    summary = {
        "name": config.name,
        "best_optimizer": best_name,
        "best_fitness": best["fitness"],
        "best_fidelity": best.get("fidelity"),
        "best_workspace": best.get("workspace"),
        "workspace": {"mode": config.workspace.mode,
                      "max_stroke_fraction": config.workspace.max_stroke_fraction,
                      "max_velocity_fraction": config.workspace.max_velocity_fraction,
                      "weight": config.workspace.weight},
        "best_parameters": best["parameters"],
        "optimizers": per_optimizer,
        **_pareto_summary(per_optimizer, best_name),
        "washout_fmu": str(setup.washout_fmu),
        "platform_fmu": str(setup.platform_fmu),
        "platform_parameters": dict(setup.platform_parameters),
        "outside_range": outside_range_facts(config, setup.washout_fmu),
        "trace": str(setup.trace_path),
        "traces": info["traces"],
        "validation": info["validation"],
        "aggregate": {"rule": config.aggregate, "quantile": config.quantile},
        "per_trace": final,
        "notes": notes,
        "seed": config.seed,
        "config_dir": str(config.base_dir),
        "sha256": {
            "washout_fmu": sha256_of(setup.washout_fmu),
            "platform_fmu": sha256_of(setup.platform_fmu),
            "trace": sha256_of(setup.trace_path),
        },
        **{k: v for k, v in (extra or {}).items() if v is not None},
    }
    write_json(summary_path, summary)
    return TuneResult(run_dir, space, best["parameters"], best["fitness"], best_name,
                      per_optimizer)


def _none_if_nan(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _figures(result: Any, labels: Sequence[str]) -> dict[str, Any]:
    """One final evaluation (a TaskResult) as summary figures: fitness, fidelity, workspace
    and indicators of the aggregate, and the same per trace."""
    if result.error is not None:
        return {"error": result.error, "failure": result.failure}
    cols = columns_of(result)
    value = result.value

    def split(flat: Mapping[str, float]) -> dict[str, Any]:
        return {"fidelity": _none_if_nan(flat.get("fidelity", math.nan)),
                "workspace": {k: _none_if_nan(flat[k]) for k in WORKSPACE_RECORD_KEYS
                              if k in flat},
                "indicators": {k: _none_if_nan(v) for k, v in flat.items()
                               if k not in ("fidelity", *WORKSPACE_RECORD_KEYS)}}

    per = value.get("per_trace")
    if per is None:  # one trace: its figures are the aggregate's
        per = {labels[0]: {k: v for k, v in cols.items()}}
    prefixes = tuple(f"{label}." for label in labels)
    aggregate = split({k: v for k, v in cols.items() if not k.startswith(prefixes)})
    return {"fitness": _none_if_nan(float(value["fitness"])), **aggregate,
            "per_trace": {label: split(figures) for label, figures in per.items()}}


def _final_evaluations(config: TuneConfig, setup: EvaluationSetup, space: SearchSpace,
                       executor: Any, tuned: Mapping[str, float]) -> dict[str, Any]:
    """The washout defaults (free parameters at their defaults, the others as the config
    fixes them) and the tuned set, re-run on the tuning traces and on the validation
    traces through the run's executor: ``{"tuning"|"validation": {"defaults"|"tuned":
    figures}}``."""
    import numpy as np

    X = np.array([[p.default for p in space.parameters],
                  [float(tuned[n]) for n in space.names]], dtype=float).reshape(2, space.dim)
    out: dict[str, Any] = {}
    for role, s in (("tuning", setup), ("validation", validation_setup(config, setup))):
        if s is None:
            continue
        results = executor.map(VectorSpec(s, space, KEEP), X)
        out[role] = {which: _figures(r, s.labels)
                     for which, r in zip(("defaults", "tuned"), results, strict=True)}
    return out


def _final_notes(final: Mapping[str, Any], best_fitness: float) -> list[str]:
    """Facts from the final re-runs worth a line in the report."""
    notes = []
    tuned = final.get("tuning", {}).get("tuned", {})
    if "error" in tuned:
        notes.append(f"re-running the tuned set on the tuning traces failed: {tuned['error']}")
    elif tuned.get("fitness") is not None and not math.isclose(
            tuned["fitness"], best_fitness, rel_tol=1e-9, abs_tol=1e-12):
        notes.append(f"the tuned set re-run gives fitness {tuned['fitness']:.9g}, the records "
                     f"{best_fitness:.9g}")
    for role in ("tuning", "validation"):
        for which, figures in final.get(role, {}).items():
            if "error" in figures and not (role == "tuning" and which == "tuned"):
                notes.append(f"the {which} on the {role} traces failed: {figures['error']}")
    return notes


def _no_success_message(config: TuneConfig, per_optimizer: Mapping[str, Mapping[str, Any]]
                        ) -> str:
    """One line: no optimizer has a successful evaluation, with failure counts by reason."""
    parts = []
    for name, o in per_optimizer.items():
        counts = o.get("failures") or {}
        n = int(o.get("n_evaluations", 0) or 0)
        detail = ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) or "none evaluated"
        parts.append(f"{name}: {n} evaluation(s), failures {detail}")
    return (f"run {config.name}: no successful evaluation ({'; '.join(parts)}); see "
            f"{config.run_dir}/<optimizer>/evaluations.csv (error, failure columns)")


def _pareto_summary(per_optimizer: Mapping[str, Mapping[str, Any]], best_name: str
                    ) -> dict[str, Any]:
    """``{"pareto": ...}`` of the multi-objective optimizer that gave the run's set (else the
    first one run), or nothing when none ran."""
    multi = [n for n, o in per_optimizer.items() if "pareto" in o]
    if not multi:
        return {}
    name = best_name if best_name in multi else multi[0]
    return {"pareto": {"optimizer": name, **per_optimizer[name]["pareto"]}}


def _run_one(config: TuneConfig, run_dir: Path, name: str, space: SearchSpace,
             spec: VectorSpec, executor: Any, progress: bool, config_text: str,
             budget: Budget | None = None, warm_start: Any = None) -> dict[str, Any]:
    sub = run_dir / name
    options = dict(config.optimizer_options.get(name, {}))
    seed = config.seed
    multi = name in MULTI_OBJECTIVE_OPTIMIZERS
    violation = config.violation_column
    state = sub / STATE_FILE
    if state.exists() and json.loads(state.read_text()).get("status") == "finished":
        best_file = sub / "best.json"
        best = json.loads(best_file.read_text()) if best_file.exists() else {}
        finished_state = json.loads(state.read_text())
        out = {"fitness": best.get("fitness", math.inf), "parameters": best.get("params", {}),
               "fidelity": best.get("fidelity"), "workspace": best.get("workspace"),
               "n_evaluations": int(finished_state.get("n_evaluations", 0)),
               "failures": finished_state.get("failures", {}), "resumed": "finished",
               **_read_history(sub)}
        selection = finished_state.get("selection")
        if multi and selection is not None:
            out.update(_selection_entries(selection))
        return out
    meta: dict[str, Any] = {"optimizer_options": options, "run": config.name}
    if len(config.traces) > 1:
        meta["traces"] = list(config.labels)
    if multi:
        options["n_objectives"] = len(config.objectives)
        meta.update(objectives=list(config.objectives), select=config.select,
                    violation=violation)
    record_config = sub / "config.toml"
    if record_config.exists():  # the run's identity was checked by Run.start
        config_text = record_config.read_text()
    with SearchRecord.open(sub, config_text, space, optimizer=name, seed=seed,
                           meta=meta) as rec:
        optimizer = make_optimizer(name, space.lower, space.upper, seed=rec.seed, **options)
        if warm_start is not None:
            optimizer.warm_start(warm_start)
        if budget is None:
            budget = Budget(config.max_evaluations, config.max_time_s)
        bar = ProgressBar(total=budget.max_evaluations, desc=name) if progress else None
        objective = (batch_objective(rec, executor, spec, objectives=config.objectives,
                                     violation=violation)
                     if multi else batch_objective(rec, executor, spec))
        screening = None
        if config.screening is not None and not multi:
            screening = screening_objective(objective, executor, spec, config.screening)
            objective = screening
        try:
            result = minimize(objective, optimizer, budget, bar,
                              time_spent_s=rec.elapsed_before_s)
        finally:
            if bar is not None:
                bar.close()
        # the search's own course first: the record's state marks it finished next
        history = {"history": [[int(n), float(f)] for n, f in result.history],
                   "info": json.loads(json.dumps(result.info, default=str))}
        write_json(sub / HISTORY_FILE, history)
        selection = (rec.finish(result, objectives=config.objectives, rule=config.select,
                                violation=violation)
                     if multi else rec.finish(result))
    # The set and fitness from the records (best.json: the best row, or the row a
    # multi-objective rule chose), so optimizers are compared like with like; none when no
    # evaluation succeeded.
    best_file = sub / "best.json"
    best = json.loads(best_file.read_text()) if best_file.exists() else {}
    out = {
        "fitness": float(best["fitness"]) if best else math.inf,
        "parameters": best.get("params", {}),
        "fidelity": best.get("fidelity"),
        "workspace": best.get("workspace"),
        "n_evaluations": int(result.n_evaluations),
        **({"screening": screening.counts()} if screening is not None else {}),
        "failures": rec.failure_counts(),
        "elapsed_s": float(result.elapsed_s),
        "stop_reasons": {k: str(v) for k, v in dict(result.stop_reasons).items()},
        **history,
    }
    if selection is not None:
        out.update(_selection_entries(selection))
    return out


HISTORY_FILE = "history.json"
"""``<run>/<optimizer>/history.json``: the search's best-so-far course, (evaluations told,
best fitness) at each improvement, and the optimizer's own facts (``info``), written as the
search finishes."""


def _read_history(sub: Path) -> dict[str, Any]:
    """The ``history`` and ``info`` of a finished search (empty lists/dicts when it
    finished before ``history.json`` was written)."""
    path = sub / HISTORY_FILE
    data = json.loads(path.read_text()) if path.exists() else {}
    return {"history": data.get("history", []), "info": data.get("info", {})}


def _selection_entries(selection: Mapping[str, Any]) -> dict[str, Any]:
    """Per-optimizer summary entries of a multi-objective run's selection."""
    return {
        "selection": {k: selection.get(k) for k in ("rule", "eval", "feasible", "note")},
        "front_size": int(selection.get("front_size", 0)),
        "pareto": {"objectives": list(selection.get("objectives", [])),
                   "violation": selection.get("violation"),
                   "select": selection.get("rule"),
                   "front": list(selection.get("front", [])),
                   "chosen": selection.get("eval")},
    }
