"""A run: one folder ``<output_dir>/<name>/`` that holds everything of one tuning, and the
one place that knows its layout (``docs/runs.md``).

Layout: ``config.toml`` (the resolved config: every setting explicit, every path absolute,
so the folder can be read from anywhere; a header line marks it), ``traces.json`` (the
traces as the run started), one folder per optimizer (its
:class:`~mcatune.tuning.store.SearchRecord`: ``evaluations.csv``, ``state.json``,
``best.json``, ``front.csv``; and ``history.json``, the search's best-so-far course),
``summary.json`` (written last: its presence is what "finished" means) and ``report/``
(``mcatune report``'s default output).

:meth:`Run.create` checks everything that can be checked before the folder exists (the
schema, the FMUs and the platform contract, the traces, the parameters, the optimizers and
their options, the executor settings); only then is the folder made, under a temporary
name inside the output folder, and renamed into place: a rejected config leaves nothing and
does not block the name. :meth:`Run.open` reads a run folder, also one written before the
resolved config existed (the config's directory is then found as before).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tomllib
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcatune.errors import ConfigError, McatuneError, RunError
from mcatune.runs.config import check_run_name

CONFIG_FILE = "config.toml"
TRACES_FILE = "traces.json"
SUMMARY_FILE = "summary.json"
REPORT_DIR = "report"
RESOLVED_HEADER = "# mcatune run config, resolved: every setting explicit, paths absolute"
"""The first line of a run's ``config.toml`` written by :meth:`Run.create`."""
IDENTITY_EXCLUDED = ("execution",)
"""Tables that may differ when a run is resumed (how it runs, not what it computes)."""
CONTINUED_FILE = "continued.json"
"""A continued run's continuations (:mod:`mcatune.runs.continuation`)."""
WARM_START_FILE = "warm_start.json"
"""A warm-started run's sets from the other run (:mod:`mcatune.runs.continuation`)."""
REPORT_HTML = "report.html"


class VerdictWarning(UserWarning):
    """The verdict of a finished run could not be computed (the run itself is complete)."""


@dataclass(frozen=True)
class Best:
    """A run's best set: all washout parameter values, its fitness, the optimizer."""

    parameters: dict[str, float]
    fitness: float
    optimizer: str


# --- the resolved config as TOML ----------------------------------------------------


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str | Path):
        return json.dumps(str(v))
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) \
            + " }"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if hasattr(v, "item"):
        return _toml_value(v.item())
    raise ConfigError(f"cannot write {v!r} to a config TOML")


def _toml_key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)


def to_toml(data: Mapping[str, Mapping[str, Any]], header: str = "") -> str:
    """Tables of plain values as TOML: ``[table]``, ``[table.sub]`` for a nested mapping,
    ``[[table.key]]`` for a list of mappings (enough for a run config)."""
    lines = [header] if header else []
    for name, table in data.items():
        scalars = {k: v for k, v in table.items()
                   if not isinstance(v, Mapping) and not _is_table_list(v)}
        lines += ["", f"[{name}]"] + [f"{_toml_key(k)} = {_toml_value(v)}"
                                      for k, v in scalars.items()]
        for k, v in table.items():
            if isinstance(v, Mapping):
                lines += ["", f"[{name}.{_toml_key(k)}]"]
                for kk, vv in v.items():
                    lines.append(f"{_toml_key(kk)} = {_toml_value(vv)}")
            elif _is_table_list(v):
                for entry in v:
                    lines += ["", f"[[{name}.{_toml_key(k)}]]"]
                    lines += [f"{_toml_key(kk)} = {_toml_value(vv)}" for kk, vv in entry.items()]
    return "\n".join(lines).lstrip("\n") + "\n"


def _is_table_list(v: Any) -> bool:
    return isinstance(v, list | tuple) and bool(v) and all(isinstance(e, Mapping) for e in v)


def _fmu_value(spec: str, base: Path) -> str:
    if spec.endswith(".fmu"):
        p = Path(spec)
        return str((p if p.is_absolute() else base / p).resolve())
    return spec


def _trace_entry(spec: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"path": str(Path(spec.path).resolve()), "label": spec.label}
    if spec.weight != 1.0:
        out["weight"] = float(spec.weight)
    for key in ("start_s", "end_s"):
        if getattr(spec, key) is not None:
            out[key] = float(getattr(spec, key))
    if spec.mapping is not None:
        out["mapping"] = str(Path(spec.mapping).resolve())
    if spec.fade_in_s:
        out["fade_in_s"] = float(spec.fade_in_s)
        out["prepend"] = bool(spec.prepend)
    return out


def _step(value: float | None) -> float | str:
    return "fmu" if value is None else float(value)


def resolved_tables(config: Any) -> dict[str, dict[str, Any]]:
    """A TuneConfig as config tables with every setting explicit and every path absolute
    (reads back to an equal config with :meth:`TuneConfig.from_dict`)."""
    from mcatune.tuning.optimizers import MULTI_OBJECTIVE_OPTIMIZERS

    base = Path(config.base_dir)
    trace: dict[str, Any] = {"files": [_trace_entry(t) for t in config.traces],
                             "aggregate": config.aggregate}
    if config.aggregate == "quantile":
        trace["quantile"] = float(config.quantile)
    platform: dict[str, Any] = {"fmu": _fmu_value(config.platform_fmu, base)}
    if config.platform_mapping is not None:
        platform["mapping"] = str(Path(config.platform_mapping).resolve())
    platform["head_offset_m"] = [float(v) for v in config.head_offset_m]
    platform["solver_step_s"] = _step(config.platform_solver_step_s)
    if config.platform_parameters:
        platform["parameters"] = {k: float(v) for k, v in
                                  sorted(config.platform_parameters.items())}
    fit = config.fitness
    fitness: dict[str, Any] = {"metrics": list(fit.metrics), "dofs": list(fit.dofs),
                               "mode": fit.mode, "ed_window_s": float(fit.ed_window_s),
                               "compare": fit.compare}
    if fit.weights is not None:
        fitness["weights"] = dict(fit.weights)
    fitness["thresholds"] = {k: float(v) for k, v in dict(fit.thresholds).items()}
    optimizer: dict[str, Any] = {"names": list(config.optimizers)}
    if config.max_evaluations is not None:
        optimizer["max_evaluations"] = int(config.max_evaluations)
    if config.max_time_s is not None:
        optimizer["max_time_s"] = float(config.max_time_s)
    if any(n in MULTI_OBJECTIVE_OPTIMIZERS for n in config.optimizers):
        optimizer["objectives"] = list(config.objectives)
        optimizer["select"] = config.select
    if config.optimizer_options:
        optimizer["options"] = {k: dict(v) for k, v in config.optimizer_options.items()}
    execution: dict[str, Any] = {"kind": config.executor}
    for key in ("n_workers", "scheduler", "max_tasks_per_child", "timeout_s",
                "first_timeout_s", "max_memory_growth_mib", "ship_files",
                "allowed_failures"):
        if getattr(config, key) is not None:
            execution[key] = getattr(config, key)
    if config.in_process:
        execution["in_process"] = True
    ws = config.workspace
    workspace: dict[str, Any] = {"mode": ws.mode,
                                 "max_stroke_fraction": float(ws.max_stroke_fraction),
                                 "max_velocity_fraction": float(ws.max_velocity_fraction),
                                 "weight": float(ws.weight)}
    if ws.pose_limits:
        workspace["pose_limits"] = {d: [float(lo), float(hi)] for d, (lo, hi) in ws.pose_limits}
    tables: dict[str, dict[str, Any]] = {
        "run": {"name": config.name, "output_dir": str(Path(config.output_dir).resolve()),
                "seed": int(config.seed)},
        "trace": trace,
    }
    if config.validation:
        tables["validation"] = {"files": [_trace_entry(t) for t in config.validation]}
    tables["washout"] = {"fmu": _fmu_value(config.washout_fmu, base),
                         "solver_step_s": _step(config.washout_solver_step_s)}
    tables["platform"] = platform
    search: dict[str, Any] = {"free": "all" if config.free is None else list(config.free)}
    if config.bounds:
        search["bounds"] = {k: [float(lo), float(hi)] for k, (lo, hi) in config.bounds.items()}
    if config.values:
        search["values"] = {k: float(v) for k, v in config.values.items()}
    if config.outside_range:
        search["outside_range"] = list(config.outside_range)
    tables["search"] = search
    tables["fitness"] = fitness
    tables["optimizer"] = optimizer
    tables["execution"] = execution
    if config.omct_criteria is not None or config.omct_weight or config.omct_mode != "penalty":
        tables["frequency"] = {
            "criteria": "default" if config.omct_criteria is None
            else str(Path(config.omct_criteria).resolve()),
            "weight": float(config.omct_weight), "mode": config.omct_mode}
    tables["workspace"] = workspace
    tables["false_cues"] = config.false_cues.model_dump()
    if config.envelope is not None:
        tables["envelope"] = {k: [float(v[0]), float(v[1])]
                              for k, v in config.envelope.model_dump(exclude={"traces"}).items()
                              if v is not None}
    if config.screening is not None:
        sc = config.screening
        tables["screening"] = {"decimation": int(sc.decimation),
                               "washout_solver_step_s": float(sc.washout_solver_step_s),
                               "platform_solver_step_s": float(sc.platform_solver_step_s),
                               "policy": sc.policy, "margin": float(sc.margin),
                               "top_k": int(sc.top_k)}
    return tables


def resolved_toml(config: Any) -> str:
    """The text of a run's ``config.toml``."""
    return to_toml(resolved_tables(config), RESOLVED_HEADER)


def _identity(text: str) -> dict[str, Any] | None:
    """What a resumed run must share with the run as it started: the resolved config less
    :data:`IDENTITY_EXCLUDED` and the run's place (None: not a resolved config)."""
    if not text.startswith(RESOLVED_HEADER):
        return None
    data = tomllib.loads(text)
    for key in IDENTITY_EXCLUDED:
        data.pop(key, None)
    data.get("run", {}).pop("output_dir", None)
    return data


# --- the run ------------------------------------------------------------------------


class Run:
    """One run folder: its config, records, summary and report (use :meth:`create`,
    :meth:`start` or :meth:`open`)."""

    def __init__(self, directory: Path, config: Any, prepared: Any = None) -> None:
        self.directory = Path(directory)
        self.config = config
        self._prepared = prepared  # (setup, space) once checked, for execute()
        self._collected: Any = None  # the ReportData the verdict was computed from

    def __repr__(self) -> str:
        state = "finished" if self.finished else "not finished"
        return f"Run({str(self.directory)!r}, {state})"

    # --- making and opening -----------------------------------------------------------
    @classmethod
    def check(cls, config: Any) -> tuple[Any, Any, Any]:
        """Everything about ``config`` that can be checked without writing anything: the
        FMUs (built if needed) and the platform contract, the traces, the parameters, the
        optimizers with their options, the executor settings. Returns (setup, space,
        config with ``names = "auto"`` resolved to the measured optimizer)."""
        from mcatune.runs.tune import check_optimizers, prepare, with_measured_optimizer

        check_run_name_of(config)
        setup, space = prepare(config)
        config = with_measured_optimizer(config, space)
        check_optimizers(config, space)
        return setup, space, config

    @classmethod
    def create(cls, config: Any, warm_start: str | Path | None = None) -> Run:
        """Check ``config`` (:meth:`check`), then make its run folder with the resolved
        ``config.toml`` and ``traces.json`` (and ``warm_start.json`` when ``warm_start``
        names another run whose best sets the optimizers start from); a folder of that
        name that holds a run is an error (a finished one is never overwritten; an
        unfinished one: :meth:`start`)."""
        *prepared, config = cls.check(config)
        directory = Path(config.run_dir)
        if _started(directory):
            raise _exists_error(directory, config)
        _make_folder(directory, config, _warm_start_record(warm_start, prepared[1], config))
        return cls(directory, config, prepared)

    @classmethod
    def start(cls, config: Any, warm_start: str | Path | None = None) -> Run:
        """The run of ``config``: a new one (:meth:`create`), or the unfinished run of the
        same config and traces in its folder, to be resumed (with the warm start it was
        started with: ``warm_start`` may be left out, or must name the same run). A
        finished run, one started with another config, other traces or another warm start,
        or one whose continuation did not finish, is a RunError."""
        *prepared, config = cls.check(config)
        directory = Path(config.run_dir)
        if not _started(directory):
            _make_folder(directory, config,
                         _warm_start_record(warm_start, prepared[1], config))
            return cls(directory, config, prepared)
        if (directory / SUMMARY_FILE).exists():
            raise RunError(f"run {config.name} finished ({directory / SUMMARY_FILE}); choose "
                           "another name (a finished run is never overwritten)")
        from mcatune.runs.continuation import pending, read_warm_start, same_source

        under_way = pending(directory)
        if under_way is not None:
            raise RunError(f"run {config.name} is being continued by "
                           f"{under_way['evaluations']} evaluations; go on with mcatune "
                           f"continue {directory} --evaluations {under_way['evaluations']}")
        recorded = read_warm_start(directory)
        if warm_start is not None and recorded is None:
            raise RunError(f"run {config.name} was started without a warm start ({directory}); "
                           "resume it without --warm-start or choose another name")
        if warm_start is not None and not same_source(recorded, warm_start):
            raise RunError(f"run {config.name} was warm-started from {recorded['source']}, "
                           f"not {Path(warm_start).resolve()}; resume it with that run or "
                           "choose another name")
        from mcatune.runs.tune import traces_record

        traces_file = directory / TRACES_FILE
        if traces_file.exists() and json.loads(traces_file.read_text()) != traces_record(config):
            raise RunError(f"run {config.name} was started on other traces ({traces_file}); "
                           "resume it with those or choose another name")
        config_file = directory / CONFIG_FILE
        given = config_file.read_text() if config_file.exists() else ""
        ours = _identity(resolved_toml(config))
        theirs = _identity(given)
        same = (theirs == ours) if theirs is not None else (
            not config.config_text or given == config.config_text)
        if not same:
            raise RunError(f"run {config.name} exists with another config ({config_file}); "
                           "resume it with that config or choose another name")
        return cls(directory, config, prepared)

    @classmethod
    def open(cls, path: str | Path) -> Run:
        """The run in folder ``path`` (its config read back from ``config.toml``)."""
        directory = Path(path).resolve()
        if not directory.is_dir():
            raise RunError(f"run directory not found: {directory}")
        if not (directory / CONFIG_FILE).exists():
            raise RunError(f"{directory}: not a run directory (no {CONFIG_FILE})")
        from mcatune.runs.continuation import with_budgets

        return cls(directory, with_budgets(_read_config(directory), directory))

    # --- what it holds ----------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.directory.name

    @property
    def finished(self) -> bool:
        """Whether the run ended with its summary (the one test of "finished")."""
        return (self.directory / SUMMARY_FILE).exists()

    @property
    def summary(self) -> dict[str, Any]:
        """``summary.json`` ({} while the run is not finished)."""
        return _read_json(self.directory / SUMMARY_FILE) if self.finished else {}

    @property
    def config_text(self) -> str:
        return (self.directory / CONFIG_FILE).read_text(encoding="utf-8")

    @property
    def optimizers(self) -> list[str]:
        """The optimizers of the config that have a record, in the config's order."""
        return [n for n in self.config.optimizers if self.record_dir(n).joinpath(
            "state.json").exists()]

    def record_dir(self, optimizer: str) -> Path:
        """The folder of one optimizer's record."""
        return self.directory / optimizer

    def records(self) -> dict[str, tuple[Any, list[str]]]:
        """Per optimizer with a record: its sound rows (a DataFrame) and the problems found
        (:func:`~mcatune.tuning.store.read_records`)."""
        import pandas as pd

        from mcatune.tuning.store import read_records

        out = {}
        for name in self.optimizers:
            try:
                out[name] = read_records(self.record_dir(name))
            except RunError as exc:
                out[name] = (pd.DataFrame(), [str(exc)])
        return out

    @property
    def evaluations(self) -> Any:
        """Every sound evaluation of every optimizer, one DataFrame (its ``optimizer``
        column says whose; columns a record lacks are NaN)."""
        import pandas as pd

        frames = [df for df, _ in self.records().values() if not df.empty]
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()

    @property
    def warnings(self) -> list[str]:
        """What is wrong with the records (damaged rows, empty files), one line each."""
        return [w for _, notes in self.records().values() for w in notes]

    @property
    def best(self) -> Best | None:
        """The run's set: the summary's once finished, else the best ``best.json`` so far;
        None if no evaluation succeeded."""
        from mcatune.tuning.store import BEST_FILE

        summary = self.summary
        if summary.get("best_parameters"):
            return Best({k: float(v) for k, v in summary["best_parameters"].items()},
                        float(summary["best_fitness"]), str(summary["best_optimizer"]))
        found = []
        for name in self.optimizers:
            path = self.record_dir(name) / BEST_FILE
            if path.exists():
                best = _read_json(path)
                if best.get("params") and best.get("fitness") is not None:
                    found.append(Best({k: float(v) for k, v in best["params"].items()},
                                      float(best["fitness"]), name))
        return min(found, key=lambda b: b.fitness) if found else None

    @property
    def warm_start(self) -> dict[str, Any] | None:
        """Where the run was warm-started from (``warm_start.json``: the other run, the
        sets taken from it), or None."""
        from mcatune.runs.continuation import read_warm_start

        return read_warm_start(self.directory)

    @property
    def continuations(self) -> list[dict[str, Any]]:
        """The run's continuations (``continued.json``), oldest first; [] if none."""
        from mcatune.runs.continuation import continuations

        return continuations(self.directory)

    @property
    def budgets(self) -> dict[str, int] | None:
        """Per optimizer, the evaluation budget its continuations gave it (None: the
        config's)."""
        from mcatune.runs.continuation import budgets

        return budgets(self.directory)

    @property
    def has_report(self) -> bool:
        """Whether the run folder holds a report (``<run>/report/report.html``)."""
        return (self.report_dir / REPORT_HTML).exists()

    # --- doing ------------------------------------------------------------------------
    def execute(self, progress: bool = True, *, verdict: bool = True) -> Any:
        """Run (or go on with) the optimizers to their budgets (a continuation's, when one
        is under way), write the summary, then compute the verdict and add it to the
        summary (:meth:`refresh_verdict`; a failure there is a VerdictWarning, the run is
        finished all the same). ``verdict=False`` leaves it for later (:meth:`verdict`
        computes it when asked): for batches of runs nobody reads one by one."""
        from mcatune.runs.continuation import (
            budgets,
            read_warm_start,
            summary_entry,
            warm_start_summary,
            warm_start_vectors,
        )
        from mcatune.runs.tune import execute

        if self.finished:
            raise RunError(f"run {self.name} finished ({self.directory / SUMMARY_FILE}); "
                           "a finished run is never overwritten")
        if self._prepared is None:
            *self._prepared, self.config = self.check(self.config)
        setup, space = self._prepared
        self._collected = None
        warm = read_warm_start(self.directory)
        result = execute(self.config, self.directory, setup, space, progress,
                         budgets=budgets(self.directory),
                         warm_start=None if warm is None else warm_start_vectors(
                             warm, space.names),
                         extra={"warm_start": warm_start_summary(warm),
                                "continued": summary_entry(self.directory)})
        if not verdict:
            return result
        try:
            self.refresh_verdict()
        except McatuneError as exc:
            warnings.warn(f"run {self.name}: no verdict in its summary ({exc}); mcatune "
                          f"verdict {self.directory} tries again", VerdictWarning,
                          stacklevel=2)
        return result

    def resume(self, progress: bool = True) -> Any:
        """Go on with an unfinished run from its own config (recorded evaluations are not
        repeated), or with its continuation if one was interrupted; a TuneResult."""
        from mcatune.runs.continuation import pending

        under_way = pending(self.directory)
        if under_way is not None and not self.finished:
            return self.continue_by(int(under_way["evaluations"]), progress=progress,
                                    report=False)
        return Run.start(self.config).execute(progress)

    def continue_by(self, evaluations: int, *, progress: bool = True,
                    report: bool | None = None, **execution: Any) -> Any:
        """Extend this finished run by ``evaluations`` per optimizer from where each
        optimizer stood (:mod:`mcatune.runs.continuation`): records appended, summary
        and verdict written anew, the report rebuilt if the run had one (``report``: True
        always, False never). An interrupted continuation goes on when called again with
        the same number. ``execution``: TuneConfig ``[execution]`` fields for this session
        (``executor``, ``n_workers``, ...). Returns the TuneResult (None when only the
        closing of an already complete continuation was left)."""
        import dataclasses

        from mcatune.runs.continuation import begin, finish

        setup, space, _ = self.check(self.config)
        entry, done = begin(self, evaluations, setup)
        fresh = Run.open(self.directory)
        self.config = dataclasses.replace(fresh.config, **{k: v for k, v in execution.items()
                                                           if v is not None})
        self._prepared = (setup, space)
        result = None
        if not done:
            result = self.execute(progress)
        finish(self.directory, self.summary)
        if report or (report is None and entry.get("report")):
            self.report()
        return result

    def refresh_verdict(self, data: Any = None) -> dict[str, Any]:
        """Compute the verdict of this finished run (from ``data``, an already collected
        :class:`~mcatune.runs.results.ReportData`, else collected now) and store it in
        ``summary.json`` as ``verdict`` (rewritten atomically); the verdict's dict."""
        from mcatune.tuning.store import write_json

        if not self.finished:
            raise RunError(f"run {self.name} is not finished ({self.directory}, no "
                           f"{SUMMARY_FILE}): it has no verdict yet")
        from mcatune.runs.results import collect
        from mcatune.runs.verdict import verdict as verdict_of

        if data is None:
            from mcatune.signals.start import MidManoeuvreWarning

            with warnings.catch_warnings():  # the run warned once already; notes keep it
                warnings.simplefilter("ignore", MidManoeuvreWarning)
                data = collect(self.directory)
        result = verdict_of(data).to_dict()
        summary = self.summary
        summary["verdict"] = result
        baseline = getattr(data, "baseline", None)
        summary["baseline"] = None if baseline is None else baseline.to_dict()
        write_json(self.directory / SUMMARY_FILE, summary)
        self._collected = data
        return result

    def verdict(self) -> dict[str, Any]:
        """The run's verdict, ``{"level": "green"|"amber"|"red", "lines": [...]}``: the one
        in ``summary.json``, computed and stored there first if the run has none yet
        (a run finished before the verdict was recorded). RunError when not finished."""
        if not self.finished:
            raise RunError(f"run {self.name} is not finished ({self.directory}, no "
                           f"{SUMMARY_FILE}): it has no verdict yet")
        stored = self.summary.get("verdict")
        return dict(stored) if stored else self.refresh_verdict()

    def report(self, out: str | Path | None = None) -> tuple[Path, Path]:
        """Write the run's report (default ``<run>/report/``); (html, pdf). The data the
        verdict was just computed from is reused (not collected twice); a finished run's
        verdict in ``summary.json`` is refreshed from the data the report shows."""
        from mcatune.runs.results import collect

        data, fresh = self._collected, False
        if data is None:
            data, fresh = collect(self.directory), True
        paths = _write_report(data, self.report_dir if out is None else Path(out))
        if fresh and data.finished and self.finished:
            self.refresh_verdict(data)
        return paths

    @property
    def report_dir(self) -> Path:
        """Where the report goes by default: inside the run folder."""
        return self.directory / REPORT_DIR


def check_run_name_of(config: Any) -> None:
    """ConfigError when the config's run name is not a plain name."""
    try:
        check_run_name(config.name)
    except ValueError as exc:
        raise ConfigError(f"run name {config.name!r}: expected {exc}") from None


_FOLDER_FILES = (CONFIG_FILE, TRACES_FILE, WARM_START_FILE)
"""What :func:`_make_folder` writes (a folder holding only these never started)."""


def _started(directory: Path) -> bool:
    """Whether ``directory`` holds a run that started: anything besides the config,
    traces and warm-start files (a folder made by a run that failed before its first
    record, e.g. its executor did not start, is made anew)."""
    if not directory.is_dir():
        return False
    return any(p.name not in _FOLDER_FILES for p in directory.iterdir())


def _warm_start_record(source: str | Path | None, space: Any, config: Any
                       ) -> dict[str, Any] | None:
    """``warm_start.json`` of a new run warm-started from ``source`` (None: no warm
    start); one-line errors before anything is written."""
    if source is None:
        return None
    from mcatune.runs.continuation import warm_start_record

    return warm_start_record(source, space, config.optimizers, config.optimizer_options,
                             config.seed)


def _write_report(data: Any, out: Path) -> tuple[Path, Path]:
    """``report.html`` and ``report.pdf`` of collected report data in ``out``."""
    from mcatune.report.build import write_report

    return write_report(data, out)


def _exists_error(directory: Path, config: Any) -> RunError:
    if (directory / SUMMARY_FILE).exists():
        return RunError(f"run {config.name} finished ({directory / SUMMARY_FILE}); choose "
                        "another name (a finished run is never overwritten)")
    if (directory / CONFIG_FILE).exists():
        return RunError(f"run {config.name} exists and did not finish ({directory}); resume "
                        "it (mcatune tune with its config) or choose another name")
    return RunError(f"{directory} exists and is not an empty directory; choose another name")


def _make_folder(directory: Path, config: Any, warm_start: Mapping[str, Any] | None = None
                 ) -> None:
    """The run folder with ``config.toml`` and ``traces.json`` (and ``warm_start.json``),
    written under a temporary name in the output folder and renamed into place (all or
    nothing)."""
    from mcatune.runs.tune import traces_record
    from mcatune.tuning.store import write_json

    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = directory.parent / f".{directory.name}.creating-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        (tmp / CONFIG_FILE).write_text(resolved_toml(config), encoding="utf-8")
        write_json(tmp / TRACES_FILE, traces_record(config))
        if warm_start is not None:
            write_json(tmp / WARM_START_FILE, warm_start)
        if directory.is_dir():  # empty, or only the files of a run that never started
            for name in _FOLDER_FILES:
                (directory / name).unlink(missing_ok=True)
            directory.rmdir()
        os.rename(tmp, directory)
    except OSError as exc:
        raise RunError(f"cannot create run folder {directory}: {exc}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise RunError(f"cannot read {path}: {exc}") from exc


def _read_config(directory: Path) -> Any:
    """The config of the run in ``directory``, named and placed as the folder is."""
    from mcatune.runs.tune_config import TuneConfig

    path = directory / CONFIG_FILE
    text = path.read_text(encoding="utf-8")
    place = {"name": directory.name, "output_dir": directory.parent}
    if text.startswith(RESOLVED_HEADER):
        return TuneConfig.from_toml(path, **place)
    return _legacy_config(directory, text, place)


def _legacy_config(directory: Path, text: str, place: dict[str, Any]) -> Any:
    """The config of a run folder from before the resolved ``config.toml``: the config as
    given, its relative paths resolved from the directory recorded in ``summary.json``
    (``config_dir``), else the first candidate under which the trace path leads to the
    recorded trace; the traces and FMUs as the run recorded them."""
    from mcatune.runs.tune_config import TuneConfig

    path = directory / CONFIG_FILE
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML ({exc})") from exc
    summary = _read_json(directory / SUMMARY_FILE) if (directory / SUMMARY_FILE).exists() \
        else {}
    base = _guess_base_dir(data, summary, directory)
    overrides: dict[str, Any] = dict(place)
    if summary.get("trace"):
        overrides["trace_path"] = Path(summary["trace"])
    recorded = summary if summary.get("traces") else (
        _read_json(directory / TRACES_FILE) if (directory / TRACES_FILE).exists() else {})
    if recorded.get("traces"):
        overrides["traces"] = list(recorded["traces"])
        overrides["trace_path"] = Path(recorded["traces"][0]["path"])
        overrides["validation"] = list(recorded.get("validation") or ()) or None
    for key in ("washout_fmu", "platform_fmu"):
        if summary.get(key):
            overrides[key] = str(summary[key])
    return TuneConfig.from_dict(data, base_dir=base, config_text=text, where=str(path),
                                **overrides)


def _guess_base_dir(data: Mapping[str, Any], summary: Mapping[str, Any], run_dir: Path
                    ) -> Path:
    """The directory an old run's config was read from (its relative paths start there)."""
    from mcatune.runs.tune_config import PROJECT_ROOT

    for key in ("config_dir", "base_dir"):
        if summary.get(key):
            return Path(summary[key])
    rel = str(data.get("trace", {}).get("path", ""))
    recorded = summary.get("trace")
    candidates = [PROJECT_ROOT / "configs", PROJECT_ROOT, run_dir, run_dir.parent, Path.cwd()]
    if recorded and rel:
        target = Path(recorded).resolve()
        for cand in candidates:
            if (cand / rel).resolve() == target:
                return cand
    for cand in candidates:
        if rel and (cand / rel).exists():
            return cand
    return PROJECT_ROOT / "configs"


def open_run(path: str | Path) -> Run:
    """The run in folder ``path`` (:meth:`Run.open`)."""
    return Run.open(path)


__all__ = ["Best", "Run", "open_run", "resolved_toml", "to_toml"]
