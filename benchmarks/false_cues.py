"""Benchmark: what the false-cue terms (mcatune.evaluation.cues) cost per evaluation.

For the GT lap (107 s, false cues on most channels with the defaults) and the C172 flight
(100 s), through the classical washout and the hexapod: the CPU time of one whole
evaluation (``Evaluator.evaluate``, false cues included, as a tuning worker runs it) and
of the false-cue computation alone on the same signals, interleaved, medians over
``--repeats``. The ratio "with / without" is ``evaluation / (evaluation - cues)``: what an
evaluation costs against one that skipped the terms (issue goal: at most 1.1).

Run as a user would, nothing exported: .venv/bin/python benchmarks/false_cues.py
Figures are printed and written to benchmarks/results/false_cues.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from mcatune.builder import ensure_fmu
from mcatune.evaluation.cues import FalseCueUse, false_cues
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "false_cues.json"
TRACES = {"GT lap": ROOT / "traces" / "lap_gt_car.csv",
          "C172 flight": ROOT / "traces" / "aircraft_c172_turns_climb.csv"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args()
    washout = ensure_fmu("MCATune.ClassicalWashout")
    hexapod = ensure_fmu("MCAPlatforms.Hexapod6DOF")
    out: dict[str, dict[str, float]] = {}
    for name, path in TRACES.items():
        setup = EvaluationSetup(washout, hexapod, path)
        with Evaluator(setup, quiet=True) as ev:
            r = ev.evaluate({})
            th = setup.fitness.thresholds
            evals, cues = [], []
            for _ in range(args.repeats):
                t0 = time.thread_time()
                ev.evaluate({})
                t1 = time.thread_time()
                FalseCueUse((false_cues(r.time_s, r.vehicle, r.felt, th),),
                            setup.false_cues.allowed_s)
                t2 = time.thread_time()
                evals.append(t1 - t0)
                cues.append(t2 - t1)
        e, c = statistics.median(evals) * 1e3, statistics.median(cues) * 1e3
        out[name] = {"samples": int(r.time_s.size), "evaluation_cpu_ms": e,
                     "false_cues_cpu_ms": c, "ratio_with_to_without": e / (e - c),
                     "repeats": args.repeats}
        print(f"{name}: {r.time_s.size} samples; evaluation {e:.2f} ms CPU (median of "
              f"{args.repeats}), false cues {c:.3f} ms: with / without = {e / (e - c):.3f}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")
    print(f"written {RESULTS}")


if __name__ == "__main__":
    main()
