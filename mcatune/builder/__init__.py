"""Modelica -> FMI 2.0 Co-Simulation FMU (pymoca flattens, CasADi generates C, a generic
C shell integrates with RK4, gcc compiles)."""

from .build import (
    DEFAULT_BUILD,
    LEGACY_BUILD,
    BuildOptions,
    build_fmu,
    ensure_fmu,
    find_c_compiler,
    is_up_to_date,
    model_identifier,
)
from .model import SOLVER_STEP_NAME

__all__ = [
    "DEFAULT_BUILD",
    "LEGACY_BUILD",
    "SOLVER_STEP_NAME",
    "BuildOptions",
    "build_fmu",
    "ensure_fmu",
    "find_c_compiler",
    "is_up_to_date",
    "model_identifier",
]
