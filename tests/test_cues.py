"""False cues (mcatune.evaluation.cues): the definition on signals whose answer is known by
construction, and the false-cue rule in the fitness through real evaluations of the built
FMUs, each figure recomputed here in plain numpy from the simulated signals."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import spearmanr

from mcatune.builder import ensure_fmu
from mcatune.conventions import MOTION, G
from mcatune.evaluation.cues import (
    CUE_CHANNELS,
    FALSE_CUE_ALLOWED_S,
    FalseCue,
    FalseCueSpec,
    FalseCueUse,
    false_cue,
    false_cues,
)
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.evaluation.trace_specs import TraceSpec
from mcatune.evaluation.workspace import WORKSPACE_CONSTRAINT_OFFSET, WorkspaceSpec
from mcatune.perception import PERCEPTION_THRESHOLDS
from mcatune.runs.run import tune
from mcatune.runs.tune_config import TuneConfig
from mcatune.signals.traces import save_trace, trace_from_arrays
from mcatune.tuning import record_file

DEG = math.pi / 180.0
DT = 0.01
T = np.round(np.arange(0.0, 10.0 + 1e-9, DT), 10)


def window(a: float, b: float) -> np.ndarray:
    return (T >= a - 1e-9) & (T < b - 1e-9)


# ------------------------------------------------------------------ the definition


def test_excess_weighs_the_size_of_the_cue():
    # 1 s at twice the threshold and 2 s at 1.5 thresholds, the vehicle quiet: 3 s flagged,
    # excess 1 x 1 + 0.5 x 2 = 2 threshold-seconds.
    th = 0.17
    felt = np.zeros(T.size)
    felt[window(1, 2)] = 2 * th
    felt[window(4, 6)] = -1.5 * th
    c = false_cue(T, np.zeros(T.size), felt, "f_x", th)
    assert c.duration_s == pytest.approx(3.0) and c.without_s == pytest.approx(3.0)
    assert c.excess_s == pytest.approx(2.0)
    # the violation beyond the allowance: (3 - 0.5) x (1 + 2 / 3)
    assert c.violation(0.5) == pytest.approx(2.5 * (1 + 2 / 3))
    assert c.violation(3.0) == 0.0
    # the same time at a larger size violates more
    bigger = false_cue(T, np.zeros(T.size), 2 * felt, "f_x", th)
    assert bigger.duration_s == c.duration_s and bigger.violation(0.5) > c.violation(0.5)


def test_heave_is_measured_from_one_g_and_yaw_is_a_rotation_channel():
    vehicle, felt = np.zeros((T.size, 6)), np.zeros((T.size, 6))
    vehicle[:, 2] = felt[:, 2] = G
    felt[window(2, 3), 2] = G + 0.5  # 1 s of heave cue, the vehicle at 1 g
    felt[window(5, 7), 5] = 4 * DEG  # 2 s of felt yaw, the vehicle not yawing
    vehicle[window(8, 9), 5] = 5 * DEG  # a real yaw, felt the same: no false cue
    felt[window(8, 9), 5] = 5 * DEG
    cues = false_cues(T, vehicle, felt)
    assert set(cues) == set(CUE_CHANNELS)
    assert cues["f_z"].duration_s == pytest.approx(1.0)
    assert cues["f_z"].peak == pytest.approx(0.5)
    assert cues["w_z"].duration_s == pytest.approx(2.0)
    assert all(cues[d].duration_s == 0 for d in ("f_x", "f_y", "w_x", "w_y"))


def test_use_sums_per_trace_violations_and_is_feasible_within_the_allowance():
    def cue(duration: float) -> FalseCue:
        return FalseCue("w_y", 3 * DEG, 10.0, duration, 4 * DEG, duration,
                        excess_s=duration / 3)

    quiet = {d: FalseCue(d, 1.0, 10.0, 0.0, 0.0, 0.0) for d in CUE_CHANNELS}
    within = FalseCueUse(({**quiet, "w_y": cue(0.4)}, {**quiet, "w_y": cue(0.5)}), 0.5)
    assert within.feasible and within.violation == 0.0
    assert within.time_s("w_y") == pytest.approx(0.9)  # per trace within, summed beyond
    over = FalseCueUse(({**quiet, "w_y": cue(1.5)}, {**quiet, "w_y": cue(2.5)}), 0.5)
    assert over.violation == pytest.approx(1.0 * (1 + 1 / 3) + 2.0 * (1 + 1 / 3))
    assert over.to_record()["false_cue_worst_s"] == pytest.approx(2.5)


@pytest.mark.parametrize("table, message", [
    ({"mode": "constrain"}, "mode"),
    ({"allowed_s": -0.1}, "allowed_s"),
    ({"weight": float("nan")}, "weight"),
    ({"allowed": 1.0}, "allowed"),
    ({"allowed_s": "1"}, "allowed_s"),
])
def test_bad_false_cue_tables_are_refused(table, message):
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match=message):
        FalseCueSpec.model_validate(table)


# ------------------------------------------------------------------ through the FMUs

FAST_TILT = {"rl_rate_limit_x": 0.15, "rl_rate_limit_y": 0.15}
"""A tilt rate limit of 8.6 deg/s, well above the 3 deg/s rotation threshold: the tilt
coordination is felt as a roll and a pitch while the vehicle does not rotate."""


@pytest.fixture(scope="module")
def fmus() -> dict[str, Path]:
    return {"washout": ensure_fmu("MCATune.ClassicalWashout"),
            "hexapod": ensure_fmu("MCAPlatforms.Hexapod6DOF")}


def _trace(tmp_path: Path, name: str, scale: float = 1.0) -> Path:
    """12 s: a sustained sway and surge force (a long turn while braking), no rotation."""
    t = np.arange(1201) * DT
    ramp = np.clip((t - 1.0) / 0.5, 0, 1) * np.clip((9.0 - t) / 0.5, 0, 1)
    motion = np.zeros((t.size, 6))
    motion[:, 0] = -2.0 * scale * ramp
    motion[:, 1] = -1.5 * scale * ramp
    motion[:, 2] = G
    path = tmp_path / f"{name}.csv"
    save_trace(trace_from_arrays(t, motion, name), path)
    return path


def _independent_violation(r, allowed_s: float) -> float:
    """The false-cue violation written out from the simulated signals: docs/false-cues.md."""
    total = 0.0
    dt = float(r.time_s[1] - r.time_s[0])
    for dof in ("w_x", "w_y", "w_z", "f_x", "f_y", "f_z"):
        j = MOTION.index(dof)
        rest = G if dof == "f_z" else 0.0
        v, f = r.vehicle[:, j] - rest, r.felt[:, j] - rest
        th = PERCEPTION_THRESHOLDS[dof]
        n, excess = 0, 0.0
        for vi, fi in zip(v, f, strict=True):
            above = abs(fi) > th * 1.01
            if dof.startswith("w"):
                flagged = above and abs(vi) <= th
            else:
                flagged = above and (abs(vi) <= th or (vi > 0) != (fi > 0))
            if flagged:
                n += 1
                excess += (abs(fi) / th - 1.0) * dt
        time_s = n * dt
        if time_s > allowed_s:
            total += (time_s - allowed_s) * (1.0 + excess / time_s)
    return total


def test_the_fitness_sees_false_cues_in_each_mode(fmus, tmp_path):
    path = _trace(tmp_path, "turn")
    results = {}
    for mode in ("constraint", "penalty", "off"):
        setup = EvaluationSetup(fmus["washout"], fmus["hexapod"], path,
                                workspace=WorkspaceSpec(mode="off"),
                                false_cues=FalseCueSpec(mode=mode, weight=0.3))
        with Evaluator(setup) as ev:
            results[mode] = ev.evaluate(FAST_TILT)
    r = results["off"]
    violation = _independent_violation(r, FALSE_CUE_ALLOWED_S)
    assert violation > 1.0  # the fast tilt is felt: a real false cue
    assert r.false_cue_use.violation == pytest.approx(violation, rel=1e-9)
    assert r.fitness == r.fidelity  # "off": the paper's objective
    assert results["penalty"].fitness == pytest.approx(r.fidelity + 0.3 * violation)
    c = results["constraint"]
    assert c.fitness == pytest.approx(WORKSPACE_CONSTRAINT_OFFSET + violation)
    assert c.constraint_violation == pytest.approx(violation)
    # the defaults' tilt runs at the threshold: no false rotation, so feasible
    setup = EvaluationSetup(fmus["washout"], fmus["hexapod"], path,
                            workspace=WorkspaceSpec(mode="off"))
    with Evaluator(setup) as ev:
        calm = ev.evaluate({})
    assert calm.false_cue_use.cues[0]["w_y"].duration_s <= FALSE_CUE_ALLOWED_S


def test_several_traces_add_their_violations(fmus, tmp_path):
    paths = [_trace(tmp_path, "a", 1.0), _trace(tmp_path, "b", 1.5)]
    setups = [EvaluationSetup(fmus["washout"], fmus["hexapod"], p,
                              workspace=WorkspaceSpec(mode="off")) for p in paths]
    singles = []
    for s in setups:
        with Evaluator(s) as ev:
            singles.append(ev.evaluate(FAST_TILT))
    multi_setup = EvaluationSetup(fmus["washout"], fmus["hexapod"], paths[0],
                                  traces=tuple(TraceSpec(p) for p in paths),
                                  workspace=WorkspaceSpec(mode="off"))
    with Evaluator(multi_setup) as ev:
        multi = ev.evaluate_traces(FAST_TILT)
    want = sum(r.false_cue_use.violation for r in singles)
    assert want > 0
    assert multi.false_cue_use.violation == pytest.approx(want, rel=1e-12)
    assert multi.fitness == pytest.approx(WORKSPACE_CONSTRAINT_OFFSET + want)


@pytest.mark.slow
def test_a_tuned_run_ranks_sets_with_more_false_cues_worse(fmus, tmp_path):
    """A small CMA-ES run on the turn, the scales and a tilt rate limit free (large scales
    and fast tilts give false cues, small ones none): every set whose false cues exceed the
    allowance ranks behind every set within it, the best set is within it (recomputed
    from a fresh evaluation), and among the rows over the allowance the fitness grows with
    the false-cue violation."""
    path = _trace(tmp_path, "turn")
    data = {
        "run": {"name": "cues", "output_dir": str(tmp_path / "runs"), "seed": 3},
        "trace": {"path": str(path)},
        "washout": {"fmu": str(fmus["washout"])},
        "platform": {"fmu": str(fmus["hexapod"])},
        "search": {"free": ["ta_scale_x", "ta_scale_y", "tc_tilt_scale_x", "tc_tilt_scale_y",
                            "rl_rate_limit_x"],
                   "bounds": {"tc_tilt_scale_x": [0.0, 1.0], "tc_tilt_scale_y": [0.0, 1.0],
                              "rl_rate_limit_x": [0.02, 0.25]}},
        "optimizer": {"names": ["cmaes"], "max_evaluations": 40},
        "execution": {"kind": "serial"},
        # the false-cue rule alone: small scales also miss the turn's cues, which the
        # missing-cue rule (tests/test_missing_cues.py) would add to the violation
        "missing_cues": {"mode": "off"},
    }
    cfg = TuneConfig.from_tables(data, base_dir=tmp_path)
    assert cfg.false_cues.mode == "constraint"  # the default
    result = tune(cfg, progress=False)
    df = record_file.read_evaluations(tmp_path / "runs" / "cues" / "cmaes")
    over = df[df["false_cue_violation"] > 0]
    within = df[df["constraint_violation"] == 0]
    assert len(over) and len(within)
    assert over["fitness"].min() > within["fitness"].max()
    rho = spearmanr(over["fitness"], over["false_cue_violation"]).statistic
    assert rho > 0.9
    setup = EvaluationSetup(fmus["washout"], fmus["hexapod"], path)
    with Evaluator(setup) as ev:
        best = ev.evaluate(result.best.parameters)
    assert _independent_violation(best, FALSE_CUE_ALLOWED_S) == 0.0
    assert best.fitness == pytest.approx(result.best.fitness, rel=1e-12)


def test_rest_values_agree_with_the_indicators_and_cost_no_pandas() -> None:
    """cues.REST_VALUES (kept apart so the record's column names import no pandas) is the
    indicators' own; importing the record file's module loads neither pandas nor
    scipy.fft (a fresh interpreter)."""
    import subprocess
    import sys

    from mcatune.evaluation import cues, indicators

    assert cues.REST_VALUES == indicators.REST_VALUES
    code = ("import sys, mcatune.tuning.record_file; "
            "print(sorted(m for m in ('pandas', 'scipy.fft') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"


def test_false_cue_masks_follow_the_definition_on_every_kind_of_value() -> None:
    """The masks against the definition written with np.sign (module docstring), on
    signals with zeros, signed zeros, infinities and NaN in both, each channel kind."""
    from mcatune.evaluation.cues import FALSE_CUE_RTOL, false_cue_masks

    rng = np.random.default_rng(4)
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1e-300, -1e-300])
    for dof, th in (("f_x", 0.17), ("f_z", 0.28), ("w_y", 0.05), ("w_z", 0.0)):
        v = rng.normal(size=2000) * 0.4
        f = rng.normal(size=2000) * 0.4
        v[rng.integers(0, 2000, 200)] = rng.choice(special, 200)
        f[rng.integers(0, 2000, 200)] = rng.choice(special, 200)
        rest = 9.80665 if dof == "f_z" else 0.0
        mask, against = false_cue_masks(v + rest, f + rest, dof, th)
        with np.errstate(invalid="ignore"):
            vv, ff = (v + rest) - rest, (f + rest) - rest
            above = np.abs(ff) > th * (1 + FALSE_CUE_RTOL)
            quiet = np.abs(vv) <= th
            if dof.startswith("w"):
                ref_against = np.zeros(v.size, dtype=bool)
            else:
                ref_against = above & ~quiet & (np.sign(ff) != np.sign(vv))
        assert np.array_equal(against, ref_against)
        assert np.array_equal(mask, (above & quiet) | ref_against)
