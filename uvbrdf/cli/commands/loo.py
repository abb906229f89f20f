"""``uvbrdf loo``: leave-one-out BRDF recovery over a library (Sec. 3.2, Fig. 3).

For every material of the library, the dictionary of Eq. (3) is the other materials; each
sampled method takes ``--samples`` measurements per trial, recovers the BRDF and is scored on the
whole table (:func:`uvbrdf.sampling.loo.leave_one_out`), together with the whole-table baselines
(dictionary floor, Cook-Torrance fit, bivariate model).  Prints the summary table (median / mean
per method and metric) and writes ``<out>/loo_<library>_<grid>.json`` and the Fig. 3 plot
``<out>/loo_<library>_<grid>.png``.

The library is a built-in one (``--library synthetic | merl-nbrdf | merl``; real MERL files come
from ``--data-dir`` or ``$UVBRDF_MERL_DIR``, e.g. ``uvbrdf loo --library merl --resolution
merl`` at full resolution) or any table of one's own (``--table FILE.npz`` holding ``table``
(M, N, 3), ``grid`` = (n_theta_h, n_theta_d, n_phi_d) with N their product, and optionally
``names``; negative values = unmeasured).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from uvbrdf.errors import UvbrdfError

HELP = "leave-one-out BRDF recovery over a library (Sec. 3.2, Fig. 3)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from uvbrdf.sampling.loo import ALPHA_GRID
    from uvbrdf.sampling.operators import METHODS, RANDOM_METHODS
    from uvbrdf.sampling.recover import FIT_SPACES

    known = list(METHODS) + [m for m in RANDOM_METHODS if m not in METHODS]
    src = parser.add_mutually_exclusive_group()
    src.add_argument("--library", default="merl-nbrdf",
                     choices=["synthetic", "merl-nbrdf", "merl"],
                     help="built-in library (default merl-nbrdf)")
    src.add_argument("--table", type=Path, default=None, metavar="FILE.npz",
                     help="your own library: .npz with table (M, N, 3), grid (3 ints), "
                          "optional names")
    parser.add_argument("--resolution", default="medium",
                        help="grid of a built-in library: merl, half, medium, coarse or "
                             "NH,ND,NP (default medium)")
    parser.add_argument("--data-dir", default=None,
                        help="folder with the library's source data (default "
                             "$UVBRDF_DATA_DIR / $UVBRDF_MERL_DIR / the fetch cache)")
    parser.add_argument("--methods", default=",".join(METHODS),
                        help=f"comma-separated sampled methods from {', '.join(known)} "
                             f"(default {','.join(METHODS)})")
    parser.add_argument("--samples", type=int, default=20, help="samples per material (20)")
    parser.add_argument("--trials", type=int, default=5, help="random trials per method (5)")
    parser.add_argument("--interp", default="nearest", choices=("nearest", "trilinear"),
                        help="how samples read the table (default nearest, MERL's rule)")
    parser.add_argument("--fit-space", default="log", choices=FIT_SPACES,
                        help="norm of the data term of Eq. (3) (default log: the chapter's "
                             "estimator; plain = Eq. (3) as written)")
    parser.add_argument("--alpha", default="cv",
                        help="dimensionless l1 penalty, or 'cv' to cross-validate it over the "
                             f"training materials from {list(ALPHA_GRID)} (default cv)")
    parser.add_argument("--noise", type=float, default=0.0,
                        help="relative measurement noise sigma (default 0)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--no-baselines", action="store_true",
                        help="skip the floor, Cook-Torrance and bivariate-model baselines")
    parser.add_argument("--out", type=Path, default=Path("results"),
                        help="output folder (default results/)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def read_table(path: Path):
    """Read a user's library ``.npz``: returns (table (M, N, 3) float32, Grid, names)."""
    from uvbrdf.brdf.grid import as_grid

    if not path.is_file():
        raise UvbrdfError(f"{path}: no such file; give an .npz with arrays 'table' (M, N, 3) "
                          "and 'grid' (n_theta_h, n_theta_d, n_phi_d)")
    import zipfile

    if not zipfile.is_zipfile(path):
        raise UvbrdfError(f"{path}: not an .npz archive (a text or other file named .npz?); "
                          "save the table with numpy.savez(path, table=..., grid=...)")
    try:
        with np.load(path, allow_pickle=False) as z:
            if "table" not in z or "grid" not in z:
                raise UvbrdfError(f"{path}: needs arrays 'table' and 'grid'; has "
                                  f"{sorted(z.files)}")
            table = np.asarray(z["table"], dtype=np.float32)
            grid = as_grid(tuple(int(x) for x in np.asarray(z["grid"]).ravel()))
            names = [str(n) for n in z["names"]] if "names" in z else None
    except UvbrdfError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile) as e:
        why = "it holds Python objects (pickled arrays), which uvbrdf never loads" \
            if "pickle" in str(e) else str(e)
        raise UvbrdfError(f"{path}: not a readable .npz ({why}); save plain numeric arrays "
                          "table, grid [, names]") from None
    if table.ndim != 3 or table.shape[1:] != (grid.size, 3):
        raise UvbrdfError(f"{path}: table has shape {table.shape}, expected (M, {grid.size}, 3) "
                          f"for grid {grid.shape}")
    if table.shape[0] < 2:
        raise UvbrdfError(f"{path}: leave-one-out needs at least 2 materials, the table holds "
                          f"{table.shape[0]}; add materials")
    if names is not None and len(names) != table.shape[0]:
        raise UvbrdfError(f"{path}: {len(names)} names for {table.shape[0]} materials; give one "
                          "name per material (or none)")
    bad = ~np.isfinite(table)
    if bad.any():
        raise UvbrdfError(f"{path}: the table holds {int(bad.sum()):,} NaN/infinite values; mark "
                          "unmeasured cells with a negative value (the MERL convention)")
    measured = np.all(table >= 0, axis=(0, 2))
    if not measured.any():
        raise UvbrdfError(f"{path}: no bin is measured (>= 0) in every material; leave-one-out "
                          "samples bins that all materials measured: drop the materials "
                          "without data")
    return table, grid, names


def run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")

    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    if not methods:
        raise UvbrdfError("--methods: give at least one sampled method")
    if args.samples < 1 or args.trials < 1:
        raise UvbrdfError(f"--samples and --trials must be positive, got {args.samples} and "
                          f"{args.trials}")
    if not 0 <= args.noise < float("inf"):
        raise UvbrdfError(f"--noise must be a finite number >= 0, got {args.noise}")
    alpha: float | str
    if args.alpha == "cv":
        alpha = "cv"
    else:
        try:
            alpha = float(args.alpha)
        except ValueError:
            raise UvbrdfError(f"--alpha {args.alpha!r}: give a number >= 0 or 'cv'") from None
        if not 0 <= alpha < float("inf"):
            raise UvbrdfError(f"--alpha {args.alpha!r}: give a finite number >= 0 or 'cv'")
    from uvbrdf.brdf.grid import as_grid
    from uvbrdf.common.outputs import OutputTransaction

    if args.table is None:
        n_bins = as_grid(args.resolution).size
        if args.samples > n_bins:
            raise UvbrdfError(f"--samples {args.samples}: more than the {n_bins:,} bins of the "
                              f"{args.resolution} grid; the paper uses 20")
    with OutputTransaction(force=args.force) as tx:
        folder = tx.files_in(args.out)
        return _loo(args, methods, alpha, folder)


def _loo(args: argparse.Namespace, methods: tuple[str, ...], alpha: float | str,
         folder: Path) -> int:
    from uvbrdf.common.budget import check_bytes
    from uvbrdf.sampling.loo import figure_errors, leave_one_out, prepare

    t0 = time.time()
    if args.table is not None:
        table, grid, names = read_table(args.table)
        label = args.table.stem
    else:
        from uvbrdf.library.core import load_library

        lib = load_library(args.library, args.resolution, data_dir=args.data_dir,
                           progress=not args.no_progress)
        table, grid, names, label = lib.table, lib.grid, lib.names, args.library
    print(f"{label}: {table.shape[0]} materials on grid {grid.shape} "
          f"({time.time() - t0:.1f} s to load)")
    if args.samples > grid.size:
        raise UvbrdfError(f"--samples {args.samples}: more than the {grid.size:,} bins of the "
                          f"grid {grid.shape}; the paper uses 20")
    # per trial and method: the sampled dictionary (materials x samples x RGB, float64) for every
    # left-out material, and its regularisation path
    check_bytes(64.0 * table.shape[0] ** 2 * args.samples * 3, f"--samples {args.samples} with "
                f"{table.shape[0]} materials", "use fewer --samples (the paper uses 20)")
    setup = prepare(table, grid, names, progress=not args.no_progress)
    res = leave_one_out(setup, methods=methods, n_samples=args.samples, trials=args.trials,
                        interp=args.interp, noise=args.noise, alpha=alpha,
                        fit_space=args.fit_space, baselines=not args.no_baselines,
                        seed=args.seed, progress=not args.no_progress)
    res.config["library"] = label
    print(res.markdown())
    nh, nd, npd = grid.shape
    stem = f"loo_{label}_{nh}x{nd}x{npd}"
    res.save(folder / f"{stem}.json")
    figure_errors(res, path=folder / f"{stem}.png")
    print(f"wrote {args.out / f'{stem}.json'} and {args.out / f'{stem}.png'} "
          f"({res.timings['total']:.1f} s)")
    return 0
