"""Import traces recorded by other tools: columns, units and axis system mapped to ours.

How a file maps to our channels is an :class:`~mcatune.signals.import_spec.ImportSpec`
(:mod:`mcatune.signals.import_spec`: a mapping TOML, a reader's preset, docs/traces.md);
the file is read by a reader of :mod:`mcatune.signals.readers`. Conversion, in this order:
value x unit factor (:mod:`~mcatune.signals.units`) x ``scale``; the source's axes rotated
to ours (:func:`mcatune.conventions.axes_to_ours`, for forces and angular velocities alike:
every named system is right-handed); with ``gravity = "excluded"``, gravity added from the
attitude (``roll``/``pitch`` columns in our sign convention, else level, with a note);
time shifted to start at 0. The result is validated like any trace
(:func:`mcatune.signals.traces.trace_from_arrays`), and every problem is a
:class:`~mcatune.errors.TraceError` naming the file, the source column and the row.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from mcatune.conventions import (
    ANGULAR_VELOCITY,
    MOTION,
    SPECIFIC_FORCE,
    axes_to_ours,
    gravity_in_body,
)
from mcatune.errors import TraceError
from mcatune.signals.import_spec import (
    ATTITUDE,
    CHANNELS,
    FORMATS,
    QUANTITY,
    ImportSpec,
    RawTable,
    load_import_spec,
)
from mcatune.signals.readers import READERS, detect_format
from mcatune.signals.traces import TIME_COLUMN, Trace, load_trace, numeric_column, validated_trace
from mcatune.signals.units import known_units, si_factor


def import_trace(
    path: str | Path, spec: ImportSpec | str | Path | None = None, format: str | None = None
) -> Trace:
    """Load any supported trace file as a :class:`~mcatune.signals.traces.Trace`.

    ``spec``: an :class:`ImportSpec` or the path of a mapping TOML; ``format``: one of
    :data:`FORMATS` (default: the spec's, else detected from the file's first lines).
    A native file without a spec is :func:`~mcatune.signals.traces.load_trace`'s job.
    """
    path = Path(path)
    if not path.is_file():
        raise TraceError(f"{path}: no such trace file")
    if isinstance(spec, str | Path):
        spec = load_import_spec(spec)
    if format is not None and format not in FORMATS:
        raise TraceError(f"{path}: format {format!r} is unknown; use one of {', '.join(FORMATS)}")
    fmt = format or (spec.format if spec is not None else detect_format(path))
    if fmt == "native":
        if spec is not None and spec.columns:
            raise TraceError(f"{spec.source}: format 'native' takes no [columns]; use 'csv'")
        return load_trace(path)
    reader = READERS[fmt]
    if spec is not None and spec.format != fmt:
        spec = replace(spec, format=fmt)
    raw = reader.read(path, spec.delimiter if spec is not None else ",")
    preset = reader.preset(raw, path) if reader.preset is not None else None
    if preset is None and spec is None:
        raise TraceError(f"{path}: a {fmt} file needs a mapping (--mapping TOML): which "
                         "column holds which channel, in which unit and axes (docs/traces.md)")
    full = preset.merged(spec) if preset is not None else spec
    assert full is not None
    return convert(raw, full, path)


def convert(raw: RawTable, spec: ImportSpec, path: Path) -> Trace:
    """Map, scale, rotate and validate a :class:`RawTable` (module docstring)."""
    where = str(path)
    missing = [c for c in (TIME_COLUMN, *MOTION) if c not in spec.columns]
    if missing:
        raise TraceError(f"{where}: {spec.source} does not say which column holds "
                         f"{', '.join(missing)} ([columns])")
    if spec.gravity == "included":
        extra = [c for c in ATTITUDE if c in spec.columns]
        if extra:
            raise TraceError(f"{spec.source}: [columns] {', '.join(extra)} are only used with "
                             "gravity = \"excluded\"")
    values: dict[str, np.ndarray] = {}
    for key in (k for k in CHANNELS if k in spec.columns):
        ch = spec.columns[key]
        column = raw.find(ch.column)
        if column is None:
            shown = ", ".join(map(str, raw.frame.columns[:12]))
            more = f" (+{len(raw.frame.columns) - 12} more)" if len(raw.frame.columns) > 12 else ""
            raise TraceError(f"{where}: column '{ch.column}' ({key} in {spec.source}) not "
                             f"found in the header (line {raw.header_line}); found: "
                             f"{shown}{more}")
        unit = ch.unit
        factor = si_factor(unit, QUANTITY[key])
        if factor is None:
            raise TraceError(f"{where}: column '{column}' ({key}), header line "
                             f"{raw.header_line}: unknown unit {unit!r} for a "
                             f"{QUANTITY[key]}; use {known_units(QUANTITY[key])}")
        v = numeric_column(raw.frame, column, where, raw.row_label)
        bad = ~np.isfinite(v)
        if bad.any():
            i = int(np.argmax(bad))
            what = "empty or NaN" if np.isnan(v[i]) else f"infinite ({v[i]})"
            raise TraceError(f"{where}: column '{column}' ({key}), {raw.row_label(i)}: "
                             f"value is {what}")
        values[key] = v * (factor * ch.scale)
    m = axes_to_ours(spec.axes)
    force = np.column_stack([values[c] for c in SPECIFIC_FORCE]) @ m.T
    rate = np.column_stack([values[c] for c in ANGULAR_VELOCITY]) @ m.T
    source_name = {TIME_COLUMN: raw.find(spec.columns[TIME_COLUMN].column) or TIME_COLUMN}
    parts = []
    for i, c in enumerate(MOTION):
        j = int(np.nonzero(m[i % 3])[0][0])
        key = (SPECIFIC_FORCE if i < 3 else ANGULAR_VELOCITY)[j]
        ch = spec.columns[key]
        source_name[c] = raw.find(ch.column) or ch.column
        sign = "-" if m[i % 3, j] * ch.scale < 0 else ""
        mag = f"{abs(ch.scale):g} x " if abs(ch.scale) != 1.0 else ""
        parts.append(f"{c} = {sign}{mag}{ch.column} [{ch.unit}]")
    notes = [f"imported ({spec.format}, {spec.source}; {spec.axes_name} axes): "
             + "; ".join(parts)]
    if spec.gravity == "excluded":
        roll = values.get("roll", np.zeros_like(values[TIME_COLUMN]))
        pitch = values.get("pitch", np.zeros_like(values[TIME_COLUMN]))
        force = force + gravity_in_body(roll, pitch)
        notes.append("gravity added (the source's accelerations exclude it): " + (
            "from the roll/pitch columns" if "roll" in values or "pitch" in values
            else "level attitude assumed (no roll/pitch columns): hills and body tilt are lost"))
    t = values[TIME_COLUMN]
    if t[0] != 0.0:
        notes.append(f"time shifted by {-t[0]:+.6g} s to start at 0")
        t = t - t[0]
    def column_label(c: str) -> str:
        return f"column '{source_name[c]}' (-> {c})" if c in source_name else f"column '{c}'"

    return validated_trace(t, np.column_stack([force, rate]), path.stem, where, raw.row_label,
                      tuple(notes), column_label)
