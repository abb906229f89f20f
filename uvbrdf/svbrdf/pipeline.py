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
from collections.abc import Callable
from dataclasses import asdict, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.capture.image_formation import saturated_mask
from uvbrdf.capture.stack import AlignedStack, capture_theta_d_max, is_calibrated
from uvbrdf.common.progress import ProgressBar, progress_bar
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.dictionary import Dictionary
from uvbrdf.svbrdf.cross_validation import cross_validate, photo_folds, sub_bank
from uvbrdf.svbrdf.exemplars import select_exemplars
from uvbrdf.svbrdf.kernel import score_at
from uvbrdf.svbrdf.options import ReconstructOptions
from uvbrdf.svbrdf.result import Reconstruction
from uvbrdf.svbrdf.search import SliceBank, fit_abundances, peak_normals, slice_bank
from uvbrdf.svbrdf.solver import (
    SearchState,
    Tile,
    in_sample_sums,
    pixel_data,
    polish,
    prune_unseen_peaks,
    record_runs,
    refine,
    search_tiles,
    set_threads,
    solve,
    tile_design,
)

__all__ = ["reconstruct"]

F32 = np.float32


def _tile_maps(bank: SliceBank, state: SearchState, opts: ReconstructOptions, t: Tile,
               edges: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """One tile's confidence maps: the per-pixel theta_h histogram (photos per bin of
    ``edges``), the in-sample relative residual and a Laplace estimate of the normal's std
    (the cost's curvature over tilts of 0.5 deg)."""
    delta = np.radians(0.5)
    sl = t.flat
    n = state.normals[sl]
    cos_h = np.einsum("px,pqx->pq", n, t.half)
    th = np.arccos(np.clip(cos_h, -1, 1))
    cov = np.zeros((n.shape[0], len(edges) - 1), np.uint16)
    for b in range(len(edges) - 1):
        inb = (th >= edges[b]) & (th < edges[b + 1]) & (t.w > 0)
        cov[:, b] = inb.sum(axis=1)
    has = t.energy > 0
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
    resid = np.where(has, np.sqrt(np.maximum(cost[:, 0], 0) / e), np.nan)
    curv = (cost[:, 1] + cost[:, 2] + cost[:, 3] + cost[:, 4] - 4 * cost[:, 0]) / (
        2 * delta**2)
    nobs = 3 * t.w.sum(axis=1)
    dof = np.maximum(nobs - 3 * bank.n_exemplars - 2, np.maximum(nobs / 4, 1))
    s2 = np.maximum(cost[:, 0], 0) / dof
    with np.errstate(divide="ignore", invalid="ignore"):
        sd = np.sqrt(s2 / curv)
    sd = np.where(curv > 0, np.minimum(sd, np.pi / 2), np.pi / 2)
    return cov, resid, np.where(has, sd, np.nan)


def _finish(stack: AlignedStack, bank: SliceBank, opts: ReconstructOptions, state: SearchState,
            source: tuple[list[slice], Callable[[int], Tile]], strength: float,
            bar: ProgressBar | None = None) -> tuple[dict[str, Any], float]:
    """After the search, tile by tile (each tile's data computed once): the polish, the
    Levenberg-Marquardt refinement and the pruning (each per pixel, so the order of tiles
    does not matter), then the confidence maps (:func:`_tile_maps`) and the in-sample errors.
    Updates ``state``; returns the maps and errors, and the seconds spent on them."""
    h, w = stack.shape
    tiles, get = source
    do_polish = opts.polish_levels > 0 and strength == 0
    do_refine = opts.refine_iterations > 0 and strength == 0
    edges = np.radians(np.asarray(opts.coverage_bins_deg, dtype=np.float64))
    maps: dict[str, Any] = {"coverage": np.zeros((h * w, len(edges) - 1), np.uint16),
            "residual": np.full(h * w, np.nan, F32), "sigma": np.full(h * w, np.nan, F32),
            "edges": edges}
    energy = np.zeros(h * w)
    num = den = 0.0
    runs = []
    t_maps = 0.0
    if bar is not None:
        bar.update(max(0, bar.total - bar.n))          # the search's levels are done
        bar.total += h * w
        bar.set_description("reconstruct (polish, refinement, maps)")
    for ti in range(len(tiles)):
        t = get(ti)
        one = ([tiles[ti]], lambda _, t=t: t)
        if do_polish:
            runs += polish((h, w), bank, opts, state, one, record=False)
        if do_refine:
            refine(bank, opts, state, one)
        if opts.unseen_rise > 0:
            prune_unseen_peaks(bank, opts, state, one)
        b = time.perf_counter()
        maps["coverage"][t.flat], maps["residual"][t.flat], maps["sigma"][t.flat] = \
            _tile_maps(bank, state, opts, t, edges)
        energy[t.flat] = t.energy
        # the fit over every pixel with data, clipped and dark ones included (valid-only
        # errors flatter a capture whose highlights are clipped)
        num_t, den_t = in_sample_sums(stack, bank, t, state.normals, state.c)
        num += num_t
        den += den_t
        t_maps += time.perf_counter() - b
        if bar is not None:
            bar.update(t.obs.shape[0])
    if do_polish:
        record_runs(state, runs, h * w)
    # in-sample relative RMSE sqrt(sum_p r_p / sum_p E_p) from the per-pixel relative costs
    ok = np.isfinite(state.cost) & (energy > 0)
    e_ok = float(energy[ok].sum())
    maps["in_sample"] = float(np.sqrt(np.sum(state.cost[ok] * energy[ok]) / e_ok)) \
        if e_ok > 0 else float("nan")
    maps["in_sample_all"] = float(np.sqrt(num / den)) if den > 0 else float("nan")
    return maps, t_maps


def _as_library(library: Dictionary) -> tuple[list[str], NDArray[np.float32], Grid]:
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
    valid = stack.valid.copy()
    signal = False
    for q in range(stack.n_photos):          # one photo at a time: no full-size temporaries
        img = stack.intensities[q]
        valid[q] &= np.all(np.isfinite(img), axis=-1)
        if opts.saturation is not None:
            valid[q] &= ~saturated_mask(img, opts.saturation)
        signal = signal or bool(np.any(img[valid[q]] > 0))
    if not valid.any():
        raise UvbrdfError("reconstruct: every pixel of every photo is masked (valid is all False "
                          "or the intensities are NaN); check the alignment's validity mask")
    if not signal:
        raise UvbrdfError("reconstruct: no valid pixel has any signal (all intensities are 0); "
                          "check exposure and the flash")
    return valid


def _given_exemplars(names: list[str], given: tuple[str, ...]) -> NDArray[np.int64]:
    """Library indices of the exemplars named by ``options.exemplars``, in their order."""
    missing = [n for n in given if n not in names]
    if missing or len(given) == 0 or len(set(given)) != len(given):
        raise UvbrdfError(f"reconstruct: exemplars {list(given)} must be distinct names of the "
                          f"library (not in it: {missing}); pass names of library.names")
    pos = {n: i for i, n in enumerate(names)}
    return np.array([pos[n] for n in given], dtype=np.int64)


def reconstruct(
    stack: AlignedStack,
    library: Dictionary,
    options: ReconstructOptions | None = None,
    progress: bool = False,
    **overrides: Any,
) -> Reconstruction:
    r"""Estimate per-pixel normals and SV-BRDFs from an aligned stack (Sec. 4, Eqs. 4-7).

    Parameters
    ----------
    stack : AlignedStack
        Linear intensities, validity mask and the capture geometry.
    library : :class:`uvbrdf.library.core.Dictionary`
        The dictionary D: ``names``, ``table`` (M, grid.size, 3), ``grid``
        (:func:`uvbrdf.library.core.load_library`, or its
        :meth:`~uvbrdf.library.core.Library.subset`).  Leave the true materials out to test what the
        method is for: materials outside its dictionary.
    options : ReconstructOptions, optional
        Defaults are the paper's (K = 10, T_theta 5 -> 0.15 deg, T_phi 50 -> 1.5 deg, the last
        level left to the Levenberg-Marquardt refinement) plus the priors with cross-validated
        strength.
    progress : bool
        Progress bar.
    **overrides
        Any :class:`ReconstructOptions` field, e.g. ``k=5, regularization=0``.

    Returns
    -------
    Reconstruction

    Examples
    --------
    A simulated capture (8 x 8 pixels, 8 photos, no noise) of two materials with embossed
    relief, reconstructed with the true materials as the dictionary:

    >>> from uvbrdf.brdf.grid import Grid
    >>> from uvbrdf.brdf.models import CookTorrance, Lambert
    >>> from uvbrdf.capture.simulator.scene import make_scene
    >>> from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
    >>> from uvbrdf.library.dictionary import Library
    >>> from uvbrdf.common.metrics import angular_error
    >>> g = Grid(16, 4, 4)
    >>> mats = [Lambert(albedo=(0.6, 0.2, 0.1)), CookTorrance(rho_d=0.1, F0=0.05, m=0.2)]
    >>> table = np.stack([m.eval_angles(*g.angles()) for m in mats]).astype(np.float32)
    >>> lib = Library(["red-matte", "gloss"], table, g, ["fabric+diffuse-paint", "acrylic+plastic"])
    >>> scene = make_scene("embossed", lib, size_mm=10, resolution=8, seed=0)
    >>> stack, truth = simulate_rectified_stack(lib, scene, n_photos=8, noise=0.0, seed=0)
    >>> result = reconstruct(stack, lib, k=2, regularization=0.0)
    >>> result.normals.shape, sorted(result.exemplar_names)
    ((8, 8, 3), ['gloss', 'red-matte'])
    >>> bool(np.degrees(angular_error(result.normals, truth.normals)).mean() < 0.5)
    True
    >>> result.render(camera_position=[0, 0, 0.3], light_position=[0.05, 0, 0.3]).shape
    (8, 8, 3)
    """
    opts = replace(options) if options is not None else ReconstructOptions()
    for key, val in overrides.items():
        if not hasattr(opts, key):
            raise UvbrdfError(f"reconstruct: unknown option {key!r}")
        setattr(opts, key, val)
    opts.check()
    set_threads(opts)
    t0 = time.perf_counter()
    valid = _check_stack(stack, opts)
    names, table, grid = _as_library(library)
    h, w = stack.shape
    td_max = capture_theta_d_max(stack)
    rng = np.random.default_rng(opts.seed)

    bar = progress_bar(total=1, desc="reconstruct", show=progress, unit="step")

    n_start = None
    first: tuple[SearchState, NDArray[np.int64]] | None = None
    if opts.exemplars is not None:
        # given exemplars (e.g. the tiles of uvbrdf.svbrdf.tiled, chosen once for the sample)
        idx = _given_exemplars(names, opts.exemplars)
        bank = slice_bank(np.ascontiguousarray(table[idx], dtype=F32), grid, td_max)
        first_selection = [names[i] for i in idx]
        source = search_tiles(stack, valid, opts)
        ex_scores: dict[str, float] = {}
        ex_method = "given"
    else:
        # 1. exemplars (flat normals, whole dictionary, dense random sample of pixels)
        full_bank = slice_bank(table, grid, td_max)
        has_px = np.flatnonzero(valid.reshape(stack.n_photos, -1).any(axis=0))
        npx = min(opts.exemplar_pixels, has_px.size)
        pick = np.sort(rng.choice(has_px, size=npx, replace=False))
        ts = pixel_data(stack, valid, pick)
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
                d = tile_design(nn, full_bank, sel_h, sel_l, sel_v, sel_td, sel_irr)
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
            dsel = tile_design(flat_pick, full_bank, sel_h, sel_l, sel_v, sel_td, sel_irr)
        sel = select_exemplars(dsel, sel_obs, sel_w, k=opts.k, method=opts.exemplar_method,
                               lam=opts.exemplar_lam, names=names)
        del dsel
        idx = sel.indices
        bank = slice_bank(np.ascontiguousarray(table[idx], dtype=F32), grid, td_max)
        first_selection = [names[i] for i in idx]
        source = search_tiles(stack, valid, opts)
        rounds = opts.reselect_rounds if opts.reselect else 0
        for _ in range(rounds):
            # starting normals can still misplace the lobes of tilted pixels (sharp speculars are
            # then explained by the wrong atoms): estimate the normals, then select again with
            # them, until the exemplar set no longer changes
            if bar is not None:
                bar.total += h * w * len(opts.schedule)
                bar.set_description("reconstruct (exemplars: first search)")
            qs = solve(stack, bank, valid, opts, 0.0, bar=bar, source=source)
            first = (qs, idx.copy())
            n_start = qs.normals
            dsel = tile_design(qs.normals[pick], full_bank, sel_h, sel_l, sel_v, sel_td, sel_irr)
            sel = select_exemplars(dsel, sel_obs, sel_w, k=opts.k, method=opts.exemplar_method,
                                   lam=opts.exemplar_lam, names=names)
            del dsel
            same = set(sel.indices.tolist()) == set(idx.tolist())
            idx = sel.indices
            bank = slice_bank(np.ascontiguousarray(table[idx], dtype=F32), grid, td_max)
            if same:
                break
        del full_bank
        ex_scores = {names[i]: float(sel.scores[i]) for i in np.argsort(-sel.scores)[:20]}
        ex_method = sel.method
    ex_table = np.ascontiguousarray(table[idx], dtype=F32)
    t_ex = time.perf_counter()

    # 2-3. strength (cross-validation) and the full solve
    cv: dict[str, Any] | None = None
    if isinstance(opts.regularization, str):
        if bar is not None:
            many = stack.n_photos > opts.loo_max
            bar.total += len(opts.cv_models_many if many else opts.cv_models) * \
                len(photo_folds(stack.n_photos, opts))
            bar.set_description("reconstruct (cross-validation)")
        cv = cross_validate(stack, bank, valid, opts, bar)
        k_cv, strength = int(cv["chosen"][0]), float(cv["chosen"][1])
        if k_cv < bank.n_exemplars:      # fewer free parameters when the photos are few
            idx = idx[:k_cv]
            bank = sub_bank(bank, k_cv)
            ex_table = np.ascontiguousarray(ex_table[:k_cv])
    else:
        strength = float(opts.regularization)
    t_cv = time.perf_counter()
    if first is not None and strength == 0 and sorted(first[1].tolist()) == sorted(idx.tolist()):
        # the first search already used these exemplars without priors: it is the solution
        qs, used = first
        order = [int(np.flatnonzero(used == i)[0]) for i in idx]
        state = SearchState(qs.normals, np.ascontiguousarray(qs.c[:, order]), qs.cost, qs.history)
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
        if first is not None and final is not opts and opts.continue_tolerance > 0:
            keep = first[0].cost
        state = solve(stack, bank, valid, final, strength, bar=bar,
                       n0=n_start if first is not None else None, source=source,
                       prev_cost=keep)
    maps, t_maps = _finish(stack, bank, opts, state, source, strength, bar)
    t_solve = time.perf_counter() - t_maps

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

    # 5. confidence maps (computed tile by tile in _finish)
    cov, edges = maps["coverage"].reshape(h, w, -1), maps["edges"]
    resid, sig = maps["residual"].reshape(h, w), maps["sigma"].reshape(h, w)
    in_sample, in_sample_all = maps["in_sample"], maps["in_sample_all"]
    t_end = time.perf_counter()
    if bar is not None:
        bar.update(bar.total - bar.n)
        bar.close()
    meta = {
        "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(opts).items()
                    if k != "schedule" and not (k == "exemplars" and v is None)},
        "schedule_deg": [[float(np.degrees(lv.t_theta)), float(np.degrees(lv.t_phi)),
                          lv.n_theta, lv.n_phi] for lv in opts.schedule],
        "strength": strength,
        "cv": cv,
        "exemplar_scores": ex_scores,
        "exemplar_method": ex_method,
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
        valid_count=valid.sum(axis=0).astype(np.int16),
        meta=meta,
        capture_geometry=stack.capture_geometry.with_flash_scale(scale),
    )
