r"""Rendering tabulated SV-BRDFs with the image-formation model (simulator and reconstruction).

Hui et al. (ICCV 2017), Sec. 4: photo :math:`q` sees pixel :math:`p` of a near-planar sample with
linear intensity (the model of :mod:`uvbrdf.capture.image_formation`, written there once)

.. math::
    I_p^q = \frac{E_q\, a_q(p)}{r_{pq}^2}\;
            \rho_p(\theta_h, \theta_d, \phi_d)\;\max(\mathbf n_p\cdot\mathbf l_p^q, 0),
    \qquad \rho_p = \sum_m c_{pm}\, \rho_m ,

where :math:`\rho_m` are tabulated library materials (rows of a ``(M, grid.size, 3)`` table on a
:class:`uvbrdf.brdf.grid.Grid`), :math:`c_{pm} \ge 0` the pixel's abundances (Eq. 4's
:math:`B(\mathbf n, \mathbf l, \mathbf v)\,\mathbf c` with :math:`B = S D`), :math:`E_q` the photo's
light intensity, :math:`a_q(p) = \cos^k\alpha` the flash's angular falloff and :math:`r_{pq}` the
light-to-point distance (see :mod:`uvbrdf.capture.stack`).  The angles are the Rusinkiewicz (1998)
coordinates of the light and view directions in each normal's local frame
(:mod:`uvbrdf.brdf.coords`); pixels that face away from the light or the camera
(:math:`\mathbf n\cdot\mathbf l \le 0` or :math:`\mathbf n\cdot\mathbf v \le 0`) are black.

Functions
---------
* :func:`local_angles` -- world normals, light and view directions to
  :math:`(\theta_h, \theta_d, \phi_d)`.
* :func:`eval_table` -- every material of a table at once, trilinear (or nearest-cell)
  interpolation, unmeasured (negative) cells ignored with the weights renormalised.
* :func:`shade` -- the formula above for given directions and irradiance factors.
* :func:`geometry_at` -- light/view directions, distances and irradiance factors for arbitrary
  3-D points (the same formula as :meth:`uvbrdf.capture.stack.AlignedStack.geometry`).
* :func:`render_points` / :func:`render_stack_pixels` -- tiled rendering of a whole grid of
  pixels for every photo, from explicit poses or from an
  :class:`~uvbrdf.capture.stack.AlignedStack`.

Everything returns float32; big inputs are processed in chunks so that memory stays bounded.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.coords import dirs_to_half_diff, local_frame, normalize
from uvbrdf.brdf.grid import Grid
from uvbrdf.capture.image_formation import (
    LightViewGeometry,
    light_view_geometry,
    shaded_intensity,
)
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError

if TYPE_CHECKING:  # pragma: no cover
    from uvbrdf.capture.stack import AlignedStack

__all__ = [
    "local_angles",
    "eval_table",
    "shade",
    "geometry_at",
    "render_points",
    "render_stack_pixels",
    "INTERPOLATIONS",
]

#: Interpolation modes of :func:`eval_table`.
INTERPOLATIONS = ("trilinear", "nearest")

#: Bytes of gathered table values held at once by :func:`eval_table`.
_GATHER_BUDGET = 48 * 2**20

F32 = np.float32


def _to_local(
    normals: ArrayLike, light_dirs: ArrayLike, view_dirs: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Light and view directions in each normal's local frame (frames built once per normal)."""
    frame = local_frame(np.asarray(normals, dtype=np.float64))
    wi = np.einsum("...ij,...j->...i", frame, normalize(light_dirs))
    wo = np.einsum("...ij,...j->...i", frame, normalize(view_dirs))
    return wi, wo


def local_angles(
    normals: ArrayLike, light_dirs: ArrayLike, view_dirs: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    r"""Rusinkiewicz angles of world light/view directions about world normals.

    The directions are expressed in each normal's local frame
    (:func:`uvbrdf.brdf.coords.local_frame`,
    z = normal) and converted with :func:`uvbrdf.brdf.coords.dirs_to_half_diff` (Rusinkiewicz 1998;
    Hui et al. 2017, Sec. 3).  Shapes broadcast: ``normals`` (..., 3) against ``light_dirs`` and
    ``view_dirs`` (Q, ..., 3); the local frames are built once per normal.

    Returns
    -------
    theta_h, theta_d, phi_d : ndarray
        Radians, broadcast shape without the trailing 3.

    Examples
    --------
    >>> n = np.array([0.0, 0.0, 1.0])
    >>> l = v = np.array([np.sin(0.3), 0.0, np.cos(0.3)])   # collocated: univariate slice
    >>> th, td, pd = local_angles(n, l, v)
    >>> round(float(th), 12), float(td), float(pd)
    (0.3, 0.0, 0.0)
    """
    wi, wo = _to_local(normals, light_dirs, view_dirs)
    theta_h, _, theta_d, phi_d = dirs_to_half_diff(wi, wo)
    return theta_h, theta_d, phi_d


def _check_table(table: NDArray[Any], grid: Grid, name: str = "table") -> None:
    if table.ndim != 3 or table.shape[2] != 3:
        raise UvbrdfError(f"{name}: expected shape (materials, grid.size, 3), got {table.shape}")
    if table.shape[1] != grid.size:
        raise UvbrdfError(
            f"{name}: has {table.shape[1]} bins per material but the grid {grid.shape} has "
            f"{grid.size}; pass the grid the table was tabulated on"
        )


def eval_table(
    table: ArrayLike,
    grid: Grid,
    theta_h: ArrayLike,
    theta_d: ArrayLike,
    phi_d: ArrayLike,
    interpolation: str = "trilinear",
    materials: ArrayLike | None = None,
) -> NDArray[np.float32]:
    r"""Evaluate every material of a tabulated library at Rusinkiewicz angles.

    Implements the sampling operator :math:`S` applied to the dictionary :math:`D` of Hui et al.
    (2017), Eq. (4), for a set of geometries: the value of each table row at each angle.

    Parameters
    ----------
    table : (M, grid.size, 3) array
        Tabulated BRDFs (1/sr, linear RGB); negative entries mark unmeasured cells (MERL).
    grid : Grid
        The grid the table lives on (nodes at MERL's bin lower edges, :mod:`uvbrdf.brdf.grid`).
    theta_h, theta_d, phi_d : array_like
        Angles (radians), broadcast together to a shape ``S``.
    interpolation : {"trilinear", "nearest"}
        ``trilinear`` interpolates between the 8 surrounding nodes with
        :meth:`Grid.trilinear` (linear in :math:`\sqrt{\theta_h}`, :math:`\theta_d`,
        :math:`\phi_d`); unmeasured corners get weight 0 and the remaining weights are
        renormalised per channel (0 if no corner is measured).  ``nearest`` reads the cell that
        contains the angle (MERL's reader's ``floor`` rule); unmeasured cells read as 0.
    materials : array_like of int, optional
        Evaluate only these rows of ``table`` (default all); the output's material axis follows
        this order.

    Returns
    -------
    (S..., M, 3) float32

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> th, td, pd = g.angles()
    >>> table = np.stack([np.full((g.size, 3), 0.5), np.cos(th)[:, None] * [1.0, 2.0, 3.0]])
    >>> v = eval_table(table, g, [0.0, 0.3], 0.0, 0.0)
    >>> v.shape, v.dtype
    ((2, 2, 3), dtype('float32'))
    >>> bool(np.allclose(v[:, 0], 0.5)), bool(np.allclose(v[0, 1], [1, 2, 3]))
    (True, True)
    >>> table[1, :g.size // 2] = -1.0    # unmeasured cells are skipped, weights renormalised
    >>> float(eval_table(table, g, 1.2, 0.0, 0.0, materials=[1])[0, 0]) > 0
    True
    """
    if interpolation not in INTERPOLATIONS:
        raise UvbrdfError(
            f"eval_table: interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}"
        )
    tab = np.asarray(table)
    if tab.dtype != F32:
        tab = tab.astype(F32)
    _check_table(tab, grid)
    if materials is None:
        mats = np.arange(tab.shape[0])
    else:
        mats = np.asarray(materials, dtype=np.int64).ravel()
        if mats.size and (mats.min() < 0 or mats.max() >= tab.shape[0]):
            raise UvbrdfError(
                f"eval_table: materials {mats.tolist()} out of range for {tab.shape[0]} rows"
            )
    th, td, pd = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (theta_h, theta_d, phi_d))
    )
    shape = th.shape
    th, td, pd = th.ravel(), td.ravel(), pd.ravel()
    n, m = th.size, mats.size
    out = np.zeros((n, m, 3), dtype=F32)
    if n == 0 or m == 0:
        return out.reshape(shape + (m, 3))
    corners = 8 if interpolation == "trilinear" else 1
    chunk = max(256, int(_GATHER_BUDGET // (m * corners * 3 * 4 * 3)))
    # gathering from a (size, m, 3) copy of the used rows reads m*3 contiguous floats per index,
    # several times faster than fancy-indexing the (M, size, 3) table; pack only when the
    # lookups outnumber the bins to copy
    if n * corners >= grid.size // 4:
        packed = np.ascontiguousarray(tab[mats].transpose(1, 0, 2))

        def gather(ix: NDArray[np.int64]) -> NDArray[np.float32]:
            return np.take(packed, ix, axis=0)  # (..., m, 3)
    else:
        def gather(ix: NDArray[np.int64]) -> NDArray[np.float32]:
            return np.moveaxis(tab[mats.reshape((-1,) + (1,) * ix.ndim), ix[None]], 0, -2)

    for s in range(0, n, chunk):
        sl = slice(s, min(n, s + chunk))
        if interpolation == "nearest":
            idx = grid.nearest_index(th[sl], td[sl], pd[sl])
            out[sl] = np.maximum(gather(idx), 0.0)  # (c, m, 3)
            continue
        idx, w = grid.trilinear(th[sl], td[sl], pd[sl])  # (c, 8)
        w = w.astype(F32)
        vals = gather(idx)  # (c, 8, m, 3)
        if vals.min() >= 0:
            res = np.einsum("ckmd,ck->cmd", vals, w)
        else:
            meas = vals >= 0
            wm = np.where(meas, w[:, :, None, None], F32(0))
            num = np.einsum("ckmd,ckmd->cmd", np.where(meas, vals, F32(0)), wm)
            den = wm.sum(axis=1)
            res = np.divide(num, den, out=np.zeros_like(num), where=den > 0)
        out[sl] = res
    return out.reshape(shape + (m, 3))


def shade(
    table: ArrayLike,
    grid: Grid,
    normals: ArrayLike,
    abundances: ArrayLike,
    light_dirs: ArrayLike,
    view_dirs: ArrayLike,
    irradiance: ArrayLike,
    interpolation: str = "trilinear",
    return_cosines: bool = False,
) -> NDArray[np.float32] | tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    r"""Intensities :math:`I = \text{irradiance}\cdot\sum_m c_m\rho_m\cdot\max(\mathbf n\cdot
    \mathbf l, 0)` (Hui et al. 2017, Sec. 4, Eq. 4's forward model).

    Parameters
    ----------
    table : (M, grid.size, 3)
        Tabulated materials.
    grid : Grid
    normals : (P..., 3)
        Unit world normals of the pixels.
    abundances : (P..., M) or (P..., M, 3)
        Non-negative material weights per pixel (optionally per channel).
    light_dirs, view_dirs : (Q, P..., 3)
        Unit world directions from each pixel to the light and to the camera.
    irradiance : (Q, P..., 3)
        :math:`E_q a_q(p) / r_{pq}^2` (see :func:`geometry_at`).
    interpolation : {"trilinear", "nearest"}
    return_cosines : bool
        Also return :math:`\mathbf n\cdot\mathbf l` and :math:`\mathbf n\cdot\mathbf v`, each
        (Q, P...).

    Returns
    -------
    (Q, P..., 3) float32
        Zero where :math:`\mathbf n\cdot\mathbf l \le 0` or :math:`\mathbf n\cdot\mathbf v \le 0`.
        Materials with zero abundance everywhere in the call are not evaluated.

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> table = np.full((1, g.size, 3), 0.25 / np.pi)          # Lambertian, albedo 0.25
    >>> n = np.array([[0.0, 0.0, 1.0]])
    >>> l = np.array([[[0.0, 0.6, 0.8]]])                       # one photo, one pixel
    >>> i = shade(table, g, n, [[1.0]], l, l, np.full((1, 1, 3), 2.0))
    >>> bool(np.allclose(i, 2.0 * 0.25 / np.pi * 0.8))
    True
    """
    tab = np.asarray(table)
    normals = np.asarray(normals, dtype=np.float64)
    c = np.asarray(abundances, dtype=F32)
    per_channel = c.ndim == normals.ndim + 1
    if c.shape[: normals.ndim - 1] != normals.shape[:-1] or (per_channel and c.shape[-1] != 3):
        raise UvbrdfError(
            f"shade: abundances have shape {c.shape}; expected {normals.shape[:-1]} + (M,) or "
            "(M, 3)"
        )
    m_axis = -2 if per_channel else -1
    if c.shape[m_axis] != tab.shape[0]:
        raise UvbrdfError(
            f"shade: abundances have {c.shape[m_axis]} materials but the table has {tab.shape[0]}"
        )
    wi, wo = _to_local(normals, light_dirs, view_dirs)
    theta_h, _, theta_d, phi_d = dirs_to_half_diff(wi, wo)
    cos_i = wi[..., 2].astype(F32)
    cos_o = wo[..., 2].astype(F32)
    lead = tuple(range(c.ndim - (2 if per_channel else 1)))
    used = np.flatnonzero(np.any(c > 0, axis=lead + ((-1,) if per_channel else ())))
    rho = eval_table(tab, grid, theta_h, theta_d, phi_d, interpolation, materials=used)
    cu = c[..., used, :] if per_channel else c[..., used]
    if per_channel:
        mix = np.sum(rho * cu, axis=-2)
    else:
        mix = np.einsum("...md,...m->...d", rho, np.broadcast_to(cu, rho.shape[:-1]))
    out = shaded_intensity(irradiance, mix, cos_i, cos_o)
    if return_cosines:
        return out, cos_i, cos_o
    return out


def geometry_at(
    points: ArrayLike,
    camera_positions: ArrayLike,
    light_positions: ArrayLike,
    light_intensities: ArrayLike,
    light_axes: ArrayLike | None = None,
    falloff_exponent: float = 0.0,
) -> LightViewGeometry:
    r"""Per photo light/view geometry of arbitrary 3-D points (the stack's formula), checked.

    Computes, for points :math:`\mathbf x` (P..., 3) and photos :math:`q`, the unit directions
    to the light and camera, the distances, and the irradiance factor
    :math:`E_q \cos^k\alpha / r^2` with :math:`\alpha` the angle between the flash axis and the
    ray from the light to the point, exactly as :meth:`uvbrdf.capture.stack.AlignedStack.geometry`
    does
    for its plane points.  The simulator calls it with the *true* surface points
    :math:`(x, y, h(x, y))`.

    Parameters
    ----------
    points : (P..., 3)
    camera_positions, light_positions : (Q, 3)
    light_intensities : (Q, 3) or (Q,)
    light_axes : (Q, 3), optional
        Unit flash axes (default straight down, -z).
    falloff_exponent : float
        k of the :math:`\cos^k` angular falloff (0 = isotropic).

    Returns
    -------
    LightViewGeometry
        Arrays (Q, P..., ...) float32
        (:func:`uvbrdf.capture.image_formation.light_view_geometry` after the checks above and
        normalising the axes).

    Examples
    --------
    >>> g = geometry_at(np.zeros((1, 1, 3)), [[0, 0, 0.5]], [[0, 0, 0.5]], [[1.0, 1.0, 1.0]])
    >>> float(g.light_dist[0, 0, 0]), float(g.irradiance[0, 0, 0, 0])
    (0.5, 4.0)
    """
    p = np.asarray(points, dtype=np.float64)
    cam = np.atleast_2d(np.asarray(camera_positions, dtype=np.float64))
    lig = np.atleast_2d(np.asarray(light_positions, dtype=np.float64))
    q = cam.shape[0]
    e = np.asarray(light_intensities, dtype=np.float64)
    if e.ndim == 1:
        e = np.repeat(e[:, None], 3, axis=1)
    if light_axes is None:
        axes = np.tile([0.0, 0.0, -1.0], (q, 1))
    else:
        axes = normalize(np.atleast_2d(np.asarray(light_axes, dtype=np.float64)))
    if lig.shape != (q, 3) or e.shape != (q, 3) or axes.shape != (q, 3):
        raise UvbrdfError(
            "geometry_at: camera_positions, light_positions, light_intensities and light_axes "
            f"must all have {q} rows of 3; got {cam.shape}, {lig.shape}, {e.shape}, {axes.shape}"
        )
    return light_view_geometry(p, cam, lig, e, axes, falloff_exponent)


def _tile_rows(q: int, w: int, m: int, tile_rows: int | None) -> int:
    if tile_rows is not None:
        if int(tile_rows) < 1:
            raise UvbrdfError(f"tile_rows must be >= 1, got {tile_rows}")
        return int(tile_rows)
    # about 1.5e5 photo-pixels per tile keeps the float64 angle arrays at a few tens of MB
    return max(1, int(150_000 // max(1, q * w * max(1, m // 4))))


def render_points(
    table: ArrayLike,
    grid: Grid,
    points: ArrayLike,
    normals: ArrayLike,
    abundances: ArrayLike,
    camera_positions: ArrayLike,
    light_positions: ArrayLike,
    light_intensities: ArrayLike,
    light_axes: ArrayLike | None = None,
    falloff_exponent: float = 0.0,
    interpolation: str = "trilinear",
    tile_rows: int | None = None,
    return_cosines: bool = False,
    progress: bool = False,
) -> NDArray[np.float32] | tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:
    r"""Render a (H, W) grid of surface points for every photo (Sec. 4 forward model).

    Combines :func:`geometry_at` and :func:`shade`, tiled over rows.

    Parameters
    ----------
    table, grid
        Tabulated materials (M, grid.size, 3) and their grid.
    points : (H, W, 3)
        Surface points (metres; the true 3-D points for a simulation).
    normals : (H, W, 3)
        Unit normals.
    abundances : (H, W, M) or (H, W, M, 3)
    camera_positions, light_positions, light_intensities, light_axes, falloff_exponent
        As in :func:`geometry_at`.
    interpolation : {"trilinear", "nearest"}
    tile_rows : int, optional
        Rows per tile (default: chosen to bound memory).
    return_cosines : bool
        Also return :math:`\mathbf n\cdot\mathbf l` and :math:`\mathbf n\cdot\mathbf v`
        (Q, H, W) float32.
    progress : bool
        Show a progress bar over the tiles.

    Returns
    -------
    (Q, H, W, 3) float32

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> table = np.full((1, g.size, 3), 0.5 / np.pi)
    >>> pts = np.zeros((2, 2, 3)); nrm = np.tile([0.0, 0.0, 1.0], (2, 2, 1))
    >>> img = render_points(table, g, pts, nrm, np.ones((2, 2, 1)), [[0, 0, 1.0]], [[0, 0, 1.0]],
    ...                     [[1.0, 1.0, 1.0]])
    >>> img.shape, bool(np.allclose(img, 0.5 / np.pi))
    ((1, 2, 2, 3), True)
    """
    pts = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    c = np.asarray(abundances, dtype=F32)
    if pts.ndim != 3 or pts.shape[-1] != 3 or nrm.shape != pts.shape:
        raise UvbrdfError(
            f"render_points: points and normals must both be (H, W, 3); got {pts.shape}, "
            f"{nrm.shape}"
        )
    cam = np.atleast_2d(np.asarray(camera_positions, dtype=np.float64))
    q = cam.shape[0]
    h, w = pts.shape[:2]
    tab = np.asarray(table)
    rows = _tile_rows(q, w, tab.shape[0], tile_rows)
    out = np.zeros((q, h, w, 3), dtype=F32)
    ci = np.zeros((q, h, w), dtype=F32) if return_cosines else None
    co = np.zeros((q, h, w), dtype=F32) if return_cosines else None
    for r0 in progress_bar(range(0, h, rows), desc="render", show=progress, unit="tile",
                           leave=False):
        sl = slice(r0, min(h, r0 + rows))
        geo = geometry_at(pts[sl], cam, light_positions, light_intensities, light_axes,
                          falloff_exponent)
        res = shade(tab, grid, nrm[sl], c[sl], geo.light_dirs, geo.view_dirs, geo.irradiance,
                    interpolation, return_cosines=return_cosines)
        if return_cosines:
            out[:, sl], ci[:, sl], co[:, sl] = res  # type: ignore[index]
        else:
            out[:, sl] = res
    if return_cosines:
        return out, ci, co  # type: ignore[return-value]
    return out


def render_stack_pixels(
    stack: AlignedStack,
    table: ArrayLike,
    grid: Grid,
    normals: ArrayLike,
    abundances: ArrayLike,
    photos: Any = slice(None),
    interpolation: str = "trilinear",
    tile_rows: int | None = None,
    progress: bool = False,
) -> NDArray[np.float32]:
    r"""Predicted intensities of a stack's pixels for given normals and abundances.

    The reconstruction's forward model (Hui et al. 2017, Eq. 4, :math:`B(\mathbf n, \mathbf l_p,
    \mathbf v_p)\mathbf c`): the stack's per-pixel light/view geometry
    (:meth:`AlignedStack.geometry`, i.e. on its plane points) shaded with :func:`shade`.

    Parameters
    ----------
    stack : AlignedStack
    table, grid
        Tabulated materials (M, grid.size, 3) and their grid.
    normals : (H, W, 3)
        Unit normals (world frame), H, W the stack's shape.
    abundances : (H, W, M) or (H, W, M, 3)
    photos : index, optional
        Which photos (default all).
    interpolation : {"trilinear", "nearest"}
    tile_rows : int, optional
    progress : bool

    Returns
    -------
    (Q, H, W, 3) float32

    Examples
    --------
    >>> from uvbrdf.capture.stack import AlignedStack
    >>> yy, xx = np.mgrid[0:2, 0:3] * 1e-3
    >>> pts = np.stack([xx, yy, np.zeros_like(xx)], -1)
    >>> s = AlignedStack(np.zeros((1, 2, 3, 3)), np.ones((1, 2, 3), bool), pts,
    ...                  [[0, 0, 0.3]], [[0, 0, 0.3]], [[1.0, 1.0, 1.0]], 1e-3)
    >>> g = Grid(8, 4, 4)
    >>> pred = render_stack_pixels(s, np.full((1, g.size, 3), 0.1), g,
    ...                            np.tile([0.0, 0.0, 1.0], (2, 3, 1)), np.ones((2, 3, 1)))
    >>> pred.shape, round(float(pred[0, 0, 0, 0]), 4)
    ((1, 2, 3, 3), 1.1111)
    """
    nrm = np.asarray(normals, dtype=np.float64)
    c = np.asarray(abundances, dtype=F32)
    h, w = stack.shape
    if nrm.shape != (h, w, 3) or c.shape[:2] != (h, w):
        raise UvbrdfError(
            f"render_stack_pixels: normals {nrm.shape} and abundances {c.shape} must start with "
            f"the stack's shape {(h, w)}"
        )
    qidx = np.arange(stack.n_photos)[photos]
    q = int(np.size(qidx))
    tab = np.asarray(table)
    rows = _tile_rows(q, w, tab.shape[0], tile_rows)
    out = np.zeros((q, h, w, 3), dtype=F32)
    for r0 in progress_bar(range(0, h, rows), desc="render", show=progress, unit="tile",
                           leave=False):
        sl = slice(r0, min(h, r0 + rows))
        geo = stack.geometry(rows=sl, photos=qidx)
        out[:, sl] = shade(tab, grid, nrm[sl], c[sl], geo.light_dirs, geo.view_dirs,
                           geo.irradiance, interpolation)
    return out
