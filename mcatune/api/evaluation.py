"""The scriptable API, ``import mcatune as mt`` (docs/api.md).

One evaluation, a tuning run, an existing run, an FMU build, with the same names and
defaults as a run config:

>>> import mcatune as mt
>>> ev = mt.evaluate({"ta_scale_y": 0.4}, "traces/lap_gt_car.csv")  # doctest: +SKIP
>>> ev.fidelity, ev.feasible, ev.limit_time_s.max()  # doctest: +SKIP
>>> ev.felt["f_y"].plot()  # doctest: +SKIP

- FMUs are named like in a config: a Modelica class of the package's library
  (``"MCATune.ClassicalWashout"``, built on first use into :func:`fmu_dir`) or a path to a
  ``.fmu`` file (relative to the current directory); one resolver,
  :func:`mcatune.runs.tune.resolve_fmu`, for both.
- A trace is a file (our CSV/Parquet, or a JSBSim/X-Plane recording, detected), a
  :class:`~mcatune.signals.traces.Trace`, or a pandas DataFrame with the six MOTION
  columns and a ``time`` column (or a time index, as :attr:`Evaluation.vehicle` has).
- Results are labelled: every time signal is a DataFrame indexed by ``time_s`` with named
  columns (DoFs, pose, actuators); per-actuator figures are Series indexed by actuator;
  ``limit_time_s`` is per actuator wherever it appears here (the time at any stroke end
  is :attr:`Evaluation.any_limit_time_s`).
- :func:`tune` runs a config (a TOML path, a dict of its tables or a
  :class:`~mcatune.runs.tune.TuneConfig`) with overrides (and a ``warm_start`` from
  another run), and returns the :class:`~mcatune.runs.run.Run` it wrote; :func:`open_run`
  opens one from its folder; :func:`continue_run` extends a finished run; :func:`verdict`
  gives a run's verdict.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mcatune.models import DEFAULT_PLATFORM, DEFAULT_WASHOUT

if TYPE_CHECKING:
    import pandas as pd

    from mcatune.evaluation.evaluate import EvaluationResult, Evaluator
    from mcatune.evaluation.indicators import FitnessSpec
    from mcatune.evaluation.workspace import WorkspaceLimits, WorkspaceSpec, WorkspaceUse
    from mcatune.runs.run import Run
    from mcatune.runs.tune_config import TuneConfig
    from mcatune.signals.traces import Trace

TIME_INDEX = "time_s"
"""The name of every time index here (seconds from the trace's start)."""


def fmu_dir() -> Path:
    """Where the project's FMUs are built (:func:`mcatune.builder.build.default_fmu_dir`)."""
    from mcatune.builder.build import DEFAULT_FMU_DIR

    return DEFAULT_FMU_DIR


def build(model: str = DEFAULT_WASHOUT, *, force: bool = False,
          out_dir: str | Path | None = None) -> Path:
    """Build the Modelica class ``model`` of the package's library into an FMU (skipped
    when it is up to date, unless ``force``); returns its path.

    >>> import mcatune as mt
    >>> mt.build("MCAPlatforms.Rig3DOF").name  # doctest: +SKIP
    'Rig3DOF.fmu'
    """
    from mcatune.builder import build_fmu

    return build_fmu(model, out_dir=out_dir, force=force)


def resolve_fmu(spec: str | Path) -> Path:
    """An FMU from a Modelica class name (built on first use) or a ``.fmu`` path (relative
    to the current directory), the way a config names it."""
    from mcatune.errors import ConfigError
    from mcatune.runs.tune_config import resolve_fmu as resolve

    text = str(spec)
    if isinstance(spec, Path) and not text.endswith(".fmu"):
        raise ConfigError(f"FMU path {spec} must end in .fmu (or give a Modelica class name)")
    return resolve(text, Path.cwd())


def as_trace(trace: Any, name: str = "trace") -> Trace:
    """A :class:`~mcatune.signals.traces.Trace` from a file, a Trace or a DataFrame (columns
    ``time`` and MOTION, or MOTION on a numeric time index); checked like a file."""
    import numpy as np
    import pandas as pd

    from mcatune.conventions import MOTION
    from mcatune.errors import TraceError
    from mcatune.signals.traces import TIME_COLUMN, Trace, trace_from_arrays

    if isinstance(trace, Trace):
        return trace
    if isinstance(trace, (str, Path)):
        from mcatune.signals.importers import import_trace

        return import_trace(trace)
    if isinstance(trace, pd.DataFrame):
        missing = [c for c in MOTION if c not in trace.columns]
        if missing:
            raise TraceError(f"trace DataFrame: missing column(s) {', '.join(missing)} "
                             f"(needs {TIME_COLUMN} and {', '.join(MOTION)})")
        if TIME_COLUMN in trace.columns:
            time_s = trace[TIME_COLUMN].to_numpy(dtype=float)
        elif pd.api.types.is_numeric_dtype(trace.index.dtype) and not isinstance(
                trace.index, pd.RangeIndex):
            time_s = trace.index.to_numpy(dtype=float)
        else:
            raise TraceError(f"trace DataFrame: no {TIME_COLUMN!r} column and no numeric "
                             "time index (seconds)")
        extra = [str(c) for c in trace.columns if c not in (TIME_COLUMN, *MOTION)]
        notes = (f"ignored extra column(s): {', '.join(extra)}",) if extra else ()
        motion = np.column_stack([trace[c].to_numpy(dtype=float) for c in MOTION])
        return trace_from_arrays(time_s, motion, name, notes)
    raise TraceError(f"a trace must be a file path, a Trace or a pandas DataFrame, got "
                     f"{type(trace).__name__}")


class Evaluation:
    """One evaluation with labelled results (what :func:`evaluate` returns).

    Figures: :attr:`fidelity` (the indicators' combination, 1 is a perfect match),
    :attr:`fitness` (what a tuning minimises: fidelity, OMCT terms, workspace rule),
    :attr:`indicators` (DoF x metric), :attr:`feasible`. Signals, DataFrames indexed by
    ``time_s``: :attr:`vehicle` and :attr:`felt` (columns MOTION: f_x f_y f_z in m/s^2,
    w_x w_y w_z in rad/s), :attr:`commanded_pose` and :attr:`actual_pose` (columns POSE:
    x y z in m, roll pitch yaw in rad), :attr:`washout_signals`, :attr:`actuator_length_m`
    and :attr:`actuator_velocity_m_s` (columns ``actuator 1``...). Per actuator (Series):
    :attr:`limit_time_s`, :attr:`stroke_fraction`; all of them in :attr:`workspace`.
    :attr:`raw` is the underlying :class:`~mcatune.evaluation.evaluate.EvaluationResult`.
    """

    def __init__(self, raw: EvaluationResult, limits: WorkspaceLimits | None = None) -> None:
        self.raw = raw
        self.limits = limits

    # -- figures ---------------------------------------------------------------------------
    @property
    def parameters(self) -> dict[str, float]:
        """Every parameter set on the washout (the given ones and the fixed settings)."""
        return dict(self.raw.parameters)

    @property
    def fidelity(self) -> float:
        return float(self.raw.fidelity)

    @property
    def fitness(self) -> float:
        return float(self.raw.fitness)

    @property
    def indicators(self) -> pd.DataFrame:
        """Rows DoF, columns metric (NAAD, AAS, NPC, ED...)."""
        return self.raw.indicators

    @property
    def workspace_use(self) -> WorkspaceUse:
        return self.raw.workspace_use

    @property
    def feasible(self) -> bool:
        """No stroke end reached and no limit of the ``[workspace]`` rule exceeded."""
        return bool(self.raw.workspace_use.feasible)

    @property
    def any_limit_time_s(self) -> float:
        """Time (s) during which at least one actuator was at a stroke end."""
        return float(self.raw.workspace_use.limit_time_s)

    @property
    def unproduced_dofs(self) -> tuple[str, ...]:
        """Motion DoFs the platform cannot produce (none for a hexapod)."""
        return tuple(self.raw.unproduced_dofs)

    # -- labelled signals ------------------------------------------------------------------
    @cached_property
    def _time_index(self) -> pd.Index:
        import pandas as pd

        return pd.Index(self.raw.time_s, name=TIME_INDEX)

    def _frame(self, values: Any, columns: Any, name: str) -> pd.DataFrame:
        import pandas as pd

        return pd.DataFrame(values, index=self._time_index,
                            columns=pd.Index(list(columns), name=name))

    @property
    def actuators(self) -> list[str]:
        """The actuators' labels, ``actuator 1``..."""
        return [f"actuator {i + 1}" for i in range(self.raw.actuator_length_m.shape[1])]

    @cached_property
    def vehicle(self) -> pd.DataFrame:
        """The trace replayed (MOTION columns)."""
        from mcatune.conventions import MOTION

        return self._frame(self.raw.vehicle, MOTION, "dof")

    @cached_property
    def felt(self) -> pd.DataFrame:
        """The motion felt at the occupant's head on the platform (MOTION columns)."""
        from mcatune.conventions import MOTION

        return self._frame(self.raw.felt, MOTION, "dof")

    @cached_property
    def commanded_pose(self) -> pd.DataFrame:
        """The pose the washout commands (POSE columns, from neutral)."""
        from mcatune.conventions import POSE

        return self._frame(self.raw.commanded_pose, POSE, "dof")

    @cached_property
    def actual_pose(self) -> pd.DataFrame:
        """The pose the platform reaches (POSE columns, from neutral)."""
        from mcatune.conventions import POSE

        return self._frame(self.raw.actual_pose, POSE, "dof")

    @cached_property
    def washout_signals(self) -> pd.DataFrame:
        """The washout's other outputs: translational acceleration and tilt commands."""
        from mcatune.evaluation.evaluate import WASHOUT_EXTRA

        return self._frame(self.raw.washout_extra, WASHOUT_EXTRA, "signal")

    @cached_property
    def actuator_length_m(self) -> pd.DataFrame:
        return self._frame(self.raw.actuator_length_m, self.actuators, "actuator")

    @cached_property
    def actuator_velocity_m_s(self) -> pd.DataFrame:
        return self._frame(self.raw.actuator_velocity_m_s, self.actuators, "actuator")

    # -- per actuator ------------------------------------------------------------------
    @cached_property
    def workspace(self) -> pd.DataFrame:
        """Per actuator: ``stroke_fraction`` (peak |l - l_mid| / half stroke),
        ``limit_time_s`` (time at a stroke end, from the lengths), ``velocity_fraction``,
        ``reported_limit_time_s`` (the platform's own count, NaN when it has none)."""
        return self.raw.workspace()

    @property
    def limit_time_s(self) -> pd.Series:
        """Per actuator, the time (s) at a stroke end."""
        return self.workspace["limit_time_s"]

    @property
    def stroke_fraction(self) -> pd.Series:
        """Per actuator, the peak stroke used as a fraction of the half stroke."""
        return self.workspace["stroke_fraction"]

    def to_frame(self) -> pd.DataFrame:
        """Every signal in one DataFrame indexed by ``time_s``, columns (group, name)."""
        import pandas as pd

        return pd.concat({"vehicle": self.vehicle, "felt": self.felt,
                          "commanded_pose": self.commanded_pose,
                          "actual_pose": self.actual_pose, "washout": self.washout_signals,
                          "actuator_length_m": self.actuator_length_m}, axis=1)

    def plot(self) -> Any:
        """Felt vs vehicle per DoF, pose and actuator lengths (with the platform's stroke
        ends) on one matplotlib Figure."""
        return self.raw.plot(self.limits)

    def _repr_html_(self) -> str:
        return self.raw._repr_html_()

    def __repr__(self) -> str:
        return (f"Evaluation(fidelity={self.fidelity:.6g}, fitness={self.fitness:.6g}, "
                f"feasible={self.feasible}, trace={self.raw.trace_label or 'trace'!r}, "
                f"{len(self.raw.time_s)} samples)")


class Simulator:
    """The washout and platform FMUs loaded once, replaying one trace: call it with a
    parameter set for an :class:`Evaluation` (what :func:`evaluate` does once).

    >>> import mcatune as mt
    >>> with mt.simulator("traces/lap_gt_car.csv") as sim:  # doctest: +SKIP
    ...     a, b = sim({"ta_scale_y": 0.4}), sim({"ta_scale_y": 0.6})
    """

    def __init__(self, evaluator: Evaluator, outside_range: Sequence[str] = ()) -> None:
        self._evaluator = evaluator
        self._outside_range = tuple(outside_range)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The washout FMU's parameters (what ``params`` may name)."""
        return tuple(self._evaluator.parameter_names)

    @property
    def trace(self) -> Trace:
        return self._evaluator.trace

    def __call__(self, params: Mapping[str, float] | None = None) -> Evaluation:
        ev = self._evaluator
        ev.check_ranges(dict(params or {}), self._outside_range)
        return Evaluation(ev.evaluate(dict(params or {})), ev.workspace_limits)

    def close(self) -> None:
        self._evaluator.close()

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def simulator(trace: Any, washout: str | Path = DEFAULT_WASHOUT,
              platform: str | Path = DEFAULT_PLATFORM, mapping: str | Path | None = None, *,
              fitness: FitnessSpec | None = None, workspace: WorkspaceSpec | None = None,
              head_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
              washout_solver_step_s: float | None = None,
              platform_solver_step_s: float | None = None,
              platform_parameters: Mapping[str, float] | None = None,
              outside_range: Sequence[str] = ()) -> Simulator:
    """A :class:`Simulator` for ``trace`` (arguments as :func:`evaluate`)."""
    from mcatune.evaluation.evaluate import (
        DEFAULT_PLATFORM_SOLVER_STEP_S,
        DEFAULT_WASHOUT_SOLVER_STEP_S,
        EvaluationSetup,
        Evaluator,
    )
    from mcatune.evaluation.indicators import FitnessSpec
    from mcatune.evaluation.workspace import WorkspaceSpec

    trace_obj = as_trace(trace)
    setup = EvaluationSetup(
        washout_fmu=resolve_fmu(washout),
        platform_fmu=resolve_fmu(platform),
        trace_path=Path(trace_obj.name),
        platform_mapping=Path(mapping) if mapping is not None else None,
        fitness=fitness or FitnessSpec(),
        head_offset_m=tuple(float(v) for v in head_offset_m),  # type: ignore[arg-type]
        workspace=workspace or WorkspaceSpec(),
        washout_solver_step_s=(DEFAULT_WASHOUT_SOLVER_STEP_S if washout_solver_step_s is None
                               else washout_solver_step_s),
        platform_solver_step_s=(DEFAULT_PLATFORM_SOLVER_STEP_S
                                if platform_solver_step_s is None else platform_solver_step_s),
        platform_parameters=tuple(sorted((str(k), float(v))
                                         for k, v in (platform_parameters or {}).items())),
    )
    return Simulator(Evaluator(setup, trace=trace_obj), outside_range)


def evaluate(params: Mapping[str, float] | None, trace: Any,
             washout: str | Path = DEFAULT_WASHOUT, platform: str | Path = DEFAULT_PLATFORM,
             mapping: str | Path | None = None, *, fitness: FitnessSpec | None = None,
             workspace: WorkspaceSpec | None = None,
             head_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
             washout_solver_step_s: float | None = None,
             platform_solver_step_s: float | None = None,
             platform_parameters: Mapping[str, float] | None = None,
             outside_range: Sequence[str] = ()) -> Evaluation:
    """Replay ``trace`` through the washout with ``params`` (None or {}: its defaults) and
    the platform; the labelled :class:`Evaluation`.

    ``washout``/``platform``: a Modelica class name or a ``.fmu`` path; ``mapping``: the
    vendor mapping TOML of a platform FMU with other names or units; ``fitness`` and
    ``workspace``: a config's ``[fitness]`` and ``[workspace]``
    (:class:`~mcatune.evaluation.indicators.FitnessSpec`, :class:`~mcatune.evaluation.workspace.WorkspaceSpec`);
    solver steps default to one RK4 sub-step per 10 ms, as in a run;
    ``platform_parameters``: platform FMU parameter values (a config's ``[platform]
    parameters``); ``outside_range``: washout parameters that may lie outside their declared
    range on purpose (a config's ``[search] outside_range``; every other value is checked).

    >>> import mcatune as mt
    >>> ev = mt.evaluate({"ta_scale_y": 0.4}, "traces/lap_gt_car.csv")  # doctest: +SKIP
    >>> round(ev.fidelity, 3), ev.feasible  # doctest: +SKIP
    """
    with simulator(trace, washout, platform, mapping, fitness=fitness, workspace=workspace,
                   head_offset_m=head_offset_m, washout_solver_step_s=washout_solver_step_s,
                   platform_solver_step_s=platform_solver_step_s,
                   platform_parameters=platform_parameters,
                   outside_range=outside_range) as sim:
        return sim(params)


# -- runs ------------------------------------------------------------------------------------
def open_run(path: str | Path) -> Run:
    """The run in folder ``path`` (:meth:`mcatune.runs.run.Run.open`: its config, records,
    ``evaluations``, ``best``, ``report()``).

    >>> import mcatune as mt
    >>> run = mt.open_run("runs/demo")  # doctest: +SKIP
    >>> run.best.fitness, len(run.evaluations)  # doctest: +SKIP
    """
    from mcatune.runs.run import Run

    return Run.open(path)


def tune(config: str | Path | Mapping[str, Any] | TuneConfig, *, progress: bool = True,
         warm_start: str | Path | None = None, **overrides: Any) -> Run:
    """Run (or resume) a tuning and return its :class:`~mcatune.runs.run.Run`
    (:func:`mcatune.runs.tune.tune`: everything checked before the folder exists; a
    finished run is never overwritten). Its ``summary.json`` holds the verdict
    (``run.verdict()``).

    ``config``: a TOML file, a dict of its tables (paths relative to the current
    directory) or a :class:`~mcatune.runs.tune.TuneConfig`; ``overrides``: TuneConfig
    fields (``name``, ``max_evaluations``, ``output_dir``, ``n_workers``, ``executor``...);
    ``warm_start``: another run's folder, whose best feasible sets the optimizers start
    from (``docs/runs.md``; recorded in the new run, which resumes with the same sets).

    >>> import mcatune as mt
    >>> run = mt.tune("configs/demo.toml", name="scripted", max_evaluations=20)  # doctest: +SKIP
    >>> run.best.parameters  # doctest: +SKIP
    """
    from mcatune.errors import ConfigError
    from mcatune.runs.run import Run
    from mcatune.runs.tune_config import TuneConfig

    if isinstance(config, TuneConfig):
        fields = {f.name for f in dataclasses.fields(TuneConfig)}
        unknown = sorted(set(overrides) - fields)
        if unknown:
            raise ConfigError(f"unknown override(s) {', '.join(map(repr, unknown))}")
        cfg = dataclasses.replace(config, **{k: v for k, v in overrides.items()
                                             if v is not None})
    elif isinstance(config, (str, Path)):
        cfg = TuneConfig.from_toml(config, **overrides)
    elif isinstance(config, Mapping):
        cfg = TuneConfig.from_dict(config, base_dir=Path.cwd(), **overrides)
    else:
        raise ConfigError(f"a config must be a TOML path, a dict or a TuneConfig, got "
                          f"{type(config).__name__}")
    if cfg.executor == "dask" and not cfg.scheduler:
        where = unguarded_main_call()
        if where is not None:
            raise ConfigError(f"{where}: a local dask cluster starts its workers by importing "
                              "this script again; put the script's calls under "
                              "`if __name__ == \"__main__\":`")
    run = Run.start(cfg, warm_start=warm_start)
    run.execute(progress)
    return run


def continue_run(path: str | Path, evaluations: int, *, progress: bool = True,
                 report: bool | None = None, **execution: Any) -> Run:
    """Extend the finished run in ``path`` by ``evaluations`` per optimizer from each
    optimizer's state (:meth:`mcatune.runs.run.Run.continue_by`): records appended, summary and
    verdict written anew, the report rebuilt if the run had one (``report``: True always,
    False never). Called again with the same number, an interrupted continuation goes on
    without repeating evaluations; a run that did not finish is a RunError (resume it with
    :func:`tune`). ``execution``: ``executor``, ``n_workers``... for this session.

    >>> import mcatune as mt
    >>> run = mt.api.continue_run("runs/demo", 200)  # doctest: +SKIP
    >>> run.summary["best_fitness"], run.verdict()["level"]  # doctest: +SKIP
    """
    from mcatune.runs.run import Run

    run = Run.open(path)
    run.continue_by(evaluations, progress=progress, report=report, **execution)
    return run


def verdict(path: str | Path) -> dict[str, Any]:
    """The verdict of the finished run in ``path`` (:meth:`mcatune.runs.run.Run.verdict`:
    ``{"level": "green"|"amber"|"red", "lines": [...]}``, computed and stored in its
    ``summary.json`` if missing)."""
    from mcatune.runs.run import Run

    return Run.open(path).verdict()


def unguarded_main_call() -> str | None:
    """``"<script> line N"`` when the caller runs in the top-level code of the ``__main__``
    script outside an ``if __name__ == "__main__":`` block, else None (an interactive
    session, ``python -c``, a guarded call, or a source that cannot be read).

    Worker processes started by multiprocessing's "spawn" method (dask's local cluster)
    import the main script again; unguarded, its calls run again in every worker, which
    then fails while starting with multiprocessing's long bootstrapping error.
    """
    import ast
    import sys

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
    import ast

    if not (isinstance(test, ast.Compare) and len(test.ops) == 1
            and isinstance(test.ops[0], ast.Eq)):
        return False
    sides = [test.left, test.comparators[0]]
    names = [s for s in sides if isinstance(s, ast.Name) and s.id == "__name__"]
    consts = [s for s in sides if isinstance(s, ast.Constant) and s.value == "__main__"]
    return len(names) == 1 and len(consts) == 1
