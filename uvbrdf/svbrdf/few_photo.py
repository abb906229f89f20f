r"""A few-photo SV-BRDF model that falls back instead of overfitting: a nested family, guarded
and refined per capture, chosen by leave-one-photo-out.

With about nine hand-held flash photos a per-pixel fit (Hui et al. 2017, Sec. 4, Eqs. 4-7) has
about as many unknowns per pixel as observations of its highlight: it fits the photos it saw and
re-renders a left-out one worse than the simple flat-normal Lambert + global-lobe baseline
(:mod:`uvbrdf.svbrdf.baseline`).  :func:`fit_few_photo` therefore

1. **refines the capture** (:mod:`uvbrdf.svbrdf.few_photo_refine`): the flash's fall-off, its
   offset from the lens, per-photo exposure gains and small per-photo position corrections,
   each kept only when leave-one-photo-out shows a significant gain (the flash offset, which
   every phone has, when its gain exceeds one standard error);
2. fits a **nested family** (:mod:`uvbrdf.svbrdf.few_photo_levels`): ``"baseline"`` (flat
   normals, per-pixel Lambert albedo, one global Beckmann lobe), ``"segments"`` (one GGX lobe
   per segment of a spatially coherent segmentation), ``"normals"`` (per-pixel normals under a
   prior to the plane and a smoothness prior, :mod:`uvbrdf.svbrdf.normal_search`) and
   ``"full"`` (per-pixel lobes and albedo under smoothness priors), all with the reflectance
   :math:`\rho = a_p/\pi + k_s D_m(\theta_h)/(4\cos\theta_i\cos\theta_o)` and the stack's
   image formation (:mod:`uvbrdf.svbrdf.few_photo_data`);
3. **chooses the level per region** by leave-one-photo-out (every photo held out once, each
   level fitted on the others, the held-out photo re-rendered and compared after one global
   scale, :func:`uvbrdf.common.metrics.heldout_scaled_error`) with the guarded one-standard-
   error rule of :func:`uvbrdf.svbrdf.selection.choose_nested`: a level beyond the baseline
   needs a significant gain across folds, tested by serial gatekeeping
   (:func:`uvbrdf.svbrdf.selection.choose_regions`, Dmitrienko & Tamhane 2007): the whole
   sample's gain first, and the regions, at the full level, only once it is shown; a region
   without a significant gain of its own keeps the whole sample's level where its own held-out
   photos re-render better with it than with the baseline (``region_default="sample"``), else
   the baseline; a level that re-renders held-out photos no better than predicting nothing is
   never chosen.  Every fold re-renders its held-out photo with the refinements as estimated
   without that photo (:attr:`uvbrdf.svbrdf.few_photo_refine.Refinement.folds`), as the
   photo's own evaluation would.

**Guards.**  Albedo and lobe strength are bounded relative to the capture's scale; a pixel seen
validly by fewer than :data:`MIN_OBSERVATIONS` photos (:attr:`FewPhotoModel.under_observed`)
takes its segment's or its neighbours' values instead of its own fit above the baseline level
(at the baseline level it keeps the baseline's own bounded albedo: a region that falls back
re-renders as the baseline does), and a warning says how many there are and where when they
are many.  The maps hold, per pixel, the parameters of the
level recorded in ``level`` (``meta["level_share"]`` and ``meta["regions"]`` are computed from
the same map).

Clipped pixels (invalid and at the white level) are lower bounds; the per-capture flash scale
and white balance are unknown and absorbed into the albedo and lobe strengths; gamma-encoded
photos are decoded to linear on reading (:mod:`uvbrdf.capture.capture_io`).
"""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.image_formation import VALIDITY, light_view_geometry
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.common.metrics import heldout_scaled_error
from uvbrdf.common.moved import moved_names
from uvbrdf.common.npzio import load_npz, save_npz
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.few_photo_data import (
    PhotoData,
    photo_data,
    photo_subset_data,
    predict,
    strided_labels,
    strided_stack,
)
from uvbrdf.svbrdf.few_photo_levels import (
    LEVELS,
    M_GRID,
    MIN_OBSERVATIONS,
    Bounds,
    FitOptions,
    LevelFit,
    fit_levels,
    fit_levels_coarse,
    fit_lobes,
    observed_pixels,
)
from uvbrdf.svbrdf.few_photo_refine import (
    REFINEMENTS,
    Refinement,
    camera_frames,
    choose_refinements,
    observed_peak,
    refined,
)
from uvbrdf.svbrdf.selection import (
    choose_regions,
    critical_value,
    one_standard_error,
)

__all__ = ["SHAPES", "under_observed_summary", "FewPhotoModel", "fit_few_photo", "fit_level",
           "REAL_CAPTURE_MODEL", "FEW_PHOTOS", "UNDER_OBSERVED_WARNING"]

#: a name this module used to show, now imported from where it is defined (a
#: DeprecationWarning on first use here; it goes in the next release)
__getattr__ = moved_names(__name__, {
    "ggx_lobe": "uvbrdf.svbrdf.few_photo_data.ggx_lobe",
})

FORMAT = "uvbrdf-few-photo/1"
F32 = np.float32
#: The lobe shapes: 0 Beckmann (the baseline's), 1 GGX / Trowbridge-Reitz (heavier tails).
SHAPES = ("beckmann", "ggx")
#: A warning is given when at least this share of the pixels is under-observed.
UNDER_OBSERVED_WARNING = 0.05
#: What a real few-photo capture (about nine hand-held flash photos, uncalibrated) is
#: reconstructed with: ``"few-photo"``, this module's nested model (``uvbrdf reconstruct
#: --model auto``), not a dictionary fit (chosen on the realistic suite by
#: ``benchmarks/fewphoto_dictionary.py``; the policy is ``benchmarks/few_photo_policy.py``).
REAL_CAPTURE_MODEL = "few-photo"
#: Up to this many photos a capture is in the few-photo regime of :data:`REAL_CAPTURE_MODEL`.
FEW_PHOTOS = 12


@dataclass
class FewPhotoModel:
    """Per-pixel parameters of the few-photo model (any level) and what the choice trusted.

    ``normals`` (H, W, 3), ``albedo`` (H, W, 3), ``roughness`` (H, W) the lobe's m (Beckmann)
    or alpha (GGX), ``ks`` (H, W, 3); ``labels`` (H, W) segment per pixel; ``level`` (H, W)
    index into :data:`LEVELS` per pixel; ``meta`` the cross-validation table, the chosen levels,
    the refinements and the timing; ``lobe_shape`` (H, W) index into :data:`SHAPES` per pixel;
    ``n_valid`` (H, W) how many photos saw the pixel validly (neither clipped nor dark nor off
    the sample): a pixel with fewer than :data:`MIN_OBSERVATIONS` is *under-observed*;
    ``flash_offset`` (2,) the flash's estimated offset from the recorded light position in each
    camera's frame (metres; :func:`uvbrdf.svbrdf.few_photo_refine.camera_frames`), applied by
    :meth:`render_photo`.
    """

    normals: NDArray[np.float32]
    albedo: NDArray[np.float32]
    roughness: NDArray[np.float32]
    ks: NDArray[np.float32]
    labels: NDArray[np.int16]
    level: NDArray[np.int8]
    world_points: NDArray[np.float32]
    falloff_exponent: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)
    lobe_shape: NDArray[np.int8] | None = None
    n_valid: NDArray[np.int16] | None = None
    flash_offset: NDArray[np.float64] | None = None

    @property
    def under_observed(self) -> NDArray[np.bool_] | None:
        """(H, W) True where fewer than :data:`MIN_OBSERVATIONS` photos saw the pixel validly."""
        return None if self.n_valid is None else self.n_valid < MIN_OBSERVATIONS

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.albedo.shape[0]), int(self.albedo.shape[1]))

    def render(self, camera_position: ArrayLike, light_position: ArrayLike,
               light_intensity: ArrayLike = 1.0, light_axis: ArrayLike | None = None
               ) -> NDArray[np.float32]:
        r"""Linear RGB (H, W, 3) for one camera and point light (the stack's image formation),
        with the fitted :math:`\cos^k` fall-off about ``light_axis`` (default: from the camera
        towards the sample's centre; flash fall-off and lens vignetting of a collocated phone).

        Examples
        --------
        >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
        >>> st, _ = fewphoto_scene("lid", resolution=12, seed=0)
        >>> m = fit_level(st, "baseline")
        >>> m.render(st.camera_positions[0], st.light_positions[0]).shape
        (12, 12, 3)
        """
        cp = np.asarray(camera_position, float)
        ax = -cp / np.linalg.norm(cp) if light_axis is None else np.asarray(light_axis, float)
        e = np.broadcast_to(np.asarray(light_intensity, float), (3,))
        g = light_view_geometry(self.world_points.reshape(-1, 3), cp[None],
                                np.asarray(light_position, float)[None], e[None], ax[None],
                                self.falloff_exponent, dtype=np.float64)
        pred = predict(self.normals.reshape(-1, 3).astype(np.float64), g.irradiance,
                       g.light_dirs, g.view_dirs, self.albedo.reshape(-1, 3),
                       self.roughness.ravel(), self.ks.reshape(-1, 3),
                       None if self.lobe_shape is None else self.lobe_shape.ravel())
        return pred.reshape(*self.shape, 3).astype(F32)

    def photo_light(self, stack: AlignedStack, q: int) -> NDArray[np.float64]:
        """Photo ``q``'s flash position: the recorded one plus :attr:`flash_offset` in its
        camera's frame."""
        lp = np.asarray(stack.light_positions[q], np.float64)
        if self.flash_offset is None or not np.any(self.flash_offset):
            return lp
        ex, ey = camera_frames(stack.camera_positions[q:q + 1], stack.light_axes[q:q + 1])
        return lp + self.flash_offset[0] * ex[0] + self.flash_offset[1] * ey[0]

    def render_photo(self, stack: AlignedStack, q: int) -> NDArray[np.float32]:
        """Re-render photo ``q`` of ``stack`` (its recorded camera, its light corrected by the
        estimated flash offset, its intensity)."""
        return self.render(stack.camera_positions[q], self.photo_light(stack, q),
                           stack.light_intensities[q], stack.light_axes[q])

    def save(self, path: str | Path) -> Path:
        """Write the model to one ``.npz`` (temporary name, then renamed).

        Examples
        --------
        >>> import tempfile
        >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
        >>> st, _ = fewphoto_scene("lid", resolution=10, seed=0)
        >>> p = fit_level(st, "baseline").save(Path(tempfile.mkdtemp()) / "m.npz")
        >>> FewPhotoModel.load(p).shape
        (10, 10)
        """
        return save_npz(path, {
            "normals": self.normals, "albedo": self.albedo, "roughness": self.roughness,
            "ks": self.ks, "labels": self.labels, "level": self.level,
            "world_points": self.world_points,
            "falloff_exponent": np.array(self.falloff_exponent),
            "lobe_shape": (np.zeros(self.shape, np.int8) if self.lobe_shape is None
                           else self.lobe_shape),
            "n_valid": (np.full(self.shape, -1, np.int16) if self.n_valid is None
                        else self.n_valid),
            "flash_offset": (np.zeros(2) if self.flash_offset is None
                             else np.asarray(self.flash_offset, np.float64)),
            "meta": np.array(json.dumps(self.meta, default=str))}, fmt=FORMAT)

    @classmethod
    def load(cls, path: str | Path) -> FewPhotoModel:
        """Read a model written by :meth:`save` (older files: no ``n_valid``, no offset)."""
        d = load_npz(path, FORMAT, "few-photo model", "run `uvbrdf reconstruct --model auto`")
        return cls(d["normals"], d["albedo"], d["roughness"], d["ks"], d["labels"], d["level"],
                   d["world_points"], float(d["falloff_exponent"]), json.loads(str(d["meta"])),
                   d["lobe_shape"] if "lobe_shape" in d else None,
                   d["n_valid"] if "n_valid" in d and d["n_valid"].min() >= 0 else None,
                   np.asarray(d["flash_offset"], np.float64) if "flash_offset" in d else None)


def _n_valid(stack: AlignedStack) -> NDArray[np.int16]:
    """(H, W) the number of photos with a valid, finite observation of each pixel."""
    fin = np.all(np.isfinite(stack.intensities), -1)
    return np.sum(stack.valid & fin, axis=0).astype(np.int16)


def under_observed_summary(n_valid: ArrayLike) -> dict[str, Any]:
    """The share of under-observed pixels (fewer than :data:`MIN_OBSERVATIONS` valid photos)
    and where they lie: the bounding box (rows, columns) and the share per image quadrant.

    Examples
    --------
    >>> s = under_observed_summary(np.array([[0, 3], [5, 9]]))
    >>> s["share"], s["bbox"]
    (0.25, [0, 1, 0, 1])
    """
    nv = np.asarray(n_valid)
    u = nv < MIN_OBSERVATIONS
    h, w = nv.shape
    rows, cols = np.nonzero(u)
    bbox = ([int(rows.min()), int(rows.max()) + 1, int(cols.min()), int(cols.max()) + 1]
            if rows.size else None)
    quads = {f"{a}-{b}": float(u[sa, sb].mean()) if u[sa, sb].size else 0.0
             for a, sa in (("top", slice(0, h // 2 or 1)), ("bottom", slice(h // 2, None)))
             for b, sb in (("left", slice(0, w // 2 or 1)), ("right", slice(w // 2, None)))}
    return {"share": float(u.mean()), "min_observations": MIN_OBSERVATIONS, "bbox": bbox,
            "share_by_quadrant": quads}


def _warn_under_observed(summary: dict[str, Any]) -> None:
    share = summary["share"]
    if share < UNDER_OBSERVED_WARNING:
        return
    r0, r1, c0, c1 = summary["bbox"]
    quad = max(summary["share_by_quadrant"].items(), key=lambda kv: kv[1])
    warnings.warn(f"few-photo model: {100 * share:.0f} % of the pixels are seen validly by "
                  f"fewer than {MIN_OBSERVATIONS} photos (rows {r0}-{r1}, columns {c0}-{c1}; "
                  f"most in the {quad[0]} quadrant, {100 * quad[1]:.0f} % of it): they take "
                  "their segment's or neighbours' values, not their own fit; photos from "
                  "above those parts, less clipped, would fill them", stacklevel=3)


def _as_model(fit: LevelFit, stack: AlignedStack, level: int | NDArray, meta: dict[str, Any],
              falloff: float = 0.0, flash_offset: NDArray | None = None) -> FewPhotoModel:
    h, w = stack.shape
    lev = (np.asarray(level, np.int8).reshape(h, w).copy() if np.ndim(level)
           else np.full((h, w), int(level), np.int8))
    n_valid = _n_valid(stack)
    meta.setdefault("under_observed", under_observed_summary(n_valid))
    return FewPhotoModel(fit.n.reshape(h, w, 3).astype(F32), fit.a.reshape(h, w, 3).astype(F32),
                         fit.m.reshape(h, w).astype(F32), fit.ks.reshape(h, w, 3).astype(F32),
                         fit.labels.reshape(h, w).astype(np.int16), lev, stack.world_points,
                         stack.falloff_exponent + falloff, meta,
                         fit.shape.reshape(h, w).astype(np.int8), n_valid,
                         None if flash_offset is None else np.asarray(flash_offset, np.float64))


def fit_level(stack: AlignedStack, level: str = "baseline", *, n_segments: int = 3,
              saturation: float = VALIDITY.saturation, seed: int = 0) -> FewPhotoModel:
    """Fit one level of the nested family (module text) to a stack, without any model choice
    or refinement (the guards apply).

    Examples
    --------
    >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    >>> st, _ = fewphoto_scene("card", resolution=12, seed=0)
    >>> int(fit_level(st, "segments").labels.max()) <= 2
    True
    """
    if level not in LEVELS:
        raise UvbrdfError(f"fit_level: level must be one of {LEVELS}, got {level!r}")
    li = LEVELS.index(level)
    fits, _ = fit_levels(photo_data(stack, saturation), li,
                         FitOptions(n_segments=n_segments, seed=seed))
    return _as_model(fits[li], stack, li, {"level": level})


def _fold_error(pred: NDArray, test: PhotoData) -> float:
    return heldout_scaled_error(pred, test.y, test.w > 0, test.clip)[0]


def _region_sums(pred: NDArray, test: PhotoData, region: NDArray, n_reg: int
                 ) -> tuple[NDArray, NDArray]:
    """Per region the squared residual and squared observation of one held-out photo, after the
    photo's global scale (the metric's, restricted)."""
    v = (test.w > 0)[..., None]
    c = test.clip[..., None] & ~v
    pp = float(np.sum(np.where(v, pred**2, 0)))
    s = float(np.sum(np.where(v, pred * test.y, 0))) / pp if pp > 0 else 1.0
    r2 = (np.where(v, (s * pred - test.y) ** 2, 0)
          + np.where(c, np.maximum(0, test.y - s * pred) ** 2, 0)).sum(axis=(0, 2))
    e2 = np.where(v | c, test.y**2, 0).sum(axis=(0, 2))
    return np.bincount(region, r2, n_reg), np.bincount(region, e2, n_reg)


#: The default regularisation path of the normals' prior to the plane (strongest first).  It
#: reaches strong weights because near-collocated photos determine a pixel's tilt weakly (the
#: module text of :mod:`uvbrdf.svbrdf.normal_search`): a weight of 10 keeps a tilt of 10 degrees
#: only where it explains about a third of the pixel's energy, as a highlight it moves does.
TILT_PATH = (10.0, 3.0, 1.0)


def _tilt_path(tilt_prior: float | tuple[float, ...]) -> tuple[float, ...]:
    """The candidate weights of the normals' tilt prior, strongest (simplest) first."""
    # numpy's isscalar TypeGuard narrows the float to generic | complex | str | ...
    path = (float(tilt_prior),) if np.isscalar(tilt_prior) else tuple(  # type: ignore[arg-type]
        float(t) for t in tilt_prior)                             # type: ignore[union-attr]
    if not path or any(not np.isfinite(t) or t < 0 for t in path):
        raise UvbrdfError(f"fit_few_photo: tilt_prior must be a weight >= 0 or a non-empty "
                          f"tuple of them, got {tilt_prior!r}")
    return tuple(sorted(path, reverse=True))


def fit_few_photo(
    stack: AlignedStack,
    *,
    levels: tuple[str, ...] = LEVELS,
    n_segments: int = 3,
    tilt_prior: float | tuple[float, ...] = TILT_PATH,
    cv_pixels: int = 40,
    refine_pixels: int = 24,
    segment_pixels: int | None = 64,
    present: tuple[str, ...] = ("flash_offset",),
    saturation: float = VALIDITY.saturation,
    per_region: bool = True,
    region_default: str = "sample",
    refinements: tuple[str, ...] = REFINEMENTS,
    falloff_grid: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0),
    significance: float = 2.0,
    min_gain: float = 0.02,
    seed: int = 0,
    progress: bool = False,
) -> FewPhotoModel:
    r"""Refine the capture, fit the nested few-photo family and choose its level per region by
    leave-one-photo-out (module text).

    Parameters
    ----------
    stack : AlignedStack
        Linear intensities; invalid pixels at or above ``saturation`` are clipped lower bounds.
    levels : tuple of str
        The candidate levels, a prefix-closed subset of :data:`LEVELS` (``"baseline"`` first).
    n_segments : int
        Materials of the ``segments`` level and above.
    tilt_prior : float or tuple of float
        Weight of the normals' prior to the plane (per radian squared, relative to the pixel's
        energy), or a regularisation path of weights: every leave-one-photo-out fold fits the
        normals under each, and the strongest whose mean held-out error is within one standard
        error of the best is used (Hastie et al. 2009, Sec. 7.10; ``meta["tilt_prior"]``).
    cv_pixels : int
        The model choice runs on a strided sub-image of about ``cv_pixels`` pixels a side.
    refine_pixels : int
        The refinements' leave-one-photo-out runs on one of about ``refine_pixels`` a side.
    segment_pixels : int or None
        ... with the segments of its reference fit found on that sub-image (None) or on a grid
        of about ``segment_pixels`` a side (at least as fine as the sub-image's) and read at
        the sub-image's pixels by nearest centre
        (:func:`uvbrdf.svbrdf.few_photo_data.strided_labels`).
    per_region : bool
        Choose the level per segment (else one level for the sample).
    region_default : {"baseline", "sample"}
        What a region without a significant gain of its own keeps: the baseline, or -- once
        the gate has shown the whole sample's gain -- the whole sample's level, unless the
        region's own held-out error with it is above its baseline's.
    refinements : tuple of str
        The candidate refinements (:data:`REFINEMENTS`; ``()``: none).
    present : tuple of str
        Refinements of a flaw every phone capture has (its flash 5-15 mm from its lens),
        kept by the one-standard-error rule rather than the family-wise test
        (:func:`uvbrdf.svbrdf.few_photo_refine.choose_refinements`).
    falloff_grid : tuple of float
        Candidate exponents k of the extra :math:`\cos^k` fall-off about the flash's axis
        (the ``"falloff"`` refinement).
    significance : float
        A level (and a refinement) must beat the simpler choice in a paired one-sided test over
        the folds at the one-sided level of a normal ``significance`` standard errors
        (Student-t), family-wise: the levels by serial gatekeeping, the whole sample first and
        only then the regions (:func:`uvbrdf.svbrdf.selection.gatekept_regions`), the
        refinements at Holm's step-down levels (:func:`uvbrdf.svbrdf.selection.holm`) ...
    min_gain : float
        ... and by at least this share of its held-out error.
    seed : int
    progress : bool
        A progress bar over the folds.

    Returns
    -------
    FewPhotoModel
        ``meta["cv"]``: per level the held-out error of every fold, its mean and standard
        error; ``meta["chosen"]`` the level most pixels use, ``meta["sample_choice"]`` the
        whole sample's; ``meta["regions"]`` the level per region and its pixel share;
        ``meta["level_share"]`` from the level map; ``meta["fell_back"]`` True when every
        region kept the baseline; ``meta["refinement"]`` what was estimated and kept.

    Examples
    --------
    >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    >>> st, _ = fewphoto_scene("tile", resolution=16, seed=0)
    >>> m = fit_few_photo(st, cv_pixels=16)
    >>> m.meta["chosen"] in LEVELS
    True
    """
    t0 = time.perf_counter()
    if not levels or levels[0] != "baseline" or any(lv not in LEVELS for lv in levels):
        raise UvbrdfError(f"fit_few_photo: levels must start with 'baseline' and be among "
                          f"{LEVELS}, got {levels!r}")
    bad = [r for r in refinements if r not in REFINEMENTS]
    if bad:
        raise UvbrdfError(f"fit_few_photo: unknown refinement(s) {bad}; choose from "
                          f"{REFINEMENTS}")
    if region_default not in ("baseline", "sample"):
        raise UvbrdfError(f"fit_few_photo: region_default must be 'baseline' or 'sample', got "
                          f"{region_default!r}")
    top = max(LEVELS.index(lv) for lv in levels)
    cand = sorted({LEVELS.index(lv) for lv in levels})
    q = stack.n_photos
    if q < 2:
        raise UvbrdfError(f"fit_few_photo: need >= 2 photos, got {q}")
    tilts = _tilt_path(tilt_prior)
    o = FitOptions(n_segments=n_segments, tilt_prior=tilts[0], seed=seed)
    h, w = stack.shape
    stride = max(1, int(round(max(h, w) / cv_pixels)))
    full0 = photo_data(stack, saturation)
    ds0 = photo_data(strided_stack(stack, stride), saturation)
    # the refinements are a few numbers per capture: a coarser sub-image estimates them; their
    # reference fit is one lobe per segment (GGX; the baseline's Beckmann when only the
    # baseline is a candidate) on a coarse roughness grid.  Its segments are those of the
    # sub-image itself, or (segment_pixels) found on a finer grid and read at the sub-image's
    # pixels: a structure a few pixels wide (ink lines, grout) aliases on the sub-image's own
    # grid, and the segmentation of the aliased image mixes materials
    r_stride = max(1, int(round(max(h, w) / refine_pixels)))
    l_stride = r_stride if segment_pixels is None else min(
        r_stride, max(1, int(round(max(h, w) / segment_pixels))))
    dr0 = photo_data(strided_stack(stack, r_stride), saturation)
    own = l_stride == r_stride
    fits_r, bounds_r = fit_levels(dr0, min(top, 1) if own else 0, o, scale_px=r_stride)
    if top >= 1 and not own:
        dl0 = photo_data(strided_stack(stack, l_stride), saturation)
        fits_l, _ = fit_levels(dl0, 1, o, scale_px=l_stride)
        ref_labels = strided_labels(fits_l[-1].labels.reshape(dl0.shape), l_stride, r_stride,
                                    dr0.shape)
        ref_labels = np.unique(ref_labels, return_inverse=True)[1].astype(np.int64)
    else:
        ref_labels = fits_r[-1].labels if top >= 1 else np.zeros(dr0.y.shape[1], np.int64)
    ref_k = int(ref_labels.max()) + 1
    ref_shapes = o.shapes if top >= 1 else (0,)
    o_ref = FitOptions(**{**o.__dict__, "clip_iterations": 0})
    flat = np.tile([0.0, 0.0, 1.0], (ref_labels.size, 1))

    def ref_fit(dd: PhotoData):  # noqa: ANN202
        # its lobe peaks no brighter than the photos it sees (observed_peak)
        b = replace(bounds_r, peak=observed_peak(dd))
        return fit_lobes(dd, flat, ref_labels, ref_k, o_ref, b, observed_pixels(dd),
                         ref_shapes, grid=M_GRID[::3]).predict

    # 1. the refinements, each kept where leave-one-photo-out supports it
    parts = {"set_up": time.perf_counter() - t0}
    folds = list(range(q)) if q >= 3 else []
    if refinements and folds:
        ref, ref_table = choose_refinements(dr0, ref_fit, _fold_error, refinements,
                                            significance, min_gain, falloff_grid=falloff_grid,
                                            present=present)
    else:
        ref, ref_table = Refinement(), {}
    parts["refinements"] = time.perf_counter() - t0 - sum(parts.values())
    ds = refined(ds0, ref)
    full = refined(full0, ref)
    # the regions: the segmentation of the whole refined capture
    fits_full, bounds = fit_levels(full, min(top, 1), o)
    region_full = fits_full[-1].labels if top >= 1 else np.zeros(h * w, np.int64)
    n_reg = int(region_full.max()) + 1
    sl = slice(stride // 2, None, stride)
    region = region_full.reshape(h, w)[sl, sl].ravel()
    parts["segmentation"] = time.perf_counter() - t0 - sum(parts.values())
    # 2. the level choice by leave-one-photo-out on the refined sub-image
    num = np.zeros((len(cand), len(folds), n_reg))
    den = np.zeros_like(num)
    err = np.full((len(cand), len(folds)), np.nan)
    it = progress_bar(folds, desc="few-photo model choice", show=progress, unit="fold")
    # the normals' prior to the plane is a regularisation path (strongest first): every fold
    # fits the normals under each weight, and the strongest within one standard error of the
    # best is used for the level choice and the maps (shrinkage towards the flat baseline)
    # every fold fits its levels on the regions' segmentation (the one the maps use, strided):
    # a segmentation re-run on each fold's sub-image is a different, less stable model than
    # the one chosen for (a fold could even break where the maps do not)
    fold_labels = region if top >= 1 else None
    fold_nseg = n_reg if top >= 1 else None
    tilt_err = np.full((len(tilts), len(folds)), np.nan)
    fold_fits: list[tuple[list[list[LevelFit]], Bounds]] = []
    tests = []
    subs = []
    for fi, hq in enumerate(it):
        tr = np.setdiff1d(np.arange(q), [hq])
        if ref.used and ref.folds:
            # the refinements as estimated without the held-out photo (it must not enter the
            # flash offset or fall-off it is re-rendered with, as in the outer evaluation)
            rf = ref.folds[hq]
            sub = refined(photo_subset_data(ds0, tr), rf)
            test = refined(photo_subset_data(ds0, [hq]), replace(rf, gains=None, pose=None),
                           held_out=True)
        else:
            sub = photo_subset_data(ds, tr)
            test = refined(photo_subset_data(ds0, [hq]), ref, held_out=True)
        subs.append(sub)
        tests.append(test)
        if top < 2:
            fl, b_f = fit_levels(sub, top, o, scale_px=stride, labels=fold_labels,
                                 n_seg=fold_nseg)
            fold_fits.append(([fl], b_f))
            continue
        low, b_f = fit_levels(sub, 1, o, scale_px=stride, labels=fold_labels, n_seg=fold_nseg)
        per_tilt = []
        for ti, t in enumerate(tilts):
            ft = fit_levels(sub, 2, replace(o, tilt_prior=t), b_f, scale_px=stride,
                            fits=low[:2], n_seg=fold_nseg)[0]
            tilt_err[ti, fi] = _fold_error(ft[2].predict(test), test)
            per_tilt.append(ft)
        fold_fits.append((per_tilt, b_f))
    t_i = 0
    tilt_mean = tilt_se = None
    if top >= 2 and len(folds) > 1:
        tilt_mean = np.nanmean(tilt_err, 1)
        tilt_se = np.nanstd(tilt_err, 1, ddof=1) / np.sqrt(np.sum(np.isfinite(tilt_err), 1))
        t_i = one_standard_error(tilt_mean, tilt_se)
    o = replace(o, tilt_prior=tilts[t_i])
    for fi in range(len(folds)):
        per_tilt, b_f = fold_fits[fi]
        fits = per_tilt[t_i if top >= 2 else 0]
        if top >= 3:
            fits = fit_levels(subs[fi], top, o, b_f, scale_px=stride, fits=fits,
                              n_seg=fold_nseg)[0]
        test = tests[fi]
        for ci, li in enumerate(cand):
            pred = fits[li].predict(test)
            err[ci, fi] = _fold_error(pred, test)
            num[ci, fi], den[ci, fi] = _region_sums(pred, test, region, n_reg)
    nf = len(folds)
    parts["level_choice"] = time.perf_counter() - t0 - sum(parts.values())
    with np.errstate(invalid="ignore", divide="ignore"):
        er_all = np.sqrt(num / den)                                   # (levels, folds, regions)
    # serial gatekeeping (:func:`uvbrdf.svbrdf.selection.choose_regions`): the whole sample's
    # gain over the baseline first, at the level of ``significance``; only when it is shown,
    # every region against its own baseline on the same folds, at the full level again (a
    # fixed sequence along the nested levels within a region, Holm's sharing between the
    # regions); a region without a gain of its own keeps the baseline or the sample's level
    if folds:
        mean = np.nanmean(err, 1)
        se = np.nanstd(err, 1, ddof=1) / np.sqrt(nf) if nf > 1 else np.zeros(len(cand))
        rc = choose_regions(err, er_all, significance, min_gain, region_default)
        ok_s, sample_choice = rc.sample_admissible, cand[rc.sample]
        gate, p_sample, p_reg, sig_reg = rc.gate, rc.p_sample, rc.p_region, rc.significant
    else:
        mean = se = np.full(len(cand), np.nan)
        ok_s = np.zeros(len(cand), bool)
        sample_choice, gate = 0, False
        p_sample, p_reg = np.ones(len(cand) - 1), np.ones((n_reg, len(cand) - 1))
        sig_reg = np.zeros((n_reg, len(cand) - 1), bool)
    level_of_region = np.full(n_reg, sample_choice, np.int64)
    regions_meta = []
    for r in range(n_reg):
        entry: dict[str, Any] = {"region": r, "share": float(np.mean(region_full == r))}
        if per_region and folds:
            er = er_all[:, :, r]
            ok_r = rc.admissible[r]
            level_of_region[r] = cand[int(rc.regions[r])]
            entry["inherited"] = bool(rc.inherited[r])
            entry.update({"heldout_mean": [float(x) for x in np.nanmean(er, 1)],
                          "heldout_se": [float(x) for x in
                                         np.nanstd(er, 1, ddof=1) / np.sqrt(max(nf, 1))],
                          "admissible": [LEVELS[cand[i]] for i in np.flatnonzero(ok_r)]})
        entry["level"] = LEVELS[int(level_of_region[r])]
        regions_meta.append(entry)
    pix_level = level_of_region[region_full]
    used = int(pix_level.max())
    # 3. the maps: the levels that some region uses, on the refined full-size capture (above
    # MAP_PIXELS the normals and per-pixel lobes on a coarser grid, the albedo at every pixel)
    if used > min(top, 1):
        fits_full, bounds = fit_levels_coarse(full, used, o, bounds, fits_full)
    parts["maps"] = time.perf_counter() - t0 - sum(parts.values())
    out = fits_full[0].copy()
    out.labels = region_full.copy()
    for li in range(1, used + 1):
        sel = pix_level == li
        f = fits_full[li]
        out.n[sel], out.a[sel], out.m[sel], out.ks[sel] = f.n[sel], f.a[sel], f.m[sel], f.ks[sel]
        out.shape[sel] = f.shape[sel]
    fell_back = bool(np.all(pix_level == 0))
    share = {LEVELS[i]: float(np.mean(pix_level == i)) for i in range(top + 1)}
    meta = {
        "levels": [LEVELS[i] for i in cand],
        "cv": {"folds": nf, "rule": "guarded one standard error over leave-one-photo-out "
                                    "folds (a level must beat the baseline by a paired "
                                    "Student-t test at the one-sided level of z = "
                                    f"{significance}, family-wise by serial gatekeeping: the "
                                    "whole sample first (Holm over the levels), then the "
                                    "regions (a fixed sequence along the levels, Holm between "
                                    f"the regions); and by {min_gain}; predicting nothing "
                                    "never wins; a region without a gain of its own keeps "
                                    + ("the whole sample's level once its gain is shown, "
                                       "unless the region re-renders worse with it)"
                                       if region_default == "sample" else "the baseline)"),
               "p_value_sample": p_sample.tolist(),
               "gate_open": gate,
               "region_default": region_default,
               "p_value_region": p_reg.tolist(),
               "significant_region": sig_reg.tolist(),
               "first_step_critical_value": {
                   "sample": critical_value(significance, nf, len(cand) - 1),
                   "region": critical_value(significance, nf, n_reg)},
               "heldout_error": err.tolist(), "heldout_mean": [float(x) for x in mean],
               "heldout_se": [float(x) for x in se], "stride": stride,
               "admissible": [LEVELS[cand[i]] for i in np.flatnonzero(ok_s)],
               "metric": "relative RMSE after one global scale, clipped pixels as lower bounds"},
        "chosen": max(share, key=lambda k: (share[k], -LEVELS.index(k))),
        "sample_choice": LEVELS[sample_choice],
        "regions": regions_meta,
        "tilt_prior": {"path": list(tilts), "chosen": tilts[t_i],
                       "rule": "strongest within one standard error of the best (normals "
                               "level, leave-one-photo-out)",
                       "heldout_mean": None if tilt_mean is None else tilt_mean.tolist(),
                       "heldout_se": None if tilt_se is None else tilt_se.tolist()},
        "fell_back": fell_back,
        "level_share": share,
        "flash_scale": "unknown: absorbed into the albedo and lobe strengths",
        "falloff_exponent": ref.k_extra,
        "refinement": {**ref.to_json(), "leave_one_photo_out": ref_table},
        "bounds": {"albedo": bounds.albedo, "ks": bounds.ks},
        "timing_s": time.perf_counter() - t0,
        "timing_parts_s": parts,
    }
    model = _as_model(out, stack, pix_level.reshape(h, w), meta, ref.k_extra,
                      ref.flash_offset)
    if fell_back:
        warnings.warn("few-photo model: the photos do not support more than the flat-normal "
                      "Lambert + global-lobe baseline; it is used everywhere", stacklevel=2)
    _warn_under_observed(model.meta["under_observed"])
    return model

