"""Trace import: units, axis systems, the JSBSim and X-Plane readers, bad input, the start
of a trace (mid-manoeuvre check, fade-in) and ``mcatune trace``.

The known-answer tests write each manoeuvre by hand in each source convention (values
reasoned from the convention's definition, not produced by the code under test) and check
the signs that arrive in ours (docs/conventions.md): forward acceleration f_y > 0; a right
turn f_x > 0 (centripetal, to the right) and w_z < 0 (yaw nose left +); nose-up pitch
w_x > 0.
"""

from __future__ import annotations

import importlib.util
import math
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mcatune.cli import main
from mcatune.conventions import (
    AXIS_SYSTEMS,
    MOTION,
    G,
    axes_to_ours,
    body_rates_to_euler_rates,
    gravity_in_body,
)
from mcatune.errors import ConfigError, TraceError
from mcatune.signals import units
from mcatune.signals.import_spec import load_import_spec, spec_from_dict
from mcatune.signals.importers import import_trace
from mcatune.signals.readers import detect_format
from mcatune.signals.start import (
    REST,
    MidManoeuvreWarning,
    fade_in,
    initial_values,
    prepare_start,
    smootherstep,
    starts_mid_manoeuvre,
)
from mcatune.signals.summary import gravity_check, summarize
from mcatune.signals.traces import load_trace, trace_from_arrays

TRACES = Path(__file__).resolve().parent.parent / "traces"
JSBSIM_CSV = TRACES / "jsbsim_c172_elevator_doublet.csv"
XPLANE_TXT = TRACES / "xplane_data_sample.txt"
DEG = math.pi / 180.0
FT = 0.3048
N = 20
DT = 0.05


def _script(name: str):
    """Import traces/<name>.py (traces/ is not a package)."""
    spec = importlib.util.spec_from_file_location(name, TRACES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


# --------------------------------------------------------------------------- units, axes


def test_unit_factors_and_spellings():
    assert units.si_factor("g", "specific force") == G
    assert units.si_factor("ft/s^2", "specific force") == pytest.approx(0.3048, abs=0)
    assert units.si_factor("FT / S2", "specific force") == 0.3048
    assert units.si_factor("deg/s", "angular velocity") == pytest.approx(math.pi / 180)
    assert units.si_factor("ms", "time") == 1e-3
    assert units.si_factor("deg/s", "specific force") is None  # wrong quantity
    assert units.si_factor("furlong", "time") is None


def test_axis_systems_are_signed_permutations_with_det_one():
    for name, directions in AXIS_SYSTEMS.items():
        m = axes_to_ours(directions)
        assert np.linalg.det(m) == pytest.approx(1.0), name
        np.testing.assert_array_equal(np.abs(m).sum(axis=0), 1)
        np.testing.assert_array_equal(m @ m.T, np.eye(3))
    # ISO 8855 x (forward) is our Y, its y (left) our -X
    np.testing.assert_array_equal(axes_to_ours(AXIS_SYSTEMS["iso8855"]) @ [1, 0, 0], [0, 1, 0])
    np.testing.assert_array_equal(axes_to_ours(AXIS_SYSTEMS["iso8855"]) @ [0, 1, 0], [-1, 0, 0])
    with pytest.raises(ValueError, match="left-handed"):
        axes_to_ours(("forward", "right", "up"))
    with pytest.raises(ValueError, match="twice"):
        axes_to_ours(("forward", "back", "up"))
    with pytest.raises(ValueError, match="unknown axis direction"):
        axes_to_ours(("forward", "sideways", "up"))


# --------------------------------------------------------------------------- known answers

# Each manoeuvre: (what the source's accelerometer and gyro read, along ITS x, y, z, in SI),
# written by hand from the convention's definition; expected: our six channels.
V_M_S, R_RAD_S = 20.0, 0.5  # right turn: speed and yaw rate; centripetal v r = 10 m/s^2
A_FWD, Q_RAD_S = 2.0, 0.2
EXPECTED = {
    "forward": np.array([0.0, A_FWD, G, 0.0, 0.0, 0.0]),
    "right_turn": np.array([V_M_S * R_RAD_S, 0.0, G, 0.0, 0.0, -R_RAD_S]),
    "nose_up": np.array([0.0, 0.0, G, Q_RAD_S, 0.0, 0.0]),
}
SOURCE = {
    # ours: X right, Y forward, Z up; yaw about up (a right turn is negative), pitch about
    # right (nose up positive)
    "ours": {
        "forward": ([0.0, A_FWD, G], [0.0, 0.0, 0.0]),
        "right_turn": ([V_M_S * R_RAD_S, 0.0, G], [0.0, 0.0, -R_RAD_S]),
        "nose_up": ([0.0, 0.0, G], [Q_RAD_S, 0.0, 0.0]),
    },
    # ISO 8855: x forward, y left, z up; the centripetal force of a right turn points to
    # -y; yaw about z up: a right turn is negative; pitch about y (left): nose up turns x
    # towards +z, a negative rotation about y
    "iso8855": {
        "forward": ([A_FWD, 0.0, G], [0.0, 0.0, 0.0]),
        "right_turn": ([0.0, -V_M_S * R_RAD_S, G], [0.0, 0.0, -R_RAD_S]),
        "nose_up": ([0.0, 0.0, G], [0.0, -Q_RAD_S, 0.0]),
    },
    # aerospace: x forward, y right, z down; the lift/support reads -G on z; r (about z
    # down) is positive nose right; q (about y right) positive nose up
    "aerospace": {
        "forward": ([A_FWD, 0.0, -G], [0.0, 0.0, 0.0]),
        "right_turn": ([0.0, V_M_S * R_RAD_S, -G], [0.0, 0.0, R_RAD_S]),
        "nose_up": ([0.0, 0.0, -G], [0.0, Q_RAD_S, 0.0]),
    },
}
# units the columns are written in (exercising the table): factor from SI to the file's unit
FILE_UNITS = {"ours": ("m/s^2", 1.0, "rad/s", 1.0), "iso8855": ("g", 1 / G, "deg/s", 1 / DEG),
              "aerospace": ("ft/s^2", 1 / FT, "deg/s", 1 / DEG)}


def _csv(tmp_path: Path, name: str, header: list[str], rows: np.ndarray, sep: str = ",") -> Path:
    path = tmp_path / name
    lines = [sep.join(header)] + [sep.join(repr(float(v)) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def _mapping(tmp_path: Path, text: str, name: str = "map.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("manoeuvre", list(EXPECTED))
@pytest.mark.parametrize("convention", list(SOURCE))
def test_known_answers_generic_csv(tmp_path, convention, manoeuvre):
    force, rate = SOURCE[convention][manoeuvre]
    fu, ff, ru, rf = FILE_UNITS[convention]
    row = [*(np.array(force) * ff), *(np.array(rate) * rf)]
    t = np.arange(N) * DT + 3.0  # not starting at 0: shifted on import
    rows = np.column_stack([t, np.tile(row, (N, 1))])
    data = _csv(tmp_path, "rec.csv", ["t", "ax", "ay", "az", "gx", "gy", "gz"], rows)
    mapping = _mapping(tmp_path, f"""
[source]
format = "csv"
axes = "{convention}"
[columns]
time = {{ column = "t", unit = "s" }}
f_x = {{ column = "ax", unit = "{fu}" }}
f_y = {{ column = "ay", unit = "{fu}" }}
f_z = {{ column = "az", unit = "{fu}" }}
w_x = {{ column = "gx", unit = "{ru}" }}
w_y = {{ column = "gy", unit = "{ru}" }}
w_z = {{ column = "gz", unit = "{ru}" }}
""")
    trace = import_trace(data, mapping)
    np.testing.assert_allclose(trace.motion, np.tile(EXPECTED[manoeuvre], (N, 1)),
                               rtol=1e-12, atol=1e-12)
    assert trace.time_s[0] == 0.0 and any("shifted" in n for n in trace.notes)


def test_semicolon_csv_with_comments_and_axes_as_a_list(tmp_path):
    # a logger writing ISO 8855 axes, ';'-separated, after a comment line: a left turn
    # (yaw about z up positive; centripetal force to the left, +y) arrives as w_z > 0, f_x < 0
    rows = np.tile([0.0, 0.0, 5.0, G, 0.0, 0.0, 0.25], (N, 1))
    rows[:, 0] = np.arange(N) * DT
    path = _csv(tmp_path, "log.csv", ["t", "ax", "ay", "az", "p", "q", "r"], rows, sep=";")
    path.write_text("# exported by a logger\n" + path.read_text())
    mapping = _mapping(tmp_path, """
[source]
axes = ["forward", "left", "up"]
delimiter = ";"
[columns]
time = { column = "t", unit = "s" }
f_x = { column = "ax", unit = "m/s^2" }
f_y = { column = "ay", unit = "m/s^2" }
f_z = { column = "az", unit = "m/s^2" }
w_x = { column = "p", unit = "rad/s" }
w_y = { column = "q", unit = "rad/s" }
w_z = { column = "r", unit = "rad/s" }
""")
    trace = import_trace(path, mapping)
    np.testing.assert_allclose(trace.motion[0], [-5.0, 0.0, G, 0.0, 0.0, 0.25], atol=1e-12)


def _jsbsim_file(tmp_path: Path, force_si, rate_si) -> Path:
    """A JSBSim-style CSV: pilot load factors (g, body axes) and body rates (rad/s)."""
    n = np.array(force_si) / G
    header = ["Time"] + [f"/fdm/jsbsim/accelerations/n-pilot-{a}-norm" for a in "xyz"] + [
        f"/fdm/jsbsim/velocities/{a}-rad_sec" for a in "pqr"]
    rows = np.column_stack([np.arange(N) * DT, np.tile([*n, *rate_si], (N, 1))])
    return _csv(tmp_path, "jsb.csv", header, rows)


def _xplane_text(labels: list[str], rows: np.ndarray) -> str:
    lines = ["".join(f"{lab:>14}|" for lab in labels)]
    lines += ["".join(f"{v:>14.5f}|" for v in r) for r in rows]
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("manoeuvre", list(EXPECTED))
def test_known_answers_jsbsim_and_xplane_readers(tmp_path, manoeuvre):
    force, rate = SOURCE["aerospace"][manoeuvre]
    trace = import_trace(_jsbsim_file(tmp_path, force, rate))
    np.testing.assert_allclose(trace.motion[0], EXPECTED[manoeuvre], atol=1e-12)
    # X-Plane: g-loads normal (up, +1 level), axial (forward), side (right); X-Plane 12
    # rates P, Q, R in deg/s
    f_fwd, f_right, f_down = force
    xp = [1000.0, -f_down / G, f_fwd / G, f_right / G, *(np.array(rate) / DEG)]
    labels = ["_totl,_time", "Gload,norml", "Gload,axial", "Gload,_side",
              "____P,deg/s", "____Q,deg/s", "____R,deg/s"]
    rows = np.tile(xp, (N, 1))
    rows[:, 0] += np.arange(N) * DT
    path = tmp_path / "Data.txt"
    path.write_text(_xplane_text(labels, rows))
    assert detect_format(path) == "xplane"
    trace = import_trace(path)
    np.testing.assert_allclose(trace.motion[0], EXPECTED[manoeuvre], atol=2e-4)


def test_xplane11_rate_order_repeated_header_and_blank_lines(tmp_path):
    # X-Plane 11 writes angular velocities as Q, P, R in rad/s; a nose-up pitch is Q > 0
    labels = ["_real,_time", "_totl,_time", "Gload,norml", "Gload,axial", "Gload,_side",
              "____Q,rad/s", "____P,rad/s", "____R,rad/s"]
    rows = np.array([[50.0 + k * DT, 10.0 + k * DT, 1.0, 0.0, 0.0, 0.2, 0.0, 0.0]
                     for k in range(6)])
    text = _xplane_text(labels, rows[:3]) + "\n" + _xplane_text(labels, rows[3:])
    path = tmp_path / "Data.txt"
    path.write_text(text)
    trace = import_trace(path)
    assert trace.n_samples == 6
    np.testing.assert_allclose(trace.motion[:, 3], 0.2)  # w_x = Q, nose up
    np.testing.assert_allclose(trace.motion[:, 4], 0.0, atol=0)
    np.testing.assert_allclose(trace.time_s, np.arange(6) * DT, atol=1e-9)  # _totl, shifted


def test_gravity_excluded_added_from_attitude(tmp_path):
    # a car standing on a 10 % slope, nose up (pitch = atan 0.1), no kinematic acceleration:
    # the accelerometer would read f_y = G sin(theta), f_z = G cos(theta)
    theta = math.atan(0.1)
    rows = np.column_stack([np.arange(N) * DT, np.zeros((N, 6)), np.full(N, theta / DEG)])
    data = _csv(tmp_path, "kin.csv", ["t", "ax", "ay", "az", "p", "q", "r", "pitch"], rows)
    base = """
[source]
axes = "iso8855"
gravity = "excluded"
[columns]
time = { column = "t", unit = "s" }
f_x = { column = "ax", unit = "m/s^2" }
f_y = { column = "ay", unit = "m/s^2" }
f_z = { column = "az", unit = "m/s^2" }
w_x = { column = "p", unit = "rad/s" }
w_y = { column = "q", unit = "rad/s" }
w_z = { column = "r", unit = "rad/s" }
"""
    tilted = import_trace(data, _mapping(tmp_path, base + 'pitch = { column = "pitch", '
                                         'unit = "deg" }\n'))
    np.testing.assert_allclose(tilted.motion[0, :3], [0.0, G * math.sin(theta),
                                                      G * math.cos(theta)], atol=1e-12)
    level = import_trace(data, _mapping(tmp_path, base, "level.toml"))
    np.testing.assert_allclose(level.motion[0, :3], [0.0, 0.0, G], atol=1e-12)
    assert any("level attitude assumed" in n for n in level.notes)


# --------------------------------------------------------------------------- real files


@pytest.fixture(scope="module")
def jsb_frame() -> pd.DataFrame:
    frame = pd.read_csv(JSBSIM_CSV)
    frame.columns = [c.removeprefix("/fdm/jsbsim/") for c in frame.columns]
    return frame


def test_jsbsim_file_preset_matches_independent_conversion(jsb_frame):
    trace = import_trace(JSBSIM_CSV)
    assert detect_format(JSBSIM_CSV) == "jsbsim"
    assert trace.n_samples == len(jsb_frame) == 801
    assert trace.dt_s == pytest.approx(0.05, rel=1e-5)  # output rate 20 Hz
    f = jsb_frame
    # written out here from the definition of body axes (x fwd, y right, z down)
    expected = np.column_stack([
        G * f["accelerations/n-pilot-y-norm"], G * f["accelerations/n-pilot-x-norm"],
        -G * f["accelerations/n-pilot-z-norm"], f["velocities/q-rad_sec"],
        f["velocities/p-rad_sec"], -f["velocities/r-rad_sec"]])
    np.testing.assert_allclose(trace.motion, expected, rtol=1e-12, atol=1e-12)


def test_jsbsim_file_other_units_agree(tmp_path):
    # the same file through a mapping in ft/s^2 and deg/s (JSBSim's <rates> group)
    mapping = _mapping(tmp_path, """
[source]
format = "jsbsim"
[columns]
f_x = { column = "accelerations/a-pilot-x-ft_sec2", unit = "ft/s^2" }
f_y = { column = "/fdm/jsbsim/accelerations/a-pilot-y-ft_sec2", unit = "ft/s^2" }
f_z = { column = "accelerations/a-pilot-z-ft_sec2", unit = "ft/s^2" }
w_x = { column = "P (deg/s)", unit = "deg/s" }
w_y = { column = "Q (deg/s)", unit = "deg/s" }
w_z = { column = "R (deg/s)", unit = "deg/s" }
""")
    a, b = import_trace(JSBSIM_CSV), import_trace(JSBSIM_CSV, mapping)
    # JSBSim's n-pilot is a-pilot over its standard gravity (32.174 ft/s^2 = G to 1e-6)
    np.testing.assert_allclose(b.motion[:, :3], a.motion[:, :3], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(b.motion[:, 3:], a.motion[:, 3:], rtol=1e-8, atol=1e-9)


def test_jsbsim_file_physics_gravity_and_euler_rates(jsb_frame):
    trace = import_trace(JSBSIM_CSV)
    t = trace.time_s
    roll = jsb_frame["attitude/phi-rad"].to_numpy()  # phi: right wing down +, = our roll
    pitch = jsb_frame["attitude/theta-rad"].to_numpy()  # theta: nose up +, = our pitch
    yaw = -np.unwrap(jsb_frame["attitude/psi-rad"].to_numpy())  # heading: nose right +
    # trimmed, steady level flight (after each trim, before each doublet): the specific
    # force is gravity's reaction, R^T (0, 0, G): f_y = G sin(pitch) > 0 for nose up
    steady = ((t > 2.0) & (t < 4.9)) | ((t > 21.0) & (t < 24.9))
    np.testing.assert_allclose(trace.motion[steady, :3],
                               gravity_in_body(roll[steady], pitch[steady]), atol=0.01)
    assert (trace.motion[steady, 1] > 0.15).all()
    # kinematics: our body rates -> Euler-angle rates equal the attitude's time derivative
    # (central differences at 20 Hz: compare where the motion is smooth, away from trims)
    euler = body_rates_to_euler_rates(roll, pitch, trace.motion[:, 3:])
    numeric = np.gradient(np.column_stack([roll, pitch, yaw]), t, axis=0)
    smooth = ((t > 8.0) & (t < 19.5)) | ((t > 28.0) & (t < 39.5))
    for j in range(3):
        err = euler[smooth, j] - numeric[smooth, j]
        scale = np.sqrt(np.mean(numeric[smooth, j] ** 2))
        assert np.sqrt(np.mean(err**2)) < 0.02 * scale + 1e-3, ("roll", "pitch", "yaw")[j]
    # the elevator doublet pushes first: the pitch rate goes negative (nose down) at 5-6 s
    push = (t > 5.0) & (t < 6.0)
    assert trace.column("w_x")[push].min() < -0.5


def test_jsbsim_script_reproduces_file(tmp_path):
    out = _script("make_jsbsim_sample").run(tmp_path / "again.csv")
    stored, again = pd.read_csv(JSBSIM_CSV), pd.read_csv(out)
    assert list(stored.columns) == list(again.columns)
    np.testing.assert_allclose(again.to_numpy(), stored.to_numpy(), rtol=1e-9, atol=1e-12)


def test_xplane_sample_equals_the_jsbsim_run_it_was_written_from(tmp_path, jsb_frame):
    xp = import_trace(XPLANE_TXT)
    assert detect_format(XPLANE_TXT) == "xplane"
    assert any("time shifted by -1512.33" in n for n in xp.notes)
    # the JSBSim CSV read with a mapping of its CG load factors: Nz is up (+1 level)
    mapping = _mapping(tmp_path, """
[source]
format = "jsbsim"
[columns]
f_x = { column = "accelerations/Nx", unit = "g" }
f_y = { column = "accelerations/Ny", unit = "g" }
f_z = { column = "accelerations/Nz", unit = "g", scale = -1 }
""")
    cg = import_trace(JSBSIM_CSV, mapping)
    np.testing.assert_allclose(xp.motion[:, :3], cg.motion[:, :3], atol=1e-4)  # 5 decimals
    np.testing.assert_allclose(xp.motion[:, 3:], cg.motion[:, 3:], atol=1e-6)
    np.testing.assert_allclose(xp.time_s, cg.time_s, atol=1e-5)


def test_xplane_script_reproduces_sample():
    module = _script("make_xplane_sample")
    assert module.text(module.columns(pd.read_csv(JSBSIM_CSV))) == XPLANE_TXT.read_text()


def test_native_files_still_load_through_import():
    for name in ("table2_sine.csv", "lap_gt_car.csv"):
        path = TRACES / name
        assert detect_format(path) == "native"
        np.testing.assert_array_equal(import_trace(path).motion, load_trace(path).motion)


# --------------------------------------------------------------------------- bad input

GOOD_MAPPING = """
[source]
axes = "aerospace"
[columns]
time = { column = "t", unit = "s" }
f_x = { column = "ax", unit = "g" }
f_y = { column = "ay", unit = "g" }
f_z = { column = "az", unit = "g" }
w_x = { column = "p", unit = "deg/s" }
w_y = { column = "q", unit = "deg/s" }
w_z = { column = "r", unit = "deg/s" }
"""
HEADER = ["t", "ax", "ay", "az", "p", "q", "r"]


def _level_rows(n: int = 6) -> np.ndarray:
    return np.column_stack([np.arange(n) * DT, np.tile([0.0, 0.0, -1.0, 0, 0, 0], (n, 1))])


def _bad_value(tmp_path: Path, column: str, value: str, row: int = 2) -> Path:
    lines = [",".join(HEADER)] + [",".join(repr(float(v)) for v in r) for r in _level_rows()]
    cells = lines[row + 1].split(",")
    cells[HEADER.index(column)] = value
    lines[row + 1] = ",".join(cells)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_good_mapping_reads_level_flight(tmp_path):
    trace = import_trace(_csv(tmp_path, "ok.csv", HEADER, _level_rows()),
                         _mapping(tmp_path, GOOD_MAPPING))
    np.testing.assert_allclose(trace.motion, np.tile(REST, (6, 1)), atol=1e-12)


def test_missing_column_named_in_mapping(tmp_path):
    data = _csv(tmp_path, "rec.csv", ["t", "ax", "ay", "az_g", "p", "q", "r"], _level_rows())
    with pytest.raises(TraceError, match=r"rec.csv: column 'az' \(f_z in .*map.toml\) not "
                                         r"found in the header \(line 1\); found: t, ax"):
        import_trace(data, _mapping(tmp_path, GOOD_MAPPING))


@pytest.mark.parametrize("bad, message", [
    ('unit = "gee"', r"\[columns\] f_x: unknown unit 'gee' for a specific force; use m/s\^2"),
    ('unit = "deg/s"', r"\[columns\] f_x: unknown unit 'deg/s' for a specific force"),
])
def test_unknown_unit(tmp_path, bad, message):
    mapping = _mapping(tmp_path, GOOD_MAPPING.replace('{ column = "ax", unit = "g" }',
                                                      f'{{ column = "ax", {bad} }}'))
    with pytest.raises(TraceError, match=message) as info:
        import_trace(_csv(tmp_path, "rec.csv", HEADER, _level_rows()), mapping)
    assert "map.toml" in str(info.value)


def test_unknown_unit_in_an_xplane_label(tmp_path):
    labels = ["_totl,_time", "Gload,norml", "Gload,axial", "Gload,_side",
              "____P,deg/s", "____Q,deg/s", "____R,deg/s"]
    path = tmp_path / "Data.txt"
    path.write_text(_xplane_text(labels, np.tile([0, 1, 0, 0, 0, 0, 0.0], (4, 1))).replace(
        "____R,deg/s", "____R,rev/m"))
    with pytest.raises(TraceError, match=r"Data.txt: header \(line 1\): no column "
                                         r"'____R,deg/s' or '____R,rad/s'"):
        import_trace(path)


@pytest.mark.parametrize("axes", ['"iso-8855"', '["forward", "right", "up"]', '"nasa"'])
def test_unknown_or_left_handed_convention(tmp_path, axes):
    mapping = _mapping(tmp_path, GOOD_MAPPING.replace('"aerospace"', axes))
    with pytest.raises(TraceError, match=r"map.toml: \[source\] axes: (unknown axis "
                                         r"convention|axis directions .* left-handed)"):
        load_import_spec(mapping)


@pytest.mark.parametrize("column, value, message", [
    ("ay", "nan", r"bad.csv: column 'ay' \(f_y\), data row 3 \(CSV line 4\): value is empty "
                  r"or NaN"),
    ("q", "", r"bad.csv: column 'q' \(w_y\), data row 3 \(CSV line 4\): value is empty or NaN"),
    ("az", "one", r"bad.csv: column 'az', data row 3 \(CSV line 4\): not a number: 'one'"),
    ("t", "0.01", r"bad.csv: column 't' \(-> time\), data row 3 \(CSV line 4\): time .* does "
                  r"not increase"),
    # a column in m/s^2 declared as g: 9.8 g -> 96 m/s^2 is fine, 11 g is not
    ("ax", "11", r"bad.csv: column 'ax' \(-> f_y\), data row 3 \(CSV line 4\): .* exceeds the "
                 r"plausible limit"),
])
def test_bad_row_names_file_column_and_row(tmp_path, column, value, message):
    with pytest.raises(TraceError, match=message):
        import_trace(_bad_value(tmp_path, column, value), _mapping(tmp_path, GOOD_MAPPING))


def test_nan_in_an_xplane_row_names_its_line(tmp_path):
    labels = ["_totl,_time", "Gload,norml", "Gload,axial", "Gload,_side",
              "____P,deg/s", "____Q,deg/s", "____R,deg/s"]
    rows = np.tile([0, 1, 0, 0, 0, 0, 0.0], (5, 1))
    rows[:, 0] = np.arange(5) * DT
    text = _xplane_text(labels, rows).splitlines()
    text[3] = text[3].replace("       1.00000|", "           nan|", 1)
    path = tmp_path / "Data.txt"
    path.write_text("\n\n".join(text) + "\n")  # blank lines between: lines counted
    with pytest.raises(TraceError, match=r"Data.txt: column 'Gload,norml' \(f_z\), data row 3 "
                                         r"\(line 7\): value is empty or NaN"):
        import_trace(path)
    path.write_text("\n".join(text[:3] + [text[3].rsplit("|", 2)[0] + "|"] + text[4:]) + "\n")
    with pytest.raises(TraceError, match=r"Data.txt: line 4: 6 fields, the header \(line 1\) "
                                         r"has 7 columns"):
        import_trace(path)


@pytest.mark.parametrize("text, message", [
    ("[source]\nformat = \"fdr\"\n", r"\[source\] format 'fdr' is unknown"),
    ("[source]\ngravity = \"maybe\"\n", r"\[source\] gravity 'maybe' is unknown"),
    ("[source]\naxis = \"ours\"\n", r"\[source\] unknown key\(s\) axis"),
    ("[colums]\n", r"unknown table\(s\) colums"),
    ("[columns]\nf_q = { column = \"a\", unit = \"g\" }\n", r"\[columns\] f_q: unknown channel"),
    ("[columns]\nf_x = { column = \"a\" }\n", r"\[columns\] f_x: 'unit' is missing"),
    ("[columns]\nf_x = { column = \"a\", unit = \"g\", scale = 0 }\n", r"scale must be"),
])
def test_mapping_mistakes(tmp_path, text, message):
    with pytest.raises(TraceError, match=message):
        load_import_spec(_mapping(tmp_path, text))


def test_csv_without_mapping_and_unknown_header(tmp_path):
    data = _csv(tmp_path, "rec.csv", HEADER, _level_rows())
    assert detect_format(data) == "native"  # so the native loader names what is missing
    with pytest.raises(TraceError, match=r"rec.csv: missing column\(s\) time, f_x, .*; "
                                         r"found: t, ax, .*needs --mapping"):
        import_trace(data)
    with pytest.raises(TraceError, match=r"rec.csv: a csv file needs a mapping"):
        import_trace(data, format="csv")
    with pytest.raises(TraceError, match="does not say which column holds w_x, w_y, w_z"):
        import_trace(data, spec_from_dict({"columns": {
            "time": {"column": "t", "unit": "s"},
            **{k: {"column": c, "unit": "g"} for k, c in
               zip(("f_x", "f_y", "f_z"), ("ax", "ay", "az"), strict=True)}}}))


def test_jsbsim_file_without_pilot_acceleration(tmp_path):
    rows = np.column_stack([np.arange(5) * DT, np.zeros((5, 3))])
    data = _csv(tmp_path, "jsb.csv", ["Time", "P (deg/s)", "Q (deg/s)", "R (deg/s)"], rows)
    with pytest.raises(TraceError, match=r"jsb.csv: JSBSim CSV without the pilot's specific "
                                         r"force: the header \(line 1\) has none of "):
        import_trace(data)


# --------------------------------------------------------------------------- start, fade-in


def _trace(f_y, n: int = 501, dt: float = 0.01, name: str = "t"):
    t = np.arange(n) * dt
    m = np.tile(REST, (n, 1))
    m[:, 1] = f_y(t) if callable(f_y) else f_y
    return trace_from_arrays(t, m, name)


def test_initial_values_are_the_line_fit_intercept():
    trace = _trace(lambda t: 0.5 + 2.0 * t)
    assert initial_values(trace)[1] == pytest.approx(0.5, abs=1e-12)


def test_starts_mid_manoeuvre():
    assert starts_mid_manoeuvre(_trace(0.0)) is None
    # the paper's sine starts at 0 with its full slope: at rest, not mid-manoeuvre
    assert starts_mid_manoeuvre(_trace(lambda t: 3.0 * np.sin(2 * np.pi * t))) is None
    braking = starts_mid_manoeuvre(_trace(-3.0))
    assert braking is not None and "f_y = -3 m/s^2" in braking and "fade" in braking
    # below the 0.17 m/s^2 threshold: imperceptible, at rest; a higher threshold too
    assert starts_mid_manoeuvre(_trace(0.1)) is None
    assert starts_mid_manoeuvre(_trace(-3.0), thresholds={"f_y": 5.0}) is None
    # the bundled JSBSim run starts untrimmed (n_z = -0.56 at t = 0)
    assert "f_z" in starts_mid_manoeuvre(import_trace(JSBSIM_CSV))


def test_smootherstep():
    u = np.linspace(0, 1, 1001)
    s = smootherstep(u)
    assert s[0] == 0.0 and s[-1] == 1.0 and s[500] == pytest.approx(0.5)
    assert (np.diff(s) >= 0).all()
    ds, d2s = np.gradient(s, u), np.gradient(np.gradient(s, u), u)
    assert abs(ds[0]) < 1e-3 and abs(ds[-1]) < 1e-3 and abs(d2s[1]) < 0.1
    assert ds.max() == pytest.approx(1.875, rel=1e-3)  # s'(1/2) = 15/8


def test_fade_in_blend():
    trace = _trace(-3.0)
    faded = fade_in(trace, 2.0)
    f_y = faded.column("f_y")
    np.testing.assert_array_equal(faded.time_s, trace.time_s)
    assert f_y[0] == 0.0  # rest exactly
    np.testing.assert_array_equal(faded.motion[200:], trace.motion[200:])  # from t = 2 s
    assert f_y[100] == pytest.approx(-1.5, abs=1e-12)  # halfway: s(1/2) = 1/2
    assert (np.diff(f_y[:201]) <= 0).all()  # monotone towards -3
    # smooth: the largest jerk is the ramp's, 3 x 15/8 / 2 s = 2.8 m/s^3, not a step
    assert np.abs(np.diff(f_y)).max() / 0.01 == pytest.approx(3 * 1.875 / 2.0, rel=1e-2)
    np.testing.assert_array_equal(faded.column("f_z"), G)
    assert starts_mid_manoeuvre(faded) is None
    assert "faded in" in faded.notes[-1]
    assert fade_in(trace, 0.0) is trace


def test_fade_in_prepend_keeps_the_recording():
    trace = _trace(lambda t: -3.0 + 0.5 * np.sin(t))
    faded = fade_in(trace, 1.5, prepend=True)
    assert faded.n_samples == trace.n_samples + 150
    np.testing.assert_array_equal(faded.motion[150:], trace.motion)
    np.testing.assert_allclose(faded.time_s[150:], trace.time_s + 1.5, atol=1e-12)
    lead = faded.column("f_y")[:151]
    assert lead[0] == 0.0 and (np.diff(lead) <= 0).all()
    assert starts_mid_manoeuvre(faded) is None


def test_prepare_start_warns_or_fades():
    braking, rest = _trace(-3.0), _trace(0.0)
    with pytest.warns(MidManoeuvreWarning, match="trace 't' starts mid-manoeuvre"):
        kept = prepare_start(braking)
    np.testing.assert_array_equal(kept.motion, braking.motion)
    assert "mid-manoeuvre" in kept.notes[-1]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert prepare_start(rest) is rest
        faded = prepare_start(braking, 2.0)
    assert faded.column("f_y")[0] == 0.0


@pytest.mark.parametrize("duration", [-1.0, float("nan"), 10.0])
def test_fade_in_bad_duration(duration):
    with pytest.raises(ConfigError, match="fade-in"):
        fade_in(_trace(-3.0), duration)


def test_fade_in_removes_the_false_cue_through_the_fmus():
    # a trace that starts mid-braking: the washout starts from neutral, so t = 0 is a step
    # for its filters; faded in over 3 s, the felt force has no jolt and the platform's
    # surge in the first 3 s is smaller (measured: jerk 19.7 -> 0.5 m/s^3, 0.18 -> 0.10 m)
    from mcatune.evaluation.evaluate import evaluate

    raw = _trace(-3.0, n=1001)
    out = {}
    for name, trace in (("raw", raw), ("faded", fade_in(raw, 3.0))):
        sig = evaluate({}, trace).signals()
        first = (sig["time"] <= 3.0).to_numpy()
        jerk = np.abs(np.diff(sig["felt_f_y"].to_numpy()[first])).max() / 0.01
        out[name] = (jerk, np.abs(sig["cmd_y"].to_numpy()[first]).max())
    assert out["faded"][0] < 0.1 * out["raw"][0]
    assert out["faded"][1] < 0.75 * out["raw"][1]


# --------------------------------------------------------------------------- summary, CLI


def test_gravity_check_verdicts():
    assert gravity_check(_trace(0.0))[0]
    t = np.arange(10) * 0.01
    for f_z, words in ((0.0, "gravity left out"), (1.0, "values in g"), (-G, "points down")):
        m = np.zeros((10, 6))
        m[:, 2] = f_z
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ok, _, text = gravity_check(trace_from_arrays(t, m, "x"))
        assert not ok and words in text


def test_summary_finds_the_trim_jolt():
    s = summarize(import_trace(JSBSIM_CSV))
    f_z = s.channels[MOTION.index("f_z")]
    assert f_z.maximum == pytest.approx(G * 5.21, rel=0.01)  # the doublet's pull, 5.2 g
    assert s.gravity_ok and s.mid_manoeuvre is not None
    w_y = s.channels[MOTION.index("w_y")]
    assert w_y.largest_step_time_s == pytest.approx(1.05, abs=0.03)  # the trim at 1 s


@pytest.mark.slow
def test_cli_trace_summary_plot_and_out(tmp_path, capsys):
    plot, out = tmp_path / "x.png", tmp_path / "x.csv"
    rc = main(["trace", str(XPLANE_TXT), "--fade-in", "2", "--plot", str(plot),
               "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "20 Hz" in text and "gravity: ok" in text and "Gload,axial" in text
    assert "start: at rest" in text and "before the fade-in: starts mid-manoeuvre" in text
    assert plot.stat().st_size > 10_000 and plot.read_bytes()[:4] == b"\x89PNG"
    back = load_trace(out)
    np.testing.assert_allclose(back.motion[0], REST, atol=1e-12)
    assert main(["trace", str(JSBSIM_CSV)]) == 0
    assert "start: WARNING: starts mid-manoeuvre" in capsys.readouterr().out
    # an existing output is kept unless --force
    assert main(["trace", str(XPLANE_TXT), "--out", str(out)]) == 2


def test_cli_trace_bad_input_exit_2_and_nothing_written(tmp_path, capsys):
    plot, out = tmp_path / "p.png", tmp_path / "o.csv"
    bad = _bad_value(tmp_path, "ay", "nan")
    mapping = _mapping(tmp_path, GOOD_MAPPING)
    rc = main(["trace", str(bad), "--mapping", str(mapping), "--plot", str(plot),
               "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "bad.csv: column 'ay' (f_y), data row 3" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "map.toml"]
    assert main(["trace", str(tmp_path / "none.csv")]) == 2
    assert "no such trace file" in capsys.readouterr().err
    assert main(["trace", str(XPLANE_TXT), "--plot", str(tmp_path / "p.jpg")]) == 2
