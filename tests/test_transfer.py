"""Recovery options beyond the dictionary's database, the cross-library harness and its CLI."""

from __future__ import annotations

import io
import json
import zipfile

import h5py
import numpy as np
import pytest

from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.models import GGX
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.operators import univariate
from uvbrdf.sampling.priors import (
    ANALYTIC_ALPHAS,
    PRIORS,
    analytic_atoms,
    line_norms,
    seen_norms,
    solve_prior,
    unseen_energy_weights,
)
from uvbrdf.sampling.recover import reconstruct, recover
from uvbrdf.sampling.samples import measure
from uvbrdf.sampling.transfer import (
    cross_library,
    in_database,
    prepare_transfer,
    result_key,
    transfer_table,
)

G = Grid(16, 8, 8)


def _grazing_impostors(targets: np.ndarray, gain: float = 200.0, grid: Grid = G) -> np.ndarray:
    """Atoms equal to each target on the univariate slice that explode at grazing theta_d."""
    th, td, pd = grid.angles()
    bump = gain * (1.0 - np.cos(td)) ** 4
    return np.where(targets >= 0, targets * (1.0 + bump[None, :, None]), -1.0).astype(np.float32)


# ---- the analytic atoms and the weights ------------------------------------------------------
def test_analytic_atoms_span_schlick_fresnel():
    names, T = analytic_atoms(G, (0.2,))
    th, td, pd = G.angles()
    for f0 in (0.04, 0.5, 0.95):
        ggx = GGX(rho_d=0.0, F0=f0, alpha=0.2).eval_angles(th, td, pd)[:, 0]
        comb = f0 * T[1, :, 0] + (1 - f0) * T[2, :, 0]
        up = G.above_horizon()
        assert np.allclose(comb[up], ggx[up], rtol=1e-5, atol=1e-6)
    assert np.all(T[:, ~G.above_horizon()] == 0)
    assert names == ("lambert", "ggx-a0.2-F1", "ggx-a0.2-F0")
    with pytest.raises(UvbrdfError, match="alphas"):
        analytic_atoms(G, (0.0,))


def test_unseen_energy_weights_are_scale_free_and_capped():
    seen = np.array([[1.0, 2.0, 0.5, 0.0]])
    whole = np.array([2.0, 2.0, 4.0, 3.0])
    w = unseen_energy_weights(seen, whole)
    assert np.allclose(unseen_energy_weights(7 * seen, 3 * whole), w)
    assert w[0, 3] == 30.0 and w[0, 2] > w[0, 0] > w[0, 1]
    # the median over the allowed atoms is 1
    assert np.isclose(np.median(unseen_energy_weights(seen[:, :3], whole[:3])), 1.0)


def test_seen_norms_are_the_univariate_slice_for_univariate_samples(ct_library):
    D = ct_library(3, 1, G)
    L = line_norms(D, G)
    S = univariate(G, 5, shape=(2,), rng=0)
    s = seen_norms(S, L)
    sl = np.maximum(D[:, G.univariate_indices()], 0).astype(np.float64)
    assert s.shape == (2, 3, 3)
    assert np.allclose(s[0], np.sqrt((sl**2).sum(1)).T, rtol=1e-5)


# ---- recovery options -------------------------------------------------------------------------
def test_prior_none_is_eq3_and_bad_prior_is_refused(ct_library):
    D = ct_library(6, 2, G)
    S = univariate(G, 8, rng=np.random.default_rng(3))
    y = measure(0.6 * D[1] + 0.3 * D[4], S)
    a = recover(S, y, D, alpha=0.0)
    b = recover(S, y, D, alpha=0.0, prior="none")
    assert np.array_equal(a.coef, b.coef) and a.atoms is None
    with pytest.raises(UvbrdfError, match="prior"):
        recover(S, y, D, prior="magic")


def test_analytic_prior_recovers_a_microfacet_material_outside_the_dictionary(ct_library):
    th, td, pd = G.angles()
    up = G.above_horizon()
    # a metal (F0 = 1: the slice fixes the Fresnel term; F0 < 1 is not identifiable at
    # theta_d = 0, where Schlick's F = F0 + (1 - F0) (1 - cos theta_d)^5 = F0 for every F0)
    truth = np.where(up[:, None], GGX(rho_d=[0.1, 0.2, 0.05], F0=1.0, alpha=ANALYTIC_ALPHAS[6]
                                      ).eval_angles(th, td, pd), -1.0).astype(np.float32)
    D = ct_library(5, 4, G)
    S = univariate(G, 12, rng=np.random.default_rng(0))
    y = measure(truth, S)
    fit = recover(S, y, D, prior="analytic", space="log")
    est = fit.table(D)
    ok = up
    err = np.linalg.norm(est[ok] - truth[ok]) / np.linalg.norm(truth[ok])
    eq3 = reconstruct(recover(S, y, D, alpha=0.0, space="log").coef, D)
    err3 = np.linalg.norm(eq3[ok] - truth[ok]) / np.linalg.norm(truth[ok])
    assert fit.coef.shape == (5 + 21, 3) and np.all(fit.coef[:5] == 0)
    assert err < 1e-3 < err3
    with pytest.raises(UvbrdfError, match="Recovery.table"):
        reconstruct(fit.coef, D)


def test_robust_prior_refuses_grazing_impostors(ct_library):
    """Eq. (3) picks an atom that matches the slice but explodes at grazing; robust does not."""
    targets = ct_library(4, 5, G)
    D = np.concatenate([_grazing_impostors(targets), ct_library(6, 6, G)])
    ok = G.above_horizon()
    worse_eq3, worse_rob = [], []
    for i in range(4):
        S = univariate(G, 10, rng=np.random.default_rng(i))
        y = measure(targets[i], S)
        for prior, out in (("none", worse_eq3), ("robust", worse_rob)):
            est = recover(S, y, D, alpha=0.0, space="log", prior=prior).table(D)
            out.append(np.linalg.norm(est[ok] - targets[i][ok])
                       / np.linalg.norm(targets[i][ok]))
    assert min(worse_eq3) > 1.0          # worse than predicting zero
    assert max(worse_rob) < 0.5


def test_gated_prior_keeps_eq3_when_sane(ct_library):
    D = ct_library(8, 7, G)
    S = univariate(G, 10, rng=np.random.default_rng(1))
    y = measure(0.7 * D[2] + 0.2 * D[5], S)
    gated = recover(S, y, D, alpha=0.0, space="log", prior="gated")
    eq3 = recover(S, y, D, alpha=0.0, space="log")
    # the same problem up to the ridge of the disallowed columns (ill-conditioned: 8 smooth atoms)
    assert np.allclose(gated.coef[:8], eq3.coef, atol=2e-3) and np.all(gated.coef[8:] == 0)
    A = np.ones((1, 3, 2, 4))
    with pytest.raises(UvbrdfError, match="analytic"):
        solve_prior(A, np.ones((1, 3, 2)), "robust", alpha=0.0,
                    allowed=np.ones((1, 3, 4), bool), n_dict=4)


# ---- the harness ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def impostor_setup(ct_library):
    targets = ct_library(5, 8, G)
    D = np.concatenate([_grazing_impostors(targets), ct_library(7, 9, G)])
    return prepare_transfer(D, targets, G, dictionary_label="impostors",
                            target_label="ct")


def test_cross_library_scores_targets_not_atoms(impostor_setup):
    ts = impostor_setup
    res = cross_library(ts, priors=PRIORS, trials=3, n_samples=10, progress=False)
    assert res.names == ts.target_names and res.config["dictionary"] == "impostors"
    for p in PRIORS:
        assert res.errors[result_key("univariate", p)].shape == (5, 3, 3)
    k = res.metrics.index("cosine")
    eq3 = res.errors["univariate"][:, :, k]
    rob = res.errors["univariate+robust"][:, :, k]
    assert (eq3 > 1).mean() > 0.5 and rob.max() < 1.0
    assert res.errors["univariate+gated"][:, :, k].max() < 1.0
    # the dictionary floor is the bound of Eq. (3) with this dictionary
    assert np.all(res.per_material("dictionary-floor") <= res.per_material("univariate") + 1e-9)
    assert "cook-torrance" in res.errors
    tab = transfer_table({"x": res})
    assert "| univariate+robust |" in tab and "%" in tab


def test_in_database_excludes_the_held_out_material(ct_library):
    D = ct_library(6, 10, G)
    D = np.concatenate([D, D[:1] * 1.0001])           # atom 6 = atom 0
    ts = prepare_transfer(D, None, G)
    res = in_database(ts, priors=("none",), trials=2, n_samples=10, baselines=False,
                      progress=False)
    e = res.per_material("univariate")
    assert res.errors["univariate"].shape == (7, 2, 3)
    assert e[0] < 1e-3 and e[6] < 1e-3                 # each recovered by its twin
    assert e[1:6].min() > 1e-3                         # the others cannot use themselves
    with pytest.raises(UvbrdfError, match="no targets"):
        cross_library(ts, progress=False)
    with pytest.raises(UvbrdfError, match="unknown prior"):
        in_database(ts, priors=("nope",), progress=False)


def test_prepare_transfer_checks_grids(ct_library):
    with pytest.raises(UvbrdfError, match="same|grid"):
        prepare_transfer(ct_library(3, 0, G), ct_library(2, 0, Grid(8, 4, 4)), G)


# ---- any Neural-BRDF zip and a user table as targets (library + CLI) --------------------------
def nbrdf_zip(path, n=3, seed=0):
    rng = np.random.default_rng(seed)
    with zipfile.ZipFile(path, "w") as z:
        for i in range(n):
            buf = io.BytesIO()
            with h5py.File(buf, "w") as f:
                shapes = [(6, 8), (8,), (8, 8), (8,), (8, 3), (3,)]
                for j, name in enumerate(("dense_1", "dense_2", "dense_3")):
                    f[f"{name}/{name}/kernel:0"] = rng.normal(0, 0.5, shapes[2 * j]).astype(
                        np.float32)
                    f[f"{name}/{name}/bias:0"] = (rng.normal(-1.0, 0.3, shapes[2 * j + 1])
                                                  .astype(np.float32))
            z.writestr(f"my_nbrdf/mat{i}.h5", buf.getvalue())
    return path


def test_any_nbrdf_zip_loads_and_caches(tmp_path, cache_dir):
    from uvbrdf.library.core import load_nbrdf_zip, load_source

    zp = nbrdf_zip(tmp_path / "other_db.zip")
    lib = load_nbrdf_zip(zp, (8, 4, 4), progress=False)
    assert lib.names == ["mat0", "mat1", "mat2"] and lib.table.shape == (3, 128, 3)
    assert np.all(lib.table[:, Grid(8, 4, 4).above_horizon()] >= 0)
    again = load_source(str(zp), (8, 4, 4), progress=False)
    assert np.array_equal(again.table, lib.table)
    assert list((cache_dir / "libraries").glob("nbrdf-other_db-8x4x4-*.npz"))
    with pytest.raises(UvbrdfError, match="no such Neural-BRDF zip"):
        load_nbrdf_zip(tmp_path / "absent.zip")
    with pytest.raises(UvbrdfError, match="not a library"):
        load_source("nothing-like-this")


def test_cli_cross_library_on_a_zip_and_a_table(tmp_path, cache_dir):
    from uvbrdf.cli.main import main
    from uvbrdf.library.core import load_library

    zp = nbrdf_zip(tmp_path / "other_db.zip", n=4, seed=1)
    out = tmp_path / "res"
    rc = main(["loo", "--library", "synthetic", "--resolution", "8,4,4", "--targets", str(zp),
               "--methods", "univariate", "--priors", "none,robust", "--samples", "6",
               "--trials", "2", "--no-baselines", "--out", str(out), "--no-progress"])
    assert rc == 0
    d = json.loads((out / "transfer_synthetic_to_other_db_8x4x4.json").read_text())
    assert d["cross_library"]["names"] == ["mat0", "mat1", "mat2", "mat3"]
    assert set(d["cross_library"]["errors"]) == {"univariate", "univariate+robust"}
    assert len(d["in_database"]["names"]) == 109
    # a user table as targets, and a mismatched grid refused with a clear message
    syn = load_library("synthetic", (8, 4, 4), progress=False)
    np.savez(tmp_path / "mine.npz", table=syn.table[:3], grid=np.array([8, 4, 4]))
    rc = main(["loo", "--library", str(zp), "--resolution", "8,4,4", "--targets",
               str(tmp_path / "mine.npz"), "--methods", "univariate", "--samples", "6",
               "--trials", "1", "--no-baselines", "--out", str(out), "--no-progress"])
    assert rc == 0 and (out / "transfer_other_db_to_mine_8x4x4.json").is_file()
    np.savez(tmp_path / "coarse.npz", table=np.zeros((2, 4 * 2 * 2, 3), np.float32),
             grid=np.array([4, 2, 2]))
    assert main(["loo", "--library", "synthetic", "--resolution", "8,4,4", "--targets",
                 str(tmp_path / "coarse.npz"), "--no-progress", "--out", str(out)]) == 2
    assert main(["library", str(zp), "--resolution", "8,4,4", "--out", str(out),
                 "--no-progress"]) == 0
    assert (out / "library_other_db_8x4x4.png").is_file()
