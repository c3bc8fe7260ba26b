"""The envelope certificate through a whole run: tuned on a gentle manoeuvre with
``[envelope]`` set to a hard one's ranges, the tuned set keeps the hard manoeuvre off the
end stops (re-simulated here through the FMUs), where the same tuning without the envelope
does not."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mcatune.conventions import G
from mcatune.evaluation.evaluate import Evaluator
from mcatune.runs.run import tune
from mcatune.runs.tune import prepare
from mcatune.runs.tune_config import TuneConfig
from mcatune.signals.traces import save_trace, trace_from_arrays

FREE = ["ta_scale_x", "ta_scale_y", "ta_scale_z", "tc_tilt_scale_x", "tc_tilt_scale_y",
        "ra_scale_z"]


def _manoeuvre(path: Path, scale: float) -> Path:
    """12 s of braking, cornering and a heave bump, all channels scaled by ``scale``."""
    t = np.arange(1201) * 0.01
    ramp = np.clip(t / 1.0, 0, 1) * np.clip((12.0 - t) / 1.0, 0, 1)
    m = np.zeros((t.size, 6))
    m[:, 0] = -2.0 * scale * ramp * np.sin(0.8 * t)
    m[:, 1] = 1.5 * scale * ramp * np.sin(1.3 * t + 0.4)
    m[:, 2] = G + 0.5 * scale * ramp * np.sin(2.0 * t)
    m[:, 5] = 0.2 * scale * ramp * np.sin(0.5 * t)
    return save_trace(trace_from_arrays(t, m, path.stem), path)


@pytest.fixture(scope="module")
def traces(tmp_path_factory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("envelope_run")
    return _manoeuvre(tmp / "gentle.csv", 0.4), _manoeuvre(tmp / "hard.csv", 1.5)


def _tuned(traces, tmp: Path, name: str, envelope: bool):
    gentle, hard = traces
    data = {
        "run": {"name": name, "output_dir": str(tmp), "seed": 2},
        "trace": {"path": str(gentle)},
        "search": {"free": FREE, "bounds": {n: [0.0, 1.0] for n in FREE}},
        "optimizer": {"names": ["cmaes"], "max_evaluations": 150},
        "execution": {"kind": "serial"},
        "false_cues": {"mode": "off"},  # the workspace and the envelope alone
    }
    if envelope:
        data["envelope"] = {"traces": [str(hard)]}
    cfg = TuneConfig.from_tables(data, base_dir=tmp)
    result = tune(cfg, progress=False)
    setup, _ = prepare(cfg)
    on_hard = replace(setup, trace_path=hard, traces=(), envelope=None)
    with Evaluator(on_hard, quiet=True) as ev:
        return cfg, result, ev.evaluate(result.best.parameters)


@pytest.mark.slow
def test_a_set_certified_for_a_hard_manoeuvre_keeps_it_off_the_stops(traces, tmp_path):
    cfg, result, hard = _tuned(traces, tmp_path, "enveloped", envelope=True)
    # the envelope is the hard trace's ranges, recorded explicitly in the run's config
    assert cfg.envelope is not None and cfg.envelope.f_x[0] < -2.5
    assert "[envelope]" in result.config_text
    assert result.best.fitness < 1e6  # a certified set was found
    use = hard.workspace_use
    assert use.limit_time_s == 0.0
    assert use.peak_stroke_fraction <= cfg.workspace.max_stroke_fraction
    line = next(c for c in result.summary.verdict.lines if c["key"] == "envelope")
    assert line["level"] == "green" and line["text"].startswith("certified")
    # the simulated worst case stays within the bound
    assert line["figures"]["simulated_stroke_fraction"] <= \
        line["figures"]["bound_stroke_fraction"] + 1e-9
    # the bound covers what the hard trace itself does
    assert use.peak_stroke_fraction <= line["figures"]["bound_stroke_fraction"] + 1e-9


@pytest.mark.slow
def test_without_the_envelope_the_same_tuning_drives_the_hard_manoeuvre_onto_the_stops(
        traces, tmp_path):
    _, _, hard = _tuned(traces, tmp_path, "plain", envelope=False)
    assert hard.workspace_use.limit_time_s > 0.0


def test_an_envelope_the_certificate_cannot_handle_is_one_line_before_the_run(traces, tmp_path,
                                                                             capsys):
    from mcatune.cli import main

    gentle, hard = traces
    cfg = tmp_path / "adaptive.toml"
    cfg.write_text(f"""
[run]
name = "adaptive_env"
output_dir = "{tmp_path / 'runs'}"
[trace]
path = "{gentle}"
[washout]
fmu = "MCATune.AdaptiveWashout"
[search]
free = ["ta_scale_y"]
[optimizer]
names = ["cmaes"]
max_evaluations = 4
[execution]
kind = "serial"
[envelope]
traces = ["{hard}"]
""")
    assert main(["tune", str(cfg), "--no-report", "--no-progress"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("mcatune: error")]
    assert len(err) == 1 and "[envelope]" in err[0] and "classical washout only" in err[0]
    assert not (tmp_path / "runs").exists()  # nothing written


@pytest.mark.parametrize("envelope, budget, expected", [
    (False, 200, "ga"), (False, 1000, "ga"), (True, 200, "cmaes"), (True, 1000, "cmaes")])
def test_auto_picks_cmaes_for_a_large_problem_with_the_envelope(traces, tmp_path, envelope,
                                                                budget, expected) -> None:
    """names = "auto" with 12 free genes: CMA-ES up to 180 evaluations and the GA beyond
    without [envelope]; CMA-ES at any budget with it (time_to_quality.py --phase auto,
    docs/optimizers.md)."""
    free = ["ta_scale_x", "ta_scale_y", "thpf_wn_x", "thpf_wn_y", "lpf_wn_x", "lpf_wn_y",
            "tc_tilt_scale_x", "tc_tilt_scale_y", "rl_rate_limit_x", "rl_rate_limit_y",
            "tc_tilt_limit_x", "tc_tilt_limit_y"]
    data = {"run": {"name": "auto", "output_dir": str(tmp_path)},
            "trace": {"path": str(traces[0])}, "search": {"free": free},
            "optimizer": {"names": "auto", "max_evaluations": budget}}
    if envelope:
        data["envelope"] = {"traces": [str(traces[1])]}
    cfg = TuneConfig.from_tables(data, base_dir=tmp_path).with_optimizer_for(len(free))
    assert cfg.optimizers == (expected,)
