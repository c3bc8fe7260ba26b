"""Paper Table 2: exhaustive grid, Monte-Carlo and the paper's GA on the 1 Hz surge sine,
with only the Y LPF break frequency and the Y tilt limit free and NPC of f_y as fitness.

Every other parameter is "neutral" (``experiments/table2.toml``): at a value where its block
does not act on this input, e.g. a tilt rate limit far above the 112 deg/s the sine needs,
and, for the ``*_unlimited`` variants, a platform whose stroke, speed and acceleration
limits the sine never reaches. Other variants keep the rig's own limits or the FMU defaults,
to show what collapses the tilt limit.

Run from the repository root: ``.venv/bin/python experiments/table2.py [--quick]``.
Inputs: ``experiments/table2.toml``. Writes ``table2.{csv,json,md}``, the grid's landscape
``table2_grid_<variant>.csv``, ``table2_landscape.png`` and ``table2_tilt_profiles.png``
into ``reports/experiments/``.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from experiments.common import (
    PAPER_SINE_DURATION_S,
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
from mcatune.errors import ConfigError

ALGORITHMS = {"grid": "Exhaustive search", "montecarlo": "Monte-Carlo", "ga": "Genetic"}
NEAR_TOP_HZ = 9.0
"""A best break frequency at or above this counts as "at the top of its range" (10 Hz)."""
TIE = 1e-12
"""Fitness values closer than this are equal (a row of sub-threshold tilts is all 1.5)."""
FLAT_TOLERANCES = (1e-6, 1e-5, 1e-4, 1e-3)
"""Fitness differences below which neighbouring grid points count as one flat stretch."""
WASHOUT_CHOICES = ("neutral", "defaults")
PLATFORM_CHOICES = ("neutral", "as_built")


def variant_settings(cfg: dict[str, Any], name: str) -> dict[str, Any]:
    """One variant's resolved settings: washout values and overrides, platform values and
    solver step, metrics and algorithms (the neutral tables merged in as it asks)."""
    v = cfg["variants"][name]
    where = f"table2.toml [variants.{name}]"
    washout = v.get("washout", "neutral")
    limits = v.get("platform_limits", "neutral")
    if washout not in WASHOUT_CHOICES:
        raise ConfigError(f"{where}: washout must be one of {', '.join(WASHOUT_CHOICES)}, "
                          f"got {washout!r}")
    if limits not in PLATFORM_CHOICES:
        raise ConfigError(f"{where}: platform_limits must be one of "
                          f"{', '.join(PLATFORM_CHOICES)}, got {limits!r}")
    values: dict[str, float] = {}
    overrides: dict[str, float] = {}
    if washout == "neutral":
        neutral = cfg["neutral"]["washout"]
        values.update(neutral.get("values", {}))
        overrides.update(neutral.get("overrides", {}))
    for k, x in v.get("values", {}).items():  # a variant's own value replaces an override
        overrides.pop(k, None)
        values[k] = x
    for k, x in v.get("overrides", {}).items():
        values.pop(k, None)
        overrides[k] = x
    platform_values: dict[str, float] = {}
    step = None
    if limits == "neutral":
        table = cfg["neutral"].get("platform", {})
        if v["platform"] not in table:
            raise ConfigError(f"{where}: no [neutral.platform.\"{v['platform']}\"] table")
        platform_values.update(table[v["platform"]].get("values", {}))
        step = table[v["platform"]].get("solver_step_s")
    algorithms = list(v.get("algorithms", cfg.get("algorithms", list(ALGORITHMS))))
    unknown = [a for a in algorithms if a not in ALGORITHMS]
    if unknown or "grid" not in algorithms:
        raise ConfigError(f"{where}: algorithms must include 'grid' and be among "
                          f"{', '.join(ALGORITHMS)}, got {algorithms!r}")
    seeds = v.get("seeds")
    if seeds is not None and not (isinstance(seeds, int) and seeds >= 1):
        raise ConfigError(f"{where}: seeds must be a whole number >= 1, got {seeds!r}")
    return {"platform": v["platform"], "washout": washout, "platform_limits": limits,
            "seeds": seeds,
            "values": values, "overrides": overrides, "platform_values": platform_values,
            "platform_solver_step_s": step, "metrics": list(v.get("metrics", cfg["metrics"])),
            "algorithms": algorithms, "bounds": v.get("bounds", {})}


def _pairs(d: dict[str, float]) -> tuple[tuple[str, float], ...]:
    return tuple(sorted((k, float(x)) for k, x in d.items()))


def make_jobs(cfg: dict[str, Any], quick: bool, n_seeds: int | None, runs_dir: str
              ) -> list[Job]:
    """The grid run and the seeded Monte-Carlo and GA runs of every variant."""
    settings = {**cfg, **(cfg["quick"] if quick else {})}
    d = int(settings["grid_points_per_dim"])
    budget = d ** len(cfg["free"])
    jobs = []
    for variant in cfg["variants"]:
        s = variant_settings(cfg, variant)
        n = n_seeds or (s["seeds"] if s["seeds"] and not quick else settings["seeds"])
        seeds = range(1, 1 + int(n))
        base = dict(experiment="table2", max_evaluations=budget, free=tuple(cfg["free"]),
                    trace=cfg["trace"], platform=s["platform"], values=_pairs(s["values"]),
                    bounds=tuple((k, float(lo), float(hi))
                                 for k, (lo, hi) in s["bounds"].items()),
                    metrics=tuple(s["metrics"]), dofs=tuple(cfg["dofs"]),
                    overrides=_pairs(s["overrides"]),
                    platform_values=_pairs(s["platform_values"]),
                    platform_solver_step_s=s["platform_solver_step_s"],
                    workspace_mode=cfg.get("workspace_mode"), runs_dir=runs_dir)
        jobs.append(Job(name=f"{variant}-grid", optimizer="grid", seed=0,
                        options=(("points_per_dim", d), ("batch_size", 64)), **base))
        for seed in seeds:
            for algo in ("montecarlo", "ga"):
                if algo in s["algorithms"]:
                    jobs.append(Job(name=f"{variant}-{algo}-s{seed}", optimizer=algo,
                                    seed=seed, **base))
    return jobs


def _hz(p: dict[str, float]) -> float:
    return p["lpf_wn_y"] / (2 * math.pi)


def _deg(p: dict[str, float]) -> float:
    return math.degrees(p["tc_tilt_limit_y"])


def grid_landscape(job: Job):
    """The grid run's every evaluation (break frequency in Hz, tilt limit in deg, fitness)."""
    import pandas as pd

    ev = job_evaluations(job)
    return pd.DataFrame({
        "lpf_break_hz": ev["param:lpf_wn_y"] / (2 * math.pi),
        "tilt_limit_deg": np.degrees(ev["param:tc_tilt_limit_y"]),
        "fitness": ev["fitness"],
    })


def landscape_facts(land) -> dict[str, Any]:
    """What the grid says beyond its best point: on how many tilt rows (tilt > 0) the top
    break frequency is the best non-zero one (ties included, and counted: a row where every
    break frequency scores the same), and over which tilt limits the fitness at the
    best point's break frequency stays within each of ``FLAT_TOLERANCES`` of the best (the
    contiguous stretch around the best point)."""
    top_hz = float(land["lpf_break_hz"].max())
    rows = top_best = ties = 0
    exceptions = []
    for tilt, row in land.groupby("tilt_limit_deg"):
        nonzero = row[row["lpf_break_hz"] > 0]
        if tilt <= 0 or nonzero.empty:
            continue
        rows += 1
        best = nonzero.loc[nonzero["fitness"].idxmin()]
        at_top = float(nonzero.loc[nonzero["lpf_break_hz"].idxmax(), "fitness"])
        if at_top <= float(best["fitness"]) + TIE:  # a tie counts: the top is among the best
            top_best += 1
            ties += int(float(np.ptp(nonzero["fitness"])) <= TIE)
        else:
            exceptions.append({"tilt_limit_deg": float(tilt),
                               "best_break_hz": float(best["lpf_break_hz"]),
                               "fitness": float(best["fitness"]), "fitness_at_top": at_top})
    best = land.loc[land["fitness"].idxmin()]
    column = land[np.isclose(land["lpf_break_hz"], best["lpf_break_hz"], rtol=1e-9)]
    column = column.sort_values("tilt_limit_deg").reset_index(drop=True)
    i_best = int(column["fitness"].idxmin())
    flat = {}
    for tol in FLAT_TOLERANCES:
        near = (column["fitness"] - column["fitness"].iloc[i_best]).abs() <= tol
        lo = hi = i_best
        while lo > 0 and near.iloc[lo - 1]:
            lo -= 1
        while hi < len(column) - 1 and near.iloc[hi + 1]:
            hi += 1
        flat[f"{tol:g}"] = {"tilt_from_deg": float(column["tilt_limit_deg"].iloc[lo]),
                            "tilt_to_deg": float(column["tilt_limit_deg"].iloc[hi]),
                            "points": hi - lo + 1}
    return {"top_break_hz": top_hz, "tilt_rows": rows, "rows_top_is_best": top_best,
            "rows_all_tied": ties,
            "exceptions": exceptions, "best_break_hz": float(best["lpf_break_hz"]),
            "best_tilt_deg": float(best["tilt_limit_deg"]), "best_fitness": float(best["fitness"]),
            "tilt_points": len(column), "flat_around_best": flat}


def npc_reading() -> str:
    """Which NPC formula ``mcatune.evaluation.indicators.npc`` implements, told apart on two signals
    whose Pearson correlation is cos(1 rad) = 0.54."""
    from mcatune.evaluation.indicators import npc

    t = np.linspace(0.0, 20 * math.pi, 4001)
    x, y = np.sin(t), np.sin(t + 1.0)
    pc = float(np.corrcoef(x, y)[0, 1])
    value = npc(x, y)
    if math.isclose(value, 1.0 / (1.0 + pc) + 0.5, rel_tol=1e-9):
        return "NPC = 1/(1 + PC) + 1/2 (the paper's eq. 4 read literally)"
    if math.isclose(value, 1.0 + (1.0 - pc) / 2.0, rel_tol=1e-9):
        return "NPC = 1 + (1 - PC)/2 (the old reading)"
    return f"unrecognised NPC formula (NPC {value:.6f} at PC {pc:.6f})"


def _fixed_text(s: dict[str, Any]) -> str:
    parts = [f"washout {s['washout']}"]
    if s["overrides"] or s["values"]:
        parts.append(", ".join(f"{k} = {x:g}" for k, x in
                               sorted({**s["values"], **s["overrides"]}.items())))
    if s["platform_limits"] == "neutral":
        parts.append("platform limits neutral: " + ", ".join(
            f"{k} = {x:g}" for k, x in sorted(s["platform_values"].items()))
            + f", step {s['platform_solver_step_s']:g} s")
    else:
        parts.append("platform as built")
    return "; ".join(parts)


def summarise(cfg: dict[str, Any], jobs: list[Job], results: list[dict[str, Any]]
              ) -> tuple[list[dict[str, Any]], dict[str, Any], str]:
    rows: list[dict[str, Any]] = []
    paper = load_toml("paper_values.toml").get("table2")
    summary: dict[str, Any] = {"variants": {}, "paper": paper}
    md = []
    for variant in cfg["variants"]:
        s = variant_settings(cfg, variant)
        vs: dict[str, Any] = {**s, "algorithms": {}}
        table_rows = []
        for algo in s["algorithms"]:
            res = [r for j, r in zip(jobs, results, strict=True)
                   if j.name.startswith(f"{variant}-{algo}")]
            if not res:
                continue
            hz = Cell([_hz(r["best_parameters"]) for r in res])
            deg = Cell([_deg(r["best_parameters"]) for r in res])
            fit = Cell([r["best_fitness"] for r in res])
            near = sum(h >= NEAR_TOP_HZ for h in hz.values)
            for r in res:
                rows.append({"variant": variant, "platform": s["platform"], "algorithm": algo,
                             "seed": r["seed"], "evaluations": r["n_evaluations"],
                             "break_frequency_hz": _hz(r["best_parameters"]),
                             "tilt_limit_deg": _deg(r["best_parameters"]),
                             "best_fitness": r["best_fitness"]})
            vs["algorithms"][algo] = {"break_frequency_hz": hz.as_dict(),
                                      "tilt_limit_deg": deg.as_dict(),
                                      "best_fitness": fit.as_dict(),
                                      "runs": len(res), "runs_near_top": near,
                                      "evaluations": res[0]["n_evaluations"]}
            if len(res) == 1:
                table_rows.append([ALGORITHMS[algo], 1, f"{hz.mean:.3f}", f"{deg.mean:.2f}",
                                   f"{fit.mean:.5f}", f"{near}/1"])
            else:
                table_rows.append([ALGORITHMS[algo], len(res), hz.fmt(3), deg.fmt(2),
                                   fit.fmt(5), f"{near}/{len(res)}"])
        grid_job = next(j for j in jobs if j.name == f"{variant}-grid")
        facts = landscape_facts(grid_landscape(grid_job))
        vs["grid_landscape"] = facts
        summary["variants"][variant] = vs
        metrics = " + ".join(s["metrics"])
        md.append(f"### {variant} ({s['platform'].split('.')[-1]}; fitness {metrics} of f_y)"
                  f"\n\nFixed: {_fixed_text(s)}.\n\n")
        md.append(markdown_table(
            ["Algorithm", "runs", "break freq. (Hz)", "tilt limit (deg)", "best fitness",
             f"runs with break freq. >= {NEAR_TOP_HZ:g} Hz"], table_rows))
        flat = facts["flat_around_best"]
        tols = " / ".join(flat)
        stretches = " / ".join(f"{f['tilt_from_deg']:.2f}-{f['tilt_to_deg']:.2f}"
                               for f in flat.values())
        tied = (f" ({facts['rows_all_tied']} of them ties: every break frequency scores the "
                "same)" if facts["rows_all_tied"] else "")
        md.append(f"\nGrid: {facts['top_break_hz']:.2f} Hz is the best non-zero break "
                  f"frequency on {facts['rows_top_is_best']}/{facts['tilt_rows']} tilt rows"
                  f"{tied}. "
                  f"At the best point's break frequency ({facts['best_break_hz']:.2f} Hz), "
                  f"the fitness stays within {tols} of the best for tilt limits "
                  f"{stretches} deg.\n\n")
        if variant == cfg.get("primary") and paper:
            md.append("Paper (Table 2, 500 s; NPC in the paper's own reading): " + "; ".join(
                f"{ALGORITHMS[a]} {hz:.5f} Hz, {deg:.2f} deg, NPC {f:.5f}" for a, hz, deg, f in
                zip(paper["algorithms"], paper["break_frequency_hz"],
                    paper["tilt_limit_deg"], paper["best_npc"], strict=True)) + ".\n\n")
    return rows, summary, "".join(md)


def plot_landscapes(cfg: dict[str, Any], jobs: list[Job], out: Path) -> list[Path]:
    """Heat maps of the grid runs (best point marked), and the fitness against the tilt
    limit at the top break frequency, one line per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grids = [j for j in jobs if j.optimizer == "grid"]
    ncol = min(len(grids), 2)
    nrow = -(-len(grids) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 3.8 * nrow), squeeze=False)
    for ax in axes.flat[len(grids):]:
        ax.set_visible(False)
    for ax, job in zip(axes.flat, grids, strict=False):
        g = grid_landscape(job)
        piv = g.pivot_table(index="tilt_limit_deg", columns="lpf_break_hz", values="fitness")
        vmax = float(np.percentile(piv.values, 90))  # a few corners are far worse
        im = ax.pcolormesh(piv.columns, piv.index, piv.values, shading="nearest",
                           cmap="viridis_r", vmax=vmax)
        fig.colorbar(im, ax=ax, label=" + ".join(job.metrics) + " (f_y)")
        best = g.loc[g["fitness"].idxmin()]
        ax.plot(best["lpf_break_hz"], best["tilt_limit_deg"], "r*", ms=12, label="grid best")
        ax.set_title(job.name.removesuffix("-grid"), fontsize=9)
        ax.set_xlabel("LPF break frequency Y (Hz)")
        ax.set_ylabel("tilt limit Y (deg)")
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    paths = [out / "table2_landscape.png"]
    fig.savefig(paths[0], dpi=100)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for job in grids:
        g = grid_landscape(job)
        top = g[np.isclose(g["lpf_break_hz"], g["lpf_break_hz"].max())]
        top = top.sort_values("tilt_limit_deg")
        top = top[top["tilt_limit_deg"] > 0]  # 0 deg: no tilt at all, off the scale
        ax = axes[1] if len(job.metrics) > 1 else axes[0]
        ax.plot(top["tilt_limit_deg"], top["fitness"], ".-",
                label=job.name.removesuffix("-grid"))
    axes[0].set_title("NPC of f_y at the top break frequency (10 Hz)", fontsize=9)
    axes[1].set_title("NPC + NAAD + AAS of f_y at 10 Hz", fontsize=9)
    for ax in axes:
        ax.set_xlabel("tilt limit Y (deg)")
        ax.set_ylabel("fitness")
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=7)
    fig.tight_layout()
    paths.append(out / "table2_tilt_profiles.png")
    fig.savefig(paths[1], dpi=100)
    plt.close(fig)
    return paths


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = common_args(__doc__).parse_args(argv)
    cfg = load_toml("table2.toml")
    out = out_dir_for(args)
    jobs = make_jobs(cfg, args.quick, args.seeds, runs_dir_for(args))
    t0 = time.perf_counter()
    results = run_jobs(jobs, args.workers, print_progress)
    wall = time.perf_counter() - t0
    rows, summary, md = summarise(cfg, jobs, results)
    budget = jobs[0].max_evaluations
    reading = npc_reading()
    summary.update(
        experiment="table2", quick=args.quick, wall_time_s=wall, workers=args.workers,
        evaluations_per_run=budget, npc_reading=reading,
        run_time_total_s=sum(r["wall_time_s"] for r in results),
        runs_reused=sum(bool(r.get("reused")) for r in results),
        paper_time_s=cfg["paper_time_s"],
        paper_evaluations=paper_evaluations(cfg["paper_time_s"], PAPER_SINE_DURATION_S),
        evaluations_total=sum(r["n_evaluations"] for r in results),
        simulations_total=sum(r["n_simulated"] for r in results),
        free=cfg["free"], metrics=cfg["metrics"], dofs=cfg["dofs"], machine=machine(),
        command="python experiments/table2.py" + (" --quick" if args.quick else ""),
    )
    out.mkdir(parents=True, exist_ok=True)
    for job in jobs:
        if job.optimizer == "grid":
            variant = job.name.removesuffix("-grid")
            grid_landscape(job).to_csv(out / f"table2_grid_{variant}.csv", index=False,
                                       float_format="%.8g")
    head = (f"Table 2 reproduction: {budget} evaluations per run "
            f"(paper: {cfg['paper_time_s']} s = "
            f"{summary['paper_evaluations']} evaluations at 0.5 s each), "
            f"one seed per run of a stochastic search; "
            f"{summary['evaluations_total']} evaluations ({summary['simulations_total']} "
            f"simulated); the runs took {summary['run_time_total_s']:.0f} s together, wall "
            f"time {wall:.0f} s on {args.workers} workers"
            f"{' (finished runs reused)' if summary['runs_reused'] else ''}. "
            f"{reading}.\n\n")
    write_outputs(out, "table2", rows, summary, head + md)
    plot_landscapes(cfg, jobs, out)
    print(head + md)
    return summary


if __name__ == "__main__":
    main()
