"""The one-way flow of the package: no module imports from a later layer (uvbrdf.layers)."""

from __future__ import annotations

from pathlib import Path

import pytest

import uvbrdf.capture
from uvbrdf.layers import (
    LAYERS,
    ROOMS,
    import_graph,
    layer_of,
    may_import,
    module_imports,
    module_name,
    private_imports,
    room_of,
)

PKG = Path(__file__).resolve().parents[1] / "uvbrdf"


MODULES = sorted(p for p in PKG.rglob("*.py"))


def test_every_module_is_in_a_layer():
    for path in MODULES:
        layer_of(module_name(path, PKG.parent))  # raises for a module in no layer
        room_of(module_name(path, PKG.parent))  # raises for a sub-package that is no room


def test_the_capture_rooms_are_its_sub_packages():
    """uvbrdf.layers.ROOMS (the order) and uvbrdf.capture.ROOM_MODULES (what each room holds,
    for the former addresses) name the same rooms, and each room holds exactly its files."""
    assert tuple(uvbrdf.capture.ROOM_MODULES) == ROOMS["capture"]
    subpackages = sorted(p.parent.name for p in (PKG / "capture").glob("*/__init__.py"))
    assert subpackages == sorted(ROOMS["capture"])
    for room, modules in uvbrdf.capture.ROOM_MODULES.items():
        files = {p.stem for p in (PKG / "capture" / room).glob("*.py")} - {"__init__"}
        assert files == set(modules), room
        assert not any((PKG / "capture" / f"{m}.py").exists() for m in modules), room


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


def test_the_checker_catches_an_import_from_a_later_room(tmp_path):
    pkg = tmp_path / "uvbrdf" / "capture" / "files"
    pkg.mkdir(parents=True)
    bad = pkg / "bad.py"
    bad.write_text("def f():\n    from ..alignment.align import align_capture\n")
    (name,) = [n for _, n in module_imports(bad, tmp_path)]
    assert name == "uvbrdf.capture.alignment.align"
    assert not may_import(module_name(bad, tmp_path), name)
    assert may_import(name, module_name(bad, tmp_path))
    assert not may_import("uvbrdf.capture.geometry", "uvbrdf.capture.printed_target.target")
    assert may_import("uvbrdf.capture.printed_target.target", "uvbrdf.capture.geometry")
    assert may_import("uvbrdf.svbrdf.pipeline", "uvbrdf.capture.simulator.simulate")
    with pytest.raises(ValueError, match="no room"):
        room_of("uvbrdf.capture.elsewhere.x")


#: the folders whose code must use the modules' current addresses (notebooks/ follow)
CODE = [PKG, PKG.parent / "tests", PKG.parent / "benchmarks", PKG.parent / "tools"]


def test_no_code_imports_a_former_address():
    """The package, its tests, benchmarks and tools import the moved capture modules from their
    rooms; the former addresses are for users' code, for one release."""
    bad = []
    for folder in CODE:
        for path in sorted(folder.rglob("*.py")):
            bad += [f"{path.relative_to(PKG.parent)}:{line}: {name}"
                    for line, name in module_imports(path, PKG.parent)
                    if name in uvbrdf.capture.MOVED]
    assert not bad, "former addresses imported: " + "; ".join(bad)


def test_no_code_imports_a_name_from_its_former_address():
    """One import address per name: what a module used to re-export (uvbrdf.common.moved) is
    imported from where it is defined."""
    import ast
    import importlib

    bad = []
    for folder in CODE:
        for path in sorted(folder.rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if not (isinstance(node, ast.ImportFrom) and node.module
                        and node.module.startswith("uvbrdf.") and not node.level):
                    continue
                hook = getattr(importlib.import_module(node.module), "__getattr__", None)
                moved = getattr(hook, "moved", {})
                bad += [f"{path.relative_to(PKG.parent)}:{node.lineno}: {node.module}.{a.name} "
                        f"(now {moved[a.name]})" for a in node.names if a.name in moved]
    assert not bad, "names imported from a former address: " + "; ".join(bad)


@pytest.mark.parametrize("old", sorted(uvbrdf.capture.MOVED))
def test_a_former_address_is_the_moved_module_with_a_warning(old):
    import importlib
    import sys

    new = importlib.import_module(uvbrdf.capture.MOVED[old])
    sys.modules.pop(old, None)  # as in a fresh process, where the first import warns
    with pytest.warns(DeprecationWarning, match=f"{old} has moved to {new.__name__}"):
        assert importlib.import_module(old) is new
    assert new.__spec__.name == new.__name__  # the module keeps its own spec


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
    ("capture/alignment/rectify.py", "_sample"),
    ("capture/simulator/simulate.py", "_heightfield_hits"),
    ("capture/simulator/simulate.py", "_Texture"),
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
