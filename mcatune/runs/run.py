"""A run: one folder ``<output_dir>/<name>/`` that holds everything of one tuning. :class:`Run`
is the one reader and writer of it (``docs/runs.md``); the file names are
:mod:`mcatune.runs.layout`'s.

:meth:`Run.create` checks everything that can be checked before the folder exists (the
schema, the FMUs and the platform contract, the traces, the parameters, the optimizers and
their options, the executor settings); only then is the folder made, under a temporary
name inside the output folder, and renamed into place: a rejected config leaves nothing and
does not block the name. :meth:`Run.execute` runs the optimizers and the final re-runs
(:mod:`mcatune.runs.tune`), writes the summary (:class:`~mcatune.runs.summary.RunSummary`)
and the verdict (:mod:`mcatune.runs.verdict`); :meth:`Run.collect` gives what a report shows
(:mod:`mcatune.runs.results`; the report itself is :func:`mcatune.api.report`, a layer
above). :meth:`Run.open` reads a run folder back from its resolved config.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import secrets
import shutil
import tomllib
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcatune.errors import ConfigError, McatuneError, RunError
from mcatune.evaluation.workspace import require_checkable_rule
from mcatune.fmu.processes import finish_stopping
from mcatune.runs import continuation
from mcatune.runs.config import check_run_name
from mcatune.runs.layout import (
    BEST_FILE,
    CONFIG_FILE,
    FOLDER_FILES,
    REPORT_DIR,
    REPORT_HTML,
    STARTUP_FILES,
    STATE_FILE,
    SUMMARY_FILE,
    TRACES_FILE,
    WARM_START_FILE,
)
from mcatune.runs.results import ReportData, collect
from mcatune.runs.run_view import run_html
from mcatune.runs.summary import RunSummary, VerdictRecord
from mcatune.runs.tune import (
    check_optimizers,
    check_scheduler,
    execute,
    prepare,
    prestart_run_workers,
    start_load_check,
    traces_record,
    with_measured_optimizer,
)
from mcatune.runs.tune_config import TuneConfig
from mcatune.runs.verdict import verdict as verdict_of
from mcatune.signals.start import MidManoeuvreWarning
from mcatune.tuning.durable import write_json
from mcatune.tuning.record_file import EVALUATIONS_FILE, read_records

RESOLVED_HEADER = "# mcatune run config, resolved: every setting explicit, paths absolute"
"""The first line of a run's resolved config (:data:`~mcatune.runs.layout.CONFIG_FILE`),
written by :meth:`Run.create`."""
IDENTITY_EXCLUDED = ("execution",)
"""Tables that may differ when a run is resumed (how it runs, not what it computes)."""


class VerdictWarning(UserWarning):
    """The verdict of a finished run could not be computed (the run itself is complete)."""


@dataclass(frozen=True)
class Best:
    """A run's best set: all washout parameter values, its fitness, the optimizer."""

    parameters: dict[str, float]
    fitness: float
    optimizer: str


# --- the resolved config --------------------------------------------------------------


def resolved_toml(config: TuneConfig) -> str:
    """The text of a run's config file: the resolved config (every setting explicit,
    every path absolute, :meth:`TuneConfig.to_toml`) after :data:`RESOLVED_HEADER`."""
    return config.to_toml(RESOLVED_HEADER)


def _identity(text: str, where: Path) -> dict[str, Any]:
    """What a resumed run must share with the run as it started: the resolved config less
    :data:`IDENTITY_EXCLUDED` and the run's place."""
    _check_resolved(text, where)
    data = tomllib.loads(text)
    for key in IDENTITY_EXCLUDED:
        data.pop(key, None)
    data.get("run", {}).pop("output_dir", None)
    return data


# --- the run ------------------------------------------------------------------------


class Run:
    """One run folder: its config, records, summary, verdict and what its report shows
    (use :meth:`create`, :meth:`start` or :meth:`open`)."""

    def __init__(self, directory: Path, config: Any, prepared: Any = None) -> None:
        self.directory = Path(directory)
        self.config = config
        self._prepared = prepared  # (setup, space) once checked, for execute()
        self._collected: ReportData | None = None  # what the verdict was computed from
        self._re_runs: dict[str, Any] = {}  # the final re-runs, with signals, for the verdict

    def __repr__(self) -> str:
        state = "finished" if self.finished else "not finished"
        return f"Run({str(self.directory)!r}, {state})"

    def _repr_html_(self) -> str:
        """A notebook's view: state, verdict, best fitness, workspace, parameters."""
        return run_html(self)

    # --- making and opening -----------------------------------------------------------
    @classmethod
    def check(cls, config: Any) -> tuple[Any, Any, Any]:
        """Everything about ``config`` that can be checked without writing anything: the
        FMUs (built if needed) and the platform contract, the traces, the parameters, the
        optimizers with their options, the executor settings, the dask scheduler
        reached (:func:`~mcatune.runs.tune.check_scheduler`, first) and the FMUs loaded in
        isolated workers (:func:`~mcatune.runs.tune.start_load_check`: with a local pool,
        the run's own workers, which keep what they loaded for the run), each with a time
        limit. Returns (setup, space, config with ``names = "auto"`` resolved to the
        measured optimizer)."""
        check_run_name_of(config)
        check_scheduler(config)  # first: the quickest to fail
        prestart_run_workers(config)  # they import while the traces are read
        setup, space = prepare(config)
        require_checkable_rule(config.workspace, setup.platform_fmu,  # before any folder
                               config.platform_mapping, config.source)
        config = with_measured_optimizer(config, space)
        loading = start_load_check(config, setup, space)
        try:
            check_optimizers(config, space)  # while the workers load the FMUs
        except BaseException:
            loading.abandon()
            raise
        loading.wait()
        return setup, space, config

    @classmethod
    def create(cls, config: Any, warm_start: str | Path | None = None) -> Run:
        """Check ``config`` (:meth:`check`), then make its run folder with the resolved
        config and traces (and the warm start's sets when ``warm_start``
        names another run whose best sets the optimizers start from); a folder of that
        name that holds a run is an error (a finished one is never overwritten; an
        unfinished one: :meth:`start`)."""
        *prepared, config = cls.check(config)
        directory = Path(config.run_dir)
        if _started(directory):
            raise _exists_error(directory, config)
        _make_folder(directory, config, _warm_start_record(warm_start, prepared[1], config))
        return cls(directory, config, prepared)

    @classmethod
    def start(cls, config: Any, warm_start: str | Path | None = None) -> Run:
        """The run of ``config``: a new one (:meth:`create`), or the unfinished run of the
        same config and traces in its folder, to be resumed (with the warm start it was
        started with: ``warm_start`` may be left out, or must name the same run). A
        finished run, one started with another config, other traces or another warm start,
        or one whose continuation did not finish, is a RunError."""
        *prepared, config = cls.check(config)
        directory = Path(config.run_dir)
        if not _started(directory):
            _make_folder(directory, config,
                         _warm_start_record(warm_start, prepared[1], config))
            return cls(directory, config, prepared)
        if (directory / SUMMARY_FILE).exists():
            raise RunError(f"run {config.name} finished ({directory / SUMMARY_FILE}); choose "
                           "another name (a finished run is never overwritten)")
        under_way = continuation.pending(directory)
        if under_way is not None:
            raise RunError(f"run {config.name} is being continued by "
                           f"{under_way['evaluations']} evaluations; go on with mcatune "
                           f"continue {directory} --evaluations {under_way['evaluations']}")
        recorded = continuation.read_warm_start(directory)
        if warm_start is not None and recorded is None:
            raise RunError(f"run {config.name} was started without a warm start ({directory}); "
                           "resume it without --warm-start or choose another name")
        if warm_start is not None and not continuation.same_source(recorded, warm_start):
            raise RunError(f"run {config.name} was warm-started from {recorded['source']}, "
                           f"not {Path(warm_start).resolve()}; resume it with that run or "
                           "choose another name")
        traces_file = directory / TRACES_FILE
        if traces_file.exists() and json.loads(traces_file.read_text()) != traces_record(config):
            raise RunError(f"run {config.name} was started on other traces ({traces_file}); "
                           "resume it with those or choose another name")
        config_file = directory / CONFIG_FILE
        if not config_file.exists():  # a folder of something else
            raise _exists_error(directory, config)
        if _identity(config_file.read_text(encoding="utf-8"), config_file) != _identity(
                resolved_toml(config), config_file):
            raise RunError(f"run {config.name} exists with another config ({config_file}); "
                           "resume it with that config or choose another name")
        return cls(directory, config, prepared)

    @classmethod
    def open(cls, path: str | Path) -> Run:
        """The run in folder ``path`` (its config read back from the resolved config)."""
        directory = Path(path).resolve()
        if not directory.is_dir():
            raise RunError(f"run directory not found: {directory}")
        if not (directory / CONFIG_FILE).exists():
            raise RunError(f"{directory}: not a run directory (no {CONFIG_FILE})")
        return cls(directory, continuation.with_budgets(_read_config(directory), directory))

    # --- what it holds ----------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.directory.name

    @property
    def finished(self) -> bool:
        """Whether the run ended with its summary (the one test of "finished")."""
        return (self.directory / SUMMARY_FILE).exists()

    @property
    def summary(self) -> RunSummary | None:
        """The run's summary (None while the run is not finished): the set, per optimizer
        what it did, the final re-runs, provenance, the verdict and the baseline
        (``run.summary.model_dump()`` for the plain dict)."""
        return RunSummary.read(self.summary_path) if self.finished else None

    @property
    def summary_path(self) -> Path:
        """Where the summary is (its presence is what "finished" means)."""
        return self.directory / SUMMARY_FILE

    @property
    def config_path(self) -> Path:
        """The run's resolved config (every setting explicit, every path absolute)."""
        return self.directory / CONFIG_FILE

    @property
    def traces_path(self) -> Path:
        """The run's traces as it started (a resume must use the same)."""
        return self.directory / TRACES_FILE

    @property
    def config_text(self) -> str:
        return self.config_path.read_text(encoding="utf-8")

    @property
    def optimizers(self) -> list[str]:
        """The optimizers of the config that have a record, in the config's order."""
        return [n for n in self.config.optimizers if self.record_dir(n).joinpath(
            STATE_FILE).exists()]

    def record_dir(self, optimizer: str) -> Path:
        """The folder of one optimizer's record."""
        return self.directory / optimizer

    def records(self) -> dict[str, tuple[Any, list[str]]]:
        """Per optimizer with a record: its sound rows (a DataFrame) and the problems found
        (:func:`~mcatune.tuning.record_file.read_records`)."""
        import pandas as pd

        out = {}
        for name in self.optimizers:
            try:
                out[name] = read_records(self.record_dir(name))
            except RunError as exc:
                out[name] = (pd.DataFrame(), [str(exc)])
        return out

    @property
    def evaluations(self) -> Any:
        """Every sound evaluation of every optimizer, one DataFrame (its ``optimizer``
        column says whose; columns a record lacks are NaN)."""
        import pandas as pd

        frames = [df for df, _ in self.records().values() if not df.empty]
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()

    @property
    def warnings(self) -> list[str]:
        """What is wrong with the records (damaged rows, empty files), one line each."""
        return [w for _, notes in self.records().values() for w in notes]

    @property
    def best(self) -> Best | None:
        """The run's set: the summary's once finished, else the best of the optimizers'
        best sets so far; None if no evaluation succeeded."""
        summary = self.summary
        if summary is not None:
            return Best(dict(summary.best_parameters), float(summary.best_fitness),
                        summary.best_optimizer)
        found = [b for b in (self.optimizer_best(n) for n in self.optimizers) if b]
        return min(found, key=lambda b: b.fitness) if found else None

    def best_record(self, optimizer: str) -> dict[str, Any] | None:
        """One optimizer's best row as its record keeps it (``params``, ``fitness``,
        ``fidelity``, ``workspace``, ...; None: no evaluation of it succeeded yet)."""
        path = self.record_dir(optimizer) / BEST_FILE
        return _read_json(path) if path.exists() else None

    def optimizer_best(self, optimizer: str) -> Best | None:
        """One optimizer's best set so far (None: none recorded)."""
        best = self.best_record(optimizer)
        if not best or not best.get("params") or best.get("fitness") is None:
            return None
        return Best({k: float(v) for k, v in best["params"].items()}, float(best["fitness"]),
                    optimizer)

    def state(self, optimizer: str) -> dict[str, Any]:
        """One optimizer's record state (status, evaluations told and recorded, failures,
        selection, ...; {} without a record)."""
        path = self.record_dir(optimizer) / STATE_FILE
        return _read_json(path) if path.exists() else {}

    @property
    def warm_start(self) -> dict[str, Any] | None:
        """Where the run was warm-started from (the other run, the sets taken from it), or
        None."""
        return continuation.read_warm_start(self.directory)

    @property
    def continuations(self) -> list[dict[str, Any]]:
        """The run's continuations, oldest first; [] if none."""
        return continuation.continuations(self.directory)

    @property
    def budgets(self) -> dict[str, int] | None:
        """Per optimizer, the evaluation budget its continuations gave it (None: the
        config's)."""
        return continuation.budgets(self.directory)

    @property
    def has_report(self) -> bool:
        """Whether the run folder holds a report (in :attr:`report_dir`)."""
        return (self.report_dir / REPORT_HTML).exists()

    @property
    def report_dir(self) -> Path:
        """Where the report goes by default: inside the run folder."""
        return self.directory / REPORT_DIR

    # --- doing ------------------------------------------------------------------------
    def execute(self, progress: bool = True, *, verdict: bool = True) -> Run:
        """Run (or go on with) the optimizers to their budgets (a continuation's, when one
        is under way), write the summary, then compute the verdict and add it to the
        summary (:meth:`refresh_verdict`; a failure there is a VerdictWarning, the run is
        finished all the same). ``verdict=False`` leaves it for later (:meth:`verdict`
        computes it when asked): for batches of runs nobody reads one by one; such a run
        does not find the hand-scaled baseline nor confirm the envelope certificate
        (only the verdict uses them). Returns the run (``run.best``, ``run.summary``)."""
        if self.finished:
            raise RunError(f"run {self.name} finished ({self.summary_path}); "
                           "a finished run is never overwritten")
        if self._prepared is None:
            *self._prepared, self.config = self.check(self.config)
        setup, space = self._prepared
        self._collected = None
        warm = continuation.read_warm_start(self.directory)
        try:
            summary, self._re_runs = execute(
                self.config, self.directory, setup, space, progress,
                config_text=resolved_toml(self.config), budgets=self.budgets,
                warm_start=None if warm is None else continuation.warm_start_vectors(
                    warm, space.names),
                extra={"warm_start": continuation.warm_start_summary(warm),
                       "continued": continuation.summary_entry(self.directory)},
                verdict=verdict)
            summary.write(self.summary_path)
        except OSError as exc:
            if exc.errno not in STORAGE_ERRORS:
                raise
            raise RunError(_storage_message(self, exc)) from None
        try:
            if not verdict:
                self._re_runs = {}
                return self
            self.refresh_verdict()
        except McatuneError as exc:
            warnings.warn(f"run {self.name}: no verdict in its summary ({exc}); mcatune "
                          f"verdict {self.directory} tries again", VerdictWarning,
                          stacklevel=2)
        finally:
            finish_stopping()  # the run's workers, asked to stop before the verdict
        return self

    def resume(self, progress: bool = True) -> Run:
        """Go on with an unfinished run from its own config (recorded evaluations are not
        repeated), or with its continuation if one was interrupted; the run."""
        under_way = continuation.pending(self.directory)
        if under_way is not None and not self.finished:
            return self.continue_by(int(under_way["evaluations"]), progress=progress)
        return Run.start(self.config).execute(progress)

    def continue_by(self, evaluations: int, *, progress: bool = True,
                    **execution: Any) -> Run:
        """Extend this finished run by ``evaluations`` per optimizer from where each
        optimizer stood (:mod:`mcatune.runs.continuation`): records appended, summary
        and verdict written anew. An interrupted continuation goes on when called again
        with the same number. ``execution``: TuneConfig ``[execution]`` fields for this
        session (``executor``, ``n_workers``, ...). Returns the run; whether it had a
        report before is ``run.continuations[-1]["report"]`` (:func:`mcatune.api.
        continue_run` rebuilds it)."""
        setup, space, _ = self.check(self.config)
        _, done = continuation.begin(self, evaluations, setup)
        fresh = Run.open(self.directory)
        self.config = fresh.config.replace(**{k: v for k, v in execution.items()
                                              if v is not None})
        self._prepared = (setup, space)
        if not done:
            self.execute(progress)
        continuation.finish(self.directory, self.summary)
        return self

    def refresh_verdict(self, data: ReportData | None = None) -> dict[str, Any]:
        """Compute the verdict of this finished run (from ``data``, an already collected
        :class:`~mcatune.runs.results.ReportData`, else collected now) and store it, with
        the hand-scaled baseline, in the summary (rewritten atomically); the verdict's
        dict."""
        if not self.finished:
            raise RunError(f"run {self.name} is not finished ({self.directory}, no "
                           f"{SUMMARY_FILE}): it has no verdict yet")
        if data is None:
            with warnings.catch_warnings():  # the run warned once already; notes keep it
                warnings.simplefilter("ignore", MidManoeuvreWarning)
                data = collect(self, self._re_runs) if self._re_runs else collect(self)
            self._re_runs = {}  # used (or not the run's any more): their signals go
        result = verdict_of(data).to_dict()
        baseline = data.baseline
        self.summary.model_copy(update={
            "verdict": VerdictRecord.model_validate(result),
            "baseline": None if baseline is None else baseline.to_dict(),
        }).write(self.summary_path)
        self._collected = data
        return result

    def verdict(self) -> dict[str, Any]:
        """The run's verdict, ``{"level": "green"|"amber"|"red", "lines": [...]}``: the one
        in the summary, computed and stored there first if the run has none yet (a run
        executed with ``verdict=False``). RunError when not finished."""
        summary = self.summary
        if summary is None:
            raise RunError(f"run {self.name} is not finished ({self.directory}, no "
                           f"{SUMMARY_FILE}): it has no verdict yet")
        if summary.verdict is not None:
            return summary.verdict.model_dump()
        return self.refresh_verdict()

    def collect(self) -> ReportData:
        """What the run's report shows (:func:`mcatune.runs.results.collect`: the defaults
        and the run's set re-evaluated): the data the verdict was just computed from when
        there is one (not collected twice); else collected now, and a finished run's
        verdict in the summary refreshed from it."""
        if self._collected is None:
            data = collect(self, self._re_runs) if self._re_runs else collect(self)
            self._re_runs = {}
            if data.finished and self.finished:
                self.refresh_verdict(data)
            self._collected = data
        return self._collected


MAX_NAME_BYTES = 255
"""The longest run name, in bytes: a folder name's limit on Linux file systems (ext4, xfs,
btrfs, tmpfs: NAME_MAX); the temporary folder a run is made in has a short name of its
own, so every name up to this works."""


def check_run_name_of(config: Any) -> None:
    """ConfigError when the config's run name is not a plain name, or longer than
    :data:`MAX_NAME_BYTES`."""
    try:
        check_run_name(config.name)
    except ValueError as exc:
        raise ConfigError(f"run name {config.name!r}: expected {exc}") from None
    if len(config.name.encode()) > MAX_NAME_BYTES:
        raise ConfigError(f"run name: expected at most {MAX_NAME_BYTES} characters (a folder "
                          f"name's limit), got {len(config.name.encode())}")


STORAGE_ERRORS = (errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.EROFS,
                  errno.EFBIG, errno.ENAMETOOLONG)
"""The errors of writing a run's files that are the storage's, not the run's: a one-line
RunError naming the file and ``[run] output_dir``."""


def _storage_message(run: Run, exc: OSError) -> str:
    filename = exc.filename or getattr(exc, "path", None)  # a WriteError's path
    reason = exc.strerror or getattr(exc, "reason", None) or exc
    what = (f"cannot write {filename}" if filename else
            f"a write in its folder {run.directory} failed")
    return (f"run {run.name}: {what} ({reason}); the run folder is in [run] "
            f"output_dir = {run.directory.parent}; once that is mended, the same command "
            "resumes the run")


def _started(directory: Path) -> bool:
    """Whether ``directory`` holds a run that started: anything besides what a run writes
    before its first record (:func:`_never_recorded`; such a folder, left by a run that
    failed early, e.g. its disk was full or its executor did not start, is made anew)."""
    return directory.is_dir() and not _never_recorded(directory)


def _is_temporary(name: str) -> bool:
    """A file of an atomic write cut short (``.<name>.<pid>.tmp`` / ``.part``)."""
    return name.startswith(".") and name.endswith((".tmp", ".part"))


def _never_recorded(directory: Path) -> bool:
    """Whether ``directory`` holds only what a run writes before its first record: the
    :data:`~mcatune.runs.layout.FOLDER_FILES`, and per optimizer a folder of
    :data:`~mcatune.runs.layout.STARTUP_FILES` whose ``evaluations.csv`` has no row past
    its header (or is missing, or empty) and whose ``state.json``, if readable, counts no
    recorded evaluation; the temporary files of writes cut short. Anything else (a row, a
    summary, a continuation, a report, a file of another kind) is a run that started."""
    for entry in directory.iterdir():
        if entry.name in FOLDER_FILES or _is_temporary(entry.name):
            if entry.is_file():
                continue
            return False
        if not entry.is_dir() or entry.is_symlink():
            return False
        for inner in entry.iterdir():
            if not inner.is_file() or not (inner.name in STARTUP_FILES
                                           or _is_temporary(inner.name)):
                return False
        if _rows_in(entry / EVALUATIONS_FILE) > 0:
            return False
        try:
            recorded = json.loads((entry / STATE_FILE).read_text()).get("n_recorded", 0)
        except (OSError, ValueError, AttributeError):
            recorded = 0  # missing or cut short: the CSV is the record, and it has no row
        if recorded:
            return False
    return True


def _rows_in(csv_file: Path) -> int:
    """Whether a record's CSV has a line past its header: 1 if so, 0 when it has none or
    is missing (read no further than the second line)."""
    try:
        with open(csv_file, "rb") as fh:
            lines = (line for line in fh if line.strip())
            return int(next(lines, None) is not None and next(lines, None) is not None)
    except FileNotFoundError:
        return 0


def _clear_unrecorded(directory: Path, config: Any) -> None:
    """Remove a folder of a run that failed before its first record (:func:`_never_recorded`),
    unless a process holds one of its records (its ``.lock``): a RunError then."""
    for lock_path in directory.glob("*/.lock"):
        with open(lock_path, "a") as lock:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                raise RunError(f"run {config.name} is in use by another process "
                               f"({lock_path.parent})") from None
            fcntl.flock(lock, fcntl.LOCK_UN)
    shutil.rmtree(directory)


def _warm_start_record(source: str | Path | None, space: Any, config: Any
                       ) -> dict[str, Any] | None:
    """``warm_start.json`` of a new run warm-started from ``source`` (None: no warm
    start); one-line errors before anything is written."""
    if source is None:
        return None
    continuation.check_warm_startable(space, config.optimizers, config.optimizer_options,
                                      config.seed)
    try:
        other = Run.open(source)
    except RunError as exc:
        raise RunError(f"--warm-start: {exc}") from None
    return continuation.warm_start_record(other, space)


def _exists_error(directory: Path, config: Any) -> RunError:
    if (directory / SUMMARY_FILE).exists():
        return RunError(f"run {config.name} finished ({directory / SUMMARY_FILE}); choose "
                        "another name (a finished run is never overwritten)")
    if (directory / CONFIG_FILE).exists():
        return RunError(f"run {config.name} exists and did not finish ({directory}); resume "
                        "it (mcatune tune with its config) or choose another name")
    return RunError(f"{directory} exists and is not an empty directory; choose another name")


def _make_folder(directory: Path, config: Any, warm_start: Mapping[str, Any] | None = None
                 ) -> None:
    """The run folder with its resolved config and traces (and the warm start's sets),
    written under a short temporary name in the output folder and renamed into place (all
    or nothing; a folder left by a run that failed before its first record is replaced).
    Every failure is one RunError naming the file or folder and ``[run] output_dir``."""
    parent = directory.parent
    key = f"[run] output_dir = {parent}"
    _check_output_dir(parent, key)
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunError(f"{key}: cannot make the folder ({exc.strerror or exc})") from None
    if directory.exists() and not directory.is_dir():
        raise RunError(f"{directory} exists and is not a folder; choose another name or "
                       "another [run] output_dir")
    tmp = parent / f".creating-{os.getpid()}-{secrets.token_hex(4)}"
    try:
        tmp.mkdir()
    except OSError as exc:
        raise RunError(f"{key}: cannot write in it ({exc.strerror or exc})") from None
    writing = directory / CONFIG_FILE
    try:
        (tmp / CONFIG_FILE).write_text(resolved_toml(config), encoding="utf-8")
        writing = directory / TRACES_FILE
        write_json(tmp / TRACES_FILE, traces_record(config))
        if warm_start is not None:
            writing = directory / WARM_START_FILE
            write_json(tmp / WARM_START_FILE, warm_start)
        writing = directory
        if directory.is_dir():  # empty, or the files of a run that never recorded
            _clear_unrecorded(directory, config)
        os.rename(tmp, directory)
    except OSError as exc:
        reason = exc.strerror or getattr(exc, "reason", None) or str(exc)  # a WriteError's
        if exc.errno == errno.ENAMETOOLONG:
            reason += f" (a run name of {len(directory.name)} characters)"
        raise RunError(f"cannot create run {config.name}: writing {writing} failed "
                       f"({reason}); {key}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _check_output_dir(folder: Path, key: str) -> None:
    """A RunError naming ``key`` when ``folder`` is, or lies under, a file (nothing can be
    made there)."""
    for ancestor in (folder, *folder.parents):
        if ancestor.exists() or ancestor.is_symlink():
            if not ancestor.is_dir():
                what = "is a file" if ancestor == folder else f"lies under the file {ancestor}"
                raise RunError(f"{key}: the folder {what}, not a folder")
            return


def _read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise RunError(f"cannot read {path}: {exc}") from exc


def _check_resolved(text: str, where: Path) -> None:
    """RunError when ``text`` is not a resolved run config (written by :meth:`Run.create`)."""
    if not text.startswith(RESOLVED_HEADER):
        raise RunError(f"{where}: not a resolved run config (its first line is not "
                       f"{RESOLVED_HEADER!r}); a run folder is made by mcatune tune")


def _read_config(directory: Path) -> TuneConfig:
    """The config of the run in ``directory``, named and placed as the folder is."""
    path = directory / CONFIG_FILE
    _check_resolved(path.read_text(encoding="utf-8"), path)
    return TuneConfig.from_toml(path, name=directory.name, output_dir=directory.parent)


def tune(config: TuneConfig, progress: bool = True) -> Run:
    """Run (or resume) the tuning described by ``config``; the run.

    Everything is checked before the run folder exists (:meth:`Run.start`); each optimizer
    runs to its budget; an interrupted run is resumed by running the same config again
    (recorded evaluations are not repeated); a finished run is never overwritten. At the
    end the washout defaults and the run's set are re-run on every tuning and validation
    trace (the summary's ``per_trace``)."""
    return Run.start(config).execute(progress)


def open_run(path: str | Path) -> Run:
    """The run in folder ``path`` (:meth:`Run.open`)."""
    return Run.open(path)


__all__ = ["Best", "Run", "open_run", "resolved_toml", "tune"]
