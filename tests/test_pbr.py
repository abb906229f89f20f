"""The glTF metallic-roughness fit and the .glb / .obj / .png export."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from uvbrdf import cli
from uvbrdf.apply import gltf, pbr
from uvbrdf.brdf.coords import half_diff_to_dirs
from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.models import GGX
from uvbrdf.brdf.tabulated import TabulatedBRDF
from uvbrdf.capture.simulator.scene import make_scene
from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.core import load_library
from uvbrdf.surface.mesh import pbr_maps
from uvbrdf.svbrdf.result import Reconstruction

ROOT = Path(__file__).resolve().parents[1]
VALIDATOR = ROOT / "tools" / "gltf-validator"
GRID = Grid(32, 16, 16)
MATERIALS = ["synth-grey-paint", "synth-nylon", "synth-walnut-lacquered", "synth-copper-broad"]


def _rec_from_tables(tables: np.ndarray, ab: np.ndarray, grid: Grid, ps: float = 1e-3,
                     normals: np.ndarray | None = None) -> Reconstruction:
    h, w = ab.shape[:2]
    x = (np.arange(w) + 0.5) * ps - w * ps / 2
    y = h * ps / 2 - (np.arange(h) + 0.5) * ps
    xx, yy = np.meshgrid(x, y)
    wp = np.stack([xx, yy, np.zeros_like(xx)], -1)
    n = np.tile([0.0, 0.0, 1.0], (h, w, 1)) if normals is None else normals
    cams = np.array([[0.0, 0.0, 0.3], [0.03, -0.02, 0.25], [-0.04, 0.01, 0.28]])
    return Reconstruction(
        normals=n, abundances=ab, exemplar_names=[f"m{k}" for k in range(len(tables))],
        exemplar_table=tables, grid=grid, residual=np.zeros((h, w)),
        coverage=np.zeros((h, w, 1), np.uint16), coverage_edges=np.array([0.0, np.pi / 2]),
        normal_uncertainty=np.zeros((h, w)), world_points=wp, pixel_size=ps,
        camera_positions=cams, light_positions=cams + [0.01, 0, 0],
        light_intensities=np.full((3, 3), 0.05), light_axes=np.tile([0, 0, -1.0], (3, 1)),
        falloff_exponent=2.0, valid_count=np.full((h, w), 3, np.int16))


def _gltf_table(b, m, r, grid: Grid) -> np.ndarray:  # type: ignore[no-untyped-def]
    def f(th, td, pd):  # type: ignore[no-untyped-def]
        wi, wo = half_diff_to_dirs(th, td, pd)
        return pbr.gltf_brdf(np.broadcast_to(b, th.shape + (3,)), m, r, wi, wo)

    return TabulatedBRDF.from_function(f, grid).values


@pytest.fixture(scope="module")
def known() -> tuple[Reconstruction, list[tuple]]:
    """Two tabulated glTF materials (a dielectric and a metal), left and right halves."""
    params = [((0.6, 0.3, 0.1), 0.0, 0.45), ((0.95, 0.64, 0.54), 1.0, 0.35)]
    tables = np.stack([_gltf_table(b, m, r, GRID) for b, m, r in params])
    ab = np.zeros((4, 6, 2, 3))
    ab[:, :3, 0] = 1.0
    ab[:, 3:, 1] = 1.0
    return _rec_from_tables(tables, ab, GRID), params


@pytest.fixture(scope="module")
def sim() -> Reconstruction:
    """The simulator's truth of a small capture of three library materials, as a result."""
    lib = load_library("synthetic", GRID, cache=False, progress=False)
    scene = make_scene("default", lib, size_mm=30, resolution=24, seed=1, materials=MATERIALS)
    stack, gt = simulate_rectified_stack(lib, scene, n_photos=5, noise=0.0, seed=2, n_novel=0)
    names = list(gt.material_names)
    ab = np.repeat(gt.scene.abundances_for(names)[..., None], 3, axis=-1)
    h, w = stack.shape
    return Reconstruction(
        normals=gt.normals, abundances=ab, exemplar_names=names,
        exemplar_table=lib.table[[lib.index(n) for n in names]], grid=lib.grid,
        residual=np.zeros((h, w)), coverage=np.zeros((h, w, 1), np.uint16),
        coverage_edges=np.array([0.0, np.pi / 2]), normal_uncertainty=np.zeros((h, w)),
        world_points=stack.world_points, pixel_size=stack.pixel_size,
        camera_positions=stack.camera_positions, light_positions=stack.light_positions,
        light_intensities=stack.light_intensities, light_axes=stack.light_axes,
        falloff_exponent=stack.falloff_exponent, valid_count=stack.valid.sum(0))


# ------------------------------------------------------------------------------------------------
# the glTF BRDF
# ------------------------------------------------------------------------------------------------
def test_gltf_brdf_is_the_projects_ggx_for_metals_and_adds_a_fresnel_weighted_base() -> None:
    rng = np.random.default_rng(0)
    th, td, pd = (rng.uniform(0, 1.2, 200), rng.uniform(0, 1.0, 200), rng.uniform(0, np.pi, 200))
    wi, wo = half_diff_to_dirs(th, td, pd)
    ok = (wi[:, 2] > 0.05) & (wo[:, 2] > 0.05)
    wi, wo = wi[ok], wo[ok]
    b = np.array([0.9, 0.5, 0.2])
    metal = pbr.gltf_brdf(b, 1.0, 0.5, wi, wo)
    ref = GGX(rho_d=0.0, F0=b, alpha=0.25).eval(wi, wo)
    np.testing.assert_allclose(metal, ref, rtol=1e-9)
    diel = pbr.gltf_brdf(b, 0.0, 0.5, wi, wo)
    spec = GGX(rho_d=0.0, F0=0.04, alpha=0.25).eval(wi, wo)
    fres = 0.04 + 0.96 * (1 - np.abs(np.sum(wo * (wi + wo), -1)
                                     / np.linalg.norm(wi + wo, axis=-1))) ** 5
    np.testing.assert_allclose(diel - spec, (1 - fres)[:, None] * b / np.pi, rtol=1e-9)
    # below the horizon: zero
    assert pbr.gltf_brdf(b, 0.0, 0.5, [0, 0, 1.0], [0.6, 0, -0.8]).max() == 0.0


def test_fit_recovers_tabulated_gltf_materials(known) -> None:  # type: ignore[no-untyped-def]
    rec, params = known
    m = pbr.fit_gltf_material(rec)
    for sl, (b, met, r) in zip((np.s_[:, :3], np.s_[:, 3:]), params, strict=True):
        np.testing.assert_allclose(m["base_color"][sl].mean((0, 1)), b, atol=0.03)
        assert abs(float(m["metallic"][sl].mean()) - met) < 0.05
        assert abs(float(m["roughness"][sl].mean()) - r) < 0.03
        assert float(m["fit_error"][sl].max()) < 0.05
    rep = pbr.fit_report(rec, m)
    assert rep["capture"]["rel_rmse"] < 0.05 and rep["novel"]["rel_rmse"] < 0.05
    # the metal wins whatever the margin demanded of it; without the margin nothing changes here
    m1 = pbr.fit_gltf_material(rec, metal_margin=1.0)
    np.testing.assert_allclose(m1["metallic"], m["metallic"], atol=1e-6)


def test_fit_report_is_nan_for_a_black_reference() -> None:
    """The relative errors are uvbrdf.common.metrics.relative_error's: NaN where the
    reconstruction renders black (the former 1e-300 floor gave about 1e151 there), the same
    number as before elsewhere."""
    import dataclasses

    from uvbrdf.apply.edit import _doc_reconstruction
    from uvbrdf.common.metrics import relative_error

    rec = _doc_reconstruction()
    m = pbr.fit_gltf_material(rec)
    rep = pbr.fit_report(rec, m)
    im = rep["images"]
    for key in ("capture", "novel"):
        ref = im[f"{key}_rec"].astype(np.float64)
        fit = im[f"{key}_gltf"].astype(np.float64)
        old = np.sqrt(np.sum((fit - ref) ** 2) / max(np.sum(ref**2), 1e-300))
        assert 0 < rep[key]["rel_rmse"] == pytest.approx(old, rel=1e-12)
        assert rep[key]["rel_rmse"] == relative_error(fit, ref)
    black = dataclasses.replace(rec, abundances=np.zeros_like(rec.abundances))
    rep = pbr.fit_report(black, m)
    for key in ("capture", "novel"):
        assert np.isnan(rep[key]["rel_rmse"]) and np.isnan(rep[key]["per_image"]).all()


def test_fit_beats_the_lobe_width_maps_on_library_materials(sim) -> None:  # type: ignore[no-untyped-def]
    m = pbr.fit_gltf_material(sim)
    rep = pbr.fit_report(sim, m, baseline=pbr_maps(sim))
    for key in ("capture", "novel"):
        r = rep[key]
        assert r["rel_rmse"] < 0.35, (key, r)
        assert r["rel_rmse"] < 0.5 * r["baseline_rel_rmse"], (key, r)
        assert r["srgb8_rmse"] < 12 and r["srgb8_rmse"] < 0.5 * r["baseline_srgb8_rmse"]
        assert len(r["per_image"]) == len(rep["images"][f"{key}_rec"])
    assert 0 < rep["fit_error_median"] < rep["fit_error_p95"] < 0.5
    # the copper is a metal, the paint is not
    names = sim.exemplar_names
    pure = sim.abundances[..., 0]
    for name, metal in (("synth-copper-broad", 1.0), ("synth-grey-paint", 0.0)):
        sel = pure[..., names.index(name)] > 0.99
        assert sel.sum() > 5
        assert abs(float(np.median(m["metallic"][sel])) - metal) < 0.2, name


def test_fit_bad_input(known) -> None:  # type: ignore[no-untyped-def]
    rec, _ = known
    with pytest.raises(UvbrdfError, match="directions"):
        pbr.fit_gltf_material(rec, directions=(np.zeros((3, 3)), np.zeros((3, 3))))
    with pytest.raises(UvbrdfError, match="n_roughness"):
        pbr.fit_gltf_material(rec, n_roughness=1)
    with pytest.raises(UvbrdfError, match="power"):
        pbr.fit_gltf_material(rec, power=0.0)
    with pytest.raises(UvbrdfError, match="metal_margin"):
        pbr.fit_gltf_material(rec, metal_margin=1.5)
    with pytest.raises(UvbrdfError, match="maps need"):
        pbr.render_gltf({}, rec, [[0, 0, 0.3]], [[0, 0, 0.3]], [[1.0, 1, 1]])
    with pytest.raises(UvbrdfError, match="theta_h_max_deg"):
        pbr.fit_directions(theta_h_max_deg=95)


# ------------------------------------------------------------------------------------------------
# files
# ------------------------------------------------------------------------------------------------
def _tilted(rec: Reconstruction) -> tuple[Reconstruction, np.ndarray]:
    """The same material on a relief: normals of a height field, and the height."""
    h, w = rec.shape
    ps = rec.pixel_size
    yy, xx = np.mgrid[0:h, 0:w] * ps
    height = 2e-4 * np.sin(xx / (2 * ps)) + 1e-4 * (yy / ps)
    from uvbrdf.surface.mesh import _world_layout

    # normals of this height in world axes (rows of the reconstruction run along -y)
    hx = np.gradient(height, ps, axis=1)
    hy = -np.gradient(height, ps, axis=0)
    n = np.stack([-hx, -hy, np.ones_like(height)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    assert _world_layout(rec, height).shape == rec.shape
    out = Reconstruction(**{**rec.__dict__, "normals": n})
    return out, height


def test_glb_round_trip_and_texture_conventions(known, tmp_path) -> None:  # type: ignore[no-untyped-def]
    rec, _ = known
    rec, height = _tilted(rec)
    maps = pbr.fit_gltf_material(rec)
    files = gltf.export_material(rec, tmp_path / "m", ("glb",), height=height, maps=maps,
                                 report=False)
    assert sorted(files) == ["glb", "json"]
    g = gltf.read_glb(files["glb"])
    h, w = rec.shape
    assert g["positions"].shape == (h * w, 3) and g["indices"].shape == (2 * (h - 1) * (w - 1), 3)
    np.testing.assert_allclose(g["positions"][:, 2], gltf.texture_layout(rec, height).ravel(),
                               atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(g["normals"], axis=1), 1, atol=1e-6)
    assert np.all(np.abs(g["tangents"][:, 3]) == 1)
    assert 0 < g["uv"].min() and g["uv"].max() < 1
    # triangles face the viewer (+z)
    p = g["positions"].astype(np.float64)
    a, b, c = (p[g["indices"][:, k]] for k in range(3))
    assert np.all(np.cross(b - a, c - a)[:, 2] > 0)
    img = g["images"]
    mr = img["metallic_roughness"]
    np.testing.assert_array_equal(mr[..., 1], np.round(gltf.texture_layout(
        rec, maps["roughness"]) * 255).astype(np.uint8))
    np.testing.assert_array_equal(mr[..., 2], np.round(gltf.texture_layout(
        rec, maps["metallic"]) * 255).astype(np.uint8))
    assert img["base_color"].shape == (h, w, 3)
    # the mesh carries the relief: the normal texture holds (almost) only the mesh's normal
    nts = img["normal"].astype(np.float64) / 255 * 2 - 1
    assert np.all(nts[..., 2] > 0.99)
    mat = g["material"]
    assert mat["pbrMetallicRoughness"]["metallicRoughnessTexture"]["index"] == 1
    assert mat["normalTexture"]["index"] == 2


def test_flat_mesh_normal_texture_is_the_normal_map(known, tmp_path) -> None:  # type: ignore[no-untyped-def]
    rec, _ = known
    tilted, _ = _tilted(rec)
    mesh = gltf.material_mesh(tilted, np.zeros(rec.shape))
    nts = gltf.tangent_space_normals(gltf.texture_layout(tilted, tilted.normals), mesh)
    # flat mesh: tangent +x, bitangent +y (up the texture), so the texture is the world normal
    np.testing.assert_allclose(nts, gltf.texture_layout(tilted, tilted.normals), atol=1e-6)


def test_obj_mtl_and_pngs(known, tmp_path) -> None:  # type: ignore[no-untyped-def]
    import imageio.v3 as iio

    rec, _ = known
    files = gltf.export_material(rec, tmp_path / "m", ("obj",), report=False)
    obj = files["obj"].read_text().splitlines()
    h, w = rec.shape
    count = {k: sum(1 for s in obj if s.startswith(k + " ")) for k in ("v", "vt", "vn", "f")}
    assert count == {"v": h * w, "vt": h * w, "vn": h * w, "f": 2 * (h - 1) * (w - 1)}
    mtl = files["mtl"].read_text()
    for key in ("map_Kd", "map_Pr", "map_Pm", "norm"):
        line = next(s for s in mtl.splitlines() if s.startswith(key + " "))
        assert (files["mtl"].parent / line.split()[-1]).is_file(), line
    assert iio.imread(files["base_color"]).shape == (h, w, 3)
    assert iio.imread(files["roughness"]).shape == (h, w)
    # and a real OBJ reader (VTK's) sees the same mesh with its UVs
    import pyvista as pv

    back = pv.read(files["obj"])
    assert back.n_points == h * w and back.n_cells == 2 * (h - 1) * (w - 1)
    uv = np.asarray(back.active_texture_coordinates)
    assert uv.shape == (h * w, 2) and 0 < uv.min() and uv.max() < 1
    assert not list((tmp_path / "m").glob("*.partial*"))


def _node() -> str:
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed: the Khronos glTF validator (npm gltf-validator) "
                    "cannot run; .ci/run installs nodejs/npm")
    if not (VALIDATOR / "node_modules" / "gltf-validator").is_dir():
        pytest.skip(f"gltf-validator is not installed in {VALIDATOR}: run `npm ci --prefix "
                    f"{VALIDATOR}` (.ci/run does)")
    return node


def test_khronos_validator_finds_no_errors(sim, tmp_path) -> None:  # type: ignore[no-untyped-def]
    node = _node()
    files = gltf.export_material(sim, tmp_path / "m", ("glb",), report=False)
    r = subprocess.run([node, str(VALIDATOR / "validate.js"), str(files["glb"])],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode in (0, 1), r.stderr
    report = json.loads(r.stdout)
    issues = report["issues"]
    assert issues["numErrors"] == 0, issues["messages"]
    assert issues["numWarnings"] == 0, issues["messages"]
    assert report["info"]["version"] == "2.0"


def test_validator_detects_a_broken_file(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # the check above can fail: a glb whose accessor bounds are wrong is reported
    node = _node()
    rec = _rec_from_tables(np.full((1, Grid(4, 2, 2).size, 3), 0.2), np.ones((3, 4, 1, 3)),
                           Grid(4, 2, 2))
    mesh = gltf.material_mesh(rec, np.zeros(rec.shape))
    tex = gltf.material_textures(rec, pbr.fit_gltf_material(rec), mesh)
    mesh["normals"] = mesh["normals"] * 2.0  # not unit length
    p = gltf.write_glb(tmp_path / "bad.glb", mesh, tex)
    r = subprocess.run([node, str(VALIDATOR / "validate.js"), str(p)], capture_output=True,
                       text=True, timeout=120)
    report = json.loads(r.stdout)
    assert r.returncode == 1 and report["issues"]["numErrors"] > 0


def test_export_bad_input(known, tmp_path) -> None:  # type: ignore[no-untyped-def]
    rec, _ = known
    with pytest.raises(UvbrdfError, match="unknown format"):
        gltf.export_material(rec, tmp_path / "x", ("fbx",))
    (tmp_path / "file").write_text("x")
    with pytest.raises(UvbrdfError, match="not a folder"):
        gltf.export_material(rec, tmp_path / "file", ("png",))
    with pytest.raises(UvbrdfError, match="height"):
        gltf.material_mesh(rec, np.zeros((2, 2)))
    (tmp_path / "junk.glb").write_bytes(b"not a glb")
    with pytest.raises(UvbrdfError, match="junk.glb"):
        gltf.read_glb(tmp_path / "junk.glb")


# ------------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------------
def test_cli_export_writes_refuses_and_replaces(known, tmp_path, capsys, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    rec, _ = known
    path = rec.save(tmp_path / "rec" / "reconstruction.npz")
    out = tmp_path / "material"
    assert cli.main(["export", str(path.parent), "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["material.glb", "material.obj", "material.mtl", "material.json",
                            "fit_comparison.png",
                            "base_color.png", "metallic_roughness.png", "roughness.png",
                            "metallic.png", "normal.png"])
    summary = json.loads((out / "material.json").read_text())
    assert summary["fit"]["capture"]["rel_rmse"] < 0.05
    assert "novel lights" in capsys.readouterr().out
    # an existing folder is refused, nothing changes
    before = (out / "material.glb").stat().st_mtime_ns
    assert cli.main(["export", str(path), "--out", str(out), "--format", "glb"]) == 2
    assert "--force" in capsys.readouterr().err
    assert (out / "material.glb").stat().st_mtime_ns == before
    # --force replaces it, with only what was asked for
    assert cli.main(["export", str(path), "--out", str(out), "--format", "glb", "--force",
                     "--no-report"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["material.glb", "material.json"]
    # a failure leaves no half-written folder behind
    np.save(tmp_path / "h.npy", np.zeros((2, 2)))
    assert cli.main(["export", str(path), "--out", str(tmp_path / "new"), "--height",
                     str(tmp_path / "h.npy")]) == 2
    assert not (tmp_path / "new").exists()

    def broken(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise UvbrdfError("disk full")

    monkeypatch.setattr(gltf, "write_glb", broken)
    assert cli.main(["export", str(path), "--out", str(tmp_path / "new")]) == 2
    assert "disk full" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_normal_texture_lights_the_right_side_in_a_gltf_renderer(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # A white Lambertian dome on a *flat* mesh: all its shading comes from the normal texture.
    # VTK's glTF importer (which follows the spec's tangent-space convention) must light the
    # side of the dome that faces the light: right for a light at +x, top for one at +y.
    import pyvista as pv

    n = 40
    ps = 1e-3
    yy, xx = np.mgrid[0:n, 0:n] - (n - 1) / 2
    r2 = (xx**2 + yy**2) / (0.3 * n) ** 2
    inside = r2 < 1
    # height of a dome; rows run along -y, so world y = -row
    g = np.where(inside, 1.0, 0.0)
    nx = np.where(inside, xx / (0.3 * n), 0.0) * g
    ny = np.where(inside, -yy / (0.3 * n), 0.0) * g
    nz = np.sqrt(np.clip(1 - nx**2 - ny**2, 0.05, 1))
    normals = np.stack([nx, ny, nz], -1)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    grid = Grid(8, 4, 4)
    rec = _rec_from_tables(np.full((1, grid.size, 3), 0.8 / np.pi), np.ones((n, n, 1, 3)), grid,
                           ps, normals)
    files = gltf.export_material(rec, tmp_path / "m", ("glb",), height=np.zeros(rec.shape),
                                 report=False)

    def shot(light_dir: tuple[float, float, float]) -> np.ndarray:
        pl = pv.Plotter(off_screen=True, window_size=(200, 200), lighting="none")
        pl.import_gltf(str(files["glb"]))
        for lt in list(pl.renderer.lights):
            pl.renderer.remove_light(lt)
        pl.add_light(pv.Light(position=light_dir, focal_point=(0, 0, 0),
                              light_type="scene light", positional=False))
        pl.camera_position = "xy"
        img = pl.screenshot(None, return_img=True).astype(np.float64).mean(-1)
        pl.close()
        return img

    c = 100
    half = 25
    for d, axis, sign in (((1, 0, 1), 1, 1), ((-1, 0, 1), 1, -1), ((0, 1, 1), 0, -1),
                          ((0, -1, 1), 0, 1)):
        img = shot(d)[c - half:c + half, c - half:c + half]
        lo, hi = (img[:, :half], img[:, half:]) if axis == 1 else (img[:half], img[half:])
        diff = float(hi.mean() - lo.mean())
        assert sign * diff > 5, (d, diff)  # image rows grow downwards: +y is the top half
