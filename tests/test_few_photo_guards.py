"""The few-photo model's guards, refinements and regularised maps (tiny sizes, 9 photos)."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
from uvbrdf.capture.stack import AlignedStack, photo_subset
from uvbrdf.common.metrics import heldout_scaled_error
from uvbrdf.svbrdf.baseline import fit_baseline
from uvbrdf.svbrdf.few_photo import fit_few_photo, fit_level
from uvbrdf.svbrdf.few_photo_data import photo_data
from uvbrdf.svbrdf.few_photo_levels import (
    LEVELS,
    M_GRID,
    FitOptions,
    fit_levels,
    fit_lobes,
    observed_pixels,
)
from uvbrdf.svbrdf.few_photo_refine import (
    Refinement,
    camera_frames,
    choose_refinements,
    estimate_flash_offset,
    estimate_gains,
)
from uvbrdf.svbrdf.selection import choose_nested, significant_gain


def _stack(st: AlignedStack, intensities: np.ndarray, valid: np.ndarray | None = None,
           lights: np.ndarray | None = None) -> AlignedStack:
    return AlignedStack(intensities, st.valid if valid is None else valid, st.world_points,
                        st.camera_positions,
                        st.light_positions if lights is None else lights,
                        st.light_intensities, st.pixel_size, st.light_axes,
                        st.falloff_exponent, dict(st.meta))


def test_a_pixel_seen_once_takes_its_segments_values_and_albedo_is_bounded() -> None:
    st, _ = fewphoto_scene("tile", resolution=20, seed=0)
    inten, valid = st.intensities.copy(), st.valid.copy()
    valid[:, :4, :4] = False
    valid[2, :4, :4] = True                       # seen validly by one photo only ...
    inten[2, :4, :4] *= 1e6                       # ... with an absurd value
    s = _stack(st, inten, valid)
    for level in ("baseline", "segments", "normals", "full"):
        m = fit_level(s, level)
        assert m.under_observed is not None and m.under_observed[:4, :4].all()
        ok = ~m.under_observed
        assert m.albedo.max() < 10 * np.quantile(m.albedo[ok], 0.99), level
        if level == "baseline":      # keeps its own albedo, bounded (as fit_baseline, capped)
            assert np.all(m.albedo[:4, :4] > np.quantile(m.albedo[ok], 0.99))
            continue
        lab = m.labels[:4, :4]
        for j in np.unique(lab):
            seg = ok & (m.labels == j)
            lo, hi = m.albedo[seg].min(0), m.albedo[seg].max(0)
            a = m.albedo[:4, :4][lab == j]
            assert np.all(a >= lo - 1e-6) and np.all(a <= hi + 1e-6), level
        assert m.albedo.max() < 10 * np.quantile(m.albedo[ok], 0.99), level
        assert m.ks.max() < 100 * np.quantile(m.albedo[ok], 0.99), level


def test_fits_bound_albedo_and_strength_by_the_capture_scale() -> None:
    st, _ = fewphoto_scene("tile", resolution=16, seed=0)
    d = photo_data(st)
    fits, bounds = fit_levels(d, 3, FitOptions())
    assert np.isfinite(bounds.albedo) and np.isfinite(bounds.ks)
    for f in fits:
        assert f.a.max() <= bounds.albedo + 1e-9 and f.ks.max() <= bounds.ks + 1e-9


def test_a_level_no_better_than_predicting_zero_is_never_chosen() -> None:
    base = [0.50, 0.55, 5.0, 0.45, 0.52, 0.48]          # one broken fold: a large mean
    nothing = [0.99, 1.0, 0.998, 1.0, 0.999, 1.0]        # "wins" by predicting ~zero
    idx, ok = choose_nested(np.array([base, nothing]))
    assert idx == 0 and not ok[1]
    good = [0.40, 0.44, 0.42, 0.36, 0.41, 0.39]
    idx, ok = choose_nested(np.array([base[:2] + [0.5] + base[3:], good, nothing]))
    assert idx == 1 and ok[1] and not ok[2]
    # a gain that is not significant across folds is not taken
    assert not significant_gain([0.5, 0.4, 0.6, 0.5], [0.3, 0.6, 0.5, 0.5])


def test_meta_matches_the_maps(tmp_path) -> None:  # noqa: ANN001
    st, _ = fewphoto_scene("card", realism="real", resolution=24, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m = fit_few_photo(st, cv_pixels=24, refine_pixels=12)
    meta = m.meta
    for r in meta["regions"]:
        sel = m.labels == r["region"]
        assert np.all(m.level[sel] == LEVELS.index(r["level"]))
        assert r["share"] == pytest.approx(float(sel.mean()))
    for lv, share in meta["level_share"].items():
        assert share == pytest.approx(float(np.mean(m.level == LEVELS.index(lv))))
    assert meta["level_share"][meta["chosen"]] == max(meta["level_share"].values())
    assert meta["fell_back"] == bool(np.all(m.level == 0))
    # every pixel holds its level's parameters: baseline pixels have flat normals and one lobe
    base = m.level == 0
    if base.any():
        np.testing.assert_allclose(m.normals[base], np.tile([0.0, 0.0, 1.0], (base.sum(), 1)),
                                   atol=1e-6)
        assert np.unique(m.roughness[base]).size == 1 and np.all(m.lobe_shape[base] == 0)
    seg = m.level == 1
    for j in np.unique(m.labels[seg]):
        assert np.unique(m.roughness[seg & (m.labels == j)]).size == 1
    assert set(meta["refinement"]["used"]) <= {"falloff", "flash_offset", "exposure", "pose"}


def test_a_large_under_observed_share_is_warned_about_with_where() -> None:
    st, _ = fewphoto_scene("lid", resolution=16, seed=0)
    valid = st.valid.copy()
    valid[:, :, :5] = False
    valid[0, :, :5] = True
    with pytest.warns(UserWarning, match=r"fewer than 2 photos \(rows 0-16, columns 0-5"):
        fit_few_photo(_stack(st, st.intensities, valid), cv_pixels=16, refinements=(),
                      levels=("baseline", "segments"))


def _model_photos(st: AlignedStack, lights: np.ndarray, noise: float = 0.01,
                  gains: np.ndarray | None = None) -> AlignedStack:
    """Photos of a level-1 fit of ``st`` rendered at ``lights`` (known truth), noisy."""
    m = fit_level(st, "segments")
    imgs = np.stack([m.render(st.camera_positions[q], lights[q], 1.0, st.light_axes[q])
                     for q in range(st.n_photos)])
    if gains is not None:
        imgs = imgs * gains[:, None, None, None].astype(np.float32)
    rng = np.random.default_rng(1)
    imgs = imgs * (1 + noise * rng.standard_normal(imgs.shape)).astype(np.float32)
    return _stack(st, imgs, np.ones_like(st.valid))


def _ref_fit(d, labels=None):  # noqa: ANN001, ANN202
    """The model's reference fit for the refinements: one GGX lobe per segment."""
    flat = np.tile([0.0, 0.0, 1.0], (d.y.shape[1], 1))
    lab = np.zeros(d.y.shape[1], np.int64) if labels is None else labels
    fit0 = fit_lobes(d, flat, lab, int(lab.max()) + 1, FitOptions(clip_iterations=0),
                     fit_levels(d, 0, FitOptions())[1], observed_pixels(d), (1,),
                     grid=M_GRID[::3])
    return fit0.predict


def test_flash_offset_is_recovered_and_kept_only_when_present() -> None:
    st, _ = fewphoto_scene("tile", resolution=16, seed=0, flash_offset_m=0.0)
    ex, ey = camera_frames(st.camera_positions, st.light_axes)
    true = np.array([0.009, -0.006])
    lights = st.camera_positions + true[0] * ex + true[1] * ey
    s = _model_photos(_stack(st, st.intensities, lights=st.camera_positions), lights)
    s0 = _stack(s, s.intensities, lights=st.camera_positions)       # records light = camera
    d = photo_data(s0)
    r = estimate_flash_offset(d, Refinement(), _ref_fit)
    assert np.linalg.norm(r.flash_offset - true) < 0.003, r.flash_offset

    def err(pred, test):  # noqa: ANN001, ANN202
        return heldout_scaled_error(pred, test.y, test.w > 0, test.clip)[0]

    kept, table = choose_refinements(d, _ref_fit, err, ("flash_offset",))
    assert kept.used == ("flash_offset",) and table["flash_offset"]["gain"] > 0
    # photos with the flash where it was recorded: no offset is kept
    s_known = _model_photos(_stack(st, st.intensities, lights=st.camera_positions),
                            st.camera_positions)
    kept, table = choose_refinements(photo_data(s_known), _ref_fit, err, ("flash_offset",))
    assert kept.used == () and not table["flash_offset"]["kept"]


def test_exposure_gains_are_recovered_and_not_kept_without_jitter() -> None:
    st, _ = fewphoto_scene("card", resolution=16, seed=0)
    true = np.exp(0.15 * np.random.default_rng(3).standard_normal(st.n_photos))
    true /= np.exp(np.mean(np.log(true)))
    s = _model_photos(st, st.light_positions, gains=true)
    lab = fit_level(st, "segments").labels.ravel().astype(np.int64)

    def ref(d):  # noqa: ANN001, ANN202
        return _ref_fit(d, lab)

    r = estimate_gains(photo_data(s), Refinement(), ref)
    assert r.gains is not None
    np.testing.assert_allclose(r.gains, true, rtol=0.02)

    def err(pred, test):  # noqa: ANN001, ANN202
        return heldout_scaled_error(pred, test.y, test.w > 0, test.clip)[0]

    plain = _model_photos(st, st.light_positions)
    kept, _ = choose_refinements(photo_data(plain), ref, err, ("exposure",))
    assert kept.used == ()


def test_regularised_maps_are_smoother_and_fit_as_well() -> None:
    st, _ = fewphoto_scene("card", resolution=24, seed=0)
    d = photo_data(st)
    smooth, _ = fit_levels(d, 3, FitOptions())
    rough, _ = fit_levels(d, 3, FitOptions(map_smoothness=0.0, normal_smoothness=0.0))

    def tv(x: np.ndarray) -> float:
        g = x.reshape(24, 24, -1)
        return float(np.abs(np.diff(g, axis=0)).mean() + np.abs(np.diff(g, axis=1)).mean())

    f_s, f_r = smooth[3], rough[3]
    assert tv(np.log(f_s.m)) < tv(np.log(f_r.m))
    assert tv(f_s.a) < tv(f_r.a)
    assert tv(smooth[2].n) < tv(rough[2].n)

    def sse(f) -> float:  # noqa: ANN001
        p = f.predict(d)
        return float(np.sum(d.w[..., None] * (p - d.y) ** 2))

    assert sse(f_s) < 1.3 * sse(f_r)


def test_never_worse_than_the_baseline_on_a_small_realistic_scene() -> None:
    st, _ = fewphoto_scene("lid", realism="real", resolution=24, seed=0)
    clipped = ~st.valid & np.any(st.intensities >= 0.98, -1)
    eb, em = [], []
    for hq in (0, 4, 8):
        sub = photo_subset(st, np.setdiff1d(np.arange(st.n_photos), [hq]))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = fit_few_photo(sub, cv_pixels=24, refine_pixels=12)
        b = fit_baseline(sub)
        args = (st.intensities[hq], st.valid[hq], clipped[hq])
        eb.append(heldout_scaled_error(b.render(st.camera_positions[hq],
                                                st.light_positions[hq]), *args)[0])
        em.append(heldout_scaled_error(m.render_photo(st, hq), *args)[0])
    assert np.mean(em) <= np.mean(eb) * 1.01, (em, eb)
    assert max(em) < 0.95


def test_model_files_keep_the_flash_offset(tmp_path) -> None:  # noqa: ANN001
    from uvbrdf.svbrdf.few_photo import FewPhotoModel

    st, _ = fewphoto_scene("lid", resolution=10, seed=0)
    m = replace(fit_level(st, "baseline"), flash_offset=np.array([0.004, -0.002]))
    back = FewPhotoModel.load(m.save(tmp_path / "m.npz"))
    np.testing.assert_array_equal(back.flash_offset, m.flash_offset)
    np.testing.assert_array_equal(back.render_photo(st, 2), m.render_photo(st, 2))
    assert not np.allclose(back.render_photo(st, 2),
                           fit_level(st, "baseline").render_photo(st, 2))
