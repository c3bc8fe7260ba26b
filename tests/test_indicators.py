"""The paper's indicators against hand computations, degenerate cases, perception
thresholds, the ED "no clear delay" rule and the combination."""

from __future__ import annotations

import dataclasses
import math
import pickle

import numpy as np
import pytest

from mcatune.conventions import MOTION, G
from mcatune.errors import ConfigError
from mcatune.evaluation.fitness_spec import FitnessSpec
from mcatune.evaluation.indicators import (
    AAS_CAP,
    DEFAULT_ED_WINDOW_S,
    ED_MIN_CORRELATION,
    METRICS,
    NPC_CAP,
    ZERO_ATOL,
    FrameOnRead,
    IndicatorTable,
    aas,
    combine,
    delay_table,
    ed,
    estimated_delay_s,
    indicator_table,
    indicators,
    lagged_correlation,
    naad,
    npc,
    npc_from_pc,
    pearson,
    perceptibility,
    resolve_thresholds,
    stored_table,
)
from mcatune.perception import PERCEPTION_THRESHOLDS

DT = 0.01
T = np.arange(1000) * DT
RNG = np.random.default_rng(7)
# a broadband signal: its correlation has one clear peak, unlike a pure sine
X = np.convolve(RNG.standard_normal(T.size + 50), np.ones(25) / 25, mode="same")[: T.size]
DEG = math.pi / 180
W_Z = MOTION.index("w_z")


def _still(n: int = T.size) -> np.ndarray:
    """(n, 6) motion at rest: f_z = G, everything else 0."""
    m = np.zeros((n, 6))
    m[:, 2] = G
    return m


# ---- plain indicators (no threshold): the paper's formulas --------------------------------


def test_identical_signals_give_exactly_one():
    got = indicators(X, X.copy(), DT)
    assert got == {"NAAD": 1.0, "AAS": 1.0, "NPC": 1.0, "ED": 1.0}
    assert indicators(X, X.copy(), DT, threshold=0.1) == got


def test_naad_four_sample_hand_example():
    x = [1.0, -2.0, 4.0, 0.0]
    y = [0.5, -1.0, 3.0, 1.0]
    # sum|x - y| = 0.5 + 1 + 1 + 1 = 3.5; n = 4; |x_p| = 4 -> 1 + 3.5 / 16
    assert naad(x, y) == pytest.approx(1.0 + 3.5 / 16.0, abs=1e-15)
    # the peak is of |x|: a negative peak counts
    assert naad([-4.0, 1.0, 0.0, 2.0], [0.0, 1.0, 0.0, 2.0]) == pytest.approx(1.25)


def test_scaled_copy():
    for scale in (0.3, 2.5):
        y = scale * X
        assert aas(X, y) == pytest.approx(max(scale, 1 / scale), rel=1e-12)
        assert npc(X, y) == pytest.approx(1.0, abs=1e-12)
        assert ed(X, y, DT) == 1.0
        # NAAD: mean|x - s x| / peak|x| = |1 - s| mean|x| / peak|x|
        expected = 1 + abs(1 - scale) * np.mean(np.abs(X)) / np.max(np.abs(X))
        assert naad(X, y) == pytest.approx(expected, rel=1e-12)


def test_aas_hand_example():
    # c = mean|x| / mean|y| = (6/3) / (3/3) = 2
    assert aas([1.0, -2.0, 3.0], [0.5, -1.0, 1.5]) == pytest.approx(2.0)
    assert aas([0.5, -1.0, 1.5], [1.0, -2.0, 3.0]) == pytest.approx(2.0)


def test_npc_literal_reading_known_values():
    assert npc_from_pc(1.0) == 1.0
    assert npc_from_pc(0.0) == 1.5
    assert npc_from_pc(0.5) == pytest.approx(1 / 1.5 + 0.5)
    # the paper's Table 2 best NPC 1.0698 is PC = 0.755 under this reading
    assert npc_from_pc(0.755) == pytest.approx(1.0698, abs=5e-5)
    # PC -> -1: finite cap, continuous where it starts (PC = -0.9)
    assert npc_from_pc(-1.0) == NPC_CAP and math.isfinite(NPC_CAP)
    assert npc_from_pc(-0.9 + 1e-9) == pytest.approx(NPC_CAP, abs=1e-6)
    assert npc_from_pc(-0.5) == pytest.approx(2.5)
    pcs = np.linspace(-1, 1, 2001)
    values = np.array([npc_from_pc(p) for p in pcs])
    assert np.all(np.diff(values) <= 0)  # monotone: better correlation, lower NPC


def test_npc_of_signals():
    assert npc(X, -X) == NPC_CAP
    assert npc(X, 3 * X + 7) == pytest.approx(1.0)
    # by hand: dx = (-1, 0, 1), dy = (-1, 1, 0): sum dx dy = 1, sum dx^2 = sum dy^2 = 2
    assert pearson([1.0, 2.0, 3.0], [1.0, 3.0, 2.0]) == pytest.approx(0.5)
    assert npc([1.0, 2.0, 3.0], [1.0, 3.0, 2.0]) == pytest.approx(1 / 1.5 + 0.5)
    assert pearson(X, X**3) == pytest.approx(np.corrcoef(X, X**3)[0, 1], abs=1e-12)


def test_degenerate_cases_are_finite_and_documented():
    zero = np.zeros(T.size)
    const = np.full(T.size, 9.80665)
    both_zero = indicators(zero, zero, DT)
    assert both_zero == {"NAAD": 1.0, "AAS": 1.0, "NPC": 1.0, "ED": 1.0}
    x_zero = indicators(zero, X, DT)
    assert x_zero["NAAD"] == pytest.approx(1 + np.mean(np.abs(X)) / np.max(np.abs(X)))
    assert x_zero["AAS"] == AAS_CAP
    assert x_zero["NPC"] == 1.5
    assert x_zero["ED"] == 1.0 + 2.0
    y_zero = indicators(X, zero, DT)
    assert y_zero["NAAD"] == pytest.approx(1 + np.mean(np.abs(X)) / np.max(np.abs(X)))
    assert y_zero["AAS"] == AAS_CAP
    assert y_zero["NPC"] == 1.5
    assert y_zero["ED"] == 3.0
    # constant vehicle f_z against a felt f_z that varies (tilt): uncorrelated, finite
    c = indicators(const, const + 0.1 * X, DT)
    assert c["NPC"] == 1.5 and c["ED"] == 3.0
    assert c["NAAD"] == pytest.approx(1 + 0.1 * np.mean(np.abs(X)) / 9.80665)
    assert indicators(const, const.copy(), DT) == {"NAAD": 1.0, "AAS": 1.0, "NPC": 1.0, "ED": 1.0}
    for values in (x_zero, y_zero, c):
        assert all(np.isfinite(v) and v >= 1 for v in values.values())
    # noise at rounding level counts as zero, not as a signal
    assert indicators(zero, 1e-15 * X, DT)["AAS"] == 1.0


def test_aas_has_no_cliff_at_the_old_zero_tolerance():
    """The old AAS jumped from 1 to 1000 when a peak crossed ZERO_ATOL; now it moves
    continuously with the signal, plain or with a threshold."""
    zero = np.zeros(T.size)
    u = np.where(np.arange(T.size) % 2 == 0, 1.0, -1.0)  # mean|u| = peak|u| = 1
    below, above = aas(zero, 0.9 * ZERO_ATOL * u), aas(zero, 1.1 * ZERO_ATOL * u)
    assert below == 1.0 and above == pytest.approx(1.1)
    # the plain AAS grows continuously up to its cap (no jump anywhere on a fine sweep)
    scales = np.geomspace(0.5 * ZERO_ATOL, 1e-5, 400)
    plain = np.array([aas(zero, s * u) for s in scales])
    assert np.all(np.abs(np.diff(plain)) <= 0.05 * plain[1:])
    assert plain[-1] == AAS_CAP
    # with a threshold the same sweep is bounded by the ratio to the threshold
    th = 0.05
    amps = np.linspace(0, 3 * th, 301)
    perceived = np.array([aas(zero, a * u, threshold=th) for a in amps])
    assert np.max(np.abs(np.diff(perceived))) < 0.05
    assert perceived[-1] == pytest.approx(3.0)  # false cue of 3 thresholds: AAS 3


# ---- perception thresholds ----------------------------------------------------------------


def test_default_thresholds_are_the_documented_ones():
    assert resolve_thresholds() == PERCEPTION_THRESHOLDS
    assert PERCEPTION_THRESHOLDS["w_z"] == pytest.approx(3 * DEG)
    assert PERCEPTION_THRESHOLDS["f_x"] == PERCEPTION_THRESHOLDS["f_y"] == 0.17
    assert PERCEPTION_THRESHOLDS["f_z"] == 0.28
    assert resolve_thresholds("off") == dict.fromkeys(MOTION, 0.0)
    over = resolve_thresholds({"w_z": 0.01})
    assert over["w_z"] == 0.01 and over["f_x"] == 0.17


def test_perceptibility_ramp():
    u = np.sin(2 * np.pi * 0.2 * T)  # peak 1
    zero = np.zeros(T.size)
    th = 0.1
    assert perceptibility(0.9 * th * u, zero, th) == 0.0
    assert perceptibility(th * u, zero, th) == pytest.approx(0.0, abs=1e-6)
    assert perceptibility(zero, 1.5 * th * u, th) == pytest.approx(0.5, abs=1e-6)
    assert perceptibility(2.0 * th * u, zero, th) == pytest.approx(1.0, abs=1e-6)
    assert perceptibility(zero, 7 * th * u, th) == 1.0
    assert perceptibility(zero, zero, 0.0) == 1.0  # perception off
    # rest value: 1 g of f_z is not a motion cue, its variation is
    assert perceptibility(np.full(T.size, G), G + 0.1 * u, 0.28, rest=G) == 0.0
    assert perceptibility(np.full(T.size, G), G + 0.6 * u, 0.28, rest=G) == 1.0


def _yaw_case(peak_rad_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Vehicle yawing as a 0.1 Hz sine of the given peak, platform perfectly still, every
    other DoF at rest on both sides (those cells are perfect)."""
    vehicle, felt = _still(), _still()
    vehicle[:, W_Z] = peak_rad_s * np.sin(2 * np.pi * 0.1 * T)
    return vehicle, felt


def test_sub_threshold_channel_contributes_nothing_and_the_same_channel_above_counts():
    spec = FitnessSpec()
    # the user's airliner: yaw rate at most 1 deg/s, not reproduced at all
    vehicle, felt = _yaw_case(1.0 * DEG)
    assert spec.fitness(vehicle, felt, DT) == 1.0
    plain = FitnessSpec(thresholds="off").fitness(vehicle, felt, DT)
    assert plain > 50  # the plain AAS of that one cell is the cap (the old dominance)
    # eight times larger (8 deg/s, above twice the 3 deg/s threshold): counts in full
    vehicle, felt = _yaw_case(8.0 * DEG)
    x = vehicle[:, W_Z]
    th = PERCEPTION_THRESHOLDS["w_z"]
    cells = {
        "NPC": 1.5,  # the felt yaw is constant: uncorrelated
        "NAAD": 1 + np.mean(np.abs(x)) / np.max(np.abs(x)),
        "AAS": np.mean(np.abs(x)) / th,  # felt mean 0 is floored at the threshold
    }
    expected = (15 + sum(cells.values())) / 18
    assert spec.fitness(vehicle, felt, DT) == pytest.approx(expected, rel=1e-9)
    assert expected > 1.05


def test_false_cue_above_threshold_still_raises_the_fitness():
    spec = FitnessSpec()
    vehicle, felt = _still(), _still()
    w_x = MOTION.index("w_x")
    felt[:, w_x] = 1.0 * DEG * np.sin(2 * np.pi * 0.3 * T)  # tilt rate under threshold
    assert spec.fitness(vehicle, felt, DT) == 1.0
    felt[:, w_x] *= 8.0  # 8 deg/s tilt rate: a false rotation cue
    table = spec.table(vehicle, felt, DT)
    y = felt[:, w_x]
    th = PERCEPTION_THRESHOLDS["w_x"]
    assert table.loc["w_x", "NPC"] == 1.5
    assert table.loc["w_x", "NAAD"] == pytest.approx(1 + np.mean(np.abs(y)) / th)
    assert table.loc["w_x", "AAS"] == pytest.approx(np.mean(np.abs(y)) / th)
    assert spec.fitness(vehicle, felt, DT) > 1.1


def test_perceived_indicators_are_continuous_across_the_threshold():
    """Every perceived indicator moves by a small step for a small step of amplitude."""
    base = X / np.max(np.abs(X))  # peak 1
    th = 0.1
    amps = np.linspace(0.0, 3 * th, 601)
    for metric in ("NAAD", "AAS", "NPC", "ED"):
        # vehicle fixed above threshold, felt a delayed, scaled copy growing from zero
        y_base = np.roll(base, 20)
        values = np.array(
            [indicators(0.15 * base, a * y_base, DT, (metric,), threshold=th)[metric]
             for a in amps]
        )
        assert np.all(np.isfinite(values))
        assert np.max(np.abs(np.diff(values))) < 0.1, metric
        # both signals growing together from below to above the threshold
        both = np.array(
            [indicators(a * base, 0.5 * a * y_base, DT, (metric,), threshold=th)[metric]
             for a in amps]
        )
        assert both[0] == 1.0 and np.max(np.abs(np.diff(both))) < 0.1, metric


def test_threshold_below_signal_leaves_the_paper_values():
    """Signals far above threshold read the paper's indicators unchanged."""
    y = 0.7 * np.roll(X, 12) + 0.05 * RNG.standard_normal(X.size)
    th = 0.01 * np.mean(np.abs(X))
    plain = indicators(X, y, DT)
    perceived = indicators(X, y, DT, threshold=th)
    assert perceived == pytest.approx(plain, rel=1e-12)


def test_thresholds_off_reproduces_the_plain_indicators():
    vehicle = np.column_stack([X, -X, G + 0.1 * X, 0.01 * X, np.roll(X, 3), 0.02 * X])
    felt = np.column_stack([0.5 * X, -X + 0.1, G + X, 0.0 * X, 0.8 * np.roll(X, 10), X])
    table = FitnessSpec(metrics=METRICS, thresholds="off").table(vehicle, felt, DT)
    for i, d in enumerate(MOTION):
        x, y = vehicle[:, i], felt[:, i]
        assert table.loc[d, "NAAD"] == naad(x, y)
        assert table.loc[d, "AAS"] == aas(x, y)
        assert table.loc[d, "NPC"] == npc(x, y)
        assert table.loc[d, "ED"] == ed(x, y, DT)
    # and by hand for one row: f_x felt = half the vehicle
    assert table.loc["f_x", "AAS"] == pytest.approx(2.0)
    assert table.loc["f_x", "NPC"] == pytest.approx(1.0)
    # w_x felt is 0: the plain AAS is the cap, the perceived one is 1 (both sub-threshold)
    assert table.loc["w_x", "AAS"] == AAS_CAP
    assert FitnessSpec(metrics=METRICS).table(vehicle, felt, DT).loc["w_x", "AAS"] == 1.0


def test_correlation_needs_perceptible_excursions_on_both_sides():
    th = 0.1
    u = np.sin(2 * np.pi * 0.25 * T)
    # a sustained cue reproduced exactly, with no perceptible variation: alike
    steady = np.full(T.size, 2.0) + 0.01 * u
    assert npc(steady, steady.copy(), threshold=th) == 1.0
    assert ed(steady, steady.copy(), DT, threshold=th) == 1.0
    # the felt copy has the vehicle's shape, but its excursions (0.05) are imperceptible:
    # no perceivable correlation, no perceivable delay (plain: a perfect PC of 1)
    x = 0.5 * u
    y = 0.05 * np.roll(u, 10)
    assert npc(x, y) < 1.01
    assert npc(x, y, threshold=th) == 1.5
    assert ed(x, y, DT, threshold=th) == 3.0
    # both excursions perceptible: the plain reading
    assert npc(x, 6 * y, threshold=th) == npc(x, 6 * y)
    assert ed(x, 6 * y, DT, threshold=th) == pytest.approx(1.1)


def test_f_z_perception_is_about_the_change_from_1_g():
    vehicle, felt = _still(), _still()
    felt[:, 2] = G * np.cos(2 * DEG * np.sin(2 * np.pi * 0.2 * T))  # tilt: cos loss only
    spec = FitnessSpec()
    assert FitnessSpec(thresholds="off").table(vehicle, felt, DT).loc["f_z", "NPC"] == 1.5
    assert spec.table(vehicle, felt, DT).loc["f_z", "NPC"] == 1.0
    felt[:, 2] = G + 0.8 * np.sin(2 * np.pi * 0.5 * T)  # heave false cue of 0.8 m/s^2
    assert spec.table(vehicle, felt, DT).loc["f_z", "NPC"] == 1.5


# ---- ED and "no clear delay" ---------------------------------------------------------------


@pytest.mark.parametrize("delay_samples", [1, 7, 40, 150])
def test_delayed_copy_gives_ed_one_plus_delay(delay_samples):
    y = np.concatenate([np.zeros(delay_samples), X[:-delay_samples]])  # y lags x
    assert estimated_delay_s(X, y, DT) == pytest.approx(delay_samples * DT)
    assert ed(X, y, DT) == pytest.approx(1.0 + delay_samples * DT)
    # and x lagging y is a negative shift, same ED
    assert estimated_delay_s(y, X, DT) == pytest.approx(-delay_samples * DT)
    assert ed(y, X, DT) == pytest.approx(1.0 + delay_samples * DT)


def test_delay_beyond_the_window_is_no_clear_delay():
    y = np.concatenate([np.zeros(150), X[:-150]])  # 1.5 s late
    assert math.isnan(estimated_delay_s(X, y, DT, window_s=1.0))  # best at the edge
    assert ed(X, y, DT, window_s=1.0) == 2.0  # 1 + window: the delay is at least that
    assert ed(X, y, DT, window_s=2.0) == pytest.approx(2.5)


def test_uncorrelated_or_flat_correlation_is_no_clear_delay():
    noise = np.convolve(RNG.standard_normal(T.size + 50), np.ones(25) / 25, "same")[: T.size]
    pc = lagged_correlation(X, noise, 200)
    assert np.nanmax(pc) < ED_MIN_CORRELATION  # independent signals: low everywhere
    assert math.isnan(estimated_delay_s(X, noise, DT))
    assert ed(X, noise, DT) == 3.0
    # a ramp against a ramp: correlation ~1 at every lag, no peak to read a delay from
    ramp = np.linspace(0, 1, T.size)
    assert math.isnan(estimated_delay_s(ramp, ramp**1.01, DT))


def test_periodic_signal_takes_the_peak_nearest_zero():
    x = np.sin(2 * np.pi * T)  # 1 s period, window 2 s contains several peaks
    y = np.sin(2 * np.pi * (T - 0.2))
    assert estimated_delay_s(x, y, DT) == pytest.approx(0.2)
    # a decaying start (like a washout transient) makes far peaks higher; still 0.2
    y2 = y * (1 - np.exp(-T / 1.0))
    pc = lagged_correlation(x, y2, 200)
    assert pc[200 + 120] > pc[200 + 20]
    assert estimated_delay_s(x, y2, DT) == pytest.approx(0.2)


def test_lagged_correlation_matches_direct_computation():
    y = np.roll(X, 5) + 0.3 * RNG.standard_normal(X.size)
    k_max = 30
    pc = lagged_correlation(X, y, k_max)
    for k in range(-k_max, k_max + 1):
        xs, ys = (X[: X.size - k], y[k:]) if k >= 0 else (X[-k:], y[: y.size + k])
        assert pc[k + k_max] == pytest.approx(np.corrcoef(xs, ys)[0, 1], abs=1e-10)
    assert np.argmax(pc) - k_max == 5


def test_next_fast_len_is_scipys():
    """The transform sizes written out (to spare the workers scipy.fft's import) are scipy's
    for every length up to 12,000 and at the one-hour trace's (360,000 samples)."""
    from scipy import fft

    from mcatune.evaluation.indicators import next_fast_len

    ns = [*range(1, 12_001), 359_999, 360_000, 360_400, 362_881]
    assert [next_fast_len(n) for n in ns] == [fft.next_fast_len(n) for n in ns]


def _scipy_lagged_correlation(x: np.ndarray, y: np.ndarray, max_lag: int) -> np.ndarray:
    """lagged_correlation as it was computed with scipy.fft (the reference kept for the
    test): the same sums, scipy's transforms."""
    from scipy import fft

    n = x.shape[0]
    x, y = x - x.mean(), y - y.mean()
    size = fft.next_fast_len(n + max_lag)
    xy = fft.irfft(np.conj(fft.rfft(x, size)) * fft.rfft(y, size), size)
    lags = np.arange(-max_lag, max_lag + 1)
    s_xy = xy[lags % size]
    c = {name: np.concatenate([[0.0], np.cumsum(v)])
         for name, v in (("x", x), ("xx", x * x), ("y", y), ("yy", y * y))}
    a, b = np.maximum(0, -lags), np.minimum(n, n - lags)
    m = (b - a).astype(float)
    sx, sxx = c["x"][b] - c["x"][a], c["xx"][b] - c["xx"][a]
    sy = c["y"][b + lags] - c["y"][a + lags]
    syy = c["yy"][b + lags] - c["yy"][a + lags]
    var_x, var_y = sxx - sx * sx / m, syy - sy * sy / m
    with np.errstate(invalid="ignore", divide="ignore"):
        pc = (s_xy - sx * sy / m) / np.sqrt(var_x * var_y)
    pc[(var_x <= m * ZERO_ATOL**2) | (var_y <= m * ZERO_ATOL**2)] = np.nan
    return np.clip(pc, -1.0, 1.0)


@pytest.mark.parametrize("trace", ["aircraft_c172_turns_climb.csv", "lap_gt_car.csv",
                                   "table2_sine.csv"])
def test_lagged_correlation_with_numpys_fft_equals_scipys_bit_for_bit(trace):
    """numpy's pocketfft gives the lagged correlations scipy.fft gave, bit for bit, on the
    bundled traces' channels against a filtered, delayed copy and against each other
    channel, at the verdict's window (2 s) and a short one; so the delays are the same."""
    from pathlib import Path

    from mcatune.signals.traces import load_trace

    root = Path(__file__).resolve().parents[1]
    tr = load_trace(root / "traces" / trace)
    m = tr.motion
    n = m.shape[0]
    k_max = min(int(DEFAULT_ED_WINDOW_S / tr.dt_s), n // 2, n - 2)
    felt = np.roll(np.apply_along_axis(np.convolve, 0, m, np.ones(9) / 9, mode="same"), 7,
                   axis=0)
    compared = 0
    for i in range(6):
        for y in (felt[:, i], m[:, (i + 1) % 6]):
            if np.ptp(m[:, i]) <= ZERO_ATOL or np.ptp(y) <= ZERO_ATOL:
                continue
            for k in (k_max, 13):
                ours = lagged_correlation(m[:, i], y, k)
                ref = _scipy_lagged_correlation(m[:, i], y, k)
                np.testing.assert_array_equal(ours, ref)
                compared += 1
    assert compared >= 2
    vehicle, shifted = m, np.roll(m, 7, axis=0)
    table = delay_table(vehicle, shifted, tr.dt_s)
    found = table.dropna().to_numpy()
    assert found.size > 0 and found == pytest.approx(np.full(found.size, 7 * tr.dt_s))


def test_delay_table_flags_no_clear_delay():
    vehicle = np.column_stack([X, X, G + X, X, X, X])
    felt = vehicle.copy()
    felt[:, 0] = np.concatenate([np.zeros(30), X[:-30]])  # f_x 0.3 s late
    felt[:, 1] = np.flip(X)  # f_y unrelated
    delays = delay_table(vehicle, felt, DT)
    assert list(delays.index) == list(MOTION)
    assert delays["f_x"] == pytest.approx(0.3)
    assert math.isnan(delays["f_y"])
    assert delays["f_z"] == 0.0
    table = indicator_table(vehicle, felt, DT, thresholds="off")
    assert table.loc["f_y", "ED"] == 3.0 and table.loc["f_x", "ED"] == pytest.approx(1.3)


def test_nan_input_gives_nan_not_a_finite_value():
    y = X.copy()
    y[500] = np.nan
    assert math.isnan(estimated_delay_s(X, y, DT))
    assert math.isnan(ed(X, y, DT))
    assert math.isnan(ed(X, y, DT, threshold=0.05))
    assert math.isnan(pearson(X, y))
    assert math.isnan(perceptibility(X, y, 0.1))
    for threshold in (0.0, 0.1):
        got = indicators(X, y, DT, threshold=threshold)
        assert all(math.isnan(v) for v in got.values())
    y[500] = np.inf
    assert all(math.isnan(v) for v in indicators(y, X, DT).values())
    vehicle, felt = _yaw_case(5 * DEG)
    felt[100, 0] = np.nan
    spec = FitnessSpec(metrics=METRICS)
    assert math.isnan(spec.fitness(vehicle, felt, DT))
    assert math.isnan(spec.combine(spec.table(vehicle, felt, DT)))


# ---- tables and combination ---------------------------------------------------------------


def test_indicator_table_shape_and_values():
    vehicle = np.column_stack([X * (k + 1) for k in range(6)])
    felt = vehicle * 0.5
    table = indicator_table(vehicle, felt, DT, thresholds="off")
    assert list(table.index) == list(MOTION)
    assert list(table.columns) == list(METRICS)
    np.testing.assert_allclose(table["AAS"], 2.0)
    np.testing.assert_allclose(table["NPC"], 1.0)
    np.testing.assert_allclose(table["ED"], 1.0)
    sub = indicator_table(vehicle, felt, DT, dofs=("f_y",), metrics=("NPC",))
    assert sub.shape == (1, 1) and sub.loc["f_y", "NPC"] == pytest.approx(1.0)


def _pair_6():
    vehicle = np.column_stack([X, -X, G + X**2, 0.1 * np.roll(X, 3), 0.2 * X, X])
    felt = np.column_stack(
        [0.5 * X, -X + 0.1, G + X, 0.1 * X, 0.16 * np.roll(X, 10), X + 0.2 * X**2]
    )
    return vehicle, felt


def _table():
    return indicator_table(*_pair_6(), DT)


def test_combine_arithmetic():
    table = _table()
    metrics, dofs = ("NPC", "NAAD", "AAS"), MOTION
    v = table.loc[list(dofs), list(metrics)].to_numpy()
    assert combine(table, metrics, dofs) == pytest.approx(v.mean())
    assert combine(table, metrics, dofs, mode="multiplicative") == pytest.approx(np.prod(v))
    # weights: per DoF, per metric and per cell multiply
    w = {"f_y": 2.0, "NPC": 3.0, "w_z.AAS": 0.0}
    grid = np.ones_like(v)
    grid[1, :] *= 2.0
    grid[:, 0] *= 3.0
    grid[5, 2] = 0.0
    assert combine(table, metrics, dofs, weights=w) == pytest.approx(
        np.sum(grid * v) / np.sum(grid)
    )
    assert combine(table, metrics, dofs, weights=w, mode="multiplicative") == pytest.approx(
        np.prod(v**grid)
    )
    assert combine(table, ("NPC",), ("f_y",)) == table.loc["f_y", "NPC"]


def test_combine_selects_by_label_as_loc_does_bit_for_bit():
    """combine() takes the cells of a table by position (not .loc, ten times slower): for
    subsets and reorderings of a full table (the verdict's gain shares), the same number as
    the weighted mean and product of .loc's selection, bit for bit."""
    from mcatune.evaluation.indicators import combine_array, weight_grid

    table = _table()
    w = {"f_y": 2.0, "NPC": 3.0, "w_z.AAS": 0.5}
    for metrics, dofs in ((("NPC", "NAAD", "AAS"), MOTION),
                          (("AAS", "NPC"), ("w_z", "f_x", "f_z")),
                          (("ED",), ("f_y",)),
                          (tuple(reversed(METRICS)), tuple(reversed(MOTION)))):
        v = table.loc[list(dofs), list(metrics)].to_numpy(dtype=float)
        for mode in ("additive", "multiplicative"):
            want = combine_array(v, weight_grid(w, dofs, metrics), mode)
            assert combine(table, metrics, dofs, weights=w, mode=mode) == want


def test_combined_value_is_at_least_one_and_one_when_perfect():
    assert combine(_table()) >= 1.0
    perfect = indicator_table(np.column_stack([X] * 6), np.column_stack([X] * 6), DT)
    assert combine(perfect, METRICS) == 1.0
    assert combine(perfect, METRICS, mode="multiplicative") == 1.0


def test_fitness_spec_default_is_papers_final_test_and_equals_the_table():
    spec = FitnessSpec()
    assert spec.metrics == ("NPC", "NAAD", "AAS")
    assert spec.dofs == MOTION and spec.mode == "additive" and spec.weights is None
    assert spec.thresholds == PERCEPTION_THRESHOLDS
    vehicle, felt = _pair_6()
    table = spec.table(vehicle, felt, DT)
    assert spec.fitness(vehicle, felt, DT) == pytest.approx(table.to_numpy().mean(), rel=1e-14)
    weighted = FitnessSpec(
        metrics=["NPC", "ED"],
        dofs=["f_y", "w_x"],
        weights={"ED": 0.5},
        mode="multiplicative",
        ed_window_s=1.0,
        thresholds={"w_x": 0.02},
    )
    t2 = weighted.table(vehicle, felt, DT)
    assert weighted.fitness(vehicle, felt, DT) == pytest.approx(
        np.prod(t2["NPC"]) * np.prod(t2["ED"] ** 0.5)
    )
    for s in (spec, weighted, FitnessSpec(thresholds="off", metrics=METRICS)):
        assert s.fitness(vehicle, felt, DT) == pytest.approx(
            s.combine(s.table(vehicle, felt, DT)), rel=1e-14
        )
    assert pickle.loads(pickle.dumps(weighted)) == weighted
    assert hash(weighted) == hash(pickle.loads(pickle.dumps(weighted)))
    assert weighted.thresholds["w_x"] == 0.02 and weighted.thresholds["w_y"] == 3 * DEG


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"metrics": ("NPC", "RMS")}, "RMS"),
        ({"dofs": ("f_y", "yaw")}, "yaw"),
        ({"metrics": ()}, "metric"),
        ({"dofs": ("f_y", "f_y")}, "twice"),
        ({"mode": "sum"}, "sum"),
        ({"ed_window_s": 0.0}, "ed_window_s"),
        ({"weights": {"surge": 1.0}}, "surge"),
        ({"weights": {"NPC": -1.0}}, "NPC"),
        ({"weights": {"NPC": 0.0, "NAAD": 0.0, "AAS": 0.0}}, "zero"),
        ({"thresholds": {"r_z": 0.05}}, "r_z"),
        ({"thresholds": {"w_z": -0.05}}, "w_z"),
        ({"thresholds": {"f_x": float("nan")}}, "f_x"),
        ({"thresholds": {"f_y": float("inf")}}, "f_y"),
        ({"thresholds": {"f_z": "0.3"}}, "f_z"),
        ({"thresholds": {"w_x": True}}, "w_x"),
        ({"thresholds": "none"}, "thresholds"),
        ({"thresholds": 0.05}, "thresholds"),
        ({"compare": "percieved"}, "percieved"),
        ({"compare": None}, "compare"),
    ],
)
def test_fitness_spec_validation_names_the_culprit(kwargs, word):
    with pytest.raises(ConfigError, match=word):
        FitnessSpec(**kwargs)


def test_fitness_spec_from_a_config_table():
    spec = FitnessSpec(**{"metrics": ["NPC"], "dofs": ["f_y"]})
    assert spec.metrics == ("NPC",) and spec.dofs == ("f_y",)
    with pytest.raises(ConfigError, match="metricz"):
        FitnessSpec(**{"metricz": ["NPC"]})
    # the run config's [fitness] thresholds: one DoF overridden, or perception off
    one = FitnessSpec(**{"thresholds": {"w_z": 0.01}})
    vehicle, felt = _yaw_case(1.0 * DEG)  # 1 deg/s = 1.75 x 0.01 rad/s: now perceptible
    assert one.fitness(vehicle, felt, DT) > 1.01
    off = FitnessSpec(**{"thresholds": "off"})
    assert off.thresholds == dict.fromkeys(MOTION, 0.0)


def test_fitness_spec_compare_field():
    """compare: default "felt", validated, part of equality, picklable, a config key."""
    assert FitnessSpec().compare == "felt"
    perceived = FitnessSpec(**{"compare": "perceived"})
    assert perceived.compare == "perceived"
    assert perceived != FitnessSpec() and perceived == FitnessSpec(compare="perceived")
    assert pickle.loads(pickle.dumps(perceived)) == perceived
    assert FitnessSpec(compare="felt") == FitnessSpec()


def test_unknown_names_in_functions():
    with pytest.raises(ConfigError, match="XYZ"):
        indicators(X, X, DT, metrics=("XYZ",))
    with pytest.raises(ConfigError, match="f_q"):
        combine(_table(), dofs=("f_q",))
    with pytest.raises(ValueError, match="threshold"):
        naad(X, X, threshold=-1.0)


def _reference_channel(x, y, th, rest):
    """NPC, NAAD, AAS of one channel written out from the module docstring, one numpy call
    at a time (the per-channel reference of the vectorised table)."""
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        return [math.nan] * 3
    ramp = (lambda v: 1.0) if th == 0 else (lambda v: min(max(v / th - 1.0, 0.0), 1.0))
    s = ramp(max(np.max(np.abs(x - rest)), np.max(np.abs(y - rest))))
    if s == 0:
        return [1.0, 1.0, 1.0]
    dx, dy = x - np.mean(x), y - np.mean(y)
    rx, ry = ramp(np.max(np.abs(dx))), ramp(np.max(np.abs(dy)))
    w11, w00 = min(rx, ry), 1.0 - max(rx, ry)
    pc = 0.0
    if w11 > 0:
        pc = 0.0 if min(np.ptp(dx), np.ptp(dy)) <= ZERO_ATOL else \
            np.sum(dx * dy) / math.sqrt(np.sum(dx * dx) * np.sum(dy * dy))
    v_npc = npc_from_pc(w11 * pc + w00)
    floor = th if th > 0 else ZERO_ATOL
    v_naad = 1.0 + np.mean(np.abs(x - y)) / max(np.max(np.abs(x)), floor)
    c = max(np.mean(np.abs(x)), floor) / max(np.mean(np.abs(y)), floor)
    v_aas = min(max(c, 1.0 / c), AAS_CAP)
    return [1.0 + s * (v - 1.0) for v in (v_npc, v_naad, v_aas)]


@pytest.mark.parametrize("felt_order", ["C", "F"])
def test_the_six_channels_at_once_equal_the_per_channel_reference(felt_order):
    """All channels in one pass of each reduction (rows of the signals) give what the
    formulas give channel by channel, within 1e-12: a strong channel, one below threshold,
    one half perceptible, one steady, f_z about G, one NaN; either memory order."""
    n = 3000
    t = np.arange(n) * DT
    vehicle = np.column_stack([
        2.0 * np.sin(1.3 * t), 0.05 * np.sin(0.7 * t), 0.3 * np.sin(0.5 * t) + 0.01,
        np.full(n, 0.02), 0.4 * np.cos(2.0 * t), 0.08 * np.sin(3.0 * t)])
    vehicle[:, 2] += G
    felt = vehicle * 0.6 + 0.02 * RNG.standard_normal(vehicle.shape)
    felt[:, 3] = 0.01 * np.sin(t)
    felt[:, 5] = np.roll(felt[:, 5], 40)
    felt = np.asarray(felt, order=felt_order)
    spec = FitnessSpec()
    table = spec.table(vehicle, felt, DT)
    for i, dof in enumerate(MOTION):
        th, rest = PERCEPTION_THRESHOLDS[dof], G if dof == "f_z" else 0.0
        expected = _reference_channel(vehicle[:, i], felt[:, i], th, rest)
        np.testing.assert_allclose(table.loc[dof, ["NPC", "NAAD", "AAS"]], expected,
                                   rtol=1e-12, atol=0)
    plain = FitnessSpec(thresholds="off").table(vehicle, felt, DT)
    for i, dof in enumerate(MOTION):
        np.testing.assert_allclose(plain.loc[dof, ["NPC", "NAAD", "AAS"]],
                                   _reference_channel(vehicle[:, i], felt[:, i], 0.0, 0.0),
                                   rtol=1e-12, atol=0)
    broken = felt.copy()
    broken[17, 4] = np.nan
    row = spec.table(vehicle, broken, DT).loc["w_y"]
    assert row.isna().all() and spec.table(vehicle, broken, DT).drop("w_y").notna().all().all()


def test_the_spec_combines_its_own_table_directly_and_any_other_by_label():
    """FitnessSpec.combine of its own table (the fast path) equals the hot-path fitness
    bit for bit, and equals combine() of the same table with rows and columns reordered
    (the labelled path)."""
    vehicle = RNG.standard_normal((500, 6))
    felt = 0.7 * vehicle + 0.1 * RNG.standard_normal((500, 6))
    spec = FitnessSpec(weights={"f_x": 2.0, "NPC": 0.5, "w_z.AAS": 3.0})
    table = spec.table(vehicle, felt, DT)
    assert spec.combine(table) == spec.fitness(vehicle, felt, DT)
    shuffled = table.loc[list(reversed(MOTION)), ["AAS", "NPC", "NAAD"]]
    assert spec.combine(shuffled) == pytest.approx(spec.combine(table), rel=1e-15)
    table.index.name = "renamed"  # a table's labels are its own
    assert spec.table(vehicle, felt, DT).index.name == "dof"


def test_indicator_cells_are_the_frame_and_combine_the_same_bit_for_bit():
    """What an evaluation computes without pandas (FitnessSpec.cells, an IndicatorTable)
    is :func:`indicator_table`'s frame cell for cell, its dict the frame's
    ``to_dict(orient="index")``, and the spec combines both to the same number."""
    from mcatune.evaluation.indicators import IndicatorTable, indicator_table

    rng = np.random.default_rng(3)
    t = np.arange(2001) * 0.01
    vehicle = np.column_stack([np.sin(t * (k + 1)) for k in range(6)]) + [0, 0, G, 0, 0, 0]
    felt = 0.7 * vehicle + 0.05 * rng.normal(size=vehicle.shape)
    spec = FitnessSpec(metrics=["NPC", "NAAD", "AAS", "ED"], dofs=["f_x", "f_z", "w_y"])
    cells = spec.cells(vehicle, felt, 0.01)
    frame = indicator_table(vehicle, felt, 0.01, spec.dofs, spec.metrics,
                            thresholds=spec.thresholds)
    assert isinstance(cells, IndicatorTable)
    assert cells.to_frame().equals(frame) and cells.to_frame().index.name == "dof"
    assert cells.to_dict() == frame.to_dict(orient="index")
    assert spec.combine(cells) == spec.combine(frame) == spec.fitness(vehicle, felt, 0.01)
    assert IndicatorTable.of(frame).to_frame().equals(frame)
    other = FitnessSpec(metrics=["NPC"], dofs=["f_z"])  # a sub-table: by labels
    assert other.combine(cells) == other.combine(frame) == frame.loc["f_z", "NPC"]
    again = pickle.loads(pickle.dumps(cells))
    assert np.array_equal(again.values, cells.values) and again.dofs == cells.dofs


@dataclasses.dataclass
class _Held:
    """A result-like dataclass with a FrameOnRead field between two plain ones."""

    before: int
    indicators: object = FrameOnRead()
    after: float = 0.0


def test_a_frame_on_read_field_holds_the_cells_until_it_is_read():
    """The field keeps the numpy cells (what a worker pickles: no pandas object in it), reads
    as their DataFrame, built once, and is a required field like any other."""
    cells = IndicatorTable(np.array([[1.0, 1.5], [2.0, 1.25]]), ("f_x", "w_z"), ("NPC", "AAS"))
    held = _Held(1, cells, 2.0)
    assert stored_table(held) is cells
    blob = pickle.dumps(held)
    assert b"pandas" not in blob
    frame = held.indicators
    assert frame.equals(cells.to_frame()) and held.indicators is frame  # built once
    assert stored_table(held) is frame and stored_table(held, "before") == 1
    again = pickle.loads(blob)
    assert isinstance(stored_table(again), IndicatorTable)
    assert again.indicators.equals(frame)
    with pytest.raises(TypeError):
        _Held(1)  # no default: the cells are required
    assert not hasattr(_Held.__new__(_Held), "indicators")
