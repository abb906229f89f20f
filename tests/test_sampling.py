"""Sampling operators S of Sec. 3.2: where they sample, how they read a table, noise, optimal."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.models import CookTorrance
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.operators import RANDOM_METHODS, bivariate, isotropic, sample, univariate
from uvbrdf.sampling.optimal_design import optimal
from uvbrdf.sampling.samples import (
    add_noise,
    at_angles,
    bin_cosines,
    design_matrix,
    measure,
    valid_bins,
)

G = Grid(30, 15, 15)


def _library(grid: Grid, n: int = 8, seed: int = 0) -> np.ndarray:
    """A small library of Cook-Torrance materials tabulated on ``grid`` (-1 below horizon)."""
    rng = np.random.default_rng(seed)
    th, td, pd = grid.angles()
    above = grid.above_horizon()
    out = []
    for _ in range(n):
        ct = CookTorrance(rho_d=rng.uniform(0.02, 0.3, 3), F0=rng.uniform(0.05, 0.9, 3),
                          m=rng.uniform(0.05, 0.5), fresnel="schlick")
        v = ct.eval_angles(th, td, pd)
        out.append(np.where(above[:, None], v, -1.0))
    return np.stack(out).astype(np.float32)


def test_univariate_reads_the_collocated_slice_at_distinct_bins():
    S = univariate(G, 12, shape=(4, 3), rng=1)
    assert S.index.shape == (4, 3, 12, 1) and S.batch_shape == (4, 3) and S.n_samples == 12
    assert np.all(S.theta_d == 0) and np.all(S.phi_d == 0)
    assert np.all(np.isin(S.index, G.univariate_indices()))
    flat = S.index[..., 0].reshape(-1, 12)
    assert all(len(set(r.tolist())) == 12 for r in flat)          # no repeated bin per trial
    # nearest reads follow MERL's floor rule at the sample's own angle
    assert np.array_equal(S.index[..., 0], G.nearest_index(S.theta_h, S.theta_d, S.phi_d))
    # collocated: cos theta_i = cos theta_o = cos theta_h
    ci, co = S.cosines()
    assert np.allclose(ci, np.cos(S.theta_h)) and np.allclose(co, ci)


def test_univariate_grid_spacing_is_uniform_over_bins():
    S = univariate(G, 5, shape=(4000,), rng=3)
    i_h = S.index[..., 0] // (G.n_theta_d * G.n_phi_d)
    counts = np.bincount(i_h.ravel(), minlength=G.n_theta_h)
    expect = 4000 * 5 / G.n_theta_h
    assert counts.min() > 0.75 * expect and counts.max() < 1.25 * expect


def test_univariate_stratified_puts_one_sample_in_each_stratum():
    K = 10
    S = univariate(G, K, shape=(50,), rng=2, spacing="stratified")
    u = np.sqrt(S.theta_h / (np.pi / 2)) * G.n_theta_h
    stratum = np.floor(u / G.n_theta_h * K).astype(int)
    assert np.array_equal(stratum, np.broadcast_to(np.arange(K), stratum.shape))
    assert sample("univariate-stratified", G, K, rng=2).method == "univariate-stratified"


def test_same_seed_same_samples_and_different_seed_differs():
    for m in RANDOM_METHODS:
        a = sample(m, G, 10, shape=(3,), rng=7)
        b = sample(m, G, 10, shape=(3,), rng=7)
        c = sample(m, G, 10, shape=(3,), rng=8)
        assert np.array_equal(a.index, b.index) and np.array_equal(a.theta_h, b.theta_h)
        assert not np.array_equal(a.theta_h, c.theta_h)


def test_bivariate_samples_theta_h_theta_d_at_phi_d_half_pi():
    S = bivariate(G, 25, shape=(6,), rng=0)
    assert np.allclose(S.phi_d, np.pi / 2)
    k_p = int(np.floor(0.5 * G.n_phi_d))
    i_p = S.index[..., 0] % G.n_phi_d
    assert np.all(i_p == k_p)
    assert np.all(G.above_horizon()[S.index])
    ci, co = S.cosines()          # at phi_d = pi/2: cos theta_i = cos theta_o = cos th cos td
    assert np.allclose(ci, np.cos(S.theta_h) * np.cos(S.theta_d))
    assert np.allclose(co, ci)
    flat = S.index[..., 0]
    assert all(len(set(r.tolist())) == 25 for r in flat)


def test_isotropic_hemisphere_pairs_are_uniform_in_solid_angle_and_valid():
    S = isotropic(G, 400, shape=(20,), rng=0)
    ci, co = S.cosines()
    # uniform in solid angle: cos theta is uniform on (0, 1) -> mean 1/2, variance 1/12
    assert abs(ci.mean() - 0.5) < 0.02 and abs(co.mean() - 0.5) < 0.02
    assert abs(ci.var() - 1 / 12) < 0.01
    assert np.all(G.above_horizon()[S.index])
    # few hemisphere pairs come near the specular peak, unlike a uniform draw over the bins
    Sg = isotropic(G, 400, shape=(20,), rng=0, spacing="grid")
    assert np.mean(S.theta_h < np.radians(5)) < 0.02 < np.mean(Sg.theta_h < np.radians(5))


def test_isotropic_respects_a_valid_mask():
    th, td, pd = G.angles()
    valid = G.above_horizon() & (td < np.radians(40))
    for spacing in ("hemisphere", "grid"):
        for interp in ("nearest", "trilinear"):
            S = isotropic(G, 50, shape=(4,), rng=1, valid=valid, spacing=spacing, interp=interp)
            used = S.index[S.weight > 0]
            assert valid[used].all()


def test_trilinear_reads_are_exact_on_tables_linear_in_the_warped_coordinates():
    i_h, i_d, i_p = np.meshgrid(np.arange(G.n_theta_h), np.arange(G.n_theta_d),
                                np.arange(G.n_phi_d), indexing="ij")
    table = np.stack([2.0 * i_h + 0.5 * i_d, 1.0 + 0 * i_h, 3.0 * i_d], -1).reshape(-1, 3)
    for fn in (univariate, bivariate):
        S = fn(G, 10, shape=(5,), rng=4, interp="trilinear")
        assert S.index.shape[-1] == 8
        assert np.allclose(S.weight.sum(-1), 1.0, atol=1e-6)
        u = np.sqrt(S.theta_h / (np.pi / 2)) * G.n_theta_h
        v = S.theta_d / (np.pi / 2) * G.n_theta_d
        u, v = np.minimum(u, G.n_theta_h - 1), np.minimum(v, G.n_theta_d - 1)
        got = S.apply(table)
        assert np.allclose(got[..., 0], 2 * u + 0.5 * v, atol=1e-4)
        assert np.allclose(got[..., 1], 1.0, atol=1e-6)
        assert np.allclose(got[..., 2], 3 * v, atol=1e-4)


def test_apply_measure_and_design_matrix_agree():
    T = _library(G, 5)
    S = bivariate(G, 7, shape=(2, 3), rng=5)
    A = design_matrix(T, S)
    assert A.shape == (2, 3, 7, 5, 3)
    for m in range(5):
        assert np.allclose(A[..., m, :], S.apply(T[m]))
        assert np.allclose(measure(T[m], S), S.apply(T[m]))
    # negative (unmeasured) cells read as zero
    S0 = at_angles(G, [np.radians(80)], [np.radians(80)], [0.0])
    assert T[0][S0.index[0, 0], 0] < 0 and np.all(S0.apply(T[0]) == 0)


def test_noise_is_relative_gaussian_and_reproducible():
    y = np.full((200, 50, 3), 2.0)
    a = add_noise(y, 0.05, rng=0)
    assert np.array_equal(a, add_noise(y, 0.05, rng=0))
    r = a / y - 1
    assert abs(r.mean()) < 0.002 and abs(r.std() - 0.05) < 0.002
    T = _library(G, 1)[0]
    S = univariate(G, 20, rng=0)
    noisy = measure(T, S, noise=0.1, rng=1)
    assert not np.allclose(noisy, measure(T, S))
    with pytest.raises(UvbrdfError):
        add_noise(y, -0.1)


def test_valid_bins_and_bin_cosines():
    T = _library(G, 3)
    T[1, 5] = -1.0
    v = valid_bins(T)
    assert not v[5] and np.array_equal(v & ~np.isin(np.arange(G.size), [5]),
                                       G.above_horizon() & (np.arange(G.size) != 5))
    ci, co = bin_cosines(G)
    assert ci.min() >= 0 and np.allclose(ci[G.univariate_indices()],
                                         np.cos(G.theta_h_nodes()))


def _pc_condition(T: np.ndarray, idx: np.ndarray, k: int) -> float:
    X = np.maximum(T, 0).transpose(1, 2, 0).reshape(T.shape[1], 3, -1)   # (N, 3, M)
    rows = np.flatnonzero(valid_bins(T) & G.above_horizon())
    Xa = X[rows].reshape(-1, T.shape[0])
    ev, V = np.linalg.eigh(Xa.T @ Xa)
    V, ev = V[:, ::-1][:, :k], ev[::-1][:k]
    Q = (X[idx].reshape(-1, T.shape[0]) @ V) / np.sqrt(ev)
    s = np.linalg.svd(Q, compute_uv=False)
    return float(s[0] / s[-1])


def test_optimal_is_better_conditioned_than_random_sets():
    T = _library(G, 12, seed=3)
    K = 8
    S = optimal(T, G, K, rng=0, n_candidates=3000)
    idx = S.index[:, 0]
    assert S.method == "optimal" and len(set(idx.tolist())) == K
    assert (valid_bins(T) & G.above_horizon())[idx].all()
    # the nodes' angles are the chosen bins' own
    assert np.array_equal(G.nearest_index(S.theta_h, S.theta_d, S.phi_d), idx)
    kappa = _pc_condition(T, idx, K)
    rng = np.random.default_rng(1)
    rows = np.flatnonzero(valid_bins(T) & G.above_horizon())
    rand = [_pc_condition(T, rng.choice(rows, K, replace=False), K) for _ in range(50)]
    assert kappa < np.median(rand)
    # deterministic for a seed; ``atoms`` selects the training materials without a copy
    assert np.array_equal(optimal(T, G, K, rng=0, n_candidates=3000).index, S.index)
    sub = optimal(T, G, K, rng=0, n_candidates=3000, atoms=np.arange(1, 12))
    sub2 = optimal(T[1:], G, K, rng=0, n_candidates=3000)
    assert np.array_equal(sub.index, sub2.index)


def test_bad_inputs_raise_project_errors():
    with pytest.raises(UvbrdfError, match="Grid"):
        univariate((30, 15, 15), 5)  # type: ignore[arg-type]
    with pytest.raises(UvbrdfError, match="interp"):
        univariate(G, 5, interp="cubic")
    with pytest.raises(UvbrdfError, match="spacing"):
        bivariate(G, 5, spacing="sobol")
    with pytest.raises(UvbrdfError, match="method"):
        sample("tetravariate", G, 5)
    with pytest.raises(UvbrdfError, match="table"):
        univariate(G, 5, rng=0).apply(np.zeros((10, 3)))
    with pytest.raises(UvbrdfError, match="dictionary"):
        design_matrix(np.zeros((2, 10, 3)), univariate(G, 5, rng=0))
    with pytest.raises(UvbrdfError, match="valid"):
        univariate(G, 5, valid=np.zeros(G.size, bool))
