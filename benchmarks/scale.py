"""Benchmarks of the reconstruction at scale (Sec. 4): big maps, few photos, the kernel's FLOP rate.

Sections (each also written to ``benchmarks/results/scale.json``, with the fixed reference of
:func:`_common.reference_seconds` timed in the same run, the load average and the CPU model):

* ``kernel``: the floating-point operations of the candidate scoring loop of
  :mod:`uvbrdf.svbrdf.kernel` (counted from the code: :func:`score_flops`,
  :func:`variable_projection_flops`), this machine's achievable peak (a large float32 matmul
  through numpy's BLAS, one and two threads, each in its own process) and the rate
  :func:`uvbrdf.svbrdf.kernel.score_at` achieves on a simulated capture's pixels (GFLOP/s and
  the fraction of the peak);
* ``large``: :func:`uvbrdf.svbrdf.pipeline.reconstruct` with its defaults on a simulated
  ``--size`` x ``--size`` x ``--photos`` capture (1024 x 1024 x 100; the stack simulated once
  and cached under ``UVBRDF_CACHE_DIR``), in a child process: seconds per stage, pixels per
  second, the child's peak RSS (``ru_maxrss``), normal error against the simulator's truth;
* ``dask``: the tiled reconstruction (:func:`uvbrdf.svbrdf.tiled.reconstruct_tiled`) with 1 and
  2 dask workers and in this process at the same thread count: the 2 / 1 ratio and the
  scheduler's overhead;
* ``few``: the same defaults on a 256 x 256 x 9 capture (the few-photo regime: the
  leave-one-photo-out cross-validation of the model size and prior strength), seconds per stage
  and the model chosen, also in a child process.

Usage::

    python benchmarks/scale.py                 # all sections at full size
    python benchmarks/scale.py --quick         # everything at small size (a test runs this)
    python benchmarks/scale.py --only kernel few
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # the sibling _common, also when imported or run with -m
from _common import (  # noqa: E402
    cpu_model,
    load_average,
    machine_info,
    reference_seconds,
    write_json,
)

RESULTS = HERE / "results" / "scale.json"


# ------------------------------------------------------------------------------------------------
# arithmetic of the search kernel
# ------------------------------------------------------------------------------------------------
#: Floating-point operations of one photo's geometry at one candidate normal,
#: ``kernel._photo_at``: three dot products (3 x 5), the arccos of Abramowitz & Stegun 4.4.46
#: (1 - |x|, a square root, the degree-7 Horner polynomial 14, the product: 17) and the theta_h
#: node (divide, square root, scale, fraction: 4).  Comparisons and clamps are not counted.
PHOTO_GEOMETRY_FLOPS = 15 + 17 + 4

#: ``kernel._score_one``'s per-photo accumulation: the pixel slice interpolated in three
#: channels (3 x 3), the squared shading (1), the cross terms sh a w E y (3 x 3) and the squared
#: terms sh^2 a^2 w E^2 (3 x 4).
SCORE_ACCUMULATE_FLOPS = 9 + 1 + 9 + 12


def score_flops(n_photos: int, n_candidates: int, n_exemplars: int, n_theta_h: int) -> int:
    """Floating-point operations of :func:`uvbrdf.svbrdf.kernel.score_at` for one pixel.

    The default (scale-refit) scoring of Eq. (6) first collapses the pixel's BRDF
    :math:`\\hat D \\mathbf c_p` into one slice along theta_h (``_pixel_table``: 4 operations per
    node, exemplar and channel), then scores every candidate with
    ``PHOTO_GEOMETRY_FLOPS + SCORE_ACCUMULATE_FLOPS`` = 67 operations per photo (independent of
    the number of exemplars K: per candidate x photo x exemplar x channel that is 67 / (3 K),
    2.2 at K = 10) and a per-channel scale refit (3 x 4).  ``_score_prep``'s per-photo weights
    (3 x 7) are paid once per pixel.

    Examples
    --------
    >>> score_flops(n_photos=100, n_candidates=1, n_exemplars=10, n_theta_h=90)
    19612
    >>> score_flops(100, 65, 10, 90) - score_flops(100, 64, 10, 90)
    6712
    """
    per_candidate = n_photos * (PHOTO_GEOMETRY_FLOPS + SCORE_ACCUMULATE_FLOPS) + 3 * 4
    setup = n_theta_h * n_exemplars * 3 * 4 + n_photos * 3 * 7
    return int(setup + n_candidates * per_candidate)


def variable_projection_flops(n_photos: int, n_exemplars: int) -> int:
    """Floating-point operations of one candidate of the variable-projection path of
    ``kernel.search_step`` (hard pixels, the polish): the design ``_design_td`` (4 per photo,
    exemplar and channel) after the photo geometry, the float32 normal equations ``_grams32``
    (per channel and exemplar a: Q for the weights, 2 Q for the right-hand side, 2 Q per
    exemplar b >= a), and the residual ``_cost`` (2 per photo, exemplar and channel, 3 per
    photo and channel); the small NNLS on the K x K system is not counted.  Per candidate x
    photo x exemplar x channel that is about K + 10 operations.

    >>> variable_projection_flops(100, 10)
    64500
    """
    q, k = n_photos, n_exemplars
    design = q * PHOTO_GEOMETRY_FLOPS + 4 * q * k * 3
    grams = 3 * sum(3 * q + 2 * q * (k - a) for a in range(k))
    cost = 3 * (2 * q * k + 3 * q)
    return int(design + grams + cost)


_PEAK_CODE = """
import sys, time, numpy as np
n = int(sys.argv[1])
a = np.random.default_rng(0).random((n, n), dtype=np.float32)
b = np.random.default_rng(1).random((n, n), dtype=np.float32)
a @ b
best = 1e30
for _ in range(int(sys.argv[2])):
    t0 = time.perf_counter(); a @ b; best = min(best, time.perf_counter() - t0)
print(2.0 * n ** 3 / best / 1e9)
"""


def matmul_peak_gflops(threads: int, n: int = 2048, repeat: int = 5) -> float:
    """The achievable float32 rate: a square ``n`` matmul through numpy's BLAS with ``threads``
    threads (its own process, so the thread count holds), the fastest of ``repeat``, GFLOP/s."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS=str(threads), OMP_NUM_THREADS=str(threads),
               MKL_NUM_THREADS=str(threads))
    out = subprocess.run([sys.executable, "-c", _PEAK_CODE, str(n), str(repeat)], env=env,
                         capture_output=True, text=True, check=True)
    return round(float(out.stdout.strip()), 2)


def kernel_section(size: int, photos: int, n_cand: int, repeat: int, peak_n: int) -> dict:
    """Achieved GFLOP/s of the compiled candidate scoring against the matmul peak."""
    import numba

    from uvbrdf.capture.scene import make_scene
    from uvbrdf.capture.simulate import simulate_rectified_stack
    from uvbrdf.capture.stack import capture_theta_d_max
    from uvbrdf.library.core import load_library
    from uvbrdf.svbrdf.kernel import score_at
    from uvbrdf.svbrdf.search import slice_bank
    from uvbrdf.svbrdf.solver import _fit_tile, _tile_data

    lib = load_library("synthetic", "medium", progress=False)
    scene = make_scene("default", lib, size_mm=100, resolution=size, seed=0)
    stack, _ = simulate_rectified_stack(lib, scene, n_photos=photos, noise=0.01, seed=0)
    # ten materials of the scene's library as the exemplars (the scoring does not depend on
    # which: the pixel's slice is collapsed over them first)
    k = 10
    bank = slice_bank(np.ascontiguousarray(lib.table[:: max(1, len(lib.names) // k)][:k]),
                      lib.grid, capture_theta_d_max(stack))
    t = _tile_data(stack, slice(None), stack.valid)
    p = t.obs.shape[0]
    flat = np.tile(np.array([0, 0, 1], np.float32), (p, 1))
    c, _ = _fit_tile(bank, t, flat, None, "gain")
    rng = np.random.default_rng(0)
    cand = flat[:, None, :] + rng.normal(0, 0.05, (p, n_cand, 3)).astype(np.float32)
    cand /= np.linalg.norm(cand, axis=-1, keepdims=True)
    cand = np.ascontiguousarray(cand, np.float32)
    out = np.empty((p, n_cand), np.float32)
    hjkc = bank.hjkc()
    res: dict[str, Any] = {"pixels": p, "photos": photos, "candidates": n_cand,
                           "exemplars": k, "theta_h_nodes": int(hjkc.shape[0])}
    flops = p * score_flops(photos, n_cand, k, int(hjkc.shape[0]))
    for threads in (1, 2):
        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        score_at(cand, t.half, t.light, t.view, t.td_mean, t.irr, t.obs, t.w, c, hjkc,
                 bank.grid.n_theta_d, True, out)                     # compiled, warm
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            score_at(cand, t.half, t.light, t.view, t.td_mean, t.irr, t.obs, t.w, c, hjkc,
                     bank.grid.n_theta_d, True, out)
            best = min(best, time.perf_counter() - t0)
        res[f"score_s_{threads}t"] = round(best, 4)
        res[f"achieved_gflops_{threads}t"] = round(flops / best / 1e9, 3)
        res[f"ns_per_candidate_photo_{threads}t"] = round(best / (p * n_cand * photos) * 1e9,
                                                          3)
    res["flops_per_candidate_photo"] = PHOTO_GEOMETRY_FLOPS + SCORE_ACCUMULATE_FLOPS
    res["flops_total"] = flops
    res["variable_projection_flops_per_candidate"] = variable_projection_flops(photos, k)
    for threads in (1, 2):
        res[f"peak_matmul_gflops_{threads}t"] = matmul_peak_gflops(threads, peak_n)
        res[f"fraction_of_peak_{threads}t"] = round(
            res[f"achieved_gflops_{threads}t"] / res[f"peak_matmul_gflops_{threads}t"], 4)
    return res


# ------------------------------------------------------------------------------------------------
# reconstructions in a child process (peak RSS of that run alone)
# ------------------------------------------------------------------------------------------------
def _cached_stack(size: int, photos: int, seed: int = 0):  # noqa: ANN202
    """A simulated ``size`` x ``size`` x ``photos`` stack and its true normals, cached under
    ``UVBRDF_CACHE_DIR/benchmarks``."""
    from uvbrdf.capture.scene import make_scene
    from uvbrdf.capture.simulate import simulate_rectified_stack
    from uvbrdf.capture.stack import AlignedStack
    from uvbrdf.library.core import load_library

    lib = load_library("synthetic", "medium", progress=False)
    cache = Path(os.environ.get("UVBRDF_CACHE_DIR", Path.home() / ".cache" / "uvbrdf"))
    base = cache / "benchmarks" / f"scale_{size}x{size}x{photos}_s{seed}"
    sp, gp = base.with_suffix(".stack.npz"), base.with_suffix(".normals.npy")
    t_sim = 0.0
    if sp.exists() and gp.exists():
        stack, normals = AlignedStack.load(sp), np.load(gp)
    else:
        t0 = time.perf_counter()
        scene = make_scene("default", lib, size_mm=100, resolution=size, seed=seed)
        stack, gt = simulate_rectified_stack(lib, scene, n_photos=photos, noise=0.01, seed=seed,
                                             progress=True)
        t_sim = time.perf_counter() - t0
        sp.parent.mkdir(parents=True, exist_ok=True)
        stack.save(sp)
        normals = gt.normals
        np.save(gp, normals)
    return lib, stack, normals, t_sim


def run_child(size: int, photos: int) -> dict:
    """One default reconstruction (this process): stage times, px/s, peak RSS, normal error."""
    from uvbrdf.svbrdf.pipeline import reconstruct
    from uvbrdf.svbrdf.result import angular_error

    lib, stack, normals, t_sim = _cached_stack(size, photos)
    rss_in = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    t0, c0 = time.perf_counter(), time.process_time()
    r = reconstruct(stack, lib, progress=True)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    err = np.degrees(angular_error(r.normals, normals))
    h, w = stack.shape
    out = {"width": w, "height": h, "photos": stack.n_photos, "simulate_s": round(t_sim, 1),
           "seconds": round(wall, 2), "cpu_seconds": round(cpu, 2),
           "pixels_per_s": round(h * w / wall, 1),
           "timing_s": {k: round(v, 2) for k, v in r.meta["timing_s"].items()},
           "peak_rss_mib_before_reconstruct": round(rss_in, 1),
           "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
           "normal_error_deg": {"mean": round(float(err.mean()), 3),
                                "p95": round(float(np.percentile(err, 95)), 3)},
           "in_sample_error": round(float(r.meta["in_sample_error"]), 4)}
    if r.meta.get("cv"):
        cv = r.meta["cv"]
        out["cv"] = {"chosen": cv["chosen"], "folds": cv["folds"],
                     "heldout_error": [round(x, 4) for x in cv["heldout_error"]]}
        out["cv_share_of_total"] = round(r.meta["timing_s"]["cv"] / r.meta["timing_s"]["total"],
                                         3)
    return out


def child_section(size: int, photos: int) -> dict:
    """:func:`run_child` in a fresh interpreter (so its peak RSS is the reconstruction's)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(HERE.parent), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", str(size),
                        str(photos)], env=env, stdout=subprocess.PIPE, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def dask_section(size: int, photos: int, tile: int, sample_side: int) -> dict:
    """Throughput of :func:`uvbrdf.svbrdf.tiled.reconstruct_tiled` with 1 and 2 dask workers
    (:func:`uvbrdf.common.tasks.connect`: local worker processes, one thread each) and in this
    process at the same thread count (no scheduler), on a cached simulated capture."""
    import tempfile

    from uvbrdf.common.tasks import connect
    from uvbrdf.svbrdf.tiled import reconstruct_tiled

    lib, stack, _, _ = _cached_stack(size, photos)
    res: dict[str, Any] = {"width": size, "height": size, "photos": photos, "tile": tile,
                           "sample_side": sample_side}
    with tempfile.TemporaryDirectory(prefix="uvbrdf-scale-") as tmp:
        for n in (1, 2):
            for mode in ("in_process", "dask"):
                with connect(n if mode == "dask" else 0) as client:
                    t0 = time.perf_counter()
                    reconstruct_tiled(stack, lib, out=Path(tmp) / f"{mode}{n}.zarr", tile=tile,
                                      sample_side=sample_side, client=client,
                                      workers=1 if mode == "dask" else n)
                    sec = time.perf_counter() - t0
                res[f"{mode}_{n}_s"] = round(sec, 2)
                res[f"{mode}_{n}_px_per_s"] = round(size * size / sec, 1)
                print(f"  {mode} {n}: {sec:.1f} s", flush=True)
    res["dask_2_over_1"] = round(res["dask_1_s"] / res["dask_2_s"], 3)
    res["in_process_2_over_1"] = round(res["in_process_1_s"] / res["in_process_2_s"], 3)
    for n in (1, 2):
        res[f"scheduler_overhead_{n}"] = round(res[f"dask_{n}_s"] / res[f"in_process_{n}_s"] - 1,
                                               3)
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="every section at small size")
    ap.add_argument("--only", nargs="*", default=None, choices=["kernel", "large", "few", "dask"])
    ap.add_argument("--size", type=int, default=1024, help="side of the large map (1024)")
    ap.add_argument("--photos", type=int, default=100, help="photos of the large map (100)")
    ap.add_argument("--dask-size", type=int, default=256,
                    help="side of the dask section's map (256: 16 tiles of 64 px, enough to "
                         "amortise each worker's start on the library and the stack)")
    ap.add_argument("--child", nargs=2, type=int, metavar=("SIZE", "PHOTOS"),
                    help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=RESULTS, help="result JSON")
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(run_child(*args.child)))
        return 0
    only = set(args.only or ["kernel", "large", "few", "dask"])
    prev = json.loads(args.out.read_text()) if args.out.exists() and not args.quick else {}
    out: dict[str, Any] = {k: v for k, v in prev.items() if k in ("kernel", "large", "few", "dask")}
    for sec in out.values():         # sections of an earlier run: that run's conditions
        sec.setdefault("conditions_before", {"reference_s": prev.get("reference_s"),
                                             "load_average": prev.get("load_average_start")})
        sec.setdefault("conditions_after", {"reference_s": prev.get("reference_s_end"),
                                            "load_average": prev.get("load_average_end")})
    out.update({"machine": dict(machine_info(), cpu=cpu_model()), "quick": args.quick,
                "load_average_start": load_average(), "reference_s": reference_seconds()})
    print(f"reference {out['reference_s']:.3f} s, load {out['load_average_start']}", flush=True)
    # each section also records the reference and the load around it (sections kept from an
    # earlier run keep theirs)
    def conditions() -> dict[str, Any]:
        return {"reference_s": reference_seconds(), "load_average": load_average()}

    if "kernel" in only:
        before = conditions()
        out["kernel"] = kernel_section(24 if args.quick else 96, 12 if args.quick else 100,
                                       8 if args.quick else 64, 2 if args.quick else 5,
                                       256 if args.quick else 2048)
        out["kernel"].update(conditions_before=before, conditions_after=conditions())
        k = out["kernel"]
        print(f"kernel: {k['achieved_gflops_2t']:.2f} GFLOP/s on 2 threads, "
              f"{100 * k['fraction_of_peak_2t']:.1f} % of the matmul peak "
              f"{k['peak_matmul_gflops_2t']:.1f}", flush=True)
    if "large" in only:
        size, photos = (48, 16) if args.quick else (args.size, args.photos)
        before = conditions()
        out["large"] = dict(child_section(size, photos), target_s=180, target_rss_gib=6,
                            conditions_before=before, conditions_after=conditions())
        lg = out["large"]
        print(f"large {size}^2 x {photos}: {lg['seconds']:.1f} s, {lg['pixels_per_s']:.0f} px/s, "
              f"peak RSS {lg['peak_rss_mib'] / 1024:.2f} GiB", flush=True)
    if "few" in only:
        before = conditions()
        out["few"] = dict(child_section(48 if args.quick else 256, 9), target_s=20,
                          conditions_before=before, conditions_after=conditions())
        fw = out["few"]
        print(f"few-photo: {fw['seconds']:.1f} s ({fw['timing_s']}), chosen "
              f"{fw.get('cv', {}).get('chosen')}", flush=True)
    if "dask" in only:
        before = conditions()
        dask_args = (32, 12, 16, 16) if args.quick else (args.dask_size, 100, 64, 64)
        out["dask"] = dict(dask_section(*dask_args),
                           target_overhead=0.10, conditions_before=before,
                           conditions_after=conditions())
        dk = out["dask"]
        print(f"dask: 2 / 1 workers {dk['dask_2_over_1']:.2f}x, scheduler overhead "
              f"{100 * dk['scheduler_overhead_1']:.0f} % (1) {100 * dk['scheduler_overhead_2']:.0f}"
              " % (2)", flush=True)
    out["load_average_end"] = load_average()
    out["reference_s_end"] = reference_seconds()
    out["not_measured"] = {
        "end_to_end_4032x3024": "not run: the photo simulator has no fast path for big frames"}
    print(f"wrote {write_json(args.out, out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
