"""Neural-BRDF networks (uvbrdf.brdf.nbrdf): forward pass, stacking, the zip reader and its
errors."""

from __future__ import annotations

import csv
import io
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest

from uvbrdf.brdf.coords import dirs_to_half_diff, half_diff_to_dirs
from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.nbrdf import (
    NBRDFNetwork,
    nbrdf_inputs,
    read_nbrdf_h5,
    read_nbrdf_zip,
    stack_networks,
)
from uvbrdf.errors import UvbrdfError


def _random_weights(rng, h1=21, h2=21, scale=0.5):
    return (rng.normal(0, scale, (6, h1)), rng.normal(0, scale, h1),
            rng.normal(0, scale, (h1, h2)), rng.normal(0, scale, h2),
            rng.normal(0, scale, (h2, 3)), rng.normal(-0.5, scale, 3))


def _reference_forward(weights, th, td, pd):
    """The network written out in float64, point by point (independent of nbrdf_inputs)."""
    w1, b1, w2, b2, w3, b3 = (np.asarray(a, np.float64) for a in weights)
    out = []
    for a, b, c in zip(th, td, pd, strict=True):
        x = np.array([np.sin(a), 0.0, np.cos(a),
                      np.sin(b) * np.cos(c), np.sin(b) * np.sin(c), np.cos(b)])
        y1 = np.maximum(0, x @ w1 + b1)
        y2 = np.maximum(0, y1 @ w2 + b2)
        out.append(np.exp(y2 @ w3 + b3) - 1)
    return np.array(out)


def _write_h5(path_or_buf, weights, nesting="keras", layer_names=True):
    with h5py.File(path_or_buf, "w") as f:
        names = ["dense_1", "dense_2", "dense_3"]
        if layer_names:
            f.attrs["layer_names"] = np.array([n.encode() for n in names + ["lambda_1"]])
        for i, n in enumerate(names):
            g = f"{n}/{n}" if nesting == "keras" else f"model_weights/{n}/{n}"
            f[f"{g}/kernel:0"] = np.asarray(weights[2 * i], np.float32)
            f[f"{g}/bias:0"] = np.asarray(weights[2 * i + 1], np.float32)


def _h5_bytes(weights, **kw) -> bytes:
    buf = io.BytesIO()
    _write_h5(buf, weights, **kw)
    return buf.getvalue()


@pytest.fixture(scope="module")
def shared_networks(shared_dir: Path) -> dict[str, NBRDFNetwork]:
    return read_nbrdf_zip(shared_dir / "merl_fits" / "merl_nbrdf.zip")


# -- forward pass ----------------------------------------------------------------------------


def test_inputs_follow_the_paper():
    x = nbrdf_inputs(0.3, 0.4, 1.1, dtype=np.float64)
    np.testing.assert_allclose(x, [np.sin(0.3), 0, np.cos(0.3), np.sin(0.4) * np.cos(1.1),
                                   np.sin(0.4) * np.sin(1.1), np.cos(0.4)])
    assert nbrdf_inputs(np.zeros((4, 5)), 0.0, 0.0).shape == (4, 5, 6)


def test_forward_matches_reference_and_clips():
    rng = np.random.default_rng(0)
    w = _random_weights(rng)
    net = NBRDFNetwork("r", w)
    th, td = rng.uniform(0, 1.5, 300), rng.uniform(0, 1.5, 300)
    pd = rng.uniform(0, 2 * np.pi, 300)
    ref = _reference_forward(net.weights, th, td, pd)
    got = net.eval_angles(th, td, pd, chunk=64)
    assert got.dtype == np.float32 and got.shape == (300, 3)
    assert (ref < 0).mean() > 0.05  # the random net does undershoot ...
    np.testing.assert_allclose(got, np.maximum(ref, 0), rtol=2e-5, atol=2e-6)  # ... clipped
    assert (got >= 0).all()


def test_eval_directions_and_horizon():
    rng = np.random.default_rng(1)
    net = NBRDFNetwork("r", _random_weights(rng, scale=0.3))
    th, td = rng.uniform(0, 1.4, 400), rng.uniform(0, 1.4, 400)
    pd, ph = rng.uniform(-np.pi, np.pi, 400), rng.uniform(0, 2 * np.pi, 400)
    wi, wo = half_diff_to_dirs(th, td, pd, ph)
    got = net.eval(wi, wo)
    th2, _, td2, pd2 = dirs_to_half_diff(wi, wo)
    above = (wi[:, 2] > 0) & (wo[:, 2] > 0)
    assert 0.2 < above.mean() < 0.95
    np.testing.assert_allclose(got[above], net.eval_angles(th2, td2, pd2)[above], rtol=1e-5)
    assert (got[~above] == 0).all()


def test_bad_weight_shapes():
    rng = np.random.default_rng(2)
    w = list(_random_weights(rng))
    w[2] = np.zeros((20, 21))
    with pytest.raises(UvbrdfError, match="unexpected weight shapes"):
        NBRDFNetwork("bad", tuple(w))
    with pytest.raises(UvbrdfError, match="6 arrays"):
        NBRDFNetwork("bad", tuple(w[:4]))


# -- stacks ----------------------------------------------------------------------------------


def test_stack_equals_individual_networks():
    rng = np.random.default_rng(3)
    nets = [NBRDFNetwork(f"m{i}", _random_weights(rng, scale=0.4)) for i in range(7)]
    st = stack_networks(nets)
    assert st.names == [f"m{i}" for i in range(7)] and len(st) == 7
    th, td = rng.uniform(0, 1.5, (50, 40)), rng.uniform(0, 1.5, (50, 40))
    pd = rng.uniform(0, np.pi, (50, 40))
    all_ = st.eval_angles(th, td, pd)
    assert all_.shape == (7, 50, 40, 3) and all_.dtype == np.float32
    for i, n in enumerate(nets):
        np.testing.assert_allclose(all_[i], n.eval_angles(th, td, pd), rtol=1e-5, atol=1e-7)
    g = Grid(10, 8, 8)
    tab = st.tabulate(g)
    for i in (0, 6):
        single = nets[i].tabulate(g)
        np.testing.assert_allclose(tab[i], single.values, rtol=1e-5, atol=1e-7)
        np.testing.assert_array_equal(tab[i] >= 0, single.measured[:, None].repeat(3, 1))
    out = np.zeros((7, g.size, 3), np.float32)
    assert st.tabulate(g, out=out) is out
    with pytest.raises(UvbrdfError, match="out must have shape"):
        st.tabulate(g, out=np.zeros((7, 5, 3), np.float32))
    np.testing.assert_array_equal(st.network("m3").weights[4], nets[3].weights[4])
    with pytest.raises(UvbrdfError, match="no material"):
        st.network("nope")
    other = NBRDFNetwork("x", _random_weights(rng, h1=10))
    with pytest.raises(UvbrdfError, match="different layer shapes"):
        stack_networks(nets + [other])


# -- reading ---------------------------------------------------------------------------------


def _zip(path: Path, members: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as z:
        for k, v in members.items():
            z.writestr(k, v)
    return path


def test_read_synthetic_zip_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    wa, wb = _random_weights(rng), _random_weights(rng)
    p = _zip(tmp_path / "n.zip", {
        "merl_nbrdf/zeta.h5": _h5_bytes(wa),
        "merl_nbrdf/alpha.h5": _h5_bytes(wb, nesting="model", layer_names=False),
        "merl_nbrdf/alpha.json": b"{}",
        "merl_nbrdf/npy/alpha_b1.npy": b"ignored",
        "merl_nbrdf/npy/deep.h5": b"ignored: deeper than one folder",
    })
    nets = read_nbrdf_zip(p)
    assert list(nets) == ["alpha", "zeta"]
    for net, w in ((nets["zeta"], wa), (nets["alpha"], wb)):
        for a, b in zip(net.weights, w, strict=True):
            np.testing.assert_array_equal(a, np.asarray(b, np.float32))
    assert list(read_nbrdf_zip(p, materials=["zeta"])) == ["zeta"]
    with pytest.raises(UvbrdfError, match="no network for \\['beta'\\]"):
        read_nbrdf_zip(p, materials=["beta"])
    # a single .h5 file on disk
    _write_h5(tmp_path / "one.h5", wa)
    one = read_nbrdf_h5(tmp_path / "one.h5", "one")
    np.testing.assert_array_equal(one.weights[2], np.asarray(wa[2], np.float32))


def test_read_errors_name_the_problem(tmp_path):
    with pytest.raises(UvbrdfError, match="ghost.zip.*not found"):
        read_nbrdf_zip(tmp_path / "ghost.zip")
    (tmp_path / "dir.zip").mkdir()
    with pytest.raises(UvbrdfError, match="dir.zip.*folder"):
        read_nbrdf_zip(tmp_path / "dir.zip")
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"this is not a zip file at all")
    with pytest.raises(UvbrdfError, match="junk.zip.*not a valid zip"):
        read_nbrdf_zip(junk)
    empty = _zip(tmp_path / "empty.zip", {"readme.txt": b"hi"})
    with pytest.raises(UvbrdfError, match="empty.zip.*no <material>.h5"):
        read_nbrdf_zip(empty)
    rng = np.random.default_rng(5)
    w = list(_random_weights(rng))
    w[0] = rng.normal(size=(5, 21))  # wrong input width
    shapes = _zip(tmp_path / "shapes.zip", {"merl_nbrdf/odd.h5": _h5_bytes(w)})
    with pytest.raises(UvbrdfError, match=r"shapes.zip:merl_nbrdf/odd.h5.*weight shapes"):
        read_nbrdf_zip(shapes)
    garbage = _zip(tmp_path / "garbage.zip", {"merl_nbrdf/broken.h5": b"\x89HDF garbage"})
    with pytest.raises(UvbrdfError, match=r"garbage.zip:merl_nbrdf/broken.h5.*HDF5"):
        read_nbrdf_zip(garbage)
    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        f["dense_1/dense_1/kernel:0"] = np.zeros((6, 21), np.float32)
    two = _zip(tmp_path / "two.zip", {"merl_nbrdf/short.h5": buf.getvalue()})
    with pytest.raises(UvbrdfError, match=r"merl_nbrdf/short.h5.*3 dense layers"):
        read_nbrdf_zip(two)
    # a corrupt member (bad CRC) in an otherwise valid zip
    good = _zip(tmp_path / "crc.zip", {"merl_nbrdf/c.h5": _h5_bytes(_random_weights(rng))})
    data = bytearray(good.read_bytes())
    i = data.find(b"HDF") + 200
    data[i] ^= 0xFF
    good.write_bytes(bytes(data))
    with pytest.raises(UvbrdfError, match=r"crc.zip:merl_nbrdf/c.h5"):
        read_nbrdf_zip(good)


# -- the real networks -----------------------------------------------------------------------


@pytest.mark.shared
def test_real_zip_has_100_materials(shared_dir, shared_networks):
    names = (shared_dir / "merl_fits" / "materials.txt").read_text().split()
    assert list(shared_networks) == sorted(names) and len(names) == 100
    assert all(n.weights[2].shape == (21, 21) for n in shared_networks.values())


@pytest.mark.shared
def test_spot_values(shared_dir, shared_networks):
    """NBRDF values of spot_values.csv (8 materials x 5 geometries) to ~1e-4 relative."""
    with open(shared_dir / "merl_fits" / "spot_values.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r["model"] == "nbrdf"]
    assert len(rows) == 40
    ang = np.radians([[float(r[k]) for k in ("theta_h_deg", "theta_d_deg", "phi_d_deg")]
                      for r in rows])
    ref = np.array([[float(r[k]) for k in ("f_r", "f_g", "f_b")] for r in rows])
    got = np.stack([shared_networks[r["material"]].eval_angles(*a)
                    for r, a in zip(rows, ang, strict=True)])
    rel = np.abs(got - ref) / ref
    assert rel.max() < 1e-4, f"max relative error {rel.max():.2e}"
    # and the stacked evaluator gives the same numbers
    st = stack_networks(shared_networks)
    all_ = st.eval_angles(ang[:, 0], ang[:, 1], ang[:, 2])
    idx = [st.names.index(r["material"]) for r in rows]
    rel_st = np.abs(all_[idx, np.arange(40)] - ref) / ref
    assert rel_st.max() < 1e-4


@pytest.mark.shared
def test_real_tabulation_is_plausible(shared_networks):
    """All 100 materials on a coarse grid: finite, non-negative above the horizon."""
    st = stack_networks(shared_networks)
    g = Grid(45, 30, 30)
    tab = st.tabulate(g)
    above = g.above_horizon()
    assert tab.shape == (100, g.size, 3)
    assert np.isfinite(tab).all()
    assert (tab[:, above] >= 0).all() and (tab[:, ~above] == -1).all()
    # the specular peak: theta_h = 0 beats theta_h ~ 45 deg on the univariate slice for metals
    i = st.names.index("nickel")
    uni = tab[i, g.univariate_indices()]
    assert (uni[0] > 100 * uni[30]).all()


def test_blas_threads_restored():
    """The single-threaded-BLAS section restores numpy's OpenBLAS thread count (or is a no-op)."""
    from uvbrdf.brdf.nbrdf import _openblas_thread_api, _single_threaded_blas

    api = _openblas_thread_api()
    if api is None:
        pytest.skip("numpy's BLAS is not a findable OpenBLAS; nothing to restore")
    get, _ = api
    before = get()
    with _single_threaded_blas():
        assert get() == 1
    rng = np.random.default_rng(6)
    NBRDFNetwork("r", _random_weights(rng)).eval_angles(np.zeros(10), 0.0, 0.0)
    assert get() == before
    with pytest.raises(RuntimeError), _single_threaded_blas():
        raise RuntimeError("inside")
    assert get() == before
