"""JSBSim's CSV output (``<output type="CSV">``, or ``"TABULAR"``: tab-separated).

Format (JSBSim's ``FGOutputTextFile``, JSBSim-Team/jsbsim ``src/input_output/
FGOutputTextFile.cpp``): one header line starting with ``Time`` (s), then the columns of
each enabled group, e.g. ``<rates>``: ``P (deg/s)``, ``Q (deg/s)``, ``R (deg/s)``, ...; then
one column per ``<property>``, named by its ``caption`` or its full path
(``/fdm/jsbsim/accelerations/n-pilot-x-norm``); one row per output step.

Preset (what the file must hold, first match wins):

- specific force at the pilot's eye point, body axes: ``accelerations/n-pilot-{x,y,z}-norm``
  (g) or ``accelerations/a-pilot-{x,y,z}-ft_sec2`` (ft/s^2). JSBSim computes it
  (``FGAuxiliary``) as the body acceleration from all forces but gravity, plus the lever-arm
  terms to the eye point, over standard gravity: a true specific force, level flight
  ``n_z = -1`` (z down);
- body rates: ``velocities/{p,q,r}-rad_sec`` (rad/s) or the ``<rates>`` group's
  ``P/Q/R (deg/s)``;
- axes: aircraft body axes (x forward, y right, z down; p roll, q pitch, r yaw), so
  ``f_x = G n_y``, ``f_y = G n_x``, ``f_z = -G n_z``, ``w_x = q``, ``w_y = p``, ``w_z = -r``.

A file with captions or other properties needs a mapping TOML whose ``[columns]`` name
them (a property may be written with or without the ``/fdm/jsbsim/`` prefix).
"""

from __future__ import annotations

from pathlib import Path

from mcatune.conventions import AXIS_SYSTEMS
from mcatune.errors import TraceError
from mcatune.signals.import_spec import ChannelSpec, ImportSpec, RawTable
from mcatune.signals.traces import csv_row_label, read_csv_table

PREFIX = "/fdm/jsbsim/"
"""The property tree's root, which JSBSim writes in front of property columns."""

TIME = "Time"

FORCE_FAMILIES = (
    (("accelerations/n-pilot-x-norm", "accelerations/n-pilot-y-norm",
      "accelerations/n-pilot-z-norm"), "g"),
    (("accelerations/a-pilot-x-ft_sec2", "accelerations/a-pilot-y-ft_sec2",
      "accelerations/a-pilot-z-ft_sec2"), "ft/s^2"),
)
RATE_FAMILIES = (
    (("velocities/p-rad_sec", "velocities/q-rad_sec", "velocities/r-rad_sec"), "rad/s"),
    (("P (deg/s)", "Q (deg/s)", "R (deg/s)"), "deg/s"),
)


def sniff(header: str) -> bool:
    """A JSBSim text output header: its first column is ``Time``."""
    delimiter = "\t" if "\t" in header else ","
    return header.split(delimiter)[0].strip() == TIME


def read(path: Path, delimiter: str = ",") -> RawTable:
    """The file's columns as JSBSim wrote them (tab-separated if the header has tabs)."""
    with path.open(encoding="utf-8-sig", errors="replace") as f:
        header = f.readline()
    if "\t" in header:
        delimiter = "\t"
    frame, first_data_line = read_csv_table(path, required=(), delimiter=delimiter)
    columns = [str(c) for c in frame.columns]
    by_short = {c[len(PREFIX):] if c.startswith(PREFIX) else c.lstrip("/"): c for c in columns}

    def match(name: str) -> str | None:
        short = name[len(PREFIX):] if name.startswith(PREFIX) else name.lstrip("/")
        return by_short.get(short)

    return RawTable(frame, csv_row_label(first_data_line), header_line=first_data_line - 1,
                    match=match)


def preset(raw: RawTable, path: Path) -> ImportSpec:
    """The channels of a JSBSim CSV (module docstring); TraceError naming what is missing."""
    time = raw.find(TIME)
    if time is None:
        raise TraceError(f"{path}: no 'Time' column in the header (line {raw.header_line}): "
                         "not a JSBSim CSV output")
    columns: dict[str, ChannelSpec] = {"time": ChannelSpec(time, "s")}
    for keys, families, what in (
        (("f_x", "f_y", "f_z"), FORCE_FAMILIES, "the pilot's specific force"),
        (("w_x", "w_y", "w_z"), RATE_FAMILIES, "the body rates"),
    ):
        for names, unit in families:
            if all(raw.find(n) for n in names):
                columns.update({k: ChannelSpec(n, unit) for k, n in zip(keys, names,
                                                                        strict=True)})
                break
        else:
            options = " or ".join(", ".join(n) for n, _ in families)
            raise TraceError(f"{path}: JSBSim CSV without {what}: the header (line "
                             f"{raw.header_line}) has none of {options}; add them to the "
                             "output directive (<property>, <rates>) or give a mapping")
    return ImportSpec(format="jsbsim", axes=AXIS_SYSTEMS["aerospace"], axes_name="aerospace",
                      columns=columns, source="JSBSim preset")
