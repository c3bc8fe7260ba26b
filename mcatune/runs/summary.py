"""A finished run's summary (:data:`~mcatune.runs.layout.SUMMARY_FILE`) as one pydantic
model, written and read only through it (``docs/runs.md`` "The summary").

:func:`mcatune.runs.tune.execute` builds it at the end of the optimizers and the final
re-evaluations; :class:`mcatune.runs.run.Run` writes it (its presence is what "finished"
means), adds the verdict and the hand-scaled baseline once computed, and returns it as
``run.summary``. A key the model does not declare is an error on reading: there is one
format (``extra="forbid"``); ``model_dump()`` gives the plain dict.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, ValidationError

from mcatune.errors import RunError
from mcatune.tuning.durable import write_json


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class WorkspaceSettings(_Model):
    """The run's ``[workspace]`` rule, as the summary states it."""

    mode: str
    max_stroke_fraction: float
    max_velocity_fraction: float
    weight: float


class Aggregate(_Model):
    """How the tuning traces combine into one fitness."""

    rule: str
    quantile: float


class Hashes(_Model):
    """sha256 of the files the records were computed with (a continuation checks them)."""

    washout_fmu: str
    platform_fmu: str
    trace: str


class VerdictRecord(_Model):
    """The verdict as stored: the overall level and one entry per line
    (:meth:`mcatune.runs.verdict.Verdict.to_dict`)."""

    level: Literal["green", "amber", "red", "grey"]
    lines: list[dict[str, Any]]


class RunSummary(_Model):
    """The run's summary: its set and where it came from, per optimizer what it did,
    the traces, the defaults and the tuned set re-run per trace, provenance, and (once
    computed) the verdict and the hand-scaled baseline."""

    name: str
    best_optimizer: str
    best_fitness: float
    best_fidelity: float | None = None
    best_workspace: dict[str, Any] | None = None
    workspace: WorkspaceSettings
    best_parameters: dict[str, float]
    optimizers: dict[str, dict[str, Any]]
    """Per optimizer: fitness, parameters, evaluations, failures, history, ... (and
    ``selection``/``pareto`` of a multi-objective one)."""
    pareto: dict[str, Any] | None = None
    """The front of the multi-objective optimizer that gave the run's set (None: none ran)."""
    washout_fmu: str
    platform_fmu: str
    platform_parameters: dict[str, float] = {}
    outside_range: dict[str, dict[str, Any]] = {}
    trace: str
    """The first tuning trace's file."""
    traces: list[dict[str, Any]]
    """Per tuning trace: its spec, file hash, duration, samples and notes."""
    validation: list[dict[str, Any]] = []
    aggregate: Aggregate
    per_trace: dict[str, Any]
    """``{"tuning"|"validation": {"defaults"|"tuned": figures}}``: the final re-runs."""
    notes: list[str] = []
    seed: int
    config_dir: str
    sha256: Hashes
    warm_start: dict[str, Any] | None = None
    continued: dict[str, Any] | None = None
    verdict: VerdictRecord | None = None
    baseline: dict[str, Any] | None = None
    """The hand-scaled baseline on the tuning traces (None: none, or not computed yet)."""

    @classmethod
    def read(cls, path: str | Path) -> RunSummary:
        """The summary in ``path``; a RunError naming the file when it cannot be read or
        is not a summary."""
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise RunError(f"cannot read {path}: {exc}") from exc
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in first["loc"])
            raise RunError(f"{path}: not a run summary ({where}: {first['msg']})") from None

    def write(self, path: str | Path) -> None:
        """Write the summary to ``path`` atomically (the old file or the new one, never
        half of one)."""
        write_json(path, self.model_dump())


__all__ = ["Aggregate", "Hashes", "RunSummary", "VerdictRecord", "WorkspaceSettings"]
