"""``uvbrdf init PHOTOS --out CAPTURE``: a capture folder from a folder of photos or a video.

Reads JPEG, HEIC/HEIF, DNG, PNG or TIFF photos (or a torch-lit phone video, keeping sharp frames
that show all four boards), applies their EXIF orientation, reads focal length, exposure, ISO and
white balance, warns when exposure or white balance vary, and writes ``CAPTURE/capture.json``
(validated against the ``uvbrdf-capture/1`` schema), ``target.json`` and ``photos/``
(:func:`uvbrdf.capture.ingest.intake.init_capture`).  The flash offset comes from ``--flash-offset``
(millimetres, camera frame: x right, y down, z forward), else a printed default (at the lens).
"""

from __future__ import annotations

import argparse
import warnings

HELP = "write a capture folder (capture.json + photos) from a folder of photos or a video"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", help="folder of photos (JPEG, HEIC, DNG, PNG, TIFF) or a video")
    parser.add_argument("--out", required=True, help="capture folder to write")
    parser.add_argument("--flash-offset", nargs=3, type=float, metavar=("DX", "DY", "DZ"),
                        default=None,
                        help="flash position relative to the lens in mm, camera frame (x right, "
                             "y down, z forward), e.g. 10 0 0 for a flash 1 cm to the right of "
                             "the lens seen from behind the phone (default 0 0 0, printed)")
    parser.add_argument("--falloff-exponent", type=float, default=None,
                        help="k of the flash's cos^k angular falloff (default 0)")
    parser.add_argument("--target", default=None,
                        help="target layout JSON from `uvbrdf target` (default: SOURCE/"
                             "target.json if present, else the default A4 target)")
    parser.add_argument("--intrinsics", default=None,
                        help="intrinsics.json from `uvbrdf calibrate` (copied into the capture)")
    parser.add_argument("--frames", type=int, default=40,
                        help="video: at most this many frames (default 40)")
    parser.add_argument("--force", action="store_true", help="replace an existing --out folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from uvbrdf.capture.ingest.intake import init_capture

    offset = None if args.flash_offset is None else [v * 1e-3 for v in args.flash_offset]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = init_capture(args.source, args.out, flash_offset=offset,
                           falloff_exponent=args.falloff_exponent, target=args.target,
                           intrinsics=args.intrinsics, n_frames=args.frames, force=args.force,
                           progress=not args.no_progress, verbose=True)
    for w in caught:
        print(f"  warning: {w.message}")
    print(f"capture ready: {out / 'capture.json'}")
    return 0
