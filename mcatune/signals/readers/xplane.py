"""X-Plane's "Data Output" file, ``Data.txt`` (Settings > Data Output > "Disk (data.txt file)").

Format, as X-Plane writes it (X-Plane 10-12; the file is not formally specified by Laminar
Research, so this reader is tolerant): a header line and then one line per output step,
fields separated by ``|``, padded with spaces; each header label is ``name,unit`` padded
with underscores to fixed widths (``_totl,_time``, ``Gload,norml``, ``____P,deg/s``); the
columns are those of the data sets ticked on the Data Output screen, in its order. Blank
lines are skipped; a header repeated later (X-Plane writes one when the selection
changes) is skipped if identical, an error if not. Labels are matched without their
padding, case-insensitively, so a mapping may write ``Gload,norml`` or ``gload,norml``.

Preset (the data sets it needs):

- time: ``_totl,_time`` (total simulated time), else ``missn,_time``, else ``_real,_time``
  (data set 1, "Times"), s; shifted to start at 0;
- specific force in g (data set 4, "Mach, VVI, G-load"): ``Gload,axial`` forward,
  ``Gload,_side`` right, ``Gload,norml`` up (level flight reads +1);
- body rates (data set 16, "Angular velocities"): ``P`` roll, ``Q`` pitch, ``R`` yaw, unit
  from the label: X-Plane 11 writes ``____Q,rad/s|____P,rad/s|____R,rad/s`` (that order),
  X-Plane 12 ``____P,deg/s|____Q,deg/s|____R,deg/s``;
- axes: aircraft body axes (x forward, y right, z down), ``f_z = G x norml`` (up), so
  ``f_x = G side``, ``f_y = G axial``, ``w_x = Q``, ``w_y = P``, ``w_z = -R``.

Signs and orders: taken from ArduPilot's X-Plane connector (ArduPilot/ardupilot,
``libraries/SITL/SIM_XPlane.cpp``: body-axis accelerometer ``(axial, side, -normal) g``,
gyro ``(P, Q, R)``, X-Plane 11's angular velocities in the order Q, P, R), a long-used
consumer of these data sets, not X-Plane's own documentation; not checked against a
running X-Plane here. X-Plane's g-loads are the aircraft's (its reference point), not the
pilot's head: a head offset is not applied.
"""

from __future__ import annotations

import re
from pathlib import Path

from mcatune.conventions import AXIS_SYSTEMS
from mcatune.errors import TraceError
from mcatune.signals.import_spec import ChannelSpec, ImportSpec, RawTable
from mcatune.signals.units import si_factor

TIME_LABELS = ("_totl,_time", "missn,_time", "_real,_time")
FORCE_LABELS = {"f_x": ("Gload,axial", 1.0), "f_y": ("Gload,_side", 1.0),
                "f_z": ("Gload,norml", -1.0)}
RATE_LETTERS = {"w_x": "P", "w_y": "Q", "w_z": "R"}

_LABEL = re.compile(r"^[^,|]*,[^|]*$")


def normalize(label: str) -> str:
    """A label without padding (underscores, spaces), lower case: ``gload,norml``."""
    return re.sub(r"[_\s]", "", str(label)).lower()


def _fields(line: str) -> list[str]:
    """The ``|``-separated fields of a line, stripped; a leading or trailing ``|`` ends no
    field."""
    parts = [p.strip() for p in line.rstrip("\r\n").split("|")]
    if parts and parts[-1] == "":
        parts = parts[:-1]
    if parts and parts[0] == "":
        parts = parts[1:]
    return parts


def sniff(header: str) -> bool:
    """An X-Plane Data.txt header: ``|``-separated ``name,unit`` labels."""
    fields = _fields(header)
    return len(fields) >= 2 and all(_LABEL.match(f) for f in fields)


def read(path: Path, delimiter: str = "|") -> RawTable:
    """The columns of a Data.txt as strings (numbers are parsed when mapped)."""
    header: list[str] | None = None
    header_line = 0
    rows: list[list[str]] = []
    lines: list[int] = []
    with path.open(encoding="utf-8-sig", errors="replace") as f:
        for k, line in enumerate(f, start=1):
            if not line.strip():
                continue
            fields = _fields(line)
            if header is None:
                header, header_line = fields, k
                continue
            if fields == header:
                continue  # the header written again (selection changed, same columns)
            if len(fields) != len(header):
                what = "a different header" if sniff(line) else f"{len(fields)} fields"
                raise TraceError(f"{path}: line {k}: {what}, the header (line {header_line}) "
                                 f"has {len(header)} columns")
            rows.append(fields)
            lines.append(k)
    if header is None:
        raise TraceError(f"{path}: empty trace file (no header line)")
    seen: set[str] = set()
    for name in header:
        if name in seen:
            raise TraceError(f"{path}: column '{name}' appears more than once in the header "
                             f"(line {header_line})")
        seen.add(name)
    import pandas as pd  # only for this format's files: a worker on a native trace has none

    frame = pd.DataFrame(rows, columns=header, dtype=str) if rows else pd.DataFrame(
        columns=header, dtype=str)
    by_norm = {normalize(c): c for c in header}
    hints = {}
    for c in header:
        unit = c.rsplit(",", 1)[-1].strip("_ ")
        if si_factor(unit, "angular velocity") is not None:
            hints[c] = unit

    def row_label(i: int) -> str:
        return f"data row {i + 1} (line {lines[i]})"

    return RawTable(frame, row_label, header_line=header_line,
                    match=lambda name: by_norm.get(normalize(name)), unit_hints=hints)


def preset(raw: RawTable, path: Path) -> ImportSpec:
    """The channels of a Data.txt (module docstring); TraceError naming the missing set."""
    where = f"{path}: header (line {raw.header_line})"
    time = next((raw.find(n) for n in TIME_LABELS if raw.find(n)), None)
    if time is None:
        raise TraceError(f"{where}: no time column ({', '.join(TIME_LABELS)}); tick data set "
                         "1 'Times' on the Data Output screen, or give a mapping")
    columns: dict[str, ChannelSpec] = {"time": ChannelSpec(time, "s")}
    for key, (label, scale) in FORCE_LABELS.items():
        column = raw.find(label)
        if column is None:
            raise TraceError(f"{where}: no column '{label}'; tick data set 4 'Mach, VVI, "
                             "G-load' on the Data Output screen, or give a mapping")
        columns[key] = ChannelSpec(column, "g", scale)
    for key, letter in RATE_LETTERS.items():
        column = next((c for c, u in raw.unit_hints.items()
                       if normalize(c.rsplit(",", 1)[0]) == letter.lower()), None)
        if column is None:
            raise TraceError(f"{where}: no column '____{letter},deg/s' or '____{letter},"
                             "rad/s'; tick data set 16 'Angular velocities' on the Data "
                             "Output screen, or give a mapping")
        columns[key] = ChannelSpec(column, raw.unit_hints[column])
    return ImportSpec(format="xplane", axes=AXIS_SYSTEMS["aerospace"], axes_name="aerospace",
                      columns=columns, delimiter="|", source="X-Plane preset")
