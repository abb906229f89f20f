r"""The 3-D surface of a reconstruction, its albedo texture, mesh files and PBR-style maps.

Hui et al. (2017), Sec. 5.1: "We integrate the estimated normals using Poisson reconstruction
[1] to obtain the 3D surface" ([1] Agrawal, Chellappa & Raskar, ICCV 2005).
:func:`surface_from_reconstruction` does that with
:func:`uvbrdf.surface.integrate.integrate_normals`,
optionally weighting each pixel by the confidence of its normal (:func:`surface_weights`, from
the Laplace standard deviation :attr:`~uvbrdf.svbrdf.result.Reconstruction.normal_uncertainty`
and the number of valid photos), so that pixels the photos did not pin down bend the surface
less.  :func:`surface_mesh` turns the height into a world-placed pyvista mesh coloured by the
albedo map (:func:`albedo_map`), :func:`save_mesh` writes PLY / OBJ / STL / VTK files and
:func:`surface_image` is an off-screen picture of it
(:func:`uvbrdf.surface.integrate.render_surface`).

:func:`pbr_maps` is a quick approximation of what game engines call a metallic-roughness
material: base colour, metallic, roughness (from the width of the univariate specular lobe alone,
Sec. 3) and a tangent-space normal map; :func:`save_pbr_maps` writes them as PNGs.
:func:`uvbrdf.apply.pbr.fit_gltf_material` fits the engines' BRDF to the whole tabulated BRDF
instead, and :func:`uvbrdf.apply.gltf.export_material` writes it as glTF / OBJ.

Orientation: a reconstruction's pixel ``(i, j)`` sits at ``world_points[i, j]``; in the
project's stacks rows run along :math:`-y` and columns along :math:`+x`
(:mod:`uvbrdf.capture.simulator.scene`).  :mod:`uvbrdf.surface.integrate` integrates along
increasing row / column index,
so the normals are first expressed in the image's (column, row) axes; heights come back in
the reconstruction's own pixel order.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.common.colour import linear_to_srgb8, write_png
from uvbrdf.errors import UvbrdfError
from uvbrdf.surface.integrate import height_mesh, integrate_normals, render_surface
from uvbrdf.svbrdf.result import Reconstruction

if TYPE_CHECKING:
    import pyvista as pv

__all__ = [
    "MESH_FORMATS",
    "directional_albedo",
    "albedo_map",
    "surface_weights",
    "fill_normals",
    "surface_from_reconstruction",
    "surface_mesh",
    "save_mesh",
    "surface_image",
    "lobe_roughness",
    "pbr_maps",
    "save_pbr_maps",
]

F32 = np.float32

#: File formats :func:`save_mesh` writes (by suffix).
MESH_FORMATS = (".ply", ".obj", ".stl", ".vtk", ".vtp")


# ------------------------------------------------------------------------------------------------
# albedo
# ------------------------------------------------------------------------------------------------
def directional_albedo(table: ArrayLike, grid: Grid, n_theta: int = 2048) -> NDArray[np.float64]:
    r"""Directional-hemispherical reflectance at normal incidence of tabulated BRDFs, (M, 3).

    .. math:: a = \int_{\Omega^+}\rho(\mathbf n, \omega_o)\cos\theta_o\,d\omega_o
              = 2\pi\int_0^{\pi/2}\rho(\mathbf n, \omega_o(\theta_o))\cos\theta_o
                \sin\theta_o\,d\theta_o

    (an isotropic BRDF lit along the normal does not depend on :math:`\phi_o`), by the midpoint
    rule in :math:`s` with :math:`\theta_o = \tfrac\pi2 s^2` (dense near the mirror direction,
    where a sharp lobe puts its energy), with the tables' trilinear interpolation
    (:meth:`uvbrdf.brdf.tabulated.TabulatedBRDF.eval`, unmeasured cells skipped).  It is the
    fraction
    of the light arriving along the normal that the material reflects: 1 for a white
    Lambertian surface, a measure of *energy* that makes dark and bright atoms comparable.

    Examples
    --------
    >>> g = Grid(16, 8, 8)
    >>> white = np.full((1, g.size, 3), 1 / np.pi)
    >>> np.round(directional_albedo(np.concatenate([white, 0.5 * white]), g), 4).tolist()
    [[1.0, 1.0, 1.0], [0.5, 0.5, 0.5]]
    """
    from uvbrdf.brdf.tabulated import TabulatedBRDF

    t = np.asarray(table)
    if t.ndim != 3 or t.shape[1:] != (grid.size, 3):
        raise UvbrdfError(f"directional_albedo: table must be (M, {grid.size}, 3) for grid "
                          f"{grid.shape}, got {t.shape}")
    s = (np.arange(n_theta) + 0.5) / n_theta
    th = 0.5 * np.pi * s**2
    jac = np.pi * s / n_theta  # d theta_o per midpoint cell
    wo = np.stack([np.sin(th), np.zeros_like(th), np.cos(th)], axis=-1)
    wi = np.array([0.0, 0.0, 1.0])
    quad = 2 * np.pi * np.cos(th) * np.sin(th) * jac
    out = np.zeros((t.shape[0], 3))
    for k in range(t.shape[0]):
        rho = TabulatedBRDF(grid, t[k]).eval(wi, wo, interpolation="trilinear")
        out[k] = np.einsum("n,nc->c", quad, np.asarray(rho, np.float64))
    return out


def albedo_map(rec: Reconstruction, exemplar_albedo: ArrayLike | None = None
               ) -> NDArray[np.float32]:
    r"""Per-pixel directional albedo (H, W, 3), linear: :math:`\sum_k c_{pk}\,a_k` per channel.

    The reflectance of the pixel's BRDF :math:`\hat\rho_p = \hat D\hat{\mathbf c}_p` for light
    along its normal (:func:`directional_albedo`; linear in the abundances).  Metals keep their
    specular colour and diffuse paints their paint colour: an "albedo-like" texture without the
    highlights of a photo.

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> rec = _doc_reconstruction()
    >>> a = albedo_map(rec)
    >>> a.shape, round(float(a[0, 0, 0]), 3), round(float(a[0, -1, 0]), 3)
    ((4, 6, 3), 0.8, 0.2)
    """
    a = directional_albedo(rec.exemplar_table, rec.grid) if exemplar_albedo is None else \
        np.asarray(exemplar_albedo, np.float64)
    if a.shape != (rec.n_exemplars, 3):
        raise UvbrdfError(f"albedo_map: exemplar_albedo must be ({rec.n_exemplars}, 3), got "
                          f"{a.shape}")
    return np.einsum("hwkc,kc->hwc", rec.abundances, a.astype(F32)).astype(F32)


# ------------------------------------------------------------------------------------------------
# surface
# ------------------------------------------------------------------------------------------------
def surface_weights(rec: Reconstruction, floor_deg: float = 0.5, min_valid: int = 3,
                    min_weight: float = 1e-3) -> NDArray[np.float64]:
    r"""Confidence weights (H, W) in [``min_weight``, 1] for the weighted Poisson integration.

    :math:`w_p = \sigma_0^2 / (\sigma_p^2 + \sigma_0^2)`, with :math:`\sigma_p` the normal's
    standard deviation (:attr:`Reconstruction.normal_uncertainty`, radians; the inverse
    variance, floored at :math:`\sigma_0` = ``floor_deg`` so that no pixel dominates), and
    ``min_weight`` where the normal is undetermined: uncertainty NaN, non-finite normal, or fewer
    than ``min_valid`` valid photos (ignored when ``valid_count`` is all zero, i.e. unknown).
    The small floor keeps the integration well posed: a low-confidence region is filled by a
    smooth continuation of its surroundings.

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> rec = _doc_reconstruction()
    >>> rec.normal_uncertainty[0, 0] = np.radians(5.0)
    >>> w = surface_weights(rec)
    >>> float(w[1, 1]), round(float(w[0, 0]), 4)
    (1.0, 0.0099)
    """
    if not (floor_deg > 0 and 0 < min_weight <= 1):
        raise UvbrdfError("surface_weights: floor_deg must be > 0 and min_weight in (0, 1]")
    sig = np.asarray(rec.normal_uncertainty, np.float64)
    if sig.shape != rec.shape:
        raise UvbrdfError(f"surface_weights: normal_uncertainty {sig.shape} does not match the "
                          f"{rec.shape} map")
    s0 = np.radians(floor_deg)
    with np.errstate(invalid="ignore"):
        w = np.where(np.isfinite(sig), s0**2 / (np.nan_to_num(sig) ** 2 + s0**2), 0.0)
    w[~np.all(np.isfinite(rec.normals), axis=-1)] = 0.0
    vc = np.asarray(rec.valid_count)
    if vc.shape == rec.shape and vc.any():
        w[vc < min_valid] = 0.0
    return np.maximum(w, min_weight)


def axis_signs(rec: Reconstruction) -> tuple[float, float]:
    """Signs of world x along columns and of world y along rows of the reconstruction."""
    wp = np.asarray(rec.world_points, np.float64)
    h, w = rec.shape
    if h < 2 or w < 2 or wp.shape != (h, w, 3):
        raise UvbrdfError(f"reconstruction: need an (H, W, 3) world_points grid with H, W >= 2, "
                          f"got {wp.shape}")
    dx = wp[0, 1, 0] - wp[0, 0, 0]
    dy = wp[1, 0, 1] - wp[0, 0, 1]
    if not (np.isfinite(dx) and np.isfinite(dy) and dx != 0 and dy != 0):
        raise UvbrdfError("reconstruction: world_points do not step along x with the columns "
                          "and along y with the rows; cannot orient the surface")
    return float(np.sign(dx)), float(np.sign(dy))


def fill_normals(normals: ArrayLike, weights: ArrayLike, sigma_px: float = 1.0,
                 keep_above: float = 0.25) -> NDArray[np.float64]:
    r"""Replace low-confidence normals by a confidence-weighted mean of their neighbours.

    Normalised convolution (Knutsson & Westin, "Normalized and differential convolution",
    CVPR 1993): :math:`\bar{\mathbf n} = G_\sigma * (w\,\mathbf n) / G_\sigma * w`, then
    :math:`\mathbf n' \propto b\,\mathbf n + (1-b)\,\bar{\mathbf n}` with
    :math:`b = \min(1, w / w_0)` (``keep_above`` :math:`w_0`): confident pixels are kept
    exactly, doubtful ones lean on their confident neighbours.  Needed because a least-squares
    integration weights *edges* between pixels, and an edge to a wrong normal keeps half its
    error even when that pixel's own weight is tiny.

    Examples
    --------
    >>> n = np.tile([0.0, 0.0, 1.0], (5, 5, 1)); n[2, 2] = (0.6, 0.0, 0.8)
    >>> w = np.ones((5, 5)); w[2, 2] = 0.0
    >>> f = fill_normals(n, w)
    >>> np.round(f[2, 2], 6).tolist(), bool(np.all(f[0, 0] == n[0, 0]))
    ([0.0, 0.0, 1.0], True)
    """
    from scipy import ndimage

    n = np.asarray(normals, np.float64)
    w = np.asarray(weights, np.float64)
    if n.shape != w.shape + (3,):
        raise UvbrdfError(f"fill_normals: normals {n.shape} and weights {w.shape} do not match")
    if not sigma_px > 0:
        return n.copy()
    num = np.stack([ndimage.gaussian_filter(w * n[..., i], sigma_px, mode="nearest")
                    for i in range(3)], axis=-1)
    den = ndimage.gaussian_filter(w, sigma_px, mode="nearest")[..., None]
    nb = num / np.maximum(den, 1e-12)
    b = np.clip(w / keep_above, 0, 1)[..., None]
    out = np.where(b >= 1, n, b * n + (1 - b) * nb)
    norm = np.linalg.norm(out, axis=-1, keepdims=True)
    return np.where(norm > 1e-9, out / np.maximum(norm, 1e-12), n)


def surface_from_reconstruction(
    rec: Reconstruction,
    weights: str | ArrayLike | None = "confidence",
    fill_sigma_px: float = 1.0,
    solver: str = "amg",
    progress: bool = False,
) -> NDArray[np.float64]:
    r"""Height field (H, W), metres, zero mean, from the reconstruction's normals (Sec. 5.1).

    Poisson integration of :math:`p = -n_x/n_z`, :math:`q = -n_y/n_z`
    (:func:`uvbrdf.surface.integrate.integrate_normals`, Agrawal et al. 2005 / Simchony et al.
    1990),
    least squares over the whole map; the absolute height is not observable and the result has
    zero mean.

    Parameters
    ----------
    rec : Reconstruction
    weights : "confidence", None or (H, W) array
        ``"confidence"``: :func:`surface_weights` (weighted least squares, see
        :func:`uvbrdf.surface.integrate.poisson_integrate`); None: plain DCT Poisson solve of the
        normals as they are; or explicit non-negative weights (1 = confident).
    fill_sigma_px : float
        With weights, low-confidence normals are first replaced by their confident neighbours'
        (:func:`fill_normals`, Gaussian of this many pixels; 0 = off).
    solver : {"amg", "direct", "cg"}
        Solver of the weighted integration (multigrid-preconditioned CG by default).
    progress : bool
        Show a progress bar over the solver's iterations.

    Returns
    -------
    (H, W) float64, in the reconstruction's pixel order (``height[i, j]`` above
    ``world_points[i, j]``).

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> rec = _doc_reconstruction()           # a plane rising by 0.1 per metre along +x
    >>> h = surface_from_reconstruction(rec, weights=None)
    >>> bool(np.allclose(np.diff(h, axis=1), 0.1 * rec.pixel_size, atol=1e-9))
    True
    """
    sx, sy = axis_signs(rec)
    n = np.array(rec.normals, dtype=np.float64)
    bad = ~np.all(np.isfinite(n), axis=-1)
    n[bad] = (0.0, 0.0, 1.0)
    n[..., 0] *= sx  # express the normal in (column, row) axes
    n[..., 1] *= sy
    if isinstance(weights, str):
        if weights != "confidence":
            raise UvbrdfError(f"surface: weights must be 'confidence', None or an array, got "
                              f"{weights!r}")
        wgt: NDArray[np.float64] | None = surface_weights(rec)
    elif weights is None:
        wgt = None
    else:
        wgt = np.asarray(weights, np.float64)
        if wgt.shape != rec.shape or np.any(wgt < 0) or not np.all(np.isfinite(wgt)):
            raise UvbrdfError(f"surface: weights must be finite, non-negative and shaped like "
                              f"the {rec.shape} map, got {wgt.shape}")
        wgt = np.where(bad, 0.0, wgt)
        if not wgt.any():
            raise UvbrdfError("surface: all weights are zero; nothing to integrate")
        wgt = np.maximum(wgt / wgt.max(), 1e-3)
    if wgt is not None:
        n = fill_normals(n, wgt, fill_sigma_px)
        if np.all(wgt == wgt.flat[0]):
            wgt = None  # uniform weights: the exact DCT solve
    return integrate_normals(n, rec.pixel_size, wgt, solver=solver, progress=progress)


def _world_layout(rec: Reconstruction, img: NDArray) -> NDArray:
    """Reorder an (H, W, ...) map so that rows run along +y and columns along +x."""
    sx, sy = axis_signs(rec)
    out = img[::-1] if sy < 0 else img
    return out[:, ::-1] if sx < 0 else out


def surface_mesh(rec: Reconstruction, height: ArrayLike, texture: str | ArrayLike | None =
                 "albedo"):
    """A world-placed :class:`pyvista.StructuredGrid` of the height field, optionally coloured.

    ``texture``: ``"albedo"`` (tone-mapped :func:`albedo_map`, sRGB), None, or an (H, W, 3)
    image in [0, 1] (display values) or uint8, in the reconstruction's pixel order.  Point
    ``(x, y, z)`` of the mesh is the world point of the pixel lifted to its height.

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> rec = _doc_reconstruction()
    >>> m = surface_mesh(rec, surface_from_reconstruction(rec, None))
    >>> m.n_points, "rgb" in m.point_data
    (24, True)
    """
    h = np.asarray(height, np.float64)
    if h.shape != rec.shape:
        raise UvbrdfError(f"surface_mesh: height {h.shape} does not match the {rec.shape} map")
    tex: NDArray | None
    if isinstance(texture, str):
        if texture != "albedo":
            raise UvbrdfError(f"surface_mesh: texture must be 'albedo', None or an image, got "
                              f"{texture!r}")
        tex = linear_to_srgb8(albedo_map(rec)).astype(np.float64) / 255.0
    elif texture is None:
        tex = None
    else:
        tex = np.asarray(texture)
        tex = tex.astype(np.float64) / 255.0 if tex.dtype == np.uint8 else tex.astype(np.float64)
        if tex.shape != rec.shape + (3,):
            raise UvbrdfError(f"surface_mesh: texture must be {rec.shape + (3,)}, got "
                              f"{tex.shape}")
    wp = np.asarray(rec.world_points, np.float64)
    origin = (float(wp[..., 0].min()), float(wp[..., 1].min()))
    hw = _world_layout(rec, h)
    tw = None if tex is None else _world_layout(rec, tex)
    return height_mesh(np.ascontiguousarray(hw), rec.pixel_size,
                       None if tw is None else np.ascontiguousarray(tw), origin=origin)


def _polydata(mesh):
    """Triangulated PolyData of a structured height mesh (same points, colours kept)."""
    import pyvista as pv

    ni, nj = int(mesh.dimensions[0]), int(mesh.dimensions[1])
    pts = np.asarray(mesh.points)
    idx = np.arange(ni * nj).reshape(nj, ni)  # point (i, j) is at i + ni * j (Fortran order)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    tri = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    faces = np.hstack([np.full((len(tri), 1), 3), tri]).ravel()
    poly = pv.PolyData(pts.copy(), faces)
    if "rgb" in mesh.point_data:
        poly.point_data["rgb"] = np.asarray(mesh.point_data["rgb"], np.uint8)
    return poly


def save_mesh(mesh: pv.PolyData, path: str | Path) -> Path:
    """Write a :func:`surface_mesh` as a triangle mesh (metres): PLY (with vertex colours),
    OBJ, STL, VTK or VTP, chosen by the suffix (temporary name, then rename).

    Examples
    --------
    >>> import tempfile, pyvista as pv
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> rec = _doc_reconstruction()
    >>> p = save_mesh(surface_mesh(rec, np.zeros(rec.shape)), Path(tempfile.mkdtemp()) / "s.ply")
    >>> m = pv.read(p)
    >>> m.n_points, m.n_cells
    (24, 30)
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MESH_FORMATS:
        raise UvbrdfError(f"{path}: unknown mesh format {suffix!r}; use one of "
                          f"{', '.join(MESH_FORMATS)}")
    poly = _polydata(mesh)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial" + suffix)
    kw: dict[str, Any] = {}
    if suffix == ".ply" and "rgb" in poly.point_data:
        kw["texture"] = "rgb"
    if suffix in (".obj", ".stl"):
        poly.point_data.clear()
    try:
        poly.save(str(tmp), **kw)
    except Exception as e:  # VTK writer failures
        tmp.unlink(missing_ok=True)
        raise UvbrdfError(f"{path}: could not write the mesh ({e})") from e
    tmp.replace(path)
    return path


def surface_image(rec: Reconstruction, height: ArrayLike | None = None,
                  texture: str | ArrayLike | None = "albedo", z_scale: float | str = "auto",
                  window_size: tuple[int, int] = (480, 360), elevation: float = 25.0,
                  azimuth: float = -120.0, **kwargs: Any) -> NDArray[np.uint8]:
    """Off-screen picture (uint8) of the textured surface
    (:func:`uvbrdf.surface.integrate.render_surface`).

    The default view looks from the sample's lower edge (-y, slightly to +x) and above, so
    the sample appears the right way up (``elevation`` / ``azimuth`` are the degrees added to
    pyvista's isometric view).  ``z_scale="auto"`` exaggerates the relief so that its range is
    8 % of the sample's width (between 1x and 50x).  ``height`` defaults to
    :func:`surface_from_reconstruction`.  Needs an OpenGL implementation for VTK (see
    :mod:`uvbrdf.surface.integrate`).
    """
    h = surface_from_reconstruction(rec) if height is None else np.asarray(height, np.float64)
    if z_scale == "auto":
        rng = float(np.ptp(h))
        width = rec.pixel_size * max(rec.shape)
        zs = float(np.clip(0.08 * width / rng, 1.0, 50.0)) if rng > 0 else 1.0
    else:
        zs = float(z_scale)
    mesh = surface_mesh(rec, h, texture)
    return np.asarray(render_surface(mesh, z_scale=zs, window_size=window_size,
                                     elevation=elevation, azimuth=azimuth, **kwargs), np.uint8)


# ------------------------------------------------------------------------------------------------
# PBR-style maps
# ------------------------------------------------------------------------------------------------
def lobe_roughness(slices: ArrayLike, theta_h: ArrayLike, floor_deg: float = 60.0
                   ) -> NDArray[np.float64]:
    r"""GGX roughness :math:`\alpha` from the half width of univariate specular lobes.

    For each slice :math:`\rho(\theta_h)` (channel mean), the lobe above the diffuse floor
    :math:`\rho_f = \rho(\theta_f)` (``floor_deg``) falls to half its peak at
    :math:`\theta_{1/2}` (interpolated linearly between the samples).  Taking the lobe to be
    proportional to a GGX (Trowbridge-Reitz) distribution
    :math:`D\propto 1/(\cos^4\theta_h(\alpha^2+\tan^2\theta_h)^2)`, half its peak is reached at
    :math:`\cos^2\theta\,\alpha^2 + \sin^2\theta = \sqrt2\,\alpha^2`, so
    :math:`\alpha^2 = \sin^2\theta_{1/2} / (\sqrt2 - 1 + \sin^2\theta_{1/2})`.  The Fresnel,
    shadowing and :math:`1/\cos^2\theta_h` factors of a real collocated slice are ignored (they
    change little across a narrow lobe), and a broad lobe (:math:`\alpha \gtrsim 0.4`) still rises
    above the floor angle, so it is underestimated by up to ~10 %.  A slice with no
    lobe (peak not above the floor) gets :math:`\alpha = 1`.

    Parameters
    ----------
    slices : (..., N) or (..., N, 3) values at ``theta_h`` (N increasing angles, radians).
    theta_h : (N,)

    Examples
    --------
    >>> th = np.radians(np.linspace(0, 89, 400))
    >>> a = 0.2
    >>> d = 1 / (np.cos(th)**4 * (a**2 + np.tan(th)**2)**2)
    >>> round(float(lobe_roughness(0.1 + 1e-3 * d, th)), 3)
    0.2
    """
    s = np.asarray(slices, np.float64)
    th = np.asarray(theta_h, np.float64)
    if s.ndim >= 2 and s.shape[-1] == 3 and s.shape[-2] == th.size:
        s = s.mean(axis=-1)
    if s.shape[-1] != th.size or th.ndim != 1 or th.size < 2:
        raise UvbrdfError(f"lobe_roughness: slices (..., {th.size}) and theta_h (N,) needed, got "
                          f"{s.shape} and {th.shape}")
    f = int(np.clip(np.searchsorted(th, np.radians(floor_deg)), 1, th.size - 1))
    floor = s[..., f:f + 1]
    lobe = s - floor
    peak = lobe[..., :1]
    rel = np.where(peak > 0, lobe / np.where(peak > 0, peak, 1.0), 0.0)
    below = rel <= 0.5
    below[..., 0] = False
    first = np.where(below.any(-1), np.argmax(below, axis=-1), th.size - 1)
    j1 = np.clip(first, 1, th.size - 1)
    j0 = j1 - 1
    r0 = np.take_along_axis(rel, j0[..., None], -1)[..., 0]
    r1 = np.take_along_axis(rel, j1[..., None], -1)[..., 0]
    t = np.clip((r0 - 0.5) / np.where(r0 - r1 > 0, r0 - r1, 1.0), 0, 1)
    half = th[j0] + t * (th[j1] - th[j0])
    s2 = np.sin(half) ** 2
    alpha = np.sqrt(s2 / (np.sqrt(2.0) - 1.0 + s2))
    alpha = np.where(peak[..., 0] > 0, alpha, 1.0)
    return np.clip(alpha, 1e-3, 1.0)


def pbr_maps(rec: Reconstruction, metallic: ArrayLike | None = None,
             floor_deg: float = 60.0) -> dict[str, NDArray[np.float32]]:
    r"""Metallic-roughness maps (glTF 2.0 / game-engine convention) of a reconstruction.

    * ``base_color`` (H, W, 3) linear: dielectrics, the diffuse albedo
      :math:`\pi\hat\rho_p(\theta_f, 0, 0)` at ``floor_deg`` (outside the specular lobe);
      metals, the directional albedo (:func:`albedo_map`, their specular colour); mixed by
      ``metallic``.
    * ``metallic`` (H, W): given (e.g. the metal trait fraction of
      :func:`uvbrdf.apply.traits.trait_maps`), else 0.
    * ``roughness`` (H, W): perceptual roughness :math:`\sqrt\alpha` with :math:`\alpha` from the
      half width of the pixel's univariate lobe (:func:`lobe_roughness`).
    * ``normal`` (H, W, 3): the unit normals in the texture's tangent frame (+x = columns,
      +y = up the image, OpenGL convention), to be stored as :math:`(\mathbf n + 1)/2`.

    Each pixel's slice :math:`\hat D_{uni}\hat{\mathbf c}_p` is evaluated at the grid's
    :math:`\theta_h` nodes in row tiles.  These maps are an approximation for display: the
    engines' GGX model is not the tabulated BRDF.

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> m = pbr_maps(_doc_reconstruction())
    >>> sorted(m), m["roughness"].shape, float(m["roughness"].max())
    (['base_color', 'metallic', 'normal', 'roughness'], (4, 6), 1.0)
    """
    g = rec.grid
    th = g.theta_h_nodes()
    uni = np.maximum(rec.exemplar_table[:, g.univariate_indices(), :], 0).astype(F32)  # K, N, 3
    f = int(np.clip(np.searchsorted(th, np.radians(floor_deg)), 1, th.size - 1))
    h, w = rec.shape
    if metallic is None:
        met = np.zeros((h, w), F32)
    else:
        met = np.clip(np.asarray(metallic, F32), 0, 1)
        if met.shape != (h, w):
            raise UvbrdfError(f"pbr_maps: metallic {met.shape} does not match the {rec.shape} map")
    rough = np.zeros((h, w), F32)
    diffuse = np.zeros((h, w, 3), F32)
    step = max(1, int(2_000_000 // max(1, w * th.size * 3)))
    for r0 in range(0, h, step):
        c = rec.abundances[r0:r0 + step]
        sl = np.einsum("hwkc,knc->hwnc", c, uni)
        diffuse[r0:r0 + step] = np.pi * sl[:, :, f]
        rough[r0:r0 + step] = np.sqrt(lobe_roughness(sl, th, floor_deg))
    alb = albedo_map(rec)
    base = (1 - met[..., None]) * diffuse + met[..., None] * alb
    sx, sy = axis_signs(rec)
    n = np.array(rec.normals, np.float64)
    n[~np.all(np.isfinite(n), axis=-1)] = (0.0, 0.0, 1.0)
    nt = np.stack([n[..., 0] * sx, -n[..., 1] * sy, n[..., 2]], axis=-1)  # +y = up the image
    return {"base_color": np.clip(base, 0, 1).astype(F32), "metallic": met,
            "roughness": rough, "normal": nt.astype(F32)}


def save_pbr_maps(maps: dict[str, NDArray[np.float32]], folder: str | Path) -> list[Path]:
    """Write :func:`pbr_maps` as PNGs: ``base_color.png`` (sRGB), ``metallic.png``,
    ``roughness.png`` (linear grey) and ``normal.png`` ((n + 1) / 2).

    Examples
    --------
    >>> import tempfile
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> [p.name for p in save_pbr_maps(pbr_maps(_doc_reconstruction()), tempfile.mkdtemp())]
    ['base_color.png', 'metallic.png', 'roughness.png', 'normal.png']
    """
    folder = Path(folder)
    need = ("base_color", "metallic", "roughness", "normal")
    missing = [k for k in need if k not in maps]
    if missing:
        raise UvbrdfError(f"save_pbr_maps: maps lack {missing}; build them with pbr_maps()")

    def grey(x: NDArray) -> NDArray[np.uint8]:
        return np.round(np.clip(x, 0, 1) * 255).astype(np.uint8)

    return [
        write_png(folder / "base_color.png", linear_to_srgb8(maps["base_color"])),
        write_png(folder / "metallic.png", grey(maps["metallic"])),
        write_png(folder / "roughness.png", grey(maps["roughness"])),
        write_png(folder / "normal.png", grey((np.asarray(maps["normal"]) + 1) / 2)),
    ]
