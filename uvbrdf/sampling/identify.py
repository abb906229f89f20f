r"""Identifiability of analytic BRDFs from univariate samples (Hui et al. 2017, Sec. 3.1).

A (nearly) collocated flash and lens see only the *univariate* slice
:math:`\rho(\theta_h, \theta_d, \phi_d)` at a fixed, known :math:`\theta_d` (0 when
collocated; :math:`\phi_d = \pi/2` for a small flash/lens offset, as in
:meth:`uvbrdf.brdf.models.AnalyticBRDF.univariate`). On that slice
:math:`\cos\theta_i = \cos\theta_o = \cos\theta_h\cos\theta_d`, and every model fitted
here takes the separable form

.. math:: \rho(\theta_h) = a\, g_0(\theta_h) + b\, g_1(\theta_h; s)

with a known *floor* basis :math:`g_0`, a known *lobe* shape :math:`g_1` and three unknowns, the
floor coefficient :math:`a`, the lobe coefficient :math:`b` and the lobe width :math:`s`
(:math:`c_h = \cos\theta_h`, :math:`c_d = \cos\theta_d`, :math:`t = \tan^2\theta_h`):

* ``cook-torrance`` (``rho_d, F0, m``, the paper's Eq. (1)): :math:`g_0 = 1`,
  :math:`g_1 = G e^{-t/m^2}/(\pi m^2 c_h^6 c_d^2)` with :math:`G = \min(1, 2c_h^2)`,
  :math:`a = \rho_d`, :math:`b = (1-\rho_d) F(\theta_d)`;
* ``blinn-phong`` (``rho_d, rho_s, n``): :math:`g_0 = 1/\pi`,
  :math:`g_1 = (n+2) c_h^n / 2\pi`, :math:`a = \rho_d`, :math:`b = \rho_s`;
* ``ward`` (``rho_d, rho_s, alpha``): :math:`g_0 = 1/\pi`,
  :math:`g_1 = e^{-t/\alpha^2}/(4\pi\alpha^2 c_h c_d)`, :math:`a = \rho_d`, :math:`b = \rho_s`;
* ``ashikhmin-shirley`` (``R_d, R_s, n``, its coupled diffuse term):
  :math:`g_0 = \tfrac{28}{23\pi}(1-(1-c_h c_d/2)^5)^2`,
  :math:`g_1 = (n+1) c_h^{n-1}/(8\pi c_d^2)`, :math:`a = R_d(1-R_s)`, :math:`b = F(\theta_d)`,

where :math:`F` is the model's Fresnel factor at the known :math:`\theta_d` (Cook-Torrance:
``constant`` :math:`F_0`, Schlick or exact dielectric; Ashikhmin-Shirley: Schlick in :math:`R_s`).

**The paper's estimator** (Sec. 3.1): the floor is the limit :math:`a = \lim_{\theta_h\to\pi/2}
\rho/g_0` (the lobe vanishes faster than :math:`g_0`; footnote 1: extrapolate from samples near
:math:`\pi/2`, :func:`floor_limit`), and then the *linearisation*, Eq. (2),

.. math:: \log\frac{\pi(\rho(\theta_h)-\rho_d)\cos^6\theta_h}{(1-\rho_d)\,G}
          = \log\frac{F_0}{m^2} - \frac{\tan^2\theta_h}{m^2}

is a straight line in :math:`\tan^2\theta_h` (Ward: the same with :math:`\cos\theta_h`;
Blinn-Phong and Ashikhmin-Shirley: a straight line in :math:`\log\cos\theta_h` with slope
:math:`n` resp. :math:`n-1`), see :func:`linearize` and :func:`line_fit`. :func:`fit_univariate`
then refines all three parameters by non-linear least squares (Levenberg-Marquardt on relative
residuals), initialised from the best of the straight-line fits and a variable-projection scan
over :math:`s`. The least squares run in the coordinates :math:`(a, b, \log s)`, a bijection of
the natural parameters for a known :math:`\theta_d`, so the minimiser is the natural-parameter
minimiser.

Parameter conventions are exactly those of :mod:`uvbrdf.brdf.models` (Cook-Torrance's ``rho_d`` is
the
additive floor of Eq. (1) itself, no :math:`1/\pi`; the Blinn-Phong and Ward ``rho_d`` are
Lambertian albedos, floor :math:`\rho_d/\pi`). Each RGB channel is fitted independently, so
``m``, ``n`` and ``alpha`` come out per channel too.

Every fit says whether its parameters are *determined* by the samples: the predicted standard
error of each parameter (the covariance :math:`\sigma^2 (J^\top J)^{-1}` of the relative
residuals at the fit, carried to the natural parameters, with :math:`\sigma` the larger of an
assumed noise level and the fit's own residual) is compared with a tolerance. Samples that miss
the lobe, or a phone that never sees :math:`\theta_h` large enough to separate the floor from a
rough lobe, give ``identifiable=False`` and a message naming the undetermined parameters, never a
silent number.

The model slices and the input checks live in :mod:`uvbrdf.sampling.identify_slices`, the
paper's two steps (``floor_limit``, ``linearize``, ``line_fit``) in
:mod:`uvbrdf.sampling.identify_line`; this module holds the non-linear refinement and the
identifiability verdict; each name is imported from the module that defines it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

import uvbrdf.brdf.models as models
from uvbrdf.common.moved import moved_names
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.identify_line import slice_floor_limit, slice_line_fit
from uvbrdf.sampling.identify_slices import (
    HALF_PI,
    SLICES,
    TINY,
    Array,
    Slice,
    check_batch,
    check_theta_d,
    make_slice,
)

__all__ = ["UnivariateFit", "BatchFit", "fit_univariate", "fit_batch"]

#: names this module used to re-export, each now imported from where it is defined (a
#: DeprecationWarning on first use here; they go in the next release)
__getattr__ = moved_names(__name__, {
    **{n: f"uvbrdf.sampling.identify_line.{n}" for n in ("floor_limit", "line_fit", "linearize")},
    **{n: f"uvbrdf.sampling.identify_slices.{n}" for n in ("MODEL_NAMES", "PARAM_NAMES")},
})


# --------------------------------------------------------------------------------------------
# batched Levenberg-Marquardt in (a, b, log s)
# --------------------------------------------------------------------------------------------
def _model(sl: Slice, ch: Array, cd: float, g0: Array, u: Array) -> tuple[Array, Array]:
    """Model values (B, N) and Jacobian (B, N, 3) w.r.t. u = (a, b, log s)."""
    a, b, s = u[:, 0:1], u[:, 1:2], np.exp(u[:, 2:3])
    g1 = sl.g1(ch, cd, s)
    f = a * g0 + b * g1
    jac = np.stack([g0 + 0.0 * g1, g1, b * g1 * sl.dlog_g1(ch, cd, s)], axis=-1)
    return f, jac


def _project(u: Array, sl: Slice) -> Array:
    u = u.copy()
    u[:, 0] = np.maximum(u[:, 0], 0.0)
    u[:, 1] = np.maximum(u[:, 1], 1e-300)
    lo, hi = np.log(sl.s_range[0]) - 1.0, np.log(sl.s_range[1]) + 1.0
    u[:, 2] = np.clip(u[:, 2], lo, hi)
    return u


def _lm(sl: Slice, ch: Array, cd: float, g0: Array, y: Array, w: Array, u0: Array,
        max_iter: int = 300) -> tuple[Array, NDArray[np.bool_]]:
    """Minimise sum (w (f(u) - y))^2 for each row, vectorised over the batch."""
    u = _project(u0, sl)
    B = len(u)
    f, jac = _model(sl, ch, cd, g0, u)
    r = w * (f - y)
    cost = np.sum(r * r, axis=1)
    lam = np.full(B, 1e-3)
    active = np.isfinite(cost)
    conv = np.zeros(B, bool)
    for _ in range(max_iter):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        J = w[idx, :, None] * jac[idx]
        A = np.einsum("bni,bnj->bij", J, J)
        g = np.einsum("bni,bn->bi", J, r[idx])
        d = np.einsum("bii->bi", A)
        damp = lam[idx, None] * d + 1e-15 * np.max(d, axis=1, keepdims=True) + 1e-300
        M = A + damp[:, :, None] * np.eye(3)
        try:
            du = -np.linalg.solve(M, g[..., None])[..., 0]
        except np.linalg.LinAlgError:
            du = -np.einsum("bij,bj->bi", np.linalg.pinv(M), g)
        un = _project(u[idx] + du, sl)
        fn, jn = _model(sl, ch[idx], cd, g0[idx], un)
        rn = w[idx] * (fn - y[idx])
        cn = np.sum(rn * rn, axis=1)
        better = np.isfinite(cn) & (cn <= cost[idx])
        step = np.max(np.abs(un - u[idx]) / (np.abs(u[idx]) + 1e-12), axis=1)
        gain = (cost[idx] - cn) / np.maximum(cost[idx], TINY)
        bi = idx[better]
        u[bi], f[bi], jac[bi], r[bi], cost[bi] = un[better], fn[better], jn[better], rn[better], \
            cn[better]
        lam[bi] = np.maximum(lam[bi] / 3.0, 1e-12)
        lam[idx[~better]] *= 4.0
        done = (better & ((step < 1e-13) | (gain < 1e-16) | (cn < 1e-30))) | (
            lam[idx] > 1e12)
        conv[idx[done & better]] = True
        conv[idx[lam[idx] > 1e12]] = True  # no further decrease possible: a (local) minimum
        active[idx[done]] = False
    return u, conv


def _vp_init(sl: Slice, ch: Array, cd: float, g0: Array, y: Array, w: Array,
             n_grid: int = 32) -> tuple[Array, Array]:
    """Variable projection: scan s on a log grid, (a, b) >= 0 by weighted linear LS."""
    B = len(y)
    best = np.full(B, np.inf)
    u_best = np.zeros((B, 3))
    for s in np.geomspace(*sl.s_range, n_grid):
        g1 = sl.g1(ch, cd, np.full((B, 1), s))
        p, q = w * g0, w * g1
        t = w * y
        spp, sqq, spq = (p * p).sum(1), (q * q).sum(1), (p * q).sum(1)
        spt, sqt = (p * t).sum(1), (q * t).sum(1)
        det = spp * sqq - spq**2
        with np.errstate(divide="ignore", invalid="ignore"):
            a = (sqq * spt - spq * sqt) / det
            b = (spp * sqt - spq * spt) / det
            a_only = spt / spp
            b_only = sqt / sqq
        bad = ~np.isfinite(a) | ~np.isfinite(b) | (a < 0) | (b < 0)
        # fall back to one-column fits on the boundary of the positive quadrant
        ca = np.sum((p * np.maximum(np.nan_to_num(a_only), 0.0)[:, None] - t) ** 2, 1)
        cb = np.sum((q * np.maximum(np.nan_to_num(b_only), 0.0)[:, None] - t) ** 2, 1)
        use_a = bad & (ca <= cb)
        use_b = bad & (ca > cb)
        a = np.where(use_a, np.maximum(np.nan_to_num(a_only), 0), np.where(use_b, 0.0, a))
        b = np.where(use_b, np.maximum(np.nan_to_num(b_only), 0), np.where(use_a, 0.0, b))
        c = np.sum((p * a[:, None] + q * b[:, None] - t) ** 2, 1)
        better = np.isfinite(c) & (c < best)
        best = np.where(better, c, best)
        u_best[better] = np.stack([a, b, np.full(B, np.log(s))], 1)[better]
    return u_best, best


def _line_init(sl: Slice, ch: Array, cd: float, g0: Array, y: Array, w: Array,
               a_lim: Array, min_lobe: Array) -> tuple[Array, Array, Array]:
    """Straight-line (Eq. 2) fits for several floor candidates; the best by weighted residual.

    Returns u (B, 3), its cost (B,) and the u of the paper's own choice (floor = limit if
    available, else the best candidate).
    """
    B = len(y)
    zmin = np.min(y / g0, axis=1)
    fracs = np.array([0.0, 0.5, 0.8, 0.9, 0.95, 0.98, 0.99, 0.995, 0.999])
    cands = [np.where(np.isfinite(a_lim), a_lim, 0.0)] + [f * zmin for f in fracs]
    x = sl.x(ch)
    hh = sl.h(ch, cd)
    best = np.full(B, np.inf)
    u_best = np.zeros((B, 3))
    u_paper = np.full((B, 3), np.nan)
    for k, a in enumerate(cands):
        slope, icpt = slice_line_fit(sl, x, y, g0, hh, a, min_lobe)
        b, s = sl.from_line(slope, icpt)
        s_ok = np.isfinite(s) & (s > 0) & np.isfinite(b) & (b > 0)
        s_c = np.where(s_ok, s, 1.0)
        u = np.stack([a, np.where(s_ok, b, 1.0), np.log(s_c)], 1)
        f, _ = _model(sl, ch, cd, g0, u)
        c = np.where(s_ok, np.sum((w * (f - y)) ** 2, 1), np.inf)
        c = np.where(np.isfinite(c), c, np.inf)
        if k == 0:
            u_paper = np.where((np.isfinite(a_lim) & s_ok)[:, None], u, np.nan)
        better = c < best
        best = np.where(better, c, best)
        u_best[better] = u[better]
    u_paper = np.where(np.isnan(u_paper), u_best, u_paper)
    return u_best, best, u_paper


# --------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BatchFit:
    """Fits of many independent univariate sample sets (one row each), see :func:`fit_batch`.

    Attributes
    ----------
    model : str
    params : dict of name -> ndarray (B,)
        Natural parameters (conventions of :mod:`uvbrdf.brdf.models`).
    residual : ndarray (B,)
        RMS of the weighted residual: relative, :math:`\\sqrt{\\mathrm{mean}((f-y)/f)^2}`, for
        ``noise='relative'`` (an estimate of the relative noise level); absolute RMS otherwise.
    rel_std : dict of name -> ndarray (B,)
        Predicted standard error of each parameter relative to its value
        (:math:`\\max(|p|, 10^{-3})`), at the noise level ``sigma``.
    sigma : ndarray (B,)
        Noise level used for ``rel_std``: max(assumed noise, residual-based estimate).
    identifiable : ndarray of bool (B,)
        All parameters determined (every ``rel_std`` <= the tolerance), physical and converged.
    physical : ndarray of bool (B,)
        Parameters inside the model's physical domain (e.g. 0 <= F0 <= 1).
    converged : ndarray of bool (B,)
    lobe_fraction : ndarray (B,)
        Largest lobe-to-total ratio over the samples, :math:`\\max_k b g_1/f`: near 0 means the
        samples miss the specular lobe.
    """

    model: str
    params: dict[str, Array]
    residual: Array
    rel_std: dict[str, Array]
    sigma: Array
    identifiable: NDArray[np.bool_]
    physical: NDArray[np.bool_]
    converged: NDArray[np.bool_]
    lobe_fraction: Array
    fresnel: str = "constant"
    theta_d: float = 0.0


@dataclass(frozen=True)
class UnivariateFit:
    """An analytic BRDF fitted to univariate samples, per RGB channel (:func:`fit_univariate`).

    Attributes
    ----------
    model : str
        One of :data:`MODEL_NAMES`.
    params : dict of name -> ndarray (3,)
        The model's natural parameters per channel, in :mod:`uvbrdf.brdf.models` conventions.
    residual : ndarray (3,)
        RMS relative residual per channel (``noise='relative'``), or absolute RMS.
    identifiable : bool
        True when every parameter of every channel is determined by the samples
        (predicted relative standard error <= ``max_rel_std``) and physically valid.
    message : str
        What was identified, or which parameters are not identifiable from these samples and why.
    brdf : models.AnalyticBRDF
        The fitted model, ready to evaluate.
    rel_std : dict of name -> ndarray (3,)
        Predicted relative standard error of each parameter per channel.
    """

    model: str
    params: dict[str, Array]
    residual: Array
    identifiable: bool
    message: str
    brdf: models.AnalyticBRDF
    rel_std: dict[str, Array] = field(default_factory=dict)


def _noise_weights(v: Array, noise: str, tiny: float = 0.0) -> Array:
    """Least-squares weights for values or model values ``v`` (B, N): ``1/v`` for relative noise
    (``v`` floored at 1e-9 of its row's maximum, plus ``tiny``), 1 for absolute noise."""
    if noise == "relative":
        return 1.0 / np.maximum(v, 1e-9 * np.max(v, axis=1, keepdims=True) + tiny)
    return np.ones_like(v)


def _assess(sl: Slice, ch: Array, cd: float, g0: Array, y: Array, u: Array, noise: str,
            assumed_noise: float, max_rel_std: float) -> tuple[Array, dict, Array, Array, Array]:
    """Residual, predicted relative std per parameter, sigma, identifiable, lobe fraction."""
    f, jac = _model(sl, ch, cd, g0, u)
    nn = y.shape[1]
    w = _noise_weights(f, noise, TINY)
    r = w * (f - y)
    resid = np.sqrt(np.mean(r * r, axis=1))
    sig_hat = resid * np.sqrt(nn / max(nn - 3, 1))
    if noise == "relative":
        sigma = np.maximum(assumed_noise, sig_hat)
    else:
        sigma = np.maximum(assumed_noise * np.max(y, axis=1), sig_hat)
    J = w[:, :, None] * jac
    A = np.einsum("bni,bnj->bij", J, J)
    # scale-free information, its null space (directions the samples do not see) and the
    # pseudo-inverse: the covariance of the determined combinations, per unit sigma
    d = np.sqrt(np.maximum(np.einsum("bii->bi", A), TINY))
    An = A / (d[:, :, None] * d[:, None, :])
    lam, V = np.linalg.eigh(An)
    null = lam < 1e-13 * np.maximum(lam[:, -1:], TINY)
    inv_lam = np.where(null, 0.0, 1.0 / np.where(null, 1.0, lam))
    Cu = np.einsum("bik,bk,bjk->bij", V, inv_lam, V) / (d[:, :, None] * d[:, None, :])
    V0 = V * null[:, None, :]  # null-space vectors in the scaled coordinates
    # delta method: natural params p(u), D = dp/du by central differences
    p0 = np.stack(sl.natural(u[:, 0], u[:, 1], np.exp(u[:, 2]), cd), 1)
    D = np.zeros((len(u), 3, 3))
    for j in range(3):
        hj = 1e-6 * np.maximum(np.abs(u[:, j]), 1e-3)
        up, um = u.copy(), u.copy()
        up[:, j] += hj
        um[:, j] -= hj
        pp = np.stack(sl.natural(up[:, 0], up[:, 1], np.exp(up[:, 2]), cd), 1)
        pm = np.stack(sl.natural(um[:, 0], um[:, 1], np.exp(um[:, 2]), cd), 1)
        D[:, :, j] = (pp - pm) / (2 * hj[:, None])
    Cp = np.einsum("bij,bjk,blk->bil", D, Cu, D)
    # a natural parameter is undetermined when its gradient has a null-space component
    with np.errstate(over="ignore", invalid="ignore"):
        Ds = D / d[:, None, :]  # gradient w.r.t. the scaled coordinates
        leak = np.linalg.norm(np.einsum("bij,bjk->bik", Ds, V0), axis=2)
        undet = ~(leak <= 1e-6 * np.maximum(np.linalg.norm(Ds, axis=2), TINY))
        sd = np.sqrt(np.maximum(np.einsum("bii->bi", Cp), 0.0)) * sigma[:, None]
        rel = sd / np.maximum(np.abs(p0), 1e-3)
    rel = np.where(undet | ~np.isfinite(rel), np.inf, rel)
    ident = np.all(rel <= max_rel_std, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        lobe = np.max(np.where(f > 0, u[:, 1:2] * sl.g1(ch, cd, np.exp(u[:, 2:3])) / f, 0.0),
                      axis=1)
    rel_d = {k: rel[:, i] for i, k in enumerate(sl.names)}
    return resid, rel_d, sigma, ident, lobe


def fit_batch(
    model: str,
    theta_h: ArrayLike,
    values: ArrayLike,
    theta_d: float = 0.0,
    *,
    fresnel: str = "constant",
    noise: str = "relative",
    refine: bool = True,
    assumed_noise: float = 0.01,
    max_rel_std: float = 0.2,
    tail_deg: float = 60.0,
) -> BatchFit:
    r"""Fit a model to many univariate sample sets at once (vectorised; Sec. 3.1).

    The engine behind :func:`fit_univariate`, for Monte Carlo studies: row ``i`` of ``values`` is
    one channel of one measurement, fitted independently of the others.

    Parameters
    ----------
    model : {"cook-torrance", "blinn-phong", "ward", "ashikhmin-shirley"}
    theta_h : array_like, shape (N,) or (B, N)
        Half-angle elevations in radians, in :math:`[0, \pi/2)` (one set for all rows, or one per
        row).
    values : array_like, shape (B, N)
        BRDF values (1/sr, linear), non-negative and finite.
    theta_d : float
        The known, fixed flash/lens offset angle (radians); samples are at
        :math:`(\theta_h, \theta_d, \phi_d=\pi/2)` as in
        :meth:`uvbrdf.brdf.models.AnalyticBRDF.univariate`.
    fresnel : {"constant", "schlick", "exact"}
        Cook-Torrance's Fresnel form (matters only when ``theta_d > 0``).
    noise : {"relative", "absolute"}
        Noise model of the least squares: relative (residuals divided by the model value,
        re-weighted once at the fit; the realistic choice for photos) or absolute.
    refine : bool
        False returns the paper's straight-line estimate (floor from :func:`floor_limit` when
        samples reach ``tail_deg``, else the best floor candidate) without the non-linear
        refinement.
    assumed_noise : float
        Noise floor (relative, or relative to the maximum value for ``noise='absolute'``) used to
        predict parameter errors when the fit residual is smaller (e.g. noiseless data).
    max_rel_std : float
        A parameter is *determined* when its predicted relative standard error is at most this.
    tail_deg : float
        Samples with :math:`\theta_h \ge` ``tail_deg`` degrees are used for the floor's limit.

    Returns
    -------
    BatchFit

    Examples
    --------
    >>> th = np.radians(np.linspace(0.0, 80.0, 30))
    >>> y = np.stack([models.BlinnPhong(0.2, 0.1, 40.0).univariate(th)[:, 0],
    ...               models.BlinnPhong(0.4, 0.3, 400.0).univariate(th)[:, 0]])
    >>> fit = fit_batch("blinn-phong", th, y)
    >>> np.round(fit.params["n"], 6)
    array([ 40., 400.])
    """
    sl = make_slice(model, fresnel)
    td = check_theta_d(theta_d)
    if noise not in ("relative", "absolute"):
        raise UvbrdfError(f"noise: must be 'relative' or 'absolute', got {noise!r}")
    th, y = check_batch(theta_h, values)
    cd = float(np.cos(td))
    ch = np.cos(th)
    g0 = sl.g0(ch, cd)
    w = _noise_weights(y, noise)
    a_lim, sig_tail = slice_floor_limit(sl, th, y, cd, np.radians(tail_deg))
    # keep only lobe samples well above the noise in the straight line
    min_lobe = np.clip(3.0 * np.nan_to_num(sig_tail, nan=0.0), 0.05, 0.5)
    u_line, c_line, u_paper = _line_init(sl, ch, cd, g0, y, w, a_lim, min_lobe)
    if refine:
        u_vp, c_vp = _vp_init(sl, ch, cd, g0, y, w)
        u0 = np.where((c_vp < c_line)[:, None], u_vp, u_line)
        u, conv = _lm(sl, ch, cd, g0, y, w, u0)
        if noise == "relative":  # re-weight by the fitted model (removes the 1/y bias)
            f, _ = _model(sl, ch, cd, g0, u)
            u, conv = _lm(sl, ch, cd, g0, y, _noise_weights(f, noise, TINY), u)
    else:
        u = u_paper
        conv = np.all(np.isfinite(u), axis=1)
        u = np.where(np.isfinite(u), u, 0.0)
    resid, rel, sigma, ident, lobe = _assess(sl, ch, cd, g0, y, u, noise, assumed_noise,
                                             max_rel_std)
    p = sl.natural(u[:, 0], u[:, 1], np.exp(u[:, 2]), cd)
    params = dict(zip(sl.names, (np.asarray(v, float) for v in p), strict=True))
    phys = np.ones(len(u), bool)
    for (lo, hi), v in zip(sl.bounds, params.values(), strict=True):
        phys &= np.isfinite(v) & (v >= lo - 1e-12) & (v <= hi + 1e-12)
    return BatchFit(model, params, resid, rel, sigma, ident & phys & conv, phys, conv, lobe,
                    fresnel, td)


def fit_univariate(
    model: str,
    theta_h: ArrayLike,
    values: ArrayLike,
    theta_d: float = 0.0,
    *,
    fresnel: str = "constant",
    noise: str = "relative",
    refine: bool = True,
    assumed_noise: float = 0.01,
    max_rel_std: float = 0.2,
    tail_deg: float = 60.0,
) -> UnivariateFit:
    r"""Fit an analytic BRDF to univariate (collocated) samples, per RGB channel (Sec. 3.1).

    The paper's estimator for Cook-Torrance (floor from the limit at :math:`\pi/2`, footnote 1;
    the straight line of Eq. (2); non-linear least-squares refinement), and the same argument for
    Blinn-Phong, isotropic Ward and Ashikhmin-Shirley; see the module docstring and
    :func:`fit_batch` for the options.

    Parameters
    ----------
    model : {"cook-torrance", "blinn-phong", "ward", "ashikhmin-shirley"}
    theta_h : array_like, shape (N,)
        Half-angle elevations (radians) of the samples, in :math:`[0, \pi/2)`.
    values : array_like, shape (N,) or (N, 3)
        BRDF values (1/sr, linear RGB). A single channel is fitted once and returned as grey.
    theta_d : float
        Known fixed flash/lens offset (radians); 0 for a collocated setup.

    Returns
    -------
    UnivariateFit
        ``params`` per channel: cook-torrance ``rho_d, F0, m``; blinn-phong ``rho_d, rho_s, n``;
        ward ``rho_d, rho_s, alpha``; ashikhmin-shirley ``R_d, R_s, n`` (conventions of
        :mod:`uvbrdf.brdf.models`), the RMS residual and the identifiability verdict.

    Raises
    ------
    UvbrdfError
        Unknown model, fewer than 4 distinct angles, angles outside :math:`[0, \pi/2)`,
        NaN/negative values, mismatched shapes.

    Examples
    --------
    >>> th = np.radians(np.linspace(0.0, 85.0, 40))
    >>> truth = models.CookTorrance(rho_d=[0.1, 0.2, 0.3], F0=[0.9, 0.6, 0.3], m=0.2)
    >>> fit = fit_univariate("cook-torrance", th, truth.univariate(th))
    >>> np.round(fit.params["F0"], 6), np.round(fit.params["m"], 6), fit.identifiable
    (array([0.9, 0.6, 0.3]), array([0.2, 0.2, 0.2]), True)
    """
    th = np.asarray(theta_h, float)
    if th.ndim != 1:
        raise UvbrdfError(f"theta_h: expected shape (N,), got {th.shape}")
    y = np.asarray(values, float)
    if y.ndim == 1:
        y = y[:, None]
        grey = True
    elif y.ndim == 2 and y.shape[1] == 3:
        grey = False
    else:
        raise UvbrdfError(f"values: expected shape (N,) or (N, 3), got {np.shape(values)}")
    if y.shape[0] != th.shape[0]:
        raise UvbrdfError(
            f"values: {y.shape[0]} samples but theta_h has {th.shape[0]}; give one value (or RGB "
            "triple) per angle"
        )
    if th.size >= 3 and np.all(np.isfinite(th)) and 0 < th.max() < np.radians(HALF_PI):
        raise UvbrdfError(
            f"theta_h: every angle is below {np.degrees(np.radians(HALF_PI)):.3g} deg (max "
            f"{th.max():.4g} rad): these look like radians converted to radians a second time; "
            "pass the angles through numpy.radians once")
    chans = ["grey"] if grey else ["r", "g", "b"]
    for bad, what, fix in ((~np.isfinite(y), "NaN or infinite", "drop or repair those samples"),
                           (y < 0, "negative", "a BRDF is non-negative: clip or drop noisy dark "
                            "samples, or subtract the dark level correctly")):
        if np.any(bad):
            k, c = (int(i) for i in np.argwhere(bad)[0])
            raise UvbrdfError(f"values: {what} BRDF value {y[k, c]:.4g} at sample {k} (theta_h "
                              f"= {np.degrees(th[k]):.3g} deg), channel {chans[c]}; {fix}")
    zero = np.flatnonzero(np.max(y, axis=0) <= 0)
    if zero.size:
        raise UvbrdfError(f"values: all BRDF values are zero in channel {chans[zero[0]]}; nothing "
                          "to fit (check the exposure or the channel order)")
    bf = fit_batch(model, th, y.T, theta_d, fresnel=fresnel, noise=noise, refine=refine,
                   assumed_noise=assumed_noise, max_rel_std=max_rel_std, tail_deg=tail_deg)

    def rgb(v: Array) -> Array:
        return np.repeat(v, 3) if grey else np.asarray(v)

    params = {k: rgb(v) for k, v in bf.params.items()}
    rel = {k: rgb(v) for k, v in bf.rel_std.items()}
    ident = bool(np.all(bf.identifiable))
    thr = f"[{np.degrees(th.min()):.1f}, {np.degrees(th.max()):.1f}] deg"
    groups: dict[str, list[str]] = {}
    for i, chan in enumerate(chans):
        bad = [k for k in bf.params if not bf.rel_std[k][i] <= max_rel_std]
        parts = []
        if bad:
            worst = max(float(bf.rel_std[k][i]) for k in bad)
            why = " - the samples miss the specular lobe" if bf.lobe_fraction[i] < 1e-3 else ""
            parts.append(f"not identifiable from these samples: {', '.join(bad)} (predicted "
                         f"relative std up to {worst:.2g} at {100 * bf.sigma[i]:.2g}% noise){why}")
        unphys = [k for (lo, hi), k in zip(SLICES[model].bounds, bf.params, strict=True)
                  if not (lo - 1e-12 <= bf.params[k][i] <= hi + 1e-12)]
        if unphys:
            parts.append("outside the model's physical range: " + ", ".join(
                f"{k} = {bf.params[k][i]:.4g}" for k in unphys))
        if not bf.converged[i]:
            parts.append("the least-squares refinement did not converge")
        if parts:
            groups.setdefault("; ".join(parts), []).append(chan)
    if groups:
        message = "; ".join(
            f"channel{'s' if len(cs) > 1 else ''} {', '.join(cs)}: {m}"
            for m, cs in groups.items()) + (
            f" (samples cover theta_h in {thr}; sample the lobe more densely, or reach larger "
            "theta_h to separate the floor)")
    else:
        worst = max(float(np.max(v)) for v in bf.rel_std.values())
        message = (f"identified {', '.join(bf.params)} from {th.size} samples over {thr} "
                   f"(largest predicted relative std {worst:.2g} at "
                   f"{100 * float(np.max(bf.sigma)):.2g}% noise)")
    sl = make_slice(model, fresnel)
    brdf = sl.brdf(params)
    return UnivariateFit(model, params, rgb(bf.residual), ident, message, brdf, rel)
