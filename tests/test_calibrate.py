"""``uvbrdf calibrate``: intrinsics from real board photos (OpenCV's samples in ../shared)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from uvbrdf.capture.alignment.calibrate import calibrate_camera, write_intrinsics
from uvbrdf.capture.files.capture_io import read_capture, read_intrinsics
from uvbrdf.cli.main import main
from uvbrdf.errors import UvbrdfError


def _reference_charuco(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """camera_matrix and distortion_coefficients of OpenCV's tutorial_camera_charuco.yml."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    K, dist = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    fs.release()
    return K, dist.ravel()


def test_charuco_matches_the_reference_intrinsics(shared_dir: Path) -> None:
    d = shared_dir / "real_photos" / "charuco"
    photos = [d / f"img_0{i}.jpg" for i in range(4)]  # the photos the reference came from
    with pytest.warns(UserWarning, match="poorly constrained: focal length"):
        cal = calibrate_camera(photos, "charuco", pattern=(5, 7), square_m=0.04, marker_m=0.02,
                               progress=False)
    K_ref, _ = _reference_charuco(d / "tutorial_camera_charuco.yml")
    K, sd = cal.camera.K, cal.extra["std_px"]
    assert (cal.camera.width, cal.camera.height) == (640, 480)
    assert len(cal.views) == 4 and not cal.dropped
    # the same data and model as OpenCV's tutorial: within 2 % and within 1 sigma
    for (r, c), s in (((0, 0), "fx"), ((1, 1), "fy")):
        assert abs(K[r, c] - K_ref[r, c]) < min(0.02 * K_ref[r, c], sd[s]), s
    for (r, c), s in (((0, 2), "cx"), ((1, 2), "cy")):
        assert abs(K[r, c] - K_ref[r, c]) < max(4.0, sd[s]), s
    assert cal.rms_px < 0.25  # the reference's average reprojection error is 0.18 px


def test_checkerboard_left_camera(shared_dir: Path, tmp_path: Path) -> None:
    d = shared_dir / "real_photos" / "checkerboards"
    left = sorted(d.glob("left*.jpg"))
    cal = calibrate_camera(left, "checkerboard", pattern=(9, 6), square_m=0.025, progress=False)
    K = cal.camera.K
    assert len(cal.views) == 13 and cal.rms_px < 0.25
    assert cal.extra["std_px"]["fx"] < 0.002 * K[0, 0]  # 13 varied views: well constrained
    assert cal.camera.dist[0] < -0.2  # strong barrel distortion
    # two disjoint halves of the photos agree within a few of their own sigmas
    a = calibrate_camera(left[::2], "checkerboard", pattern=(9, 6), progress=False)
    b = calibrate_camera(left[1::2], "checkerboard", pattern=(9, 6), progress=False)
    tol = 4 * np.hypot(a.extra["std_px"]["fx"], b.extra["std_px"]["fx"])
    assert abs(a.camera.K[0, 0] - b.camera.K[0, 0]) < tol
    assert abs(a.camera.K[0, 0] - K[0, 0]) < 0.01 * K[0, 0]
    # undistorting with the result straightens the board's rows (they are straight lines)
    img = cv2.imread(str(left[0]), cv2.IMREAD_GRAYSCALE)
    from uvbrdf.capture.alignment.detect import find_checkerboard

    c = find_checkerboard(img, (9, 6)).reshape(-1, 1, 2)
    und = cv2.undistortPoints(c, K, cal.camera.dist, P=K).reshape(6, 9, 2)

    def bend(rows: np.ndarray) -> float:
        out = []
        for r in rows:
            A = np.c_[r[:, 0], np.ones(9)]
            res = np.linalg.lstsq(A, r[:, 1], rcond=None)[1]
            out.append(float(np.sqrt(res[0] / 9)))
        return float(np.mean(out))

    assert bend(und) < 0.3 * bend(c.reshape(6, 9, 2))
    p = write_intrinsics(cal, tmp_path / "intrinsics.json")
    assert np.allclose(read_intrinsics(p).K, K)
    doc = json.loads(p.read_text())
    assert doc["board"]["pattern"] == [9, 6] and len(doc["views"]) == 13
    with pytest.raises(UvbrdfError, match="already exists"):
        write_intrinsics(cal, p)


def test_calibrate_errors(shared_dir: Path, tmp_path: Path) -> None:
    d = shared_dir / "real_photos"
    few = sorted((d / "checkerboards").glob("left0[12].jpg"))
    with pytest.raises(UvbrdfError, match=r"found in 2 photos \(need >= 3\)"):
        calibrate_camera(few, "checkerboard", pattern=(9, 6), progress=False)
    blank = []
    for i in range(3):
        blank.append(tmp_path / f"blank{i}.png")
        cv2.imwrite(str(blank[-1]), np.full((48, 64), 200 + i, np.uint8))
    with pytest.raises(UvbrdfError, match=r"found in 0 photos.*blank0.png: no 9x6 checkerboard"):
        calibrate_camera(blank, "checkerboard", pattern=(9, 6), progress=False)
    with pytest.raises(UvbrdfError, match=r"found in 0 photos.*0 ChArUco corners found"):
        calibrate_camera(blank, "charuco", pattern=(5, 7), square_m=0.04, marker_m=0.02,
                         progress=False)
    with pytest.raises(UvbrdfError, match="--pattern COLS ROWS"):
        calibrate_camera(few, "checkerboard", progress=False)
    with pytest.raises(UvbrdfError, match="needs --square-mm and --marker-mm"):
        calibrate_camera(few, "charuco", pattern=(5, 7), progress=False)
    with pytest.raises(UvbrdfError, match="board must be one of"):
        calibrate_camera(few, "circles", progress=False)
    (tmp_path / "empty").mkdir()
    with pytest.raises(UvbrdfError, match="no photos to calibrate from"):
        calibrate_camera(tmp_path / "empty", "checkerboard", pattern=(9, 6), progress=False)
    with pytest.raises(UvbrdfError, match="different sizes"):
        calibrate_camera(few[:1] + blank, "checkerboard", pattern=(9, 6), progress=False)


def test_cli_calibrate_then_init_reuses_it(shared_dir: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    d = shared_dir / "real_photos" / "checkerboards"
    out = tmp_path / "intrinsics.json"
    photos = [str(p) for p in sorted(d.glob("right0*.jpg"))]
    argv = ["calibrate", *photos, "--board", "checkerboard", "--pattern", "9", "6",
            "--square-mm", "25", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    m = re.search(r"fx ([\d.]+) \+- ([\d.]+) px", text)
    assert m and abs(float(m[1]) - read_intrinsics(out).K[0, 0]) < 0.05
    assert main(argv) == 2 and "already exists" in capsys.readouterr().err
    # init copies it into the capture; capture.json refers to it
    assert main(["init", str(d), "--out", str(tmp_path / "cap"), "--intrinsics", str(out),
                 "--no-progress"]) == 0
    cap = read_capture(tmp_path / "cap")
    assert np.allclose(cap.camera.K, read_intrinsics(out).K)
    j = json.loads((tmp_path / "cap" / "capture.json").read_text())
    assert j["camera"] == {"intrinsics": "intrinsics.json"}

