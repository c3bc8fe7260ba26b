"""The tuning report: its data agree with the run's record, the HTML is self-contained,
the PDF is written by WeasyPrint or, without it, by the fallback; the verdict flags what a
platform operator must know (end stops, bounds, budget, failures, where the gain is won)."""

from __future__ import annotations

import base64
import io
import math
import re
import shutil
import sys
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import tomli_w
from analytic_spec import AnalyticSpec

from mcatune.conventions import MOTION, POSE, G
from mcatune.errors import ConfigError
from mcatune.evaluation.indicators import estimated_delay_s
from mcatune.fmu.parameters import Parameter
from mcatune.report.build import (
    NO_CLEAR_DELAY,
    _figure_jobs,
    _indicators,
    _settings,
    _workspace,
    build_report,
    make_report,
    render_html,
)
from mcatune.report.plots import (
    actuator_figure,
    new_figure,
    pose_figure,
    signals_figure,
    to_svg,
)
from mcatune.runs.layout import FRONT_FILE
from mcatune.runs.results import OptimizerRun, collect
from mcatune.runs.run import RESOLVED_HEADER, Run, tune
from mcatune.runs.tune_config import TuneConfig
from mcatune.runs.verdict import (
    AMBER,
    GREEN,
    GREY,
    RED,
    bound_check,
    failed_check,
    gain_check,
    gain_shares,
    improving_check,
    tail_improvement,
    verdict,
)
from mcatune.signals.traces import save_trace, trace_from_arrays
from mcatune.tuning.executors import SerialExecutor
from mcatune.tuning.objective import batch_objective
from mcatune.tuning.optimizers import Budget, make_optimizer, minimize
from mcatune.tuning.record_file import read_evaluations, read_records
from mcatune.tuning.records import SearchRecord
from mcatune.tuning.space import SearchSpace

# Every test here reads a run its module's fixtures tune first.
pytestmark = pytest.mark.slow

EXTERNAL = re.compile(r"""(?:src|href)\s*=\s*["']?\s*(?:https?:)?//"""
                      r"""|url\(\s*["']?\s*(?:https?:)?//|@import""", re.I)


def _small_trace(tmp: Path) -> Path:
    t = np.arange(0.0, 3.0 + 1e-9, 0.01)
    m = np.zeros((t.size, 6))
    m[:, 0] = -1.5 * np.sin(2 * np.pi * 0.7 * t)
    m[:, 1] = 2.0 * np.sin(2 * np.pi * 0.5 * t)
    m[:, 2] = G
    return save_trace(trace_from_arrays(t, m, name="small"), tmp / "small.csv")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("report_run")
    trace = _small_trace(tmp)
    cfg = tmp / "small.toml"
    cfg.write_text(f"""
[run]
name = "small"
output_dir = "{tmp / 'runs'}"
seed = 2
[trace]
path = "{trace}"
[search]
free = ["lpf_wn_x", "tc_tilt_scale_y", "thpf_wn_y"]
bounds = {{ thpf_wn_y = [0.5, 4.0] }}
values = {{ ra_scale_z = 0.3 }}
[fitness]
metrics = ["NPC", "AAS"]
dofs = ["f_x", "f_y"]
[optimizer]
names = ["ga", "montecarlo"]
max_evaluations = 8
[optimizer.options.ga]
population_size = 4
[execution]
kind = "serial"
[false_cues]
mode = "off"   # the report's figures against the plain fitness; tests/test_cues.py: the rule
""")
    return tune(TuneConfig.from_toml(cfg), progress=False).directory


@pytest.fixture(scope="module")
def data(run_dir):
    return collect(Run.open(run_dir))


@pytest.fixture(scope="module")
def built(run_dir, tmp_path_factory):
    return build_report(run_dir, tmp_path_factory.mktemp("report_out"))


def test_svg_is_inline_ready_and_ids_do_not_collide():
    svgs = []
    for k in range(2):
        fig = new_figure(2.0)
        ax = fig.subplots()
        ax.plot([0, 1], [0, 1])
        ax.set_title("fitness 4.73741")
        svgs.append(to_svg(fig, f"s{k}"))
    for svg in svgs:
        assert svg.startswith("<svg") and svg.rstrip().endswith("</svg>")
        assert "<metadata" not in svg and "DOCTYPE" not in svg
        assert not EXTERNAL.search(svg)
        assert "fitness 4.73741" in svg  # text is kept as text and not rounded
    ids = [set(re.findall(r'id="([^"]+)"', s)) for s in svgs]
    assert ids[0] and not ids[0] & ids[1]
    for s in svgs:  # every reference points at an id of its own SVG
        defined = set(re.findall(r'id="([^"]+)"', s))
        used = set(re.findall(r'(?:href="#|url\(#)([^")]+)', s))
        assert used <= defined


@pytest.mark.slow
def test_report_data_agree_with_the_record(run_dir, data):
    summary = Run.open(run_dir).summary.model_dump()
    # re-evaluating the best parameters reproduces the recorded best fitness
    assert data.after.fitness == pytest.approx(summary["best_fitness"], rel=1e-9)
    assert data.tuned_params == pytest.approx(summary["best_parameters"])
    # the defaults are the FMU's, with the config's fixed value
    assert data.default_params["ra_scale_z"] == 0.3
    assert data.default_params["lpf_wn_x"] == 3.0 and data.default_params["thpf_wn_y"] == 2.0
    # the full indicator table's fitness cells reproduce the fitness (additive, equal weights)
    cells = data.indicators_after.loc[["f_x", "f_y"], ["NPC", "AAS"]].to_numpy()
    assert cells.mean() == pytest.approx(data.after.fitness, rel=1e-12)
    assert data.before.fitness > data.after.fitness
    # the best row of the best optimizer's record has the same indicators
    ev = next(o for o in data.optimizers if o.name == summary["best_optimizer"]).evaluations
    row = ev.loc[ev["fitness"].idxmin()]
    assert row["f_y.NPC"] == pytest.approx(data.indicators_after.loc["f_y", "NPC"], rel=1e-12)
    assert [o.name for o in data.optimizers] == ["ga", "montecarlo"]
    assert all(o.n_recorded <= 8 for o in data.optimizers)
    assert data.fmus[0].sha256 and len(data.fmus[0].sha256) == 64
    assert data.omct is not None
    assert data.omct.tuned.parameters["lpf_wn_x"] == pytest.approx(data.tuned_params["lpf_wn_x"])


@pytest.mark.slow
def test_html_is_self_contained_and_shows_the_run(data, built):
    html = built[0].read_text()
    assert html.startswith("<!DOCTYPE html>")
    assert not EXTERNAL.search(html), EXTERNAL.search(html)
    # parameters, signals, convergence, pose, actuators, workspace, 5 OMCT: inline PNGs
    assert html.count('<img src="data:image/png;base64,') == len(_figure_jobs(data)[0])
    assert html.count('<img src="data:image/png;base64,') >= 9
    for name in ("lpf_wn_x", "tc_tilt_scale_y", "thpf_wn_y", "ga", "montecarlo"):
        assert name in html
    for f in data.fmus:
        assert f.sha256 in html
    assert data.trace_sha256 in html
    assert "APPROXIMATE" in html
    assert "ra_scale_z</b> = 0.3" in html  # the fixed value set away from its default
    for dof in MOTION:
        assert dof in html
    # the tuned value of each free parameter is in the table
    for name in data.space.names:
        assert f"{data.tuned_params[name]:.4g}" in html
    # bounds narrowed by the config are the ones shown
    flat = re.sub(r"\s+", " ", html)
    assert re.search(r"<b>thpf_wn_y</b></td> ?<td[^>]*>rad/s</td> ?<td[^>]*>0.5</td> ?"
                     r"<td[^>]*>4</td> ?<td[^>]*>2</td>", flat)


def test_every_report_figure_keeps_its_labels_apart(data):
    """Each figure of the report, drawn as the report draws it: no label of a panel on a
    neighbour's, none outside the figure (issue 25: plots shown to people)."""
    from test_report_figures import assert_no_overlap

    for _, _, draw in _figure_jobs(data)[0]:
        assert_no_overlap(draw())


def test_every_report_figure_says_its_size_before_it_is_drawn(data):
    """The PDF is laid out with placeholders while the figures are drawn: each figure's
    size known ahead (:func:`mcatune.report.figure_size.figure_size_px`) is the size of
    the PNG the report then makes of it (a wrong one costs a second layout, not the
    report, but would be slow)."""
    from PIL import Image

    from mcatune.report import plots
    from mcatune.report.figure_size import figure_size_px

    for key, _, draw in _figure_jobs(data)[0]:
        with Image.open(io.BytesIO(plots.to_png(draw()))) as im:
            assert figure_size_px(draw, plots.DPI) == im.size, key


@pytest.mark.slow
def test_the_pdf_holds_the_html_figures_pixel_for_pixel(built):
    """Every image of the PDF (laid out ahead of its figures, their pixels put in at the
    end) decodes to the pixels of one of the HTML's figures, and every figure is there."""
    from PIL import Image
    from test_report_figures import pdf_images

    def pixels(png: bytes) -> bytes:
        with Image.open(io.BytesIO(png)) as im:
            return im.convert("RGB").tobytes()

    html = built[0].read_text()
    figures = [base64.b64decode(m) for m in
               re.findall(r'src="data:image/png;base64,([^"]+)"', html)]
    in_pdf = pdf_images(built[1].read_bytes())
    assert len(in_pdf) == len(figures) >= 9
    assert sorted(pixels(p) for p in in_pdf) == sorted(pixels(p) for p in figures)


def test_mcatune_report_prints_its_stages_unless_told_not_to(run_dir, tmp_path):
    """The command as a user runs it: a line per stage on stderr while the report is built
    (the figures counted), nothing with --no-progress; the same two files either way."""
    import subprocess

    exe = str(Path(sys.executable).parent / "mcatune")
    loud = subprocess.run([exe, "report", str(run_dir), "--out", str(tmp_path / "a")],
                          capture_output=True, text=True)
    assert loud.returncode == 0, loud.stderr
    lines = loud.stderr.splitlines()
    n = len([k for k in lines if k.startswith("report: figures ")])
    assert n >= 9 and lines == (["report: collecting the run's data"]
                                + [f"report: figures {k}/{n}" for k in range(1, n + 1)]
                                + ["report: PDF"])
    quiet = subprocess.run([exe, "report", str(run_dir), "--out", str(tmp_path / "b"),
                            "--no-progress"], capture_output=True, text=True)
    assert quiet.returncode == 0 and quiet.stderr == ""
    for out in ("a", "b"):
        assert sorted(p.name for p in (tmp_path / out).iterdir()) == ["report.html",
                                                                      "report.pdf"]


@pytest.mark.slow
def test_build_report_writes_a_pdf(built):
    pdf = built[1].read_bytes()
    assert pdf.startswith(b"%PDF") and pdf.rstrip().endswith(b"%%EOF")
    assert len(pdf) > 50_000  # fonts and nine figures
    # WeasyPrint's rendering of the HTML, not another engine's document
    objects = _pdf_objects(pdf)
    producer = re.findall(rb"/Producer\s*\(([^)]*)\)", objects)
    assert producer and producer[0].startswith(b"WeasyPrint")
    pages = re.findall(rb"/Type\s*/Pages\b[^>]*?/Count\s+(\d+)", objects)
    assert pages and int(pages[0]) >= 5  # the HTML paginated, not a figure dump


def test_the_one_pdf_writer_is_weasyprint_and_without_it_writes_nothing(tmp_path,
                                                                        monkeypatch):
    from mcatune.errors import McatuneError
    from mcatune.report.pages import page_html, write_pdf

    html = page_html("A page", "sub", "<p>" + "text " * 2000 + "</p>")
    path = tmp_path / "page.pdf"
    engine = write_pdf(html, path)
    assert engine.startswith("WeasyPrint ")
    producer = re.findall(rb"/Producer\s*\(([^)]*)\)", _pdf_objects(path.read_bytes()))
    assert producer and producer[0].startswith(b"WeasyPrint")
    monkeypatch.setitem(sys.modules, "weasyprint", None)  # import weasyprint -> ImportError
    with pytest.raises(McatuneError) as info:
        write_pdf(html, tmp_path / "none.pdf")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{tmp_path / 'none.pdf'}: cannot write the PDF, WeasyPrint "
                              "does not load")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["page.pdf"]  # nothing else


@pytest.mark.slow
def test_an_unfinished_run_is_reported_from_its_best_so_far(run_dir, tmp_path):
    copy = tmp_path / "runs" / "partial"
    shutil.copytree(run_dir, copy)
    Run.open(copy).summary_path.unlink()
    partial = Run.open(copy)
    d = collect(partial)
    assert not d.finished
    best = min(partial.best_record(o)["fitness"] for o in ("ga", "montecarlo"))
    assert best == partial.best.fitness
    assert d.recorded_best_fitness == best
    assert math.isclose(d.after.fitness, best, rel_tol=1e-9)
    assert any("not finished" in n for n in d.notes)
    assert "NOT finished" in dict(_settings(d))["run"]


def test_collect_refuses_a_directory_that_is_not_a_run(tmp_path):
    from mcatune.errors import RunError

    with pytest.raises(RunError, match="not a run directory"):
        collect(Run.open(tmp_path))
    with pytest.raises(RunError, match="not found"):
        collect(Run.open(tmp_path / "missing"))


@pytest.mark.slow
def test_workspace_and_pose_tables(data):
    ws = data.after.workspace()
    assert list(ws.columns)[:2] == ["stroke_fraction", "limit_time_s"] and len(ws) == 6
    table = _workspace(data)
    peak_y = float(np.max(np.abs(data.after.actual_pose[:, 1])))
    row = next(r for r in table["pose"] if r["dof"].startswith("y "))
    assert row["act_after"] == f"{peak_y:.3g}"
    assert table["unproduced"] == [] and table["have_actuators"]
    strokes = [float(r["stroke_after"]) for r in table["actuators"]]
    assert strokes == pytest.approx(ws["stroke_fraction"].to_numpy(), rel=1e-2)


# ------------------------------------------------------------------------------ verdict


@pytest.fixture(scope="module")
def stops_run(tmp_path_factory) -> Path:
    """A real run whose every candidate drives the platform onto its end stops: full surge
    scale and a high-pass that passes the 0.5 Hz sine, the workspace rule off; a 2 x 2
    grid, so the tuned set lies on the search bounds."""
    tmp = tmp_path_factory.mktemp("stops_run")
    trace = _small_trace(tmp)
    cfg = tmp / "stops.toml"
    cfg.write_text(f"""
[run]
name = "stops"
output_dir = "{tmp / 'runs'}"
seed = 4
[trace]
path = "{trace}"
[search]
free = ["ta_scale_y", "thpf_wn_y"]
bounds = {{ ta_scale_y = [0.9, 1.0], thpf_wn_y = [0.2, 0.4] }}
values = {{ thpf_wb_y = 0.0 }}
[fitness]
metrics = ["NPC", "AAS"]
dofs = ["f_x", "f_y"]
[workspace]
mode = "off"
[optimizer]
names = ["grid"]
max_evaluations = 4
[optimizer.options.grid]
points_per_dim = 2
[execution]
kind = "serial"
""")
    return tune(TuneConfig.from_toml(cfg), progress=False).directory


@pytest.fixture(scope="module")
def stops(stops_run):
    return collect(Run.open(stops_run))


def _time_at_stroke_end_s(d, result) -> float:
    """Time (s) with some actuator within the margin of a stroke end, from the recorded
    lengths (trapezoidal rule over the 0/1 status, as the workspace figures define it)."""
    lo, hi = d.limits.actuator_range_m
    margin = d.limits.limit_margin_m
    length = result.actuator_length_m
    status = ((length >= hi - margin) | (length <= lo + margin)).any(axis=1).astype(float)
    return float(np.sum(np.diff(result.time_s) * 0.5 * (status[1:] + status[:-1])))


@pytest.mark.slow
def test_verdict_flags_a_tuned_set_on_its_end_stops(stops, stops_run, tmp_path):
    t_stop = _time_at_stroke_end_s(stops, stops.after)
    assert t_stop > 0.1  # the physics: the tuned set does sit on its stops
    v = verdict(stops)
    line = v.by_key("limits")
    assert line.level == RED
    assert f"{stops.after.workspace_use.limit_time_s:.3g} s" in line.text
    assert stops.after.workspace_use.limit_time_s == pytest.approx(t_stop, abs=0.02)
    assert v.by_key("stroke").level == AMBER  # 100 % of the stroke against 90 % allowed
    assert v.overall == RED
    # the report: the verdict comes before any headline number, and the gain is not
    # presented as a success
    html = render_html(make_report(stops))
    flat = re.sub(r"\s+", " ", html)
    assert flat.index('id="verdict"') < flat.index("distance to perfect removed")
    assert 'class="verdict red"' in flat
    assert "not a success (see the verdict)" in flat
    from fmpy import read_model_description

    washout = read_model_description(str(stops.fmus[0].path)).modelName
    assert f"Washout {washout} tuned by simulation" in flat  # the run's, not a fixed name
    assert re.search(r'check-limits"><td><span class="lvl red">', flat)


def test_verdict_is_green_on_the_stops_for_a_run_that_stays_off_them(data, built):
    assert _time_at_stroke_end_s(data, data.after) == 0.0
    assert _time_at_stroke_end_s(data, data.before) == 0.0
    v = verdict(data)
    assert v.by_key("limits").level == GREEN
    assert v.by_key("limits").text.startswith("tuned set at a limit 0 s of 3.0 s")
    peak = float(np.max(data.after.stroke_fraction))
    assert v.by_key("stroke").level == (GREEN if peak <= 0.9 else AMBER)
    assert v.by_key("failed").level == GREEN and v.by_key("failed").text == "none of " + str(
        sum(o.n_recorded for o in data.optimizers))
    assert v.overall != RED
    html = built[0].read_text()
    assert "not a success" not in html
    assert 'id="verdict"' in html


def test_overall_verdict_is_the_worst_line(data):
    from dataclasses import replace

    v = verdict(data)
    levels = {c.level for c in v.checks}
    expected = RED if RED in levels else (AMBER if AMBER in levels else GREEN)
    assert v.overall == expected
    greens = replace(v, checks=tuple(replace(c, level=GREEN) for c in v.checks))
    assert greens.overall == GREEN
    grey = replace(greens, checks=(*greens.checks[:-1], replace(greens.checks[-1], level=GREY)))
    assert grey.overall == GREEN  # "not checked" is said, and is not a fault


def _record(directory: Path, optimizer: str, spec, space, n: int, **options) -> Path:
    with SearchRecord.create(directory, "[tune]\n", space, optimizer=optimizer, seed=1) as rec:
        opt = make_optimizer(optimizer, space.lower, space.upper, seed=1, **options)
        rec.finish(minimize(batch_objective(rec, SerialExecutor(), spec), opt,
                            Budget(max_evaluations=n)))
    return directory


SPHERE_SPACE = SearchSpace((Parameter("a", -10.0, 10.0, 0.0), Parameter("b", -10.0, 10.0, 0.0)))


def _optimizer_runs(directory: Path, names: tuple[str, ...]) -> list[OptimizerRun]:
    """The verdict's view of records made without a run folder: each one's sound rows."""
    return [OptimizerRun(n, read_records(directory / n)[0], {}, {}) for n in names]


@pytest.mark.parametrize("fail_above, level", [(100.0, AMBER), (30.0, RED)])
def test_failed_evaluations_are_flagged_from_real_records(tmp_path, fail_above, level):
    _record(tmp_path / "montecarlo", "montecarlo",
            AnalyticSpec("sphere", fail_above=fail_above), SPHERE_SPACE, 40)
    runs = _optimizer_runs(tmp_path, ("montecarlo",))
    df = read_evaluations(tmp_path / "montecarlo")
    n_failed = int(df["error"].notna().sum())
    assert 0 < n_failed < len(df)
    assert runs[0].n_failed == n_failed
    check = failed_check([(o.name, o.n_recorded, o.n_failed) for o in runs])
    assert check.level == level  # amber if any, red if most
    assert check.text.startswith(f"{n_failed} of {len(df)} ")


def test_still_improving_is_flagged_from_real_records(tmp_path):
    # CMA-ES on a sphere converges geometrically: still improving after 30 evaluations
    _record(tmp_path / "cmaes", "cmaes", AnalyticSpec("sphere"), SPHERE_SPACE, 30)
    # a 1-D grid of 5 points over [-1, 1] finds the sphere's minimum (0) at its 3rd point
    grid_space = SearchSpace((Parameter("a", -1.0, 1.0, 0.5),))
    _record(tmp_path / "grid", "grid", AnalyticSpec("sphere"), grid_space, 5, points_per_dim=5)
    runs = _optimizer_runs(tmp_path, ("cmaes", "grid"))
    best = {o.name: o.evaluations["best_fitness"].to_numpy(dtype=float) for o in runs}
    k = int(np.ceil(0.8 * len(best["cmaes"])))
    assert best["cmaes"][-1] < best["cmaes"][k - 1] * (1 - 1e-3)  # independent of the check
    assert best["grid"][-1] == best["grid"][3] == 0.0
    assert tail_improvement(best["cmaes"]) > 1e-3 and tail_improvement(best["grid"]) == 0.0
    check = improving_check([(o.name, o.evaluations) for o in runs])
    assert check.level == AMBER and "cmaes" in check.text and "grid" not in check.text
    assert "a larger budget may help" in check.text
    assert improving_check([(o.name, o.evaluations) for o in runs if o.name == "grid"]
                           ).level == GREEN


@pytest.mark.slow
def test_parameters_at_a_bound_are_flagged_from_the_run(stops, run_dir, data):
    # a real 2 x 2 grid run: its tuned set is a corner of the search box
    corner = {p.name: stops.tuned_params[p.name] for p in stops.space.parameters}
    assert all(v in (p.lower, p.upper) for p, v in zip(stops.space.parameters,
                                                       corner.values(), strict=True))
    named = bound_check(stops.space.parameters, stops.tuned_params)
    assert named.level == AMBER and named.text.startswith("2 of 2 at a bound")
    assert verdict(stops).by_key("bounds") == named
    for p in stops.space.parameters:
        side = "lower" if corner[p.name] == p.lower else "upper"
        assert f"{p.name} = {corner[p.name]:.4g} ({side} bound" in named.text
    # a tuned value moved onto a bound is named with that bound; the others are not
    p = data.space.parameters[0]
    tuned = {**data.tuned_params, p.name: p.upper - 0.005 * (p.upper - p.lower)}
    check = bound_check(data.space.parameters, tuned)
    assert check.level == AMBER
    assert f"{p.name} = " in check.text and f"(upper bound {p.upper:.4g})" in check.text
    inside = [q.name for q in data.space.parameters[1:]
              if min(tuned[q.name] - q.lower, q.upper - tuned[q.name]) > 0.01 * (q.upper - q.lower)]
    for name in inside:
        assert name not in check.text


def test_a_scale_factor_at_zero_is_named_as_a_channel_switched_off():
    params = [Parameter("ta_scale_z", 0.0, 1.0, 0.5), Parameter("thpf_wn_z", 0.0, 10.0, 2.5)]
    check = bound_check(params, {"ta_scale_z": 0.0004, "thpf_wn_z": 2.0})
    assert check.level == AMBER
    assert "scale factors at 0, their channel switched off: ta_scale_z = 0.0004" in check.text
    assert "lower bound" not in check.text  # not "the optimum may lie below 0"
    low = bound_check(params, {"ta_scale_z": 0.3, "thpf_wn_z": 0.01})
    assert "thpf_wn_z = 0.01 (lower bound 0)" in low.text and "switched off" not in low.text


def test_fidelity_gain_shares_add_up_and_a_dominant_cell_is_named(data):
    spec = data.config.fitness
    b, a = data.indicators_before, data.indicators_after
    shares = gain_shares(spec, b, a)
    assert len(shares) == len(spec.dofs) * len(spec.metrics)
    assert shares.sum() == pytest.approx(1.0, rel=1e-9)  # additive: the shares are exact
    # the tuned table with only one cell improved: that cell carries the whole gain
    one = b.copy()
    one.loc["f_x", "AAS"] = 1.0
    fb, fo = spec.combine(b), spec.combine(one)
    assert fo < fb
    peak = {"f_x": 1.5, "f_y": 2.0}
    check = gain_check(spec, b, one, fb, fo, peak, {"f_x": 0.17, "f_y": 0.17})
    # one cell, on a channel the occupant feels (peak 1.5 m/s^2, 9 thresholds): named, and
    # green, a real gain where it matters
    assert check.level == GREEN
    assert "100 % of the gain comes from one cell: f_x AAS" in check.text
    assert "above the perception threshold 0.17 m/s²" in check.text
    # below threshold in the vehicle and in the felt motion: nobody can feel that channel
    quiet = gain_check(spec, b, one, fb, fo, {"f_x": 0.05}, {"f_x": 0.17}, {"f_x": 0.1})
    assert quiet.level == AMBER and "a channel nobody can feel" in quiet.text
    # against the hand-scaled baseline: green from 25 % of its distance to perfect removed
    fh = 1.0 + (fo - 1.0) / 0.7  # the tuned set removes 30 % of the baseline's distance
    real = gain_check(spec, b, one, fb, fo, peak, {"f_x": 0.17}, baseline=(fh, 0.4))
    assert real.level == GREEN and real.figures["gain_over_baseline"] == pytest.approx(0.3)
    short = gain_check(spec, b, one, fb, fo, peak, {"f_x": 0.17},
                       baseline=(1.0 + (fo - 1.0) / 0.8, 0.4))  # 20 %
    assert short.level == AMBER and "not a real gain" in short.text
    # no gain at all is said plainly
    assert gain_check(spec, b, b, fb, fb).level == AMBER
    assert "not better" in gain_check(spec, b, b, fb, fb).text


@pytest.mark.slow
def test_omct_not_computed_says_why(run_dir, tmp_path):
    copy = tmp_path / "runs" / "no_omct"
    shutil.copytree(run_dir, copy)
    cfg = Run.open(copy).config_path
    tables = tomllib.loads(cfg.read_text())
    tables.setdefault("frequency", {})["criteria"] = str(tmp_path / "no_such_criteria.toml")
    cfg.write_text(f"{RESOLVED_HEADER}\n{tomli_w.dumps(tables)}")
    d = collect(Run.open(copy))
    assert d.omct is None
    line = verdict(d).by_key("omct")
    assert line.level == GREY
    assert line.text.startswith("not computed: ") and "no_such_criteria.toml" in line.text


def test_omct_points_in_range_against_the_defaults(data):
    from mcatune.frequency import check

    line = verdict(data).by_key("omct")
    n_in = [int((check(r, data.omct.criteria)["in_range"] == True).sum())  # noqa: E712
            for r in (data.omct.defaults, data.omct.tuned)]
    assert f"tuned set {n_in[1]} of" in line.text and f"defaults {n_in[0]} of" in line.text
    # the shipped criteria are approximate: information, not a warning
    assert data.omct.criteria.approximate
    assert line.level == GREY and "information only" in line.text
    # criteria of known provenance count: fewer points than the defaults is amber / red
    from mcatune.runs.verdict import omct_check

    counted = omct_check((n_in[0], n_in[1], 120), approximate=False)
    assert counted.level == (GREEN if n_in[1] >= n_in[0] else
                             (RED if n_in[1] < 0.5 * n_in[0] else AMBER))
    assert omct_check((5, 2, 120), approximate=False, unsourced=True).level == GREY


def test_criteria_count_only_with_a_reference_and_not_approximate(tmp_path):
    from mcatune.frequency.criteria import DEFAULT_CRITERIA_PATH, load_criteria

    text = DEFAULT_CRITERIA_PATH.read_text()
    assert "approximate = true" in text
    assert not load_criteria().counts  # the shipped placeholders
    exact = tmp_path / "exact.toml"
    reference = next(x for x in text.splitlines() if x.startswith("reference = "))
    exact.write_text(text.replace("approximate = true", "approximate = false", 1)
                     .replace(reference + "\n", ""))
    with pytest.raises(ConfigError, match=r"\[criteria\] reference: missing"):
        load_criteria(exact)  # a file states its ranges' source (required)
    named = tmp_path / "named.toml"
    named.write_text(text.replace("approximate = true", "approximate = false", 1).replace(
        reference, 'reference = "acceptance test of platform 7, table 2"'))
    crit = load_criteria(named)
    assert crit.counts and crit.reference.startswith("acceptance test")


# ------------------------------------------------------------------------------ figures


def test_actuator_figure_draws_the_stroke_limits_and_the_time_on_them(stops):
    d = stops
    lo, hi = d.limits.actuator_range_m
    msf = d.config.workspace.max_stroke_fraction
    fig = actuator_figure(d.before.time_s, (d.before.actuator_length_m,
                                            d.after.actuator_length_m),
                          (lo, hi), msf, (0.0, d.after.workspace_use.limit_time_s),
                          d.limits.limit_margin_m)
    ax_defaults, ax_tuned = fig.axes
    for ax in (ax_defaults, ax_tuned):
        ends = sorted(float(ln.get_ydata()[0]) for ln in ax.get_lines()
                      if ln.get_label() == "stroke end")
        assert ends == pytest.approx([lo, hi])
        allowed = sorted(float(ln.get_ydata()[0]) for ln in ax.get_lines()
                         if ln.get_label() == "allowed stroke use")
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        assert allowed == pytest.approx([mid - msf * half, mid + msf * half])
        traces = [ln for ln in ax.get_lines() if ln.get_label().startswith("actuator ")]
        assert len(traces) == d.after.actuator_length_m.shape[1]
    # the time on the stops is shaded on the tuned set only (its defaults stay off them)
    def shaded(ax) -> float:
        coll = [c for c in ax.collections if c.get_label() == "at a stroke end"]
        assert len(coll) == 1
        return sum(np.ptp(p.vertices[:, 0]) for p in coll[0].get_paths())

    assert shaded(ax_defaults) == 0.0
    assert shaded(ax_tuned) == pytest.approx(_time_at_stroke_end_s(d, d.after), abs=0.05)
    assert "s at a stroke limit" in ax_tuned.get_title()


def test_pose_figure_draws_commanded_actual_and_pose_limits(data):
    limits = {"x": (-0.25, 0.3), "roll": (-0.35, 0.35)}
    fig = pose_figure(data.before.time_s, (data.before.commanded_pose, data.after.commanded_pose),
                      (data.before.actual_pose, data.after.actual_pose), limits)
    axes = np.array(fig.axes).reshape(len(POSE), 2)
    for dof, (lo, hi) in limits.items():
        conv = np.degrees if dof == "roll" else (lambda v: v)
        for ax in axes[POSE.index(dof)]:
            lines = sorted(float(ln.get_ydata()[0]) for ln in ax.get_lines()
                           if ln.get_label() == "pose limit")
            assert lines == pytest.approx([conv(lo), conv(hi)])
    for ax in axes[POSE.index("y")]:  # no limit given for surge: none drawn
        assert not [ln for ln in ax.get_lines() if ln.get_label() == "pose limit"]
    # the actual surge of the tuned set is drawn, in m
    ax = axes[POSE.index("y"), 1]
    actual = next(ln for ln in ax.get_lines() if ln.get_label() == "actual")
    assert float(np.max(actual.get_ydata())) == pytest.approx(
        float(np.max(data.after.actual_pose[:, 1])))
    assert "[m]" in axes[POSE.index("y"), 0].get_ylabel()
    assert "[deg]" in axes[POSE.index("roll"), 0].get_ylabel()


def test_signals_figure_has_a_legend_and_units(data):
    fig = signals_figure(data.before.time_s, data.before.vehicle, data.before.felt,
                         data.after.felt)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["vehicle", "felt with the defaults", "felt with the tuned set"]
    ylabels = [ax.get_ylabel() for ax in fig.axes if ax.get_ylabel()]
    assert any("[m/s²]" in y for y in ylabels) and any("[deg/s]" in y for y in ylabels)


def test_ed_cells_say_no_clear_delay_and_the_thresholds_are_listed(data, built):
    spec = data.config.fitness
    table = _indicators(data)
    j = list(table["metrics"]).index("ED")
    n_clear = 0
    for row in table["rows"]:
        k = MOTION.index(row["dof"])
        delay = estimated_delay_s(data.after.vehicle[:, k], data.after.felt[:, k],
                                  data.trace.dt_s, spec.ed_window_s)
        cell = row["cells"][j]["after"]
        if np.isnan(delay):
            assert cell == NO_CLEAR_DELAY
        else:
            n_clear += 1
            assert cell == f"{data.indicators_after.loc[row['dof'], 'ED']:.4g}"
    assert 0 < n_clear < len(MOTION)  # surge and sway have a delay; the flat DoFs have none
    html = built[0].read_text()
    assert NO_CLEAR_DELAY in html
    assert "+-2 s" in html  # the window searched
    assert "Perception thresholds used" in html and "0.17 m/s²" in html


def _pdf_objects(pdf: bytes) -> bytes:
    """The PDF's objects as text, its compressed streams (object streams too) inflated."""
    import zlib

    parts = [pdf]
    for m in re.finditer(rb"stream\r?\n", pdf):
        try:
            parts.append(zlib.decompressobj().decompress(pdf[m.end():]))
        except zlib.error:
            pass
    return b"\n".join(parts)


def test_convergence_marks_infeasible_candidates_without_stretching_the_axis(data):
    from mcatune.evaluation.workspace import WORKSPACE_CONSTRAINT_OFFSET
    from mcatune.report.plots import convergence_figure

    ev = data.optimizers[0].evaluations.copy()
    bad = WORKSPACE_CONSTRAINT_OFFSET + 3.0  # what the constraint gives an infeasible set
    ev.loc[0, ["fitness", "best_fitness"]] = bad
    ev["best_fitness"] = ev["fitness"].cummin()
    fig = convergence_figure([("ga", ev, 1.0)], bad, WORKSPACE_CONSTRAINT_OFFSET)
    ax = fig.axes[0]
    feasible = ev["fitness"][ev["fitness"] < WORKSPACE_CONSTRAINT_OFFSET]
    lo, hi = ax.get_ylim()
    assert hi < 2 * float(feasible.max()) and lo <= float(feasible.min())
    marks = [ln for ln in ax.get_lines() if ln.get_marker() == "x"]
    n_infeasible = int((ev["fitness"] >= WORKSPACE_CONSTRAINT_OFFSET).sum())  # row 0, others
    assert len(marks) == 1 and len(marks[0].get_xdata()) == n_infeasible >= 1
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "infeasible (top edge)" in labels and "defaults: infeasible" in labels


@pytest.mark.slow
def test_a_multi_objective_run_shows_its_front(tmp_path):
    trace = _small_trace(tmp_path)
    cfg = tmp_path / "pareto.toml"
    cfg.write_text(f"""
[run]
name = "pareto"
output_dir = "{tmp_path / 'runs'}"
seed = 3
[trace]
path = "{trace}"
[search]
free = ["ta_scale_y", "thpf_wn_y"]
bounds = {{ ta_scale_y = [0.2, 1.0], thpf_wn_y = [0.2, 3.0] }}
values = {{ thpf_wb_y = 0.0 }}
[fitness]
metrics = ["NPC", "AAS"]
dofs = ["f_x", "f_y"]
[optimizer]
names = ["nsga2"]
max_evaluations = 16
objectives = ["fidelity", "peak_stroke_fraction"]
[optimizer.options.nsga2]
population_size = 8
[execution]
kind = "serial"
""")
    run = tune(TuneConfig.from_toml(cfg), progress=False)
    d = collect(run)
    front = pd.read_csv(run.record_dir("nsga2") / FRONT_FILE)
    assert d.pareto is not None and d.pareto.objectives == ("fidelity", "peak_stroke_fraction")
    rep = make_report(d)
    fig = next(f for key, _, f in rep.figures if key == "pareto")
    ax = fig.axes[0]
    drawn = next(ln for ln in ax.get_lines() if ln.get_label() == "front")
    f = front.sort_values("fidelity")
    assert np.array_equal(drawn.get_xdata(), f["fidelity"].to_numpy())
    assert np.array_equal(drawn.get_ydata(), f["peak_stroke_fraction"].to_numpy())
    star = next(ln for ln in ax.get_lines() if ln.get_label() == "the run's set")
    chosen = front[front["chosen"] == 1].iloc[0]
    assert star.get_xdata()[0] == chosen["fidelity"]
    assert d.tuned_params["ta_scale_y"] == pytest.approx(chosen["param:ta_scale_y"])
    ev = read_evaluations(run.record_dir("nsga2"))
    n_bad = int((ev["constraint_violation"] > 0).sum())
    bad = [ln for ln in ax.get_lines() if ln.get_label() == "infeasible evaluations"]
    assert sum(len(ln.get_xdata()) for ln in bad) == n_bad
    html = render_html(rep)
    assert "Trade-off: fidelity against workspace use" in html
    assert f"chose evaluation {int(chosen['eval'])}" in html


def _pareto_records() -> pd.DataFrame:
    """Eight records: four feasible (three non-dominated), two infeasible, two failed (an
    error, and a NaN objective), with a third objective."""
    nan = math.nan
    return pd.DataFrame({
        "eval": range(8),
        "error": [nan, nan, nan, nan, nan, nan, "FmuError: diverged", nan],
        "fitness": [1.2, 1.4, 1.7, 1.6, 1e6 + 0.3, 1e6 + 0.1, math.inf, 1.5],
        "fidelity": [1.2, 1.4, 1.7, 1.6, 1.05, 1.1, nan, nan],
        "peak_stroke_fraction": [0.85, 0.6, 0.3, 0.7, 1.0, 0.95, nan, 0.5],
        "limit_time_s": [0.0, 0.0, 0.0, 0.0, 2.5, 0.0, nan, 0.0],
        "workspace_violation": [0.0, 0.0, 0.0, 0.0, 2.6, 0.05, nan, 0.0],
        "constraint_violation": [0.0, 0.0, 0.0, 0.0, 2.6, 0.05, nan, 0.0],
        "param:ta_scale_y": np.linspace(0.2, 0.9, 8),
    })


def test_pareto_figure_leaves_failed_rows_out_and_says_which_objectives_it_shows():
    from mcatune.report.plots import pareto_figure

    ev = _pareto_records()
    front = ev.iloc[[2, 1, 0]].assign(chosen=[0, 0, 1])  # front.csv order: any
    objectives = ("fidelity", "peak_stroke_fraction", "limit_time_s")
    fig = pareto_figure(ev, front, objectives, "workspace_violation", chosen=0,
                        defaults={"fidelity": 1.3, "peak_stroke_fraction": 1.0},
                        rule="best_feasible", note="lowest fidelity (1.2) of 4 feasible",
                        limits={"peak_stroke_fraction": 0.9})
    ax = fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    assert list(lines["evaluations"].get_xdata()) == [1.2, 1.4, 1.7, 1.6]
    assert list(lines["infeasible evaluations"].get_xdata()) == [1.05, 1.1]
    step = lines["front"]
    assert step.get_drawstyle() == "steps-post"
    assert list(step.get_xdata()) == [1.2, 1.4, 1.7]
    assert list(step.get_ydata()) == [0.85, 0.6, 0.3]
    star = lines["the run's set"]
    assert (star.get_xdata()[0], star.get_ydata()[0]) == (1.2, 0.85)
    assert list(lines["allowed peak_stroke_fraction (0.9)"].get_ydata()) == [0.9, 0.9]
    assert list(lines["defaults"].get_xdata()) == [1.3]
    title = ax.get_title()
    assert "the first 2 of 3 objectives (limit_time_s not shown)" in title
    assert "2 failed evaluation(s) not shown" in title
    assert ax.texts[0].get_text().replace("\n", " ") == \
        "best_feasible: lowest fidelity (1.2) of 4 feasible"


def test_an_unfinished_multi_objective_run_gets_a_provisional_front(run_dir):
    from mcatune.runs.results import OptimizerRun, _pareto
    from mcatune.runs.tune_config import TuneConfig

    cfg = TuneConfig.from_tables({"trace": {"path": "x.csv"},
                                "optimizer": {"names": ["nsga2"], "select": "knee"}})
    ev = _pareto_records()
    unfinished = Run(Path("/nonexistent"), cfg)  # no folder: no summary yet
    p = _pareto(unfinished, [OptimizerRun("nsga2", ev, {}, {})])
    assert p is not None and p.provisional and p.optimizer == "nsga2"
    # rows 0-2 are the feasible front (row 3 is dominated by row 1); the failed rows and
    # the infeasible ones are out; row 1 lies below the line through the two ends
    assert p.front["eval"].tolist() == [0, 1, 2]
    assert p.chosen == 1 and p.front["chosen"].tolist() == [0, 1, 0]
    assert p.select == "knee" and "knee of the front of 3 feasible points" in p.note
    assert p.front["param:ta_scale_y"].tolist() == ev["param:ta_scale_y"][:3].tolist()
    assert _pareto(Run.open(run_dir), []) is None  # finished, no multi-objective optimizer
