"""How a recorded file maps to our channels: :class:`ImportSpec`, read from a mapping TOML
or given by a reader's preset, and :class:`RawTable`, a file as a reader read it.

A recorded file names its channels its own way, in its own units and axes. An
:class:`ImportSpec` says, for each of our channels, which column holds it, in which unit
and with which sign; which axis system the columns use; and whether the accelerations
include gravity. It comes from a small TOML file (docs/traces.md)::

    [source]
    format = "csv"          # csv | jsbsim | xplane | native
    axes = "iso8855"        # ours | iso8855 | aerospace | sae-j670 | ["forward", "left", "up"]
    gravity = "included"    # included: specific force (accelerometer); excluded: kinematic

    [columns]               # components along the SOURCE's x, y, z axes
    time = { column = "t", unit = "s" }
    f_x = { column = "ax", unit = "g" }
    ...
    w_z = { column = "r", unit = "deg/s", scale = -1 }

or from a reader's preset (:mod:`mcatune.signals.readers`: JSBSim CSV, X-Plane Data.txt),
which a TOML may override column by column. The readers and
:mod:`mcatune.signals.importers` (the conversion) import this module; it imports neither.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mcatune.conventions import (
    ANGULAR_VELOCITY,
    AXIS_SYSTEMS,
    DIRECTIONS,
    MOTION,
    SPECIFIC_FORCE,
    axes_to_ours,
)
from mcatune.errors import TraceError
from mcatune.signals.traces import TIME_COLUMN

if TYPE_CHECKING:  # the readers' frames; a native trace is read without pandas
    import pandas as pd
from mcatune.signals.units import known_units, si_factor

FORMATS = ("native", "csv", "jsbsim", "xplane")
"""``native``: our own CSV/Parquet (:func:`~mcatune.signals.traces.load_trace`); ``csv``: any
CSV, with a mapping; ``jsbsim``: JSBSim's CSV output; ``xplane``: X-Plane's Data.txt."""

GRAVITY_MODES = ("included", "excluded")

ATTITUDE = ("roll", "pitch")
"""Optional attitude columns (our signs: roll right side down +, pitch nose up +), used to
add gravity when ``gravity = "excluded"``."""

CHANNELS = (TIME_COLUMN, *MOTION, *ATTITUDE)

QUANTITY = {
    TIME_COLUMN: "time",
    **{c: "specific force" for c in SPECIFIC_FORCE},
    **{c: "angular velocity" for c in ANGULAR_VELOCITY},
    **{c: "angle" for c in ATTITUDE},
}


@dataclass(frozen=True)
class ChannelSpec:
    """One source column: its name in the file, its unit, a factor (e.g. -1 for a sign)."""

    column: str
    unit: str
    scale: float = 1.0


@dataclass(frozen=True)
class ImportSpec:
    """How to read a recorded file (module docstring). ``columns`` are keyed by
    :data:`CHANNELS`, components along the source's axes; ``source`` names where the spec
    came from (a TOML path, a reader preset) for messages."""

    format: str = "csv"
    axes: tuple[str, str, str] = AXIS_SYSTEMS["ours"]
    axes_name: str = "ours"
    gravity: str = "included"
    columns: Mapping[str, ChannelSpec] = field(default_factory=dict)
    delimiter: str = ","
    source: str = "options"
    given: frozenset[str] = frozenset()
    """The ``[source]`` keys the user set (a preset keeps its own value for the others)."""

    def merged(self, overrides: ImportSpec | None) -> ImportSpec:
        """This (a reader's preset) with a user spec on top: its ``[columns]`` entries and
        the ``[source]`` keys it set; the source named is the user's."""
        if overrides is None:
            return self
        changes: dict[str, Any] = {
            "columns": {**self.columns, **overrides.columns},
            "source": f"{self.source} + {overrides.source}",
        }
        if "axes" in overrides.given:
            changes.update(axes=overrides.axes, axes_name=overrides.axes_name)
        if "gravity" in overrides.given:
            changes["gravity"] = overrides.gravity
        return replace(self, **changes)


@dataclass
class RawTable:
    """A file as read by a reader: text or numbers per column, before any conversion.

    ``row_label(i)`` names 0-based data row i in messages; ``header_line`` is the header's
    1-based line; ``match(name)`` finds a column by a spec's name (readers normalise names:
    JSBSim's property prefix, X-Plane's padding underscores); ``unit_hints`` are units a
    reader read from the column labels themselves.
    """

    frame: pd.DataFrame
    row_label: Callable[[int], str]
    header_line: int = 1
    match: Callable[[str], str | None] | None = None
    unit_hints: dict[str, str] = field(default_factory=dict)

    def find(self, name: str) -> str | None:
        """The file's column for ``name`` (exact first, then the reader's matching)."""
        if name in self.frame.columns:
            return name
        return self.match(name) if self.match else None


def load_import_spec(path: str | Path) -> ImportSpec:
    """Read an import mapping TOML (module docstring); any mistake is a TraceError naming
    the mapping file and the key."""
    path = Path(path)
    if not path.is_file():
        raise TraceError(f"{path}: no such mapping file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise TraceError(f"{path}: not valid TOML: {exc}") from exc
    return spec_from_dict(data, str(path))


def spec_from_dict(data: Mapping[str, Any], where: str = "mapping") -> ImportSpec:
    """An :class:`ImportSpec` from the TOML's tables ``[source]`` and ``[columns]``."""
    unknown = sorted(set(data) - {"source", "columns"})
    if unknown:
        raise TraceError(f"{where}: unknown table(s) {', '.join(unknown)}; use [source] "
                         "and [columns]")
    src = dict(data.get("source", {}))
    allowed = {"format", "axes", "gravity", "delimiter"}
    bad = sorted(set(src) - allowed)
    if bad:
        raise TraceError(f"{where}: [source] unknown key(s) {', '.join(bad)}; use "
                         f"{', '.join(sorted(allowed))}")
    fmt = str(src.get("format", "csv"))
    if fmt not in FORMATS:
        raise TraceError(f"{where}: [source] format {fmt!r} is unknown; use one of "
                         f"{', '.join(FORMATS)}")
    axes, axes_name = parse_axes(src.get("axes", "ours"), f"{where}: [source] axes")
    gravity = str(src.get("gravity", "included"))
    if gravity not in GRAVITY_MODES:
        raise TraceError(f"{where}: [source] gravity {gravity!r} is unknown; use "
                         f"{' or '.join(GRAVITY_MODES)}")
    delimiter = str(src.get("delimiter", ","))
    if len(delimiter) != 1:
        raise TraceError(f"{where}: [source] delimiter must be one character, got "
                         f"{delimiter!r}")
    columns = {}
    for key, value in dict(data.get("columns", {})).items():
        columns[key] = _channel(key, value, f"{where}: [columns] {key}")
    return ImportSpec(format=fmt, axes=axes, axes_name=axes_name, gravity=gravity,
                      columns=columns, delimiter=delimiter, source=where,
                      given=frozenset(src))


def parse_axes(value: Any, where: str) -> tuple[tuple[str, str, str], str]:
    """A named axis system or a list of three directions -> (directions, display name)."""
    if isinstance(value, str):
        if value not in AXIS_SYSTEMS:
            raise TraceError(f"{where}: unknown axis convention {value!r}; use one of "
                             f"{', '.join(AXIS_SYSTEMS)} or a list such as "
                             "[\"forward\", \"left\", \"up\"] (x, y, z)")
        return AXIS_SYSTEMS[value], value
    if isinstance(value, list | tuple):
        directions = tuple(str(v) for v in value)
        try:
            axes_to_ours(directions)
        except ValueError as exc:
            raise TraceError(f"{where}: {exc}") from None
        return directions, "(" + ", ".join(directions) + ")"  # type: ignore[return-value]
    raise TraceError(f"{where}: give a name ({', '.join(AXIS_SYSTEMS)}) or a list of three "
                     f"directions ({', '.join(DIRECTIONS)}), got {value!r}")


def _channel(key: str, value: Any, where: str) -> ChannelSpec:
    """One ``[columns]`` entry: ``{ column = "...", unit = "...", scale = 1.0 }``."""
    if key not in CHANNELS:
        raise TraceError(f"{where}: unknown channel; use {', '.join(CHANNELS)}")
    if isinstance(value, str):
        value = {"column": value}
    if not isinstance(value, Mapping):
        raise TraceError(f"{where}: give {{ column = \"...\", unit = \"...\" }}, got {value!r}")
    bad = sorted(set(value) - {"column", "unit", "scale"})
    if bad:
        raise TraceError(f"{where}: unknown key(s) {', '.join(bad)}; use column, unit, scale")
    if "column" not in value or not str(value["column"]).strip():
        raise TraceError(f"{where}: 'column' (the column's name in the file) is missing")
    quantity = QUANTITY[key]
    unit = value.get("unit", "s" if key == TIME_COLUMN else None)
    if unit is None:
        raise TraceError(f"{where}: 'unit' is missing (a {quantity}: "
                         f"{known_units(quantity)})")
    if si_factor(str(unit), quantity) is None:
        raise TraceError(f"{where}: unknown unit {unit!r} for a {quantity}; use "
                         f"{known_units(quantity)}")
    scale = value.get("scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not np.isfinite(scale) \
            or scale == 0:
        raise TraceError(f"{where}: scale must be a finite non-zero number, got {scale!r}")
    return ChannelSpec(str(value["column"]).strip(), str(unit), float(scale))
