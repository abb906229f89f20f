"""The compiled search step agrees with the vectorised numpy definitions of normal_search."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import nnls
from test_normal_search import _toy_bank, _toy_capture

from uvbrdf.svbrdf.kernel import candidates_at, nnls_gram, search_step
from uvbrdf.svbrdf.search import (
    SearchLevel,
    candidate_normals,
    design_matrix,
    fit_abundances,
    score_candidates,
    slice_bank,
)


@pytest.mark.parametrize("n_theta,n_phi", [(3, 3), (5, 5), (3, 1), (1, 3), (2, 2), (4, 3)])
def test_candidates_at_matches_candidate_normals(n_theta: int, n_phi: int) -> None:
    # random normals, some at and near the pole (the polar windows), pixel-wise thresholds
    rng = np.random.default_rng(n_theta * 10 + n_phi)
    n = rng.normal(size=(400, 3))
    n[:, 2] = 3 * np.abs(n[:, 2])
    n[:20] = [0.0, 0.0, 1.0]
    n[20:40, :2] *= 1e-3
    n = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)
    tt = rng.uniform(1e-3, 0.3, size=len(n))
    tp = rng.uniform(1e-2, 1.0, size=len(n))
    ref = candidate_normals(n, SearchLevel(0.1, 0.5, n_theta, n_phi), t_theta=tt, t_phi=tp)
    out = np.full(ref.shape, np.nan, np.float32)
    candidates_at(n, tt, tp, n_theta, n_phi, np.radians(80.0), out)
    np.testing.assert_allclose(out, ref, atol=1e-7)
    assert np.array_equal(out[:, 0], ref[:, 0])


@pytest.mark.parametrize("k,m", [(3, 20), (10, 40), (10, 8), (20, 60)])
def test_nnls_gram_matches_scipy(k: int, m: int) -> None:
    rng = np.random.default_rng(k * 100 + m)
    for _ in range(20):
        a = np.abs(rng.normal(size=(m, k))) + 0.1 * rng.normal(size=(m, k))
        y = rng.normal(size=m) + a @ np.maximum(rng.normal(size=k), 0)
        g = a.T @ a + 1e-12 * np.trace(a.T @ a) / k * np.eye(k)
        x = nnls_gram(g, a.T @ y, np.zeros(k), False)
        ref = nnls(a, y)[0]
        obj = 0.5 * x @ g @ x - x @ (a.T @ y)
        obj_ref = 0.5 * ref @ g @ ref - ref @ (a.T @ y)
        assert np.all(x >= 0)
        assert obj <= obj_ref + 1e-9 * max(1.0, abs(obj_ref)), (obj, obj_ref)
        # a warm start from the solution's support returns the same answer
        assert np.allclose(nnls_gram(g, a.T @ y, x, True), x, atol=1e-10)


def _problem(seed: int = 0, p: int = 25):
    g, table = _toy_bank()
    half, light, view, td, irr = _toy_capture(n_pix=p, q=40, seed=seed)
    bank = slice_bank(table, g, float(td.max()))
    rng = np.random.default_rng(seed + 1)
    tilt = rng.uniform(0, 0.15, p)
    az = rng.uniform(0, 2 * np.pi, p)
    n_true = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)],
                      -1).astype(np.float32)
    c_true = rng.random((p, 3, 3)).astype(np.float32)
    obs = np.einsum("pqkc,pkc->pqc", design_matrix(n_true, bank, half, light, view, td, irr),
                    c_true).astype(np.float32)
    obs += (0.01 * obs.std() * rng.normal(size=obs.shape)).astype(np.float32)
    w = (rng.random(obs.shape[:2]) > 0.1).astype(np.float32)
    return bank, half, light, view, td, irr, obs, w, n_true


def _run(bank, half, light, view, td, irr, obs, w, cand, c0, full, gain, alpha=0.0, beta=0.0,
         nbar=None, mu=0.0, cbar=None, tabs=None, tab_ok=None, vp_support=False):
    p, k = c0.shape[:2]
    energy = np.sum(w[..., None] * obs.astype(np.float64) ** 2, axis=(1, 2))
    td_mean = (np.sum(w * td, axis=1) / np.maximum(w.sum(axis=1), 1)).astype(np.float32)
    bv = bank.hjkc()
    outs = (np.empty((p, 3), np.float32), np.empty_like(c0), np.empty(p, np.float32),
            np.empty(p, bool))
    search_step(np.arange(p), cand, half, light, view, td, td_mean, irr, obs, w, energy, c0,
                np.zeros(p, np.float32), bv, bank.grid.n_theta_d, full,
                np.empty((0, bv.shape[0], 3)) if tabs is None else tabs,
                np.zeros(0, np.bool_) if tab_ok is None else tab_ok, alpha, beta,
                np.zeros((p, 3), np.float32) if nbar is None else nbar, mu,
                np.zeros_like(c0) if cbar is None else cbar, cbar is not None, 0.0,
                np.ones((k, 3)), gain, 2, True, vp_support, *outs)
    return outs, energy, td_mean


def test_search_step_slice_cache() -> None:
    # two steps with the pixels' slices cached give the same moves as without the cache; the
    # cache is valid exactly for the pixels that did not move
    bank, half, light, view, td, irr, obs, w, n_true = _problem()
    start = n_true + np.float32(0.02) * np.array([1, -1, 0], np.float32)
    start /= np.linalg.norm(start, axis=-1, keepdims=True)
    c0 = fit_abundances(design_matrix(start, bank, half, light, view, td, irr), obs, w,
                        channels="gain")
    p = len(start)
    tabs, ok = np.full((p, bank.hjkc().shape[0], 3), np.nan), np.zeros(p, bool)
    level = SearchLevel(np.radians(1), np.radians(10), 3, 3)
    n_a, c_a, n_b, c_b = start, c0, start, c0
    for _ in range(2):
        full = np.zeros(p, bool)
        (n_a, c_a, _, mv_a), *_ = _run(bank, half, light, view, td, irr, obs, w,
                                       candidate_normals(n_a, level), c_a, full, True)
        (n_b, c_b, _, mv_b), *_ = _run(bank, half, light, view, td, irr, obs, w,
                                       candidate_normals(n_b, level), c_b, full, True,
                                       tabs=tabs, tab_ok=ok)
        assert np.array_equal(n_a, n_b) and np.array_equal(c_a, c_b)
        assert np.array_equal(ok, ~mv_b)
    assert mv_a.any() and not mv_a.all()


@pytest.mark.parametrize("gain", [True, False])
def test_search_step_matches_numpy(gain: bool) -> None:
    bank, half, light, view, td, irr, obs, w, n_true = _problem()
    channels = "gain" if gain else "independent"
    start = n_true + np.float32(0.03) * np.array([1, -1, 0], np.float32)
    start /= np.linalg.norm(start, axis=-1, keepdims=True)
    c0 = fit_abundances(design_matrix(start, bank, half, light, view, td, irr), obs, w,
                        channels=channels)
    cand = candidate_normals(start, SearchLevel(np.radians(2), np.radians(20), 3, 3))
    full = np.zeros(len(start), bool)
    (n_out, c_out, cost_out, moved), energy, td_mean = _run(bank, half, light, view, td, irr,
                                                            obs, w, cand, c0, full, gain)
    # the pick equals the argmin of the numpy score (Eq. 6 with the scale refit)
    tabs = bank.pixel_tables(c0, td_mean)
    score = score_candidates(cand, tabs, bank, half, light, view, irr, obs, w, refit="scale")
    best = np.argmin(score / energy[:, None], axis=1)
    assert np.array_equal(n_out, cand[np.arange(len(cand)), best])
    assert np.array_equal(moved, best != 0)
    # the abundance update equals fit_abundances at the picked normal
    b = design_matrix(n_out, bank, half, light, view, td, irr)
    ref = fit_abundances(b, obs, w, x0=c0, channels=channels, n_alt=2)
    assert np.allclose(c_out[moved], ref[moved], rtol=2e-3, atol=1e-5)
    pred = np.einsum("pqkc,pkc->pqc", b, c_out)
    r = np.sum(w[..., None] * (obs - pred) ** 2, axis=(1, 2)) / energy
    assert np.allclose(cost_out[moved], r[moved], rtol=1e-3, atol=1e-7)
    # variable projection: each candidate refitted; the pick is at least as good as the
    # scale-refit pick and the search moves towards the truth
    (n_full, _, cost_full, _), _, _ = _run(bank, half, light, view, td, irr, obs, w, cand, c0,
                                           np.ones(len(start), bool), gain)
    err0 = np.arccos(np.clip(np.sum(start * n_true, -1), -1, 1))
    err1 = np.arccos(np.clip(np.sum(n_full * n_true, -1), -1, 1))
    assert err1.mean() < err0.mean()


def test_search_step_variable_projection_on_the_support() -> None:
    # with vp_support the per-candidate fits use only the exemplars each pixel's fit uses: the
    # picks equal those of the full variable projection on a bank of just those exemplars, and
    # where a fit uses every exemplar, those of the full variable projection
    g, table = _toy_bank()
    bank, half, light, view, td, irr, obs, w, n_true = _problem(seed=5)
    start = n_true + np.float32(0.03) * np.array([1, -1, 0], np.float32)
    start /= np.linalg.norm(start, axis=-1, keepdims=True)
    c0 = fit_abundances(design_matrix(start, bank, half, light, view, td, irr), obs, w,
                        channels="gain")
    cand = candidate_normals(start, SearchLevel(np.radians(2), np.radians(20), 3, 3))
    full = np.ones(len(start), bool)
    sparse = c0.copy()
    sparse[:, 2] = 0
    sparse[:, :2] = np.maximum(sparse[:, :2], 0.05)
    (n_s, c_s, _, mv_s), *_ = _run(bank, half, light, view, td, irr, obs, w, cand, sparse,
                                   full, True, vp_support=True)
    sub = slice_bank(table[:2], g, float(td.max()))
    assert np.array_equal(sub.hjkc(), bank.hjkc()[:, :, :2])
    (n_r, _, _, mv_r), *_ = _run(sub, half, light, view, td, irr, obs, w, cand,
                                 np.ascontiguousarray(sparse[:, :2]), full, True)
    assert np.array_equal(n_s, n_r) and np.array_equal(mv_s, mv_r) and mv_s.any()
    # a pixel that moved is refitted on every exemplar: the dropped one can enter again
    assert np.any(c_s[mv_s, 2] > 0)
    dense = np.maximum(c0, 0.05)
    (n_d, _, _, _), *_ = _run(bank, half, light, view, td, irr, obs, w, cand, dense, full,
                              True, vp_support=True)
    (n_f, _, _, _), *_ = _run(bank, half, light, view, td, irr, obs, w, cand, dense, full,
                              True)
    assert np.array_equal(n_d, n_f)


def test_search_step_priors_pull() -> None:
    bank, half, light, view, td, irr, obs, w, n_true = _problem(seed=3)
    c0 = fit_abundances(design_matrix(n_true, bank, half, light, view, td, irr), obs, w,
                        channels="gain")
    cand = candidate_normals(n_true, SearchLevel(np.radians(3), np.radians(30), 3, 3))
    full = np.zeros(len(n_true), bool)
    flat = np.tile(np.array([0, 0, 1], np.float32), (len(n_true), 1))
    (n_free, *_), _, _ = _run(bank, half, light, view, td, irr, obs, w, cand, c0, full, True)
    (n_pull, *_), _, _ = _run(bank, half, light, view, td, irr, obs, w, cand, c0, full, True,
                              beta=1e3, nbar=flat)
    assert np.mean(n_pull[:, 2]) > np.mean(n_free[:, 2])          # towards the flat neighbours
    (n_tilt, *_), _, _ = _run(bank, half, light, view, td, irr, obs, w, cand, c0, full, True,
                              alpha=1e3)
    assert np.mean(n_tilt[:, 2]) >= np.mean(n_free[:, 2])


@pytest.mark.parametrize("refit", ["none", "scale"])
def test_score_at_matches_score_candidates(refit: str) -> None:
    from uvbrdf.svbrdf.kernel import score_at

    bank, half, light, view, td, irr, obs, w, n_true = _problem(seed=7)
    c0 = fit_abundances(design_matrix(n_true, bank, half, light, view, td, irr), obs, w,
                        channels="gain")
    cand = candidate_normals(n_true, SearchLevel(np.radians(2), np.radians(20), 3, 3))
    td_mean = (np.sum(w * td, axis=1) / np.maximum(w.sum(axis=1), 1)).astype(np.float32)
    ref = score_candidates(cand, bank.pixel_tables(c0, td_mean), bank, half, light, view, irr,
                           obs, w, refit=refit)
    out = np.empty(cand.shape[:2], np.float32)
    score_at(cand, half, light, view, td_mean, irr, obs, w, c0,
             bank.hjkc(), bank.grid.n_theta_d,
             refit == "scale", out)
    scale = np.sum(w[..., None] * obs.astype(np.float64) ** 2, axis=(1, 2))[:, None]
    assert np.allclose(out / scale, ref / scale, atol=2e-5)


def test_prune_at_drops_only_unneeded_eligible_exemplars() -> None:
    """Backward elimination: an eligible exemplar the photos do not need is dropped (the others
    refitted), a needed one and a non-eligible one are kept, and the returned cost is the
    refitted pixel's."""
    from uvbrdf.svbrdf.kernel import fit_at, prune_at

    bank, half, light, view, td, irr, obs, w, n_true = _problem(seed=3, p=12)
    p, k = len(n_true), bank.n_exemplars
    # the truth uses exemplar 0 only; the start adds a small share of exemplar 1
    c_true = np.zeros((p, k, 3), np.float32)
    c_true[:, 0] = 1.0
    obs = np.einsum("pqkc,pkc->pqc", design_matrix(n_true, bank, half, light, view, td, irr),
                    c_true).astype(np.float32)
    c0 = c_true.copy()
    c0[:, 1] = 0.02
    energy = np.sum(w[..., None] * obs.astype(np.float64) ** 2, axis=(1, 2))
    args = (n_true, half, light, view, td, irr, obs, w, energy)
    bv = bank.hjkc()

    def run(eligible: np.ndarray, tol: float):
        c_out, cost = np.empty_like(c0), np.empty(p, np.float32)
        prune_at(*args, c0, bv, bank.grid.n_theta_d, True, 3, eligible, tol, c_out, cost)
        return c_out, cost

    everything = np.ones((p, k), bool)
    c_out, cost = run(everything, 0.5)
    assert np.all(c_out[:, 1] == 0)                      # the unneeded share is gone
    assert np.allclose(c_out[:, 0], 1.0, atol=1e-3)      # the true one refitted, kept
    assert np.all(cost < 1e-6)
    # the same cost as a fit at these abundances
    c_chk, cost_chk = np.empty_like(c0), np.empty(p, np.float32)
    fit_at(*args, c_out, bv, bank.grid.n_theta_d, True, 3, False, c_chk, cost_chk)
    assert np.allclose(cost, cost_chk, atol=1e-7)
    # not eligible: kept as it was
    only0 = np.zeros((p, k), bool)
    only0[:, 0] = True
    c_kept, _ = run(only0, 0.5)
    assert np.allclose(c_kept[:, 1], 0.02)
    # even with zero tolerance: the start's share made the fit worse, dropping it improves it
    c_strict, _ = run(everything, 0.0)
    assert np.all(c_strict[:, 1] == 0)
    # a share the photos do need is kept: the data made of both exemplars
    c_both = c_true.copy()
    c_both[:, 1] = 0.5
    obs2 = np.einsum("pqkc,pkc->pqc", design_matrix(n_true, bank, half, light, view, td, irr),
                     c_both).astype(np.float32)
    e2 = np.sum(w[..., None] * obs2.astype(np.float64) ** 2, axis=(1, 2))
    c_out2, cost2 = np.empty_like(c0), np.empty(p, np.float32)
    prune_at(n_true, half, light, view, td, irr, obs2, w, e2, c_both, bv, bank.grid.n_theta_d,
             True, 3, everything, 0.5, c_out2, cost2)
    assert np.allclose(c_out2[:, :2], c_both[:, :2], atol=1e-3)


def test_design_at_matches_design_matrix() -> None:
    from uvbrdf.svbrdf.kernel import design_at

    bank, half, light, view, td, irr, obs, w, n_true = _problem(seed=5, p=9)
    ref = design_matrix(n_true, bank, half, light, view, td, irr)
    out = np.empty_like(ref)
    design_at(n_true, half, light, view, td, irr, bank.hjkc(), bank.grid.n_theta_d, out)
    assert np.allclose(out, ref, rtol=1e-4, atol=1e-6 * float(np.abs(ref).max()))


def test_pixel_photo_data_matches_stack_geometry() -> None:
    from uvbrdf.capture.stack import AlignedStack
    from uvbrdf.svbrdf.kernel import pixel_photo_data

    rng = np.random.default_rng(5)
    q, h, w = 7, 4, 5
    yy, xx = np.mgrid[:h, :w] * 0.01
    pts = np.stack([xx, yy, 0.002 * rng.normal(size=(h, w))], -1)
    cams = np.column_stack([rng.normal(0, 0.05, (q, 2)), rng.uniform(0.2, 0.4, q)])
    lights = cams + [0.01, 0.0, 0.0]
    axes = -cams / np.linalg.norm(cams, axis=1, keepdims=True)
    inten = rng.uniform(0, 1, (q, h, w, 3)).astype(np.float32)
    inten[2, 1, 3, 0] = np.nan                                   # a non-finite observation
    valid = rng.uniform(size=(q, h, w)) > 0.2
    st = AlignedStack(intensities=inten, valid=valid, world_points=pts, camera_positions=cams,
                      light_positions=lights, light_intensities=rng.uniform(1, 2, (q, 3)),
                      light_axes=axes, pixel_size=0.01, falloff_exponent=2.0, meta={})
    g = st.geometry()
    p = h * w
    out = [np.empty((p, q, 3), np.float32) for _ in range(3)]
    td, irr, obs = np.empty((p, q), np.float32), np.empty((p, q, 3), np.float32), \
        np.empty((p, q, 3), np.float32)
    wv, energy, td_mean = np.empty((p, q), np.float32), np.empty(p), np.empty(p, np.float32)
    pixel_photo_data(pts.reshape(-1, 3), lights, cams, axes, st.light_intensities, 2.0,
                     inten.reshape(q, p, 3), valid.reshape(q, p), out[0], out[1], out[2], td,
                     irr, obs, wv, energy, td_mean)

    def pq(a: np.ndarray) -> np.ndarray:
        return np.moveaxis(a.reshape(q, p, *a.shape[3:]), 0, 1)

    light, view = pq(g.light_dirs), pq(g.view_dirs)
    np.testing.assert_allclose(out[1], light, atol=2e-7)      # float32 rounding
    np.testing.assert_allclose(out[2], view, atol=2e-7)
    s = light.astype(np.float64) + view
    np.testing.assert_allclose(out[0], s / np.linalg.norm(s, axis=-1, keepdims=True), atol=1e-7)
    np.testing.assert_allclose(td, np.arctan2(np.linalg.norm(light - view, axis=-1),
                                              np.linalg.norm(s, axis=-1)), atol=1e-6)
    np.testing.assert_allclose(irr, pq(g.irradiance), rtol=1e-6)
    bad = ~np.all(np.isfinite(pq(inten)), axis=-1)
    w_ref = pq(valid) & ~bad
    np.testing.assert_array_equal(wv, w_ref.astype(np.float32))
    np.testing.assert_array_equal(obs, np.where(bad[..., None], 0, pq(inten)))
    np.testing.assert_allclose(energy, np.sum(w_ref[..., None] * np.nan_to_num(
        pq(inten)).astype(np.float64) ** 2, axis=(1, 2)), rtol=1e-12)
    np.testing.assert_allclose(td_mean, np.sum(w_ref * td, 1) / np.maximum(w_ref.sum(1), 1),
                               atol=1e-6)


@pytest.mark.parametrize("gain", [True, False])
def test_refine_at_recovers_noise_free_normals(gain: bool) -> None:
    """Levenberg-Marquardt with variable projection: from normals 0.5-1.5 deg off, noise-free
    data of the true normals are fitted exactly; a step never raises the cost; pixels without
    data are passed through."""
    from uvbrdf.svbrdf.kernel import fit_at, refine_at

    bank, half, light, view, td, irr, obs, w, n_true = _problem(seed=7, p=20)
    p, k = len(n_true), bank.n_exemplars
    rng = np.random.default_rng(8)
    # one exemplar or a mixture of two; one colour per pixel (gain) or per exemplar
    c_true = np.zeros((p, k, 3), np.float32)
    c_true[:, 0] = rng.uniform(0.5, 1.5, (p, 1))
    c_true[::2, 1] = 0.3
    c_true *= np.array([1.0, 0.8, 0.6]) if gain else rng.uniform(0.5, 1.0, (p, k, 3))
    obs = np.einsum("pqkc,pkc->pqc", design_matrix(n_true, bank, half, light, view, td, irr),
                    c_true).astype(np.float32)
    from uvbrdf.svbrdf.result import perturb_normals

    start = perturb_normals(n_true, np.radians(1.0), seed=9).astype(np.float32)
    energy = np.sum(w[..., None] * obs.astype(np.float64) ** 2, axis=(1, 2))
    energy[3] = 0.0                                        # a pixel without data
    bv = bank.hjkc()
    c0, cost0 = np.empty((p, k, 3), np.float32), np.empty(p, np.float32)
    fit_at(start, half, light, view, td, irr, obs, w, energy, np.zeros_like(c0), bv,
           bank.grid.n_theta_d, gain, 3, True, c0, cost0)
    cost0[3] = 0.123
    n_out, c_out = np.empty_like(start), np.empty_like(c0)
    cost, its = np.empty(p, np.float32), np.empty(p, np.int64)
    refine_at(start, half, light, view, td, irr, obs, w, energy, c0, cost0, bv,
              bank.grid.n_theta_d, gain, 3, 30, 0.0, np.radians(80.0), n_out, c_out, cost, its)
    a, b = n_out.astype(np.float64), n_true.astype(np.float64)
    err = np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, -1)))
    ok = np.arange(p) != 3
    assert np.all(err[ok] < 0.01), err
    assert np.all(cost[ok] <= cost0[ok]) and np.all(cost[ok] < 1e-6)
    assert np.all(its[ok] > 0)
    assert np.array_equal(n_out[3], start[3]) and cost[3] == np.float32(0.123) and its[3] == 0
    # the returned cost is that of the returned normals and abundances
    c_chk, cost_chk = np.empty_like(c0), np.empty(p, np.float32)
    fit_at(n_out, half, light, view, td, irr, obs, w, energy, c_out, bv, bank.grid.n_theta_d,
           gain, 3, False, c_chk, cost_chk)
    assert np.allclose(cost[ok], cost_chk[ok], atol=1e-7)
    # with one iteration allowed every pixel takes at most one step
    refine_at(start, half, light, view, td, irr, obs, w, energy, c0, cost0, bv,
              bank.grid.n_theta_d, gain, 3, 1, 0.0, np.radians(80.0), n_out, c_out, cost, its)
    assert its.max() == 1
