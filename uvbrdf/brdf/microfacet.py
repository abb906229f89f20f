r"""The microfacet normal distributions and shadowing terms, written once.

A microfacet BRDF (Cook & Torrance 1982; Walter et al. 2007, "Microfacet models for refraction
through rough surfaces", Eq. 20) is :math:`F\,D\,G/(4\cos\theta_i\cos\theta_o)`.  Every model of
the project takes its :math:`D` and :math:`G_1` from here:

* :func:`ggx_ndf` -- GGX / Trowbridge-Reitz (Walter et al. 2007, Eq. 33),
  :math:`D = \alpha^2 / (\pi\cos^4\theta_h\,(\alpha^2 + \tan^2\theta_h)^2)`;
* :func:`ggx_smith_g1` -- its Smith shadowing (Walter Eq. 34),
  :math:`G_1 = 2 / (1 + \sqrt{1 + \alpha^2\tan^2\theta})`;
* :func:`beckmann_ndf` -- Beckmann (Cook & Torrance 1982, Eq. 10 with the :math:`1/\pi` of
  Walter Eq. 25), :math:`D = e^{-\tan^2\theta_h/m^2} / (\pi m^2\cos^4\theta_h)`;
* :func:`beckmann_smith_g1` -- Walter's rational approximation of its Smith shadowing (Eq. 27);
* :func:`tan2_from_cos` -- :math:`\tan^2\theta` from :math:`\cos\theta` (guarded at 0).

Used by :mod:`uvbrdf.brdf.models`, :mod:`uvbrdf.library.synthetic`, :mod:`uvbrdf.apply.pbr` and
:mod:`uvbrdf.svbrdf.baseline`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["tan2_from_cos", "ggx_ndf", "ggx_smith_g1", "beckmann_ndf", "beckmann_smith_g1"]

Array = NDArray[np.float64]


def tan2_from_cos(cos_t: ArrayLike) -> Array:
    r""":math:`\tan^2\theta = (1 - \cos^2\theta)/\cos^2\theta`, with :math:`\cos^2` floored at
    1e-300 (a direction in the plane has a huge, finite tangent).

    Examples
    --------
    >>> round(float(tan2_from_cos(np.cos(np.pi / 4))), 12)
    1.0
    """
    c2 = np.maximum(np.asarray(cos_t, np.float64) ** 2, 1e-300)
    return (1.0 - c2) / c2


def ggx_ndf(cos_h: ArrayLike, alpha: ArrayLike, tan2_h: ArrayLike | None = None) -> Array:
    r"""GGX normal distribution (Walter et al. 2007, Eq. 33).

    .. math:: D(\theta_h) = \frac{\alpha^2}{\pi\cos^4\theta_h(\alpha^2 + \tan^2\theta_h)^2}

    Parameters
    ----------
    cos_h : array_like
        Cosine of the half-vector's angle to the normal.
    alpha : array_like
        GGX width (broadcasts against ``cos_h``).
    tan2_h : array_like, optional
        :math:`\tan^2\theta_h` when the caller has it (else :func:`tan2_from_cos`).

    Examples
    --------
    >>> round(float(ggx_ndf(1.0, 0.5)), 6)    # 1 / (pi alpha^2) at the peak
    1.27324
    """
    c = np.asarray(cos_h, np.float64)
    a2 = np.asarray(alpha, np.float64) ** 2
    t2 = tan2_from_cos(c) if tan2_h is None else np.asarray(tan2_h, np.float64)
    return a2 / (np.pi * c**4 * (a2 + t2) ** 2)


def ggx_smith_g1(cos_t: ArrayLike, alpha: ArrayLike) -> Array:
    r"""Smith shadowing of GGX for one direction (Walter et al. 2007, Eq. 34).

    .. math:: G_1(\theta) = \frac{2}{1 + \sqrt{1 + \alpha^2\tan^2\theta}}

    Examples
    --------
    >>> float(ggx_smith_g1(1.0, 0.3))
    1.0
    """
    c2 = np.maximum(np.asarray(cos_t, np.float64) ** 2, 1e-300)
    a2 = np.asarray(alpha, np.float64) ** 2
    return 2.0 / (1.0 + np.sqrt(1.0 + a2 * (1.0 - c2) / c2))


def beckmann_ndf(cos_h: ArrayLike, m: ArrayLike, tan2_h: ArrayLike | None = None) -> Array:
    r"""Beckmann normal distribution (Cook & Torrance 1982; Walter et al. 2007, Eq. 25).

    .. math:: D(\theta_h) = \frac{e^{-\tan^2\theta_h/m^2}}{\pi m^2\cos^4\theta_h}

    Parameters
    ----------
    cos_h : array_like
    m : array_like
        RMS slope (Walter's :math:`\alpha_b`).
    tan2_h : array_like, optional
        :math:`\tan^2\theta_h` when the caller has it.

    Examples
    --------
    >>> round(float(beckmann_ndf(1.0, 0.5)), 6)    # 1 / (pi m^2)
    1.27324
    """
    c = np.asarray(cos_h, np.float64)
    m2 = np.asarray(m, np.float64) ** 2
    t2 = tan2_from_cos(c) if tan2_h is None else np.asarray(tan2_h, np.float64)
    return np.exp(-t2 / m2) / (np.pi * m2 * c**4)


def beckmann_smith_g1(cos_t: ArrayLike, m: ArrayLike) -> Array:
    r"""Walter's rational approximation of Beckmann's Smith shadowing (Walter et al. 2007,
    Eq. 27): with :math:`a = \cos\theta/(m\sin\theta)`,
    :math:`G_1 = (3.535a + 2.181a^2)/(1 + 2.276a + 2.577a^2)` for :math:`a < 1.6`, else 1.

    Examples
    --------
    >>> float(beckmann_smith_g1(0.99, 0.2))
    1.0
    """
    c = np.clip(np.asarray(cos_t, np.float64), 1e-12, 1.0)
    x = c / (np.asarray(m, np.float64) * np.sqrt(1.0 - c * c) + 1e-300)
    r = (3.535 * x + 2.181 * x * x) / (1.0 + 2.276 * x + 2.577 * x * x)
    return np.where(x < 1.6, r, 1.0)
