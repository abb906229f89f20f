r"""A physically based simulator of hand-held flash captures, with ground truth.

Hui et al. (ICCV 2017), Sec. 4: "a nearly-collocated camera and light source ... We acquire Q
(typically, about 100) images at different viewpoints of a target ... the four checker board
patterns attached to the corners of the target [give] the homography".  This module renders
such captures of a synthetic :class:`uvbrdf.capture.scene.Scene` made of library materials, in two
forms:

* :func:`simulate_rectified_stack` -- directly on the sample grid, as an
  :class:`~uvbrdf.capture.stack.AlignedStack` (what perfect alignment would give), for
  reconstruction
  experiments without the camera;
* :func:`simulate_capture` -- real camera photos of the printed target
(:mod:`uvbrdf.capture.target`)
  with the sample in its window, written as a capture directory (:mod:`uvbrdf.capture.capture_io`)
  that
  :mod:`uvbrdf.capture.align` turns into a stack.

Image formation (shared with the reconstruction through :mod:`uvbrdf.capture.shading`)
-----------------------------------------------------------------------------
Photo :math:`q` has camera centre :math:`\mathbf C_q`, rotation :math:`R_q` (world to camera,
OpenCV frame: x right, y down, z forward) and a flash at :math:`\mathbf L_q = \mathbf C_q +
R_q^\top \mathbf o` (``flash_offset_m`` :math:`\mathbf o` in the camera frame, default 1 cm to
the right of the lens) whose axis is the optical axis.  A surface point :math:`\mathbf x` with
normal :math:`\mathbf n` records

.. math::
    I = \frac{E_q \cos^k\alpha}{\lVert\mathbf L_q - \mathbf x\rVert^2}\;
        \rho(\theta_h, \theta_d, \phi_d)\; \max(\mathbf n\cdot\mathbf l, 0)

(inverse-square law, cosine term, :math:`\cos^k` angular falloff of the flash about its axis),
with :math:`\rho = \sum_m c_m \rho_m` for the sample and :math:`\rho = a/\pi` (Lambertian paper
and ink, :func:`uvbrdf.capture.target.albedo_at`) for the target.  Intensities are in units of the
sensor's full scale (1.0 = saturation).  :math:`E_q = P\,t_q\,\mathrm{ISO}_q/100` (flash power
:data:`FLASH_POWER` times exposure time and gain) is chosen per photo by an *auto-exposure* that
puts white paper at the look-at point at ``exposure_level`` of full scale, with a log-normal error
(``exposure_jitter``); the exact :math:`E_q` is recorded.

Sensor: shot noise with variance ``noise**2 * I`` (Gaussian approximation of Poisson statistics
of ``1 / noise**2`` electrons at full scale, i.e. ``noise`` is the relative noise of a
full-scale pixel), read noise of ``read_noise_e`` electrons, clipping at full scale; saturated
pixels (any channel) are invalid in the stack.  Photos are written as 16-bit linear PNG (white
level 65535) or 8-bit sRGB.

Poses: hand-held, 15-40 cm from the look-at point (near the sample centre, jittered by 1.5 cm),
from directions uniform over a cap of ``max_polar_deg`` about the zenith, looking at that point,
the image's long side roughly along the target's long side (roll 90 degrees +- 15).  For camera
captures, poses that do not see every board (with a one-square quiet zone) and the window are
redrawn: with the default A4 target and the 60-degree phone camera that leaves 20-40 cm.

Geometry and what is simplified
-------------------------------
* The sample's true surface is :math:`z = h(x, y)`; the stack's ``world_points`` lie on
  :math:`z = 0`, as homography alignment gives.  :func:`simulate_rectified_stack` renders each
  stack pixel at its *true* point :math:`(x, y, h(x, y))` with the true normal.  The stack's
  geometry (computed from :math:`z = 0`) is then slightly off: for relief :math:`h` at distance
  :math:`r` the light/view directions differ by about :math:`h\sin\theta/r` (0.1 degree for
  1 mm at 30 cm) and :math:`r^2` by a factor :math:`1 - 2h\cos\theta/r` (0.7 % for 1 mm) --
  the same small error a real capture of a near-planar sample has.  With ``parallax=True`` the
  stack instead holds what homography alignment of camera photos gives: pixel :math:`(x, y, 0)`
  shows the surface point where the camera ray through it meets the height field (a shift of
  about :math:`h\tan\theta_v`).
* Camera photos (:class:`CameraRenderer`): every sub-pixel ray is intersected with the plane
  :math:`z = 0`; over the sample it is then intersected with the height field by fixed-point
  iteration (``heightfield_iterations``; the first intersection along the ray is not searched
  for, so relief steep enough to occlude itself is not modelled).  The sample's radiance towards
  the camera is rendered per photo on the sample grid (true points and normals) and read
  bilinearly at the hit points; the target's printed reflectance is evaluated exactly
  (:func:`~uvbrdf.capture.target.albedo_at`) at every sub-pixel hit and multiplied by the flash
  geometry
  at the pixel centre (second-order accurate over a pixel's footprint).  ``supersample`` x
  ``supersample`` stratified, jittered rays per pixel (the same jitter in every photo)
  box-filter the result: no aliasing at board edges.  No cast shadows, inter-reflections,
  ambient light or vignetting; the sample does not shadow the paper.
* Reads of the sample's per-photo radiance and height use OpenCV's bilinear :func:`cv2.remap`
  (weights quantised to 1/32 texel).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.capture_io import CameraModel, write_capture, write_photo
from uvbrdf.capture.scene import Scene, make_scene
from uvbrdf.capture.shading import INTERPOLATIONS, render_points
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.capture.target import TargetLayout, albedo_at, default_layout
from uvbrdf.common.npzio import load_npz, save_npz
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.core import Dictionary

__all__ = [
    "FLASH_POWER",
    "PHONE_DISTORTION",
    "Poses",
    "GroundTruth",
    "CameraRenderer",
    "phone_camera",
    "look_at",
    "sample_poses",
    "project_points",
    "flash_exposure",
    "add_sensor_noise",
    "flash_lights",
    "novel_lighting",
    "simulate_rectified_stack",
    "simulate_capture",
    "parse_size",
]

GT_FORMAT = "uvbrdf-ground-truth/1"
F32 = np.float32

#: Flash power P: sensor full scale x m^2 per second of exposure at ISO 100.
FLASH_POWER = 5.0

#: A mild barrel distortion typical of a phone's main camera (OpenCV k1, k2, p1, p2, k3).
PHONE_DISTORTION = (0.08, -0.15, 0.0, 0.0, 0.05)

#: Exposure times a phone's auto-exposure may use before raising the ISO.
_MAX_EXPOSURE_S = 1 / 30


# --------------------------------------------------------------------------------------------
# camera and poses
# --------------------------------------------------------------------------------------------
def phone_camera(width: int = 640, height: int = 480, focal_mm: float = 4.2,
                 sensor_width_mm: float = 4.8,
                 dist: Sequence[float] | None = None) -> CameraModel:
    """Pinhole intrinsics of a phone camera (default: 4.2 mm lens on a 1/3" 4.8 x 3.6 mm sensor).

    ``fx = fy = focal_mm * width / sensor_width_mm`` (560 px at 640 x 480, 1764 px at the
    iPhone 6s's 2016 x 1512), principal point at the image centre (OpenCV convention: pixel
    centres at integer coordinates), horizontal field of view 59.5 degrees.

    Examples
    --------
    >>> cam = phone_camera()
    >>> cam.K[0, 0], cam.K[0, 2], cam.K[1, 2], cam.dist.tolist()
    (np.float64(560.0), np.float64(319.5), np.float64(239.5), [0.0, 0.0, 0.0, 0.0, 0.0])
    """
    if int(width) != width or int(height) != height or width < 8 or height < 8:
        raise UvbrdfError(f"camera size must be integers >= 8, got {width} x {height}")
    if not (focal_mm > 0 and sensor_width_mm > 0):
        raise UvbrdfError("focal_mm and sensor_width_mm must be positive")
    f = focal_mm * width / sensor_width_mm
    K = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    d = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64).ravel()
    return CameraModel(K, d, int(width), int(height))


def parse_size(text: str) -> tuple[int, int]:
    """Parse ``"WIDTHxHEIGHT"`` (e.g. ``"640x480"``) into integers.

    Examples
    --------
    >>> parse_size("2016x1512")
    (2016, 1512)
    """
    try:
        w, h = (int(v) for v in str(text).lower().split("x"))
    except ValueError:
        raise UvbrdfError(f"--size: expected WIDTHxHEIGHT such as 640x480, got {text!r}") from None
    if w < 8 or h < 8:
        raise UvbrdfError(f"--size: width and height must be >= 8, got {text!r}")
    return w, h


def look_at(camera_position: ArrayLike, target: ArrayLike, roll: float = 0.0) -> NDArray:
    """World-to-camera rotation (OpenCV frame) of a camera at ``camera_position`` looking at
    ``target``, with the image's down direction towards world -y before ``roll`` (radians,
    about the optical axis, positive turning the image's x axis towards its y axis).

    Examples
    --------
    >>> R = look_at([0, 0, 1.0], [0, 0, 0])
    >>> R.round(12).tolist() == [[1, 0, 0], [0, -1, 0], [0, 0, -1]]
    True
    """
    c = np.asarray(camera_position, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - c
    nz = np.linalg.norm(z)
    if not nz > 0:
        raise UvbrdfError("look_at: camera position equals the target")
    z = z / nz
    down = np.array([0.0, -1.0, 0.0])
    y = down - np.dot(down, z) * z
    if np.linalg.norm(y) < 1e-9:
        y = np.array([1.0, 0.0, 0.0]) - z[0] * z
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    cr, sr = np.cos(roll), np.sin(roll)
    x, y = cr * x + sr * y, -sr * x + cr * y
    return np.stack([x, y, z])


@dataclass
class Poses:
    """Camera poses: ``rotations`` (Q, 3, 3) world to camera, ``translations`` (Q, 3) with
    :math:`\\mathbf x_c = R\\mathbf x + \\mathbf t`, ``centres`` (Q, 3) :math:`= -R^\\top t`,
    and the look-at points (Q, 3)."""

    rotations: NDArray[np.float64]
    translations: NDArray[np.float64]
    centres: NDArray[np.float64]
    look_points: NDArray[np.float64]

    def __len__(self) -> int:
        return int(len(self.centres))

    @property
    def optical_axes(self) -> NDArray[np.float64]:
        """(Q, 3) unit optical axes in the world frame (third rows of the rotations)."""
        return self.rotations[:, 2, :].copy()


def project_points(camera: CameraModel, R: ArrayLike, t: ArrayLike,
                   points: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pixel coordinates (N, 2) (with the camera's distortion) and depths (N,) of world points.

    Examples
    --------
    >>> cam = phone_camera()
    >>> R = look_at([0, 0, 0.3], [0, 0, 0]); t = -R @ [0, 0, 0.3]
    >>> uv, z = project_points(cam, R, t, [[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]])
    >>> uv.round(6).tolist(), z.round(6).tolist()
    ([[319.5, 239.5], [338.166667, 239.5]], [0.3, 0.3])
    """
    import cv2

    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64).ravel()
    depth = p @ R[2] + t[2]
    if not np.any(camera.dist):
        pc = p @ R.T + t
        with np.errstate(divide="ignore", invalid="ignore"):
            u = camera.K[0, 0] * pc[:, 0] / pc[:, 2] + camera.K[0, 2]
            v = camera.K[1, 1] * pc[:, 1] / pc[:, 2] + camera.K[1, 2]
        return np.stack([u, v], -1), depth
    rvec, _ = cv2.Rodrigues(R)
    uv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), rvec, t, camera.K, camera.dist)
    return uv.reshape(-1, 2), depth


def _in_view(camera: CameraModel, R: NDArray, t: NDArray, points: NDArray,
             margin: float) -> bool:
    uv, z = project_points(camera, R, t, points)
    ok = (z > 0.02) & (uv[:, 0] >= margin) & (uv[:, 0] <= camera.width - 1 - margin)
    ok &= (uv[:, 1] >= margin) & (uv[:, 1] <= camera.height - 1 - margin)
    return bool(np.all(ok))


def sample_poses(
    n: int,
    rng: np.random.Generator,
    camera: CameraModel,
    distance_range: tuple[float, float] = (0.15, 0.40),
    max_polar_deg: float = 35.0,
    look_jitter_m: float = 0.015,
    roll_deg: float = 90.0,
    roll_jitter_deg: float = 15.0,
    visible_points: ArrayLike | None = None,
    margin_px: float = 4.0,
    max_tries: int = 5000,
) -> Poses:
    """Hand-held camera poses looking at the sample (see the module docstring).

    Each pose: a look-at point uniform in a square of half-side ``look_jitter_m`` about the
    origin, a distance uniform in ``distance_range``, a direction uniform over the spherical cap
    of half-angle ``max_polar_deg`` about +z, and a roll of ``roll_deg`` +- ``roll_jitter_deg``.
    If ``visible_points`` (N, 3) are given, candidates that do not see all of them at least
    ``margin_px`` inside the image are redrawn (an error after ``max_tries`` in a row).

    Examples
    --------
    >>> p = sample_poses(3, np.random.default_rng(0), phone_camera())
    >>> d = np.linalg.norm(p.centres - p.look_points, axis=1)
    >>> bool(np.all((d >= 0.15) & (d <= 0.40))), bool(np.all(p.centres[:, 2] > 0))
    (True, True)
    """
    if int(n) != n or n < 1:
        raise UvbrdfError(f"n_photos must be an integer >= 1, got {n!r}")
    d0, d1 = (float(v) for v in distance_range)
    if not 0 < d0 <= d1:
        raise UvbrdfError(f"distance_range must satisfy 0 < near <= far, got {distance_range}")
    if not 0 <= max_polar_deg < 80:
        raise UvbrdfError(f"max_polar_deg must be in [0, 80), got {max_polar_deg}")
    vis = None if visible_points is None else np.asarray(visible_points, float).reshape(-1, 3)
    cos_max = np.cos(np.radians(max_polar_deg))
    Rs, ts, cs, looks = [], [], [], []
    for _ in range(int(n)):
        for _try in range(max_tries):
            look = np.array([rng.uniform(-look_jitter_m, look_jitter_m),
                             rng.uniform(-look_jitter_m, look_jitter_m), 0.0])
            dist = rng.uniform(d0, d1)
            polar = np.arccos(rng.uniform(cos_max, 1.0))
            az = rng.uniform(0, 2 * np.pi)
            roll = np.radians(roll_deg + rng.uniform(-roll_jitter_deg, roll_jitter_deg))
            c = look + dist * np.array([np.sin(polar) * np.cos(az), np.sin(polar) * np.sin(az),
                                        np.cos(polar)])
            R = look_at(c, look, roll)
            t = -R @ c
            if vis is None or _in_view(camera, R, t, vis, margin_px):
                break
        else:
            raise UvbrdfError(
                f"sample_poses: no pose in {max_tries} tries sees the whole target from "
                f"{d0 * 100:.0f}-{d1 * 100:.0f} cm with a {camera.width}x{camera.height} camera; "
                "increase the distance range or use a smaller target"
            )
        Rs.append(R)
        ts.append(t)
        cs.append(c)
        looks.append(look)
    return Poses(np.array(Rs), np.array(ts), np.array(cs), np.array(looks))


def flash_lights(poses: Poses, flash_offset_m: ArrayLike) -> tuple[NDArray, NDArray]:
    """Flash positions :math:`\\mathbf C + R^\\top\\mathbf o` and axes (the optical axes), each
    (Q, 3), for a flash offset ``o`` in the camera frame.

    Examples
    --------
    >>> p = sample_poses(2, np.random.default_rng(1), phone_camera())
    >>> L, a = flash_lights(p, [0.01, 0, 0])
    >>> np.linalg.norm(L - p.centres, axis=1).round(9).tolist()
    [0.01, 0.01]
    """
    o = _offset3(flash_offset_m)
    L = poses.centres + np.einsum("qji,j->qi", poses.rotations, o)
    return L, poses.optical_axes


def _offset3(flash_offset_m: ArrayLike) -> NDArray[np.float64]:
    o = np.asarray(flash_offset_m, dtype=np.float64).ravel()
    if o.size == 1:
        o = np.array([o[0], 0.0, 0.0])
    if o.size != 3 or not np.all(np.isfinite(o)):
        raise UvbrdfError(f"flash_offset_m must be a number or 3 numbers (metres), got "
                          f"{flash_offset_m!r}")
    return o


def flash_exposure(
    light_positions: ArrayLike,
    light_axes: ArrayLike,
    look_points: ArrayLike,
    falloff_exponent: float,
    rng: np.random.Generator | None,
    level: float = 0.25,
    jitter: float = 0.1,
    white_albedo: float = 0.85,
    flash_color: ArrayLike = (1.0, 1.0, 1.0),
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    r"""The simulated camera's auto-exposure for flash photos: :math:`E_q` (Q, 3), exposure
    times (s) and ISO values.  (Exposure for *displaying* a linear image is
    :func:`uvbrdf.common.colour.percentile_exposure`.)

    The gain puts a white Lambertian point (``white_albedo``) at the look-at point at ``level``
    of full scale, :math:`g = \ell\,\pi r^2 / (a \cos^k\alpha\cos\theta)`, times a log-normal
    error :math:`e^{\sigma z}` (``jitter`` :math:`=\sigma`); then
    :math:`t = g / P` at ISO 100 up to 1/30 s, the ISO rising beyond, and
    :math:`E_q = P\,t\,\mathrm{ISO}/100 \cdot` ``flash_color`` exactly.

    Examples
    --------
    >>> E, t, iso = flash_exposure([[0, 0, 0.3]], [[0, 0, -1]], [[0, 0, 0]], 2.0, None)
    >>> round(float(E[0, 0]), 6), round(float(E[0, 0]) * 0.85 / np.pi / 0.09, 6), iso.tolist()
    (0.08316, 0.25, [100.0])
    """
    L = np.atleast_2d(np.asarray(light_positions, dtype=np.float64))
    A = np.atleast_2d(np.asarray(light_axes, dtype=np.float64))
    P = np.atleast_2d(np.asarray(look_points, dtype=np.float64))
    lv = L - P
    r = np.linalg.norm(lv, axis=1)
    cos_t = np.clip(lv[:, 2] / r, 1e-3, 1.0)
    cos_a = np.clip(np.sum(-lv / r[:, None] * A, axis=1), 1e-3, 1.0)
    g = level * np.pi * r**2 / (white_albedo * cos_a**falloff_exponent * cos_t)
    if rng is not None and jitter > 0:
        g = g * np.exp(jitter * rng.standard_normal(len(g)))
    t = g / FLASH_POWER
    iso = np.where(t > _MAX_EXPOSURE_S, 100.0 * t / _MAX_EXPOSURE_S, 100.0)
    t = np.minimum(t, _MAX_EXPOSURE_S)
    gain = FLASH_POWER * t * iso / 100.0
    E = gain[:, None] * np.asarray(flash_color, dtype=np.float64).reshape(1, 3)
    return E, t, iso


def add_sensor_noise(
    image: ArrayLike,
    noise: float,
    rng: np.random.Generator,
    read_noise_e: float = 3.0,
    saturation: float = 1.0,
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    r"""Shot + read noise and clipping of a linear image (full scale 1.0).

    With :math:`N_{fs} = 1/\texttt{noise}^2` electrons at full scale, a pixel of value
    :math:`I` gets :math:`I + \texttt{noise}\sqrt{I}\,z_1 + \texttt{read\_noise\_e}\,
    \texttt{noise}^2 z_2` (:math:`z_i` standard normal: the Gaussian limit of the Poisson
    count, accurate above about 20 electrons), then is clipped to :math:`[0, s]`
    (``saturation``).  ``noise = 0`` gives a noise-free, clipped image.

    Returns
    -------
    noisy : float32, same shape
    saturated : bool, shape without a trailing 3-channel axis if present
        True where any channel reached ``saturation``.

    Examples
    --------
    >>> img = np.full((200, 200), 0.25, np.float32)
    >>> out, sat = add_sensor_noise(img, 0.01, np.random.default_rng(0), read_noise_e=0)
    >>> round(float(out.var() / (0.01**2 * 0.25)), 1), bool(sat.any())
    (1.0, False)
    """
    if not noise >= 0:
        raise UvbrdfError(f"noise must be >= 0, got {noise}")
    if not read_noise_e >= 0:
        raise UvbrdfError(f"read_noise_e must be >= 0, got {read_noise_e}")
    if not saturation > 0:
        raise UvbrdfError(f"saturation must be > 0, got {saturation}")
    img = np.asarray(image, dtype=F32)
    if noise > 0:
        z = rng.standard_normal(img.shape, dtype=F32)
        out = img + F32(noise) * np.sqrt(np.maximum(img, 0)) * z
        if read_noise_e > 0:
            out += F32(read_noise_e * noise**2) * rng.standard_normal(img.shape, dtype=F32)
    else:
        out = img.copy()
    np.clip(out, 0.0, saturation, out=out)
    sat = out >= F32(saturation)
    if sat.ndim >= 1 and sat.shape[-1] == 3:
        sat = sat.any(axis=-1)
    return out.astype(F32, copy=False), sat


def novel_lighting(n: int, camera_height: float = 0.30, light_radius: float = 0.10,
                   level: float = 0.25, white_albedo: float = 0.85) -> dict[str, NDArray]:
    """Held-out lighting (like the paper's Fig. 5e): a fixed camera above the sample centre and
    an isotropic point light moved away from the lens.

    Light ``i`` sits at height ``camera_height`` and horizontal distance ``light_radius`` (x 1.5
    for odd ``i``) at azimuth :math:`45^\\circ + 360^\\circ i/n`; its intensity puts white paper
    below the camera at ``level``.  Returns ``camera_positions``, ``light_positions``,
    ``light_intensities`` (each (n, 3)).

    Examples
    --------
    >>> nl = novel_lighting(2)
    >>> nl["camera_positions"].tolist(), nl["light_positions"].shape
    ([[0.0, 0.0, 0.3], [0.0, 0.0, 0.3]], (2, 3))
    """
    i = np.arange(int(n))
    az = np.radians(45.0) + 2 * np.pi * i / max(1, n)
    rad = light_radius * np.where(i % 2 == 1, 1.5, 1.0)
    L = np.stack([rad * np.cos(az), rad * np.sin(az), np.full(n, camera_height)], -1)
    C = np.tile([0.0, 0.0, camera_height], (n, 1))
    r2 = np.sum(L**2, axis=1)
    cos_t = camera_height / np.sqrt(r2)
    e = level * np.pi * r2 / (white_albedo * cos_t)
    return {"camera_positions": C, "light_positions": L,
            "light_intensities": np.repeat(e[:, None], 3, axis=1)}


# --------------------------------------------------------------------------------------------
# ground truth
# --------------------------------------------------------------------------------------------
@dataclass
class GroundTruth:
    """Everything the simulator knows: the sample, the poses, the camera, the flash and
    held-out renderings under novel lighting.

    The sample's arrays are those of :attr:`scene` (:class:`uvbrdf.capture.scene.Scene`) and are
    also
    exposed directly: :attr:`normals` (H, W, 3), :attr:`height` (H, W) metres, :attr:`labels`,
    :attr:`abundances` (H, W, M), :attr:`material_names`.

    Attributes
    ----------
    scene : Scene
    rotations, translations, camera_positions : (Q, 3, 3), (Q, 3), (Q, 3)
        World-to-camera poses (OpenCV frame) and camera centres.
    light_positions, light_axes, light_intensities : (Q, 3)
    exposures_s, isos : (Q,)
    K : (3, 3), dist : (n,), image_size : (width, height)
        Intrinsics of the simulated camera.
    flash_offset : (3,)
        Flash position in the camera frame (metres).
    falloff_exponent : float
    novel_images : (N, H, W, 3) float32
        Noise-free, unclipped renderings of the sample grid (true points) for
        ``novel_camera_positions`` / ``novel_light_positions`` / ``novel_light_intensities``
        (isotropic point lights, no angular falloff).
    meta : dict
        Simulator parameters (seed, noise, ...).
    """

    scene: Scene
    rotations: NDArray[np.float64]
    translations: NDArray[np.float64]
    camera_positions: NDArray[np.float64]
    light_positions: NDArray[np.float64]
    light_axes: NDArray[np.float64]
    light_intensities: NDArray[np.float64]
    exposures_s: NDArray[np.float64]
    isos: NDArray[np.float64]
    K: NDArray[np.float64]
    dist: NDArray[np.float64]
    image_size: tuple[int, int]
    flash_offset: NDArray[np.float64]
    falloff_exponent: float
    novel_images: NDArray[np.float32]
    novel_camera_positions: NDArray[np.float64]
    novel_light_positions: NDArray[np.float64]
    novel_light_intensities: NDArray[np.float64]
    meta: dict[str, Any] = field(default_factory=dict)

    # -- the sample ----------------------------------------------------------------------------
    @property
    def normals(self) -> NDArray[np.float32]:
        return self.scene.normals

    @property
    def height(self) -> NDArray[np.float32]:
        return self.scene.height

    @property
    def labels(self) -> NDArray[np.int16]:
        return self.scene.labels

    @property
    def abundances(self) -> NDArray[np.float32]:
        return self.scene.abundances

    @property
    def material_names(self) -> tuple[str, ...]:
        return self.scene.material_names

    @property
    def pixel_size(self) -> float:
        return self.scene.pixel_size

    @property
    def n_photos(self) -> int:
        return int(len(self.camera_positions))

    # -- I/O -----------------------------------------------------------------------------------
    _ARRAYS = ("rotations", "translations", "camera_positions", "light_positions", "light_axes",
               "light_intensities", "exposures_s", "isos", "K", "dist", "flash_offset",
               "novel_images", "novel_camera_positions", "novel_light_positions",
               "novel_light_intensities")

    def save(self, path: str | Path) -> Path:
        """Write ``gt.npz`` (temporary name, then rename).

        Examples
        --------
        >>> import tempfile
        >>> from uvbrdf.capture.scene import _toy_library
        >>> st, gt = simulate_rectified_stack(_toy_library(4), n_photos=2, scene_resolution=16,
        ...                                  n_novel=1)
        >>> p = gt.save(Path(tempfile.mkdtemp()) / "gt.npz")
        >>> g2 = GroundTruth.load(p)
        >>> bool(np.array_equal(g2.normals, gt.normals)), g2.material_names == gt.material_names
        (True, True)
        """
        arrays = {k: getattr(self, k) for k in self._ARRAYS}
        arrays.update(self.scene.to_arrays("scene_"))
        # convenience copies under the names readers look for first
        arrays.update(normals=self.normals, height=self.height, labels=self.labels,
                      abundances=self.abundances, material_names=np.array(self.material_names),
                      image_size=np.array(self.image_size, dtype=np.int64),
                      falloff_exponent=np.array(self.falloff_exponent),
                      meta=np.array(json.dumps(self.meta)))
        return save_npz(path, arrays, fmt=GT_FORMAT)

    @classmethod
    def load(cls, path: str | Path) -> GroundTruth:
        """Read a ``gt.npz`` written by :meth:`save`."""
        z = load_npz(path, GT_FORMAT, "ground-truth", "simulate a capture first")
        try:
            scene = Scene.from_arrays(z, "scene_", str(path))
            kw = {k: z[k] for k in cls._ARRAYS}
            w, h = (int(v) for v in z["image_size"])
        except KeyError as e:
            raise UvbrdfError(f"{path}: ground truth lacks field {e}; re-run the simulator") from e
        return cls(scene=scene, image_size=(w, h), falloff_exponent=float(z["falloff_exponent"]),
                   meta=json.loads(str(z["meta"])), **kw)


# --------------------------------------------------------------------------------------------
# textures (bilinear reads with cv2.remap)
# --------------------------------------------------------------------------------------------
class _Texture:
    """A 2-D array laid on the world plane: texel (i, j) centred at x0 + (j + 1/2) s,
    y1 - (i + 1/2) s, read bilinearly at world (x, y) with cv2.remap."""

    def __init__(self, data: NDArray, x0: float, y1: float, texel: float, border: str,
                 value: float = 0.0) -> None:
        import cv2

        self.data = np.ascontiguousarray(data, dtype=F32)
        self.x0, self.y1, self.s = float(x0), float(y1), float(texel)
        self.border = cv2.BORDER_REPLICATE if border == "replicate" else cv2.BORDER_CONSTANT
        self.value = float(value)

    @classmethod
    def of_scene(cls, scene: Scene, data: NDArray, border: str = "replicate") -> _Texture:
        w, h = scene.size
        return cls(data, -w / 2, h / 2, scene.pixel_size, border)

    def read(self, x: NDArray, y: NDArray) -> NDArray[np.float32]:
        import cv2

        shape = x.shape
        if x.size == 0:
            return np.zeros(shape + self.data.shape[2:], F32)
        col = (x - F32(self.x0)) * F32(1.0 / self.s) - F32(0.5)
        row = (F32(self.y1) - y) * F32(1.0 / self.s) - F32(0.5)
        col = np.clip(col, -1e6, 1e6, out=np.asarray(col, dtype=F32)).ravel()
        row = np.clip(row, -1e6, 1e6, out=np.asarray(row, dtype=F32)).ravel()
        col[np.isnan(col)] = -1e6
        row[np.isnan(row)] = -1e6
        n = col.size
        width = 4096
        pad = (-n) % width
        if pad:
            col = np.concatenate([col, np.full(pad, -1e6, F32)])
            row = np.concatenate([row, np.full(pad, -1e6, F32)])
        chans = self.data.shape[2] if self.data.ndim == 3 else 1
        border_value = (self.value,) * min(4, chans)
        out = cv2.remap(self.data, col.reshape(-1, width), row.reshape(-1, width),
                        cv2.INTER_LINEAR, borderMode=self.border, borderValue=border_value)
        out = out.reshape((-1,) + self.data.shape[2:])[:n]
        return out.reshape(shape + self.data.shape[2:])


def _heightfield_hits(origin: NDArray, dx: NDArray, dy: NDArray, dz: NDArray,
                      height: _Texture, iterations: int) -> tuple[NDArray, NDArray]:
    """(x, y) where rays origin + t d meet z = h(x, y), by fixed-point iteration from z = 0."""
    t = -origin[2] / dz
    for _ in range(int(iterations)):
        x = origin[0] + t * dx
        y = origin[1] + t * dy
        t = (height.read(x, y) - origin[2]) / dz
    return origin[0] + t * dx, origin[1] + t * dy


# --------------------------------------------------------------------------------------------
# rectified stack
# --------------------------------------------------------------------------------------------
def _scene_table(library: Dictionary, scene: Scene) -> tuple[NDArray[np.float32], Any]:
    for attr in ("names", "table", "grid"):
        if not hasattr(library, attr):
            raise UvbrdfError("library: expected a uvbrdf.library.core.Library "
                              "(names, table, grid), "
                              f"got {type(library).__name__}")
    rows = scene.table_rows(library.names)
    return np.asarray(library.table)[rows].astype(F32), library.grid


def _check_common(n_photos: int, noise: float, interpolation: str) -> None:
    if isinstance(n_photos, bool) or int(n_photos) != n_photos or n_photos < 1:
        raise UvbrdfError(f"n_photos must be an integer >= 1, got {n_photos!r}")
    if not (isinstance(noise, (int, float, np.floating)) and noise >= 0):
        raise UvbrdfError(f"noise must be a number >= 0, got {noise!r}")
    if interpolation not in INTERPOLATIONS:
        raise UvbrdfError(f"interpolation must be one of {INTERPOLATIONS}, got "
                          f"{interpolation!r}")


def _render_novel(table: NDArray, grid: Any, scene: Scene, n_novel: int,
                  interpolation: str) -> dict[str, NDArray]:
    nl = novel_lighting(n_novel)
    if n_novel > 0:
        imgs = render_points(table, grid, scene.surface_points(), scene.normals,
                             scene.abundances, nl["camera_positions"], nl["light_positions"],
                             nl["light_intensities"], None, 0.0, interpolation)
    else:
        imgs = np.zeros((0,) + scene.shape + (3,), F32)
    nl["images"] = np.asarray(imgs, dtype=F32)
    return nl


def simulate_rectified_stack(
    library: Dictionary,
    scene: Scene | None = None,
    n_photos: int = 100,
    noise: float = 0.01,
    flash_offset_m: float | ArrayLike = 0.01,
    *,
    camera: CameraModel | None = None,
    distance_range: tuple[float, float] = (0.15, 0.40),
    max_polar_deg: float = 35.0,
    falloff_exponent: float = 2.0,
    exposure_level: float = 0.25,
    exposure_jitter: float = 0.1,
    read_noise_e: float = 3.0,
    saturation: float = 1.0,
    flash_color: ArrayLike = (1.0, 1.0, 1.0),
    parallax: bool = False,
    n_novel: int = 4,
    scene_preset: str = "default",
    scene_resolution: int = 200,
    interpolation: str = "trilinear",
    seed: int = 0,
    progress: bool = False,
) -> tuple[AlignedStack, GroundTruth]:
    """Render a hand-held flash capture directly on the sample grid (Hui et al. 2017, Sec. 4).

    The result is what perfect alignment of ``n_photos`` phone photos would give: an
    :class:`~uvbrdf.capture.stack.AlignedStack` with the true camera and flash positions, the exact
    :math:`E_q`, the flash's axis and falloff exponent, and a validity mask (in view, lit and
    seen: :math:`\\mathbf n\\cdot\\mathbf l > 0`, :math:`\\mathbf n\\cdot\\mathbf v > 0`, not
    saturated).  Each pixel is rendered at its true surface point (see the module docstring on
    parallax).

    Parameters
    ----------
    library
        A :class:`uvbrdf.library.core.Library` (``names``, ``table``, ``grid``) holding the scene's
        materials.
    scene : Scene, optional
        Default: ``make_scene(scene_preset, library, resolution=scene_resolution, seed=seed)``.
    n_photos : int
    noise : float
        Relative shot noise at full scale (see :func:`add_sensor_noise`); 0 = noise-free.
    flash_offset_m : float or (3,)
        Flash position in the camera frame (a number means that many metres along +x).
    camera : CameraModel, optional
        Used for the field of view (default :func:`phone_camera`): poses see the whole sample.
    distance_range, max_polar_deg
        Pose distribution (:func:`sample_poses`).
    falloff_exponent : float
        k of the flash's cos^k angular falloff.
    exposure_level, exposure_jitter, flash_color
        Auto-exposure (:func:`flash_exposure`).
    read_noise_e, saturation
        Sensor (:func:`add_sensor_noise`).
    parallax : bool
        Emulate homography alignment (each stack pixel shows where the camera ray through
        (x, y, 0) meets the height field) instead of rendering the point above the pixel.
    n_novel : int
        Number of novel-lighting renderings in the ground truth.
    scene_preset, scene_resolution
        The default scene when ``scene`` is None.
    interpolation : {"trilinear", "nearest"}
        Table interpolation (:func:`uvbrdf.capture.shading.eval_table`).
    seed : int
        Same seed, same bytes.  Poses, exposures and noise use independent streams.
    progress : bool

    Returns
    -------
    stack : AlignedStack
    gt : GroundTruth

    Examples
    --------
    >>> from uvbrdf.capture.scene import _toy_library
    >>> st, gt = simulate_rectified_stack(_toy_library(4), n_photos=3, scene_resolution=24)
    >>> st.intensities.shape, st.valid.dtype, gt.abundances.shape
    ((3, 24, 24, 3), dtype('bool'), (24, 24, 4))
    """
    _check_common(n_photos, noise, interpolation)
    streams = np.random.SeedSequence(int(seed)).spawn(4)
    rng_pose, rng_exp, rng_noise, rng_scene = (np.random.default_rng(s) for s in streams)
    if scene is None:
        scene = make_scene(scene_preset, library, resolution=scene_resolution, seed=rng_scene)
    table, grid = _scene_table(library, scene)
    cam = camera if camera is not None else phone_camera()
    w, h = scene.size
    corners = np.array([[-w / 2, -h / 2, 0], [w / 2, -h / 2, 0], [w / 2, h / 2, 0],
                        [-w / 2, h / 2, 0]])
    poses = sample_poses(int(n_photos), rng_pose, cam, distance_range, max_polar_deg,
                         visible_points=corners)
    offset = _offset3(flash_offset_m)
    L, axes = flash_lights(poses, offset)
    E, t_exp, iso = flash_exposure(L, axes, poses.look_points, falloff_exponent, rng_exp,
                                  exposure_level, exposure_jitter, flash_color=flash_color)
    pts = scene.surface_points()
    clean, cos_i, cos_o = render_points(table, grid, pts, scene.normals, scene.abundances,
                                        poses.centres, L, E, axes, falloff_exponent,
                                        interpolation, return_cosines=True, progress=progress)
    plane = scene.world_points().astype(np.float64)
    if parallax:
        clean, cos_i, cos_o = _apply_parallax(scene, poses, clean, cos_i, cos_o)
        seen = plane
    else:
        seen = pts
    in_view = np.zeros(cos_i.shape, dtype=bool)
    for q in range(len(poses)):
        uv, z = project_points(cam, poses.rotations[q], poses.translations[q],
                               seen.reshape(-1, 3))
        ok = (z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] <= cam.width - 0.5)
        ok &= (uv[:, 1] >= -0.5) & (uv[:, 1] <= cam.height - 0.5)
        in_view[q] = ok.reshape(scene.shape)
    noisy, sat = add_sensor_noise(clean, float(noise), rng_noise, read_noise_e, saturation)
    valid = in_view & (cos_i > 0) & (cos_o > 0) & ~sat
    noisy[~in_view] = 0.0
    meta = {
        "source": "uvbrdf.capture.simulate.simulate_rectified_stack",
        "seed": int(seed), "noise": float(noise), "read_noise_e": float(read_noise_e),
        "saturation": float(saturation), "parallax": bool(parallax),
        "scene": scene.name, "materials": list(scene.material_names),
        "note": "world_points on z = 0; pixels rendered at the true surface points (x, y, h)"
                if not parallax else "pixels show the camera ray's height-field hit (parallax)",
        "exposures_s": t_exp.tolist(), "isos": iso.tolist(),
        "saturated_fraction": float(sat.mean()),
    }
    stack = AlignedStack(noisy, valid, plane.astype(F32), poses.centres, L, E,
                         scene.pixel_size, light_axes=axes, falloff_exponent=falloff_exponent,
                         meta=meta)
    nl = _render_novel(table, grid, scene, int(n_novel), interpolation)
    gt = GroundTruth(scene, poses.rotations, poses.translations, poses.centres, L, axes, E,
                     t_exp, iso, cam.K, cam.dist, (cam.width, cam.height), offset,
                     float(falloff_exponent), nl["images"], nl["camera_positions"],
                     nl["light_positions"], nl["light_intensities"],
                     {k: v for k, v in meta.items() if k not in ("exposures_s", "isos")})
    return stack, gt


def _apply_parallax(scene: Scene, poses: Poses, clean: NDArray, cos_i: NDArray,
                    cos_o: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Resample per-photo renderings at the height-field hits of rays through (x, y, 0)."""
    plane = scene.world_points().astype(np.float64)
    hz = _Texture.of_scene(scene, scene.height, "constant")
    out = np.empty_like(clean)
    ci = np.empty_like(cos_i)
    co = np.empty_like(cos_o)
    for q in range(len(poses)):
        c = poses.centres[q]
        d = plane - c
        x, y = _heightfield_hits(c, d[..., 0], d[..., 1], d[..., 2], hz, 4)
        out[q] = _Texture.of_scene(scene, clean[q]).read(x, y)
        # validity follows the nearest rendered pixel's cosines
        ci[q] = _Texture.of_scene(scene, cos_i[q]).read(x, y)
        co[q] = _Texture.of_scene(scene, cos_o[q]).read(x, y)
    return out, ci, co


# --------------------------------------------------------------------------------------------
# camera photos
# --------------------------------------------------------------------------------------------
class CameraRenderer:
    """Renders noise-free linear photos of the target with the sample in its window.

    Precomputes the sub-pixel rays of ``camera`` (undistorted with its distortion) and the
    target's reflectance texture; :meth:`render` then makes one photo for a pose, flash and
    (optionally) the sample's per-photo radiance on its grid.  See the module docstring for the
    model and its simplifications.

    Parameters
    ----------
    camera : CameraModel
    layout : TargetLayout
    scene : Scene, optional
        Must fit inside the window.  None renders the bare target (window shows paper).
    supersample : int
        Rays per pixel side (stratified, jittered; 1 = one ray through each pixel centre).
    background_albedo : float
        Lambertian albedo of the table around the paper.
    heightfield_iterations : int
        Fixed-point iterations of the ray/height-field intersection.
    seed : int
        Seed of the sub-pixel jitter.
    band_rows : int, optional
        Image rows per processing band (bounds memory; default ~150k sub-rays per band).

    Examples
    --------
    >>> cam = phone_camera(64, 48)
    >>> r = CameraRenderer(cam, default_layout("A5"), supersample=2)
    >>> R = look_at([0, 0, 0.5], [0, 0, 0]); t = -R @ [0, 0, 0.5]
    >>> img = r.render(R, t, [0, 0, 0.5], [0, 0, -1], [1.0, 1.0, 1.0], 0.0)
    >>> img.shape, img.dtype, bool(img.max() <= 0.85 / np.pi / 0.25 + 1e-6)
    ((48, 64, 3), dtype('float32'), True)
    """

    def __init__(self, camera: CameraModel, layout: TargetLayout, scene: Scene | None = None,
                 supersample: int = 3, background_albedo: float = 0.05,
                 heightfield_iterations: int = 3, seed: int = 0,
                 band_rows: int | None = None) -> None:
        if int(supersample) != supersample or supersample < 1:
            raise UvbrdfError(f"supersample must be an integer >= 1, got {supersample!r}")
        self.camera = camera
        self.layout = layout
        self.scene = scene
        self.supersample = int(supersample)
        self.heightfield_iterations = int(heightfield_iterations)
        if scene is not None:
            sw, sh = scene.size
            ww, wh = layout.window_size
            if sw > ww * (1 + 1e-9) or sh > wh * (1 + 1e-9):
                raise UvbrdfError(
                    f"scene: the sample ({sw * 1e3:.1f} x {sh * 1e3:.1f} mm) does not fit the "
                    f"target window ({ww * 1e3:.1f} x {wh * 1e3:.1f} mm); make a smaller scene "
                    "(size_mm) or a target with a larger window"
                )
            self._height = _Texture.of_scene(scene, scene.height, "constant")
            # how far outside the sample's edge a ray can still meet its relief (rays up to
            # 72 degrees from the vertical), plus two texels
            self._margin = float(np.abs(scene.height).max()) * 3.0 + 2 * scene.pixel_size
        self.background_albedo = float(background_albedo)
        # sub-pixel rays (normalised, undistorted camera coordinates), fixed jitter
        rng = np.random.default_rng(seed)
        n = self.supersample
        h, w = camera.height, camera.width
        vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
        subs = []
        for a in range(n):
            for b in range(n):
                ju = (b + rng.random((h, w))) / n - 0.5 if n > 1 else np.zeros((h, w))
                jv = (a + rng.random((h, w))) / n - 0.5 if n > 1 else np.zeros((h, w))
                subs.append(self._undistort(uu + ju, vv + jv))
        self._rays = np.stack(subs).astype(F32)  # (S, H, W, 2)
        self._centre = self._undistort(uu, vv).astype(F32)  # (H, W, 2)
        s_rays = n * n
        self.band_rows = int(band_rows) if band_rows else max(1, 150_000 // (s_rays * w))

    def _undistort(self, u: NDArray, v: NDArray) -> NDArray[np.float64]:
        import cv2

        K = self.camera.K
        if not np.any(self.camera.dist):
            return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]], -1)
        pts = np.stack([u.ravel(), v.ravel()], -1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
        und = cv2.undistortPoints(pts, K, self.camera.dist, R=None, P=None, criteria=crit)
        return und.reshape(u.shape + (2,))

    def _albedo(self, x: NDArray, y: NDArray) -> NDArray[np.float32]:
        """Printed reflectance at plane points, exact (:func:`uvbrdf.capture.target.albedo_at`),
        with
        the table's albedo off the paper."""
        pw, ph = self.layout.paper_size
        a = albedo_at(self.layout, np.stack([x, y], -1)).astype(F32)
        on = (np.abs(x) <= pw / 2) & (np.abs(y) <= ph / 2)
        return np.where(on, a, F32(self.background_albedo))

    def sample_radiance_points(self) -> NDArray[np.float64]:
        """The sample's true surface points (H_s, W_s, 3) at which :meth:`render` expects its
        ``sample_radiance``."""
        if self.scene is None:
            raise UvbrdfError("CameraRenderer: no scene")
        return self.scene.surface_points()

    def render(self, R: ArrayLike, t: ArrayLike, light_position: ArrayLike,
               light_axis: ArrayLike, light_intensity: ArrayLike, falloff_exponent: float,
               sample_radiance: ArrayLike | None = None) -> NDArray[np.float32]:
        """One noise-free linear photo (H, W, 3) float32.

        Parameters
        ----------
        R, t : world-to-camera rotation (3, 3) and translation (3,)
        light_position, light_axis : (3,)
        light_intensity : (3,) :math:`E_q`
        falloff_exponent : float
        sample_radiance : (H_s, W_s, 3), optional
            Radiance of the sample's surface points towards this camera under this flash
            (:func:`uvbrdf.capture.shading.render_points` for one photo); required with a scene.
        """
        R = np.asarray(R, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64).ravel()
        c = -R.T @ t
        L = np.asarray(light_position, dtype=np.float64).ravel()
        ax = np.asarray(light_axis, dtype=np.float64).ravel()
        ax = ax / np.linalg.norm(ax)
        E = np.asarray(light_intensity, dtype=np.float64).ravel()
        E = np.repeat(E, 3) if E.size == 1 else E
        if self.scene is not None:
            if sample_radiance is None:
                raise UvbrdfError("CameraRenderer.render: a scene needs its sample_radiance")
            rad = _Texture.of_scene(self.scene, np.asarray(sample_radiance, F32), "replicate")
        h, w = self.camera.height, self.camera.width
        out = np.empty((h, w, 3), F32)
        k = float(falloff_exponent)
        Rt = R.T.astype(F32)
        cf = c.astype(F32)
        sw, sh = self.scene.size if self.scene is not None else (0.0, 0.0)
        for r0 in range(0, h, self.band_rows):
            sl = slice(r0, min(h, r0 + self.band_rows))
            # pixel-centre rays: the flash geometry of the (Lambertian) target
            xn, yn = self._centre[sl, :, 0], self._centre[sl, :, 1]
            dx = Rt[0, 0] * xn + Rt[0, 1] * yn + Rt[0, 2]
            dy = Rt[1, 0] * xn + Rt[1, 1] * yn + Rt[1, 2]
            dz = Rt[2, 0] * xn + Rt[2, 1] * yn + Rt[2, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                tc = np.where(dz < 0, -c[2] / dz, np.nan)
            lx = L[0] - (c[0] + tc * dx)
            ly = L[1] - (c[1] + tc * dy)
            lz = np.full_like(lx, L[2])
            r2 = lx * lx + ly * ly + lz * lz
            r = np.sqrt(r2)
            cos_t = np.clip(lz / r, 0.0, 1.0)
            cos_a = np.clip(-(lx * ax[0] + ly * ax[1] + lz * ax[2]) / r, 0.0, 1.0)
            geo = cos_t / r2 / np.pi
            if k:
                geo = geo * cos_a**k
            geo = np.nan_to_num(geo, nan=0.0)
            # sub-pixel rays: reflectance of the target and radiance of the sample
            xs, ys = self._rays[:, sl, :, 0], self._rays[:, sl, :, 1]
            dx = Rt[0, 0] * xs + Rt[0, 1] * ys + Rt[0, 2]
            dy = Rt[1, 0] * xs + Rt[1, 1] * ys + Rt[1, 2]
            dz = Rt[2, 0] * xs + Rt[2, 1] * ys + Rt[2, 2]
            dz = np.where(dz < 0, dz, F32(-1e-9))  # rays above the horizon go far away
            t0 = -cf[2] / dz
            X = cf[0] + t0 * dx
            Y = cf[1] + t0 * dy
            if self.scene is None:
                refl = self._albedo(X, Y).mean(axis=0)
                out[sl] = (geo * refl)[..., None] * E.astype(F32)
                continue
            # only rays that may meet the sample go through the height field
            near = np.flatnonzero((np.abs(X) <= F32(sw / 2 + self._margin))
                                  & (np.abs(Y) <= F32(sh / 2 + self._margin)))
            flat = X.size
            inside = np.zeros(flat, dtype=bool)
            samp = np.zeros((flat, 3), F32)
            if near.size:
                hx, hy = _heightfield_hits(cf, dx.ravel()[near], dy.ravel()[near],
                                           dz.ravel()[near], self._height,
                                           self.heightfield_iterations)
                ins = (np.abs(hx) <= F32(sw / 2)) & (np.abs(hy) <= F32(sh / 2))
                inside[near] = ins
                samp[near[ins]] = rad.read(hx[ins], hy[ins])
            refl = np.zeros(flat, F32)
            outside = np.flatnonzero(~inside)
            refl[outside] = self._albedo(X.ravel()[outside], Y.ravel()[outside])
            refl = refl.reshape(X.shape).mean(axis=0)
            samp = samp.reshape(X.shape + (3,)).mean(axis=0)
            out[sl] = (geo * refl)[..., None] * E.astype(F32) + samp
        return out


def _target_outline(layout: TargetLayout) -> NDArray[np.float64]:
    """Points a photo must see for the boards to be detectable: every board's outer corners
    expanded by a one-square quiet zone, and the window's corners."""
    pts = []
    for b in layout.boards:
        x0, x1, y0, y1 = b.bounds()
        s = b.square
        pts += [[x0 - s, y0 - s, 0], [x1 + s, y0 - s, 0], [x1 + s, y1 + s, 0], [x0 - s, y1 + s, 0]]
    ww, wh = layout.window_size
    pts += [[-ww / 2, -wh / 2, 0], [ww / 2, -wh / 2, 0], [ww / 2, wh / 2, 0], [-ww / 2, wh / 2, 0]]
    return np.array(pts, dtype=np.float64)


class _LazyPhotos(Sequence):
    """Renders photo i on demand (so write_capture never holds all photos in memory); with
    ``workers > 1`` the next photos are rendered ahead in threads (numpy and OpenCV release the
    GIL), each with its own random stream, so the bytes do not depend on ``workers``."""

    def __init__(self, n: int, make: Any, progress: Any, workers: int = 1) -> None:
        self.n, self.make, self.progress = n, make, progress
        self.workers = max(1, int(workers))
        self._pool: Any = None
        self._futures: dict[int, Any] = {}

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> NDArray[np.float32]:  # type: ignore[override]
        if not 0 <= i < self.n:
            raise IndexError(i)
        if self.workers == 1:
            img = self.make(i)
        else:
            if self._pool is None:
                from concurrent.futures import ThreadPoolExecutor

                self._pool = ThreadPoolExecutor(self.workers)
            for j in range(i, min(self.n, i + self.workers)):
                if j not in self._futures:
                    self._futures[j] = self._pool.submit(self.make, j)
            img = self._futures.pop(i).result()
            if i == self.n - 1:
                self.close()
        if self.progress is not None:
            self.progress.update(1)
        return img

    def close(self) -> None:
        if self._pool is not None:
            for f in self._futures.values():
                f.cancel()
            self._pool.shutdown(wait=True)
            self._pool = None
            self._futures.clear()


def simulate_capture(
    out_dir: str | Path,
    library: Dictionary,
    scene: Scene | None = None,
    n_photos: int = 100,
    width: int = 640,
    height: int = 480,
    noise: float = 0.01,
    flash_offset_m: float | ArrayLike = 0.01,
    *,
    encoding: str = "linear16",
    layout: TargetLayout | None = None,
    camera: CameraModel | None = None,
    distortion: Sequence[float] | None = None,
    supersample: int = 3,
    distance_range: tuple[float, float] = (0.15, 0.40),
    max_polar_deg: float = 35.0,
    falloff_exponent: float = 2.0,
    exposure_level: float = 0.25,
    exposure_jitter: float = 0.1,
    read_noise_e: float = 3.0,
    saturation: float = 1.0,
    flash_color: ArrayLike = (1.0, 1.0, 1.0),
    background_albedo: float = 0.05,
    heightfield_iterations: int = 3,
    n_novel: int = 4,
    scene_preset: str = "default",
    scene_resolution: int = 200,
    interpolation: str = "trilinear",
    seed: int = 0,
    workers: int = 1,
    progress: bool = False,
) -> Path:
    """Simulate a hand-held phone capture of the target and sample; write a capture directory.

    Writes ``out_dir/capture.json`` and ``out_dir/photos/NNNN.png``
    (:func:`uvbrdf.capture.capture_io.
    write_capture`, ``kind: "photos"``, the target layout in ``target.json``, the camera
    intrinsics, flash offset and falloff, per-photo exposure time and ISO), the ground truth
    ``out_dir/gt.npz`` (:class:`GroundTruth`: poses, intrinsics, flash, normals, height,
    labels, abundances, material names, rectified novel-lighting renderings) and
    ``out_dir/novel/NNNN.png`` + ``novel/novel.json``: camera photos from a fixed pose under
    the novel lights (same encoding, noise-free), with their poses and light intensities.
    Nothing is left behind on failure.

    Parameters
    ----------
    out_dir : path
        The capture directory (replaced if it already holds a capture).
    library, scene, n_photos, noise, flash_offset_m
        As in :func:`simulate_rectified_stack`.
    width, height : int
        Image size (default 640 x 480; the paper's iPhone 6s: 2016 x 1512).
    encoding : {"linear16", "srgb8"}
    layout : TargetLayout, optional
        Default :func:`uvbrdf.capture.target.default_layout` (A4, 100 mm window).
    camera : CameraModel, optional
        Overrides ``width``, ``height`` and ``distortion`` (default :func:`phone_camera`).
    distortion : (5,), optional
        OpenCV distortion coefficients (e.g. :data:`PHONE_DISTORTION`); default none.
    supersample : int
        Jittered rays per pixel side (3 = 9 rays per pixel).
    distance_range, max_polar_deg, falloff_exponent, exposure_level, exposure_jitter,
    read_noise_e, saturation, flash_color, n_novel, scene_preset, scene_resolution,
    interpolation, seed, progress
        As in :func:`simulate_rectified_stack`; poses must see every board with a one-square
        quiet zone around it (poses that do not are redrawn).
    background_albedo, heightfield_iterations
        As in :class:`CameraRenderer`.
    workers : int
        Photos rendered concurrently in threads (2 uses both cores of a 2-core machine; the
        output is byte-identical for any value).

    Returns
    -------
    Path of the capture directory.

    Examples
    --------
    >>> import tempfile
    >>> from uvbrdf.capture.scene import _toy_library
    >>> from uvbrdf.capture.capture_io import read_capture
    >>> d = simulate_capture(Path(tempfile.mkdtemp()) / "cap", _toy_library(4), n_photos=1,
    ...                      width=96, height=72, supersample=1, scene_resolution=32,
    ...                      n_novel=1, layout=default_layout("A5"),
    ...                      distance_range=(0.3, 0.4))
    >>> cap = read_capture(d)
    >>> len(cap), cap.read_photo(0).shape, (d / "gt.npz").is_file()
    (1, (72, 96, 3), True)
    """
    _check_common(n_photos, noise, interpolation)
    if encoding not in ("linear16", "srgb8"):
        raise UvbrdfError(f"encoding must be 'linear16' or 'srgb8', got {encoding!r}")
    if camera is None:
        if isinstance(width, bool) or int(width) != width or int(height) != height:
            raise UvbrdfError(f"width/height must be integers, got {width!r} x {height!r}")
        cam = phone_camera(int(width), int(height), dist=distortion)
    else:
        cam = camera
    lay = layout if layout is not None else default_layout()
    streams = np.random.SeedSequence(int(seed)).spawn(6)
    rng_pose, rng_exp, rng_noise, rng_scene, rng_jit, _ = (np.random.default_rng(s)
                                                          for s in streams)
    if scene is None:
        ww, wh = lay.window_size
        scene = make_scene(scene_preset, library, size_mm=(ww * 1e3, wh * 1e3),
                           resolution=scene_resolution, seed=rng_scene)
    table, grid = _scene_table(library, scene)
    renderer = CameraRenderer(cam, lay, scene, supersample, background_albedo,
                              heightfield_iterations, seed=int(rng_jit.integers(2**31)))
    ww, wh = lay.window_size
    must_see = _target_outline(lay)
    poses = sample_poses(int(n_photos), rng_pose, cam, distance_range, max_polar_deg,
                         visible_points=must_see, margin_px=max(4.0, 0.01 * cam.width))
    offset = _offset3(flash_offset_m)
    L, axes = flash_lights(poses, offset)
    E, t_exp, iso = flash_exposure(L, axes, poses.look_points, falloff_exponent, rng_exp,
                                  exposure_level, exposure_jitter, flash_color=flash_color)
    pts = scene.surface_points()
    noise_seeds = rng_noise.integers(0, 2**62, size=int(n_photos))

    def make(i: int) -> NDArray[np.float32]:
        rad = render_points(table, grid, pts, scene.normals, scene.abundances,
                            poses.centres[i:i + 1], L[i:i + 1], E[i:i + 1], axes[i:i + 1],
                            falloff_exponent, interpolation)[0]
        img = renderer.render(poses.rotations[i], poses.translations[i], L[i], axes[i], E[i],
                              falloff_exponent, rad)
        noisy, _ = add_sensor_noise(img, float(noise), np.random.default_rng(noise_seeds[i]),
                                    read_noise_e, saturation)
        return noisy / F32(saturation)

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=int(n_photos), desc="simulate", unit="photo")
    out = Path(out_dir)
    nl = _render_novel(table, grid, scene, int(n_novel), interpolation)
    meta = {
        "source": "uvbrdf.capture.simulate.simulate_capture", "seed": int(seed),
        "noise": float(noise),
        "read_noise_e": float(read_noise_e), "saturation": float(saturation),
        "supersample": int(supersample), "scene": scene.name,
        "materials": list(scene.material_names), "encoding": encoding,
        "background_albedo": float(background_albedo),
    }
    gt = GroundTruth(scene, poses.rotations, poses.translations, poses.centres, L, axes, E,
                     t_exp, iso, cam.K, cam.dist, (cam.width, cam.height), offset,
                     float(falloff_exponent), nl["images"], nl["camera_positions"],
                     nl["light_positions"], nl["light_intensities"], meta)
    extra = {"ground_truth": {"file": "gt.npz", "novel": "novel/novel.json",
                              "simulator": meta,
                              "light_intensities": E.tolist()}}
    if int(workers) < 1:
        raise UvbrdfError(f"workers must be >= 1, got {workers!r}")
    photos = _LazyPhotos(int(n_photos), make, bar, int(workers))
    try:
        write_capture(out, photos, target=lay, camera=cam,
                      flash_offset_m=offset, falloff_exponent=float(falloff_exponent),
                      encoding=encoding, exposures_s=t_exp.tolist(), isos=iso.tolist(),
                      extra=extra)
    finally:
        photos.close()
        if bar is not None:
            bar.close()
    try:
        gt.save(out / "gt.npz")
        _write_novel(out, renderer, table, grid, scene, nl, encoding, interpolation)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    return out


def _write_novel(out: Path, renderer: CameraRenderer, table: NDArray, grid: Any, scene: Scene,
                 nl: dict[str, NDArray], encoding: str, interpolation: str) -> None:
    """Camera photos under the novel lights into out/novel (temporary folder, then rename)."""
    n = len(nl["light_positions"])
    tmp = out / "novel.partial"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    entries = []
    pts = scene.surface_points()
    for i in range(n):
        c = nl["camera_positions"][i]
        R = look_at(c, [0.0, 0.0, 0.0], np.pi / 2)
        t = -R @ c
        lp = nl["light_positions"][i][None]
        e = nl["light_intensities"][i][None]
        rad = render_points(table, grid, pts, scene.normals, scene.abundances, c[None], lp, e,
                            None, 0.0, interpolation)[0]
        img = renderer.render(R, t, lp[0], [0.0, 0.0, -1.0], e[0], 0.0, rad)
        name = f"{i:04d}.png"
        write_photo(tmp / name, np.clip(img, 0, 1), encoding)
        entries.append({"file": name, "R": R.tolist(), "t": t.tolist(),
                        "camera_position": c.tolist(), "light_position": lp[0].tolist(),
                        "light_intensity": e[0].tolist(), "falloff_exponent": 0.0})
    doc = {"format": "uvbrdf-novel-lighting/1", "encoding": encoding,
           "note": "noise-free photos from a fixed camera under isotropic point lights moved "
                   "away from the lens (held-out relighting checks); K as in capture.json",
           "photos": entries}
    (tmp / "novel.json").write_text(json.dumps(doc, indent=1) + "\n")
    final = out / "novel"
    if final.exists():
        shutil.rmtree(final)
    tmp.rename(final)
