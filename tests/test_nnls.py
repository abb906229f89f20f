"""Every NNLS solver of the package against scipy.optimize.nnls, on random and degenerate problems.

The solvers: :func:`uvbrdf.common.nnls.nnls_l1` (design matrices), :func:`~uvbrdf.common.nnls.
nnls_l1_gram` (Gram matrices, shared or per problem, cold or warm started) and the compiled
single-problem ``nnls_gram`` of the normal search (:mod:`uvbrdf.svbrdf.kernel`).  Degenerate
problems (duplicated, zero or wildly scaled columns, more atoms than samples, a zero or
anti-correlated right-hand side) have no unique minimiser: there the objective must match
scipy's, elsewhere the solution itself.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import nnls

from uvbrdf.common.nnls import nnls_l1, nnls_l1_gram, spd_solve_batch
from uvbrdf.errors import UvbrdfError

KINDS = ("random", "collinear", "duplicate", "zero-column", "scaled", "wide", "zero-y",
         "anti", "sparse-truth")


def _problem(kind: str, rng: np.random.Generator, m: int = 30, n: int = 8):
    """One (A, y) of the given kind and whether its minimiser is unique (full column rank)."""
    a = np.abs(rng.normal(size=(m, n))) + 0.1 * rng.normal(size=(m, n))
    y = a @ np.maximum(rng.normal(size=n), 0) + 0.1 * rng.normal(size=m)
    unique = True
    if kind == "collinear":
        a[:, 1] = 0.98 * a[:, 0] + 0.02 * a[:, 1]
    elif kind == "duplicate":
        a[:, 3] = a[:, 2]
        unique = False
    elif kind == "zero-column":
        a[:, 0] = 0.0
        unique = False
    elif kind == "scaled":
        a *= 10.0 ** rng.uniform(-2, 2, size=n)   # the normal equations square cond(A)
        y = a @ np.maximum(rng.normal(size=n), 0) + 0.1 * rng.normal(size=m) * np.abs(y).mean()
    elif kind == "wide":
        a = np.abs(rng.normal(size=(n // 2, n)))
        y = rng.normal(size=n // 2) + a @ np.maximum(rng.normal(size=n), 0)
        unique = False
    elif kind == "zero-y":
        y = np.zeros(m)
    elif kind == "anti":
        a = np.abs(a)
        y = -np.abs(y)
    elif kind == "sparse-truth":
        x = np.zeros(n)
        x[[1, 5]] = rng.uniform(0.5, 2.0, 2)
        y = a @ x
    return a, y, unique


def _objective(a: np.ndarray, y: np.ndarray, x: np.ndarray) -> float:
    return float(np.sum((y - a @ x) ** 2))


def _check(a, y, unique, x, rtol_x: float = 1e-6) -> None:
    ref = nnls(a, y, maxiter=1000)[0]
    assert np.all(x >= 0) and np.all(np.isfinite(x))
    f, f_ref = _objective(a, y, x), _objective(a, y, ref)
    assert f <= f_ref * (1 + 1e-8) + 1e-12 * (np.sum(y**2) + 1e-300), (f, f_ref)
    if unique:
        scale = max(np.abs(ref).max(), 1e-300)
        assert np.allclose(x, ref, atol=rtol_x * scale), np.abs(x - ref).max() / scale


def _batch(kind: str, seed: int, count: int = 12):
    rng = np.random.default_rng(seed)
    probs = [_problem(kind, rng) for _ in range(count)]
    return (np.stack([p[0] for p in probs]), np.stack([p[1] for p in probs]),
            probs[0][2])


@pytest.mark.parametrize("kind", KINDS)
def test_design_form_agrees_with_scipy(kind: str) -> None:
    a, y, unique = _batch(kind, 1)
    # the default ridge (1e-10 of each G_jj) moves near-collinear solutions by ~1e-6 relative
    x = nnls_l1(a, y)
    for i in range(len(a)):
        _check(a[i], y[i], unique, x[i], rtol_x=1e-4 if kind == "collinear" else 1e-6)
    x0 = nnls_l1(a, y, ridge=0.0)
    for i in range(len(a)):
        _check(a[i], y[i], unique, x0[i])


@pytest.mark.parametrize("kind", KINDS)
def test_gram_form_cold_and_warm_agree_with_scipy(kind: str) -> None:
    a, y, unique = _batch(kind, 2)
    g = np.einsum("bkn,bkm->bnm", a, a)
    b = np.einsum("bkn,bk->bn", a, y)
    x = nnls_l1_gram(g, b, ridge=0.0)
    for i in range(len(a)):
        _check(a[i], y[i], unique, x[i])
    # warm starts from the solution (a fixed point), from a perturbed solution and from a
    # wrong support all land on the same optimum
    rng = np.random.default_rng(3)
    for x0 in (x, x * rng.uniform(0.5, 1.5, x.shape), rng.random(x.shape) * (rng.random(x.shape)
                                                                             > 0.5)):
        xw = nnls_l1_gram(g, b, x0=x0, ridge=0.0)
        for i in range(len(a)):
            _check(a[i], y[i], unique, xw[i])
    xs, it = nnls_l1_gram(g, b, x0=x, ridge=0.0, return_iterations=True)
    assert np.all(it <= 3)


@pytest.mark.parametrize("kind", KINDS)
def test_compiled_kernel_solver_agrees_with_scipy(kind: str) -> None:
    from uvbrdf.svbrdf.kernel import nnls_gram

    a, y, unique = _batch(kind, 4, count=6)
    for i in range(len(a)):
        # as the kernel's callers do: a ridge of 1e-12 of the mean diagonal keeps it definite
        g = a[i].T @ a[i]
        g = g + 1e-12 * (np.trace(g) / len(g) + 1e-300) * np.eye(len(g))
        b = a[i].T @ y[i]
        x = nnls_gram(g, b, np.zeros(len(b)), False)
        _check(a[i], y[i], unique, x)
        _check(a[i], y[i], unique, nnls_gram(g, b, x, True))


def test_shared_gram_with_allowed_atoms_is_the_reduced_problem() -> None:
    rng = np.random.default_rng(5)
    a = np.abs(rng.normal(size=(40, 10)))
    ys = a @ np.abs(rng.normal(size=(10, 7))) + 0.05 * rng.normal(size=(40, 7))
    allowed = np.ones((7, 10), bool)
    allowed[np.arange(7), np.arange(7)] = False            # leave-one-out: atom i held out
    x = nnls_l1_gram(a.T @ a, (a.T @ ys).T, allowed=allowed, ridge=0.0)
    for i in range(7):
        keep = allowed[i]
        assert x[i, i] == 0.0
        np.testing.assert_allclose(x[i, keep], nnls(a[:, keep], ys[:, i])[0], atol=1e-9)


@pytest.mark.parametrize("kind", ("random", "scaled", "sparse-truth"))
def test_l1_weights_are_scipy_on_a_shifted_right_hand_side(kind: str) -> None:
    """For full column rank, min ||y - Ac||^2 + lam^T c (c >= 0) is the NNLS of (A, y') with
    A^T y' = A^T y - lam / 2, i.e. y' = y - A (A^T A)^-1 lam / 2."""
    rng = np.random.default_rng(6)
    for _ in range(5):
        a, y, _ = _problem(kind, rng)
        lam = rng.uniform(0, 0.5, a.shape[1]) * np.abs(a.T @ y).max()
        y2 = y - a @ np.linalg.solve(a.T @ a, lam / 2)
        ref = nnls(a, y2, maxiter=1000)[0]
        scale = max(np.abs(ref).max(), 1e-12)
        assert np.allclose(nnls_l1(a, y, lam, ridge=0.0), ref, atol=1e-7 * scale)
        assert np.allclose(nnls_l1_gram(a.T @ a, a.T @ y, lam, ridge=0.0), ref,
                           atol=1e-7 * scale)
    # the half-scaled form of the exemplar step, 1/2 c^T G c - b^T c + mu^T c, is lam = 2 mu
    g = np.diag([4.0, 1.0, 2.0])[None]
    b = np.array([[2.0, 0.05, -1.0]])
    assert np.allclose(nnls_l1_gram(g, b, 2 * 0.1, ridge=0.0), [[(2.0 - 0.1) / 4, 0.0, 0.0]])


def test_exact_recovery_of_a_sparse_truth_in_a_large_batch() -> None:
    rng = np.random.default_rng(1)
    a = rng.random((50, 60, 5))
    x_true = np.zeros((50, 5))
    x_true[:, [0, 3]] = rng.random((50, 2)) + 0.1
    y = np.einsum("nqk,nk->nq", a, x_true)
    x = nnls_l1_gram(np.einsum("nqk,nql->nkl", a, a), np.einsum("nqk,nq->nk", a, y), ridge=0.0)
    assert np.allclose(x, x_true, atol=1e-8)
    assert np.allclose(nnls_l1(a, y), x_true, atol=1e-6)


def test_spd_solve_batch_is_linalg_solve() -> None:
    rng = np.random.default_rng(1)
    m = rng.normal(size=(20, 4, 4))
    spd = np.einsum("nij,nkj->nik", m, m) + np.eye(4)
    rhs = rng.normal(size=(20, 4))
    assert np.allclose(spd_solve_batch(spd, rhs), np.linalg.solve(spd, rhs[..., None])[..., 0])
    # semi-definite (rank-one) systems return finite answers
    v = rng.normal(size=(3, 2))
    assert np.all(np.isfinite(spd_solve_batch(np.einsum("ni,nj->nij", v, v), np.ones((3, 2)))))


def test_bad_input_is_one_clear_error() -> None:
    with pytest.raises(UvbrdfError, match="G has shape"):
        nnls_l1_gram(np.zeros((3, 2, 2)), np.zeros((3, 3)))
    with pytest.raises(UvbrdfError, match="expected"):
        nnls_l1(np.ones((3, 4)), np.ones(4))
    with pytest.raises(UvbrdfError, match="lam"):
        nnls_l1(np.ones((3, 4)), np.ones(3), lam=-1.0)
