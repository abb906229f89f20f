"""Named material sets on a grid: the synthetic library, MERL via Neural-BRDF, real MERL files.

:mod:`~uvbrdf.library.synthetic` defines the project's own analytic materials,
:mod:`~uvbrdf.library.data` the dataset manifests and hash-checked fetch, and
:mod:`~uvbrdf.library.core` the :class:`~uvbrdf.library.core.Library` that stacks them.
"""

from uvbrdf.library.core import LIBRARIES, TRAITS, Library, load_library

__all__ = ["LIBRARIES", "TRAITS", "Library", "load_library"]
