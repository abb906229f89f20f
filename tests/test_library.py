"""Material libraries: the Library type, load_library (synthetic, merl-nbrdf, merl), the cache."""

from __future__ import annotations

import csv
import warnings

import numpy as np
import pytest

import uvbrdf.library.core as libmod
from uvbrdf.brdf.grid import MERL_GRID, Grid, as_grid
from uvbrdf.brdf.tabulated import TabulatedBRDF
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.core import library_cache_path, load_library
from uvbrdf.library.dictionary import Library
from uvbrdf.library.synthetic import TRAITS, definition_hash
from uvbrdf.library.tabulate import MERL_TRAITS, UNLABELLED, tabulate_synthetic

SMALL = Grid(12, 6, 6)


@pytest.fixture
def synth(cache_dir):
    return load_library("synthetic", SMALL, progress=False)


def test_synthetic_shapes_dtype_horizon(synth):
    lib = synth
    assert lib.table.dtype == np.float32
    assert lib.table.shape == (len(lib), SMALL.size, 3)
    assert len(lib.traits) == len(lib) == len(lib.names) >= 90
    above = SMALL.above_horizon()
    assert np.all(lib.table[:, ~above] == -1)
    assert np.all(lib.table[:, above] >= 0)
    assert np.array_equal(lib.measured, np.broadcast_to(above, lib.measured.shape))
    assert np.array_equal(lib.measured_all, above)
    groups = lib.trait_groups()
    assert list(groups) == list(TRAITS)
    assert sorted(i for v in groups.values() for i in v) == list(range(len(lib)))
    for k in ("source", "licence", "citation", "method", "sha256"):
        assert k in lib.provenance
    assert lib.provenance["sha256"] == lib.content_hash()


def test_synthetic_same_bytes_twice(cache_dir):
    a = load_library("synthetic", SMALL, cache=False, progress=False)
    b = load_library("synthetic", SMALL, cache=False, progress=False)
    assert a.table.tobytes() == b.table.tobytes()
    assert a.content_hash() == b.content_hash()


def test_synthetic_table_matches_material_eval(synth):
    from uvbrdf.library.synthetic import synthetic_materials

    mats = synthetic_materials()
    th, td, pd = SMALL.angles()
    above = SMALL.above_horizon()
    for i in (0, 37, len(mats) - 1):
        f = mats[i].eval_angles(th[above], td[above], pd[above])
        assert np.allclose(synth.table[i, above], f, rtol=2e-6, atol=1e-9)
    uni = synth.univariate()
    assert uni.shape == (len(synth), SMALL.n_theta_h, 3)
    thn = SMALL.theta_h_nodes()
    assert np.allclose(uni[5], mats[5].eval_angles(thn, 0 * thn, 0 * thn), rtol=2e-6)


def test_index_subset_without_brdf(synth):
    lib = synth
    name = lib.names[3]
    assert lib.index(name) == 3 and lib.index(-1) == len(lib) - 1
    with pytest.raises(UvbrdfError, match="did you mean"):
        lib.index(name + "x")
    with pytest.raises(UvbrdfError, match="out of range"):
        lib.index(len(lib))
    sub = lib.subset([name, 0])
    assert sub.names == [name, lib.names[0]]
    assert np.array_equal(sub.table[0], lib.table[3])
    assert sub.traits == [lib.traits[3], lib.traits[0]]
    assert sub.provenance["sha256"] == sub.content_hash() != lib.content_hash()
    rest = lib.without([name])
    assert len(rest) == len(lib) - 1 and name not in rest.names
    b = lib.brdf(name)
    assert isinstance(b, TabulatedBRDF) and b.grid == SMALL and b.name == name
    assert np.array_equal(b.values, lib.table[3])
    with pytest.raises(UvbrdfError, match="unique"):
        Library(["a", "a"], np.zeros((2, 8, 3)), Grid(2, 2, 2), [TRAITS[0]] * 2)
    with pytest.raises(UvbrdfError, match="shape"):
        Library(["a"], np.zeros((1, 9, 3)), Grid(2, 2, 2), [TRAITS[0]])


def test_save_load_roundtrip_and_corruption(synth, tmp_path):
    p = synth.save(tmp_path / "lib.npz")
    back = Library.load(p)
    assert back.names == synth.names and back.traits == synth.traits
    assert back.grid == synth.grid and back.table.tobytes() == synth.table.tobytes()
    assert back.provenance["sha256"] == synth.provenance["sha256"]
    assert not list(tmp_path.glob(".*tmp*"))
    (tmp_path / "junk.npz").write_bytes(b"not a zip at all")
    with pytest.raises(UvbrdfError, match="junk.npz"):
        Library.load(tmp_path / "junk.npz")
    # a valid npz whose table does not match its recorded hash
    bad = Library(synth.names, synth.table.copy(), synth.grid, synth.traits,
                  dict(synth.provenance))
    bad.table[0, 0, 0] += 1.0
    bad.save(tmp_path / "bad.npz")
    with pytest.raises(UvbrdfError, match="hash mismatch"):
        Library.load(tmp_path / "bad.npz")


def test_cache_hit_miss_and_rebuild(cache_dir, monkeypatch):
    lib = load_library("synthetic", SMALL, progress=False)           # miss: builds, writes
    files = list((cache_dir / "libraries").glob("synthetic-12x6x6-*.npz"))
    assert len(files) == 1
    assert files[0] == library_cache_path("synthetic", SMALL, libmod._key(
        "synthetic", definition_hash()))
    real = tabulate_synthetic

    def boom(*a, **k):
        raise AssertionError("cache hit expected, but the library was rebuilt")

    monkeypatch.setattr(libmod, "tabulate_synthetic", boom)
    hit = load_library("synthetic", SMALL, progress=False)           # hit: no tabulation
    assert hit.table.tobytes() == lib.table.tobytes()
    # another resolution is another cache entry (a miss)
    with pytest.raises(AssertionError, match="cache hit expected"):
        load_library("synthetic", Grid(6, 3, 3), progress=False)
    # corrupt the cached table bytes: detected, warned, rebuilt
    raw = bytearray(files[0].read_bytes())
    mid = len(raw) // 2
    raw[mid:mid + 64] = bytes(64)
    files[0].write_bytes(bytes(raw))
    calls = []
    monkeypatch.setattr(libmod, "tabulate_synthetic",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    with pytest.warns(UserWarning, match="rebuilding library cache"):
        rebuilt = load_library("synthetic", SMALL, progress=False)
    assert calls == [1]
    assert rebuilt.table.tobytes() == lib.table.tobytes()
    assert Library.load(files[0]).content_hash() == lib.content_hash()
    # a truncated cache file as well
    files[0].write_bytes(files[0].read_bytes()[:1000])
    with pytest.warns(UserWarning, match="rebuilding"):
        again = load_library("synthetic", SMALL, progress=False)
    assert calls == [1, 1] and again.table.tobytes() == lib.table.tobytes()


def test_unknown_names_and_missing_sources(cache_dir, monkeypatch, tmp_path):
    with pytest.raises(UvbrdfError, match="unknown library"):
        load_library("nope", SMALL)
    with pytest.raises(UvbrdfError, match="resolution"):
        load_library("synthetic", "huge")
    monkeypatch.delenv("UVBRDF_DATA_DIR", raising=False)
    monkeypatch.delenv("UVBRDF_MERL_DIR", raising=False)
    with pytest.raises(UvbrdfError, match="uvbrdf fetch merl-nbrdf") as e:
        load_library("merl-nbrdf", SMALL, data_dir=tmp_path)
    assert "d1678c0cc5059f315d3d3284f36f3082787474106d72e3cae41fbad76d8f271a" in str(e.value)
    with pytest.raises(UvbrdfError, match="UVBRDF_MERL_DIR"):
        load_library("merl", SMALL)
    with pytest.raises(UvbrdfError, match="no \\*.binary"):
        load_library("merl", SMALL, data_dir=tmp_path)


# ---------------------------------------------------------------------------------------------
# MERL trait table
# ---------------------------------------------------------------------------------------------
def test_merl_traits_cover_the_100_names(shared_dir):
    names = (shared_dir / "merl_fits" / "materials.txt").read_text().split()
    assert len(names) == 100
    assert sorted(MERL_TRAITS) == sorted(names)
    assert set(MERL_TRAITS.values()) == set(TRAITS)
    counts = {t: sum(v == t for v in MERL_TRAITS.values()) for t in TRAITS}
    assert all(c >= 20 for c in counts.values()), counts
    assert MERL_TRAITS["gold-metallic-paint"] == "metal+metallic-paint"
    assert MERL_TRAITS["pink-felt"] == "fabric+diffuse-paint"
    assert MERL_TRAITS["blue-acrylic"] == "acrylic+plastic"
    for n in names:      # every name containing a family word lands in that family's group
        if "metallic" in n or n in ("chrome", "steel", "brass", "nickel", "aluminium"):
            assert MERL_TRAITS[n] == TRAITS[0], n
        if "fabric" in n or "felt" in n:
            assert MERL_TRAITS[n] == TRAITS[1], n
        if "plastic" in n or "acrylic" in n or "phenolic" in n:
            assert MERL_TRAITS[n] == TRAITS[2], n


# ---------------------------------------------------------------------------------------------
# merl-nbrdf
# ---------------------------------------------------------------------------------------------
@pytest.fixture
def nbrdf_lib(shared_dir, cache_dir, monkeypatch):
    monkeypatch.setenv("UVBRDF_DATA_DIR", str(shared_dir))
    return load_library("merl-nbrdf", "coarse", progress=False)


def test_merl_nbrdf_library(nbrdf_lib, shared_dir):
    lib = nbrdf_lib
    names = (shared_dir / "merl_fits" / "materials.txt").read_text().split()
    assert sorted(lib.names) == sorted(names)
    grid = as_grid("coarse")
    assert lib.table.shape == (100, grid.size, 3) and lib.table.dtype == np.float32
    above = grid.above_horizon()
    assert np.all(lib.table[:, ~above] == -1) and np.all(lib.table[:, above] >= 0)
    assert lib.traits == [MERL_TRAITS[n] for n in lib.names]
    assert "CC-BY-SA-4.0" in lib.provenance["licence"]
    assert "Sztrajman" in lib.provenance["citation"]
    # nodes hold the network values at the node angles
    from uvbrdf.brdf.nbrdf import read_nbrdf_zip

    zp = shared_dir / "merl_fits" / "merl_nbrdf.zip"
    net = read_nbrdf_zip(zp, materials=["gold-metallic-paint"])["gold-metallic-paint"]
    th, td, pd = grid.angles()
    k = np.flatnonzero(above)[::97]
    ref = net.eval_angles(th[k], td[k], pd[k])
    assert np.allclose(lib.table[lib.index("gold-metallic-paint"), k], ref, rtol=1e-5,
                       atol=1e-7)


def test_merl_nbrdf_spot_values(nbrdf_lib, shared_dir):
    rows = [r for r in csv.DictReader(open(shared_dir / "merl_fits" / "spot_values.csv"))
            if r["model"] == "nbrdf"]
    assert len(rows) == 40
    for r in rows:
        b = nbrdf_lib.brdf(r["material"])
        ang = np.radians([float(r["theta_h_deg"]), float(r["theta_d_deg"]),
                          float(r["phi_d_deg"])])
        got = b.eval_angles(*ang, interpolation="trilinear")
        ref = np.array([float(r[c]) for c in ("f_r", "f_g", "f_b")])
        # trilinear between coarse nodes of a smooth network: within ~8 %
        assert np.all(np.abs(np.log(got / ref)) < 0.08), (r, got)


def test_merl_nbrdf_data_dir_argument(shared_dir, cache_dir, monkeypatch):
    monkeypatch.delenv("UVBRDF_DATA_DIR", raising=False)
    lib = load_library("merl-nbrdf", (6, 3, 3), data_dir=shared_dir / "merl_fits",
                       progress=False)
    assert len(lib) == 100


# ---------------------------------------------------------------------------------------------
# merl (.binary files)
# ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def merl_dir(tmp_path_factory):
    from uvbrdf.brdf.merl import write_merl
    from uvbrdf.brdf.models import GGX

    d = tmp_path_factory.mktemp("merl")
    above = MERL_GRID.above_horizon()
    th, td, pd = MERL_GRID.angles()
    vals = {}
    lam = np.full((MERL_GRID.size, 3), -1.0)
    lam[above] = 0.8 / np.pi
    vals["white-paint"] = lam
    ggx = np.full((MERL_GRID.size, 3), -1.0)
    ggx[above] = GGX(rho_d=0.02, F0=(0.9, 0.8, 0.7), alpha=0.15).eval_angles(
        th[above], td[above], pd[above])
    vals["chrome"] = ggx
    own = np.full((MERL_GRID.size, 3), -1.0)
    own[above] = np.array([0.2, 0.3, 0.4]) / np.pi
    vals["my-sample"] = own
    for n, v in vals.items():
        write_merl(d / f"{n}.binary", TabulatedBRDF(MERL_GRID, v, n))
    (d / "broken.binary").write_bytes(b"\x00" * 100)
    return d, vals


def test_merl_library_from_binary_files(merl_dir, cache_dir):
    d, vals = merl_dir
    with pytest.warns(UserWarning, match="broken.binary"):
        lib = load_library("merl", "coarse", data_dir=d, progress=False)
    assert lib.names == ["chrome", "my-sample", "white-paint"]
    assert lib.traits == [TRAITS[0], UNLABELLED, TRAITS[1]]
    assert lib.provenance["skipped"] and "broken.binary" in lib.provenance["skipped"][0]
    g = as_grid("coarse")
    wp = lib.table[lib.index("white-paint")]
    m = np.all(wp >= 0, axis=-1)
    assert m.mean() > 0.5
    assert np.allclose(wp[m], 0.8 / np.pi, rtol=1e-6)
    # box average: each coarse cell is the mean of the measured MERL cells it contains
    src = TabulatedBRDF(MERL_GRID, vals["chrome"].astype(np.float32))
    ref = src.resample(g, "box").values
    assert np.allclose(lib.table[lib.index("chrome")], ref, rtol=1e-5, atol=1e-7)
    # the cache is used the second time (no warning re-emitted: files not re-validated)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = load_library("merl", "coarse", data_dir=d, progress=False)
    assert again.table.tobytes() == lib.table.tobytes()


def test_merl_library_at_merl_resolution_is_identity(merl_dir, cache_dir):
    d, vals = merl_dir
    with pytest.warns(UserWarning):
        lib = load_library("merl", "merl", data_dir=d, cache=False, progress=False)
    v = vals["my-sample"]
    got = lib.table[lib.index("my-sample")]
    m = v[:, 0] >= 0
    assert np.allclose(got[m], v[m], rtol=1e-6)
    assert np.all(got[~m] == -1)


def test_merl_all_invalid_is_an_error(tmp_path, cache_dir):
    (tmp_path / "a.binary").write_bytes(b"\x01" * 12)
    with pytest.warns(UserWarning), pytest.raises(UvbrdfError, match="no valid MERL"):
        load_library("merl", SMALL, data_dir=tmp_path)


def test_merl_cache_follows_the_files(merl_dir, tmp_path, cache_dir):
    import shutil

    from uvbrdf.brdf.merl import write_merl

    d, vals = merl_dir
    own = tmp_path / "own"
    own.mkdir()
    shutil.copy(d / "white-paint.binary", own / "white-paint.binary")
    a = load_library("merl", SMALL, data_dir=own, progress=False)
    v = vals["white-paint"].copy()
    v[v >= 0] = 0.1
    write_merl(own / "white-paint.binary", TabulatedBRDF(MERL_GRID, v, "white-paint"))
    os_stat = (own / "white-paint.binary").stat()
    assert os_stat.st_size == 34_992_012
    b = load_library("merl", SMALL, data_dir=own, progress=False)   # new key: rebuilt
    ma = a.measured[0]
    assert np.allclose(a.table[0, ma], 0.8 / np.pi, rtol=1e-6)
    assert np.allclose(b.table[0, ma], 0.1, rtol=1e-6)
    assert len(list((cache_dir / "libraries").glob("merl-12x6x6-*.npz"))) == 2
