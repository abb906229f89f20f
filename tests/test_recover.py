"""The Eq. (3) solver against scipy, its KKT conditions, and the recovery API."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize, nnls

from uvbrdf.brdf.grid import Grid
from uvbrdf.common.nnls import nnls_l1, nnls_l1_gram
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.operators import bivariate, univariate
from uvbrdf.sampling.penalty import lambda_rule
from uvbrdf.sampling.recover import fit_weights, objective, reconstruct, recover
from uvbrdf.sampling.samples import at_angles, measure


def _kkt_violation(A, y, c, lam):
    """max violation of the KKT conditions of min ||y-Ac||^2 + lam^T c, c >= 0 (relative)."""
    g = 2 * (A.T @ (A @ c - y)) + lam
    scale = np.abs(2 * A.T @ y).max() + np.max(lam) + 1e-300
    active = c > 1e-12 * max(c.max(), 1e-300)
    return max(np.abs(g[active]).max(initial=0.0), (-g[~active]).max(initial=0.0)) / scale


def test_lam_zero_matches_scipy_nnls_on_tall_problems():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(12, 30, 10))
    y = rng.normal(size=(12, 30))
    c = nnls_l1(A, y)
    for b in range(12):
        ref, _ = nnls(A[b], y[b])
        assert np.allclose(c[b], ref, atol=1e-9)


def test_l1_term_matches_scipy_nnls_on_the_completed_square():
    # full column rank: ||y - Ac||^2 + lam 1^T c = ||R c - R^-T f||^2 + const, G = R^T R
    rng = np.random.default_rng(1)
    for trial in range(10):
        A = np.abs(rng.normal(size=(25, 8)))
        y = A @ np.where(rng.random(8) < 0.5, rng.random(8), 0) + 0.05 * rng.normal(size=25)
        lam = 0.3 * trial * np.linalg.norm(y)
        G = A.T @ A
        f = A.T @ y - lam / 2
        R = np.linalg.cholesky(G).T
        ref, _ = nnls(R, np.linalg.solve(R.T, f))
        got = nnls_l1(A, y, lam)
        assert np.allclose(got, ref, atol=1e-8 * max(1.0, ref.max()))


def test_wide_rank_deficient_problems_reach_the_qp_optimum():
    # the recovery regime: fewer samples than atoms, non-negative correlated atoms
    rng = np.random.default_rng(2)
    B, K, n = 6, 12, 40
    A = np.abs(rng.normal(size=(B, K, n))) ** 2
    y = np.einsum("bkn,bn->bk", A, np.where(rng.random((B, n)) < 0.1, rng.random((B, n)), 0))
    lam = 1e-2 * np.linalg.norm(y, axis=1) * np.sqrt((A**2).sum(1).mean(1))
    c, it = nnls_l1(A, y, lam, return_iterations=True)
    assert np.all(it > 0) and np.all(c >= 0)
    for b in range(B):
        assert _kkt_violation(A[b], y[b], c[b], np.full(n, lam[b])) < 1e-7
        fun = lambda x, b=b: float(objective(A[b], y[b], x, lam[b]))  # noqa: E731
        jac = lambda x, b=b: 2 * A[b].T @ (A[b] @ x - y[b]) + lam[b]  # noqa: E731
        ref = minimize(fun, np.full(n, 0.01), jac=jac, method="L-BFGS-B",
                       bounds=[(0, None)] * n, options={"ftol": 1e-15, "gtol": 1e-12,
                                                         "maxiter": 20000})
        assert fun(c[b]) <= ref.fun * (1 + 1e-7) + 1e-12


def test_gram_form_and_design_form_agree():
    rng = np.random.default_rng(3)
    A = np.abs(rng.normal(size=(5, 15, 20)))
    y = np.abs(rng.normal(size=(5, 15)))
    G = np.swapaxes(A, 1, 2) @ A
    b = np.einsum("bkn,bk->bn", A, y)
    for lam in (0.0, 0.5):
        assert np.allclose(nnls_l1(A, y, lam), nnls_l1_gram(G, b, lam), atol=1e-8)


def test_shared_gram_matches_per_problem_gram():
    rng = np.random.default_rng(4)
    A = np.abs(rng.normal(size=(30, 10)))
    G = A.T @ A
    b = np.abs(rng.normal(size=(7, 10)))
    assert np.allclose(nnls_l1_gram(G, b, 0.2), nnls_l1_gram(np.stack([G] * 7), b, 0.2))


def test_allowed_mask_equals_removing_the_columns():
    rng = np.random.default_rng(5)
    A = np.abs(rng.normal(size=(4, 18, 9)))
    y = np.abs(rng.normal(size=(4, 18)))
    allowed = np.ones((4, 9), bool)
    for b in range(4):
        allowed[b, b] = False
    c = nnls_l1(A, y, 0.1, allowed=allowed)
    for b in range(4):
        assert c[b, b] == 0
        keep = np.flatnonzero(allowed[b])
        ref = nnls_l1(A[b][:, keep], y[b], 0.1)
        assert np.allclose(c[b, keep], ref, atol=1e-9)


def test_per_atom_weights_equal_rescaled_atoms():
    # lam * s_j c_j with atoms a_j  <=>  lam c'_j with atoms a_j / s_j, c_j = c'_j / s_j
    rng = np.random.default_rng(6)
    A = np.abs(rng.normal(size=(10, 30)))
    y = np.abs(rng.normal(size=10))
    s = rng.uniform(0.2, 5.0, 30)
    c = nnls_l1(A, y, 0.4 * s)
    c2 = nnls_l1(A / s, y, 0.4) / s
    assert np.allclose(c, c2, atol=1e-8)


def test_penalty_rule_is_scale_free():
    rng = np.random.default_rng(7)
    A = np.abs(rng.normal(size=(3, 12, 25)))
    y = np.abs(rng.normal(size=(3, 12)))
    lam = lambda_rule(A, y, 1e-2)
    assert np.allclose(lambda_rule(A, 10 * y, 1e-2), 10 * lam)
    assert np.allclose(lambda_rule(7 * A, y, 1e-2), 7 * lam)
    c = nnls_l1(A, y, lam)
    c10 = nnls_l1(A, 10 * y, lambda_rule(A, 10 * y, 1e-2))
    assert np.allclose(c10, 10 * c, rtol=1e-7, atol=1e-10)
    # the allowed mask changes which columns the RMS runs over
    al = np.ones((3, 25), bool)
    al[:, 0] = False
    col = np.sqrt((A[:, :, 1:] ** 2).sum(1).mean(1))
    assert np.allclose(lambda_rule(A, y, 1.0, allowed=al), np.linalg.norm(y, axis=1) * col)


def _dictionary(g: Grid, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(0.05, 1.0, (n, g.size, 3)).astype(np.float32)


def test_recover_finds_a_sparse_mixture_exactly_from_enough_samples():
    g = Grid(20, 8, 8)
    D = _dictionary(g, 6, 0)
    truth = 0.7 * D[1] + 0.2 * D[4]
    S = bivariate(g, 30, rng=0)
    for space in ("plain", "cosine", "log"):
        fit = recover(S, measure(truth, S), D, alpha=0.0, space=space)
        assert fit.coef.shape == (6, 3) and fit.lam.shape == (3,)
        expect = np.zeros((6, 3))
        expect[1], expect[4] = 0.7, 0.2
        assert np.allclose(fit.coef, expect, atol=1e-5)
        assert np.allclose(reconstruct(fit.coef, D), truth, atol=1e-5)


def test_recover_batches_over_trials_and_penalises_with_alpha():
    g = Grid(20, 8, 8)
    D = _dictionary(g, 10, 1)
    truth = 0.5 * D[2] + 0.5 * D[3]
    S = univariate(g, 8, shape=(4,), rng=2)
    y = measure(truth, S)
    f0 = recover(S, y, D, alpha=0.0)
    f1 = recover(S, y, D, alpha=0.5)
    assert f0.coef.shape == (4, 10, 3)
    assert np.all(f1.coef.sum(axis=1) < f0.coef.sum(axis=1))       # l1 shrinks
    # explicit lam reproduces the rule's value
    f2 = recover(S, y, D, lam=f1.lam)
    assert np.allclose(f2.coef, f1.coef)


def test_fit_weights_spaces():
    g = Grid(10, 5, 5)
    S = at_angles(g, [0.2, 0.5], [0.1, 0.3], [np.pi / 2, np.pi / 2])
    y = np.array([[1.0, 2.0, 3.0], [0.0, 0.5, 10.0]])
    k = S.cosine_weights()
    assert np.allclose(k, (np.cos([0.2, 0.5]) * np.cos([0.1, 0.3])) ** 2)
    assert np.all(fit_weights(S, y, "plain") == 1)
    assert np.allclose(fit_weights(S, y, "cosine"), k[:, None] * np.ones(3))
    assert np.allclose(fit_weights(S, y, "log"), k[:, None] / (1 + k[:, None] * y))
    with pytest.raises(UvbrdfError, match="space"):
        fit_weights(S, y, "sqrt")


def test_solver_input_errors():
    with pytest.raises(UvbrdfError, match="shape"):
        nnls_l1(np.ones((3, 4)), np.ones(4))
    with pytest.raises(UvbrdfError, match="lam"):
        nnls_l1(np.ones((3, 4)), np.ones(3), lam=-1.0)
    with pytest.raises(UvbrdfError, match="G has shape"):
        nnls_l1_gram(np.eye(3), np.ones((2, 4)))
    g = Grid(10, 5, 5)
    S = univariate(g, 4, rng=0)
    with pytest.raises(UvbrdfError, match="y has shape"):
        recover(S, np.ones((5, 3)), _dictionary(g, 3, 0))


def test_recover_with_allowed_atoms_equals_a_smaller_dictionary():
    g = Grid(20, 8, 8)
    D = _dictionary(g, 7, 2)
    truth = 0.4 * D[3] + 0.3 * D[5]
    S = bivariate(g, 12, shape=(2,), rng=3)
    y = measure(truth, S)
    allowed = np.arange(7) != 3
    fit = recover(S, y, D, alpha=1e-2, space="log", allowed=allowed)
    ref = recover(S, y, D[allowed], alpha=1e-2, space="log")
    assert np.all(fit.coef[:, 3] == 0)
    assert np.allclose(fit.coef[:, allowed], ref.coef, atol=1e-9)
    assert np.allclose(fit.lam, ref.lam)
    with pytest.raises(UvbrdfError, match="allowed"):
        recover(S, y, D, allowed=np.ones(3, bool))
