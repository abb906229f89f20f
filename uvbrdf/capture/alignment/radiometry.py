r"""Radiometric calibration of a phone camera and its flash.

The reconstruction (Hui et al. 2017, Eq. 4) compares linear intensities with
:math:`E_q\cos^k\alpha/r^2\,\rho\,(n\cdot l)`, so photos must be linear in scene radiance and the
flash's angular falloff must be known.  Two one-time calibrations:

* :func:`response_curve_from_bracket` -- the camera response curve from an exposure bracket of a
  static scene (Debevec & Malik, "Recovering high dynamic range radiance maps from photographs",
  SIGGRAPH 1997, Eq. 3: :math:`g(Z_{ij}) = \ln E_i + \ln \Delta t_j` with a second-difference
  smoothness penalty and hat weights), and :func:`linearise` to apply it.
* :func:`flash_falloff_from_greycard` -- the flash's falloff from one photo of a fronto-parallel
  grey card: with the flash at the camera, a card at distance :math:`d` and a pixel ray at angle
  :math:`\alpha` to the flash axis, :math:`I \propto \cos^k\alpha\,\cos\theta / r^2` with
  :math:`r = d/\cos\beta`, :math:`\cos\theta = \cos\beta` (:math:`\beta` the ray's angle to the
  card normal), i.e. :math:`I = A\cos^k\alpha\,\cos^3\beta`; the fit returns :math:`k`
  (lens vignetting is folded into it: it is what the reconstruction needs).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.files.exif import read_exif
from uvbrdf.common.colour import srgb_to_linear
from uvbrdf.errors import UvbrdfError

__all__ = [
    "ResponseCurve",
    "response_curve_from_bracket",
    "linearise",
    "exposures_from_exif",
    "FlashFalloff",
    "flash_falloff_from_greycard",
    "read_bracket",
]


@dataclass
class ResponseCurve:
    """An inverse camera response: 8-bit value -> relative linear exposure, per channel.

    Attributes
    ----------
    log_exposure : (256, 3) float64
        :math:`g(z)` of Debevec & Malik (natural log of exposure), RGB.  The absolute scale is
        arbitrary; each channel is anchored so that code 128 maps to the sRGB EOTF's value
        there (0.2159), which makes the curve directly comparable with sRGB.
    n_samples : int
        Pixels used in the fit.
    residual : float
        RMS of the data term of the fit (log units).
    support : (256, 3) int64, optional
        How many of the fit's observations fell on each code: where it is small the curve is
        set by the smoothness prior alone (:meth:`reliable_range`).
    """

    log_exposure: NDArray[np.float64]
    n_samples: int = 0
    residual: float = 0.0
    support: NDArray[np.int64] | None = None

    def reliable_range(self, min_count: int = 3) -> tuple[int, int]:
        """The codes ``(lo, hi)`` between which every channel had at least ``min_count``
        observations within +-2 codes; values outside are extrapolated by the smoothness prior
        and are better treated as clipped.

        Examples
        --------
        >>> support = np.ones((256, 3), np.int64)
        >>> support[241:] = 0                      # nothing brighter than code 240 was seen
        >>> ResponseCurve(np.zeros((256, 3)), support=support).reliable_range(min_count=3)
        (0, 240)
        """
        if self.support is None:
            return 0, 255
        k = np.ones(5, dtype=np.int64)
        near = np.stack([np.convolve(self.support[:, c], k, mode="same") for c in range(3)], -1)
        ok = np.all(near >= min_count, axis=-1)
        idx = np.flatnonzero(ok)
        if idx.size == 0:
            return 128, 128
        return int(idx[0]), int(idx[-1])

    @property
    def linear(self) -> NDArray[np.float64]:
        """(256, 3) linear value of every code (code 128 -> 0.2159, as in sRGB)."""
        return np.exp(self.log_exposure)

    def deviation_from_srgb(self, lo: int = 16, hi: int = 240) -> float:
        """Max relative deviation of the curve from the sRGB EOTF over codes ``lo..hi``,
        after the best scale per channel (a measure of how non-sRGB the tone curve is)."""
        z = np.arange(lo, hi + 1)
        s = srgb_to_linear(z / 255.0).astype(np.float64)[:, None]
        lin = self.linear[lo : hi + 1]
        scale = np.exp(np.median(np.log(s) - np.log(lin), axis=0))
        return float(np.max(np.abs(lin * scale / s - 1.0)))


def _hat(z: NDArray) -> NDArray[np.float64]:
    z = np.asarray(z, dtype=np.float64)
    return np.minimum(z, 255.0 - z) + 1.0


def _solve_debevec(Z: NDArray[np.int64], log_t: NDArray[np.float64], lam: float
                   ) -> tuple[NDArray[np.float64], float]:
    """Debevec & Malik (1997) least squares for one channel; Z is (N pixels, P exposures)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import spsolve

    n, p = Z.shape
    w = _hat(Z).ravel()
    k = np.arange(n * p)
    pix = np.repeat(np.arange(n), p)
    r_ = [k, k]
    c_ = [Z.ravel(), 256 + pix]
    v_ = [w, -w]
    b = [w * np.tile(log_t, n)]
    # anchor g(128) = 0 (the caller re-anchors)
    r_.append(np.array([n * p]))
    c_.append(np.array([128]))
    v_.append(np.array([1.0]))
    b.append(np.array([0.0]))
    # smoothness: lam * (g(z-1) - 2 g(z) + g(z+1)), z = 1..254, with the same weight at every
    # code (the mid-range hat weight): Debevec & Malik weight it by the hat, which leaves the
    # sparsely sampled ends (a JPEG shoulder above ~230) free to plateau and jump
    z = np.arange(1, 255)
    wz = np.full(z.shape, lam * float(_hat(np.array(128.0))))
    rows = n * p + 1 + (z - 1)
    for off, f in ((-1, 1.0), (0, -2.0), (1, 1.0)):
        r_.append(rows)
        c_.append(z + off)
        v_.append(f * wz)
    b.append(np.zeros(254))
    A = coo_matrix((np.concatenate(v_), (np.concatenate(r_), np.concatenate(c_))),
                   shape=(n * p + 255, 256 + n)).tocsr()
    rhs = np.concatenate(b)
    # normal equations: (256 + n) unknowns, sparse and well conditioned (hat weights >= 1)
    x = spsolve((A.T @ A).tocsc(), A.T @ rhs)
    w2 = w.reshape(n, p)
    g = x[:256]
    lnE = x[256:]
    data = (g[Z] - lnE[:, None] - log_t[None, :]) * w2
    res = float(np.sqrt(np.sum(data**2) / np.sum(w2**2)))
    return g, res


def response_curve_from_bracket(
    images: Sequence[ArrayLike],
    exposures: Sequence[float],
    n_samples: int = 150,
    smoothness: float = 20.0,
    seed: int = 0,
) -> ResponseCurve:
    """Recover the inverse response curve from an exposure bracket (Debevec & Malik 1997, Eq. 3).

    Parameters
    ----------
    images : sequence of (H, W, 3) uint8
        The same static scene at different exposure times (RGB).
    exposures : sequence of float
        Exposure times in seconds (e.g. from :func:`exposures_from_exif`).
    n_samples : int
        Pixels sampled (on a jittered grid, from the flattest regions of the middle exposure).
    smoothness : float
        Weight :math:`\\lambda` of the second-difference penalty.
    seed : int
        Seed of the sample jitter (same seed, same curve).

    Returns
    -------
    ResponseCurve

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> radiance = np.kron(rng.uniform(0.02, 1.0, (8, 8, 3)), np.ones((8, 8, 1)))
    >>> times = [0.05, 0.1, 0.2, 0.4, 0.8, 1.6]
    >>> from uvbrdf.common.colour import linear_to_srgb
    >>> imgs = [np.round(linear_to_srgb(radiance * t) * 255).astype(np.uint8) for t in times]
    >>> crv = response_curve_from_bracket(imgs, times, n_samples=60)
    >>> crv.deviation_from_srgb(30, 230) < 0.05
    True
    """
    imgs = [np.asarray(im) for im in images]
    if len(imgs) != len(exposures) or len(imgs) < 2:
        raise UvbrdfError(f"response_curve_from_bracket: need >= 2 images with one exposure each, "
                          f"got {len(imgs)} images and {len(exposures)} exposures")
    shape = imgs[0].shape
    for i, im in enumerate(imgs):
        if im.shape != shape or im.dtype != np.uint8 or im.ndim != 3:
            raise UvbrdfError(f"response_curve_from_bracket: image {i} must be uint8 (H, W, 3) "
                              f"like the first {shape}, got {im.dtype} {im.shape}")
    t = np.asarray(exposures, dtype=np.float64)
    if np.any(t <= 0) or not np.all(np.isfinite(t)):
        raise UvbrdfError(f"response_curve_from_bracket: exposures must be positive, got {t}")
    order = np.argsort(t)
    imgs = [imgs[i] for i in order]
    t = t[order]
    h, w = shape[:2]
    mid = imgs[len(imgs) // 2].astype(np.float64).mean(axis=-1)
    # local flatness: gradient magnitude of the middle exposure, box-filtered
    gy, gx = np.gradient(mid)
    grad = np.hypot(gx, gy)
    from scipy.ndimage import uniform_filter

    flat = uniform_filter(grad, size=7)
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(n_samples * 4)))
    ys = np.linspace(4, h - 5, side)
    xs = np.linspace(4, w - 5, side)
    yy, xx = np.meshgrid(ys, xs, indexing="ij")
    yy = np.clip(np.round(yy + rng.uniform(-2, 2, yy.shape)), 0, h - 1).astype(int).ravel()
    xx = np.clip(np.round(xx + rng.uniform(-2, 2, xx.shape)), 0, w - 1).astype(int).ravel()
    keep = np.argsort(flat[yy, xx], kind="stable")[:n_samples]
    yy, xx = yy[keep], xx[keep]
    Z = np.stack([im[yy, xx] for im in imgs], axis=1).astype(np.int64)  # N, P, 3
    g = np.zeros((256, 3))
    res = []
    for c in range(3):
        gc, r = _solve_debevec(Z[..., c], np.log(t), smoothness)
        g[:, c] = gc
        res.append(r)
    # enforce monotonicity (the fit can wiggle where few samples exist), anchor at code 128
    g = np.maximum.accumulate(g, axis=0)
    g += np.log(float(srgb_to_linear(128 / 255.0))) - g[128]
    support = np.stack([np.bincount(Z[..., c].ravel(), minlength=256) for c in range(3)], -1)
    return ResponseCurve(g, int(len(yy)), float(np.mean(res)), support.astype(np.int64))


def linearise(image: ArrayLike, curve: ResponseCurve) -> NDArray[np.float32]:
    """Map an 8-bit RGB image through a recovered response curve.

    Examples
    --------
    >>> crv = ResponseCurve(np.log(np.linspace(1e-3, 1, 256))[:, None].repeat(3, 1))
    >>> float(linearise(np.full((1, 1, 3), 255, np.uint8), crv)[0, 0, 0])
    1.0
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[-1] != 3:
        raise UvbrdfError(f"linearise: need a uint8 (H, W, 3) image, got {img.dtype} {img.shape}")
    lin = curve.linear
    out = np.stack([lin[img[..., c], c] for c in range(3)], axis=-1)
    return out.astype(np.float32)


def exposures_from_exif(paths: Sequence[str | Path]) -> list[float]:
    """Exposure times (s) read from each file's EXIF ExposureTime tag.

    Raises :class:`UvbrdfError` naming the first file without one.

    Examples
    --------
    >>> import tempfile
    >>> from uvbrdf.capture.files.photo_io import write_photo
    >>> p = Path(tempfile.mkdtemp()) / "a.png"
    >>> _ = write_photo(p, np.zeros((2, 2)), "srgb8")
    >>> try:
    ...     exposures_from_exif([p])
    ... except UvbrdfError as e:
    ...     print("no exposure" in str(e))
    True
    """
    out = []
    for p in paths:
        ex = read_exif(p)
        if "exposure_s" not in ex:
            raise UvbrdfError(f"{p}: no exposure time in EXIF; give the exposures explicitly")
        out.append(float(ex["exposure_s"]))
    return out


def read_bracket(paths: Sequence[str | Path]) -> list[NDArray[np.uint8]]:
    """Read 8-bit RGB images (for :func:`response_curve_from_bracket`).

    Examples
    --------
    >>> read_bracket([])
    []
    """
    import cv2

    out = []
    for p in paths:
        im = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if im is None:
            raise UvbrdfError(f"{p}: cannot read image")
        out.append(cast(NDArray[np.uint8], np.ascontiguousarray(im[..., ::-1])))
    return out


@dataclass
class FlashFalloff:
    r"""Result of :func:`flash_falloff_from_greycard`.

    Attributes
    ----------
    exponent : float
        :math:`k` of :math:`\cos^k\alpha` (flash falloff times lens vignetting).
    axis : (3,) float64
        Unit flash axis in the camera frame (OpenCV: x right, y down, z forward).
    amplitude : float
        :math:`A` (linear units at the image centre, card distance included).
    rms_rel : float
        RMS relative residual of the fit.
    model : (h, w) float32
        The fitted image (at the fit's working resolution).
    observed : (h, w) float32
        The linearised luminance it was fitted to.
    hotspot_px : (float, float)
        Where the flash axis meets the image (pixels, full resolution).
    card_normal : (3,) float64
        Unit normal of the card's plane in the camera frame (``[0, 0, 1]`` fronto-parallel).
    """

    exponent: float
    axis: NDArray[np.float64]
    amplitude: float
    rms_rel: float
    model: NDArray[np.float32]
    observed: NDArray[np.float32]
    hotspot_px: tuple[float, float]
    card_normal: NDArray[np.float64] = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))

    @property
    def axis_tilt_deg(self) -> float:
        """Angle between the flash axis and the optical axis (degrees)."""
        return float(np.degrees(np.arccos(np.clip(self.axis[2], -1.0, 1.0))))

    @property
    def card_tilt_deg(self) -> float:
        """Angle between the card's normal and the optical axis (degrees)."""
        return float(np.degrees(np.arccos(np.clip(self.card_normal[2], -1.0, 1.0))))


def flash_falloff_from_greycard(
    image: ArrayLike,
    K: ArrayLike | None = None,
    curve: ResponseCurve | None = None,
    focal_35mm: float | None = None,
    work_width: int = 160,
    crop: float = 0.0,
    fit_axis: bool = False,
    fit_card_tilt: bool = True,
    max_axis_tilt_deg: float = 10.0,
    max_card_tilt_deg: float = 30.0,
    exponent_range: tuple[float, float] = (0.0, 8.0),
) -> FlashFalloff:
    r"""Fit the flash's angular falloff :math:`I = A\cos^k\alpha\,(\mathbf m\cdot\mathbf r)^3`
    to a grey card photo.

    A Lambertian card on the plane :math:`\mathbf m\cdot\mathbf X = d` seen along the unit ray
    :math:`\mathbf r` lies at distance :math:`t = d/(\mathbf m\cdot\mathbf r)` and receives the
    flash at incidence cosine :math:`\mathbf m\cdot\mathbf r`, so its irradiance is
    :math:`I(\alpha)(\mathbf m\cdot\mathbf r)/t^2 \propto \cos^k\alpha\,(\mathbf m\cdot
    \mathbf r)^3`, with :math:`\alpha` the angle to the flash axis (inverse-square law and
    Lambert's cosine; for a fronto-parallel card :math:`\mathbf m\cdot\mathbf r = \cos\beta`).
    The card's tilt and the flash axis are fitted separately, each within a physical bound: a
    phone's flash points along the optical axis to within a few degrees, so a hot spot far off
    centre is the card's tilt, not the flash's.

    Parameters
    ----------
    image : (H, W, 3) uint8 or float linear
        A fronto-parallel, uniformly grey card filling the frame, lit by the flash only.
    K : (3, 3), optional
        Intrinsics at the image's resolution; else from ``focal_35mm`` (EXIF).
    curve : ResponseCurve, optional
        Linearisation for uint8 input (default: the sRGB EOTF).
    focal_35mm : float, optional
    work_width : int
        The fit runs on the image resized to this width (area averaging).
    crop : float
        Fraction of the width/height ignored at each border (card edges, fingers).
    fit_axis : bool
        Fit the flash axis too (two tilt angles, within ``max_axis_tilt_deg`` of the optical axis
        in each direction). Off by default: a phone's flash points along its optical axis, and a
        fitted flash tilt trades against the card's tilt (a real phone's grey card:
        docs/reconstruction_notes.md, "Elsewhere in the package").
    fit_card_tilt : bool
        Fit the card's normal (within ``max_card_tilt_deg``) or take it fronto-parallel.
    max_axis_tilt_deg, max_card_tilt_deg : float
        Bounds of the two tilts (per direction, degrees).
    exponent_range : (float, float)
        Bounds of :math:`k` (a bare LED is :math:`k \approx 1`; lens vignetting adds to it).

    Returns
    -------
    FlashFalloff

    Examples
    --------
    >>> K = np.array([[300., 0, 159.5], [0, 300, 119.5], [0, 0, 1]])
    >>> v, u = np.mgrid[0:240, 0:320]
    >>> d = np.stack([(u - 159.5) / 300, (v - 119.5) / 300, np.ones(u.shape)], -1)
    >>> d /= np.linalg.norm(d, axis=-1, keepdims=True)
    >>> img = 0.5 * d[..., 2] ** (3 + 2.0)       # k = 2, axis = optical axis
    >>> fit = flash_falloff_from_greycard(np.repeat(img[..., None], 3, -1), K)
    >>> round(fit.exponent, 3), fit.rms_rel < 1e-4
    (2.0, True)
    """
    import cv2
    from scipy.optimize import least_squares

    img = np.asarray(image)
    if img.ndim != 3 or img.shape[-1] != 3:
        raise UvbrdfError(f"flash_falloff_from_greycard: need an (H, W, 3) image, got {img.shape}")
    if img.dtype == np.uint8:
        lin = linearise(img, curve) if curve is not None else srgb_to_linear(img / 255.0)
    else:
        lin = np.asarray(img, dtype=np.float32)
    h, w = lin.shape[:2]
    if K is None:
        if focal_35mm is None:
            raise UvbrdfError("flash_falloff_from_greycard: give K or focal_35mm (EXIF)")
        from uvbrdf.capture.files.exif import intrinsics_from_exif

        K = intrinsics_from_exif(None, w, h, focal_35mm=focal_35mm)
    Km = np.asarray(K, dtype=np.float64)
    lum = lin.astype(np.float32).mean(axis=-1)
    s = work_width / w
    ww, wh = work_width, max(2, int(round(h * s)))
    small = cv2.resize(lum, (ww, wh), interpolation=cv2.INTER_AREA)
    # pixel centres of the small image in full-resolution coordinates
    uu = (np.arange(ww) + 0.5) / s - 0.5
    vv = (np.arange(wh) + 0.5) * (h / wh) - 0.5
    U, V = np.meshgrid(uu, vv)
    rays = np.stack([(U - Km[0, 2]) / Km[0, 0], (V - Km[1, 2]) / Km[1, 1], np.ones_like(U)], -1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    m = np.ones((wh, ww), dtype=bool)
    if crop > 0:
        cy, cx = int(round(crop * wh)), int(round(crop * ww))
        m[:cy] = m[-cy or wh:] = False
        m[:, :cx] = m[:, -cx or ww:] = False
    m &= (small > 0.005) & (small < 0.98)
    if m.sum() < 20:
        raise UvbrdfError("flash_falloff_from_greycard: too few usable pixels (image saturated "
                          "or black)")
    obs = small[m].astype(np.float64)
    R = rays[m]

    ta, tc = np.tan(np.radians(max_axis_tilt_deg)), np.tan(np.radians(max_card_tilt_deg))
    # parameters: ln A, k, flash axis (ax, ay), card normal (mx, my); the fixed ones are pinned
    free = np.array([True, True, fit_axis, fit_axis, fit_card_tilt, fit_card_tilt])
    lo = np.array([-np.inf, exponent_range[0], -ta, -ta, -tc, -tc])
    hi = np.array([np.inf, exponent_range[1], ta, ta, tc, tc])

    def unit(x: float, y: float) -> NDArray[np.float64]:
        v = np.array([x, y, 1.0])
        return v / np.linalg.norm(v)

    def full_params(q: NDArray[np.float64]) -> NDArray[np.float64]:
        p = np.zeros(6)
        p[free] = q
        return p

    def model(p: NDArray[np.float64], rays_: NDArray[np.float64]) -> NDArray[np.float64]:
        lnA, k, ax, ay, mx, my = p
        ca = np.clip(rays_ @ unit(ax, ay), 1e-6, 1.0)
        cm = np.clip(rays_ @ unit(mx, my), 1e-6, 1.0)
        return np.exp(lnA) * ca**k * cm**3

    # where k is close to 3 a tilted flash and a tilted card make nearly the same image; a weak
    # prior (a 10 deg flash tilt costs as much as 0.2 % of RMS residual) then gives the tilt to
    # the card, the more likely of the two for a hand-held card and a phone's fixed flash
    w_axis = np.sqrt(obs.size) * 0.002 / np.tan(np.radians(10.0))

    def resid(q: NDArray[np.float64]) -> NDArray[np.float64]:
        p = full_params(q)
        return np.r_[model(p, R) / obs - 1.0, w_axis * p[2:4]]

    p0 = np.array([np.log(np.percentile(obs, 95)), 1.0, 0.0, 0.0, 0.0, 0.0])
    p0[1] = float(np.clip(p0[1], *exponent_range))
    sol = least_squares(resid, p0[free], bounds=(lo[free], hi[free]), method="trf",
                        xtol=1e-12, ftol=1e-12)
    lnA, k, ax, ay, mx, my = full_params(sol.x)
    a = unit(ax, ay)
    full = model(full_params(sol.x), rays).astype(np.float32)
    hot = (float(Km[0, 0] * ax + Km[0, 2]), float(Km[1, 1] * ay + Km[1, 2]))
    rms = float(np.sqrt(np.mean(resid(sol.x)[:-2] ** 2)))
    obs_full = np.where(m, small, np.nan).astype(np.float32)
    return FlashFalloff(float(k), a, float(np.exp(lnA)), rms, full, obs_full, hot, unit(mx, my))


