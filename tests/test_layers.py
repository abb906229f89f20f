"""The one-way flow of the package: no module imports from a later layer (uvbrdf.layers)."""

from __future__ import annotations

from pathlib import Path

import pytest

import uvbrdf
import uvbrdf.capture
from uvbrdf.layers import (
    LAYERS,
    ROOMS,
    code_trees,
    import_graph,
    layer_of,
    may_import,
    module_bindings,
    module_imports,
    module_name,
    private_imports,
    re_exports,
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
    for folder in CODE + [PKG.parent / "notebooks"]:
        for path in sorted(folder.rglob("*.py")):
            for offset, tree in code_trees(path):         # the docstrings' examples too
                for node in ast.walk(tree):
                    if not (isinstance(node, ast.ImportFrom) and node.module
                            and node.module.startswith("uvbrdf.") and not node.level):
                        continue
                    try:
                        module = importlib.import_module(node.module)
                    except ModuleNotFoundError:   # an example's own module (common.moved's)
                        continue
                    hook = getattr(module, "__getattr__", None)
                    moved = getattr(hook, "moved", {})
                    bad += [f"{path.relative_to(PKG.parent)}:{offset + node.lineno}: "
                            f"{node.module}.{a.name} (now {moved[a.name]})"
                            for a in node.names if a.name in moved]
    assert not bad, "names imported from a former address: " + "; ".join(bad)


#: names a module shows again on purpose, each with the reason
RE_EXPORTS_KEPT = {
    # the console script's entry point (pyproject.toml [project.scripts] uvbrdf = "uvbrdf.cli:main",
    # which every installed environment's script names)
    "uvbrdf.cli.main",
}



def test_every_name_has_one_import_address():
    """A name is imported from the module that defines it: no module lists another's name in
    its ``__all__``, and no code (package, tests, benchmarks, tools, chapters) takes a name from
    a module that only imports it (``from m import name`` or ``m.name``).  A sub-package's
    ``__init__`` names its modules and shows none of their names; ``uvbrdf`` itself loads the
    chapters' names lazily from their modules (test below)."""
    found = re_exports(PKG, CODE + [PKG.parent / "notebooks"])
    bad = [f"{where}:{line}: {name} (defined as {origin})" for where, line, name, origin in found
           if name not in RE_EXPORTS_KEPT]
    assert not bad, "names taken from a module that re-exports them: " + "; ".join(bad)


def test_the_re_export_checker_catches_one(tmp_path):
    pkg = tmp_path / "uvbrdf" / "brdf"
    pkg.mkdir(parents=True)
    (tmp_path / "uvbrdf" / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("from uvbrdf.brdf.grid import Grid\n__all__ = ['Grid']\n")
    (pkg / "grid.py").write_text("import numpy as np\nclass Grid: ...\n\n\ndef _k(): ...\n")
    (pkg / "render.py").write_text("from .grid import Grid as Grid\n"
                                   "from uvbrdf.brdf.grid import _k\n\nGrid, _k\n")
    (pkg / "user.py").write_text("from uvbrdf.brdf.render import Grid\n"
                                 "from uvbrdf.brdf import grid, render as r\n"
                                 "import uvbrdf.brdf.grid as g\n\n\n"
                                 "def f():\n    return r.Grid, grid.Grid, grid.np, g._k\n")
    found = re_exports(tmp_path / "uvbrdf", [tmp_path / "uvbrdf"])
    assert [(w, line, n) for w, line, n, _ in found] == [
        ("uvbrdf.brdf.__all__", 0, "uvbrdf.brdf.Grid"),          # a package's face
        ("uvbrdf/brdf/user.py", 1, "uvbrdf.brdf.render.Grid"),   # from render import Grid
        ("uvbrdf/brdf/user.py", 7, "uvbrdf.brdf.grid.np"),       # grid.np: grid's own import
        ("uvbrdf/brdf/user.py", 7, "uvbrdf.brdf.render.Grid"),   # r.Grid
    ]
    assert {origin for *_, origin in found} == {"uvbrdf.brdf.grid.Grid", "numpy"}
    # g._k and render's own "from grid import _k" are private names, the other checker's
    assert private_imports(pkg / "user.py", tmp_path) == [(7, "uvbrdf.brdf.grid", "_k")]
    assert private_imports(pkg / "render.py", tmp_path) == [(2, "uvbrdf.brdf.grid", "_k")]


def test_the_top_level_names_load_from_their_defining_modules():
    """``uvbrdf.reconstruct`` and the other chapter names are the objects of the modules that
    define them, and those modules are their addresses (``uvbrdf._PUBLIC``)."""
    for name, module in uvbrdf._PUBLIC.items():
        obj = getattr(uvbrdf, name)
        assert getattr(obj, "__module__", module) == module, (name, obj.__module__, module)


#: the modules that serve names they used to re-export (uvbrdf.common.moved)
MOVED_NAMES = ["uvbrdf.apply.report", "uvbrdf.brdf.render", "uvbrdf.capture.alignment.align",
               "uvbrdf.capture.files.capture_io", "uvbrdf.capture.ingest.intake",
               "uvbrdf.capture.printed_target.target", "uvbrdf.capture.simulator.simulate",
               "uvbrdf.library", "uvbrdf.library.core", "uvbrdf.sampling.identify",
               "uvbrdf.sampling.loo", "uvbrdf.sampling.operators", "uvbrdf.svbrdf.few_photo",
               "uvbrdf.svbrdf.result"]


def test_every_module_serving_former_names_is_listed():
    """Every ``moved_names`` hook of the package is in :data:`MOVED_NAMES` (and so is tested
    below); the modules are found by their text, without importing them all."""
    found = sorted(module_name(p, PKG.parent) for p in MODULES
                   if "__getattr__ = moved_names(" in p.read_text() and p.name != "moved.py")
    assert found == sorted(MOVED_NAMES)


@pytest.mark.parametrize("module", MOVED_NAMES)
def test_a_former_name_is_its_object_with_a_warning(module):
    """Each name a module used to re-export is, at its former address, the object at its one
    address, with a DeprecationWarning naming that address; the module does not bind it."""
    import importlib
    import warnings

    mod = importlib.import_module(module)
    defined, imported, _ = module_bindings(Path(mod.__file__), PKG.parent)
    for name, address in mod.__getattr__.moved.items():
        assert name not in defined and name not in imported, (module, name)  # else it never warns
        home, _, attr = address.rpartition(".")
        assert module_name(Path(importlib.import_module(home).__file__), PKG.parent) == home
        mod.__dict__.pop(name, None)            # as in a fresh process, where the first use warns
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            value = getattr(mod, name)
        assert value is getattr(importlib.import_module(home), attr), (module, name)
        assert [str(w.message).split(";")[0] for w in caught
                if w.category is DeprecationWarning] == [f"{module}.{name} is {address}"]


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



#: the one module that imports tqdm: every loop's bar is uvbrdf.common.progress.progress_bar
TQDM_MODULES = {"common/progress.py"}


def _tqdm_imports(path: Path) -> list[int]:
    """The lines of the file at ``path`` (its docstrings' examples included) that import tqdm."""
    import ast

    lines = []
    for offset, tree in code_trees(path):
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level:
                names = [node.module or ""]
            else:
                continue
            if any(n == "tqdm" or n.startswith("tqdm.") for n in names):
                lines.append(offset + node.lineno)
    return lines


def test_only_the_progress_module_imports_tqdm():
    """One progress bar for the package: a loop shows its bar with
    :func:`uvbrdf.common.progress.progress_bar`, which imports tqdm only when a bar is asked for."""
    bad = [f"{path.relative_to(PKG)}:{line}" for path in MODULES
           if str(path.relative_to(PKG)) not in TQDM_MODULES for line in _tqdm_imports(path)]
    assert not bad, "tqdm imported outside uvbrdf/common/progress.py: " + "; ".join(bad)
    assert _tqdm_imports(PKG / "common" / "progress.py")


def test_the_tqdm_checker_catches_one(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text('"""\n>>> import tqdm\n"""\nimport os, tqdm.auto as t\nfrom os import path\n\n\n'
                   'def f():\n    from tqdm.auto import tqdm\n    from .tqdm import x\n'
                   '    import tqdm_extra\n')
    assert _tqdm_imports(bad) == [4, 9, 1]   # the example's line counts from its docstring's


def test_no_module_imports_another_modules_private_names():
    """What a module needs from another is that module's public face (its engines' documented
    functions), never its underscore names (uvbrdf.layers.private_imports)."""
    bad = []
    for path in MODULES:
        rel = str(path.relative_to(PKG))
        for line, mod, name in private_imports(path, PKG.parent):
            bad.append(f"{rel}:{line}: {name} from {mod}")
    assert not bad, "private names imported across modules: " + "; ".join(bad)


def test_the_private_import_checker_catches_one(tmp_path):
    pkg = tmp_path / "uvbrdf" / "svbrdf"
    pkg.mkdir(parents=True)
    bad = pkg / "bad.py"
    bad.write_text("from .solver import _solve, solve\nfrom uvbrdf.errors import __doc__\n"
                   "from uvbrdf.svbrdf import search\nimport uvbrdf.svbrdf.kernel as kern\n\n\n"
                   "def f(x):\n    return search._tiles, kern._loop(search.run, x._own, f._x)\n")
    assert private_imports(bad, tmp_path) == [(1, "uvbrdf.svbrdf.solver", "_solve"),
                                              (8, "uvbrdf.svbrdf.kernel", "_loop"),
                                              (8, "uvbrdf.svbrdf.search", "_tiles")]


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
