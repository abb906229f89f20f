"""Named material sets on a grid: the synthetic library, MERL via Neural-BRDF, real MERL files.

:mod:`~uvbrdf.library.synthetic` defines the project's own analytic materials,
:mod:`~uvbrdf.library.data` the dataset manifests and hash-checked fetch, and
:mod:`~uvbrdf.library.dictionary` the :class:`~uvbrdf.library.dictionary.Library` that stacks
them, :mod:`~uvbrdf.library.tabulate` their tabulation, :mod:`~uvbrdf.library.core` the
cached loaders and :mod:`~uvbrdf.library.figure` the library's overview figures.
"""

from uvbrdf.common.moved import moved_names

__all__: list[str] = []

#: names this package used to re-export, each now imported from the module that defines it (a
#: DeprecationWarning on first use here; they go in the next release)
__getattr__ = moved_names(__name__, {
    **{n: f"uvbrdf.library.core.{n}" for n in ("LIBRARIES", "load_library")},
    "Library": "uvbrdf.library.dictionary.Library",
    "TRAITS": "uvbrdf.library.synthetic.TRAITS",
})
