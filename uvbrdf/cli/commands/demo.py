"""``uvbrdf demo``: ``uvbrdf run`` on the embedded default data (no download needed).

1. Tabulates the project's synthetic material library (cached) and writes a figure of its
   materials' univariate slices and collocated spheres (``library.png``).
2. Simulates a hand-held flash capture of a near-planar SV-BRDF sample with relief (Sec. 4 of the
   paper: raw photos of the printed four-checkerboard target).  The capture is cached in the
   project's cache directory (``$UVBRDF_CACHE_DIR/demo-captures/``), so a second run starts
   from it.
   ``OUT/capture`` links to it.
3. Runs the whole chain of :func:`uvbrdf.apply.run.run_capture` on it (align, reconstruct,
   held-out check, surface, relight, traits, ``report.html``), plus one stage that compares the
   result with the simulator's ground truth: ``report.json`` (alignment, normal errors, timings)
   and a section of the report.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

HELP = "run the main job on the embedded default data, writing figures to results/"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="results", help="output folder (default results/, "
                                                          "replaced)")
    parser.add_argument("--resolution", default="medium", help="library grid (default medium)")
    parser.add_argument("--photos", type=int, default=40, help="photos to simulate (default 40)")
    parser.add_argument("--size", default="640x480", help="photo size WxH (default 640x480)")
    parser.add_argument("--mm-per-pixel", type=float, default=1.0,
                        help="resolution of the rectified sample (default 1 mm)")
    parser.add_argument("--seed", type=int, default=0, help="random seed of the capture")
    parser.add_argument("--holdout", type=int, default=4,
                        help="photos held out to check the result (default 4)")
    parser.add_argument("--regularization", default="cv",
                        help="prior strength, or 'cv' to choose it by photo cross-validation "
                             "(default cv)")
    parser.add_argument("--leave-out-truth", action="store_true",
                        help="remove the sample's true materials from the dictionary")
    parser.add_argument("--library-only", action="store_true",
                        help="only tabulate the library and write its figure")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def demo_capture(lib: Any, n_photos: int, width: int, height: int, seed: int,
                 progress: bool = True) -> tuple[Path, bool]:
    """The demo's simulated capture folder, from the cache when it is there.

    Returns (folder, whether it came from the cache).  The folder is written under a temporary
    name and renamed, so an interrupted simulation never counts as cached.
    """
    from uvbrdf.capture.simulator.scene import make_scene
    from uvbrdf.capture.simulator.simulate import simulate_capture
    from uvbrdf.library.data import cache_dir

    key = f"{lib.grid.shape[0]}x{lib.grid.shape[1]}x{lib.grid.shape[2]}-{n_photos}photos-" \
          f"{width}x{height}-seed{seed}"
    root = cache_dir() / "demo-captures"
    final = root / key
    if (final / "capture.json").is_file() and (final / "gt.npz").is_file() \
            and "radiometric_calibration" in (final / "capture.json").read_text():
        return final, True     # (one cached before captures stated it is simulated again)
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".{key}.partial-"))
    try:
        scene = make_scene("default", lib, resolution=200, seed=seed)
        simulate_capture(tmp / "capture", lib, scene, n_photos=n_photos, width=width,
                         height=height, seed=seed, progress=progress)
        if final.exists():
            shutil.rmtree(final)
        (tmp / "capture").rename(final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final, False


def _truth_at(gt: Any, points: np.ndarray) -> np.ndarray:
    """Ground-truth normals of the simulated sample at the stack's world points (nearest)."""
    wp = gt.scene.world_points()
    x, y = wp[0, :, 0], wp[:, 0, 1]
    j = np.clip(np.rint((points[..., 0] - x[0]) / (x[1] - x[0])), 0, len(x) - 1).astype(int)
    i = np.clip(np.rint((points[..., 1] - y[0]) / (y[1] - y[0])), 0, len(y) - 1).astype(int)
    return gt.scene.normals[i, j]


def _truth_stage(report: dict[str, Any], dictionary_name: str) -> Any:
    """A run stage comparing the result with the simulator's ground truth (report.json and a
    report section)."""
    from uvbrdf.apply.run import Stage

    def truth(ctx: Any) -> None:
        import matplotlib.pyplot as plt

        from uvbrdf.apply.report_html import extent_mm, figure_data_uri, img_tag, section
        from uvbrdf.capture.alignment.align import alignment_errors
        from uvbrdf.capture.simulator.ground_truth import GroundTruth
        from uvbrdf.capture.stack import photo_subset
        from uvbrdf.common.metrics import angular_error, relative_rmse

        gt = GroundTruth.load(ctx.capture_dir / "gt.npz")
        stack, rec = ctx.stack, ctx.rec
        err = alignment_errors(stack, gt)
        truth_n = _truth_at(gt, stack.world_points)
        e_map = np.degrees(angular_error(rec.normals, truth_n))
        e = e_map[np.isfinite(rec.residual)]
        train = photo_subset(stack, ctx.train)
        in_sample = relative_rmse(np.stack([rec.render_photo(q) for q in range(train.n_photos)]),
                                  train.intensities, train.valid)
        cap = report["capture"]
        cap["materials"] = list(gt.material_names)
        cap["align"] = {"seconds": ctx.timings.get("align"), "kept": stack.n_photos,
                        "camera_centre_error_mm_median":
                            round(float(np.median(err["centre_mm"])), 3),
                        "rotation_error_deg_median":
                            round(float(np.median(err["rotation_deg"])), 4),
                        "registration_px_median":
                            round(float(np.median(err["registration_px"])), 4)}
        cap["reconstruct"] = {
            "seconds": ctx.timings.get("reconstruct"), "dictionary": dictionary_name,
            "exemplars": list(rec.exemplar_names),
            "normal_error_deg_mean": round(float(e.mean()), 3),
            "normal_error_deg_p95": round(float(np.percentile(e, 95)), 3),
            "in_sample_relative_rmse": round(in_sample, 4)}
        cap["heldout"] = {k: ctx.check.get(k) for k in ("photos", "ours", "baseline", "oracle")}
        fig, ax = plt.subplots(figsize=(6.5, 5))
        ext = extent_mm(stack.world_points)
        im = ax.imshow(e_map, extent=(ext[0], ext[1], ext[2], ext[3]), cmap="magma", vmin=0,
                       vmax=max(2.0, float(np.percentile(e, 99))), interpolation="nearest")
        fig.colorbar(im, ax=ax, label="angle to the true normal (deg)")
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_title("normal error against the simulator's ground truth")
        fig.tight_layout()
        text = (f"<p>The demo's capture is simulated, so the result can be compared with the "
                f"truth: camera centres within {cap['align']['camera_centre_error_mm_median']} "
                f"mm and rotations within {cap['align']['rotation_error_deg_median']} deg "
                f"(medians); normals within {cap['reconstruct']['normal_error_deg_mean']} deg "
                f"on average ({cap['reconstruct']['normal_error_deg_p95']} deg 95th "
                f"percentile). True materials: {', '.join(gt.material_names)}; dictionary: "
                f"{dictionary_name}.</p>")
        ctx.extra.setdefault("report_sections", []).append(
            section("Against the ground truth (simulated capture)",
                    text + img_tag(figure_data_uri(fig), "normal error map"), "truth"))
        ctx.numbers["ground_truth"] = {"normal_error_deg_mean": cap["reconstruct"][
            "normal_error_deg_mean"], "normal_error_deg_p95": cap["reconstruct"][
            "normal_error_deg_p95"], "camera_centre_error_mm_median": cap["align"][
            "camera_centre_error_mm_median"]}

    return Stage("truth", truth, "compare with the simulator's ground truth")


def run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from uvbrdf.apply.run import RunOptions, Stage, run_capture
    from uvbrdf.capture.simulator.ground_truth import GroundTruth
    from uvbrdf.capture.simulator.hand_held import parse_size
    from uvbrdf.errors import UvbrdfError
    from uvbrdf.library.core import load_library
    from uvbrdf.library.figure import library_figure

    from .run import parse_strength, summary_line

    if not args.mm_per_pixel > 0:
        raise UvbrdfError(f"--mm-per-pixel must be positive, got {args.mm_per_pixel}")
    if args.photos < 3:
        raise UvbrdfError(f"--photos must be >= 3, got {args.photos}")
    progress = not args.no_progress
    out = Path(args.out)
    if out.is_file() or (out.is_dir() and any(out.iterdir()) and not args.force):
        raise UvbrdfError(f"--out {out}: exists{' and is a file' if out.is_file() else ''}; "
                          "choose another --out, or pass --force to replace it (the demo "
                          "replaces the whole folder)")
    report: dict[str, Any] = {"started": time.strftime("%Y-%m-%d %H:%M:%S")}
    t0 = time.time()
    lib = load_library("synthetic", args.resolution, progress=progress)
    report["library"] = {"name": "synthetic", "materials": len(lib), "grid": list(lib.grid.shape),
                         "seconds": round(time.time() - t0, 2)}

    def library_png(path: Path) -> None:
        library_figure(lib, path=path).clf()

    if args.library_only:
        out.mkdir(parents=True, exist_ok=True)
        library_png(out / "library.png")
        (out / "report.json").write_text(json.dumps(report, indent=2))
        print(f"library: {len(lib)} synthetic materials, grid {lib.grid.shape} "
              f"-> {out / 'library.png'}")
        return 0

    width, height = parse_size(args.size)
    t = time.time()
    cap, cached = demo_capture(lib, args.photos, width, height, args.seed, progress)
    gt_names = list(GroundTruth.load(cap / "gt.npz").material_names)
    report["capture"] = {"photos": args.photos, "size": [width, height], "folder": str(cap),
                         "cached": cached, "simulate_seconds": round(time.time() - t, 1)}
    print(f"capture: {args.photos} simulated photos of {', '.join(gt_names)} "
          f"({'cached' if cached else 'simulated'}) in {cap}")
    dictionary = lib.without(gt_names) if args.leave_out_truth else lib
    name = "synthetic without the true materials" if args.leave_out_truth \
        else "synthetic (all materials)"

    def write_json(ctx: Any) -> None:
        report["run_seconds"] = ctx.timings.get("total")
        ctx.path("report.json").write_text(json.dumps(report, indent=2))

    def lib_stage(ctx: Any) -> None:
        library_png(ctx.path("library.png"))
        link = ctx.work / "capture"            # OUT/capture: the photos (chapter 06 reads them)
        try:
            link.symlink_to(cap.absolute(), target_is_directory=True)
        except OSError:                          # no symlinks here: copy the capture
            shutil.copytree(cap, link)
        ctx.files["capture/capture.json"] = ctx.out / "capture" / "capture.json"

    reg = {} if args.regularization == "cv" else {
        "regularization": parse_strength(args.regularization)}
    opts = RunOptions(pixel_size_m=args.mm_per_pixel * 1e-3, resolution=args.resolution,
                      holdout=args.holdout, reconstruct=reg, progress=progress,
                      model="dictionary")            # the paper's fit, whatever the photo count
    title = f"uvbrdf demo: a simulated capture of {len(gt_names)} materials ({args.photos} photos)"
    ctx = run_capture(cap, out, opts, force=args.force,
                      context={"library": dictionary, "extra": {"title": title}},
                      extra_stages=[("align", Stage("library", lib_stage, "library figure")),
                                    ("report", _truth_stage(report, name)),
                                    ("", Stage("report.json", write_json, "accuracy"))])
    rc = report["capture"]["reconstruct"]
    for w in ctx.warnings:
        print(f"  warning: {w}")
    print(f"normals against the ground truth: mean error {rc['normal_error_deg_mean']} deg, "
          f"95th percentile {rc['normal_error_deg_p95']} deg -> {out / 'report.json'}")
    print(summary_line(ctx))
    return 0
