"""uvbrdf: reflectance capture using univariate sampling of BRDFs.

A reproducible study and toolkit for Hui, Sunkavalli, Lee, Hadap, Wang and Sankaranarayanan,
"Reflectance Capture using Univariate Sampling of BRDFs", ICCV 2017.

The sub-packages follow the paper's flow, each importing only from those before it
(``docs/architecture.md``; the order is written once, in :data:`uvbrdf.layers.LAYERS`):

    common -> brdf -> library -> sampling -> capture -> svbrdf -> surface -> apply -> cli

The names most used in the chapters are importable from here directly (loaded on first use, so
``import uvbrdf`` stays cheap):

>>> import uvbrdf
>>> uvbrdf.load_library.__module__
'uvbrdf.library.core'
>>> uvbrdf.reconstruct.__module__
'uvbrdf.svbrdf.pipeline'
"""

from __future__ import annotations

import importlib
from typing import Any

from uvbrdf.errors import UvbrdfError

__version__ = "0.1.0"

#: public name -> the module that defines it
_PUBLIC: dict[str, str] = {
    "Grid": "uvbrdf.brdf.grid",
    "TabulatedBRDF": "uvbrdf.brdf.tabulated",
    "read_merl": "uvbrdf.brdf.merl",
    "write_merl": "uvbrdf.brdf.merl",
    "Library": "uvbrdf.library.dictionary",
    "load_library": "uvbrdf.library.core",
    "recover": "uvbrdf.sampling.recover",
    "leave_one_out": "uvbrdf.sampling.loo",
    "fit_univariate": "uvbrdf.sampling.identify",
    "AlignedStack": "uvbrdf.capture.stack",
    "make_scene": "uvbrdf.capture.simulator.scene",
    "simulate_capture": "uvbrdf.capture.simulator.simulate",
    "align_capture": "uvbrdf.capture.alignment.align",
    "reconstruct": "uvbrdf.svbrdf.pipeline",
    "ReconstructOptions": "uvbrdf.svbrdf.options",
    "Reconstruction": "uvbrdf.svbrdf.result",
    "integrate_normals": "uvbrdf.surface.integrate",
    "relight": "uvbrdf.apply.relight",
}

__all__ = ["UvbrdfError", "__version__", *_PUBLIC]


def __getattr__(name: str) -> Any:
    """Load a public name from its module on first use (PEP 562)."""
    if name in _PUBLIC:
        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'uvbrdf' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
