"""The target's printed reflectance: board pattern, window and white squares as albedo maps.

Hui et al. (ICCV 2017), Sec. 4 use the target's checkerboards both for the homography and to
compensate the lighting of each photo: the white squares are a known diffuse reflector.  This
module evaluates the printed target's diffuse albedo at world points (paper white, ink black, the
window's guide line; ChArUco markers via OpenCV's ``cv2.aruco``, Garrido-Jurado et al. 2014), the
sample-window mask and the centres of the white squares that the lighting compensation samples.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.printed_target.target_layout import (
    CHARUCO_DICTIONARY,
    OUTLINE_MM,
    Board,
    TargetLayout,
)
from uvbrdf.errors import UvbrdfError

__all__ = ["charuco_board", "albedo_at", "inside_window", "white_points"]


# -- printed reflectance -----------------------------------------------------------------------
def _charuco_cv_board(b: Board) -> Any:
    import cv2

    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, CHARUCO_DICTIONARY))
    ids = np.arange(b.first_marker_id, b.first_marker_id + b.n_markers, dtype=np.int32)
    return cv2.aruco.CharucoBoard((b.cols + 1, b.rows + 1), b.square, b.marker, d, ids)


def charuco_board(b: Board) -> Any:
    """The :class:`cv2.aruco.CharucoBoard` of a ChArUco :class:`Board` (OpenCV board frame:
    origin at the top-left outer corner, x right, y down; corner ids in the canonical order).

    Examples
    --------
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
    >>> b = default_layout(charuco=True).board("TR")
    >>> cb = charuco_board(b)
    >>> cb.getChessboardSize(), len(cb.getIds()), int(cb.getIds()[0])
    ((5, 4), 10, 15)
    """
    if b.kind != "charuco":
        raise UvbrdfError(f"board {b.id!r} is a plain checkerboard, not ChArUco")
    return _charuco_cv_board(b)


def charuco_bitmap(b: Board, px_per_square: int = 64) -> NDArray[np.uint8]:
    """The ChArUco board ``b`` drawn by OpenCV (uint8, 0 black, 255 white) at ``px_per_square``
    pixels per square, on an image of (cols + 1) x (rows + 1) squares."""
    cb = _charuco_cv_board(b)
    size = ((b.cols + 1) * px_per_square, (b.rows + 1) * px_per_square)
    return cb.generateImage(size, marginSize=0, borderBits=1)


def albedo_at(layout: TargetLayout, xy: ArrayLike) -> NDArray[np.float64]:
    """Printed diffuse reflectance of the target at world points.

    Parameters
    ----------
    layout : TargetLayout
    xy : (..., 2) or (..., 3) array
        World points (metres); a third coordinate is ignored (the target is the plane z = 0).

    Returns
    -------
    (...,) float64
        ``layout.albedo_white`` on paper, ``layout.albedo_black`` on ink (black squares, ChArUco
        marker cells, the window's guide line).  Inside the sample window the value is the paper
        white: the sample covers it and the simulator renders the sample there
        (see :func:`inside_window`).  Points off the paper are 0.

    Examples
    --------
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
    >>> lay = default_layout()
    >>> b = lay.board("TL")
    >>> albedo_at(lay, np.array([b.square_centres(True)[0][:2], b.square_centres(False)[0][:2]]))
    array([0.04, 0.85])
    """
    p = np.asarray(xy, dtype=np.float64)
    x, y = p[..., 0], p[..., 1]
    white, black = layout.albedo_white, layout.albedo_black
    ink = np.zeros(x.shape, dtype=bool)
    for b in layout.boards:
        x0, x1, y0, y1 = b.bounds()
        inb = (x >= x0) & (x < x1) & (y > y0) & (y <= y1)
        if not np.any(inb):
            continue
        u = (x[inb] - x0) / b.square  # squares from the left
        v = (y1 - y[inb]) / b.square  # squares from the top
        if b.kind == "checker":
            a = np.floor(u).astype(np.int64)
            bb = np.floor(v).astype(np.int64)
            ink[inb] = (a + bb) % 2 == 0
        else:
            pps = 64
            bmp = charuco_bitmap(b, pps)
            col = np.clip((u * pps).astype(np.int64), 0, bmp.shape[1] - 1)
            row = np.clip((v * pps).astype(np.int64), 0, bmp.shape[0] - 1)
            ink[inb] = bmp[row, col] < 128
    w, h = layout.window_size
    t = OUTLINE_MM / 1000.0
    ax, ay = np.abs(x), np.abs(y)
    outer = (ax <= w / 2 + t) & (ay <= h / 2 + t)
    inner = (ax <= w / 2) & (ay <= h / 2)
    ink |= outer & ~inner
    out = np.where(ink, black, white)
    pw, ph = layout.paper_size
    out = np.where((ax <= pw / 2) & (ay <= ph / 2), out, 0.0)
    return out


def inside_window(layout: TargetLayout, xy: ArrayLike) -> NDArray[np.bool_]:
    """True for world points inside the sample window (where the sample lies).

    Examples
    --------
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
    >>> inside_window(default_layout(), [[0.0, 0.0], [0.049, -0.049], [0.051, 0.0]]).tolist()
    [True, True, False]
    """
    p = np.asarray(xy, dtype=np.float64)
    w, h = layout.window_size
    return (np.abs(p[..., 0]) <= w / 2) & (np.abs(p[..., 1]) <= h / 2)


def white_points(layout: TargetLayout, board_id: str | None = None) -> NDArray[np.float64]:
    """World points (M, 3) of known paper white used for lighting compensation.

    Checkerboards: the centres of all white squares.  ChArUco boards (whose white squares hold
    markers): points in the quiet zone, half a square outside the board edge, opposite every
    border square.  ``board_id`` selects one board; default all boards, concatenated.

    Examples
    --------
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
    >>> lay = default_layout()
    >>> pts = white_points(lay, "TR")
    >>> pts.shape, bool(np.all(albedo_at(lay, pts) == lay.albedo_white))
    ((10, 3), True)
    """
    boards = [layout.board(board_id)] if board_id is not None else list(layout.boards)
    out = []
    for b in boards:
        if b.kind == "checker":
            out.append(b.square_centres(black=False))
            continue
        x0, x1, y0, y1 = b.bounds()
        s = b.square
        xs = x0 + (np.arange(b.cols + 1) + 0.5) * s
        ys = y1 - (np.arange(b.rows + 1) + 0.5) * s
        pts = [np.stack([xs, np.full_like(xs, y1 + s / 2)], -1),
               np.stack([xs, np.full_like(xs, y0 - s / 2)], -1),
               np.stack([np.full_like(ys, x0 - s / 2), ys], -1),
               np.stack([np.full_like(ys, x1 + s / 2), ys], -1)]
        p = np.concatenate(pts, axis=0)
        p = p[~inside_window(layout, p)]
        w, h = layout.window_size
        t = OUTLINE_MM / 1000.0 + s / 4
        near = (np.abs(p[:, 0]) <= w / 2 + t) & (np.abs(p[:, 1]) <= h / 2 + t)
        p = p[~near]
        out.append(np.concatenate([p, np.zeros((len(p), 1))], axis=1))
    return np.concatenate(out, axis=0)


# -- printed annotations ------------------------------------------------------------------------
