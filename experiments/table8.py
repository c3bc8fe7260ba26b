"""Paper Table 8: mean best NPC against the number of free parameters (2, 4, 8, 18) and the
time budget, for the paper's GA and, with the same budgets, CMA-ES and DE.

Run from the repository root: ``.venv/bin/python experiments/table8.py [--quick]``.
Inputs: ``experiments/lap.toml``, ``experiments/paper_values.toml``. Writes
``table8.{csv,json,md}`` into ``reports/experiments/``. Each (parameter set, optimizer,
seed) is one run to the largest budget; the smaller budgets are read from its best-so-far
history. All optimizers start from the same seeds.

``--objective new`` runs the same budgets with mcatune's default objective instead of the
paper's: the workspace rule and the false-cue rule as constraints (``workspace_mode =
None`` in the jobs: the evaluator's defaults), on the plan of
``[table8_new_objective]`` in ``lap.toml``, and writes ``table8_new_objective.{csv,json,md}``.
Its tables give, per cell, how many seeds found a feasible set by that budget and the
fidelity (NPC) of the feasible bests, next to the paper's objective on the same seeds
(when those runs exist under ``runs/experiments/table8/``) and whether the paper
objective's best sets pass the two rules.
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
    job_evaluations,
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
from mcatune.runs.layout import SUMMARY_FILE

OPTIMIZER_LABELS = {"ga": "GA (Table 7)", "cmaes": "CMA-ES", "de": "DE"}


OBJECTIVES = {
    # objective: (experiment folder under runs/experiments/, plan table of lap.toml, stem)
    "paper": ("table8", "table8", "table8"),
    "new": ("table8_new_objective", "table8_new_objective", "table8_new_objective"),
}
FEASIBLE_BELOW = 1.0e6
"""A fitness at or above this is an infeasible set in constraint mode
(:data:`mcatune.evaluation.workspace.WORKSPACE_CONSTRAINT_OFFSET` + its violation)."""


def plan(cfg: dict[str, Any], quick: bool, n_seeds: int | None, objective: str = "paper",
         sets: list[str] | None = None, optimizers: list[str] | None = None
         ) -> dict[str, Any]:
    q = cfg["quick"] if quick else {}
    t8 = {**cfg["table8"], **cfg.get(OBJECTIVES[objective][1], {})}
    times = q.get("table8_times_s", cfg["table8_times_s"])
    sets = sets or q.get("table8_parameter_sets", t8["parameter_sets"])
    seeds = list(range(1, 1 + int(n_seeds or q.get("seeds", t8["seeds"]))))
    return {"times_s": times, "budgets": [paper_evaluations(t) for t in times],
            "parameter_sets": sets, "optimizers": optimizers or t8["optimizers"],
            "seeds": seeds, "objective": objective}


def ga_options(cfg: dict[str, Any]) -> tuple[tuple[str, Any], ...]:
    base = dict(cfg["ga_sweeps"]["base"])
    base["population_size"] = int(base["population_size"])
    return tuple(sorted(base.items()))


def make_jobs(cfg: dict[str, Any], p: dict[str, Any], runs_dir: str,
              objective: str | None = None) -> list[Job]:
    """The plan's jobs; ``objective`` "paper" (the default: ``p["objective"]``) with the
    ``workspace_mode`` of lap.toml ("off": indicators only), "new" with None (the
    evaluator's defaults: workspace and false-cue constraints)."""
    objective = objective or p.get("objective", "paper")
    experiment = OBJECTIVES[objective][0]
    mode = cfg.get("workspace_mode") if objective == "paper" else None
    jobs = []
    for pset in p["parameter_sets"]:
        free = tuple(cfg["parameter_sets"][pset])
        for opt in p["optimizers"]:
            options = ga_options(cfg) if opt == "ga" else ()
            for seed in p["seeds"]:
                jobs.append(Job(
                    name=f"{pset}-{opt}-s{seed}", experiment=experiment, optimizer=opt,
                    seed=seed, max_evaluations=max(p["budgets"]), free=free,
                    trace=cfg["trace"], platform=cfg["platform"],
                    metrics=tuple(cfg["metrics"]), dofs=tuple(cfg["dofs"]), options=options,
                    checkpoints=tuple(p["budgets"]), runs_dir=runs_dir,
                    workspace_mode=mode))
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


# --- the new objective ------------------------------------------------------------

CUE_DOFS = ("f_x", "f_y", "f_z", "w_x", "w_y", "w_z")


def set_figures(row: Any) -> dict[str, Any]:
    """The workspace and false-cue figures of one recorded evaluation (a frame row)."""
    cues = {d: float(row[f"false_cue.{d}_s"]) for d in CUE_DOFS
            if f"false_cue.{d}_s" in row.index}
    worst = max(cues, key=cues.__getitem__) if cues else None
    ws_ok = bool(row["workspace_feasible"] >= 0.5)
    fc_ok = bool(row["false_cue_feasible"] >= 0.5)
    return {"fidelity": float(row["fidelity"]), "fitness": float(row["fitness"]),
            "workspace_feasible": ws_ok, "false_cue_feasible": fc_ok,
            "feasible": ws_ok and fc_ok,
            "limit_time_s": float(row["limit_time_s"]),
            "peak_stroke_fraction": float(row["peak_stroke_fraction"]),
            "workspace_violation": float(row["workspace_violation"]),
            "false_cue_violation": float(row["false_cue_violation"]),
            "false_cue_time_s": float(row["false_cue_time_s"]),
            "false_cue_worst_s": float(row["false_cue_worst_s"]),
            "false_cue_worst_dof": worst, "false_cue_s": cues,
            "parameters": {k[6:]: float(v) for k, v in row.items()
                           if str(k).startswith("param:")}}


def run_figures(job: Job) -> dict[str, Any]:
    """From a finished job's records: its best set's figures (lowest fitness), the best
    set that passes both rules (None if none did) and the share of such sets."""
    frame = job_evaluations(job)
    frame = frame[frame["fitness"].notna()]
    best = set_figures(frame.loc[frame["fitness"].idxmin()])
    ok = frame[(frame["workspace_feasible"] >= 0.5) & (frame["false_cue_feasible"] >= 0.5)]
    best_ok = set_figures(ok.loc[ok["fidelity"].idxmin()]) if len(ok) else None
    return {"best": best, "best_feasible": best_ok, "n_records": int(len(frame)),
            "n_feasible_records": int(len(ok)),
            "n_workspace_feasible": int((frame["workspace_feasible"] >= 0.5).sum()),
            "n_false_cue_feasible": int((frame["false_cue_feasible"] >= 0.5).sum())}


def first_feasible(history: list[tuple[int, float]]) -> int | None:
    """Evaluations until the first feasible set (constraint mode), None if never."""
    for n, f in history:
        if f < FEASIBLE_BELOW:
            return int(n)
    return None


def _fmt_feasible(values: list[float], n: int) -> str:
    ok = [v for v in values if v < FEASIBLE_BELOW]
    if not ok:
        return f"0/{n} –"
    c = Cell(ok)
    return f"{len(ok)}/{n} " + (c.fmt(4) if len(ok) > 1 else f"{c.mean:.4f}")


def _cue(f: dict[str, Any]) -> str:
    if not f["false_cue_worst_s"] > 0:
        return "none"
    return f"{f['false_cue_worst_s']:.1f} s {f['false_cue_worst_dof']}"


def summarise_new(cfg: dict[str, Any], p: dict[str, Any], jobs: list[Job],
                  results: list[dict[str, Any]], paper_jobs: list[Job]
                  ) -> tuple[list[dict], dict[str, Any], str]:
    """Tables of the new objective, next to the paper's on the same seeds where run."""
    by_name = {r["name"]: r for r in results}
    job_by = {j.name: j for j in jobs}
    paper_by = {j.name: j for j in paper_jobs
                if (j.run_dir / SUMMARY_FILE).exists()
                or (j.run_dir / "result.json").exists()}
    from experiments.common import run_job

    paper_res = {n: run_job(j) for n, j in paper_by.items()}  # finished: reused, not run
    rows: list[dict[str, Any]] = []
    runs: dict[str, Any] = {}
    ns = len(p["seeds"])
    header = ["free parameters", "objective", "optimizer",
              *[f"{t} s ({b} ev.)" for t, b in zip(p["times_s"], p["budgets"], strict=True)]]
    body = []
    ranks: dict[tuple[str, str, int], tuple[int, float]] = {}
    for pset in p["parameter_sets"]:
        n = len(cfg["parameter_sets"][pset])
        for opt in p["optimizers"]:
            names = [f"{pset}-{opt}-s{s}" for s in p["seeds"]]
            line = [n, "new", OPTIMIZER_LABELS.get(opt, opt)]
            for t, b in zip(p["times_s"], p["budgets"], strict=True):
                vals = [by_name[nm]["checkpoints"][str(b)] for nm in names]
                ok = [v for v in vals if v < FEASIBLE_BELOW]
                ranks[(pset, opt, b)] = (-len(ok), float(sum(ok) / len(ok)) if ok
                                         else float("inf"))
                line.append(_fmt_feasible(vals, ns))
                rows.append({"parameter_set": pset, "n_parameters": n, "optimizer": opt,
                             "objective": "new", "paper_time_s": t, "evaluations": b,
                             "n_seeds": ns, "n_feasible": len(ok),
                             **(Cell(ok).as_dict() if ok else {"mean": None})})
            body.append(line)
            if all(nm in paper_res for nm in names):
                pline = [n, "paper", OPTIMIZER_LABELS.get(opt, opt)]
                for t, b in zip(p["times_s"], p["budgets"], strict=True):
                    c = Cell([paper_res[nm]["checkpoints"][str(b)] for nm in names])
                    pline.append(c.fmt(4))
                    rows.append({"parameter_set": pset, "n_parameters": n, "optimizer": opt,
                                 "objective": "paper", "paper_time_s": t,
                                 "evaluations": b, "n_seeds": ns, **c.as_dict()})
                body.append(pline)
            for nm in names:
                r = by_name[nm]
                entry = {"new": {**run_figures(job_by[nm]),
                                 "checkpoints": r["checkpoints"],
                                 "first_feasible_at": first_feasible(r["history"]),
                                 "best_fitness": r["best_fitness"],
                                 "n_evaluations": r["n_evaluations"],
                                 "wall_time_s": r["wall_time_s"]}}
                if nm in paper_res:
                    entry["paper"] = {**run_figures(paper_by[nm]),
                                      "checkpoints": paper_res[nm]["checkpoints"],
                                      "best_fitness": paper_res[nm]["best_fitness"]}
                runs[nm] = entry
    # per run: the best sets under each objective
    b_max = max(p["budgets"])
    run_body = []
    for nm, e in runs.items():
        nw = e["new"]
        best_new = nw["best"]
        line = [nm, f"{best_new['fidelity']:.4f}" if best_new["feasible"] else
                f"infeasible (violation {best_new['fitness'] - FEASIBLE_BELOW:.3g})",
                "–" if nw["first_feasible_at"] is None else nw["first_feasible_at"],
                f"{nw['n_feasible_records']}/{nw['n_records']}",
                f"{best_new['peak_stroke_fraction']:.2f}, {best_new['limit_time_s']:.2f} s",
                _cue(best_new)]
        if "paper" in e:
            pb = e["paper"]["best"]
            verdict = "passes" if pb["feasible"] else ", ".join(
                x for x, bad in (("end stops/stroke", not pb["workspace_feasible"]),
                                 ("false cues", not pb["false_cue_feasible"])) if bad)
            pf = e["paper"]["best_feasible"]
            line += [f"{pb['fidelity']:.4f}",
                     f"{pb['peak_stroke_fraction']:.2f}, {pb['limit_time_s']:.1f} s",
                     _cue(pb), verdict,
                     "–" if pf is None else f"{pf['fidelity']:.4f}"]
        else:
            line += ["not run"] * 5
        run_body.append(line)
    winners = []
    for b in p["budgets"]:
        wins = {o: 0 for o in p["optimizers"]}
        none = 0
        for pset in p["parameter_sets"]:
            w = min(p["optimizers"], key=lambda o, b=b, s=pset: ranks[(s, o, b)])
            if ranks[(pset, w, b)][0] == 0:
                none += 1  # no optimizer has a feasible set there
            else:
                wins[w] += 1
        winners.append(", ".join([f"{OPTIMIZER_LABELS.get(o, o)} {k}"
                                  for o, k in wins.items() if k]
                                 + ([f"no feasible set {none}"] if none else [])))
    md = (markdown_table(header, body) + "\n"
          "Cells of the new objective: seeds with a feasible set by that budget / seeds, "
          "then mean ± std of those seeds' best NPC (feasible sets only). Rows 'paper': "
          "the paper's objective (workspace rule and false-cue rule off), the same seeds "
          "and budgets (runs of `experiments/table8.py`).\n\n"
          + markdown_table(
              ["budget", "best optimizer under the new objective (parameter sets; most "
               "feasible seeds first, then lowest mean)"],
              [[f"{t} s ({b} ev.)", w] for t, b, w in zip(p["times_s"], p["budgets"],
                                                           winners, strict=True)])
          + "\n" + f"Per run, at {b_max} evaluations:\n\n"
          + markdown_table(
              ["run", "new: best NPC", "new: evaluations to the first feasible set",
               "new: feasible / simulated sets", "new best: peak stroke, time at a stop",
               "new best: longest false cue", "paper: best NPC",
               "paper best: peak stroke, time at a stop", "paper best: longest false cue",
               "paper best under the new rules", "paper: best admissible set it saw"],
              run_body))
    summary = {"runs": runs,
               "winners": dict(zip(map(str, p["budgets"]), winners, strict=True))}
    return rows, summary, md


def reused_note(results: list[dict[str, Any]]) -> str:
    """Says how many runs an invocation took from earlier ones (their time not in its
    wall time)."""
    k = sum(bool(r.get("reused")) for r in results)
    return (f" ({k} of the runs reused from an earlier invocation: their time is not in "
            "this wall time)") if k else ""


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = common_args(__doc__)
    ap.add_argument("--objective", choices=tuple(OBJECTIVES), default="paper",
                    help="paper: indicators only (workspace_mode of lap.toml, no false-cue "
                         "rule); new: mcatune's defaults, workspace and false-cue "
                         "constraints, on the plan of [table8_new_objective]")
    ap.add_argument("--sets", nargs="+", default=None, help="parameter sets (override)")
    ap.add_argument("--optimizers", nargs="+", default=None, help="optimizers (override)")
    args = ap.parse_args(argv)
    cfg, paper = load_toml("lap.toml"), load_toml("paper_values.toml")
    p = plan(cfg, args.quick, args.seeds, args.objective, args.sets, args.optimizers)
    jobs = make_jobs(cfg, p, runs_dir_for(args))
    t0 = time.perf_counter()
    results = run_jobs(jobs, args.workers, print_progress)
    wall = time.perf_counter() - t0
    if args.objective == "new":
        return main_new(args, cfg, p, jobs, results, wall)
    rows, summary, md = summarise(cfg, paper, p, results)
    n_ev = sum(r["n_evaluations"] for r in results)
    n_sim = sum(r["n_simulated"] for r in results)
    head = (f"Table 8 on `{cfg['trace']}` with {cfg['platform'].split('.')[-1]}, NPC over "
            f"{', '.join(cfg['dofs'])}; mean ± std of the best NPC over {len(p['seeds'])} "
            f"seeds; {len(jobs)} runs, {n_ev} evaluations ({n_sim} simulated), wall time "
            f"{wall:.0f} s on {args.workers} workers{reused_note(results)}. Bold: best mean "
            "of the three optimizers "
            "for that parameter set and budget. Max std: "
            + ", ".join(f"{OPTIMIZER_LABELS.get(o, o)} {v:.4f}"
                        for o, v in summary["max_std"].items()) + ".\n\n")
    out = {"experiment": "table8", "objective": "paper", "quick": args.quick,
           "wall_time_s": wall,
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


def paper_check(cfg: dict[str, Any], runs_dir: str) -> tuple[dict[str, Any], str]:
    """Every finished run of the paper's Table 8 plan (all sets, optimizers, seeds),
    judged by the two rules from its records (no new simulation): is its best set
    feasible, and the best feasible set it simulated on the way."""
    p = plan(cfg, False, None, "paper")
    out: dict[str, Any] = {}
    body = []
    for pset in p["parameter_sets"]:
        n = len(cfg["parameter_sets"][pset])
        for opt in p["optimizers"]:
            figs = []
            for job in make_jobs(cfg, {**p, "parameter_sets": [pset], "optimizers": [opt]},
                                 runs_dir, objective="paper"):
                if (job.run_dir / "summary.json").exists():
                    f = run_figures(job)
                    out[job.name] = f
                    figs.append(f)
            if not figs:
                continue
            best = [f["best"] for f in figs]
            adm = [f["best_feasible"]["fidelity"] for f in figs if f["best_feasible"]]
            body.append([
                n, OPTIMIZER_LABELS.get(opt, opt), len(figs),
                f"{Cell([b['fidelity'] for b in best]).mean:.4f}",
                f"{sum(b['workspace_feasible'] for b in best)}/{len(best)}",
                f"{min(b['limit_time_s'] for b in best):.1f}-"
                f"{max(b['limit_time_s'] for b in best):.1f} s",
                f"{min(b['peak_stroke_fraction'] for b in best):.2f}-"
                f"{max(b['peak_stroke_fraction'] for b in best):.2f}",
                f"{sum(b['false_cue_feasible'] for b in best)}/{len(best)}",
                f"{min(b['false_cue_worst_s'] for b in best):.1f}-"
                f"{max(b['false_cue_worst_s'] for b in best):.1f} s ("
                + "/".join(sorted({b['false_cue_worst_dof'] for b in best
                                   if b['false_cue_worst_s'] > 0})) + ")",
                f"{sum(b['feasible'] for b in best)}/{len(best)}",
                f"{sum(f['n_feasible_records'] for f in figs)}/"
                f"{sum(f['n_records'] for f in figs)}",
                (f"{len(adm)}/{len(figs)}: {Cell(adm).mean:.4f}" if adm else f"0/{len(figs)}")])
    md = markdown_table(
        ["free parameters", "optimizer", "runs", "mean best NPC (paper's objective)",
         "best set within the workspace rule", "its time at an end stop",
         "its peak stroke fraction", "best set within the false-cue rule",
         "its longest false cue (channel)", "best set feasible under both",
         "feasible / simulated sets of these runs",
         "runs that simulated a feasible set: mean of their best feasible NPC"], body)
    return out, md


def main_new(args: Any, cfg: dict[str, Any], p: dict[str, Any], jobs: list[Job],
             results: list[dict[str, Any]], wall: float) -> dict[str, Any]:
    """Tables of ``--objective new``: ``table8_new_objective.{csv,json,md}``."""
    paper_jobs = make_jobs(cfg, p, runs_dir_for(args), objective="paper")
    rows, summary, md = summarise_new(cfg, p, jobs, results, paper_jobs)
    check, check_md = paper_check(cfg, runs_dir_for(args))
    summary["paper_runs_under_new_rules"] = check
    md += ("\nThe paper's objective under the new rules: every finished run of "
           "`experiments/table8.py` (all parameter sets, optimizers and seeds of its plan), "
           "its best set judged by the workspace and false-cue rules from its records "
           "(each evaluation records both, whatever the objective), at the largest "
           "budget.\n\n" + check_md)
    n_ev = sum(r["n_evaluations"] for r in results)
    n_sim = sum(r["n_simulated"] for r in results)
    head = (f"Table 8 with the new objective on `{cfg['trace']}` with "
            f"{cfg['platform'].split('.')[-1]}: NPC over {', '.join(cfg['dofs'])}, subject "
            "to the workspace rule (no time at an end stop, at most 90 % of each actuator's "
            "half stroke) and the false-cue rule (no channel with more than 0.5 s of felt "
            "motion above its perception threshold that the vehicle does not make), both as "
            "constraints (mcatune's defaults). Parameter sets "
            f"{', '.join(p['parameter_sets'])}; {', '.join(p['optimizers'])}; seeds "
            f"{', '.join(map(str, p['seeds']))}; {len(jobs)} runs, {n_ev} evaluations "
            f"({n_sim} simulated), wall time {wall:.0f} s on {args.workers} workers"
            f"{reused_note(results)}.\n\n")
    out = {"experiment": "table8_new_objective", "objective": "new", "quick": args.quick,
           "wall_time_s": wall, "workers": args.workers, "times_s": p["times_s"],
           "budgets": p["budgets"], "seeds": p["seeds"],
           "optimizers": p["optimizers"],
           "parameter_sets": {s: cfg["parameter_sets"][s] for s in p["parameter_sets"]},
           "evaluations_total": n_ev, "simulations_total": n_sim, **summary,
           "machine": machine(),
           "command": "python experiments/table8.py --objective new"
                      + (" --quick" if args.quick else ""),
           "results": results}
    write_outputs(out_dir_for(args), "table8_new_objective", rows, out, head + md)
    print(head + md)
    return out


if __name__ == "__main__":
    main()
