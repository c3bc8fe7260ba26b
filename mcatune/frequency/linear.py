"""The linear model of a washout FMU, derived from the FMU's own equations.

Every FMU built by mcatune's exporter carries its equations as serialised CasADi functions
(``resources/mcatune_linear.json``, written by :func:`mcatune.builder.build.linear_resource`):
``x' = f(x, u, p, t)``, ``y = g(x, u, p, t, z)`` and, for a model with an output loop,
``0 = r(z, x, u, p, t)``. :func:`linear_model` linearises them with CasADi's automatic
differentiation (exact Jacobians, no finite differences) at the rest point the FMU starts
from: the inputs at rest (a washout's ``f_x .. w_z`` at ``(0, 0, G, 0, 0, 0)``, the
specific force of a vehicle at rest, docs/conventions.md; any other input at its start
value), the initial state the FMU computes from them, ``t = 0``. The result is a
:class:`~mcatune.frequency.lti.LinearModel` (numpy; ``to_control()`` gives a
``control.StateSpace``) with the FMU's input, output and state names, so any washout the
exporter builds gets its OMCT checks from its own equations (docs/frequency.md).

The point must be an equilibrium (``f = 0``) and every nonlinear limit must be inactive
there: a ``min``/``max`` whose bound (the operand that depends on parameters only) is the
selected value, or a ``min``/``max`` or comparison whose two operands are equal at that
point (a kink or a switch), has no linearisation; :class:`ActiveLimitError` names it (e.g. a
tilt-rate limit of 0). ``abs`` is not checked (its CasADi derivative at 0 is 0).

An FMU without the resource (a vendor's washout, or one built before it existed) raises
:class:`LinearModelUnavailable`: the OMCT checks then run through the FMU
(:func:`mcatune.frequency.sine_runs.omct_fmu`) or are reported as not available.
"""

from __future__ import annotations

import json
import math
import threading
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from mcatune.conventions import MOTION, G
from mcatune.errors import ConfigError, FmuError
from mcatune.frequency.lti import LinearModel
from mcatune.frequency.lti import frequency_response as frequency_response  # re-exported
from mcatune.models import DEFAULT_WASHOUT

RESOURCE = "resources/mcatune_linear.json"
"""Member of the FMU zip with the equations (``mcatune.builder.build.LINEAR_RESOURCE``)."""
FORMAT = 1
REST_INPUTS: dict[str, float] = dict(zip(MOTION, (0.0, 0.0, G, 0.0, 0.0, 0.0), strict=True))
"""A washout's inputs at rest (MOTION names): level and still, gravity in the force."""
SHELL_PARAMETERS = ("solver_step_s",)
"""Parameters of the FMU shell, not of the equations (ignored here)."""
EQUILIBRIUM_TOL = 1e-9
LOOP_TOL = 1e-12


class LinearModelUnavailable(FmuError):
    """The FMU carries no equations to linearise (not built by mcatune's exporter)."""


class ActiveLimitError(ConfigError):
    """A nonlinear limit is active (or at its kink) at the rest point."""


@dataclass(frozen=True)
class _Kink:
    """One ``min``/``max`` or comparison node of the equations."""

    op: str  # "min", "max", "<", "<="
    text: tuple[str, str]  # the operands as CasADi prints them (shortened)
    signal: tuple[bool, bool]  # whether each operand depends on x, u or z
    guards: tuple[tuple[int, ...], ...] = ((),)  # counts where all of one guard's conds hold


@dataclass
class Equations:
    """A washout FMU's equations, loaded once per file (:func:`load_equations`)."""

    path: Path
    model_name: str
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    parameters: dict[str, float]  # name -> start value
    input_starts: dict[str, float]
    loop_variables: tuple[str, ...]
    model: ca.Function
    init: ca.Function
    jacobians: ca.Function
    kinks: tuple[_Kink, ...] = ()
    kink_operands: ca.Function | None = None
    notes: list[str] = field(default_factory=list)
    rest_linearisation: RestLinearisation | None = field(default=None, repr=False)
    """The one-call linearisation at rest, made at the first :func:`linearise`."""

    def parameter_vector(self, parameters: Mapping[str, float] | None) -> np.ndarray:
        """The free-parameter vector: starts, overridden by ``parameters`` (checked)."""
        given = {k: float(v) for k, v in (parameters or {}).items()
                 if k not in SHELL_PARAMETERS}
        unknown = sorted(set(given) - set(self.parameters))
        if unknown:
            raise ConfigError(f"{self.path.name}: not parameters of {self.model_name}: "
                              f"{', '.join(unknown)}")
        values = {**self.parameters, **given}
        bad = [k for k, v in values.items() if not math.isfinite(v)]
        if bad:
            raise ConfigError(f"{self.path.name}: parameter {bad[0]} has no finite value")
        return np.array([values[k] for k in self.parameters], dtype=float)

    def rest_inputs(self, inputs: Mapping[str, float] | None = None) -> np.ndarray:
        """The input vector at rest: :data:`REST_INPUTS`, else start values, overridden by
        ``inputs``."""
        given = dict(inputs or {})
        unknown = sorted(set(given) - set(self.inputs))
        if unknown:
            raise ConfigError(f"{self.path.name}: not inputs of {self.model_name}: "
                              f"{', '.join(unknown)}")
        base = {n: REST_INPUTS.get(n, self.input_starts[n]) for n in self.inputs}
        return np.array([float({**base, **given}[n]) for n in self.inputs], dtype=float)


_CACHE: dict[tuple[str, int, int], Equations] = {}


def has_linear_model(fmu_path: Path | str) -> bool:
    """Whether the FMU carries the equations :func:`linear_model` needs."""
    try:
        with zipfile.ZipFile(fmu_path) as zf:
            return RESOURCE in zf.namelist()
    except (OSError, zipfile.BadZipFile):
        return False


def load_equations(fmu_path: Path | str) -> Equations:
    """The equations stored in an FMU built by mcatune's exporter (cached per file state).

    Raises :class:`LinearModelUnavailable` when the FMU has none, :class:`FmuError` when
    the file is missing or the resource unreadable."""
    path = Path(fmu_path)
    try:
        st = path.stat()
    except OSError:
        raise FmuError(f"washout FMU not found: {path}") from None
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key in _CACHE:
        return _CACHE[key]
    try:
        with zipfile.ZipFile(path) as zf:
            if RESOURCE not in zf.namelist():
                raise LinearModelUnavailable(
                    f"{path.name}: no linear model (the FMU lacks {RESOURCE}: not built by "
                    f"mcatune's exporter, or built before it stored one); run the OMCT "
                    f"checks through the FMU instead (omct_fmu, mcatune bode --fmu)")
            data = json.loads(zf.read(RESOURCE))
    except (OSError, zipfile.BadZipFile, ValueError) as exc:
        raise FmuError(f"{path.name}: cannot read {RESOURCE} ({exc})") from None
    if data.get("format") != FORMAT:
        raise LinearModelUnavailable(f"{path.name}: {RESOURCE} has format "
                                     f"{data.get('format')!r}, this mcatune reads {FORMAT}; "
                                     f"rebuild the FMU")
    try:
        model = ca.Function.deserialize(data["model"])
        init = ca.Function.deserialize(data["init"])
    except Exception as exc:  # CasADi raises RuntimeError for another version's format
        raise LinearModelUnavailable(
            f"{path.name}: its equations were stored by CasADi {data.get('casadi')} and do "
            f"not load in CasADi {ca.__version__} ({' '.join(str(exc).split())[:120]}); "
            f"rebuild the FMU") from None
    eq = _prepare(path, data, model, init)
    if len(_CACHE) > 32:
        _CACHE.clear()
    _CACHE[key] = eq
    return eq


def _prepare(path: Path, data: dict, model: ca.Function, init: ca.Function) -> Equations:
    """Named symbols, the Jacobian function and the kinks of the equations."""
    states, inputs, outputs = data["states"], data["inputs"], data["outputs"]
    params, loops = data["parameters"], data["loop_variables"]
    notes: list[str] = []
    if not model.is_a("SXFunction"):
        try:
            model = model.expand()
        except Exception:
            notes.append("equations kept as MX: limits at the rest point not checked")
    kind = ca.SX if model.is_a("SXFunction") else ca.MX

    def syms(names: list[str], fallback: str):
        if kind is ca.SX:
            return ca.vertcat(*[ca.SX.sym(n) for n in names]) if names else ca.SX(0, 1)
        return kind.sym(fallback, len(names))

    x, u, p, z = syms(states, "x"), syms(inputs, "u"), syms(params, "p"), syms(loops, "z")
    t = kind.sym("t")
    dx, y, r = model(x, u, p, t, z)
    jac = ca.Function(
        "mcatune_linearise", [x, u, p, t, z],
        [dx, y, r, ca.jacobian(dx, x), ca.jacobian(dx, u), ca.jacobian(y, x),
         ca.jacobian(y, u), ca.jacobian(y, z), ca.jacobian(r, z), ca.jacobian(r, x),
         ca.jacobian(r, u)],
    )
    kinks: list[_Kink] = []
    operands = None
    if kind is ca.SX:
        nodes, conds = _kink_nodes(ca.vertcat(dx, y, r))
        signal = ca.vertcat(x, u, z)
        firsts, seconds = [], []
        for op, a, b, guards in nodes:
            kinks.append(_Kink(op, (_short(a), _short(b)),
                               (bool(ca.depends_on(a, signal)), bool(ca.depends_on(b, signal))),
                               tuple(sorted(guards))))
            firsts.append(a)
            seconds.append(b)
        if nodes:
            operands = ca.Function("mcatune_kinks", [x, u, p, t, z],
                                   [ca.vertcat(*firsts), ca.vertcat(*seconds),
                                    ca.vertcat(*conds) if conds else ca.SX(0, 1)])
    return Equations(
        path=path, model_name=str(data.get("model_name", path.stem)), states=tuple(states),
        inputs=tuple(inputs), outputs=tuple(outputs),
        parameters=dict(zip(params, (float(v) for v in data["parameter_starts"]), strict=True)),
        input_starts=dict(zip(inputs, (float(v) for v in data["input_starts"]), strict=True)),
        loop_variables=tuple(loops), model=model, init=init, jacobians=jac,
        kinks=tuple(kinks), kink_operands=operands, notes=notes,
    )


_OPS = {ca.OP_FMIN: "min", ca.OP_FMAX: "max", ca.OP_LT: "<", ca.OP_LE: "<="}
"""The nodes checked (``==`` and ``!=`` are left out: CasADi writes a logical "not" as
``c == 0``, and an equality between real signals switches on a set of measure zero)."""


def _kink_nodes(expr: ca.SX) -> tuple[list[tuple[str, ca.SX, ca.SX, set]], list[ca.SX]]:
    """Every ``min``/``max``/comparison node of ``expr`` with its operands and the guards it
    sits under, and the guards' conditions. A guard is a tuple of indices into the condition
    list: the node counts where all of them are true (``if`` branches, which CasADi writes as
    ``if_else_zero(condition, value)``); an empty guard always counts."""
    conds: list[ca.SX] = []
    cond_index: dict[int, int] = {}
    nodes: dict[int, tuple[str, ca.SX, ca.SX, set]] = {}
    seen: set[tuple[int, tuple[int, ...]]] = set()
    stack: list[tuple[ca.SX, tuple[int, ...]]] = [(expr[i], ()) for i in range(expr.numel())]
    while stack:
        e, guard = stack.pop()
        if e.is_symbolic() or e.is_constant():
            continue
        key = (e.element_hash(), guard)
        if key in seen:
            continue
        seen.add(key)
        op, n = e.op(), e.n_dep()
        if op == ca.OP_IF_ELSE_ZERO:
            c = e.dep(0)
            k = cond_index.setdefault(c.element_hash(), len(conds))
            if k == len(conds):
                conds.append(c)
            stack.append((c, guard))
            stack.append((e.dep(1), tuple(sorted(set(guard) | {k}))))
            continue
        if op in _OPS and n == 2:
            h = e.element_hash()
            if h not in nodes:
                nodes[h] = (_OPS[op], e.dep(0), e.dep(1), set())
            nodes[h][3].add(guard)
        stack.extend((e.dep(k), guard) for k in range(n))
    return list(nodes.values()), conds


def _short(e: ca.SX, width: int = 60) -> str:
    text = " ".join(str(e).split())
    return text if len(text) <= width else text[: width - 3] + "..."


@dataclass(frozen=True)
class OperatingPoint:
    """The rest point a linear model is taken at (vectors in the FMU's name order)."""

    x: np.ndarray
    u: np.ndarray
    p: np.ndarray
    z: np.ndarray
    t: float = 0.0


def rest_point(eq: Equations, parameters: Mapping[str, float] | None = None,
               inputs: Mapping[str, float] | None = None) -> OperatingPoint:
    """The FMU's initial state with the inputs at rest; the output loop (if any) solved by
    Newton's method from the model's first guess. Raises :class:`ConfigError` when the
    state is not an equilibrium or the loop does not converge."""
    p = eq.parameter_vector(parameters)
    u = eq.rest_inputs(inputs)
    x0, z0 = (np.asarray(v, dtype=float).ravel() for v in eq.init(u, p, 0.0))
    z = z0.copy()
    if z.size:
        for _ in range(50):
            res = eq.jacobians(x0, u, p, 0.0, z)
            r, r_z = np.asarray(res[2]).ravel(), np.asarray(res[8])
            if np.max(np.abs(r)) <= LOOP_TOL * (1.0 + np.max(np.abs(z))):
                break
            z = z - np.linalg.solve(r_z, r)
        else:
            raise ConfigError(f"{eq.path.name}: the output loop "
                              f"({', '.join(eq.loop_variables)}) does not converge at rest")
    dx = np.asarray(eq.jacobians(x0, u, p, 0.0, z)[0]).ravel()
    if dx.size and np.max(np.abs(dx)) > EQUILIBRIUM_TOL * (1.0 + np.max(np.abs(x0))):
        k = int(np.argmax(np.abs(dx)))
        raise ConfigError(f"{eq.path.name}: not at rest with the inputs at rest "
                          f"(der({eq.states[k]}) = {dx[k]:.3g}); no linear model there")
    return OperatingPoint(x0, u, p, z, 0.0)


def check_limits(eq: Equations, point: OperatingPoint) -> None:
    """Raise :class:`ActiveLimitError` for the first limit active (or at a kink) at
    ``point``; see the module docstring."""
    if eq.kink_operands is None:
        return
    a_val, b_val, c_val = (np.asarray(v, dtype=float).ravel()
                           for v in eq.kink_operands(point.x, point.u, point.p, point.t, point.z))
    for kink, a, b in zip(eq.kinks, a_val, b_val, strict=True):
        if not any(kink.signal):
            continue  # between parameters only: constant near the point
        if not any(all(c_val[i] != 0 for i in g) for g in kink.guards):
            continue  # in an if-branch not taken at the point
        tie = abs(a - b) <= 1e-12 * (1.0 + abs(a) + abs(b))
        where = f"{kink.op}({kink.text[0]}, {kink.text[1]}) with values ({a:.6g}, {b:.6g})"
        if tie:
            raise ActiveLimitError(
                f"{eq.path.name}: at rest the equations sit on a limit's corner, so they have "
                f"no linear model there: {where}; give the limit a value that keeps the rest "
                f"point inside it")
        if kink.op in ("min", "max"):
            first = (a < b) == (kink.op == "min")
            chosen = 0 if first else 1
            if not kink.signal[chosen]:
                raise ActiveLimitError(
                    f"{eq.path.name}: a limit is active at rest, so the washout has no linear "
                    f"model there: {where} selects the bound {kink.text[chosen]}")


class RestLinearisation:
    """:func:`linearise` at rest for many parameter sets, in one CasADi call: the rest
    point (``init``), the equilibrium check, the limits' operands and the Jacobians composed
    over the parameter vector and evaluated in place through numpy buffers (before: four
    calls and their conversions, 0.74 ms a set against 0.05 ms, measured in one process).

    The same functions at the same point as :func:`rest_point`, :func:`check_limits` and
    the Jacobians of :func:`linearise`'s exact path, so the same matrices, bit for bit
    (tests/test_linear_model.py). Where that path could raise (not at rest, a limit active
    or on a corner: checked here conservatively, without the guards of if-branches) the
    call returns None and :func:`linearise` takes the exact path, so its errors and
    messages stay the only ones. Not for a model with an output loop (Newton's method at
    rest): :meth:`for_equations` gives None there. One per :class:`Equations`, shared by the
    threads of a process (a lock around the buffers)."""

    def __init__(self, eq: Equations) -> None:
        if eq.loop_variables:
            raise ValueError(f"{eq.path.name}: a model with an output loop has no one-call "
                             f"linearisation")
        self.equations = eq
        nx, nu, ny = len(eq.states), len(eq.inputs), len(eq.outputs)
        p = ca.MX.sym("p", len(eq.parameters))
        u = ca.DM(eq.rest_inputs())
        z = ca.MX(0, 1)
        x0, _ = eq.init(u, p, 0.0)
        res = eq.jacobians(x0, u, p, 0.0, z)
        outs = [x0, res[0], res[3], res[4], res[5], res[6]]
        self.cuts = np.cumsum([0, nx, nx, nx * nx, nx * nu, ny * nx, ny * nu])
        self.n_kinks = 0
        if eq.kink_operands is not None:
            first, second, _ = eq.kink_operands(x0, u, p, 0.0, z)
            outs += [first, second]
            kinks = eq.kinks
            self.n_kinks = len(kinks)
            self.any_signal = np.array([any(k.signal) for k in kinks], dtype=bool)
            self.is_min = np.array([k.op == "min" for k in kinks], dtype=bool)
            self.is_limit = np.array([k.op in ("min", "max") for k in kinks], dtype=bool)
            self.signal = np.array([k.signal for k in kinks], dtype=bool).reshape(-1, 2)
        flat = ca.vertcat(*[ca.vec(ca.densify(o)) for o in outs])
        self.fn = ca.Function("mcatune_rest_linearise", [p], [flat])
        self.name = eq.model_name.rsplit(".", 1)[-1]
        self._lock = threading.Lock()
        # evaluated in place through numpy buffers: converting the DM result to numpy
        # cost ~85 us, the call itself ~15 us (CasADi >= 3.6; else the plain call)
        self._p = np.zeros(len(eq.parameters))
        self._out = np.zeros(self.fn.nnz_out(0))
        self._buffer = None
        if hasattr(self.fn, "buffer"):
            self._buffer, self._run = self.fn.buffer()
            self._buffer.set_arg(0, memoryview(self._p))
            self._buffer.set_res(0, memoryview(self._out))

    @classmethod
    def for_equations(cls, eq: Equations) -> RestLinearisation | None:
        """The one of ``eq`` (made at the first call, kept with the equations); None for a
        model with an output loop."""
        if eq.loop_variables:
            return None
        if eq.rest_linearisation is None:
            eq.rest_linearisation = cls(eq)
        return eq.rest_linearisation

    def __call__(self, parameters: Mapping[str, float] | None = None) -> LinearModel | None:
        """The linear model at rest, or None where the exact path must decide (it raises,
        or a limit sits in an if-branch not taken)."""
        eq = self.equations
        p = eq.parameter_vector(parameters)
        if self._buffer is not None:
            with self._lock:
                self._p[:] = p
                self._run()
                values = self._out.copy()
        else:
            values = np.asarray(self.fn(p), dtype=float).ravel()
        nx, nu, ny = len(eq.states), len(eq.inputs), len(eq.outputs)
        cut = self.cuts
        x0, dx = values[:nx], values[nx:2 * nx]
        if dx.size and np.max(np.abs(dx)) > EQUILIBRIUM_TOL * (1.0 + np.max(np.abs(x0))):
            return None  # not at rest: the exact path raises
        if self.n_kinks:
            a_val = values[cut[-1]:cut[-1] + self.n_kinks]
            b_val = values[cut[-1] + self.n_kinks:]
            tie = np.abs(a_val - b_val) <= 1e-12 * (1.0 + np.abs(a_val) + np.abs(b_val))
            first = (a_val < b_val) == self.is_min
            chosen = np.where(first, self.signal[:, 0], self.signal[:, 1])
            if np.any(self.any_signal & (tie | (self.is_limit & ~chosen))):
                return None  # the exact path raises, unless in a branch not taken
        return LinearModel(values[cut[2]:cut[3]].reshape(nx, nx, order="F"),
                           values[cut[3]:cut[4]].reshape(nx, nu, order="F"),
                           values[cut[4]:cut[5]].reshape(ny, nx, order="F"),
                           values[cut[5]:cut[6]].reshape(ny, nu, order="F"),
                           inputs=eq.inputs, outputs=eq.outputs, states=eq.states,
                           name=self.name)


def linearise(eq: Equations, parameters: Mapping[str, float] | None = None,
              inputs: Mapping[str, float] | None = None) -> LinearModel:
    """:func:`linear_model` for already loaded equations: at rest (``inputs=None``) by the
    one-call :class:`RestLinearisation`, else (or where that one leaves the decision to it)
    by :func:`linearise_exact`."""
    if inputs is None:
        fast = RestLinearisation.for_equations(eq)
        if fast is not None:
            model = fast(parameters)
            if model is not None:
                return model
    return linearise_exact(eq, parameters, inputs)


def linearise_exact(eq: Equations, parameters: Mapping[str, float] | None = None,
                    inputs: Mapping[str, float] | None = None) -> LinearModel:
    """The linear model step by step: :func:`rest_point` (Newton's method on an output
    loop), :func:`check_limits` with the guards of if-branches, the Jacobians, the
    implicit-function theorem for the loop. Raises as :func:`linear_model` says."""
    pt = rest_point(eq, parameters, inputs)
    check_limits(eq, pt)
    res = [np.asarray(v, dtype=float) for v in eq.jacobians(pt.x, pt.u, pt.p, pt.t, pt.z)]
    _, _, _, a, b, c, d, g_z, r_z, r_x, r_u = res
    nx, nu, ny = len(eq.states), len(eq.inputs), len(eq.outputs)
    a, b = a.reshape(nx, nx), b.reshape(nx, nu)
    c, d = c.reshape(ny, nx), d.reshape(ny, nu)
    if pt.z.size:  # implicit function theorem: dz = -r_z^-1 (r_x dx + r_u du)
        sol = np.linalg.solve(r_z, np.hstack([r_x, r_u]))
        c = c - g_z @ sol[:, :nx]
        d = d - g_z @ sol[:, nx:]
    return LinearModel(a, b, c, d, inputs=eq.inputs, outputs=eq.outputs, states=eq.states,
                       name=eq.model_name.rsplit(".", 1)[-1])


def linear_model(fmu_path: Path | str, parameters: Mapping[str, float] | None = None, *,
                 inputs: Mapping[str, float] | None = None) -> LinearModel:
    """The washout FMU's equations linearised at rest, as a named
    :class:`~mcatune.frequency.lti.LinearModel` (``.to_control()``: a
    ``control.StateSpace``; ``mt.linear_model`` returns that).

    Parameters
    ----------
    fmu_path
        An FMU built by mcatune's exporter (any model: the linearisation is generic).
    parameters
        Values by FMU name; the others keep their start values. ``solver_step_s`` (the
        shell's step) is ignored.
    inputs
        Input values of the operating point other than rest (rarely needed).

    Returns
    -------
    LinearModel
        Continuous time, from the input deviations (m/s^2, rad/s) to the output deviations,
        with the FMU's input, output and state names (``sys.input_labels`` ...).

    Raises
    ------
    LinearModelUnavailable
        The FMU carries no equations.
    ActiveLimitError
        A limit is active at rest (named in the message).
    ConfigError
        An unknown parameter, or a rest point that is not an equilibrium.
    """
    return linearise(load_equations(fmu_path), parameters, inputs)


def parameter_defaults(fmu_path: Path | str) -> dict[str, float]:
    """The free parameters' start values stored with the equations."""
    return dict(load_equations(fmu_path).parameters)


class WashoutDefaults(dict):
    """``{parameter: start value}`` of a washout FMU that remembers the FMU it was read
    from (``fmu_path``), so a model built from these defaults is that FMU's."""

    fmu_path: Path | None = None

    def __reduce__(self):
        return (_washout_defaults_from, (dict(self), self.fmu_path))


def _washout_defaults_from(values: dict, fmu_path: Path | None) -> WashoutDefaults:
    out = WashoutDefaults(values)
    out.fmu_path = fmu_path
    return out


def washout_defaults(fmu_path: Path | str | None = None) -> WashoutDefaults:
    """Start values of the washout FMU's parameters (``causality="parameter"``), by name,
    from its model description (so a vendor's FMU has them too).

    ``fmu_path=None``: the project's default washout, built from ``mcatune/modelica/`` first
    if missing or stale (``mcatune.builder.ensure_fmu``)."""
    from fmpy import read_model_description

    if fmu_path is None:
        # the exporter only for the default washout (see omct.washout_fmu_path)
        from mcatune.builder import ensure_fmu  # lazy: pymoca+antlr, 0.12-0.36 s

        fmu_path = ensure_fmu(DEFAULT_WASHOUT)
    path = Path(fmu_path)
    if not path.is_file():
        raise FmuError(f"washout FMU not found: {path}")
    md = read_model_description(str(path))
    return _washout_defaults_from({
        v.name: float(v.start)
        for v in md.modelVariables
        if v.causality == "parameter" and v.start is not None
    }, path)
