"""One optimizer's search record: every evaluation appended as it happens, best so far,
resume. Storage only: rows of plain numbers in, rows out; binding an executor to the
optimizer's batches is :mod:`mcatune.tuning.objective`'s, the run folder around the
records is :class:`mcatune.runs.run.Run`'s. The file's columns, its row type and its
readers are :mod:`mcatune.tuning.record_file`'s, choosing among the rows of a
multi-objective run is :mod:`mcatune.tuning.pareto`'s, the durable writes are
:mod:`mcatune.tuning.durable`'s. Why a CSV and a checksum file, not SQLite: docs/records.md.

A record lives in ``<run>/<optimizer>/``:

- ``config.toml``: the run's (resolved) config, copied when the record is created;
- ``evaluations.csv``: one row per evaluation, appended and flushed as each result
  arrives: ``eval`` (0-based, arrival order), ``optimizer``, ``batch`` (the optimizer's
  batch or generation, 1-based), ``wall_time_s``, ``worker``, ``error``, ``failure``
  (``error``, ``crash`` or ``timeout`` for a failed evaluation, else empty), ``fitness``,
  ``best_fitness`` (best so far), one ``param:<name>`` column per free parameter, then
  the figure columns: ``fidelity`` (the indicators' combination alone) and the workspace
  figures (``workspace_violation``, ``workspace_feasible``, ``limit_time_s``,
  ``peak_stroke_fraction``, ``peak_velocity_fraction``, ``peak_pose_fraction``: see
  :mod:`mcatune.evaluation.workspace`), then the indicator cells ("<dof>.<metric>"; a flat dict per
  evaluation, nested dicts joined with "."); in a multi-trace run these are the
  aggregates over the traces, followed per trace by ``<label>.fidelity``,
  ``<label>.<workspace figure>`` and ``<label>.<dof>.<metric>`` (``docs/multitrace.md``;
  the labels are in ``state.json`` ``meta.traces``). A column appears when a value for it
  first arrives, so records written before a column existed still load and resume.
  Floats are written with ``repr`` so they read back bit for bit;
- ``evaluations.crc32``: the CRC-32 of the header line, then of each row, one per line,
  written and flushed right after the row. A row cut short by a kill (however it was cut:
  inside a field, at a field's end, without its line end) or altered does not match its
  checksum or has none. On resume a damaged row, wherever it is, is dropped with a
  :class:`RecordWarning` naming the file and the line (its vector is evaluated again;
  a repeated row is only dropped), rows lost are found from the checksums the file no
  longer has, every sound row is kept byte for byte, and the damaged file is kept
  beside as ``evaluations.csv.damaged`` (docs/records.md, "What resume does with
  damage"); readers (:func:`read_records`) leave damaged rows out and say so. Why a
  checksum and not a row count in ``state.json``: the state is saved once per batch, the
  rows one by one, so a count lags behind the file; a checksum checks each row on its
  own, and a file of its own keeps ``evaluations.csv`` a plain CSV for every reader.
  A checksum file of another header (a crash between the two replacements of a rewrite)
  leaves the rows checked by field count and the last line's end; they get their
  checksums on resume;
- ``state.json``: status (``running`` / ``finished``), seed, optimizer, free parameter
  names, evaluations, time spent, stop reasons, failures by kind (once finished; a
  ``note`` when no evaluation succeeded);
- ``best.json``: the best evaluation so far (all parameter values, fitness, fidelity,
  workspace figures, indicators; ``per_trace`` figures of a multi-trace run); in a
  multi-objective run, once finished, the row the selection rule chose (with a
  ``selection`` entry). Absent while no evaluation has succeeded;
- ``front.csv`` (multi-objective runs, written by ``finish``): the non-dominated rows,
  ``eval``, ``chosen`` (1 for the selected row), the objective columns, the violation
  column, ``fitness``, the ``param:<name>`` columns; sorted by the first objective.

Resuming: re-running with the same seed replays the optimizer deterministically; an
evaluation whose free-parameter vector is already in the file takes its values from
the file instead of being recomputed (a cache keyed by the exact vector, holding the
whole recorded row, so a multi-objective optimizer gets its objective vector back as
well as the fitness). The same cache also skips repeated vectors within a run (e.g. a
GA child identical to its parent): the fitness is a deterministic simulation. The
optimizer's state is therefore not pickled: the seed and the file are the checkpoint.

A finished run is never overwritten or appended to, except by a continuation, which
first marks it running again (:func:`reopen_finished`) and then resumes it with a larger
budget: its rows are kept, replayed and appended to. One process at a time may hold a
run (an exclusive lock on ``.lock``).
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import math
import os
import time
import warnings
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from mcatune.errors import RunError
from mcatune.tuning import pareto
from mcatune.tuning.durable import Syncer, json_text, replace_text, write_json
from mcatune.tuning.optimizers.base import OptimizeResult
from mcatune.tuning.record_file import (
    BASE_COLUMNS,
    CHECKSUM_FILE,
    EVALUATIONS_FILE,
    PARAM_PREFIX,
    Evaluation,
    RecordWarning,
    check_layout,
    flatten,
    read_record_file,
    remember_written,
    row_checksum,
)
from mcatune.tuning.space import SearchSpace

RUNNING = "running"
FINISHED = "finished"
CONFIG_FILE = "config.toml"
STATE_FILE = "state.json"
BEST_FILE = "best.json"
FRONT_FILE = "front.csv"


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int | float | np.floating | np.integer):
        return repr(float(v))
    return "" if v is None else str(v)



class SearchRecord:
    """One optimizer's search of a run, in its own folder (``<run>/<optimizer>/``), opened
    for appending (use ``create``, ``resume`` or ``open``)."""

    def __init__(self, directory: Path, space: SearchSpace, state: dict[str, Any]) -> None:
        self.directory = directory
        self.space = space
        self.state = state
        self.evaluations: list[Evaluation] = []
        self.indicator_columns: list[str] = []
        self._cache: dict[tuple[float, ...], Evaluation] = {}
        self._file: Any = None
        self._crc: Any = None
        self._lock: Any = None
        self._batch = 0
        self._next_index = 0
        """The ``eval`` of the next row: one past the last kept (a dropped row's number is
        not reused by a row recorded after it)."""
        self._syncer = Syncer()
        self._written: tuple[list[str], list[str]] | None = None
        """The text of the evaluations file and of its checksum file as this record has
        read and written them (line by line), handed to the next reader once the record is
        finished (:func:`~mcatune.tuning.record_file.remember_written`)."""
        self._line = io.StringIO()
        self._line_writer = csv.writer(self._line)
        self._session_start = time.perf_counter()
        self._elapsed_before = float(state.get("elapsed_s", 0.0))

    # --- opening --------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        directory: str | Path,
        config_text: str,
        space: SearchSpace,
        *,
        optimizer: str,
        seed: int,
        meta: Mapping[str, Any] | None = None,
    ) -> SearchRecord:
        """Start a new run in ``directory``; an existing run there is an error."""
        d = Path(directory)
        state_path = d / STATE_FILE
        if state_path.exists():
            state = _read_state(d)
            if state.get("status") == FINISHED:
                raise RunError(
                    f"run {d.name} finished on {state.get('finished', '?')}; "
                    "choose another name (a finished run is never overwritten)"
                )
            raise RunError(
                f"run {d.name} already exists and did not finish "
                f"({state.get('n_recorded', 0)} evaluations recorded); resume it"
            )
        if d.exists() and any(d.iterdir()):
            raise RunError(f"{d} exists and is not an empty directory; choose another name")
        d.mkdir(parents=True, exist_ok=True)
        state = {
            "status": RUNNING,
            "created": _now(),
            "updated": _now(),
            "optimizer": optimizer,
            "seed": int(seed),
            "parameters": list(space.names),
            "fixed": dict(space.fixed),
            "n_evaluations": 0,
            "n_recorded": 0,
            "elapsed_s": 0.0,
            "sessions": 1,
            "meta": dict(meta or {}),
        }
        rec = cls(d, space, state)
        rec._acquire()
        replace_text(d / CONFIG_FILE, config_text)  # whole; a full disk names the file
        rec._rewrite_csv()
        write_json(d / STATE_FILE, state)
        return rec

    @classmethod
    def resume(
        cls, directory: str | Path, space: SearchSpace, config_text: str | None = None
    ) -> SearchRecord:
        """Reopen an interrupted run; its recorded evaluations become the cache."""
        d = Path(directory)
        if not (d / STATE_FILE).exists():
            raise RunError(f"no run to resume in {d}")
        state = _read_state(d)
        if state.get("status") == FINISHED:
            raise RunError(
                f"run {d.name} finished on {state.get('finished', '?')}; "
                "nothing to resume (a finished run is never appended to)"
            )
        if config_text is not None and (d / CONFIG_FILE).read_text() != config_text:
            raise RunError(
                f"the config of run {d.name} changed since it started; "
                "resume it with its own config.toml or start a new run"
            )
        if list(state.get("parameters", [])) != list(space.names):
            raise RunError(
                f"run {d.name} was started with free parameters {state.get('parameters')}, "
                f"not {list(space.names)}"
            )
        if {k: float(v) for k, v in state.get("fixed", {}).items()} != dict(space.fixed):
            raise RunError(f"run {d.name} was started with other fixed parameter values")
        rec = cls(d, space, state)
        rec._acquire()
        rec._load_csv()
        state["sessions"] = int(state.get("sessions", 1)) + 1
        state["n_evaluations"] = 0  # the replay counts them again, batch by batch
        rec._save_state()
        return rec

    @classmethod
    def open(
        cls,
        directory: str | Path,
        config_text: str,
        space: SearchSpace,
        *,
        optimizer: str,
        seed: int,
        meta: Mapping[str, Any] | None = None,
    ) -> SearchRecord:
        """Create the run, or resume it if it exists unfinished with the same config/seed."""
        d = Path(directory)
        if not (d / STATE_FILE).exists():
            return cls.create(d, config_text, space, optimizer=optimizer, seed=seed, meta=meta)
        state = _read_state(d)
        if state.get("status") != FINISHED and (
            state.get("seed") != int(seed) or state.get("optimizer") != optimizer
        ):
            raise RunError(
                f"run {d.name} was started with optimizer {state.get('optimizer')!r} and seed "
                f"{state.get('seed')}; resuming needs the same ones"
            )
        if state.get("status") == FINISHED:
            raise RunError(
                f"run {d.name} finished on {state.get('finished', '?')}; "
                "choose another name (a finished run is never overwritten)"
            )
        return cls.resume(d, space, config_text)

    # --- properties -----------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.directory.name

    @property
    def status(self) -> str:
        return str(self.state["status"])

    @property
    def seed(self) -> int:
        return int(self.state["seed"])

    def failure_counts(self) -> dict[str, int]:
        """Failed evaluations recorded, by kind (``error``, ``crash``, ``timeout``)."""
        counts: dict[str, int] = {}
        for ev in self.evaluations:
            if ev.error:
                kind = ev.failure or "error"
                counts[kind] = counts.get(kind, 0) + 1
        return counts

    @property
    def trace_labels(self) -> tuple[str, ...]:
        """The trace labels of a multi-trace run (``meta["traces"]``), else ()."""
        return tuple(self.state.get("meta", {}).get("traces", ()) or ())

    @property
    def elapsed_s(self) -> float:
        """Time spent on this run over all its sessions, s."""
        return self._elapsed_before + time.perf_counter() - self._session_start

    @property
    def elapsed_before_s(self) -> float:
        """Time spent in earlier sessions (pass to ``minimize(time_spent_s=...)``)."""
        return self._elapsed_before

    @property
    def best(self) -> Evaluation | None:
        """The recorded evaluation with the lowest fitness (first one on ties)."""
        finite = [e for e in self.evaluations if e.fitness < math.inf]
        return min(finite, key=lambda e: e.fitness) if finite else None

    def cached(self, x: Iterable[float]) -> float | None:
        """Fitness already recorded for exactly this vector, or None."""
        ev = self.cached_evaluation(x)
        return None if ev is None else ev.fitness

    def cached_evaluation(self, x: Iterable[float]) -> Evaluation | None:
        """The first recorded row of exactly this vector (all its columns), or None."""
        return self._cache.get(tuple(float(v) for v in x))

    # --- writing --------------------------------------------------------------------
    def append(
        self,
        x: Sequence[float],
        fitness: float,
        *,
        indicators: Mapping[str, Any] | None = None,
        wall_time_s: float = math.nan,
        worker: str = "",
        error: str | None = None,
        batch: int | None = None,
        failure: str | None = None,
    ) -> Evaluation:
        """Record one evaluation now (written and flushed before returning)."""
        if self.status == FINISHED:
            raise RunError(f"run {self.name} is finished; it is not appended to")
        key = tuple(float(v) for v in x)
        if len(key) != self.space.dim:
            raise ValueError(f"expected {self.space.dim} parameter values, got {len(key)}")
        prev = self.evaluations[-1].best_fitness if self.evaluations else math.inf
        ev = Evaluation(
            index=self._next_index,
            optimizer=str(self.state["optimizer"]),
            batch=self._batch if batch is None else int(batch),
            wall_time_s=float(wall_time_s),
            worker=worker,
            error=(error or "").replace("\n", " "),
            fitness=float(fitness),
            best_fitness=min(prev, float(fitness)),
            x=key,
            indicators=flatten(indicators or {}),
            failure=(failure or ("error" if error else "")),
        )
        new_cols = [c for c in ev.indicators if c not in self.indicator_columns]
        clash = set(new_cols) & set(BASE_COLUMNS)
        if clash or any(c.startswith(PARAM_PREFIX) for c in new_cols):
            raise RunError(f"indicator names clash with record columns: {sorted(clash)}")
        self.evaluations.append(ev)
        self._next_index += 1
        self._cache.setdefault(key, ev)
        if new_cols:
            self.indicator_columns.extend(new_cols)
            self._rewrite_csv()
        else:
            self._write_row(ev)
        if ev.fitness < prev:
            self._write_best(ev)
        return ev

    def sync(self) -> None:
        """Wait until what this record has written is on disk (the rows' fsync, the last
        ``state.json`` and ``best.json``: :class:`~mcatune.tuning.durable.Syncer`); raises
        a failed write."""
        self._syncer.drain()

    def begin_batch(self) -> int:
        """Start the next batch (the optimizer's batch or generation); its number."""
        self._batch += 1
        return self._batch

    def count_evaluations(self, n: int) -> None:
        """Count ``n`` evaluations told to the optimizer (recorded or cached) and save the
        state."""
        self.state["n_evaluations"] = int(self.state.get("n_evaluations", 0)) + int(n)
        self._save_state()

    def finish(
        self,
        result: OptimizeResult,
        *,
        objectives: Sequence[str] | None = None,
        rule: str = "best_feasible",
        violation: str | None = None,
    ) -> dict[str, Any] | None:
        """Mark the run finished (never appended to again) and write the final best.

        With ``objectives`` (a multi-objective run) the rule ``rule`` of
        :mod:`mcatune.tuning.pareto` picks one recorded row by those columns and the
        ``violation`` column: ``best.json`` becomes that row, ``front.csv`` the
        non-dominated rows, and the selection (returned) goes into ``state.json``. The
        records are used, not the optimizer's result, which repeats cached vectors.
        """
        selection = None
        chosen_row = None
        if objectives is not None:
            names = pareto.objective_names(objectives) or ()
            selection = pareto.select_rows(self.evaluations, names, rule, violation)
            self._write_front(selection["front"], selection["eval"], names, violation)
            chosen_row = (None if selection["eval"] is None
                          else self.evaluations[selection["eval"]])
            # rows by their ``eval`` (the same as their place unless a damaged row was
            # dropped on resume: then its number is missing)
            selection.update(eval=None if chosen_row is None else chosen_row.index,
                             front=[self.evaluations[i].index for i in selection["front"]])
        x = None if result.x is None else np.asarray(result.x, dtype=float)
        self.state.update(
            status=FINISHED,
            finished=_now(),
            n_evaluations=int(result.n_evaluations),
            stop_reasons=dict(result.stop_reasons),
            result_fitness=float(result.f),
            result_x=None if x is None or x.shape != (self.space.dim,) else x.tolist(),
            failures=self.failure_counts(),
        )
        if self.best is None:
            self.state["note"] = (f"no successful evaluation: {len(self.evaluations)} "
                                  "recorded, all failed" if self.evaluations
                                  else "no evaluation (budget 0)")
        if selection is not None:
            self.state["selection"] = selection
        best = self.best
        if selection is not None and chosen_row is not None:
            chosen = chosen_row
            keep = ("rule", "feasible", "note", "objectives", "violation", "front_size")
            self._write_best(chosen, selection={k: selection[k] for k in keep})
        elif best is not None:
            self._write_best(best)
        self._save_state()
        self.close(remember=True)
        return selection

    def _write_front(self, order: Sequence[int], chosen: int | None, names: Sequence[str],
                     violation: str | None) -> None:
        """``front.csv``: the rows ``order`` (non-dominated, sorted), ``chosen`` marked."""
        F, v = pareto.objective_values(self.evaluations, names, violation)
        cols = ["eval", "chosen", *names, *([violation] if violation else []), "fitness"]
        cols += [PARAM_PREFIX + n for n in self.space.names]
        path = self.directory / FRONT_FILE
        tmp = path.with_suffix(".csv.tmp")
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(cols)
            for i in order:
                ev = self.evaluations[i]
                row = [str(ev.index), "1" if i == chosen else "0", *(_fmt(f) for f in F[i])]
                if violation and v is not None:
                    row.append(_fmt(v[i]))
                w.writerow(row + [_fmt(ev.fitness), *(_fmt(x) for x in ev.x)])
        os.replace(tmp, path)

    def close(self, remember: bool = False) -> None:
        """Flush and release the files and the lock (the run stays resumable);
        ``remember``: hand the text written to the next reader in this process, keyed on the
        files as they are while the lock is still held (no other writer can append between
        the key and the text)."""
        try:
            self._syncer.stop()
        finally:
            self._close_files()
        if remember and self._written is not None:
            remember_written(self.directory, "".join(self._written[0]),
                             "".join(self._written[1]))
        if self._lock is not None:
            fcntl.flock(self._lock, fcntl.LOCK_UN)
            self._lock.close()
            self._lock = None

    def __enter__(self) -> SearchRecord:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.status != FINISHED and self._lock is not None:
            self._save_state()
        self.close()

    # --- internals ------------------------------------------------------------------
    def _acquire(self) -> None:
        self._lock = open(self.directory / ".lock", "w")  # held until close()
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            self._lock.close()
            self._lock = None
            raise RunError(f"run {self.name} is in use by another process") from exc

    def _columns(self) -> list[str]:
        return [*BASE_COLUMNS, *(PARAM_PREFIX + n for n in self.space.names),
                *self.indicator_columns]

    def _row(self, ev: Evaluation) -> list[str]:
        base = [
            str(ev.index),
            ev.optimizer,
            str(ev.batch),
            _fmt(ev.wall_time_s),
            ev.worker,
            ev.error,
            ev.failure,
            _fmt(ev.fitness),
            _fmt(ev.best_fitness),
        ]
        # x and the figures hold floats only (append and _parse make them so): repr is
        # what _fmt writes for a float, without its type checks (~40 cells a row)
        get = ev.indicators.get
        return (
            base
            + [repr(v) for v in ev.x]
            + ["" if (v := get(c)) is None else repr(v) for c in self.indicator_columns]
        )

    def _open_row_files(self) -> None:
        if self._file is None:
            self._file = open(self.directory / EVALUATIONS_FILE, "a", newline="")
            self._crc = open(self.directory / CHECKSUM_FILE, "a")

    def _close_files(self) -> None:
        self._syncer.drain()  # nothing of the background thread's left on these files
        for name in ("_file", "_crc"):
            fh = getattr(self, name)
            if fh is not None:
                fh.flush()
                os.fsync(fh.fileno())
                fh.close()
                setattr(self, name, None)

    def _rewrite_csv(self) -> None:
        """Write the whole file and its checksums anew (a new indicator column, a torn last
        row): the checksum file is replaced last, and names the header it belongs to."""
        self._close_files()
        path = self.directory / EVALUATIONS_FILE
        crc_path = self.directory / CHECKSUM_FILE
        tmp, crc_tmp = path.with_suffix(".csv.tmp"), crc_path.with_suffix(".tmp")
        rows = [self._row(ev) for ev in self.evaluations]
        buffer = io.StringIO()
        w = csv.writer(buffer)
        w.writerow(self._columns())
        w.writerows(rows)
        text = buffer.getvalue()
        sums = "".join(row_checksum(r) + "\n" for r in [self._columns(), *rows])
        self._written = None
        with open(tmp, "w", newline="") as fh, open(crc_tmp, "w") as ch:
            fh.write(text)
            ch.write(sums)
            for f in (fh, ch):
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, path)
        os.replace(crc_tmp, crc_path)
        self._written = ([text], [sums])

    def _load_csv(self) -> None:
        """Read the recorded rows back: every sound row is kept as it is; a damaged one
        (cut, altered, repeated, without its checksum), wherever it is, is dropped with a
        :class:`RecordWarning` naming the file and its line, and its vector is evaluated
        again. The file is then rewritten of the kept rows (a copy of the damaged one
        kept beside it, :func:`_keep_damaged`)."""
        path = self.directory / EVALUATIONS_FILE
        text, checksums = read_record_file(self.directory)
        if text is None or not text.strip():
            self._rewrite_csv()
            return
        params = [PARAM_PREFIX + n for n in self.space.names]
        layout = check_layout(text, checksums, path, self.space.dim, params)
        self.indicator_columns = layout.indicators
        damage: list[str] = [f"{note} (by {CHECKSUM_FILE})" for note in layout.lost]
        if layout.header_problem:
            damage.insert(0, f"{layout.header_problem}; the header is kept as it is")
        for k, row in enumerate(layout.body):
            problem = layout.problem(k)
            ev = None
            if problem is None:
                try:
                    ev = self._parse(row, len(BASE_COLUMNS) + self.space.dim)
                except (ValueError, IndexError) as exc:
                    problem = str(exc)
            if ev is None:
                again = ("" if problem == "a repeat of an earlier row"
                         else "; its vector is evaluated again")
                damage.append(f"row {layout.line(k)} is damaged ({problem}): dropped{again}")
                continue
            self.evaluations.append(ev)
            self._cache.setdefault(ev.x, ev)
        if damage:
            kept = _keep_damaged(self.directory, text, checksums)
            for note in damage:
                warnings.warn(f"{path}: {note} (the file as it was: {kept})", RecordWarning,
                              stacklevel=3)
        elif layout.body and not layout.ends_with_newline:
            warnings.warn(f"{path}: the last row (line {layout.line(len(layout.body) - 1)}) "
                          "had no line end (cut after it): it matches its checksum and is "
                          "kept", RecordWarning, stacklevel=3)
        if (damage or not layout.checksum or not layout.ends_with_newline
                or len(layout.body) + 1 != text.count("\n")):
            self._rewrite_csv()
        else:  # the files as they are: the rows appended next follow this text
            self._written = ([text], [checksums or ""])
        self._next_index = max((ev.index for ev in self.evaluations), default=-1) + 1
        self.state["n_recorded"] = len(self.evaluations)

    def _parse(self, row: list[str], n_base: int) -> Evaluation:
        def num(s: str) -> float:
            return math.nan if s == "" else float(s)

        n0 = len(BASE_COLUMNS)
        indicators = {
            c: float(v)
            for c, v in zip(self.indicator_columns, row[n_base:], strict=True)
            if v != ""
        }
        return Evaluation(
            index=int(row[0]),
            optimizer=row[1],
            batch=int(row[2]),
            wall_time_s=num(row[3]),
            worker=row[4],
            error=row[5],
            failure=row[6],
            fitness=float(row[7]),
            best_fitness=float(row[8]),
            x=tuple(float(v) for v in row[n0:n_base]),
            indicators=indicators,
        )

    def _write_best(self, ev: Evaluation, selection: Mapping[str, Any] | None = None) -> None:
        labels = self.trace_labels
        best = {
            "eval": ev.index,
            "fitness": ev.fitness,
            "free": dict(zip(self.space.names, ev.x, strict=True)),
            "params": self.space.to_params(np.array(ev.x)),
            "fidelity": _finite_or_none(ev.fidelity),
            "workspace": {k: _finite_or_none(v) for k, v in ev.workspace.items()},
            "indicators": ev.cells(labels),
            "worker": ev.worker,
            "updated": _now(),
        }
        per_trace = ev.per_trace(labels)
        if per_trace:
            best["per_trace"] = {
                label: {"fidelity": _finite_or_none(f["fidelity"]),
                        "workspace": {k: _finite_or_none(v) for k, v in f["workspace"].items()},
                        "indicators": f["indicators"]}
                for label, f in per_trace.items()}
        if selection is not None:
            best["selection"] = dict(selection)
        self._syncer.submit((), {self.directory / BEST_FILE: json_text(best)})

    def _save_state(self) -> None:
        self.state["updated"] = _now()
        self.state["n_recorded"] = len(self.evaluations)
        self.state["elapsed_s"] = self.elapsed_s
        self._syncer.submit(self._flushed_row_files(),
                            {self.directory / STATE_FILE: json_text(self.state)})

    def _write_row(self, ev: Evaluation) -> None:
        """Append ``ev``'s row and its checksum, each flushed to the operating system (a
        killed process loses no row written; the fsync follows with the batch's state)."""
        row = self._row(ev)
        self._open_row_files()
        self._line.seek(0)
        self._line.truncate()
        self._line_writer.writerow(row)  # the csv writer's line, written whole
        line, check = self._line.getvalue(), row_checksum(row) + "\n"
        self._file.write(line)
        self._file.flush()
        self._crc.write(check)
        self._crc.flush()
        if self._written is not None:
            self._written[0].append(line)
            self._written[1].append(check)

    def _flushed_row_files(self) -> tuple[Any, ...]:
        """The open row files, flushed, for the background fsync."""
        files = tuple(fh for fh in (self._file, self._crc) if fh is not None)
        for fh in files:
            fh.flush()
        return files



def reopen_finished(directory: str | Path) -> bool:
    """Mark a finished record running again, for a continuation
    (:mod:`mcatune.runs.continuation`): its rows stay as they are and are replayed from
    the cache when it is resumed with a larger budget; only the continuation does this (a
    finished record is otherwise never appended to). False when it was not finished."""
    d = Path(directory)
    state = _read_state(d)
    if state.get("status") != FINISHED:
        return False
    lock = open(d / ".lock", "w")
    try:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            raise RunError(f"run {d.name} is in use by another process") from exc
        state["status"] = RUNNING
        state["continued"] = int(state.get("continued", 0)) + 1
        state["reopened"] = _now()
        write_json(d / STATE_FILE, state)
    finally:
        lock.close()
    return True


def _keep_damaged(directory: Path, text: str, checksums: str | None) -> str:
    """Keep a damaged record's files as they were (``evaluations.csv.damaged``, then
    ``.damaged-2``...; the checksum file beside it likewise) before the resume rewrites
    them; the name of the copy of ``evaluations.csv``."""
    n = 1
    while True:
        suffix = ".damaged" if n == 1 else f".damaged-{n}"
        target = directory / (EVALUATIONS_FILE + suffix)
        if not target.exists():
            break
        n += 1
    replace_text(target, text)
    if checksums is not None:
        replace_text(directory / (CHECKSUM_FILE + suffix), checksums)
    return target.name


def _finite_or_none(v: float) -> float | None:
    """JSON has no NaN: an unknown figure is written as null."""
    return float(v) if math.isfinite(v) else None


def _read_state(directory: Path) -> dict[str, Any]:
    try:
        return json.loads((directory / STATE_FILE).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise RunError(f"cannot read {directory / STATE_FILE}: {exc}") from exc
