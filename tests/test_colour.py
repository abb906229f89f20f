"""The colour module: sRGB both ways, exposure, tone mapping, PNG writing; and the metrics."""

from __future__ import annotations

from pathlib import Path

import cv2
import imageio.v3 as iio
import numpy as np
import pytest

from uvbrdf.common.colour import (
    linear_to_srgb,
    linear_to_srgb8,
    percentile_exposure,
    srgb_to_linear,
    tonemap,
    write_png,
)
from uvbrdf.common.metrics import (
    BRDF_METRICS,
    angular_error,
    brdf_error_terms,
    relative_error,
    relative_rmse,
)
from uvbrdf.errors import UvbrdfError


def test_srgb_round_trip_and_the_standard_values() -> None:
    v = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(v)), v, atol=2e-6)
    assert float(srgb_to_linear(0.5)) == pytest.approx(0.21404, abs=1e-5)
    assert float(linear_to_srgb(0.0031308)) == pytest.approx(0.04045, abs=1e-5)
    # the 8-bit encoder is the float encoder, rounded
    x = np.linspace(0, 1, 256)
    s = linear_to_srgb8(x)
    assert s.dtype == np.uint8 and s[0] == 0 and s[-1] == 255
    assert np.all(np.diff(s.astype(int)) >= 0)
    assert np.array_equal(s, np.round(linear_to_srgb(x).astype(np.float64) * 255).astype(np.uint8))
    assert linear_to_srgb8(0.5) == 188                   # 1.055 * 0.5**(1/2.4) - 0.055
    assert linear_to_srgb8(0.001) == round(12.92 * 0.001 * 255)
    assert linear_to_srgb8(-1.0) == 0 and linear_to_srgb8(7.0) == 255


def test_exposure_and_tonemap() -> None:
    img = np.full((4, 4, 3), 10.0)
    assert np.all(tonemap(img) == 255)
    assert np.all(tonemap(img, exposure=0.05) == linear_to_srgb8(0.5))
    assert np.all(tonemap(img, "auto") == 255) and percentile_exposure(img) == pytest.approx(0.1)
    ramp = np.linspace(0.01, 1.0, 100)[:, None, None] * np.ones((1, 1, 3))
    assert percentile_exposure(ramp, 50.0) == pytest.approx(1 / np.median(ramp[:, 0, 0]))
    mask = np.zeros(100, bool)
    mask[:10] = True
    assert percentile_exposure(ramp[:, 0], 100.0, mask) == pytest.approx(1 / ramp[9, 0, 0])
    assert percentile_exposure(np.zeros((2, 2, 3))) == 1.0
    with pytest.raises(UvbrdfError, match="auto"):
        tonemap(img, "bright")
    with pytest.raises(UvbrdfError, match="percentile"):
        percentile_exposure(img, 120.0)


@pytest.mark.parametrize("module, name, same", [
    ("uvbrdf.brdf.render", "auto_exposure", percentile_exposure),
    ("uvbrdf.brdf.render", "tonemap", tonemap),
    ("uvbrdf.brdf.render", "linear_to_srgb8", linear_to_srgb8),
    ("uvbrdf.capture.files.capture_io", "linear_to_srgb", linear_to_srgb),
    ("uvbrdf.capture.files.capture_io", "srgb_to_linear", srgb_to_linear),
])
def test_the_chapters_old_names_are_the_same_functions_with_a_warning(
        module: str, name: str, same: object) -> None:
    """sRGB and exposure have one address (uvbrdf.common.colour); the former re-exports serve
    the same functions for one release, with a DeprecationWarning on first use."""
    import importlib

    mod = importlib.import_module(module)
    mod.__dict__.pop(name, None)  # as in a fresh process, where the first use warns
    with pytest.warns(DeprecationWarning, match=f"{module}.{name} is uvbrdf.common.colour"):
        assert getattr(mod, name) is same
    with pytest.raises(AttributeError, match="no attribute"):
        mod.no_such_name  # noqa: B018


def test_png_bytes_is_what_write_png_writes(tmp_path: Path) -> None:
    """One PNG encoder: the file holds exactly the in-memory encoding, 8- and 16-bit."""
    from uvbrdf.common.colour import png_bytes

    rng = np.random.default_rng(0)
    for img in (rng.integers(0, 256, (5, 7, 3)).astype(np.uint8),
                rng.integers(0, 65536, (5, 7)).astype(np.uint16)):
        data = png_bytes(img)
        assert write_png(tmp_path / f"{img.dtype}.png", img).read_bytes() == data
        np.testing.assert_array_equal(iio.imread(data, extension=".png"), img)
    fast = png_bytes(rng.integers(0, 256, (4, 4), np.uint8), compress_level=1)
    assert fast[:4] == b"\x89PNG"
    with pytest.raises(UvbrdfError, match="8-bit"):
        png_bytes(np.zeros((2, 2), np.uint16), dpi=300)
    with pytest.raises(UvbrdfError, match="png_bytes"):
        png_bytes(np.zeros((2, 2), np.float32))


@pytest.mark.parametrize("shape", [(5, 7), (5, 7, 3), (5, 7, 4)])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_write_png_round_trips(tmp_path: Path, shape: tuple[int, ...], dtype: type) -> None:
    rng = np.random.default_rng(0)
    img = rng.integers(0, np.iinfo(dtype).max, size=shape, endpoint=True).astype(dtype)
    p = write_png(tmp_path / "sub" / "x.png", img)
    back = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    if back.ndim == 3:                                    # OpenCV reads BGR(A)
        back = back[..., [2, 1, 0, 3][: back.shape[-1]]]
    assert back.dtype == dtype and np.array_equal(back, img)
    assert [q.name for q in p.parent.iterdir()] == ["x.png"]          # no temporary left


def test_write_png_records_dpi_and_rejects_bad_input(tmp_path: Path) -> None:
    from PIL import Image

    p = write_png(tmp_path / "t.png", np.zeros((3, 3), np.uint8), dpi=300)
    with Image.open(p) as im:
        assert round(im.info["dpi"][0]) == 300
    assert iio.imread(p).shape == (3, 3)
    with pytest.raises(UvbrdfError, match="8- or 16-bit"):
        write_png(tmp_path / "f.png", np.zeros((3, 3), np.float32))
    with pytest.raises(UvbrdfError, match=r"\.png"):
        write_png(tmp_path / "f.jpg", np.zeros((3, 3), np.uint8))
    with pytest.raises(UvbrdfError, match="dpi"):
        write_png(tmp_path / "f.png", np.zeros((3, 3), np.uint16), dpi=72)
    assert not (tmp_path / "f.png").exists()


def test_relative_errors_and_rmse() -> None:
    rng = np.random.default_rng(1)
    t = rng.random((4, 10, 3))
    e = t * 1.1
    np.testing.assert_allclose(relative_error(e, t, axis=(1, 2)), 0.1)
    assert relative_error(t, t) == 0.0
    assert np.isnan(relative_error(t, 0 * t))
    assert relative_rmse(e, t) == pytest.approx(0.1)
    valid = np.zeros(t.shape[:2], bool)
    valid[:, :5] = True
    e2 = e.copy()
    e2[:, 5:] = 1e6                                       # masked out
    assert relative_rmse(e2, t, valid) == pytest.approx(0.1)
    e2[0, 0, 0] = np.nan                                  # non-finite values left out
    assert np.isfinite(relative_rmse(e2, t, valid))
    assert np.isnan(relative_rmse(t, np.zeros_like(t)))


def test_brdf_error_terms_match_their_definitions() -> None:
    rng = np.random.default_rng(2)
    t = rng.random((3, 20, 3))
    e = t * rng.uniform(0.5, 1.5, t.shape)
    cw = rng.random(20)
    num, den = brdf_error_terms(e, t, cw)
    err = np.sqrt(num / den)
    w = cw[None, :, None]
    assert list(BRDF_METRICS) == ["plain", "cosine", "log"]
    np.testing.assert_allclose(err[:, 0], relative_error(e, t, axis=(1, 2)))
    np.testing.assert_allclose(err[:, 1], relative_error(e * w, t * w, axis=(1, 2)))
    np.testing.assert_allclose(err[:, 2], relative_error(np.log1p(e * w), np.log1p(t * w),
                                                         axis=(1, 2)))
    # tiles add up to the whole
    n1, d1 = brdf_error_terms(e[:, :7], t[:, :7], cw[:7])
    n2, d2 = brdf_error_terms(e[:, 7:], t[:, 7:], cw[7:])
    np.testing.assert_allclose(n1 + n2, num)
    np.testing.assert_allclose(d1 + d2, den)
    with pytest.raises(UvbrdfError, match="unknown metric"):
        brdf_error_terms(e, t, cw, ("sup",))


def test_angular_error_is_accurate_near_zero_and_pi() -> None:
    rng = np.random.default_rng(3)
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    for ang in (1e-7, 1e-3, 0.5, np.pi - 1e-3):
        t = np.cross(n, rng.normal(size=(50, 3)))
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        m = n * np.cos(ang) + t * np.sin(ang)
        np.testing.assert_allclose(angular_error(n, m), ang, rtol=1e-6)
