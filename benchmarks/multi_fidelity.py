"""Benchmark: multi-fidelity screening (issue 17), kept only if it pays.

Phase ``fidelities``: cheap versions of the lap evaluation and how well they agree with the
full one. Per problem (``lap_p18``, ``lap_p8`` of ``benchmarks/problems/``), parameter sets
drawn uniformly in the search box (a mix of feasible and infeasible ones) and, because
late in a tuning only the good sets matter, sets near the best known (Gaussian steps of
``NEAR_SIGMA`` of each range around ``best_known.json``'s parameters, clipped to the box).
Each set is evaluated at full fidelity (the 100 Hz trace, 10 ms RK4 sub-steps in both FMUs:
today's tuning evaluation) and at each cheap fidelity of ``FIDELITIES``; figures per
fidelity: the evaluating thread's CPU time per evaluation (median, the fidelities taking
turns per set), Spearman's rank correlation of the fitness with the full one (all sets; the
sets feasible at full fidelity; the near-best sets), agreement of the workspace
feasibility verdict, relative error of the fidelity on sets feasible in both.

Phase ``screening`` (run only if a fidelity is >= 2x cheaper with a rank correlation above
~0.95): see the docstring of :func:`screened_run`.

Run from the repository root, niced: ``nice -n 5 .venv/bin/python benchmarks/multi_fidelity.py
[--phase fidelities screening]``. Results: printed, and ``benchmarks/results/multi_fidelity.json``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from scipy import signal, stats  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
PROBLEMS_DIR = ROOT / "benchmarks" / "problems"
RESULTS = ROOT / "benchmarks" / "results"
OUT_FILE = RESULTS / "multi_fidelity.json"
BEST_FILE = RESULTS / "best_known.json"

from mcatune.errors import McatuneError  # noqa: E402
from mcatune.evaluation.evaluate import Evaluator  # noqa: E402
from mcatune.signals.traces import Trace, trace_from_arrays  # noqa: E402

FIDELITIES: dict[str, dict[str, Any]] = {
    "full": {"factor": 1, "how": "none", "step_s": 0.01, "part": 1.0},
    "resampled_50hz_20ms": {"factor": 2, "how": "filtered", "step_s": 0.02, "part": 1.0},
    "decimated_50hz_20ms": {"factor": 2, "how": "decimated", "step_s": 0.02, "part": 1.0},
    "resampled_50hz_10ms": {"factor": 2, "how": "filtered", "step_s": 0.01, "part": 1.0},
    "decimated_50hz_10ms": {"factor": 2, "how": "decimated", "step_s": 0.01, "part": 1.0},
    "resampled_25hz_40ms": {"factor": 4, "how": "filtered", "step_s": 0.04, "part": 1.0},
    "decimated_25hz_40ms": {"factor": 4, "how": "decimated", "step_s": 0.04, "part": 1.0},
    "decimated_25hz_20ms": {"factor": 4, "how": "decimated", "step_s": 0.02, "part": 1.0},
    "decimated_25hz_10ms": {"factor": 4, "how": "decimated", "step_s": 0.01, "part": 1.0},
    "decimated_50hz_w10_p20": {"factor": 2, "how": "decimated", "step_s": 0.02,
                               "washout_step_s": 0.01, "part": 1.0},
    "decimated_25hz_w10_p20": {"factor": 4, "how": "decimated", "step_s": 0.02,
                               "washout_step_s": 0.01, "part": 1.0},
    "first_half": {"factor": 1, "how": "none", "step_s": 0.01, "part": 0.5},
}
"""Fidelity name -> how its trace and steps are made: every ``factor``-th sample, after a
zero-phase anti-aliasing low-pass (``filtered``: ``scipy.signal.decimate``, order-8
Chebyshev I, cut at 0.8 of the new Nyquist frequency, applied forward and backward) or
without one (``decimated``); RK4 sub-steps of at most ``step_s`` in both FMUs (the FMU takes
``ceil(sample step / step_s)`` equal sub-steps; ``washout_step_s`` instead for the washout
when given); ``part``: the fraction of the trace kept from its start."""

PROBLEMS = ("lap_p18", "lap_p8")
FAILED_FITNESS = 1e12
"""A failed evaluation's fitness in the rankings (worse than any infeasible set's)."""
GROUP_SIGMAS = {"near": 0.05, "mid": 0.2}
"""Sets around the best known set: Gaussian steps of these fractions of each gene's range
(our choice: "near" a spread like that of a late GA population, "mid" an earlier one)."""


def fidelity_trace(trace: Trace, factor: int, how: str, part: float) -> Trace:
    """The trace a fidelity replays: its first ``part`` of the duration, then every
    ``factor``-th sample (``how``: "filtered" with an anti-aliasing low-pass first,
    "decimated" without, "none" for factor 1)."""
    n = trace.n_samples if part >= 1.0 else int(round(part * (trace.n_samples - 1))) + 1
    t, m = trace.time_s[:n], trace.motion[:n]
    if factor > 1:
        if how == "filtered":
            m = signal.decimate(m, factor, axis=0, zero_phase=True)
        else:
            m = m[::factor]
        t = t[::factor]
        m = m[: len(t)]
    return trace_from_arrays(t, m, f"{trace.name} {how} x{factor} part {part:g}",
                             trace.notes)


def evaluators(problem: str, names: list[str] | None = None
               ) -> tuple[dict[str, Evaluator], Any]:
    """Per fidelity, an evaluator of the problem (same FMUs, its own trace and steps)."""
    from mcatune.runs.tune import prepare
    from mcatune.runs.tune_config import TuneConfig

    cfg = TuneConfig.from_toml(PROBLEMS_DIR / f"{problem}.toml")
    setup, space = prepare(cfg)
    trace = setup.traces[0].load(quiet=True)
    out = {}
    for name in names or list(FIDELITIES):
        f = FIDELITIES[name]
        s = replace(setup, washout_solver_step_s=f.get("washout_step_s", f["step_s"]),
                    platform_solver_step_s=f["step_s"])
        out[name] = Evaluator(s, trace=fidelity_trace(trace, f["factor"], f["how"], f["part"]),
                              quiet=True)
    return out, space


def sample_sets(space: Any, problem: str, n_random: int, n_group: int, seed: int
                ) -> dict[str, np.ndarray]:
    """Vectors per group: "random" (uniform in the box) and one group per GROUP_SIGMAS."""
    rng = np.random.default_rng(seed)
    lo, hi = space.lower, space.upper
    groups = {"random": lo + rng.random((n_random, len(lo))) * (hi - lo)}
    best = json.loads(BEST_FILE.read_text())["best_known"][problem]["parameters"]
    x0 = np.array([best[n] for n in space.names])
    for g, sigma in GROUP_SIGMAS.items():
        steps = sigma * (hi - lo) * rng.standard_normal((n_group, len(lo)))
        groups[g] = np.clip(x0 + steps, lo, hi)
    return groups


def _spearman(a: np.ndarray, b: np.ndarray) -> float | None:
    if len(a) < 3:
        return None
    return float(stats.spearmanr(a, b).statistic)


def phase_fidelities(args: argparse.Namespace) -> dict[str, Any]:
    out: dict[str, Any] = {"machine_before": _machine(), "fidelities": FIDELITIES,
                           "group_sigmas": GROUP_SIGMAS, "problems": {}}
    for problem in args.problems:
        evs, space = evaluators(problem)
        groups = sample_sets(space, problem, args.random_sets, args.group_sets, args.seed)
        for ev in evs.values():  # warm-up
            ev(space.to_params(groups["random"][0]))
        rows: dict[str, dict[str, dict[str, list[Any]]]] = {}
        for g, X in groups.items():
            rows[g] = {k: {"fitness": [], "fidelity": [], "feasible": [], "cpu_ms": []}
                       for k in evs}
            for x in X:
                params = space.to_params(x)
                for name, ev in evs.items():  # the fidelities take turns per set
                    c0 = time.thread_time()
                    try:
                        r = ev(params)
                        fit, fid, ok = r.fitness, r.fidelity, bool(r.workspace_use.feasible)
                    except McatuneError:  # a coarse step can blow up: the worst value
                        fit, fid, ok = FAILED_FITNESS, math.nan, False
                    rows[g][name]["cpu_ms"].append(1e3 * (time.thread_time() - c0))
                    rows[g][name]["fitness"].append(fit)
                    rows[g][name]["fidelity"].append(fid)
                    rows[g][name]["feasible"].append(ok)
        for ev in evs.values():
            ev.close()
        out["problems"][problem] = _agreement(rows)
        _print_problem(problem, out["problems"][problem])
    out["machine_after"] = _machine()
    return out


def _agreement(rows: dict[str, dict[str, dict[str, list[Any]]]]) -> dict[str, Any]:
    """Per fidelity: cost, and per group of sets the agreement with the full fidelity."""
    res: dict[str, Any] = {"groups": {}, "fidelities": {}}
    cpu = {k: [c for g in rows.values() for c in g[k]["cpu_ms"]] for k in FIDELITIES
           if k in next(iter(rows.values()))}
    full_cpu = statistics.median(cpu["full"])
    for name, c in cpu.items():
        res["fidelities"][name] = {"cpu_median_ms": statistics.median(c),
                                   "cost_ratio_to_full": statistics.median(c) / full_cpu,
                                   "groups": {}}
    for g, grow in rows.items():
        full = {k: np.asarray(v) for k, v in grow["full"].items()}
        feas = full["feasible"].astype(bool)
        res["groups"][g] = {"sets": int(len(feas)), "feasible_at_full": int(feas.sum())}
        for name, r in grow.items():
            a = {k: np.asarray(v) for k, v in r.items()}
            f_feas = a["feasible"].astype(bool)
            both = feas & f_feas
            failed = a["fitness"] >= FAILED_FITNESS
            rel = np.abs(a["fidelity"][both] - full["fidelity"][both]) / full["fidelity"][both]
            res["fidelities"][name]["groups"][g] = {
                "spearman": _spearman(a["fitness"], full["fitness"]),
                "spearman_feasible": _spearman(a["fitness"][feas], full["fitness"][feas]),
                "feasibility_agreement": float(np.mean(f_feas == feas)),
                "feasible_here_not_full": int(np.sum(f_feas & ~feas)),
                "feasible_full_not_here": int(np.sum(~f_feas & feas)),
                "fidelity_rel_error_median": float(np.median(rel)) if rel.size else None,
                "fidelity_rel_error_max": float(np.max(rel)) if rel.size else None,
                "failed": int(np.sum(failed)),
                "failed_feasible_at_full": int(np.sum(failed & feas)),
                "failed_best_full_rank_fraction": float(
                    np.min(stats.rankdata(full["fitness"])[failed]) / len(feas))
                if failed.any() else None,
            }
    return res


def _print_problem(problem: str, p: dict[str, Any]) -> None:
    print(f"\n{problem}: " + ", ".join(f"{g} {v['sets']} sets ({v['feasible_at_full']} "
                                      "feasible)" for g, v in p["groups"].items()))

    def f(v: float | None, spec: str) -> str:
        return "-" if v is None else format(v, spec)

    head = f"{'fidelity':22s} {'cpu ms':>7s} {'ratio':>5s}"
    for g in p["groups"]:
        head += f" | {g[:4]}:fail {'rho':>6s} {'rho_f':>6s} {'feas':>5s} {'err':>7s}"
    print(head)
    for name, r in p["fidelities"].items():
        line = f"{name:22s} {r['cpu_median_ms']:7.2f} {r['cost_ratio_to_full']:5.2f}"
        for g in p["groups"]:
            c = r["groups"][g]
            line += (f" | {c['failed']:5d} {f(c['spearman'], '6.4f')} "
                     f"{f(c['spearman_feasible'], '6.4f')} {c['feasibility_agreement']:5.3f} "
                     f"{f(c['fidelity_rel_error_median'], '7.1e')}")
        print(line, flush=True)


# --------------------------------------------------------------------------- screening

LEVELS_FILE = RESULTS / "time_to_quality.json"
SCREEN_FIDELITIES = ("decimated_50hz_20ms", "decimated_25hz_20ms", "decimated_25hz_w10_p20")
POLICIES: dict[str, dict[str, Any]] = {
    "top2": {"policy": "top_k", "k": 2},
    "improving": {"policy": "improving", "margin": 1e-3},
}
"""Which candidates of a batch get a full evaluation after the cheap one: the 2 best by the
cheap value (``top2``), or every one whose cheap value is within ``margin`` (relative) of
the best full value so far or below it (``improving``: a candidate that may be a new best)."""
SKIPPED = {("decimated_25hz_w10_p20", "top2")}
"""Not run (time): the washout at 10 ms was added after the first runs showed how often the
optimizers reach sets where the 20 ms washout blows up; only with the better policy."""
SCREEN_ARMS: dict[str, tuple[str, dict[str, Any]]] = {"ga": ("ga", {}), "cmaes": ("cmaes", {})}
SCREEN_PROBLEM = "lap_p18"


class Screening:
    """A batch objective that screens: every candidate at the cheap fidelity, then the
    policy's choice of them at full fidelity; the optimizer is told the full value where
    there is one and the cheap value otherwise. A candidate whose cheap evaluation fails (a
    coarse step can blow up) is evaluated at full fidelity instead. Quality is the best
    *full* value so far (the best is always a full-fidelity value); cost is counted in
    full-evaluation equivalents (a cheap evaluation = ``cost_ratio``) and in CPU seconds of
    the evaluations."""

    def __init__(self, cheap: Any, full: Any, cost_ratio: float, policy: str, k: int = 2,
                 margin: float = 1e-3) -> None:
        self.cheap, self.full = cheap, full
        self.cost_ratio, self.policy, self.k, self.margin = cost_ratio, policy, k, margin
        self.n_cheap = self.n_full = self.n_fallback = 0
        self.cpu_s = 0.0
        self.best_f = math.inf
        self.best_x: np.ndarray | None = None
        self.history: list[list[float]] = []  # [cost equivalents, cpu s, best full value]
        self.batches: list[list[int]] = []  # [candidates, full evaluations] per batch

    @property
    def cost(self) -> float:
        return self.n_full + self.cost_ratio * self.n_cheap

    def _call(self, fn: Any, x: np.ndarray) -> float:
        c0 = time.thread_time()
        try:
            return float(fn(x)["fitness"])
        except McatuneError:
            return math.nan
        finally:
            self.cpu_s += time.thread_time() - c0

    def _full(self, x: np.ndarray) -> float:
        f = self._call(self.full, x)
        self.n_full += 1
        if f < self.best_f:
            self.best_f, self.best_x = f, x.copy()
        self.history.append([self.cost, self.cpu_s, self.best_f])
        return f

    def __call__(self, X: np.ndarray) -> list[float]:
        told = np.empty(len(X))
        cheap = np.empty(len(X))
        for i, x in enumerate(X):
            cheap[i] = self._call(self.cheap, x)
            self.n_cheap += 1
        failed = ~np.isfinite(cheap)
        if self.policy == "top_k":
            order = [i for i in np.argsort(cheap) if not failed[i]]
            chosen = set(order[: self.k])
        else:
            bar = self.best_f * (1 + self.margin) if math.isfinite(self.best_f) else math.inf
            chosen = {i for i in range(len(X)) if not failed[i] and cheap[i] <= bar}
        for i, x in enumerate(X):
            if failed[i] or i in chosen:
                self.n_fallback += int(failed[i])
                told[i] = self._full(x)
            else:
                told[i] = cheap[i]
        self.batches.append([len(X), int(failed.sum() + len(chosen))])
        return list(told)


class Plain:
    """The plain arm: every candidate at full fidelity, with the same bookkeeping."""

    def __init__(self, full: Any) -> None:
        self.inner = Screening(full, full, 1.0, "top_k")

    def __call__(self, X: np.ndarray) -> list[float]:
        return [self.inner._full(x) for x in X]


_SCREEN_EVS: dict[str, Any] = {}


def _screen_objectives(problem: str) -> tuple[dict[str, Any], Any]:
    if problem not in _SCREEN_EVS:
        from mcatune.runs.tune import prepare
        from mcatune.runs.tune_config import TuneConfig

        cfg = TuneConfig.from_toml(PROBLEMS_DIR / f"{problem}.toml")
        setup, space = prepare(cfg)
        trace = setup.traces[0].load(quiet=True)
        fns = {}
        for name in ("full", *SCREEN_FIDELITIES):
            f = FIDELITIES[name]
            s = replace(setup, washout_solver_step_s=f.get("washout_step_s", f["step_s"]),
                        platform_solver_step_s=f["step_s"])
            ev = Evaluator(s, trace=fidelity_trace(trace, f["factor"], f["how"], f["part"]),
                           quiet=True)
            fns[name] = _VectorEval(ev, space)
        _SCREEN_EVS[problem] = (fns, space)
    return _SCREEN_EVS[problem]


class _VectorEval:
    def __init__(self, ev: Evaluator, space: Any) -> None:
        self.ev, self.space = ev, space

    def __call__(self, x: np.ndarray) -> dict[str, float]:
        return {"fitness": self.ev(self.space.to_params(x)).fitness}


def screened_run(job: tuple[str, str, str, str | None, int, float, float]) -> dict[str, Any]:
    """One optimizer run with screening (``fidelity`` None: the plain arm), until ``cap``
    full-evaluation equivalents: the best full value against cost and CPU seconds."""
    from mcatune.tuning.optimizers import Budget, make_optimizer, minimize

    problem, arm, policy, fidelity, seed, cap, ratio = job
    fns, space = _screen_objectives(problem)
    if fidelity is None:
        obj: Any = Plain(fns["full"])
        book = obj.inner
    else:
        pol = POLICIES[policy]
        obj = Screening(fns[fidelity], fns["full"], ratio, pol["policy"], pol.get("k", 2),
                        pol.get("margin", 1e-3))
        book = obj
    method, options = SCREEN_ARMS[arm]
    opt = make_optimizer(method, space.lower, space.upper, seed=seed, **options)
    minimize(obj, opt, Budget(max_evaluations=10 * int(cap)), lambda p: book.cost >= cap)
    return {"problem": problem, "arm": arm, "policy": policy, "fidelity": fidelity,
            "seed": seed, "cap": cap, "cost_ratio": ratio, "n_cheap": book.n_cheap,
            "n_full": book.n_full, "n_fallback": book.n_fallback, "cost": book.cost,
            "cpu_s": book.cpu_s, "best_f": book.best_f, "history": book.history,
            "batches": getattr(book, "batches", [])}


PARTIAL_FILE = RESULTS / "multi_fidelity_partial.jsonl"
"""Every finished screening run, appended as it ends (an interrupted benchmark resumes)."""


def _job_key(j: Any) -> tuple[Any, ...]:
    if isinstance(j, dict):
        return (j["arm"], j["policy"], j["fidelity"], j["seed"])
    return (j[1], j[2], j[3], j[4])


def _partial() -> list[dict[str, Any]]:
    if not PARTIAL_FILE.exists():
        return []
    return [json.loads(line) for line in PARTIAL_FILE.read_text().splitlines() if line]


def _cost_at(history: list[list[float]], level: float, col: int) -> float | None:
    for row in history:
        if row[2] <= level:
            return float(row[col])
    return None


def phase_screening(args: argparse.Namespace) -> dict[str, Any]:
    import multiprocessing as mp

    fid = json.loads(OUT_FILE.read_text())["fidelities"]["problems"][SCREEN_PROBLEM]
    ratios = {n: fid["fidelities"][n]["cost_ratio_to_full"] for n in SCREEN_FIDELITIES}
    levels = {k: v["fitness"] for k, v in
              json.loads(LEVELS_FILE.read_text())["problems"][SCREEN_PROBLEM]["levels"].items()}
    schemes: list[tuple[str, str | None]] = [("plain", None)] + [
        (pol, f) for f in SCREEN_FIDELITIES for pol in POLICIES
        if (f, pol) not in SKIPPED]
    jobs = [(SCREEN_PROBLEM, arm, pol, f, seed, float(args.cap), ratios.get(f, 1.0))
            for seed in range(1, args.seeds + 1) for arm in SCREEN_ARMS
            for pol, f in schemes]
    done = {_job_key(r): r for r in _partial() if r["cap"] == float(args.cap)}
    runs = [done[_job_key(j)] for j in jobs if _job_key(j) in done]
    jobs = [j for j in jobs if _job_key(j) not in done]
    t0 = time.perf_counter()
    with mp.get_context("spawn").Pool(args.jobs, maxtasksperchild=8) as pool, \
            PARTIAL_FILE.open("a") as partial:
        for i, r in enumerate(pool.imap_unordered(screened_run, jobs), 1):
            runs.append(r)
            partial.write(json.dumps(r) + "\n")
            partial.flush()
            print(f"[{i}/{len(jobs)} {time.perf_counter() - t0:5.0f} s] {r['arm']:6s} "
                  f"{r['policy']:9s} {r['fidelity'] or 'full':22s} seed {r['seed']:2d}: best "
                  f"{r['best_f']:.5f}, {r['n_cheap']} cheap + {r['n_full']} full", flush=True)
    summary: dict[str, Any] = {}
    for arm in SCREEN_ARMS:
        for pol, f in schemes:
            key = f"{arm} {pol} {f or 'full'}"
            rs = sorted((r for r in runs if r["arm"] == arm and r["policy"] == pol
                         and r["fidelity"] == f), key=lambda r: r["seed"])
            cell: dict[str, Any] = {}
            for lname, level in levels.items():
                cost = [_cost_at(r["history"], level, 0) for r in rs]
                cpu = [_cost_at(r["history"], level, 1) for r in rs]
                cell[lname] = {"cost_per_seed": cost, "cpu_s_per_seed": cpu,
                               "reached": f"{sum(c is not None for c in cost)}/{len(cost)}",
                               "cost_median": _median_censored(cost),
                               "cpu_s_median": _median_censored(cpu)}
            cell["best_at_cap_median"] = float(np.median([r["best_f"] for r in rs]))
            cell["full_share_median"] = float(np.median(
                [r["n_full"] / r["cost"] for r in rs]))
            summary[key] = cell
    out = {"machine_before_end": _machine(), "problem": SCREEN_PROBLEM, "levels": levels,
           "cost_ratios": ratios, "policies": POLICIES, "cap_full_equivalents": args.cap,
           "seeds": args.seeds, "summary": summary, "runs": runs}
    _print_screening(out)
    return out


def _median_censored(values: list[float | None]) -> float | None:
    """Median with runs that never reached the level counted as beyond the cap (None when
    the median run did not reach it)."""
    vals = sorted(math.inf if v is None else v for v in values)
    med = float(np.median(vals)) if vals else math.inf
    return med if math.isfinite(med) else None


def _print_screening(out: dict[str, Any]) -> None:
    levels = list(out["levels"])
    print(f"\n{out['problem']}: full-evaluation equivalents (CPU s) to each level, median "
          f"over {out['seeds']} seeds, runs that reached it")
    print(f"{'scheme':36s} " + " ".join(f"{lv:>24s}" for lv in levels) + "   best@cap")
    for key, cell in out["summary"].items():
        cells = []
        for lv in levels:
            c = cell[lv]
            n = "-" if c["cost_median"] is None else f"{c['cost_median']:.0f}"
            cpu = "-" if c["cpu_s_median"] is None else f"{c['cpu_s_median']:.2f}"
            cells.append(f"{n:>6s} ({cpu:>5s} s) {c['reached']:>5s}")
        print(f"{key:36s} " + " ".join(f"{x:>24s}" for x in cells)
              + f"   {cell['best_at_cap_median']:.5f}")


def _machine() -> dict[str, Any]:
    return {"cpus": os.cpu_count(), "load_average_1_5_15": [round(x, 2) for x in os.getloadavg()]}


def _merge_write(key: str, value: Any) -> None:
    data = json.loads(OUT_FILE.read_text()) if OUT_FILE.exists() else {}
    data[key] = value
    RESULTS.mkdir(parents=True, exist_ok=True)
    OUT_FILE.write_text(json.dumps(data, indent=1) + "\n")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--phase", nargs="+", default=["fidelities"],
                    choices=["fidelities", "screening"])
    ap.add_argument("--problems", nargs="+", default=list(PROBLEMS))
    ap.add_argument("--random-sets", type=int, default=200)
    ap.add_argument("--group-sets", type=int, default=100)
    ap.add_argument("--seed", type=int, default=17)
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--cap", type=float, default=1200.0)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    if "fidelities" in args.phase:
        _merge_write("fidelities", phase_fidelities(args))
    if "screening" in args.phase:
        _merge_write("screening", phase_screening(args))


if __name__ == "__main__":
    main()
