r"""The per-tile normal search behind :func:`uvbrdf.svbrdf.pipeline.reconstruct` (Sec. 4, Eqs. 5-7).

The public face, what :mod:`~uvbrdf.svbrdf.pipeline`, :mod:`~uvbrdf.svbrdf.cross_validation`
and :mod:`~uvbrdf.svbrdf.tiled` call:

- per-pixel data: :class:`Tile` (pixel-major half vectors, geometry, masked observations) from
  :func:`tile_data` over a band of rows, :func:`pixel_data` at scattered pixels,
  :func:`row_tiles` (the bands that fit a memory budget) and :func:`search_tiles` (the bands
  and their cached data source, shared by the solves of one reconstruction);
- the search: :func:`solve` (the coarse-to-fine pattern search of Eq. (6) with the priors and
  its restarts, returning a :class:`SearchState`), :func:`initial_abundances` (Eq. 7 at fixed
  normals), :func:`neighbour_weights` (the edge-aware neighbourhood of the priors) and
  :func:`set_threads` (the compiled search's threads);
- after the search, without priors: :func:`polish` (variable projection over the last levels),
  :func:`refine` (Levenberg-Marquardt) and :func:`prune_unseen_peaks`, with
  :func:`record_runs` for their history;
- the fit's predictions: :func:`tile_design` (the design matrices of Eq. 5),
  :func:`predict_intensities` (a fit re-rendered with the slice model) and
  :func:`in_sample_sums` (one tile's share of the in-sample error).

The compiled inner loops are in :mod:`uvbrdf.svbrdf.kernel`; the whole pipeline and its
documentation is :mod:`uvbrdf.svbrdf.pipeline`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from uvbrdf.capture.stack import AlignedStack, pixel_sample
from uvbrdf.common.progress import ProgressBar
from uvbrdf.svbrdf.kernel import (
    candidates_at,
    design_at,
    fit_at,
    pixel_photo_data,
    prune_at,
    refine_at,
    residual_sums,
    search_step,
)
from uvbrdf.svbrdf.options import ReconstructOptions
from uvbrdf.svbrdf.search import (
    MAX_CANDIDATE_TILT,
    SliceBank,
    peak_normals,
)

__all__ = [
    "Tile", "SearchState", "TileRun", "tile_data", "pixel_data", "row_tiles", "search_tiles",
    "solve", "initial_abundances", "neighbour_weights", "set_threads", "polish", "refine",
    "prune_unseen_peaks", "record_runs", "tile_design", "predict_intensities", "in_sample_sums",
]

F32 = np.float32


# ------------------------------------------------------------------------------------------------
# per-tile data
# ------------------------------------------------------------------------------------------------
@dataclass
class Tile:
    r"""Pixel-major data of P pixels (a band of rows, or scattered pixels) over Q photos.

    ``rows`` and ``flat`` locate the band in the image and in its flattened (H*W) pixels;
    ``half``, ``light``, ``view`` (P, Q, 3) are the unit half, light and view vectors,
    ``theta_d`` (P, Q) the difference angle and ``td_mean`` (P,) its mean over the valid photos,
    ``irr`` (P, Q, 3) the irradiance :math:`E_{qc}\,a_q(p)/r_{pq}^2` of Eq. (5), ``obs`` the
    observations (0 where masked), ``w`` (P, Q) the photo weights (0 masked, 1 valid) and
    ``energy`` (P,) each pixel's summed squared valid observation (0: no data).
    """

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


def tile_data(stack: AlignedStack, rows: slice, valid: NDArray[np.bool_]) -> Tile:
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
    return Tile(slice(r0, r1), slice(r0 * w, r1 * w), half, light, view, td, irr, td_mean, obs,
                 wv, energy)


def row_tiles(stack: AlignedStack, n_cand: int, budget: int) -> list[slice]:
    """Bands of whole rows whose ``n_cand`` candidates x photos x pixels fit ``budget``
    elements (at least one row each), covering the image top to bottom.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> st = SimpleNamespace(shape=(5, 6), n_photos=4)       # a 5 x 6 stack of 4 photos
    >>> row_tiles(st, 3, 3 * 4 * 6 * 2)
    [slice(0, 2, None), slice(2, 4, None), slice(4, 5, None)]
    """
    h, w = stack.shape
    per = max(1, int(budget // max(1, n_cand * stack.n_photos * w)))
    return [slice(r, min(h, r + per)) for r in range(0, h, per)]


# ------------------------------------------------------------------------------------------------
# spatial coherence (edge-aware neighbourhood means)
# ------------------------------------------------------------------------------------------------
_OFFSETS = ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1))


def neighbour_weights(stack: AlignedStack, valid: NDArray[np.bool_]) -> NDArray[np.float32]:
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
class SearchState:
    """Where a search stands: per-pixel normals (H*W, 3), abundances ``c`` (H*W, K, 3), relative
    data costs (H*W,; NaN where a pixel has no data) and the per-iteration ``history``."""

    normals: NDArray[np.float32]     # (H*W, 3)
    c: NDArray[np.float32]           # (H*W, K, 3)
    cost: NDArray[np.float32]        # (H*W,) relative data cost
    history: list[dict[str, float]] = field(default_factory=list)


def _n_workers(opts: ReconstructOptions) -> int:
    import os

    return int(opts.workers) if opts.workers > 0 else max(1, min(4, os.cpu_count() or 1))


def set_threads(opts: ReconstructOptions) -> None:
    """Threads of the compiled search (numba's pool; capped by NUMBA_NUM_THREADS), handing
    pixels out in chunks of 16: a search step costs from one score to a full NNLS per
    candidate, so numba's default equal split leaves one thread idle (the measurement:
    docs/reconstruction_notes.md, "Threads and compiled kernels")."""
    import numba

    cap = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
    numba.set_num_threads(max(1, min(_n_workers(opts), cap)))
    numba.set_parallel_chunksize(16)


def _weights(opts: ReconstructOptions, s: float) -> tuple[float, float, float]:
    return s * opts.tilt_prior, s * opts.normal_smoothness, s * opts.abundance_smoothness


def _fit_tile(bank: SliceBank, t: Tile, normals: NDArray, c_prev: NDArray | None,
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


def tile_design(normals: NDArray, bank: SliceBank, half: NDArray, light: NDArray, view: NDArray,
            theta_d: NDArray, irr: NDArray) -> NDArray[np.float32]:
    """:func:`uvbrdf.svbrdf.search.design_matrix`, compiled
    (:func:`uvbrdf.svbrdf.kernel.design_at`)."""
    out = np.empty((*half.shape[:2], bank.n_exemplars, 3), F32)
    design_at(np.ascontiguousarray(normals, F32), half, light, view, theta_d, irr, bank.hjkc(),
              bank.grid.n_theta_d, out)
    return out


def _tile_source(stack: AlignedStack, valid: NDArray[np.bool_], tiles: list[slice],
                 cache_bytes: float) -> Callable[[int], Tile]:
    """Per-tile data by tile index, kept in memory when all of it fits ``cache_bytes``."""
    h, w = stack.shape
    keep = h * w * stack.n_photos * 20 * 4 <= cache_bytes
    cache: dict[int, Tile] = {}

    def get(ti: int) -> Tile:
        t = cache.get(ti)
        if t is None:
            t = tile_data(stack, tiles[ti], valid)
            if keep:
                cache[ti] = t
        return t

    return get


def _fit_tiles(bank: SliceBank, tiles: list[slice], get: Callable[[int], Tile],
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


def initial_abundances(stack: AlignedStack, bank: SliceBank, valid: NDArray[np.bool_],
                        tiles: list[slice], normals: NDArray | None = None,
                        channels: str = "independent") -> NDArray[np.float32]:
    """Abundances (H*W, K, 3) of Eq. (7) at fixed ``normals`` (default flat), fitted tile by
    tile over ``tiles`` with the photos ``valid``: the start of a search given its normals."""
    h, w = stack.shape
    n0 = np.tile(np.array([0, 0, 1], F32), (h * w, 1)) if normals is None else normals
    return _fit_tiles(bank, tiles, _tile_source(stack, valid, tiles, 0), n0, None, channels)[0]


def _start_normals(n_pix: int, tiles: list[slice], get: Callable[[int], Tile]
                   ) -> NDArray[np.float32]:
    """Per-pixel starting normals from the brightness peak (:func:`peak_normals`), (H*W, 3)."""
    out = np.empty((n_pix, 3), F32)
    for ti in range(len(tiles)):
        t = get(ti)
        out[t.flat] = peak_normals(t.half, t.irr, t.obs, t.w)
    return out


def _best_start(bank: SliceBank, tiles: list[slice], get: Callable[[int], Tile], n_pix: int,
                channels: str) -> SearchState:
    """Each pixel's start: its brightness-peak normal (:func:`peak_normals`) or the flat
    normal, whichever its abundances (Eq. 7) fit better (one pass over the tiles)."""
    k = bank.n_exemplars
    state = SearchState(np.empty((n_pix, 3), F32), np.zeros((n_pix, k, 3), F32),
                   np.full(n_pix, np.nan, F32))
    for ti in range(len(tiles)):
        t = get(ti)
        sl = t.flat
        n_peak = np.asarray(peak_normals(t.half, t.irr, t.obs, t.w), F32)
        c_peak, cost_peak = _fit_tile(bank, t, n_peak, None, channels)
        # the brightness peak is a guess: where the flat normal fits better, start there
        n_flat = np.tile(np.array([0, 0, 1], F32), (n_peak.shape[0], 1))
        c_flat, cost_flat = _fit_tile(bank, t, n_flat, None, channels)
        use = np.isfinite(cost_flat) & ~(cost_peak <= cost_flat)
        state.normals[sl] = np.where(use[:, None], n_flat, n_peak)
        state.c[sl] = np.where(use[:, None, None], c_flat, c_peak)
        state.cost[sl] = np.where(use, cost_flat, cost_peak)
    return state


def solve(stack: AlignedStack, bank: SliceBank, valid: NDArray[np.bool_],
           opts: ReconstructOptions, strength: float, c0: NDArray[np.float32] | None = None,
           bar: ProgressBar | None = None, n0: NDArray[np.float32] | None = None,
           source: tuple[list[slice], Callable[[int], Tile]] | None = None,
           prev_cost: NDArray | None = None, wts: NDArray[np.float32] | None = None,
           blocks: int = 1) -> SearchState:
    r"""Eqs. (5)-(7) with the priors: a pixel-wise coarse-to-fine pattern search.

    Every pixel walks down the schedule on its own: at its current level it scores the
    candidate grid of Eq. (6) around its normal; if a candidate beats the current normal it
    moves there, refits its abundances (Eq. 7) and stays at the level (at most
    ``level_repeats`` moves per level), else it descends to the next, finer level.  A pixel that
    has passed the finest level is done, so later iterations only touch the pixels still moving
    (a compass search, Kolda, Lewis & Torczon 2003, SIAM Review 45(3), Sec. 3, with the paper's
    thresholds as its step sizes).  ``wts`` (8, H, W) replaces the edge-aware neighbour weights
    of :func:`neighbour_weights` (the cross-validation's stacked folds bring their own), and
    ``blocks`` > 1 splits the image into that many equal bands of rows that are separate
    problems (the stacked folds): the restarts' threshold is then each band's median cost.
    """
    h, w = stack.shape
    n_pix = h * w
    alpha, beta, mu = _weights(opts, strength)
    set_threads(opts)
    # per-tile data is kept between iterations when it fits the memory budget
    tiles, get = search_tiles(stack, valid, opts) if source is None else source
    flat = np.tile(np.array([0, 0, 1], F32), (n_pix, 1))
    best_of_two = n0 is None and opts.start == "peak" and c0 is None
    if best_of_two:
        state = _best_start(bank, tiles, get, n_pix, opts.channels)
    else:
        if n0 is None:
            n0 = _start_normals(n_pix, tiles, get) if opts.start == "peak" else flat
        c0, cost0 = _fit_tiles(bank, tiles, get, n0, c0, opts.channels, refit=c0 is None)
        state = SearchState(n0.copy(), c0, cost0)
    if beta > 0 or mu > 0:
        wts = neighbour_weights(stack, valid) if wts is None else wts
    else:
        wts = None
    l1w = bank.energy_weights()
    lev = np.zeros(n_pix, np.int16)
    lev[~np.isfinite(state.cost)] = len(opts.schedule)      # no data: nothing to search
    if prev_cost is not None:
        # a continued search: pixels that the new exemplars fit as well as the old ones at
        # their normals (relative cost change within continue_tolerance) keep them
        same = np.abs(state.cost - prev_cost) <= opts.continue_tolerance * prev_cost
        lev[same] = len(opts.schedule)
    _pattern_search((h, w), opts, state, lev, bank, tiles, get, wts, l1w, (alpha, beta, mu),
                    bar)
    # restarts for the pixels the search left badly fitted: a sharp lobe seen off its peak can
    # hold the search in a local minimum, so start again from the half vectors of the pixel's
    # brightest photos (where a sharp lobe's peak must lie) and keep the better end point
    if opts.restarts > 0 and opts.start == "peak":
        _restart(stack, valid, opts, state, bank, tiles, get, wts, l1w, (alpha, beta, mu),
                 blocks)
    return state


def _unseen_rise(bank: SliceBank, t: Tile, normals: NDArray) -> NDArray[np.float32]:
    """(P, K) how much each exemplar's slice rises between the smallest theta_h a pixel saw
    (at its normal) and theta_h = 0, at the pixel's mean theta_d (RGB mean)."""
    ch = np.where(t.w > 0, np.einsum("pqi,pi->pq", t.half, normals), -1.0)
    th_min = np.arccos(np.clip(ch.max(axis=1), -1, 1))
    peak = bank.eval(np.zeros_like(th_min), t.td_mean).mean(-1)
    edge = bank.eval(th_min, t.td_mean).mean(-1)
    return (peak / np.maximum(edge, 1e-30)).astype(F32)


def prune_unseen_peaks(bank: SliceBank, opts: ReconstructOptions, state: SearchState,
                        source: tuple[list[slice], Callable[[int], Tile]]) -> None:
    r"""Drop exemplars whose lobe lies where a pixel never looked, unless its photos need them.

    An exemplar whose slice rises by more than ``unseen_rise`` between the smallest
    :math:`\theta_h` a pixel saw and :math:`\theta_h = 0` (at the pixel's mean
    :math:`\theta_d`) is *eligible*; eligible exemplars are removed one at a time (the one whose
    removal costs least first, the others refitted) while the residual grows by less than
    ``unseen_tolerance`` (:func:`uvbrdf.svbrdf.kernel.prune_at`).  Such a share is pinned
    down only by the tail of its lobe, so the collocated photos hardly see it, but it
    dominates any view that meets the peak: a pixel of plastic can take a share of a chrome
    mirror whose peak it never saw, and a novel view toward that peak then shows the mirror
    (the captures this was measured on: docs/reconstruction_notes.md, "Pruning").  Normals are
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


def refine(bank: SliceBank, opts: ReconstructOptions, state: SearchState,
            source: tuple[list[slice], Callable[[int], Tile]]) -> None:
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


def _one_tile(t: Tile) -> Callable[[int], Tile]:
    """The data source of a search over the one tile ``t``."""
    return lambda _: t


def search_tiles(stack: AlignedStack, valid: NDArray[np.bool_], opts: ReconstructOptions
                  ) -> tuple[list[slice], Callable[[int], Tile]]:
    """The search's tiles and their data source (shared by the solves of one reconstruction)."""
    tiles = row_tiles(stack, 3, opts.tile_elements)
    return tiles, _tile_source(stack, valid, tiles, opts.cache_bytes)


def polish(shape: tuple[int, int], bank: SliceBank, opts: ReconstructOptions, state: SearchState,
            source: tuple[list[slice], Callable[[int], Tile]], record: bool = True
            ) -> list[TileRun]:
    r"""The last ``polish_levels`` levels of the schedule again, every candidate with its own
    NNLS fit of the abundances (variable projection, Golub & Pereyra 1973, SIAM J. Numer. Anal.
    10(2)).

    The scale-refit search scores a candidate with the pixel's current BRDF, so a mixture whose
    minor exemplar is a sharp lobe can hold a tilted normal: the sharp share explains the
    brightest photos at the wrong normal and would overshoot at the right one.  With a refit
    per candidate the share can shrink as the normal moves (chapter 04 compares a capture with
    and without this step and :func:`prune_unseen_peaks`).
    Only mixtures are polished (for one exemplar the scale refit
    already is the NNLS fit over the support) that use an exemplar still rising by more than
    ``polish_rise`` beyond the pixel's smallest observed half-angle (:func:`_unseen_rise`):
    elsewhere the polish cannot move a share, so polishing every pixel costs time for the
    same result (docs/reconstruction_notes.md, "Refinement of the grid's end point").  The
    per-candidate fits use the exemplars the pixel's fit uses (a share can shrink to zero; a
    pixel that moves is refitted on all of them, so an exemplar can still enter), as the
    refinement's Jacobian does.  Updates ``state`` in place; returns the search's per-tile
    records (:func:`_pattern_search`).
    """
    n_lev = len(opts.schedule)
    lev = np.full(state.cost.shape[0], n_lev, np.int16)
    for ti in range(len(source[0])):
        t = source[1](ti)
        sl = t.flat
        used = state.c[sl].sum(axis=-1) > 0
        mixed = np.count_nonzero(used, axis=1) >= 2
        if opts.polish_rise > 0:
            n = np.ascontiguousarray(state.normals[sl], F32)
            mixed &= ((_unseen_rise(bank, t, n) > opts.polish_rise) & used).any(axis=1)
        lev[sl][np.isfinite(state.cost[sl]) & mixed] = max(0, n_lev - opts.polish_levels)
    sub = replace(opts, full_refit_levels=n_lev, hard_factor=0.0)
    return _pattern_search(shape, sub, state, lev, bank, source[0], source[1], None,
                           bank.energy_weights(), (0.0, 0.0, 0.0), record=record,
                           vp_support=True)


def _pattern_search(shape: tuple[int, int], opts: ReconstructOptions, state: SearchState,
                    lev: NDArray[np.int16], bank: SliceBank, tiles: list[slice],
                    get: Callable[[int], Tile], wts: NDArray | None, l1w: NDArray,
                    weights: tuple[float, float, float], bar: ProgressBar | None = None,
                    by_tile: bool | None = None, record: bool = True,
                    vp_support: bool = False) -> list[TileRun]:
    """The pixel-wise schedule of :func:`solve` for the pixels with ``lev < len(schedule)``
    of an image of ``shape`` (H, W) (updates ``state`` in place).

    ``by_tile`` walks each tile through all its iterations before the next (None: whenever the
    pixels are independent problems, which gives the same steps and results as iteration by
    iteration over all tiles).  Walked by tile, the per-tile records of its iterations are
    returned, and appended to ``state.history`` (:func:`record_runs`) when ``record``.
    ``vp_support``: the per-candidate fits of the variable projection use the exemplars each
    pixel's fit uses (:func:`uvbrdf.svbrdf.kernel.search_step`)."""
    h, w = shape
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
    set_threads(opts)
    rep = np.zeros(n_pix, np.int16)
    # the pixels' slices, kept between steps while their abundances do not change (when they
    # fit in a quarter of the geometry cache's budget; else, walked by tile, for the tile)
    nh = bank_hjkc.shape[0]
    cache_tabs = n_pix * nh * 24 <= opts.cache_bytes / 4
    tabs = np.empty((n_pix if cache_tabs else 0, nh, 3))
    tab_ok = np.zeros(n_pix if cache_tabs else 0, bool)
    k = bank.n_exemplars
    zeros_n = np.zeros((0, 3), F32)

    def step(t: Tile, r0: int, loc: NDArray[np.int64], median_cost: float,
             nbar: NDArray | None, cbar: NDArray | None,
             cache: tuple[NDArray, NDArray] | None = None) -> NDArray[np.bool_]:
        """One candidate scan (and the update of the pixels that moved) for the active pixels
        ``loc`` of the tile starting at flat index ``r0``; returns which of them moved.
        ``cache``: the tile's own slice cache (else the image's, when it has one)."""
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
        r1 = r0 + t.obs.shape[0]
        tabs_t, ok_t = (tabs[r0:r1], tab_ok[r0:r1]) if cache is None else cache
        search_step(loc, cand, t.half, t.light, t.view, t.theta_d, t.td_mean, t.irr, t.obs,
                    t.w, t.energy, np.ascontiguousarray(state.c[gi]), state.cost[gi],
                    bank_hjkc,
                    bank.grid.n_theta_d, hard, tabs_t, ok_t,
                    float(alpha), float(beta),
                    zeros_n if nbar is None else np.ascontiguousarray(nbar[gi], F32),
                    float(mu), np.ascontiguousarray(state.c[gi] if cbar is None
                                                    else cbar[gi], F32),
                    cbar is not None, float(opts.l1), l1w, opts.channels == "gain",
                    int(opts.gain_alternations), opts.refit == "scale", vp_support, *outs)
        state.normals[gi] = outs[0]
        state.c[gi] = outs[1]
        state.cost[gi] = np.where(t.energy[loc] > 0, outs[2], np.nan)
        return outs[3]

    def descend(sl: slice, active0: NDArray[np.bool_], moved: NDArray[np.bool_]) -> int:
        """The pixel-wise schedule on the pixels ``sl``: a pixel that moved stays at its level
        (a bounded number of times), one that did not descends to the next, finer level."""
        stay = active0 & moved & (rep[sl] + 1 < opts.level_repeats)
        down = active0 & ~stay
        rep[sl][stay] += 1
        rep[sl][down] = 0
        lev[sl][down] += 1
        return int(down.sum())

    def bounds(rows: slice) -> tuple[int, int]:
        return (rows.start or 0) * w, min(h, rows.stop) * w

    def median() -> float:
        # only the hard-pixel test of full_refit_levels (with hard_factor 0 every pixel with
        # a positive cost is hard, whatever the median)
        if opts.full_refit_levels > 0 and opts.hard_factor == 0:
            return 0.0
        finite = np.isfinite(state.cost)
        if opts.full_refit_levels > 0 and finite.any():
            return float(np.median(state.cost[finite]))
        return float("nan")

    independent = wts is None and (opts.full_refit_levels == 0 or opts.hard_factor == 0)
    if by_tile and not independent:
        raise ValueError("_pattern_search: by_tile needs independent pixels (no neighbour "
                         "weights, no median-relative hard-pixel test)")
    if independent if by_tile is None else by_tile:
        # pixels are independent problems (no neighbourhood terms; the hard-pixel test needs
        # no changing median): walk each tile through all its iterations before the next, so
        # that its per-pixel geometry is computed once per search, not once per iteration
        # (the same steps and results; a large capture's geometry does not fit the cache)
        median_cost = median()
        def run_tile(ti: int) -> TileRun:
            r0, r1 = bounds(tiles[ti])
            sl = slice(r0, r1)
            per_it: list[tuple[int, int, float, float, int]] = []
            t = None
            own = None if cache_tabs else (np.empty((r1 - r0, nh, 3)), np.zeros(r1 - r0, bool))
            while len(per_it) < opts.max_iter and np.any(lev[sl] < n_lev):
                active0 = lev[sl] < n_lev
                loc = np.flatnonzero(active0)
                t = get(ti) if t is None else t
                moved = np.zeros(r1 - r0, bool)
                moved[loc] = step(t, r0, loc, median_cost, None, None, own)
                down = descend(sl, active0, moved)
                per_it.append((int(active0.sum()), int(moved.sum()), *_sums(lev[sl], n_lev,
                                                                             state.cost[sl])))
                if bar is not None:
                    bar.update(down)
            return per_it, _sums(lev[sl], n_lev, state.cost[sl])

        runs = [run_tile(ti) for ti in range(len(tiles))]
        if record:
            record_runs(state, runs, n_pix)
        return runs

    it = 0
    while it < opts.max_iter and np.any(lev < n_lev):
        nbar = cbar = None
        if wts is not None:
            nb = _neighbour_mean(state.normals.reshape(h, w, 3), wts).reshape(n_pix, 3)
            nbar = nb / np.maximum(np.linalg.norm(nb, axis=-1, keepdims=True), 1e-12)
            cbar = _neighbour_mean(state.c.reshape(h, w, -1, 3), wts).reshape(state.c.shape)
        active0 = lev < n_lev
        moved = np.zeros(n_pix, bool)
        median_cost = median()
        for ti, rows in enumerate(tiles):
            r0, r1 = bounds(rows)
            loc = np.flatnonzero(active0[r0:r1])
            if loc.size == 0:
                continue
            moved[r0 + loc] = step(get(ti), r0, loc, median_cost, nbar, cbar)
        down = descend(slice(None), active0, moved)
        it += 1
        if record:
            finite = np.isfinite(state.cost)
            state.history.append({
                "iteration": it, "active": float(active0.mean()), "moved": float(moved.mean()),
                "mean_level": float(np.minimum(lev, n_lev - 1).mean()),
                "mean_cost": float(state.cost[finite].mean()) if finite.any() else float("nan")})
        if bar is not None:
            bar.update(down)
    return []


#: one tile's walk through a search: per iteration (active, moved, summed level, summed
#: cost, finite costs), and the tile's sums at its end
TileRun = tuple[list[tuple[int, int, float, float, int]], tuple[float, float, int]]


def record_runs(state: SearchState, runs: list[TileRun], n_pix: int) -> None:
    """Append the iterations of a search walked tile by tile to ``state.history`` (the same
    records as iteration by iteration over all tiles)."""
    n_it = max((len(r[0]) for r in runs), default=0)
    for i in range(n_it):
        rec = [r[0][i] if i < len(r[0]) else (0, 0, *r[1]) for r in runs]
        tot = np.array(rec, dtype=np.float64).sum(axis=0)
        state.history.append({
            "iteration": i + 1, "active": float(tot[0] / n_pix),
            "moved": float(tot[1] / n_pix), "mean_level": float(tot[2] / n_pix),
            "mean_cost": float(tot[3] / tot[4]) if tot[4] > 0 else float("nan")})


def _sums(lev: NDArray[np.int16], n_lev: int, cost: NDArray) -> tuple[float, float, int]:
    """Summed level (capped at the finest), summed finite cost and its count: one tile's share
    of a search iteration's history."""
    finite = np.isfinite(cost)
    return (float(np.minimum(lev, n_lev - 1).sum()), float(cost[finite].sum(dtype=np.float64)),
            int(finite.sum()))


#: hard pixels whose per-photo data a restart holds at once (about 9 KB each with 100 photos)
_RESTART_CHUNK = 65_536


def _restart(stack: AlignedStack, valid: NDArray[np.bool_], opts: ReconstructOptions,
             state: SearchState, bank: SliceBank, tiles: list[slice], get: Callable[[int], Tile],
             wts: NDArray | None, l1w: NDArray, weights: tuple[float, float, float],
             blocks: int = 1) -> None:
    h, w = stack.shape
    n_lev = len(opts.schedule)
    finite = np.isfinite(state.cost)
    if not finite.any():
        return
    # the median cost of each band of rows that is its own problem (one band: the image)
    med = np.full(h * w, np.nan)
    for b in range(max(1, blocks)):
        sl = slice(b * h // blocks * w, (b + 1) * h // blocks * w) if blocks > 1 else slice(None)
        if finite[sl].any():
            med[sl] = float(np.median(state.cost[sl][finite[sl]]))
    hard = np.flatnonzero(finite & (state.cost > opts.restart_factor * med))
    if hard.size == 0:
        return
    # the restart is the exploration: no variable projection inside it (as accurate, and
    # faster: docs/reconstruction_notes.md, "Restarts").  The tries stop
    # ``restart_finish_levels`` before the end of the schedule; only a try that beats the
    # pixel's end point there walks the finest levels
    # (distinct basins differ by far more than those levels gain)
    start = min(opts.restart_level, n_lev - 1)
    # with few photos (or priors) every try walks all levels: there the coarse levels' cost
    # does not rank the tries (docs/reconstruction_notes.md, "Restarts")
    few = stack.n_photos <= opts.loo_max or any(wt > 0 for wt in weights)
    finish = 0 if few else max(opts.restart_finish_levels, 0)
    stop = max(start + 1, n_lev - finish)
    sub = replace(opts, max_iter=min(opts.max_iter, 24), full_refit_levels=0,
                  schedule=opts.schedule[:stop])
    won = 0
    if wts is None:
        # independent pixels: each chunk of hard pixels is its own problem, its per-photo data
        # computed once for all its tries (not the data of every tile that holds one)
        for a in range(0, hard.size, _RESTART_CHUNK):
            idx = hard[a:a + _RESTART_CHUNK]
            t = pixel_data(stack, valid, idx)
            part = SearchState(state.normals[idx], state.c[idx], state.cost[idx])
            won += _tries(opts, sub, part, np.arange(idx.size), (1, idx.size), [t], bank,
                          [slice(0, 1)], _one_tile(t), None, l1w, weights, start, stop)
            state.normals[idx], state.c[idx], state.cost[idx] = part.normals, part.c, part.cost
            del t, part
    else:
        # each try's start from the half vectors of the pixel's brightest photos, computed in
        # chunks of hard pixels (their data is not held all at once)
        ts = [pixel_data(stack, valid, hard[a:a + _RESTART_CHUNK])
              for a in range(0, hard.size, _RESTART_CHUNK)]
        won = _tries(opts, sub, state, hard, (h, w), ts, bank, tiles, get, wts, l1w, weights,
                     start, stop)
    state.history.append({"iteration": len(state.history) + 1, "restarted": float(hard.size),
                          "won": float(won), "mean_cost": float(np.nanmean(state.cost))})


def _tries(opts: ReconstructOptions, sub: ReconstructOptions, state: SearchState,
           hard: NDArray[np.int64], shape: tuple[int, int], data: list[Tile],
           bank: SliceBank, tiles: list[slice], get: Callable[[int], Tile],
           wts: NDArray | None, l1w: NDArray, weights: tuple[float, float, float],
           start: int, stop: int) -> int:
    """The restarts of the pixels ``hard`` of ``state`` (an image of ``shape``): a search with
    the options ``sub`` from each of their ``opts.restarts`` brightest half vectors (``data``:
    their per-photo data, in chunks in the order of ``hard``), the best end point kept and,
    where a try won, walked through the finest levels.  Returns how many pixels a try won."""
    h, w = shape
    n_lev = len(opts.schedule)
    alpha = weights[0]

    def total(n: NDArray, c: NDArray) -> NDArray:
        return c + alpha * np.arccos(np.clip(n[:, 2], -1, 1))

    best_n = state.normals[hard].copy()
    best_c = state.c[hard].copy()
    best_cost = state.cost[hard].copy()
    won = np.zeros(hard.size, bool)
    # each try's start: a bright half vector and the abundances fitted there
    tries, fits = [], []
    for t in data:
        n_t = _bright_half_vectors(t, opts.restarts)                      # (R, chunk, 3)
        tries.append(n_t)
        fits.append([_fit_tile(bank, t, n, None, opts.channels) for n in n_t])
    for r, n_try in enumerate(np.concatenate(tries, axis=1)):          # (R, P_hard, 3)
        state.normals[hard] = n_try
        state.c[hard] = np.concatenate([f[r][0] for f in fits])
        state.cost[hard] = np.concatenate([f[r][1] for f in fits])
        lev = np.full(h * w, stop, np.int16)
        lev[hard] = start
        _pattern_search(shape, sub, state, lev, bank, tiles, get, wts, l1w, weights,
                        record=False)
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
        _pattern_search(shape, replace(opts, full_refit_levels=0), state, lev, bank, tiles, get,
                        wts, l1w, weights, record=False)
    return int(won.sum())


def pixel_data(stack: AlignedStack, valid: NDArray[np.bool_], pix: NDArray[np.int64]) -> Tile:
    """Per-pixel data (like a tile) at scattered flat pixel indices."""
    rr, cc = np.divmod(pix, stack.shape[1])
    return tile_data(pixel_sample(stack, rr, cc), slice(None), valid[:, rr, cc][:, None])


def _bright_half_vectors(t: Tile, n: int) -> NDArray[np.float32]:
    """Half vectors of each pixel's ``n`` brightest photos (radiance per unit irradiance)."""
    y = np.where(t.w > 0, t.obs.sum(-1) / np.maximum(t.irr.sum(-1), 1e-30), -np.inf)
    order = np.argsort(-y, axis=1)[:, :n]
    hv = np.take_along_axis(t.half, order[..., None], axis=1)                  # P, n, 3
    return np.ascontiguousarray(np.moveaxis(hv, 1, 0))


def predict_intensities(stack: AlignedStack, bank: SliceBank, normals: NDArray, c: NDArray,
             tiles: list[slice]) -> NDArray[np.float32]:
    """Predicted intensities (Q, H, W, 3) with the slice model (near-collocated photos)."""
    h, w = stack.shape
    out = np.zeros((stack.n_photos, h * w, 3), F32)
    valid = np.ones((stack.n_photos, h, w), bool)
    for rows in tiles:
        t = tile_data(stack, rows, valid)
        b = tile_design(normals[t.flat], bank, t.half, t.light, t.view, t.theta_d, t.irr)
        out[:, t.flat] = np.moveaxis(np.einsum("pqkc,pkc->pqc", b, c[t.flat]), 0, 1)
    return out.reshape(stack.n_photos, h, w, 3)


def in_sample_sums(stack: AlignedStack, bank: SliceBank, t: Tile, normals: NDArray,
                    c: NDArray) -> tuple[float, float]:
    r"""One tile's share of the relative RMSE :math:`\sqrt{\sum (\hat I-I)^2 / \sum I^2}` of the
    fit over every pixel and photo whose observation is finite, masked (clipped, dark) ones
    included (what :func:`~uvbrdf.common.metrics.relative_rmse` of :func:`predict_intensities`
    against the stack gives): summed squared residual and summed squared observation."""
    q = stack.n_photos
    p = t.obs.shape[0]
    num, den = np.empty(p), np.empty(p)
    residual_sums(np.ascontiguousarray(normals[t.flat], F32), t.half, t.light, t.view,
                  t.theta_d, t.irr, np.ascontiguousarray(c[t.flat], F32), bank.hjkc(),
                  bank.grid.n_theta_d,
                  np.ascontiguousarray(stack.intensities[:, t.rows].reshape(q, p, 3)), num, den)
    return float(num.sum()), float(den.sum())
