"""OMCT-style criteria as data: gain and phase ranges per test and frequency, the check of an
:class:`~mcatune.frequency.omct_result.OmctResult` against them, a penalty the tuner can add to the
fitness, and Sinacori-style fidelity at 1 rad/s.

The ranges are supplied by the user in a TOML file (format in ``default_criteria.toml``,
shipped as :data:`DEFAULT_CRITERIA_PATH`: an *approximate* placeholder set, not the ICAO 9625
envelopes, which are not public here). Every criteria file states where its ranges come
from and whether they are approximate (``[criteria] reference`` and ``approximate``, both
required): the report shows the source, and the verdict judges against exact, sourced
ranges only (:attr:`Criteria.counts`). The Sinacori bands carry their source too
(:data:`SINACORI_SOURCE`, approximate).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from pydantic import BaseModel, ConfigDict, ValidationError

from mcatune.errors import ConfigError
from mcatune.frequency.omct_catalog import TESTS_BY_ID, select_tests
from mcatune.frequency.omct_result import OmctResult

DEFAULT_CRITERIA_PATH = Path(__file__).resolve().parent / "default_criteria.toml"
"""The shipped default ranges (approximate; see the file's header)."""

BOUNDS = ("gain_min", "gain_max", "phase_min_deg", "phase_max_deg")

PHASE_UNIT_DEG = 90.0
"""Phase error (deg) that counts as much as a 100 % gain error in :func:`criteria_penalty`."""

SINACORI_TESTS = ("pitch", "roll", "yaw", "surge", "sway", "heave")
"""The tests with an ideal gain of 1 and phase of 0, rated by :func:`sinacori_fidelity`."""

SINACORI_SOURCE = ("after Sinacori (1977), NASA CR-152066, and Schroeder (1999), Helicopter "
                   "flight simulation motion platform requirements, NASA/TP-1999-208766: the "
                   "band edges as commonly quoted, not read in either report (approximate)")
"""Where the Sinacori bands of :func:`sinacori_class` come from (shown with them)."""

SINACORI_APPROXIMATE = True
"""The Sinacori band edges are not verified against the original charts: information only
(the verdict does not use them)."""

REQUIRED_HEAD_KEYS = {
    "reference": "where the ranges come from (a publication and its table, a standard, an "
                 "acceptance test; or that they are placeholders)",
    "approximate": "true or false: whether the ranges are approximate",
}
"""The ``[criteria]`` keys every criteria file must state (:func:`load_criteria`)."""


@dataclass(frozen=True)
class TestRange:
    """Bounds of one test on a frequency grid (NaN = no bound at that point)."""

    frequency_rad_s: np.ndarray
    gain_min: np.ndarray
    gain_max: np.ndarray
    phase_min_deg: np.ndarray
    phase_max_deg: np.ndarray

    def at(self, omega_rad_s: np.ndarray) -> dict[str, np.ndarray]:
        """Bounds at ``omega_rad_s``: linear in log(frequency) between grid points, NaN
        outside the grid (and wherever a neighbouring grid bound is NaN)."""
        w = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
        lw, grid = np.log(w), np.log(self.frequency_rad_s)
        out = {}
        for name in BOUNDS:
            vals = getattr(self, name)
            res = np.full(w.shape, np.nan)
            inside = (lw >= grid[0] - 1e-9) & (lw <= grid[-1] + 1e-9)
            if grid.size == 1:
                res[inside] = vals[0]
            elif np.any(inside):
                x = np.clip(lw[inside], grid[0], grid[-1])
                j = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, grid.size - 2)
                t = (x - grid[j]) / (grid[j + 1] - grid[j])
                lo, hi = vals[j], vals[j + 1]
                v = lo + t * (hi - lo)
                # exactly on a grid point: take that point's value even if the neighbour is NaN
                v = np.where(np.isclose(t, 0.0, atol=1e-9), lo, v)
                v = np.where(np.isclose(t, 1.0, atol=1e-9), hi, v)
                res[inside] = v
            out[name] = res
        return out


@dataclass(frozen=True)
class Criteria:
    """Ranges per OMCT test id, with the file's name, note and whether they are approximate."""

    ranges: Mapping[str, TestRange]
    name: str = ""
    approximate: bool = True
    note: str = ""
    source: Path | None = None
    reference: str = ""
    """Where the ranges come from (a publication, a standard and its table, a vendor's
    acceptance test): the file's ``[criteria] reference``. Empty: unknown provenance."""

    @property
    def counts(self) -> bool:
        """Whether the verdict may judge against these ranges: not marked approximate, and
        of named provenance (a ``reference``). Otherwise the OMCT line is information."""
        return not self.approximate and bool(self.reference.strip())

    def bounds(self, test: str, omega_rad_s: np.ndarray) -> dict[str, np.ndarray]:
        """Bounds of ``test`` at ``omega_rad_s`` (all NaN for a test without a range)."""
        w = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
        if test not in self.ranges:
            return {name: np.full(w.shape, np.nan) for name in BOUNDS}
        return self.ranges[test].at(w)


class _Strict(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid")


class _CriteriaHead(_Strict):
    name: str | None = None
    approximate: bool = True
    reference: str = ""
    note: str = ""
    frequencies_rad_s: list[float] | None = None


class _TestTable(_Strict):
    frequencies_rad_s: list[float] | None = None
    gain_min: list[float] | None = None
    gain_max: list[float] | None = None
    phase_min_deg: list[float] | None = None
    phase_max_deg: list[float] | None = None


class CriteriaFile(_Strict):
    """The schema of a criteria TOML (types; the grid lengths, orders and test ids are
    checked by :func:`load_criteria` after it)."""

    criteria: _CriteriaHead = _CriteriaHead()
    tests: dict[str, _TestTable] = {}


_EXPECTED = {"float_type": "a number (nan for no bound)", "bool_type": "true or false",
             "list_type": "an array of numbers", "string_type": "a string",
             "model_type": "a table", "dict_type": "a table", "extra_forbidden": "no such key"}


def _schema_error(exc: ValidationError, data: Mapping, path: Path) -> ConfigError:
    """pydantic's first error as one line: file, [table] key[index], expected, got."""
    err = exc.errors(include_url=False)[0]
    loc = [str(x) if not isinstance(x, int) else x for x in err["loc"]]
    node: object = data
    for part in loc:
        node = node[part] if isinstance(node, (Mapping, list)) else None
    tables = [x for x in loc if isinstance(x, str)]
    table, key = ".".join(tables[:-1]) or tables[0], tables[-1]
    index = "".join(f"[{x}]" for x in loc if isinstance(x, int))
    where = f"[{table}] {key}{index}" if len(tables) > 1 else f"[{table}]"
    if err["type"] == "extra_forbidden":
        return ConfigError(f"{path}: {where}: unknown key")
    expected = _EXPECTED.get(err["type"], err["msg"].lower())
    return ConfigError(f"{path}: {where}: expected {expected}, got {node!r}")


def load_criteria(path: Path | str | None = None) -> Criteria:
    """Read criteria from a TOML file (``None``: the shipped approximate default set).

    Raises :class:`~mcatune.errors.ConfigError` (one line naming the file and the key) for a
    missing or empty ``[criteria] reference`` or a missing ``approximate``, an unknown test,
    a missing grid, arrays
    of the wrong length, non-increasing frequencies or a minimum above its maximum.
    """
    path = Path(path) if path is not None else DEFAULT_CRITERIA_PATH
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"criteria file not found: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    head = data.get("criteria", {})
    for key, what in REQUIRED_HEAD_KEYS.items():
        if not isinstance(head, Mapping) or key not in head:
            raise ConfigError(f"{path}: [criteria] {key}: missing; every criteria file states "
                              f"it ({what})")
    try:
        CriteriaFile.model_validate(data)
    except ValidationError as exc:
        raise _schema_error(exc, data, path) from None
    if not head["reference"].strip():
        raise ConfigError(f"{path}: [criteria] reference: empty; state "
                          f"{REQUIRED_HEAD_KEYS['reference']}")
    default_grid = head.get("frequencies_rad_s")
    tests = data.get("tests", {})
    if not isinstance(tests, dict) or not tests:
        raise ConfigError(f"{path}: no [tests.<id>] tables")
    ranges: dict[str, TestRange] = {}
    for test_id, table in tests.items():
        if test_id not in TESTS_BY_ID:
            valid = ", ".join(TESTS_BY_ID)
            raise ConfigError(f"{path}: unknown OMCT test {test_id!r} (tests: {valid})")
        ranges[test_id] = _test_range(path, test_id, table, default_grid)
    return Criteria(
        ranges=ranges,
        name=str(head.get("name", path.stem)),
        approximate=bool(head["approximate"]),
        note=str(head.get("note", "")),
        source=path,
        reference=str(head["reference"]),
    )


def _test_range(path: Path, test_id: str, table: dict, default_grid) -> TestRange:
    where = f"{path}: [tests.{test_id}]"
    grid = table.get("frequencies_rad_s", default_grid)
    if grid is None:
        raise ConfigError(f"{where}: no frequencies_rad_s (here or in [criteria])")
    grid = np.asarray(grid, dtype=float)
    if grid.ndim != 1 or grid.size == 0 or np.any(grid <= 0) or np.any(np.diff(grid) <= 0):
        raise ConfigError(f"{where}: frequencies_rad_s must be positive and increasing")
    vals = {}
    for name in BOUNDS:
        v = np.asarray(table.get(name, [math.nan] * grid.size), dtype=float)
        if v.shape != grid.shape:
            raise ConfigError(f"{where}: {name} has {v.size} values, the grid {grid.size}")
        vals[name] = v
    for lo, hi in (("gain_min", "gain_max"), ("phase_min_deg", "phase_max_deg")):
        bad = vals[lo] > vals[hi]
        if np.any(bad):
            w = grid[np.argmax(bad)]
            raise ConfigError(f"{where}: {lo} > {hi} at {w:g} rad/s")
    unknown = sorted(set(table) - set(BOUNDS) - {"frequencies_rad_s"})
    if unknown:
        raise ConfigError(f"{where}: unknown keys {', '.join(unknown)}")
    return TestRange(grid, **vals)


def check(result: OmctResult, criteria: Criteria) -> pd.DataFrame:
    """Each point of ``result`` against ``criteria``.

    Columns: ``test number label frequency_rad_s gain phase_deg``, the four bounds,
    ``phase_checked_deg`` (the phase on the 360-deg branch closest to its range),
    ``gain_in``, ``phase_in``, ``in_range`` (NA where the point has no bound at all) and
    ``distance``: ``d_gain + d_phase`` with ``d_gain = (gain_min - gain)/gain_min`` below the
    range, ``(gain - gain_max)/gain_max`` above it (relative; an absolute distance when the
    violated bound is 0), ``d_phase`` = degrees outside the range / :data:`PHASE_UNIT_DEG`.
    """
    pts = result.points
    frames = []
    for test_id, grp in pts.groupby("test", sort=False):
        w = grp["frequency_rad_s"].to_numpy(dtype=float)
        b = criteria.bounds(str(test_id), w)
        g = grp["gain"].to_numpy(dtype=float)
        p = grp["phase_deg"].to_numpy(dtype=float)
        d_gain, gain_in = _gain_distance(g, b["gain_min"], b["gain_max"])
        p_eff, d_phase_deg, phase_in = _phase_distance(p, b["phase_min_deg"], b["phase_max_deg"])
        has_bound = np.any(np.isfinite(np.vstack([b[n] for n in BOUNDS])), axis=0)
        in_range = pd.array(
            [bool(gi and pi) if hb else pd.NA
             for gi, pi, hb in zip(gain_in, phase_in, has_bound, strict=True)],
            dtype="boolean",
        )
        frames.append(pd.DataFrame({
            "test": grp["test"].to_numpy(), "number": grp["number"].to_numpy(),
            "label": grp["label"].to_numpy(), "frequency_rad_s": w, "gain": g, "phase_deg": p,
            **b, "phase_checked_deg": p_eff, "gain_in": gain_in, "phase_in": phase_in,
            "in_range": in_range, "distance": d_gain + d_phase_deg / PHASE_UNIT_DEG,
        }, index=grp.index))
    if not frames:
        return pd.DataFrame()
    return pd.concat(frames).loc[pts.index]


def omct_frame(result: OmctResult, criteria: Criteria | None = None) -> pd.DataFrame:
    """``result.points`` (every column, FMU diagnosis included) plus ``in_range`` (True/False;
    NA where ``criteria`` is None or has no range at that point) and, with criteria, the four
    bounds of :func:`check`."""
    df = result.points.copy()
    if criteria is None:
        df["in_range"] = pd.array([pd.NA] * len(df), dtype="boolean")
        return df
    chk = check(result, criteria)
    for col in (*BOUNDS, "in_range"):
        df[col] = chk[col].to_numpy()
    df["in_range"] = df["in_range"].astype("boolean")
    return df


def point_distances(gain: np.ndarray, phase_deg: np.ndarray,
                    bounds: Mapping[str, np.ndarray]) -> np.ndarray:
    """:func:`check`'s ``distance`` of each point from its bounds (``Criteria.bounds``),
    without the table: what the evaluation's OMCT penalty sums
    (:class:`~mcatune.frequency.omct.OmctPenalty`)."""
    d_gain, _ = _gain_distance(gain, bounds["gain_min"], bounds["gain_max"])
    _, d_phase_deg, _ = _phase_distance(phase_deg, bounds["phase_min_deg"],
                                        bounds["phase_max_deg"])
    return d_gain + d_phase_deg / PHASE_UNIT_DEG


def _gain_distance(g: np.ndarray, gmin: np.ndarray, gmax: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    below = np.isfinite(gmin) & (g < gmin)
    above = np.isfinite(gmax) & (g > gmax)
    d = np.zeros_like(g)
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(below, (gmin - g) / np.where(gmin > 0, gmin, 1.0), d)
        d = np.where(above, (g - gmax) / np.where(gmax > 0, gmax, 1.0), d)
    bad = ~np.isfinite(g) & (np.isfinite(gmin) | np.isfinite(gmax))
    d = np.where(bad, 1.0, d)
    return d, ~(below | above | bad)


def _phase_distance(p: np.ndarray, pmin: np.ndarray, pmax: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Degrees outside [pmin, pmax] on the closest 360-deg branch (NaN phase: outside by
    180 deg where there is a bound, e.g. a zero gain)."""
    lo = np.where(np.isfinite(pmin), pmin, -np.inf)
    hi = np.where(np.isfinite(pmax), pmax, np.inf)
    shifts = 360.0 * np.arange(-3, 4)
    cand = p[:, None] + shifts[None, :]
    dist = np.maximum(lo[:, None] - cand, 0.0) + np.maximum(cand - hi[:, None], 0.0)
    with np.errstate(invalid="ignore"):
        best = np.argmin(np.where(np.isnan(dist), np.inf, dist), axis=1)
    rows = np.arange(p.size)
    p_eff = cand[rows, best]
    d = dist[rows, best]
    bounded = np.isfinite(pmin) | np.isfinite(pmax)
    d = np.where(np.isnan(p) & bounded, 180.0, np.where(np.isnan(d), 0.0, d))
    p_eff = np.where(bounded, p_eff, p)
    return p_eff, d, d == 0.0


def criteria_penalty(result: OmctResult, criteria: Criteria) -> float:
    """Sum of :func:`check`'s ``distance`` over all points: 0 when every point is in range,
    otherwise the summed relative gain excess plus phase excess in units of 90 deg. The
    tuner can add ``weight * penalty`` to the fitness (a soft constraint) or require 0."""
    chk = check(result, criteria)
    return float(chk["distance"].sum()) if len(chk) else 0.0


def phase_distortion_deg(phase_deg: float) -> float:
    """|phase| on the branch closest to 0 deg (the distortion against an ideal cue)."""
    return float(abs((phase_deg + 180.0) % 360.0 - 180.0))


def sinacori_fidelity(result: OmctResult, omega_rad_s: float = 1.0) -> dict[str, str]:
    """Sinacori-style fidelity of tests 1-6 at 1 rad/s: ``"high"`` when 0.8 <= gain <= 1 and
    phase distortion < 10 deg; ``"medium"`` when, otherwise, 0.4 <= gain <= 1 and distortion
    < 30 deg (the medium band of the gain-phase chart); ``"low"`` otherwise, gains above 1
    (over-cueing, off the chart) included. Off-grid, gain and phase are interpolated in
    log(frequency) between the two neighbouring points."""
    out = {}
    pts = result.points
    for test in select_tests([t for t in SINACORI_TESTS if t in set(pts["test"])]):
        grp = pts[pts["test"] == test.id].sort_values("frequency_rad_s")
        w = grp["frequency_rad_s"].to_numpy(dtype=float)
        if not (w.min() - 1e-9 <= omega_rad_s <= w.max() + 1e-9):
            continue
        lw = np.log(w)
        g = float(np.interp(np.log(omega_rad_s), lw, grp["gain"].to_numpy(dtype=float)))
        p = float(np.interp(np.log(omega_rad_s), lw, grp["phase_deg"].to_numpy(dtype=float)))
        out[test.id] = sinacori_class(g, phase_distortion_deg(p))
    return out


def sinacori_class(gain: float, phase_distortion: float) -> str:
    """The Sinacori band of one (gain, phase distortion in deg) pair."""
    tol = 1e-9
    if not (np.isfinite(gain) and np.isfinite(phase_distortion)):
        return "low"
    if 0.8 - tol <= gain <= 1.0 + tol and phase_distortion < 10.0:
        return "high"
    if 0.4 - tol <= gain <= 1.0 + tol and phase_distortion < 30.0:
        return "medium"
    return "low"
