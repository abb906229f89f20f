"""A phone's photo files read as they are: pixels, EXIF, white balance, upright orientation.

Hui et al. (ICCV 2017), Sec. 4 capture about 100 hand-held flash photos with a phone.  This module
reads what a phone writes before :func:`uvbrdf.capture.ingest.intake.init_capture` turns it into a
capture directory: JPEG and PNG/TIFF through Pillow, HEIC/HEIF through pillow-heif, DNG through
rawpy (LibRaw: demosaiced with a linear curve and the camera's white balance), each with its EXIF
fields (:mod:`uvbrdf.capture.files.exif`) and the EXIF orientation (tag 0x0112, values 1-8) applied
so that every photo is upright.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.capture.files.exif import read_exif
from uvbrdf.errors import UvbrdfError

__all__ = ["PHOTO_SUFFIXES", "SourcePhoto", "list_photos", "load_photo", "apply_orientation",
           "decode_preview"]

#: Photo file suffixes (lower case) -> decoder.
PHOTO_SUFFIXES: dict[str, str] = {
    ".jpg": "jpeg", ".jpeg": "jpeg", ".heic": "heif", ".heif": "heif", ".hif": "heif",
    ".dng": "raw", ".png": "png", ".tif": "tiff", ".tiff": "tiff",
}


@dataclass
class SourcePhoto:
    """One decoded input photo, upright (EXIF orientation applied).

    Attributes
    ----------
    path : Path
        The original file.
    image : (H, W) or (H, W, 3) uint8 or uint16
        Pixels as stored: uint8 = display-referred (sRGB), uint16 = linear (RAW, 16-bit files).
    exif : dict
        :func:`uvbrdf.capture.files.capture_io.read_exif` of the original (orientation included).
    white_balance : tuple of float or None
        RAW only: the camera's as-shot white-balance multipliers (R, G, B), G = 1.
    shape : tuple of int
        The upright image's shape, also when ``image`` was not kept (``pixels=False``).
    dtype : numpy dtype
        ``uint8`` or ``uint16``.
    """

    path: Path
    image: NDArray[Any] | None
    exif: dict[str, Any] = field(default_factory=dict)
    white_balance: tuple[float, float, float] | None = None
    shape: tuple[int, ...] = ()
    dtype: Any = None

    def __post_init__(self) -> None:
        if self.image is not None:
            self.shape = tuple(int(v) for v in self.image.shape)
            self.dtype = self.image.dtype

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return int(self.shape[1]), int(self.shape[0])

    @property
    def grey(self) -> bool:
        return len(self.shape) == 2

    def without_pixels(self) -> SourcePhoto:
        """The same metadata, the pixels dropped (to hold many photos' headers)."""
        return SourcePhoto(self.path, None, self.exif, self.white_balance, self.shape,
                           self.dtype)


def list_photos(folder: str | Path) -> list[Path]:
    """The photos of a folder (suffixes in :data:`PHOTO_SUFFIXES`), sorted by name.

    RAW + JPEG/HEIC pairs with the same stem keep only the RAW.  Sub-folders and other files
    are ignored.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> for n in ("b.JPG", "a.dng", "a.jpg", "notes.txt"):
    ...     _ = (d / n).write_bytes(b"")
    >>> [p.name for p in list_photos(d)]
    ['a.dng', 'b.JPG']
    """
    folder = Path(folder)
    files = sorted((p for p in folder.iterdir()
                    if p.is_file() and p.suffix.lower() in PHOTO_SUFFIXES
                    and not p.name.startswith(".")), key=lambda p: p.name.lower())
    raw_stems = {p.stem.lower() for p in files if PHOTO_SUFFIXES[p.suffix.lower()] == "raw"}
    return [p for p in files if PHOTO_SUFFIXES[p.suffix.lower()] == "raw"
            or p.stem.lower() not in raw_stems]


def apply_orientation(image: NDArray[Any], orientation: int | None) -> NDArray[Any]:
    """Apply an EXIF orientation (tag 0x0112, values 1-8, TIFF 6.0 / CIPA DC-008) to pixels.

    The result is the image as it should be displayed (row 0 at the top).

    Examples
    --------
    >>> a = np.arange(6).reshape(2, 3)
    >>> apply_orientation(a, 6).tolist()   # "rotate 90 CW to display"
    [[3, 0], [4, 1], [5, 2]]
    >>> apply_orientation(a, 1) is a
    True
    """
    o = int(orientation or 1)
    if o == 1:
        return image
    ops: dict[int, Callable[[NDArray[Any]], NDArray[Any]]] = {
        2: lambda a: a[:, ::-1],
        3: lambda a: a[::-1, ::-1],
        4: lambda a: a[::-1],
        5: lambda a: np.swapaxes(a, 0, 1),
        6: lambda a: np.rot90(a, -1),
        7: lambda a: np.swapaxes(a, 0, 1)[::-1, ::-1],
        8: lambda a: np.rot90(a, 1),
    }
    if o not in ops:
        raise UvbrdfError(f"EXIF orientation must be 1..8, got {orientation}")
    return np.ascontiguousarray(ops[o](image))


def register_heif_opener(path: Path) -> None:
    """Register pillow-heif's HEIC/HEIF opener with Pillow, or say which package the photo
    ``path`` needs."""
    try:
        import pillow_heif
    except ImportError as e:
        raise UvbrdfError(
            f"{path}: reading HEIC/HEIF photos needs pillow-heif (pip install pillow-heif), or "
            "export the photos as JPEG") from e
    pillow_heif.register_heif_opener()


def load_photo(path: str | Path, pixels: bool = True) -> SourcePhoto:
    """Decode one input photo upright, with its EXIF (see the module docstring for formats).

    With ``pixels=False`` only the metadata (shape, type, EXIF, white balance) is returned; a
    RAW file is then not demosaiced at all.

    Examples
    --------
    >>> import tempfile, cv2
    >>> p = Path(tempfile.mkdtemp()) / "a.png"
    >>> _ = cv2.imwrite(str(p), np.zeros((4, 6), np.uint16))
    >>> ph = load_photo(p)
    >>> ph.size, ph.image.dtype.name, ph.grey
    ((6, 4), 'uint16', True)
    """
    import cv2

    path = Path(path)
    kind = PHOTO_SUFFIXES.get(path.suffix.lower())
    if kind is None:
        raise UvbrdfError(f"{path}: not a photo this tool reads (JPEG, HEIC/HEIF, DNG, PNG, TIFF)")
    if not path.is_file():
        raise UvbrdfError(f"{path}: photo file does not exist")
    if kind == "raw":
        return _load_raw(path, pixels)
    if kind == "heif":
        register_heif_opener(path)
        from PIL import Image, ImageOps

        try:
            with Image.open(path) as im:
                exif = _exif_of_pil(im)
                up = ImageOps.exif_transpose(im)
                heif = np.asarray(up.convert("L" if up.mode in ("L", "I;16") else "RGB"))
        except Exception as e:
            raise UvbrdfError(f"{path}: cannot decode the HEIC/HEIF photo ({e})") from e
        exif["width"], exif["height"] = int(heif.shape[1]), int(heif.shape[0])
        ph = SourcePhoto(path, heif, exif)
        return ph if pixels else ph.without_pixels()
    exif = read_exif(path)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)  # as stored: EXIF orientation not applied
    if img is None:
        raise UvbrdfError(f"{path}: cannot decode the image (corrupt or unsupported format)")
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    if img.ndim == 3:
        img = np.ascontiguousarray(img[..., ::-1])
        if img.shape[2] == 1:
            img = img[..., 0]
    if img.dtype not in (np.uint8, np.uint16):
        raise UvbrdfError(f"{path}: pixel type {img.dtype} is not supported (8- or 16-bit only)")
    img = apply_orientation(img, exif.get("orientation"))
    ph = SourcePhoto(path, img, exif)
    return ph if pixels else ph.without_pixels()


def _exif_of_pil(im: Any) -> dict[str, Any]:
    from uvbrdf.capture.files.exif import exif_fields

    tags = dict(im.getexif())
    tags.update(dict(im.getexif().get_ifd(0x8769)))
    return exif_fields(tags)


def _load_raw(path: Path, pixels: bool = True) -> SourcePhoto:
    try:
        import rawpy
    except ImportError as e:  # pragma: no cover - rawpy is a dependency
        raise UvbrdfError(f"{path}: reading DNG needs rawpy (pip install rawpy)") from e
    from uvbrdf.capture.files.exif import exif_fields, parse_exif_jpeg

    rgb = None
    try:
        with rawpy.imread(str(path)) as raw:
            wb = [float(v) for v in raw.camera_whitebalance[:3]]
            sz = raw.sizes
            shape: tuple[int, ...] = ((sz.width, sz.height, 3) if sz.flip in (5, 6) else
                                      (sz.height, sz.width, 3))
            if pixels:
                rgb = raw.postprocess(gamma=(1, 1), no_auto_bright=True, output_bps=16,
                                      use_camera_wb=True)  # user_flip default: the file's flip
                shape = rgb.shape
    except Exception as e:  # rawpy raises its own LibRawError family
        raise UvbrdfError(f"{path}: cannot read as a camera RAW/DNG file ({e})") from e
    exif = exif_fields(parse_exif_jpeg(path.read_bytes()))
    exif.pop("orientation", None)  # applied by LibRaw
    exif["width"], exif["height"] = int(shape[1]), int(shape[0])
    g = wb[1] if wb[1] > 0 else 1.0
    return SourcePhoto(path, rgb, exif, (wb[0] / g, 1.0, wb[2] / g), tuple(shape),
                       np.dtype(np.uint16))


def decode_preview(path: str | Path, max_side: int = 800) -> NDArray[np.uint8]:
    """Decode a photo file completely and strictly; a grey preview at most ``max_side`` pixels.

    A truncated file (a copy stopped half-way, a card pulled out) is an error here, not a photo
    with a grey or smeared lower part: JPEG, PNG and TIFF go through Pillow with truncated
    images refused (``ImageFile.LOAD_TRUNCATED_IMAGES`` off: the decoder must reach the end of
    the data, JPEG's EOI marker included), a JPEG at a reduced DCT scale (Pillow's ``draft``,
    which still reads every entropy-coded segment); HEIC and RAW through :func:`load_photo`.
    The preview is for quick checks (is a board in view, is the photo dark), not measurement.

    Raises
    ------
    UvbrdfError
        ``"<file>: cannot be read (<reason>)"``, naming the file and what is wrong.

    Examples
    --------
    >>> import tempfile, cv2
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = cv2.imwrite(str(d / "a.jpg"), np.full((60, 80, 3), 200, np.uint8))
    >>> decode_preview(d / "a.jpg", max_side=40).shape
    (30, 40)
    >>> _ = (d / "cut.jpg").write_bytes((d / "a.jpg").read_bytes()[:300])
    >>> try:
    ...     decode_preview(d / "cut.jpg")
    ... except UvbrdfError as e:
    ...     print(str(e).split(": ", 1)[1].split(" (")[0])
    truncated or corrupt: the file ends before the image does
    """
    import cv2

    path = Path(path)
    kind = PHOTO_SUFFIXES.get(path.suffix.lower())
    if kind in ("raw", "heif"):
        img = load_photo(path).image
        assert img is not None
        g = _grey8(img)
    else:
        from PIL import Image, ImageFile, UnidentifiedImageError

        old = ImageFile.LOAD_TRUNCATED_IMAGES
        ImageFile.LOAD_TRUNCATED_IMAGES = False
        try:
            with Image.open(path) as im:
                if kind == "jpeg":
                    im.draft("L", (max_side, max_side))
                im.load()
                g = _grey8(np.asarray(im))
        except (OSError, SyntaxError, ValueError, UnidentifiedImageError) as e:
            text = str(e)
            why = ("truncated or corrupt: the file ends before the image does"
                   if "truncated" in text.lower() or "end of" in text.lower() else
                   f"not a readable image: {text}")
            raise UvbrdfError(f"{path}: {why} (copy it again from the camera, or "
                              "remove it)") from None
        finally:
            ImageFile.LOAD_TRUNCATED_IMAGES = old
    s = max_side / max(g.shape)
    if s < 1:
        g = np.asarray(cv2.resize(g, None, fx=s, fy=s, interpolation=cv2.INTER_AREA), np.uint8)
    return np.ascontiguousarray(g)


def _grey8(img: NDArray[Any]) -> NDArray[np.uint8]:
    """8-bit grey of a decoded image (16-bit scaled down, colour averaged)."""
    a = np.asarray(img)
    if a.ndim == 3:
        a = a[..., :3].mean(axis=-1)
    if a.dtype == np.uint16 or (a.dtype.kind in "iu" and a.size and a.max() > 255):
        a = a / 257.0
    return np.clip(np.asarray(a, np.float64), 0, 255).astype(np.uint8)
