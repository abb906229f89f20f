r"""Error measures, once for the package: relative errors of BRDFs and images, angles of normals.

* :func:`relative_error` -- :math:`\lVert\hat x - x\rVert / \lVert x\rVert` over chosen axes, the
  BRDF error of Hui et al. (2017), Sec. 3.2 / Fig. 3, and of the per-pixel BRDFs of Sec. 4.
* :func:`brdf_error_terms` -- the squared numerator and denominator of that error in the three
  norms of :data:`BRDF_METRICS` (plain, cosine-weighted, log), summed so that tables can be
  streamed tile by tile (:mod:`uvbrdf.sampling.loo`).
* :func:`relative_rmse` -- :math:`\sqrt{\sum(\hat I - I)^2 / \sum I^2}` of images over their
  valid pixels: the re-rendering error of held-out photos (Sec. 4, Fig. 5).
* :func:`heldout_scaled_error` -- the relative RMSE of a re-rendered photo after one global
  scale, clipped pixels as lower bounds: the held-out error of uncalibrated few-photo captures.
* :func:`angular_error` -- the angle between unit vectors (normal errors, in radians).

Capture-specific errors (camera poses, registration) stay with the alignment
(:func:`uvbrdf.capture.alignment.align.pose_errors`,
:func:`uvbrdf.capture.alignment.align.alignment_errors`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.common.colour import linear_to_srgb
from uvbrdf.errors import UvbrdfError

__all__ = ["BRDF_METRICS", "relative_error", "brdf_error_terms", "relative_rmse",
           "tonemapped_rmse", "angular_error", "heldout_scaled_error"]

#: The BRDF error norms of the leave-one-out study (Fig. 3): the plain table, the table weighted
#: by :math:`\cos\theta_i\cos\theta_o` (Ngan et al. 2005's fitting weight) and
#: :math:`\log(1 + \rho\cos\theta_i\cos\theta_o)` (the log error of Hui et al. 2017).
BRDF_METRICS: tuple[str, ...] = ("plain", "cosine", "log")


def relative_error(estimate: ArrayLike, truth: ArrayLike, axis: int | tuple[int, ...] | None = None
                   ) -> NDArray[np.float64] | float:
    r"""Relative error :math:`\lVert\hat x - x\rVert_2 / \lVert x\rVert_2` over ``axis``.

    Parameters
    ----------
    estimate, truth : array_like, broadcastable
    axis : int or tuple of int, optional
        Axes the norms run over (default: all, a float is returned).

    Returns
    -------
    float or ndarray (NaN where the truth is all zero).

    Examples
    --------
    >>> round(relative_error([1.0, 2.0], [1.0, 1.0]), 6)
    0.707107
    >>> relative_error([[0.0, 0.0], [2.0, 2.0]], [[0.0, 0.0], [1.0, 1.0]], axis=1).tolist()
    [nan, 1.0]
    """
    e = np.asarray(estimate, dtype=np.float64)
    t = np.asarray(truth, dtype=np.float64)
    num = np.sqrt(np.sum((e - t) ** 2, axis=axis))
    den = np.sqrt(np.sum(np.broadcast_to(t, np.broadcast_shapes(e.shape, t.shape)) ** 2,
                         axis=axis))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    return float(out) if np.ndim(out) == 0 else out


def brdf_error_terms(estimate: ArrayLike, truth: ArrayLike, cos_weight: ArrayLike,
                     metrics: tuple[str, ...] = BRDF_METRICS
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Squared error and squared truth, summed over bins and channels, in each BRDF norm.

    For the norm :math:`W` (identity, :math:`\kappa = \cos\theta_i\cos\theta_o` or
    :math:`\rho \mapsto \log(1+\kappa\rho)`), returns :math:`\sum (W\hat\rho - W\rho)^2` and
    :math:`\sum (W\rho)^2`; the relative error is the square root of their ratio once every tile
    of bins has been added (Fig. 3 of Hui et al. 2017).

    Parameters
    ----------
    estimate, truth : array_like, (B, n_bins, 3)
        Non-negative tables on the same bins.
    cos_weight : array_like, (n_bins,)
        :math:`\cos\theta_i\cos\theta_o` of each bin.
    metrics : tuple of str
        From :data:`BRDF_METRICS`.

    Returns
    -------
    num, den : ndarray, (B, len(metrics))

    Examples
    --------
    >>> t = np.ones((1, 4, 3)); w = np.full(4, 0.5)
    >>> num, den = brdf_error_terms(2 * t, t, w)
    >>> np.sqrt(num / den).round(6).tolist()
    [[1.0, 1.0, 0.709511]]
    """
    est = np.asarray(estimate, dtype=np.float64)
    tru = np.asarray(truth, dtype=np.float64)
    cw = np.asarray(cos_weight, dtype=np.float64)
    num = np.zeros((est.shape[0], len(metrics)))
    den = np.zeros((est.shape[0], len(metrics)))
    for k, mname in enumerate(metrics):
        if mname == "plain":
            a, b = est, tru
        elif mname == "cosine":
            a, b = est * cw[:, None], tru * cw[:, None]
        elif mname == "log":
            a, b = np.log1p(est * cw[:, None]), np.log1p(tru * cw[:, None])
        else:
            raise UvbrdfError(f"unknown metric {mname!r}; use one of {BRDF_METRICS}")
        num[:, k] += ((a - b) ** 2).sum(axis=(-2, -1))
        den[:, k] += (b**2).sum(axis=(-2, -1))
    return num, den


def relative_rmse(pred: ArrayLike, obs: ArrayLike, valid: ArrayLike | None = None) -> float:
    r"""Relative RMSE :math:`\sqrt{\sum (\hat I-I)^2 / \sum I^2}` over valid pixels (and channels).

    Parameters
    ----------
    pred, obs : array_like, (..., 3) or any shape
        Predicted and observed linear intensities; non-finite values are left out.
    valid : array_like of bool, optional
        Same shape as ``obs``, or without its last (channel) axis.

    Returns
    -------
    float (NaN when nothing observed is non-zero).

    Examples
    --------
    >>> round(relative_rmse(np.array([1.1, 2.0]), np.array([1.0, 2.0])), 6)
    0.044721
    """
    pred = np.asarray(pred, np.float64)
    obs = np.asarray(obs, np.float64)
    m = np.isfinite(obs) & np.isfinite(pred)
    if valid is not None:
        v = np.asarray(valid, bool)
        m &= v[..., None] if v.ndim == obs.ndim - 1 else v
    den = float(np.sum(np.where(m, obs, 0) ** 2))
    if den <= 0:
        return float("nan")
    return float(np.sqrt(np.sum(np.where(m, pred - obs, 0) ** 2) / den))


def angular_error(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Angle (radians) between unit vectors ``a`` and ``b`` (..., 3), accurate near 0.

    ``atan2(|a x b|, a . b)`` rather than ``acos(a . b)``, which loses half the digits near 0.

    Examples
    --------
    >>> round(float(np.degrees(angular_error([0, 0, 1.0], [0, np.sin(0.01), np.cos(0.01)]))), 6)
    0.572958
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def tonemapped_rmse(pred: ArrayLike, obs: ArrayLike, percentile: float = 99.5) -> float:
    """Relative RMSE of two linear images after the display transform a viewer sees.

    Both images are scaled by the same exposure (the ``percentile`` of ``obs`` maps to white),
    clipped to [0, 1] and encoded with the sRGB curve (IEC 61966-2-1); the error is
    ``||s(pred) - s(obs)|| / ||s(obs)||``. Unlike the linear RMSE it weighs a pixel by how it
    looks, so a highlight that moved by a pixel counts as a few bright pixels, not as the
    image's whole energy.

    Examples
    --------
    >>> obs = np.linspace(0.01, 1.0, 48).reshape(4, 4, 3)
    >>> tonemapped_rmse(obs, obs)
    0.0
    >>> 0 < tonemapped_rmse(0.9 * obs, obs) < 0.1        # 10 % darker: ~4 % after the tone curve
    True
    """
    o = np.asarray(obs, dtype=np.float64)
    p = np.asarray(pred, dtype=np.float64)
    if o.shape != p.shape:
        raise UvbrdfError(f"tonemapped_rmse: shapes differ, {p.shape} vs {o.shape}")
    top = float(np.percentile(o, percentile))
    if not top > 0:
        raise UvbrdfError("tonemapped_rmse: the reference image is black")

    def srgb(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(linear_to_srgb(np.clip(x / top, 0.0, 1.0)), np.float64)

    so = srgb(o)
    return float(np.linalg.norm(srgb(p) - so)) / max(float(np.linalg.norm(so)), 1e-300)


def heldout_scaled_error(pred: ArrayLike, obs: ArrayLike, valid: ArrayLike,
                         clipped: ArrayLike | None = None) -> tuple[float, float, float]:
    r"""Relative RMSE of a re-rendered photo after one global scale, clipped pixels as bounds.

    The scale :math:`s = \langle \hat I, I\rangle / \langle\hat I, \hat I\rangle` is fitted
    over the valid pixels (the flash power of an uncalibrated capture is unknown); the error
    :math:`\sqrt{\sum r^2 / \sum I^2}` counts valid pixels and, for clipped ones, only a
    prediction below the clipped value (:math:`r = \max(0, I - s\hat I)`).  A prediction of
    zero scores exactly 1.  Returns ``(error, sum r^2, sum I^2)``.

    Examples
    --------
    >>> e, _, _ = heldout_scaled_error(2 * np.ones((2, 2, 3)), np.ones((2, 2, 3)),
    ...                                np.ones((2, 2), bool))
    >>> round(e, 6)
    0.0
    >>> heldout_scaled_error(np.zeros((2, 2, 3)), np.ones((2, 2, 3)), np.ones((2, 2), bool))[0]
    1.0
    """
    p = np.asarray(pred, np.float64)
    y = np.nan_to_num(np.asarray(obs, np.float64))
    v = np.asarray(valid, bool)[..., None] & np.isfinite(p)
    c = np.zeros_like(v) if clipped is None else (np.asarray(clipped, bool)[..., None] & ~v)
    p = np.where(np.isfinite(p), p, 0.0)
    pp = float(np.sum(np.where(v, p * p, 0)))
    s = float(np.sum(np.where(v, p * y, 0))) / pp if pp > 0 else 1.0
    r2 = np.where(v, (s * p - y) ** 2, 0) + np.where(c, np.maximum(0, y - s * p) ** 2, 0)
    e2 = np.where(v | c, y**2, 0)
    num, den = float(r2.sum()), float(e2.sum())
    return (float(np.sqrt(num / den)) if den > 0 else float("nan")), num, den
