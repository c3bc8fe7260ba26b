"""A platform mapping TOML skeleton for a vendor FMU (``mcatune inspect FMU --template``).

The FMU's inputs and outputs are matched to the platform contract
(:mod:`mcatune.fmu.mapping`) by the words in their names (surge, sway, heave, roll,
pitch, yaw; x, y, z), per-actuator outputs by a numbered name pattern (``leg3_len_mm`` ->
``leg{i}_len_mm``), units from the FMU's declared units (a unit the FMU defines in its
``UnitDefinitions`` gives the scale, e.g. 39.3701 for ``in``). What a name cannot settle is
left to a person as a ``CHECK`` comment: the axis when only a bare x/y/z matched (the
contract's X is sway, many vendors' x is surge), the sign (a description saying "down",
"left" or "backward" flips it, every other sign is the contract's), an undeclared unit,
an unmatched variable. The skeleton loads with :func:`~mcatune.fmu.mapping.load_mapping`.

The platform's limits, so that the workspace rule of a tune has something to measure
(:mod:`mcatune.fmu.workspace_sources`; a tune without any is refused): an output whose
name or description says limit, stroke or travel (``LimitActive``, ``stroke_exceeded``,
``motion_limit_active``) and that has no unit of a length, angle or time becomes
``[outputs] limit_flag``; a parameter that names a DoF and a limit (``SurgeLimit_mm``,
``RollLimit_deg``, "heave excursion limit") becomes a ``[limits]`` entry read from the
parameter (two, a lower and an upper one, become numbers from their start values); two
parameters of an actuator length, a minimum and a maximum (``ActuatorTravelMax_mm``,
"maximum actuator stroke"), become ``[platform] actuator_min_m``/``actuator_max_m`` when
the FMU has no ``l_min``/``l_max`` of its own. Names are split in any style
(:func:`words`); each proposal carries a CHECK comment saying what it was matched by.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcatune.conventions import POSE
from mcatune.errors import ConfigError, FmuError, RunError
from mcatune.files import write_whole
from mcatune.fmu.mapping import (
    CMD_PREFIX,
    CONTRACT_UNITS,
    mapping_from_dict,
    model_description,
)
from mcatune.fmu.units import (
    UNIT_SCALES,
    UnitDefinition,
    fmu_unit_scale,
    unit_definitions,
    unit_of,
)
from mcatune.fmu.workspace_sources import workspace_sources

AXIS_WORDS: dict[str, tuple[str, ...]] = {
    "x": ("sway", "lateral", "lat"),
    "y": ("surge", "longitudinal", "long", "fwd"),
    "z": ("heave", "vertical", "vert"),
    "roll": ("roll", "phi"),
    "pitch": ("pitch", "theta"),
    "yaw": ("yaw", "psi", "heading"),
}
"""Words that name each contract DoF in a vendor's variable names (besides x, y, z)."""

CONTRACT_MEANING: dict[str, str] = {
    "x": "X = sway, positive right", "y": "Y = surge, positive forward",
    "z": "Z = heave, positive up", "roll": "roll about Y (forward), right side down positive",
    "pitch": "pitch about X (right), nose up positive", "yaw": "yaw about Z (up), nose left "
    "positive",
}
"""The contract's axis and sign of each DoF (mcatune.conventions), for the comments."""

FLIP_WORDS: dict[str, tuple[str, ...]] = {
    "x": ("left",), "y": ("backward", "backwards", "rear"), "z": ("down", "downward"),
}
"""A description with one of these words says the vendor's sign is the contract's opposite."""

ACTUATOR_WORDS: dict[str, tuple[str, ...]] = {
    "l": ("len", "length", "l", "pos", "position", "stroke"),
    "v": ("vel", "velocity", "v", "speed"),
    "limit_time": ("endstop", "limit", "stop", "endstops"),
}
"""Words that name each per-actuator contract output."""

INPUT_WORDS = ("sp", "setpoint", "cmd", "command", "ref", "demand", "in", "target")
"""Words marking a setpoint (preferred for inputs when several match)."""

LIMIT_WORDS = ("limit", "limits", "stroke", "travel", "endstop", "endstops")
"""Words saying that a variable is about the platform's limits."""

FLAG_WORDS = ("active", "flag", "exceeded", "exceed", "reached", "hit", "on", "violated")
"""Words preferring an output as the limit flag when several say limit."""

BOUND_WORDS = LIMIT_WORDS + ("max", "maximum", "min", "minimum", "excursion", "range")
"""Words saying that a parameter is a bound (with a DoF's word: a pose limit)."""

LOWER_WORDS = ("min", "minimum", "lower", "lo", "negative", "shortest")
UPPER_WORDS = ("max", "maximum", "upper", "hi", "positive", "longest")
"""Words telling a lower bound from an upper one (neither: a symmetric limit, +-)."""

ACTUATOR_NOUNS = ("actuator", "actuators", "jack", "jacks", "leg", "legs", "cylinder", "ram",
                  "stroke", "travel", "length", "len")
"""Words saying that a bound is an actuator's (a length), not a DoF's."""

FLAT_UNITS = ("", "1", "-", "bool", "boolean")
"""Units a 0/1 flag may carry."""

NAME_UNITS = {"mm": "mm", "cm": "cm", "m": "m", "deg": "deg", "rad": "rad"}
"""A unit the name ends with (``SurgeLimit_mm``), when the FMU declares none."""


def words(name: str) -> list[str]:
    """Lower-case words of a variable name (split at _, ., [ ], digits, camelCase and the
    end of a capitalised acronym: ``XLimitMM`` -> x, limit, mm)."""
    spaced = re.sub(r"([A-Z]+)([A-Z][a-z])", r"\1 \2", name)
    spaced = re.sub(r"([a-z])([A-Z])", r"\1 \2", spaced)
    return [w.lower() for w in re.split(r"[^A-Za-z]+", spaced) if w]


@dataclass
class Entry:
    """One contract variable's line in the skeleton."""

    contract: str
    fmu_name: str | None
    unit: str | None = None  # the mapping's unit (implies the scale)
    scale: float | None = None  # an explicit scale (a flipped sign)
    checks: list[str] = field(default_factory=list)

    def toml(self) -> str:
        if self.fmu_name is None:
            return f"# {self.contract} = \"?\"   # CHECK: " + "; ".join(self.checks)
        parts = [f'name = "{self.fmu_name}"']
        if self.scale is not None:
            parts.append(f"scale = {self.scale!r}")
        elif self.unit:
            parts.append(f'unit = "{self.unit}"')
        value = "{ " + ", ".join(parts) + " }" if len(parts) > 1 else f'"{self.fmu_name}"'
        note = f"   # {'; '.join(self.checks)}" if self.checks else ""
        return f"{self.contract} = {value}{note}"


def _unit_entry(entry: Entry, kind: str, fmu_unit: str | None,
                definitions: dict[str, UnitDefinition]) -> None:
    """Set the entry's unit (or scale) from the FMU's declared unit, read through the FMU's
    own ``UnitDefinitions`` when it defines it, or a CHECK where it cannot."""
    si = CONTRACT_UNITS[kind]
    known = fmu_unit_scale(fmu_unit, si, definitions)
    if not fmu_unit:
        entry.checks.append(f"CHECK unit: the FMU declares none (contract: {si})")
    elif known is None or isinstance(known, str):
        entry.checks.append(f"CHECK unit: the FMU's {fmu_unit!r} is not a unit mcatune "
                            f"converts to {si}; give scale = FMU value per {si}")
    elif fmu_unit in UNIT_SCALES and math.isclose(known[0], UNIT_SCALES[fmu_unit][1],
                                                  rel_tol=1e-9):
        if fmu_unit != si:
            entry.unit = fmu_unit
    else:
        entry.scale = float(f"{known[0]:.12g}")
        entry.checks.append(f"scale from the FMU's UnitDefinitions: {known[1]}")


def _match_dof(dof: str, variables: list[Any], prefer: tuple[str, ...]) -> tuple[Any, list]:
    """The variable naming ``dof`` (a word of AXIS_WORDS first, else a bare x/y/z), and
    the other candidates."""
    strong = [v for v in variables if set(words(v.name)) & set(AXIS_WORDS[dof])]
    weak = [] if strong or dof not in ("x", "y", "z") else \
        [v for v in variables if dof in words(v.name)]
    found = strong or weak
    found.sort(key=lambda v: not (set(words(v.name)) & set(prefer)))
    return (found[0], found[1:]) if found else (None, [])


def _dof_entry(contract: str, dof: str, variables: list[Any], prefer: tuple[str, ...],
               what: str, definitions: dict[str, UnitDefinition]) -> Entry:
    var, others = _match_dof(dof, variables, prefer)
    if var is None:
        return Entry(contract, None, checks=[f"no {what} of the FMU names {dof} "
                                             f"({CONTRACT_MEANING[dof]}); give its name, or "
                                             "leave it out if the platform does not move "
                                             "in it"])
    entry = Entry(contract, var.name)
    _unit_entry(entry, dof if dof in CONTRACT_UNITS else contract, unit_of(var), definitions)
    strong = set(words(var.name)) & set(AXIS_WORDS[dof])
    if not strong:
        entry.checks.append(f"CHECK axis: matched by a bare '{dof}'; contract "
                            f"{CONTRACT_MEANING[dof]} (a vendor's x is often surge)")
    desc = (var.description or "").lower()
    flip = [w for w in FLIP_WORDS.get(dof, ()) if re.search(rf"\b{w}\b", desc)]
    if flip:
        base = entry.scale if entry.scale is not None else \
            UNIT_SCALES[entry.unit][1] if entry.unit else 1.0
        entry.scale = -abs(base)
        entry.checks.append(f"CHECK sign: its description says '{flip[0]}' (contract "
                            f"{CONTRACT_MEANING[dof]})")
    else:
        entry.checks.append(f"CHECK sign: contract {CONTRACT_MEANING[dof]}")
    if others:
        entry.checks.append("also matched: " + ", ".join(v.name for v in others))
    return entry


def _actuator_groups(outputs: list[Any]) -> dict[str, tuple[str, int, Any]]:
    """Per actuator kind: (name pattern with {i}, count, the variable of actuator 1)."""
    groups: dict[tuple[str, str], dict[int, Any]] = {}
    for v in outputs:
        m = re.fullmatch(r"(.*?\D)?(\d+)(\D.*)?", v.name)
        if not m:
            continue
        key = (m.group(1) or "", m.group(3) or "")
        groups.setdefault(key, {})[int(m.group(2))] = v
    out: dict[str, tuple[str, int, Any]] = {}
    for (pre, post), by_index in groups.items():
        n = 0
        while n + 1 in by_index:
            n += 1
        if n < 2:
            continue
        ws = set(words(f"{pre} {post}"))
        for kind, kind_words in ACTUATOR_WORDS.items():
            if ws & set(kind_words) and kind not in out:
                out[kind] = (f"{pre}{{i}}{post}", n, by_index[1])
                break
    return out


def _text_words(v: Any) -> tuple[set[str], set[str]]:
    """(words of the variable's name, words of its name and description)."""
    name = set(words(v.name))
    return name, name | set(words(v.description or ""))


def _limit_flag(outputs: list[Any], used: set[str]) -> Entry | None:
    """The output that looks like a 0/1 "at a limit" flag: it says limit, stroke or travel
    (in its name first, else its description) and has no unit of a quantity."""
    found = []
    for v in outputs:
        if v.name in used or (unit_of(v) or "").strip().lower() not in FLAT_UNITS:
            continue
        name, every = _text_words(v)
        if every & set(LIMIT_WORDS):
            found.append((not name & set(LIMIT_WORDS), not every & set(FLAG_WORDS), v))
    if not found:
        return None
    found.sort(key=lambda f: (f[0], f[1]))
    by_name, _, best = found[0]
    how = "its description" if by_name else "its name"
    entry = Entry("limit_flag", best.name,
                  checks=[f"CHECK: a 0/1 output, 1 while the platform is at a limit "
                          f"(matched by {how})"])
    if len(found) > 1:
        entry.checks.append("also matched: " + ", ".join(f[2].name for f in found[1:]))
    return entry


def _non_real_flags(md: Any) -> str:
    """A note naming the outputs that say limit but are not Real (a Boolean or Integer
    flag: the platform binding reads Real outputs only), or ""."""
    others = [f"{v.name} ({v.type})" for v in md.modelVariables
              if v.causality == "output" and v.type != "Real"
              and _text_words(v)[1] & set(LIMIT_WORDS)]
    return ("; CHECK: " + ", ".join(others) + " says limit but is not Real (mcatune reads "
            "Real outputs only: give the FMU a Real copy, or use [limits])") if others else ""


def _bound_unit(v: Any, si: str, definitions: dict[str, UnitDefinition]
                ) -> tuple[float, str | None, list[str]] | None:
    """(FMU value per SI value, the unit's name when a mapping may say ``unit =`` it, CHECK
    notes) of a bound parameter, from its declared unit, else the unit its name ends with
    (``_mm``); None when neither measures ``si``."""
    notes: list[str] = []
    unit = unit_of(v)
    if not unit:
        last = words(v.name)[-1:]
        unit = NAME_UNITS.get(last[0]) if last else None
        if unit:
            notes.append(f"CHECK unit: the FMU declares none, {unit} from its name")
    known = fmu_unit_scale(unit, si, definitions)
    if not isinstance(known, tuple):
        return None
    plain = unit if unit in UNIT_SCALES and UNIT_SCALES[unit][0] == si and math.isclose(
        UNIT_SCALES[unit][1], known[0], rel_tol=1e-9) else None
    return known[0], plain, notes


def _start_si(v: Any, scale: float) -> float | None:
    """A parameter's start value in SI, None without a finite one."""
    try:
        value = float(v.start) / scale
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _limit_value(v: Any, scale: float, plain: str | None) -> str:
    """A ``[limits]`` entry reading the parameter ``v``: its unit named, or its scale."""
    parts = [f'parameter = "{v.name}"']
    if plain is None:
        parts.append(f"scale = {float(f'{scale:.12g}')!r}")
    elif plain not in ("m", "rad"):
        parts.append(f'unit = "{plain}"')
    return "{ " + ", ".join(parts) + " }"


def _pose_limit_lines(params: list[Any], dofs: list[str], outputs: dict[str, Entry],
                      definitions: dict[str, UnitDefinition]) -> list[str]:
    """``[limits]`` lines: per produced DoF the parameters naming it and a bound, in a unit
    of the DoF (module docstring)."""
    lines = []
    actuator_words = set(ACTUATOR_NOUNS) - set(LIMIT_WORDS) - {"length", "len"}
    for dof in dofs:
        si = CONTRACT_UNITS[dof]
        found: list[tuple[bool, str, Any, tuple[float, str | None, list[str]]]] = []
        for v in params:
            name, every = _text_words(v)
            strong = bool(every & set(AXIS_WORDS[dof]))
            weak = dof in ("x", "y", "z") and dof in name
            others = [d for d in POSE if d != dof and every & set(AXIS_WORDS[d])]
            if not (strong or weak) or others or not every & set(BOUND_WORDS) \
                    or every & actuator_words:
                continue
            unit = _bound_unit(v, si, definitions)
            if unit is None:
                continue
            side = "lower" if every & set(LOWER_WORDS) else \
                "upper" if every & set(UPPER_WORDS) else "both"
            found.append((not strong, side, v, unit))
        if not found:
            continue
        found.sort(key=lambda f: f[0])
        weak_note = [] if not found[0][0] else \
            [f"CHECK axis: matched by a bare '{dof}' ({CONTRACT_MEANING[dof]})"]
        sides = {side: (v, unit) for _, side, v, unit in reversed(found)}
        flipped = outputs[dof].scale is not None and outputs[dof].scale < 0
        lo_hi = None
        if "lower" in sides and "upper" in sides and "both" not in sides:
            (lv, (ls, _, ln)), (uv, (us, _, un)) = sides["lower"], sides["upper"]
            lo, hi = _start_si(lv, ls), _start_si(uv, us)
            if lo is not None and hi is not None and lo and hi:
                lo_hi = (-abs(hi), abs(lo)) if flipped else (-abs(lo), abs(hi))
                notes = weak_note + ln + un + [
                    f"CHECK: from the start values of {lv.name} and {uv.name}"
                    + (" (the DoF's sign is flipped)" if flipped else "")
                    + "; the run uses these numbers, not the parameters"]
                lines.append(f"{dof} = [{lo_hi[0]:.6g}, {lo_hi[1]:.6g}]   # "
                             + "; ".join(notes))
        if lo_hi is None:
            side = "both" if "both" in sides else "upper" if "upper" in sides else "lower"
            v, (scale, plain, notes) = sides[side]
            what = "+- this parameter" if side == "both" else \
                f"+- this parameter (it reads as the {side} limit only)"
            lines.append(f"{dof} = {_limit_value(v, scale, plain)}   # "
                         + "; ".join(weak_note + notes + [f"CHECK: {what}"]))
    return lines


def _actuator_range_lines(params: list[Any], names: set[str],
                          definitions: dict[str, UnitDefinition]) -> list[str]:
    """``[platform] actuator_min_m/actuator_max_m`` from two parameters of an actuator's
    length, a minimum and a maximum (module docstring); none when the FMU has ``l_min``
    and ``l_max`` (read by the binding itself)."""
    if {"l_min", "l_max"} <= names:
        return []
    sides: dict[str, tuple[bool, Any, float, list[str]]] = {}
    for v in params:
        name, every = _text_words(v)
        if not every & set(ACTUATOR_NOUNS) or any(every & set(AXIS_WORDS[d]) for d in POSE):
            continue
        lower, upper = every & set(LOWER_WORDS), every & set(UPPER_WORDS)
        if bool(lower) == bool(upper):
            continue
        unit = _bound_unit(v, "m", definitions)
        value = _start_si(v, unit[0]) if unit else None
        if unit is None or value is None:
            continue
        side = "min" if lower else "max"
        by_name = bool(name & set(ACTUATOR_NOUNS) and name & (lower | upper))
        if side not in sides or (by_name and not sides[side][0]):
            sides[side] = (by_name, v, value, unit[2])
    if set(sides) != {"min", "max"} or not sides["min"][2] < sides["max"][2]:
        return []
    return [f"actuator_{side}_m = {sides[side][2]:.6g}   # "
            + "; ".join(sides[side][3] + [f"CHECK: the start value of {sides[side][1].name} "
                                          f"({sides[side][1].description or 'no description'})"
                                          "; the same reference as the length outputs?"])
            for side in ("min", "max")]


def _rule_lines(text: str, source: str, md: Any) -> list[str]:
    """The skeleton's last comment: what a tune's workspace rule would measure under it
    (:mod:`mcatune.fmu.workspace_sources`), or that the tune would be refused."""
    try:
        mapping = mapping_from_dict(tomllib.loads(text), source)
    except (ConfigError, tomllib.TOMLDecodeError) as exc:
        return [f"# CHECK: the skeleton does not load yet ({exc})"]
    found = workspace_sources(md, mapping)
    if found.checkable:
        return ["# " + line[2:] for line in found.lines()]
    return ["# CHECK workspace: a tune's workspace rule would have nothing to measure "
            "under this mapping and will be refused:",
            "#   " + found.missing()]


def mapping_template(fmu: str | Path, out: Path | None = None) -> str:
    """The mapping TOML skeleton of the FMU at ``fmu`` (``out``: where it will be
    written, for the relative ``fmu`` path)."""
    path = Path(fmu)
    if not path.is_file():
        raise FmuError(f"FMU not found: {path}")
    md = model_description(path)
    ins = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    outs = [v for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    acts = _actuator_groups(outs)
    in_acts = {v.name for v in outs for pattern, n, _ in acts.values()
               if v.name in {pattern.format(i=i) for i in range(1, n + 1)}}
    pose_outs = [v for v in outs if v.name not in in_acts]
    units = unit_definitions(md)
    inputs = [_dof_entry(CMD_PREFIX + d, d, ins, INPUT_WORDS, "input", units) for d in POSE]
    outputs = [_dof_entry(d, d, pose_outs, ("fb", "feedback", "act", "actual", "out"),
                          "output", units) for d in POSE]
    dofs = [d for d, i, o in zip(POSE, inputs, outputs, strict=True)
            if i.fmu_name and o.fmu_name]
    counts = {n for _, n, _ in acts.values()}
    n_act = max(counts) if counts else 0
    params = [v for v in md.modelVariables if v.type == "Real"
              and v.causality in ("parameter", "calculatedParameter")]
    used = in_acts | {e.fmu_name for e in outputs if e.fmu_name}
    flag = _limit_flag(pose_outs, used)
    limits = _pose_limit_lines(params, dofs, dict(zip(POSE, outputs, strict=True)), units)
    stroke = _actuator_range_lines(params, {v.name for v in md.modelVariables}, units) \
        if "l" in acts else []
    rel = os.path.relpath(path.resolve(), (out or Path.cwd()).resolve().parent)
    lines = [
        f"# Platform mapping of {path.name} onto mcatune's platform contract, generated by",
        "# `mcatune inspect --template`: a skeleton. Go through every CHECK, then run",
        f"# `mcatune inspect {path.name} --mapping <this file>` until it fulfils the contract.",
        "# Each entry: FMU value = contract value * scale + offset ('unit' implies the scale,",
        "# e.g. mm -> 1000). Contract axes: X right (sway), Y forward (surge), Z up (heave);",
        "# roll about Y, pitch about X, yaw about Z; SI units (m, rad, m/s, s).",
        "",
        "[platform]",
        f'name = "{md.modelName}"',
        f'fmu = "{rel}"',
        f"actuators = {n_act}" + ("" if len(counts) <= 1 else
                                  "   # CHECK: the actuator outputs differ in count"),
        "dofs = [" + ", ".join(f'"{d}"' for d in dofs) + "]   # CHECK: the DoFs the "
        "platform moves in (matched inputs and outputs)",
        *stroke,
        "",
        "[inputs]   # the commanded pose",
        *[e.toml() for e in inputs],
        "",
        "[outputs]   # the actual pose",
        *[e.toml() for e in outputs],
        flag.toml() if flag else '# limit_flag = "?"   # no output says limit, stroke or '
        "travel without a unit; optional (0/1, 1 at a limit)" + _non_real_flags(md),
        "",
        *(["[limits]   # pose limits relative to neutral (m, rad), for the workspace rule",
           *limits, ""] if limits else
          ["# [limits]   # no parameter names a DoF and a limit; optional: x = 0.25 (m) or "
           "{ parameter = ..., unit = ... }", ""]),
        "[actuators]   # per actuator i = 1..N; {i} is replaced by the number",
    ]
    for kind in ("l", "v", "limit_time"):
        if kind in acts:
            pattern, n, first = acts[kind]
            entry = Entry(kind, pattern)
            _unit_entry(entry, kind, unit_of(first), units)
            if n != n_act:
                entry.checks.append(f"CHECK: {n} of these, {n_act} actuators")
            lines.append(entry.toml())
        else:
            what = {"l": "length (m)", "v": "velocity (m/s)",
                    "limit_time": "time at a stroke end (s)"}[kind]
            lines.append(f'# {kind} = "?"   # no numbered output looks like an actuator '
                         f"{what}; optional")
    unmatched = sorted({v.name for v in ins} - {e.fmu_name for e in inputs})
    if unmatched:
        lines += ["", "# Inputs not mapped (CHECK: held at their start values): "
                  + ", ".join(unmatched)]
    text = "\n".join(lines) + "\n"
    return text + "\n" + "\n".join(_rule_lines(text, str(out or path), path)) + "\n"


def write_mapping_template(fmu: str | Path, out: str | Path | None = None,
                           force: bool = False) -> Path:
    """Write the skeleton to ``out`` (default ``<fmu stem>_mapping.toml`` beside the FMU,
    where a config's ``[platform] mapping`` finds it next to its FMU; never the current
    folder unasked); an existing file is kept unless ``force``."""
    path = Path(out) if out else Path(fmu).resolve().parent / f"{Path(fmu).stem}_mapping.toml"
    if path.suffix != ".toml":
        raise ConfigError(f"--out {path}: a mapping is a .toml file")
    if path.exists() and not force:
        raise RunError(f"{path} exists; choose another --out or add --force to replace it")
    if not path.parent.is_dir():
        raise ConfigError(f"--out {path}: directory {path.parent} does not exist")
    text = mapping_template(fmu, path)
    write_whole(path, text, chosen_by="--out")
    return path
