r"""Render BRDFs as spheres.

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

Tone mapping and sRGB are :mod:`uvbrdf.common.colour`'s (:func:`~uvbrdf.common.colour.tonemap`
and :func:`~uvbrdf.common.colour.linear_to_srgb8`, imported from there only); the figure
of a whole library is :func:`uvbrdf.library.figure.library_figure`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.coords import normalize, to_local
from uvbrdf.common.moved import moved_names
from uvbrdf.errors import UvbrdfError

__all__ = ["sphere_normals", "render_sphere"]

#: names this module used to re-export from uvbrdf.common.colour (``auto_exposure``: the former
#: name of ``percentile_exposure``): a DeprecationWarning on first use; they go in the next release
__getattr__ = moved_names(__name__, {
    "linear_to_srgb8": "uvbrdf.common.colour.linear_to_srgb8",
    "tonemap": "uvbrdf.common.colour.tonemap",
    "auto_exposure": "uvbrdf.common.colour.percentile_exposure",
})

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
