r"""Per-capture refinements of what real few-photo captures get wrong, each kept only where
leave-one-photo-out says the photos support it.

A hand-held phone capture is not the simulator's ideal: the flash sits 5-15 mm from the lens
(datasets record camera = light), camera positions estimated from markers are off by millimetres
to centimetres, the exposure drifts from photo to photo, and the flash's cone is not isotropic.
Each is a few parameters shared by all pixels, estimated photometrically against the photos a fit
sees -- the calibration that MaterialGAN (Guo et al. 2020, Sec. 5, which refines the light's
position and power with the maps) and Gao et al. 2019 leave to the optimiser, here by exact
sub-problems (variable projection: the reference fit's albedo and lobe strengths are re-solved
for every candidate):

* ``"falloff"`` -- an extra :math:`\cos^k` of the angle off the flash's axis (flash cone and lens
  vignetting), one k per capture from a grid;
* ``"flash_offset"`` -- the flash's offset from the lens in the camera frame (2-D, shared by
  all photos), by a coarse-to-fine grid search within 2 cm;
* ``"exposure"`` -- a gain per photo (geometric mean 1), by alternating least squares;
* ``"pose"`` -- a small translation per photo of the phone (camera and flash together), mean
  zero, by coordinate search within 3 cm.  A held-out photo keeps its recorded position (and
  gain 1: the held-out metric fits one scale); the shared falloff and flash offset apply to it.

:func:`choose_refinements` adds them in this order (every fold on top of the ones it
estimated itself without its held-out photo), each only when the re-rendered held-out
photos improve significantly (:func:`uvbrdf.svbrdf.selection.significant_gain`, family-wise
over the candidates by Holm's step-down levels, Holm 1979, in the order of testing) at the
reference level (one lobe per segment, its peak no brighter than the photos it sees show:
:func:`observed_peak`) -- or, for a flaw every capture of the kind has (the flash offset of
a phone), when the gain exceeds one standard error (the one-standard-error rule).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.svbrdf.few_photo_data import (
    PhotoData,
    censored_target,
    photo_subset_data,
    with_geometry,
)
from uvbrdf.svbrdf.selection import paired_gain, significant_gain

__all__ = ["REFINEMENTS", "Refinement", "camera_frames", "refined", "observed_peak",
           "estimate_falloff",
           "estimate_flash_offset", "estimate_gains", "estimate_pose", "choose_refinements"]

REFINEMENTS = ("falloff", "flash_offset", "exposure", "pose")

#: A reference fit: data -> predicted intensities (Q, P, 3) of that data's photos, and a
#: function predicting other data with the same maps.
RefFit = Callable[[PhotoData], Callable[[PhotoData], NDArray[np.float64]]]


@dataclass
class Refinement:
    """Estimated per-capture corrections (module text); defaults change nothing."""

    k_extra: float = 0.0
    flash_offset: NDArray[np.float64] = field(default_factory=lambda: np.zeros(2))
    gains: NDArray[np.float64] | None = None
    pose: NDArray[np.float64] | None = None
    used: tuple[str, ...] = ()
    #: the same refinements estimated without each photo in turn (fold q: gains and poses of
    #: the other photos, in their order), for a later leave-one-photo-out that must not see the
    #: held-out photo through them; empty when not estimated
    folds: tuple[Refinement, ...] = ()

    def to_json(self) -> dict[str, Any]:
        return {"used": list(self.used), "falloff_exponent": self.k_extra,
                "flash_offset_m": [float(x) for x in self.flash_offset],
                "exposure_gains": None if self.gains is None else
                [float(x) for x in self.gains],
                "pose_m": None if self.pose is None else self.pose.round(5).tolist()}


def camera_frames(cams: NDArray, axes: NDArray) -> tuple[NDArray, NDArray]:
    """Unit right and up axes (Q, 3) of each camera's image plane for optical axes ``axes``:
    right = axis x world y (in the world's x-z plane: a phone held level), up = right x axis.

    Examples
    --------
    >>> x, y = camera_frames(np.array([[0, 0, .2]]), np.array([[0, 0, -1.0]]))
    >>> (x.round(6) + 0.0).tolist(), (y.round(6) + 0.0).tolist()
    ([[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    """
    ax = np.asarray(axes, np.float64)
    ax = ax / np.linalg.norm(ax, axis=1, keepdims=True)
    right = np.cross(ax, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right, axis=1, keepdims=True)
    return right, np.cross(right, ax)


def _offset_lights(d: PhotoData, lights0: NDArray, offset: NDArray) -> NDArray:
    ex, ey = camera_frames(d.cams, d.axes)
    return lights0 + offset[0] * ex + offset[1] * ey


def refined(d: PhotoData, r: Refinement, *, held_out: bool = False,
            recorded: PhotoData | None = None) -> PhotoData:
    """``d`` (recorded geometry) under refinement ``r``: the fall-off and flash offset always,
    the gains and poses only for photos the fit sees (``held_out`` False)."""
    cams, lights = d.cams, d.lights
    if r.pose is not None and not held_out:
        cams, lights = cams + r.pose, lights + r.pose
    lights = _offset_lights(d, lights, r.flash_offset)
    gains = r.gains if (r.gains is not None and not held_out) else np.ones(d.n_photos)
    return with_geometry(d, cams=cams, lights=lights, gains=gains, k_extra=r.k_extra)


def observed_peak(d: PhotoData, min_cos: float = 0.1) -> float:
    r"""The largest reflectance the photos of ``d`` show, :math:`\max y / (E \cos\theta_i)`
    over the valid and the clipped observations (a clipped one is a lower bound of its value;
    flat normals, :math:`\cos\theta_i \ge` ``min_cos``): the bound of a reference fit's lobe
    peak (:class:`uvbrdf.svbrdf.few_photo_levels.Bounds`).

    A lobe at the bottom of the roughness grid with a large strength explains a broad, faint
    highlight of tilted facets by its tail (GGX falls as :math:`m^2/\tan^4\theta_h`) and puts
    a mirror peak of :math:`k_s/(4\pi m^2)` where none of the photos it saw had one: a held-out
    photo whose half vector meets the flat normal there is predicted many times brighter than
    anything observed, the held-out metric's one scale collapses and the fold is lost.  A peak
    no brighter than the brightest observation keeps what the photos support.

    Examples
    --------
    >>> from uvbrdf.svbrdf.few_photo_data import photo_data
    >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    >>> st, _ = fewphoto_scene("card", resolution=16, seed=0)
    >>> observed_peak(photo_data(st)) > 0
    True
    """
    ci = np.clip(d.ld[..., 2], min_cos, None)[..., None]
    seen = (d.w > 0) | d.clip
    ok = (seen & (d.ld[..., 2] >= min_cos))[..., None] & (d.irr > 0)
    if not ok.any():
        return float(np.inf)
    f = np.where(ok, d.y / np.where(ok, d.irr * ci, 1.0), 0.0)
    return float(f.max())


def _sse(d: PhotoData, pred: NDArray) -> float:
    w, y = censored_target(d, pred)
    return float(np.sum(w * (pred - y) ** 2))


def estimate_falloff(d: PhotoData, r: Refinement, fit: RefFit,
                     grid: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0)) -> Refinement:
    """The extra fall-off exponent of ``grid`` with the smallest in-sample error."""
    best = (np.inf, 0.0)
    for k in grid:
        rk = replace(r, k_extra=float(k))
        dk = refined(d, rk)
        best = min(best, (_sse(dk, fit(dk)(dk)), float(k)))
    return replace(r, k_extra=best[1])


def _quadratic_minimum(values: dict[tuple[int, int], float]) -> NDArray[np.float64] | None:
    """The minimum (grid units, within one step of the centre) of the least-squares quadratic
    through the 3 x 3 values around (0, 0); None when it has no minimum there."""
    u = np.array(list(values), np.float64)
    e = np.array(list(values.values()))
    a = np.column_stack([np.ones(len(u)), u, u**2, u[:, 0] * u[:, 1]])
    c = np.linalg.lstsq(a, e, rcond=None)[0]
    hess = np.array([[2 * c[3], c[5]], [c[5], 2 * c[4]]])
    if np.any(np.linalg.eigvalsh(hess) <= 0):
        return None
    return np.clip(np.linalg.solve(hess, -c[1:3]), -1.0, 1.0)


def estimate_flash_offset(d: PhotoData, r: Refinement, fit: RefFit, radius: float = 0.015,
                          falloff_grid: tuple[float, ...] | None = None) -> Refinement:
    """The camera-frame flash offset (metres) with the smallest in-sample error: a 3 x 3 grid
    over +-``radius``, 3 x 3 refinements at 0.4 and 0.16 of the spacing, and the minimum of the
    quadratic through the last 3 x 3 errors (a continuous estimate, not the grid's).

    The offset and the flash's angular profile both shape the irradiance over the sample (a
    spot moved off the axis looks like a cone), so when ``r`` uses the fall-off refinement it is
    re-estimated (``falloff_grid``) at the offset found and the last two levels repeated."""
    cache: dict[tuple[float, float, float], float] = {}

    def err(rr: Refinement, o: NDArray) -> float:
        key = (round(float(o[0]), 7), round(float(o[1]), 7), rr.k_extra)
        if key not in cache:
            dk = refined(d, replace(rr, flash_offset=o))
            cache[key] = _sse(dk, fit(dk)(dk))
        return cache[key]

    def search(rr: Refinement, centre: NDArray, step: float, levels: int
               ) -> tuple[NDArray, float]:
        best_o = centre.copy()
        best = err(rr, best_o)
        for lev in range(levels):
            values: dict[tuple[int, int], float] = {}
            for ix in (-1, 0, 1):
                for iy in (-1, 0, 1):
                    o = centre + step * np.array([ix, iy], np.float64)
                    if np.hypot(*o) > 1.5 * radius:
                        continue
                    values[(ix, iy)] = e = err(rr, o)
                    if e < best:
                        best, best_o = e, o
            if lev == levels - 1 and len(values) == 9:
                u = _quadratic_minimum(values)
                if u is not None:
                    o = centre + step * u
                    e = err(rr, o)
                    if e < best:
                        best, best_o = e, o
            centre, step = best_o.copy(), step * 0.4
        return best_o, best

    best_o, _ = search(r, np.zeros(2), radius, 3)
    if falloff_grid is not None and "falloff" in r.used:
        rk = estimate_falloff(d, replace(r, flash_offset=best_o), fit, grid=falloff_grid)
        if rk.k_extra != r.k_extra:
            r = replace(r, k_extra=rk.k_extra)
            best_o, _ = search(r, best_o, radius * 0.4, 2)
    return replace(r, flash_offset=best_o)


def estimate_gains(d: PhotoData, r: Refinement, fit: RefFit, iterations: int = 3
                   ) -> Refinement:
    """Per-photo exposure gains (geometric mean 1): the log-ratio of each valid observation to
    the reference fit's prediction is split into a photo term and a pixel term by median polish
    (Tukey 1977; robust to highlights the reference fit misses), the photo term updates the gain,
    and the reference fit is refitted with it (``iterations`` times)."""
    g = np.ones(d.n_photos) if r.gains is None else r.gains.copy()
    v = d.w > 0
    for _ in range(iterations):
        dk = refined(d, replace(r, gains=g))
        pred = fit(dk)(dk).sum(-1)
        obs = d.y.sum(-1)
        ok = v & (pred > 0) & (obs > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(ok, np.log(np.where(ok, obs, 1) / np.where(ok, pred, 1)), np.nan)
        keep = np.isfinite(ratio).sum(0) >= 2
        if not keep.any():
            break
        ratio = ratio[:, keep]
        alpha = np.zeros(ratio.shape[1])
        gamma = np.zeros(d.n_photos)
        for _ in range(8):
            gamma = np.nan_to_num(np.nanmedian(ratio - alpha, axis=1))
            alpha = np.nan_to_num(np.nanmedian(ratio - gamma[:, None], axis=0))
        g = g * np.exp(gamma)
        g = g / np.exp(np.mean(np.log(g)))
    return replace(r, gains=g)


def estimate_pose(d: PhotoData, r: Refinement, fit: RefFit, step: float = 0.008,
                  levels: int = 2, limit: float = 0.03) -> Refinement:
    """Per-photo translations of the phone (camera and flash), mean zero, by coordinate search
    of each photo's own error with the maps of the reference fit held fixed; the maps are
    refitted after every level of step size."""
    q = d.n_photos
    pose = np.zeros((q, 3)) if r.pose is None else r.pose.copy()
    for lev in range(levels):
        dk = refined(d, replace(r, pose=pose))
        model = fit(dk)
        s = step / 2**lev
        for i in range(q):
            one = photo_subset_data(d, [i])
            ri = replace(r, pose=pose[i:i + 1],
                         gains=None if r.gains is None else r.gains[i:i + 1])
            cur = _sse(refined(one, ri), model(refined(one, ri)))
            for axis in range(3):
                for sign in (1.0, -1.0):
                    cand = pose[i].copy()
                    cand[axis] += sign * s
                    if np.abs(cand).max() > limit:
                        continue
                    rc = replace(ri, pose=cand[None])
                    dc = refined(one, rc)
                    e = _sse(dc, model(dc))
                    if e < cur:
                        cur, pose[i] = e, cand
        pose -= pose.mean(0)
    return replace(r, pose=pose)


#: a refinement's estimator: the data, the refinement so far and the fit -> the new refinement
Estimator = Callable[[PhotoData, Refinement, RefFit], Refinement]

_ESTIMATORS: dict[str, Estimator] = {
    "falloff": estimate_falloff, "flash_offset": estimate_flash_offset,
    "exposure": estimate_gains, "pose": estimate_pose}


def _heldout(d: PhotoData, r: Refinement, fit: RefFit, hq: int,
             error: Callable[[NDArray, PhotoData], float]) -> float:
    q = d.n_photos
    tr = np.setdiff1d(np.arange(q), [hq])
    train = photo_subset_data(d, tr)
    rt = replace(r, gains=None if r.gains is None else r.gains[tr],
                 pose=None if r.pose is None else r.pose[tr])
    dt = refined(train, rt)
    test = refined(photo_subset_data(d, [hq]), r, held_out=True)
    return error(fit(dt)(test), test)


def choose_refinements(d: PhotoData, fit: RefFit, error: Callable[[NDArray, PhotoData], float],
                       candidates: tuple[str, ...] = REFINEMENTS, z: float = 2.0,
                       min_gain: float = 0.01,
                       falloff_grid: tuple[float, ...] = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0),
                       present: tuple[str, ...] = ()
                       ) -> tuple[Refinement, dict[str, Any]]:
    """Add each refinement of ``candidates`` (in :data:`REFINEMENTS` order) when, estimated on
    the photos of each leave-one-photo-out fold, it lowers the held-out ``error`` of the
    reference fit significantly; then re-estimate the kept ones on all photos.

    Every fold carries its own refinements: a candidate is estimated in fold q on top of the
    ones kept so far *as estimated without photo q*, so that no held-out photo enters any
    estimate its error is computed with; the per-fold estimates of the kept ones are returned in
    :attr:`Refinement.folds`.

    A candidate of ``present`` models a flaw that every capture of the kind has -- a phone's
    flash sits 5-15 mm from its lens, never on it -- so the question is not whether it exists
    but whether its estimate predicts the held-out photos better: it is kept when its paired
    gain exceeds one standard error and ``min_gain`` (the one-standard-error rule, Hastie,
    Tibshirani & Friedman 2009, Sec. 7.10, with the simpler model the default) and is no
    member of the family-wise test of the others.  The held-out photos are re-rendered at their
    recorded poses, whose errors (millimetres to centimetres) move a glossy highlight as much
    as the offset does, so even the true offset on the true sample can lose on some of them and
    its paired gain stays within a few standard errors of zero.

    Returns the refinement and a table per candidate: the held-out errors per fold without and
    with it, the paired gain and its standard error, and whether it was kept (for the flash
    offset also the fold estimates, ``fold_offset_mm``).
    """
    q = d.n_photos
    r = Refinement()
    table: dict[str, Any] = {}
    estimators: dict[str, Callable[..., Refinement]] = dict(_ESTIMATORS)
    estimators["falloff"] = partial(estimate_falloff, grid=falloff_grid)
    estimators["flash_offset"] = partial(estimators["flash_offset"], falloff_grid=falloff_grid)
    base_err = np.array([_heldout(d, r, fit, hq, error) for hq in range(q)])
    fold_r = [Refinement() for _ in range(q)]
    # every candidate is tested on the same folds, one after the other: Holm's step-down
    # levels (:func:`uvbrdf.svbrdf.selection.holm`) in the order of testing -- the j-th test
    # after k kept ones at the level divided by n_cand - k.  For fixed p-values what this keeps
    # is a subset of what Holm's procedure rejects (the first kept one passed alpha / n_cand,
    # and none is kept at a level Holm's rank of it does not reach), so the family-wise level
    # holds, and it keeps at least what Bonferroni's alpha / n_cand keeps
    n_cand = sum(c in candidates for c in REFINEMENTS)
    n_kept = 0
    for name in (c for c in REFINEMENTS if c in candidates):
        est = estimators[name]
        errs, cand_r = [], []
        for hq in range(q):
            tr = np.setdiff1d(np.arange(q), [hq])
            train = photo_subset_data(d, tr)
            rf = est(train, fold_r[hq], fit)
            cand_r.append(rf)
            dt = refined(train, rf)
            r_test = replace(rf, gains=None, pose=None)
            test = refined(photo_subset_data(d, [hq]), r_test, held_out=True)
            errs.append(error(fit(dt)(test), test))
        errs_a = np.array(errs)
        g, se = paired_gain(base_err, errs_a)
        if name in present:
            # a flaw every capture has: kept when it predicts the held-out photos better by
            # more than one standard error (and min_gain), the one-standard-error rule
            keep = bool(np.isfinite(se) and g > max(se, min_gain))
        else:
            keep = significant_gain(base_err, errs_a, z, min_gain, n_cand - n_kept)
        table[name] = {"heldout_without": base_err.round(5).tolist(),
                       "heldout_with": errs_a.round(5).tolist(), "gain": g, "gain_se": se,
                       "kept": keep}
        if name == "flash_offset":
            table[name]["fold_offset_mm"] = [(rf.flash_offset * 1e3).round(2).tolist()
                                             for rf in cand_r]
        if keep:
            n_kept += name not in present
            r = est(d, r, fit)
            r = replace(r, used=r.used + (name,))
            fold_r = [replace(rf, used=r.used) for rf in cand_r]
            base_err = errs_a
    return replace(r, folds=tuple(fold_r)), table
