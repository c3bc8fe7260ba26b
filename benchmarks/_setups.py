"""What the evaluation benchmarks share: the 90 s trace, the parameter sets, the FMU variants
("today" and "new"), CPU-time measurement and the accuracy figures against a 1 ms-step
reference.

"today" is the evaluation as it was before issue 17: the platforms integrate their pose
(``J(q) der(q) = l_dot`` in every right-hand side; ``MCAPlatforms.*PoseSpace``, and for the
vendor-like hexapod the same model on that base, written to a temporary library), compiled
as then (``LEGACY_BUILD``: ``-O2``, libm ``fmin``/``fmax``), RK4 sub-steps 2.5 ms (washout)
and 5 ms (platform). "new" is the leg-space platforms (pose by Newton forward kinematics),
the default build and 10 ms sub-steps in both FMUs. Both run through today's C master loop
and Python code: the master-loop, output and kinematics changes help both arms alike.
"""

from __future__ import annotations

import os
import shutil
import statistics
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mcatune.builder import DEFAULT_BUILD, LEGACY_BUILD, BuildOptions, build_fmu
from mcatune.builder.build import DEFAULT_MODELICA_DIR
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.evaluation.results import EvaluationResult
from mcatune.signals.traces import Trace, load_trace, save_trace, trace_from_arrays

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
VENDOR_MAPPING = ROOT / "fmus" / "vendor_example.toml"

TUNED = {
    "ta_scale_x": 0.38774525599668913, "ta_scale_y": 0.13199251603962386,
    "thpf_wn_x": 6.232899103824542, "thpf_wn_y": 9.780631578891244,
    "lpf_wn_x": 33.996843747627835, "lpf_wn_y": 40.62799071730516,
    "tc_tilt_scale_x": 0.031878554819980434, "tc_tilt_scale_y": 1.4668520954389217,
}
"""A feasible set (never at a stroke end on the 90 s trace): the best of a CMA-ES run of
``configs/demo.toml`` (the demo's eight genes, the others at their defaults)."""

PARAMETER_SETS = {"defaults": {}, "tuned": TUNED}
"""The washout defaults reach the hexapod's stroke ends for ~76 s of the 90 s (infeasible:
their fitness carries the workspace constraint's offset); the tuned set never does."""

PLATFORMS = {
    # name: (new model, today's model, mapping)
    "hexapod": ("MCAPlatforms.Hexapod6DOF", "MCAPlatforms.Hexapod6DOFPoseSpace", None),
    "rig3dof": ("MCAPlatforms.Rig3DOF", "MCAPlatforms.Rig3DOFPoseSpace", None),
    "vendor": ("MCAPlatforms.VendorLikeHexapod", "VendorLikeHexapodPoseSpace", VENDOR_MAPPING),
}
TODAY_STEPS_S = (0.0025, 0.005)
NEW_STEPS_S = (0.01, 0.01)
REFERENCE_STEPS_S = (0.001, 0.001)


def trace_90s(folder: Path) -> Trace:
    """The first 90 s (9,001 samples at 100 Hz) of the bundled GT-car lap, saved in
    ``folder`` (the evaluation setup wants a path)."""
    lap = load_trace(ROOT / "traces" / "lap_gt_car.csv")
    n = int(round(90.0 / lap.dt_s)) + 1
    path = folder / "lap_90s.csv"
    save_trace(trace_from_arrays(lap.time_s[:n], lap.motion[:n], "lap_gt_car first 90 s"), path)
    return load_trace(path)


def _today_library(folder: Path) -> Path:
    """A copy of ``mcatune/modelica/`` with the vendor-like hexapod on the pose-space base, as the
    model was before issue 17 (all else unchanged)."""
    lib = folder / "modelica"
    shutil.copytree(DEFAULT_MODELICA_DIR, lib)
    vendor = lib / "MCAPlatforms" / "VendorLikeHexapod.mo"
    text = vendor.read_text()
    text = text.replace("model VendorLikeHexapod", "model VendorLikeHexapodPoseSpace", 1)
    text = text.replace("extends HexapodBase;", "extends HexapodPoseSpaceBase;", 1)
    text = text.replace("end VendorLikeHexapod;", "end VendorLikeHexapodPoseSpace;", 1)
    (lib / "MCAPlatforms" / "VendorLikeHexapodPoseSpace.mo").write_text(text)
    return lib


@dataclass
class Fmus:
    """Built FMUs of one variant: the washout and a platform per name of PLATFORMS."""

    washout: Path
    platforms: dict[str, Path]


def build_variants(folder: Path, options: dict[str, BuildOptions] | None = None,
                   today: bool = True) -> dict[str, Fmus]:
    """``{"today": ..., "new": ...}`` built into ``folder`` (plus one variant per entry of
    ``options``: the new models with those build options; ``today=False``: without the
    "today" variant)."""
    lib = _today_library(folder)
    out: dict[str, Fmus] = {}

    def build(tag: str, opts: BuildOptions, which: int) -> Fmus:
        d = folder / tag
        models = {k: v[which] for k, v in PLATFORMS.items()}
        return Fmus(build_fmu("MCATune.ClassicalWashout", lib, d, options=opts),
                    {k: build_fmu(m if "." in m else f"MCAPlatforms.{m}", lib, d, options=opts)
                     for k, m in models.items()})

    if today:
        out["today"] = build("today", LEGACY_BUILD, 1)
    out["new"] = build("new", DEFAULT_BUILD, 0)
    for tag, opts in (options or {}).items():
        out[tag] = build(tag, opts, 0)
    return out


def make_evaluator(fmus: Fmus, platform: str, trace: Trace, steps_s: tuple[float, float],
                   washout_fmu: Path | None = None) -> Evaluator:
    mapping = PLATFORMS[platform][2]
    setup = EvaluationSetup(
        washout_fmu=washout_fmu or fmus.washout, platform_fmu=fmus.platforms[platform],
        trace_path=Path(trace.name), platform_mapping=mapping,
        washout_solver_step_s=steps_s[0], platform_solver_step_s=steps_s[1])
    return Evaluator(setup, trace)


def timed(ev: Evaluator, params: dict[str, float]) -> tuple[EvaluationResult, float, float]:
    """One evaluation: (result, CPU seconds of this thread, wall seconds)."""
    c0, w0 = time.thread_time(), time.perf_counter()
    res = ev.evaluate(params)
    return res, time.thread_time() - c0, time.perf_counter() - w0


def interleaved(evaluators: dict[str, Evaluator], params: dict[str, float], repeats: int
                ) -> dict[str, dict[str, float]]:
    """Medians (ms) of CPU time, wall time and the evaluation phases per evaluator, the
    evaluators taking turns so that a change of the machine's load hits all alike; then
    ``consecutive_cpu_median_ms``: the same number of evaluations of one evaluator in a
    row, as a tuning worker runs them (turns with another FMU pair evict each other's code
    and data from the caches, which costs the small new evaluation ~1 ms)."""
    for ev in evaluators.values():
        ev.evaluate(params)  # warm-up
    cpu: dict[str, list[float]] = {k: [] for k in evaluators}
    wall: dict[str, list[float]] = {k: [] for k in evaluators}
    phases: dict[str, list[dict[str, float]]] = {k: [] for k in evaluators}
    for _ in range(repeats):
        for k, ev in evaluators.items():
            res, c, w = timed(ev, params)
            cpu[k].append(c)
            wall[k].append(w)
            phases[k].append(res.timings_s)
    consecutive: dict[str, list[float]] = {k: [] for k in evaluators}
    for k, ev in evaluators.items():
        for _ in range(repeats):
            consecutive[k].append(timed(ev, params)[1])
    out = {}
    for k in evaluators:
        out[k] = {"cpu_median_ms": 1e3 * statistics.median(cpu[k]),
                  "consecutive_cpu_median_ms": 1e3 * statistics.median(consecutive[k]),
                  "cpu_min_ms": 1e3 * min(cpu[k]),
                  "wall_median_ms": 1e3 * statistics.median(wall[k]),
                  **{f"{p}_wall_median_ms": 1e3 * statistics.median(x[p] for x in phases[k])
                     for p in phases[k][0]}}
    return out


def accuracy(res: EvaluationResult, ref: EvaluationResult) -> dict[str, float]:
    """Differences from the reference: fidelity and fitness (relative), the largest
    absolute differences of the actual pose (m or rad), the felt signals (m/s^2 or rad/s)
    and the commanded pose."""
    return {
        "fidelity_relative": abs(res.fidelity - ref.fidelity) / abs(ref.fidelity),
        "fitness_relative": abs(res.fitness - ref.fitness) / abs(ref.fitness),
        "pose_max_abs": float(np.max(np.abs(res.actual_pose - ref.actual_pose))),
        "felt_max_abs": float(np.max(np.abs(res.felt - ref.felt))),
        "commanded_pose_max_abs": float(np.max(np.abs(res.commanded_pose
                                                      - ref.commanded_pose))),
        "feasible": bool(res.workspace_use.feasible),
        "reference_feasible": bool(ref.workspace_use.feasible),
    }


def machine() -> dict[str, object]:
    import platform

    return {"python": platform.python_version(), "machine": platform.machine(),
            "cpus": os.cpu_count(), "load_average_1_5_15": [round(x, 2) for x in os.getloadavg()]}


def scratch() -> Path:
    return Path(tempfile.mkdtemp(prefix="mcatune-bench-"))
