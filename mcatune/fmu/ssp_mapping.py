"""A vendor mapping in SSP's own files: an ``.ssm`` parameter mapping (and an ``.ssv``
parameter set beside it), read into what a mapping TOML says
(:func:`mcatune.fmu.mapping.load_mapping` dispatches here on the suffix;
docs/platform-mapping.md, "SSP").

``x.ssm`` (SSP 1.0 ``ssm:ParameterMapping``): one ``ssm:MappingEntry`` per mapped
variable, ``source`` a contract name, ``target`` the FMU's variable::

    <ssm:MappingEntry source="cmd_z" target="heave_sp_mm" suppressUnitConversion="true">
      <ssc:LinearTransformation factor="-1000" offset="1500"/>
    </ssm:MappingEntry>
    <ssm:MappingEntry source="cmd_roll" target="roll_sp_deg"/>  <!-- rad -> the FMU's deg -->

- sources: ``cmd_x`` .. ``cmd_yaw``, ``x`` .. ``yaw``, ``limit_flag``, the actuator outputs
  ``l_<i>``, ``v_<i>``, ``limit_time_<i>`` (every i of 1..N, targets that differ only in
  the number, one transformation: the TOML's ``{i}`` pattern) and ``limits.<dof>`` (a pose
  limit read from an FMU parameter, +- its value);
- the value reaching the FMU is SSP's: the contract value (SI) converted to the target's
  unit, then ``target = factor * converted + offset`` (``ssc:LinearTransformation``,
  default 1 and 0); with ``suppressUnitConversion="true"`` the transformation alone. The
  conversion needs the unit the FMU declares for the target (its ``UnitDefinitions``,
  else :data:`~mcatune.fmu.units.UNIT_SCALES`), so the FMU must be known: the one the
  mapping is bound to, or ``platform.fmu`` in the ``.ssv``. SSP 1.0 has no
  ``ssc:UnitConversion`` element: this automatic conversion is how it converts units.

``x.ssv`` beside it (optional; naming ``x.ssv`` reads ``x.ssm`` too): the TOML's
``[platform]`` and ``[limits]`` numbers as parameters named by their key path:
``platform.name``, ``platform.fmu``, ``platform.dofs`` (String: DoF names separated by
spaces or commas), ``platform.actuators`` (Integer), ``platform.actuator_min_m``,
``platform.actuator_max_m``, ``platform.actuator_max_velocity_m_s``,
``platform.actuator_limit_margin_m``, ``limits.<dof>`` (+- the value) or
``limits.<dof>.lower`` and ``.upper`` (Real; a ``unit`` of :data:`UNIT_SCALES` is converted
to SI). Without it the DoFs are those mapped and N the highest actuator number.

Both files are checked against the SSP 1.0 schemas pyssp-standard ships, then read with
pyssp-standard; each problem is one :class:`~mcatune.errors.ConfigError` line naming the
file and the element. The result is the TOML's table form, so
:func:`~mcatune.fmu.mapping.mapping_from_dict` applies every check a TOML gets.

Below :mod:`mcatune.fmu.mapping` (which imports this module): the contract's names come in
as :class:`ContractNames`.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcatune.errors import ConfigError
from mcatune.fmu.units import UNIT_SCALES, fmu_unit_scale, unit_definitions, unit_of

SSP_MAPPING_SUFFIXES = (".ssm", ".ssv")
"""A mapping file with one of these suffixes is read here, not as TOML."""

PLATFORM_KEYS: dict[str, tuple[str, str | None]] = {
    "name": ("String", None), "fmu": ("String", None), "dofs": ("String", None),
    "actuators": ("Integer", None), "actuator_min_m": ("Real", "m"),
    "actuator_max_m": ("Real", "m"), "actuator_max_velocity_m_s": ("Real", "m/s"),
    "actuator_limit_margin_m": ("Real", "m"),
}
"""``platform.<key>`` parameters of the ``.ssv``: SSV type and SI unit."""


@dataclass(frozen=True)
class ContractNames:
    """The platform contract's names and SI units (:mod:`mcatune.fmu.mapping` passes its
    own: this module is below it)."""

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    actuator_kinds: tuple[str, ...]
    dofs: tuple[str, ...]
    units: dict[str, str]
    cmd_prefix: str = "cmd_"


def _entry_text(entry: Any) -> str:
    return f'<ssm:MappingEntry source="{entry.source}" target="{entry.target}">'


@functools.cache
def ssp_schema(key: str) -> Any:
    """pyssp-standard's SSP 1.0 schema ``key`` (ssd, ssv, ssm), compiled once (0.2 to
    0.5 s each)."""
    import xmlschema
    from pyssp_standard.standard import ModelicaStandard

    return xmlschema.XMLSchema10(str(ModelicaStandard.schemas[key]))


def _schema_check(path: Path, key: str) -> None:
    """The first way ``path`` breaks its SSP 1.0 schema, as a ConfigError."""
    from lxml import etree

    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the mapping file ({exc.strerror or exc})"
                          ) from None
    try:
        etree.fromstring(data)
    except etree.XMLSyntaxError as exc:
        raise ConfigError(f"{path}: not valid XML: {exc}") from None
    for error in ssp_schema(key).iter_errors(str(path)):
        raise ConfigError(f"{path}: not an SSP 1.0 {path.suffix} file: {error.reason} "
                          f"(at {error.path})")


def _target_units(fmu: Path | None) -> tuple[dict[str, str | None], dict[str, Any]] | None:
    """The FMU's declared unit per variable and its unit definitions (None: no FMU)."""
    if fmu is None:
        return None
    import fmpy

    try:
        md = fmpy.read_model_description(str(fmu))
    except Exception as exc:  # fmpy raises bare exceptions for broken archives
        raise ConfigError(f"{fmu}: cannot read the model description ({exc})") from None
    return {v.name: unit_of(v) for v in md.modelVariables}, unit_definitions(md)


def _conversion(entry: Any, si_unit: str, units: Any, path: Path) -> tuple[float, float]:
    """(scale, offset) of the automatic conversion from ``si_unit`` to the target's unit;
    (1, 0) when suppressed, or the target declares no unit or ``si_unit`` itself; a unit
    neither the FMU defines nor :data:`UNIT_SCALES` knows is refused (no guessed scale)."""
    if str(entry.suppress_unit_conversion).lower() in ("true", "1"):
        return 1.0, 0.0
    if units is None:
        raise ConfigError(f"{path}: {_entry_text(entry)}: SSP converts {si_unit} to the "
                          "unit the FMU declares for the target, and no FMU is known: bind "
                          "the mapping to its FMU ([platform] fmu, or platform.fmu in the "
                          '.ssv), or add suppressUnitConversion="true" with the '
                          "ssc:LinearTransformation that converts")
    declared, definitions = units
    unit = declared[entry.target]
    found = fmu_unit_scale(unit, si_unit, definitions)
    if isinstance(found, str):
        raise ConfigError(f"{path}: {_entry_text(entry)}: {found}")
    if found is None:
        if unit and unit != si_unit:  # a scale guessed wrong moves the platform wrong
            raise ConfigError(f"{path}: {_entry_text(entry)}: the FMU declares unit "
                              f"{unit!r}, which it does not define and mcatune does not "
                              f"know as a unit of {si_unit}: add suppressUnitConversion="
                              '"true" with the ssc:LinearTransformation that converts')
        return 1.0, 0.0
    scale = found[0]
    definition = definitions.get(declared[entry.target])
    offset = -definition.offset / definition.factor if definition is not None else 0.0
    return scale, offset


def _transformation(entry: Any, path: Path) -> tuple[float, float]:
    t = entry.transformation
    if t is None or t.transformation_type is None:
        return 1.0, 0.0
    if t.transformation_type != "LinearTransformation":
        raise ConfigError(f"{path}: {_entry_text(entry)}: ssc:{t.transformation_type} maps "
                          "discrete values; a Real contract variable takes "
                          "ssc:LinearTransformation")
    values = t.transformation or {}
    factor = float(values.get("factor") if values.get("factor") is not None else 1.0)
    offset = float(values.get("offset") if values.get("offset") is not None else 0.0)
    return factor, offset


def _kind_of(source: str, names: ContractNames) -> tuple[str, str, int | None] | None:
    """(section, key, actuator number) of a source name, None when it is not one."""
    if source in names.inputs:
        return "inputs", source, None
    if source in names.outputs:
        return "outputs", source, None
    if source.startswith("limits.") and source[7:] in names.dofs:
        return "limits", source[7:], None
    kind, _, index = source.rpartition("_")
    if kind in names.actuator_kinds and index.isdigit() and int(index) >= 1:
        return "actuators", kind, int(index)
    return None


def _pattern(kind: str, targets: dict[int, str], n: int, path: Path) -> str:
    """The ``{i}`` pattern of actuator targets 1..n that differ only in the number."""
    missing = [i for i in range(1, n + 1) if i not in targets]
    if missing:
        raise ConfigError(f"{path}: actuator outputs {kind}_1..{kind}_{n}: no "
                          f'<ssm:MappingEntry source="{kind}_{missing[0]}"> (every actuator '
                          "1..N needs one)")
    first = targets[1]
    for m in re.finditer("1", first):
        pattern = first[:m.start()] + "{i}" + first[m.end():]
        if all(pattern.replace("{i}", str(i)) == targets[i] for i in range(1, n + 1)):
            return pattern
    raise ConfigError(f"{path}: actuator outputs {kind}_1..{kind}_{n}: the targets must "
                      f"differ only in the actuator number, got {targets[1]!r} .. "
                      f"{targets[n]!r}")


def _ssv_values(path: Path, names: ContractNames) -> tuple[dict[str, Any], dict[str, Any]]:
    """``[platform]`` and ``[limits]`` tables from the ``.ssv`` (format in the module
    docstring)."""
    from pyssp_standard import SSV

    _schema_check(path, "ssv")
    ssv = SSV(path)
    platform: dict[str, Any] = {}
    limits: dict[str, Any] = {}
    pairs: dict[str, dict[str, float]] = {}
    known = [f"platform.{k}" for k in PLATFORM_KEYS] + [f"limits.{d}" for d in names.dofs]
    for p in ssv.parameters:
        name, kind, attrs = p["name"], p["type_name"], dict(p["type_value"].parameter or {})
        where = f'{path}: <ssv:Parameter name="{name}">'
        section, _, key = name.partition(".")
        if section == "platform" and key in PLATFORM_KEYS:
            want, si = PLATFORM_KEYS[key]
        elif section == "limits" and key.split(".")[0] in names.dofs and (
                "." not in key or key.split(".", 1)[1] in ("lower", "upper")):
            want, si = "Real", names.units[key.split(".")[0]]
        else:
            raise ConfigError(f"{where}: unknown parameter (known: {', '.join(known)}, "
                              "limits.<dof>.lower/.upper)")
        if kind != want:
            raise ConfigError(f"{where}: expected ssv:{want}, got ssv:{kind}")
        text = attrs.get("value")
        if want == "String":
            value: Any = str(text)
            if key == "dofs":
                value = [d for d in re.split(r"[\s,]+", value) if d]
        elif want == "Integer":
            value = int(str(text))
        else:
            value = float(str(text))
            unit = attrs.get("unit")
            if unit and unit != si:
                if unit not in UNIT_SCALES or UNIT_SCALES[unit][0] != si:
                    same = [u for u, (s, _) in UNIT_SCALES.items() if s == si]
                    raise ConfigError(f"{where}: expected a unit of {si} ({', '.join(same)}),"
                                      f" got {unit!r}")
                value = value / UNIT_SCALES[unit][1]
        if section == "platform":
            platform[key] = value
        elif "." in key:
            dof, bound = key.split(".", 1)
            pairs.setdefault(dof, {})[bound] = value
        else:
            limits[key] = value
    for dof, bounds in pairs.items():
        if set(bounds) != {"lower", "upper"} or dof in limits:
            raise ConfigError(f'{path}: <ssv:Parameter name="limits.{dof}.lower"> and '
                              f'".upper": expected both (or limits.{dof} alone)')
        limits[dof] = [bounds["lower"], bounds["upper"]]
    return platform, limits


def ssp_mapping_data(path: str | Path, names: ContractNames, fmu: str | Path | None = None
                     ) -> dict[str, Any]:
    """A mapping's ``.ssm`` (and ``.ssv``) as the mapping TOML's tables (format in the
    module docstring); ``fmu``: the FMU the mapping is bound to (its declared units
    convert; else the ``.ssv``'s ``platform.fmu``, relative to the file)."""
    from pyssp_standard import SSM

    path = Path(path)
    ssm_path, ssv_path = path.with_suffix(".ssm"), path.with_suffix(".ssv")
    if not path.is_file():
        raise ConfigError(f"{path}: mapping file not found")
    if path.suffix == ".ssv" and not ssm_path.is_file():
        raise ConfigError(f"{path}: the mapping's names are in {ssm_path.name} beside it "
                          "(not found)")
    platform, limits = _ssv_values(ssv_path, names) if ssv_path.is_file() else ({}, {})
    if fmu is None and "fmu" in platform:
        fmu = ssv_path.parent / platform["fmu"]
    units = _target_units(Path(fmu)) if fmu is not None else None
    _schema_check(ssm_path, "ssm")
    tables: dict[str, dict[str, Any]] = {"inputs": {}, "outputs": {}, "limits": {}}
    actuators: dict[str, dict[int, tuple[str, float, float]]] = {}
    for entry in SSM(ssm_path).entries:
        kind = _kind_of(entry.source, names)
        if kind is None:
            raise ConfigError(
                f"{ssm_path}: {_entry_text(entry)}: unknown contract name {entry.source!r} "
                f"(known: {', '.join(names.inputs + names.outputs)}, "
                f"{', '.join(k + '_<i>' for k in names.actuator_kinds)}, limits.<dof>)")
        section, key, index = kind
        if units is not None and entry.target not in units[0]:
            raise ConfigError(f"{ssm_path}: {_entry_text(entry)}: the FMU has no variable "
                              f"{entry.target!r}")
        si = names.units[key]  # a limit: its DoF's; an actuator output: its kind's
        u_scale, u_offset = _conversion(entry, si, units, ssm_path)
        factor, offset = _transformation(entry, ssm_path)
        if factor * u_scale == 0:
            raise ConfigError(f"{ssm_path}: {_entry_text(entry)}: factor 0 (FMU value = "
                              "contract value * factor + offset needs a factor other than 0)")
        scale, shift = factor * u_scale, factor * u_offset + offset
        if section == "actuators":
            taken = actuators.setdefault(key, {})
            if index in taken:
                raise ConfigError(f"{ssm_path}: {_entry_text(entry)}: {entry.source} mapped "
                                  "twice")
            taken[index] = (entry.target, scale, shift)
            continue
        if key in tables[section]:
            raise ConfigError(f"{ssm_path}: {_entry_text(entry)}: {entry.source} mapped twice")
        field = "parameter" if section == "limits" else "name"
        tables[section][key] = {field: entry.target, "scale": scale, "offset": shift}
    n = platform.get("actuators", max((max(t) for t in actuators.values()), default=0))
    act_table = {}
    for kind, by_index in actuators.items():
        if max(by_index) > n:
            raise ConfigError(f'{ssm_path}: <ssm:MappingEntry source="{kind}_{max(by_index)}">:'
                              f" actuator {max(by_index)} of {n} (platform.actuators in "
                              f"{ssv_path.name})")
        conversions = {(s, o) for _, s, o in by_index.values()}
        if len(conversions) > 1:
            raise ConfigError(f"{ssm_path}: actuator outputs {kind}_<i>: one transformation "
                              f"for all of them, got {len(conversions)} different ones")
        pattern = _pattern(kind, {i: t for i, (t, _, _) in by_index.items()}, n, ssm_path)
        scale, shift = conversions.pop()
        act_table[kind] = {"name": pattern, "scale": scale, "offset": shift}
    if "dofs" not in platform:
        mapped = {k.removeprefix(names.cmd_prefix) for k in tables["inputs"]} | {
            k for k in tables["outputs"] if k in names.dofs}
        platform["dofs"] = [d for d in names.dofs if d in mapped]
        for d in platform["dofs"]:
            for need, table in ((d, "outputs"), (names.cmd_prefix + d, "inputs")):
                if need not in tables[table]:
                    raise ConfigError(f'{ssm_path}: DoF {d}: no <ssm:MappingEntry source='
                                      f'"{need}"> (a DoF the platform produces needs its '
                                      "command and its pose output)")
    platform.setdefault("actuators", n)
    for dof, limit in limits.items():
        if dof in tables["limits"]:
            raise ConfigError(f'{ssv_path}: <ssv:Parameter name="limits.{dof}">: also '
                              f'mapped to an FMU parameter in {ssm_path.name}')
        tables["limits"][dof] = limit
    data: dict[str, Any] = {"platform": platform}
    data.update({k: v for k, v in tables.items() if v})
    if act_table:
        data["actuators"] = act_table
    return data
