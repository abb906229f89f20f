r"""Realistic few-photo captures: simulated hand-held flash captures like the public real ones.

Real rectified hand-held captures of near-planar samples (e.g. the MaterialGAN data, Guo et al.
2020, imported with :mod:`uvbrdf.capture.materialgan`) differ from the paper's 100-photo setting
(Hui et al. 2017, Sec. 4) in everything that makes a per-pixel fit overfit: **9 photos** from
10-30 cm, **8-bit gamma-2.2** values with **2-6 % of the pixels clipped** in the highlights, an
unknown flash power, **0.5-1 px misregistration**, lens **vignetting**, and materials that are in
no dictionary.  :func:`fewphoto_scene` simulates three such samples with ground truth:

* ``"card"`` -- a printed card: a textured diffuse print on paper (GGX, alpha 0.42) with
  metallic-ink glyphs (coloured conductor-like Fresnel, alpha 0.11) and a gentle bend;
* ``"lid"`` -- an embossed plastic lid: one coloured plastic (alpha 0.07, F0 0.045) with raised
  discs and ridges (normals tilted up to ~25 degrees at their flanks);
* ``"tile"`` -- a glossy mosaic tile: squares of glazed colours (alpha 0.035) in a recessed,
  rough, grey grout with bevelled edges.

The reflectance is the GGX microfacet model with Schlick's Fresnel and a Lambertian floor
(Walter et al. 2007; :class:`uvbrdf.brdf.models.GGX`) per pixel, with parameters chosen away from
the synthetic library's materials (its lobes are jittered presets; these are not among them).  The
image formation is the stack's (:mod:`uvbrdf.capture.stack`) times a vignetting
:math:`\cos^4` of the angle off the camera's axis, then a per-photo sub-pixel shift, photon and
read noise, the 2.2 gamma, 8-bit quantisation and clipping; the returned
:class:`uvbrdf.capture.stack.AlignedStack` holds the decoded linear values, clipped pixels marked
invalid (their values kept: they are lower bounds), no light intensity (unknown flash scale).

Ground truth: normals, the per-pixel GGX parameters and :func:`render_truth` for novel lights.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.models import GGX
from uvbrdf.capture.align import rectification_grid
from uvbrdf.capture.capture_io import gamma22_to_linear, linear_to_gamma22
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.errors import UvbrdfError

__all__ = ["SCENES", "FewPhotoTruth", "fewphoto_scene", "render_truth", "novel_lights"]

SCENES = ("card", "lid", "tile")
F32 = np.float32


@dataclass
class FewPhotoTruth:
    """Ground truth of a simulated few-photo capture.

    ``normals`` (H, W, 3); GGX maps ``rho_d`` (H, W, 3), ``f0`` (H, W, 3), ``alpha`` (H, W);
    ``labels`` (H, W) int (0 = base material, 1 = ink / relief / grout); ``world_points``
    (H, W, 3); ``gain`` the linear exposure scale the photos were taken with (unknown to a fit);
    ``clipped_fraction``.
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
    else:
        raise UvbrdfError(f"fewphoto_scene: name must be one of {SCENES}, got {name!r}")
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
                 light_intensity: ArrayLike = 1.0) -> NDArray[np.float32]:
    r"""Linear image (H, W, 3) of the true sample for one camera and point light:
    :math:`E f_r(\mathbf n, \mathbf l, \mathbf v) (\mathbf n\cdot\mathbf l) / r^2`, no vignetting,
    no clipping (the reference for novel-light errors).

    Examples
    --------
    >>> st, gt = fewphoto_scene("lid", resolution=16, seed=0)
    >>> render_truth(gt, [0, 0, .2], [0, 0, .2]).shape
    (16, 16, 3)
    """
    p = truth.world_points.astype(np.float64)
    lv = np.asarray(light_position, float) - p
    vv = np.asarray(camera_position, float) - p
    r = np.linalg.norm(lv, axis=-1)
    ld, vd = lv / r[..., None], vv / np.linalg.norm(vv, axis=-1, keepdims=True)
    n = truth.normals.astype(np.float64)
    model = GGX(rho_d=truth.rho_d.astype(np.float64), F0=truth.f0.astype(np.float64),
                alpha=np.repeat(truth.alpha.astype(np.float64)[..., None], 3, -1))
    f = model.eval_nlv(n, ld, vd)
    cos_i = np.clip(np.sum(n * ld, -1), 0, None)
    e = np.broadcast_to(np.asarray(light_intensity, float), (3,))
    return (e * f * (cos_i / r**2)[..., None]).astype(F32)


def fewphoto_scene(
    name: str,
    *,
    resolution: int = 256,
    size_m: float = 0.08,
    n_photos: int = 9,
    heights_m: tuple[float, float] = (0.10, 0.30),
    clip_fraction: float = 0.04,
    misregistration_px: tuple[float, float] = (0.5, 1.0),
    vignetting: float = 4.0,
    flash_offset_m: float = 0.008,
    noise: float = 0.01,
    seed: int = 0,
) -> tuple[AlignedStack, FewPhotoTruth]:
    """Simulate one realistic few-photo capture (module text) with its ground truth.

    Parameters
    ----------
    name : {"card", "lid", "tile"}
    resolution : int
        Pixels of the square rectified grid.
    size_m : float
        Side of the sample (metres).
    n_photos : int
        Photos, the camera at ``heights_m`` above the sample and off its centre by up to 70 % of
        its half size (the highlight wanders over the sample as with a hand-held phone).
    clip_fraction : float
        The exposure is set so that this fraction of all pixels clips (2-6 % in real captures).
    misregistration_px : (float, float)
        Range of the per-photo shift (pixels, random direction).
    vignetting : float
        Exponent k of the :math:`\\cos^k` fall-off off the camera's optical axis (0: none).
    flash_offset_m : float
        Flash-to-lens distance (known, the light position carries it).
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
    """
    from scipy.ndimage import shift as nd_shift

    if resolution < 8 or n_photos < 2:
        raise UvbrdfError("fewphoto_scene: need resolution >= 8 and n_photos >= 2")
    rng = np.random.default_rng(seed)
    px = size_m / resolution
    world = rectification_grid((size_m, size_m), px)[:resolution, :resolution]
    rho, f0, alpha, z, labels = _maps(name, resolution, px, rng)
    normals = _normals_from_height(z, px)
    truth = FewPhotoTruth(name, normals, rho.astype(F32), f0.astype(F32), alpha.astype(F32),
                          labels.astype(np.int8), world, 1.0, 0.0)
    cams = np.column_stack([rng.uniform(-0.7, 0.7, (n_photos, 2)) * size_m / 2,
                            rng.uniform(*heights_m, n_photos)])
    ang = rng.uniform(0, 2 * np.pi)
    lights = cams + flash_offset_m * np.array([np.cos(ang), np.sin(ang), 0.0])
    lin = np.stack([render_truth(truth, c, ll) for c, ll in zip(cams, lights, strict=True)])
    if vignetting:
        for q, c in enumerate(cams):
            ray = world.astype(np.float64) - c
            ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
            axis = -c / np.linalg.norm(c)
            lin[q] *= (np.clip(ray @ axis, 0, 1) ** vignetting)[..., None].astype(F32)
    gain = float(1.0 / np.quantile(lin.max(axis=-1), 1.0 - clip_fraction))
    lin *= gain
    shifts = []
    for q in range(n_photos):
        r = rng.uniform(*misregistration_px)
        a = rng.uniform(0, 2 * np.pi)
        shifts.append([r * np.sin(a), r * np.cos(a)])
        for ch in range(3):
            lin[q, ..., ch] = nd_shift(lin[q, ..., ch], shifts[-1], order=1, mode="nearest")
    noisy = lin + rng.standard_normal(lin.shape).astype(F32) * np.float32(noise) * np.sqrt(
        np.clip(lin, 0, None))
    code = np.round(linear_to_gamma22(noisy + rng.standard_normal(lin.shape) / (4 * 255))
                    * 255.0)
    inten = gamma22_to_linear(code / 255.0)
    clipped = np.any(code >= 255, axis=-1)
    valid = ~clipped & (inten.mean(-1) >= 5e-4)
    truth.gain, truth.clipped_fraction = gain, float(clipped.mean())
    meta: dict[str, Any] = {
        "source": "uvbrdf.capture.fewphoto_scenes.fewphoto_scene", "scene": name, "seed": seed,
        "kind": "rectified", "encoding": "gamma2.2", "light_intensity_known": False,
        "clipped_fraction": truth.clipped_fraction, "shifts_px": shifts,
        "vignetting": vignetting, "units": "metres, linear RGB",
    }
    axes = -cams / np.linalg.norm(cams, axis=1, keepdims=True)   # as align_rectified
    return AlignedStack(inten, valid, world, cams, lights, np.ones((n_photos, 3)), px,
                        axes, 0.0, meta), truth
