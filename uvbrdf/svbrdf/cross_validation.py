"""Cross-validation over photos of the model size and prior strength (Sec. 4, Eqs. 5-6).

:func:`cross_validate` fits every candidate model (K' <= K exemplars, the best-scored ones, and
a prior strength s) on the training photos of a strided sub-image and scores it on the held-out
photos (leave-one-photo-out for few photos, k-fold over photos otherwise); the simplest model
within one standard error of the best is chosen.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.capture.stack import AlignedStack, crop_stack, photo_subset
from uvbrdf.common.metrics import relative_rmse
from uvbrdf.common.progress import ProgressBar
from uvbrdf.svbrdf.options import ReconstructOptions
from uvbrdf.svbrdf.search import SliceBank
from uvbrdf.svbrdf.solver import initial_abundances, neighbour_weights, predict_intensities, solve

__all__ = ["cross_validate", "photo_folds", "sub_bank"]


def photo_folds(q: int, opts: ReconstructOptions) -> list[NDArray[np.int64]]:
    """The held-out photos of each fold: one photo at a time up to ``opts.loo_max`` photos,
    else ``opts.cv_folds`` interleaved folds (every ``cv_folds``-th photo).

    Examples
    --------
    >>> [f.tolist() for f in photo_folds(3, ReconstructOptions())]
    [[0], [1], [2]]
    >>> [f.tolist() for f in photo_folds(14, ReconstructOptions(cv_folds=4))][0]
    [0, 4, 8, 12]
    """
    if q <= opts.loo_max:
        return [np.array([i]) for i in range(q)]
    nf = max(2, min(opts.cv_folds, q))
    return [np.arange(f, q, nf) for f in range(nf)]


def sub_bank(bank: SliceBank, k: int) -> SliceBank:
    """The first ``k`` exemplars of ``bank`` (the best-scored ones): a model of size K' = k."""
    return SliceBank(np.ascontiguousarray(bank.values[:k]), bank.grid)


def cross_validate(stack: AlignedStack, bank: SliceBank, valid: NDArray[np.bool_],
                    opts: ReconstructOptions, bar: ProgressBar | None = None) -> dict[str, Any]:
    """Leave-one-photo-out (or k-fold over photos) CV of the model size and prior strength.

    Every candidate model (number of exemplars K' <= K, the best-scored ones, and strength s) is
    fitted on the training photos of a strided sub-image spanning the sample and scored on the
    held-out photos; the simplest model within one standard error of the best is chosen.
    Returns ``chosen`` and ``best`` ([K', s]), the ``models``, their mean ``heldout_error``,
    its standard error ``heldout_se`` and ``train_error`` per model, the number of ``folds``,
    and the sub-image (``crop`` [row, col, height, width] and ``stride``).  ``bar``: a progress
    bar advanced once per model and fold.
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
    folds = photo_folds(stack.n_photos, opts)
    cv_opts = replace(opts, max_iter=min(opts.max_iter, opts.cv_max_iter))
    # the folds' fits share one solve per model (_stacked_folds) unless the restarts would
    # treat the training sets differently (few-photo rule of the restarts, see _restart)
    few = [stack.n_photos - len(t) <= opts.loo_max for t in folds]
    if all(f == (stack.n_photos <= opts.loo_max) for f in few):
        held, train = _fit_stacked(crop, vcrop, bank, folds, models, cv_opts, bar)
    else:
        held, train = _fit_per_fold(crop, vcrop, bank, folds, models, cv_opts, bar)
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


def _fit_per_fold(crop: AlignedStack, vcrop: NDArray[np.bool_], bank: SliceBank,
                  folds: list[NDArray[np.int64]], models: list[tuple[int, float]],
                  cv_opts: ReconstructOptions, bar: ProgressBar | None = None
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Held-out and training errors (models x folds), one solve per model and fold."""
    held = np.zeros((len(models), len(folds)))
    train = np.zeros_like(held)
    for f, test in enumerate(folds):
        tr = np.setdiff1d(np.arange(crop.n_photos), test)
        sub = photo_subset(crop, tr)
        vsub = vcrop[tr]
        test_stack = photo_subset(crop, test)
        c_init: dict[int, NDArray[np.float32]] = {}
        for i, (k, s) in enumerate(models):
            b = sub_bank(bank, k)
            if k not in c_init:
                c_init[k] = initial_abundances(sub, b, vsub, [slice(None)],
                                                channels=cv_opts.channels)
            st = solve(sub, b, vsub, cv_opts, s, c0=c_init[k])
            pt = predict_intensities(test_stack, b, st.normals, st.c, [slice(None)])
            held[i, f] = relative_rmse(pt, test_stack.intensities, vcrop[test])
            pr = predict_intensities(sub, b, st.normals, st.c, [slice(None)])
            train[i, f] = relative_rmse(pr, sub.intensities, vsub)
            if bar is not None:
                bar.update(1)
    return held, train


def _stacked_folds(crop: AlignedStack, vcrop: NDArray[np.bool_], folds: list[NDArray[np.int64]]
                   ) -> tuple[AlignedStack, NDArray[np.bool_], NDArray[np.float32]]:
    """Every fold's training problem in one stack: the crop repeated once per fold along its
    rows, fold f's block with its held-out photos masked (a masked photo has weight 0 in every
    sum of the search, so the block's fit is the fit on the training photos alone), and the
    edge-aware neighbour weights of each block's training photos (zero across blocks)."""
    nf = len(folds)
    vt = np.concatenate([vcrop] * nf, axis=1)
    hc = crop.shape[0]
    wts = []
    for f, test in enumerate(folds):
        vt[test, f * hc:(f + 1) * hc] = False
        tr = np.setdiff1d(np.arange(crop.n_photos), test)
        wts.append(neighbour_weights(photo_subset(crop, tr), vcrop[tr]))
    geo = replace(crop.capture_geometry,
                  world_points=np.concatenate([crop.world_points] * nf, axis=0))
    tall = AlignedStack(np.concatenate([crop.intensities] * nf, axis=1), vt,
                        meta=dict(crop.meta), capture_geometry=geo)
    return tall, vt, np.concatenate(wts, axis=1)


def _fit_stacked(crop: AlignedStack, vcrop: NDArray[np.bool_], bank: SliceBank,
                 folds: list[NDArray[np.int64]], models: list[tuple[int, float]],
                 cv_opts: ReconstructOptions, bar: ProgressBar | None = None
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`_fit_per_fold` with all folds in one solve per model (:func:`_stacked_folds`):
    the same fits (each fold's restart threshold from its own block), without the per-solve
    overheads repeated for every fold and with every fold's pixels in one parallel pass
    (what it saves: docs/reconstruction_notes.md, "Model choice by cross-validation")."""
    tall, vt, wts = _stacked_folds(crop, vcrop, folds)
    hc = crop.shape[0]
    held = np.zeros((len(models), len(folds)))
    train = np.zeros_like(held)
    c_init: dict[int, NDArray[np.float32]] = {}
    for i, (k, s) in enumerate(models):
        b = sub_bank(bank, k)
        if k not in c_init:
            c_init[k] = initial_abundances(tall, b, vt, [slice(None)],
                                            channels=cv_opts.channels)
        st = solve(tall, b, vt, cv_opts, s, c0=c_init[k], wts=wts, blocks=len(folds))
        pred = predict_intensities(tall, b, st.normals, st.c, [slice(None)])
        for f, test in enumerate(folds):
            tr = np.setdiff1d(np.arange(crop.n_photos), test)
            blk = pred[:, f * hc:(f + 1) * hc]
            held[i, f] = relative_rmse(blk[test], crop.intensities[test], vcrop[test])
            train[i, f] = relative_rmse(blk[tr], crop.intensities[tr], vcrop[tr])
        if bar is not None:
            bar.update(len(folds))
    return held, train
