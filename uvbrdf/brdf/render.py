r"""Render BRDFs as spheres and draw library figures (univariate slices + spheres).

:func:`render_sphere` shades an orthographic unit sphere under a distant point light with any
BRDF evaluator ``f(wi, wo) -> (..., 3)`` (a :class:`~uvbrdf.brdf.tabulated.TabulatedBRDF`'s
``eval``, an analytic model's ``eval``, a synthetic material's ``eval`` ...). Each pixel inside
the disc has the normal :math:`\mathbf n = (x, y, \sqrt{1-x^2-y^2})` in the camera frame; the
light and view directions are expressed in that pixel's local shading frame
(:func:`uvbrdf.brdf.coords.to_local`, z = normal) and the pixel's linear radiance is

.. math:: L = E\, f_r(\omega_i, \omega_o)\, \max(0, \mathbf n\cdot\omega_i),

the rendering equation for a distant point light of irradiance :math:`E` at normal incidence.
With the default collocated light (:math:`\omega_i = \omega_o`, the flash setting of Hui et al.
2017, Sec. 3) every pixel samples the univariate slice at :math:`\theta_h = \theta_n`.

:func:`tonemap` turns a linear image into 8-bit sRGB (IEC 61966-2-1 transfer function);
:func:`library_figure` draws a figure of univariate slices (log scale) and rendered spheres.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.coords import normalize, to_local
from uvbrdf.errors import UvbrdfError

__all__ = ["sphere_normals", "render_sphere", "linear_to_srgb8", "auto_exposure", "tonemap",
           "library_figure"]

BRDFEval = Callable[[NDArray[np.float64], NDArray[np.float64]], ArrayLike]


def sphere_normals(size: int = 128) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Camera-frame normals (size, size, 3) of an orthographic unit sphere, and its disc mask.

    Row 0 is the top of the image (+y), column 0 the left (-x); pixel centres sample
    x, y in (-1, 1); the camera looks along -z (the view direction is +z).

    Examples
    --------
    >>> n, m = sphere_normals(4)
    >>> n.shape, int(m.sum())
    ((4, 4, 3), 12)
    >>> bool(np.allclose(np.linalg.norm(n[m], axis=-1), 1.0))
    True
    """
    if int(size) != size or size < 1:
        raise UvbrdfError(f"render_sphere: size must be a positive integer, got {size!r}")
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, y = np.meshgrid(c, -c)
    r2 = x * x + y * y
    mask = r2 < 1.0
    z = np.sqrt(np.clip(1.0 - r2, 0.0, 1.0))
    n = np.stack([x, y, z], axis=-1)
    n[~mask] = 0.0
    return n, mask


def _camera_frame(view_dir: ArrayLike) -> NDArray[np.float64]:
    """Rows (right, up, view) of a camera whose view direction (towards the camera) is given."""
    v = normalize(np.asarray(view_dir, dtype=np.float64))
    if v.shape != (3,) or not np.any(v):
        raise UvbrdfError(f"render_sphere: view_dir must be a non-zero 3-vector, got {view_dir!r}")
    up0 = np.array([0.0, 1.0, 0.0]) if abs(v[1]) < 0.99 else np.array([0.0, 0.0, -1.0])
    right = normalize(np.cross(up0, v))
    up = np.cross(v, right)
    return np.stack([right, up, v])


def _evaluator(brdf: Any) -> BRDFEval:
    if hasattr(brdf, "eval") and callable(brdf.eval):
        return brdf.eval
    if callable(brdf):
        return brdf
    raise UvbrdfError(
        f"render_sphere: brdf_eval must be a callable f(wi, wo) -> (..., 3) or have .eval, got "
        f"{type(brdf).__name__}")


def render_sphere(
    brdf_eval: BRDFEval | Any,
    size: int = 128,
    light_dir: ArrayLike | None = None,
    view_dir: ArrayLike = (0.0, 0.0, 1.0),
    exposure: float = 1.0,
    irradiance: float = 1.0,
    background: float = 0.0,
    chunk: int = 1 << 16,
) -> NDArray[np.float32]:
    r"""Linear RGB image (size, size, 3) of an orthographic sphere under a distant point light.

    Parameters
    ----------
    brdf_eval : callable or object with ``.eval``
        ``f(wi, wo) -> (n, 3)`` for unit local-frame directions (n, 3) (z = normal).
    size : int
        Image width = height in pixels.
    light_dir : 3-vector, optional
        Direction towards the light, world frame; default: collocated with the view.
    view_dir : 3-vector
        Direction towards the camera (orthographic), world frame; the sphere's visible
        hemisphere faces it.
    exposure, irradiance : float
        Multiply the radiance (``exposure * irradiance * f * cos``).
    background : float
        Value of pixels outside the disc.
    chunk : int
        Pixels per call of ``brdf_eval``.

    Returns
    -------
    ndarray, float32, (size, size, 3)

    Examples
    --------
    A Lambertian sphere under a collocated light follows the cosine law:

    >>> from uvbrdf.brdf.models import Lambert
    >>> img = render_sphere(Lambert(albedo=np.pi), size=8)     # f = 1
    >>> n, m = sphere_normals(8)
    >>> bool(np.allclose(img[m, 0], n[m, 2], atol=1e-6)), float(img[0, 0, 0])
    (True, 0.0)
    """
    f = _evaluator(brdf_eval)
    frame = _camera_frame(view_dir)
    v = frame[2]
    l_w = v if light_dir is None else normalize(np.asarray(light_dir, dtype=np.float64))
    if l_w.shape != (3,) or not np.any(l_w):
        raise UvbrdfError(
            f"render_sphere: light_dir must be a non-zero 3-vector, got {light_dir!r}")
    n_cam, mask = sphere_normals(size)
    n_world = n_cam[mask] @ frame                     # x right + y up + z view
    img = np.full((size, size, 3), background, dtype=np.float32)
    vals = np.zeros((n_world.shape[0], 3), dtype=np.float64)
    for s in range(0, n_world.shape[0], chunk):
        nn = n_world[s:s + chunk]
        wi = to_local(np.broadcast_to(l_w, nn.shape), nn)
        wo = to_local(np.broadcast_to(v, nn.shape), nn)
        fr = np.asarray(f(wi, wo), dtype=np.float64)
        if fr.shape != (nn.shape[0], 3):
            raise UvbrdfError(
                f"render_sphere: brdf_eval returned shape {fr.shape} for {nn.shape[0]} direction "
                f"pairs; expected ({nn.shape[0]}, 3)")
        cos = np.clip(wi[:, 2], 0.0, None)
        vals[s:s + chunk] = fr * cos[:, None]
    img[mask] = (exposure * irradiance * vals).astype(np.float32)
    return img


def linear_to_srgb8(img: ArrayLike) -> NDArray[np.uint8]:
    """Encode linear values in [0, 1] (clipped) as 8-bit sRGB (IEC 61966-2-1).

    Examples
    --------
    >>> linear_to_srgb8([0.0, 0.0031308, 0.2159, 1.0, 2.0])
    array([  0,  10, 128, 255, 255], dtype=uint8)
    """
    x = np.clip(np.asarray(img, dtype=np.float64), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


def auto_exposure(img: ArrayLike, percentile: float = 99.0, mask: ArrayLike | None = None
                  ) -> float:
    """Exposure that maps the given percentile of the (masked) luminance-free max channel to 1.

    Examples
    --------
    >>> auto_exposure(np.full((2, 2, 3), 4.0))
    0.25
    """
    a = np.asarray(img, dtype=np.float64)
    m = a.max(axis=-1)
    if mask is not None:
        m = m[np.asarray(mask, dtype=bool)]
    m = m[np.isfinite(m) & (m > 0)]
    if m.size == 0:
        return 1.0
    p = float(np.percentile(m, percentile))
    return 1.0 / p if p > 0 else 1.0


def tonemap(img: ArrayLike, exposure: float | str = 1.0) -> NDArray[np.uint8]:
    """Linear image -> 8-bit sRGB: multiply by ``exposure`` (``"auto"``: :func:`auto_exposure`),
    clip to [0, 1], apply the sRGB transfer function.

    Examples
    --------
    >>> tonemap(np.array([[[0.5, 1.0, 4.0]]]), exposure=0.5)
    array([[[137, 188, 255]]], dtype=uint8)
    """
    a = np.asarray(img, dtype=np.float64)
    e = auto_exposure(a) if exposure == "auto" else float(exposure)
    return linear_to_srgb8(a * e)


def library_figure(
    library: Any,
    names: Sequence[str | int] | None = None,
    path: str | os.PathLike[str] | None = None,
    size: int = 96,
    dpi: int = 80,
    light_dir: ArrayLike | None = None,
    exposure: float | str = np.pi,
):
    """Figure of a library: univariate slices on a log scale and rendered spheres.

    Top: :math:`\\rho(\\theta_h, 0, 0)` (the nodes ``(i, 0, 0)``, green channel) of the chosen
    materials against :math:`\\theta_h` in degrees, log scale. Below: one sphere per material
    under a collocated light (or ``light_dir``), rendered from its table with nearest-cell
    lookup, all with the same ``exposure`` (default :math:`\\pi`: a white Lambertian surface
    facing the light is white; highlights clip as in a photograph) or ``"auto"`` (each sphere's
    99th percentile -> white).

    Parameters
    ----------
    library : :class:`uvbrdf.library.core.Library`
    names : materials (names or indices); default up to 8 spread over the library.
    path : where to save the figure (PNG/PDF by suffix, written atomically); None: do not save.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    if names is None:
        k = min(8, len(library))
        names = list(np.linspace(0, len(library) - 1, k).round().astype(int))
    idx = [library.index(n) for n in names]
    if not idx:
        raise UvbrdfError("library_figure: no materials to show")
    ncol = len(idx)
    fig = plt.figure(figsize=(max(6.0, 1.3 * ncol), 5.2), dpi=dpi)
    gs = fig.add_gridspec(2, ncol, height_ratios=[2.2, 1.0])
    ax = fig.add_subplot(gs[0, :])
    th = np.degrees(library.grid.theta_h_nodes())
    uni = library.univariate()
    cmap = plt.get_cmap("tab10")
    for j, i in enumerate(idx):
        y = uni[i, :, 1].astype(float)
        y = np.where(y > 0, y, np.nan)
        ax.semilogy(th, y, color=cmap(j % 10), lw=1.4, label=library.names[i])
    ax.set_xlabel(r"$\theta_h$ (deg), $\theta_d=\phi_d=0$")
    ax.set_ylabel(r"$\rho$ (1/sr, green)")
    ax.set_xlim(0, 90)
    top = np.nanmax(np.where(uni[idx, :, 1] > 0, uni[idx, :, 1], np.nan))
    if np.isfinite(top):
        ax.set_ylim(max(1e-4, top * 1e-7), top * 3.0)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, ncol=2, loc="upper right")
    src = library.provenance.get("library", "")
    ax.set_title(f"univariate slices: {src} library, grid {library.grid.shape}", fontsize=9)
    for j, i in enumerate(idx):
        a = fig.add_subplot(gs[1, j])
        img = render_sphere(library.brdf(i).eval, size=size, light_dir=light_dir)
        _, mask = sphere_normals(size)
        e = auto_exposure(img, 99.0, mask) if exposure == "auto" else float(exposure)
        a.imshow(tonemap(img, e))
        a.set_axis_off()
        a.set_title(library.names[i], fontsize=6, color=cmap(j % 10))
    fig.tight_layout()
    if path is not None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.stem}.tmp-{os.getpid()}{p.suffix}")
        try:
            fig.savefig(tmp, dpi=dpi)
            os.replace(tmp, p)
        finally:
            if tmp.exists():
                tmp.unlink()
    return fig
