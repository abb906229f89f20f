"""``uvbrdf align CAPTURE_DIR --out stack.npz``: detect the boards, align the photos, write a stack.

Reads a capture directory (format in :mod:`uvbrdf.capture.files.capture_io`), finds the four boards
of the target in every photo, estimates the camera poses, rectifies the photos onto the sample
window at
``--mm-per-pixel`` and writes an :class:`uvbrdf.capture.stack.AlignedStack` (one ``.npz``).  Photos
whose boards are not all found, that are blurred or mostly saturated are dropped with a reason
(kept in the stack's ``meta``).  An ``--out`` ending in ``.zarr`` streams the photos one at a time
into a chunked stack instead (:func:`uvbrdf.capture.alignment.chunked.align_capture_chunked`:
memory does not grow with the number of photos), the per-photo work in this process, on ``--workers
N`` local
processes or on the dask cluster at ``--scheduler ADDRESS`` (docs/cluster.md).
"""

from __future__ import annotations

import argparse
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from uvbrdf.capture.alignment.align import AlignOptions

HELP = "detect the boards, align the photos and write an aligned stack"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("capture_dir", help="capture directory holding capture.json")
    parser.add_argument("--out", default="stack.npz",
                        help="aligned stack to write: .npz (in memory), or .zarr (a chunked "
                             "stack, streamed photo by photo)")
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
    parser.add_argument("--chunk", type=int, default=256, metavar="PX",
                        help="pixels a side of a chunk of a .zarr stack (default 256)")
    parser.add_argument("--workers", type=int, default=0, metavar="N",
                        help="streamed (.zarr): rectify on a local dask cluster of N processes")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="streamed (.zarr): rectify on the dask cluster at this address")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from uvbrdf.capture.alignment.align import align_capture
    from uvbrdf.capture.files.capture_io import read_capture
    from uvbrdf.common.outputs import OutputTransaction
    from uvbrdf.errors import UvbrdfError

    mm = 0.5 if args.mm_per_pixel is None else args.mm_per_pixel
    if not 0 < mm < float("inf"):
        raise UvbrdfError(f"--mm-per-pixel must be a positive number, got {args.mm_per_pixel}; "
                          "e.g. 0.5")
    if args.min_photos < 1:
        raise UvbrdfError(f"--min-photos must be >= 1, got {args.min_photos}")
    out = Path(args.out)
    if out.is_dir() and out.suffix != ".zarr":
        raise UvbrdfError(f"--out {out}: is a folder, where the stack file is expected; give a "
                          f"file name, e.g. --out {out / 'stack.npz'}")
    if out.suffix == ".zarr":
        return _run_chunked(args, out, mm)
    if args.workers or args.scheduler:
        raise UvbrdfError("--workers/--scheduler stream into a chunked stack: give an --out "
                          "ending in .zarr")
    if out.suffix != ".npz":
        out = out.with_suffix(".npz")
    cap = read_capture(args.capture_dir)
    check_align_budget(cap, mm, args.region)
    with OutputTransaction(force=args.force) as tx:
        tmp = tx.file(out)
        stack = align_capture(cap.root, mm * 1e-3, _options(args),
                              progress=not args.no_progress, verbose=True)
        _warn_grey(stack)
        stack.save(tmp)
    m = stack.meta
    if m.get("kind") == "rectified" and args.mm_per_pixel is not None \
            and abs(args.mm_per_pixel - stack.pixel_size * 1e3) > 1e-6:
        warnings.warn(f"--mm-per-pixel {args.mm_per_pixel:g} ignored: the capture is already "
                      f"rectified at {stack.pixel_size * 1e3:.4g} mm per pixel", stacklevel=1)
    h, w = stack.shape
    src = m.get("camera", {}).get("source", "?") if m.get("kind") != "rectified" else \
        "pre-rectified"
    print(f"wrote {out}: {stack.n_photos} photos, {w} x {h} pixels of "
          f"{stack.pixel_size * 1e3:.4g} mm, camera {src}")
    if m.get("reprojection_rms_px"):
        print(f"  reprojection RMS median {np.median(m['reprojection_rms_px']):.3f} px, "
              f"valid pixels {100 * stack.valid.mean():.1f} %")
    return 0


def _options(args: argparse.Namespace) -> AlignOptions:
    """The alignment's options from the command line."""
    from uvbrdf.capture.alignment.align import AlignOptions

    return AlignOptions(region=args.region, min_boards=args.min_boards,
                        min_photos=args.min_photos, intrinsics=args.intrinsics)


def _run_chunked(args: argparse.Namespace, out: Any, mm: float) -> int:
    """``--out S.zarr``: the streamed alignment into a chunked stack."""
    from uvbrdf.capture.alignment.chunked import align_capture_chunked, is_chunked_stack
    from uvbrdf.common.outputs import OutputTransaction
    from uvbrdf.common.tasks import connect
    from uvbrdf.errors import UvbrdfError

    if args.chunk < 1:
        raise UvbrdfError(f"--chunk must be >= 1 pixel, got {args.chunk}")
    with OutputTransaction(force=args.force) as tx:
        tmp = tx.folder(out, ours=is_chunked_stack, replace=True)
        with connect(args.workers, args.scheduler) as client:
            cs = align_capture_chunked(args.capture_dir, tmp, mm * 1e-3, _options(args),
                                       chunk=args.chunk, client=client, overwrite=True,
                                       progress=not args.no_progress, verbose=True)
    h, w = cs.shape
    print(f"wrote {out}: {cs.n_photos} photos, {w} x {h} pixels of "
          f"{cs.pixel_size * 1e3:.4g} mm in chunks of {cs.chunk[0]} x {cs.chunk[1]} (streamed)")
    return 0


def check_align_budget(cap: Any, mm_per_pixel: float, region: str = "window") -> None:
    """Refuse, before reading any photo, an aligned stack too large for the memory limit
    (:func:`uvbrdf.common.budget.check_bytes`): photos x rectified pixels x ~24 bytes."""
    from uvbrdf.common.budget import check_bytes

    px = mm_per_pixel * 1e-3
    if cap.kind == "photos" and cap.target is not None:
        if region == "window":
            ww, wh = cap.target.window_size
        else:
            x0, x1, y0, y1 = cap.target.extent()
            ww, wh = x1 - x0, y1 - y0
        # photos x pixels x (RGB float32 + validity + resampling temporaries)
        check_bytes(max(len(cap), 1) * (ww / px) * (wh / px) * 24.0,
                    f"--mm-per-pixel {mm_per_pixel:g} ({ww / px:.3g} x {wh / px:.3g} pixels x "
                    f"{len(cap)} photos)", "use a larger --mm-per-pixel (0.5 is the default), or "
                    "stream the photos into a chunked stack with `uvbrdf align --out S.zarr`")


def _warn_grey(stack: Any) -> None:
    """Warn when every photo is grey-scale (R = G = B): no colour can be recovered."""
    i = stack.intensities
    if np.array_equal(i[..., 0], i[..., 1]) and np.array_equal(i[..., 1], i[..., 2]):
        warnings.warn("the photos are grey-scale (R = G = B in every pixel): the reconstruction "
                      "will have no colour; take colour photos (or ignore this for a grey "
                      "sample)", UserWarning, stacklevel=2)
