"""Benchmark: the envelope certificate's cost against one evaluation, and its bound against
the simulated worst case, on the demo config's lap and platform (docs/envelope.md).

Cost: CPU time of this thread (``time.thread_time``), medians over ``--repeats`` calls, the
two taking turns: ``Evaluator.evaluate`` of the 107 s GT-car lap (the demo's defaults) and
``EnvelopeCertifier.bound`` of the same set; also the certifier's set-up (equations and the
platform probe), the linearisation alone and ``confirm``.
Bound against simulation: the demo envelope of docs/envelope.md, the washout's defaults and
scaled-down sets (every TA scale and the yaw RA scale times k, tilt limits 0.02 rad).

A/B (``--baseline COMMIT``): the certifier of that commit (its envelope.py and
certifier.py, loaded beside today's) against today's in this process, the two taking turns
per call: ``bound`` of the sets above and of the demo's tuned set, and the whole
``Evaluator.evaluate`` (the tuned set, the demo's 90 s objective of
benchmarks/evaluation.py) with either certifier; medians, their ratio, and the largest
difference of the bounds (relative).

Run: .venv/bin/python benchmarks/envelope.py [--repeats N] [--baseline COMMIT]
Figures are printed and written to benchmarks/results/envelope.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import time
from pathlib import Path

from mcatune.builder import ensure_fmu
from mcatune.evaluation.certifier import EnvelopeCertifier
from mcatune.evaluation.envelope import EnvelopeSpec
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.frequency.linear import linearise

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "envelope.json"
DEMO_ENVELOPE = {"f_x": [-6.0, 6.0], "f_y": [-8.0, 5.0], "f_z": [4.9, 14.7],
                 "w_z": [-0.5, 0.5]}
SCALED_K = (0.1, 0.05, 0.025)
SCALED_TILT_LIMIT_RAD = 0.02


def scaled(k: float) -> dict[str, float]:
    """The defaults' TA scales (0.5) and yaw RA scale times k, tilt limits 0.02 rad."""
    p = {n: 0.5 * k for n in ("ta_scale_x", "ta_scale_y", "ta_scale_z", "ra_scale_z")}
    p.update(tc_tilt_limit_x=SCALED_TILT_LIMIT_RAD, tc_tilt_limit_y=SCALED_TILT_LIMIT_RAD)
    return p


def cpu(fn, *args) -> float:
    t0 = time.thread_time()
    fn(*args)
    return time.thread_time() - t0


def baseline_certifier(commit: str, setup: EvaluationSetup, spec: EnvelopeSpec):
    """The EnvelopeCertifier of ``commit`` (its envelope.py and certifier.py written to a
    temporary folder as two modules of their own; the rest of mcatune is today's)."""
    import subprocess
    import sys
    import tempfile

    folder = Path(tempfile.mkdtemp(prefix="mcatune-baseline-"))
    for name in ("envelope", "certifier"):
        text = subprocess.run(["git", "show", f"{commit}:mcatune/evaluation/{name}.py"],
                              cwd=ROOT, check=True, capture_output=True, text=True).stdout
        text = text.replace("from mcatune.evaluation.envelope import",
                            "from _baseline_envelope import")
        (folder / f"_baseline_{name}.py").write_text(text)
    sys.path.insert(0, str(folder))
    import _baseline_certifier  # noqa: PLC0415 (written just now)

    return _baseline_certifier.EnvelopeCertifier(setup, spec, Evaluator)


def ab_figures(commit: str, setup: EvaluationSetup, spec: EnvelopeSpec,
               cert: EnvelopeCertifier, repeats: int) -> dict[str, object]:
    """Today's certifier against ``commit``'s, in turns (module docstring)."""
    import sys

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from _setups import NEW_STEPS_S, TUNED, scratch, trace_90s
    from evaluation import objective_setup

    old = baseline_certifier(commit, setup, spec)
    sets = [{}, TUNED] + [scaled(k) for k in SCALED_K]
    t_old, t_new = [], []
    diff = 0.0
    for _ in range(repeats):
        for p in sets:
            t_old.append(cpu(old.bound, p))
            t_new.append(cpu(cert.bound, p))
    for p in sets:
        a, b = old.bound(p).bound_stroke_fraction, cert.bound(p).bound_stroke_fraction
        diff = max(diff, abs(a - b) / abs(a))

    class Fmus:
        washout = setup.washout_fmu
        platforms = {"hexapod": setup.platform_fmu}

    trace = trace_90s(scratch())
    ev_new = Evaluator(objective_setup(Fmus, trace, NEW_STEPS_S), trace)
    ev_old = Evaluator(objective_setup(Fmus, trace, NEW_STEPS_S), trace)
    ev_new.evaluate(TUNED)
    ev_old._certifier = baseline_certifier(
        commit, dataclasses.replace(ev_old.setup, envelope=None), ev_old.setup.envelope)
    e_old, e_new = [], []
    for _ in range(repeats):
        e_old.append(cpu(ev_old.evaluate, TUNED))
        e_new.append(cpu(ev_new.evaluate, TUNED))
    same = ev_old.evaluate(TUNED).fitness == ev_new.evaluate(TUNED).fitness
    ev_new.close()
    ev_old.close()
    med = statistics.median
    out = {"baseline": commit, "calls_each": len(t_old),
           "bound_cpu_median_ms": {"baseline": 1e3 * med(t_old), "now": 1e3 * med(t_new)},
           "bound_now_over_baseline": med(t_new) / med(t_old),
           "bound_max_relative_difference": diff,
           "evaluate_90s_objective_cpu_median_ms": {"baseline": 1e3 * med(e_old),
                                                    "now": 1e3 * med(e_new)},
           "evaluate_now_over_baseline": med(e_new) / med(e_old),
           "evaluate_same_fitness": bool(same)}
    print(f"A/B against {commit}, in turns: bound {out['bound_cpu_median_ms']['baseline']:.2f}"
          f" -> {out['bound_cpu_median_ms']['now']:.2f} ms CPU "
          f"({out['bound_now_over_baseline']:.2f}x; bounds within {diff:.1e} relative); "
          f"whole evaluation of the 90 s objective "
          f"{out['evaluate_90s_objective_cpu_median_ms']['baseline']:.2f} -> "
          f"{out['evaluate_90s_objective_cpu_median_ms']['now']:.2f} ms "
          f"({out['evaluate_now_over_baseline']:.2f}x; the same fitness: {same})", flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--baseline", help="a commit whose certifier to time against today's")
    args = parser.parse_args()
    setup = EvaluationSetup(washout_fmu=ensure_fmu("MCATune.ClassicalWashout"),
                            platform_fmu=ensure_fmu("MCAPlatforms.Hexapod6DOF"),
                            trace_path=ROOT / "traces" / "lap_gt_car.csv")
    spec = EnvelopeSpec.from_table(DEMO_ENVELOPE)
    t0 = time.thread_time()
    cert = EnvelopeCertifier(setup, spec, Evaluator)
    setup_cpu = time.thread_time() - t0
    ev = Evaluator(setup, quiet=True)
    ev.evaluate({})  # warm
    cert.bound({})
    evaluate_s, bound_s, linearise_s = [], [], []
    for _ in range(args.repeats):
        evaluate_s.append(cpu(ev.evaluate, {}))
        bound_s.append(cpu(cert.bound, {}))
        linearise_s.append(cpu(linearise, cert.equations, {}))
    confirm_s = [cpu(cert.confirm, {}) for _ in range(3)]
    ev.close()
    rows = []
    for label, params in [("defaults", {})] + [(f"scaled k={k:g}", scaled(k))
                                              for k in SCALED_K]:
        c = cert.confirm(params)
        paths = cert._model(params).paths
        rows.append({"set": label, "parameters": params, "binding": c.binding,
                     "tilt_linear": [p.linear for p in paths],
                     "bound_stroke_fraction": c.bound_stroke_fraction,
                     "simulated_stroke_fraction": c.confirmed_stroke_fraction,
                     "feasible": c.feasible})
    med = statistics.median
    out = {
        "envelope": DEMO_ENVELOPE,
        "trace": "traces/lap_gt_car.csv",
        "trace_duration_s": float(ev.trace.duration_s),
        "repeats": args.repeats,
        "cpu_ms": {"evaluate_median": 1e3 * med(evaluate_s),
                   "bound_median": 1e3 * med(bound_s),
                   "linearise_median": 1e3 * med(linearise_s),
                   "confirm_median": 1e3 * med(confirm_s),
                   "certifier_setup": 1e3 * setup_cpu},
        "bound_over_evaluate": med(bound_s) / med(evaluate_s),
        "servo_factor": cert.platform.servo_factor,
        "sets": rows,
        "load_average": os.getloadavg(),
    }
    if args.baseline:
        out["ab"] = ab_figures(args.baseline, setup, spec, cert, args.repeats)
        out["load_average_after"] = os.getloadavg()
    c = out["cpu_ms"]
    print(f"CPU per call (median of {args.repeats}): evaluate {c['evaluate_median']:.2f} ms "
          f"({out['trace_duration_s']:.0f} s lap), bound {c['bound_median']:.2f} ms "
          f"({out['bound_over_evaluate']:.2f} x; linearise {c['linearise_median']:.2f} ms), "
          f"confirm {c['confirm_median']:.1f} ms, set-up {c['certifier_setup']:.0f} ms")
    for r in rows:
        print(f"{r['set']:>16}: bound {r['bound_stroke_fraction']:.3f}, simulated "
              f"{r['simulated_stroke_fraction']:.3f} of the half stroke ({r['binding']}"
              f"{', feasible' if r['feasible'] else ''}; tilt linear {r['tilt_linear']})")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=2) + "\n")
    print(f"written {RESULTS.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
