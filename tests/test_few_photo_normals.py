"""The normals level of the few-photo model (:mod:`uvbrdf.svbrdf.normal_search` and the normals
block of :func:`uvbrdf.svbrdf.few_photo_levels.fit_levels`)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
from uvbrdf.common.metrics import heldout_scaled_error
from uvbrdf.svbrdf.few_photo_data import photo_data, photo_subset_data, strided_stack
from uvbrdf.svbrdf.few_photo_levels import FitOptions, fit_levels, nested_lobes, observed_pixels
from uvbrdf.svbrdf.few_photo_refine import Refinement, refined


def _in_sample(fit, d) -> float:  # noqa: ANN001
    return heldout_scaled_error(fit.predict(d), d.y, d.w > 0, d.clip)[0]


def test_the_normals_levels_lobes_keep_the_albedo_nonnegative() -> None:
    # a leave-one-photo-out fold of the relief (the 8 photos without the closest camera, the
    # model choice's sub-image, its fall-off): with a weaker tilt prior the normals level's
    # lobes used to be chosen by the error of an unconstrained (negative) albedo, and a broad
    # lobe with a negative albedo under it fitted best; clipped at zero, the albedo left the
    # lobe alone and the level re-rendered its own photos ~12 times too bright
    st, _ = fewphoto_scene("relief", realism="real", resolution=64, seed=0)
    d = refined(photo_data(strided_stack(st, 2)), Refinement(k_extra=6.0))
    o = FitOptions()
    labels = fit_levels(d, 1, o, scale_px=2)[0][1].labels
    k = int(labels.max()) + 1
    sub = photo_subset_data(d, [0, 1, 2, 3, 4, 5, 6, 8])
    low, bounds = fit_levels(sub, 1, o, scale_px=2, labels=labels, n_seg=k)
    for tilt in (3.0, 0.3):
        fits = fit_levels(sub, 2, replace(o, tilt_prior=tilt), bounds, scale_px=2,
                          fits=low[:2], n_seg=k)[0]
        e_seg, e_nrm = _in_sample(fits[1], sub), _in_sample(fits[2], sub)
        # more freedom (per-pixel normals) must not re-render the fitted photos worse
        assert e_nrm <= 1.05 * e_seg, (tilt, e_seg, e_nrm)


def test_nested_lobes_takes_the_lower_lobe_only_where_the_refit_fits_worse() -> None:
    d = photo_data(fewphoto_scene("lid", resolution=16, seed=0)[0])
    fits, bounds = fit_levels(d, 1, FitOptions())
    lower = fits[1]
    bad = lower.copy()
    seg = bad.labels == bad.labels[0]
    bad.ks[seg] *= 50.0                    # a lobe far brighter than the photos, albedo gone
    bad.a[seg] = 0.0
    out = nested_lobes(d, bad, lower, observed_pixels(d), bounds)
    assert np.allclose(out.ks[seg], lower.ks[seg]) and np.all(out.a[seg] > 0)
    assert np.array_equal(out.ks[~seg], bad.ks[~seg])
    kept = nested_lobes(d, lower, bad, observed_pixels(d), bounds)   # the refit is better
    assert np.array_equal(kept.ks, lower.ks) and np.array_equal(kept.a, lower.a)


def test_large_captures_fit_normals_and_lobes_coarser_and_the_albedo_at_every_pixel():
    """fit_levels_coarse: above max_pixels the upper levels come from every s-th pixel and the
    albedo from every pixel; they re-render the photos better than the segments level and not
    far from the full-resolution fit (on features a few pixels wide: the worst case)."""
    from uvbrdf.svbrdf.few_photo_levels import fit_levels_coarse

    d = photo_data(fewphoto_scene("lid", resolution=64, seed=0)[0])
    o = FitOptions(tilt_prior=3.0)
    low, b = fit_levels(d, 1, o)
    full, _ = fit_levels(d, 3, o, b, fits=[f.copy() for f in low])
    coarse, _ = fit_levels_coarse(d, 3, o, b, [f.copy() for f in low], max_pixels=32 * 32)
    same, _ = fit_levels_coarse(d, 3, o, b, [f.copy() for f in low], max_pixels=64 * 64)
    assert np.array_equal(same[3].a, full[3].a) and np.array_equal(same[2].n, full[2].n)

    def err(f):
        v = (d.w > 0)[..., None]
        return float(np.sqrt(np.sum(np.where(v, (f.predict(d) - d.y) ** 2, 0))
                             / np.sum(np.where(v, d.y ** 2, 0))))

    for lv in (2, 3):
        a = coarse[lv].a.reshape(64, 64, 3)
        assert not np.array_equal(a[::2, ::2], a[1::2, 1::2])         # albedo at every pixel
        assert np.allclose(np.linalg.norm(coarse[lv].n, axis=1), 1)
        assert err(coarse[lv]) < err(low[1]), (lv, err(coarse[lv]), err(low[1]))
        assert err(coarse[lv]) < 1.5 * err(full[lv]), (lv, err(coarse[lv]), err(full[lv]))
