r"""Optimised sample sets chosen from a training dictionary (the "optimal" strategy of Fig. 3).

After Nielsen et al. (2015), "On optimal, minimal BRDF sampling for reflectance acquisition", and
Xu et al. (2016): bins are chosen greedily to minimise the condition number of the dictionary's
principal components sampled at them (:func:`optimal`), for one training set or for every
leave-one-out fold of a library at once (:func:`optimal_folds`); the result is a
:class:`~uvbrdf.sampling.samples.Samples` like the random strategies'.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.samples import Samples, as_generator, check_grid, valid_bins

__all__ = ["optimal", "optimal_folds"]


def _weighted_gram(dictionary: NDArray, rows: NDArray[np.int64], weights: NDArray | None,
                   atoms: NDArray[np.int64]) -> NDArray[np.float64]:
    """sum_c D_c^T W^2 D_c over the given bins and atoms, streamed in tiles (M, M)."""
    M = atoms.size
    G = np.zeros((M, M))
    for s in range(0, rows.size, 16384):
        r = rows[s:s + 16384]
        X = np.maximum(dictionary[np.ix_(atoms, r)], 0.0).astype(np.float32)   # (M, t, 3)
        if weights is not None:
            X = X * weights[r][None, :, None].astype(np.float32)
        X = X.reshape(M, -1)
        G += (X @ X.T).astype(np.float64)
    return G


def _greedy_condition(X: NDArray[np.float64], G: NDArray[np.float64], K: int, kb: int,
                      shortlist: int) -> NDArray[np.int64]:
    """Greedy minimisation of the condition number of the sampled principal components.

    ``X`` (M, Nc, 3): the (weighted) atoms at the candidate bins; ``G`` (M, M): their Gram
    matrix over the whole table. Returns K candidate positions (into Nc).
    """
    from scipy.linalg import eigh

    M, Nc = X.shape[0], X.shape[1]
    ev, V = eigh(G, subset_by_index=[M - kb, M - 1])                   # top kb, ascending
    ev, V = np.maximum(ev[::-1], 1e-300), V[:, ::-1]
    Q = (np.ascontiguousarray(X.transpose(1, 2, 0)).reshape(Nc * 3, M) @ V) / np.sqrt(ev)
    chosen: list[int] = []
    avail = np.ones(Nc, dtype=bool)
    for t in range(1, K + 1):
        k = min(t, kb)
        Qf = Q[:, :k]                                                  # (Nc * 3, k)
        Qs = Q.reshape(Nc, 3, kb)[chosen, :, :k].reshape(-1, k)
        SS = Qs.T @ Qs
        eps = 1e-9 * max(np.trace(SS), 1e-300) + 1e-300
        inv = np.linalg.inv(SS + eps * np.eye(k))
        lev = ((Qf @ inv) * Qf).reshape(Nc, 3 * k).sum(axis=1)
        if not avail.any():
            avail[:] = True                  # budget beyond the pool: allow repeats
        lev = np.where(avail, lev, -np.inf)
        n_top = min(shortlist, Nc)
        top = np.argpartition(-lev, n_top - 1)[:n_top]
        top = top[np.isfinite(lev[top])]
        Qt = Q.reshape(Nc, 3, kb)[top, :, :k]
        e = np.linalg.eigvalsh(SS[None] + np.swapaxes(Qt, 1, 2) @ Qt)
        cond = np.sqrt(np.maximum(e[:, -1], 0) / np.maximum(e[:, 0], 1e-300))
        best = int(top[np.lexsort((-lev[top], cond))[0]])
        chosen.append(best)
        avail[best] = False
    return np.asarray(chosen, dtype=np.int64)


def optimal(dictionary: ArrayLike, grid: Grid, n_samples: int, *,
            rng: np.random.Generator | int | None = None, valid: ArrayLike | None = None,
            weights: ArrayLike | None = None, n_candidates: int = 2048,
            n_basis: int | None = None, shortlist: int = 48,
            gram: ArrayLike | None = None, atoms: ArrayLike | None = None,
            interp: str = "nearest") -> Samples:
    r"""An optimised sample set chosen from a training dictionary (after Nielsen et al. 2015).

    Nielsen et al. (2015), "On optimal, minimal BRDF sampling for reflectance acquisition",
    choose directions that minimise the condition number of the dictionary's principal
    components sampled there; Xu et al. (2016) extend it to near-field captures. Here, greedily
    for :math:`t = 1..K`: with :math:`Q_t` the first :math:`\min(t, n_{basis})` principal
    components of the (channel-stacked, optionally ``weights``-weighted) dictionary,
    add the candidate bin that minimises :math:`\kappa(S_t Q_t)`.  Candidates are a random pool
    of ``n_candidates`` valid nodes; the exact condition number is evaluated on the
    ``shortlist`` candidates of largest leverage :math:`q^\top (S^\top S)^{-1} q`.

    Samples sit on grid nodes, so nearest and trilinear reads coincide.

    Parameters
    ----------
    dictionary : array_like, (M, grid.size, 3)
        The training materials (never the material to be recovered).
    grid, n_samples, rng, valid
        As in :func:`univariate`.
    weights : array_like, (grid.size,), optional
        Per-bin weights of the space the recovery works in (e.g. cos theta_i cos theta_o).
    n_candidates, n_basis, shortlist : int
        Candidate pool size, number of principal components (default K), exact-evaluation
        shortlist per step.
    gram : array_like, (M, M), optional
        Precomputed :math:`\sum_c D_c^\top W^2 D_c` over the valid bins and ``atoms`` (saves a
        pass over the table when many folds share one library).
    atoms : array_like of int, optional
        Materials of ``dictionary`` that form the training set (default: all); lets
        leave-one-out folds share one table without copying it.
    interp : str
        Kept for interface symmetry; nodes read identically either way.

    Examples
    --------
    >>> g = Grid(16, 4, 4)
    >>> D = np.random.default_rng(0).uniform(0, 1, (6, g.size, 3))
    >>> S = optimal(D, g, 5, rng=0)
    >>> S.n_samples, len(set(S.index.ravel().tolist()))
    (5, 5)
    """
    grid, rng = check_grid(grid), as_generator(rng)
    D = np.asarray(dictionary)
    if D.ndim != 3 or D.shape[1] != grid.size:
        raise UvbrdfError(f"optimal: dictionary has shape {D.shape}, expected (M, "
                          f"{grid.size}, 3) on grid {grid.shape}")
    atoms = np.arange(D.shape[0]) if atoms is None else np.asarray(atoms, dtype=np.int64)
    if valid is None:
        valid = grid.above_horizon() & valid_bins(D[atoms])
    valid = np.asarray(valid, bool)
    w = None if weights is None else np.asarray(weights, dtype=np.float64)
    rows = np.flatnonzero(valid)
    if rows.size == 0:
        raise UvbrdfError("optimal: no valid bins")
    K = int(n_samples)
    kb = min(K if n_basis is None else int(n_basis), atoms.size)
    G = (_weighted_gram(D, rows, w, atoms) if gram is None
         else np.asarray(gram, dtype=np.float64))
    if G.shape != (atoms.size, atoms.size):
        raise UvbrdfError(f"optimal: gram has shape {G.shape}, expected {(atoms.size,) * 2}")
    cand = rows if rows.size <= n_candidates else np.sort(
        rng.choice(rows, size=n_candidates, replace=False))
    X = np.maximum(D[np.ix_(atoms, cand)], 0.0).astype(np.float64)   # (M, Nc, 3)
    if w is not None:
        X = X * w[cand][None, :, None]
    chosen = _greedy_condition(X, G, K, kb, shortlist)
    idx = cand[chosen]
    i_h, rem = np.divmod(idx, grid.n_theta_d * grid.n_phi_d)
    i_d, i_p = np.divmod(rem, grid.n_phi_d)
    th = grid.theta_h_nodes()[i_h]
    td = grid.theta_d_nodes()[i_d]
    pd = grid.phi_d_nodes()[i_p]
    return Samples("optimal", grid, idx[:, None].astype(np.int64),
                   np.ones((K, 1), np.float32), th, td, pd)


def optimal_folds(dictionary: ArrayLike, grid: Grid, n_samples: int, *,
                  rng: np.random.Generator | int | None = None,
                  valid: ArrayLike | None = None, weights: ArrayLike | None = None,
                  gram: ArrayLike | None = None, n_candidates: int = 2048,
                  n_basis: int | None = None, shortlist: int = 48,
                  progress: bool = False) -> Samples:
    r"""The :func:`optimal` set of every leave-one-out fold: fold ``m`` is chosen from all
    materials but ``m``; the folds share one random candidate pool (gathered once).

    Parameters
    ----------
    dictionary : array_like, (M, grid.size, 3)
    grid, n_samples, rng, valid, weights, n_candidates, n_basis, shortlist
        As in :func:`optimal`.
    gram : array_like, (M, M), optional
        :math:`\sum_c D_c^\top W^2 D_c` of the whole library (each fold drops a row/column).
    progress : bool

    Returns
    -------
    Samples with batch shape (M,).

    Examples
    --------
    >>> g = Grid(16, 4, 4)
    >>> D = np.random.default_rng(0).uniform(0, 1, (5, g.size, 3))
    >>> S = optimal_folds(D, g, 4, rng=0)
    >>> S.index.shape, bool(np.array_equal(S[2].index, optimal(np.delete(D, 2, 0), g, 4,
    ...                                    rng=0).index))
    ((5, 4, 1), True)
    """
    grid, rng = check_grid(grid), as_generator(rng)
    D = np.asarray(dictionary)
    if D.ndim != 3 or D.shape[1] != grid.size:
        raise UvbrdfError(f"optimal_folds: dictionary has shape {D.shape}, expected (M, "
                          f"{grid.size}, 3) on grid {grid.shape}")
    M = D.shape[0]
    valid = (grid.above_horizon() & valid_bins(D)) if valid is None else np.asarray(valid, bool)
    w = None if weights is None else np.asarray(weights, dtype=np.float64)
    rows = np.flatnonzero(valid)
    if rows.size == 0:
        raise UvbrdfError("optimal_folds: no valid bins")
    K = int(n_samples)
    kb = min(K if n_basis is None else int(n_basis), M - 1)
    G = (_weighted_gram(D, rows, w, np.arange(M)) if gram is None
         else np.asarray(gram, dtype=np.float64))
    cand = rows if rows.size <= n_candidates else np.sort(
        rng.choice(rows, size=n_candidates, replace=False))
    X = np.maximum(D[:, cand, :], 0.0).astype(np.float64)
    if w is not None:
        X = X * w[cand][None, :, None]
    idx = np.empty((M, K), dtype=np.int64)
    for m in progress_bar(range(M), desc="optimal sets", show=progress, leave=False):
        atoms = np.delete(np.arange(M), m)
        idx[m] = cand[_greedy_condition(X[atoms], G[np.ix_(atoms, atoms)], K, kb, shortlist)]
    i_h, rem = np.divmod(idx, grid.n_theta_d * grid.n_phi_d)
    i_d, i_p = np.divmod(rem, grid.n_phi_d)
    return Samples("optimal", grid, idx[..., None], np.ones((M, K, 1), np.float32),
                   grid.theta_h_nodes()[i_h], grid.theta_d_nodes()[i_d],
                   grid.phi_d_nodes()[i_p])
