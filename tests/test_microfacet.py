"""The microfacet distributions written once (brdf/microfacet.py) and their users."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.brdf import microfacet as mf
from uvbrdf.brdf.models import GGX, CookTorrance


@pytest.mark.parametrize("ndf", [mf.ggx_ndf, mf.beckmann_ndf])
@pytest.mark.parametrize("width", [0.1, 0.3, 0.6])
def test_ndfs_are_normalised_projected_areas(ndf, width) -> None:  # type: ignore[no-untyped-def]
    # int D(h) cos(theta_h) d omega_h = 1 (Walter et al. 2007, Eq. 4)
    th = np.linspace(0, np.pi / 2, 200001)[:-1]
    f = ndf(np.cos(th), width) * np.cos(th) * np.sin(th) * 2 * np.pi
    assert float(np.trapezoid(f, th)) == pytest.approx(1.0, rel=2e-3)


def test_ggx_matches_its_closed_form_and_the_models() -> None:
    c = np.linspace(0.05, 1, 50)
    a = 0.27
    np.testing.assert_allclose(mf.ggx_ndf(c, a),
                               a**2 / (np.pi * (c**2 * (a**2 - 1) + 1) ** 2), rtol=1e-12)
    t = np.sqrt(1 - c**2) / c
    np.testing.assert_allclose(mf.ggx_smith_g1(c, a), 2 / (1 + np.sqrt(1 + a**2 * t**2)))
    up = np.array([0.0, 0.0, 1.0])
    assert GGX(0.0, 1.0, a).eval(up, up)[0] == pytest.approx(
        mf.ggx_ndf(1.0, a) / 4)                               # F = G = 1 at normal incidence


def test_beckmann_matches_cook_torrance_and_the_baseline_lobe() -> None:
    from uvbrdf.svbrdf.baseline import beckmann_lobe

    c = np.linspace(0.2, 1, 30)
    m = 0.35
    ref = np.exp(-(1 - c**2) / (c**2 * m**2)) / (np.pi * m**2 * c**4)
    np.testing.assert_allclose(mf.beckmann_ndf(c, m), ref, rtol=1e-12)
    np.testing.assert_allclose(beckmann_lobe(c, 1.0, 1.0, m), ref / 4, rtol=1e-12)
    up = np.array([0.0, 0.0, 1.0])
    ct = CookTorrance(rho_d=0.0, m=m, F0=1.0)
    assert ct.eval(up, up)[0] == pytest.approx(mf.beckmann_ndf(1.0, m), rel=1e-12)
    g = mf.beckmann_smith_g1(np.array([0.05, 0.5, 0.999]), m)
    assert 0 < g[0] < g[1] <= g[2] == 1.0
