"""``uvbrdf import materialgan DIR --out CAPTURE``: a public capture dataset as a uvbrdf capture.

Reads a folder in the MaterialGAN layout (Guo et al. 2020: square 8-bit gamma-2.2 PNGs rectified
to the sample plane, positions in centimetres, y up; :mod:`uvbrdf.capture.files.materialgan`) and
writes a ``kind: "rectified"`` capture directory that ``uvbrdf align`` and ``uvbrdf reconstruct``
read.
"""

from __future__ import annotations

import argparse

HELP = "import a public capture dataset (MaterialGAN layout) as a rectified capture"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("format", choices=["materialgan"], help="the dataset's layout")
    parser.add_argument("src", help="the dataset's capture folder (00.png ... and geometry)")
    parser.add_argument("--out", required=True, help="capture directory to write")
    parser.add_argument("--force", action="store_true",
                        help="replace an existing capture directory at --out")
    parser.add_argument("--overwrite", action="store_true",
                        help="deprecated spelling of --force")


def run(args: argparse.Namespace) -> int:
    import warnings
    from pathlib import Path

    from uvbrdf.capture.files.capture_io import read_capture
    from uvbrdf.capture.files.materialgan import import_materialgan
    from uvbrdf.errors import UvbrdfError

    if Path(args.out).exists() and not Path(args.out).is_dir():
        raise UvbrdfError(f"--out {args.out}: is a file, not a folder; choose another --out")
    if args.overwrite:
        warnings.warn("--overwrite is deprecated and will be removed; use --force (the same "
                      "meaning, as in every other command)", UserWarning, stacklevel=1)
    out = import_materialgan(args.src, args.out, overwrite=args.force or args.overwrite)
    cap = read_capture(out)
    src = cap.extra["source"]
    assert cap.plane is not None
    z = [float(p.camera_position[2]) for p in cap.photos if p.camera_position is not None]
    print(f"wrote {out}: {len(cap)} photos of {src['pixels']} px over {100 * cap.plane[0]:.4g} cm "
          f"({1e3 * cap.plane[0] / src['pixels']:.4g} mm per pixel), camera "
          f"{100 * min(z):.3g}-{100 * max(z):.3g} cm above the plane, geometry from "
          f"{src['layout']}, encoding gamma2.2")
    print("  flash power is an uncalibrated renderer scale: reconstruction estimates the scale "
          "and white balance")
    for n in src["notes"]:
        print(f"  note: {n}")
    return 0
