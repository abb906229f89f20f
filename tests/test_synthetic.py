"""The synthetic material library: definitions, physics sanity, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.brdf.coords import spherical_to_vector
from uvbrdf.brdf.models import GGX, dielectric_fresnel
from uvbrdf.library.synthetic import (
    TRAITS,
    Geometry,
    Lambertian,
    Microfacet,
    OrenNayar,
    SyntheticMaterial,
    conductor_fresnel,
    definition_hash,
    geometry,
    synthetic_materials,
)

MATS = synthetic_materials()


def _random_dirs(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v[:, 2] = np.abs(v[:, 2]) + 0.05
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def test_definitions_cover_the_families_and_traits():
    names = [m.name for m in MATS]
    assert 90 <= len(MATS) <= 120
    assert len(set(names)) == len(names)
    assert all(n.startswith("synth-") for n in names)
    assert {m.trait for m in MATS} == set(TRAITS)
    fams = {m.family for m in MATS}
    assert {"metal", "metallic-paint", "plastic", "acrylic", "phenolic", "fabric",
            "diffuse-paint", "wood", "rubber", "stone"} <= fams
    for t in TRAITS:
        assert sum(m.trait == t for m in MATS) >= 20
    for required in ("synth-gold-sharp", "synth-copper-broad", "synth-brass-sharp",
                     "synth-chrome-sharp", "synth-steel-broad", "synth-aluminium-sharp",
                     "synth-red-velvet", "synth-pink-felt"):
        assert required in names


def test_definitions_are_deterministic():
    again = synthetic_materials()
    assert [repr(m) for m in again] == [repr(m) for m in MATS]
    assert definition_hash() == definition_hash()


def test_conductor_fresnel_matches_complex_arithmetic():
    n, k = np.array([0.18, 0.42, 1.37]), np.array([3.42, 2.35, 1.77])
    c = np.linspace(0.0, 1.0, 41)[:, None]
    eta = n + 1j * k
    s2 = 1 - c**2
    ct = np.sqrt(1 - s2 / eta**2)
    rs = (c - eta * ct) / (c + eta * ct)
    rp = (eta * c - ct) / (eta * c + ct)
    ref = 0.5 * (np.abs(rs) ** 2 + np.abs(rp) ** 2)
    assert np.allclose(conductor_fresnel(n, k, c), ref, rtol=1e-9, atol=1e-12)
    # k = 0 is the dielectric of Cook & Torrance (models.dielectric_fresnel)
    c1 = np.linspace(0.01, 1.0, 50)
    assert np.allclose(conductor_fresnel(1.5, 0.0, c1), dielectric_fresnel(1.5, c1), rtol=1e-9)


def test_microfacet_ggx_equals_models_ggx_when_fresnel_is_one():
    rng = np.random.default_rng(0)
    wi, wo = _random_dirs(rng, 500), _random_dirs(rng, 500)
    lobe = SyntheticMaterial("x", TRAITS[0], "metal", (Microfacet(0.3, 1.0, 1e4),))
    ref = GGX(rho_d=0.0, F0=1.0, alpha=0.3).eval(wi, wo)
    # a conductor with huge k reflects ~everything (F ~ 1 - 4n/k^2)
    assert np.allclose(lobe.eval(wi, wo), ref, rtol=1e-6)


def test_oren_nayar_reduces_to_lambert_and_backscatters():
    rng = np.random.default_rng(1)
    wi, wo = _random_dirs(rng, 300), _random_dirs(rng, 300)
    g = geometry(wi, wo)
    assert np.allclose(OrenNayar((0.5, 0.4, 0.3), 0.0).f(g), Lambertian((0.5, 0.4, 0.3)).f(g))
    on = SyntheticMaterial("on", TRAITS[1], "diffuse-paint", (OrenNayar((0.5,) * 3, 0.5),))
    w = spherical_to_vector(1.0, 0.0)
    back = on.eval(w, w)[1]                                     # collocated
    forward = on.eval(w, spherical_to_vector(1.0, np.pi))[1]    # mirror configuration
    assert back > 1.2 * forward


@pytest.mark.parametrize("idx", range(0, len(MATS), 3))
def test_reciprocal_nonnegative_finite(idx):
    m = MATS[idx]
    rng = np.random.default_rng(idx)
    wi, wo = _random_dirs(rng, 400), _random_dirs(rng, 400)
    a, b = m.eval(wi, wo), m.eval(wo, wi)
    assert np.all(np.isfinite(a)) and np.all(a >= 0)
    assert np.allclose(a, b, rtol=1e-9, atol=1e-12)
    below = wo * np.array([1, 1, -1])
    assert np.all(m.eval(wi, below) == 0)


def test_values_are_on_the_merl_scale():
    th = np.radians(np.linspace(0.0, 80.0, 81))
    uni = np.stack([m.eval_angles(th, 0 * th, 0 * th) for m in MATS])    # (M, 81, 3)
    peaks = uni.max(axis=(1, 2))
    assert 200 < peaks.max() < 2000                     # sharpest metals: hundreds of 1/sr
    assert uni.min() > 0                                # every material has a floor (>0)
    mid = uni[:, 45, 1]                                 # theta_h = 45 deg, green
    assert np.all(mid < 1.0) and np.all(mid > 1e-4)
    diffuse = [i for i, m in enumerate(MATS) if m.family in ("diffuse-paint", "fabric")]
    assert np.all((mid[diffuse] > 0.005) & (mid[diffuse] < 0.35))


def test_energy_conservation_directional_albedo():
    n = 120
    t = (np.arange(n) + 0.5) / n * np.pi / 2
    p = (np.arange(2 * n) + 0.5) / (2 * n) * 2 * np.pi
    T, P = np.meshgrid(t, p, indexing="ij")
    wo = spherical_to_vector(T, P)
    dw = (np.pi / 2 / n) * (np.pi / n) * np.sin(T) * wo[..., 2]
    for m in MATS:
        for ti in (0.0, 1.0, 1.4):
            wi = np.broadcast_to(spherical_to_vector(ti, 0.0), wo.shape)
            albedo = (m.eval(wi, wo) * dw[..., None]).sum(axis=(0, 1))
            assert albedo.max() < 1.05, (m.name, ti, albedo)


def test_theta_d_dependence_is_nontrivial():
    """Most materials are not functions of theta_h alone (Fresnel, coats, sheen, retro)."""
    th = np.radians([2.0, 10.0, 25.0])
    td = np.radians(60.0)
    changed = 0
    for m in MATS:
        f0 = m.eval_angles(th, 0 * th, 0 * th)
        f1 = m.eval_angles(th, 0 * th + td, 0 * th + np.pi / 2)
        if np.max(np.abs(np.log(f1 / f0))) > 0.1:
            changed += 1
    assert changed >= 0.9 * len(MATS)


def test_metal_colour_whitens_at_grazing_theta_d():
    gold = next(m for m in MATS if m.name == "synth-gold-sharp")
    near = gold.eval_angles(0.0, 0.05, 0.0)
    graze = gold.eval_angles(0.0, np.radians(85.0), np.pi / 2)
    assert near[2] / near[0] < 0.6                    # gold: blue much weaker than red
    # Fresnel -> 1 at grazing: much whiter
    assert graze[2] / graze[0] > near[2] / near[0] + 0.25


def test_geometry_fields():
    g = geometry(spherical_to_vector(0.5, 0.0), spherical_to_vector(0.5, np.pi))
    assert isinstance(g, Geometry)
    assert np.isclose(g.cos_h[0], 1.0) and np.isclose(g.cos_phi[0], -1.0)
    assert np.isclose(g.cos_d[0], np.cos(0.5))
