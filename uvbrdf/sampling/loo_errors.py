r"""The shared setup of a leave-one-out evaluation and its relative errors (Sec. 3.2, Fig. 3).

Every fold of :func:`uvbrdf.sampling.loo.leave_one_out` scores a recovery of a held-out material
against its whole table over the bins measured in every material. :func:`prepare` computes what
the folds share once (:class:`LooSetup`: the evaluation bins, their cosine weights and per-metric
Gram matrices of the library); :func:`relative_errors` scores an estimated table,
:func:`gram_errors` and :func:`coef_errors` score dictionary coefficients without reconstructing
the table, and :func:`dictionary_floor` fits the other materials to the whole held-out table (the
lower bound of every sampled method). The metrics (``plain``, ``cosine``, ``log``) are those of
:data:`uvbrdf.common.metrics.BRDF_METRICS`; see :mod:`uvbrdf.sampling.loo`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.common.metrics import BRDF_METRICS, brdf_error_terms
from uvbrdf.common.nnls import nnls_l1_gram
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.samples import bin_cosines, valid_bins

__all__ = [
    "METRICS",
    "HEADLINE",
    "LooSetup",
    "prepare",
    "relative_errors",
    "gram_errors",
    "coef_errors",
    "dictionary_floor",
]

#: Error metrics, in reporting order (:data:`uvbrdf.common.metrics.BRDF_METRICS`).
METRICS: tuple[str, ...] = BRDF_METRICS
#: The metric the chapter leads with and cross-validates lambda on (see the module docstring).
HEADLINE: str = "cosine"

ROW_TILE = 16384


@dataclass(frozen=True)
class LooSetup:
    """What every fold shares: the table, the evaluation bins, per-metric Gram matrices.

    Attributes
    ----------
    table : ndarray, (M, grid.size, 3)
        The library (negative = unmeasured).
    grid : Grid
    names : tuple of str
    rows : ndarray of int64
        Flat indices of the bins measured in every material: the evaluation set.
    cos_w : ndarray, (len(rows),)
        :math:`\\cos\\theta_i\\cos\\theta_o` at those bins.
    grams : dict
        ``"plain"`` and ``"cosine"``: (3, M, M) Gram matrices :math:`D_c^\\top W^2 D_c`.
    """

    table: NDArray[np.float32]
    grid: Grid
    names: tuple[str, ...]
    rows: NDArray[np.int64]
    cos_w: NDArray[np.float64]
    grams: dict[str, NDArray[np.float64]]

    @property
    def n_materials(self) -> int:
        return int(self.table.shape[0])

    def weights(self, metric: str) -> NDArray[np.float64] | None:
        """Per-row weights of a metric's (linear) norm: None for plain, cos for the others."""
        if metric == "plain":
            return None
        if metric in ("cosine", "log"):
            return self.cos_w
        raise UvbrdfError(f"unknown metric {metric!r}; use one of {METRICS}")

    def bin_weights(self, space: str) -> NDArray[np.float64] | None:
        """Full-grid weights (grid.size,) of a fitting space (None = plain)."""
        if space == "plain":
            return None
        w = np.zeros(self.grid.size)
        w[self.rows] = self.cos_w
        return w


def prepare(table: ArrayLike, grid: Grid, names: list[str] | tuple[str, ...] | None = None, *,
            progress: bool = False) -> LooSetup:
    """Precompute what all leave-one-out folds share (one pass over the table).

    Parameters
    ----------
    table : array_like, (M, grid.size, 3)
        Any tabulated library on ``grid``; negative cells are unmeasured.
    grid : Grid
        The grid the table is stated on.
    names : sequence of str, optional
    progress : bool

    Examples
    --------
    >>> g = Grid(6, 3, 3)
    >>> T = np.random.default_rng(0).uniform(0, 1, (4, g.size, 3)).astype(np.float32)
    >>> s = prepare(T, g)
    >>> s.grams["plain"].shape, s.rows.size == int(g.above_horizon().sum())
    ((3, 4, 4), True)
    """
    if not isinstance(grid, Grid):
        raise UvbrdfError("prepare: grid must be a uvbrdf.brdf.grid.Grid "
                          "(see uvbrdf.brdf.grid.as_grid)")
    T = np.asarray(table)
    if T.ndim != 3 or T.shape[1] != grid.size or T.shape[2] != 3:
        raise UvbrdfError(f"prepare: table has shape {T.shape}, expected (M, {grid.size}, 3) "
                          f"for grid {grid.shape}")
    M = T.shape[0]
    if M < 2:
        raise UvbrdfError("prepare: leave-one-out needs at least 2 materials")
    T = T.astype(np.float32, copy=False)
    names = tuple(names) if names is not None else tuple(f"material-{i}" for i in range(M))
    if len(names) != M:
        raise UvbrdfError(f"prepare: {len(names)} names for {M} materials")
    ok = valid_bins(T) & grid.above_horizon()
    rows = np.flatnonzero(ok)
    if rows.size == 0:
        raise UvbrdfError("prepare: no bin is measured in every material")
    ci, co = bin_cosines(grid)
    cw = (ci * co)[rows]
    grams = {k: np.zeros((3, M, M)) for k in ("plain", "cosine")}
    for s in progress_bar(range(0, rows.size, ROW_TILE), show=progress, desc="Gram matrices"):
        r = rows[s:s + ROW_TILE]
        for c in range(3):
            X = np.maximum(T[:, r, c], 0.0).astype(np.float64)          # (M, t)
            grams["plain"][c] += X @ X.T
            X *= cw[s:s + ROW_TILE]
            grams["cosine"][c] += X @ X.T
    return LooSetup(T, grid, names, rows, cw, grams)


def relative_errors(setup: LooSetup, estimate: ArrayLike, material: int | ArrayLike,
                    metrics: tuple[str, ...] = METRICS) -> NDArray[np.float64]:
    """Relative errors of full tables against library materials, over ``setup.rows``.

    Parameters
    ----------
    setup : LooSetup
    estimate : array_like, (B, grid.size, 3) or (grid.size, 3)
        Estimated tables (negative cells count as 0).
    material : int or array_like of int, (B,)
        The library index each estimate is compared with.
    metrics : tuple of str

    Returns
    -------
    ndarray, (B, len(metrics)) (or (len(metrics),) for one table)

    Examples
    --------
    >>> g = Grid(6, 3, 3)
    >>> T = np.random.default_rng(0).uniform(0, 1, (3, g.size, 3)).astype(np.float32)
    >>> s = prepare(T, g)
    >>> relative_errors(s, T[1], 1).tolist(), relative_errors(s, 0 * T[1], 1).tolist()
    ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0])
    """
    E = np.asarray(estimate)
    single = E.ndim == 2
    if single:
        E = E[None]
    mat = np.broadcast_to(np.asarray(material, dtype=np.int64), (E.shape[0],))
    num = np.zeros((E.shape[0], len(metrics)))
    den = np.zeros((E.shape[0], len(metrics)))
    for s in range(0, setup.rows.size, ROW_TILE):
        r = setup.rows[s:s + ROW_TILE]
        est = np.maximum(E[:, r, :].astype(np.float64), 0.0)
        tru = np.maximum(setup.table[mat][:, r, :].astype(np.float64), 0.0)
        dn, dd = brdf_error_terms(est, tru, setup.cos_w[s:s + ROW_TILE], metrics)
        num += dn
        den += dd
    out = np.sqrt(num / np.maximum(den, 1e-300))
    return out[0] if single else out


def gram_errors(setup: LooSetup, coef: ArrayLike, material: ArrayLike, metric: str
                ) -> NDArray[np.float64]:
    r"""Relative error of :math:`D c` against material ``material`` from the Gram matrices.

    :math:`\lVert W(Dc - \rho_m)\rVert^2 = c^\top G c - 2 c^\top G_{:,m} + G_{mm}` per channel,
    so no table is reconstructed (``plain`` and ``cosine`` only).

    Parameters
    ----------
    coef : array_like, (..., M, 3)
        Abundances over the whole library (held-out atoms carry 0).
    material : array_like of int, (...)
    metric : {"plain", "cosine"}

    Examples
    --------
    >>> g = Grid(6, 3, 3)
    >>> T = np.random.default_rng(0).uniform(0, 1, (3, g.size, 3)).astype(np.float32)
    >>> s = prepare(T, g)
    >>> c = np.zeros((3, 3)); c[2] = 1.0                 # D c = material 2
    >>> round(float(gram_errors(s, c, 2, "cosine")), 6), float(gram_errors(s, 0 * c, 0, "plain"))
    (0.0, 1.0)
    """
    if metric not in setup.grams:
        raise UvbrdfError(f"gram_errors: metric must be one of {sorted(setup.grams)}")
    G = setup.grams[metric]                                  # (3, M, M)
    c = np.asarray(coef, dtype=np.float64)
    m = np.broadcast_to(np.asarray(material, dtype=np.int64), c.shape[:-2])
    cc = np.moveaxis(c, -1, -2)                              # (..., 3, M)
    Gc = np.einsum("cij,...cj->...ci", G, cc)
    quad = (cc * Gc).sum(axis=(-2, -1))
    cross = np.take_along_axis(Gc, m[..., None, None], axis=-1)[..., 0].sum(-1)
    diag = np.einsum("cii->ci", G)                           # (3, M)
    gmm = diag[:, m].sum(0)
    return np.sqrt(np.maximum(quad - 2 * cross + gmm, 0.0) / np.maximum(gmm, 1e-300))


def coef_errors(setup: LooSetup, coef: ArrayLike, material: ArrayLike,
                metrics: tuple[str, ...] = METRICS) -> NDArray[np.float64]:
    """Errors of :math:`D c` in every metric: Gram matrices where possible, else one streamed
    reconstruction (``log``).

    Parameters
    ----------
    coef : array_like, (B, M, 3)
    material : array_like of int, (B,)

    Returns
    -------
    ndarray, (B, len(metrics))

    Examples
    --------
    >>> g = Grid(6, 3, 3)
    >>> T = np.random.default_rng(0).uniform(0, 1, (3, g.size, 3)).astype(np.float32)
    >>> s = prepare(T, g)
    >>> c = np.zeros((1, 3, 3)); c[0, 0] = 0.5
    >>> e = coef_errors(s, c, [0])          # half of material 0: 0.5 in the linear metrics
    >>> np.round(e[0, :2], 6).tolist(), bool(0.4 < e[0, 2] < 0.5)   # log1p is concave
    ([0.5, 0.5], True)
    """
    c = np.asarray(coef, dtype=np.float64)
    mat = np.asarray(material, dtype=np.int64)
    out = np.zeros((c.shape[0], len(metrics)))
    stream = [k for k, m in enumerate(metrics) if m not in setup.grams]
    for k, m in enumerate(metrics):
        if m in setup.grams:
            out[:, k] = gram_errors(setup, c, mat, m)
    if stream:
        sm = tuple(metrics[k] for k in stream)
        num = np.zeros((c.shape[0], len(sm)))
        den = np.zeros((c.shape[0], len(sm)))
        c32 = np.ascontiguousarray(c.transpose(2, 0, 1).astype(np.float32))    # (3, B, M)
        used, inv, counts = np.unique(mat, return_inverse=True, return_counts=True)
        # problems grouped by material in equal runs (the harness's layout): broadcast, no gather
        T = int(counts[0])
        blocks = bool(np.all(counts == T) and np.array_equal(mat, np.repeat(used, T)))
        for s in range(0, setup.rows.size, ROW_TILE // 4):
            r = setup.rows[s:s + ROW_TILE // 4]
            cw = setup.cos_w[s:s + ROW_TILE // 4].astype(np.float32)
            X = np.ascontiguousarray(np.maximum(setup.table[:, r, :], 0.0).transpose(2, 0, 1))
            est = c32 @ X                                                      # (3, B, t)
            for k, mname in enumerate(sm):
                if mname != "log":  # pragma: no cover - only log is streamed today
                    raise UvbrdfError(f"coef_errors: cannot stream metric {mname!r}")
                tru = np.log1p(X[:, used, :] * cw)                             # (3, U, t)
                np.maximum(est, 0.0, out=est)
                est *= cw
                np.log1p(est, out=est)
                if blocks:
                    d = est.reshape(3, used.size, T, -1)
                    d -= tru[:, :, None, :]
                else:
                    est -= tru[:, inv, :]
                num[:, k] += np.einsum("cbt,cbt->b", est, est)
                den[:, k] += np.einsum("cut,cut->u", tru, tru)[inv]
        out[:, stream] = np.sqrt(num / np.maximum(den, 1e-300))
    return out


def dictionary_floor(setup: LooSetup, metric: str = HEADLINE) -> NDArray[np.float64]:
    r"""Leave-one-out best fits :math:`\min_{c\ge0}\lVert W(D_{-m}c - \rho_m)\rVert` of every
    material by the others, on the whole table (the bound for any sampled method).

    Solved on the shared Gram matrix (:func:`uvbrdf.common.nnls.nnls_l1_gram` with the held-out
    atom disallowed).  Returns the abundances (M, M, 3) (zero on the diagonal).

    Examples
    --------
    >>> g = Grid(6, 3, 3)
    >>> T = np.random.default_rng(0).uniform(0, 1, (3, g.size, 3)).astype(np.float32)
    >>> T[2] = 0.5 * T[0] + 0.25 * T[1]
    >>> c = dictionary_floor(prepare(T, g), "plain")
    >>> np.round(c[2, :, 0], 4).tolist()
    [0.5, 0.25, 0.0]
    """
    G = setup.grams[metric]
    M = setup.n_materials
    allowed = ~np.eye(M, dtype=bool)
    c = np.zeros((M, M, 3))
    for ch in range(3):
        c[:, :, ch] = nnls_l1_gram(G[ch], G[ch], 0.0, allowed=allowed, ridge=1e-12)
    return c
