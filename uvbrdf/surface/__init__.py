"""Sec. 5's surface: normals -> gradients -> height (Poisson integration) -> mesh, display, files.

:mod:`~uvbrdf.surface.integrate` (gradients, Poisson integration, pyvista display) and
:mod:`~uvbrdf.surface.mesh` (the surface of a reconstruction, textures, mesh files).
"""
