"""The ``mcatune`` command: a thin argparse layer over the Python API.

Exit codes: 0 success; 1 ``inspect`` found the FMU does not fulfil the platform contract;
2 bad input or a failed evaluation (any :class:`~mcatune.errors.McatuneError`, e.g. a
``simulate`` whose FMU crashed or hung, printed as one line ``mcatune: error: <message>``,
and argparse usage errors); 130 interrupted. ``verdict`` has its own, for a CI gate: 0
green, 1 amber, 2 red, 3 no verdict (a missing or unfinished run, bad usage).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mcatune.errors import ConfigError, McatuneError, RunError
from mcatune.version import __version__

EPILOG = ("Exit codes: 0 ok, 1 inspect: contract not fulfilled, 2 bad input or a failed "
          "simulation, 130 interrupted (verdict: 0 green, 1 amber, 2 red, 3 no verdict). "
          "Axes: X right (sway), Y forward (surge), Z up (heave); SI units.")
VERDICT_EXIT = {"green": 0, "amber": 1, "red": 2}
"""``mcatune verdict``'s exit code per level."""
VERDICT_NONE = 3
"""``mcatune verdict``'s exit code when there is no verdict (missing or unfinished run)."""


def one_line(message: str) -> str:
    """A possibly multi-line message on one line ('a:\\n  b\\n  c' -> 'a: b; c')."""
    parts = [p.strip() for p in str(message).splitlines() if p.strip()]
    if not parts:
        return "unknown error"
    out = parts[0]
    for p in parts[1:]:
        out += (" " if out.endswith(":") else "; ") + p
    return out


def parse_sets(items: Sequence[str] | None) -> dict[str, float]:
    """``["name=value", ...]`` -> ``{name: float(value)}``; a malformed item is a ConfigError."""
    out: dict[str, float] = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ConfigError(f"--set expects name=value, got {item!r}")
        try:
            out[name] = float(value)
        except ValueError:
            raise ConfigError(f"--set {name}: {value!r} is not a number") from None
        if not math.isfinite(out[name]):
            raise ConfigError(f"--set {name}: {value!r} is not a finite number")
    return out


# --------------------------------------------------------------------------- commands


def cmd_build(args: argparse.Namespace) -> int:
    from mcatune.builder import build_fmu
    from mcatune.builder.build import is_up_to_date

    for model in args.models:
        fresh = not args.force and is_up_to_date(model, args.modelica, args.out_dir)
        t0 = time.perf_counter()
        path = build_fmu(model, args.modelica, args.out_dir, force=args.force)
        state = "up to date" if fresh else f"built in {time.perf_counter() - t0:.1f} s"
        print(f"{model}: {path} ({state})")
    return 0


def _config_for(args: argparse.Namespace, **overrides: Any):
    """The run config of ``--config`` (with overrides), or one built from the options."""
    from mcatune.runs.tune_config import TuneConfig

    given = {k: v for k, v in overrides.items() if v is not None}
    if getattr(args, "config", None):
        return TuneConfig.from_toml(args.config, **given)
    if "trace_path" not in given:
        given["trace_path"] = Path("none")
    return TuneConfig(name=given.pop("name", "cli"), base_dir=Path.cwd(), **given)


def _fixed_setup(cfg, sets: dict[str, float]):
    """Setup and space with every parameter fixed: config values plus ``--set`` (checked
    against the FMU's parameter names and ranges)."""
    from mcatune.runs.tune import prepare

    values = {**dict(cfg.values), **sets}
    return prepare(dataclasses.replace(cfg, free=(), bounds={}, values=values))


def _simulation_config(args: argparse.Namespace):
    """The config of ``simulate``: ``--run`` (its config and best set, or ``--optimizer``'s),
    ``--config`` or the options; ``--trace`` and the FMU options override; then the values
    of ``--params``; ``--set`` comes last (in :func:`cmd_simulate`)."""
    if args.run and args.config:
        raise ConfigError("give --config or --run, not both")
    if args.optimizer and not args.run:
        raise ConfigError("--optimizer needs --run")
    recorded = None
    if args.run:
        from mcatune.delivery import run_best_set

        pset = run_best_set(args.run, args.optimizer)
        cfg = dataclasses.replace(pset.config, values=pset.values)
        changes: dict[str, Any] = {}
        if args.trace:
            changes["trace_path"] = Path(args.trace)
        if args.washout:
            changes["washout_fmu"] = args.washout
        if args.platform:
            changes["platform_fmu"] = args.platform
        if args.mapping:
            changes["platform_mapping"] = Path(args.mapping)
        cfg = dataclasses.replace(cfg, **changes)
        if not changes:
            recorded = (pset.fitness, pset.optimizer)
    else:
        if not args.config and not args.trace:
            raise ConfigError("simulate needs --trace (or --config with a [trace] path, or "
                              "--run)")
        cfg = _config_for(
            args, trace_path=Path(args.trace) if args.trace else None,
            washout_fmu=args.washout, platform_fmu=args.platform,
            platform_mapping=Path(args.mapping) if args.mapping else None,
        )
    if args.params:
        from mcatune.delivery import load_parameter_file
        from mcatune.runs.tune_config import resolve_fmu

        given = load_parameter_file(args.params, resolve_fmu(cfg.washout_fmu, cfg.base_dir))
        cfg = dataclasses.replace(cfg, values={**dict(cfg.values), **given.values})
    return cfg, recorded


def _parameter_text(args: argparse.Namespace, washout: Path, params: dict[str, float]) -> str:
    """The parameter set of ``simulate`` in words: where it comes from and every value off
    the washout's defaults (for a failure's one line)."""
    import fmpy

    from mcatune.fmu.parameters import tunable_parameters

    if args.run:
        source = f"best of run {Path(args.run).name}" + (f" ({args.optimizer})"
                                                         if args.optimizer else "")
    elif args.params:
        source = f"--params {Path(args.params).name}"
    elif args.config:
        source = f"config {Path(args.config).name}"
    else:
        source = "washout defaults"
    sets = parse_sets(args.set)
    if sets:
        source += " with --set " + ", ".join(f"{k}={v:g}" for k, v in sets.items())
    try:
        defaults = {p.name: p.default for p in
                    tunable_parameters(fmpy.read_model_description(str(washout)))}
    except Exception:  # the description of a failure must not fail
        defaults = {}
    off = {k: v for k, v in params.items()
           if k in defaults and not math.isclose(v, defaults[k], rel_tol=1e-12, abs_tol=0.0)}
    if not off:
        return "the washout defaults" if source == "washout defaults" else \
            f"{source} (all at the washout defaults)"
    return f"{source}; off the washout defaults: " + ", ".join(
        f"{k}={v:.6g}" for k, v in sorted(off.items()))


def _simulation_traces(args: argparse.Namespace, cfg, setup) -> list[tuple[str, Any, Any]]:
    """What ``simulate`` replays, as (role, trace spec, one-trace setup): every tuning trace
    and then every validation trace of the config or run (``--trace``: that file only;
    ``--label``: the trace of that label)."""
    from mcatune.runs.tune import validation_setup

    def one(s, spec):
        return dataclasses.replace(s, trace_path=spec.path, traces=(spec,))

    targets = [("tuning", spec, one(setup, spec)) for spec in setup.traces]
    if not args.trace:
        vsetup = validation_setup(cfg, setup)
        if vsetup is not None:
            targets += [("validation", spec, one(vsetup, spec)) for spec in vsetup.traces]
    if args.label is not None:
        if args.trace:
            raise ConfigError("give --trace or --label, not both")
        chosen = [t for t in targets if t[1].label == args.label]
        if not chosen:
            raise ConfigError(f"--label {args.label}: no trace of that label (traces: "
                              + ", ".join(f"{spec.label} ({role})" for role, spec, _ in targets)
                              + ")")
        targets = chosen
    return targets


def _result_info(res: Any, setup: Any) -> dict[str, Any]:
    """``result.json`` of one simulated trace."""
    from mcatune.tuning.store import sha256_of

    return {
        "fitness": res.fitness,
        "fidelity": res.fidelity,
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


def _write_simulation(out: Path, res: Any, setup: Any) -> None:
    from mcatune.tuning.store import write_json

    out.mkdir(parents=True, exist_ok=True)
    res.signals().to_csv(out / "signals.csv", index=False, float_format="%.10g")
    res.indicators.to_csv(out / "indicators.csv")
    write_json(out / "result.json", _result_info(res, setup))  # atomic; NaN, inf as null


def cmd_simulate(args: argparse.Namespace) -> int:
    import numpy as np

    from mcatune.evaluation.isolated import simulate_isolated

    out = Path(args.out) if args.out else None
    if out is not None and out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise RunError(f"--out {out} exists and is not empty; choose another directory")
    plot = Path(args.plot) if args.plot else None
    if plot is not None:
        from mcatune.report.result_view import check_plot_path

        check_plot_path(plot, args.force)
    cfg, recorded = _simulation_config(args)
    setup, space = _fixed_setup(cfg, parse_sets(args.set))
    params = space.to_params(np.zeros(0))
    targets = _simulation_traces(args, cfg, setup)
    several = len(targets) > 1
    plots = {spec.label: (plot.with_name(f"{plot.stem}-{spec.label}{plot.suffix}")
                          if several else plot) for _, spec, _ in targets} if plot else {}
    if several:
        from mcatune.report.result_view import check_plot_path

        for p in plots.values():
            check_plot_path(p, args.force)
    text = _parameter_text(args, setup.washout_fmu, params)
    changed = parse_sets(args.set)
    def parameter_lines() -> None:
        if args.run:
            print(f"parameters: run {Path(args.run).name}, best of "
                  f"{args.optimizer or 'all optimizers'}")
        if changed:
            print("set: " + ", ".join(f"{k}={v:g}" for k, v in changed.items()))

    if several:
        print(f"washout {setup.washout_fmu.name}; platform {setup.platform_fmu.name}; "
              f"{len(targets)} traces: " + ", ".join(f"{spec.label} ({role})"
                                                     for role, spec, _ in targets))
        parameter_lines()
    tuning_results = []
    for role, spec, one in targets:
        res, limits = simulate_isolated(one, params, args.timeout, text)
        if several:
            print(f"\n== trace {spec.label} ({role}, weight {spec.weight:g}): "
                  f"{one.trace_path}")
        else:
            print(f"trace {one.trace_path}; washout {one.washout_fmu.name}; "
                  f"platform {one.platform_fmu.name}")
            parameter_lines()
        print(res.indicators.to_string(float_format=lambda v: f"{v:.4f}"))
        print(f"fitness {res.fitness:.6g}  ({one.fitness.mode} over "
              f"{', '.join(one.fitness.metrics)} x {', '.join(one.fitness.dofs)})")
        if res.stroke_fraction.size:
            print(f"peak stroke used {res.peak_stroke_fraction:.3g}; time at a limit (max "
                  f"over actuators) {float(np.max(res.limit_time_s)):.3g} s")
        if res.unproduced_dofs:
            print(f"not produced by the platform: {', '.join(res.unproduced_dofs)}")
        if role == "tuning":
            tuning_results.append(res)
        if out is not None:
            where = out / spec.label if several else out
            _write_simulation(where, res, one)
            print(f"wrote {where}/signals.csv, indicators.csv, result.json")
        if plot is not None:
            from mcatune.report.result_view import save_plot

            save_plot(res, plots[spec.label], title=f"{spec.label}: {one.washout_fmu.stem}",
                      limits=limits)
            print(f"plot: {plots[spec.label]}")
    fitness = tuning_results[0].fitness if len(tuning_results) == 1 else None
    every_tuning = len(tuning_results) == len(setup.traces)
    if len(tuning_results) > 1 and every_tuning:
        from mcatune.evaluation.evaluate import combine_traces

        fidelity, fitness, use = combine_traces(setup, tuning_results)
        print(f"\ntuning traces combined ({setup.aggregate} of {len(tuning_results)}): "
              f"fidelity {fidelity:.6g}, fitness {fitness:.6g}; time at a limit (summed) "
              f"{use.limit_time_s:.3g} s")
    if recorded is not None and recorded[0] is not None and not changed and every_tuning \
            and fitness is not None:
        same = "the same" if fitness == recorded[0] else f"{recorded[0]:.6g}"
        print(f"recorded by the run ({recorded[1]}): {same}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from mcatune.delivery import export_parameter_set, parameter_set

    if args.optimizer and not Path(args.run).is_dir():
        raise ConfigError("--optimizer needs a run directory")
    pset = parameter_set(args.run, optimizer=args.optimizer)
    path = export_parameter_set(pset, args.format, args.out, force=args.force, name=args.name)
    fit = f" (fitness {pset.fitness:.6g})" if pset.fitness is not None else ""
    print(f"{args.format}: {path}  from {pset.source}{fit}")
    return 0


def default_report_dir(run_dir: Path) -> Path:
    """Where a run's report goes by default: inside the run folder (``<run>/report/``), so
    runs of the same name in different output folders never share one."""
    from mcatune.runs.run import REPORT_DIR

    return Path(run_dir).resolve() / REPORT_DIR


def _check_name_option(name: str | None) -> None:
    """``--name`` is a plain run name (:func:`mcatune.runs.config.check_run_name`)."""
    if name is None:
        return
    from mcatune.runs.config import check_run_name, show

    try:
        check_run_name(name)
    except ValueError as exc:
        raise ConfigError(f"--name: expected {exc}, got {show(name)}") from None


def cmd_tune(args: argparse.Namespace) -> int:
    from mcatune.runs.run import Run
    from mcatune.runs.tune_config import TuneConfig

    _check_name_option(args.name)
    cfg = TuneConfig.from_toml(
        args.config, name=args.name, max_evaluations=args.max_evaluations,
        max_time_s=args.max_time, n_workers=args.workers, scheduler=args.scheduler,
        executor=args.executor, traces=[Path(t) for t in args.trace] if args.trace else None,
    )
    t0 = time.perf_counter()
    run = Run.start(cfg, warm_start=args.warm_start)
    result = run.execute(progress=not args.no_progress)
    print(f"run {cfg.name}: best fitness {result.best_fitness:.6g} by {result.best_optimizer} "
          f"({time.perf_counter() - t0:.1f} s); {Path(result.run_dir).resolve()}")
    for name in result.space.names:
        print(f"  {name} = {result.best_parameters[name]:.6g}")
    _print_run_facts(run)
    if not args.no_report:
        out = Path(args.report_dir) if args.report_dir else default_report_dir(result.run_dir)
        html, pdf = run.report(out)  # the data the verdict was computed from
        print(f"report: {html}\n        {pdf}")
    return 0


def _print_run_facts(run: Any) -> None:
    """The verdict's level (and where the run was warm-started from) in one line each."""
    summary = run.summary
    warm = summary.get("warm_start")
    if warm:
        print(_warm_start_line(warm))
    level = (summary.get("verdict") or {}).get("level")
    if level:
        print(f"verdict: {level} (mcatune verdict {run.directory} for its lines)")


def _warm_start_line(warm: dict[str, Any]) -> str:
    best = warm.get("best_fitness")
    fit = f", best fitness there {best:.6g}" if isinstance(best, float) else ""
    start = warm.get("start_values") or []
    rest = f"; at their start values: {', '.join(start)}" if start else ""
    return (f"warm start: {warm.get('sets')} set(s) of run {warm.get('source_name')} "
            f"({warm.get('source')}{fit}){rest}")


def cmd_continue(args: argparse.Namespace) -> int:
    from mcatune.runs.run import Run

    run = Run.open(args.run_dir)
    t0 = time.perf_counter()
    run.continue_by(args.evaluations, progress=not args.no_progress,
                    report=False if args.no_report else None, executor=args.executor,
                    n_workers=args.workers)
    summary, entry = run.summary, run.continuations[-1]
    before = entry["before"]
    after = {n: int(o.get("n_evaluations", 0) or 0)
             for n, o in summary.get("optimizers", {}).items()}
    counts = ", ".join(f"{n} {before['n_evaluations'].get(n, '?')} -> {after[n]}"
                       for n in after)
    was = before.get("best_fitness")
    was_text = f" (was {was:.6g})" if isinstance(was, float) else ""
    print(f"run {run.name}: continued by {entry['evaluations']} evaluations per optimizer "
          f"({counts}; {time.perf_counter() - t0:.1f} s); best fitness "
          f"{summary['best_fitness']:.6g}{was_text} by {summary['best_optimizer']}; "
          f"{run.directory}")
    for n in after:
        if after[n] < int(entry["budgets"].get(n, after[n])):
            reasons = summary["optimizers"][n].get("stop_reasons") or {}
            why = ", ".join(k for k in reasons if k != "max_evaluations") or "its own criteria"
            print(f"  {n} stopped by itself ({why}) after {after[n]} evaluations")
    _print_run_facts(run)
    if entry.get("report") and not args.no_report:
        print(f"report: {run.report_dir / 'report.html'} (rebuilt)")
    return 0


def cmd_verdict(args: argparse.Namespace) -> int:
    """The verdict of a finished run; the exit code says its level (:data:`VERDICT_EXIT`),
    :data:`VERDICT_NONE` when there is none."""
    import json

    from mcatune.runs.run import Run

    try:
        run = Run.open(args.run_dir)
        result = run.verdict()
    except McatuneError as exc:
        print(f"mcatune: error: {one_line(str(exc))}", file=sys.stderr)
        return VERDICT_NONE
    level = str(result.get("level"))
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"verdict: {level} (run {run.name})")
        for line in result.get("lines", []):
            print(f"  {line['level']:<6} {line['title']}: {one_line(line['text'])}")
        warm = run.summary.get("warm_start")
        if warm:
            print(_warm_start_line(warm))
        continued = run.summary.get("continued")
        if continued:
            print(f"continued {continued['count']} time(s), by "
                  f"{', '.join(str(k) for k in continued['evaluations'])} evaluations")
    return VERDICT_EXIT.get(level, VERDICT_NONE)


def cmd_report(args: argparse.Namespace) -> int:
    from mcatune.runs.run import Run

    run = Run.open(args.run_dir)
    html, pdf = run.report(Path(args.out) if args.out else None)
    print(f"report: {html}\n        {pdf}")
    return 0


def _washout_parameters(cfg, sets: dict[str, float]) -> tuple[Path, dict[str, float]]:
    """The washout FMU of ``cfg`` and all its tunable values: defaults, config values,
    ``--set`` (names and ranges checked against the FMU)."""
    import numpy as np

    from mcatune.runs.tune_config import resolve_fmu
    from mcatune.tuning.space import search_space_from_fmu

    washout = resolve_fmu(cfg.washout_fmu, cfg.base_dir)
    space = search_space_from_fmu(washout, free=(), values={**dict(cfg.values), **sets})
    return washout, space.to_params(np.zeros(0))


def cmd_bode(args: argparse.Namespace) -> int:
    from mcatune.frequency import bode_text, load_criteria, omct_fmu, omct_model, plot_omct
    from mcatune.runs.tune_config import resolve_fmu

    if args.run and args.config:
        raise ConfigError("give --config or --run, not both")
    sets = parse_sets(args.set)
    if args.run:
        from mcatune.runs.results import load_run_config

        run_dir = Path(args.run)
        if not run_dir.is_dir():
            raise RunError(f"run directory not found: {run_dir}")
        cfg, _, summary = load_run_config(run_dir)
        best = summary.get("best_parameters")
        if best is None:
            raise RunError(f"run {run_dir.name} is not finished (no summary.json)")
        cfg = dataclasses.replace(cfg, values={k: float(v) for k, v in best.items()})
    else:
        cfg = _config_for(args)
    washout, params = _washout_parameters(cfg, sets)
    # the ranges the run (or config) was tuned against, unless --criteria names others
    criteria = load_criteria(args.criteria or cfg.omct_criteria)
    tests = args.tests or None
    if tests:
        tests = [int(t) if t.isdigit() else t for t in tests]
    if args.fmu:
        platform = resolve_fmu(cfg.platform_fmu, cfg.base_dir)
        result = omct_fmu(params, washout, platform, cfg.head_offset_m, tests=tests,
                          platform_mapping=cfg.platform_mapping)
    else:
        result = omct_model(params, tests=tests, head_offset_m=cfg.head_offset_m,
                            fmu_path=washout)
    print(bode_text(result, criteria))
    if args.plot:
        path = Path(args.plot)
        fmt = path.suffix.lstrip(".").lower()
        if fmt not in ("svg", "png", "pdf"):
            raise ConfigError(f"--plot {path}: use a .svg, .png or .pdf file name")
        plot_omct(result, criteria).savefig(path, format=fmt)
        print(f"plot: {path}")
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    from mcatune.errors import FmuError
    from mcatune.fmu.inspection import inspect_platform
    from mcatune.fmu.mapping import load_mapping

    path = Path(args.fmu)
    if not path.is_file():
        raise FmuError(f"FMU not found: {path}")
    if args.out and not args.template:
        raise ConfigError("--out needs --template")
    if args.timeout is not None and not (args.timeout > 0 and math.isfinite(args.timeout)):
        raise ConfigError(f"--timeout must be a positive number of seconds, got {args.timeout}")
    if args.template:
        from mcatune.fmu.template import write_mapping_template

        out = write_mapping_template(path, args.out, force=args.force)
        print(f"mapping skeleton: {out}  (go through its CHECK comments, then run "
              f"`mcatune inspect {path} --mapping {out}`)")
        return 0
    mapping = load_mapping(args.mapping) if args.mapping else None
    if mapping is None:
        from mcatune.fmu.mapping import model_description
        from mcatune.fmu.washout_info import describe_washout, is_washout

        try:
            md = model_description(path)
        except FmuError:
            md = None  # not readable: inspect_platform says why, as a contract failure
        if md is not None and is_washout(md):
            print(describe_washout(path))
            return 0
    text, problems = inspect_platform(path, mapping, timeout_s=args.timeout)
    print(text)
    return 1 if problems else 0


def cmd_compare(args: argparse.Namespace) -> int:
    from mcatune.delivery.compare import compare, comparison_text, write_comparison_page
    from mcatune.report.pages import prepare_out_dir

    out = Path(args.out) if args.out else Path.cwd() / "compare"
    if out.exists() and not args.force:
        prepare_out_dir(out, force=False)  # refuses a non-empty directory before any run
    result = compare(args.sets, traces=args.trace, config=args.config, label=args.label)
    print(comparison_text(result))
    for note in result.notes:
        print(f"note: {note}")
    html, pdf = write_comparison_page(result, out, force=args.force)
    print(f"page: {html}\n      {pdf}")
    return 0


def cmd_sensitivity(args: argparse.Namespace) -> int:
    from mcatune.delivery.sensitivity import (
        check_out,
        ranking_text,
        run_sensitivity,
        write_sensitivity_page,
    )
    from mcatune.runs.tune_config import TuneConfig

    _check_name_option(args.name)
    cfg = TuneConfig.from_toml(args.config, n_workers=args.workers, executor=args.executor)
    name = args.name or f"{cfg.name}-sensitivity"
    out = Path(args.out) if args.out else default_report_dir(cfg.output_dir / name)
    if not args.force:
        check_out(out)
    result = run_sensitivity(cfg, args.method, trajectories=args.trajectories,
                             levels=args.levels, samples=args.samples,
                             parameters=args.parameters, name=name, output=args.output,
                             progress=not args.no_progress)
    print(f"{result.method} screening of {len(result.table)} parameters, "
          f"{result.n_evaluations} evaluations (recorded in {result.record_dir})")
    print(ranking_text(result))
    print(f"suggested [search] {result.free_toml()}")
    html, pdf = write_sensitivity_page(result, out, force=args.force)
    print(f"page: {html}\n      {pdf}")
    return 0


def cmd_trace(args: argparse.Namespace) -> int:
    from mcatune.signals.summary import trace_command

    print(trace_command(args.file, format=args.format, mapping=args.mapping, plot=args.plot,
                        out=args.out, fade_in_s=args.fade_in, prepend=args.prepend,
                        force=args.force))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from mcatune.demo import run_demo

    run_demo(progress=not args.no_progress)
    return 0


# --------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    from mcatune.models import PROJECT_MODELS

    fmt = argparse.RawDescriptionHelpFormatter
    p = argparse.ArgumentParser(
        prog="mcatune", formatter_class=fmt, epilog=EPILOG,
        description="Tune motion cueing (washout) algorithms by simulation: a vehicle trace "
                    "goes through a washout FMU and a platform FMU, the motion felt at the "
                    "head is scored against the vehicle's, optimizers search the washout's "
                    "parameters.")
    p.add_argument("--version", action="version", version=f"mcatune {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)

    s = sub.add_parser("build", formatter_class=fmt, epilog=EPILOG,
                       help="build FMUs from the Modelica sources",
                       description="Build FMI 2.0 Co-Simulation FMUs (fmus/<Name>.fmu) from the "
                                   "Modelica classes of mcatune/modelica/; cached, rebuilt only "
                                   "when a source changed.")
    s.add_argument("models", nargs="*", metavar="MODEL", default=list(PROJECT_MODELS),
                   help="Modelica class names (default: " + ", ".join(PROJECT_MODELS) + ")")
    s.add_argument("--force", action="store_true", help="rebuild even if up to date")
    s.add_argument("--modelica", metavar="DIR", help="Modelica library folder "
                   "(default: the project's mcatune/modelica/)")
    s.add_argument("--out-dir", metavar="DIR", help="where the FMUs go (default: $MCATUNE_FMU_DIR, "
                   "else fmus/ of a source checkout, else the user cache)")
    s.set_defaults(func=cmd_build)

    s = sub.add_parser("simulate", formatter_class=fmt, epilog=EPILOG,
                       help="run one evaluation and print its indicators",
                       description="One evaluation: replay a trace through the washout and "
                                   "platform FMUs, print the indicator table and the "
                                   "fitness. Parameters: the washout defaults, or a run's "
                                   "best set (--run, --optimizer), then --params, then "
                                   "--set. --plot draws vehicle vs felt per DoF, commanded "
                                   "and actual pose, actuator lengths with their limits. "
                                   "The evaluation runs in an isolated worker: an FMU that "
                                   "crashes or hangs gives one line (the FMUs, the failure "
                                   "with the FMU call and time where it happened, the "
                                   "parameter set) and exit 2. A config or run with "
                                   "several traces is replayed on every one (tuning, then "
                                   "validation; each labelled, with the tuning traces' "
                                   "combination as the run scores it); --label picks one.")
    s.add_argument("--run", metavar="RUN", help="a run directory: its config (trace, FMUs, "
                   "fitness) and its best parameter set")
    s.add_argument("--optimizer", metavar="NAME", help="with --run: that optimizer's best "
                   "set instead of the run's best")
    s.add_argument("--params", metavar="FILE", help="parameter values from a TOML/JSON file "
                   "(e.g. written by `mcatune export --format json`)")
    s.add_argument("--trace", metavar="T", help="trace CSV/Parquet (default: every trace of "
                   "the config or run, tuning then validation, each labelled)")
    s.add_argument("--label", metavar="NAME", help="only the config's or run's trace of "
                   "that label (docs/multitrace.md)")
    s.add_argument("--config", metavar="C", help="a tuning config TOML: its FMUs, mapping, "
                   "fitness, head offset and fixed values")
    s.add_argument("--washout", metavar="FMU", help="washout: a .fmu path or a Modelica "
                   "class (default MCATune.ClassicalWashout)")
    s.add_argument("--platform", metavar="FMU", help="platform: a .fmu path or a Modelica "
                   "class (default MCAPlatforms.Hexapod6DOF)")
    s.add_argument("--mapping", metavar="TOML", help="vendor mapping of the platform FMU")
    s.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="a washout parameter value (repeatable)")
    s.add_argument("--out", metavar="DIR", help="write signals.csv, indicators.csv and "
                   "result.json to DIR (must be new or empty)")
    s.add_argument("--plot", metavar="FILE", help="save the plots (.png, or .html with "
                   "inline SVG)")
    s.add_argument("--force", action="store_true", help="replace an existing --plot file")
    s.add_argument("--timeout", type=float, metavar="S", help="limit of the evaluation in "
                   "its isolated worker (default max(60 s, twice the trace's duration))")
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("export", formatter_class=fmt, epilog=EPILOG,
                       help="write a run's tuned parameters for the simulator",
                       description="Write a run's best parameter set (or --optimizer's; RUN "
                                   "may also be a parameter file or 'defaults') as json or "
                                   "csv (names, values, units, ranges, search bounds, "
                                   "descriptions), modelica (a model extending the washout "
                                   "with the values as modifiers) or fmu (the washout "
                                   "rebuilt with the values as its parameters' start "
                                   "values). An existing --out is kept unless --force.")
    s.add_argument("run", metavar="RUN", help="a run directory (runs/<name>), a parameter "
                   "file (.toml/.json) or 'defaults'")
    s.add_argument("--format", required=True, metavar="FORMAT",
                   help="json, csv, modelica or fmu")
    s.add_argument("--out", metavar="PATH", help="output file (default ./<Washout>_<run>"
                   ".json|.csv|.mo|.fmu)")
    s.add_argument("--optimizer", metavar="NAME", help="that optimizer's best set")
    s.add_argument("--name", metavar="CLASS", help="Modelica class / FMU model identifier "
                   "(default: the --out file's stem, else <Washout>_<run>)")
    s.add_argument("--force", action="store_true", help="replace an existing --out")
    s.set_defaults(func=cmd_export)

    s = sub.add_parser("tune", formatter_class=fmt, epilog=EPILOG,
                       help="run (or resume) a tuning and write its report",
                       description="Tune the washout as CONFIG says (<output_dir>/<name>/; the "
                                   "name is a plain folder name); an "
                                   "interrupted run resumes when the same command is run "
                                   "again; a finished run is never overwritten. Then write "
                                   "the report into the run folder (<run>/report/) "
                                   "unless --no-report.")
    s.add_argument("config", metavar="CONFIG", help="the run's config TOML "
                   "(see configs/*.toml)")
    s.add_argument("--name", metavar="N", help="run name (default: the config's)")
    s.add_argument("--trace", action="append", metavar="T",
                   help="a tuning trace, instead of the config's [trace] (repeatable: one "
                   "parameter set for every trace, combined by the config's aggregate; "
                   "docs/multitrace.md)")
    s.add_argument("--max-evaluations", type=int, metavar="N",
                   help="evaluation budget per optimizer")
    s.add_argument("--max-time", type=float, metavar="S", help="time budget per optimizer, s")
    s.add_argument("--workers", type=int, metavar="N", help="worker processes")
    s.add_argument("--scheduler", metavar="ADDR", help="dask scheduler address (implies dask)")
    s.add_argument("--executor", choices=("serial", "process", "dask"),
                   help="override the config's executor")
    s.add_argument("--report-dir", metavar="DIR", help="where the report goes "
                   "(default <run>/report/)")
    s.add_argument("--no-report", action="store_true", help="do not write the report")
    s.add_argument("--no-progress", action="store_true", help="no progress bars")
    s.add_argument("--warm-start", metavar="RUN", help="start the optimizers from the best "
                   "feasible sets of another run (its folder): the GA's initial population, "
                   "CMA-ES's mean, ...; parameters that run did not tune take their start "
                   "values; recorded in the new run (docs/runs.md)")
    s.set_defaults(func=cmd_tune)

    s = sub.add_parser("continue", formatter_class=fmt, epilog=EPILOG,
                       help="extend a finished run by more evaluations",
                       description="Extend the finished run RUN by --evaluations K per "
                                   "optimizer, from where each optimizer stood (its recorded "
                                   "evaluations are replayed, not repeated; new rows are "
                                   "appended to the same records), then write its summary and "
                                   "verdict anew and rebuild its report if it had one. "
                                   "Interrupted, the same command goes on without repeating "
                                   "evaluations. A run that did not finish is resumed by "
                                   "mcatune tune with its config instead.")
    s.add_argument("run_dir", metavar="RUN", help="the run directory (runs/<name>)")
    s.add_argument("--evaluations", type=int, required=True, metavar="K",
                   help="evaluations to add per optimizer")
    s.add_argument("--workers", type=int, metavar="N", help="worker processes")
    s.add_argument("--executor", choices=("serial", "process", "dask"),
                   help="override the run's executor")
    s.add_argument("--no-report", action="store_true", help="do not rebuild the report")
    s.add_argument("--no-progress", action="store_true", help="no progress bars")
    s.set_defaults(func=cmd_continue)

    s = sub.add_parser("verdict", formatter_class=fmt, epilog=EPILOG,
                       help="a run's verdict; the exit code says its level (for CI)",
                       description="Print the verdict of a finished run (the level, then one "
                                   "line per check: level, title, text), from its "
                                   "summary.json (computed and stored there if missing). "
                                   "Exit code: 0 green, 1 amber, 2 red, 3 no verdict (a "
                                   "missing or unfinished run, or bad usage: one line on "
                                   "stderr), so a CI job can gate on it, e.g. "
                                   "`mcatune verdict runs/x || exit 1` to accept green only.")
    s.add_argument("run_dir", metavar="RUN", help="the run directory (runs/<name>)")
    s.add_argument("--json", action="store_true", help="print the verdict as JSON (what "
                   "summary.json holds as verdict)")
    s.set_defaults(func=cmd_verdict)

    s = sub.add_parser("report", formatter_class=fmt, epilog=EPILOG,
                       help="write the HTML + PDF report of a run",
                       description="Write report.html (self-contained, inline SVG) and "
                                   "report.pdf for a run directory; re-evaluates the defaults "
                                   "and the best parameters once each.")
    s.add_argument("run_dir", metavar="RUN", help="the run directory (runs/<name>)")
    s.add_argument("--out", metavar="DIR", help="output directory (default <run>/report/)")
    s.set_defaults(func=cmd_report)

    s = sub.add_parser("bode", formatter_class=fmt, epilog=EPILOG,
                       help="OMCT-style frequency tests of a parameter set",
                       description="Gain and phase of the ten OMCT-style tests at the twelve "
                                   "OMCT frequencies, from the linear model (default) or "
                                   "through the FMUs (--fmu), against ranges (default: the "
                                   "shipped APPROXIMATE set, not the ICAO 9625 envelopes).")
    s.add_argument("--config", metavar="C", help="config TOML: washout/platform FMUs, head "
                   "offset, fixed values")
    s.add_argument("--run", metavar="RUN_DIR", help="use a finished run's best parameters")
    s.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="a washout parameter value (repeatable)")
    s.add_argument("--criteria", metavar="TOML",
                   help="ranges file (default: the run's or config's [frequency] criteria, "
                        "else the shipped approximate set)")
    s.add_argument("--tests", nargs="+", metavar="TEST",
                   help="only these tests (ids such as surge sway, or numbers 1-10)")
    s.add_argument("--fmu", action="store_true",
                   help="sinusoidal runs through the washout and platform FMUs (slower)")
    s.add_argument("--plot", metavar="FILE", help="save the Bode plot (.svg, .png or .pdf)")
    s.set_defaults(func=cmd_bode)

    s = sub.add_parser("inspect", formatter_class=fmt, epilog=EPILOG,
                       help="what an FMU offers; does it fulfil the platform contract",
                       description="Print an FMU's inputs, outputs and parameters and check it "
                                   "against the platform contract (exit 1 if it does not "
                                   "fulfil it): names, causality and units (read through the "
                                   "FMU's UnitDefinitions), then, in an isolated worker, "
                                   "load, instantiate and step it: at rest the pose stays at "
                                   "neutral, a 5 mm / 0.5 deg step on each DoF answers on "
                                   "that DoF with the right sign and no cross-talk (a crash, "
                                   "a hang or a binary that does not load fails). A washout "
                                   "FMU is described as one, with its "
                                   "tunable parameters. --template writes a mapping TOML "
                                   "skeleton for a vendor's platform FMU: names and units "
                                   "filled in where they match, CHECK comments where a "
                                   "person must decide (axes, signs).")
    s.add_argument("fmu", metavar="FMU", help="the .fmu file")
    s.add_argument("--mapping", metavar="TOML", help="vendor mapping TOML (names, units)")
    s.add_argument("--template", action="store_true", help="write a mapping skeleton "
                   "(to --out, default ./<FMU>_mapping.toml)")
    s.add_argument("--out", metavar="TOML", help="where --template writes")
    s.add_argument("--force", action="store_true", help="replace an existing --out")
    s.add_argument("--timeout", type=float, metavar="S", help="limit of the stepping run "
                   "in the isolated worker (default 10 s; a hung FMU costs this)")
    s.set_defaults(func=cmd_inspect)

    s = sub.add_parser("compare", formatter_class=fmt, epilog=EPILOG,
                       help="compare parameter sets side by side (HTML + PDF page)",
                       description="Evaluate each SET (a run directory: its best set; a "
                                   "parameter file .toml/.json; or 'defaults') on the same "
                                   "traces, washout, platform and fitness (--config's, else "
                                   "the first run's, else the defaults), print a table of "
                                   "fitness, workspace figures and indicators, and write "
                                   "compare.html and compare.pdf with overlay plots.")
    s.add_argument("sets", nargs="+", metavar="SET", help="a run, a parameter file or "
                   "'defaults'")
    s.add_argument("--trace", nargs="+", metavar="T", help="trace files (default: every "
                   "trace of the config or the first run, tuning then validation, each "
                   "labelled, with the tuning traces' combination)")
    s.add_argument("--label", metavar="NAME", help="only the config's or run's trace of "
                   "that label")
    s.add_argument("--config", metavar="C", help="a tuning config TOML for the setup")
    s.add_argument("--out", metavar="DIR", help="page directory (default ./compare)")
    s.add_argument("--force", action="store_true", help="write into a non-empty --out")
    s.set_defaults(func=cmd_compare)

    s = sub.add_parser("sensitivity", formatter_class=fmt, epilog=EPILOG,
                       help="which washout parameters matter (global screening)",
                       description="Screen the washout's tunable parameters for CONFIG's "
                                   "trace, platform and fitness before choosing the free "
                                   "ones: SALib's Morris method (r (D+1) evaluations) or "
                                   "Sobol' indices (N (D+2)), through the config's executor, "
                                   "recorded like a run (<output_dir>/<name>/<method>/). "
                                   "Prints the ranking and a suggested [search] free list; "
                                   "writes sensitivity.html and .pdf (default "
                                   "<output_dir>/<name>/report/). Parameters the config fixes with "
                                   "[search] values are not screened.")
    s.add_argument("config", metavar="CONFIG", help="a tuning config TOML")
    s.add_argument("--method", default="morris", metavar="M", help="morris (default) or sobol")
    s.add_argument("--output", default="fidelity", metavar="Y", help="what is screened: "
                   "fidelity (the indicators' combination, default) or fitness (with the "
                   "OMCT and workspace terms)")
    s.add_argument("--trajectories", type=int, default=10, metavar="R",
                   help="Morris trajectories (default 10)")
    s.add_argument("--levels", type=int, default=4, metavar="P",
                   help="Morris grid levels, even (default 4)")
    s.add_argument("--samples", type=int, default=64, metavar="N",
                   help="Sobol' base samples, a power of 2 (default 64)")
    s.add_argument("--parameters", nargs="+", metavar="NAME",
                   help="screen only these (default: every tunable parameter not fixed)")
    s.add_argument("--name", metavar="N", help="record name (default <config name>-"
                   "sensitivity)")
    s.add_argument("--out", metavar="DIR",
                   help="page directory (default <output_dir>/<name>/report/)")
    s.add_argument("--workers", type=int, metavar="N", help="worker processes")
    s.add_argument("--executor", choices=("serial", "process", "dask"),
                   help="override the config's executor")
    s.add_argument("--force", action="store_true", help="write into a non-empty --out")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_sensitivity)

    s = sub.add_parser("trace", formatter_class=fmt, epilog=EPILOG,
                       help="read a recorded trace (JSBSim, X-Plane, any CSV): summary, plot",
                       description="Read a trace: the project's CSV/Parquet, JSBSim's CSV "
                                   "output or X-Plane's Data.txt (detected from the header), "
                                   "or any CSV with --mapping (columns, units, axes, "
                                   "gravity: docs/traces.md). Prints duration, rate, ranges "
                                   "per channel, a gravity check, the largest steps and "
                                   "whether it starts mid-manoeuvre; --plot draws it, --out "
                                   "writes it in the project's format (after --fade-in).")
    s.add_argument("file", metavar="FILE", help="the recorded trace")
    s.add_argument("--format", choices=("native", "csv", "jsbsim", "xplane"),
                   help="the file's format (default: the mapping's, else detected)")
    s.add_argument("--mapping", metavar="TOML", help="import mapping: [source] format, axes, "
                   "gravity; [columns] column, unit, scale per channel")
    s.add_argument("--fade-in", type=float, default=0.0, metavar="S",
                   help="fade the motion in from rest over S seconds (a trace that starts "
                   "mid-manoeuvre)")
    s.add_argument("--prepend", action="store_true", help="with --fade-in: add S seconds "
                   "of lead-in before the trace instead of blending its first S seconds")
    s.add_argument("--plot", metavar="FILE", help="save the plot (.png, .svg or .pdf)")
    s.add_argument("--out", metavar="FILE", help="write the trace in the project's format "
                   "(.csv or .parquet)")
    s.add_argument("--force", action="store_true", help="replace existing --plot/--out files")
    s.set_defaults(func=cmd_trace)

    s = sub.add_parser("demo", formatter_class=fmt, epilog=EPILOG,
                       help="build, tune configs/demo.toml, write the report",
                       description="Build the FMUs if missing, tune configs/demo.toml as a "
                                   "fresh run demo-YYYYmmdd-HHMMSS (runs/) and write its "
                                   "report into the run folder (<run>/report/).")
    s.add_argument("--no-progress", action="store_true", help="no progress bars")
    s.set_defaults(func=cmd_demo)
    return p


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    print(f"mcatune: warning: {one_line(str(message))}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version (0) and usage errors (2)
        code = int(exc.code or 0)
        given = list(sys.argv[1:] if argv is None else argv)
        if code == 2 and given[:1] == ["verdict"]:
            return VERDICT_NONE  # 2 is "red" there
        return code
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        try:
            return int(args.func(args))
        except KeyboardInterrupt:
            hint = ("; run the same command again to resume"
                    if args.command in ("tune", "demo", "continue") else "")
            print(f"mcatune: interrupted{hint}", file=sys.stderr)
            return 130
        except McatuneError as exc:
            print(f"mcatune: error: {one_line(str(exc))}", file=sys.stderr)
            return 2
        except OSError as exc:
            print(f"mcatune: error: {one_line(str(exc))}", file=sys.stderr)
            return 2


if __name__ == "__main__":
    sys.exit(main())
