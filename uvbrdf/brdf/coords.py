r"""Rusinkiewicz half/difference coordinates of an isotropic BRDF.

Implements the change of variables of Rusinkiewicz (1998), "A new change of variables for
efficient BRDF representation", used throughout Hui et al. (ICCV 2017), Sec. 3 and Fig. 2.
Given unit light :math:`\omega_i` and view :math:`\omega_o` directions in the local shading frame
(:math:`z` = surface normal),

.. math::
    \mathbf h = \frac{\omega_i + \omega_o}{\lVert\omega_i + \omega_o\rVert},\qquad
    \mathbf d = R_y(-\theta_h)\, R_z(-\phi_h)\, \omega_i ,

where :math:`(\theta_h, \phi_h)` are the polar angles of :math:`\mathbf h` and
:math:`(\theta_d, \phi_d)` those of :math:`\mathbf d`. An isotropic BRDF depends on
:math:`(\theta_h, \theta_d, \phi_d)` only; a reciprocal one also satisfies
:math:`\rho(\phi_d) = \rho(\phi_d + \pi)`, so :math:`\phi_d` can be folded into :math:`[0, \pi)`.

A collocated light and camera (:math:`\omega_i = \omega_o`) gives :math:`\theta_d = \phi_d = 0`:
the *univariate* slice :math:`\rho(\theta_h, 0, 0)` of the paper.

All functions are vectorised over any leading shape; vectors have a trailing axis of 3.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "normalize",
    "dirs_to_half_diff",
    "half_diff_to_dirs",
    "fold_phi_d",
    "local_frame",
    "to_local",
    "spherical_to_vector",
]


def normalize(v: ArrayLike, axis: int = -1) -> NDArray[np.float64]:
    """Scale vectors to unit length along ``axis`` (zero vectors stay zero).

    Examples
    --------
    >>> normalize([3.0, 0.0, 4.0])
    array([0.6, 0. , 0.8])
    """
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def spherical_to_vector(theta: ArrayLike, phi: ArrayLike) -> NDArray[np.float64]:
    """Unit vector with polar angle ``theta`` from +z and azimuth ``phi`` from +x.

    Examples
    --------
    >>> np.round(spherical_to_vector(np.pi / 2, 0.0), 12)
    array([1., 0., 0.])
    """
    theta, phi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(phi, float))
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def _polar(v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Polar angle (accurate near 0, via atan2) and azimuth of vectors."""
    rxy = np.hypot(v[..., 0], v[..., 1])
    return np.arctan2(rxy, v[..., 2]), np.arctan2(v[..., 1], v[..., 0])


def dirs_to_half_diff(
    wi: ArrayLike, wo: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    r"""Light/view directions to half/difference angles (Rusinkiewicz 1998, Sec. 3).

    Parameters
    ----------
    wi, wo : array_like, shape (..., 3)
        Unit light and view directions in the local frame (z = normal).

    Returns
    -------
    theta_h, phi_h, theta_d, phi_d : ndarray, shape (...)
        ``theta_h`` in [0, pi], ``theta_d`` in [0, pi/2], azimuths in (-pi, pi].
        ``theta_d`` is computed as :math:`\operatorname{atan2}(\lVert\omega_i-\omega_o\rVert,
        \lVert\omega_i+\omega_o\rVert)`, so it is exactly 0 when ``wi == wo``; ``phi_d`` is
        then 0 by convention (it is undefined), and so is ``phi_h`` when ``theta_h == 0``.

    Examples
    --------
    >>> w = np.array([0.0, 0.6, 0.8])
    >>> th, ph, td, pd = dirs_to_half_diff(w, w)   # collocated: the univariate slice
    >>> float(td), float(pd), round(float(np.degrees(th)), 6)
    (0.0, 0.0, 36.869898)
    """
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    wi, wo = np.broadcast_arrays(wi, wo)
    s = wi + wo
    h = normalize(s)
    theta_h, phi_h = _polar(h)
    phi_h = np.where(theta_h == 0.0, 0.0, phi_h)
    theta_d = np.arctan2(np.linalg.norm(wi - wo, axis=-1), np.linalg.norm(s, axis=-1))
    # d = R_y(-theta_h) R_z(-phi_h) wi
    c, s_ = np.cos(-phi_h), np.sin(-phi_h)
    x = c * wi[..., 0] - s_ * wi[..., 1]
    y = s_ * wi[..., 0] + c * wi[..., 1]
    z = wi[..., 2]
    ct, st = np.cos(-theta_h), np.sin(-theta_h)
    dx = ct * x + st * z
    dz = -st * x + ct * z
    phi_d = np.arctan2(y, dx)
    del dz
    phi_d = np.where(theta_d == 0.0, 0.0, phi_d)
    return theta_h, phi_h, theta_d, phi_d


def half_diff_to_dirs(
    theta_h: ArrayLike,
    theta_d: ArrayLike,
    phi_d: ArrayLike,
    phi_h: ArrayLike = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Half/difference angles to light and view directions (inverse of :func:`dirs_to_half_diff`).

    :math:`\omega_i = R_z(\phi_h) R_y(\theta_h)\, \mathbf d` and
    :math:`\omega_o = 2(\omega_i\cdot\mathbf h)\mathbf h - \omega_i`.

    Returns
    -------
    wi, wo : ndarray, shape (..., 3)
        Unit vectors; directions below the horizon (z < 0) are returned as they are, for the
        caller to mask.

    Examples
    --------
    >>> wi, wo = half_diff_to_dirs(0.3, 0.0, 0.0)
    >>> bool(np.allclose(wi, wo))
    True
    """
    theta_h, theta_d, phi_d, phi_h = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (theta_h, theta_d, phi_d, phi_h))
    )
    d = spherical_to_vector(theta_d, phi_d)
    ct, st = np.cos(theta_h), np.sin(theta_h)
    x = ct * d[..., 0] + st * d[..., 2]
    z = -st * d[..., 0] + ct * d[..., 2]
    y = d[..., 1]
    cp, sp = np.cos(phi_h), np.sin(phi_h)
    wi = np.stack([cp * x - sp * y, sp * x + cp * y, z], axis=-1)
    h = spherical_to_vector(theta_h, phi_h)
    wo = 2.0 * np.sum(wi * h, axis=-1, keepdims=True) * h - wi
    return wi, wo


def fold_phi_d(phi_d: ArrayLike) -> NDArray[np.float64]:
    r"""Fold :math:`\phi_d` into :math:`[0, \pi)` using :math:`\rho(\phi_d)=\rho(\phi_d+\pi)`.

    This is the reciprocity/isotropy folding used by the MERL layout.

    Examples
    --------
    >>> fold_phi_d([-np.pi / 2, 3 * np.pi / 2, 0.25])
    array([1.57079633, 1.57079633, 0.25      ])
    """
    return np.mod(np.asarray(phi_d, dtype=np.float64), np.pi)


def local_frame(n: ArrayLike) -> NDArray[np.float64]:
    """Orthonormal frame (t, b, n) as rows, for normals ``n`` of shape (..., 3).

    The tangent is built with the branchless construction of Duff et al. (2017), "Building an
    orthonormal basis, revisited", JCGT 6(1). Isotropic BRDFs do not depend on its choice.

    Examples
    --------
    >>> np.round(local_frame([0.0, 0.0, 1.0]), 12) + 0.0
    array([[1., 0., 0.],
           [0., 1., 0.],
           [0., 0., 1.]])
    """
    n = normalize(n)
    sign = np.where(n[..., 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + n[..., 2])
    b = n[..., 0] * n[..., 1] * a
    t = np.stack([1.0 + sign * n[..., 0] ** 2 * a, sign * b, -sign * n[..., 0]], axis=-1)
    bt = np.stack([b, sign + n[..., 1] ** 2 * a, -n[..., 1]], axis=-1)
    return np.stack([t, bt, n], axis=-2)


def to_local(v: ArrayLike, n: ArrayLike) -> NDArray[np.float64]:
    """Express world vectors ``v`` in the local shading frame of normals ``n`` (z = n).

    Examples
    --------
    >>> np.round(to_local([0.0, 0.0, 1.0], [0.0, 0.0, 1.0]), 12)
    array([0., 0., 1.])
    """
    frame = local_frame(n)
    v = np.asarray(v, dtype=np.float64)
    return np.einsum("...ij,...j->...i", frame, v)
