r"""Non-negative least squares, the one solver of the package (Lawson & Hanson 1974).

Every abundance fit of the method is a small convex QP: Eq. (3) of Hui et al. (2017),
:math:`\min_{c\ge0}\lVert y - Ac\rVert^2 + \lambda\lVert c\rVert_1`, the per-pixel Eq. (7) of
Sec. 4 (with a ridge towards a prior folded into the normal equations) and the exemplar fits of
Eq. (4).  For :math:`c \ge 0` the :math:`\ell_1` term is linear, so each is

.. math::
    \min_{\mathbf c \ge 0}\ \mathbf c^\top G \mathbf c - 2 \mathbf b^\top \mathbf c
        + \boldsymbol\lambda^\top \mathbf c,\qquad G = A^\top A,\quad \mathbf b = A^\top y,

which :func:`nnls_l1` (from design matrices, never forming :math:`G`) and :func:`nnls_l1_gram`
(from Gram matrices) solve exactly, to round-off, with the active-set method of Lawson & Hanson
(1974), "Solving Least Squares Problems", Ch. 23, run in lock-step over a batch of independent
problems (materials x trials x channels, or pixels x channels), so one call solves thousands of
small systems with a few dozen vectorised iterations.  A warm start ``x0`` seeds the passive set
with its support (re-solving after a small change takes one or two steps).  A tiny ridge
(``ridge`` x each atom's own :math:`G_{jj}`, invariant to the atoms' scales) keeps every
sub-problem definite when atoms outnumber samples or are collinear.

The compiled search of :mod:`uvbrdf.svbrdf.kernel` keeps its own single-problem ``nnls_gram``
(numba): it runs inside a per-pixel ``prange`` loop, where no numpy call can be made, and it
needs one problem solved at a time, where this batched solver pays its whole vectorised set-up
per call.  ``benchmarks/nnls.py`` measures both on the same 2000 problems (40 samples, 10
atoms), against this solver called once per problem and :func:`scipy.optimize.nnls` in a loop
(``benchmarks/results/nnls.json``).  ``tests/test_nnls.py`` holds every solver of the package
to :func:`scipy.optimize.nnls` on random and degenerate problems.

:func:`spd_solve_batch` is the batched Cholesky solve of small symmetric positive definite
systems the normal search uses for its local fits.
"""

from __future__ import annotations

from typing import Literal, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.errors import UvbrdfError

__all__ = ["nnls_l1", "nnls_l1_gram", "spd_solve_batch"]

Array = NDArray[np.float64]


# --------------------------------------------------------------------------------------------
# the batched active-set solver
# --------------------------------------------------------------------------------------------
class _Design:
    """Gram operations of G = A^T A (+ ridge) from design matrices, never forming G.

    Holds ``At`` (B, n, K) = A transposed, C-contiguous, so a passive-set block is a row gather.
    """

    def __init__(self, At: Array, ridge: Array) -> None:
        self.At = At
        self.ridge = ridge

    def take(self, keep: NDArray[np.bool_]) -> _Design:
        return _Design(self.At[keep], self.ridge[keep])

    def gc(self, c: Array) -> Array:
        r = np.einsum("bnk,bn->bk", self.At, c)
        return (self.At @ r[:, :, None])[:, :, 0] + self.ridge * c

    def sub(self, idx: NDArray[np.int64], valid: NDArray[np.bool_]) -> Array:
        B, n, K = self.At.shape
        rows = (np.arange(B)[:, None] * n + idx).ravel()
        Ap = self.At.reshape(B * n, K)[rows].reshape(B, idx.shape[1], K)
        Ap *= valid[:, :, None]
        return Ap @ np.swapaxes(Ap, 1, 2)


class _Gram:
    """Gram operations from explicit Gram matrices G (B, n, n) or one shared (n, n)."""

    def __init__(self, G: Array, ridge: Array) -> None:
        self.G = G
        self.ridge = ridge

    def take(self, keep: NDArray[np.bool_]) -> _Gram:
        return _Gram(self.G if self.G.ndim == 2 else self.G[keep], self.ridge[keep])

    def gc(self, c: Array) -> Array:
        g = c @ self.G.T if self.G.ndim == 2 else (self.G @ c[:, :, None])[:, :, 0]
        return g + self.ridge * c

    def sub(self, idx: NDArray[np.int64], valid: NDArray[np.bool_]) -> Array:
        if self.G.ndim == 2:
            g = self.G[idx[:, :, None], idx[:, None, :]]
        else:
            b = np.arange(idx.shape[0])[:, None, None]
            g = self.G[b, idx[:, :, None], idx[:, None, :]]
        return g * (valid[:, :, None] & valid[:, None, :])


def _active_set(ops: _Design | _Gram, f: Array, allowed: NDArray[np.bool_], tol: float,
                max_iter: int, x0: Array | None = None) -> tuple[Array, NDArray[np.int64]]:
    """Lawson-Hanson on min c^T G c - 2 f^T c, c >= 0, c_j = 0 where not allowed.

    All problems iterate in lock-step; converged ones are compacted away in batches.  With a
    warm start ``x0`` (B, n) the passive set starts at its (allowed) support and the iterate at
    ``x0`` itself (feasible), else both start empty / at zero as in Lawson-Hanson.
    Returns c (B, n) and the number of iterations each problem took (-1 if it hit max_iter).
    """
    B, n = f.shape
    out_c = np.zeros((B, n))
    out_it = np.full(B, -1, dtype=np.int64)
    ids = np.arange(B)
    banned = ~allowed
    if x0 is None:
        c = np.zeros((B, n))
        P = np.zeros((B, n), dtype=bool)
    else:
        P = allowed & (x0 > 0)
        c = np.where(P, x0, 0.0)
    need_add: NDArray[np.bool_] = np.logical_not(P.any(axis=1))
    done = np.zeros(B, dtype=bool)
    last = np.full(B, -1, dtype=np.int64)
    thresh = tol * (np.abs(f).max(axis=1) + 1e-300)
    for it in range(1, max_iter + 1):
        nw = ids.size
        ar = np.arange(nw)
        # outer step: add the most violated coordinate of the problems that need one
        add = need_add & ~done
        if add.any():
            w = f - ops.gc(c)
            w = np.where(P | banned, -np.inf, w)
            j = np.argmax(w, axis=1)
            wj = w[ar, j]
            conv = add & ~(wj > thresh)
            done |= conv
            out_it[ids[conv]] = it
            go = add & ~conv
            P[go, j[go]] = True
            last = np.where(go, j, last)
        # compact when enough problems have converged
        if done.all():
            out_c[ids] = c
            break
        if done.sum() * 4 >= nw:
            out_c[ids[done]] = c[done]
            keep = ~done
            ids, last = ids[keep], last[keep]
            c, P, banned, need_add = c[keep], P[keep], banned[keep], need_add[keep]
            thresh, f = thresh[keep], f[keep]
            done = np.zeros(ids.size, dtype=bool)
            ops = ops.take(keep)
            nw = ids.size
            ar = np.arange(nw)
        # solve the unconstrained problem on the passive set P
        k = int(P.sum(axis=1).max())
        if k == 0:
            need_add[:] = True
            continue
        idx = np.argsort(~P, axis=1, kind="stable")[:, :k]
        valid = np.take_along_axis(P, idx, axis=1)
        Gpp = ops.sub(idx, valid)
        rp = np.where(valid, np.take_along_axis(ops.ridge, idx, axis=1), 1.0)
        Gpp = Gpp + np.eye(k)[None] * rp[:, :, None]
        rhs = np.where(valid, np.take_along_axis(f, idx, axis=1), 0.0)
        try:
            zp = np.linalg.solve(Gpp, rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:  # an exactly singular block (ridge=0, duplicated atoms)
            zp = (np.linalg.pinv(Gpp, hermitian=True) @ rhs[..., None])[..., 0]
        z = np.zeros((nw, n))
        np.put_along_axis(z, idx, np.where(valid, zp, 0.0), axis=1)
        bad = P & (z <= 0) & ~done[:, None]
        feasible = ~bad.any(axis=1)
        upd = feasible & ~done
        c[upd] = z[upd]
        need_add |= upd
        inf = ~feasible
        if inf.any():
            zi, ci, bi = z[inf], c[inf], bad[inf]
            ratio = np.where(bi, ci / np.maximum(ci - zi, 1e-300), np.inf)
            alpha = np.clip(ratio.min(axis=1), 0.0, 1.0)
            ci = ci + alpha[:, None] * (zi - ci)
            keep_p = P[inf] & (ci > 1e-15 * (np.abs(ci).max(axis=1, keepdims=True) + 1e-300))
            keep_p &= ~(bi & (ratio <= alpha[:, None]))
            # a freshly added coordinate that round-off makes infeasible: ban it, stop re-adding
            li = last[inf]
            stuck = (alpha == 0.0) & (li >= 0)
            if stuck.any():
                rs = np.flatnonzero(inf)[stuck]
                banned[rs, li[stuck]] = True
                keep_p[stuck, li[stuck]] = False
            c[inf] = np.where(keep_p, ci, 0.0)
            P[inf] = keep_p
            need_add[inf] = False
            last[inf] = -1
    else:
        out_c[ids] = c
        out_it[ids[~done]] = -1
    return out_c, out_it


def _ridge(diag: Array, rel: float) -> Array:
    """Per-atom ridge rel * G_jj, floored at 1e-300 (+ a trace-relative floor for zero atoms)."""
    floor = 1e-3 * rel * diag.mean(axis=-1, keepdims=True) + 1e-300
    return np.maximum(rel * diag, floor)


def _prepare_lam(lam: ArrayLike, batch: tuple[int, ...], n: int) -> Array:
    lam = np.asarray(lam, dtype=np.float64)
    if lam.ndim <= len(batch):  # one value per problem: same penalty on every atom
        lam = np.broadcast_to(lam, batch)[..., None]
    lam = np.broadcast_to(lam, batch + (n,))
    if np.any(lam < 0) or not np.all(np.isfinite(lam)):
        raise UvbrdfError("nnls_l1: lam must be finite and >= 0 (an l1 weight per problem or "
                          "per atom)")
    return lam.reshape(-1, n)


@overload
def nnls_l1_gram(G: ArrayLike, b: ArrayLike, lam: ArrayLike = 0.0, *,
                 allowed: ArrayLike | None = None, x0: ArrayLike | None = None,
                 ridge: float = 1e-10, tol: float = 1e-10, max_iter: int | None = None,
                 return_iterations: Literal[False] = False) -> Array: ...


@overload
def nnls_l1_gram(G: ArrayLike, b: ArrayLike, lam: ArrayLike = 0.0, *,
                 allowed: ArrayLike | None = None, x0: ArrayLike | None = None,
                 ridge: float = 1e-10, tol: float = 1e-10, max_iter: int | None = None,
                 return_iterations: Literal[True]) -> tuple[Array, NDArray[np.int64]]: ...


@overload
def nnls_l1_gram(G: ArrayLike, b: ArrayLike, lam: ArrayLike = 0.0, *,
                 allowed: ArrayLike | None = None, x0: ArrayLike | None = None,
                 ridge: float = 1e-10, tol: float = 1e-10, max_iter: int | None = None,
                 return_iterations: bool = False) -> Array | tuple[Array, NDArray[np.int64]]: ...


def nnls_l1_gram(G: ArrayLike, b: ArrayLike, lam: ArrayLike = 0.0, *,
                 allowed: ArrayLike | None = None, x0: ArrayLike | None = None,
                 ridge: float = 1e-10, tol: float = 1e-10, max_iter: int | None = None,
                 return_iterations: bool = False) -> Array | tuple[Array, NDArray[np.int64]]:
    r"""Exactly solve :math:`\min_{c\ge0} c^\top G c - 2 b^\top c + \lambda^\top c` (batched).

    This is Eq. (3) written on the Gram matrix (:math:`G = A^\top A`, :math:`b = A^\top y`),
    useful when many problems share one Gram matrix -- e.g. the leave-one-out best fits of every
    material by the others (``allowed`` removes the held-out atom) -- or when the normal
    equations carry more than a design matrix (the ridge towards a prior of Eq. 7).  Plain NNLS
    is ``lam = 0``; the minimiser of :math:`\tfrac12 c^\top G c - b^\top c + \mu^\top c` is the
    one of ``lam = 2 mu``.

    Parameters
    ----------
    G : array_like, (n, n) or (..., n, n)
        Symmetric positive semi-definite Gram matrices (one shared, or one per problem).
    b : array_like, (..., n)
        Linear terms, one row per problem.
    lam : float or array_like, broadcastable to (...) or (..., n)
        l1 weights: a scalar per problem, or one per atom (a weighted l1 norm).
    allowed : array_like of bool, (..., n), optional
        Atoms that may be used; the others are held at zero.
    x0 : array_like, (..., n), optional
        Warm start: the passive set starts at the support of ``x0`` (negative entries count as
        zero), the iterate at ``x0``.
    ridge : float
        Relative Tikhonov term (times each :math:`G_{jj}`) that keeps sub-problems definite.
    tol : float
        Relative tolerance of the optimality test (on the gradient, relative to ``max |b|``).
    max_iter : int, optional
        Iteration cap of the lock-step loop (default ``3 n + 20``).
    return_iterations : bool
        Also return the per-problem iteration counts (-1 = did not converge).

    Returns
    -------
    c : ndarray, (..., n), float64, non-negative.

    Examples
    --------
    >>> G = np.array([[2.0, 0.0], [0.0, 1.0]]); b = np.array([[2.0, -1.0]])
    >>> nnls_l1_gram(G, b)                 # unconstrained optimum (1, -1) is clipped
    array([[1., 0.]])
    >>> np.round(nnls_l1_gram(G, b, lam=2.0), 6)   # the l1 term shifts b by lam/2
    array([[0.5, 0. ]])
    >>> np.round(nnls_l1_gram(G, b, x0=[[1.0, 0.0]], return_iterations=True)[1], 0)
    array([2])
    """
    b = np.asarray(b, dtype=np.float64)
    lam_batch = b.shape[:-1]
    if b.ndim == 1:
        b = b[None]
    batch, n = b.shape[:-1], b.shape[-1]
    G = np.asarray(G, dtype=np.float64)
    if G.shape[-2:] != (n, n):
        raise UvbrdfError(f"nnls_l1_gram: G has shape {G.shape}, expected (..., {n}, {n})")
    Gf = G if G.ndim == 2 else np.broadcast_to(G, batch + (n, n)).reshape(-1, n, n)
    B = int(np.prod(batch))
    ridge_abs = np.broadcast_to(_ridge(np.diagonal(Gf, axis1=-2, axis2=-1), ridge), (B, n))
    lamf = np.broadcast_to(_prepare_lam(lam, lam_batch, n), (B, n))
    f = b.reshape(-1, n) - 0.5 * lamf
    al = (np.ones((B, n), bool) if allowed is None
          else np.broadcast_to(np.asarray(allowed, bool), batch + (n,)).reshape(-1, n))
    x0f = (None if x0 is None else np.maximum(
        np.broadcast_to(np.asarray(x0, np.float64), batch + (n,)).reshape(-1, n), 0.0))
    c, it = _active_set(_Gram(Gf, ridge_abs), f, al, tol, max_iter or 3 * n + 20, x0f)
    c = c.reshape(batch + (n,))
    return (c, it.reshape(batch)) if return_iterations else c


@overload
def nnls_l1(A: ArrayLike, y: ArrayLike, lam: ArrayLike = 0.0, *,
            allowed: ArrayLike | None = None, ridge: float = 1e-10, tol: float = 1e-10,
            max_iter: int | None = None, return_iterations: Literal[False] = False
            ) -> Array: ...


@overload
def nnls_l1(A: ArrayLike, y: ArrayLike, lam: ArrayLike = 0.0, *,
            allowed: ArrayLike | None = None, ridge: float = 1e-10, tol: float = 1e-10,
            max_iter: int | None = None, return_iterations: Literal[True]
            ) -> tuple[Array, NDArray[np.int64]]: ...


@overload
def nnls_l1(A: ArrayLike, y: ArrayLike, lam: ArrayLike = 0.0, *,
            allowed: ArrayLike | None = None, ridge: float = 1e-10, tol: float = 1e-10,
            max_iter: int | None = None, return_iterations: bool = False
            ) -> Array | tuple[Array, NDArray[np.int64]]: ...


def nnls_l1(A: ArrayLike, y: ArrayLike, lam: ArrayLike = 0.0, *,
            allowed: ArrayLike | None = None, ridge: float = 1e-10, tol: float = 1e-10,
            max_iter: int | None = None, return_iterations: bool = False
            ) -> Array | tuple[Array, NDArray[np.int64]]:
    r"""Exactly solve Eq. (3), :math:`\min_{c\ge0}\lVert y - Ac\rVert^2 + \lambda\lVert c
    \rVert_1`, for a batch of problems.

    The :math:`\ell_1` term is linear on :math:`c \ge 0`, so this is a convex QP solved by the
    active-set method of Lawson & Hanson (1974) on :math:`(A^\top A, A^\top y - \lambda/2)`,
    in lock-step over the batch. The Gram matrices are never formed: only their passive-set
    blocks (at most ~K x K for K samples).

    Parameters
    ----------
    A : array_like, (..., K, n)
        Sampled dictionaries :math:`S D` (K measurements, n atoms).
    y : array_like, (..., K)
        Measurements.
    lam : float or array_like, broadcastable to (...) or (..., n)
        Penalty: one value per problem, or one per atom (weighted l1).
    allowed : array_like of bool, (..., n), optional
        Atoms that may enter the solution (the others are fixed at zero): leave-one-out folds
        share one A with the held-out atom disallowed.
    ridge, tol, max_iter, return_iterations
        As in :func:`nnls_l1_gram`.

    Returns
    -------
    c : ndarray, (..., n), float64.

    Examples
    --------
    >>> A = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]); y = np.array([1.0, 2.0, 3.0])
    >>> np.round(nnls_l1(A, y), 6)
    array([1., 2.])
    >>> np.round(nnls_l1(A, y, lam=0.3), 6)   # each coefficient shrinks by lam/2 / 3 = 0.05
    array([0.95, 1.95])
    """
    A = np.asarray(A, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if A.ndim < 2 or y.shape != A.shape[:-1]:
        raise UvbrdfError(f"nnls_l1: A has shape {A.shape} and y {y.shape}; expected "
                          "A (..., K, n) and y (..., K)")
    batch, K, n = A.shape[:-2], A.shape[-2], A.shape[-1]
    squeeze = A.ndim == 2
    lamf = _prepare_lam(lam, batch, n)
    if squeeze:
        A, y, batch = A[None], y[None], (1,)
    Af = A.reshape(-1, K, n)
    yf = y.reshape(-1, K)
    B = Af.shape[0]
    al = (np.ones((B, n), bool) if allowed is None
          else np.broadcast_to(np.asarray(allowed, bool), batch + (n,)).reshape(-1, n))
    At = np.ascontiguousarray(np.swapaxes(Af, 1, 2))
    f = (At @ yf[:, :, None])[..., 0] - 0.5 * lamf
    ridge_abs = _ridge(np.einsum("bkn,bkn->bn", Af, Af), ridge)
    c, it = _active_set(_Design(At, ridge_abs), f, al, tol, max_iter or 3 * n + 20)
    c = c.reshape(batch + (n,))
    it = it.reshape(batch)
    if squeeze:
        c, it = c[0], it[0]
    return (c, it) if return_iterations else c


# --------------------------------------------------------------------------------------------
# batched Cholesky solves
# --------------------------------------------------------------------------------------------
def _chol_solve_t(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cholesky solve with the batch on the *last* axis: a (K, K, N), b (K, N) -> x (K, N)."""
    k = a.shape[0]
    scale = np.maximum(np.abs(a[np.arange(k), np.arange(k)]).max(axis=0), 1e-300)
    lo = np.zeros_like(a)
    for j in range(k):
        s = a[j, j] - np.einsum("kn,kn->n", lo[j, :j], lo[j, :j]) if j else a[j, j].copy()
        s = np.where(s > 1e-13 * scale, s, 1e-13 * scale)
        d = np.sqrt(s)
        lo[j, j] = d
        for i in range(j + 1, k):
            t = a[i, j] - np.einsum("kn,kn->n", lo[i, :j], lo[j, :j]) if j else a[i, j]
            lo[i, j] = t / d
    y = np.empty_like(b)
    for j in range(k):
        t = b[j] - np.einsum("kn,kn->n", lo[j, :j], y[:j]) if j else b[j]
        y[j] = t / lo[j, j]
    x = np.empty_like(b)
    for j in range(k - 1, -1, -1):
        t = y[j] - np.einsum("kn,kn->n", lo[j + 1:, j], x[j + 1:]) if j < k - 1 else y[j]
        x[j] = t / lo[j, j]
    return x


def spd_solve_batch(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Solve many small symmetric positive definite systems ``a x = b`` at once.

    A Cholesky factorisation vectorised over the batch (loops over the K pivots only, each step a
    contiguous vector operation over all problems), which for K <= ~20 is far faster than one
    LAPACK call per matrix.  Non-positive pivots are replaced by a tiny positive number, so
    singular (semi-definite, non-zero) systems return a finite answer instead of failing.

    Parameters
    ----------
    a : (..., K, K) array
    b : (..., K) array

    Returns
    -------
    x : (..., K) float64

    Examples
    --------
    >>> a = np.array([[4.0, 2.0], [2.0, 3.0]])
    >>> np.round(spd_solve_batch(a[None], np.array([[2.0, 1.0]])), 12)
    array([[0.5, 0. ]])
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    k = b.shape[-1]
    lead = b.shape[:-1]
    at = np.ascontiguousarray(np.moveaxis(a.reshape(-1, k, k), 0, -1))
    bt = np.ascontiguousarray(b.reshape(-1, k).T)
    return _chol_solve_t(at, bt).T.reshape(*lead, k)
