"""A tuned run as an SSP 1.0 package (System Structure and Parameterization, the FMI
ecosystem's format for a system of FMUs): what ``mcatune export RUN --format ssp`` writes.

The package (a zip, ``.ssp``) holds:

- ``resources/<washout>.fmu`` and ``resources/<platform>.fmu``: the run's FMUs, unchanged;
- ``resources/washout.ssv``: the tuned set (every tunable value, with its unit) and the run's
  RK4 sub-step ``solver_step_s``; ``resources/platform.ssv``: the run's ``[platform]
  parameters`` and sub-step (only when there are any);
- ``SystemStructure.ssd``: the two components, their connectors (with units) and the
  wiring mcatune's master uses: washout pose output ``d`` -> the platform's commanded input
  of ``d`` for each DoF the platform is commanded in. Under a vendor mapping each
  connection carries the mapping's ``ssc:LinearTransformation`` (factor = scale, offset)
  with ``suppressUnitConversion="true"``: the transformation *is* the unit conversion
  (SSP 1.0 would otherwise convert units as well, and convert twice). A
  ``ssd:DefaultExperiment`` gives the (first tuning) trace's duration as the run prepared
  it and, in the Open Simulation Platform annotation libcosim reads, its step as the fixed
  step.

The washout's inputs (the vehicle's specific force and angular rate) are left open: the
simulator (or a test's master) feeds them; unfed, their start values are rest. A packaged
FMU whose sha256 is not the run summary's (rebuilt since) is packaged with a warning.
Every XML file is checked against the SSP 1.0 schemas that pyssp-standard ships
(xmlschema) before anything is written; the ``.ssv`` is made by pyssp-standard. The
``.ssd`` is written with lxml because pyssp-standard 0.9.1's ``Connection`` writes
neither a ``LinearTransformation`` nor ``suppressUnitConversion`` (its ``as_element``
keeps only the four connection names).
"""

from __future__ import annotations

import io
import math
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcatune.conventions import POSE
from mcatune.delivery.parameter_sets import ParameterSet
from mcatune.errors import ConfigError, ExportError
from mcatune.files import write_whole
from mcatune.fmu.mapping import CMD_PREFIX, PlatformMapping, identity_mapping, load_mapping
from mcatune.fmu.ssp_mapping import ssp_schema
from mcatune.fmu.units import UNIT_SCALES, unit_definitions, unit_of
from mcatune.runs.run import Run
from mcatune.runs.tune import prepare
from mcatune.tuning.durable import sha256_of
from mcatune.version import __version__

SSD_NAME = "SystemStructure.ssd"
WASHOUT = "washout"
PLATFORM = "platform"
WASHOUT_SSV = "resources/washout.ssv"
PLATFORM_SSV = "resources/platform.ssv"
OSP_NAMESPACE = "http://opensimulationplatform.com/SSP/OSPAnnotations"
"""The Open Simulation Platform's annotation namespace (libcosim reads the fixed step
from ``osp:Algorithm/osp:FixedStepAlgorithm baseStepSize`` in the default experiment)."""

_SI_EXPONENTS: dict[str, dict[str, int]] = {
    "m": {"m": 1}, "rad": {"rad": 1}, "s": {"s": 1}, "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2}, "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2},
    "1/s": {"s": -1},
}
"""Units our FMUs name without defining them, as SI base-unit exponents (factor 1)."""


@dataclass(frozen=True)
class Link:
    """One connection: washout output -> platform input, ``end = factor * start + offset``."""

    start: str
    end: str
    factor: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class SspSystem:
    """What the package describes, gathered from a run (:func:`ssp_system`)."""

    washout_fmu: Path
    platform_fmu: Path
    mapping: PlatformMapping
    links: tuple[Link, ...]
    washout_values: dict[str, float]
    platform_values: dict[str, float]
    step_s: float
    stop_time_s: float
    name: str


def _model_description(fmu: Path) -> Any:
    import fmpy

    return fmpy.read_model_description(str(fmu))


def _warn_if_changed(pset: ParameterSet, setup: Any) -> None:
    """A packaged FMU other than the one the run was tuned with (its sha256 in the run's
    summary) may not reproduce the run: say so (the package is still written)."""
    summary = Run.open(pset.run_dir).summary if pset.run_dir is not None else None
    if summary is None:
        return
    for what, path, recorded in (("washout", setup.washout_fmu, summary.sha256.washout_fmu),
                                 ("platform", setup.platform_fmu,
                                  summary.sha256.platform_fmu)):
        if sha256_of(path) != recorded:
            warnings.warn(f"{path} is not the {what} FMU the run was tuned with (sha256 "
                          "differs: rebuilt since?); the package holds the current one and "
                          "may not reproduce the run's fitness", stacklevel=3)


def ssp_system(pset: ParameterSet) -> SspSystem:
    """The tuned system of a run's parameter set: its FMUs, the mapping's wiring, the
    tuned values and the run's sub-steps and platform parameters, the first tuning
    trace's step and duration. Only a run has a platform: a file or the defaults are
    refused in one line."""
    if pset.config is None:
        raise ConfigError(f"--format ssp needs a run directory (the platform, its mapping "
                          f"and the trace come from the run's config), got {pset.source}")
    setup, _ = prepare(pset.config)
    _warn_if_changed(pset, setup)
    mapping = (load_mapping(setup.platform_mapping, setup.platform_fmu)
               if setup.platform_mapping is not None
               else identity_mapping(setup.platform_fmu))
    links = tuple(Link(d, var.name, float(var.scale), float(var.offset))
                  for d in POSE if (var := mapping.inputs.get(CMD_PREFIX + d)) is not None)
    washout_values = {**dict(setup.fixed_parameters), **pset.values}
    washout_vars = {v.name for v in _model_description(setup.washout_fmu).modelVariables}
    if setup.washout_solver_step_s and "solver_step_s" in washout_vars:
        washout_values["solver_step_s"] = float(setup.washout_solver_step_s)
    platform_values = dict(setup.platform_parameters)
    platform_vars = {v.name for v in _model_description(setup.platform_fmu).modelVariables}
    if setup.platform_solver_step_s and "solver_step_s" in platform_vars:
        platform_values["solver_step_s"] = float(setup.platform_solver_step_s)
    trace = setup.traces[0].load()
    stop = float(trace.time_s[-1] - trace.time_s[0])
    return SspSystem(setup.washout_fmu, setup.platform_fmu, mapping, links, washout_values,
                     platform_values, float(trace.dt_s), stop, pset.label)


# ------------------------------------------------------------------------------ XML

def _ns(prefix: str) -> str:
    from pyssp_standard.standard import ModelicaStandard

    return ModelicaStandard.namespaces[prefix]


def _q(prefix: str, tag: str) -> str:
    return f"{{{_ns(prefix)}}}{tag}"


def _number(value: float) -> str:
    """A double as the shortest text that reads back exactly."""
    return repr(float(value))


def base_unit(unit: str, definitions: dict[str, Any]) -> dict[str, str] | None:
    """An SSP ``ssc:BaseUnit``'s attributes for ``unit`` (SI value = factor * value +
    offset): the FMU's own definition, else :data:`UNIT_SCALES` and the SI units our FMUs
    name; None for a unit neither knows (its connector then has no unit)."""
    if unit in definitions:
        d = definitions[unit]
        attrs = {b: str(e) for b, e in d.exponents}
        return {**attrs, "factor": _number(d.factor), "offset": _number(d.offset)}
    if unit in _SI_EXPONENTS:
        return {b: str(e) for b, e in _SI_EXPONENTS[unit].items()}
    if unit in UNIT_SCALES:
        si, per_si = UNIT_SCALES[unit]
        return {**{b: str(e) for b, e in _SI_EXPONENTS[si].items()},
                "factor": _number(1.0 / per_si)}
    return None


def _connectors(parent: Any, variables: list[Any], units: dict[str, dict[str, str]]) -> None:
    from lxml import etree

    box = etree.SubElement(parent, _q("ssd", "Connectors"))
    for v in variables:
        c = etree.SubElement(box, _q("ssd", "Connector"), name=v.name, kind=v.causality)
        real = etree.SubElement(c, _q("ssc", "Real"))
        if (u := unit_of(v)) and u in units:
            real.set("unit", u)


def ssd_bytes(system: SspSystem, washout_source: str, platform_source: str) -> bytes:
    """``SystemStructure.ssd`` of ``system`` (format in the module docstring)."""
    from lxml import etree

    wmd, pmd = _model_description(system.washout_fmu), _model_description(system.platform_fmu)
    units: dict[str, dict[str, str]] = {}
    for md in (wmd, pmd):
        defined = unit_definitions(md)
        for v in md.modelVariables:
            if (u := unit_of(v)) and u not in units and (b := base_unit(u, defined)):
                units[u] = b
    root = etree.Element(_q("ssd", "SystemStructureDescription"),
                         # osp declared here: libcosim reads any attribute of
                         # osp:Algorithm (xmlns:osp too) as an unknown algorithm
                         nsmap={"ssd": _ns("ssd"), "ssc": _ns("ssc"), "osp": OSP_NAMESPACE},
                         version="1.0", name=system.name,
                         generationTool=f"mcatune {__version__}")
    sys_el = etree.SubElement(root, _q("ssd", "System"), name="tuned_motion_system",
                              description="washout (tuned) driving the motion platform")
    elements = etree.SubElement(sys_el, _q("ssd", "Elements"))
    linked_in = {link.end for link in system.links}
    recorded = {v.name for _, v in system.mapping.mapped_outputs()}
    for name, source, md, keep, ssv in (
            (WASHOUT, washout_source, wmd,
             lambda v: v.causality in ("input", "output"), WASHOUT_SSV),
            (PLATFORM, platform_source, pmd,
             lambda v: (v.causality == "input" and v.name in linked_in)
             or (v.causality == "output" and v.name in recorded),
             PLATFORM_SSV if system.platform_values else None)):
        comp = etree.SubElement(elements, _q("ssd", "Component"), name=name,
                                type="application/x-fmu-sharedlibrary", source=source)
        _connectors(comp, [v for v in md.modelVariables if keep(v)], units)
        if ssv is not None:
            binds = etree.SubElement(comp, _q("ssd", "ParameterBindings"))
            etree.SubElement(binds, _q("ssd", "ParameterBinding"), source=ssv)
    conns = etree.SubElement(sys_el, _q("ssd", "Connections"))
    for link in system.links:
        c = etree.SubElement(conns, _q("ssd", "Connection"), startElement=WASHOUT,
                             startConnector=link.start, endElement=PLATFORM,
                             endConnector=link.end)
        if link.factor != 1.0 or link.offset != 0.0:
            c.set("suppressUnitConversion", "true")
            etree.SubElement(c, _q("ssc", "LinearTransformation"),
                             factor=_number(link.factor), offset=_number(link.offset))
    if units:  # the schema's order: System, Units, DefaultExperiment
        box = etree.SubElement(root, _q("ssd", "Units"))
        for name, attrs in sorted(units.items()):
            u = etree.SubElement(box, _q("ssc", "Unit"), name=name)
            etree.SubElement(u, _q("ssc", "BaseUnit"), **attrs)
    exp = etree.SubElement(root, _q("ssd", "DefaultExperiment"), startTime="0.0",
                           stopTime=_number(system.stop_time_s))
    notes = etree.SubElement(exp, _q("ssd", "Annotations"))
    note = etree.SubElement(notes, _q("ssc", "Annotation"), type="com.opensimulationplatform")
    algo = etree.SubElement(note, f"{{{OSP_NAMESPACE}}}Algorithm")
    etree.SubElement(algo, f"{{{OSP_NAMESPACE}}}FixedStepAlgorithm",
                     baseStepSize=_number(system.step_s))
    return etree.tostring(root, pretty_print=True, xml_declaration=True, encoding="UTF-8")


def ssv_bytes(name: str, values: dict[str, float], md: Any) -> bytes:
    """A ``.ssv`` parameter set of ``values`` (each with the unit ``md`` declares), made by
    pyssp-standard's ``SSVElem``."""
    from lxml import etree
    from pyssp_standard.parameter_types import ParameterType
    from pyssp_standard.ssv import Parameter, SSVElem
    from pyssp_standard.unit import BaseUnit, Unit

    declared = {v.name: v for v in md.modelVariables}
    defined = unit_definitions(md)
    ssv = SSVElem(name=name, version="1.0")
    ssv.top_level_metadata.update({"generationTool": f"mcatune {__version__}"})
    for pname, value in values.items():
        if not math.isfinite(value):
            raise ExportError(f"{name}: parameter {pname} = {value!r} is not finite")
        unit = getattr(declared.get(pname), "unit", None)
        attrs = {"value": _number(value)}
        if unit and (b := base_unit(unit, defined)) is not None:
            attrs["unit"] = unit
            if unit not in ssv.units:
                ssv.units.add_unit(Unit(unit, base_unit=BaseUnit(
                    {k: (float(v) if k in ("factor", "offset") else int(v))
                     for k, v in b.items()})))
        typed = ParameterType("Real", attrs)
        # pyssp-standard 0.9.1 writes unit=None as an attribute (lxml refuses): drop it
        typed.parameter = {k: v for k, v in typed.parameter.items() if v is not None}
        ssv.parameters.append(Parameter(name=pname, type_name="Real", type_value=typed))
    return etree.tostring(ssv.to_xml(), pretty_print=True, xml_declaration=True,
                          encoding="UTF-8")


SCHEMA_KEYS = {".ssd": "ssd", ".ssv": "ssv", ".ssm": "ssm"}
"""File suffix -> pyssp-standard's schema key (SSP 1.0)."""


def schema_problems(name: str, data: bytes) -> list[str]:
    """Every way ``data`` (a ``.ssd``, ``.ssv`` or ``.ssm``) breaks the SSP 1.0 schema
    pyssp-standard ships; empty when it is valid."""
    schema = ssp_schema(SCHEMA_KEYS[Path(name).suffix])
    return [f"{name}: {e.reason} (at {e.path})" for e in schema.iter_errors(io.BytesIO(data))]


def ssp_bytes(system: SspSystem) -> bytes:
    """The SSP package of ``system`` as zip bytes; every XML file checked against the
    schema first (an :class:`ExportError` naming the file and the first problem)."""
    washout_src = f"resources/{system.washout_fmu.name}"
    platform_src = f"resources/{system.platform_fmu.name}"
    if washout_src == platform_src:
        platform_src = f"resources/platform_{system.platform_fmu.name}"
    files: dict[str, bytes] = {
        SSD_NAME: ssd_bytes(system, washout_src, platform_src),
        WASHOUT_SSV: ssv_bytes(f"{system.name} (washout)", system.washout_values,
                               _model_description(system.washout_fmu)),
    }
    if system.platform_values:
        files[PLATFORM_SSV] = ssv_bytes(f"{system.name} (platform)", system.platform_values,
                                        _model_description(system.platform_fmu))
    for name, data in files.items():
        problems = schema_problems(name, data)
        if problems:
            raise ExportError(f"the SSP package fails the SSP 1.0 schema: {problems[0]}")
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
        zf.write(system.washout_fmu, washout_src)
        zf.write(system.platform_fmu, platform_src)
    return buf.getvalue()


def write_ssp(pset: ParameterSet, out: Path) -> Path:
    """Write the run's tuned system as the SSP package ``out`` (whole, or not at all)."""
    write_whole(out, ssp_bytes(ssp_system(pset)), chosen_by="--out")
    return out
