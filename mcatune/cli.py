"""The ``mcatune`` command: a thin argparse layer over the Python API.

Exit codes: 0 success; 1 ``inspect`` found the FMU does not fulfil the platform contract;
2 bad input or a failed evaluation (any :class:`~mcatune.errors.McatuneError`, e.g. a
``simulate`` whose FMU crashed or hung, printed as one line ``mcatune: error: <message>``,
and argparse usage errors); 130 interrupted. ``verdict`` has its own, for a CI gate: 0
green, 1 amber, 2 red, 3 no verdict (a missing or unfinished run, bad usage).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from mcatune.build_hash import DEFAULT_FMU_DIR
from mcatune.errors import ConfigError, McatuneError
from mcatune.models import PROJECT_MODELS
from mcatune.version import VersionAction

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
# Each command calls one function of the API and prints what it returns. The API module
# is imported inside the command, so that `mcatune --help` (0.03 s of CPU for this module
# and its parser) imports none of them: the figure beside each import is its CPU time,
# measured with resource.getrusage around the import in a fresh process.


def cmd_build(args: argparse.Namespace) -> int:
    from mcatune.api.building import build_fmus  # lazy: 0.5 s (casadi, scipy)

    for built in build_fmus(args.models, force=args.force, out_dir=args.out_dir,
                            modelica_dir=args.modelica):
        state = f"built in {built.seconds:.1f} s" if built.built else "up to date"
        print(f"{built.model}: {built.path} ({state})")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from mcatune.api.simulation import simulate  # lazy: 1.7 s (pandas, fmpy, matplotlib)

    sets = parse_sets(args.set)
    sim = simulate(args.params, args.trace, config=args.config, run=args.run,
                   optimizer=args.optimizer, values=sets, label=args.label,
                   washout=args.washout, platform=args.platform, mapping=args.mapping,
                   timeout_s=args.timeout, out=args.out, plot=args.plot, force=args.force)
    several = len(sim.traces) > 1
    facts = []
    if args.run:
        facts.append(f"parameters: run {Path(args.run).name}, best of "
                     f"{args.optimizer or 'all optimizers'}")
    if sets:
        facts.append("set: " + ", ".join(f"{k}={v:g}" for k, v in sets.items()))
    if several:
        print(f"washout {sim.washout_fmu.name}; platform {sim.platform_fmu.name}; "
              f"{len(sim.traces)} traces: " + ", ".join(f"{t.label} ({t.role})"
                                                        for t in sim.traces))
        for fact in facts:
            print(fact)
    for t in sim.traces:
        res, one = t.evaluation.raw, t.setup
        if several:
            print(f"\n== trace {t.label} ({t.role}, weight {t.weight:g}): {t.trace_path}")
        else:
            print(f"trace {t.trace_path}; washout {Path(one.washout_fmu).name}; "
                  f"platform {Path(one.platform_fmu).name}")
            for fact in facts:
                print(fact)
        print(res.indicators.to_string(float_format=lambda v: f"{v:.4f}"))
        print(f"fitness {res.fitness:.6g}  ({one.fitness.mode} over "
              f"{', '.join(one.fitness.metrics)} x {', '.join(one.fitness.dofs)})")
        if res.stroke_fraction.size:
            print(f"peak stroke used {res.peak_stroke_fraction:.3g}; time at a limit (max "
                  f"over actuators) {float(res.limit_time_s.max()):.3g} s")
        if res.unproduced_dofs:
            print(f"not produced by the platform: {', '.join(res.unproduced_dofs)}")
        if t.out is not None:
            print(f"wrote {t.out}/signals.csv, indicators.csv, result.json")
        if t.plot is not None:
            print(f"plot: {t.plot}")
    c = sim.combined
    if c is not None:
        print(f"\ntuning traces combined ({c.aggregate} of {c.n_traces}): fidelity "
              f"{c.fidelity:.6g}, fitness {c.fitness:.6g}; time at a limit (summed) "
              f"{c.limit_time_s:.3g} s")
    if sim.recorded_fitness is not None:
        same = "the same" if sim.fitness == sim.recorded_fitness else \
            f"{sim.recorded_fitness:.6g}"
        print(f"recorded by the run ({sim.recorded_optimizer}): {same}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from mcatune.api.delivery import export  # lazy: 1.3 s (pandas, fmpy, matplotlib)

    done = export(args.run, args.format, args.out, optimizer=args.optimizer,
                  force=args.force, name=args.name)
    pset = done.parameter_set
    fit = f" (fitness {pset.fitness:.6g})" if pset.fitness is not None else ""
    print(f"{args.format}: {done.path}  from {pset.source}{fit}")
    return 0


def _check_name_option(name: str | None) -> None:
    """``--name`` is a plain run name (:func:`mcatune.runs.config.check_run_name`)."""
    if name is None:
        return
    from mcatune.runs.config import check_run_name, show  # lazy: 0.7 s (pandas, pydantic)

    try:
        check_run_name(name)
    except ValueError as exc:
        raise ConfigError(f"--name: expected {exc}, got {show(name)}") from None


def cmd_tune(args: argparse.Namespace) -> int:
    from mcatune.api.startup import prestart_for_config  # lazy: 0.1 s (numpy)

    # the run's workers first: they import and load while this process imports the rest
    prestart_for_config(args.config, args.executor, args.workers, args.scheduler)
    from mcatune.api.runs import tune, write_report  # lazy: 1.1 s (pandas, fmpy, scipy)

    _check_name_option(args.name)
    t0 = time.perf_counter()
    run = tune(args.config, progress=not args.no_progress, warm_start=args.warm_start,
               name=args.name, max_evaluations=args.max_evaluations, max_time_s=args.max_time,
               n_workers=args.workers, scheduler=args.scheduler, executor=args.executor,
               traces=[Path(t) for t in args.trace] if args.trace else None)
    best = run.best
    print(f"run {run.name}: best fitness {best.fitness:.6g} by {best.optimizer} "
          f"({time.perf_counter() - t0:.1f} s); {run.directory.resolve()}")
    free = run.config.free if run.config.free is not None else list(best.parameters)
    for name in free:
        print(f"  {name} = {best.parameters[name]:.6g}")
    _print_run_facts(run)
    if not args.no_report:
        # the data the verdict was computed from
        html, pdf = write_report(run, args.report_dir, chosen_by="--report-dir",
                                 progress=not args.no_progress)
        print(f"report: {html}\n        {pdf}")
    return 0


def _print_run_facts(run: Any) -> None:
    """The verdict's level (and where the run was warm-started from) in one line each."""
    summary = run.summary
    if summary is None:
        return
    if summary.warm_start:
        print(_warm_start_line(summary.warm_start))
    if summary.verdict is not None:
        print(f"verdict: {summary.verdict.level} (mcatune verdict {run.directory} for its "
              "lines)")
        for line in summary.verdict.lines:  # a violation [search] free cannot reach
            if line.get("key") == "reach":
                print(f"  {line['level']}: {one_line(line['text'])}")


def _warm_start_line(warm: dict[str, Any]) -> str:
    best = warm.get("best_fitness")
    fit = f", best fitness there {best:.6g}" if isinstance(best, float) else ""
    start = warm.get("start_values") or []
    rest = f"; at their start values: {', '.join(start)}" if start else ""
    return (f"warm start: {warm.get('sets')} set(s) of run {warm.get('source_name')} "
            f"({warm.get('source')}{fit}){rest}")


def cmd_continue(args: argparse.Namespace) -> int:
    from mcatune.api.runs import continue_run  # lazy: 1.1 s (pandas, fmpy, scipy)

    t0 = time.perf_counter()
    run = continue_run(args.run_dir, args.evaluations, progress=not args.no_progress,
                       report=False if args.no_report else None, executor=args.executor,
                       n_workers=args.workers)
    summary, entry = run.summary, run.continuations[-1]
    before = entry["before"]
    after = {n: int(o.get("n_evaluations", 0) or 0) for n, o in summary.optimizers.items()}
    counts = ", ".join(f"{n} {before['n_evaluations'].get(n, '?')} -> {after[n]}"
                       for n in after)
    was = before.get("best_fitness")
    was_text = f" (was {was:.6g})" if isinstance(was, float) else ""
    print(f"run {run.name}: continued by {entry['evaluations']} evaluations per optimizer "
          f"({counts}; {time.perf_counter() - t0:.1f} s); best fitness "
          f"{summary.best_fitness:.6g}{was_text} by {summary.best_optimizer}; "
          f"{run.directory}")
    for n in after:
        if after[n] < int(entry["budgets"].get(n, after[n])):
            reasons = summary.optimizers[n].get("stop_reasons") or {}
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

    from mcatune.api.runs import open_run  # lazy: 1.1 s (pandas, fmpy, scipy)

    try:
        run = open_run(args.run_dir)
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
        summary = run.summary
        if summary.warm_start:
            print(_warm_start_line(summary.warm_start))
        continued = summary.continued
        if continued:
            print(f"continued {continued['count']} time(s), by "
                  f"{', '.join(str(k) for k in continued['evaluations'])} evaluations")
    return VERDICT_EXIT.get(level, VERDICT_NONE)


def cmd_report(args: argparse.Namespace) -> int:
    from mcatune.fmu.spares import prestart_workers  # lazy: 0.1 s (numpy)

    # the re-evaluation's worker first: it imports while this process imports the rest
    prestart_workers(1, ("mcatune.runs.results",))
    from mcatune.api.runs import write_report  # lazy: 1.1 s (pandas, fmpy, scipy)

    html, pdf = write_report(args.run_dir, args.out, chosen_by="--out",
                             progress=not args.no_progress)
    print(f"report: {html}\n        {pdf}")
    return 0


def cmd_bode(args: argparse.Namespace) -> int:
    from mcatune.api.frequency import bode  # lazy: 2.5 s (control, casadi, matplotlib)

    tests = [int(t) if t.isdigit() else t for t in args.tests] if args.tests else None
    result = bode(parse_sets(args.set), config=args.config, run=args.run,
                  criteria=args.criteria, tests=tests, fmu=args.fmu, plot=args.plot)
    print(result.text())
    if result.plot is not None:
        print(f"plot: {result.plot}")
    return 0


def cmd_inspect(args: argparse.Namespace) -> int:
    # lazy: 0.4 s (fmpy, pydantic)
    from mcatune.api.inspection import inspect, mapping_template

    if args.out and not args.template:
        raise ConfigError("--out needs --template")
    if args.template:
        out = mapping_template(args.fmu, args.out, force=args.force)
        print(f"mapping skeleton: {out}  (go through its CHECK comments, then run "
              f"`mcatune inspect {args.fmu} --mapping {out}`)")
        return 0
    found = inspect(args.fmu, args.mapping, timeout_s=args.timeout)
    print(found.text)
    return 0 if found.ok else 1


def cmd_compare(args: argparse.Namespace) -> int:
    from mcatune.api.delivery import compare  # lazy: 1.3 s (pandas, fmpy, matplotlib)

    page = compare(args.sets, args.trace, config=args.config, label=args.label,
                   out=args.out, force=args.force)
    print(page.text())
    print(f"page: {page.html}\n      {page.pdf}")
    return 0


def cmd_sensitivity(args: argparse.Namespace) -> int:
    from mcatune.api.delivery import sensitivity  # lazy: 1.3 s (pandas, fmpy, matplotlib)

    _check_name_option(args.name)
    page = sensitivity(args.config, args.method, output=args.output,
                       trajectories=args.trajectories, levels=args.levels,
                       samples=args.samples, parameters=args.parameters, name=args.name,
                       out=args.out, force=args.force, progress=not args.no_progress,
                       n_workers=args.workers, executor=args.executor)
    print(page.text())
    print(f"page: {page.html}\n      {page.pdf}")
    return 0


def cmd_trace(args: argparse.Namespace) -> int:
    from mcatune.api.traces import trace  # lazy: 0.4 s (numpy, pandas)

    print(trace(args.file, format=args.format, mapping=args.mapping, plot=args.plot,
                out=args.out, fade_in_s=args.fade_in, prepend=args.prepend, force=args.force))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from mcatune.api.startup import prestart_for_config  # lazy: 0.1 s (numpy)
    from mcatune.examples import config_path  # lazy: 0.05 s

    prestart_for_config(config_path("demo"))  # the demo's workers first, as for tune
    from mcatune.demo import run_demo  # lazy: 1.5 s (pandas, fmpy, casadi)

    run_demo(progress=not args.no_progress)
    return 0


def cmd_init(args: argparse.Namespace) -> int:
    from mcatune.examples import init  # lazy: 0.05 s; the other commands need none of it

    written = init(args.dir, args.example)
    for path in written:
        print(f"wrote {path}")
    print(f"next: mcatune tune {written[0]}  (runs go to {Path(args.dir) / 'runs'}/)")
    return 0


def cmd_completion(args: argparse.Namespace) -> int:
    import shtab  # only to print the script

    print(shtab.complete(build_parser(), args.shell))
    return 0


# --------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.RawDescriptionHelpFormatter
    p = argparse.ArgumentParser(
        prog="mcatune", formatter_class=fmt, epilog=EPILOG,
        description="Tune motion cueing (washout) algorithms by simulation: a vehicle trace "
                    "goes through a washout FMU and a platform FMU, the motion felt at the "
                    "head is scored against the vehicle's, optimizers search the washout's "
                    "parameters.")
    p.add_argument("--version", action=VersionAction, fmu_dir=DEFAULT_FMU_DIR)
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
                                   "values) or ssp (a run's tuned system: both FMUs, their "
                                   "wiring, the values; docs/delivery.md). An existing "
                                   "--out is kept unless --force.")
    s.add_argument("run", metavar="RUN", help="a run directory (runs/<name>), a parameter "
                   "file (.toml/.json) or 'defaults'")
    s.add_argument("--format", required=True, metavar="FORMAT",
                   help="json, csv, modelica, fmu or ssp")
    s.add_argument("--out", metavar="PATH", help="output file (default <run>/export/"
                   "<Washout>_<run>.json|.csv|.mo|.fmu|.ssp for a run; ./<Washout>_<label>."
                   "<suffix> for a parameter file or 'defaults')")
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
                       description="Write report.html (self-contained, inline PNG figures) and "
                                   "report.pdf for a run directory; re-evaluates the defaults "
                                   "and the best parameters once each.")
    s.add_argument("run_dir", metavar="RUN", help="the run directory (runs/<name>)")
    s.add_argument("--out", metavar="DIR", help="output directory (default <run>/report/)")
    s.add_argument("--no-progress", action="store_true",
                   help="no progress lines on stderr (report: figures 3/11, ...)")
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
    s.add_argument("--mapping", metavar="FILE", help="vendor mapping: TOML or SSP "
                   ".ssm/.ssv (names, units)")
    s.add_argument("--template", action="store_true", help="write a mapping skeleton "
                   "(to --out, default <FMU>_mapping.toml beside the FMU)")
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
    s.add_argument("--out", metavar="DIR", help="page directory (default: in the first "
                   "run's folder, <run>/compare-<the other sets>/; without a run, under "
                   "--config's output folder)")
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

    s = sub.add_parser("init", formatter_class=fmt, epilog=EPILOG,
                       help="write a starter config and its trace into a folder",
                       description="Write the bundled config EXAMPLE (default demo; "
                                   "mt.examples.available() lists them) and the files it "
                                   "names (its trace, a mapping) into DIR, made if missing, "
                                   "its paths made to work there (runs go to DIR/runs/). "
                                   "An existing file is never replaced: nothing is written.")
    s.add_argument("dir", metavar="DIR", help="the folder to write into")
    s.add_argument("--example", default="demo", metavar="NAME",
                   help="which bundled config (default demo)")
    s.set_defaults(func=cmd_init)

    s = sub.add_parser("completion", formatter_class=fmt, epilog=EPILOG,
                       help="print a shell completion script (bash, zsh, tcsh)",
                       description="Print the completion script of the mcatune command for "
                                   "SHELL (made by shtab from this parser). bash: "
                                   "`mcatune completion bash > ~/.local/share/bash-completion/"
                                   "completions/mcatune`; zsh: `mcatune completion zsh > "
                                   "\"${fpath[1]}/_mcatune\"`.")
    s.add_argument("shell", choices=("bash", "zsh", "tcsh"), help="the shell")
    s.set_defaults(func=cmd_completion)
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


def run() -> None:
    """The console command ``mcatune``: :func:`main`, then the process ends at once, its
    atexit work done, without the interpreter's teardown (0.3-1 s after pandas, scipy,
    casadi: :func:`mcatune.api.startup.end_process`)."""
    code = main()
    from mcatune.api.startup import end_process  # lazy: imported once main has returned

    end_process(code)


if __name__ == "__main__":
    run()
