"""Tests of uvbrdf.sampling.crb: Fisher information, Cramer-Rao bounds, designs, Monte Carlo
efficiency."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.brdf import models as M
from uvbrdf.brdf.coords import dirs_to_half_diff, half_diff_to_dirs
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.crb import (
    compare_designs,
    crb,
    design,
    fisher_information,
    jacobian,
    monte_carlo,
    parameter_names,
    simulate_univariate,
)


def _slice_dirs(th: np.ndarray, td: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    return half_diff_to_dirs(th, np.full_like(th, td), np.full_like(th, np.pi / 2))


def test_lambert_bound_closed_form():
    # rho = A/pi, relative noise sigma: I = K (1/sigma^2 + 2) / A^2
    th = np.radians(np.linspace(0, 60, 12))
    wi, wo = _slice_dirs(th)
    b = crb(M.Lambert(albedo=0.4), wi, wo, sigma=0.05)
    assert b.std[0] == pytest.approx(0.4 / np.sqrt(12 * (1 / 0.05**2 + 2)), rel=1e-8)
    assert b["albedo"] == pytest.approx(1 / np.sqrt(12 * (400 + 2)), rel=1e-8)
    fa = fisher_information(M.Lambert(albedo=0.4), wi, wo, 0.05, noise="absolute")
    assert fa[0, 0] == pytest.approx(12 / (np.pi**2 * 0.05**2), rel=1e-8)


def test_jacobian_matches_analytic_derivatives():
    th = np.radians(np.linspace(0.0, 40.0, 9))
    rd, f0, m = 0.1, 0.5, 0.2
    wi, wo = _slice_dirs(th)
    v, J = jacobian(M.CookTorrance(rd, f0, m), wi, wo)
    t = np.tan(th) ** 2
    c = np.cos(th)
    S = np.minimum(1, 2 * c**2) * np.exp(-t / m**2) / (np.pi * m**2 * c**6)  # rho = rd+(1-rd)F0 S
    np.testing.assert_allclose(v, rd + (1 - rd) * f0 * S, rtol=1e-12)
    np.testing.assert_allclose(J[:, 0], 1 - f0 * S, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(J[:, 1], (1 - rd) * S, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(J[:, 2], (1 - rd) * f0 * S * (2 * t / m**3 - 2 / m), rtol=1e-6,
                               atol=1e-9)


def test_bound_scales_with_budget_and_noise():
    th = np.radians(np.linspace(0.0, 80.0, 15))
    ct = M.CookTorrance(0.1, 0.5, 0.15, fresnel="schlick")
    wi, wo = _slice_dirs(th)
    b1 = crb(ct, wi, wo, sigma=0.01)
    b2 = crb(ct, np.concatenate([wi] * 4), np.concatenate([wo] * 4), sigma=0.01)
    np.testing.assert_allclose(b2.std, b1.std / 2, rtol=1e-9)  # 4x the samples: half the std
    b3 = crb(ct, wi, wo, sigma=0.1)
    ratio = np.sqrt((1 / 0.01**2 + 2) / (1 / 0.1**2 + 2))
    np.testing.assert_allclose(b3.std, b1.std * ratio, rtol=1e-9)
    assert b1.names == ("rho_d", "F0", "m") and parameter_names(ct) == b1.names
    # the covariance is the inverse of the information
    F = fisher_information(ct, wi, wo, 0.01)
    np.testing.assert_allclose(b1.cov @ F, np.eye(3), atol=1e-8)


def test_design_that_misses_the_lobe_has_infinite_bound():
    th = np.radians(np.linspace(40.0, 70.0, 20))
    b = crb(M.CookTorrance(0.1, 0.5, 0.03), *_slice_dirs(th), sigma=0.01)
    assert np.all(np.isinf(b.std))


def test_designs_geometry_and_reproducibility():
    rng = np.random.default_rng(0)
    wi, wo = design("univariate", 50, rng, theta_h_max=np.radians(40.0))
    np.testing.assert_allclose(wi, wo, atol=1e-15)
    th, _, td, _ = dirs_to_half_diff(wi, wo)
    assert th.max() <= np.radians(40.0) + 1e-12 and np.all(td < 1e-12)
    wi, wo = design("univariate", 50, rng, theta_d=np.radians(5.0))
    _, _, td, pd = dirs_to_half_diff(wi, wo)
    np.testing.assert_allclose(td, np.radians(5.0), atol=1e-12)
    np.testing.assert_allclose(np.abs(pd), np.pi / 2, atol=1e-9)
    wi, wo = design("bivariate", 500, rng, size=3)
    assert wi.shape == (3, 500, 3)
    np.testing.assert_allclose(wi[..., 2], wo[..., 2], atol=1e-14)  # phi_d = pi/2
    assert np.all(wi[..., 2] > 0)
    wi, wo = design("isotropic", 4000, rng)
    assert np.all(wi[:, 2] >= 0) and np.all(wo[:, 2] >= 0)
    assert np.mean(wi[:, 2]) == pytest.approx(0.5, abs=0.03)  # uniform in solid angle
    a = design("isotropic", 10, np.random.default_rng(3))
    b = design("isotropic", 10, np.random.default_rng(3))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_univariate_beats_isotropic_for_a_shiny_material():
    out = compare_designs(M.CookTorrance(0.05, 0.5, 0.05, fresnel="schlick"), 20,
                          np.random.default_rng(1), n_draws=100)
    med = {k: np.median(v["m"]) for k, v in out.items()}
    assert med["univariate"] < 0.5 * med["isotropic"]
    assert out["univariate"].rel_std.shape == (100, 3)


@pytest.mark.parametrize("params", [(0.05, 0.5, 0.05), (0.2, 0.2, 0.4)])
def test_estimator_reaches_the_bound(params):
    th = np.radians(np.linspace(0.0, 85.0, 20))
    mc = monte_carlo(M.CookTorrance(*params, fresnel="schlick"), th, sigma=0.01, n_trials=1500,
                     rng=np.random.default_rng(2))
    assert np.all(mc.efficiency > 0.85) and np.all(mc.efficiency < 1.15), mc.efficiency
    assert np.all(np.abs(mc.bias) < 0.15)
    assert mc.identifiable > 0.99
    # the offset case, and another model
    mc = monte_carlo(M.Ward(0.3, 0.05, 0.15), th, np.radians(5.0), sigma=0.02, n_trials=1500,
                     rng=np.random.default_rng(3))
    assert np.all(mc.efficiency > 0.85) and np.all(mc.efficiency < 1.15), mc.efficiency


def test_simulate_univariate_noise_statistics():
    th = np.radians(np.linspace(0.0, 60.0, 10))
    ct = M.CookTorrance()
    y = simulate_univariate(ct, th, sigma=0.05, n_trials=4000, rng=np.random.default_rng(0),
                            channel=0)
    rel = y / ct.univariate(th)[:, 0] - 1
    assert y.shape == (4000, 10)
    assert np.std(rel) == pytest.approx(0.05, rel=0.03)
    assert abs(np.mean(rel)) < 0.003


def test_bad_input():
    rng = np.random.default_rng(0)
    with pytest.raises(UvbrdfError, match="unknown design"):
        design("random", 10, rng)
    with pytest.raises(UvbrdfError, match="budget"):
        design("univariate", 0, rng)
    wi, wo = design("univariate", 10, rng)
    with pytest.raises(UvbrdfError, match="sigma"):
        crb(M.CookTorrance(), wi, wo, sigma=0.0)
    with pytest.raises(UvbrdfError, match="noise"):
        fisher_information(M.CookTorrance(), wi, wo, 0.01, noise="poisson")
    with pytest.raises(UvbrdfError, match="no univariate estimator"):
        monte_carlo(M.GGX(), np.radians([0, 10, 20, 30.0]), rng=rng)
    with pytest.raises(UvbrdfError, match="rng"):
        simulate_univariate(M.Ward(), np.radians([0, 10.0]), sigma=0.1)
