"""Whole-table baselines: the Cook-Torrance fit (incl. a cross-check with Ngan et al.'s published
fits) and the bivariate (phi_d-averaged) model."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from uvbrdf.brdf.grid import Grid
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.analytic_fits import (
    M_GRID,
    CookTorranceFit,
    _CTBasis,
    bivariate_model,
    cook_torrance_lobe,
    fit_cook_torrance,
)
from uvbrdf.sampling.samples import bin_cosines, valid_bins

G = Grid(30, 15, 15)


def _truth(n: int = 4, seed: int = 0) -> CookTorranceFit:
    rng = np.random.default_rng(seed)
    m = M_GRID[rng.integers(15, 52, n)]          # roughness 0.005 .. 0.4, on the fit grid
    return CookTorranceFit(rho_d=rng.uniform(0.05, 0.5, (n, 3)), rho_s=rng.uniform(0.1, 1, (n, 3)),
                           F0=rng.uniform(0.05, 0.95, (n, 3)), m=m, sse=np.zeros(n))


def test_lobe_basis_equals_the_model_lobe():
    rows = np.flatnonzero(G.above_horizon())
    basis = _CTBasis(G, rows)
    for m in (0.01, 0.08, 0.3, 1.0):
        one, zero = basis.lobes(m)
        assert np.allclose(one, cook_torrance_lobe(G, m, 1.0, rows), rtol=1e-10, atol=0)
        assert np.allclose(zero, cook_torrance_lobe(G, m, 0.0, rows), rtol=1e-10, atol=0)
    with pytest.raises(UvbrdfError):
        basis.lobes(1.5)


def test_lobe_matches_ngan_cook_torrance_formula():
    # F_S D G / (4 cos_i cos_o), D = exp(-tan^2/m^2) / (pi m^2 cos^4), at one generic node
    th, td, pd = (a[1234] for a in G.angles())
    from uvbrdf.brdf.coords import half_diff_to_dirs

    wi, wo = half_diff_to_dirs(th, td, pd)
    ci, co, ch, cd = wi[2], wo[2], np.cos(th), np.cos(td)
    m, f0 = 0.2, 0.3
    D = np.exp(-np.tan(th) ** 2 / m**2) / (np.pi * m**2 * ch**4)
    Gv = min(1, 2 * ch * co / cd, 2 * ch * ci / cd)
    F = f0 + (1 - f0) * (1 - cd) ** 5
    expect = F * D * Gv / (4 * ci * co)
    assert np.isclose(cook_torrance_lobe(G, m, f0, [1234])[0], expect, rtol=1e-10)


@pytest.mark.parametrize("weighted", [False, True])
def test_fit_recovers_known_parameters(weighted):
    truth = _truth()
    table = np.where(G.above_horizon()[None, :, None], truth.evaluate(G), -1.0)
    ci, co = bin_cosines(G)
    fit = fit_cook_torrance(table, G, weights=ci * co if weighted else None)
    assert np.array_equal(fit.m, truth.m)
    assert np.allclose(fit.rho_d, truth.rho_d, rtol=1e-4)
    assert np.allclose(fit.rho_s, truth.rho_s, rtol=1e-4)
    assert np.allclose(fit.F0, truth.F0, rtol=1e-4, atol=1e-5)
    assert np.all(fit.sse < 1e-6 * (table.clip(0) ** 2).sum((1, 2)))


def test_fit_is_the_best_on_its_grid_and_physical():
    rng = np.random.default_rng(1)
    table = np.where(G.above_horizon()[None, :, None],
                     rng.uniform(0, 2, (3, G.size, 3)), -1.0).astype(np.float32)
    fit = fit_cook_torrance(table, G, m_grid=M_GRID[::8])
    assert np.all((fit.F0 >= 0) & (fit.F0 <= 1)) and np.all(fit.rho_d >= 0)
    assert np.all(fit.rho_s >= 0)
    # the reported sse is the real squared error of the evaluated fit
    rows = np.flatnonzero(G.above_horizon())
    E = fit.evaluate(G, rows=rows)
    sse = ((E - table[:, rows]) ** 2).sum((1, 2))
    assert np.allclose(sse, fit.sse, rtol=1e-5)
    # and no other roughness of the grid does better
    for m in M_GRID[::8]:
        one = fit_cook_torrance(table, G, m_grid=[m])
        assert np.all(fit.sse <= one.sse * (1 + 1e-9))


def test_fit_errors():
    with pytest.raises(UvbrdfError, match="shape"):
        fit_cook_torrance(np.zeros((2, 10, 3)), G)
    with pytest.raises(UvbrdfError, match="m_grid"):
        fit_cook_torrance(np.zeros((1, G.size, 3)), G, m_grid=[2.0])


def test_bivariate_model_averages_phi_d_over_measured_cells():
    rng = np.random.default_rng(2)
    T = rng.uniform(0, 1, (2, G.size, 3)).astype(np.float32)
    T[:, ~G.above_horizon()] = -1
    B = bivariate_model(T, G)
    X = T.reshape(2, *G.shape, 3)
    Bx = B.reshape(2, *G.shape, 3)
    assert np.allclose(Bx, Bx[:, :, :, :1])                   # phi_d-independent
    ok = X >= 0
    mean = np.where(ok, X, 0).sum(3) / np.maximum(ok.sum(3), 1)
    has = ok.sum(3) > 0
    assert np.allclose(Bx[:, :, :, 0][has], mean[has], atol=1e-6)
    assert np.all(Bx[:, :, :, 0][~has] == -1)
    # a phi_d-independent BRDF is its own bivariate model
    flat = np.repeat(X[:, :, :, :1], G.n_phi_d, axis=3).reshape(2, G.size, 3)
    flat = np.abs(flat)
    assert np.allclose(bivariate_model(flat, G), flat)
    assert bivariate_model(flat[0], G).shape == (G.size, 3)


@pytest.mark.shared
def test_fit_beats_ngan_published_parameters_on_merl_nbrdf(shared_dir, cache_dir):
    """Our cosine-weighted fit of the Neural-BRDF MERL tables is never worse than Ngan et al.'s
    published Cook-Torrance parameters (same model family) in the same objective, and its
    roughnesses agree with theirs."""
    from uvbrdf.library.core import load_library

    lib = load_library("merl-nbrdf", "coarse", data_dir=shared_dir, progress=False)
    g, T = lib.grid, lib.table
    ci, co = bin_cosines(g)
    w = ci * co
    fit = fit_cook_torrance(T, g, weights=w)
    with open(shared_dir / "merl_fits" / "ngan2005_cook_torrance.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["flag"] == "ok" and r["in_merl100"] == "1"]
    assert len(rows) >= 60
    idx = [lib.names.index(r["material"]) for r in rows]

    def col(r: dict, k: str) -> np.ndarray:
        return np.array([float(r[f"{k}_{c}"]) for c in "rgb"])

    ngan = CookTorranceFit(np.stack([col(r, "rho_d") for r in rows]),
                           np.stack([col(r, "rho_s") for r in rows]),
                           np.stack([[float(r["F0"])] * 3 for r in rows]),
                           np.array([float(r["m"]) for r in rows]), np.zeros(len(rows)))
    R = np.flatnonzero(valid_bins(T) & g.above_horizon())
    E = ngan.evaluate(g, rows=R)
    truth = np.maximum(T[idx][:, R], 0)
    sse_ngan = (((E - truth) * w[R][None, :, None]) ** 2).sum((1, 2))
    ratio = fit.sse[idx] / sse_ngan
    assert np.all(ratio <= 1.0)
    assert np.corrcoef(np.log(ngan.m), np.log(fit.m[idx]))[0, 1] > 0.85
