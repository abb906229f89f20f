"""``uvbrdf run CAPTURE --out OUT``: align, reconstruct, check, surface, relight, traits, report.

The whole chain of :func:`uvbrdf.apply.run.run_capture` on one capture folder (``capture.json``
beside the photos), a progress bar per stage, one line at the end saying where the report is.
``OUT`` must not exist unless ``--force``; nothing is left half-written on failure.

Examples::

    uvbrdf run my_capture --out my_scan
    uvbrdf run my_capture --out my_scan --mm-per-pixel 1 --holdout 6 --force
    uvbrdf run my_capture --out my_scan --tile 256 --scheduler tcp://head:8786

``--tile``, ``--workers`` or ``--scheduler`` reconstruct tile by tile into a resumable store
(``OUT.tiles.zarr`` beside ``OUT``; a re-run after an interruption resumes its finished tiles,
``--restart`` starts over), the tiles in this process, on a local cluster or on a dask cluster
(docs/cluster.md).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from uvbrdf.errors import UvbrdfError

if TYPE_CHECKING:
    from uvbrdf.apply.run import RunOptions

HELP = "align, reconstruct, integrate, relight and report a capture in one go"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("capture", type=Path, help="capture folder holding capture.json")
    parser.add_argument("--out", required=True, type=Path, help="output folder (new)")
    parser.add_argument("--force", action="store_true", help="replace an existing --out")
    parser.add_argument("--mm-per-pixel", type=float, default=0.5,
                        help="rectified pixel size in mm (default 0.5)")
    parser.add_argument("--library", default="synthetic",
                        help="dictionary: synthetic, merl-nbrdf or merl (default synthetic)")
    parser.add_argument("--resolution", default="medium", help="library grid (default medium)")
    parser.add_argument("-k", "--exemplars", type=int, default=None,
                        help="K exemplars (default: the reconstruction's, 10)")
    parser.add_argument("--regularization", default="cv",
                        help="prior strength, or 'cv' to choose it by photo cross-validation "
                             "(default cv)")
    parser.add_argument("--holdout", type=int, default=4,
                        help="photos held out to check the result (default 4; 0 = none)")
    parser.add_argument("--intrinsics", default="auto", choices=["auto", "capture", "exif", "self"],
                        help="camera matrix source for the alignment (default auto)")
    parser.add_argument("--model", default="auto", choices=["auto", "dictionary", "few-photo"],
                        help="auto (default): the few-photo model for <= 12 kept photos, else "
                             "the per-pixel dictionary fit of the paper")
    parser.add_argument("--no-image", action="store_true",
                        help="do not render the 3-D surface (no OpenGL needed)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    from .reconstruct import add_tile_arguments

    add_tile_arguments(parser)


def parse_strength(text: str) -> float:
    """``--regularization``'s value as a prior strength (>= 0), with a clear error."""
    try:
        v = float(text)
    except ValueError:
        raise UvbrdfError(f"--regularization must be 'cv' or a number, got {text!r}") from None
    if not v >= 0:
        raise UvbrdfError(f"--regularization must be >= 0, got {text}")
    return v


def options_from_args(args: argparse.Namespace) -> RunOptions:
    """A :class:`uvbrdf.apply.run.RunOptions` from the parsed arguments (shared with ``demo``)."""
    from uvbrdf.apply.run import RunOptions

    if not args.mm_per_pixel > 0:
        raise UvbrdfError(f"--mm-per-pixel must be positive, got {args.mm_per_pixel}")
    rec: dict[str, object] = {}
    if getattr(args, "exemplars", None) is not None:
        if args.exemplars < 1:
            raise UvbrdfError(f"-k/--exemplars must be >= 1, got {args.exemplars}")
        rec["k"] = args.exemplars
    reg = getattr(args, "regularization", "cv")
    if reg != "cv":
        rec["regularization"] = parse_strength(reg)
    tiles = None
    if getattr(args, "tile", None) is not None or bool(getattr(args, "workers", 0)) \
            or bool(getattr(args, "scheduler", None)):
        from uvbrdf.svbrdf.tiled import DEFAULT_TILE

        tiles = {"tile": DEFAULT_TILE if args.tile is None else args.tile, "halo": args.halo,
                 "restart": args.restart, "store": args.tiles, "workers": args.workers,
                 "scheduler": args.scheduler}
    return RunOptions(pixel_size_m=args.mm_per_pixel * 1e-3, library=args.library,
                      resolution=args.resolution, holdout=args.holdout,
                      intrinsics=getattr(args, "intrinsics", "auto"),
                      surface_image=not args.no_image, reconstruct=rec,
                      progress=not args.no_progress, tiles=tiles,
                      model=getattr(args, "model", "auto"))


def summary_line(ctx: object) -> str:
    """The one closing line: photos, held-out error against the baseline, time, report path."""
    n = ctx.numbers  # type: ignore[attr-defined]
    al = n.get("align", {})
    ho = n.get("heldout") or {}
    check = ""
    if ho.get("ours") is not None:
        check = (f"held-out photos {100 * ho['ours']:.1f} % "
                 f"(baseline {100 * ho['baseline']:.1f} %), ")
    return (f"uvbrdf run: {al.get('kept', '?')} of {al.get('photos', '?')} photos aligned, "
            f"{check}{n['timings_s']['total']:.0f} s; report: "
            f"{ctx.out / 'report.html'}")  # type: ignore[attr-defined]


def run(args: argparse.Namespace) -> int:
    from uvbrdf.apply.model import few_photo_line, is_few_photo
    from uvbrdf.apply.run import run_capture

    ctx = run_capture(args.capture, args.out, options_from_args(args), force=args.force)
    for w in ctx.warnings:
        print(f"  warning: {w}")
    if is_few_photo(ctx.rec):
        ho = ctx.numbers.get("heldout") or {}
        print("  " + few_photo_line(ctx.rec.meta, ho.get("ours"), ho.get("baseline")))
    line = in_sample_line(ctx.numbers.get("reconstruct") or {})
    if line:
        print(f"  {line}")
    print(summary_line(ctx))
    return 0


def in_sample_line(rec: dict[str, object]) -> str:
    """The fit's in-sample errors, over the valid pixels and over all pixels, named as such.

    Examples
    --------
    >>> in_sample_line({"in_sample_error": 0.022, "in_sample_error_all": 0.142,
    ...                 "calibrated": False})  # doctest: +NORMALIZE_WHITESPACE
    'in-sample error 2.2 % over the valid pixels (those the fit used), 14.2 % over all pixels
    (shadowed, saturated and off-sample ones included); uncalibrated: flash scale and white
    balance estimated'
    """
    valid, every = rec.get("in_sample_error"), rec.get("in_sample_error_all")
    if not isinstance(valid, float):
        return ""
    text = f"in-sample error {100 * valid:.1f} % over the valid pixels (those the fit used)"
    if isinstance(every, float):
        text += (f", {100 * every:.1f} % over all pixels (shadowed, saturated and off-sample "
                 "ones included)")
    cal = rec.get("calibrated")
    if cal is not None:
        text += ("; calibrated: absolute flash intensities" if cal else
                 "; uncalibrated: flash scale and white balance estimated")
    return text
