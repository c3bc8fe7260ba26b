"""The report says which settings a run changed outside the washout's search: platform FMU
parameters (``[platform] parameters``) and fixed washout values set outside their declared
range on purpose (``[search] outside_range``), so nobody reads the tuned set as if it ran on
the platform as built."""

from __future__ import annotations

import re

import numpy as np
import pytest

from mcatune.conventions import G
from mcatune.report.build import make_report, render_html
from mcatune.runs.results import collect
from mcatune.runs.run import tune
from mcatune.runs.tune_config import TuneConfig
from mcatune.signals.traces import save_trace, trace_from_arrays


@pytest.fixture(scope="module")
def report_html(tmp_path_factory) -> str:
    tmp = tmp_path_factory.mktemp("settings_run")
    t = np.arange(0.0, 3.0 + 1e-9, 0.01)
    m = np.zeros((t.size, 6))
    m[:, 1] = 1.5 * np.sin(2 * np.pi * 0.5 * t)
    m[:, 2] = G
    trace = save_trace(trace_from_arrays(t, m, name="sway"), tmp / "sway.csv")
    cfg = TuneConfig.from_tables({
        "run": {"name": "settings", "output_dir": str(tmp / "runs"), "seed": 3},
        "trace": {"path": str(trace)},
        "platform": {"fmu": "MCAPlatforms.Rig3DOF",
                     "parameters": {"stroke": 0.6, "v_max": 1.5}},
        "search": {"free": ["lpf_wn_y", "tc_tilt_scale_y"],
                   "values": {"rl_rate_limit_y": 10.0, "ta_scale_y": 0.4},
                   "outside_range": ["rl_rate_limit_y"]},
        "optimizer": {"names": ["montecarlo"], "max_evaluations": 4},
        "execution": {"kind": "serial"},
    }, config_text="x")
    return render_html(make_report(collect(tune(cfg, progress=False))))


def _text(html: str) -> str:
    return re.sub(r"\s+", " ", re.sub(r"<[^>]+>", "", html))


@pytest.mark.slow
def test_the_report_lists_the_platform_parameters_the_config_set(report_html):
    text = _text(report_html)
    assert "[platform] parameters" in text
    assert "stroke = 0.6" in text and "v_max = 1.5" in text


@pytest.mark.slow
def test_the_report_marks_a_value_outside_its_declared_range(report_html):
    text = _text(report_html)
    # the FMU declares rl_rate_limit_y in [0, 0.261799] rad/s (15 deg/s); 10 is outside
    m = re.search(r"rl_rate_limit_y = 10 \(FMU default [^;]+; outside its declared range "
                  r"0\.\.0\.2618", text)
    assert m, text[:2000]
    assert "[search] outside_range" in text
    # a value changed within its range is listed without that mark
    assert re.search(r"ta_scale_y = 0\.4 \(FMU default [^;)]+\)", text)
