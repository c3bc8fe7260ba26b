"""A washout FMU's tunable parameters, read from its model description: the genes a run
may tune (:mod:`mcatune.tuning.space` picks the free subset and its bounds) and what
``inspect`` lists (:mod:`mcatune.fmu.washout_info`).

The parameter list is never copied in Python (docs/conventions.md): a tunable parameter is
a variable with ``causality="parameter"``, ``variability="tunable"``, type Real and finite
``min`` and ``max``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from mcatune.errors import ConfigError, FmuError
from mcatune.fmu.units import unit_of

EXCLUDED_PARAMETERS = frozenset({"solver_step_s"})
"""Tunable parameters that are not washout genes: the exporter's RK4 sub-step."""


@dataclass(frozen=True)
class Parameter:
    """One tunable parameter: name, bounds [lower, upper], default, unit, description."""

    name: str
    lower: float
    upper: float
    default: float
    unit: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lower) and math.isfinite(self.upper)):
            raise ConfigError(
                f"parameter {self.name!r}: bounds must be finite, got [{self.lower}, {self.upper}]"
            )
        if not self.lower < self.upper:
            raise ConfigError(
                f"parameter {self.name!r}: lower bound {self.lower} must be below "
                f"upper bound {self.upper}"
            )


def _to_float(text: Any) -> float | None:
    if text is None:
        return None
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def tunable_parameters(model_description: Any) -> list[Parameter]:
    """The tunable Real parameters with finite min and max of an fmpy ``ModelDescription``.

    ``min``, ``max`` and ``unit`` fall back to the variable's declared type. The
    exporter's ``solver_step_s`` is excluded: it is a solver setting, not a gene.
    """
    out: list[Parameter] = []
    for var in model_description.modelVariables:
        if var.causality != "parameter" or var.variability != "tunable":
            continue
        if var.type not in ("Real", "Float64", "Float32") or var.name in EXCLUDED_PARAMETERS:
            continue
        declared = var.declaredType
        lo = _to_float(var.min if var.min is not None else getattr(declared, "min", None))
        hi = _to_float(var.max if var.max is not None else getattr(declared, "max", None))
        if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
            continue
        unit = unit_of(var) or ""
        start = _to_float(var.start)
        if start is None:
            raise FmuError(f"tunable parameter {var.name!r} has no numeric start value")
        try:
            out.append(Parameter(var.name, lo, hi, start, unit, var.description or ""))
        except ConfigError as exc:
            raise FmuError(f"model description: {exc}") from exc
    return out
