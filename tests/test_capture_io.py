"""Capture directories, photo encodings, EXIF."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

import uvbrdf.capture.files.capture_io as cio
import uvbrdf.capture.files.photo_io as photo_io
from uvbrdf.capture.files.capture_io import CameraModel, read_capture, write_capture
from uvbrdf.capture.files.exif import intrinsics_from_exif, parse_exif_jpeg, read_exif
from uvbrdf.capture.files.photo_io import read_photo, write_photo
from uvbrdf.capture.printed_target.target_layout import default_layout
from uvbrdf.common.colour import linear_to_srgb, srgb_to_linear
from uvbrdf.errors import UvbrdfError

K = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])


def _imgs(n: int = 3, h: int = 12, w: int = 16, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(0, 1, (h, w, 3)).astype(np.float32) for _ in range(n)]


def test_srgb_round_trip_and_reference_values() -> None:
    v = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(v)), v, atol=2e-6)
    # IEC 61966-2-1 reference points
    assert float(srgb_to_linear(0.5)) == pytest.approx(0.21404, abs=1e-5)
    assert float(linear_to_srgb(0.0031308)) == pytest.approx(0.04045, abs=1e-5)


def test_write_read_capture_linear16(tmp_path: Path) -> None:
    imgs = _imgs()
    imgs[0][0, 0] = [1.5, -0.1, 0.5]  # clipped on write
    cam = CameraModel(K, [0.1, -0.05, 0, 0, 0], 16, 12)
    d = write_capture(tmp_path / "cap", imgs, target=default_layout("A5"), camera=cam,
                      flash_offset_m=[0.01, 0, 0], falloff_exponent=2.0,
                      exposures_s=[0.01, 0.02, 0.03], isos=[100, 200, 400],
                      extra={"ground_truth": {"file": "gt.npz"}})
    cap = read_capture(d)
    assert (cap.kind, cap.encoding, len(cap)) == ("photos", "linear16", 3)
    assert cap.target == default_layout("A5")
    np.testing.assert_allclose(cap.camera.K, K)
    np.testing.assert_allclose(cap.camera.dist, [0.1, -0.05, 0, 0, 0])
    np.testing.assert_allclose(cap.flash_offset, [0.01, 0, 0])
    assert cap.falloff_exponent == 2.0
    assert [p.iso for p in cap.photos] == [100, 200, 400]
    assert cap.extra == {"ground_truth": {"file": "gt.npz"},
                         "radiometric_calibration": "calibrated"}   # stated by write_capture
    for i, im in enumerate(imgs):
        got = cap.read_photo(i)
        assert got.dtype == np.float32 and got.shape == (12, 16, 3)
        np.testing.assert_allclose(got, np.clip(im, 0, 1), atol=0.5 / 65535 + 1e-7)
    # replacing an existing capture works and leaves no temporary folder
    write_capture(d, imgs[:1], target=default_layout(), target_file=False)
    assert len(read_capture(d)) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap"]
    assert isinstance(json.loads((d / "capture.json").read_text())["target"], dict)


def test_write_read_srgb8(tmp_path: Path) -> None:
    imgs = _imgs(2)
    d = write_capture(tmp_path / "c8", imgs, target=default_layout(), encoding="srgb8")
    got = read_capture(d).read_photo(1)
    # 8-bit sRGB quantisation: half a code in the encoded domain
    err = np.abs(linear_to_srgb(got) - linear_to_srgb(imgs[1]))
    assert err.max() <= 0.5 / 255 + 1e-6


def test_write_capture_refuses_foreign_directory(tmp_path: Path) -> None:
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "notes.txt").write_text("mine")
    with pytest.raises(UvbrdfError, match="not a capture directory"):
        write_capture(tmp_path / "x", _imgs(1), target=default_layout())
    assert (tmp_path / "x" / "notes.txt").read_text() == "mine"
    with pytest.raises(UvbrdfError, match="needs target"):
        write_capture(tmp_path / "y", _imgs(1))
    with pytest.raises(UvbrdfError, match="rectified"):
        write_capture(tmp_path / "y", _imgs(1), kind="rectified")
    with pytest.raises(UvbrdfError, match="JSON"):
        write_capture(tmp_path / "y", _imgs(1), target=default_layout(),
                      extra={"bad": object()})
    with pytest.raises(UvbrdfError, match="write_capture: unknown key 'ground_truht'.*did you "
                                          "mean 'ground_truth'"):
        write_capture(tmp_path / "y", _imgs(1), target=default_layout(),
                      extra={"ground_truht": {}})
    assert not (tmp_path / "y").exists() and len(list(tmp_path.iterdir())) == 1


def _good(tmp_path: Path) -> Path:
    return write_capture(tmp_path / "cap", _imgs(2), target=default_layout(),
                         camera=CameraModel(K, np.zeros(5), 16, 12))


def _edit(d: Path, **changes: object) -> None:
    j = json.loads((d / "capture.json").read_text())
    for k, v in changes.items():
        if v is None:
            j.pop(k, None)
        else:
            j[k] = v
    (d / "capture.json").write_text(json.dumps(j))


@pytest.mark.parametrize(
    "change, pattern",
    [
        ({"format": "x/1"}, 'format: is "x/1", expected "uvbrdf-capture/1"'),
        ({"kind": "video"}, 'kind: must be one of "photos", "rectified", got "video"'),
        ({"encoding": "jpeg"}, "encoding: must be one of .*gamma2.2"),
        ({"target": None}, "needs a 'target'"),
        ({"target": "nothere.json"}, "nothere.json"),
        ({"target": 5}, "target: must be of type string or object"),
        ({"camera": {"K": [[1, 0], [0, 1]], "width": 16, "height": 12}}, r"camera\.K"),
        ({"camera": {"K": K.tolist(), "width": 16}}, "'height'"),
        ({"camera": {"K": K.tolist(), "dist": [1, 2, 3], "width": 16, "height": 12}},
         r"camera\.dist"),
        ({"flash": {"offset_m": [0, 0]}}, r"flash\.offset_m"),
        ({"flash": {"falloff_exponent": -1}}, "falloff_exponent"),
        ({"photos": []}, "photos: must not be empty"),
        ({"photos": [{"file": "photos/9999.png"}]}, r"photos\[0\].*9999.png"),
        ({"photos": [{"file": "photos/0000.png", "exposure_s": "fast"}]}, "exposure_s"),
        ({"photos": [{"name": "photos/0000.png"}]}, r"unknown key 'name' at photos\[0\]"),
        ({"photos": [{"exposure_s": 0.1}]}, r"photos\[0\]: missing field 'file'"),
        ({"photos": [{"file": "photos/0000.png", "exposure": 0.1}]},
         r"unknown key 'exposure' at photos\[0\]; did you mean 'exposure_s'\?"),
        ({"flash": {"offset_mm": [0, 0, 0]}}, "at flash; did you mean 'offset_m'"),
        ({"camera": {"intrinsics": "cam.json"}},
         "camera.intrinsics names .cam.json.*does not exist"),
        ({"camera": {"intrinsics": "cam.json", "K": K.tolist()}}, "not both"),
        ({"flash": {"falloff_exponent": float("nan")}}, "finite"),
        ({"kind": "rectified"}, "'plane'"),
    ],
)
def test_read_capture_errors(tmp_path: Path, change: dict, pattern: str) -> None:
    d = _good(tmp_path)
    _edit(d, **change)
    with pytest.raises(UvbrdfError, match=pattern) as e:
        read_capture(d)
    assert "capture.json" in str(e.value) or "target" in str(e.value)


def test_read_capture_missing_and_invalid(tmp_path: Path) -> None:
    with pytest.raises(UvbrdfError, match="no such capture directory"):
        read_capture(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(UvbrdfError, match="no capture.json"):
        read_capture(tmp_path / "empty")
    d = _good(tmp_path)
    (d / "capture.json").write_text("{\"format\": ")
    with pytest.raises(UvbrdfError, match="not valid JSON"):
        read_capture(d)


def test_rectified_capture_fields(tmp_path: Path) -> None:
    cps = np.array([[0, 0, 0.3], [0.05, 0, 0.3]])
    d = write_capture(tmp_path / "r", _imgs(2, 10, 20), kind="rectified", plane=(0.04, 0.02),
                      camera_positions=cps, light_positions=cps + [0.01, 0, 0],
                      light_intensities=[[1, 1, 1], [2, 2, 2]])
    cap = read_capture(d)
    assert cap.kind == "rectified" and cap.plane == (0.04, 0.02) and cap.target is None
    np.testing.assert_allclose(cap.photos[1].light_position, [0.06, 0, 0.3])
    np.testing.assert_allclose(cap.photos[1].light_intensity, [2, 2, 2])
    j = json.loads((d / "capture.json").read_text())
    del j["photos"][1]["light_position"]
    (d / "capture.json").write_text(json.dumps(j))
    with pytest.raises(UvbrdfError, match=r"photos\[1\].*light_position"):
        read_capture(d)
    j["photos"][1]["light_position"] = [0, 0, -0.1]
    (d / "capture.json").write_text(json.dumps(j))
    with pytest.raises(UvbrdfError, match="above the plane"):
        read_capture(d)


def test_read_photo_errors_and_grey(tmp_path: Path) -> None:
    p8 = write_photo(tmp_path / "a.png", np.full((4, 5), 0.5), "srgb8")
    with pytest.raises(UvbrdfError, match="16-bit"):
        read_photo(p8, "linear16")
    g = read_photo(p8, "srgb8")
    assert g.shape == (4, 5, 3) and np.allclose(g, g[..., :1])
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(UvbrdfError, match="cannot decode"):
        read_photo(tmp_path / "bad.png", "srgb8")
    with pytest.raises(UvbrdfError, match="RAW"):
        read_photo(p8, "raw")
    with pytest.raises(UvbrdfError, match="does not exist"):
        read_photo(tmp_path / "none.png")
    with pytest.raises(UvbrdfError, match="encoding"):
        read_photo(p8, "log")


def test_jpeg_warning_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import cv2

    monkeypatch.setattr(photo_io, "_JPEG_WARNED", False)
    for name in ("a.jpg", "b.jpg"):
        cv2.imwrite(str(tmp_path / name), np.full((4, 4, 3), 128, np.uint8))
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        v = read_photo(tmp_path / "a.jpg", "srgb8")
        read_photo(tmp_path / "b.jpg", "srgb8")
    msgs = [str(x.message) for x in w if "sRGB" in str(x.message)]
    assert len(msgs) == 1 and "not exactly" in msgs[0]
    assert float(v.mean()) == pytest.approx(float(srgb_to_linear(128 / 255)), abs=0.01)


def test_exif_of_phone_photos(shared_dir: Path) -> None:
    d = shared_dir / "real_photos" / "phone_flash_calib"
    e = read_exif(d / "colorcard_low" / "01.jpg")
    assert e["focal_mm"] == pytest.approx(3.95)
    assert e["focal_35mm"] == 27.0
    assert e["exposure_s"] == pytest.approx(0.001)
    assert e["iso"] == 100.0 and e["make"] == "HUAWEI"
    assert (e["width"], e["height"]) == (800, 600)
    # the fallback parser reads the same tags
    tags = parse_exif_jpeg((d / "colorcard_low" / "10.jpg").read_bytes())
    assert tags[0x829A] == pytest.approx(0.6) and tags[0x920A] == pytest.approx(3.95)
    assert tags[0xA405] == 27 and tags[0x8827] == 100
    Kx = intrinsics_from_exif(e["focal_mm"], 800, 600, focal_35mm=e["focal_35mm"])
    # 27 mm equivalent on a 4:3 image: horizontal field of view ~ 65 degrees
    fov = 2 * np.degrees(np.arctan(400 / Kx[0, 0]))
    assert 60 < fov < 70


def test_intrinsics_from_exif(tmp_path: Path) -> None:
    K1 = intrinsics_from_exif(4.2, 640, 480, sensor_width_mm=4.8)
    np.testing.assert_allclose(K1, [[560, 0, 319.5], [0, 560, 239.5], [0, 0, 1]])
    # a 36 x 24 mm full-frame sensor: f35 = f, diagonal 43.27 mm
    K2 = intrinsics_from_exif(None, 3600, 2400, focal_35mm=50.0)
    assert K2[0, 0] == pytest.approx(50 / 36 * 3600, rel=1e-4)
    with pytest.raises(UvbrdfError, match="capture.json"):
        intrinsics_from_exif(4.0, 640, 480)
    from PIL import Image

    ex = Image.Exif()
    ex[0x010F] = "TestCam"
    ifd = ex.get_ifd(0x8769)
    ifd[0xA405], ifd[0x829A], ifd[0x8827] = 26, 0.004, 400
    Image.fromarray(np.zeros((6, 8, 3), np.uint8)).save(tmp_path / "e.jpg", exif=ex.tobytes())
    want = {"width": 8, "height": 6, "make": "TestCam", "focal_35mm": 26.0, "exposure_s": 0.004,
            "iso": 400.0}
    assert read_exif(tmp_path / "e.jpg") == pytest.approx(want)
    tags = parse_exif_jpeg((tmp_path / "e.jpg").read_bytes())  # no-Pillow fallback
    assert (tags[0x010F], tags[0xA405], tags[0x8827]) == ("TestCam", 26, 400)
    assert tags[0x829A] == pytest.approx(0.004)
    png = write_photo(tmp_path / "noexif.png", np.zeros((2, 3)), "srgb8")
    assert read_exif(png) == {"width": 3, "height": 2}
    assert parse_exif_jpeg(png.read_bytes()) == {}


def test_unknown_key_suggests_the_known_one(tmp_path: Path) -> None:
    d = _good(tmp_path)
    j = json.loads((d / "capture.json").read_text())
    j["flahs"] = j.pop("flash")
    (d / "capture.json").write_text(json.dumps(j))
    with pytest.raises(UvbrdfError, match="unknown key 'flahs' at the top level; did you mean "
                                          "'flash'") as e:
        read_capture(d)
    assert str(d / "capture.json") in str(e.value)
    j.pop("flahs")
    j["colour_chart"] = True  # nothing close: the known keys and the x- rule are named
    (d / "capture.json").write_text(json.dumps(j))
    with pytest.raises(UvbrdfError, match="known keys: .*flash.*must start with 'x-'"):
        read_capture(d)


def test_own_keys_and_schema_keys_are_kept(tmp_path: Path) -> None:
    d = _good(tmp_path)
    _edit(d, **{"x-lab": {"operator": "me"}, "notes": "velvet", "intake": {"tool": "test"}})
    cap = read_capture(d)
    assert cap.extra == {"x-lab": {"operator": "me"}, "notes": "velvet",
                         "intake": {"tool": "test"}, "radiometric_calibration": "calibrated"}


def test_missing_flash_block_warns_with_the_default(tmp_path: Path) -> None:
    d = _good(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_capture(d)  # written with a flash block: silent
    _edit(d, flash=None)
    with pytest.warns(UserWarning, match=r"no 'flash' block.*offset_m \[0, 0, 0\].*"
                                         r"falloff_exponent 0.*--flash-offset"):
        cap = read_capture(d)
    np.testing.assert_array_equal(cap.flash_offset, 0.0)
    assert cap.falloff_exponent == 0.0


def test_camera_from_an_intrinsics_file(tmp_path: Path) -> None:
    d = _good(tmp_path)
    doc = {"format": "uvbrdf-intrinsics/1", "K": (K * [[1.01], [1], [1]]).tolist(),
           "dist": [0.1, 0, 0, 0, 0], "width": 16, "height": 12, "rms_px": 0.2}
    (d / "intrinsics.json").write_text(json.dumps(doc))
    _edit(d, camera={"intrinsics": "intrinsics.json"})
    cap = read_capture(d)
    assert cap.camera.K[0, 0] == pytest.approx(505.0) and cap.camera.dist[0] == 0.1
    (d / "intrinsics.json").write_text(json.dumps(dict(doc, format="opencv")))
    with pytest.raises(UvbrdfError, match="intrinsics.json: 'format' is 'opencv'"):
        read_capture(d)
    (d / "intrinsics.json").write_text(json.dumps(dict(doc, width=0)))
    with pytest.raises(UvbrdfError, match="intrinsics.json: width/height must be positive"):
        read_capture(d)


def test_malformed_capture_json(tmp_path: Path) -> None:
    d = _good(tmp_path)
    (d / "capture.json").write_text("[1, 2]")
    with pytest.raises(UvbrdfError, match="must hold a JSON object"):
        read_capture(d)
    (d / "capture.json").write_bytes(b"\xff\xfe{")
    with pytest.raises(UvbrdfError, match="not valid JSON"):
        read_capture(d)


def test_schema_ships_with_the_package() -> None:
    from importlib import resources

    p = resources.files("uvbrdf.capture.files").joinpath("capture_schema.json")
    s = json.loads(p.read_text())
    assert s["properties"]["format"]["const"] == cio.CAPTURE_FORMAT
    assert set(photo_io.ENCODINGS) <= set(s["properties"]["encoding"]["enum"])
    assert "gamma2.2" in s["properties"]["encoding"]["enum"]
