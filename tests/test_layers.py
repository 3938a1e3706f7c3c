"""The package's layers (docs/architecture.md): imports point one way and make no circle.

    control  <-  sim  <-  studies  <-  apps      (apps may import anything)
                  |          |
                  v          v
                 results (Result, files, metrics, figures: no Drake)

Every import of a ``drake_imp`` module counts, at module level or inside a function.
"""
import ast
from collections import defaultdict
from pathlib import Path

from conftest import REPO

PACKAGE = REPO / "drake_imp"
LAYERS = ("control", "sim", "results", "studies", "apps")
#: layer -> the layers it may import (besides itself).
ALLOWED = {
    "control": set(),
    "sim": {"control", "results"},
    "results": set(),
    "studies": {"sim", "results"},
    "apps": {"control", "sim", "results", "studies"},
    "": set(),                  # drake_imp/__init__.py: lazy names only, no imports
}


def module_name(path: Path) -> str:
    rel = path.relative_to(REPO).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def imports_of(path: Path):
    """(imported drake_imp module, line) of every import in the file."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("drake_imp"):
                    yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.startswith("drake_imp"):
                yield target, node.lineno
                for alias in node.names:        # "from drake_imp.sim import scenario"
                    sub = f"{target}.{alias.name}"
                    if (PACKAGE.parent / (sub.replace(".", "/") + ".py")).exists():
                        yield sub, node.lineno


def layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def graph(root: Path = PACKAGE):
    edges = defaultdict(set)
    where = {}
    for path in sorted(root.rglob("*.py")):
        src = module_name(path)
        for target, line in imports_of(path):
            edges[src].add(target)
            where[(src, target)] = f"{path.relative_to(REPO)}:{line}"
    return edges, where


def violations(edges, where):
    out = []
    for src, targets in edges.items():
        for target in targets:
            a, b = layer(src), layer(target)
            if a != b and b not in ALLOWED[a] and target != "drake_imp":
                out.append(f"{where[(src, target)]}: {src} ({a or 'drake_imp'}) imports "
                           f"{target} ({b or 'drake_imp'})")
            if a == "" and target != "drake_imp":
                out.append(f"{where[(src, target)]}: drake_imp/__init__.py imports {target}")
    return out


def cycles(edges):
    """Module-level circles (a -> ... -> a), each as a list of modules."""
    found, state, stack = [], {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == "open":
                found.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = "done"

    for node in sorted(edges):
        if node not in state:
            visit(node)
    return found


def test_imports_point_one_way():
    edges, where = graph()
    assert edges, "no imports found: the test would pass vacuously"
    bad = violations(edges, where)
    assert not bad, "\n".join(bad)


def test_no_import_circle():
    edges, _ = graph()
    found = cycles(edges)
    assert not found, " ; ".join(" -> ".join(c) for c in found)


def test_results_use_no_drake():
    for path in (PACKAGE / "results").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            assert not any(n.startswith("pydrake") for n in names), path


def test_the_checker_finds_a_planted_violation_and_a_circle(tmp_path):
    """The checks can fail: an upward import and a two-module circle, planted in a copy."""
    import shutil
    copy = tmp_path / "drake_imp"
    shutil.copytree(PACKAGE, copy)
    config = copy / "control" / "config.py"
    config.write_text(config.read_text() + "\nfrom drake_imp.sim import scenario  # planted\n")
    metrics = copy / "results" / "metrics.py"
    metrics.write_text(metrics.read_text() + "\nfrom drake_imp.results import figures  # planted\n")
    figures = copy / "results" / "figures.py"
    figures.write_text(figures.read_text() + "\nfrom drake_imp.results import metrics  # planted\n")
    global REPO
    saved = REPO
    REPO = tmp_path
    try:
        edges, where = graph(copy)
        assert any("control.config" in v and "sim.scenario" in v
                   for v in violations(edges, where))
        assert any("drake_imp.results.metrics" in c and "drake_imp.results.figures" in c
                   for c in cycles(edges))
    finally:
        REPO = saved
