"""Benchmark: the CPU an evaluation spends on the OMCT penalty (``[frequency] weight > 0``),
today's code against an older commit's, on the demo config (configs/demo.toml: the C172
flight on the hexapod) with ``[frequency] weight = 1``.

Per code tree (``--today COMMIT``, default HEAD, and ``--baseline COMMIT``, each written
out by ``git archive`` into a temporary folder, so uncommitted work does not enter), one
fresh process builds two evaluators of the demo config, one without and one with the OMCT
penalty, and evaluates two parameter sets (the defaults and a tuned-looking one) in
turns: CPU time of the evaluating thread (``time.thread_time``), medians over
``--repeats`` evaluations. The trees take turns too (``--rounds`` processes each), so a
change of the machine's load hits both alike. Printed: the evaluation's CPU with and
without the penalty, the penalty alone (``Evaluator._omct_penalty`` timed on its own), the
ratios, the differences of fitness and penalty between the trees (relative), and the
linearisation at rest alone (each tree's ``linearise``; today's also ``linearise_exact``,
the step-by-step path).

Run as a user would, nothing exported:
.venv/bin/python benchmarks/omct_penalty.py [--baseline COMMIT] [--today COMMIT] [--repeats N]
[--rounds N]
Figures are printed and written to benchmarks/results/omct_penalty.json.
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
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "omct_penalty.json"
BASELINE = "5349144"
"""The commit before this session's OMCT penalty path and one-call linearisation (44cbd71)."""
SETS = {
    "defaults": {},
    "tuned-like": {"ta_scale_y": 0.6, "thpf_wn_y": 1.5, "lpf_wn_y": 4.0,
                   "tc_tilt_scale_y": 0.8},
}


def worker(repeats: int) -> dict:
    """In the code tree on ``sys.path``: the medians of this process (JSON on stdout)."""
    from mcatune.evaluation.evaluate import Evaluator
    from mcatune.runs.tune import prepare
    from mcatune.runs.tune_config import TuneConfig

    data = tomllib.loads((ROOT / "configs" / "demo.toml").read_text())
    evaluators = {}
    for weight in (0.0, 1.0):
        tables = {**data, "frequency": {"weight": weight}}
        config = TuneConfig.from_tables(tables, base_dir=ROOT / "configs")
        setup, _ = prepare(config)
        evaluators[weight] = Evaluator(setup, quiet=True)
    out: dict = {"sets": {}}
    for name, params in SETS.items():
        cpu = {0.0: [], 1.0: []}
        penalty_cpu = []
        fitness = {}
        for ev in evaluators.values():
            ev.evaluate(params)  # warm-up: the linear model's functions, caches
        for _ in range(repeats):
            for weight, ev in evaluators.items():
                t0 = time.thread_time()
                res = ev.evaluate(params)
                cpu[weight].append(time.thread_time() - t0)
                fitness[weight] = float(res.fitness)
            t0 = time.thread_time()
            penalty = evaluators[1.0]._omct_penalty(dict(params))
            penalty_cpu.append(time.thread_time() - t0)
        out["sets"][name] = {
            "evaluate_ms": 1e3 * statistics.median(cpu[0.0]),
            "evaluate_with_omct_ms": 1e3 * statistics.median(cpu[1.0]),
            "penalty_alone_ms": 1e3 * statistics.median(penalty_cpu),
            "fitness": fitness[0.0], "fitness_with_omct": fitness[1.0],
            "penalty": float(penalty),
        }
    # the linearisation at rest alone: the tree's linearise (today: the one-call
    # RestLinearisation; before 44cbd71 the step-by-step path, today's linearise_exact)
    from mcatune.frequency import linear

    eq = linear.load_equations(evaluators[1.0].setup.washout_fmu)
    for label, fn in (("linearise", linear.linearise),
                      ("linearise_exact", getattr(linear, "linearise_exact", None))):
        if fn is None:
            continue
        fn(eq, {})
        times = []
        for _ in range(repeats):
            for params in SETS.values():
                t0 = time.thread_time()
                fn(eq, params)
                times.append(time.thread_time() - t0)
        out[f"{label}_ms"] = 1e3 * statistics.median(times)
    for ev in evaluators.values():
        ev.close()
    return out


def tree(commit: str, into: Path) -> Path:
    """``commit``'s mcatune package written out by git archive."""
    into.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "mcatune"],
                             check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def run_tree(path: Path, repeats: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(path)
    proc = subprocess.run([sys.executable, __file__, "--worker", "--repeats", str(repeats)],
                          capture_output=True, text=True, env=env, cwd=ROOT, check=False)
    if proc.returncode != 0:
        raise SystemExit(f"benchmark worker failed in {path}: {proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", default=BASELINE)
    ap.add_argument("--today", default="HEAD", help="the commit to compare (git archive too, "
                    "so that uncommitted work in the checkout does not enter)")
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.repeats)))
        return
    with tempfile.TemporaryDirectory(prefix="mcatune-omct-bench-") as tmp:
        trees = {"baseline": tree(args.baseline, Path(tmp) / "baseline"),
                 "today": tree(args.today, Path(tmp) / "today")}
        runs: dict[str, list[dict]] = {k: [] for k in trees}
        for _ in range(args.rounds):
            for k, path in trees.items():
                runs[k].append(run_tree(path, args.repeats))
    load = os.getloadavg()
    commits = {k: subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", c],
                                 check=True, capture_output=True, text=True).stdout.strip()
               for k, c in (("baseline", args.baseline), ("today", args.today))}
    out: dict = {"baseline": commits["baseline"], "today": commits["today"],
                 "repeats": args.repeats,
                 "rounds": args.rounds, "load_average": [round(v, 2) for v in load], "sets": {}}
    for name in SETS:
        row: dict = {}
        for k in trees:
            per = [r["sets"][name] for r in runs[k]]
            med = {f: statistics.median(p[f] for p in per)
                   for f in ("evaluate_ms", "evaluate_with_omct_ms", "penalty_alone_ms")}
            med["omct_cost_ms"] = med["evaluate_with_omct_ms"] - med["evaluate_ms"]
            med["fitness_with_omct"] = per[0]["fitness_with_omct"]
            med["penalty"] = per[0]["penalty"]
            row[k] = med
        b, t = row["baseline"], row["today"]
        row["penalty_alone_ratio"] = t["penalty_alone_ms"] / b["penalty_alone_ms"]
        row["evaluate_with_omct_ratio"] = t["evaluate_with_omct_ms"] / b["evaluate_with_omct_ms"]
        row["penalty_rel_diff"] = abs(t["penalty"] - b["penalty"]) / max(abs(b["penalty"]),
                                                                        1e-300)
        row["fitness_rel_diff"] = abs(t["fitness_with_omct"] - b["fitness_with_omct"]) / abs(
            b["fitness_with_omct"])
        out["sets"][name] = row
        print(f"{name}: evaluation with [frequency] weight = 1: "
              f"{b['evaluate_with_omct_ms']:.2f} -> {t['evaluate_with_omct_ms']:.2f} ms CPU "
              f"({row['evaluate_with_omct_ratio']:.2f}x; without it {b['evaluate_ms']:.2f} / "
              f"{t['evaluate_ms']:.2f} ms); the penalty alone {b['penalty_alone_ms']:.2f} -> "
              f"{t['penalty_alone_ms']:.2f} ms ({row['penalty_alone_ratio']:.3f}x); penalty "
              f"{t['penalty']:.12g} (rel. diff {row['penalty_rel_diff']:.1e}), fitness rel. "
              f"diff {row['fitness_rel_diff']:.1e}")
    for k in trees:
        lin = {f: statistics.median(r[f] for r in runs[k]) for f in ("linearise_ms",
               "linearise_exact_ms") if f in runs[k][0]}
        out[f"{k}_linearisation"] = lin
        print(f"{k} ({commits[k]}): linearise at rest "
              + ", ".join(f"{f.removesuffix('_ms')} {v:.3f} ms" for f, v in lin.items()))
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
