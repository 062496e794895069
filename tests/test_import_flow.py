"""The package's imports follow the data flow: no module imports a later stage, and no
module imports itself through others (no import circle, inside a stage either).

Stages in flow order (CONTRIBUTING.md): the core modules (errors, registry, cache...),
sources, features, concepts, coverage, selectors, outputs, pipeline, explain, bench, cli.
Lazy imports inside functions count too, and so do ``TYPE_CHECKING`` ones for circles.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "conmax3d"
ORDER = [
    "core",
    "sources",
    "features",
    "concepts",
    "coverage",
    "selectors",
    "outputs",
    "pipeline",
    "explain",
    "bench",
    "cli",
]
CORE = {
    "errors",
    "progress",
    "progress_lines",
    "progress_bars",
    "cache",
    "determinism",
    "registry",
    "params",
    "parallel",
    "_version",
}


def stage(module: str) -> str | None:
    parts = module.split(".")
    if len(parts) < 2:
        return None  # the top-level API, which may import anything
    return "core" if parts[1] in CORE else parts[1]


def imports(path: Path) -> list[str]:
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.append(node.module)
        elif isinstance(node, ast.Import):
            out += [a.name for a in node.names]
    return [m for m in out if m == "conmax3d" or m.startswith("conmax3d.")]


def test_no_import_against_the_flow():
    against = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        src = stage(".".join(rel.parts))
        if src is None or path.name == "__main__.py" or rel.parts == ("conmax3d", "__init__"):
            continue
        assert src in ORDER, f"{rel}: a new top-level module needs a stage in ORDER"
        for target in imports(path):
            dst = stage(target)
            if dst is None or ORDER.index(dst) > ORDER.index(src):
                against.append(f"{rel} ({src}) imports {target} ({dst})")
    assert not against, "\n".join(against)


def module_name(path: Path) -> str:
    """Dotted name of a package file (a package's ``__init__`` is the package)."""
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports, lazy and ``TYPE_CHECKING`` ones included.

    ``from a.b import c`` is an edge to ``a.b.c`` when that is a module (a submodule
    import), else to ``a.b``; ``import a.b.c`` is an edge to ``a.b.c``. The parent
    packages an import initialises on the way are not edges: every package's ``__init__``
    would otherwise close a circle with the submodules it imports.
    """
    files = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
    graph: dict[str, set[str]] = {name: set() for name in files}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*anchor, base] if base else anchor)
                targets = [
                    f"{base}.{a.name}" if f"{base}.{a.name}" in files else base for a in node.names
                ]
            graph[name] |= {t for t in targets if t in files and t != name}
    return graph


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one node, each sorted, in sorted
    order (Tarjan's algorithm): the nodes that lie on a circle, grouped by circle."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(components)


def shortest_cycle(graph: dict[str, set[str]], component: list[str]) -> list[str]:
    """The shortest circle ``[a, ..., a]`` through the component's first node (a
    breadth-first search inside the component)."""
    start, members = component[0], set(component)
    came_from: dict[str, str] = {}
    frontier = [start]
    while frontier and start not in came_from:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v] & members):
                if w not in came_from:
                    came_from[w] = v
                    nxt.append(w)
        frontier = nxt
    path = [start]
    while len(path) == 1 or path[-1] != start:
        path.append(came_from[path[-1]])
    return path[::-1]


def find_cycles(graph: dict[str, set[str]]) -> list[str]:
    """One line per circle: its shortest cycle ``a -> b -> a``, and the other modules of the
    same strongly connected component when it has more."""
    lines = []
    for component in strongly_connected(graph):
        cycle = shortest_cycle(graph, component)
        line = " -> ".join(cycle)
        rest = [m for m in component if m not in cycle]
        lines.append(line + (f" (same circle: {', '.join(rest)})" if rest else ""))
    return lines


def test_find_cycles_names_each_circle():
    graph = {
        "a": {"b"},
        "b": {"c"},
        "c": {"a", "d"},
        "d": set(),
        "e": {"f", "d"},
        "f": {"e"},
        "g": {"a"},
    }
    assert strongly_connected(graph) == [["a", "b", "c"], ["e", "f"]]
    assert find_cycles(graph) == ["a -> b -> c -> a", "e -> f -> e"]
    # A shorter way back is the one named; the longer circle's other node is listed.
    graph["b"] = {"a", "c"}
    assert find_cycles(graph) == ["a -> b -> a (same circle: c)", "e -> f -> e"]
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_import_graph_sees_lazy_and_submodule_imports():
    graph = import_graph()
    # `from conmax3d.selectors import conmax3d_concepts` (a submodule) and a lazy import
    # inside a function.
    assert "conmax3d.selectors.conmax3d_concepts" in graph["conmax3d.selectors"]
    assert "conmax3d.features.segments" in graph["conmax3d.selectors.conmax3d_concepts"]


def test_no_import_circle():
    circles = find_cycles(import_graph())
    assert not circles, "import circles:\n" + "\n".join(circles)
