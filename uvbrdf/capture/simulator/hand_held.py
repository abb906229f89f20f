r"""The simulated hand-held phone: camera, poses, flash, auto-exposure and sensor noise.

The pieces of the capture simulator (:mod:`uvbrdf.capture.simulator.simulate`) that describe the
phone and how it is held (Hui et al. 2017, Sec. 4: ~100 flash photos taken by hand): the pinhole
camera of
a phone (:func:`phone_camera`), hand-held poses 15-40 cm from the sample with every board in view
(:func:`sample_poses`), the flash beside the lens (:func:`flash_lights`), the auto-exposure that
sets :math:`E_q` (:func:`flash_exposure`, the image-formation model of
:mod:`uvbrdf.capture.image_formation` inverted for a white point), shot and read noise with
saturation (:func:`add_sensor_noise`) and the novel lights of the relighting checks
(:func:`novel_lighting`).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.alignment.pose import Poses, look_at, project_with_depth
from uvbrdf.capture.files.capture_io import CameraModel
from uvbrdf.capture.image_formation import angular_falloff
from uvbrdf.errors import UvbrdfError

__all__ = [
    "FLASH_POWER",
    "PHONE_DISTORTION",
    "phone_camera",
    "parse_size",
    "sample_poses",
    "flash_lights",
    "flash_exposure",
    "add_sensor_noise",
    "novel_lighting",
]

F32 = np.float32

#: Flash power P: sensor full scale x m^2 per second of exposure at ISO 100.
FLASH_POWER = 5.0

#: A mild barrel distortion typical of a phone's main camera (OpenCV k1, k2, p1, p2, k3).
PHONE_DISTORTION = (0.08, -0.15, 0.0, 0.0, 0.05)

#: Exposure times a phone's auto-exposure may use before raising the ISO.
_MAX_EXPOSURE_S = 1 / 30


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


def _in_view(camera: CameraModel, R: NDArray, t: NDArray, points: NDArray,
             margin: float) -> bool:
    uv, z = project_with_depth(camera, R, t, points)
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
    o = offset3(flash_offset_m)
    L = poses.centres + np.einsum("qji,j->qi", poses.rotations, o)
    return L, poses.optical_axes


def offset3(flash_offset_m: ArrayLike) -> NDArray[np.float64]:
    """The flash offset from the lens as a 3-vector in metres (a scalar is an offset along x).

    Examples
    --------
    >>> offset3(0.01).tolist()
    [0.01, 0.0, 0.0]
    """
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
    g = level * np.pi * r**2 / (white_albedo * angular_falloff(cos_a, falloff_exponent) * cos_t)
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
        sat = cast(NDArray[np.bool_], sat.any(axis=-1))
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
