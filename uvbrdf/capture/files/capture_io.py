r"""Capture directories, photos, RAW files and EXIF: everything read from or written to disk.

Hui et al. (ICCV 2017), Sec. 4 and 5: about 100 hand-held flash photos of a nearly planar target
(iPhone 6s, 2016 x 1512 pixels); the intrinsics are known from a one-time pre-calibration.  This
module reads such captures into linear RGB arrays; :mod:`uvbrdf.capture.alignment.align` turns them
into an
:class:`uvbrdf.capture.stack.AlignedStack`.

Capture directory format (``uvbrdf-capture/1``)
-----------------------------------------------
::

    DIR/capture.json
    DIR/photos/0000.png ...

``capture.json``::

    {"format": "uvbrdf-capture/1",
     "kind": "photos" | "rectified",
     "target": <inline layout JSON (uvbrdf-target/1)> | "target.json" (path relative to DIR),
     "camera": {"K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], "dist": [k1, k2, p1, p2, k3],
                "width": W, "height": H},
     "flash": {"offset_m": [dx, dy, dz], "falloff_exponent": k},
     "encoding": "linear16" | "srgb8" | "raw" | "gamma2.2",
     "photos": [{"file": "photos/0000.png", "exposure_s": 0.01, "iso": 100}, ...]}

Every ``capture.json`` is checked against the JSON Schema shipped with the package
(``uvbrdf/capture/files/capture_schema.json``, :func:`capture_schema`) when it is read: a key the
format does not define is an error that names the key and suggests the closest known one
(``"flahs"`` ->
did you mean ``"flash"``).  Keys of your own go under a name starting with ``x-``.

* ``camera`` is optional: inline as above, or ``{"intrinsics": "intrinsics.json"}`` naming a file
  written by ``uvbrdf calibrate`` (:func:`read_intrinsics`; a path relative to ``DIR``), so one
  calibration serves every capture of the phone.  Without it the intrinsics come from the photos'
  EXIF focal length
  (:func:`intrinsics_from_exif`), else they are self-calibrated from the boards over all views
  (:func:`uvbrdf.capture.alignment.align.align_capture`).  ``K`` is in pixels with the OpenCV
  convention (pixel
  centres at integer coordinates); ``dist`` are OpenCV distortion coefficients.
* ``flash.offset_m`` is the flash position in the camera frame (OpenCV: x right, y down,
  z forward), metres; ``falloff_exponent`` the exponent ``k`` of the flash's
  :math:`\cos^k` angular falloff about the optical axis (0 = isotropic); ``source`` (optional
  text) says where the numbers come from.  A ``"photos"`` capture without a ``flash`` block is
  read with the flash at the lens (offset 0) and no falloff, and a warning names that default
  (it is the paper's collocated approximation, but a phone's flash sits about a centimetre from
  its lens: measure it, or pass ``--flash-offset`` to ``uvbrdf init``).
* ``encoding``: ``linear16`` = 16-bit PNG (or TIFF) proportional to scene radiance, white level
  65535; ``srgb8`` = 8-bit PNG/JPEG, linearised with the sRGB EOTF; ``raw`` = camera RAW/DNG read
  with rawpy with a linear output curve; ``gamma2.2`` = 8-bit (or 16-bit) values decoded with a
  pure power law, linear = v^2.2 (MaterialGAN-style rectified captures, Guo et al. 2020; not the
  piecewise sRGB curve).  A 16-bit file with ``srgb8`` or ``gamma2.2`` is decoded from its 16
  bits with a warning (16-bit photos are usually linear: ``linear16``).
* ``exposure_s`` and ``iso`` per photo are optional (taken from EXIF when absent); the photo's
  light intensity :math:`E_q` is estimated from the target's white squares in any case.
* ``kind: "rectified"``: photos already resampled onto the sample plane (as public hand-held
  flash datasets provide); then ``"plane": {"width_m": ..., "height_m": ...}`` gives the physical
  extent of the photos (centred on the world origin, row 0 at the top, i.e. at
  :math:`y = +h/2`), and every photo entry carries ``"camera_position"`` and
  ``"light_position"`` (metres, world frame) and optionally ``"light_intensity"`` (one number or
  RGB).  ``target`` and ``camera`` are then not needed.  Positions above 5 m or a plane side
  over 3 m are refused (centimetres given as metres), above 1.5 m / 0.6 m they are warned about.
  Without ``light_intensity`` the flash's scale is unknown and reconstruction treats the stack
  as uncalibrated; a top-level ``"radiometric_calibration": "uncalibrated"`` says the same when
  the intensities given are only a relative scale.
* ``radiometric_calibration`` (``"calibrated"``, ``"absolute"`` or ``"uncalibrated"``) states
  whether the light intensities are absolute.  ``uvbrdf init``, ``uvbrdf simulate`` and
  :func:`write_capture` always write it (a photo capture is ``"calibrated"``: the flash is
  measured on the target's paper-white squares).  When it is absent the capture is read as
  ``"uncalibrated"`` (the reconstruction estimates the flash's scale and white balance) and a
  warning names the assumption.
* The other keys the schema defines (a simulator's ``"ground_truth"``, ``uvbrdf init``'s
  ``"intake"`` record, ``"notes"``) and ``x-...`` keys are kept in :attr:`Capture.extra`.
"""

from __future__ import annotations

import json
import os
import shutil
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.files.capture_schema import validate_capture_json as _validate_capture_json
from uvbrdf.capture.files.photo_io import read_photo as _read_photo
from uvbrdf.capture.files.photo_io import write_photo as _write_photo
from uvbrdf.capture.printed_target.target_layout import TargetLayout
from uvbrdf.common.moved import moved_names
from uvbrdf.common.outputs import partial_path, sweep_stale_partials
from uvbrdf.errors import UvbrdfError

__all__ = [
    "CAPTURE_FORMAT",
    "CameraModel",
    "PhotoEntry",
    "Capture",
    "read_capture",
    "write_capture",
    "read_intrinsics",
    "INTRINSICS_FORMAT",
]

#: names this module used to re-export, each now imported from its one address (a
#: DeprecationWarning on first use here; they go in the next release)
__getattr__ = moved_names(__name__, {
    **{n: f"uvbrdf.common.colour.{n}" for n in ("srgb_to_linear", "linear_to_srgb",
                                                "gamma22_to_linear", "linear_to_gamma22")},
    **{n: f"uvbrdf.capture.files.photo_io.{n}" for n in ("ENCODINGS", "read_photo",
                                                          "write_photo")},
    **{n: f"uvbrdf.capture.files.exif.{n}" for n in ("read_exif", "intrinsics_from_exif",
                                                      "parse_exif_jpeg")},
    **{n: f"uvbrdf.capture.files.capture_schema.{n}" for n in ("capture_schema",
                                                                "validate_capture_json")},
})

CAPTURE_FORMAT = "uvbrdf-capture/1"
INTRINSICS_FORMAT = "uvbrdf-intrinsics/1"
KINDS = ("photos", "rectified")
#: a rectified capture's camera/light higher than this (metres) or a plane side larger is refused
#: (centimetres or millimetres given as metres); above the ``_WARN`` values a warning is given
MAX_HEIGHT_M, MAX_PLANE_M = 5.0, 3.0
WARN_HEIGHT_M, WARN_PLANE_M = 1.5, 0.6


# -- data types -------------------------------------------------------------------------------
@dataclass
class CameraModel:
    """Pinhole intrinsics with OpenCV distortion.

    Examples
    --------
    >>> cam = CameraModel(np.array([[500., 0, 320], [0, 500, 240], [0, 0, 1]]), np.zeros(5), 640,
    ...                   480)
    >>> CameraModel.from_json(cam.to_json()).K[0, 0]
    np.float64(500.0)
    """

    K: NDArray[np.float64]
    dist: NDArray[np.float64]
    width: int
    height: int

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        self.dist = np.asarray(self.dist, dtype=np.float64).ravel()
        self.width, self.height = int(self.width), int(self.height)

    def to_json(self) -> dict[str, Any]:
        return {"K": self.K.tolist(), "dist": self.dist.tolist(), "width": self.width,
                "height": self.height}

    @classmethod
    def from_json(cls, d: Any, source: str = "camera") -> CameraModel:
        """Parse ``{"K", "dist", "width", "height"}``, naming ``source`` in every error."""
        if not isinstance(d, dict):
            raise UvbrdfError(f"{source}: must be an object with K, dist, width, height")
        for k in ("K", "width", "height"):
            if k not in d:
                raise UvbrdfError(f"{source}: missing field {k!r}")
        try:
            K = np.asarray(d["K"], dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise UvbrdfError(f"{source}.K: not a 3x3 matrix of numbers ({e})") from e
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise UvbrdfError(f"{source}.K: need a finite 3x3 matrix with fx, fy > 0, got {d['K']}")
        try:
            dist = np.asarray(d.get("dist", [0, 0, 0, 0, 0]), dtype=np.float64).ravel()
        except (TypeError, ValueError) as e:
            raise UvbrdfError(f"{source}.dist: must be a list of numbers ({e})") from e
        if dist.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
            raise UvbrdfError(
                f"{source}.dist: need 4, 5, 8, 12 or 14 OpenCV coefficients, got {dist.size}"
            )
        try:
            w, h = int(d["width"]), int(d["height"])
        except (TypeError, ValueError) as e:
            raise UvbrdfError(f"{source}: width/height must be integers ({e})") from e
        if w <= 0 or h <= 0:
            raise UvbrdfError(f"{source}: width/height must be positive, got {w} x {h}")
        return cls(K, dist, w, h)


@dataclass
class PhotoEntry:
    """One photo of a capture: its file (relative to the capture directory) and metadata."""

    file: str
    exposure_s: float | None = None
    iso: float | None = None
    camera_position: NDArray[np.float64] | None = None
    light_position: NDArray[np.float64] | None = None
    light_intensity: NDArray[np.float64] | None = None

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"file": self.file}
        if self.exposure_s is not None:
            d["exposure_s"] = float(self.exposure_s)
        if self.iso is not None:
            d["iso"] = float(self.iso)
        for k in ("camera_position", "light_position", "light_intensity"):
            v = getattr(self, k)
            if v is not None:
                d[k] = np.asarray(v, dtype=float).tolist()
        return d


@dataclass
class Capture:
    """A validated capture directory (see the module docstring for the format).

    Attributes
    ----------
    root : Path
        The capture directory.
    kind : str
        ``"photos"`` or ``"rectified"``.
    target : TargetLayout or None
        The printed target (required for ``"photos"``).
    camera : CameraModel or None
        Known intrinsics, or None (EXIF / self-calibration in alignment).
    flash_offset : (3,) float64
        Flash position in the camera frame (metres).
    falloff_exponent : float
    encoding : str
    photos : list of PhotoEntry
    plane : (float, float) or None
        ``(width_m, height_m)`` of rectified photos.
    extra : dict
        Unrecognised top-level keys of ``capture.json``.
    """

    root: Path
    kind: str
    target: TargetLayout | None
    camera: CameraModel | None
    flash_offset: NDArray[np.float64]
    falloff_exponent: float
    encoding: str
    photos: list[PhotoEntry]
    plane: tuple[float, float] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def photo_path(self, i: int) -> Path:
        """Absolute path of photo ``i``."""
        return self.root / self.photos[i].file

    def read_photo(self, i: int) -> NDArray[np.float32]:
        """Photo ``i`` as linear float32 RGB (H, W, 3), see :func:`read_photo`."""
        return _read_photo(self.photo_path(i), self.encoding)

    def __len__(self) -> int:
        return len(self.photos)


# -- capture.json -----------------------------------------------------------------------------
def _vec(v: Any, n: int, where: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(v, dtype=np.float64).ravel()
    except (TypeError, ValueError) as e:
        raise UvbrdfError(f"{where}: must be {n} numbers, got {v!r}") from e
    if a.size != n or not np.all(np.isfinite(a)):
        raise UvbrdfError(f"{where}: must be {n} finite numbers, got {v!r}")
    return a


def _opt_float(v: Any, where: str) -> float | None:
    if v is None:
        return None
    try:
        f = float(v)
    except (TypeError, ValueError) as e:
        raise UvbrdfError(f"{where}: must be a number, got {v!r}") from e
    if not np.isfinite(f) or f <= 0:
        raise UvbrdfError(f"{where}: must be a positive number, got {v!r}")
    return f


def read_intrinsics(path: str | Path) -> CameraModel:
    """Read an intrinsics file written by ``uvbrdf calibrate`` (``uvbrdf-intrinsics/1``).

    The file holds ``K``, ``dist``, ``width`` and ``height`` as in ``capture.json``'s ``camera``
    (plus the calibration's report, which is ignored here).

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "intrinsics.json"
    >>> _ = p.write_text(json.dumps({"format": "uvbrdf-intrinsics/1", "width": 640, "height": 480,
    ...     "K": [[500, 0, 319.5], [0, 500, 239.5], [0, 0, 1]], "dist": [0, 0, 0, 0, 0]}))
    >>> read_intrinsics(p).K[0, 0]
    np.float64(500.0)
    """
    path = Path(path)
    if not path.is_file():
        raise UvbrdfError(f"{path}: no such intrinsics file; write one with `uvbrdf calibrate`")
    try:
        d = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UvbrdfError(f"{path}: not valid JSON ({e})") from e
    if not isinstance(d, dict) or d.get("format") != INTRINSICS_FORMAT:
        got = d.get("format") if isinstance(d, dict) else type(d).__name__
        raise UvbrdfError(f"{path}: 'format' is {got!r}, expected {INTRINSICS_FORMAT!r} "
                          "(write it with `uvbrdf calibrate`)")
    return CameraModel.from_json(d, str(path))


def read_capture(capture_dir: str | os.PathLike[str]) -> Capture:
    """Read and validate ``capture_dir/capture.json`` (format in the module docstring).

    Every problem raises :class:`UvbrdfError` naming the file and the field: a missing
    directory or ``capture.json``, invalid JSON, a wrong format tag, kind or encoding, a bad
    camera matrix, a missing photo file, a missing per-photo position for rectified captures.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> try:
    ...     read_capture(d)
    ... except UvbrdfError as e:
    ...     print(str(e).split(": ", 1)[1][:22])
    no capture.json in thi
    """
    root = Path(capture_dir)
    if not root.is_dir():
        raise UvbrdfError(f"{root}: no such capture directory")
    cj = root / "capture.json"
    if not cj.is_file():
        raise UvbrdfError(f"{cj}: no capture.json in this directory; see "
                          "uvbrdf.capture.files.capture_io for "
                          "the format (or write one with `uvbrdf init PHOTOS --out DIR`)")
    try:
        d = json.loads(cj.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UvbrdfError(f"{cj}: not valid JSON ({e})") from e
    if not isinstance(d, dict):
        raise UvbrdfError(f"{cj}: must hold a JSON object")
    _validate_capture_json(d, str(cj))
    kind = d.get("kind", "photos")
    encoding = d.get("encoding", "srgb8")

    target = None
    t = d.get("target")
    if isinstance(t, str):
        tp = root / t
        if not tp.is_file():
            raise UvbrdfError(f"{cj}: 'target' names {t!r}, but {tp} does not exist")
        target = TargetLayout.load(tp)
    elif isinstance(t, dict):
        target = TargetLayout.from_json(t, f"{cj}: target")
    if kind == "photos" and target is None:
        raise UvbrdfError(f"{cj}: kind 'photos' needs a 'target' (inline or 'target.json')")

    camera = None
    cam_json = d.get("camera")
    if cam_json is not None and "intrinsics" in cam_json:
        if set(cam_json) - {"intrinsics", "source"}:
            raise UvbrdfError(f"{cj}: camera: give either 'intrinsics' (a file) or K/dist/width/"
                              "height inline, not both")
        ip = root / cam_json["intrinsics"]
        if not ip.is_file():
            raise UvbrdfError(f"{cj}: camera.intrinsics names {cam_json['intrinsics']!r}, but "
                              f"{ip} does not exist; write it with `uvbrdf calibrate`")
        camera = read_intrinsics(ip)
    elif cam_json is not None:
        camera = CameraModel.from_json(cam_json, f"{cj}: camera")

    flash = d.get("flash")
    if flash is None:
        flash = {}
        if kind == "photos":
            warnings.warn(
                f"{cj}: no 'flash' block: taking the flash at the lens (offset_m [0, 0, 0], "
                "the collocated approximation) with no angular falloff (falloff_exponent 0); "
                "measure the flash's offset from the lens and add it (or use `uvbrdf init "
                "--flash-offset`)", stacklevel=2)
    offset = _vec(flash.get("offset_m", [0.0, 0.0, 0.0]), 3, f"{cj}: flash.offset_m")
    k = float(flash.get("falloff_exponent", 0.0))
    if not np.isfinite(k):
        raise UvbrdfError(f"{cj}: flash.falloff_exponent must be a finite number >= 0, got {k}")

    plane = None
    if kind == "rectified":
        p = d.get("plane")
        if not isinstance(p, dict) or "width_m" not in p or "height_m" not in p:
            raise UvbrdfError(f"{cj}: kind 'rectified' needs 'plane': {{'width_m', 'height_m'}}")
        pw = _opt_float(p["width_m"], f"{cj}: plane.width_m")
        ph = _opt_float(p["height_m"], f"{cj}: plane.height_m")
        plane = (float(pw), float(ph))  # type: ignore[arg-type]

    photos_json = d.get("photos")
    if not isinstance(photos_json, list) or not photos_json:
        raise UvbrdfError(f"{cj}: 'photos' must be a non-empty list of {{'file': ...}} entries")
    photos = []
    for i, pj in enumerate(photos_json):
        where = f"{cj}: photos[{i}]"
        if isinstance(pj, str):
            pj = {"file": pj}
        if not isinstance(pj, dict) or not isinstance(pj.get("file"), str):
            raise UvbrdfError(f"{where}: needs a 'file' (path relative to the capture directory)")
        if not (root / pj["file"]).is_file():
            raise UvbrdfError(f"{where}: photo file {root / pj['file']} does not exist")
        entry = PhotoEntry(pj["file"], _opt_float(pj.get("exposure_s"), f"{where}.exposure_s"),
                           _opt_float(pj.get("iso"), f"{where}.iso"))
        if kind == "rectified":
            for key in ("camera_position", "light_position"):
                if key not in pj:
                    raise UvbrdfError(f"{where}: kind 'rectified' needs {key!r} (metres, world)")
            entry.camera_position = _vec(pj["camera_position"], 3, f"{where}.camera_position")
            entry.light_position = _vec(pj["light_position"], 3, f"{where}.light_position")
            if "light_intensity" in pj:
                li = pj["light_intensity"]
                n_li = 1 if isinstance(li, (int, float)) else 3
                entry.light_intensity = np.broadcast_to(
                    _vec(li, n_li, f"{where}.light_intensity"), (3,)).copy()
            if entry.camera_position[2] <= 0 or entry.light_position[2] <= 0:
                raise UvbrdfError(f"{where}: camera/light must be above the plane (z > 0)")
        photos.append(entry)
    if kind == "rectified":
        _check_rectified_scale(cj, plane, photos)
    known = {"format", "kind", "target", "camera", "flash", "encoding", "photos", "plane"}
    extra = {key: v for key, v in d.items() if key not in known}
    if "radiometric_calibration" not in extra:
        warnings.warn(f"{cj}: states no \"radiometric_calibration\": assuming \"uncalibrated\" "
                      "(the flash's scale and white balance are estimated from the photos); "
                      "add \"radiometric_calibration\": \"calibrated\" if the light "
                      "intensities are absolute", stacklevel=2)
        extra["radiometric_calibration"] = "uncalibrated"
    return Capture(root, kind, target, camera, offset, k, encoding, photos, plane, extra)


def _check_rectified_scale(cj: Path, plane: tuple[float, float] | None,
                           photos: list[PhotoEntry]) -> None:
    """Refuse (or warn about) a rectified capture's geometry that is implausible in metres."""
    zs = [float(v[2]) for p in photos for v in (p.camera_position, p.light_position)
          if v is not None]
    top = max(zs) if zs else 0.0
    side = max(plane) if plane else 0.0
    hint = ("positions and plane must be in metres (centimetres? divide by 100; a MaterialGAN "
            "folder: use `uvbrdf import materialgan`)")
    if top > MAX_HEIGHT_M or side > MAX_PLANE_M:
        raise UvbrdfError(f"{cj}: implausible geometry for a flash capture: camera/light up to "
                          f"{top:.3g} m above a {side:.3g} m plane; {hint}")
    if top > WARN_HEIGHT_M or side > WARN_PLANE_M:
        warnings.warn(f"{cj}: unusual geometry for a hand-held flash capture: camera/light up to "
                      f"{top:.3g} m above a {side:.3g} m plane; check that {hint}", stacklevel=3)


def write_capture(
    out_dir: str | Path,
    images: Sequence[ArrayLike],
    *,
    target: TargetLayout | None = None,
    camera: CameraModel | None = None,
    flash_offset_m: ArrayLike = (0.0, 0.0, 0.0),
    falloff_exponent: float = 0.0,
    encoding: str = "linear16",
    exposures_s: Sequence[float | None] | None = None,
    isos: Sequence[float | None] | None = None,
    kind: str = "photos",
    plane: tuple[float, float] | None = None,
    camera_positions: ArrayLike | None = None,
    light_positions: ArrayLike | None = None,
    light_intensities: ArrayLike | None = None,
    extra: dict[str, Any] | None = None,
    target_file: bool = True,
) -> Path:
    """Write a capture directory (used by :mod:`uvbrdf.capture.simulator.simulate`).

    The directory is assembled under a temporary name beside ``out_dir`` and renamed into place
    at the end, so a failure never leaves a half-written capture.  An existing capture directory
    (one holding ``capture.json``) is replaced; any other non-empty directory is an error.

    Parameters
    ----------
    out_dir : path
    images : sequence of (H, W, 3) or (H, W) arrays
        Linear intensities, white level 1.0 (values above are clipped when encoded).
    target, camera, flash_offset_m, falloff_exponent, encoding, exposures_s, isos, kind, plane
        As in the format (module docstring); ``encoding`` is ``"linear16"`` or ``"srgb8"``.
    camera_positions, light_positions, light_intensities : (Q, 3) arrays
        Required for ``kind="rectified"``.
    extra : dict
        More top-level JSON keys (e.g. ``"ground_truth"``); must be JSON-serialisable.
    target_file : bool
        Write the layout to ``target.json`` and reference it (default), else inline it.

    Returns
    -------
    Path of the capture directory.

    Examples
    --------
    >>> import tempfile
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
    >>> d = Path(tempfile.mkdtemp()) / "cap"
    >>> imgs = [np.full((4, 6, 3), 0.5, np.float32)] * 2
    >>> _ = write_capture(d, imgs, target=default_layout(), exposures_s=[0.01, 0.02])
    >>> cap = read_capture(d)
    >>> len(cap), cap.photos[1].exposure_s, float(cap.read_photo(0)[0, 0, 0].round(4))
    (2, 0.02, 0.5)
    """
    out_dir = Path(out_dir)
    if encoding not in ("linear16", "srgb8", "gamma2.2"):
        raise UvbrdfError(
            f"write_capture: encoding must be 'linear16', 'srgb8' or 'gamma2.2', got {encoding!r}")
    if kind not in KINDS:
        raise UvbrdfError(f"write_capture: kind must be one of {KINDS}, got {kind!r}")
    n = len(images)
    if n == 0:
        raise UvbrdfError("write_capture: no images to write")
    if kind == "photos" and target is None:
        raise UvbrdfError("write_capture: kind 'photos' needs target=TargetLayout")
    if kind == "rectified":
        if plane is None or camera_positions is None or light_positions is None:
            raise UvbrdfError("write_capture: kind 'rectified' needs plane, camera_positions and "
                              "light_positions")
        cps = np.asarray(camera_positions, dtype=float).reshape(n, 3)
        lps = np.asarray(light_positions, dtype=float).reshape(n, 3)
    if out_dir.exists() and any(out_dir.iterdir()) and not (out_dir / "capture.json").is_file():
        raise UvbrdfError(f"{out_dir}: exists and is not a capture directory; choose another "
                          "--out or empty it")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_partials(out_dir)
    tmp = partial_path(out_dir)
    tmp.mkdir()
    try:
        (tmp / "photos").mkdir()
        entries = []
        for i, img in enumerate(images):
            name = f"photos/{i:04d}.png"
            _write_photo(tmp / name, img, encoding)
            e = PhotoEntry(name)
            if exposures_s is not None:
                e.exposure_s = exposures_s[i]
            if isos is not None:
                e.iso = isos[i]
            if kind == "rectified":
                e.camera_position, e.light_position = cps[i], lps[i]
                if light_intensities is not None:
                    e.light_intensity = np.asarray(light_intensities, dtype=float)[i]
            entries.append(e.to_json())
        d: dict[str, Any] = {"format": CAPTURE_FORMAT, "kind": kind}
        if target is not None:
            if target_file:
                target.save(tmp / "target.json")
                d["target"] = "target.json"
            else:
                d["target"] = target.to_json()
        if camera is not None:
            d["camera"] = camera.to_json()
        d["flash"] = {"offset_m": [float(v) for v in np.asarray(flash_offset_m).ravel()],
                      "falloff_exponent": float(falloff_exponent)}
        d["encoding"] = encoding
        if plane is not None:
            d["plane"] = {"width_m": float(plane[0]), "height_m": float(plane[1])}
        d["photos"] = entries
        if "radiometric_calibration" not in (extra or {}):
            d["radiometric_calibration"] = ("calibrated" if kind == "photos"
                                            or light_intensities is not None else "uncalibrated")
        for k, v in (extra or {}).items():
            if k in d:
                raise UvbrdfError(f"write_capture: extra key {k!r} clashes with a format field")
            d[k] = v
        try:
            text = json.dumps(d, indent=1)
        except TypeError as e:
            raise UvbrdfError(f"write_capture: extra is not JSON-serialisable ({e})") from e
        _validate_capture_json(json.loads(text), "write_capture")  # never write what read rejects
        (tmp / "capture.json").write_text(text + "\n")
        tmp.chmod(0o755)
        if out_dir.exists():
            old = partial_path(out_dir, "old")
            out_dir.rename(old)
            tmp.rename(out_dir)
            shutil.rmtree(old)
        else:
            tmp.rename(out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir
