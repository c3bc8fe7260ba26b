"""Resume after damage to a record (issue 24, item 6): every sound row around a damaged one
is kept byte for byte, only the damaged row is dropped and evaluated again, and a
RecordWarning names the file and the row, whatever the damage: a cut inside an earlier
row, a cut across rows, the last character and line end cut, whole rows lost (at the end
or in the middle), a garbage byte, a duplicated row, a cut checksum file.

Each case is a real run (the analytic spec in an isolated worker process, some of its
evaluations failing), stopped part way as a kill leaves it, damaged, resumed to the same
budget and compared with the same run never interrupted."""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path

import pytest
from analytic_spec import AnalyticSpec

from mcatune.fmu.parameters import Parameter
from mcatune.tuning.executors import SerialExecutor
from mcatune.tuning.objective import batch_objective
from mcatune.tuning.optimizers import Budget, make_optimizer, minimize
from mcatune.tuning.record_file import (
    CHECKSUM_FILE,
    EVALUATIONS_FILE,
    RecordWarning,
    read_records,
)
from mcatune.tuning.records import SearchRecord
from mcatune.tuning.space import SearchSpace

SPACE = SearchSpace((Parameter("a", -10.0, 10.0, 1.0), Parameter("b", -10.0, 10.0, 1.0)))
CONFIG = '[tune]\noptimizer = "ga"\nseed = 5\n'
SPEC = AnalyticSpec("sphere", fail_above=120.0)  # some rows record a failure
FIRST, TOTAL = 40, 80  # evaluations before the interruption; the run's whole budget


def _search(directory: Path, n: int, *, resume: bool = False, finish: bool = True):
    """Run the GA to ``n`` evaluations (a new record, or resumed); unfinished when
    ``finish`` is False, as a killed run leaves it."""
    if resume:
        record = SearchRecord.resume(directory, SPACE, CONFIG)
    else:
        record = SearchRecord.create(directory, CONFIG, SPACE, optimizer="ga", seed=5)
    with record:
        opt = make_optimizer("ga", SPACE.lower, SPACE.upper, seed=5, population_size=8)
        res = minimize(batch_objective(record, SerialExecutor(), SPEC), opt,
                       Budget(max_evaluations=n))
        if finish:
            record.finish(res)
    return res


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The uninterrupted run, and a run stopped after ``FIRST`` evaluations (copied per
    test)."""
    base = tmp_path_factory.mktemp("damage")
    ref = _search(base / "ref", TOTAL)
    _search(base / "cut", FIRST, finish=False)
    return base, ref


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines(keepends=True)


def _vector(line: str) -> tuple[str, str]:
    """The free-parameter cells of a row line (``param:a``, ``param:b``)."""
    fields = line.rstrip("\n").split(",")
    return fields[9], fields[10]


def _copy(runs, tmp_path) -> tuple[Path, list[str], list[str]]:
    import shutil

    base, _ = runs
    d = tmp_path / "cut"
    shutil.copytree(base / "cut", d)
    return d, _lines(d / EVALUATIONS_FILE), _lines(d / CHECKSUM_FILE)


def _write(path: Path, lines: list[str]) -> None:
    path.write_text("".join(lines))


def _resume(runs, d: Path) -> tuple[object, list[str]]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = _search(d, TOTAL, resume=True)
    return res, [str(w.message) for w in caught if issubclass(w.category, RecordWarning)]


def _check(runs, d: Path, original: list[str], damaged_rows: list[int], said: list[str],
           res) -> None:
    """The rows of ``original`` (lines, the header first) but ``damaged_rows`` (0-based
    line numbers) are in the resumed file byte for byte and in order, ahead of the rows
    evaluated after the resume; each damaged row's vector was evaluated again (a row
    after the kept ones); the run ends where the uninterrupted one does, the record
    sound."""
    _, ref = runs
    after = _lines(d / EVALUATIONS_FILE)
    kept = [line for n, line in enumerate(original) if n not in damaged_rows]
    assert after[:len(kept)] == kept  # the sound rows byte for byte, the header with them
    new = after[len(kept):]
    for n in damaged_rows:
        if n < len(original):
            assert _vector(original[n]) in [_vector(line) for line in new]
    assert res.f == ref.f and list(res.x) == list(ref.x) and res.history == ref.history
    assert read_records(d)[1] == []
    assert said, "no warning"
    assert all(str(d / EVALUATIONS_FILE) in s for s in said)
    assert (d / (EVALUATIONS_FILE + ".damaged")).read_text() != ""  # the damaged file kept


def test_a_cut_inside_an_earlier_row_drops_that_row_only(runs, tmp_path):
    d, lines, _ = _copy(runs, tmp_path)
    original = list(lines)
    lines[6] = lines[6][:20] + "\n"  # the tail of row 6 gone, its line end kept
    _write(d / EVALUATIONS_FILE, lines)
    res, said = _resume(runs, d)
    assert len(said) == 1 and re.search(r"row 7 is damaged .*evaluated again", said[0])
    _check(runs, d, original, [6], said, res)


def test_a_cut_across_two_rows_drops_both_and_keeps_the_rest(runs, tmp_path):
    d, lines, _ = _copy(runs, tmp_path)
    original = list(lines)
    text = "".join(lines)
    start = sum(map(len, lines[:9])) + 30  # from inside row 9 to inside row 10
    end = sum(map(len, lines[:10])) + 40
    (d / EVALUATIONS_FILE).write_text(text[:start] + text[end:])
    res, said = _resume(runs, d)
    # one line of the two halves, and the checksum of one of them matched by none
    assert len(said) == 2 and "1 row(s) lost before line 11" in said[0]
    # how many fields the joined halves have depends on where the cut falls in this run's
    # numbers (wall times, worker ids): the row is what matters
    assert re.search(r"row 10 is damaged \(\d+ fields", said[1]), said[1]
    _check(runs, d, original, [9, 10], said, res)


def test_the_last_character_and_line_end_cut_is_found(runs, tmp_path):
    d, lines, _ = _copy(runs, tmp_path)
    original = list(lines)
    (d / EVALUATIONS_FILE).write_text("".join(lines)[:-2])
    res, said = _resume(runs, d)
    n = len(lines) - 1  # rows (a repeated vector is not recorded twice)
    assert len(said) == 1 and f"row {n + 1} is damaged (checksum" in said[0]
    _check(runs, d, original, [n], said, res)


def test_a_cut_at_a_row_boundary_is_found_by_the_checksum_file(runs, tmp_path):
    """A whole last row lost: the checksum file has one entry more than the rows."""
    d, lines, _ = _copy(runs, tmp_path)
    original = list(lines)
    _write(d / EVALUATIONS_FILE, lines[:-1])
    assert read_records(d)[1] == [f"{d.parent.name}/cut: {EVALUATIONS_FILE}: 1 row(s) lost "
                                  f"at the end (the checksum file has {len(lines) - 1} rows) "
                                  f"(by {CHECKSUM_FILE})"]
    res, said = _resume(runs, d)
    assert len(said) == 1 and "1 row(s) lost at the end" in said[0]
    _check(runs, d, original, [len(lines) - 1], said, res)


def test_a_row_lost_in_the_middle_is_found_and_evaluated_again(runs, tmp_path):
    d, lines, _ = _copy(runs, tmp_path)
    original = list(lines)
    _write(d / EVALUATIONS_FILE, lines[:12] + lines[13:])
    res, said = _resume(runs, d)
    assert len(said) == 1 and "1 row(s) lost before line 13" in said[0]
    _check(runs, d, original, [12], said, res)


@pytest.mark.parametrize("byte", ["digit", "quote", "newline", "nul"])
def test_a_garbage_byte_inside_a_row_drops_that_row_only(runs, tmp_path, byte):
    """A digit changed (the row still parses, its checksum does not match), a stray quote
    (which a CSV reader would let swallow the rows after it), a line end inside the row
    (two broken lines), a NUL byte."""
    d, lines, _ = _copy(runs, tmp_path)
    original = list(lines)
    row = lines[5]
    k = row.index(",", row.index(",ga,") + 4) + 3  # inside the wall time
    new = {"digit": "9" if row[k] != "9" else "8", "quote": '"', "newline": "\n",
           "nul": "\x00"}[byte]
    lines[5] = row[:k] + new + row[k + 1:]
    _write(d / EVALUATIONS_FILE, lines)
    res, said = _resume(runs, d)
    assert said and all("row 6 is damaged" in s or "row 7 is damaged" in s for s in said)
    _check(runs, d, original, [5], said, res)


def test_a_duplicated_row_is_dropped_and_not_evaluated_again(runs, tmp_path):
    d, lines, _ = _copy(runs, tmp_path)
    original = list(lines)
    _write(d / EVALUATIONS_FILE, lines[:8] + [lines[7]] + lines[8:])
    res, said = _resume(runs, d)
    assert len(said) == 1 and "row 9 is damaged (a repeat of an earlier row): dropped" in said[0]
    assert "evaluated again" not in said[0]
    _check(runs, d, original, [], said, res)
    after = _lines(d / EVALUATIONS_FILE)
    assert [_vector(x) for x in after[1:]].count(_vector(lines[7])) == 1


@pytest.mark.parametrize("cut", ["inside-an-entry", "three-entries"])
def test_a_cut_checksum_file_drops_the_rows_it_no_longer_vouches_for(runs, tmp_path, cut):
    d, lines, sums = _copy(runs, tmp_path)
    original = list(lines)
    text = "".join(sums)
    (d / CHECKSUM_FILE).write_text(text[:-4] if cut == "inside-an-entry"
                                   else "".join(sums[:-3]))
    res, said = _resume(runs, d)
    n = 1 if cut == "inside-an-entry" else 3
    assert len(said) == n
    assert all(re.search(r"row \d+ is damaged \((checksum|no checksum)", s) for s in said)
    _check(runs, d, original, list(range(len(lines) - n, len(lines))), said, res)


def test_a_row_without_its_line_end_is_kept_with_a_warning(runs, tmp_path):
    d, lines, _ = _copy(runs, tmp_path)
    (d / EVALUATIONS_FILE).write_text("".join(lines)[:-1])
    res, said = _resume(runs, d)
    assert said == [f"{d / EVALUATIONS_FILE}: the last row (line {len(lines)}) had no line end "
                    "(cut after it): it matches its checksum and is kept"]
    after = _lines(d / EVALUATIONS_FILE)
    assert after[:len(lines)] == lines  # nothing evaluated again
    _, ref = runs
    assert res.f == ref.f and res.history == ref.history


def test_damage_twice_keeps_both_copies_and_a_sound_record_warns_nothing(runs, tmp_path):
    d, lines, _ = _copy(runs, tmp_path)
    state = json.loads((d / "state.json").read_text())
    assert state["status"] == "running"
    with warnings.catch_warnings():
        warnings.simplefilter("error", RecordWarning)
        with SearchRecord.resume(d, SPACE, CONFIG) as rec:  # sound: no warning, no copy
            assert len(rec.evaluations) == len(lines) - 1
    assert not (d / (EVALUATIONS_FILE + ".damaged")).exists()
    n_rows = len(lines) - 1
    for n in (3, 4):
        lines = _lines(d / EVALUATIONS_FILE)
        lines[n] = lines[n].replace(",ga,", ",gx,", 1)
        _write(d / EVALUATIONS_FILE, lines)
        with pytest.warns(RecordWarning, match=f"row {n + 1} is damaged"):
            SearchRecord.resume(d, SPACE, CONFIG).close()
    assert ",gx," in (d / (EVALUATIONS_FILE + ".damaged")).read_text()
    assert ",gx," in (d / (EVALUATIONS_FILE + ".damaged-2")).read_text()
    assert (d / (CHECKSUM_FILE + ".damaged-2")).exists()
    assert ",gx," not in (d / EVALUATIONS_FILE).read_text()
    assert len(read_records(d)[0]) == n_rows - 2


def test_a_damaged_header_checksum_still_leaves_the_rows_checked(runs, tmp_path):
    """The header's checksum altered while the rows match theirs: not a checksum file of
    another header, so the rows are still checked (a damaged row still found) and the
    header damage is said."""
    d, lines, sums = _copy(runs, tmp_path)
    original = list(lines)
    sums[0] = "00000000\n"
    _write(d / CHECKSUM_FILE, sums)
    lines[3] = lines[3].replace(",ga,", ",gx,", 1)
    _write(d / EVALUATIONS_FILE, lines)
    notes = read_records(d)[1]
    assert "line 1 (the header) does not match its checksum" in notes[0]
    assert "row 4 of evaluations.csv is damaged" in notes[1]
    res, said = _resume(runs, d)
    assert len(said) == 2 and "the header is kept as it is" in said[0]
    assert "row 4 is damaged" in said[1]
    _check(runs, d, original, [3], said, res)
