"""uvbrdf: reflectance capture using univariate sampling of BRDFs.

A reproducible study and toolkit for Hui, Sunkavalli, Lee, Hadap, Wang and Sankaranarayanan,
"Reflectance Capture using Univariate Sampling of BRDFs", ICCV 2017.

The package flows one way (see DESIGN.md): ``coords``/``grid``/``models``/``merl``/``tabulated``
(BRDF core) -> ``library`` -> ``sampling``/``recover``/``identify`` -> ``target``/``simulate``/
``align`` (capture) -> ``reconstruct`` -> ``surface`` -> applications.
"""

from __future__ import annotations

from .errors import UvbrdfError

__version__ = "0.1.0"
__all__ = ["UvbrdfError", "load_library", "__version__"]


def load_library(*args, **kwargs):  # noqa: ANN002, ANN003 - thin lazy re-export
    """Load a named material library; see :func:`uvbrdf.library.load_library`."""
    from .library import load_library as _load

    return _load(*args, **kwargs)
