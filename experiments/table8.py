"""Paper Table 8: mean best NPC against the number of free parameters (2, 4, 8, 18) and the
time budget, for the paper's GA and, with the same budgets, CMA-ES and DE.

Run from the repository root: ``.venv/bin/python experiments/table8.py [--quick]``.
Inputs: ``experiments/lap.toml``, ``experiments/paper_values.toml``. Writes
``table8.{csv,json,md}`` into ``reports/experiments/``. Each (parameter set, optimizer,
seed) is one run to the largest budget; the smaller budgets are read from its best-so-far
history. All optimizers start from the same seeds.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from experiments.common import (
    Cell,
    Job,
    common_args,
    load_toml,
    machine,
    markdown_table,
    out_dir_for,
    paper_evaluations,
    print_progress,
    run_jobs,
    runs_dir_for,
    write_outputs,
)

OPTIMIZER_LABELS = {"ga": "GA (Table 7)", "cmaes": "CMA-ES", "de": "DE"}


def plan(cfg: dict[str, Any], quick: bool, n_seeds: int | None) -> dict[str, Any]:
    q = cfg["quick"] if quick else {}
    t8 = cfg["table8"]
    times = q.get("table8_times_s", cfg["table8_times_s"])
    sets = q.get("table8_parameter_sets", t8["parameter_sets"])
    seeds = list(range(1, 1 + int(n_seeds or q.get("seeds", t8["seeds"]))))
    return {"times_s": times, "budgets": [paper_evaluations(t) for t in times],
            "parameter_sets": sets, "optimizers": t8["optimizers"], "seeds": seeds}


def ga_options(cfg: dict[str, Any]) -> tuple[tuple[str, Any], ...]:
    base = dict(cfg["ga_sweeps"]["base"])
    base["population_size"] = int(base["population_size"])
    return tuple(sorted(base.items()))


def make_jobs(cfg: dict[str, Any], p: dict[str, Any], runs_dir: str) -> list[Job]:
    jobs = []
    for pset in p["parameter_sets"]:
        free = tuple(cfg["parameter_sets"][pset])
        for opt in p["optimizers"]:
            options = ga_options(cfg) if opt == "ga" else ()
            for seed in p["seeds"]:
                jobs.append(Job(
                    name=f"{pset}-{opt}-s{seed}", experiment="table8", optimizer=opt,
                    seed=seed, max_evaluations=max(p["budgets"]), free=free,
                    trace=cfg["trace"], platform=cfg["platform"],
                    metrics=tuple(cfg["metrics"]), dofs=tuple(cfg["dofs"]), options=options,
                    checkpoints=tuple(p["budgets"]), runs_dir=runs_dir,
                    workspace_mode=cfg.get("workspace_mode")))
    # the longest runs first, so the pool does not end on one long job
    return sorted(jobs, key=lambda j: -len(j.free))


def summarise(cfg: dict[str, Any], paper: dict[str, Any], p: dict[str, Any],
              results: list[dict[str, Any]]) -> tuple[list[dict], dict[str, Any], str]:
    by_name = {r["name"]: r for r in results}
    rows: list[dict[str, Any]] = []
    cells: dict[tuple[str, str, int], Cell] = {}
    for pset in p["parameter_sets"]:
        n = len(cfg["parameter_sets"][pset])
        for opt in p["optimizers"]:
            for t, b in zip(p["times_s"], p["budgets"], strict=True):
                c = Cell([by_name[f"{pset}-{opt}-s{s}"]["checkpoints"][str(b)]
                          for s in p["seeds"]])
                cells[(pset, opt, b)] = c
                rows.append({"parameter_set": pset, "n_parameters": n, "optimizer": opt,
                             "paper_time_s": t, "evaluations": b, **c.as_dict()})
    header = ["free parameters", "optimizer",
              *[f"{t} s ({b} ev.)" for t, b in zip(p["times_s"], p["budgets"], strict=True)]]
    body = []
    pt = paper.get("table8", {})
    for pset in p["parameter_sets"]:
        n = len(cfg["parameter_sets"][pset])
        for opt in p["optimizers"]:
            line = [n, OPTIMIZER_LABELS.get(opt, opt)]
            for b in p["budgets"]:
                c = cells[(pset, opt, b)]
                best = min(p["optimizers"], key=lambda o, b=b: cells[(pset, o, b)].mean)
                line.append(f"**{c.fmt(4)}**" if opt == best else c.fmt(4))
            body.append(line)
        if pt and n in pt["parameters"]:
            row = pt["npc"][pt["parameters"].index(n)]
            body.append([n, "paper's GA", *[f"{row[pt['times_s'].index(t)]:.4f}"
                                            if t in pt["times_s"] else "–"
                                            for t in p["times_s"]]])
    winners = []
    for b in p["budgets"]:
        wins = {o: 0 for o in p["optimizers"]}
        for pset in p["parameter_sets"]:
            wins[min(p["optimizers"], key=lambda o, b=b, s=pset: cells[(s, o, b)].mean)] += 1
        winners.append(", ".join(f"{OPTIMIZER_LABELS.get(o, o)} {k}" for o, k in wins.items()
                                 if k))
    best_rows = markdown_table(
        ["budget", "best optimizer (number of parameter sets where its mean is lowest)"],
        [[f"{t} s ({b} ev.)", w] for t, b, w in zip(p["times_s"], p["budgets"], winners,
                                                     strict=True)])
    summary = {"cells": {f"{k[0]}|{k[1]}|{k[2]}": c.as_dict() for k, c in cells.items()},
               "winners": dict(zip(map(str, p["budgets"]), winners, strict=True)),
               "max_std": {o: max(c.std for k, c in cells.items() if k[1] == o)
                           for o in p["optimizers"]}}
    md = markdown_table(header, body) + "\n" + best_rows
    return rows, summary, md


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = common_args(__doc__).parse_args(argv)
    cfg, paper = load_toml("lap.toml"), load_toml("paper_values.toml")
    p = plan(cfg, args.quick, args.seeds)
    jobs = make_jobs(cfg, p, runs_dir_for(args))
    t0 = time.perf_counter()
    results = run_jobs(jobs, args.workers, print_progress)
    wall = time.perf_counter() - t0
    rows, summary, md = summarise(cfg, paper, p, results)
    n_ev = sum(r["n_evaluations"] for r in results)
    n_sim = sum(r["n_simulated"] for r in results)
    head = (f"Table 8 on `{cfg['trace']}` with {cfg['platform'].split('.')[-1]}, NPC over "
            f"{', '.join(cfg['dofs'])}; mean ± std of the best NPC over {len(p['seeds'])} "
            f"seeds; {len(jobs)} runs, {n_ev} evaluations ({n_sim} simulated), wall time "
            f"{wall:.0f} s on {args.workers} workers. Bold: best mean of the three optimizers "
            "for that parameter set and budget. Max std: "
            + ", ".join(f"{OPTIMIZER_LABELS.get(o, o)} {v:.4f}"
                        for o, v in summary["max_std"].items()) + ".\n\n")
    out = {"experiment": "table8", "quick": args.quick, "wall_time_s": wall,
           "workers": args.workers, "times_s": p["times_s"], "budgets": p["budgets"],
           "seeds": p["seeds"],
           "parameter_sets": {s: cfg["parameter_sets"][s] for s in p["parameter_sets"]},
           "evaluations_total": n_ev, "simulations_total": n_sim, **summary,
           "machine": machine(),
           "command": "python experiments/table8.py" + (" --quick" if args.quick else ""),
           "runs": results}
    write_outputs(out_dir_for(args), "table8", rows, out, head + md)
    print(head + md)
    return out


if __name__ == "__main__":
    main()
