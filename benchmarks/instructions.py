"""Benchmark: instructions per evaluation, counted by callgrind (load-independent), with the
split by phase and by code object, and the CPU time they take on this host.

CPU time on the shared 2-core host varies by up to 60 % between runs minutes apart; the
number of instructions an evaluation executes does not depend on the load. ``perf stat -e
instructions`` is not available here (the virtual machine exposes no hardware counters:
"<not supported>"), so the count comes from ``valgrind --tool=callgrind``, which counts
every instruction the process executes, whatever runs beside it.

What is counted: one evaluation of the 90 s lap (9,001 samples) with the tuned parameter
set, through the washout and each platform (hexapod, 3-DoF rig, vendor-like hexapod through
its mapping), exactly as ``benchmarks/evaluation.py`` times it ("new" arm: leg-space
platforms, default build, 10 ms sub-steps). A worker process runs under callgrind with
instrumentation off until two warm-up evaluations are done, then:

- ``evaluation``: ``--repeats`` whole evaluations, each between a zeroing and a dump of
  the counters (client requests of ``valgrind/callgrind.h``, through a small C library
  compiled here); the median is the figure.
- the phases: ``--repeats`` more evaluations with the functions ``Evaluator._run`` calls
  wrapped so that the counters are dumped on every entry and exit (a stack: a nested phase
  is taken out of its parent): ``fmu_reset`` (the FMUs' reset and initialisation),
  ``c_loop`` (the master loop in C: both FMUs stepped over the trace), ``master_setup``
  (``run_coupled``'s checks and allocations around it), ``decode`` (the platform's record
  to contract signals), ``kinematics`` (the felt motion), ``indicators`` (table and
  combination), ``workspace`` (figures and the workspace rule) and ``glue`` (the rest of
  the evaluation: parameter checks, the result object). The wrappers add a few thousand
  instructions per phase (the ctypes calls), far below the figures.
- per code object (self cost, summed over the phases): the washout FMU, the platform FMU,
  the C loop, libm, numpy, pandas, the Python interpreter, libc, other.

Caveats: valgrind emulates a CPU without AVX-512, so numpy's SIMD kernels run their AVX2
versions under it (on this host they use AVX-512 natively): numpy's share is counted for
AVX2 code. ``OPENBLAS_NUM_THREADS=1`` and ``PYTHONHASHSEED=0`` are set for the counted
worker only (idle BLAS threads would spin and be counted; hash seeds change dict layouts).

CPU time: ``--timing-rounds`` rounds, each running a timing worker process per arm (the
arms taking turns), each timing ``--timing-repeats`` consecutive evaluations per platform
(``time.thread_time``, after three warm-up evaluations), and the minor page faults per
evaluation (``getrusage``); medians over the rounds. ns per instruction = CPU ms /
instructions. ``--baseline REV`` adds an arm: the ``mcatune`` package of git revision REV
(extracted with ``git archive``), the same FMU files (or those of ``--baseline-fmu-dir``)
and worker, counted and timed the same way, to measure what a change of the Python or
C-loop code (or of the build) gave.

Run: .venv/bin/python benchmarks/instructions.py [--baseline REV] [--repeats 3]
Figures are printed and written to benchmarks/results/instructions.json (``--output``).
The committed runs: ``--revision R --baseline 0f33a65 --baseline-fmu-dir D`` (this round's
code and build against the code and FMUs before it, D built with the flags of then:
instructions.json) and ``--revision R --baseline R --fmu-dir N --baseline-fmu-dir D`` (the
same code, the build flags alone: build_flags.json).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _setups import (  # noqa: E402
    NEW_STEPS_S,
    PLATFORMS,
    RESULTS,
    ROOT,
    TUNED,
    Fmus,
    machine,
    make_evaluator,
)

MARKS_C = r"""
#include <valgrind/callgrind.h>
void cg_start(void) { CALLGRIND_START_INSTRUMENTATION; }
void cg_stop(void) { CALLGRIND_STOP_INSTRUMENTATION; }
void cg_zero(void) { CALLGRIND_ZERO_STATS; }
void cg_dump(const char *label) { CALLGRIND_DUMP_STATS_AT(label); }
"""
PHASES = ("fmu_reset", "c_loop", "master_setup", "decode", "kinematics", "indicators",
          "workspace", "glue")
TOP_FUNCTIONS = 25
"""Functions listed by their own (self) instructions in one whole evaluation."""
OBJECTS = ("washout FMU", "platform FMU", "C loop", "libm", "numpy", "pandas", "python",
           "libc", "other")


# -- the worker (under callgrind, or timing) ---------------------------------------------

def _fmus(fmu_dir: Path) -> Fmus:
    return Fmus(fmu_dir / "ClassicalWashout.fmu",
                {k: fmu_dir / f"{m.split('.')[-1]}.fmu" for k, (m, _, _) in PLATFORMS.items()})


def _trace(fmu_dir: Path):
    from mcatune.signals.traces import load_trace

    return load_trace(fmu_dir / "lap_90s.csv")


def _install_phase_marks(mark) -> None:
    """Wrap what ``Evaluator._run`` calls so that every entry and exit dumps the counters
    under the phase that was running (module docstring)."""
    import mcatune.evaluation.evaluate as evaluate
    import mcatune.fmu.binding as binding
    import mcatune.fmu.master as master
    from mcatune.evaluation.fitness_spec import FitnessSpec
    from mcatune.evaluation.workspace import WorkspaceSpec
    from mcatune.fmu.binding import PlatformBinding
    from mcatune.fmu.instance import FmuInstance

    stack: list[str] = []

    def wrap(fn, phase):
        def wrapped(*args, **kwargs):
            mark(stack[-1] if stack else "outside")
            stack.append(phase)
            try:
                return fn(*args, **kwargs)
            finally:
                mark(phase)
                stack.pop()
        return wrapped

    evaluate.Evaluator.evaluate = wrap(evaluate.Evaluator.evaluate, "glue")
    FmuInstance.reset_and_initialize = wrap(FmuInstance.reset_and_initialize, "fmu_reset")
    binding.run_coupled = wrap(master.run_coupled, "master_setup")
    master._loop_c = wrap(master._loop_c, "c_loop")
    PlatformBinding.decode = wrap(PlatformBinding.decode, "decode")
    evaluate.felt_motion = wrap(evaluate.felt_motion, "kinematics")
    FitnessSpec.table = wrap(FitnessSpec.table, "indicators")
    FitnessSpec.combine = wrap(FitnessSpec.combine, "indicators")
    evaluate.measure = wrap(evaluate.measure, "workspace")
    WorkspaceSpec.fitness = wrap(WorkspaceSpec.fitness, "workspace")


def count_worker(args: argparse.Namespace) -> None:
    import ctypes

    marks = ctypes.CDLL(args.marks)
    ev = make_evaluator(_fmus(args.fmu_dir), args.platform, _trace(args.fmu_dir),
                        NEW_STEPS_S)
    for _ in range(2):
        ev.evaluate(TUNED)
    marks.cg_start()
    for _ in range(args.repeats):
        marks.cg_zero()
        ev.evaluate(TUNED)
        marks.cg_dump(b"evaluation")
    _install_phase_marks(lambda label: marks.cg_dump(label.encode()))
    for _ in range(args.repeats):
        ev.evaluate(TUNED)
    marks.cg_stop()
    ev.close()


def time_worker(args: argparse.Namespace) -> None:
    """CPU ms (median) and minor page faults per evaluation, per platform, in a row."""
    import resource

    trace = _trace(args.fmu_dir)
    out: dict[str, dict[str, float]] = {"cpu_ms": {}, "minor_faults": {}}
    for name in args.platforms:
        with make_evaluator(_fmus(args.fmu_dir), name, trace, NEW_STEPS_S) as ev:
            for _ in range(3):
                ev.evaluate(TUNED)
            cpu = []
            faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
            for _ in range(args.repeats):
                c0 = time.thread_time()
                ev.evaluate(TUNED)
                cpu.append(time.thread_time() - c0)
            faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
            out["cpu_ms"][name] = 1e3 * statistics.median(cpu)
            out["minor_faults"][name] = faults / args.repeats
    print(json.dumps(out))


# -- reading callgrind's dumps -----------------------------------------------------------

def _object_kind(path: str, platform_stem: str) -> str:
    base = os.path.basename(path)
    if base.startswith("ClassicalWashout"):
        return "washout FMU"
    if base.startswith(platform_stem):
        return "platform FMU"
    if base.startswith(("cosim_loop", "libffi")):
        # callgrind books cosim_run's own instructions to libffi's frame that calls it
        # (ffi_call enters it without a call it recognises): ~300 per step, the C loop's
        return "C loop"
    if base.startswith("libm.") or base.startswith("libm-"):
        return "libm"
    if "numpy" in path or "openblas" in base:
        return "numpy"
    if "pandas" in path:
        return "pandas"
    if "python" in base:
        return "python"
    if base.startswith(("libc.", "libc-", "ld-linux")):
        return "libc"
    return "other"


def parse_dump(path: Path, platform_stem: str) -> dict[str, object]:
    """One callgrind dump: its label (the client request's), total instructions, the
    self instructions per code object kind (:data:`OBJECTS`) and per function ("object
    file: function")."""
    label, total = "", 0
    by_kind = dict.fromkeys(OBJECTS, 0)
    by_fn: dict[str, int] = {}
    kind, obj, fn = "other", "", ""
    skip_next = False
    with open(path, errors="replace") as f:
        for line in f:
            c = line[:1]
            if c.isdigit() or c in "+-*":
                if skip_next:  # the inclusive cost of a call: not this function's own
                    skip_next = False
                    continue
                parts = line.split()
                if len(parts) > 1:
                    by_kind[kind] += int(parts[1])
                    key = f"{obj}: {fn}"
                    by_fn[key] = by_fn.get(key, 0) + int(parts[1])
            elif line.startswith("ob="):  # names uncompressed (--compress-strings=no)
                obj = line[3:].strip()
                kind = _object_kind(obj, platform_stem)
                obj = os.path.basename(obj)
            elif line.startswith("fn="):
                fn = line[3:].strip()
            elif line.startswith("calls="):
                skip_next = True
            elif line.startswith("desc: Trigger: Client Request:"):
                label = line.split(":", 2)[2].strip().removeprefix("Client Request:").strip()
            elif line.startswith("totals:"):
                total = int(line.split()[1])
    return {"label": label, "total": total, "objects": by_kind, "functions": by_fn}


def _run_counting(fmu_dir: Path, marks: Path, platform: str, repeats: int, out_dir: Path,
                  pythonpath: str | None) -> dict[str, object]:
    out_dir.mkdir(parents=True, exist_ok=True)
    for old in out_dir.glob("cg.out*"):
        old.unlink()
    env = {**os.environ, "PYTHONHASHSEED": "0", "OPENBLAS_NUM_THREADS": "1"}
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    cmd = ["valgrind", "--tool=callgrind", "--instr-atstart=no", "--compress-strings=no",
           f"--callgrind-out-file={out_dir / 'cg.out'}", sys.executable, __file__,
           "--count-worker", "--platform", platform, "--fmu-dir", str(fmu_dir),
           "--marks", str(marks), "--repeats", str(repeats)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"callgrind worker failed: {proc.stderr[-2000:]}")
    stem = PLATFORMS[platform][0].split(".")[-1]
    dumps = [parse_dump(p, stem) for p in sorted(out_dir.glob("cg.out.*"),
                                                 key=lambda p: int(p.suffix[1:]))]
    whole = [d["total"] for d in dumps if d["label"] == "evaluation"]
    last = [d for d in dumps if d["label"] == "evaluation"][-1]["functions"]
    top = dict(sorted(last.items(), key=lambda kv: -kv[1])[:TOP_FUNCTIONS])
    # the phase runs: group the dumps of each evaluation (an evaluation starts at a mark
    # labelled "outside" and ends at its last "glue")
    per_eval: list[dict[str, int]] = []
    objects: list[dict[str, int]] = []
    current: dict[str, int] | None = None
    for d in dumps:
        if d["label"] == "evaluation":
            continue
        if d["label"] == "outside":
            current = dict.fromkeys(PHASES, 0)
            per_eval.append(current)
            objects.append(dict.fromkeys(OBJECTS, 0))
            continue
        if current is None or d["label"] not in current:
            continue
        current[d["label"]] += d["total"]
        for k, v in d["objects"].items():
            objects[-1][k] += v
    med = statistics.median
    return {
        "evaluation_instructions": med(whole),
        "evaluation_instructions_min_max": [min(whole), max(whole)],
        "phases": {p: med(e[p] for e in per_eval) for p in PHASES},
        "phases_sum": med(sum(e.values()) for e in per_eval),
        "objects": {k: med(o[k] for o in objects) for k in OBJECTS},
        "top_functions_self": top,
    }


def _extract(rev: str, folder: Path) -> Path:
    """The ``mcatune`` package of git revision ``rev`` under ``folder`` (git archive)."""
    folder.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "mcatune"],
                             capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    return folder


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3,
                    help="counted evaluations per platform (whole, and again by phase)")
    ap.add_argument("--timing-rounds", type=int, default=5)
    ap.add_argument("--timing-repeats", type=int, default=21)
    ap.add_argument("--baseline", help="a git revision to count and time beside this tree")
    ap.add_argument("--revision", help="count and time this git revision as the 'now' arm "
                    "(default: the working tree, with whatever is uncommitted in it)")
    ap.add_argument("--fmu-dir", type=Path, help="reuse FMUs built there (and its trace)")
    ap.add_argument("--baseline-fmu-dir", type=Path,
                    help="the baseline arm's FMUs (and trace), e.g. built with other flags "
                    "(default: the same FMUs as the 'now' arm)")
    ap.add_argument("--platforms", nargs="*", default=list(PLATFORMS))
    ap.add_argument("--output", default="instructions.json",
                    help="file name under benchmarks/results/")
    ap.add_argument("--count-worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--time-worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--platform", help=argparse.SUPPRESS)
    ap.add_argument("--marks", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.count_worker:
        return count_worker(args)
    if args.time_worker:
        return time_worker(args)

    from _setups import build_variants, scratch, trace_90s

    from mcatune.fmu.master import compiled_library

    folder = scratch()
    if args.fmu_dir is None:
        trace_90s(folder)
        built = build_variants(folder, today=False)["new"]
        args.fmu_dir = built.washout.parent
        (folder / "lap_90s.csv").replace(args.fmu_dir / "lap_90s.csv")
    marks_src = folder / "callgrind_marks.c"
    marks_src.write_text(MARKS_C)
    marks = Path(compiled_library(marks_src, "callgrind marks")._name)
    # arm: (PYTHONPATH of its mcatune or None for this tree, its FMU folder)
    arms = {"now": (None if not args.revision
                    else str(_extract(args.revision, folder / "revision")), args.fmu_dir)}
    if args.baseline:
        arms[f"baseline {args.baseline}"] = (str(_extract(args.baseline, folder / "baseline")),
                                             args.baseline_fmu_dir or args.fmu_dir)
    figures: dict[str, object] = {"machine_before": machine(), "repeats": args.repeats,
                                  "parameters": "tuned", "arms": list(arms),
                                  "now": args.revision or "working tree",
                                  "baseline": args.baseline,
                                  "fmu_dirs": {a: str(d) for a, (_, d) in arms.items()}}

    counted: dict[str, dict[str, object]] = {arm: {} for arm in arms}
    for name in args.platforms:
        for arm, (path, fmu_dir) in arms.items():
            c = _run_counting(fmu_dir, marks, name, args.repeats,
                              folder / "cg" / arm.replace(" ", "_") / name, path)
            counted[arm][name] = c
            print(f"{arm} {name}: {c['evaluation_instructions'] / 1e6:.2f} M instructions "
                  f"per evaluation; phases (M) " + ", ".join(
                      f"{p} {v / 1e6:.2f}" for p, v in c["phases"].items()), flush=True)

    cpu: dict[str, dict[str, list[float]]] = {arm: {} for arm in arms}
    faults: dict[str, dict[str, list[float]]] = {arm: {} for arm in arms}
    loads = []
    for _ in range(args.timing_rounds):
        for arm, (path, fmu_dir) in arms.items():
            env = dict(os.environ)
            if path:
                env["PYTHONPATH"] = path
            out = subprocess.run(
                [sys.executable, __file__, "--time-worker", "--fmu-dir", str(fmu_dir),
                 "--repeats", str(args.timing_repeats), "--platforms", *args.platforms],
                env=env, capture_output=True, text=True, check=True).stdout
            worker = json.loads(out.strip().splitlines()[-1])
            for name, ms in worker["cpu_ms"].items():
                cpu[arm].setdefault(name, []).append(ms)
                faults[arm].setdefault(name, []).append(worker["minor_faults"][name])
            loads.append(os.getloadavg()[0])
    result: dict[str, object] = {}
    for arm in arms:
        result[arm] = {}
        for name in args.platforms:
            c = counted[arm][name]
            ms = statistics.median(cpu[arm][name])
            ins = c["evaluation_instructions"]
            result[arm][name] = {
                **c, "cpu_ms_median": ms, "cpu_ms_rounds": cpu[arm][name],
                "minor_page_faults_per_evaluation": statistics.median(faults[arm][name]),
                "ns_per_instruction": 1e6 * ms / ins,
                "phases_ms_at_the_mean_rate": {p: v * ms / ins for p, v in c["phases"].items()},
            }
            print(f"{arm} {name}: {ins / 1e6:.2f} M instructions, CPU {ms:.2f} ms "
                  f"(median of {len(cpu[arm][name])} rounds), {1e6 * ms / ins:.3f} ns per "
                  f"instruction, {statistics.median(faults[arm][name]):.1f} minor page "
                  f"faults per evaluation", flush=True)
    if args.baseline:
        base = f"baseline {args.baseline}"
        figures["now_over_baseline"] = {
            name: {"instructions": result["now"][name]["evaluation_instructions"]
                   / result[base][name]["evaluation_instructions"],
                   "cpu": result["now"][name]["cpu_ms_median"]
                   / result[base][name]["cpu_ms_median"]}
            for name in args.platforms}
    figures["results"] = result
    figures["load_average_during_timing"] = [round(x, 2) for x in loads]
    figures["machine_after"] = machine()
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / args.output).write_text(json.dumps(figures, indent=2) + "\n")
    print(json.dumps(figures.get("now_over_baseline", {}), indent=2))


if __name__ == "__main__":
    main()
