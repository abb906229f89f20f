"""The capture simulator (uvbrdf.capture.simulator.simulate): physics of the rendered images,
poses, ground truth."""

from __future__ import annotations

import json
from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from uvbrdf.brdf import models
from uvbrdf.brdf.grid import Grid
from uvbrdf.capture.alignment.pose import look_at, project_with_depth
from uvbrdf.capture.files.capture_io import read_capture
from uvbrdf.capture.printed_target.target_layout import default_layout
from uvbrdf.capture.shading import geometry_at
from uvbrdf.capture.simulator.ground_truth import GroundTruth
from uvbrdf.capture.simulator.hand_held import (
    FLASH_POWER,
    PHONE_DISTORTION,
    add_sensor_noise,
    parse_size,
    phone_camera,
    sample_poses,
)
from uvbrdf.capture.simulator.photo_render import CameraRenderer
from uvbrdf.capture.simulator.scene import Scene, make_scene
from uvbrdf.capture.simulator.simulate import simulate_capture, simulate_rectified_stack
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.errors import UvbrdfError

WHITE = 0.5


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
        "white": models.Lambert(albedo=(WHITE, WHITE, WHITE)),
        "felt": models.Lambert(albedo=(0.2, 0.3, 0.6)),
        "satin": models.CookTorrance(rho_d=0.1, F0=0.3, m=0.35),
        "plastic": models.GGX(rho_d=0.3, F0=0.04, alpha=0.15),
        "chrome": models.CookTorrance(rho_d=0.01, F0=0.9, m=0.05),
    }
    table = np.stack([m.eval_angles(th, td, pd) for m in mats.values()]).astype(np.float32)
    return SmallLibrary(list(mats), table, g)


def _lambert_expect(points, L, axis, E, k, albedo):
    """E cos^k(alpha) cos(theta) / r^2 * albedo / pi for a plane z = 0, computed directly."""
    lv = L - points
    r = np.linalg.norm(lv, axis=-1)
    cos_t = lv[..., 2] / r
    cos_a = np.sum(-lv / r[..., None] * axis, axis=-1)
    return E * (cos_a**k * cos_t / r**2 * albedo / np.pi)[..., None]


# -- the rectified stack ------------------------------------------------------------------------
@pytest.mark.parametrize("offset", [0.0, 0.01])
def test_rectified_lambertian_plane_is_analytic(lib, offset) -> None:
    sc = make_scene("flat", lib, size_mm=60, resolution=30, materials=["white"])
    st, gt = simulate_rectified_stack(lib, sc, n_photos=6, noise=0.0, flash_offset_m=offset,
                                      falloff_exponent=2.0, exposure_level=0.05, seed=1,
                                      n_novel=0)
    pts = sc.world_points().astype(np.float64)
    for q in range(st.n_photos):
        expect = _lambert_expect(pts, gt.light_positions[q], gt.light_axes[q],
                                 gt.light_intensities[q], 2.0, WHITE)
        np.testing.assert_allclose(st.intensities[q], expect, rtol=1e-5)
    assert st.valid.all()
    if offset == 0:
        np.testing.assert_array_equal(st.light_positions, st.camera_positions)


def test_rectified_geometry_matches_the_poses(lib) -> None:
    st, gt = simulate_rectified_stack(lib, n_photos=20, scene_resolution=40, seed=2,
                                      exposure_jitter=0.0, n_novel=1)
    R, t, C = gt.rotations, gt.translations, gt.camera_positions
    np.testing.assert_allclose(np.einsum("qij,qkj->qik", R, R), np.tile(np.eye(3), (20, 1, 1)),
                               atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(C, -np.einsum("qji,qj->qi", R, t), atol=1e-12)
    np.testing.assert_array_equal(st.camera_positions, C)
    # the flash sits 1 cm along the camera's x axis; its axis is the optical axis
    np.testing.assert_allclose(st.light_positions - C, 0.01 * R[:, 0, :], atol=1e-12)
    np.testing.assert_allclose(st.light_axes, R[:, 2, :], atol=1e-12)
    # the optical axis points at the sample centre (within the hand-held jitter)
    s = -C[:, 2] / R[:, 2, 2]
    hit = C + s[:, None] * R[:, 2, :]
    assert np.all(np.abs(hit[:, :2]) <= 0.015 + 1e-9)
    d = np.linalg.norm(C - hit, axis=1)
    assert np.all((d >= 0.15) & (d <= 0.40))
    assert np.all(np.degrees(np.arccos((C - hit)[:, 2] / d)) <= 35.0 + 1e-9)
    # the stack's per-pixel geometry points at the cameras and lights
    geo = st.geometry()
    p = st.world_points.astype(np.float64)[None]
    back = p + geo.view_dist[..., None] * geo.view_dirs
    np.testing.assert_allclose(back, np.broadcast_to(C[:, None, None], back.shape), atol=1e-6)
    np.testing.assert_array_equal(st.world_points, gt.scene.world_points())
    assert st.pixel_size == gt.pixel_size and st.falloff_exponent == gt.falloff_exponent
    # self-consistent E_q: white paper (0.85) at the look-at point reaches exposure_level
    lv = st.light_positions - hit
    r = np.linalg.norm(lv, axis=1)
    level = (st.light_intensities[:, 0] * 0.85 / np.pi * lv[:, 2] / r / r**2
             * np.sum(-lv / r[:, None] * st.light_axes, axis=1) ** 2)
    np.testing.assert_allclose(level, 0.25, rtol=1e-9)
    np.testing.assert_allclose(FLASH_POWER * gt.exposures_s * gt.isos / 100,
                               st.light_intensities[:, 0], rtol=1e-12)
    # documented parallax: plane geometry vs the true 3-D points
    true = geometry_at(gt.scene.surface_points(), C, st.light_positions,
                       st.light_intensities, st.light_axes, st.falloff_exponent)
    # (a point moved by |h| changes the direction to the light by at most asin(|h| / r) and r^2
    # by at most |h| (r1 + r2)); these are the bounds quoted in the module docstring
    a, b = true.light_dirs.astype(np.float64), geo.light_dirs.astype(np.float64)
    ang = np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, -1))
    h = np.abs(gt.height)[None].astype(np.float64)
    relief = float(h.max())
    assert 0.3e-3 < relief < 3e-3
    r1, r2 = true.light_dist.astype(np.float64), geo.light_dist.astype(np.float64)
    assert np.all(ang <= np.arcsin(np.minimum(h / np.minimum(r1, r2), 1)) + 1e-6)
    assert np.degrees(ang).max() < 1.0
    assert np.all(np.abs(r1**2 - r2**2) <= h * (r1 + r2) + 1e-7)


def test_validity_mask_is_lit_seen_and_unsaturated(lib) -> None:
    h = w = 20
    nrm = np.tile([0.0, 0.0, 1.0], (h, w, 1))
    a = np.radians(75.0)
    nrm[:, w // 2:] = [np.sin(a), 0.0, np.cos(a)]  # steep facets facing +x
    sc = Scene(np.zeros((h, w)), nrm, np.ones((h, w, 1)), ("satin",), 2e-3)
    st, gt = simulate_rectified_stack(lib, sc, n_photos=12, noise=0.0, seed=3, n_novel=0,
                                      exposure_level=0.02)
    geo = geometry_at(sc.surface_points(), gt.camera_positions, gt.light_positions,
                      gt.light_intensities, gt.light_axes, gt.falloff_exponent)
    ndl = np.sum(geo.light_dirs * sc.normals, -1)
    ndv = np.sum(geo.view_dirs * sc.normals, -1)
    sat = np.any(st.intensities >= 1.0, axis=-1)
    np.testing.assert_array_equal(st.valid, (ndl > 0) & (ndv > 0) & ~sat)
    assert (~st.valid).any() and st.valid[:, :, : w // 2].all()
    assert np.all(st.intensities[ndl <= 0] == 0)


def test_saturation_clips_and_invalidates(lib) -> None:
    sc = make_scene("flat", lib, size_mm=40, resolution=20, materials=["satin"])
    st, _ = simulate_rectified_stack(lib, sc, n_photos=8, noise=0.01, seed=4, n_novel=0,
                                     exposure_level=1.5)
    assert st.intensities.max() == 1.0
    sat = np.any(st.intensities >= 1.0, axis=-1)
    assert 0.05 < sat.mean() < 0.95
    assert not st.valid[sat].any()
    assert st.meta["saturated_fraction"] == pytest.approx(sat.mean())
    out, s = add_sensor_noise(np.array([[0.5, 1.5], [2.0, 0.2]]), 0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(out, np.array([[0.5, 1.0], [1.0, 0.2]], np.float32))
    np.testing.assert_array_equal(s, [[False, True], [True, False]])
    rgb = np.array([[[0.2, 0.3, 0.4], [0.2, 1.2, 0.4]]])  # one pixel saturates in green only
    out, s = add_sensor_noise(rgb, 0.0, np.random.default_rng(0))
    np.testing.assert_array_equal(s, [[False, True]])
    assert out[0, 1, 1] == 1.0 and out[0, 1, 0] == np.float32(0.2)


def test_shot_noise_variance_follows_the_mean() -> None:
    rng = np.random.default_rng(5)
    noise, read_e = 0.02, 3.0
    for level in (0.02, 0.1, 0.5):
        img = np.full((400, 400), level, np.float32)
        out, _ = add_sensor_noise(img, noise, rng, read_noise_e=read_e)
        expect_var = noise**2 * level + (read_e * noise**2) ** 2
        assert out.var() == pytest.approx(expect_var, rel=0.03)
        assert abs(out.mean() - level) < 4 * np.sqrt(expect_var / img.size)
    # pure shot noise: variance / mean is the same constant (noise^2) at every level
    ratios = []
    for level in (0.05, 0.2, 0.8):
        out, _ = add_sensor_noise(np.full((300, 300), level), noise, rng, read_noise_e=0.0,
                                  saturation=10.0)
        ratios.append(out.var() / out.mean())
    np.testing.assert_allclose(ratios, noise**2, rtol=0.03)
    clean = np.full((3, 3), 0.3)
    np.testing.assert_array_equal(add_sensor_noise(clean, 0.0, rng)[0], clean.astype(np.float32))


def test_parallax_option_is_a_no_op_on_a_flat_sample(lib) -> None:
    sc = make_scene("flat-two-materials", lib, size_mm=40, resolution=24,
                    materials=["felt", "satin"])
    a, _ = simulate_rectified_stack(lib, sc, n_photos=4, noise=0.0, seed=6, n_novel=0)
    b, _ = simulate_rectified_stack(lib, sc, n_photos=4, noise=0.0, seed=6, n_novel=0,
                                    parallax=True)
    np.testing.assert_allclose(b.intensities, a.intensities, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(a.valid, b.valid)


def test_same_seed_same_bytes(lib) -> None:
    kw = dict(n_photos=4, scene_resolution=24, n_novel=2)
    a, ga = simulate_rectified_stack(lib, seed=7, **kw)
    b, gb = simulate_rectified_stack(lib, seed=7, **kw)
    c, _ = simulate_rectified_stack(lib, seed=8, **kw)
    assert a.intensities.tobytes() == b.intensities.tobytes()
    assert a.valid.tobytes() == b.valid.tobytes()
    assert ga.novel_images.tobytes() == gb.novel_images.tobytes()
    assert ga.normals.tobytes() == gb.normals.tobytes()
    assert a.intensities.tobytes() != c.intensities.tobytes()


def test_ground_truth_round_trip(lib, tmp_path) -> None:
    st, gt = simulate_rectified_stack(lib, n_photos=3, scene_resolution=24, seed=9, n_novel=2)
    g2 = GroundTruth.load(gt.save(tmp_path / "gt.npz"))
    for f in ("rotations", "translations", "camera_positions", "light_positions",
              "light_intensities", "K", "dist", "flash_offset", "novel_images",
              "novel_light_positions"):
        np.testing.assert_array_equal(getattr(g2, f), getattr(gt, f), err_msg=f)
    assert g2.material_names == gt.material_names and g2.image_size == gt.image_size
    np.testing.assert_array_equal(g2.labels, gt.labels)
    assert g2.meta["seed"] == 9
    # novel lights are away from the lens (held-out lighting)
    assert np.all(np.linalg.norm(gt.novel_light_positions - gt.novel_camera_positions,
                                 axis=1) > 0.08)
    with pytest.raises(UvbrdfError, match="no such"):
        GroundTruth.load(tmp_path / "missing.npz")


# -- camera photos ---------------------------------------------------------------------------
def test_camera_photo_of_white_paper_is_analytic() -> None:
    cam = phone_camera(160, 120)
    lay = default_layout("A5")
    rend = CameraRenderer(cam, lay, None, supersample=3)
    c = np.array([0.05, -0.03, 0.32])
    R = look_at(c, [0.0, 0.0, 0.0], np.radians(80))
    t = -R @ c
    L = c + R.T @ [0.01, 0.0, 0.0]
    E = np.array([0.1, 0.12, 0.08])
    img = rend.render(R, t, L, R[2], E, 2.0)
    # centre rays of all pixels, intersected with z = 0
    vv, uu = np.mgrid[0:120, 0:160].astype(float)
    d = np.stack([(uu - cam.K[0, 2]) / cam.K[0, 0], (vv - cam.K[1, 2]) / cam.K[1, 1],
                  np.ones_like(uu)], -1) @ R
    hit = c + (-c[2] / d[..., 2])[..., None] * d
    # pixels well inside the (white) window: every sub-ray lands on paper white
    inner = np.all(np.abs(hit[..., :2]) < lay.window_size[0] / 2 - 4e-3, axis=-1)
    assert inner.sum() > 800
    expect = _lambert_expect(hit, L, R[2], E, 2.0, lay.albedo_white)
    rel = np.abs(img[inner] / expect[inner] - 1)
    assert rel.max() < 1e-5


def test_inverse_square_law() -> None:
    cam = phone_camera(64, 48)
    rend = CameraRenderer(cam, default_layout("A5"), None, supersample=2)
    vals = []
    for dist in (0.2, 0.4):
        c = np.array([0.0, 0.0, dist])
        R = look_at(c, [0, 0, 0])
        img = rend.render(R, -R @ c, c, R[2], [1.0, 1.0, 1.0], 0.0)
        vals.append(img[23:25, 31:33].mean(axis=(0, 1)))  # the four pixels around the axis
    np.testing.assert_allclose(vals[0] / vals[1], 4.0, rtol=1e-4)
    np.testing.assert_allclose(vals[0], 0.85 / np.pi / 0.04, rtol=1e-3)


def _match_error(found: np.ndarray, proj: np.ndarray, cols: int, rows: int) -> np.ndarray:
    """Per-corner distance under the best of the four listing orders of a cols x rows grid."""
    g = proj.reshape(rows, cols, 2)
    cands = [g, g[::-1, ::-1], g[:, ::-1], g[::-1, :]]
    errs = [np.linalg.norm(found - cc.reshape(-1, 2), axis=1) for cc in cands]
    return min(errs, key=lambda e: float(e.max()))


@pytest.mark.parametrize("dist", [None, PHONE_DISTORTION])
def test_rendered_checkerboards_are_where_the_camera_projects_them(dist) -> None:
    cam = phone_camera(640, 480, dist=dist)
    lay = default_layout()
    rend = CameraRenderer(cam, lay, None, supersample=3)
    poses = sample_poses(1, np.random.default_rng(11), cam, (0.25, 0.32), 25.0,
                         visible_points=lay.all_corners(), margin_px=20)
    R, t, c = poses.rotations[0], poses.translations[0], poses.centres[0]
    img = rend.render(R, t, c, R[2], [0.3, 0.3, 0.3], 0.0)
    gray = np.clip(img[..., 1] / img[..., 1].max() * 255, 0, 255).astype(np.uint8)
    for b in lay.boards:
        proj, _ = project_with_depth(cam, R, t, b.corners())
        x0, y0 = np.floor(proj.min(0) - 30).astype(int).clip(0)
        x1, y1 = np.ceil(proj.max(0) + 30).astype(int)
        crop = gray[y0:y1, x0:x1]
        ok, found = cv2.findChessboardCornersSB(crop, (b.cols, b.rows))
        assert ok, f"board {b.id} not detected"
        err = _match_error(found.reshape(-1, 2) + [x0, y0], proj, b.cols, b.rows)
        assert np.sqrt(np.mean(err**2)) < 0.15 and err.max() < 0.35, (b.id, err.max())


def test_simulate_capture_writes_a_readable_capture(lib, tmp_path) -> None:
    kw = dict(n_photos=2, width=120, height=90, supersample=2, scene_resolution=32,
              n_novel=2, layout=default_layout("A5"), seed=12,
              distance_range=(0.28, 0.4))
    d = simulate_capture(tmp_path / "cap", lib, **kw)
    cap = read_capture(d)
    assert cap.kind == "photos" and cap.encoding == "linear16" and len(cap) == 2
    gt = GroundTruth.load(d / "gt.npz")
    np.testing.assert_allclose(cap.camera.K, gt.K)
    np.testing.assert_allclose(cap.flash_offset, [0.01, 0.0, 0.0])
    assert cap.falloff_exponent == gt.falloff_exponent == 2.0
    assert [p.exposure_s for p in cap.photos] == pytest.approx(gt.exposures_s.tolist())
    np.testing.assert_allclose(cap.extra["ground_truth"]["light_intensities"],
                               gt.light_intensities)
    photo = cap.read_photo(0)
    assert photo.shape == (90, 120, 3) and 0.02 < photo.mean() < 0.5
    # the window's centre pixel sees the sample: compare with the ground-truth pose
    uv, _ = project_with_depth(cap.camera, gt.rotations[0], gt.translations[0], [[0.0, 0.0, 0.0]])
    assert 0 <= uv[0, 0] < 120 and 0 <= uv[0, 1] < 90
    novel = json.loads((d / "novel" / "novel.json").read_text())
    assert len(novel["photos"]) == 2 and (d / "novel" / "0001.png").is_file()
    assert gt.novel_images.shape == (2, 32, 32, 3)
    # same seed, same bytes (also when photos are rendered in two threads)
    d2 = simulate_capture(tmp_path / "cap2", lib, workers=2, **kw)
    for i in range(2):
        assert (d / f"photos/{i:04d}.png").read_bytes() == (d2 / f"photos/{i:04d}.png").read_bytes()
    srgb = simulate_capture(tmp_path / "cap3", lib, encoding="srgb8", **kw)
    assert cv2.imread(str(srgb / "photos/0000.png"), cv2.IMREAD_UNCHANGED).dtype == np.uint8


def test_bad_inputs(lib, tmp_path) -> None:
    with pytest.raises(UvbrdfError, match="unknown scene preset"):
        simulate_rectified_stack(lib, n_photos=2, scene_preset="marble")
    with pytest.raises(UvbrdfError, match="n_photos"):
        simulate_rectified_stack(lib, n_photos=0)
    with pytest.raises(UvbrdfError, match="noise"):
        simulate_rectified_stack(lib, n_photos=2, noise=-0.1)
    with pytest.raises(UvbrdfError, match="WIDTHxHEIGHT"):
        parse_size("640by480")
    with pytest.raises(UvbrdfError, match=">= 8"):
        parse_size("4x4")
    with pytest.raises(UvbrdfError, match="encoding"):
        simulate_capture(tmp_path / "x", lib, n_photos=1, encoding="jpeg")
    big = make_scene("flat", lib, size_mm=150, resolution=16)
    with pytest.raises(UvbrdfError, match="does not fit"):
        simulate_capture(tmp_path / "y", lib, big, n_photos=1, width=64, height=48)
    with pytest.raises(UvbrdfError, match="n_photos"):
        simulate_capture(tmp_path / "z", lib, n_photos=0)
    with pytest.raises(UvbrdfError, match="whole target"):
        sample_poses(1, np.random.default_rng(0), phone_camera(), (0.05, 0.06),
                     visible_points=default_layout().all_corners(), max_tries=50)
    assert not (tmp_path / "x").exists() and not (tmp_path / "y").exists()


def test_cli_simulate(tmp_path, cache_dir, capsys) -> None:
    from uvbrdf.cli.main import main

    out = tmp_path / "cli-cap"
    rc = main(["simulate", "--out", str(out), "--photos", "2", "--size", "96x72",
               "--library-resolution", "coarse", "--scene-resolution", "24", "--supersample",
               "1", "--novel", "1", "--seed", "3"])
    assert rc == 0
    cap = read_capture(out)
    assert len(cap) == 2 and cap.camera.width == 96
    assert (out / "gt.npz").is_file()
    rect = tmp_path / "cli-stack"
    assert main(["simulate", "--out", str(rect), "--rectified", "--photos", "3",
                 "--library-resolution", "coarse", "--scene-resolution", "16", "--novel",
                 "0"]) == 0
    st = AlignedStack.load(rect / "stack.npz")
    assert st.n_photos == 3 and st.shape == (16, 16)
    assert GroundTruth.load(rect / "gt.npz").n_photos == 3
    assert main(["simulate", "--out", str(tmp_path / "bad"), "--size", "big"]) == 2
    assert "WIDTHxHEIGHT" in capsys.readouterr().err
    assert main(["simulate", "--out", str(tmp_path / "bad"), "--noise", "-1"]) == 2
    assert main(["simulate", "--out", str(tmp_path / "bad"), "--scene", "marble"]) == 2
