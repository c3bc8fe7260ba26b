"""``mcatune sensitivity``: a screening whose answer is known. The tiny trace has no pitch
rate (w_x = 0), so ``ra_scale_x`` (the pitch-rate scale) cannot change the fitness: its
elementary effects are exactly 0 and it ranks last; the yaw-rate scale and the surge
scale, which shape two DoFs of the fitness, rank above it."""

from __future__ import annotations

import pandas as pd
import pytest
from test_cli import error_line, tiny_config, tiny_trace

from mcatune.cli import main
from mcatune.delivery.sensitivity import run_sensitivity
from mcatune.runs.tune_config import TuneConfig
from mcatune.tuning.record_file import read_evaluations

SCREENED = ["ta_scale_y", "lpf_wn_y", "ra_scale_x", "ra_scale_z"]


@pytest.fixture(scope="module")
def config(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sens")
    return tmp, tiny_config(tmp, tiny_trace(tmp / "t.csv"), name="sens")


@pytest.mark.slow
def test_morris_ranks_an_invisible_parameter_last(config, capsys):
    tmp, cfg_path = config
    out = tmp / "page"
    argv = ["sensitivity", str(cfg_path), "--trajectories", "4", "--parameters", *SCREENED,
            "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "20 evaluations" in printed  # r (D + 1) = 4 x 5
    record = tmp / "runs" / "sens-sensitivity" / "morris"
    evaluations = read_evaluations(record)
    assert len(evaluations) == 20
    html = (out / "sensitivity.html").read_text()
    assert "<svg" in html and "free = [" in html and "ra_scale_x" in html
    assert (out / "sensitivity.pdf").read_bytes().startswith(b"%PDF")
    cfg = TuneConfig.from_toml(cfg_path)
    # The same screening again from Python: the record is finished, so a new name.
    res = run_sensitivity(cfg, "morris", trajectories=4, parameters=SCREENED, name="again")
    t = res.table
    assert res.output == "fidelity"
    assert list(t.index)[-1] == "ra_scale_x"
    assert t.loc["ra_scale_x", "mu_star"] == 0.0 and t.loc["ra_scale_x", "sigma"] == 0.0
    assert t.loc["ra_scale_z", "mu_star"] > 0 and t.loc["ta_scale_y", "mu_star"] > 0
    assert "ra_scale_x" not in res.suggested_free
    assert f"suggested [search] {res.free_toml()}" in printed  # same seed, same answer


@pytest.mark.slow
def test_sobol_agrees_on_the_invisible_parameter(config):
    tmp, cfg_path = config
    cfg = TuneConfig.from_toml(cfg_path)
    res = run_sensitivity(cfg, "sobol", samples=8, parameters=SCREENED, name="sobol",
                          output="fitness")
    assert res.n_evaluations == 8 * (len(SCREENED) + 2) and res.output == "fitness"
    assert res.table.loc["ra_scale_x", "ST"] == 0.0
    assert list(res.table.index)[-1] == "ra_scale_x"
    assert isinstance(res.table, pd.DataFrame) and res.measure == "ST"


def test_sensitivity_bad_inputs(config, capsys):
    tmp, cfg_path = config
    taken = tmp / "taken"
    taken.mkdir()
    (taken / "keep.txt").write_text("mine")
    cases = [
        (["sensitivity", str(tmp / "nope.toml")], "config file not found"),
        (["sensitivity", str(cfg_path), "--method", "fast"], "unknown method 'fast'"),
        (["sensitivity", str(cfg_path), "--output", "npc"], "unknown output 'npc'"),
        (["sensitivity", str(cfg_path), "--parameters", "ra_scale_xx"],
         "did you mean 'ra_scale_x'"),
        (["sensitivity", str(cfg_path), "--levels", "3"], "even --levels"),
        (["sensitivity", str(cfg_path), "--out", str(taken)], "not empty"),
    ]
    for argv, message in cases:
        assert main([*argv, "--no-progress"]) == 2, argv
        assert message in error_line(capsys)
    assert (taken / "keep.txt").read_text() == "mine"
    assert not (tmp / "runs" / "sens-sensitivity" / "fast").exists()
