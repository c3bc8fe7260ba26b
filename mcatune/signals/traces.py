"""Vehicle traces: load, validate, resample and save the motion the washout is fed.

A trace is a table with ``time`` (s) and the six motion columns of
:data:`mcatune.conventions.MOTION`: specific force ``f_x f_y f_z`` (m/s^2, gravity
included) and angular velocity ``w_x w_y w_z`` (rad/s), in the vehicle's body frame at
the occupant's head, axes of docs/conventions.md (X right, Y forward, Z up).

Files are CSV (one header line, optionally preceded by ``#`` comment lines, which older
versions wrote) or Parquet (``.parquet``/``.pq``); :func:`save_trace` writes plain CSV,
its metadata in a sidecar JSON (:func:`trace_metadata`). Every problem found is a
:class:`~mcatune.errors.TraceError` naming the file, the column and the row: "data row k"
is 1-based and counts data rows only; for CSV the message also gives the file's 1-based
"CSV line". Extra columns are allowed, ignored and listed in :attr:`Trace.notes`. A
non-uniform time grid is resampled to a uniform one by linear interpolation, with a note
and a :class:`TraceResampledWarning`, because the co-simulation steps at fixed
communication points ``t = t0 + k dt``. A mean ``f_z`` far from G (gravity left out, or a
trace in g) gives a :class:`TraceWarning` and a note.
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from mcatune.conventions import ANGULAR_VELOCITY, MOTION, SPECIFIC_FORCE, G
from mcatune.errors import TraceError

if TYPE_CHECKING:  # pandas only for Parquet and unusual CSV: a worker never imports it
    import pandas as pd

TIME_COLUMN = "time"
"""Name of the time column (s)."""

MAX_SPECIFIC_FORCE_M_S2 = 10.0 * G
"""Largest plausible |f_x|, |f_y|, |f_z| (10 g): anything above is a unit or logging error."""

MAX_ANGULAR_VELOCITY_RAD_S = 10.0
"""Largest plausible |w_x|, |w_y|, |w_z| (10 rad/s, ~570 deg/s)."""

UNIFORM_TOLERANCE = 0.01
"""A time grid whose samples all lie within this fraction of a step of ``t0 + k dt`` is
taken as uniform (rounded timestamps) and snapped to the exact grid; beyond, resampled."""

MIN_SAMPLES = 3
"""Fewest samples a trace may have (derivatives and indicators need a few)."""

PARQUET_SUFFIXES = (".parquet", ".pq")

_REQUIRED = (TIME_COLUMN, *MOTION)


class TraceWarning(UserWarning):
    """A trace loaded but looks suspicious; the same text is in :attr:`Trace.notes`."""


class TraceResampledWarning(TraceWarning):
    """A trace's non-uniform time grid was resampled to a uniform one."""


@dataclass(frozen=True, eq=False)
class Trace:
    """A validated vehicle trace on a uniform time grid.

    ``time_s`` (n,) strictly increasing, uniform; ``motion`` (n, 6) in the order of
    :data:`~mcatune.conventions.MOTION`; both read-only. ``notes`` says what loading did
    (ignored columns, snapping, resampling) so reports can show it.
    """

    time_s: np.ndarray
    motion: np.ndarray
    name: str
    notes: tuple[str, ...] = ()

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return int(self.time_s.shape[0])

    @property
    def dt_s(self) -> float:
        """Sampling step (s) of the uniform grid."""
        return float((self.time_s[-1] - self.time_s[0]) / (self.n_samples - 1))

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample (s)."""
        return float(self.time_s[-1] - self.time_s[0])

    def column(self, name: str) -> np.ndarray:
        """One column by name: ``"time"`` or one of MOTION (``"f_y"``...)."""
        if name == TIME_COLUMN:
            return self.time_s
        if name in MOTION:
            return self.motion[:, MOTION.index(name)]
        raise TraceError(
            f"trace '{self.name}': no column '{name}' (columns: {TIME_COLUMN}, {', '.join(MOTION)})"
        )

    def to_frame(self) -> pd.DataFrame:
        """The trace as a DataFrame with columns ``time`` + MOTION (copies)."""
        import pandas as pd

        frame = pd.DataFrame(self.motion.copy(), columns=list(MOTION))
        frame.insert(0, TIME_COLUMN, self.time_s.copy())
        return frame


def trace_from_arrays(
    time_s: ArrayLike, motion: ArrayLike, name: str = "trace", notes: tuple[str, ...] = ()
) -> Trace:
    """Build a :class:`Trace` from arrays, with the same checks as :func:`load_trace`.

    ``motion`` is (n, 6) in MOTION order. Rows are named "sample k" (1-based) in errors.
    """
    t = np.array(time_s, dtype=float)
    m = np.array(motion, dtype=float)
    where = f"trace '{name}'"
    if t.ndim != 1:
        raise TraceError(f"{where}: time must be 1-D, got shape {t.shape}")
    if m.ndim != 2 or m.shape[1] != len(MOTION) or m.shape[0] != t.shape[0]:
        raise TraceError(
            f"{where}: motion must have shape ({t.shape[0]}, {len(MOTION)}) "
            f"(columns {', '.join(MOTION)}), got {m.shape}"
        )
    return validated_trace(t, m, name, where, lambda i: f"sample {i + 1} (1-based)", tuple(notes))


def load_trace(path: str | Path) -> Trace:
    """Load and validate a trace file (CSV or Parquet); the trace is named after the file."""
    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise TraceError(f"{where}: no such trace file")
    plain = None if path.suffix.lower() in PARQUET_SUFFIXES else _plain_csv(path)
    if plain is not None:
        names, cells, first_data_line = plain
        row_label = csv_row_label(first_data_line)
    else:
        if path.suffix.lower() in PARQUET_SUFFIXES:
            frame, row_label = _read_parquet(path), (lambda i: f"data row {i + 1}")
        else:
            frame, first_data_line = read_csv_table(path)
            row_label = csv_row_label(first_data_line)
        names = list(frame.columns)
    missing = [c for c in (TIME_COLUMN, *MOTION) if c not in names]
    if missing:
        found = [str(c) for c in names]
        shown = ", ".join(found[:12]) + (f" (+{len(found) - 12} more)" if len(found) > 12 else "")
        raise TraceError(
            f"{where}: missing column(s) {', '.join(missing)}; found: {shown or 'none'} "
            "(a recording from another tool needs --mapping: docs/traces.md)"
        )
    notes: list[str] = []
    extra = [str(c) for c in names if c not in (TIME_COLUMN, *MOTION)]
    if extra:
        notes.append(f"ignored extra column(s): {', '.join(extra)}")
    if plain is not None:
        columns = [np.ascontiguousarray(cells[:, names.index(c)]) for c in (TIME_COLUMN, *MOTION)]
    else:
        columns = [numeric_column(frame, c, where, row_label) for c in (TIME_COLUMN, *MOTION)]
    return validated_trace(
        columns[0], np.column_stack(columns[1:]), path.stem, where, row_label, tuple(notes)
    )


_UNUSUAL = frozenset('"\' \t\r\x0b\x0c')
"""Characters that send a CSV to pandas' reader (quotes, blanks inside a row, odd line ends)."""


def _plain_csv(path: Path) -> tuple[list[str], np.ndarray, int] | None:
    """A CSV of the plain form :func:`save_trace` writes (leading ``#`` lines allowed, one
    header, then rows of numbers with the header's number of fields, blank lines only at
    the end) as its column names, its cells (float) and the 1-based line of its first data
    row; None for anything else, which :func:`read_csv_table` reads (and reports on).

    Why not pandas: a worker process loads its trace too, and pandas with pyarrow costs it
    0.38 s of CPU to import (docs/speed.md). ``numpy.loadtxt`` parses each number correctly
    rounded; pandas' default parser gives the same doubles on every bundled trace and on
    random ``%.17g`` cells (tests/test_traces.py)."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError):
        return None
    lines = text.replace("\r\n", "\n").split("\n")
    n_comments = 0
    while n_comments < len(lines) and lines[n_comments].lstrip().startswith("#"):
        n_comments += 1
    if n_comments >= len(lines):
        return None
    names = [h.strip() for h in next(csv.reader([lines[n_comments]]), [])]
    rows = lines[n_comments + 1:]
    while rows and rows[-1] == "":
        rows.pop()
    if (not names or not all(names) or len(set(names)) != len(names) or not rows
            or any(not row for row in rows) or not _UNUSUAL.isdisjoint("".join(rows))):
        return None
    try:
        cells = np.loadtxt(rows, delimiter=",", comments=None, dtype=float, ndmin=2)
    except ValueError:
        return None
    if cells.shape != (len(rows), len(names)):
        return None
    return names, cells, n_comments + 2


def save_trace(trace: Trace, path: str | Path) -> Path:
    """Write a trace as a plain CSV (one header line, then the rows: ``pd.read_csv`` reads
    it as it is) or, by suffix, Parquet. Its notes are not in the file: they go in the
    sidecar :func:`trace_metadata` describes (``mcatune trace --out`` writes it).

    Floats are written at full precision, so :func:`load_trace` reads back the same values.
    """
    path = Path(path)
    frame = trace.to_frame()  # pandas: the writers (0.38 s to import, here only)
    if path.suffix.lower() in PARQUET_SUFFIXES:
        frame.to_parquet(path, index=False)
        return path
    frame.to_csv(path, index=False, float_format="%.17g", lineterminator="\n")
    return path


SIDECAR_SUFFIX = ".json"
"""A written trace's metadata file: ``<file>.json`` beside it (``flight.csv.json``)."""


def sidecar_path(path: str | Path) -> Path:
    """Where the metadata of the trace file ``path`` go: ``<path>.json`` beside it."""
    path = Path(path)
    return path.with_name(path.name + SIDECAR_SUFFIX)


def trace_metadata(trace: Trace, **provenance: object) -> dict[str, object]:
    """What a written trace file cannot say in its columns: the units and frame of each
    column, the grid, the notes of loading (ignored columns, resampling, a fade-in...) and
    ``provenance`` (source file, format, mapping, fade-in: JSON values)."""
    units = {TIME_COLUMN: "s", **{c: ("m/s^2" if c in SPECIFIC_FORCE else "rad/s")
                                  for c in MOTION}}
    return {
        "name": trace.name, "columns": units,
        "frame": ("vehicle body frame at the occupant's head: X right, Y forward, Z up "
                  "(docs/conventions.md); specific force includes gravity"),
        "n_samples": trace.n_samples, "dt_s": trace.dt_s,
        "t0_s": float(trace.time_s[0]), "duration_s": trace.duration_s,
        "notes": list(trace.notes), **provenance,
    }


def csv_row_label(first_data_line: int) -> Callable[[int], str]:
    """Row label for 0-based data row ``i`` of a CSV whose first data row is on that line."""
    return lambda i: f"data row {i + 1} (CSV line {i + first_data_line})"


def read_csv_table(
    path: Path, required: tuple[str, ...] = _REQUIRED, delimiter: str = ","
) -> tuple[pd.DataFrame, int]:
    """Read a CSV trace; returns the frame and the 1-based line of its first data row.

    ``required``: the columns that must be numeric (others may hold text). Leading ``#``
    lines are comments. Blank lines are kept as rows (and then fail the NaN
    check at their true line) so that reported line numbers are exact; trailing blank
    lines are dropped. Parsed as numbers first (fast); re-read as text only if some
    required column is not numeric, to report the offending entry.
    """
    n_comments, header = 0, None
    with path.open(newline="", encoding="utf-8-sig") as f:
        for line in f:
            if line.lstrip().startswith("#"):
                n_comments += 1
                continue
            header = next(csv.reader([line], delimiter=delimiter), [])
            break
    if header is None or not any(h.strip() for h in header):
        raise TraceError(f"{path}: empty trace file (no header line)")
    names = [h.strip() for h in header]
    seen = set()
    for name in names:
        if name in seen:
            raise TraceError(f"{path}: column '{name}' appears more than once in the header")
        seen.add(name)
    import pandas as pd

    options = dict(
        skiprows=n_comments, skip_blank_lines=False, encoding="utf-8-sig", sep=delimiter
    )
    try:
        frame = pd.read_csv(path, **options)
        frame.columns = names
        if not all(pd.api.types.is_numeric_dtype(frame[c]) for c in names if c in required):
            # Some entry is not a number: re-read as text so the check can point at it.
            frame = pd.read_csv(path, dtype=str, **options)
            frame.columns = names
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise TraceError(f"{path}: cannot parse as CSV: {str(exc).strip()}") from exc
    blank = frame.isna().all(axis=1).to_numpy()
    n_keep = len(blank) - int(np.argmin(blank[::-1])) if not blank.all() else 0
    return frame.iloc[:n_keep], n_comments + 2


def _read_parquet(path: Path) -> pd.DataFrame:
    """Read a Parquet trace."""
    import pandas as pd

    try:
        frame = pd.read_parquet(path)
    except Exception as exc:  # pyarrow raises several unrelated types
        raise TraceError(f"{path}: cannot read as Parquet: {exc}") from exc
    frame.columns = [str(c).strip() for c in frame.columns]
    return frame


def numeric_column(
    frame: pd.DataFrame, name: str, where: str, row_label: Callable[[int], str]
) -> np.ndarray:
    """Column ``name`` as floats; a non-numeric entry is an error at its row."""
    import pandas as pd

    raw = frame[name]
    if pd.api.types.is_numeric_dtype(raw):
        return raw.to_numpy(dtype=float)
    text = raw.astype(str).str.strip()
    values = pd.to_numeric(text, errors="coerce").to_numpy(dtype=float)
    bad = np.isnan(values) & ~text.str.lower().isin(["nan", "", "na"]).to_numpy()
    if bad.any():
        i = int(np.argmax(bad))
        raise TraceError(
            f"{where}: column '{name}', {row_label(i)}: not a number: {text.iloc[i]!r}"
        )
    return values


def validated_trace(
    t: np.ndarray,
    m: np.ndarray,
    name: str,
    where: str,
    row_label: Callable[[int], str],
    notes: tuple[str, ...],
    column_label: Callable[[str], str] = lambda c: f"column '{c}'",
) -> Trace:
    """Check values and time grid, resample if needed, freeze the arrays.

    ``column_label`` names a column in messages (an importer names the source's column)."""
    n = t.shape[0]
    if n < MIN_SAMPLES:
        raise TraceError(f"{where}: {n} sample(s); a trace needs at least {MIN_SAMPLES}")
    for j, col in enumerate((TIME_COLUMN, *MOTION)):
        v = t if j == 0 else m[:, j - 1]
        bad = ~np.isfinite(v)
        if bad.any():
            i = int(np.argmax(bad))
            what = "empty or NaN" if np.isnan(v[i]) else f"infinite ({v[i]})"
            raise TraceError(f"{where}: {column_label(col)}, {row_label(i)}: value is {what}")
    steps = np.diff(t)
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0)) + 1
        raise TraceError(
            f"{where}: {column_label(TIME_COLUMN)}, {row_label(i)}: time {float(t[i])!r} s "
            f"does not increase (previous {float(t[i - 1])!r} s); time must be strictly "
            "increasing"
        )
    for cols, limit, unit in (
        (SPECIFIC_FORCE, MAX_SPECIFIC_FORCE_M_S2, "m/s^2 (10 g)"),
        (ANGULAR_VELOCITY, MAX_ANGULAR_VELOCITY_RAD_S, "rad/s"),
    ):
        for col in cols:
            v = m[:, MOTION.index(col)]
            bad = np.abs(v) > limit
            if bad.any():
                i = int(np.argmax(bad))
                raise TraceError(
                    f"{where}: {column_label(col)}, {row_label(i)}: |{v[i]:.6g}| exceeds the "
                    f"plausible limit {limit:.6g} {unit}; check units (SI: m/s^2, rad/s)"
                )
    t, m, grid_notes = _uniform(t, m, where)
    notes = notes + grid_notes
    f_z_mean = float(m[:, MOTION.index("f_z")].mean())
    if not 0.5 * G <= f_z_mean <= 1.5 * G:
        note = (
            f"mean f_z is {f_z_mean:.4g} m/s^2, expected about G = {G} (specific force "
            "includes gravity, in m/s^2): check gravity and units"
        )
        warnings.warn(f"{where}: {note}", TraceWarning, stacklevel=3)
        notes += (note,)
    t.setflags(write=False)
    m.setflags(write=False)
    return Trace(time_s=t, motion=m, name=name, notes=notes)


def _uniform(
    t: np.ndarray, m: np.ndarray, where: str
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Put the samples on an exact uniform grid ``t0 + k dt``.

    Nearly uniform (rounded timestamps, within :data:`UNIFORM_TOLERANCE` of a step): keep
    the samples, snap the times. Otherwise: linear interpolation onto a grid with the
    median step, from the first sample to the last whole step, with a warning.
    """
    n = t.shape[0]
    dt = (t[-1] - t[0]) / (n - 1)
    grid = t[0] + dt * np.arange(n)
    deviation = float(np.max(np.abs(t - grid)))
    if deviation <= UNIFORM_TOLERANCE * dt:
        notes: tuple[str, ...] = ()
        if deviation > 1e-9 * dt:
            notes = (
                f"time snapped to a uniform grid, dt = {dt:.6g} s "
                f"(largest shift {deviation:.3g} s)",
            )
        return grid, np.ascontiguousarray(m), notes
    steps = np.diff(t)
    dt = float(np.median(steps))
    n_new = int(np.floor((t[-1] - t[0]) / dt + 1e-9)) + 1
    grid = t[0] + dt * np.arange(n_new)
    resampled = np.column_stack([np.interp(grid, t, m[:, j]) for j in range(m.shape[1])])
    note = (
        f"non-uniform sampling (steps {steps.min():.6g} to {steps.max():.6g} s): resampled "
        f"by linear interpolation to dt = {dt:.6g} s, {n} -> {n_new} samples"
    )
    warnings.warn(f"{where}: {note}", TraceResampledWarning, stacklevel=4)
    return grid, resampled, (note,)
