"""The architecture, enforced: the import-linter contracts of pyproject.toml (the layers of
docs/ARCHITECTURE.md, the runtime's forbidden list) and no import cycle between the modules of
``wncs_design`` and ``wncs_cli``, lazy imports inside functions included (imports under
``if TYPE_CHECKING:``, which never run, excluded: the package root's typing-only imports)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).parent / "lint-imports"


def test_import_contracts_hold():
    if not LINT_IMPORTS.exists():
        pytest.fail(f"{LINT_IMPORTS} not found: install the test extra (pip install -e '.[test]')")
    out = subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, f"import-linter contracts broken:\n{out.stdout}\n{out.stderr}"
    assert "0 broken" in out.stdout, out.stdout


def import_cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative): each is a
    set of modules that import one another, directly or through others."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    for root in sorted(graph.modules):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.find_modules_directly_imported_by(root))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, children = work[-1]
            for w in children:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph.find_modules_directly_imported_by(w)))))
                    break
                if w in on_stack:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on_stack.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        cycles.append(sorted(comp))
    return cycles


def _edges(graph: grimp.ImportGraph, comp: list[str]) -> list[str]:
    lines = []
    for a in comp:
        for b in sorted(graph.find_modules_directly_imported_by(a) & set(comp)):
            where = [d["line_number"] for d in graph.get_import_details(importer=a, imported=b)]
            lines.append(f"  {a} -> {b} (line {', '.join(map(str, where))})")
    return lines


def test_import_cycles_are_found():
    # the finder itself, on a graph with a known 3-cycle, a 2-cycle and a chain
    g = grimp.ImportGraph()
    for a, b in [("p.a", "p.b"), ("p.b", "p.c"), ("p.c", "p.a"), ("p.d", "p.e"), ("p.e", "p.d"),
                 ("p.f", "p.a"), ("p.g", "p.f")]:
        g.add_import(importer=a, imported=b)
    assert sorted(import_cycles(g)) == [["p.a", "p.b", "p.c"], ["p.d", "p.e"]]


def test_no_import_cycles():
    graph = grimp.build_graph("wncs_design", "wncs_cli", cache_dir=None, exclude_type_checking_imports=True)
    cycles = import_cycles(graph)
    report = "\n".join(line for comp in cycles for line in [f"cycle {comp}:", *_edges(graph, comp)])
    assert not cycles, f"import cycles between modules:\n{report}"
