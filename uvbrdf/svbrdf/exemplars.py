r"""Identifying the BRDF exemplars of a sample (Hui et al. 2017, Sec. 4, "Identifying BRDF
exemplars").

The paper solves Eq. (4) with flat normals and the :math:`\ell_1` prior at every pixel, sums the
abundances over the pixels and keeps the K = 10 atoms with the largest sums.  Summed *raw*
abundances are biased: an atom that is dark, or mirror-like and therefore dark at the angles a
capture samples away from its peak, needs a large abundance to explain anything, so it wins the sum
(an independent implementation picked a black obsidian and a chrome first for every sample).  We
therefore work with **energy-normalised atoms**: at every pixel each column of
:math:`B(\mathbf n_0, \mathbf l_p, \mathbf v_p)` is scaled to unit norm over the photos, so an
abundance measures the share of the pixel's signal an atom explains, and every pixel votes with
the *fraction* of its signal each atom explains (dark and bright pixels count alike).  In this
step an atom's abundance is shared by the three channels (the stacked RGB observations are fitted
by whole RGB atoms): with per-channel abundances any diffuse atom explains any diffuse colour and
the atom's colour, the strongest evidence of which material it is, would be thrown away.  The
reconstruction itself then fits per-channel abundances on the K exemplars.

.. math::
    \mathcal C_k = \sum_p \sum_{\text{RGB}} \frac{\tilde c_{pk}\,}{\lVert \mathbf I_p\rVert},\qquad
    \tilde{\mathbf c}_p = \arg\min_{\tilde{\mathbf c}\ge0} \tfrac12\lVert\mathbf I_p - \tilde B_p
    \tilde{\mathbf c}\rVert^2 + \lambda \lVert\mathbf I_p\rVert\,\lVert\tilde{\mathbf c}\rVert_1 .

``method="raw-l1"`` is the paper's rule verbatim (raw abundances summed), kept for comparison.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from uvbrdf.common.nnls import nnls_l1_gram
from uvbrdf.errors import UvbrdfError

__all__ = ["ExemplarSelection", "select_exemplars", "EXEMPLAR_METHODS"]

EXEMPLAR_METHODS = ("l1", "raw-l1")


@dataclass
class ExemplarSelection:
    """The K exemplars chosen from a dictionary of M atoms.

    ``indices`` (K,) into the dictionary, best first; ``scores`` (M,) the selection score of every
    atom (normalised to sum 1); ``method`` and ``lam`` as used.
    """

    indices: NDArray[np.int64]
    scores: NDArray[np.float64]
    method: str
    lam: float
    names: list[str] = field(default_factory=list)


def _l1_fit(gram: NDArray, rhs: NDArray, lam: NDArray | float) -> NDArray[np.float64]:
    r""":math:`\min_{c\ge0}\tfrac12 c^\top G c - b^\top c + \lambda\sum_k c_k` (Eq. 4), per problem.

    The same minimiser as :func:`uvbrdf.common.nnls.nnls_l1_gram` with the penalty doubled (that
    solver's objective is twice this one); the ridge only keeps duplicated atoms definite.
    """
    lam2 = 2.0 * np.asarray(lam, dtype=np.float64)
    return np.asarray(nnls_l1_gram(gram, rhs, lam2, ridge=1e-12, tol=1e-9))


def select_exemplars(
    design: NDArray[np.float32],
    intensity: NDArray[np.float32],
    weight: NDArray[np.float32],
    k: int = 10,
    method: str = "l1",
    lam: float = 0.01,
    names: list[str] | None = None,
    pool_size: int = 32,
    screen_pixels: int = 128,
) -> ExemplarSelection:
    r"""Pick the K exemplars of Eq. (5) from flat-normal fits of the whole dictionary.

    Parameters
    ----------
    design : (P, Q, M, 3) float32
        :math:`B(\mathbf n_0, \mathbf l_p, \mathbf v_p)` of every atom at every sampled pixel for
        the flat normal :math:`\mathbf n_0` (from :func:`uvbrdf.svbrdf.search.design_matrix`).
    intensity : (P, Q, 3), weight : (P, Q)
        Observations and their validity weights.
    k : int
        Number of exemplars (the paper: 10); capped at M.
    method : ``"l1"`` (default; energy-normalised atoms, Eq. 4) or ``"raw-l1"`` (the paper's rule
        verbatim: raw abundances summed, kept for comparison).
    lam : float
        :math:`\ell_1` weight, relative to each pixel's signal norm.
    pool_size, screen_pixels : with more than ``pool_size`` atoms, a first fit on
        ``screen_pixels`` pixels keeps the ``pool_size`` best-scored atoms for the full fit.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> atoms = rng.random((30, 6)) + 0.1                 # Q = 30 samples of M = 6 atoms
    >>> atoms[:, 5] *= 0.01                               # a very dark atom
    >>> c = np.zeros((40, 6)); c[:20, 1] = 1; c[20:, 3] = 1
    >>> y = np.einsum("qm,pm->pq", atoms, c)
    >>> d = np.repeat(np.broadcast_to(atoms, (40, 30, 6))[..., None], 3, -1).astype(np.float32)
    >>> i = np.repeat(y[..., None], 3, -1).astype(np.float32)
    >>> sel = select_exemplars(d, i, np.ones((40, 30), np.float32), k=2)
    >>> sorted(sel.indices.tolist())
    [1, 3]
    """
    if method not in EXEMPLAR_METHODS:
        raise UvbrdfError(f"select_exemplars: method must be one of {EXEMPLAR_METHODS}, "
                          f"got {method!r}")
    if design.ndim != 4 or design.shape[-1] != 3:
        raise UvbrdfError(f"select_exemplars: design must be (P, Q, M, 3), got {design.shape}")
    p, q, m, _ = design.shape
    if intensity.shape != (p, q, 3) or weight.shape != (p, q):
        raise UvbrdfError(
            f"select_exemplars: intensity {intensity.shape} / weight {weight.shape} do not match "
            f"design {design.shape}"
        )
    k = int(min(max(k, 1), m))
    sw = np.sqrt(np.maximum(weight, 0)).astype(np.float32)
    # rows (photo, channel), one abundance per atom and pixel shared by the channels: the
    # atom's colour is evidence
    y = (intensity * sw[:, :, None]).reshape(p, 3 * q)
    ynorm = np.linalg.norm(y, axis=1)
    use = np.flatnonzero(ynorm > 0)
    if use.size == 0:
        raise UvbrdfError("select_exemplars: no valid observation with signal at the sampled "
                          "pixels; check the validity mask and exposure")
    y, ynorm = y[use], ynorm[use]

    def weighted(pix: NDArray | slice, atoms: NDArray | slice) -> NDArray:
        """(N, 3Q, M') sqrt(w)-weighted design rows of some pixels and atoms (only those are
        laid out: the full (P, 3Q, M) copy took most of the selection's time)."""
        d = design if isinstance(atoms, slice) else np.take(design, atoms, axis=2)
        rows = use[pix]
        if rows.size < p or not np.array_equal(rows, np.arange(p)):
            d = d[rows]
        return np.swapaxes(d * sw[use[pix]][:, :, None, None], 2, 3).reshape(d.shape[0], 3 * q,
                                                                              d.shape[2])

    def normalised(a: NDArray) -> NDArray:
        cn = np.linalg.norm(a, axis=1)                                         # (N, M')
        return a / np.where(cn > 0, cn, 1)[:, None, :]

    if method == "raw-l1":
        a = weighted(slice(None), slice(None))
        cn = np.linalg.norm(a, axis=1)
        gram = np.matmul(np.swapaxes(a, 1, 2), a)
        rhs = np.einsum("nqm,nq->nm", a, y)
        c = _l1_fit(gram, rhs, lam * ynorm * np.sqrt(np.mean(cn**2, axis=1)))
        scores = c.sum(axis=0)
        order = np.argsort(-scores, kind="stable")
    else:
        pool = np.arange(m)
        if m > pool_size and use.size > 2 * screen_pixels:
            # screening: atoms used by a small subsample, plus the best-correlated ones
            step = use.size // screen_pixels
            rows = np.arange(0, use.size, step)[:screen_pixels]
            sub = normalised(weighted(rows, slice(None)))
            ys, yn = y[rows], ynorm[rows]
            g0 = np.matmul(np.swapaxes(sub, 1, 2), sub)
            r0 = np.einsum("nqm,nq->nm", sub, ys)
            c0 = _l1_fit(g0, r0, lam * yn)
            s0 = (c0 / yn[:, None]).sum(axis=0) + 1e-9 * (r0 / yn[:, None]).sum(axis=0)
            pool = np.sort(np.argsort(-s0, kind="stable")[:pool_size])
        sub = normalised(weighted(slice(None), pool))
        gram = np.matmul(np.swapaxes(sub, 1, 2), sub)
        rhs = np.einsum("nqm,nq->nm", sub, y)
        c = _l1_fit(gram, rhs, lam * ynorm)
        scores = np.zeros(m)
        scores[pool] = (c / ynorm[:, None]).sum(axis=0)
        order = np.argsort(-scores, kind="stable")
    idx = np.asarray(order[:k], dtype=np.int64)
    tot = float(np.sum(np.maximum(scores[np.isfinite(scores)], 0))) or 1.0
    sc = np.where(np.isfinite(scores), np.maximum(scores, 0), 0) / tot
    nm = [names[i] for i in idx] if names is not None else []
    return ExemplarSelection(idx, sc, method, float(lam), nm)
