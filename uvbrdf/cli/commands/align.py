"""``uvbrdf align CAPTURE_DIR --out stack.npz``: detect the boards, align the photos, write a stack.

Reads a capture directory (format in :mod:`uvbrdf.capture.capture_io`), finds the four boards of the
target in every photo, estimates the camera poses, rectifies the photos onto the sample window at
``--mm-per-pixel`` and writes an :class:`uvbrdf.capture.stack.AlignedStack` (one ``.npz``).  Photos
whose boards are not all found, that are blurred or mostly saturated are dropped with a reason
(kept in the stack's ``meta``).
"""

from __future__ import annotations

import argparse
import warnings

HELP = "detect the boards, align the photos and write an aligned stack"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("capture_dir", help="capture directory holding capture.json")
    parser.add_argument("--out", default="stack.npz", help="aligned stack to write (.npz)")
    parser.add_argument("--mm-per-pixel", type=float, default=None,
                        help="rectified pixel size in mm (default 0.5; a pre-rectified capture "
                             "keeps its own)")
    parser.add_argument("--region", default="window", choices=["window", "target"],
                        help="rectify the sample window (default) or the whole target")
    parser.add_argument("--min-boards", type=int, default=None,
                        help="boards a photo must show to be kept (default: all)")
    parser.add_argument("--min-photos", type=int, default=3,
                        help="fewer usable photos is an error (default 3)")
    parser.add_argument("--intrinsics", default="auto", choices=["auto", "capture", "exif", "self"],
                        help="camera matrix from capture.json, EXIF or self-calibration from the "
                             "boards (default auto: in that order)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from uvbrdf.capture.align import align_capture
    from uvbrdf.errors import UvbrdfError

    mm = 0.5 if args.mm_per_pixel is None else args.mm_per_pixel
    if not mm > 0:
        raise UvbrdfError(f"--mm-per-pixel must be positive, got {args.mm_per_pixel}")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        stack = align_capture(args.capture_dir, mm * 1e-3, region=args.region,
                              min_boards=args.min_boards, min_photos=args.min_photos,
                              intrinsics=args.intrinsics,
                              progress=not args.no_progress, verbose=True)
    for w in caught:
        print(f"  warning: {w.message}")
    m = stack.meta
    if m.get("kind") == "rectified" and args.mm_per_pixel is not None \
            and abs(args.mm_per_pixel - stack.pixel_size * 1e3) > 1e-6:
        print(f"  warning: --mm-per-pixel {args.mm_per_pixel:g} ignored: the capture is already "
              f"rectified at {stack.pixel_size * 1e3:.4g} mm per pixel")
    path = stack.save(args.out)
    h, w = stack.shape
    src = m.get("camera", {}).get("source", "?") if m.get("kind") != "rectified" else \
        "pre-rectified"
    print(f"wrote {path}: {stack.n_photos} photos, {w} x {h} pixels of "
          f"{stack.pixel_size * 1e3:.4g} mm, camera {src}")
    if m.get("reprojection_rms_px"):
        import numpy as np

        print(f"  reprojection RMS median {np.median(m['reprojection_rms_px']):.3f} px, "
              f"valid pixels {100 * stack.valid.mean():.1f} %")
    return 0
