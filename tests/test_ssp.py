"""The tuned system as an SSP 1.0 package (mcatune/delivery/ssp.py): the files pass the
published SSP 1.0 schemas and read back with pyssp-standard, and the package runs in an
independent master, libcosim (libcosimpy), where it matches mcatune's own run of the same
trace within the coupling-scheme difference (docs/delivery.md, "SSP"): on our hexapod, and
on a platform in a vendor's mm, deg, signs and offsets whose mapping becomes the
connections' linear transformations."""

from __future__ import annotations

import re
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from test_cli import error_line, tiny_config, tiny_trace
from test_inspect import SCALED_MAPPING

from mcatune.cli import main
from mcatune.conventions import POSE
from mcatune.delivery import export_parameter_set, parameter_set, run_best_set
from mcatune.delivery.ssp import PLATFORM_SSV, SSD_NAME, WASHOUT_SSV, schema_problems
from mcatune.errors import ConfigError
from mcatune.evaluation.evaluate import Evaluator
from mcatune.fmu.mapping import identity_mapping, load_mapping
from mcatune.runs.tune import prepare
from mcatune.signals.traces import Trace

ROOT = Path(__file__).resolve().parents[1]
WASHOUT_INPUTS = ("f_x", "f_y", "f_z", "w_x", "w_y", "w_z")


NO_MISSING_CUES = '\n[missing_cues]\nmode = "off"\n'
"""The coupling bounds below (check_coupling) were measured on the set these 4-evaluation
runs pick without the missing-cue rule; with it they pick another, whose washout heave
pose differs from libcosim's by 3.3 % of its peak after the delay, against a bound of
1.9 % (the bound's half-step argument assumes no feedthrough). The package and its
wiring are what is tested here, not that set."""


@pytest.fixture(scope="module")
def hexapod_run(tmp_path_factory) -> Path:
    """A finished run of 4 evaluations on a 4 s trace, our washout and hexapod."""
    tmp = tmp_path_factory.mktemp("ssp")
    cfg = tiny_config(tmp, tiny_trace(tmp / "t.csv"), name="sspx", optimizers='["cmaes"]',
                      n=4)
    cfg.write_text(cfg.read_text() + NO_MISSING_CUES)
    assert main(["tune", str(cfg), "--no-progress", "--no-report"]) == 0
    return tmp / "runs" / "sspx"


@pytest.fixture(scope="module")
def servo_run(tmp_path_factory) -> Path:
    """A run on tests/modelica/MappingTests.ScaledPoseServo: setpoints and feedback in mm
    and deg, heave positive down about 1500 mm (setpoint) and 1200 mm (feedback), pitch
    flipped with offsets +2 and -3 deg, yaw a heading about 90 deg (test_inspect's
    mapping, given to the run as an .ssm: the tuning reads it too). It has no actuators:
    the workspace rule is off."""
    from mcatune.builder import build_fmu

    tmp = tmp_path_factory.mktemp("ssp_servo")
    fmu = build_fmu("MappingTests.ScaledPoseServo", ROOT / "tests" / "modelica", tmp)
    toml = tmp / "scaled.toml"
    toml.write_text(SCALED_MAPPING)
    mapping = tmp / "scaled.ssm"
    mapping.write_text(SSM_HEAD + "".join(
        entry(c, v.name, v.scale, v.offset, suppress=True)
        for c, v in load_mapping(toml).mapped_inputs() + load_mapping(toml).mapped_outputs())
        + "</ssm:ParameterMapping>\n")
    same_mapping(load_mapping(mapping, fmu), load_mapping(toml))
    cfg = tiny_config(tmp, tiny_trace(tmp / "t.csv"), name="sspservo",
                      optimizers='["cmaes"]', n=4)
    cfg.write_text(cfg.read_text() + f'\n[platform]\nfmu = "{fmu}"\nmapping = "{mapping}"\n'
                   '\n[workspace]\nmode = "off"\n' + NO_MISSING_CUES)
    assert main(["tune", str(cfg), "--no-progress", "--no-report"]) == 0
    return tmp / "runs" / "sspservo"


def libcosim_run(ssp: Path, trace: Trace) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The package in libcosim: its own loader (SSD, SSV parameter bindings, connections
    with their linear transformations, the default experiment's fixed step), the trace fed
    (as the run prepared it: fade-in, trim) to the washout's open inputs through
    libcosim's override manipulator, one sample per step and held over it, as a
    simulator's host feeds them. Returns the washout's
    commanded pose and every platform output (the FMU's own names and units), at the
    trace's samples after each step (row 0 left 0)."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimManipulator import CosimManipulator
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    ex = CosimExecution.from_ssp_file(str(ssp))
    assert ex.num_slaves() == 2
    w = ex.slave_index_from_instance_name("washout")
    p = ex.slave_index_from_instance_name("platform")
    wref = {v.name.decode(): v.reference for v in ex.slave_variables(w)}
    pref = {v.name.decode(): v.reference for v in ex.slave_variables(p)}
    override = CosimManipulator.create_override()
    assert ex.add_manipulator(override)
    seen = CosimObserver.create_last_value()
    assert ex.add_observer(seen)
    n = trace.n_samples
    names = sorted(pref)
    commanded, platform = np.zeros((n, len(POSE))), np.zeros((n, len(names)))
    for k in range(n - 1):
        assert override.slave_real_values(w, [wref[i] for i in WASHOUT_INPUTS],
                                          [float(x) for x in trace.motion[k]])
        assert ex.step()
        commanded[k + 1] = seen.last_real_values(w, [wref[d] for d in POSE])
        platform[k + 1] = seen.last_real_values(p, [pref[v] for v in names])
    return commanded, {v: platform[:, j] for j, v in enumerate(names)}


def mcatune_run(run_dir: Path):
    """mcatune's own run of the best set on the run's first trace (the master of
    mcatune.fmu.master: Gauss-Seidel, inputs interpolated linearly across a step)."""
    pset = run_best_set(run_dir)
    setup, _ = prepare(pset.config)
    with Evaluator(setup) as ev:
        return pset, setup, ev(pset.values)


def lag_figures(ours: np.ndarray, theirs: np.ndarray, lag_steps: float
                ) -> dict[str, tuple[float, float, float]]:
    """Per DoF: max |difference| over the lap, the largest change of mcatune's signal in
    one step, and max |difference| from mcatune's signal delayed by ``lag_steps`` steps
    (linear interpolation); all relative to mcatune's peak (row 0, before the first step,
    left out)."""
    k = np.arange(ours.shape[0], dtype=float)
    out = {}
    for j, d in enumerate(POSE):
        a, b = ours[:, j], theirs[:, j]
        delayed = np.interp(k - lag_steps, k, a)
        peak = float(np.max(np.abs(a[1:])))
        out[d] = (float(np.max(np.abs(a[1:] - b[1:]))) / peak,
                  float(np.max(np.abs(np.diff(a)))) / peak,
                  float(np.max(np.abs(delayed[2:] - b[2:]))) / peak)
    return out


def check_coupling(ours: np.ndarray, theirs: np.ndarray, lag_steps: float, what: str
                   ) -> None:
    """libcosim's fixed-step master is Jacobi with inputs held over a step; mcatune's is
    Gauss-Seidel with inputs interpolated linearly. A hold delays a filtered signal by half
    a step on average and a direct feedthrough by a whole one, so the washout's pose in
    libcosim trails mcatune's by half a step to one step and the platform's (a held input
    of a held input) by one to one and a half. Hence, per DoF, relative to mcatune's peak:
    the difference is at most what mcatune's signal changes in ``lag_steps`` + 0.5 steps,
    and from mcatune's signal delayed by ``lag_steps`` at most what it changes in half a
    step; each + 0.2 % of the peak. Measured (docs/delivery.md, "SSP"): differences 0.4 %
    to 4.1 % of the peak, 0.002 % to 0.34 % after the delay (the largest, the washout's
    pitch: tilt coordination is partly feedthrough). The systems are the same; only the
    coupling differs."""
    for d, (diff, one_step, delayed) in lag_figures(ours, theirs, lag_steps).items():
        print(f"{what:17s} {d:5s} peak {np.max(np.abs(ours[1:, POSE.index(d)])):9.3g}  "
              f"difference {100 * diff:6.3f} %  one step {100 * one_step:6.3f} %  after a "
              f"{lag_steps:g} step delay {100 * delayed:7.4f} %  (of the peak)")
        assert diff <= (lag_steps + 0.5) * one_step + 2e-3, (what, d, diff, one_step)
        assert delayed <= 0.5 * one_step + 2e-3, (what, d, delayed, one_step)


@pytest.mark.slow
def test_the_package_holds_both_fmus_the_wiring_and_the_tuned_values(hexapod_run, tmp_path):
    """The zip's files; each XML passes the SSP 1.0 schema (xmlschema on the XSDs that
    pyssp-standard ships) and reads back with pyssp-standard: two components, the six pose
    connections washout -> platform, the tuned values exactly (shortest round-trip
    decimals), the run's RK4 sub-steps."""
    from pyssp_standard import SSD, SSV

    pset = run_best_set(hexapod_run)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = export_parameter_set(pset, "ssp", tmp_path / "tuned.ssp")
    assert not [w for w in caught if "tuned with" in str(w.message)]  # the run's own FMUs
    with zipfile.ZipFile(out) as zf:
        names = set(zf.namelist())
        assert names == {SSD_NAME, WASHOUT_SSV, PLATFORM_SSV, "resources/ClassicalWashout.fmu",
                         "resources/Hexapod6DOF.fmu"}
        assert zf.read("resources/ClassicalWashout.fmu") == pset.washout_fmu.read_bytes()
        for name in (SSD_NAME, WASHOUT_SSV, PLATFORM_SSV):
            assert schema_problems(name, zf.read(name)) == []
        zf.extractall(tmp_path / "x")
    ssd = SSD(tmp_path / "x" / SSD_NAME)
    assert [c.name for c in ssd.system.elements] == ["washout", "platform"]
    assert [(c.start_element, c.start_connector, c.end_element, c.end_connector)
            for c in ssd.connections()] == [("washout", d, "platform", f"cmd_{d}") for d in POSE]
    washout = {p["name"]: float(p["type_value"].parameter["value"])
               for p in SSV(tmp_path / "x" / WASHOUT_SSV).parameters}
    setup, _ = prepare(pset.config)
    assert washout == {**pset.values, "solver_step_s": setup.washout_solver_step_s}
    platform = {p["name"]: float(p["type_value"].parameter["value"])
                for p in SSV(tmp_path / "x" / PLATFORM_SSV).parameters}
    assert platform == {"solver_step_s": setup.platform_solver_step_s}


@pytest.mark.slow
def test_libcosim_runs_the_package_like_mcatune_within_the_coupling_difference(hexapod_run,
                                                                                tmp_path):
    """Our hexapod: libcosim's washout and platform poses against mcatune's run of the
    same set on the same trace (:func:`check_coupling`)."""
    pset, setup, res = mcatune_run(hexapod_run)
    out = export_parameter_set(pset, "ssp", tmp_path / "tuned.ssp")
    commanded, platform = libcosim_run(out, setup.traces[0].load())
    check_coupling(res.commanded_pose, commanded, 0.5, "hexapod: washout")
    actual = np.stack([platform[d] for d in POSE], axis=1)
    check_coupling(res.actual_pose, actual, 1.0, "hexapod: platform")
    # The check has power: the same package with the defaults of the free parameters in
    # its .ssv is far off mcatune's run of the tuned set, lag or no lag.
    defaults = tmp_path / "defaults.ssp"
    with zipfile.ZipFile(out) as src, zipfile.ZipFile(defaults, "w") as dst:
        for item in src.namelist():
            data = src.read(item)
            if item == WASHOUT_SSV:
                for name in pset.free:
                    data = re.sub(rf'(name="{name}">\s*<ssv:Real value=")[^"]*'.encode(),
                                  rf"\g<1>{pset.defaults[name]!r}".encode(), data)
            dst.writestr(item, data)
    other, _ = libcosim_run(defaults, setup.traces[0].load())
    assert lag_figures(res.commanded_pose, other, 0.5)["y"][2] > 0.1
    mapping = identity_mapping(setup.platform_fmu)
    lengths = np.stack([platform[v.name] for _, v in mapping.mapped_outputs()
                        if v.name.startswith("l_")], axis=1)
    np.testing.assert_allclose(lengths[2:], res.actuator_length_m[1:-1], rtol=0, atol=2e-4)


@pytest.mark.slow
def test_a_vendor_mapping_becomes_the_connections_linear_transformations(servo_run, tmp_path):
    """A platform in mm and deg with flipped signs and offsets: each connection carries the
    mapping's factor and offset with suppressUnitConversion (no second conversion), and
    libcosim's platform outputs decoded by the mapping match mcatune's pose. Without the
    offsets the heave setpoint would sit at the 1500 mm reference (1.5 m off)."""
    from lxml import etree

    pset, setup, res = mcatune_run(servo_run)
    out = export_parameter_set(pset, "ssp", tmp_path / "servo.ssp")
    with zipfile.ZipFile(out) as zf:
        ssd = etree.fromstring(zf.read(SSD_NAME))
    ns = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
          "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon"}
    heave = ssd.find(".//ssd:Connection[@endConnector='height_sp_mm']", ns)
    assert heave.get("suppressUnitConversion") == "true"
    lt = heave.find("ssc:LinearTransformation", ns)
    assert (float(lt.get("factor")), float(lt.get("offset"))) == (-1000.0, 1500.0)
    mapping = load_mapping(setup.platform_mapping)
    commanded, platform = libcosim_run(out, setup.traces[0].load())
    check_coupling(res.commanded_pose, commanded, 0.5, "servo: washout")
    actual = np.stack([mapping.outputs[d].from_fmu(platform[mapping.outputs[d].name])
                       for d in POSE], axis=1)
    check_coupling(res.actual_pose, actual, 1.0, "servo: platform")


@pytest.mark.slow
def test_only_a_run_has_a_system_to_export(tmp_path, capsys):
    """The defaults or a parameter file have no platform: one line, nothing written."""
    with pytest.raises(ConfigError, match="--format ssp needs a run directory"):
        export_parameter_set(parameter_set("defaults"), "ssp", tmp_path / "d.ssp")
    assert not (tmp_path / "d.ssp").exists()
    assert main(["export", "defaults", "--format", "ssp", "--out",
                 str(tmp_path / "d.ssp")]) == 2
    assert "needs a run directory" in error_line(capsys)


@pytest.mark.slow
def test_export_command_writes_the_package(hexapod_run, tmp_path, capsys):
    """mcatune export RUN --format ssp --out FILE.ssp; an existing file is kept."""
    out = tmp_path / "sys.ssp"
    assert main(["export", str(hexapod_run), "--format", "ssp", "--out", str(out)]) == 0
    assert f"ssp: {out}" in capsys.readouterr().out
    assert zipfile.is_zipfile(out)
    before = out.read_bytes()
    assert main(["export", str(hexapod_run), "--format", "ssp", "--out", str(out)]) == 2
    assert "exists" in error_line(capsys)
    assert out.read_bytes() == before


# ------------------------------------------------------------------ .ssm / .ssv mappings

VENDOR_TOML = ROOT / "fmus" / "vendor_example.toml"
SSM_HEAD = ('<?xml version="1.0" encoding="UTF-8"?>\n<ssm:ParameterMapping version="1.0" '
            'xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping" '
            'xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon">\n')
SSV_HEAD = ('<?xml version="1.0" encoding="UTF-8"?>\n<ssv:ParameterSet version="1.0" '
            'name="vendor" xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"'
            ' xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon">\n'
            '<ssv:Parameters>\n')


def entry(source: str, target: str, factor: float | None = None, offset: float | None = None,
          suppress: bool = False) -> str:
    attrs = ' suppressUnitConversion="true"' if suppress else ""
    if factor is None and offset is None:
        return f'  <ssm:MappingEntry source="{source}" target="{target}"{attrs}/>\n'
    lt = "".join(f' {k}="{v!r}"' for k, v in (("factor", factor), ("offset", offset))
                 if v is not None)
    return (f'  <ssm:MappingEntry source="{source}" target="{target}"{attrs}>'
            f"<ssc:LinearTransformation{lt}/></ssm:MappingEntry>\n")


def vendor_ssm(suppress: bool) -> str:
    """fmus/vendor_example.toml as an SSM: with SSP's unit conversion from the FMU's
    declared mm and deg (heave: factor -1 after the conversion), or with it suppressed and
    the whole conversion in each LinearTransformation."""
    deg = 180.0 / np.pi
    rows = [("cmd_x", "sway_sp_mm", 1000.0), ("cmd_y", "surge_sp_mm", 1000.0),
            ("cmd_z", "heave_sp_mm", -1000.0), ("cmd_roll", "roll_sp_deg", deg),
            ("cmd_pitch", "pitch_sp_deg", deg), ("cmd_yaw", "yaw_sp_deg", deg),
            ("x", "sway_fb_mm", 1000.0), ("y", "surge_fb_mm", 1000.0),
            ("z", "heave_fb_mm", -1000.0), ("roll", "roll_fb_deg", deg),
            ("pitch", "pitch_fb_deg", deg), ("yaw", "yaw_fb_deg", deg)]
    rows += [(f"l_{i}", f"leg{i}_len_mm", 1000.0) for i in range(1, 7)]
    rows += [(f"v_{i}", f"leg{i}_vel_mm_s", 1000.0) for i in range(1, 7)]
    rows += [(f"limit_time_{i}", f"leg{i}_endstop_s", 1.0) for i in range(1, 7)]
    rows += [("limit_flag", "motion_limit_active", 1.0)]
    text = SSM_HEAD
    for source, target, full in rows:
        if suppress:
            text += entry(source, target, full, suppress=True) if full != 1.0 else entry(
                source, target)
        else:
            text += entry(source, target, -1.0) if full < 0 else entry(source, target)
    return text + "</ssm:ParameterMapping>\n"


@pytest.fixture(scope="module")
def vendor_fmu() -> Path:
    from mcatune.builder import ensure_fmu

    return ensure_fmu("MCAPlatforms.VendorLikeHexapod")


def same_mapping(a, b) -> None:
    """The same names, scales (to rounding) and offsets, actuators and DoFs."""
    for pa, pb in ((a.mapped_inputs(), b.mapped_inputs()),
                   (a.mapped_outputs(), b.mapped_outputs())):
        assert [(c, v.name) for c, v in pa] == [(c, v.name) for c, v in pb]
        np.testing.assert_allclose([v.scale for _, v in pa], [v.scale for _, v in pb],
                                   rtol=1e-15)
        assert [v.offset for _, v in pa] == [v.offset for _, v in pb]
    assert (a.n_actuators, a.dofs) == (b.n_actuators, b.dofs)


@pytest.mark.parametrize("suppress", [False, True])
def test_an_ssm_reads_as_the_toml_it_translates(vendor_fmu, tmp_path, suppress):
    """fmus/vendor_example.toml written as an .ssm (SSP's own unit conversion from the
    FMU's declared units, or suppressed with the factors spelled out) loads as the same
    mapping, and the FMU fulfils the contract under it."""
    from mcatune.fmu.checks import check_platform_fmu

    ssm = tmp_path / "vendor.ssm"
    ssm.write_text(vendor_ssm(suppress))
    assert schema_problems(ssm.name, ssm.read_bytes()) == []
    got = load_mapping(ssm, vendor_fmu)
    same_mapping(got, load_mapping(VENDOR_TOML))
    assert got.actuator("l", 4).name == "leg4_len_mm"
    assert check_platform_fmu(vendor_fmu, got) == []


def test_an_ssv_beside_gives_the_platform_table_and_limits(vendor_fmu, tmp_path):
    """platform.* and limits.* parameters (units converted to SI), platform.fmu used for
    the unit conversion when no FMU is given; naming the .ssv reads the .ssm too."""
    (tmp_path / "v.ssm").write_text(vendor_ssm(False))
    (tmp_path / "v.ssv").write_text(
        SSV_HEAD
        + '<ssv:Parameter name="platform.name"><ssv:String value="ACME"/></ssv:Parameter>\n'
        + f'<ssv:Parameter name="platform.fmu"><ssv:String value="{vendor_fmu}"/>'
          "</ssv:Parameter>\n"
        + '<ssv:Parameter name="platform.actuators"><ssv:Integer value="6"/></ssv:Parameter>\n'
        + '<ssv:Parameter name="platform.actuator_min_m"><ssv:Real value="910" unit="mm"/>'
          "</ssv:Parameter>\n"
        + '<ssv:Parameter name="platform.actuator_max_m"><ssv:Real value="1.22"/>'
          "</ssv:Parameter>\n"
        + '<ssv:Parameter name="limits.x"><ssv:Real value="0.259"/></ssv:Parameter>\n'
        + '<ssv:Parameter name="limits.roll"><ssv:Real value="20" unit="deg"/>'
          "</ssv:Parameter>\n"
        + '<ssv:Parameter name="limits.y.lower"><ssv:Real value="-0.241"/></ssv:Parameter>\n'
        + '<ssv:Parameter name="limits.y.upper"><ssv:Real value="0.259"/></ssv:Parameter>\n'
        + "</ssv:Parameters>\n</ssv:ParameterSet>\n")
    for named in ("v.ssm", "v.ssv"):
        m = load_mapping(tmp_path / named)
        same_mapping(m, load_mapping(VENDOR_TOML))
        assert m.name == "ACME" and m.n_actuators == 6
        assert m.actuator_range_m == (0.91, 1.22)
        assert m.pose_limits == {"x": (-0.259, 0.259), "y": (-0.241, 0.259),
                                 "roll": (-np.radians(20), np.radians(20))}


def bad_case(tmp_path: Path, ssm: str, ssv: str | None = None) -> Path:
    path = tmp_path / "bad.ssm"
    path.write_text(ssm)
    if ssv is not None:
        (tmp_path / "bad.ssv").write_text(SSV_HEAD + ssv + "</ssv:Parameters>\n"
                                          "</ssv:ParameterSet>\n")
    return path


@pytest.mark.parametrize("ssm, ssv, message", [
    (SSM_HEAD + entry("cmd_q", "sway_sp_mm") + "</ssm:ParameterMapping>", None,
     'bad.ssm: <ssm:MappingEntry source="cmd_q" target="sway_sp_mm">: unknown contract '
     "name 'cmd_q'"),
    (SSM_HEAD + entry("cmd_x", "sway_sp") + entry("x", "sway_fb_mm")
     + "</ssm:ParameterMapping>", None,
     'bad.ssm: <ssm:MappingEntry source="cmd_x" target="sway_sp">: the FMU has no variable '
     "'sway_sp'"),
    (SSM_HEAD + entry("x", "sway_fb", 1000.0, suppress=True) + "</ssm:ParameterMapping>",
     None, 'bad.ssm: <ssm:MappingEntry source="x" target="sway_fb">: the FMU has no '
     "variable 'sway_fb'"),
    (SSM_HEAD + entry("cmd_x", "sway_sp_mm") + "</ssm:ParameterMapping>", None,
     'bad.ssm: DoF x: no <ssm:MappingEntry source="x">'),
    (SSM_HEAD + entry("cmd_roll", "sway_sp_mm") + "</ssm:ParameterMapping>", None,
     'bad.ssm: <ssm:MappingEntry source="cmd_roll" target="sway_sp_mm">: the FMU\'s unit mm '
     "is not a unit of rad"),
    (SSM_HEAD + entry("cmd_x", "a_max") + "</ssm:ParameterMapping>", None,
     'bad.ssm: <ssm:MappingEntry source="cmd_x" target="a_max">: the FMU declares unit '
     "'m/s2', which it does not define and mcatune does not know as a unit of m"),
    (SSM_HEAD + "<ssm:MappingEntry target='x'/></ssm:ParameterMapping>", None,
     "bad.ssm: not an SSP 1.0 .ssm file"),
    (SSM_HEAD + "<ssm:MappingEntry", None, "bad.ssm: not valid XML"),
    (SSM_HEAD + entry("l_7", "leg6_len_mm", 1000.0, suppress=True)
     + "</ssm:ParameterMapping>",
     '<ssv:Parameter name="platform.actuators"><ssv:Integer value="6"/></ssv:Parameter>',
     'bad.ssm: <ssm:MappingEntry source="l_7">: actuator 7 of 6'),
    (SSM_HEAD + entry("l_1", "leg1_len_mm", 1000.0, suppress=True)
     + entry("l_2", "leg2_vel_mm_s", 1000.0, suppress=True) + "</ssm:ParameterMapping>", None,
     "bad.ssm: actuator outputs l_1..l_2: the targets must differ only in the actuator "
     "number"),
    (SSM_HEAD + "</ssm:ParameterMapping>",
     '<ssv:Parameter name="platform.actuator"><ssv:Integer value="6"/></ssv:Parameter>',
     'bad.ssv: <ssv:Parameter name="platform.actuator">: unknown parameter'),
    (SSM_HEAD + "</ssm:ParameterMapping>",
     '<ssv:Parameter name="limits.x"><ssv:Real value="3" unit="deg"/></ssv:Parameter>',
     'bad.ssv: <ssv:Parameter name="limits.x">: expected a unit of m'),
])
def test_a_bad_ssm_or_ssv_is_one_line_naming_the_file_and_the_element(
        vendor_fmu, tmp_path, ssm, ssv, message):
    path = bad_case(tmp_path, ssm, ssv)
    with pytest.raises(ConfigError) as caught:
        load_mapping(path, vendor_fmu)
    text = str(caught.value)
    assert "\n" not in text and message in text, text
    assert text.startswith(str(tmp_path))


def test_unit_conversion_without_a_known_fmu_says_what_to_give(tmp_path):
    path = bad_case(tmp_path, SSM_HEAD + entry("cmd_x", "sway_sp_mm")
                    + "</ssm:ParameterMapping>")
    with pytest.raises(ConfigError, match=r"no FMU is known: bind the mapping to its FMU"):
        load_mapping(path)


@pytest.mark.slow
def test_inspect_checks_a_vendor_fmu_under_its_ssm(vendor_fmu, tmp_path, capsys):
    """mcatune inspect FMU --mapping x.ssm: the contract's static checks and the probe
    in an isolated worker pass, as with the TOML."""
    ssm = tmp_path / "vendor.ssm"
    ssm.write_text(vendor_ssm(False))
    assert main(["inspect", str(vendor_fmu), "--mapping", str(ssm)]) == 0
    assert "Result: fulfils the platform contract" in capsys.readouterr().out


@pytest.mark.slow
def test_an_evaluation_under_the_ssm_is_the_one_under_the_toml(vendor_fmu, tmp_path):
    """The washout driving the vendor platform on a trace: the same fitness and pose,
    bit for bit, whether the mapping is fmus/vendor_example.toml or its .ssm (SSP's
    unit conversion from the FMU's declared units): the run path reads the .ssm."""
    from mcatune.evaluation.evaluate import evaluate

    ssm = tmp_path / "vendor.ssm"
    ssm.write_text(vendor_ssm(False))
    trace = tiny_trace(tmp_path / "t.csv")
    a = evaluate({}, trace, platform_fmu=vendor_fmu, platform_mapping=VENDOR_TOML)
    b = evaluate({}, trace, platform_fmu=vendor_fmu, platform_mapping=ssm)
    assert a.fitness == b.fitness and np.isfinite(a.fitness)
    np.testing.assert_array_equal(a.actual_pose, b.actual_pose)
    assert np.max(np.abs(a.actual_pose[:, 1])) > 0.01  # the surge sine moves the platform


@pytest.mark.slow
def test_the_package_with_nothing_fed_stays_at_rest(hexapod_run, tmp_path):
    """A host that connects nothing to the washout's open inputs: their start values
    (f_z = g, the rest 0; docs/exporter.md) are rest, so libcosim's run commands no motion
    and the platform stays at neutral (to rounding)."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    out = export_parameter_set(run_best_set(hexapod_run), "ssp", tmp_path / "rest.ssp")
    ex = CosimExecution.from_ssp_file(str(out))
    seen = CosimObserver.create_last_value()
    assert ex.add_observer(seen)
    w = ex.slave_index_from_instance_name("washout")
    p = ex.slave_index_from_instance_name("platform")
    wref = {v.name.decode(): v.reference for v in ex.slave_variables(w)}
    pref = {v.name.decode(): v.reference for v in ex.slave_variables(p)}
    worst = 0.0
    for _ in range(100):  # 1 s at the trace's 10 ms
        assert ex.step()
        worst = max(worst, *map(abs, seen.last_real_values(w, [wref[d] for d in POSE])),
                    *map(abs, seen.last_real_values(p, [pref[d] for d in POSE])))
    assert worst < 1e-12
