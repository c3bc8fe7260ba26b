"""Platform parameters a config sets, checked against the FMU's own variables (fixed or
tunable, inside the declared range)."""


from __future__ import annotations

import math
from collections.abc import Mapping

from mcatune.errors import ConfigError
from mcatune.evaluation.trace_specs import finite_number

SETTABLE_VARIABILITIES = ("fixed", "tunable")


def check_platform_parameters(variables: Mapping[str, object], values: Mapping[str, float],
                              fmu_name: str, where: str = "[platform] parameters"
                              ) -> dict[str, float]:
    """``values`` as floats if each names a settable Real parameter of the platform FMU
    (causality ``parameter``; its ``variables`` by name, fmpy's) and lies inside its
    declared range; else one ConfigError naming the key and the FMU. ``solver_step_s`` is
    refused here: it is ``[platform] solver_step_s``."""
    settable = [n for n, v in variables.items()
                if getattr(v, "causality", None) == "parameter"
                and getattr(v, "variability", None) in SETTABLE_VARIABILITIES
                and getattr(v, "type", "Real") in ("Real", "Float64", "Float32")
                and n != "solver_step_s"]
    out: dict[str, float] = {}
    for name, value in values.items():
        if name == "solver_step_s":
            raise ConfigError(f"{where}: solver_step_s is set by [platform] solver_step_s, "
                              "not here")
        if name not in settable:
            import difflib

            close = difflib.get_close_matches(name, settable)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise ConfigError(f"{where}: {name!r} is not a parameter of {fmu_name}{hint}; "
                              f"its parameters: {', '.join(settable) or 'none'}")
        v = finite_number(value, name, where)
        lo, hi = declared_range(variables[name])
        if not lo <= v <= hi:
            raise ConfigError(f"{where}: {name} = {v:g} is outside its declared range "
                              f"[{lo:g}, {hi:g}] ({fmu_name})")
        out[name] = v
    return out


def _bound(value: object, default: float) -> float:
    return default if value in (None, "") else float(value)  # type: ignore[arg-type]


def declared_range(variable: object) -> tuple[float, float]:
    """A model variable's declared [min, max] (fmpy's; -inf/inf where it declares none)."""
    return (_bound(getattr(variable, "min", None), -math.inf),
            _bound(getattr(variable, "max", None), math.inf))
