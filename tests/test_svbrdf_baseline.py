"""The Lambert + global-lobe baseline renders through the one forward model."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.brdf.microfacet import beckmann_ndf
from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.baseline import fit_baseline


def test_baseline_render_is_e_rho_cos_over_r2_with_the_beckmann_lobe() -> None:
    st, _ = fewphoto_scene("lid", resolution=10, seed=0)
    b = fit_baseline(st)
    cam, light, axis = np.array([0.01, 0.0, 0.2]), np.array([0.02, 0.01, 0.2]), [0, 0, -1.0]
    img = b.render(cam, light, 2.0, axis, 3.0)
    p = st.world_points[4, 7].astype(float)
    ld, vd = light - p, cam - p
    r = np.linalg.norm(ld)
    ld, vd = ld / r, vd / np.linalg.norm(vd)
    h = (ld + vd) / np.linalg.norm(ld + vd)
    rho = b.albedo[4, 7] / np.pi + b.ks * beckmann_ndf(h[2], b.m) / (4 * ld[2] * vd[2])
    expect = 2.0 * ld[2] ** 3 / r**2 * rho * ld[2]            # falloff cos^3 about -z
    np.testing.assert_allclose(img[4, 7], expect, rtol=1e-5)
    np.testing.assert_array_equal(b.render(cam, light), b.render(cam, light, 1.0, axis, 0.0))
    with pytest.raises(UvbrdfError, match="empty grid"):
        fit_baseline(st, roughness=[])
