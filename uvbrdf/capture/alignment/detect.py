r"""Finding the target's boards in a photo (Hui et al. 2017, Sec. 4: "we use the four checker
board patterns attached to the corners of the target").

Each board of the layout is searched with OpenCV's sector-based detector
``findChessboardCornersSB``, largest first; every detection is verified (alternating squares and
a white quiet zone around it, so that a sub-grid of a larger board or a pattern formed with the
sample is rejected), identified and oriented (distinct patterns; the colour of the corner
squares, the camera's handedness and, when still ambiguous, the consistency of all boards with
one homography), refined to sub-pixel accuracy and masked before the next search
(:func:`detect_boards`).  ChArUco boards are read by :func:`detect_charuco`.  Also: grey
conversion of linear photos (:func:`to_gray8`) and the blur measure that drops shaken photos
(:func:`blur_metric`).
"""

from __future__ import annotations

import itertools
import warnings
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.alignment.pose import apply_homography
from uvbrdf.capture.printed_target.target_layout import Board, TargetLayout
from uvbrdf.capture.printed_target.target_pattern import charuco_board
from uvbrdf.common.colour import linear_to_srgb8
from uvbrdf.errors import UvbrdfError

__all__ = [
    "to_gray8",
    "blur_metric",
    "find_checkerboard",
    "BoardDetection",
    "detect_boards",
    "detect_charuco",
    "sample_bilinear",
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
        return linear_to_srgb8(v)
    return np.round(v * 255.0).astype(np.uint8)


def _clahe(g: NDArray[np.uint8]) -> NDArray[np.uint8]:
    import cv2

    return cast(NDArray[np.uint8], cv2.createCLAHE(clipLimit=3.0, tileGridSize=(8, 8)).apply(g))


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
    # cheapest first: NORMALIZE_IMAGE alone finds the boards of real photos fastest (corners
    # are refined afterwards anyway; docs/reconstruction_notes.md, "Elsewhere in the package")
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
def sample_bilinear(img: NDArray, uv: NDArray[np.float64]) -> NDArray[np.float64]:
    """Bilinear samples of a (H, W) or (H, W, C) image at (N, 2) pixel coordinates (x, y),
    NaN outside the image (OpenCV's ``remap`` with linear interpolation).

    Examples
    --------
    >>> img = np.array([[0.0, 1.0], [2.0, 3.0]])
    >>> sample_bilinear(img, np.array([[0.5, 0.5], [0.0, 1.0], [2.5, 0.0]])).ravel().tolist()
    [1.5, 2.0, nan]
    """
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


# -- board detection --------------------------------------------------------------------------
@dataclass
class BoardDetection:
    """One board found in a photo.

    Attributes
    ----------
    board_id : str
    image_points : (N, 2) float64
        Corners in the canonical order of the board (see
        :mod:`uvbrdf.capture.printed_target.target`), pixels.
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
    return cast(NDArray[np.float64], H)


def _patch_means(g: NDArray, H: NDArray[np.float64], centres: NDArray[np.float64],
                 half: float = 0.2) -> NDArray[np.float64]:
    offs = np.array([[0, 0], [-half, -half], [half, -half], [-half, half], [half, half]])
    pts = (centres[:, None, :] + offs[None]).reshape(-1, 2)
    v = sample_bilinear(g, apply_homography(H, pts)).reshape(len(centres), len(offs))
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
    poly = np.round(apply_homography(H, quad)).astype(np.int32)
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
    >>> from uvbrdf.capture.printed_target.target import render_target
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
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
        g = cast(NDArray[np.uint8], cv2.resize(g_full, None, fx=scale, fy=scale,
                                               interpolation=cv2.INTER_AREA))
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
        hom, _ = cv2.findHomography(src, dst, 0)
        if hom is None:
            continue
        H = cast(NDArray[np.float64], hom)
        rms = float(np.sqrt(np.mean(np.sum((apply_homography(H, src) - dst) ** 2, axis=1))))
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
    hom, _ = cv2.findHomography(src, dst, 0)
    if hom is None:
        return None
    H = cast(NDArray[np.float64], hom)
    x0, x1, y0, y1 = board.bounds()
    m = 2.5 * board.square
    quad = np.array([[x0 - m, y0 - m], [x1 + m, y0 - m], [x1 + m, y1 + m], [x0 - m, y1 + m]])
    p = apply_homography(H, quad)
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
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
    >>> from uvbrdf.capture.printed_target.target_pattern import charuco_board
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
        hom, _ = cv2.findHomography(obj[:, :2], c, 0)
        if hom is not None:  # refine like the plain boards (square size from the homography)
            H = cast(NDArray[np.float64], hom)
            step = (apply_homography(H, obj[:, :2] + [b.square, 0.0])
                    - apply_homography(H, obj[:, :2]))
            c = _subpix(g, c, float(np.median(np.linalg.norm(step, axis=1))))
        out[b.id] = BoardDetection(b.id, c, obj, 0.0)
    return out
