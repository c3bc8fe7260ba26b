"""``inspect --template`` (a mapping skeleton for a vendor FMU) and ``inspect`` of a washout."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fmpy import read_model_description
from test_cli import error_line

from mcatune.builder import build_fmu, ensure_fmu
from mcatune.cli import main
from mcatune.conventions import POSE, G
from mcatune.evaluation.cues import FalseCueSpec
from mcatune.evaluation.evaluate import EvaluationSetup, Evaluator
from mcatune.fmu.binding import bind_platform
from mcatune.fmu.checks import check_platform_fmu
from mcatune.fmu.inspection import inspect_platform
from mcatune.fmu.instance import FmuInstance
from mcatune.fmu.mapping import load_mapping, mapping_from_dict
from mcatune.fmu.template import (
    Entry,
    _limit_flag,
    _pose_limit_lines,
    mapping_template,
    words,
    write_mapping_template,
)
from mcatune.signals.traces import save_trace, trace_from_arrays
from mcatune.tuning.space import search_space_from_fmu

ROOT = Path(__file__).resolve().parents[1]


def test_words_split_names():
    assert words("leg3_len_mm") == ["leg", "len", "mm"]
    assert words("surgeSetpointMM") == ["surge", "setpoint", "mm"]
    assert words("XLimitMM") == ["x", "limit", "mm"]
    assert words("LIMIT_ACTIVE") == words("LimitActive") == ["limit", "active"]
    assert words("ActuatorTravelMax_mm") == ["actuator", "travel", "max", "mm"]


def test_vendor_skeleton_is_the_hand_written_mapping(tmp_path, capsys):
    """The stand-in vendor FMU's skeleton maps exactly what fmus/vendor_example.toml maps,
    including the heave sign its descriptions give ('positive down')."""
    vendor = ensure_fmu("MCAPlatforms.VendorLikeHexapod")
    out = tmp_path / "vendor.toml"
    assert main(["inspect", str(vendor), "--template", "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    text = out.read_text()
    assert "CHECK sign: its description says 'down'" in text
    got = load_mapping(out)
    want = load_mapping(ROOT / "fmus" / "vendor_example.toml")
    assert got.inputs == want.inputs
    assert got.outputs == {k: v for k, v in want.outputs.items() if k in got.outputs}
    assert set(want.outputs) - set(got.outputs) <= {"limit_flag"}  # optional, not a pose
    assert got.actuators == want.actuators and got.n_actuators == want.n_actuators == 6
    assert got.dofs == want.dofs
    assert check_platform_fmu(vendor, got) == []
    assert got.fmu.resolve() == vendor.resolve()


def test_contract_names_give_axis_checks_and_a_missing_dof_a_comment():
    """Our 3-DoF rig uses bare x/y/z (the contract's, but a vendor's could be swapped):
    every bare match carries a CHECK axis comment."""
    rig = ensure_fmu("MCAPlatforms.Rig3DOF")
    text = mapping_template(rig)
    line = next(s for s in text.splitlines() if s.startswith("cmd_x ="))
    assert 'name = "cmd_x"' in line or '"cmd_x"' in line
    assert "CHECK axis: matched by a bare 'x'" in line
    assert 'l = { name = "l_{i}"' in text or 'l = "l_{i}"' in text
    assert "actuators = 3" in text


def test_template_refuses_an_existing_file(tmp_path, capsys):
    vendor = ensure_fmu("MCAPlatforms.VendorLikeHexapod")
    out = tmp_path / "m.toml"
    out.write_text("# mine\n")
    assert main(["inspect", str(vendor), "--template", "--out", str(out)]) == 2
    assert "exists" in error_line(capsys)
    assert out.read_text() == "# mine\n"
    assert main(["inspect", str(vendor), "--template", "--out", str(out), "--force"]) == 0
    assert "[inputs]" in out.read_text()
    capsys.readouterr()
    assert main(["inspect", str(vendor), "--out", str(out)]) == 2
    assert "--out needs --template" in error_line(capsys)


def test_inspect_of_a_washout_lists_its_tunable_parameters(capsys):
    washout = ensure_fmu("MCATune.ClassicalWashout")
    assert main(["inspect", str(washout)]) == 0
    out = capsys.readouterr().out
    assert "This is a washout" in out and "does NOT fulfil" not in out
    names = search_space_from_fmu(washout).names
    assert f"tunable parameters ({len(names)})" in out
    listed = [line.split()[0] for line in out.splitlines() if line.startswith("    ")
              and not line.strip().startswith("name")]
    assert listed == list(names)


# ------------------------------------------------------------------ limits in the skeleton


@dataclass
class _Var:
    """A model variable as fmpy reads it (name, unit, start, description)."""

    name: str
    unit: str | None
    start: Any = None
    description: str = ""
    type: str = "Real"


class FakeVariables:
    """Hand-made variables for the name rules alone (the built FMUs test the rest)."""

    def __init__(self, outputs: list[tuple], params: list[tuple]) -> None:
        self.outputs = [_Var(n, u, None, d) for n, u, d in outputs]
        self.params = [_Var(n, u, s, d) for n, u, s, d in params]


@pytest.fixture(scope="module")
def onboarding(tmp_path_factory) -> dict[str, Path]:
    """The vendor-like platforms of tests/modelica/OnboardingTests, built by the project's
    exporter: names, units and descriptions unlike MCAPlatforms.VendorLikeHexapod's."""
    folder = tmp_path_factory.mktemp("onboarding")
    return {m: build_fmu(f"OnboardingTests.{m}", ROOT / "tests" / "modelica", folder)
            for m in ("CamelPoseHexapod", "SnakeJackRig")}


def _starts(fmu: Path) -> dict[str, float]:
    """Parameter start values from the model description, read by fmpy (not mcatune)."""
    return {v.name: float(v.start) for v in read_model_description(str(fmu)).modelVariables
            if v.causality == "parameter"}


def test_the_bundled_vendor_skeleton_proposes_its_limit_flag():
    vendor = ensure_fmu("MCAPlatforms.VendorLikeHexapod")
    text = mapping_template(vendor)
    got = mapping_from_dict(tomllib.loads(text))
    want = load_mapping(ROOT / "fmus" / "vendor_example.toml")
    assert got.outputs["limit_flag"] == want.outputs["limit_flag"]  # motion_limit_active
    assert "#   limit flag: motion_limit_active" in text
    # its stroke ends come from the FMU's own l_min/l_max: no actuator_min_m proposed
    assert "actuator_min_m" not in text and got.actuator_range_m is None


@pytest.mark.slow
def test_a_pose_space_skeleton_proposes_the_flag_and_every_pose_limit(onboarding, tmp_path):
    """CamelPoseHexapod (LimitActive, SurgeLimit_mm.. RollLimit_deg..) has no actuator
    outputs: without its flag and limits a tune would be refused. The skeleton maps both;
    bound to the FMU, the limits are the parameters' values in m and rad."""
    fmu = onboarding["CamelPoseHexapod"]
    out = tmp_path / "camel.toml"
    write_mapping_template(fmu, out)
    text = out.read_text()
    mapping = load_mapping(out)
    assert mapping.outputs["limit_flag"].name == "LimitActive"
    assert {d: v.name for d, v in mapping.pose_limits.items()} == {
        "x": "SwayLimit_mm", "y": "SurgeLimit_mm", "z": "HeaveLimit_mm",
        "roll": "RollLimit_deg", "pitch": "PitchLimit_deg", "yaw": "YawLimit_deg"}
    assert check_platform_fmu(fmu, mapping) == []
    p = _starts(fmu)
    with FmuInstance(fmu) as instance:
        limits = dict(bind_platform(instance, mapping).pose_limits)
    expected = {"x": p["SwayLimit_mm"] / 1000, "y": p["SurgeLimit_mm"] / 1000,
                "z": p["HeaveLimit_mm"] / 1000, "roll": math.radians(p["RollLimit_deg"]),
                "pitch": math.radians(p["PitchLimit_deg"]),
                "yaw": math.radians(p["YawLimit_deg"])}
    assert limits == {d: pytest.approx((-a, a), rel=1e-12) for d, a in expected.items()}
    assert "Workspace rule uses:" in text and "nothing" not in text.split("[platform]")[1]


@pytest.mark.slow
def test_an_actuator_skeleton_proposes_the_range_from_travel_and_stroke_parameters(
        onboarding, tmp_path):
    """SnakeJackRig's jack lengths (mm) have a range only in jack_len_min (m, "minimum
    actuator travel") and ActuatorTravelMax_mm ("maximum actuator stroke"), and a
    stroke_exceeded flag: all three proposed, the range in m."""
    fmu = onboarding["SnakeJackRig"]
    out = tmp_path / "snake.toml"
    write_mapping_template(fmu, out)
    mapping = load_mapping(out)
    p = _starts(fmu)
    assert mapping.actuator_range_m == pytest.approx(
        (p["jack_len_min"], p["ActuatorTravelMax_mm"] / 1000), rel=1e-12)
    assert mapping.outputs["limit_flag"].name == "stroke_exceeded"
    assert mapping.actuators["l"].name == "Jack{i}Length" and mapping.n_actuators == 3
    assert mapping.dofs == ("z", "roll", "pitch") and not mapping.pose_limits
    assert check_platform_fmu(fmu, mapping) == []
    text, problems = inspect_platform(fmu, mapping)
    assert problems == [], text
    assert "range 0.55..0.85 m ([platform] actuator_min_m/actuator_max_m)" in text


def test_limit_words_in_any_naming_style():
    """Names split in any style; a unit of a quantity is no flag; a parameter that names an
    actuator is not a pose limit; lower and upper parameters give numbers."""
    fake = FakeVariables(
        outputs=[("surge_fb", "m", ""), ("LimitActive", None, ""),
                 ("maxStrokeMM", "mm", "maximum actuator stroke")],
        params=[("ActuatorTravelMax_mm", "mm", 900.0, ""),
                ("surge_min_m", "m", -0.2, "surge travel, lower"),
                ("surgeMaxM", "m", 0.3, "surge travel, upper"),
                ("leg_heave_limit", "m", 0.1, "")])
    assert [e.fmu_name for e in [_limit_flag(fake.outputs, set())]] == ["LimitActive"]
    lines = _pose_limit_lines(fake.params, ["y", "z"], {"y": Entry("y", "surge_fb"),
                                                       "z": Entry("z", "heave")}, {})
    assert len(lines) == 1 and lines[0].startswith("y = [-0.2, 0.3]")
    flipped = _pose_limit_lines(fake.params, ["y"], {"y": Entry("y", "s", scale=-1.0)}, {})
    assert flipped[0].startswith("y = [-0.3, 0.2]")  # the vendor's upper is the contract's -


@pytest.mark.slow
def test_the_template_alone_gives_a_tune_whose_workspace_rule_is_active(onboarding,
                                                                        tmp_path, capsys):
    """Onboarding CamelPoseHexapod with nothing but its skeleton: the tune is not refused
    and the workspace rule measures it (the defaults on a hard trace pin the pose at its
    limits: infeasible); the same skeleton without its flag and limits is refused in one
    line that names the keys, and no run folder is made."""
    fmu = onboarding["CamelPoseHexapod"]
    mapping = tmp_path / "camel.toml"
    write_mapping_template(fmu, mapping)
    trace = tmp_path / "hard.csv"
    t = np.arange(801) * 0.01
    motion = np.zeros((len(t), 6))
    motion[:, 1] = 4.0 * np.clip(t, 0, 1) * np.sin(0.6 * t)  # long, hard braking and accel
    motion[:, 2] = G
    save_trace(trace_from_arrays(t, motion, "hard"), trace)
    setup = EvaluationSetup(ensure_fmu("MCATune.ClassicalWashout"), fmu, trace,
                            platform_mapping=mapping, false_cues=FalseCueSpec(mode="off"))
    with Evaluator(setup) as ev:
        res = ev.evaluate({})
    use = res.workspace_use
    assert use.measured and not use.feasible
    y_limit = _starts(fmu)["SurgeLimit_mm"] / 1000
    q_y = res.actual_pose[:, POSE.index("y")]
    assert use.pose_fraction["y"] == pytest.approx(np.abs(q_y).max() / y_limit, rel=1e-9)
    assert use.limit_flag_time_s > 0 and res.fitness > 1e6
    # without the proposals: refused before any folder, one line naming the keys
    bare = tmp_path / "bare.toml"
    bare.write_text("\n".join(line for line in mapping.read_text().split("[limits]")[0]
                              .splitlines() if not line.startswith("limit_flag")) + "\n")
    config = tmp_path / "tune.toml"
    config.write_text(f'[run]\nname = "camel"\noutput_dir = "{tmp_path / "runs"}"\n'
                      f'[trace]\npath = "{trace}"\n[washout]\nfmu = "MCATune.ClassicalWashout"\n'
                      f'[platform]\nfmu = "{fmu}"\nmapping = "{bare}"\n'
                      '[search]\nfree = ["ta_scale_y"]\n[optimizer]\nnames = ["montecarlo"]\n'
                      "max_evaluations = 2\n[execution]\nkind = \"serial\"\n")
    assert main(["tune", str(config)]) != 0
    line = error_line(capsys)
    assert "cannot be checked on CamelPoseHexapod.fmu" in line and str(config) in line
    for key in ("[outputs] limit_flag", "[limits]", "[workspace] pose_limits",
                '[workspace] mode = "off"'):
        assert key in line
    assert not (tmp_path / "runs").exists()
    # said so, it tunes on fidelity alone
    config.write_text(config.read_text() + '[workspace]\nmode = "off"\n')
    assert main(["tune", str(config), "--no-report"]) == 0
    assert (tmp_path / "runs" / "camel").is_dir()


@pytest.mark.slow
def test_a_unit_given_by_a_declared_type_as_other_tools_do(onboarding, tmp_path):
    """Other Modelica tools give a variable's unit through its declaredType (a SimpleType of
    TypeDefinitions): the skeleton reads it there, for a limit as for an entry. A Boolean
    limit flag (the binding reads Real outputs only) is named in a CHECK, not mapped."""
    import re
    import zipfile

    src = onboarding["CamelPoseHexapod"]
    dst = tmp_path / "CamelPoseHexapod.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                text = data.decode().replace(
                    "  <LogCategories>", '  <TypeDefinitions>\n    <SimpleType name="Length_mm">'
                    '<Real unit="mm"/></SimpleType>\n  </TypeDefinitions>\n  <LogCategories>', 1)
                for name in ("SurgeLimit_mm", "SurgeCmd"):
                    text, n = re.subn(rf'(name="{name}".*?<Real )unit="mm"',
                                      r'\1declaredType="Length_mm"', text, count=1, flags=re.S)
                    assert n == 1
                text, n = re.subn(r'(name="LimitActive".*?)variability="continuous">\s*'
                                  r"<Real\s*/>", r'\1variability="discrete"><Boolean/>', text,
                                  count=1, flags=re.S)
                assert n == 1
                data = text.encode()
            zout.writestr(item, data)
    md = read_model_description(str(dst))
    surge = next(v for v in md.modelVariables if v.name == "SurgeLimit_mm")
    assert surge.unit is None and surge.declaredType.unit == "mm"  # as fmpy reads it
    text = mapping_template(dst)
    mapping = mapping_from_dict(tomllib.loads(text))
    assert "limit_flag" not in mapping.outputs  # a Boolean flag cannot be read: said so
    assert "CHECK: LimitActive (Boolean) says limit but is not Real" in text
    assert mapping.pose_limits["y"].name == "SurgeLimit_mm"
    assert mapping.pose_limits["y"].scale == 1000.0 and mapping.inputs["cmd_y"].scale == 1000.0
    # the contract check reads the declared type's unit as well: the skeleton's mapping
    # passes it, and a mapping that takes the mm input for metres is refused, named
    assert not [p for p in check_platform_fmu(dst, mapping) if "SurgeCmd" in p]
    wrong = tomllib.loads(text)
    wrong["inputs"]["cmd_y"] = {"name": "SurgeCmd", "scale": 1.0}
    problems = check_platform_fmu(dst, mapping_from_dict(wrong))
    assert any("SurgeCmd" in p and "mm" in p for p in problems), problems
