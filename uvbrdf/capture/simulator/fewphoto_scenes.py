r"""Realistic few-photo captures: simulated hand-held flash captures like the public real ones.

Real rectified hand-held captures of near-planar samples (e.g. the MaterialGAN data, Guo et al.
2020, imported with :mod:`uvbrdf.capture.files.materialgan`) differ from the paper's 100-photo
setting (Hui et al. 2017, Sec. 4) in everything that makes a per-pixel fit overfit: **9 photos**
from 10-30 cm, **8-bit gamma-2.2** values with **2-6 % of the pixels clipped** in the highlights, an
unknown flash power, **0.5-1 px misregistration**, lens **vignetting**, and materials that are in
no dictionary.  :func:`fewphoto_scene` simulates such samples with ground truth:

* ``"card"`` -- a printed card: a textured diffuse print on paper (GGX, alpha 0.42) with
  metallic-ink glyphs (coloured conductor-like Fresnel, alpha 0.11) and a gentle bend;
* ``"lid"`` -- an embossed plastic lid: one coloured plastic (alpha 0.07, F0 0.045) with raised
  discs and ridges (normals tilted up to ~25 degrees at their flanks);
* ``"tile"`` -- a glossy mosaic tile: squares of glazed colours (alpha 0.035) in a recessed,
  rough, grey grout with bevelled edges;
* ``"grazing"`` -- a close, grazing capture: a glazed ceramic tile, 10 cm on a side, in a 3 x 3
  checker of near-black glaze (alpha 0.03, at the corners) and coloured glazes (alpha 0.09),
  the camera about 10 cm above it, so that view and light are grazing at the edges; with
  ``realism="real"`` about a fifth of the pixels are valid (neither clipped nor dark) in at
  most one photo;
* ``"relief"`` -- a non-flat sample: an embossed plaque (domes and ridges, normals tilted by
  tens of degrees, up to ~45) in a satin lacquer (alpha 0.2) on a rougher ground.

**Realism.**  With ``realism="ideal"`` the stack records what the photos were taken with (the
flash 8 mm from the lens, at a known position; exact camera positions; one exposure; an
isotropic flash): the suite as it was first built.  ``realism="real"`` adds what real captures
get wrong, each drawn once per capture from its own random stream (the sample, the poses, the
shifts and the noise are those of the ideal capture of the same seed):

* an **unknown flash offset** of 5-15 mm from the lens, in the camera frame (the same in every
  photo); the photos are rendered with the true flash, the stack records light = camera (as
  public datasets do);
* **camera positions recorded with errors** of millimetres to centimetres (log-uniform
  magnitude, random direction per photo); the photos are rendered at the true pose, the stack
  records the perturbed one (and the flash axis that follows from it);
* a **per-photo exposure gain** jitter (log-normal, 10 %);
* a **flash angular profile** :math:`\cos^k` about the flash axis (the true camera's optical
  axis), unknown to a fit.
* the **black-level clamp** of a phone's pipeline (a linear 0.002 subtracted before the gamma,
  clamped at 0), which crushes the shadows to codes near 0, so that dark pixels are marked
  invalid as in real 8-bit photos (the grazing scene's under-observed fifth comes from it
  and from its clipped highlights).

The reflectance is the GGX microfacet model with Schlick's Fresnel and a Lambertian floor
(Walter et al. 2007; :class:`uvbrdf.brdf.models.GGX`) per pixel, with parameters chosen away from
the synthetic library's materials (its lobes are jittered presets; these are not among them).  The
image formation is the stack's (:mod:`uvbrdf.capture.stack`) times a vignetting
:math:`\cos^4` of the angle off the camera's axis, then a per-photo sub-pixel shift, photon and
read noise, the 2.2 gamma, 8-bit quantisation and clipping; the returned
:class:`uvbrdf.capture.stack.AlignedStack` holds the decoded linear values, clipped pixels marked
invalid (their values kept: they are lower bounds), no light intensity (unknown flash scale).

Ground truth: normals, the per-pixel GGX parameters, the true poses, flash and gains, and
:func:`render_truth` for novel lights.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.models import GGX
from uvbrdf.capture.alignment.rectify import rectification_grid
from uvbrdf.capture.files.capture_io import write_capture
from uvbrdf.capture.image_formation import render_point_light, valid_mask
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.common.colour import gamma22_to_linear, linear_to_gamma22
from uvbrdf.errors import UvbrdfError

__all__ = ["SCENES", "HARD_SCENES", "ALL_SCENES", "REALISMS", "PHOTO_POSES", "PHOTO_SHIFTS",
           "FewPhotoTruth", "fewphoto_scene", "render_truth", "lens_vignetting", "shift_image",
           "expected_shift_kernel", "render_photo_truth", "novel_lights",
           "under_observed_fraction", "write_fewphoto_capture"]

#: The first suite's scenes (flat-ish samples, 10-30 cm).
SCENES = ("card", "lid", "tile")
#: The harder scenes: a close grazing capture and a non-flat sample.
HARD_SCENES = ("grazing", "relief")
ALL_SCENES = SCENES + HARD_SCENES
REALISMS = ("ideal", "real")
#: Where :func:`render_photo_truth` puts photo q's camera and flash: where the photo was taken,
#: where the stack records them, or at the recorded camera with the true flash offset.
PHOTO_POSES = ("true", "recorded", "recorded_offset")
#: What :func:`render_photo_truth` does about photo q's misregistration.
PHOTO_SHIFTS = ("none", "photo", "expected")
F32 = np.float32

#: Per scene: sample side (m), camera heights (m), clipped share of all pixels.
_GEOMETRY: dict[str, tuple[float, tuple[float, float], float]] = {
    "card": (0.08, (0.10, 0.30), 0.04), "lid": (0.08, (0.10, 0.30), 0.04),
    "tile": (0.08, (0.10, 0.30), 0.04), "grazing": (0.10, (0.09, 0.11), 0.06),
    "relief": (0.08, (0.10, 0.30), 0.04),
}
#: The grazing scene's near-black glaze: diffuse albedo and GGX alpha.
_GRAZING_BLACK = 0.001
_GRAZING_ALPHA = 0.03
#: ``realism="real"`` defaults: flash offset range (m), pose error range (m), log-normal gain
#: jitter, flash profile exponent k, black level (linear).
_REAL: dict[str, Any] = {"flash_offset_m": (0.005, 0.015), "pose_error_m": (0.002, 0.015),
                         "gain_jitter": 0.10, "flash_profile": 2.0, "black_level": 0.002}


@dataclass
class FewPhotoTruth:
    r"""Ground truth of a simulated few-photo capture.

    ``normals`` (H, W, 3); GGX maps ``rho_d`` (H, W, 3), ``f0`` (H, W, 3), ``alpha`` (H, W);
    ``labels`` (H, W) int (0 = base material, 1 = ink / relief / grout / inlay); ``world_points``
    (H, W, 3); ``gain`` the linear exposure scale the photos were taken with (unknown to a fit);
    ``clipped_fraction``.  What the photos were really taken with (the stack may record
    otherwise): ``camera_positions``, ``light_positions`` and ``light_axes`` (Q, 3),
    ``flash_offset_camera`` (3,) the flash's offset from the lens in the camera frame (x right,
    y up, z along the optical axis; None for the ideal offset, fixed in the world frame) and
    whether the stack knows it (``flash_offset_known``), ``pose_errors`` (Q, 3)
    recorded minus true camera position, ``exposure_gains`` (Q,) the per-photo factor on top of
    ``gain``, ``flash_profile`` the k of the flash's :math:`\cos^k` profile, and
    ``under_observed_fraction``, the share of pixels valid in at most one photo.
    """

    name: str
    normals: NDArray[np.float32]
    rho_d: NDArray[np.float32]
    f0: NDArray[np.float32]
    alpha: NDArray[np.float32]
    labels: NDArray[np.int8]
    world_points: NDArray[np.float32]
    gain: float
    clipped_fraction: float
    realism: str = "ideal"
    camera_positions: NDArray[np.float64] | None = None
    light_positions: NDArray[np.float64] | None = None
    light_axes: NDArray[np.float64] | None = None
    flash_offset_camera: NDArray[np.float64] | None = None
    flash_offset_known: bool = True
    pose_errors: NDArray[np.float64] | None = None
    exposure_gains: NDArray[np.float64] | None = None
    flash_profile: float = 0.0
    under_observed_fraction: float = 0.0


def _smooth_noise(rng: np.random.Generator, n: int, sigma: float) -> NDArray[np.float64]:
    from scipy.ndimage import gaussian_filter

    x = gaussian_filter(rng.standard_normal((n, n)), sigma, mode="wrap")
    return (x - x.mean()) / (x.std() + 1e-12)


def _normals_from_height(z: NDArray[np.float64], px: float) -> NDArray[np.float32]:
    gy, gx = np.gradient(z, px)
    # rows grow towards -y: dz/dy = -dz/drow
    n = np.stack([-gx, gy, np.ones_like(z)], -1)
    return (n / np.linalg.norm(n, axis=-1, keepdims=True)).astype(F32)


def _maps(name: str, n: int, px: float, rng: np.random.Generator) -> tuple[NDArray, ...]:
    from scipy.ndimage import gaussian_filter

    yy, xx = (np.mgrid[0:n, 0:n] + 0.5) / n                       # 0..1, rows down
    if name == "card":
        tex = _smooth_noise(rng, n, n / 40)
        hue = _smooth_noise(rng, n, n / 12)
        paper = np.stack([0.62 + 0.12 * hue, 0.50 + 0.08 * tex, 0.36 - 0.10 * hue], -1)
        stripes = np.sin(2 * np.pi * (xx * 5 + 0.3 * np.sin(2 * np.pi * yy * 2))) > 0.55
        blobs = _smooth_noise(rng, n, n / 16) > 0.9
        ink = stripes | blobs
        rho = np.where(ink[..., None], [0.02, 0.05, 0.05], paper)
        f0 = np.where(ink[..., None], [0.25, 0.75, 0.70], [0.04, 0.04, 0.04])
        alpha = np.where(ink, 0.11, 0.42)
        z = 1.2e-3 * ((xx - 0.5) ** 2 - 0.6 * (yy - 0.5) ** 2)    # a bent card
        labels = ink
    elif name == "lid":
        rho = np.broadcast_to([0.55, 0.12, 0.10], (n, n, 3)).copy()
        f0 = np.full((n, n, 3), 0.045)
        alpha = np.full((n, n), 0.07)
        z = np.zeros((n, n))
        for cx, cy, r in ((0.3, 0.3, 0.12), (0.7, 0.35, 0.09), (0.45, 0.72, 0.14)):
            d = np.hypot(xx - cx, yy - cy) / r
            z += 1.8e-3 * np.clip(1.5 - 1.5 * d, 0, 1) ** 0.7
        z += 0.6e-3 * (np.sin(2 * np.pi * xx * 6) > 0.6) * (yy > 0.85)
        z = gaussian_filter(z, n / 100)
        labels = z > 0.1e-3
    elif name == "tile":
        k = 6
        cell = np.floor(xx * k).astype(int) + k * np.floor(yy * k).astype(int)
        pal = np.array([[0.08, 0.25, 0.55], [0.70, 0.68, 0.62], [0.10, 0.40, 0.32],
                        [0.55, 0.30, 0.10]])
        cols = pal[rng.integers(0, len(pal), k * k)][cell]
        fx, fy = (xx * k) % 1, (yy * k) % 1
        edge = np.minimum(np.minimum(fx, 1 - fx), np.minimum(fy, 1 - fy))   # 0 at the seams
        grout = edge < 0.06
        rho = np.where(grout[..., None], [0.45, 0.44, 0.42], cols)
        f0 = np.where(grout[..., None], 0.02, 0.05) * np.ones(3)
        alpha = np.where(grout, 0.55, 0.035)
        z = -0.8e-3 * np.clip(1 - (edge - 0.06) / 0.05, 0, 1) ** 2 * (edge < 0.11)
        z = gaussian_filter(z, 0.6)
        labels = grout
    elif name == "grazing":
        glaze = _smooth_noise(rng, n, n / 10)
        fine = _smooth_noise(rng, n, n / 50)
        black = _GRAZING_BLACK * np.stack([1 + 0.3 * glaze, 1 + 0.2 * fine, 1.6 - 0.3 * glaze], -1)
        k = 3                                      # a 3 x 3 checker: black glaze at the corners
        light = (np.floor(xx * k) + np.floor(yy * k)) % 2 == 1
        light_cols = np.array([[0.62, 0.50, 0.34], [0.30, 0.48, 0.60], [0.55, 0.58, 0.52],
                               [0.64, 0.40, 0.30]])
        rho = np.where(light[..., None], light_cols[np.floor(xx * k).astype(int)
                                                    + np.floor(yy * k).astype(int) - 1
                                                    ] * (1 + 0.1 * fine[..., None]), black)
        f0 = np.full((n, n, 3), 0.045)
        alpha = np.where(light, 0.09, _GRAZING_ALPHA)
        z = 0.4e-3 * ((xx - 0.5) ** 2 + (yy - 0.5) ** 2)          # a slightly dished tile
        labels = light
    elif name == "relief":
        paint = _smooth_noise(rng, n, n / 14)
        domes = np.zeros((n, n))
        for cx, cy, r in ((0.25, 0.28, 0.10), (0.68, 0.25, 0.08), (0.30, 0.72, 0.12),
                          (0.72, 0.70, 0.13), (0.50, 0.50, 0.06)):
            d = np.hypot(xx - cx, yy - cy) / r
            domes += np.sqrt(np.clip(1 - d**2, 0, None))
        ridges = np.clip(np.cos(2 * np.pi * (xx - 0.4 * yy) * 7), 0, None) ** 2
        z = 3.5e-3 * gaussian_filter(domes, n / 90) + 0.9e-3 * ridges * (domes < 0.05)
        raised = domes > 0.05
        rho = np.where(raised[..., None], np.stack([0.20 + 0.04 * paint, 0.32 + 0.03 * paint,
                                                    0.45 + 0.05 * paint], -1),
                       [0.40, 0.36, 0.30])
        f0 = np.where(raised[..., None], 0.05, 0.03) * np.ones(3)
        alpha = np.where(raised, 0.20, 0.45)
        labels = raised
    else:
        raise UvbrdfError(f"fewphoto_scene: name must be one of {ALL_SCENES}, got {name!r}")
    return rho, f0, alpha, z, labels


def novel_lights(size_m: float, n: int = 6, seed: int = 100) -> NDArray[np.float64]:
    """``n`` collocated flash positions (metres) for novel-light tests, at 12-32 cm above the
    sample and off its centre by up to its half size (none of them a training position).

    Examples
    --------
    >>> novel_lights(0.08, 4).shape
    (4, 3)
    """
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-0.5, 0.5, (n, 2)) * size_m
    z = rng.uniform(0.12, 0.32, n)
    return np.column_stack([xy, z])


def render_truth(truth: FewPhotoTruth, camera_position: ArrayLike, light_position: ArrayLike,
                 light_intensity: ArrayLike = 1.0, light_axis: ArrayLike | None = None,
                 falloff_exponent: float = 0.0) -> NDArray[np.float32]:
    r"""Linear image (H, W, 3) of the true sample for one camera and point light:
    :math:`E\,a\,f_r(\mathbf n, \mathbf l, \mathbf v) (\mathbf n\cdot\mathbf l) / r^2`, no
    vignetting, no clipping (the reference for novel-light errors), with the flash's angular
    profile :math:`a = \cos^k` about ``light_axis`` when ``falloff_exponent`` k is not 0: the
    forward model of :func:`uvbrdf.capture.image_formation.render_point_light`.

    Examples
    --------
    >>> st, gt = fewphoto_scene("lid", resolution=16, seed=0)
    >>> render_truth(gt, [0, 0, .2], [0, 0, .2]).shape
    (16, 16, 3)
    """
    n = truth.normals.astype(np.float64)
    model = GGX(rho_d=truth.rho_d.astype(np.float64), F0=truth.f0.astype(np.float64),
                alpha=np.repeat(truth.alpha.astype(np.float64)[..., None], 3, -1))
    axis = None
    if falloff_exponent:
        ax = np.asarray([0.0, 0.0, -1.0] if light_axis is None else light_axis, float)
        axis = ax / np.linalg.norm(ax)
    return render_point_light(truth.world_points, n, camera_position, light_position,
                              lambda ld, vd: model.eval_nlv(n, ld, vd), light_intensity, axis,
                              falloff_exponent)


def lens_vignetting(world_points: ArrayLike, camera_position: ArrayLike,
                    exponent: float = 4.0) -> NDArray[np.float64]:
    r"""Vignetting factor (H, W, 1) of a camera aimed at the sample's centre (the origin):
    :math:`\cos^k\beta`, :math:`\beta` the angle between the ray from the camera to a point
    and the optical axis; :math:`k = 4` is the natural vignetting of a thin lens (the
    cosine-fourth law of image irradiance, Horn, *Robot Vision*, MIT Press 1986, the
    radiometry of image formation).  The simulator's photos are multiplied by it
    (``fewphoto_scene(vignetting=k)``).

    Examples
    --------
    >>> w = np.array([[[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]]])
    >>> lens_vignetting(w, [0, 0, 0.2])[..., 0].round(4).tolist()
    [[1.0, 0.25]]
    """
    cam = np.asarray(camera_position, np.float64)
    ray = np.asarray(world_points, np.float64) - cam
    ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
    axis = -cam / np.linalg.norm(cam)
    return (np.clip(ray @ axis, 0, 1) ** exponent)[..., None]


def shift_image(image: ArrayLike, shift_px: ArrayLike) -> NDArray[np.float32]:
    """(H, W, C) image moved by a sub-pixel ``shift_px`` (rows, columns), linear interpolation,
    edges extended: the simulator's misregistration of a photo (``meta["shifts_px"]``).

    Examples
    --------
    >>> img = np.zeros((3, 3, 1)); img[1, 1] = 1
    >>> shift_image(img, [0, 0.5])[1, :, 0].tolist()
    [0.0, 0.5, 0.5]
    """
    from scipy.ndimage import shift as nd_shift

    img = np.asarray(image, F32)
    return np.stack([nd_shift(img[..., c], shift_px, order=1, mode="nearest")
                     for c in range(img.shape[-1])], -1)


def expected_shift_kernel(radius_px: tuple[float, float], n_radii: int = 8,
                          n_angles: int = 64) -> NDArray[np.float64]:
    r"""(3, 3) kernel of the mean of :func:`shift_image` over the simulator's misregistration:
    a shift of radius uniform in ``radius_px`` (below 1 px) and a uniform direction.

    Linear interpolation by :math:`\mathbf s` weighs neighbour :math:`\mathbf d` by
    :math:`\prod_i \max(0, 1 - |d_i - s_i|)`, linear in the image, so the mean of the shifted
    images is the image filtered by the mean weights (midpoint quadrature over radius and
    angle).  Filtering the true render by it is the expectation of the photo over an unknown
    shift: per pixel, the prediction with the least squared error in expectation over the
    shift (Bayes' estimator under squared loss; before a per-photo scale and clipped-pixel
    bounds, and not for every single shift) when the held-out photo's shift cannot be known.

    Examples
    --------
    >>> k = expected_shift_kernel((0.5, 1.0))
    >>> round(float(k.sum()), 6), bool(k[1, 1] == k.max()), bool(np.allclose(k, k.T))
    (1.0, True, True)
    """
    lo, hi = float(radius_px[0]), float(radius_px[1])
    if not 0 <= lo <= hi <= 1:
        raise UvbrdfError(f"expected_shift_kernel: radius_px must be 0 <= lo <= hi <= 1 px, got "
                          f"{radius_px}")
    r = lo + (hi - lo) * (np.arange(n_radii) + 0.5) / n_radii
    a = 2 * np.pi * np.arange(n_angles) / n_angles
    sy = (r[:, None] * np.sin(a)).ravel()
    sx = (r[:, None] * np.cos(a)).ravel()
    d = np.array([-1.0, 0.0, 1.0])
    wy = np.clip(1 - np.abs(d[:, None] - sy), 0, None)        # (3, S)
    wx = np.clip(1 - np.abs(d[:, None] - sx), 0, None)
    return np.einsum("is,js->ij", wy, wx) / sy.size


def render_photo_truth(truth: FewPhotoTruth, stack: AlignedStack, q: int,
                       pose: str = "true", shift: str = "none") -> NDArray[np.float32]:
    r"""Photo ``q`` of a :func:`fewphoto_scene` capture as the true sample renders it, without
    the photo's noise, black level, 8-bit quantisation and clipping (and, by default, without
    its sub-pixel shift).

    The simulator's linear image formation before those steps: :func:`render_truth` (GGX maps,
    true normals, the flash's :math:`\cos^k` profile about its axis, inverse-square fall-off)
    times :func:`lens_vignetting` (the stack's ``meta["vignetting"]`` exponent) times the
    photo's exposure, ``truth.gain * truth.exposure_gains[q]``.  ``pose`` says where the
    camera and the flash are:

    * ``"true"`` -- where photo q was taken (``truth.camera_positions``, ``light_positions``,
      ``light_axes``): up to noise, shift and coding this *is* the photo;
    * ``"recorded"`` -- where the stack records them (camera, light and flash axis): what an
      evaluation re-renders a held-out photo at, and what a perfect material estimate would
      give there;
    * ``"recorded_offset"`` -- the recorded camera, the flash at the true offset from the lens
      (``truth.flash_offset_camera`` in the recorded camera's frame; the recorded light when
      the offset is known): what a fit that learns the offset exactly could reach.

    ``shift`` says what is done about the photo's misregistration: ``"none"`` (the sample as
    it lies in the rectified grid), ``"photo"`` (the photo's own shift, ``meta["shifts_px"]``,
    which no fit of a held-out photo knows: at the true pose this leaves only noise and coding)
    or ``"expected"`` (filtered by :func:`expected_shift_kernel` of the capture's
    ``meta["misregistration_px"]``: the best prediction of a photo whose shift is unknown).

    With ``realism="ideal"`` the three poses agree.  Scored against the photo with
    :func:`uvbrdf.common.metrics.heldout_scaled_error` (one scale per photo, so the exposure
    does not matter there), this is the oracle of a held-out-photo evaluation: the error the
    exact material leaves at that pose.

    Parameters
    ----------
    truth : FewPhotoTruth
        The ground truth :func:`fewphoto_scene` returned with ``stack``.
    stack : AlignedStack
        The capture (its recorded poses and ``meta["vignetting"]``).
    q : int
        Photo index.
    pose : {"true", "recorded", "recorded_offset"}
    shift : {"none", "photo", "expected"}

    Returns
    -------
    (H, W, 3) float32
        Linear values on the photo's scale (1 is the white level).

    Examples
    --------
    >>> st, gt = fewphoto_scene("lid", resolution=16, seed=0)
    >>> img = render_photo_truth(gt, st, 0)
    >>> bool(np.allclose(img, render_photo_truth(gt, st, 0, "recorded")))
    True
    >>> st, gt = fewphoto_scene("lid", realism="real", resolution=16, seed=0)
    >>> a, b = (render_photo_truth(gt, st, 0, p) for p in ("true", "recorded"))
    >>> bool(np.abs(a - b).max() > 1e-3)
    True
    """
    if pose not in PHOTO_POSES:
        raise UvbrdfError(f"render_photo_truth: pose must be one of {PHOTO_POSES}, got {pose!r}")
    if shift not in PHOTO_SHIFTS:
        raise UvbrdfError(f"render_photo_truth: shift must be one of {PHOTO_SHIFTS}, got "
                          f"{shift!r}")
    meta = stack.meta or {}
    key = {"photo": "shifts_px", "expected": "misregistration_px"}.get(shift)
    if key is not None and key not in meta:
        raise UvbrdfError(f"render_photo_truth: shift={shift!r} needs the stack's "
                          f"meta[{key!r}]: pass the stack fewphoto_scene returned")
    if truth.camera_positions is None or truth.light_positions is None:
        raise UvbrdfError("render_photo_truth: truth has no photo poses: pass the FewPhotoTruth "
                          "that fewphoto_scene returned with the stack")
    n = len(truth.camera_positions)
    if stack.n_photos != n or not 0 <= q < n:
        raise UvbrdfError(f"render_photo_truth: photo {q} of a stack of {stack.n_photos} and a "
                          f"truth of {n} photos: pass the stack fewphoto_scene returned with it")
    if pose == "true":
        cam = np.asarray(truth.camera_positions[q], np.float64)
        light = np.asarray(truth.light_positions[q], np.float64)
        axis = -cam if truth.light_axes is None else truth.light_axes[q]
    else:
        cam = np.asarray(stack.camera_positions[q], np.float64)
        light = np.asarray(stack.light_positions[q], np.float64)
        axis = -cam if stack.light_axes is None else stack.light_axes[q]
        if pose == "recorded_offset" and truth.flash_offset_camera is not None:
            light = cam + truth.flash_offset_camera @ _camera_frames(cam[None])[0]
    img = render_truth(truth, cam, light, 1.0, axis, truth.flash_profile)
    k = float(meta.get("vignetting", 4.0))
    if k:
        img = img * lens_vignetting(truth.world_points, cam, k).astype(F32)
    gains = truth.exposure_gains
    g = F32(truth.gain) * (F32(1.0) if gains is None else F32(gains[q]))
    img = (img * g).astype(F32)
    if shift == "photo":
        img = shift_image(img, meta["shifts_px"][q])
    elif shift == "expected":
        from scipy.ndimage import correlate

        kern = expected_shift_kernel(tuple(meta["misregistration_px"]))
        img = np.stack([correlate(img[..., c], kern.astype(F32), mode="nearest")
                        for c in range(3)], -1)
    return img


def under_observed_fraction(valid: ArrayLike, at_most: int = 1) -> float:
    """Share of pixels valid in at most ``at_most`` photos of a (Q, H, W) validity mask.

    Examples
    --------
    >>> v = np.zeros((3, 2, 2), bool); v[:, 0] = True; v[0, 1, 0] = True
    >>> under_observed_fraction(v)
    0.5
    """
    v = np.asarray(valid, bool)
    return float(np.mean(v.sum(axis=0) <= at_most))


def _camera_frames(cams: NDArray[np.float64]) -> NDArray[np.float64]:
    """(Q, 3, 3) rows right, up, forward of cameras looking at the origin (the sample's centre),
    right in the world's x-z plane (a phone held level)."""
    fwd = -cams / np.linalg.norm(cams, axis=1, keepdims=True)
    right = np.cross(fwd, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    up = np.cross(right, fwd)
    return np.stack([right, up, fwd], axis=1)


def _real_flaws(name: str, seed: int, n_photos: int, flash_offset_m: float | None,
                pose_error_m: tuple[float, float] | None, gain_jitter: float | None,
                flash_profile: float | None) -> tuple[float, tuple[float, float], float, float,
                                                      NDArray, NDArray, NDArray]:
    """Draw the ``realism="real"`` flaws from their own stream: offset distance, pose-error range,
    jitter, profile, the camera-frame offset (3,), pose errors (Q, 3) and gains (Q,)."""
    frng = np.random.default_rng([seed, 1 + ALL_SCENES.index(name)])
    off = (float(frng.uniform(*_REAL["flash_offset_m"])) if flash_offset_m is None
           else float(flash_offset_m))
    pe = _REAL["pose_error_m"] if pose_error_m is None else pose_error_m
    gj = float(_REAL["gain_jitter"] if gain_jitter is None else gain_jitter)
    k = float(_REAL["flash_profile"] if flash_profile is None else flash_profile)
    a = frng.uniform(0, 2 * np.pi)
    off_cam = off * np.array([np.cos(a), np.sin(a), 0.0])
    lo, hi = float(pe[0]), float(pe[1])
    mag = (np.exp(frng.uniform(np.log(lo), np.log(hi), n_photos)) if lo > 0
           else frng.uniform(lo, hi, n_photos))
    d = frng.standard_normal((n_photos, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    gains = np.exp(gj * frng.standard_normal(n_photos))
    return off, (lo, hi), gj, k, off_cam, mag[:, None] * d, gains


def fewphoto_scene(
    name: str,
    *,
    realism: str = "ideal",
    resolution: int = 256,
    size_m: float | None = None,
    n_photos: int = 9,
    heights_m: tuple[float, float] | None = None,
    clip_fraction: float | None = None,
    misregistration_px: tuple[float, float] = (0.5, 1.0),
    vignetting: float = 4.0,
    flash_offset_m: float | None = None,
    pose_error_m: tuple[float, float] | None = None,
    gain_jitter: float | None = None,
    flash_profile: float | None = None,
    black_level: float | None = None,
    noise: float = 0.01,
    seed: int = 0,
) -> tuple[AlignedStack, FewPhotoTruth]:
    r"""Simulate one realistic few-photo capture (module text) with its ground truth.

    Parameters
    ----------
    name : {"card", "lid", "tile", "grazing", "relief"}
    realism : {"ideal", "real"}
        ``"ideal"``: the stack records the true flash, poses and exposure; ``"real"``: unknown
        flash offset, recorded poses with errors, per-photo gain jitter and a flash profile
        (module text).  The flaw arguments below override either.
    resolution : int
        Pixels of the square rectified grid.
    size_m : float, optional
        Side of the sample (metres; default 0.08, the grazing scene 0.10).
    n_photos : int
        Photos, the camera at ``heights_m`` above the sample and off its centre by up to 70 % of
        its half size (the highlight wanders over the sample as with a hand-held phone).
    heights_m : (float, float), optional
        Camera heights (default 0.10-0.30 m, the grazing scene 0.09-0.11 m).
    clip_fraction : float, optional
        The exposure is set so that this fraction of all pixels clips (default 0.04, 2-6 % in
        real captures; the grazing scene 0.06).
    misregistration_px : (float, float)
        Range of the per-photo shift (pixels, random direction).
    vignetting : float
        Exponent k of the :math:`\cos^k` fall-off off the camera's optical axis (0: none).
    flash_offset_m : float, optional
        Flash-to-lens distance.  Ideal (default 8 mm): a fixed direction in the world's x-y
        plane, known (the stack's light positions carry it).  Real (default: drawn in 5-15 mm):
        a fixed direction in the camera frame, unknown (the stack records light = camera).
    pose_error_m : (float, float), optional
        Range of the magnitude (log-uniform when the lower end is > 0) of each photo's error
        in its recorded camera position (ideal: none; real: 2-15 mm).
    gain_jitter : float, optional
        Standard deviation of the log of a per-photo exposure factor (ideal: 0; real: 0.10).
    flash_profile : float, optional
        k of the flash's :math:`\cos^k` angular profile about the true camera's optical axis
        (ideal: 0, isotropic; real: 2).
    black_level : float, optional
        Linear level the camera's pipeline subtracts (and clamps at 0) before the gamma, as
        phone pipelines do: it crushes the shadows to codes near 0 (ideal: 0; real: 0.002).
    noise : float
        Relative photon noise at the white level (plus 1/4 code of read noise), before coding.
    seed : int

    Returns
    -------
    (AlignedStack, FewPhotoTruth)

    Examples
    --------
    >>> st, gt = fewphoto_scene("tile", resolution=24, seed=1)
    >>> st.n_photos, st.shape, 0.01 < gt.clipped_fraction < 0.08
    (9, (24, 24), True)
    >>> st, gt = fewphoto_scene("card", realism="real", resolution=16, seed=0)
    >>> bool(np.all(st.light_positions == st.camera_positions)), gt.flash_offset_known
    (True, False)
    """
    if resolution < 8 or n_photos < 2:
        raise UvbrdfError("fewphoto_scene: need resolution >= 8 and n_photos >= 2")
    if realism not in REALISMS:
        raise UvbrdfError(f"fewphoto_scene: realism must be one of {REALISMS}, got {realism!r}")
    if name not in ALL_SCENES:
        raise UvbrdfError(f"fewphoto_scene: name must be one of {ALL_SCENES}, got {name!r}")
    size0, heights0, clip0 = _GEOMETRY[name]
    size_m = size0 if size_m is None else size_m
    heights_m = heights0 if heights_m is None else heights_m
    clip_fraction = clip0 if clip_fraction is None else clip_fraction
    rng = np.random.default_rng(seed)
    px = size_m / resolution
    world = rectification_grid((size_m, size_m), px)[:resolution, :resolution]
    rho, f0, alpha, z, labels = _maps(name, resolution, px, rng)
    normals = _normals_from_height(z, px)
    truth = FewPhotoTruth(name, normals, rho.astype(F32), f0.astype(F32), alpha.astype(F32),
                          labels.astype(np.int8), world, 1.0, 0.0, realism)
    cams = np.column_stack([rng.uniform(-0.7, 0.7, (n_photos, 2)) * size_m / 2,
                            rng.uniform(*heights_m, n_photos)])
    ang = rng.uniform(0, 2 * np.pi)
    frames = _camera_frames(cams)
    if realism == "ideal":
        off = 0.008 if flash_offset_m is None else float(flash_offset_m)
        lights = cams + off * np.array([np.cos(ang), np.sin(ang), 0.0])
        pe = (0.0, 0.0) if pose_error_m is None else pose_error_m
        gj = 0.0 if gain_jitter is None else float(gain_jitter)
        k_flash = 0.0 if flash_profile is None else float(flash_profile)
        black_level = 0.0 if black_level is None else float(black_level)
        _, _, _, _, _, pose_err, gains = _real_flaws(name, seed, n_photos, 0.0, pe, gj, 0.0)
        if not pe[1]:
            pose_err = np.zeros_like(pose_err)
        if not gj:
            gains = np.ones(n_photos)
        off_cam, known = None, True
    else:
        off, pe, gj, k_flash, off_cam, pose_err, gains = _real_flaws(
            name, seed, n_photos, flash_offset_m, pose_error_m, gain_jitter, flash_profile)
        black_level = float(_REAL["black_level"]) if black_level is None else float(black_level)
        lights = cams + off_cam @ frames           # camera frame -> world, per photo
        known = False
    axes_true = frames[:, 2]
    if k_flash:
        lin = np.stack([render_truth(truth, c, ll, 1.0, a, k_flash)
                        for c, ll, a in zip(cams, lights, axes_true, strict=True)])
    else:
        lin = np.stack([render_truth(truth, c, ll) for c, ll in zip(cams, lights, strict=True)])
    if vignetting:
        for q, c in enumerate(cams):
            lin[q] *= lens_vignetting(world, c, vignetting).astype(F32)
    if gj:
        lin *= gains.astype(F32)[:, None, None, None]
    gain = float(1.0 / np.quantile(lin.max(axis=-1), 1.0 - clip_fraction))
    lin *= gain
    shifts = []
    for q in range(n_photos):
        r = rng.uniform(*misregistration_px)
        a = rng.uniform(0, 2 * np.pi)
        shifts.append([r * np.sin(a), r * np.cos(a)])
        lin[q] = shift_image(lin[q], shifts[-1])
    noisy = lin + rng.standard_normal(lin.shape).astype(F32) * np.float32(noise) * np.sqrt(
        np.clip(lin, 0, None))
    sensor = noisy + rng.standard_normal(lin.shape) / (4 * 255)
    if black_level:                       # the pipeline's black-level clamp crushes the toe
        sensor = (sensor - F32(black_level)) / F32(1 - black_level)
    code = np.round(linear_to_gamma22(sensor) * 255.0)
    inten = gamma22_to_linear(code / 255.0)
    clipped = np.any(code >= 255, axis=-1)
    valid = valid_mask(inten, saturated=clipped)
    truth.gain, truth.clipped_fraction = gain, float(clipped.mean())
    rec_cams = cams + pose_err
    rec_lights = rec_cams + (lights - cams) if known else rec_cams.copy()
    truth.camera_positions, truth.light_positions = cams, lights
    truth.light_axes, truth.flash_offset_camera = axes_true, off_cam
    truth.flash_offset_known, truth.pose_errors = known, pose_err
    truth.exposure_gains, truth.flash_profile = gains, k_flash
    truth.under_observed_fraction = under_observed_fraction(valid)
    meta: dict[str, Any] = {
        "source": "uvbrdf.capture.fewphoto_scenes.fewphoto_scene", "scene": name, "seed": seed,
        "kind": "rectified", "encoding": "gamma2.2", "light_intensity_known": False,
        "clipped_fraction": truth.clipped_fraction, "shifts_px": shifts,
        "misregistration_px": [float(x) for x in misregistration_px],
        "vignetting": vignetting, "units": "metres, linear RGB",
    }
    if realism != "ideal" or pe[1] or gj or k_flash or black_level:
        meta.update({"realism": realism, "flash_offset_known": known,
                     "under_observed_fraction": truth.under_observed_fraction})
    axes = -rec_cams / np.linalg.norm(rec_cams, axis=1, keepdims=True)   # as align_rectified
    return AlignedStack(inten, valid, world, rec_cams, rec_lights, np.ones((n_photos, 3)), px,
                        axes, 0.0, meta), truth


def write_fewphoto_capture(folder: str | Path, scene: str = "card", resolution: int = 24,
                           seed: int = 0) -> Path:
    """Write :func:`fewphoto_scene` as a rectified capture folder (gamma-2.2 PNG photos,
    camera and flash positions in ``capture.json``), the input ``uvbrdf run`` takes.

    Examples
    --------
    >>> import tempfile
    >>> cap = write_fewphoto_capture(Path(tempfile.mkdtemp()) / "cap", resolution=8)
    >>> len(list((cap / "photos").iterdir()))
    9
    """
    st, _ = fewphoto_scene(scene, resolution=resolution, seed=seed)
    size = st.pixel_size * resolution
    return write_capture(folder, list(np.clip(st.intensities, 0, 1)), kind="rectified",
                         encoding="gamma2.2", plane=(size, size),
                         camera_positions=st.camera_positions,
                         light_positions=st.light_positions)
