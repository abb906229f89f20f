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


def private_imports(path: Path, root: Path) -> list[tuple[int, str, str]]:
    """The underscore names the file at ``path`` takes from another ``uvbrdf`` module, with line
    numbers: ``(line, module, name)`` for every ``from uvbrdf.x import _name`` anywhere in it.

    A module's underscore names are its own business; what another module needs from it is
    its public face.  Dunder names (``__version__``) are public.

    Examples
    --------
    >>> import uvbrdf.svbrdf.pipeline as m
    >>> private_imports(Path(m.__file__), Path(m.__file__).parents[2])
    []
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    me = module_name(path, root)
    package = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    out: list[tuple[int, str, str]] = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.ImportFrom):
            continue
        name = _from_module(node, package)
        if (name == "uvbrdf" or name.startswith("uvbrdf.")) and name != me:
            out += [(node.lineno, name, a.name) for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")]
    return out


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
