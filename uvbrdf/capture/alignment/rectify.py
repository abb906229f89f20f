r"""Rectification onto the sample plane and the light intensity of each photo (Sec. 4).

Hui et al. 2017, Sec. 4: "Using the homography, we align pixels across different images and find
world coordinates of all pixels ... The checker board patterns also allow us to compensate the
lighting variations".  :func:`rectification_grid` lays the metric grid over the sample window,
:func:`rectify_photo` resamples a photo onto it (``cv2.remap`` of the projected world points,
distortion included, bilinear on linear intensities) and :func:`estimate_light_intensity` solves
:math:`E_q` from the paper-white squares with the model of
:mod:`uvbrdf.capture.image_formation`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.alignment.detect import sample_bilinear
from uvbrdf.capture.alignment.pose import Pose, project_points
from uvbrdf.capture.files.capture_io import (
    CameraModel,
)
from uvbrdf.capture.image_formation import VALIDITY, light_view_geometry, saturated_mask
from uvbrdf.capture.printed_target.target_layout import TargetLayout
from uvbrdf.capture.printed_target.target_pattern import white_points
from uvbrdf.errors import UvbrdfError

__all__ = [
    "rectification_grid",
    "rectify_photo",
    "estimate_light_intensity",
]


# -- rectification ----------------------------------------------------------------------------
def rectification_grid(
    layout_or_size: TargetLayout | tuple[float, float], pixel_size: float,
    region: str | tuple[float, float, float, float] = "window",
) -> NDArray[np.float32]:
    """World points (H, W, 3) of the rectified grid: pixel centres, row 0 at the top (+y).

    ``region`` is ``"window"`` (the sample window), ``"target"`` (window and boards) or an
    explicit ``(x_min, x_max, y_min, y_max)`` in metres; ``layout_or_size`` may instead be a
    ``(width, height)`` of a plane centred on the origin.

    Examples
    --------
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
    >>> p = rectification_grid(default_layout(), 0.001)
    >>> p.shape, [round(float(v), 4) for v in p[0, 0]]
    ((100, 100, 3), [-0.0495, 0.0495, 0.0])
    """
    if not pixel_size > 0:
        raise UvbrdfError(f"pixel size must be positive, got {pixel_size}")
    if isinstance(region, tuple):
        x0, x1, y0, y1 = (float(v) for v in region)
    elif isinstance(layout_or_size, TargetLayout):
        if region == "window":
            w, h = layout_or_size.window_size
            x0, x1, y0, y1 = -w / 2, w / 2, -h / 2, h / 2
        elif region == "target":
            x0, x1, y0, y1 = layout_or_size.extent()
        else:
            raise UvbrdfError(f"region must be 'window', 'target' or a 4-tuple, got {region!r}")
    else:
        w, h = layout_or_size
        x0, x1, y0, y1 = -w / 2, w / 2, -h / 2, h / 2
    nw = max(1, int(round((x1 - x0) / pixel_size)))
    nh = max(1, int(round((y1 - y0) / pixel_size)))
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    xs = cx + (np.arange(nw) - (nw - 1) / 2) * pixel_size
    ys = cy - (np.arange(nh) - (nh - 1) / 2) * pixel_size
    xx, yy = np.meshgrid(xs, ys)
    return np.stack([xx, yy, np.zeros_like(xx)], -1).astype(np.float32)


def rectify_photo(
    photo: NDArray, world_points: NDArray, pose: Pose, camera: CameraModel,
) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float32]]:
    """Resample a photo at the projections of world points (bilinear ``cv2.remap``).

    Returns
    -------
    rectified : (H, W, C) float32; inside : (H, W) bool (the whole bilinear footprint lies in
    the photo); maps : (H, W, 2) float32 photo coordinates of every grid point.

    Examples
    --------
    >>> K = np.array([[500., 0, 320], [0, 500, 240], [0, 0, 1]])
    >>> cam = CameraModel(K, np.zeros(5), 640, 480)
    >>> pose = Pose(np.diag([1., -1, -1]), np.array([0, 0, 0.5]))
    >>> img = np.tile(np.arange(640, dtype=np.float32), (480, 1))[..., None].repeat(3, -1)
    >>> pts = np.array([[[0.1, 0.0, 0.0]]], np.float32)
    >>> r, ok, m = rectify_photo(img, pts, pose, cam)
    >>> float(r[0, 0, 0]), bool(ok[0, 0])
    (420.0, True)
    """
    import cv2

    h, w = world_points.shape[:2]
    uv = project_points(world_points.reshape(-1, 3), pose, camera.K, camera.dist)
    maps = uv.reshape(h, w, 2).astype(np.float32)
    src = np.ascontiguousarray(photo, dtype=np.float32)
    out = cv2.remap(src, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    if out.ndim == 2 and src.ndim == 3:
        out = out[..., None]
    ph, pw = photo.shape[:2]
    inside = (maps[..., 0] >= 0) & (maps[..., 0] <= pw - 1) & (maps[..., 1] >= 0) & \
        (maps[..., 1] <= ph - 1)
    # points behind the camera project to garbage: exclude them
    Xc = (pose.R @ world_points.reshape(-1, 3).astype(np.float64).T).T + pose.t
    inside &= (Xc[:, 2] > 0).reshape(h, w)
    return out.astype(np.float32), inside, maps


def estimate_light_intensity(
    photo: NDArray, layout: TargetLayout, pose: Pose, camera: CameraModel,
    light_position: ArrayLike, light_axis: ArrayLike, falloff_exponent: float = 0.0,
    saturation: float = VALIDITY.saturation,
) -> tuple[NDArray[np.float64], dict[str, Any]]:
    r"""Light intensity :math:`E_q` (RGB) of one photo from the target's white squares.

    Each white square is Lambertian with the known paper albedo :math:`a_w`, so its linear
    intensity is :math:`I_s = E_q\, (a_w/\pi)\, \cos\theta_s\, \cos^k\alpha_s / r_s^2` (the
    irradiance model of :mod:`uvbrdf.capture.image_formation`, Hui et al. Sec. 4 "compensate the
    lighting variations").  Solved per square (averaging 5 points over the central 40 % of the
    square) and combined by the median; saturated or off-photo squares are skipped.

    Returns
    -------
    E : (3,) float64
    info : dict
        ``n_squares``, ``rel_residual_median`` / ``rel_residual_max`` (relative deviation of the
        per-square estimates from the median, i.e. how well one :math:`E_q` predicts every white
        square, mean over channels), ``per_board`` medians.

    Examples
    --------
    >>> # see tests/test_align.py: a rendered Lambertian target gives E back within 1 %
    """
    pts = white_points(layout)
    b_of = np.concatenate([[b.id] * len(white_points(layout, b.id)) for b in layout.boards])
    s = layout.boards[0].square
    offs = np.array([[0, 0], [-1, -1], [1, -1], [-1, 1], [1, 1]], dtype=np.float64) * 0.2 * s
    P = (pts[:, None, :2] + offs[None]).reshape(-1, 2)
    P3 = np.c_[P, np.zeros(len(P))]
    uv = project_points(P3, pose, camera.K, camera.dist)
    vals = sample_bilinear(np.asarray(photo, dtype=np.float32), uv)
    if vals.ndim == 1:
        vals = vals[:, None].repeat(3, axis=1)
    L = np.asarray(light_position, dtype=np.float64).reshape(1, 3)
    ax = np.asarray(light_axis, dtype=np.float64).reshape(1, 3)
    g = light_view_geometry(P3, L, L, np.ones((1, 3)), ax, falloff_exponent, dtype=np.float64)
    cos_t = np.clip(g.light_dirs[0, :, 2], 0.0, 1.0)
    geo = layout.albedo_white / np.pi * cos_t * g.irradiance[0, :, 0]
    n = len(pts)
    vals = vals.reshape(n, len(offs), 3)
    geo = geo.reshape(n, len(offs))
    bad = ~np.all(np.isfinite(vals), axis=(1, 2)) | np.any(saturated_mask(vals, saturation),
                                                           axis=1)
    bad |= np.any(geo <= 0, axis=1)
    est = vals.sum(axis=1) / geo.sum(axis=1)[:, None]
    est = est[~bad]
    if len(est) == 0:
        raise UvbrdfError("no unsaturated white square is visible: cannot estimate the light "
                          "intensity (photo over-exposed or boards out of frame)")
    E = np.median(est, axis=0)
    rel = np.abs(est / E[None] - 1.0).mean(axis=1)
    per_board = {}
    for bid in layout.board_ids:
        m = b_of[~bad] == bid
        if m.any():
            per_board[bid] = np.median(est[m], axis=0).tolist()
    return E, {"n_squares": int(len(est)), "rel_residual_median": float(np.median(rel)),
               "rel_residual_max": float(rel.max()), "per_board": per_board}
