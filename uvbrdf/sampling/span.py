r"""How far a material's samples lie from a dictionary's span, against materials it never saw.

Eq. (3) of Hui et al. (2017) explains samples :math:`y` by non-negative combinations of the
dictionary's atoms. Its *held-out* residual on the samples themselves (:math:`K`-fold,
:func:`uvbrdf.sampling.priors.fold_errors`: each fold refitted without its samples and scored
on them, in the log space :math:`\ln(1+\kappa y)`) says how well the dictionary's span
predicts samples it was not fitted to. On its own the number has no scale; :func:`span_check`
gives it one by computing the same residual, at the same sample positions, for every
dictionary material recovered

* without itself (leave-one-out: how a material *of the dictionary's database* looks), and
* without its whole cluster (leave-one-cluster-out, :mod:`uvbrdf.sampling.clusters`: how a
  material of a family the dictionary does not hold looks).

A material whose residual exceeds the median of the leave-one-cluster-out residuals lies as
far from the span as a typical unseen material: its recovery extrapolates (the safe option of
:mod:`uvbrdf.sampling.priors` is then the one to trust, and its grazing behaviour comes from
the prior, not from the data).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.priors import fold_errors, solve_prior
from uvbrdf.sampling.samples import Samples, design_matrix

__all__ = ["SpanCheck", "held_out_residual", "span_check"]


@dataclass(frozen=True)
class SpanCheck:
    """Result of :func:`span_check`.

    Attributes
    ----------
    residual : float
        The samples' held-out RMS log residual under Eq. (3) with the whole dictionary.
    in_database, out_of_cluster : ndarray, (M,)
        The same residual for every dictionary material, recovered without itself and
        without its cluster.
    percentile : float
        Share (0-100) of the leave-one-cluster-out residuals below ``residual``.
    unseen : bool
        ``residual`` exceeds the median leave-one-cluster-out residual.
    """

    residual: float
    in_database: NDArray[np.float64]
    out_of_cluster: NDArray[np.float64]
    percentile: float
    unseen: bool

    def message(self) -> str:
        """One line: the residual against the two distributions, and the verdict."""
        med_in = float(np.median(self.in_database))
        med_out = float(np.median(self.out_of_cluster))
        s = (f"distance from the dictionary's span: held-out log residual {self.residual:.4f} "
             f"(median {med_in:.4f} for its own materials, {med_out:.4f} for materials of a "
             f"family it does not hold; above {self.percentile:.0f} % of those)")
        if self.unseen:
            s += ("; WARNING: the material looks unseen, the recovery extrapolates from other "
                  "families (grazing angles especially)")
        return s


def held_out_residual(samples: Samples, y: ArrayLike, dictionary: ArrayLike, *,
                      allowed: ArrayLike | None = None, folds: int = 5) -> NDArray[np.float64]:
    r"""RMS held-out log residual of Eq. (3) on the samples, per problem.

    :math:`\sqrt{E / (3K)}` with :math:`E` the :math:`K`-fold error of
    :func:`uvbrdf.sampling.priors.fold_errors` (log-space fit, :math:`\alpha = 0`).

    Parameters
    ----------
    samples : Samples
        K samples (no batch shape: every problem is read at the same positions).
    y : array_like, (..., K, 3)
    dictionary : array_like, (n, grid.size, 3)
    allowed : array_like of bool, (..., n), optional
    folds : int

    Returns
    -------
    ndarray, (...)

    Examples
    --------
    >>> from uvbrdf.brdf.grid import Grid
    >>> from uvbrdf.sampling.operators import univariate
    >>> g = Grid(16, 4, 4)
    >>> D = np.random.default_rng(0).uniform(0.1, 1, (4, g.size, 3))
    >>> S = univariate(g, 10, rng=0)
    >>> float(held_out_residual(S, S.apply(0.5 * D[0] + D[1]), D)) < 1e-6    # in the span
    True
    """
    if samples.index.ndim != 2:
        raise UvbrdfError("held_out_residual: give one set of samples (no batch shape)")
    D = np.maximum(np.asarray(dictionary, dtype=np.float32), 0.0)
    y = np.asarray(y, dtype=np.float64)
    K = samples.index.shape[0]
    if y.shape[-2:] != (K, 3):
        raise UvbrdfError(f"held_out_residual: y has shape {y.shape}, expected (..., {K}, 3)")
    batch = y.shape[:-2]
    n = D.shape[0]
    Ar = np.broadcast_to(np.moveaxis(design_matrix(D, samples), -1, 0), batch + (3, K, n))
    yr = np.moveaxis(y, -1, -2)                                        # (..., 3, K)
    kap = np.broadcast_to(samples.cosine_weights(), batch + (K,))
    kk = kap[..., None, :]
    w = kk / (1.0 + kk * np.maximum(yr, 0.0))     # fit_weights' "log" weights, any batch
    A = Ar * w[..., None]
    yw = yr * w
    al = (np.ones(batch + (n,), bool) if allowed is None
          else np.broadcast_to(np.asarray(allowed, bool), batch + (n,)))
    al = np.broadcast_to(al[..., None, :], batch + (3, n))

    def refit(keep: NDArray[np.bool_]) -> NDArray[np.float64]:
        k = keep.astype(np.float64)
        return solve_prior(A * k[:, None], yw * k, "none", alpha=0.0, allowed=al, n_dict=n)

    err = fold_errors(Ar, yr, kap, refit, folds)
    return np.sqrt(err / (3 * K))


def span_check(samples: Samples, y: ArrayLike, dictionary: ArrayLike,
               clusters: tuple[str, ...] | list[str], *, folds: int = 5) -> SpanCheck:
    """The samples' held-out residual against the dictionary's own leave-one-out and
    leave-one-cluster-out residuals at the same sample positions.

    Parameters
    ----------
    samples : Samples
        K samples (no batch shape).
    y : array_like, (K, 3)
        The material's measurements.
    dictionary : array_like, (M, grid.size, 3)
    clusters : sequence of str, (M,)
        Cluster label per dictionary material (:func:`uvbrdf.sampling.clusters.
        library_clusters`).
    folds : int

    Returns
    -------
    SpanCheck

    Examples
    --------
    >>> from uvbrdf.brdf.grid import Grid
    >>> from uvbrdf.sampling.operators import univariate
    >>> g = Grid(16, 4, 4)
    >>> D = np.random.default_rng(0).uniform(0.1, 1, (6, g.size, 3))
    >>> S = univariate(g, 10, rng=0)
    >>> chk = span_check(S, S.apply(D[0] + D[3]), D, ["a", "a", "b", "b", "c", "c"])
    >>> chk.unseen, chk.out_of_cluster.shape
    (False, (6,))
    """
    D = np.maximum(np.asarray(dictionary, dtype=np.float32), 0.0)
    M = D.shape[0]
    lab = np.asarray([str(c) for c in clusters])
    if lab.shape != (M,):
        raise UvbrdfError(f"span_check: {lab.size} cluster labels for {M} materials")
    if np.unique(lab).size < 2:
        raise UvbrdfError("span_check: the dictionary has a single cluster")
    own = held_out_residual(samples, np.asarray(y, dtype=np.float64), D, folds=folds)
    ys = np.stack([samples.apply(D[m]) for m in range(M)])              # (M, K, 3)
    eye = np.eye(M, dtype=bool)
    both = np.concatenate([~eye, lab[:, None] != lab[None, :]])        # (2M, M)
    r = held_out_residual(samples, np.concatenate([ys, ys]), D, allowed=both, folds=folds)
    r_in, r_out = r[:M], r[M:]
    res = float(own)
    return SpanCheck(res, r_in, r_out, float(100.0 * (r_out < res).mean()),
                     bool(res > np.median(r_out)))
