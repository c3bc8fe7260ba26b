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

``--section ops`` (issue 26 goal 5, "fewer operations per step"): the project's default
builds of this tree ("after") against those of the exporter of git revision
``--baseline`` ("before", its ``mcatune`` package extracted with ``git archive`` and run in
a child process), for the washout and the hexapod on the 90 s lap: per FMU, instructions
per communication step (callgrind, load-independent), CPU ns per step and the calls of
each generated function per step (``_bare_loop.shell_step_ns``: the FMU alone, driven from
C as the evaluation's master loop drives it; ``_bare_loop.shell_step_runner``: each arm's
harness loaded once, ``--rounds`` runs of the lap taking turns, median and minimum); per
evaluation,
with the demo's objective terms (``evaluation.objective_setup``), the CPU time of the FMU
stepping and of the whole evaluation (arms taking turns, medians); and the accuracy of each
arm at 10 ms sub-steps against RK4 builds (``BuildOptions(rk_order=4)``, this tree's
exporter) at 1 ms sub-steps in both FMUs, for the washout defaults and the tuned set, on the
lap and ``traces/aircraft_c172_turns_climb.csv``. Written to benchmarks/results/step_ops.json
(``--output``). Session 32 (the kept Newton Jacobian): ``--baseline e893d5c~1 --output
newton.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _bare_loop import (  # noqa: E402
    shell_step_instructions,
    shell_step_ns,
    shell_step_runner,
)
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


WASHOUT_IN = ["f_x", "f_y", "f_z", "w_x", "w_y", "w_z"]
HEXAPOD_IN = ["cmd_x", "cmd_y", "cmd_z", "cmd_roll", "cmd_pitch", "cmd_yaw"]
OPS_MODELS = {"washout": "MCATune.ClassicalWashout", "hexapod": "MCAPlatforms.Hexapod6DOF"}
ROOT = Path(__file__).resolve().parents[1]


def _build_at(rev: str, folder: Path) -> dict[str, Path]:
    """The default builds of OPS_MODELS by the exporter of git revision ``rev``."""
    import subprocess

    src = folder / "src"
    src.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "mcatune"],
                             capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    code = ("import sys; from mcatune.builder import build_fmu\n"
            "for m in sys.argv[2:]: print(build_fmu(m, out_dir=sys.argv[1]))")
    subprocess.run([sys.executable, "-c", code, str(folder / "fmus"), *OPS_MODELS.values()],
                   cwd=src, check=True, capture_output=True,
                   env={**os.environ, "PYTHONPATH": str(src)})
    return {k: folder / "fmus" / f"{m.split('.')[-1]}.fmu" for k, m in OPS_MODELS.items()}


def _outputs(fmu: Path) -> list[str]:
    from fmpy import read_model_description

    return [v.name for v in read_model_description(str(fmu)).modelVariables
            if v.causality == "output"]


def ops(args) -> None:
    """The ``ops`` section (module docstring)."""
    import statistics

    from _setups import Fmus
    from evaluation import objective_setup, phase_cpu

    from mcatune.builder import build_fmu
    from mcatune.evaluation.evaluate import Evaluator
    from mcatune.signals.traces import load_trace

    folder = scratch()
    lap = trace_90s(folder)
    arms = {"before": _build_at(args.baseline, folder / "before"),
            "after": {k: build_fmu(m, out_dir=folder / "after") for k, m in OPS_MODELS.items()}}
    fmus = {a: Fmus(f["washout"], {"hexapod": f["hexapod"]}) for a, f in arms.items()}
    figures: dict[str, object] = {"machine_before": machine(), "baseline": args.baseline,
                                  "trace": "lap_gt_car first 90 s", "steps_s": [CHEAP_S] * 2}
    u = np.asarray(lap.motion)
    first = shell_step_ns(arms["before"]["washout"], u, WASHOUT_IN,
                          _outputs(arms["before"]["washout"]), TUNED, CHEAP_S, 1)
    drive = {"washout": (u, WASHOUT_IN, TUNED),
             "hexapod": (first["outputs"][:, :6], HEXAPOD_IN, {})}
    per_fmu: dict[str, dict] = {a: {} for a in arms}
    runners = {}
    for a, f in arms.items():
        for k, (inp, names, params) in drive.items():
            r = shell_step_ns(f[k], inp, names, _outputs(f[k]), params, CHEAP_S, 1)
            per_fmu[a][k] = {
                "calls_per_step": r["calls_per_step"],
                "instructions_per_step": shell_step_instructions(
                    f[k], inp, names, _outputs(f[k]), params, CHEAP_S)}
            runners[(a, k)] = shell_step_runner(f[k], inp, names, _outputs(f[k]), params,
                                                CHEAP_S, folder / "runners" / a / k)
    ns: dict[tuple[str, str], list[float]] = {key: [] for key in runners}
    for _ in range(args.rounds):  # one run of the lap per FMU and arm, taking turns
        for key, run in runners.items():
            ns[key].append(run())
    for (a, k), v in ns.items():
        per_fmu[a][k]["cpu_ns_per_step_median"] = statistics.median(v)
        per_fmu[a][k]["cpu_ns_per_step_min"] = min(v)
    for k in drive:
        per_fmu.setdefault("after_over_before", {})[k] = {
            "instructions": per_fmu["after"][k]["instructions_per_step"]
            / per_fmu["before"][k]["instructions_per_step"],
            "cpu": per_fmu["after"][k]["cpu_ns_per_step_median"]
            / per_fmu["before"][k]["cpu_ns_per_step_median"],
            "cpu_min": per_fmu["after"][k]["cpu_ns_per_step_min"]
            / per_fmu["before"][k]["cpu_ns_per_step_min"]}
    figures["per_fmu"] = per_fmu
    evs = {a: Evaluator(objective_setup(f, lap, (CHEAP_S, CHEAP_S)), lap)
           for a, f in fmus.items()}
    for ev in evs.values():
        ev.evaluate(TUNED)
    stepping = {a: [] for a in evs}
    whole = {a: [] for a in evs}
    for _ in range(args.repeats):
        for a, ev in evs.items():
            stepping[a].append(1e3 * phase_cpu(ev, TUNED)["fmu_stepping"])
            c0 = time.thread_time()
            ev.evaluate(TUNED)
            whole[a].append(1e3 * (time.thread_time() - c0))
    figures["evaluation_cpu_ms"] = {
        a: {"fmu_stepping_median": statistics.median(stepping[a]),
            "whole_median": statistics.median(whole[a])} for a in evs}
    accuracy_figures: dict[str, object] = {}
    rk4 = {k: build_fmu(m, out_dir=folder / "rk4", options=BuildOptions(rk_order=4))
           for k, m in OPS_MODELS.items()}
    reference = Fmus(rk4["washout"], {"hexapod": rk4["hexapod"]})
    for name, trace in (("lap", lap), ("c172", load_trace(
            ROOT / "traces" / "aircraft_c172_turns_climb.csv"))):
        with Evaluator(objective_setup(reference, trace, (FINE_S, FINE_S)), trace) as ref:
            refs = {s: ref.evaluate(p) for s, p in PARAMETER_SETS.items()}
        for a, f in fmus.items():
            with Evaluator(objective_setup(f, trace, (CHEAP_S, CHEAP_S)), trace) as ev:
                accuracy_figures.setdefault(name, {})[a] = {
                    s: accuracy(ev.evaluate(p), refs[s]) for s, p in PARAMETER_SETS.items()}
    figures["accuracy_vs_1ms_rk4"] = accuracy_figures
    for ev in evs.values():
        ev.close()
    figures["machine_after"] = machine()
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / args.output).write_text(json.dumps(figures, indent=2) + "\n")
    print(json.dumps(figures, indent=2))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--tolerance", type=float, default=1e-5)
    ap.add_argument("--section", choices=("substeps", "ops"), default="substeps")
    ap.add_argument("--baseline", default="690fc16~1",
                    help="ops: the git revision whose exporter builds the 'before' arm")
    ap.add_argument("--rounds", type=int, default=41,
                    help="ops: runs of the lap per FMU and arm, taking turns")
    ap.add_argument("--output", default="step_ops.json",
                    help="ops: the file under benchmarks/results/ to write")
    args = ap.parse_args()
    if args.section == "ops":
        ops(args)
        return
    folder = scratch()
    trace = trace_90s(folder)
    # "rk4": RK4 in every FMU (the default build integrates the ClassicalWashout with the
    # explicit midpoint rule since issue 26: its declared order)
    fmus = build_variants(folder, {"rk2": BuildOptions(rk_order=2),
                                   "rk4": BuildOptions(rk_order=4)})
    figures: dict[str, object] = {"machine_before": machine(), "tolerance": args.tolerance,
                                  "reference_steps_s": [FINE_S, FINE_S]}
    # (which FMU varies, platform, variant of the varied FMU)
    studies = [("washout", "hexapod", "new"), ("platform", "hexapod", "new"),
               ("platform", "rig3dof", "new"), ("platform", "hexapod", "today"),
               ("platform", "rig3dof", "today")]
    for which, platform, variant in studies:
        key = f"{which} ({platform}, {variant})" if which == "platform" else "washout"
        ref_ev = make_evaluator(fmus["rk4" if variant == "new" else variant], platform, trace,
                                (FINE_S, FINE_S))
        refs = {s: ref_ev.evaluate(p) for s, p in PARAMETER_SETS.items()}
        ref_ev.close()
        cases = [("rk4" if variant == "new" else variant, "RK4", h) for h in STEPS_S]
        if variant == "new":
            cases += [("rk2", "RK2", h) for h in RK2_STEPS_S]
        study: dict[str, object] = {}
        timing_evs = {}
        for var, method, h in cases:
            acc_steps = (h, FINE_S) if which == "washout" else (FINE_S, h)
            cost_steps = (h, CHEAP_S) if which == "washout" else (CHEAP_S, h)
            plat_fmus = fmus["rk4"] if which == "washout" else fmus[var]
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
