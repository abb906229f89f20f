r"""Boards -> homographies -> camera poses -> a rectified
:class:`~uvbrdf.capture.stack.AlignedStack`.

Hui et al. (ICCV 2017), Sec. 4, "Acquisition setup and calibration": "we assume the intrinsic
matrix of the camera is known via a one-time pre-calibration ... For each view, we use the four
checker board patterns attached to the corners of the target to compute the homography. The
checker board patterns also allow us to compensate the lighting variations within each captured
image. Using the homography, we align pixels across different images and find world coordinates
of all pixels."

The pipeline of :func:`align_capture`, per photo:

1. find each board of the target (:func:`~uvbrdf.capture.alignment.detect.detect_boards`:
   OpenCV's sector-based detector ``findChessboardCornersSB`` for each pattern, largest first,
   each detection verified -- alternating squares and a white quiet zone around it, so that a
   sub-grid of a larger board or a pattern formed with the sample is rejected -- then masked
   before the next search), identify
   and orient it (distinct patterns; the colour of the corner squares, the camera's handedness
   and, when still ambiguous, the consistency of all boards with one homography);
2. fit the plane-to-image homography on all corners (Hartley & Zisserman 2004, Sec. 4.1) and the
   camera pose by PnP (planar IPPE start, Collins & Bartoli 2014, then Levenberg-Marquardt) with
   intrinsics from ``capture.json``, else EXIF, else self-calibrated from all views
   (Zhang 2000, ``cv2.calibrateCamera``);
3. resample the photo onto the metric grid of the sample window (``cv2.remap`` of the projected
   world points, distortion included, bilinear on linear intensities);
4. estimate the light intensity :math:`E_q` from the paper-white squares (Lambertian, known
   albedo :math:`a_w`): :math:`E_q = \operatorname{median}_s I_s r_s^2 / (a_w/\pi\,
   \cos\theta_s \cos^k\alpha_s)`, the irradiance model of :mod:`uvbrdf.capture.stack`;
5. drop unusable photos (boards missing, blurred, mostly saturated) with a reason, and mark
   invalid pixels (outside the photo, saturated, too dark).

Conventions: world frame of :mod:`uvbrdf.capture.printed_target.target` (z = 0 plane, +z towards
the camera, metres);
OpenCV camera frame (x right, y down, z forward), :math:`X_c = R X_w + t`, camera centre
:math:`C = -R^\top t`; image pixel centres at integer coordinates.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.capture.alignment.detect import BoardDetection, blur_metric, detect_boards
from uvbrdf.capture.alignment.pose import (
    Pose,
    calibrate_from_views,
    estimate_pose,
    fit_homography,
    pose_errors,
    project_points,
)
from uvbrdf.capture.alignment.rectify import (
    estimate_light_intensity,
    rectification_grid,
    rectify_photo,
)
from uvbrdf.capture.files.capture_io import CameraModel, Capture, read_capture
from uvbrdf.capture.files.exif import intrinsics_from_exif, read_exif
from uvbrdf.capture.geometry import CaptureGeometry
from uvbrdf.capture.image_formation import VALIDITY, saturated_mask, valid_mask
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.common.moved import moved_names
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError

# the steps are defined in detect, pose and rectify, and imported from there
__all__ = [
    "AlignOptions",
    "align_options",
    "align_capture",
    "align_photos",
    "align_rectified",
    "detect_photo",
    "rectify_photo_of_capture",
    "rectified_geometry",
    "require_photos",
    "alignment_errors",
]

#: names this module used to re-export, each now imported from where it is defined (a
#: DeprecationWarning on first use here; they go in the next release)
__getattr__ = moved_names(__name__, {
    "detect_charuco": "uvbrdf.capture.alignment.detect.detect_charuco",
    "find_checkerboard": "uvbrdf.capture.alignment.detect.find_checkerboard",
    "to_gray8": "uvbrdf.capture.alignment.detect.to_gray8",
})


# -- the whole capture ------------------------------------------------------------------------
@dataclass(frozen=True)
class AlignOptions:
    """Which photos an alignment keeps and which pixels count: the options of
    :func:`align_capture` and of its streamed form,
    :func:`uvbrdf.capture.alignment.chunked.align_capture_chunked`.

    Attributes
    ----------
    region : "window", "target" or (x_min, x_max, y_min, y_max)
        The rectified area (metres).
    min_boards : int, optional
        Boards that must be found for a photo to be kept (default: all of the layout's).
    min_photos : int
        Fewer usable photos is an error.
    blur_ratio : float
        A photo whose variance of the Laplacian is below this fraction of the median over the
        photos is dropped as blurred.
    max_saturated_fraction : float
        A photo with more of its sample-window pixels saturated is dropped.
    saturation : float
        Fraction of the white level (1.0) at or above which a pixel is saturated (invalid).
    dark_threshold : float
        Linear intensity (mean of RGB, white level 1) below which a pixel is too dark (shadow or
        noise): invalid.  The defaults are the project's
        (:data:`uvbrdf.capture.image_formation.VALIDITY`).
    max_reprojection_px : float
        A photo whose PnP reprojection RMS exceeds this is dropped (bad detection).
    intrinsics : {"auto", "capture", "exif", "self"}
        Where the camera matrix comes from: ``"auto"`` = ``capture.json`` ``camera``, else the
        EXIF 35 mm-equivalent focal length (no distortion), else self-calibration from the
        board correspondences of all kept photos (Zhang 2000; k1, k2, p1, p2); ``"self"``
        always self-calibrates (EXIF, when present, is the initial guess).

    Examples
    --------
    >>> AlignOptions(intrinsics="exif").saturation == VALIDITY.saturation
    True
    """

    region: str | tuple[float, float, float, float] = "window"
    min_boards: int | None = None
    min_photos: int = 3
    blur_ratio: float = 0.25
    max_saturated_fraction: float = 0.5
    saturation: float = VALIDITY.saturation
    dark_threshold: float = VALIDITY.dark_threshold
    max_reprojection_px: float = 2.0
    intrinsics: str = "auto"


def align_options(options: AlignOptions | None, former: dict[str, Any]) -> AlignOptions:
    """``options`` (default :class:`AlignOptions`) with the keywords an alignment took before
    them (``former``: field -> value), which warn (``DeprecationWarning``; they go in the next
    release); an unknown keyword is a ``TypeError``, as for any function.

    Examples
    --------
    >>> import warnings
    >>> with warnings.catch_warnings(record=True) as caught:
    ...     warnings.simplefilter("always")
    ...     align_options(None, {"min_photos": 5}).min_photos, caught[0].category.__name__
    (5, 'DeprecationWarning')
    """
    o = AlignOptions() if options is None else options
    if not former:
        return o
    unknown = sorted(set(former) - {f.name for f in fields(AlignOptions)})
    if unknown:
        raise TypeError(f"unexpected keyword argument {unknown[0]!r}")
    warnings.warn(f"pass {', '.join(sorted(former))} as AlignOptions(...) (options=); the "
                  "keywords go in the next release", DeprecationWarning, stacklevel=3)
    return replace(o, **former)


def _intrinsics(cap: Capture, sizes: dict[int, tuple[int, int]],
                corr: dict[int, dict[str, BoardDetection]], mode: str
                ) -> tuple[CameraModel, dict[str, Any]]:
    """Intrinsics by ``mode``: "auto" (capture.json, else EXIF, else self-calibration),
    "capture", "exif" or "self" (calibrate from the boards, EXIF as the initial guess)."""
    cj = cap.root / "capture.json"
    if mode not in ("auto", "capture", "exif", "self"):
        raise UvbrdfError(f"intrinsics must be 'auto', 'capture', 'exif' or 'self', got {mode!r}")
    if cap.camera is not None and mode in ("auto", "capture"):
        return cap.camera, {"source": "capture.json"}
    if mode == "capture":
        raise UvbrdfError(f"{cj}: intrinsics='capture' but there is no 'camera' field")
    size_set = set(sizes.values())
    if len(size_set) != 1:
        raise UvbrdfError(
            f"{cj}: photos have different sizes {sorted(size_set)} and no 'camera' is given; "
            "give one camera per capture with photos of one size"
        )
    w, h = next(iter(size_set))
    exif = read_exif(cap.photo_path(0))
    K_exif = None
    if exif.get("focal_35mm"):
        K_exif = intrinsics_from_exif(exif.get("focal_mm"), w, h,
                                      focal_35mm=exif.get("focal_35mm"))
    if K_exif is not None and mode in ("auto", "exif"):
        return CameraModel(K_exif, np.zeros(5), w, h), {"source": "exif", "exif": exif}
    if mode == "exif":
        raise UvbrdfError(f"{cap.photo_path(0)}: no 35 mm-equivalent focal length in EXIF")
    views = [i for i in corr if len(corr[i]) > 0]
    n_corners = sum(sum(len(d.image_points) for d in corr[i].values()) for i in views)
    if len(views) < 3 or n_corners < 60:
        raise UvbrdfError(
            f"{cj}: no 'camera' intrinsics, no EXIF focal length and too few photos with boards "
            f"({len(views)}) to self-calibrate; add 'camera' to capture.json"
        )
    obj = [np.concatenate([d.object_points for d in corr[i].values()]) for i in views]
    img = [np.concatenate([d.image_points for d in corr[i].values()]) for i in views]
    cam, rms = calibrate_from_views(obj, img, (w, h), K_exif)
    return cam, {"source": "self-calibrated", "calibration_rms_px": rms, "views": len(views),
                 "exif_K": None if K_exif is None else K_exif.tolist()}


def require_photos(root: Path, n: int, need: int, dropped: dict[str, str]) -> None:
    """Refuse a capture at ``root`` with ``n`` usable photos, fewer than ``need``: the error
    says why (``dropped``: file -> reason) and what to do.

    Examples
    --------
    >>> require_photos(Path("cap"), 3, 3, {})
    >>> require_photos(Path("cap"), 1, 3, {"photos/0.png": "blurred"})
    Traceback (most recent call last):
    ...
    uvbrdf.errors.UvbrdfError: cap: only 1 usable photo (need >= 3); dropped photos/0.png: \
blurred; take more photos (10-150, moving the phone, all four boards in view)
    """
    if n < need:
        raise UvbrdfError(_too_few(root, n, need, dropped))


def _too_few(root: Path, n: int, need: int, dropped: dict[str, str]) -> str:
    """The message of a capture with fewer usable photos than ``need``: why, and the fix."""
    head = f"{root}: only {n} usable photo{'' if n == 1 else 's'} (need >= {need})"
    boardless = [Path(k).name for k, v in dropped.items() if "boards not found" in v]
    if dropped and len(boardless) == len(dropped):       # the target, not the count, is wrong
        shown = ", ".join(boardless[:12]) + (f" and {len(boardless) - 12} more"
                                             if len(boardless) > 12 else "")
        return (f"{head}; no board of the target found in {len(boardless)} photos ({shown}): "
                "the target is not in view, the photos are too dark, or the target is too "
                "small in the frame; retake them with all four boards in view, lit by the flash")
    why = "; ".join(f"{k}: {v}" for k, v in list(dropped.items())[:5])
    return (head + (f"; dropped {why}" if why else "")
            + "; take more photos (10-150, moving the phone, all four boards in view)")


def detect_photo(cap: Capture, i: int, need: int
                 ) -> tuple[tuple[int, int], float, dict[str, BoardDetection] | None, str]:
    """Pass 1 of :func:`align_capture` for photo ``i``: its size (w, h), blur metric and board
    detections (None with the reason when fewer than ``need`` boards are found).

    One photo at a time, so that a loop or a cluster can map it over the photos
    (:func:`uvbrdf.capture.alignment.chunked.align_capture_chunked`).

    Examples
    --------
    >>> # see align_capture; tests/test_chunked.py maps it over simulated photos
    """
    layout = cap.target
    assert layout is not None
    img = cap.read_photo(i)
    h, w = img.shape[:2]
    if cap.camera is not None and (w, h) != (cap.camera.width, cap.camera.height):
        raise UvbrdfError(
            f"{cap.photo_path(i)}: photo is {w}x{h} but capture.json camera says "
            f"{cap.camera.width}x{cap.camera.height}; fix 'camera' or the photo"
        )
    b = blur_metric(img)
    d = detect_boards(img, layout)
    if len(d) < need:
        missing = [x for x in layout.board_ids if x not in d]
        return (w, h), b, None, f"boards not found: {', '.join(missing)} (need {need})"
    return (w, h), b, d, ""


def rectify_photo_of_capture(
    cap: Capture, i: int, d: dict[str, BoardDetection], camera: CameraModel,
    world: NDArray[np.floating[Any]], options: AlignOptions | None = None, **former: Any,
) -> dict[str, Any] | str:
    """Pass 2 of :func:`align_capture` for photo ``i``: pose (PnP), rectification onto
    ``world``, validity mask and light intensity :math:`E_q` (steps 2-5 of the module doc),
    with the thresholds of ``options`` (default :class:`AlignOptions`; ``former``: its fields as
    keywords, as before it, with a ``DeprecationWarning``).

    Returns the photo's rectified ``intensities`` (H, W, 3), ``valid`` (H, W), its
    ``camera_position``, ``light_position``, ``light_axis``, ``light_intensity``, ``rotation``
    and the per-photo entries of the stack's ``meta``; or the reason (str) it is dropped.
    One photo at a time, for a loop or a cluster (:mod:`uvbrdf.capture.alignment.chunked`).

    Examples
    --------
    >>> # see align_capture; tests/test_chunked.py compares the streamed stack with it
    """
    o = align_options(options, former)
    max_reprojection_px, saturation = o.max_reprojection_px, o.saturation
    layout = cap.target
    assert layout is not None
    obj = np.concatenate([x.object_points for x in d.values()])
    img_pts = np.concatenate([x.image_points for x in d.values()])
    pose = estimate_pose(obj, img_pts, camera.K, camera.dist)
    if pose.rms > max_reprojection_px:
        return f"reprojection RMS {pose.rms:.2f} px > {max_reprojection_px} px"
    _, hrms = fit_homography(obj, img_pts)
    photo = cap.read_photo(i)
    rect, inside, _maps = rectify_photo(photo, world, pose, camera)
    sat_src = saturated_mask(photo, saturation).astype(np.float32)
    sat = rectify_photo(sat_src[..., None], world, pose, camera)[0][..., 0] > 0
    valid = inside & valid_mask(rect, dark_threshold=o.dark_threshold, saturated=sat)
    sat_frac = float(np.mean(sat[inside])) if inside.any() else 1.0
    if sat_frac > o.max_saturated_fraction:
        return f"mostly saturated ({100 * sat_frac:.0f} % of the window)"
    if not inside.any():
        return "sample window not in the photo"
    light = pose.to_world(cap.flash_offset)
    axis = pose.optical_axis
    try:
        E, linfo = estimate_light_intensity(photo, layout, pose, camera, light, axis,
                                            cap.falloff_exponent, saturation)
    except UvbrdfError as e:
        return str(e)
    return {"intensities": rect, "valid": valid, "camera_position": pose.centre,
            "light_position": light, "light_axis": axis, "light_intensity": E,
            "rotation": pose.R.tolist(), "reprojection_rms_px": pose.rms,
            "homography_rms_px": hrms, "light_residual": linfo, "boards_found": sorted(d),
            "saturated_fraction": sat_frac}


def align_capture(
    capture_dir: str | Path,
    pixel_size_m: float = 0.5e-3,
    options: AlignOptions | None = None,
    *,
    progress: bool = True,
    verbose: bool = True,
    **former: Any,
) -> AlignedStack:
    """Align a capture directory into an :class:`AlignedStack` (pipeline in the module doc).

    Parameters
    ----------
    capture_dir : path
        A directory in the ``uvbrdf-capture/1`` format (:mod:`uvbrdf.capture.files.capture_io`);
        kind ``"rectified"`` is passed to :func:`align_rectified`.
    pixel_size_m : float
        Metres per rectified pixel (default 0.5 mm).
    options : AlignOptions, optional
        Which photos are kept and which pixels count (default :class:`AlignOptions`).
    progress, verbose : bool
        Progress bars over photos; print the kept/dropped report.
    **former
        The fields of :class:`AlignOptions` as keywords, as before it (a
        ``DeprecationWarning``; they go in the next release).

    Returns
    -------
    AlignedStack with ``meta`` holding: ``photos`` (kept files), ``dropped`` (file -> reason),
    ``camera`` (K, dist, source), per-photo ``reprojection_rms_px``, ``homography_rms_px``,
    ``camera_rotations`` (world-to-camera R), ``light_residual`` (white-square prediction
    errors), ``boards_found``.

    Examples
    --------
    Three simulated 320 x 240 flash photos of the printed target around a small sample,
    aligned onto a 4 mm grid of the sample window:

    >>> import tempfile
    >>> from uvbrdf.brdf.grid import Grid
    >>> from uvbrdf.brdf.models import CookTorrance, Lambert
    >>> from uvbrdf.capture.simulator.scene import make_scene
    >>> from uvbrdf.capture.simulator.simulate import simulate_capture
    >>> from uvbrdf.library.dictionary import Library
    >>> g = Grid(16, 4, 4)
    >>> mats = [Lambert(albedo=(0.6, 0.2, 0.1)), CookTorrance(rho_d=0.1, F0=0.05, m=0.2)]
    >>> table = np.stack([m.eval_angles(*g.angles()) for m in mats]).astype(np.float32)
    >>> lib = Library(["red-matte", "gloss"], table, g, ["fabric+diffuse-paint", "acrylic+plastic"])
    >>> scene = make_scene("embossed", lib, resolution=16, seed=0)
    >>> cap = simulate_capture(Path(tempfile.mkdtemp()) / "capture", lib, scene, n_photos=3,
    ...                        width=320, height=240, supersample=1, n_novel=0, progress=False)
    >>> stack = align_capture(cap, pixel_size_m=4e-3, progress=False, verbose=False)
    >>> stack.n_photos, stack.shape
    (3, (25, 25))
    """
    o = align_options(options, former)
    cap = read_capture(capture_dir)
    if cap.kind == "rectified":
        return align_rectified(cap, saturation=o.saturation, dark_threshold=o.dark_threshold,
                               min_photos=o.min_photos, verbose=verbose)
    n = len(cap)
    cams, lights, axes, Es = [], [], [], []
    stack_i, stack_v = [], []

    def keep(one: dict[str, Any]) -> None:
        stack_i.append(one["intensities"])
        stack_v.append(one["valid"])
        cams.append(one["camera_position"])
        lights.append(one["light_position"])
        axes.append(one["light_axis"])
        Es.append(one["light_intensity"])

    meta, world = align_photos(
        cap, pixel_size_m, o,
        detect=lambda need: (detect_photo(cap, i, need)
                             for i in progress_bar(range(n), n, "detecting boards", progress,
                                                   leave=False)),
        rectify=lambda order, dets, camera, world: (
            rectify_photo_of_capture(cap, i, dets[i], camera, world, o)
            for i in progress_bar(order, len(order), "rectifying", progress, leave=False)),
        store=lambda world, n_photos: keep, verbose=verbose)
    geometry = CaptureGeometry(world, np.array(cams), np.array(lights), np.array(Es),
                               pixel_size_m, np.array(axes), cap.falloff_exponent)
    return AlignedStack(np.stack(stack_i), np.stack(stack_v), meta=meta,
                        capture_geometry=geometry)


def align_photos(
    cap: Capture, pixel_size_m: float, options: AlignOptions, *,
    detect: Callable[[int], Iterable[tuple[tuple[int, int], float,
                                           dict[str, BoardDetection] | None, str]]],
    rectify: Callable[[list[int], dict[int, dict[str, BoardDetection]], CameraModel,
                       NDArray[np.float32]], Iterable[dict[str, Any] | str]],
    store: Callable[[NDArray[np.float32], int], Callable[[dict[str, Any]], None]],
    verbose: bool = True,
) -> tuple[dict[str, Any], NDArray[np.float32]]:
    """The two passes of :func:`align_capture` over a capture of photos, the per-photo work
    mapped by the caller: in a loop (:func:`align_capture`) or on a cluster, into a chunked
    store (:func:`uvbrdf.capture.alignment.chunked.align_capture_chunked`).

    Pass 1 maps :func:`detect_photo` over every photo (``detect(need)``: its results in photo
    order, ``need`` the boards a photo must show) and drops the photos without their boards or
    blurred; the intrinsics follow (``options.intrinsics``) and the rectification grid.  Pass 2
    maps :func:`rectify_photo_of_capture` over the photos kept (``rectify(order, detections,
    camera, world)``: results in ``order``) and hands each rectified photo to the callback that
    ``store(world, n_photos)`` returns, once, before the first.  Fewer than
    ``options.min_photos`` photos left after either pass is an error (the dropped photos are
    warned about first).

    Returns
    -------
    meta : dict
        The stack's ``meta`` (see :func:`align_capture`).
    world : (H, W, 3) float32
        The world points of the rectified grid.

    Examples
    --------
    >>> # see align_capture, which runs it in a loop; tests/test_chunked.py, on a store
    """
    need = _boards_needed(cap, options.min_boards)
    sizes, dets, dropped = _screen_detections(cap, detect(need), options.blur_ratio,
                                              options.min_photos, verbose)
    camera, cam_info = _intrinsics(cap, sizes, dets, options.intrinsics)
    assert cap.target is not None
    world = rectification_grid(cap.target, pixel_size_m, options.region)
    order = sorted(dets)
    kept, rots, info = _collect_rectified(cap, order, rectify(order, dets, camera, world),
                                          dropped, store(world, len(order)))
    if len(kept) < options.min_photos:
        _report(cap, kept, dropped, verbose)
    require_photos(cap.root, len(kept), options.min_photos, dropped)
    meta = _photos_meta(cap, kept, dropped, camera, cam_info, rots, pixel_size_m,
                        options.region, world.shape[:2], info)
    _report(cap, kept, dropped, verbose)
    return meta, world


def _boards_needed(cap: Capture, min_boards: int | None) -> int:
    """How many of the layout's boards a photo must show to be kept (default: all of them)."""
    layout = cap.target
    assert layout is not None
    need = len(layout.boards) if min_boards is None else int(min_boards)
    if not 1 <= need <= len(layout.boards):
        raise UvbrdfError(f"min_boards must be in 1..{len(layout.boards)}, got {min_boards}")
    return need


def _screen_detections(cap: Capture, results: Iterable[tuple[Any, float, Any, str]],
                      blur_ratio: float, min_photos: int, verbose: bool
                      ) -> tuple[dict[int, tuple[int, int]], dict[int, Any], dict[str, str]]:
    """Pass 1's bookkeeping over :func:`detect_photo`'s results, one per photo in order.

    Photos without their boards are dropped, then those whose variance of the Laplacian is
    below ``blur_ratio`` times the median; fewer than ``min_photos`` left is an error.  Returns
    the image sizes, the kept photos' detections and the dropped files' reasons, by photo."""
    dropped: dict[str, str] = {}
    sizes: dict[int, tuple[int, int]] = {}
    blur: dict[int, float] = {}
    dets: dict[int, Any] = {}
    for i, (size, b, d, why) in enumerate(results):
        sizes[i], blur[i] = size, b
        if d is None:
            dropped[cap.photos[i].file] = why
            continue
        dets[i] = d
    med_blur = float(np.median(list(blur.values())))
    for i in list(dets):
        if blur[i] < blur_ratio * med_blur:
            dropped[cap.photos[i].file] = (f"blurred (Laplacian variance {blur[i]:.1f} < "
                                           f"{blur_ratio} x median {med_blur:.1f})")
            dets.pop(i)
    if len(dets) < min_photos:
        _report(cap, [], dropped, verbose)
    require_photos(cap.root, len(dets), min_photos, dropped)
    return sizes, dets, dropped


#: the per-photo quality figures of pass 2 recorded in the stack's ``meta``
_PHOTO_INFO = ("reprojection_rms_px", "homography_rms_px", "light_residual", "boards_found",
              "saturated_fraction")


def _collect_rectified(cap: Capture, order: Sequence[int], results: Iterable[dict[str, Any] | str],
                      dropped: dict[str, str], keep: Callable[[dict[str, Any]], None]
                      ) -> tuple[list[int], list[Any], dict[str, list[Any]]]:
    """Pass 2's bookkeeping over :func:`rectify_photo_of_capture`'s results for the photos
    ``order``: a reason (str) drops the photo into ``dropped``, a rectified photo goes to
    ``keep`` (a list or a chunked store).  Returns the kept photos, their camera rotations and
    the :data:`_PHOTO_INFO` lists."""
    kept: list[int] = []
    rots: list[Any] = []
    info: dict[str, list[Any]] = {key: [] for key in _PHOTO_INFO}
    for i, one in zip(order, results, strict=True):
        if isinstance(one, str):
            dropped[cap.photos[i].file] = one
            continue
        kept.append(i)
        keep(one)
        rots.append(one["rotation"])
        for key in info:
            info[key].append(one[key])
        del one                    # the photo goes before the next one arrives
    return kept, rots, info


def _photos_meta(cap: Capture, kept: list[int], dropped: dict[str, str], camera: CameraModel,
                 cam_info: dict[str, Any], rots: list[Any], pixel_size_m: float,
                 region: str | tuple[float, float, float, float], grid_shape: tuple[int, int],
                 info: dict[str, list[Any]]) -> dict[str, Any]:
    """The ``meta`` of a stack aligned from photos (what was kept and dropped, and why)."""
    return {
        "source": str(cap.root), "kind": "photos", "photos": [cap.photos[i].file for i in kept],
        "dropped": dropped, "camera": {**camera.to_json(), **cam_info},
        "camera_rotations": rots, "pixel_size_m": float(pixel_size_m),
        "region": list(region) if isinstance(region, tuple) else region,
        "grid_shape": [int(grid_shape[0]), int(grid_shape[1])], "encoding": cap.encoding,
        "flash_offset_m": cap.flash_offset.tolist(), "units": "metres, linear RGB",
        "exposure_s": [cap.photos[i].exposure_s for i in kept],
        **({"radiometric_calibration": cap.extra["radiometric_calibration"]}
           if "radiometric_calibration" in cap.extra else {}),
        **info,
    }


def _report(cap: Capture, kept: list[int], dropped: dict[str, str], verbose: bool) -> None:
    for name, why in dropped.items():
        warnings.warn(f"{name}: dropped ({why})", stacklevel=3)
    if verbose:
        print(f"aligned {len(kept)} of {len(cap)} photos from {cap.root.name}"
              + (f"; dropped {len(dropped)}" if dropped else ""))


def align_rectified(
    capture: Capture | str | Path, *, saturation: float = VALIDITY.saturation,
    dark_threshold: float = VALIDITY.dark_threshold, min_photos: int = 3, verbose: bool = True,
) -> AlignedStack:
    """Read a pre-rectified capture (kind ``"rectified"``) straight into an AlignedStack.

    The photos already lie on the plane (``plane.width_m`` x ``plane.height_m``, centred on the
    origin, row 0 at +y); positions come from ``capture.json``.  Light intensities are the
    per-photo ``light_intensity`` (default 1: relative scale unknown, recorded in ``meta`` as
    ``light_intensity_known: false``, which makes reconstruction estimate the flash scale and
    white balance); the flash axis is taken
    as the direction from the camera to the plane centre.

    Examples
    --------
    >>> # see tests/test_align.py::test_rectified_capture
    """
    cap = capture if isinstance(capture, Capture) else read_capture(capture)
    if cap.kind != "rectified" or cap.plane is None:
        raise UvbrdfError(f"{cap.root}: not a 'rectified' capture")
    imgs = []
    shape = None
    for i in range(len(cap)):
        im = cap.read_photo(i)
        if shape is None:
            shape = im.shape
        elif im.shape != shape:
            raise UvbrdfError(f"{cap.photo_path(i)}: size {im.shape[1]}x{im.shape[0]} differs "
                              f"from the first photo's {shape[1]}x{shape[0]}")
        imgs.append(im)
    require_photos(cap.root, len(imgs), min_photos, {})
    assert shape is not None
    inten = np.stack(imgs)
    valid = valid_mask(inten, saturation, dark_threshold)
    meta, geometry = rectified_geometry(cap, shape[0], shape[1])
    if verbose:
        print(f"read {len(imgs)} rectified photos from {cap.root.name}")
    return AlignedStack(inten, valid, meta=meta, capture_geometry=geometry)


def rectified_geometry(cap: Capture, h: int, w: int) -> tuple[dict[str, Any], CaptureGeometry]:
    """The ``meta`` and geometry of a rectified capture whose photos are ``h`` x ``w`` pixels:
    the world points of its plane (square pixels, centred on the origin, row 0 at +y) and the
    positions of ``capture.json``, the flash axis from each camera to the plane centre.

    Examples
    --------
    >>> # see align_rectified; tests/test_chunked.py streams a rectified capture with it
    """
    assert cap.plane is not None
    pw, ph = cap.plane
    px, py = pw / w, ph / h
    if abs(px - py) > 1e-3 * max(px, py):
        raise UvbrdfError(f"{cap.root / 'capture.json'}: plane {pw} x {ph} m over {w} x {h} "
                          "pixels gives non-square pixels; fix plane.width_m/height_m")
    world = rectification_grid((pw, ph), px)
    if world.shape[:2] != (h, w):
        world = rectification_grid((w * px, h * px), px)
    cams = np.array([p.camera_position for p in cap.photos])
    lights = np.array([p.light_position for p in cap.photos])
    E = np.array([p.light_intensity if p.light_intensity is not None else np.ones(3)
                  for p in cap.photos], dtype=np.float64)
    axes = -cams / np.linalg.norm(cams, axis=1, keepdims=True)
    meta = {"source": str(cap.root), "kind": "rectified",
            "photos": [p.file for p in cap.photos], "dropped": {}, "pixel_size_m": px,
            "light_intensity_known": all(p.light_intensity is not None for p in cap.photos),
            "units": "metres, linear RGB", "encoding": cap.encoding}
    if "radiometric_calibration" in cap.extra:       # e.g. an imported renderer's power scale
        meta["radiometric_calibration"] = cap.extra["radiometric_calibration"]
    return meta, CaptureGeometry(world, cams, lights, E, px, axes, cap.falloff_exponent)


def alignment_errors(stack: AlignedStack, truth: Any) -> dict[str, NDArray[np.float64]]:
    """Per-photo errors of an aligned stack against a simulator's ground truth.

    Parameters
    ----------
    stack : AlignedStack
        From :func:`align_capture` (``meta["photos"]`` names ``photos/NNNN.png``, ``meta``
        holds ``camera_rotations`` and the intrinsics used).
    truth : object
        With ``rotations`` (Q, 3, 3), ``translations`` (Q, 3), ``K``, ``dist`` and
        ``light_intensities`` (Q, 3), e.g. :class:`uvbrdf.capture.simulator.simulate.GroundTruth`.

    Returns
    -------
    dict of (kept photos,) arrays: ``photo`` (index in the capture), ``centre_mm`` (camera
    centre error), ``rotation_deg``, ``registration_px`` (RMS over the stack's world points of
    the distance between where the estimated and the true camera see them, in photo pixels),
    ``light_rel`` (max over RGB of :math:`|E_q/E_q^{true} - 1|`), ``white_rel`` (median
    relative misprediction of the white squares after compensation).

    Examples
    --------
    >>> # see notebooks/03_capture_and_alignment.py and benchmarks/align.py
    """
    idx = np.array([int(Path(p).stem) for p in stack.meta["photos"]])
    K_est = np.asarray(stack.meta["camera"]["K"], dtype=np.float64)
    d_est = np.asarray(stack.meta["camera"]["dist"], dtype=np.float64)
    K_true = np.asarray(truth.K, dtype=np.float64)
    d_true = np.asarray(truth.dist, dtype=np.float64)
    w = stack.world_points.reshape(-1, 3)[:: max(1, stack.world_points.size // 3 // 4000)]
    out: dict[str, list[float]] = {k: [] for k in ("centre_mm", "rotation_deg",
                                                   "registration_px", "light_rel", "white_rel")}
    for k, i in enumerate(idx):
        R = np.asarray(stack.meta["camera_rotations"][k], dtype=np.float64)
        est = Pose(R, -R @ stack.camera_positions[k])
        tru = Pose(np.asarray(truth.rotations[i]), np.asarray(truth.translations[i]))
        dc, da = pose_errors(est, tru)
        diff = project_points(w, est, K_est, d_est) - project_points(w, tru, K_true, d_true)
        out["centre_mm"].append(dc * 1e3)
        out["rotation_deg"].append(float(np.degrees(da)))
        out["registration_px"].append(float(np.sqrt(np.mean(np.sum(diff**2, axis=1)))))
        e_true = np.asarray(truth.light_intensities[i], dtype=np.float64)
        out["light_rel"].append(float(np.max(np.abs(stack.light_intensities[k] / e_true - 1))))
        out["white_rel"].append(float(stack.meta["light_residual"][k]["rel_residual_median"]))
    res = {k: np.asarray(v) for k, v in out.items()}
    res["photo"] = idx
    return res
