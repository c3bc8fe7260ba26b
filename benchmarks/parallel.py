"""Benchmark: a real tuning through the CLI, serial against parallel executors.

What a user runs: ``mcatune tune CONFIG --executor KIND`` on the demo config (the bundled
GT-car lap, the washout and the 6-DoF hexapod), CMA-ES alone with its own population size
as the batch, 300 evaluations, in a fresh process with none of the native-thread variables
(``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS``, ...) in its environment. Each executor's run
goes to its own temporary run folder (nothing in ``runs/`` is touched); the report is not
written. Figures per executor: the command's wall time, the median wall time of one
evaluation in the workers (from the run's ``evaluations.csv``) and the speed-up over serial
(serial wall / parallel wall), each the median of ``--repeats`` runs (3, the executors
interleaved) with every run's wall time listed, and the machine's load average at the
start. All executors must find the same best fitness (the evaluations are deterministic
and the batches are the same). ``--executor dask`` starts its own
LocalCluster (on 127.0.0.1, one single-threaded worker process per ``--workers``): its
wall time includes starting the cluster, which ``dask_cluster_start_s`` measures alone
(median of the same number of starts and closes of that LocalCluster).

Run: .venv/bin/python benchmarks/parallel.py [--evaluations 300] [--workers 2] [--repeats 3]
Figures are printed and written to benchmarks/results/parallel.json (or ``--out``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "parallel.json"
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS", "NUMEXPR_NUM_THREADS")


def user_environment() -> dict[str, str]:
    """This process's environment without the variables that size native thread pools."""
    return {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}


def write_config(base: Path, out: Path, evaluations: int, workers: int) -> Path:
    """The demo config with CMA-ES alone, ``evaluations``, the trace by absolute path and
    the runs under ``out`` (line edits keep the rest of the config as the user has it)."""
    edits = {
        "output_dir": f'"{out.as_posix()}"',
        "names": '["cmaes"]',
        "max_evaluations": str(evaluations),
        "n_workers": str(workers),
    }
    trace = tomllib.loads(base.read_text())["trace"]["path"]
    edits["path"] = f'"{(base.parent / trace).resolve().as_posix()}"'
    lines = []
    for line in base.read_text().splitlines():
        key = line.split("=", 1)[0].strip()
        lines.append(f"{key} = {edits[key]}" if "=" in line and key in edits else line)
    path = out / "config.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def run_tuning(config: Path, kind: str, name: str, workers: int) -> dict[str, Any]:
    """``mcatune tune`` as a user runs it; wall time and per-evaluation figures."""
    cmd = [str(Path(sys.executable).parent / "mcatune"), "tune", str(config), "--name", name,
           "--executor", kind, "--workers", str(workers), "--no-report", "--no-progress"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=user_environment(), capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{kind}: mcatune tune failed ({proc.returncode}): {proc.stderr}")
    from mcatune.runs.layout import EVALUATIONS_FILE
    from mcatune.runs.run import Run

    run = Run.open(config.parent / name)
    ev = pd.read_csv(run.record_dir("cmaes") / EVALUATIONS_FILE)
    summary = run.summary.model_dump()
    return {
        "wall_s": wall,
        "evaluations": len(ev),
        "evaluation_median_ms": 1e3 * float(ev["wall_time_s"].median()),
        "batches": int(ev["batch"].nunique()),
        "batch_size_median": float(ev.groupby("batch").size().median()),
        "workers_seen": int(ev["worker"].nunique()),
        "best_fitness": float(summary["best_fitness"]),
    }


def summarise(kind: str, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The medians of repeated :func:`run_tuning` figures, and every run's wall time."""
    bests = {r["best_fitness"] for r in runs}
    if len(bests) != 1:
        raise SystemExit(f"{kind}: the repeated runs found different bests {sorted(bests)}")
    fig = dict(runs[0])
    for key in ("wall_s", "evaluation_median_ms"):
        fig[key] = statistics.median(r[key] for r in runs)
    fig["wall_s_runs"] = [r["wall_s"] for r in runs]
    return fig


def dask_cluster_start_s(workers: int, repeats: int) -> float:
    """Median seconds to start and close the LocalCluster ``--executor dask`` uses, in a
    fresh interpreter each time (as the CLI does), minus that interpreter's own start."""
    code = ("import time; from mcatune.tuning.dask_executor import DaskExecutor\n"
            "t = time.perf_counter(); DaskExecutor(n_workers={n}).close()\n"
            "print(time.perf_counter() - t)")
    out = []
    for _ in range(repeats):
        proc = subprocess.run([sys.executable, "-c", code.format(n=workers)],
                              env=user_environment(), capture_output=True, text=True,
                              check=True)
        out.append(float(proc.stdout.split()[-1]))
    return statistics.median(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--evaluations", type=int, default=300)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--config", type=Path, default=ROOT / "configs" / "demo.toml")
    ap.add_argument("--executors", nargs="+", default=["serial", "process", "dask"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", type=Path, default=RESULTS, help="where the figures go")
    args = ap.parse_args()
    figures: dict[str, Any] = {
        "what": "mcatune tune <demo config, cmaes only> --executor KIND, nothing exported",
        "evaluations": args.evaluations, "workers": args.workers, "repeats": args.repeats,
        "config": args.config.name, "python": platform.python_version(),
        "cpus": os.cpu_count(), "load_average_1min": os.getloadavg()[0], "executors": {},
    }
    with tempfile.TemporaryDirectory(prefix="mcatune-bench-") as tmp:
        config = write_config(args.config.resolve(), Path(tmp), args.evaluations, args.workers)
        runs: dict[str, list[dict[str, Any]]] = {kind: [] for kind in args.executors}
        for k in range(args.repeats):  # interleaved: a machine's load changes over minutes
            for kind in args.executors:
                runs[kind].append(run_tuning(config, kind, f"bench-{kind}-{k}", args.workers))
        for kind in args.executors:
            fig = summarise(kind, runs[kind])
            figures["executors"][kind] = fig
            print(f"{kind:8s} wall {fig['wall_s']:6.1f} s (median of {args.repeats})  "
                  f"evaluation median {fig['evaluation_median_ms']:6.1f} ms  "
                  f"batches {fig['batches']} of "
                  f"~{fig['batch_size_median']:.0f}  best {fig['best_fitness']:.6f}", flush=True)
    if "dask" in figures["executors"]:
        start = dask_cluster_start_s(args.workers, args.repeats)
        figures["executors"]["dask"]["dask_cluster_start_s"] = start
        print(f"dask     LocalCluster start and close {start:.2f} s (median)")
    serial = figures["executors"].get("serial")
    for kind, fig in figures["executors"].items():
        if serial is not None:
            fig["speedup_vs_serial"] = serial["wall_s"] / fig["wall_s"]
            fig["same_best_as_serial"] = fig["best_fitness"] == serial["best_fitness"]
            print(f"{kind:8s} speed-up {fig['speedup_vs_serial']:.2f}  same best as serial: "
                  f"{fig['same_best_as_serial']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
