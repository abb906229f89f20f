"""EXIF metadata of photos and the pinhole intrinsics it implies.

Hui et al. (ICCV 2017), Sec. 4 assume the camera intrinsics known from a pre-calibration; when a
capture has none, the focal length in a photo's EXIF (CIPA DC-008, Exif 2.3: FocalLength,
FocalLengthIn35mmFilm, PixelXDimension ...) gives a starting K.  This module reads the fields the
capture needs (make, model, exposure, ISO, focal lengths, orientation, flash) from JPEG, TIFF and
RAW files with a small TIFF/IFD parser (Pillow when present) and turns them into intrinsics.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.errors import UvbrdfError

__all__ = ["read_exif", "intrinsics_from_exif"]

# -- EXIF -------------------------------------------------------------------------------------
_EXIF_TAGS = {
    0x010F: "make", 0x0110: "model", 0x829A: "exposure_s", 0x8827: "iso", 0x920A: "focal_mm",
    0xA405: "focal_35mm", 0x8769: "_exif_ifd", 0xA002: "exif_width", 0xA003: "exif_height",
    0x0112: "orientation", 0xA403: "white_balance", 0x9209: "flash_fired",
}
_RAW_SUFFIXES = (".dng", ".cr2", ".cr3", ".nef", ".arw", ".orf", ".rw2", ".raf", ".pef")


def exif_fields(tags: dict[int, Any]) -> dict[str, Any]:
    """Named EXIF fields from raw tag numbers (see :func:`read_exif`)."""
    out: dict[str, Any] = {}
    for tag, name in _EXIF_TAGS.items():
        if tag not in tags or name.startswith("_") or name.startswith("exif_"):
            continue
        v = tags[tag]
        if isinstance(v, tuple):
            v = v[0]
        if name in ("make", "model"):
            out[name] = str(v).strip("\x00 ")
            continue
        try:
            f = float(v)
        except (TypeError, ValueError, ZeroDivisionError):
            continue
        if name == "orientation":
            if 1 <= f <= 8:
                out[name] = int(f)
        elif name == "white_balance":  # EXIF 2.3 WhiteBalance: 0 auto, 1 manual
            if f in (0, 1):
                out[name] = "auto" if f == 0 else "manual"
        elif name == "flash_fired":  # EXIF 2.3 Flash: bit 0 = fired
            out[name] = bool(int(f) & 1)
        else:
            out[name] = f
    return out


def read_exif(path: str | Path) -> dict[str, Any]:
    """Focal length, 35 mm-equivalent focal length, exposure, ISO, make, model, orientation,
    white balance and whether the flash fired (EXIF 2.3 / CIPA DC-008 tags).

    Uses Pillow when available (HEIC/HEIF through pillow-heif), else a minimal JPEG/TIFF EXIF
    parser (APP1 segment); RAW files (DNG, ...) are TIFF-based and read with that parser.  Missing
    tags are absent from the result; a file without EXIF gives ``{}``.  The image size in pixels
    is returned as ``width``/``height`` when the file can be opened.  ``orientation`` is the
    EXIF value 1-8 (1 = upright), ``white_balance`` ``"auto"`` or ``"manual"``, ``flash_fired``
    a bool.

    Examples
    --------
    >>> import tempfile
    >>> from uvbrdf.capture.files.photo_io import write_photo
    >>> p = Path(tempfile.mkdtemp()) / "a.png"
    >>> _ = write_photo(p, np.zeros((2, 2)), "srgb8")
    >>> read_exif(p)
    {'width': 2, 'height': 2}
    """
    path = Path(path)
    if not path.is_file():
        raise UvbrdfError(f"{path}: file does not exist")
    out: dict[str, Any] = {}
    if path.suffix.lower() in _RAW_SUFFIXES:
        return exif_fields(parse_exif_jpeg(path.read_bytes()))
    try:
        from PIL import Image

        have_pillow = True
    except ImportError:
        have_pillow = False
    if have_pillow:
        if path.suffix.lower() in (".heic", ".heif", ".hif"):
            try:
                import pillow_heif
            except ImportError as e:
                raise UvbrdfError(f"{path}: reading HEIC/HEIF needs pillow-heif (pip install "
                                  "pillow-heif)") from e
            pillow_heif.register_heif_opener()
        try:
            with Image.open(path) as im:
                out["width"], out["height"] = int(im.size[0]), int(im.size[1])
                ex = im.getexif()
                tags = dict(ex)
                tags.update(dict(ex.get_ifd(0x8769)))
        except Exception as e:
            raise UvbrdfError(f"{path}: cannot read the image header ({e})") from e
    else:
        tags = parse_exif_jpeg(path.read_bytes())
    out.update(exif_fields(tags))
    return out


def parse_exif_jpeg(data: bytes) -> dict[int, Any]:
    """Minimal EXIF reader: IFD0 and the Exif sub-IFD of a JPEG APP1 segment (or a TIFF)."""
    if data[:2] == b"\xff\xd8":
        i = 2
        while i + 4 <= len(data) and data[i] == 0xFF:
            marker, size = data[i + 1], struct.unpack(">H", data[i + 2 : i + 4])[0]
            if marker == 0xE1 and data[i + 4 : i + 10] == b"Exif\x00\x00":
                return _parse_tiff(data[i + 10 : i + 2 + size])
            if marker == 0xDA:
                break
            i += 2 + size
        return {}
    if data[:4] in (b"II*\x00", b"MM\x00*"):
        return _parse_tiff(data)
    return {}


def _parse_tiff(t: bytes) -> dict[int, Any]:
    if len(t) < 8:
        return {}
    e = "<" if t[:2] == b"II" else ">"
    sizes = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 7: 1, 9: 4, 10: 8, 11: 4, 12: 8}
    out: dict[int, Any] = {}

    def ifd(off: int) -> None:
        if off + 2 > len(t):
            return
        n = struct.unpack(e + "H", t[off : off + 2])[0]
        for k in range(n):
            p = off + 2 + 12 * k
            if p + 12 > len(t):
                return
            tag, typ, cnt = struct.unpack(e + "HHI", t[p : p + 8])
            sz = sizes.get(typ, 1) * cnt
            vo = p + 8 if sz <= 4 else struct.unpack(e + "I", t[p + 8 : p + 12])[0]
            raw = t[vo : vo + sz]
            if len(raw) < sz:
                continue
            if typ == 2:
                out[tag] = raw.rstrip(b"\x00").decode("latin-1")
            elif typ == 3:
                out[tag] = struct.unpack(e + "H", raw[:2])[0]
            elif typ in (4, 9):
                out[tag] = struct.unpack(e + ("I" if typ == 4 else "i"), raw[:4])[0]
            elif typ in (5, 10):
                num, den = struct.unpack(e + ("II" if typ == 5 else "ii"), raw[:8])
                out[tag] = num / den if den else 0.0
            elif typ in (11, 12):
                out[tag] = struct.unpack(e + ("f" if typ == 11 else "d"), raw[:sz // cnt])[0]
        if 0x8769 in out and isinstance(out[0x8769], int):
            sub = out.pop(0x8769)
            ifd(sub)

    ifd(struct.unpack(e + "I", t[4:8])[0])
    return out


def intrinsics_from_exif(
    focal_mm: float | None,
    width: int,
    height: int,
    sensor_width_mm: float | None = None,
    focal_35mm: float | None = None,
) -> NDArray[np.float64]:
    r"""A pinhole matrix K from EXIF focal length (principal point at the image centre).

    With the sensor width: :math:`f_{px} = f_{mm}\, W / w_{sensor}`.  With the 35 mm-equivalent
    focal length (EXIF tag FocalLengthIn35mmFilm, defined on the diagonal, CIPA DC-008):
    :math:`f_{px} = f_{35}\, \sqrt{W^2 + H^2} / 43.27`.  Square pixels, no skew; the principal
    point is :math:`((W - 1)/2, (H - 1)/2)` (OpenCV pixel-centre convention).

    Examples
    --------
    >>> K = intrinsics_from_exif(3.95, 800, 600, focal_35mm=27.0)
    >>> float(K[0, 0].round(1)), float(K[0, 2])
    (624.0, 399.5)
    >>> float(intrinsics_from_exif(4.0, 1000, 750, sensor_width_mm=8.0)[1, 1])
    500.0
    """
    if width <= 0 or height <= 0:
        raise UvbrdfError(
            f"intrinsics_from_exif: image size must be positive, got {width}x{height}")
    if sensor_width_mm is not None and focal_mm:
        if not sensor_width_mm > 0:
            raise UvbrdfError("intrinsics_from_exif: sensor_width_mm must be positive")
        f = float(focal_mm) * width / float(sensor_width_mm)
    elif focal_35mm:
        f = float(focal_35mm) * float(np.hypot(width, height)) / 43.2666
    else:
        raise UvbrdfError(
            "intrinsics_from_exif: need the focal length with the sensor width, or the 35 mm "
            "equivalent focal length (EXIF FocalLengthIn35mmFilm); put 'camera' in capture.json"
        )
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])
