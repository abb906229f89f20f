"""``uvbrdf target``: write the printable four-checkerboard target (PDF, PNG, JSON layout).

Writes ``OUT.pdf`` at the paper's exact physical size (print at 100 %, "actual size"), ``OUT.png``
at ``--dpi`` and ``OUT.json``, the layout that ``capture.json`` refers to
(:mod:`uvbrdf.capture.printed_target.target`).  Check the printed scale bar (and a square) with a
ruler.
"""

from __future__ import annotations

import argparse

HELP = "write the printable four-checkerboard target (PDF, PNG, JSON layout)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--paper", default="A4", choices=["A4", "Letter", "A5"],
                        help="paper size (default A4)")
    parser.add_argument("--out", default="target.pdf",
                        help="PDF to write; the PNG and JSON go beside it (default target.pdf)")
    parser.add_argument("--window-mm", nargs=2, type=float, metavar=("W", "H"), default=None,
                        help="sample window width and height in mm (default 100 100; A5 80 80)")
    parser.add_argument("--square-mm", type=float, default=None,
                        help="checker square side in mm (default 7; A5 6)")
    parser.add_argument("--charuco", action="store_true",
                        help="ChArUco boards (DICT_6X6_250 markers): survive partial occlusion")
    parser.add_argument("--dpi", type=float, default=300.0, help="PNG resolution (default 300)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from uvbrdf.capture.printed_target.target import write_target
    from uvbrdf.capture.printed_target.target_layout import default_layout
    from uvbrdf.common.budget import check_bytes
    from uvbrdf.common.outputs import OutputTransaction
    from uvbrdf.errors import UvbrdfError

    if not 0 < args.dpi < float("inf"):
        raise UvbrdfError(f"--dpi must be a positive number, got {args.dpi:g}; e.g. --dpi 300")
    out = Path(args.out)
    if out.is_dir():
        raise UvbrdfError(f"--out {out}: is a folder, where the PDF's file name is expected; "
                          f"give a file name, e.g. --out {out / 'target.pdf'}")
    if out.suffix.lower() != ".pdf":
        out = out.with_suffix(".pdf")
    window = tuple(args.window_mm) if args.window_mm else None
    lay = default_layout(args.paper, window_mm=window, square_mm=args.square_mm,
                         charuco=args.charuco)
    pw, ph = lay.paper_size
    check_bytes(48.0 * (pw / 0.0254 * args.dpi) * (ph / 0.0254 * args.dpi),
                f"--dpi {args.dpi:g}", "use a smaller --dpi (300-1200 is plenty for printing)")
    with OutputTransaction(force=args.force) as tx:
        tmp = tx.files_in(out.parent, [out.name, out.with_suffix(".png").name,
                                       out.with_suffix(".json").name])
        written = write_target(lay, tmp / out.name, dpi=args.dpi)
    paths = {k: out.parent / p.name for k, p in written.items()}
    w, h = lay.window_size
    print(f"target on {lay.paper}: window {w * 1e3:.0f} x {h * 1e3:.0f} mm, squares "
          f"{lay.boards[0].square * 1e3:g} mm, boards "
          + ", ".join(f"{b.id} {b.cols}x{b.rows}" for b in lay.boards))
    for kind, p in paths.items():
        print(f"  {kind}: {p}")
    print("print the PDF at 100 % (actual size) and check its scale bar with a ruler")
    return 0
