"""Benchmark of Sec. 4's reconstruction: a 256 x 256 x 100-photo simulated capture, full schedule.

Reports seconds, pixels per second and peak memory of :func:`uvbrdf.svbrdf.pipeline.reconstruct`,
and
the speed-up against a straightforward per-pixel reference (loops over pixels, iterations and
candidates, ``scipy.optimize.nnls`` per channel for every candidate) run on the same crop.
Writes ``benchmarks/results/reconstruct.json``.

Every timing is the fastest of several runs (timeit's convention: the slower ones measure the
machine's other work; on the shared 2-core machine single runs scattered by +-20 %).

Usage: ``python benchmarks/reconstruct.py [--size 256] [--photos 100] [--crop 16] [--repeat 2]``
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import nnls

from uvbrdf.capture.simulator.scene import make_scene
from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
from uvbrdf.capture.stack import capture_theta_d_max, crop_stack
from uvbrdf.common.metrics import angular_error
from uvbrdf.library.core import load_library
from uvbrdf.svbrdf.options import ReconstructOptions
from uvbrdf.svbrdf.pipeline import reconstruct
from uvbrdf.svbrdf.search import PAPER_SCHEDULE, candidate_normals, design_matrix, slice_bank
from uvbrdf.svbrdf.solver import refine, search_tiles, solve, tile_data

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, peak_rss_mib, write_json  # noqa: E402


def reference_pixel_loop(stack, table, grid, opts: ReconstructOptions) -> np.ndarray:
    """Straightforward Sec. 4: every pixel, every level, every candidate, scipy NNLS per channel."""
    bank = slice_bank(table, grid, capture_theta_d_max(stack))
    t = tile_data(stack, slice(None), stack.valid)
    normals = np.tile(np.array([0, 0, 1], np.float32), (t.obs.shape[0], 1))
    for p in range(t.obs.shape[0]):
        n = normals[p:p + 1]
        for level in opts.schedule:
            cand = candidate_normals(n, level)[0]
            best, best_cost = n[0], np.inf
            for cn in cand:
                b = design_matrix(cn[None], bank, t.half[p:p + 1], t.light[p:p + 1],
                                  t.view[p:p + 1], t.theta_d[p:p + 1], t.irr[p:p + 1])[0]
                sw = np.sqrt(t.w[p])[:, None]
                cost = 0.0
                for ch in range(3):
                    _, r = nnls((b[:, :, ch] * sw).astype(np.float64),
                                (t.obs[p, :, ch] * sw[:, 0]).astype(np.float64))
                    cost += r * r
                if cost < best_cost:
                    best, best_cost = cn, cost
            n = best[None]
        normals[p] = n[0]
    return normals


def _best_of(n: int, fn) -> float:
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--photos", type=int, default=100)
    ap.add_argument("--crop", type=int, default=16, help="crop side for the reference comparison")
    ap.add_argument("--workers", type=int, default=2, help="threads over tiles (default 2)")
    ap.add_argument("--repeat", type=int, default=2,
                    help="full reconstructions timed, the fastest reported (default 2)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "reconstruct.json"))
    args = ap.parse_args(argv)

    lib = load_library("synthetic", "medium", progress=False)
    scene = make_scene("default", lib, size_mm=100, resolution=args.size, seed=0)
    t0 = time.perf_counter()
    stack, gt = simulate_rectified_stack(lib, scene, n_photos=args.photos, noise=0.01, seed=0)
    t_sim = time.perf_counter() - t0
    h, w = stack.shape
    print(f"simulated {w} x {h} x {stack.n_photos} in {t_sim:.1f} s")

    # the defaults a user gets (exemplars, reselection round, k-fold CV report, the pixel-wise
    # search over the full schedule with restarts, confidence maps)
    opts = ReconstructOptions(workers=args.workers)
    runs: list[float] = []
    for _ in range(max(1, args.repeat)):
        t0 = time.perf_counter()
        r = reconstruct(stack, lib, opts, progress=True)
        runs.append(time.perf_counter() - t0)
        if runs[-1] == min(runs):
            res = r                                     # the stage timings of the fastest run
    t_full = min(runs)
    err = np.degrees(angular_error(res.normals, gt.normals))
    print(f"reconstruct: {t_full:.1f} s, {h * w / t_full:.0f} px/s, normal error mean "
          f"{err.mean():.2f} p95 {np.percentile(err, 95):.2f} deg")

    # vectorised search vs the per-pixel reference on the same crop, same exemplars, one pass
    # through the schedule
    c = args.crop
    crop = crop_stack(stack, slice(h // 2, h // 2 + c), slice(w // 2, w // 2 + c))
    table = res.exemplar_table
    bank = slice_bank(table, res.grid, capture_theta_d_max(crop))
    # the reference's algorithm vectorised: flat start, one pass through the paper's schedule,
    # a full NNLS of the abundances for every candidate
    one_pass = ReconstructOptions(regularization=0.0, start="flat", restarts=0, level_repeats=1,
                                  schedule=PAPER_SCHEDULE, max_iter=len(PAPER_SCHEDULE),
                                  full_refit_levels=len(PAPER_SCHEDULE), hard_factor=0.0,
                                  workers=1)
    # each timed five times, the fastest kept (timeit's convention: the others measure the
    # machine's other work)
    t_vec = _best_of(5, lambda: solve(crop, bank, crop.valid, one_pass, 0.0))
    t_ref = _best_of(5, lambda: reference_pixel_loop(crop, table, res.grid, one_pass))
    # the default search (peak start, scale refit, repeats, restarts, then the
    # Levenberg-Marquardt refinement) on the same crop
    fast = replace(opts, workers=1)

    def default_search() -> None:
        state = solve(crop, bank, crop.valid, fast, 0.0)
        refine(bank, fast, state, search_tiles(crop, crop.valid, fast))

    t_fast = _best_of(5, default_search)
    t_grid = _best_of(5, lambda: solve(crop, bank, crop.valid, fast, 0.0))
    print(f"crop {c} x {c}: reference {t_ref:.2f} s, vectorised full-NNLS search {t_vec:.3f} s "
          f"({t_ref / t_vec:.0f}x), default search {t_fast:.3f} s ({t_ref / t_fast:.0f}x; its "
          f"grid search alone {t_grid:.3f} s, {t_ref / t_grid:.0f}x)")

    out = {
        "machine": machine_info(),
        "capture": {"width": w, "height": h, "photos": stack.n_photos, "noise": 0.01,
                    "simulate_s": t_sim},
        "reconstruct_s": t_full,
        "reconstruct_runs_s": runs,
        "options": {"defaults": True, "workers": args.workers},
        "pixels_per_s": h * w / t_full,
        "timing_s": res.meta["timing_s"],
        "iterations": len(res.meta["history"]),
        "peak_rss_mb": peak_rss_mib(),
        "normal_error_deg": {"mean": float(err.mean()), "p95": float(np.percentile(err, 95))},
        "in_sample_error": res.meta["in_sample_error"],
        "crop": c,
        "reference_s": t_ref,
        "vectorised_full_nnls_s": t_vec,
        "default_grid_search_only_s": t_grid,
        "speedup_grid_search_only": t_ref / t_grid,
        "vectorised_default_s": t_fast,
        "speedup_full_nnls": t_ref / t_vec,
        "speedup_default": t_ref / t_fast,
        "target": {"seconds": 30, "speedup": 50},
    }
    print(f"wrote {write_json(Path(args.out), out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
