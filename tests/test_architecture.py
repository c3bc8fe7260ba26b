"""The house's rules, checked on the code itself (docs/INTERFACES.md): the pipeline's layers
(the import-linter contract in pyproject.toml), no import cycle among mcatune's modules
with function-local imports counted, no module over 800 lines, and a function-local
import of an mcatune module only with its measured reason beside it (``# lazy: ...``)."""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "mcatune"
MAX_MODULE_LINES = 800
LAZY_MARK = "# lazy:"


def modules(package: Path) -> dict[str, Path]:
    """Dotted module name -> file, for every .py file under ``package``."""
    out = {}
    for path in sorted(package.rglob("*.py")):
        parts = list(path.relative_to(package.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _resolve(name: str, known: dict[str, Path]) -> str | None:
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def imports(module: str, path: Path, known: dict[str, Path], root: str
            ) -> Iterator[tuple[str, ast.stmt, bool]]:
    """(imported module, statement, inside a function) for every import of a module of
    ``root`` in ``path``: top-level, function-local and under ``if TYPE_CHECKING`` alike.
    ``from pkg import name`` counts as an import of ``pkg.name`` when that is a module."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    local: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            local.update(id(n) for n in ast.walk(node) if n is not node)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            targets = [name] + [f"{name}.{a.name}" for a in node.names]
        else:
            continue
        seen = set()
        for target in targets:
            if target != root and not target.startswith(root + "."):
                continue
            resolved = _resolve(target, known)
            if resolved and resolved != module and resolved not in seen:
                seen.add(resolved)
                yield resolved, node, id(node) in local


def import_graph(package: Path) -> dict[str, set[str]]:
    """Module -> the modules it imports (every import counted, function-local ones too)."""
    known = modules(package)
    return {m: {t for t, _, _ in imports(m, p, known, package.name)} for m, p in known.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10_000))
    try:
        for v in sorted(graph):
            if v not in index:
                visit(v)
    finally:
        sys.setrecursionlimit(limit)
    return found


def test_the_scan_finds_a_cycle_closed_by_a_function_local_import(tmp_path):
    pkg = tmp_path / "house"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from house.sub import b\n")
    (pkg / "sub" / "b.py").write_text("def f():\n    from ..c import g\n    return g\n")
    (pkg / "c.py").write_text("import house.a\n")
    (pkg / "d.py").write_text("from house import a\n")
    found = cycles(import_graph(pkg))
    assert found == [["house.a", "house.c", "house.sub.b"]]
    (pkg / "sub" / "b.py").write_text("def f():\n    return 1\n")
    assert cycles(import_graph(pkg)) == []


def test_no_import_cycle_among_mcatune_modules():
    found = cycles(import_graph(PACKAGE))
    assert found == [], "import cycles (function-local imports counted):\n" + "\n".join(
        " <-> ".join(c) for c in found)


def test_the_layers_contract_holds():
    from importlinter.cli import lint_imports  # a dev dependency: missing is a failure

    code = lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True,
                        no_logo=True)
    assert code == 0, "lint-imports: a layer imports one above it (run .venv/bin/lint-imports)"


def test_the_contract_names_every_top_level_part_of_the_package():
    import tomllib

    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    layers = config["contracts"][0]["layers"]
    named = {n.strip() for layer in layers for n in layer.replace(":", "|").split("|")}
    parts = {f"mcatune.{p.stem if p.is_file() else p.name}" for p in PACKAGE.iterdir()
             if (p.suffix == ".py" and p.name != "__init__.py")
             or (p.is_dir() and (p / "__init__.py").exists())}
    assert parts - named == set(), "modules outside every layer of the contract"


def test_no_module_is_over_800_lines():
    long = {str(p.relative_to(ROOT)): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES}
    assert long == {}


def test_a_function_local_import_of_mcatune_says_why():
    known = modules(PACKAGE)
    unexplained = []
    for module, path in known.items():
        lines = path.read_text(encoding="utf-8").splitlines()
        for _, node, local in imports(module, path, known, "mcatune"):
            if not local:
                continue
            around = lines[node.lineno - 2: node.end_lineno]
            if not any(LAZY_MARK in line for line in around):
                unexplained.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert unexplained == [], "function-local imports without '# lazy: <measured reason>'"
