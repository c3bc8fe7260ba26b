"""Any CSV (or other single-character delimited) file: read as written, mapped by a TOML."""

from __future__ import annotations

from pathlib import Path

from mcatune.signals.import_spec import RawTable
from mcatune.signals.traces import _csv_row_label, _read_csv


def read(path: Path, delimiter: str = ",") -> RawTable:
    """Columns and rows of a delimited file; ``#`` lines before the header are comments."""
    frame, first_data_line = _read_csv(path, required=(), delimiter=delimiter)
    return RawTable(frame, _csv_row_label(first_data_line), header_line=first_data_line - 1)
