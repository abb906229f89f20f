"""Response curve from an exposure bracket, flash falloff from a grey card."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uvbrdf.capture.alignment.radiometry import (
    ResponseCurve,
    exposures_from_exif,
    flash_falloff_from_greycard,
    linearise,
    read_bracket,
    response_curve_from_bracket,
)
from uvbrdf.common.colour import srgb_to_linear
from uvbrdf.errors import UvbrdfError


def _bracket(curve, times, seed: int = 0) -> list[np.ndarray]:  # noqa: ANN001
    rng = np.random.default_rng(seed)
    radiance = np.kron(rng.uniform(0.01, 1.0, (12, 12, 3)), np.ones((10, 10, 1)))
    return [np.round(np.clip(curve(radiance * t), 0, 1) * 255).astype(np.uint8) for t in times]


def test_response_recovers_a_gamma_curve() -> None:
    gamma = 1 / 1.8  # not sRGB: the fit must find it, not assume it
    times = [0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0]
    crv = response_curve_from_bracket(_bracket(lambda x: x**gamma, times), times, n_samples=100)
    z = np.arange(20, 236)
    truth = (z / 255.0) ** (1 / gamma)
    lin = crv.linear[z]
    scale = np.median(truth[:, None] / lin, axis=0)  # the absolute scale is arbitrary
    rel = np.abs(lin * scale / truth[:, None] - 1)
    assert rel.max() < 0.05, f"max relative error {rel.max():.3f}"
    assert np.all(np.diff(crv.log_exposure, axis=0) >= 0)
    assert crv.linear[128] == pytest.approx([float(srgb_to_linear(128 / 255))] * 3)
    # a gamma-1.8 curve is not sRGB, and the deviation measure says so
    assert crv.deviation_from_srgb() > 0.1


def test_response_is_deterministic_and_checks_inputs() -> None:
    times = [0.1, 0.2, 0.4, 0.8]
    imgs = _bracket(lambda x: x ** (1 / 2.2), times)
    a = response_curve_from_bracket(imgs, times, seed=3)
    b = response_curve_from_bracket(imgs, times, seed=3)
    np.testing.assert_array_equal(a.log_exposure, b.log_exposure)
    with pytest.raises(UvbrdfError, match="one exposure each"):
        response_curve_from_bracket(imgs, times[:3])
    with pytest.raises(UvbrdfError, match="uint8"):
        response_curve_from_bracket([im.astype(np.float32) for im in imgs], times)
    with pytest.raises(UvbrdfError, match="positive"):
        response_curve_from_bracket(imgs, [0.1, 0.0, 0.4, 0.8])
    with pytest.raises(UvbrdfError, match="uint8"):
        linearise(np.zeros((2, 2, 3)), a)


def _phone(shared_dir: Path) -> Path:
    return shared_dir / "real_photos" / "phone_flash_calib"


def test_real_bracket_linearises_better_than_srgb(shared_dir: Path) -> None:
    files = sorted((_phone(shared_dir) / "colorcard_low").glob("*.jpg"))
    assert len(files) == 10
    imgs = read_bracket(files)
    t = np.array(exposures_from_exif(files))
    assert t[0] == pytest.approx(0.001) and t[-1] == pytest.approx(0.6)
    crv = response_curve_from_bracket(imgs, t)
    assert np.all(np.diff(crv.log_exposure, axis=0) >= 0)

    def disagreement(lin_fn) -> tuple[float, float]:  # noqa: ANN001
        """Median |log ratio| of exposure-normalised values of consecutive exposures."""
        bias, spread = [], []
        for j in range(len(imgs) - 1):
            a, b = imgs[j], imgs[j + 1]
            m = (a > 40) & (a < 215) & (b > 40) & (b < 215)
            r = np.log((lin_fn(b) / t[j + 1])[m] / (lin_fn(a) / t[j])[m])
            bias.append(abs(np.median(r)))
            spread.append(np.median(np.abs(r - np.median(r))))
        return float(np.mean(bias)), float(np.median(spread))

    b_curve, s_curve = disagreement(lambda im: linearise(im, crv))
    b_srgb, s_srgb = disagreement(lambda im: srgb_to_linear(im / 255.0))
    # the phone's tone curve is far from sRGB; the recovered curve makes the bracket consistent
    assert b_curve < 0.5 * b_srgb and s_curve < s_srgb
    assert b_curve < 0.15 and s_curve < 0.15
    assert crv.deviation_from_srgb() > 0.3


def test_flash_falloff_separates_card_tilt_from_flash_axis() -> None:
    """An on-axis flash (k = 1) on a card tilted by 12 deg: the fit puts the tilt on the card."""
    K = np.array([[300.0, 0, 159.5], [0, 300, 119.5], [0, 0, 1]])
    v, u = np.mgrid[0:240, 0:320]
    d = np.stack([(u - 159.5) / 300, (v - 119.5) / 300, np.ones(u.shape)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    card = np.array([np.tan(np.radians(12.0)), 0.0, 1.0])
    card /= np.linalg.norm(card)
    img = 0.6 * d[..., 2] ** 1.0 * np.clip(d @ card, 0, 1) ** 3
    img = img * (1 + np.random.default_rng(1).normal(0, 0.005, img.shape))
    fit = flash_falloff_from_greycard(np.repeat(img[..., None], 3, -1).astype(np.float32), K,
                                      fit_axis=True)
    assert fit.exponent == pytest.approx(1.0, abs=0.1)
    assert fit.card_tilt_deg == pytest.approx(12.0, abs=1.0)
    assert fit.axis_tilt_deg < 1.0
    # the bounds hold even when the data would pull beyond them
    tight = flash_falloff_from_greycard(np.repeat(img[..., None], 3, -1).astype(np.float32), K,
                                        fit_axis=True, fit_card_tilt=False,
                                        max_axis_tilt_deg=3.0)
    assert np.degrees(np.arctan(np.abs(tight.axis[:2] / tight.axis[2]))).max() <= 3.0 + 1e-6


def test_flash_falloff_synthetic() -> None:
    K = np.array([[300.0, 0, 159.5], [0, 300, 119.5], [0, 0, 1]])
    v, u = np.mgrid[0:240, 0:320]
    d = np.stack([(u - 159.5) / 300, (v - 119.5) / 300, np.ones(u.shape)], -1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    axis = np.array([0.05, -0.08, 1.0])
    axis /= np.linalg.norm(axis)
    img = 0.6 * np.clip(d @ axis, 0, 1) ** 4.0 * d[..., 2] ** 3
    rng = np.random.default_rng(0)
    img = img * (1 + rng.normal(0, 0.01, img.shape))
    # a card known to be fronto-parallel: the tilt is the flash's
    fit = flash_falloff_from_greycard(np.repeat(img[..., None], 3, -1).astype(np.float32), K,
                                      fit_axis=True, fit_card_tilt=False)
    assert fit.exponent == pytest.approx(4.0, abs=0.1)
    assert np.degrees(np.arccos(np.clip(fit.axis @ axis, -1, 1))) < 0.5
    assert fit.rms_rel < 0.02
    hot = K @ axis
    assert fit.hotspot_px == pytest.approx((hot[0] / hot[2], hot[1] / hot[2]), abs=2.0)
    with pytest.raises(UvbrdfError, match="K or focal_35mm"):
        flash_falloff_from_greycard(np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(UvbrdfError, match="too few usable"):
        flash_falloff_from_greycard(np.zeros((10, 10, 3), np.uint8), K)


def test_flash_falloff_real_greycard(shared_dir: Path) -> None:
    p = _phone(shared_dir) / "greycard_low.jpg"
    img = read_bracket([p])[0]
    from uvbrdf.capture.files.exif import read_exif

    f35 = read_exif(p)["focal_35mm"]
    fit = flash_falloff_from_greycard(img, focal_35mm=f35)
    # a phone flash at 20 cm: strong, smooth falloff, well described by the cos^k model
    assert 0.5 < fit.exponent < 10
    assert fit.rms_rel < 0.06
    assert fit.model.shape == fit.observed.shape == (120, 160)
    files = sorted((_phone(shared_dir) / "colorcard_low").glob("*.jpg"))
    crv = response_curve_from_bracket(read_bracket(files), exposures_from_exif(files))
    fit2 = flash_falloff_from_greycard(img, focal_35mm=f35, curve=crv)
    assert fit2.rms_rel < fit.rms_rel  # the calibrated linearisation fits the model better
    np.testing.assert_allclose(fit2.axis, [0, 0, 1])     # the flash on the optical axis
    # physically plausible: a LED's falloff (with the phone's lens shading), a hand-held card
    assert 0.3 < fit2.exponent < 4 and fit2.card_tilt_deg < 20 and fit2.rms_rel < 0.025
    free = flash_falloff_from_greycard(img, focal_35mm=f35, curve=crv, fit_axis=True)
    assert free.rms_rel <= fit2.rms_rel + 1e-9  # two more parameters can only fit better
    assert free.axis_tilt_deg <= np.degrees(np.arctan(np.sqrt(2) * np.tan(np.radians(10)))) + 1e-6
    # the recovered tone curve has no plateau-and-jump shoulder above code 200
    assert np.diff(crv.log_exposure, axis=0)[200:].max() < 0.08
    assert isinstance(crv, ResponseCurve)
