r"""Priors that make univariate recovery transfer beyond the dictionary's database.

Eq. (3) of Hui et al. (2017) recovers :math:`\hat\rho = D\hat{\mathbf c}` from samples of one
slice of the BRDF. On the univariate slice (:math:`\theta_d = \phi_d = 0`) two atoms with the
same collocated slice are indistinguishable however they behave at grazing :math:`\theta_d`,
and Eq. (3) has no reason to prefer the one that stays bounded there. Inside one database the
atoms' grazing behaviour is shared, so this rarely matters; on a material from another database
the selected combination can explode in the unseen corner (a quarter of univariate trials worse
than predicting zero). The options here control that extrapolation; each is a ``prior`` of
:func:`uvbrdf.sampling.recover.recover` and of the harnesses of :mod:`uvbrdf.sampling.transfer`:

* ``"none"`` -- Eq. (3) as the paper writes it (the reference, and the default).
* ``"analytic"`` -- the dictionary is replaced by physically based atoms
  (:func:`analytic_atoms`): a Lambertian term and GGX microfacet lobes (Walter et al. 2007)
  with Schlick's Fresnel (Schlick 1994) at several roughnesses. Schlick's Fresnel is linear in
  :math:`F_0`, so the two lobes :math:`F_0 = 1` and :math:`F_0 = 0` span every :math:`F_0 \in
  [0, 1]`: a non-negative combination is a sum of physically plausible microfacet lobes whose
  grazing behaviour (Fresnel rise, shadowing) is fixed by physics, not by the dictionary. This
  is the simple fallback.
* ``"hybrid"`` -- dictionary atoms and the analytic atoms together.
* ``"unseen-energy"`` -- Eq. (3) with a weighted :math:`\ell_1` whose weight on atom :math:`j`
  grows with the share of its energy the samples do not see,
  :math:`w_j = \min\{(r_j/\tilde r)^p, w_{\max}\}`,
  :math:`r_j = \lVert W D_j\rVert / \lVert W P D_j\rVert` (:func:`unseen_energy_weights`;
  :math:`W` = :math:`\cos\theta_i\cos\theta_o`, :math:`P` the restriction to the
  :math:`\theta_h` lines the samples lie on -- for univariate samples the whole collocated
  slice, :func:`seen_norms` -- and :math:`\tilde r` the median over the allowed atoms).
  The penalty :math:`\lambda\sum_j w_j c_j` then charges the energy the recovery puts where
  it was not measured: atoms that match the collocated slice but carry huge grazing lobes
  need large evidence to enter.
* ``"robust"`` -- ``hybrid`` with the ``unseen-energy`` weights
  (:attr:`PriorParams.robust_alpha`): the option that removes (nearly) every failed trial of
  cross-library recovery in both directions between ``merl-nbrdf`` and ``synthetic``
  (chapter 02), at a cost on the in-database median.
* ``"gated"`` -- Eq. (3), unless its recovered energy :math:`\lVert W D\hat{\mathbf c}\rVert`
  exceeds :data:`GATE` times the ``robust`` recovery's; then ``robust`` (an ensemble that
  keeps Eq. (3) where it is sane and falls back where it explodes).
* ``"fit"`` -- no dictionary: a non-linear log-space fit of an analytic model to the samples
  (:func:`fit_microfacet`), as Sec. 3.1 says the univariate slice identifies one: a Lambertian
  term plus one or two GGX lobes (Walter et al. 2007; Smith shadowing) whose roughnesses are
  searched over :data:`ANALYTIC_ALPHAS`, with Schlick's Fresnel (at :math:`\theta_d = 0` it is
  the lobe's amplitude :math:`F_0`, the paper's Eq. 1-2 reduction), fitted by Gauss-Newton
  iterations of :math:`\sum_i(\ln(1+\kappa_i y_i) - \ln(1+\kappa_i f_i))^2`. The number of
  lobes is chosen per problem by a held-out criterion on the samples themselves
  (:func:`fold_errors`) and the grazing Fresnel rise (:attr:`PriorParams.fresnel`: 0 = the
  collocated :math:`F = F_0` kept at every :math:`\theta_d`, 1 = Schlick with unit specular
  coverage) is a parameter chosen without the targets
  (:func:`uvbrdf.sampling.transfer.choose_parameters`).
* ``"select"`` -- an ensemble: per problem, the member of :attr:`PriorParams.members`
  (default Eq. 3, ``robust`` and ``fit``) with the smallest :math:`K`-fold held-out log error
  on the problem's own samples (:func:`fold_errors`, :attr:`PriorParams.folds` folds), refitted
  on all samples (``fit``'s held-out error is that of the lobe count it chose, from the same
  folds). The choice never sees the target beyond its samples.
* ``"safe"`` -- the default for a material that may come from anywhere: a weighted mean of
  Eq. (3), ``fit`` and ``robust``, each with its recovered cosine-weighted energy capped at
  :attr:`PriorParams.safe_gate` times the least energetic member's (the most conservative
  extrapolation to where the samples do not look). Per recovery, each member's share follows a
  check on its own samples: with :math:`h_m` its :math:`K`-fold held-out log error
  (:func:`fold_errors`, the check ``select`` uses), the share is :math:`w_m \propto
  \max(h_m, h_{\min})^{-\kappa}` (:attr:`PriorParams.safe_power` :math:`\kappa`; the
  combination weights of Stock & Watson 2004, between the equal weights of :math:`\kappa = 0`
  and the inverse mean squared errors of Bates & Granger 1969 at :math:`\kappa = 1`;
  :math:`h_{\min}` the floor :data:`SAFE_FLOOR` of RMS log residual, below which two
  recoveries both fit their samples and their ratio says nothing). So a recovery whose
  dictionary span predicts its held-out samples keeps most of Eq. (3), and one whose samples
  Eq. (3) does not fit moves to ``fit`` and ``robust``. Each member fails on different
  materials (Eq. 3 where its atoms explode at grazing, ``fit`` where a lobe is mis-chosen,
  ``robust`` where the weights over-penalise), so their capped mean is rarely worse than
  predicting zero, and it keeps part of Eq. (3)'s in-database accuracy. The cap is taken
  against the least energetic member and not against the members' median because two members
  can explode on the same samples (Eq. 3 and ``fit`` on one stray sample at large
  :math:`\theta_h`, Eq. 3 and ``robust`` on a grazing lobe the samples cannot see), and then
  the median explodes with them. Its parameters are chosen inside the dictionary
  (:func:`uvbrdf.sampling.transfer.choose_parameters` with ``on="cluster"``: safe under
  leave-one-cluster-out first, then the in-database median).

Every parameter of the options (penalties, gate, weight exponent and cap, Fresnel rise,
lobes) is a field of :class:`PriorParams`; the module constants are its defaults, and
:func:`uvbrdf.sampling.transfer.choose_parameters` picks them by a declared procedure (on a
declared half of the targets, or by leave-one-out inside the dictionary's own library) rather
than on the runs they are reported on. Which option to use for materials from another
database is chosen the same way (:func:`uvbrdf.sampling.transfer.recommend` on the declared
half); measured in chapter 02: ``fit`` with the full Schlick rise from the MERL networks to
the synthetic library, ``robust`` the other way; inside one database Eq. (3) stays the best,
so it stays the default.

Also measured and not kept: a low-dimensional log-space model in the manner of Nielsen et al.
(2015) -- the mean and leading principal components of :math:`\ln(1+\rho\cos\theta_i
\cos\theta_o)` over the dictionary, fitted to the 20 univariate samples by ridge-regularised
least squares -- transferred worse than Eq. (3) in both directions (cosine medians 0.92-0.98
from merl-nbrdf to synthetic and 1.3-2.0 the other way with 3-10 components, 38-51 % of
trials worse than predicting zero): with the slice alone the components' grazing extrapolation
is as unconstrained as the atoms'.

The dictionary options stay exact non-negative least-squares problems
(:func:`uvbrdf.sampling.recover.nnls_l1`); ``fit`` solves exact NNLS problems of at most three
columns inside its Gauss-Newton iterations; none looks at the material being recovered beyond
its samples.

References: B. Walter, S. Marschner, H. Li, K. Torrance, "Microfacet models for refraction
through rough surfaces", EGSR 2007; C. Schlick, "An inexpensive BRDF model for physically-based
rendering", CGF 13(3), 1994; A. Ngan, F. Durand, W. Matusik, "Experimental analysis of BRDF
models", EGSR 2005 (microfacet fits to MERL with a cosine-weighted error); J. M. Bates,
C. W. J. Granger, "The combination of forecasts", Operational Research Quarterly 20(4), 1969;
J. H. Stock, M. W. Watson, "Combination forecasts of output growth in a seven-country data
set", Journal of Forecasting 23(6), 2004.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass
from typing import Any, TypedDict

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.models import GGX
from uvbrdf.common.nnls import nnls_l1
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.penalty import lambda_rule
from uvbrdf.sampling.samples import Samples

__all__ = [
    "PRIORS",
    "PriorParams",
    "fit_microfacet",
    "fold_errors",
    "ANALYTIC_ALPHAS",
    "ROBUST_ALPHA",
    "GATE",
    "analytic_atoms",
    "uses_analytic",
    "unseen_energy_weights",
    "line_norms",
    "seen_norms",
    "solve_prior",
]

Array = NDArray[np.float64]

#: The recovery options, the paper's Eq. (3) first.
PRIORS: tuple[str, ...] = ("none", "analytic", "hybrid", "unseen-energy", "robust", "gated",
                           "fit", "select", "safe")
#: GGX roughnesses of :func:`analytic_atoms` (log-spaced, mirror-like to matte).
ANALYTIC_ALPHAS: tuple[float, ...] = tuple(float(a) for a in np.geomspace(0.005, 0.7, 10))
#: Default dimensionless penalty of the ``robust`` and ``unseen-energy`` options (0 would switch
#: the weights off); :func:`uvbrdf.sampling.transfer.choose_parameters` chooses it per dictionary.
ROBUST_ALPHA: float = 1e-3
#: Energy ratio above which ``gated`` replaces Eq. (3) by ``robust``.
GATE: float = 1.6
#: Exponent p and cap w_max of the unseen-energy weights.
UNSEEN_POWER: float = 2.0
UNSEEN_CAP: float = 30.0
#: ``safe``: cap of each member's recovered energy, in units of the least energetic member's.
SAFE_GATE: float = 1.4
#: ``safe``: exponent :math:`\kappa` of the members' shares :math:`w_m \propto h_m^{-\kappa}`
#: (0: equal thirds; 1: inverse held-out squared error).
SAFE_POWER: float = 0.25
#: ``safe``: RMS held-out log residual below which a recovery counts as fitting its samples
#: (1 %: the held-out errors are floored there before they weight the members).
SAFE_FLOOR: float = 0.01


@dataclass(frozen=True)
class PriorParams:
    """The parameters of the recovery options (defaults: the module constants).

    Attributes
    ----------
    robust_alpha : float
        Dimensionless penalty of ``unseen-energy``, ``robust`` and ``gated``'s fallback.
    gate : float
        Energy ratio of ``gated``.
    power, cap : float
        Exponent p and cap w_max of :func:`unseen_energy_weights`.
    fresnel : float in [0, 1]
        Grazing Fresnel rise of ``fit`` (:func:`fit_microfacet`).
    lobes : int, 1 or 2
        Most GGX lobes ``fit`` may use (the number is chosen per problem by held-out error).
    folds : int
        Sample folds of the held-out criterion of ``fit`` (lobes) and ``select``.
    members : tuple of str
        The options ``select`` chooses among.
    safe_gate, safe_power : float
        ``safe``'s energy cap and the exponent of its members' held-out weights
        (:data:`SAFE_GATE`, :data:`SAFE_POWER`).

    Examples
    --------
    >>> PriorParams().robust_alpha == ROBUST_ALPHA, PriorParams(gate=2.0).gate
    (True, 2.0)
    >>> PriorParams(lobes=3)
    Traceback (most recent call last):
    ...
    uvbrdf.errors.UvbrdfError: PriorParams: lobes must be 1 or 2, got 3
    """

    robust_alpha: float = ROBUST_ALPHA
    gate: float = GATE
    power: float = UNSEEN_POWER
    cap: float = UNSEEN_CAP
    fresnel: float = 0.0
    lobes: int = 2
    folds: int = 5
    members: tuple[str, ...] = ("none", "robust", "fit")
    safe_gate: float = SAFE_GATE
    safe_power: float = SAFE_POWER

    def __post_init__(self) -> None:
        if not (self.safe_gate > 0 and 0 <= self.safe_power <= 4):
            raise UvbrdfError(f"PriorParams: safe_gate > 0 and safe_power in [0, 4] needed, got "
                              f"{self.safe_gate} and {self.safe_power}")
        if not (self.robust_alpha >= 0 and self.gate > 0 and self.cap >= 1 and self.power >= 0):
            raise UvbrdfError(f"PriorParams: robust_alpha, power >= 0, gate > 0 and cap >= 1 "
                              f"needed, got {self}")
        if not 0.0 <= self.fresnel <= 1.0:
            raise UvbrdfError(f"PriorParams: fresnel must be in [0, 1], got {self.fresnel}")
        if self.lobes not in (1, 2):
            raise UvbrdfError(f"PriorParams: lobes must be 1 or 2, got {self.lobes}")
        if self.folds < 2:
            raise UvbrdfError(f"PriorParams: folds must be >= 2, got {self.folds}")
        bad = [m for m in self.members if m not in PRIORS or m in ("select", "safe")]
        if not self.members or bad:
            raise UvbrdfError(f"PriorParams: members must be options of {PRIORS[:-2]}, got "
                              f"{self.members}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (for result files).

        Examples
        --------
        >>> PriorParams().to_dict()["fresnel"]
        0.0
        """
        d = asdict(self)
        d["members"] = list(self.members)
        return d


def uses_analytic(prior: str) -> bool:
    """Whether an option appends the analytic atoms to the dictionary.

    Examples
    --------
    >>> [uses_analytic(p) for p in PRIORS]
    [False, True, True, False, True, True, True, True, True]
    """
    _check_prior(prior)
    return prior in ("analytic", "hybrid", "robust", "gated", "fit", "select", "safe")


def _check_prior(prior: str) -> None:
    if prior not in PRIORS:
        raise UvbrdfError(f"prior must be one of {PRIORS}, got {prior!r}")


def analytic_atoms(grid: Grid, alphas: tuple[float, ...] = ANALYTIC_ALPHAS, *,
                   rows: ArrayLike | None = None) -> tuple[tuple[str, ...], NDArray[np.float32]]:
    r"""Physically based atoms: a Lambertian :math:`1/\pi` and GGX lobes at two Fresnel ends.

    Atom ``ggx-a<alpha>-F1`` is :math:`F D G_1 G_1 / (4\cos\theta_i\cos\theta_o)` with
    :math:`F = 1`, ``-F0`` the same with :math:`F = (1-\cos\theta_d)^5` (Walter et al. 2007,
    Eqs. 33-34; Schlick's :math:`F = F_0 + (1-F_0)(1-\cos\theta_d)^5` is their combination with
    weights :math:`F_0` and :math:`1-F_0`). Grey (equal in R, G, B); zero below the horizon.

    Parameters
    ----------
    grid : Grid
    alphas : tuple of float
        GGX roughnesses.
    rows : array_like of int, optional
        Only these flat grid indices (default: every node).

    Returns
    -------
    names : tuple of str
    table : ndarray, (1 + 2 len(alphas), n_rows, 3), float32

    Examples
    --------
    >>> names, T = analytic_atoms(Grid(8, 4, 4), (0.3,))
    >>> names
    ('lambert', 'ggx-a0.3-F1', 'ggx-a0.3-F0')
    >>> bool(np.isclose(T[0, 0, 0], 1 / np.pi))
    True
    >>> bool(np.isclose(T[1, 0, 0], 1 / (4 * np.pi * 0.09)))     # D(0) G G / 4 at alpha = 0.3
    True
    >>> float(T[2, 0, 0])              # F = (1 - cos 0)^5 = 0 at theta_d = 0
    0.0
    """
    if not isinstance(grid, Grid):
        raise UvbrdfError("analytic_atoms: grid must be a uvbrdf.brdf.grid.Grid")
    if len(alphas) == 0 or any(not (0 < a < 10) for a in alphas):
        raise UvbrdfError(f"analytic_atoms: alphas must be roughnesses in (0, 10), got {alphas}")
    th, td, pd = grid.angles()
    up = grid.above_horizon()
    if rows is not None:
        r = np.asarray(rows, dtype=np.int64)
        th, td, pd, up = th[r], td[r], pd[r], up[r]
    names = ["lambert"]
    out = [np.where(up, 1.0 / np.pi, 0.0)]
    for a in alphas:
        for f0 in (1.0, 0.0):
            v = GGX(rho_d=0.0, F0=f0, alpha=float(a)).eval_angles(th, td, pd)[..., 0]
            out.append(np.where(up, v, 0.0))
            names.append(f"ggx-a{a:.3g}-F{int(f0)}")
    table = np.repeat(np.stack(out)[:, :, None], 3, axis=2).astype(np.float32)
    return tuple(names), table


def unseen_energy_weights(seen: ArrayLike, whole: ArrayLike, *, allowed: ArrayLike | None = None,
                          power: float = UNSEEN_POWER, cap: float = UNSEEN_CAP) -> Array:
    r"""Weights :math:`w_j = \min\{(r_j/\tilde r)^p, w_{\max}\}` of the ``unseen-energy`` prior.

    :math:`r_j = \lVert W D_j\rVert / \lVert W S D_j\rVert`: the atom's whole-table norm over its
    norm on the samples, both cosine-weighted; :math:`\tilde r` is the median over the allowed
    atoms, so the weights are scale-free (the median atom has weight 1). Atoms the samples do not
    see at all get the cap.

    Parameters
    ----------
    seen : array_like, (..., n)
        :math:`\lVert W S D_j\rVert` per problem and atom.
    whole : array_like, broadcastable to (..., n)
        :math:`\lVert W D_j\rVert`.
    allowed : array_like of bool, broadcastable to (..., n), optional
    power, cap : float

    Returns
    -------
    ndarray, (..., n)

    Examples
    --------
    >>> unseen_energy_weights([[1.0, 1.0, 0.5, 0.0]], [1.0, 2.0, 4.0, 1.0]).round(2).tolist()
    [[0.25, 1.0, 16.0, 30.0]]
    """
    seen = np.asarray(seen, dtype=np.float64)
    whole = np.broadcast_to(np.asarray(whole, dtype=np.float64), seen.shape)
    r = np.where(seen > 0, whole / np.maximum(seen, 1e-300), np.inf)
    al = (np.ones(seen.shape, bool) if allowed is None
          else np.broadcast_to(np.asarray(allowed, bool), seen.shape))
    rr = np.where(al & np.isfinite(r), r, np.nan)
    with np.errstate(all="ignore"):
        med = np.nanmedian(rr, axis=-1, keepdims=True) if rr.size else rr
    med = np.where(np.isfinite(med) & (med > 0), med, 1.0)
    with np.errstate(over="ignore", invalid="ignore"):
        w = (r / med) ** power
    return np.minimum(np.where(np.isfinite(w), w, cap), cap)


def line_norms(table: ArrayLike, grid: Grid, weights: ArrayLike | None = None
               ) -> NDArray[np.float64]:
    r"""Squared (weighted) norms of every atom along every :math:`\theta_h` line of the grid.

    A line is the set of nodes with one :math:`(\theta_d, \phi_d)`: line ``l = i_d * n_phi_d +
    i_p``; the univariate slice is line 0.

    Parameters
    ----------
    table : array_like, (n, grid.size, 3); negative cells count as 0.
    grid : Grid
    weights : array_like, (grid.size,), optional
        Per-node weights (e.g. :math:`\cos\theta_i\cos\theta_o`).

    Returns
    -------
    ndarray, (n, n_theta_d * n_phi_d, 3)

    Examples
    --------
    >>> g = Grid(4, 2, 2)
    >>> line_norms(np.ones((1, g.size, 3)), g)[0, :, 0].tolist()     # 4 nodes on each line
    [4.0, 4.0, 4.0, 4.0]
    """
    T = np.maximum(np.asarray(table, dtype=np.float32), 0.0)
    if T.ndim != 3 or T.shape[1:] != (grid.size, 3):
        raise UvbrdfError(f"line_norms: table has shape {T.shape}, expected (n, {grid.size}, 3)")
    nh, L = grid.n_theta_h, grid.n_theta_d * grid.n_phi_d
    out = np.zeros((T.shape[0], L, 3))
    w = None if weights is None else np.asarray(weights, dtype=np.float32).reshape(nh, L)
    for i in range(T.shape[0]):
        X = T[i].reshape(nh, L, 3)
        if w is not None:
            X = X * w[:, :, None]
        out[i] = np.einsum("hlc,hlc->lc", X, X, dtype=np.float64)
    return out


def seen_norms(samples: Samples, lines: ArrayLike) -> NDArray[np.float64]:
    r"""Norm of every atom on the :math:`\theta_h` lines the samples lie on, per problem.

    Parameters
    ----------
    samples : Samples
        Batch shape ``(...)``.
    lines : array_like, (n, n_lines, 3)
        From :func:`line_norms`.

    Returns
    -------
    ndarray, (..., 3, n)

    Examples
    --------
    >>> from uvbrdf.sampling.operators import univariate
    >>> g = Grid(4, 2, 2)
    >>> S = univariate(g, 2, rng=0)
    >>> seen_norms(S, line_norms(np.ones((1, g.size, 3)), g)).ravel().tolist()
    [2.0, 2.0, 2.0]
    """
    Ln = np.asarray(lines, dtype=np.float64)
    g = samples.grid
    L = g.n_theta_d * g.n_phi_d
    if Ln.ndim != 3 or Ln.shape[1] != L:
        raise UvbrdfError(f"seen_norms: lines have shape {Ln.shape}, expected (n, {L}, 3)")
    line = samples.index[..., 0] % L                                   # (..., K)
    batch = line.shape[:-1]
    flat = line.reshape(-1, line.shape[-1])
    mask = np.zeros((flat.shape[0], L))
    np.put_along_axis(mask, flat, 1.0, axis=1)
    s2 = np.einsum("bl,nlc->bcn", mask, Ln)
    return np.sqrt(s2).reshape(batch + (3, Ln.shape[0]))


def _solve_sym(H: Array, b: Array) -> Array:
    """Batched solve of small symmetric systems (1 <= n <= 3) in closed form (adjugate)."""
    n = b.shape[1]
    if n == 1:
        return b / H[:, 0, :1]
    if n == 2:
        a, c, d = H[:, 0, 0], H[:, 0, 1], H[:, 1, 1]
        det = a * d - c * c
        return np.stack([d * b[:, 0] - c * b[:, 1], a * b[:, 1] - c * b[:, 0]], 1) / det[:, None]
    a, bb, c = H[:, 0, 0], H[:, 0, 1], H[:, 0, 2]
    d, e, f = H[:, 1, 1], H[:, 1, 2], H[:, 2, 2]
    A0, B0, C0 = d * f - e * e, c * e - bb * f, bb * e - c * d
    D0, E0, F0 = a * f - c * c, bb * c - a * e, a * d - bb * bb
    det = a * A0 + bb * B0 + c * C0
    x = np.stack([A0 * b[:, 0] + B0 * b[:, 1] + C0 * b[:, 2],
                  B0 * b[:, 0] + D0 * b[:, 1] + E0 * b[:, 2],
                  C0 * b[:, 0] + E0 * b[:, 1] + F0 * b[:, 2]], 1)
    return x / det[:, None]


def _small_nnls(H: Array, b: Array) -> Array:
    r"""Exact :math:`\min_{c\ge0} c^\top H c - 2 b^\top c` for a batch of tiny problems
    (n <= 3 columns) by enumerating the supports: the optimum is the feasible unconstrained
    solution on its own support with the lowest objective."""
    B, n = b.shape
    best = np.zeros((B, n))
    obj = np.zeros(B)
    scale = np.einsum("bii->b", H) * 1e-12 + 1e-300
    H = H + scale[:, None, None] * np.eye(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        for r in range(1, n + 1):
            for sup in itertools.combinations(range(n), r):
                s = list(sup)
                cs = _solve_sym(H[:, s][:, :, s], b[:, s])
                o = -(b[:, s] * cs).sum(1)
                upd = np.all(cs >= 0, axis=1) & (o < obj)
                if upd.any():
                    best[upd] = 0.0
                    best[np.ix_(upd, s)] = cs[upd]
                    obj[upd] = o[upd]
    return best


def fit_microfacet(A: ArrayLike, y: ArrayLike, kappa: ArrayLike, *, lobes: int = 2,
                   fresnel: float = 0.0, iterations: int = 4, exact_lobes: bool = False
                   ) -> Array:
    r"""Log-space fit of a Lambertian term plus one or two GGX lobes to samples (Sec. 3.1).

    The model per channel is

    .. math::
        f = \frac{k_d}{\pi} + \sum_l \frac{F_l(\theta_d)\,D_{\alpha_l} G_1 G_1}
            {4\cos\theta_i\cos\theta_o},\qquad
        F_l = a_l + \gamma\, a_l (1/F_0 - 1)(1-\cos\theta_d)^5,\quad F_0 = \min(1, \textstyle
        \sum_l a_l)

    (Walter et al. 2007 with Schlick's Fresnel; at :math:`\theta_d = 0` the lobe's amplitude
    is :math:`a_l = w_l F_0`, the paper's collocated reduction of Eq. 1, so every parameter is
    identified by univariate samples). :math:`\gamma` (``fresnel``) sets the grazing rise:
    0 keeps :math:`F = F_0` at every :math:`\theta_d`, 1 is Schlick's rise of a surface whose
    microfacets cover it once (:math:`\sum_l w_l = 1`). The roughnesses are searched
    exhaustively over the columns' grid (all single lobes and, with ``lobes=2``, all pairs),
    shared by the three channels; for each the amplitudes :math:`(k_d, a_l) \ge 0` minimise
    :math:`\sum_i (\ln(1+\kappa_i y_i) - \ln(1+\kappa_i f_i))^2` by Gauss-Newton iterations
    whose steps are exact NNLS problems (:func:`_small_nnls`); the best configuration over the
    three channels is kept.

    Parameters
    ----------
    A : array_like, (..., 3, K, 1 + 2 L)
        The samples' reads of :func:`analytic_atoms` (raw, not weighted): the Lambertian
        column, then per roughness the ``F1`` and ``F0`` columns.
    y : array_like, (..., 3, K)
        Raw measurements.
    kappa : array_like, (..., K)
        :math:`\cos\theta_i\cos\theta_o` of each sample.
    lobes : {1, 2}
        At most this many lobes.
    fresnel : float in [0, 1]
        :math:`\gamma`.
    iterations : int
        Gauss-Newton steps.
    exact_lobes : bool
        Only configurations with exactly ``lobes`` lobes (used by the held-out lobe choice).

    Returns
    -------
    c : ndarray, (..., 3, 1 + 2 L), non-negative coefficients of the columns.

    Examples
    --------
    >>> from uvbrdf.brdf.grid import Grid
    >>> from uvbrdf.sampling.operators import univariate
    >>> from uvbrdf.sampling.samples import design_matrix
    >>> g = Grid(32, 8, 8)
    >>> names, T = analytic_atoms(g, (0.05, 0.2, 0.5))
    >>> truth = 0.3 * T[0] + 0.8 * T[3]                 # Lambert + the alpha = 0.2 lobe
    >>> S = univariate(g, 12, rng=0)
    >>> A = np.moveaxis(design_matrix(T, S), -1, -3)    # (3, K, 7)
    >>> y = np.moveaxis(S.apply(truth), -1, -2)
    >>> c = fit_microfacet(A, y, S.cosine_weights(), lobes=1)
    >>> np.round(c[0], 3).tolist()
    [0.3, 0.0, 0.0, 0.8, 0.0, 0.0, 0.0]
    """
    if lobes not in (1, 2):
        raise UvbrdfError(f"fit_microfacet: lobes must be 1 or 2, got {lobes}")
    one, two = _fit_lobes(A, y, kappa, fresnel=fresnel, iterations=iterations, pairs=lobes == 2)
    if lobes == 1:
        return one[0]
    assert two is not None
    if exact_lobes:
        return two[0]
    better = (two[1] < one[1])[..., None, None]
    return np.where(better, two[0], one[0])


def _fit_lobes(A: ArrayLike, y: ArrayLike, kappa: ArrayLike, *, fresnel: float,
               iterations: int, pairs: bool = True
               ) -> tuple[tuple[Array, Array], tuple[Array, Array] | None]:
    """:func:`fit_microfacet`'s search: the best single lobe and the best pair (coefficients
    (..., 3, n) and the log-space objective (...) summed over RGB), from one batched pass."""
    A = np.asarray(A, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    K, n = A.shape[-2], A.shape[-1]
    if A.shape[:-1] != y.shape or y.ndim < 2 or y.shape[-2] != 3 or n < 3 or n % 2 == 0:
        raise UvbrdfError(f"fit_microfacet: A has shape {A.shape} and y {y.shape}; expected "
                          "A (..., 3, K, 1 + 2 L) (the analytic atoms' reads) and y (..., 3, K)")
    kap = np.broadcast_to(np.asarray(kappa, dtype=np.float64)[..., None, :], y.shape)
    L = (n - 1) // 2
    singles = [(i, L) for i in range(L)]                 # L = the padding (zero) lobe
    cfgs = np.array(singles + (list(itertools.combinations(range(L), 2)) if pairs else []),
                    dtype=np.int64)                      # (C, 2)
    batch = y.shape[:-2]
    A3 = A.reshape(-1, K, n)
    Af = np.concatenate([A3, np.zeros(A3.shape[:2] + (2,))], axis=2)  # zero lobe at index L
    yf = np.maximum(y.reshape(-1, K), 0.0)
    kf = kap.reshape(-1, K)[:, :, None]
    P, C = yf.shape[0], cfgs.shape[0]
    ly = np.log1p(kf[:, :, 0] * yf)[:, :, None]
    one = Af[:, :, 1 + 2 * cfgs]                         # (P, K, C, 2) the F1 columns
    zero = Af[:, :, 2 + 2 * cfgs]                        # (P, K, C, 2) the F0 columns
    lam = np.broadcast_to(Af[:, :, :1, None], (P, K, C, 1))
    grazing = fresnel > 0 and bool(np.any(zero))
    f = np.broadcast_to(yf[:, :, None], (P, K, C)).copy()
    beta = np.zeros((P, C))
    c = np.zeros((P, C, 3))
    X = np.concatenate([lam, one], axis=3)               # (P, K, C, 3)
    iu = np.triu_indices(3)
    XX = X[..., iu[0]] * X[..., iu[1]]                   # (P, K, C, 6) column products
    for _ in range(iterations):
        if grazing:
            X = np.concatenate([lam, one + beta[:, None, :, None] * zero], axis=3)
            XX = X[..., iu[0]] * X[..., iu[1]]
        w = kf / (1.0 + kf * f)
        z = f * w + (ly - np.log1p(kf * f))                              # w * (linearised)
        h = np.einsum("pkc,pkcq->pcq", w * w, XX)
        H = np.empty((P, C, 3, 3))
        H[:, :, iu[0], iu[1]] = h
        H[:, :, iu[1], iu[0]] = h
        b = np.einsum("pkci,pkc->pci", X, z * w)
        c = _small_nnls(H.reshape(P * C, 3, 3), b.reshape(P * C, 3)).reshape(P, C, 3)
        f = np.maximum(np.einsum("pkci,pci->pkc", X, c), 0.0)
        if grazing:
            F0 = np.clip(c[:, :, 1:].sum(-1), 1e-6, 1.0)
            beta = fresnel * (1.0 / F0 - 1.0)
    if fresnel > 0 and not grazing:                      # the rise is only extrapolated
        beta = fresnel * (1.0 / np.clip(c[:, :, 1:].sum(-1), 1e-6, 1.0) - 1.0)
    obj = ((ly - np.log1p(kf * f)) ** 2).sum(1).reshape(-1, 3, C).sum(1)        # (P/3, C)

    def best(sel: NDArray[np.int64]) -> tuple[Array, Array]:
        k = sel[np.argmin(obj[:, sel], axis=1)]
        pick = k.repeat(3)
        cp, bp, cf = c[np.arange(P), pick], beta[np.arange(P), pick], cfgs[pick]
        out = np.zeros((P, n + 2))
        out[:, 0] = cp[:, 0]
        for j in range(2):
            np.add.at(out, (np.arange(P), 1 + 2 * cf[:, j]), cp[:, 1 + j])
            np.add.at(out, (np.arange(P), 2 + 2 * cf[:, j]), cp[:, 1 + j] * bp)
        return (out[:, :n].reshape(batch + (3, n)),
                obj[np.arange(obj.shape[0]), k].reshape(batch))

    s1 = best(np.arange(L))
    return s1, (best(np.arange(L, C)) if pairs and C > L else None)


def fold_errors(A: ArrayLike, y: ArrayLike, kappa: ArrayLike, solve: Any, folds: int = 5
                ) -> Array:
    r"""Held-out log error of a recovery on a problem's own samples (:math:`K`-fold).

    Sample :math:`i` is in fold :math:`i \bmod` ``folds``; for each fold the recovery is
    refitted without it (its rows zeroed, which removes them from every least-squares term) and
    scored on it, :math:`\sum_{i\in\text{fold}}\sum_c(\ln(1+\kappa_i y_{ic}) -
    \ln(1+\kappa_i \hat f_{ic}))^2`, summed over folds and channels. The criterion sees only
    the samples; it is how ``fit`` chooses its number of lobes and ``select`` its member.

    Parameters
    ----------
    A : array_like, (..., 3, K, n)
        Raw reads of the columns the recovery uses.
    y : array_like, (..., 3, K)
        Raw measurements.
    kappa : array_like, (..., K)
    solve : callable
        ``solve(keep)`` -> coefficients (..., 3, n) fitted on the samples where the boolean
        ``keep`` (K,) is True.
    folds : int

    Returns
    -------
    ndarray, (...)

    Examples
    --------
    >>> A = np.ones((1, 3, 4, 1)); y = np.full((1, 3, 4), 2.0)
    >>> def mean_fit(keep):
    ...     return (y[..., keep].mean(-1) / 1.0)[..., None]
    >>> fold_errors(A, y, np.ones((1, 4)), mean_fit, folds=2).tolist()     # exact fit
    [0.0]
    """
    A = np.asarray(A, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    K = y.shape[-1]
    kap = np.broadcast_to(np.asarray(kappa, dtype=np.float64)[..., None, :], y.shape)
    ly = np.log1p(kap * np.maximum(y, 0.0))
    err = np.zeros(y.shape[:-2])
    fold = np.arange(K) % folds
    for j in range(min(folds, K)):
        out = fold == j
        c = solve(~out)
        f = np.maximum(np.einsum("...kn,...n->...k", A[..., out, :], c), 0.0)
        err += ((ly[..., out] - np.log1p(kap[..., out] * f)) ** 2).sum((-1, -2))
    return err


class _PriorKwargs(TypedDict):
    """The keyword arguments of :func:`solve_prior` a composite option passes to its members."""

    alpha: ArrayLike
    n_dict: int
    seen: ArrayLike | None
    whole: ArrayLike | None
    energy_gram: ArrayLike | None
    atom_weights: ArrayLike | None
    params: PriorParams | None


class _PriorAllKwargs(_PriorKwargs):
    """:class:`_PriorKwargs` with the mask, the raw samples and the cache."""

    allowed: ArrayLike
    raw: tuple[ArrayLike, ArrayLike, ArrayLike] | None
    cache: dict[str, Array] | None


def solve_prior(A: ArrayLike, y: ArrayLike, prior: str, *, alpha: ArrayLike, allowed: ArrayLike,
                n_dict: int, seen: ArrayLike | None = None, whole: ArrayLike | None = None,
                energy_gram: ArrayLike | None = None, atom_weights: ArrayLike | None = None,
                gate: float | None = None, params: PriorParams | None = None,
                raw: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None,
                cache: dict[str, Array] | None = None) -> Array:
    r"""Solve Eq. (3) under a recovery option of :data:`PRIORS` for a batch of problems.

    The columns are the dictionary atoms (the first ``n_dict``) followed by the analytic atoms
    of :func:`analytic_atoms` when the option uses them.

    Parameters
    ----------
    A : array_like, (..., 3, K, n)
        Sampled atoms :math:`S D`, already weighted by the fit space (per channel).
    y : array_like, (..., 3, K)
        Weighted measurements.
    prior : str
        One of :data:`PRIORS`.
    alpha : float or array_like, broadcastable to (..., 3)
        Dimensionless penalty of :func:`uvbrdf.sampling.penalty.lambda_rule` for ``none`` and
        ``hybrid``; ``unseen-energy``, ``robust`` and ``gated``'s fallback use
        ``params.robust_alpha`` (``analytic`` uses 0: it has few atoms).
    allowed : array_like of bool, broadcastable to (..., 3, n)
        Atoms a problem may use before the option's own selection (e.g. all but the held-out
        material; analytic columns may be marked True, the option decides).
    n_dict : int
        Number of dictionary columns.
    seen : array_like, (..., 3, n), optional
        :math:`\lVert W S D_j\rVert` (needed by the weighted options).
    whole : array_like, broadcastable to (..., 3, n), optional
        :math:`\lVert W D_j\rVert` (needed by the weighted options).
    energy_gram : array_like, (3, n, n), optional
        Cosine-weighted Gram matrix of the atoms (needed by ``gated``).
    atom_weights : array_like, broadcastable to (..., 3, n), optional
        Extra l1 weights (multiplied in).
    gate : float, optional
        Energy ratio of ``gated`` (overrides ``params.gate``).
    params : PriorParams, optional
        The options' parameters (default :class:`PriorParams`).
    raw : tuple (A_raw, y_raw, kappa), optional
        The unweighted reads (..., 3, K, n), measurements (..., 3, K) and the samples'
        :math:`\cos\theta_i\cos\theta_o` (..., K): needed by ``fit`` and ``select``.
    cache : dict, optional
        Solutions already computed for these problems, by option name (filled in): ``gated``
        and ``select`` reuse their members'.

    Returns
    -------
    c : ndarray, (..., 3, n), non-negative.

    Examples
    --------
    >>> A = np.array([[[[1.0, 1.0], [1.0, 1.0]]] * 3])       # two identical atoms on 2 samples
    >>> y = np.ones((1, 3, 2))
    >>> al = np.ones((1, 3, 2), bool)
    >>> solve_prior(A, y, "unseen-energy", alpha=0.0, allowed=al, n_dict=2,
    ...             seen=np.ones((1, 3, 2)), whole=[1.0, 5.0])[0, 0].round(3).tolist()
    [1.0, 0.0]
    """
    _check_prior(prior)
    pp = PriorParams() if params is None else params
    if gate is not None:
        pp = PriorParams(**{**asdict(pp), "gate": float(gate)})
    cache = {} if cache is None else cache
    if prior in cache:
        return cache[prior]
    A = np.asarray(A, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = A.shape[-1]
    if not 0 < n_dict <= n:
        raise UvbrdfError(f"solve_prior: n_dict={n_dict} must be in 1..{n} (the columns of A)")
    al0 = np.broadcast_to(np.asarray(allowed, bool), A.shape[:-2] + (n,))
    al = al0.copy()
    is_dict = np.arange(n) < n_dict
    if uses_analytic(prior) and n == n_dict:
        raise UvbrdfError(f"solve_prior: prior {prior!r} needs the analytic atoms appended to A")
    if not uses_analytic(prior):
        al &= is_dict
    elif prior in ("analytic", "fit"):
        al &= ~is_dict
    extra = (np.ones(al.shape) if atom_weights is None
             else np.broadcast_to(np.asarray(atom_weights, dtype=np.float64), al.shape))

    def solve(mask: NDArray[np.bool_], a: ArrayLike, w: Array, AA: Array = A,
              yy: Array = y) -> Array:
        lam = lambda_rule(AA, yy, a, allowed=mask)[..., None] * w
        return nnls_l1(AA, yy, lam, allowed=mask)

    def weights(mask: NDArray[np.bool_]) -> Array:
        if seen is None or whole is None:
            raise UvbrdfError(f"solve_prior: prior {prior!r} needs seen and whole atom norms")
        return unseen_energy_weights(seen, whole, allowed=mask, power=pp.power,
                                     cap=pp.cap) * extra

    def need_raw() -> tuple[Array, Array, Array]:
        if raw is None:
            raise UvbrdfError(f"solve_prior: prior {prior!r} needs raw=(A_raw, y_raw, kappa)")
        return tuple(np.asarray(r, dtype=np.float64) for r in raw)  # type: ignore[return-value]

    def keep_rows(keep: NDArray[np.bool_]) -> tuple[Array, Array]:
        k = keep.astype(np.float64)
        return A * k[:, None], y * k

    if prior in ("none", "hybrid"):
        c = solve(al, alpha, extra)
    elif prior == "analytic":
        c = solve(al, 0.0, extra)
    elif prior in ("unseen-energy", "robust"):
        c = solve(al, pp.robust_alpha, weights(al))
    elif prior == "gated":
        if energy_gram is None:
            raise UvbrdfError("solve_prior: prior 'gated' needs energy_gram (cosine Gram matrix)")
        G = np.asarray(energy_gram, dtype=np.float64)
        sub_all = _PriorAllKwargs(alpha=alpha, allowed=al0, n_dict=n_dict, seen=seen,
                                  whole=whole, energy_gram=energy_gram,
                                  atom_weights=atom_weights, params=pp, raw=raw, cache=cache)
        c0 = solve_prior(A, y, "none", **sub_all)
        c1 = solve_prior(A, y, "robust", **sub_all)
        e0 = np.einsum("...ci,cij,...cj->...", c0, G, c0)
        e1 = np.einsum("...ci,cij,...cj->...", c1, G, c1)
        pick = (e0 > pp.gate**2 * e1)[..., None, None]
        c = np.where(pick, c1, c0)
    elif prior == "fit":
        Ar, yr, kap = need_raw()
        An = Ar[..., n_dict:]

        fits: dict[bytes, list[Array]] = {}

        def fit(keep: NDArray[np.bool_], lobes: int) -> Array:
            # one batched search gives the best single lobe and the best pair
            key = keep.tobytes()
            if key not in fits:
                k = keep.astype(np.float64)
                one, two = _fit_lobes(An * k[:, None], yr * k, kap, fresnel=pp.fresnel,
                                      iterations=4, pairs=pp.lobes == 2)
                fits[key] = [one[0]] + ([] if two is None else [two[0]])
            out = np.zeros(A.shape[:-2] + (n,))
            out[..., n_dict:] = fits[key][lobes - 1]
            return out

        every = np.ones(y.shape[-1], bool)
        c = fit(every, 1)
        e1 = fold_errors(Ar, yr, kap, lambda kp: fit(kp, 1), pp.folds)
        if pp.lobes == 2:
            c2 = fit(every, 2)
            e2 = fold_errors(Ar, yr, kap, lambda kp: fit(kp, 2), pp.folds)
            two = e2 < e1
            c = np.where(two[..., None, None], c2, c)
            e1 = np.where(two, e2, e1)
        cache["fit:held-out"] = e1
    elif prior == "select":  # the member with the smallest held-out log error on the samples
        Ar, yr, kap = need_raw()
        sub = _PriorKwargs(alpha=alpha, n_dict=n_dict, seen=seen, whole=whole,
                           energy_gram=energy_gram, atom_weights=atom_weights, params=pp)
        errs, sols = [], []
        for m in pp.members:
            sols.append(solve_prior(A, y, m, allowed=al0, raw=raw, cache=cache, **sub))
            # fit leaves its folds' errors at its chosen lobes; safe reuses the others'
            errs.append(_held_out(m, (Ar, yr, kap), allowed=al0, sub=sub, keep_rows=keep_rows,
                                  folds=pp.folds, cache=cache))
        best = np.argmin(np.stack(errs), axis=0)[..., None, None]
        c = np.choose(best, sols)
    else:  # safe: Eq. (3), energy-capped and checked on its samples, averaged with the analytic
        c = _solve_safe(A, y, alpha=alpha, allowed=al0, n_dict=n_dict, seen=seen, whole=whole,
                        energy_gram=energy_gram, atom_weights=atom_weights, params=pp, raw=raw,
                        cache=cache, need_raw=need_raw, keep_rows=keep_rows)
    cache[prior] = c
    return c


def _held_out(member: str, raw: tuple[Array, Array, Array], *, allowed: NDArray[np.bool_],
              sub: _PriorKwargs, keep_rows: Any, folds: int, cache: dict[str, Array]) -> Array:
    """The :math:`K`-fold held-out log error of option ``member`` on its own samples
    (:func:`fold_errors`, each fold refitted without its samples), computed once per recovery
    and left in ``cache["<member>:held-out"]`` (``fit`` leaves its own, at its chosen lobes)."""
    key = f"{member}:held-out"
    if key not in cache:
        Ar, yr, kap = raw

        def refit(keep: NDArray[np.bool_]) -> Array:
            k = keep.astype(np.float64)
            Ak, yk = keep_rows(keep)
            return solve_prior(Ak, yk, member, allowed=allowed,
                               raw=(Ar * k[:, None], yr * k, kap), **sub)

        cache[key] = fold_errors(Ar, yr, kap, refit, folds)
    return cache[key]


def _solve_safe(A: Array, y: Array, *, alpha: ArrayLike, allowed: NDArray[np.bool_], n_dict: int,
                seen: ArrayLike | None, whole: ArrayLike | None,
                energy_gram: ArrayLike | None, atom_weights: ArrayLike | None,
                params: PriorParams, raw: Any, cache: dict[str, Array], need_raw: Any,
                keep_rows: Any) -> Array:
    r""":func:`solve_prior`'s ``safe``: a weighted mean of three recoveries, each safe in its
    own way.

    * Eq. (3), :math:`\mathbf c_0`;
    * ``fit`` (the log-space microfacet fit of Sec. 3.1), :math:`\mathbf c_f`;
    * ``robust`` (dictionary and analytic atoms, unseen-energy weights), :math:`\mathbf c_r`;

    each scaled so that its recovered cosine-weighted energy :math:`\sqrt{\mathbf c^\top G
    \mathbf c}` is at most ``safe_gate`` times the least energetic member's: a combination
    that explodes where the samples do not look (Eq. 3's atoms at grazing, a mis-chosen lobe of
    the fit) is shrunk towards the most conservative extrapolation, never trusted. The members
    fail on different materials, so the mean also divides what remains of each failure.

    The per-recovery check on the samples: with :math:`h_m` the :math:`K`-fold held-out log
    error of member :math:`m` on the recovery's own samples (:func:`fold_errors`; ``fit``'s at
    the lobe count it chose), raised to the floor :math:`h_{\min} = 3K` :data:`SAFE_FLOOR`
    :math:`^2` (an RMS log residual of 1 % per sample and channel, below which a member fits
    its samples), the shares are

    .. math:: w_m = \frac{\max(h_m, h_{\min})^{-\kappa}}{\sum_{m'} \max(h_{m'},
              h_{\min})^{-\kappa}}

    with :math:`\kappa` = ``safe_power``: the forecast-combination weights of Stock & Watson
    (2004), equal weights at :math:`\kappa = 0` and Bates & Granger's (1969) inverse mean
    squared errors at :math:`\kappa = 1`. A member that does not predict its own held-out
    samples (Eq. 3 with a dictionary whose span misses them) hands its share to those that do.
    The shares are left in ``cache["safe:weights"]`` (..., 3: Eq. 3, fit, robust) and the
    held-out errors in ``cache["none:held-out"]``, ``cache["fit:held-out"]`` and
    ``cache["robust:held-out"]``.
    """
    if energy_gram is None:
        raise UvbrdfError("solve_prior: prior 'safe' needs energy_gram (cosine Gram matrix)")
    Ar, yr, kap = need_raw()
    G = np.asarray(energy_gram, dtype=np.float64)
    sub = _PriorKwargs(alpha=alpha, n_dict=n_dict, seen=seen, whole=whole,
                       energy_gram=energy_gram, atom_weights=atom_weights, params=params)
    members = ("none", "fit", "robust")
    cs = [solve_prior(A, y, m, allowed=allowed, raw=raw, cache=cache, **sub) for m in members]
    # below the floor a member fits its samples: a smaller error there says nothing more
    floor = 3 * yr.shape[-1] * SAFE_FLOOR**2
    h = np.stack([np.maximum(_held_out(m, (Ar, yr, kap), allowed=allowed, sub=sub,
                                       keep_rows=keep_rows, folds=params.folds, cache=cache),
                             floor) for m in members], axis=-1)
    w = h ** -params.safe_power
    w /= w.sum(-1, keepdims=True)
    cache["safe:weights"] = w

    def energy(c: Array) -> Array:
        return np.einsum("...ci,cij,...cj->...", c, G, c)

    en = [energy(c) for c in cs]
    ref = np.minimum(np.minimum(en[0], en[1]), en[2])
    out = np.zeros_like(cs[0])
    for k, (c, e) in enumerate(zip(cs, en, strict=True)):
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.minimum(1.0, params.safe_gate * np.sqrt(ref / e))
        out += (w[..., k] * np.where(np.isfinite(scale), scale, 1.0))[..., None, None] * c
    return out
