"""Photo files read as, and written from, linear RGB: 16-bit linear, 8-bit sRGB, gamma 2.2, RAW.

Hui et al. (ICCV 2017), Sec. 4: the per-pixel flash measurements must be linear in scene
radiance.  This module decodes a capture's photos by the ``encoding`` of its ``capture.json``
(``linear16`` PNG/TIFF, ``srgb8`` with the sRGB EOTF of IEC 61966-2-1, ``gamma2.2`` as in the
MaterialGAN captures of Guo et al. 2020, ``raw`` through LibRaw/rawpy with a linear curve) and
writes linear images back as 16-bit linear or 8-bit encoded PNGs.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.common.colour import (
    gamma22_to_linear,
    linear_to_gamma22,
    linear_to_srgb,
    srgb_to_linear,
    write_png,
)
from uvbrdf.errors import UvbrdfError

__all__ = ["ENCODINGS", "read_photo", "write_photo", "write_grey_photos"]

ENCODINGS = ("linear16", "srgb8", "raw", "gamma2.2")


_JPEG_WARNED = False
_DEEP_WARNED: set[str] = set()


# -- photos -----------------------------------------------------------------------------------
def write_photo(path: str | Path, image: ArrayLike, encoding: str = "linear16") -> Path:
    """Write a linear image (white level 1.0) as a 16-bit linear or 8-bit sRGB PNG.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "a.png"
    >>> _ = write_photo(p, np.full((2, 2, 3), 0.25), "srgb8")
    >>> float(read_photo(p, "srgb8")[0, 0, 0].round(3))
    0.25
    """
    path = Path(path)
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=-1)
    if img.ndim != 3 or img.shape[-1] != 3:
        raise UvbrdfError(f"{path}: image must be (H, W, 3) or (H, W), got {img.shape}")
    img = np.nan_to_num(img, nan=0.0)
    if encoding == "linear16":
        q = np.round(np.clip(img, 0.0, 1.0) * 65535.0).astype(np.uint16)
    elif encoding == "srgb8":
        q = np.round(linear_to_srgb(img).astype(np.float64) * 255.0).astype(np.uint8)
    elif encoding == "gamma2.2":
        q = np.round(linear_to_gamma22(img).astype(np.float64) * 255.0).astype(np.uint8)
    else:
        raise UvbrdfError(f"{path}: cannot write encoding {encoding!r} (use linear16, srgb8 or "
                          "gamma2.2)")
    return write_png(path, q)


def write_grey_photos(folder: str | Path, n: int, shape: tuple[int, int] = (8, 8),
                      level: int = 90, name: str = "{:02d}.png") -> list[Path]:
    """Write ``n`` uniform grey 8-bit PNG photos of ``shape`` (rows, columns) into ``folder``,
    named ``name.format(i)``: the smallest photos a capture's readers take, for the examples
    of the readers and importers.

    Examples
    --------
    >>> import tempfile
    >>> [p.name for p in write_grey_photos(tempfile.mkdtemp(), 2, (4, 6))]
    ['00.png', '01.png']
    """
    image = np.full((*shape, 3), level, np.uint8)
    return [write_png(Path(folder) / name.format(i), image) for i in range(n)]


def read_photo(path: str | Path, encoding: str = "srgb8") -> NDArray[np.float32]:
    """Read a photo as linear float32 RGB (H, W, 3), white level 1.0.

    ``linear16``: a 16-bit PNG/TIFF divided by 65535 (an 8-bit file is an error).  ``srgb8``:
    8-bit values linearised with the sRGB EOTF (:func:`uvbrdf.common.colour.srgb_to_linear`);
    ``gamma2.2``: 8-bit values to the power 2.2 (:func:`uvbrdf.common.colour.gamma22_to_linear`);
    for JPEG a one-time warning says that camera tone curves are not exactly sRGB (calibrate
    the response with :func:`uvbrdf.capture.alignment.radiometry.response_curve_from_bracket` for
    accurate work).  ``raw``: a camera RAW/DNG demosaiced by rawpy with a linear curve (gamma 1,
    no auto-brightening, camera white balance), divided by the white level.  Grey images are
    replicated to three channels.

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / "a.png"
    >>> _ = write_photo(p, np.full((2, 3), 0.5), "linear16")
    >>> read_photo(p, "linear16").shape
    (2, 3, 3)
    """
    global _JPEG_WARNED
    path = Path(path)
    if not path.is_file():
        raise UvbrdfError(f"{path}: photo file does not exist")
    if encoding == "raw":
        return _read_raw(path)
    if encoding not in ENCODINGS:
        raise UvbrdfError(f"{path}: unknown encoding {encoding!r}; use one of {ENCODINGS}")
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise UvbrdfError(f"{path}: cannot decode the image (corrupt or unsupported format)")
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if img.ndim == 3:
        img = img[..., ::-1]
    else:
        img = np.repeat(img[..., None], 3, axis=-1)
    if encoding == "linear16":
        if img.dtype != np.uint16:
            raise UvbrdfError(f"{path}: encoding 'linear16' needs a 16-bit image, got "
                              f"{img.dtype}; set \"encoding\": \"srgb8\" for 8-bit photos")
        return (img.astype(np.float32) / 65535.0).astype(np.float32)
    # srgb8 / gamma2.2
    if img.dtype == np.uint16:
        v = img.astype(np.float64) / 65535.0
        if encoding not in _DEEP_WARNED:
            _DEEP_WARNED.add(encoding)
            warnings.warn(f"{path.name}: a 16-bit image with encoding {encoding!r} is decoded with "
                          "that curve from its 16 bits; 16-bit photos are usually linear: set "
                          "\"encoding\": \"linear16\" in capture.json if so", stacklevel=2)
    elif img.dtype == np.uint8:
        v = img.astype(np.float64) / 255.0
    else:
        raise UvbrdfError(f"{path}: unsupported pixel type {img.dtype} for encoding {encoding!r}")
    if encoding == "gamma2.2":
        return gamma22_to_linear(v)
    if path.suffix.lower() in (".jpg", ".jpeg") and not _JPEG_WARNED:
        _JPEG_WARNED = True
        warnings.warn(
            f"{path.name}: JPEG linearised with the sRGB EOTF; camera tone curves are not exactly"
            " sRGB (use RAW/16-bit linear photos or a calibrated response curve for accuracy)",
            stacklevel=2,
        )
    return srgb_to_linear(v)


def _read_raw(path: Path) -> NDArray[np.float32]:
    try:
        import rawpy
    except ImportError as e:  # pragma: no cover - rawpy is a dependency
        raise UvbrdfError(f"{path}: reading RAW needs rawpy (pip install rawpy)") from e
    try:
        with rawpy.imread(str(path)) as raw:
            rgb = raw.postprocess(gamma=(1, 1), no_auto_bright=True, output_bps=16,
                                  use_camera_wb=True, user_flip=0)
    except Exception as e:  # rawpy raises its own LibRawError family
        raise UvbrdfError(f"{path}: cannot read as a camera RAW/DNG file ({e})") from e
    return (rgb.astype(np.float32) / 65535.0).astype(np.float32)
