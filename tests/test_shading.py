"""The forward image-formation model (uvbrdf.capture.shading): angles, table evaluation, shading."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.brdf import models
from uvbrdf.brdf.coords import dirs_to_half_diff, half_diff_to_dirs, normalize, spherical_to_vector
from uvbrdf.brdf.grid import Grid, as_grid
from uvbrdf.capture.shading import (
    eval_table,
    geometry_at,
    local_angles,
    render_points,
    render_stack_pixels,
    shade,
)
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.errors import UvbrdfError


def _random_dirs(rng: np.random.Generator, n: int, max_theta: float) -> np.ndarray:
    th = np.arccos(rng.uniform(np.cos(max_theta), 1.0, n))
    return spherical_to_vector(th, rng.uniform(0, 2 * np.pi, n))


def _tabulate(grid: Grid, mods: list[models.AnalyticBRDF]) -> np.ndarray:
    th, td, pd = grid.angles()
    return np.stack([m.eval_angles(th, td, pd) for m in mods]).astype(np.float32)


@pytest.fixture(scope="module")
def medium_table() -> tuple[Grid, list[models.AnalyticBRDF], np.ndarray]:
    g = as_grid("medium")
    mods = [models.Lambert(albedo=(0.5, 0.3, 0.2)),
            models.CookTorrance(rho_d=0.05, F0=0.5, m=0.3),
            models.GGX(rho_d=0.1, F0=0.04, alpha=0.3)]
    return g, mods, _tabulate(g, mods)


# -- local_angles ------------------------------------------------------------------------------
def test_local_angles_are_frame_invariant_and_match_world_geometry() -> None:
    rng = np.random.default_rng(1)
    n = normalize(_random_dirs(rng, 500, 0.6))
    l = normalize(_random_dirs(rng, 500, 1.0))
    v = normalize(_random_dirs(rng, 500, 1.0))
    th, td, pd = local_angles(n, l, v)
    # theta_h is the angle between the normal and the world half vector
    h = normalize(l + v)
    np.testing.assert_allclose(np.cos(th), np.sum(n * h, -1), atol=1e-10)
    # theta_d is half the angle between l and v
    np.testing.assert_allclose(np.cos(2 * td), np.sum(l * v, -1), atol=1e-10)
    # rebuilding local directions from the angles reproduces n.l and n.v
    wi, wo = half_diff_to_dirs(th, td, pd)
    np.testing.assert_allclose(wi[:, 2], np.sum(n * l, -1), atol=1e-9)
    np.testing.assert_allclose(wo[:, 2], np.sum(n * v, -1), atol=1e-9)


def test_local_angles_broadcast_normals_over_photos() -> None:
    rng = np.random.default_rng(2)
    n = normalize(_random_dirs(rng, 7, 0.5))  # 7 pixels
    l = normalize(_random_dirs(rng, 3 * 7, 1.0)).reshape(3, 7, 3)  # 3 photos
    v = normalize(_random_dirs(rng, 3 * 7, 1.0)).reshape(3, 7, 3)
    th, td, pd = local_angles(n, l, v)
    assert th.shape == (3, 7)
    th2, td2, pd2 = local_angles(np.broadcast_to(n, (3, 7, 3)), l, v)
    np.testing.assert_array_equal(th, th2)
    np.testing.assert_array_equal(pd, pd2)


def test_collocated_light_gives_univariate_angles() -> None:
    n = np.array([0.0, 0.0, 1.0])
    w = spherical_to_vector(0.4, 1.3)
    th, td, pd = local_angles(n, w, w)
    assert float(td) == 0.0 and float(pd) == 0.0
    assert float(th) == pytest.approx(0.4, abs=1e-12)


# -- eval_table --------------------------------------------------------------------------------
def test_eval_table_reproduces_nodes_exactly() -> None:
    g = Grid(12, 6, 8)
    rng = np.random.default_rng(3)
    table = rng.uniform(0.1, 2.0, (2, g.size, 3)).astype(np.float32)
    th, td, pd = g.angles()
    pick = rng.choice(g.size, 50, replace=False)
    for mode in ("trilinear", "nearest"):
        v = eval_table(table, g, th[pick], td[pick], pd[pick], interpolation=mode)
        np.testing.assert_allclose(v, table[:, pick].transpose(1, 0, 2), rtol=2e-6)


def test_eval_table_trilinear_matches_analytic_models(medium_table) -> None:
    """Measured accuracy of trilinear lookups on the 'medium' grid (90 x 45 x 45).

    Lambert is exact (float32); smooth lobes (Cook-Torrance m = 0.3, GGX alpha = 0.3) are
    within 1.5 % relative at the 99th percentile and 2.5 % worst case over 20 000 random
    geometries with both directions within 69 degrees of the normal (measured: p99 0.8 % and
    0.6 %, max 1.3 % and 1.3 %).
    """
    g, mods, table = medium_table
    rng = np.random.default_rng(4)
    wi = _random_dirs(rng, 20000, 1.2)
    wo = _random_dirs(rng, 20000, 1.2)
    th, _, td, pd = dirs_to_half_diff(wi, wo)
    v = eval_table(table, g, th, td, pd)
    assert v.shape == (20000, 3, 3) and v.dtype == np.float32
    for k, m in enumerate(mods):
        ref = m.eval(wi, wo)
        rel = np.abs(v[:, k] - ref) / np.maximum(ref, 1e-3)
        if k == 0:
            assert rel.max() < 1e-6
        else:
            assert np.percentile(rel, 99) < 0.015, m.name
            assert rel.max() < 0.025, m.name


def test_eval_table_nearest_is_the_containing_cell(medium_table) -> None:
    g, _, table = medium_table
    rng = np.random.default_rng(5)
    th = rng.uniform(0, 1.4, 300)
    td = rng.uniform(0, 1.4, 300)
    pd = rng.uniform(-np.pi, np.pi, 300)
    v = eval_table(table, g, th, td, pd, interpolation="nearest")
    idx = g.nearest_index(th, td, pd)
    np.testing.assert_array_equal(v, np.maximum(table[:, idx], 0).transpose(1, 0, 2))


def test_eval_table_skips_unmeasured_corners_and_renormalises() -> None:
    g = Grid(10, 5, 6)
    rng = np.random.default_rng(6)
    table = rng.uniform(0.5, 1.5, (1, g.size, 3)).astype(np.float32)
    table[0, rng.choice(g.size, g.size // 3, replace=False)] = -1.0
    th = rng.uniform(0, 1.5, 400)
    td = rng.uniform(0, 1.5, 400)
    pd = rng.uniform(0, np.pi, 400)
    got = eval_table(table, g, th, td, pd)[:, 0]
    idx, w = g.trilinear(th, td, pd)
    vals = table[0][idx]  # (n, 8, 3)
    meas = vals >= 0
    wm = w[..., None] * meas
    den = wm.sum(1)
    expect = np.where(den > 0, (wm * np.maximum(vals, 0)).sum(1) / np.maximum(den, 1e-30), 0)
    np.testing.assert_allclose(got, expect, rtol=1e-5, atol=1e-7)
    assert np.any(den == 0) or np.all(got >= 0)
    # all corners unmeasured -> 0
    bad = np.full((1, g.size, 3), -1.0, np.float32)
    assert np.all(eval_table(bad, g, th, td, pd) == 0)


def test_eval_table_gather_paths_agree(medium_table) -> None:
    """Few lookups use fancy indexing, many use the packed copy: same numbers."""
    g, _, table = medium_table
    rng = np.random.default_rng(7)
    th, td, pd = rng.uniform(0, 1.5, (3, 60000))
    big = eval_table(table, g, th, td, pd, materials=[2, 0])
    small = np.concatenate([eval_table(table, g, th[i:i + 10], td[i:i + 10], pd[i:i + 10],
                                       materials=[2, 0]) for i in range(0, 200, 10)])
    np.testing.assert_array_equal(big[:200], small)
    np.testing.assert_array_equal(big[:, 1], eval_table(table, g, th, td, pd)[:, 0])


def test_eval_table_bad_inputs() -> None:
    g = Grid(4, 4, 4)
    with pytest.raises(UvbrdfError, match="grid"):
        eval_table(np.zeros((1, 10, 3)), g, 0.1, 0.1, 0.1)
    with pytest.raises(UvbrdfError, match="interpolation"):
        eval_table(np.zeros((1, g.size, 3)), g, 0.1, 0.1, 0.1, interpolation="cubic")
    with pytest.raises(UvbrdfError, match="out of range"):
        eval_table(np.zeros((1, g.size, 3)), g, 0.1, 0.1, 0.1, materials=[3])


# -- shade / geometry / rendering ----------------------------------------------------------------
def test_shade_lambertian_cosine_and_backfacing_zero() -> None:
    g = Grid(8, 4, 4)
    table = np.full((1, g.size, 3), 0.3 / np.pi, np.float32)
    n = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    l = np.array([[[0.0, 0.6, 0.8], [0.0, 0.0, -1.0], [0.0, 0.6, 0.8]]])
    v = np.array([[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, -0.6, -0.8]]])
    irr = np.full((1, 3, 3), 2.0)
    out, ci, co = shade(table, g, n, np.ones((3, 1)), l, v, irr, return_cosines=True)
    np.testing.assert_allclose(out[0, 0], 2.0 * 0.3 / np.pi * 0.8, rtol=1e-6)
    assert np.all(out[0, 1:] == 0)  # light below the surface; camera below the surface
    np.testing.assert_allclose(ci[0], [0.8, -1.0, 0.8], atol=1e-7)
    np.testing.assert_allclose(co[0], [1.0, 1.0, -0.8], atol=1e-7)


def test_shade_mixes_abundances_linearly(medium_table) -> None:
    g, _, table = medium_table
    rng = np.random.default_rng(8)
    n = normalize(_random_dirs(rng, 50, 0.4))
    l = normalize(_random_dirs(rng, 100, 0.9)).reshape(2, 50, 3)
    v = normalize(_random_dirs(rng, 100, 0.9)).reshape(2, 50, 3)
    irr = rng.uniform(0.5, 2, (2, 50, 3))
    c = rng.uniform(0, 1, (50, 3))
    mixed = shade(table, g, n, c, l, v, irr)
    parts = sum(shade(table[k:k + 1], g, n, c[:, k:k + 1], l, v, irr) for k in range(3))
    np.testing.assert_allclose(mixed, parts, rtol=2e-5, atol=1e-7)
    per_channel = shade(table, g, n, np.repeat(c[..., None], 3, -1), l, v, irr)
    np.testing.assert_allclose(per_channel, mixed, rtol=2e-6, atol=1e-8)


def test_geometry_at_matches_stack_geometry() -> None:
    rng = np.random.default_rng(9)
    yy, xx = np.mgrid[0:4, 0:5] * 2e-3
    pts = np.stack([xx, yy, np.zeros_like(xx)], -1)
    cams = rng.uniform([-0.1, -0.1, 0.2], [0.1, 0.1, 0.4], (3, 3))
    lights = cams + [0.01, 0.0, 0.0]
    axes = normalize(-cams + rng.normal(0, 0.05, (3, 3)))
    e = rng.uniform(0.05, 0.2, (3, 3))
    st = AlignedStack(np.zeros((3, 4, 5, 3)), np.ones((3, 4, 5), bool), pts, cams, lights, e,
                      2e-3, light_axes=axes, falloff_exponent=2.5)
    a = st.geometry()
    b = geometry_at(pts, cams, lights, e, axes, 2.5)
    for f in ("light_dirs", "view_dirs", "light_dist", "view_dist", "irradiance"):
        np.testing.assert_allclose(getattr(a, f), getattr(b, f), rtol=1e-6, err_msg=f)


def test_render_points_and_render_stack_pixels_agree(medium_table) -> None:
    g, _, table = medium_table
    rng = np.random.default_rng(10)
    h, w = 6, 7
    yy, xx = np.mgrid[0:h, 0:w] * 1e-3
    pts = np.stack([xx, yy, np.zeros_like(xx)], -1)
    nrm = normalize(_random_dirs(rng, h * w, 0.3)).reshape(h, w, 3)
    ab = rng.dirichlet(np.ones(3), (h, w))
    cams = rng.uniform([-0.1, -0.1, 0.2], [0.1, 0.1, 0.4], (4, 3))
    lights = cams + [0.01, 0.0, 0.0]
    e = np.full((4, 3), 0.1)
    st = AlignedStack(np.zeros((4, h, w, 3)), np.ones((4, h, w), bool), pts, cams, lights, e,
                      1e-3, falloff_exponent=1.0)
    a = render_stack_pixels(st, table, g, nrm, ab, tile_rows=2)
    b = render_points(table, g, pts, nrm, ab, cams, lights, e, st.light_axes, 1.0, tile_rows=4)
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-9)
    assert a.shape == (4, h, w, 3) and a.dtype == np.float32
    sub = render_stack_pixels(st, table, g, nrm, ab, photos=[1, 3])
    np.testing.assert_array_equal(sub, a[[1, 3]])


def test_render_points_bad_shapes() -> None:
    g = Grid(4, 4, 4)
    with pytest.raises(UvbrdfError, match="points and normals"):
        render_points(np.zeros((1, g.size, 3)), g, np.zeros((3, 3)), np.zeros((3, 3)),
                      np.ones((3, 1)), [[0, 0, 1]], [[0, 0, 1]], [[1, 1, 1]])
    with pytest.raises(UvbrdfError, match="materials"):
        shade(np.zeros((2, g.size, 3)), g, np.array([[0, 0, 1.0]]), np.ones((1, 3)),
              np.array([[[0, 0, 1.0]]]), np.array([[[0, 0, 1.0]]]), np.ones((1, 1, 3)))
