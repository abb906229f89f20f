"""Checkerboard detection, board identification, poses, alignment of captures."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from uvbrdf.capture.alignment.align import AlignOptions, align_capture, alignment_errors
from uvbrdf.capture.alignment.detect import detect_boards, detect_charuco, find_checkerboard
from uvbrdf.capture.alignment.pose import (
    Pose,
    apply_homography,
    calibrate_from_views,
    estimate_pose,
    fit_homography,
    pose_errors,
    project_points,
)
from uvbrdf.capture.files.capture_io import CameraModel, read_capture, write_capture
from uvbrdf.capture.files.photo_io import read_photo
from uvbrdf.capture.printed_target.target_layout import default_layout
from uvbrdf.capture.printed_target.target_pattern import albedo_at
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.cli.main import main as cli_main
from uvbrdf.errors import UvbrdfError

K = np.array([[520.0, 0, 319.5], [0, 520.0, 239.5], [0, 0, 1]])


def look_at(C: np.ndarray, roll_deg: float = 0.0) -> np.ndarray:
    """World-to-camera rotation looking at the origin, image down ~ world -y, then rolled."""
    z = -C / np.linalg.norm(C)
    x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    Rz = cv2.Rodrigues(np.array([0, 0, np.radians(roll_deg)]))[0]
    return Rz @ np.stack([x, y, z])


# -- a target image rendered with cv2.warpPerspective from a known homography ---------------------
@pytest.fixture(scope="module")
def page() -> tuple[np.ndarray, np.ndarray]:
    """The target's reflectance rasterised at 10 px/mm, and the pixel -> world matrix."""
    lay = default_layout()
    x0, x1, y0, y1 = lay.extent()
    m, px = 0.012, 1e-4
    x0, x1, y0, y1 = x0 - m, x1 + m, y0 - m, y1 + m
    nw, nh = int((x1 - x0) / px), int((y1 - y0) / px)
    xx, yy = np.meshgrid(x0 + (np.arange(nw) + 0.5) * px, y1 - (np.arange(nh) + 0.5) * px)
    img = albedo_at(lay, np.stack([xx, yy], -1)).astype(np.float32)
    M = np.array([[px, 0, x0 + 0.5 * px], [0, -px, y1 - 0.5 * px], [0, 0, 1]])
    return img, M


def warped_view(page: tuple[np.ndarray, np.ndarray], H: np.ndarray, ss: int = 4) -> np.ndarray:
    """Warp the page by world->image homography H at ss x resolution, then area-average."""
    img, M = page
    A = np.array([[ss, 0, (ss - 1) / 2], [0, ss, (ss - 1) / 2], [0, 0, 1.0]])
    big = cv2.warpPerspective(img, A @ H @ M, (640 * ss, 480 * ss), flags=cv2.INTER_LINEAR,
                              borderValue=0.85)
    return cv2.resize(big, (640, 480), interpolation=cv2.INTER_AREA)


@pytest.mark.parametrize("roll, C", [(0, [0.02, -0.06, 0.40]), (90, [0.05, 0.0, 0.35]),
                                     (180, [-0.03, 0.04, 0.42]), (270, [0.0, 0.03, 0.38]),
                                     (33, [0.1, 0.05, 0.3])])
def test_warped_target_corners_and_identity(page, roll: float, C: list[float]) -> None:
    lay = default_layout()
    C = np.array(C)
    R = look_at(C, roll)
    H = K @ np.c_[R[:, :2], -R @ C]
    det = detect_boards(warped_view(page, H), lay)
    assert sorted(det) == ["BL", "BR", "TL", "TR"]
    err = []
    for bid, d in det.items():
        np.testing.assert_allclose(d.object_points, lay.board(bid).corners())
        proj = apply_homography(H, d.object_points[:, :2])
        err.append(np.sum((d.image_points - proj) ** 2, axis=1))
    e = np.concatenate(err)
    assert np.sqrt(e.mean()) < 0.1, f"corner RMS {np.sqrt(e.mean()):.3f} px"
    assert np.sqrt(e.max()) < 0.3


def test_cut_boards_are_not_misidentified(page) -> None:
    """Boards cut by the image border are absent, never replaced by a sub-grid of a larger one."""
    lay = default_layout()
    C = np.array([0.0, -0.1, 0.2])
    R = look_at(C)
    H = K @ np.c_[R[:, :2], -R @ C]
    det = detect_boards(warped_view(page, H), lay)
    assert sorted(det) == ["TL", "TR"]  # BL and BR run off the bottom of the photo
    for d in det.values():
        assert np.max(np.abs(d.image_points - apply_homography(H, d.object_points[:, :2]))) < 0.3


# -- real photos -----------------------------------------------------------------------------------
def _real_boards(shared_dir: Path) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    out: dict[str, list] = {"left": [], "right": []}
    for f in sorted((shared_dir / "real_photos" / "checkerboards").glob("*.jpg")):
        img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        out["left" if f.name.startswith("left") else "right"].append((img,
                                                                      find_checkerboard(img,
                                                                                        (9, 6))))
    return out


def test_real_checkerboards(shared_dir: Path) -> None:
    boards = _real_boards(shared_dir)
    found = [c for side in boards.values() for _, c in side]
    assert len(found) == 26 and all(c is not None and c.shape == (54, 2) for c in found)
    j, i = np.mgrid[0:6, 0:9]
    obj = np.c_[np.stack([i.ravel(), j.ravel()], -1) * 0.025, np.zeros(54)]
    for side, items in boards.items():
        cs = [c for _, c in items]
        for c in cs:  # stable order: first corner nearest the top-left, rows of 9
            g = c.reshape(6, 9, 2)
            s = g.sum(-1)
            assert s[0, 0] == min(s[0, 0], s[0, -1], s[-1, 0], s[-1, -1])
        cam, rms = calibrate_from_views([obj] * len(cs), cs, (640, 480))
        assert rms < 0.25, f"{side}: calibration RMS {rms:.3f} px"
        assert cam.dist[0] < -0.2  # these lenses have strong barrel distortion
        raw = [fit_homography(obj, c)[1] for c in cs]
        und = [fit_homography(obj, cv2.undistortPoints(c.reshape(-1, 1, 2), cam.K, cam.dist,
                                                       P=cam.K).reshape(-1, 2))[1] for c in cs]
        # distortion, not detection, is what a raw single-board homography misses
        assert np.median(raw) > 0.7
        assert max(und) < 0.3, f"{side}: undistorted homography RMS {max(und):.3f} px"


def test_find_checkerboard_order_is_rotation_stable(shared_dir: Path) -> None:
    img = cv2.imread(str(shared_dir / "real_photos" / "checkerboards" / "left03.jpg"), 0)
    c = find_checkerboard(img, (9, 6))
    c180 = find_checkerboard(img[::-1, ::-1].copy(), (9, 6))
    back = np.array([639, 479]) - c180
    np.testing.assert_allclose(back, c[::-1], atol=0.05)
    assert find_checkerboard(np.full((200, 300), 200, np.uint8), (9, 6)) is None
    with pytest.raises(UvbrdfError, match="inner_corners"):
        find_checkerboard(img, (1, 6))


def _charuco_camera(shared_dir: Path) -> tuple[np.ndarray, np.ndarray]:
    fs = cv2.FileStorage(str(shared_dir / "real_photos" / "charuco" /
                             "tutorial_camera_charuco.yml"), cv2.FILE_STORAGE_READ)
    K_ = fs.getNode("camera_matrix").mat()
    d = fs.getNode("distortion_coefficients").mat().ravel()
    fs.release()
    return K_, d


def test_real_charuco(shared_dir: Path) -> None:
    folder = shared_dir / "real_photos" / "charuco"
    K_, dist = _charuco_camera(shared_dir)
    board = cv2.aruco.CharucoBoard((5, 7), 0.04, 0.02,
                                   cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_6X6_250))
    for name in ("img_00.jpg", "img_01.jpg", "img_02.jpg", "img_03.jpg"):
        r = detect_charuco(cv2.imread(str(folder / name)), board)
        assert r is not None, name
        corners, ids = r
        assert len(ids) >= 20 and len(set(ids.tolist())) == len(ids)
        pose = estimate_pose(board.getChessboardCorners()[ids], corners, K_, dist)
        assert pose.rms < 0.5, f"{name}: reprojection RMS {pose.rms:.3f} px"
        assert 0.3 < np.linalg.norm(pose.t) < 0.6  # the board is ~40-45 cm away
    r = detect_charuco(cv2.imread(str(folder / "chocclusion_original.jpg")), board)
    assert r is not None and 4 <= len(r[1]) < 24  # partially occluded: some corners only
    for name in ("gboriginal.jpg", "gboriginal.png", "choriginal.png", "diamondmarkers.png",
                 "singlemarkersoriginal.jpg"):
        assert detect_charuco(cv2.imread(str(folder / name)), board) is None, name


# -- poses -----------------------------------------------------------------------------------------
def test_pose_accuracy_from_noisy_projections() -> None:
    lay = default_layout()
    X = lay.all_corners()
    rng = np.random.default_rng(7)
    dc, da = [], []
    for C in ([0.0, 0.0, 0.3], [0.08, -0.05, 0.28], [-0.1, 0.05, 0.35], [0.05, 0.1, 0.25],
              [0.0, -0.12, 0.32]):
        C = np.array(C)
        R = look_at(C, rng.uniform(0, 360))
        true = Pose(R, -R @ C)
        uv = project_points(X, true, K) + rng.normal(0, 0.1, (len(X), 2))
        est = estimate_pose(X, uv, K)
        a, b = pose_errors(est, true)
        dc.append(a)
        da.append(np.degrees(b))
        assert est.rms == pytest.approx(0.1 * np.sqrt(2), rel=0.15)  # 2-D noise, 0.1 px per axis
    assert max(dc) < 1e-3, f"camera centre errors {np.round(np.array(dc) * 1e3, 3)} mm"
    assert max(da) < 0.1, f"rotation errors {np.round(da, 4)} deg"
    with pytest.raises(UvbrdfError, match=">= 4"):
        estimate_pose(X[:3], X[:3, :2], K)


def test_calibrate_from_views_recovers_intrinsics() -> None:
    lay = default_layout()
    X = lay.all_corners()
    K0 = np.array([[600.0, 0, 322.0], [0, 600.0, 236.0], [0, 0, 1]])
    d0 = np.array([0.08, -0.15, 0, 0, 0])
    rng = np.random.default_rng(1)
    views = []
    for _ in range(8):
        C = np.r_[rng.uniform(-0.12, 0.12, 2), rng.uniform(0.3, 0.4)]
        R = look_at(C, rng.uniform(0, 360))
        views.append(project_points(X, Pose(R, -R @ C), K0, d0) + rng.normal(0, 0.05,
                                                                           (len(X), 2)))
    cam, rms = calibrate_from_views([X] * 8, views, (640, 480))
    assert rms < 0.08
    assert abs(cam.K[0, 0] - 600) < 3 and abs(cam.K[0, 2] - 322) < 3
    with pytest.raises(UvbrdfError, match=">= 3"):
        calibrate_from_views([X], views[:1], (640, 480))


# -- whole captures --------------------------------------------------------------------------------
def _library():
    """Four analytic materials (matte, shiny, satin, blue) on a coarse grid."""
    from uvbrdf.capture.simulator.scene import _toy_library

    return _toy_library(4)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, AlignedStack]:
    from uvbrdf.capture.simulator.simulate import simulate_capture

    d = simulate_capture(tmp_path_factory.mktemp("sim") / "cap", _library(), n_photos=5,
                         supersample=2, scene_resolution=64, n_novel=1, seed=3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # no photo may be dropped
        stack = align_capture(d, 0.5e-3, progress=False, verbose=False)
    return d, stack


def test_alignment_against_ground_truth(simulated) -> None:
    from uvbrdf.capture.simulator.ground_truth import GroundTruth

    d, st = simulated
    gt = GroundTruth.load(d / "gt.npz")
    assert st.n_photos == 5 and st.meta["dropped"] == {}
    assert st.shape == (200, 200) and st.pixel_size == 0.5e-3
    dc, da, reg, e_rel = [], [], [], []
    w = st.world_points.reshape(-1, 3)
    for k, name in enumerate(st.meta["photos"]):
        i = int(Path(name).stem)
        R = np.array(st.meta["camera_rotations"][k])
        est = Pose(R, -R @ st.camera_positions[k])
        true = Pose(gt.rotations[i], gt.translations[i])
        a, b = pose_errors(est, true)
        dc.append(a)
        da.append(np.degrees(b))
        diff = project_points(w, est, gt.K, gt.dist) - project_points(w, true, gt.K, gt.dist)
        reg.append(np.sqrt(np.mean(np.sum(diff**2, axis=1))))
        e_rel.append(np.max(np.abs(st.light_intensities[k] / gt.light_intensities[i] - 1)))
        np.testing.assert_allclose(st.light_positions[k],
                                   true.centre + true.R.T @ gt.flash_offset, atol=1e-3)
        np.testing.assert_allclose(st.light_axes[k], true.optical_axis, atol=3e-3)
    assert np.median(dc) < 1e-3 and max(dc) < 2e-3, np.round(np.array(dc) * 1e3, 3)
    assert np.median(da) < 0.1, np.round(da, 4)
    assert max(reg) < 0.3, np.round(reg, 3)
    assert max(e_rel) < 0.01, np.round(e_rel, 4)
    assert max(r["rel_residual_median"] for r in st.meta["light_residual"]) < 0.01
    assert st.falloff_exponent == gt.falloff_exponent
    errs = alignment_errors(st, gt)
    np.testing.assert_allclose(errs["centre_mm"], np.array(dc) * 1e3, rtol=1e-9)
    np.testing.assert_allclose(errs["rotation_deg"], da, rtol=1e-9)
    assert np.max(np.abs(errs["registration_px"] - reg)) < 0.01  # subsampled world points
    # the world grid is the sample window, row 0 at the top
    np.testing.assert_allclose(st.world_points[0, 0], [-0.04975, 0.04975, 0], atol=1e-7)
    assert st.valid.mean() > 0.9


def test_rectified_photo_matches_a_direct_render(simulated) -> None:
    """Rectified intensities of the paper margin follow the irradiance model of the stack."""
    d, st = simulated
    from uvbrdf.capture.alignment.rectify import rectification_grid, rectify_photo

    cap = read_capture(d)
    lay = cap.target
    k = 0
    i = int(Path(st.meta["photos"][k]).stem)
    R = np.array(st.meta["camera_rotations"][k])
    pose = Pose(R, -R @ st.camera_positions[k])
    # a strip of white paper between the TL board and the window
    world = rectification_grid(lay, 0.5e-3, (-0.045, -0.01, 0.0515, 0.0555))
    rect, inside, _ = rectify_photo(read_photo(cap.photo_path(i), cap.encoding), world, pose,
                                    cap.camera)
    assert inside.all()
    p = world.reshape(-1, 3).astype(np.float64)
    lv = st.light_positions[k] - p
    r = np.linalg.norm(lv, axis=1)
    cos_t = lv[:, 2] / r
    cos_a = np.sum(-lv / r[:, None] * st.light_axes[k], axis=1)
    pred = (st.light_intensities[k][None] * (lay.albedo_white / np.pi * cos_t
                                             * cos_a**st.falloff_exponent / r**2)[:, None])
    ratio = rect.reshape(-1, 3) / pred
    assert abs(np.median(ratio) - 1) < 0.01


def test_stack_save_load(simulated, tmp_path: Path) -> None:
    _, st = simulated
    p = st.save(tmp_path / "s.npz")
    s2 = AlignedStack.load(p)
    for f in ("intensities", "valid", "world_points", "camera_positions", "light_positions",
              "light_intensities", "light_axes"):
        np.testing.assert_array_equal(getattr(s2, f), getattr(st, f))
    assert s2.meta == json.loads(json.dumps(st.meta))
    g = s2.geometry(slice(0, 2), slice(0, 3))
    assert g.irradiance.shape == (5, 2, 3, 3) and np.all(g.irradiance > 0)


def _copy_capture(src: Path, dst: Path, edit) -> Path:  # noqa: ANN001
    cap = read_capture(src)
    imgs = [cap.read_photo(i) for i in range(len(cap))]
    imgs = edit(imgs)
    return write_capture(dst, imgs, target=cap.target, camera=cap.camera,
                         flash_offset_m=cap.flash_offset, falloff_exponent=cap.falloff_exponent)


def test_bad_photos_are_dropped_with_reasons(simulated, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    src, _ = simulated

    def edit(imgs: list[np.ndarray]) -> list[np.ndarray]:
        blurred = cv2.GaussianBlur(imgs[3], (0, 0), 4.0)
        blank = np.full_like(imgs[0], 0.2)
        saturated = np.clip(imgs[4] * 8.0, 0, 1)
        return imgs[:3] + [blurred, blank, saturated]

    d = _copy_capture(src, tmp_path / "bad", edit)
    out = tmp_path / "stack.npz"
    assert cli_main(["align", str(d), "--out", str(out), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "aligned 3 of 6" in text and "dropped" in text
    st = AlignedStack.load(out)
    assert st.meta["photos"] == ["photos/0000.png", "photos/0001.png", "photos/0002.png"]
    why = st.meta["dropped"]
    assert "blurred" in why["photos/0003.png"]
    assert "boards not found" in why["photos/0004.png"]
    assert "saturated" in why["photos/0005.png"]


def test_too_few_photos_and_bad_inputs(simulated, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    src, _ = simulated
    d = _copy_capture(src, tmp_path / "two", lambda imgs: imgs[:2])
    with pytest.raises(UvbrdfError, match="only 2 usable photos"):
        align_capture(d, progress=False, verbose=False)
    assert cli_main(["align", str(d), "--out", str(tmp_path / "x.npz")]) == 2
    assert "usable photos" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()
    # wrong image size for the camera in capture.json
    cap = read_capture(src)
    small = write_capture(tmp_path / "small", [np.zeros((240, 320, 3), np.float32)] * 3,
                          target=cap.target, camera=cap.camera)
    with pytest.raises(UvbrdfError, match="320x240 but capture.json camera says 640x480"):
        align_capture(small, progress=False, verbose=False)
    # a missing photo and a bad field are named
    shutil.rmtree(tmp_path / "small" / "photos")
    with pytest.raises(UvbrdfError, match=r"photos\[0\].*does not exist"):
        align_capture(small, progress=False, verbose=False)
    j = json.loads((d / "capture.json").read_text())
    j["flash"]["offset_m"] = "right"
    (d / "capture.json").write_text(json.dumps(j))
    with pytest.raises(UvbrdfError, match=r"flash\.offset_m"):
        align_capture(d, progress=False, verbose=False)
    with pytest.raises(UvbrdfError, match="no capture.json"):
        align_capture(tmp_path, progress=False, verbose=False)


def test_rectified_capture(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    imgs = [rng.uniform(0.05, 0.5, (10, 20, 3)).astype(np.float32) for _ in range(3)]
    imgs[1][2, 3] = 1.0  # saturated
    imgs[2][4, 5] = 0.0  # dark
    cps = np.array([[0, 0, 0.3], [0.05, 0, 0.3], [0, 0.05, 0.3]])
    d = write_capture(tmp_path / "r", imgs, kind="rectified", plane=(0.04, 0.02),
                      camera_positions=cps, light_positions=cps + [0.01, 0, 0],
                      light_intensities=[1.0, 2.0, 3.0], falloff_exponent=1.5)
    st = align_capture(d, progress=False, verbose=False)
    assert st.shape == (10, 20) and st.pixel_size == pytest.approx(0.002)
    np.testing.assert_allclose(st.world_points[0, 0], [-0.019, 0.009, 0], atol=1e-7)
    np.testing.assert_allclose(st.world_points[-1, -1], [0.019, -0.009, 0], atol=1e-7)
    np.testing.assert_allclose(st.light_positions, cps + [0.01, 0, 0])
    np.testing.assert_allclose(st.light_intensities[:, 0], [1, 2, 3])
    np.testing.assert_allclose(st.intensities[0], imgs[0], atol=1e-4)
    assert not st.valid[1, 2, 3] and not st.valid[2, 4, 5] and st.valid.sum() == 3 * 200 - 2
    assert st.falloff_exponent == 1.5
    np.testing.assert_allclose(np.linalg.norm(st.light_axes, axis=1), 1.0)


def test_self_calibration_without_camera(simulated, tmp_path: Path) -> None:
    """Without intrinsics in capture.json (and no EXIF) the camera is calibrated from the boards."""
    src, ref = simulated
    cap = read_capture(src)
    imgs = [cap.read_photo(i) for i in range(len(cap))]
    d = write_capture(tmp_path / "nocam", imgs, target=cap.target,
                      flash_offset_m=cap.flash_offset, falloff_exponent=cap.falloff_exponent)
    st = align_capture(d, 1e-3, progress=False, verbose=False)
    cam = st.meta["camera"]
    assert cam["source"] == "self-calibrated" and cam["calibration_rms_px"] < 0.2
    assert abs(cam["K"][0][0] - cap.camera.K[0, 0]) < 0.01 * cap.camera.K[0, 0]
    assert np.max(np.linalg.norm(st.camera_positions - ref.camera_positions, axis=1)) < 0.003
    assert isinstance(CameraModel.from_json(cam), CameraModel)
    with pytest.raises(UvbrdfError, match="no 35 mm-equivalent focal length"):
        align_capture(d, options=AlignOptions(intrinsics="exif"), progress=False, verbose=False)
    with pytest.raises(UvbrdfError, match="no 'camera' field"):
        align_capture(d, options=AlignOptions(intrinsics="capture"), progress=False,
                      verbose=False)
    with pytest.warns(DeprecationWarning, match=r"pass intrinsics as AlignOptions\(\.\.\.\)"), \
            pytest.raises(UvbrdfError, match="no 'camera' field"):
        align_capture(d, progress=False, verbose=False, intrinsics="capture")  # former keyword
    with pytest.raises(TypeError, match="unexpected keyword argument 'intrinsic'"):
        align_capture(d, progress=False, verbose=False, intrinsic="capture")


def test_intrinsics_from_exif_of_jpeg_photos(tmp_path: Path) -> None:
    from PIL import Image

    from uvbrdf.capture.alignment.align import _intrinsics

    (tmp_path / "photos").mkdir()
    for i in range(2):
        ex = Image.Exif()
        ex.get_ifd(0x8769)[0xA405] = 27  # FocalLengthIn35mmFilm
        Image.fromarray(np.zeros((480, 640, 3), np.uint8)).save(tmp_path / f"photos/{i}.jpg",
                                                                exif=ex.tobytes())
    (tmp_path / "capture.json").write_text(json.dumps({
        "format": "uvbrdf-capture/1", "kind": "photos", "encoding": "srgb8",
        "target": default_layout().to_json(),
        "photos": [{"file": f"photos/{i}.jpg"} for i in range(2)]}))
    cap = read_capture(tmp_path)
    cam, info = _intrinsics(cap, {0: (640, 480), 1: (640, 480)}, {}, "auto")
    assert info["source"] == "exif"
    assert cam.K[0, 0] == pytest.approx(27 * 800 / 43.2666, rel=1e-6)
    with pytest.raises(UvbrdfError, match="too few photos with boards"):
        _intrinsics(cap, {0: (640, 480)}, {}, "self")
    with pytest.raises(UvbrdfError, match="intrinsics must be"):
        _intrinsics(cap, {0: (640, 480)}, {}, "guess")
