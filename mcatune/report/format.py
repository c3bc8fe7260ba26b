"""Numbers as the report's tables show them; shared by the report, the result views, and
``compare`` / ``sensitivity`` pages (imports nothing of mcatune)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def fmt(v: Any, digits: int = 4) -> str:
    """A number for a table: ``digits`` significant digits, '-' for None/NaN."""
    if v is None:
        return "-"
    if isinstance(v, int | np.integer) and not isinstance(v, bool):
        return str(int(v))
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if math.isnan(f):
        return "-"
    if math.isinf(f):
        return "inf" if f > 0 else "-inf"
    return f"{f:.{digits}g}"


__all__ = ["fmt"]
