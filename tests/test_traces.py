"""Trace loading: validation errors name file, column and row; resampling; round trips."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mcatune.conventions import MOTION, G
from mcatune.errors import TraceError
from mcatune.signals.traces import (
    MAX_ANGULAR_VELOCITY_RAD_S,
    MAX_SPECIFIC_FORCE_M_S2,
    Trace,
    TraceResampledWarning,
    TraceWarning,
    load_trace,
    save_trace,
    trace_from_arrays,
)

HEADER = "time," + ",".join(MOTION)
REPO_TRACE = Path(__file__).resolve().parents[1] / "traces" / "table2_sine.csv"


def _motion(t):
    m = np.zeros((t.size, 6))
    m[:, 1] = 3.0 * np.sin(2 * np.pi * t)
    m[:, 2] = G
    m[:, 5] = 0.1 * np.cos(t)
    return m


def _write(tmp_path, lines, name="trace.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def _rows(n=5, dt=0.01):
    return [f"{k * dt:.6g},0,1.5,{G},0,0,0.01" for k in range(n)]


def test_load_valid_csv(tmp_path):
    path = _write(tmp_path, [HEADER, *_rows(5)])
    trace = load_trace(path)
    assert isinstance(trace, Trace)
    assert trace.name == "trace"
    assert trace.motion.shape == (5, 6)
    assert trace.dt_s == pytest.approx(0.01)
    assert trace.duration_s == pytest.approx(0.04)
    assert trace.notes == ()
    np.testing.assert_allclose(trace.column("f_z"), G)
    np.testing.assert_allclose(trace.column("time"), [0, 0.01, 0.02, 0.03, 0.04])
    assert not trace.motion.flags.writeable
    frame = trace.to_frame()
    assert list(frame.columns) == ["time", *MOTION]
    with pytest.raises(TraceError, match="no column 'f_q'"):
        trace.column("f_q")


def test_repository_table2_trace_loads():
    trace = load_trace(REPO_TRACE)
    assert trace.n_samples == 1001 and trace.dt_s == pytest.approx(0.01)
    assert np.max(np.abs(trace.column("f_y"))) == pytest.approx(3.0, rel=1e-3)


def test_header_spaces_comments_and_extra_columns(tmp_path):
    header = "# from a test\n# second comment\ntime, f_x, f_y, f_z, w_x, w_y, w_z, speed"
    rows = [r + ",12.5" for r in _rows(4)]
    trace = load_trace(_write(tmp_path, [header, *rows]))
    assert trace.n_samples == 4
    assert any("speed" in note for note in trace.notes)


@pytest.mark.parametrize(
    "column, bad, expected",
    [
        ("f_y", "nan", r"column 'f_y', data row 3 \(CSV line 4\): value is empty or NaN"),
        ("f_y", "", r"column 'f_y', data row 3 \(CSV line 4\): value is empty or NaN"),
        ("w_x", "inf", r"column 'w_x', data row 3 \(CSV line 4\): value is infinite"),
        ("f_x", "abc", r"column 'f_x', data row 3 \(CSV line 4\): not a number: 'abc'"),
        ("f_x", str(MAX_SPECIFIC_FORCE_M_S2 * 1.01), r"column 'f_x', data row 3 .*exceeds"),
        ("w_z", str(-MAX_ANGULAR_VELOCITY_RAD_S * 2), r"column 'w_z', data row 3 .*exceeds"),
    ],
)
def test_bad_value_names_file_column_and_row(tmp_path, column, bad, expected):
    rows = [r.split(",") for r in _rows(5)]
    rows[2][["time", *MOTION].index(column)] = bad
    path = _write(tmp_path, [HEADER, *[",".join(r) for r in rows]])
    with pytest.raises(TraceError, match=expected) as info:
        load_trace(path)
    assert str(path) in str(info.value)


def test_row_numbers_count_comment_lines(tmp_path):
    rows = _rows(5)
    rows[3] = rows[3].replace("1.5", "x", 1)
    path = _write(tmp_path, ["# note", HEADER, *rows])
    with pytest.raises(TraceError, match=r"data row 4 \(CSV line 6\)"):
        load_trace(path)


def test_missing_columns(tmp_path):
    path = _write(
        tmp_path, ["time,f_x,f_y,w_x,w_y,w_z", "0,0,0,0,0,0", "0.1,0,0,0,0,0", "0.2,0,0,0,0,0"]
    )
    with pytest.raises(TraceError, match=r"missing column\(s\) f_z"):
        load_trace(path)


def test_duplicate_column(tmp_path):
    path = _write(tmp_path, [HEADER + ",f_y", *[r + ",0" for r in _rows(4)]])
    with pytest.raises(TraceError, match="'f_y' appears more than once"):
        load_trace(path)


@pytest.mark.parametrize("bad_time, line", [("0.01", 4), ("0.005", 4)])
def test_non_monotonic_time(tmp_path, bad_time, line):
    rows = _rows(5)
    rows[2] = bad_time + rows[2][rows[2].index(",") :]
    path = _write(tmp_path, [HEADER, *rows])
    with pytest.raises(TraceError, match=rf"'time', data row 3 \(CSV line {line}\).*increas"):
        load_trace(path)


def test_missing_file_empty_file_and_too_short(tmp_path):
    with pytest.raises(TraceError, match="no such trace file"):
        load_trace(tmp_path / "nope.csv")
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(TraceError, match="empty"):
        load_trace(tmp_path / "empty.csv")
    with pytest.raises(TraceError, match="at least"):
        load_trace(_write(tmp_path, [HEADER, *_rows(2)]))


def test_blank_line_inside_is_reported_trailing_ignored(tmp_path):
    rows = _rows(5)
    path = _write(tmp_path, [HEADER, *rows[:2], "", *rows[2:], "", ""])
    with pytest.raises(TraceError, match=r"data row 3 \(CSV line 4\)"):
        load_trace(path)
    assert load_trace(_write(tmp_path, [HEADER, *rows, "", ""], "ok.csv")).n_samples == 5


def test_rounded_timestamps_are_snapped_not_resampled(tmp_path):
    # 60 Hz written with 4 decimals: steps 0.0166/0.0167, well within 1 % of a step
    rows = [f"{k / 60:.4f},0,1.5,{G},0,0,0" for k in range(61)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        trace = load_trace(_write(tmp_path, [HEADER, *rows]))
    assert trace.n_samples == 61
    np.testing.assert_allclose(np.diff(trace.time_s), 1 / 60, rtol=1e-12)
    assert any("snapped" in n for n in trace.notes)


def test_non_uniform_sampling_is_resampled_with_warning(tmp_path):
    t = np.array([0.0, 0.01, 0.02, 0.035, 0.04, 0.05, 0.07, 0.08])
    m = _motion(t)
    m[:, 0] = 2.0 * t  # linear: interpolation is exact
    lines = [HEADER] + [
        ",".join(repr(float(v)) for v in (tk, *row)) for tk, row in zip(t, m, strict=True)
    ]
    with pytest.warns(TraceResampledWarning, match="resampled"):
        trace = load_trace(_write(tmp_path, lines))
    np.testing.assert_allclose(trace.time_s, np.arange(9) * 0.01, atol=1e-15)
    np.testing.assert_allclose(trace.column("f_x"), 2.0 * trace.time_s, atol=1e-12)
    assert any("resampled" in n for n in trace.notes)


def test_gravity_missing_gives_warning_and_note():
    t = np.arange(10) * 0.01
    m = np.zeros((10, 6))
    with pytest.warns(TraceWarning, match="mean f_z"):
        trace = trace_from_arrays(t, m, "no_gravity")
    assert any("f_z" in n for n in trace.notes)


def test_trace_from_arrays_same_checks():
    t = np.arange(10) * 0.01
    m = _motion(t)
    trace = trace_from_arrays(t, m, "sine")
    np.testing.assert_array_equal(trace.motion, m)
    m[4, 3] = np.nan
    with pytest.raises(TraceError, match=r"trace 'sine': column 'w_x', sample 5 \(1-based\)"):
        trace_from_arrays(t, m, "sine")
    with pytest.raises(TraceError, match="shape"):
        trace_from_arrays(t, m[:, :5], "sine")
    with pytest.raises(TraceError, match="sample 3.*increas"):
        trace_from_arrays(np.array([0, 0.01, 0.01, 0.03, 0.04]), _motion(np.zeros(5)), "sine")


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_save_load_round_trip_is_exact(tmp_path, suffix):
    t = np.arange(200) * 0.01
    trace = trace_from_arrays(t, _motion(t) + 1e-3 * np.pi, "rt", notes=("made in a test",))
    path = save_trace(trace, tmp_path / f"rt{suffix}")
    back = load_trace(path)
    np.testing.assert_array_equal(back.motion, trace.motion)
    np.testing.assert_array_equal(back.time_s, trace.time_s)
    assert back.name == "rt"


def test_parquet_errors_name_rows(tmp_path):
    t = np.arange(5) * 0.01
    frame = pd.DataFrame(_motion(t), columns=list(MOTION))
    frame.insert(0, "time", t)
    frame.loc[1, "w_y"] = np.inf
    path = tmp_path / "bad.parquet"
    frame.to_parquet(path)
    with pytest.raises(TraceError, match=r"bad.parquet: column 'w_y', data row 2"):
        load_trace(path)


# --- the CSV reader without pandas (issue 26: a worker process loads its trace with it) ---


def _pandas_columns(path: Path) -> tuple[list[str], np.ndarray]:
    """A CSV as the pandas reader reads it (the path every CSV took before)."""
    from mcatune.signals.traces import csv_row_label, numeric_column, read_csv_table

    frame, first = read_csv_table(path)
    names = list(frame.columns)
    return names, np.column_stack([numeric_column(frame, c, str(path), csv_row_label(first))
                                   for c in names])


def test_plain_csv_reads_every_bundled_trace_bit_for_bit_as_pandas():
    from mcatune.signals.traces import _plain_csv

    paths = sorted((Path(__file__).resolve().parents[1] / "traces").glob("*.csv"))
    assert len(paths) >= 4
    for path in paths:
        plain = _plain_csv(path)
        assert plain is not None, path
        names, cells = _pandas_columns(path)
        assert plain[0] == names and plain[2] == 2
        assert cells.shape == plain[1].shape
        assert np.array_equal(cells.view(np.int64), plain[1].view(np.int64)), path


def test_plain_csv_reads_random_full_precision_cells_exactly(tmp_path):
    from mcatune.signals.traces import _plain_csv

    rng = np.random.default_rng(7)
    x = rng.normal(size=(3000, 7)) * 10.0 ** rng.integers(-12, 6, size=(3000, 7))
    path = tmp_path / "r.csv"
    pd.DataFrame(x, columns=["time", *MOTION]).to_csv(path, index=False, float_format="%.17g")
    names, cells, _ = _plain_csv(path)
    assert np.array_equal(cells, x)  # every double back exactly, as written
    assert np.array_equal(cells, _pandas_columns(path)[1])


@pytest.mark.parametrize("body", [
    "0,0,0,9.81,0,0,0\n\n0.1,0,0,9.81,0,0,0\n",  # a blank line inside: an error at its line
    "0,0,0,9.81,0,0,0\n0.1,0,x,9.81,0,0,0\n",  # not a number
    "0,0,0,9.81,0,0,0\n0.1,0,0,9.81,0,0\n",  # a field short
    '0,0,0,9.81,0,0,0\n0.1,"0",0,9.81,0,0,0\n',  # quoted
    "0, 0,0,9.81,0,0,0\n0.1,0,0,9.81,0,0,0\n",  # a blank in a row
])
def test_unusual_csv_goes_to_the_pandas_reader_with_its_messages(tmp_path, body):
    """Anything but the plain form is read as before (pandas), errors and all."""
    from mcatune.signals.traces import _plain_csv

    path = tmp_path / "u.csv"
    path.write_text(HEADER + "\n" + body + "0.2,0,0,9.81,0,0,0\n")
    assert _plain_csv(path) is None


def test_comment_lines_and_trailing_blank_lines_read_like_pandas(tmp_path):
    from mcatune.signals.traces import _plain_csv

    t = np.arange(50) * 0.01
    rows = "\n".join(f"{float(v)!r},0.1,0.2,9.8,0.01,0.02,{float(v) / 3!r}" for v in t)
    path = tmp_path / "c.csv"
    path.write_text(f"# written by an old version\n# dt 0.01\n{HEADER}\n{rows}\n\n\n")
    names, cells, first = _plain_csv(path)
    assert first == 4 and cells.shape == (50, 7)
    assert np.array_equal(cells, _pandas_columns(path)[1])
    a = load_trace(path)
    assert np.allclose(a.time_s, t, rtol=0, atol=1e-15)  # the grid, snapped
    assert np.array_equal(a.motion[:, 5], t / 3)
