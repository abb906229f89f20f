r"""From normals to a 3-D surface: gradients, Poisson integration, meshes and pyvista display.

The paper integrates its estimated normals "using Poisson reconstruction [1]" (Hui et al. 2017,
Sec. 5.1; [1] Agrawal, Chellappa & Raskar, "An algebraic approach to surface reconstruction from
gradient fields", ICCV 2005).  A normal :math:`\mathbf n = (n_x, n_y, n_z)` of a height field
:math:`z = h(x, y)` gives the gradient

.. math:: p = \partial_x h = -n_x / n_z,\qquad q = \partial_y h = -n_y / n_z ,

and the least-squares surface solves the Poisson equation :math:`\nabla^2 h = \partial_x p +
\partial_y q` with Neumann boundaries, which the discrete cosine transform diagonalises
(Simchony, Chellappa & Shao, "Direct analytical methods for solving Poisson equations in computer
vision problems", IEEE TPAMI 12(5), 1990).  Optional per-pixel weights (e.g. a reconstruction's
confidence) make the normal equations a weighted Laplacian, solved by multigrid-preconditioned
conjugate gradients (pyamg) started from the unweighted solution, or by a sparse direct solve.

Array convention: images are (H, W) with row ``i`` at world ``y = y0 + i * pixel_size`` and column
``j`` at ``x = x0 + j * pixel_size`` (the sample grid of an
:class:`~uvbrdf.capture.stack.AlignedStack`).
"""

from __future__ import annotations

import os

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import fft, sparse
from scipy.sparse.linalg import cg

from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError

__all__ = [
    "normals_to_gradients",
    "height_to_normals",
    "integrate_normals",
    "poisson_integrate",
    "weighted_laplacian",
    "SOLVERS",
    "height_mesh",
    "render_surface",
]


def normals_to_gradients(
    normals: ArrayLike, max_slope: float = 10.0
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Surface gradients (p, q) = (-n_x/n_z, -n_y/n_z) of a normal map (H, W, 3).

    Slopes are clipped to ``max_slope`` (normals at grazing tilt would give infinite slopes).

    Examples
    --------
    >>> n = np.zeros((2, 2, 3)); n[..., 0] = -0.6; n[..., 2] = 0.8
    >>> p, q = normals_to_gradients(n)
    >>> round(float(p[0, 0]), 12), abs(float(q[0, 0]))
    (0.75, 0.0)
    """
    n = np.asarray(normals, dtype=np.float64)
    if n.ndim != 3 or n.shape[-1] != 3:
        raise UvbrdfError(f"normals must be (H, W, 3), got shape {n.shape}")
    if not np.all(np.isfinite(n)):
        raise UvbrdfError("normals contain NaN or infinite values; mask or fill them first")
    nz = np.maximum(n[..., 2], 1e-6)
    return (np.clip(-n[..., 0] / nz, -max_slope, max_slope),
            np.clip(-n[..., 1] / nz, -max_slope, max_slope))


def height_to_normals(height: ArrayLike, pixel_size: float = 1.0) -> NDArray[np.float64]:
    """Unit normals (H, W, 3) of a height field by central differences (``np.gradient``).

    Examples
    --------
    >>> yy, xx = np.mgrid[0:4, 0:4].astype(float)
    >>> n = height_to_normals(0.5 * xx)
    >>> np.allclose(n[1, 1], np.array([-0.5, 0, 1]) / np.sqrt(1.25))
    True
    """
    h = np.asarray(height, dtype=np.float64)
    q, p = np.gradient(h, pixel_size)
    n = np.stack([-p, -q, np.ones_like(h)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def _divergence(p: NDArray[np.float64], q: NDArray[np.float64], d: float) -> NDArray[np.float64]:
    """Divergence consistent with the DCT Neumann Laplacian (forward-difference gradients)."""
    f = np.zeros_like(p)
    px = 0.5 * (p[:, 1:] + p[:, :-1])  # gradient at half-pixel x positions
    qy = 0.5 * (q[1:, :] + q[:-1, :])
    f[:, :-1] += px / d
    f[:, 1:] -= px / d
    f[:-1, :] += qy / d
    f[1:, :] -= qy / d
    return f


#: Solvers of the weighted integration (:func:`poisson_integrate`).
SOLVERS = ("amg", "direct", "cg")


def poisson_integrate(
    p: ArrayLike,
    q: ArrayLike,
    pixel_size: float = 1.0,
    weights: ArrayLike | None = None,
    solver: str = "amg",
    tol: float = 1e-8,
    progress: bool = False,
) -> NDArray[np.float64]:
    r"""Least-squares height field from gradients, :math:`\min_h \sum w\,\|\nabla h - (p,q)\|^2`.

    Unweighted: a DCT solve of the Neumann Poisson equation (Simchony et al. 1990), exact for
    integrable fields up to discretisation.  Weighted: the normal equations
    :math:`(D_x^\top W_x D_x + D_y^\top W_y D_y)\,h = D_x^\top W_x p + D_y^\top W_y q`, a
    weighted 5-point Laplacian (:func:`weighted_laplacian`), solved by

    * ``"amg"`` (default): conjugate gradients preconditioned by a smoothed-aggregation
      algebraic multigrid V-cycle (Vanek, Mandel & Brezina, "Algebraic multigrid by smoothed
      aggregation for second and fourth order elliptic problems", Computing 56, 1996; pyamg),
      warm-started from the unweighted solution: O(N) work, about 15 iterations whatever the
      weights' contrast;
    * ``"direct"``: a sparse LU factorisation (SuperLU, symmetric minimum-degree ordering), exact
      but super-linear in time and memory (fine up to a few 10^5 pixels);
    * ``"cg"``: unpreconditioned conjugate gradients (at most 2000 iterations), the reference the
      benchmark ``benchmarks/surface.py`` compares against.

    The result has zero mean.

    Parameters
    ----------
    p, q : (H, W) gradients along columns (x) and rows (y), in height units per world unit.
    pixel_size : world units per pixel.
    weights : (H, W) non-negative confidence, optional.
    solver : {"amg", "direct", "cg"}
    tol : relative residual :math:`\|b - Ah\| / \|b\|` at which the iterative solvers stop.
    progress : show a progress bar over the solver's iterations.

    Examples
    --------
    >>> yy, xx = np.mgrid[0:32, 0:32] * 0.1
    >>> h = np.sin(xx) + 0.5 * np.cos(yy)
    >>> p, q = np.cos(xx), -0.5 * np.sin(yy)
    >>> z = poisson_integrate(p, q, pixel_size=0.1)
    >>> bool(np.abs(z - (h - h.mean())).max() < 0.02)
    True
    >>> w = np.ones((32, 32)); w[:8] = 0.01
    >>> za, zd = (poisson_integrate(p, q, 0.1, w, solver=s) for s in ("amg", "direct"))
    >>> bool(np.abs(za - zd).max() < 1e-6)
    True
    """
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if p.shape != q.shape or p.ndim != 2:
        raise UvbrdfError(f"p and q must be equal-shaped 2-D arrays, got {p.shape} and {q.shape}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise UvbrdfError("gradients contain NaN or infinite values; fill them before integrating")
    if solver not in SOLVERS:
        raise UvbrdfError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    if not (np.isfinite(tol) and 0 < tol < 1):
        raise UvbrdfError(f"tol must be in (0, 1), got {tol}")
    if not (np.isfinite(pixel_size) and pixel_size > 0):
        raise UvbrdfError(f"pixel_size must be positive, got {pixel_size}")
    h_, w_ = p.shape
    d = float(pixel_size)
    f = _divergence(p, q, d)
    fc = fft.dctn(f, type=2, norm="ortho")
    ky = 2 * np.cos(np.pi * np.arange(h_) / h_) - 2
    kx = 2 * np.cos(np.pi * np.arange(w_) / w_) - 2
    denom = (ky[:, None] + kx[None, :]) / d**2
    denom[0, 0] = 1.0
    zc = fc / denom
    zc[0, 0] = 0.0
    z = fft.idctn(zc, type=2, norm="ortho")
    if weights is None:
        return z - z.mean()
    wgt = np.asarray(weights, dtype=np.float64)
    if wgt.shape != p.shape or np.any(wgt < 0) or not np.all(np.isfinite(wgt)):
        raise UvbrdfError("weights must be finite, non-negative and shaped like the gradients")
    if not wgt.any():
        raise UvbrdfError("weights are all zero; give some pixels a positive weight")
    z = _weighted_solve(z, p, q, wgt, d, solver, tol, progress)
    return z - z.mean()


def weighted_laplacian(weights: ArrayLike) -> tuple[sparse.csr_matrix, NDArray[np.float64],
                                                   NDArray[np.float64]]:
    r"""Weighted 5-point Laplacian :math:`D_x^\top W_x D_x + D_y^\top W_y D_y` of an (H, W) grid.

    Unit pixel spacing, forward differences; an edge between two pixels carries the smaller of
    their weights (it is as trustworthy as the worse of its ends).  Returns the (HW, HW)
    symmetric positive semi-definite CSR matrix (row-major pixel order) and the edge weights
    ``wx`` (H, W-1) and ``wy`` (H-1, W).

    Examples
    --------
    >>> a, wx, wy = weighted_laplacian(np.ones((2, 3)))
    >>> a.toarray()[0].tolist(), float(abs(a.sum()))
    ([2.0, -1.0, 0.0, -1.0, 0.0, 0.0], 0.0)
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 2:
        raise UvbrdfError(f"weights must be a 2-D (H, W) array, got shape {w.shape}")
    h_, w_ = w.shape
    wx = np.minimum(w[:, 1:], w[:, :-1])
    wy = np.minimum(w[1:, :], w[:-1, :])
    idx = np.arange(h_ * w_).reshape(h_, w_)
    a_ = np.concatenate([idx[:, :-1].ravel(), idx[:-1, :].ravel()])  # edge ends
    b_ = np.concatenate([idx[:, 1:].ravel(), idx[1:, :].ravel()])
    we = np.concatenate([wx.ravel(), wy.ravel()])
    n = h_ * w_
    a = sparse.coo_matrix((np.concatenate([we, we, -we, -we]),
                           (np.concatenate([a_, b_, a_, b_]), np.concatenate([a_, b_, b_, a_]))),
                          shape=(n, n)).tocsr()
    return a, wx, wy


def _weighted_solve(z0, p, q, wgt, d, solver, tol, progress):
    """Minimise sum_x w (Dx z - p)^2 + sum_y w (Dy z - q)^2 (forward differences)."""
    h_, w_ = p.shape
    n = h_ * w_
    # the system in units of pixel steps: (L + eps I) z = d * div_w(p, q), L of unit spacing
    lap, wx, wy = weighted_laplacian(wgt)
    px = 0.5 * (p[:, 1:] + p[:, :-1]) * wx
    qy = 0.5 * (q[1:, :] + q[:-1, :]) * wy
    b = np.zeros((h_, w_))
    b[:, :-1] -= px
    b[:, 1:] += px
    b[:-1, :] -= qy
    b[1:, :] += qy
    b = (b * d).ravel()
    # a tiny multiple of the identity fixes the free constant (as the CG reference always did)
    eps = 1e-9 * (wx.mean() + wy.mean()) if wx.size and wy.size else 1e-9
    a = (lap + sparse.identity(n, format="csr") * eps).tocsr()
    if solver == "direct":
        from scipy.sparse.linalg import splu

        z = splu(a.tocsc(), permc_spec="MMD_AT_PLUS_A").solve(b)
        return z.reshape(h_, w_)
    bar = progress_bar(total=None, desc=f"surface: {solver} solve {h_}x{w_}", show=progress,
                       unit="it", leave=False)

    def tick(_x: NDArray[np.float64] | None = None) -> None:
        if bar is not None:
            bar.update(1)

    try:
        if solver == "cg":
            z, _ = cg(a, b, x0=z0.ravel(), rtol=tol, maxiter=2000, callback=tick)
        else:
            import pyamg

            ml = pyamg.smoothed_aggregation_solver(a, B=np.ones((n, 1)), improve_candidates=None)
            z = ml.solve(b, x0=z0.ravel(), tol=tol, maxiter=200, accel="cg", callback=tick)
    finally:
        if bar is not None:
            bar.close()
    return np.asarray(z).reshape(h_, w_)


def integrate_normals(
    normals: ArrayLike, pixel_size: float, weights: ArrayLike | None = None,
    solver: str = "amg", progress: bool = False,
) -> NDArray[np.float64]:
    """Height field (H, W), zero mean, from a normal map by Poisson integration.

    :func:`normals_to_gradients`, then :func:`poisson_integrate` (``solver``, ``progress``: see
    there).

    Examples
    --------
    >>> yy, xx = np.mgrid[0:24, 0:24] * 1e-3
    >>> h = 2e-3 * np.exp(-((xx - 0.012)**2 + (yy - 0.012)**2) / 2e-5)
    >>> z = integrate_normals(height_to_normals(h, 1e-3), 1e-3)
    >>> bool(np.abs(z - (h - h.mean())).max() < 1e-4)
    True
    """
    p, q = normals_to_gradients(normals)
    return poisson_integrate(p, q, pixel_size, weights, solver=solver, progress=progress)


def height_mesh(height: ArrayLike, pixel_size: float, texture: ArrayLike | None = None,
                origin: tuple[float, float] = (0.0, 0.0)):
    """A :class:`pyvista.StructuredGrid` of the height field (metres), optionally RGB-coloured.

    ``texture`` (H, W, 3) in [0, 1] (e.g. a tone-mapped albedo) becomes point data ``"rgb"``.
    """
    import pyvista as pv

    h = np.asarray(height, dtype=np.float64)
    yy, xx = np.mgrid[0:h.shape[0], 0:h.shape[1]].astype(np.float64)
    grid = pv.StructuredGrid(origin[0] + xx * pixel_size, origin[1] + yy * pixel_size, h)
    if texture is not None:
        tex = np.asarray(texture, dtype=np.float64)
        if tex.shape[:2] != h.shape:
            raise UvbrdfError(f"texture shape {tex.shape[:2]} does not match height {h.shape}")
        grid.point_data["rgb"] = (np.clip(tex, 0, 1) * 255).astype(np.uint8).reshape(
            -1, 3, order="F")
    return grid


def render_surface(mesh, *, z_scale: float = 5.0, window_size: tuple[int, int] = (640, 480),
                   elevation: float = 35.0, azimuth: float = -30.0,
                   screenshot: str | None = None):
    """Render a :func:`height_mesh` off screen; returns the image (H, W, 3) uint8.

    Uses pyvista's off-screen plotter, which needs an OpenGL implementation (on headless Debian:
    ``libegl1 libgl1-mesa-dri`` and ``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow``; the
    project's CI script installs them).  In JupyterLab, ``mesh.plot()`` is interactive instead.
    """
    if not os.environ.get("DISPLAY"):  # headless: use EGL, skip VTK's X probe and its warning
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv

    m = mesh.copy()
    m.points[:, 2] *= z_scale
    pl = pv.Plotter(off_screen=True, window_size=list(window_size))
    if "rgb" in m.point_data:
        pl.add_mesh(m, scalars="rgb", rgb=True, smooth_shading=True)
    else:
        pl.add_mesh(m, color="lightgrey", smooth_shading=True, specular=0.3)
    pl.view_isometric()
    pl.camera.elevation = elevation
    pl.camera.azimuth = azimuth
    img = pl.screenshot(screenshot, return_img=True)
    pl.close()
    return img
