"""``mt.evaluate`` takes what a run config can set beyond the washout values: platform FMU
parameters (``[platform] parameters``) and values outside their declared range by explicit
opt-in (``[search] outside_range``), so a run's best set can be replayed as it was tuned."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mcatune as mt
from mcatune.builder import ensure_fmu
from mcatune.conventions import G
from mcatune.errors import ConfigError
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.signals.traces import save_trace, trace_from_arrays


@pytest.fixture(scope="module")
def trace(tmp_path_factory) -> Path:
    t = np.arange(0.0, 4.0 + 1e-9, 0.01)
    m = np.zeros((t.size, 6))
    m[:, 1] = 2.0 * np.sin(2 * np.pi * 0.4 * t)
    m[:, 2] = G
    return save_trace(trace_from_arrays(t, m, name="sway"),
                      tmp_path_factory.mktemp("api") / "sway.csv")


def test_a_value_outside_its_range_needs_the_opt_in_and_then_is_what_the_evaluator_gives(
        trace):
    params = {"rl_rate_limit_y": 10.0, "ta_scale_y": 0.5}  # declared max 0.2618 rad/s
    with pytest.raises(ConfigError, match=r"rl_rate_limit_y = 10.0 is outside"):
        mt.evaluate(params, trace, platform="MCAPlatforms.Rig3DOF")
    with pytest.raises(ConfigError, match="unknown washout parameter"):
        mt.evaluate(params, trace, platform="MCAPlatforms.Rig3DOF",
                    outside_range=["no_such_parameter"])
    ev = mt.evaluate(params, trace, platform="MCAPlatforms.Rig3DOF",
                     outside_range=["rl_rate_limit_y"])
    setup = EvaluationSetup(washout_fmu=ensure_fmu("MCATune.ClassicalWashout"),
                            platform_fmu=ensure_fmu("MCAPlatforms.Rig3DOF"),
                            trace_path=trace)
    with Evaluator(setup) as direct:
        reference = direct.evaluate(params)
    assert ev.fitness == reference.fitness
    # the limiter that must not act: the same as a rate limit far above what the sine needs
    # is not the same as the declared default, which does act on a 2 m/s^2 sway
    default = mt.evaluate({"ta_scale_y": 0.5}, trace, platform="MCAPlatforms.Rig3DOF")
    assert default.fitness != ev.fitness


def test_platform_parameters_reach_the_platform_and_its_limits(trace):
    built = mt.evaluate({"ta_scale_y": 0.5}, trace, platform="MCAPlatforms.Rig3DOF")
    longer = mt.evaluate({"ta_scale_y": 0.5}, trace, platform="MCAPlatforms.Rig3DOF",
                         platform_parameters={"stroke": 0.6})
    # as built the rig's stroke is 0.2 m; with 0.6 m each leg's range is three times as
    # long, and the same leg motion (no end stop reached either way) a third of it
    with pytest.raises(ConfigError, match="stroke"):
        mt.evaluate({}, trace, platform="MCAPlatforms.Rig3DOF",
                    platform_parameters={"stroke": 5.0})  # declared max 1.0 m
    peak_built = np.nanmax(built.workspace_use.stroke_fraction)
    peak_longer = np.nanmax(longer.workspace_use.stroke_fraction)
    assert 0.05 < peak_built < 0.9 and built.workspace_use.limit_time_s == 0.0
    assert peak_longer == pytest.approx(peak_built / 3.0, rel=0.02)
