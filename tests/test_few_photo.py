"""The realistic few-photo suite and the few-photo model (tiny sizes)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from uvbrdf.capture.simulator.fewphoto_scenes import (
    SCENES,
    fewphoto_scene,
    novel_lights,
    render_truth,
)
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.common.metrics import heldout_scaled_error, relative_rmse
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.baseline import fit_baseline
from uvbrdf.svbrdf.few_photo import FewPhotoModel, fit_few_photo, fit_level
from uvbrdf.svbrdf.few_photo_levels import LEVELS
from uvbrdf.svbrdf.selection import one_standard_error

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def _policy():  # noqa: ANN202
    """benchmarks/_few_photo_policy.py (the benchmark policy lives with the benchmarks)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("_few_photo_policy",
                                                  BENCH / "_few_photo_policy.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", SCENES)
def test_scenes_look_like_real_few_photo_captures(name: str) -> None:
    st, gt = fewphoto_scene(name, resolution=32, seed=1)
    assert st.n_photos == 9 and st.shape == (32, 32)
    assert 0.02 <= gt.clipped_fraction <= 0.06
    z = st.camera_positions[:, 2]
    assert z.min() >= 0.10 and z.max() <= 0.30
    shifts = np.linalg.norm(st.meta["shifts_px"], axis=1)
    assert shifts.min() >= 0.5 and shifts.max() <= 1.0
    codes = st.intensities ** (1 / 2.2) * 255
    assert np.allclose(codes, np.round(codes), atol=2e-3)       # 8-bit gamma-2.2 values
    np.testing.assert_allclose(np.linalg.norm(gt.normals, axis=-1), 1, atol=1e-5)
    tilt = np.degrees(np.arccos(gt.normals[..., 2]))
    assert tilt.max() > 0.5                                     # relief
    st2, _ = fewphoto_scene(name, resolution=32, seed=1)
    np.testing.assert_array_equal(st.intensities, st2.intensities)
    assert not st.meta["light_intensity_known"]


def test_scene_photos_follow_the_truth_without_nuisances() -> None:
    st, gt = fewphoto_scene("lid", resolution=24, seed=2, misregistration_px=(0.0, 0.0),
                            vignetting=0.0, noise=0.0)
    for q in (0, 5):
        pred = render_truth(gt, st.camera_positions[q], st.light_positions[q]) * gt.gain
        assert relative_rmse(pred, st.intensities[q], st.valid[q]) < 0.01
    with pytest.raises(UvbrdfError, match="name must be one of"):
        fewphoto_scene("marble", resolution=16)
    assert novel_lights(0.08, 3).shape == (3, 3)


def test_heldout_metric_scale_and_lower_bounds() -> None:
    obs = np.ones((4, 4, 3))
    valid = np.ones((4, 4), bool)
    valid[0, 0] = False
    clipped = ~valid
    pred = 3 * np.ones((4, 4, 3))
    pred[0, 0] = 10.0                       # above the clipped value: no cost
    assert heldout_scaled_error(pred, obs, valid, clipped)[0] == pytest.approx(0, abs=1e-12)
    pred[0, 0] = 0.0                        # below it: costs its shortfall
    e, num, den = heldout_scaled_error(pred, obs, valid, clipped)
    assert num == pytest.approx(3.0) and den == pytest.approx(48.0)


def test_one_standard_error_rule_prefers_the_simpler_level() -> None:
    assert one_standard_error(np.array([0.50, 0.45, 0.44]), np.array([0.02, 0.02, 0.02])) == 1
    assert one_standard_error(np.array([0.50, 0.45, 0.40]), np.array([0.02, 0.02, 0.02])) == 2
    assert one_standard_error(np.array([0.40, 0.39]), np.array([0.03, 0.03])) == 0


def _unclipped(st: AlignedStack) -> AlignedStack:
    return AlignedStack(st.intensities, np.ones_like(st.valid), st.world_points,
                        st.camera_positions, st.light_positions, st.light_intensities,
                        st.pixel_size, st.light_axes, st.falloff_exponent, st.meta)


def test_level_zero_is_the_baseline_and_levels_nest() -> None:
    st, _ = fewphoto_scene("card", resolution=20, seed=0)
    s = _unclipped(st)
    base = fit_baseline(s)
    m0 = fit_level(s, "baseline")
    # same model, same exact least squares (the roughness grids differ slightly)
    pb = np.stack([base.render(s.camera_positions[q], s.light_positions[q])
                   for q in range(s.n_photos)])
    p0 = np.stack([m0.render_photo(s, q) for q in range(s.n_photos)])
    e_b, e_0 = relative_rmse(pb, s.intensities), relative_rmse(p0, s.intensities)
    assert e_b == pytest.approx(base.in_sample_error, rel=1e-3)
    assert abs(e_0 - e_b) < 0.02 * e_b
    assert np.median(np.abs(m0.albedo - base.albedo)) < 0.15 * np.median(base.albedo)
    errs = []
    for lv in LEVELS:
        m = fit_level(s, lv)
        pred = np.stack([m.render_photo(s, q) for q in range(s.n_photos)])
        errs.append(relative_rmse(pred, s.intensities))
    assert errs[1] <= errs[0] * 1.01 and errs[3] <= errs[2] * 1.01
    assert min(errs[1:]) < errs[0]


def test_clipped_pixels_are_lower_bounds() -> None:
    st, gt = fewphoto_scene("lid", resolution=20, seed=3, clip_fraction=0.05)
    clipped = ~st.valid & np.any(st.intensities >= 0.98, -1)
    assert clipped.any()
    m = fit_level(st, "segments")
    pred = np.stack([m.render_photo(st, q) for q in range(st.n_photos)])
    # the censored fit predicts at least (nearly) the clipped value where the photos clip
    assert np.median(pred.max(-1)[clipped]) >= 0.9
    dropped = fit_baseline(st)                  # the baseline drops them
    pb = np.stack([dropped.render(st.camera_positions[q], st.light_positions[q])
                   for q in range(st.n_photos)])
    assert np.median(pred.max(-1)[clipped]) > np.median(pb.max(-1)[clipped])


def test_fit_few_photo_reports_levels_and_falls_back_with_a_warning(tmp_path: Path) -> None:
    st, _ = fewphoto_scene("card", resolution=20, seed=0)
    m = fit_few_photo(st, cv_pixels=20)
    meta = m.meta
    assert meta["chosen"] in LEVELS and meta["cv"]["folds"] == 9
    assert len(meta["cv"]["heldout_mean"]) == len(LEVELS)
    assert abs(sum(meta["level_share"].values()) - 1) < 1e-9
    assert {r["level"] for r in meta["regions"]} <= set(LEVELS)
    assert m.level.shape == (20, 20) and m.normals.shape == (20, 20, 3)
    m2 = FewPhotoModel.load(m.save(tmp_path / "m.npz"))
    np.testing.assert_array_equal(m2.albedo, m.albedo)
    # a sample that is exactly the baseline's model: the family keeps the baseline, and says so
    b = fit_level(st, "baseline")
    rng = np.random.default_rng(0)
    imgs = np.stack([b.render_photo(st, q) for q in range(st.n_photos)])
    imgs *= 1 + 0.05 * rng.standard_normal(imgs.shape).astype(np.float32)
    plain = AlignedStack(imgs, np.ones_like(st.valid), st.world_points, st.camera_positions,
                         st.light_positions, st.light_intensities, st.pixel_size, st.light_axes)
    with pytest.warns(UserWarning, match="baseline"):
        mb = fit_few_photo(plain, cv_pixels=20, levels=("baseline", "segments"))
    assert mb.meta["fell_back"] and np.all(mb.level == 0)
    with pytest.raises(UvbrdfError, match="levels must start"):
        fit_few_photo(st, levels=("segments",))


def test_cli_reconstruct_model_auto(tmp_path: Path, capsys) -> None:
    from uvbrdf.cli.main import main

    st, _ = fewphoto_scene("tile", resolution=16, seed=0)
    p = st.save(tmp_path / "stack.npz")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rc = main(["reconstruct", str(p), "--out", str(tmp_path / "out"), "--model", "auto",
                   "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "leave-one-photo-out" in text and "level per region" in text
    assert (tmp_path / "out" / "few_photo.npz").is_file()
    assert (tmp_path / "out" / "summary.json").is_file()


def test_ggx_lobe_is_a_normalised_distribution_with_heavier_tails() -> None:
    from uvbrdf.svbrdf.baseline import beckmann_lobe
    from uvbrdf.svbrdf.few_photo_data import ggx_lobe

    th = np.linspace(0, np.pi / 2, 200_001)
    for a in (0.05, 0.3):
        # D = 4 * lobe at cos_i = cos_o = 1; int D cos(theta_h) dw = 1 (Walter et al. 2007)
        dd = 4 * ggx_lobe(np.cos(th), 1.0, 1.0, a)
        assert np.trapezoid(dd * np.cos(th) * np.sin(th), th) * 2 * np.pi == pytest.approx(1, 1e-3)
    assert ggx_lobe(1.0, 1.0, 1.0, 0.1) == pytest.approx(beckmann_lobe(1.0, 1.0, 1.0, 0.1))
    far = np.cos(np.arctan(0.4))                  # four roughnesses off the peak
    assert ggx_lobe(far, 1.0, 1.0, 0.1) > 100 * beckmann_lobe(far, 1.0, 1.0, 0.1)


def test_levels_above_the_baseline_use_ggx_lobes(tmp_path: Path) -> None:
    st, _ = fewphoto_scene("tile", resolution=16, seed=0)
    m0, m1 = fit_level(st, "baseline"), fit_level(st, "segments")
    assert m0.lobe_shape is not None and m1.lobe_shape is not None
    assert np.all(m0.lobe_shape == 0) and np.all(m1.lobe_shape == 1)
    back = FewPhotoModel.load(m1.save(tmp_path / "m1.npz"))
    q = 3
    np.testing.assert_array_equal(back.render_photo(st, q), m1.render_photo(st, q))
    # the same parameters rendered with Beckmann lobes give another image
    beck = FewPhotoModel(m1.normals, m1.albedo, m1.roughness, m1.ks, m1.labels, m1.level,
                         m1.world_points, m1.falloff_exponent, {}, np.zeros_like(m1.lobe_shape))
    assert not np.allclose(beck.render_photo(st, q), m1.render_photo(st, q))


def test_real_capture_dictionary_joins_libraries_and_analytic_atoms() -> None:
    real_capture_dictionary = _policy().real_capture_dictionary

    lib = real_capture_dictionary("synthetic+analytic", "coarse")
    assert len(lib) == 109 + 21 and lib.names[109] == "lambert"
    assert lib.traits[109] == "fabric+diffuse-paint"
    assert {lib.traits[i] for i in range(110, 130)} == {"metal+metallic-paint", "acrylic+plastic"}
    assert real_capture_dictionary("synthetic", "coarse").names == lib.names[:109]
    for bad in ("analytic", "synthetic++analytic", "synthetic+synthetic", ""):
        with pytest.raises(UvbrdfError, match="joined by"):
            real_capture_dictionary(bad, "coarse")


def test_choice_of_the_real_capture_model() -> None:
    choose_real_capture_model = _policy().choose_real_capture_model

    base = {"card": 0.6, "lid": 0.3, "tile": 0.4}
    errors = {
        "few-photo": {"card": 0.40, "lid": 0.25, "tile": 0.38},     # gains 33, 17, 5 %
        "dictionary:a": {"card": 0.20, "lid": 0.31, "tile": 0.20},  # best mean, loses on lid
        "dictionary:b": {"card": 0.50, "lid": 0.29, "tile": 0.39},  # below on all, smaller gain
        "dictionary:c": {"card": 0.10, "lid": 0.10},                # a scene missing: ignored
    }
    name, why = choose_real_capture_model(errors, base)
    assert name == "few-photo" and "at least" in why
    # a dictionary below the baseline everywhere and better than the nested model wins
    better = dict(errors, **{"dictionary:d": {"card": 0.3, "lid": 0.2, "tile": 0.3}})
    assert choose_real_capture_model(better, base)[0] == "dictionary:d"
    # no dictionary below the baseline on every scene: the nested model (it holds the baseline)
    name, why = choose_real_capture_model({"dictionary:a": errors["dictionary:a"]}, base)
    assert name == "few-photo" and "every scene" in why and "dictionary:a" in why
    with pytest.raises(UvbrdfError, match="no scenes"):
        choose_real_capture_model(errors, {})


def test_the_documented_real_capture_default_is_the_measured_choice() -> None:
    import json

    from uvbrdf.svbrdf.few_photo import REAL_CAPTURE_MODEL

    choose_real_capture_model = _policy().choose_real_capture_model

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "results" / \
        "fewphoto_dictionary.json"
    res = json.loads(path.read_text())
    base = res["mean"]["baseline"]
    errors = {c: row for c, row in res["mean"].items() if c != "baseline"}
    assert any(c.startswith("dictionary:") for c in errors)
    assert choose_real_capture_model(errors, base)[0] == REAL_CAPTURE_MODEL == \
        res["choice"]["model"]


def test_cli_warns_when_a_dictionary_fit_gets_few_photos() -> None:
    from uvbrdf.cli.commands.reconstruct import _warn_few_photos

    st, _ = fewphoto_scene("lid", resolution=8, seed=0)
    with pytest.warns(UserWarning, match="--model auto"):
        _warn_few_photos(st)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _warn_few_photos(photo_subset_many(st))


def photo_subset_many(st: AlignedStack) -> AlignedStack:
    """The stack's photos repeated to 18 (out of the few-photo regime)."""
    from uvbrdf.capture.stack import photo_subset

    return photo_subset(st, np.tile(np.arange(st.n_photos), 2))


def test_n_valid_counts_valid_photos_and_survives_save(tmp_path):
    from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    from uvbrdf.svbrdf.few_photo import FewPhotoModel, fit_level
    from uvbrdf.svbrdf.few_photo_levels import MIN_OBSERVATIONS
    st, _ = fewphoto_scene("tile", resolution=12, seed=0)
    st.valid[:, :3, :3] = False                 # a corner no photo sees validly
    st.valid[0, :3, :3] = True                  # ... but one
    m = fit_level(st, "baseline")
    assert m.n_valid is not None and m.n_valid.shape == (12, 12)
    assert np.all(m.n_valid[:3, :3] == 1)
    assert np.array_equal(m.n_valid, st.valid.sum(0))
    assert m.under_observed is not None and m.under_observed[:3, :3].all()
    summary = m.meta["under_observed"]
    assert summary["min_observations"] == MIN_OBSERVATIONS
    assert summary["share"] == pytest.approx(float(m.under_observed.mean()))
    assert summary["bbox"][0] == 0 and summary["bbox"][2] == 0
    back = FewPhotoModel.load(m.save(tmp_path / "m.npz"))
    assert np.array_equal(back.n_valid, m.n_valid)


def test_segments_keep_the_thin_ink_lines_of_the_card() -> None:
    """The segmentation smooths the colour features (determined by every photo) only at the
    misregistration's scale: the card's 2-px ink lines at 32 px keep their extent, so that the
    segments agree with the true materials (the majority material of each segment)."""
    purity = []
    for seed in (0, 1, 2):
        st, gt = fewphoto_scene("card", resolution=32, seed=seed)
        lab = fit_level(st, "segments").labels.ravel()
        ink = gt.labels.ravel() > 0
        major = np.array([ink[lab == j].mean() > 0.5 if np.any(lab == j) else False
                          for j in range(int(lab.max()) + 1)])
        purity.append(np.mean(major[lab] == ink))
    assert np.mean(purity) > 0.74          # colour smoothed as the lobe features: about 0.71
