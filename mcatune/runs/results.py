"""Everything a tuning report shows, collected from a run directory.

Reads a run (a :class:`mcatune.runs.run.Run`: its resolved config, summary and each
optimizer's record), then re-evaluates the washout defaults and the best parameters once
each (in one isolated worker process with a time limit: a crashing or hanging FMU is a
one-line RunError, not the end of ``mcatune report``) to get the signals, indicators
(with the run's perception thresholds), ED's delays and workspace use before and after
tuning, with the platform's limits; computes the OMCT-style tests of both from the linear
model (or says why not); and reads the Pareto front of a multi-objective run.

The run folder is read only through the ``Run`` (:meth:`mcatune.runs.run.Run.collect` calls
:func:`collect`). An unfinished run (no summary yet) is reported from each optimizer's best
set so far. Damaged record rows (a torn last line) are
left out and listed in ``warnings``, which the verdict shows.

A run over several traces (``docs/multitrace.md``) is re-evaluated on every tuning trace
and every validation trace, with one evaluator per set of traces: ``before``/``after`` are
the first tuning trace's (the detailed figures), ``per_trace`` holds each trace's pair and
``aggregates`` the run's combination per role (what the headline and the verdict use).
"""

from __future__ import annotations

import math
import platform
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mcatune.conventions import MOTION
from mcatune.errors import McatuneError, RunError
from mcatune.evaluation.baseline import HandBaseline
from mcatune.evaluation.evaluate import EvaluationSetup
from mcatune.evaluation.indicators import METRICS, delay_table, indicator_table
from mcatune.evaluation.isolated import default_timeout_s
from mcatune.evaluation.results import EvaluationResult
from mcatune.evaluation.trace_specs import aggregate_values
from mcatune.evaluation.workspace import WorkspaceLimits
from mcatune.runs.layout import FRONT_FILE
from mcatune.runs.re_evaluation import ReEvaluated, re_evaluate
from mcatune.runs.summary import RunSummary
from mcatune.runs.tune import prepare, start_set, validation_setup
from mcatune.runs.tune_config import TuneConfig
from mcatune.signals.traces import Trace
from mcatune.tuning import pareto
from mcatune.tuning.durable import sha256_of
from mcatune.tuning.executors import SerialExecutor
from mcatune.tuning.optimizers import MULTI_OBJECTIVE_OPTIMIZERS
from mcatune.tuning.record_file import read_records
from mcatune.tuning.space import SearchSpace
from mcatune.version import __version__

__all__ = ["ReportData", "collect"]

@dataclass
class FmuInfo:
    """Provenance of one FMU file."""

    role: str
    path: Path
    sha256: str
    model_name: str = ""
    guid: str = ""
    generation_tool: str = ""
    generated: str = ""
    recorded_sha256: str | None = None  # as recorded by the run, when it recorded one

    @property
    def changed_since_run(self) -> bool:
        return self.recorded_sha256 is not None and self.recorded_sha256 != self.sha256


@dataclass
class OptimizerRun:
    """One optimizer's record: its evaluations and state."""

    name: str
    evaluations: pd.DataFrame
    state: dict[str, Any]
    best: dict[str, Any]

    @property
    def best_fitness(self) -> float:
        return float(self.best.get("fitness", math.inf))

    @property
    def n_recorded(self) -> int:
        return len(self.evaluations)

    @property
    def elapsed_s(self) -> float:
        return float(self.state.get("elapsed_s", math.nan))

    @property
    def n_failed(self) -> int:
        if "error" not in self.evaluations:
            return 0
        errors = self.evaluations["error"].astype("string").fillna("")
        return int(errors.str.len().gt(0).sum())


@dataclass
class OmctPair:
    """OMCT-style tests of the defaults and of the tuned set (model, ideal platform)."""

    defaults: Any  # OmctResult
    tuned: Any  # OmctResult
    criteria: Any  # Criteria


@dataclass
class ParetoFront:
    """A multi-objective run's front: its objectives, the non-dominated rows
    (``front.csv``), every evaluation of that optimizer and the row chosen as the run's set."""

    optimizer: str
    objectives: tuple[str, ...]
    select: str
    violation: str | None
    front: pd.DataFrame
    evaluations: pd.DataFrame
    chosen: int | None  # the chosen row's ``eval``
    note: str = ""  # why the rule chose that row (mcatune.tuning.pareto.Selection.note)
    feasible: bool | None = None  # whether the chosen row is feasible
    provisional: bool = False  # an unfinished run: the front of the records so far


@dataclass
class TraceResult:
    """One trace of the run re-evaluated with the defaults and with the tuned set."""

    label: str
    role: str  # "tuning" or "validation"
    trace: Trace
    weight: float
    before: EvaluationResult
    after: EvaluationResult


@dataclass
class ReportData:
    """The run, re-evaluated before (defaults) and after (best parameters) tuning."""

    run_dir: Path
    name: str
    finished: bool
    config: TuneConfig
    config_text: str
    summary: RunSummary | None  # None: the run is not finished
    space: SearchSpace
    trace: Trace
    trace_sha256: str
    fmus: list[FmuInfo]
    optimizers: list[OptimizerRun]
    best_optimizer: str
    recorded_best_fitness: float
    default_params: dict[str, float]
    tuned_params: dict[str, float]
    before: EvaluationResult
    after: EvaluationResult
    indicators_before: pd.DataFrame  # all DoFs x all metrics
    indicators_after: pd.DataFrame
    omct: OmctPair | None
    omct_error: str = ""
    limits: WorkspaceLimits = field(default_factory=WorkspaceLimits)
    pareto: ParetoFront | None = None
    delays_before: pd.Series | None = None  # ED's delay (s) per DoF; NaN: no clear delay
    delays_after: pd.Series | None = None
    notes: list[str] = field(default_factory=list)
    created: str = ""
    environment: dict[str, str] = field(default_factory=dict)
    per_trace: list[TraceResult] = field(default_factory=list)
    """Every tuning trace, then every validation trace (one entry for a one-trace run)."""
    warnings: list[str] = field(default_factory=list)
    """What is wrong with the run's records (damaged rows left out, empty records); the
    verdict's "records" line."""
    aggregates: dict[str, tuple[Any, Any]] = field(default_factory=dict)
    """Per role, (defaults, tuned) as the run combines its traces: a MultiTraceResult, or the
    EvaluationResult of a role's only trace (``fitness``, ``fidelity``, ``workspace_use``)."""
    baseline: HandBaseline | None = None
    """The hand-scaled baseline on the tuning traces (None: the washout has no scale
    factor, or no scaled set meets the workspace rule); the verdict's gain reference."""
    envelope_confirmed: Any = None
    """The tuned set's envelope certificate with its worst-case input simulated
    (:meth:`mcatune.evaluation.evaluate.Evaluator.confirm_certificate`; None without
    ``[envelope]``)."""
    from_run: bool = False
    """Whether the defaults and the tuned set are the run's own final re-runs (a verdict
    right after its tuning), not re-evaluated for this report."""

    @property
    def multi(self) -> bool:
        """Whether the report has more than one trace (tuning or validation)."""
        return len(self.per_trace) > 1

    def role(self, role: str) -> list[TraceResult]:
        return [t for t in self.per_trace if t.role == role]


def _fmu_info(role: str, path: Path, recorded: str | None) -> FmuInfo:
    from fmpy import read_model_description

    info = FmuInfo(role, path, sha256_of(path), recorded_sha256=recorded)
    try:
        md = read_model_description(str(path))
        info.model_name = md.modelName or ""
        info.guid = md.guid or ""
        info.generation_tool = md.generationTool or ""
        info.generated = md.generationDateAndTime or ""
    except Exception:  # fmpy raises bare Exceptions; provenance stays partial
        pass
    return info


def _optimizer_runs(run: Any, warnings: list[str] | None = None) -> list[OptimizerRun]:
    """Each optimizer's record of the run (its sound rows:
    :func:`~mcatune.tuning.record_file.read_records`); what is wrong with the records is
    added to ``warnings``."""
    runs = []
    for name in run.optimizers:
        best = run.best_record(name) or {}
        try:
            evals, problems = read_records(run.record_dir(name))
        except RunError as exc:
            evals, problems = pd.DataFrame(), [str(exc)]
        if warnings is not None:
            warnings.extend(problems)
        runs.append(OptimizerRun(name, evals, run.state(name), best))
    return runs


def _omct(params_before: dict[str, float], params_after: dict[str, float],
          washout: Path, head_offset_m: tuple[float, float, float],
          criteria_path: Path | None) -> OmctPair:
    # lazy: +0.17 s cold (casadi, the OMCT criteria's models): only for the OMCT tests
    from mcatune.frequency import (
        load_criteria,
        omct_model,
    )

    criteria = load_criteria(criteria_path)
    kw = dict(fmu_path=washout, head_offset_m=head_offset_m)
    return OmctPair(omct_model(params_before, **kw), omct_model(params_after, **kw), criteria)


def collect(run: Any, re_runs: Mapping[str, ReEvaluated] | None = None) -> ReportData:
    """Read a run (a :class:`~mcatune.runs.run.Run`) and re-evaluate its defaults and best
    parameters (``re_runs``: the run's own final re-runs by role, with their signals, used
    where they are of the same setup and sets: :func:`_re_evaluate`)."""
    re_runs = re_runs or {}
    run_dir = run.directory
    cfg, text, summary = run.config, run.config_text, run.summary
    setup, space = prepare(cfg)
    warnings: list[str] = []
    optimizers = _optimizer_runs(run, warnings)
    with_best = [o for o in optimizers if o.best.get("params")]
    if not with_best:
        raise RunError(f"run {run_dir.name} has no recorded evaluation yet")
    notes: list[str] = []
    finished = summary is not None
    if finished:
        best_name = summary.best_optimizer
        tuned = dict(summary.best_parameters)
        recorded = float(summary.best_fitness)
    else:
        best_run = min(with_best, key=lambda o: o.best_fitness)
        best_name, recorded = best_run.name, best_run.best_fitness
        tuned = {k: float(v) for k, v in best_run.best["params"].items()}
        notes.append("the run is not finished (no summary yet): best parameters so far")
    defaults = dict(start_set(space))  # what the baseline scales, as the objective's does
    per_trace, aggregates, limits, baseline, confirmed, from_run = _re_evaluate(
        setup, defaults, tuned, "tuning", re_runs.get("tuning"))
    before, after = per_trace[0].before, per_trace[0].after
    trace = per_trace[0].trace
    vsetup = validation_setup(cfg, setup)
    if vsetup is not None:
        v_rows, v_agg, *_ = _re_evaluate(vsetup, defaults, tuned, "validation",
                                         re_runs.get("validation"))
        per_trace += v_rows
        aggregates.update(v_agg)
    re_evaluated = aggregates["tuning"][1].fitness
    if not math.isclose(re_evaluated, recorded, rel_tol=1e-6, abs_tol=1e-9):
        notes.append(f"re-evaluated best fitness {re_evaluated:.6g} differs from the recorded "
                     f"{recorded:.6g} (FMUs or trace changed since the run?)")
    spec = setup.fitness
    tuning = [t for t in per_trace if t.role == "tuning"]
    tables, delays = _indicator_tables(tuning, spec, cfg.aggregate, cfg.quantile)
    recorded_sha = summary.sha256 if summary is not None else None
    fmus = [
        _fmu_info("washout", setup.washout_fmu,
                  recorded_sha.washout_fmu if recorded_sha else None),
        _fmu_info("platform", setup.platform_fmu,
                  recorded_sha.platform_fmu if recorded_sha else None),
    ]
    for f in fmus:
        if f.changed_since_run:
            notes.append(f"the {f.role} FMU changed since the run (sha256 differs)")
    omct, omct_error = None, ""
    try:
        omct = _omct(defaults, tuned, setup.washout_fmu, cfg.head_offset_m, cfg.omct_criteria)
    except McatuneError as exc:  # e.g. a washout without a linear model, bad criteria file
        omct_error = (f"the OMCT-style tests use the washout's linear model "
                      f"and the run's criteria ({type(exc).__name__}: {exc})")
    if len(per_trace) > 1:
        for t in per_trace:
            notes.extend(f"trace {t.label} ({t.role}): {n}" for n in t.trace.notes)
    else:
        notes.extend(trace.notes)
    return ReportData(
        run_dir=run_dir, name=run_dir.name, finished=finished, config=cfg, config_text=text,
        summary=summary, space=space, trace=trace, trace_sha256=sha256_of(setup.trace_path),
        fmus=fmus, optimizers=optimizers, best_optimizer=best_name,
        recorded_best_fitness=recorded, default_params=defaults, tuned_params=tuned,
        before=before, after=after, indicators_before=tables[0], indicators_after=tables[1],
        omct=omct, omct_error=omct_error, notes=notes,
        limits=limits, pareto=_pareto(run, optimizers),
        delays_before=delays[0], delays_after=delays[1],
        created=datetime.now(UTC).isoformat(timespec="seconds"),
        environment=_environment(), per_trace=per_trace, aggregates=aggregates,
        warnings=warnings, baseline=baseline, envelope_confirmed=confirmed,
        from_run=from_run,
    )


def _indicator_tables(rows: list[TraceResult], spec: Any, aggregate: str, quantile: float
                      ) -> tuple[list[pd.DataFrame], list[pd.Series]]:
    """All DoFs x all metrics of the defaults and of the tuned set, and ED's delays: of the
    one tuning trace, or combined over the tuning traces like the run's fidelity (the
    aggregate cell by cell; a delay is NaN, "no clear delay", only where it is on every
    trace, else the traces' mean finite delay)."""
    tables, delays = [], []
    for which in ("before", "after"):
        results = [getattr(t, which) for t in rows]
        per = [indicator_table(*r.compared, t.trace.dt_s, MOTION, METRICS,
                               spec.ed_window_s, spec.thresholds)
               for r, t in zip(results, rows, strict=True)]
        lags = [delay_table(*r.compared, t.trace.dt_s, MOTION, spec.ed_window_s)
                for r, t in zip(results, rows, strict=True)]
        if len(rows) == 1:
            tables.append(per[0])
            delays.append(lags[0])
            continue
        weights = [t.weight for t in rows]
        cells = aggregate_values(np.stack([p.to_numpy(dtype=float) for p in per]), weights,
                                 aggregate, quantile)
        tables.append(pd.DataFrame(cells, index=per[0].index, columns=per[0].columns))
        stacked = pd.concat(lags, axis=1)
        delays.append(stacked.mean(axis=1, skipna=True))
    return tables, delays


REPORT_TIMEOUT_FACTOR = 4.0
"""The report's re-evaluation of one role (defaults and tuned set on its traces) may take
this many times the isolated simulation's default limit for those traces
(:func:`mcatune.evaluation.isolated.default_timeout_s`)."""


def _re_evaluate(setup: EvaluationSetup, defaults: dict[str, float], tuned: dict[str, float],
                 role: str, done: ReEvaluated | None = None
                 ) -> tuple[list[TraceResult], dict[str, tuple[Any, Any]], Any,
                            HandBaseline | None, Any, bool]:
    """Defaults and tuned set on every trace of ``setup``: the run's own final re-runs
    when ``done`` is those of this setup and these two sets
    (:meth:`~mcatune.runs.re_evaluation.ReEvaluated.matches`: a verdict right after its
    tuning); else (one evaluator, the FMUs loaded once) in an isolated worker with a time
    limit: a vendor FMU that crashes or hangs ends the report with one line (RunError)
    instead of taking the process down. Returns the per-trace pairs, ``{role: (defaults,
    tuned)}`` as the run combines them, the platform's limits and, on the tuning traces,
    the hand-scaled baseline and the tuned set's envelope certificate confirmed by
    simulation (None without ``[envelope]``), and whether they were the run's own."""
    reused = done is not None and done.matches(setup, defaults, tuned, role == "tuning")
    if done is None or not reused:
        duration_s = sum(t.load(quiet=True).duration_s for t in setup.traces)
        limit_s = REPORT_TIMEOUT_FACTOR * default_timeout_s(duration_s)
        with SerialExecutor(timeout_s=limit_s, first_timeout_s=limit_s) as executor:
            done = re_evaluate(executor, setup, defaults, tuned, role == "tuning")
    for result in done.results:
        if result.error is not None:
            raise RunError(f"the report's re-evaluation of the defaults and the tuned set on "
                           f"the {role} traces failed ({result.failure}): {result.error} "
                           f"(washout {Path(setup.washout_fmu).name}, platform "
                           f"{Path(setup.platform_fmu).name})")
    first, second = done.defaults.value, done.tuned.value
    before, after = first["result"], second["result"]
    weights = {t.label: t.weight for t in setup.traces}
    traces = first["traces"]
    if len(setup.traces) == 1:
        label = setup.traces[0].label
        rows = [TraceResult(label, role, traces[label], weights[label], before, after)]
    else:
        rows = [TraceResult(t.label, role, traces[t.label], weights[t.label],
                            before.results[t.label], after.results[t.label])
                for t in setup.traces]
    baseline = done.baseline.value["baseline"] if done.baseline is not None else None
    return (rows, {role: (before, after)}, first["limits"], baseline, second["confirmed"],
            reused)


def _pareto(run: Any, optimizers: list[OptimizerRun]) -> ParetoFront | None:
    """The front of the multi-objective optimizer that gave the run's set (None if none).

    A finished run's comes from its summary and the optimizer's front file; an unfinished
    run's is worked out from the records so far with the config's objectives and rule, as
    the run will at its end, and marked provisional."""
    summary = run.summary
    if summary is None:
        return _provisional_pareto(optimizers, run.config)
    info = summary.pareto
    if not info or not info.get("optimizer"):
        return None
    name = str(info["optimizer"])
    path = run.record_dir(name) / FRONT_FILE
    if not path.exists():
        raise RunError(f"{run.name}: the summary names a Pareto front but {path} is missing")
    evaluations = next((o.evaluations for o in optimizers if o.name == name), pd.DataFrame())
    chosen = info.get("chosen")
    selection = summary.optimizers.get(name, {}).get("selection") or {}
    return ParetoFront(name, tuple(info.get("objectives", ())), str(info.get("select", "")),
                       info.get("violation"), pd.read_csv(path), evaluations,
                       None if chosen is None else int(chosen),
                       note=str(selection.get("note") or ""),
                       feasible=selection.get("feasible"))


def _provisional_pareto(optimizers: list[OptimizerRun], cfg: TuneConfig
                        ) -> ParetoFront | None:
    """The front and the rule's choice among the records of an unfinished run."""
    run = next((o for o in optimizers if o.name in MULTI_OBJECTIVE_OPTIMIZERS
                and not o.evaluations.empty), None)
    wanted = [*cfg.objectives, *([cfg.violation_column] if cfg.violation_column else [])]
    if run is None or not set(wanted) <= set(run.evaluations.columns):
        return None
    ev = run.evaluations
    failed = ev["error"].notna().to_numpy() if "error" in ev else np.zeros(len(ev), bool)
    F = ev[list(cfg.objectives)].to_numpy(dtype=float, copy=True)
    F[failed] = np.nan
    v = None if cfg.violation_column is None else ev[cfg.violation_column].to_numpy(float)
    rows = pareto.non_dominated(F, v)
    if not rows.size:
        return None
    sel = pareto.select(cfg.select, F, v, names=list(cfg.objectives))
    cols = ["eval", *cfg.objectives, *([cfg.violation_column] if cfg.violation_column else []),
            "fitness", *(c for c in ev.columns if c.startswith("param:"))]
    front = ev.iloc[rows][cols].copy()
    front.insert(1, "chosen", (front["eval"] == int(ev["eval"].iloc[sel.index])).astype(int))
    front = front.sort_values([*cfg.objectives, "eval"], kind="stable").reset_index(drop=True)
    return ParetoFront(run.name, tuple(cfg.objectives), cfg.select, cfg.violation_column,
                       front, ev, int(ev["eval"].iloc[sel.index]), note=sel.note,
                       feasible=sel.feasible, provisional=True)


def _environment() -> dict[str, str]:
    import fmpy

    return {
        "mcatune": __version__,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "fmpy": getattr(fmpy, "__version__", "?"),
        "machine": f"{platform.system()} {platform.machine()}",
    }

