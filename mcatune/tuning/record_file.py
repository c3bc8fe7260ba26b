"""A search record's file: its columns, one row (:class:`Evaluation`), the checksum of
each row, and the readers that leave damaged rows out.

``evaluations.csv`` holds one row per evaluation, appended and flushed as each result
arrives: ``eval`` (0-based, arrival order), ``optimizer``, ``batch`` (the optimizer's
batch or generation, 1-based), ``wall_time_s``, ``worker``, ``error``, ``failure``
(``error``, ``crash`` or ``timeout`` for a failed evaluation, else empty), ``fitness``,
``best_fitness`` (best so far), one ``param:<name>`` column per free parameter, then the
figure columns (:data:`FIGURE_COLUMNS`, :data:`RULE_COLUMNS`), then the indicator cells
("<dof>.<metric>"). A column appears when a value for it first arrives. Floats are
written with ``repr`` so they read back bit for bit.

``evaluations.crc32`` holds the CRC-32 of the header line, then of each row, one per
line, written and flushed right after the row: a row cut short by a kill or altered does
not match its checksum or has none, a row lost leaves its checksum unmatched, a repeated
row matches one already used (:func:`check_layout`, line by line, so one damaged row
leaves the rows around it sound). The writer, resume and the
rest of the record folder are :mod:`mcatune.tuning.records`'; docs/records.md says why
the records are a CSV with a checksum file.
"""

from __future__ import annotations

import csv
import io
import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcatune.errors import RunError
from mcatune.evaluation.cues import RECORD_KEYS as CUE_KEYS
from mcatune.evaluation.missing_cues import RECORD_KEYS as MISSING_CUE_KEYS
from mcatune.evaluation.workspace import RECORD_KEYS as WORKSPACE_KEYS

EVALUATIONS_FILE = "evaluations.csv"
PARAM_PREFIX = "param:"
CHECKSUM_FILE = "evaluations.crc32"
"""Beside ``evaluations.csv``: the CRC-32 of its header line, then one per row
(:func:`row_checksum`), each written and flushed right after its row."""
CHECK_SEP = "\x1f"
BASE_COLUMNS = (
    "eval",
    "optimizer",
    "batch",
    "wall_time_s",
    "worker",
    "error",
    "failure",
    "fitness",
    "best_fitness",
)
FIDELITY = "fidelity"
CONSTRAINT_VIOLATION = "constraint_violation"
"""The record column of the summed violations of the rules in constraint mode (workspace,
false cues, envelope): what a multi-objective run treats as its constraint."""
FIGURE_COLUMNS = (FIDELITY, *WORKSPACE_KEYS)
"""Per-evaluation figures recorded ahead of the indicator cells."""
RULE_COLUMNS = (CONSTRAINT_VIOLATION, *CUE_KEYS, *MISSING_CUE_KEYS)
"""The summed violation, the false-cue and the missing-cue figures, recorded after the
workspace figures where the value has them (an
:class:`~mcatune.evaluation.evaluate.EvaluationResult` does)."""


def row_checksum(fields: Sequence[str]) -> str:
    """The checksum of a record row (or of the header): CRC-32 of its fields, 8 hex
    digits."""
    return f"{zlib.crc32(CHECK_SEP.join(fields).encode()):08x}"


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """Nested mappings to one level, keys joined with "."; values as floats."""
    out: dict[str, float] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if type(v) is float:  # the usual case, ahead of the (slow) Mapping check
            out[key] = v
        elif isinstance(v, Mapping):
            out.update(flatten(v, key + "."))
        else:
            out[key] = float(v)
    return out



@dataclass
class Evaluation:
    """One recorded row."""

    index: int
    optimizer: str
    batch: int
    wall_time_s: float
    worker: str
    error: str
    fitness: float
    best_fitness: float
    x: tuple[float, ...]
    indicators: dict[str, float] = field(default_factory=dict)
    """Every recorded figure column: ``fidelity``, the workspace figures, the indicator
    cells (see the properties)."""
    failure: str = ""
    """The kind of a failed evaluation (``error``, ``crash``, ``timeout``:
    :class:`~mcatune.fmu.processes.TaskResult`); "" when it succeeded."""

    @property
    def fidelity(self) -> float:
        """The indicators' combination alone; NaN in records from before it was recorded."""
        return self.indicators.get(FIDELITY, math.nan)

    @property
    def workspace(self) -> dict[str, float]:
        """The workspace figures recorded (:data:`mcatune.evaluation.workspace.RECORD_KEYS`)."""
        return {k: self.indicators[k] for k in WORKSPACE_KEYS if k in self.indicators}

    @property
    def indicator_cells(self) -> dict[str, float]:
        """The indicator columns alone ("<dof>.<metric>"; of a multi-trace run, the
        aggregate ones: see :meth:`cells`)."""
        return {k: v for k, v in self.indicators.items()
                if k not in FIGURE_COLUMNS and k not in RULE_COLUMNS}

    def cells(self, labels: Sequence[str] = ()) -> dict[str, float]:
        """The indicator columns less the per-trace ones of ``labels``."""
        prefixes = tuple(f"{label}." for label in labels)
        return {k: v for k, v in self.indicator_cells.items()
                if not (prefixes and k.startswith(prefixes))}

    def per_trace(self, labels: Sequence[str]) -> dict[str, dict[str, Any]]:
        """Per trace label, its recorded figures: ``fidelity``, ``workspace`` (the
        :data:`~mcatune.evaluation.workspace.RECORD_KEYS` recorded) and ``indicators`` (its cells),
        from the ``<label>.<figure>`` columns of a multi-trace run."""
        out: dict[str, dict[str, Any]] = {}
        for label in labels:
            prefix = f"{label}."
            mine = {k[len(prefix):]: v for k, v in self.indicators.items()
                    if k.startswith(prefix)}
            if not mine:
                continue
            out[label] = {
                "fidelity": mine.get(FIDELITY, math.nan),
                "workspace": {k: mine[k] for k in WORKSPACE_KEYS if k in mine},
                "indicators": {k: v for k, v in mine.items()
                               if k not in FIGURE_COLUMNS and k not in RULE_COLUMNS},
            }
        return out


class RecordWarning(UserWarning):
    """A record row is damaged (cut short by an interruption, or altered): it is left out."""


@dataclass
class RowLayout:
    """An evaluations file split into its columns and rows, each row checked."""

    header: list[str]
    body: list[list[str]]
    problems: list[str | None]
    """Per row, what is wrong with it (None: sound)."""
    indicators: list[str]
    checksum: bool
    """Whether the rows were checked against the checksum file (else: a crash between
    the two replacements of a rewrite left a checksum file of another header)."""
    ends_with_newline: bool
    lines: list[int] = field(default_factory=list)
    """Per row, its line number in the file (the header is line 1)."""
    lost: list[str] = field(default_factory=list)
    """Rows the checksum file names that are not in the file (a cut at a row boundary, a
    line removed): one note per gap."""
    header_problem: str | None = None
    """The header line does not match its checksum although the rows match theirs."""

    def problem(self, k: int) -> str | None:
        return self.problems[k]

    def line(self, k: int) -> int:
        """The line number of row ``k`` in the file."""
        return self.lines[k] if self.lines else k + 2


def read_checksums(directory: Path) -> str | None:
    """The text of a record's checksum file; None when it has none (older records)."""
    path = directory / CHECKSUM_FILE
    return path.read_text() if path.exists() else None


_WRITTEN: dict[str, tuple[Any, str, str | None]] = {}
"""Per record folder: the text of its two files as this process's writer left them when it
finished the record (:func:`remember_written`), with the files' stat keys then; the last
:data:`WRITTEN_KEPT` records only (a script that runs many runs without reading them)."""
WRITTEN_KEPT = 8
DISK_READS: dict[str, int] = {}
"""Per record folder (its path), how often this process read its ``evaluations.csv`` from
disk (:func:`read_record_file`); benchmarks/scale.py and the tests count the reads."""


def _stat_keys(directory: Path) -> tuple[tuple[int, int, int] | None, ...]:
    """(inode, size, mtime) of the evaluations file and of its checksum file (None: none)."""
    keys = []
    for name in (EVALUATIONS_FILE, CHECKSUM_FILE):
        try:
            st = (directory / name).stat()
        except FileNotFoundError:
            keys.append(None)
            continue
        keys.append((st.st_ino, st.st_size, st.st_mtime_ns))
    return tuple(keys)


def remember_written(directory: Path, text: str, checksums: str | None) -> None:
    """Say what the writer of a finished record has just left in its files (every row
    flushed and synced): the next :func:`read_record_file` of this process takes the text
    from here instead of reading the file again, once, if neither file has changed since
    (the same inode, size and mtime; a rewrite to the same size within the file system's
    timestamp tick, a few ms, would not be seen). A run's verdict follows its tuning in the same
    process: the records of a resumed 20,000-row run were read twice, once to resume, once
    for the verdict (benchmarks/scale.py)."""
    # as read_text() returns it: universal newlines (the csv writer ends its lines "\r\n")
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    key = str(Path(directory).resolve())
    _WRITTEN.pop(key, None)
    _WRITTEN[key] = (_stat_keys(Path(directory)), text, checksums)
    while len(_WRITTEN) > WRITTEN_KEPT:
        _WRITTEN.pop(next(iter(_WRITTEN)))  # the oldest


def read_record_file(directory: str | Path) -> tuple[str | None, str | None]:
    """The text of a record's ``evaluations.csv`` (None: no file) and of its checksum file
    (None: none): the one reader of the two files (the resume and every reader of the
    rows). The text a finished record's writer has just left (:func:`remember_written`)
    is taken instead of reading the files, once; else they are read, and the read counted
    in :data:`DISK_READS`."""
    d = Path(directory)
    key = str(d.resolve())
    known = _WRITTEN.pop(key, None)
    if known is not None and known[0] == _stat_keys(d):
        return known[1], known[2]
    path = d / EVALUATIONS_FILE
    if not path.exists():
        return None, read_checksums(d)
    DISK_READS[key] = DISK_READS.get(key, 0) + 1
    return path.read_text(), read_checksums(d)


def _parse_line(line: str) -> list[str] | None:
    """One line of the file as its fields; None when it is not one whole CSV row (a stray
    quote would otherwise swallow the lines after it)."""
    if '"' not in line:  # nothing quoted: the fields are what is between the commas
        return line.split(",")
    try:
        rows = list(csv.reader([line], strict=True))
    except csv.Error:
        return None
    return rows[0] if len(rows) == 1 else None


def check_layout(text: str, checksums: str | None, path: Path, dim: int | None = None,
                 params: Sequence[str] | None = None) -> RowLayout:
    """Check the rows of an evaluations file against its checksum file, line by line.

    The rows are matched to the checksums in order, each row to the next checksum equal
    to its own: a row cut short, altered or repeated matches none and is damaged; the
    checksums skipped over are rows lost (or the damaged rows'); the checksums left at
    the end, rows lost at the end. A row is matched alone, so one damaged row leaves the
    rows after it sound. Without a checksum file of this header (a crash between the
    two replacements of a rewrite): the field count and the last line's end, as a row
    cut inside its last field still has the right number of fields."""
    raw = text.split("\n")
    ends = text.endswith("\n")
    if ends:
        raw.pop()
    numbered = [(n + 1, line) for n, line in enumerate(raw) if line.strip()]
    if not numbered:
        header: list[str] = []
        entries: list[tuple[int, str]] = []
    else:
        header = _parse_line(numbered[0][1]) or []
        entries = numbered[1:]
    if params is None:
        params = [c for c in header if c.startswith(PARAM_PREFIX)]
    n_base = len(BASE_COLUMNS) + (len(params) if dim is None else dim)
    if header[:n_base] != [*BASE_COLUMNS, *params]:
        raise RunError(f"{path}: columns {header[:n_base]} do not match this run's "
                       f"{[*BASE_COLUMNS, *params]}")
    sums = (checksums or "").split("\n")
    checksum = bool(sums) and sums[0] == row_checksum(header)
    stored = sums[1:]
    while stored and not stored[-1]:
        stored.pop()  # the checksum file's own last line end
    header_problem = None
    if not checksum and checksums is not None and set(stored) & {
            row_checksum(r) for _, line in entries if (r := _parse_line(line))}:
        # rows match: not a checksum file of another header (whose rows have other
        # fields) but the header line or its checksum altered; the rows are still checked
        checksum = True
        header_problem = (f"line 1 (the header) does not match its checksum in "
                          f"{CHECKSUM_FILE}: the header or its checksum is damaged")
    where: dict[str, list[int]] = {}
    for q, s in enumerate(stored):
        where.setdefault(s, []).append(q)
    used: set[int] = set()
    body: list[list[str]] = []
    problems: list[str | None] = []
    lines: list[int] = []
    lost: list[str] = []
    p = 0  # the next checksum not yet matched
    damaged_since = 0  # damaged rows since the last match: they stand for skipped sums
    for k, (number, line) in enumerate(entries):
        row = _parse_line(line)
        problem = None
        if row is None:
            row, problem = [], "not one whole CSV row (a stray quote or byte)"
        elif len(row) != len(header):
            problem = f"{len(row)} fields, expected {len(header)}"
        elif checksum:
            mine = row_checksum(row)
            q = next((q for q in where.get(mine, ()) if q >= p), None)
            if q is not None:
                if q - p > damaged_since:
                    lost.append(f"{q - p - damaged_since} row(s) lost before line {number}")
                used.add(q)
                p, damaged_since = q + 1, 0
            elif any(q in used for q in where.get(mine, ())):
                problem = "a repeat of an earlier row"
            elif p >= len(stored):
                problem = "no checksum: cut short"
            else:
                problem = f"checksum {stored[p]!r} does not match the row"
        elif k == len(entries) - 1 and not ends:
            problem = "no line end: cut short"
        if problem is not None and problem != "a repeat of an earlier row":
            damaged_since += 1
        body.append(row)
        problems.append(problem)
        lines.append(number)
    if checksum and len(stored) - p > damaged_since:
        lost.append(f"{len(stored) - p - damaged_since} row(s) lost at the end (the checksum "
                    f"file has {len(stored)} rows)")
    return RowLayout(header, body, problems, header[n_base:], checksum, ends, lines, lost,
                     header_problem)


def read_records(directory: str | Path) -> tuple[Any, list[str]]:
    """The sound rows of a record as a pandas DataFrame, and one warning per problem: a
    damaged row (left out), an empty or header-only file."""
    import pandas as pd

    path = Path(directory) / EVALUATIONS_FILE
    where = f"{Path(directory).parent.name}/{Path(directory).name}"
    text, checksums = read_record_file(directory)
    if text is None:
        return pd.DataFrame(), [f"{where}: no {EVALUATIONS_FILE}"]
    if not text.strip():
        return pd.DataFrame(), [f"{where}: {EVALUATIONS_FILE} is empty (not even its header)"]
    layout = check_layout(text, checksums, path)
    lost = [f"{where}: {EVALUATIONS_FILE}: {note} (by {CHECKSUM_FILE})" for note in layout.lost]
    first = ([f"{where}: {EVALUATIONS_FILE}: {layout.header_problem}"]
             if layout.header_problem else [])
    if not layout.body:
        return pd.read_csv(io.StringIO(text)), [
            f"{where}: {EVALUATIONS_FILE} holds no evaluation (header only)", *first, *lost]
    if all(problem is None for problem in layout.problems) and text.count("\n") == len(
            layout.body) + 1:  # no row to leave out, no stray line: the text as it is
        return pd.read_csv(io.StringIO(text)), first + lost
    notes = []
    out = io.StringIO()
    w = csv.writer(out)
    w.writerow(layout.header)
    for k, row in enumerate(layout.body):
        if layout.problems[k] is None:
            w.writerow(row)
        else:
            notes.append(f"{where}: row {layout.line(k)} of {EVALUATIONS_FILE} is damaged "
                         f"({layout.problems[k]}) and left out")
    out.seek(0)
    return pd.read_csv(out), first + notes + lost


def read_evaluations(directory: str | Path) -> Any:
    """The sound evaluations of a record as a pandas DataFrame (:func:`read_records`
    without its warnings)."""
    return read_records(directory)[0]
