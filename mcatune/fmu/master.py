"""Co-simulation masters: washout FMU -> platform FMU over a trace (Gauss-Seidel), and a
single FMU driven by an input array.

The coupled loop runs in a small C function (``cosim_loop.c``) compiled on first
use with the same compiler as the FMUs and called once per evaluation; no co-simulation
master reachable here beats it (docs/running-fmus.md). ``engine="python"`` runs the same
algorithm in Python: the fallback without a compiler and the independent check in tests.

Nothing reaches C unchecked: :class:`Link` checks its own lengths, :func:`run_coupled` the
trace's shape against the input names and every name against the FMU's variables and
causality (one-line :class:`~mcatune.errors.FmuError` naming the FMU and the variable). A
failed FMI call is an ``FmuError`` with the FMU, the call, the time and the FMU's last
logged message (recorded by :func:`_install_log_recorder`).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fmpy.fmi1 import FMICallException

from mcatune.errors import FmuError
from mcatune.fmu.instance import FmuInstance

_SRC = Path(__file__).resolve().parent / "cosim_loop.c"
MAX_LOOP_VARIABLES = 256
"""Most variables the C loop passes in one FMI call (``MAXV`` in ``cosim_loop.c``)."""
_lib_lock = threading.Lock()


@dataclass(frozen=True)
class Link:
    """Which washout outputs feed which platform inputs: platform input = washout output *
    scale + offset (vendor units and signs)."""

    washout_outputs: tuple[str, ...]
    platform_inputs: tuple[str, ...]
    scale: tuple[float, ...]
    offset: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.washout_outputs)
        sizes = {"platform_inputs": len(self.platform_inputs), "scale": len(self.scale)}
        if self.offset:
            sizes["offset"] = len(self.offset)
        bad = {k: v for k, v in sizes.items() if v != n}
        if bad:
            what = ", ".join(f"{k} {v}" for k, v in bad.items())
            raise FmuError(f"Link: {n} washout outputs ({', '.join(self.washout_outputs)}) "
                           f"but {what}")
        values = np.asarray([*self.scale, *self.offset], dtype=float)
        if not np.all(np.isfinite(values)):
            raise FmuError("Link: a scale or offset is not finite")

    @property
    def offsets(self) -> np.ndarray:
        return np.asarray(self.offset or (0.0,) * len(self.scale), dtype=float)


class _Fmu(ctypes.Structure):
    _fields_ = [
        ("doStep", ctypes.c_void_p),
        ("setReal", ctypes.c_void_p),
        ("getReal", ctypes.c_void_p),
        ("setRealInputDerivatives", ctypes.c_void_p),
        ("comp", ctypes.c_void_p),
        ("interpolate", ctypes.c_int),
    ]


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "mcatune"


_compiled: dict[Path, ctypes.CDLL] = {}


def compiled_library(source: Path, what: str) -> ctypes.CDLL:
    """Compile the C file ``source`` (once per content, cached in the user cache) and load
    it; ``what`` names it in a compiler error. The C loops (this module's co-simulation
    loop, the vestibular models' single-FMU loop) share this."""
    with _lib_lock:
        lib = _compiled.get(source)
        if lib is not None:
            return lib
        digest = hashlib.sha256(source.read_bytes()).hexdigest()[:16]
        target = _cache_dir() / f"{source.stem}-{digest}.so"
        if not target.exists():
            # the exporter (CasADi, pymoca) is imported only to compile: a cached loop
            # loads without it (-X importtime of mcatune.builder.build after this module)
            from mcatune.builder.build import (  # lazy: +1.1 s (casadi, pymoca), to compile
                find_c_compiler,
                fmi_headers,
            )

            target.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
            os.close(fd)
            cmd = [find_c_compiler(), "-shared", "-fPIC", "-O2", "-I", str(fmi_headers()),
                   str(source), "-o", tmp]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                os.unlink(tmp)
                raise FmuError(f"compiling the {what} failed: {proc.stderr[:300]}")
            os.replace(tmp, target)
        lib = ctypes.CDLL(str(target))
        _compiled[source] = lib
        return lib


MALLOC_MMAP_THRESHOLD_BYTES = 32 << 20
MALLOC_TRIM_THRESHOLD_BYTES = 64 << 20
"""glibc's ``M_MMAP_THRESHOLD`` and ``M_TRIM_THRESHOLD`` in a process that runs
evaluations (set by :func:`loop_library`): allocations below 32 MB (glibc's largest
threshold) come from the heap, and up to 64 MB of freed heap stay with the process. With
glibc's defaults (dynamic thresholds), an evaluation of the 90 s lap through the hexapod
gave back and re-took its MB-sized arrays every time: ~935-1,100 minor page faults (fresh
zeroed pages) per evaluation, ~1.3 ms of its ~14 ms CPU. With these, 0.1-0.4 faults per
evaluation after the first few (docs/speed.md). The cost: up to 64 MB of freed memory is
not returned to the system while the process lives."""
_malloc_tuned = False


def _tune_malloc() -> None:
    """Set the two thresholds once per process (glibc on Linux only; elsewhere nothing)."""
    global _malloc_tuned
    if _malloc_tuned:
        return
    _malloc_tuned = True
    import platform
    import sys

    if not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc":
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-1, MALLOC_TRIM_THRESHOLD_BYTES)  # M_TRIM_THRESHOLD
        libc.mallopt(-3, MALLOC_MMAP_THRESHOLD_BYTES)  # M_MMAP_THRESHOLD
    except (OSError, AttributeError):
        pass


def loop_library() -> ctypes.CDLL:
    """The C loops of ``cosim_loop.c``: ``cosim_run`` (washout -> platform) and
    ``single_run`` (one FMU over an input array: the vestibular models of option B).
    The first call also fixes glibc's allocation thresholds
    (:data:`MALLOC_TRIM_THRESHOLD_BYTES`)."""
    _tune_malloc()
    lib = compiled_library(_SRC, "co-simulation loop")
    lib.cosim_run.restype = ctypes.c_int
    lib.single_run.restype = ctypes.c_int
    return lib


def fmu_struct(inst: FmuInstance) -> _Fmu:
    """The FMU's functions and component as the C loops take them."""
    return _Fmu(
        inst.function_address("fmi2DoStep"),
        inst.function_address("fmi2SetReal"),
        inst.function_address("fmi2GetReal"),
        inst.function_address("fmi2SetRealInputDerivatives"),
        inst.component,
        1 if inst.can_interpolate_inputs else 0,
    )


def array_pointer(a: np.ndarray):
    """A numpy array's data as a C pointer (the caller keeps the array alive)."""
    return a.ctypes.data_as(ctypes.c_void_p)


@dataclass
class CoupledRun:
    """Recorded signals of one coupled run, at the trace's time points (n+1 rows, one column
    per recorded variable; column-major, so each variable's series is contiguous)."""

    washout: np.ndarray
    platform: np.ndarray


def run_coupled(
    washout: FmuInstance,
    platform: FmuInstance,
    time_s: np.ndarray,
    trace: np.ndarray,
    washout_inputs: Sequence[str],
    link: Link,
    washout_record: Sequence[str],
    platform_record: Sequence[str],
    engine: str = "c",
) -> CoupledRun:
    """Run both (already initialised) FMUs over ``time_s``, Gauss-Seidel.

    ``trace`` has one row per time point and one column per ``washout_inputs`` name; the
    time grid must be uniform (``time_s[k] = time_s[0] + k h``). ``engine="c"`` runs the
    compiled master loop, ``"python"`` the same algorithm step by step through fmpy.
    """
    if engine not in ("c", "python"):
        raise ValueError(f"engine must be 'c' or 'python', got {engine!r}")
    time_s = np.asarray(time_s, dtype=float)
    trace = np.ascontiguousarray(trace, dtype=float)
    _check_time(washout, time_s)
    if trace.ndim != 2 or trace.shape != (len(time_s), len(washout_inputs)):
        raise FmuError(f"{washout.path.name}: the trace is {'x'.join(map(str, trace.shape))} "
                       f"but {len(time_s)} time points x {len(washout_inputs)} inputs "
                       f"({', '.join(washout_inputs)}) are needed")
    w_in = _checked_vr(washout, washout_inputs, ("input",), "trace input")
    w_link = _checked_vr(washout, link.washout_outputs, ("output",), "linked output")
    p_in = _checked_vr(platform, link.platform_inputs, ("input",), "linked input")
    w_rec_vr = _checked_vr(washout, washout_record, None, "recorded variable")
    p_rec_vr = _checked_vr(platform, platform_record, None, "recorded variable")
    scale, offset = np.asarray(link.scale, dtype=float), link.offsets
    n = len(time_s) - 1
    # every row is written by either loop (np.empty: no 2 MB memset per evaluation)
    w_rec = np.empty((n + 1, len(washout_record)), order="F")
    p_rec = np.empty((n + 1, len(platform_record)), order="F")
    loop = _loop_c if engine == "c" else _loop_python
    loop(washout, platform, time_s, trace, w_in, w_link, p_in, scale, offset, w_rec_vr,
         p_rec_vr, w_rec, p_rec)
    return CoupledRun(w_rec, p_rec)


def _check_time(fmu: FmuInstance, time_s: np.ndarray) -> None:
    """At least one step on a uniform, increasing grid (the loops assume it)."""
    if time_s.ndim != 1 or time_s.size < 2 or not np.all(np.isfinite(time_s)):
        raise FmuError(f"{fmu.path.name}: the time grid needs at least 2 finite points, "
                       f"got shape {time_s.shape}")
    h = np.diff(time_s)
    if not np.all(h > 0) or np.max(np.abs(h - h[0])) > 1e-9 * max(1.0, abs(h[0])):
        raise FmuError(f"{fmu.path.name}: the time grid must be uniform and increasing "
                       f"(steps from {h.min():.6g} to {h.max():.6g} s)")


def _checked_vr(fmu: FmuInstance, names: Sequence[str], causalities: tuple[str, ...] | None,
                what: str) -> np.ndarray:
    """Value references of ``names`` after checking each exists with a Real type and, if
    given, one of ``causalities``; one line naming the FMU and the variable otherwise."""
    for name in names:
        var = fmu.variables.get(name)
        if var is None:
            raise FmuError(f"{fmu.path.name}: {what} {name!r} is not a variable of the FMU")
        if var.type != "Real":
            raise FmuError(f"{fmu.path.name}: {what} {name!r} is {var.type}, not Real")
        if causalities is not None and var.causality not in causalities:
            raise FmuError(f"{fmu.path.name}: {what} {name!r} has causality "
                           f"{var.causality!r}, not {' or '.join(causalities)}")
    return fmu.vr(list(names))


# -- the FMUs' log messages ---------------------------------------------------------------

_LOG_ARGS = (ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
             ctypes.c_char_p)
_last_message: dict[bytes, str] = {}
_recorder = None


def _record_log(env, instance: bytes | None, status: int, category: bytes | None,
                message: bytes | None, first_arg: bytes | None) -> None:
    """fmpy's logger, recording each instance's last message. A message passed as the
    format ``"%s"`` with the text as its one variadic argument (as our FMI shell does) is
    read from that argument: on x86-64 and AArch64 Linux a variadic pointer argument is
    passed like a fixed one, so a sixth parameter receives it."""
    text = (message or b"").decode("utf-8", "replace")
    if text == "%s" and first_arg is not None and _VARARGS_IN_REGISTERS:
        text = first_arg.decode("utf-8", "replace")
    _last_message[instance or b""] = text
    label = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]
    print(f"[{label[status] if 0 <= status < len(label) else status}] {text}")


def _varargs_in_registers() -> bool:
    import platform
    import sys

    return sys.platform.startswith("linux") and platform.machine() in ("x86_64", "aarch64")


_VARARGS_IN_REGISTERS = _varargs_in_registers()


def _install_log_recorder() -> None:
    """Route fmpy's default FMI 2.0 logger (the callbacks every :class:`FmuInstance` is
    instantiated with; FMUs keep a pointer to them) through :func:`_record_log`."""
    global _recorder
    if _recorder is not None:
        return
    from fmpy import fmi2

    _recorder = ctypes.CFUNCTYPE(None, *_LOG_ARGS)(_record_log)
    fmi2.defaultCallbacks.logger = ctypes.cast(_recorder, fmi2.fmi2CallbackLoggerTYPE)


def last_log_message(fmu: FmuInstance) -> str:
    """The last message ``fmu`` logged since the recorder was installed ("" if none)."""
    name = getattr(fmu._fmu, "instanceName", "") or ""
    return _last_message.get(name.encode("utf-8"), "")


def _clear_log(*fmus: FmuInstance) -> None:
    for fmu in fmus:
        name = getattr(fmu._fmu, "instanceName", "") or ""
        _last_message.pop(name.encode("utf-8"), None)


def _failure(fmu: FmuInstance, call: str, t: float | None, detail: str = "") -> FmuError:
    """One line: the FMU, the call, the time and the FMU's logged reason."""
    at = f" at t = {t:.6g} s" if t is not None else ""
    reason = last_log_message(fmu) or detail
    return FmuError(f"{fmu.path.name}: {call} failed{at}"
                    + (f" ({' '.join(reason.split())})" if reason else ""))


_install_log_recorder()


def _loop_c(washout, platform, time_s, u, w_in, w_link, p_in, scale, offset, w_rec_vr,
            p_rec_vr, w_rec, p_rec) -> None:
    lib = loop_library()
    if not (w_rec.flags.f_contiguous and p_rec.flags.f_contiguous):
        raise ValueError("the C loop records column-major (Fortran-ordered) arrays")
    if max(len(w_in), len(w_link), len(w_rec_vr), len(p_rec_vr)) > MAX_LOOP_VARIABLES:
        raise FmuError(f"the C master loop passes at most {MAX_LOOP_VARIABLES} variables per "
                       f"call (inputs, linked or recorded outputs); use engine='python'")
    n = len(time_s) - 1
    h = float(time_s[1] - time_s[0])
    failed = ctypes.c_int(-1)
    _clear_log(washout, platform)
    link = np.empty((n + 1, len(w_link)))  # the washout's linked outputs, pass 1 -> pass 2
    ws, ps = fmu_struct(washout), fmu_struct(platform)
    ptr = array_pointer
    rc = lib.cosim_run(
        ctypes.byref(ws), ctypes.byref(ps), ctypes.c_int(n), ctypes.c_double(time_s[0]),
        ctypes.c_double(h), ctypes.c_int(u.shape[1]), ptr(w_in), ptr(u),
        ctypes.c_int(len(w_link)), ptr(w_link), ptr(p_in), ptr(scale), ptr(offset),
        ctypes.c_int(len(w_rec_vr)), ptr(w_rec_vr), ptr(w_rec),
        ctypes.c_int(len(p_rec_vr)), ptr(p_rec_vr), ptr(p_rec), ptr(link),
        ctypes.byref(failed),
    )
    if rc != 0:
        t = time_s[0] + failed.value * h if failed.value >= 0 else None
        if rc in (1, 2):
            fmu = washout if rc == 1 else platform
            at = f" at t = {t:.4g} s" if t is not None else ""
            reason = " ".join(last_log_message(fmu).split())
            raise FmuError(f"co-simulation failed in {fmu.path.name}{at}"
                           + (f" ({reason})" if reason else ""))
        raise FmuError(f"the C master loop refused its arguments (code {rc})")


def _loop_python(washout, platform, time_s, trace, w_in, w_link, p_in, scale, offset,
                 w_rec_vr, p_rec_vr, w_rec, p_rec) -> None:
    _clear_log(washout, platform)
    fmu, call, t = washout, "fmi2GetReal", float(time_s[0])
    try:
        n = len(time_s) - 1
        h = float(time_s[1] - time_s[0])
        w_in, w_link, p_in = list(w_in), list(w_link), list(p_in)
        w_rec_vr, p_rec_vr = list(w_rec_vr), list(p_rec_vr)
        wf, pf = washout._fmu, platform._fmu
        cur = np.array(wf.getReal(w_link))
        fmu, call = platform, "fmi2SetReal"
        pf.setReal(p_in, list(scale * cur + offset))
        fmu, call = washout, "fmi2GetReal"
        w_rec[0] = wf.getReal(w_rec_vr)
        fmu = platform
        p_rec[0] = pf.getReal(p_rec_vr)
        for k in range(n):
            t = time_s[0] + k * h
            fmu, call = washout, "fmi2SetReal"
            wf.setReal(w_in, list(trace[k]))
            if washout.can_interpolate_inputs:
                call = "fmi2SetRealInputDerivatives"
                wf.setRealInputDerivatives(w_in, [1] * len(w_in),
                                           list((trace[k + 1] - trace[k]) / h))
            call = "fmi2DoStep"
            wf.doStep(t, h)
            call = "fmi2GetReal"
            nxt = np.array(wf.getReal(w_link))
            fmu, call = platform, "fmi2SetReal"
            if platform.can_interpolate_inputs:
                pf.setReal(p_in, list(scale * cur + offset))
                call = "fmi2SetRealInputDerivatives"
                pf.setRealInputDerivatives(p_in, [1] * len(p_in), list(scale * (nxt - cur) / h))
            else:
                pf.setReal(p_in, list(scale * nxt + offset))
            call = "fmi2DoStep"
            pf.doStep(t, h)
            cur = nxt
            fmu, call = washout, "fmi2GetReal"
            w_rec[k + 1] = wf.getReal(w_rec_vr)
            fmu = platform
            p_rec[k + 1] = pf.getReal(p_rec_vr)
    except FMICallException as exc:
        raise _failure(fmu, call, t, str(exc)) from exc


def run_single(
    fmu: FmuInstance,
    time_s: np.ndarray,
    inputs: np.ndarray,
    input_names: Sequence[str],
    output_names: Sequence[str],
) -> np.ndarray:
    """Drive one initialised FMU with ``inputs`` (rows = time points, linearly
    interpolated inside each step when the FMU can) and record ``output_names``."""
    n = len(time_s) - 1
    vr_in, vr_out = list(fmu.vr(input_names)), list(fmu.vr(output_names))
    f = fmu._fmu
    out = np.zeros((n + 1, len(vr_out)))
    inputs = np.asarray(inputs, dtype=float).reshape(n + 1, len(vr_in))
    _clear_log(fmu)
    t = float(time_s[0])
    try:
        f.setReal(vr_in, list(inputs[0]))
        out[0] = f.getReal(vr_out)
        h = float(time_s[1] - time_s[0])
        for k in range(n):
            t = float(time_s[0] + k * h)
            f.setReal(vr_in, list(inputs[k]))
            if fmu.can_interpolate_inputs:
                slope = (inputs[k + 1] - inputs[k]) / h
                f.setRealInputDerivatives(vr_in, [1] * len(vr_in), list(slope))
            f.doStep(t, h)
            out[k + 1] = f.getReal(vr_out)
    except FMICallException as exc:
        raise _failure(fmu, "a step", t, str(exc)) from exc
    return out
