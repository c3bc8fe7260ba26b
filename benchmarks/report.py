"""Benchmark: ``mcatune report RUN`` of a demo run as a user runs it (a fresh process per
repeat, nothing exported in the environment, the report into a fresh folder), against the
issue-26 goal of 3 s wall on the 2-core machine, HTML and PDF.

The run is the demo's (``configs/demo.toml``: the C172 flight, hexapod, GA and CMA-ES) with
``--evaluations`` per optimizer (default 60, the run the issue measured), tuned once with
``--no-report`` into a temporary folder. Each repeat records the command's wall time, its
CPU time (user + system of the command and its child processes: the re-evaluation worker
and the report's helper) and the progress lines' times on stderr (when each stage
started). Prints the median against the goal, the median timeline of the stages (start
to "collecting the run's data": start-up and imports; to the first figure: the run's
data, and since the second pass the page's text too, made before this process's first
figure; to the last figure; to "PDF": the HTML; to the end: the PDF), whether the command
imported python-control (one more run under ``-X importtime``), and writes every figure
to ``benchmarks/results/report.json`` (with the load average: timings are noisy while the
machine is shared; compare runs of one session).

``--against TREE`` runs the same command with ``PYTHONPATH=TREE`` (another checkout's
code, e.g. ``git archive`` of an older commit) in turn with this tree's, pair by pair,
and prints both medians and the median of the pairs' ratios. ``--tree TREE`` runs this side
from another checkout too (a ``git archive`` of a commit: the shared working tree may hold
another engineer's half-made change).

Run from the repository root: ``.venv/bin/python benchmarks/report.py [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "configs" / "demo.toml"
RESULTS = ROOT / "benchmarks" / "results"
GOAL_S = 3.0
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def mcatune() -> str:
    return str(Path(sys.executable).parent / "mcatune")


def user_env() -> dict[str, str]:
    """The environment of a user's shell: nothing of ours exported."""
    return {k: v for k, v in os.environ.items()
            if k not in THREAD_VARIABLES and not k.startswith("MCATUNE_")}


def demo_config(out: Path) -> Path:
    """configs/demo.toml with its paths absolute and its runs under ``out``."""
    lines = []
    for line in DEMO.read_text().splitlines():
        key, _, value = line.partition("=")
        key = key.strip()
        if key == "output_dir":
            line = f'output_dir = "{(out / "runs").as_posix()}"'
        elif key == "path" and "traces/" in value:
            rel = value.strip().split("#")[0].strip().strip('"')
            line = f'path = "{(DEMO.parent / rel).resolve().as_posix()}"'
        lines.append(line)
    path = out / "demo.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def tune(out: Path, evaluations: int) -> Path:
    cmd = [mcatune(), "tune", str(demo_config(out)), "--name", "demo", "--no-report",
           "--no-progress", "--max-evaluations", str(evaluations)]
    proc = subprocess.run(cmd, env=user_env(), capture_output=True, text=True, cwd=out)
    if proc.returncode not in (0, 1, 2) or not (out / "runs" / "demo" / "summary.json").exists():
        raise SystemExit(f"mcatune tune failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return out / "runs" / "demo"


def report_once(run: Path, dest: Path, tree: Path | None = None) -> dict:
    """One ``mcatune report`` in a fresh process: wall, CPU, stage times (``tree``: the
    code of that checkout, through ``PYTHONPATH``)."""
    cmd = [mcatune(), "report", str(run), "--out", str(dest)]
    env = user_env()
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=dest.parent)
    stages: list[tuple[float, str]] = []
    assert proc.stderr is not None
    for line in proc.stderr:
        stages.append((round(time.perf_counter() - t0, 3), line.rstrip()))
    proc.wait()
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"mcatune report failed ({proc.returncode}): "
                         + "\n".join(s for _, s in stages[-5:]))
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    html, pdf = dest / "report.html", dest / "report.pdf"
    return {"wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
            "html_bytes": html.stat().st_size, "pdf_bytes": pdf.stat().st_size,
            "stages": stages, "load_average_1min": round(os.getloadavg()[0], 2)}


STAGES = (("start-up and imports", "collecting"), ("the run's data", "figures 1/"),
          ("the figures", "figures N/N"), ("the HTML", "report: PDF"), ("the PDF", None))
"""The timeline's stages: (name, the progress line that ends it; None: the command's end)."""


def timeline(row: dict) -> list[tuple[str, float]]:
    """(stage, its duration s) of one repeat, from its progress lines' times."""
    lines = row["stages"]
    n = sum(1 for _, s in lines if "figures " in s)
    ends = []
    for _, marker in STAGES:
        if marker is None:
            ends.append(row["wall_s"])
            continue
        marker = marker.replace("N/N", f"{n}/{n}")
        ends.append(next((t for t, s in lines if marker in s), math.nan))
    starts = [0.0, *ends[:-1]]
    return [(name, e - b) for (name, _), b, e in zip(STAGES, starts, ends, strict=True)]


def imports_control(run: Path, dest: Path) -> bool:
    """Whether ``mcatune report`` imports python-control (``-X importtime``)."""
    cmd = [sys.executable, "-X", "importtime", mcatune(), "report", str(run), "--out",
           str(dest), "--no-progress"]
    proc = subprocess.run(cmd, env=user_env(), capture_output=True, text=True,
                          cwd=dest.parent)
    return any(line.rstrip().endswith("| control") for line in proc.stderr.splitlines())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--evaluations", type=int, default=60,
                    help="evaluations per optimizer of the demo run (default 60)")
    ap.add_argument("--run", type=Path, help="report this run folder instead of tuning one")
    ap.add_argument("--out", type=Path, default=RESULTS / "report.json")
    ap.add_argument("--against", type=Path, metavar="TREE",
                    help="also run another checkout's code (PYTHONPATH=TREE), in turn")
    ap.add_argument("--tree", type=Path, metavar="TREE",
                    help="run this side from that checkout's code (PYTHONPATH=TREE)")
    args = ap.parse_args()
    against: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="mcatune-bench-report-") as tmp:
        out = Path(tmp)
        run = args.run.resolve() if args.run else tune(out, args.evaluations)
        rows = []
        for k in range(args.repeats):
            if args.against is not None:
                old = report_once(run, out / f"against-{k}", args.against.resolve())
                against.append(old)
                print(f"repeat {k + 1} against {args.against}: {old['wall_s']:.2f} s wall, "
                      f"{old['cpu_s']:.2f} s CPU (load {old['load_average_1min']})",
                      flush=True)
            row = report_once(run, out / f"report-{k}",
                              args.tree.resolve() if args.tree else None)
            rows.append(row)
            print(f"repeat {k + 1}: {row['wall_s']:.2f} s wall, {row['cpu_s']:.2f} s CPU "
                  f"(load {row['load_average_1min']})", flush=True)
        control = imports_control(run, out / "importtime")
    wall = statistics.median(r["wall_s"] for r in rows)
    cpu = statistics.median(r["cpu_s"] for r in rows)
    verdict = "meets" if wall <= GOAL_S else "misses"
    print(f"mcatune report of the demo run: median {wall:.2f} s wall ({cpu:.2f} s CPU) "
          f"over {len(rows)} runs; goal {GOAL_S:.0f} s: {verdict} it")
    stages = [(name, statistics.median(dict(timeline(r))[name] for r in rows))
              for name, _ in STAGES]
    print("timeline (medians): " + ", ".join(f"{name} {t:.2f} s" for name, t in stages))
    print(f"python-control imported by the command: {'yes' if control else 'no'}")
    comparison = None
    if against:
        old_wall = statistics.median(r["wall_s"] for r in against)
        old_cpu = statistics.median(r["cpu_s"] for r in against)
        pairs = list(zip(rows, against, strict=True))
        ratio_wall = statistics.median(n["wall_s"] / o["wall_s"] for n, o in pairs)
        ratio_cpu = statistics.median(n["cpu_s"] / o["cpu_s"] for n, o in pairs)
        print(f"against {args.against}: median {old_wall:.2f} s wall ({old_cpu:.2f} s CPU); "
              f"this tree / that one, pair by pair: wall {ratio_wall:.2f}x, "
              f"CPU {ratio_cpu:.2f}x")
        comparison = {"tree": str(args.against), "median_wall_s": old_wall,
                      "median_cpu_s": old_cpu, "ratio_wall": round(ratio_wall, 3),
                      "ratio_cpu": round(ratio_cpu, 3), "repeats": against}
    result = {
        "command": "mcatune report RUN --out DIR (fresh process, nothing exported)",
        "run": "configs/demo.toml" if not args.run else str(args.run),
        "tree": str(args.tree) if args.tree else None,
        "evaluations_per_optimizer": None if args.run else args.evaluations,
        "goal_wall_s": GOAL_S, "median_wall_s": wall, "median_cpu_s": cpu,
        "meets_goal": wall <= GOAL_S,
        "timeline_median_s": {name: round(t, 3) for name, t in stages},
        "imports_python_control": control, "against": comparison, "repeats": rows,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "system": f"{platform.system()} {platform.machine()}"},
        "measured": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"written: {args.out}")


if __name__ == "__main__":
    main()
