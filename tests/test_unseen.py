"""Unseen materials: clusters, leave-one-cluster-out, the safe option, its recommendation, the
theta_d bands, the span check and ``uvbrdf recover``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.models import GGX
from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.bands import band_energy_ratios, band_errors, band_grams
from uvbrdf.sampling.clusters import library_clusters, merl_family, table_clusters
from uvbrdf.sampling.operators import univariate
from uvbrdf.sampling.priors import PriorParams, analytic_atoms, solve_prior
from uvbrdf.sampling.recover import fit_weights
from uvbrdf.sampling.samples import design_matrix, measure
from uvbrdf.sampling.span import span_check
from uvbrdf.sampling.transfer import (
    in_database,
    leave_one_cluster_out,
    prepare_transfer,
    recommend_option,
)

G = Grid(16, 8, 8)


def _families(ct_library):  # noqa: ANN001, ANN202
    """Three families of Cook-Torrance materials (sharp, medium, broad lobes), 4 each."""
    from uvbrdf.brdf.models import CookTorrance

    th, td, pd = G.angles()
    up = G.above_horizon()
    rng = np.random.default_rng(3)
    out, labels = [], []
    for fam, m, rho, f0 in (("sharp", 0.08, 0.02, 0.8), ("medium", 0.25, 0.1, 0.2),
                            ("broad", 0.6, 0.4, 0.04)):
        for _ in range(4):
            ct = CookTorrance(rho_d=rho * rng.uniform(0.8, 1.2, 3), F0=f0 * rng.uniform(0.8, 1.2),
                              m=m * rng.uniform(0.9, 1.1))
            out.append(np.where(up[:, None], ct.eval_angles(th, td, pd), -1.0))
            labels.append(fam)
    return np.stack(out).astype(np.float32), tuple(labels)


def test_merl_families_cover_every_merl_name():
    from uvbrdf.library.tabulate import MERL_TRAITS

    fam = {n: merl_family(n) for n in MERL_TRAITS}
    assert None not in fam.values() and len(set(fam.values())) == 9
    assert fam["gold-metallic-paint2"] == "metallic-paints" and fam["gold-paint"] == \
        "metallic-paints"
    assert fam["specular-red-phenolic"] == fam["blue-acrylic"] == "phenolics+acrylics"
    assert fam["ipswich-pine-221"] == "woods" and fam["neoprene-rubber"] == "rubbers"
    assert merl_family("my-own-sample") is None


def test_table_clusters_separate_families_and_fall_back(ct_library):
    T, labels = _families(ct_library)
    k = table_clusters(T, G, 3)
    # each family in one cluster, and the three clusters distinct
    assert {tuple(k[i:i + 4]) for i in (0, 4, 8)} == {(0,) * 4, (1,) * 4, (2,) * 4}
    lab, how = library_clusters([f"m{i}" for i in range(12)], T, G, n_clusters=3)
    assert how == "k-means" and len(set(lab)) == 3
    with pytest.raises(UvbrdfError, match="n_clusters"):
        table_clusters(T, G, 13)


def test_leave_one_cluster_out_holds_out_the_whole_family(ct_library):
    T, labels = _families(ct_library)
    ts = prepare_transfer(T, None, G, dictionary_names=[f"m{i}" for i in range(12)])
    kw = dict(priors=("none", "safe"), trials=2, n_samples=8, progress=False,
              metrics=("cosine",))
    indb = in_database(ts, **kw)
    loco = leave_one_cluster_out(ts, labels, **kw)
    assert loco.config["kind"] == "leave-one-cluster-out" and loco.config["clusters"] == \
        list(labels)
    # fewer atoms to choose from: the whole-table floor can only rise, and it does for some
    f_in = indb.per_material("dictionary-floor")
    f_out = loco.per_material("dictionary-floor")
    assert np.all(f_out >= f_in - 1e-9) and np.any(f_out > f_in + 1e-3)
    # with a label per material (no two share a cluster) it is the leave-one-out
    one = leave_one_cluster_out(ts, [f"c{i}" for i in range(12)], **kw)
    assert np.allclose(one.errors["univariate"], indb.errors["univariate"])
    with pytest.raises(UvbrdfError, match="cluster labels"):
        leave_one_cluster_out(ts, labels[:5], **kw)
    with pytest.raises(UvbrdfError, match="single cluster"):
        leave_one_cluster_out(ts, ["x"] * 12, **kw)


def test_theta_d_bands_split_the_cosine_error(ct_library):
    T, labels = _families(ct_library)
    ts = prepare_transfer(T[:6], T[6:], G)
    res = in_database(ts, priors=("none", "fit"), trials=2, n_samples=8, progress=False,
                      metrics=("cosine",), baselines=False, bands=(0.0, 30.0, 60.0, 90.0))
    b = res.config["theta_d_bands"]
    assert b["edges_deg"] == [0.0, 30.0, 60.0, 90.0]
    for key in ("univariate", "univariate+fit"):
        e = np.asarray(b["errors"][key])                       # (materials, trials, bands)
        assert e.shape == (6, 2, 3)
        assert np.allclose((e ** 2).sum(-1), res.errors[key][:, :, 0] ** 2, rtol=1e-5)
        # the energy ratio of a band is off 1 by at most its error (triangle inequality)
        r = np.asarray(b["energy_ratios"][key])
        assert r.shape == (6, 2, 3) and np.all(r > 0)
        own = np.einsum("kcmm->mk", band_grams(ts.setup, (0.0, 30.0, 60.0, 90.0))
                        [:, :, :6, :6])                                 # (6, bands)
        share = np.sqrt(own / own.sum(1, keepdims=True))[:, None, :]
        assert np.all(np.abs(r - 1) * share <= e + 1e-6)
    bg = band_grams(ts.setup, (0.0, 45.0, 90.0))
    with pytest.raises(UvbrdfError, match="band_energy_ratios"):
        band_energy_ratios(bg, np.zeros((1, 5, 3)), [0])
    assert np.allclose(bg.sum(0), ts.setup.grams["cosine"])
    c = np.zeros((1, ts.setup.n_materials, 3))
    assert np.allclose(band_errors(ts.setup, bg, c, [0]) ** 2 @ np.ones(2), 1.0)


def _problem(target, D, K=12, seed=0):  # noqa: ANN001, ANN202
    """solve_prior's inputs for one univariate recovery of ``target`` with atoms ``D``."""
    S = univariate(G, K, rng=np.random.default_rng(seed))
    An = analytic_atoms(G)[1]
    full = np.concatenate([np.maximum(D, 0), An])
    y = measure(target, S)
    Araw = design_matrix(full, S)                                      # (K, n, 3)
    w = fit_weights(S, y, "log")
    A = np.moveaxis(Araw * w[:, None, :], -1, 0)[None]
    yw = np.moveaxis(y * w, -1, 0)[None]
    raw = (np.moveaxis(Araw, -1, 0)[None], np.moveaxis(y, -1, 0)[None], S.cosine_weights()[None])
    X = full.astype(np.float64) * np.where(G.above_horizon(), 1.0, 0.0)[None, :, None]
    Gram = np.einsum("ikc,jkc->cij", X, X)
    from uvbrdf.sampling.priors import line_norms, seen_norms
    from uvbrdf.sampling.samples import bin_cosines

    ci, co = bin_cosines(G)
    lines = line_norms(full, G, np.where(G.above_horizon(), ci * co, 0.0))
    return dict(A=A, y=yw, raw=raw, energy_gram=Gram, n_dict=D.shape[0],
                seen=seen_norms(S, lines)[None], whole=np.sqrt(lines.sum(1)).T,
                allowed=np.ones((1, 3, full.shape[0]), bool))


def test_safe_moves_to_the_fit_when_eq3_does_not_fit_its_samples(ct_library):
    """Per recovery: a dictionary that cannot explain the samples hands most of Eq. (3)'s
    share to the analytic members; a target inside the span keeps most of it."""
    th, td, pd = G.angles()
    up = G.above_horizon()[:, None]
    target = np.where(up, GGX(rho_d=0.05, F0=0.9, alpha=0.05).eval_angles(th, td, pd), -1.0)
    flat = np.where(up, np.full((G.size, 3), 1.0 / np.pi), -1.0)[None].astype(np.float32)
    pp = PriorParams(safe_power=1.0)
    p = _problem(target, np.concatenate([flat, 0.5 * flat]))
    cache: dict = {}
    solve_prior(p["A"], p["y"], "safe", alpha=0.0, params=pp, cache=cache,
                **{k: v for k, v in p.items() if k not in ("A", "y")})
    w = cache["safe:weights"][0]
    assert cache["none:held-out"].item() > 10.0 * cache["fit:held-out"].item()
    assert w[0] < 0.1 and w[1] > 0.4 and np.isclose(w.sum(), 1.0)
    D = ct_library(6, 1, G)
    p2 = _problem(0.7 * D[2] + 0.3 * D[4], D)
    cache2: dict = {}
    c = solve_prior(p2["A"], p2["y"], "safe", alpha=0.0, params=pp, cache=cache2,
                    **{k: v for k, v in p2.items() if k not in ("A", "y")})
    w2 = cache2["safe:weights"][0]
    assert w2[0] > 1.0 / 3.0 and w2[0] >= w2[1] and np.all(c >= 0)


def _safe_from(c0, cf, cr, h0, hf, pp, hr=None):  # noqa: ANN001, ANN202
    """``safe`` of one problem whose members and held-out errors are given (identity Gram,
    4 samples: the floor of the held-out errors is 3 * 4 * 1e-4)."""
    n = c0.shape[-1]
    cache = {"none": c0, "fit": cf, "robust": cr, "none:held-out": np.array([h0]),
             "fit:held-out": np.array([hf]), "robust:held-out": np.array([hf if hr is None
                                                                            else hr])}
    raw = (np.zeros((1, 3, 4, n)), np.zeros((1, 3, 4)), np.ones((1, 4)))
    c = solve_prior(np.zeros((1, 3, 4, n)), np.zeros((1, 3, 4)), "safe", alpha=0.0,
                    allowed=np.ones((1, 3, n), bool), n_dict=1, raw=raw, params=pp,
                    energy_gram=np.broadcast_to(np.eye(n), (3, n, n)), cache=cache)
    return c, cache


def test_safe_weights_follow_the_held_out_errors():
    """Each member's share is max(h, floor)^-kappa, normalised: equal thirds at kappa = 0,
    inverse held-out errors at kappa = 1, and no preference below the floor."""
    e = np.eye(3)[None, None].repeat(3, axis=1)[:, :, 0]                # (1, 3, 3) unit rows
    c0, cf, cr = (np.roll(e, k, axis=-1) for k in range(3))           # equal energies
    c, cache = _safe_from(c0, cf, cr, 4.0, 1.0, PriorParams(safe_power=0.0))
    assert np.allclose(c, (c0 + cf + cr) / 3) and np.allclose(cache["safe:weights"], 1 / 3)
    c, cache = _safe_from(c0, cf, cr, 4.0, 1.0, PriorParams(safe_power=1.0), hr=2.0)
    w = np.array([0.25, 1.0, 0.5]) / 1.75
    assert np.allclose(cache["safe:weights"][0], w)
    assert np.allclose(c, w[0] * c0 + w[1] * cf + w[2] * cr)
    c, cache = _safe_from(c0, cf, cr, 4.0, 1.0, PriorParams(safe_power=0.5))
    assert np.allclose(cache["safe:weights"][0], np.array([0.5, 1.0, 1.0]) / 2.5)
    # both below the floor of fitting their samples: equal shares, however large the ratio
    c, cache = _safe_from(c0, cf, cr, 1e-4, 0.0, PriorParams(safe_power=1.0), hr=1e-6)
    assert np.allclose(c, (c0 + cf + cr) / 3)


def test_safe_caps_each_member_at_the_least_energetic_one():
    """A member carrying more than safe_gate times the least energetic member's energy is
    scaled down to it, even when two members explode together (the median of the three would
    explode with them)."""
    e = np.eye(3)[None, None].repeat(3, axis=1)[:, :, 0]
    c0, cf, cr = 5.0 * e, 4.0 * np.roll(e, 1, axis=-1), np.roll(e, 2, axis=-1)
    pp = PriorParams(safe_power=0.0, safe_gate=1.2)
    c, _ = _safe_from(c0, cf, cr, 1.0, 1.0, pp)
    assert np.allclose(c, (1.2 * e + 1.2 * np.roll(e, 1, axis=-1) + cr) / 3)
    # the least energetic member is the reference whichever it is
    c, _ = _safe_from(0.5 * e, cf, 2.0 * cr, 1.0, 1.0, pp)
    assert np.allclose(c, (0.5 * e + 0.6 * np.roll(e, 1, axis=-1)
                           + 0.6 * np.roll(e, 2, axis=-1)) / 3)
    with pytest.raises(UvbrdfError, match="safe_power"):
        PriorParams(safe_power=-1.0)


def test_choose_safe_candidate_is_safe_first_then_in_database():
    from uvbrdf.sampling.transfer import SAFE_TOLERANCE, choose_safe_candidate

    # the most accurate in-database candidate loses when it fails out of cluster
    assert choose_safe_candidate([0.0, SAFE_TOLERANCE, 2 * SAFE_TOLERANCE],
                                 [0.55, 0.53, 0.49], [0.6, 0.6, 0.6]) == 1
    # none within the tolerance: the fewest failures, then the out-of-cluster median
    assert choose_safe_candidate([0.02, 0.01, 0.01], [0.4, 0.5, 0.6], [0.5, 0.7, 0.6]) == 2
    with pytest.raises(UvbrdfError, match="per candidate"):
        choose_safe_candidate([0.0], [0.5, 0.6], [0.5])


def test_choose_parameters_on_cluster_ranks_safe_by_the_declared_rule(ct_library):
    from uvbrdf.sampling.transfer import choose_parameters, choose_safe_candidate

    T, labels = _families(ct_library)
    ts = prepare_transfer(T, None, G, dictionary_names=[f"m{i}" for i in range(12)])
    grid = (("safe", {"safe_gate": (1.0, 1.3), "safe_power": (0.0, 1.0)}),)
    pp, rep = choose_parameters(ts, on="cluster", grid=grid, trials=1, n_samples=8,
                                clusters=labels)
    st = rep["stages"][-1]
    assert len(st["in_database"]) == len(st["scores"]) == 4 and "in-database" in st["rule"]
    best = choose_safe_candidate(st["worse_than_zero"], st["in_database"], st["scores"])
    assert st["chosen"] == st["candidates"][best]
    assert (pp.safe_gate, pp.safe_power) == (st["chosen"]["safe_gate"],
                                             st["chosen"]["safe_power"])


def test_safe_is_never_worse_than_zero_on_grazing_impostors(ct_library):
    """Atoms that match the targets' collocated slice and explode at grazing: Eq. (3) fails
    on most trials, the safe option on none."""
    targets = ct_library(4, 8, G)
    th, td, pd = G.angles()
    bump = 200.0 * (1.0 - np.cos(td)) ** 4
    imp = np.where(targets >= 0, targets * (1.0 + bump[None, :, None]), -1.0).astype(np.float32)
    ts = prepare_transfer(np.concatenate([imp, ct_library(6, 9, G)]), targets, G)
    from uvbrdf.sampling.transfer import cross_library

    res = cross_library(ts, priors=("none", "safe"), trials=3, n_samples=10, progress=False,
                        metrics=("cosine",), baselines=False)
    assert (res.errors["univariate"] > 1).mean() > 0.5
    assert (res.errors["univariate+safe"] > 1).mean() == 0.0


def test_recommend_option_is_safe_first_then_median():
    from uvbrdf.sampling.loo_result import LooResult

    e = {"univariate": np.array([[[0.3], [0.3]], [[0.3], [1.2]]]),     # best median, one fail
         "univariate+fit": np.array([[[0.5], [0.5]], [[0.6], [0.6]]]),
         "univariate+safe": np.array([[[0.4], [0.45]], [[0.5], [0.5]]])}
    r = LooResult(("a", "b"), ("cosine",), e, config={"dictionary": "lib",
                                                      "clusters": ["x", "y"]})
    rec = recommend_option(r)
    assert rec["option"] == "safe" and rec["worse_than_zero"] == 0.0
    assert rec["scores"]["none"]["worse_than_zero"] == 0.25
    assert "leave-one-cluster-out inside lib, 2 clusters" in rec["line"]
    assert rec["line"].startswith("recommended: safe") and "Eq. (3) there" in rec["line"]
    assert recommend_option(r, options=("none",))["option"] == "none"
    with pytest.raises(UvbrdfError, match="no 'univariate' rows"):
        recommend_option(r, options=("gated",))


def test_span_check_warns_only_for_materials_outside_the_span(ct_library):
    T, labels = _families(ct_library)
    S = univariate(G, 16, rng=np.random.default_rng(2))
    inside = span_check(S, measure(0.5 * T[1] + 0.5 * T[2], S), T, labels)
    assert not inside.unseen and "WARNING" not in inside.message()
    assert inside.out_of_cluster.shape == (12,)
    # out-of-cluster residuals exceed the in-database ones on the median
    assert np.median(inside.out_of_cluster) > np.median(inside.in_database)
    th, td, pd = G.angles()
    odd = np.where(G.above_horizon()[:, None],
                   GGX(rho_d=0.5, F0=0.02, alpha=0.01).eval_angles(th, td, pd)
                   + GGX(rho_d=0.0, F0=0.5, alpha=0.9).eval_angles(th, td, pd), -1.0)
    far = span_check(S, measure(odd, S), T, labels)
    assert far.unseen and "looks unseen" in far.message() and far.percentile > 50


def test_recover_cli_writes_a_table_and_refuses_bad_input(tmp_path, ct_library):
    from uvbrdf.cli.main import main
    from uvbrdf.library.core import read_table_npz

    T, labels = _families(ct_library)
    lib = tmp_path / "lib.npz"
    np.savez(lib, table=T, grid=np.array(G.shape), names=np.array([f"m{i}" for i in range(12)]))
    S = univariate(G, 15, rng=np.random.default_rng(4))
    y = measure(T[5], S)
    csv = tmp_path / "s.csv"
    csv.write_text("theta_h_deg,r,g,b\n" + "".join(
        f"{np.degrees(t)},{a},{b},{c}\n" for t, (a, b, c) in zip(S.theta_h, y, strict=True)))
    out = tmp_path / "rec.npz"
    assert main(["recover", str(csv), "--library", str(lib), "--out", str(out),
                 "--no-progress"]) == 0
    rec = read_table_npz(out)
    assert rec.table.shape == (1, G.size, 3) and rec.grid == G and np.isfinite(rec.table).all()
    assert main(["recover", str(csv), "--library", str(lib), "--out", str(out), "--prior",
                 "none", "--no-progress"]) == 2                 # an existing output is refused
    assert main(["recover", str(csv), "--library", str(lib), "--out", str(out), "--prior",
                 "none", "--no-progress", "--force"]) == 0      # ... and replaced with --force
    bad = tmp_path / "bad.csv"
    bad.write_text("theta_h_deg,r,g\n1,2,3\n")
    for argv in (["recover", str(bad), "--library", str(lib), "--out", str(out)],
                 ["recover", str(tmp_path / "none.csv"), "--library", str(lib)],
                 ["recover", str(csv), "--library", str(lib), "--out", str(tmp_path / "x.txt")],
                 ["recover", str(csv), "--library", str(lib), "--theta-d", "95",
                  "--out", str(out)]):
        assert main(argv) == 2
    few = tmp_path / "few.csv"
    few.write_text("theta_h_deg,r,g,b\n1,0.1,0.1,0.1\n2,0.1,0.1,0.1\n")
    assert main(["recover", str(few), "--library", str(lib), "--out", str(out)]) == 2
    assert not (tmp_path / "x.txt").exists()


def test_loo_targets_prints_and_records_the_recommendation(tmp_path, ct_library, capsys):
    from uvbrdf.cli.main import main

    T, labels = _families(ct_library)
    np.savez(tmp_path / "dict.npz", table=T, grid=np.array(G.shape))
    np.savez(tmp_path / "tg.npz", table=ct_library(3, 5, G), grid=np.array(G.shape))
    out = tmp_path / "res"
    rc = main(["loo", "--table", str(tmp_path / "dict.npz"), "--targets",
               str(tmp_path / "tg.npz"), "--methods", "univariate", "--samples", "8",
               "--trials", "1", "--no-baselines", "--out", str(out), "--no-progress"])
    assert rc == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("recommended:")]
    assert len(lines) == 1 and "leave-one-cluster-out" in lines[0]
    d = json.loads((out / "transfer_dict_to_tg_16x8x8.json").read_text())
    assert d["recommended"]["option"] in ("none", "robust", "safe")
    assert d["recommended"]["line"] == lines[0]
    assert d["leave_one_cluster_out"]["config"]["kind"] == "leave-one-cluster-out"
