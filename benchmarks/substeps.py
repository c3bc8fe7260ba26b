"""Benchmark: the integration sub-step of each FMU, one at a time, by accuracy and cost.

For the washout and each platform, with the other FMU at 1 ms: RK4 sub-steps of 10, 5 and
2.5 ms and the explicit midpoint rule (``BuildOptions(rk_order=2)``) at 10 and 5 ms,
against the 1 ms-step reference in both FMUs: fidelity and fitness (relative), the largest
pose and felt-signal differences, for the washout defaults and the tuned set. Cost: CPU
time of a whole evaluation with the other FMU at 10 ms RK4, medians, the cases taking
turns. "chosen" is the largest RK4 sub-step whose fidelity stays within ``--tolerance``
(relative) of the reference for both parameter sets: the per-FMU accuracy check.

Run as a user would, nothing exported: .venv/bin/python benchmarks/substeps.py
Figures are printed and written to benchmarks/results/substeps.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _setups import (  # noqa: E402
    PARAMETER_SETS,
    RESULTS,
    TUNED,
    accuracy,
    build_variants,
    interleaved,
    machine,
    make_evaluator,
    scratch,
    trace_90s,
)

from mcatune.builder import BuildOptions  # noqa: E402

STEPS_S = (0.01, 0.005, 0.0025)
RK2_STEPS_S = (0.01, 0.005)
FINE_S = 0.001
CHEAP_S = 0.01


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--tolerance", type=float, default=1e-5)
    args = ap.parse_args()
    folder = scratch()
    trace = trace_90s(folder)
    fmus = build_variants(folder, {"rk2": BuildOptions(rk_order=2)})
    figures: dict[str, object] = {"machine_before": machine(), "tolerance": args.tolerance,
                                  "reference_steps_s": [FINE_S, FINE_S]}
    # (which FMU varies, platform, variant of the varied FMU)
    studies = [("washout", "hexapod", "new"), ("platform", "hexapod", "new"),
               ("platform", "rig3dof", "new"), ("platform", "hexapod", "today"),
               ("platform", "rig3dof", "today")]
    for which, platform, variant in studies:
        key = f"{which} ({platform}, {variant})" if which == "platform" else "washout"
        ref_ev = make_evaluator(fmus["new"], platform, trace, (FINE_S, FINE_S))
        refs = {s: ref_ev.evaluate(p) for s, p in PARAMETER_SETS.items()}
        ref_ev.close()
        cases = [(variant, "RK4", h) for h in STEPS_S]
        if variant == "new":
            cases += [("rk2", "RK2", h) for h in RK2_STEPS_S]
        study: dict[str, object] = {}
        timing_evs = {}
        for var, method, h in cases:
            acc_steps = (h, FINE_S) if which == "washout" else (FINE_S, h)
            cost_steps = (h, CHEAP_S) if which == "washout" else (CHEAP_S, h)
            plat_fmus = fmus["new"] if which == "washout" else fmus[var]
            wash = fmus[var].washout if which == "washout" else None
            name = f"{method} {1e3 * h:g} ms"
            with make_evaluator(plat_fmus, platform, trace, acc_steps, wash) as ev:
                study[name] = {s: accuracy(ev.evaluate(p), refs[s])
                               for s, p in PARAMETER_SETS.items()}
            timing_evs[name] = make_evaluator(plat_fmus, platform, trace, cost_steps, wash)
        speed = interleaved(timing_evs, TUNED, args.repeats)
        for name, ev in timing_evs.items():
            ev.close()
            study[name]["evaluation_cpu_median_ms"] = speed[name]["cpu_median_ms"]
        ok = [h for h in STEPS_S
              if all(study[f"RK4 {1e3 * h:g} ms"][s]["fidelity_relative"] <= args.tolerance
                     for s in PARAMETER_SETS)]
        study["chosen_rk4_step_s"] = max(ok) if ok else None
        figures[key] = study
        print(key, json.dumps({k: (v if not isinstance(v, dict) else {
            "fid_defaults": f"{v['defaults']['fidelity_relative']:.1e}",
            "fid_tuned": f"{v['tuned']['fidelity_relative']:.1e}",
            "cpu_ms": f"{v['evaluation_cpu_median_ms']:.2f}"}) for k, v in study.items()}),
              flush=True)
    figures["machine_after"] = machine()
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "substeps.json").write_text(json.dumps(figures, indent=2) + "\n")
    print(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
