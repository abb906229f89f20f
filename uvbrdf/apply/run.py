"""One capture, end to end: align -> reconstruct -> check -> surface -> relight -> traits -> report.

:func:`run_capture` runs a list of :class:`Stage` s on a shared :class:`RunContext` (what each
stage reads and writes is written on the stage's function).  The stages are those of the paper's
flow: Sec. 4 alignment of the hand-held flash photos on the four checkerboards
(:func:`uvbrdf.capture.alignment.align.align_capture`), Sec. 4 per-pixel normals and SV-BRDFs (Eqs.
4-7,
:func:`uvbrdf.svbrdf.pipeline.reconstruct`), a held-out-photo check against the flat-normal
Lambert + lobe baseline (:mod:`uvbrdf.svbrdf.baseline`), Sec. 5.1 surface
(:func:`uvbrdf.surface.mesh.surface_from_reconstruction`), Sec. 5.2 relighting and material traits
(:mod:`uvbrdf.apply.relight`, :mod:`uvbrdf.apply.traits`) and the HTML report
(:mod:`uvbrdf.apply.report`).  Adding a stage is one :class:`Stage` in the list given to
:func:`run_capture` (``stages=`` or ``extra_stages=``).

Everything is written into a temporary sibling of the output folder and moved into place only
when every stage has succeeded, so a failure never leaves half-written results; an existing
output folder is refused unless ``force=True``.

Files written into ``OUT`` by the default stages::

    report.html          one self-contained page (images embedded)
    run.json             numbers, timings, versions, warnings, the files written
    stack.npz            the aligned stack (all kept photos)
    reconstruction.npz   the reconstruction (fitted to the photos not held out)
    maps/                normals, abundances, residual, theta_h coverage, normal uncertainty
    surface/             height.npy, surface.ply, surface.obj, albedo.png, surface.png
    relit/               relit_NN.png (sRGB) and relit.npy (linear) under novel lights
    traits/              traits.npy, traits.png, traits.json
"""

from __future__ import annotations

import errno
import json
import os
import platform
import shutil
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.image_formation import VALIDITY, saturated_mask
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError

__all__ = ["RunOptions", "RunContext", "Stage", "DEFAULT_STAGES", "run_capture",
           "holdout_indices", "heldout_check", "ground_truth_oracle"]

#: Novel point lights of the relight stage (mm, sample frame: centre at the origin, +z up), with
#: the camera straight above at 300 mm.
#: The models :class:`RunOptions` chooses between (``model``).
MODELS = ("auto", "dictionary", "few-photo")

NOVEL_LIGHTS_MM: tuple[tuple[float, float, float], ...] = (
    (120.0, 0.0, 250.0), (-120.0, 0.0, 250.0), (0.0, 120.0, 250.0), (60.0, -60.0, 150.0))


@dataclass
class RunOptions:
    """Settings of :func:`run_capture` (lengths in metres inside; the CLI speaks millimetres).

    Attributes
    ----------
    pixel_size_m : float
        Rectified pixel size of the aligned stack (default 0.5 mm).
    library, resolution : str
        The dictionary (:func:`uvbrdf.library.core.load_library`) and its grid.
    holdout : int
        Photos set aside (evenly spread over the capture) for the held-out-photo check; the
        reconstruction is fitted to the others.  0 disables the check.
    camera_m, novel_lights_m : the camera and the point lights of the relight stage (metres).
    surface_image : bool
        Render the 3-D surface off screen (needs OpenGL for VTK).
    reconstruct : dict
        Overrides of :class:`uvbrdf.svbrdf.pipeline.ReconstructOptions` (e.g. ``{"k": 6}``).
    intrinsics : str
        Passed to :func:`uvbrdf.capture.alignment.align.align_capture`.
    progress : bool
        Progress bars (one per stage, and the stages' own).
    model : {"auto", "dictionary", "few-photo"}
        The model the run fits and makes everything from (:mod:`uvbrdf.apply.model`):
        ``"auto"`` (default) the few-photo model (:func:`uvbrdf.svbrdf.few_photo.fit_few_photo`)
        for at most :data:`~uvbrdf.svbrdf.few_photo.FEW_PHOTOS` kept photos, else the
        dictionary fit (:func:`uvbrdf.svbrdf.pipeline.reconstruct`).
    few_photo : dict
        Overrides of :func:`~uvbrdf.svbrdf.few_photo.fit_few_photo`'s options (e.g.
        ``{"cv_pixels": 16}``).
    tiles : dict, optional
        Reconstruct tile by tile (:func:`uvbrdf.svbrdf.tiled.reconstruct_tiled`, resumable):
        ``tile``, ``halo``, ``restart``, ``store`` (default ``OUT.tiles.zarr`` beside the
        output), ``workers`` / ``scheduler`` (a dask cluster, :func:`uvbrdf.common.tasks.connect`).
        None (default): the in-memory reconstruction.
    """

    pixel_size_m: float = 0.5e-3
    library: str = "synthetic"
    resolution: str = "medium"
    holdout: int = 4
    camera_m: tuple[float, float, float] = (0.0, 0.0, 0.30)
    novel_lights_m: tuple[tuple[float, float, float], ...] = tuple(
        (x / 1000.0, y / 1000.0, z / 1000.0) for x, y, z in NOVEL_LIGHTS_MM)
    surface_image: bool = True
    reconstruct: dict[str, Any] = field(default_factory=dict)
    intrinsics: str = "auto"
    progress: bool = True
    tiles: dict[str, Any] | None = None
    model: str = "auto"
    few_photo: dict[str, Any] = field(default_factory=dict)

    def check(self) -> None:
        """Raise :class:`UvbrdfError` naming the first bad setting."""
        if not self.pixel_size_m > 0:
            raise UvbrdfError(f"pixel size must be positive, got {self.pixel_size_m} m "
                              "(--mm-per-pixel)")
        if self.model not in MODELS:
            raise UvbrdfError(f"model must be one of {', '.join(MODELS)}, got {self.model!r}")
        if int(self.holdout) != self.holdout or self.holdout < 0:
            raise UvbrdfError(f"--holdout must be a whole number >= 0, got {self.holdout}")
        pts = np.asarray([self.camera_m, *self.novel_lights_m], float)
        if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)) \
                or np.any(pts[:, 2] <= 0):
            raise UvbrdfError("camera and novel lights must be finite (x, y, z) with z > 0 "
                              "(above the sample)")


@dataclass
class RunContext:
    """What the stages share.  ``work`` is the folder being written (moved to ``out`` at the end).

    Attributes set by the default stages: ``stack`` (all kept photos), ``train`` / ``held``
    (photo indices into ``stack``), ``library``, ``rec``, ``check`` (held-out numbers and
    renders), ``height``, ``relit`` (list of (light, image)), ``traits`` (H, W, G),
    ``images`` (name -> uint8 image for the report), ``numbers`` (the content of run.json).
    """

    source: Path
    out: Path
    work: Path
    options: RunOptions
    capture_dir: Path | None = None
    stack: Any = None
    train: NDArray[np.int64] | None = None
    held: NDArray[np.int64] | None = None
    library: Any = None
    rec: Any = None
    check: dict[str, Any] = field(default_factory=dict)
    height: NDArray[np.float64] | None = None
    relit: list[tuple[NDArray[np.float64], NDArray[np.float32]]] = field(default_factory=list)
    traits: NDArray[np.float32] | None = None
    images: dict[str, NDArray[np.uint8]] = field(default_factory=dict)
    files: dict[str, Path] = field(default_factory=dict)
    numbers: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    def path(self, name: str) -> Path:
        """``work / name`` with its parent folder created; recorded in :attr:`files`
        (by its final location under ``out``)."""
        p = self.work / name
        p.parent.mkdir(parents=True, exist_ok=True)
        self.files[name] = self.out / name
        return p

    def warn(self, text: str) -> None:
        """Record a warning for the report's top (and print it)."""
        if text not in self.warnings:
            self.warnings.append(text)


@dataclass(frozen=True)
class Stage:
    """One step of :func:`run_capture`: ``run(ctx)`` reads and extends the context."""

    name: str
    run: Callable[[RunContext], None]
    description: str = ""


# ------------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------------
def holdout_indices(n_photos: int, n_held: int, min_train: int = 6) -> NDArray[np.int64]:
    """Indices of ``n_held`` photos spread evenly over a capture of ``n_photos`` (never the first
    or last), fewer when that would leave under ``min_train`` photos to fit.

    Examples
    --------
    >>> holdout_indices(40, 4).tolist()
    [8, 16, 23, 31]
    >>> holdout_indices(8, 4).tolist()      # keeps 6 photos to fit
    [2, 5]
    >>> holdout_indices(5, 4).tolist()
    []
    """
    k = int(min(max(n_held, 0), max(n_photos - min_train, 0)))
    if k == 0:
        return np.zeros(0, np.int64)
    return np.unique(np.round(np.linspace(0, n_photos - 1, k + 2)[1:-1]).astype(np.int64))


def heldout_check(stack: Any, rec: Any, held: ArrayLike, baseline: Any = None,
                  oracle: Any = None, scaled: bool = False) -> dict[str, Any]:
    r"""Re-render photos the reconstruction did not see and score them (relative RMSE).

    The score of a prediction :math:`\hat I` of photos :math:`I` is
    :math:`\sqrt{\sum(\hat I - I)^2 / \sum I^2}` over their valid pixels
    (:func:`uvbrdf.svbrdf.pipeline.relative_rmse`): 0 is perfect, 1 is what predicting a black
    image scores.  ``rec`` renders with its flash scale (``meta["flash_scale"]``); the
    ``baseline`` (:func:`uvbrdf.svbrdf.baseline.fit_baseline` on the same training photos) and an
    ``oracle`` (e.g. :func:`ground_truth_oracle`, absolute units) with the stack's intensities.
    ``scaled``: every prediction is scored after one global scale per photo, clipped pixels as
    lower bounds (:func:`uvbrdf.svbrdf.few_photo.heldout_scaled_error`; the few-photo model's
    metric, whose flash scale is unknown and absorbed into its albedo).

    Returns
    -------
    dict with ``photos`` (indices), ``ours``, ``baseline``, ``oracle`` (floats or None),
    ``per_photo`` (dict of lists), ``pred`` / ``pred_baseline`` (Q', H, W, 3) renders.

    Examples
    --------
    >>> # see tests/test_run.py; run_capture calls it with the held-out photos
    """
    from uvbrdf.common.metrics import heldout_scaled_error, relative_rmse
    from uvbrdf.svbrdf.evaluation import render_photos

    idx = np.asarray(held, np.int64)
    if idx.size == 0:
        raise UvbrdfError("heldout_check: no held-out photos")
    obs, val = stack.intensities[idx], stack.valid[idx]
    out: dict[str, Any] = {"photos": idx.tolist(), "per_photo": {},
                           "metric": "scaled" if scaled else "absolute"}
    scale = None if scaled else np.asarray(rec.meta.get("flash_scale", [1.0, 1.0, 1.0]),
                                           np.float64)
    clipped = _clipped(obs, val) if scaled else None

    def score(pred: NDArray, i: Any) -> float:
        if scaled:
            assert clipped is not None
            return heldout_scaled_error(pred, obs[i], val[i], clipped[i])[0]
        return relative_rmse(pred, obs[i], val[i])

    for name, model, sc in (("ours", rec, scale), ("baseline", baseline, None),
                            ("oracle", oracle, None)):
        if model is None:
            out[name] = None
            continue
        pred = render_photos(model, stack, idx, sc)
        out[name] = score(pred, slice(None))
        out["per_photo"][name] = [score(pred[i], i) for i in range(len(idx))]
        if name in ("ours", "baseline"):
            out["pred" if name == "ours" else "pred_baseline"] = pred
    return out


def _clipped(obs: NDArray, valid: NDArray, saturation: float = VALIDITY.saturation
             ) -> NDArray[np.bool_]:
    """Invalid pixels at the white level: lower bounds of the scaled metric (as
    :func:`uvbrdf.svbrdf.few_photo.fit_few_photo` treats them)."""
    o = np.nan_to_num(np.asarray(obs, np.float64))
    return ~np.asarray(valid, bool) & saturated_mask(o, saturation)


def ground_truth_oracle(rec: Any, stack: Any, capture_dir: Path, library: Any) -> Any:
    """The simulator's true normals and materials as a Reconstruction on ``rec``'s grid, or None.

    Only for simulated captures (``capture_dir/gt.npz``) whose materials are all in ``library``:
    nearest scene pixel at each stack world point.  Re-rendering held-out photos with it gives
    the part of the error no reconstruction can remove (sensor noise, alignment, resampling).

    Examples
    --------
    >>> # see tests/test_run.py (the simulated capture's report quotes it)
    """
    import dataclasses

    from uvbrdf.capture.simulator.ground_truth import GroundTruth

    p = Path(capture_dir) / "gt.npz"
    if not p.is_file():
        return None
    gt = GroundTruth.load(p)
    names = [str(n) for n in library.names]
    if not all(n in names for n in gt.material_names):
        return None
    wp = gt.scene.world_points()
    x, y = wp[0, :, 0], wp[:, 0, 1]
    pts = stack.world_points
    j = np.clip(np.rint((pts[..., 0] - x[0]) / (x[1] - x[0])), 0, len(x) - 1).astype(int)
    i = np.clip(np.rint((pts[..., 1] - y[0]) / (y[1] - y[0])), 0, len(y) - 1).astype(int)
    ab = np.repeat(np.asarray(gt.abundances)[i, j][..., None], 3, axis=-1)
    rows = [names.index(n) for n in gt.material_names]
    return dataclasses.replace(
        rec, normals=np.asarray(gt.normals)[i, j], abundances=ab,
        exemplar_names=list(gt.material_names),
        exemplar_table=np.asarray(library.table)[rows], grid=library.grid,
        camera_positions=stack.camera_positions, light_positions=stack.light_positions,
        light_intensities=stack.light_intensities, light_axes=stack.light_axes,
        meta={"oracle": "simulator ground truth"})


#: What the two in-sample errors of run.json's ``reconstruct`` block measure.
IN_SAMPLE_PIXELS = ("in_sample_error: relative RMSE of the fitted photos over their valid pixels "
                    "(the ones the fit used); in_sample_error_all: the same over every pixel of "
                    "the grid, shadowed, saturated and off-sample pixels included")


def _versions() -> dict[str, str]:
    import importlib.metadata as md

    out = {"python": platform.python_version()}
    for pkg in ("uvbrdf", "numpy", "scipy", "opencv-contrib-python-headless", "pyvista", "vtk",
                "matplotlib", "numba"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            continue
    return out


# ------------------------------------------------------------------------------------------------
# the stages
# ------------------------------------------------------------------------------------------------
def stage_init(ctx: RunContext) -> None:
    """A folder of photos (or a video) without ``capture.json`` becomes a capture folder first
    (:func:`uvbrdf.capture.ingest.intake.init_capture`: EXIF, orientation, intrinsics;
    ``capture/``); a folder that has one is used as it is."""
    if (ctx.source / "capture.json").is_file():
        ctx.capture_dir = ctx.source
        return
    from uvbrdf.capture.ingest.intake import init_capture

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ctx.capture_dir = init_capture(ctx.source, ctx.work / "capture",
                                       progress=ctx.options.progress, verbose=False)
    for w in caught:
        ctx.warn(str(w.message))
    ctx.files["capture/capture.json"] = ctx.out / "capture" / "capture.json"


def stage_export(ctx: RunContext) -> None:
    """The material for artists and engines: a glTF 2.0 metallic-roughness fit per pixel,
    written as ``material/material.glb``, OBJ + MTL and PNG textures
    (:func:`uvbrdf.apply.gltf.export_material`)."""
    from uvbrdf.apply.gltf import export_material
    from uvbrdf.apply.model import gltf_maps

    files = export_material(ctx.rec, ctx.work / "material", height=ctx.height,
                            maps=gltf_maps(ctx.rec, progress=ctx.options.progress),
                            progress=ctx.options.progress)
    for path in files.values():
        rel = Path(path).relative_to(ctx.work)
        ctx.files[str(rel)] = ctx.out / rel
    ctx.numbers["material_files"] = sorted(str(Path(p).relative_to(ctx.work))
                                           for p in files.values())


def stage_align(ctx: RunContext) -> None:
    """Boards -> poses -> aligned stack (reads ``ctx.capture_dir`` or ``ctx.source``; writes
    ``stack.npz``, sets ``ctx.stack``)."""
    from uvbrdf.capture.alignment.align import AlignOptions, align_capture

    cap = ctx.capture_dir if ctx.capture_dir is not None else ctx.source
    if not (Path(cap) / "capture.json").is_file():
        raise UvbrdfError(f"{cap}: no capture.json; describe the photos in a capture.json "
                          "(README, 'Capture directory format')")
    ctx.capture_dir = Path(cap)
    from uvbrdf.capture.ingest.intake import capture_warnings, stop_without_boards

    ctx.numbers["capture_warnings"] = capture_warnings(ctx.capture_dir)
    stop_without_boards(ctx.capture_dir)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        stack = align_capture(cap, ctx.options.pixel_size_m,
                              AlignOptions(intrinsics=ctx.options.intrinsics),
                              progress=ctx.options.progress, verbose=False)
    for w in caught:
        if "dropped" not in str(w.message):          # dropped photos have their own section
            ctx.warn(str(w.message))
    stack.save(ctx.path("stack.npz"))
    ctx.stack = stack
    m = stack.meta
    n_all = len(m.get("photos", [])) + len(m.get("dropped", {}))
    ctx.numbers["align"] = {
        "photos": n_all, "kept": stack.n_photos, "dropped": m.get("dropped", {}),
        "camera": m.get("camera", {}).get("source"),
        "reprojection_rms_px_median": float(np.median(m["reprojection_rms_px"]))
        if m.get("reprojection_rms_px") else None,
        "grid": list(stack.shape), "pixel_size_mm": stack.pixel_size * 1e3,
        "valid_fraction": float(stack.valid.mean())}
    if m.get("dropped"):
        ctx.warn(f"{len(m['dropped'])} of {n_all} photos dropped (see 'Input photos')")
    src = str(m.get("camera", {}).get("source", ""))
    if "self" in src:
        ctx.warn("camera intrinsics self-calibrated from the boards (no calibration or EXIF "
                 "focal length in capture.json)")


def stage_reconstruct(ctx: RunContext) -> None:
    """Per-pixel normals and SV-BRDFs from the photos not held out (writes
    ``reconstruction.npz`` and ``maps/``; sets ``ctx.library``, ``ctx.rec``, ``ctx.train``,
    ``ctx.held``)."""
    from uvbrdf.capture.stack import photo_subset
    from uvbrdf.library.core import load_library
    from uvbrdf.svbrdf.few_photo import FEW_PHOTOS
    from uvbrdf.svbrdf.pipeline import reconstruct

    o = ctx.options
    stack = ctx.stack
    if uses_few_photo(o, stack.n_photos):
        _reconstruct_few_photo(ctx)
        return
    held = holdout_indices(stack.n_photos, o.holdout)
    if o.holdout and held.size == 0:
        ctx.warn(f"only {stack.n_photos} photos kept: too few to hold some out, so there is no "
                 "held-out-photo check")
    if stack.n_photos <= FEW_PHOTOS:
        ctx.warn(f"{stack.n_photos} photos: this run uses the per-pixel dictionary fit, which "
                 f"with <= {FEW_PHOTOS} photos re-rendered left-out photos worse than the few-"
                 "photo model on the realistic suite (leave out --model dictionary to use it)")
    train = np.setdiff1d(np.arange(stack.n_photos), held)
    ctx.train, ctx.held = train, held
    if ctx.library is None:
        ctx.library = load_library(o.library, o.resolution, progress=o.progress)
    sub = photo_subset(stack, train) if held.size else stack
    if o.tiles is not None:
        rec = _reconstruct_tiles(ctx, sub)
    else:
        rec = reconstruct(sub, ctx.library, progress=o.progress, **o.reconstruct)
    rec.meta["heldout_photos"] = [stack.meta.get("photos", [])[q] if stack.meta.get("photos")
                                  else int(q) for q in held]
    rec.save(ctx.path("reconstruction.npz"))
    for p in rec.save_maps(ctx.work / "maps"):
        ctx.files[f"maps/{p.name}"] = ctx.out / "maps" / p.name
    ctx.rec = rec
    ctx.numbers["reconstruct"] = {
        "photos_fitted": int(train.size), "photos_held_out": int(held.size),
        "library": o.library, "exemplars": rec.exemplar_names,
        "strength": rec.meta.get("strength"),
        "model": "dictionary",
        "calibrated": rec.meta.get("calibrated"),
        "in_sample_error": rec.meta.get("in_sample_error"),
        "in_sample_error_all": rec.meta.get("in_sample_error_all"),
        "in_sample_pixels": IN_SAMPLE_PIXELS,
        "normal_uncertainty_deg_median": float(np.degrees(np.nanmedian(rec.normal_uncertainty))),
        "seconds": rec.meta.get("timing_s", {}).get("total")}


def uses_few_photo(options: RunOptions, n_photos: int) -> bool:
    """Whether the run fits the few-photo model (``options.model``; ``"auto"``: at most
    :data:`~uvbrdf.svbrdf.few_photo.FEW_PHOTOS` photos and no tiled reconstruction).

    Examples
    --------
    >>> uses_few_photo(RunOptions(), 9), uses_few_photo(RunOptions(), 40)
    (True, False)
    >>> uses_few_photo(RunOptions(model="dictionary"), 9)
    False
    """
    from uvbrdf.svbrdf.few_photo import FEW_PHOTOS

    if options.model != "auto":
        return options.model == "few-photo"
    return n_photos <= FEW_PHOTOS and options.tiles is None


def _reconstruct_few_photo(ctx: RunContext) -> None:
    """The few-photo model (:func:`uvbrdf.svbrdf.few_photo.fit_few_photo`) fitted to all photos
    but one held out (the middle photo; none with ``holdout=0`` or under 3 photos), wrapped as
    a :class:`uvbrdf.apply.model.FewPhotoResult`; writes ``few_photo.npz`` and ``maps/``."""
    from uvbrdf.apply.model import FewPhotoResult, export_scale
    from uvbrdf.capture.stack import photo_subset
    from uvbrdf.svbrdf.few_photo import fit_few_photo

    o, stack = ctx.options, ctx.stack
    held = holdout_indices(stack.n_photos, 1, min_train=2) if o.holdout else \
        np.zeros(0, np.int64)
    train = np.setdiff1d(np.arange(stack.n_photos), held)
    ctx.train, ctx.held = train, held
    sub = photo_subset(stack, train) if held.size else stack
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = fit_few_photo(sub, progress=o.progress, **o.few_photo)
    for w in caught:
        ctx.warn(str(w.message))
    model.meta["heldout_photos"] = [stack.meta.get("photos", [])[q] if stack.meta.get("photos")
                                    else int(q) for q in held]
    model.save(ctx.path("few_photo.npz"))
    rec = FewPhotoResult(model, sub.capture_geometry, scale=export_scale(model))
    for name, img in _few_photo_maps(rec).items():
        from uvbrdf.common.colour import write_png

        write_png(ctx.path(f"maps/{name}.png"), img)
    ctx.rec = rec
    ins, ins_all = _in_sample_errors(rec, sub)
    m = model.meta
    ctx.numbers["reconstruct"] = {
        "model": "few-photo", "photos_fitted": int(train.size),
        "photos_held_out": int(held.size), "chosen": m.get("chosen"),
        "level_share": m.get("level_share"),
        "cv_levels": m.get("levels"),
        "cv_heldout_mean": (m.get("cv") or {}).get("heldout_mean"),
        "cv_heldout_se": (m.get("cv") or {}).get("heldout_se"),
        "under_observed_share": (m.get("under_observed") or {}).get("share"),
        "export_scale": rec.scale,
        "in_sample_error": ins, "in_sample_error_all": ins_all,
        "in_sample_pixels": IN_SAMPLE_PIXELS,
        "calibrated": False,                 # the flash scale is absorbed into the maps
        "seconds": m.get("timing_s")}


def _few_photo_maps(rec: Any) -> dict[str, NDArray[np.uint8]]:
    """PNG maps of the few-photo model: normals, albedo (sRGB), roughness, level and
    under-observed pixels."""
    from uvbrdf.common.colour import linear_to_srgb8
    from uvbrdf.svbrdf.few_photo_levels import LEVELS
    from uvbrdf.svbrdf.result import normals_to_rgb

    m = rec.model
    a = np.nan_to_num(np.asarray(m.albedo, np.float64))
    top = max(float(np.percentile(a, 99)), 1e-12)
    grey = np.round(255 * np.clip(np.nan_to_num(np.asarray(m.roughness, np.float64)), 0, 1))
    level = np.round(255 * np.asarray(m.level, np.float64) / (len(LEVELS) - 1))
    out = {"normals": normals_to_rgb(m.normals), "albedo": linear_to_srgb8(a / top),
           "roughness": grey.astype(np.uint8), "level": level.astype(np.uint8)}
    if m.under_observed is not None:
        out["under_observed"] = (255 * np.asarray(m.under_observed)).astype(np.uint8)
    return out


def _in_sample_errors(rec: Any, stack: Any) -> tuple[float, float]:
    """The few-photo model's in-sample error on the photos it was fitted to, after one global
    scale (:func:`uvbrdf.svbrdf.few_photo.heldout_scaled_error`): over the valid pixels (clipped
    ones as lower bounds), and over all pixels (every finite observation a plain target)."""
    from uvbrdf.common.metrics import heldout_scaled_error

    pred = np.stack([rec.render_photo(q) for q in range(stack.n_photos)])
    obs = stack.intensities
    valid = stack.valid
    ins = heldout_scaled_error(pred, obs, valid, _clipped(obs, valid))[0]
    every = np.all(np.isfinite(obs), axis=-1)
    return ins, heldout_scaled_error(pred, obs, every)[0]


def stage_check(ctx: RunContext) -> None:
    """Held-out photos re-rendered by the reconstruction, the flat-normal Lambert + lobe
    baseline fitted to the same photos and (simulated captures) the ground truth (sets
    ``ctx.check``)."""
    from uvbrdf.capture.stack import photo_subset
    from uvbrdf.svbrdf.baseline import fit_baseline

    if ctx.held is None or ctx.held.size == 0:
        ctx.check = {}
        return
    from uvbrdf.apply.model import is_few_photo

    few = is_few_photo(ctx.rec)
    assert ctx.train is not None  # set with ctx.held
    base = fit_baseline(photo_subset(ctx.stack, ctx.train))
    oracle = ground_truth_oracle(ctx.rec, ctx.stack, ctx.capture_dir, ctx.library) \
        if ctx.capture_dir is not None and not few else None
    chk = heldout_check(ctx.stack, ctx.rec, ctx.held, base, oracle, scaled=few)
    chk["baseline_in_sample"] = base.in_sample_error
    chk["baseline_roughness"] = base.m
    ctx.check = chk
    ctx.numbers["heldout"] = {k: chk[k] for k in ("photos", "ours", "baseline", "oracle",
                                                 "per_photo", "baseline_in_sample", "metric")
                              if chk.get(k) is not None}
    if chk["baseline"] is not None and chk["ours"] > chk["baseline"]:
        them = "it" if len(chk["photos"]) == 1 else "them"
        ctx.warn(f"held-out photo{'' if them == 'it' else 's'}: the reconstruction "
                 f"({100 * chk['ours']:.1f} %) predicts {them} "
                 f"worse than the flat-normal Lambert baseline ({100 * chk['baseline']:.1f} %); "
                 "more photos, or photos nearer the highlights, usually help")


def stage_surface(ctx: RunContext) -> None:
    """Confidence-weighted Poisson integration of the normals (Sec. 5.1): ``surface/``."""
    from uvbrdf.apply.model import albedo_texture, surface_weights_of
    from uvbrdf.common.colour import linear_to_srgb8, write_png
    from uvbrdf.surface.mesh import (
        save_mesh,
        surface_from_reconstruction,
        surface_image,
        surface_mesh,
    )

    rec = ctx.rec
    height = surface_from_reconstruction(rec, surface_weights_of(rec))
    np.save(ctx.path("surface/height.npy"), height)
    alb = albedo_texture(rec)
    tex = linear_to_srgb8(alb / max(1.0, _pctl99(alb)))
    mesh = surface_mesh(rec, height, tex)
    save_mesh(mesh, ctx.path("surface/surface.ply"))
    save_mesh(mesh, ctx.path("surface/surface.obj"))
    write_png(ctx.path("surface/albedo.png"), tex)
    ctx.height = height
    if ctx.options.surface_image:
        try:
            img = surface_image(rec, height, tex, window_size=(800, 600))
        except Exception as e:  # noqa: BLE001 - no OpenGL for VTK: the report says so
            ctx.warn(f"3-D surface not rendered ({type(e).__name__}: {e})")
        else:
            write_png(ctx.path("surface/surface.png"), img)
            ctx.images["surface"] = img
    ctx.numbers["surface"] = {"relief_range_mm": float(np.ptp(height)) * 1e3,
                              "relief_rms_mm": float(np.std(height)) * 1e3}


def _pctl99(a: NDArray) -> float:
    """The 99th percentile of the finite values (0 when there are none)."""
    v = np.asarray(a, np.float64)
    v = v[np.isfinite(v)]
    return float(np.percentile(v, 99)) if v.size else 0.0


def stage_relight(ctx: RunContext) -> None:
    """The sample under novel point lights (Sec. 5.2): ``relit/relit_NN.png`` + ``relit.npy``."""
    from uvbrdf.apply.relight import relight
    from uvbrdf.common.colour import linear_to_srgb8, write_png
    from uvbrdf.common.colour import percentile_exposure as auto_exposure

    cam = np.asarray(ctx.options.camera_m, float)
    imgs = []
    for light in ctx.options.novel_lights_m:
        imgs.append(relight(ctx.rec, cam, np.asarray(light, float)))
    stackd = np.stack(imgs)
    e = auto_exposure(stackd)
    np.save(ctx.path("relit/relit.npy"), stackd)
    for i, img in enumerate(imgs):
        write_png(ctx.path(f"relit/relit_{i:02d}.png"), linear_to_srgb8(img * e))
    ctx.relit = [(np.asarray(lt, float), im)
                 for lt, im in zip(ctx.options.novel_lights_m, imgs, strict=True)]
    ctx.extra["relit_exposure"] = float(e)
    (ctx.work / "relit" / "lights.json").write_text(json.dumps(
        {"camera_mm": (cam * 1e3).tolist(),
         "lights_mm": [[v * 1e3 for v in lt] for lt in ctx.options.novel_lights_m],
         "exposure": float(e), "units": "mm, sample frame; relit.npy linear RGB"}, indent=1))
    ctx.files["relit/lights.json"] = ctx.out / "relit" / "lights.json"


def stage_traits(ctx: RunContext) -> None:
    """Material-trait maps (Sec. 5.2, Fig. 7) from the dictionary's labels: ``traits/``."""
    from uvbrdf.apply.model import is_few_photo, model_traits
    from uvbrdf.apply.traits import trait_false_colour, trait_segmentation
    from uvbrdf.common.colour import write_png
    from uvbrdf.library.synthetic import TRAITS

    m = model_traits(ctx.rec, ctx.library)
    seg = trait_segmentation(m)
    np.save(ctx.path("traits/traits.npy"), m)
    write_png(ctx.path("traits/traits.png"), trait_false_colour(m))
    summary = {"groups": list(TRAITS),
               "weighting": "glTF metallic and smoothness" if is_few_photo(ctx.rec) else "energy",
               "area_fraction": [float(np.mean(seg == i)) for i in range(len(TRAITS))],
               "mean_fraction": [float(v) for v in m.reshape(-1, len(TRAITS)).mean(0)]}
    ctx.path("traits/traits.json").write_text(json.dumps(summary, indent=1))
    ctx.traits = m
    ctx.numbers["traits"] = summary


def stage_report(ctx: RunContext) -> None:
    """``report.html`` (:func:`uvbrdf.apply.report.build_report`), written by
    :func:`run_capture` once the run has ended, with the times of run.json."""
    from uvbrdf.apply.report import build_report

    ctx.numbers["versions"] = _versions()
    ctx.numbers["warnings"] = list(ctx.warnings)
    ctx.extra["report_html"] = build_report(ctx, progress=ctx.options.progress)


#: The default stages, in order.  ``init`` (photos folder -> capture folder) belongs before
#: ``align`` and a material ``export`` after ``traits``.
DEFAULT_STAGES: tuple[Stage, ...] = (
    Stage("init", stage_init, "photos -> capture.json (when the folder has none)"),
    Stage("align", stage_align, "boards -> poses -> aligned stack"),
    Stage("reconstruct", stage_reconstruct, "normals and SV-BRDF"),
    Stage("check", stage_check, "held-out photos vs the baseline"),
    Stage("surface", stage_surface, "normals -> height -> mesh"),
    Stage("relight", stage_relight, "novel lights"),
    Stage("traits", stage_traits, "material traits"),
    Stage("export", stage_export, "glTF / OBJ material"),
    Stage("report", stage_report, "report.html"),
)


def _finish(work: Path, out: Path, force: bool) -> None:
    """Move ``work`` to ``out`` (replacing it when ``force``), leaving nothing half-written.

    Without ``force`` an ``out`` that another run put in place meanwhile is kept and this run
    fails (the rename onto a non-empty folder is refused atomically)."""
    from uvbrdf.common.outputs import partial_path

    trash = None
    if out.exists():
        if not force:
            raise UvbrdfError(f"--out {out}: another run wrote it while this one ran; its result "
                              "is kept and this one's discarded; choose another --out or pass "
                              "--force")
        trash = partial_path(out, "old")
        trash.mkdir()
        out.rename(trash / out.name)
    try:
        work.rename(out)
    except OSError as e:
        if e.errno in (errno.EEXIST, errno.ENOTEMPTY):
            raise UvbrdfError(f"--out {out}: another run wrote it while this one ran; its "
                              "result is kept and this one's discarded; choose another --out "
                              "or pass --force") from None
        raise
    if trash is not None:
        shutil.rmtree(trash, ignore_errors=True)


def _reconstruct_tiles(ctx: RunContext, sub: Any) -> Any:
    """The reconstruction of ``sub`` tile by tile, resumable (``RunOptions.tiles``)."""
    from uvbrdf.common.tasks import connect
    from uvbrdf.svbrdf.tiled import reconstruct_tiled

    o = ctx.options
    t = dict(o.tiles or {})
    store = t.pop("store", None) or ctx.out.parent / f"{ctx.out.name}.tiles.zarr"
    with connect(int(t.pop("workers", 0) or 0), t.pop("scheduler", None)) as client:
        return reconstruct_tiled(sub, ctx.library, out=store, client=client,
                                 progress=o.progress, verbose=True, **t, **o.reconstruct)


def run_capture(
    source: str | Path,
    out_dir: str | Path,
    options: RunOptions | None = None,
    *,
    stages: Sequence[Stage] | None = None,
    extra_stages: Sequence[tuple[str, Stage]] = (),
    force: bool = False,
    context: dict[str, Any] | None = None,
) -> RunContext:
    """Run the stages on a capture folder and write ``out_dir`` (module docstring).

    Parameters
    ----------
    source : path
        A capture folder holding ``capture.json`` (format: :mod:`uvbrdf.capture.files.capture_io`).
    out_dir : path
        Output folder; written as a temporary sibling and moved into place at the end.
    options : RunOptions, optional
    stages : sequence of Stage, optional
        Default :data:`DEFAULT_STAGES`.
    extra_stages : sequence of (name, Stage)
        Each stage is inserted before the stage called ``name`` (``""``: appended).
    force : bool
        Replace an existing ``out_dir``.
    context : dict, optional
        Attributes to set on the :class:`RunContext` before the first stage (e.g. a loaded
        ``library``).

    Returns
    -------
    RunContext (with ``work`` pointing at the final folder).

    Examples
    --------
    >>> import tempfile
    >>> run_capture(Path(tempfile.mkdtemp()) / "nothing", Path(tempfile.mkdtemp()) / "out")
    ... # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    uvbrdf.errors.UvbrdfError: ...nothing: no such capture folder
    >>> # run_capture("my_capture", "out")  -> out/report.html (see tests/test_run.py)
    """
    opts = options if options is not None else RunOptions()
    opts.check()
    src = Path(source)
    out = Path(out_dir).absolute()
    if not src.exists():
        raise UvbrdfError(f"{src}: no such capture folder")
    if out.exists() and not out.is_dir():
        raise UvbrdfError(f"--out {out}: is a file, not a folder; choose another --out")
    if out.exists() and not force:
        raise UvbrdfError(f"{out} already exists; choose another --out or pass --force")
    if out.resolve() == src.resolve() or src.resolve() in out.resolve().parents:
        raise UvbrdfError(f"--out {out} lies inside the capture folder {src}; write elsewhere")
    todo = list(DEFAULT_STAGES if stages is None else stages)
    for before, st in extra_stages:
        names = [s.name for s in todo]
        if before and before not in names:
            raise UvbrdfError(f"run_capture: no stage {before!r} to insert {st.name!r} before")
        todo.insert(names.index(before) if before else len(todo), st)
    out.parent.mkdir(parents=True, exist_ok=True)
    from uvbrdf.common.outputs import partial_path, sweep_stale_partials

    sweep_stale_partials(out)
    work = partial_path(out)
    work.mkdir()
    umask = os.umask(0)
    os.umask(umask)
    work.chmod(0o777 & ~umask)                  # mkdtemp's 0700 is not what a folder gets
    ctx = RunContext(source=src, out=out, work=work, options=opts)
    for k, v in (context or {}).items():
        setattr(ctx, k, v)
    t_all = time.perf_counter()
    bar = progress_bar(total=len(todo), desc="stages", show=opts.progress, unit="stage")
    try:
        for i, st in enumerate(todo):
            if bar is not None:
                bar.set_description(f"stage {i + 1}/{len(todo)}: {st.name}")
            t = time.perf_counter()
            st.run(ctx)
            ctx.timings[st.name] = round(time.perf_counter() - t, 2)
            if bar is not None:
                bar.update(1)
        ctx.timings["total"] = round(time.perf_counter() - t_all, 2)
        ctx.numbers["timings_s"] = dict(ctx.timings)
        ctx.numbers["files"] = sorted(ctx.files)
        ctx.numbers["source"] = str(src.absolute())
        if "report_html" in ctx.extra:
            from uvbrdf.apply.report_sections import fill_timings

            ctx.path("report.html").write_text(
                fill_timings(ctx.extra.pop("report_html"), ctx.timings), encoding="utf-8")
            ctx.numbers["files"] = sorted(ctx.files)
        ctx.path("run.json").write_text(json.dumps(ctx.numbers, indent=1, default=_json))
        _finish(work, out, force)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    finally:
        if bar is not None:
            bar.close()
    ctx.work = out
    return ctx


def _json(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)
