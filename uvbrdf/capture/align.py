r"""Boards -> homographies -> camera poses -> a rectified
:class:`~uvbrdf.capture.stack.AlignedStack`.

Hui et al. (ICCV 2017), Sec. 4, "Acquisition setup and calibration": "we assume the intrinsic
matrix of the camera is known via a one-time pre-calibration ... For each view, we use the four
checker board patterns attached to the corners of the target to compute the homography. The
checker board patterns also allow us to compensate the lighting variations within each captured
image. Using the homography, we align pixels across different images and find world coordinates
of all pixels."

The pipeline of :func:`align_capture`, per photo:

1. find each board of the target (:func:`detect_boards`: OpenCV's sector-based detector
   ``findChessboardCornersSB`` for each pattern, largest first, each detection verified --
   alternating squares and a white quiet zone around it, so that a sub-grid of a larger board or
   a pattern formed with the sample is rejected -- then masked before the next search), identify
   and orient it (distinct patterns; the colour of the corner squares, the camera's handedness
   and, when still ambiguous, the consistency of all boards with one homography);
2. fit the plane-to-image homography on all corners (Hartley & Zisserman 2004, Sec. 4.1) and the
   camera pose by PnP (planar IPPE start, Collins & Bartoli 2014, then Levenberg-Marquardt) with
   intrinsics from ``capture.json``, else EXIF, else self-calibrated from all views
   (Zhang 2000, ``cv2.calibrateCamera``);
3. resample the photo onto the metric grid of the sample window (``cv2.remap`` of the projected
   world points, distortion included, bilinear on linear intensities);
4. estimate the light intensity :math:`E_q` from the paper-white squares (Lambertian, known
   albedo :math:`a_w`): :math:`E_q = \operatorname{median}_s I_s r_s^2 / (a_w/\pi\,
   \cos\theta_s \cos^k\alpha_s)`, the irradiance model of :mod:`uvbrdf.capture.stack`;
5. drop unusable photos (boards missing, blurred, mostly saturated) with a reason, and mark
   invalid pixels (outside the photo, saturated, too dark).

Conventions: world frame of :mod:`uvbrdf.capture.target` (z = 0 plane, +z towards the camera,
metres);
OpenCV camera frame (x right, y down, z forward), :math:`X_c = R X_w + t`, camera centre
:math:`C = -R^\top t`; image pixel centres at integer coordinates.
"""

from __future__ import annotations

import itertools
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.capture_io import (
    CameraModel,
    Capture,
    intrinsics_from_exif,
    read_capture,
    read_exif,
)
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.capture.target import Board, TargetLayout, charuco_board, white_points
from uvbrdf.errors import UvbrdfError

__all__ = [
    "find_checkerboard",
    "BoardDetection",
    "detect_boards",
    "fit_homography",
    "Pose",
    "estimate_pose",
    "project_points",
    "pose_errors",
    "calibrate_from_views",
    "rectification_grid",
    "rectify_photo",
    "estimate_light_intensity",
    "detect_charuco",
    "align_capture",
    "align_rectified",
    "blur_metric",
    "alignment_errors",
]


# -- image helpers ----------------------------------------------------------------------------
def to_gray8(image: ArrayLike, linear: bool | None = None) -> NDArray[np.uint8]:
    """An 8-bit grey image for detection.

    uint8 input is used as is (colour averaged).  Float input (linear intensities) is scaled by
    its 99.5th percentile and sRGB-encoded, which lifts the flash's dark falloff regions.

    Examples
    --------
    >>> to_gray8(np.array([[0.0, 0.18], [0.5, 1.0]])).tolist()
    [[0, 118], [188, 255]]
    """
    img = np.asarray(image)
    if img.ndim == 3:
        img = img[..., :3].mean(axis=-1) if img.dtype != np.uint8 else \
            np.round(img[..., :3].astype(np.float32).mean(axis=-1)).astype(np.uint8)
    if img.dtype == np.uint8:
        return np.ascontiguousarray(img)
    if img.dtype == np.uint16:
        img = img.astype(np.float32) / 65535.0
    v = np.nan_to_num(np.asarray(img, dtype=np.float64), nan=0.0)
    if linear is None:
        linear = True
    hi = np.percentile(v, 99.5)
    v = v / hi if hi > 0 else v
    v = np.clip(v, 0.0, 1.0)
    if linear:
        v = np.where(v <= 0.0031308, v * 12.92, 1.055 * v ** (1 / 2.4) - 0.055)
    return np.round(v * 255.0).astype(np.uint8)


def _clahe(g: NDArray[np.uint8]) -> NDArray[np.uint8]:
    import cv2

    return cv2.createCLAHE(clipLimit=3.0, tileGridSize=(8, 8)).apply(g)


def blur_metric(image: ArrayLike) -> float:
    """Variance of the Laplacian of the grey image (Pech-Pacheco et al. 2000): a sharpness score.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> sharp = rng.random((64, 64))
    >>> import cv2
    >>> blurred = cv2.GaussianBlur(sharp, (0, 0), 2.0)
    >>> blur_metric(sharp) > 10 * blur_metric(blurred)
    True
    """
    import cv2

    g = to_gray8(image)
    return float(cv2.Laplacian(g, cv2.CV_64F).var())


def _order_grid(pts: NDArray[np.float64], cols: int, rows: int) -> NDArray[np.float64]:
    """Stable order: rows of ``cols`` corners, first corner = grid corner with least u + v."""
    g = pts.reshape(rows, cols, 2)
    cands = [g, g[::-1], g[:, ::-1], g[::-1, ::-1]]
    if cols == rows:
        cands += [c.transpose(1, 0, 2) for c in cands]
    best = None
    for c in cands:
        key0 = c[0, 0, 0] + c[0, 0, 1]
        rowdir = c[0, -1] - c[0, 0]
        key = (round(float(key0), 6), -abs(float(rowdir[0])) + abs(float(rowdir[1])))
        if best is None or key < best[0]:
            best = (key, c)
    assert best is not None
    return best[1].reshape(-1, 2).copy()


def find_checkerboard(
    image: ArrayLike, inner_corners: tuple[int, int], normalise_order: bool = True
) -> NDArray[np.float64] | None:
    """Sub-pixel inner corners of a checkerboard, in a stable order, or None.

    Tries OpenCV's sector-based detector (Duda & Frese 2018, ``cv2.findChessboardCornersSB``)
    with ``CALIB_CB_NORMALIZE_IMAGE``, then ``CALIB_CB_ACCURACY``, then adding
    ``CALIB_CB_EXHAUSTIVE``, then on a contrast-normalised (CLAHE) image, and finally the
    classic detector; the corners are then refined with ``cv2.cornerSubPix`` on a slightly
    blurred image (window and blur scaled to the square size).

    Parameters
    ----------
    image : (H, W) or (H, W, 3) array
        uint8 (display-referred) or float (linear) image.
    inner_corners : (cols, rows)
        Inner corners per row and per column.
    normalise_order : bool
        Return the corners as rows of ``cols`` corners whose first corner is the grid corner with
        the smallest ``u + v`` (nearest the image's top-left along the diagonal; for a square grid
        ties are broken so that rows run more horizontally than vertically).  OpenCV may return
        the grid reversed; this makes the order independent of that.

    Returns
    -------
    (cols * rows, 2) float64 pixel coordinates (pixel centres at integers), or None.

    Examples
    --------
    >>> import cv2
    >>> sq = np.kron((np.indices((5, 6)).sum(0) % 2), np.ones((20, 20)))  # 5 x 6 squares
    >>> img = np.pad(sq * 255, 20, constant_values=255).astype(np.uint8)
    >>> c = find_checkerboard(img, (5, 4))
    >>> c.shape, np.round(c[0]).tolist()
    ((20, 2), [40.0, 40.0])
    """

    cols, rows = (int(v) for v in inner_corners)
    if cols < 2 or rows < 2:
        raise UvbrdfError(
            f"find_checkerboard: inner_corners must be >= (2, 2), got {inner_corners}")
    g = to_gray8(image)
    found = _find_raw(g, cols, rows)
    if found is None:
        return None
    found = _refine_subpix(g, found, cols, rows)
    return _order_grid(found, cols, rows) if normalise_order else found


def _find_candidates(g: NDArray[np.uint8], cols: int, rows: int) -> Any:
    """Yield the raw detections of successive detector attempts (see :func:`find_checkerboard`)."""
    import cv2

    acc = cv2.CALIB_CB_ACCURACY
    exh = cv2.CALIB_CB_EXHAUSTIVE
    nrm = cv2.CALIB_CB_NORMALIZE_IMAGE
    # cheapest first: NORMALIZE_IMAGE alone found all 26 real test photos 3.5x faster than
    # ACCURACY (corners are refined afterwards anyway)
    attempts = [(lambda: g, nrm), (lambda: g, acc), (lambda: g, nrm | exh)]
    clahe: list[NDArray[np.uint8]] = []

    def normalised() -> NDArray[np.uint8]:
        if not clahe:
            clahe.append(_clahe(g))
        return clahe[0]

    attempts += [(normalised, nrm), (normalised, acc | exh)]
    for get, flags in attempts:
        ok, c = cv2.findChessboardCornersSB(get(), (cols, rows), flags=flags)
        if ok and c is not None and len(c) == cols * rows:
            yield c.reshape(-1, 2).astype(np.float64)
    ok, c = cv2.findChessboardCorners(
        g, (cols, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )
    if ok and c is not None and len(c) == cols * rows:
        crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
        c = cv2.cornerSubPix(g, c.astype(np.float32), (5, 5), (-1, -1), crit)
        yield c.reshape(-1, 2).astype(np.float64)


def _find_raw(g: NDArray[np.uint8], cols: int, rows: int) -> NDArray[np.float64] | None:
    for c in _find_candidates(g, cols, rows):
        return c
    return None


# -- sampling ---------------------------------------------------------------------------------
def _sample(img: NDArray, uv: NDArray[np.float64]) -> NDArray[np.float64]:
    """Bilinear samples of a (H, W) or (H, W, C) image at (N, 2) pixel coordinates (NaN outside)."""
    import cv2

    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    h, w = img.shape[:2]
    mx = uv[:, 0].astype(np.float32)[None, :]
    my = uv[:, 1].astype(np.float32)[None, :]
    src = np.ascontiguousarray(img, dtype=np.float32)
    out = cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    out = out.reshape(len(uv), -1).astype(np.float64)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1)
    out[~inside] = np.nan
    return out[:, 0] if img.ndim == 2 else out


def _apply_h(H: NDArray[np.float64], xy: NDArray[np.float64]) -> NDArray[np.float64]:
    p = np.c_[xy, np.ones(len(xy))] @ H.T
    return p[:, :2] / p[:, 2:3]


# -- board detection --------------------------------------------------------------------------
@dataclass
class BoardDetection:
    """One board found in a photo.

    Attributes
    ----------
    board_id : str
    image_points : (N, 2) float64
        Corners in the canonical order of the board (see :mod:`uvbrdf.capture.target`), pixels.
    object_points : (N, 3) float64
        The matching world corners.
    contrast : float
        Mean grey difference of white and black squares (8-bit scale).
    alternatives : list of (N, 2) arrays
        Other orderings still possible (a board whose 180-degree rotation could not be resolved
        from its own squares); resolved by :func:`detect_boards` from all boards.
    """

    board_id: str
    image_points: NDArray[np.float64]
    object_points: NDArray[np.float64]
    contrast: float = 0.0
    alternatives: list[NDArray[np.float64]] = field(default_factory=list)


def _grid_h(pts: NDArray[np.float64], cols: int, rows: int) -> NDArray[np.float64]:
    import cv2

    j, i = np.mgrid[0:rows, 0:cols]
    src = np.stack([i.ravel(), j.ravel()], -1).astype(np.float64)
    H, _ = cv2.findHomography(src, pts.reshape(-1, 2), 0)
    return H


def _patch_means(g: NDArray, H: NDArray[np.float64], centres: NDArray[np.float64],
                 half: float = 0.2) -> NDArray[np.float64]:
    offs = np.array([[0, 0], [-half, -half], [half, -half], [-half, half], [half, half]])
    pts = (centres[:, None, :] + offs[None]).reshape(-1, 2)
    v = _sample(g, _apply_h(H, pts)).reshape(len(centres), len(offs))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(v, axis=1)


def _verify_and_orient(
    g: NDArray[np.uint8], pts: NDArray[np.float64], board: Board
) -> tuple[list[NDArray[np.float64]], float] | None:
    """Check a raw detection is a whole board with a white quiet zone; return its orderings.

    Returns the list of corner orderings (canonical order) consistent with the squares' colours
    and the camera's handedness (one, or two when a 180-degree turn is indistinguishable), and
    the contrast; or None when the detection is not this board.
    """
    cols, rows = board.cols, board.rows
    grid = pts.reshape(rows, cols, 2)
    H = _grid_h(grid, cols, rows)
    if H is None:
        return None
    gf = g.astype(np.float32)
    # squares (a, b), a = 0..cols, b = 0..rows, centred at grid (a - 0.5, b - 0.5)
    bb, aa = np.mgrid[0 : rows + 1, 0 : cols + 1]
    centres = np.stack([aa.ravel() - 0.5, bb.ravel() - 0.5], -1).astype(np.float64)
    vals = _patch_means(gf, H, centres)
    par = ((aa + bb) % 2 == 0).ravel()
    ok = np.isfinite(vals)
    if ok.sum() < 0.8 * len(vals):
        return None
    m0, m1 = np.nanmedian(vals[par & ok]), np.nanmedian(vals[~par & ok])
    contrast = abs(m0 - m1)
    if contrast < 20:
        return None
    mid = 0.5 * (m0 + m1)
    cls = vals > mid  # bright
    expect = (~par) if m0 < m1 else par  # parity-0 squares dark when m0 < m1
    if np.mean(cls[ok] == expect[ok]) < 0.9:
        return None
    bright, dark = max(m0, m1), min(m0, m1)
    # quiet zone: the ring of squares just outside the board edge
    ring = [(a, -1) for a in range(-1, cols + 2)] + [(a, rows + 1) for a in range(-1, cols + 2)]
    ring += [(-1, b) for b in range(0, rows + 1)] + [(cols + 1, b) for b in range(0, rows + 1)]
    rc = np.array(ring, dtype=np.float64) - 0.5
    rv = _patch_means(gf, H, rc, half=0.15)
    if not np.all(np.isfinite(rv)):
        return None  # the quiet zone must be in the photo: a cut board could be a sub-grid
    if np.mean(rv > dark + 0.6 * (bright - dark)) < 0.9:
        return None
    # orderings: the four flips of the grid, keep those with positive image handedness
    # (canonical i along +x, j along -y seen from +z => d(u,v)/d(i,j) has positive determinant)
    # and whose square (0, 0) is black
    cands = []
    for fj, fi in itertools.product((1, -1), (1, -1)):
        c = grid[::fj, ::fi]
        e1, e2 = c[0, 1] - c[0, 0], c[1, 0] - c[0, 0]
        if e1[0] * e2[1] - e1[1] * e2[0] <= 0:
            continue
        # square (0,0) of this ordering is the detector square at (a, b):
        a0 = 0 if fi == 1 else cols
        b0 = 0 if fj == 1 else rows
        a1, b1 = cols - a0, rows - b0
        v00 = vals[b0 * (cols + 1) + a0]
        v11 = vals[b1 * (cols + 1) + a1]
        cands.append((c.reshape(-1, 2).copy(), v00, v11))
    if not cands:
        return None
    if (cols + rows) % 2 == 1:
        # corner squares differ in colour: the black one is square (0, 0)
        good = [c for c, v00, v11 in cands if np.isfinite(v00) and v00 < mid]
        if not good:
            good = [c for c, v00, v11 in cands if np.isfinite(v11) and v11 > mid]
        if good:
            return good[:1], float(contrast)
    return [c for c, _, _ in cands], float(contrast)


def _mask_board(work: NDArray[np.uint8], pts: NDArray[np.float64], cols: int, rows: int,
                value: int, grow: float = 1.5) -> None:
    import cv2

    H = _grid_h(pts.reshape(rows, cols, 2), cols, rows)
    if H is None:
        return
    quad = np.array([[-grow, -grow], [cols - 1 + grow, -grow], [cols - 1 + grow, rows - 1 + grow],
                     [-grow, rows - 1 + grow]])
    poly = np.round(_apply_h(H, quad)).astype(np.int32)
    cv2.fillConvexPoly(work, poly, int(value))


def _hull_mask(work: NDArray[np.uint8], pts: NDArray[np.float64], value: int) -> None:
    import cv2

    hull = cv2.convexHull(np.round(pts).astype(np.int32))
    cv2.fillConvexPoly(work, hull, int(value))


def detect_boards(
    image: ArrayLike, layout: TargetLayout, max_tries: int = 3, max_side: int = 1600
) -> dict[str, BoardDetection]:
    """Find, identify and orient the target's boards in one photo.

    Each pattern is searched largest first with :func:`find_checkerboard`'s detector (once a
    board is found, first inside the box the boards found so far predict, then in the whole
    photo); a detection is kept only if it is a whole board (alternating squares and a white
    quiet zone one square wide around it) and is then masked out (painted white) before the next
    search; a rejected detection is masked and the search repeated (at most ``max_tries`` times
    per board).  Orientation comes from the corner squares' colours and the camera's handedness;
    remaining 180-degree ambiguities are resolved by choosing, over all boards, the orderings
    that best fit one homography.  ChArUco layouts are detected by marker ids instead
    (:func:`detect_charuco`).

    Parameters
    ----------
    image : (H, W[, 3]) array
        The photo (uint8, or float linear).
    layout : TargetLayout
    max_tries : int
    max_side : int
        Photos larger than this are searched at a reduced scale and refined at full resolution.

    Returns
    -------
    dict board id -> :class:`BoardDetection` (missing boards are absent).

    Examples
    --------
    >>> from uvbrdf.capture.target import default_layout, render_target
    >>> lay = default_layout("A5")
    >>> page = render_target(lay, dpi=100)
    >>> sorted(detect_boards(page, lay))
    ['BL', 'BR', 'TL', 'TR']
    """
    import cv2

    g_full = to_gray8(image)
    if layout.is_charuco:
        return _detect_charuco_boards(g_full, layout)
    scale = 1.0
    g = g_full
    if max(g_full.shape) > max_side:
        scale = max_side / max(g_full.shape)
        g = cv2.resize(g_full, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    work = g.copy()
    white = int(np.percentile(g, 98))
    found: dict[str, tuple[list[NDArray[np.float64]], float]] = {}
    for board in sorted(layout.boards, key=lambda b: -b.n_corners):
        roi = _predict_roi(layout, found, board, g.shape) if found else None
        res = _search_board(work, g, board, max_tries, white, roi)
        if res is None and roi is not None:
            res = _search_board(work, g, board, max_tries, white, None)
        if res is not None:
            found[board.id] = res
    if not found:
        return {}
    # resolve remaining ambiguities with one homography over all boards
    ids = list(found)
    best = None
    for combo in itertools.product(*[range(len(found[i][0])) for i in ids]):
        src = np.concatenate([layout.board(i).corners()[:, :2] for i in ids])
        dst = np.concatenate([found[i][0][k] for i, k in zip(ids, combo, strict=True)])
        if len(ids) == 1 and len(found[ids[0]][0]) == 1:
            best = (0.0, combo)
            break
        H, _ = cv2.findHomography(src, dst, 0)
        if H is None:
            continue
        rms = float(np.sqrt(np.mean(np.sum((_apply_h(H, src) - dst) ** 2, axis=1))))
        if best is None or rms < best[0]:
            best = (rms, combo)
    if best is None:
        return {}
    out = {}
    for i, k in zip(ids, best[1], strict=True):
        b = layout.board(i)
        orders, contrast = found[i]
        # back to full-resolution pixels (pixel centres at integers in both images)
        pts = _refine_subpix(g_full, (orders[k] + 0.5) / scale - 0.5, b.cols, b.rows)
        alts = [(o + 0.5) / scale - 0.5 for j, o in enumerate(orders) if j != k]
        out[i] = BoardDetection(i, pts, b.corners(), contrast, alts)
    return out


def _search_board(
    work: NDArray[np.uint8], g: NDArray[np.uint8], board: Board, max_tries: int, white: int,
    roi: tuple[int, int, int, int] | None,
) -> tuple[list[NDArray[np.float64]], float] | None:
    """Search one board in ``work`` (optionally inside ``roi`` = x0, y0, x1, y1), verify it on
    ``g``, mask what was found; rejected detections are masked and the search repeated."""
    x0, y0, x1, y1 = roi if roi is not None else (0, 0, work.shape[1], work.shape[0])
    off = np.array([x0, y0], dtype=np.float64)
    for _ in range(max_tries):
        first_rejected = None
        crop = np.ascontiguousarray(work[y0:y1, x0:x1])
        for raw in _find_candidates(crop, board.cols, board.rows):
            raw = raw + off
            res = _verify_and_orient(g, raw, board)
            if res is not None:
                _mask_board(work, raw, board.cols, board.rows, white)
                return res
            if first_rejected is None:
                first_rejected = raw
        if first_rejected is None:
            return None
        _hull_mask(work, first_rejected, white)  # not this board: hide it, search again
    return None


def _predict_roi(
    layout: TargetLayout, found: dict[str, tuple[list[NDArray[np.float64]], float]],
    board: Board, shape: tuple[int, ...],
) -> tuple[int, int, int, int] | None:
    """Image box where ``board`` should be, from the boards found so far (None: search all)."""
    import cv2

    src = np.concatenate([layout.board(i).corners()[:, :2] for i in found])
    dst = np.concatenate([found[i][0][0] for i in found])
    H, _ = cv2.findHomography(src, dst, 0)
    if H is None:
        return None
    x0, x1, y0, y1 = board.bounds()
    m = 2.5 * board.square
    quad = np.array([[x0 - m, y0 - m], [x1 + m, y0 - m], [x1 + m, y1 + m], [x0 - m, y1 + m]])
    p = _apply_h(H, quad)
    if not np.all(np.isfinite(p)):
        return None
    h, w = shape[:2]
    pad = 0.1 * max(np.ptp(p[:, 0]), np.ptp(p[:, 1])) + 8
    bx0 = int(max(0, np.floor(p[:, 0].min() - pad)))
    by0 = int(max(0, np.floor(p[:, 1].min() - pad)))
    bx1 = int(min(w, np.ceil(p[:, 0].max() + pad)))
    by1 = int(min(h, np.ceil(p[:, 1].max() + pad)))
    if bx1 - bx0 < 16 or by1 - by0 < 16 or (bx1 - bx0) * (by1 - by0) > 0.6 * h * w:
        return None
    return bx0, by0, bx1, by1


def _refine_subpix(g: NDArray[np.uint8], pts: NDArray[np.float64], cols: int,
                   rows: int) -> NDArray[np.float64]:
    """Refine corners with ``cv2.cornerSubPix`` on a slightly blurred image.

    The half-window is 0.4 square (2 to 6 px) and the blur sigma 0.15 square (0.5 to 1.5 px).
    Measured: on rendered boards with 9-13 px squares the corner RMS drops from ~0.12 px (the SB
    detector's own sub-pixel estimate) to ~0.06 px; on OpenCV's 26 real 9x6 photos the
    calibration RMS drops from 0.235 to 0.18 px (larger windows made it worse: 0.5 px).  A
    corner that moves by more than a quarter square is left where the detector put it.
    """

    grid = pts.reshape(rows, cols, 2)
    steps = np.concatenate([np.linalg.norm(np.diff(grid, axis=1), axis=-1).ravel(),
                            np.linalg.norm(np.diff(grid, axis=0), axis=-1).ravel()])
    return _subpix(g, pts, float(np.median(steps)))


def _subpix(g: NDArray[np.uint8], pts: NDArray[np.float64], sq: float) -> NDArray[np.float64]:
    """:func:`_refine_subpix` for corners whose square size in pixels is ``sq``."""
    import cv2

    win = int(np.clip(round(0.4 * sq), 2, 6))
    sigma = float(np.clip(0.15 * sq, 0.5, 1.5))
    gg = cv2.GaussianBlur(g.astype(np.float32), (0, 0), sigma)
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    c = cv2.cornerSubPix(gg, pts.astype(np.float32).reshape(-1, 1, 2), (win, win), (-1, -1),
                         crit).reshape(-1, 2).astype(np.float64)
    moved = np.linalg.norm(c - pts, axis=1) > 0.25 * sq
    c[moved] = pts[moved]
    return c


def detect_charuco(
    image: ArrayLike, board: Any, min_corners: int = 4
) -> tuple[NDArray[np.float64], NDArray[np.int32]] | None:
    """ChArUco corners and their ids (OpenCV ``aruco.CharucoDetector``), or None.

    Returns None (never raises) when no marker decodes or fewer than ``min_corners`` chessboard
    corners are interpolated -- e.g. for photos of other marker dictionaries.

    Parameters
    ----------
    image : array
    board : cv2.aruco.CharucoBoard
    min_corners : int

    Returns
    -------
    ((N, 2) float64 corners, (N,) int32 ids) or None.

    Examples
    --------
    >>> from uvbrdf.capture.target import default_layout, charuco_board
    >>> cb = charuco_board(default_layout(charuco=True).board("BR"))
    >>> img = cb.generateImage((700, 600), marginSize=40)
    >>> c, ids = detect_charuco(img, cb)
    >>> len(ids)
    30
    >>> detect_charuco(np.full((100, 100), 255, np.uint8), cb) is None
    True
    """
    import cv2

    g = to_gray8(image)
    det = cv2.aruco.CharucoDetector(board)
    corners, ids, _mc, mids = det.detectBoard(g)
    if mids is None or len(mids) == 0 or ids is None or corners is None:
        return None
    if len(ids) < min_corners:
        return None
    return corners.reshape(-1, 2).astype(np.float64), ids.ravel().astype(np.int32)


def _detect_charuco_boards(g: NDArray[np.uint8], layout: TargetLayout) -> dict[str, BoardDetection]:
    import cv2

    out = {}
    for b in layout.boards:
        r = detect_charuco(g, charuco_board(b), min_corners=4)
        if r is None:
            continue
        c, ids = r
        obj = b.corners()[ids]
        H, _ = cv2.findHomography(obj[:, :2], c, 0)
        if H is not None:  # refine like the plain boards (square size from the homography)
            step = _apply_h(H, obj[:, :2] + [b.square, 0.0]) - _apply_h(H, obj[:, :2])
            c = _subpix(g, c, float(np.median(np.linalg.norm(step, axis=1))))
        out[b.id] = BoardDetection(b.id, c, obj, 0.0)
    return out


# -- homography, pose, calibration -------------------------------------------------------------
def fit_homography(
    world_xy: ArrayLike, image_points: ArrayLike
) -> tuple[NDArray[np.float64], float]:
    """Least-squares plane-to-image homography (DLT + LM, ``cv2.findHomography``) and its RMS.

    Hartley & Zisserman (2004), Sec. 4.1-4.2.

    Returns
    -------
    H : (3, 3), mapping world (x, y, 1) to image (u, v, 1); rms : float, pixels.

    Examples
    --------
    >>> H0 = np.array([[800., 30, 320], [-20, -790, 240], [0.1, 0.2, 1]])
    >>> xy = np.random.default_rng(1).uniform(-0.1, 0.1, (20, 2))
    >>> uv = _apply_h(H0, xy)
    >>> H, rms = fit_homography(xy, uv)
    >>> bool(rms < 1e-4), bool(np.allclose(H / H[2, 2], H0, atol=1e-5))
    (True, True)
    """
    import cv2

    xy = np.asarray(world_xy, dtype=np.float64)[:, :2]
    uv = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    if len(xy) < 4 or len(xy) != len(uv):
        raise UvbrdfError(f"fit_homography: need >= 4 matching points, got {len(xy)}, {len(uv)}")
    H, _ = cv2.findHomography(xy, uv, 0)
    if H is None:
        raise UvbrdfError("fit_homography: degenerate point configuration")
    H = H / H[2, 2]
    rms = float(np.sqrt(np.mean(np.sum((_apply_h(H, xy) - uv) ** 2, axis=1))))
    return H, rms


@dataclass
class Pose:
    """A camera pose: :math:`X_c = R X_w + t` (OpenCV), with the reprojection RMS (pixels)."""

    R: NDArray[np.float64]
    t: NDArray[np.float64]
    rms: float = 0.0

    @property
    def centre(self) -> NDArray[np.float64]:
        """Camera centre :math:`C = -R^\\top t` in the world frame (metres)."""
        return -self.R.T @ self.t

    @property
    def rvec(self) -> NDArray[np.float64]:
        import cv2

        return cv2.Rodrigues(self.R)[0].ravel()

    @property
    def optical_axis(self) -> NDArray[np.float64]:
        """The camera's forward axis (+z of the camera) in the world frame."""
        return self.R.T @ np.array([0.0, 0.0, 1.0])

    def to_world(self, offset_cam: ArrayLike) -> NDArray[np.float64]:
        """A point given in the camera frame, in world coordinates (:math:`C + R^\\top o`)."""
        return self.centre + self.R.T @ np.asarray(offset_cam, dtype=np.float64)


def project_points(
    world: ArrayLike, pose: Pose, K: ArrayLike, dist: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Project world points (N, 3) to pixels (N, 2) with distortion (``cv2.projectPoints``).

    Examples
    --------
    >>> K = np.array([[500., 0, 320], [0, 500, 240], [0, 0, 1]])
    >>> p = Pose(np.diag([1., -1, -1]), np.array([0, 0, 0.5]))   # 0.5 m above, looking down
    >>> project_points([[0.1, 0, 0]], p, K).round(3).tolist()
    [[420.0, 240.0]]
    """
    import cv2

    w = np.asarray(world, dtype=np.float64).reshape(-1, 3)
    d = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
    uv, _ = cv2.projectPoints(w, pose.rvec, pose.t.astype(np.float64),
                              np.asarray(K, dtype=np.float64), d)
    return uv.reshape(-1, 2)


def estimate_pose(
    object_points: ArrayLike, image_points: ArrayLike, K: ArrayLike,
    dist: ArrayLike | None = None,
) -> Pose:
    """Camera pose from planar correspondences: IPPE (Collins & Bartoli 2014) + LM refinement.

    Parameters
    ----------
    object_points : (N, 3) world points on z = 0
    image_points : (N, 2) pixels
    K : (3, 3); dist : OpenCV distortion coefficients or None

    Examples
    --------
    >>> K = np.array([[500., 0, 320], [0, 500, 240], [0, 0, 1]])
    >>> true = Pose(np.diag([1., -1, -1]), np.array([0.01, 0.02, 0.4]))
    >>> X = np.c_[np.random.default_rng(0).uniform(-0.1, 0.1, (30, 2)), np.zeros(30)]
    >>> est = estimate_pose(X, project_points(X, true, K), K)
    >>> bool(np.allclose(est.centre, true.centre, atol=1e-9)), est.rms < 1e-6
    (True, True)
    """
    import cv2

    X = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
    uv = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    if len(X) < 4 or len(X) != len(uv):
        raise UvbrdfError(f"estimate_pose: need >= 4 matching points, got {len(X)}, {len(uv)}")
    Km = np.asarray(K, dtype=np.float64)
    d = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
    planar = np.allclose(X[:, 2], 0.0)
    flag = cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_ITERATIVE
    ok, rvec, tvec = cv2.solvePnP(X, uv, Km, d, flags=flag)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(X, uv, Km, d, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise UvbrdfError("estimate_pose: PnP failed (degenerate correspondences)")
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-12)
    rvec, tvec = cv2.solvePnPRefineLM(X, uv, Km, d, rvec, tvec, crit)
    R = cv2.Rodrigues(rvec)[0]
    pose = Pose(R, tvec.ravel().astype(np.float64))
    err = project_points(X, pose, Km, d) - uv
    pose.rms = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    return pose


def pose_errors(est: Pose, true: Pose) -> tuple[float, float]:
    """Camera-centre distance (metres) and rotation angle between two poses (radians).

    Examples
    --------
    >>> import cv2
    >>> a = Pose(np.eye(3), np.zeros(3))
    >>> b = Pose(cv2.Rodrigues(np.array([0, 0, 0.01]))[0], np.array([0, 0, 0.001]))
    >>> [round(v, 6) for v in pose_errors(a, b)]
    [0.001, 0.01]
    """
    dc = float(np.linalg.norm(est.centre - true.centre))
    dR = est.R @ true.R.T
    ang = float(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0)))
    return dc, ang


def calibrate_from_views(
    object_points: Sequence[NDArray[np.float64]],
    image_points: Sequence[NDArray[np.float64]],
    image_size: tuple[int, int],
    K_guess: ArrayLike | None = None,
) -> tuple[CameraModel, float]:
    """Self-calibrate intrinsics from board correspondences of several views (Zhang 2000).

    ``cv2.calibrateCamera`` with k1, k2 (and p1, p2) distortion, k3 fixed at 0.

    Parameters
    ----------
    object_points, image_points : per view (N_i, 3) and (N_i, 2)
    image_size : (width, height)
    K_guess : optional initial intrinsics (e.g. from EXIF)

    Returns
    -------
    (CameraModel, rms reprojection error in pixels)

    Examples
    --------
    >>> K = np.array([[600., 0, 319.5], [0, 600, 239.5], [0, 0, 1]])
    >>> X = np.c_[np.mgrid[0:7, 0:5].reshape(2, -1).T * 0.02 - 0.06, np.zeros(35)]
    >>> import cv2
    >>> views = [Pose(cv2.Rodrigues(np.array([np.pi + a, b, 0.1]))[0], np.array([0, 0, 0.4]))
    ...          for a, b in [(0.3, 0), (-0.3, 0.1), (0, 0.35), (0.2, -0.3)]]
    >>> uvs = [project_points(X, v, K) for v in views]
    >>> cam, rms = calibrate_from_views([X] * 4, uvs, (640, 480))
    >>> bool(abs(cam.K[0, 0] - 600) < 0.5), rms < 1e-3
    (True, True)
    """
    import cv2

    if len(object_points) < 3:
        raise UvbrdfError(
            f"self-calibration needs board detections in >= 3 photos, got {len(object_points)}; "
            "give the intrinsics in capture.json 'camera'"
        )
    obj = [np.asarray(o, dtype=np.float32).reshape(-1, 3) for o in object_points]
    img = [np.asarray(i, dtype=np.float32).reshape(-1, 1, 2) for i in image_points]
    w, h = image_size
    flags = cv2.CALIB_FIX_K3
    if K_guess is not None:
        K0 = np.asarray(K_guess, dtype=np.float64).copy()
        flags |= cv2.CALIB_USE_INTRINSIC_GUESS
    else:
        K0 = None
    rms, K, dist, _r, _t = cv2.calibrateCamera(obj, img, (int(w), int(h)), K0, None, flags=flags)
    return CameraModel(K, dist.ravel()[:5], w, h), float(rms)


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
    >>> from uvbrdf.capture.target import default_layout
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
    saturation: float = 0.98,
) -> tuple[NDArray[np.float64], dict[str, Any]]:
    r"""Light intensity :math:`E_q` (RGB) of one photo from the target's white squares.

    Each white square is Lambertian with the known paper albedo :math:`a_w`, so its linear
    intensity is :math:`I_s = E_q\, (a_w/\pi)\, \cos\theta_s\, \cos^k\alpha_s / r_s^2` (the
    irradiance model of :mod:`uvbrdf.capture.stack`, Hui et al. Sec. 4 "compensate the lighting
    variations").  Solved per square (averaging 5 points over the central 40 % of the square) and
    combined by the median; saturated or off-photo squares are skipped.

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
    vals = _sample(np.asarray(photo, dtype=np.float32), uv)
    if vals.ndim == 1:
        vals = vals[:, None].repeat(3, axis=1)
    L = np.asarray(light_position, dtype=np.float64)
    ax = np.asarray(light_axis, dtype=np.float64)
    lv = L[None] - P3
    r = np.linalg.norm(lv, axis=1)
    ldir = lv / r[:, None]
    cos_t = np.clip(ldir[:, 2], 0.0, 1.0)
    cos_a = np.clip(np.sum(-ldir * ax[None], axis=1), 0.0, 1.0)
    fall = cos_a**falloff_exponent if falloff_exponent else np.ones_like(cos_a)
    geo = layout.albedo_white / np.pi * cos_t * fall / r**2
    n = len(pts)
    vals = vals.reshape(n, len(offs), 3)
    geo = geo.reshape(n, len(offs))
    bad = ~np.all(np.isfinite(vals), axis=(1, 2)) | np.any(vals >= saturation, axis=(1, 2))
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


# -- the whole capture ------------------------------------------------------------------------
def _progress(it: Any, total: int, desc: str, show: bool) -> Any:
    if not show:
        return it
    from tqdm.auto import tqdm

    return tqdm(it, total=total, desc=desc, leave=False)


def _intrinsics(cap: Capture, sizes: dict[int, tuple[int, int]],
                corr: dict[int, dict[str, BoardDetection]], mode: str
                ) -> tuple[CameraModel, dict[str, Any]]:
    """Intrinsics by ``mode``: "auto" (capture.json, else EXIF, else self-calibration),
    "capture", "exif" or "self" (calibrate from the boards, EXIF as the initial guess)."""
    cj = cap.root / "capture.json"
    if mode not in ("auto", "capture", "exif", "self"):
        raise UvbrdfError(f"intrinsics must be 'auto', 'capture', 'exif' or 'self', got {mode!r}")
    if cap.camera is not None and mode in ("auto", "capture"):
        return cap.camera, {"source": "capture.json"}
    if mode == "capture":
        raise UvbrdfError(f"{cj}: intrinsics='capture' but there is no 'camera' field")
    size_set = set(sizes.values())
    if len(size_set) != 1:
        raise UvbrdfError(
            f"{cj}: photos have different sizes {sorted(size_set)} and no 'camera' is given; "
            "give one camera per capture with photos of one size"
        )
    w, h = next(iter(size_set))
    exif = read_exif(cap.photo_path(0))
    K_exif = None
    if exif.get("focal_35mm"):
        K_exif = intrinsics_from_exif(exif.get("focal_mm"), w, h,
                                      focal_35mm=exif.get("focal_35mm"))
    if K_exif is not None and mode in ("auto", "exif"):
        return CameraModel(K_exif, np.zeros(5), w, h), {"source": "exif", "exif": exif}
    if mode == "exif":
        raise UvbrdfError(f"{cap.photo_path(0)}: no 35 mm-equivalent focal length in EXIF")
    views = [i for i in corr if len(corr[i]) > 0]
    n_corners = sum(sum(len(d.image_points) for d in corr[i].values()) for i in views)
    if len(views) < 3 or n_corners < 60:
        raise UvbrdfError(
            f"{cj}: no 'camera' intrinsics, no EXIF focal length and too few photos with boards "
            f"({len(views)}) to self-calibrate; add 'camera' to capture.json"
        )
    obj = [np.concatenate([d.object_points for d in corr[i].values()]) for i in views]
    img = [np.concatenate([d.image_points for d in corr[i].values()]) for i in views]
    cam, rms = calibrate_from_views(obj, img, (w, h), K_exif)
    return cam, {"source": "self-calibrated", "calibration_rms_px": rms, "views": len(views),
                 "exif_K": None if K_exif is None else K_exif.tolist()}


def _too_few(root: Path, n: int, need: int, dropped: dict[str, str]) -> str:
    """The message of a capture with fewer usable photos than ``need``: why, and the fix."""
    why = "; ".join(f"{k}: {v}" for k, v in list(dropped.items())[:5])
    return (f"{root}: only {n} usable photo{'' if n == 1 else 's'} (need >= {need})"
            + (f"; dropped {why}" if why else "")
            + "; take more photos (10-150, moving the phone, all four boards in view)")


def align_capture(
    capture_dir: str | Path,
    pixel_size_m: float = 0.5e-3,
    *,
    region: str | tuple[float, float, float, float] = "window",
    min_boards: int | None = None,
    min_photos: int = 3,
    blur_ratio: float = 0.25,
    max_saturated_fraction: float = 0.5,
    saturation: float = 0.98,
    dark_threshold: float = 5e-4,
    max_reprojection_px: float = 2.0,
    intrinsics: str = "auto",
    progress: bool = True,
    verbose: bool = True,
) -> AlignedStack:
    """Align a capture directory into an :class:`AlignedStack` (pipeline in the module doc).

    Parameters
    ----------
    capture_dir : path
        A directory in the ``uvbrdf-capture/1`` format (:mod:`uvbrdf.capture.capture_io`); kind
        ``"rectified"`` is passed to :func:`align_rectified`.
    pixel_size_m : float
        Metres per rectified pixel (default 0.5 mm).
    region : "window", "target" or (x_min, x_max, y_min, y_max)
        The rectified area (metres).
    min_boards : int, optional
        Boards that must be found for a photo to be kept (default: all of the layout's).
    min_photos : int
        Fewer usable photos is an error.
    blur_ratio : float
        A photo whose variance of the Laplacian is below this fraction of the median over the
        photos is dropped as blurred.
    max_saturated_fraction : float
        A photo with more of its sample-window pixels saturated is dropped.
    saturation : float
        Fraction of the white level (1.0) at or above which a pixel is saturated (invalid).
    dark_threshold : float
        Linear intensity (mean of RGB, white level 1) below which a pixel is too dark (shadow or
        noise): invalid.  The default 5e-4 is about the read-noise floor of a phone sensor at
        base ISO (a few electrons of a ~10^4-electron full well); dark materials above it stay.
    max_reprojection_px : float
        A photo whose PnP reprojection RMS exceeds this is dropped (bad detection).
    intrinsics : {"auto", "capture", "exif", "self"}
        Where the camera matrix comes from: ``"auto"`` = ``capture.json`` ``camera``, else the
        EXIF 35 mm-equivalent focal length (no distortion), else self-calibration from the
        board correspondences of all kept photos (Zhang 2000; k1, k2, p1, p2); ``"self"``
        always self-calibrates (EXIF, when present, is the initial guess).
    progress, verbose : bool
        tqdm bars over photos; print the kept/dropped report.

    Returns
    -------
    AlignedStack with ``meta`` holding: ``photos`` (kept files), ``dropped`` (file -> reason),
    ``camera`` (K, dist, source), per-photo ``reprojection_rms_px``, ``homography_rms_px``,
    ``camera_rotations`` (world-to-camera R), ``light_residual`` (white-square prediction
    errors), ``boards_found``.

    Examples
    --------
    >>> # see tests/test_align.py and notebooks/03_capture_and_alignment.py
    """
    cap = read_capture(capture_dir)
    if cap.kind == "rectified":
        return align_rectified(cap, saturation=saturation, dark_threshold=dark_threshold,
                               min_photos=min_photos, verbose=verbose)
    layout = cap.target
    assert layout is not None
    need = len(layout.boards) if min_boards is None else int(min_boards)
    if not 1 <= need <= len(layout.boards):
        raise UvbrdfError(f"min_boards must be in 1..{len(layout.boards)}, got {min_boards}")
    n = len(cap)
    dropped: dict[str, str] = {}
    sizes: dict[int, tuple[int, int]] = {}
    blur: dict[int, float] = {}
    dets: dict[int, dict[str, BoardDetection]] = {}
    # pass 1: detection
    for i in _progress(range(n), n, "detecting boards", progress):
        name = cap.photos[i].file
        img = cap.read_photo(i)
        h, w = img.shape[:2]
        if cap.camera is not None and (w, h) != (cap.camera.width, cap.camera.height):
            raise UvbrdfError(
                f"{cap.photo_path(i)}: photo is {w}x{h} but capture.json camera says "
                f"{cap.camera.width}x{cap.camera.height}; fix 'camera' or the photo"
            )
        sizes[i] = (w, h)
        blur[i] = blur_metric(img)
        d = detect_boards(img, layout)
        if len(d) < need:
            missing = [b for b in layout.board_ids if b not in d]
            dropped[name] = f"boards not found: {', '.join(missing)} (need {need})"
            continue
        dets[i] = d
    med_blur = float(np.median(list(blur.values())))
    for i in list(dets):
        if blur[i] < blur_ratio * med_blur:
            dropped[cap.photos[i].file] = (f"blurred (Laplacian variance {blur[i]:.1f} < "
                                           f"{blur_ratio} x median {med_blur:.1f})")
            dets.pop(i)
    if len(dets) < min_photos:
        _report(cap, [], dropped, verbose)
        raise UvbrdfError(_too_few(cap.root, len(dets), min_photos, dropped))
    camera, cam_info = _intrinsics(cap, sizes, dets, intrinsics)
    world = rectification_grid(layout, pixel_size_m, region)
    gh, gw = world.shape[:2]
    kept: list[int] = []
    stack_i, stack_v = [], []
    cams, lights, axes, Es, rots = [], [], [], [], []
    info: dict[str, list[Any]] = {"reprojection_rms_px": [], "homography_rms_px": [],
                                  "light_residual": [], "boards_found": [],
                                  "saturated_fraction": []}
    # pass 2: pose, rectification, light
    for i in _progress(sorted(dets), len(dets), "rectifying", progress):
        name = cap.photos[i].file
        d = dets[i]
        obj = np.concatenate([x.object_points for x in d.values()])
        img_pts = np.concatenate([x.image_points for x in d.values()])
        pose = estimate_pose(obj, img_pts, camera.K, camera.dist)
        if pose.rms > max_reprojection_px:
            dropped[name] = f"reprojection RMS {pose.rms:.2f} px > {max_reprojection_px} px"
            continue
        _, hrms = fit_homography(obj, img_pts)
        photo = cap.read_photo(i)
        rect, inside, _maps = rectify_photo(photo, world, pose, camera)
        sat_src = np.any(photo >= saturation, axis=-1).astype(np.float32)
        sat = rectify_photo(sat_src[..., None], world, pose, camera)[0][..., 0] > 0
        valid = inside & ~sat & (rect.mean(axis=-1) >= dark_threshold)
        sat_frac = float(np.mean(sat[inside])) if inside.any() else 1.0
        if sat_frac > max_saturated_fraction:
            dropped[name] = f"mostly saturated ({100 * sat_frac:.0f} % of the window)"
            continue
        if not inside.any():
            dropped[name] = "sample window not in the photo"
            continue
        light = pose.to_world(cap.flash_offset)
        axis = pose.optical_axis
        try:
            E, linfo = estimate_light_intensity(photo, layout, pose, camera, light, axis,
                                                cap.falloff_exponent, saturation)
        except UvbrdfError as e:
            dropped[name] = str(e)
            continue
        kept.append(i)
        stack_i.append(rect)
        stack_v.append(valid)
        cams.append(pose.centre)
        lights.append(light)
        axes.append(axis)
        Es.append(E)
        rots.append(pose.R.tolist())
        info["reprojection_rms_px"].append(pose.rms)
        info["homography_rms_px"].append(hrms)
        info["light_residual"].append(linfo)
        info["boards_found"].append(sorted(d))
        info["saturated_fraction"].append(sat_frac)
    if len(kept) < min_photos:
        _report(cap, kept, dropped, verbose)
        raise UvbrdfError(_too_few(cap.root, len(kept), min_photos, dropped))
    meta: dict[str, Any] = {
        "source": str(cap.root), "kind": "photos", "photos": [cap.photos[i].file for i in kept],
        "dropped": dropped, "camera": {**camera.to_json(), **cam_info},
        "camera_rotations": rots, "pixel_size_m": float(pixel_size_m),
        "region": list(region) if isinstance(region, tuple) else region,
        "grid_shape": [gh, gw], "encoding": cap.encoding,
        "flash_offset_m": cap.flash_offset.tolist(), "units": "metres, linear RGB",
        "exposure_s": [cap.photos[i].exposure_s for i in kept],
        **info,
    }
    _report(cap, kept, dropped, verbose)
    return AlignedStack(np.stack(stack_i), np.stack(stack_v), world, np.array(cams),
                        np.array(lights), np.array(Es), pixel_size_m, np.array(axes),
                        cap.falloff_exponent, meta)


def _report(cap: Capture, kept: list[int], dropped: dict[str, str], verbose: bool) -> None:
    for name, why in dropped.items():
        warnings.warn(f"{name}: dropped ({why})", stacklevel=3)
    if verbose:
        print(f"aligned {len(kept)} of {len(cap)} photos from {cap.root.name}"
              + (f"; dropped {len(dropped)}" if dropped else ""))


def align_rectified(
    capture: Capture | str | Path, *, saturation: float = 0.98, dark_threshold: float = 5e-4,
    min_photos: int = 3, verbose: bool = True,
) -> AlignedStack:
    """Read a pre-rectified capture (kind ``"rectified"``) straight into an AlignedStack.

    The photos already lie on the plane (``plane.width_m`` x ``plane.height_m``, centred on the
    origin, row 0 at +y); positions come from ``capture.json``.  Light intensities are the
    per-photo ``light_intensity`` (default 1: relative scale unknown); the flash axis is taken
    as the direction from the camera to the plane centre.

    Examples
    --------
    >>> # see tests/test_align.py::test_rectified_capture
    """
    cap = capture if isinstance(capture, Capture) else read_capture(capture)
    if cap.kind != "rectified" or cap.plane is None:
        raise UvbrdfError(f"{cap.root}: not a 'rectified' capture")
    imgs = []
    shape = None
    for i in range(len(cap)):
        im = cap.read_photo(i)
        if shape is None:
            shape = im.shape
        elif im.shape != shape:
            raise UvbrdfError(f"{cap.photo_path(i)}: size {im.shape[1]}x{im.shape[0]} differs "
                              f"from the first photo's {shape[1]}x{shape[0]}")
        imgs.append(im)
    if len(imgs) < min_photos:
        raise UvbrdfError(_too_few(cap.root, len(imgs), min_photos, {}))
    assert shape is not None
    h, w = shape[:2]
    pw, ph = cap.plane
    px, py = pw / w, ph / h
    if abs(px - py) > 1e-3 * max(px, py):
        raise UvbrdfError(f"{cap.root / 'capture.json'}: plane {pw} x {ph} m over {w} x {h} "
                          "pixels gives non-square pixels; fix plane.width_m/height_m")
    world = rectification_grid((pw, ph), px)
    if world.shape[:2] != (h, w):
        world = rectification_grid((w * px, h * px), px)
    inten = np.stack(imgs)
    valid = ~np.any(inten >= saturation, axis=-1) & (inten.mean(axis=-1) >= dark_threshold)
    cams = np.array([p.camera_position for p in cap.photos])
    lights = np.array([p.light_position for p in cap.photos])
    E = np.array([p.light_intensity if p.light_intensity is not None else np.ones(3)
                  for p in cap.photos], dtype=np.float64)
    axes = -cams / np.linalg.norm(cams, axis=1, keepdims=True)
    meta = {"source": str(cap.root), "kind": "rectified",
            "photos": [p.file for p in cap.photos], "dropped": {}, "pixel_size_m": px,
            "light_intensity_known": all(p.light_intensity is not None for p in cap.photos),
            "units": "metres, linear RGB"}
    if verbose:
        print(f"read {len(imgs)} rectified photos from {cap.root.name}")
    return AlignedStack(inten, valid, world, cams, lights, E, px, axes, cap.falloff_exponent,
                        meta)


def alignment_errors(stack: AlignedStack, truth: Any) -> dict[str, NDArray[np.float64]]:
    """Per-photo errors of an aligned stack against a simulator's ground truth.

    Parameters
    ----------
    stack : AlignedStack
        From :func:`align_capture` (``meta["photos"]`` names ``photos/NNNN.png``, ``meta``
        holds ``camera_rotations`` and the intrinsics used).
    truth : object
        With ``rotations`` (Q, 3, 3), ``translations`` (Q, 3), ``K``, ``dist`` and
        ``light_intensities`` (Q, 3), e.g. :class:`uvbrdf.capture.simulate.GroundTruth`.

    Returns
    -------
    dict of (kept photos,) arrays: ``photo`` (index in the capture), ``centre_mm`` (camera
    centre error), ``rotation_deg``, ``registration_px`` (RMS over the stack's world points of
    the distance between where the estimated and the true camera see them, in photo pixels),
    ``light_rel`` (max over RGB of :math:`|E_q/E_q^{true} - 1|`), ``white_rel`` (median
    relative misprediction of the white squares after compensation).

    Examples
    --------
    >>> # see notebooks/03_capture_and_alignment.py and benchmarks/align.py
    """
    idx = np.array([int(Path(p).stem) for p in stack.meta["photos"]])
    K_est = np.asarray(stack.meta["camera"]["K"], dtype=np.float64)
    d_est = np.asarray(stack.meta["camera"]["dist"], dtype=np.float64)
    K_true = np.asarray(truth.K, dtype=np.float64)
    d_true = np.asarray(truth.dist, dtype=np.float64)
    w = stack.world_points.reshape(-1, 3)[:: max(1, stack.world_points.size // 3 // 4000)]
    out: dict[str, list[float]] = {k: [] for k in ("centre_mm", "rotation_deg",
                                                   "registration_px", "light_rel", "white_rel")}
    for k, i in enumerate(idx):
        R = np.asarray(stack.meta["camera_rotations"][k], dtype=np.float64)
        est = Pose(R, -R @ stack.camera_positions[k])
        tru = Pose(np.asarray(truth.rotations[i]), np.asarray(truth.translations[i]))
        dc, da = pose_errors(est, tru)
        diff = project_points(w, est, K_est, d_est) - project_points(w, tru, K_true, d_true)
        out["centre_mm"].append(dc * 1e3)
        out["rotation_deg"].append(float(np.degrees(da)))
        out["registration_px"].append(float(np.sqrt(np.mean(np.sum(diff**2, axis=1)))))
        e_true = np.asarray(truth.light_intensities[i], dtype=np.float64)
        out["light_rel"].append(float(np.max(np.abs(stack.light_intensities[k] / e_true - 1))))
        out["white_rel"].append(float(stack.meta["light_residual"][k]["rel_residual_median"]))
    res = {k: np.asarray(v) for k, v in out.items()}
    res["photo"] = idx
    return res
