"""The one-way flow of the package: no module imports from a later layer (uvbrdf.layers)."""

from __future__ import annotations

from pathlib import Path

import pytest

from uvbrdf.layers import (
    LAYERS,
    import_graph,
    layer_of,
    may_import,
    module_imports,
    module_name,
    private_imports,
)

PKG = Path(__file__).resolve().parents[1] / "uvbrdf"


MODULES = sorted(p for p in PKG.rglob("*.py"))


def test_every_module_is_in_a_layer():
    for path in MODULES:
        layer_of(module_name(path, PKG.parent))  # raises for a module in no layer


def test_every_layer_is_a_subpackage():
    for layer in LAYERS:
        assert (PKG / layer / "__init__.py").is_file(), layer


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PKG)))
def test_no_module_imports_downstream(path):
    me = module_name(path, PKG.parent)
    bad = [f"line {line}: {name} ({layer_of(name)})"
           for line, name in module_imports(path, PKG.parent) if not may_import(me, name)]
    assert not bad, f"{me} ({layer_of(me)}) imports from a later layer: " + "; ".join(bad)


def test_the_checker_catches_a_downstream_import(tmp_path):
    pkg = tmp_path / "uvbrdf" / "brdf"
    pkg.mkdir(parents=True)
    bad = pkg / "bad.py"
    bad.write_text("def f():\n    from ..svbrdf.result import Reconstruction\n")
    (name,) = [n for _, n in module_imports(bad, tmp_path)]
    assert name == "uvbrdf.svbrdf.result"
    assert not may_import(module_name(bad, tmp_path), name)
    assert not may_import("uvbrdf.brdf.grid", "uvbrdf.svbrdf.result")
    assert not may_import("uvbrdf.common.npzio", "uvbrdf.brdf.grid")
    assert may_import("uvbrdf.cli.main", "uvbrdf.apply.traits")


def test_architecture_module_table_is_current():
    """docs/architecture.md lists every module, as tools/import_graph.py generates it."""
    import subprocess
    import sys

    tool = PKG.parent / "tools" / "import_graph.py"
    out = subprocess.run([sys.executable, str(tool), "--check"], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


#: underscore names still taken across modules by files that other work is rewriting this
#: release (the few-photo model, the forward model's callers, the report): the public
#: names they should take instead come with those rewrites.  (file below uvbrdf/, name)
PRIVATE_IMPORTS_PENDING = {
    ("apply/report_sections.py", "display8"), ("apply/report_sections.py", "imshow_map"),
    ("apply/report_sections.py", "map_axes"), ("apply/report_sections.py", "_p"),
    ("apply/report_sections.py", "percentile_or"),
    ("capture/rectify.py", "_sample"),
    ("capture/simulate.py", "_heightfield_hits"), ("capture/simulate.py", "_Texture"),
}


def test_no_module_imports_another_modules_private_names():
    """What a module needs from another is that module's public face (its engines' documented
    functions), never its underscore names (uvbrdf.layers.private_imports)."""
    bad = []
    for path in MODULES:
        rel = str(path.relative_to(PKG))
        for line, mod, name in private_imports(path, PKG.parent):
            # few_photo*.py: being split, its imports with it; the allow-list shrinks as the
            # other files are rewritten (an entry they no longer need is simply removed)
            if (rel, name) not in PRIVATE_IMPORTS_PENDING and \
                    not rel.startswith("svbrdf/few_photo"):
                bad.append(f"{rel}:{line}: {name} from {mod}")
    assert not bad, "private names imported across modules: " + "; ".join(bad)


def test_the_private_import_checker_catches_one(tmp_path):
    pkg = tmp_path / "uvbrdf" / "svbrdf"
    pkg.mkdir(parents=True)
    bad = pkg / "bad.py"
    bad.write_text("from .solver import _solve, solve\nfrom uvbrdf.errors import __doc__\n")
    assert private_imports(bad, tmp_path) == [(1, "uvbrdf.svbrdf.solver", "_solve")]


#: import circles still open, each as the sorted tuple of its modules (none: sampling/priors
#: no longer imports sampling/recover)
CYCLES_PENDING: set[tuple[str, ...]] = set()


def test_no_import_circles():
    """No module reaches itself through the imports of the package (function-level imports
    included): each engine can be read, and tested, before the ones that use it."""
    graph = import_graph(PKG)
    graph = {m: {n for n in deps if n in graph and n != m} for m, deps in graph.items()}
    cycles = set()
    for comp in _strongly_connected(graph):
        if len(comp) > 1:
            cycles.add(tuple(sorted(comp)))
    assert cycles <= CYCLES_PENDING, sorted(cycles - CYCLES_PENDING)


def _strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components (Tarjan 1972, SIAM J. Comput. 1(2)), iteratively."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on: set[str] = set()
    stack: list[str] = []
    out: list[list[str]] = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is None:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        x = stack.pop()
                        on.discard(x)
                        comp.append(x)
                        if x == v:
                            break
                    out.append(comp)
            elif w not in index:
                index[w] = low[w] = len(index)
                stack.append(w)
                on.add(w)
                work.append((w, iter(sorted(graph[w]))))
            elif w in on:
                low[v] = min(low[v], index[w])
    return out
