"""``mcatune simulate`` on a run over several traces replays every one of them (tuning, then
validation), each labelled, and combines the tuning traces as the run does: the combined
fitness is the run's recorded best, each trace's figures the run's own per-trace record."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mcatune.cli import main
from mcatune.conventions import G
from mcatune.runs.run import Run
from mcatune.signals.traces import save_trace, trace_from_arrays


def make_trace(path: Path, duration_s: float, surge_m_s2: float, yaw_rad_s: float) -> Path:
    """A surge sine with a yaw-rate bump, 100 Hz."""
    t = np.arange(0.0, duration_s + 1e-9, 0.01)
    m = np.zeros((t.size, 6))
    m[:, 1] = surge_m_s2 * np.sin(2 * np.pi * 0.5 * t)
    m[:, 2] = G
    m[:, 5] = yaw_rad_s * np.sin(np.pi * t / duration_s) ** 2
    return save_trace(trace_from_arrays(t, m, name=path.stem), path)


def multi_config(tmp: Path, name: str = "mt") -> Path:
    """Two tuning traces (weights 1 and 2) and one validation trace, a tiny budget."""
    a = make_trace(tmp / "brake.csv", 4.0, 2.0, 0.2)
    b = make_trace(tmp / "swerve.csv", 3.0, 1.0, 0.4)
    c = make_trace(tmp / "check.csv", 3.0, 1.5, 0.1)
    path = tmp / f"{name}.toml"
    path.write_text(f"""
[run]
name = "{name}"
output_dir = "{tmp / 'runs'}"
seed = 3
[trace]
paths = ["{a}", "{b}"]
weights = [1, 2]
[validation]
path = "{c}"
[search]
free = ["lpf_wn_y", "ta_scale_y"]
[fitness]
metrics = ["NPC", "NAAD", "AAS"]
dofs = ["f_y", "w_z"]
[optimizer]
names = ["montecarlo"]
max_evaluations = 3
[execution]
kind = "serial"
[false_cues]
mode = "off"   # a feasible best to combine as a mean; tests/test_cues.py has the rule
""")
    return path


@pytest.fixture(scope="module")
def multi_run(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("simulate_multi")
    assert main(["tune", str(multi_config(tmp)), "--no-progress", "--no-report"]) == 0
    return tmp / "runs" / "mt"


def _blocks(printed: str) -> dict[str, str]:
    """The printed block of each trace, by its header line."""
    out = {}
    for part in printed.split("\n== trace ")[1:]:
        head, _, body = part.partition("\n")
        out[head.split(" ")[0]] = head + "\n" + body
    return out


@pytest.mark.slow
def test_simulate_replays_every_trace_of_the_run_labelled(multi_run, tmp_path, capsys):
    summary = Run.open(multi_run).summary.model_dump()
    out = tmp_path / "sim"
    assert main(["simulate", "--run", str(multi_run), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert printed.splitlines()[0].endswith(
        "3 traces: brake (tuning), swerve (tuning), check (validation)")
    blocks = _blocks(printed)
    assert list(blocks) == ["brake", "swerve", "check"]
    assert blocks["brake"].startswith("brake (tuning, weight 1): ")
    assert blocks["swerve"].startswith("swerve (tuning, weight 2): ")
    assert blocks["check"].startswith("check (validation, weight 1): ")
    # Each trace's figures are the run's own re-run of its tuned set on that trace.
    runs = summary["per_trace"]
    for label, role in (("brake", "tuning"), ("swerve", "tuning"), ("check", "validation")):
        result = json.loads((out / label / "result.json").read_text())
        recorded = runs[role]["tuned"]
        recorded = recorded.get("per_trace", {}).get(label, recorded)
        assert result["fidelity"] == pytest.approx(recorded["fidelity"], rel=1e-12)
        assert f"fitness {result['fitness']:.6g}" in blocks[label]
        assert Path(result["trace"]).name == f"{label}.csv"
    # The tuning traces combined as the run scores them: its recorded best, bit for bit
    # (the weighted mean (F_brake + 2 F_swerve) / 3 with the workspace rule).
    combined = [ln for ln in printed.splitlines() if ln.startswith("tuning traces combined")]
    assert combined == [f"tuning traces combined (mean of 2): fidelity "
                        f"{summary['best_fidelity']:.6g}, fitness "
                        f"{summary['best_fitness']:.6g}; time at a limit (summed) 0 s"]
    assert "recorded by the run (montecarlo): the same" in printed
    f = {label: json.loads((out / label / "result.json").read_text())["fitness"]
         for label in ("brake", "swerve")}
    assert (f["brake"] + 2 * f["swerve"]) / 3 == pytest.approx(summary["best_fitness"],
                                                                rel=1e-12)


@pytest.mark.slow
def test_simulate_label_picks_one_trace_and_names_the_others(multi_run, capsys):
    from test_cli import error_line

    assert main(["simulate", "--run", str(multi_run), "--label", "check"]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("trace ") and "check.csv" in printed.splitlines()[0]
    assert "== trace" not in printed and "combined" not in printed
    assert "recorded by the run" not in printed  # one trace is not the run's fitness
    assert main(["simulate", "--run", str(multi_run), "--label", "nope"]) == 2
    assert ("--label nope: no trace of that label (traces: brake (tuning), swerve (tuning), "
            "check (validation))") in error_line(capsys)
    assert main(["simulate", "--run", str(multi_run), "--label", "brake", "--trace",
                 str(multi_run.parents[1] / "brake.csv")]) == 2
    assert "give --trace or --label, not both" in error_line(capsys)


@pytest.mark.slow
def test_simulate_plot_per_trace(multi_run, tmp_path, capsys):
    png = tmp_path / "sim.png"
    assert main(["simulate", "--run", str(multi_run), "--plot", str(png)]) == 0
    for label in ("brake", "swerve", "check"):
        assert (tmp_path / f"sim-{label}.png").read_bytes().startswith(b"\x89PNG")
    assert not png.exists()
    capsys.readouterr()


# ------------------------------------------------------------------ the demo's printed paths


@pytest.mark.slow
def test_the_demo_prints_resolved_paths(tmp_path, capsys):
    """A config in ``configs/`` writing to ``../runs`` (as ``configs/demo.toml`` does): the
    printed run and report paths are absolute and normalised, files that exist."""
    from mcatune.demo import run_demo

    trace = make_trace(tmp_path / "t.csv", 3.0, 1.0, 0.1)
    (tmp_path / "configs").mkdir()
    config = tmp_path / "configs" / "demo.toml"
    config.write_text(f'[run]\nname = "demo"\noutput_dir = "../runs"\n[trace]\npath = '
                      f'"{trace}"\n[search]\nfree = ["ta_scale_y"]\n[fitness]\n'
                      'metrics = ["NPC"]\ndofs = ["f_y"]\n[optimizer]\nnames = ["montecarlo"]\n'
                      'max_evaluations = 2\n[execution]\nkind = "serial"\n')
    report = run_demo(config, progress=False)
    printed = dict(line.split(":", 1) for line in capsys.readouterr().out.splitlines()
                   if line.startswith(("run:", "report:")))
    run_dir, html = Path(printed["run"].strip()), Path(printed["report"].strip())
    (expected,) = (tmp_path / "runs").iterdir()
    for p in (run_dir, html, report):
        assert p.is_absolute() and ".." not in p.parts and p == p.resolve()
    assert run_dir == expected.resolve() and html == report / "report.html" and html.exists()
