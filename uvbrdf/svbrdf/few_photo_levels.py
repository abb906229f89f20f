r"""The levels of the nested few-photo family, each fitted from the one before, with the guards
that keep them physical.

0. ``"baseline"`` -- flat normals, per-pixel Lambert albedo, one global Beckmann lobe (the
   reference baseline of :mod:`uvbrdf.svbrdf.baseline`, on its roughness grid: clipped
   pixels are left out, not censored);
1. ``"segments"`` -- per-pixel albedo, one GGX lobe per segment
   (:func:`uvbrdf.svbrdf.segmentation.segment_features` on per-pixel lobe and colour features);
2. ``"normals"`` -- level 1 with per-pixel normals (:func:`uvbrdf.svbrdf.normal_search.
   search_normals`: a prior to the plane and a smoothness prior to the neighbours), the
   segments' lobes refitted for them where that fits the photos better (:func:`nested_lobes`);
3. ``"full"`` -- level 2 with a per-pixel lobe and albedo under smoothness priors: roughness and
   strength shrunk towards the segment's and the neighbours', albedo towards the neighbours'
   (a Gaussian Markov random field on the maps, solved by alternating exact sweeps; the
   spatial priors that learned-prior methods replace by a network: Deschaintre et al. 2019 and
   Gao et al. 2019 regularise per-pixel maps by smoothness or a latent space, Guo et al. 2020's
   MaterialGAN by a GAN's latent space; Nam et al. 2018 alternate exact sub-problems as here).

**Guards.**  Every albedo and lobe strength is bounded relative to the capture's scale
(:func:`capture_bounds`: a few times the brightest well-observed albedo of the baseline), so no
pixel can explain a clipped or grazing observation by an unphysical reflectance; a pixel seen
validly by fewer than :data:`MIN_OBSERVATIONS` photos takes no part in any shared estimate and,
above the baseline level, takes its parameters from its well-observed neighbours in the same
segment, or the segment's median (:func:`fill_under_observed`); at the baseline level it keeps
the baseline's own bounded albedo, so that a region falling back to the baseline re-renders
exactly as :func:`uvbrdf.svbrdf.baseline.fit_baseline` does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import map_coordinates

from uvbrdf.svbrdf.baseline import ROUGHNESS_GRID
from uvbrdf.svbrdf.few_photo_data import (
    PhotoData,
    censored_target,
    columns,
    cosines,
    lobe_shapes,
    photo_subset_data,
    pixel_arrays,
    pixel_subset_data,
    predict,
)
from uvbrdf.svbrdf.few_photo_kernel import albedo_sums, lobe_grid_sums
from uvbrdf.svbrdf.normal_search import neighbour_mean, search_normals
from uvbrdf.svbrdf.segmentation import majority_filter, nearest_trusted, segment_features

__all__ = ["LEVELS", "MIN_OBSERVATIONS", "LevelFit", "Bounds", "FitOptions", "capture_bounds",
           "fit_lobes", "fit_levels", "fill_under_observed", "observed_pixels", "M_GRID",
           "nested_lobes", "MAP_PIXELS", "fit_levels_coarse"]

LEVELS = ("baseline", "segments", "normals", "full")
#: A pixel seen validly by fewer photos than this is under-observed.
MIN_OBSERVATIONS = 2
#: The roughness grid of the lobe fits (Beckmann m / GGX alpha).
M_GRID = np.geomspace(0.02, 0.7, 18)
#: above this many pixels the normals and per-pixel lobes of the levels above the segments are
#: estimated on a regular coarser grid of at most this many (:func:`fit_levels_coarse`)
MAP_PIXELS = 256 * 256
_GGX = (1,)


@dataclass
class LevelFit:
    """Per-pixel parameters (P, ...) of one level: normals, albedo, roughness, lobe strength,
    segment labels and lobe shape (0 Beckmann, 1 GGX)."""

    n: NDArray[np.float64]
    a: NDArray[np.float64]
    m: NDArray[np.float64]
    ks: NDArray[np.float64]
    labels: NDArray[np.int64]
    shape: NDArray[np.int8]

    def predict(self, d: PhotoData) -> NDArray[np.float64]:
        return predict(self.n, d.irr, d.ld, d.vd, self.a, self.m, self.ks, self.shape,
                       d.half())

    def copy(self) -> LevelFit:
        return LevelFit(self.n.copy(), self.a.copy(), self.m.copy(), self.ks.copy(),
                        self.labels.copy(), self.shape.copy())

    def take(self, idx: NDArray[np.int64]) -> LevelFit:
        """The parameters of the pixels ``idx`` (a subset, or an index map that repeats them)."""
        return LevelFit(self.n[idx], self.a[idx], self.m[idx], self.ks[idx], self.labels[idx],
                        self.shape[idx])


@dataclass
class Bounds:
    r"""Upper bounds of the albedo and of the lobe strength (per channel, capture units), and of
    the lobe's peak value :math:`k_s D(0)/4 = k_s/(4\pi m^2)` (GGX and Beckmann alike, Walter
    et al. 2007, Eq. 33): at roughness m the strength is bounded by
    :math:`\min(k_s^{max}, 4\pi m^2 f^{max})`."""

    albedo: float = np.inf
    ks: float = np.inf
    peak: float = np.inf

    def ks_at(self, m: float) -> float:
        """The strength bound of a lobe of roughness ``m``.

        Examples
        --------
        >>> round(Bounds(ks=1.0, peak=2.0).ks_at(0.1), 6), Bounds(ks=1.0).ks_at(0.1)
        (0.251327, 1.0)
        """
        return float(min(self.ks, 4 * np.pi * m * m * self.peak))


@dataclass
class FitOptions:
    n_segments: int = 3
    tilt_prior: float = 0.3
    normal_smoothness: float = 1.0
    map_smoothness: float = 0.5
    smoothing_px: float = 1.0
    #: smoothing of the segmentation's lobe features (noisy: only the photos with a highlight
    #: near a pixel determine them) ...
    segment_smoothing_px: float = 1.5
    #: ... and of its colour features (every photo determines them: smoothed only at the
    #: scale of the photos' misregistration, so that thin materials keep their extent)
    colour_smoothing_px: float = 0.5
    clip_iterations: int = 1
    shapes: tuple[int, ...] = _GGX
    seed: int = 0
    #: albedo and strength bounds as multiples of the capture's scale (:func:`capture_bounds`)
    albedo_bound: float = 4.0
    ks_bound: float = 25.0
    #: pixels a shared (per-segment) lobe is estimated on (a regular subsample beyond that)
    lobe_pixels: int = 8192
    #: above this many pixels the normals' candidate search runs at half resolution and full
    #: resolution only refines locally
    normal_search_pixels: int = 16384


def observed_pixels(d: PhotoData) -> NDArray[np.bool_]:
    """(P,) True where at least :data:`MIN_OBSERVATIONS` photos of ``d`` saw the pixel validly."""
    return np.asarray(d.w.sum(0) >= MIN_OBSERVATIONS)


def capture_bounds(albedo: NDArray, observed: NDArray[np.bool_], o: FitOptions) -> Bounds:
    """Bounds relative to the capture's scale: the 99th percentile of the well-observed
    pixels' largest albedo channel (the unknown flash scale is in it)."""
    a = np.asarray(albedo)[observed].max(-1) if observed.any() else np.asarray(albedo).max(-1)
    s = float(np.quantile(a, 0.99)) if a.size else 0.0
    if not np.isfinite(s) or s <= 0:
        return Bounds()
    return Bounds(o.albedo_bound * s, o.ks_bound * s)


def _albedo(d: PhotoData, w: NDArray, y: NDArray, n: NDArray, m: NDArray, ks: NDArray,
            sh: NDArray, bounds: Bounds, prior: NDArray | None = None, lam: float = 0.0
            ) -> NDArray[np.float64]:
    """Exact per-pixel albedo for fixed lobes, optionally pulled to ``prior`` with weight
    ``lam`` (relative to the pixel's diffuse energy), clipped to [0, bound]."""
    p = d.y.shape[1]
    if np.ndim(n) == 2:            # the compiled sums (one pass over the photos per pixel)
        n_, irr, ld, vd, hv, w_, y_ = pixel_arrays(n, d.irr, d.ld, d.vd, d.half(), w, y)
        aa, ay = albedo_sums(n_, irr, ld, vd, hv, w_, y_,
                             pixel_arrays(np.broadcast_to(np.asarray(m, np.float64), (p,)))[0],
                             pixel_arrays(np.broadcast_to(ks, (p, 3)))[0], lobe_shapes(sh, p))
    else:
        a_col, b_col = columns(n, d, m, sh)
        aa = np.sum(w * a_col**2, 0)
        ay = np.sum(w * a_col * (y - ks * b_col), 0)
    if prior is not None and lam > 0:
        a = (ay + lam * aa * prior) / np.where(aa > 0, aa * (1 + lam), 1.0)
    else:
        a = ay / np.where(aa > 0, aa, 1.0)
    return np.clip(a, 0, bounds.albedo) * (aa > 0)


def _lobe_search(d: PhotoData, n: NDArray, labels: NDArray[np.int64], n_seg: int,
                 pred: NDArray | None, shapes: tuple[int, ...], bounds: Bounds,
                 trusted: NDArray[np.bool_], per_pixel: bool = False,
                 prior_m: NDArray | None = None, prior_ks: NDArray | None = None,
                 shrink: float = 1.0, grid: NDArray | None = None, m_weight: float = 0.05,
                 nonnegative_error: bool = False) -> tuple[NDArray, NDArray, NDArray]:
    """Per segment (n_seg,) or pixel (P,) the lobe (m, ks, shape) of the grid with the smallest
    censored error, albedo and strength exact at every (shape, m); segments pool only
    ``trusted`` pixels; per-pixel lobes are shrunk towards ``prior_m``/``prior_ks``.
    ``nonnegative_error``: a segment's error is that of the albedo clipped at zero (the
    reference baseline's criterion, :func:`uvbrdf.svbrdf.baseline.fit_baseline`), not of the
    unconstrained one."""
    w, y = censored_target(d, pred)
    p = y.shape[1]
    size = p if per_pixel else n_seg
    best_err = np.full(size, np.inf)
    grid = M_GRID if grid is None else np.asarray(grid, np.float64)
    best_m = np.full(size, grid[len(grid) // 2])
    best_ks = np.zeros((size, 3))
    best_sh = np.full(size, shapes[0], np.int8)
    ci, co, ch, front = cosines(n, d.ld, d.vd, d.half())
    sd = d.irr * (np.clip(ci, 0, None) * front)[..., None]
    ws2 = w * sd * sd
    wsy = w * sd * y
    aa = ws2.sum(0) / np.pi**2
    ay = wsy.sum(0) / np.pi
    yy = np.sum(w * y**2, 0)
    chc = np.clip(ch, 1e-6, 1.0)
    t2 = (1 - chc**2) / chc**2
    inv = 1.0 / (np.pi * chc**4 * 4 * np.clip(ci, 1e-6, None) * np.clip(co, 1e-6, None))
    safe = np.where(aa > 0, aa, 1.0)
    tw = trusted.astype(np.float64)
    t2, inv, ws2, wsy = pixel_arrays(t2, inv, ws2, wsy)
    for sh, m in ((sh, m) for sh in shapes for m in grid):
        ab_by, bb = lobe_grid_sums(t2, inv, ws2, wsy, float(m), sh == 1)
        ab, by = ab_by[:, :3] / np.pi, ab_by[:, 3:]
        num = by - ab * ay / safe
        den = bb - ab**2 / safe
        if per_pixel:
            assert prior_m is not None and prior_ks is not None
            lam = shrink * np.maximum(den, 1e-30)
            ks = np.clip((num + lam * prior_ks) / (den + lam), 0, bounds.ks_at(m))
            sse = yy - ay**2 / safe - 2 * ks * num + ks**2 * den
            err = np.sum(sse + lam * (ks - prior_ks) ** 2, -1)
            logd = np.log(m / np.maximum(prior_m, 1e-6))
            err = err + shrink * m_weight * np.sum(yy, -1) * logd**2
        else:
            nums = np.column_stack([np.bincount(labels, tw * num[:, c], n_seg) for c in range(3)])
            dens = np.column_stack([np.bincount(labels, tw * den[:, c], n_seg) for c in range(3)])
            ks = np.clip(np.where(dens > 0, nums / np.where(dens > 0, dens, 1), 0), 0,
                         bounds.ks_at(m))
            kp = ks[labels]
            if nonnegative_error:
                a = np.maximum((ay - kp * ab) / safe, 0) * (aa > 0)
                sse = yy + a * (a * aa - 2 * ay) + kp * (kp * bb - 2 * by) + 2 * a * kp * ab
            else:
                sse = yy - ay**2 / safe - 2 * kp * num + kp**2 * den
            err = np.bincount(labels, tw * np.sum(sse, -1), n_seg)
        better = err < best_err
        best_err = np.where(better, err, best_err)
        best_m = np.where(better, m, best_m)
        best_ks = np.where(better[:, None], ks, best_ks)
        best_sh = np.where(better, np.int8(sh), best_sh)
    return best_m, best_ks, best_sh


def fit_lobes(d: PhotoData, n: NDArray, labels: NDArray[np.int64], n_seg: int, o: FitOptions,
              bounds: Bounds, trusted: NDArray[np.bool_], shapes: tuple[int, ...] = (0,),
              per_pixel: bool = False, prior: LevelFit | None = None,
              grid: NDArray | None = None, nonnegative_error: bool = False) -> LevelFit:
    """Lobes per segment (or per pixel, shrunk to ``prior`` and, in a second sweep, to the
    neighbours' maps) and albedo, with clipped values as lower bounds (``o.clip_iterations``
    majorisation steps)."""
    pred = None
    sweeps = 2 if per_pixel and o.map_smoothness > 0 else 1
    p = d.y.shape[1]
    fit = None
    # a shared lobe is a few numbers per segment: estimated on at most o.lobe_pixels pixels
    sub = None
    if not per_pixel and p > o.lobe_pixels:
        sub = np.linspace(0, p - 1, o.lobe_pixels).astype(np.int64)
        ds = pixel_subset_data(d, sub)
    for _ in range(o.clip_iterations + 1):
        prior_m = None if prior is None else prior.m
        prior_ks = None if prior is None else prior.ks
        a_prior = None
        for sweep in range(sweeps):
            if sweep and fit is not None:
                sig = max(0.5, o.smoothing_px)
                nb = neighbour_mean(np.column_stack([np.log(fit.m), fit.ks, fit.a]), d.shape,
                                    sig, trusted)
                prior_m = np.sqrt(np.exp(nb[:, 0]) * prior.m) if prior is not None else None
                prior_ks = 0.5 * (nb[:, 1:4] + prior.ks) if prior is not None else None
                a_prior = nb[:, 4:7]
            mw = 0.05 * (1 + 4 * o.map_smoothness * (sweep > 0))
            if sub is not None:
                m, ks, sh = _lobe_search(ds, n[sub], labels[sub], n_seg,
                                         None if pred is None else pred[:, sub], shapes, bounds,
                                         trusted[sub], False, grid=grid)
            else:
                m, ks, sh = _lobe_search(d, n, labels, n_seg, pred, shapes, bounds, trusted,
                                         per_pixel, prior_m, prior_ks, grid=grid, m_weight=mw,
                                         nonnegative_error=nonnegative_error)
            if not per_pixel:
                m, ks, sh = m[labels], ks[labels], sh[labels]
            w, y = censored_target(d, pred)
            a = _albedo(d, w, y, n, m, ks, sh, bounds, a_prior, o.map_smoothness)
            fit = LevelFit(n, a, np.broadcast_to(m, (p,)).copy(), ks, labels, sh)
        if not d.clip.any():
            break
        assert fit is not None
        pred = fit.predict(d)
    assert fit is not None
    return fit


def fill_under_observed(fit: LevelFit, trusted: NDArray[np.bool_], shape: tuple[int, int],
                        sigma: float = 2.0) -> LevelFit:
    """``fit`` with every untrusted pixel's parameters taken from the trusted pixels of its
    segment nearby (Gaussian-weighted, ``sigma`` px), else the segment's median, else the
    nearest trusted pixel's (module text)."""
    bad = ~trusted
    if not bad.any() or not trusted.any():
        return fit
    out = fit.copy()
    x = np.column_stack([fit.n, fit.a, np.log(np.maximum(fit.m, 1e-6)), fit.ks])
    near = nearest_trusted(trusted.reshape(shape)).ravel()
    filled = x[near]
    from scipy.ndimage import gaussian_filter

    for j in np.unique(fit.labels[bad]):
        seg = fit.labels == j
        src = seg & trusted
        tgt = seg & bad
        if not src.any():
            continue
        nb = neighbour_mean(x, shape, sigma, src)
        wsum = gaussian_filter(src.reshape(shape).astype(float), sigma, mode="nearest").ravel()
        med = np.median(x[src], 0)
        val = np.where((wsum > 1e-3)[:, None], nb, med)
        filled[tgt] = val[tgt]
    out.n[bad] = filled[bad, 0:3] / np.linalg.norm(filled[bad, 0:3], axis=1, keepdims=True)
    out.a[bad] = filled[bad, 3:6]
    out.m[bad] = np.exp(filled[bad, 6])
    out.ks[bad] = filled[bad, 7:10]
    out.shape[bad] = fit.shape[near][bad]
    return out


def _features(d: PhotoData, base: LevelFit, o: FitOptions, bounds: Bounds,
              trusted: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Per-pixel features for the segmentation: lobe roughness and strength of a per-pixel fit
    (shrunk to the global lobe) and the albedo's chromaticity and brightness.  The lobe's two
    rest on the few photos with a highlight near the pixel, the colour's three on every photo:
    :func:`_feature_sigmas` smooths them accordingly."""
    m, ks, _ = _lobe_search(d, base.n, base.labels, 1, None, _GGX, bounds, trusted, True,
                            base.m, base.ks, grid=M_GRID[::2])
    w, y = censored_target(d, None)
    a = _albedo(d, w, y, base.n, m, ks, np.ones(len(m), np.int8), bounds) + 1e-6
    bright = a.sum(-1)
    chroma = a / bright[:, None]
    spec = ks.sum(-1) / (bright + ks.sum(-1) + 1e-6)
    return np.column_stack([np.log(m), 2 * spec, chroma[:, :2] * 3, 0.5 * np.log(bright)])


def _feature_sigmas(o: FitOptions, scale_px: float) -> list[float]:
    """The smoothing (px of a grid ``scale_px`` times coarser) of each column of
    :func:`_features`: the lobe's two at ``o.segment_smoothing_px``, the colour's three at
    ``o.colour_smoothing_px``, each at least half a pixel of the grid.

    Examples
    --------
    >>> _feature_sigmas(FitOptions(), 1.0), _feature_sigmas(FitOptions(), 3.0)
    ([1.5, 1.5, 0.5, 0.5, 0.5], [0.5, 0.5, 0.5, 0.5, 0.5])
    """
    lobe = max(0.5, o.segment_smoothing_px / scale_px)
    return [lobe, lobe] + [max(0.5, o.colour_smoothing_px / scale_px)] * 3


def fit_levels(d: PhotoData, upto: int, o: FitOptions, bounds: Bounds | None = None,
               scale_px: float = 1.0, fits: list[LevelFit] | None = None,
               labels: NDArray[np.int64] | None = None, n_seg: int | None = None
               ) -> tuple[list[LevelFit], Bounds]:
    """Fit levels 0..``upto`` (each from the previous one; continuing ``fits``), with the
    guards of the module text; ``labels`` (P,) fixes the segments (else k-means).  Returns the
    fits (under-observed pixels filled) and the bounds used."""
    p = d.y.shape[1]
    trusted = observed_pixels(d)
    flat = np.tile([0.0, 0.0, 1.0], (p, 1))
    zeros = np.zeros(p, np.int64)
    sig = max(0.5, o.smoothing_px / scale_px)
    raw = [f for f in fits] if fits else []
    if not raw:
        # the baseline level is the reference baseline itself (its roughness grid; clipped
        # pixels left out, not used as lower bounds: only the levels above it censor; its one
        # lobe from every pixel, as the baseline's), so a region that keeps the baseline
        # re-renders as the baseline does
        o0 = FitOptions(**{**o.__dict__, "clip_iterations": 0,
                           "lobe_pixels": max(o.lobe_pixels, p)})
        # (the lobe's criterion is the baseline's too: the error of the albedo clipped at zero,
        # over every pixel -- a pixel seen once adds nothing to the lobe's normal equations,
        # but its error counts where the lobe alone overshoots it)
        f0 = fit_lobes(d, flat, zeros, 1, o0, Bounds(), np.asarray(d.w.sum(0) > 0),
                       grid=ROUGHNESS_GRID, nonnegative_error=True)
        bounds = capture_bounds(f0.a, trusted, o) if bounds is None else bounds
        f0.a = np.minimum(f0.a, bounds.albedo)
        # no fill: an under-observed pixel keeps the baseline's own (bounded) albedo, so that a
        # region falling back to the baseline re-renders exactly as the baseline does (with a
        # global lobe one valid observation determines the albedo; the fill serves the levels
        # whose per-pixel lobes or normals one observation cannot determine)
        raw.append(f0)
    assert bounds is not None
    if upto >= 1 and len(raw) < 2:
        if labels is None:
            glob = fit_lobes(d, flat, zeros, 1, o, bounds, trusted, shapes=o.shapes)
            h, w = d.shape
            if p > o.normal_search_pixels and min(h, w) >= 4:
                # the features at half resolution, the labels brought back by nearest pixel
                grid2 = (np.arange(h)[::2, None] * w + np.arange(w)[None, ::2])
                idx = grid2.ravel()
                g2 = glob.take(idx)
                lab2 = segment_features(
                    _features(pixel_subset_data(d, idx, grid2.shape), g2, o, bounds,
                              trusted[idx]), grid2.shape, o.n_segments,
                    _feature_sigmas(o, 2 * scale_px), o.seed,
                    trusted[idx].reshape(grid2.shape))
                up = np.repeat(np.repeat(lab2.reshape(grid2.shape), 2, 0), 2, 1)[:h, :w]
                labels = majority_filter(up, o.n_segments).ravel()
            else:
                labels = segment_features(_features(d, glob, o, bounds, trusted), d.shape,
                                          o.n_segments, _feature_sigmas(o, scale_px), o.seed,
                                          trusted.reshape(d.shape))
        k = int(labels.max()) + 1 if n_seg is None else n_seg
        f1 = fit_lobes(d, flat, labels, k, o, bounds, trusted, shapes=o.shapes)
        raw.append(fill_under_observed(f1, trusted, d.shape, 2 * sig))
    k = int(raw[-1].labels.max()) + 1 if n_seg is None else n_seg
    if upto >= 2 and len(raw) < 3:
        f1 = raw[1]
        pred = f1.predict(d) if d.clip.any() else None
        init = None
        h, w = d.shape
        if p > o.normal_search_pixels and min(h, w) >= 4:
            grid2 = (np.arange(h)[::2, None] * w + np.arange(w)[None, ::2])
            idx = grid2.ravel()
            d2 = pixel_subset_data(d, idx, grid2.shape)
            n2 = search_normals(d2, f1.m[idx], f1.ks[idx], f1.shape[idx], o.tilt_prior,
                                o.normal_smoothness, max(0.5, sig / 2),
                                None if pred is None else pred[:, idx], bounds.albedo)
            n_up = np.repeat(np.repeat(n2.reshape(*grid2.shape, 3), 2, 0), 2, 1)[:h, :w]
            init = n_up.reshape(-1, 3)
        n = search_normals(d, f1.m, f1.ks, f1.shape, o.tilt_prior, o.normal_smoothness, sig,
                           pred, bounds.albedo, init=init)
        n[~trusted] = flat[~trusted]
        f2 = fit_lobes(d, n, f1.labels, k, o, bounds, trusted, shapes=o.shapes)
        f2 = nested_lobes(d, f2, f1, trusted, bounds, pred, o.lobe_pixels)
        raw.append(fill_under_observed(f2, trusted, d.shape, 2 * sig))
    if upto >= 3 and len(raw) < 4:
        f2 = raw[2]
        oo = FitOptions(**{**o.__dict__, "smoothing_px": sig})
        f3 = fit_lobes(d, f2.n, f2.labels, k, oo, bounds, trusted, shapes=o.shapes,
                       per_pixel=True, prior=f2)
        raw.append(fill_under_observed(f3, trusted, d.shape, 2 * sig))
    return raw, bounds


def nested_lobes(d: PhotoData, refit: LevelFit, lower: LevelFit, trusted: NDArray[np.bool_],
                 bounds: Bounds, pred: NDArray | None = None, pixels: int = 8192) -> LevelFit:
    """``refit`` (new normals, lobes refitted for them) with, in every segment where it fits
    the photos worse than the lower level's lobes do under the same normals, those lobes
    (and the albedo they leave) instead.

    A level that nests the one below must fit its own photos at least as well: with the
    per-segment lobe fixed the albedo is per pixel, so the photos' censored squared error
    (clipped values as lower bounds, ``pred`` the majorisation target of
    :func:`uvbrdf.svbrdf.few_photo_data.censored_target`) splits into per-segment sums over
    the trusted pixels, and the better of the two lobes can be taken segment by segment (a
    few sums per segment: on a regular subsample of at most ``pixels`` pixels).  The refit
    can lose because its segment criterion is the error of the unconstrained albedo while
    the maps clip the albedo at zero: under near-collocated light a broad lobe is almost
    collinear with the diffuse column, so a strong broad lobe over a negative albedo can fit
    best unclipped and, clipped, leave a lobe far brighter than the photos.

    Examples
    --------
    >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    >>> from uvbrdf.svbrdf.few_photo_data import photo_data
    >>> d = photo_data(fewphoto_scene("lid", resolution=12, seed=0)[0])
    >>> fits, b = fit_levels(d, 1, FitOptions())
    >>> f = nested_lobes(d, fits[1], fits[1], observed_pixels(d), b)
    >>> bool(np.allclose(f.ks, fits[1].ks))
    True
    """
    p = d.y.shape[1]
    sub = np.linspace(0, p - 1, pixels).astype(np.int64) if p > pixels else np.arange(p)
    ds = pixel_subset_data(d, sub) if p > pixels else d

    def with_lobes(f: LevelFit, idx: NDArray[np.int64], dd: PhotoData) -> LevelFit:
        # the lower level's lobes under the refit's normals, the albedo refitted for them
        out = LevelFit(refit.n[idx], np.zeros((idx.size, 3)), f.m[idx], f.ks[idx],
                       refit.labels[idx], f.shape[idx])
        w, y = censored_target(dd, None if pred is None else pred[:, idx])
        out.a = _albedo(dd, w, y, out.n, out.m, out.ks, out.shape, bounds)
        return out

    refit_s = refit.take(sub)
    k = int(refit.labels.max()) + 1
    sse = [np.bincount(refit_s.labels, _censored_sse(f, ds) * trusted[sub], k)
           for f in (refit_s, with_lobes(lower, sub, ds))]
    worse = (sse[0] > sse[1])[refit.labels]
    if not worse.any():
        return refit
    keep = with_lobes(lower, np.arange(p), d)
    out = refit.copy()
    out.a[worse], out.m[worse], out.ks[worse] = keep.a[worse], keep.m[worse], keep.ks[worse]
    out.shape[worse] = keep.shape[worse]
    return out


def _censored_sse(fit: LevelFit, d: PhotoData) -> NDArray[np.float64]:
    """Per pixel (P,) the squared error of ``fit`` over the photos, clipped values as lower
    bounds (only a prediction below them counts); one photo at a time."""
    out = np.zeros(d.y.shape[1])
    for q in range(d.n_photos):
        r = fit.predict(photo_subset_data(d, [q]))[0] - d.y[q]
        valid = d.w[q] > 0
        out += np.where(valid, np.sum(r**2, -1), 0)
        out += np.where(d.clip[q] & ~valid, np.sum(np.minimum(r, 0) ** 2, -1), 0)
    return out


def fit_levels_coarse(d: PhotoData, upto: int, o: FitOptions, bounds: Bounds,
                      fits: list[LevelFit], max_pixels: int = MAP_PIXELS
                      ) -> tuple[list[LevelFit], Bounds]:
    """Levels 2..``upto`` of :func:`fit_levels` for a large capture, continuing ``fits`` (levels
    0 and 1 at full resolution): the normals and the per-pixel lobes on every s-th pixel (at
    most ``max_pixels``), interpolated back bilinearly (the roughness in log, the normals
    renormalised, the lobe shape by nearest pixel), and the albedo then solved exactly at every
    pixel for them, clipped values as lower bounds.

    The normals and the per-pixel lobes vary on the scale of their smoothness priors, several
    pixels of a large capture, while the albedo carries the detail: it is the one map solved at
    full resolution (the coarse-to-fine split of the normals' own search, taken one step
    further).  At or below ``max_pixels`` this is :func:`fit_levels`.

    Examples
    --------
    >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    >>> from uvbrdf.svbrdf.few_photo_data import photo_data
    >>> d = photo_data(fewphoto_scene("lid", resolution=24, seed=0)[0])
    >>> low, b = fit_levels(d, 1, FitOptions())
    >>> fits, _ = fit_levels_coarse(d, 3, FitOptions(), b, low, max_pixels=144)
    >>> len(fits), fits[3].a.shape, fits[2].n.shape
    (4, (576, 3), (576, 3))
    """
    h, w = d.shape
    p = h * w
    s = int(np.ceil(np.sqrt(p / max(max_pixels, 1))))
    if s <= 1 or upto < 2 or min(h, w) < 2 * s:
        return fit_levels(d, upto, o, bounds, fits=fits)
    rows, cols = np.arange(h)[::s], np.arange(w)[::s]
    idx = (rows[:, None] * w + cols[None, :]).ravel()
    coarse, _ = fit_levels(pixel_subset_data(d, idx, (len(rows), len(cols))), upto, o, bounds,
                           scale_px=s, fits=[f.take(idx) for f in fits[:2]])
    up = ((np.arange(h) // s)[:, None] * len(cols) + (np.arange(w) // s)[None, :]).ravel()
    rr, cc = np.meshgrid(np.arange(h) / s, np.arange(w) / s, indexing="ij")
    at = np.stack([rr.ravel(), cc.ravel()])

    def bilinear(x: NDArray) -> NDArray[np.float64]:
        g = x.reshape(len(rows), len(cols), -1)
        return np.stack([map_coordinates(g[..., i], at, order=1, mode="nearest")
                         for i in range(g.shape[-1])], -1)

    trusted = observed_pixels(d)
    out = list(fits[:2])
    for c in coarse[2:upto + 1]:
        f = c.take(up)                          # the lobe shape by nearest pixel, the rest:
        n = bilinear(c.n)
        f.n = n / np.linalg.norm(n, axis=1, keepdims=True)
        f.m = np.exp(bilinear(np.log(c.m)))[:, 0]
        f.ks = bilinear(c.ks)
        f.labels = fits[1].labels.copy()
        pred = None
        for _ in range(o.clip_iterations + 1):
            wgt, y = censored_target(d, pred)
            f.a = _albedo(d, wgt, y, f.n, f.m, f.ks, f.shape, bounds)
            if not d.clip.any():
                break
            pred = f.predict(d)
        out.append(fill_under_observed(f, trusted, d.shape, 2 * max(0.5, o.smoothing_px)))
    return out, bounds
