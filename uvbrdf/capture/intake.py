r"""From a folder of phone photos (or a video) to a capture directory: ``uvbrdf init``.

Hui et al. (ICCV 2017), Sec. 4: about 100 hand-held flash photos of the sample with the four
boards in view, from a phone whose intrinsics are known.  :func:`init_capture` turns what a phone
produces into the ``uvbrdf-capture/1`` directory (:mod:`uvbrdf.capture.capture_io`) that
:func:`uvbrdf.capture.align.align_capture` reads:

* **Photos**: JPEG, HEIC/HEIF (through pillow-heif), DNG (through rawpy: demosaiced with a linear
  curve and the camera's white balance, written as 16-bit linear PNG), PNG and TIFF (8-bit =
  sRGB, 16-bit = linear).  When a phone wrote RAW + JPEG pairs (same file stem) the RAW is used.
* **Video** (``.mp4``, ``.mov``, ...; decoded with PyAV) filmed with the torch on: the video is
  cut into ``n_frames`` equal stretches of time and from each the sharpest frame (variance of the
  Laplacian, :func:`uvbrdf.capture.align.blur_metric`) in which all boards of the target are
  found (:func:`uvbrdf.capture.align.detect_boards`) is kept.
* **EXIF**: focal length and its 35 mm equivalent, exposure time, ISO, orientation (applied to
  the pixels, so every written photo is upright and its EXIF orientation is 1), white balance.
  A warning says when exposure, ISO or white balance vary between photos (lock them: the method
  compares intensities across photos), when the white balance was automatic and when the flash
  did not fire.
* **Intrinsics**: an ``intrinsics.json`` from ``uvbrdf calibrate`` (copied into the capture and
  referenced as ``"camera": {"intrinsics": "intrinsics.json"}``), else the EXIF 35 mm-equivalent
  focal length (written as the ``camera`` with its source named, no distortion), else none: then
  :func:`uvbrdf.capture.align.align_capture` self-calibrates from the boards over all photos, and
  ``init`` says so.
* **Flash**: the offset from ``flash_offset`` (metres, camera frame: x right, y down, z forward;
  measure it on the phone's back from the lens centre to the flash centre).  No table of phones
  is built in: no phone maker publishes the lens-to-flash distance in a citable document we
  could find, and a guessed number would silently bias every normal.  Without ``flash_offset``
  the printed default is used: the flash at the lens (offset 0, the paper's collocated
  approximation), falloff exponent 0, and the capture records ``"source": "default ..."``.

The capture is assembled in a temporary sibling folder, checked by reading it back
(:func:`uvbrdf.capture.capture_io.read_capture`, schema included) and moved into place at the
end; an existing output folder is refused unless ``force=True``; a failure leaves nothing.
"""

from __future__ import annotations

import datetime
import json
import shutil
import tempfile
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.capture_io import (
    CAPTURE_FORMAT,
    CameraModel,
    read_capture,
    read_intrinsics,
)
from uvbrdf.capture.exif import intrinsics_from_exif, read_exif
from uvbrdf.capture.target_layout import TargetLayout, default_layout
from uvbrdf.errors import UvbrdfError

__all__ = [
    "PHOTO_SUFFIXES",
    "VIDEO_SUFFIXES",
    "DEFAULT_FLASH_OFFSET_M",
    "SourcePhoto",
    "list_photos",
    "load_photo",
    "apply_orientation",
    "select_video_frames",
    "init_capture",
]

#: Photo file suffixes (lower case) -> decoder.
PHOTO_SUFFIXES: dict[str, str] = {
    ".jpg": "jpeg", ".jpeg": "jpeg", ".heic": "heif", ".heif": "heif", ".hif": "heif",
    ".dng": "raw", ".png": "png", ".tif": "tiff", ".tiff": "tiff",
}
#: Video file suffixes (lower case).
VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".avi", ".mkv", ".webm", ".3gp")
#: The flash offset used when none is given: at the lens (collocated approximation).
DEFAULT_FLASH_OFFSET_M = (0.0, 0.0, 0.0)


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
        :func:`uvbrdf.capture.capture_io.read_exif` of the original (orientation included).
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


def _heif_opener(path: Path) -> None:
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
        _heif_opener(path)
        from PIL import Image, ImageOps

        try:
            with Image.open(path) as im:
                exif = _exif_of_pil(im)
                up = ImageOps.exif_transpose(im)
                img = np.asarray(up.convert("L" if up.mode in ("L", "I;16") else "RGB"))
        except Exception as e:
            raise UvbrdfError(f"{path}: cannot decode the HEIC/HEIF photo ({e})") from e
        exif["width"], exif["height"] = int(img.shape[1]), int(img.shape[0])
        ph = SourcePhoto(path, img, exif)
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
    from uvbrdf.capture.exif import _exif_fields

    tags = dict(im.getexif())
    tags.update(dict(im.getexif().get_ifd(0x8769)))
    return _exif_fields(tags)


def _load_raw(path: Path, pixels: bool = True) -> SourcePhoto:
    try:
        import rawpy
    except ImportError as e:  # pragma: no cover - rawpy is a dependency
        raise UvbrdfError(f"{path}: reading DNG needs rawpy (pip install rawpy)") from e
    from uvbrdf.capture.exif import _exif_fields, _parse_exif_jpeg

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
    exif = _exif_fields(_parse_exif_jpeg(path.read_bytes()))
    exif.pop("orientation", None)  # applied by LibRaw
    exif["width"], exif["height"] = int(shape[1]), int(shape[0])
    g = wb[1] if wb[1] > 0 else 1.0
    return SourcePhoto(path, rgb, exif, (wb[0] / g, 1.0, wb[2] / g), tuple(shape),
                       np.dtype(np.uint16))


# -- video ------------------------------------------------------------------------------------
def _open_video(path: Path) -> Any:
    try:
        import av
    except ImportError as e:
        raise UvbrdfError(f"{path}: reading video needs PyAV (pip install av)") from e
    try:
        c = av.open(str(path))
    except Exception as e:
        raise UvbrdfError(f"{path}: cannot open as a video ({e})") from e
    if not c.streams.video:
        c.close()
        raise UvbrdfError(f"{path}: holds no video stream")
    return c


def _frames(path: Path) -> Any:
    """(index, time_s, upright uint8 RGB) for every frame of the first video stream."""
    c = _open_video(path)
    try:
        s = c.streams.video[0]
        s.thread_type = "AUTO"
        for i, fr in enumerate(c.decode(s)):
            img = fr.to_ndarray(format="rgb24")
            rot = int(getattr(fr, "rotation", 0) or 0) % 360
            if rot:  # the display matrix: counter-clockwise degrees to display upright
                img = np.ascontiguousarray(np.rot90(img, rot // 90))
            t = float(fr.time) if fr.time is not None else float(i)
            yield i, t, img
    except UvbrdfError:
        raise
    except Exception as e:
        raise UvbrdfError(f"{path}: cannot decode the video ({e})") from e
    finally:
        c.close()


def select_video_frames(
    video: str | Path,
    layout: TargetLayout,
    n_frames: int = 40,
    *,
    blur_ratio: float = 0.5,
    candidates_per_stretch: int = 3,
    progress: bool = True,
) -> list[tuple[float, float, tuple[int, int], bytes]]:
    """Pick sharp frames of a torch-lit video in which every board of the target is found.

    Pass 1 scores every frame's sharpness (variance of the Laplacian on a 320-pixel-wide grey
    copy, Pech-Pacheco et al. 2000); frames below ``blur_ratio`` x the median are motion-blurred
    and skipped.  The video is cut into ``n_frames`` equal stretches of frames; pass 2 runs the
    board detector on the ``candidates_per_stretch`` sharpest frames of each stretch and keeps
    the sharpest one with all boards.

    Returns
    -------
    list of (time_s, sharpness, (width, height), PNG bytes), in time order
        The frames PNG-encoded (RGB, lossless), so that 40 frames of a 4K video take tens of
        megabytes, not a gigabyte.

    Raises
    ------
    UvbrdfError
        No frame decodes, or no frame shows all boards.

    Examples
    --------
    >>> # see tests/test_intake.py (a short video of the target written with PyAV)
    """
    import cv2

    from uvbrdf.capture.align import detect_boards

    video = Path(video)
    if n_frames < 1:
        raise UvbrdfError(f"n_frames must be >= 1, got {n_frames}")
    sharp: list[float] = []
    for _i, _t, img in _bar(_frames(video), None, "scoring video frames", progress):
        g = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        if g.shape[1] > 320:
            g = cv2.resize(g, (320, max(1, round(g.shape[0] * 320 / g.shape[1]))),
                           interpolation=cv2.INTER_AREA)
        sharp.append(float(cv2.Laplacian(g, cv2.CV_64F).var()))
    if not sharp:
        raise UvbrdfError(f"{video}: no frame could be decoded")
    s = np.asarray(sharp)
    ok = s >= blur_ratio * float(np.median(s))
    edges = np.linspace(0, len(s), min(n_frames, len(s)) + 1).round().astype(int)
    want: dict[int, int] = {}  # frame index -> stretch
    for k in range(len(edges) - 1):
        idx = np.arange(edges[k], edges[k + 1])
        idx = idx[ok[idx]]
        for i in idx[np.argsort(-s[idx])][:candidates_per_stretch]:
            want[int(i)] = k
    best: dict[int, tuple[float, float, tuple[int, int], bytes]] = {}
    need = set(layout.board_ids)
    checked = 0
    for i, t, img in _bar(_frames(video), len(s), "finding boards in frames", progress):
        k = want.get(i)
        if k is None or (k in best and best[k][1] >= s[i]):
            continue
        checked += 1
        if set(detect_boards(img, layout)) >= need:
            ok_png, png = cv2.imencode(".png", np.ascontiguousarray(img[..., ::-1]))
            if not ok_png:
                raise UvbrdfError(f"{video}: cannot encode frame {i} as PNG")
            best[k] = (t, float(s[i]), (img.shape[1], img.shape[0]), png.tobytes())
    if not best:
        raise UvbrdfError(
            f"{video}: no usable frame: none of the {checked} sharpest frames (of {len(s)}) "
            f"shows all {len(need)} boards ({', '.join(sorted(need))}); film the whole target "
            "slowly, torch on, boards in view")
    return [best[k] for k in sorted(best)]


def _bar(it: Any, total: int | None, desc: str, show: bool) -> Any:
    if not show:
        return it
    from tqdm.auto import tqdm

    return tqdm(it, total=total, desc=desc, leave=False)


# -- init -------------------------------------------------------------------------------------
def _say(verbose: bool, msg: str) -> None:
    if verbose:
        print(msg)


def _spread(values: Sequence[float | None]) -> tuple[float, float] | None:
    v = [float(x) for x in values if x is not None]
    if len(v) < 2:
        return None
    return min(v), max(v)


def _check_out_dir(out: Path, source: Path, force: bool) -> None:
    src = source.resolve()
    o = out.resolve()
    if o == src or src.is_relative_to(o):
        raise UvbrdfError(f"{out}: the output folder would replace the photos' folder {source}; "
                          "choose another --out")
    if out.exists() and not force:
        raise UvbrdfError(f"{out}: already exists; choose another --out or pass --force to "
                          "replace it")
    if out.exists() and not out.is_dir():
        raise UvbrdfError(f"{out}: exists and is not a folder; choose another --out")


def init_capture(
    source: str | Path,
    out_dir: str | Path,
    *,
    flash_offset: ArrayLike | None = None,
    falloff_exponent: float | None = None,
    target: str | Path | TargetLayout | None = None,
    intrinsics: str | Path | None = None,
    n_frames: int = 40,
    force: bool = False,
    progress: bool = True,
    verbose: bool = True,
) -> Path:
    """Write a ``uvbrdf-capture/1`` folder from a folder of photos or a video (module doc).

    Parameters
    ----------
    source : path
        A folder of photos, or a video file.
    out_dir : path
        The capture folder to write (``capture.json``, ``target.json``, ``photos/``); refused
        when it exists unless ``force``.
    flash_offset : (3,) array, optional
        Flash position in the camera frame, metres (OpenCV: x right, y down, z forward).
        Default :data:`DEFAULT_FLASH_OFFSET_M` (printed, and recorded as the default).
    falloff_exponent : float, optional
        k of the flash's cos^k falloff about the optical axis (default 0, isotropic).
    target : path or TargetLayout, optional
        The printed target's layout (``target.json`` from ``uvbrdf target``); default
        ``source/target.json`` when present, else the default A4 layout (printed).
    intrinsics : path, optional
        An ``intrinsics.json`` from ``uvbrdf calibrate`` (copied into the capture).
    n_frames : int
        Video: frames to keep at most.
    force : bool
        Replace an existing ``out_dir``.
    progress, verbose : bool
        tqdm bars; print what was found and decided.

    Returns
    -------
    Path of the capture folder.

    Examples
    --------
    >>> import tempfile, cv2
    >>> src = Path(tempfile.mkdtemp())
    >>> for i in range(2):
    ...     _ = cv2.imwrite(str(src / f"{i}.png"), np.full((6, 8, 3), 128, np.uint8))
    >>> out = init_capture(src, src.parent / (src.name + "-cap"), flash_offset=[0.01, 0, 0],
    ...                    progress=False, verbose=False)
    >>> from uvbrdf.capture.capture_io import read_capture
    >>> cap = read_capture(out)
    >>> len(cap), cap.encoding, cap.flash_offset.tolist()
    (2, 'srgb8', [0.01, 0.0, 0.0])
    """
    source = Path(source)
    out = Path(out_dir)
    if not source.exists():
        raise UvbrdfError(f"{source}: no such folder or video")
    if source.is_dir() and not list_photos(source):
        videos = sorted(p for p in source.iterdir()
                        if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES)
        if len(videos) == 1:  # a folder holding just the video
            source = videos[0]
        elif videos:
            raise UvbrdfError(f"{source}: holds {len(videos)} videos and no photos; name one "
                              f"video ({', '.join(v.name for v in videos[:3])})")
    is_video = source.is_file() and source.suffix.lower() in VIDEO_SUFFIXES
    if source.is_file() and not is_video:
        raise UvbrdfError(f"{source}: give a folder of photos or a video "
                          f"({', '.join(VIDEO_SUFFIXES)})")
    _check_out_dir(out, source, force)
    layout = _resolve_target(source, target, verbose)
    notes: list[str] = []

    def warn(msg: str) -> None:
        notes.append(msg)
        warnings.warn(msg, stacklevel=3)

    # -- decode ---------------------------------------------------------------------------------
    photos: list[SourcePhoto] = []
    frames: list[tuple[float, float, tuple[int, int], bytes]] = []
    if is_video:
        frames = select_video_frames(source, layout, n_frames, progress=progress)
        _say(verbose, f"video {source.name}: kept {len(frames)} sharp frames with all boards")
        sizes = {f[2] for f in frames}
        kinds = {"video"}
    else:
        files = list_photos(source)
        if not files:
            raise UvbrdfError(f"{source}: no photos here (JPEG, HEIC/HEIF, DNG, PNG or TIFF); "
                              "put the capture's photos in this folder")
        for p in _bar(files, len(files), "reading photos", progress):
            photos.append(load_photo(p, pixels=False))  # metadata only: memory stays small
        sizes = {ph.size for ph in photos}
        kinds = {PHOTO_SUFFIXES[ph.path.suffix.lower()] for ph in photos}
        _say(verbose, f"{source}: {len(photos)} photos ({', '.join(sorted(kinds))})")
    if len(sizes) > 1:
        by = {}
        for ph in photos:
            by.setdefault(ph.size, ph.path.name)
        listed = "; ".join(f"{n} is {w}x{h}" for (w, h), n in sorted(by.items()))
        rotated = len(sizes) == 2 and tuple(reversed(min(sizes))) == max(sizes)
        raise UvbrdfError(
            f"{source}: photos have different sizes ({listed}); a capture needs one camera "
            "and one image size" + ("; some photos are rotated: hold the phone in one "
                                    "orientation (rotation lock)" if rotated else
                                    ": remove the odd ones or re-export at one size"))
    width, height = next(iter(sizes))

    # -- encoding -------------------------------------------------------------------------------
    if is_video:
        encoding = "srgb8"
    else:
        depths = {np.dtype(ph.dtype).itemsize for ph in photos}
        if len(depths) > 1:
            raise UvbrdfError(f"{source}: mixes 8-bit and 16-bit photos; a capture needs one "
                              "encoding (use only the RAW/16-bit or only the 8-bit files)")
        encoding = "linear16" if depths == {2} else "srgb8"
        if any(ph.grey for ph in photos):
            warn(f"{source}: grey-scale photos: colour is lost (the reconstruction sees R = G = "
                 "B); shoot in colour for coloured materials")
        if encoding == "srgb8" and kinds & {"jpeg", "heif"}:
            notes.append("8-bit JPEG/HEIC photos are linearised with the sRGB curve, which is "
                         "only approximately the phone's tone curve; RAW (DNG) is linear")

    # -- exposure, white balance, flash ----------------------------------------------------------
    exif0 = photos[0].exif if photos else {}
    if photos:
        for key, label, unit in (("exposure_s", "exposure time", " s"), ("iso", "ISO", "")):
            sp = _spread([ph.exif.get(key) for ph in photos])
            if sp is not None and sp[1] > 1.02 * sp[0]:
                warn(f"{source}: {label} varies between photos ({sp[0]:g}-{sp[1]:g}{unit}); "
                     "lock exposure (AE lock) so that photos compare")
        wbs = {ph.exif.get("white_balance") for ph in photos} - {None}
        if len(wbs) > 1:
            warn(f"{source}: white balance varies between photos (auto in some, manual in "
                 "others); lock it")
        elif wbs == {"auto"}:
            warn(f"{source}: white balance was automatic: the phone may change it between "
                 "photos; lock it (or shoot RAW)")
        raw_wb = np.array([ph.white_balance for ph in photos if ph.white_balance is not None])
        if len(raw_wb) > 1 and np.any(np.ptp(raw_wb, axis=0) > 0.02 * raw_wb.mean(axis=0)):
            warn(f"{source}: the RAW files' as-shot white balance varies between photos "
                 f"(R/G {raw_wb[:, 0].min():.3f}-{raw_wb[:, 0].max():.3f}); lock it")
        no_flash = [ph.path.name for ph in photos if ph.exif.get("flash_fired") is False]
        if no_flash:
            warn(f"{source}: the flash did not fire in {len(no_flash)} photos "
                 f"({', '.join(no_flash[:3])}{'...' if len(no_flash) > 3 else ''}); the method "
                 "needs the flash as the only light")

    if flash_offset is not None:
        offset = np.asarray(flash_offset, dtype=np.float64).ravel()
        if offset.size != 3 or not np.all(np.isfinite(offset)):
            raise UvbrdfError(f"flash_offset must be 3 finite numbers (metres), got {flash_offset}")
        if np.linalg.norm(offset) > 0.1:
            raise UvbrdfError(f"flash_offset {offset.tolist()} m is more than 10 cm from the lens;"
                              " give it in metres (--flash-offset takes millimetres)")
        flash_src = "given (--flash-offset)"
    else:
        offset = np.asarray(DEFAULT_FLASH_OFFSET_M, dtype=np.float64)
        flash_src = "default: flash at the lens (collocated approximation), not measured"
        _say(verbose, "flash offset: not given, using the default [0, 0, 0] mm (flash at the "
                      "lens); measure it on the phone and pass --flash-offset DX DY DZ (mm)")
    k = 0.0 if falloff_exponent is None else float(falloff_exponent)
    if not (np.isfinite(k) and k >= 0):
        raise UvbrdfError(f"falloff_exponent must be >= 0, got {falloff_exponent}")
    if falloff_exponent is None:
        _say(verbose, "flash falloff exponent: not given, using 0 (isotropic)")

    # -- intrinsics -----------------------------------------------------------------------------
    camera_json: dict[str, Any] | None = None
    cam_note: str
    if intrinsics is not None:
        cam = read_intrinsics(intrinsics)
        if (cam.width, cam.height) != (width, height):
            raise UvbrdfError(
                f"{intrinsics}: calibrated for {cam.width}x{cam.height} photos, but these are "
                f"{width}x{height}; calibrate with photos of this size and orientation")
        camera_json = {"intrinsics": "intrinsics.json"}
        cam_note = f"intrinsics: {intrinsics} (fx = {cam.K[0, 0]:.1f} px)"
    elif exif0.get("focal_35mm"):
        K = intrinsics_from_exif(exif0.get("focal_mm"), width, height,
                                 focal_35mm=exif0["focal_35mm"])
        camera_json = CameraModel(K, np.zeros(5), width, height).to_json()
        camera_json["source"] = (f"EXIF FocalLengthIn35mmFilm {exif0['focal_35mm']:g} mm, "
                                 "no distortion (calibrate once with `uvbrdf calibrate`)")
        cam_note = (f"intrinsics: from EXIF, 35 mm-equivalent focal length "
                    f"{exif0['focal_35mm']:g} mm (fx = {K[0, 0]:.1f} px), no distortion; "
                    "`uvbrdf calibrate` once for better accuracy")
    else:
        cam_note = ("intrinsics: unknown (no intrinsics file, no EXIF focal length): "
                    "`uvbrdf align` will self-calibrate the camera from the boards over all "
                    "photos")
    _say(verbose, cam_note)
    notes.append(cam_note)

    # -- write ------------------------------------------------------------------------------------
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        (tmp / "photos").mkdir()
        entries: list[dict[str, Any]] = []
        if is_video:
            for i, (t, sh, _size, png) in enumerate(frames):
                name = f"photos/{i:04d}.png"
                (tmp / name).write_bytes(png)
                entries.append({"file": name, "source": source.name,
                                "frame_time_s": round(max(t, 0.0), 6),
                                "sharpness": round(sh, 3)})
        else:
            for i, ph in enumerate(_bar(photos, len(photos), "writing photos", progress)):
                entries.append(_write_source(tmp, i, ph))
        layout.save(tmp / "target.json")
        if intrinsics is not None:
            shutil.copyfile(intrinsics, tmp / "intrinsics.json")
        doc: dict[str, Any] = {"format": CAPTURE_FORMAT, "kind": "photos",
                               "target": "target.json"}
        if camera_json is not None:
            doc["camera"] = camera_json
        doc["flash"] = {"offset_m": [float(v) for v in offset], "falloff_exponent": k,
                        "source": flash_src}
        doc["encoding"] = encoding
        doc["photos"] = entries
        doc["intake"] = {
            "tool": f"uvbrdf init {_version()}",
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "source": str(source), "kind": "video" if is_video else "photos",
            "camera": {k2: exif0[k2] for k2 in ("make", "model", "focal_mm", "focal_35mm")
                       if k2 in exif0},
            "size": [width, height], "notes": notes,
        }
        (tmp / "capture.json").write_text(json.dumps(doc, indent=1) + "\n")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            read_capture(tmp)  # the schema and every file, before anything is moved into place
        tmp.chmod(0o755)
        _move_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _say(verbose, f"wrote {out}: {len(entries)} photos {width}x{height}, encoding {encoding}; "
                  f"next: uvbrdf align {out} --out stack.npz")
    return out


def _version() -> str:
    from importlib import metadata

    try:
        return metadata.version("uvbrdf")
    except metadata.PackageNotFoundError:  # pragma: no cover - a source tree without install
        return "(not installed)"


def _resolve_target(source: Path, target: str | Path | TargetLayout | None,
                    verbose: bool) -> TargetLayout:
    if isinstance(target, TargetLayout):
        return target
    if target is not None:
        return TargetLayout.load(target)
    near = (source if source.is_dir() else source.parent) / "target.json"
    if near.is_file():
        _say(verbose, f"target: {near}")
        return TargetLayout.load(near)
    _say(verbose, "target: not given, assuming the default A4 target of `uvbrdf target` "
                  "(pass --target target.json if you printed another)")
    return default_layout()


def _write_png(path: Path, img: NDArray[Any], exif: bytes | None = None) -> None:
    import cv2

    if exif is not None and img.dtype == np.uint8:
        from PIL import Image

        Image.fromarray(img).save(path, format="PNG", exif=exif)
        return
    arr = img if img.ndim == 2 else np.ascontiguousarray(img[..., ::-1])
    if not cv2.imwrite(str(path), arr):
        raise UvbrdfError(f"{path}: cannot write image")


def _write_source(tmp: Path, i: int, ph: SourcePhoto) -> dict[str, Any]:
    """Copy (when already upright and readable as is) or re-encode one photo; its JSON entry."""
    kind = PHOTO_SUFFIXES[ph.path.suffix.lower()]
    upright = int(ph.exif.get("orientation") or 1) == 1
    entry: dict[str, Any] = {}
    if kind in ("jpeg", "png", "tiff") and upright:
        name = f"photos/{i:04d}{ph.path.suffix.lower()}"
        shutil.copyfile(ph.path, tmp / name)
    else:  # rotated, HEIC or RAW: lossless PNG (8-bit keeps its EXIF, orientation reset)
        name = f"photos/{i:04d}.png"
        img = ph.image if ph.image is not None else load_photo(ph.path).image
        assert img is not None
        if img.shape != ph.shape:
            raise UvbrdfError(f"{ph.path}: decoded as {img.shape}, expected {ph.shape}")
        _write_png(tmp / name, img, _exif_bytes(ph) if img.dtype == np.uint8 else None)
    entry["file"] = name
    entry["source"] = ph.path.name
    for key in ("exposure_s", "iso"):
        v = ph.exif.get(key)
        if v is not None and v > 0:
            entry[key] = float(v)
    if ph.exif.get("white_balance") in ("auto", "manual"):
        entry["white_balance"] = ph.exif["white_balance"]
    return entry


def _exif_bytes(ph: SourcePhoto) -> bytes | None:
    """EXIF of the original with orientation 1 (for a re-encoded, upright PNG)."""
    from PIL import Image

    if ph.path.suffix.lower() in (".heic", ".heif", ".hif"):
        _heif_opener(ph.path)
    try:
        with Image.open(ph.path) as im:
            ex = im.getexif()
            if 0x0112 in ex:
                ex[0x0112] = 1
            return ex.tobytes()
    except Exception:
        return None


def _move_into_place(tmp: Path, out: Path) -> None:
    if out.exists():
        old = out.with_name(f".{out.name}.old-{tmp.name.rsplit('.', 2)[-2]}")
        out.rename(old)
        try:
            tmp.rename(out)
        except BaseException:
            old.rename(out)
            raise
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(out)
