"""The calibration target's geometry: boards, sample window and paper (``uvbrdf-target/1``).

Hui et al. (ICCV 2017), Sec. 4, "Acquisition setup and calibration": four checkerboards at the
corners of the target give each view's homography and the lighting compensation.  This module
holds the target as data: a :class:`Board` (inner-corner pattern, square size, position, plain
checkerboard or ChArUco), the :class:`TargetLayout` of four boards around the window on a sheet of
paper with its printed albedos (read from and saved as the layout JSON, millimetres on disk,
metres inside), its validation and the default layouts per paper size.  The frame and the corner
order are those described in :mod:`uvbrdf.capture.printed_target.target`.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.errors import UvbrdfError

__all__ = ["TARGET_FORMAT", "PAPER_SIZES_MM", "DEFAULT_PATTERNS", "PRINT_MARGIN_MM", "OUTLINE_MM",
           "CHARUCO_DICTIONARY", "Board", "TargetLayout", "validate_layout", "default_layout",
           "layout_with"]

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
            raise UvbrdfError(f"{where}: missing field {e}; see "
                              "uvbrdf.capture.printed_target.target docs") from e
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
    pw, ph = PAPER_SIZES_MM[paper]
    lay = TargetLayout(paper, (pw / 1000.0, ph / 1000.0), (w, h),
                       tuple(boards))
    validate_layout(lay, f"default_layout({paper!r})")
    return lay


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
