"""Benchmark: time to quality of the optimizers on the lap (8, 12, 18 free genes) and on a
two-trace objective, and the quality levels of the issue's targets.

Problems: ``benchmarks/problems/*.toml`` (tuning configs; today's defaults, workspace
constraint on). Optimizer arms: ``ARMS`` (method and options as a config's ``[optimizer]``
gives them). Phases (``--phase``, default all in order):

- ``best``: long CMA-ES BIPOP runs per problem (``BEST_PLAN``);
  the best known fitness per problem is the lowest of these runs and of every arm's run,
  written with how it was found to ``benchmarks/results/best_known.json``.
- ``runs``: every arm on every problem with the seeds and caps of ``PLAN``, in
  this process's pool of ``--jobs`` workers (the evaluator in process, no executor): the
  best-so-far history of each run, deterministic per seed. The primary figure,
  *evaluations to quality*, comes from these histories. The optimizer's own CPU time (ask
  and tell) is recorded too.
- ``throughput``: ``mcatune tune`` as a user runs it (a fresh process, none of the
  native-thread variables exported, ``--executor process --workers 2``, no report), per
  problem and arm, ``--throughput-evaluations`` evaluations: evaluations per second of the
  tuning loop (the run's summary: the optimizer's ``n_evaluations / elapsed_s``) and the
  command's wall time. Evaluations to quality / loop rate = wall time to quality on 2 cores.
- ``check``: direct CLI runs with the budget of a median evaluations-to-quality of the
  18-gene lap targets, the loop's wall time against the converted figure.
- ``report``: quality levels, evaluations and wall time to each level (median, quartiles,
  runs that reached it), the targets, to ``benchmarks/results/time_to_quality.{json,md}``.
- ``auto`` (issue 26, goal 7; not in the default phases): GA, CMA-ES, TPE and DE with the
  options ``names = "auto"`` gives them on today's objective (``AUTO_PROBLEMS``: the demo's 4
  genes, the GT lap on the hexapod with 8 and 14 genes, each without and with
  ``[envelope]``; ``AUTO_PLAN``), appended to ``time_to_quality_auto_runs.jsonl`` as each
  ends, with the commit that ran (~20 min of CPU; ~1 h wall at a load of 8-11 on 2 cores).
  Run it in a copy of the tree (``git archive HEAD``, the FMUs copied, the commit in a
  ``COMMIT`` file) when others commit meanwhile.
- ``auto-report``: per problem and budget (150, 200, 300, 600) each optimizer's median best
  feasible fitness, its spread and the seeds that found a feasible set, and the rule's pick,
  to ``time_to_quality_auto.{json,md}`` and into docs/optimizers.md between its markers
  (tests/test_optimizers.py checks the rule against that table).
- ``evaluation-cpu``: CPU per evaluation of the auto problems in this tree (the runs' best
  sets; their fitness compared), appended to ``time_to_quality_evaluation_cpu.jsonl``.

Quality levels per problem: within 1 % of the best known fitness (``f <= 1.01 f_best``), and
the median (over the GA's seeds) of the paper's GA's best after 110 and after 1,111
evaluations (the paper's 500 s and 5,000 s budgets at its 4.5 s per evaluation,
``experiments/lap.toml``). The issue's targets: the GA-110 level of ``lap_p18`` in <= 1 s
and the GA-1111 level in <= 10 s wall on 2 cores.

Run from the repository root (heavy: ~1 h of CPU; run it niced):
``nice -n 5 .venv/bin/python benchmarks/time_to_quality.py [--phase runs] [--jobs 2]``.
Intermediate results: ``benchmarks/results/time_to_quality_runs.json``,
``time_to_quality_cli.json``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # the in-process runs: one thread each

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import multiprocessing as mp  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
PROBLEMS_DIR = ROOT / "benchmarks" / "problems"
RESULTS = ROOT / "benchmarks" / "results"
RUNS_FILE = RESULTS / "time_to_quality_runs.json"
CLI_FILE = RESULTS / "time_to_quality_cli.json"
BEST_FILE = RESULTS / "best_known.json"
PROBLEMS = ("lap_p8", "lap_p12", "lap_p18", "multi_aircraft")
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")
QUALITY_TOLERANCE = 0.01
SHORT_EVALUATIONS = 20
"""A CLI run this short is the start-up and the final re-runs: its CPU time, subtracted
from a longer run's, leaves the tuning loop's CPU time."""
GA_BUDGETS = (110, 1111)
TARGET_WALL_S = {"ga110": 1.0, "ga1111": 10.0}

ARMS: dict[str, tuple[str, dict[str, Any]]] = {
    "ga": ("ga", {}),
    "cmaes": ("cmaes", {}),
    "cmaes_bipop": ("cmaes", {"restarts": 9, "restart_strategy": "bipop",
                              "options": {"tolfun": 1e-4}}),
    "de": ("de", {}),
    "tpe": ("tpe", {}),
}
"""Arm name -> (method, options): the paper's GA (Table 7), CMA-ES (pycma defaults:
population 4 + 3 ln n, sigma0 a quarter of the range, from the box centre), CMA-ES with
BIPOP restarts (a run ends when its fitness range falls below 1e-4), DE/rand/1/bin
(population 15 n), Optuna's multivariate TPE (batches of 8)."""

PLAN: dict[str, tuple[int, int]] = {
    "lap_p18": (5, 1200), "lap_p8": (2, 400), "lap_p12": (2, 400), "multi_aircraft": (2, 400)}
"""Problem -> (seeds, evaluation cap) of the arms' runs: the 18-gene lap, the issue's target
problem, with 5 seeds and past the GA's 1,111 evaluations; the others with 2 seeds to 400
(the CPU here was shared with 7 other sessions, at a load average of 9-13 on 2 cores)."""
ARM_CAP = {"tpe": 600, "de": 600}
"""Arms whose runs stop earlier: TPE's own cost grows with the trials told (~20 ms per
trial at 1,500 in 18 dimensions), DE's population of 15 n is a few generations at 600."""
BEST_PLAN: dict[str, tuple[int, int]] = {
    "lap_p18": (2, 2500), "lap_p8": (1, 2000), "lap_p12": (1, 2000), "multi_aircraft": (1, 2000)}
"""Problem -> (seeds, evaluations) of the long runs for the best known fitness."""
RUN_TAGS: dict[str, Any] = {}
"""Added to every run's record (the auto phase: the commit of the code that ran)."""
PARTIAL_FILE = RESULTS / "time_to_quality_partial.jsonl"
"""Every finished run, appended as it ends (a long benchmark interrupted keeps its runs)."""

BEST_ARM = ("cmaes", {"restarts": 20, "restart_strategy": "bipop",
                      "options": {"tolfun": 1e-7}})
"""The long runs for the best known fitness."""


# --------------------------------------------------------------------------- in-process runs

_EVALUATOR: dict[str, Any] = {}


def _objective(problem: str) -> Any:
    """The problem's vector objective in this process (FMUs loaded once per process)."""
    if problem not in _EVALUATOR:
        from mcatune.runs.tune import prepare
        from mcatune.runs.tune_config import TuneConfig
        from mcatune.tuning.executors import VectorSpec

        cfg = TuneConfig.from_toml(PROBLEMS_DIR / f"{problem}.toml")
        setup, space = prepare(cfg)
        _EVALUATOR[problem] = (VectorSpec(setup, space, ("fitness",)).load(), space)
    return _EVALUATOR[problem]


def run_one(job: tuple[str, str, str, dict[str, Any], int, int]) -> dict[str, Any]:
    """One optimizer run: best-so-far history, best vector, optimizer CPU time per batch."""
    from mcatune.tuning.optimizers import Budget, make_optimizer, minimize

    problem, arm, method, options, seed, cap = job
    f_vec, space = _objective(problem)
    spent = {"objective_cpu_s": 0.0}
    batches: list[tuple[int, float]] = []
    c_start = time.process_time()

    def objective(X: np.ndarray) -> list[float]:
        c0 = time.process_time()
        out = [float(f_vec(x)["fitness"]) for x in X]
        spent["objective_cpu_s"] += time.process_time() - c0
        return out

    def callback(p: Any) -> None:
        total = time.process_time() - c_start
        batches.append((p.n_evaluations, total - spent["objective_cpu_s"]))

    opt = make_optimizer(method, space.lower, space.upper, seed=seed, **options)
    res = minimize(objective, opt, Budget(max_evaluations=cap), callback)
    info = {k: v for k, v in res.info.items() if k != "runs"}
    if "runs" in res.info:
        info["runs"] = [{k: r[k] for k in ("regime", "population_size", "evaluations")}
                        for r in res.info["runs"]]
    return {"problem": problem, "arm": arm, "method": method, "options": options,
            "seed": seed, "cap": cap, "n_evaluations": res.n_evaluations,
            "best_f": res.f, "best_x": dict(zip(space.names, map(float, res.x), strict=True)),
            "history": [[int(n), float(f)] for n, f in res.history],
            "objective_cpu_s": spent["objective_cpu_s"],
            "optimizer_cpu_s_at": [[n, round(c, 4)] for n, c in batches],
            "stop_reasons": {k: str(v) for k, v in res.stop_reasons.items()}, "info": info}


def _pool_map(jobs: list[Any], n_jobs: int) -> list[dict[str, Any]]:
    out = []
    t0 = time.perf_counter()
    PARTIAL_FILE.parent.mkdir(parents=True, exist_ok=True)
    with mp.get_context("spawn").Pool(n_jobs, maxtasksperchild=4) as pool, \
            PARTIAL_FILE.open("a") as partial:
        for i, r in enumerate(pool.imap_unordered(run_one, jobs), 1):
            r.update(RUN_TAGS)
            out.append(r)
            partial.write(json.dumps(r) + "\n")
            partial.flush()
            print(f"[{i}/{len(jobs)} {time.perf_counter() - t0:6.0f} s] {r['problem']:15s} "
                  f"{r['arm']:12s} seed {r['seed']}: best {r['best_f']:.6f} after "
                  f"{r['n_evaluations']}", flush=True)
    return out


def _load(path: Path) -> Any:
    return json.loads(path.read_text()) if path.exists() else None


def _write(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1) + "\n")


def best_jobs(problems: list[str]) -> list[tuple[str, str, str, dict[str, Any], int, int]]:
    method, options = BEST_ARM
    return [(p, "best_bipop", method, options, 100 + s, BEST_PLAN[p][1])
            for p in problems for s in range(BEST_PLAN[p][0])]


def run_jobs(problems: list[str], arms: list[str]
             ) -> list[tuple[str, str, str, dict[str, Any], int, int]]:
    return [(p, arm, *ARMS[arm], s, min(PLAN[p][1], ARM_CAP.get(arm, PLAN[p][1])))
            for p in problems for arm in arms for s in range(1, PLAN[p][0] + 1)]


def store_long_runs(runs: list[dict[str, Any]], problems: list[str]) -> None:
    old = _load(BEST_FILE) or {}
    old_runs = [r for r in old.get("long_runs", []) if r["problem"] not in problems]
    _write(BEST_FILE, {"long_runs": old_runs + [
        {k: r[k] for k in ("problem", "method", "options", "seed", "n_evaluations", "best_f",
                           "best_x", "history", "info")} for r in runs]})


def store_runs(new: list[dict[str, Any]]) -> None:
    old = (_load(RUNS_FILE) or {}).get("runs", [])
    keys = {(r["problem"], r["arm"], r["seed"]) for r in new}
    runs = [r for r in old if (r["problem"], r["arm"], r["seed"]) not in keys] + new
    _write(RUNS_FILE, {"plan": PLAN, "arm_cap": ARM_CAP,
                       "arms": {a: list(m) for a, m in ARMS.items()}, "runs": runs})


def phase_runs_and_best(args: argparse.Namespace) -> None:
    """The arms' runs and the long runs in one pool (the slow ones first)."""
    jobs = run_jobs(args.problems, args.arms) if "runs" in args.phase else []
    jobs.sort(key=lambda j: (j[0] != "lap_p18", -j[5]))
    if "best" in args.phase:
        jobs = [*best_jobs(args.problems), *jobs]
    done = {(r["problem"], r["arm"], r["seed"], r["cap"]) for r in _partial_runs()}
    jobs = [j for j in jobs if (j[0], j[1], j[4], j[5]) not in done]  # kept from before
    results = _pool_map(jobs, args.jobs) + [
        r for r in _partial_runs() if (r["problem"], r["arm"], r["seed"], r["cap"]) in done]
    store_runs([r for r in results if r["arm"] != "best_bipop"])
    if "best" in args.phase:
        store_long_runs([r for r in results if r["arm"] == "best_bipop"], args.problems)
    update_best_known()


def update_best_known() -> dict[str, Any]:
    """Best known per problem: the lowest fitness of the long runs and of every arm's run."""
    data = _load(BEST_FILE) or {"long_runs": []}
    keys = ("problem", "method", "options", "seed", "n_evaluations", "best_f", "best_x",
            "history", "info")
    long = {(r["problem"], r["seed"]): r for r in data["long_runs"]}
    for r in _partial_runs():
        if r["arm"] == "best_bipop":
            long[(r["problem"], r["seed"])] = {k: r[k] for k in keys}
    data["long_runs"] = list(long.values())
    arm_runs = all_runs()
    best: dict[str, Any] = {}
    for r in data["long_runs"]:
        cur = best.get(r["problem"])
        if cur is None or r["best_f"] < cur["fitness"]:
            best[r["problem"]] = {"fitness": r["best_f"], "parameters": r["best_x"],
                                  "found_by": f"long run: {r['method']} {r['options']} "
                                              f"seed {r['seed']}, {r['n_evaluations']} evals"}
    for r in arm_runs:
        cur = best.get(r["problem"])
        if cur is None or r["best_f"] < cur["fitness"]:
            best[r["problem"]] = {"fitness": r["best_f"], "parameters": r["best_x"],
                                  "found_by": f"benchmark run: {r['arm']} seed {r['seed']}, "
                                              f"{r['n_evaluations']} evals"}
    for p, b in best.items():
        long_f = [r["best_f"] for r in data["long_runs"] if r["problem"] == p]
        b["long_runs_best_f"] = sorted(long_f)
    data["best_known"] = best
    data["how"] = (
        "per problem, the lowest fitness of the long runs (CMA-ES with BIPOP restarts, "
        f"options {BEST_ARM[1]}, from the box centre, seeds 100.., listed under long_runs) and "
        "of every time-to-quality benchmark run (time_to_quality_runs.json)")
    _write(BEST_FILE, data)
    return best


# --------------------------------------------------------------------------- the CLI


def _toml_value(v: Any) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(v)


def cli_config(problem: str, method: str, options: dict[str, Any], out: Path) -> Path:
    """The problem's config for a CLI run: ``method`` with ``options``, traces by absolute
    path, runs under ``out`` (line edits; the rest as in the problem file)."""
    src = PROBLEMS_DIR / f"{problem}.toml"
    lines = []
    for line in src.read_text().splitlines():
        key, _, value = (s.strip() for s in line.partition("="))
        if key == "path":
            rel = value.split("#")[0].strip().strip('"')
            line = f'path = "{(src.parent / rel).resolve().as_posix()}"'
        elif key == "output_dir":
            line = f'output_dir = "{out.as_posix()}"'
        elif key == "names":
            line = f'names = ["{method}"]'
        lines.append(line)
    if options:
        lines.append(f"\n[optimizer.options.{method}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in options.items()]
    path = out / f"{problem}-{method}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def cli_run(problem: str, arm: str, evaluations: int, workers: int, tag: str) -> dict[str, Any]:
    """``mcatune tune`` as a user runs it; the tuning loop's rate and the command's wall."""
    method, options = ARMS[arm]
    with tempfile.TemporaryDirectory(prefix="mcatune-ttq-") as tmp:
        cfg = cli_config(problem, method, options, Path(tmp))
        name = f"{problem}-{arm}-{tag}"
        cmd = [str(Path(sys.executable).parent / "mcatune"), "tune", str(cfg), "--name", name,
               "--executor", "process", "--workers", str(workers), "--no-report",
               "--no-progress", "--max-evaluations", str(evaluations)]
        env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
        load = os.getloadavg()[0]
        ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
        if proc.returncode != 0:
            raise SystemExit(f"{problem} {arm}: mcatune tune failed: {proc.stderr[-2000:]}")
        from mcatune.runs.run import Run

        summary = Run.open(Path(tmp) / name).summary.model_dump()
    o = summary["optimizers"][method]
    return {"problem": problem, "arm": arm, "evaluations": int(o["n_evaluations"]),
            "loop_wall_s": float(o["elapsed_s"]), "command_wall_s": wall,
            "loop_evaluations_per_s": o["n_evaluations"] / o["elapsed_s"],
            "best_fitness": float(summary["best_fitness"]), "load_average_1min": load,
            "command_cpu_s": cpu,
            "workers": workers}


def phase_throughput(args: argparse.Namespace) -> None:
    data = _load(CLI_FILE) or {"throughput": [], "checks": []}
    keep = [r for r in data["throughput"]
            if not (r["problem"] in args.problems and r["arm"] in args.arms)]
    for p in args.problems:
        for arm in args.arms:
            for rep in range(args.repeats):
                r = cli_run(p, arm, args.throughput_evaluations, 2, f"tp{rep}")
                short = cli_run(p, arm, SHORT_EVALUATIONS, 2, f"tps{rep}")
                r["short"] = short
                r["loop_cpu_ms_per_evaluation"] = 1e3 * (
                    r["command_cpu_s"] - short["command_cpu_s"]) / (
                    r["evaluations"] - short["evaluations"])
                keep.append(r)
                print(f"{p:15s} {arm:12s} {r['loop_evaluations_per_s']:6.1f} evals/s in the "
                      f"loop, command {r['command_wall_s']:5.1f} s, load "
                      f"{r['load_average_1min']:.1f}", flush=True)
    data["throughput"] = keep
    _write(CLI_FILE, data)


def phase_check(args: argparse.Namespace) -> None:
    report = _load(RESULTS / "time_to_quality.json")
    if report is None:
        raise SystemExit("run --phase report first")
    data = _load(CLI_FILE) or {"throughput": [], "checks": []}
    checks = []
    for level in ("ga110", "ga1111"):
        for arm, cell in report["problems"]["lap_p18"]["levels"][level]["arms"].items():
            n = cell["evaluations_median"]
            if n is None or arm not in args.arms:
                continue
            r = cli_run("lap_p18", arm, int(math.ceil(n)), 2, f"check-{level}")
            r.update(level=level, predicted_loop_wall_s=cell["wall_s_median"])
            checks.append(r)
            print(f"check {level} {arm:12s} {r['evaluations']} evals: loop "
                  f"{r['loop_wall_s']:.2f} s (predicted {cell['wall_s_median']:.2f} s), "
                  f"command {r['command_wall_s']:.1f} s", flush=True)
    data["checks"] = data.get("checks", []) + checks  # each repetition kept, with its load
    _write(CLI_FILE, data)


# --------------------------------------------------------------------------- report


def evaluations_to(history: list[list[float]], level: float) -> int | None:
    """The first evaluation count whose best-so-far is <= level (None: never)."""
    for n, f in history:
        if f <= level:
            return int(n)
    return None


def best_at(history: list[list[float]], n: int) -> float:
    """Best-so-far after n evaluations."""
    best = math.inf
    for k, f in history:
        if k > n:
            break
        best = f
    return best


def _quantiles(values: list[float]) -> tuple[float, float, float]:
    q = np.quantile(np.asarray(values, float), [0.25, 0.5, 0.75])
    return float(q[0]), float(q[1]), float(q[2])


def _median_censored(values: list[int | None]) -> float | None:
    """Median with runs that never reached the level counted as beyond the cap (None when
    the median run did not reach it)."""
    vals = sorted(math.inf if v is None else float(v) for v in values)
    med = float(np.median(vals)) if all(math.isfinite(v) for v in vals[: len(vals) // 2 + 1]) \
        else math.inf
    return None if not math.isfinite(med) else med


def _partial_runs() -> list[dict[str, Any]]:
    """The runs appended to PARTIAL_FILE (also those of an unfinished benchmark)."""
    if not PARTIAL_FILE.exists():
        return []
    return [json.loads(line) for line in PARTIAL_FILE.read_text().splitlines() if line]


def all_runs() -> list[dict[str, Any]]:
    """The arms' runs: RUNS_FILE and the partial file, one per (problem, arm, seed)."""
    runs = {(r["problem"], r["arm"], r["seed"]): r
            for r in [*(_load(RUNS_FILE) or {}).get("runs", []), *_partial_runs()]
            if r["arm"] != "best_bipop"}
    return list(runs.values())


def optimizer_cpu_at(run: dict[str, Any], n: int) -> float:
    """The optimizer's own CPU time (s, ask and tell) up to n evaluations of a run."""
    for k, c in run["optimizer_cpu_s_at"]:
        if k >= n:
            return float(c)
    return float(run["optimizer_cpu_s_at"][-1][1])


def coordinator_ms(cli: dict[str, Any], runs: list[dict[str, Any]]) -> dict[str, float]:
    """Per arm: the CLI loop's CPU per evaluation beyond the evaluation itself and the
    optimizer (records, pickling, dispatch), from the throughput runs (median; 0 if none)."""
    out: dict[str, list[float]] = {}
    for t in cli["throughput"]:
        if "loop_cpu_ms_per_evaluation" not in t:
            continue
        same = [r for r in runs if r["problem"] == t["problem"] and r["arm"] == t["arm"]]
        if not same:
            continue
        n = t["evaluations"]
        eval_ms = 1e3 * float(np.median([r["objective_cpu_s"] / r["n_evaluations"]
                                         for r in same]))
        opt_ms = 1e3 * float(np.median([optimizer_cpu_at(r, n) for r in same])) / n
        out.setdefault(t["arm"], []).append(t["loop_cpu_ms_per_evaluation"] - eval_ms - opt_ms)
    return {a: max(0.0, float(np.median(v))) for a, v in out.items()}


def wall_model_s(runs: list[dict[str, Any]], n: int, coord_ms: float) -> float:
    """Wall time of n evaluations on 2 unshared cores: the evaluations split over 2
    workers, plus the optimizer's and the coordinator's serial CPU (medians over seeds)."""
    eval_s = float(np.median([r["objective_cpu_s"] / r["n_evaluations"] for r in runs]))
    opt_s = float(np.median([optimizer_cpu_at(r, n) for r in runs]))
    return n * eval_s / 2 + opt_s + n * coord_ms / 1e3


def phase_report(args: argparse.Namespace) -> dict[str, Any]:
    best = update_best_known()
    runs = all_runs()
    cli = _load(CLI_FILE) or {"throughput": [], "checks": []}
    rates: dict[tuple[str, str], list[float]] = {}
    for r in cli["throughput"]:
        rates.setdefault((r["problem"], r["arm"]), []).append(r["loop_evaluations_per_s"])
    coord = coordinator_ms(cli, runs)
    coord_all = float(np.median(list(coord.values()))) if coord else 0.0
    out: dict[str, Any] = {"quality_tolerance": QUALITY_TOLERANCE, "problems": {}}
    md = []
    for p in PROBLEMS:
        pr = [r for r in runs if r["problem"] == p]
        if not pr:
            continue
        cap = max(r["cap"] for r in pr)
        f_best = best[p]["fitness"]
        ga = [r for r in pr if r["arm"] == "ga"]
        levels = {"best1pct": f_best * (1 + QUALITY_TOLERANCE)}
        for b in GA_BUDGETS:
            if ga and all(r["cap"] >= b for r in ga):
                levels[f"ga{b}"] = float(np.median([best_at(r["history"], b) for r in ga]))
        pentry: dict[str, Any] = {"best_known": f_best, "levels": {}, "cap": cap}
        arms = sorted({r["arm"] for r in pr}, key=list(ARMS).index)
        for lname, level in levels.items():
            lentry: dict[str, Any] = {"fitness": level, "arms": {}}
            for arm in arms:
                ar = sorted((r for r in pr if r["arm"] == arm), key=lambda r: r["seed"])
                ns = [evaluations_to(r["history"], level) for r in ar]
                reached = [n for n in ns if n is not None]
                med = _median_censored(ns)
                rate = statistics.median(rates[(p, arm)]) if rates.get((p, arm)) else None
                q = _quantiles(reached) if reached else (None, None, None)
                c_ms = coord.get(arm, coord_all)
                lentry["arms"][arm] = {
                    "evaluations_per_seed": ns, "reached": f"{len(reached)}/{len(ns)}",
                    "cap": max(r["cap"] for r in ar),
                    "evaluations_median": med, "evaluations_q25_q75_of_reached": [q[0], q[2]],
                    "wall_s_median": None if med is None else wall_model_s(ar, int(med), c_ms),
                    "wall_s_per_seed": [None if n is None else wall_model_s(ar, n, c_ms)
                                        for n in ns],
                    "loaded_cli_evaluations_per_s": rate,
                    "loaded_cli_wall_s_median": None if med is None or rate is None
                    else med / rate}
            pentry["levels"][lname] = lentry
        # best after fixed budgets, per arm (median, min, max over seeds)
        pentry["best_after"] = {
            arm: {str(b): [float(np.median(v)), float(min(v)), float(max(v))]
                  for b in (55, 110, 220, 555, 1111, cap)
                  if b <= cap and (v := [best_at(r["history"], b) for r in pr
                                         if r["arm"] == arm])}
            for arm in arms}
        pentry["optimizer_cpu_ms_per_evaluation"] = {
            arm: float(np.median([r["optimizer_cpu_s_at"][-1][1] / r["n_evaluations"] * 1e3
                                  for r in pr if r["arm"] == arm and r["optimizer_cpu_s_at"]]))
            for arm in arms}
        out["problems"][p] = pentry
        md.append(_markdown_problem(p, pentry, arms))
    out["coordinator_ms_per_evaluation"] = coord
    out["evaluation_cpu_ms"] = {p: 1e3 * float(np.median(
        [r["objective_cpu_s"] / r["n_evaluations"] for r in runs if r["problem"] == p]))
        for p in out["problems"]}
    out["targets"] = _targets(out)
    out["cli_checks"] = cli.get("checks", [])
    out["throughput"] = cli["throughput"]
    out["arms"] = {a: list(m) for a, m in ARMS.items()}
    out["machine"] = {"cpus": os.cpu_count(), "load_average_1_5_15": list(os.getloadavg())}
    md.append(_markdown_targets(out))
    load = [t["load_average_1min"] for t in cli["throughput"]]
    text = ("# Time to quality (benchmarks/time_to_quality.py)\n\n"
            "Per cell: evaluations to reach the level (median over seeds; a run that did not "
            "reach it within its cap counts as beyond it, '>cap' when the median run did not), "
            "the runs that reached it, and the tuning loop's wall time on 2 unshared cores by "
            "the model n * c_eval / 2 + c_opt(n) + n * c_coord: c_eval the evaluation's CPU "
            "time (in-process runs, median " + ", ".join(
                f"{p} {v:.1f} ms" for p, v in out["evaluation_cpu_ms"].items()) +
            "), c_opt(n) the optimizer's own CPU to n evaluations, c_coord the CLI loop's "
            "further CPU per evaluation (records, pickling), from CLI runs with 2 process "
            "workers (" + ", ".join(f"{a} {v:.1f} ms" for a, v in coord.items()) + "). "
            "Measured at a load average of "
            f"{min(load, default=math.nan):.0f}-{max(load, default=math.nan):.0f} on 2 cores "
            "(shared with other sessions): CPU times are inflated by the contention, the "
            "CLI's wall times several-fold (see the checks at the end). Levels: best1pct = "
            "within 1 % of the best known; gaN = the median over seeds of the paper's GA's "
            "best after N evaluations.\n\n" + "\n".join(md))
    _write(RESULTS / "time_to_quality.json", out)
    (RESULTS / "time_to_quality.md").write_text(text)
    print(text)
    return out


def _fmt(v: float | None, spec: str = ".0f") -> str:
    return "–" if v is None else format(v, spec)


def _markdown_problem(p: str, e: dict[str, Any], arms: list[str]) -> str:
    rows = [f"## {p}: best known {e['best_known']:.5f}\n",
            "| level | fitness | " + " | ".join(arms) + " |",
            "|---|---|" + "---|" * len(arms)]
    for lname, le in e["levels"].items():
        cells = []
        for arm in arms:
            c = le["arms"][arm]
            med = c["evaluations_median"]
            n = f">{c['cap']}" if med is None else f"{med:.0f}"
            cells.append(f"{n} ({c['reached']}; {_fmt(c['wall_s_median'], '.2f')} s)")
        rows.append(f"| {lname} | {le['fitness']:.5f} | " + " | ".join(cells) + " |")
    rows.append("\nBest after n evaluations (median [min, max] over seeds):\n")
    budgets = list(next(iter(e["best_after"].values())))
    rows.append("| n | " + " | ".join(arms) + " |")
    rows.append("|---|" + "---|" * len(arms))
    for b in budgets:
        cells = [(lambda v: f"{v[0]:.4f} [{v[1]:.4f}, {v[2]:.4f}]")(e["best_after"][a][b])
                 if b in e["best_after"][a] else "–" for a in arms]
        rows.append(f"| {b} | " + " | ".join(cells) + " |")
    rows.append("\nOptimizer CPU per evaluation (ms): " + ", ".join(
        f"{a} {v:.2f}" for a, v in e["optimizer_cpu_ms_per_evaluation"].items()) + "\n")
    return "\n".join(rows)


def _targets(out: dict[str, Any]) -> dict[str, Any]:
    p18 = out["problems"].get("lap_p18")
    if p18 is None:
        return {}
    res = {}
    for lname, limit in TARGET_WALL_S.items():
        le = p18["levels"][lname]
        met = {arm: c["wall_s_median"] for arm, c in le["arms"].items()
               if c["wall_s_median"] is not None and c["wall_s_median"] <= limit}
        res[lname] = {"fitness": le["fitness"], "wall_limit_s": limit,
                      "met_by": dict(sorted(met.items(), key=lambda kv: kv[1])),
                      "fastest": min(((a, c["wall_s_median"]) for a, c in le["arms"].items()
                                      if c["wall_s_median"] is not None),
                                     key=lambda kv: kv[1], default=None)}
    return res


def _markdown_targets(out: dict[str, Any]) -> str:
    rows = ["## Targets (lap_p18)\n"]
    for lname, t in out["targets"].items():
        met = ", ".join(f"{a} {w:.2f} s" for a, w in t["met_by"].items()) or "none"
        rows.append(f"- {lname} (fitness {t['fitness']:.5f}) in <= {t['wall_limit_s']} s: "
                    f"met by {met}; fastest {t['fastest']}")
    for c in out.get("cli_checks", []):
        rows.append(f"- CLI check {c['level']} {c['arm']}: {c['evaluations']} evaluations, "
                    f"loop {c['loop_wall_s']:.2f} s (converted {c['predicted_loop_wall_s']:.2f}"
                    f" s), command {c['command_wall_s']:.1f} s, best {c['best_fitness']:.5f}, "
                    f"load average {c['load_average_1min']:.1f}")
    return "\n".join(rows) + "\n"


AUTO_PROBLEMS = ("demo_p4", "lap_hex_p8", "lap_hex_p8_envelope", "lap_hex_p14",
                 "lap_hex_p14_envelope")
"""Issue 26, goal 7: the problem shapes ``names = "auto"`` distinguishes, with today's
objective (NPC + NAAD + AAS, the workspace and false-cue constraints of configs/demo.toml):
the demo (4 genes, the C172 flight) and the GT-car lap on the hexapod with 8 and 14 genes,
each without and with ``[envelope]`` (``benchmarks/problems/``)."""
AUTO_ARMS = ("ga", "cmaes", "tpe", "de")
"""The project's single-objective optimizers, each with the options ``names = "auto"``
would give it (:func:`mcatune.tuning.optimizers.default_options`)."""
AUTO_PLAN = (5, 600)
"""(seeds, evaluations) per arm and problem: 100 runs, ~36,000 evaluations, ~15-20 min of
CPU at ~20-25 ms per evaluation on a quiet machine."""
AUTO_SEEDS = {"de": 3}
"""Arms with fewer seeds: DE's population of 15 n is 4 or 5 generations in 600 evaluations
(the machine was shared at a load of 10-11: 10 runs fewer)."""
AUTO_SEEDS_PER_PROBLEM = {"lap_hex_p8": 3, "lap_hex_p8_envelope": 3}
"""Problems with fewer seeds (and run last): on the lap with 8 genes every TPE seed stopped
at the same violation (the false yaw, which no free gene reaches)."""
AUTO_BUDGETS = (150, 200, 300, 600)
AUTO_FILE = RESULTS / "time_to_quality_auto.json"
AUTO_RUNS_FILE = RESULTS / "time_to_quality_auto_runs.jsonl"
DOCS_PAGE = ROOT / "docs" / "optimizers.md"
TABLE_BEGIN = "<!-- time_to_quality.py --phase auto-report: table begins -->"
TABLE_END = "<!-- time_to_quality.py --phase auto-report: table ends -->"


def auto_jobs(problems: list[str]) -> list[tuple[str, str, str, dict[str, Any], int, int]]:
    """Every arm of ``AUTO_ARMS`` on ``problems`` with the options ``auto`` would give it."""
    from mcatune.runs.tune_config import TuneConfig
    from mcatune.tuning.optimizers import default_options

    seeds, cap = AUTO_PLAN
    jobs = []
    for p in problems:
        n_free = len(TuneConfig.from_toml(PROBLEMS_DIR / f"{p}.toml").free)
        n_seeds = {arm: min(AUTO_SEEDS.get(arm, seeds), AUTO_SEEDS_PER_PROBLEM.get(p, seeds))
                   for arm in AUTO_ARMS}
        jobs += [(p, arm, arm, default_options(arm, n_free), s, cap)
                 for arm in AUTO_ARMS for s in range(1, n_seeds[arm] + 1)]
    return jobs


def phase_auto(args: argparse.Namespace) -> None:
    """The runs of :func:`auto_jobs` in the pool, each appended to ``AUTO_RUNS_FILE`` as it
    ends (an interrupted benchmark keeps its runs and does not repeat them), with the
    commit of the code that ran (``--phase auto-report`` tabulates them)."""
    global PARTIAL_FILE
    PARTIAL_FILE = AUTO_RUNS_FILE
    problems = [p for p in args.problems if p in AUTO_PROBLEMS] or list(AUTO_PROBLEMS)
    done = {(r["problem"], r["arm"], r["seed"]) for r in _partial_runs()}
    jobs = [j for j in auto_jobs(problems) if (j[0], j[1], j[4]) not in done]
    order = ("lap_hex_p14_envelope", "lap_hex_p14", "demo_p4")  # the rest last
    jobs.sort(key=lambda j: (j[1] != "tpe", order.index(j[0]) if j[0] in order else 9))
    RUN_TAGS["commit"] = _commit()
    print(f"{len(jobs)} runs ({len(done)} kept from before), code at {RUN_TAGS['commit']}",
          flush=True)
    _pool_map(jobs, args.jobs)


def _commit() -> str:
    """The commit of the code this process runs (and whether its tree differs from it);
    in a copy made by ``git archive`` (no .git), the commit its ``COMMIT`` file names."""
    if (ROOT / "COMMIT").exists():
        return (ROOT / "COMMIT").read_text().strip()
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True).stdout.strip()
    dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "mcatune"],
                           capture_output=True, text=True).stdout.strip()
    return head + (" (with uncommitted changes in mcatune/)" if dirty else "") if head else \
        "(not a git checkout)"


def auto_table(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per problem and budget, per arm: the median best feasible fitness over the seeds that
    found a feasible set (fitness below the constraint offset), its min and max, how many
    seeds found one, the median violation of those that did not; the arm the rule picks
    (:func:`~mcatune.tuning.optimizers.default_method` with the problem's genes, that
    budget and whether it has ``[envelope]``); and the CPU time per evaluation."""
    from mcatune.evaluation.workspace import WORKSPACE_CONSTRAINT_OFFSET as OFFSET
    from mcatune.runs.tune_config import TuneConfig
    from mcatune.tuning.optimizers import default_method

    out: dict[str, Any] = {}
    for p in AUTO_PROBLEMS:
        pr = [r for r in runs if r["problem"] == p]
        if not pr:
            continue
        cfg = TuneConfig.from_toml(PROBLEMS_DIR / f"{p}.toml")
        n_free, envelope = len(cfg.free), cfg.envelope is not None
        entry: dict[str, Any] = {
            "genes": n_free, "envelope": envelope, "budgets": {},
            "evaluation_cpu_ms": 1e3 * statistics.median(
                r["objective_cpu_s"] / r["n_evaluations"] for r in pr),
            "optimizer_cpu_ms_per_evaluation": {
                arm: 1e3 * statistics.median(r["optimizer_cpu_s_at"][-1][1] / r["n_evaluations"]
                                             for r in pr if r["arm"] == arm)
                for arm in AUTO_ARMS if any(r["arm"] == arm for r in pr)}}
        for n in AUTO_BUDGETS:
            row: dict[str, Any] = {}
            for arm in AUTO_ARMS:
                bests = [best_at(r["history"], n) for r in sorted(
                    (r for r in pr if r["arm"] == arm), key=lambda r: r["seed"])]
                if not bests:
                    continue
                feas = [b for b in bests if b < OFFSET]
                infeas = [b - OFFSET for b in bests if b >= OFFSET]
                row[arm] = {
                    "seeds": len(bests), "feasible_seeds": len(feas), "bests": bests,
                    "median_best_feasible": statistics.median(feas) if feas else None,
                    "min_max_feasible": [min(feas), max(feas)] if feas else None,
                    "median_violation_of_the_others":
                        statistics.median(infeas) if infeas else None}
            entry["budgets"][str(n)] = {"arms": row,
                                        "rule_picks": default_method(n_free, n, envelope)}
        out[p] = entry
    return out


def _cell(c: dict[str, Any] | None) -> str:
    if c is None:
        return "–"
    count = f"{c['feasible_seeds']}/{c['seeds']}"
    if c["median_best_feasible"] is None:
        return f"none ({count}; violation {c['median_violation_of_the_others']:.3g})"
    lo, hi = c["min_max_feasible"]
    return f"{c['median_best_feasible']:.5f} [{lo:.5f}, {hi:.5f}] ({count})"


def auto_markdown(table: dict[str, Any]) -> str:
    """The docs page's table: one row per problem and budget."""
    rows = ["| problem | genes | envelope | budget | " + " | ".join(
        ARM_TITLES[a] for a in AUTO_ARMS) + " | rule picks |",
        "|---|---|---|---|" + "---|" * len(AUTO_ARMS) + "---|"]
    for p, e in table.items():
        for n, b in e["budgets"].items():
            rows.append(f"| {p} | {e['genes']} | {'on' if e['envelope'] else 'off'} | {n} | "
                        + " | ".join(_cell(b["arms"].get(a)) for a in AUTO_ARMS)
                        + f" | `{b['rule_picks']}` |")
    return "\n".join(rows)


ARM_TITLES = {"ga": "GA", "cmaes": "CMA-ES", "tpe": "TPE", "de": "DE"}


def phase_auto_report(args: argparse.Namespace) -> None:
    """``AUTO_RUNS_FILE`` tabulated to ``AUTO_FILE`` (.json and .md) and into the docs
    page between ``TABLE_BEGIN`` and ``TABLE_END`` (tests/test_optimizers.py reads it back
    and checks the rule against its last column)."""
    runs = [json.loads(line) for line in AUTO_RUNS_FILE.read_text().splitlines() if line]
    table = auto_table(runs)
    md = auto_markdown(table)
    cpu = ", ".join(f"{p} {e['evaluation_cpu_ms']:.1f} ms" for p, e in table.items())
    _write(AUTO_FILE, {"plan": {"seeds": AUTO_PLAN[0], "cap": AUTO_PLAN[1],
                                "budgets": list(AUTO_BUDGETS), "arms": list(AUTO_ARMS)},
                       "runs": len(runs), "commits": sorted({r.get("commit", "?") for r in runs}),
                       "problems": table})
    (AUTO_FILE.with_suffix(".md")).write_text(
        "# names = \"auto\" on today's objective (time_to_quality.py --phase auto)\n\n"
        "Per cell: median best feasible fitness over the seeds that found a feasible set "
        "[min, max] (seeds that found one / seeds); 'none': no seed did, with the median "
        f"violation.\n\n{md}\n\nCPU per evaluation (median of the runs): {cpu}.\n")
    page = DOCS_PAGE.read_text()
    if TABLE_BEGIN in page:
        head, rest = page.split(TABLE_BEGIN, 1)
        page = head + TABLE_BEGIN + "\n" + md + "\n" + TABLE_END + rest.split(TABLE_END, 1)[1]
        DOCS_PAGE.write_text(page)
    print(md)
    print(f"CPU per evaluation: {cpu}")


def phase_evaluation_cpu(args: argparse.Namespace) -> None:
    """CPU time per evaluation of each ``AUTO_PROBLEMS`` problem in this tree (the
    evaluator in process, one BLAS thread): the best sets of the auto runs, each evaluated
    ``--repeats`` times after one warm-up (which also compares the fitness with the runs'
    best, computed by the code the runs ran); the median per problem and the commit, to
    ``time_to_quality_evaluation_cpu.jsonl`` (run it in two trees, taking turns, to compare
    builds: quality per evaluation does not change when the evaluation gets faster)."""
    runs = [json.loads(line) for line in AUTO_RUNS_FILE.read_text().splitlines() if line]
    out: dict[str, Any] = {"commit": _commit(), "load_average": list(os.getloadavg()),
                           "ms_per_evaluation": {}}
    for p in [p for p in AUTO_PROBLEMS if p in args.problems] or AUTO_PROBLEMS:
        f_vec, space = _objective(p)
        mine = [r for r in runs if r["problem"] == p][:5]
        sets = [np.array([r["best_x"][n] for n in space.names]) for r in mine]
        rel = [abs(float(f_vec(x)["fitness"]) / r["best_f"] - 1) for x, r in zip(
            sets, mine, strict=True)]  # the runs' best fitness, as this tree computes it
        out.setdefault("fitness_max_relative_difference", {})[p] = max(rel)
        times = []
        for _ in range(args.repeats):
            for x in sets:
                c0 = time.process_time()
                f_vec(x)
                times.append(time.process_time() - c0)
        out["ms_per_evaluation"][p] = 1e3 * statistics.median(times)
        print(f"{p}: {out['ms_per_evaluation'][p]:.1f} ms CPU per evaluation "
              f"({len(times)} evaluations, code at {out['commit']}); the runs' best "
              f"fitness within {max(rel):.1e} relative", flush=True)
    with (RESULTS / "time_to_quality_evaluation_cpu.jsonl").open("a") as f:
        f.write(json.dumps(out) + "\n")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phase", nargs="+", default=["best", "runs", "throughput", "report",
                                                   "check", "report"],
                    choices=["best", "runs", "throughput", "report", "check", "auto",
                             "auto-report", "evaluation-cpu"])
    ap.add_argument("--problems", nargs="+", default=list(PROBLEMS))
    ap.add_argument("--arms", nargs="+", default=list(ARMS))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--throughput-evaluations", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=1)
    args = ap.parse_args(argv)
    phases = {"throughput": phase_throughput, "check": phase_check, "report": phase_report,
              "auto": phase_auto, "auto-report": phase_auto_report,
              "evaluation-cpu": phase_evaluation_cpu}
    if {"best", "runs"} & set(args.phase):
        phase_runs_and_best(args)
    for ph in args.phase:
        if ph in phases:
            phases[ph](args)


if __name__ == "__main__":
    main()
