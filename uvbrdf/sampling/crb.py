r"""Cramer-Rao bounds of analytic BRDF parameters for a budget of samples (beyond Sec. 3.1).

The paper argues (Sec. 1 and the remark of Sec. 3.2) that, for a fixed budget of measurements,
*concentrating* them on the univariate (specular) slice identifies a BRDF better than spreading
them over the bivariate :math:`(\theta_h, \theta_d)` or the full isotropic space. This module makes
the claim quantitative for the analytic models of :mod:`uvbrdf.brdf.models`: the Cramer-Rao bound
(CRB)
of the parameters for a set of light/view pairs, and a Monte Carlo of the estimator of
:mod:`uvbrdf.sampling.identify` against that bound.

**Noise model.** Measurements :math:`y_k = \rho_k(\mathbf p)\,(1 + \sigma\varepsilon_k)`,
:math:`\varepsilon_k \sim \mathcal N(0, 1)` i.i.d.: Gaussian noise *relative* to the signal (the
realistic choice for photographs, whose shot noise and quantisation scale with the level), with
:math:`\sigma` known. The variance then depends on the parameters, and the Fisher information of a
Gaussian :math:`\mathcal N(\mu, v)` sample, :math:`\mu_a\mu_b/v + v_a v_b/(2v^2)`, becomes exactly

.. math:: \mathcal I = \Big(\frac{1}{\sigma^2} + 2\Big)\, J_r^\top J_r,\qquad
          (J_r)_{kj} = \frac{\partial \log\rho_k}{\partial p_j},

so :math:`\operatorname{cov}(\hat{\mathbf p}) \succeq \mathcal I^{-1}` for any unbiased estimator.
``noise="absolute"`` gives the textbook :math:`\mathcal I = J^\top J/\sigma^2`. Jacobians are
central differences of the model's own ``eval`` (relative step :math:`10^{-6}`), so the bound holds
for every model and geometry, not just the univariate slice.

**Designs** (:func:`design`), each a budget of ``n`` light/view pairs in the local frame:

* ``univariate``: :math:`\theta_h \sim U[0, \theta_{h,\max}]`, fixed :math:`\theta_d` (0:
  collocated), :math:`\phi_d = \pi/2`;
* ``bivariate``: :math:`\theta_h \sim U[0, \theta_{h,\max}]`, :math:`\theta_d \sim U[0,
  \theta_{d,\max}]`, :math:`\phi_d = \pi/2` (the paper's "bivariate sampling" of Sec. 3.2);
* ``isotropic``: light and view independently uniform (in solid angle) over the hemisphere (the
  20 random light/view pairs of Hui et al. [13] in Sec. 3.2).
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

import uvbrdf.brdf.models as models
import uvbrdf.sampling.identify as identify
from uvbrdf.brdf.coords import half_diff_to_dirs, spherical_to_vector
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.identify_slices import MODEL_NAMES, PARAM_NAMES

__all__ = [
    "DESIGNS",
    "CRB",
    "MonteCarlo",
    "parameter_names",
    "design",
    "jacobian",
    "fisher_information",
    "crb",
    "compare_designs",
    "simulate_univariate",
    "monte_carlo",
]

Array = NDArray[np.float64]

#: the sampling designs of :func:`design`
DESIGNS: tuple[str, ...] = ("univariate", "bivariate", "isotropic")


def parameter_names(brdf: models.AnalyticBRDF) -> tuple[str, ...]:
    """The numeric parameters of a model (its dataclass fields, without options like ``fresnel``).

    Examples
    --------
    >>> parameter_names(models.CookTorrance(fresnel="schlick"))
    ('rho_d', 'F0', 'm')
    """
    return tuple(f.name for f in fields(brdf) if not isinstance(getattr(brdf, f.name), str))


def design(
    kind: str,
    n: int,
    rng: np.random.Generator,
    *,
    size: int | None = None,
    theta_h_max: float = np.radians(89.0),
    theta_d: float = 0.0,
    theta_d_max: float = np.radians(89.0),
) -> tuple[Array, Array]:
    r"""A random budget of ``n`` light/view pairs of a sampling design (see the module docstring).

    Parameters
    ----------
    kind : {"univariate", "bivariate", "isotropic"}
    n : int
        Budget (number of measurements).
    rng : numpy.random.Generator
    size : int, optional
        Number of independent draws; adds a leading axis.
    theta_h_max : float
        Largest half-angle of the univariate and bivariate designs (radians).
    theta_d : float
        The univariate design's fixed offset angle (radians).
    theta_d_max : float
        Largest difference angle of the bivariate design (radians).

    Returns
    -------
    wi, wo : ndarray, shape ([size,] n, 3)
        Unit light and view directions in the local frame (z = normal), all above the horizon.

    Examples
    --------
    >>> wi, wo = design("univariate", 5, np.random.default_rng(0))
    >>> bool(np.allclose(wi, wo)), wi.shape
    (True, (5, 3))
    """
    if kind not in DESIGNS:
        raise UvbrdfError(f"kind: unknown design {kind!r}; choose one of {', '.join(DESIGNS)}")
    if int(n) != n or n < 1:
        raise UvbrdfError(f"n: the budget must be a positive integer, got {n!r}")
    shape = (int(n),) if size is None else (int(size), int(n))
    if kind == "isotropic":
        w = []
        for _ in range(2):
            ct = rng.uniform(0.0, 1.0, shape)
            ph = rng.uniform(0.0, 2 * np.pi, shape)
            w.append(spherical_to_vector(np.arccos(ct), ph))
        return w[0], w[1]
    th = rng.uniform(0.0, theta_h_max, shape)
    td = (np.full(shape, float(theta_d)) if kind == "univariate"
          else rng.uniform(0.0, theta_d_max, shape))
    return half_diff_to_dirs(th, td, np.full(shape, np.pi / 2))


def jacobian(
    brdf: models.AnalyticBRDF,
    wi: ArrayLike,
    wo: ArrayLike,
    *,
    names: tuple[str, ...] | None = None,
    channel: int = 0,
    rel_step: float = 1e-6,
) -> tuple[Array, Array]:
    r"""Values and Jacobian of one channel of a model w.r.t. its parameters at given geometries.

    Central differences of :meth:`~uvbrdf.brdf.models.AnalyticBRDF.eval`, step
    ``rel_step * max(|p|, 1e-3)``.

    Returns
    -------
    values : ndarray, shape (..., K)
    J : ndarray, shape (..., K, P)
        :math:`\partial\rho_k/\partial p_j` for the parameters ``names`` (default: all).

    Examples
    --------
    >>> w = np.array([[0.0, 0.0, 1.0]])
    >>> v, J = jacobian(models.Lambert(albedo=0.5), w, w)
    >>> round(float(J[0, 0]), 8) == round(1 / np.pi, 8)
    True
    """
    names = parameter_names(brdf) if names is None else tuple(names)
    values = brdf.eval(wi, wo)[..., channel]
    cols = []
    for k in names:
        p = np.asarray(getattr(brdf, k), float)
        h = rel_step * np.maximum(np.abs(p), 1e-3)
        fp = replace(brdf, **{k: p + h}).eval(wi, wo)[..., channel]
        fm = replace(brdf, **{k: p - h}).eval(wi, wo)[..., channel]
        hc = np.broadcast_to(h, (3,))[channel] if h.ndim else float(h)
        cols.append((fp - fm) / (2 * hc))
    return values, np.stack(cols, axis=-1)


def fisher_information(
    brdf: models.AnalyticBRDF,
    wi: ArrayLike,
    wo: ArrayLike,
    sigma: float = 0.01,
    *,
    noise: str = "relative",
    names: tuple[str, ...] | None = None,
    channel: int = 0,
) -> Array:
    r"""Fisher information of the parameters for Gaussian noise of level ``sigma``.

    ``noise="relative"``: :math:`(1/\sigma^2 + 2) J_r^\top J_r` with :math:`J_r = J/\rho` (the
    exact information of :math:`y = \rho(1+\sigma\varepsilon)`, module docstring);
    ``noise="absolute"``: :math:`J^\top J/\sigma^2`. Samples with :math:`\rho = 0` (below the
    horizon) carry no information.

    Returns
    -------
    ndarray, shape (..., P, P)

    Examples
    --------
    >>> w = np.array([[0.0, 0.0, 1.0]] * 4)
    >>> F = fisher_information(models.Lambert(albedo=0.5), w, w, sigma=0.1)
    >>> round(float(F[0, 0]), 6) == round(4 * 102 / 0.25, 6)
    True
    """
    if not np.isfinite(sigma) or sigma <= 0:
        raise UvbrdfError(f"sigma: the noise level must be > 0, got {sigma!r}")
    v, J = jacobian(brdf, wi, wo, names=names, channel=channel)
    if noise == "relative":
        with np.errstate(divide="ignore", invalid="ignore"):
            Jr = np.where((v > 0)[..., None], J / v[..., None], 0.0)
        return (1.0 / sigma**2 + 2.0) * np.einsum("...ki,...kj->...ij", Jr, Jr)
    if noise == "absolute":
        return np.einsum("...ki,...kj->...ij", J, J) / sigma**2
    raise UvbrdfError(f"noise: must be 'relative' or 'absolute', got {noise!r}")


@dataclass(frozen=True)
class CRB:
    """Cramer-Rao bound of a model's parameters for one or more designs.

    Attributes
    ----------
    names : tuple of str
    truth : ndarray (P,)
        The parameters (of the chosen channel) at which the bound is evaluated.
    cov : ndarray (..., P, P)
        Inverse Fisher information (``inf`` on the diagonal where it is singular).
    std : ndarray (..., P)
        Bound on each parameter's standard deviation.
    rel_std : ndarray (..., P)
        ``std / |truth|``.
    """

    names: tuple[str, ...]
    truth: Array
    cov: Array
    std: Array
    rel_std: Array

    def __getitem__(self, name: str) -> Array:
        """Relative standard-deviation bound of parameter ``name``."""
        return self.rel_std[..., self.names.index(name)]


def crb(
    brdf: models.AnalyticBRDF,
    wi: ArrayLike,
    wo: ArrayLike,
    sigma: float = 0.01,
    *,
    noise: str = "relative",
    names: tuple[str, ...] | None = None,
    channel: int = 0,
) -> CRB:
    r"""Cramer-Rao bound :math:`\mathcal I^{-1}` of all parameters at given light/view pairs.

    All parameters are unknown (the floor is a nuisance for :math:`F_0, m`); a design that cannot
    separate them (singular or numerically singular information, condition > 1e14) gets an
    infinite bound.

    Examples
    --------
    >>> th = np.radians(np.linspace(0.0, 60.0, 20))
    >>> wi, wo = half_diff_to_dirs(th, 0.0 * th, 0.0 * th)
    >>> b = crb(models.CookTorrance(rho_d=0.1, F0=0.5, m=0.2), wi, wo, sigma=0.01)
    >>> b.names, bool(np.all(b.rel_std < 0.05))
    (('rho_d', 'F0', 'm'), True)
    """
    names = parameter_names(brdf) if names is None else tuple(names)
    F = fisher_information(brdf, wi, wo, sigma, noise=noise, names=names, channel=channel)
    truth = np.array([np.broadcast_to(np.asarray(getattr(brdf, k), float), (3,))[channel]
                      for k in names])
    d = np.sqrt(np.maximum(np.einsum("...ii->...i", F), 1e-300))
    Fn = F / (d[..., :, None] * d[..., None, :])
    with np.errstate(all="ignore"):
        cond = np.linalg.cond(Fn)
    sing = ~np.isfinite(cond) | (cond > 1e14)
    P = len(names)
    Fn_safe = np.where(sing[..., None, None], np.eye(P), Fn)
    cov = np.linalg.inv(Fn_safe) / (d[..., :, None] * d[..., None, :])
    diag = np.where(sing[..., None], np.inf, np.einsum("...ii->...i", cov))
    cov = np.where(sing[..., None, None], np.inf, cov)
    std = np.sqrt(np.maximum(diag, 0.0))
    return CRB(names, truth, cov, std, std / np.maximum(np.abs(truth), 1e-300))


def compare_designs(
    brdf: models.AnalyticBRDF,
    budget: int,
    rng: np.random.Generator,
    *,
    n_draws: int = 200,
    sigma: float = 0.01,
    kinds: tuple[str, ...] = DESIGNS,
    channel: int = 0,
    **design_kw: float,
) -> dict[str, CRB]:
    r"""CRB of the parameters for ``n_draws`` random budgets of each design.

    Returns
    -------
    dict
        Design name -> :class:`CRB` with a leading axis of draws (``rel_std`` shape
        (n_draws, P)); summarise by the median over draws (draws that cannot identify the
        parameters have an infinite bound).

    Examples
    --------
    >>> out = compare_designs(models.CookTorrance(0.1, 0.5, 0.1), 20, np.random.default_rng(0),
    ...                       n_draws=20)
    >>> med = {k: float(np.median(v["m"])) for k, v in out.items()}
    >>> med["univariate"] < med["isotropic"]
    True
    """
    out = {}
    for kind in kinds:
        wi, wo = design(kind, budget, rng, size=n_draws, **design_kw)
        out[kind] = crb(brdf, wi, wo, sigma, channel=channel)
    return out


def simulate_univariate(
    brdf: models.AnalyticBRDF,
    theta_h: ArrayLike,
    theta_d: float = 0.0,
    *,
    sigma: float = 0.0,
    n_trials: int | None = None,
    rng: np.random.Generator | None = None,
    noise: str = "relative",
    channel: int | None = None,
) -> Array:
    r"""Noisy univariate samples :math:`y = \rho(\theta_h, \theta_d)(1 + \sigma\varepsilon)`.

    Parameters
    ----------
    theta_h : array_like, shape (N,) or (T, N)
    n_trials : int, optional
        Independent noise draws (leading axis T) when ``theta_h`` is 1-D.
    noise : {"relative", "absolute"}
        Relative: :math:`\rho(1+\sigma\varepsilon)`; absolute: :math:`\rho + \sigma\varepsilon`.
        Values are clipped at 0 (a photo has no negative radiance).
    channel : int, optional
        Return one channel (no trailing RGB axis).

    Returns
    -------
    ndarray, shape ([T,] N[, 3])

    Examples
    --------
    >>> th = np.radians([0.0, 10.0, 20.0])
    >>> y = simulate_univariate(models.Ward(), th, sigma=0.0, channel=0)
    >>> bool(np.allclose(y, models.Ward().univariate(th)[:, 0]))
    True
    """
    th = np.asarray(theta_h, float)
    if n_trials is not None and th.ndim == 1:
        th = np.broadcast_to(th, (int(n_trials),) + th.shape)
    v = brdf.univariate(th, theta_d)
    if channel is not None:
        v = v[..., channel]
    if sigma > 0:
        if rng is None:
            raise UvbrdfError("rng: a numpy.random.Generator is needed to draw noise")
        e = rng.standard_normal(v.shape)
        v = v * (1.0 + sigma * e) if noise == "relative" else v + sigma * e
    return np.maximum(v, 0.0)


@dataclass(frozen=True)
class MonteCarlo:
    """The estimator of :mod:`uvbrdf.sampling.identify` against the Cramer-Rao bound.

    Attributes
    ----------
    names : tuple of str
    truth, mean, emp_std, crb_std : ndarray (P,)
        True parameters, mean and standard deviation of the estimates over the trials, and the
        CRB standard deviation.
    efficiency : ndarray (P,)
        ``crb_std**2 / emp_std**2`` (1 = the estimator reaches the bound).
    bias : ndarray (P,)
        ``(mean - truth) / crb_std``, in units of the bound.
    identifiable : float
        Fraction of trials the estimator declared identifiable.
    """

    names: tuple[str, ...]
    truth: Array
    mean: Array
    emp_std: Array
    crb_std: Array
    efficiency: Array
    bias: Array
    identifiable: float


def monte_carlo(
    brdf: models.AnalyticBRDF,
    theta_h: ArrayLike,
    theta_d: float = 0.0,
    *,
    sigma: float = 0.01,
    n_trials: int = 1000,
    rng: np.random.Generator,
    channel: int = 0,
) -> MonteCarlo:
    r"""Empirical covariance of :func:`uvbrdf.sampling.identify.fit_batch` versus the CRB
    (vectorised).

    ``n_trials`` noisy copies (relative noise ``sigma``) of the univariate samples of ``brdf``
    at ``theta_h`` are fitted with the model of the same name (and Fresnel option); the spread of
    the estimates is compared with the CRB of the same design.

    Examples
    --------
    >>> th = np.radians(np.linspace(0.0, 80.0, 20))
    >>> mc = monte_carlo(models.CookTorrance(0.1, 0.5, 0.2), th, sigma=0.01, n_trials=300,
    ...                  rng=np.random.default_rng(0))
    >>> bool(np.all((mc.efficiency > 0.7) & (mc.efficiency < 1.3)))
    True
    """
    if brdf.name not in MODEL_NAMES:
        raise UvbrdfError(
            f"brdf: no univariate estimator for model {brdf.name!r}; use one of "
            f"{', '.join(MODEL_NAMES)}"
        )
    th = np.asarray(theta_h, float)
    y = simulate_univariate(brdf, th, theta_d, sigma=sigma, n_trials=n_trials, rng=rng,
                            channel=channel)
    fresnel = brdf.fresnel if isinstance(brdf, models.CookTorrance) else "constant"
    fit = identify.fit_batch(brdf.name, th, y, theta_d, fresnel=fresnel)
    names = PARAM_NAMES[brdf.name]
    wi, wo = half_diff_to_dirs(th, np.full_like(th, theta_d), np.full_like(th, np.pi / 2))
    bound = crb(brdf, wi, wo, sigma, names=names, channel=channel)
    est = np.stack([fit.params[k] for k in names], axis=1)
    mean = est.mean(axis=0)
    emp = est.std(axis=0, ddof=1)
    return MonteCarlo(names, bound.truth, mean, emp, bound.std, bound.std**2 / emp**2,
                      (mean - bound.truth) / bound.std, float(np.mean(fit.identifiable)))
