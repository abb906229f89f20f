"""The layers of the package, upstream first: written down once, checked by a test.

A module may import from its own layer and from the layers before it, never from a later one
(``tests/test_layers.py`` walks every module's imports). ``errors`` and ``layers`` are layer 0.

>>> from uvbrdf.layers import LAYERS, layer_of
>>> LAYERS.index("brdf") < LAYERS.index("svbrdf")
True
>>> layer_of("uvbrdf.svbrdf.kernel")
'svbrdf'

A layer may hold rooms (sub-packages, :data:`ROOMS`) in an order of their own, checked the same
way: ``uvbrdf.capture`` is the forward model at the top, then the target, the files, alignment,
intake and the simulator.
"""

from __future__ import annotations

import ast
from pathlib import Path

#: The sub-packages in the paper's flow: BRDF core -> material sets -> Sec. 3 sampling and recovery
#: -> Sec. 4 capture -> Sec. 4 reconstruction -> Sec. 5 surface -> Sec. 5 applications -> CLI.
LAYERS: tuple[str, ...] = (
    "common", "brdf", "library", "sampling", "capture", "svbrdf", "surface", "apply", "cli",
)

#: top-level modules of ``uvbrdf`` that sit below every layer
BASE_MODULES: tuple[str, ...] = ("errors", "layers")

#: the rooms (sub-packages) of a layer, upstream first. Within such a layer the same rule holds one
#: level down: a module in a room imports from its own room, the rooms before it and the layer's
#: top-level modules; a top-level module imports from no room. Every sub-package of the layer is
#: a room. (capture: the forward model, geometry and stack at the top; the printed target; the
#: capture's files, which name the target; alignment; intake, which keeps the photos alignment can
#: use; the simulator, which renders the target and writes files.)
ROOMS: dict[str, tuple[str, ...]] = {
    "capture": ("printed_target", "files", "alignment", "ingest", "simulator"),
}


def layer_of(module: str) -> str:
    """The layer a dotted ``uvbrdf`` module name belongs to ("base" for the layer-0 modules).

    Parameters
    ----------
    module : str
        A dotted module name such as ``"uvbrdf.brdf.grid"``.

    Examples
    --------
    >>> layer_of("uvbrdf.errors")
    'base'
    >>> layer_of("uvbrdf")
    'package'
    """
    parts = module.split(".")
    if parts[0] != "uvbrdf":
        raise ValueError(f"layer_of: {module!r} is not a uvbrdf module")
    if len(parts) == 1:
        return "package"
    if parts[1] in BASE_MODULES:
        return "base"
    if parts[1] not in LAYERS:
        raise ValueError(f"layer_of: {module!r} is in no layer; add it to uvbrdf.layers.LAYERS")
    return parts[1]


def room_of(module: str) -> str | None:
    """The room of a layer with rooms (:data:`ROOMS`) a dotted module name is in; None for the
    layer's package and top-level modules, and for every module of a layer without rooms.

    Examples
    --------
    >>> room_of("uvbrdf.capture.alignment.pose")
    'alignment'
    >>> room_of("uvbrdf.capture.image_formation") is None
    True
    """
    layer = layer_of(module)
    parts = module.split(".")
    if layer not in ROOMS or len(parts) < 4:
        return None
    if parts[2] not in ROOMS[layer]:
        raise ValueError(f"room_of: {module!r} is in no room of {layer!r}; add it to "
                         "uvbrdf.layers.ROOMS")
    return parts[2]


def may_import(importer: str, imported: str) -> bool:
    """Whether module ``importer`` may import module ``imported`` under the layer rule (and,
    within a layer with rooms, the room rule).

    Examples
    --------
    >>> may_import("uvbrdf.svbrdf.pipeline", "uvbrdf.capture.stack")
    True
    >>> may_import("uvbrdf.capture.stack", "uvbrdf.svbrdf.result")
    False
    >>> may_import("uvbrdf.capture.simulator.simulate", "uvbrdf.capture.alignment.pose")
    True
    >>> may_import("uvbrdf.capture.alignment.pose", "uvbrdf.capture.simulator.hand_held")
    False
    >>> may_import("uvbrdf.capture.stack", "uvbrdf.capture.files.capture_io")
    False
    """
    a, b = layer_of(importer), layer_of(imported)
    if b in ("base",):
        return True
    if b == "package":
        return a == "package"
    if a in ("base",):
        return False
    if a == "package":
        return True
    if a == b and a in ROOMS:
        ra, rb = room_of(importer), room_of(imported)
        rank: dict[str | None, int] = {None: -1, **{r: i for i, r in enumerate(ROOMS[a])}}
        return rank[rb] <= rank[ra]
    return LAYERS.index(b) <= LAYERS.index(a)


def module_name(path: Path, root: Path) -> str:
    """The dotted name of the module at ``path``, a file below the folder ``root`` holding it.

    Examples
    --------
    >>> module_name(Path("/x/uvbrdf/brdf/grid.py"), Path("/x"))
    'uvbrdf.brdf.grid'
    >>> module_name(Path("/x/uvbrdf/brdf/__init__.py"), Path("/x"))
    'uvbrdf.brdf'
    """
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _from_module(node: ast.ImportFrom, package: str) -> str:
    """The dotted module a ``from ... import`` in ``package`` names (relative ones resolved)."""
    if not node.level:
        return node.module or ""
    base = package.split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def module_imports(path: Path, root: Path) -> list[tuple[int, str]]:
    """Every ``uvbrdf`` module the file at ``path`` imports, anywhere in it, with line numbers.

    Relative imports are resolved against the file's package; ``from uvbrdf.x import name`` counts
    as an import of ``uvbrdf.x`` (the names it takes may be sub-modules or attributes).

    Examples
    --------
    >>> import uvbrdf.library.core as m
    >>> root = Path(m.__file__).parents[2]
    >>> any(name == "uvbrdf.errors" for _, name in module_imports(Path(m.__file__), root))
    True
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    me = module_name(path, root)
    package = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("uvbrdf")]
        elif isinstance(node, ast.ImportFrom):
            name = _from_module(node, package)
            if name == "uvbrdf" or name.startswith("uvbrdf."):
                out.append((node.lineno, name))
    return out


def _package_of(path: Path, root: Path) -> tuple[str, str]:
    """The dotted name of the module at ``path`` and of the package its relative imports
    resolve against."""
    me = module_name(path, root)
    return me, me if path.name == "__init__.py" else me.rsplit(".", 1)[0]


def _module_aliases(tree: ast.AST, package: str, modules: set[str] | None) -> dict[str, str]:
    """Local names bound to ``uvbrdf`` modules anywhere in ``tree``: ``import uvbrdf.x.y as m``
    and ``from uvbrdf.x import y`` (``y`` a module: one of ``modules`` when given, else any name
    that is not an attribute by its spelling, lower case)."""
    out: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.asname: a.name for a in node.names
                    if a.asname and a.name.startswith("uvbrdf")}
        elif isinstance(node, ast.ImportFrom):
            base = _from_module(node, package)
            if base == "uvbrdf" or base.startswith("uvbrdf."):
                out |= {a.asname or a.name: f"{base}.{a.name}" for a in node.names
                        if (f"{base}.{a.name}" in modules if modules is not None
                            else a.name.islower() and not a.name.startswith("_"))}
    return out


def _attribute_uses(tree: ast.AST, aliases: dict[str, str]) -> list[tuple[int, str, str]]:
    """``(line, module, attribute)`` for every ``m.attr`` whose ``m`` is a module: an alias of
    ``aliases`` or a dotted ``uvbrdf.x.y`` (the longest module prefix of an attribute chain is
    what :func:`_dotted` names; the caller keeps the ones that are modules)."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            base = _dotted(node.value, aliases)
            if base:
                out.append((node.lineno, base, node.attr))
    return out


def _dotted(node: ast.expr, aliases: dict[str, str]) -> str | None:
    """The dotted module name an expression spells (``al`` -> its module, ``uvbrdf.x.y``), or
    None."""
    if isinstance(node, ast.Name):
        return aliases.get(node.id, "uvbrdf" if node.id == "uvbrdf" else None)
    if isinstance(node, ast.Attribute):
        base = _dotted(node.value, aliases)
        return f"{base}.{node.attr}" if base else None
    return None


def private_imports(path: Path, root: Path) -> list[tuple[int, str, str]]:
    """The underscore names the file at ``path`` takes from another ``uvbrdf`` module, with line
    numbers: ``(line, module, name)`` for every ``from uvbrdf.x import _name`` anywhere in it,
    and for every ``x._name`` read through a module object (``from uvbrdf import x``,
    ``import uvbrdf.x as x``).

    A module's underscore names are its own business; what another module needs from it is
    its public face.  Dunder names (``__version__``) are public.

    Examples
    --------
    >>> import uvbrdf.svbrdf.pipeline as m
    >>> private_imports(Path(m.__file__), Path(m.__file__).parents[2])
    []
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    me, package = _package_of(path, root)
    out: list[tuple[int, str, str]] = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.ImportFrom):
            continue
        name = _from_module(node, package)
        if (name == "uvbrdf" or name.startswith("uvbrdf.")) and name != me:
            out += [(node.lineno, name, a.name) for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")]
    out += [(line, mod, attr) for line, mod, attr in
            _attribute_uses(tree, _module_aliases(tree, package, None))
            if attr.startswith("_") and not attr.startswith("__") and mod != me]
    return sorted(out)


def _top_level(body: list[ast.stmt]) -> list[ast.stmt]:
    """The statements that run when a module is imported (inside ``if`` and ``try`` too)."""
    out: list[ast.stmt] = []
    for s in body:
        if isinstance(s, ast.If):
            out += _top_level(s.body) + _top_level(s.orelse)
        elif isinstance(s, ast.Try):
            out += _top_level(s.body) + _top_level(s.orelse) + _top_level(s.finalbody)
            for h in s.handlers:
                out += _top_level(h.body)
        else:
            out.append(s)
    return out


def module_bindings(path: Path, root: Path) -> tuple[set[str], dict[str, str], list[str]]:
    """What the module at ``path`` binds at import time: the names it defines (``def``,
    ``class``, assignments), the names it imports (name -> ``"module.name"`` where they come
    from; ``"module"`` for ``import module``), and its ``__all__`` (empty when it has none).

    Examples
    --------
    >>> import uvbrdf.common.moved as m
    >>> defined, imported, public = module_bindings(Path(m.__file__), Path(m.__file__).parents[2])
    >>> "moved_names" in defined, imported["warnings"], public
    (True, 'warnings', ['moved_names'])
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    _, package = _package_of(path, root)
    defined: set[str] = set()
    imported: dict[str, str] = {}
    public: list[str] = []
    for s in _top_level(tree.body):
        if isinstance(s, ast.ImportFrom):
            base = _from_module(s, package)
            imported |= {a.asname or a.name: f"{base}.{a.name}" for a in s.names}
        elif isinstance(s, ast.Import):
            imported |= {a.asname or a.name.split(".")[0]: a.name for a in s.names}
        elif isinstance(s, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            defined.add(s.name)
        else:
            targets = [n.id for n in ast.walk(s) if isinstance(n, ast.Name)
                       and isinstance(n.ctx, ast.Store)]
            defined.update(targets)
            if "__all__" in targets and isinstance(s, ast.Assign | ast.AnnAssign) and s.value:
                try:
                    public = [str(n) for n in ast.literal_eval(s.value)]
                except ValueError:          # built, not written: read by the import test
                    public = []
    return defined, {k: v for k, v in imported.items() if k not in defined}, public


def code_trees(path: Path) -> list[tuple[int, ast.Module]]:
    """The code of the file at ``path``: its syntax tree, then one tree per docstring holding
    runnable examples (``>>>``, :mod:`doctest`), each with the line offset of its docstring
    (add it to a node's ``lineno``).  An example that does not parse on its own is left out.

    Examples
    --------
    >>> import uvbrdf.common.moved as m
    >>> [offset for offset, _ in code_trees(Path(m.__file__))]
    [0, 0]
    """
    import doctest

    tree = ast.parse(path.read_text(), filename=str(path))
    out = [(0, tree)]
    parser = doctest.DocTestParser()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        doc = ast.get_docstring(node, clean=False)
        if not doc or ">>>" not in doc:
            continue
        source = "".join(ex.source for ex in parser.get_examples(doc))
        try:
            out.append((node.body[0].lineno - 1 if node.body else 0, ast.parse(source)))
        except SyntaxError:
            continue
    return out


def re_exports(package_dir: Path, code: list[Path]) -> list[tuple[str, int, str, str]]:
    """Every use of a re-export: a name that a module of ``package_dir`` imports from elsewhere
    and shows again, listed in its ``__all__`` or taken from it by a file of ``code`` (folders
    or files: ``from m import name``, or ``m.name`` on the module object; their docstrings'
    examples included, :func:`code_trees`).

    Returns ``(where, line, "module.name", "where it comes from")``; ``where`` is the file
    below ``package_dir``'s parent that takes it, or ``"module.__all__"`` (line 0).  A name is
    fine where it is defined and in a module that imports it for its own use; its one import
    address is its defining module.  ``uvbrdf`` itself, whose chapter names load lazily from
    their modules (PEP 562), binds none of them and so shows none.

    Examples
    --------
    >>> import uvbrdf
    >>> pkg = Path(uvbrdf.__file__).parent
    >>> [r for r in re_exports(pkg, [pkg / "common"]) if r[0].startswith("uvbrdf/common")]
    []
    """
    root = package_dir.parent
    modules = {module_name(p, root): p for p in sorted(package_dir.rglob("*.py"))}
    bound = {m: module_bindings(p, root) for m, p in modules.items()}
    out: list[tuple[str, int, str, str]] = []
    for m, (_, imported, public) in bound.items():
        out += [(f"{m}.__all__", 0, f"{m}.{n}", imported[n]) for n in public if n in imported]
    files = sorted({f for c in code for f in ([c] if c.is_file() else c.rglob("*.py"))})
    for path in files:
        try:
            me, package = _package_of(path, root)
        except ValueError:              # a file outside the package's folder
            me, package = "", ""
        uses = []
        for offset, tree in code_trees(path):
            found = _attribute_uses(tree, _module_aliases(tree, package, set(modules)))
            found += [(node.lineno, _from_module(node, package), a.name)
                      for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
                      for a in node.names]
            uses += [(offset + line, mod, name) for line, mod, name in found]
        where = str(path.relative_to(root)) if path.is_relative_to(root) else str(path)
        for line, mod, name in uses:
            if mod in bound and mod != me and f"{mod}.{name}" not in modules:
                imported = bound[mod][1]
                if name in imported:
                    out.append((where, line, f"{mod}.{name}", imported[name]))
    return sorted(set(out))


def import_graph(package_dir: Path) -> dict[str, set[str]]:
    """Module -> the set of ``uvbrdf`` modules it imports, for every module below ``package_dir``.

    Examples
    --------
    >>> import uvbrdf
    >>> graph = import_graph(Path(uvbrdf.__file__).parent)
    >>> "uvbrdf.errors" in graph["uvbrdf.brdf.grid"]
    True
    """
    root = package_dir.parent
    return {module_name(p, root): {n for _, n in module_imports(p, root)}
            for p in sorted(package_dir.rglob("*.py"))}
