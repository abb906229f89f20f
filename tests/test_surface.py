"""Poisson integration of normals and the pyvista surface display."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.errors import UvbrdfError
from uvbrdf.surface.integrate import (
    height_mesh,
    height_to_normals,
    integrate_normals,
    poisson_integrate,
    render_surface,
)


def _relief(n: int = 64, d: float = 5e-4) -> tuple[np.ndarray, float]:
    yy, xx = np.mgrid[0:n, 0:n] * d
    c = n * d / 2
    h = 1e-3 * np.exp(-((xx - c) ** 2 + (yy - 0.7 * c) ** 2) / (2 * (0.2 * c) ** 2))
    h += 3e-4 * np.sin(2 * np.pi * xx / (0.5 * n * d))
    return h, d


def test_integration_recovers_height_to_a_fraction_of_its_relief() -> None:
    h, d = _relief()
    z = integrate_normals(height_to_normals(h, d), d)
    err = np.abs(z - (h - h.mean()))
    assert err.max() < 0.03 * np.ptp(h)
    assert np.sqrt(np.mean(err**2)) < 0.01 * np.ptp(h)


def test_weighted_integration_ignores_corrupt_low_weight_pixels() -> None:
    h, d = _relief()
    n = height_to_normals(h, d)
    bad = np.zeros(h.shape, bool)
    bad[20:24, 30:34] = True
    n[bad] = [0.7, 0.0, 0.714]  # a wrong 45-degree tilt
    w = np.where(bad, 1e-4, 1.0)
    z_plain = integrate_normals(n, d)
    z_w = integrate_normals(n, d, weights=w)
    e_plain = np.abs(z_plain - (h - h.mean())).max()
    e_w = np.abs(z_w - (h - h.mean())).max()
    assert e_w < 0.5 * e_plain


def test_bad_input_is_named() -> None:
    with pytest.raises(UvbrdfError, match="normals"):
        integrate_normals(np.zeros((4, 4)), 1.0)
    n = np.zeros((4, 4, 3))
    n[..., 2] = 1
    n[0, 0, 0] = np.nan
    with pytest.raises(UvbrdfError, match="NaN"):
        integrate_normals(n, 1.0)
    with pytest.raises(UvbrdfError, match="equal-shaped"):
        poisson_integrate(np.zeros((3, 3)), np.zeros((3, 4)))
    with pytest.raises(UvbrdfError, match="weights"):
        poisson_integrate(np.zeros((3, 3)), np.zeros((3, 3)), weights=-np.ones((3, 3)))


def test_mesh_and_offscreen_render() -> None:
    h, d = _relief(32)
    tex = np.dstack([np.linspace(0, 1, 32)[None, :].repeat(32, 0)] * 3)
    mesh = height_mesh(h, d, texture=tex)
    assert mesh.n_points == 32 * 32
    np.testing.assert_allclose(mesh.points[:, 2].max(), h.max())
    img = render_surface(mesh, window_size=(160, 120))
    assert img.shape == (120, 160, 3)
    assert img.std() > 5  # something was drawn, not a blank frame
