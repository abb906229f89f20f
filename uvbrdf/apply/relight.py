r"""Relighting a reconstruction: novel lights, light orbits and contact sheets (Sec. 5).

With per-pixel normals :math:`\hat{\mathbf n}_p` and BRDFs :math:`\hat\rho_p = \hat D\hat{\mathbf
c}_p` (Sec. 4) the sample can be rendered for any camera and point light,

.. math:: I_p = \frac{E}{\lVert\mathbf L-\mathbf x_p\rVert^2}\,
          \hat\rho_p(\theta_h, \theta_d, \phi_d)\,(\hat{\mathbf n}_p\cdot\mathbf l)^+ ,

with the exemplars' full 3-D tables, so a light away from the lens is rendered with the BRDF's
:math:`\theta_d, \phi_d` dependence (the paper's Fig. 5e compares such renderings with real
photos).  :func:`relight` is :meth:`uvbrdf.svbrdf.result.Reconstruction.render` with a default
intensity; :func:`light_orbit` places lights on a circle above the sample,
:func:`relight_sequence` renders them and :func:`contact_sheet` tiles the frames with one
common exposure.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.common.colour import linear_to_srgb8, percentile_exposure
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.result import Reconstruction

__all__ = ["default_intensity", "relight", "light_orbit", "relight_sequence", "contact_sheet"]

F32 = np.float32


def default_intensity(rec: Reconstruction) -> NDArray[np.float64]:
    """The capture's median flash intensity per channel (3,), or 1 when it has none.

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> default_intensity(_doc_reconstruction()).tolist()
    [1.0, 1.0, 1.0]
    """
    e = np.asarray(rec.light_intensities, np.float64).reshape(-1, 3)
    e = e[np.all(np.isfinite(e), axis=1)]
    return np.median(e, axis=0) if len(e) else np.ones(3)


def relight(rec: Reconstruction, camera_position: ArrayLike, light_position: ArrayLike,
            light_intensity: ArrayLike | None = None, light_axis: ArrayLike | None = None,
            progress: bool = False) -> NDArray[np.float32]:
    r"""Render the reconstruction for one camera and point light (metres), linear RGB (H, W, 3).

    ``light_intensity`` :math:`E` (scalar or RGB) defaults to the capture's median flash
    intensity (:func:`default_intensity`), so a light near the camera looks like a capture
    photo; an isotropic light unless ``light_axis`` is given (then the capture's
    :math:`\cos^k` falloff).

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> img = relight(_doc_reconstruction(), [0, 0, 0.3], [0, 0, 0.3])
    >>> img.shape, bool(abs(img[0, 0, 0] * 0.09 * np.pi / 0.8 - 1) < 0.01)
    ((4, 6, 3), True)
    """
    e = default_intensity(rec) if light_intensity is None else light_intensity
    return rec.render(camera_position, light_position, e, light_axis, progress=progress)


def light_orbit(n: int, radius: float = 0.10, height: float = 0.30,
                camera_height: float = 0.30, start_deg: float = 0.0,
                centre: ArrayLike = (0.0, 0.0)) -> dict[str, NDArray[np.float64]]:
    r"""``n`` point lights on a circle of ``radius`` at ``height`` above the sample plane, azimuths
    ``start_deg + 360 i / n``, with a fixed camera ``camera_height`` above ``centre``.

    Returns ``camera_positions`` and ``light_positions``, each (n, 3), metres.

    Examples
    --------
    >>> o = light_orbit(4, radius=0.1, height=0.2)
    >>> np.round(o["light_positions"], 6).tolist()[:2], o["camera_positions"][0].tolist()
    ([[0.1, 0.0, 0.2], [0.0, 0.1, 0.2]], [0.0, 0.0, 0.3])
    """
    if int(n) != n or n < 1:
        raise UvbrdfError(f"light_orbit: n must be a positive integer, got {n!r}")
    if not (radius >= 0 and height > 0 and camera_height > 0):
        raise UvbrdfError("light_orbit: radius must be >= 0 and the heights > 0 (metres)")
    c = np.asarray(centre, np.float64).reshape(2)
    az = np.radians(start_deg) + 2 * np.pi * np.arange(int(n)) / int(n)
    lights = np.stack([c[0] + radius * np.cos(az), c[1] + radius * np.sin(az),
                       np.full(int(n), float(height))], axis=-1)
    cams = np.tile([c[0], c[1], float(camera_height)], (int(n), 1))
    return {"camera_positions": cams, "light_positions": lights}


def relight_sequence(rec: Reconstruction, camera_positions: ArrayLike,
                     light_positions: ArrayLike, light_intensities: ArrayLike | None = None,
                     progress: bool = True) -> NDArray[np.float32]:
    """Render one frame per (camera, light) pair: (N, H, W, 3) linear RGB.

    ``light_intensities``: (N,), (N, 3), a scalar / RGB for all, or None (the capture's median,
    :func:`default_intensity`).

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> o = light_orbit(3)
    >>> relight_sequence(_doc_reconstruction(), o["camera_positions"], o["light_positions"],
    ...                  progress=False).shape
    (3, 4, 6, 3)
    """
    cams = np.atleast_2d(np.asarray(camera_positions, np.float64))
    lights = np.atleast_2d(np.asarray(light_positions, np.float64))
    if cams.shape[-1] != 3 or lights.shape[-1] != 3:
        raise UvbrdfError("relight_sequence: camera_positions and light_positions must be "
                          "(N, 3) metres")
    if len(cams) == 1 and len(lights) > 1:
        cams = np.repeat(cams, len(lights), axis=0)
    if len(cams) != len(lights):
        raise UvbrdfError(f"relight_sequence: {len(cams)} cameras for {len(lights)} lights")
    n = len(lights)
    if light_intensities is None:
        es = np.tile(default_intensity(rec), (n, 1))
    else:
        e = np.asarray(light_intensities, np.float64)
        if e.ndim == 1 and e.shape[0] == n and n != 3:
            e = e[:, None]
        try:
            es = np.broadcast_to(e, (n, 3))
        except ValueError:
            raise UvbrdfError(f"relight_sequence: light_intensities of shape {e.shape} do not "
                              f"fit {n} lights") from None
    frames = np.zeros((n,) + rec.shape + (3,), F32)
    for i in progress_bar(range(n), desc="relight", show=progress, unit="frame", leave=False):
        frames[i] = rec.render(cams[i], lights[i], es[i])
    return frames


def contact_sheet(frames: ArrayLike, columns: int = 4, exposure: float | str = "auto",
                  gap: int = 2, background: int = 255) -> NDArray[np.uint8]:
    """Tile linear frames (N, H, W, 3) into one 8-bit sRGB image with a common exposure.

    ``exposure="auto"``: the 99th percentile of all frames maps to 1
    (:func:`uvbrdf.common.colour.percentile_exposure`), so brightness differences between lights
    stay visible.

    Examples
    --------
    >>> sheet = contact_sheet(np.ones((5, 4, 6, 3)), columns=3, gap=1)
    >>> sheet.shape, int(sheet[0, 0, 0]), int(sheet[0, 6, 0])
    ((9, 20, 3), 255, 255)
    """
    f = np.asarray(frames, np.float64)
    if f.ndim == 3:
        f = f[None]
    if f.ndim != 4 or f.shape[-1] != 3 or len(f) == 0:
        raise UvbrdfError(f"contact_sheet: frames must be (N, H, W, 3), got {f.shape}")
    if int(columns) < 1 or gap < 0:
        raise UvbrdfError("contact_sheet: columns must be >= 1 and gap >= 0")
    e = percentile_exposure(f) if exposure == "auto" else float(exposure)
    n, h, w = f.shape[:3]
    cols = min(int(columns), n)
    rows = -(-n // cols)
    sheet = np.full((rows * h + (rows - 1) * gap, cols * w + (cols - 1) * gap, 3), background,
                    np.uint8)
    for i in range(n):
        r, c = divmod(i, cols)
        y, x = r * (h + gap), c * (w + gap)
        sheet[y:y + h, x:x + w] = linear_to_srgb8(f[i] * e)
    return sheet
