"""Any CSV (or other single-character delimited) file: read as written, mapped by a TOML."""

from __future__ import annotations

from pathlib import Path

from mcatune.signals.import_spec import RawTable
from mcatune.signals.traces import csv_row_label, read_csv_table


def read(path: Path, delimiter: str = ",") -> RawTable:
    """Columns and rows of a delimited file; ``#`` lines before the header are comments."""
    frame, first_data_line = read_csv_table(path, required=(), delimiter=delimiter)
    return RawTable(frame, csv_row_label(first_data_line), header_line=first_data_line - 1)
