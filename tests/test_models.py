"""Unit tests of uvbrdf.brdf.models: closed forms, reciprocity, the collocated Eq. (1),
positivity."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.brdf import models as M
from uvbrdf.brdf.coords import half_diff_to_dirs, normalize, spherical_to_vector
from uvbrdf.errors import UvbrdfError


def _hemisphere(rng: np.random.Generator, n: int) -> np.ndarray:
    return spherical_to_vector(np.arccos(rng.uniform(0.02, 1.0, n)), rng.uniform(0, 2 * np.pi, n))


@pytest.fixture(scope="module")
def dirs() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    return _hemisphere(rng, 400), _hemisphere(rng, 400)


def _all_models() -> list[M.AnalyticBRDF]:
    return [
        M.Lambert(albedo=(0.2, 0.5, 0.8)),
        M.CookTorrance(rho_d=(0.05, 0.1, 0.2), F0=(0.9, 0.5, 0.04), m=0.15),
        M.CookTorrance(rho_d=0.1, F0=0.3, m=0.3, fresnel="schlick"),
        M.CookTorrance(rho_d=0.1, F0=0.04, m=0.08, fresnel="exact"),
        M.BlinnPhong(rho_d=(0.1, 0.3, 0.5), rho_s=0.2, n=80.0),
        M.Ward(rho_d=0.3, rho_s=(0.02, 0.05, 0.1), alpha=0.12),
        M.AshikhminShirley(R_d=0.4, R_s=(0.03, 0.2, 0.6), n=300.0),
        M.GGX(rho_d=0.2, F0=0.04, alpha=0.25),
    ]


def _close(got: np.ndarray, expect: np.ndarray, rtol: float = 1e-12) -> None:
    np.testing.assert_allclose(got, np.broadcast_to(expect, got.shape), rtol=rtol)


def _angles(wi: np.ndarray, wo: np.ndarray) -> tuple[np.ndarray, ...]:
    h = normalize(wi + wo)
    return wi[:, 2:3], wo[:, 2:3], h[:, 2:3], np.sum(wi * h, axis=1, keepdims=True)


# ---------------------------------------------------------------------------------- closed forms
def test_cook_torrance_closed_form(dirs):
    wi, wo = dirs
    ci, co, ch, cd = _angles(wi, wo)
    rd, f0, m = np.array([0.05, 0.1, 0.2]), np.array([0.9, 0.5, 0.04]), 0.15
    t2 = (1 - ch**2) / ch**2
    D = np.exp(-t2 / m**2) / (m**2 * ch**4)
    G = np.minimum(1, np.minimum(2 * ch * co / cd, 2 * ch * ci / cd))
    for fresnel, F in [
        ("constant", f0),
        ("schlick", f0 + (1 - f0) * (1 - cd) ** 5),
    ]:
        expect = rd + (1 - rd) * D * G * F / (np.pi * ci * co)
        _close(M.CookTorrance(rd, f0, m, fresnel=fresnel).eval(wi, wo), expect)


def test_exact_fresnel_formula():
    # Cook & Torrance (1982) Eq. 7 by hand at 60 degrees, eta = 1.5; and Schlick's limit values
    c, eta = 0.5, 1.5
    g = np.sqrt(eta**2 + c**2 - 1)
    f = 0.5 * (g - c) ** 2 / (g + c) ** 2 * (1 + (c * (g + c) - 1) ** 2 / (c * (g - c) + 1) ** 2)
    assert M.dielectric_fresnel(eta, c) == pytest.approx(f, rel=1e-14)
    # it is the mean of the s and p reflectances of Fresnel's equations
    st = np.sqrt(1 - c**2) / eta
    ct = np.sqrt(1 - st**2)
    rs = ((c - eta * ct) / (c + eta * ct)) ** 2
    rp = ((ct - eta * c) / (ct + eta * c)) ** 2
    assert M.dielectric_fresnel(eta, c) == pytest.approx(0.5 * (rs + rp), rel=1e-12)
    assert M.dielectric_fresnel(M.ior_from_f0(0.3), 1.0) == pytest.approx(0.3, rel=1e-12)
    assert M.dielectric_fresnel(1.5, 1e-9) == pytest.approx(1.0, abs=1e-6)
    assert M.schlick_fresnel(0.3, 0.5) == pytest.approx(0.3 + 0.7 * 0.5**5)


def test_blinn_phong_ward_as_ggx_closed_forms(dirs):
    wi, wo = dirs
    ci, co, ch, cd = _angles(wi, wo)
    t2 = (1 - ch**2) / ch**2
    bp = M.BlinnPhong(rho_d=0.3, rho_s=0.2, n=80.0).eval(wi, wo)
    _close(bp, 0.3 / np.pi + 0.2 * 82 / (2 * np.pi) * ch**80)
    wd = M.Ward(rho_d=0.3, rho_s=0.05, alpha=0.12).eval(wi, wo)
    lobe = np.exp(-t2 / 0.0144) / (4 * np.pi * 0.0144 * np.sqrt(ci * co))
    _close(wd, 0.3 / np.pi + 0.05 * lobe)
    rs, rdd, n = 0.2, 0.4, 300.0
    F = rs + (1 - rs) * (1 - cd) ** 5
    spec = (n + 1) / (8 * np.pi) * ch**n / (cd * np.maximum(ci, co)) * F
    diff = 28 * rdd / (23 * np.pi) * (1 - rs) * (1 - (1 - ci / 2) ** 5) * (1 - (1 - co / 2) ** 5)
    _close(M.AshikhminShirley(rdd, rs, n).eval(wi, wo), diff + spec)
    a2 = 0.25**2
    D = a2 / (np.pi * ch**4 * (a2 + t2) ** 2)

    def g1(c):
        return 2 / (1 + np.sqrt(1 + a2 * (1 - c**2) / c**2))

    ggx = 0.2 / np.pi + (0.04 + 0.96 * (1 - cd) ** 5) * D * g1(ci) * g1(co) / (4 * ci * co)
    _close(M.GGX(0.2, 0.04, 0.25).eval(wi, wo), ggx)


def test_distribution_normalisations():
    # the paper's Beckmann D has no 1/pi: its projected integral is pi; GGX's D integrates to 1
    th = np.linspace(0, np.pi / 2, 200001)[:-1]
    c, s = np.cos(th), np.sin(th)
    t2 = np.tan(th) ** 2
    m2 = 0.3**2
    d_ct = np.exp(-t2 / m2) / (m2 * c**4)
    assert np.trapezoid(d_ct * c * s, th) * 2 * np.pi == pytest.approx(np.pi, rel=1e-6)
    d_ggx = m2 / (np.pi * c**4 * (m2 + t2) ** 2)
    assert np.trapezoid(d_ggx * c * s, th) * 2 * np.pi == pytest.approx(1.0, rel=1e-6)


# ---------------------------------------------------------------------------------- symmetries
@pytest.mark.parametrize("brdf", _all_models(), ids=lambda b: f"{b.name}")
def test_reciprocity(brdf, dirs):
    wi, wo = dirs
    np.testing.assert_allclose(brdf.eval(wi, wo), brdf.eval(wo, wi), rtol=1e-13, atol=0)


@pytest.mark.parametrize("brdf", _all_models(), ids=lambda b: f"{b.name}")
def test_non_negative_and_zero_below_horizon(brdf, dirs):
    wi, wo = dirs
    f = brdf.eval(wi, wo)
    assert f.shape == (len(wi), 3)
    assert np.all(np.isfinite(f)) and np.all(f >= 0)
    flip = wo * np.array([1, 1, -1])
    assert np.all(brdf.eval(wi, flip) == 0)
    assert np.all(brdf.eval(flip, wi) == 0)
    assert np.all(brdf.eval(flip, flip) == 0)


@pytest.mark.parametrize("brdf", _all_models(), ids=lambda b: f"{b.name}")
def test_isotropy_and_world_frame(brdf, dirs):
    wi, wo = dirs
    a = 0.7  # rotate both directions about the normal: an isotropic BRDF does not change
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    np.testing.assert_allclose(brdf.eval(wi @ R.T, wo @ R.T), brdf.eval(wi, wo), rtol=1e-10)
    # eval_nlv on a tilted normal equals eval in the local frame
    n = normalize(np.array([0.3, -0.2, 0.9]))
    from uvbrdf.brdf.coords import local_frame

    frame = local_frame(n)  # rows t, b, n: world = local @ frame
    got = brdf.eval_nlv(n, 2.5 * (wi @ frame), wo @ frame)
    np.testing.assert_allclose(got, brdf.eval(wi, wo), rtol=1e-10)


# ---------------------------------------------------------------------------------- univariate
def test_collocated_cook_torrance_is_eq1():
    th = np.radians(np.linspace(0.0, 89.0, 90))
    rd, f0, m = 0.08, 0.6, 0.25
    D = np.exp(-np.tan(th) ** 2 / m**2) / (m**2 * np.cos(th) ** 4)
    G = np.minimum(1, 2 * np.cos(th) ** 2)
    eq1 = rd + (1 - rd) * D * G * f0 / (np.pi * np.cos(th) ** 2)
    for fresnel in ("constant", "schlick", "exact"):  # F(theta_d = 0) = F0 for all three
        ct = M.CookTorrance(rd, f0, m, fresnel=fresnel)
        np.testing.assert_allclose(ct.univariate(th)[:, 1], eq1, rtol=1e-12)
        w = spherical_to_vector(th, 0.4)  # wi = wo = h: the paper's collocated setup
        np.testing.assert_allclose(ct.eval(w, w)[:, 0], eq1, rtol=1e-12)
    # the floor rho_d is the limit at theta_h -> pi/2 (Sec. 3.1)
    assert M.CookTorrance(rd, f0, m).univariate(np.radians(89.0))[0] == pytest.approx(rd)


def test_univariate_offset_geometry():
    th = np.radians(np.linspace(0.0, 80.0, 17))
    td = np.radians(6.0)
    wi, wo = half_diff_to_dirs(th, np.full_like(th, td), np.full_like(th, np.pi / 2))
    # phi_d = pi/2: light and view symmetric about the half vector, cos_i = cos_o = cos_h cos_d
    np.testing.assert_allclose(wi[:, 2], np.cos(th) * np.cos(td), atol=1e-15)
    np.testing.assert_allclose(wo[:, 2], wi[:, 2], atol=1e-15)
    np.testing.assert_allclose(np.degrees(np.arccos(np.sum(wi * wo, 1))), 12.0, rtol=1e-9)
    for brdf in _all_models():
        np.testing.assert_allclose(brdf.univariate(th, td), brdf.eval(wi, wo), rtol=1e-13)
        np.testing.assert_allclose(brdf.univariate(th), brdf.eval_angles(th, 0 * th, 0 * th),
                                   rtol=1e-13)


def test_cook_torrance_rejects_unknown_fresnel():
    with pytest.raises(UvbrdfError, match="fresnel"):
        M.CookTorrance(fresnel="fast")


def test_registry():
    assert set(M.MODELS) == {"lambert", "cook-torrance", "blinn-phong", "ward",
                             "ashikhmin-shirley", "ggx"}
    for name, cls in M.MODELS.items():
        assert cls.name == name
