"""Linear time-invariant models in numpy: what the frequency layer computes with.

:class:`LinearModel` (a named continuous-time state space) and :class:`TransferFunction` (a
SISO ratio of polynomials) carry what the tune, verdict and report paths need: frequency
responses (one batched solve, or polynomial evaluation), poles, sub-systems by name, a
transfer function's state-space form. They are written here rather than
taken from python-control because importing python-control imports scipy.signal and
matplotlib.pyplot, 1.2 s of the tune command's 2.3 s of imports for 0.07 s of arithmetic
(issue 26, docs/frequency.md); ``to_control()`` gives the python-control object for users
and for the tests, which keep python-control as the independent reference.

This module imports numpy only (no CasADi, pandas or matplotlib), so
:mod:`mcatune.evaluation.vestibular` and :mod:`mcatune.evaluation.envelope` can use it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


def _matrix(value: Any, shape: tuple[int, int], what: str) -> np.ndarray:
    m = np.array(value, dtype=float, copy=True)
    if m.size == 0:
        m = np.zeros(shape)
    m = m.reshape(shape) if m.ndim < 2 else m
    if m.shape != shape:
        raise ValueError(f"{what} must be {shape[0]}x{shape[1]}, got {m.shape}")
    m.flags.writeable = False
    return m


def _labels(given: Sequence[str] | None, n: int, prefix: str) -> tuple[str, ...]:
    """Names as given, else python-control's defaults (``u[0]``, ``y[0]``, ``x[0]``)."""
    names = tuple(str(v) for v in given) if given is not None else tuple(
        f"{prefix}[{k}]" for k in range(n))
    if len(names) != n:
        raise ValueError(f"{len(names)} names for {n} {prefix} signals")
    return names


@dataclass(frozen=True, eq=False, init=False)
class LinearModel:
    """``x' = A x + B u``, ``y = C x + D u``, continuous time, with signal names.

    The attribute names are python-control's (``A B C D``, ``input_labels``,
    ``output_labels``, ``state_labels``, ``nstates``, ``name``), so code written for a
    ``control.StateSpace`` reads a model the same way; :meth:`to_control` converts."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    states: tuple[str, ...]
    name: str

    def __init__(self, A: Any, B: Any, C: Any, D: Any, *,  # noqa: N803 (control's names)
                 inputs: Sequence[str] | None = None, outputs: Sequence[str] | None = None,
                 states: Sequence[str] | None = None, name: str = "sys") -> None:
        a = np.array(A, dtype=float)
        n = a.shape[0] if a.size else 0
        d = np.atleast_2d(np.array(D, dtype=float))
        b = np.array(B, dtype=float)
        c = np.array(C, dtype=float)
        nu = b.shape[1] if b.ndim == 2 and b.size else d.shape[1]
        ny = c.shape[0] if c.ndim == 2 and c.size else d.shape[0]
        set_ = object.__setattr__
        set_(self, "A", _matrix(a, (n, n), "A"))
        set_(self, "B", _matrix(b, (n, nu), "B"))
        set_(self, "C", _matrix(c, (ny, n), "C"))
        set_(self, "D", _matrix(d, (ny, nu), "D"))
        set_(self, "inputs", _labels(inputs, nu, "u"))
        set_(self, "outputs", _labels(outputs, ny, "y"))
        set_(self, "states", _labels(states, n, "x"))
        set_(self, "name", str(name))

    # -- python-control's attribute names -------------------------------------------------
    @property
    def input_labels(self) -> list[str]:
        return list(self.inputs)

    @property
    def output_labels(self) -> list[str]:
        return list(self.outputs)

    @property
    def state_labels(self) -> list[str]:
        return list(self.states)

    @property
    def nstates(self) -> int:
        return self.A.shape[0]

    @property
    def ninputs(self) -> int:
        return self.B.shape[1]

    @property
    def noutputs(self) -> int:
        return self.C.shape[0]

    def __repr__(self) -> str:
        return (f"LinearModel({self.name!r}: {self.nstates} states, inputs "
                f"{', '.join(self.inputs)}; outputs {', '.join(self.outputs)})")

    # -- computations ---------------------------------------------------------------------
    def _index(self, keys: Sequence[str | int] | str | int, names: tuple[str, ...],
               what: str) -> list[int]:
        items = [keys] if isinstance(keys, str | int) else list(keys)
        out = []
        for k in items:
            if isinstance(k, str):
                if k not in names:
                    raise KeyError(f"{self.name}: no {what} {k!r}")
                out.append(names.index(k))
            else:
                out.append(int(k))
        return out

    def subsystem(self, outputs: Sequence[str | int] | str | int,
                  inputs: Sequence[str | int] | str | int) -> LinearModel:
        """The model from ``inputs`` to ``outputs`` (names or indices), all states kept."""
        i = self._index(outputs, self.outputs, "output")
        j = self._index(inputs, self.inputs, "input")
        return LinearModel(self.A, self.B[:, j], self.C[i, :], self.D[np.ix_(i, j)],
                           inputs=[self.inputs[k] for k in j],
                           outputs=[self.outputs[k] for k in i], states=self.states,
                           name=self.name)

    def frequency_response(self, omega_rad_s: Any) -> np.ndarray:
        """``C (j w I - A)^-1 B + D`` at every frequency: (n_w, n_outputs, n_inputs),
        complex, by batched linear solves (no transfer-function polynomials), one per
        decoupled part of ``A`` (:func:`state_blocks`; the washout's 30 states fall apart
        into parts of 11, 11, 5 and 3, a third of the time of one 30-state solve), each
        with only the inputs that reach it and the outputs it reaches."""
        w = np.atleast_1d(np.asarray(omega_rad_s, dtype=float))
        a, b, c, d = self.A, self.B, self.C, self.D
        out = np.empty((w.size, *d.shape), dtype=complex)
        out[:] = d
        jw = 1j * w[:, None]
        for idx in state_blocks(a):
            b_k, c_k = b[idx], c[:, idx]
            cols = np.flatnonzero(np.any(b_k != 0, axis=0))
            rows = np.flatnonzero(np.any(c_k != 0, axis=1))
            if not (cols.size and rows.size):
                continue
            k = idx.size
            m = np.empty((w.size, k, k), dtype=complex)
            m[:] = -a[np.ix_(idx, idx)]
            diag = np.arange(k)
            m[:, diag, diag] += jw
            x = np.linalg.solve(m, np.broadcast_to(b_k[:, cols].astype(complex),
                                                   (w.size, k, cols.size)))
            out[:, rows[:, None], cols[None, :]] += c_k[rows] @ x
        return out

    def poles(self) -> np.ndarray:
        """The eigenvalues of ``A`` (complex)."""
        return np.linalg.eigvals(self.A).astype(complex) if self.nstates else np.zeros(0, complex)

    def to_control(self) -> Any:
        """This model as a named ``control.StateSpace`` (python-control imported here)."""
        import control  # lazy: +1.2 s (scipy.signal, matplotlib.pyplot); users' scripts only

        return control.ss(self.A, self.B, self.C, self.D, inputs=list(self.inputs),
                          outputs=list(self.outputs), states=list(self.states),
                          name=self.name)


_BLOCKS: dict[bytes, tuple[np.ndarray, ...]] = {}


def state_blocks(a: np.ndarray) -> tuple[np.ndarray, ...]:
    """The states of ``A``'s decoupled parts: the connected components of the graph with an
    edge wherever ``A[i, j]`` or ``A[j, i]`` is not exactly 0, each as sorted indices (the
    states of one part never drive another's, so the resolvent is block diagonal in them).
    Kept per sparsity pattern (a washout's does not change with its parameter values, bar
    a gain of exactly 0)."""
    a = np.asarray(a)
    n = a.shape[0]
    nonzero = a != 0
    key = n.to_bytes(4, "little") + np.packbits(nonzero).tobytes()
    found = _BLOCKS.get(key)
    if found is not None:
        return found
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i, j in zip(*np.nonzero(nonzero), strict=True):
        ri, rj = root(int(i)), root(int(j))
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    labels = np.array([root(i) for i in range(n)], dtype=int)
    blocks = tuple(np.flatnonzero(labels == r) for r in np.unique(labels))
    if len(_BLOCKS) > 64:
        _BLOCKS.clear()
    _BLOCKS[key] = blocks
    return blocks


def frequency_response(sys: Any, omega_rad_s: Any) -> np.ndarray:
    """:meth:`LinearModel.frequency_response` of ``sys`` (anything :func:`as_linear_model`
    takes): (n_w, n_outputs, n_inputs), complex."""
    return as_linear_model(sys).frequency_response(omega_rad_s)


def _trim(coefficients: Any) -> np.ndarray:
    """Polynomial coefficients (highest power first) without leading zeros; ``[0.]`` for
    the zero polynomial."""
    c = np.atleast_1d(np.asarray(coefficients, dtype=float)).ravel()
    nz = np.flatnonzero(c)
    return c[nz[0]:].copy() if nz.size else np.zeros(1)


@dataclass(frozen=True, eq=False, init=False)
class TransferFunction:
    """A SISO transfer function ``num(s) / den(s)`` (coefficients highest power first),
    evaluated by polynomials (numpy's Horner scheme); :meth:`to_control` converts."""

    num: np.ndarray
    den: np.ndarray

    def __init__(self, num: Any, den: Any) -> None:
        n, d = _trim(num), _trim(den)
        if not np.any(d):
            raise ValueError("the denominator of a transfer function must not be zero")
        n.flags.writeable = False
        d.flags.writeable = False
        object.__setattr__(self, "num", n)
        object.__setattr__(self, "den", d)

    def __call__(self, s: Any) -> Any:
        """The value at the complex frequency ``s`` (scalar or array)."""
        s = np.asarray(s, dtype=complex)
        return np.polyval(self.num, s) / np.polyval(self.den, s)

    def __repr__(self) -> str:
        return f"TransferFunction(num={self.num.tolist()}, den={self.den.tolist()})"

    def frequency_response(self, omega_rad_s: Any) -> np.ndarray:
        """The complex response at ``j omega`` (1-D, one value per frequency)."""
        return self(1j * np.atleast_1d(np.asarray(omega_rad_s, dtype=float)))

    def poles(self) -> np.ndarray:
        return np.roots(self.den).astype(complex)

    def zeros(self) -> np.ndarray:
        return np.roots(self.num).astype(complex)

    def dc_gain(self) -> float:
        """The value at ``s = 0`` (inf with a pole there)."""
        return float(self.num[-1] / self.den[-1]) if self.den[-1] else float("inf")

    def to_linear_model(self, input: str = "u[0]", output: str = "y[0]",  # noqa: A002
                        name: str = "sys") -> LinearModel:
        """Controllable canonical form (as ``scipy.signal.tf2ss`` builds it); the
        transfer function must be proper."""
        den = self.den / self.den[0]
        num = self.num / self.den[0]
        n = den.size - 1
        if num.size > den.size:
            raise ValueError(f"{self!r} is improper: no state-space form")
        num = np.concatenate([np.zeros(den.size - num.size), num])
        d = num[0]
        if n == 0:
            return LinearModel(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[d]],
                               inputs=[input], outputs=[output], name=name)
        a = np.zeros((n, n))
        a[0] = -den[1:]
        a[np.arange(1, n), np.arange(n - 1)] = 1.0
        b = np.zeros((n, 1))
        b[0, 0] = 1.0
        c = (num[1:] - d * den[1:])[None, :]
        return LinearModel(a, b, c, [[d]], inputs=[input], outputs=[output], name=name)

    def to_control(self) -> Any:
        """This transfer function as a ``control.TransferFunction`` (python-control
        imported here)."""
        import control  # lazy: +1.2 s (scipy.signal, matplotlib.pyplot); users' scripts only

        return control.tf(self.num, self.den)


def as_linear_model(sys: Any) -> LinearModel:
    """``sys`` as a :class:`LinearModel`: one already, a :class:`TransferFunction`, or a
    python-control system (read through its attributes, so python-control is not
    imported): a state space (``A B C D`` and the labels) or a SISO transfer function
    (``num``/``den``, put in controllable canonical form)."""
    if isinstance(sys, LinearModel):
        return sys
    if isinstance(sys, TransferFunction):
        return sys.to_linear_model()
    if all(hasattr(sys, k) for k in ("A", "B", "C", "D")):
        return LinearModel(sys.A, sys.B, sys.C, sys.D,
                           inputs=getattr(sys, "input_labels", None),
                           outputs=getattr(sys, "output_labels", None),
                           states=getattr(sys, "state_labels", None),
                           name=getattr(sys, "name", None) or "sys")
    if hasattr(sys, "num") and hasattr(sys, "den"):
        return as_transfer_function(sys).to_linear_model(name=getattr(sys, "name", None)
                                                         or "sys")
    raise TypeError(f"not a linear system: {type(sys).__name__}")


def as_transfer_function(sys: Any) -> TransferFunction:
    """A SISO :class:`TransferFunction` from one, or from a python-control
    ``TransferFunction`` (its ``num[0][0]``, ``den[0][0]``)."""
    if isinstance(sys, TransferFunction):
        return sys
    num, den = sys.num, sys.den
    if len(num) != 1 or len(num[0]) != 1:
        raise ValueError("only a SISO transfer function converts (one input, one output)")
    return TransferFunction(num[0][0], den[0][0])


__all__ = ["LinearModel", "TransferFunction", "as_linear_model", "as_transfer_function",
           "frequency_response"]
