"""Paper Tables 3-6: the GA's mutation probability, population size, elitism and survival
rate swept one at a time on the lap, mean best NPC (± std over seeds) per time budget.

Run from the repository root: ``.venv/bin/python experiments/ga_sweeps.py [--quick]``.
Inputs: ``experiments/lap.toml`` (settings), ``experiments/paper_values.toml`` (the paper's
numbers, shown alongside). Writes ``ga_sweeps.{csv,json,md}`` into ``reports/experiments/``.
Each (setting, seed) is one GA run to the largest budget; the smaller budgets are read from
its best-so-far history, so a row is what the same runs had found by then.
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

TABLES = ("table3", "table4", "table5", "table6")
KEYS = ("population_size", "mutation_probability", "elitism_rate", "survival_rate")
SHORT = {"population_size": "pop", "mutation_probability": "mut", "elitism_rate": "eli",
         "survival_rate": "sur"}


def ga_settings(cfg: dict[str, Any], table: str, value: float) -> dict[str, float]:
    """The four GA settings of one cell of a sweep table."""
    t = cfg["ga_sweeps"][table]
    s = {**cfg["ga_sweeps"]["base"], **t.get("fixed", {}), t["setting"]: value}
    s["population_size"] = int(s["population_size"])
    return {k: s[k] for k in KEYS}


def settings_name(s: dict[str, float]) -> str:
    return "ga-" + "-".join(f"{SHORT[k]}{s[k]:g}" for k in KEYS)


def plan(cfg: dict[str, Any], quick: bool, n_seeds: int | None) -> dict[str, Any]:
    q = cfg["quick"] if quick else {}
    times = q.get("ga_sweep_times_s", cfg["ga_sweep_times_s"])
    n_values = q.get("values_per_table")
    tables = {t: cfg["ga_sweeps"][t]["values"][:n_values] for t in TABLES}
    seeds = list(range(1, 1 + int(n_seeds or q.get("seeds", cfg["ga_sweeps"]["seeds"]))))
    return {"times_s": times, "budgets": [paper_evaluations(t) for t in times],
            "tables": tables, "seeds": seeds}


def make_jobs(cfg: dict[str, Any], p: dict[str, Any], runs_dir: str) -> list[Job]:
    """One job per distinct GA setting and seed (cells shared by tables run once)."""
    free = tuple(cfg["parameter_sets"][cfg["ga_sweeps"]["parameter_set"]])
    settings: dict[str, dict[str, float]] = {}
    for table, values in p["tables"].items():
        for v in values:
            s = ga_settings(cfg, table, v)
            settings[settings_name(s)] = s
    jobs = []
    for name, s in settings.items():
        for seed in p["seeds"]:
            jobs.append(Job(
                name=f"{name}-s{seed}", experiment="ga_sweeps", optimizer="ga", seed=seed,
                max_evaluations=max(p["budgets"]), free=free, trace=cfg["trace"],
                platform=cfg["platform"], metrics=tuple(cfg["metrics"]),
                dofs=tuple(cfg["dofs"]), options=tuple(sorted(s.items())),
                checkpoints=tuple(p["budgets"]), runs_dir=runs_dir,
                workspace_mode=cfg.get("workspace_mode")))
    return jobs


def summarise(cfg: dict[str, Any], paper: dict[str, Any], p: dict[str, Any],
              results: list[dict[str, Any]]) -> tuple[list[dict], dict[str, Any], str]:
    by_name = {r["name"]: r for r in results}
    rows, summary, md = [], {}, []
    for table, values in p["tables"].items():
        setting = cfg["ga_sweeps"][table]["setting"]
        tsum: dict[str, Any] = {"setting": setting, "values": values, "cells": {}}
        body = []
        for t, b in zip(p["times_s"], p["budgets"], strict=True):
            cells = []
            for v in values:
                s = ga_settings(cfg, table, v)
                c = Cell([by_name[f"{settings_name(s)}-s{seed}"]["checkpoints"][str(b)]
                          for seed in p["seeds"]])
                cells.append(c)
                rows.append({"table": table, "setting": setting, "value": v,
                             "paper_time_s": t, "evaluations": b, **c.as_dict(),
                             "ga": settings_name(s)})
                tsum["cells"][f"{v}@{b}"] = c.as_dict()
            best = min(range(len(values)), key=lambda i: cells[i].mean)
            ours = [c.fmt(4) if i != best else f"**{c.fmt(4)}**" for i, c in enumerate(cells)]
            paper_best = "–"
            pv = paper.get(table)
            if pv and t in (100, 500, 1000):
                row = pv["npc"][[100, 500, 1000].index(t)]
                paper_best = f"{pv['values'][min(range(len(row)), key=row.__getitem__)]:g}"
            body.append([f"{t} s ({b} ev.)", *ours, values[best], paper_best])
        summary[table] = tsum
        fixed = {k: v for k, v in ga_settings(cfg, table, values[0]).items() if k != setting}
        md.append(f"### {table}: {setting} (others: "
                  f"{', '.join(f'{k} = {v:g}' for k, v in fixed.items())})\n\n")
        md.append(markdown_table(["budget", *[f"{v:g}" for v in values], "best here",
                                  "best in paper"], body))
        md.append("\n")
    return rows, summary, "".join(md)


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
    head = (f"GA settings sweeps (paper Tables 3-6) on `{cfg['trace']}` with "
            f"{cfg['platform'].split('.')[-1]}, {len(jobs[0].free)} free parameters "
            f"({cfg['ga_sweeps']['parameter_set']}), NPC over {', '.join(cfg['dofs'])}; "
            f"mean ± std of the best NPC over {len(p['seeds'])} seeds; "
            f"{len(jobs)} runs, {n_ev} evaluations ({n_sim} simulated, the rest repeated "
            f"vectors), wall time {wall:.0f} s on {args.workers} workers. Bold: best "
            "mean in the row.\n\n")
    out = {"experiment": "ga_sweeps", "quick": args.quick, "wall_time_s": wall,
           "workers": args.workers, "times_s": p["times_s"], "budgets": p["budgets"],
           "seeds": p["seeds"], "free": list(jobs[0].free), "evaluations_total": n_ev,
           "simulations_total": n_sim, "tables": summary, "machine": machine(),
           "command": "python experiments/ga_sweeps.py" + (" --quick" if args.quick else ""),
           "runs": results}
    write_outputs(out_dir_for(args), "ga_sweeps", rows, out, head + md)
    print(head + md)
    return out


if __name__ == "__main__":
    main()
