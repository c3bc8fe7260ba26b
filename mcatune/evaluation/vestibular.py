"""Perceived motion (option B): the vestibular FMU run over motion at the occupant's head.

The paper compares the vehicle's motion and the simulator's felt motion directly (its
option A, Fig. 4) and names the comparison of *perceived* motion, through models of the
vestibular system, as future work (option B). ``FitnessSpec(compare="perceived")`` does it:
both signals go through the same models, :data:`VESTIBULAR_MODEL` (Modelica,
``mcatune/modelica/MCATune/Vestibular/package.mo``, built by the project's exporter), and
the indicators compare what comes out. Per axis (``docs/perception.md`` has the sources
and the discussion):

- semicircular canals, angular velocity -> perceived angular velocity,
  ``tau_a tau_l s^2 / ((1 + tau_a s)(1 + tau_l s)(1 + tau_s s))``;
- otoliths, specific force -> perceived specific force,
  ``k (1 + tau_a s) / ((1 + tau_l s)(1 + tau_s s))``; f_z is read against 1 g (the model
  acts on ``f_z - g``, g is added back), so rest is perceived as rest.

:class:`Perceiver` loads the FMU once (one instance per process, reset per run, like the
evaluation's FMUs) and runs it over a (n, 6) motion array in a small C loop
(``single_run`` of ``mcatune/fmu/cosim_loop.c``, beside the co-simulation loop): what an
option-B evaluation adds per candidate is one such run over the felt motion; the vehicle's
perceived motion is computed once per trace
(:class:`mcatune.evaluation.evaluate.Evaluator` caches it).

The models' constants are FMU parameters; their values are a named, cited set
(:mod:`mcatune.evaluation.vestibular_sets`, ``[fitness] vestibular``), set on the FMU at
every run (:meth:`Perceiver.perceive` ``parameters=``).
"""

from __future__ import annotations

import ctypes
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mcatune.conventions import MOTION
from mcatune.errors import ConfigError, FmuError
from mcatune.evaluation.vestibular_sets import (
    DEFAULT_VESTIBULAR_SET,
    VESTIBULAR_PARAMETERS,
    vestibular_set,
)
from mcatune.fmu.instance import FmuInstance
from mcatune.fmu.master import array_pointer, fmu_struct, loop_library, run_single
from mcatune.models import VESTIBULAR_MODEL

if TYPE_CHECKING:
    from mcatune.frequency.lti import TransferFunction

VESTIBULAR_INPUTS: tuple[str, ...] = MOTION
"""The FMU's inputs: motion at the head, in :data:`~mcatune.conventions.MOTION` order."""

PERCEIVED_OUTPUTS: tuple[str, ...] = tuple(f"p_{name}" for name in MOTION)
"""The FMU's outputs: perceived ``f_x f_y f_z`` (m/s^2, +g at rest on z) and ``w_x w_y w_z``
(rad/s), in the order of :data:`VESTIBULAR_INPUTS`."""

DEFAULT_VESTIBULAR_SOLVER_STEP_S = 0.01
"""RK4 sub-step of the vestibular FMU in an evaluation: one per 10 ms trace sample. The
fastest pole is the canals' 1 / tau_s = 10 rad/s (h |lambda| = 0.1); measured against
1 ms on the 90 s lap with the tuned set of the benchmarks, the perceived signals differ by
at most 5.0e-7 of their peaks (``benchmarks/perceived.py``, docs/perception.md). A run costs
1.3 ms of CPU for the 9,001 samples."""

STEP_PER_TIME_CONSTANT = 0.1
"""The RK4 sub-step is at most this fraction of the models' fastest time constant: with
a canal tau_s of 0.005 s the sub-step shrinks to 0.5 ms (at 10 ms, h / tau_s = 2, the
canal's response to a 0.5 rad/s step was off by 0.05 rad/s, 10 %; at h / tau = 0.1 the error
is below 1e-6 of the peak, ``tests/test_vestibular.py``). A time constant of 0 (no such lag)
does not count."""


def canal_transfer_function(tau_l: float, tau_a: float, tau_s: float) -> TransferFunction:
    """The canal model as a transfer function (angular velocity in, perceived angular
    velocity out): ``tau_a tau_l s^2 / ((1 + tau_a s)(1 + tau_l s)(1 + tau_s s))``.
    Unit gain between ``1 / tau_l`` and ``1 / tau_s``; zero at DC (adaptation). A numpy
    :class:`~mcatune.frequency.lti.TransferFunction` (``.to_control()``: python-control's)."""
    from mcatune.frequency.lti import (
        TransferFunction,  # lazy: the frequency package (CasADi), +0.06 s CPU per worker
    )

    den = np.polymul(np.polymul([tau_a, 1.0], [tau_l, 1.0]), [tau_s, 1.0])
    return TransferFunction([tau_a * tau_l, 0.0, 0.0], den)


def otolith_transfer_function(k: float, tau_a: float, tau_l: float, tau_s: float
                              ) -> TransferFunction:
    """The otolith model as a transfer function (specific force in, perceived specific
    force out): ``k (1 + tau_a s) / ((1 + tau_l s)(1 + tau_s s))``. Static gain k,
    ``k tau_a / tau_l`` between ``1 / tau_l`` and ``1 / tau_s``. A numpy
    :class:`~mcatune.frequency.lti.TransferFunction` (``.to_control()``: python-control's)."""
    from mcatune.frequency.lti import (
        TransferFunction,  # lazy: the frequency package (CasADi), +0.06 s CPU per worker
    )

    return TransferFunction([k * tau_a, k], np.polymul([tau_l, 1.0], [tau_s, 1.0]))


class Perceiver:
    """The vestibular FMU, loaded once, run over motion arrays: :meth:`perceive`.

    ``fmu``: a built vestibular FMU (default: :data:`VESTIBULAR_MODEL`, built on first
    use); ``parameters``: overrides of its parameters (``canal_tau_l_x``, ``otolith_k``...,
    the model's defaults otherwise; a named set's :meth:`~mcatune.evaluation.vestibular_sets.
    VestibularSet.parameters`); ``solver_step_s``: its RK4 sub-step (at most
    :data:`STEP_PER_TIME_CONSTANT` of the fastest time constant of the parameters in use).
    """

    def __init__(self, fmu: Path | str | None = None,
                 parameters: Mapping[str, float] | None = None,
                 solver_step_s: float | None = DEFAULT_VESTIBULAR_SOLVER_STEP_S) -> None:
        if fmu is None:
            from mcatune.builder import ensure_fmu  # lazy: +0.3 s (pymoca, casadi)

            fmu = ensure_fmu(VESTIBULAR_MODEL)
        self.instance = FmuInstance(fmu, "vestibular")
        try:
            names = set(self.instance.variables)
            missing = [n for n in VESTIBULAR_INPUTS + PERCEIVED_OUTPUTS if n not in names]
            if missing:
                raise ConfigError(f"{self.instance.path.name}: not a vestibular FMU, it lacks "
                                  f"{', '.join(missing)}")
            self._known = set(self.instance.names("parameter"))
            self._check(parameters)
        except Exception:
            self.instance.close()
            raise
        self._solver_step_s = solver_step_s
        self._effective: dict[tuple, dict[str, float]] = {}
        self.parameters = self.effective_parameters(parameters)
        self._base = {k: float(v) for k, v in (parameters or {}).items()}
        self._in_vr = np.asarray(self.instance.vr(VESTIBULAR_INPUTS), dtype=np.uint32)
        self._out_vr = np.asarray(self.instance.vr(PERCEIVED_OUTPUTS), dtype=np.uint32)

    def _check(self, parameters: Mapping[str, float] | None) -> None:
        unknown = [n for n in (parameters or {}) if n not in self._known]
        if unknown:
            raise ConfigError(f"unknown vestibular parameter(s) {', '.join(unknown)} "
                              f"(known: {', '.join(sorted(self._known))})")

    def effective_parameters(self, parameters: Mapping[str, float] | None = None
                             ) -> dict[str, float]:
        """The FMU parameter values a run sets: ``parameters`` (over those given when the
        perceiver was made) and the RK4 sub-step they need."""
        merged = {**getattr(self, "_base", {}),
                  **{k: float(v) for k, v in (parameters or {}).items()}}
        key = tuple(sorted(merged.items()))
        if key not in self._effective:
            self._check(merged)
            out = dict(merged)
            if self._solver_step_s and "solver_step_s" in self.instance.variables:
                step = min(float(self._solver_step_s),
                           STEP_PER_TIME_CONSTANT * self._fastest_time_constant_s(merged))
                out.setdefault("solver_step_s", step)
            self._effective[key] = out
        return self._effective[key]

    @property
    def fastest_time_constant_s(self) -> float:
        """The smallest time constant of the models (a ``tau`` parameter > 0, with the
        perceiver's overrides)."""
        return self._fastest_time_constant_s(self.parameters)

    def _fastest_time_constant_s(self, parameters: Mapping[str, float]) -> float:
        taus = []
        for name in self.instance.names("parameter"):
            if "tau" in name:
                start = self.instance.variables[name].start
                value = parameters.get(name, float(start) if start is not None else None)
                if value is not None and value > 0:
                    taus.append(value)
        return min(taus) if taus else float("inf")

    def perceive(self, time_s: np.ndarray, motion: np.ndarray, engine: str = "c",
                 parameters: Mapping[str, float] | None = None) -> np.ndarray:
        """Perceived motion (n, 6), MOTION order, of ``motion`` (n, 6) on the uniform grid
        ``time_s``, the FMU reset and started at the steady state of the first sample.

        ``engine="c"``: the compiled loop; ``"python"``: the same steps through fmpy
        (:func:`mcatune.fmu.master.run_single`), the independent check in tests.
        ``parameters``: this run's parameter values (a named set's), over the perceiver's.
        """
        time_s = np.asarray(time_s, dtype=float)
        u = np.ascontiguousarray(motion, dtype=float)
        if u.ndim != 2 or u.shape != (len(time_s), len(VESTIBULAR_INPUTS)) or len(time_s) < 2:
            raise ValueError(f"motion must be (n, {len(VESTIBULAR_INPUTS)}) with n = "
                             f"len(time_s) >= 2, got {u.shape} for {len(time_s)} time points")
        inst = self.instance
        first = dict(zip(VESTIBULAR_INPUTS, u[0], strict=True))
        values = self.parameters if parameters is None else self.effective_parameters(parameters)
        inst.reset_and_initialize(values, first, float(time_s[0]))
        if engine == "python":
            return run_single(inst, time_s, u, VESTIBULAR_INPUTS, PERCEIVED_OUTPUTS)
        if engine != "c":
            raise ValueError(f"engine must be 'c' or 'python', got {engine!r}")
        n = len(time_s) - 1
        h = float(time_s[1] - time_s[0])
        rec = np.zeros((n + 1, len(PERCEIVED_OUTPUTS)), order="F")
        fmu = fmu_struct(inst)
        failed = ctypes.c_int(-1)
        rc = loop_library().single_run(
            ctypes.byref(fmu), ctypes.c_int(n), ctypes.c_double(time_s[0]), ctypes.c_double(h),
            ctypes.c_int(len(self._in_vr)), array_pointer(self._in_vr), array_pointer(u),
            ctypes.c_int(len(self._out_vr)), array_pointer(self._out_vr), array_pointer(rec),
            ctypes.byref(failed))
        if rc != 0:
            at = f" at t = {time_s[0] + max(failed.value, 0) * h:.4g} s" \
                if failed.value >= 0 else ""
            raise FmuError(f"{inst.path.name}: the perception run failed{at}")
        return rec

    def parameter_values(self, names: tuple[str, ...] = VESTIBULAR_PARAMETERS
                         ) -> dict[str, float]:
        """The FMU's current values of ``names`` (read back from the instance after a run:
        what the models actually used)."""
        return dict(zip(names, (float(v) for v in self.instance.get_real(names)), strict=True))

    def close(self) -> None:
        self.instance.close()

    def __enter__(self) -> Perceiver:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def perceive(time_s: np.ndarray, motion: np.ndarray,
             parameters: Mapping[str, float] | None = None,
             vestibular: str = DEFAULT_VESTIBULAR_SET) -> np.ndarray:
    """One-shot :meth:`Perceiver.perceive` with the default vestibular FMU (for scripts):
    the named set ``vestibular``, with ``parameters`` over it."""
    values = {**vestibular_set(vestibular).parameters(), **(parameters or {})}
    with Perceiver(parameters=values) as p:
        return p.perceive(time_s, motion)
