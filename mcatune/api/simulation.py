"""One parameter set replayed in the API: on every trace of a config or a run (tuning,
then validation, each labelled), each evaluation in an isolated worker by default, with
the tuning traces combined as the run scores them (what ``mcatune simulate`` does).

>>> import mcatune as mt
>>> sim = mt.simulate(run="runs/demo", out="sim")  # doctest: +SKIP
>>> sim.fitness, sim.recorded_fitness, sim.traces[0].evaluation.felt  # doctest: +SKIP

Messages name the command's options (``--set``, ``--label``...), as the layers below do.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import fmpy
import numpy as np

from mcatune.api.evaluation import Evaluation, false_cue_table, missing_cue_table
from mcatune.api.runs import ConfigLike, load_config
from mcatune.delivery.parameter_sets import load_parameter_file, run_best_set
from mcatune.errors import ConfigError, RunError
from mcatune.evaluation.baseline import scaled
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator, combine_traces
from mcatune.evaluation.isolated import simulate_isolated
from mcatune.files import WriteError, write_whole
from mcatune.fmu.parameters import tunable_parameters
from mcatune.report.result_view import check_plot_path, save_plot
from mcatune.runs.run import Run
from mcatune.runs.tune import prepare, search_space, start_set, validation_setup
from mcatune.runs.tune_config import TuneConfig, resolve_fmu
from mcatune.tuning.durable import sha256_of, write_json

SIGNALS_FILE, INDICATORS_FILE, RESULT_FILE = "signals.csv", "indicators.csv", "result.json"
"""What :func:`simulate` writes per trace into ``out``."""


@dataclass(frozen=True)
class SimulatedTrace:
    """One trace of a :class:`Simulation`: its ``role`` ("tuning" or "validation"),
    ``label`` and ``weight``, the one-trace ``setup`` it ran with, the labelled
    ``evaluation``, and the folder (``out``) and ``plot`` file written (None: none)."""

    role: str
    label: str
    weight: float
    setup: EvaluationSetup
    evaluation: Evaluation
    out: Path | None = None
    plot: Path | None = None

    @property
    def trace_path(self) -> Path:
        return Path(self.setup.trace_path)


@dataclass(frozen=True)
class CombinedTraces:
    """The tuning traces combined as the run scores them (``aggregate`` of ``n_traces``):
    fidelity, fitness, and the time at a stroke end summed over the traces (s)."""

    aggregate: str
    n_traces: int
    fidelity: float
    fitness: float
    limit_time_s: float


@dataclass(frozen=True)
class Simulation:
    """What :func:`simulate` did: every washout ``parameters`` value, where the set came
    from (``description``), the FMUs, each trace's :class:`SimulatedTrace`, the tuning
    traces ``combined`` (with several of them, all replayed), and the run's recorded
    fitness of this set (``recorded_fitness``, by ``recorded_optimizer``) when the set,
    traces and FMUs are the run's own."""

    parameters: dict[str, float]
    description: str
    washout_fmu: Path
    platform_fmu: Path
    traces: list[SimulatedTrace]
    combined: CombinedTraces | None = None
    recorded_fitness: float | None = None
    recorded_optimizer: str | None = None

    @property
    def fitness(self) -> float | None:
        """The fitness the run would score: of the one tuning trace, or of the tuning
        traces combined (None when only some of them were replayed)."""
        tuning = [t for t in self.traces if t.role == "tuning"]
        if len(tuning) == 1:
            return tuning[0].evaluation.fitness
        return self.combined.fitness if self.combined is not None else None


def _config(config: ConfigLike | None, run: str | Path | Run | None, optimizer: str | None,
            trace: str | Path | None, washout: str | Path | None, platform: str | Path | None,
            mapping: str | Path | None
            ) -> tuple[TuneConfig, tuple[float | None, str] | None, TuneConfig]:
    """The config: ``run``'s (its best set, or ``optimizer``'s), ``config``'s or one of the
    options; ``trace`` and the FMUs override. Also the run's record of the set (fitness,
    optimizer) when nothing was overridden, and the config the set's run or file starts
    from (its free parameters and fixed values: the missing-cue rule's reference)."""
    if run is not None and config is not None:
        raise ConfigError("give --config or --run, not both")
    if optimizer and run is None:
        raise ConfigError("--optimizer needs --run")
    changes: dict[str, Any] = {"trace_path": Path(trace) if trace else None,
                               "washout_fmu": str(washout) if washout else None,
                               "platform_fmu": str(platform) if platform else None,
                               "platform_mapping": Path(mapping) if mapping else None}
    changes = {k: v for k, v in changes.items() if v is not None}
    if run is None:
        if config is None and not trace:
            raise ConfigError("simulate needs --trace (or --config with a [trace] path, or "
                              "--run)")
        cfg = load_config(config, **changes)
        return cfg, None, cfg
    pset = run_best_set(run.directory if isinstance(run, Run) else run, optimizer)
    cfg = pset.config.replace(values=pset.values, **changes)
    return (cfg, None if changes else (pset.fitness, pset.optimizer or ""),
            pset.config)


def _description(config: Any, run: Any, optimizer: str | None, params: Any,
                 values: Mapping[str, float], washout: Path, chosen: Mapping[str, float]
                 ) -> str:
    """The parameter set in words: where it comes from and every value off the washout's
    defaults (for a failure's one line)."""
    if run is not None:
        name = run.name if isinstance(run, Run) else Path(run).name
        source = f"best of run {name}" + (f" ({optimizer})" if optimizer else "")
    elif isinstance(params, (str, Path)):
        source = f"--params {Path(params).name}"
    elif params is not None:
        source = "given values"
    elif isinstance(config, (str, Path)):
        source = f"config {Path(config).name}"
    elif config is not None:
        source = "config"
    else:
        source = "washout defaults"
    if values:
        source += " with --set " + ", ".join(f"{k}={v:g}" for k, v in values.items())
    try:
        defaults = {p.name: p.default for p in
                    tunable_parameters(fmpy.read_model_description(str(washout)))}
    except Exception:  # the description of a failure must not fail
        defaults = {}
    off = {k: v for k, v in chosen.items()
           if k in defaults and not math.isclose(v, defaults[k], rel_tol=1e-12, abs_tol=0.0)}
    if not off:
        return "the washout defaults" if source == "washout defaults" else \
            f"{source} (all at the washout defaults)"
    return f"{source}; off the washout defaults: " + ", ".join(
        f"{k}={v:.6g}" for k, v in sorted(off.items()))


def _targets(cfg: TuneConfig, setup: EvaluationSetup, every: bool, label: str | None
             ) -> list[tuple[str, Any, EvaluationSetup]]:
    """(role, trace spec, one-trace setup): every tuning trace, then (``every``) every
    validation trace; ``label``: the trace of that label."""
    def one(s: EvaluationSetup, spec: Any) -> EvaluationSetup:
        return dataclasses.replace(s, trace_path=spec.path, traces=(spec,))

    targets = [("tuning", spec, one(setup, spec)) for spec in setup.traces]
    if every:
        vsetup = validation_setup(cfg, setup)
        if vsetup is not None:
            targets += [("validation", spec, one(vsetup, spec)) for spec in vsetup.traces]
    if label is not None:
        if not every:
            raise ConfigError("give --trace or --label, not both")
        chosen = [t for t in targets if t[1].label == label]
        if not chosen:
            raise ConfigError(f"--label {label}: no trace of that label (traces: "
                              + ", ".join(f"{spec.label} ({role})" for role, spec, _ in targets)
                              + ")")
        targets = chosen
    return targets


def result_record(res: Any, setup: EvaluationSetup) -> dict[str, Any]:
    """``result.json`` of one simulated trace: figures, parameters, indicators, workspace,
    false cues (each channel's flagged time against the allowance, what the objective and
    the verdict judge), the constraint violation, the envelope certificate, and the trace
    and FMUs with their SHA-256."""
    return {
        "fitness": res.fitness,
        "fidelity": res.fidelity,
        "constraint_violation": float(res.constraint_violation),
        "false_cues": false_cue_record(res.false_cue_use),
        "missing_cues": missing_cue_record(res.missing_cue_use),
        "envelope": res.envelope.to_record() if res.envelope is not None else None,
        "fitness_spec": {"metrics": list(setup.fitness.metrics),
                         "dofs": list(setup.fitness.dofs), "mode": setup.fitness.mode},
        "parameters": res.parameters,
        "indicators": res.indicators.to_dict(orient="index"),
        "workspace": res.workspace().to_dict(orient="index"),
        "unproduced_dofs": list(res.unproduced_dofs),
        "trace": str(setup.trace_path), "trace_sha256": sha256_of(setup.trace_path),
        "washout_fmu": str(setup.washout_fmu),
        "washout_sha256": sha256_of(setup.washout_fmu),
        "platform_fmu": str(setup.platform_fmu),
        "platform_sha256": sha256_of(setup.platform_fmu),
        "platform_mapping": str(setup.platform_mapping) if setup.platform_mapping else None,
        "timings_s": res.timings_s,
    }


def false_cue_record(use: Any) -> dict[str, Any] | None:
    """A ``FalseCueUse`` as plain JSON: the allowance, whether it is met, the violation
    and, per channel, :func:`~mcatune.api.evaluation.false_cue_table`'s row."""
    if use is None:
        return None
    return {"allowed_s": float(use.allowed_s), "feasible": bool(use.feasible),
            "violation": float(use.violation),
            "channels": false_cue_table(use).to_dict(orient="index")}


def missing_cue_record(use: Any) -> dict[str, Any] | None:
    """A ``MissingCueUse`` as plain JSON, as :func:`false_cue_record`."""
    if use is None:
        return None
    return {"allowed_s": float(use.allowed_s), "feasible": bool(use.feasible),
            "violation": float(use.violation), "reference": bool(use.reference),
            "channels": missing_cue_table(use).to_dict(orient="index")}


def _run_reference(run: str | Path | Run | None, begin: tuple[tuple[str, float], ...]
                   ) -> tuple[tuple[str, float], ...] | None:
    """The missing-cue reference a run used: its hand-scaled baseline (the summary's scale,
    found over all its tuning traces, which a replay trace by trace would not find again);
    None without a run or a recorded baseline."""
    if run is None:
        return None
    summary = (run if isinstance(run, Run) else Run.open(run)).summary
    base = summary.baseline if summary is not None else None
    if not base or "scale" not in base:
        return None
    return tuple(sorted(scaled(dict(begin), base.get("scaled", ()), float(base["scale"]))
                        .items()))


def _write(out: Path, res: Any, setup: EvaluationSetup) -> None:
    """The three files of ``out``, each whole (:func:`mcatune.files.write_whole`): a full
    disk keeps any previous file and is one line naming the file and ``--out``."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriteError(out, exc, "--out") from exc
    signals = res.signals()
    write_whole(out / SIGNALS_FILE, lambda p: signals.to_csv(p, index=False,
                                                             float_format="%.10g"),
                chosen_by="--out")
    write_whole(out / INDICATORS_FILE, lambda p: res.indicators.to_csv(p), chosen_by="--out")
    write_json(out / RESULT_FILE, result_record(res, setup), "--out")  # NaN, inf as null


def _evaluate(setup: EvaluationSetup, params: dict[str, float], isolated: bool,
              timeout_s: float | None, text: str) -> tuple[Any, Any]:
    if isolated:
        return simulate_isolated(setup, params, timeout_s, text)
    with Evaluator(setup) as ev:
        return ev.evaluate(params), ev.workspace_limits


def simulate(params: str | Path | Mapping[str, float] | None = None,
             trace: str | Path | None = None, *, config: ConfigLike | None = None,
             run: str | Path | Run | None = None, optimizer: str | None = None,
             values: Mapping[str, float] | None = None, label: str | None = None,
             washout: str | Path | None = None, platform: str | Path | None = None,
             mapping: str | Path | None = None, isolated: bool = True,
             timeout_s: float | None = None, out: str | Path | None = None,
             plot: str | Path | None = None, force: bool = False) -> Simulation:
    """Replay one parameter set and score it.

    The set: the washout defaults, or ``run``'s best set (``optimizer``'s), or ``config``'s
    fixed values; then ``params`` (a parameter file .toml/.json, as ``mcatune export``
    writes, or a dict); then ``values`` (the command's ``--set``), names and ranges
    checked against the washout FMU. The setup (traces, FMUs, mapping, fitness, head
    offset) is the run's or ``config``'s (a TOML file, a dict of its tables or a
    TuneConfig), with ``trace`` (a file: only that one), ``washout``, ``platform`` (a
    Modelica class or a .fmu path) and ``mapping`` overriding; ``label`` picks one of
    its traces. Every tuning trace, then every validation trace, is replayed.

    ``isolated``: each evaluation in a worker process of its own, limited to
    ``timeout_s`` (default max(60 s, twice the trace's duration)): an FMU that crashes or
    hangs is one :class:`~mcatune.evaluation.isolated.SimulationFailed` line naming the
    FMUs, the failure with the FMU call and time, and the parameter set. ``out``: a new or
    empty folder for signals.csv, indicators.csv and result.json (one sub-folder per trace
    label with several traces); ``plot``: vehicle vs felt, pose, actuators as .png or
    .html (``<stem>-<label>`` per trace with several; existing files only with ``force``).
    """
    out_dir = Path(out) if out is not None else None
    if out_dir is not None and out_dir.exists() and (not out_dir.is_dir()
                                                     or any(out_dir.iterdir())):
        raise RunError(f"--out {out_dir} exists and is not empty; choose another directory")
    plot_path = Path(plot) if plot is not None else None
    if plot_path is not None:
        check_plot_path(plot_path, force)
    cfg, recorded, start = _config(config, run, optimizer, trace, washout, platform, mapping)
    if params is not None:
        given = dict(params) if isinstance(params, Mapping) else load_parameter_file(
            params, resolve_fmu(cfg.washout_fmu, cfg.base_dir)).values
        cfg = cfg.replace(values={**dict(cfg.values), **{k: float(v) for k, v in given.items()}})
    changed = {k: float(v) for k, v in (values or {}).items()}
    setup, space = prepare(cfg.replace(free=(), bounds={}, values={**dict(cfg.values),
                                                                   **changed}))
    begin = start_set(search_space(start, setup.washout_fmu))
    setup = dataclasses.replace(setup, reference_defaults=begin,
                                reference_parameters=_run_reference(run, begin))
    chosen = space.to_params(np.zeros(0))
    targets = _targets(cfg, setup, not trace, label)
    several = len(targets) > 1
    plots = {spec.label: (plot_path.with_name(f"{plot_path.stem}-{spec.label}"
                                              f"{plot_path.suffix}") if several else plot_path)
             for _, spec, _ in targets} if plot_path is not None else {}
    if several:
        for p in plots.values():
            check_plot_path(p, force)
    text = _description(config, run, optimizer, params, changed, setup.washout_fmu, chosen)
    done = []
    for role, spec, one in targets:
        res, limits = _evaluate(one, chosen, isolated, timeout_s, text)
        where = None
        if out_dir is not None:
            where = out_dir / spec.label if several else out_dir
            _write(where, res, one)
        if plot_path is not None:
            save_plot(res, plots[spec.label], title=f"{spec.label}: {one.washout_fmu.stem}",
                      limits=limits)
        done.append(SimulatedTrace(role, spec.label, spec.weight, one,
                                   Evaluation(res, limits), where, plots.get(spec.label)))
    tuning = [t.evaluation.raw for t in done if t.role == "tuning"]
    every_tuning = len(tuning) == len(setup.traces)
    combined = None
    if len(tuning) > 1 and every_tuning:
        fidelity, fitness, use = combine_traces(setup, tuning)
        combined = CombinedTraces(setup.aggregate, len(tuning), fidelity, fitness,
                                  use.limit_time_s)
    sim = Simulation(dict(chosen), text, Path(setup.washout_fmu), Path(setup.platform_fmu),
                     done, combined)
    if recorded is not None and recorded[0] is not None and not changed and every_tuning \
            and sim.fitness is not None:
        sim = dataclasses.replace(sim, recorded_fitness=recorded[0],
                                  recorded_optimizer=recorded[1])
    return sim
