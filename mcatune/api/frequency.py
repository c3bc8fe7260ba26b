"""Frequency tests in the API: the ten OMCT-style tests of a parameter set against ranges
(what ``mcatune bode`` does), and the washout's linear model as a python-control system.

>>> import mcatune as mt
>>> b = mt.bode(run="runs/demo", tests=["surge"])  # doctest: +SKIP
>>> print(b.text()); b.figure().savefig("bode.svg")  # doctest: +SKIP
>>> sys = mt.linear_model("MCATune.ClassicalWashout", {"ta_scale_y": 0.5})  # doctest: +SKIP

Inside mcatune the linear model is numpy's (:class:`mcatune.frequency.lti.LinearModel`, so
the run's path never imports python-control); here, at the API boundary, it becomes a
``control.StateSpace`` for the user's own analysis (``control.bode_plot(sys)``, ...).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mcatune.api.runs import ConfigLike, load_config, open_run
from mcatune.errors import ConfigError, RunError
from mcatune.files import write_whole
from mcatune.frequency.criteria import Criteria, load_criteria
from mcatune.frequency.linear import linear_model as _linear_model
from mcatune.frequency.omct import omct_model
from mcatune.frequency.omct_report import bode_text, plot_omct
from mcatune.frequency.omct_result import OmctResult
from mcatune.frequency.sine_runs import omct_fmu
from mcatune.runs.run import Run
from mcatune.runs.tune_config import resolve_fmu
from mcatune.tuning.space import search_space_from_fmu

PLOT_FORMATS = ("svg", "png", "pdf")
"""The file types :func:`bode` saves its plot as."""


@dataclass(frozen=True)
class Bode:
    """The OMCT tests of one parameter set (:func:`bode`): the ``result`` (gain and phase
    per test and frequency), the ``criteria`` it is judged against, every washout
    ``parameters`` value used and the ``plot`` file written (None without one)."""

    result: OmctResult
    criteria: Criteria
    parameters: dict[str, float]
    plot: Path | None = None

    def text(self) -> str:
        """The table of the tests against the ranges, as ``mcatune bode`` prints it."""
        return bode_text(self.result, self.criteria)

    def figure(self) -> Any:
        """The Bode plot (a matplotlib Figure) with the ranges shaded."""
        return plot_omct(self.result, self.criteria)


def _plot_format(plot: str | Path | None) -> str | None:
    if plot is None:
        return None
    fmt = Path(plot).suffix.lstrip(".").lower()
    if fmt not in PLOT_FORMATS:
        raise ConfigError(f"--plot {plot}: use a .svg, .png or .pdf file name")
    return fmt


def bode(values: Mapping[str, float] | None = None, *, config: ConfigLike | None = None,
         run: str | Path | Run | None = None, criteria: str | Path | None = None,
         tests: Sequence[str | int] | None = None, fmu: bool = False,
         plot: str | Path | None = None) -> Bode:
    """The OMCT-style frequency tests of a washout parameter set.

    The set: the washout defaults, with the fixed values of ``config`` (its FMUs, head
    offset and criteria too) or the best set of the finished ``run``, then ``values`` (names
    and ranges checked against the washout FMU). ``criteria``: a ranges file (default: the
    run's or config's ``[frequency]`` criteria, else the shipped approximate set);
    ``tests``: ids such as ``"surge"`` or numbers 1-10 (default all ten); ``fmu``:
    sinusoidal runs through the washout and platform FMUs instead of the linear model;
    ``plot``: save the Bode plot there (.svg, .png or .pdf)."""
    if run is not None and config is not None:
        raise ConfigError("give config or run, not both")
    fmt = _plot_format(plot)
    if run is not None:
        opened = open_run(run)
        if opened.summary is None:
            raise RunError(f"run {opened.name} is not finished (no summary.json)")
        best = opened.summary.best_parameters
        cfg = load_config(opened.config, values={k: float(v) for k, v in best.items()})
    else:
        cfg = load_config(config, trace_path=None if config is not None else Path("none"))
    washout = resolve_fmu(cfg.washout_fmu, cfg.base_dir)
    space = search_space_from_fmu(washout, free=(), values={**dict(cfg.values),
                                                            **dict(values or {})})
    params = space.to_params(np.zeros(0))
    ranges = load_criteria(criteria or cfg.omct_criteria)
    chosen = [int(t) if isinstance(t, str) and t.isdigit() else t for t in tests] \
        if tests else None
    if fmu:
        platform = resolve_fmu(cfg.platform_fmu, cfg.base_dir)
        result = omct_fmu(params, washout, platform, cfg.head_offset_m, tests=chosen,
                          platform_mapping=cfg.platform_mapping)
    else:
        result = omct_model(params, tests=chosen, head_offset_m=cfg.head_offset_m,
                            fmu_path=washout)
    out = Bode(result, ranges, dict(params), Path(plot) if plot is not None else None)
    if out.plot is not None:
        fig = out.figure()
        write_whole(out.plot, lambda p: fig.savefig(p, format=fmt), chosen_by="--plot")
    return out


def linear_model(fmu: str | Path = "MCATune.ClassicalWashout",
                 values: Mapping[str, float] | None = None, *,
                 inputs: Mapping[str, float] | None = None) -> Any:
    """The washout's (or any exporter-built FMU's) equations linearised at rest, as a named
    ``control.StateSpace`` (python-control imported here, for the user).

    ``fmu``: a Modelica class name (built on first use) or a ``.fmu`` path; ``values``: its
    parameters by name (the others at their start values); ``inputs``: an operating point
    other than rest. The same model as :func:`mcatune.frequency.linear.linear_model` (numpy,
    what mcatune computes with), converted by ``LinearModel.to_control()``."""
    if isinstance(fmu, Path) and fmu.suffix != ".fmu":
        raise ConfigError(f"FMU path {fmu} must end in .fmu (or give a Modelica class name)")
    path = resolve_fmu(str(fmu), Path.cwd())
    return _linear_model(path, values, inputs=inputs).to_control()
