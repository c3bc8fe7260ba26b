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
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcatune.conventions import POSE
from mcatune.errors import ConfigError, FmuError, RunError
from mcatune.files import write_whole
from mcatune.fmu.mapping import CMD_PREFIX, CONTRACT_UNITS, model_description
from mcatune.fmu.units import UNIT_SCALES, UnitDefinition, fmu_unit_scale, unit_definitions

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


def words(name: str) -> list[str]:
    """Lower-case words of a variable name (split at _, ., [ ], digits and camelCase)."""
    spaced = re.sub(r"([a-z])([A-Z])", r"\1 \2", name)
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
    _unit_entry(entry, dof if dof in CONTRACT_UNITS else contract, var.unit, definitions)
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
        "",
        "[inputs]   # the commanded pose",
        *[e.toml() for e in inputs],
        "",
        "[outputs]   # the actual pose",
        *[e.toml() for e in outputs],
        "",
        "[actuators]   # per actuator i = 1..N; {i} is replaced by the number",
    ]
    for kind in ("l", "v", "limit_time"):
        if kind in acts:
            pattern, n, first = acts[kind]
            entry = Entry(kind, pattern)
            _unit_entry(entry, kind, first.unit, units)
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
    return "\n".join(lines) + "\n"


def write_mapping_template(fmu: str | Path, out: str | Path | None = None,
                           force: bool = False) -> Path:
    """Write the skeleton to ``out`` (default ``./<fmu stem>_mapping.toml``); an existing
    file is kept unless ``force``."""
    path = Path(out) if out else Path.cwd() / f"{Path(fmu).stem}_mapping.toml"
    if path.suffix != ".toml":
        raise ConfigError(f"--out {path}: a mapping is a .toml file")
    if path.exists() and not force:
        raise RunError(f"{path} exists; choose another --out or add --force to replace it")
    if not path.parent.is_dir():
        raise ConfigError(f"--out {path}: directory {path.parent} does not exist")
    text = mapping_template(fmu, path)
    write_whole(path, text, chosen_by="--out")
    return path
