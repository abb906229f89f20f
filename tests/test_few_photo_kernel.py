"""The compiled few-photo kernels agree with the numpy formulas they replace (float rounding)."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
from uvbrdf.svbrdf.few_photo_data import (
    censored_target,
    columns,
    cosines,
    lobe,
    photo_data,
    predict,
)
from uvbrdf.svbrdf.few_photo_kernel import (
    albedo_sums,
    lobe_grid_sums,
    normal_scores,
    predict_pixels,
)


@pytest.fixture(scope="module")
def case():
    st, _ = fewphoto_scene("card", resolution=10, seed=0)
    d = photo_data(st)
    p = d.y.shape[1]
    rng = np.random.default_rng(1)
    n = np.column_stack([rng.normal(0, 0.2, (p, 2)), np.ones(p)])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return d, n, rng.uniform(0.05, 0.5, p), rng.uniform(0, 0.02, (p, 3)), \
        rng.uniform(0, 0.05, (p, 3)), rng.integers(0, 2, p).astype(np.int8)


def test_predict_matches_the_formula(case):
    d, n, m, ks, a, sh = case
    ref = predict(np.broadcast_to(n, d.ld.shape), d.irr, d.ld, d.vd, a, m, ks, sh, d.half())
    got = predict_pixels(n, d.irr, d.ld, d.vd, d.half(), a, m, ks, sh)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(predict(n, d.irr, d.ld, d.vd, a, m, ks, sh), ref, rtol=1e-12,
                               atol=1e-15)


def test_albedo_and_normal_sums_match_the_columns(case):
    d, n, m, ks, a, sh = case
    w, y = censored_target(d, None)
    a_col, b_col = columns(n, d, m, sh)
    r = y - ks * b_col
    aa, ay = albedo_sums(n, d.irr, d.ld, d.vd, d.half(), w, y, m, ks, sh)
    np.testing.assert_allclose(aa, np.sum(w * a_col**2, 0), rtol=1e-12)
    np.testing.assert_allclose(ay, np.sum(w * a_col * r, 0), rtol=1e-10, atol=1e-18)
    energy = np.sum(w * y**2, axis=(0, 2))
    nbar = np.roll(n, 1, axis=0)
    alb = np.clip(ay / np.where(aa > 0, aa, 1), 0, 0.04)
    tilt = np.arccos(np.clip(n[:, 2], -1, 1))
    ref = (np.sum(w * (r - alb * a_col) ** 2, axis=(0, 2)) + 0.3 * energy * tilt**2
           + 1.0 * energy * np.sum((n - nbar) ** 2, -1))
    got = normal_scores(n, nbar, d.irr, d.ld, d.vd, d.half(), w, y, m, ks, sh, energy, 0.3, 1.0,
                        0.04)
    np.testing.assert_allclose(got, ref, rtol=1e-10)


def test_lobe_grid_sums_match_the_einsums(case):
    d, n, m, ks, a, sh = case
    w, y = censored_target(d, None)
    ci, co, ch, front = cosines(n, d.ld, d.vd, d.half())
    s = d.irr * (np.clip(ci, 0, None) * front)[..., None]
    ws2, wsy = w * s * s, w * s * y
    chc = np.clip(ch, 1e-6, 1.0)
    t2 = (1 - chc**2) / chc**2
    inv = 1.0 / (np.pi * chc**4 * 4 * np.clip(ci, 1e-6, None) * np.clip(co, 1e-6, None))
    for ggx in (False, True):
        lob = lobe(ch, ci, co, np.full(n.shape[0], 0.2), np.full(n.shape[0], int(ggx)))
        ab_by, bb = lobe_grid_sums(t2, inv, ws2, wsy, 0.2, ggx)
        np.testing.assert_allclose(ab_by[:, :3], np.einsum("qpc,qp->pc", ws2, lob), rtol=1e-9)
        np.testing.assert_allclose(ab_by[:, 3:], np.einsum("qpc,qp->pc", wsy, lob), rtol=1e-9)
        np.testing.assert_allclose(bb, np.einsum("qpc,qp->pc", ws2, lob**2), rtol=1e-9)
