"""Runs in the API: load a config, tune it, open, continue, judge and report a run (what
``mcatune tune``, ``continue``, ``verdict`` and ``report`` do).

>>> import mcatune as mt
>>> run = mt.tune("configs/demo.toml", name="scripted", max_evaluations=20)  # doctest: +SKIP
>>> run.best.parameters, mt.verdict(run.directory)["level"]  # doctest: +SKIP
>>> html, pdf = mt.write_report(run)  # doctest: +SKIP
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mcatune.errors import ConfigError
from mcatune.runs.layout import REPORT_DIR
from mcatune.runs.run import Run
from mcatune.runs.tune_config import TuneConfig

ConfigLike = str | Path | Mapping[str, Any] | TuneConfig
"""A run config: a TOML file, a dict of its tables (paths relative to the current
directory) or a :class:`~mcatune.runs.tune_config.TuneConfig`."""


def load_config(config: ConfigLike | None = None, **overrides: Any) -> TuneConfig:
    """The :class:`~mcatune.runs.tune_config.TuneConfig` of ``config`` with ``overrides``
    (TuneConfig fields; None values are left out). ``config=None``: a config of the
    overrides alone (name ``"api"``, paths relative to the current directory), as a
    command without ``--config`` builds it."""
    given = {k: v for k, v in overrides.items() if v is not None}
    if config is None:
        return TuneConfig(name=given.pop("name", "api"), base_dir=Path.cwd(), **given)
    if isinstance(config, TuneConfig):
        unknown = sorted(set(given) - set(TuneConfig.model_fields))
        if unknown:
            raise ConfigError(f"unknown override(s) {', '.join(map(repr, unknown))}")
        return config.replace(**given)
    if isinstance(config, (str, Path)):
        return TuneConfig.from_toml(config, **given)
    if isinstance(config, Mapping):
        return TuneConfig.from_tables(config, base_dir=Path.cwd(), **given)
    raise ConfigError(f"a config must be a TOML path, a dict or a TuneConfig, got "
                      f"{type(config).__name__}")


def open_run(path: str | Path | Run) -> Run:
    """The run in folder ``path`` (:meth:`mcatune.runs.run.Run.open`: its config, records,
    ``evaluations``, ``best``); a :class:`Run` is returned as it is.

    >>> import mcatune as mt
    >>> run = mt.open_run("runs/demo")  # doctest: +SKIP
    >>> run.best.fitness, len(run.evaluations)  # doctest: +SKIP
    """
    return path if isinstance(path, Run) else Run.open(path)


def default_report_dir(run_dir: str | Path) -> Path:
    """Where a run's report goes by default: inside the run folder (``<run>/report/``), so
    runs of the same name in different output folders never share one."""
    return Path(run_dir).resolve() / REPORT_DIR


def tune(config: ConfigLike, *, progress: bool = True, warm_start: str | Path | None = None,
         **overrides: Any) -> Run:
    """Run (or resume) a tuning and return its :class:`~mcatune.runs.run.Run`
    (everything checked before the folder exists; a finished run is never overwritten).
    Its summary holds the verdict (``run.verdict()``).

    ``config``: see :func:`load_config`; ``overrides``: TuneConfig fields (``name``,
    ``max_evaluations``, ``output_dir``, ``n_workers``, ``executor``, ``traces``...);
    ``warm_start``: another run's folder, whose best feasible sets the optimizers start
    from (``docs/runs.md``; recorded in the new run, which resumes with the same sets).

    >>> import mcatune as mt
    >>> run = mt.tune("configs/demo.toml", name="scripted", max_evaluations=20)  # doctest: +SKIP
    >>> run.best.parameters  # doctest: +SKIP
    """
    cfg = load_config(config, **overrides)
    if cfg.executor == "dask" and not cfg.scheduler:
        where = unguarded_main_call()
        if where is not None:
            raise ConfigError(f"{where}: a local dask cluster starts its workers by importing "
                              "this script again; put the script's calls under "
                              "`if __name__ == \"__main__\":`")
    run = Run.start(cfg, warm_start=warm_start)
    run.execute(progress)
    return run


def continue_run(path: str | Path | Run, evaluations: int, *, progress: bool = True,
                 report: bool | None = None, **execution: Any) -> Run:
    """Extend the finished run in ``path`` by ``evaluations`` per optimizer from each
    optimizer's state (:meth:`mcatune.runs.run.Run.continue_by`): records appended, summary
    and verdict written anew, the report rebuilt if the run had one (``report``: True
    always, False never). Called again with the same number, an interrupted continuation
    goes on without repeating evaluations; a run that did not finish is a RunError (resume
    it with :func:`tune`). ``execution``: ``executor``, ``n_workers``... for this session.

    >>> import mcatune as mt
    >>> run = mt.continue_run("runs/demo", 200)  # doctest: +SKIP
    >>> run.summary.best_fitness, run.verdict()["level"]  # doctest: +SKIP
    """
    run = open_run(path)
    run.continue_by(evaluations, progress=progress, **execution)
    if report or (report is None and run.continuations[-1].get("report")):
        write_report(run, progress=progress)
    return run


def verdict(path: str | Path | Run) -> dict[str, Any]:
    """The verdict of the finished run in ``path`` (:meth:`mcatune.runs.run.Run.verdict`:
    ``{"level": "green"|"amber"|"red", "lines": [...]}``, computed and stored in its
    summary if missing)."""
    return open_run(path).verdict()


def write_report(run: str | Path | Run, out: str | Path | None = None,
                 chosen_by: str | None = None, progress: bool = True) -> tuple[Path, Path]:
    """Write the HTML and PDF report of ``run`` (a folder or a :class:`Run`) into ``out``
    (default ``<run>/report/``); (html, pdf). The defaults and the best set are
    re-evaluated once each (the data a verdict was just computed from is reused). A
    failed write names the file and ``chosen_by`` (the option that gave ``out``).
    ``progress``: a line on stderr per stage ("report: figures 3/11", "report: PDF").

    Named ``write_report``, not ``report``: ``mcatune.report`` is the report package, which
    Python binds to that attribute of ``mcatune`` once it is imported."""
    from mcatune.report import build  # lazy: +2.3 s (matplotlib, casadi, control) on import
    from mcatune.report.render import pdf_helper_ahead  # lazy: with build, above

    say = _stderr_line if progress else None
    run = open_run(run)
    if say:
        say("report: collecting the run's data")
    with pdf_helper_ahead():  # WeasyPrint imported in a helper while the data are collected
        return build.write_report(run.collect(), run.report_dir if out is None else Path(out),
                                  chosen_by if out is not None else None, progress=say)


def _stderr_line(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def unguarded_main_call() -> str | None:
    """``"<script> line N"`` when the caller runs in the top-level code of the ``__main__``
    script outside an ``if __name__ == "__main__":`` block, else None (an interactive
    session, ``python -c``, a guarded call, or a source that cannot be read).

    Worker processes started by multiprocessing's "spawn" method (dask's local cluster)
    import the main script again; unguarded, its calls run again in every worker, which
    then fails while starting with multiprocessing's long bootstrapping error.
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if not path or not Path(path).is_file():
        return None
    frame = sys._getframe(1)
    while frame is not None and not (frame.f_code.co_name == "<module>"
                                     and frame.f_globals is vars(main)):
        frame = frame.f_back
    if frame is None:
        return None
    line = frame.f_lineno
    try:
        tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    except (OSError, SyntaxError, ValueError):
        return None
    for stmt in tree.body:
        if stmt.lineno <= line <= (stmt.end_lineno or stmt.lineno):
            if isinstance(stmt, ast.If) and _is_main_guard(stmt.test):
                return None
            return f"{Path(path).name} line {line}"
    return None


def _is_main_guard(test: Any) -> bool:
    """``__name__ == "__main__"`` (either side)."""
    if not (isinstance(test, ast.Compare) and len(test.ops) == 1
            and isinstance(test.ops[0], ast.Eq)):
        return False
    sides = [test.left, test.comparators[0]]
    names = [s for s in sides if isinstance(s, ast.Name) and s.id == "__name__"]
    consts = [s for s in sides if isinstance(s, ast.Constant) and s.value == "__main__"]
    return len(names) == 1 and len(consts) == 1
