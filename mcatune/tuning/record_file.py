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
not match its checksum or has none (:func:`check_layout`). The writer, resume and the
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
RULE_COLUMNS = (CONSTRAINT_VIOLATION, *CUE_KEYS)
"""The summed violation and the false-cue figures, recorded after the workspace figures
where the value has them (an :class:`~mcatune.evaluation.evaluate.EvaluationResult` does)."""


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

    def problem(self, k: int) -> str | None:
        return self.problems[k]


def read_checksums(directory: Path) -> str | None:
    """The text of a record's checksum file; None when it has none (older records)."""
    path = directory / CHECKSUM_FILE
    return path.read_text() if path.exists() else None


def check_layout(text: str, checksums: str | None, path: Path, dim: int | None = None,
                 params: Sequence[str] | None = None) -> RowLayout:
    """Check the rows of an evaluations file against its checksum file: a row whose
    checksum is missing or differs was cut short (or altered). Without a checksum file of
    this header (a crash between the two replacements of a rewrite): the field count and
    the last line's end, as a row cut inside its last field still has the right number of
    fields."""
    rows = [r for r in csv.reader(io.StringIO(text)) if r]
    header, body = (rows[0], rows[1:]) if rows else ([], [])
    if params is None:
        params = [c for c in header if c.startswith(PARAM_PREFIX)]
    n_base = len(BASE_COLUMNS) + (len(params) if dim is None else dim)
    if header[:n_base] != [*BASE_COLUMNS, *params]:
        raise RunError(f"{path}: columns {header[:n_base]} do not match this run's "
                       f"{[*BASE_COLUMNS, *params]}")
    sums = (checksums or "").split("\n")
    checksum = bool(sums) and sums[0] == row_checksum(header)
    ends = text.endswith("\n")
    problems: list[str | None] = []
    for k, row in enumerate(body):
        problem = None
        if len(row) != len(header):
            problem = f"{len(row)} fields, expected {len(header)}"
        elif checksum and (k + 1 >= len(sums) or not sums[k + 1]):
            problem = "no checksum: cut short"
        elif checksum and sums[k + 1] != row_checksum(row):
            problem = f"checksum {sums[k + 1]!r} does not match the row"
        elif not checksum and k == len(body) - 1 and not ends:
            problem = "no line end: cut short"
        problems.append(problem)
    return RowLayout(header, body, problems, header[n_base:], checksum, ends)


def read_records(directory: str | Path) -> tuple[Any, list[str]]:
    """The sound rows of a record as a pandas DataFrame, and one warning per problem: a
    damaged row (left out), an empty or header-only file."""
    import pandas as pd

    path = Path(directory) / EVALUATIONS_FILE
    where = f"{Path(directory).parent.name}/{Path(directory).name}"
    if not path.exists():
        return pd.DataFrame(), [f"{where}: no {EVALUATIONS_FILE}"]
    text = path.read_text()
    if not text.strip():
        return pd.DataFrame(), [f"{where}: {EVALUATIONS_FILE} is empty (not even its header)"]
    layout = check_layout(text, read_checksums(Path(directory)), path)
    if not layout.body:
        return pd.read_csv(io.StringIO(text)), [
            f"{where}: {EVALUATIONS_FILE} holds no evaluation (header only)"]
    if all(problem is None for problem in layout.problems):
        return pd.read_csv(io.StringIO(text)), []  # no row to leave out: the text as it is
    notes = []
    out = io.StringIO()
    w = csv.writer(out)
    w.writerow(layout.header)
    for k, row in enumerate(layout.body):
        if layout.problems[k] is None:
            w.writerow(row)
        else:
            notes.append(f"{where}: row {k + 2} of {EVALUATIONS_FILE} is damaged "
                         f"({layout.problems[k]}) and left out")
    out.seek(0)
    return pd.read_csv(out), notes


def read_evaluations(directory: str | Path) -> Any:
    """The sound evaluations of a record as a pandas DataFrame (:func:`read_records`
    without its warnings)."""
    return read_records(directory)[0]
