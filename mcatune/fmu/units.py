"""Units of an FMU's variables: the unit names a mapping may use (:data:`UNIT_SCALES`)
and the units an FMU defines itself (FMI 2.0 ``UnitDefinitions``).

The platform checks (:mod:`mcatune.fmu.checks`) compare each mapping entry's scale with the
unit the FMU declares for the variable, read through the FMU's own ``UnitDefinitions`` when
it defines that unit with a ``BaseUnit`` (:func:`unit_definitions`: a unit ``in`` with
factor 0.0254 and m = 1 is an inch, so a mapping that says ``mm`` for it is an error), else
through :data:`UNIT_SCALES` (our FMUs name their units without defining them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

UNIT_SCALES: dict[str, tuple[str, float]] = {
    "m": ("m", 1.0),
    "cm": ("m", 100.0),
    "mm": ("m", 1000.0),
    "rad": ("rad", 1.0),
    "deg": ("rad", 180.0 / math.pi),
    "m/s": ("m/s", 1.0),
    "mm/s": ("m/s", 1000.0),
    "s": ("s", 1.0),
    "ms": ("s", 1000.0),
}
"""Unit -> (SI unit, FMU value per SI value): the scale a mapping's ``unit`` implies, and
the fallback for an FMU unit its ``UnitDefinitions`` do not define (:func:`fmu_unit_scale`)."""

SI_DIMENSIONS: dict[str, dict[str, int]] = {
    "m": {"m": 1}, "rad": {"rad": 1}, "m/s": {"m": 1, "s": -1}, "s": {"s": 1}, "1": {},
}
"""Each contract SI unit as exponents of the FMI 2.0 base units (kg m s A K mol cd rad)."""

BASE_UNIT_EXPONENTS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
"""The exponents of an FMI 2.0 ``BaseUnit``, in the standard's order."""


@dataclass(frozen=True)
class UnitDefinition:
    """A unit an FMU defines in its ``UnitDefinitions``: FMI 2.0 (fmi2Unit.xsd of the FMI
    2.0.5 standard) defines ``BaseUnit value = factor * Unit value + offset``, the base
    unit being the product of the SI base units (and rad) to the given exponents."""

    name: str
    exponents: tuple[tuple[str, int], ...]  # the non-zero exponents, in FMI order
    factor: float
    offset: float

    @property
    def si(self) -> str:
        """The base unit as text: ``m``, ``m.s-1``, ``rad``, ``1``..."""
        parts = [b if e == 1 else f"{b}{e}" for b, e in self.exponents]
        return ".".join(parts) or "1"

    def describe(self) -> str:
        off = f" {self.offset:+g}" if self.offset else ""
        return f"1 {self.name} = {self.factor:g}{off} {self.si}"


def unit_definitions(model_description: Any) -> dict[str, UnitDefinition]:
    """The units an FMU defines with a ``BaseUnit`` (name -> definition). A ``<Unit>``
    without one (ours) is only a name: :data:`UNIT_SCALES` interprets it."""
    out: dict[str, UnitDefinition] = {}
    for unit in getattr(model_description, "unitDefinitions", None) or ():
        base = getattr(unit, "baseUnit", None)
        if base is None or not unit.name:
            continue
        exps = tuple((b, int(getattr(base, b, 0) or 0)) for b in BASE_UNIT_EXPONENTS)
        out[unit.name] = UnitDefinition(unit.name, tuple(x for x in exps if x[1]),
                                        float(base.factor), float(base.offset))
    return out


def _same_dimension(definition: UnitDefinition, si_unit: str) -> bool:
    """Whether a defined unit measures what ``si_unit`` does (an angle may also be
    defined dimensionless: SI's radian is 1)."""
    dims = dict(definition.exponents)
    return dims == SI_DIMENSIONS[si_unit] or (si_unit == "rad" and dims == {})


def fmu_unit_scale(fmu_unit: str | None, si_unit: str,
                   definitions: dict[str, UnitDefinition]) -> tuple[float, str] | str | None:
    """FMU value per SI value of a variable the FMU declares in ``fmu_unit``, with where
    it comes from: the FMU's own definition first, else :data:`UNIT_SCALES`. A string is
    a problem (the unit does not measure ``si_unit``); None: no unit, or one neither
    defines."""
    if not fmu_unit:
        return None
    definition = definitions.get(fmu_unit)
    if definition is not None:
        if not _same_dimension(definition, si_unit) or definition.factor == 0:
            return (f"the FMU defines its unit {fmu_unit} as {definition.si} "
                    f"({definition.describe()}), not a unit of {si_unit}")
        return 1.0 / definition.factor, f"the FMU defines {definition.describe()}"
    if fmu_unit in UNIT_SCALES:
        si, scale = UNIT_SCALES[fmu_unit]
        if si != si_unit:
            return f"the FMU's unit {fmu_unit} is not a unit of {si_unit}"
        return scale, f"{fmu_unit} = {1.0 / scale:g} {si}"
    return None


def unit_of(v: Any) -> str | None:
    """A model variable's unit: its own, else its declared type's (tools other than ours
    declare ``declaredType="Modelica.Units.SI.Length"`` and give the unit there)."""
    return v.unit or getattr(getattr(v, "declaredType", None), "unit", None) or None
