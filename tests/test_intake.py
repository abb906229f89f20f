"""``uvbrdf init``: photos or a video -> a capture folder (uvbrdf.capture.ingest.intake)."""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from uvbrdf.capture.files.capture_io import read_capture
from uvbrdf.capture.files.exif import intrinsics_from_exif, read_exif
from uvbrdf.capture.files.source_photos import (
    SourcePhoto,
    apply_orientation,
    list_photos,
    load_photo,
)
from uvbrdf.capture.ingest import intake
from uvbrdf.capture.ingest.intake import init_capture
from uvbrdf.capture.printed_target.target_layout import default_layout
from uvbrdf.capture.printed_target.target_pattern import albedo_at
from uvbrdf.cli.main import main
from uvbrdf.common.colour import linear_to_srgb
from uvbrdf.errors import UvbrdfError

K = intrinsics_from_exif(None, 640, 480, focal_35mm=27.0)  # the camera the EXIF below names


def _look_at(C: np.ndarray, roll_deg: float) -> np.ndarray:
    z = -C / np.linalg.norm(C)  # forward
    x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    R0 = np.stack([x, np.cross(z, x), z])  # world -> camera (x right, y down), right-handed
    a = np.radians(roll_deg)
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    return Rz @ R0


@pytest.fixture(scope="module")
def page() -> tuple[np.ndarray, np.ndarray]:
    """The default target's printed reflectance at 8 px/mm and its pixel -> world matrix."""
    lay = default_layout()
    x0, x1, y0, y1 = lay.extent()
    m, px = 0.012, 1.25e-4
    x0, x1, y0, y1 = x0 - m, x1 + m, y0 - m, y1 + m
    nw, nh = int((x1 - x0) / px), int((y1 - y0) / px)
    xx, yy = np.meshgrid(x0 + (np.arange(nw) + 0.5) * px, y1 - (np.arange(nh) + 0.5) * px)
    img = albedo_at(lay, np.stack([xx, yy], -1)).astype(np.float32)
    M = np.array([[px, 0, x0 + 0.5 * px], [0, -px, y1 - 0.5 * px], [0, 0, 1]])
    return img, M


def _view(page: tuple[np.ndarray, np.ndarray], C: list[float], roll: float = 90.0,
          blur: float = 0.0) -> np.ndarray:
    """An 8-bit sRGB-ish 640 x 480 photo of the target from camera centre C (metres)."""
    img, M = page
    C = np.asarray(C, dtype=float)
    R = _look_at(C, roll)
    H = K @ np.c_[R[:, :2], -R @ C]
    v = cv2.warpPerspective(img, H @ M, (640, 480), flags=cv2.INTER_AREA, borderValue=0.85)
    if blur:
        v = cv2.GaussianBlur(v, (0, 0), blur)
    g = np.round(255 * np.clip(v, 0, 1) ** (1 / 2.2)).astype(np.uint8)
    return np.repeat(g[..., None], 3, axis=-1)


VIEWS = [[0.02, -0.03, 0.42], [-0.04, 0.02, 0.40], [0.05, 0.04, 0.44]]


def _exif(f35: float | None = 27.0, exposure: float = 0.01, iso: int = 100, wb: int = 1,
          orientation: int | None = None, flash: int = 1) -> bytes:
    ex = Image.Exif()
    ex[0x010F], ex[0x0110] = "TestMaker", "Phone 1"
    if orientation is not None:
        ex[0x0112] = orientation
    ifd = ex.get_ifd(0x8769)
    ifd[0x829A], ifd[0x8827], ifd[0xA403], ifd[0x9209] = exposure, iso, wb, flash
    if f35 is not None:
        ifd[0xA405], ifd[0x920A] = f35, 4.0
    return ex.tobytes()


def _jpegs(folder: Path, imgs: list[np.ndarray], **exif: object) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i, im in enumerate(imgs):
        p = folder / f"IMG_{i:04d}.JPG"
        Image.fromarray(im).save(p, quality=95, exif=_exif(**exif))  # type: ignore[arg-type]
        out.append(p)
    return out


def _small(n: int = 2, h: int = 6, w: int = 8, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, (h, w, 3), dtype=np.uint8) for _ in range(n)]


def _quiet(**kw: object) -> dict[str, object]:
    return {"progress": False, "verbose": False, **kw}


# -- photos -----------------------------------------------------------------------------------
def test_jpeg_photos_to_capture_and_alignment(page, tmp_path: Path) -> None:
    from uvbrdf.capture.alignment.align import align_capture

    src = _jpegs(tmp_path / "phone", [_view(page, c) for c in VIEWS])
    out = init_capture(tmp_path / "phone", tmp_path / "cap", flash_offset=[0.008, -0.002, 0],
                       **_quiet())
    cap = read_capture(out)
    assert (cap.kind, cap.encoding, len(cap)) == ("photos", "srgb8", 3)
    assert cap.target == default_layout()
    np.testing.assert_allclose(cap.flash_offset, [0.008, -0.002, 0])
    # the camera from EXIF: 27 mm equivalent on a 640 x 480 photo
    assert cap.camera.K[0, 0] == pytest.approx(27 * 800 / 43.2666, rel=1e-6)
    j = json.loads((out / "capture.json").read_text())
    assert "EXIF" in j["camera"]["source"] and j["flash"]["source"].startswith("given")
    assert j["intake"]["camera"] == {"make": "TestMaker", "model": "Phone 1", "focal_mm": 4.0,
                                     "focal_35mm": 27.0}
    assert [p["source"] for p in j["photos"]] == [p.name for p in src]
    assert all(p["exposure_s"] == 0.01 and p["iso"] == 100 and p["white_balance"] == "manual"
               for p in j["photos"])
    # upright JPEGs are copied byte for byte
    assert (out / j["photos"][0]["file"]).read_bytes() == src[0].read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap", "phone"]
    st = align_capture(out, 1e-3, progress=False, verbose=False)
    assert st.n_photos == 3 and st.meta["camera"]["source"] == "capture.json"


def test_orientation_is_applied(tmp_path: Path) -> None:
    a = np.zeros((6, 8, 3), np.uint8)
    a[:2, :2] = 255  # top-left white as stored
    _jpegs(tmp_path / "src", [a, a], orientation=6)
    out = init_capture(tmp_path / "src", tmp_path / "cap", **_quiet())
    cap = read_capture(out)
    img = cap.read_photo(0)
    assert img.shape == (8, 6, 3)  # rotated 90 degrees clockwise to display
    assert img[0, -1].min() > 0.5 and img[-1, 0].max() < 0.2  # the corner is now top-right
    ex = read_exif(cap.photo_path(0))
    assert ex["orientation"] == 1 and ex["focal_35mm"] == 27.0  # EXIF kept, orientation reset
    assert cap.camera.width == 6 and cap.camera.height == 8


def test_apply_orientation_matches_pillow() -> None:
    from PIL import ImageOps

    a = np.arange(4 * 5 * 3, dtype=np.uint8).reshape(4, 5, 3)
    for o in range(1, 9):
        im = Image.fromarray(a)
        ex = im.getexif()
        ex[0x0112] = o
        im.info["exif"] = ex.tobytes()
        want = np.asarray(ImageOps.exif_transpose(im))
        np.testing.assert_array_equal(apply_orientation(a, o), want, err_msg=f"orientation {o}")
    with pytest.raises(UvbrdfError, match="1..8"):
        apply_orientation(a, 9)


def test_heic_photos(tmp_path: Path) -> None:
    pytest.importorskip("pillow_heif", reason="pillow-heif is not installed")
    import pillow_heif

    pillow_heif.register_heif_opener()
    (tmp_path / "src").mkdir()
    imgs = _small(1, 16, 24) + [np.tile(np.uint8([200, 120, 40]), (16, 24, 1))]
    for i, im in enumerate(imgs):
        Image.fromarray(im).save(tmp_path / "src" / f"IMG_{i}.HEIC", quality=95,
                                 exif=_exif(f35=26.0))
    out = init_capture(tmp_path / "src", tmp_path / "cap", **_quiet())
    cap = read_capture(out)
    assert cap.encoding == "srgb8" and [p.file for p in cap.photos] == ["photos/0000.png",
                                                                         "photos/0001.png"]
    assert cap.read_photo(1).shape == (16, 24, 3)
    np.testing.assert_allclose(linear_to_srgb(cap.read_photo(1)).mean(axis=(0, 1)) * 255,
                               [200, 120, 40], atol=6)  # colours in RGB order
    assert cap.camera.K[0, 0] == pytest.approx(26 * np.hypot(24, 16) / 43.2666, rel=1e-6)
    assert read_exif(cap.photo_path(0))["focal_35mm"] == 26.0


def test_heic_without_its_reader(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "IMG_1.heic").write_bytes(b"\x00\x00\x00\x18ftypheic")
    monkeypatch.setitem(sys.modules, "pillow_heif", None)  # import fails
    with pytest.raises(UvbrdfError, match=r"IMG_1.heic: reading HEIC/HEIF photos needs "
                                          r"pillow-heif \(pip install pillow-heif\)"):
        init_capture(tmp_path / "src", tmp_path / "cap", **_quiet())
    assert not (tmp_path / "cap").exists()


def test_sixteen_bit_png_is_linear_and_depths_must_agree(tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    for i in range(2):
        cv2.imwrite(str(tmp_path / "src" / f"{i}.png"), np.full((4, 6, 3), 30000, np.uint16))
    cap = read_capture(init_capture(tmp_path / "src", tmp_path / "cap", **_quiet()))
    assert cap.encoding == "linear16"
    assert float(cap.read_photo(0)[0, 0, 0]) == pytest.approx(30000 / 65535, abs=1e-6)
    cv2.imwrite(str(tmp_path / "src" / "2.png"), np.full((4, 6, 3), 100, np.uint8))
    with pytest.raises(UvbrdfError, match="mixes 8-bit and 16-bit"):
        init_capture(tmp_path / "src", tmp_path / "cap2", **_quiet())


def test_raw_and_jpeg_pairs_keep_the_raw(tmp_path: Path) -> None:
    for n in ("A.DNG", "A.JPG", "B.jpg", "c.tiff", "x.txt"):
        (tmp_path / n).write_bytes(b"")
    (tmp_path / "sub").mkdir()
    assert [p.name for p in list_photos(tmp_path)] == ["A.DNG", "B.jpg", "c.tiff"]


# -- bad input --------------------------------------------------------------------------------
def test_empty_folder(tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "notes.txt").write_text("no photos")
    with pytest.raises(UvbrdfError, match=r"src: no photos here \(JPEG, HEIC/HEIF, DNG"):
        init_capture(tmp_path / "src", tmp_path / "cap", **_quiet())
    with pytest.raises(UvbrdfError, match="no such folder or video"):
        init_capture(tmp_path / "nothere", tmp_path / "cap", **_quiet())
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(UvbrdfError, match="give a folder of photos or a video"):
        init_capture(tmp_path / "a.txt", tmp_path / "cap", **_quiet())
    assert not (tmp_path / "cap").exists()


def test_photos_of_different_sizes(tmp_path: Path) -> None:
    _jpegs(tmp_path / "a", _small(1, 6, 8) + _small(1, 8, 6))
    with pytest.raises(UvbrdfError, match=r"different sizes \(.* is 6x8; .* is 8x6\).*"
                                          "rotation lock"):
        init_capture(tmp_path / "a", tmp_path / "cap", **_quiet())
    _jpegs(tmp_path / "b", _small(1, 6, 8) + _small(1, 10, 12))
    with pytest.raises(UvbrdfError, match="different sizes.*remove the odd ones"):
        init_capture(tmp_path / "b", tmp_path / "cap", **_quiet())
    assert not (tmp_path / "cap").exists()


def test_grey_scale_photos_warn(tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    for i in range(2):
        Image.fromarray(np.full((6, 8), 120, np.uint8)).save(tmp_path / "src" / f"{i}.png")
    with pytest.warns(UserWarning, match="grey-scale photos: colour is lost"):
        out = init_capture(tmp_path / "src", tmp_path / "cap", **_quiet())
    img = read_capture(out).read_photo(0)
    assert img.shape == (6, 8, 3) and np.allclose(img, img[..., :1])


def test_unknown_intrinsics_and_no_exif_say_self_calibration(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "src").mkdir()
    for i, im in enumerate(_small(2)):
        Image.fromarray(im).save(tmp_path / "src" / f"{i}.png")
    out = init_capture(tmp_path / "src", tmp_path / "cap", progress=False, verbose=True)
    text = capsys.readouterr().out
    assert "intrinsics: unknown" in text and "self-calibrate the camera from the boards" in text
    assert "flash offset: not given, using the default [0, 0, 0] mm" in text
    assert "assuming the default A4 target" in text
    j = json.loads((out / "capture.json").read_text())
    assert "camera" not in j and read_capture(out).camera is None
    assert j["flash"] == {"offset_m": [0.0, 0.0, 0.0], "falloff_exponent": 0.0,
                          "source": "default: flash at the lens (collocated approximation), "
                                    "not measured"}
    assert any("self-calibrate" in n for n in j["intake"]["notes"])


def test_exposure_and_white_balance_varying_warn(tmp_path: Path) -> None:
    d = tmp_path / "src"
    _jpegs(d, _small(1), exposure=0.01, iso=100, wb=0)
    Image.fromarray(_small(1, seed=1)[0]).save(d / "IMG_9.JPG",
                                               exif=_exif(exposure=0.02, iso=200, wb=1, flash=0))
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        init_capture(d, tmp_path / "cap", **_quiet())
    msgs = " | ".join(str(x.message) for x in w)
    assert "exposure time varies between photos (0.01-0.02 s)" in msgs
    assert "ISO varies between photos (100-200)" in msgs
    assert "white balance varies between photos" in msgs
    assert "flash did not fire in 1 photos (IMG_9.JPG)" in msgs
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        _jpegs(tmp_path / "same", _small(2), wb=1)
        init_capture(tmp_path / "same", tmp_path / "cap2", **_quiet())
    assert not [x for x in w if ("varies" in str(x.message) or "flash" in str(x.message))
                and "no board" not in str(x.message)]
    assert not [x for x in w if "EXIF holds no exposure time" in str(x.message)]
    # no exposure in the EXIF at all: nothing shows that it stayed the same
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        for i, im in enumerate(_small(2)):
            Image.fromarray(im).save(tmp_path / "plain" / f"{i}.jpg" if i else
                                     _mkdir(tmp_path / "plain") / f"{i}.jpg")
        init_capture(tmp_path / "plain", tmp_path / "cap3", **_quiet())
    assert [x for x in w if "EXIF holds no exposure time" in str(x.message)
            and "exposure may vary between photos" in str(x.message)]


def test_existing_output_is_refused_unless_force(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    _jpegs(tmp_path / "src", _small(2))
    out = init_capture(tmp_path / "src", tmp_path / "cap", **_quiet())
    before = (out / "capture.json").read_text()
    with pytest.raises(UvbrdfError, match="cap: already exists; .*--force"):
        init_capture(tmp_path / "src", out, **_quiet())
    with pytest.raises(UvbrdfError, match="would replace the photos' folder"):
        init_capture(tmp_path / "src", tmp_path / "src", force=True, **_quiet())
    # a failure half-way leaves the old capture as it was and no temporary folder
    real = intake._write_source

    def failing(tmp: Path, i: int, ph: SourcePhoto) -> dict:
        if i == 1:
            raise OSError("disk full")
        return real(tmp, i, ph)

    monkeypatch.setattr(intake, "_write_source", failing)
    with pytest.raises(OSError, match="disk full"):
        init_capture(tmp_path / "src", out, force=True, flash_offset=[0.01, 0, 0], **_quiet())
    assert (out / "capture.json").read_text() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap", "src"]
    with pytest.raises(OSError):
        init_capture(tmp_path / "src", tmp_path / "new", **_quiet())
    assert not (tmp_path / "new").exists()
    monkeypatch.setattr(intake, "_write_source", real)
    init_capture(tmp_path / "src", out, force=True, flash_offset=[0.01, 0, 0], **_quiet())
    assert read_capture(out).flash_offset[0] == 0.01
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap", "src"]


def test_intrinsics_file_is_copied_and_checked(tmp_path: Path) -> None:
    _jpegs(tmp_path / "src", _small(2))
    doc = {"format": "uvbrdf-intrinsics/1", "K": [[9, 0, 3.5], [0, 9, 2.5], [0, 0, 1]],
           "dist": [0.01, 0, 0, 0, 0], "width": 8, "height": 6}
    (tmp_path / "intr.json").write_text(json.dumps(doc))
    out = init_capture(tmp_path / "src", tmp_path / "cap", intrinsics=tmp_path / "intr.json",
                       **_quiet())
    j = json.loads((out / "capture.json").read_text())
    assert j["camera"] == {"intrinsics": "intrinsics.json"}
    assert read_capture(out).camera.dist[0] == 0.01
    (tmp_path / "intr.json").write_text(json.dumps(dict(doc, width=640, height=480)))
    with pytest.raises(UvbrdfError, match="calibrated for 640x480 photos, but these are 8x6"):
        init_capture(tmp_path / "src", tmp_path / "cap2", intrinsics=tmp_path / "intr.json",
                     **_quiet())


def test_flash_offset_is_checked(tmp_path: Path) -> None:
    _jpegs(tmp_path / "src", _small(2))
    with pytest.raises(UvbrdfError, match="more than 10 cm"):
        init_capture(tmp_path / "src", tmp_path / "cap", flash_offset=[10, 0, 0], **_quiet())
    with pytest.raises(UvbrdfError, match="3 finite numbers"):
        init_capture(tmp_path / "src", tmp_path / "cap", flash_offset=[0.01, 0], **_quiet())


def test_load_photo_errors(tmp_path: Path) -> None:
    (tmp_path / "bad.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(UvbrdfError, match="bad.jpg: cannot"):
        load_photo(tmp_path / "bad.jpg")
    (tmp_path / "bad.dng").write_bytes(b"II*\x00not a raw")
    with pytest.raises(UvbrdfError, match="bad.dng: cannot read as a camera RAW/DNG"):
        load_photo(tmp_path / "bad.dng")
    with pytest.raises(UvbrdfError, match="not a photo this tool reads"):
        load_photo(tmp_path / "a.gif")


# -- video ------------------------------------------------------------------------------------
def _write_video(path: Path, frames: list[np.ndarray], fps: int = 10) -> Path:
    av = pytest.importorskip("av", reason="PyAV is not installed")
    with av.open(str(path), "w") as c:
        s = c.add_stream("mpeg4", rate=fps)
        s.width, s.height = frames[0].shape[1], frames[0].shape[0]
        s.pix_fmt = "yuv420p"
        s.bit_rate = 8_000_000
        for f in frames:
            for pkt in s.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                c.mux(pkt)
        for pkt in s.encode():
            c.mux(pkt)
    return path


def test_video_keeps_sharp_frames_with_all_boards(page, tmp_path: Path) -> None:
    frames = []
    for k in range(6):
        C = [0.02 * np.cos(k), 0.02 * np.sin(k), 0.42]
        blur = 2.5 if k in (1, 4) else 0.0  # motion-blurred frames
        frames.append((_view(page, C, blur=blur) * [1.0, 0.85, 0.6]).astype(np.uint8))  # warm
    frames[5] = _view(page, [0.0, 0.0, 0.16])  # too close: a board out of view
    _write_video(tmp_path / "scan.mp4", frames)
    out = init_capture(tmp_path, tmp_path / "cap", n_frames=2, **_quiet())  # the folder
    cap = read_capture(out)
    j = json.loads((out / "capture.json").read_text())
    assert len(cap) == 2 and cap.encoding == "srgb8" and cap.camera is None
    times = [p["frame_time_s"] for p in j["photos"]]
    assert times == sorted(times)
    kept = {round(t * 10) for t in times}  # frame indices at 10 fps
    assert len(kept) == 2 and not kept & {1, 4, 5}, kept
    r, g, b = cap.read_photo(0).reshape(-1, 3).mean(axis=0)  # the torch's warm tint survives
    assert r > g > b
    assert all(p["source"] == "scan.mp4" for p in j["photos"])
    assert j["intake"]["kind"] == "video"


def test_video_with_no_usable_frame(tmp_path: Path) -> None:
    frames = [np.full((96, 128, 3), 40 + 10 * i, np.uint8) for i in range(5)]
    vid = _write_video(tmp_path / "dark.mp4", frames)
    with pytest.raises(UvbrdfError, match=r"dark.mp4: no usable frame: none of the \d+ sharpest "
                                          r"frames \(of 5\) shows all 4 boards"):
        init_capture(vid, tmp_path / "cap", **_quiet())
    assert not (tmp_path / "cap").exists()
    (tmp_path / "junk.mp4").write_bytes(b"not a video at all")
    with pytest.raises(UvbrdfError, match="holds 2 videos and no photos; name one video"):
        init_capture(tmp_path, tmp_path / "cap", **_quiet())
    with pytest.raises(UvbrdfError, match="junk.mp4: cannot"):
        init_capture(tmp_path / "junk.mp4", tmp_path / "cap", **_quiet())


# -- CLI --------------------------------------------------------------------------------------
def test_cli_init(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _jpegs(tmp_path / "src", _small(2))
    out = tmp_path / "cap"
    argv = ["init", str(tmp_path / "src"), "--out", str(out), "--flash-offset", "10", "-2", "0",
            "--no-progress"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "capture ready" in text and "uvbrdf align" in text
    np.testing.assert_allclose(read_capture(out).flash_offset, [0.01, -0.002, 0])
    assert main(argv) == 2
    assert "already exists" in capsys.readouterr().err
    assert main(argv + ["--force"]) == 0


def test_readme_scanning_commands_run(page, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    """The README's protocol: its `uvbrdf target`, `init` and `run` commands, as written."""
    import re
    import shlex

    from uvbrdf.capture.alignment.calibrate import Calibration, write_intrinsics
    from uvbrdf.capture.files.capture_io import CameraModel

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme.split("## Scanning your own material", 1)[1].split("\n## ", 1)[0]
    target_cmd = re.search(r"`(uvbrdf target [^`]+)`", section)[1]
    block = re.search(r"```bash\n(.*?)```", section, re.S)[1]
    lines = [ln.strip() for ln in block.splitlines() if ln.strip()]
    assert lines[0].startswith("uvbrdf init photos/ --out capture")
    assert lines[1].startswith("uvbrdf run capture --out result")
    monkeypatch.chdir(tmp_path)
    _jpegs(tmp_path / "photos", [_view(page, c) for c in VIEWS])
    write_intrinsics(Calibration(CameraModel(K, np.zeros(5), 640, 480), 0.1, [], {},
                                 {"kind": "checkerboard"}), tmp_path / "intrinsics.json")
    for cmd in [target_cmd, *lines[:2]]:
        argv = shlex.split(cmd)
        assert argv[0] == "uvbrdf"
        more = {"target": ["--dpi", "40"], "run": ["--no-progress", "--mm-per-pixel", "5"]}.get(
            argv[1], ["--no-progress"])                                   # quick
        assert main(argv[1:] + more) == 0, cmd
    out = capsys.readouterr().out
    assert "report.html" in out.strip().splitlines()[-1]
    assert (tmp_path / "result" / "report.html").is_file()
    assert (tmp_path / "result" / "stack.npz").is_file()
    cap = read_capture(tmp_path / "capture")
    np.testing.assert_allclose(cap.camera.K, K)
    np.testing.assert_allclose(cap.flash_offset, [0.01, 0, 0])


def _write_dng(path: Path, rgb: np.ndarray, orientation: int = 1, exposure: float = 0.01,
               iso: int = 100, wb: tuple[float, float, float] = (2.0, 1.0, 1.5)) -> Path:
    """A minimal DNG 1.4 (RGGB Bayer mosaic, 12-bit) that LibRaw reads, written with tifffile."""
    tifffile = pytest.importorskip("tifffile", reason="tifffile is not installed")
    h, w, _ = rgb.shape
    lin = np.clip(rgb, 0, 1) * 3000
    cfa = np.zeros((h, w), np.uint16)
    cfa[0::2, 0::2] = lin[0::2, 0::2, 0] / wb[0]
    cfa[0::2, 1::2] = lin[0::2, 1::2, 1]
    cfa[1::2, 0::2] = lin[1::2, 0::2, 1]
    cfa[1::2, 1::2] = lin[1::2, 1::2, 2] / wb[2]
    cfa += 64

    def rat(v: float) -> list[int]:
        return [int(round(v * 10000)), 10000]

    ident = tuple(x for v in (1, 0, 0, 0, 1, 0, 0, 0, 1) for x in (v * 10000, 10000))
    neutral = tuple(x for v in (1 / wb[0], 1.0, 1 / wb[2]) for x in rat(v))
    tags = [(50706, "B", 4, (1, 4, 0, 0), True), (50707, "B", 4, (1, 1, 0, 0), True),
            (50708, "s", 0, "Test Phone", True), (33421, "H", 2, (2, 2), True),
            (33422, "B", 4, (0, 1, 1, 2), True), (50714, "H", 1, (64,), True),
            (50717, "H", 1, (4095,), True), (50721, "2i", 9, ident, True),
            (50728, "2I", 3, neutral, True), (274, "H", 1, (orientation,), True),
            (33434, "2I", 1, tuple(rat(exposure)), True), (34855, "H", 1, (iso,), True),
            (271, "s", 0, "TestMaker", True)]
    tifffile.imwrite(path, cfa, photometric=32803, extratags=tags, bitspersample=16)
    return path


def test_dng_photos_are_linear_and_upright(tmp_path: Path) -> None:
    (tmp_path / "src").mkdir()
    rgb = np.full((32, 48, 3), 0.2)
    rgb[:8, :8] = 0.6  # a bright top-left block as stored
    _write_dng(tmp_path / "src" / "a.dng", rgb, orientation=6)
    _write_dng(tmp_path / "src" / "b.dng", rgb, orientation=6, wb=(2.4, 1.0, 1.5))
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(tmp_path / "src" / "a.jpg")  # its pair
    with pytest.warns(UserWarning, match="RAW files' as-shot white balance varies"):
        out = init_capture(tmp_path / "src", tmp_path / "cap", **_quiet())
    cap = read_capture(out)
    assert cap.encoding == "linear16" and len(cap) == 2  # the JPEG of the pair is not used
    img = cap.read_photo(0)
    assert img.shape == (48, 32, 3)  # LibRaw applied the orientation
    assert img[:4, -4:].mean() > 2 * img[-4:, :4].mean()  # the block is now top-right
    j = json.loads((out / "capture.json").read_text())
    assert j["photos"][0]["exposure_s"] == pytest.approx(0.01)
    assert j["photos"][0]["iso"] == 100 and j["photos"][0]["source"] == "a.dng"
    meta = load_photo(tmp_path / "src" / "a.dng", pixels=False)  # header only, no demosaicing
    assert meta.image is None and meta.shape == (48, 32, 3) and meta.dtype == np.uint16
    # linear: twice the light, twice the value (below saturation)
    _write_dng(tmp_path / "c.dng", rgb * 0.5, orientation=6)
    half = load_photo(tmp_path / "c.dng").image.astype(float)
    full = load_photo(tmp_path / "src" / "a.dng").image.astype(float)
    ratio = full[10:40, 5:20].mean() / half[10:40, 5:20].mean()
    assert ratio == pytest.approx(2.0, rel=0.05)


def test_calibrate_from_photos_of_the_printed_target(page, tmp_path: Path) -> None:
    """`uvbrdf calibrate --board target`: the target's four boards give the intrinsics."""
    from uvbrdf.capture.alignment.calibrate import calibrate_camera

    d = tmp_path / "views"
    d.mkdir()
    for k, C in enumerate([[0.02, -0.03, 0.42], [-0.12, 0.02, 0.40], [0.1, 0.1, 0.44]]):
        cv2.imwrite(str(d / f"{k}.png"), _view(page, C, roll=90 + 20 * k))
    cal = calibrate_camera(d, "target", layout=default_layout(), distortion="k1k2p",
                           progress=False)
    assert [v["corners"] for v in cal.views] == [80, 80, 80] and cal.rms_px < 0.3
    sd = cal.extra["std_px"]
    assert abs(cal.camera.K[0, 0] - K[0, 0]) < max(3 * sd["fx"], 0.005 * K[0, 0])
    assert abs(cal.camera.K[1, 2] - K[1, 2]) < max(3 * sd["cy"], 2.0)
    with pytest.raises(UvbrdfError, match="needs the target layout"):
        calibrate_camera(d, "target", progress=False)


def _mkdir(p: Path) -> Path:
    p.mkdir(parents=True, exist_ok=True)
    return p
