"""The leave-one-out harness: metrics, Gram shortcuts, the floor, folds, CV of lambda, results."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_cook_torrance
from scipy.optimize import nnls

from uvbrdf.brdf.grid import Grid
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.loo import BASELINES, budget_sweep, leave_one_out
from uvbrdf.sampling.loo_errors import (
    HEADLINE,
    METRICS,
    coef_errors,
    dictionary_floor,
    gram_errors,
    prepare,
    relative_errors,
)
from uvbrdf.sampling.loo_result import LooResult
from uvbrdf.sampling.recover import reconstruct
from uvbrdf.sampling.samples import bin_cosines

G = Grid(16, 8, 8)


@pytest.fixture(scope="module")
def lib() -> np.ndarray:
    return random_cook_torrance(10, 0, G)


@pytest.fixture(scope="module")
def setup(lib):
    return prepare(lib, G, [f"m{i}" for i in range(len(lib))])


def test_prepare_grams_and_rows(lib, setup):
    rows = np.flatnonzero(G.above_horizon())
    assert np.array_equal(setup.rows, rows)
    ci, co = bin_cosines(G)
    X = np.maximum(lib[:, rows], 0).astype(np.float64)
    for c in range(3):
        assert np.allclose(setup.grams["plain"][c], X[..., c] @ X[..., c].T, rtol=1e-5)
        Xw = X[..., c] * (ci * co)[rows]
        assert np.allclose(setup.grams["cosine"][c], Xw @ Xw.T, rtol=1e-5)


def test_metric_definitions(lib, setup):
    est = lib[3] * 1.5
    e = relative_errors(setup, est, 3)
    assert np.allclose(e[:2], 0.5, atol=1e-6)
    rows = setup.rows
    t = np.maximum(lib[3][rows], 0).astype(np.float64)
    k = setup.cos_w[:, None]
    expect_log = np.linalg.norm(np.log1p(1.5 * t * k) - np.log1p(t * k)) / np.linalg.norm(
        np.log1p(t * k))
    assert np.isclose(e[2], expect_log, rtol=1e-6)
    assert np.allclose(relative_errors(setup, 0 * lib[3], 3), 1.0)
    assert list(METRICS) == ["plain", "cosine", "log"] and HEADLINE == "cosine"


def test_gram_and_streamed_errors_equal_errors_of_reconstructions(lib, setup):
    rng = np.random.default_rng(1)
    coef = rng.uniform(0, 0.4, (6, len(lib), 3)) * (rng.random((6, len(lib), 1)) < 0.4)
    mat = rng.integers(0, len(lib), 6)
    rec = reconstruct(coef, lib)                               # (6, N, 3)
    ref = relative_errors(setup, rec, mat)
    for k, m in enumerate(("plain", "cosine")):
        assert np.allclose(gram_errors(setup, coef, mat, m), ref[:, k], rtol=1e-4)
    assert np.allclose(coef_errors(setup, coef, mat), ref, rtol=1e-4)


def test_dictionary_floor_is_the_leave_one_out_nnls_fit(lib, setup):
    lib2 = lib.copy()
    lib2[4] = 0.6 * lib[1] + 0.3 * lib[7]                        # exactly in the others' span
    lib2[4][~G.above_horizon()] = -1
    s2 = prepare(lib2, G)
    rows = s2.rows
    for space in ("plain", "cosine"):
        c = dictionary_floor(s2, space)
        assert np.all(np.diagonal(c, axis1=0, axis2=1) == 0)      # never uses itself
        w = np.ones(rows.size) if space == "plain" else s2.cos_w
        for m in (0, 4):
            for ch in range(3):
                X = np.maximum(lib2[:, rows, ch], 0).T * w[:, None]
                others = [i for i in range(len(lib2)) if i != m]
                ref, _ = nnls(X[:, others], X[:, m])
                assert np.allclose(c[m, others, ch], ref, atol=1e-6 * max(1, ref.max()))
    e = coef_errors(s2, dictionary_floor(s2, "plain"), np.arange(len(lib2)), ("plain",))
    assert e[4, 0] < 1e-5 and np.all(np.delete(e[:, 0], 4) > 1e-3)


def test_leave_one_out_shapes_reproducibility_and_the_floor_bound(setup):
    kw = dict(methods=("univariate", "bivariate", "isotropic", "optimal"), n_samples=8,
              trials=2, alpha="cv", alpha_grid=(0.0, 1e-3, 1e-2), cv_groups=3, cv_trials=1,
              fit_space="log", progress=False, seed=3)
    res = leave_one_out(setup, **kw)
    M = setup.n_materials
    assert res.methods == ["univariate", "bivariate", "isotropic", "optimal", *BASELINES]
    assert res.errors["univariate"].shape == (M, 2, 3)
    assert res.errors["optimal"].shape == (M, 1, 3)               # deterministic set
    assert res.errors["dictionary-floor"].shape == (M, 1, 3)
    for m, a in res.alphas.items():
        assert a.shape == (M,) and set(a.tolist()) <= {0.0, 1e-3, 1e-2}, m
    # same seed, same numbers
    again = leave_one_out(setup, **kw)
    for m in res.methods:
        assert np.array_equal(res.errors[m], again.errors[m])
    # the floor is the best D c in each linear metric: no sampled method goes below it
    for met in ("plain", "cosine"):
        floor = res.per_material("dictionary-floor", met)
        for m in ("univariate", "bivariate", "isotropic", "optimal"):
            e = res.errors[m][:, :, res.metrics.index(met)]
            assert np.all(e >= floor[:, None] * (1 - 1e-6)), (m, met)
    assert res.timings["total"] > 0 and res.config["n_samples"] == 8


def test_held_out_material_is_never_in_its_dictionary(lib):
    # a library with one duplicated material: each copy is recovered from the other almost
    # exactly, while a unique material (if it could use itself) would be too
    lib2 = np.concatenate([lib[:5], lib[2:3]])
    res = leave_one_out(lib2, G, methods=("bivariate",), n_samples=40, trials=1, alpha=0.0,
                        fit_space="plain", progress=False)
    e = res.per_material("bivariate", "plain")
    floor = res.per_material("dictionary-floor", "plain")
    assert e[2] < 1e-4 and e[5] < 1e-4 and floor[2] < 1e-5
    assert np.all(np.delete(e, [2, 5]) > 1e-3)


def test_cross_validation_never_looks_at_the_held_out_material(lib):
    kw = dict(methods=("univariate",), n_samples=6, trials=2, alpha="cv",
              alpha_grid=(0.0, 1e-3, 1e-2, 1e-1), cv_groups=2, cv_trials=2, baselines=False,
              metrics=("plain", "cosine"), progress=False, seed=1)
    res = leave_one_out(lib, G, **kw)
    from uvbrdf.sampling.loo import _groups

    groups = _groups(len(lib), 2, np.random.default_rng([1, 99]))
    for g in (0, 1):
        inside = np.flatnonzero(groups == g)
        lib2 = lib.copy()
        lib2[inside] = np.where(lib2[inside] >= 0, lib2[inside] * 7.0 + 0.3, lib2[inside])
        res2 = leave_one_out(lib2, G, **kw)
        # the alpha used for group g depends only on the other groups' materials
        assert np.array_equal(res.alphas["univariate"][inside],
                              res2.alphas["univariate"][inside])


def test_fixed_alpha_noise_options_and_spaces(setup):
    base = dict(methods=("univariate",), n_samples=8, trials=2, baselines=False,
                progress=False, metrics=("cosine",))
    r0 = leave_one_out(setup, alpha=1e-3, **base)
    assert np.all(r0.alphas["univariate"] == 1e-3)
    rn = leave_one_out(setup, alpha=1e-3, noise=0.1, **base)
    assert not np.allclose(r0.errors["univariate"], rn.errors["univariate"])
    for kw in (dict(fit_space="cosine"), dict(atom_norm=True), dict(interp="trilinear")):
        r = leave_one_out(setup, alpha=1e-3, **base, **kw)
        assert np.all(np.isfinite(r.errors["univariate"]))


def test_result_summary_markdown_and_json_roundtrip(setup, tmp_path):
    res = leave_one_out(setup, methods=("univariate", "isotropic-grid"), n_samples=6,
                        trials=2, alpha=0.0, progress=False)
    rows = res.summary()
    assert [r["method"] for r in rows] == res.methods
    u = res.per_material("univariate", "cosine")
    assert np.isclose(rows[0]["cosine_median"], np.median(u))
    assert np.isclose(rows[0]["cosine_mean"], u.mean())
    md = res.markdown()
    assert md.count("\n") == len(rows) + 1 and "isotropic-grid" in md
    assert 0.0 <= res.win_rate("univariate", "isotropic-grid") <= 1.0
    p = res.save(tmp_path / "out" / "loo.json")
    back = LooResult.load(p)
    assert back.names == res.names and back.methods == res.methods
    for m in res.methods:
        assert np.allclose(back.errors[m], res.errors[m])
    assert not list((tmp_path / "out").glob("*.partial"))
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(UvbrdfError, match="not a leave-one-out result"):
        LooResult.load(tmp_path / "bad.json")
    with pytest.raises(UvbrdfError, match="no method"):
        res.per_material("hemispherical")


def test_budget_sweep_runs_each_budget(setup):
    out = budget_sweep(setup, (4, 12), methods=("univariate", "bivariate"), trials=2,
                       alpha=0.0, progress=False)
    assert sorted(out) == [4, 12]
    assert out[12].config["n_samples"] == 12
    # with 12 samples the bivariate recovery is better than with 4 (on the median)
    assert (np.median(out[12].per_material("bivariate", "cosine"))
            < np.median(out[4].per_material("bivariate", "cosine")))


def test_bad_inputs(lib, setup):
    with pytest.raises(UvbrdfError, match="shape"):
        prepare(lib[:, :10], G)
    with pytest.raises(UvbrdfError, match="at least 2"):
        prepare(lib[:1], G)
    with pytest.raises(UvbrdfError, match="names"):
        prepare(lib, G, ["a"])
    with pytest.raises(UvbrdfError, match="method"):
        leave_one_out(setup, methods=("spherical",), progress=False)
    with pytest.raises(UvbrdfError, match="fit_space"):
        leave_one_out(setup, fit_space="sqrt", progress=False)
    with pytest.raises(UvbrdfError, match="alpha"):
        leave_one_out(setup, alpha=-1.0, progress=False)
    with pytest.raises(UvbrdfError, match="metric"):
        leave_one_out(setup, metrics=("psnr",), progress=False)


@pytest.mark.shared
def test_merl_nbrdf_leave_one_out_at_coarse_resolution(shared_dir, cache_dir):
    """On the Neural-BRDF MERL library: recovery from 20 samples lies between the dictionary
    floor and predicting zero, and the log-space estimator is better than Eq. (3) in plain
    space with a fixed penalty (the chapter's finding, at a coarse grid)."""
    from uvbrdf.library.core import load_library

    lib = load_library("merl-nbrdf", "coarse", data_dir=shared_dir, progress=False)
    s = prepare(lib.table, lib.grid, lib.names)
    kw = dict(methods=("univariate", "bivariate"), trials=2, baselines=False,
              metrics=("plain", "cosine"), progress=False)
    ref = leave_one_out(s, alpha=1e-3, fit_space="plain", **kw)
    ours = leave_one_out(s, alpha="cv", fit_space="log", cv_trials=1, **kw)
    floor = prepare(lib.table, lib.grid)
    fl = coef_errors(floor, dictionary_floor(floor, "cosine"), np.arange(len(lib)),
                     ("cosine",))[:, 0]
    for m in ("univariate", "bivariate"):
        med = np.median(ours.per_material(m, "cosine"))
        assert np.median(fl) < med < 1.0
        assert med < np.median(ref.per_material(m, "cosine"))


def test_cli_runs_on_a_users_own_table(lib, tmp_path):
    from uvbrdf.cli.main import main

    path = tmp_path / "mine.npz"
    np.savez(path, table=lib, grid=np.array(G.shape), names=np.array([f"x{i}" for i in
                                                                        range(len(lib))]))
    out = tmp_path / "res"
    rc = main(["loo", "--table", str(path), "--methods", "univariate,bivariate", "--samples",
               "6", "--trials", "2", "--alpha", "0.001", "--out", str(out), "--no-progress"])
    assert rc == 0
    res = LooResult.load(out / "loo_mine_16x8x8.json")
    assert res.names[0] == "x0" and res.config["alpha"] == 1e-3
    assert (out / "loo_mine_16x8x8.png").stat().st_size > 1000
    np.savez(tmp_path / "bad.npz", table=lib[:, :5], grid=np.array(G.shape))
    assert main(["loo", "--table", str(tmp_path / "bad.npz"), "--no-progress"]) == 2
