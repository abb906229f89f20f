"""Poisson integration of normals and the pyvista surface display."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.errors import UvbrdfError
from uvbrdf.surface.integrate import (
    SOLVERS,
    height_mesh,
    height_to_normals,
    integrate_normals,
    poisson_integrate,
    render_surface,
    weighted_laplacian,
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


def _noisy_weighted_case(n: int = 48) -> tuple[np.ndarray, float, np.ndarray]:
    h, d = _relief(n)
    rng = np.random.default_rng(3)
    nrm = height_to_normals(h, d) + rng.normal(0, 0.03, (n, n, 3))
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    w = np.clip(rng.lognormal(0, 1.5, (n, n)), 1e-3, 1)  # contrast 1000:1, pixel to pixel
    w[10:20, 5:30] = 1e-3
    return nrm, d, w


def test_fast_solvers_give_the_reference_cg_heights() -> None:
    # The multigrid-preconditioned CG and the sparse direct solve minimise the same weighted
    # least squares as the former unpreconditioned CG (kept as solver="cg"): heights agree to
    # 1e-6 of the relief (the CG reference converges to rtol 1e-8 on this size).
    nrm, d, w = _noisy_weighted_case()
    z = {s: integrate_normals(nrm, d, w, solver=s) for s in SOLVERS}
    relief = np.ptp(z["cg"])
    assert relief > 1e-4
    for s in ("amg", "direct"):
        assert np.abs(z[s] - z["cg"]).max() < 1e-6 * relief, s
        assert abs(z[s].mean()) < 1e-12
    # and the weights matter: the unweighted solution is far from them
    assert np.abs(integrate_normals(nrm, d) - z["direct"]).max() > 1e-3 * relief


def test_weighted_solution_satisfies_the_normal_equations() -> None:
    nrm, d, w = _noisy_weighted_case(24)
    from uvbrdf.surface.integrate import normals_to_gradients

    p, q = normals_to_gradients(nrm)
    z = poisson_integrate(p, q, d, w, solver="amg", tol=1e-10)
    lap, wx, wy = weighted_laplacian(w)
    # gradient of the objective sum w (Dz - g)^2 vanishes at the solution
    rx = wx * (np.diff(z, axis=1) / d - 0.5 * (p[:, 1:] + p[:, :-1]))
    ry = wy * (np.diff(z, axis=0) / d - 0.5 * (q[1:, :] + q[:-1, :]))
    grad = np.zeros_like(z)
    grad[:, :-1] -= rx
    grad[:, 1:] += rx
    grad[:-1, :] -= ry
    grad[1:, :] += ry
    assert np.abs(grad).max() < 1e-6 * np.abs(rx).max()
    assert lap.shape == (24 * 24, 24 * 24)
    assert abs(lap - lap.T).max() == 0


@pytest.mark.parametrize("shape", [(1, 6), (6, 1), (2, 2), (3, 5)])
def test_solvers_agree_on_thin_and_tiny_grids(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(5)
    p, q, w = rng.normal(size=shape), rng.normal(size=shape), rng.uniform(0.1, 1, shape)
    z = {s: poisson_integrate(p, q, 1e-3, w, solver=s) for s in SOLVERS}
    scale = max(np.ptp(z["direct"]), 1e-12)
    for s in ("amg", "cg"):
        assert np.abs(z[s] - z["direct"]).max() < 1e-6 * scale, s


def test_solver_progress_bar(capsys) -> None:  # type: ignore[no-untyped-def]
    nrm, d, w = _noisy_weighted_case(24)
    integrate_normals(nrm, d, w, progress=True)
    assert "amg solve 24x24" in capsys.readouterr().err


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
    with pytest.raises(UvbrdfError, match="all zero"):
        poisson_integrate(np.zeros((3, 3)), np.zeros((3, 3)), weights=np.zeros((3, 3)))
    with pytest.raises(UvbrdfError, match="solver must be one of"):
        poisson_integrate(np.zeros((3, 3)), np.zeros((3, 3)), weights=np.ones((3, 3)),
                          solver="qr")
    with pytest.raises(UvbrdfError, match="pixel_size"):
        poisson_integrate(np.zeros((3, 3)), np.zeros((3, 3)), pixel_size=0.0)


def test_mesh_and_offscreen_render() -> None:
    h, d = _relief(32)
    tex = np.dstack([np.linspace(0, 1, 32)[None, :].repeat(32, 0)] * 3)
    mesh = height_mesh(h, d, texture=tex)
    assert mesh.n_points == 32 * 32
    np.testing.assert_allclose(mesh.points[:, 2].max(), h.max())
    img = render_surface(mesh, window_size=(160, 120))
    assert img.shape == (120, 160, 3)
    assert img.std() > 5  # something was drawn, not a blank frame
