"""MaterialGAN-layout import (both layouts), gamma-2.2 decoding and the rectified-capture edges."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from uvbrdf.capture.alignment.align import align_capture
from uvbrdf.capture.files.capture_io import read_capture, write_capture
from uvbrdf.capture.files.materialgan import import_materialgan, read_materialgan
from uvbrdf.capture.files.photo_io import read_photo
from uvbrdf.capture.stack import AlignedStack, is_calibrated
from uvbrdf.errors import UvbrdfError

N, SIZE_CM = 32, 12.0
CAMS_CM = np.array([[3.0, 2.0, 25.0], [-2.5, 3.5, 20.0], [1.0, -3.0, 28.0], [-3.0, -2.0, 18.0]])
POWER = np.array([1500.0, 1400.0, 1300.0])


def render_mg(cam_cm, n: int = N, size_cm: float = SIZE_CM, power=POWER) -> np.ndarray:
    """A flat glossy sample photographed the way MaterialGAN's renderer does it (independent of
    the package): pixel (row i, col j) at x = right, y = UP, centimetres, collocated flash,
    v = clip(P f cos / d^2)^(1/2.2), 8-bit; returns an RGB uint8 image."""
    c = (np.arange(n) + 0.5) / n * size_cm - size_cm / 2
    x = c[None, :].repeat(n, 0)
    y = -c[:, None].repeat(n, 1)          # row 0 at the top: y = +size/2
    p = np.stack([x, y, np.zeros_like(x)], -1)
    lv = np.asarray(cam_cm, float) - p
    d = np.linalg.norm(lv, axis=-1)
    wl = lv / d[..., None]
    cos = wl[..., 2]                      # h = l = v for a collocated flash
    spec = 8.0 * np.exp(-(1 - cos**2) / cos**2 / 0.05**2)
    albedo = np.array([0.5, 0.35, 0.2])
    f = albedo / np.pi + spec[..., None]
    lin = np.clip(power * f * cos[..., None] / d[..., None] ** 2, 0, 1)
    return np.round(lin ** (1 / 2.2) * 255).astype(np.uint8)


def write_folder(d: Path, layout: str, cams=CAMS_CM, extra_photo: bool = False) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    for i, cp in enumerate(cams):
        cv2.imwrite(str(d / f"{i:02d}.png"), render_mg(cp)[..., ::-1])
    if extra_photo:                       # a photo not used by idx
        cv2.imwrite(str(d / f"{len(cams):02d}.png"), render_mg([0, 0, 30])[..., ::-1])
    if layout == "text":
        (d / "camera_pos.txt").write_text("\n".join(",".join(f"{v:g}" for v in c) for c in cams))
        (d / "light_pos.txt").write_text("\n".join(",".join(f"{v:g}" for v in c) for c in cams))
        (d / "image_size.txt").write_text(f"{SIZE_CM}\n")
        (d / "light_power.txt").write_text(",".join(f"{v:g}" for v in POWER) + "\n")
    else:
        size_key = "im_size" if layout == "optim.json" else "image_size"
        js = {size_key: SIZE_CM, "idx": list(range(len(cams))), "camera_pos": cams.tolist(),
              "light_pos": cams.tolist(), "light_pow": POWER.tolist()}
        (d / layout).write_text(json.dumps(js))
    return d


@pytest.mark.parametrize("layout", ["text", "optim.json", "parameters.json"])
def test_import_both_layouts(tmp_path: Path, layout: str) -> None:
    src = write_folder(tmp_path / "mg", layout, extra_photo=layout != "text")
    out = import_materialgan(src, tmp_path / "cap")
    cap = read_capture(out)
    assert cap.kind == "rectified" and cap.encoding == "gamma2.2" and len(cap) == len(CAMS_CM)
    assert cap.plane == pytest.approx((SIZE_CM / 100, SIZE_CM / 100))
    np.testing.assert_allclose([p.camera_position for p in cap.photos], CAMS_CM / 100)
    np.testing.assert_allclose([p.light_position for p in cap.photos], CAMS_CM / 100)
    np.testing.assert_allclose(cap.photos[0].light_intensity, POWER * 1e-4)
    assert cap.extra["radiometric_calibration"] == "uncalibrated"
    assert cap.extra["source"]["layout"] == layout
    st = align_capture(out, progress=False, verbose=False)
    assert st.shape == (N, N) and st.pixel_size == pytest.approx(SIZE_CM / 100 / N)
    v = cv2.imread(str(src / "01.png"))[..., ::-1].astype(np.float64) / 255
    np.testing.assert_allclose(st.intensities[1], v**2.2, atol=1e-6)   # pure 2.2, not sRGB
    assert not is_calibrated(st)


def test_idx_selects_photos_and_positions_by_number(tmp_path: Path) -> None:
    src = write_folder(tmp_path / "mg", "optim.json", extra_photo=True)
    js = json.loads((src / "optim.json").read_text())
    js["idx"] = [3, 1]                    # positions listed for all photos: indexed by idx
    (src / "optim.json").write_text(json.dumps(js))
    f = read_materialgan(src)
    assert [p.name for p in f.files] == ["03.png", "01.png"]
    np.testing.assert_allclose(f.camera_positions, CAMS_CM[[3, 1]] / 100)
    js["idx"] = [7]
    (src / "optim.json").write_text(json.dumps(js))
    with pytest.raises(UvbrdfError, match="idx names photos"):
        read_materialgan(src)


def _highlight(img: np.ndarray) -> np.ndarray:
    """Centroid (row, col) of the brightest pixels (clipped highlights are plateaus)."""
    g = img.sum(-1)
    r, c = np.nonzero(g >= 0.95 * g.max())
    return np.array([r.mean(), c.mean()])


def _render_stack(st: AlignedStack, q: int) -> np.ndarray:
    """Our own image-formation model (stack geometry) with the same sharp lobe."""
    g = st.geometry(photos=[q])
    h = g.light_dirs + g.view_dirs
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    ch = h[0, ..., 2]
    spec = np.exp(-(1 - ch**2) / ch**2 / 0.05**2)
    return g.irradiance[0] * (spec * g.light_dirs[0, ..., 2])[..., None]


def test_highlight_falls_where_the_photo_has_it_and_mirrored_y_fails(tmp_path: Path) -> None:
    out = import_materialgan(write_folder(tmp_path / "mg", "text"), tmp_path / "cap")
    st = align_capture(out, progress=False, verbose=False)
    for q in range(st.n_photos):
        photo = _highlight(st.intensities[q])
        assert np.abs(_highlight(_render_stack(st, q)) - photo).max() <= 1, q
    # the same capture with y not flipped (image rows read as +y) puts every off-axis highlight
    # in the wrong row
    flip = np.array([1.0, -1.0, 1.0])
    mirrored = AlignedStack(st.intensities, st.valid, st.world_points * flip,
                            st.camera_positions, st.light_positions, st.light_intensities,
                            st.pixel_size)
    miss = [np.abs(_highlight(_render_stack(mirrored, q)) - _highlight(st.intensities[q])).max()
            for q in range(st.n_photos)]
    assert min(miss) >= 5


def test_bad_folders(tmp_path: Path) -> None:
    with pytest.raises(UvbrdfError, match="no such"):
        read_materialgan(tmp_path / "nope")
    src = write_folder(tmp_path / "mg", "text")
    (src / "camera_pos.txt").write_text("0,0,30\n1,1,30\n")
    (src / "light_pos.txt").unlink()
    with pytest.raises(UvbrdfError, match="2 positions for 4 photos"):
        read_materialgan(src)
    (src / "camera_pos.txt").write_text("0,0,30\n1,1,30\n2,2,-3\n1,1,20\n")
    with pytest.raises(UvbrdfError, match="above the plane"):
        read_materialgan(src)
    (src / "image_size.txt").unlink()
    with pytest.raises(UvbrdfError, match="image_size.txt"):
        read_materialgan(src)
    d2 = tmp_path / "rect"
    d2.mkdir()
    cv2.imwrite(str(d2 / "00.png"), np.zeros((8, 10, 3), np.uint8))
    (d2 / "optim.json").write_text(json.dumps({"im_size": 10, "camera_pos": [[0, 0, 30]]}))
    with pytest.raises(UvbrdfError, match="square"):
        read_materialgan(d2)
    out = import_materialgan(write_folder(tmp_path / "ok", "text"), tmp_path / "cap")
    with pytest.raises(UvbrdfError, match="--force"):
        import_materialgan(tmp_path / "ok", out)
    assert import_materialgan(tmp_path / "ok", out, overwrite=True) == out


def test_cli_import_and_align_report_the_capture_pixel_size(tmp_path: Path, capsys) -> None:
    from uvbrdf.cli.main import main

    src = write_folder(tmp_path / "mg", "parameters.json")
    assert main(["import", "materialgan", str(src), "--out", str(tmp_path / "cap")]) == 0
    text = capsys.readouterr().out
    assert "4 photos of 32 px over 12 cm" in text and "uncalibrated" in text
    assert main(["align", str(tmp_path / "cap"), "--out", str(tmp_path / "s.npz"),
                 "--mm-per-pixel", "0.5", "--no-progress"]) == 0
    got = capsys.readouterr()
    assert f"pixels of {120 / 32:.4g} mm" in got.out and "0.5 ignored" in got.err
    assert main(["import", "materialgan", str(tmp_path / "nope"), "--out",
                 str(tmp_path / "c2")]) == 2


def _rect(tmp_path: Path, scale: float, **kw) -> Path:
    imgs = [np.full((6, 6, 3), 0.3, np.float32)] * 3
    cps = np.array([[0, 0, 0.3], [0.05, 0, 0.3], [0, 0.05, 0.3]]) * scale
    return write_capture(tmp_path / f"r{scale:g}", imgs, kind="rectified",
                         plane=(0.06 * scale, 0.06 * scale), camera_positions=cps,
                         light_positions=cps, **kw)


def test_centimetres_as_metres_are_refused_or_warned(tmp_path: Path) -> None:
    with pytest.raises(UvbrdfError, match="centimetres"):
        read_capture(_rect(tmp_path, 100.0))       # 30 m above a 6 m plane
    with pytest.warns(UserWarning, match="unusual geometry"):
        read_capture(_rect(tmp_path, 6.0))         # 1.8 m above a 36 cm plane
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_capture(_rect(tmp_path, 1.0))


def test_missing_light_intensity_means_uncalibrated(tmp_path: Path) -> None:
    st = align_capture(_rect(tmp_path, 1.0), progress=False, verbose=False)
    assert st.meta["light_intensity_known"] is False and not is_calibrated(st)
    st2 = align_capture(_rect(tmp_path / "b", 1.0, light_intensities=[1.0, 1.0, 1.0]),
                        progress=False, verbose=False)
    assert is_calibrated(st2) and not is_calibrated(st2, False)


def test_16bit_png_with_an_8bit_encoding_warns(tmp_path: Path) -> None:

    p = tmp_path / "a.png"
    cv2.imwrite(str(p), np.full((2, 2, 3), 30000, np.uint16))
    from uvbrdf.capture.files import photo_io

    photo_io._DEEP_WARNED.clear()
    with pytest.warns(UserWarning, match="16-bit image with encoding 'srgb8'"):
        read_photo(p, "srgb8")
    with pytest.warns(UserWarning, match="linear16"):
        v = read_photo(p, "gamma2.2")
    np.testing.assert_allclose(v, (30000 / 65535) ** 2.2, rtol=1e-5)
    q = tmp_path / "b.png"
    cv2.imwrite(str(q), np.full((2, 2, 3), 128, np.uint8))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_allclose(read_photo(q, "gamma2.2"), (128 / 255) ** 2.2, rtol=1e-5)
