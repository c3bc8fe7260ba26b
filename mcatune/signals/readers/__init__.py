"""Readers for the files simulator engineers record with, and format detection.

Each reader turns a file into a :class:`~mcatune.signals.import_spec.RawTable` (columns as
written, rows labelled for messages) and, where the tool's column names are documented,
a preset :class:`~mcatune.signals.import_spec.ImportSpec` (which column is which channel, in
which unit and axes), so no mapping file is needed:

- :mod:`.jsbsim`: JSBSim's CSV (or tab-separated) output, property names documented;
- :mod:`.xplane`: X-Plane's "Data Output" file ``Data.txt``;
- :mod:`.delimited`: any other CSV, with a mapping TOML (no preset).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from mcatune.errors import TraceError
from mcatune.signals.import_spec import ImportSpec, RawTable
from mcatune.signals.readers import delimited, jsbsim, xplane


@dataclass(frozen=True)
class Reader:
    """A file format: ``read(path, delimiter)`` and, if it has one, its ``preset``."""

    name: str
    read: Callable[[Path, str], RawTable]
    preset: Callable[[RawTable, Path], ImportSpec] | None


READERS: dict[str, Reader] = {
    "csv": Reader("csv", delimited.read, None),
    "jsbsim": Reader("jsbsim", jsbsim.read, jsbsim.preset),
    "xplane": Reader("xplane", xplane.read, xplane.preset),
}


def first_line(path: Path) -> str:
    """The first line that is neither blank nor a ``#`` comment ('' if none)."""
    try:
        with path.open(encoding="utf-8-sig", errors="replace") as f:
            for line in f:
                if line.strip() and not line.lstrip().startswith("#"):
                    return line.rstrip("\r\n")
    except OSError as exc:
        raise TraceError(f"{path}: cannot read: {exc}") from exc
    return ""


def detect_format(path: Path) -> str:
    """``xplane`` or ``jsbsim`` if the header is theirs, else ``native`` (whose loader then
    names the missing columns)."""
    if path.suffix.lower() in (".parquet", ".pq"):
        return "native"
    header = first_line(path)
    if not header:
        raise TraceError(f"{path}: empty trace file (no header line)")
    if xplane.sniff(header):
        return "xplane"
    if jsbsim.sniff(header):
        return "jsbsim"
    return "native"
