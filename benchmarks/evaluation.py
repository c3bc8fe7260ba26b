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

The objective of issue 26 (goal 5, section ``objective``): the hexapod on the 90 s lap
with the demo's objective terms on (``[false_cues]`` constraint 0.25 s as in
configs/demo.toml, the workspace constraint 0.9 and the envelope certificate of
docs/envelope.md), goal at most 8 ms of CPU per evaluation at a fitness accuracy of 1e-4
against 1 ms sub-steps. Per build (``default``: the project's default builds, the
ClassicalWashout with the explicit midpoint rule it declares and the hexapod with RK4;
``RK2``: the midpoint rule in both; 10 ms sub-steps in both FMUs): the whole evaluation
(``Evaluator.evaluate``, the certificate included; medians of consecutive evaluations,
as a worker runs them), where it goes (the evaluation's phases, the certificate's ``bound``
and the false-cue terms, each timed alone on the same data), fitness and fidelity against
the default builds at 1 ms sub-steps, and the floor: the models' own
arithmetic per step, the generated functions timed in a bare C loop
(``benchmarks/_bare_loop.py``), times the trace's steps.

Run as a user would, nothing exported: .venv/bin/python benchmarks/evaluation.py [--repeats N]
[--sections platforms objective]. Figures are printed and written to
benchmarks/results/evaluation.json (a run of some sections keeps the others' figures).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _bare_loop import bare_step_ns  # noqa: E402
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

from mcatune.builder import BuildOptions  # noqa: E402
from mcatune.evaluation.cues import FalseCueSpec, FalseCueUse, false_cues  # noqa: E402
from mcatune.evaluation.envelope import EnvelopeSpec  # noqa: E402
from mcatune.evaluation.evaluate import (  # noqa: E402
    EvaluationSetup,
    Evaluator,
    _one_blas_thread,
)
from mcatune.evaluation.workspace import WorkspaceSpec  # noqa: E402
from mcatune.signals.traces import trace_from_arrays  # noqa: E402

GOAL_MS = 15.0
OBJECTIVE_GOAL_MS = 8.0
OBJECTIVE_ACCURACY = 1e-4
DEMO_ENVELOPE = {"f_x": [-6.0, 6.0], "f_y": [-8.0, 5.0], "f_z": [4.9, 14.7],
                 "w_z": [-0.5, 0.5]}
"""The envelope of docs/envelope.md (benchmarks/envelope.py)."""


def objective_setup(fmus, trace, steps_s: tuple[float, float]) -> EvaluationSetup:
    """The hexapod with the demo's objective: workspace constraint 0.9, false cues a
    constraint at 0.25 s (configs/demo.toml), the demo envelope certified."""
    return EvaluationSetup(
        washout_fmu=fmus.washout, platform_fmu=fmus.platforms["hexapod"],
        trace_path=Path(trace.name), washout_solver_step_s=steps_s[0],
        platform_solver_step_s=steps_s[1],
        workspace=WorkspaceSpec(mode="constraint", max_stroke_fraction=0.9),
        false_cues=FalseCueSpec(mode="constraint", allowed_s=0.25),
        envelope=EnvelopeSpec.from_table(DEMO_ENVELOPE))


def phase_cpu(ev: Evaluator, params: dict[str, float]) -> dict[str, float]:
    """CPU seconds (this thread) of each step of one evaluation, the steps of
    ``Evaluator._run`` taken one by one on the evaluator's own objects (its phase timings
    are wall time: on a loaded host they include other processes' turns)."""
    from mcatune.evaluation.evaluate import set_fitness, with_omct
    from mcatune.evaluation.trace_specs import WASHOUT_INPUTS
    from mcatune.evaluation.workspace import measure
    from mcatune.signals.kinematics import felt_motion

    setup, spec = ev.setup, ev.setup.fitness
    replay = ev._replay(None)
    time_s, inputs = replay.time, replay.inputs
    c = [time.thread_time()]
    full = ev._all_parameters(params)
    certificate = ev.certificate(full)
    c.append(time.thread_time())
    ev.washout.reset_and_initialize(full, dict(zip(WASHOUT_INPUTS, inputs[0], strict=True)),
                                    float(time_s[0]))
    _, rec = ev.binding.run(ev.washout, ev.platform, time_s, inputs, WASHOUT_INPUTS,
                            ev._wrec, ev._platform_parameters, ev._engine)
    c.append(time.thread_time())
    felt = felt_motion(time_s, rec.pose, setup.head_offset_m)
    c.append(time.thread_time())
    fidelity = spec.combine(spec.table(inputs, felt, replay.trace.dt_s))
    c.append(time.thread_time())
    use = measure(time_s, ev.workspace_limits, setup.workspace, length_m=rec.length_m,
                  velocity_m_s=rec.velocity_m_s, reported_limit_time_s=rec.limit_time_s,
                  pose=rec.pose, limit_flag=rec.limit_flag)
    c.append(time.thread_time())
    cues = FalseCueUse((false_cues(time_s, inputs, felt, spec.thresholds),),
                       setup.false_cues.allowed_s)
    c.append(time.thread_time())
    set_fitness(setup, with_omct(setup, fidelity, None), use, cues, certificate)
    c.append(time.thread_time())
    names = ("certificate", "fmu_stepping", "kinematics", "indicators", "workspace",
             "false_cues", "fitness")
    return {k: c[i + 1] - c[i] for i, k in enumerate(names)}


def objective_figures(fmus: dict, trace, repeats: int) -> dict[str, object]:
    """Goal 5 of issue 26 (module docstring): cost, where it goes, accuracy and floor."""
    import statistics

    out: dict[str, object] = {"goal_cpu_ms": OBJECTIVE_GOAL_MS,
                              "goal_fitness_accuracy": OBJECTIVE_ACCURACY,
                              "envelope": DEMO_ENVELOPE, "false_cues": "constraint, 0.25 s",
                              "steps_s": list(NEW_STEPS_S)}
    med = statistics.median
    with Evaluator(objective_setup(fmus["new"], trace, REFERENCE_STEPS_S), trace) as ref_ev:
        refs = {k: ref_ev.evaluate(p) for k, p in PARAMETER_SETS.items()}
    for arm, rk in (("default", 4), ("RK2", 2)):  # default: washout RK2, hexapod RK4
        variant = fmus["new"] if rk == 4 else fmus["rk2"]
        with Evaluator(objective_setup(variant, trace, NEW_STEPS_S), trace) as ev:
            acc = {k: accuracy(ev.evaluate(p), refs[k]) for k, p in PARAMETER_SETS.items()}
            ev.evaluate(TUNED)  # warm (the certifier is built on first use)
            whole, phases = [], []
            phased = _one_blas_thread(phase_cpu)  # as evaluate runs: BLAS on one thread
            for _ in range(repeats):
                c0 = time.thread_time()
                ev.evaluate(TUNED)
                whole.append(time.thread_time() - c0)
                phases.append(phased(ev, TUNED))
        floor_ns = {"washout": bare_step_ns(variant.washout),  # the order it was built with
                    "hexapod": bare_step_ns(variant.platforms["hexapod"])}
        steps = trace.n_samples - 1
        floor_ms = 1e-6 * steps * sum(f["step_ns"] for f in floor_ns.values())
        cpu_ms = {k: 1e3 * med(x[k] for x in phases) for k in phases[0]}
        entry = {
            "cpu_median_ms": 1e3 * med(whole),
            "within_goal": 1e3 * med(whole) <= OBJECTIVE_GOAL_MS,
            "phases_cpu_median_ms": cpu_ms,
            "phases_sum_ms": sum(cpu_ms.values()),
            "floor_model_arithmetic_ms": floor_ms,
            "floor_per_step_ns": floor_ns,
            "fmu_stepping_over_floor": cpu_ms["fmu_stepping"] / floor_ms,
            "accuracy_vs_1ms_rk4": acc,
            "fitness_within_accuracy": all(a["fitness_relative"] <= OBJECTIVE_ACCURACY
                                           for a in acc.values()),
        }
        out[arm] = entry
        label = "default build (washout RK2, hexapod RK4)" if arm == "default" else \
            "RK2 in both FMUs"
        print(f"objective, {label}: {entry['cpu_median_ms']:.2f} ms CPU per 90 s lap (goal <= "
              f"{OBJECTIVE_GOAL_MS:g}: {'met' if entry['within_goal'] else 'NOT met'}); "
              + ", ".join(f"{k} {v:.2f}" for k, v in cpu_ms.items())
              + f" ms; floor of the FMU stepping (the models' arithmetic) {floor_ms:.2f} ms "
              f"(stepping {entry['fmu_stepping_over_floor']:.2f}x it); fitness vs 1 ms: "
              f"{acc['tuned']['fitness_relative']:.1e} (tuned), "
              f"{acc['defaults']['fitness_relative']:.1e} (defaults; goal <= "
              f"{OBJECTIVE_ACCURACY:g}), fidelity {acc['tuned']['fidelity_relative']:.1e}, "
              f"{acc['defaults']['fidelity_relative']:.1e}", flush=True)
    return out


def _rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--memory-evaluations", type=int, default=10_000)
    ap.add_argument("--sections", nargs="+", choices=("platforms", "objective"),
                    default=["platforms", "objective"])
    args = ap.parse_args()
    folder = scratch()
    trace = trace_90s(folder)
    fmus = build_variants(folder, {"rk2": BuildOptions(rk_order=2)},
                          today="platforms" in args.sections)
    results = RESULTS / "evaluation.json"
    kept = json.loads(results.read_text()) if results.exists() else {}
    if "platforms" not in args.sections:
        figures = {**kept, "objective": objective_figures(fmus, trace, args.repeats),
                   "machine_objective": machine()}
        results.write_text(json.dumps(figures, indent=2) + "\n")
        print(json.dumps(figures["objective"], indent=2))
        return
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
    if "objective" in args.sections:
        figures["objective"] = objective_figures(fmus, trace, args.repeats)
        figures["machine_objective"] = machine()
    figures["machine_after"] = machine()
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "evaluation.json").write_text(json.dumps(figures, indent=2) + "\n")
    print(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
