"""Synthetic samples (uvbrdf.capture.simulator.scene): relief, normals, material maps, presets,
determinism."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from uvbrdf.brdf import models
from uvbrdf.brdf.grid import Grid
from uvbrdf.capture.simulator.scene import (
    SCENE_PRESETS,
    Scene,
    default_scene,
    make_scene,
    normals_from_height,
    pick_materials,
    specularity,
    text_mask,
)
from uvbrdf.errors import UvbrdfError


@dataclass
class SmallLibrary:
    names: list[str]
    table: np.ndarray
    grid: Grid


@pytest.fixture(scope="module")
def lib() -> SmallLibrary:
    g = Grid(16, 8, 8)
    th, td, pd = g.angles()
    mats = {
        "chalk": models.Lambert(albedo=(0.8, 0.8, 0.75)),
        "felt": models.Lambert(albedo=(0.2, 0.3, 0.6)),
        "satin": models.CookTorrance(rho_d=0.1, F0=0.3, m=0.35),
        "plastic": models.GGX(rho_d=0.3, F0=0.04, alpha=0.15),
        "chrome": models.CookTorrance(rho_d=0.01, F0=0.9, m=0.05),
        "paint": models.BlinnPhong(rho_d=0.4, rho_s=0.1, n=80.0),
    }
    table = np.stack([m.eval_angles(th, td, pd) for m in mats.values()]).astype(np.float32)
    return SmallLibrary(list(mats), table, g)


@pytest.mark.parametrize("preset", sorted(SCENE_PRESETS))
def test_presets_are_deterministic_and_valid(lib, preset) -> None:
    a = make_scene(preset, lib, size_mm=60, resolution=96, seed=3)
    b = make_scene(preset, lib, size_mm=60, resolution=96, seed=3)
    for f in ("height", "normals", "abundances"):
        assert getattr(a, f).tobytes() == getattr(b, f).tobytes(), f
    assert a.material_names == b.material_names
    assert len(a.material_names) == SCENE_PRESETS[preset][1]
    assert a.shape == (96, 96) and a.pixel_size == pytest.approx(60e-3 / 96)
    assert np.all(a.abundances >= 0)
    np.testing.assert_allclose(a.abundances.sum(-1), 1.0, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(a.normals, axis=-1), 1.0, atol=1e-5)
    assert set(a.material_names) <= set(lib.names)


def test_seeds_change_the_scene(lib) -> None:
    a = make_scene("default", lib, size_mm=60, resolution=96, seed=1)
    b = make_scene("default", lib, size_mm=60, resolution=96, seed=2)
    assert not np.array_equal(a.height, b.height)


def test_normals_from_height_match_analytic_gradient() -> None:
    s = 0.5e-3
    h, w = 64, 80
    x = (np.arange(w) + 0.5) * s - w * s / 2
    y = h * s / 2 - (np.arange(h) + 0.5) * s
    xx, yy = np.meshgrid(x, y)
    # a smooth bump: h = A exp(-(x^2 + y^2) / (2 sigma^2)), analytic gradient
    a, sig = 1e-3, 4e-3
    hf = a * np.exp(-(xx**2 + yy**2) / (2 * sig**2))
    hx = -xx / sig**2 * hf
    hy = -yy / sig**2 * hf
    expect = np.stack([-hx, -hy, np.ones_like(hf)], -1)
    expect /= np.linalg.norm(expect, axis=-1, keepdims=True)
    got = normals_from_height(hf, s)
    ang = np.degrees(np.arccos(np.clip(np.sum(got * expect, -1), -1, 1)))
    # central differences: O(s^2) error, well below a tenth of a degree here
    assert ang[1:-1, 1:-1].max() < 0.1
    # the +y direction is up the rows: a ramp rising towards the top row tilts normals to -y
    ramp = normals_from_height(0.05 * yy, s)
    assert np.all(ramp[..., 1] < 0) and np.allclose(ramp[..., 0], 0, atol=1e-7)


def test_default_scene_has_relief_regions_and_blends(lib) -> None:
    sc = default_scene(lib, size_mm=100, resolution=200, seed=0)
    relief = float(sc.height.max() - sc.height.min())
    assert 0.5e-3 < relief < 5e-3  # sub-millimetre to a few millimetres
    tilt = np.degrees(np.arccos(sc.normals[..., 2]))
    assert 5 < tilt.max() < 60  # real slopes, but a near-planar sample
    assert np.median(tilt) < 5
    counts = np.bincount(sc.labels.ravel(), minlength=4) / sc.labels.size
    assert len(sc.material_names) == 4 and np.all(counts > 0.03)
    # a blend band: pixels that mix two materials in comparable amounts
    top2 = np.sort(sc.abundances, axis=-1)[..., -2:]
    mixed = (top2[..., 0] > 0.25) & (top2[..., 1] < 0.75)
    assert mixed.mean() > 0.03
    # the embossed letters are raised and made of the shiniest material
    letters = sc.meta["roles"]["letters"]
    k = sc.material_names.index(letters)
    on_text = sc.abundances[..., k] > 0.9
    assert on_text.mean() > 0.02
    assert sc.height[on_text].mean() > sc.height[sc.abundances[..., k] < 0.01].mean() + 0.3e-3
    spec = dict(zip(lib.names, specularity(lib), strict=True))
    assert spec[letters] == max(spec[m] for m in sc.material_names)


def test_flat_two_materials_is_flat_with_a_ramp(lib) -> None:
    sc = make_scene("flat-two-materials", lib, size_mm=40, resolution=80, seed=0)
    assert np.all(sc.height == 0) and np.all(sc.normals[..., 2] == 1)
    row = sc.abundances[40, :, 1]
    assert row[0] == 0 and row[-1] == 1 and np.all(np.diff(row) >= -1e-7)
    assert np.sum((row > 0.05) & (row < 0.95)) >= 10


def test_text_mask_draws_letters() -> None:
    m = text_mask("UV", (60, 120))
    assert m.shape == (60, 120) and 0.05 < m.mean() < 0.4
    assert m[:, :5].max() == 0 and m[:3].max() == 0  # margins stay empty
    # "U" and "V" are two blobs side by side: the middle column band is emptier than the letters
    cols = m.sum(0)
    assert cols[55:65].min() < 0.3 * cols.max()


def test_pick_materials_spread_and_explicit(lib) -> None:
    rng = np.random.default_rng(0)
    names = pick_materials(lib, 3, rng)
    spec = dict(zip(lib.names, specularity(lib), strict=True))
    s = sorted(spec.values())
    assert spec[names[0]] <= s[1] and spec[names[2]] >= s[-2]
    assert pick_materials(lib, 2, rng, ["felt", "chrome"]) == ["felt", "chrome"]
    with pytest.raises(UvbrdfError, match="not in the library"):
        pick_materials(lib, 1, rng, ["unobtainium"])
    with pytest.raises(UvbrdfError, match="needs 2"):
        pick_materials(lib, 2, rng, ["felt"])


def test_scene_grid_convention_and_io(lib, tmp_path) -> None:
    sc = make_scene("embossed", lib, size_mm=(40, 30), resolution=40, seed=0,
                    materials=["chalk", "chrome"])
    assert sc.shape == (30, 40)
    p = sc.world_points()
    assert p[0, 0, 1] > 0 > p[-1, 0, 1] and p[0, 0, 0] < 0 < p[0, -1, 0]
    np.testing.assert_allclose(p[0, 0, :2], [-20e-3 + 0.5e-3, 15e-3 - 0.5e-3], atol=1e-9)
    np.testing.assert_allclose(sc.surface_points()[..., 2], sc.height)
    full = sc.abundances_for(lib.names)
    assert full.shape == (30, 40, len(lib.names))
    np.testing.assert_array_equal(full[..., lib.names.index("chrome")], sc.abundances[..., 1])
    back = Scene.load(sc.save(tmp_path / "s.npz"))
    assert back.material_names == sc.material_names and back.meta == sc.meta
    assert back.height.tobytes() == sc.height.tobytes()
    with pytest.raises(UvbrdfError, match="no material"):
        sc.table_rows(["chalk"])


def test_bad_inputs(lib) -> None:
    with pytest.raises(UvbrdfError, match="unknown scene preset"):
        make_scene("marble", lib)
    with pytest.raises(UvbrdfError, match="resolution"):
        make_scene("flat", lib, resolution=3)
    with pytest.raises(UvbrdfError, match="size_mm"):
        make_scene("flat", lib, size_mm=-1)
    with pytest.raises(UvbrdfError, match="library"):
        make_scene("flat", object())
    with pytest.raises(UvbrdfError, match="needs 4"):
        make_scene("default", SmallLibrary(lib.names[:2], lib.table[:2], lib.grid))
    with pytest.raises(UvbrdfError, match="abundances"):
        Scene(np.zeros((4, 4)), np.zeros((4, 4, 3)), np.ones((4, 4, 2)), ("a",), 1e-3)
