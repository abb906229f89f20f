"""Sec. 4 end to end on small simulated captures: exact recovery, render, I/O, CLI, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.models import GGX, CookTorrance, Lambert
from uvbrdf.capture.simulator.scene import make_scene
from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
from uvbrdf.capture.stack import AlignedStack, crop_stack, photo_subset
from uvbrdf.common.metrics import angular_error, relative_rmse
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.dictionary import Library
from uvbrdf.library.synthetic import TRAITS
from uvbrdf.svbrdf.baseline import fit_baseline
from uvbrdf.svbrdf.evaluation import heldout_photo_error
from uvbrdf.svbrdf.options import ReconstructOptions
from uvbrdf.svbrdf.pipeline import reconstruct
from uvbrdf.svbrdf.result import Reconstruction


def small_library() -> Library:
    """Eight analytic materials on a small grid (fast to build, distinct lobes and colours)."""
    g = Grid(45, 10, 8)
    th, td, pd = g.angles()
    mats = {
        "red-matte": Lambert(albedo=(0.6, 0.15, 0.1)),
        "grey-matte": Lambert(albedo=(0.4, 0.4, 0.4)),
        "blue-satin": CookTorrance(rho_d=(0.05, 0.1, 0.4), F0=0.08, m=0.3),
        "white-gloss": CookTorrance(rho_d=(0.5, 0.5, 0.45), F0=0.05, m=0.12),
        "gold-metal": GGX(rho_d=0.0, F0=(0.9, 0.6, 0.2), alpha=0.15),
        "steel-metal": GGX(rho_d=0.01, F0=(0.55, 0.55, 0.55), alpha=0.25),
        "green-plastic": CookTorrance(rho_d=(0.1, 0.4, 0.1), F0=0.04, m=0.2),
        "black-gloss": CookTorrance(rho_d=0.02, F0=0.05, m=0.08),
    }
    above = g.above_horizon()
    table = np.stack([np.where(above[:, None], m.eval_angles(th, td, pd), -1.0)
                      for m in mats.values()]).astype(np.float32)
    return Library(list(mats), table, g, [TRAITS[i % len(TRAITS)] for i in range(len(mats))])


@pytest.fixture(scope="module")
def lib() -> Library:
    return small_library()


@pytest.fixture(scope="module")
def noiseless(lib: Library):
    scene = make_scene("default", lib, size_mm=24, resolution=20, seed=3,
                       materials=["red-matte", "blue-satin", "white-gloss", "gold-metal"],
                       relief=0.6)
    return simulate_rectified_stack(lib, scene, n_photos=60, noise=0.0, seed=3)


FAST = dict(regularization=0.0, exemplar_pixels=256)


def test_exact_recovery_noiseless(lib: Library, noiseless) -> None:
    stack, gt = noiseless
    res = reconstruct(stack, lib, k=4, **FAST)
    assert set(res.exemplar_names) == set(gt.material_names)
    err = np.degrees(angular_error(res.normals, gt.normals))
    # the stack's geometry is the plane z = 0 while the pixels were rendered on the relief,
    # so a few hundredths of a degree remain (measured 0.018 / 0.054 deg; without the final
    # Levenberg-Marquardt refinement 0.054 / 0.118)
    assert err.mean() < 0.04, err.mean()
    assert np.percentile(err, 95) < 0.1
    assert res.meta["in_sample_error"] < 0.005
    # per-pixel BRDF on demand equals D_hat c at the univariate slice
    r, c = 5, 7
    brdf = res.brdf_at(r, c)
    th = np.linspace(0.05, 0.6, 5)
    from uvbrdf.capture.shading import eval_table

    direct = np.einsum("tkc,kc->tc", eval_table(res.exemplar_table, res.grid, th, 0.0, 0.0),
                       res.abundances[r, c])
    assert np.allclose(brdf.univariate(th), direct, rtol=1e-4, atol=1e-6)
    # re-rendering a capture photo reproduces it
    assert relative_rmse(res.render_photo(0), stack.intensities[0], stack.valid[0]) < 0.03


def test_exemplar_selection_in_and_out_of_dictionary(lib: Library, noiseless) -> None:
    stack, gt = noiseless
    res = reconstruct(stack, lib, k=6, max_iter=4, **FAST)
    assert set(gt.material_names) <= set(res.exemplar_names)
    # without the true materials the method still explains the photos reasonably
    out = lib.without(list(gt.material_names))
    res2 = reconstruct(stack, out, k=4, max_iter=6, **FAST)
    assert not set(res2.exemplar_names) & set(gt.material_names)
    assert res2.meta["in_sample_error"] < 0.35
    assert np.isfinite(res2.normals).all()


def test_save_load_render_and_maps(lib: Library, noiseless, tmp_path) -> None:
    stack, _ = noiseless
    res = reconstruct(crop_stack(stack, slice(0, 8), slice(0, 10)), lib, k=3, max_iter=3, **FAST)
    p = res.save(tmp_path / "r")
    back = Reconstruction.load(p)
    assert back.exemplar_names == res.exemplar_names
    assert np.array_equal(back.normals, res.normals)
    assert np.array_equal(back.abundances, res.abundances)
    img = back.render([0.0, 0.0, 0.3], [0.05, 0.0, 0.3], light_intensity=0.1)
    assert img.shape == (8, 10, 3) and img.dtype == np.float32 and np.all(img >= 0)
    assert np.allclose(img, res.render([0.0, 0.0, 0.3], [0.05, 0.0, 0.3], 0.1))
    maps = back.save_maps(tmp_path / "maps")
    assert (tmp_path / "maps" / "normals.png").is_file() and len(maps) == 3 + 4
    assert back.coverage.sum(axis=-1).max() <= stack.n_photos
    assert np.all(np.isfinite(back.normal_uncertainty))
    with pytest.raises(UvbrdfError):
        back.brdf_at(8, 0)
    with pytest.raises(UvbrdfError):
        Reconstruction.load(tmp_path / "missing.npz")


def test_uncalibrated_flash_scale(lib: Library, noiseless) -> None:
    stack, gt = noiseless
    s = crop_stack(stack, slice(0, 10), slice(0, 10))
    scaled = AlignedStack(s.intensities, s.valid, s.world_points, s.camera_positions,
                          s.light_positions, s.light_intensities * [[2.0, 1.5, 3.0]],
                          s.pixel_size, s.light_axes, s.falloff_exponent,
                          {"radiometrically_calibrated": False})
    res = reconstruct(scaled, lib, k=4, max_iter=4, **FAST)
    assert res.meta["calibrated"] is False
    # abundances of a one-material-per-pixel scene sum to ~1 after the scale is divided out
    assert np.allclose(np.median(res.abundances.sum(axis=2).reshape(-1, 3), axis=0), 1, atol=0.1)
    # the stored light intensities carry the scale: re-rendering photo 0 still matches
    assert relative_rmse(res.render_photo(0), s.intensities[0], s.valid[0]) < 0.05


def test_heldout_and_cv_beat_baseline(lib: Library) -> None:
    scene = make_scene("default", lib, size_mm=24, resolution=16, seed=5,
                       materials=["grey-matte", "green-plastic", "white-gloss", "steel-metal"],
                       relief=0.6)
    stack, _ = simulate_rectified_stack(lib, scene, n_photos=14, noise=0.01, seed=5)
    held = np.arange(9, 14)
    out = heldout_photo_error(stack, lib, held, k=5, exemplar_pixels=256, cv_crop=12,
                              cv_models=((5, 0.0), (2, 1.0)))
    res = out["result"]
    assert res.meta["cv"]["folds"] == 9 and res.meta["cv"]["chosen"] in ([5, 0.0], [2, 1.0])
    base = fit_baseline(photo_subset(stack, np.arange(9)))
    pred = np.stack([base.render(stack.camera_positions[q], stack.light_positions[q],
                                 stack.light_intensities[q], stack.light_axes[q],
                                 stack.falloff_exponent) for q in held])
    base_err = relative_rmse(pred, stack.intensities[held], stack.valid[held])
    assert out["heldout_error"] < base_err
    assert out["train_error"] <= out["heldout_error"] + 0.05


def test_nan_and_masked_pixels_are_tolerated(lib: Library, noiseless) -> None:
    stack, _ = noiseless
    s = crop_stack(stack, slice(0, 8), slice(0, 8))
    inten = s.intensities.copy()
    inten[:, 0, 0] = np.nan                  # one pixel NaN in every photo
    valid = s.valid.copy()
    valid[:, 1, :] = False                   # one row masked in every photo
    bad = AlignedStack(inten, valid, s.world_points, s.camera_positions, s.light_positions,
                       s.light_intensities, s.pixel_size, s.light_axes, s.falloff_exponent)
    res = reconstruct(bad, lib, k=3, max_iter=3, **FAST)
    assert np.isfinite(res.normals).all()
    assert np.isnan(res.residual[0, 0]) and np.isnan(res.residual[1]).all()
    assert np.allclose(res.normals[1], [0, 0, 1]) and np.all(res.abundances[1] == 0)
    assert res.valid_count[0, 0] == 0 and res.valid_count[2, 2] == s.n_photos


def test_bad_input(lib: Library, noiseless) -> None:
    stack, _ = noiseless
    s = crop_stack(stack, slice(0, 4), slice(0, 4))
    masked = AlignedStack(s.intensities, np.zeros_like(s.valid), s.world_points,
                          s.camera_positions, s.light_positions, s.light_intensities,
                          s.pixel_size, s.light_axes)
    with pytest.raises(UvbrdfError, match="masked"):
        reconstruct(masked, lib)
    with pytest.raises(UvbrdfError, match="no photos"):
        AlignedStack(np.zeros((0, 4, 4, 3)), np.zeros((0, 4, 4), bool), s.world_points,
                     np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), 1e-3)
    with pytest.raises(UvbrdfError, match="shape"):
        AlignedStack(s.intensities, s.valid[:, :3], s.world_points, s.camera_positions,
                     s.light_positions, s.light_intensities, s.pixel_size)
    wrong = Library(lib.names[:2], lib.table[:2], lib.grid, lib.traits[:2])
    wrong.table = lib.table[:2, :100]
    with pytest.raises(UvbrdfError, match="library"):
        reconstruct(s, wrong)
    with pytest.raises(UvbrdfError, match="unknown option"):
        reconstruct(s, lib, not_an_option=1)
    with pytest.raises(UvbrdfError, match="regularization"):
        reconstruct(s, lib, regularization=-1)
    with pytest.raises(UvbrdfError):
        reconstruct(s, lib, options=ReconstructOptions(k=0))
    with pytest.raises(UvbrdfError, match="refine_iterations"):
        reconstruct(s, lib, refine_iterations=-1)
    with pytest.raises(UvbrdfError, match="refine_tolerance"):
        reconstruct(s, lib, refine_tolerance=float("nan"))
    with pytest.raises(UvbrdfError, match="expected an AlignedStack"):
        reconstruct("stack.npz", lib)


def test_cli_reconstruct(tmp_path, noiseless, monkeypatch, capsys) -> None:
    from uvbrdf.cli.main import main

    stack, _ = noiseless
    p = crop_stack(stack, slice(0, 6), slice(0, 6)).save(tmp_path / "stack.npz")
    monkeypatch.setenv("UVBRDF_CACHE_DIR", str(tmp_path / "cache"))
    import uvbrdf.library.core as L

    monkeypatch.setattr(L, "load_library", lambda *a, **k: small_library())
    rc = main(["reconstruct", str(p), "--out", str(tmp_path / "out"), "-k", "3",
               "--regularization", "0", "--no-progress"])
    assert rc == 0
    res = Reconstruction.load(tmp_path / "out")
    assert res.shape == (6, 6) and (tmp_path / "out" / "summary.json").is_file()
    assert "wrote" in capsys.readouterr().out
    assert main(["reconstruct", str(tmp_path / "nope.npz"), "--out", str(tmp_path / "o2")]) == 2
    assert main(["reconstruct", str(p), "--out", str(tmp_path / "o3"), "--regularization",
                 "x"]) == 2


def test_pixelwise_schedule_and_start(lib: Library, noiseless) -> None:
    """Every pixel walks the whole schedule (active fraction reaches 0); the brightness-peak
    start is closer to the truth than flat, and the search from it ends better than from flat."""
    from uvbrdf.capture.stack import capture_theta_d_max
    from uvbrdf.svbrdf.search import slice_bank
    from uvbrdf.svbrdf.solver import _start_normals, search_tiles, solve

    stack, gt = noiseless
    rows = [lib.names.index(n) for n in gt.material_names]
    bank = slice_bank(lib.table[rows], lib.grid, capture_theta_d_max(stack))
    n_gt = gt.normals.reshape(-1, 3)
    flat_err = np.degrees(angular_error(np.array([0.0, 0.0, 1.0]), n_gt))
    start = _start_normals(n_gt.shape[0], *search_tiles(stack, stack.valid, ReconstructOptions()))
    start_err = np.degrees(angular_error(start, n_gt))
    assert start_err.mean() < 0.6 * flat_err.mean(), (start_err.mean(), flat_err.mean())
    opts = ReconstructOptions(regularization=0.0, restarts=0)
    st = solve(stack, bank, stack.valid, opts, 0.0)
    hist = [h for h in st.history if "active" in h]
    assert hist[0]["active"] == 1.0 and hist[-1]["active"] > 0
    assert len(hist) < opts.max_iter                    # converged before the cap
    assert hist[-1]["mean_level"] == len(opts.schedule) - 1
    err = np.degrees(angular_error(st.normals, n_gt))
    flat = solve(stack, bank, stack.valid, ReconstructOptions(regularization=0.0, restarts=0,
                                                               start="flat"), 0.0)
    err_flat = np.degrees(angular_error(flat.normals, n_gt))
    assert err.mean() < 0.3 and err.mean() <= err_flat.mean() + 0.05, (err.mean(),
                                                                        err_flat.mean())
    # restarts never make a pixel's cost worse
    st_r = solve(stack, bank, stack.valid, ReconstructOptions(regularization=0.0, restarts=3,
                                                               restart_factor=1.0), 0.0)
    assert np.nanmean(st_r.cost) <= np.nanmean(st.cost) * 1.0001
    with pytest.raises(UvbrdfError, match="start"):
        reconstruct(stack, lib, start="tilted")


def test_search_by_tile_equals_search_by_iteration(lib: Library, noiseless) -> None:
    """Walking each tile through all its iterations (the default when the pixels are
    independent problems) gives the same normals, abundances and costs, byte for byte, as
    iterating over all tiles, and computes each tile's data once per search, not once per
    iteration."""
    from dataclasses import replace as dc_replace

    from uvbrdf.capture.stack import capture_theta_d_max
    from uvbrdf.svbrdf.search import slice_bank
    from uvbrdf.svbrdf.solver import (
        SearchState,
        _fit_tiles,
        _pattern_search,
        _start_normals,
        row_tiles,
        tile_data,
    )

    stack, gt = noiseless
    rows = [lib.names.index(n) for n in gt.material_names]
    bank = slice_bank(lib.table[rows], lib.grid, capture_theta_d_max(stack))
    opts = ReconstructOptions(regularization=0.0)
    tiles = row_tiles(stack, 3, 20_000)                     # a few rows per tile
    assert len(tiles) >= 4
    calls: list[int] = []

    def get(ti: int):
        calls.append(ti)
        return tile_data(stack, tiles[ti], stack.valid)

    n0 = _start_normals(stack.shape[0] * stack.shape[1], tiles, get)
    c0, cost0 = _fit_tiles(bank, tiles, get, n0, None, opts.channels)
    ends = {}
    for by_tile in (False, True):
        st = SearchState(n0.copy(), c0.copy(), cost0.copy())
        lev = np.zeros(n0.shape[0], np.int16)
        calls.clear()
        _pattern_search(stack.shape, opts, st, lev, bank, tiles, get, None, bank.energy_weights(),
                        (0.0, 0.0, 0.0), by_tile=by_tile)
        ends[by_tile] = (st, len(calls), [h["active"] for h in st.history])
    (a, calls_it, act_it), (b, calls_tile, act_tile) = ends[False], ends[True]
    assert a.normals.tobytes() == b.normals.tobytes()
    assert a.c.tobytes() == b.c.tobytes() and a.cost.tobytes() == b.cost.tobytes()
    assert act_it == act_tile                  # the same history of active pixels
    assert calls_tile == len(tiles) < calls_it
    with pytest.raises(ValueError, match="independent"):
        _pattern_search(stack.shape, dc_replace(opts, full_refit_levels=2), a, lev, bank, tiles,
                        get, None, bank.energy_weights(), (0.0, 0.0, 0.0), by_tile=True)


def test_restarts_in_chunks_of_hard_pixels_are_the_same(lib: Library, noiseless,
                                                        monkeypatch) -> None:
    """The restarts hold the data of a bounded number of hard pixels at a time; the result
    does not depend on that number."""
    from uvbrdf.svbrdf import solver

    stack, _ = noiseless
    opts = dict(k=3, restart_factor=1.0, **FAST)
    whole = reconstruct(stack, lib, **opts)
    monkeypatch.setattr(solver, "_RESTART_CHUNK", 7)
    chunked = reconstruct(stack, lib, **opts)
    restarted = [h["restarted"] for h in chunked.meta["history"] if "restarted" in h]
    assert restarted and max(restarted) > 7                  # several chunks were used
    assert whole.normals.tobytes() == chunked.normals.tobytes()
    assert whole.abundances.tobytes() == chunked.abundances.tobytes()


def test_in_sample_error_all_by_tile_equals_full_prediction(lib: Library, noiseless) -> None:
    """The all-pixel in-sample error summed tile by tile is the relative RMSE of the full-size
    prediction against every finite observation (clipped and masked ones included)."""
    from uvbrdf.capture.stack import capture_theta_d_max
    from uvbrdf.common.metrics import relative_rmse
    from uvbrdf.svbrdf.search import slice_bank
    from uvbrdf.svbrdf.solver import in_sample_sums, predict_intensities, search_tiles

    stack, _ = noiseless
    inten = stack.intensities.copy()
    inten[3, 2, 5] = np.nan                                 # one non-finite observation
    valid = stack.valid.copy()
    valid[:, :4] = False                                    # masked rows still count
    s = AlignedStack(inten, valid, meta=stack.meta, capture_geometry=stack.capture_geometry)
    r = reconstruct(s, lib, k=3, tile_elements=20_000, **FAST)
    n = r.normals.reshape(-1, 3).astype(np.float32)
    rows = [lib.names.index(x) for x in r.exemplar_names]
    bank = slice_bank(lib.table[rows], lib.grid, capture_theta_d_max(s))
    c = np.ascontiguousarray(r.abundances.reshape(n.shape[0], -1, 3) *
                             np.asarray(r.meta["flash_scale"], np.float32), np.float32)
    source = search_tiles(s, s.valid, ReconstructOptions(tile_elements=20_000))
    assert len(source[0]) >= 3
    seen = np.all(np.isfinite(inten), axis=-1)
    full = relative_rmse(predict_intensities(s, bank, n, c, source[0]), inten, seen)
    sums = np.sum([in_sample_sums(s, bank, source[1](ti), n, c)
                   for ti in range(len(source[0]))], axis=0)
    assert np.sqrt(sums[0] / sums[1]) == pytest.approx(full, rel=1e-6)
    assert r.meta["in_sample_error_all"] == pytest.approx(full, rel=1e-4)


def test_unseen_rise_measures_the_lobe_beyond_the_observed_half_angles() -> None:
    """A Lambertian exemplar does not rise towards theta_h = 0, a sharp Cook-Torrance lobe
    rises the more the further from its peak the pixel's closest photo was."""
    from test_normal_search import _toy_bank

    from uvbrdf.svbrdf.search import slice_bank
    from uvbrdf.svbrdf.solver import Tile, _unseen_rise

    g, table = _toy_bank()                        # Lambert, sharp CT (m 0.2), broad CT (m 0.4)
    bank = slice_bank(table, g, np.radians(2.0))
    th = np.radians([[1.0, 8.0], [10.0, 20.0]])   # two pixels, two photos each
    half = np.stack([np.sin(th), np.zeros_like(th), np.cos(th)], -1).astype(np.float32)
    ones = np.ones((2, 2), np.float32)
    t = Tile(slice(0, 1), slice(0, 2), half, half, half, 0 * ones, np.ones((2, 2, 3), np.float32),
              np.zeros(2, np.float32), np.ones((2, 2, 3), np.float32), ones, np.ones(2))
    rise = _unseen_rise(bank, t, np.tile(np.array([0, 0, 1], np.float32), (2, 1)))
    assert rise.shape == (2, 3)
    assert np.allclose(rise[:, 0], 1.0, atol=0.02)             # Lambert: flat
    assert np.all(rise[:, 1] > rise[:, 2])                     # the sharper lobe rises more
    assert rise[1, 1] > rise[0, 1] > 1.0                       # and more when seen further off


def test_progress_bar_reaches_its_end_and_changes_nothing(lib: Library, noiseless,
                                                          capsys: pytest.CaptureFixture) -> None:
    """With ``progress=True`` the bar walks through every stage (the last one: polish,
    refinement and maps, tile by tile) and ends full; the result is the same, byte for byte."""
    stack, _ = noiseless
    quiet = reconstruct(stack, lib, k=3, tile_elements=20_000, **FAST)
    shown = reconstruct(stack, lib, k=3, tile_elements=20_000, progress=True, **FAST)
    err = capsys.readouterr().err
    assert "polish, refinement, maps" in err
    assert "100%" in err.replace("\r", "\n").strip().splitlines()[-1]     # the last refresh
    assert shown.normals.tobytes() == quiet.normals.tobytes()
    assert shown.abundances.tobytes() == quiet.abundances.tobytes()
