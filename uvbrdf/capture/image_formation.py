r"""The image-formation model of a flash photo, written once (Hui et al. 2017, Sec. 4).

Photo :math:`q` sees the point :math:`\mathbf x_p` of a near-planar sample with linear intensity

.. math::
    I_p^q = \underbrace{\frac{E_q\, a_q(p)}{r_{pq}^2}}_{\text{irradiance factor}}\;
            \rho_p(\theta_h, \theta_d, \phi_d)\;\max(\mathbf n_p\cdot\mathbf l_p^q, 0),
    \qquad a_q(p) = \cos^k\alpha_{pq},

where :math:`E_q` (RGB) folds the flash power, exposure and gain, :math:`r_{pq}` is the
light-to-point distance, :math:`\alpha_{pq}` the angle between the flash's axis and the ray from
the flash to the point (the flash's angular falloff, exponent :math:`k`; 0 = isotropic),
:math:`\mathbf l, \mathbf v` the unit directions from the point to the light and to the camera and
:math:`\rho_p` the pixel's BRDF (the paper's "compensate the lighting variations" divides the
photos by the irradiance factor; Eq. 4's :math:`B(\mathbf n, \mathbf l, \mathbf v)` is this
formula per exemplar).  Points that face away from the light or the camera are black.

Everything that forms or inverts an image uses these functions: the simulator
(:mod:`uvbrdf.capture.simulate`, through :func:`uvbrdf.capture.shading.render_points`), the
aligned stack (:meth:`uvbrdf.capture.stack.AlignedStack.geometry`), shading
(:mod:`uvbrdf.capture.shading`), the light estimation of the alignment and the reconstruction's
re-rendering.  The compiled search kernel (:func:`uvbrdf.svbrdf.kernel.pixel_photo_data`,
:func:`uvbrdf.svbrdf.kernel.design_at`) keeps its own inlined copy for speed and is tested
against this module (``tests/test_image_formation.py``).

Functions
---------
* :func:`angular_falloff` -- :math:`\cos^k\alpha` from :math:`\cos\alpha`.
* :func:`flash_falloff` -- :math:`a_q(p)` from the light directions and the flash axes.
* :func:`light_view_geometry` -- unit light/view directions, distances and the irradiance factor
  :math:`E_q a_q(p) / r_{pq}^2` of points for every photo (a :class:`LightViewGeometry`).
* :func:`shaded_intensity` -- irradiance factor times BRDF times the clamped cosine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "LightViewGeometry",
    "angular_falloff",
    "difference_angle",
    "flash_falloff",
    "light_view_geometry",
    "shaded_intensity",
]

F32 = np.float32


@dataclass
class LightViewGeometry:
    r"""Per photo and point light/view geometry (what :func:`light_view_geometry` returns).

    All arrays are (Q, P..., ...) float32: unit light and view directions in the world frame
    (from the point), distances in metres, and the irradiance factor
    :math:`E_q a_q(p) / r_{pq}^2` (Q, P..., 3).

    Examples
    --------
    >>> g = light_view_geometry(np.zeros((1, 3)), [[0, 0, 0.5]], [[0, 0, 0.5]], [[1, 1, 1.0]])
    >>> g.light_dirs.shape, g.irradiance.shape
    ((1, 1, 3), (1, 1, 3))
    """

    light_dirs: NDArray[np.float32]
    view_dirs: NDArray[np.float32]
    light_dist: NDArray[np.float32]
    view_dist: NDArray[np.float32]
    irradiance: NDArray[np.float32]


def angular_falloff(cos_alpha: ArrayLike, falloff_exponent: float) -> NDArray:
    r"""The flash's angular falloff :math:`a = \cos^k\alpha` (Sec. 4's lighting variations).

    Parameters
    ----------
    cos_alpha : array_like
        Cosine of the angle between the flash's axis and the ray to the point (already clamped
        to [0, 1] by the caller).
    falloff_exponent : float
        k (0 = an isotropic flash: ones, exactly).

    Examples
    --------
    >>> angular_falloff(np.array([1.0, 0.5]), 2.0).tolist()
    [1.0, 0.25]
    >>> angular_falloff(np.array([0.5]), 0.0).tolist()
    [1.0]
    """
    c = np.asarray(cos_alpha)
    return c**falloff_exponent if falloff_exponent else np.ones_like(c)


def flash_falloff(light_dirs: ArrayLike, light_axes: ArrayLike,
                  falloff_exponent: float) -> NDArray:
    r""":math:`a_q(p) = \cos^k\alpha` from unit directions point -> light and the flash axes.

    :math:`\cos\alpha = -\mathbf l\cdot\mathbf a` (the ray from the flash to the point against
    the flash's unit axis :math:`\mathbf a`), clamped to [0, 1].

    Parameters
    ----------
    light_dirs : (..., 3)
        Unit directions from the points to the light.
    light_axes : (..., 3)
        Unit flash axes, broadcasting against ``light_dirs``.
    falloff_exponent : float

    Examples
    --------
    >>> l = np.array([[0.0, 0.6, 0.8]])
    >>> round(float(flash_falloff(l, [[0.0, 0.0, -1.0]], 2.0)[0]), 12)
    0.64
    """
    ldir = np.asarray(light_dirs)
    cos_a = np.clip(np.sum(-ldir * np.asarray(light_axes), axis=-1), 0.0, 1.0)
    return angular_falloff(cos_a, falloff_exponent)


def light_view_geometry(
    points: ArrayLike,
    camera_positions: ArrayLike,
    light_positions: ArrayLike,
    light_intensities: ArrayLike,
    light_axes: ArrayLike | None = None,
    falloff_exponent: float = 0.0,
) -> LightViewGeometry:
    r"""Light/view directions, distances and the irradiance factor :math:`E_q a_q(p)/r_{pq}^2`.

    Parameters
    ----------
    points : (P..., 3)
        World points (metres): the stack's plane points, or the simulator's true surface points.
    camera_positions, light_positions : (Q, 3)
        Camera centres and flash positions (metres, world frame).
    light_intensities : (Q, 3)
        :math:`E_q` per photo and channel.
    light_axes : (Q, 3), optional
        Unit flash axes, used as given (default straight down, -z).
    falloff_exponent : float
        k of the flash's :math:`\cos^k` falloff (0 = isotropic).

    Returns
    -------
    LightViewGeometry
        Arrays (Q, P..., ...) float32 (computed in float64).

    Examples
    --------
    >>> g = light_view_geometry(np.zeros((1, 1, 3)), [[0, 0, 0.5]], [[0, 0, 0.5]],
    ...                         [[1.0, 1.0, 1.0]])
    >>> float(g.light_dist[0, 0, 0]), float(g.irradiance[0, 0, 0, 0])
    (0.5, 4.0)
    """
    p = np.asarray(points, dtype=np.float64)
    cam = np.asarray(camera_positions, dtype=np.float64)
    lig = np.asarray(light_positions, dtype=np.float64)
    e = np.asarray(light_intensities, dtype=np.float64)
    if light_axes is None:
        axes = np.tile([0.0, 0.0, -1.0], (lig.shape[0], 1))
    else:
        axes = np.asarray(light_axes, dtype=np.float64)
    sel = (slice(None),) + (None,) * (p.ndim - 1)
    lvec = lig[sel] - p[None]
    vvec = cam[sel] - p[None]
    ld = np.linalg.norm(lvec, axis=-1)
    vd = np.linalg.norm(vvec, axis=-1)
    l_dir = lvec / ld[..., None]
    v_dir = vvec / vd[..., None]
    fall = flash_falloff(l_dir, axes[sel], falloff_exponent)
    irr = e[sel] * (fall / ld**2)[..., None]
    return LightViewGeometry(l_dir.astype(F32), v_dir.astype(F32), ld.astype(F32),
                             vd.astype(F32), irr.astype(F32))


def difference_angle(points: ArrayLike, camera_positions: ArrayLike,
                     light_positions: ArrayLike) -> NDArray[np.float64]:
    r"""The difference angle :math:`\theta_d` (radians) at each point for each camera / light
    pair, (Q, P...): half the angle between the directions to the light and to the camera
    (Rusinkiewicz 1998; Hui et al. 2017, Sec. 3: a collocated flash has :math:`\theta_d = 0`).
    It does not depend on the surface normal.

    Examples
    --------
    >>> td = difference_angle(np.zeros((1, 3)), [[0.0, 0, 1], [0, 0, 1]], [[0.0, 0, 1], [1, 0, 1]])
    >>> np.degrees(td).round(3).tolist()
    [[0.0], [22.5]]
    """
    g = light_view_geometry(points, camera_positions, light_positions,
                            np.ones((len(np.atleast_2d(camera_positions)), 3)))
    cos2 = np.sum(np.asarray(g.light_dirs, np.float64) * np.asarray(g.view_dirs, np.float64), -1)
    return 0.5 * np.arccos(np.clip(cos2, -1.0, 1.0))


def shaded_intensity(irradiance: ArrayLike, brdf: ArrayLike, cos_i: ArrayLike,
                     cos_o: ArrayLike) -> NDArray[np.float32]:
    r"""Intensity :math:`I = \frac{E a}{r^2}\,\rho\,\max(\mathbf n\cdot\mathbf l, 0)`, zero where
    the point faces away from the light or the camera (Sec. 4's forward model).

    Parameters
    ----------
    irradiance : (Q, P..., 3)
        The irradiance factor of :func:`light_view_geometry`.
    brdf : (Q, P..., 3)
        The BRDF value :math:`\rho` at each photo's light/view pair (1/sr).
    cos_i, cos_o : (Q, P...)
        :math:`\mathbf n\cdot\mathbf l` and :math:`\mathbf n\cdot\mathbf v`.

    Returns
    -------
    (Q, P..., 3) float32

    Examples
    --------
    >>> shaded_intensity(np.full((1, 1, 3), 2.0), np.full((1, 1, 3), 0.5), np.array([[0.8]]),
    ...                  np.array([[0.8]]))[0, 0].tolist()
    [0.800000011920929, 0.800000011920929, 0.800000011920929]
    >>> float(shaded_intensity(np.ones((1, 1, 3)), np.ones((1, 1, 3)), np.array([[0.5]]),
    ...                        np.array([[-0.1]]))[0, 0, 0])
    0.0
    """
    ci = np.asarray(cos_i, dtype=F32)
    co = np.asarray(cos_o, dtype=F32)
    front = (ci > 0) & (co > 0)
    out = np.asarray(irradiance, dtype=F32) * np.asarray(brdf) \
        * np.where(front, ci, F32(0))[..., None]
    return out.astype(F32, copy=False)
