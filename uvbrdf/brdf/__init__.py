"""The BRDF core: angles, grids, analytic models, tabulated BRDFs and MERL / Neural-BRDF I/O.

Modules, upstream first: :mod:`~uvbrdf.brdf.coords` (Rusinkiewicz half/difference angles),
:mod:`~uvbrdf.brdf.grid` (the MERL grid and its reductions), :mod:`~uvbrdf.brdf.microfacet`
(the GGX and Beckmann distributions and shadowing, written once), :mod:`~uvbrdf.brdf.models`
(analytic models), :mod:`~uvbrdf.brdf.tabulated` (:class:`TabulatedBRDF`), :mod:`~uvbrdf.brdf.merl`
(the MERL ``.binary`` format), :mod:`~uvbrdf.brdf.nbrdf` (Neural-BRDF networks) and
:mod:`~uvbrdf.brdf.render` (spheres and slice figures). Nothing here knows about captures.
"""
