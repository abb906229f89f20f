"""Named material sets on a grid: the synthetic library, MERL via Neural-BRDF, real MERL files.

:mod:`~uvbrdf.library.synthetic` defines the project's own analytic materials,
:mod:`~uvbrdf.library.data` the dataset manifests and hash-checked fetch, and
:mod:`~uvbrdf.library.dictionary` the :class:`~uvbrdf.library.dictionary.Library` that stacks
them, :mod:`~uvbrdf.library.tabulate` their tabulation, :mod:`~uvbrdf.library.core` the
cached loaders and :mod:`~uvbrdf.library.figure` the library's overview figures.
"""

from uvbrdf.library.core import LIBRARIES, TRAITS, load_library
from uvbrdf.library.dictionary import Library

__all__ = ["LIBRARIES", "TRAITS", "Library", "load_library"]
