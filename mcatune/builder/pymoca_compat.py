"""Compatibility shim between pymoca 0.12 and CasADi 3.6/3.7 (docs/exporter.md).

pymoca resolves a Modelica function call ``f(x)`` by ``hasattr(casadi.MX, "f")``; CasADi
spells several elementary functions differently, so without these entries pymoca reports
"Unknown function". Each line says which Modelica name maps to which CasADi method.

Causal connectors (``connector RealInput = input Real``, the style of the Modelica Standard
Library's ``Blocks.Interfaces``) need two patches, see :func:`_install_causal_connectors`.
"""

from __future__ import annotations

from pymoca import ast as _ast
from pymoca import parser as _parser
from pymoca.backends.casadi import generator as _generator
from pymoca.tree import _flattening
from pymoca.tree.instance import InstanceClass

PARSE_CACHE_DB = "mcatune_compat_1.db"
"""pymoca caches parsed files (pickled ASTs keyed by the text) in a SQLite file; the parser
patch below adds an attribute to the AST, so the exporter keeps its own cache file: an AST
parsed without the patch is never read back."""

_EXTRA_OPS = {
    # Modelica name: the casadi function that computes it (added to MX as a method,
    # since pymoca calls ``getattr(operand, OP_MAP[name])``)
    "asin": "asin",  # CasADi spells the MX method arcsin; casadi.asin is the function
    "acos": "acos",
    "atan": "atan",
    "atan2": "atan2",  # casadi.MX has no arctan2 method at all
    "tanh": "tanh",
}

TRANSFER_OPTIONS = {
    # Keep every parameter symbolic (tunable) and derived parameters as expressions.
    "expand_vectors": True,
    "replace_constant_values": True,
    "replace_parameter_expressions": False,
    "replace_parameter_values": False,
    "resolve_parameter_values": False,
    # True would drop outputs that alias another variable.
    "detect_aliases": False,
    "cache": False,
    # for-equations become CasADi map calls and if-expressions switch calls; the BLT solve
    # differentiates block after block, nesting them into huge derivative functions (a
    # Stewart platform ran > 8 min). Expanded to SX the same model builds in ~2 s.
    "expand_mx": True,
}


def install() -> None:
    """Teach pymoca the missing function names (idempotent)."""
    import casadi as ca

    for name, func in _EXTRA_OPS.items():
        method = f"_mcatune_{name}"
        if not hasattr(ca.MX, method):
            setattr(ca.MX, method, getattr(ca, func))
        _generator.OP_MAP[name] = method
    # noEvent(e) is e: the exporter has no events anyway.
    if not hasattr(ca.MX, "_mcatune_noEvent"):
        ca.MX._mcatune_noEvent = lambda expr: expr
    _generator.OP_MAP["noEvent"] = "_mcatune_noEvent"
    # smooth(order, e) is e: pymoca calls order._mcatune_smooth(e).
    if not hasattr(ca.MX, "_mcatune_smooth"):
        ca.MX._mcatune_smooth = lambda order, expr: expr
    _generator.OP_MAP["smooth"] = "_mcatune_smooth"
    # CasADi >= 3.8 has no MX.__div__; __truediv__ exists in every supported version.
    _generator.OP_MAP["/"] = "__truediv__"
    _install_function_names()
    _install_causal_connectors()


def _install_function_names() -> None:
    """pymoca names the CasADi function of a Modelica function by its full dotted name
    (``Pkg.f``), which CasADi rejects ("Function name is not valid"): use ``Pkg_f``."""
    cls = _generator.Generator
    if getattr(cls.get_function, "_mcatune", False):
        return
    original = cls.get_function

    def get_function(self, function_name):
        tree = self.root.classes.get(function_name)
        if tree is not None and "." in tree.name:
            tree.name = tree.name.replace(".", "_")
        return original(self, function_name)

    get_function._mcatune = True  # type: ignore[attr-defined]
    cls.get_function = get_function


def _install_causal_connectors() -> None:
    """Make ``connector RealInput = input Real`` work as in the Modelica Standard Library.

    pymoca 0.12 has two gaps (found by probing): its parser drops the ``input``/``output``
    of a short class definition (``= input Real``), so a top-level ``RealInput u`` is no
    FMU input; and its flattening treats every connector as a structured one, replaces the
    connector's own variable by a stub (``u`` disappears, KeyError 'g.u'). The parser now
    records the prefix on the class (``_mcatune_base_prefix``), and a connector that is a
    short class of a builtin type keeps its variable: at the top level with the recorded
    causality (an FMU input or output), inside a component without it (pymoca strips
    ``input``/``output`` of nested symbols; they become algebraic variables); ``connect``
    of such connectors becomes the equation ``a = b`` (pymoca's elementary connect)."""
    listener = _parser.ASTListener
    if not getattr(listener.exitClass_spec_base, "_mcatune", False):
        original_exit = listener.exitClass_spec_base

        def exit_class_spec_base(self, ctx):
            original_exit(self, ctx)
            words = ctx.base_prefix().getText()
            self.class_node._mcatune_base_prefix = [p for p in ("input", "output") if p in words]

        exit_class_spec_base._mcatune = True  # type: ignore[attr-defined]
        listener.exitClass_spec_base = exit_class_spec_base
    if not getattr(_flattening._add_connector_symbols, "_mcatune", False):
        _add_connector_symbols._mcatune = True  # type: ignore[attr-defined]
        _flattening._add_connector_symbols = _add_connector_symbols


def simple_connector_causality(cls) -> list[str] | None:
    """``["input"]``/``["output"]`` (or ``[]``) if the instantiated class ``cls`` is a
    connector that is a short class of a builtin type (``connector X = input Real``),
    None for a structured connector."""
    prefixes = None
    node = cls
    for _ in range(32):  # a chain of short classes ends at the builtin type
        if not isinstance(node, InstanceClass):
            return None
        if prefixes is None and getattr(node.ast_ref, "_mcatune_base_prefix", None):
            prefixes = list(node.ast_ref._mcatune_base_prefix)
        names = list(node.symbols)
        if len(names) == 1 and names[0] in _ast.Tree.BUILTIN_TYPES and not node.extends:
            return prefixes or []
        if names or len(node.extends) != 1:
            return None
        node = node.extends[0]
    return None


def _add_connector_symbols(instance, flat_class, prefix: str) -> None:
    """pymoca's ``_add_connector_symbols`` (a stub symbol with ``_connector_type`` per
    structured connector, for ``expand_connectors``), except that a connector of a builtin
    type keeps its flattened variable (with its causality at the top level)."""
    for name, sym in instance.symbols.items():
        if not isinstance(sym.type, InstanceClass):
            continue
        full_name = f"{prefix}.{name}" if prefix else name
        if sym.type.type in ("connector", "expandableconnector"):
            causal = (simple_connector_causality(sym.type) if sym.type.type == "connector"
                      else None)
            if causal is not None:
                leaf = flat_class.symbols.get(full_name)
                if leaf is not None:
                    leaf.comment = leaf.comment or sym.comment  # the declaration's description
                    if not prefix:
                        leaf.prefixes = [*causal, *(p for p in leaf.prefixes if p not in causal)]
                continue
            stub = _ast.Symbol()
            stub.name = full_name
            stub.type = _ast.ComponentRef(name=sym.type.name)
            stub.prefixes = list(sym.prefixes)
            stub.comment = sym.comment
            connector_flat = _flattening.flatten_instance(sym.type)
            stub._connector_type = _flattening._instance_to_ast_class(connector_flat)
            flat_class.symbols[full_name] = stub
        _add_connector_symbols(sym.type, flat_class, full_name)
    for extends in instance.extends:
        if isinstance(extends, InstanceClass):
            _add_connector_symbols(extends, flat_class, prefix)
