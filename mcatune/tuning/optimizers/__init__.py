"""Ask/tell optimizers (grid, Monte-Carlo, the paper's GA, CMA-ES, DE, Optuna's TPE; NSGA-II)
and the driver.

``make_optimizer(name, lower, upper, seed=..., **options)`` builds one by its config
name; ``minimize(objective_batch, optimizer, budget, callback)`` runs it. ``OPTIMIZERS``
are the single-objective ones (told a fitness per vector);
``MULTI_OBJECTIVE_OPTIMIZERS`` are told an objective matrix and a violation
(``n_objectives > 1``).
"""

from __future__ import annotations

import functools
import inspect
import math
import os
import typing
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model

from mcatune.errors import ConfigError
from mcatune.tuning.optimizers.base import (
    BatchValues,
    Budget,
    MultiObjectiveOptimizer,
    MultiObjectiveResult,
    Optimizer,
    OptimizeResult,
    Progress,
    minimize,
)
from mcatune.tuning.optimizers.cmaes import CMAES
from mcatune.tuning.optimizers.de import DifferentialEvolution
from mcatune.tuning.optimizers.ga import PaperGA
from mcatune.tuning.optimizers.grid import GridSearch
from mcatune.tuning.optimizers.montecarlo import MonteCarlo
from mcatune.tuning.optimizers.nsga2 import NSGA2
from mcatune.tuning.optimizers.progress import ProgressBar
from mcatune.tuning.optimizers.tpe import OptunaTPE

OPTIMIZERS: dict[str, type[Optimizer]] = {
    "grid": GridSearch,
    "montecarlo": MonteCarlo,
    "ga": PaperGA,
    "cmaes": CMAES,
    "de": DifferentialEvolution,
    "tpe": OptunaTPE,
}
"""Single-objective optimizers by the name a run's config uses."""

MULTI_OBJECTIVE_OPTIMIZERS: dict[str, type[MultiObjectiveOptimizer]] = {
    "nsga2": NSGA2,
}
"""Multi-objective optimizers by config name (``n_objectives`` is one of their options)."""


SMALL_PROBLEM_MAX_FREE = 8
"""Up to this many free parameters the default is CMA-ES (``default_method``)."""
SMALL_BUDGET_MAX_EVALUATIONS = 180
"""Up to this budget a larger problem's default is CMA-ES, beyond it the paper's GA (on the
14-gene lap CMA-ES had 4 of 5 seeds feasible at 150 and 175 evaluations, the GA 1 and 2; by
200 the GA had 4 too, with the lower median; ``default_method``)."""


def default_method(n_free: int, max_evaluations: int | None = None,
                   envelope: bool = False) -> str:
    """The optimizer a run uses when its ``[optimizer]`` names none, by problem size, budget
    and whether the run has ``[envelope]``, as measured on today's objective (NPC + NAAD +
    AAS, the workspace and false-cue constraints) by ``benchmarks/time_to_quality.py --phase
    auto`` (GA, CMA-ES, TPE, DE; 5 seeds of 600, DE 3; docs/optimizers.md has the table,
    which tests/test_optimizers.py checks against this rule). Feasibility first (how many
    seeds found a set within every constraint), then the median best feasible fitness:

    - ``n_free <= 8``: ``cmaes`` (the demo's 4 genes: every seed of every optimizer
      feasible, CMA-ES the lowest median at 150, 200, 300 and 600 evaluations, 1.05347 at
      600 against TPE's 1.05371 and the GA's 1.05417; on the 8-gene lap no optimizer found
      a feasible set: the false yaw, which no free gene reaches);
    - more genes with ``[envelope]``: ``cmaes`` at any budget (14-gene lap: feasible with 2,
      4 and 5 seeds of 5 at 150, 300 and 600 evaluations, the GA with 0, 1 and 5, TPE 1, 1,
      2; at 600 CMA-ES's median 4.1925 against the GA's 4.2039);
    - more genes without it, up to ``SMALL_BUDGET_MAX_EVALUATIONS``: ``cmaes`` (14-gene
      lap at 150: 4 seeds of 5 feasible, TPE 3, the GA 1);
    - beyond (or a time budget): ``ga``, the paper's (14-gene lap: 5 of 5 feasible at 300
      and 600 with the lowest median, 4.1854 and 4.1749 against CMA-ES's 4.2012 and 4.1875
      and TPE's 4.1908 and 4.1857 with 3 and 4 seeds feasible).

    TPE, the default for larger problems up to 300 evaluations on the objective before
    false cues (NPC only, the 3-DoF rig), is no longer picked: on today's objective it
    found feasible sets with fewer seeds than CMA-ES or the GA at every budget.
    """
    if isinstance(n_free, bool) or int(n_free) != n_free or n_free < 1:
        raise ConfigError(f"the number of free parameters must be an integer >= 1, got {n_free!r}")
    if n_free <= SMALL_PROBLEM_MAX_FREE or envelope:
        return "cmaes"
    if max_evaluations is not None and max_evaluations <= SMALL_BUDGET_MAX_EVALUATIONS:
        return "cmaes"
    return "ga"


def default_options(method: str, n_free: int) -> dict[str, Any]:
    """The options a run gives ``method`` when its ``[optimizer.options]`` give none: the
    settings the time-to-quality benchmark measured, written out so that a run's records
    name them. A config's own options for that method replace these key by key."""
    if isinstance(n_free, bool) or int(n_free) != n_free or n_free < 1:
        raise ConfigError(f"the number of free parameters must be an integer >= 1, got {n_free!r}")
    if method not in OPTIMIZERS and method not in MULTI_OBJECTIVE_OPTIMIZERS:
        known = ", ".join([*OPTIMIZERS, *MULTI_OBJECTIVE_OPTIMIZERS])
        raise ConfigError(f"unknown optimizer {method!r}; choose one of {known}")
    table: dict[str, dict[str, Any]] = {
        # Table 7 of the paper
        "ga": {"population_size": 20, "mutation_probability": 0.2, "elitism_rate": 0.2,
               "survival_rate": 0.4},
        # pycma's population 4 + 3 ln n; no restarts: BIPOP with tolfun 1e-4 gained nothing
        # within 1,200 evaluations (a run stalled against the workspace limit never ends)
        "cmaes": {"sigma0": 0.25},
        "tpe": {"batch_size": 8, "n_startup_trials": 10, "multivariate": True},
    }
    return dict(table.get(method, {}))


OPTION_EXCLUDED = ("self", "lower", "upper", "seed")
"""Constructor arguments that are not options (the bounds and the seed come from the run)."""


@functools.cache
def option_model(name: str) -> type[BaseModel]:
    """The schema of ``[optimizer.options.<name>]``: one field per keyword of the
    optimizer's constructor, with its declared type and default, strict (``"big"`` is not
    an integer, nor is ``1e9``, and a list is not a number) and no other key. The
    constructor is the one place the options are declared; the run config's schema and
    :func:`make_optimizer` both check against this model."""
    known: dict[str, type[Optimizer]] = {**OPTIMIZERS, **MULTI_OBJECTIVE_OPTIMIZERS}
    cls = known.get(name)
    if cls is None:
        raise ConfigError(f"unknown optimizer {name!r}; choose one of {', '.join(known)}")
    hints = typing.get_type_hints(cls.__init__)
    fields: dict[str, Any] = {}
    for key, param in inspect.signature(cls.__init__).parameters.items():
        if key in OPTION_EXCLUDED or param.kind in (param.VAR_POSITIONAL, param.VAR_KEYWORD):
            continue
        default = None if param.default is inspect.Parameter.empty else param.default
        hint = hints.get(key, Any)
        if hint not in _EXPECTED and hint != dict[str, Any] | None:
            hint = Any  # an array, a tuple or a sequence: the optimizer checks its form
        bound: dict[str, Any] = ({"le": MAX_COUNT_OPTION} if hint in (int, int | None) else
                                 {"ge": -MAX_FLOAT_OPTION, "le": MAX_FLOAT_OPTION,
                                  "allow_inf_nan": False} if hint in (float, float | None)
                                 else {})
        fields[key] = (hint, Field(default, description=_EXPECTED.get(hint, ""), **bound))
    return create_model(f"{cls.__name__}Options",
                        __config__=ConfigDict(strict=True, extra="forbid",
                                              arbitrary_types_allowed=True), **fields)


MAX_COUNT_OPTION = 1_000_000
"""The largest integer option (a population, a batch, a number of points): a typo of
``1e9`` or ``1000000000`` would otherwise try to allocate tens of GiB."""
MAX_FLOAT_OPTION = 1e12
"""The largest magnitude of a number option (a step size, a rate, a factor)."""

_EXPECTED: dict[Any, str] = {int: "an integer (at most 1000000)",
                             float: "a number (finite, within +-1e12)",
                             bool: "true or false", str: "a string",
                             int | None: "an integer (at most 1000000)",
                             float | None: "a number (finite, within +-1e12)"}
"""How an option's error says its declared type."""



def option_problem(exc: ValidationError, name: str) -> tuple[str, str]:
    """(the option, what is wrong with it) of the first problem of an optimizer's options:
    ``("population_size", "population_size must be an integer, got 'big'")``."""
    err = exc.errors(include_url=False)[0]
    key = ".".join(str(p) for p in err["loc"])
    model = option_model(name)
    if err["type"] == "extra_forbidden":
        return key, (f"unknown option(s) {key} for optimizer {name!r}; it accepts "
                     f"{', '.join(model.model_fields)}")
    info = model.model_fields.get(str(err["loc"][0])) if err["loc"] else None
    expected = (info.description if info is not None and info.description
                else err["msg"].lower())
    return key, f"{key} must be {expected}, got {err.get('input')!r}"


POPULATION_ARRAYS: dict[str, int] = {"ga": 4, "cmaes": 6, "de": 4, "nsga2": 6, "tpe": 4,
                                     "montecarlo": 2, "grid": 2}
"""The optimizer's factor: how many (population x free parameters) float arrays it holds at
once (parents, offspring, their sort and selection copies; CMA-ES also its samples in both
coordinate systems), rounded up."""
MEMORY_SHARE = 0.5
"""The share of the machine's available memory a population may take (the evaluations,
the FMUs and the workers need the rest)."""


def largest_population(name: str, dim: int, options: dict[str, Any]) -> float:
    """The largest population (vectors held at once) ``name`` allocates with ``options`` on
    ``dim`` free parameters: its population or batch, NSGA-II's with its offspring,
    CMA-ES's last IPOP restart (``population_size x popsize_factor ** restarts``)."""
    if name == "cmaes":
        pop = float(options.get("population_size") or 4 + int(3 * math.log(max(dim, 1))))
        if options.get("restarts") and options.get("restart_strategy", "ipop") in (
                "ipop", "bipop"):
            factor = float(options.get("popsize_factor", 2.0))
            try:
                pop *= factor ** int(options["restarts"])
            except OverflowError:
                return math.inf
        return pop
    if name == "de":
        return float(options.get("population_size") or 15 * dim)
    if name == "nsga2":
        pop = int(options.get("population_size", 20))
        return float(pop + int(options.get("n_offsprings") or pop))
    if name in ("ga",):
        return float(options.get("population_size", 20))
    return float(options.get("batch_size", 20 if name != "tpe" else 8))


def population_bytes(name: str, dim: int, options: dict[str, Any]) -> float:
    """Memory a population takes: population x free parameters x 8 bytes x the optimizer's
    factor (:data:`POPULATION_ARRAYS`)."""
    return largest_population(name, dim, options) * dim * 8 * POPULATION_ARRAYS.get(name, 4)


def available_memory_bytes() -> int | None:
    """The memory the machine can still give (Linux ``MemAvailable``), None when unknown."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_population_memory(name: str, dim: int, options: dict[str, Any]) -> None:
    """A ConfigError of one line when the population ``options`` ask for does not fit in
    :data:`MEMORY_SHARE` of the available memory (before anything is allocated)."""
    need = population_bytes(name, dim, options)
    have = available_memory_bytes()
    if have is None or need <= MEMORY_SHARE * have:
        return
    pop = largest_population(name, dim, options)
    size = "more than 1e300" if not math.isfinite(pop) else f"{pop:,.0f}"
    raise ConfigError(
        f"optimizer {name!r}: a population of {size} x {dim} parameters needs "
        f"{_gib(need)} GiB, more than this machine can hold ({_gib(have)} GiB available); "
        "lower population_size (or batch_size, restarts, popsize_factor)")


def _gib(n_bytes: float) -> str:
    return "inf" if not math.isfinite(n_bytes) else f"{n_bytes / 2**30:.3g}"


def make_optimizer(
    name: str, lower: ArrayLike, upper: ArrayLike, *, seed: int = 0, **options: Any
) -> Optimizer:
    """Build an optimizer by config name; unknown names or options, or an option of the
    wrong type (:func:`option_model`), raise ConfigError."""
    known: dict[str, type[Optimizer]] = {**OPTIMIZERS, **MULTI_OBJECTIVE_OPTIMIZERS}
    cls = known.get(name)
    if cls is None:
        raise ConfigError(f"unknown optimizer {name!r}; choose one of {', '.join(known)}")
    try:
        option_model(name).model_validate(options)
    except ValidationError as exc:
        raise ConfigError(f"optimizer {name!r}: {option_problem(exc, name)[1]}") from None
    check_population_memory(name, int(np.size(lower)), options)
    try:
        return cls(lower, upper, seed=seed, **options)
    except (TypeError, ValueError) as exc:  # a value the optimizer itself refuses
        raise ConfigError(f"optimizer {name!r}: {exc}") from None


__all__ = [
    "CMAES",
    "MULTI_OBJECTIVE_OPTIMIZERS",
    "NSGA2",
    "OPTIMIZERS",
    "BatchValues",
    "Budget",
    "DifferentialEvolution",
    "GridSearch",
    "MonteCarlo",
    "MultiObjectiveOptimizer",
    "MultiObjectiveResult",
    "OptimizeResult",
    "OptunaTPE",
    "Optimizer",
    "PaperGA",
    "Progress",
    "ProgressBar",
    "default_method",
    "check_population_memory",
    "default_options",
    "make_optimizer",
    "minimize",
    "option_model",
]
