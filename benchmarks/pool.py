"""Benchmark: our worker pool (mcatune.fmu.processes) against pebble's ProcessPool.

The question (issue 23, step 4): should pebble (per-task ``timeout``, ``ProcessExpired`` with
the exit code, ``max_tasks``, an initializer) be the core of the pool? Two measurements on
the same machine, interleaved, each the median of ``--repeats``:

1. **A real tuning batch**: ``--evaluations`` (40) evaluations of the demo setup (the
   classical washout, the 6-DoF hexapod, the C172 flight of ``configs/demo.toml`` and its six
   free genes; the trace without its fade-in) on ``--workers`` (2) workers, from a cold pool
   (workers started, FMUs loaded) and then again on the warm pool. Both pools run the same
   ``run_task(spec, x)`` in spawned interpreters with one native thread, so the workers keep
   the FMUs loaded between tasks in both; the fitness values must be the same.
   The coordinator's CPU time during the warm batch is measured too (a pool's own threads
   compete with the workers for the cores).
2. **Per-task overhead**: ``--tasks`` (1,000) tasks of a spec whose call costs nothing (a
   sphere), on the warm pools: what the pool itself costs per task.

Then the fault behaviour pebble gives without our code on top (crash, hang, a task run
inside a daemonic process as a dask worker is) is printed, for the decision in
docs/running-fmus.md.

Run: .venv/bin/python benchmarks/pool.py [--evaluations 40] [--workers 2] [--repeats 3]
Figures are printed and written to benchmarks/results/pool.json (or ``--out``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import statistics
import sys
import time
from concurrent.futures import TimeoutError as FutureTimeout
from pathlib import Path
from typing import Any

import numpy as np
from _pool_specs import Sphere, pebble_worker_init
from pebble import ProcessExpired, ProcessPool

from mcatune.builder import ensure_fmu
from mcatune.evaluation.evaluate import EvaluationSetup
from mcatune.fmu.processes import (
    FAILURE_CRASH,
    FAILURE_TIMEOUT,
    EvaluationTimeout,
    TaskResult,
    WorkerOptions,
    run_task,
)
from mcatune.tuning.executors import VectorSpec
from mcatune.tuning.space import search_space_from_fmu

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "pool.json"
TRACE = ROOT / "traces" / "aircraft_c172_turns_climb.csv"
FREE = ("ta_scale_y", "thpf_wn_y", "lpf_wn_y", "tc_tilt_scale_y", "ra_scale_z", "rhpf_wn_z")
"""configs/demo.toml's free genes."""
LIMIT_S = 300.0


class OursPool:
    """Our pool, as the executors use it."""

    name = "ours"

    def __init__(self, workers: int) -> None:
        self.pool = WorkerOptions().pool(workers)
        self.timeout = EvaluationTimeout(None)

    def run(self, spec: Any, rows: list[np.ndarray]) -> list[TaskResult]:
        return self.pool.run(spec, rows, self.timeout, None)

    def close(self) -> None:
        self.pool.close()


class PebblePool:
    """pebble's ProcessPool with the least that makes it run our tasks: spawned workers
    (never fork, docs/running-fmus.md) in sessions of their own (as ours), one native
    thread, a timeout per task, an expired worker or a timeout turned into a failed
    TaskResult."""

    name = "pebble"

    def __init__(self, workers: int, timeout_s: float = LIMIT_S) -> None:
        self.pool = ProcessPool(max_workers=workers, initializer=pebble_worker_init,
                                context=multiprocessing.get_context("spawn"))
        self.timeout_s = timeout_s

    def run(self, spec: Any, rows: list[np.ndarray]) -> list[TaskResult]:
        futures = [self.pool.schedule(run_task, (spec, x), timeout=self.timeout_s)
                   for x in rows]
        out = []
        for fut in futures:
            try:
                out.append(fut.result())
            except ProcessExpired as exc:
                out.append(TaskResult(None, 0.0, str(exc.pid), f"worker exited with "
                                      f"{exc.exitcode}", FAILURE_CRASH))
            except FutureTimeout:
                out.append(TaskResult(None, self.timeout_s, "?",
                                      f"timed out after {self.timeout_s:.1f} s",
                                      FAILURE_TIMEOUT))
        return out

    def close(self) -> None:
        self.pool.stop()
        self.pool.join()


def demo_batch(n: int) -> tuple[VectorSpec, list[np.ndarray]]:
    """The demo's evaluation spec and ``n`` fixed vectors inside its bounds."""
    washout = ensure_fmu("MCATune.ClassicalWashout")
    space = search_space_from_fmu(washout, free=FREE)
    spec = VectorSpec(EvaluationSetup(washout, ensure_fmu("MCAPlatforms.Hexapod6DOF"),
                                      TRACE), space, ("fitness",))
    rng = np.random.default_rng(1)
    lower, upper = np.array(space.lower), np.array(space.upper)
    return spec, [lower + (upper - lower) * rng.uniform(size=len(lower)) for _ in range(n)]


def time_batch(kind: type, workers: int, spec: Any, rows: list[np.ndarray],
               cheap_rows: list[np.ndarray]) -> dict[str, Any]:
    """One pool: cold batch, warm batch, per-task overhead on the warm pool."""
    t0 = time.perf_counter()
    pool = kind(workers)
    try:
        cold = pool.run(spec, rows)
        t1, c1 = time.perf_counter(), time.process_time()
        warm = pool.run(spec, rows)
        t2, c2 = time.perf_counter(), time.process_time()
        pool.run(Sphere(), cheap_rows[:10])  # its load out of the timing
        t3 = time.perf_counter()
        pool.run(Sphere(), cheap_rows)
        t4 = time.perf_counter()
    finally:
        pool.close()
    fitness = [r.value["fitness"] if r.error is None else r.error for r in cold + warm]
    return {"cold_s": t1 - t0, "warm_s": t2 - t1, "warm_coordinator_cpu_s": c2 - c1,
            "overhead_ms_per_task": 1e3 * (t4 - t3) / len(cheap_rows),
            "evaluation_median_ms": 1e3 * statistics.median(r.wall_time_s for r in warm),
            "fitness": fitness}


def faults(workers: int) -> dict[str, str]:
    """What each pool reports for a crash and a hang (limit 3 s), as one line each."""
    out = {}
    rows = [np.array([0.0]), np.array([3.0]), np.array([1.0])]
    for kind, spec in (("crash", Sphere(crash_above=5.0)), ("hang", Sphere(hang_above=5.0))):
        for pool in (OursPool(workers), PebblePool(workers, timeout_s=3.0)):
            if isinstance(pool, OursPool):
                pool.timeout = EvaluationTimeout(3.0)
            t0 = time.perf_counter()
            try:
                results = pool.run(spec, rows)
            finally:
                pool.close()
            out[f"{kind}/{pool.name}"] = (
                f"{[r.error or 'ok' for r in results]} in {time.perf_counter() - t0:.2f} s")
    return out


def _pebble_in_daemon(queue: Any) -> None:
    try:
        pool = ProcessPool(max_workers=1, context=multiprocessing.get_context("spawn"))
        queue.put(f"ok: {pool.schedule(run_task, (Sphere(), [1.0])).result(60).value}")
        pool.stop()
        pool.join()
    except Exception as exc:  # what we want to see
        queue.put(f"{type(exc).__name__}: {exc}")


def _ours_in_daemon(queue: Any) -> None:
    try:
        pool = OursPool(1)
        queue.put(f"ok: {pool.run(Sphere(), [np.array([1.0])])[0].value}")
        pool.close()
    except Exception as exc:
        queue.put(f"{type(exc).__name__}: {exc}")


def in_daemon() -> dict[str, str]:
    """Each pool started inside a daemonic multiprocessing process (what a dask worker
    under a nanny is: distributed.worker.daemon defaults to true)."""
    ctx = multiprocessing.get_context("spawn")
    out = {}
    for name, target in (("pebble", _pebble_in_daemon), ("ours", _ours_in_daemon)):
        queue = ctx.Queue()
        proc = ctx.Process(target=target, args=(queue,), daemon=True)
        proc.start()
        out[name] = queue.get(timeout=60)
        proc.join(10)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--evaluations", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tasks", type=int, default=1000)
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()
    spec, rows = demo_batch(args.evaluations)
    cheap = [np.array([float(i)]) for i in range(args.tasks)]
    runs: dict[str, list[dict[str, Any]]] = {"ours": [], "pebble": []}
    for _ in range(args.repeats):
        for kind in (OursPool, PebblePool):
            runs[kind.name].append(time_batch(kind, args.workers, spec, rows, cheap))
    fitness = {name: r[0]["fitness"] for name, r in runs.items()}
    if fitness["ours"] != fitness["pebble"]:
        raise SystemExit("the pools gave different fitness values")
    figures: dict[str, Any] = {
        "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0],
                    "platform": platform.platform(), "load_average_1min": os.getloadavg()[0]},
        "evaluations": args.evaluations, "workers": args.workers, "repeats": args.repeats,
        "tasks": args.tasks, "pools": {},
    }
    for name, rs in runs.items():
        figures["pools"][name] = {
            key: statistics.median(r[key] for r in rs)
            for key in ("cold_s", "warm_s", "warm_coordinator_cpu_s", "overhead_ms_per_task",
                        "evaluation_median_ms")}
        figures["pools"][name]["cold_s_runs"] = [r["cold_s"] for r in rs]
        figures["pools"][name]["warm_s_runs"] = [r["warm_s"] for r in rs]
    figures["faults"] = faults(args.workers)
    figures["in_a_daemonic_process"] = in_daemon()
    text = json.dumps(figures, indent=2)
    print(text)
    args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
