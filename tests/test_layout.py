"""The import graph of swarmcli has no circle: no module reaches itself through its imports,
however long the way, lazy and type-checking imports included, and no package does either."""

from __future__ import annotations

import grimp
import pytest


def circles(graph: grimp.ImportGraph, modules: set[str],
            edges: dict[str, list[str]] | None = None) -> list[list[str]]:
    """The import circles among ``modules``: each strongly connected set of two or more
    modules (or one that imports itself), sorted; Tarjan's algorithm, without recursion.
    ``edges``: who imports whom, if not the graph's direct imports."""
    if edges is None:
        edges = {m: sorted(graph.find_modules_directly_imported_by(m) & modules)
                 for m in modules}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for root in sorted(modules):
        if root in index:
            continue
        work = [(root, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = len(index)
                stack.append(v)
                on_stack.add(v)
            if i < len(edges[v]):
                work.append((v, i + 1))
                w = edges[v][i]
                if w not in index:
                    work.append((w, 0))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            if low[v] == index[v]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == v:
                        break
                if len(component) > 1 or v in edges[v]:
                    found.append(sorted(component))
            if work:  # back in the caller: pass the low link up
                parent = work[-1][0]
                low[parent] = min(low[parent], low[v])
    return sorted(found)


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    return grimp.build_graph("swarmcli", include_external_packages=False)


def test_no_module_of_swarmcli_is_in_an_import_circle(graph):
    modules = {m for m in graph.modules if m.startswith("swarmcli")}
    assert len(modules) > 100  # the whole package was read
    assert circles(graph, modules) == []


def test_no_package_of_swarmcli_is_in_an_import_circle(graph):
    """Within each package, its children (a sub-package counts with everything in it) import
    each other one way only: the rooms of core, the device's falcon, ..."""
    packages = sorted(m for m in graph.modules
                      if m.startswith("swarmcli") and graph.find_children(m))
    assert "swarmcli.core.kernels" in packages
    for package in packages:
        children = graph.find_children(package)
        owner = {}
        for child in children:
            for m in {child} | graph.find_descendants(child):
                owner[m] = child
        edges = {c: set() for c in children}
        for m, child in owner.items():
            for imported in graph.find_modules_directly_imported_by(m):
                if imported in owner and owner[imported] != child:
                    edges[child].add(owner[imported])
        found = circles(graph, set(children), {c: sorted(e) for c, e in edges.items()})
        assert found == [], package


def test_a_planted_circle_is_found():
    """The check can fail: a circle of three, one of two and a self-import are each found,
    and a chain that only looks like one (a -> b -> c, a -> c) is not."""
    g = grimp.ImportGraph()
    for m in "abcdefxyz":
        g.add_module(m)
    for importer, imported in [("a", "b"), ("b", "c"), ("c", "a"), ("d", "e"), ("e", "d"),
                               ("f", "f"), ("x", "y"), ("y", "z"), ("x", "z"), ("c", "x")]:
        g.add_import(importer=importer, imported=imported)
    assert circles(g, set("abcdefxyz")) == [["a", "b", "c"], ["d", "e"], ["f"]]
    # and in the real package, one lazy import back from the kernels to the engine is one
    real = grimp.build_graph("swarmcli", include_external_packages=False)
    real.add_import(importer="swarmcli.core.kernels.tables",
                    imported="swarmcli.core.engine.swarm")
    modules = {m for m in real.modules if m.startswith("swarmcli")}
    assert any("swarmcli.core.kernels.tables" in c for c in circles(real, modules))
