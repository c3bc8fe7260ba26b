"""Workspace figures and the workspace rule in the fitness (mcatune.evaluation.workspace),
through real
evaluations of the built FMUs; each figure is recomputed independently in numpy from the
recorded signals, the FMU's own parameters (read from its model description) and the
formulas of docs/workspace.md."""

from __future__ import annotations

import math
import pickle
import tomllib
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from mcatune.builder import ensure_fmu
from mcatune.conventions import POSE, G
from mcatune.errors import ConfigError
from mcatune.evaluation.cues import FalseCueSpec
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.evaluation.missing_cues import MissingCueSpec
from mcatune.evaluation.workspace import (
    POSE_LIMIT_TOLERANCE,
    RECORD_KEYS,
    WORKSPACE_CONSTRAINT_OFFSET,
    WorkspaceLimits,
    WorkspaceSpec,
    measure,
    require_checkable_rule,
    rule_sources,
)
from mcatune.signals.traces import save_trace, trace_from_arrays

ROOT = Path(__file__).resolve().parents[1]
VENDOR_TOML = ROOT / "fmus" / "vendor_example.toml"

DEFAULTS: dict[str, float] = {}
"""The washout's defaults: on the trace below they drive the legs onto their stops."""
TINY = {k: 0.05 for k in ("ta_scale_x", "ta_scale_y", "ta_scale_z", "ra_scale_x", "ra_scale_y",
                          "ra_scale_z", "tc_tilt_scale_x", "tc_tilt_scale_y")}
"""Tiny gains: the platform hardly moves (feasible, poor fidelity)."""
BIG = {"ta_scale_x": 1.0, "ta_scale_y": 1.0, "thpf_wn_x": 0.8, "thpf_wn_y": 0.8}
"""Full translational gains and low high-pass breaks: longer on the stops than DEFAULTS."""


@pytest.fixture(scope="module")
def fmus() -> dict[str, Path]:
    return {
        "washout": ensure_fmu("MCATune.ClassicalWashout"),
        "hexapod": ensure_fmu("MCAPlatforms.Hexapod6DOF"),
        "vendor": ensure_fmu("MCAPlatforms.VendorLikeHexapod"),
    }


@pytest.fixture(scope="module")
def trace_path(tmp_path_factory) -> Path:
    """12 s of slow, large surge and sway specific force (braking and cornering)."""
    t = np.arange(1201) * 0.01
    ramp = np.clip(t, 0, 1)
    motion = np.zeros((len(t), 6))
    motion[:, 0] = 2.5 * ramp * np.sin(0.9 * t)
    motion[:, 1] = 3.0 * ramp * np.sin(0.7 * t + 0.5)
    motion[:, 2] = G + 0.5 * ramp * np.sin(3.0 * t)
    motion[:, 5] = 0.2 * ramp * np.sin(0.5 * t)
    path = tmp_path_factory.mktemp("trace") / "slow.csv"
    save_trace(trace_from_arrays(t, motion, "slow"), path)
    return path


def _start(fmu: Path, *names: str) -> list[float]:
    """Start values of FMU parameters, from its model description (not through mcatune)."""
    md = {v.name: v for v in read_model_description(str(fmu)).modelVariables}
    return [float(md[n].start) for n in names]


def _evaluate(fmus, trace_path, params, platform="hexapod", mapping=None, **workspace):
    # The workspace rule alone: the false-cue and missing-cue rules (on by default) are
    # checked in test_cues and test_missing_cues.
    setup = EvaluationSetup(fmus["washout"], fmus[platform], trace_path,
                            platform_mapping=mapping, workspace=WorkspaceSpec(**workspace),
                            false_cues=FalseCueSpec(mode="off"),
                            missing_cues=MissingCueSpec(mode="off"))
    with Evaluator(setup) as ev:
        return ev.evaluate(params), ev


def _at_stroke_end(fmus, lengths):
    """0/1 per sample and actuator: within the FMU's limit_margin of l_min or l_max."""
    margin, stroke = _start(fmus["hexapod"], "limit_margin", "stroke")
    # l_neutral is a calculated parameter: the recorded neutral lengths (all equal at t=0)
    mid = lengths[0, 0]
    lo, hi = mid - stroke / 2, mid + stroke / 2
    return (lengths >= hi - margin) | (lengths <= lo + margin), mid, stroke / 2


def test_time_at_a_limit_is_the_union_over_actuators_of_the_recorded_lengths(fmus, trace_path):
    res, _ = _evaluate(fmus, trace_path, DEFAULTS)
    use = res.workspace_use
    at, _, _ = _at_stroke_end(fmus, res.actuator_length_m)
    union = np.trapezoid(at.any(axis=1).astype(float), res.time_s)
    per_actuator = np.trapezoid(at.astype(float), res.time_s, axis=0)
    assert use.limit_time_s == pytest.approx(union, rel=1e-12)
    np.testing.assert_allclose(use.limit_time_per_actuator_s, per_actuator, rtol=1e-12)
    # the legs sit on their stops at different times: the union is more than any one leg's
    assert per_actuator.max() + 1.0 < use.limit_time_s < per_actuator.sum()
    # the platform's own integral of its limit status agrees to within a few samples
    np.testing.assert_allclose(use.limit_time_per_actuator_s, res.limit_time_s, atol=0.05)
    assert list(res.workspace().columns) == ["stroke_fraction", "limit_time_s",
                                             "velocity_fraction", "reported_limit_time_s"]


def test_stroke_and_velocity_fractions_and_the_violation_formula(fmus, trace_path):
    res, ev = _evaluate(fmus, trace_path, DEFAULTS)
    use = res.workspace_use
    _, mid, half = _at_stroke_end(fmus, res.actuator_length_m)
    (v_max,) = _start(fmus["hexapod"], "v_max")
    stroke = np.max(np.abs(res.actuator_length_m - mid), axis=0) / half
    velocity = np.max(np.abs(res.actuator_velocity_m_s), axis=0) / v_max
    np.testing.assert_allclose(use.stroke_fraction, stroke, rtol=1e-12)
    np.testing.assert_allclose(use.velocity_fraction, velocity, rtol=1e-12)
    assert use.peak_stroke_fraction == pytest.approx(stroke.max(), rel=1e-12)
    assert use.peak_velocity_fraction == pytest.approx(velocity.max(), rel=1e-12)
    assert ev.binding.actuator_velocity_limit_m_s == v_max
    expected = (np.sum(np.maximum(0, stroke - 0.9)) + np.sum(np.maximum(0, velocity - 1.0))
                + use.limit_time_s)
    assert use.violation == pytest.approx(expected, rel=1e-12)
    assert use.violation > 1.0 and not use.feasible and use.measured
    tiny = _evaluate(fmus, trace_path, TINY)[0].workspace_use
    assert tiny.limit_time_s == 0.0 and tiny.peak_stroke_fraction < 0.9
    assert tiny.violation == 0.0 and tiny.feasible
    record = use.to_record()
    assert tuple(record) == RECORD_KEYS and all(isinstance(v, float) for v in record.values())
    assert record["workspace_feasible"] == 0.0 and record["limit_time_s"] == use.limit_time_s


def test_constraint_ranks_an_infeasible_set_behind_a_feasible_one_whatever_their_fidelity(
        fmus, trace_path):
    parked, _ = _evaluate(fmus, trace_path, DEFAULTS)
    free, _ = _evaluate(fmus, trace_path, TINY)
    worse, _ = _evaluate(fmus, trace_path, BIG)
    # the set on its stops has the better fidelity (the objective's old flaw) ...
    assert parked.fidelity + 0.5 < free.fidelity
    # ... and still ranks behind the feasible one, whose fitness is its fidelity
    assert free.fitness == free.fidelity
    assert parked.fitness == WORKSPACE_CONSTRAINT_OFFSET + parked.workspace_use.violation
    assert parked.fitness > free.fitness
    # infeasible sets are ordered by their violation
    assert worse.workspace_use.violation > parked.workspace_use.violation
    assert worse.fitness > parked.fitness


def test_penalty_adds_weight_times_violation_and_off_is_fidelity(fmus, trace_path):
    penalised, _ = _evaluate(fmus, trace_path, DEFAULTS, mode="penalty", weight=0.37)
    off, _ = _evaluate(fmus, trace_path, DEFAULTS, mode="off")
    assert penalised.fidelity == off.fidelity  # the same simulation
    assert penalised.fitness == penalised.fidelity + 0.37 * penalised.workspace_use.violation
    assert off.fitness == off.fidelity
    assert penalised.workspace_use.violation > 0  # so the two modes really differ


def _vendor_mapping(tmp_path: Path, actuators: bool, flag: bool, limits: str = "") -> Path:
    """vendor_example.toml with or without its actuator outputs and its limit flag."""
    text = VENDOR_TOML.read_text()
    if not actuators:
        text = text.split("[actuators]")[0].replace("actuators = 6", "actuators = 0")
    if not flag:
        text = "\n".join(line for line in text.splitlines() if "limit_flag" not in line)
    text = text.replace('fmu = "VendorLikeHexapod.fmu"', "")
    path = tmp_path / "mapping.toml"
    path.write_text(text + "\n" + limits)
    tomllib.loads(path.read_text())
    return path


def test_pose_limits_of_a_platform_without_actuator_outputs(fmus, trace_path, tmp_path):
    limits = ('[limits]\nx = 0.02\ny = [-0.03, 0.05]\n'
              'yaw = { parameter = "gamma_top" }  # a rad parameter of the FMU as a stand-in\n')
    mapping = _vendor_mapping(tmp_path, actuators=False, flag=False, limits=limits)
    res, ev = _evaluate(fmus, trace_path, DEFAULTS, platform="vendor", mapping=mapping)
    (yaw_limit,) = _start(fmus["vendor"], "gamma_top")
    expected_limits = {"x": (-0.02, 0.02), "y": (-0.03, 0.05), "yaw": (-yaw_limit, yaw_limit)}
    assert dict(ev.binding.pose_limits) == expected_limits
    use = res.workspace_use
    assert res.actuator_length_m.shape == (len(res.time_s), 0) and use.stroke_fraction.size == 0
    assert math.isnan(use.peak_stroke_fraction) and use.measured
    at = np.zeros(len(res.time_s), dtype=bool)
    for dof, (lo, hi) in expected_limits.items():
        q = res.actual_pose[:, POSE.index(dof)]
        fraction = np.maximum(q / hi, q / lo)
        assert use.pose_fraction[dof] == pytest.approx(fraction.max(), rel=1e-12)
        at |= fraction >= 1 - POSE_LIMIT_TOLERANCE
    assert set(use.pose_fraction) == set(expected_limits)
    assert use.limit_time_s == pytest.approx(np.trapezoid(at.astype(float), res.time_s))
    excess = sum(max(0.0, f - 0.9) for f in use.pose_fraction.values())
    assert use.limit_time_s > 0 and use.violation == pytest.approx(excess + use.limit_time_s)
    # [workspace] pose_limits override the mapping's, DoF by DoF
    wide, ev2 = _evaluate(fmus, trace_path, DEFAULTS, platform="vendor", mapping=mapping,
                          pose_limits=(("x", (-1.0, 1.0)),))
    assert dict(ev2.workspace_limits.pose_limits)["x"] == (-1.0, 1.0)
    q_x = res.actual_pose[:, POSE.index("x")]
    assert wide.workspace_use.pose_fraction["x"] == pytest.approx(np.abs(q_x).max(), rel=1e-12)
    assert wide.workspace_use.pose_fraction["y"] == use.pose_fraction["y"]


def test_a_limit_flag_is_integrated_into_the_time_at_a_limit(fmus, trace_path, tmp_path):
    ours, _ = _evaluate(fmus, trace_path, DEFAULTS)
    at, _, _ = _at_stroke_end(fmus, ours.actuator_length_m)
    union = np.trapezoid(at.any(axis=1).astype(float), ours.time_s)
    # the example mapping: lengths and the FMU's 0/1 flag, which tell the same story
    vendor, _ = _evaluate(fmus, trace_path, DEFAULTS, platform="vendor", mapping=VENDOR_TOML)
    assert vendor.workspace_use.limit_flag_time_s == pytest.approx(union, rel=1e-12)
    assert vendor.workspace_use.limit_time_s == pytest.approx(union, rel=1e-12)
    assert vendor.fitness == pytest.approx(ours.fitness, rel=1e-9)
    # the flag alone (no actuator outputs): it is the only figure, and it is the violation
    mapping = _vendor_mapping(tmp_path, actuators=False, flag=True)
    flag_only, _ = _evaluate(fmus, trace_path, DEFAULTS, platform="vendor", mapping=mapping)
    use = flag_only.workspace_use
    assert use.limit_time_s == pytest.approx(union, rel=1e-12) and use.limit_time_s > 1.0
    assert use.violation == use.limit_time_s and not use.feasible
    assert _evaluate(fmus, trace_path, TINY, platform="vendor", mapping=mapping)[0] \
        .workspace_use.feasible


def test_reported_limit_times_are_the_fallback_without_lengths():
    """Two actuators report their cumulative time at a limit: 1 at steps 10-19, 2 at steps
    15-29; the platform is at a limit for steps 10-29 (20 steps)."""
    h, n = 0.01, 51
    t = np.arange(n) * h
    inc = np.zeros((n - 1, 2))
    inc[10:20, 0] = h
    inc[15:30, 1] = h
    reported = np.vstack([np.zeros((1, 2)), np.cumsum(inc, axis=0)])
    nan = np.full((n, 2), np.nan)
    use = measure(t, WorkspaceLimits(actuator_range_m=(0.0, 1.0)), WorkspaceSpec(),
                  length_m=nan, velocity_m_s=nan, reported_limit_time_s=reported)
    assert use.limit_time_s == pytest.approx(20 * h)
    np.testing.assert_allclose(use.limit_time_per_actuator_s, [10 * h, 15 * h])
    assert np.isnan(use.stroke_fraction).all() and use.violation == pytest.approx(20 * h)
    silent = measure(t, WorkspaceLimits(), WorkspaceSpec(), length_m=nan, velocity_m_s=nan)
    assert not silent.measured and silent.feasible and silent.limit_time_s == 0.0


def test_figures_on_an_uneven_grid_with_unknown_and_infinite_columns():
    """Lengths of four actuators on an uneven time grid, one column NaN (not reported) and
    one with an infinite sample: the others' stroke fractions, their times at a stroke end
    (trapezoid over the uneven steps, np.trapezoid of the 0/1 status), the union, the
    velocity fractions (NaN where a sample is not finite), per column as docs/workspace.md
    defines them."""
    rng = np.random.default_rng(3)
    n = 400
    t = np.cumsum(rng.uniform(0.005, 0.02, n))
    lo, hi, margin, vmax = 0.9, 1.2, 0.001, 0.25
    L = 1.05 + 0.16 * np.sin(np.outer(t, [1.0, 2.3, 0.7, 1.9]) + [0.0, 1.0, 2.0, 3.0])
    L = np.clip(L, lo, hi)
    L[:, 1] = np.nan
    L[7, 3] = np.inf
    V = 0.3 * rng.standard_normal((n, 4))
    V[9, 0] = np.nan
    use = measure(t, WorkspaceLimits((lo, hi), vmax, margin), WorkspaceSpec(),
                  length_m=L, velocity_m_s=V)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    status = (L >= hi - margin) | (L <= lo + margin)
    for i in (0, 2):
        assert use.stroke_fraction[i] == pytest.approx(np.max(np.abs(L[:, i] - mid)) / half,
                                                       rel=1e-14)
        assert use.limit_time_per_actuator_s[i] == pytest.approx(
            np.trapezoid(status[:, i].astype(float), t), rel=1e-12)
    assert np.isnan(use.stroke_fraction[[1, 3]]).all()
    assert np.isnan(use.limit_time_per_actuator_s[[1, 3]]).all()
    union = np.trapezoid((status[:, 0] | status[:, 2]).astype(float), t)
    assert use.limit_time_s == pytest.approx(union, rel=1e-12) and use.limit_time_s > 0.1
    assert np.isnan(use.velocity_fraction[0])
    np.testing.assert_allclose(use.velocity_fraction[1:], np.max(np.abs(V[:, 1:]), axis=0) / vmax,
                               rtol=1e-14)


@pytest.mark.parametrize(
    "table, words",
    [
        ({"mode": "soft"}, r"mode: expected one of constraint, penalty, off, got \"soft\""),
        ({"max_stroke_fraction": 1.5}, r"max_stroke_fraction: expected a number in \(0, 1\], "
                                       r"got 1.5"),
        ({"max_stroke_fraction": 0}, r"max_stroke_fraction: expected a number in \(0, 1\]"),
        ({"max_stroke_fraction": "0.9"}, r"max_stroke_fraction: expected a number in"),
        ({"max_velocity_fraction": -1.0}, r"max_velocity_fraction: expected a number > 0"),
        ({"weight": -2.0}, r"weight: expected a number >= 0"),
        ({"weight": True}, r"weight: expected a number >= 0 \(penalty mode\), got true"),
        ({"pose_limits": {"q": 0.1}}, r"pose_limits: unknown DoF\(s\) q"),
        ({"pose_limits": {"x": -0.1}}, r"pose_limits: x must be > 0"),
        ({"pose_limits": {"x": [0.1, 0.2]}}, r"pose_limits: x must be > 0 \(or \[lower < 0"),
        ({"pose_limits": 0.3}, r"pose_limits: must be a table"),
        ({"max_stroke": 0.9}, r"max_stroke: unknown key \(known: mode, "),
    ],
)
def test_bad_workspace_values_are_one_line_config_errors(table, words):
    # the spec is the config's [workspace] table (WorkspaceSpec.from_dict is gone): built
    # in Python, a bad value is one line naming the key
    with pytest.raises(ConfigError, match=r"^\[workspace\] " + words) as info:
        WorkspaceSpec(**table)
    assert "\n" not in str(info.value)


def test_the_spec_and_a_setup_carrying_it_are_picklable_and_hashable(fmus, trace_path):
    spec = WorkspaceSpec(**{"mode": "penalty", "weight": 2.0,
                            "pose_limits": {"y": [-0.24, 0.26], "x": 0.25}})
    assert spec.pose_limits == (("x", (-0.25, 0.25)), ("y", (-0.24, 0.26)))
    setup = EvaluationSetup(fmus["washout"], fmus["hexapod"], trace_path, workspace=spec)
    again = pickle.loads(pickle.dumps(setup))
    assert again == setup and hash(again) == hash(setup) and again.workspace.weight == 2.0
    assert EvaluationSetup(fmus["washout"], fmus["hexapod"], trace_path).workspace == \
        WorkspaceSpec(mode="constraint", max_stroke_fraction=0.9, max_velocity_fraction=1.0)


def test_a_rule_with_nothing_to_measure_is_refused_unless_off(fmus, tmp_path):
    """The vendor stand-in without its actuator tables and its flag offers the workspace
    rule nothing: refused in one line naming the keys; with [limits], with [workspace]
    pose_limits, or with mode = "off", not. Our hexapod's legs always suffice."""
    bare = _vendor_mapping(tmp_path, actuators=False, flag=False)
    with pytest.raises(ConfigError) as exc:
        require_checkable_rule(WorkspaceSpec(), fmus["vendor"], bare, "tune.toml")
    message = str(exc.value)
    assert "\n" not in message and message.startswith(
        "tune.toml: [workspace] mode = 'constraint' cannot be checked on VendorLikeHexapod.fmu")
    assert f"add [outputs] limit_flag or [limits] to {bare}" in message
    with pytest.raises(ConfigError, match="mode = 'penalty'"):
        require_checkable_rule(WorkspaceSpec(mode="penalty"), fmus["vendor"], bare, "t")
    require_checkable_rule(WorkspaceSpec(mode="off"), fmus["vendor"], bare, "t")
    require_checkable_rule(WorkspaceSpec(pose_limits={"z": 0.1}), fmus["vendor"], bare, "t")
    limited = _vendor_mapping(tmp_path, actuators=False, flag=False, limits="[limits]\nz = 0.1\n")
    require_checkable_rule(WorkspaceSpec(), fmus["vendor"], limited, "t")
    flagged = _vendor_mapping(tmp_path, actuators=False, flag=True)
    assert rule_sources(WorkspaceSpec(), fmus["vendor"], flagged).limit_flag == \
        "motion_limit_active"
    ours = rule_sources(WorkspaceSpec(), fmus["hexapod"], None)
    assert ours.checkable and ours.lengths and not ours.limit_flag and not ours.pose_limits
