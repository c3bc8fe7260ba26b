"""The platform contract: mapping TOML, FMU checks, inspect, and a vendor-like FMU driven
through its mapping."""

from __future__ import annotations

import math
import re
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from mcatune.builder import ensure_fmu
from mcatune.cli import main
from mcatune.errors import ConfigError, FmuError
from mcatune.fmu.binding import bind_platform
from mcatune.fmu.checks import check_platform_fmu, require_platform_fmu
from mcatune.fmu.inspection import inspect_fmu
from mcatune.fmu.instance import FmuInstance
from mcatune.fmu.mapping import (
    CONTRACT_INPUTS,
    CONTRACT_OUTPUTS,
    OUR_PLATFORMS,
    MappedVariable,
    identity_mapping,
    load_mapping,
    mapping_from_dict,
)

VENDOR_TOML = Path(__file__).resolve().parents[1] / "fmus" / "vendor_example.toml"


@pytest.fixture(scope="module")
def hexapod_fmu() -> Path:
    return ensure_fmu("MCAPlatforms.Hexapod6DOF")


@pytest.fixture(scope="module")
def rig_fmu() -> Path:
    return ensure_fmu("MCAPlatforms.Rig3DOF")


@pytest.fixture(scope="module")
def vendor_fmu() -> Path:
    return ensure_fmu("MCAPlatforms.VendorLikeHexapod")


@pytest.fixture(scope="module")
def vendor_mapping():
    return load_mapping(VENDOR_TOML)


def doctored(fmu: Path, tmp_path: Path, replace: tuple[str, str] | None = None,
             drop_prefix: str | None = None) -> Path:
    """A copy of ``fmu`` with a regular-expression replacement in modelDescription.xml
    and/or without the files under ``drop_prefix``."""
    out = tmp_path / fmu.name
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            if drop_prefix and item.filename.startswith(drop_prefix):
                continue
            data = src.read(item.filename)
            if replace and item.filename == "modelDescription.xml":
                text, n = re.subn(replace[0], replace[1], data.decode(), flags=re.S)
                assert n > 0, replace[0]
                data = text.encode()
            dst.writestr(item, data)
    return out


# ------------------------------------------------------------------ the mapping file


def test_vendor_mapping_names_scales_and_signs(vendor_mapping):
    m = vendor_mapping
    assert m.n_actuators == 6 and m.dofs == CONTRACT_OUTPUTS and not m.missing_dofs
    assert m.fmu == VENDOR_TOML.parent / "VendorLikeHexapod.fmu"
    assert m.input("cmd_x").name == "sway_sp_mm"  # contract X is sway
    assert m.input("cmd_y").name == "surge_sp_mm"
    assert m.input("cmd_z").to_fmu(0.01) == pytest.approx(-10.0)  # heave positive down
    assert m.input("cmd_roll").to_fmu(math.pi / 2) == pytest.approx(90.0)
    assert m.output("pitch").from_fmu(-45.0) == pytest.approx(-math.pi / 4)
    leg = m.output("l_3")
    assert (leg.name, leg.scale) == ("leg3_len_mm", 1000.0)
    assert m.actuator("limit_time", 6).name == "leg6_endstop_s"
    assert [n for n, _ in m.mapped_outputs()][-1] == "limit_time_6"
    with pytest.raises(FmuError, match="out of range"):
        m.actuator("l", 7)
    with pytest.raises(FmuError, match="unknown contract output"):
        m.output("leg_1")


def test_mapped_variable_round_trip_with_offset():
    var = MappedVariable("h_abs_mm", scale=1000.0, offset=1200.0)
    values = np.array([-0.2, 0.0, 0.15])
    assert np.allclose(var.to_fmu(values), [1000.0, 1200.0, 1350.0])
    assert np.allclose(var.from_fmu(var.to_fmu(values)), values)


@pytest.mark.parametrize(
    "data, words",
    [
        ({"inputs": {"cmd_surge": "a"}}, ["[inputs] cmd_surge: unknown contract input"]),
        ({"outputs": {"x": {"scale": 2.0}}}, ["[outputs] x: the table needs 'name'"]),
        ({"outputs": {"x": {"name": "a", "unit": "deg"}}},
         ["[outputs] x.unit: expected a unit of m (m, cm, mm), got \"deg\""]),
        ({"outputs": {"x": {"name": "a", "scale": 0}}}, ["x.scale", "other than 0", "got 0"]),
        ({"outputs": {"x": {"name": "a", "scale": "1e3"}}}, ["x.scale", "finite number",
                                                             'got "1e3"']),
        ({"outputs": {"x": {"name": "a", "offset": math.inf}}}, ["x.offset", "finite number",
                                                                 "got Infinity"]),
        ({"outputs": {"x": {"name": "a", "scale": 2.0, "unit": "mm"}}},
         ["[outputs] x: expected 'scale' or 'unit', not both"]),
        ({"outputs": 5}, ["[outputs]: expected a table", "got 5"]),
        ({"platform": {"actuators": 6}, "actuators": {"l": "leg_len"}},
         ["[actuators] l", "{i}", 'got "leg_len"']),
        ({"actuators": {"l": "leg{i}"}}, ["[platform] actuators", "got 0"]),
        ({"platform": {"dofs": ["z"]}, "outputs": {"z": "h"}},
         ["[inputs] cmd_z: missing", "produces z"]),
        ({"platform": {"dofs": ["z"]}, "inputs": {"cmd_z": "h"}},
         ["[outputs] z: missing", "produces z"]),
        ({"platform": {"dofs": ["heave"]}}, ["[platform] dofs", "unknown DoF", "heave"]),
        ({"platform": {"dofs": "z"}}, ["[platform] dofs", 'got "z"']),
        ({"platform": {"actuators": True}}, ["[platform] actuators", "integer", "got true"]),
        ({"platform": {"fmu": 3}}, ["[platform] fmu", "got 3"]),
        ({"platform": {"actuator_min_m": 1.2, "actuator_max_m": 0.9}},
         ["actuator_min_m and actuator_max_m", "min < max", "got 1.2 and 0.9"]),
        ({"platform": {"actuator_min_m": 1.2}}, ["actuator_max_m", "got 1.2 and null"]),
        ({"platfrom": {}}, ["[platfrom]: unknown section"]),
        ({"limits": {"surge": 0.3}}, ["[limits] surge: unknown contract DoF"]),
        ({"limits": {"x": -0.3}}, ["[limits] x: expected a number > 0", "got -0.3"]),
        ({"limits": {"x": [0.1, 0.3]}}, ["[limits] x", "enclose neutral", "got [0.1, 0.3]"]),
        ({"limits": {"x": [-0.1, 0.1, 0.3]}}, ["[limits] x", "got [-0.1, 0.1, 0.3]"]),
        ({"limits": {"x": {"name": "a"}}}, ["[limits] x", "needs 'parameter'"]),
        ({"limits": {"x": {"parameter": "a", "name": "a"}}}, ["[limits] x.name: unknown key"]),
        ({"limits": {"roll": {"parameter": "r", "unit": "mm"}}},
         ["[limits] roll.unit", 'got "mm"']),
        ({"platform": {"dofs": ["z"]}, "inputs": {"cmd_z": "h"}, "outputs": {"z": "H"},
          "limits": {"x": 0.3}}, ["[limits] x", "does not produce x"]),
        ({"platform": {"actuator_max_velocity_m_s": 0}}, ["actuator_max_velocity_m_s", "> 0"]),
        ({"platform": {"actuator_limit_margin_m": -1e-3}}, ["actuator_limit_margin_m", ">= 0"]),
        ({"outputs": {"limit_flags": "f"}}, ["[outputs] limit_flags", "known:", "limit_flag"]),
    ],
)
def test_bad_mapping_names_the_file_and_the_variable(data, words):
    """Every form the schema and the contract's meaning refuse: one ConfigError line
    naming the file, the table and the key."""
    with pytest.raises(ConfigError) as err:
        mapping_from_dict(data, source="bad.toml")
    message = str(err.value)
    assert message.startswith("bad.toml: [") and "\n" not in message, message
    for word in words:
        assert word in message, message


def test_load_mapping_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_mapping(tmp_path / "none.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[inputs\ncmd_x = 'a'\n")
    with pytest.raises(ConfigError, match="broken.toml: not valid TOML"):
        load_mapping(broken)


def test_a_missing_or_broken_mapping_file_is_one_line_through_inspect(tmp_path, capsys,
                                                                      any_platform_fmu):
    broken = tmp_path / "broken.toml"
    broken.write_text("[inputs\ncmd_x = 'a'\n")
    for path, words in ((tmp_path / "none.toml", "none.toml: mapping file not found"),
                        (broken, "broken.toml: not valid TOML: ")):
        assert main(["inspect", str(any_platform_fmu), "--mapping", str(path)]) == 2
        out = capsys.readouterr()
        assert out.out == "" and out.err.startswith(f"mcatune: error: {path.parent}/")
        assert words in out.err and out.err.count("\n") == 1


VENDOR_TEXT = VENDOR_TOML.read_text()
PLATFORM_KEYS = ("name, fmu, actuators, dofs, actuator_min_m, actuator_max_m, "
                 "actuator_max_velocity_m_s, actuator_limit_margin_m")
BAD_FILES = {
    # error class: (replace this, by that (or append it when None), the message after "file: ")
    "wrong type": ("actuators = 6", 'actuators = "six"',
                   '[platform] actuators: expected an integer >= 0 (0: no actuator outputs), '
                   'got "six"'),
    "wrong type in an entry": ("scale = -1000.0 }  # vendor", 'scale = "-1000" }  # vendor',
                               '[inputs] cmd_z.scale: expected a finite number other than 0 '
                               '(FMU value per contract unit), got "-1000"'),
    "unknown key": ("actuators = 6", "actuators = 6\ncolour = 'red'",
                    f"[platform] colour: unknown key (known: {PLATFORM_KEYS})"),
    "unknown key in an entry": ('x = { name = "sway_fb_mm", unit = "mm" }',
                                'x = { name = "sway_fb_mm", unit = "mm", gain = 2.0 }',
                                "[outputs] x.gain: unknown key (known: name, scale, unit, "
                                "offset)"),
    "unknown contract name": ('cmd_x = { name', 'cmd_sway = { name',
                              "[inputs] cmd_sway: unknown contract input (known: cmd_x, cmd_y, "
                              "cmd_z, cmd_roll, cmd_pitch, cmd_yaw)"),
    "unknown section": (None, "[servo]\nw = 40.0\n",
                        "[servo]: unknown section (known: [platform], [inputs], [outputs], "
                        "[limits], [actuators])"),
    "scale 0": ("scale = -1000.0 }  # vendor", "scale = 0.0 }  # vendor",
                "[inputs] cmd_z.scale: expected a number other than 0 (FMU value = contract "
                "value * scale + offset), got 0.0"),
    "scale NaN": ("scale = -1000.0 }  # vendor", "scale = nan }  # vendor",
                  "[inputs] cmd_z.scale: expected a finite number other than 0 (FMU value per "
                  "contract unit), got NaN"),
    "bad limit pair": (None, "[limits]\nx = [0.1, 0.3]\n",
                       "[limits] x: expected [lower, upper] that enclose neutral (lower < 0 < "
                       "upper), got [0.1, 0.3]"),
    "missing variable name": ('roll = { name = "roll_fb_deg", unit = "deg" }',
                              'roll = { unit = "deg" }',
                              "[outputs] roll: the table needs 'name' (the FMU's variable "
                              "name, a non-empty string)"),
    "unit of another quantity": ('cmd_roll = { name = "roll_sp_deg", unit = "deg" }',
                                 'cmd_roll = { name = "roll_sp_deg", unit = "mm" }',
                                 '[inputs] cmd_roll.unit: expected a unit of rad (rad, deg), '
                                 'got "mm"'),
    "pattern without {i}": ('limit_time = "leg{i}_endstop_s"', 'limit_time = "leg_endstop_s"',
                            '[actuators] limit_time: expected a variable name with {i} '
                            '(replaced by the actuator number 1..N), got "leg_endstop_s"'),
    "a produced DoF unmapped": ('cmd_yaw = { name = "yaw_sp_deg", unit = "deg" }', "",
                                "[inputs] cmd_yaw: missing (the platform produces yaw, "
                                "[platform] dofs)"),
}


@pytest.fixture(scope="module")
def any_platform_fmu() -> Path:
    return ensure_fmu("MCAPlatforms.VendorLikeHexapod")


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_a_bad_mapping_file_is_one_line_through_load_mapping_and_inspect(case, tmp_path,
                                                                         capsys,
                                                                         any_platform_fmu):
    """Each error class of the mapping TOML: load_mapping raises one ConfigError line
    naming the file, the table and the key, what was expected and what was given; `mcatune
    inspect FMU --mapping bad.toml` prints that line and exits 2."""
    old, new, expected = BAD_FILES[case]
    if old is None:
        text = VENDOR_TEXT + "\n" + new
    else:
        assert old in VENDOR_TEXT, old
        text = VENDOR_TEXT.replace(old, new, 1)
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_mapping(bad)
    assert str(err.value) == f"{bad}: {expected}"
    capsys.readouterr()
    assert main(["inspect", str(any_platform_fmu), "--mapping", str(bad)]) == 2
    out = capsys.readouterr()
    assert out.out == "" and out.err == f"mcatune: error: {bad}: {expected}\n"


def test_three_dof_mapping_without_the_dofs_it_cannot_produce():
    data = {
        "platform": {"actuators": 3, "dofs": ["z", "roll", "pitch"]},
        "inputs": {"cmd_z": "h", "cmd_roll": "r", "cmd_pitch": "p"},
        "outputs": {"z": "H", "roll": "R", "pitch": "P"},
    }
    m = mapping_from_dict(data, source="rig.toml")
    assert m.missing_dofs == ("x", "y", "yaw")
    assert m.input("cmd_x") is None and m.output("yaw") is None
    assert m.produces("roll") and not m.produces("x")


def test_limits_flag_and_pose_limits_in_a_mapping():
    data = {
        "platform": {"actuators": 0, "actuator_max_velocity_m_s": 0.5,
                     "actuator_limit_margin_m": 0.002},
        "inputs": {f"cmd_{d}": f"{d}_sp" for d in CONTRACT_OUTPUTS},
        "outputs": {**{d: f"{d}_fb" for d in CONTRACT_OUTPUTS},
                    "limit_flag": "motion_limit_active"},
        "limits": {"x": 0.259, "y": [-0.241, 0.259],
                   "roll": {"parameter": "roll_max_deg", "unit": "deg"}},
    }
    m = mapping_from_dict(data, source="acme.toml")
    assert m.actuator_velocity_limit_m_s == 0.5 and m.limit_margin_m == 0.002
    assert m.output("limit_flag").name == "motion_limit_active"
    assert [n for n, _ in m.mapped_outputs()] == [*CONTRACT_OUTPUTS, "limit_flag"]
    assert m.pose_limits["x"] == (-0.259, 0.259) and m.pose_limits["y"] == (-0.241, 0.259)
    roll = m.pose_limits["roll"]
    assert roll.name == "roll_max_deg" and roll.from_fmu(21.0) == pytest.approx(math.radians(21))
    assert list(m.pose_limits) == ["x", "y", "roll"]


# ------------------------------------------------------------------ FMU checks


def test_our_platforms_fulfil_the_contract_with_their_own_names(hexapod_fmu, rig_fmu):
    assert check_platform_fmu(hexapod_fmu) == []
    assert check_platform_fmu(rig_fmu) == []
    hexa, rig = identity_mapping(hexapod_fmu), identity_mapping(rig_fmu)
    assert hexa.dofs == CONTRACT_OUTPUTS and hexa.n_actuators == 6
    assert [n for n, _ in hexa.mapped_inputs()] == list(CONTRACT_INPUTS)
    assert set(hexa.actuators) == {"l", "v", "limit_time"}
    assert rig.n_actuators == OUR_PLATFORMS["Rig3DOF"].actuators == 3
    assert rig.missing_dofs == ("x", "y", "yaw")


def test_vendor_fmu_fulfils_the_contract_only_through_its_mapping(vendor_fmu, vendor_mapping,
                                                                  hexapod_fmu):
    assert check_platform_fmu(vendor_fmu, vendor_mapping) == []
    problems = check_platform_fmu(vendor_fmu)
    assert len(problems) == 1 and "give a mapping TOML" in problems[0]
    with pytest.raises(FmuError, match="does not fulfil"):
        require_platform_fmu(vendor_fmu)
    assert require_platform_fmu(vendor_fmu, vendor_mapping) is vendor_mapping
    # the vendor mapping on our hexapod: every input and output is missing, one message each
    problems = check_platform_fmu(hexapod_fmu, vendor_mapping)
    assert len(problems) == 6 + 6 + 1 + 3 * 6  # inputs, pose, limit flag, actuators
    assert all("no such variable" in p and "vendor_example.toml" in p for p in problems)
    assert any("'leg4_vel_mm_s'" in p for p in problems)


def test_the_binding_takes_the_mappings_limits_else_the_fmus_parameters(vendor_fmu):
    md = {v.name: v for v in read_model_description(str(vendor_fmu)).modelVariables}
    with FmuInstance(vendor_fmu) as inst:
        own = bind_platform(inst, VENDOR_TOML)
        data = tomllib.loads(VENDOR_TOML.read_text())
        data["platform"] |= {"actuator_min_m": 1.0, "actuator_max_m": 1.3,
                             "actuator_max_velocity_m_s": 0.5, "actuator_limit_margin_m": 0.0}
        data["limits"] = {"z": [-0.2, 0.18], "pitch": {"parameter": "gamma_base"}}
        given = bind_platform(inst, mapping_from_dict(data, source="given.toml"))
    assert own.actuator_velocity_limit_m_s == float(md["v_max"].start)
    assert own.limit_margin_m == float(md["limit_margin"].start) > 0
    lo, hi = own.actuator_range_m
    assert hi - lo == pytest.approx(float(md["stroke"].start), rel=1e-12)
    assert own.pose_limits == ()
    assert given.actuator_range_m == (1.0, 1.3)
    assert given.actuator_velocity_limit_m_s == 0.5 and given.limit_margin_m == 0.0
    gamma = float(md["gamma_base"].start)
    assert given.pose_limits == (("z", (-0.2, 0.18)), ("pitch", (-gamma, gamma)))


def test_a_pose_limit_parameter_the_fmu_lacks_is_a_problem(vendor_fmu, vendor_mapping):
    data = tomllib.loads(VENDOR_TOML.read_text())
    data["limits"] = {"roll": {"parameter": "roll_max_deg", "unit": "deg"},
                      "yaw": {"parameter": "sway_fb_mm"}}
    mapping = mapping_from_dict(data, source="limits.toml")
    problems = check_platform_fmu(vendor_fmu, mapping)
    assert len(problems) == 2
    assert "[limits] roll -> 'roll_max_deg': no such Real parameter" in problems[0]
    assert "[limits] yaw -> 'sway_fb_mm'" in problems[1]  # an output, not a parameter


def test_each_fmu_problem_is_one_clear_message(vendor_fmu, vendor_mapping, tmp_path):
    def problems(**kwargs):
        (tmp_path / "d").mkdir(exist_ok=True)
        for f in (tmp_path / "d").iterdir():
            f.unlink()
        return check_platform_fmu(doctored(vendor_fmu, tmp_path / "d", **kwargs),
                                  vendor_mapping)

    # a renamed variable
    found = problems(replace=('name="yaw_sp_deg"', 'name="yaw_setpoint"'))
    assert len(found) == 1 and "cmd_yaw -> 'yaw_sp_deg': no such variable" in found[0]
    # no linux64 binary
    found = problems(drop_prefix="binaries/linux64/")
    assert len(found) == 1 and "binaries/linux64/VendorLikeHexapod.so" in found[0]
    # an input declared as a parameter
    found = problems(replace=('description="roll setpoint" causality="input" '
                              'variability="continuous"',
                              'description="roll setpoint" causality="parameter" '
                              'variability="tunable"'))
    assert len(found) == 1 and "cmd_roll" in found[0] and "causality 'parameter'" in found[0]
    # the FMU declares mm but the mapping does not scale
    data = {"inputs": {**{n: {"name": v.name, "scale": v.scale}
                          for n, v in vendor_mapping.inputs.items()}},
            "outputs": {n: {"name": v.name, "scale": v.scale}
                        for n, v in vendor_mapping.outputs.items()}}
    data["outputs"]["x"] = {"name": "sway_fb_mm"}
    found = check_platform_fmu(vendor_fmu, mapping_from_dict(data, source="units.toml"))
    assert len(found) == 1 and "unit is mm" in found[0] and "units.toml" in found[0]
    # a Model Exchange-only FMU
    found = problems(replace=(r"<CoSimulation modelIdentifier=(\S+).*?</CoSimulation>",
                              r"<ModelExchange modelIdentifier=\1/>"))
    assert len(found) == 1 and "no Co-Simulation interface" in found[0]


def test_not_an_fmu(tmp_path):
    assert "not found" in check_platform_fmu(tmp_path / "missing.fmu")[0]
    junk = tmp_path / "junk.fmu"
    junk.write_text("hello")
    assert check_platform_fmu(junk) == [f"{junk}: not an FMU (not a zip archive)"]


@pytest.mark.slow
def test_inspect_says_what_the_fmu_offers_and_whether_it_fulfils(rig_fmu, vendor_fmu,
                                                                  vendor_mapping):
    text = inspect_fmu(rig_fmu)
    assert "MCAPlatforms.Rig3DOF" in text and "linux64" in text
    assert "servo_w [rad/s] = " in text
    assert "not produced (held at 0): x y yaw" in text
    assert text.rstrip().endswith("fulfils the platform contract")
    text = inspect_fmu(vendor_fmu)
    assert "does NOT fulfil" in text and "surge_sp_mm [mm]" in text
    text = inspect_fmu(vendor_fmu, vendor_mapping)
    assert "cmd_z      -> heave_sp_mm x -1000" in text
    assert "limit_flag -> motion_limit_active" in text
    assert text.rstrip().endswith("fulfils the platform contract")


# ------------------------------------------------------------------ running through a mapping


def run_mapped(fmu: Path, mapping, cmd: np.ndarray, t_end: float, h: float = 0.01):
    """Drive an FMU with a contract command through ``mapping``; contract outputs at t_end."""
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="m")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    inputs = mapping.mapped_inputs()
    outputs = mapping.mapped_outputs()
    values = dict(zip(CONTRACT_INPUTS, cmd, strict=True))
    slave.setReal([vr[v.name] for _, v in inputs], [v.to_fmu(values[n]) for n, v in inputs])
    for k in range(int(round(t_end / h))):
        slave.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    raw = slave.getReal([vr[v.name] for _, v in outputs])
    slave.terminate()
    slave.freeInstance()
    return {n: v.from_fmu(x) for (n, v), x in zip(outputs, raw, strict=True)}


def test_vendor_fmu_through_its_mapping_matches_our_hexapod(vendor_fmu, vendor_mapping,
                                                           hexapod_fmu):
    """Same mechanics, other names, units and heave sign: through the mapping, every contract
    output agrees, mid-motion and at a stroke limit."""
    for cmd, t_end in (([0.05, -0.08, 0.06, 0.05, -0.07, 0.1], 0.15),
                       ([0.0, 0.0, 0.5, 0.0, 0.0, 0.0], 2.0)):
        ours = run_mapped(hexapod_fmu, identity_mapping(hexapod_fmu), np.array(cmd), t_end)
        theirs = run_mapped(vendor_fmu, vendor_mapping, np.array(cmd), t_end)
        assert set(ours) | {"limit_flag"} == set(theirs)  # the flag: the vendor's extra
        for name, value in ours.items():
            assert theirs[name] == pytest.approx(value, abs=1e-9), name
        assert theirs["limit_flag"] == (1.0 if ours["limit_time_1"] > 0 else 0.0)
    assert ours["z"] > 0.18 and ours["limit_time_1"] > 1.0  # heave up, at the stroke end


# ------------------------------------------------------------------ units the FMU defines


def test_unit_definitions_give_the_scale_and_the_dimension():
    """FMI 2.0: base-unit value = factor * value + offset. A foot (0.3048 m, exact) is
    3.28084 FMU units per metre; km/h (1/3.6 m/s) 3.6 per m/s; a degree defined with the
    rad exponent or dimensionless is an angle; a time is not a length."""
    from fmpy.model_description import BaseUnit, ModelDescription, Unit

    from mcatune.fmu.units import fmu_unit_scale, unit_definitions

    md = ModelDescription()
    md.unitDefinitions = [
        Unit("ft", BaseUnit(m=1, factor=0.3048)),
        Unit("km/h", BaseUnit(m=1, s=-1, factor=1 / 3.6)),
        Unit("deg", BaseUnit(rad=1, factor=math.pi / 180)),
        Unit("grad", BaseUnit(factor=math.pi / 200)),
        Unit("min", BaseUnit(s=1, factor=60.0)),
        Unit("mm"),  # named only: the fixed table interprets it
    ]
    units = unit_definitions(md)
    assert set(units) == {"ft", "km/h", "deg", "grad", "min"}
    assert units["km/h"].si == "m.s-1" and units["grad"].si == "1"
    assert fmu_unit_scale("ft", "m", units)[0] == pytest.approx(1 / 0.3048, rel=1e-15)
    assert fmu_unit_scale("km/h", "m/s", units)[0] == pytest.approx(3.6, rel=1e-15)
    assert fmu_unit_scale("deg", "rad", units)[0] == pytest.approx(180 / math.pi, rel=1e-15)
    assert fmu_unit_scale("grad", "rad", units)[0] == pytest.approx(200 / math.pi, rel=1e-15)
    assert fmu_unit_scale("min", "m", units) == ("the FMU defines its unit min as s "
                                                 "(1 min = 60 s), not a unit of m")
    assert fmu_unit_scale("mm", "m", units)[0] == 1000.0  # the table
    assert fmu_unit_scale("furlong", "m", units) is None and fmu_unit_scale("", "m", units) \
        is None


# -- the master loop's checks before C, and its errors -----------------------------------


def _blowup_fmu(tmp_path: Path) -> Path:
    """A 'platform' whose state leaves to infinity at t = pi/2 (y' = y^2 + 1, y(0) = 0:
    y = tan t); our FMI shell then refuses the step and logs why."""
    from mcatune.builder import build_fmu

    root = tmp_path / "lib"
    (root / "BlowupLib").mkdir(parents=True)
    (root / "BlowupLib" / "package.mo").write_text(
        "package BlowupLib\n"
        "  model Blowup\n"
        "    input Real cmd;\n"
        "    output Real y(start = 0, fixed = true);\n"
        "  equation\n"
        "    der(y) = y*y + 1 + 0*cmd;\n"
        "  end Blowup;\n"
        "end BlowupLib;\n")
    return build_fmu("BlowupLib.Blowup", root, tmp_path)


@pytest.fixture()
def washout_and_rig(rig_fmu):
    from mcatune.conventions import MOTION, POSE

    washout = FmuInstance(ensure_fmu("MCATune.ClassicalWashout"), "w")
    rig = FmuInstance(rig_fmu, "p")
    washout.reset_and_initialize({}, {"f_z": 9.80665}, 0.0)
    rig.reset_and_initialize({}, {}, 0.0)
    yield washout, rig, MOTION, POSE
    washout.close()
    rig.close()


def test_link_and_run_coupled_check_lengths_and_names_before_c(washout_and_rig):
    from mcatune.fmu.master import Link, run_coupled

    washout, rig, motion, pose = washout_and_rig
    with pytest.raises(FmuError, match=r"Link: 3 washout outputs \(z, roll, pitch\) but "
                                       r"platform_inputs 6"):
        Link(("z", "roll", "pitch"), tuple(f"cmd_{d}" for d in pose), (1.0,) * 3)
    with pytest.raises(FmuError, match="but scale 2, offset 1"):
        Link(("z", "roll", "pitch"), ("cmd_z", "cmd_roll", "cmd_pitch"), (1.0, 1.0), (0.0,))
    link = Link(("z", "roll", "pitch"), ("cmd_z", "cmd_roll", "cmd_pitch"), (1.0,) * 3)
    t = np.arange(11) * 0.01
    rest = np.tile([0, 0, 9.80665, 0, 0, 0], (11, 1))
    for engine in ("c", "python"):
        with pytest.raises(FmuError, match=r"ClassicalWashout.fmu: the trace is 11x5 but 11 "
                                           r"time points x 6 inputs"):
            run_coupled(washout, rig, t, rest[:, :5], motion, link, pose, ("z",), engine)
        with pytest.raises(FmuError, match="ClassicalWashout.fmu: the trace is 10x6"):
            run_coupled(washout, rig, t, rest[:10], motion, link, pose, ("z",), engine)
    bad = Link(("z", "f_x", "pitch"), ("cmd_z", "cmd_roll", "cmd_pitch"), (1.0,) * 3)
    with pytest.raises(FmuError, match="ClassicalWashout.fmu: linked output 'f_x' has "
                                       "causality 'input', not output"):
        run_coupled(washout, rig, t, rest, motion, bad, pose, ("z",))
    bad = Link(("z", "roll", "pitch"), ("cmd_z", "roll", "cmd_pitch"), (1.0,) * 3)
    with pytest.raises(FmuError, match="Rig3DOF.fmu: linked input 'roll' has causality "
                                       "'output', not input"):
        run_coupled(washout, rig, t, rest, motion, bad, pose, ("z",))
    with pytest.raises(FmuError, match="Rig3DOF.fmu: recorded variable 'heave' is not a "
                                       "variable"):
        run_coupled(washout, rig, t, rest, motion, link, pose, ("heave",))
    with pytest.raises(FmuError, match="uniform"):
        run_coupled(washout, rig, t ** 2, rest, motion, link, pose, ("z",))
    # the checked call itself runs, in both engines alike
    runs = []
    for engine in ("c", "python"):
        washout.reset_and_initialize({}, {"f_z": 9.80665}, 0.0)
        rig.reset_and_initialize({}, {}, 0.0)
        runs.append(run_coupled(washout, rig, t, rest, motion, link, pose, ("z",), engine))
    np.testing.assert_array_equal(runs[0].platform, runs[1].platform)


@pytest.mark.parametrize("engine", ["c", "python"])
def test_a_failing_fmu_is_named_with_the_time_and_its_logged_reason(tmp_path, engine):
    from mcatune.fmu.master import Link, run_coupled

    blowup = FmuInstance(_blowup_fmu(tmp_path), "blowup")
    washout = FmuInstance(ensure_fmu("MCATune.ClassicalWashout"), "w")
    try:
        washout.reset_and_initialize({}, {"f_z": 9.80665}, 0.0)
        blowup.reset_and_initialize({}, {"cmd": 0.0}, 0.0)
        t = np.arange(301) * 0.01
        trace = np.tile([0, 0, 9.80665, 0, 0, 0], (301, 1))
        with pytest.raises(FmuError) as exc:
            run_coupled(washout, blowup, t, trace, ("f_x", "f_y", "f_z", "w_x", "w_y", "w_z"),
                        Link(("x",), ("cmd",), (1.0,)), ("x",), ("y",), engine)
    finally:
        washout.close()
        blowup.close()
    msg = str(exc.value)
    assert "\n" not in msg
    m = re.match(r"(?:co-simulation failed in Blowup\.fmu|Blowup\.fmu: fmi2DoStep failed) "
                 r"at t = ([0-9.]+) s \((.*)\)$", msg)
    assert m, msg
    assert 1.4 < float(m.group(1)) < math.pi / 2  # tan t leaves the doubles before pi/2
    assert "non-finite" in m.group(2)  # the shell's own words


# -- the binding's encoding and driving (inspect's probe steps through it) ---------------


def test_the_binding_encodes_the_commanded_pose_in_the_vendors_terms(vendor_fmu, rig_fmu):
    """The vendor-like hexapod's own equations (MCAPlatforms.VendorLikeHexapod): sway and
    surge setpoints in mm, heave in mm positive down, angles in deg; a three-DoF mapping of
    the rig with a heave offset sends only z, roll, pitch."""
    pose = np.array([[0.01, -0.02, 0.03, 0.1, -0.2, 0.3], [0.0] * 6])
    deg = 180.0 / math.pi
    with FmuInstance(vendor_fmu) as inst:
        binding = bind_platform(inst, VENDOR_TOML)
        assert binding.input_names == ("sway_sp_mm", "surge_sp_mm", "heave_sp_mm",
                                       "roll_sp_deg", "pitch_sp_deg", "yaw_sp_deg")
        np.testing.assert_allclose(binding.encode(pose)[0],
                                   [10.0, -20.0, -30.0, 0.1 * deg, -0.2 * deg, 0.3 * deg],
                                   rtol=1e-15)
        assert binding.neutral_inputs == dict.fromkeys(binding.input_names, 0.0)
        with pytest.raises(FmuError, match=r"a commanded pose has 6 values .* shape \(2, 5\)"):
            binding.encode(pose[:, :5])
    data = {"platform": {"actuators": 3, "dofs": ["z", "roll", "pitch"]},
            "inputs": {"cmd_z": {"name": "cmd_z", "offset": 0.02}, "cmd_roll": "cmd_roll",
                       "cmd_pitch": "cmd_pitch"},
            "outputs": {"z": {"name": "z", "offset": 0.02}, "roll": "roll", "pitch": "pitch"}}
    with FmuInstance(rig_fmu) as inst:
        binding = bind_platform(inst, mapping_from_dict(data, source="rig3.toml"))
        np.testing.assert_allclose(binding.encode(pose), [[0.05, 0.1, -0.2], [0.02, 0, 0]],
                                   rtol=1e-15, atol=0)
        assert binding.neutral_inputs == {"cmd_z": 0.02, "cmd_roll": 0.0, "cmd_pitch": 0.0}


def test_driving_a_platform_alone_checks_the_grid_and_the_pose_before_any_step(rig_fmu):
    """PlatformBinding.drive: a commanded pose series of the wrong shape or a grid that is
    not uniform is one line before the FMU is touched; a right one runs, and a held heave
    step settles on the commanded value (the rig's servo: unit steady-state gain)."""
    t = np.arange(101) * 0.01
    with FmuInstance(rig_fmu) as inst:
        binding = bind_platform(inst)
        with pytest.raises(FmuError, match=r"Rig3DOF.fmu: the commanded poses are 101x3 but "
                                           r"101 time points x 6 DoFs"):
            binding.drive(inst, t, np.zeros((101, 3)))
        with pytest.raises(FmuError, match="uniform and increasing"):
            binding.drive(inst, t ** 2, np.zeros((101, 6)))
        calls = []
        pose = np.zeros((101, 6))
        pose[:, 2] = 0.01
        out = binding.drive(inst, t, pose, mark=lambda c, tk, inside: calls.append((c, inside)))
    assert calls[:2] == [("init", True), ("init", False)] and len(calls) == 2 + 2 * 100
    assert out.pose.shape == (101, 6) and out.length_m.shape == (101, 3)
    assert out.pose[-1, 2] == pytest.approx(0.01, rel=1e-4)
    np.testing.assert_array_equal(out.pose[:, [0, 1, 5]], 0.0)


CONTRACT_MODULES = ("units", "mapping", "checks", "binding", "probe", "inspection")
"""The platform contract's modules in mcatune/fmu, lowest first (docs/platform-mapping.md)."""


@pytest.mark.parametrize("k", range(len(CONTRACT_MODULES)))
def test_each_contract_module_imports_only_the_ones_below_it(k):
    """Importing one of the contract's modules loads none above it (a fresh interpreter):
    reading a mapping needs neither the co-simulation nor the probe, and the checks are
    below the binding, so the binding, the probe and inspect stay free of cycles."""
    import subprocess
    import sys

    above = [f"mcatune.fmu.{m}" for m in CONTRACT_MODULES[k + 1:]]
    if k < CONTRACT_MODULES.index("binding"):
        above.append("mcatune.fmu.master")  # and the C master loop comes with the binding
    code = (f"import sys, mcatune.fmu.{CONTRACT_MODULES[k]}\n"
            f"print(sorted(m for m in {above!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"
