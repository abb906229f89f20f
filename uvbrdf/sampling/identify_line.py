r"""The paper's two-step estimator of an analytic BRDF from univariate samples (Sec. 3.1, Eq. 2).

First the floor from the limit :math:`a = \lim_{\theta_h\to\pi/2} \rho/g_0`, extrapolated from
the samples near :math:`\pi/2` (footnote 1, :func:`floor_limit`); then the *linearisation* of
Eq. (2), a straight line in :math:`\tan^2\theta_h` (Cook-Torrance, Ward) or in
:math:`\log\cos\theta_h` (Blinn-Phong, Ashikhmin-Shirley) whose slope and intercept give the
lobe width and coefficient (:func:`linearize`, :func:`line_fit`). The slices are those of
:mod:`uvbrdf.sampling.identify_slices`; :func:`uvbrdf.sampling.identify.fit_univariate` starts its
non-linear refinement from these fits.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from uvbrdf.sampling.identify_slices import (
    TINY,
    Array,
    Slice,
    check_channels,
    check_theta_d,
    make_slice,
)

__all__ = ["floor_limit", "linearize", "line_fit", "slice_floor_limit", "slice_line_fit"]


# --------------------------------------------------------------------------------------------
# the paper's steps: floor from the limit, the straight line of Eq. (2)
# --------------------------------------------------------------------------------------------
def slice_floor_limit(sl: Slice, th: Array, y: Array, cd: float,
                 tail: float) -> tuple[Array, Array]:
    """Extrapolate a = lim rho/g0 at theta_h -> pi/2 from the tail samples.

    Returns the floor (B,) (NaN where no sample reaches ``tail``) and the relative RMS scatter
    of the tail about its straight line (B,) (NaN with fewer than 4 tail samples), a noise
    estimate.
    """
    ch = np.cos(th)
    z = y / sl.g0(ch, cd)
    mask = th >= tail
    cnt = mask.sum(axis=1)
    u = ch**2
    w = mask.astype(float)
    sw = w.sum(1)
    su = (w * u).sum(1)
    sz = (w * z).sum(1)
    suu = (w * u * u).sum(1)
    suz = (w * u * z).sum(1)
    det = sw * suu - su**2
    with np.errstate(divide="ignore", invalid="ignore"):
        a_line = (suu * sz - su * suz) / det
        beta = (sw * suz - su * sz) / det
        a_mean = sz / sw
    wide = (np.max(np.where(mask, u, -np.inf), axis=1)
            - np.min(np.where(mask, u, np.inf), axis=1)) > 1e-6
    use_line = (cnt >= 3) & wide & np.isfinite(a_line)
    a = np.where(use_line, a_line, a_mean)
    with np.errstate(divide="ignore", invalid="ignore"):
        fit = np.where(use_line[:, None], a_line[:, None] + beta[:, None] * u, a_mean[:, None])
        rel = np.where(mask, (z - fit) / np.maximum(np.abs(fit), TINY), 0.0)
        sig = np.sqrt(np.sum(rel**2, axis=1) / np.maximum(cnt - 2, 1))
    sig = np.where(cnt >= 4, sig, np.nan)
    return np.where(cnt >= 1, np.maximum(a, 0.0), np.nan), sig


def floor_limit(
    model: str,
    theta_h: ArrayLike,
    values: ArrayLike,
    theta_d: float = 0.0,
    *,
    tail_deg: float = 60.0,
) -> Array:
    r"""The floor of the slice from its limit at :math:`\theta_h\to\pi/2` (Sec. 3.1, footnote 1).

    The lobe of every model vanishes faster than its floor basis as :math:`\theta_h\to\pi/2`, so
    :math:`a = \lim \rho/g_0` (Cook-Torrance: :math:`\rho_d = \rho(\pi/2)`; Blinn-Phong, Ward:
    :math:`\rho_d = \pi\rho(\pi/2)`; Ashikhmin-Shirley, for :math:`n > 3`:
    :math:`R_d(1-R_s) = \lim \rho / g_0`). :math:`\pi/2` itself cannot be observed, so the value
    is extrapolated by a straight line in :math:`\cos^2\theta_h` through the samples with
    :math:`\theta_h \ge` ``tail_deg`` (their mean when fewer than 3), clipped at 0.

    Returns
    -------
    ndarray, shape (3,) or ()
        Per channel (shape follows ``values``: (N,) -> scalar, (N, 3) -> (3,)); NaN where no
        sample reaches ``tail_deg`` (a phone rarely sees :math:`\theta_h > 40^\circ`).

    Examples
    --------
    >>> import uvbrdf.brdf.models as models
    >>> th = np.radians(np.linspace(0.0, 85.0, 40))
    >>> ct = models.CookTorrance(rho_d=0.1, F0=0.5, m=0.2)
    >>> round(float(floor_limit("cook-torrance", th, ct.univariate(th)[:, 0])), 10)
    0.1
    """
    sl = make_slice(model, "constant")
    td = check_theta_d(theta_d)
    th, yb, single = check_channels(theta_h, values)
    a, _ = slice_floor_limit(sl, th, yb, np.cos(td), np.radians(tail_deg))
    return a[0] if single else a


def linearize(
    model: str,
    theta_h: ArrayLike,
    values: ArrayLike,
    floor: ArrayLike,
    theta_d: float = 0.0,
    *,
    fresnel: str = "constant",
) -> tuple[Array, Array]:
    r"""Abscissa and left-hand side of the straight line of Eq. (2) (and its analogues).

    Cook-Torrance: :math:`x = \tan^2\theta_h`, :math:`\mathrm{lhs} = \log\frac{\pi(\rho-\rho_d)
    \cos^6\theta_h\cos^2\theta_d}{(1-\rho_d)G}` so that lhs :math:`= \log(F/m^2) - x/m^2` (Eq. 2,
    with the offset's known :math:`\cos^2\theta_d`, :math:`F = F(\theta_d)`); Ward:
    lhs :math:`=\log(4\pi(\rho-\rho_d/\pi)\cos\theta_h\cos\theta_d) = \log(\rho_s/\alpha^2) -
    x/\alpha^2`; Blinn-Phong: :math:`x = \log\cos\theta_h`, lhs :math:`= \log(2\pi(\rho-\rho_d/\pi))
    = \log(\rho_s(n+2)) + n x`; Ashikhmin-Shirley: lhs :math:`= \log(8\pi\cos^2\theta_d
    (\rho - a g_0)) = \log((n+1)F) + (n-1)x`.

    ``floor`` is the floor coefficient :math:`a` (:math:`\rho_d`, or :math:`R_d(1-R_s)`), one per
    channel. Samples with :math:`\rho \le a g_0` give lhs = NaN (outside the lobe).

    Returns
    -------
    x, lhs : ndarray, shapes (N,) and (N,) or (N, 3) like ``values``

    Examples
    --------
    >>> import uvbrdf.brdf.models as models
    >>> th = np.radians([0.0, 5.0, 10.0, 15.0])
    >>> ct = models.CookTorrance(rho_d=0.1, F0=0.5, m=0.2)
    >>> x, lhs = linearize("cook-torrance", th, ct.univariate(th)[:, 0], 0.1)
    >>> bool(np.allclose(np.diff(lhs) / np.diff(x), -1 / 0.2**2))
    True
    """
    sl = make_slice(model, fresnel)
    td = check_theta_d(theta_d)
    th = np.asarray(theta_h, float)
    y = np.asarray(values, float)
    a = np.asarray(floor, float)
    ch, cd = np.cos(th), np.cos(td)
    if y.ndim == 2:
        ch_ = ch[:, None]
    else:
        ch_ = ch
    z = (y - a * sl.g0(ch_, cd)) / sl.h(ch_, cd)
    if model == "cook-torrance":
        z = z / (1.0 - a)
    with np.errstate(divide="ignore", invalid="ignore"):
        lhs = np.where(z > 0, np.log(np.where(z > 0, z, 1.0)), np.nan)
    return sl.x(ch), lhs


def slice_line_fit(sl: Slice, x: Array, y: Array, g0: Array, hh: Array, a: Array,
          min_lobe: float | Array = 0.05) -> tuple[Array, Array]:
    """Weighted straight-line fit of Eq. (2) for floors a (B,): slope, intercept (B,).

    Only samples whose lobe is at least ``min_lobe`` of the value enter the line: where the lobe
    has decayed into the noise the logarithm is meaningless and, at large tan^2, has a large
    leverage.
    """
    lobe = y - a[:, None] * g0
    z = lobe / hh
    ok = (lobe > np.reshape(min_lobe, (-1, 1)) * y) & np.isfinite(z) & (z > 0)
    # var(log z) ~ (sigma y / lobe)^2 for relative noise sigma: weight (lobe / y)^2
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(ok, (lobe / np.maximum(y, TINY)) ** 2, 0.0)
        lz = np.where(ok, np.log(np.where(ok, z, 1.0)), 0.0)
    xx = np.where(ok, x, 0.0)
    sw = w.sum(1)
    sx = (w * xx).sum(1)
    sy = (w * lz).sum(1)
    sxx = (w * xx * xx).sum(1)
    sxy = (w * xx * lz).sum(1)
    det = sw * sxx - sx**2
    n_ok = ok.sum(1)
    good = (n_ok >= 2) & (det > 1e-12 * np.maximum(sw * sxx, TINY))
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.where(good, (sw * sxy - sx * sy) / det, np.nan)
        icpt = np.where(good, (sy - slope * sx) / sw, np.nan)
    return slope, icpt


def line_fit(
    model: str,
    theta_h: ArrayLike,
    values: ArrayLike,
    floor: ArrayLike,
    theta_d: float = 0.0,
    *,
    fresnel: str = "constant",
) -> dict[str, Array]:
    r"""The paper's estimator without refinement: parameters from the straight line of Eq. (2).

    With the floor :math:`a` known (e.g. from :func:`floor_limit`), a weighted least-squares line
    through the :func:`linearize` points (weights :math:`((\rho - a g_0)/\rho)^2`, the inverse
    variance of the log under relative noise) gives the slope (:math:`-1/m^2`, :math:`-1/\alpha^2`,
    :math:`n`, :math:`n-1`) and intercept, hence all three parameters.

    Returns
    -------
    dict
        Natural parameter name -> value per channel (NaN when the line is impossible, e.g. a
        slope of the wrong sign).

    Examples
    --------
    >>> import uvbrdf.brdf.models as models
    >>> th = np.radians(np.linspace(0.0, 30.0, 10))
    >>> w = models.Ward(rho_d=0.2, rho_s=0.05, alpha=0.15)
    >>> p = line_fit("ward", th, w.univariate(th)[:, 0], 0.2)
    >>> [round(float(p[k]), 8) for k in ("rho_d", "rho_s", "alpha")]
    [0.2, 0.05, 0.15]
    """
    sl = make_slice(model, fresnel)
    td = check_theta_d(theta_d)
    cd = np.cos(td)
    th, yb, single = check_channels(theta_h, values)
    a = np.broadcast_to(np.asarray(floor, float), (yb.shape[0],)).astype(float)
    ch = np.cos(th)
    slope, icpt = slice_line_fit(sl, sl.x(ch), yb, sl.g0(ch, cd), sl.h(ch, cd), a)
    b, s = sl.from_line(slope, icpt)
    p = sl.natural(a, b, s, cd)
    out = dict(zip(sl.names, p, strict=True))
    return {k: (v[0] if single else v) for k, v in out.items()}
