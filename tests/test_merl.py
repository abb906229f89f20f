"""MERL .binary I/O (uvbrdf.brdf.merl): layout, scales, index rules, round trips and bad files."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from uvbrdf.brdf.coords import dirs_to_half_diff, half_diff_to_dirs
from uvbrdf.brdf.grid import MERL_GRID, Grid
from uvbrdf.brdf.merl import (
    MERL_FILE_SIZE,
    MERL_N,
    MERL_SCALE,
    merl_half_diff,
    merl_index,
    merl_lookup,
    read_merl,
    validate_merl_file,
    write_merl,
)
from uvbrdf.brdf.models import CookTorrance, Lambert
from uvbrdf.brdf.tabulated import TabulatedBRDF
from uvbrdf.errors import UvbrdfError

HALF_PI = np.pi / 2


def _analytic(th, td, pd):
    """Lambert + Cook-Torrance (Schlick Fresnel) lobe, coloured."""
    ct = CookTorrance(rho_d=(0.02, 0.03, 0.05), F0=0.5, m=0.3, fresnel="schlick")
    lam = Lambert(albedo=(0.6, 0.3, 0.1))
    return ct.eval_angles(th, td, pd) + lam.eval_angles(th, td, pd)


@pytest.fixture(scope="module")
def analytic_file(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, TabulatedBRDF]:
    """One MERL file written from an analytic model, with extra unmeasured cells."""
    brdf = TabulatedBRDF.from_function(_analytic, MERL_GRID, name="analytic")
    rng = np.random.default_rng(0)
    holes = rng.choice(MERL_N, 5000, replace=False)
    brdf.values[holes] = -1.0 / 1500  # unmeasured, like MERL's raw -1
    path = tmp_path_factory.mktemp("merl") / "analytic.binary"
    write_merl(path, brdf)
    return path, brdf


def _raw_file(path: Path, raw: np.ndarray, header=(90, 90, 180)) -> Path:
    with open(path, "wb") as fh:
        fh.write(np.asarray(header, "<i4").tobytes())
        fh.write(np.asarray(raw, "<f8").tobytes())
    return path


def _sparse_file(path: Path, header=(90, 90, 180), size: int = MERL_FILE_SIZE) -> Path:
    """A file of the right size, all zeros (sparse on disk: cheap), with a given header."""
    with open(path, "wb") as fh:
        fh.truncate(size)
        fh.seek(0)
        fh.write(np.asarray(header, "<i4").tobytes())
    return path


# -- layout ----------------------------------------------------------------------------------


def test_file_size_header_and_channel_major(analytic_file):
    path, brdf = analytic_file
    assert os.path.getsize(path) == 34_992_012 == MERL_FILE_SIZE
    header = np.fromfile(path, dtype="<i4", count=3)
    assert header.tolist() == [90, 90, 180]
    raw = np.fromfile(path, dtype="<f8", offset=12)
    assert raw.size == 3 * 1_458_000
    # channel-major: all red, then all green, then all blue, each divided by its scale
    for c, scale in enumerate((1 / 1500, 1.15 / 1500, 1.66 / 1500)):
        chan = raw[c * MERL_N:(c + 1) * MERL_N]
        np.testing.assert_allclose(chan * scale, brdf.values[:, c], rtol=1e-15, atol=0)
    # unmeasured cells stay negative in the file (raw -1 for the holes)
    assert (raw[:MERL_N][~brdf.measured] < 0).all()


def test_round_trip_exact(analytic_file):
    path, brdf = analytic_file
    back = read_merl(path)
    assert back.grid == MERL_GRID and back.name == "analytic"
    assert back.values.shape == (1_458_000, 3) and back.values.dtype == np.float64
    rel = np.abs(back.values - brdf.values) / np.abs(brdf.values)
    assert rel.max() <= 4 * np.finfo(np.float64).eps
    np.testing.assert_array_equal(back.measured, brdf.measured)
    assert (~back.measured).sum() > 5000  # below-horizon nodes plus the holes
    b32 = read_merl(path, dtype=np.float32, name="x")
    assert b32.values.dtype == np.float32 and b32.name == "x"
    np.testing.assert_allclose(b32.values, brdf.values, rtol=1e-6)
    validate_merl_file(path)  # passes silently on a good file


def test_read_file_evaluates_like_the_model(analytic_file):
    """eval(wi, wo) of the read file approximates the analytic model (trilinear, smooth part)."""
    path, _ = analytic_file
    back = read_merl(path)
    rng = np.random.default_rng(1)
    th = rng.uniform(0.05, 0.9, 2000)
    td = rng.uniform(0.0, 0.6, 2000)
    pd = rng.uniform(-np.pi, np.pi, 2000)
    wi, wo = half_diff_to_dirs(th, td, pd, phi_h=rng.uniform(0, 2 * np.pi, 2000))
    ref = _analytic(th, td, pd)
    got = back.eval(wi, wo, interpolation="trilinear")
    ok = (got > 0).all(axis=-1)  # drop the few random holes
    assert ok.mean() > 0.95
    rel = np.abs(got[ok] - ref[ok]) / ref[ok]
    assert np.median(rel) < 0.01 and rel.max() < 0.15


def test_box_reduction_of_merl_to_medium(analytic_file):
    path, _ = analytic_file
    back = read_merl(path)
    med = back.resample("medium", method="box")
    assert med.grid.shape == (90, 45, 45)
    v = back.grid_values()
    m = back.measured.reshape(90, 90, 180)
    w = np.where(m[..., None], v, 0).reshape(90, 1, 45, 2, 45, 4, 3).sum(axis=(1, 3, 5))
    n = m.reshape(90, 1, 45, 2, 45, 4).sum(axis=(1, 3, 5))
    expect = np.where(n[..., None] > 0, w / np.maximum(n, 1)[..., None], -1.0)
    np.testing.assert_allclose(med.grid_values(), expect, rtol=1e-12)


def test_write_rejects_other_grid_and_bad_arrays(tmp_path):
    small = TabulatedBRDF(Grid(90, 45, 45), np.zeros((182_250, 3)))
    with pytest.raises(UvbrdfError, match=r"resample\(MERL_GRID\)"):
        write_merl(tmp_path / "a.binary", small)
    with pytest.raises(UvbrdfError, match="shape"):
        write_merl(tmp_path / "b.binary", np.zeros((10, 3)))
    with pytest.raises(UvbrdfError, match="does not exist"):
        write_merl(tmp_path / "nope" / "c.binary", np.zeros((MERL_N, 3)))
    assert list(tmp_path.iterdir()) == []


def test_write_is_atomic(tmp_path, monkeypatch):
    """A failed write leaves neither a partial file nor a temporary behind; old file intact."""
    target = tmp_path / "m.binary"
    target.write_bytes(b"old")
    vals = np.zeros((MERL_N, 3))
    vals[7, 1] = np.nan
    with pytest.raises(UvbrdfError, match="NaN"):
        write_merl(target, vals)
    assert target.read_bytes() == b"old"

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        write_merl(target, np.zeros((MERL_N, 3)))
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.binary"]


# -- scales and index rules -----------------------------------------------------------------


def test_known_cells_scales_and_lookups(tmp_path):
    """Raw values at known (i_h, i_d, i_p) come back as value * scale at the matching angles."""
    raw = np.zeros((3, MERL_N))
    cells = [(0, 0, 0), (10, 20, 30), (45, 3, 179), (89, 10, 90), (30, 0, 0)]
    for n, (ih, idd, ip) in enumerate(cells):
        k = ip + 180 * idd + 16200 * ih
        raw[:, k] = (1500.0 * (n + 1), 3000.0 * (n + 1), 4500.0 * (n + 1))
    path = _raw_file(tmp_path / "cells.binary", raw.ravel())
    brdf = read_merl(path)
    for n, (ih, idd, ip) in enumerate(cells):
        expect = (n + 1) * np.array([1.0, 2 * 1.15, 3 * 1.66])
        # angles inside the cell: centre in the warped coordinates
        th = ((ih + 0.5) / 90) ** 2 * HALF_PI
        td = (idd + 0.5) / 90 * HALF_PI
        pd = (ip + 0.5) / 180 * np.pi
        np.testing.assert_allclose(brdf.eval_angles(th, td, pd), expect, rtol=1e-14)
        # the same through directions, with a nonzero phi_h (isotropy)
        wi, wo = half_diff_to_dirs(th, td, pd, phi_h=1.3)
        if wi[2] > 0 and wo[2] > 0:
            np.testing.assert_allclose(brdf.eval(wi, wo), expect, rtol=1e-14)
            ti, pi_ = np.arccos(wi[2]), np.arctan2(wi[1], wi[0])
            to, po = np.arccos(wo[2]), np.arctan2(wo[1], wo[0])
            np.testing.assert_allclose(merl_lookup(brdf, ti, pi_, to, po), expect, rtol=1e-14)
    np.testing.assert_allclose(MERL_SCALE, [1 / 1500, 1.15 / 1500, 1.66 / 1500])
    assert brdf.values[~np.isin(np.arange(MERL_N), [c[2] + 180 * c[1] + 16200 * c[0]
                                                   for c in cells])].max() == 0


def test_sqrt_theta_h_index():
    i = np.arange(90)
    edge = (i / 90) ** 2 * HALF_PI  # = (i/90)^2 * 90 degrees, the lower edge of bin i
    up = ((i + 1e-7) / 90) ** 2 * HALF_PI  # just above the edge
    down = ((i - 1e-7) / 90) ** 2 * HALF_PI  # just below it
    assert (merl_index(up, 0.0, 0.0) // 16200 == i).all()
    assert (merl_index(down[1:], 0.0, 0.0) // 16200 == i[1:] - 1).all()
    assert (MERL_GRID.nearest_index(up, 0.0, 0.0) // 16200 == i).all()
    # exact edges land in bin i or, by one rounding, in bin i-1 (MERL's floor is that fragile)
    got = merl_index(edge, 0.0, 0.0) // 16200
    assert ((got == i) | (got == i - 1)).all()
    assert np.degrees(edge[45]) == pytest.approx(22.5)  # bin 45 starts at 22.5 deg
    # clamping: theta_h <= 0 is bin 0, theta_h >= pi/2 is bin 89; theta_d/phi_d clamp too
    assert int(merl_index(-0.1, 0.0, 0.0)) == 0
    assert int(merl_index(2.0, 0.0, 0.0)) // 16200 == 89
    assert int(merl_index(0.0, 3.0, 0.0)) == 180 * 89
    assert int(merl_index(0.0, 0.0, np.pi)) == 179


def test_phi_d_folding():
    rng = np.random.default_rng(2)
    th = rng.uniform(0.01, 1.5, 500)
    td = rng.uniform(0.0, 1.5, 500)
    pd = rng.uniform(0.001, np.pi - 0.001, 500)
    np.testing.assert_array_equal(merl_index(th, td, pd - np.pi), merl_index(th, td, pd))
    np.testing.assert_array_equal(MERL_GRID.nearest_index(th, td, pd - np.pi),
                                  MERL_GRID.nearest_index(th, td, pd))
    assert int(merl_index(0.0, 0.0, -np.radians(0.5))) == 179
    assert int(merl_index(0.0, 0.0, -np.radians(179.5))) == 0


def test_reference_reader_matches_grid_lookup():
    """MERL's std_coords conversion and index agree with coords + Grid.nearest_index."""
    rng = np.random.default_rng(3)
    n = 20000
    ti, to = rng.uniform(0, 1.45, n), rng.uniform(0, 1.45, n)
    pi_, po = rng.uniform(-np.pi, np.pi, n), rng.uniform(-np.pi, np.pi, n)
    th, ph, td, pd = merl_half_diff(ti, pi_, to, po)

    def vec(t, p):
        return np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1)

    th2, _, td2, pd2 = dirs_to_half_diff(vec(ti, pi_), vec(to, po))
    np.testing.assert_allclose(th, th2, atol=1e-7)
    np.testing.assert_allclose(td, td2, atol=1e-7)
    big = td > 1e-3
    np.testing.assert_allclose(np.cos(pd[big]), np.cos(pd2[big]), atol=1e-6)
    np.testing.assert_allclose(np.sin(pd[big]), np.sin(pd2[big]), atol=1e-6)
    same = merl_index(th, td, pd) == MERL_GRID.nearest_index(th2, td2, pd2)
    assert same.mean() > 0.999  # differences only within ~1e-7 of a bin edge


def test_merl_lookup_returns_negative_unmeasured():
    vals = np.zeros((MERL_N, 3))
    vals[0] = -1.0 / 1500
    got = merl_lookup(vals, 0.3, 0.0, 0.3, np.pi)  # mirror pair: theta_h = 0, theta_d = 0.3
    k = int(merl_index(0.0, 0.3, 0.0))
    assert got.tolist() == vals[k].tolist()
    assert (merl_lookup(vals, 0.0, 0.0, 0.0, 0.0) < 0).all()  # reader keeps negatives
    tab = TabulatedBRDF(MERL_GRID, vals)
    assert (tab.eval([0.0, 0.0, 1.0], [0.0, 0.0, 1.0]) == 0).all()  # eval returns 0 there
    with pytest.raises(UvbrdfError, match="MERL"):
        merl_lookup(TabulatedBRDF(Grid(2, 2, 2), np.zeros((8, 3))), 0, 0, 0, 0)


# -- bad files -------------------------------------------------------------------------------


def test_missing_and_not_a_file(tmp_path):
    missing = tmp_path / "ghost.binary"
    for fn in (read_merl, validate_merl_file):
        with pytest.raises(UvbrdfError, match="ghost.binary.*not found"):
            fn(missing)
    d = tmp_path / "folder.binary"
    d.mkdir()
    with pytest.raises(UvbrdfError, match="folder.binary.*not a file"):
        read_merl(d)


def test_wrong_sizes(tmp_path):
    trunc = tmp_path / "trunc.binary"
    _sparse_file(trunc, size=MERL_FILE_SIZE - 8 * 1000)
    with pytest.raises(UvbrdfError) as e:
        read_merl(trunc)
    msg = str(e.value)
    assert "trunc.binary" in msg and "34,992,012" in msg and "34,984,012" in msg
    assert "truncated" in msg
    big = _sparse_file(tmp_path / "big.binary", size=MERL_FILE_SIZE + 8)
    with pytest.raises(UvbrdfError, match="big.binary.*wrong size"):
        validate_merl_file(big)
    tiny = tmp_path / "tiny.binary"
    tiny.write_bytes(b"")
    with pytest.raises(UvbrdfError, match="tiny.binary.*found 0 bytes"):
        read_merl(tiny)


def test_wrong_header(tmp_path):
    p = _sparse_file(tmp_path / "hdr.binary", header=(90, 90, 360))
    for fn in (read_merl, validate_merl_file):
        with pytest.raises(UvbrdfError, match=r"hdr.binary.*header.*\(90, 90, 360\)"):
            fn(p)
    be = _sparse_file(tmp_path / "bigendian.binary")
    with open(be, "r+b") as fh:
        fh.write(np.asarray((90, 90, 180), ">i4").tobytes())
    with pytest.raises(UvbrdfError, match="bigendian.binary.*header"):
        read_merl(be)


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_inf_values(tmp_path, bad):
    p = _sparse_file(tmp_path / "nan.binary")
    k = 2 * MERL_N + 123  # blue channel, index 123
    with open(p, "r+b") as fh:
        fh.seek(12 + 8 * k)
        fh.write(np.asarray([bad], "<f8").tobytes())
    with pytest.raises(UvbrdfError, match=r"nan.binary.*1 NaN/inf.*channel B at index 123"):
        read_merl(p)
    validate_merl_file(p)  # the cheap check only looks at size and header
