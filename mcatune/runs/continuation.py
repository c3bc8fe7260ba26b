"""Continuing a finished run by more evaluations, and warm-starting a new run from another
run's best sets (``docs/runs.md`` "Continue and warm start").

**Continue.** A finished run is extended by ``K`` evaluations per optimizer by raising each
optimizer's evaluation budget to what it was told before plus ``K`` and resuming it: the
optimizer is rebuilt from its seed (and the run's warm start), its recorded evaluations are
replayed from the record cache (not evaluated again), so it reaches exactly the state it
had when the run finished (CMA-ES its mean, step size and covariance, the GA its
population, TPE its trials) and goes on from there; new rows are appended to the same
``evaluations.csv``. The optimizers' state is never pickled: the seed and the records are
the checkpoint, as for a resume after an interruption. A continued run is therefore the
same as a run started with the larger budget (a batch the old budget cut short is
completed), deterministic from the seed. The time limit of a run, if it had one, does not
apply to a continuation (its budget is in evaluations).

The run folder records it in ``continued.json``: one entry per continuation (evaluations
added, the budgets per optimizer, the best and counts before, ``status`` running or
finished); :meth:`mcatune.runs.run.Run.open` applies the last budgets to the run's config
(its config file keeps the config the run started with). While a continuation runs the
run is not finished: the summary is moved to ``summary.before-continue-<n>.json`` and
written anew at the end, with ``continued``; an interrupted continuation goes on when the
same command is run again (the same ``K``), without repeating evaluations.

**Warm start.** ``warm_start.json`` in a new run's folder holds up to
:data:`WARM_START_SETS` best distinct feasible sets of another run (its records, all its
optimizers, by fitness), mapped onto the new run's free parameters: a parameter both runs
tune takes the other run's value (clipped to the new bounds), one the other run did not
tune takes its start value (the FMU's, clipped). Each optimizer takes what suits it
(:meth:`~mcatune.tuning.optimizers.base.Optimizer.warm_start`). The sets are written when
the run starts, so a resume (or a continuation) uses the same ones whatever became of the
other run.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from mcatune.errors import ConfigError, RunError
from mcatune.runs.layout import (
    CONTINUED_FILE,
    STATE_FILE,
    SUMMARY_FILE,
    WARM_START_FILE,
    summary_before_continue,
)
from mcatune.runs.summary import RunSummary
from mcatune.tuning.durable import sha256_of, write_json
from mcatune.tuning.optimizers import MULTI_OBJECTIVE_OPTIMIZERS, make_optimizer
from mcatune.tuning.records import reopen_finished

WARM_START_SETS = 10
"""How many best sets of the other run a warm start keeps."""
RUNNING, FINISHED = "running", "finished"


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _read(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise RunError(f"cannot read {path}: {exc}") from exc


# --- continue -----------------------------------------------------------------------


def continuations(run_dir: str | Path) -> list[dict[str, Any]]:
    """The entries of ``continued.json`` (oldest first; [] when never continued)."""
    path = Path(run_dir) / CONTINUED_FILE
    return list(_read(path).get("continuations", [])) if path.exists() else []


def pending(run_dir: str | Path) -> dict[str, Any] | None:
    """The continuation under way (started, not finished), or None."""
    entries = continuations(run_dir)
    return entries[-1] if entries and entries[-1].get("status") != FINISHED else None


def budgets(run_dir: str | Path) -> dict[str, int] | None:
    """Per optimizer, the evaluation budget of the last continuation (None: never
    continued)."""
    entries = continuations(run_dir)
    return {k: int(v) for k, v in entries[-1]["budgets"].items()} if entries else None


def with_budgets(config: Any, run_dir: str | Path) -> Any:
    """``config`` (the run's, from its config file) with the budget its continuations
    gave it: ``max_evaluations`` the largest per-optimizer budget, no time limit."""
    given = budgets(run_dir)
    if not given:
        return config
    return config.replace(max_evaluations=max(given.values()), max_time_s=None)


def summary_entry(run_dir: str | Path) -> dict[str, Any] | None:
    """The summary's ``continued``: how often, by how many evaluations, the budgets,
    and the best before each continuation (None: never continued)."""
    entries = continuations(run_dir)
    if not entries:
        return None
    return {"count": len(entries), "evaluations": [int(e["evaluations"]) for e in entries],
            "budgets": dict(entries[-1]["budgets"]),
            "before": [e.get("before", {}) for e in entries]}


def _write(run_dir: Path, entries: Sequence[Mapping[str, Any]]) -> None:
    write_json(run_dir / CONTINUED_FILE, {"continuations": list(entries)})


def check_evaluations(evaluations: Any) -> int:
    """The number of evaluations to add: an integer >= 1 (ConfigError otherwise)."""
    if isinstance(evaluations, bool) or not isinstance(evaluations, int | np.integer) \
            or evaluations < 1:
        raise ConfigError(f"evaluations to add: expected an integer >= 1, got {evaluations!r}")
    return int(evaluations)


def begin(run: Any, evaluations: int, setup: Any) -> tuple[dict[str, Any], bool]:
    """Start (or take up again) the continuation of ``run`` by ``evaluations``: the entry
    in ``continued.json``, the records marked running, the summary moved aside.
    Returns (entry, done): ``done`` when an earlier call had already written the continued
    summary (only the entry was left to close). ``setup`` is the run's checked
    EvaluationSetup (to check that its FMUs and traces are those of the records)."""
    k = check_evaluations(evaluations)
    directory = Path(run.directory)
    entries = continuations(directory)
    entry = pending(directory)
    if entry is not None:
        if int(entry["evaluations"]) != k:
            raise RunError(f"run {run.name}: a continuation by {entry['evaluations']} "
                           "evaluations did not finish; finish it first (mcatune continue "
                           f"{directory} --evaluations {entry['evaluations']})")
        summary = run.summary
        if summary is not None and (summary.continued or {}).get("count") == len(entries):
            return entry, True
    else:
        if not run.finished:
            raise RunError(f"run {run.name} is not finished ({directory}); resume it with "
                           "mcatune tune and its config (continue extends a finished run)")
        summary = run.summary
        _check_unchanged(run.name, summary, setup)
        told: dict[str, int] = {}
        recorded: dict[str, int] = {}
        for name in run.optimizers:
            state = _read(run.record_dir(name) / STATE_FILE)
            told[name] = int(state.get("n_evaluations", 0))
            recorded[name] = int(state.get("n_recorded", 0))
        entry = {"index": len(entries) + 1, "evaluations": k, "status": RUNNING,
                 "started": _now(), "report": run.has_report,
                 "before": {"best_fitness": summary.best_fitness,
                            "best_optimizer": summary.best_optimizer,
                            "n_evaluations": told, "n_recorded": recorded},
                 "budgets": {name: n + k for name, n in told.items()}}
        entries.append(entry)
        _write(directory, entries)
    for name in entry["budgets"]:
        reopen_finished(run.record_dir(name))
    summary_path = directory / SUMMARY_FILE
    if summary_path.exists():  # from here on the run is not finished
        os.replace(summary_path, summary_before_continue(directory, entry["index"]))
    return entry, False


def finish(run_dir: str | Path, summary: RunSummary) -> dict[str, Any]:
    """Close the continuation under way with the run's new ``summary``; the entry."""
    directory = Path(run_dir)
    entries = continuations(directory)
    entry = entries[-1]
    entry.update(status=FINISHED, finished=_now(),
                 after={"best_fitness": summary.best_fitness,
                        "best_optimizer": summary.best_optimizer,
                        "n_evaluations": {n: o.get("n_evaluations") for n, o in
                                          summary.optimizers.items()}})
    _write(directory, entries)
    return entry


def _check_unchanged(name: str, summary: RunSummary, setup: Any) -> None:
    """RunError when an FMU or a tuning trace is not the one the run's records were
    computed with (their sha256 in the summary): continuing would mix two objectives."""
    recorded = summary.sha256
    for key, path in (("washout_fmu", setup.washout_fmu), ("platform_fmu", setup.platform_fmu)):
        if getattr(recorded, key) != sha256_of(path):
            raise RunError(f"run {name}: the {key.replace('_fmu', '')} FMU changed since the "
                           f"run ({path}: sha256 differs); its records cannot be continued")
    for trace in summary.traces:
        path = Path(trace.get("path", ""))
        if trace.get("sha256") and path.exists() and trace["sha256"] != sha256_of(path):
            raise RunError(f"run {name}: the trace {path} changed since the run (sha256 "
                           "differs); its records cannot be continued")


# --- warm start ---------------------------------------------------------------------


def check_warm_startable(space: Any, optimizers: Sequence[str],
                         options: Mapping[str, Mapping[str, Any]] | None = None,
                         seed: int = 0) -> None:
    """ConfigError (one line) when one of ``optimizers`` takes no warm start."""
    for name in optimizers:
        opts = dict((options or {}).get(name, {}))
        if name in MULTI_OBJECTIVE_OPTIMIZERS:
            raise ConfigError(f"--warm-start: the {name} optimizer does not take a warm start "
                              "(ga, cmaes, de, tpe and montecarlo do)")
        if not make_optimizer(name, space.lower, space.upper, seed=seed,
                              **opts).warm_startable:
            raise ConfigError(f"--warm-start: the {name} optimizer does not take a warm start "
                              "(ga, cmaes, de, tpe and montecarlo do)")


def warm_start_record(other: Any, space: Any) -> dict[str, Any]:
    """What ``warm_start.json`` holds for a new run of ``space`` warm-started from the
    run ``other`` (a :class:`~mcatune.runs.run.Run`): its best distinct feasible sets
    mapped onto ``space``. One line (RunError) when the run has no feasible set or its
    free parameters share none with ``space``."""
    df = other.evaluations
    where = f"--warm-start: run {other.name} ({other.directory})"
    if df.empty:
        raise RunError(f"{where} has no recorded evaluation")
    tuned = [c.removeprefix("param:") for c in df.columns if c.startswith("param:")]
    shared = [n for n in space.names if n in tuned]
    if not shared:
        raise RunError(f"{where} tuned {', '.join(tuned)}: none of this run's free "
                       f"parameters ({', '.join(space.names)})")
    errors = df["error"].astype("string").fillna("") if "error" in df else None
    ok = np.isfinite(df["fitness"].to_numpy(dtype=float))
    if errors is not None:
        ok &= (errors.str.len() == 0).to_numpy()
    if "workspace_feasible" in df:
        ok &= df["workspace_feasible"].fillna(1.0).to_numpy(dtype=float) >= 0.5
    good = df[ok]
    if good.empty:
        raise RunError(f"{where} has no feasible set (none of its {len(df)} evaluations "
                       "succeeded within the workspace)")
    order = np.argsort(good["fitness"].to_numpy(dtype=float), kind="stable")
    start = {p.name: min(max(float(p.default), p.lower), p.upper) for p in space.parameters
             if p.name not in shared}
    lower = dict(zip(space.names, space.lower, strict=True))
    upper = dict(zip(space.names, space.upper, strict=True))
    sets: list[dict[str, Any]] = []
    seen: set[tuple[float, ...]] = set()
    for i in order:
        row = good.iloc[int(i)]
        free = {n: (min(max(float(row[f"param:{n}"]), lower[n]), upper[n]) if n in shared
                    else start[n]) for n in space.names}
        key = tuple(free.values())
        if key in seen or not all(math.isfinite(v) for v in key):
            continue
        seen.add(key)
        sets.append({"optimizer": str(row.get("optimizer", "")), "eval": int(row["eval"]),
                     "fitness": float(row["fitness"]), "free": free})
        if len(sets) == WARM_START_SETS:
            break
    return {"source": str(other.directory), "source_name": other.name,
            "source_finished": other.finished, "parameters": shared,
            "start_values": start, "sets": sets, "created": _now()}


def read_warm_start(run_dir: str | Path) -> dict[str, Any] | None:
    """A run's ``warm_start.json`` (None: not warm-started)."""
    path = Path(run_dir) / WARM_START_FILE
    return _read(path) if path.exists() else None


def warm_start_vectors(record: Mapping[str, Any], names: Sequence[str]) -> np.ndarray:
    """The sets of a warm start as a (k, dim) array in the order of ``names``."""
    try:
        return np.array([[float(s["free"][n]) for n in names] for s in record["sets"]],
                        dtype=float).reshape(-1, len(names))
    except KeyError as exc:
        raise RunError(f"the warm start's sets lack parameter {exc} of this run") from None


def warm_start_summary(record: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """The summary's ``warm_start``: where from, how many sets, the best one's
    fitness there, which parameters came from it and which took their start values."""
    if not record:
        return None
    sets = record.get("sets", [])
    return {"source": record.get("source"), "source_name": record.get("source_name"),
            "sets": len(sets), "best_fitness": sets[0]["fitness"] if sets else None,
            "parameters": list(record.get("parameters", [])),
            "start_values": sorted(record.get("start_values", {}))}


def same_source(record: Mapping[str, Any], source: str | Path) -> bool:
    """Whether ``source`` names the run a recorded warm start came from."""
    return Path(source).resolve() == Path(str(record.get("source", ""))).resolve()
