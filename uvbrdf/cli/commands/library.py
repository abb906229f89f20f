"""``uvbrdf library NAME``: tabulate a material library and write its figure.

``NAME`` is a built-in library or the path of any Neural-BRDF zip of the ``merl_nbrdf.zip``
format (``<material>.h5`` Keras weight files; identified and cached by its own sha256).
Tabulates (or loads from the cache) the library at the requested resolution, prints its size,
trait groups and provenance, and writes ``<out>/library_<NAME>_<resolution>.png`` (univariate
slices on a log scale and spheres under a collocated light,
:func:`uvbrdf.library.figure.library_figure`).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

HELP = "tabulate a material library and write its figure"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", help="synthetic | merl-nbrdf | merl, or the path of any "
                                     "Neural-BRDF .zip of the merl_nbrdf.zip format")
    parser.add_argument("--resolution", default="medium",
                        help="grid: merl, half, medium, coarse or NH,ND,NP (default medium)")
    parser.add_argument("--data-dir", default=None,
                        help="folder with the source data (merl_nbrdf.zip, or MERL .binary "
                             "files); default $UVBRDF_DATA_DIR / $UVBRDF_MERL_DIR / the cache")
    parser.add_argument("--out", default="results", help="output folder (default results/)")
    parser.add_argument("--materials", default=None,
                        help="comma-separated names to show in the figure (default: 8 spread)")
    parser.add_argument("--no-cache", action="store_true", help="do not read/write the cache")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from uvbrdf.common.outputs import OutputTransaction

    with OutputTransaction(force=args.force) as tx:
        folder = tx.files_in(args.out)
        return _library(args, folder)


def _library(args: argparse.Namespace, folder: Path) -> int:
    from uvbrdf.errors import UvbrdfError
    from uvbrdf.library.core import LIBRARIES, load_source
    from uvbrdf.library.figure import library_figure

    if args.name not in LIBRARIES and not args.name.endswith(".zip"):
        raise UvbrdfError(f"library {args.name!r}: give one of {', '.join(LIBRARIES)} or a "
                          "Neural-BRDF .zip")
    t0 = time.time()
    lib = load_source(args.name, args.resolution, data_dir=args.data_dir,
                      cache=not args.no_cache, progress=not args.no_progress)
    dt = time.time() - t0
    print(f"{lib!r}: table {lib.table.shape} float32 ({lib.table.nbytes / 1e6:.0f} MB), "
          f"{dt:.1f} s")
    for trait, idx in lib.trait_groups().items():
        print(f"  {trait:22s} {len(idx):3d} materials")
    print(f"  source: {lib.provenance.get('source', '?')[:120]}")
    print(f"  licence: {lib.provenance.get('licence', '?')}")
    names = [s.strip() for s in args.materials.split(",")] if args.materials else None
    nh, nd, npd = lib.grid.shape
    label = Path(args.name).stem if args.name.endswith(".zip") else args.name
    name = f"library_{label}_{nh}x{nd}x{npd}.png"
    library_figure(lib, names, folder / name)
    print(f"  figure: {Path(args.out) / name}")
    return 0
