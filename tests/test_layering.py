"""The package's layers only point down, and no module imports itself through others.

Every import statement counts: top level, inside a function, under ``TYPE_CHECKING``.
A function-level import that hides a cycle is a cycle.
"""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

import pytest

PACKAGE_ROOT = Path(__file__).resolve().parents[1] / "jointbench"

#: Lowest first. A module may import from its own layer and the layers before it.
LAYERS: tuple[str, ...] = (
    "jointbench.types",
    "jointbench.models",
    "jointbench.estimators",
    "jointbench.evaluation.tables",
    "jointbench.evaluation.scoring",
    "jointbench.evaluation.data",
    "jointbench.evaluation.training",
    "jointbench.evaluation.studies",
    "jointbench.evaluation.reporting",
    "jointbench.evaluation.pipeline",
    "jointbench.evaluation.reference_kernel",
    "jointbench.evaluation.benchmark",
    "jointbench.testing",
    "jointbench.cli",
)


def module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def import_graph(root: Path) -> dict[str, set[str]]:
    """Module -> the package modules it imports (every statement, at any depth)."""
    package = root.name
    modules = {module_name(p, root): p for p in root.rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        targets: set[str] = set()
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                candidates = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = name.split(".")
                    base = base[: len(base) - node.level + (1 if is_pkg else 0)]
                    mod = ".".join(base + ([node.module] if node.module else []))
                else:
                    mod = node.module or ""
                candidates = [f"{mod}.{a.name}" for a in node.names] + [mod]
            else:
                continue
            for cand in candidates:
                if not (cand == package or cand.startswith(package + ".")):
                    continue
                # The longest prefix that is a module of the package.
                while cand and cand not in modules:
                    cand = cand.rpartition(".")[0]
                if cand and cand != name:
                    targets.add(cand)
        graph[name] = targets
    return graph


def layer_of(module: str, layers: tuple[str, ...]) -> int | None:
    for i, prefix in enumerate(layers):
        if module == prefix or module.startswith(prefix + "."):
            return i
    return None


def upward_imports(graph: dict[str, set[str]], layers: tuple[str, ...]) -> list[str]:
    out = []
    for src, targets in sorted(graph.items()):
        ls = layer_of(src, layers)
        for dst in sorted(targets):
            ld = layer_of(dst, layers)
            if ls is not None and ld is not None and ld > ls:
                out.append(f"{src} -> {dst} ({layers[ls]} imports the higher {layers[ld]})")
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def unlayered(graph: dict[str, set[str]], layers: tuple[str, ...]) -> list[str]:
    """Modules in no layer, other than the packages that hold layers (which import nothing)."""
    holders = {layer.rsplit(".", i)[0] for layer in layers for i in range(1, layer.count(".") + 1)}
    holders |= {min(graph, key=len)}
    return sorted(
        m for m in graph if layer_of(m, layers) is None and not (m in holders and not graph[m])
    )


def test_every_module_has_a_layer() -> None:
    assert unlayered(import_graph(PACKAGE_ROOT), LAYERS) == []


def test_no_upward_import() -> None:
    assert upward_imports(import_graph(PACKAGE_ROOT), LAYERS) == []


def test_no_import_cycle() -> None:
    assert cycles(import_graph(PACKAGE_ROOT)) == []


# --- the checks themselves can fail --------------------------------------------------


def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "pkg"
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
    return root


@pytest.mark.parametrize(
    "where",
    [
        "from pkg.high import thing\n",
        "def f():\n    from pkg.high import thing\n",
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg import high\n",
    ],
    ids=["top-level", "function-level", "type-checking"],
)
def test_an_upward_import_is_found(tmp_path: Path, where: str) -> None:
    root = _package(
        tmp_path,
        {"__init__.py": "", "low.py": where, "high.py": "from pkg.low import x\nthing = 1\n"},
    )
    graph = import_graph(root)
    assert upward_imports(graph, ("pkg.low", "pkg.high")) == [
        "pkg.low -> pkg.high (pkg.low imports the higher pkg.high)"
    ]
    assert cycles(graph) == [["pkg.high", "pkg.low"]]


def test_a_relative_import_and_an_unlayered_module_are_found(tmp_path: Path) -> None:
    root = _package(
        tmp_path,
        {
            "__init__.py": "",
            "a/__init__.py": "",
            "a/x.py": "from ..b import y\n",
            "b.py": "y = 1\n",
            "c.py": "",
        },
    )
    graph = import_graph(root)
    assert graph["pkg.a.x"] == {"pkg.b"}
    assert upward_imports(graph, ("pkg.a", "pkg.b")) == [
        "pkg.a.x -> pkg.b (pkg.a imports the higher pkg.b)"
    ]
    assert unlayered(graph, ("pkg.a", "pkg.b")) == ["pkg.c"]
