"""Benchmark: should a search's records stay a CSV with a checksum file, or become stdlib
SQLite with the CSV as an export? (issue 23, step 4; the decision is docs/records.md.)

Both arms are the same :class:`~mcatune.tuning.records.SearchRecord` (state.json, best.json,
the cache, the background fsync), differing only in where the rows go:

- ``csv``: the record as it is: ``evaluations.csv`` and ``evaluations.crc32``, each row
  written and flushed to the OS as it arrives, fsynced with the batch's state;
- ``sqlite``: :class:`SqliteRecord` below, the rows in ``evaluations.sqlite`` (WAL journal),
  one transaction per row; ``synchronous=NORMAL`` (a committed row survives a killed
  process, the WAL is fsynced at checkpoints: the CSV's guarantee) and, as ``sqlite-full``,
  ``synchronous=FULL`` (an fsync per row).

Figures (medians of ``--repeats``; the host's load average is printed with them):

1. **append**: ``--rows`` (10,000) rows of a real tuning's width (the 53 columns of
   ``lap_p8``'s records with ``--free`` (12) free parameters: 57 columns), in batches of
   ``--batch`` (20 and 40), each batch closed by ``count_evaluations`` (the state save):
   the coordinator's CPU and wall per row, and the final ``close`` (what is left to sync);
2. **resume**: ``SearchRecord.resume`` of those 10,000 rows (read, check, parse, cache);
3. **torn writes**: (a) a writer process killed (SIGKILL) at ``--kills`` random moments
   while appending; then resume: rows the writer had reported written (``append``
   returned) that are missing, rows dropped, whether the resume went through;
   (b) the file's tail cut at a random byte (what a power loss or a full disk leaves;
   a kill cannot cut a row, each row being one ``write``): the CSV cut inside its last
   rows, the SQLite WAL cut inside its last frames; then resume, and what a user's
   ``pd.read_csv`` of the cut CSV reads;
4. **pandas**: ``pd.read_csv(<record>/evaluations.csv)`` against
   ``pd.read_sql("SELECT * FROM evaluations", sqlite3.connect(...))``, and the checked
   reader :func:`~mcatune.tuning.record_file.read_records`; the SQLite arm's CSV export.

Run from the repository root: ``.venv/bin/python benchmarks/records.py``
(``--rows 2000 --repeats 1 --kills 5`` for a quick look). Figures are printed and written to
``benchmarks/results/records.md`` (or ``--out``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import random
import signal
import sqlite3
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mcatune.fmu.parameters import Parameter  # noqa: E402
from mcatune.tuning.record_file import (  # noqa: E402
    BASE_COLUMNS,
    EVALUATIONS_FILE,
    PARAM_PREFIX,
    Evaluation,
    RecordWarning,
    read_records,
)
from mcatune.tuning.records import SearchRecord  # noqa: E402
from mcatune.tuning.space import SearchSpace  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
DB_FILE = "evaluations.sqlite"
TABLE = "evaluations"
TEXT_COLUMNS = ("optimizer", "worker", "error", "failure")
FIGURES = (
    "fidelity", "workspace_violation", "workspace_feasible", "limit_time_s",
    "peak_stroke_fraction", "peak_velocity_fraction", "peak_pose_fraction",
    "false_cue_violation", "false_cue_feasible", "false_cue_time_s", "false_cue_worst_s",
    "false_cue.w_y_s", "false_cue.w_x_s", "false_cue.w_z_s", "false_cue.f_x_s",
    "false_cue.f_y_s", "false_cue.f_z_s", "constraint_violation",
    *(f"{dof}.{m}" for dof in ("f_x", "f_y", "f_z", "w_x", "w_y", "w_z")
      for m in ("NPC", "NAAD", "AAS")),
)
"""The figure columns of a real record (``runs/lapcheck/nsga2``: lap_p8, NSGA-II)."""


def _q(name: str) -> str:
    return '"' + name.replace('"', '""') + '"'


class SqliteRecord(SearchRecord):
    """The SQLite arm: a :class:`SearchRecord` whose rows go to one table of
    ``evaluations.sqlite``, a transaction per row (what a CSV row flushed to the OS is),
    columns added with ``ALTER TABLE`` as they first arrive. Everything else (state.json,
    best.json, the cache, the lock, the background fsync) is the record's own."""

    synchronous = "NORMAL"

    def _db(self) -> sqlite3.Connection:
        con = getattr(self, "_con", None)
        if con is None:
            con = sqlite3.connect(self.directory / DB_FILE, isolation_level=None)
            con.execute("PRAGMA journal_mode=WAL")
            con.execute(f"PRAGMA synchronous={self.synchronous}")
            self._con = con
            self._table_columns: list[str] = [
                r[1] for r in con.execute(f"PRAGMA table_info({TABLE})")]
            self._stored = (con.execute(f"SELECT count(*) FROM {TABLE}").fetchone()[0]
                            if self._table_columns else 0)
        return con

    def _values(self, ev: Evaluation) -> list[Any]:
        get = ev.indicators.get
        return [ev.index, ev.optimizer, ev.batch, ev.wall_time_s, ev.worker, ev.error,
                ev.failure, ev.fitness, ev.best_fitness, *ev.x,
                *(get(c) for c in self.indicator_columns)]

    def _insert(self, ev: Evaluation) -> None:
        cols = self._columns()
        self._db().execute(
            f"INSERT INTO {TABLE} ({', '.join(map(_q, cols))}) "
            f"VALUES ({', '.join('?' * len(cols))})", self._values(ev))
        self._stored += 1

    def _write_row(self, ev: Evaluation) -> None:
        self._insert(ev)  # autocommit: one transaction per row

    def _rewrite_csv(self) -> None:
        """Create the table or add the new columns; store the rows not yet stored."""
        con = self._db()
        cols = self._columns()
        if not self._table_columns:
            decl = ", ".join(f"{_q(c)} {'TEXT' if c in TEXT_COLUMNS else 'REAL'}"
                             for c in cols)
            con.execute(f"CREATE TABLE {TABLE} ({decl})")
        else:
            for c in cols[len(self._table_columns):]:
                con.execute(f"ALTER TABLE {TABLE} ADD COLUMN {_q(c)} REAL")
        self._table_columns = cols
        for ev in self.evaluations[self._stored:]:
            self._insert(ev)

    def _load_csv(self) -> None:
        con = self._db()
        n0 = len(BASE_COLUMNS)
        n_base = n0 + self.space.dim
        cur = con.execute(f"SELECT * FROM {TABLE} ORDER BY rowid")
        self.indicator_columns = [d[0] for d in cur.description][n_base:]
        names = self.indicator_columns
        for row in cur:
            ev = Evaluation(
                index=int(row[0]), optimizer=row[1], batch=int(row[2]),
                wall_time_s=math.nan if row[3] is None else row[3], worker=row[4],
                error=row[5], failure=row[6], fitness=row[7], best_fitness=row[8],
                x=tuple(row[n0:n_base]),
                indicators={c: v for c, v in zip(names, row[n_base:], strict=True)
                            if v is not None})
            self.evaluations.append(ev)
            self._cache.setdefault(ev.x, ev)
        self.state["n_recorded"] = len(self.evaluations)

    def _flushed_row_files(self) -> tuple[Any, ...]:
        return ()

    def _close_files(self) -> None:
        self._syncer.drain()
        con = getattr(self, "_con", None)
        if con is not None:
            con.close()
            self._con = None


class SqliteFullRecord(SqliteRecord):
    """``synchronous=FULL``: the WAL fsynced at every commit (every row)."""

    synchronous = "FULL"


ARMS: dict[str, type[SearchRecord]] = {"csv": SearchRecord, "sqlite": SqliteRecord,
                                       "sqlite-full": SqliteFullRecord}


def space_of(n_free: int) -> SearchSpace:
    return SearchSpace(tuple(Parameter(f"p{k}", 0.0, 10.0, 1.0) for k in range(n_free)), {})


def rows_of(n: int, n_free: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectors, fitness values and figure values (every column a float, as a real run)."""
    rng = np.random.default_rng(seed)
    return (rng.uniform(0, 10, (n, n_free)), rng.uniform(0.5, 3.0, n) + 1e-3 * np.arange(n)[::-1],
            rng.uniform(0, 5, (n, len(FIGURES))))


def write_record(arm: str, directory: Path, X: np.ndarray, f: np.ndarray, G: np.ndarray,
                 batch: int, *, on_row: Callable[[int], None] | None = None,
                 close: bool = True) -> tuple[float, float, float, SearchRecord]:
    """Append every row, batch by batch; CPU and wall of the appends and state saves, and
    the wall of the final close, s."""
    space = space_of(X.shape[1])
    rec = ARMS[arm].create(directory, "[tune]\n", space, optimizer="ga", seed=1)
    c0, t0 = time.process_time(), time.perf_counter()
    for a in range(0, len(X), batch):
        rec.begin_batch()
        for i in range(a, min(a + batch, len(X))):
            rec.append(X[i], f[i], indicators=dict(zip(FIGURES, G[i].tolist(), strict=True)),
                       wall_time_s=0.05, worker="vm:1")
            if on_row is not None:
                on_row(i)
        rec.count_evaluations(min(batch, len(X) - a))
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    t1 = time.perf_counter()
    if close:
        rec.close()
    return cpu, wall, time.perf_counter() - t1, rec


def resume_record(arm: str, directory: Path, n_free: int) -> tuple[float, int, list[str]]:
    """Wall of a resume, the rows it holds, and its warnings."""
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RecordWarning)
        rec = ARMS[arm].resume(directory, space_of(n_free))
        wall = time.perf_counter() - t0
    n = len(rec.evaluations)
    rec.close()
    return wall, n, [str(w.message) for w in caught]


def _median(xs: list[float]) -> float:
    return float(statistics.median(xs))


def bench_append_resume(args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    """Each repetition writes and resumes every arm in turn (the load hits them alike)."""
    X, f, G = rows_of(args.rows, args.free)
    got: dict[tuple[str, int], dict[str, list[float]]] = {}
    for k in range(args.repeats):
        for batch in args.batch:
            for arm in ARMS:
                d = tmp / f"append-{arm}-{batch}-{k}"
                c, w, cl, _ = write_record(arm, d, X, f, G, batch)
                r, n, _ = resume_record(arm, d, args.free)
                assert n == args.rows, (arm, n)
                size = sum(p.stat().st_size for p in d.iterdir() if p.is_file())
                g = got.setdefault((arm, batch), {"cpu": [], "wall": [], "close": [],
                                                  "resume": [], "bytes": []})
                for key, v in zip(g, (c, w, cl, r, size), strict=True):
                    g[key].append(v)
    return {key: {"cpu_ms_per_row": 1e3 * _median(g["cpu"]) / args.rows,
                  "wall_ms_per_row": 1e3 * _median(g["wall"]) / args.rows,
                  "close_ms": 1e3 * _median(g["close"]), "resume_s": _median(g["resume"]),
                  "bytes": _median(g["bytes"])} for key, g in got.items()}


KILL_CHILD = r"""
import sys
sys.path.insert(0, sys.argv[1])
sys.path.insert(0, sys.argv[1] + "/benchmarks")
from pathlib import Path
import records as b
arm, directory, n, n_free, batch = sys.argv[2], Path(sys.argv[3]), *map(int, sys.argv[4:7])
X, f, G = b.rows_of(n, n_free)
def told(i):
    sys.stdout.write(f"{i}\n"); sys.stdout.flush()
b.write_record(arm, directory, X, f, G, batch, on_row=told)
"""


def bench_kills(args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    """SIGKILL a writer at random moments; what a resume then finds."""
    rng = random.Random(7)
    out: dict[str, Any] = {}
    for arm in ARMS:
        lost, dropped, failed, told_total = 0, 0, 0, 0
        for k in range(args.kills):
            d = tmp / f"kill-{arm}-{k}"
            p = subprocess.Popen([sys.executable, "-c", KILL_CHILD, str(ROOT), arm, str(d),
                                  str(args.rows), str(args.free), str(args.batch[0])],
                                 stdout=subprocess.PIPE, text=True)
            target = rng.randint(50, max(60, args.rows // 4))
            last = -1
            for line in p.stdout:
                last = int(line)
                if last >= target:
                    break
            p.send_signal(signal.SIGKILL)
            p.wait()
            rest = p.stdout.read().split()
            if rest:
                last = int(rest[-1])
            try:
                _, n, notes = resume_record(arm, d, args.free)
            except Exception:  # noqa: BLE001 - counted: a resume that does not go through
                failed += 1
                continue
            told_total += last + 1
            lost += max(0, last + 1 - n)
            dropped += len(notes)
        out[arm] = {"kills": args.kills, "rows_reported": told_total, "reported_lost": lost,
                    "damaged_rows_dropped": dropped, "resume_failed": failed}
    return out


def _cut_csv(d: Path, rng: random.Random) -> tuple[bool, int | str]:
    """Cut evaluations.csv at a random byte of its last 3 rows. What ``pd.read_csv`` then
    reads: whether the cut row is among its rows, and its empty cells (or the error)."""
    path = d / EVALUATIONS_FILE
    data = path.read_bytes()
    ends = [i for i, b in enumerate(data) if b == 10]
    cut = rng.randint(ends[-4] + 1, len(data) - 1)
    path.write_bytes(data[:cut])
    complete = data[:cut].count(b"\n") - 1  # whole rows left, less the header
    try:
        df = pd.read_csv(path)
    except Exception as exc:  # noqa: BLE001 - what the user sees
        return False, type(exc).__name__
    partial = len(df) > complete
    return partial, int(df.iloc[-1].isna().sum()) if partial else 0


def _frame_bytes(wal: bytes) -> int:
    """A WAL frame's size: its 24-byte header and a page (the page size is in the WAL
    header, bytes 8-12, big-endian)."""
    return 24 + int.from_bytes(wal[8:12], "big")


def _valid_frames(wal: bytes) -> int:
    """The frames of the WAL's current generation: those from the start whose salts
    (frame header bytes 8-16) are the WAL header's (bytes 16-24); frames after them are
    left over from before the last checkpoint and are ignored by SQLite."""
    size, salts, n = _frame_bytes(wal), wal[16:24], 0
    while 32 + (n + 1) * size <= len(wal) and \
            wal[32 + n * size + 8:32 + n * size + 16] == salts:
        n += 1
    return n


def bench_cuts(args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    """Cut the tail of what was written at a random byte; resume; pd.read_csv of the CSV."""
    rng = random.Random(11)
    n = min(args.rows, 2000)
    X, f, G = rows_of(n, args.free)
    out: dict[str, Any] = {}
    for arm in ("csv", "sqlite"):
        kept, failed, silent = [], 0, 0
        read_csv_rows = []
        for k in range(args.cuts):
            d = tmp / f"cut-{arm}-{k}"
            *_, rec = write_record(arm, d, X, f, G, args.batch[0], close=False)
            if arm == "csv":
                rec.close()
                rows, bad = _cut_csv(d, rng)
                read_csv_rows.append((rows, bad))
            else:
                # the files as a crash leaves them: the WAL not checkpointed, then cut
                snap = tmp / f"cut-{arm}-{k}-snap"
                snap.mkdir()
                rec.sync()  # state.json and best.json replaced (not the rows: no checkpoint)
                for p in d.iterdir():
                    if p.is_file() and not p.name.startswith("."):
                        (snap / p.name).write_bytes(p.read_bytes())
                rec.close()
                wal = snap / (DB_FILE + "-wal")
                data = wal.read_bytes()
                end = 32 + _valid_frames(data) * _frame_bytes(data)
                cut = rng.randint(max(32, end - 3 * _frame_bytes(data)), end - 1)
                wal.write_bytes(data[:cut])
                d = snap
            try:
                _, m, notes = resume_record(arm, d, args.free)
                kept.append(m)
                silent += int(m < n and not notes)
            except Exception:  # noqa: BLE001 - counted
                failed += 1
        out[arm] = {"cuts": args.cuts, "rows_written": n,
                    "rows_kept_min": min(kept) if kept else None,
                    "rows_kept_max": max(kept) if kept else None,
                    "resume_failed": failed, "loss_unreported": silent,
                    "read_csv": read_csv_rows}
    return out


def bench_pandas(args: argparse.Namespace, tmp: Path) -> dict[str, float]:
    X, f, G = rows_of(args.rows, args.free)
    d_csv, d_sql = tmp / "pd-csv", tmp / "pd-sql"
    write_record("csv", d_csv, X, f, G, args.batch[0])
    write_record("sqlite", d_sql, X, f, G, args.batch[0])
    times: dict[str, list[float]] = {k: [] for k in ("read_csv", "read_records", "read_sql",
                                                     "export_csv")}
    for _ in range(max(3, args.repeats)):
        t0 = time.perf_counter()
        a = pd.read_csv(d_csv / EVALUATIONS_FILE)
        times["read_csv"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        b, _ = read_records(d_csv)
        times["read_records"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        with sqlite3.connect(d_sql / DB_FILE) as con:
            c = pd.read_sql(f"SELECT * FROM {TABLE}", con)
        times["read_sql"].append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        with sqlite3.connect(d_sql / DB_FILE) as con, \
                open(tmp / "export.csv", "w", newline="") as fh:
            cur = con.execute(f"SELECT * FROM {TABLE}")
            w = csv.writer(fh)
            w.writerow([x[0] for x in cur.description])
            w.writerows(["" if v is None else repr(v) if isinstance(v, float) else v
                         for v in row] for row in cur)
        times["export_csv"].append(time.perf_counter() - t0)
    cols = [PARAM_PREFIX + "p0", "fitness", "fidelity"]
    assert a.shape == b.shape == c.shape, (a.shape, b.shape, c.shape)
    assert np.array_equal(a[cols].to_numpy(), c[cols].to_numpy())
    return {k: _median(v) for k, v in times.items()}


def markdown(args: argparse.Namespace, res: dict[str, Any]) -> str:
    load = ", ".join(f"{x:.1f}" for x in res["load"])
    ncol = len(BASE_COLUMNS) + args.free + len(FIGURES)
    lines = [
        "# Records: CSV with a checksum file, or SQLite? (benchmarks/records.py)", "",
        f"{args.rows:,} rows of {ncol} columns ({args.free} free parameters and the figure "
        f"columns of a real lap_p8 record), medians of {args.repeats}; load average "
        f"{load} on {os.cpu_count()} cores (other sessions running); Python "
        f"{sys.version.split()[0]}, SQLite {sqlite3.sqlite_version}.", "",
        "## Append and resume", "",
        "| arm | batch | coordinator CPU, ms/row | wall, ms/row | close, ms | resume, s "
        "| on disk, MB |", "|---|---|---|---|---|---|---|",
    ]
    for (arm, batch), r in res["append"].items():
        lines.append(f"| {arm} | {batch} | {r['cpu_ms_per_row']:.3f} | "
                     f"{r['wall_ms_per_row']:.3f} | {r['close_ms']:.1f} | {r['resume_s']:.3f} "
                     f"| {r['bytes'] / 1e6:.2f} |")
    lines += ["", "## Torn writes", "",
              f"(a) The writer killed (SIGKILL) at {args.kills} random moments while "
              "appending (batch " f"{args.batch[0]}), then resumed:", "",
              "| arm | rows reported written | of them lost | damaged rows dropped "
              "| resume failed |", "|---|---|---|---|---|"]
    for arm, r in res["kills"].items():
        lines.append(f"| {arm} | {r['rows_reported']:,} | {r['reported_lost']} | "
                     f"{r['damaged_rows_dropped']} | {r['resume_failed']} |")
    lines += ["", f"(b) The tail cut at a random byte ({args.cuts} cuts of "
              "a 2,000-row record: the CSV inside its last 3 rows, the SQLite WAL inside its "
              "last 3 frames, as a power loss or a full disk leaves them), then resumed:", "",
              "| arm | rows kept (min-max) | resume failed | loss not reported |",
              "|---|---|---|---|"]
    for arm, r in res["cuts"].items():
        lines.append(f"| {arm} | {r['rows_kept_min']:,}-{r['rows_kept_max']:,} of "
                     f"{r['rows_written']:,} | {r['resume_failed']} | {r['loss_unreported']} |")
    rc = res["cuts"]["csv"]["read_csv"]
    errors = sum(1 for _, bad in rc if isinstance(bad, str))
    whole = sum(1 for partial, bad in rc if partial and bad == 0)
    empty = sum(1 for partial, bad in rc if partial and isinstance(bad, int) and bad > 0)
    lines += ["", f"A plain `pd.read_csv` of the cut CSV: in {whole + empty} of {len(rc)} cuts "
              f"it reads the cut row as a row ({whole} with every cell filled: a number cut "
              f"short reads as another number; {empty} with empty cells), {errors} raised; "
              "`read_records` (and `Run.records()`) leave the cut row out and say so.", "",
              "## A user's pandas access", "",
              "| | s |", "|---|---|"]
    p = res["pandas"]
    lines += [f"| `pd.read_csv(record / 'evaluations.csv')` | {p['read_csv']:.3f} |",
              f"| `read_records(record)` (checksums checked) | {p['read_records']:.3f} |",
              f"| `pd.read_sql('SELECT * FROM evaluations', sqlite3.connect(...))` | "
              f"{p['read_sql']:.3f} |",
              f"| the SQLite arm's CSV export (all rows) | {p['export_csv']:.3f} |", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=10_000)
    ap.add_argument("--free", type=int, default=12)
    ap.add_argument("--batch", type=int, nargs="+", default=[20, 40])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--kills", type=int, default=20)
    ap.add_argument("--cuts", type=int, default=20)
    ap.add_argument("--out", type=Path, default=RESULTS / "records.md")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="mcatune-records-") as t:
        tmp = Path(t)
        res: dict[str, Any] = {"load": list(os.getloadavg())}
        res["append"] = bench_append_resume(args, tmp)
        res["kills"] = bench_kills(args, tmp)
        res["cuts"] = bench_cuts(args, tmp)
        res["pandas"] = bench_pandas(args, tmp)
        res["load"] = [max(a, b) for a, b in zip(res["load"], os.getloadavg(), strict=True)]
    text = markdown(args, res)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    raw = {k: v for k, v in res.items() if k != "append"}
    raw["append"] = {f"{a}/{b}": v for (a, b), v in res["append"].items()}
    args.out.with_suffix(".json").write_text(json.dumps(raw, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
