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
confidence) are handled by conjugate gradients on the weighted normal equations, started from the
unweighted solution.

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

from uvbrdf.errors import UvbrdfError

__all__ = [
    "normals_to_gradients",
    "height_to_normals",
    "integrate_normals",
    "poisson_integrate",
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


def poisson_integrate(
    p: ArrayLike,
    q: ArrayLike,
    pixel_size: float = 1.0,
    weights: ArrayLike | None = None,
) -> NDArray[np.float64]:
    r"""Least-squares height field from gradients, :math:`\min_h \sum w\,\|\nabla h - (p,q)\|^2`.

    Unweighted: a DCT solve of the Neumann Poisson equation (Simchony et al. 1990), exact for
    integrable fields up to discretisation.  Weighted: conjugate gradients on the weighted
    normal equations, warm-started from the unweighted solution.  The result has zero mean.

    Parameters
    ----------
    p, q : (H, W) gradients along columns (x) and rows (y), in height units per world unit.
    pixel_size : world units per pixel.
    weights : (H, W) non-negative confidence, optional.

    Examples
    --------
    >>> yy, xx = np.mgrid[0:32, 0:32] * 0.1
    >>> h = np.sin(xx) + 0.5 * np.cos(yy)
    >>> p, q = np.cos(xx), -0.5 * np.sin(yy)
    >>> z = poisson_integrate(p, q, pixel_size=0.1)
    >>> bool(np.abs(z - (h - h.mean())).max() < 0.02)
    True
    """
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if p.shape != q.shape or p.ndim != 2:
        raise UvbrdfError(f"p and q must be equal-shaped 2-D arrays, got {p.shape} and {q.shape}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        raise UvbrdfError("gradients contain NaN or infinite values; fill them before integrating")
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
    z = _weighted_refine(z, p, q, wgt, d)
    return z - z.mean()


def _weighted_refine(z0, p, q, wgt, d):  # type: ignore[no-untyped-def]
    """CG on sum_x w (Dx z - p)^2 + sum_y w (Dy z - q)^2 with forward differences."""
    h_, w_ = p.shape
    n = h_ * w_
    idx = np.arange(n).reshape(h_, w_)

    def diff_op(axis: int) -> sparse.csr_matrix:
        a = idx[:, :-1] if axis == 1 else idx[:-1, :]
        b = idx[:, 1:] if axis == 1 else idx[1:, :]
        m = a.size
        rows = np.r_[np.arange(m), np.arange(m)]
        cols = np.r_[a.ravel(), b.ravel()]
        vals = np.r_[-np.ones(m), np.ones(m)] / d
        return sparse.csr_matrix((vals, (rows, cols)), shape=(m, n))

    dx, dy = diff_op(1), diff_op(0)
    # an edge is as trustworthy as the worse of its two pixels
    wx = np.minimum(wgt[:, 1:], wgt[:, :-1]).ravel()
    wy = np.minimum(wgt[1:, :], wgt[:-1, :]).ravel()
    px = 0.5 * (p[:, 1:] + p[:, :-1]).ravel()
    qy = 0.5 * (q[1:, :] + q[:-1, :]).ravel()
    a = (dx.T @ sparse.diags(wx) @ dx + dy.T @ sparse.diags(wy) @ dy
         + sparse.identity(n) * 1e-9 * (wx.mean() + wy.mean()) / d**2)
    b = dx.T @ (wx * px) + dy.T @ (wy * qy)
    z, _ = cg(a, b, x0=z0.ravel(), rtol=1e-8, maxiter=2000)
    return z.reshape(h_, w_)


def integrate_normals(
    normals: ArrayLike, pixel_size: float, weights: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Height field (H, W), zero mean, from a normal map by Poisson integration.

    Examples
    --------
    >>> yy, xx = np.mgrid[0:24, 0:24] * 1e-3
    >>> h = 2e-3 * np.exp(-((xx - 0.012)**2 + (yy - 0.012)**2) / 2e-5)
    >>> z = integrate_normals(height_to_normals(h, 1e-3), 1e-3)
    >>> bool(np.abs(z - (h - h.mean())).max() < 1e-4)
    True
    """
    p, q = normals_to_gradients(normals)
    return poisson_integrate(p, q, pixel_size, weights)


def height_mesh(height: ArrayLike, pixel_size: float, texture: ArrayLike | None = None,
                origin: tuple[float, float] = (0.0, 0.0)):  # type: ignore[no-untyped-def]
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
                   screenshot: str | None = None):  # type: ignore[no-untyped-def]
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
