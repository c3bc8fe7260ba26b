"""Flatten a Modelica model with pymoca and solve it into explicit CasADi functions.

pymoca gives the model as implicit residual equations ``0 = r(der(x), z, x, u, p, t)``.
The FMU needs explicit ``der(x) = f(x, u, p, t)`` and ``y = g(x, u, p, t)``. The
equations are sorted into blocks (a matching, then strongly connected components:
the BLT form) and each block is solved for its unknowns. A block linear in its unknowns is
solved symbolically (the 6x6 ``J(pose) der(pose) = v`` of a pose-space Stewart platform);
a nonlinear block that only outputs depend on (a platform's pose from its actuator
lengths) is torn to its iteration unknowns ``z`` and left to the FMU, which solves it by
Newton's method from its previous solutions (``fmi2_shell.c``). The state-independent part
of the right-hand side is split off (``mdl_ode_pre``) so that the shell evaluates it once
per distinct time of a step.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_bipartite_matching

from mcatune.conventions import SPECIFIC_FORCE, G
from mcatune.errors import ExportError, UnsupportedConstructError

from .pymoca_compat import PARSE_CACHE_DB, TRANSFER_OPTIONS
from .pymoca_compat import install as install_pymoca_patches

SOLVER_STEP_NAME = "solver_step_s"
SOLVER_STEP_DEFAULT_S = 1e-3

REST_INPUT_STARTS: dict[str, tuple[str, float]] = {SPECIFIC_FORCE[2]: ("m/s2", G)}
"""Inputs declared without a ``start`` that start here instead of 0 (name -> (unit, value)):
the specific force ``f_z`` is +g at rest (docs/conventions.md), so an FMU of ours whose
inputs nobody connects is at rest, not in free fall (issue 25: a washout started at f_z = 0
commanded a -1 g heave step). Every other input without a start starts at 0."""

_UNSUPPORTED = [
    (re.compile(r"\bwhen\b"), "'when' (events)"),
    (re.compile(r"\bpre\s*\("), "'pre()' (events)"),
    (re.compile(r"\breinit\s*\("), "'reinit()' (events)"),
    (re.compile(r"\bsample\s*\("), "'sample()' (events)"),
    (re.compile(r"\bedge\s*\("), "'edge()' (events)"),
    (re.compile(r"\bdelay\s*\("), "'delay()'"),
    (re.compile(r"\bcross\s*\("), "'cross()' (write the components out)"),
    (re.compile(r"\bexpandable\s+connector\b"), "an expandable connector"),
    (re.compile(r"\bflow\b"), "a 'flow' variable (acausal connectors)"),
    (re.compile(r"\bstream\b"), "a 'stream' variable"),
]
_CAUSAL = "only causal connectors 'connector X = input Real' / 'output Real' are supported"
_CONNECTOR = re.compile(r"\bconnector\s+(\w+)\s*(=\s*(\w+)?\s*(\w[\w.]*)?)?")
_FOR_OPEN = re.compile(r"\bfor\b[^;]*?\bloop\b")
_FOR_CLOSE = re.compile(r"\bend\s+for\b")
_CONNECT = re.compile(r"\bconnect\s*\(")


@dataclass(frozen=True)
class Variable:
    """One FMU-visible variable of the flattened model."""

    name: str
    description: str = ""
    unit: str = ""
    min: float = -math.inf
    max: float = math.inf
    start: float = math.nan


NUMERICAL_PREFIX = "numerical:"


def is_fixed(v: Variable) -> bool:
    """A parameter whose description starts with "Numerical:" is a numerical setting of the
    model, not something to tune: the FMU declares it ``fixed`` (settable before the end of
    initialisation only) and the shell refuses it later; every other one is ``tunable``."""
    return v.description.lower().startswith(NUMERICAL_PREFIX)


@dataclass
class SolvedModel:
    """The model in explicit form, ready for code generation.

    ``p`` is the full parameter vector: free parameters (``params``) then derived ones
    (``derived``); ``solver_step_s`` is not part of it (the C shell owns it). ``z`` are the
    unknowns of nonlinear algebraic loops that only outputs depend on (e.g. a platform's
    pose from its actuator lengths): the shell solves ``r(z) = 0`` by Newton, warm-started
    from its previous solution, before it evaluates the outputs.
    """

    name: str
    params: list[Variable]
    derived: list[Variable]
    inputs: list[Variable]
    outputs: list[Variable]
    states: list[Variable]
    ode: ca.Function  # (x, u, p, t, w) -> dx
    ode_pre: ca.Function  # (u, p, t) -> w: the state-independent part of the derivatives
    out: ca.Function  # (x, u, p, t, z) -> y
    derive: ca.Function  # (p_free) -> p_derived
    init: ca.Function  # (u, p, t) -> (x0, z guess)
    loop: ca.Function  # (z, x, u, p, t) -> (r, dr/dz): the nonlinear loop, if any
    residual: ca.Function  # (z, x, u, p, t) -> r
    loop_variables: list[Variable] = field(default_factory=list)  # z, solved by Newton
    notes: list[str] = field(default_factory=list)


def shell_config_lines(solved: SolvedModel) -> list[str]:
    """Lines of ``model_config.h`` that ``fmi2_shell.c`` reads beyond the sizes: which free
    parameters are fixed (``P_FIXED``, in value-reference order), so that ``fmi2SetReal``
    refuses them after initialisation."""
    flags = ", ".join("1" if is_fixed(v) else "0" for v in solved.params) or "0"
    return ["#define HAVE_P_FIXED 1", f"static const unsigned char P_FIXED[] = {{{flags}}};"]


def mo_files(modelica_dir: Path) -> list[Path]:
    """All Modelica sources of the library folder, in a stable order."""
    return sorted(p for p in Path(modelica_dir).rglob("*.mo") if p.is_file())


def check_supported(files: list[Path], root: Path) -> None:
    """Fail on the first construct outside the exporter's subset, naming file and line."""
    texts = {path: strip_comments(path.read_text(encoding="utf-8")) for path in files}

    def fail(path: Path, offset_or_line: int, what: str, *, is_line: bool = False) -> None:
        rel = path.relative_to(root.parent) if root.parent in path.parents else path
        text = texts[path]
        line = offset_or_line if is_line else text.count("\n", 0, offset_or_line) + 1
        raise UnsupportedConstructError(
            f"{rel}:{line}: {what} is not supported by the mcatune exporter"
        )

    for path, text in texts.items():
        for lineno, line in enumerate(text.splitlines(), start=1):
            for pattern, what in _UNSUPPORTED:
                if pattern.search(line):
                    fail(path, lineno, what, is_line=True)
    connectors: list[str] = []
    for path, text in texts.items():
        for m in _CONNECTOR.finditer(text):
            name, short, prefix, base = m.groups()
            if not short:
                fail(path, m.start(), f"connector {name} with members (a structured "
                                      f"connector; {_CAUSAL})")
            if prefix not in ("input", "output") or base != "Real":
                fail(path, m.start(), f"'connector {name} = "
                                      f"{' '.join(w for w in (prefix, base) if w)}' ({_CAUSAL})")
            if text[m.end():].lstrip().startswith("["):
                fail(path, m.start(), f"the array connector {name} ({_CAUSAL})")
            connectors.append(name)
    if connectors:
        names = "|".join(sorted(set(connectors)))
        array_decl = re.compile(rf"\b(?:{names})(?:\s*\[|\s+(?:\w+\s*,\s*)*\w+\s*\[)")
        for path, text in texts.items():
            for m in array_decl.finditer(text):
                fail(path, m.start(), "an array of connectors (declare scalar connectors "
                                      "and connect them one by one)")
    for path, text in texts.items():
        events = sorted([(m.start(), 1) for m in _FOR_OPEN.finditer(text)]
                        + [(m.start(), -1) for m in _FOR_CLOSE.finditer(text)]
                        + [(m.start(), 0) for m in _CONNECT.finditer(text)])
        depth = 0
        for offset, kind in events:
            depth += kind
            if kind == 0 and depth > 0:
                fail(path, offset, "'connect' inside a for-loop (write each connect out)")


def strip_comments(text: str) -> str:
    """Blank out comments and string literals, keeping line numbers."""

    def blank(m: re.Match) -> str:
        return re.sub(r"[^\n]", " ", m.group(0))

    return re.sub(r'//[^\n]*|/\*.*?\*/|"(?:[^"\\]|\\.)*"', blank, text, flags=re.S)


def parse_library(modelica_dir: Path):
    """Parse every ``.mo`` file below ``modelica_dir`` into one pymoca AST tree."""
    from pymoca import parser

    install_pymoca_patches()  # the parser patch must be in place before parsing
    tree = None
    files = mo_files(modelica_dir)
    if not files:
        raise ExportError(f"no Modelica sources (*.mo) under {modelica_dir}")
    check_supported(files, Path(modelica_dir))
    for path in files:
        try:
            parsed = parser.parse(path.read_text(encoding="utf-8"),
                                  cache_db=PARSE_CACHE_DB)
        except Exception as exc:  # the ANTLR parser raises bare exceptions
            raise ExportError(f"{path}: Modelica syntax error: {exc}") from exc
        if parsed is None:
            raise ExportError(f"{path}: Modelica syntax error")
        if tree is None:
            tree = parsed
        else:
            tree.extend(parsed)
    return tree


def _class_exists(tree, model: str) -> bool:
    node = tree
    for part in model.split("."):
        classes = getattr(node, "classes", {})
        if part not in classes:
            return False
        node = classes[part]
    return True


def _available_models(tree, prefix: str = "", node=None) -> list[str]:
    node = tree if node is None else node
    names = []
    for name, cls in getattr(node, "classes", {}).items():
        if name in ("Real", "Integer", "Boolean", "String", "StateSelect", "Clock"):
            continue
        full = f"{prefix}{name}"
        if getattr(cls, "type", "") in ("model", "block"):
            names.append(full)
        names.extend(_available_models(tree, full + ".", cls))
    return names


def flatten_model(modelica_dir: Path, model: str):
    """Return ``(casadi_model, flat_symbols)`` for ``model``; ``flat_symbols`` maps each
    flattened name to its pymoca symbol (descriptions, units)."""
    from pymoca import ast
    from pymoca.backends.casadi.api import generate_model
    from pymoca.tree import flatten

    install_pymoca_patches()
    tree = parse_library(modelica_dir)
    if not _class_exists(tree, model):
        available = ", ".join(_available_models(tree)) or "none"
        raise ExportError(f"model {model!r} not found under {modelica_dir} (models: {available})")
    try:
        flat = flatten(tree, ast.ComponentRef.from_string(model))
        symbols = dict(next(iter(flat.classes.values())).symbols)
        casadi_model = generate_model(tree, model, dict(TRANSFER_OPTIONS))
    except ExportError:
        raise
    except Exception as exc:
        raise UnsupportedConstructError(
            f"{model}: pymoca could not flatten the model ({type(exc).__name__}: {exc})"
        ) from exc
    return casadi_model, symbols


def _number(value) -> float:
    if isinstance(value, (int, float, np.floating, np.integer)):
        return float(value)
    try:
        dm = ca.DM(value)
        return float(dm) if dm.numel() == 1 else math.nan
    except Exception:
        try:
            return float(ca.evalf(value))
        except Exception:
            return math.nan


def _is_symbolic(value) -> bool:
    return isinstance(value, (ca.MX, ca.SX)) and not value.is_constant()


def _meta(var, symbols: dict) -> Variable:
    name = var.symbol.name()
    sym = symbols.get(name)
    description = (getattr(sym, "comment", "") or "").strip() if sym is not None else ""
    unit = getattr(var, "unit", "")
    unit = "" if not isinstance(unit, str) else unit
    if not unit and sym is not None:
        u = getattr(getattr(sym, "unit", None), "value", None)
        unit = u if isinstance(u, str) else ""
    lo, hi = _number(var.min), _number(var.max)
    return Variable(
        name=name,
        description=description,
        unit=unit,
        min=-math.inf if math.isnan(lo) else lo,
        max=math.inf if math.isnan(hi) else hi,
    )


def _strongly_connected(adj: list[list[int]]) -> list[list[int]]:
    """Tarjan's algorithm, iterative; returns components in reverse topological order
    (a component comes after every component it depends on... see caller)."""
    n = len(adj)
    index = [-1] * n
    low = [0] * n
    on_stack = [False] * n
    stack: list[int] = []
    comps: list[list[int]] = []
    counter = 0
    for root in range(n):
        if index[root] != -1:
            continue
        work = [(root, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = counter
                counter += 1
                stack.append(v)
                on_stack[v] = True
            recurse = False
            for j in range(i, len(adj[v])):
                w = adj[v][j]
                if index[w] == -1:
                    work.append((v, j + 1))
                    work.append((w, 0))
                    recurse = True
                    break
                if on_stack[w]:
                    low[v] = min(low[v], index[w])
            if recurse:
                continue
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack[w] = False
                    comp.append(w)
                    if w == v:
                        break
                comps.append(comp)
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[v])
    return comps


@dataclass
class AlgebraicLoop:
    """A nonlinear algebraic block left for the FMU to solve numerically.

    ``variables`` are its iteration unknowns (after tearing), ``residuals`` the equations
    ``0 = r`` in those unknowns and the known symbols, ``eliminated`` the block's other
    unknowns as expressions of the iteration unknowns (torn assignments)."""

    variables: list
    residuals: list
    eliminated: dict[str, object]


def _tear(block_eqs: list, block_vars: list) -> tuple[list, list, dict[str, object]]:
    """Eliminate from a nonlinear block every unknown that an equation assigns explicitly
    (the equation is linear in it with a nonzero numeric coefficient, e.g. ``R11 = cos(q6)
    cos(q4) - ...``): what stays is the smaller system Newton has to solve. Greedy: of the
    candidates, the unknown used by the fewest remaining equations goes first, so a shared
    unknown (a pose coordinate in six leg equations) stays an iteration unknown."""
    eqs, vars_ = list(block_eqs), list(block_vars)
    order: list[tuple[object, object]] = []
    while len(vars_) > 1:
        best = None
        for i, eq in enumerate(eqs):
            for j, var in enumerate(vars_):
                if not ca.depends_on(eq, var):
                    continue
                coef = ca.jacobian(eq, var)
                if not coef.is_constant() or float(ca.evalf(coef)) == 0.0:
                    continue
                uses = sum(1 for e in eqs if ca.depends_on(e, var))
                if best is None or uses < best[0]:
                    best = (uses, i, j, float(ca.evalf(coef)))
        if best is None:
            break
        _, i, j, coef = best
        var, eq = vars_[j], eqs[i]
        expr = -ca.substitute(eq, var, type(var)(0)) / coef
        eqs = [ca.substitute(e, var, expr) for k, e in enumerate(eqs) if k != i]
        vars_ = [v for k, v in enumerate(vars_) if k != j]
        order.append((var, expr))
    # Each eliminated unknown in terms of the iteration unknowns only (later eliminations
    # may appear in earlier expressions).
    syms = [v for v, _ in order]
    exprs = [e for _, e in order]
    for _ in range(len(order) + 1):
        if not syms or not any(ca.depends_on(e, ca.vertcat(*syms)) for e in exprs):
            break
        exprs = ca.substitute(exprs, syms, exprs)
    eliminated = {var.name(): expr for var, expr in zip(syms, exprs, strict=True)}
    return eqs, vars_, eliminated


def _undetermined(equations: list, unknowns: list) -> list[str]:
    """The unknowns of the underdetermined part of a system with fewer equations than
    unknowns: those reachable from an unknown that a maximum matching leaves unmatched by
    alternating paths (unknown -> an equation using it -> the unknown it is matched to)."""
    sp = ca.jacobian(ca.vertcat(*equations), ca.vertcat(*unknowns)).sparsity()
    rows, cols = sp.get_triplet()
    incidence = csr_matrix((np.ones(len(rows)), (rows, cols)),
                           shape=(len(equations), len(unknowns)))
    match = maximum_bipartite_matching(incidence, perm_type="column")  # eq -> unknown
    eqs_of = [[] for _ in unknowns]
    for e, u in zip(rows, cols, strict=True):
        eqs_of[u].append(e)
    matched = {int(u) for u in match if u >= 0}
    todo = [u for u in range(len(unknowns)) if u not in matched]
    seen = set(todo)
    while todo:
        for e in eqs_of[todo.pop()]:
            u = int(match[e])
            if u >= 0 and u not in seen:
                seen.add(u)
                todo.append(u)
    return [unknowns[u].name() for u in sorted(seen)]


def solve_blt_loops(
    equations: list[ca.MX], unknowns: list[ca.MX], what: str
) -> tuple[dict[str, ca.MX], list[AlgebraicLoop]]:
    """Solve ``0 = equations`` for ``unknowns`` block by block (BLT).

    Blocks linear in their unknowns are solved symbolically; a nonlinear block is torn
    (:func:`_tear`) and returned as an :class:`AlgebraicLoop`: its iteration unknowns stay
    symbols in every later expression. Returns (name -> expression, loops)."""
    n_eq, n_un = len(equations), len(unknowns)
    if n_eq != n_un:
        unused = ""
        if 0 < n_eq < n_un:  # e.g. a block input connected to nothing
            names = _undetermined(equations, unknowns)
            if names:
                unused = f"; not determined: {', '.join(names[:6])}"
        raise ExportError(
            f"{what}: {n_eq} equations for {n_un} unknowns; the model is not balanced{unused}"
        )
    if n_eq == 0:
        return {}, []
    r = ca.vertcat(*equations)
    w = ca.vertcat(*unknowns)
    sp = ca.jacobian(r, w).sparsity()
    rows, cols = sp.get_triplet()
    incidence = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_eq, n_un))
    match = maximum_bipartite_matching(incidence, perm_type="column")  # eq -> unknown
    if np.any(match < 0):
        unmatched = [str(equations[i]) for i in np.flatnonzero(match < 0)[:3]]
        raise ExportError(f"{what}: structurally singular system; unmatched equations: "
                          f"{'; '.join(unmatched)}")
    eq_of_unknown = np.empty(n_un, dtype=int)
    eq_of_unknown[match] = np.arange(n_eq)
    # Node = equation; edge e -> e' when e uses the unknown that e' solves for.
    adj: list[list[int]] = [[] for _ in range(n_eq)]
    for e, u in zip(rows, cols, strict=True):
        other = eq_of_unknown[u]
        if other != e:
            adj[e].append(int(other))
    blocks = _strongly_connected(adj)  # dependencies come first in Tarjan's output
    solved_syms: list[ca.MX] = []
    solved_exprs: list[ca.MX] = []
    result: dict[str, ca.MX] = {}
    loops: list[AlgebraicLoop] = []
    for block in blocks:
        block_eqs = [equations[e] for e in block]
        block_vars = [unknowns[match[e]] for e in block]
        res = ca.vertcat(*block_eqs)
        if solved_syms:
            res = ca.substitute([res], solved_syms, solved_exprs)[0]
        v = ca.vertcat(*block_vars)
        jac = ca.jacobian(res, v)
        if ca.depends_on(jac, v):
            eqs, tear_vars, eliminated = _tear(list(ca.vertsplit(res)), block_vars)
            position = {u.name(): k for k, u in enumerate(unknowns)}
            tear_vars = sorted(tear_vars, key=lambda x: position[x.name()])
            loops.append(AlgebraicLoop(tear_vars, eqs, eliminated))
            for var in block_vars:
                name = var.name()
                expr = eliminated.get(name, var)
                solved_syms.append(var)
                solved_exprs.append(expr)
                result[name] = expr
            continue
        r0 = ca.substitute(res, v, type(v).zeros(v.shape))
        sol = -r0 / jac if len(block) == 1 else ca.solve(jac, -r0)
        for k, var in enumerate(block_vars):
            solved_syms.append(var)
            solved_exprs.append(sol[k])
            result[var.name()] = sol[k]
    return result, loops


def solve_blt(
    equations: list[ca.MX], unknowns: list[ca.MX], what: str
) -> dict[str, ca.MX]:
    """Solve ``0 = equations`` for ``unknowns`` block by block; returns name -> expression
    in terms of the remaining (known) symbols. A nonlinear block is an error."""
    result, loops = solve_blt_loops(equations, unknowns, what)
    if loops:
        names = ", ".join(x.name() for x in loops[0].variables)
        raise UnsupportedConstructError(
            f"{what}: nonlinear algebraic loop in ({names}); the exporter solves only "
            f"blocks that are linear in their unknowns"
        )
    return result


def _resolve_derived(
    free_syms: list[ca.MX], derived_syms: list[ca.MX], derived_values: list[ca.MX]
) -> list[ca.MX]:
    """Express each derived parameter in the free parameters only."""
    for sym, value in zip(derived_syms, derived_values, strict=True):
        if ca.depends_on(value, sym):
            raise ExportError(
                f"the parameter {sym.name()} is bound to itself (pymoca binds a modifier "
                f"such as 'c(k = k)' to the component's own k: give the outer parameter "
                f"another name)"
            )
    exprs = list(derived_values)
    for _ in range(len(derived_syms) + 1):
        if not derived_syms or not any(ca.depends_on(e, ca.vertcat(*derived_syms)) for e in exprs):
            return exprs
        exprs = ca.substitute(exprs, derived_syms, exprs)
    raise ExportError("derived parameters depend on each other in a cycle")


def _to_sx(mx_syms: list[ca.MX], groups: list[list[ca.MX]]):
    """The same expressions in SX (flat scalar code: symbolic linear solves instead of
    numeric QR nodes, common subexpressions shared); None if a node cannot be expanded."""
    flat = [e for g in groups for e in g]
    if not flat:
        return [ca.SX.sym(s.name()) for s in mx_syms], [[] for _ in groups]
    try:
        f = ca.Function("flat", mx_syms, flat).expand()
    except Exception:
        return None
    sx_syms = [ca.SX.sym(s.name()) for s in mx_syms]
    values = f.call(sx_syms)
    out, k = [], 0
    for g in groups:
        out.append(values[k:k + len(g)])
        k += len(g)
    return sx_syms, out


KINKS = frozenset({ca.OP_FMIN, ca.OP_FMAX, ca.OP_FABS, ca.OP_IF_ELSE_ZERO, ca.OP_SIGN,
                     ca.OP_FLOOR, ca.OP_CEIL, ca.OP_LT, ca.OP_LE, ca.OP_EQ, ca.OP_NE,
                     ca.OP_NOT, ca.OP_AND, ca.OP_OR, ca.OP_FMOD, ca.OP_REMAINDER,
                     ca.OP_COPYSIGN, ca.OP_ATAN2})
"""CasADi operations whose result has a kink or a jump in their arguments (atan2: its
2 pi jump at the branch cut)."""


def smooth_parametric(dx, w_syms: list, w_exprs: list, varying) -> tuple[object, list, list]:
    """The state-independent parts ``w`` of ``dx`` (``casadi.extract_parametric``), with
    every kink that varies with ``varying`` (the inputs and the time) at the top of one --
    ``min``, ``max``, ``abs``, comparisons, if-else: a platform's command clamped to the
    stroke -- moved back into ``dx``, and identical parts merged. What stays in ``w`` is
    smooth in the inputs, so the shell may take its value at the middle of a sub-step from
    the values at the ends (``fmi2_shell.c`` ``pre_sub_step``); a clamp costs ``dx`` two
    comparisons. Returns ``(dx, w_syms, w_exprs)``."""
    if not w_exprs:
        return dx, w_syms, w_exprs
    new_syms: list = []
    new_exprs: list = []

    def leaf(e):
        if e.is_constant():
            return e
        for sym, known in zip(new_syms, new_exprs, strict=True):
            if ca.is_equal(known, e, 64):
                return sym
        new_syms.append(ca.SX.sym(f"w_{len(new_syms)}"))
        new_exprs.append(e)
        return new_syms[-1]

    def split(e):
        if e.op() in KINKS and ca.depends_on(e, varying):
            deps = [split(e.dep(i)) for i in range(e.n_dep())]
            return ca.SX.unary(e.op(), deps[0]) if len(deps) == 1 else \
                ca.SX.binary(e.op(), deps[0], deps[1])
        return leaf(e)

    replaced = [split(e) for e in w_exprs]
    dx = ca.substitute(dx, ca.vertcat(*w_syms), ca.vertcat(*replaced))
    return dx, new_syms, new_exprs


def _is_default(value: object) -> bool:
    """Whether pymoca filled in this attribute (no ``start`` declared): it marks its
    defaults with an int subclass ``_DefaultValue`` (pymoca 0.12; a private name, so
    matched by name: a pymoca without it gives False, and an undeclared start then stays 0)."""
    return type(value).__name__ == "_DefaultValue"


def solve_model(modelica_dir: Path, model: str) -> SolvedModel:
    """Flatten ``model`` and turn it into explicit CasADi functions."""
    m, symbols = flatten_model(modelica_dir, model)
    notes: list[str] = []

    params, derived, free_syms, derived_syms, derived_vals = [], [], [], [], []
    for v in m.parameters:
        meta = _meta(v, symbols)
        if meta.name == SOLVER_STEP_NAME:
            raise ExportError(f"{model}: the name {SOLVER_STEP_NAME!r} is reserved")
        if _is_symbolic(v.value):
            derived.append(meta)
            derived_syms.append(v.symbol)
            derived_vals.append(ca.MX(v.value))
        else:
            value = _number(v.value)
            if math.isnan(value):
                raise ExportError(f"{model}: parameter {meta.name} has no value")
            params.append(Variable(**{**meta.__dict__, "start": value}))
            free_syms.append(v.symbol)
    states = [v.symbol for v in m.states]
    ders = [v.symbol for v in m.der_states]
    algs = [v.symbol for v in m.alg_states]
    inputs = [v.symbol for v in m.inputs]
    t = m.time
    eqs = list(ca.vertsplit(ca.vertcat(*m.equations))) if m.equations else []
    init_eqs = list(ca.vertsplit(ca.vertcat(*m.initial_equations))) if m.initial_equations else []
    starts = []
    for v in m.states:
        start = v.start if _is_symbolic(v.start) else _number(v.start)
        starts.append(ca.MX(0.0 if isinstance(start, float) and math.isnan(start) else start))
    alg_starts = []  # the first guesses of iteration unknowns, if a loop needs them
    for v in m.alg_states:
        start = v.start if _is_symbolic(v.start) else _number(v.start)
        alg_starts.append(ca.MX(0.0 if isinstance(start, float) and math.isnan(start)
                                else start))

    mx_syms = free_syms + derived_syms + states + ders + algs + inputs + [t]
    groups = _to_sx(mx_syms, [eqs, derived_vals, init_eqs, starts, alg_starts])
    if groups is not None:
        sx_syms, (eqs, derived_vals, init_eqs, starts, alg_starts) = groups
        it = iter(sx_syms)
        free_syms, derived_syms, states, ders, algs, inputs = (
            [next(it) for _ in group] for group in (free_syms, derived_syms, states, ders, algs,
                                                    inputs)
        )
        t = next(it)
    else:
        notes.append("model kept as MX (a node could not be expanded to SX)")
    kind = ca.SX if groups is not None else ca.MX
    empty = kind(0, 1)

    derived_exprs = _resolve_derived(free_syms, derived_syms, derived_vals)
    p_all = free_syms + derived_syms

    solved, loops = solve_blt_loops(eqs, ders + algs, f"{model} (dynamic equations)")
    dx = ca.vertcat(*[solved[d.name()] for d in ders]) if ders else empty
    z_list = [v for loop in loops for v in loop.variables]
    z_sym = ca.vertcat(*z_list) if z_list else kind.sym("z", 0)
    if z_list and ca.depends_on(dx, z_sym):
        names = ", ".join(v.name() for v in z_list)
        raise UnsupportedConstructError(
            f"{model} (dynamic equations): the state derivatives depend on the nonlinear "
            f"algebraic loop in ({names}); the exporter solves such a loop only for outputs"
        )

    output_names = list(m.outputs)
    known = {**{s.name(): s for s in states}, **{s.name(): s for s in inputs}, **solved}
    missing = [n for n in output_names if n not in known]
    if missing:
        raise ExportError(f"{model}: outputs without a defining equation: {', '.join(missing)}")
    y = ca.vertcat(*[known[n] for n in output_names]) if output_names else empty

    x_sym = ca.vertcat(*states) if states else kind.sym("x", 0)
    u_sym = ca.vertcat(*inputs) if inputs else kind.sym("u", 0)
    p_sym = ca.vertcat(*p_all) if p_all else kind.sym("p", 0)
    pf_sym = ca.vertcat(*free_syms) if free_syms else kind.sym("pf", 0)
    opts = {"cse": True} if kind is ca.SX else {}

    # The part of the right-hand side that does not depend on the state (e.g. the inverse
    # kinematics of a commanded pose) as intermediate values w(u, p, t): RK4 evaluates the
    # right-hand side twice at the middle of a step and at the end of one sub-step and the
    # start of the next, so the shell computes w once per distinct time.
    w_exprs: list = []
    if kind is ca.SX and dx.numel() > 0:
        dx, w_syms, w_exprs = ca.extract_parametric(dx, ca.vertcat(u_sym, p_sym, t))
        dx, w_syms, w_exprs = smooth_parametric(dx, list(w_syms), list(w_exprs),
                                                ca.vertcat(u_sym, t))
        w_sym = ca.vertcat(*w_syms) if w_syms else kind.sym("w", 0)
    else:
        w_sym = kind.sym("w", 0)
    w_val = ca.vertcat(*w_exprs) if w_exprs else kind(0, 1)
    ode_pre = ca.Function("mdl_ode_pre", [u_sym, p_sym, t], [w_val], opts)
    ode = ca.Function("mdl_ode", [x_sym, u_sym, p_sym, t, w_sym], [dx], opts)
    out = ca.Function("mdl_out", [x_sym, u_sym, p_sym, t, z_sym], [y], opts)
    pd = ca.vertcat(*derived_exprs) if derived_exprs else empty
    derive = ca.Function("mdl_derive", [pf_sym], [pd], opts)
    # The loop: residual r(z, ...) and its Jacobian dr/dz (dense, column-major), for the
    # shell's Newton iteration; r alone for its chord steps.
    r_z = ca.vertcat(*[e for loop in loops for e in loop.residuals]) if z_list else empty
    jac_z = ca.densify(ca.jacobian(r_z, z_sym)) if z_list else kind(0, 0)
    loop_fn = ca.Function("mdl_loop", [z_sym, x_sym, u_sym, p_sym, t], [r_z, jac_z], opts)
    residual_fn = ca.Function("mdl_residual", [z_sym, x_sym, u_sym, p_sym, t], [r_z], opts)

    # Initial system: dynamic equations + initial equations + x = start for the states
    # that are fixed or not named in any initial equation.
    in_init = ca.vertcat(*init_eqs) if init_eqs else empty
    start_eqs = []
    for v, sym, start in zip(m.states, states, starts, strict=True):
        named = bool(init_eqs) and ca.depends_on(in_init, sym)
        if bool(v.fixed) or not named:
            start_eqs.append(sym - start)
    init_solved, init_loops = solve_blt_loops(
        eqs + init_eqs + start_eqs, states + ders + algs, f"{model} (initial equations)"
    )
    x0 = ca.vertcat(*[init_solved[s.name()] for s in states]) if states else empty
    init_z = [v for loop in init_loops for v in loop.variables]
    if init_z and ca.depends_on(x0, ca.vertcat(*init_z)):
        raise UnsupportedConstructError(
            f"{model} (initial equations): the initial state depends on a nonlinear "
            f"algebraic loop in ({', '.join(v.name() for v in init_z)})"
        )
    start_of = {a.name(): st for a, st in zip(algs, alg_starts, strict=True)}
    z0 = ca.vertcat(*[start_of[v.name()] for v in z_list]) if z_list else empty
    init = ca.Function("mdl_init", [u_sym, p_sym, t], [x0, z0], opts)
    if z_list:
        notes.append(f"nonlinear algebraic loop solved by Newton in the FMU: "
                     f"{', '.join(v.name() for v in z_list)}")

    def io_meta(vs) -> list[Variable]:
        out_vars = []
        for v in vs:
            meta = _meta(v, symbols)
            start = _number(v.start)
            if math.isnan(start) or _is_default(v.start):
                unit, at_rest = REST_INPUT_STARTS.get(meta.name, (None, 0.0))
                start = at_rest if unit is None or meta.unit == unit else 0.0
            out_vars.append(Variable(**{**meta.__dict__, "start": start}))
        return out_vars

    input_meta = io_meta(m.inputs)
    by_name = {v.symbol.name(): v for v in list(m.alg_states) + list(m.states)}
    output_meta = [_meta(by_name[n], symbols) if n in by_name else Variable(n)
                   for n in output_names]
    state_meta = [_meta(v, symbols) for v in m.states]
    alg_by_name = {v.symbol.name(): v for v in m.alg_states}
    loop_meta = [_meta(alg_by_name[v.name()], symbols) for v in z_list]
    return SolvedModel(
        name=model,
        params=params,
        derived=derived,
        inputs=input_meta,
        outputs=output_meta,
        states=state_meta,
        ode=ode,
        ode_pre=ode_pre,
        out=out,
        derive=derive,
        init=init,
        loop=loop_fn,
        residual=residual_fn,
        loop_variables=loop_meta,
        notes=notes,
    )
