"""``uvbrdf calibrate PHOTOS --board charuco|checkerboard|target --out intrinsics.json``.

Calibrates the camera once from photos of a planar board (Zhang 2000; see
:mod:`uvbrdf.capture.alignment.calibrate`) and writes ``intrinsics.json``, which ``uvbrdf init
--intrinsics`` copies into a capture (``"camera": {"intrinsics": "intrinsics.json"}``).
``--pattern`` is the checkerboard's inner corners, or the ChArUco board's squares.
"""

from __future__ import annotations

import argparse
import warnings

HELP = "calibrate the camera once from board photos -> intrinsics.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("photos", nargs="+", help="photos of the board, or folders of them")
    parser.add_argument("--board", required=True, choices=["checkerboard", "charuco", "target"],
                        help="a plain checkerboard, a ChArUco board, or the printed uvbrdf "
                             "target (its four boards)")
    parser.add_argument("--pattern", nargs=2, type=int, metavar=("COLS", "ROWS"), default=None,
                        help="checkerboard: inner corners (e.g. 9 6); charuco: squares (e.g. 5 7)")
    parser.add_argument("--square-mm", type=float, default=None,
                        help="the printed board's square side in mm, measured with a ruler "
                             "(required for checkerboard and charuco; it sets the metric scale)")
    parser.add_argument("--marker-mm", type=float, default=None, help="ChArUco marker side in mm")
    parser.add_argument("--dictionary", default="DICT_6X6_250",
                        help="ChArUco ArUco dictionary (default DICT_6X6_250)")
    parser.add_argument("--target", default=None,
                        help="--board target: the layout JSON from `uvbrdf target` (default: "
                             "the default A4 target)")
    parser.add_argument("--distortion", default="full", choices=["full", "k1k2p"],
                        help="k1 k2 p1 p2 k3 (default) or k3 fixed at 0")
    parser.add_argument("--out", default="intrinsics.json", help="file to write")
    parser.add_argument("--force", action="store_true", help="replace an existing --out")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from uvbrdf.capture.alignment.calibrate import calibrate_camera, write_intrinsics
    from uvbrdf.capture.printed_target.target_layout import TargetLayout, default_layout
    from uvbrdf.errors import UvbrdfError

    if Path(args.out).is_dir():
        raise UvbrdfError(f"--out {args.out}: is a folder, where a file is expected; give a file "
                          f"name, e.g. --out {Path(args.out) / 'intrinsics.json'}")
    if Path(args.out).exists() and not args.force:
        raise UvbrdfError(f"{args.out}: already exists; choose another --out or pass --force")
    if args.board in ("checkerboard", "charuco") and args.square_mm is None:
        raise UvbrdfError(f"--square-mm is required with --board {args.board}: measure one "
                          "square of the printed board with a ruler (e.g. --square-mm 25); a "
                          "wrong size gives a wrong metric scale")
    layout = None
    if args.board == "target":
        layout = TargetLayout.load(args.target) if args.target else default_layout()
    mm = 1e-3
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        cal = calibrate_camera(
            args.photos, args.board, pattern=tuple(args.pattern) if args.pattern else None,
            square_m=None if args.square_mm is None else args.square_mm * mm,
            marker_m=None if args.marker_mm is None else args.marker_mm * mm,
            dictionary=args.dictionary, layout=layout, distortion=args.distortion,
            progress=not args.no_progress)
    path = write_intrinsics(cal, args.out, force=args.force)
    K, sd = cal.camera.K, cal.extra["std_px"]
    print(f"wrote {path}: {cal.camera.width}x{cal.camera.height}, fx {K[0, 0]:.1f} +- "
          f"{sd['fx']:.1f} px, fy {K[1, 1]:.1f} +- {sd['fy']:.1f} px, principal point "
          f"({K[0, 2]:.1f}, {K[1, 2]:.1f}) px, RMS {cal.rms_px:.3f} px over {len(cal.views)} "
          "photos")
    for name, why in cal.dropped.items():
        print(f"  dropped {name}: {why}")
    for w in caught:
        print(f"  warning: {w.message}")
    print(f"use it: uvbrdf init PHOTOS --out CAPTURE --intrinsics {path}")
    return 0
