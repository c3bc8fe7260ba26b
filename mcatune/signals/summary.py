"""What a person should know about a trace before tuning on it: a summary and a plot.

:func:`summarize` gathers: where the channels came from (the import note), duration,
samples and rate; per channel the range, mean and RMS; a gravity check (the median of
``|f|`` is mean ``f_z`` is about 1 G when gravity is included in m/s^2; about 0 when it is left out;
about 1 m/s^2 when the values are in g; about -G when z points down); the largest
one-sample step of each channel (a trim jolt, a restart, a unit switch); and whether the
trace starts mid-manoeuvre (:func:`mcatune.signals.start.starts_mid_manoeuvre`).
:func:`plot_trace` draws the six channels with the perception band around rest.
:func:`trace_command` is ``mcatune trace``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mcatune.conventions import MOTION, SPECIFIC_FORCE, G
from mcatune.errors import ConfigError, RunError
from mcatune.files import write_whole
from mcatune.perception import PERCEPTION_THRESHOLDS
from mcatune.signals.importers import import_trace
from mcatune.signals.start import REST, UNITS, fade_in, initial_values, starts_mid_manoeuvre
from mcatune.signals.traces import Trace, save_trace

PLOT_SUFFIXES = (".png", ".svg", ".pdf")
OUT_SUFFIXES = (".csv", ".parquet", ".pq")

GRAVITY_BAND = (0.8, 1.2)
"""Mean ``f_z`` / G taken as "gravity included, in m/s^2" (:func:`gravity_check`)."""


@dataclass(frozen=True)
class ChannelStats:
    """Range and level of one channel (SI units)."""

    name: str
    minimum: float
    maximum: float
    mean: float
    rms: float
    largest_step: float
    largest_step_time_s: float


@dataclass(frozen=True)
class TraceSummary:
    """The facts :func:`summary_text` prints (module docstring)."""

    name: str
    n_samples: int
    duration_s: float
    dt_s: float
    channels: tuple[ChannelStats, ...]
    mean_f_z_g: float
    gravity_verdict: str
    gravity_ok: bool
    initial: tuple[float, ...]
    mid_manoeuvre: str | None
    notes: tuple[str, ...]


def gravity_check(trace: Trace) -> tuple[bool, float, str]:
    """(looks right, mean f_z / G, one line saying what the specific force looks like).

    The mean vertical specific force of any vehicle that ends about where it started in
    height is about 1 G (no sustained vertical acceleration; tilts and turns change it by a
    few percent): about 0 means gravity was left out, about 1 m/s^2 values in g, about -G
    a z axis pointing down.
    """
    f_z = float(trace.motion[:, 2].mean())
    ratio = f_z / G
    med = float(np.median(np.linalg.norm(trace.motion[:, :3], axis=1))) / G
    facts = f"mean f_z = {f_z:.4g} m/s^2 ({ratio:.3f} G), median |f| = {med:.3f} G"
    if GRAVITY_BAND[0] <= ratio <= GRAVITY_BAND[1]:
        return True, ratio, f"gravity included: {facts}"
    if ratio <= -GRAVITY_BAND[0]:
        return False, ratio, f"{facts}: the source's z axis points down? check the axes"
    if abs(f_z - 1.0) < 0.2:
        return False, ratio, f"{facts}: values in g? (give unit = \"g\")"
    if abs(ratio) < 0.2:
        return False, ratio, (f"{facts}: gravity left out? (gravity = \"excluded\" in the "
                              "mapping adds it)")
    return False, ratio, f"{facts}: far from 1 G; check units and gravity"


def summarize(trace: Trace) -> TraceSummary:
    """The summary of a trace (module docstring)."""
    m, t = trace.motion, trace.time_s
    steps = np.abs(np.diff(m, axis=0))
    stats = []
    for j, c in enumerate(MOTION):
        k = int(np.argmax(steps[:, j]))
        stats.append(ChannelStats(
            c, float(m[:, j].min()), float(m[:, j].max()), float(m[:, j].mean()),
            float(np.sqrt(np.mean(m[:, j] ** 2))), float(steps[k, j]), float(t[k + 1])))
    ok, ratio, verdict = gravity_check(trace)
    return TraceSummary(
        name=trace.name, n_samples=trace.n_samples, duration_s=trace.duration_s,
        dt_s=trace.dt_s, channels=tuple(stats), mean_f_z_g=ratio, gravity_verdict=verdict,
        gravity_ok=ok,
        initial=tuple(float(v) for v in initial_values(trace)),
        mid_manoeuvre=starts_mid_manoeuvre(trace), notes=trace.notes)


def summary_text(s: TraceSummary) -> str:
    """The summary as lines a person reads: facts, a channel table, the verdicts."""
    lines = [f"trace {s.name}: {s.duration_s:.6g} s, {s.n_samples} samples, dt "
             f"{s.dt_s:.6g} s ({1.0 / s.dt_s:.4g} Hz)"]
    lines += [f"  note: {n}" for n in s.notes]
    lines.append(f"  {'channel':<8}{'unit':>7}{'min':>11}{'max':>11}{'mean':>11}{'rms':>11}"
                 f"{'initial':>11}   largest step")
    for c, x0 in zip(s.channels, s.initial, strict=True):
        peak = max(abs(c.minimum), abs(c.maximum))
        human = (f"{peak / G:.3g} g" if c.name in SPECIFIC_FORCE
                 else f"{np.degrees(peak):.3g} deg/s")
        lines.append(f"  {c.name:<8}{UNITS[c.name]:>7}{c.minimum:>11.4g}{c.maximum:>11.4g}"
                     f"{c.mean:>11.4g}{c.rms:>11.4g}{x0:>11.4g}   {c.largest_step:.3g} at "
                     f"t = {c.largest_step_time_s:.4g} s   (peak {human})")
    lines.append(f"  gravity: {'ok' if s.gravity_ok else 'CHECK'}: {s.gravity_verdict}")
    if s.mid_manoeuvre:
        lines.append(f"  start: WARNING: {s.mid_manoeuvre}")
    else:
        lines.append("  start: at rest (initial values within the perception thresholds of "
                     "rest (0, 0, G, 0, 0, 0))")
    return "\n".join(lines)


def plot_trace(trace: Trace, original: Trace | None = None, title: str = ""):
    """A matplotlib Figure: the six channels against time, rest and the perception band
    (rest +- threshold) shaded; ``original`` (e.g. before a fade-in) dashed behind."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 6), layout="constrained")
    axes = fig.subplots(2, 3, sharex=True)
    for j, (c, ax) in enumerate(zip(MOTION, axes.ravel(), strict=True)):
        th = PERCEPTION_THRESHOLDS[c]
        ax.axhspan(REST[j] - th, REST[j] + th, color="0.9", lw=0)
        ax.axhline(REST[j], color="0.6", lw=0.6)
        if original is not None:
            ax.plot(original.time_s, original.motion[:, j], color="0.5", lw=0.8, ls="--",
                    label="as recorded")
        ax.plot(trace.time_s, trace.motion[:, j], color="C0", lw=0.9, label=trace.name)
        ax.set_title(f"{c} ({UNITS[c]})", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time (s)", fontsize=8)
    if original is not None:
        axes[0, 0].legend(fontsize=7)
    fig.suptitle(title or f"{trace.name}: specific force and angular velocity (grey band: "
                 "rest +- perception threshold)", fontsize=9)
    return fig


def check_output(path: Path, suffixes: tuple[str, ...], option: str, force: bool) -> None:
    """An output file name: a known suffix, an existing directory, new unless ``force``."""
    if path.suffix.lower() not in suffixes:
        raise ConfigError(f"{option} {path}: use a {', '.join(suffixes)} file name")
    if path.exists() and not force:
        raise RunError(f"{option} {path} exists; choose another or add --force to replace it")
    if not path.parent.is_dir():
        raise ConfigError(f"{option} {path}: directory {path.parent} does not exist")


def trace_command(
    file: str | Path,
    format: str | None = None,
    mapping: str | Path | None = None,
    plot: str | Path | None = None,
    out: str | Path | None = None,
    fade_in_s: float = 0.0,
    prepend: bool = False,
    force: bool = False,
) -> str:
    """``mcatune trace``: import, optionally fade in, summarise; write the plot and the
    converted trace only when everything succeeded. Returns the text to print."""
    plot_path = Path(plot) if plot else None
    out_path = Path(out) if out else None
    if plot_path is not None:
        check_output(plot_path, PLOT_SUFFIXES, "--plot", force)
    if out_path is not None:
        check_output(out_path, OUT_SUFFIXES, "--out", force)
    original = import_trace(file, mapping, format=format)
    trace = fade_in(original, fade_in_s, prepend=prepend) if fade_in_s else original
    text = summary_text(summarize(trace))
    if trace is not original:
        was = starts_mid_manoeuvre(original)
        text += ("\n  before the fade-in: " + (was if was else "at rest"))
    if plot_path is not None:
        fig = plot_trace(trace, original if trace is not original else None)
        fmt = plot_path.suffix.lower().lstrip(".")
        write_whole(plot_path, lambda p: fig.savefig(p, format=fmt, dpi=120),
                    chosen_by="--plot")
        text += f"\nplot: {plot_path}"
    if out_path is not None:
        write_whole(out_path, lambda p: save_trace(trace, p), chosen_by="--out",
                    keep_suffix=True)  # .parquet or .csv
        text += f"\ntrace (project format): {out_path}"
    return text
