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
(:mod:`uvbrdf.capture.simulator.simulate`, through :func:`uvbrdf.capture.shading.render_points`),
the aligned stack (:meth:`uvbrdf.capture.stack.AlignedStack.geometry`), shading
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
* :func:`render_point_light` -- one photo of points with normals and a BRDF (a callable of the
  world-frame light and view directions): the two functions above in float64, for every
  re-rendering outside the compiled kernel (the baseline, the few-photo suite's truth, the
  glTF maps).
* :class:`ValidityThresholds`, :data:`VALIDITY` and :func:`valid_mask` -- which observed pixels
  count: neither saturated (any channel at or above ``saturation``) nor too dark (mean of RGB
  below ``dark_threshold``), the one definition the alignment, the streamed alignment, the
  light estimation and the simulators use.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, DTypeLike, NDArray

__all__ = [
    "LightViewGeometry",
    "VALIDITY",
    "ValidityThresholds",
    "angular_falloff",
    "difference_angle",
    "flash_falloff",
    "light_view_geometry",
    "render_point_light",
    "saturated_mask",
    "shaded_intensity",
    "valid_mask",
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
    dtype: DTypeLike = F32,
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
    dtype : dtype
        Of the returned arrays (computed in float64; float32 by default).

    Returns
    -------
    LightViewGeometry
        Arrays (Q, P..., ...) of ``dtype``.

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
    return LightViewGeometry(l_dir.astype(dtype), v_dir.astype(dtype), ld.astype(dtype),
                             vd.astype(dtype), irr.astype(dtype))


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
                     cos_o: ArrayLike, dtype: DTypeLike = F32) -> NDArray[np.float32]:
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
    dtype : dtype
        Of the arithmetic (float32 by default; the result is float32).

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
    t = np.dtype(dtype).type
    ci = np.asarray(cos_i, dtype=t)
    co = np.asarray(cos_o, dtype=t)
    front = (ci > 0) & (co > 0)
    out = np.asarray(irradiance, dtype=t) * np.asarray(brdf) \
        * np.where(front, ci, t(0))[..., None]
    return out.astype(F32, copy=False)


def render_point_light(
    points: ArrayLike,
    normals: ArrayLike,
    camera_position: ArrayLike,
    light_position: ArrayLike,
    brdf: Callable[[NDArray[np.float64], NDArray[np.float64]], ArrayLike],
    light_intensity: ArrayLike = 1.0,
    light_axis: ArrayLike | None = None,
    falloff_exponent: float = 0.0,
) -> NDArray[np.float32]:
    r"""One photo :math:`I = \frac{E a}{r^2}\,\rho(\mathbf l, \mathbf v)\,
    \max(\mathbf n\cdot\mathbf l, 0)` of points with normals (Sec. 4's forward model), in
    float64: :func:`light_view_geometry` and :func:`shaded_intensity` for one camera and light.

    Parameters
    ----------
    points, normals : (P..., 3)
        World points (metres) and unit normals (broadcasting against the points).
    camera_position, light_position : (3,)
    brdf : callable
        ``brdf(light_dirs, view_dirs)`` -> (P..., 3) BRDF values (1/sr) for the unit world-frame
        directions from the points (P..., 3).
    light_intensity : float or (3,)
        :math:`E` per channel.
    light_axis : (3,), optional
        The flash's axis for the :math:`\cos^k` falloff (default straight down).
    falloff_exponent : float

    Returns
    -------
    (P..., 3) float32

    Examples
    --------
    >>> lambert = lambda ld, vd: np.full(ld.shape, 0.5 / np.pi)
    >>> img = render_point_light(np.zeros((1, 1, 3)), [0, 0, 1.0], [0, 0, 0.5], [0, 0, 0.5],
    ...                          lambert)
    >>> round(float(img[0, 0, 0]), 6)                     # E rho cos / r^2 = 0.5/pi * 4
    0.63662
    """
    p = np.asarray(points, np.float64)
    e = np.broadcast_to(np.asarray(light_intensity, np.float64), (3,))
    axes = None if light_axis is None else np.asarray(light_axis, np.float64).reshape(1, 3)
    g = light_view_geometry(p, np.asarray(camera_position, np.float64).reshape(1, 3),
                            np.asarray(light_position, np.float64).reshape(1, 3), e[None], axes,
                            falloff_exponent, dtype=np.float64)
    ld, vd = g.light_dirs[0], g.view_dirs[0]
    n = np.asarray(normals, np.float64)
    return shaded_intensity(g.irradiance[0], brdf(ld, vd), np.sum(n * ld, -1),
                            np.sum(n * vd, -1), dtype=np.float64)


@dataclass(frozen=True)
class ValidityThresholds:
    """Which observed pixels count (:func:`valid_mask`).

    ``saturation``: linear value (white level 1) at or above which a channel is clipped (a
    margin below 1 for the demosaicing and JPEG ringing next to clipped pixels);
    ``dark_threshold``: mean of RGB below which a pixel is too dark (shadow or noise floor; read
    noise at base ISO is a few electrons of a ~10^4-electron full well, and dark materials above
    it stay).

    Examples
    --------
    >>> VALIDITY.saturation, VALIDITY.dark_threshold
    (0.98, 0.0005)
    """

    saturation: float = 0.98
    dark_threshold: float = 5e-4


#: The project's thresholds (every ``saturation`` / ``dark_threshold`` default comes from it).
VALIDITY = ValidityThresholds()


def saturated_mask(intensities: ArrayLike, saturation: float = VALIDITY.saturation
                   ) -> NDArray[np.bool_]:
    """(..., 3) -> (...): any channel at or above ``saturation``.

    Examples
    --------
    >>> saturated_mask(np.array([[0.5, 0.99, 0.1]])).tolist()
    [True]
    """
    return np.any(np.asarray(intensities) >= saturation, axis=-1)


def valid_mask(intensities: ArrayLike, saturation: float = VALIDITY.saturation,
               dark_threshold: float = VALIDITY.dark_threshold,
               saturated: ArrayLike | None = None) -> NDArray[np.bool_]:
    """(..., 3) -> (...): neither saturated nor too dark (:class:`ValidityThresholds`).

    Parameters
    ----------
    intensities : (..., 3)
        Linear values (white level 1).
    saturation, dark_threshold : float
    saturated : (...) bool, optional
        The clipped pixels when the caller knows them otherwise (e.g. from the source photo
        before resampling, or from the 8-bit codes); then ``saturation`` is not used.

    Examples
    --------
    >>> valid_mask(np.array([[0.5, 0.5, 0.5], [0.99, 0.2, 0.2], [1e-4, 1e-4, 1e-4]])).tolist()
    [True, False, False]
    """
    im = np.asarray(intensities)
    sat = saturated_mask(im, saturation) if saturated is None else np.asarray(saturated, bool)
    return ~sat & (im.mean(axis=-1) >= dark_threshold)
