"""The few-photo model's choice: the reference baseline as level 0, the normals' regularisation
path, and folds fitted on the maps' own segmentation (tiny sizes, 9 photos)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import uvbrdf.svbrdf.few_photo as few_photo
from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.few_photo import fit_few_photo, fit_level
from uvbrdf.svbrdf.few_photo_levels import fit_levels
from uvbrdf.svbrdf.selection import one_standard_error


def _without_clipped_values(st: AlignedStack) -> AlignedStack:
    """The same stack with every clipped (invalid and bright) value set to zero: still
    invalid, but no longer a lower bound."""
    clipped = ~st.valid & np.any(st.intensities >= 0.98, -1)
    inten = st.intensities.copy()
    inten[clipped] = 0.0
    return AlignedStack(inten, st.valid, st.world_points, st.camera_positions,
                        st.light_positions, st.light_intensities, st.pixel_size,
                        st.light_axes, st.falloff_exponent, dict(st.meta))


def test_the_baseline_level_leaves_clipped_pixels_out_like_the_reference() -> None:
    st, _ = fewphoto_scene("lid", resolution=20, seed=3, clip_fraction=0.05)
    assert (~st.valid & np.any(st.intensities >= 0.98, -1)).any()
    plain = _without_clipped_values(st)
    a, b = fit_level(st, "baseline"), fit_level(plain, "baseline")
    # level 0 is the reference baseline: the clipped values do not enter it at all ...
    np.testing.assert_allclose(a.albedo, b.albedo, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(a.roughness, b.roughness)
    np.testing.assert_allclose(a.ks, b.ks, rtol=1e-6, atol=1e-12)
    # ... while the levels above it still use them as lower bounds
    sa, sb = fit_level(st, "segments"), fit_level(plain, "segments")
    assert not np.allclose(sa.ks, sb.ks)


def _fit(st: AlignedStack, **kw) -> few_photo.FewPhotoModel:  # noqa: ANN003
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fit_few_photo(st, cv_pixels=12, refinements=(), **kw)


def test_the_normals_prior_is_chosen_along_its_path_by_the_one_se_rule() -> None:
    st, _ = fewphoto_scene("lid", resolution=12, seed=0)
    m = _fit(st, tilt_prior=(0.3, 3.0))
    tp = m.meta["tilt_prior"]
    assert tp["path"] == [3.0, 0.3]                      # strongest (simplest) first
    i = one_standard_error(tp["heldout_mean"], tp["heldout_se"])
    assert tp["chosen"] == tp["path"][i]
    assert _fit(st, tilt_prior=1.5).meta["tilt_prior"]["chosen"] == 1.5
    for bad in ((), (-1.0,), float("nan")):
        with pytest.raises(UvbrdfError, match="tilt_prior"):
            fit_few_photo(st, tilt_prior=bad)


def test_every_fold_is_fitted_on_the_segmentation_the_maps_use(monkeypatch) -> None:  # noqa: ANN001
    st, _ = fewphoto_scene("card", resolution=12, seed=0)
    calls = []
    real = fit_levels

    def spy(d, upto, o, bounds=None, scale_px=1.0, fits=None, labels=None, n_seg=None):  # noqa: ANN001, ANN202
        calls.append((d.y.shape[0], d.y.shape[1], upto, fits is None, labels))
        return real(d, upto, o, bounds, scale_px, fits, labels, n_seg)

    monkeypatch.setattr(few_photo, "fit_levels", spy)
    m = _fit(st)
    # the fold fits (8 photos of the choice's sub-image) that segment: all given the regions
    fold = [c for c in calls if c[0] == st.n_photos - 1 and c[2] >= 1 and c[3]]
    assert len(fold) == st.n_photos
    region = m.labels[::1, ::1].ravel()
    for c in fold:
        assert c[4] is not None and c[4].size == c[1]
        assert set(np.unique(c[4])) <= set(np.unique(region))


def test_few_folds_and_many_comparisons_raise_the_bar() -> None:
    from uvbrdf.svbrdf.selection import choose_nested, critical_value, significant_gain

    assert critical_value(2.0, 10_000) == pytest.approx(2.0, abs=0.01)
    assert critical_value(2.0, 9) > critical_value(2.0, 30) > 2.0       # Student-t, 8 df
    assert critical_value(2.0, 9, 9) > critical_value(2.0, 9, 3) > critical_value(2.0, 9)
    assert critical_value(2.0, 1) == np.inf
    rng = np.random.default_rng(1)
    base = 0.40 + 0.03 * rng.standard_normal(9)
    gain = 0.02 + np.array([0.02, -0.02, 0.03, -0.01, 0.0, 0.01, -0.03, 0.02, 0.0])
    cand = base - gain                       # gain / se about 3: a z = 2 test passes ...
    assert significant_gain(base, cand, 2.0, 0.01)
    # ... a test shared by nine comparisons (3 levels x 3 regions) does not
    assert not significant_gain(base, cand, 2.0, 0.01, comparisons=9)
    e = np.array([base, cand])
    assert choose_nested(e, 2.0, 0.01)[0] == 1
    # ... nor one that lost in a larger family (Holm over levels x regions)
    assert choose_nested(e, 2.0, 0.01, significant=[False])[0] == 0
    # a significant gain below the practical margin is not taken either
    assert choose_nested(e, 2.0, 0.10, significant=[True])[0] == 0     # gain 0.055


def test_holm_on_the_textbook_example_and_against_bonferroni() -> None:
    from uvbrdf.svbrdf.selection import holm

    # Holm's step-down at alpha = 0.05 on four p-values: 0.005 <= 0.05/4, 0.01 <= 0.05/3,
    # then 0.03 > 0.05/2 stops; Bonferroni (p <= 0.0125) keeps the same two here ...
    assert holm([0.01, 0.04, 0.03, 0.005], 0.05).tolist() == [True, False, False, True]
    # ... but here only the first, while Holm keeps all four (0.04 <= 0.05/1)
    p = [0.01, 0.015, 0.02, 0.04]
    assert holm(p, 0.05).all() and (np.asarray(p) <= 0.05 / 4).sum() == 1
    # one large p-value stops the steps after it, and a non-finite one counts but never passes
    assert holm([0.001, 0.9, 0.002], 0.05).tolist() == [True, False, True]
    assert holm([0.001, np.nan], 0.05).tolist() == [True, False]
    assert holm([0.03, np.nan], 0.05).tolist() == [False, False]     # 0.03 > 0.05 / 2
    assert holm(np.zeros((2, 3)), 0.05).shape == (2, 3)
    rng = np.random.default_rng(0)
    for _ in range(200):
        p = rng.uniform(0, 0.1, size=int(rng.integers(1, 12)))
        h = holm(p, 0.05)
        assert np.all(h[p <= 0.05 / p.size])                 # at least what Bonferroni rejects
        assert not np.any(h[p > 0.05])                       # never beyond the plain level
        if h.any() and not h.all():
            assert p[h].max() <= p[~h].min()                 # the smallest p-values first


def test_holm_keeps_the_family_wise_level_under_the_null() -> None:
    from uvbrdf.svbrdf.selection import holm, nested_p_values

    # nine candidates no better than the reference, nine folds of noise: the chance that any
    # is declared significant stays near the level (2.3 % at z = 2), far below 9 x 2.3 %
    rng = np.random.default_rng(2)
    alpha, hits = 0.0228, 0
    for _ in range(600):
        e = 0.4 + 0.03 * rng.standard_normal((10, 9))
        hits += bool(holm(nested_p_values(e), alpha).any())
    assert hits / 600 < 0.045


def test_the_region_choice_is_gatekept_by_the_whole_sample() -> None:
    from scipy.stats import norm

    from uvbrdf.svbrdf.selection import gatekept_regions, nested_p_values

    st, _ = fewphoto_scene("card", resolution=12, seed=0)
    m = _fit(st)
    cv = m.meta["cv"]
    p = np.array(cv["p_value_region"])
    assert p.shape == (len(m.meta["regions"]), len(m.meta["levels"]) - 1)
    p_s = nested_p_values(np.array(cv["heldout_error"]))
    np.testing.assert_allclose(cv["p_value_sample"], p_s)
    gate, sig = gatekept_regions(p_s, p, float(norm.sf(2.0)))
    assert gate == cv["gate_open"] and sig.tolist() == cv["significant_region"]
    for r, entry in enumerate(m.meta["regions"]):
        kept = [lv for lv in entry.get("admissible", []) if lv != "baseline"]
        assert all(sig[r, m.meta["levels"].index(lv) - 1] for lv in kept)
        if not sig[r].any() and not entry["inherited"]:
            assert entry["level"] == "baseline"
    if not gate:
        assert m.meta["fell_back"]


def test_a_region_inherits_the_sample_level_only_behind_the_gate_and_without_a_loss() -> None:
    from uvbrdf.svbrdf.selection import choose_regions

    f = np.linspace(0.0, 0.02, 9)
    own = np.stack([0.50 + f, 0.40 + f, 0.41 + f])               # a clear gain of its own
    weak = np.stack([0.50 + f, 0.49 + f[::-1], 0.49 + f[::-1]])  # 2 %, not significant alone
    worse = np.stack([0.40 + f, 0.42 + f[::-1], 0.43 + f])       # re-renders worse
    reg = np.stack([own, weak, worse], -1)
    whole = reg.mean(-1)
    base = choose_regions(whole, reg)
    assert base.gate and base.sample == 1
    assert base.regions.tolist() == [1, 0, 0] and not base.inherited.any()
    samp = choose_regions(whole, reg, default="sample")
    assert samp.regions.tolist() == [1, 1, 0] and samp.inherited.tolist() == [False, True, False]
    np.testing.assert_array_equal(samp.significant, base.significant)
    # the gate closed (the whole sample shows no gain): nothing is inherited, nothing tested
    flat = np.stack([0.50 + f, 0.50 + f[::-1], 0.50 + f[::-1]])
    reg2 = np.stack([flat, weak, flat], -1)
    closed = choose_regions(reg2.mean(-1), reg2, default="sample")
    assert not closed.gate and closed.regions.tolist() == [0, 0, 0]
    with pytest.raises(ValueError, match="default"):
        choose_regions(whole, reg, default="always")


def test_graph_procedure_is_holm_and_fixed_sequence_as_special_graphs() -> None:
    from uvbrdf.svbrdf.selection import graph_procedure, holm

    rng = np.random.default_rng(0)
    for _ in range(200):
        m = int(rng.integers(1, 6))
        p = rng.uniform(0, 0.08, m) ** rng.uniform(0.5, 2)
        g = (np.ones((m, m)) - np.eye(m)) / max(m - 1, 1)
        assert graph_procedure(p, np.full(m, 1 / m), g, 0.05).tolist() == holm(p, 0.05).tolist()
        # a fixed sequence: each at the full level, in order, up to the first it cannot reject
        chain = np.eye(m, k=1)
        w = np.zeros(m)
        w[0] = 1
        got = graph_procedure(p, w, chain, 0.05)
        stop = int(np.argmax(p > 0.05)) if (p > 0.05).any() else m
        assert got.tolist() == [i < stop for i in range(m)]
    with pytest.raises(ValueError, match="weights"):
        graph_procedure([0.1, 0.2], [1.0], np.zeros((2, 2)), 0.05)


def test_the_gatekept_region_tests_keep_the_family_wise_level_under_the_null() -> None:
    from uvbrdf.svbrdf.selection import gatekept_regions, nested_p_values

    # four levels, three regions, nine folds of noise and no level better than the baseline
    # anywhere: the chance that the gate and any region hypothesis are rejected stays near the
    # level, though the regions are tested at the full level once the gate opens
    rng = np.random.default_rng(3)
    alpha, hits, gates = 0.0228, 0, 0
    for _ in range(500):
        e = 0.4 + 0.03 * rng.standard_normal((4, 9, 3))
        gate, sig = gatekept_regions(nested_p_values(e.mean(-1)),
                                     np.array([nested_p_values(e[:, :, r]) for r in range(3)]),
                                     alpha)
        gates += gate
        hits += bool(sig.any())
        assert gate or not sig.any()
    assert gates / 500 < 0.045 and hits / 500 < 0.045
    # a gain shown in the whole sample opens the regions to the full level: a region whose
    # first level has p = 0.007 (above Holm's alpha / 9 over levels x regions) is kept
    gate, sig = gatekept_regions([0.001, 0.5, 0.5], [[0.007, 0.5, 0.5], [0.5, 0.5, 0.5],
                                                      [0.0001, 0.5, 0.5]], alpha)
    assert gate and sig[0, 0] and sig[2, 0] and not sig[1].any()
    # ... and a richer level only after the simpler one in that region
    gate, sig = gatekept_regions([0.001, 0.001], [[0.5, 0.0001], [0.001, 0.001]], alpha)
    assert sig.tolist() == [[False, False], [True, True]]


def test_a_region_that_falls_back_re_renders_exactly_as_the_reference_baseline() -> None:
    from uvbrdf.svbrdf.baseline import fit_baseline

    st, _ = fewphoto_scene("lid", realism="real", resolution=16, seed=0)
    b, m = fit_baseline(st), fit_level(st, "baseline")
    assert m.roughness[0, 0] == pytest.approx(b.m)
    for q in (0, 4, 8):
        pb = b.render(st.camera_positions[q], st.light_positions[q])
        np.testing.assert_allclose(m.render_photo(st, q), pb, rtol=1e-4, atol=1e-7)


def test_under_observed_pixels_of_a_fallback_re_render_as_the_reference_baseline() -> None:
    from uvbrdf.capture.stack import photo_subset
    from uvbrdf.svbrdf.baseline import fit_baseline
    from uvbrdf.svbrdf.few_photo_levels import MIN_OBSERVATIONS

    # the grazing tile, photo 3 left out: many pixels seen once, and highlights the global lobe
    # overshoots where the albedo is clipped at zero (the baseline's lobe criterion counts them)
    st, _ = fewphoto_scene("grazing", realism="real", resolution=64, seed=0)
    sub = photo_subset(st, np.setdiff1d(np.arange(st.n_photos), [3]))
    b, m = fit_baseline(sub), fit_level(sub, "baseline")
    assert m.n_valid is not None
    assert np.any((m.n_valid >= 1) & (m.n_valid < MIN_OBSERVATIONS))
    assert m.roughness[0, 0] == pytest.approx(b.m)
    np.testing.assert_allclose(m.ks[0, 0], b.ks, rtol=1e-5)
    np.testing.assert_allclose(m.albedo, b.albedo, rtol=1e-4, atol=1e-7)
    for q in (3, 0):
        pb = b.render(st.camera_positions[q], st.light_positions[q])
        np.testing.assert_allclose(m.render_photo(st, q), pb, rtol=1e-4, atol=1e-7)


def test_the_baseline_level_estimates_its_lobe_from_every_pixel() -> None:
    from uvbrdf.svbrdf.baseline import fit_baseline
    from uvbrdf.svbrdf.few_photo_data import photo_data
    from uvbrdf.svbrdf.few_photo_levels import FitOptions, fit_levels

    st, _ = fewphoto_scene("tile", realism="real", resolution=16, seed=0)
    b = fit_baseline(st)
    # shared lobes above level 0 may use a pixel subsample; level 0 (the baseline) never does
    f0 = fit_levels(photo_data(st), 0, FitOptions(lobe_pixels=40))[0][0]
    assert f0.m[0] == pytest.approx(b.m)
    np.testing.assert_allclose(f0.ks[0], b.ks, rtol=1e-6)


def test_the_refinements_are_tested_at_holms_step_down_levels(monkeypatch) -> None:  # noqa: ANN001
    import uvbrdf.svbrdf.few_photo_refine as fr
    from uvbrdf.svbrdf.few_photo_data import photo_data

    st, _ = fewphoto_scene("card", resolution=12, seed=0)
    d = photo_data(st)
    shares, verdicts = [], iter([True, False, True, False])

    def spy(reference, candidate, z, min_gain, comparisons):  # noqa: ANN001, ANN202
        shares.append(comparisons)
        return next(verdicts)

    def same(dd, r, fit, **kw):  # noqa: ANN001, ANN003, ANN202
        return r

    monkeypatch.setattr(fr, "significant_gain", spy)
    monkeypatch.setattr(fr, "estimate_falloff", same)
    monkeypatch.setattr(fr, "_ESTIMATORS", dict.fromkeys(fr.REFINEMENTS, same))
    r, table = fr.choose_refinements(d, lambda dd: (lambda t: t.y), lambda p, t: 0.5)
    # four candidates: alpha/4 first; after each kept one the family shrinks by one (Holm)
    assert shares == [4, 3, 3, 2]
    assert r.used == ("falloff", "exposure")
    assert [table[n]["kept"] for n in fr.REFINEMENTS] == [True, False, True, False]


def test_every_fold_estimates_its_refinements_without_its_held_out_photo(monkeypatch) -> None:  # noqa: ANN001
    from dataclasses import replace

    import uvbrdf.svbrdf.few_photo_refine as fr
    from uvbrdf.svbrdf.few_photo_data import photo_data

    st, _ = fewphoto_scene("card", resolution=12, seed=0)
    d = photo_data(st)
    q = d.n_photos
    seen = []

    def marker(dd, r, fit, **kw):  # noqa: ANN001, ANN003, ANN202
        # an "estimate" that records which photos it saw (their camera heights) and builds on
        # the refinement it is given
        seen.append(dd.n_photos)
        return replace(r, flash_offset=r.flash_offset + [float(dd.cams[:, 2].sum()), 1.0])

    monkeypatch.setattr(fr, "significant_gain", lambda *a, **k: True)
    monkeypatch.setattr(fr, "estimate_falloff", marker)
    monkeypatch.setattr(fr, "_ESTIMATORS", dict.fromkeys(fr.REFINEMENTS, marker))
    r, _ = fr.choose_refinements(d, lambda dd: (lambda t: t.y), lambda p, t: 0.5,
                                 ("falloff", "flash_offset"))
    assert r.used == ("falloff", "flash_offset") and len(r.folds) == q
    total = float(d.cams[:, 2].sum())
    assert r.flash_offset == pytest.approx([2 * total, 2.0])
    for hq, rf in enumerate(r.folds):
        # both kept refinements of fold hq were estimated on the other photos only, the second
        # on top of the first as that fold estimated it
        assert rf.flash_offset == pytest.approx([2 * (total - d.cams[hq, 2]), 2.0])
        assert rf.used == r.used


@pytest.mark.parametrize("default", ["sample", "baseline"])
def test_a_region_without_its_own_gain_keeps_the_gated_sample_level_or_the_baseline(
        default: str) -> None:
    st, _ = fewphoto_scene("lid", realism="real", resolution=24, seed=0)
    m = _fit(st, region_default=default)
    meta, levels = m.meta, m.meta["levels"]
    assert meta["cv"]["region_default"] == default
    for entry in meta["regions"]:
        own = entry["admissible"]
        if entry["level"] in own:
            continue
        # not its own choice: only the whole sample's, once the gate showed its gain, and only
        # where this region's held-out photos re-render better with it than with the baseline
        assert default == "sample" and meta["cv"]["gate_open"]
        assert entry["level"] == meta["sample_choice"] != "baseline"
        mu = entry["heldout_mean"]
        assert mu[levels.index(entry["level"])] < mu[0]
    with pytest.raises(UvbrdfError, match="region_default"):
        fit_few_photo(st, region_default="everything")
