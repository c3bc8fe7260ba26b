"""The tuning loop of a run: check the config (build the FMUs if needed), search the
washout's parameters with one or more optimizers, record every evaluation, resume when
interrupted, re-run the defaults and the tuned set at the end, and build the run's summary
(:class:`~mcatune.runs.summary.RunSummary`).

:class:`mcatune.runs.run.Run` drives it and owns the folder (:mod:`mcatune.runs.layout`):
one record per optimizer (a :class:`~mcatune.tuning.records.SearchRecord`) in
``<run>/<optimizer>/``; the summary is returned to the run, which writes it.

Traces (``docs/multitrace.md``): ``[trace] path = "..."``, or ``paths = [...]`` (with
``weights``), or ``[[trace.files]]`` tables (``label``, ``weight``, ``mapping``,
``start_s``, ``end_s``, ``fade_in_s``, ``prepend``); ``aggregate`` (``mean``, ``max``,
``quantile`` with ``quantile``) says how the tuning traces combine into one fitness
(:meth:`mcatune.evaluation.evaluate.Evaluator.evaluate_traces`). ``[validation]`` lists traces not
tuned on, on which the defaults and the tuned set are re-run at the end.

``[execution]``: ``kind`` (serial, process, dask), ``n_workers``, ``scheduler``,
``max_tasks_per_child`` (default none: workers are replaced on memory growth), and the
isolation settings of :func:`~mcatune.tuning.executor_config.executor_from_config`:
``timeout_s`` (per evaluation; default derived from the first evaluations),
``first_timeout_s``, ``in_process`` (serial only, for debugging) and
``max_memory_growth_mib``. A run in which no evaluation succeeded (or a budget of 0) ends
with a one-line RunError, the failures counted by kind in each optimizer's ``state.json``,
and no ``best.json``.

``[platform] parameters`` sets platform FMU parameters (e.g. its stroke; the workspace
figures use the limits they give); ``[search] outside_range`` lets the listed
``[search] values`` lie outside the washout FMU's declared range (an explicit opt-in,
listed in the summary). Both: ``docs/runs.md``.

The ``[workspace]`` table (:class:`~mcatune.evaluation.workspace.WorkspaceSpec`,
``docs/workspace.md``) says how the platform's workspace use enters the fitness; by
default a candidate that reaches a stroke end or uses more than 90 % of the stroke ranks
behind every one that does not (``mode = "constraint"``).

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
import os
import socket
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from mcatune.errors import ConfigError, FmuError, McatuneError, RunError
from mcatune.evaluation.evaluate import EvaluationSetup, envelope_certifier
from mcatune.evaluation.parameters import check_platform_parameters
from mcatune.evaluation.trace_specs import (
    DEFAULT_PLATFORM_SOLVER_STEP_S,
    DEFAULT_WASHOUT_SOLVER_STEP_S,
    TraceSpec,
)
from mcatune.evaluation.workspace import RECORD_KEYS as WORKSPACE_RECORD_KEYS
from mcatune.fmu.checks import require_platform_fmu
from mcatune.fmu.instance import FmuInstance, load_model_description
from mcatune.fmu.mapping import load_mapping
from mcatune.fmu.parameters import tunable_parameters
from mcatune.fmu.processes import run_isolated
from mcatune.fmu.spares import Preloading, preload, prestart_workers, spare_workers
from mcatune.runs.layout import (
    BEST_FILE,
    CONFIG_FILE,
    EVALUATIONS_FILE,
    HISTORY_FILE,
    STATE_FILE,
)
from mcatune.runs.re_evaluation import ReEvaluated, re_evaluate
from mcatune.runs.summary import RunSummary
from mcatune.runs.tune_config import TuneConfig, resolve_fmu
from mcatune.signals.traces import Trace
from mcatune.tuning.durable import sha256_of, write_json
from mcatune.tuning.executor_config import executor_from_config
from mcatune.tuning.executors import VectorSpec, kept
from mcatune.tuning.fidelity import screening_objective
from mcatune.tuning.objective import batch_objective, columns_of
from mcatune.tuning.optimizers import (
    MULTI_OBJECTIVE_OPTIMIZERS,
    Budget,
    make_optimizer,
    minimize,
)
from mcatune.tuning.optimizers.progress import ProgressBar
from mcatune.tuning.records import SearchRecord
from mcatune.tuning.space import SearchSpace, search_space_from_fmu


def _resolved(spec: TraceSpec) -> TraceSpec:
    """The spec with absolute paths (workers may run elsewhere)."""
    return dataclasses.replace(spec, path=spec.path.resolve(),
                               mapping=None if spec.mapping is None else spec.mapping.resolve())


def start_set(space: SearchSpace) -> tuple[tuple[str, float], ...]:
    """The set a run starts from, as its hand-scaled baseline scales it: the free
    parameters' defaults and the fixed values (``EvaluationSetup.reference_defaults``)."""
    return tuple(sorted({**{p.name: p.default for p in space.parameters},
                         **space.fixed}.items()))


def prepare(config: TuneConfig) -> tuple[EvaluationSetup, SearchSpace]:
    """Build or locate the FMUs, check every trace (tuning and validation: a bad file is a
    TraceError naming file, column and row; a trace that starts mid-manoeuvre without a
    fade-in warns here, once) and the search space."""
    traces = tuple(_resolved(t) for t in config.traces)
    for spec in (*traces, *config.validation):
        check_solver_steps(config, spec.load())  # fail early, with the trace's own message
    washout = resolve_fmu(config.washout_fmu, config.base_dir)
    platform = resolve_fmu(config.platform_fmu, config.base_dir)
    _check_platform(platform, config.platform_mapping)
    platform_parameters = _checked_platform_parameters(config, platform)
    space = search_space(config, washout)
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
        missing_cues=config.missing_cues,
        envelope=config.envelope,
        traces=traces,
        aggregate=config.aggregate,
        quantile=config.quantile,
        platform_parameters=tuple(sorted(platform_parameters.items())),
        reference_defaults=start_set(space),
    )
    if config.envelope is not None:
        _check_envelope(setup)
    return setup, space


FMU_LOAD_TIMEOUT_S = 60.0
"""Limit of the load check before a run (:func:`check_fmus_load`): a fresh worker process
started, both FMUs extracted, loaded and instantiated (ours: ~1.5 s on 2 cores)."""
SCHEDULER_TIMEOUT_S = 5.0
"""Limit of reaching a dask scheduler's port before a run (:func:`check_scheduler`)."""
_LOADED_FMUS: set[tuple[str, int, int]] = set()
"""(path, size, mtime) of the FMUs this process has seen load (checked once per file)."""


@dataclasses.dataclass(frozen=True)
class FmuLoadSpec:
    """A worker task that extracts, loads and instantiates each FMU of ``paths`` and closes
    it again: the binary checks of ``mcatune inspect`` (a corrupt zip, a truncated or
    foreign binary, a missing FMI function, a crash in fmi2Instantiate) in a process that
    may die."""

    paths: tuple[str, ...]

    def load(self) -> Any:
        for path in self.paths:
            FmuInstance(path).close()
        return _nothing


def _nothing(x: Any) -> None:
    """The loaded object of :class:`FmuLoadSpec`: the check is the load itself."""
    return None


def _file_key(path: Path) -> tuple[str, int, int]:
    stat = Path(path).stat()
    return (str(Path(path).resolve()), stat.st_size, stat.st_mtime_ns)


def check_fmus_load(paths: Sequence[Path], timeout_s: float = FMU_LOAD_TIMEOUT_S) -> None:
    """Load and instantiate each FMU of ``paths`` in an isolated worker, killed at
    ``timeout_s``: an FmuError naming the FMU when one does not load, crashes or hangs
    while loading, before anything of a run is written. A file seen loading before (same
    path, size and mtime) is not loaded again by this process."""
    keys = [_file_key(p) for p in paths]
    if all(k in _LOADED_FMUS for k in keys):
        return
    try:
        _load_isolated(paths, timeout_s)
    except FmuError:
        if len(paths) == 1:
            raise
        for path in paths:  # which one: a crash names none
            _load_isolated([path], timeout_s)
        raise
    _LOADED_FMUS.update(keys)


def pool_size(config: TuneConfig) -> int:
    """How many local workers the run's executor has: 1 serial, ``n_workers`` (default one
    per CPU) for the process pool; 0 for dask and for serial in this process."""
    if config.executor == "dask" or config.scheduler:
        return 0
    if config.executor == "serial":
        return 0 if config.in_process else 1
    return int(config.n_workers or os.cpu_count() or 1)


def prestart_run_workers(config: TuneConfig) -> None:
    """Start the run's local workers now (:func:`~mcatune.fmu.spares.prestart_workers`),
    so that they import the evaluation's modules while the traces are read and checked;
    the run's pool takes them."""
    prestart_workers(pool_size(config))


class LoadCheck:
    """The FMUs' load check of a run under way (:func:`start_load_check`)."""

    def __init__(self, paths: Sequence[Path], preloading: Preloading | None,
                 timeout_s: float) -> None:
        self.paths, self.preloading, self.timeout_s = list(paths), preloading, timeout_s

    def wait(self) -> None:
        """Until the FMUs have loaded: an FmuError naming the FMU that does not."""
        if self.preloading is None:
            return
        preloading, self.preloading = self.preloading, None
        try:
            preloading.wait()
        except FmuError:
            raise
        except McatuneError as exc:  # a crash or a hang while loading: which FMU?
            check_fmus_load(self.paths, self.timeout_s)  # each alone names it
            reason = " ".join(str(exc).split())
            raise FmuError(f"{', '.join(str(p) for p in self.paths)}: the FMU does not load "
                           f"({reason})") from None
        _LOADED_FMUS.update(_file_key(p) for p in self.paths)

    def abandon(self) -> None:
        """Stop the loads (another check failed first)."""
        if self.preloading is not None:
            self.preloading.abandon()
            self.preloading = None


def start_load_check(config: TuneConfig, setup: EvaluationSetup, space: SearchSpace,
                     timeout_s: float = FMU_LOAD_TIMEOUT_S) -> LoadCheck:
    """Begin the check that the FMUs load (:meth:`LoadCheck.wait` ends it). With a local
    pool, the run's own evaluation object is loaded in each of its workers (started now if
    :func:`prestart_run_workers` did not): the check is the load the first batch needs
    anyway, and those workers go on to evaluate with it. Other executors (dask, serial in
    this process) load the FMUs in an isolated worker of their own
    (:func:`check_fmus_load`), now."""
    paths = [setup.washout_fmu, setup.platform_fmu]
    n = pool_size(config)
    checked = all(_file_key(p) in _LOADED_FMUS for p in paths)
    if n == 0:
        check_fmus_load(paths, timeout_s)
        return LoadCheck(paths, None, timeout_s)
    if checked and not spare_workers():
        return LoadCheck(paths, None, timeout_s)  # the pool loads it at its first batch
    spec = VectorSpec(setup, space, KEEP)
    stamp = tuple(_file_key(p) for p in paths)  # a changed FMU file is loaded anew
    return LoadCheck(paths, preload(spec, n, timeout_s, stamp), timeout_s)


def _load_isolated(paths: Sequence[Path], timeout_s: float) -> None:
    spec = FmuLoadSpec(tuple(str(Path(p).resolve()) for p in paths))
    try:
        result = run_isolated(spec, timeout_s=timeout_s, load_timeout_s=timeout_s)
    except FmuError:
        raise
    except McatuneError as exc:  # a crash or a hang while loading
        reason = " ".join(str(exc).split()).removesuffix(" while loading FmuLoadSpec")
        names = ", ".join(str(p) for p in paths)
        raise FmuError(f"{names}: the FMU does not load ({reason})") from None
    if result.error is not None:
        raise FmuError(" ".join(result.error.removeprefix("FmuError: ").split()))


def check_scheduler(config: TuneConfig, timeout_s: float = SCHEDULER_TIMEOUT_S) -> None:
    """A ConfigError naming ``[execution] scheduler`` when the dask scheduler of the config
    does not accept a connection within ``timeout_s`` (nothing to check without one, or
    for a protocol other than tcp and tls)."""
    address = config.scheduler
    if config.executor != "dask" or not address:
        return
    protocol, _, rest = address.rpartition("://")
    if protocol not in ("", "tcp", "tls"):
        return
    host, _, port = rest.rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except (OSError, ValueError) as exc:
        reason = "no answer" if isinstance(exc, TimeoutError) else (
            getattr(exc, "strerror", None) or str(exc))
        raise ConfigError(f"[execution] scheduler: cannot reach the dask scheduler at "
                          f"{address} within {timeout_s:g} s ({reason})") from None


def check_solver_steps(config: TuneConfig, trace: Trace) -> None:
    """A solver step longer than the trace's sample step does nothing the sample step does
    not (the FMU takes ``ceil(sample step / solver step)`` sub-steps: one): a ConfigError
    naming the key and the trace. The default (10 ms, one sub-step per 100 Hz sample) is
    kept for finer traces too."""
    defaults = {"washout": DEFAULT_WASHOUT_SOLVER_STEP_S,
                "platform": DEFAULT_PLATFORM_SOLVER_STEP_S}
    for table in ("washout", "platform"):
        step = getattr(config, f"{table}_solver_step_s")
        if step is not None and step != defaults[table] and step > trace.dt_s * (1 + 1e-9):
            raise ConfigError(f"{config.source}: [{table}] solver_step_s = {step:g} s is "
                              "longer than the "
                              f"sample step of trace '{trace.name}' ({trace.dt_s:g} s); "
                              "give at most that (or \"fmu\")")


def _check_envelope(setup: EvaluationSetup) -> None:
    """Build the envelope certifier once, here, so that a washout or platform it cannot
    certify (a washout other than the classical one, a platform without actuator outputs
    or pose limits) is one line before the run starts, not a failure of every evaluation
    in the workers."""
    try:
        envelope_certifier(setup)
    except McatuneError as exc:
        raise ConfigError(f"[envelope]: {exc}".replace("[envelope]: [envelope]: ",
                                                        "[envelope]: ")) from None


def _checked_platform_parameters(config: TuneConfig, platform: Path) -> dict[str, float]:
    """``[platform] parameters`` checked against the platform FMU: each a settable Real
    parameter of it, inside its declared range (one ConfigError naming key and FMU)."""
    if not config.platform_parameters:
        return {}

    md = load_model_description(platform)
    return check_platform_parameters({v.name: v for v in md.modelVariables},
                                     config.platform_parameters, platform.name)


def search_space(config: TuneConfig, washout: Path) -> SearchSpace:
    """The search space of the config on the washout FMU; the values of
    ``[search] outside_range`` are fixed as given, whatever the declared range (each must
    be a fixed tunable parameter of the FMU)."""
    outside = {n: float(config.values[n]) for n in config.outside_range}
    inside = {k: v for k, v in config.values.items() if k not in outside}
    try:
        space = search_space_from_fmu(washout, free=config.free, bounds=config.bounds,
                                      values=inside)
    except ConfigError as exc:  # said after the config file, with the FMU it was read from
        raise ConfigError(f"{config.source}: {exc} (of {washout.name})") from None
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
    require_platform_fmu(platform,
                         load_mapping(mapping, platform) if mapping is not None else None)


def with_measured_optimizer(config: TuneConfig, space: SearchSpace) -> TuneConfig:
    """``config`` with ``[optimizer] names = "auto"`` (the default) replaced by the optimizer
    and options the time-to-quality benchmark found best for this many free parameters and
    this budget (:func:`~mcatune.tuning.optimizers.default_method`, docs/optimizers.md); the
    config's own options for that optimizer win key by key. Other configs are unchanged."""
    return config.with_optimizer_for(space.dim)


def check_optimizers(config: TuneConfig, space: SearchSpace) -> None:
    """Build each optimizer of the run once, as the run will (its options checked)."""
    for name in config.optimizers:
        options = dict(config.optimizer_options.get(name, {}))
        if name in MULTI_OBJECTIVE_OPTIMIZERS:
            options["n_objectives"] = len(config.objectives)
        try:
            make_optimizer(name, space.lower, space.upper, seed=config.seed, **options)
        except ConfigError as exc:
            raise ConfigError(f"{config.source}: [optimizer.options.{name}]: {exc}") from None


def validation_setup(config: TuneConfig, setup: EvaluationSetup) -> EvaluationSetup | None:
    """``setup`` on the config's validation traces instead of its tuning traces (None when
    the config has none)."""
    if not config.validation:
        return None
    traces = tuple(_resolved(t) for t in config.validation)
    rule = setup.missing_cues  # no baseline is found on validation traces: the defaults
    if rule.reference == "baseline":
        rule = rule.model_copy(update={"reference": "defaults"})
    return dataclasses.replace(setup, trace_path=traces[0].path, traces=traces,
                               missing_cues=rule)


KEEP = ("fitness", "fidelity", "indicators", "workspace_use", "per_trace", "false_cue_use",
        "missing_cue_use", "constraint_violation", "envelope")
"""What a worker sends back per evaluation: the figures, no time signals."""


def executor_for(config: TuneConfig) -> Any:
    """The executor of a run's ``[execution]`` table, isolation settings included."""
    options = {k: getattr(config, k) for k in ("first_timeout_s", "max_memory_growth_mib")
               if getattr(config, k) is not None}
    return executor_from_config(config.executor, config.n_workers, config.scheduler,
                                config.max_tasks_per_child, timeout_s=config.timeout_s,
                                in_process=bool(config.in_process),
                                ship_files=config.ship_files,
                                allowed_failures=config.allowed_failures,
                                allow_remote_plain=config.allow_remote_plain,
                                tls_ca_file=config.tls_ca_file,
                                tls_cert_file=config.tls_cert_file,
                                tls_key_file=config.tls_key_file, **options)


def traces_record(config: TuneConfig) -> dict[str, Any]:
    """The run's traces as plain values (its traces file; a resume must match it)."""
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


def execute(config: TuneConfig, run_dir: Path, setup: EvaluationSetup, space: SearchSpace,
            progress: bool = True, *, config_text: str,
            budgets: Mapping[str, int] | None = None, warm_start: Any = None,
            extra: Mapping[str, Any] | None = None, verdict: bool = True
            ) -> tuple[RunSummary, dict[str, ReEvaluated]]:
    """The optimizers of a checked run whose folder exists
    (:meth:`mcatune.runs.run.Run.execute`), then the defaults and the tuned set re-run on
    every tuning and validation trace (:mod:`mcatune.runs.re_evaluation`, through the
    run's executor): the run's summary (the run writes it) and, per role, those re-runs
    with their signals (the verdict's). ``config_text``: the resolved config a new record
    keeps; ``budgets``: per optimizer, an evaluation budget that replaces the config's (a
    continuation, :mod:`mcatune.runs.continuation`); ``warm_start``: a (k, dim) array of
    sets every optimizer starts from; ``extra``: more summary entries (``warm_start``,
    ``continued``); ``verdict=False``: the re-runs without the baseline and the envelope
    confirmation, which only the verdict needs (it finds them when it is computed)."""
    info = {"traces": _trace_info(config.traces), "validation": _trace_info(config.validation)}
    text = config_text
    per_optimizer: dict[str, dict[str, Any]] = {}
    with executor_for(config) as executor:
        setup, reference_note = probe_missing_reference(setup, space, executor)
        spec = VectorSpec(setup, space, KEEP)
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
        final, re_runs = _final_evaluations(config, setup, space, executor,
                                            best["parameters"], verdict)
        if hasattr(executor, "close_later"):  # they exit while the verdict is computed
            executor.close_later()  # (Run.execute waits for them: finish_stopping)
    notes = [*_final_notes(final, best["fitness"]), *([reference_note] if reference_note else [])]
    return RunSummary.model_validate({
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
    }), re_runs


def probe_missing_reference(setup: EvaluationSetup, space: SearchSpace, executor: Any
                            ) -> tuple[EvaluationSetup, str | None]:
    """Evaluate the start set once through ``executor`` before the optimizers, which makes
    its worker find the missing-cue rule's reference (the hand-scaled baseline; every
    worker finds it at its first evaluation). When that fails (a vendor FMU that crashes
    on the start set or in the baseline's bisection, which would crash every worker's first
    candidate; or errs there, when each worker judges without it), the run judges missing
    cues against every missed episode (``reference = "none"``) and says so (the returned
    note, kept in the summary's notes)."""
    rule = setup.missing_cues
    if rule.mode == "off" or rule.reference == "none":
        return setup, None
    import numpy as np

    x = np.array([[p.default for p in space.parameters]], dtype=float)
    (probe,) = executor.map(VectorSpec(setup, space, KEEP), x)
    use = probe.value.get("missing_cue_use") if probe.error is None else None
    if probe.error is None and not (use is not None and use.note):
        return setup, None
    why = use.note if use is not None and use.note else (
        f"the missing-cue rule's reference (the {rule.reference} of the start set) could "
        f"not be evaluated ({probe.failure or 'error'}: {probe.error})")
    note = f"{why}; missing cues were judged against every missed episode"
    return dataclasses.replace(setup, missing_cues=rule.model_copy(
        update={"reference": "none"})), note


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
                       executor: Any, tuned: Mapping[str, float], verdict: bool = True
                       ) -> tuple[dict[str, Any], dict[str, ReEvaluated]]:
    """The washout defaults (free parameters at their defaults, the others as the config
    fixes them) and the tuned set, re-run on the tuning traces and on the validation
    traces through the run's executor, with the hand-scaled baseline and the envelope
    confirmation the verdict needs (:func:`~mcatune.runs.re_evaluation.re_evaluate`):
    ``{"tuning"|"validation": {"defaults"|"tuned": figures}}`` and the re-runs by role."""
    import numpy as np

    defaults = space.to_params(np.array([p.default for p in space.parameters], dtype=float))
    best = space.to_params(np.array([float(tuned[n]) for n in space.names], dtype=float))
    out: dict[str, Any] = {}
    re_runs: dict[str, ReEvaluated] = {}
    for role, s in (("tuning", setup), ("validation", validation_setup(config, setup))):
        if s is None:
            continue
        done = re_runs[role] = re_evaluate(executor, s, defaults, best,
                                           verdict and role == "tuning")
        out[role] = {which: _figures(_kept(r), s.labels)
                     for which, r in (("defaults", done.defaults), ("tuned", done.tuned))}
    return out, re_runs


def _kept(result: Any) -> Any:
    """A re-run's task result with what a tuning task sends back of it (:data:`KEEP`)."""
    if result.error is not None:
        return result
    return dataclasses.replace(result, value=kept(result.value["result"], KEEP))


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
            f"{config.run_dir}/<optimizer>/{EVALUATIONS_FILE} (error, failure columns)")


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
        best_file = sub / BEST_FILE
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
    record_config = sub / CONFIG_FILE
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
    best_file = sub / BEST_FILE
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


def _read_history(sub: Path) -> dict[str, Any]:
    """The ``history`` and ``info`` of a finished search (``history.json``, written before
    the record is marked finished)."""
    path = sub / HISTORY_FILE
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise RunError(f"cannot read {path}: {exc}") from None
    return {"history": data["history"], "info": data["info"]}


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
