"""``uvbrdf simulate``: render a synthetic hand-held flash capture with ground truth.

Examples::

    uvbrdf simulate --out results/sim                      # 100 photos, 640x480, ~1 minute
    uvbrdf simulate --out results/sim-full --size 2016x1512 --distortion
    uvbrdf simulate --out results/sim-stack --rectified    # an aligned stack, no camera images
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from uvbrdf.errors import UvbrdfError

HELP = "render a synthetic flash capture with ground truth"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from uvbrdf.capture.simulator.scene import SCENE_PRESETS

    parser.add_argument("--out", required=True, type=Path,
                        help="output capture directory (new or empty; --force replaces an "
                             "existing one)")
    parser.add_argument("--photos", type=int, default=100, help="number of photos (default 100)")
    parser.add_argument("--size", default="640x480",
                        help="image size WIDTHxHEIGHT (default 640x480; iPhone 6s: 2016x1512)")
    parser.add_argument("--noise", type=float, default=0.01,
                        help="relative shot noise at full scale (default 0.01; 0 = noise-free)")
    parser.add_argument("--flash-offset-mm", type=float, default=10.0,
                        help="flash offset from the lens along the camera's x axis, mm "
                             "(default 10)")
    parser.add_argument("--falloff", type=float, default=2.0,
                        help="exponent k of the flash's cos^k angular falloff (default 2)")
    parser.add_argument("--encoding", choices=("linear16", "srgb8"), default="linear16",
                        help="photo encoding (default 16-bit linear PNG)")
    parser.add_argument("--scene", default="default",
                        help=f"sample preset: {', '.join(sorted(SCENE_PRESETS))} (default "
                             "default)")
    parser.add_argument("--scene-resolution", type=int, default=200,
                        help="sample grid pixels across the 100 mm window (default 200)")
    parser.add_argument("--supersample", type=int, default=3,
                        help="jittered rays per pixel side (default 3)")
    parser.add_argument("--distortion", action="store_true",
                        help="add a typical phone lens's radial distortion")
    parser.add_argument("--novel", type=int, default=4,
                        help="novel-lighting ground-truth images (default 4)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--workers", type=int, default=1,
                        help="photos rendered concurrently (threads; same bytes; default 1)")
    parser.add_argument("--library", default="synthetic",
                        help="material library: synthetic, merl-nbrdf or merl (default "
                             "synthetic)")
    parser.add_argument("--library-resolution", default="medium",
                        help="library grid: merl, half, medium or coarse (default medium)")
    parser.add_argument("--rectified", action="store_true",
                        help="write an aligned stack (OUT/stack.npz) and OUT/gt.npz rendered "
                             "directly on the sample grid instead of camera photos")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from uvbrdf.capture.simulator.hand_held import parse_size
    from uvbrdf.capture.simulator.scene import SCENE_PRESETS

    w, h = parse_size(args.size)
    if args.scene not in SCENE_PRESETS:
        raise UvbrdfError(f"--scene: unknown preset {args.scene!r}; choose one of "
                          f"{sorted(SCENE_PRESETS)}")
    if args.photos < 1:
        raise UvbrdfError(f"--photos must be >= 1, got {args.photos}")
    if not args.noise >= 0:
        raise UvbrdfError(f"--noise must be >= 0, got {args.noise}")
    if args.supersample < 1:
        raise UvbrdfError(f"--supersample must be >= 1, got {args.supersample}")
    if args.scene_resolution < 8:
        raise UvbrdfError(f"--scene-resolution must be >= 8, got {args.scene_resolution}")
    if not 0 <= args.falloff < float("inf"):
        raise UvbrdfError(f"--falloff must be a finite exponent >= 0 (0 = isotropic flash), got "
                          f"{args.falloff:g}")
    if args.novel < 0:
        raise UvbrdfError(f"--novel must be >= 0 (0 = no novel-lighting images), got "
                          f"{args.novel}")
    if args.workers < 1:
        raise UvbrdfError(f"--workers must be >= 1, got {args.workers}")
    if not abs(args.flash_offset_mm) < float("inf"):
        raise UvbrdfError(f"--flash-offset-mm must be a finite number, got {args.flash_offset_mm}")
    from uvbrdf.common.budget import check_bytes
    from uvbrdf.common.outputs import OutputTransaction

    res2 = float(args.scene_resolution) ** 2
    check_bytes(256.0 * res2 + 64.0 * args.novel * res2, f"--scene-resolution "
                f"{args.scene_resolution}", "use a smaller --scene-resolution (200 is the default)")
    if args.rectified:
        check_bytes(64.0 * args.photos * res2, f"--rectified --photos {args.photos} with "
                    f"--scene-resolution {args.scene_resolution}",
                    "use fewer --photos or a smaller --scene-resolution")
    else:
        check_bytes(float(w) * h * (48.0 * args.supersample**2 + 64.0) * args.workers,
                    f"--size {w}x{h} with --supersample {args.supersample}",
                    "use a smaller --size or --supersample")
    def is_capture(p: Path) -> bool:    # a previous simulation: replaced as a whole
        return (p / "capture.json").is_file() or (p / "gt.npz").is_file()

    with OutputTransaction(force=args.force) as tx:
        folder = tx.folder(args.out, ours=is_capture, replace=True)
        done = _simulate(args, w, h, folder)
    print(done)                 # only once the output is in place
    return 0


def _simulate(args: argparse.Namespace, w: int, h: int, folder: Path) -> str:
    """Render into ``folder``; the closing line to print."""
    from uvbrdf.capture.simulator.hand_held import PHONE_DISTORTION
    from uvbrdf.capture.simulator.simulate import simulate_capture, simulate_rectified_stack
    from uvbrdf.library.core import load_library

    progress = not args.no_progress
    lib = load_library(args.library, args.library_resolution, progress=progress)
    t0 = time.perf_counter()
    common = dict(n_photos=args.photos, noise=args.noise,
                  flash_offset_m=args.flash_offset_mm / 1000.0, falloff_exponent=args.falloff,
                  n_novel=args.novel, scene_preset=args.scene,
                  scene_resolution=args.scene_resolution, seed=args.seed, progress=progress)
    if args.rectified:
        from uvbrdf.capture.simulator.hand_held import phone_camera

        cam = phone_camera(w, h, dist=PHONE_DISTORTION if args.distortion else None)
        stack, gt = simulate_rectified_stack(lib, camera=cam, **common)
        out = Path(args.out)
        stack.save(folder / "stack.npz")
        gt.save(folder / "gt.npz")
        return (f"wrote {out / 'stack.npz'} ({stack.n_photos} photos, {stack.shape[0]}x"
                f"{stack.shape[1]} pixels) and {out / 'gt.npz'} in "
                f"{time.perf_counter() - t0:.1f} s")
    simulate_capture(folder, lib, width=w, height=h, encoding=args.encoding,
                     distortion=PHONE_DISTORTION if args.distortion else None,
                     supersample=args.supersample, workers=args.workers, **common)
    return (f"wrote {args.out} ({args.photos} photos {w}x{h}, ground truth gt.npz, novel/) in "
            f"{time.perf_counter() - t0:.1f} s")
