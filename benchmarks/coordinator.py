"""Benchmark: the tuning loop's own cost (issue 17): the coordinator's CPU per evaluation,
the workers' CPU per evaluation beyond the evaluation, and the command's fixed cost before
the first evaluation and after the last, ``mcatune tune`` as a user runs it.

Each run is ``mcatune tune <problem config> --executor process --workers 2 --no-report
--no-progress --max-evaluations N`` in a fresh process with none of the native-thread
variables exported, through a small wrapper that measures from inside the command (the
wrapper times ``minimize`` and the first record, nothing else changes):

- ``coordinator_loop_cpu_ms_per_evaluation``: the coordinator process's CPU time (all its
  threads, ``time.process_time``) spent inside the tuning loop (``minimize``: ask, tell,
  dispatch, records), per evaluation; the load-independent-enough figure;
- ``worker_cpu_s``: the workers' CPU (``RUSAGE_CHILDREN`` once they are reaped), and per
  evaluation the difference between a long and a short run of the same arm;
- walls: the command (as the parent sees it), the loop, the time to the first recorded
  evaluation (start-up: imports, checks, worker start, FMU load), and after the loop
  (final re-runs, summary, worker stop, exit); the load average with each run.

Arms (``--arm name=path``) are source trees of mcatune (the checkout, or an unpacked
earlier commit: ``git archive <commit> | tar -x -C /tmp/base``), taken in turns in one
run so that the load hits them alike; the best fitness and the best-so-far history of
each run are compared across arms (they must be identical: same seed, same evaluations;
compared by content, not by arrival order, which two workers make vary from run to run).

Run from the repository root:
``.venv/bin/python benchmarks/coordinator.py --arm before=/tmp/base --arm after=.``;
results to ``benchmarks/results/coordinator.json`` and ``.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from time_to_quality import ARMS, THREAD_VARIABLES, cli_config  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"

WRAPPER = r"""
import json, resource, sys, time
t_wrapper = time.perf_counter()
code, out_file, argv = sys.argv[1], sys.argv[2], sys.argv[3:]
sys.path.insert(0, code)
marks = {}
import mcatune.runs.tune as run
import mcatune.tuning.records as records
_minimize, _append = run.minimize, records.SearchRecord.append
def minimize(*a, **k):
    c0, t0 = time.process_time(), time.perf_counter()
    marks["loop_start_s"] = t0 - t_wrapper
    try:
        return _minimize(*a, **k)
    finally:
        marks["loop_cpu_s"] = time.process_time() - c0
        marks["loop_wall_s"] = time.perf_counter() - t0
        marks["loop_end_s"] = time.perf_counter() - t_wrapper
def append(self, *a, **k):
    marks.setdefault("first_record_s", time.perf_counter() - t_wrapper)
    return _append(self, *a, **k)
run.minimize, records.SearchRecord.append = minimize, append
from mcatune.cli import main
try:
    rc = main(argv)
finally:
    ru_self = resource.getrusage(resource.RUSAGE_SELF)
    ru_kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    marks.update(
        mcatune=str(run.__file__), end_s=time.perf_counter() - t_wrapper,
        coordinator_cpu_s=ru_self.ru_utime + ru_self.ru_stime,
        worker_cpu_s=ru_kids.ru_utime + ru_kids.ru_stime)
    with open(out_file, "w") as fh:
        json.dump(marks, fh)
sys.exit(rc)
"""


def run_once(code: Path, problem: str, arm: str, evaluations: int, workers: int = 2,
             callgrind: bool = False) -> dict[str, Any]:
    """One ``mcatune tune`` of ``problem`` with optimizer arm ``arm`` from source tree
    ``code``; the wrapper's marks, the command's wall, the run's figures. ``callgrind``:
    the coordinator process (not its workers) under ``valgrind --tool=callgrind``, its
    instruction count as ``coordinator_instructions``."""
    method, options = ARMS[arm]
    with tempfile.TemporaryDirectory(prefix="mcatune-coord-") as tmp:
        cfg = cli_config(problem, method, options, Path(tmp))
        name = f"{problem}-{arm}"
        out = Path(tmp) / "marks.json"
        prefix = ["valgrind", "--tool=callgrind", "--trace-children=no",
                  f"--callgrind-out-file={tmp}/callgrind.out"] if callgrind else []
        cmd = [*prefix, sys.executable, "-c", WRAPPER, str(code.resolve()), str(out), "tune",
               str(cfg), "--name", name, "--executor", "process", "--workers", str(workers),
               "--no-report", "--no-progress", "--max-evaluations", str(evaluations)]
        env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
        if callgrind:
            env["PYTHONHASHSEED"] = "0"  # the same dict layouts in every counted run
        load = os.getloadavg()[0]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=tmp)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise SystemExit(f"{code}: mcatune tune failed: {proc.stderr[-3000:]}")
        marks = json.loads(out.read_text())
        from mcatune.runs.layout import EVALUATIONS_FILE
        from mcatune.runs.run import Run

        run = Run.open(Path(tmp) / name)
        summary = run.summary.model_dump()
        history = _history(run.record_dir(method) / EVALUATIONS_FILE)
        if callgrind:
            marks["coordinator_instructions"] = _callgrind_total(Path(tmp) / "callgrind.out")
    n = int(summary["optimizers"][method]["n_evaluations"])
    return {
        **marks, "evaluations": n, "command_wall_s": wall, "load_average_1min": load,
        "after_loop_s": wall - marks["loop_end_s"],
        "coordinator_loop_cpu_ms_per_evaluation": 1e3 * marks["loop_cpu_s"] / n,
        "best_fitness": float(summary["best_fitness"]), "history": history}


def _callgrind_total(path: Path) -> int:
    """The instructions of a callgrind output file (its ``totals:`` or ``summary:``)."""
    for line in path.read_text().splitlines():
        if line.startswith(("totals:", "summary:")):
            return int(line.split()[1])
    raise SystemExit(f"{path}: no totals line")


def instructions(arms: dict[str, str], problem: str, optimizer_arm: str, budgets: list[int]
                 ) -> dict[str, Any]:
    """The coordinator's instructions per evaluation, load-independent: each arm's command
    under callgrind at two budgets; (long - short) / (evaluations apart), and the short
    run's total (mostly the fixed cost: imports, checks, the end of the run)."""
    out: dict[str, Any] = {}
    for arm, path in arms.items():
        runs = [run_once(Path(path), problem, optimizer_arm, b, callgrind=True)
                for b in budgets]
        a, b = runs[0], runs[-1]
        per = (b["coordinator_instructions"] - a["coordinator_instructions"]) / (
            b["evaluations"] - a["evaluations"])
        out[arm] = {"budgets": budgets,
                    "instructions": [r["coordinator_instructions"] for r in runs],
                    "instructions_per_evaluation": per,
                    "short_run_instructions": a["coordinator_instructions"],
                    "rows_sha256": [r["history"]["rows_sha256"] for r in runs]}
        print(f"{arm:10s}: {per / 1e6:.2f} M instructions per evaluation, "
              f"{a['coordinator_instructions'] / 1e9:.2f} G for {budgets[0]} evaluations",
              flush=True)
    return out


def _history(path: Path) -> dict[str, Any]:
    """What must not change between arms, independent of the order in which results
    arrive (``eval`` numbers and the ``best_fitness`` column follow arrival, which two
    workers make vary): the best so far after each batch, and a digest of every row's
    batch, vector, fitness and figures (not its wall time, worker or eval number)."""
    import csv
    import hashlib

    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    best: dict[int, float] = {}
    for row in rows:
        b = int(row["batch"])
        best[b] = min(best.get(b, float("inf")), float(row["fitness"]))
    so_far, out = float("inf"), []
    for b in sorted(best):
        so_far = min(so_far, best[b])
        out.append([b, so_far])
    drop = {"eval", "wall_time_s", "worker", "best_fitness"}
    content = sorted(repr(sorted((k, v) for k, v in r.items() if k not in drop)) for r in rows)
    digest = hashlib.sha256("\n".join(content).encode()).hexdigest()
    return {"best_after_batch": out, "rows_sha256": digest}


def _median(values: list[float]) -> float:
    return float(statistics.median(values)) if values else float("nan")


def summarise(runs: list[dict[str, Any]], arms: list[str], long_n: int, short_n: int
              ) -> dict[str, Any]:
    """Per arm: medians over repetitions of each figure, and the worker CPU per evaluation
    from the long and short runs of each repetition."""
    out: dict[str, Any] = {}
    for arm in arms:
        mine = [r for r in runs if r["arm"] == arm]
        long = [r for r in mine if r["budget"] == long_n]
        short = [r for r in mine if r["budget"] == short_n]
        per_eval_worker = [
            1e3 * (a["worker_cpu_s"] - b["worker_cpu_s"]) / (a["evaluations"] - b["evaluations"])
            for a, b in zip(long, short, strict=False)]
        per_eval_coord_total = [
            1e3 * (a["coordinator_cpu_s"] - b["coordinator_cpu_s"])
            / (a["evaluations"] - b["evaluations"]) for a, b in zip(long, short, strict=False)]
        out[arm] = {
            "repetitions": len(long),
            "coordinator_loop_cpu_ms_per_evaluation": _median(
                [r["coordinator_loop_cpu_ms_per_evaluation"] for r in long]),
            "coordinator_cpu_ms_per_evaluation_long_minus_short": _median(per_eval_coord_total),
            "worker_cpu_ms_per_evaluation_long_minus_short": _median(per_eval_worker),
            "command_wall_s": _median([r["command_wall_s"] for r in long]),
            "loop_wall_s": _median([r["loop_wall_s"] for r in long]),
            "first_record_s": _median([r["first_record_s"] for r in long]),
            "after_loop_s": _median([r["after_loop_s"] for r in long]),
            "short_command_wall_s": _median([r["command_wall_s"] for r in short]),
            "short_coordinator_cpu_s": _median([r["coordinator_cpu_s"] for r in short]),
            "short_worker_cpu_s": _median([r["worker_cpu_s"] for r in short]),
            "load_average_1min": [r["load_average_1min"] for r in mine],
            "best_fitness": sorted({r["best_fitness"] for r in long}),
        }
    reference = [r for r in runs if r["arm"] == arms[0]]
    for arm in arms:  # the records of every repetition against the first arm's first
        out[arm]["records_identical_to_" + arms[0]] = all(
            r["history"] == next(q for q in reference if q["budget"] == r["budget"])["history"]
            for r in runs if r["arm"] == arm)
    return out


def markdown(summary: dict[str, Any], meta: dict[str, Any]) -> str:
    arms = list(summary)
    keys = [("coordinator_loop_cpu_ms_per_evaluation", "coordinator CPU in the loop, ms/eval",
             ".2f"),
            ("coordinator_cpu_ms_per_evaluation_long_minus_short",
             "coordinator CPU, long - short run, ms/eval", ".2f"),
            ("worker_cpu_ms_per_evaluation_long_minus_short",
             "workers' CPU, long - short run, ms/eval", ".2f"),
            ("command_wall_s", "command wall, s", ".2f"),
            ("loop_wall_s", "loop wall, s", ".2f"),
            ("first_record_s", "start to first record, s", ".2f"),
            ("after_loop_s", "after the loop (final re-runs, summary, stop, exit), s", ".2f"),
            ("short_command_wall_s", f"command wall of a {meta['short']}-evaluation run, s",
             ".2f")]
    rows = ["# The tuning loop's own cost (benchmarks/coordinator.py)\n",
            f"`mcatune tune` of `{meta['problem']}` with `{meta['optimizer_arm']}`, "
            f"{meta['evaluations']} evaluations, `--executor process --workers 2`, nothing "
            f"exported; medians of {meta['repeats']} repetitions, arms in turns; load average "
            f"{meta['load_min']:.1f}-{meta['load_max']:.1f} on {os.cpu_count()} cores.\n",
            "| figure | " + " | ".join(arms) + " |", "|---|" + "---|" * len(arms)]
    for key, label, spec in keys:
        rows.append(f"| {label} | " + " | ".join(
            format(summary[a][key], spec) for a in arms) + " |")
    rows.append("| best fitness | " + " | ".join(
        ", ".join(f"{f:.9g}" for f in summary[a]["best_fitness"]) for a in arms) + " |")
    same = {a: summary[a]["records_identical_to_" + arms[0]] for a in arms}
    rows.append(f"\nRecords identical to those of the first arm ({arms[0]}; every row's "
                f"batch, vector, fitness and figures, the best after each batch; every "
                f"repetition): " + ", ".join(f"{a} {v}" for a, v in same.items()) + ".\n")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arm", action="append", default=[],
                    help="name=path of a source tree of mcatune (repeatable)")
    ap.add_argument("--problem", default="lap_p18")
    ap.add_argument("--optimizer-arm", default="ga", choices=list(ARMS))
    ap.add_argument("--evaluations", type=int, default=1091)
    ap.add_argument("--short", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=str(RESULTS / "coordinator"))
    ap.add_argument("--callgrind", nargs=2, type=int, metavar=("SHORT", "LONG"),
                    help="instead: the coordinator's instructions under callgrind at these "
                         "two budgets (to <out>_instructions.json)")
    args = ap.parse_args(argv)
    arms = dict(a.split("=", 1) for a in (args.arm or [f"checkout={ROOT}"]))
    if args.callgrind:
        result = instructions(arms, args.problem, args.optimizer_arm, list(args.callgrind))
        path = Path(args.out + "_instructions.json")
        path.write_text(json.dumps({"arms": arms, "problem": args.problem,
                                    "optimizer_arm": args.optimizer_arm,
                                    "result": result}, indent=1) + "\n")
        return
    runs: list[dict[str, Any]] = []
    for rep in range(args.repeats):
        for arm, path in arms.items():
            for budget in (args.evaluations, args.short):
                r = run_once(Path(path), args.problem, args.optimizer_arm, budget)
                r.update(arm=arm, budget=budget, repetition=rep)
                runs.append(r)
                print(f"[{rep}] {arm:10s} {budget:5d}: command {r['command_wall_s']:6.2f} s, "
                      f"loop {r['loop_wall_s']:6.2f} s, first record {r['first_record_s']:.2f} s,"
                      f" after {r['after_loop_s']:.2f} s, coordinator "
                      f"{r['coordinator_loop_cpu_ms_per_evaluation']:.2f} ms/eval, best "
                      f"{r['best_fitness']:.9g}, load {r['load_average_1min']:.1f}", flush=True)
    summary = summarise(runs, list(arms), args.evaluations, args.short)
    loads = [r["load_average_1min"] for r in runs]
    meta = {"problem": args.problem, "optimizer_arm": args.optimizer_arm,
            "evaluations": args.evaluations, "short": args.short, "repeats": args.repeats,
            "arms": arms, "load_min": min(loads), "load_max": max(loads),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for r in runs:
        r["rows_sha256"] = r["history"]["rows_sha256"]
        r["best_after_batch"] = r.pop("history")["best_after_batch"][-1]
    out.with_suffix(".json").write_text(json.dumps(
        {"meta": meta, "summary": summary, "runs": runs}, indent=1) + "\n")
    text = markdown(summary, meta)
    out.with_suffix(".md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
