"""The few-photo refinements' reference fit and flash-offset estimate (small scenes)."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
from uvbrdf.svbrdf.few_photo import _fold_error
from uvbrdf.svbrdf.few_photo_data import photo_data, photo_subset_data, strided_stack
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
    estimate_flash_offset,
    observed_peak,
    refined,
)


def _reference(name: str, stride: int):  # noqa: ANN202
    """A scene of the realistic suite at 64 px on a sub-image of ``stride``, and the model's
    reference fit (one GGX lobe per segment, flat normals, coarse grid, peak bounded)."""
    st, gt = fewphoto_scene(name, realism="real", resolution=64, seed=0)
    d = photo_data(strided_stack(st, stride))
    o = FitOptions()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fits, bounds = fit_levels(d, 1, o, scale_px=stride)
    lab = fits[-1].labels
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
