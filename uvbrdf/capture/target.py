r"""The printable calibration target: a sample window framed by four checkerboards.

Hui et al. (ICCV 2017), Sec. 4, "Acquisition setup and calibration": "For each view, we use the
four checker board patterns attached to the corners of the target to compute the homography. The
checker board patterns also allow us to compensate the lighting variations within each captured
image."  This module defines that target: its geometry (:class:`TargetLayout`), its printed
reflectance (:func:`albedo_at`, used by the simulator to render it analytically) and its printable
files (:func:`write_target`: PDF at exact physical size, PNG at print scale and the layout JSON).

World frame
-----------
The target plane is :math:`z = 0`; the origin is the centre of the sample window (which is also
the centre of the paper); :math:`x` runs along the paper width (left to right), :math:`y` along the
paper height (bottom to top) and :math:`+z` points out of the paper towards the camera.  Metres
in the code, millimetres in the JSON file and on the command line.

Boards
------
Two boards sit above the window (``TL`` at its left end, ``TR`` at its right end) and two below
(``BL``, ``BR``), separated from the window and from each other by at least one square of white
paper (the quiet zone the detector needs; the sample itself may be dark).  Each board has a
distinct inner-corner pattern ``(cols, rows)`` -- distinct as unordered pairs, so that a board is
identified by its pattern whatever the photo's rotation -- and ``cols + rows`` odd, so that the
board's outer corner squares differ in colour and a 180-degree rotation is distinguishable even
for a board seen alone.  Squares are indexed ``(a, b)`` with ``a = 0..cols`` from the left and
``b = 0..rows`` from the top; square ``(a, b)`` is black when ``a + b`` is even (every board's
top-left square is black).

Canonical corner order
----------------------
Inner corner ``(i, j)``, ``i = 0..cols-1`` along :math:`+x`, ``j = 0..rows-1`` along :math:`-y`
(top to bottom of the page), has index ``k = j * cols + i`` and world position
``(x_left + (i + 1) s, y_top - (j + 1) s, 0)``: rows then columns, starting at the top-left inner
corner as seen on the upright printed page.  This is also the order of ChArUco corner ids.

Printed reflectance
-------------------
Paper white ``0.85`` and ink black ``0.04`` (diffuse albedo, documented defaults stored in the
layout).  The window is outlined by a thin ink line just outside it (a guide for placing the
sample).  The printed files (:func:`write_target`) also carry a title, an orientation mark
(an arrow pointing to the top of the page, "TOP"), "print at 100 %" with a millimetre scale
bar to check the print with a ruler, and each board's id and pattern beside it
(:func:`render_annotations`); they lie outside :func:`annotation_keepout` (every board and the
window grown by 1.5 squares), so :func:`albedo_at`, which the detector, the lighting
compensation and the simulator rely on, does not model them.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.common.colour import write_png
from uvbrdf.errors import UvbrdfError

__all__ = [
    "TARGET_FORMAT",
    "PAPER_SIZES_MM",
    "Board",
    "TargetLayout",
    "default_layout",
    "albedo_at",
    "inside_window",
    "white_points",
    "render_target",
    "render_annotations",
    "annotation_keepout",
    "write_target",
]

TARGET_FORMAT = "uvbrdf-target/1"

#: Paper sizes (width, height) in millimetres, portrait.
PAPER_SIZES_MM: dict[str, tuple[float, float]] = {
    "A4": (210.0, 297.0),
    "Letter": (215.9, 279.4),
    "A5": (148.0, 210.0),
}

#: Inner-corner patterns (cols, rows) of the four boards: distinct unordered pairs, cols+rows odd.
DEFAULT_PATTERNS: dict[str, tuple[int, int]] = {
    "TL": (5, 4),
    "TR": (4, 3),
    "BL": (3, 6),
    "BR": (6, 5),
}

#: Default (window side, square side) in mm per paper.
_DEFAULT_SIZES_MM: dict[str, tuple[float, float]] = {
    "A4": (100.0, 7.0),
    "Letter": (100.0, 7.0),
    "A5": (80.0, 6.0),
}

PRINT_MARGIN_MM = 5.0  # unprintable border most printers leave
OUTLINE_MM = 0.4  # width of the window's guide line
CHARUCO_DICTIONARY = "DICT_6X6_250"


@dataclass(frozen=True)
class Board:
    """One checkerboard (or ChArUco board) of the target.

    Parameters
    ----------
    id : str
        Name, e.g. ``"TL"``.
    cols, rows : int
        Inner corners along :math:`x` and along :math:`y` (the board has ``cols + 1`` by
        ``rows + 1`` squares).
    square : float
        Square side in metres.
    origin : (float, float)
        World :math:`(x, y)` of the board's top-left outer corner (metres).
    kind : str
        ``"checker"`` or ``"charuco"``.
    marker : float
        ChArUco marker side in metres (0 for a plain checkerboard).
    first_marker_id : int
        ChArUco: id of the first marker (markers are numbered row-major over white squares).

    Examples
    --------
    >>> b = Board("TL", 5, 4, 0.007, (-0.05, 0.092))
    >>> b.corners().shape, np.round(b.corners()[0] * 1000, 3).tolist()
    ((20, 3), [-43.0, 85.0, 0.0])
    """

    id: str
    cols: int
    rows: int
    square: float
    origin: tuple[float, float]
    kind: str = "checker"
    marker: float = 0.0
    first_marker_id: int = 0

    def __post_init__(self) -> None:
        # lengths are kept on a 1 nm grid so that a JSON round trip (mm, 6 decimals) is exact
        object.__setattr__(self, "square", _nm(self.square))
        object.__setattr__(self, "marker", _nm(self.marker))
        object.__setattr__(self, "origin", (_nm(self.origin[0]), _nm(self.origin[1])))
        object.__setattr__(self, "cols", int(self.cols))
        object.__setattr__(self, "rows", int(self.rows))

    @property
    def pattern(self) -> tuple[int, int]:
        """Inner-corner pattern ``(cols, rows)`` as passed to the detector."""
        return (self.cols, self.rows)

    @property
    def n_corners(self) -> int:
        return self.cols * self.rows

    @property
    def width(self) -> float:
        """Outer width (metres) = ``(cols + 1) * square``."""
        return (self.cols + 1) * self.square

    @property
    def height(self) -> float:
        """Outer height (metres) = ``(rows + 1) * square``."""
        return (self.rows + 1) * self.square

    @property
    def n_markers(self) -> int:
        """Number of ChArUco markers (white squares) of the board."""
        return ((self.cols + 1) * (self.rows + 1)) // 2

    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the board's outer edge (metres)."""
        x0, y1 = self.origin
        return (x0, x0 + self.width, y1 - self.height, y1)

    def corners(self) -> NDArray[np.float64]:
        """World coordinates (N, 3) of the inner corners in the canonical order (module doc)."""
        j, i = np.mgrid[0 : self.rows, 0 : self.cols]
        x = self.origin[0] + (i.ravel() + 1) * self.square
        y = self.origin[1] - (j.ravel() + 1) * self.square
        return np.stack([x, y, np.zeros_like(x)], axis=-1).astype(np.float64)

    def square_centres(self, black: bool) -> NDArray[np.float64]:
        """World centres (M, 3) of the board's black (``black=True``) or white squares."""
        b, a = np.mgrid[0 : self.rows + 1, 0 : self.cols + 1]
        sel = ((a + b) % 2 == 0) == black
        x = self.origin[0] + (a[sel] + 0.5) * self.square
        y = self.origin[1] - (b[sel] + 0.5) * self.square
        return np.stack([x, y, np.zeros_like(x)], axis=-1).astype(np.float64)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict in millimetres (includes the corners, for people and other tools)."""
        d: dict[str, Any] = {
            "id": self.id,
            "kind": self.kind,
            "pattern": [self.cols, self.rows],
            "square_mm": _mm(self.square),
            "origin_mm": [_mm(self.origin[0]), _mm(self.origin[1])],
        }
        if self.kind == "charuco":
            d["marker_mm"] = _mm(self.marker)
            d["dictionary"] = CHARUCO_DICTIONARY
            d["first_marker_id"] = int(self.first_marker_id)
        d["corners_mm"] = [[_mm(x), _mm(y)] for x, y, _ in self.corners()]
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any], source: str = "target") -> Board:
        """Inverse of :meth:`to_json`, validating every field."""
        bid = d.get("id", "?") if isinstance(d, dict) else "?"
        where = f"{source}: board {bid!r}"
        if not isinstance(d, dict):
            raise UvbrdfError(f"{source}: each entry of 'boards' must be an object, got {d!r}")
        try:
            cols, rows = (int(v) for v in d["pattern"])
            square = float(d["square_mm"]) / 1000.0
            ox, oy = (float(v) / 1000.0 for v in d["origin_mm"])
        except KeyError as e:
            raise UvbrdfError(f"{where}: missing field {e}; see uvbrdf.capture.target docs") from e
        except (TypeError, ValueError) as e:
            raise UvbrdfError(f"{where}: bad 'pattern'/'square_mm'/'origin_mm' ({e})") from e
        kind = str(d.get("kind", "checker"))
        if kind not in ("checker", "charuco"):
            raise UvbrdfError(f"{where}: kind must be 'checker' or 'charuco', got {kind!r}")
        if cols < 2 or rows < 2 or not square > 0:
            raise UvbrdfError(f"{where}: need pattern >= (2, 2) and square_mm > 0")
        marker, first = 0.0, 0
        if kind == "charuco":
            if d.get("dictionary", CHARUCO_DICTIONARY) != CHARUCO_DICTIONARY:
                raise UvbrdfError(f"{where}: only dictionary {CHARUCO_DICTIONARY} is supported")
            try:
                marker = float(d["marker_mm"]) / 1000.0
                first = int(d.get("first_marker_id", 0))
            except (KeyError, TypeError, ValueError) as e:
                raise UvbrdfError(f"{where}: ChArUco board needs a numeric 'marker_mm'") from e
            if not 0 < marker < square:
                raise UvbrdfError(f"{where}: need 0 < marker_mm < square_mm")
        board = cls(str(d["id"]), cols, rows, square, (ox, oy), kind, marker, first)
        if "corners_mm" in d:
            got = np.asarray(d["corners_mm"], dtype=float)
            want = board.corners()[:, :2] * 1000.0
            if got.shape != want.shape or np.max(np.abs(got - want)) > 1e-3:
                raise UvbrdfError(
                    f"{where}: 'corners_mm' disagree with pattern/square_mm/origin_mm; "
                    "delete 'corners_mm' or regenerate the layout with `uvbrdf target`"
                )
        return board


@dataclass(frozen=True)
class TargetLayout:
    """Geometry and printed reflectance of the target (see the module docstring).

    Parameters
    ----------
    paper : str
        Paper name (``"A4"``, ``"Letter"``, ``"A5"`` or ``"custom"``).
    paper_size : (float, float)
        Paper width and height in metres; the paper is centred on the world origin.
    window_size : (float, float)
        Sample window width and height in metres, centred on the origin.
    boards : tuple of Board
        The four boards.
    albedo_white, albedo_black : float
        Diffuse reflectance of the paper and of the ink.

    Examples
    --------
    >>> lay = default_layout("A4")
    >>> [b.id for b in lay.boards], [b.pattern for b in lay.boards]
    (['TL', 'TR', 'BL', 'BR'], [(5, 4), (4, 3), (3, 6), (6, 5)])
    >>> TargetLayout.from_json(lay.to_json()) == lay
    True
    """

    paper: str
    paper_size: tuple[float, float]
    window_size: tuple[float, float]
    boards: tuple[Board, ...]
    albedo_white: float = 0.85
    albedo_black: float = 0.04
    meta: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "paper_size", (_nm(self.paper_size[0]), _nm(self.paper_size[1])))
        object.__setattr__(self, "window_size",
                           (_nm(self.window_size[0]), _nm(self.window_size[1])))
        object.__setattr__(self, "boards", tuple(self.boards))

    def board(self, board_id: str) -> Board:
        """The board named ``board_id`` (raises :class:`UvbrdfError` naming the known ids)."""
        for b in self.boards:
            if b.id == board_id:
                return b
        raise UvbrdfError(f"target has no board {board_id!r}; boards are {self.board_ids}")

    @property
    def board_ids(self) -> list[str]:
        return [b.id for b in self.boards]

    @property
    def is_charuco(self) -> bool:
        return any(b.kind == "charuco" for b in self.boards)

    def all_corners(self) -> NDArray[np.float64]:
        """World corners of all boards, concatenated in board order (N, 3)."""
        return np.concatenate([b.corners() for b in self.boards], axis=0)

    def extent(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` enclosing the window and all boards (metres)."""
        bx = [b.bounds() for b in self.boards]
        w, h = self.window_size
        return (
            min([-w / 2] + [b[0] for b in bx]),
            max([w / 2] + [b[1] for b in bx]),
            min([-h / 2] + [b[2] for b in bx]),
            max([h / 2] + [b[3] for b in bx]),
        )

    # -- JSON ---------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (millimetres) tagged ``"format": "uvbrdf-target/1"``."""
        return {
            "format": TARGET_FORMAT,
            "paper": self.paper,
            "paper_mm": [_mm(self.paper_size[0]), _mm(self.paper_size[1])],
            "window_mm": [_mm(self.window_size[0]), _mm(self.window_size[1])],
            "albedo": {"white": self.albedo_white, "black": self.albedo_black},
            "frame": "origin at window centre; x right, y up, z towards camera; mm",
            "corner_order": "row-major from the top-left inner corner: index j*cols+i, "
            "x = left+(i+1)*square, y = top-(j+1)*square",
            "boards": [b.to_json() for b in self.boards],
        }

    @classmethod
    def from_json(cls, d: dict[str, Any], source: str = "target") -> TargetLayout:
        """Parse and validate a layout dict; errors name ``source`` and the bad field."""
        if not isinstance(d, dict):
            raise UvbrdfError(f"{source}: a target layout must be a JSON object")
        if d.get("format") != TARGET_FORMAT:
            raise UvbrdfError(
                f"{source}: format is {d.get('format')!r}, expected {TARGET_FORMAT!r}; "
                "write the layout with `uvbrdf target`"
            )
        try:
            pw, ph = (float(v) / 1000.0 for v in d["paper_mm"])
            ww, wh = (float(v) / 1000.0 for v in d["window_mm"])
            boards_json = d["boards"]
        except KeyError as e:
            raise UvbrdfError(f"{source}: missing field {e}") from e
        except (TypeError, ValueError) as e:
            raise UvbrdfError(f"{source}: 'paper_mm'/'window_mm' must be two numbers ({e})") from e
        if not isinstance(boards_json, list) or not boards_json:
            raise UvbrdfError(f"{source}: 'boards' must be a non-empty list")
        boards = tuple(Board.from_json(b, source) for b in boards_json)
        alb = d.get("albedo", {})
        try:
            white = float(alb.get("white", 0.85))
            black = float(alb.get("black", 0.04))
        except (AttributeError, TypeError, ValueError) as e:
            raise UvbrdfError(f"{source}: 'albedo' must be {{'white': x, 'black': y}}") from e
        lay = cls(str(d.get("paper", "custom")), (pw, ph), (ww, wh), boards, white, black)
        validate_layout(lay, source)
        return lay

    def save(self, path: str | Path) -> Path:
        """Write the layout JSON (atomically: temporary name, then rename)."""
        path = Path(path)
        _atomic_write_text(path, json.dumps(self.to_json(), indent=1) + "\n")
        return path

    @classmethod
    def load(cls, path: str | Path) -> TargetLayout:
        """Read a layout JSON written by :meth:`save` (clear errors naming the file)."""
        path = Path(path)
        if not path.is_file():
            raise UvbrdfError(f"{path}: no such target layout; write one with `uvbrdf target`")
        try:
            d = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise UvbrdfError(f"{path}: not valid JSON ({e})") from e
        return cls.from_json(d, str(path))


def validate_layout(layout: TargetLayout, source: str = "target") -> None:
    """Check identifiability and fit: distinct patterns, no overlaps, everything on the paper.

    Raises :class:`UvbrdfError` naming the first problem.

    Examples
    --------
    >>> validate_layout(default_layout("Letter"))
    """
    ids = layout.board_ids
    if len(set(ids)) != len(ids):
        raise UvbrdfError(f"{source}: board ids must be distinct, got {ids}")
    pats = [tuple(sorted(b.pattern)) for b in layout.boards]
    if len(set(pats)) != len(pats) and not all(b.kind == "charuco" for b in layout.boards):
        raise UvbrdfError(
            f"{source}: board patterns {[b.pattern for b in layout.boards]} are not distinct "
            "(as unordered pairs), so boards could not be told apart in a rotated photo"
        )
    for b in layout.boards:
        if b.cols == b.rows:
            raise UvbrdfError(f"{source}: board {b.id!r} is square ({b.pattern}); use cols != rows")
    w, h = layout.window_size
    boxes = [(b.id, b.bounds()) for b in layout.boards]
    boxes.append(("window", (-w / 2, w / 2, -h / 2, h / 2)))
    gap = min(b.square for b in layout.boards)
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            (na, a), (nb, bb) = boxes[i], boxes[j]
            sep = max(bb[0] - a[1], a[0] - bb[1], bb[2] - a[3], a[2] - bb[3])
            if sep < gap * 0.999:
                raise UvbrdfError(
                    f"{source}: {na} and {nb} are closer than one square ({sep * 1000:.1f} mm); "
                    "use a larger window (--window-mm) or smaller squares"
                )
    x0, x1, y0, y1 = layout.extent()
    pw, ph = layout.paper_size
    quiet = max(b.square for b in layout.boards)
    margin = PRINT_MARGIN_MM / 1000.0 + quiet
    if min(x0 + pw / 2, pw / 2 - x1, y0 + ph / 2, ph / 2 - y1) < margin:
        raise UvbrdfError(
            f"{source}: the boards and window ({(x1 - x0) * 1000:.0f} x {(y1 - y0) * 1000:.0f} mm)"
            f" do not fit on {layout.paper} paper with {PRINT_MARGIN_MM:.0f} mm print margins and"
            " a one-square quiet zone; choose a smaller --window-mm or a larger paper"
        )


def default_layout(
    paper: str = "A4",
    window_mm: tuple[float, float] | None = None,
    square_mm: float | None = None,
    charuco: bool = False,
    marker_ratio: float = 0.75,
) -> TargetLayout:
    """The default four-board target for a paper size.

    A4 and Letter: a 100 x 100 mm window and 7 mm squares (8.75 px per square at 40 cm with a
    640-pixel-wide, 65-degree camera); A5: 80 x 80 mm and 6 mm squares.  Boards ``TL``/``TR``
    sit one square above the window at its left/right ends, ``BL``/``BR`` one square below.

    Parameters
    ----------
    paper : {"A4", "Letter", "A5"}
    window_mm : (float, float), optional
        Sample window width and height in mm (default per paper).
    square_mm : float, optional
        Square side in mm (default per paper).
    charuco : bool
        Make ChArUco boards (DICT_6X6_250, markers ``marker_ratio`` of a square) instead of
        plain checkerboards; they survive partial occlusion.
    marker_ratio : float
        ChArUco marker side / square side.

    Examples
    --------
    >>> lay = default_layout("A5")
    >>> [round(v * 1000) for v in lay.window_size], round(lay.boards[0].square * 1000)
    ([80, 80], 6)
    >>> lay.board("BR").origin[1] * 1000 < -40
    True
    """
    if paper not in PAPER_SIZES_MM:
        raise UvbrdfError(f"paper {paper!r} is unknown; choose one of {sorted(PAPER_SIZES_MM)}")
    win_d, sq_d = _DEFAULT_SIZES_MM[paper]
    ww, wh = window_mm if window_mm is not None else (win_d, win_d)
    sq = float(square_mm if square_mm is not None else sq_d)
    if not (ww > 0 and wh > 0 and sq > 0):
        raise UvbrdfError(f"window_mm {window_mm} and square_mm {square_mm} must be positive")
    w, h, s = ww / 1000.0, wh / 1000.0, sq / 1000.0
    kind = "charuco" if charuco else "checker"
    marker = s * marker_ratio if charuco else 0.0
    boards = []
    first = 0
    for bid, (c, r) in DEFAULT_PATTERNS.items():
        bw, bh = (c + 1) * s, (r + 1) * s
        x0 = -w / 2 if bid.endswith("L") else w / 2 - bw
        y_top = h / 2 + s + bh if bid.startswith("T") else -h / 2 - s
        b = Board(bid, c, r, s, (x0, y_top), kind, marker, first if charuco else 0)
        first += b.n_markers
        boards.append(b)
    lay = TargetLayout(paper, tuple(v / 1000.0 for v in PAPER_SIZES_MM[paper]), (w, h),
                       tuple(boards))
    validate_layout(lay, f"default_layout({paper!r})")
    return lay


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
    >>> b = default_layout(charuco=True).board("TR")
    >>> cb = charuco_board(b)
    >>> cb.getChessboardSize(), len(cb.getIds()), int(cb.getIds()[0])
    ((5, 4), 10, 15)
    """
    if b.kind != "charuco":
        raise UvbrdfError(f"board {b.id!r} is a plain checkerboard, not ChArUco")
    return _charuco_cv_board(b)


def _charuco_bitmap(b: Board, px_per_square: int = 64) -> NDArray[np.uint8]:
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
            bmp = _charuco_bitmap(b, pps)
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
#: Clearance (in squares) kept free of annotations around every board and around the window.
ANNOTATION_CLEARANCE_SQUARES = 1.5
_PT_MM = 25.4 / 72.0  # one typographic point in mm


def annotation_keepout(layout: TargetLayout) -> list[tuple[float, float, float, float]]:
    """Boxes ``(x_min, x_max, y_min, y_max)`` (metres) that annotations must not touch.

    Every board and the window (with its guide line), each grown by
    :data:`ANNOTATION_CLEARANCE_SQUARES` squares: the boards' quiet zones (which the detector
    and the ChArUco lighting points use) and the sample stay clear.

    Examples
    --------
    >>> boxes = annotation_keepout(default_layout())
    >>> len(boxes), [round(v * 1000, 1) for v in boxes[-1]]
    (5, [-60.9, 60.9, -60.9, 60.9])
    """
    c = ANNOTATION_CLEARANCE_SQUARES * max(b.square for b in layout.boards)
    out = [(x0 - c, x1 + c, y0 - c, y1 + c) for x0, x1, y0, y1 in
           (b.bounds() for b in layout.boards)]
    w, h = layout.window_size
    t = OUTLINE_MM / 1000.0 + c
    out.append((-w / 2 - t, w / 2 + t, -h / 2 - t, h / 2 + t))
    return out


def _scale_bar_mm(usable_mm: float) -> int:
    for n in (100, 50, 40, 30, 20, 10):
        if n <= usable_mm:
            return n
    return 0


def _annotations(layout: TargetLayout) -> list[dict[str, Any]]:
    """The printed annotations, in page millimetres (origin at the window centre, y up).

    Title and subtitle above the top boards; the orientation mark (an arrow with "TOP") at the
    top left; "print at 100 %" and a millimetre scale bar below the bottom boards (or, when
    there is no room there, upright along the left of the window); each board's
    id and pattern beside it, on the side away from the window.  An element whose free band is
    too small for it is left out.
    """
    mm = 1000.0
    pw, ph = (v * mm for v in layout.paper_size)
    m = PRINT_MARGIN_MM
    x0, x1, y0, y1 = (v * mm for v in layout.extent())
    c = ANNOTATION_CLEARANCE_SQUARES * max(b.square for b in layout.boards) * mm
    top = (y1 + c, ph / 2 - m)  # free band above the boards
    bottom = (-ph / 2 + m, y0 - c)  # and below them
    el: list[dict[str, Any]] = []
    w, h = (v * mm for v in layout.window_size)
    sq = layout.boards[0].square * mm
    band = top[1] - top[0]
    if band >= 8:
        arrow = min(band * 0.6, 14.0)
        ax0 = -pw / 2 + m + 2
        el.append({"kind": "arrow", "x": ax0 + arrow / 3, "y0": top[1] - arrow,
                   "y1": top[1] - 1, "w": arrow / 1.5})
        el.append({"kind": "text", "x": ax0 + arrow / 1.5 + 2, "y": top[1] - arrow / 2,
                   "s": "TOP", "size": min(10.0, arrow / 1.6 / _PT_MM), "ha": "left",
                   "va": "center", "weight": "bold"})
        t = min(16.0, 0.55 * band / 1.6 / _PT_MM)
        yc = (top[0] + top[1]) / 2
        el.append({"kind": "text", "x": 0.0, "y": yc + 0.15 * t * _PT_MM,
                   "s": "uvbrdf reflectance target", "size": t, "ha": "center",
                   "va": "bottom", "weight": "bold"})
        kind = "ChArUco (DICT_6X6_250)" if layout.is_charuco else "checkerboard"
        el.append({"kind": "text", "x": 0.0, "y": yc - 0.15 * t * _PT_MM,
                   "s": f"{layout.paper} | sample window {w:.0f} x {h:.0f} mm | {kind} "
                        f"squares {sq:g} mm", "size": 0.55 * t, "ha": "center", "va": "top"})
    band = bottom[1] - bottom[0]
    bar = _scale_bar_mm(min(pw - 2 * m - 20, 100.0))
    side = (-pw / 2 + m, x0 - c)  # free band left of the boards and the window
    if band >= 12 and bar:  # below the bottom boards
        t = min(9.0, 0.3 * band / 1.4 / _PT_MM)
        ytxt = bottom[1] - 1
        el.append({"kind": "text", "x": 0.0, "y": ytxt, "size": t, "ha": "center", "va": "top",
                   "weight": "bold",
                   "s": f"PRINT AT 100 % (actual size, no fit to page): the bar below must "
                        f"measure {bar} mm"})
        ybar = ytxt - 1.6 * t * _PT_MM - 4
        el.append({"kind": "scale", "x0": -bar / 2, "length": bar, "y": ybar,
                   "size": 0.8 * t, "vertical": False})
    elif side[1] - side[0] >= 12:  # else upright along the left of the window
        bar = _scale_bar_mm(h - 10)
        if bar:
            t = min(6.0, (side[1] - side[0]) / 6 / _PT_MM)
            xb = side[0] + 0.45 * (side[1] - side[0])
            el.append({"kind": "scale", "x0": xb, "length": bar, "y": -bar / 2,
                       "size": t, "vertical": True})
            el.append({"kind": "text", "x": xb + 4.5, "y": 0.0, "size": t, "ha": "left",
                       "va": "center", "weight": "bold", "rotation": 90,
                       "s": f"PRINT AT 100 % (no fit to page): this bar = {bar} mm"})
    for b in layout.boards:
        bx0, bx1, by0, by1 = (v * mm for v in b.bounds())
        left = (bx0 + bx1) / 2 < 0
        free = (bx0 - c) - (-pw / 2 + m) if left else (pw / 2 - m) - (bx1 + c)
        if free < 6:
            continue
        size = min(8.0, free / 4.5 / _PT_MM)
        el.append({"kind": "text", "x": bx0 - c if left else bx1 + c, "y": (by0 + by1) / 2,
                   "s": f"{b.id}\n{b.cols}x{b.rows}", "size": size,
                   "ha": "right" if left else "left", "va": "center", "weight": "bold"})
    return el


def _draw_annotations(ax: Any, layout: TargetLayout) -> None:
    """Draw :func:`_annotations` on a matplotlib axes in page millimetres."""
    from matplotlib.patches import Polygon, Rectangle

    for e in _annotations(layout):
        if e["kind"] == "text":
            ax.text(e["x"], e["y"], e["s"], ha=e["ha"], va=e["va"], fontsize=e["size"],
                    fontweight=e.get("weight", "normal"), color="black",
                    multialignment="center", linespacing=1.1, rotation=e.get("rotation", 0))
        elif e["kind"] == "arrow":
            x, y0, y1, w = e["x"], e["y0"], e["y1"], e["w"]
            head = (y1 - y0) * 0.45
            ax.add_patch(Polygon([(x - w / 2, y1 - head), (x, y1), (x + w / 2, y1 - head)],
                                 closed=True, facecolor="black", edgecolor="none"))
            ax.add_patch(Rectangle((x - w / 8, y0), w / 4, y1 - y0 - head, facecolor="black",
                                   edgecolor="none"))
        elif e["kind"] == "scale":
            n, lw = int(e["length"]), 0.2 / _PT_MM  # 0.2 mm lines, in points
            v = e["vertical"]

            def xy(a: float, b: float, e: dict[str, Any] = e, v: bool = v) -> tuple[float, float]:
                # a along the bar from its start, b across it (ticks on the +b side)
                return (e["x0"] + b, e["y"] + a) if v else (e["x0"] + a, e["y"] + b)

            p0, p1 = xy(0, -0.1), xy(n, 0.1)
            ax.add_patch(Rectangle(p0, p1[0] - p0[0], p1[1] - p0[1], facecolor="black",
                                   edgecolor="none"))
            for i in range(n + 1):
                tick = 3.0 if i % 10 == 0 else (2.0 if i % 5 == 0 else 1.2)
                (xa, ya), (xb, yb) = xy(i, 0), xy(i, tick)
                ax.plot([xa, xb], [ya, yb], color="black", linewidth=lw, solid_capstyle="butt")
                if i % 10 == 0:
                    tx, ty = xy(i, -0.8)
                    ax.text(tx, ty, f"{i}", ha="right" if v else "center",
                            va="center" if v else "top", fontsize=e["size"])
            tx, ty = xy(n + 2, 0)
            ax.text(tx, ty, "mm", ha="center" if v else "left", va="bottom" if v else "center",
                    fontsize=e["size"])


def render_annotations(layout: TargetLayout, dpi: float = 300.0) -> NDArray[np.uint8]:
    """The printed annotations alone, rasterised at print scale (255 = paper, 0 = ink).

    Same page raster as :func:`render_target` (row 0 at the top).  :func:`albedo_at` does not
    model them: they lie outside :func:`annotation_keepout`, so neither the board detector nor
    the lighting compensation nor the simulator's sample window sees them.

    Examples
    --------
    >>> lay = default_layout("A5")
    >>> img = render_annotations(lay, dpi=50)
    >>> img.shape == render_target(lay, dpi=50).shape, int(img.min()) < 128
    (True, True)
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    pw, ph = layout.paper_size
    px = 0.0254 / dpi
    wpx, hpx = int(round(pw / px)), int(round(ph / px))
    fig = Figure(figsize=(wpx / dpi, hpx / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(-pw / 2 * 1000, pw / 2 * 1000)
    ax.set_ylim(-ph / 2 * 1000, ph / 2 * 1000)
    ax.set_axis_off()
    _draw_annotations(ax, layout)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    g = rgba[..., :3].mean(axis=-1)
    return np.round(g).astype(np.uint8)[:hpx, :wpx]


# -- printable files ---------------------------------------------------------------------------
def render_target(layout: TargetLayout, dpi: float = 300.0, supersample: int = 1) -> NDArray:
    """Rasterise the whole page at print scale.

    Parameters
    ----------
    layout : TargetLayout
    dpi : float
        Dots per inch; the image is ``paper_size / 25.4 mm * dpi`` pixels.
    supersample : int
        Sub-samples per pixel side (antialiasing).

    Returns
    -------
    (H, W) uint8
        255 = paper, 0 = ink (intermediate values at antialiased edges), row 0 at the top of the
        page.  The printed reflectance is ``black + (white - black) * image / 255``.

    Examples
    --------
    >>> img = render_target(default_layout("A5"), dpi=50)
    >>> img.shape, img.dtype, int(img.min()), int(img.max())
    ((413, 291), dtype('uint8'), 0, 255)
    """
    if not dpi > 0 or supersample < 1:
        raise UvbrdfError(f"render_target: need dpi > 0 and supersample >= 1, got {dpi}, "
                          f"{supersample}")
    pw, ph = layout.paper_size
    px = 0.0254 / dpi
    wpx, hpx = int(round(pw / px)), int(round(ph / px))
    acc = np.zeros((hpx, wpx), dtype=np.float64)
    ss = int(supersample)
    cols = (np.arange(wpx)[None, :] + 0.0)
    rows = (np.arange(hpx)[:, None] + 0.0)
    for sy in range(ss):
        for sx in range(ss):
            x = -pw / 2 + (cols + (sx + 0.5) / ss) * (pw / wpx)
            y = ph / 2 - (rows + (sy + 0.5) / ss) * (ph / hpx)
            xx, yy = np.broadcast_arrays(x, y)
            a = albedo_at(layout, np.stack([xx, yy], -1))
            acc += (a - layout.albedo_black) / (layout.albedo_white - layout.albedo_black)
    img = np.clip(acc / (ss * ss), 0.0, 1.0) * 255.0
    return np.round(img).astype(np.uint8)


def write_target(
    layout: TargetLayout, out_path: str | Path, dpi: float = 300.0
) -> dict[str, Path]:
    """Write the printable target: PDF (exact physical size), PNG at ``dpi`` and the layout JSON.

    ``out_path`` names the PDF (a missing suffix becomes ``.pdf``); the PNG and JSON are written
    beside it with the same stem.  Print the PDF at 100 % ("actual size", no fit-to-page) and
    check with a ruler that a board's square measures ``square_mm``.

    Returns
    -------
    dict
        ``{"pdf": path, "png": path, "json": path}``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> out = write_target(default_layout("A5"), d / "t.pdf", dpi=40)
    >>> sorted(p.suffix for p in out.values())
    ['.json', '.pdf', '.png']
    """
    from matplotlib.figure import Figure  # no pyplot: leaves the caller's backend alone
    from matplotlib.patches import Rectangle

    if not 0 < dpi < float("inf"):
        raise UvbrdfError(f"write_target: dpi must be a positive number, got {dpi!r}")
    out_path = Path(out_path)
    if out_path.suffix.lower() != ".pdf":
        out_path = out_path.with_suffix(".pdf")
    out_path.parent.mkdir(parents=True, exist_ok=True)
    pw, ph = layout.paper_size
    mm = 1000.0
    fig = Figure(figsize=(pw / 0.0254, ph / 0.0254))
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(-pw / 2 * mm, pw / 2 * mm)
    ax.set_ylim(-ph / 2 * mm, ph / 2 * mm)
    ax.set_axis_off()
    k = {"linewidth": 0, "facecolor": "black", "edgecolor": "none", "antialiased": False}
    for b in layout.boards:
        if b.kind == "checker":
            for c in b.square_centres(black=True):
                ax.add_patch(Rectangle(((c[0] - b.square / 2) * mm, (c[1] - b.square / 2) * mm),
                                       b.square * mm, b.square * mm, **k))
        else:
            bmp = _charuco_bitmap(b, 64)
            x0, x1, y0, y1 = b.bounds()
            ax.imshow(bmp, cmap="gray", vmin=0, vmax=255, interpolation="nearest",
                      extent=(x0 * mm, x1 * mm, y0 * mm, y1 * mm))
    w, h = layout.window_size
    t = OUTLINE_MM
    ax.add_patch(Rectangle((-w / 2 * mm - t / 2, -h / 2 * mm - t / 2), w * mm + t, h * mm + t,
                           fill=False, edgecolor="black", linewidth=t / 25.4 * 72))
    _draw_annotations(ax, layout)
    ax.set_aspect("equal")

    paths = {"pdf": out_path, "png": out_path.with_suffix(".png"),
             "json": out_path.with_suffix(".json")}
    tmp_pdf = out_path.with_name(out_path.name + ".partial.pdf")
    tmp_png = paths["png"].with_name(paths["png"].name + ".partial.png")
    try:
        fig.savefig(tmp_pdf, format="pdf")
        img = np.minimum(render_target(layout, dpi=dpi), render_annotations(layout, dpi=dpi))
        write_png(tmp_png, img, dpi=dpi)
        layout.save(paths["json"])
        tmp_pdf.replace(paths["pdf"])
        tmp_png.replace(paths["png"])
    finally:                     # nothing half-written is left on failure or interrupt
        tmp_pdf.unlink(missing_ok=True)
        tmp_png.unlink(missing_ok=True)
    return paths


def _atomic_write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _nm(v: float) -> float:
    return round(float(v), 9)


def _mm(v: float) -> float:
    return round(float(v) * 1000.0, 6)


def layout_with(layout: TargetLayout, **changes: Any) -> TargetLayout:
    """A copy of ``layout`` with fields replaced (validated).

    Examples
    --------
    >>> lay = layout_with(default_layout(), albedo_white=0.9)
    >>> lay.albedo_white
    0.9
    """
    lay = replace(layout, **changes)
    validate_layout(lay)
    return lay

