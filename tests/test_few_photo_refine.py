"""The few-photo refinements' reference fit and flash-offset estimate (small scenes)."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
from uvbrdf.svbrdf.few_photo import _fold_error
from uvbrdf.svbrdf.few_photo_data import (
    photo_data,
    photo_subset_data,
    strided_labels,
    strided_stack,
)
from uvbrdf.svbrdf.few_photo_levels import (
    M_GRID,
    Bounds,
    FitOptions,
    fit_levels,
    fit_lobes,
    observed_pixels,
)
from uvbrdf.svbrdf.few_photo_refine import (
    Refinement,
    choose_refinements,
    estimate_flash_offset,
    observed_peak,
    refined,
)
from uvbrdf.svbrdf.selection import critical_value


def _reference(name: str, stride: int, segment_stride: int | None = None):  # noqa: ANN202
    """A scene of the realistic suite at 64 px on a sub-image of ``stride``, and the model's
    reference fit (one GGX lobe per segment, flat normals, coarse grid, peak bounded); its
    segments found on the sub-image itself or on the one of ``segment_stride``."""
    st, gt = fewphoto_scene(name, realism="real", resolution=64, seed=0)
    d = photo_data(strided_stack(st, stride))
    o = FitOptions()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fits, bounds = fit_levels(d, 1, o, scale_px=stride)
        lab = fits[-1].labels
        if segment_stride is not None:
            dl = photo_data(strided_stack(st, segment_stride))
            fl, _ = fit_levels(dl, 1, o, scale_px=segment_stride)
            lab = strided_labels(fl[-1].labels.reshape(dl.shape), segment_stride, stride,
                                 d.shape)
            lab = np.unique(lab, return_inverse=True)[1]
    k = int(lab.max()) + 1
    flat = np.tile([0.0, 0.0, 1.0], (lab.size, 1))

    def fit(dd):  # noqa: ANN001, ANN202
        b = replace(bounds, peak=observed_peak(dd))
        return fit_lobes(dd, flat, lab, k, replace(o, clip_iterations=0), b,
                         observed_pixels(dd), o.shapes, grid=M_GRID[::3])

    return d, gt, fit


def test_strength_bound_follows_the_peak() -> None:
    b = Bounds(ks=1.0, peak=0.5)
    assert np.isclose(b.ks_at(0.02), 4 * np.pi * 0.02**2 * 0.5) and b.ks_at(1.0) == 1.0


def test_reference_fold_is_not_broken_by_a_mirror_lobe() -> None:
    """lid/real at 64 px on the refinements' 21 px sub-image: without the photo of fold 8 the
    reference fit explained a small segment of tilted flanks by a lobe at the grid's sharpest
    with a large strength, and predicted that photo 14 times brighter than it is (held-out
    error 0.33 -> 0.92 with the flash offset).  Its lobes now peak no brighter than the
    photos it saw, and the fold's error stays near the one without the offset."""
    d, _, fit = _reference("lid", 3)
    hq = 8
    train = photo_subset_data(d, np.setdiff1d(np.arange(d.n_photos), [hq]))
    rf = estimate_flash_offset(train, Refinement(), lambda dd: fit(dd).predict)
    test0 = refined(photo_subset_data(d, [hq]), Refinement(), held_out=True)
    test1 = refined(photo_subset_data(d, [hq]), rf, held_out=True)
    f1 = fit(refined(train, rf))
    peak = f1.ks.max(-1) / (4 * np.pi * f1.m**2)
    assert peak.max() <= observed_peak(refined(train, rf)) * (1 + 1e-9)
    e0 = _fold_error(fit(train).predict(test0), test0)
    e1 = _fold_error(f1.predict(test1), test1)
    assert e1 < 1.5 * e0, (e0, e1)


def test_flash_offset_estimate_is_close() -> None:
    """Only the flash offset unknown (no pose errors, gains or profile): the estimate is within
    3 mm of the truth."""
    for name in ("lid", "tile"):
        st, gt = fewphoto_scene(name, realism="real", resolution=32, seed=0,
                                pose_error_m=(0.0, 0.0), gain_jitter=0.0, flash_profile=0.0)
        d = photo_data(st)
        o = FitOptions()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fits, bounds = fit_levels(d, 1, o)
        lab = fits[-1].labels
        flat = np.tile([0.0, 0.0, 1.0], (lab.size, 1))

        def fit(dd, lab=lab, flat=flat, bounds=bounds, o=o):  # noqa: ANN001, ANN202
            b = replace(bounds, peak=observed_peak(dd))
            return fit_lobes(dd, flat, lab, int(lab.max()) + 1, replace(o, clip_iterations=0),
                             b, observed_pixels(dd), o.shapes, grid=M_GRID[::3]).predict

        est = estimate_flash_offset(d, Refinement(), fit).flash_offset
        assert gt.flash_offset_camera is not None
        err = np.hypot(*(est - gt.flash_offset_camera[:2]))
        assert err < 0.003, (name, est, gt.flash_offset_camera)


def test_strided_labels_reads_the_nearest_centre() -> None:
    """Strides that do not divide (a 64 px grid of a 256 px capture, stride 4, read on the
    refinements' stride 11): every label is the one of the finer grid's nearest centre."""
    lab = np.arange(64 * 64).reshape(64, 64)
    out = strided_labels(lab, 4, 11, (23, 23)).reshape(23, 23)
    centre = 11 // 2 + 11 * np.arange(23)
    near = np.clip(np.rint((centre - 2) / 4).astype(int), 0, 63)
    assert np.array_equal(out, lab[np.ix_(near, near)])
    assert np.array_equal(strided_labels(lab, 1, 1, (64, 64)), lab.ravel())


def test_finer_segments_show_the_flash_offset() -> None:
    """card/real at 64 px, the refinements' 21 px sub-image: segmented on its own grid, the
    card's ink lines alias and its segments mix inks and paper, and the flash offset's held-out
    gain is small against its fold-to-fold spread; with the segments of the whole 64 px grid
    read at its pixels the same test sees the offset's gain at least twice as large."""
    gains = []
    for seg in (None, 1):
        d, _, fit = _reference("card", 3, seg)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, tab = choose_refinements(d, lambda dd, fit=fit: fit(dd).predict, _fold_error,
                                        ("flash_offset",))
        gains.append(tab["flash_offset"]["gain"])
    assert gains[1] > 2 * max(gains[0], 0.02), gains


def test_present_flaw_is_kept_by_the_one_standard_error_rule() -> None:
    """card/real: the flash offset's paired held-out gain is positive but within the
    family-wise test's critical multiple of its standard error (the held-out photos keep their
    recorded poses); as a flaw every phone has it is kept by the one-standard-error rule, and
    the other candidates are still tested family-wise."""
    d, _, fit = _reference("card", 3, 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r, tab = choose_refinements(d, lambda dd: fit(dd).predict, _fold_error,
                                    ("falloff", "flash_offset"), min_gain=0.02,
                                    present=("flash_offset",))
    t = tab["flash_offset"]
    assert t["kept"] and t["gain"] > t["gain_se"] and "flash_offset" in r.used
    assert t["gain"] < critical_value(2.0, d.n_photos, 2) * t["gain_se"]
    assert not tab["falloff"]["kept"]
    assert len(t["fold_offset_mm"]) == d.n_photos


def test_fit_few_photo_segments_on_a_finer_grid() -> None:
    """``segment_pixels`` finer than ``refine_pixels``: the refinements' reference reads its
    segments from the finer grid (other held-out errors than with the sub-image's own, None)
    and the fit runs."""
    from uvbrdf.svbrdf.few_photo import fit_few_photo

    st, _ = fewphoto_scene("card", realism="real", resolution=16, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = fit_few_photo(st, cv_pixels=8, refine_pixels=8, segment_pixels=16)
        b = fit_few_photo(st, cv_pixels=8, refine_pixels=8, segment_pixels=None)
    ta, tb = (m.meta["refinement"]["leave_one_photo_out"] for m in (a, b))
    assert set(ta) == set(tb)
    assert ta["flash_offset"]["heldout_without"] != tb["flash_offset"]["heldout_without"]
