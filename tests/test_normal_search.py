"""Candidate normals / the search schedule, slice bank and the Eq. (6) cost."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.brdf.grid import Grid
from uvbrdf.common.metrics import angular_error
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.search import (
    DEFAULT_SCHEDULE,
    PAPER_SCHEDULE,
    SearchLevel,
    candidate_normals,
    design_matrix,
    fit_abundances,
    make_schedule,
    normal_angles,
    score_candidates,
    slice_bank,
)


def test_schedule_is_the_papers() -> None:
    t = np.degrees([lv.t_theta for lv in PAPER_SCHEDULE])
    p = np.degrees([lv.t_phi for lv in PAPER_SCHEDULE])
    assert t[0] == pytest.approx(5.0) and t[-1] == pytest.approx(0.1)
    assert p[0] == pytest.approx(50.0) and p[-1] == pytest.approx(1.0)
    assert np.all(np.diff(t) < 0) and np.all(np.diff(p) < 0)
    with pytest.raises(UvbrdfError):
        make_schedule((1.0, 2.0), (3.0,))
    # the search's default leaves the paper's last level to the refinement
    assert DEFAULT_SCHEDULE == PAPER_SCHEDULE[:-1]


def test_candidates_respect_thresholds() -> None:
    n0 = np.array([[np.sin(0.2), 0.0, np.cos(0.2)], [0.0, 0.0, 1.0]])
    level = SearchLevel(np.radians(2.0), np.radians(20.0), 5, 5)
    cand = candidate_normals(n0, level)
    assert np.allclose(np.linalg.norm(cand, axis=-1), 1, atol=1e-6)
    assert np.allclose(cand[:, 0], n0, atol=1e-6)
    th, ph = normal_angles(cand[0])
    th0, ph0 = normal_angles(n0[0])
    assert np.all(np.abs(th - th0) <= level.t_theta + 1e-6)
    dphi = np.angle(np.exp(1j * (ph - ph0)))
    assert np.all(np.abs(dphi) <= level.t_phi + 1e-6)
    # at the pole every azimuth is reachable, tilts up to T_theta
    th1, ph1 = normal_angles(cand[1])
    assert th1.max() == pytest.approx(level.t_theta, abs=1e-6)
    assert np.ptp(np.unwrap(np.sort(ph1[th1 > 1e-6]))) > np.pi


def _toy_bank() -> tuple[Grid, np.ndarray]:
    from uvbrdf.brdf.models import CookTorrance, Lambert

    g = Grid(32, 8, 8)
    th, td, pd = g.angles()
    mats = [Lambert(albedo=(0.6, 0.4, 0.3)), CookTorrance(rho_d=0.05, F0=0.5, m=0.2),
            CookTorrance(rho_d=0.2, F0=0.1, m=0.4)]
    above = g.above_horizon()
    table = np.stack([np.where(above[:, None], m.eval_angles(th, td, pd), -1) for m in mats])
    return g, table.astype(np.float32)


def _toy_capture(n_pix: int = 30, q: int = 40, seed: int = 0):
    rng = np.random.default_rng(seed)
    cam = np.stack([rng.uniform(-0.12, 0.12, q), rng.uniform(-0.12, 0.12, q),
                    rng.uniform(0.2, 0.35, q)], -1)
    lig = cam + [0.01, 0, 0]
    pts = np.stack([rng.uniform(-0.02, 0.02, n_pix), rng.uniform(-0.02, 0.02, n_pix),
                    np.zeros(n_pix)], -1)
    lv = lig[None] - pts[:, None]
    vv = cam[None] - pts[:, None]
    r = np.linalg.norm(lv, axis=-1)
    light = (lv / r[..., None]).astype(np.float32)
    view = (vv / np.linalg.norm(vv, axis=-1, keepdims=True)).astype(np.float32)
    half = light + view
    half /= np.linalg.norm(half, axis=-1, keepdims=True)
    td = np.arctan2(np.linalg.norm(light - view, axis=-1), np.linalg.norm(light + view, axis=-1))
    irr = np.repeat((1.0 / r**2)[..., None], 3, -1).astype(np.float32)
    return half.astype(np.float32), light, view, td.astype(np.float32), irr


def test_score_is_minimal_at_the_true_normal() -> None:
    g, table = _toy_bank()
    half, light, view, td, irr = _toy_capture()
    bank = slice_bank(table, g, float(td.max()))
    rng = np.random.default_rng(3)
    tilt = rng.uniform(0, 0.15, 30)
    az = rng.uniform(0, 2 * np.pi, 30)
    n_true = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)],
                      -1).astype(np.float32)
    c = rng.random((30, 3, 3)).astype(np.float32)
    b = design_matrix(n_true, bank, half, light, view, td, irr)
    obs = np.einsum("pqkc,pkc->pqc", b, c)
    w = np.ones(obs.shape[:2], np.float32)
    cand = candidate_normals(n_true, SearchLevel(np.radians(2), np.radians(20), 3, 3))
    tabs = bank.pixel_tables(c, td.mean(axis=1))
    for refit in ("none", "scale"):
        cost = score_candidates(cand, tabs, bank, half, light, view, irr, obs, w, refit=refit)
        assert np.all(np.argmin(cost, axis=1) == 0)
        assert np.all(cost[:, 0] < 1e-3 * np.sum(obs**2, axis=(1, 2)))
    # and the abundance fit recovers c exactly at the true normal (Eq. 7)
    c_fit = fit_abundances(b, obs, w)
    assert np.allclose(c_fit, c, atol=1e-4)
    # the slice bank reproduces the full table where phi_d does not matter (theta_d = 0)
    th = np.linspace(0, 1.2, 7)
    from uvbrdf.capture.shading import eval_table

    ref = eval_table(table, g, th, 0.0, 0.0)
    assert np.allclose(bank.eval(th, np.zeros_like(th)), ref, rtol=1e-5, atol=1e-7)
    assert angular_error(cand[:, 0], n_true).max() < 1e-6


def test_slice_bank_bad_table() -> None:
    with pytest.raises(UvbrdfError):
        slice_bank(np.zeros((2, 10, 3)), Grid(4, 2, 2), 0.01)


def test_peak_normals_and_per_pixel_thresholds() -> None:
    from uvbrdf.svbrdf.search import peak_normals

    half, light, view, td, irr = _toy_capture(n_pix=20, q=60, seed=5)
    rng = np.random.default_rng(1)
    tilt = rng.uniform(0, 0.2, 20)
    az = rng.uniform(0, 2 * np.pi, 20)
    n_true = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], -1)
    # a Lambertian plus a Gaussian lobe in theta_h, collocated-like capture
    cos_h = np.einsum("px,pqx->pq", n_true, half)
    th = np.arccos(np.clip(cos_h, -1, 1))
    shade = np.clip(np.einsum("px,pqx->pq", n_true, light), 0, None)
    y = (0.3 + 2.0 * np.exp(-th**2 / (2 * 0.08**2))) * shade
    obs = (y[..., None] * irr).astype(np.float32)
    est = peak_normals(half, irr, obs, np.ones(y.shape, np.float32))
    err = np.degrees(angular_error(est, n_true))
    # a starting point for the search: well inside the first threshold (5 deg) and far closer
    # than the flat normal (the diffuse + lobe mixture is not exactly quadratic in log I)
    assert err.mean() < 0.45 * np.degrees(tilt).mean() and err.max() < 6.0, err
    # no data: flat
    assert np.allclose(peak_normals(half, irr, obs, np.zeros(y.shape, np.float32)),
                       [0, 0, 1])
    # per-pixel thresholds: candidate spread follows each pixel's own T_theta
    n0 = np.tile([0.0, np.sin(0.2), np.cos(0.2)], (2, 1))
    c = candidate_normals(n0, SearchLevel(np.radians(5), np.radians(1e-6), 3, 1),
                          t_theta=np.radians([1.0, 4.0]), t_phi=np.zeros(2))
    spread = np.degrees(np.arccos(np.clip(np.einsum("pcx,px->pc", c, n0), -1, 1))).max(axis=1)
    assert np.allclose(spread, [1.0, 4.0], atol=1e-3)
