"""The paper's objective indicators (Casas et al. 2016, eqs. 1-6), perception thresholds and
their combination.

x is the vehicle signal, y the signal felt on the platform, n samples. Every indicator is
>= 1, and 1 is perfect. The readings of the garbled PDF equations, the thresholds and their
sources, and every degenerate case are explained in ``docs/indicators.md``; in short:

- ``NAAD = 1 + mean|x - y| / peak|x|`` (eq. 1).
- ``AAS = max(c, 1/c)``, ``c = mean|x| / mean|y|`` (eqs. 2-3: the ratio of the mean absolute
  values, not a mean of point ratios, which is undefined wherever y crosses zero).
- ``NPC = 1 / (1 + PC) + 1/2`` (eq. 4 read literally: 1 at PC = 1, 1.5 at PC = 0, capped
  at :data:`NPC_CAP` as PC -> -1), PC the Pearson correlation of x and y (eq. 5).
- ``ED = 1 + |delta|`` (eq. 6), delta (s) the shift of x that maximises the Pearson
  correlation with y, searched over whole samples in ``+-window``; where the correlation
  has no clear peak, ED is ``1 + window`` and :func:`estimated_delay_s` returns NaN.

Perception (per DoF threshold ``th`` > 0, the default in tables and the fitness): below
threshold a difference is imperceptible. ``AAS`` uses ``c = max(mean|x|, th) / max(mean|y|,
th)``, ``NAAD`` divides by ``max(peak|x|, th)``, and every indicator v of the channel becomes
``1 + s (v - 1)`` with the perceptibility ``s = clip(p / th - 1, 0, 1)``, p the larger peak
of |x - rest| and |y - rest| (rest: the value at rest, G for f_z). A channel whose signals
both stay below threshold reads exactly 1; one reaching twice the threshold counts in full,
so a false cue (vehicle 0, felt above threshold) still counts. NPC and ED, which compare
shapes at any scale, read the correlation only where both signals' excursions about their
means are perceptible (both steady: alike; one steady: uncorrelated). Continuous in the
signals; ``th = 0`` is the plain paper indicator. Defaults: :data:`PERCEPTION_THRESHOLDS`.

NaN (or infinite) samples give NaN indicators and a NaN fitness: a failed simulation is
never scored as a finite value (the optimizers rank NaN as worst).

Combination (:func:`combine`): over the selected DoFs and metrics, additive (weighted
mean) or multiplicative (product, weights as exponents). The paper's final test used the
equally weighted additive combination of NPC, NAAD and AAS: :class:`FitnessSpec`'s default.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from mcatune.conventions import MOTION, REST_VALUES
from mcatune.errors import ConfigError
from mcatune.perception import PERCEPTION_THRESHOLDS

if TYPE_CHECKING:  # pandas only where a frame is built: a worker never imports it
    import pandas as pd

METRICS = ("NAAD", "AAS", "NPC", "ED")
"""The indicators, in table column order."""

MODES = ("additive", "multiplicative")

ZERO_ATOL = 1e-9
"""A signal whose peak |value| (or peak-to-peak range, for 'constant') is at most this
(m/s^2 or rad/s) is treated as zero (constant): far below perception thresholds and far
above double rounding noise. Also the floor of the plain AAS ratio (no threshold)."""

AAS_CAP = 1e3
"""Upper bound of AAS (reached only without perception, when one signal is ~zero)."""

NPC_CAP = 10.5
"""Upper bound of NPC: ``1 / (1 + PC) + 1/2`` for PC <= -0.9 (an inverted cue). The
literal eq. 4 is infinite at PC = -1; the cap keeps it finite and continuous."""

NPC_UNCORRELATED = 1.5
"""NPC when one signal is constant (PC taken as 0, uncorrelated)."""

DEFAULT_ED_WINDOW_S = 2.0
"""Default half-width (s) of the ED search window."""

ED_MIN_CORRELATION = 0.5
"""A delay is read only where the best lagged correlation is at least this (a quarter of
the variance explained); below, the peak is noise and there is "no clear delay"."""

ED_MIN_PROMINENCE = 0.01
"""The best lagged correlation must exceed the window's lowest by at least this; a flatter
curve has "no clear delay"."""

ED_PEAK_TOLERANCE = 0.05
"""Interior peaks of the lagged correlation within this of the best are equivalent (a
periodic signal has one per period, their heights differing by transients: 0.989 and 0.9995
on the bundled Table 2 sine); ED takes the one with the smallest |shift|."""

PERCEPTION_OFF = "off"
"""``FitnessSpec(thresholds="off")``: the plain paper indicators (every threshold 0)."""

def _pair(x: ArrayLike, y: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Two 1-D float arrays of the same length >= 2."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.ndim != 1 or x.shape != y.shape or x.shape[0] < 2:
        raise ValueError(f"x and y must be 1-D of equal length >= 2, got {x.shape}, {y.shape}")
    return x, y


def _finite(x: np.ndarray, y: np.ndarray) -> bool:
    return bool(np.isfinite(x).all() and np.isfinite(y).all())


def _check_threshold(threshold: float, rest: float) -> tuple[float, float]:
    th, rest = float(threshold), float(rest)
    if not (math.isfinite(th) and th >= 0) or not math.isfinite(rest):
        raise ValueError(f"need a finite threshold >= 0 and a finite rest, got {threshold}, {rest}")
    return th, rest


def _ramp(v: float, th: float) -> float:
    """0 up to th, 1 from 2 th, linear between; 1 when th is 0 (perception off)."""
    if th <= 0:
        return 1.0
    return min(max(v / th - 1.0, 0.0), 1.0)


def _s(peak_x: float, peak_y: float, th: float) -> float:
    """Perceptibility from the peaks of |x - rest| and |y - rest|."""
    return _ramp(max(peak_x, peak_y), th)


def perceptibility(x: ArrayLike, y: ArrayLike, threshold: float, rest: float = 0.0) -> float:
    """How perceptible a channel is, in [0, 1]: ``clip(p / threshold - 1, 0, 1)``.

    p is the larger of ``peak|x - rest|`` and ``peak|y - rest|``: 0 while both stay below
    the threshold, 1 from twice the threshold, linear between (continuous). 1 when
    ``threshold`` is 0 (perception off); NaN for non-finite input.
    """
    x, y = _pair(x, y)
    th, rest = _check_threshold(threshold, rest)
    if not _finite(x, y):
        return math.nan
    return _s(float(np.max(np.abs(x - rest))), float(np.max(np.abs(y - rest))), th)


def npc_from_pc(pc: float) -> float:
    """Eq. 4 read literally, ``1 / (1 + PC) + 1/2``, capped at :data:`NPC_CAP` (continuous).

    1 at PC = 1, 1.5 at PC = 0, 1.0698 at PC = 0.755 (the paper's Table 2 optimum).
    """
    return 0.5 + 1.0 / max(1.0 + float(pc), 1.0 / (NPC_CAP - 0.5))


def pearson(x: ArrayLike, y: ArrayLike) -> float:
    """Pearson correlation in [-1, 1]; 1 if both signals are constant, 0 if one is."""
    x, y = _pair(x, y)
    if not _finite(x, y):
        return math.nan
    return _pearson(x, y)


def _pearson(x: np.ndarray, y: np.ndarray) -> float:
    dx, dy = x - x.mean(), y - y.mean()
    return _pearson_centred(dx, dy, float(np.ptp(dx)), float(np.ptp(dy)))


def _pearson_centred(dx: np.ndarray, dy: np.ndarray, ptp_x: float, ptp_y: float) -> float:
    """Pearson correlation of centred signals with their ranges given (constant cases)."""
    cx, cy = ptp_x <= ZERO_ATOL, ptp_y <= ZERO_ATOL
    if cx or cy:
        return 1.0 if cx and cy else 0.0
    pc = float(dx @ dy) / float(np.sqrt((dx @ dx) * (dy @ dy)))
    return min(max(pc, -1.0), 1.0)


def next_fast_len(n: int) -> int:
    """The smallest ``2^a 3^b 5^c 7^d 11^e >= n``: the transform sizes pocketfft is fastest
    at, the same as ``scipy.fft.next_fast_len(n)`` (tests/test_indicators.py checks every n
    up to 12,000). Written here because importing scipy.fft for it (and for the transforms,
    which numpy's pocketfft computes bit for bit alike) costs every process that imports
    this module ~0.15 s of CPU (scipy.special, array-api-compat, numpy.f2py)."""
    best = 1 << max(0, int(n) - 1).bit_length()  # a power of two >= n
    f11 = 1
    while f11 < best:
        f7 = f11
        while f7 < best:
            f5 = f7
            while f5 < best:
                f3 = f5
                while f3 < best:
                    f2 = f3
                    while f2 < n:
                        f2 *= 2
                    best = min(best, f2)
                    f3 *= 3
                f5 *= 5
            f7 *= 7
        f11 *= 11
    return best


def lagged_correlation(x: ArrayLike, y: ArrayLike, max_lag: int) -> np.ndarray:
    """Pearson correlation of ``x[i]`` with ``y[i + k]`` over their overlap, k = -K..K.

    Returns (2K+1,) for lags ``k = -max_lag..max_lag``; positive k means y lags x. Lags
    whose overlap is constant in x or y give NaN. Sums come from one FFT
    cross-correlation plus cumulative sums, so the cost is O(n log n) for any K.
    """
    x, y = _pair(x, y)
    n = x.shape[0]
    k_max = int(max_lag)
    if not 0 <= k_max <= n - 2:
        raise ValueError(f"max_lag must be in [0, {n - 2}], got {max_lag}")
    x = x - x.mean()  # centring first keeps the one-pass variance formula accurate
    y = y - y.mean()
    size = next_fast_len(n + k_max)
    xy = np.fft.irfft(np.conj(np.fft.rfft(x, size)) * np.fft.rfft(y, size), size)
    lags = np.arange(-k_max, k_max + 1)
    s_xy = xy[lags % size]  # circular index: negative lags wrap to the end
    cx = np.concatenate([[0.0], np.cumsum(x)])
    cxx = np.concatenate([[0.0], np.cumsum(x * x)])
    cy = np.concatenate([[0.0], np.cumsum(y)])
    cyy = np.concatenate([[0.0], np.cumsum(y * y)])
    # overlap for lag k: x[a:b], y[a+k:b+k] with a = max(0, -k), b = min(n, n - k)
    a = np.maximum(0, -lags)
    b = np.minimum(n, n - lags)
    m = (b - a).astype(float)
    sx, sxx = cx[b] - cx[a], cxx[b] - cxx[a]
    sy, syy = cy[b + lags] - cy[a + lags], cyy[b + lags] - cyy[a + lags]
    cov = s_xy - sx * sy / m
    var_x = sxx - sx * sx / m
    var_y = syy - sy * sy / m
    floor = m * ZERO_ATOL**2
    with np.errstate(invalid="ignore", divide="ignore"):
        pc = cov / np.sqrt(var_x * var_y)
    pc[(var_x <= floor) | (var_y <= floor)] = np.nan
    return np.clip(pc, -1.0, 1.0)


def _max_lag(n: int, dt_s: float, window_s: float) -> int:
    return max(0, min(int(np.floor(window_s / dt_s + 1e-9)), n // 2, n - 2))


def estimated_delay_s(
    x: ArrayLike, y: ArrayLike, dt_s: float, window_s: float = DEFAULT_ED_WINDOW_S
) -> float:
    """The shift (s) of x that best correlates it with y (positive: y lags x), or NaN when
    there is no clear delay.

    Whole samples within ``+-window_s`` (capped at half the signal length). The delay is
    the interior local maximum of :func:`lagged_correlation` closest to zero shift among
    those within :data:`ED_PEAK_TOLERANCE` of the best (a periodic signal has several).
    NaN ("no clear delay") when: a signal is constant or not finite; the best correlation
    is below :data:`ED_MIN_CORRELATION`; the curve is flat (the best exceeds the lowest by
    less than :data:`ED_MIN_PROMINENCE`); or the best lies at the window edge with no
    interior peak as high (the true delay, if any, is at least the window).
    """
    x, y = _pair(x, y)
    if not dt_s > 0 or not window_s >= 0:
        raise ValueError(f"need dt_s > 0 and window_s >= 0, got {dt_s}, {window_s}")
    if not _finite(x, y) or float(np.ptp(x)) <= ZERO_ATOL or float(np.ptp(y)) <= ZERO_ATOL:
        return math.nan
    return _delay_s(x, y, dt_s, window_s)


def _delay_s(x: np.ndarray, y: np.ndarray, dt_s: float, window_s: float) -> float:
    """:func:`estimated_delay_s` for finite, non-constant signals."""
    k_max = _max_lag(x.shape[0], dt_s, window_s)
    pc = lagged_correlation(x, y, k_max)
    if np.all(np.isnan(pc)):
        return math.nan
    best = float(np.nanmax(pc))
    if best < ED_MIN_CORRELATION:
        return math.nan
    if k_max == 0:
        return 0.0
    if best - float(np.nanmin(pc)) < ED_MIN_PROMINENCE:
        return math.nan
    p = np.where(np.isnan(pc), -np.inf, pc)
    inner = p[1:-1]
    high = inner >= best - ED_PEAK_TOLERANCE
    peaks = np.flatnonzero((inner >= p[:-2]) & (inner >= p[2:]) & high)
    if peaks.size == 0:
        return math.nan
    lags = peaks + 1 - k_max
    return float(lags[np.argmin(np.abs(lags))] * dt_s)


def _channel(
    x: np.ndarray,
    y: np.ndarray,
    metrics: tuple[str, ...],
    dt_s: float,
    window_s: float,
    th: float,
    rest: float,
) -> list[float]:
    """The chosen indicators of one channel, perceived with threshold th (0: plain)."""
    values = _channels(x[None, :], y[None, :], metrics, dt_s, window_s,
                       np.array([th]), np.array([rest]))
    return [float(v) for v in values[0]]


def _channels(
    X: np.ndarray,
    Y: np.ndarray,
    metrics: tuple[str, ...],
    dt_s: float,
    window_s: float,
    th: np.ndarray,
    rest: np.ndarray,
) -> np.ndarray:
    """The chosen indicators (k, len(metrics)) of k channels at once: X, Y (k, n), one
    channel per row (contiguous rows are fastest), th and rest (k,).

    Every statistic is one numpy reduction over all k rows (along the rows, as the same
    reduction of each 1-D channel: the same numbers), with two (k, n) work arrays reused
    for |x|, |x - y| and the centred signals; the per-channel logic below is scalar."""
    if "ED" in metrics and not (dt_s > 0 and window_s >= 0):
        raise ValueError(f"need dt_s > 0 and window_s >= 0, got {dt_s}, {window_s}")
    k = X.shape[0]
    out = np.full((k, len(metrics)), math.nan)
    correlate = "NPC" in metrics or "ED" in metrics
    with np.errstate(invalid="ignore", over="ignore"):
        A, B = np.abs(X), np.abs(Y)
        peak_x, peak_y = A.max(axis=1), B.max(axis=1)
        # a max is finite exactly when every sample is (NaN propagates, inf stays inf)
        finite = np.isfinite(peak_x) & np.isfinite(peak_y)
        if "AAS" in metrics or "NAAD" in metrics:
            mean_ax, mean_ay = A.mean(axis=1), B.mean(axis=1)
        if "NAAD" in metrics:
            np.subtract(X, Y, out=A)
            np.abs(A, out=A)
            mean_diff = A.mean(axis=1)
        if correlate:
            mean_x, mean_y = X.mean(axis=1), Y.mean(axis=1)
            DX = np.subtract(X, mean_x[:, None], out=A)
            DY = np.subtract(Y, mean_y[:, None], out=B)
            hi_x, lo_x = DX.max(axis=1), DX.min(axis=1)
            hi_y, lo_y = DY.max(axis=1), DY.min(axis=1)
    for i in range(k):
        if not finite[i]:
            continue
        t, px, py = float(th[i]), float(peak_x[i]), float(peak_y[i])
        if t > 0:
            r = float(rest[i])
            if r == 0.0:
                s = _s(px, py, t)
            else:
                s = _s(float(np.max(np.abs(X[i] - r))), float(np.max(np.abs(Y[i] - r))), t)
            if s == 0.0:
                out[i] = 1.0
                continue
        else:
            s = 1.0
        ptp_x = ptp_y = w11 = w00 = math.nan
        if correlate:
            # Correlation and delay compare the excursions about the means: read where both
            # excursions are perceptible (weight w11); both steady reads as alike (w00: PC 1,
            # ED 1), one steady and one varying as uncorrelated (the rest: PC 0, ED 1 + window).
            hx, lx, hy, ly = float(hi_x[i]), float(lo_x[i]), float(hi_y[i]), float(lo_y[i])
            ptp_x, ptp_y = hx - lx, hy - ly
            r_x, r_y = _ramp(max(hx, -lx), t), _ramp(max(hy, -ly), t)
            w11, w00 = min(r_x, r_y), 1.0 - max(r_x, r_y)
        for j, m in enumerate(metrics):
            if m == "NAAD":
                if t > 0:
                    v = 1.0 + float(mean_diff[i]) / max(px, t)
                elif px <= ZERO_ATOL:
                    v = 1.0 if py <= ZERO_ATOL else 1.0 + float(mean_ay[i]) / py
                else:
                    v = 1.0 + float(mean_diff[i]) / px
            elif m == "AAS":
                floor = t if t > 0 else ZERO_ATOL
                c = max(float(mean_ax[i]), floor) / max(float(mean_ay[i]), floor)
                v = min(max(c, 1.0 / c), AAS_CAP)
            elif m == "NPC":
                pc = _pearson_centred(DX[i], DY[i], ptp_x, ptp_y) if w11 > 0 else 0.0
                v = npc_from_pc(w11 * pc + w00)
            else:  # ED
                e = _ed_value(X[i], Y[i], dt_s, window_s, ptp_x, ptp_y) if w11 > 0 else 0.0
                v = w11 * e + w00 + (1.0 - w11 - w00) * (1.0 + float(window_s))
            out[i, j] = 1.0 + s * (v - 1.0)
    return out


def _ed_value(x: np.ndarray, y: np.ndarray, dt_s: float, window_s: float,
              ptp_x: float, ptp_y: float) -> float:
    """Plain ED: 1 + |delay|; 1 + window without a clear delay; both constant -> 1."""
    cx, cy = ptp_x <= ZERO_ATOL, ptp_y <= ZERO_ATOL
    if cx and cy:
        return 1.0
    delta = math.nan if cx or cy else _delay_s(x, y, dt_s, window_s)
    return 1.0 + float(window_s) if math.isnan(delta) else 1.0 + abs(delta)


def _one(metric: str, x: ArrayLike, y: ArrayLike, threshold: float, rest: float,
         dt_s: float = 1.0, window_s: float = DEFAULT_ED_WINDOW_S) -> float:
    x, y = _pair(x, y)
    th, rest = _check_threshold(threshold, rest)
    return _channel(x, y, (metric,), dt_s, window_s, th, rest)[0]


def naad(x: ArrayLike, y: ArrayLike, threshold: float = 0.0, rest: float = 0.0) -> float:
    """Normalised average absolute difference, ``1 + mean|x - y| / peak|x|`` (eq. 1).

    Plain (threshold 0): x zero and y zero -> 1; x zero, y not -> ``1 + mean|y| / peak|y|``.
    With a threshold: ``1 + mean|x - y| / max(peak|x|, threshold)``, then perceived.
    """
    return _one("NAAD", x, y, threshold, rest)


def aas(x: ArrayLike, y: ArrayLike, threshold: float = 0.0, rest: float = 0.0) -> float:
    """Average absolute scale, ``max(c, 1/c)``, ``c = max(mean|x|, f) / max(mean|y|, f)``.

    The floor f is the threshold, or :data:`ZERO_ATOL` without one: continuous, both zero
    -> 1, one zero -> large (plain: capped at :data:`AAS_CAP`). Eqs. 2-3.
    """
    return _one("AAS", x, y, threshold, rest)


def npc(x: ArrayLike, y: ArrayLike, threshold: float = 0.0, rest: float = 0.0) -> float:
    """Normalised Pearson correlation, :func:`npc_from_pc` of :func:`pearson` (eqs. 4-5)."""
    return _one("NPC", x, y, threshold, rest)


def ed(
    x: ArrayLike,
    y: ArrayLike,
    dt_s: float,
    window_s: float = DEFAULT_ED_WINDOW_S,
    threshold: float = 0.0,
    rest: float = 0.0,
) -> float:
    """Estimated delay indicator, ``1 + |delta|`` with delta in s (eq. 6).

    No clear delay (:func:`estimated_delay_s` NaN) or one signal constant -> ``1 +
    window_s``, the worst value searched (a real delay would be at least the window); both
    constant -> 1. NaN input -> NaN.
    """
    return _one("ED", x, y, threshold, rest, dt_s, window_s)


def indicators(
    x: ArrayLike,
    y: ArrayLike,
    dt_s: float,
    metrics: Iterable[str] = METRICS,
    ed_window_s: float = DEFAULT_ED_WINDOW_S,
    threshold: float = 0.0,
    rest: float = 0.0,
) -> dict[str, float]:
    """The chosen indicators of one DoF: vehicle signal x, felt signal y.

    Plain by default (one signal pair has no DoF to take a threshold from); tables and the
    fitness apply the per-DoF thresholds.
    """
    metrics = check_names(metrics, METRICS, "metric")
    x, y = _pair(x, y)
    th, rest = _check_threshold(threshold, rest)
    return dict(zip(metrics, _channel(x, y, metrics, dt_s, ed_window_s, th, rest), strict=True))


def resolve_thresholds(thresholds: Mapping[str, float] | str | None = None) -> dict[str, float]:
    """Thresholds for all six DoFs: None -> :data:`PERCEPTION_THRESHOLDS`; ``"off"`` -> all
    0 (plain indicators); a mapping overrides single DoFs (0 turns one off).

    ConfigError naming the key for an unknown DoF or a negative or non-finite value.
    """
    if thresholds is None:
        return dict(PERCEPTION_THRESHOLDS)
    if isinstance(thresholds, str):
        if thresholds.strip().lower() == PERCEPTION_OFF:
            return dict.fromkeys(MOTION, 0.0)
        raise ConfigError(
            f"fitness thresholds must be a table such as {{ w_z = 0.05 }} or \"off\", "
            f"got {thresholds!r}"
        )
    if not isinstance(thresholds, Mapping):
        raise ConfigError(
            f"fitness thresholds must be a table such as {{ w_z = 0.05 }} or \"off\", "
            f"got {thresholds!r}"
        )
    out = dict(PERCEPTION_THRESHOLDS)
    for key, value in thresholds.items():
        if key not in MOTION:
            raise ConfigError(
                f"unknown DoF '{key}' in fitness thresholds (known: {', '.join(MOTION)})"
            )
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        ok = ok and math.isfinite(float(value)) and 0 <= float(value) <= 100
        if not ok:  # 100 m/s^2 or rad/s: far above any perception threshold
            raise ConfigError(
                f"fitness threshold '{key}' must be a finite number >= 0 (m/s^2 for f_*, "
                f"rad/s for w_*; at most 100), got {value!r}"
            )
        out[key] = float(value)
    return out


def threshold_arrays(
    thresholds: Mapping[str, float] | str | None, dofs: tuple[str, ...]
) -> tuple[np.ndarray, np.ndarray]:
    th = resolve_thresholds(thresholds)
    return (np.array([th[d] for d in dofs]), np.array([REST_VALUES.get(d, 0.0) for d in dofs]))


def indicator_table(
    vehicle: ArrayLike,
    felt: ArrayLike,
    dt_s: float,
    dofs: Iterable[str] = MOTION,
    metrics: Iterable[str] = METRICS,
    ed_window_s: float = DEFAULT_ED_WINDOW_S,
    thresholds: Mapping[str, float] | str | None = None,
) -> pd.DataFrame:
    """Indicators per DoF: rows the DoFs, columns the metrics.

    ``vehicle`` and ``felt`` are (n, 6) in :data:`~mcatune.conventions.MOTION` order.
    ``thresholds`` as in :func:`resolve_thresholds` (default: perception on, the defaults).
    """
    dofs = check_names(dofs, MOTION, "DoF")
    metrics = check_names(metrics, METRICS, "metric")
    th, rest = threshold_arrays(thresholds, dofs)
    values = indicator_array(vehicle, felt, dt_s, dofs, metrics, ed_window_s, th, rest)
    return IndicatorTable(values, dofs, metrics).to_frame()


@functools.lru_cache(maxsize=64)
def indicator_labels(dofs: tuple[str, ...], metrics: tuple[str, ...]) -> tuple[pd.Index, pd.Index]:
    """The row and column labels of a table, built once per selection (building a pandas
    Index costs ~20 us, copying one ~3)."""
    import pandas as pd

    return pd.Index(dofs, name="dof"), pd.Index(metrics)


@dataclass(frozen=True, eq=False)
class IndicatorTable:
    """An indicator table as numpy cells ``values`` (len(dofs), len(metrics)) and its labels:
    what an evaluation computes, without pandas (a worker process never imports it: 0.38 s
    of CPU per process, docs/speed.md). :meth:`to_frame` is the DataFrame of
    :func:`indicator_table`, built only when someone reads the table as a frame."""

    values: np.ndarray
    dofs: tuple[str, ...]
    metrics: tuple[str, ...]

    def to_frame(self) -> pd.DataFrame:
        """Rows the DoFs (index named ``dof``), columns the metrics."""
        import pandas as pd

        index, columns = indicator_labels(self.dofs, self.metrics)
        # copies of the kept labels: a table's index is its own (renaming it touches no other)
        return pd.DataFrame(self.values, index=index.copy(), columns=columns.copy())

    def to_dict(self) -> dict[str, dict[str, float]]:
        """``{dof: {metric: value}}``, the same as the frame's ``to_dict(orient="index")``."""
        return {d: dict(zip(self.metrics, row, strict=True))
                for d, row in zip(self.dofs, self.values.tolist(), strict=True)}

    @classmethod
    def of(cls, table: IndicatorTable | pd.DataFrame) -> IndicatorTable:
        """A table as it is, or a DataFrame's cells and labels."""
        if isinstance(table, IndicatorTable):
            return table
        return cls(table.to_numpy(dtype=float), tuple(table.index), tuple(table.columns))


class FrameOnRead:
    """A dataclass field that holds an :class:`IndicatorTable` (or a DataFrame) and reads as
    a DataFrame, built on the first read and kept: an evaluation result made and pickled in
    a worker carries numpy cells, and the coordinator's report or API reads a frame.
    :func:`stored_table` gives what the field holds without building one."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name, self.slot = name, f"_{name}_stored"

    def __get__(self, obj: Any, owner: type | None = None) -> pd.DataFrame:
        if obj is None:  # the dataclass asks the class for a default: there is none
            raise AttributeError(self.name)
        try:
            value = obj.__dict__[self.slot]
        except KeyError:  # not set yet
            raise AttributeError(self.name) from None
        if isinstance(value, IndicatorTable):
            value = obj.__dict__[self.slot] = value.to_frame()
        return value

    def __set__(self, obj: Any, value: Any) -> None:
        obj.__dict__[self.slot] = value


def stored_table(obj: Any, name: str = "indicators") -> Any:
    """What ``obj.<name>`` holds: an :class:`IndicatorTable` not read yet as a frame (a
    :class:`FrameOnRead` field), else the attribute itself."""
    stored = getattr(obj, "__dict__", {}).get(f"_{name}_stored")
    return stored if stored is not None else getattr(obj, name)


def delay_table(
    vehicle: ArrayLike,
    felt: ArrayLike,
    dt_s: float,
    dofs: Iterable[str] = MOTION,
    window_s: float = DEFAULT_ED_WINDOW_S,
) -> pd.Series:
    """:func:`estimated_delay_s` per DoF (s, positive: felt lags); NaN means "no clear delay".

    For reports: print "no clear delay" where NaN instead of the ED value ``1 + window``.
    """
    dofs = check_names(dofs, MOTION, "DoF")
    vehicle, felt = _motion_pair(vehicle, felt)
    values = [
        estimated_delay_s(vehicle[:, MOTION.index(d)], felt[:, MOTION.index(d)], dt_s, window_s)
        for d in dofs
    ]
    import pandas as pd

    return pd.Series(values, index=pd.Index(dofs, name="dof"), name="delay_s", dtype=float)


def _motion_pair(vehicle: ArrayLike, felt: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    vehicle, felt = np.asarray(vehicle, dtype=float), np.asarray(felt, dtype=float)
    if vehicle.ndim != 2 or vehicle.shape[1] != len(MOTION) or vehicle.shape != felt.shape:
        raise ValueError(
            f"vehicle and felt must both be (n, {len(MOTION)}), got {vehicle.shape}, {felt.shape}"
        )
    return vehicle, felt


def indicator_array(
    vehicle: ArrayLike,
    felt: ArrayLike,
    dt_s: float,
    dofs: tuple[str, ...],
    metrics: tuple[str, ...],
    ed_window_s: float,
    thresholds: np.ndarray,
    rests: np.ndarray,
) -> np.ndarray:
    """Indicators (len(dofs), len(metrics)) for checked names; no pandas (fitness hot path)."""
    vehicle, felt = _motion_pair(vehicle, felt)
    if vehicle.shape[0] < 2:
        raise ValueError(f"need at least 2 samples, got {vehicle.shape[0]}")
    cols = [MOTION.index(d) for d in dofs]
    return _channels(_rows(vehicle, cols), _rows(felt, cols), metrics, dt_s, ed_window_s,
                     np.asarray(thresholds, dtype=float), np.asarray(rests, dtype=float))


def _rows(signals: np.ndarray, cols: list[int]) -> np.ndarray:
    """Columns ``cols`` of (n, 6) signals as contiguous rows (k, n): a view of a
    column-major array with all six (the felt motion), else one copy."""
    t = signals.T
    return np.ascontiguousarray(t if cols == list(range(t.shape[0])) else t[cols])


def combine_array(values: np.ndarray, w: np.ndarray, mode: str) -> float:
    """Weighted mean (additive) or weighted product (multiplicative) of indicator values."""
    if mode == "additive":
        return float(np.sum(w * values) / np.sum(w))
    return float(np.prod(values**w))


def combine(
    table: pd.DataFrame | IndicatorTable,
    metrics: Iterable[str] = ("NPC", "NAAD", "AAS"),
    dofs: Iterable[str] = MOTION,
    weights: Mapping[str, float] | None = None,
    mode: str = "additive",
) -> float:
    """One number >= 1 from an indicator table, over the chosen DoFs and metrics.

    The weight of cell (dof, metric) is ``weights[dof] * weights[metric] *
    weights["dof.metric"]``, each 1 when absent (``weights`` keys: a DoF name, a metric name
    or ``"f_y.NPC"``). Additive: the weighted mean ``sum(w v) / sum(w)``. Multiplicative:
    ``prod(v ** w)`` (the plain product with unit weights). A NaN cell gives NaN.
    """
    metrics = check_names(metrics, METRICS, "metric")
    dofs = check_names(dofs, MOTION, "DoF")
    if mode not in MODES:
        raise ConfigError(f"unknown combination mode '{mode}' (use one of {', '.join(MODES)})")
    if isinstance(table, IndicatorTable):
        table = table.to_frame()
    missing = [m for m in metrics if m not in table.columns] + [
        d for d in dofs if d not in table.index
    ]
    if missing:
        raise ConfigError(f"indicator table lacks {', '.join(missing)}")
    index, columns = table.index.tolist(), table.columns.tolist()
    if index == list(dofs) and columns == list(metrics):
        values = table.to_numpy(dtype=float)  # the table as selected (no .loc: ~0.3 ms)
    elif len(set(index)) == len(index) and len(set(columns)) == len(columns):
        # the cells by position: the same values as .loc's selection, in a tenth of its
        # time (1.28 ms a call at load 8; the verdict's gain shares combine 38 tables)
        row, col = {k: i for i, k in enumerate(index)}, {k: j for j, k in enumerate(columns)}
        values = table.to_numpy(dtype=float)[np.ix_([row[d] for d in dofs],
                                                    [col[m] for m in metrics])]
    else:
        values = table.loc[list(dofs), list(metrics)].to_numpy(dtype=float)
    return combine_array(values, weight_grid(weights, dofs, metrics), mode)


def weight_grid(
    weights: Mapping[str, float] | None, dofs: tuple[str, ...], metrics: tuple[str, ...]
) -> np.ndarray:
    """Weights (len(dofs), len(metrics)) from a mapping keyed by DoF, metric or 'dof.metric'."""
    grid = np.ones((len(dofs), len(metrics)))
    if not weights:
        return grid
    check_weights(weights)
    for i, d in enumerate(dofs):
        for j, m in enumerate(metrics):
            grid[i, j] = (
                float(weights.get(d, 1.0))
                * float(weights.get(m, 1.0))
                * float(weights.get(f"{d}.{m}", 1.0))
            )
    if not np.sum(grid) > 0:
        raise ConfigError("indicator weights of the selected DoFs and metrics are all zero")
    return grid


MAX_INDICATOR_WEIGHT = 1e6
"""The largest weight of one indicator (relative to the others: 1e6 already silences them)."""


def check_weights(weights: Mapping[str, float]) -> None:
    """Each key a DoF, a metric or 'dof.metric'; each value in [0, MAX_INDICATOR_WEIGHT]."""
    cells = {f"{d}.{m}" for d in MOTION for m in METRICS}
    for key, value in weights.items():
        if key not in MOTION and key not in METRICS and key not in cells:
            raise ConfigError(
                f"unknown indicator weight key '{key}': use a DoF ({', '.join(MOTION)}), "
                f"a metric ({', '.join(METRICS)}) or 'dof.metric' such as 'f_y.NPC'"
            )
        try:
            ok = (not isinstance(value, bool) and np.isfinite(float(value))
                  and 0 <= float(value) <= MAX_INDICATOR_WEIGHT)
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ConfigError(f"indicator weight '{key}' must be a number >= 0 (at most "
                              f"{MAX_INDICATOR_WEIGHT:g}), got {value!r}")


def check_names(names: Iterable[str], known: tuple[str, ...], what: str) -> tuple[str, ...]:
    """Names as a tuple; ConfigError naming an unknown or repeated one, or none given."""
    if isinstance(names, str):
        names = (names,)
    names = tuple(names)
    if not names:
        raise ConfigError(f"no {what} selected (choose from {', '.join(known)})")
    for name in names:
        if name not in known:
            raise ConfigError(f"unknown {what} '{name}' (known: {', '.join(known)})")
    if len(set(names)) != len(names):
        raise ConfigError(f"{what} listed twice in {', '.join(names)}")
    return names
