"""The layers of the package, upstream first: written down once, checked by a test.

A module may import from its own layer and from the layers before it, never from a later one
(``tests/test_layers.py`` walks every module's imports). ``errors`` and ``layers`` are layer 0.

>>> from uvbrdf.layers import LAYERS, layer_of
>>> LAYERS.index("brdf") < LAYERS.index("svbrdf")
True
>>> layer_of("uvbrdf.svbrdf.kernel")
'svbrdf'
"""

from __future__ import annotations

#: The sub-packages in the paper's flow: BRDF core -> material sets -> Sec. 3 sampling and recovery
#: -> Sec. 4 capture -> Sec. 4 reconstruction -> Sec. 5 surface -> Sec. 5 applications -> CLI.
LAYERS: tuple[str, ...] = (
    "common", "brdf", "library", "sampling", "capture", "svbrdf", "surface", "apply", "cli",
)

#: top-level modules of ``uvbrdf`` that sit below every layer
BASE_MODULES: tuple[str, ...] = ("errors", "layers")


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


def may_import(importer: str, imported: str) -> bool:
    """Whether module ``importer`` may import module ``imported`` under the layer rule.

    Examples
    --------
    >>> may_import("uvbrdf.svbrdf.pipeline", "uvbrdf.capture.stack")
    True
    >>> may_import("uvbrdf.capture.stack", "uvbrdf.svbrdf.result")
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
    return LAYERS.index(b) <= LAYERS.index(a)
