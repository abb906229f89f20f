"""Applications of a reconstruction (Sec. 5): surface, mesh export, relighting, material
editing, material-trait maps, PBR maps and the `surface` / `relight` commands."""

from __future__ import annotations

import json
from dataclasses import replace

import imageio.v3 as iio
import numpy as np
import pytest

from uvbrdf import cli
from uvbrdf.apply import edit, relight, traits
from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.models import CookTorrance
from uvbrdf.brdf.tabulated import TabulatedBRDF
from uvbrdf.capture.simulator.scene import make_scene, normals_from_height
from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.core import load_library
from uvbrdf.library.synthetic import TRAITS
from uvbrdf.surface import mesh as export
from uvbrdf.svbrdf.result import Reconstruction

GRID = Grid(32, 16, 16)
MATERIALS = ["synth-grey-paint", "synth-nylon", "synth-walnut-lacquered", "synth-copper-broad"]


def oracle(stack, gt, lib, names=None) -> Reconstruction:  # type: ignore[no-untyped-def]
    """A Reconstruction holding the simulator's truth: the application code's ideal input."""
    names = list(gt.material_names) if names is None else names
    rows = [lib.index(n) for n in names]
    h, w = stack.shape
    ab = np.repeat(gt.scene.abundances_for(names)[..., None], 3, axis=-1)
    return Reconstruction(
        normals=gt.normals, abundances=ab, exemplar_names=names, exemplar_table=lib.table[rows],
        grid=lib.grid, residual=np.zeros((h, w)), coverage=np.zeros((h, w, 1), np.uint16),
        coverage_edges=np.array([0.0, np.pi / 2]), normal_uncertainty=np.zeros((h, w)),
        world_points=stack.world_points, pixel_size=stack.pixel_size,
        camera_positions=stack.camera_positions, light_positions=stack.light_positions,
        light_intensities=stack.light_intensities, light_axes=stack.light_axes,
        falloff_exponent=stack.falloff_exponent, valid_count=stack.valid.sum(0))


@pytest.fixture(scope="module")
def lib():  # type: ignore[no-untyped-def]
    return load_library("synthetic", GRID, cache=False, progress=False)


@pytest.fixture(scope="module")
def capture(lib):  # type: ignore[no-untyped-def]
    scene = make_scene("default", lib, size_mm=30, resolution=32, seed=1, materials=MATERIALS)
    return simulate_rectified_stack(lib, scene, n_photos=6, noise=0.0, seed=2, n_novel=2)


@pytest.fixture(scope="module")
def rec(capture, lib) -> Reconstruction:  # type: ignore[no-untyped-def]
    return oracle(*capture, lib)


def _field(h=48, w=48, ps=1e-3):  # type: ignore[no-untyped-def]
    x = (np.arange(w) + 0.5) * ps - w * ps / 2
    y = h * ps / 2 - (np.arange(h) + 0.5) * ps
    xx, yy = np.meshgrid(x, y)
    height = 1e-3 * np.exp(-((xx - 0.005) ** 2 + (yy + 0.004) ** 2) / (2 * 0.006**2)) \
        + 0.5e-3 * np.sin(xx / 0.007)
    return height, np.stack([xx, yy, np.zeros_like(xx)], -1)


def _bare(normals, world_points, ps, unc=None, valid_count=None):  # type: ignore[no-untyped-def]
    h, w = normals.shape[:2]
    g = Grid(4, 2, 2)
    return Reconstruction(
        normals=normals, abundances=np.full((h, w, 1, 3), 1.0), exemplar_names=["grey"],
        exemplar_table=np.full((1, g.size, 3), 0.5 / np.pi), grid=g, residual=np.zeros((h, w)),
        coverage=np.zeros((h, w, 1), np.uint16), coverage_edges=np.array([0.0, np.pi / 2]),
        normal_uncertainty=np.zeros((h, w)) if unc is None else unc, world_points=world_points,
        pixel_size=ps, camera_positions=np.array([[0, 0, 0.3]]),
        light_positions=np.array([[0, 0, 0.3]]), light_intensities=np.ones((1, 3)),
        light_axes=np.array([[0, 0, -1.0]]), valid_count=valid_count)


def relative_rmse(pred, obs) -> float:  # type: ignore[no-untyped-def]
    pred, obs = np.asarray(pred, np.float64), np.asarray(obs, np.float64)
    return float(np.sqrt(np.sum((pred - obs) ** 2) / np.sum(obs**2)))


def _rms(a, b) -> float:  # type: ignore[no-untyped-def]
    return float(np.sqrt(np.mean((a - a.mean() - (b - b.mean())) ** 2)))


# ------------------------------------------------------------------------------------------------
# surface
# ------------------------------------------------------------------------------------------------
def test_surface_recovers_height_in_both_row_orientations() -> None:
    height, wp = _field()
    ps = 1e-3
    rec = _bare(normals_from_height(height, ps), wp, ps)  # rows along -y (scene convention)
    h = export.surface_from_reconstruction(rec, weights=None)
    assert _rms(h, height) < 0.005 * np.ptp(height)
    assert abs(h.mean()) < 1e-12
    # the same surface stored with rows along +y: flip rows of everything
    flipped = _bare(normals_from_height(height, ps)[::-1].copy(), wp[::-1].copy(), ps)
    hf = export.surface_from_reconstruction(flipped, weights=None)
    assert np.allclose(hf[::-1], h, atol=1e-9)
    # a mis-oriented integration (ignoring the row direction) would be far off
    wrong = _bare(normals_from_height(height, ps), wp[::-1].copy(), ps)
    assert _rms(export.surface_from_reconstruction(wrong, None), height) > 0.05 * np.ptp(height)


def test_confidence_weighting_suppresses_corrupted_normals() -> None:
    rng = np.random.default_rng(0)
    height, wp = _field()
    ps = 1e-3
    n = normals_from_height(height, ps).astype(np.float64)
    bad = rng.random(height.shape) < 0.08
    t = np.radians(rng.uniform(10, 40, bad.sum()))
    a = rng.uniform(0, 2 * np.pi, bad.sum())
    n[bad] = np.stack([np.sin(t) * np.cos(a), np.sin(t) * np.sin(a), np.cos(t)], -1)
    unc = np.full(height.shape, np.radians(0.2))
    unc[bad] = np.radians(15.0)
    rec = _bare(n, wp, ps, unc=unc)
    clean = _rms(export.surface_from_reconstruction(_bare(normals_from_height(height, ps), wp, ps),
                                                    None), height)
    plain = _rms(export.surface_from_reconstruction(rec, None), height)
    weighted = _rms(export.surface_from_reconstruction(rec, "confidence"), height)
    no_fill = _rms(export.surface_from_reconstruction(rec, "confidence", fill_sigma_px=0), height)
    assert plain > 20 * clean                      # the corruption matters
    assert weighted < 0.1 * plain                  # and confidence weighting removes most of it
    assert weighted < 3 * clean
    assert weighted < no_fill < plain              # weights alone help, the fill helps more
    explicit = export.surface_from_reconstruction(rec, np.where(bad, 0.0, 1.0))
    assert _rms(explicit, height) < 3 * clean
    # low-confidence pixels are marked by few valid photos too
    vc = np.where(bad, 1, 20).astype(np.int16)
    rec2 = _bare(n, wp, ps, valid_count=vc)
    assert _rms(export.surface_from_reconstruction(rec2), height) < 3 * clean


def test_surface_weights_rules(rec) -> None:  # type: ignore[no-untyped-def]
    r = replace(rec, normal_uncertainty=np.full(rec.shape, np.radians(0.5), np.float32))
    r.normal_uncertainty[0, 0] = np.nan
    r.normal_uncertainty[0, 1] = np.radians(5.0)
    r.valid_count[0, 2] = 2
    w = export.surface_weights(r)
    assert w[0, 0] == pytest.approx(1e-3) and w[0, 2] == pytest.approx(1e-3)
    assert w[0, 1] == pytest.approx(0.25 / 25.25, rel=1e-4)
    assert w[5, 5] == pytest.approx(0.5)
    with pytest.raises(UvbrdfError, match="weights"):
        export.surface_from_reconstruction(rec, np.ones((3, 3)))
    with pytest.raises(UvbrdfError, match="weights"):
        export.surface_from_reconstruction(rec, "magic")
    with pytest.raises(UvbrdfError, match="all weights are zero"):
        export.surface_from_reconstruction(rec, np.zeros(rec.shape))


def test_oracle_surface_matches_ground_truth(capture, rec) -> None:  # type: ignore[no-untyped-def]
    _, gt = capture
    h = export.surface_from_reconstruction(rec)
    assert _rms(h, gt.height) < 0.03 * np.ptp(gt.height)


def test_mesh_export_round_trip(tmp_path, rec) -> None:  # type: ignore[no-untyped-def]
    import pyvista as pv

    h = export.surface_from_reconstruction(rec)
    mesh = export.surface_mesh(rec, h, "albedo")
    hh, ww = rec.shape
    for suffix in (".ply", ".obj", ".stl"):
        p = export.save_mesh(mesh, tmp_path / f"s{suffix}")
        m = pv.read(p)
        assert m.n_cells == 2 * (hh - 1) * (ww - 1)
        pts = np.asarray(m.points, np.float64)
        # every pixel's world (x, y) with its height is a vertex
        key = np.round(pts[:, :2] / rec.pixel_size * 2).astype(int)
        want = np.round(rec.world_points[..., :2].reshape(-1, 2) / rec.pixel_size * 2).astype(int)
        lookup = {tuple(k): z for k, z in zip(key.tolist(), pts[:, 2], strict=False)}
        z = np.array([lookup[tuple(k)] for k in want.tolist()])
        assert np.allclose(z, h.ravel(), atol=1e-6)
        if suffix == ".ply":
            assert "RGB" in m.point_data or "rgb" in m.point_data
    assert not list(tmp_path.glob("*.partial*"))
    with pytest.raises(UvbrdfError, match="unknown mesh format"):
        export.save_mesh(mesh, tmp_path / "s.xyz")
    with pytest.raises(UvbrdfError, match="texture"):
        export.surface_mesh(rec, h, np.zeros((2, 2, 3)))


def test_surface_image_renders(rec) -> None:  # type: ignore[no-untyped-def]
    img = export.surface_image(rec, window_size=(160, 120))
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    assert img.std() > 5  # not a blank frame


# ------------------------------------------------------------------------------------------------
# albedo, PBR
# ------------------------------------------------------------------------------------------------
def test_directional_albedo_matches_a_2d_hemisphere_integral() -> None:
    g = Grid(45, 30, 30)
    th, td, pd = g.angles()
    ct = CookTorrance(rho_d=0.2, F0=0.5, m=0.3)
    b = TabulatedBRDF(g, ct.eval_angles(th, td, pd))
    a1 = export.directional_albedo(b.values[None], g)[0]
    # brute force over (theta_o, phi_o) with the light along the normal
    n_t, n_p = 400, 24
    t = (np.arange(n_t) + 0.5) / n_t * np.pi / 2
    p = (np.arange(n_p) + 0.5) / n_p * 2 * np.pi
    tt, pp = np.meshgrid(t, p, indexing="ij")
    wo = np.stack([np.sin(tt) * np.cos(pp), np.sin(tt) * np.sin(pp), np.cos(tt)], -1)
    rho = b.eval(np.array([0, 0, 1.0]), wo, "trilinear")
    dw = (np.pi / 2 / n_t) * (2 * np.pi / n_p) * np.sin(tt) * np.cos(tt)
    a2 = np.einsum("tp,tpc->c", dw, rho)
    assert np.allclose(a1, a2, rtol=0.01)
    diffuse = TabulatedBRDF(g, CookTorrance(rho_d=0.2, F0=0.0, m=0.3).eval_angles(th, td, pd))
    assert np.allclose(export.directional_albedo(diffuse.values[None], g), np.pi * 0.2,
                       rtol=3e-3)


def test_albedo_map_is_linear_in_abundances(rec) -> None:  # type: ignore[no-untyped-def]
    a = export.directional_albedo(rec.exemplar_table, rec.grid)
    m = export.albedo_map(rec)
    p = (7, 20)
    assert np.allclose(m[p], np.einsum("kc,kc->c", rec.abundances[p], a), rtol=1e-5)


def test_lobe_roughness_recovers_ggx_alpha() -> None:
    th = np.radians(np.linspace(0, 89, 600))
    for a, tol in ((0.05, 0.02), (0.1, 0.02), (0.2, 0.02), (0.5, 0.1)):
        d = 1 / (np.cos(th) ** 4 * (a**2 + np.tan(th) ** 2) ** 2)
        lobe = 0.05 + 0.01 * d / d.max()
        # broad lobes still rise above the 60-degree "floor": slightly underestimated
        assert export.lobe_roughness(lobe, th) == pytest.approx(a, rel=tol)
    assert export.lobe_roughness(np.full(600, 0.3), th) == 1.0


def test_pbr_maps(tmp_path) -> None:  # type: ignore[no-untyped-def]
    rec = edit._doc_reconstruction()
    maps = export.pbr_maps(rec, metallic=np.ones(rec.shape))
    assert np.allclose(maps["base_color"][0, 0], 0.8, atol=2e-3)    # metallic: the albedo
    maps0 = export.pbr_maps(rec)
    assert np.allclose(maps0["base_color"][0, 0], 0.8, atol=1e-5)   # Lambertian: pi * rho
    assert np.allclose(maps0["roughness"], 1.0)
    assert np.allclose(maps0["normal"][0, 0], rec.normals[0, 0], atol=1e-6)
    paths = export.save_pbr_maps(maps0, tmp_path)
    assert iio.imread(paths[3])[0, 0].tolist() == [115, 128, 254]
    with pytest.raises(UvbrdfError, match="metallic"):
        export.pbr_maps(rec, metallic=np.ones((2, 2)))


# ------------------------------------------------------------------------------------------------
# relighting
# ------------------------------------------------------------------------------------------------
def test_relight_matches_novel_lighting_ground_truth(capture, rec) -> None:  # type: ignore[no-untyped-def]
    _, gt = capture
    frames = relight.relight_sequence(rec, gt.novel_camera_positions, gt.novel_light_positions,
                                      gt.novel_light_intensities, progress=False)
    for i in range(len(frames)):
        assert relative_rmse(frames[i], gt.novel_images[i]) < 0.02
    one = relight.relight(rec, gt.novel_camera_positions[0], gt.novel_light_positions[0],
                          gt.novel_light_intensities[0])
    assert np.array_equal(one, frames[0])


def test_light_orbit_and_contact_sheet(rec) -> None:  # type: ignore[no-untyped-def]
    o = relight.light_orbit(5, radius=0.08, height=0.25, camera_height=0.3, centre=(0.01, 0))
    d = o["light_positions"][:, :2] - [0.01, 0]
    assert np.allclose(np.hypot(*d.T), 0.08) and np.allclose(o["light_positions"][:, 2], 0.25)
    assert np.allclose(o["camera_positions"], [0.01, 0, 0.3])
    frames = relight.relight_sequence(rec, o["camera_positions"][:1], o["light_positions"],
                                      progress=False)
    assert frames.shape == (5,) + rec.shape + (3,)
    e = relight.default_intensity(rec)
    assert np.allclose(frames[2], rec.render(o["camera_positions"][2], o["light_positions"][2], e))
    assert not np.allclose(frames[0], frames[2])     # the light moved
    sheet = relight.contact_sheet(frames, columns=3, gap=2)
    h, w = rec.shape
    assert sheet.shape == (2 * h + 2, 3 * w + 4, 3)
    assert np.all(sheet[h:h + 2] == 255)              # the gap between rows
    with pytest.raises(UvbrdfError):
        relight.relight_sequence(rec, np.zeros((2, 3)), np.zeros((3, 3)), progress=False)
    with pytest.raises(UvbrdfError):
        relight.light_orbit(0)


# ------------------------------------------------------------------------------------------------
# material editing
# ------------------------------------------------------------------------------------------------
def _masks(capture):  # type: ignore[no-untyped-def]
    _, gt = capture
    lab = gt.labels
    return lab == 0, lab == 3  # left background, letters


def test_swap_changes_only_the_regions(capture, rec) -> None:  # type: ignore[no-untyped-def]
    a, b = _masks(capture)
    out = edit.swap_materials(rec, a, b)
    outside = ~(a | b)
    assert np.array_equal(out.abundances[outside], rec.abundances[outside])
    assert np.allclose(out.abundances[a], rec.abundances[b].mean(0), atol=1e-6)
    assert np.allclose(out.abundances[b], rec.abundances[a].mean(0), atol=1e-6)
    assert np.array_equal(out.normals, rec.normals)
    assert out.meta["edits"][-1]["op"] == "swap" and "edits" not in rec.meta
    cam, light = [0.0, 0.0, 0.3], [0.08, 0.02, 0.3]
    r0, r1 = rec.render(cam, light), out.render(cam, light)
    assert np.array_equal(r0[outside], r1[outside])
    changed = np.any(np.abs(r1 - r0) > 1e-6 * r0.max(), axis=-1)
    assert changed[a].mean() > 0.9 and changed[b].mean() > 0.9
    # the region mean BRDF is the BRDF of the mean abundances
    mb = edit.region_brdf(rec, b)
    assert np.allclose(mb.values, out.brdf_at(*np.argwhere(a)[0]).values, rtol=1e-5, atol=1e-7)


def test_transfer_from_another_reconstruction(capture, rec, lib) -> None:  # type: ignore[no-untyped-def]
    stack, gt = capture
    _, letters = _masks(capture)
    other_names = ["synth-chrome-mirror", "synth-grey-paint", "synth-white-paint"]
    h, w = stack.shape
    src = replace(rec, exemplar_names=other_names,
                  exemplar_table=lib.table[[lib.index(n) for n in other_names]],
                  abundances=np.zeros((h, w, 3, 3), np.float32))
    src.abundances[:, : w // 2, 0] = 1.0      # left half chrome
    src.abundances[:, w // 2:, 1] = 0.7       # right half grey paint
    src_mask = np.zeros((h, w), bool)
    src_mask[:, :4] = True
    out = edit.transfer_material(rec, letters, src, src_mask)
    assert out.exemplar_names == list(rec.exemplar_names) + ["synth-chrome-mirror",
                                                             "synth-white-paint"]
    k = rec.n_exemplars
    assert np.array_equal(out.abundances[~letters][:, :k], rec.abundances[~letters])
    assert np.all(out.abundances[~letters][:, k:] == 0)
    inside = out.abundances[letters]
    assert np.allclose(inside[:, k], 1.0) and np.allclose(inside[:, :k], 0)
    cam, light = [0.0, 0.0, 0.3], [0.05, -0.03, 0.25]
    r0, r1 = rec.render(cam, light), out.render(cam, light)
    assert np.allclose(r1[~letters], r0[~letters], rtol=1e-5, atol=1e-7 * r0.max())
    assert relative_rmse(r1[letters], r0[letters]) > 0.1
    # the transferred BRDF is the source region's mean
    p = tuple(np.argwhere(letters)[0])
    assert np.allclose(out.brdf_at(*p).values, edit.region_brdf(src, src_mask).values,
                       rtol=1e-5, atol=1e-7)
    # a shared exemplar is not duplicated; grey paint (shared) carries the source's abundance
    mixed = np.zeros((h, w), bool)
    mixed[:, -3:] = True
    out2 = edit.transfer_material(rec, letters, src, mixed)
    gi = out2.exemplar_names.index("synth-grey-paint")
    assert out2.exemplar_names.count("synth-grey-paint") == 1
    assert np.allclose(out2.abundances[p][gi], 0.7)


def test_edit_bad_input(capture, rec) -> None:  # type: ignore[no-untyped-def]
    a, b = _masks(capture)
    with pytest.raises(UvbrdfError, match="does not match"):
        edit.swap_materials(rec, a[:-1], b)
    with pytest.raises(UvbrdfError, match="empty"):
        edit.swap_materials(rec, a, np.zeros_like(b))
    with pytest.raises(UvbrdfError, match="overlap"):
        edit.swap_materials(rec, a, a | b)
    with pytest.raises(UvbrdfError, match="boolean"):
        edit.region_abundances(rec, a * 0.5)
    other = replace(rec, grid=Grid(8, 4, 4),
                    exemplar_table=np.zeros((rec.n_exemplars, 128, 3), np.float32))
    with pytest.raises(UvbrdfError, match="different grids"):
        edit.transfer_material(rec, a, other, b)
    with pytest.raises(UvbrdfError, match="source_mask"):
        edit.transfer_material(rec, a, rec, np.ones((2, 2), bool))


# ------------------------------------------------------------------------------------------------
# material traits
# ------------------------------------------------------------------------------------------------
def test_trait_maps_recover_ground_truth(capture, rec, lib) -> None:  # type: ignore[no-untyped-def]
    _, gt = capture
    m = traits.trait_maps(rec, lib)
    assert m.shape == rec.shape + (3,)
    assert np.allclose(m.sum(-1), 1.0, atol=1e-5) and m.min() >= 0
    truth = traits.scene_trait_maps(gt.abundances, gt.material_names, lib)
    assert np.allclose(m, truth, atol=1e-5)
    seg = traits.trait_segmentation(m)
    # the scene's materials: grey paint (fabric), nylon + walnut (acrylic), copper (metal)
    want = np.array([1, 2, 2, 0])[gt.labels]
    pure = gt.abundances.max(-1) > 0.99
    assert traits.segmentation_accuracy(seg, want, pure) == 1.0
    img = traits.trait_false_colour(m)
    assert img.shape == rec.shape + (3,) and img.dtype == np.uint8


def test_energy_weighting_counts_reflected_energy(lib) -> None:  # type: ignore[no-untyped-def]
    dark, bright = "synth-walnut-lacquered", "synth-white-paint"   # acrylic, fabric
    rows = [lib.index(dark), lib.index(bright)]
    a = export.directional_albedo(lib.table[rows], lib.grid)
    c = np.array([[[0.5, 0.5]]])
    raw = traits.trait_fractions(c, [lib.traits[r] for r in rows])
    en = traits.scene_trait_maps(c, [dark, bright], lib)
    assert raw[0, 0, 1] == pytest.approx(0.5) and raw[0, 0, 2] == pytest.approx(0.5)
    e_dark, e_bright = a[0].sum(), a[1].sum()
    assert en[0, 0, 1] == pytest.approx(e_bright / (e_dark + e_bright), rel=1e-5)
    assert en[0, 0, 1] > 0.8   # the bright paint reflects most of the light
    assert np.allclose(traits.scene_trait_maps(c, [dark, bright], lib, "none"), raw)


def test_trait_bad_input(rec, lib) -> None:  # type: ignore[no-untyped-def]
    bad = replace(rec, exemplar_names=["nope"] + rec.exemplar_names[1:])
    with pytest.raises(UvbrdfError, match="no trait label .*'nope'"):
        traits.trait_maps(bad, lib)
    with pytest.raises(UvbrdfError, match="weighting"):
        traits.trait_maps(rec, lib, weighting="area")
    with pytest.raises(UvbrdfError, match="not among the groups"):
        traits.trait_maps(rec, lib, groups=TRAITS[:2])
    with pytest.raises(UvbrdfError, match="non-negative"):
        traits.trait_fractions(-np.ones((2, 2)), ["a", "a"], groups=["a"])
    with pytest.raises(UvbrdfError, match="Library"):
        traits.trait_maps(rec, 42)


# ------------------------------------------------------------------------------------------------
# command line
# ------------------------------------------------------------------------------------------------
def test_cli_surface_and_relight_round_trip(tmp_path, rec, lib, capsys) -> None:  # type: ignore[no-untyped-def]
    path = rec.save(tmp_path / "reconstruction.npz")
    lib_path = lib.subset(rec.exemplar_names).save(tmp_path / "lib.npz")
    out = tmp_path / "surf"
    assert cli.main(["surface", str(path), "--out", str(out), "--formats", "ply", "stl",
                     "--pbr", "--traits", str(lib_path)]) == 0
    h = np.load(out / "height.npy")
    assert np.allclose(h, export.surface_from_reconstruction(Reconstruction.load(path)))
    for f in ("surface.ply", "surface.stl", "surface.png", "albedo.png", "pbr/metallic.png"):
        assert (out / f).is_file(), f
    assert iio.imread(out / "surface.png").std() > 5
    out2 = tmp_path / "relit"
    assert cli.main(["relight", str(tmp_path), "--out", str(out2), "--light-mm", "50", "20",
                     "250", "--orbit", "3", "--traits", str(lib_path)]) == 0
    img = np.load(out2 / "relit.npy")
    e = relight.default_intensity(rec)
    assert np.allclose(img, rec.render([0, 0, 0.3], [0.05, 0.02, 0.25], e), rtol=1e-5)
    assert np.allclose(np.load(out2 / "traits.npy"), traits.trait_maps(rec, lib), atol=1e-6)
    summary = json.loads((out2 / "traits.json").read_text())
    assert summary["groups"] == list(TRAITS)
    assert sum(summary["area_fraction"]) == pytest.approx(1.0)
    assert iio.imread(out2 / "orbit.png").shape[1] == 3 * rec.shape[1] + 4
    assert not list(tmp_path.rglob("*.partial*"))


def test_cli_bad_input(tmp_path, rec, capsys) -> None:  # type: ignore[no-untyped-def]
    path = rec.save(tmp_path / "r.npz")
    assert cli.main(["surface", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "s")]) == 2
    assert "no such reconstruction" in capsys.readouterr().err
    assert cli.main(["surface", str(path), "--out", str(tmp_path / "o"), "--formats",
                     "xyz"]) == 2
    assert "--formats" in capsys.readouterr().err
    assert cli.main(["relight", str(path), "--out", str(tmp_path / "o"), "--traits",
                     "no-such-library"]) == 2
    assert "--traits" in capsys.readouterr().err
    assert cli.main(["relight", str(path), "--out", str(tmp_path / "o"), "--light-mm", "0", "0",
                     "-5"]) == 2
    assert "above the sample" in capsys.readouterr().err
    wrong = load_library("synthetic", Grid(8, 4, 4), cache=False, progress=False)
    wp = wrong.subset(["synth-white-paint"]).save(tmp_path / "wrong.npz")
    assert cli.main(["relight", str(path), "--out", str(tmp_path / "o"), "--traits",
                     str(wp)]) == 2
    assert "no trait label" in capsys.readouterr().err
