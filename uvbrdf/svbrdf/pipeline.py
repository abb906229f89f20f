r"""Per-pixel normals and SV-BRDFs from an aligned stack (Hui et al. 2017, Sec. 4, Eqs. 4-7).

The pipeline (:func:`reconstruct`):

1. **Exemplars** (Sec. 4, "Identifying BRDF exemplars"): fit every dictionary atom at a dense
   random sample of pixels with the :math:`\ell_1` prior of Eq. (4) on energy-normalised atoms
   and keep the K (= 10) with the largest summed shares (:mod:`uvbrdf.svbrdf.exemplars`).  The paper
   fits with flat normals; here each sampled pixel uses the flat or the brightness-peak normal
   of step 2, whichever the union of the two selections fits better.
2. **Starting normals and abundances**: where each pixel's brightness peaks over the photos
   (:func:`uvbrdf.svbrdf.search.peak_normals`) or the flat normal (the paper's start, and
   ``start="flat"``), whichever fits better with :math:`\mathbf c^{(0)}` on :math:`\hat D`
   (Eq. 5).  The exemplars are selected once more after a first search (``reselect``).
3. **Iterative local search** (Eq. 6), coarse to fine
   (:data:`uvbrdf.svbrdf.search.DEFAULT_SCHEDULE`: the paper's :math:`T_\theta` 5 to 0.1
   degrees, :math:`T_\phi` 50 to 1 degree, without its last level), **pixel by pixel**: a
   pixel stays at its level while a candidate beats its normal (then the NNLS update of its
   :math:`\mathbf c`, Eq. 7) and descends when none does, so converged pixels drop out and
   moving ones are not cut short.
   Pixels left badly fitted are searched again from the half vectors of their brightest photos
   (``restarts``).  One normal per pixel; the candidate cost is summed over RGB.  Without
   priors the grid's end point is then refined by Levenberg-Marquardt steps with the
   abundances refitted at every normal tried (variable projection,
   :func:`uvbrdf.svbrdf.kernel.refine_at`): the grid's fixed (theta, phi) steps stall in the
   narrow curved valleys of sharp lobes seen only on their flanks.
4. **Flash scale and white balance** when the capture is not radiometrically calibrated: the
   abundances of a mixture of real materials sum to about one, so the per-channel median of
   :math:`\sum_k c_{pk}` is the unknown global scale of :math:`E_q` (divided out of
   :math:`\mathbf c`, multiplied into the stored light intensities).
5. **Confidence**: in-sample relative residual, per-pixel :math:`\theta_h` histogram (which part of
   the lobe each pixel saw), and a Laplace-approximation standard deviation of the normal.

**What the data cannot pin down is regularised** (the lessons of a straightforward
implementation that overfitted 9-photo captures): a Laplace prior on the tilt from the mean plane
(:math:`\alpha\,\angle(\mathbf n, \mathbf e_z)`), edge-aware spatial coherence of normals
(:math:`\beta\lVert\mathbf n-\bar{\mathbf n}\rVert^2`) and of abundances
(:math:`\mu\lVert\mathbf c-\bar{\mathbf c}\rVert^2`, :math:`\bar{\cdot}` the neighbourhood mean of
the previous iterate, weighted by the similarity of the pixels' observed intensities).  All three
scale with one strength :math:`s`; :math:`s` and the number of free parameters per pixel (the number
K' <= K of exemplars, best-scored first) are chosen together by **leave-one-photo-out
cross-validation** on a strided sub-image (k-fold over photos when there are many), and the
held-out-photo error is always reported beside the in-sample fit (``result.meta["cv"]``).  With 9
photos the CV typically picks two or three exemplars; with 100, all ten.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.capture.stack import AlignedStack
from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.exemplars import EXEMPLAR_METHODS, select_exemplars
from uvbrdf.svbrdf.kernel import (
    candidates_at,
    design_at,
    fit_at,
    pixel_photo_data,
    prune_at,
    refine_at,
    score_at,
    search_step,
)
from uvbrdf.svbrdf.result import Reconstruction
from uvbrdf.svbrdf.search import (
    DEFAULT_SCHEDULE,
    MAX_CANDIDATE_TILT,
    SearchLevel,
    SliceBank,
    fit_abundances,
    peak_normals,
    slice_bank,
)

__all__ = [
    "ReconstructOptions",
    "reconstruct",
    "crop_stack",
    "photo_subset",
    "relative_rmse",
    "heldout_photo_error",
    "capture_theta_d_max",
    "is_calibrated",
    "degrade_srgb8",
    "misregister",
    "brdf_relative_error",
]

F32 = np.float32


@dataclass
class ReconstructOptions:
    """Options of :func:`reconstruct` (all have working defaults).

    Attributes
    ----------
    k : number of exemplars (the paper: 10).
    exemplar_method : ``"l1"`` (energy-normalised, default) or ``"raw-l1"`` (the paper verbatim).
    exemplar_lam : l1 weight of the exemplar step (relative to each pixel's signal).
    exemplar_pixels : pixels sampled for the exemplar step.
    schedule : coarse-to-fine levels of Eq. (6) (default: the paper's without its last level,
        :data:`uvbrdf.svbrdf.search.DEFAULT_SCHEDULE`; ``PAPER_SCHEDULE`` for all of it).
    max_iter : cap on search iterations (each: candidate scan of the pixels still searching +
        abundance update of those that moved).
    level_repeats : a pixel stays at its level while it moves, at most this many times, then
        descends (so tilts beyond the sum of the thresholds are reached).
    refit : ``"scale"`` (per-candidate 1-D NNLS refit along c, default) or ``"none"`` (Eq. 6).
    l1 : weight of Eq. (4)'s l1 prior in the abundance updates, on energy-normalised atoms
        (each atom's weight is the RMS of its whole collocated slice): an atom whose lobe a pixel
        never saw costs what its lobe weighs.  Off by default: measured on the default capture
        it also suppressed the true sharp metal (in-sample error 3 % -> 27 % at 0.01).
    channels : ``"gain"`` (default: one abundance vector per pixel times an RGB gain, so every
        lobe has the same shape in all channels) or ``"independent"`` (abundances per channel).
    full_refit_levels, hard_factor : on the first levels, pixels whose relative cost exceeds
        ``hard_factor`` times the median get a full NNLS fit of c for every candidate (variable
        projection).  Off by default: with the brightness-peak start and the restarts it no
        longer changed the result (notebook 04's captures) and took a third of the time.
    polish_levels, polish_rise : without priors, the last levels of the schedule are searched
        again with variable projection for the pixels that mix exemplars one of which rises by
        more than ``polish_rise`` where the pixel never looked (:func:`_polish`; 0: every
        mixture).
    refine_iterations, refine_tolerance : without priors, every pixel's normal is then refined
        by at most ``refine_iterations`` Levenberg-Marquardt steps with the abundances refitted
        for every normal tried (:func:`uvbrdf.svbrdf.kernel.refine_at`; a pixel stops when a
        step lowers its cost by less than ``refine_tolerance``, relative; 0 iterations: off).
        The grid of Eq. (6) leaves a sharp lobe seen only on its flank 2-3 deg off in a
        narrow valley where every axis-aligned move goes uphill (measured on notebook 04's
        capture without noise, the true materials as the dictionary: copper normals 0.44 ->
        0.03 deg mean); on four default captures with 1 % noise normals 0.372 / 0.987 ->
        0.309 / 0.879 deg, held-out photos 0.062 -> 0.059, worst novel-lighting image 0.122 ->
        0.066 (geometric mean), with ``polish_levels`` 2 -> 1 at the same time.
    unseen_rise, unseen_tolerance : after the search, an exemplar whose lobe rises by more
        than ``unseen_rise`` between the smallest half-angle a pixel saw and theta_h = 0 is
        dropped from that pixel when the fit's residual grows by less than
        ``unseen_tolerance`` (relative) without it (:func:`_prune_unseen_peaks`; 0 disables).
    regularization : strength s, or ``"cv"`` to choose the model (K' exemplars, s) from
        ``cv_models`` by cross-validation over photos.
    tilt_prior, normal_smoothness, abundance_smoothness : base weights (times s) of the three
        priors (tilt in relative-squared-residual units per radian; the others per unit squared
        deviation).
    cv_models, cv_folds, cv_crop, cv_max_iter : the candidate models (number of exemplars, taken
        best-first, and prior strength), number of photo folds (leave-one-photo-out when the
        capture has at most ``loo_max`` photos), crop size in pixels and search iterations of
        the cross-validation fits.  ``cv_models`` is searched when the capture has at most
        ``loo_max`` photos; with more photos the data pin the per-pixel parameters down and
        ``cv_models_many`` (default: only the paper's K = 10 without priors) is used, the
        k-fold CV then only *reports* its held-out error (a held-out RMSE dominated by a few
        highlights is too noisy to choose priors that 100 photos do not need).  The few-photo
        candidates are all regularised: with 9 photos an unregularised K = 10 fit has about as
        many unknowns per pixel as observations of its highlight, and leave-one-photo-out does
        not see it fail (measured on notebook 04's 9-photo capture: LOO rated it best, 0.17,
        while on six new photos it was the worst, 0.57, against 0.24 for the chosen model).
    calibrated : radiometric calibration known (None: from ``stack.meta``; default calibrated).
    saturation : intensities at or above this value are masked (None: keep the stack's mask).
    tile_elements : (pixel x candidate x photo) elements per tile (bounds memory).
    cache_bytes : per-pixel geometry is kept between iterations when it takes less than this.
    continue_level, continue_tolerance : after a reselection the final search (without
        priors) continues from the first search's normals at level ``continue_level`` of the
        schedule (its coarser levels and restarts are done), for the pixels whose cost at
        those normals the new exemplars change by more than ``continue_tolerance``
        (relative; the others keep the first search's normals with the new exemplars' fit;
        measured on four captures: the same errors to within 1 %, 57 % of the 256^2
        benchmark's pixels skipped).
    restarts, restart_factor, restart_level, restart_finish_levels : pixels whose cost ends
        above ``restart_factor`` times the median are searched again from the half vectors
        of their ``restarts`` brightest photos, from level ``restart_level`` of the schedule
        on (a half vector is already within a lobe's width of the peak; measured on four
        captures level 1 was as accurate as level 0); the best end point wins.  The tries
        stop ``restart_finish_levels`` levels before the end of the schedule and only a
        winning try walks the finest levels (0: every try walks them all; only with more
        than ``loo_max`` photos and without priors).
    gain_alternations : alternations of the RGB-gain abundance fit per update (warm-started).
    coverage_bins_deg : edges of the theta_h histogram, degrees.
    reselect, reselect_rounds : select the exemplars again with the estimated normals (at most
        ``reselect_rounds`` times, until the set is stable).
    start : starting normals of the search: ``"peak"`` (default: per pixel the better fitting
        of where its brightness peaks over the photos, :func:`uvbrdf.svbrdf.search.peak_normals`,
        and the flat normal) or ``"flat"`` (the paper: the mean plane's normal).
    workers : threads over tiles in the normal search (0: one per CPU, at most 4; results do
        not depend on it).
    seed : seed of the pixel sampling.
    """

    k: int = 10
    exemplar_method: str = "l1"
    exemplar_lam: float = 0.01
    exemplar_pixels: int = 768
    schedule: tuple[SearchLevel, ...] = DEFAULT_SCHEDULE
    max_iter: int = 40
    level_repeats: int = 4
    refit: str = "scale"
    l1: float = 0.0
    channels: str = "gain"
    full_refit_levels: int = 0
    hard_factor: float = 3.0
    regularization: float | str = "cv"
    tilt_prior: float = 5e-3
    normal_smoothness: float = 0.3
    abundance_smoothness: float = 1e-2
    cv_models: tuple[tuple[int, float], ...] = ((10, 1.0), (10, 10.0), (5, 1.0), (3, 1.0),
                                                (2, 1.0), (1, 1.0))
    cv_models_many: tuple[tuple[int, float], ...] = ((10, 0.0),)
    cv_max_iter: int = 16
    cv_folds: int = 4
    loo_max: int = 12
    cv_crop: int = 24
    calibrated: bool | None = None
    saturation: float | None = None
    tile_elements: int = 1_500_000
    cache_bytes: float = 2e9
    restarts: int = 5
    polish_levels: int = 1
    refine_iterations: int = 20
    refine_tolerance: float = 1e-4
    polish_rise: float = 1.5
    unseen_rise: float = 10.0
    unseen_tolerance: float = 0.5
    continue_level: int = 3
    continue_tolerance: float = 0.01
    restart_factor: float = 1.5
    restart_level: int = 1
    restart_finish_levels: int = 2
    gain_alternations: int = 2
    coverage_bins_deg: tuple[float, ...] = (0, 1, 2, 3, 5, 7.5, 10, 15, 20, 30, 45, 60, 90)
    reselect: bool = True
    reselect_rounds: int = 1
    start: str = "peak"
    workers: int = 0
    seed: int = 0

    def check(self) -> None:
        if self.k < 1:
            raise UvbrdfError(f"reconstruct: k must be >= 1, got {self.k}")
        if self.exemplar_method not in EXEMPLAR_METHODS:
            raise UvbrdfError(f"reconstruct: exemplar_method must be one of {EXEMPLAR_METHODS}")
        if self.channels not in ("gain", "independent"):
            raise UvbrdfError(f"reconstruct: channels must be 'gain' or 'independent', got "
                              f"{self.channels!r}")
        if self.refit not in ("scale", "none"):
            raise UvbrdfError(f"reconstruct: refit must be 'scale' or 'none', got {self.refit!r}")
        if not (isinstance(self.regularization, str) and self.regularization == "cv"):
            try:
                ok = float(self.regularization) >= 0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise UvbrdfError("reconstruct: regularization must be 'cv' or a number >= 0, "
                                  f"got {self.regularization!r}")
        if self.start not in ("peak", "flat"):
            raise UvbrdfError(f"reconstruct: start must be 'peak' or 'flat', got {self.start!r}")
        if self.refine_iterations < 0 or not self.refine_tolerance >= 0:
            raise UvbrdfError("reconstruct: refine_iterations and refine_tolerance must be >= 0, "
                              f"got {self.refine_iterations} and {self.refine_tolerance}")
        if len(self.schedule) == 0 or self.max_iter < 1:
            raise UvbrdfError("reconstruct: the schedule must have a level and max_iter >= 1")


# ------------------------------------------------------------------------------------------------
# small stack helpers
# ------------------------------------------------------------------------------------------------
def crop_stack(stack: AlignedStack, rows: slice, cols: slice) -> AlignedStack:
    """A sub-stack of pixel rows/cols (all photos).

    Examples
    --------
    >>> # crop_stack(stack, slice(0, 16), slice(8, 24)).shape == (16, 16)
    """
    return AlignedStack(stack.intensities[:, rows, cols], stack.valid[:, rows, cols],
                        stack.world_points[rows, cols], stack.camera_positions,
                        stack.light_positions, stack.light_intensities, stack.pixel_size,
                        stack.light_axes, stack.falloff_exponent, dict(stack.meta))


def pixel_sample(stack: AlignedStack, rows: NDArray[np.int64], cols: NDArray[np.int64]
                 ) -> AlignedStack:
    """A 1 x N stack of scattered pixels (all photos), for per-pixel work on a sample."""
    return AlignedStack(stack.intensities[:, rows, cols][:, None],
                        stack.valid[:, rows, cols][:, None], stack.world_points[rows, cols][None],
                        stack.camera_positions, stack.light_positions, stack.light_intensities,
                        stack.pixel_size, stack.light_axes, stack.falloff_exponent,
                        dict(stack.meta))


def photo_subset(stack: AlignedStack, photos: Sequence[int] | NDArray[np.int64]) -> AlignedStack:
    """A stack with only some photos (e.g. the training photos of a held-out test)."""
    p = np.asarray(photos, dtype=np.int64)
    if p.size == 0:
        raise UvbrdfError("photo_subset: no photos selected")
    if p.min() < 0 or p.max() >= stack.n_photos:
        raise UvbrdfError(f"photo_subset: photo indices must lie in 0..{stack.n_photos - 1}")
    return AlignedStack(stack.intensities[p], stack.valid[p], stack.world_points,
                        stack.camera_positions[p], stack.light_positions[p],
                        stack.light_intensities[p], stack.pixel_size, stack.light_axes[p],
                        stack.falloff_exponent, dict(stack.meta))


def relative_rmse(pred: NDArray, obs: NDArray, valid: NDArray | None = None) -> float:
    r"""Relative RMSE :math:`\sqrt{\sum (\hat I-I)^2 / \sum I^2}` over valid pixels (and channels).

    Examples
    --------
    >>> relative_rmse(np.array([1.1, 2.0]), np.array([1.0, 2.0]))
    0.044721...
    """
    pred = np.asarray(pred, np.float64)
    obs = np.asarray(obs, np.float64)
    m = np.isfinite(obs) & np.isfinite(pred)
    if valid is not None:
        v = np.asarray(valid, bool)
        m &= v[..., None] if v.ndim == obs.ndim - 1 else v
    den = float(np.sum(np.where(m, obs, 0) ** 2))
    if den <= 0:
        return float("nan")
    return float(np.sqrt(np.sum(np.where(m, pred - obs, 0) ** 2) / den))


def capture_theta_d_max(stack: AlignedStack) -> float:
    """Largest theta_d (half the light-view angle) over all photos and the sample's corners."""
    h, w = stack.shape
    pts = stack.world_points[[0, 0, h - 1, h - 1, h // 2], [0, w - 1, 0, w - 1, w // 2]]
    lv = stack.light_positions[:, None] - pts[None]
    vv = stack.camera_positions[:, None] - pts[None]
    lv /= np.linalg.norm(lv, axis=-1, keepdims=True)
    vv /= np.linalg.norm(vv, axis=-1, keepdims=True)
    td = np.arctan2(np.linalg.norm(lv - vv, axis=-1), np.linalg.norm(lv + vv, axis=-1))
    return float(td.max())


def is_calibrated(stack: AlignedStack, override: bool | None = None) -> bool:
    """Whether the stack's light intensities are absolute (radiometrically calibrated).

    ``override`` wins; else ``stack.meta["radiometrically_calibrated"]`` (bool) or
    ``stack.meta["radiometric_calibration"]`` (``"calibrated"`` / ``"absolute"`` vs anything
    else); else False when ``stack.meta["light_intensity_known"]`` is False (a rectified capture
    without ``light_intensity``); default True.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> is_calibrated(SimpleNamespace(meta={"light_intensity_known": False}))
    False
    """
    if override is not None:
        return bool(override)
    m = stack.meta or {}
    if "radiometrically_calibrated" in m:
        return bool(m["radiometrically_calibrated"])
    if "radiometric_calibration" in m:
        v = m["radiometric_calibration"]
        return bool(v) if isinstance(v, bool) else str(v).lower() in ("calibrated", "absolute")
    if m.get("light_intensity_known") is False:
        return False
    return True


# ------------------------------------------------------------------------------------------------
# per-tile data
# ------------------------------------------------------------------------------------------------
@dataclass
class _Tile:
    rows: slice
    flat: slice
    half: NDArray[np.float32]
    light: NDArray[np.float32]
    view: NDArray[np.float32]
    theta_d: NDArray[np.float32]
    irr: NDArray[np.float32]
    td_mean: NDArray[np.float32]
    obs: NDArray[np.float32]
    w: NDArray[np.float32]
    energy: NDArray[np.float64]


def _tile_data(stack: AlignedStack, rows: slice, valid: NDArray[np.bool_]) -> _Tile:
    """Pixel-major (P, Q, ...) data of a band of rows (compiled,
    :func:`uvbrdf.svbrdf.kernel.pixel_photo_data`: the geometry of
    :meth:`~uvbrdf.capture.stack.AlignedStack.geometry`, half vectors, theta_d, masked
    observations)."""
    h, w = stack.shape
    r0 = rows.start or 0
    r1 = min(h, rows.stop) if rows.stop is not None else h
    q = stack.n_photos
    pts = np.ascontiguousarray(stack.world_points[r0:r1].reshape(-1, 3), dtype=np.float64)
    n_p = pts.shape[0]
    inten = np.ascontiguousarray(stack.intensities[:, r0:r1].reshape(q, n_p, 3))
    vmask = np.ascontiguousarray(valid[:, r0:r1].reshape(q, n_p))
    f64 = np.float64
    half, light, view, irr, obs = (np.empty((n_p, q, 3), F32) for _ in range(5))
    td, wv = np.empty((n_p, q), F32), np.empty((n_p, q), F32)
    energy, td_mean = np.empty(n_p), np.empty(n_p, F32)
    pixel_photo_data(pts, np.asarray(stack.light_positions, f64),
                     np.asarray(stack.camera_positions, f64), np.asarray(stack.light_axes, f64),
                     np.asarray(stack.light_intensities, f64), float(stack.falloff_exponent),
                     inten, vmask, half, light, view, td, irr, obs, wv, energy, td_mean)
    return _Tile(slice(r0, r1), slice(r0 * w, r1 * w), half, light, view, td, irr, td_mean, obs,
                 wv, energy)


def _tiles(stack: AlignedStack, n_cand: int, budget: int) -> list[slice]:
    h, w = stack.shape
    per = max(1, int(budget // max(1, n_cand * stack.n_photos * w)))
    return [slice(r, min(h, r + per)) for r in range(0, h, per)]


# ------------------------------------------------------------------------------------------------
# spatial coherence (edge-aware neighbourhood means)
# ------------------------------------------------------------------------------------------------
_OFFSETS = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))


def _neighbour_weights(stack: AlignedStack, valid: NDArray[np.bool_]) -> NDArray[np.float32]:
    """(8, H, W) weights exp(-d^2 / 2 sigma^2) of the guide-image distance to each neighbour.

    The guide is the pixel's mean observed log intensity over its valid photos (RGB); pixels
    across a material edge look different in every photo, so smoothing stops at edges.
    """
    w_ = valid.astype(np.float64)
    cnt = w_.sum(axis=0)
    mean = np.einsum("qhw,qhwc->hwc", w_, np.nan_to_num(stack.intensities.astype(np.float64)))
    mean = mean / np.maximum(cnt, 1)[..., None]
    guide = np.log(np.maximum(mean, 1e-6 * max(float(mean.max()), 1e-30)))
    h, w = stack.shape
    pad = np.pad(guide, ((1, 1), (1, 1), (0, 0)), mode="edge")
    d2 = np.stack([np.sum((pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] - guide) ** 2, axis=-1)
                   for dy, dx in _OFFSETS])
    sig2 = max(float(np.median(d2[:4])), 1e-4) * 4.0
    wts = np.exp(-d2 / (2 * sig2))
    # no neighbours across the border or into pixels without data
    ok = np.pad(cnt > 0, 1, constant_values=False)
    for i, (dy, dx) in enumerate(_OFFSETS):
        wts[i] *= ok[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
        if abs(dy) + abs(dx) == 2:
            wts[i] *= 0.5
    return wts.astype(F32)


def _neighbour_mean(x: NDArray, wts: NDArray[np.float32]) -> NDArray[np.float32]:
    """Weighted mean of the 8 neighbours of every pixel of x (H, W, ...)."""
    h, w = x.shape[:2]
    pad = np.pad(x, ((1, 1), (1, 1)) + ((0, 0),) * (x.ndim - 2), mode="edge")
    acc = np.zeros(x.shape, np.float64)
    tot = np.zeros((h, w), np.float64)
    for i, (dy, dx) in enumerate(_OFFSETS):
        wi = wts[i].reshape(h, w, *([1] * (x.ndim - 2)))
        acc += wi * pad[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
        tot += wts[i]
    out = np.where((tot > 0).reshape(h, w, *([1] * (x.ndim - 2))),
                   acc / np.maximum(tot, 1e-30).reshape(h, w, *([1] * (x.ndim - 2))), x)
    return out.astype(F32)


# ------------------------------------------------------------------------------------------------
# the solver
# ------------------------------------------------------------------------------------------------
@dataclass
class _State:
    normals: NDArray[np.float32]     # (H*W, 3)
    c: NDArray[np.float32]           # (H*W, K, 3)
    cost: NDArray[np.float32]        # (H*W,) relative data cost
    history: list[dict[str, float]] = field(default_factory=list)


def _n_workers(opts: ReconstructOptions) -> int:
    import os

    return int(opts.workers) if opts.workers > 0 else max(1, min(4, os.cpu_count() or 1))


def _set_threads(opts: ReconstructOptions) -> None:
    """Threads of the compiled search (numba's pool; capped by NUMBA_NUM_THREADS), handing
    pixels out in chunks of 16: a search step costs from one score to a full NNLS per
    candidate, so numba's default equal split leaves one thread idle (measured: 9.3 -> 7.2 us
    per pixel-step on two threads)."""
    import numba

    numba.set_num_threads(max(1, min(_n_workers(opts), numba.config.NUMBA_NUM_THREADS)))
    numba.set_parallel_chunksize(16)


def _weights(opts: ReconstructOptions, s: float) -> tuple[float, float, float]:
    return s * opts.tilt_prior, s * opts.normal_smoothness, s * opts.abundance_smoothness


def _fit_tile(bank: SliceBank, t: _Tile, normals: NDArray, c_prev: NDArray | None,
              channels: str, refit: bool = True) -> tuple[NDArray[np.float32], NDArray]:
    """Abundances (Eq. 7, warm-started from ``c_prev``) and relative cost at fixed normals,
    compiled (:func:`uvbrdf.svbrdf.kernel.fit_at`); cost NaN where a pixel has no data."""
    p = t.obs.shape[0]
    k = bank.n_exemplars
    c0 = np.zeros((p, k, 3), F32) if c_prev is None else np.ascontiguousarray(c_prev, F32)
    c_out = np.empty((p, k, 3), F32)
    cost = np.empty(p, F32)
    fit_at(np.ascontiguousarray(normals, F32), t.half, t.light, t.view, t.theta_d, t.irr, t.obs,
           t.w, t.energy, c0, bank.hjkc(), bank.grid.n_theta_d, channels == "gain", 3,
           bool(refit), c_out, cost)
    return c_out, np.where(t.energy > 0, cost, np.nan).astype(F32)


def _design(normals: NDArray, bank: SliceBank, half: NDArray, light: NDArray, view: NDArray,
            theta_d: NDArray, irr: NDArray) -> NDArray[np.float32]:
    """:func:`uvbrdf.svbrdf.search.design_matrix`, compiled
    (:func:`uvbrdf.svbrdf.kernel.design_at`)."""
    out = np.empty((*half.shape[:2], bank.n_exemplars, 3), F32)
    design_at(np.ascontiguousarray(normals, F32), half, light, view, theta_d, irr, bank.hjkc(),
              bank.grid.n_theta_d, out)
    return out


def _tile_source(stack: AlignedStack, valid: NDArray[np.bool_], tiles: list[slice],
                 cache_bytes: float) -> Callable[[int], _Tile]:
    """Per-tile data by tile index, kept in memory when all of it fits ``cache_bytes``."""
    h, w = stack.shape
    keep = h * w * stack.n_photos * 20 * 4 <= cache_bytes
    cache: dict[int, _Tile] = {}

    def get(ti: int) -> _Tile:
        t = cache.get(ti)
        if t is None:
            t = _tile_data(stack, tiles[ti], valid)
            if keep:
                cache[ti] = t
        return t

    return get


def _fit_tiles(bank: SliceBank, tiles: list[slice], get: Callable[[int], _Tile],
               normals: NDArray, c_prev: NDArray | None, channels: str, refit: bool = True
               ) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """:func:`_fit_tile` over the whole image: abundances (H*W, K, 3) and relative costs."""
    n_pix = normals.shape[0]
    c = np.zeros((n_pix, bank.n_exemplars, 3), F32)
    cost = np.full(n_pix, np.nan, F32)
    for ti in range(len(tiles)):
        t = get(ti)
        c[t.flat], cost[t.flat] = _fit_tile(bank, t, normals[t.flat],
                                            None if c_prev is None else c_prev[t.flat],
                                            channels, refit)
    return c, cost


def _initial_abundances(stack: AlignedStack, bank: SliceBank, valid: NDArray[np.bool_],
                        tiles: list[slice], normals: NDArray | None = None,
                        channels: str = "independent") -> NDArray[np.float32]:
    h, w = stack.shape
    n0 = np.tile(np.array([0, 0, 1], F32), (h * w, 1)) if normals is None else normals
    return _fit_tiles(bank, tiles, _tile_source(stack, valid, tiles, 0), n0, None, channels)[0]


def _start_normals(n_pix: int, tiles: list[slice], get: Callable[[int], _Tile]
                   ) -> NDArray[np.float32]:
    """Per-pixel starting normals from the brightness peak (:func:`peak_normals`), (H*W, 3)."""
    out = np.empty((n_pix, 3), F32)
    for ti in range(len(tiles)):
        t = get(ti)
        out[t.flat] = peak_normals(t.half, t.irr, t.obs, t.w)
    return out


def _solve(stack: AlignedStack, bank: SliceBank, valid: NDArray[np.bool_],
           opts: ReconstructOptions, strength: float, c0: NDArray[np.float32] | None = None,
           bar: Any = None, n0: NDArray[np.float32] | None = None,
           source: tuple[list[slice], Callable[[int], _Tile]] | None = None,
           prev_cost: NDArray | None = None) -> _State:
    r"""Eqs. (5)-(7) with the priors: a pixel-wise coarse-to-fine pattern search.

    Every pixel walks down the schedule on its own: at its current level it scores the
    candidate grid of Eq. (6) around its normal; if a candidate beats the current normal it
    moves there, refits its abundances (Eq. 7) and stays at the level (at most
    ``level_repeats`` moves per level), else it descends to the next, finer level.  A pixel that
    has passed the finest level is done, so later iterations only touch the pixels still moving
    (a compass search, Kolda, Lewis & Torczon 2003, SIAM Review 45(3), Sec. 3, with the paper's
    thresholds as its step sizes).
    """
    h, w = stack.shape
    n_pix = h * w
    alpha, beta, mu = _weights(opts, strength)
    _set_threads(opts)
    # per-tile data is kept between iterations when it fits the memory budget
    tiles, get = _search_tiles(stack, valid, opts) if source is None else source
    flat = np.tile(np.array([0, 0, 1], F32), (n_pix, 1))
    best_of_two = n0 is None and opts.start == "peak" and c0 is None
    if n0 is None:
        n0 = _start_normals(n_pix, tiles, get) if opts.start == "peak" else flat
    c0, cost0 = _fit_tiles(bank, tiles, get, n0, c0, opts.channels, refit=c0 is None)
    state = _State(n0.copy(), c0, cost0)
    if best_of_two:
        # the brightness peak is a guess: where the flat normal fits better, start there
        c_flat, cost_flat = _fit_tiles(bank, tiles, get, flat, None, opts.channels)
        use = np.isfinite(cost_flat) & ~(state.cost <= cost_flat)
        state.normals[use] = flat[use]
        state.c[use] = c_flat[use]
        state.cost[use] = cost_flat[use]
    wts = _neighbour_weights(stack, valid) if (beta > 0 or mu > 0) else None
    l1w = bank.energy_weights()
    lev = np.zeros(n_pix, np.int16)
    lev[~np.isfinite(state.cost)] = len(opts.schedule)      # no data: nothing to search
    if prev_cost is not None:
        # a continued search: pixels that the new exemplars fit as well as the old ones at
        # their normals (relative cost change within continue_tolerance) keep them
        same = np.abs(state.cost - prev_cost) <= opts.continue_tolerance * prev_cost
        lev[same] = len(opts.schedule)
    _pattern_search(stack, opts, state, lev, bank, tiles, get, wts, l1w, (alpha, beta, mu),
                    bar)
    # restarts for the pixels the search left badly fitted: a sharp lobe seen off its peak can
    # hold the search in a local minimum, so start again from the half vectors of the pixel's
    # brightest photos (where a sharp lobe's peak must lie) and keep the better end point
    if opts.restarts > 0 and opts.start == "peak":
        _restart(stack, valid, opts, state, bank, tiles, get, wts, l1w, (alpha, beta, mu))
    return state


def _unseen_rise(bank: SliceBank, t: _Tile, normals: NDArray) -> NDArray[np.float32]:
    """(P, K) how much each exemplar's slice rises between the smallest theta_h a pixel saw
    (at its normal) and theta_h = 0, at the pixel's mean theta_d (RGB mean)."""
    ch = np.where(t.w > 0, np.einsum("pqi,pi->pq", t.half, normals), -1.0)
    th_min = np.arccos(np.clip(ch.max(axis=1), -1, 1))
    peak = bank.eval(np.zeros_like(th_min), t.td_mean).mean(-1)
    edge = bank.eval(th_min, t.td_mean).mean(-1)
    return (peak / np.maximum(edge, 1e-30)).astype(F32)


def _prune_unseen_peaks(bank: SliceBank, opts: ReconstructOptions, state: _State,
                        source: tuple[list[slice], Callable[[int], _Tile]]) -> None:
    r"""Drop exemplars whose lobe lies where a pixel never looked, unless its photos need them.

    An exemplar whose slice rises by more than ``unseen_rise`` between the smallest
    :math:`\theta_h` a pixel saw and :math:`\theta_h = 0` (at the pixel's mean
    :math:`\theta_d`) is *eligible*; eligible exemplars are removed one at a time (the one whose
    removal costs least first, the others refitted) while the residual grows by less than
    ``unseen_tolerance`` (:func:`uvbrdf.svbrdf.kernel.prune_at`).  Such a share is pinned
    down only by the tail of its lobe, so the collocated photos hardly see it, but it
    dominates any view that meets the peak: measured on four simulated default captures
    (notebook 04's, seeds 1, 3, 5, 7), a pixel of PVC had taken 24 % of a chrome mirror whose
    peak it never saw (held-out photos 1.65 -> 0.07 on that capture, mean 0.47 -> 0.06), and
    with 9 photos and outside the dictionary the held-out error did not grow.  Normals are
    kept.  Updates ``state`` in place.
    """
    tiles, get = source
    hjkc = bank.hjkc()
    for ti in range(len(tiles)):
        t = get(ti)
        n = np.ascontiguousarray(state.normals[t.flat], F32)
        eligible = _unseen_rise(bank, t, n) > opts.unseen_rise
        c_out = np.empty_like(state.c[t.flat])
        cost = np.empty(n.shape[0], F32)
        prune_at(n, t.half, t.light, t.view, t.theta_d, t.irr, t.obs, t.w, t.energy,
                 np.ascontiguousarray(state.c[t.flat]), hjkc, bank.grid.n_theta_d,
                 opts.channels == "gain", 3, np.ascontiguousarray(eligible),
                 float(opts.unseen_tolerance), c_out, cost)
        state.c[t.flat] = c_out
        state.cost[t.flat] = np.where(t.energy > 0, cost, np.nan)


def _refine(bank: SliceBank, opts: ReconstructOptions, state: _State,
            source: tuple[list[slice], Callable[[int], _Tile]]) -> None:
    """Every pixel's normal refined by Levenberg-Marquardt steps with variable projection
    (:func:`uvbrdf.svbrdf.kernel.refine_at`), after the grid search of Eq. (6) has put it in
    its basin.  Updates ``state`` in place."""
    tiles, get = source
    hjkc = bank.hjkc()
    for ti in range(len(tiles)):
        t = get(ti)
        p = t.obs.shape[0]
        n_out = np.empty((p, 3), F32)
        c_out = np.empty_like(state.c[t.flat])
        cost = np.empty(p, F32)
        refine_at(np.ascontiguousarray(state.normals[t.flat], F32), t.half, t.light, t.view,
                  t.theta_d, t.irr, t.obs, t.w, t.energy, np.ascontiguousarray(state.c[t.flat]),
                  np.ascontiguousarray(state.cost[t.flat]), hjkc, bank.grid.n_theta_d,
                  opts.channels == "gain", 3, int(opts.refine_iterations),
                  float(opts.refine_tolerance), MAX_CANDIDATE_TILT, n_out, c_out, cost,
                  np.empty(p, np.int64))
        state.normals[t.flat] = n_out
        state.c[t.flat] = c_out
        state.cost[t.flat] = np.where(t.energy > 0, cost, np.nan)


def _search_tiles(stack: AlignedStack, valid: NDArray[np.bool_], opts: ReconstructOptions
                  ) -> tuple[list[slice], Callable[[int], _Tile]]:
    """The search's tiles and their data source (shared by the solves of one reconstruction)."""
    tiles = _tiles(stack, 3, opts.tile_elements)
    return tiles, _tile_source(stack, valid, tiles, opts.cache_bytes)


def _polish(stack: AlignedStack, bank: SliceBank, opts: ReconstructOptions, state: _State,
            source: tuple[list[slice], Callable[[int], _Tile]]) -> None:
    r"""The last ``polish_levels`` levels of the schedule again, every candidate with its own
    NNLS fit of the abundances (variable projection, Golub & Pereyra 1973, SIAM J. Numer. Anal.
    10(2)).

    The scale-refit search scores a candidate with the pixel's current BRDF, so a mixture whose
    minor exemplar is a sharp lobe can hold a tilted normal: the sharp share explains the
    brightest photos at the wrong normal and would overshoot at the right one.  With a refit
    per candidate the share can shrink as the normal moves (on notebook 04's default capture a
    yellow plastic pixel had taken 11 % of a sharp copper at a normal 0.8 deg off; the notebook
    compares the capture with and without this step and :func:`_prune_unseen_peaks`).
    Only mixtures are polished (for one exemplar the scale refit
    already is the NNLS fit over the support) that use an exemplar still rising by more than
    ``polish_rise`` beyond the pixel's smallest observed half-angle (:func:`_unseen_rise`;
    measured on four captures: the same normals, held-out and novel-lighting errors to within
    2 %, half the time of polishing every pixel).  Updates ``state`` in place.
    """
    n_lev = len(opts.schedule)
    lev = np.full(state.cost.shape[0], n_lev, np.int16)
    used = state.c.sum(axis=-1) > 0
    mixed = np.count_nonzero(used, axis=1) >= 2
    if opts.polish_rise > 0:
        steep = np.zeros_like(used)
        for ti in range(len(source[0])):
            t = source[1](ti)
            n = np.ascontiguousarray(state.normals[t.flat], F32)
            steep[t.flat] = _unseen_rise(bank, t, n) > opts.polish_rise
        mixed &= (steep & used).any(axis=1)
    lev[np.isfinite(state.cost) & mixed] = max(0, n_lev - opts.polish_levels)
    sub = replace(opts, full_refit_levels=n_lev, hard_factor=0.0)
    _pattern_search(stack, sub, state, lev, bank, source[0], source[1], None,
                    bank.energy_weights(), (0.0, 0.0, 0.0))


def _pattern_search(stack: AlignedStack, opts: ReconstructOptions, state: _State,
                    lev: NDArray[np.int16], bank: SliceBank, tiles: list[slice],
                    get: Callable[[int], _Tile], wts: NDArray | None, l1w: NDArray,
                    weights: tuple[float, float, float], bar: Any = None) -> None:
    """The pixel-wise schedule of :func:`_solve` for the pixels with ``lev < len(schedule)``
    (updates ``state`` in place)."""
    h, w = stack.shape
    n_pix = h * w
    alpha, beta, mu = weights
    sched = list(opts.schedule)
    n_lev = len(sched)
    t_theta = np.array([lv.t_theta for lv in sched])
    t_phi = np.array([lv.t_phi for lv in sched])
    max_cand = 1 + max(lv.n_theta * lv.n_phi for lv in sched)
    shapes = [(lv.n_theta, lv.n_phi) for lv in sched]
    shape_id = np.array([shapes.index(sh) for sh in shapes])     # levels with the same grid
    bank_hjkc = bank.hjkc()
    l1w = np.ascontiguousarray(l1w, dtype=np.float64)
    _set_threads(opts)
    rep = np.zeros(n_pix, np.int16)
    # the pixels' slices, kept between steps while their abundances do not change (when they
    # fit in a quarter of the geometry cache's budget)
    nh = bank_hjkc.shape[0]
    cache_tabs = n_pix * nh * 24 <= opts.cache_bytes / 4
    tabs = np.empty((n_pix if cache_tabs else 0, nh, 3))
    tab_ok = np.zeros(n_pix if cache_tabs else 0, bool)
    it = 0
    while it < opts.max_iter and np.any(lev < n_lev):
        nbar = cbar = None
        if wts is not None:
            nb = _neighbour_mean(state.normals.reshape(h, w, 3), wts).reshape(n_pix, 3)
            nbar = nb / np.maximum(np.linalg.norm(nb, axis=-1, keepdims=True), 1e-12)
            cbar = _neighbour_mean(state.c.reshape(h, w, -1, 3), wts).reshape(state.c.shape)
        active0 = lev < n_lev
        moved = np.zeros(n_pix, bool)
        median_cost = float("nan")           # only the hard-pixel test of full_refit_levels
        if opts.full_refit_levels > 0:
            finite = np.isfinite(state.cost)
            if finite.any():
                median_cost = float(np.median(state.cost[finite]))

        k = bank.n_exemplars
        zeros_n = np.zeros((0, 3), F32)
        for ti, rows in enumerate(tiles):
            r0 = (rows.start or 0) * w
            r1 = min(h, rows.stop) * w
            loc = np.flatnonzero(active0[r0:r1])
            if loc.size == 0:
                continue
            t = get(ti)
            gi = r0 + loc
            lv_p = lev[gi]
            # candidates of Eq. (6) at every pixel's own level (grouped by grid size)
            n_cur = state.normals[gi]
            cand = np.empty((gi.size, max_cand, 3), F32)
            cand[:] = n_cur[:, None, :]                          # padding: the current normal
            sids = np.unique(shape_id[lv_p])
            for sid in sids:
                sel = None if sids.size == 1 else np.flatnonzero(shape_id[lv_p] == sid)
                lv0 = sched[int(np.flatnonzero(shape_id == sid)[0])]
                ls = lv_p if sel is None else lv_p[sel]
                out_c = cand if sel is None else np.empty((sel.size, max_cand, 3), F32)
                candidates_at(n_cur if sel is None else n_cur[sel], t_theta[ls], t_phi[ls],
                              lv0.n_theta, lv0.n_phi, MAX_CANDIDATE_TILT, out_c)
                if sel is not None:
                    m = 1 + lv0.n_theta * lv0.n_phi
                    cand[sel, :m] = out_c[:, :m]
            hard = (lv_p < opts.full_refit_levels) & np.isfinite(median_cost) & \
                (state.cost[gi] > opts.hard_factor * median_cost)
            outs = (np.empty((gi.size, 3), F32), np.empty((gi.size, k, 3), F32),
                    np.empty(gi.size, F32), np.empty(gi.size, np.bool_))
            search_step(loc, cand, t.half, t.light, t.view, t.theta_d, t.td_mean, t.irr, t.obs,
                        t.w, t.energy, np.ascontiguousarray(state.c[gi]), state.cost[gi],
                        bank_hjkc,
                        bank.grid.n_theta_d, hard, tabs[r0:r1], tab_ok[r0:r1],
                        float(alpha), float(beta),
                        zeros_n if nbar is None else np.ascontiguousarray(nbar[gi], F32),
                        float(mu), np.ascontiguousarray(state.c[gi] if cbar is None
                                                        else cbar[gi], F32),
                        cbar is not None, float(opts.l1), l1w, opts.channels == "gain",
                        int(opts.gain_alternations), opts.refit == "scale", *outs)
            state.normals[gi] = outs[0]
            state.c[gi] = outs[1]
            state.cost[gi] = np.where(t.energy[loc] > 0, outs[2], np.nan)
            moved[gi] = outs[3]

        # the pixel-wise schedule: a pixel that moved stays at its level (a bounded number of
        # times), one that did not descends to the next, finer level
        stay = active0 & moved & (rep + 1 < opts.level_repeats)
        down = active0 & ~stay
        rep[stay] += 1
        rep[down] = 0
        lev[down] += 1
        it += 1
        finite = np.isfinite(state.cost)
        state.history.append({
            "iteration": it, "active": float(active0.mean()), "moved": float(moved.mean()),
            "mean_level": float(np.minimum(lev, n_lev - 1).mean()),
            "mean_cost": float(state.cost[finite].mean()) if finite.any() else float("nan")})
        if bar is not None:
            bar.update(int(down.sum()))


def _restart(stack: AlignedStack, valid: NDArray[np.bool_], opts: ReconstructOptions,
             state: _State, bank: SliceBank, tiles: list[slice], get: Callable[[int], _Tile],
             wts: NDArray | None, l1w: NDArray, weights: tuple[float, float, float]) -> None:
    h, w = stack.shape
    n_lev = len(opts.schedule)
    finite = np.isfinite(state.cost)
    if not finite.any():
        return
    med = float(np.median(state.cost[finite]))
    hard = np.flatnonzero(finite & (state.cost > opts.restart_factor * med))
    if hard.size == 0:
        return
    alpha = weights[0]

    def total(n: NDArray, c: NDArray) -> NDArray:
        return c + alpha * np.arccos(np.clip(n[:, 2], -1, 1))

    best_n = state.normals[hard].copy()
    best_c = state.c[hard].copy()
    best_cost = state.cost[hard].copy()
    won = np.zeros(hard.size, bool)
    t = _pixel_data(stack, valid, hard)
    # the restart is the exploration: no variable projection inside it (measured: as accurate
    # and a third faster).  The tries stop ``restart_finish_levels`` before the end of the
    # schedule; only a try that beats the pixel's end point there walks the finest levels
    # (distinct basins differ by far more than those levels gain)
    start = min(opts.restart_level, n_lev - 1)
    # with few photos (or priors) every try walks all levels: there the coarse levels' cost
    # does not rank the tries (measured on three 9-photo captures: held-out 0.086 -> 0.19 on
    # one, through the first search's exemplar reselection)
    few = stack.n_photos <= opts.loo_max or any(wt > 0 for wt in weights)
    finish = 0 if few else max(opts.restart_finish_levels, 0)
    stop = max(start + 1, n_lev - finish)
    sub = replace(opts, max_iter=min(opts.max_iter, 24), full_refit_levels=0,
                  schedule=opts.schedule[:stop])
    for n_try in _bright_half_vectors(t, opts.restarts):                # (R, P_hard, 3)
        state.normals[hard] = n_try
        state.c[hard], state.cost[hard] = _fit_tile(bank, t, n_try, None, opts.channels)
        lev = np.full(h * w, stop, np.int16)
        lev[hard] = start
        _pattern_search(stack, sub, state, lev, bank, tiles, get, wts, l1w, weights)
        better = total(state.normals[hard], state.cost[hard]) < total(best_n, best_cost)
        best_n[better] = state.normals[hard][better]
        best_c[better] = state.c[hard][better]
        best_cost[better] = state.cost[hard][better]
        won |= better
    state.normals[hard] = best_n
    state.c[hard] = best_c
    state.cost[hard] = best_cost
    if stop < n_lev and won.any():
        lev = np.full(h * w, n_lev, np.int16)
        lev[hard[won]] = stop
        _pattern_search(stack, replace(opts, full_refit_levels=0), state, lev, bank, tiles, get,
                        wts, l1w, weights)
    state.history.append({"iteration": len(state.history) + 1, "restarted": float(hard.size),
                          "mean_cost": float(np.nanmean(state.cost))})


def _pixel_data(stack: AlignedStack, valid: NDArray[np.bool_], pix: NDArray[np.int64]) -> _Tile:
    """Per-pixel data (like a tile) at scattered flat pixel indices."""
    rr, cc = np.divmod(pix, stack.shape[1])
    return _tile_data(pixel_sample(stack, rr, cc), slice(None), valid[:, rr, cc][:, None])


def _bright_half_vectors(t: _Tile, n: int) -> NDArray[np.float32]:
    """Half vectors of each pixel's ``n`` brightest photos (radiance per unit irradiance)."""
    y = np.where(t.w > 0, t.obs.sum(-1) / np.maximum(t.irr.sum(-1), 1e-30), -np.inf)
    order = np.argsort(-y, axis=1)[:, :n]
    hv = np.take_along_axis(t.half, order[..., None], axis=1)                  # P, n, 3
    return np.ascontiguousarray(np.moveaxis(hv, 1, 0))


def _predict(stack: AlignedStack, bank: SliceBank, normals: NDArray, c: NDArray,
             tiles: list[slice]) -> NDArray[np.float32]:
    """Predicted intensities (Q, H, W, 3) with the slice model (near-collocated photos)."""
    h, w = stack.shape
    out = np.zeros((stack.n_photos, h * w, 3), F32)
    valid = np.ones((stack.n_photos, h, w), bool)
    for rows in tiles:
        t = _tile_data(stack, rows, valid)
        b = _design(normals[t.flat], bank, t.half, t.light, t.view, t.theta_d, t.irr)
        out[:, t.flat] = np.moveaxis(np.einsum("pqkc,pkc->pqc", b, c[t.flat]), 0, 1)
    return out.reshape(stack.n_photos, h, w, 3)


def _in_sample_error(source: tuple[list[slice], Callable[[int], _Tile]], cost: NDArray
                     ) -> float:
    r"""In-sample relative RMSE :math:`\sqrt{\sum_p r_p / \sum_p E_p}` from the per-pixel
    relative costs :math:`r_p / E_p` (the same number as :func:`relative_rmse` of the fit)."""
    energy = np.zeros(cost.shape[0])
    for ti in range(len(source[0])):
        t = source[1](ti)
        energy[t.flat] = t.energy
    ok = np.isfinite(cost) & (energy > 0)
    den = float(energy[ok].sum())
    return float(np.sqrt(np.sum(cost[ok] * energy[ok]) / den)) if den > 0 else float("nan")


def _folds(q: int, opts: ReconstructOptions) -> list[NDArray[np.int64]]:
    if q <= opts.loo_max:
        return [np.array([i]) for i in range(q)]
    nf = max(2, min(opts.cv_folds, q))
    return [np.arange(f, q, nf) for f in range(nf)]


def _sub_bank(bank: SliceBank, k: int) -> SliceBank:
    return SliceBank(np.ascontiguousarray(bank.values[:k]), bank.grid)


def _cross_validate(stack: AlignedStack, bank: SliceBank, valid: NDArray[np.bool_],
                    opts: ReconstructOptions, bar: Any = None) -> dict[str, Any]:
    """Leave-one-photo-out (or k-fold over photos) CV of the model size and prior strength.

    Every candidate model (number of exemplars K' <= K, the best-scored ones, and strength s) is
    fitted on the training photos of a strided sub-image spanning the sample and scored on the
    held-out photos.
    """
    h, w = stack.shape
    # a strided sub-image (about cv_crop x cv_crop pixels) spanning the whole sample, so that
    # every material takes part in the choice (a central crop may hold only one)
    sr, sc = max(1, h // opts.cv_crop), max(1, w // opts.cv_crop)
    r0, c0 = (h - sr * min(opts.cv_crop, h)) // 2 + sr // 2, (w - sc * min(opts.cv_crop, w)) // 2 \
        + sc // 2
    rows = slice(r0, r0 + sr * min(opts.cv_crop, h), sr)
    cols = slice(c0, c0 + sc * min(opts.cv_crop, w), sc)
    crop = crop_stack(stack, rows, cols)
    vcrop = valid[:, rows, cols]
    cs = crop.shape
    cand = opts.cv_models if stack.n_photos <= opts.loo_max else opts.cv_models_many
    models = [(min(int(k), bank.n_exemplars), float(s)) for k, s in cand]
    models = list(dict.fromkeys(models))
    if stack.n_photos < 3:
        k, s = min(models, key=lambda m: (m[0], -m[1]))
        return {"chosen": [k, s], "models": [list(m) for m in models], "heldout_error": [],
                "train_error": [], "folds": 0,
                "note": "fewer than 3 photos: no cross-validation, the simplest model is used"}
    folds = _folds(stack.n_photos, opts)
    held = np.zeros((len(models), len(folds)))
    train = np.zeros_like(held)
    cv_opts = replace(opts, max_iter=min(opts.max_iter, opts.cv_max_iter))
    for f, test in enumerate(folds):
        tr = np.setdiff1d(np.arange(stack.n_photos), test)
        sub = photo_subset(crop, tr)
        vsub = vcrop[tr]
        test_stack = photo_subset(crop, test)
        c_init: dict[int, NDArray[np.float32]] = {}
        for i, (k, s) in enumerate(models):
            b = _sub_bank(bank, k)
            if k not in c_init:
                c_init[k] = _initial_abundances(sub, b, vsub, [slice(None)],
                                                channels=opts.channels)
            st = _solve(sub, b, vsub, cv_opts, s, c0=c_init[k])
            pt = _predict(test_stack, b, st.normals, st.c, [slice(None)])
            held[i, f] = relative_rmse(pt, test_stack.intensities, vcrop[test])
            pr = _predict(sub, b, st.normals, st.c, [slice(None)])
            train[i, f] = relative_rmse(pr, sub.intensities, vsub)
            if bar is not None:
                bar.update(1)
    mh = np.nanmean(held, axis=1)
    se = np.nanstd(held, axis=1) / np.sqrt(max(len(folds), 1))
    best = int(np.nanargmin(mh)) if np.isfinite(mh).any() else 0
    # one-standard-error rule (Hastie, Tibshirani & Friedman, "The Elements of Statistical
    # Learning", 7.10): the simplest model (fewest exemplars, then strongest prior) whose CV
    # error is within one standard error of the best; the CV error of a few folds is noisy
    ok = np.flatnonzero(mh <= mh[best] + se[best])
    simplest = min(ok.tolist(), key=lambda i: (models[i][0], -models[i][1]))
    return {"chosen": list(models[simplest]), "best": list(models[best]),
            "models": [list(m) for m in models], "heldout_error": mh.tolist(),
            "heldout_se": se.tolist(), "train_error": np.nanmean(train, axis=1).tolist(),
            "folds": len(folds), "crop": [int(r0), int(c0), int(cs[0]), int(cs[1])],
            "stride": [int(sr), int(sc)]}


def _coverage_and_uncertainty(stack: AlignedStack, bank: SliceBank, state: _State,
                              opts: ReconstructOptions,
                              source: tuple[list[slice], Callable[[int], _Tile]]
                              ) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    h, w = stack.shape
    edges = np.radians(np.asarray(opts.coverage_bins_deg, dtype=np.float64))
    cov = np.zeros((h * w, len(edges) - 1), np.uint16)
    resid = np.full(h * w, np.nan, F32)
    sig = np.full(h * w, np.nan, F32)
    delta = np.radians(0.5)
    for ti in range(len(source[0])):
        t = source[1](ti)
        sl = t.flat
        n = state.normals[sl]
        cos_h = np.einsum("px,pqx->pq", n, t.half)
        th = np.arccos(np.clip(cos_h, -1, 1))
        for b in range(len(edges) - 1):
            inb = (th >= edges[b]) & (th < edges[b + 1]) & (t.w > 0)
            cov[sl, b] = inb.sum(axis=1)
        has = t.energy > 0
        # in-sample relative residual and a Laplace estimate of the normal's std
        t1 = np.cross(n, np.where(np.abs(n[:, :1]) < 0.9, [[1, 0, 0]], [[0, 1, 0]]))
        t1 /= np.linalg.norm(t1, axis=-1, keepdims=True)
        t2 = np.cross(n, t1)
        cand = np.stack([n, n + delta * t1, n - delta * t1, n + delta * t2, n - delta * t2], 1)
        cand = (cand / np.linalg.norm(cand, axis=-1, keepdims=True)).astype(F32)
        cost32 = np.empty(cand.shape[:2], F32)
        score_at(cand, t.half, t.light, t.view, t.td_mean, t.irr, t.obs, t.w,
                 np.ascontiguousarray(state.c[sl]), bank.hjkc(), bank.grid.n_theta_d,
                 False, cost32)
        cost = cost32.astype(np.float64)
        e = np.where(has, t.energy, 1.0)
        resid[sl] = np.where(has, np.sqrt(np.maximum(cost[:, 0], 0) / e), np.nan)
        curv = (cost[:, 1] + cost[:, 2] + cost[:, 3] + cost[:, 4] - 4 * cost[:, 0]) / (
            2 * delta**2)
        nobs = 3 * t.w.sum(axis=1)
        dof = np.maximum(nobs - 3 * bank.n_exemplars - 2, np.maximum(nobs / 4, 1))
        s2 = np.maximum(cost[:, 0], 0) / dof
        with np.errstate(divide="ignore", invalid="ignore"):
            sd = np.sqrt(s2 / curv)
        sd = np.where(curv > 0, np.minimum(sd, np.pi / 2), np.pi / 2)
        sig[sl] = np.where(has, sd, np.nan)
    return cov.reshape(h, w, -1), edges, resid.reshape(h, w), sig.reshape(h, w)


def _as_library(library: Any) -> tuple[list[str], NDArray[np.float32], Any]:
    for attr in ("names", "table", "grid"):
        if not hasattr(library, attr):
            raise UvbrdfError("reconstruct: library must have names, table (M, grid.size, 3) and "
                              "grid (see uvbrdf.library.core.load_library), got "
                              f"{type(library).__name__}")
    table = np.asarray(library.table)
    names = list(library.names)
    if table.ndim != 3 or table.shape[0] != len(names) or table.shape[1] != library.grid.size:
        raise UvbrdfError(f"reconstruct: library table {table.shape} does not match its "
                          f"{len(names)} names and grid {library.grid.shape}")
    if table.shape[0] == 0:
        raise UvbrdfError("reconstruct: the library is empty; load a library with materials")
    return names, table, library.grid


def _check_stack(stack: AlignedStack, opts: ReconstructOptions) -> NDArray[np.bool_]:
    if not isinstance(stack, AlignedStack):
        raise UvbrdfError(f"reconstruct: expected an AlignedStack, got {type(stack).__name__}")
    stack.validate("reconstruct: stack")
    h, w = stack.shape
    if h == 0 or w == 0:
        raise UvbrdfError(f"reconstruct: the stack has no pixels ({h} x {w})")
    finite = np.all(np.isfinite(stack.intensities), axis=-1)
    valid = stack.valid & finite
    if opts.saturation is not None:
        valid &= ~np.any(stack.intensities >= opts.saturation, axis=-1)
    if not valid.any():
        raise UvbrdfError("reconstruct: every pixel of every photo is masked (valid is all False "
                          "or the intensities are NaN); check the alignment's validity mask")
    if not np.any(np.where(valid[..., None], stack.intensities, 0) > 0):
        raise UvbrdfError("reconstruct: no valid pixel has any signal (all intensities are 0); "
                          "check exposure and the flash")
    return valid


def reconstruct(
    stack: AlignedStack,
    library: Any,
    options: ReconstructOptions | None = None,
    progress: bool = False,
    **overrides: Any,
) -> Reconstruction:
    r"""Estimate per-pixel normals and SV-BRDFs from an aligned stack (Sec. 4, Eqs. 4-7).

    Parameters
    ----------
    stack : AlignedStack
        Linear intensities, validity mask and the capture geometry.
    library : Library-like
        The dictionary D: ``names``, ``table`` (M, grid.size, 3), ``grid``
        (:func:`uvbrdf.library.core.load_library`).  Leave the true materials out to test what the
        method is for: materials outside its dictionary.
    options : ReconstructOptions, optional
        Defaults are the paper's (K = 10, T_theta 5 -> 0.15 deg, T_phi 50 -> 1.5 deg, the last
        level left to the Levenberg-Marquardt refinement) plus the priors with cross-validated
        strength.
    progress : bool
        tqdm progress bar.
    **overrides
        Any :class:`ReconstructOptions` field, e.g. ``k=5, regularization=0``.

    Returns
    -------
    Reconstruction

    Examples
    --------
    >>> # result = reconstruct(stack, load_library("synthetic"), k=10)
    >>> # result.render(camera_position=[0, 0, 0.3], light_position=[0.05, 0, 0.3])
    """
    opts = replace(options) if options is not None else ReconstructOptions()
    for key, val in overrides.items():
        if not hasattr(opts, key):
            raise UvbrdfError(f"reconstruct: unknown option {key!r}")
        setattr(opts, key, val)
    opts.check()
    _set_threads(opts)
    t0 = time.perf_counter()
    valid = _check_stack(stack, opts)
    names, table, grid = _as_library(library)
    h, w = stack.shape
    td_max = capture_theta_d_max(stack)
    rng = np.random.default_rng(opts.seed)

    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=1, desc="reconstruct", unit="step")

    # 1. exemplars (flat normals, whole dictionary, dense random sample of pixels)
    full_bank = slice_bank(table, grid, td_max)
    has_px = np.flatnonzero(valid.reshape(stack.n_photos, -1).any(axis=0))
    npx = min(opts.exemplar_pixels, has_px.size)
    pick = np.sort(rng.choice(has_px, size=npx, replace=False))
    ts = _pixel_data(stack, valid, pick)
    sel_h, sel_l, sel_v, sel_td, sel_irr = ts.half, ts.light, ts.view, ts.theta_d, ts.irr
    sel_obs, sel_w = ts.obs, ts.w
    # the paper selects with flat normals.  With start="peak" each sampled pixel uses whichever
    # of the flat and the brightness-peak normal the union of the two selections fits better:
    # flat normals misplace the lobes of tilted pixels, a poor peak guess those of flat ones
    flat_pick = np.tile(np.array([0, 0, 1], F32), (npx, 1))
    if opts.start == "peak":
        peak_pick = peak_normals(ts.half, ts.irr, ts.obs, ts.w)
        pool: list[int] = []
        designs = []
        for nn in (flat_pick, peak_pick):
            d = _design(nn, full_bank, sel_h, sel_l, sel_v, sel_td, sel_irr)
            s_ = select_exemplars(d, sel_obs, sel_w, k=opts.k, method=opts.exemplar_method,
                                  lam=opts.exemplar_lam, names=names)
            pool += [int(i) for i in s_.indices if int(i) not in pool]
            designs.append(d)
        res_ = []
        for d in designs:
            dp = np.ascontiguousarray(d[:, :, pool])
            cp = fit_abundances(dp, sel_obs, sel_w, channels="gain")
            pred = np.einsum("pqkc,pkc->pqc", dp, cp)
            res_.append(np.sum(sel_w[..., None] * (sel_obs - pred) ** 2, axis=(1, 2)))
        use_peak = res_[1] < res_[0]
        dsel = np.where(use_peak[:, None, None, None], designs[1], designs[0])
        del designs
    else:
        dsel = _design(flat_pick, full_bank, sel_h, sel_l, sel_v, sel_td, sel_irr)
    sel = select_exemplars(dsel, sel_obs, sel_w, k=opts.k, method=opts.exemplar_method,
                           lam=opts.exemplar_lam, names=names)
    del dsel
    n_start = None
    idx = sel.indices
    bank = slice_bank(np.ascontiguousarray(table[idx], dtype=F32), grid, td_max)
    first_selection = [names[i] for i in idx]
    source = _search_tiles(stack, valid, opts)
    rounds = opts.reselect_rounds if opts.reselect else 0
    first: tuple[_State, NDArray[np.int64]] | None = None
    for _ in range(rounds):
        # starting normals can still misplace the lobes of tilted pixels (sharp speculars are
        # then explained by the wrong atoms): estimate the normals, then select again with
        # them, until the exemplar set no longer changes
        if bar is not None:
            bar.total += h * w * len(opts.schedule)
            bar.set_description("reconstruct (exemplars: first search)")
        qs = _solve(stack, bank, valid, opts, 0.0, bar=bar, source=source)
        first = (qs, idx.copy())
        n_start = qs.normals
        dsel = _design(qs.normals[pick], full_bank, sel_h, sel_l, sel_v, sel_td, sel_irr)
        sel = select_exemplars(dsel, sel_obs, sel_w, k=opts.k, method=opts.exemplar_method,
                               lam=opts.exemplar_lam, names=names)
        del dsel
        same = set(sel.indices.tolist()) == set(idx.tolist())
        idx = sel.indices
        bank = slice_bank(np.ascontiguousarray(table[idx], dtype=F32), grid, td_max)
        if same:
            break
    del full_bank
    ex_table = np.ascontiguousarray(table[idx], dtype=F32)
    t_ex = time.perf_counter()

    # 2-3. strength (cross-validation) and the full solve
    cv: dict[str, Any] | None = None
    if isinstance(opts.regularization, str):
        if bar is not None:
            many = stack.n_photos > opts.loo_max
            bar.total += len(opts.cv_models_many if many else opts.cv_models) * \
                len(_folds(stack.n_photos, opts))
            bar.set_description("reconstruct (cross-validation)")
        cv = _cross_validate(stack, bank, valid, opts, bar)
        k_cv, strength = int(cv["chosen"][0]), float(cv["chosen"][1])
        if k_cv < bank.n_exemplars:      # fewer free parameters when the photos are few
            idx = idx[:k_cv]
            bank = _sub_bank(bank, k_cv)
            ex_table = np.ascontiguousarray(ex_table[:k_cv])
    else:
        strength = float(opts.regularization)
    t_cv = time.perf_counter()
    if first is not None and strength == 0 and sorted(first[1].tolist()) == sorted(idx.tolist()):
        # the first search already used these exemplars without priors: it is the solution
        qs, used = first
        order = [int(np.flatnonzero(used == i)[0]) for i in idx]
        state = _State(qs.normals, np.ascontiguousarray(qs.c[:, order]), qs.cost, qs.history)
    else:
        if bar is not None:
            bar.total += h * w * len(opts.schedule)
            bar.set_description("reconstruct (normal search)")
        final = opts
        if first is not None and opts.continue_level > 0 and strength == 0:
            # continue from the first search's normals at a finer level (its coarse levels
            # are done); its hard pixels already had their restarts.  With priors the search
            # walks the whole schedule again, so that they can pull the first search's
            # (unregularised) normals back
            final = replace(opts, schedule=opts.schedule[opts.continue_level:], restarts=0)
        keep = None
        if final is not opts and opts.continue_tolerance > 0:
            keep = first[0].cost
        state = _solve(stack, bank, valid, final, strength, bar=bar,
                       n0=n_start if first is not None else None, source=source,
                       prev_cost=keep)
    if opts.polish_levels > 0 and strength == 0:
        _polish(stack, bank, opts, state, source)
    if opts.refine_iterations > 0 and strength == 0:
        _refine(bank, opts, state, source)
    if opts.unseen_rise > 0:
        _prune_unseen_peaks(bank, opts, state, source)
    t_solve = time.perf_counter()

    # 4. flash scale / white balance
    calibrated = is_calibrated(stack, opts.calibrated)
    scale = np.ones(3)
    c = state.c
    if not calibrated:
        tot = c.sum(axis=1)  # (P, 3)
        good = np.isfinite(state.cost) & (tot.sum(axis=1) > 0)
        if good.any():
            scale = np.median(tot[good], axis=0).astype(np.float64)
            scale = np.where(scale > 0, scale, 1.0)
        c = (c / scale[None, None, :]).astype(F32)

    # 5. confidence maps
    cov, edges, resid, sig = _coverage_and_uncertainty(stack, bank, state, opts, source)
    in_sample = _in_sample_error(source, state.cost)
    # the same fit over every pixel with data, clipped and dark ones included (valid-only
    # errors flatter a capture whose highlights are clipped)
    seen = np.all(np.isfinite(stack.intensities), axis=-1)
    in_sample_all = relative_rmse(_predict(stack, bank, state.normals, state.c, source[0]),
                                  stack.intensities, seen)
    t_end = time.perf_counter()
    if bar is not None:
        bar.update(bar.total - bar.n)
        bar.close()
    meta = {
        "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(opts).items()
                    if k != "schedule"},
        "schedule_deg": [[float(np.degrees(lv.t_theta)), float(np.degrees(lv.t_phi)),
                          lv.n_theta, lv.n_phi] for lv in opts.schedule],
        "strength": strength,
        "cv": cv,
        "exemplar_scores": {names[i]: float(sel.scores[i]) for i in np.argsort(-sel.scores)[:20]},
        "exemplar_method": sel.method,
        "first_selection": first_selection,
        "calibrated": calibrated,
        "flash_scale": scale.tolist(),
        "in_sample_error": in_sample,
        "in_sample_error_all": in_sample_all,
        "in_sample_pixels": "in_sample_error: valid pixels only; in_sample_error_all: every "
                            "pixel with data (clipped and dark ones included)",
        "history": state.history,
        "theta_d_max_deg": float(np.degrees(td_max)),
        "timing_s": {"exemplars": t_ex - t0, "cv": t_cv - t_ex, "search": t_solve - t_cv,
                     "maps": t_end - t_solve, "total": t_end - t0},
        "n_photos": stack.n_photos,
        "stack_meta": stack.meta,
    }
    return Reconstruction(
        normals=state.normals.reshape(h, w, 3),
        abundances=c.reshape(h, w, -1, 3),
        exemplar_names=[names[i] for i in idx],
        exemplar_table=ex_table,
        grid=grid,
        residual=resid,
        coverage=cov,
        coverage_edges=edges,
        normal_uncertainty=sig,
        world_points=stack.world_points,
        pixel_size=stack.pixel_size,
        camera_positions=stack.camera_positions,
        light_positions=stack.light_positions,
        light_intensities=stack.light_intensities * scale[None, :],
        light_axes=stack.light_axes,
        falloff_exponent=stack.falloff_exponent,
        valid_count=valid.sum(axis=0).astype(np.int16),
        meta=meta,
    )


def heldout_photo_error(
    stack: AlignedStack,
    library: Any,
    heldout: Sequence[int] | NDArray[np.int64],
    options: ReconstructOptions | None = None,
    **overrides: Any,
) -> dict[str, Any]:
    """Reconstruct without the ``heldout`` photos, then re-render them (full 3-D tables).

    Returns ``{"train_error", "heldout_error", "result"}``: relative RMSEs (valid pixels) of the
    in-sample fit and of the held-out photos, and the reconstruction.
    """
    held = np.asarray(heldout, dtype=np.int64)
    train = np.setdiff1d(np.arange(stack.n_photos), held)
    if held.size == 0 or train.size == 0:
        raise UvbrdfError("heldout_photo_error: need at least one held-out and one training photo")
    res = reconstruct(photo_subset(stack, train), library, options, **overrides)
    preds = np.stack([res.render(stack.camera_positions[q], stack.light_positions[q],
                                 stack.light_intensities[q] * np.asarray(res.meta["flash_scale"]),
                                 stack.light_axes[q], stack.falloff_exponent) for q in held])
    err = relative_rmse(preds, stack.intensities[held], stack.valid[held])
    return {"train_error": float(res.meta["in_sample_error"]), "heldout_error": err,
            "result": res}


# ------------------------------------------------------------------------------------------------
# evaluation helpers (robustness studies and ground-truth comparisons; notebook 04)
# ------------------------------------------------------------------------------------------------
def degrade_srgb8(stack: AlignedStack, gain: float = 1.0, clip: float = 254.0 / 255.0
                  ) -> AlignedStack:
    """The stack as an 8-bit sRGB camera would deliver it: ``gain`` times the linear values,
    sRGB-encoded, quantised to 8 bits and clipped, decoded back to linear (divided by ``gain``);
    clipped values are masked.

    Examples
    --------
    >>> # degrade_srgb8(stack, gain=2.0): over-exposed by one stop, highlights clipped
    """
    from uvbrdf.capture.capture_io import linear_to_srgb, srgb_to_linear

    x = np.nan_to_num(stack.intensities) * np.float32(gain)
    code = np.round(linear_to_srgb(x) * 255.0) / 255.0
    sat = np.any(code >= clip, axis=-1) | np.any(x >= 1.0, axis=-1)
    lin = srgb_to_linear(code) / np.float32(gain)
    meta = dict(stack.meta)
    meta["degraded"] = {"srgb8": True, "gain": float(gain), "clipped_fraction": float(sat.mean())}
    return AlignedStack(lin, stack.valid & ~sat, stack.world_points, stack.camera_positions,
                        stack.light_positions, stack.light_intensities, stack.pixel_size,
                        stack.light_axes, stack.falloff_exponent, meta)


def misregister(stack: AlignedStack, max_shift_px: float, seed: int = 0) -> AlignedStack:
    """Shift every photo by a random sub-pixel translation of up to ``max_shift_px`` (bilinear
    resampling, edge pixels masked): the residual misregistration of an imperfect alignment."""
    from scipy.ndimage import shift as nd_shift

    rng = np.random.default_rng(seed)
    out = np.empty_like(stack.intensities)
    valid = stack.valid.copy()
    m = int(np.ceil(max_shift_px))
    for q in range(stack.n_photos):
        ang = rng.uniform(0, 2 * np.pi)
        r = max_shift_px * np.sqrt(rng.uniform(0, 1))
        d = (r * np.sin(ang), r * np.cos(ang))
        for c in range(3):
            out[q, ..., c] = nd_shift(np.nan_to_num(stack.intensities[q, ..., c]), d, order=1,
                                      mode="nearest")
        if m:
            valid[q, :m] = valid[q, -m:] = False
            valid[q, :, :m] = valid[q, :, -m:] = False
    meta = dict(stack.meta)
    meta["degraded"] = {"misregistration_px": float(max_shift_px), "seed": seed}
    return AlignedStack(out, valid, stack.world_points, stack.camera_positions,
                        stack.light_positions, stack.light_intensities, stack.pixel_size,
                        stack.light_axes, stack.falloff_exponent, meta)


def brdf_relative_error(result: Reconstruction, table: NDArray, abundances: NDArray,
                        pixels: Sequence[tuple[int, int]]) -> NDArray[np.float64]:
    r"""Relative BRDF error :math:`\lVert\hat\rho_p-\rho_p\rVert/\lVert\rho_p\rVert` over the cells
    measured in both, for some pixels.

    ``table`` (M, G, 3) holds the true materials on the result's grid and ``abundances``
    (H, W, M) their true per-pixel weights (a simulator's ground truth).
    """
    t = np.asarray(table, np.float64)
    out = []
    for r, c in pixels:
        est = result.brdf_at(int(r), int(c)).values
        true = np.einsum("mgc,m->gc", np.maximum(t, 0), np.asarray(abundances[r, c], float))
        ok = np.all(est >= 0, axis=-1) & np.all(t >= 0, axis=(0, 2))
        den = np.linalg.norm(true[ok])
        out.append(np.linalg.norm(est[ok] - true[ok]) / den if den > 0 else np.nan)
    return np.asarray(out)
