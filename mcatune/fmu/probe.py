"""Run a platform FMU's binary, isolated: the part of ``mcatune inspect`` that the static
checks of :mod:`mcatune.fmu.checks` cannot do.

The XML can be right while the binary is garbage, lacks ``fmi2DoStep``, is built for
another CPU, crashes or hangs, or while the mapping (or the FMU's own wiring) sends a DoF
to another one or flips its sign. So :func:`probe_platform` loads, instantiates and steps
the FMU in a worker process of its own (:func:`~mcatune.fmu.processes.run_isolated`,
killable, with a time limit) and drives it through the platform binding
(:func:`~mcatune.fmu.binding.bind_platform`, :meth:`~mcatune.fmu.binding.PlatformBinding.drive`:
the same encoding of the commanded pose, neutral inputs, decoding and length checks as
``evaluate()`` and the OMCT sine runs), then checks, in contract units:

1. at rest (the neutral pose commanded for :data:`REST_S`) the pose stays at neutral:
   every DoF within :data:`TOLERANCE` of its step size (0.5 mm, 0.05 deg);
2. for each DoF the platform produces, from neutral, a small positive step (5 mm or
   0.5 deg, :data:`STEP_M`, :data:`STEP_RAD`) held for :data:`STEP_S`: at the end (mean of
   the last :data:`SETTLE_S`) the DoF that answers most is that DoF, positive, with a
   gain (answer / step) in :data:`GAIN_RANGE`, and every other DoF answers less than
   :data:`TOLERANCE` of its own step size. Otherwise it says which DoF is wrong:
   "commanding +x moves -x: flipped sign?", "commanding +x moves y: swapped x and y?".

The steps are small enough for any motion platform's workspace (ours: +-0.19..0.27 m,
+-18..22 deg) and long enough for its servos to settle (ours settle in ~0.15 s: a
critically damped 40 rad/s servo). A position servo's steady-state gain is 1; the gain
range only catches scales that disagree between the input and the output (mm in, m out).

What stepping cannot see: a swap or a sign flip made the same way on the input and on
the output (the mapping says ``cmd_x = surge_sp``, ``x = surge_fb``): the platform then
answers "x" to "x" although it moves in surge. Only the names can settle that (the
CHECK comments of ``mcatune inspect --template``).

Where a crash or hang happened: the worker writes the phase and the time of each FMU
call to a small shared file (:class:`ProgressMarker`) before making it; the coordinator
reads it once the worker is gone.
"""

from __future__ import annotations

import dataclasses
import math
import mmap
import os
import struct
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mcatune.conventions import POSE, ROTATIONS
from mcatune.errors import McatuneError
from mcatune.fmu.binding import bind_platform
from mcatune.fmu.instance import FmuInstance
from mcatune.fmu.processes import run_isolated

REST_S = 1.5
"""Seconds at rest (neutral commanded) before the pose is judged."""
STEP_S = 1.5
"""Seconds each step is held."""
SETTLE_S = 0.2
"""The answer to a step is the mean over its last SETTLE_S seconds."""
H_S = 0.01
"""Communication step (s), the usual 100 Hz of a trace."""
STEP_M = 0.005
"""Step of a translation (m)."""
STEP_RAD = math.radians(0.5)
"""Step of a rotation (rad)."""
TOLERANCE = 0.1
"""Allowed excursion at rest and cross-talk, as a fraction of each DoF's step size."""
GAIN_RANGE = (0.5, 2.0)
"""Allowed answer / step of the commanded DoF."""
NO_ANSWER = 0.01
"""Below this fraction of the step on every DoF, a step "moves nothing"."""
PROBE_TIMEOUT_S = 10.0
"""Default limit of the whole stepping (ours: ~0.1 s); a hung FMU costs this."""
LOAD_TIMEOUT_S = 60.0
"""Limit of starting the worker and loading and instantiating the FMU."""


def step_size(dof: str) -> float:
    """The probe's step of ``dof``, in contract units (m or rad)."""
    return STEP_RAD if dof in ROTATIONS else STEP_M


def amount(dof: str, value: float) -> str:
    """``value`` (contract units) of ``dof`` as a person reads it: mm or deg."""
    if dof in ROTATIONS:
        return f"{math.degrees(value):.3g} deg"
    return f"{value * 1000.0:.3g} mm"


# ------------------------------------------------------------------ progress marker


class ProgressMarker:
    """Five doubles in a small shared file: a sequence number, who and what is running,
    the simulation time and whether an FMU call is under way. The worker writes them
    (through ``mmap``, a few memory stores per call) before and after each FMU call; the
    writes survive the worker's death, so the coordinator can say where it died."""

    FORMAT = "<ddddd"
    SIZE = struct.calcsize(FORMAT)

    def __init__(self, path: str | Path) -> None:
        self._fd = os.open(path, os.O_RDWR)
        self._mm = mmap.mmap(self._fd, self.SIZE)
        self._seq = 0.0

    def mark(self, who: float, what: float, t: float, inside: bool) -> None:
        self._seq += 1.0
        struct.pack_into(self.FORMAT, self._mm, 0, self._seq, who, what, t,
                         1.0 if inside else 0.0)

    def close(self) -> None:
        try:
            self._mm.close()
        finally:
            os.close(self._fd)

    @classmethod
    def create(cls) -> Path:
        """A new, zeroed marker file (the caller removes it)."""
        fd, name = tempfile.mkstemp(prefix="mcatune-progress-", suffix=".bin")
        try:
            os.write(fd, bytes(cls.SIZE))
        finally:
            os.close(fd)
        return Path(name)

    @classmethod
    def read(cls, path: str | Path) -> tuple[int, int, int, float, bool] | None:
        """(sequence, who, what, t, inside a call), or None before the first mark."""
        try:
            data = Path(path).read_bytes()[: cls.SIZE]
        except OSError:
            return None
        if len(data) < cls.SIZE:
            return None
        seq, who, what, t, inside = struct.unpack(cls.FORMAT, data)
        if seq == 0:
            return None
        return int(seq), int(who), int(what), float(t), inside > 0.5


# ------------------------------------------------------------------ the worker side

CALL_INIT, CALL_STEP = 0, 1
CALLS = {CALL_INIT: "the initialisation (fmi2Reset to fmi2ExitInitializationMode)",
         CALL_STEP: "fmi2DoStep"}
"""The FMU calls the probe marks, by code."""

CALL_CODES = {"init": CALL_INIT, "step": CALL_STEP}


@dataclass(frozen=True)
class PlatformProbeSpec:
    """What the worker needs (small, picklable, hashable): the FMU, the mapping (a
    :class:`~mcatune.fmu.mapping.PlatformMapping`) and the marker file."""

    fmu: str
    mapping: Any
    progress: str | None = None

    def load(self) -> Callable[[np.ndarray], dict[str, Any]]:
        instance = FmuInstance(self.fmu, "inspect")
        try:
            return _Prober(instance, self)
        except BaseException:
            instance.close()
            raise


class _Prober:
    """The loaded FMU and its binding (:func:`~mcatune.fmu.binding.bind_platform`, the one
    evaluate() and the OMCT sine runs use); a call runs the rest phase and one step per
    DoF, each through :meth:`~mcatune.fmu.binding.PlatformBinding.drive`."""

    def __init__(self, instance: Any, spec: PlatformProbeSpec) -> None:
        self.fmu, self.spec = instance, spec
        self.binding: Any = None
        self.marker = ProgressMarker(spec.progress) if spec.progress else None

    def _bind(self) -> Any:
        """The binding, made in the first call (binding may initialise the FMU to read its
        limits: marked as the rest run's initialisation, so a crash there is located)."""
        if self.binding is None:
            if self.marker is not None:
                self.marker.mark(float(CALL_INIT), 0.0, 0.0, True)
            self.binding = bind_platform(self.fmu, self.spec.mapping)
            if self.marker is not None:
                self.marker.mark(float(CALL_INIT), 0.0, 0.0, False)
        return self.binding

    def _run(self, phase: int, command: dict[str, float], duration_s: float) -> np.ndarray:
        """Initialise at neutral, command ``command`` (contract DoF -> value), step for
        ``duration_s``; the decoded pose (rows: t = 0, h, 2h...; columns: POSE)."""
        n = int(round(duration_s / H_S))
        time_s = np.arange(n + 1) * H_S
        pose = np.zeros((n + 1, len(POSE)))
        for dof, value in command.items():
            pose[:, POSE.index(dof)] = value
        marker = self.marker

        def mark(call: str, t: float, inside: bool) -> None:
            if marker is not None:
                marker.mark(float(CALL_CODES[call]), float(phase), t, inside)

        return np.asarray(self._bind().drive(self.fmu, time_s, pose, mark=mark).pose)

    def __call__(self, x: np.ndarray) -> dict[str, Any]:
        settle = int(round(SETTLE_S / H_S))
        rest = self._run(0, {}, REST_S)
        out: dict[str, Any] = {"rest_max": np.max(np.abs(rest), axis=0).tolist(),
                               "rest_finite": bool(np.all(np.isfinite(rest))), "steps": {}}
        for dof in self._bind().mapping.dofs:
            pose = self._run(1 + POSE.index(dof), {dof: step_size(dof)}, STEP_S)
            out["steps"][dof] = {"final": pose[-settle:].mean(axis=0).tolist(),
                                 "finite": bool(np.all(np.isfinite(pose)))}
        return out

    def close(self) -> None:
        if self.marker is not None:
            self.marker.close()
        self.fmu.close()


# ------------------------------------------------------------------ the coordinator side


def phase_name(phase: int) -> str:
    """Phase 0 is the rest run, 1..6 the step on POSE[phase - 1]."""
    return "the rest run" if phase == 0 else f"the +{POSE[phase - 1]} step"


@dataclass(frozen=True)
class ProbeOutcome:
    """What stepping the FMU showed: ``lines`` to print, ``problems`` (empty: it behaves)."""

    lines: tuple[str, ...]
    problems: tuple[str, ...]


def spec_for(path: str | Path, mapping: Any, progress: str | None = None
             ) -> PlatformProbeSpec:
    """The worker's spec for the FMU at ``path`` under a :class:`PlatformMapping` (its own
    ``fmu`` entry dropped: the FMU probed is ``path``, and messages name only that one)."""
    return PlatformProbeSpec(str(Path(path).resolve()), dataclasses.replace(mapping, fmu=None),
                             progress)


def probe_platform(path: str | Path, mapping: Any, timeout_s: float = PROBE_TIMEOUT_S
                   ) -> ProbeOutcome:
    """Load, instantiate and step the platform FMU at ``path`` in an isolated worker and
    judge its answers (module docstring). Every failure (a binary that does not load, a
    failed instantiation, an FMI error, a crash, a hang) is one problem naming the FMU."""
    path = Path(path)
    label = path.name
    marker = ProgressMarker.create()
    spec = spec_for(path, mapping, str(marker))
    head = [f"  Run in an isolated worker (limit {timeout_s:g} s): {REST_S:g} s at rest, then "
            f"+{amount('x', STEP_M)} / +{amount('roll', STEP_RAD)} on each DoF produced, "
            f"{STEP_S:g} s each"]
    try:
        try:
            result = run_isolated(spec, timeout_s=timeout_s, load_timeout_s=LOAD_TIMEOUT_S)
        except McatuneError as exc:  # the load: a bad binary, fmi2Instantiate, a crash
            reason = " ".join(str(exc).split())
            if str(path) not in reason and label not in reason:
                reason = f"{label}: {reason}"
            return ProbeOutcome(tuple(head + [f"    load: {reason}"]), (reason,))
        where = ProgressMarker.read(marker)
    finally:
        marker.unlink(missing_ok=True)
    if result.error is not None:
        reason = _failure_reason(label, result.failure, result.error, where, timeout_s)
        return ProbeOutcome(tuple(head + [f"    {reason}"]), (reason,))
    lines, problems = judge(result.value, mapping.dofs, label)
    return ProbeOutcome(tuple(head + lines), tuple(problems))


def _failure_reason(label: str, failure: str | None, error: str,
                    where: tuple[int, int, int, float, bool] | None, timeout_s: float) -> str:
    call = ""
    if where is not None:
        _, code, phase, t, inside = where
        at = f"at t = {t:.4g} s of {phase_name(phase)}"
        call = f" in {CALLS.get(code, 'an FMU call')} {at}" if inside else \
            f" after {CALLS.get(code, 'an FMU call')} {at}"
    if failure == "crash":
        signal_text = error.removeprefix("worker ")
        return f"{label}: the FMU {signal_text}{call} (its process died)"
    if failure == "timeout":
        return f"{label}: the FMU hung{call} (no return within {timeout_s:g} s)"
    text = error.split(": ", 1)[1] if error.startswith(("FmuError: ", "ConfigError: ")) \
        else error
    if where is not None:
        text += f" (during {phase_name(where[2])})"
    return text if label in text else f"{label}: {text}"


def judge(data: dict[str, Any], dofs: Sequence[str], label: str
          ) -> tuple[list[str], list[str]]:
    """Lines and problems from the worker's measurements (see the module docstring)."""
    lines: list[str] = []
    problems: list[str] = []
    sizes = np.array([step_size(d) for d in POSE])
    rest = np.asarray(data["rest_max"], dtype=float)
    if not data["rest_finite"]:
        problems.append(f"{label}: at rest the pose outputs are not finite (NaN or inf)")
    worst = int(np.nanargmax(rest / sizes)) if np.any(np.isfinite(rest)) else 0
    lines.append(f"    at rest: largest excursion {POSE[worst]} {amount(POSE[worst], rest[worst])}"
                 f" (tolerance {amount('x', TOLERANCE * STEP_M)}, "
                 f"{amount('roll', TOLERANCE * STEP_RAD)})")
    for j, dof in enumerate(POSE):
        if rest[j] > TOLERANCE * sizes[j]:
            problems.append(f"{label}: at rest (neutral commanded) {dof} moves to "
                            f"{amount(dof, rest[j])} (tolerance "
                            f"{amount(dof, TOLERANCE * sizes[j])}): an offset missing in the "
                            "mapping, or a platform that does not start at neutral?")
    if dofs:
        lines.append("    each step's answer at its end, in steps of each DoF:")
        lines.append(f"      {'step':<15}" + " ".join(f"{d:>6}" for d in POSE))
    for dof in dofs:
        step = data["steps"][dof]
        r = np.asarray(step["final"], dtype=float) / sizes
        lines.append(f"      {'+' + amount(dof, step_size(dof)):<9} {dof:<5}"
                     + " ".join(f"{v:+6.2f}" for v in r))
        problem = _step_problem(dof, r, bool(step["finite"]))
        if problem:
            problems.append(f"{label}: {problem}")
    return lines, problems


def _step_problem(dof: str, r: np.ndarray, finite: bool) -> str | None:
    """What is wrong with the answers ``r`` (per POSE DoF, in steps) to a +``dof`` step."""
    i = POSE.index(dof)
    if not finite or not np.all(np.isfinite(r)):
        return f"commanding +{dof} gives pose outputs that are not finite (NaN or inf)"
    j = int(np.argmax(np.abs(r)))
    if abs(r[j]) < NO_ANSWER:
        return (f"commanding +{dof} moves nothing (largest answer {abs(r[j]):.2g} of the "
                "step): the input is not used, or the platform does not produce "
                f"{dof}?")
    if j != i:
        sign = "-" if r[j] < 0 else ""
        flip = " and flipped" if r[j] < 0 else ""
        return (f"commanding +{dof} moves {sign}{POSE[j]} ({r[j]:+.2f} of the step; {dof} "
                f"{r[i]:+.2f}): swapped{flip} {dof} and {POSE[j]}?")
    if r[i] < 0:
        return f"commanding +{dof} moves -{dof} ({r[i]:+.2f} of the step): flipped sign?"
    lo, hi = GAIN_RANGE
    if not lo <= r[i] <= hi:
        return (f"commanding +{dof} moves {dof} by {r[i]:.3g} x the step (expected "
                f"{lo:g}..{hi:g}): the input and output scales disagree?")
    others = [(POSE[k], r[k]) for k in range(len(POSE)) if k != i and abs(r[k]) >= TOLERANCE]
    if others:
        return (f"commanding +{dof} also moves "
                + ", ".join(f"{d} {v:+.2f}" for d, v in others)
                + f" of the step (cross-talk beyond {TOLERANCE:g})")
    return None

