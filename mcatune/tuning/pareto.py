"""Non-dominated sets and the rules that pick the one candidate a multi-objective run reports.

Everything here is a pure function of an (n, m) objective matrix ``F`` (lower is better
in every column; column 0 is the one ``best_feasible`` minimises, fidelity in a tuning
run) and an optional (n,) constraint violation (0 feasible, > 0 infeasible by that much,
e.g. seconds at a workspace limit). A row with a non-finite objective or a NaN/inf
violation is a failed evaluation: never in a front, never selected.

Constrained domination (Deb, "An efficient constraint handling method for genetic
algorithms", CMAME 186, 2000; the rule NSGA-II uses, Deb et al., IEEE TEC 6(2), 2002,
section VI): a feasible point dominates every infeasible one, of two infeasible points
the less violating dominates, and two feasible points compare by Pareto dominance. The
non-dominated set is therefore the Pareto front of the feasible points, or, when none
is feasible, the least-violating points.

Rules (``SELECTION_RULES``, by config name):

- ``"best_feasible"``: the lowest column-0 value among feasible candidates; ties go to
  the lower later columns, then the earlier row. If none is feasible: the least
  violating (ties as before), and the selection says so.
- ``"knee"``: on the non-dominated set, normalised per objective to [0, 1] by its own
  ideal (minimum) and nadir (maximum), the point farthest from the hyperplane through
  the front's extreme points, on the side of the ideal point. In two objectives that
  line joins the two ends of the front, (0, 1) and (1, 0) after normalisation, and the
  knee is the point of largest ``1 - n1 - n2``: the "maximum distance to the line
  through the extremes" knee of Das ("On characterizing the knee of the Pareto curve
  based on normal-boundary intersection", Struct. Optim. 18, 1999) and Deb & Gupta
  ("Understanding knee points in bicriteria problems and their implications as
  preferred solution principles", Eng. Optim. 43(11), 2011); with more objectives it is
  the extreme-hyperplane distance of KnEA (Zhang, Tian & Jin, IEEE TEC 19(6), 2015).
  If the extremes do not span a hyperplane (degenerate front) the plane
  ``sum(n) = 1`` is used. A front of one or two points, or one with no point below the
  plane (concave), has no knee: the rule then takes the best by column 0 among the
  front and says so. Normalising makes the choice independent of the objectives' units.

From recorded rows (:class:`~mcatune.tuning.record_file.Evaluation`) to that matrix:
:data:`OBJECTIVE_COLUMNS` (what may be an objective), :func:`objective_values` (the
matrix and the violation of rows, NaN for a failed one), :func:`check_known` (an objective
no successful row reports), and :func:`select_rows` (a rule applied to a search's rows,
with its front, for ``best.json``, ``front.csv`` and ``state.json``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from mcatune.errors import ConfigError, RunError
from mcatune.tuning.record_file import FIGURE_COLUMNS, RULE_COLUMNS, Evaluation

OBJECTIVE_COLUMNS = ("fitness", *(c for c in (*FIGURE_COLUMNS, *RULE_COLUMNS)
                                  if c not in ("workspace_feasible", "false_cue_feasible",
                                                "missing_cue_feasible")))
"""Record columns a multi-objective run may minimise: the fitness and the figures, less
``workspace_feasible`` (a 0/1 flag where 1 is good: minimising it would seek the stops)."""


@dataclass(frozen=True)
class Selection:
    """The chosen row (positional index), the rule, whether it is feasible, and why."""

    index: int
    rule: str
    feasible: bool
    note: str


def _as_matrix(F: ArrayLike) -> np.ndarray:
    F = np.asarray(F, dtype=float)
    if F.ndim == 1:
        F = F[:, None]
    if F.ndim != 2 or F.shape[1] == 0:
        raise ValueError(f"objectives must be an (n, m) matrix, got shape {F.shape}")
    return F


def violation_of(F: ArrayLike, violation: ArrayLike | None = None) -> np.ndarray:
    """Per-row violation with failed rows at ``inf`` (0 everywhere when None given).

    A failed row has a non-finite objective or a NaN/inf violation. Negative violations
    are refused: 0 is the feasible value.
    """
    F = _as_matrix(F)
    n = len(F)
    if violation is None:
        v = np.zeros(n)
    else:
        v = np.asarray(violation, dtype=float).reshape(-1)
        if v.shape != (n,):
            raise ValueError(f"violation has {v.size} entries for {n} objective rows")
        if np.any(v < 0):
            i = int(np.flatnonzero(v < 0)[0])
            raise ValueError(f"violation must be >= 0 (0 is feasible), row {i} has {v[i]}")
        v = v.copy()
    failed = ~np.all(np.isfinite(F), axis=1) | ~np.isfinite(v)
    v[failed] = np.inf
    return v


def pareto_front(F: ArrayLike) -> np.ndarray:
    """Indices (ascending) of the rows of F no other row Pareto-dominates (pymoo's sort).

    Rows must be finite. Equal rows do not dominate each other, so duplicates of a
    front point are all in it.
    """
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    F = _as_matrix(F)
    if len(F) == 0:
        return np.empty(0, dtype=int)
    if not np.all(np.isfinite(F)):
        raise ValueError("pareto_front needs finite objectives; drop failed rows first")
    front = NonDominatedSorting().do(F, only_non_dominated_front=True)
    return np.sort(np.asarray(front, dtype=int))


def non_dominated(F: ArrayLike, violation: ArrayLike | None = None) -> np.ndarray:
    """Indices (ascending) of the non-dominated rows under constrained domination.

    The Pareto front of the feasible rows; if no row is feasible, the rows of least
    (finite) violation; empty when every row failed.
    """
    F = _as_matrix(F)
    v = violation_of(F, violation)
    feasible = np.flatnonzero(v <= 0)
    if feasible.size:
        return feasible[pareto_front(F[feasible])]
    finite = np.isfinite(v)
    if not finite.any():
        return np.empty(0, dtype=int)
    return np.flatnonzero(finite & (v == v[finite].min()))


def _lexicographic_best(F: np.ndarray, rows: np.ndarray) -> int:
    """The row of ``rows`` lowest in column 0, then the later columns, then position."""
    keys = [rows] + [F[rows, j] for j in range(F.shape[1] - 1, -1, -1)]
    return int(rows[np.lexsort(keys)[0]])


def _names(names: Sequence[str] | None, m: int) -> list[str]:
    if names is None:
        return [f"objective {j}" for j in range(m)]
    if len(names) != m:
        raise ValueError(f"{len(names)} objective names for {m} objectives")
    return list(names)


def _no_candidate(n: int) -> RunError:
    return RunError(f"no successful evaluation to select from: all {n} failed")


def best_feasible(
    F: ArrayLike, violation: ArrayLike | None = None, *, names: Sequence[str] | None = None
) -> Selection:
    """Lowest column 0 among feasible rows; if none is feasible, the least violating."""
    F = _as_matrix(F)
    v = violation_of(F, violation)
    label = _names(names, F.shape[1])[0]
    feasible = np.flatnonzero(v <= 0)
    if feasible.size:
        i = _lexicographic_best(F, feasible)
        return Selection(
            i, "best_feasible", True,
            f"lowest {label} ({F[i, 0]:.6g}) of {feasible.size} feasible candidates",
        )
    finite = np.flatnonzero(np.isfinite(v))
    if not finite.size:
        raise _no_candidate(len(F))
    least = finite[v[finite] == v[finite].min()]
    i = _lexicographic_best(F, least)
    return Selection(
        i, "best_feasible", False,
        f"no candidate is feasible (of {finite.size} evaluated): took the least violating "
        f"(violation {v[i]:.6g}), {label} {F[i, 0]:.6g}",
    )


def knee_point(F: ArrayLike) -> tuple[int, float]:
    """Index into F (a non-dominated set, finite) of its knee and its normalised distance.

    The distance is from the hyperplane through the extremes, positive towards the
    ideal point (see the module docstring); <= 0 everywhere means no knee.
    """
    F = _as_matrix(F)
    if len(F) == 0:
        raise ValueError("knee_point of an empty set")
    ideal, nadir = F.min(axis=0), F.max(axis=0)
    span = np.where(nadir > ideal, nadir - ideal, 1.0)
    N = (F - ideal) / span
    m = F.shape[1]
    # extreme point per objective: lowest in it, ties to the lowest normalised sum
    extremes = [int(np.lexsort((N.sum(axis=1), N[:, j]))[0]) for j in range(m)]
    E = N[extremes]
    a = np.ones(m)
    if len(set(extremes)) == m and np.linalg.matrix_rank(E) == m:
        sol = np.linalg.solve(E, np.ones(m))
        if np.all(np.isfinite(sol)) and np.all(sol > 0):
            a = sol
    distance = (1.0 - N @ a) / np.linalg.norm(a)
    i = int(np.argmax(distance))
    return i, float(distance[i])


def knee(
    F: ArrayLike, violation: ArrayLike | None = None, *, names: Sequence[str] | None = None
) -> Selection:
    """The knee of the non-dominated set (module docstring); best by column 0 if none."""
    F = _as_matrix(F)
    front = non_dominated(F, violation)
    if not front.size:
        raise _no_candidate(len(F))
    v = violation_of(F, violation)
    feasible = bool(v[front[0]] <= 0)
    label = _names(names, F.shape[1])[0]
    where = (
        f"front of {front.size} feasible points" if feasible
        else f"no candidate is feasible: {front.size} least violating "
        f"(violation {v[front[0]]:.6g})"
    )
    unique = np.unique(F[front], axis=0)
    if len(unique) > 2:
        j, distance = knee_point(F[front])
        if distance > 0:
            i = int(front[j])
            return Selection(
                i, "knee", feasible,
                f"knee of the {where}: normalised distance {distance:.3g} from the line "
                "through its extremes",
            )
        reason = "no point lies below the line through its extremes (concave)"
    else:
        reason = f"{len(unique)} distinct point(s), no knee"
    i = _lexicographic_best(F, front)
    return Selection(i, "knee", feasible, f"{where}: {reason}; took the lowest {label}")


SELECTION_RULES: dict[str, Callable[..., Selection]] = {
    "best_feasible": best_feasible,
    "knee": knee,
}
"""Selection rules by the name a run's config uses."""


def select(
    rule: str,
    F: ArrayLike,
    violation: ArrayLike | None = None,
    *,
    names: Sequence[str] | None = None,
) -> Selection:
    """Apply a selection rule by name; unknown names raise ConfigError."""
    fn = SELECTION_RULES.get(rule)
    if fn is None:
        raise ConfigError(
            f"unknown selection rule {rule!r}; choose one of {', '.join(SELECTION_RULES)}"
        )
    return fn(F, violation, names=names)


def select_records(
    records: Any,
    rule: str,
    objectives: Sequence[str],
    violation: str | None = "workspace_violation",
) -> Selection:
    """Apply a rule to a table of run records (a pandas DataFrame), by column names.

    ``objectives`` name the objective columns (the first is the one ``best_feasible``
    minimises); ``violation`` names the violation column (None: all feasible). Rows
    with an error have NaN objectives and count as failed. The index returned is
    positional (``records.iloc[sel.index]``).
    """
    if not objectives:
        raise ConfigError("objectives: name at least one record column")
    wanted = list(objectives) + ([violation] if violation is not None else [])
    missing = [c for c in wanted if c not in records.columns]
    if missing:
        raise ConfigError(
            f"record column(s) {', '.join(missing)} not found; "
            f"the records have {', '.join(map(str, records.columns))}"
        )
    F = records[list(objectives)].to_numpy(dtype=float)
    v = None if violation is None else records[violation].to_numpy(dtype=float)
    return select(rule, F, v, names=list(objectives))


def objective_names(objectives: Sequence[str] | None) -> tuple[str, ...] | None:
    """The objective columns as a tuple after checking them (None stays None)."""
    if objectives is None:
        return None
    names = tuple(objectives)
    if not names:
        raise ConfigError("objectives: name at least one record column")
    unknown = [n for n in names if n not in OBJECTIVE_COLUMNS and not _per_trace_column(n)]
    if unknown:
        raise ConfigError(f"objectives: unknown column(s) {', '.join(map(repr, unknown))} "
                          f"(choose from {', '.join(OBJECTIVE_COLUMNS)}, or "
                          "<trace>.<column> of a multi-trace run)")
    return names


def _per_trace_column(name: str) -> bool:
    """Whether ``name`` reads as one trace's figure, ``<label>.<figure column>``."""
    label, dot, column = name.partition(".")
    return bool(label and dot) and column in OBJECTIVE_COLUMNS and column != "fitness"


def _figure(ev: Evaluation, name: str) -> float:
    """One recorded column of a row: ``fitness`` or a figure; NaN if failed or missing."""
    if ev.error:
        return math.nan
    if name == "fitness":
        return ev.fitness
    return ev.indicators.get(name, math.nan)


def objective_values(rows: Sequence[Evaluation | None], names: Sequence[str],
                     violation: str | None) -> tuple[np.ndarray, np.ndarray | None]:
    """Objective matrix (n, m) and violation (n,) of recorded rows; NaN where unknown."""
    F = np.array([[math.nan if e is None else _figure(e, c) for c in names] for e in rows],
                 dtype=float).reshape(len(rows), len(names))
    if violation is None:
        return F, None
    return F, np.array([math.nan if e is None else _figure(e, violation) for e in rows],
                       dtype=float)


def check_known(rows: Sequence[Evaluation | None], F: np.ndarray, names: Sequence[str],
                batch: int) -> None:
    """RunError when an objective is NaN for every successful row of a batch."""
    ok = np.array([e is not None and not e.error for e in rows], dtype=bool)
    if not ok.any():
        return
    for j, name in enumerate(names):
        if np.all(np.isnan(F[ok, j])):
            raise RunError(
                f"objective {name!r} is unknown (NaN) for all {int(ok.sum())} successful "
                f"evaluations of batch {batch}: this platform does not report it; choose "
                "other [optimizer] objectives"
            )


def select_rows(rows: Sequence[Evaluation], names: Sequence[str], rule: str,
                violation: str | None) -> dict[str, Any]:
    """Apply ``rule`` to a search's recorded rows by the objective columns ``names`` and
    the ``violation`` column: the selection facts (``rule``, ``objectives``,
    ``violation``, ``eval`` (the chosen row, None when every row failed), ``feasible``,
    ``note``, ``front`` (the non-dominated rows, sorted by the objectives), ``front_size``).
    """
    if rule not in SELECTION_RULES:
        raise ConfigError(f"unknown selection rule {rule!r}; choose one of "
                          f"{', '.join(SELECTION_RULES)}")
    F, v = objective_values(rows, names, violation)
    out: dict[str, Any] = {"rule": rule, "objectives": list(names), "violation": violation,
                           "eval": None, "feasible": False, "front": [], "front_size": 0}
    front = non_dominated(F, v)
    if not front.size:
        out["note"] = f"no successful evaluation to select from: all {len(rows)} failed"
        return out
    sel = select(rule, F, v, names=list(names))
    order = sorted(front.tolist(), key=lambda i: (*F[i], i))
    out.update(eval=int(sel.index), feasible=bool(sel.feasible), note=sel.note,
               front=order, front_size=len(order))
    return out
