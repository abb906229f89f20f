"""``uvbrdf demo``: the main job on the embedded default data (no download needed).

1. Tabulates the project's synthetic material library (cached) and writes a figure of its
   materials' univariate slices and collocated spheres (``library.png``).
2. Simulates a hand-held flash capture of a near-planar SV-BRDF sample with relief (Sec. 4 of the
   paper: photos of the printed four-checkerboard target, ``capture/``), aligns it from the boards
   (``stack.npz``), reconstructs per-pixel normals and BRDFs (``reconstruction.npz``, ``maps/``),
   integrates the surface (``surface.png``, ``surface.ply``), re-renders the sample under a light
   away from the lens (``relit.png``) and compares everything with the simulator's ground truth.
3. Writes ``report.json`` with the accuracy numbers and timings.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

HELP = "run the main job on the embedded default data, writing figures to results/"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="results", help="output folder (default results/)")
    parser.add_argument("--resolution", default="medium", help="library grid (default medium)")
    parser.add_argument("--photos", type=int, default=40, help="photos to simulate (default 40)")
    parser.add_argument("--size", default="640x480", help="photo size WxH (default 640x480)")
    parser.add_argument("--mm-per-pixel", type=float, default=1.0,
                        help="resolution of the rectified sample (default 1 mm)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the capture")
    parser.add_argument("--leave-out-truth", action="store_true",
                        help="remove the sample's true materials from the dictionary")
    parser.add_argument("--library-only", action="store_true",
                        help="only tabulate the library and write its figure")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from uvbrdf.common.outputs import OutputTransaction

    with OutputTransaction(force=args.force) as tx:
        return _demo(args, tx.folder(args.out))


def _demo(args: argparse.Namespace, out: Path) -> int:
    from uvbrdf.brdf.render import library_figure
    from uvbrdf.library.core import load_library

    report: dict[str, Any] = {"started": time.strftime("%Y-%m-%d %H:%M:%S")}
    t0 = time.time()
    lib = load_library("synthetic", args.resolution, progress=not args.no_progress)
    report["library"] = {"name": "synthetic", "materials": len(lib), "grid": list(lib.grid.shape),
                         "seconds": round(time.time() - t0, 2)}
    fig = library_figure(lib, path=out / "library.png")
    fig.clf()
    print(f"library: {len(lib)} synthetic materials, grid {lib.grid.shape} "
          f"-> {Path(args.out) / 'library.png'}")
    if not args.library_only:
        report["capture"] = _pipeline(args, lib, out)
    (out / "report.json").write_text(json.dumps(report, indent=2))
    print(f"report -> {Path(args.out) / 'report.json'}")
    return 0


def _truth_at(gt: Any, points: np.ndarray) -> np.ndarray:
    """Ground-truth normals of the simulated sample at the stack's world points (nearest)."""
    wp = gt.scene.world_points()
    x, y = wp[0, :, 0], wp[:, 0, 1]
    j = np.clip(np.rint((points[..., 0] - x[0]) / (x[1] - x[0])), 0, len(x) - 1).astype(int)
    i = np.clip(np.rint((points[..., 1] - y[0]) / (y[1] - y[0])), 0, len(y) - 1).astype(int)
    return gt.scene.normals[i, j]


def _pipeline(args: argparse.Namespace, lib: Any, out: Path) -> dict[str, Any]:
    from uvbrdf.apply.relight import relight
    from uvbrdf.brdf.render import tonemap
    from uvbrdf.capture.align import align_capture, alignment_errors
    from uvbrdf.capture.scene import make_scene
    from uvbrdf.capture.simulate import GroundTruth, parse_size, simulate_capture
    from uvbrdf.surface.mesh import (
        save_mesh,
        surface_from_reconstruction,
        surface_image,
        surface_mesh,
        write_png,
    )
    from uvbrdf.svbrdf.evaluation import relative_rmse
    from uvbrdf.svbrdf.pipeline import reconstruct
    from uvbrdf.svbrdf.result import angular_error

    progress = not args.no_progress
    width, height = parse_size(args.size)
    rep: dict[str, Any] = {"photos": args.photos, "size": [width, height]}
    t = time.time()
    scene = make_scene("default", lib, resolution=200, seed=args.seed)
    cap = simulate_capture(out / "capture", lib, scene, n_photos=args.photos, width=width,
                           height=height, seed=args.seed, progress=progress)
    gt = GroundTruth.load(cap / "gt.npz")
    rep["simulate_seconds"] = round(time.time() - t, 1)
    rep["materials"] = list(gt.material_names)
    print(f"simulated {args.photos} photos of {', '.join(gt.material_names)} -> "
          f"{Path(args.out) / cap.name}")

    t = time.time()
    stack = align_capture(cap, pixel_size_m=args.mm_per_pixel * 1e-3, progress=progress)
    stack.meta["source"] = str(Path(args.out) / cap.name)   # where it ends up, not the temporary
    stack.save(out / "stack.npz")
    err = alignment_errors(stack, gt)
    rep["align"] = {"seconds": round(time.time() - t, 1), "kept": stack.n_photos,
                    "camera_centre_error_mm_median": round(float(np.median(err["centre_mm"])), 3),
                    "rotation_error_deg_median": round(float(np.median(err["rotation_deg"])), 4)}
    print(f"aligned {stack.n_photos} photos: camera centres within "
          f"{rep['align']['camera_centre_error_mm_median']} mm (median)")

    t = time.time()
    dictionary = lib.without(gt.material_names) if args.leave_out_truth else lib
    rec = reconstruct(stack, dictionary, progress=progress)
    rec.save(out / "reconstruction.npz")
    rec.save_maps(out / "maps")
    truth = _truth_at(gt, stack.world_points)
    e = np.degrees(angular_error(rec.normals, truth))[np.isfinite(rec.residual)]
    rep["reconstruct"] = {
        "seconds": round(time.time() - t, 1),
        "dictionary": "synthetic without the true materials" if args.leave_out_truth
        else "synthetic (all materials)",
        "exemplars": list(rec.exemplar_names),
        "normal_error_deg_mean": round(float(e.mean()), 3),
        "normal_error_deg_p95": round(float(np.percentile(e, 95)), 3),
        "in_sample_relative_rmse": round(relative_rmse(
            np.stack([rec.render_photo(q) for q in range(stack.n_photos)]),
            stack.intensities, stack.valid), 4),
    }
    print(f"reconstructed normals: mean error {rep['reconstruct']['normal_error_deg_mean']} deg, "
          f"95th percentile {rep['reconstruct']['normal_error_deg_p95']} deg")

    t = time.time()
    hgt = surface_from_reconstruction(rec)
    save_mesh(surface_mesh(rec, hgt), out / "surface.ply")
    write_png(out / "surface.png", surface_image(rec, hgt))
    img = relight(rec, [0.0, 0.0, 0.30], [0.08, 0.05, 0.25])
    write_png(out / "relit.png", tonemap(img, "auto"))
    rep["surface_seconds"] = round(time.time() - t, 1)
    print(f"surface, relit render and maps -> {args.out}")
    return rep
