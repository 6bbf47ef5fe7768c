"""The module import graph of rtplan/ (and kernels/, installed as rtplan.kernels): no import
circle, and no module imports another's private (_underscore) names.

The graph is read from the source with ast, function-level imports included (those hide a
circle from Python, not from a reader): an edge A -> B for every `import B`, `from B import x`
and `from A's package import B` in A.  A circle is a strongly connected set of more than one
module.  KNOWN_* list what other files still do (each with the fix it needs); an entry that no
longer occurs is reported as a warning, to be dropped from the list.
"""
from __future__ import annotations

import ast
import warnings
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

# module sets forming a circle, and (importer, module, name) private imports, still to be fixed
KNOWN_CYCLES: set[frozenset[str]] = set()
KNOWN_PRIVATE: set[tuple[str, str, str]] = set()


def modules(packages: dict[str, Path]) -> dict[str, Path]:
    """{dotted module name: file} of every .py file under each package folder."""
    out = {}
    for pkg, base in packages.items():
        for p in sorted(base.rglob("*.py")):
            rel = p.relative_to(base).with_suffix("").parts
            if rel[-1] == "__init__":
                rel = rel[:-1]
            out[".".join((pkg,) + rel)] = p
    return out


def import_graph(mods: dict[str, Path]) -> tuple[dict[str, set[str]], list[tuple[str, str, str]]]:
    """(edges between the modules of `mods`, private names one module imports from another)."""
    graph, private = {}, []
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                edges.update(a.name for a in node.names if a.name in mods)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = package.split(".")
                    src = ".".join(parts[:len(parts) - node.level + 1] + ([node.module] if node.module else []))
                else:
                    src = node.module or ""
                for a in node.names:
                    if f"{src}.{a.name}" in mods:          # a submodule
                        edges.add(f"{src}.{a.name}")
                    elif src in mods:
                        edges.add(src)
                        if a.name.startswith("_") and not a.name.startswith("__") and src != name:
                            private.append((name, src, a.name))
        edges.discard(name)
        graph[name] = edges
    return graph, private


def cycles(graph: dict[str, set[str]]) -> list[frozenset[str]]:
    """The strongly connected sets of more than one module (Tarjan's algorithm)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(frozenset(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _rtplan():
    return import_graph(modules({"rtplan": REPO / "rtplan", "rtplan.kernels": REPO / "kernels"}))


def _describe(graph, comp) -> str:
    return ", ".join(f"{a} -> {b}" for a in sorted(comp) for b in sorted(graph[a]) if b in comp)


def test_the_graph_sees_function_level_imports_circles_and_private_names(tmp_path):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from .sub import b\n    return b\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "b.py").write_text("import os\n\ndef g():\n    from ..c import _hidden, __version__\n")
    (pkg / "c.py").write_text("from pkg import a\nfrom . import _of_the_package\n__version__ = 1\n_hidden = 2\n")
    graph, private = import_graph(modules({"pkg": pkg}))
    assert graph == {"pkg": set(), "pkg.a": {"pkg.sub.b"}, "pkg.sub": set(), "pkg.sub.b": {"pkg.c"},
                     "pkg.c": {"pkg.a", "pkg"}}
    assert cycles(graph) == [frozenset({"pkg.a", "pkg.sub.b", "pkg.c"})]
    assert set(private) == {("pkg.sub.b", "pkg.c", "_hidden"), ("pkg.c", "pkg", "_of_the_package")}
    graph["pkg.c"].discard("pkg.a")
    assert cycles(graph) == []


def test_no_import_circle():
    graph, _ = _rtplan()
    found = set(cycles(graph))
    assert {"rtplan.bench.robustness", "rtplan.study.task", "rtplan.scenarios.hard"} <= set(graph)
    assert not found - KNOWN_CYCLES, "\n".join(_describe(graph, c) for c in found - KNOWN_CYCLES)
    if KNOWN_CYCLES - found:
        warnings.warn(f"fixed, remove from KNOWN_CYCLES: {sorted(map(sorted, KNOWN_CYCLES - found))}")


def test_no_module_imports_another_modules_private_names():
    _, private = _rtplan()
    found = set(private)
    assert not found - KNOWN_PRIVATE, sorted(found - KNOWN_PRIVATE)
    if KNOWN_PRIVATE - found:
        warnings.warn(f"fixed, remove from KNOWN_PRIVATE: {sorted(KNOWN_PRIVATE - found)}")
