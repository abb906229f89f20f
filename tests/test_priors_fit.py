"""The analytic-fit and ensemble recovery options, their held-out criterion, the honest choice
of the options' parameters and the floors of the cross-library harness."""

from __future__ import annotations

import numpy as np
import pytest

from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.models import GGX
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.operators import univariate
from uvbrdf.sampling.priors import (
    ANALYTIC_ALPHAS,
    PriorParams,
    analytic_atoms,
    fit_microfacet,
    fold_errors,
)
from uvbrdf.sampling.recover import reconstruct, recover
from uvbrdf.sampling.samples import design_matrix, measure
from uvbrdf.sampling.transfer import (
    choice_split,
    choose_parameters,
    cross_library,
    prepare_transfer,
    recommend,
)

G = Grid(24, 8, 8)


def _reads(T: np.ndarray, S) -> np.ndarray:  # noqa: ANN001
    return np.moveaxis(design_matrix(T, S), -1, -3)                    # (..., 3, K, n)


# ---- the log-space microfacet fit ------------------------------------------------------------
def test_fit_microfacet_recovers_two_lobes_and_lambert():
    names, T = analytic_atoms(G)
    i, j = names.index(f"ggx-a{ANALYTIC_ALPHAS[2]:.3g}-F1"), names.index(
        f"ggx-a{ANALYTIC_ALPHAS[7]:.3g}-F1")
    kd = np.array([0.2, 0.1, 0.05])
    truth = kd * T[0] + np.array([0.3, 0.3, 0.3]) * T[i] + np.array([0.5, 0.4, 0.2]) * T[j]
    S = univariate(G, 20, rng=np.random.default_rng(1))
    y = np.moveaxis(S.apply(truth), -1, -2)
    c = fit_microfacet(_reads(T, S), y, S.cosine_weights(), lobes=2)
    assert np.allclose(c[:, 0], kd, atol=1e-6)
    assert np.allclose(c[:, i], 0.3, atol=1e-5) and np.allclose(c[:, j], [0.5, 0.4, 0.2],
                                                                   atol=1e-5)
    assert np.count_nonzero(np.abs(c) > 1e-8) == 9                   # 3 terms x 3 channels
    # one lobe cannot: its fit is worse on the slice
    c1 = fit_microfacet(_reads(T, S), y, S.cosine_weights(), lobes=1)
    assert np.count_nonzero(np.abs(c1[0, 1:]) > 0) <= 2


def test_fit_microfacet_fresnel_rise_is_schlick_with_unit_coverage():
    th, td, pd = G.angles()
    up = G.above_horizon()
    a = ANALYTIC_ALPHAS[5]
    truth = np.where(up[:, None], GGX(rho_d=0.1, F0=0.04, alpha=a).eval_angles(th, td, pd),
                     0.0).astype(np.float32)
    names, T = analytic_atoms(G)
    S = univariate(G, 16, rng=np.random.default_rng(2))
    y = np.moveaxis(S.apply(truth), -1, -2)
    for gamma, b_expect in ((0.0, 0.0), (1.0, 0.96), (0.5, 0.48)):
        c = fit_microfacet(_reads(T, S), y, S.cosine_weights(), lobes=1, fresnel=gamma)
        k = names.index(f"ggx-a{a:.3g}-F1")
        assert np.allclose(c[:, k], 0.04, rtol=1e-4)               # F0: the slice's amplitude
        assert np.allclose(c[:, k + 1], b_expect, rtol=1e-3, atol=1e-9)
    # with the full rise the whole table is the truth (Schlick is linear in F0)
    c = fit_microfacet(_reads(T, S), y, S.cosine_weights(), lobes=1, fresnel=1.0)
    rec = reconstruct(c.T, T)
    assert np.allclose(rec[up], truth[up], rtol=1e-3, atol=1e-6)
    with pytest.raises(UvbrdfError, match="lobes"):
        fit_microfacet(_reads(T, S), y, S.cosine_weights(), lobes=3)
    with pytest.raises(UvbrdfError, match="analytic atoms"):
        fit_microfacet(_reads(T, S)[..., :4], y, S.cosine_weights())


def test_fold_errors_score_only_held_out_samples():
    rng = np.random.default_rng(0)
    A = rng.uniform(0.5, 1.0, (2, 3, 10, 2))
    c_true = np.array([0.4, 0.7])
    y = np.einsum("bckn,n->bck", A, c_true)
    kap = np.ones((2, 10))

    def exact(keep):  # noqa: ANN001, ANN202
        return np.broadcast_to(c_true, (2, 3, 2))

    def mean(keep):  # noqa: ANN001, ANN202 - a model that ignores the columns
        m = y[..., keep].mean(-1) / A[..., keep, 0].mean(-1)
        return np.stack([m, np.zeros_like(m)], -1)

    assert np.allclose(fold_errors(A, y, kap, exact, folds=5), 0.0)
    e = fold_errors(A, y, kap, mean, folds=5)
    assert e.shape == (2,) and np.all(e > 0)
    seen = []

    def record(keep):  # noqa: ANN001, ANN202
        seen.append(np.flatnonzero(~keep).tolist())
        return exact(keep)

    fold_errors(A, y, kap, record, folds=4)
    assert sorted(sum(seen, [])) == list(range(10))                   # each sample once
    assert seen[0] == [0, 4, 8]


def test_prior_params_are_checked():
    assert PriorParams().to_dict()["members"] == ["none", "robust", "fit"]
    for bad in (dict(fresnel=1.5), dict(gate=0.0), dict(folds=1), dict(members=("select",)),
                dict(members=("magic",))):
        with pytest.raises(UvbrdfError, match="PriorParams"):
            PriorParams(**bad)


# ---- the options through recover() -----------------------------------------------------------
def test_fit_prior_uses_only_analytic_atoms_and_select_picks_by_held_out_error(ct_library):
    D = ct_library(6, 3, G)
    th, td, pd = G.angles()
    up = G.above_horizon()
    S = univariate(G, 20, rng=np.random.default_rng(4))
    # a target that is a dictionary atom: Eq. (3) fits held-out samples exactly
    y = measure(D[2], S)
    fit = recover(S, y, D, prior="fit", space="log")
    assert np.all(fit.coef[:6] == 0) and fit.coef.shape == (6 + 21, 3)
    sel = recover(S, y, D, prior="select", space="log", alpha=0.0)
    eq3 = recover(S, y, D, prior="hybrid", space="log", alpha=0.0)     # none, in the same columns
    none = recover(S, y, D, space="log", alpha=0.0)
    assert np.allclose(sel.coef[:6], none.coef, atol=1e-9) and np.all(sel.coef[6:] == 0)
    assert eq3.coef.shape == sel.coef.shape
    # a microfacet target with grazing-impostor atoms: the analytic fit wins the held-out test
    truth = np.where(up[:, None], GGX(rho_d=[0.1, 0.2, 0.05], F0=1.0, alpha=ANALYTIC_ALPHAS[4]
                                      ).eval_angles(th, td, pd), -1.0).astype(np.float32)
    noise = np.random.default_rng(5).uniform(0.5, 2.0, (6, G.size, 3)).astype(np.float32)
    D2 = np.where(up[None, :, None], noise * 0.3, -1.0).astype(np.float32)
    y2 = measure(truth, S)
    sel2 = recover(S, y2, D2, prior="select", space="log", alpha=0.0)
    fit2 = recover(S, y2, D2, prior="fit", space="log")
    assert np.allclose(sel2.coef, fit2.coef)
    err = np.linalg.norm(fit2.table(D2)[up] - truth[up]) / np.linalg.norm(truth[up])
    assert err < 1e-3


# ---- the honest choice of parameters and the floors -------------------------------------------
@pytest.fixture(scope="module")
def small_transfer(ct_library):
    D = ct_library(8, 6, G)
    T = ct_library(6, 7, G)
    return D, T


def test_choose_parameters_never_reads_the_report_half(small_transfer):
    D, T = small_transfer
    grid = (("robust", {"robust_alpha": (1e-4, 1e-2)}), ("fit", {"fresnel": (0.0, 1.0)}))
    kw = dict(trials=1, n_samples=8, grid=grid)
    ts = prepare_transfer(D, T, G)
    p1, rep = choose_parameters(ts, **kw)
    choose, report = choice_split(6)
    assert rep["materials"] == [ts.target_names[i] for i in choose]
    assert len(rep["stages"]) == 2 and len(rep["stages"][0]["scores"]) == 2
    # replace the report half by anything: the choice cannot change
    T2 = T.copy()
    T2[report] = np.where(T[report] >= 0, T[report][::-1] * 3.0 + 1.0, -1.0)
    p2, rep2 = choose_parameters(prepare_transfer(D, T2, G), **kw)
    assert p1 == p2 and rep["stages"] == rep2["stages"]
    # in-database: the targets are not used at all
    q1, r1 = choose_parameters(ts, on="in-database", **kw)
    q2, _ = choose_parameters(prepare_transfer(D, T2, G), on="in-database", **kw)
    assert q1 == q2 and r1["materials"] == list(ts.dictionary_names)
    with pytest.raises(UvbrdfError, match="split"):
        choose_parameters(ts, on="test-set")


def test_cross_library_floors_params_and_reused_baselines(small_transfer):
    D, T = small_transfer
    ts = prepare_transfer(D, T, G)
    pp = PriorParams(robust_alpha=1e-2, lobes=1)
    res = cross_library(ts, priors=("none", "robust", "fit"), trials=2, n_samples=10,
                        progress=False, params=pp)
    assert res.config["params"]["robust_alpha"] == 1e-2
    k = res.metrics.index("cosine")
    fl = res.errors["dictionary-floor"][..., k]
    fla = res.errors["dictionary+analytic-floor"][..., k]
    assert np.all(fla <= fl + 1e-9) and np.any(fla < fl - 1e-6)
    for m in ("univariate", "univariate+robust", "univariate+fit"):
        assert np.all(res.errors[m][..., k] >= fla - 1e-6)       # nothing beats the floor
    again = cross_library(ts, priors=("none",), trials=2, n_samples=10, progress=False,
                          baselines=res)
    assert np.array_equal(again.errors["cook-torrance"], res.errors["cook-torrance"])
    assert np.array_equal(again.errors["univariate"], res.errors["univariate"])
    other = prepare_transfer(D, T[:3], G)
    with pytest.raises(UvbrdfError, match="other materials"):
        cross_library(other, priors=("none",), trials=1, n_samples=10, progress=False,
                      baselines=res)


def test_recommend_chooses_on_the_given_rows_only(small_transfer):
    D, T = small_transfer
    ts = prepare_transfer(D, T, G)
    res = cross_library(ts, priors=("none", "robust", "fit"), trials=1, n_samples=10,
                        progress=False, baselines=False, params=PriorParams(lobes=1))
    choose, report = choice_split(ts.n_targets)
    best, score = recommend(res, choose, options=("none", "robust", "fit"))
    k = res.metrics.index("cosine")
    meds = {p: np.median(res.errors["univariate" if p == "none" else f"univariate+{p}"]
                         [choose, :, k].mean(1)) for p in ("none", "robust", "fit")}
    assert best == min(meds, key=meds.get) and np.isclose(score, meds[best])
    with pytest.raises(UvbrdfError, match="material row"):
        recommend(res, [])
    with pytest.raises(UvbrdfError, match="no 'bivariate'"):
        recommend(res, choose, method="bivariate")


def test_cli_cross_library_chooses_parameters_on_the_split(tmp_path, cache_dir):
    import json

    from uvbrdf.cli.main import main
    from uvbrdf.library.core import load_library

    syn = load_library("synthetic", (8, 4, 4), progress=False)
    np.savez(tmp_path / "mine.npz", table=syn.table[::20] * 0.7, grid=np.array([8, 4, 4]))
    out = tmp_path / "res"
    rc = main(["loo", "--library", "synthetic", "--resolution", "8,4,4", "--targets",
               str(tmp_path / "mine.npz"), "--methods", "univariate", "--priors",
               "none,fit", "--samples", "6", "--trials", "1", "--no-baselines",
               "--choose", "split", "--out", str(out), "--no-progress"])
    assert rc == 0
    d = json.loads((out / "transfer_synthetic_to_mine_8x4x4.json").read_text())
    assert d["choice"]["on"] == "split" and len(d["choice"]["materials"]) == 3
    assert d["cross_library"]["config"]["params"] == d["choice"]["params"]
    assert set(d["cross_library"]["errors"]) == {"univariate", "univariate+fit"}
