"""Benchmark: the envelope certificate's cost against one evaluation, and its bound against
the simulated worst case, on the demo config's lap and platform (docs/envelope.md).

Cost: CPU time of this thread (``time.thread_time``), medians over ``--repeats`` calls, the
two taking turns: ``Evaluator.evaluate`` of the 107 s GT-car lap (the demo's defaults) and
``EnvelopeCertifier.bound`` of the same set; also the certifier's set-up (equations and the
platform probe), the linearisation alone and ``confirm``.
Bound against simulation: the demo envelope of docs/envelope.md, the washout's defaults and
scaled-down sets (every TA scale and the yaw RA scale times k, tilt limits 0.02 rad).

Run: .venv/bin/python benchmarks/envelope.py [--repeats N]
Figures are printed and written to benchmarks/results/envelope.json.
"""

from __future__ import annotations

import argparse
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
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
