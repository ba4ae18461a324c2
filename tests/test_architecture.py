"""The package graph of ``src/taskverify``, read from the imports with ``ast``: every
import (at module level or inside a function) runs from a package to one in its own layer
or a lower one, and no packages import each other in a circle (docs/design.md §2)."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "taskverify"

# lowest first; a package may import from its own layer and the ones below
LAYERS = [
    {"errors", "types", "config_io", "config"},
    {"geometry", "motion", "tasks"},
    {"dataset"},
    {"calibration", "world", "extraction"},
    {"synth"},
    {"models"},
    {"status"},
    {"control"},
    {"evaluation"},
    {"stages"},
    {"cli", "__init__"},
]
LAYER = {name: i for i, names in enumerate(LAYERS) for name in names}


def _unit(path: Path) -> str:
    """The package (or top-level module) a source file belongs to."""
    rel = path.relative_to(SRC)
    return rel.parts[0] if len(rel.parts) > 1 else rel.stem


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        names = []
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        for n in names:
            parts = n.split(".")
            if parts[0] == "taskverify":
                out.add(parts[1] if len(parts) > 1 else "__init__")
    return out


def _graph() -> dict[str, dict[str, list[str]]]:
    """unit -> imported unit -> the files that import it."""
    g: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    for path in sorted(SRC.rglob("*.py")):
        unit = _unit(path)
        for dst in _imports(path) - {unit}:
            g[unit][dst].append(str(path.relative_to(SRC)))
    return g


def test_every_package_has_a_layer():
    units = {_unit(p) for p in SRC.rglob("*.py")}
    assert units <= set(LAYER), f"add to LAYERS: {sorted(units - set(LAYER))}"


def test_no_import_runs_up_a_layer():
    up = [
        f"{src} -> {dst} ({', '.join(files)})"
        for src, dsts in _graph().items()
        for dst, files in dsts.items()
        if LAYER[dst] > LAYER[src]
    ]
    assert not up, "imports up the layers:\n" + "\n".join(up)


def test_no_packages_import_each_other_in_a_circle():
    g = {src: set(dsts) for src, dsts in _graph().items()}

    def reaches(a: str, b: str) -> bool:
        seen, todo = set(), [a]
        while todo:
            n = todo.pop()
            for m in g.get(n, ()):
                if m == b:
                    return True
                if m not in seen:
                    seen.add(m)
                    todo.append(m)
        return False

    circles = sorted({tuple(sorted((a, b))) for a in g for b in g[a] if reaches(b, a)})
    assert not circles, f"packages in a circle: {circles}"


MAX_LINES = 600  # a module longer than this is split along its seams (docs/design.md §2)


def test_no_source_file_is_over_the_line_limit():
    long = {
        str(p.relative_to(SRC)): n
        for p in sorted(SRC.rglob("*.py"))
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES
    }
    assert not long, f"files over {MAX_LINES} lines: {long}"
