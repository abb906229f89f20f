r"""Calibrate a phone's camera once from photos of a board: ``uvbrdf calibrate``.

Hui et al. (ICCV 2017), Sec. 4: "the intrinsic parameters of the camera are pre-calibrated".
:func:`calibrate_camera` finds a planar board in every photo and estimates the pinhole matrix
:math:`K` and OpenCV's distortion coefficients by Zhang's method (Z. Zhang, "A flexible new
technique for camera calibration", IEEE TPAMI 22(11), 2000; ``cv2.calibrateCamera``).  The
result is written as ``intrinsics.json`` (``uvbrdf-intrinsics/1``, :func:`write_intrinsics`),
which every capture of the same phone reuses: ``uvbrdf init --intrinsics intrinsics.json`` copies
it in, or write ``"camera": {"intrinsics": "intrinsics.json"}`` in ``capture.json``
(:func:`uvbrdf.capture.files.capture_io.read_intrinsics` reads it).

Boards
------
``"checkerboard"``
    A plain chessboard, ``pattern = (cols, rows)`` *inner* corners (OpenCV's convention; the
    sample board of OpenCV's tutorials is 9 x 6), found with
    :func:`uvbrdf.capture.alignment.align.find_checkerboard`.  The square size only scales the
    poses, not the intrinsics.
``"charuco"``
    A ChArUco board, ``pattern = (columns, rows)`` of *squares* (as ``cv2.aruco.CharucoBoard``),
    square and marker sides, ArUco dictionary (default ``DICT_6X6_250``); partly hidden boards
    still give their visible corners.
``"target"``
    The four boards of the printed uvbrdf target (:mod:`uvbrdf.capture.printed_target.target`): the
    capture photos themselves can calibrate the camera, but a dedicated set of photos from many
    angles
    (board filling the frame, tilted up to about 45 degrees) calibrates better.

Photos are read with :func:`uvbrdf.capture.ingest.intake.load_photo` (EXIF orientation applied), so
the intrinsics are those of upright photos, as ``uvbrdf init`` writes them.

One camera at a time
--------------------
One set of intrinsics fits one camera, lens and image size.  Photos of different sizes, or whose
EXIF names different camera models, are refused.  Photos from two cameras of the same model and
size (a stereo rig's left and right images) are caught by their fit: the photos are split into
two candidate groups (by file-name prefix, ``left*`` / ``right*``, and by the per-view
reprojection errors' largest gap) and each group is calibrated apart; a split that lowers the
squared reprojection error far more than its nine extra parameters can (Chow's F test,
G. C. Chow, Econometrica 28(3), 1960: F > :data:`SPLIT_F`, and the joint RMS over
:data:`SPLIT_RMS_RATIO` times the split one) is refused, naming both groups and their fits.
"""

from __future__ import annotations

import datetime
import json
import os
import tempfile
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from uvbrdf.capture.files.capture_io import INTRINSICS_FORMAT, CameraModel
from uvbrdf.capture.printed_target.target_layout import TargetLayout
from uvbrdf.errors import UvbrdfError

__all__ = ["BOARDS", "Calibration", "board_views", "calibrate_camera", "write_intrinsics",
           "SPLIT_F", "SPLIT_RMS_RATIO", "split_test"]

BOARDS = ("checkerboard", "charuco", "target")

#: Chow's F statistic above which two groups of photos are taken as two cameras.
SPLIT_F = 20.0
#: ... and the ratio of the joint to the split RMS reprojection error above which it is.
SPLIT_RMS_RATIO = 1.1


@dataclass
class Calibration:
    """The result of :func:`calibrate_camera`.

    Attributes
    ----------
    camera : CameraModel
    rms_px : float
        Overall RMS reprojection error (pixels) of the kept views.
    views : list of dict
        Per kept photo: ``file``, ``corners`` (number found), ``rms_px``.
    dropped : dict
        File -> reason (board not found, too few corners, outlier).
    board : dict
        The board's description (kind, pattern, sizes), as written to the file.
    distortion : str
        ``"full"`` (k1, k2, p1, p2, k3) or ``"k1k2p"`` (k3 fixed at 0).
    extra : dict
        More fields for the file (``std_px``: 1-sigma uncertainties of fx, fy, cx, cy).
    """

    camera: CameraModel
    rms_px: float
    views: list[dict[str, Any]]
    dropped: dict[str, str]
    board: dict[str, Any]
    distortion: str = "full"
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The ``uvbrdf-intrinsics/1`` document (K, dist, width, height + the report)."""
        d: dict[str, Any] = {"format": INTRINSICS_FORMAT}
        d.update(self.camera.to_json())
        d.update({"rms_px": round(float(self.rms_px), 6), "distortion_model": self.distortion,
                  "board": self.board, "views": self.views, "dropped": self.dropped})
        d.update(self.extra)
        return d


def _expand(photos: str | Path | Sequence[str | Path]) -> list[Path]:
    from uvbrdf.capture.files.source_photos import list_photos

    items = [photos] if isinstance(photos, (str, Path)) else list(photos)
    out: list[Path] = []
    for it in items:
        p = Path(it)
        if p.is_dir():
            out.extend(list_photos(p))
        elif p.is_file():
            out.append(p)
        else:
            raise UvbrdfError(f"{p}: no such photo or folder")
    if not out:
        raise UvbrdfError(f"{items[0] if items else 'photos'}: no photos to calibrate from "
                          "(JPEG, HEIC/HEIF, DNG, PNG or TIFF)")
    return out


def _checker_object(cols: int, rows: int, square: float) -> NDArray[np.float64]:
    j, i = np.mgrid[0:rows, 0:cols]
    return np.c_[i.ravel() * square, j.ravel() * square, np.zeros(cols * rows)]


def board_views(
    photos: str | Path | Sequence[str | Path],
    board: str = "checkerboard",
    *,
    pattern: tuple[int, int] | None = None,
    square_m: float | None = None,
    marker_m: float | None = None,
    dictionary: str = "DICT_6X6_250",
    layout: TargetLayout | None = None,
    min_corners: int = 8,
    progress: bool = True,
) -> tuple[list[tuple[Path, NDArray[np.float64], NDArray[np.float64]]], dict[str, str],
           tuple[int, int], dict[str, Any]]:
    """Board correspondences in every photo: ``[(file, object (N, 3), image (N, 2))]``.

    Returns the views, the dropped files with reasons, the image size ``(width, height)`` and
    the board's description.  See :func:`calibrate_camera` for the parameters.

    Examples
    --------
    >>> # see tests/test_calibrate.py (OpenCV's real checkerboard and ChArUco photos)
    """
    import cv2

    from uvbrdf.capture.alignment.detect import detect_boards, find_checkerboard, to_gray8
    from uvbrdf.capture.files.source_photos import load_photo
    from uvbrdf.common.progress import progress_bar

    if board not in BOARDS:
        raise UvbrdfError(f"board must be one of {', '.join(BOARDS)}, got {board!r}")
    files = _expand(photos)
    desc: dict[str, Any] = {"kind": board}
    if board in ("checkerboard", "charuco"):
        if pattern is None:
            what = "inner corners" if board == "checkerboard" else "squares"
            raise UvbrdfError(f"--pattern COLS ROWS ({what}) is needed for a {board} board")
        cols, rows = (int(v) for v in pattern)
        if cols < 2 or rows < 2:
            raise UvbrdfError(f"--pattern must be at least 2 2, got {cols} {rows}")
        desc["pattern"] = [cols, rows]
    if board == "checkerboard":
        s = 1e-3 if square_m is None else float(square_m)
        if not s > 0:
            raise UvbrdfError(f"square size must be positive, got {square_m}")
        desc.update({"pattern_of": "inner corners", "square_mm": round(s * 1e3, 6)})
        obj0 = _checker_object(cols, rows, s)
    elif board == "charuco":
        if square_m is None or marker_m is None:
            raise UvbrdfError("a ChArUco board needs --square-mm and --marker-mm")
        if not 0 < marker_m < square_m:
            raise UvbrdfError(f"need 0 < marker ({marker_m * 1e3:g} mm) < square "
                              f"({square_m * 1e3:g} mm)")
        if not hasattr(cv2.aruco, dictionary):
            raise UvbrdfError(f"unknown ArUco dictionary {dictionary!r} (e.g. DICT_6X6_250)")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
        cb = cv2.aruco.CharucoBoard((cols, rows), float(square_m), float(marker_m), d)
        det = cv2.aruco.CharucoDetector(cb)
        desc.update({"pattern_of": "squares", "square_mm": round(square_m * 1e3, 6),
                     "marker_mm": round(marker_m * 1e3, 6), "dictionary": dictionary})
    else:
        if layout is None:
            raise UvbrdfError("board 'target' needs the target layout (--target target.json)")
        desc.update({"paper": layout.paper, "boards": layout.board_ids})
    views = []
    dropped: dict[str, str] = {}
    sizes: dict[tuple[int, int], str] = {}
    models: dict[str, str] = {}
    for f in progress_bar(files, len(files), "finding boards", progress, leave=False):
        ph = load_photo(f)
        model = " ".join(str(ph.exif.get(k, "")).strip() for k in ("make", "model")).strip()
        if model:
            models.setdefault(model, f.name)
            if len(models) > 1:
                listed = "; ".join(f"{n} is from {m}" for m, n in models.items())
                raise UvbrdfError(f"photos come from different cameras ({listed}, by their "
                                  "EXIF); calibrate one camera at a time")
        sizes.setdefault(ph.size, f.name)
        if len(sizes) > 1:
            listed = "; ".join(f"{n} is {w}x{h}" for (w, h), n in sizes.items())
            raise UvbrdfError(f"photos have different sizes ({listed}); calibrate one camera "
                              "and one image size (and orientation) at a time")
        assert ph.image is not None
        g = to_gray8(ph.image, linear=ph.image.dtype == np.uint16)
        if board == "checkerboard":
            c = find_checkerboard(g, (cols, rows))
            if c is None:
                dropped[f.name] = f"no {cols}x{rows} checkerboard found"
                continue
            obj, img = obj0, c
        elif board == "charuco":
            corners, ids, _mc, _mids = det.detectBoard(g)
            n = 0 if ids is None else len(ids)
            if n < min_corners:
                dropped[f.name] = f"{n} ChArUco corners found (need >= {min_corners})"
                continue
            o, i = cb.matchImagePoints(cast(Sequence[NDArray[Any]], corners), ids)
            obj, img = o.reshape(-1, 3).astype(np.float64), i.reshape(-1, 2).astype(np.float64)
        else:
            assert layout is not None  # checked above, for board 'target'
            found = detect_boards(ph.image, layout)
            if not found:
                dropped[f.name] = "no board of the target found"
                continue
            obj = np.concatenate([b.object_points for b in found.values()])
            img = np.concatenate([b.image_points for b in found.values()])
        views.append((f, obj, img))
    (w, h), = sizes.keys()
    return views, dropped, (w, h), desc


def calibrate_camera(
    photos: str | Path | Sequence[str | Path],
    board: str = "checkerboard",
    *,
    pattern: tuple[int, int] | None = None,
    square_m: float | None = None,
    marker_m: float | None = None,
    dictionary: str = "DICT_6X6_250",
    layout: TargetLayout | None = None,
    distortion: str = "full",
    min_views: int = 3,
    outlier_factor: float = 3.0,
    max_focal_std: float = 0.02,
    progress: bool = True,
) -> Calibration:
    """Intrinsics from photos of a planar board (Zhang 2000, ``cv2.calibrateCamera``).

    Parameters
    ----------
    photos : folder, file or sequence of them
    board : {"checkerboard", "charuco", "target"}
        See the module docstring.
    pattern : (int, int)
        Checkerboard: inner corners (cols, rows); ChArUco: squares (columns, rows).
    square_m, marker_m : float
        Square (and ChArUco marker) side in metres.
    dictionary : str
        ArUco dictionary of a ChArUco board.
    layout : TargetLayout
        For ``board="target"``.
    distortion : {"full", "k1k2p"}
        ``"full"``: k1, k2, p1, p2, k3 (OpenCV's default model, the default); ``"k1k2p"``: k3
        fixed at 0 (for lenses with little distortion).
    max_focal_std : float
        A warning says the calibration is poorly constrained when the 1-sigma uncertainty of
        fx or fy (``cv2.calibrateCameraExtended``) exceeds this fraction.
    min_views : int
        Fewer photos with the board is an error.
    outlier_factor : float
        A view whose RMS exceeds this times the median (and 1 px) is dropped and the camera
        calibrated again.

    Returns
    -------
    Calibration
        ``extra["std_px"]`` holds the 1-sigma uncertainties of fx, fy, cx, cy (pixels).

    Examples
    --------
    >>> # see tests/test_calibrate.py; the reference: OpenCV's ChArUco tutorial photos
    """
    import cv2

    if distortion not in ("k1k2p", "full"):
        raise UvbrdfError(f"distortion must be 'k1k2p' or 'full', got {distortion!r}")
    views, dropped, (w, h), desc = board_views(
        photos, board, pattern=pattern, square_m=square_m, marker_m=marker_m,
        dictionary=dictionary, layout=layout, progress=progress)
    flags = cv2.CALIB_FIX_K3 if distortion == "k1k2p" else 0

    def solve(vs: list[tuple[Path, NDArray[np.float64], NDArray[np.float64]]]
              ) -> tuple[float, NDArray[np.float64], NDArray[np.float64], list[float]]:
        if len(vs) < min_views:
            reasons = "; ".join(f"{k}: {v}" for k, v in list(dropped.items())[:4])
            raise UvbrdfError(f"the board was found in {len(vs)} photos (need >= {min_views})"
                              + (f"; {reasons}" if reasons else "")
                              + "; photograph the whole board from several angles")
        obj = [v[1].astype(np.float32).reshape(-1, 1, 3) for v in vs]
        img = [v[2].astype(np.float32).reshape(-1, 1, 2) for v in vs]
        # OpenCV computes K and the distortion from scratch when given None (its stubs omit that)
        rms, K, dist, _rv, _tv, sd, _sde, pve = cv2.calibrateCameraExtended(  # type: ignore[call-overload]
            obj, img, (w, h), None, None, flags=flags)
        std.clear()
        std.extend(float(v) for v in np.asarray(sd).ravel()[:4])
        return float(rms), K, dist.ravel()[:5], [float(v) for v in np.asarray(pve).ravel()]

    std: list[float] = []
    rms, K, dist, per = solve(views)
    if len(views) >= 2 * min_views:
        two = split_test(views, per, (w, h), flags, min_views)
        if two is not None:
            raise UvbrdfError(two)
    med = float(np.median(per))
    bad = [k for k, e in enumerate(per) if e > max(1.0, outlier_factor * med)]
    if bad and len(views) - len(bad) >= min_views:
        for k in bad:
            dropped[views[k][0].name] = (f"outlier: reprojection RMS {per[k]:.2f} px > "
                                         f"{outlier_factor:g} x median {med:.2f} px")
        views = [v for k, v in enumerate(views) if k not in bad]
        rms, K, dist, per = solve(views)
    report = [{"file": v[0].name, "corners": len(v[2]), "rms_px": round(e, 4)}
              for v, e in zip(views, per, strict=True)]
    std_px = dict(zip(("fx", "fy", "cx", "cy"), (round(v, 4) for v in std), strict=True))
    cal = Calibration(CameraModel(K, dist, w, h), rms, report, dropped, desc, distortion,
                      {"std_px": std_px})
    rel = max(std_px["fx"] / K[0, 0], std_px["fy"] / K[1, 1])
    if rel > max_focal_std:
        warnings.warn(
            f"the calibration is poorly constrained: focal length +- {100 * rel:.1f} % "
            f"(1 sigma, {len(views)} views); add photos with the board tilted 20-45 degrees "
            "in different directions and filling more of the frame", stacklevel=2)
    return cal


def _groups(views: Sequence[tuple[Path, Any, Any]], per: Sequence[float], min_views: int
            ) -> list[list[int]]:
    """Candidate two-camera splits: by file-name prefix and by the per-view errors' largest
    gap (each group at least ``min_views`` photos)."""
    import re

    out = []
    prefix = [re.sub(r"[\d_\-. ]+$", "", v[0].stem).lower() for v in views]
    names = sorted(set(prefix))
    if len(names) == 2:
        g = [k for k, p in enumerate(prefix) if p == names[0]]
        if min_views <= len(g) <= len(views) - min_views:
            out.append(g)
    order = np.argsort(np.log(np.maximum(per, 1e-9)))
    logs = np.log(np.maximum(np.asarray(per, float)[order], 1e-9))
    gaps = np.diff(logs)
    lo, hi = min_views - 1, len(views) - min_views
    if hi > lo:
        cut = lo + int(np.argmax(gaps[lo:hi]))
        out.append(sorted(int(k) for k in order[:cut + 1]))
    return out


def split_test(views: Sequence[tuple[Path, Any, Any]], per: Sequence[float],
               size: tuple[int, int], flags: int = 0, min_views: int = 3) -> str | None:
    """Whether the photos fit two cameras far better than one (module docstring); the reason.

    Each candidate split (:func:`_groups`) is calibrated apart and compared with the joint fit
    by Chow's F statistic on the squared reprojection errors (nine intrinsic parameters more;
    the poses are per photo either way).  Returns the refusal's text, or None.

    Examples
    --------
    >>> # see tests/test_calibrate.py: a stereo set's left and right photos are refused
    """
    import cv2

    def fit(idx: Sequence[int]) -> tuple[float, int, Any]:
        obj = [views[k][1].astype(np.float32).reshape(-1, 1, 3) for k in idx]
        img = [views[k][2].astype(np.float32).reshape(-1, 1, 2) for k in idx]
        rms, K, *_ = cv2.calibrateCamera(obj, img, size, None, None, flags=flags)
        n = sum(len(views[k][2]) for k in idx)
        return float(rms) ** 2 * n, n, K

    everyone = list(range(len(views)))
    rss_joint, n_pts, _ = fit(everyone)
    n_obs = 2 * n_pts
    for group in _groups(views, per, min_views):
        rest = [k for k in everyone if k not in group]
        (ra, na, Ka), (rb, nb, Kb) = fit(group), fit(rest)
        rss_split = ra + rb
        dof = n_obs - 18 - 6 * len(views)
        if rss_split <= 0 or dof <= 0:
            continue
        f_stat = ((rss_joint - rss_split) / 9.0) / (rss_split / dof)
        ratio = float(np.sqrt(rss_joint / n_pts) / np.sqrt(rss_split / n_pts))
        if f_stat > SPLIT_F and ratio > SPLIT_RMS_RATIO:
            def name(idx: Sequence[int]) -> str:
                shown = ", ".join(views[k][0].name for k in list(idx)[:2])
                return f"{shown}{' ...' if len(idx) > 2 else ''} ({len(idx)} photos)"
            return (f"the photos look like two cameras: calibrated apart, {name(group)} and "
                    f"{name(rest)} fit with RMS {np.sqrt(ra / na):.3f} and {np.sqrt(rb / nb):.3f}"
                    f" px, together {np.sqrt(rss_joint / n_pts):.3f} px (F = {f_stat:.0f}; focal"
                    f" {Ka[0, 0]:.1f} vs {Kb[0, 0]:.1f} px, principal point ({Ka[0, 2]:.1f}, "
                    f"{Ka[1, 2]:.1f}) vs ({Kb[0, 2]:.1f}, {Kb[1, 2]:.1f}) px); calibrate each "
                    "camera on its own")
    return None


def write_intrinsics(cal: Calibration, path: str | Path, *, force: bool = False) -> Path:
    """Write ``intrinsics.json`` (atomically); an existing file is refused unless ``force``.

    Examples
    --------
    >>> import tempfile
    >>> cam = CameraModel(np.array([[500., 0, 319.5], [0, 500, 239.5], [0, 0, 1]]),
    ...                   np.zeros(5), 640, 480)
    >>> p = write_intrinsics(Calibration(cam, 0.2, [], {}, {"kind": "checkerboard"}),
    ...                      Path(tempfile.mkdtemp()) / "intrinsics.json")
    >>> from uvbrdf.capture.files.capture_io import read_intrinsics
    >>> read_intrinsics(p).width
    640
    """
    path = Path(path)
    if path.exists() and not force:
        raise UvbrdfError(f"{path}: already exists; choose another --out or pass --force")
    doc = cal.to_json()
    doc.setdefault("date", datetime.datetime.now(datetime.UTC)
                   .isoformat(timespec="seconds"))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(json.dumps(doc, indent=1) + "\n")
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path
