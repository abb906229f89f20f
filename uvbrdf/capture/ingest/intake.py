r"""From a folder of phone photos (or a video) to a capture directory: ``uvbrdf init``.

Hui et al. (ICCV 2017), Sec. 4: about 100 hand-held flash photos of the sample with the four
boards in view, from a phone whose intrinsics are known.  :func:`init_capture` turns what a phone
produces into the ``uvbrdf-capture/1`` directory (:mod:`uvbrdf.capture.files.capture_io`) that
:func:`uvbrdf.capture.alignment.align.align_capture` reads:

* **Photos**: JPEG, HEIC/HEIF (through pillow-heif), DNG (through rawpy: demosaiced with a linear
  curve and the camera's white balance, written as 16-bit linear PNG), PNG and TIFF (8-bit =
  sRGB, 16-bit = linear).  When a phone wrote RAW + JPEG pairs (same file stem) the RAW is used.
* **Video** (``.mp4``, ``.mov``, ...; decoded with PyAV) filmed with the torch on: the video is
  cut into ``n_frames`` equal stretches of time and from each the sharpest frame (variance of the
  Laplacian, :func:`uvbrdf.capture.alignment.align.blur_metric`) in which all boards of the target
  are found (:func:`uvbrdf.capture.alignment.align.detect_boards`) is kept.
* **EXIF**: focal length and its 35 mm equivalent, exposure time, ISO, orientation (applied to
  the pixels, so every written photo is upright and its EXIF orientation is 1), white balance.
  A warning says when exposure, ISO or white balance vary between photos (lock them: the method
  compares intensities across photos), when the white balance was automatic and when the flash
  did not fire, and when JPEG/HEIC photos carry no exposure time at all (then nothing can show
  that exposure stayed the same).
* **Every photo is decoded completely** (:func:`uvbrdf.capture.files.source_photos.decode_preview`):
  a truncated or unreadable file is dropped with its name and the reason, and when that leaves
  fewer than :data:`MIN_PHOTOS` photos ``init`` stops with an error naming them.  The decoded
  preview also gets a quick look for the target (:func:`board_in_view`, on a downscaled grey
  image): the photos where no board is seen are named, so that a target out of view, a dark
  room or a target too small in the frame shows at ``init``, not half-way through ``run``.
* **Radiometric calibration**: a photo capture's flash intensity is measured on the target's
  paper-white squares in every photo, so ``capture.json`` states
  ``"radiometric_calibration": "calibrated"``.
* **Warnings** are printed and recorded in ``capture.json`` (``intake.warnings``), where
  ``uvbrdf run`` reads them for its report.
* **Intrinsics**: an ``intrinsics.json`` from ``uvbrdf calibrate`` (copied into the capture and
  referenced as ``"camera": {"intrinsics": "intrinsics.json"}``), else the EXIF 35 mm-equivalent
  focal length (written as the ``camera`` with its source named, no distortion), else none: then
  :func:`uvbrdf.capture.alignment.align.align_capture` self-calibrates from the boards over all
  photos, and ``init`` says so.
* **Flash**: the offset from ``flash_offset`` (metres, camera frame: x right, y down, z forward;
  measure it on the phone's back from the lens centre to the flash centre).  No table of phones
  is built in: no phone maker publishes the lens-to-flash distance in a citable document we
  could find, and a guessed number would silently bias every normal.  Without ``flash_offset``
  the printed default is used: the flash at the lens (offset 0, the paper's collocated
  approximation), falloff exponent 0, and the capture records ``"source": "default ..."``.

The capture is assembled in a temporary sibling folder, checked by reading it back
(:func:`uvbrdf.capture.files.capture_io.read_capture`, schema included) and moved into place at the
end; an existing output folder is refused unless ``force=True``; a failure leaves nothing.
"""

from __future__ import annotations

import datetime
import json
import shutil
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.files.capture_io import (
    CAPTURE_FORMAT,
    CameraModel,
    read_capture,
    read_intrinsics,
)
from uvbrdf.capture.files.exif import intrinsics_from_exif
from uvbrdf.capture.files.source_photos import (
    PHOTO_SUFFIXES,
    SourcePhoto,
    decode_preview,
    list_photos,
    load_photo,
    register_heif_opener,
)
from uvbrdf.capture.ingest.video_frames import VIDEO_SUFFIXES, select_video_frames
from uvbrdf.capture.printed_target.target_layout import TargetLayout, default_layout
from uvbrdf.common.colour import write_png
from uvbrdf.common.moved import moved_names
from uvbrdf.common.outputs import partial_path, sweep_stale_partials
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError

__all__ = [
    "DEFAULT_FLASH_OFFSET_M",
    "init_capture",
    "board_in_view",
    "survey_boards",
    "no_board_advice",
    "capture_warnings",
    "stop_without_boards",
    "MIN_PHOTOS",
]

#: names this module used to re-export, each now imported from where it is defined (a
#: DeprecationWarning on first use here; they go in the next release)
__getattr__ = moved_names(__name__, {
    "apply_orientation": "uvbrdf.capture.files.source_photos.apply_orientation",
})

#: Fewest readable photos a capture folder is written with when some had to be dropped (the
#: alignment needs at least three).
MIN_PHOTOS = 3

#: The flash offset used when none is given: at the lens (collocated approximation).
DEFAULT_FLASH_OFFSET_M = (0.0, 0.0, 0.0)


# -- a quick look for the target ---------------------------------------------------------------
def board_in_view(grey: NDArray[np.uint8], layout: TargetLayout) -> bool:
    """Whether a (downscaled) grey photo shows one of the target's boards, at a quick look.

    OpenCV's sector-based checkerboard detector (Duda & Frese 2018,
    ``cv2.findChessboardCornersSB`` with image normalisation) is tried with the two largest
    board patterns of ``layout``; a ChArUco layout is looked for by its markers
    (:func:`uvbrdf.capture.alignment.detect.detect_boards`).  It is a screening test: True means a
    board is there; False means none was found at this scale, which with a whole photo is nearly
    always a target out of view, a photo too dark, or a target too small in the frame.

    Examples
    --------
    >>> from uvbrdf.capture.printed_target.target import render_target
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
    >>> lay = default_layout("A5")
    >>> page = render_target(lay, dpi=60)
    >>> board_in_view(page if page.ndim == 2 else page[..., 0], lay)
    True
    >>> board_in_view(np.full((300, 400), 128, np.uint8), lay)
    False
    """
    import cv2

    g = np.ascontiguousarray(grey if grey.ndim == 2 else grey[..., 0]).astype(np.uint8)
    if layout.is_charuco:
        from uvbrdf.capture.alignment.detect import detect_boards

        return bool(detect_boards(g, layout))
    sizes = sorted({(b.cols, b.rows) for b in layout.boards}, key=lambda s: -s[0] * s[1])
    for size in sizes[:2]:
        ok, c = cv2.findChessboardCornersSB(g, size, flags=cv2.CALIB_CB_NORMALIZE_IMAGE)
        if ok and c is not None:
            return True
    return False


def survey_boards(files: Sequence[Path], layout: TargetLayout, limit: int | None = None,
                  stop_at_first: bool = False) -> dict[str, Any]:
    """Look quickly for the target in photo files (:func:`board_in_view` on a preview).

    Returns a dict with ``seen`` and ``unseen`` (file names), ``unreadable`` (name -> reason)
    and ``brightness`` (name -> median grey level of the preview, 0-255).  ``limit`` looks at
    the first photos only; ``stop_at_first`` stops at the first photo that shows a board.

    Examples
    --------
    >>> import tempfile, cv2
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = cv2.imwrite(str(d / "grey.png"), np.full((60, 80), 30, np.uint8))
    >>> r = survey_boards([d / "grey.png"], default_layout("A5"))
    >>> r["unseen"], r["brightness"]
    (['grey.png'], {'grey.png': 30.0})
    """
    out: dict[str, Any] = {"seen": [], "unseen": [], "unreadable": {}, "brightness": {}}
    for p in list(files)[:limit]:
        p = Path(p)
        try:
            g = decode_preview(p)
        except UvbrdfError as e:
            out["unreadable"][p.name] = str(e).split(": ", 1)[-1]
            continue
        out["brightness"][p.name] = float(np.median(g))
        if board_in_view(g, layout):
            out["seen"].append(p.name)
            if stop_at_first:
                break
        else:
            out["unseen"].append(p.name)
    return out


def no_board_advice(names: Sequence[str], brightness: dict[str, float]) -> str:
    """What to fix when photos show no board: named photos and the likely causes, darkest
    first when they are dark.

    Examples
    --------
    >>> no_board_advice(["a.jpg", "b.jpg"], {"a.jpg": 4.0, "b.jpg": 6.0})  # doctest: +ELLIPSIS
    'a.jpg, b.jpg: ... too dark (median grey level 4-6 of 255)...'
    """
    shown = ", ".join(names[:8]) + (f" and {len(names) - 8} more" if len(names) > 8 else "")
    levels = [brightness[n] for n in names if n in brightness]
    dark = bool(levels) and max(levels) < 25
    causes = ["the target is not in view (keep all four boards in every photo)",
              "too dark" + (f" (median grey level {min(levels):.0f}-{max(levels):.0f} of 255)"
                            if dark else "") + " (the flash must light the target)",
              "the target is too small in the frame (hold the phone 15-40 cm above it)"]
    if dark:
        causes.insert(0, causes.pop(1))
    return f"{shown}: no board of the target seen; likely causes: " + "; ".join(causes)


def capture_warnings(capture_dir: Path) -> list[str]:
    """What to know about a capture before reading its results: the warnings ``uvbrdf init``
    recorded in ``capture.json`` (``intake.warnings``) and the radiometric assumption when the
    capture states none (``run.json``'s ``capture_warnings``).

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = (d / "capture.json").write_text('{"intake": {"warnings": ["exposure varies"]}}')
    >>> capture_warnings(d)[0], capture_warnings(d)[1][:40]
    ('exposure varies', 'capture.json states no radiometric_calib')
    """
    try:
        doc = json.loads((Path(capture_dir) / "capture.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    if not isinstance(doc, dict):
        return []
    intake = doc.get("intake")
    found = intake.get("warnings", []) if isinstance(intake, dict) else []
    out = [str(w) for w in found if str(w)]
    if "radiometric_calibration" not in doc:
        out.append("capture.json states no radiometric_calibration: the capture is taken as "
                   "uncalibrated (the flash's scale and white balance are estimated)")
    return out


def stop_without_boards(capture_dir: Path, first: int = 6) -> None:
    """Stop before the alignment when the first photos of a photo capture show no board.

    The alignment's board search costs up to tens of seconds a photo when no board is there; a
    quick look at the first ``first`` photos (:func:`uvbrdf.capture.ingest.intake.survey_boards`)
    that finds none stops the run at once, naming them and what to fix.

    Examples
    --------
    >>> # see tests/test_bad_inputs.py: `uvbrdf run` on photos without the target
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cap = read_capture(capture_dir)
    if cap.kind != "photos" or cap.target is None:
        return
    files = [cap.root / p.file for p in cap.photos]
    look = survey_boards(files, cap.target, limit=first, stop_at_first=True)
    if look["seen"] or not look["unseen"]:
        return
    sources = {}          # the names the user gave the photos (``uvbrdf init`` records them)
    try:
        doc = json.loads((cap.root / "capture.json").read_text(encoding="utf-8"))
        sources = {Path(e["file"]).name: str(e["source"]) for e in doc.get("photos", [])
                   if isinstance(e, dict) and e.get("source") and e.get("file")}
    except (OSError, ValueError, TypeError, AttributeError):
        pass
    names = [f"{n} ({sources[n]})" if n in sources else n for n in look["unseen"]]
    light = {f"{n} ({sources[n]})" if n in sources else n: v
             for n, v in look["brightness"].items()}
    advice = no_board_advice(names, light)
    raise UvbrdfError(f"{capture_dir}: the first {len(look['unseen'])} photos show no board, so "
                      f"the run stopped before aligning: {advice}; retake the photos")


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
    if out.exists() and not out.is_dir():
        raise UvbrdfError(f"{out}: is a file, not a folder; choose another --out")
    if out.exists() and not force:
        raise UvbrdfError(f"{out}: already exists; choose another --out or pass --force to "
                          "replace it")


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
        Progress bars; print what was found and decided.

    Returns
    -------
    Path of the capture folder.

    Examples
    --------
    >>> import tempfile
    >>> from uvbrdf.capture.files.photo_io import write_grey_photos
    >>> src = Path(tempfile.mkdtemp())
    >>> _ = write_grey_photos(src, 2, (6, 8), 128, "{}.png")
    >>> out = init_capture(src, src.parent / (src.name + "-cap"), flash_offset=[0.01, 0, 0],
    ...                    progress=False, verbose=False)
    >>> from uvbrdf.capture.files.capture_io import read_capture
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
    warned: list[str] = []

    def warn(msg: str) -> None:
        notes.append(msg)
        warned.append(msg)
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
        dropped: dict[str, str] = {}
        unseen: list[str] = []
        brightness: dict[str, float] = {}
        for p in progress_bar(files, len(files), "reading photos", progress,
                              leave=False):
            try:
                preview = decode_preview(p)        # the whole file, strictly: truncation shows
                ph = load_photo(p, pixels=False)   # metadata only: memory stays small
            except UvbrdfError as e:
                dropped[p.name] = str(e).split(": ", 1)[-1]
                continue
            brightness[p.name] = float(np.median(preview))
            if not board_in_view(preview, layout):
                unseen.append(p.name)
            photos.append(ph)
        for name, why in dropped.items():
            warn(f"{name}: dropped ({why})")
        if dropped and len(photos) < MIN_PHOTOS:
            raise UvbrdfError(
                f"{source}: only {len(photos)} of {len(files)} photos can be read (need >= "
                f"{MIN_PHOTOS}); " + "; ".join(f"{n}: {w}" for n, w in list(dropped.items())[:3])
                + (" ..." if len(dropped) > 3 else ""))
        if unseen:
            warn(f"{source}: {len(unseen)} of {len(photos)} photos show no board at a quick look"
                 f" ({no_board_advice(unseen, brightness)}); `uvbrdf align` drops photos "
                 "whose boards it cannot find")
        sizes = {ph.size for ph in photos}
        kinds = {PHOTO_SUFFIXES[ph.path.suffix.lower()] for ph in photos}
        _say(verbose, f"{source}: {len(photos)} photos ({', '.join(sorted(kinds))})")
    if len(sizes) > 1:
        by: dict[tuple[int, int], str] = {}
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
        if kinds & {"jpeg", "heif"} and not any(ph.exif.get("exposure_s") for ph in photos):
            warn(f"{source}: the photos' EXIF holds no exposure time, so nothing shows that it "
                 "stayed the same: exposure may vary between photos; lock exposure (AE lock, "
                 "fixed ISO and shutter) and keep the camera app's EXIF")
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
    sweep_stale_partials(out)
    tmp = partial_path(out)
    tmp.mkdir()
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
            for i, ph in enumerate(progress_bar(photos, len(photos), "writing photos",
                                                    progress, leave=False)):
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
        doc["radiometric_calibration"] = "calibrated"  # E_q from the target's white squares
        doc["photos"] = entries
        doc["intake"] = {
            "tool": f"uvbrdf init {_version()}",
            "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "source": str(source), "kind": "video" if is_video else "photos",
            "camera": {k2: exif0[k2] for k2 in ("make", "model", "focal_mm", "focal_35mm")
                       if k2 in exif0},
            "size": [width, height], "notes": notes, "warnings": warned,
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
        write_png(tmp / name, img, exif=_exif_bytes(ph) if img.dtype == np.uint8 else None)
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
        register_heif_opener(ph.path)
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
        old = partial_path(out, "old")
        out.rename(old)
        try:
            tmp.rename(out)
        except BaseException:
            old.rename(out)
            raise
        shutil.rmtree(old, ignore_errors=True)
    else:
        tmp.rename(out)
