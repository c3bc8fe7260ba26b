"""Benchmark: one fitness evaluation of a 90 s, 100 Hz trace (the GT-car lap) through the
washout and a platform FMU, "today" (before issue 17) against "new", for the 6-DoF hexapod,
the 3-DoF rig and the vendor-like hexapod (through its mapping TOML); see ``_setups.py``
for what each arm is.

Speed: CPU time of the evaluating thread (``time.thread_time``: what one core spends, the
figure the issue's 15 ms goal is about; wall time is also given, it includes the time other
processes hold the core), medians over ``--repeats`` evaluations of the tuned (feasible)
parameter set, the arms taking turns (robust to a changing load) and then each arm
``--repeats`` times in a row (as a tuning worker runs; the goal is checked on this one).
Accuracy: fidelity, fitness, pose and felt signals of each arm against the new models with
1 ms RK4 sub-steps in both FMUs, for the washout defaults (at the stroke ends most of the
time) and the tuned set. Also: the same loop in
Python against the C loop, and memory over many evaluations of a short trace.

Run as a user would, nothing exported: .venv/bin/python benchmarks/evaluation.py [--repeats N]
Figures are printed and written to benchmarks/results/evaluation.json.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _setups import (  # noqa: E402
    NEW_STEPS_S,
    PARAMETER_SETS,
    PLATFORMS,
    REFERENCE_STEPS_S,
    RESULTS,
    TODAY_STEPS_S,
    TUNED,
    accuracy,
    build_variants,
    interleaved,
    machine,
    make_evaluator,
    scratch,
    trace_90s,
)

from mcatune.evaluation.evaluate import Evaluator  # noqa: E402
from mcatune.signals.traces import trace_from_arrays  # noqa: E402

GOAL_MS = 15.0


def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--memory-evaluations", type=int, default=10_000)
    args = ap.parse_args()
    folder = scratch()
    trace = trace_90s(folder)
    fmus = build_variants(folder)
    figures: dict[str, object] = {
        "trace": trace.name, "duration_s": trace.duration_s, "samples": trace.n_samples,
        "machine_before": machine(), "goal_cpu_ms": GOAL_MS,
        "arms": {"today": f"pose-space platforms, legacy build, sub-steps {TODAY_STEPS_S} s",
                 "new": f"leg-space platforms, default build, sub-steps {NEW_STEPS_S} s",
                 "reference": f"new models, sub-steps {REFERENCE_STEPS_S} s"},
        "timed_parameters": "tuned",
    }
    per_platform: dict[str, object] = {}
    for name in PLATFORMS:
        evs = {"today": make_evaluator(fmus["today"], name, trace, TODAY_STEPS_S),
               "new": make_evaluator(fmus["new"], name, trace, NEW_STEPS_S)}
        ref_ev = make_evaluator(fmus["new"], name, trace, REFERENCE_STEPS_S)
        today_ref_ev = make_evaluator(fmus["today"], name, trace, REFERENCE_STEPS_S)
        try:
            speed = interleaved(evs, TUNED, args.repeats)
            entry: dict[str, object] = {
                "speed": speed,
                "cpu_ratio_today_over_new": speed["today"]["cpu_median_ms"]
                / speed["new"]["cpu_median_ms"],
                "consecutive_cpu_ratio_today_over_new":
                    speed["today"]["consecutive_cpu_median_ms"]
                    / speed["new"]["consecutive_cpu_median_ms"],
                "new_within_goal": speed["new"]["consecutive_cpu_median_ms"] <= GOAL_MS,
            }
            acc: dict[str, object] = {}
            for set_name, params in PARAMETER_SETS.items():
                ref = ref_ev.evaluate(params)
                acc[set_name] = {
                    "reference_fidelity": ref.fidelity, "reference_fitness": ref.fitness,
                    **{arm: accuracy(ev.evaluate(params), ref) for arm, ev in evs.items()},
                    # the two formulations at 1 ms: the same behaviour
                    "today_formulation_at_1ms": accuracy(today_ref_ev.evaluate(params), ref),
                }
            entry["accuracy_vs_1ms_reference"] = acc
            per_platform[name] = entry
            print(f"{name}: CPU today {speed['today']['consecutive_cpu_median_ms']:.2f} ms, new "
                  f"{speed['new']['consecutive_cpu_median_ms']:.2f} ms in a row "
                  f"({entry['consecutive_cpu_ratio_today_over_new']:.2f}x), taking turns "
                  f"{speed['today']['cpu_median_ms']:.2f} / {speed['new']['cpu_median_ms']:.2f}"
                  f" ms ({entry['cpu_ratio_today_over_new']:.2f}x); fidelity vs 1 ms: new "
                  f"{acc['tuned']['new']['fidelity_relative']:.1e} (tuned), "
                  f"{acc['defaults']['new']['fidelity_relative']:.1e} (defaults)", flush=True)
        finally:
            for ev in (*evs.values(), ref_ev, today_ref_ev):
                ev.close()
    figures["platforms"] = per_platform

    # The same algorithm in Python (fmpy calls) against the C loop, new hexapod arm.
    with make_evaluator(fmus["new"], "hexapod", trace, NEW_STEPS_S) as ev_c, \
            Evaluator(ev_c.setup, trace, use_c_loop=False) as ev_py:
        res_c = ev_c.evaluate(TUNED)
        t0 = time.thread_time()
        res_py = ev_py.evaluate(TUNED)
        figures["python_loop_cpu_ms"] = 1e3 * (time.thread_time() - t0)
        figures["python_loop_same_fidelity"] = bool(
            abs(res_py.fidelity - res_c.fidelity) <= 1e-12 * abs(res_c.fidelity))
        c_loop_ms = per_platform["hexapod"]["speed"]["new"]["consecutive_cpu_median_ms"]
        figures["python_loop_over_c_loop"] = figures["python_loop_cpu_ms"] / c_loop_ms

    # Memory over many evaluations of a short trace (same instances, reset each time).
    short = trace_from_arrays(trace.time_s[:101] - trace.time_s[0], trace.motion[:101], "short")
    with make_evaluator(fmus["new"], "hexapod", short, NEW_STEPS_S) as ev_short:
        for _ in range(200):
            ev_short.evaluate({})
        before = _rss_mib()
        t0 = time.thread_time()
        for i in range(args.memory_evaluations):
            ev_short.evaluate({"ta_scale_y": 0.3 + 0.05 * (i % 8)})
        figures["memory_evaluations"] = args.memory_evaluations
        figures["memory_growth_mib"] = _rss_mib() - before
        figures["short_evaluation_cpu_ms"] = (
            1e3 * (time.thread_time() - t0) / args.memory_evaluations)
    figures["machine_after"] = machine()
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "evaluation.json").write_text(json.dumps(figures, indent=2) + "\n")
    print(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
