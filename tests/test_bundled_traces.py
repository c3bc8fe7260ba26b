"""The traces bundled in traces/: format, physics (signs, peaks, smoothness), reproducibility.

Each check is one a broken generator could fail: a sign slip in an axis conversion, a
trim jolt left in, a step in a pedal input, a script whose output drifted from the CSV.
"""

from __future__ import annotations

import importlib.util
import sys
import warnings
from pathlib import Path
from types import ModuleType

import numpy as np
import pandas as pd
import pytest

from mcatune.conventions import MOTION, G

TRACES = Path(__file__).resolve().parent.parent / "traces"
SINE = TRACES / "table2_sine.csv"
LAP = TRACES / "lap_gt_car.csv"
AIRCRAFT = TRACES / "aircraft_c172_turns_climb.csv"
ALL = [SINE, LAP, AIRCRAFT]
DT_S = 0.01


def _read(path: Path) -> pd.DataFrame:
    return pd.read_csv(path)


def _script(name: str) -> ModuleType:
    """Import traces/<name>.py (traces/ is not a package)."""
    spec = importlib.util.spec_from_file_location(name, TRACES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while being defined
    spec.loader.exec_module(module)
    return module


def _assert_same(made: pd.DataFrame, path: Path) -> None:
    """A regenerated trace equals the CSV to the CSV's 6 significant digits."""
    stored = _read(path)
    assert list(made.columns) == list(stored.columns)
    assert len(made) == len(stored)
    for col in stored.columns:
        scale = max(float(np.abs(stored[col]).max()), 1e-3)
        np.testing.assert_allclose(made[col], stored[col], rtol=1e-5, atol=1e-5 * scale)


def _jerk(df: pd.DataFrame, cols: tuple[str, ...]) -> np.ndarray:
    """Largest finite-difference rate of change of each column (per second)."""
    return np.abs(np.diff(df[list(cols)].to_numpy(), axis=0)).max(axis=0) / DT_S


def _spike(df: pd.DataFrame, cols: tuple[str, ...]) -> np.ndarray:
    """Largest one-sample departure from the mean of the two neighbours."""
    x = df[list(cols)].to_numpy()
    return np.abs(x[1:-1] - 0.5 * (x[:-2] + x[2:])).max(axis=0)


# --- format ------------------------------------------------------------------------


@pytest.mark.parametrize("path", ALL, ids=lambda p: p.name)
def test_format_columns_uniform_time_finite(path: Path) -> None:
    df = _read(path)
    assert list(df.columns) == ["time", *MOTION]
    t = df["time"].to_numpy()
    assert t[0] == 0.0
    np.testing.assert_allclose(np.diff(t), DT_S, atol=1e-9)
    assert np.isfinite(df.to_numpy()).all()
    assert path.stat().st_size < 3_000_000


@pytest.mark.parametrize("path", ALL, ids=lambda p: p.name)
def test_loader_accepts_bundled_trace(path: Path) -> None:
    from mcatune.signals import traces
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no resampling, no "f_z far from G" warning
        trace = traces.load_trace(path)
    df = _read(path)
    np.testing.assert_allclose(trace.time_s, df["time"], atol=1e-9)
    np.testing.assert_allclose(trace.motion, df[list(MOTION)].to_numpy())


# --- the paper's Table 2 sine ----------------------------------------------------------


def test_sine_is_table2_input() -> None:
    df = _read(SINE)
    t = df["time"].to_numpy()
    assert len(t) == 1001 and t[-1] == pytest.approx(10.0)  # 0..10 s inclusive
    np.testing.assert_allclose(df["f_y"], 3.0 * np.sin(2.0 * np.pi * t), atol=1e-5)
    np.testing.assert_allclose(df["f_z"], G, rtol=1e-6)
    for col in ("f_x", "w_x", "w_y", "w_z"):
        assert (df[col] == 0.0).all()


def test_sine_script_reproduces_csv() -> None:
    _assert_same(_script("make_sine").make_sine(), SINE)


# --- the race-car lap ---------------------------------------------------------------


@pytest.fixture(scope="module")
def lap() -> pd.DataFrame:
    return _read(LAP)


def test_lap_length_and_rest_at_both_ends(lap: pd.DataFrame) -> None:
    assert 90.0 <= lap["time"].iloc[-1] <= 120.0
    for part in (lap.iloc[:150], lap.iloc[-150:]):  # 1.5 s at rest, level
        np.testing.assert_allclose(part["f_z"], G, atol=1e-3)
        assert np.abs(part[["f_x", "f_y", "w_x", "w_y", "w_z"]].to_numpy()).max() < 1e-3


def test_lap_closed_clockwise_circuit_turns_minus_360_deg(lap: pd.DataFrame) -> None:
    # body yaw rate ~ heading rate (roll/pitch below 1 deg): the loop's heading change
    turned_deg = np.degrees(lap["w_z"].sum() * DT_S)
    assert turned_deg == pytest.approx(-360.0, abs=3.0)


def test_lap_left_turn_pushes_left_specific_force(lap: pd.DataFrame) -> None:
    # left turn: w_z > 0, centripetal acceleration to the left (-X), so f_x < 0
    left, right = lap["w_z"] > 0.2, lap["w_z"] < -0.2
    assert left.sum() > 200 and right.sum() > 200
    assert (lap.loc[left, "f_x"] < 0.0).all()
    assert (lap.loc[right, "f_x"] > 0.0).all()
    # and the steady-state relation a = v * r gives plausible speeds (10..70 m/s)
    speed = -lap.loc[left, "f_x"] / lap.loc[left, "w_z"]
    assert 10.0 < speed.min() and speed.max() < 70.0
    # body roll: a left turn rolls the car right side down, a positive roll rate at entry
    assert np.corrcoef(np.gradient(lap["f_x"]), lap["w_y"])[0, 1] < -0.5


def test_lap_launch_forward_and_braking_before_corners(lap: pd.DataFrame) -> None:
    moving = np.nonzero(np.abs(lap["f_y"].to_numpy()) > 0.5)[0][0]
    assert lap["f_y"].iloc[moving] > 0.0  # the first motion from rest: accelerating
    f_y, w_z = lap["f_y"].to_numpy(), np.abs(lap["w_z"].to_numpy())
    # every hard deceleration (f_y < -10 m/s^2, braking) is followed by a corner
    starts = np.nonzero((f_y[1:] < -10.0) & (f_y[:-1] >= -10.0))[0] + 1
    assert len(starts) >= 6
    for i in starts:
        assert w_z[i : i + 400].max() > 0.15, f"braking at t={i * DT_S:.1f} s leads nowhere"


def test_lap_peaks_plausible_for_gt_car(lap: pd.DataFrame) -> None:
    g_lat = np.abs(lap["f_x"]).max() / G
    assert 1.2 < g_lat < 1.8
    assert 1.4 < -lap["f_y"].min() / G < 2.2  # braking with downforce
    assert 0.4 < lap["f_y"].max() / G < 1.0  # traction / power limited
    assert 0.9 * G < lap["f_z"].min() and lap["f_z"].max() < 1.1 * G
    assert 0.5 < np.abs(lap["w_z"]).max() < 1.5
    assert np.abs(lap[["w_x", "w_y"]].to_numpy()).max() < np.radians(10.0)


def test_lap_smooth_no_steps_or_spikes(lap: pd.DataFrame) -> None:
    assert (_jerk(lap, ("f_x", "f_y", "f_z")) < 150.0).all()  # m/s^3 (~15 g/s)
    assert (_jerk(lap, ("w_x", "w_y", "w_z")) < 3.0).all()  # rad/s^2
    assert (_spike(lap, ("f_x", "f_y", "f_z")) < 0.2).all()


@pytest.mark.slow
def test_lap_script_reproduces_csv() -> None:
    _assert_same(_script("make_lap").simulate(), LAP)


# --- the aircraft manoeuvre -------------------------------------------------------


@pytest.fixture(scope="module")
def aircraft() -> pd.DataFrame:
    return _read(AIRCRAFT)


def test_aircraft_level_flight_reads_plus_g(aircraft: pd.DataFrame) -> None:
    for part in (aircraft[aircraft["time"] < 10.0], aircraft[aircraft["time"] > 90.0]):
        assert np.abs(part[["w_x", "w_y", "w_z"]].to_numpy()).max() < 0.01  # wings level
        assert part["f_z"].mean() == pytest.approx(G, abs=0.3)
        # level flight, small nose-up attitude: f_y = G sin(theta) > 0, a few degrees
        assert 0.0 < part["f_y"].mean() < G * np.sin(np.radians(6.0))


def test_aircraft_right_turn_yaws_negative_and_rolls_right(aircraft: pd.DataFrame) -> None:
    t = aircraft["time"]
    first = aircraft[(t >= 5.0) & (t < 48.0)]  # heading +90 deg (JSBSim: right turn)
    second = aircraft[(t >= 48.0) & (t < 95.0)]  # heading -90 deg (left turn)
    turned_1 = np.degrees(first["w_z"].sum() * DT_S)
    turned_2 = np.degrees(second["w_z"].sum() * DT_S)
    # body yaw rate integrates to ~ heading change * cos(bank ~20 deg)
    assert -95.0 < turned_1 < -70.0 and 70.0 < turned_2 < 95.0
    entry = aircraft[(t >= 10.0) & (t < 20.0)]
    assert entry["w_y"].max() > 0.02 and entry["w_y"].min() > -0.005  # right wing down
    turning = aircraft[np.abs(aircraft["w_z"]) > 0.05]
    assert (turning["f_z"] > G).all()  # banked turn: load factor above 1
    # coordinated flight: the side force stays small
    assert np.abs(aircraft["f_x"]).max() < 0.3


def test_aircraft_smooth_no_trim_jolt(aircraft: pd.DataFrame) -> None:
    assert (_jerk(aircraft, ("f_x", "f_y", "f_z")) < 5.0).all()  # m/s^3
    assert (_jerk(aircraft, ("w_x", "w_y", "w_z")) < 0.5).all()  # rad/s^2
    assert (_spike(aircraft, ("f_x", "f_y", "f_z")) < 0.02).all()
    assert 0.8 * G < aircraft["f_z"].min() and aircraft["f_z"].max() < 1.25 * G


@pytest.mark.slow
def test_aircraft_script_reproduces_csv() -> None:
    # jsbsim is a dev dependency (pyproject.toml): no skip, a missing install must fail
    module = _script("make_aircraft")
    _assert_same(module.to_project_axes(module.fly()), AIRCRAFT)
