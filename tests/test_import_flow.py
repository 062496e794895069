"""The package's imports follow the data flow: no module imports a later stage.

Stages in flow order (CONTRIBUTING.md): the core modules (errors, registry, cache...),
sources, features, concepts, coverage, selectors, outputs, pipeline, explain, bench, cli.
Lazy imports inside functions count too.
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
