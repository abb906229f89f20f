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
* ``"robust"`` -- ``hybrid`` with the ``unseen-energy`` weights (:data:`ROBUST_ALPHA`):
  **the recommended option** for materials from outside the dictionary's database. Measured
  in chapter 02: it removes the failed trials of cross-library recovery in both directions
  between ``merl-nbrdf`` and ``synthetic`` at a cost of a few hundredths on the in-database
  median.
* ``"gated"`` -- Eq. (3), unless its recovered energy :math:`\lVert W D\hat{\mathbf c}\rVert`
  exceeds :data:`GATE` times the ``robust`` recovery's; then ``robust`` (an ensemble that
  keeps Eq. (3) where it is sane and falls back where it explodes).

Also measured and not kept: a low-dimensional log-space model in the manner of Nielsen et al.
(2015) -- the mean and leading principal components of :math:`\ln(1+\rho\cos\theta_i
\cos\theta_o)` over the dictionary, fitted to the 20 univariate samples by ridge-regularised
least squares -- transferred worse than Eq. (3) in both directions (cosine medians 0.92-0.98
from merl-nbrdf to synthetic and 1.3-2.0 the other way with 3-10 components, 38-51 % of
trials worse than predicting zero): with the slice alone the components' grazing extrapolation
is as unconstrained as the atoms'.

All options stay exact non-negative least-squares problems (:func:`uvbrdf.sampling.recover.
nnls_l1`); none looks at the material being recovered beyond its samples.

References: B. Walter, S. Marschner, H. Li, K. Torrance, "Microfacet models for refraction
through rough surfaces", EGSR 2007; C. Schlick, "An inexpensive BRDF model for physically-based
rendering", CGF 13(3), 1994; A. Ngan, F. Durand, W. Matusik, "Experimental analysis of BRDF
models", EGSR 2005 (microfacet fits to MERL with a cosine-weighted error).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.models import GGX
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.samples import Samples

__all__ = [
    "PRIORS",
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
PRIORS: tuple[str, ...] = ("none", "analytic", "hybrid", "unseen-energy", "robust", "gated")
#: GGX roughnesses of :func:`analytic_atoms` (log-spaced, mirror-like to matte).
ANALYTIC_ALPHAS: tuple[float, ...] = tuple(float(a) for a in np.geomspace(0.005, 0.7, 10))
#: Dimensionless penalty of the ``robust`` and ``unseen-energy`` options (measured best over
#: 1e-3 .. 1e-1 on the cross-library runs of chapter 02; 0 would switch the weights off).
ROBUST_ALPHA: float = 1e-3
#: Energy ratio above which ``gated`` replaces Eq. (3) by ``robust``.
GATE: float = 1.6
#: Exponent p and cap w_max of the unseen-energy weights.
UNSEEN_POWER: float = 2.0
UNSEEN_CAP: float = 30.0


def uses_analytic(prior: str) -> bool:
    """Whether an option appends the analytic atoms to the dictionary.

    Examples
    --------
    >>> [uses_analytic(p) for p in PRIORS]
    [False, True, True, False, True, True]
    """
    _check_prior(prior)
    return prior in ("analytic", "hybrid", "robust", "gated")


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


def solve_prior(A: ArrayLike, y: ArrayLike, prior: str, *, alpha: ArrayLike, allowed: ArrayLike,
                n_dict: int, seen: ArrayLike | None = None, whole: ArrayLike | None = None,
                energy_gram: ArrayLike | None = None, atom_weights: ArrayLike | None = None,
                gate: float = GATE) -> Array:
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
        Dimensionless penalty of :func:`uvbrdf.sampling.recover.lambda_rule` for ``none`` and
        ``hybrid``; ``unseen-energy``, ``robust`` and ``gated``'s fallback use
        :data:`ROBUST_ALPHA` (``analytic`` uses 0: it has few atoms).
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
    gate : float
        Energy ratio of ``gated``.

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
    from uvbrdf.common.nnls import nnls_l1
    from uvbrdf.sampling.recover import lambda_rule

    _check_prior(prior)
    A = np.asarray(A, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = A.shape[-1]
    if not 0 < n_dict <= n:
        raise UvbrdfError(f"solve_prior: n_dict={n_dict} must be in 1..{n} (the columns of A)")
    al = np.broadcast_to(np.asarray(allowed, bool), A.shape[:-2] + (n,)).copy()
    is_dict = np.arange(n) < n_dict
    if uses_analytic(prior) and n == n_dict:
        raise UvbrdfError(f"solve_prior: prior {prior!r} needs the analytic atoms appended to A")
    if not uses_analytic(prior):
        al &= is_dict
    elif prior == "analytic":
        al &= ~is_dict
    extra = (np.ones(al.shape) if atom_weights is None
             else np.broadcast_to(np.asarray(atom_weights, dtype=np.float64), al.shape))

    def solve(mask: NDArray[np.bool_], a: ArrayLike, w: Array) -> Array:
        lam = lambda_rule(A, y, a, allowed=mask)[..., None] * w
        return nnls_l1(A, y, lam, allowed=mask)

    def weights(mask: NDArray[np.bool_]) -> Array:
        if seen is None or whole is None:
            raise UvbrdfError(f"solve_prior: prior {prior!r} needs seen and whole atom norms")
        return unseen_energy_weights(seen, whole, allowed=mask) * extra

    if prior == "none" or prior == "hybrid":
        return solve(al, alpha, extra)
    if prior == "analytic":
        return solve(al, 0.0, extra)
    if prior in ("unseen-energy", "robust"):
        return solve(al, ROBUST_ALPHA, weights(al))
    # gated: Eq. (3) on the dictionary, robust where Eq. (3)'s recovered energy explodes
    if energy_gram is None:
        raise UvbrdfError("solve_prior: prior 'gated' needs energy_gram (cosine Gram matrix)")
    G = np.asarray(energy_gram, dtype=np.float64)
    c0 = solve(al & is_dict, alpha, extra)
    c1 = solve(al, ROBUST_ALPHA, weights(al))
    e0 = np.einsum("...ci,cij,...cj->...", c0, G, c0)
    e1 = np.einsum("...ci,cij,...cj->...", c1, G, c1)
    pick = (e0 > gate**2 * e1)[..., None, None]
    return np.where(pick, c1, c0)
