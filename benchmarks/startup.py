"""Benchmark: start-up, the process pool and the demo, as a user runs them (issue 26, goals
2, 3 and 4).

Whole commands in fresh processes, with none of the native-thread variables
(``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``, ...) in their environment:

- **tune, serial**: ``mcatune tune benchmarks/problems/demo_cmaes150.toml --no-report
  --no-progress`` (the demo's config with CMA-ES alone, 150 evaluations, the serial
  executor); goal: at most 2.5 s of wall time (median).
- **tune, pool**: the same command with ``--executor process --workers 2``; goal: serial
  wall / pool wall at least 1.6, the ratio taken pair by pair (the two run in turn,
  serial, pool, serial, pool, ...) so that a drift of the machine's speed cancels.
- **demo**: ``mcatune demo --no-progress`` (build check, tuning, report); goal: at most
  15 s (median), with a green verdict and the tuned set's fidelity as good as before
  (about 1.054 against the washout defaults' 1.119).
- **imports**: the serial command once under ``python -X importtime``: the coordinator's
  import time in all and its costliest top-level packages; and once under cProfile: the
  wall time of its phases (imports, the run's checks, the tuning, the verdict).

Each command's wall time, its CPU time (user + system of the process and its workers,
``resource.getrusage(RUSAGE_CHILDREN)``), the best fitness it printed and the machine's
load average are recorded; every figure is printed against its goal and written to
``benchmarks/results/startup.json`` (or ``--out``). The runs go to ``runs/startup/``
(``runs/`` for the demo) and are removed afterwards.

Run from the repository root: ``.venv/bin/python benchmarks/startup.py [--repeats 5]
[--demo-repeats 3] [--no-demo]``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import platform
import re
import resource
import shutil
import statistics
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "benchmarks" / "problems" / "demo_cmaes150.toml"
RESULTS = ROOT / "benchmarks" / "results" / "startup.json"
MCATUNE = Path(sys.executable).parent / "mcatune"
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
NOT_A_USERS = (*THREAD_VARIABLES, "PYTHONDONTWRITEBYTECODE")
"""Variables a development shell may export and a user's does not: the native thread
pools' sizes, and ``PYTHONDONTWRITEBYTECODE`` (with it, every module edited since its
``.pyc`` was written is compiled again at each start: 0.1 s of CPU for ``import
mcatune.api.runs`` alone, measured with a few modules edited)."""
GOALS = {"tune_serial_wall_s": 2.5, "pool_speedup": 1.6, "demo_wall_s": 15.0}


def user_environment() -> dict[str, str]:
    """This process's environment without :data:`NOT_A_USERS`."""
    return {k: v for k, v in os.environ.items() if k not in NOT_A_USERS}


def timed(cmd: list[str]) -> dict[str, Any]:
    """Run ``cmd`` as a user does; its wall and CPU time (the process and its children)
    and what it printed. A failed command ends the benchmark with its stderr."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=user_environment(), capture_output=True, text=True,
                          cwd=ROOT)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({proc.returncode}): {proc.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"wall_s": wall, "cpu_s": cpu, "stdout": proc.stdout, "stderr": proc.stderr,
            "load_average": os.getloadavg()[0]}


def best_fitness(stdout: str) -> float | None:
    match = re.search(r"best fitness ([0-9.eE+-]+)", stdout)
    return float(match.group(1)) if match else None


def tune_command(name: str, pool: bool) -> list[str]:
    cmd = [str(MCATUNE), "tune", str(CONFIG), "--name", name, "--no-report",
           "--no-progress"]
    return cmd + (["--executor", "process", "--workers", "2"] if pool else [])


def import_profile(name: str, top: int = 12) -> dict[str, Any]:
    """The serial command once under ``-X importtime``: the coordinator's total import
    time and its costliest top-level imports (cumulative, microseconds -> seconds)."""
    cmd = [sys.executable, "-X", "importtime", "-m", "mcatune.cli",
           *tune_command(name, pool=False)[1:]]
    out = timed(cmd)
    rows = []
    for line in out["stderr"].splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \| (\s*)(\S+)", line)
        if m:
            rows.append((int(m.group(2)) / 1e6, len(m.group(3)) // 2, m.group(4)))
    roots = [(s, mod) for s, depth, mod in rows if depth == 0]
    total = sum(s for s, _ in roots)
    # a package's first import, wherever it happened: its whole subtree
    packages = {mod: s for s, _, mod in rows if "." not in mod and mod != "mcatune"}
    return {"total_s": total, "wall_s": out["wall_s"],
            "top": sorted(([m, round(s, 3)] for s, m in roots), key=lambda r: -r[1])[:top],
            "by_package": dict(sorted(((k, round(v, 3)) for k, v in packages.items()),
                                      key=lambda kv: -kv[1])[:top])}


SPLIT = """\
import importlib.abc, importlib.util, os, resource, sys, time
T0 = time.perf_counter()
WRAP = {"mcatune.runs.run": ("Run.check", "Run.execute", "Run.refresh_verdict"),
        "mcatune.runs.re_evaluation": ("re_evaluate",),
        "mcatune.fmu.processes": ("WorkerPool.run",)}
LOG = []
def wrap(owner, attr, label):
    f = getattr(owner, attr)
    def timed(*args, **kwargs):
        t = time.perf_counter()
        try:
            return f(*args, **kwargs)
        finally:
            LOG.append((t - T0, time.perf_counter() - t, label))
    setattr(owner, attr, timed)
class Hook(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name not in WRAP:
            return None
        sys.meta_path.remove(self)
        try:
            spec = importlib.util.find_spec(name)
        finally:
            sys.meta_path.insert(0, self)
        load = spec.loader.exec_module
        def exec_module(module):
            load(module)
            for dotted in WRAP[name]:
                *outer, attr = dotted.split(".")
                owner = module
                for part in outer:
                    owner = getattr(owner, part)
                wrap(owner, attr, dotted)
        spec.loader.exec_module = exec_module
        return spec
sys.meta_path.insert(0, Hook())
end = os._exit
def report(code):
    me, children = (resource.getrusage(w) for w in (resource.RUSAGE_SELF,
                                                    resource.RUSAGE_CHILDREN))
    out = [f"benchmark-cpu {me.ru_utime + me.ru_stime} "
           f"{children.ru_utime + children.ru_stime}"]
    out += [f"benchmark-phase {t} {d} {label}" for t, d, label in LOG]
    out.append(f"benchmark-end {time.perf_counter() - T0}")
    sys.stderr.write("\\n" + "\\n".join(out) + "\\n")
    sys.stderr.flush()
    end(code)
os._exit = report
sys.argv[0] = "mcatune"
from mcatune.cli import run
run()
"""
"""The console command (``mcatune.cli.run``) with two additions for the benchmark: the
start and the wall time of a few calls (wrapped as their modules are imported: the run's
check, its execution and verdict, the final re-runs, each batch a pool runs), and, at its
last step (``os._exit`` after the workers are reaped), the CPU time of the process itself
and of its reaped children (the workers), printed to stderr. No profiler: the command runs
at its own speed."""


def timeline(phases: list[tuple[float, float, str]], end_s: float) -> dict[str, float]:
    """The wall time of the command's parts from :data:`SPLIT`'s calls (seconds; the
    process's own start, before the script's first line, is not in them)."""
    def first(label: str) -> tuple[float, float]:
        return next((t, d) for t, d, name in phases if name == label)

    check, execute = first("Run.check"), first("Run.execute")
    rerun, verdict = first("re_evaluate"), first("Run.refresh_verdict")
    batches = [(t, d) for t, d, name in phases
               if name == "WorkerPool.run" and execute[0] <= t < rerun[0]]
    in_batches = sum(d for _, d in batches)
    last_end = batches[-1][0] + batches[-1][1]
    return {
        "imports and config, to Run.check": check[0],
        "Run.check (the optimizers' check, the FMUs' load sent)": check[1],
        "to the first batch (the run's folder, records, the loads waited for)":
            batches[0][0] - (check[0] + check[1]),
        f"the {len(batches)} batches (WorkerPool.run)": in_batches,
        "between the batches (ask, tell, the record's state)":
            last_end - batches[0][0] - in_batches,
        "to the final re-runs": rerun[0] - last_end,
        "the final re-runs (defaults, tuned set, baseline)": rerun[1],
        "to the verdict (the summary)": verdict[0] - (rerun[0] + rerun[1]),
        "the verdict (Run.refresh_verdict)": verdict[1],
        "after the verdict (the workers' stop waited for, the end)":
            end_s - (verdict[0] + verdict[1]),
    }


def cpu_split(name: str, pool: bool) -> dict[str, Any]:
    """One tune command run as :data:`SPLIT` does: the CPU time of the coordinator and of
    its workers apart, the :func:`timeline` of its parts, and from its record the workers'
    busy time (the evaluations' own wall time, summed) against the tuning's wall time
    (``state.json``'s ``elapsed_s``) times the workers: how much of the tuning the workers
    spent evaluating."""
    out = timed([sys.executable, "-c", SPLIT, *tune_command(name, pool)[1:]])
    found: dict[str, Any] = {"wall_s": out["wall_s"], "load_average": out["load_average"]}
    match = re.search(r"^benchmark-cpu (\S+) (\S+)$", out["stderr"], re.MULTILINE)
    if match:
        found["coordinator_cpu_s"] = float(match.group(1))
        found["workers_cpu_s"] = float(match.group(2))
    phases = [(float(t), float(d), label) for t, d, label in
              re.findall(r"^benchmark-phase (\S+) (\S+) (\S+)$", out["stderr"], re.MULTILINE)]
    ended = re.search(r"^benchmark-end (\S+)$", out["stderr"], re.MULTILINE)
    try:
        found["timeline_s"] = timeline(phases, float(ended.group(1)) if ended else math.nan)
        found["timeline_s"]["the interpreter's start (outside the script)"] = (
            out["wall_s"] - float(ended.group(1)) if ended else math.nan)
    except (StopIteration, IndexError):
        pass  # a call not made (another code state): no timeline
    record = ROOT / "runs" / "startup" / name / "cmaes"
    try:
        state = json.loads((record / "state.json").read_text())
        with (record / "evaluations.csv").open() as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, ValueError):
        return found
    busy = sum(float(r["wall_time_s"]) for r in rows if r["wall_time_s"])
    workers = 2 if pool else 1
    found.update(tuning_wall_s=float(state["elapsed_s"]), evaluations_busy_s=busy,
                 evaluations=len(rows),
                 worker_utilisation=busy / (workers * float(state["elapsed_s"])))
    return found


PHASES = {
    "imports before the run (mcatune.api.runs)": ("api/runs.py", "<module>"),
    "Run.check (config, traces, cma, the FMUs' load)": ("runs/run.py", "check"),
    "tuning (the optimizer's batches)": ("tuning/optimizers/base.py", "minimize"),
    "final re-runs (defaults, tuned set, baseline)": ("runs/re_evaluation.py", "re_evaluate"),
    "verdict (runs.results.collect)": ("runs/results.py", "collect"),
    "  its re-evaluation (none: the re-runs taken)": ("runs/results.py", "_re_evaluate"),
    "  its OMCT tests (mcatune.frequency)": ("runs/results.py", "_omct"),
    "  its lines (runs.verdict.verdict)": ("runs/verdict.py", "verdict"),
    "the command (mcatune.cli.main)": ("mcatune/cli.py", "main"),
}
"""Phases of the serial command: (file ending, function) whose cumulative time cProfile
gives."""


def phase_profile(name: str) -> dict[str, float]:
    """The serial command once under cProfile: the wall time of each of :data:`PHASES`
    (cumulative, the profiler's own cost included: read them as shares)."""
    import pstats
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        stats_file = Path(tmp) / "tune.prof"
        # main(), not the console command's run(): that ends the process before cProfile
        # writes its file
        script = Path(tmp) / "mcatune_main.py"
        script.write_text("import sys\nfrom mcatune.cli import main\n"
                          "raise SystemExit(main(sys.argv[1:]))\n")
        cmd = [sys.executable, "-m", "cProfile", "-o", str(stats_file), str(script),
               *tune_command(name, pool=False)[1:]]
        out = timed(cmd)
        stats = pstats.Stats(str(stats_file)).stats  # type: ignore[attr-defined]
    found = {"command (wall, profiled)": out["wall_s"]}
    for label, (ending, function) in PHASES.items():
        found[label] = sum(v[3] for (file, _, fn), v in stats.items()
                           if file.endswith(ending) and fn == function)
    # the interpreter's start, the module-level imports of mcatune.cli, the exit (atexit,
    # the workers' stop, the interpreter's teardown, which the console command skips:
    # cli.run): what the profile of main() does not hold
    found["outside main (start, cli imports, exit)"] = (
        out["wall_s"] - found["the command (mcatune.cli.main)"])
    return found


def demo_facts(stdout: str) -> dict[str, Any]:
    """The demo run's verdict, its tuned fitness and the defaults' (from its summary)."""
    match = re.search(r"^run:\s+(\S+)", stdout, re.MULTILINE)
    if not match:
        return {}
    run_dir = Path(match.group(1))
    summary = json.loads((run_dir / "summary.json").read_text())
    tuning = summary.get("per_trace", {}).get("tuning", {})
    shares = re.search(r"^time:\s+[0-9.]+ s \(tuning ([0-9.]+) s, report ([0-9.]+) s\)",
                       stdout, re.MULTILINE)
    return {"run": str(run_dir), "verdict": (summary.get("verdict") or {}).get("level"),
            "tuning_s": float(shares.group(1)) if shares else None,
            "report_s": float(shares.group(2)) if shares else None,
            "best_fitness": summary.get("best_fitness"),
            "best_fidelity": summary.get("best_fidelity"),
            "defaults_fitness": tuning.get("defaults", {}).get("fitness"),
            "defaults_fidelity": tuning.get("defaults", {}).get("fidelity")}


def median(values: list[float]) -> float:
    return float(statistics.median(values))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="runs of each tune command")
    ap.add_argument("--demo-repeats", type=int, default=3, help="runs of mcatune demo")
    ap.add_argument("--no-demo", action="store_true", help="leave the demo out")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()
    demo = tomllib.loads((ROOT / "configs" / "demo.toml").read_text())
    mine = tomllib.loads(CONFIG.read_text())
    if mine["search"] != demo["search"] or mine["fitness"] != demo["fitness"]:
        print(f"note: {CONFIG.name}'s [search] or [fitness] differs from configs/demo.toml's")
    out_dir = ROOT / "runs" / "startup"
    tag = f"bench{os.getpid()}"
    made: list[Path] = []
    load_start = os.getloadavg()[0]

    timed(tune_command(f"{tag}-warm", pool=False))  # a warm-up: FMUs built, files cached
    made.append(out_dir / f"{tag}-warm")
    serial, pool, ratios = [], [], []
    for i in range(args.repeats):
        s = timed(tune_command(f"{tag}-s{i}", pool=False))
        p = timed(tune_command(f"{tag}-p{i}", pool=True))
        made += [out_dir / f"{tag}-s{i}", out_dir / f"{tag}-p{i}"]
        serial.append(s)
        pool.append(p)
        ratios.append(s["wall_s"] / p["wall_s"])
        print(f"  pair {i + 1}: serial {s['wall_s']:.2f} s, pool {p['wall_s']:.2f} s, "
              f"ratio {ratios[-1]:.2f} (load {s['load_average']:.1f})", flush=True)
    imports = import_profile(f"{tag}-imports")
    phases = phase_profile(f"{tag}-phases")
    split = {"serial": cpu_split(f"{tag}-cs", pool=False),
             "pool": cpu_split(f"{tag}-cp", pool=True)}
    made += [out_dir / f"{tag}-{x}" for x in ("imports", "phases", "cs", "cp")]
    fitness = {best_fitness(r["stdout"]) for r in serial + pool}

    demos = []
    if not args.no_demo:
        for i in range(args.demo_repeats):
            d = timed([str(MCATUNE), "demo", "--no-progress"])
            facts = demo_facts(d["stdout"])
            if facts.get("run"):
                made.append(Path(facts["run"]))
            demos.append({"wall_s": d["wall_s"], "cpu_s": d["cpu_s"],
                          "load_average": d["load_average"], **facts})
            print(f"  demo {i + 1}: {d['wall_s']:.1f} s (tuning {facts.get('tuning_s')} s, "
                  f"report {facts.get('report_s')} s), verdict {facts.get('verdict')}, "
                  f"fitness {facts.get('best_fitness')}", flush=True)
    for path in made:
        shutil.rmtree(path, ignore_errors=True)

    figures = {
        "tune_serial_wall_s": median([r["wall_s"] for r in serial]),
        "tune_serial_cpu_s": median([r["cpu_s"] for r in serial]),
        "tune_pool_wall_s": median([r["wall_s"] for r in pool]),
        "tune_pool_cpu_s": median([r["cpu_s"] for r in pool]),
        "pool_speedup": median(ratios),
        "coordinator_imports_s": imports["total_s"],
    }
    if demos:
        figures["demo_wall_s"] = median([d["wall_s"] for d in demos])
        figures["demo_cpu_s"] = median([d["cpu_s"] for d in demos])
    result = {
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "load_average_start": load_start, "load_average_end": os.getloadavg()[0]},
        "commands": {"tune_serial": " ".join(tune_command("NAME", False)[1:]),
                     "tune_pool": " ".join(tune_command("NAME", True)[1:]),
                     "demo": "mcatune demo --no-progress"},
        "goals": GOALS, "figures": figures,
        "runs": {"serial_wall_s": [r["wall_s"] for r in serial],
                 "pool_wall_s": [r["wall_s"] for r in pool], "ratios": ratios,
                 "serial_cpu_s": [r["cpu_s"] for r in serial],
                 "pool_cpu_s": [r["cpu_s"] for r in pool],
                 "load_average": [r["load_average"] for r in serial + pool]},
        "best_fitness": sorted(f for f in fitness if f is not None),
        "imports": imports, "phases": phases, "cpu_split": split, "demo": demos,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")

    print(f"load average {load_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the end; "
          f"{args.repeats} pairs, medians")
    rows = [("tune, serial (wall)", figures["tune_serial_wall_s"], "s", "<=",
             GOALS["tune_serial_wall_s"]),
            ("tune, pool of 2 (wall)", figures["tune_pool_wall_s"], "s", None, None),
            ("pool speed-up (serial / pool, pair by pair)", figures["pool_speedup"], "x",
             ">=", GOALS["pool_speedup"])]
    if demos:
        rows.append(("mcatune demo (wall)", figures["demo_wall_s"], "s", "<=",
                     GOALS["demo_wall_s"]))
    for label, value, unit, op, goal in rows:
        verdict = "" if goal is None else (
            "  met" if (value <= goal if op == "<=" else value >= goal) else "  NOT met")
        target = "" if goal is None else f"  (goal {op} {goal:g} {unit})"
        print(f"{label:<46} {value:7.2f} {unit}{target}{verdict}")
    print(f"CPU time: serial {figures['tune_serial_cpu_s']:.2f} s, pool "
          f"{figures['tune_pool_cpu_s']:.2f} s; coordinator imports "
          f"{imports['total_s']:.2f} s (-X importtime; top: "
          + ", ".join(f"{m} {s:.2f}" for m, s in list(imports["by_package"].items())[:5])
          + ")")
    for kind, got in split.items():
        if "coordinator_cpu_s" in got and "worker_utilisation" in got:
            print(f"one {kind} run: CPU coordinator {got['coordinator_cpu_s']:.2f} s, workers "
                  f"{got['workers_cpu_s']:.2f} s; the tuning {got['tuning_wall_s']:.2f} s wall, "
                  f"the workers evaluating {100 * got['worker_utilisation']:.0f} % of it "
                  f"({got['evaluations']} evaluations, {got['evaluations_busy_s']:.2f} s)")
        for label, seconds in got.get("timeline_s", {}).items():
            print(f"    {label:<70} {seconds:6.3f} s")
    print("phases of the serial command (cProfile, cumulative wall):")
    for label, seconds in phases.items():
        print(f"  {label:<50} {seconds:6.2f} s")
    print(f"best fitness of every tune run: {result['best_fitness']}")
    for d in demos:
        print(f"demo: verdict {d.get('verdict')}, fitness {d.get('best_fitness')} "
              f"(defaults {d.get('defaults_fitness')})")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
