"""The static checks of a platform FMU against the platform contract
(:mod:`mcatune.fmu.mapping`): they read only the XML (FMI version, Co-Simulation, the
linux64 binary, each mapped variable's name, causality, type and unit); running the
binary is :mod:`mcatune.fmu.probe`'s, and ``inspect`` is :mod:`mcatune.fmu.inspection`.
"""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

from mcatune.errors import FmuError
from mcatune.fmu.mapping import (
    CMD_PREFIX,
    CONTRACT_UNITS,
    MappedVariable,
    PlatformMapping,
    identity_mapping,
    model_description,
    split_actuator_name,
)
from mcatune.fmu.units import UnitDefinition, fmu_unit_scale, unit_definitions, unit_of

PLATFORM_BINARY = "binaries/linux64/{}.so"
"""Where an FMU holds its linux64 binary (by its Co-Simulation model identifier)."""



def check_platform_fmu(path: str | Path, mapping: PlatformMapping | None = None) -> list[str]:
    """Every reason the FMU at ``path`` does not fulfil the platform contract under
    ``mapping`` (identity when None), one clear message each; empty when it does."""
    path = Path(path)
    label = path.name
    if not path.is_file():
        return [f"{path}: FMU file not found"]
    if not zipfile.is_zipfile(path):
        return [f"{path}: not an FMU (not a zip archive)"]
    try:
        md = model_description(path)
    except FmuError as exc:
        return [str(exc)]
    problems: list[str] = []
    if md.fmiVersion != "2.0":
        problems.append(f"{label}: FMI version {md.fmiVersion}, the platform contract needs "
                        "FMI 2.0")
    if md.coSimulation is None:
        problems.append(f"{label}: no Co-Simulation interface (model exchange only); the "
                        "platform contract needs FMI 2.0 Co-Simulation")
    else:
        binary = PLATFORM_BINARY.format(md.coSimulation.modelIdentifier)
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
        if binary not in names:
            have = sorted({n.split("/")[1] for n in names
                           if n.startswith("binaries/") and n.count("/") >= 2})
            problems.append(f"{label}: no linux64 binary {binary} (platforms in the FMU: "
                            f"{', '.join(have) or 'none'})")
    if mapping is None:
        mapping = identity_mapping(md)
        if not mapping.dofs:
            problems.append(f"{label}: uses none of the contract's names (cmd_x.. inputs, x.. "
                            "outputs); give a mapping TOML")
    variables = {v.name: v for v in md.modelVariables}
    units = unit_definitions(md)
    where = f" (mapping: {mapping.source})"
    for dof in mapping.dofs:
        for contract, mapped in ((CMD_PREFIX + dof, mapping.inputs), (dof, mapping.outputs)):
            if contract not in mapped:
                problems.append(f"{label}: the platform produces {dof} but has no "
                                f"{contract} ({'input' if contract != dof else 'output'})"
                                f"{where}")

    def check(contract: str, var: MappedVariable, causality: str) -> None:
        v = variables.get(var.name)
        if v is None:
            problems.append(f"{label}: {causality} {contract} -> {var.name!r}: no such "
                            f"variable in the FMU{where}")
            return
        if v.causality != causality:
            problems.append(f"{label}: {causality} {contract} -> {var.name!r}: the FMU "
                            f"declares it with causality {v.causality!r}{where}")
        if v.type != "Real":
            problems.append(f"{label}: {causality} {contract} -> {var.name!r}: type {v.type}, "
                            f"must be Real{where}")
        problems.extend(_unit_problems(label, contract, var, unit_of(v), units, where))

    for contract, var in mapping.mapped_inputs():
        check(contract, var, "input")
    for contract, var in mapping.mapped_outputs():
        check(contract, var, "output")
    for dof, limit in mapping.pose_limits.items():
        if isinstance(limit, MappedVariable):
            v = variables.get(limit.name)
            if v is None or v.causality != "parameter" or v.type != "Real":
                problems.append(f"{label}: [limits] {dof} -> {limit.name!r}: no such Real "
                                f"parameter in the FMU{where}")
            else:
                problems.extend(_unit_problems(label, f"[limits] {dof}", limit, unit_of(v),
                                               units, where, kind=dof))
    return problems


def _unit_problems(label: str, contract: str, var: MappedVariable, fmu_unit: str | None,
                   definitions: dict[str, UnitDefinition], where: str,
                   kind: str | None = None) -> list[str]:
    """A mapping whose scale contradicts the unit the FMU declares is a mistake. The unit's
    meaning comes from the FMU's ``UnitDefinitions`` when it defines it (a unit named
    ``in`` with factor 0.0254 m is an inch, whatever the mapping says), else from
    :data:`~mcatune.fmu.units.UNIT_SCALES`; a unit neither knows contradicts a mapping
    ``unit`` of another name (the mapping must then give ``scale``)."""
    if kind is None:
        kind = contract if contract in CONTRACT_UNITS else split_actuator_name(contract)[0]
    si_unit = CONTRACT_UNITS[kind]
    head = f"{label}: {contract} -> {var.name!r}"
    known = fmu_unit_scale(fmu_unit, si_unit, definitions)
    if isinstance(known, str):
        return [f"{head}: {known}{where}"]
    if known is None:
        if fmu_unit and var.unit and var.unit != fmu_unit:
            return [f"{head}: the FMU declares unit {fmu_unit!r}, which it does not define "
                    f"(no BaseUnit) and mcatune does not know, but the mapping says unit = "
                    f"{var.unit!r}; give scale = (FMU value per {si_unit}) instead{where}"]
        return []
    expected, source = known
    if math.isclose(abs(var.scale), expected, rel_tol=1e-9):
        return []
    said = (f"the mapping says unit = {var.unit!r} (scale {var.scale:g})" if var.unit
            else f"the mapping scales by {var.scale:g}")
    if fmu_unit in definitions:
        use = math.copysign(expected, var.scale)
        return [f"{head}: the FMU's unit is {fmu_unit} ({source}: scale {expected:.6g}) but "
                f"{said}; use scale = {use:.6g}{where}"]
    return [f"{head}: the FMU's unit is {fmu_unit} (scale {expected:g}) but {said}{where}"]


def require_platform_fmu(path: str | Path,
                         mapping: PlatformMapping | None = None) -> PlatformMapping:
    """Check the FMU; return the mapping to use, or raise :class:`FmuError` listing every
    problem."""
    problems = check_platform_fmu(path, mapping)
    if problems:
        raise FmuError(f"{path} does not fulfil the platform contract:\n  "
                       + "\n  ".join(problems))
    return mapping if mapping is not None else identity_mapping(path)
