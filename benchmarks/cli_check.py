"""Benchmark: the issue-17 targets through `mcatune tune` as a user runs it (a fresh process,
nothing exported, ``--executor process --workers 2``, no report), per seed: the paper's GA
on the 18-gene lap (``benchmarks/problems/lap_p18.toml``) for 1,091 evaluations (the
median count to its 1,111-evaluation quality, ``benchmarks/results/time_to_quality.json``),
and the same GA with multi-fidelity screening (``[screening]`` with its defaults) for
``--screened-candidates`` candidates. Prints and writes, per run: best fitness, whether it
reached the GA-1,111 level, the tuning loop's wall (the run's summary), the command's wall,
the screening counts and the load average, to ``benchmarks/results/cli_check.json``.

Run from the repository root: ``.venv/bin/python benchmarks/cli_check.py [--seeds 5]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "benchmarks" / "problems" / "lap_p18.toml"
RESULTS = ROOT / "benchmarks" / "results"
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def level() -> float:
    data = json.loads((RESULTS / "time_to_quality.json").read_text())
    return float(data["problems"]["lap_p18"]["levels"]["ga1111"]["fitness"])


def config(out: Path, seed: int, screened: bool) -> Path:
    lines = []
    for line in PROBLEM.read_text().splitlines():
        key = line.partition("=")[0].strip()
        if key == "path":
            line = f'path = "{(ROOT / "traces" / "lap_gt_car.csv").as_posix()}"'
        elif key == "output_dir":
            line = f'output_dir = "{(out / "runs").as_posix()}"'
        elif key == "seed":
            line = f"seed = {seed}"
        lines.append(line)
    if screened:
        lines.append("\n[screening]")
    path = out / f"{'screened' if screened else 'plain'}-{seed}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def run(out: Path, seed: int, screened: bool, evaluations: int, target: float) -> dict:
    name = f"{'screened' if screened else 'plain'}-{seed}"
    cmd = [str(Path(sys.executable).parent / "mcatune"), "tune",
           str(config(out, seed, screened)), "--name", name, "--executor", "process",
           "--workers", "2", "--no-report", "--no-progress",
           "--max-evaluations", str(evaluations)]
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{name}: mcatune tune failed: {proc.stderr[-2000:]}")
    from mcatune.runs.run import Run

    summary = Run.open(out / "runs" / name).summary.model_dump()
    o = summary["optimizers"]["ga"]
    return {"arm": "screened" if screened else "plain", "seed": seed,
            "candidates": int(o["n_evaluations"]), "screening": o.get("screening"),
            "best_fitness": float(summary["best_fitness"]),
            "reached": float(summary["best_fitness"]) <= target,
            "loop_wall_s": float(o["elapsed_s"]), "command_wall_s": wall,
            "load_average_1min": os.getloadavg()[0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--plain-evaluations", type=int, default=1091)
    ap.add_argument("--screened-candidates", type=int, default=700)
    args = ap.parse_args()
    target = level()
    rows = []
    with tempfile.TemporaryDirectory(prefix="mcatune-cli-check-") as tmp:
        for screened, n in ((False, args.plain_evaluations), (True, args.screened_candidates)):
            for seed in range(1, args.seeds + 1):
                r = run(Path(tmp), seed, screened, n, target)
                rows.append(r)
                print(f"{r['arm']:9s} seed {seed}: best {r['best_fitness']:.5f} "
                      f"(level {target:.5f}: {'reached' if r['reached'] else 'not reached'}), "
                      f"loop {r['loop_wall_s']:.2f} s, command {r['command_wall_s']:.2f} s, "
                      f"{r['candidates']} candidates {r['screening'] or ''}, load "
                      f"{r['load_average_1min']:.1f}", flush=True)
    out = {"level_ga1111": target, "cpus": os.cpu_count(), "runs": rows}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "cli_check.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {RESULTS / 'cli_check.json'}")


if __name__ == "__main__":
    main()
