"""Durable writes of a run's files: a JSON file replaced whole (a crash or a full disk
leaves the old text or the new, never half; :func:`mcatune.files.write_whole`, the one way
the project writes a file), the background thread that does a record's fsyncs, and a
file's SHA-256 (the provenance of an FMU or a trace).

Used by the search record (:mod:`mcatune.tuning.records`) and by the run folder around it
(:mod:`mcatune.runs`).
"""

from __future__ import annotations

import atexit
import hashlib
import json
import math
import os
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mcatune.files import write_whole


def jsonable(v: Any) -> Any:
    """``v`` as plain JSON values: numpy numbers and arrays as numbers and lists, tuples as
    lists, paths and other objects as text, and NaN and infinities as None (JSON has no
    such numbers; ``json.dumps`` would write the invalid tokens ``NaN``/``Infinity``)."""
    if isinstance(v, Mapping):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple | np.ndarray):
        return [jsonable(x) for x in (v.tolist() if isinstance(v, np.ndarray) else v)]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, bool) or v is None or isinstance(v, int | str):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    return str(v)


def write_json(path: str | Path, data: Mapping[str, Any], chosen_by: str | None = None
               ) -> None:
    """Atomically replace ``path`` with ``data`` as JSON (:func:`jsonable`: numpy values
    as plain numbers, non-finite numbers as null): a crash or a full disk leaves the old
    file or the new one, never half of one (:func:`replace_text`)."""
    replace_text(Path(path), json_text(data), chosen_by)


def json_text(data: Mapping[str, Any]) -> str:
    """``data`` as the text :func:`write_json` writes."""
    return json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n"


def replace_text(path: Path, text: str, chosen_by: str | None = None) -> None:
    """Atomically replace ``path`` with ``text``, on disk (fsync) before the rename
    (:func:`mcatune.files.write_whole`: a failed write is a
    :class:`~mcatune.files.WriteError` naming the file, the old file intact)."""
    write_whole(path, text, chosen_by=chosen_by)


class Syncer:
    """One background thread per open record that does what waits for the disk: the
    fsync of the rows and checksums, and the atomic replacement (with its fsync) of
    ``state.json`` and ``best.json``, so the coordinator hands the workers their next
    tasks instead of waiting (an fsync took 0.7 ms here on a quiet host and 6 ms under
    other sessions' disk traffic, a batch's state save then 28 ms, on the path between two
    batches; docs/tuning-loop.md).

    What a crash can leave is what it could before: every row is written and flushed to
    the operating system as it arrives, on the calling thread, so an interrupt or a killed
    coordinator loses no row; ``state.json`` and ``best.json`` are replaced whole, in the
    order submitted, the newest text of each file winning when the disk lags (a state
    one batch older is what a kill just before the save left anyway: the state counts
    batches, the checksums check rows). :meth:`drain` waits until all is on disk (the
    record does before closing a file, and on close); an error in the thread is raised
    on the caller's next submit or drain."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._files: list[Any] = []
        self._texts: dict[Path, str] = {}
        self._working = False
        self._stopping = False
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None

    def submit(self, files: Sequence[Any], texts: Mapping[Path, str]) -> None:
        """fsync ``files`` (open file objects, flushed by the caller), then replace each
        path of ``texts`` with its text, in the background."""
        self._raise()
        with self._cond:
            for fh in files:
                if fh is not None and not any(fh is f for f in self._files):
                    self._files.append(fh)
            self._texts.update(texts)
            if self._thread is None:
                self._stopping = False
                self._thread = threading.Thread(target=self._run, daemon=True,
                                                name="mcatune-record-sync")
                self._thread.start()
                atexit.register(self._at_exit)  # a record left open still reaches the disk
            self._cond.notify_all()

    def drain(self) -> None:
        """Wait until everything submitted is on disk."""
        with self._cond:
            while self._files or self._texts or self._working:
                self._cond.wait()
        self._raise()

    def stop(self) -> None:
        """Drain, then end the thread."""
        try:
            self.drain()
        finally:
            with self._cond:
                self._stopping = True
                self._cond.notify_all()
                thread, self._thread = self._thread, None
            if thread is not None:
                thread.join()
                atexit.unregister(self._at_exit)

    def _at_exit(self) -> None:
        try:
            self.stop()
        except Exception:  # at exit there is no one left to tell
            pass

    def _raise(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def _run(self) -> None:
        while True:
            with self._cond:
                while not (self._files or self._texts or self._stopping):
                    self._cond.wait()
                if self._stopping and not (self._files or self._texts):
                    return
                files, texts = self._files, self._texts
                self._files, self._texts = [], {}
                self._working = True
            try:
                for fh in files:
                    os.fsync(fh.fileno())
                for path, text in texts.items():
                    replace_text(path, text)
            except BaseException as exc:  # raised again on the record's thread
                self._error = exc
            finally:
                with self._cond:
                    self._working = False
                    self._cond.notify_all()



def sha256_of(path: str | Path) -> str:
    """Hex SHA-256 of a file's bytes (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()

