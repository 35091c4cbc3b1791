"""The package's shape: no import circle (function-level imports included) and imports that point down the
layers of ARCHITECTURE.md."""
from __future__ import annotations

import ast
from pathlib import Path

from distirl.config import REPO_ROOT

PACKAGE = REPO_ROOT / "distirl"


def module_name(path: Path, base: Path = REPO_ROOT) -> str:
    parts = path.relative_to(base).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, modules: set[str], base: Path = REPO_ROOT) -> set[str]:
    """Every module of ``modules`` that ``path`` imports anywhere in its body (``from a import b`` counts as ``a.b``
    where that is a module, else as ``a``)."""
    name = module_name(path, base)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
        else:
            continue
        out |= {t for t in targets if t in modules and t != name}
    return out


def import_graph(root: Path = PACKAGE) -> dict[str, set[str]]:
    files = sorted(root.rglob("*.py"))
    modules = {module_name(p, root.parent) for p in files}
    return {module_name(p, root.parent): imports_of(p, modules, root.parent) for p in files}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan's algorithm)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_cycle_finder_finds_a_planted_circle(tmp_path):
    pkg = tmp_path / "distirl"
    (pkg / "a").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a" / "__init__.py").write_text("")
    (pkg / "a" / "x.py").write_text("def f():\n    from distirl.b import g\n")
    (pkg / "b.py").write_text("from .a import x\n")
    (pkg / "c.py").write_text("import distirl.b\n")
    graph = import_graph(pkg)
    assert graph["distirl.b"] == {"distirl.a.x"} and graph["distirl.c"] == {"distirl.b"}
    assert cycles(graph) == [["distirl.a.x", "distirl.b"]]


def test_no_import_circle():
    found = cycles(import_graph())
    assert not found, f"import circles: {found}"


def test_relative_and_function_level_imports_are_seen():
    graph = import_graph()
    assert "distirl.jobs.training" in graph["distirl.cli"]
    assert "distirl.actors.sweep" in graph["distirl.jobs.training"]       # a function-level import


def _third_party(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            out.add(node.module.split(".")[0])
    return out


def test_layers():
    graph = import_graph()
    for path in sorted(PACKAGE.rglob("*.py")):
        name, libs = module_name(path), _third_party(path)
        top = name.split(".")[1] if "." in name else ""
        if top != "actors":
            assert "ray" not in libs, f"{name} imports ray: only distirl.actors may"
        if top in ("rl", "irl", "tabular", "planning", "search", "envs", "nets", "data", "transport"):
            assert "zmq" not in libs or top == "transport", f"{name} imports zmq"
            below = {m.split(".")[1] for m in graph[name] if m.count(".") >= 1} - {top}
            assert not below & {"cli", "jobs", "actors", "runs", "tools"}, f"{name} imports up: {below}"
        if top == "transport":
            assert not libs & {"torch", "ray"}, f"{name}: transport is zmq + numpy + msgpack only"
        if top == "irl":
            assert not any(m.startswith("distirl.rl") for m in graph[name]), f"{name} imports distirl.rl"
