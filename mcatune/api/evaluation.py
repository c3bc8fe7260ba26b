"""One evaluation in the API, ``import mcatune as mt`` (docs/api.md): a trace through the
washout and platform FMUs with one parameter set, the results labelled.

>>> import mcatune as mt
>>> ev = mt.evaluate({"ta_scale_y": 0.4}, "traces/lap_gt_car.csv")  # doctest: +SKIP
>>> ev.fidelity, ev.feasible, ev.limit_time_s.max()  # doctest: +SKIP
>>> ev.felt["f_y"].plot()  # doctest: +SKIP

- FMUs are named like in a config: a Modelica class of the package's library
  (``"MCATune.ClassicalWashout"``, built on first use into :func:`mcatune.api.building.fmu_dir`)
  or a path to a ``.fmu`` file (relative to the current directory); one resolver,
  :func:`mcatune.runs.tune_config.resolve_fmu`, for both.
- A trace is a file (our CSV/Parquet, or a JSBSim/X-Plane recording, detected), a
  :class:`~mcatune.signals.traces.Trace`, or a pandas DataFrame with the six MOTION
  columns and a ``time`` column (or a time index, as :attr:`Evaluation.vehicle` has).
- Results are labelled: every time signal is a DataFrame indexed by ``time_s`` with named
  columns (DoFs, pose, actuators); per-actuator figures are Series indexed by actuator;
  ``limit_time_s`` is per actuator wherever it appears here (the time at any stroke end
  is :attr:`Evaluation.any_limit_time_s`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import cached_property
from pathlib import Path
from typing import Any

import pandas as pd

from mcatune.api.traces import as_trace
from mcatune.conventions import MOTION, POSE
from mcatune.errors import ConfigError
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.evaluation.fitness_spec import FitnessSpec
from mcatune.evaluation.results import EvaluationResult
from mcatune.evaluation.trace_specs import (
    DEFAULT_PLATFORM_SOLVER_STEP_S,
    DEFAULT_WASHOUT_SOLVER_STEP_S,
    WASHOUT_EXTRA,
)
from mcatune.evaluation.workspace import WorkspaceLimits, WorkspaceSpec, WorkspaceUse
from mcatune.models import DEFAULT_PLATFORM, DEFAULT_WASHOUT
from mcatune.report.result_view import plot_result, result_html
from mcatune.runs.tune_config import resolve_fmu as resolve_config_fmu
from mcatune.signals.traces import Trace

TIME_INDEX = "time_s"
"""The name of every time index here (seconds from the trace's start)."""


def resolve_fmu(spec: str | Path) -> Path:
    """An FMU from a Modelica class name (built on first use) or a ``.fmu`` path (relative
    to the current directory), the way a config names it."""
    text = str(spec)
    if isinstance(spec, Path) and not text.endswith(".fmu"):
        raise ConfigError(f"FMU path {spec} must end in .fmu (or give a Modelica class name)")
    return resolve_config_fmu(text, Path.cwd())


FALSE_CUE_COLUMNS = ("duration_s", "longest_s", "peak", "threshold", "against_s",
                     "without_s")


def false_cue_table(use: Any) -> pd.DataFrame:
    """One trace's ``FalseCueUse`` as a table, a row per channel (:data:`FALSE_CUE_COLUMNS`);
    summed over the traces of a set measured on several."""
    rows: dict[str, dict[str, float]] = {}
    for trace in (use.cues if use is not None else ()):
        for dof, c in trace.items():
            row = rows.setdefault(dof, dict.fromkeys(FALSE_CUE_COLUMNS, 0.0))
            for col in ("duration_s", "against_s", "without_s"):
                row[col] += float(getattr(c, col))
            row["longest_s"] = max(row["longest_s"], float(c.longest_s))
            row["peak"] = max(row["peak"], float(c.peak))
            row["threshold"] = float(c.threshold)
    return pd.DataFrame.from_dict(rows, orient="index", columns=list(FALSE_CUE_COLUMNS)
                                  ).rename_axis("dof")


MISSING_CUE_COLUMNS = ("missed_s", "deficit_s", "n_episodes", "shared_s",
                       "longest_s", "vehicle_peak", "felt_peak", "threshold")


def missing_cue_table(use: Any) -> pd.DataFrame:
    """A ``MissingCueUse`` as a table, a row per channel (:data:`MISSING_CUE_COLUMNS`:
    ``missed_s`` what the set misses and the reference feels, ``shared_s`` what both
    miss); summed over the traces of a set measured on several."""
    rows: dict[str, dict[str, float]] = {}
    for trace in (use.cues if use is not None else ()):
        for dof, c in trace.items():
            row = rows.setdefault(dof, dict.fromkeys(MISSING_CUE_COLUMNS, 0.0))
            for col in ("missed_s", "deficit_s", "n_episodes", "shared_s"):
                row[col] += float(getattr(c, col))
            for col in ("longest_s", "vehicle_peak", "felt_peak"):
                row[col] = max(row[col], float(getattr(c, col)))
            row["threshold"] = float(c.threshold)
    return pd.DataFrame.from_dict(rows, orient="index", columns=list(MISSING_CUE_COLUMNS)
                                  ).rename_axis("dof")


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
    :attr:`raw` is the underlying :class:`~mcatune.evaluation.results.EvaluationResult`.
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
    def false_cues(self) -> pd.DataFrame:
        """Per motion channel (rows ``f_x`` ... ``w_z``): the felt motion flagged as a false
        cue (``docs/false-cues.md``), what the ``[false_cues]`` rule and the verdict judge:
        ``duration_s``, ``longest_s``, ``peak`` (SI), ``threshold``, ``against_s``,
        ``without_s``. Empty when the evaluation measured none."""
        return false_cue_table(self.raw.false_cue_use)

    @property
    def missing_cues(self) -> pd.DataFrame:
        """Per motion channel: the vehicle's motion the occupant never feels
        (``docs/false-cues.md``, "Missing cues"), what the ``[missing_cues]`` rule and the
        verdict judge: :data:`MISSING_CUE_COLUMNS`. Empty when none was measured."""
        return missing_cue_table(getattr(self.raw, "missing_cue_use", None))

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
        return pd.Index(self.raw.time_s, name=TIME_INDEX)

    def _frame(self, values: Any, columns: Any, name: str) -> pd.DataFrame:
        return pd.DataFrame(values, index=self._time_index,
                            columns=pd.Index(list(columns), name=name))

    @property
    def actuators(self) -> list[str]:
        """The actuators' labels, ``actuator 1``..."""
        return [f"actuator {i + 1}" for i in range(self.raw.actuator_length_m.shape[1])]

    @cached_property
    def vehicle(self) -> pd.DataFrame:
        """The trace replayed (MOTION columns)."""
        return self._frame(self.raw.vehicle, MOTION, "dof")

    @cached_property
    def felt(self) -> pd.DataFrame:
        """The motion felt at the occupant's head on the platform (MOTION columns)."""
        return self._frame(self.raw.felt, MOTION, "dof")

    @cached_property
    def commanded_pose(self) -> pd.DataFrame:
        """The pose the washout commands (POSE columns, from neutral)."""
        return self._frame(self.raw.commanded_pose, POSE, "dof")

    @cached_property
    def actual_pose(self) -> pd.DataFrame:
        """The pose the platform reaches (POSE columns, from neutral)."""
        return self._frame(self.raw.actual_pose, POSE, "dof")

    @cached_property
    def washout_signals(self) -> pd.DataFrame:
        """The washout's other outputs: translational acceleration and tilt commands."""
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
        return pd.concat({"vehicle": self.vehicle, "felt": self.felt,
                          "commanded_pose": self.commanded_pose,
                          "actual_pose": self.actual_pose, "washout": self.washout_signals,
                          "actuator_length_m": self.actuator_length_m}, axis=1)

    def plot(self) -> Any:
        """Felt vs vehicle per DoF, pose and actuator lengths (with the platform's stroke
        ends) on one matplotlib Figure."""
        return plot_result(self.raw, self.limits)

    def _repr_html_(self) -> str:
        return result_html(self.raw)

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
    (:class:`~mcatune.evaluation.fitness_spec.FitnessSpec`,
    :class:`~mcatune.evaluation.workspace.WorkspaceSpec`);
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
