"""TabulatedBRDF: lookups, unmeasured cells, univariate slice, tabulation and resampling."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.brdf.coords import dirs_to_half_diff, half_diff_to_dirs
from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.models import CookTorrance
from uvbrdf.brdf.tabulated import TabulatedBRDF
from uvbrdf.errors import UvbrdfError

HALF_PI = np.pi / 2
CT = CookTorrance(rho_d=(0.05, 0.1, 0.2), F0=0.5, m=0.5, fresnel="schlick")


def _multilinear(th, td, pd):
    """Trilinear in the grid's warped coordinates (u = sqrt(theta_h / (pi/2)), theta_d)."""
    u = np.sqrt(np.clip(th, 0, None) / HALF_PI)
    base = 1.0 + 2.0 * u + 0.5 * td + 0.3 * u * td
    return np.stack([base, 2 * base, base + 1.0], axis=-1) + 0 * pd[..., None]


def _full_table(f, grid):
    """f at every node, no horizon mask."""
    return TabulatedBRDF(grid, f(*grid.angles()))


def _cell_centres(grid, rng, n):
    ih = rng.integers(0, grid.n_theta_h, n)
    jd = rng.integers(0, grid.n_theta_d, n)
    kp = rng.integers(0, grid.n_phi_d, n)
    th = ((ih + 0.5) / grid.n_theta_h) ** 2 * HALF_PI
    td = (jd + 0.5) / grid.n_theta_d * HALF_PI
    pd = (kp + 0.5) / grid.n_phi_d * np.pi
    return grid.flat_index(ih, jd, kp), th, td, pd


def test_constructor_validates_shape_and_dtype():
    g = Grid(3, 2, 2)
    with pytest.raises(UvbrdfError, match=r"\(12, 3\)"):
        TabulatedBRDF(g, np.zeros((11, 3)))
    assert TabulatedBRDF(g, np.zeros((12, 3), int)).values.dtype == np.float64
    assert TabulatedBRDF(g, np.zeros((12, 3), np.float32)).values.dtype == np.float32
    assert TabulatedBRDF((3, 2, 2), np.zeros((12, 3))).grid == g


def test_from_function_marks_below_horizon_and_matches_f():
    g = Grid(12, 10, 16)
    b = TabulatedBRDF.from_function(CT.eval_angles, g)
    above = g.above_horizon()
    np.testing.assert_array_equal(b.measured, above)
    assert (b.values[~above] == -1).all()
    th, td, pd = g.angles()
    np.testing.assert_allclose(b.values[above], CT.eval_angles(th, td, pd)[above], rtol=1e-12)
    # chunking does not change the result; dtype and grey output handled
    b2 = TabulatedBRDF.from_function(CT.eval_angles, g, chunk=77)
    np.testing.assert_array_equal(b.values, b2.values)
    grey = TabulatedBRDF.from_function(lambda a, b_, c: np.cos(a), g, dtype=np.float32)
    assert grey.values.dtype == np.float32
    np.testing.assert_allclose(grey.values[above, 2], np.cos(th[above]), rtol=1e-6)
    with pytest.raises(UvbrdfError, match=r"must return"):
        TabulatedBRDF.from_function(lambda a, b_, c: np.zeros((len(a), 2)), g, name="bad")


def test_nearest_returns_cell_value():
    g = Grid(20, 10, 18)
    rng = np.random.default_rng(0)
    b = TabulatedBRDF(g, rng.uniform(0.1, 1.0, (g.size, 3)))
    k, th, td, pd = _cell_centres(g, rng, 3000)
    np.testing.assert_array_equal(b.eval_angles(th, td, pd), b.values[k])
    # phi_d folding: phi_d and phi_d - pi hit the same cell
    np.testing.assert_array_equal(b.eval_angles(th, td, pd - np.pi), b.values[k])
    # any leading shape
    assert b.eval_angles(th.reshape(30, 100), td.reshape(30, 100), 0.1).shape == (30, 100, 3)


def test_trilinear_exact_for_multilinear_functions():
    g = Grid(16, 12, 8)
    b = _full_table(_multilinear, g)
    rng = np.random.default_rng(1)
    u = rng.uniform(0, (g.n_theta_h - 1) / g.n_theta_h, 4000)  # inside the last node
    th = u**2 * HALF_PI
    td = rng.uniform(0, (g.n_theta_d - 1) / g.n_theta_d * HALF_PI, 4000)
    pd = rng.uniform(-np.pi, 2 * np.pi, 4000)
    np.testing.assert_allclose(b.eval_angles(th, td, pd, "trilinear"),
                               _multilinear(th, td, pd), rtol=1e-12)
    # at the nodes trilinear reproduces the node values
    np.testing.assert_allclose(b.eval_angles(*g.angles(), interpolation="trilinear"),
                               b.values, rtol=1e-12)


def test_trilinear_much_more_accurate_than_nearest_on_smooth_brdf():
    g = Grid(30, 30, 60)
    b = TabulatedBRDF.from_function(CT.eval_angles, g)
    rng = np.random.default_rng(2)
    th, td = rng.uniform(0, 0.7, 5000), rng.uniform(0, 0.7, 5000)
    pd = rng.uniform(0, 2 * np.pi, 5000)
    ref = CT.eval_angles(th, td, pd)
    e_near = np.median(np.abs(b.eval_angles(th, td, pd, "nearest") - ref) / ref)
    e_tri = np.median(np.abs(b.eval_angles(th, td, pd, "trilinear") - ref) / ref)
    assert e_tri < 0.002 and e_near > 0.01
    assert e_tri < 0.1 * e_near


def test_unmeasured_cells():
    g = Grid(10, 8, 8)
    rng = np.random.default_rng(3)
    vals = np.full((g.size, 3), 2.0)
    holes = rng.random(g.size) < 0.3
    vals[holes] = -1.0
    vals[5, 1] = -0.5  # one negative channel makes the whole cell unmeasured
    holes[5] = True
    b = TabulatedBRDF(g, vals)
    np.testing.assert_array_equal(b.measured, ~holes)
    k, th, td, pd = _cell_centres(g, rng, 4000)
    near = b.eval_angles(th, td, pd)
    np.testing.assert_array_equal(near[holes[k]], 0.0)
    np.testing.assert_array_equal(near[~holes[k]], 2.0)
    # trilinear: renormalised over measured neighbours -> exactly 2 wherever one is measured
    tri = b.eval_angles(th, td, pd, "trilinear")
    idx, w = g.trilinear(th, td, pd)
    has = ((w > 0) & ~holes[idx]).any(axis=-1)
    assert has.mean() > 0.9
    np.testing.assert_allclose(tri[has], 2.0, rtol=1e-12)
    np.testing.assert_array_equal(tri[~has], 0.0)
    # resampling keeps the mask: no data -> -1
    r = b.resample(g, "trilinear")
    np.testing.assert_array_equal(r.measured, ~holes)


def test_eval_directions_horizon_and_shapes():
    g = Grid(24, 24, 24)
    b = TabulatedBRDF.from_function(CT.eval_angles, g)
    rng = np.random.default_rng(4)
    th, td = rng.uniform(0, 1.2, 600), rng.uniform(0, 1.2, 600)
    pd, ph = rng.uniform(-np.pi, np.pi, 600), rng.uniform(0, 2 * np.pi, 600)
    wi, wo = half_diff_to_dirs(th, td, pd, ph)
    got = b.eval(wi.reshape(20, 30, 3), wo.reshape(20, 30, 3), "trilinear")
    assert got.shape == (20, 30, 3)
    got = got.reshape(600, 3)
    th2, _, td2, pd2 = dirs_to_half_diff(wi, wo)
    above = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    assert 0.2 < above.mean() < 0.95
    np.testing.assert_allclose(got[above], b.eval_angles(th2, td2, pd2, "trilinear")[above])
    assert (got[~above] == 0).all()
    assert (got[above] > 0).all()
    # float32 tables evaluate in float32
    b32 = b.astype(np.float32)
    assert b32.eval(wi, wo).dtype == np.float32
    np.testing.assert_allclose(b32.eval(wi, wo), b.eval(wi, wo), rtol=1e-6)


def test_univariate_slice():
    g = Grid(40, 10, 10)
    b = TabulatedBRDF.from_function(CT.eval_angles, g)
    nodes = b.univariate()
    th_n = g.theta_h_nodes()
    np.testing.assert_allclose(nodes, CT.eval_angles(th_n, 0 * th_n, 0 * th_n), rtol=1e-12)
    np.testing.assert_allclose(b.univariate(th_n[:-1]), nodes[:-1], rtol=1e-12)
    # collocated directions (wi == wo) at bin centres read the slice with nearest lookup
    th_c = ((np.arange(39) + 0.5) / 40) ** 2 * HALF_PI
    w = np.stack([np.sin(th_c), 0 * th_c, np.cos(th_c)], axis=-1)
    np.testing.assert_array_equal(b.eval(w, w), nodes[:39])
    np.testing.assert_array_equal(b.univariate(th_c, "nearest"), nodes[:39])
    # interpolated slice is close to the model between nodes
    mid = b.univariate(th_c)
    ref = CT.eval_angles(th_c, 0 * th_c, 0 * th_c)
    rel = np.abs(mid - ref) / ref
    assert rel.max() < 0.05 and np.median(rel) < 0.005


def test_box_resample_averages_nested_cells():
    src = Grid(8, 8, 16)
    rng = np.random.default_rng(5)
    vals = rng.uniform(0, 1, (src.size, 3))
    b = TabulatedBRDF(src, vals)
    r = b.resample(Grid(4, 4, 8), "box")
    expect = vals.reshape(4, 2, 4, 2, 8, 2, 3).mean(axis=(1, 3, 5)).reshape(-1, 3)
    np.testing.assert_allclose(r.values, expect, rtol=1e-12)
    # unmeasured source cells are left out; a target with none measured is -1
    vals2 = vals.copy()
    vals2[src.flat_index(0, 0, 0)] = -1
    block = src.flat_index(*np.meshgrid([2, 3], [0, 1], [0, 1], indexing="ij"))
    vals2[block.ravel()] = -1
    r2 = TabulatedBRDF(src, vals2).resample(Grid(4, 4, 8), "box")
    cell = [src.flat_index(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)][1:]
    np.testing.assert_allclose(r2.values[0], vals[cell].mean(axis=0), rtol=1e-12)
    assert (r2.values[Grid(4, 4, 8).flat_index(1, 0, 0)] == -1).all()
    # non-integer ratios still cover every target cell
    r3 = b.resample(Grid(5, 3, 7), "box")
    assert r3.measured.all() and r3.values.min() >= 0 and r3.values.max() <= 1
    np.testing.assert_allclose(r3.values.mean(), vals.mean(), atol=0.05)
    with pytest.raises(UvbrdfError, match="finer"):
        b.resample(Grid(8, 8, 32), "box")
    with pytest.raises(UvbrdfError, match="method"):
        b.resample(src, "cubic")


def test_resample_round_trips():
    coarse = Grid(10, 8, 12)
    fine = Grid(20, 16, 24)  # every coarse node is a fine node
    b = _full_table(lambda th, td, pd: CT.eval_angles(th, td, pd) + 1.0, coarse)
    up = b.resample(fine, "trilinear")
    back = up.resample(coarse, "trilinear")
    np.testing.assert_allclose(back.values, b.values, rtol=1e-12)
    # up-sampling a multilinear table is exact
    m = _full_table(_multilinear, coarse).resample(Grid(19, 15, 12), "trilinear")
    ref = _full_table(_multilinear, Grid(19, 15, 12))
    th, td, _ = Grid(19, 15, 12).angles()
    inside = (th <= coarse.theta_h_nodes()[-1]) & (td <= coarse.theta_d_nodes()[-1])
    np.testing.assert_allclose(m.values[inside], ref.values[inside], rtol=1e-12)
    # nearest to the same grid is the identity; box from a fine to a coarse grid of a smooth
    # function stays close to the function
    np.testing.assert_array_equal(b.resample(coarse, "nearest").values, b.values)
    f = _full_table(_multilinear, fine).resample(coarse, "box")
    assert np.max(np.abs(f.values - _full_table(_multilinear, coarse).values)) < 0.5
