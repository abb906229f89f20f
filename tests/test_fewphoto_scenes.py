"""The realistic few-photo suite's flaws (``realism="real"``) and its harder scenes (tiny sizes)."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.capture.image_formation import flash_falloff
from uvbrdf.capture.simulator.fewphoto_scenes import (
    ALL_SCENES,
    PHOTO_POSES,
    SCENES,
    _camera_frames,
    expected_shift_kernel,
    fewphoto_scene,
    lens_vignetting,
    render_photo_truth,
    render_truth,
    shift_image,
    under_observed_fraction,
)
from uvbrdf.common.metrics import relative_rmse
from uvbrdf.errors import UvbrdfError

#: every flaw off but the one under test
QUIET = {"misregistration_px": (0.0, 0.0), "vignetting": 0.0, "noise": 0.0}


def _frame_coords(cams: np.ndarray, vec: np.ndarray) -> np.ndarray:
    return np.einsum("qij,qj->qi", _camera_frames(cams), vec)


def test_ideal_scenes_keep_their_first_behaviour() -> None:
    st, gt = fewphoto_scene("lid", resolution=16, seed=3)
    off = st.light_positions - st.camera_positions
    np.testing.assert_allclose(np.linalg.norm(off, axis=1), 0.008, rtol=1e-9)
    np.testing.assert_allclose(off, off[:1].repeat(st.n_photos, 0))      # fixed world direction
    np.testing.assert_array_equal(st.camera_positions, gt.camera_positions)
    np.testing.assert_array_equal(st.light_positions, gt.light_positions)
    assert np.all(gt.exposure_gains == 1) and np.all(gt.pose_errors == 0)
    assert gt.flash_profile == 0 and gt.flash_offset_known and "realism" not in st.meta


def test_real_flash_offset_is_unknown_and_fixed_in_the_camera_frame() -> None:
    st, gt = fewphoto_scene("card", realism="real", resolution=16, seed=4, pose_error_m=(0, 0),
                            gain_jitter=0.0, flash_profile=0.0)
    np.testing.assert_array_equal(st.light_positions, st.camera_positions)   # light = camera
    np.testing.assert_array_equal(st.camera_positions, gt.camera_positions)
    d = np.linalg.norm(gt.flash_offset_camera)
    assert 0.005 <= d <= 0.015 and gt.flash_offset_camera[2] == 0 and not gt.flash_offset_known
    # the recorded light differs from the truth's by the offset, the same in every camera frame
    rec_minus_true = st.light_positions - gt.light_positions
    np.testing.assert_allclose(np.linalg.norm(rec_minus_true, axis=1), d, rtol=1e-9)
    np.testing.assert_allclose(_frame_coords(gt.camera_positions, -rec_minus_true),
                               np.tile(gt.flash_offset_camera, (st.n_photos, 1)), atol=1e-12)
    # the world-frame offsets differ between photos (the phone turns with the camera)
    assert np.ptp(rec_minus_true, axis=0).max() > 1e-4
    _, gt2 = fewphoto_scene("card", realism="real", resolution=16, seed=4, flash_offset_m=0.012)
    assert np.linalg.norm(gt2.flash_offset_camera) == pytest.approx(0.012)


def test_real_poses_are_recorded_with_mm_to_cm_errors() -> None:
    st, gt = fewphoto_scene("tile", realism="real", resolution=16, seed=5)
    err = np.linalg.norm(st.camera_positions - gt.camera_positions, axis=1)
    np.testing.assert_allclose(st.camera_positions - gt.camera_positions, gt.pose_errors)
    assert err.min() >= 0.002 and err.max() <= 0.015 and err.max() > 3 * err.min()
    np.testing.assert_array_equal(st.light_positions, st.camera_positions)
    axes = -st.camera_positions / np.linalg.norm(st.camera_positions, axis=1, keepdims=True)
    np.testing.assert_allclose(st.light_axes, axes)                     # from the recorded pose
    # the same sample, true cameras, shifts and noise as the ideal capture of the seed
    st0, gt0 = fewphoto_scene("tile", resolution=16, seed=5)
    np.testing.assert_array_equal(gt.rho_d, gt0.rho_d)
    np.testing.assert_array_equal(gt.camera_positions, gt0.camera_positions)
    assert st.meta["shifts_px"] == st0.meta["shifts_px"]


def test_real_photos_follow_the_truth_at_the_true_pose_with_gain_and_profile() -> None:
    st, gt = fewphoto_scene("lid", realism="real", resolution=24, seed=2, black_level=0.0,
                            **QUIET)
    assert 0.02 < np.std(np.log(gt.exposure_gains)) < 0.3 and gt.flash_profile == 2.0
    for q in (0, 4):
        true = render_truth(gt, gt.camera_positions[q], gt.light_positions[q], 1.0,
                            gt.light_axes[q], gt.flash_profile) * gt.gain * gt.exposure_gains[q]
        assert relative_rmse(true, st.intensities[q], st.valid[q]) < 0.01
        recorded = render_truth(gt, st.camera_positions[q], st.light_positions[q]) * gt.gain
        assert relative_rmse(recorded, st.intensities[q], st.valid[q]) > 0.03


def test_flash_profile_is_cos_k_about_the_flash_axis() -> None:
    _, gt = fewphoto_scene("card", resolution=12, seed=0)
    cam, axis = np.array([0.02, -0.01, 0.15]), np.array([-0.1, 0.05, -1.0])
    axis /= np.linalg.norm(axis)
    ratio = render_truth(gt, cam, cam, 1.0, axis, 3.0) / render_truth(gt, cam, cam)
    ld = cam - gt.world_points.astype(np.float64)
    ld /= np.linalg.norm(ld, axis=-1, keepdims=True)
    np.testing.assert_allclose(ratio[..., 0], flash_falloff(ld, axis, 3.0), rtol=1e-5)
    assert ratio.min() < 0.95


def test_real_encoding_is_8bit_gamma_with_clipping_and_a_black_clamp() -> None:
    st, gt = fewphoto_scene("card", realism="real", resolution=24, seed=1)
    codes = st.intensities ** (1 / 2.2) * 255
    assert np.allclose(codes, np.round(codes), atol=2e-3)
    clipped = np.any(np.round(codes) >= 255, -1)
    assert 0.02 <= clipped.mean() <= 0.06 and not np.any(st.valid & clipped)
    sg, _ = fewphoto_scene("grazing", realism="real", resolution=24, seed=1)
    si, _ = fewphoto_scene("grazing", resolution=24, seed=1)
    assert np.mean(sg.intensities == 0) > np.mean(si.intensities == 0) + 0.05


@pytest.mark.parametrize("seed", [0, 1])
def test_grazing_scene_leaves_a_fifth_of_the_pixels_under_observed(seed: int) -> None:
    st, gt = fewphoto_scene("grazing", realism="real", resolution=32, seed=seed)
    share = under_observed_fraction(st.valid)
    assert share == gt.under_observed_fraction == st.meta["under_observed_fraction"]
    assert 0.14 <= share <= 0.26
    z = gt.camera_positions[:, 2]
    assert z.min() >= 0.09 and z.max() <= 0.11
    assert np.ptp(gt.world_points[..., 0]) + st.pixel_size == pytest.approx(0.10)
    # grazing at the edges: the corner's view is > 35 degrees off the normal in some photo
    v = gt.camera_positions - gt.world_points[0, 0]
    assert np.degrees(np.arccos(v[:, 2] / np.linalg.norm(v, axis=1))).max() > 35
    st_i, _ = fewphoto_scene("grazing", resolution=32, seed=seed)
    assert under_observed_fraction(st_i.valid) < 0.05


def test_relief_normals_vary_by_tens_of_degrees() -> None:
    _, gt = fewphoto_scene("relief", realism="real", resolution=48, seed=0)
    tilt = np.degrees(np.arccos(np.clip(gt.normals[..., 2], -1, 1)))
    assert tilt.mean() > 8 and np.percentile(tilt, 95) > 25 and tilt.max() > 35


@pytest.mark.parametrize("name", ALL_SCENES)
def test_every_scene_has_both_realisms(name: str) -> None:
    for realism in ("ideal", "real"):
        st, gt = fewphoto_scene(name, realism=realism, resolution=12, seed=0)
        assert st.n_photos == 9 and st.shape == (12, 12) and gt.realism == realism
        assert np.isfinite(st.intensities).all()
    assert set(SCENES) < set(ALL_SCENES)


def test_bad_realism_is_one_clear_error() -> None:
    with pytest.raises(UvbrdfError, match="realism must be one of"):
        fewphoto_scene("card", realism="noisy", resolution=12)
    with pytest.raises(UvbrdfError, match="name must be one of"):
        fewphoto_scene("marble", realism="real", resolution=12)


def _coding_bound(lin: np.ndarray) -> np.ndarray:
    """Half an 8-bit gamma-2.2 code at ``lin`` (linear) plus 5 sigma of the read noise."""
    return 0.5 * 2.2 * np.clip(lin, 0, 1) ** (1.2 / 2.2) / 255 + 5 / (4 * 255)


@pytest.mark.parametrize("name", ["card", "tile"])
def test_render_photo_truth_is_the_photo_at_the_true_pose(name: str) -> None:
    # no shift, no photon noise: what is left is the read noise and the 8-bit coding
    st, gt = fewphoto_scene(name, resolution=12, seed=1, misregistration_px=(0.0, 0.0),
                            noise=0.0)
    assert 0 < st.valid.mean() < 1
    for q in range(st.n_photos):
        img = render_photo_truth(gt, st, q)
        assert img.dtype == np.float32 and img.shape == (12, 12, 3)
        v = st.valid[q]
        assert np.all(np.abs(img - st.intensities[q])[v] <= _coding_bound(img[v]))
        # clipped pixels are where the truth reaches the white level
        clipped = ~v & np.any(st.intensities[q] >= 0.98, -1)
        assert np.all(img[clipped].max(axis=-1) > 0.99)
    # without the vignetting the same bound fails, and the error grows several-fold
    q = 0
    img, v = render_photo_truth(gt, st, q), st.valid[q]
    bare = render_truth(gt, gt.camera_positions[q], gt.light_positions[q]) * gt.gain
    assert np.any(np.abs(bare - st.intensities[q])[v] > _coding_bound(bare[v]))
    assert relative_rmse(bare, st.intensities[q], v) > 3 * relative_rmse(img, st.intensities[q], v)


def test_render_photo_truth_with_the_photos_shift_is_the_photo() -> None:
    st, gt = fewphoto_scene("card", resolution=12, seed=1, noise=0.0)
    for q in range(st.n_photos):
        img, v = render_photo_truth(gt, st, q, shift="photo"), st.valid[q]
        assert np.all(np.abs(img - st.intensities[q])[v] <= _coding_bound(img[v]))
    # unshifted, the misregistration is most of the error
    sharp = render_photo_truth(gt, st, 0)
    assert relative_rmse(sharp, st.intensities[0], st.valid[0]) > 3 * relative_rmse(
        render_photo_truth(gt, st, 0, shift="photo"), st.intensities[0], st.valid[0])


def test_expected_shift_is_the_mean_over_the_simulators_shifts() -> None:
    st, gt = fewphoto_scene("tile", resolution=12, seed=0)
    assert st.meta["misregistration_px"] == [0.5, 1.0]
    sharp = render_photo_truth(gt, st, 2)
    rng = np.random.default_rng(7)
    r, a = rng.uniform(0.5, 1.0, 2000), rng.uniform(0, 2 * np.pi, 2000)
    mc = np.mean([shift_image(sharp, [ri * np.sin(ai), ri * np.cos(ai)])
                  for ri, ai in zip(r, a, strict=True)], axis=0)
    expected = render_photo_truth(gt, st, 2, shift="expected")
    assert relative_rmse(expected, mc) < 0.01 < relative_rmse(sharp, mc)
    k = expected_shift_kernel((0.0, 0.0))
    np.testing.assert_allclose(k, np.pad([[1.0]], 1))                   # no shift: identity
    with pytest.raises(UvbrdfError, match="radius_px"):
        expected_shift_kernel((0.5, 1.5))


def test_render_photo_truth_recorded_poses_differ_for_real_captures() -> None:
    st, gt = fewphoto_scene("lid", realism="real", resolution=12, seed=2)
    for q in (0, 5):
        true, rec, off = (render_photo_truth(gt, st, q, p) for p in PHOTO_POSES)
        assert relative_rmse(rec, true) > 0.03 and relative_rmse(off, true) > 1e-3
        assert relative_rmse(off, true) < relative_rmse(rec, true)
    # with exact poses the true flash offset in the recorded camera's frame is the truth
    st, gt = fewphoto_scene("lid", realism="real", resolution=12, seed=2, pose_error_m=(0, 0))
    true, rec, off = (render_photo_truth(gt, st, 3, p) for p in PHOTO_POSES)
    np.testing.assert_allclose(off, true, rtol=1e-5, atol=1e-7)
    assert relative_rmse(rec, true) > 0.01
    # ideal captures record what they were taken with: the three agree
    st, gt = fewphoto_scene("lid", resolution=12, seed=2)
    imgs = [render_photo_truth(gt, st, 3, p) for p in PHOTO_POSES]
    np.testing.assert_allclose(imgs[1], imgs[0], rtol=1e-6)
    np.testing.assert_allclose(imgs[2], imgs[0], rtol=1e-6)


def test_lens_vignetting_is_the_simulators() -> None:
    kw = {"resolution": 12, "seed": 0, "misregistration_px": (0.0, 0.0), "noise": 0.0,
          "clip_fraction": 0.0}
    st4, gt4 = fewphoto_scene("card", vignetting=4.0, **kw)
    st0, gt0 = fewphoto_scene("card", vignetting=0.0, **kw)
    assert st4.meta["vignetting"] == 4.0
    v = lens_vignetting(gt4.world_points, gt4.camera_positions[2], 4.0)
    assert v.shape == (12, 12, 1) and v.min() < 0.9 and v.max() <= 1
    lin4 = render_photo_truth(gt4, st4, 2) / gt4.gain
    lin0 = render_photo_truth(gt0, st0, 2) / gt0.gain
    np.testing.assert_allclose(lin4, lin0 * v, rtol=1e-5)


def test_render_photo_truth_bad_input_is_one_clear_error() -> None:
    st, gt = fewphoto_scene("card", resolution=8, seed=0)
    with pytest.raises(UvbrdfError, match="pose must be one of"):
        render_photo_truth(gt, st, 0, "guessed")
    with pytest.raises(UvbrdfError, match="photo 9 of a stack of 9"):
        render_photo_truth(gt, st, 9)
    with pytest.raises(UvbrdfError, match="shift must be one of"):
        render_photo_truth(gt, st, 0, shift="random")
    st.meta = {k: v for k, v in st.meta.items() if k != "shifts_px"}
    with pytest.raises(UvbrdfError, match="needs the stack's meta"):
        render_photo_truth(gt, st, 0, shift="photo")
