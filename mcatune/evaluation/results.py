"""What an evaluation gives: one trace's :class:`EvaluationResult` (signals, indicators,
workspace use, false cues, envelope certificate) and several traces'
:class:`MultiTraceResult`."""


from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mcatune.conventions import MOTION, POSE
from mcatune.evaluation.cues import FalseCueUse
from mcatune.evaluation.envelope import EnvelopeCertificate
from mcatune.evaluation.indicators import FrameOnRead, IndicatorTable, stored_table
from mcatune.evaluation.missing_cues import MissingCueUse
from mcatune.evaluation.trace_specs import WASHOUT_EXTRA
from mcatune.evaluation.workspace import (
    WorkspaceUse,
)

if TYPE_CHECKING:  # pandas only where a frame is built: a worker never imports it
    import pandas as pd


@dataclass
class EvaluationResult:
    """Signals, per-DoF indicators, fidelity, fitness and workspace use of one evaluation.

    ``fidelity`` is the indicators' combination alone; ``fitness`` what the optimizer
    minimises (fidelity + OMCT terms, then the workspace rule of ``setup.workspace``).
    """

    parameters: dict[str, float]
    time_s: np.ndarray
    vehicle: np.ndarray  # (n, 6) MOTION order
    felt: np.ndarray  # (n, 6) MOTION order
    commanded_pose: np.ndarray  # (n, 6) POSE order
    actual_pose: np.ndarray  # (n, 6) POSE order
    washout_extra: np.ndarray  # (n, 5) WASHOUT_EXTRA order
    actuator_length_m: np.ndarray  # (n, N)
    actuator_velocity_m_s: np.ndarray  # (n, N)
    limit_time_s: np.ndarray  # (N,) time at a limit per actuator as the platform reports it
    indicators: pd.DataFrame = FrameOnRead()  # rows DoF, columns metric
    """Held as numpy cells until read (:class:`~mcatune.evaluation.indicators.FrameOnRead`)."""
    fidelity: float
    fitness: float
    workspace_use: WorkspaceUse
    timings_s: dict[str, float]
    unproduced_dofs: tuple[str, ...] = ()
    omct_penalty: float | None = None
    trace_label: str = ""
    comparison: str = "felt"
    """What the indicators compared: "felt" (vehicle vs felt) or "perceived" (both through
    the vestibular models; ``FitnessSpec.compare``)."""
    perceived_vehicle: np.ndarray | None = None  # (n, 6) MOTION order, "perceived" only
    perceived_felt: np.ndarray | None = None  # (n, 6) MOTION order, "perceived" only
    false_cue_use: FalseCueUse | None = None
    """The false cues felt (:mod:`mcatune.evaluation.cues`), as the fitness saw them."""
    constraint_violation: float = 0.0
    """The sum of the violations of the rules in constraint mode (0: feasible)."""
    envelope: EnvelopeCertificate | None = None
    """The set's envelope certificate (``[envelope]``; one per set, the same on every
    trace)."""
    missing_cue_use: MissingCueUse | None = None
    """The missing cues (:mod:`mcatune.evaluation.missing_cues`), as the fitness saw them."""

    @property
    def compared(self) -> tuple[np.ndarray, np.ndarray]:
        """The two (n, 6) signals the indicators compared: (vehicle, felt), or their
        perceived versions with ``comparison = "perceived"``."""
        if self.comparison == "perceived":
            return self.perceived_vehicle, self.perceived_felt
        return self.vehicle, self.felt

    @property
    def stroke_fraction(self) -> np.ndarray:
        """(N,) peak |l - l_mid| / half stroke (``workspace_use.stroke_fraction``)."""
        return self.workspace_use.stroke_fraction

    @property
    def peak_stroke_fraction(self) -> float:
        return self.workspace_use.peak_stroke_fraction

    def signals(self) -> pd.DataFrame:
        """Vehicle, felt (and, with ``comparison = "perceived"``, their perceived versions
        ``perceived_vehicle_*``, ``perceived_felt_*``), commanded and actual signals as one
        table (columns prefixed)."""
        import pandas as pd

        cols = {"time": self.time_s}
        for i, name in enumerate(MOTION):
            cols[f"vehicle_{name}"] = self.vehicle[:, i]
            cols[f"felt_{name}"] = self.felt[:, i]
        if self.perceived_vehicle is not None and self.perceived_felt is not None:
            for i, name in enumerate(MOTION):
                cols[f"perceived_vehicle_{name}"] = self.perceived_vehicle[:, i]
                cols[f"perceived_felt_{name}"] = self.perceived_felt[:, i]
        for i, name in enumerate(POSE):
            cols[f"cmd_{name}"] = self.commanded_pose[:, i]
            cols[f"actual_{name}"] = self.actual_pose[:, i]
        for i, name in enumerate(WASHOUT_EXTRA):
            cols[f"washout_{name}"] = self.washout_extra[:, i]
        for i in range(self.actuator_length_m.shape[1]):
            cols[f"l_{i + 1}"] = self.actuator_length_m[:, i]
        return pd.DataFrame(cols)

    def workspace(self) -> pd.DataFrame:
        """Per actuator: peak stroke fraction, time at a stroke end (from the recorded
        lengths, ``workspace_use``), peak velocity fraction, and the time at a limit the
        platform itself reports (its ``limit_time_i`` outputs, NaN when it has none)."""
        import pandas as pd

        use = self.workspace_use
        n = len(use.stroke_fraction)
        reported = np.asarray(self.limit_time_s, dtype=float)
        return pd.DataFrame(
            {"stroke_fraction": use.stroke_fraction,
             "limit_time_s": use.limit_time_per_actuator_s,
             "velocity_fraction": use.velocity_fraction,
             "reported_limit_time_s": reported if reported.shape == (n,) else np.nan},
            index=pd.Index([f"actuator {i + 1}" for i in range(n)], name="actuator"),
        )

    def record(self) -> dict[str, float]:
        """The figures a run records for this trace: fidelity, the workspace figures and
        the indicator cells ("<dof>.<metric>"), as one flat dict."""
        out = {"fidelity": float(self.fidelity), **self.workspace_use.to_record()}
        if self.false_cue_use is not None:
            out.update(self.false_cue_use.to_record())
        if self.missing_cue_use is not None:
            out.update(self.missing_cue_use.to_record())
        for dof, row in IndicatorTable.of(stored_table(self)).to_dict().items():
            for metric, value in row.items():
                out[f"{dof}.{metric}"] = float(value)
        return out


@dataclass
class MultiTraceResult:
    """One parameter set over several traces: each trace's :class:`EvaluationResult` and
    their combination (module docstring; ``docs/multitrace.md``).

    ``fidelity``, ``indicators`` and ``workspace_use`` are the aggregates; ``fitness`` what
    the optimizer minimises; ``results`` by trace label, in the setup's order.
    """

    parameters: dict[str, float]
    results: dict[str, EvaluationResult]
    weights: dict[str, float]
    aggregate: str
    quantile: float
    fidelity: float
    fitness: float
    indicators: pd.DataFrame = FrameOnRead()  # numpy cells until read, as above
    workspace_use: WorkspaceUse
    timings_s: dict[str, float]
    omct_penalty: float | None = None
    false_cue_use: FalseCueUse | None = None
    """Every trace's false cues, against the allowance per trace
    (:mod:`mcatune.evaluation.cues`)."""
    constraint_violation: float = 0.0
    """The sum of the violations of the rules in constraint mode (0: feasible)."""
    envelope: EnvelopeCertificate | None = None
    """The set's envelope certificate (``[envelope]``)."""
    missing_cue_use: MissingCueUse | None = None
    """Every trace's missing cues, against its allowance per trace."""

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(self.results)

    @property
    def unproduced_dofs(self) -> tuple[str, ...]:
        first = next(iter(self.results.values()))
        return first.unproduced_dofs

    @property
    def per_trace(self) -> dict[str, dict[str, float]]:
        """Per trace label, the figures recorded for it (:meth:`EvaluationResult.record`):
        what a run writes as the ``<label>.<figure>`` columns."""
        return {label: r.record() for label, r in self.results.items()}

    def table(self) -> pd.DataFrame:
        """One row per trace (and the aggregate last): weight, fidelity, fitness on its own,
        workspace violation, feasible, time at a limit, peak stroke and velocity fractions."""
        rows = {}
        for label, r in self.results.items():
            u = r.workspace_use
            rows[label] = [self.weights[label], r.fidelity, r.fitness, u.violation,
                           u.feasible, u.limit_time_s, u.peak_stroke_fraction,
                           u.peak_velocity_fraction]
        u = self.workspace_use
        rows[f"({self.aggregate_name})"] = [math.nan, self.fidelity, self.fitness,
                                            u.violation, u.feasible, u.limit_time_s,
                                            u.peak_stroke_fraction, u.peak_velocity_fraction]
        import pandas as pd

        return pd.DataFrame.from_dict(
            rows, orient="index",
            columns=["weight", "fidelity", "fitness", "workspace_violation", "feasible",
                     "limit_time_s", "peak_stroke_fraction", "peak_velocity_fraction"])

    @property
    def aggregate_name(self) -> str:
        """``mean``, ``max`` or ``quantile 0.9``."""
        return f"quantile {self.quantile:g}" if self.aggregate == "quantile" else self.aggregate

    def _repr_html_(self) -> str:
        return self.table().to_html(float_format=lambda v: f"{v:.4g}")
