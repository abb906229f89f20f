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
  and the model chosen, also in a child process;
* ``e2e``: end to end from camera photos: ``--e2e-photos`` simulated hand-held flash photos of
  ``--e2e-photo`` pixels (100 of 4032 x 3024;
  :func:`uvbrdf.capture.simulator.simulate.simulate_capture` with its full camera renderer, rendered
  once and cached under ``UVBRDF_CACHE_DIR/benchmarks``
  as a capture directory), then, each in its own fresh interpreter so that its peak RSS is its
  own: the streamed alignment (detection, pose, rectification of the 100 mm window onto
  ``--e2e-rect`` x ``--e2e-rect`` pixels, into a chunked zarr stack), the tiled reconstruction
  from that store with the package defaults, and the surface (Poisson integration and mesh):
  seconds, CPU seconds and peak RSS per stage (target: every stage <= 8 GiB), normal error
  against the simulator's truth.  Write it to its own file with
  ``--only e2e --out benchmarks/results/scale_e2e.json``.

Usage::

    python benchmarks/scale.py                 # all sections at full size
    python benchmarks/scale.py --quick         # everything at small size (a test runs this)
    python benchmarks/scale.py --only kernel few
    python benchmarks/scale.py --only e2e --out benchmarks/results/scale_e2e.json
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

#: the sections, in the order they run
SECTIONS = ("kernel", "large", "few", "dask", "e2e")

#: the end-to-end section's stages, each in its own interpreter
E2E_STAGES = ("align", "reconstruct", "surface")


def parse_size_arg(text: str) -> tuple[int, int]:
    """``"4032x3024"`` -> (4032, 3024) (argparse type of ``--e2e-photo``)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}") from None
    return w, h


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

    from uvbrdf.capture.simulator.scene import make_scene
    from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
    from uvbrdf.capture.stack import capture_theta_d_max
    from uvbrdf.library.core import load_library
    from uvbrdf.svbrdf.kernel import score_at
    from uvbrdf.svbrdf.search import slice_bank
    from uvbrdf.svbrdf.solver import _fit_tile, tile_data

    lib = load_library("synthetic", "medium", progress=False)
    scene = make_scene("default", lib, size_mm=100, resolution=size, seed=0)
    stack, _ = simulate_rectified_stack(lib, scene, n_photos=photos, noise=0.01, seed=0)
    # ten materials of the scene's library as the exemplars (the scoring does not depend on
    # which: the pixel's slice is collapsed over them first)
    k = 10
    bank = slice_bank(np.ascontiguousarray(lib.table[:: max(1, len(lib.names) // k)][:k]),
                      lib.grid, capture_theta_d_max(stack))
    t = tile_data(stack, slice(None), stack.valid)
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
    step = search_step_section(t, bank, c, repeat)
    per_cand = res["ns_per_candidate_photo_1t"] * photos / 1e3
    step["candidate_us"] = round(per_cand, 3)
    if step["moved_fraction"] > 0:
        step["move_us"] = round((step["grid_step_us"] - step["setup_and_one_candidate_us"]
                                 - 7 * per_cand) / step["moved_fraction"], 3)
    res["search_step"] = step
    res["flops_per_candidate_photo"] = PHOTO_GEOMETRY_FLOPS + SCORE_ACCUMULATE_FLOPS
    res["flops_total"] = flops
    res["variable_projection_flops_per_candidate"] = variable_projection_flops(photos, k)
    for threads in (1, 2):
        res[f"peak_matmul_gflops_{threads}t"] = matmul_peak_gflops(threads, peak_n)
        res[f"fraction_of_peak_{threads}t"] = round(
            res[f"achieved_gflops_{threads}t"] / res[f"peak_matmul_gflops_{threads}t"], 4)
    return res


def search_step_section(t: Any, bank: Any, c: np.ndarray, repeat: int) -> dict:
    """One step of the compiled pattern search (``kernel.search_step``) split into its parts,
    on one thread, microseconds per pixel: the set-up with one candidate (the pixel's rows, its
    slice, the current normal's cost), each further candidate of Eq. (6) (from
    :func:`kernel_section`'s scoring), and the refit of Eq. (7) of a pixel that moves (a 3 x 3
    grid of 0.15 deg x 1.5 deg around the flat normal, minus the set-up and the candidates,
    per moved pixel)."""
    import numba

    from uvbrdf.svbrdf.kernel import candidates_at, search_step
    from uvbrdf.svbrdf.search import MAX_CANDIDATE_TILT

    p, k = c.shape[0], c.shape[1]
    hjkc = bank.hjkc()
    numba.set_num_threads(1)
    # a normal off the flat one, so that the grid's polar angles are not rings
    n0 = np.tile(np.array([np.sin(0.05), 0, np.cos(0.05)], np.float32), (p, 1))
    cost = np.zeros(p, np.float32)

    def timed(cand: np.ndarray) -> tuple[float, float]:
        outs = (np.empty((p, 3), np.float32), np.empty_like(c), np.empty(p, np.float32),
                np.empty(p, bool))
        best = float("inf")
        for _ in range(repeat + 1):                    # the first call compiles / warms
            t0 = time.perf_counter()
            search_step(np.arange(p), cand, t.half, t.light, t.view, t.theta_d, t.td_mean,
                        t.irr, t.obs, t.w, t.energy, c, cost, hjkc, bank.grid.n_theta_d,
                        np.zeros(p, bool), np.empty((0, hjkc.shape[0], 3)), np.zeros(0, bool),
                        0.0, 0.0, np.zeros((0, 3), np.float32), 0.0, c, False, 0.0,
                        np.ones((k, 3)), True, 2, True, False, *outs)
            best = min(best, time.perf_counter() - t0)
        return best / p * 1e6, float(outs[3].mean())

    one, _ = timed(np.repeat(n0[:, None], 10, axis=1))
    grid = np.empty((p, 10, 3), np.float32)
    candidates_at(n0, np.full(p, np.radians(0.15)), np.full(p, np.radians(1.5)), 3, 3,
                  MAX_CANDIDATE_TILT, grid)
    nine, moved = timed(grid)
    return {"setup_and_one_candidate_us": round(one, 3), "grid_step_us": round(nine, 3),
            "moved_fraction": round(moved, 3)}


# ------------------------------------------------------------------------------------------------
# reconstructions in a child process (peak RSS of that run alone)
# ------------------------------------------------------------------------------------------------
def _cached_stack(size: int, photos: int, seed: int = 0):  # noqa: ANN202
    """A simulated ``size`` x ``size`` x ``photos`` stack and its true normals, cached under
    ``UVBRDF_CACHE_DIR/benchmarks``."""
    from uvbrdf.capture.simulator.scene import make_scene
    from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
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
    from uvbrdf.common.metrics import angular_error
    from uvbrdf.svbrdf.pipeline import reconstruct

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


# ------------------------------------------------------------------------------------------------
# end to end: camera photos -> streamed alignment -> tiled reconstruction -> surface
# ------------------------------------------------------------------------------------------------
def _cache_root() -> Path:
    """``UVBRDF_CACHE_DIR/benchmarks`` (default ``~/.cache/uvbrdf/benchmarks``)."""
    cache = Path(os.environ.get("UVBRDF_CACHE_DIR", Path.home() / ".cache" / "uvbrdf"))
    return cache / "benchmarks"


def cached_capture(width: int, height: int, photos: int, rect: int, seed: int = 0,
                   workers: int = 1) -> tuple[Path, float]:
    """A simulated hand-held capture (:func:`uvbrdf.capture.simulator.simulate.simulate_capture`,
    its full camera renderer): ``photos`` linear 16-bit photos of ``width`` x ``height`` of the
    default A4
    target with a ``rect`` x ``rect`` default scene (synthetic medium library) in its 100 mm
    window, cached under ``UVBRDF_CACHE_DIR/benchmarks`` (reused when its ``gt.npz`` is
    there; the capture directory is written under a temporary name and renamed).  Returns the
    directory and the seconds the simulation took (0 when cached); the seconds and the load
    average of the run that rendered it are kept in its ``simulated.json``."""
    from uvbrdf.capture.simulator.simulate import simulate_capture
    from uvbrdf.library.core import load_library

    out = _cache_root() / f"e2e_capture_{width}x{height}x{photos}_r{rect}_s{seed}"
    if (out / "gt.npz").is_file() and (out / "capture.json").is_file():
        return out, 0.0
    lib = load_library("synthetic", "medium", progress=False)
    t0 = time.perf_counter()
    simulate_capture(out, lib, n_photos=photos, width=width, height=height, noise=0.01,
                     scene_resolution=rect, n_novel=0, seed=seed, workers=workers,
                     progress=True)
    sec = time.perf_counter() - t0
    write_json(out / "simulated.json", {"seconds": round(sec, 1), "workers": workers,
                                        "load_average_end": load_average()})
    return out, sec


def _rss_mib() -> float:
    return round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1)


def run_e2e_stage(stage: str, a: str, b: str, rect: int) -> dict:
    """One stage of the end-to-end run in this (fresh) process: wall and CPU seconds, the
    process's peak RSS, and the stage's own breakdown.

    * ``align``: :func:`uvbrdf.capture.alignment.chunked.align_capture_chunked` of capture ``a``
      into the chunked stack ``b`` (streamed: detection, then pose + rectification onto ``rect`` x
      ``rect`` pixels of the window + light, one photo at a time);
    * ``reconstruct``: :func:`uvbrdf.svbrdf.tiled.reconstruct_tiled` of the store ``a`` with the
      package defaults (synthetic medium library, as ``uvbrdf reconstruct S.zarr``), the
      result saved to ``b/reconstruction.npz``;
    * ``surface``: :func:`uvbrdf.surface.mesh.surface_from_reconstruction` (confidence-weighted
      Poisson integration) of ``a/reconstruction.npz``, the height and its mesh
      (:func:`~uvbrdf.surface.mesh.surface_mesh`, PLY) written into ``b``.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    out: dict[str, Any] = {}
    if stage == "align":
        from uvbrdf.capture.alignment.chunked import align_capture_chunked
        from uvbrdf.capture.files.capture_io import read_capture

        cap = read_capture(a)
        assert cap.target is not None
        px = cap.target.window_size[0] / rect
        times: dict[str, float] = {}
        cs = align_capture_chunked(a, b, px, overwrite=True, progress=True, verbose=False,
                                   timings=times)
        out.update(photos_in=len(cap), photos_kept=cs.n_photos, height=cs.shape[0],
                   width=cs.shape[1], pixel_size_mm=round(px * 1e3, 5),
                   timing_s={k: round(v, 2) for k, v in times.items()},
                   store_mib=round(sum(f.stat().st_size for f in Path(b).rglob("*")
                                       if f.is_file()) / 2**20, 1))
    elif stage == "reconstruct":
        from uvbrdf.library.core import load_library
        from uvbrdf.svbrdf.tiled import reconstruct_tiled

        lib = load_library("synthetic", "medium", progress=False)
        Path(b).mkdir(parents=True, exist_ok=True)
        r = reconstruct_tiled(a, lib, out=Path(b) / "tiles.zarr", restart=True, progress=True)
        r.save(Path(b) / "reconstruction.npz")
        out.update(timing_s={k: round(float(v), 2) for k, v in r.meta["timing_s"].items()},
                   exemplars=r.n_exemplars,
                   in_sample_error=round(float(r.meta["in_sample_error"]), 4))
    elif stage == "surface":
        from uvbrdf.surface.mesh import save_mesh, surface_from_reconstruction, surface_mesh
        from uvbrdf.svbrdf.result import Reconstruction

        rec = Reconstruction.load(Path(a) / "reconstruction.npz")
        t1 = time.perf_counter()
        height = surface_from_reconstruction(rec, "confidence")
        t2 = time.perf_counter()
        Path(b).mkdir(parents=True, exist_ok=True)
        np.save(Path(b) / "height.npy", height)
        save_mesh(surface_mesh(rec, height, "albedo"), Path(b) / "surface.ply")
        out.update(timing_s={"load": round(t1 - t0, 2), "integrate": round(t2 - t1, 2),
                             "mesh": round(time.perf_counter() - t2, 2)},
                   height_range_mm=round(float(np.ptp(height)) * 1e3, 4))
    else:
        raise ValueError(f"unknown stage {stage!r}")
    out.update(seconds=round(time.perf_counter() - t0, 2),
               cpu_seconds=round(time.process_time() - c0, 2), peak_rss_mib=_rss_mib())
    return out


def _child(*args: str) -> dict:
    """This script with ``args`` in a fresh interpreter (its peak RSS its own); the last line of
    its output parsed as JSON."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(HERE.parent), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    r = subprocess.run([sys.executable, str(Path(__file__).resolve()), *args], env=env,
                       stdout=subprocess.PIPE, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def e2e_section(width: int, height: int, photos: int, rect: int, stages: list[str],
                sim_workers: int = 1) -> dict:
    """End to end from camera photos (Sec. 4): the cached simulated capture
    (:func:`cached_capture`), then each stage of :func:`run_e2e_stage` in its own fresh
    interpreter (align -> chunked stack, tiled reconstruction, surface), their seconds and peak
    RSS, and the reconstructed normals' error against the simulator's truth."""
    import shutil

    from uvbrdf.capture.simulator.ground_truth import GroundTruth
    from uvbrdf.common.metrics import angular_error
    from uvbrdf.svbrdf.result import Reconstruction

    cap, t_sim = cached_capture(width, height, photos, rect, workers=sim_workers)
    photo_mib = sum(f.stat().st_size for f in (cap / "photos").glob("*.png")) / 2**20
    res: dict[str, Any] = {"photo_width": width, "photo_height": height, "photos": photos,
                           "rectified": rect, "capture": str(cap),
                           "simulate_s": round(t_sim, 1), "simulated_now": t_sim > 0,
                           "renderer": "full (uvbrdf.capture.photo_render.CameraRenderer, "
                                       "supersample 3)",
                           "photos_mib": round(photo_mib, 1), "stages": {}}
    if (cap / "simulated.json").is_file():
        res["simulated_by_an_earlier_run"] = json.loads((cap / "simulated.json").read_text())
    work = _cache_root() / f"e2e_run_{width}x{height}x{photos}_r{rect}"
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    try:
        paths = {"align": (str(cap), str(work / "stack.zarr")),
                 "reconstruct": (str(work / "stack.zarr"), str(work / "rec")),
                 "surface": (str(work / "rec"), str(work / "surface"))}
        for st in stages:
            before = load_average()
            r = _child("--e2e-stage", st, *paths[st], str(rect))
            r["load_average_before"], r["load_average_after"] = before, load_average()
            res["stages"][st] = r
            print(f"  e2e {st}: {r['seconds']:.1f} s, peak RSS {r['peak_rss_mib'] / 1024:.2f} "
                  f"GiB {r.get('timing_s', '')}", flush=True)
        if "reconstruct" in stages:
            rec = Reconstruction.load(work / "rec" / "reconstruction.npz")
            gt = GroundTruth.load(cap / "gt.npz")
            if gt.normals.shape == rec.normals.shape:
                err = np.degrees(angular_error(rec.normals, gt.normals))
                ok = np.isfinite(err)
                res["normal_error_deg"] = {
                    "mean": round(float(err[ok].mean()), 3),
                    "median": round(float(np.median(err[ok])), 3),
                    "p95": round(float(np.percentile(err[ok], 95)), 3),
                    "pixels": int(ok.sum())}
            else:
                res["normal_error_deg"] = (f"not compared: truth {gt.normals.shape[:2]} vs "
                                           f"reconstruction {rec.normals.shape[:2]}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    res["seconds_total"] = round(sum(s["seconds"] for s in res["stages"].values()), 1)
    res["peak_rss_mib"] = max(s["peak_rss_mib"] for s in res["stages"].values())
    res["target_rss_gib"] = 8
    res["rss_target_met"] = res["peak_rss_mib"] <= 8 * 1024
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="every section at small size")
    ap.add_argument("--only", nargs="*", default=None, choices=list(SECTIONS))
    ap.add_argument("--size", type=int, default=1024, help="side of the large map (1024)")
    ap.add_argument("--photos", type=int, default=100, help="photos of the large map (100)")
    ap.add_argument("--dask-size", type=int, default=256,
                    help="side of the dask section's map (256: 16 tiles of 64 px, enough to "
                         "amortise each worker's start on the library and the stack)")
    ap.add_argument("--e2e-photo", type=parse_size_arg, default=(4032, 3024), metavar="WxH",
                    help="photo size of the e2e section (4032x3024)")
    ap.add_argument("--e2e-photos", type=int, default=100, help="photos of the e2e section (100)")
    ap.add_argument("--e2e-rect", type=int, default=1024,
                    help="rectified side of the e2e section's 100 mm window (1024)")
    ap.add_argument("--e2e-stages", nargs="*", default=list(E2E_STAGES), choices=E2E_STAGES,
                    help="stages of the e2e section (all; a stage needs the ones before it)")
    ap.add_argument("--e2e-sim-workers", type=int, default=1,
                    help="threads rendering the e2e capture when it is not cached (1)")
    ap.add_argument("--child", nargs=2, type=int, metavar=("SIZE", "PHOTOS"),
                    help=argparse.SUPPRESS)
    ap.add_argument("--e2e-stage", nargs=4, metavar=("STAGE", "IN", "OUT", "RECT"),
                    help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=RESULTS, help="result JSON")
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(run_child(*args.child)))
        return 0
    if args.e2e_stage:
        st, a, b, rect = args.e2e_stage
        print(json.dumps(run_e2e_stage(st, a, b, int(rect))))
        return 0
    only = set(args.only or SECTIONS)
    prev = json.loads(args.out.read_text()) if args.out.exists() and not args.quick else {}
    out: dict[str, Any] = {k: v for k, v in prev.items() if k in SECTIONS}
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
    if "e2e" in only:
        before = conditions()
        if args.quick:
            e2e_args: tuple[int, ...] = (480, 360, 12, 32)
        else:
            e2e_args = (*args.e2e_photo, args.e2e_photos, args.e2e_rect)
        out["e2e"] = dict(e2e_section(*e2e_args, stages=args.e2e_stages,
                                      sim_workers=args.e2e_sim_workers),
                          conditions_before=before, conditions_after=conditions())
        ee = out["e2e"]
        print(f"e2e {ee['photo_width']}x{ee['photo_height']} x {ee['photos']} -> "
              f"{ee['rectified']}^2: {ee['seconds_total']:.1f} s, peak RSS "
              f"{ee['peak_rss_mib'] / 1024:.2f} GiB, normals {ee.get('normal_error_deg')}",
              flush=True)
    out["load_average_end"] = load_average()
    out["reference_s_end"] = reference_seconds()
    out.pop("not_measured", None)
    if "e2e" not in out:
        out["not_measured"] = {
            "end_to_end_4032x3024": "not run here: benchmarks/scale.py --only e2e --out "
                                    "benchmarks/results/scale_e2e.json"}
    print(f"wrote {write_json(args.out, out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
