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
``names``; negative values = unmeasured); ``--library`` also takes the path of any Neural-BRDF
zip of the ``merl_nbrdf.zip`` format or of such an ``.npz``.

**Cross-library** (``--targets SPEC``): the library is a fixed dictionary and the materials of
``SPEC`` (a library name, a Neural-BRDF ``.zip`` or an ``.npz`` table on the same grid) are
recovered with it (:func:`uvbrdf.sampling.transfer.cross_library`), under each recovery option
of ``--priors`` (:data:`uvbrdf.sampling.priors.PRIORS`; ``none`` = Eq. (3)); the same options
are scored in-database (a leave-one-out over the dictionary, :func:`uvbrdf.sampling.transfer.
in_database`) beside it, and leave-one-cluster-out (:func:`uvbrdf.sampling.transfer.
leave_one_cluster_out`: each dictionary material recovered without its whole family, the
stand-in for a material the dictionary never saw). One line names the recommended option and
how it was chosen (:func:`uvbrdf.sampling.transfer.recommend_option`: fewest trials worse than
predicting zero, then the lowest median, on the leave-one-cluster-out run; no target is looked
at). Writes ``<out>/transfer_<dictionary>_to_<targets>_<grid>.json`` (with ``recommended``).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from uvbrdf.errors import UvbrdfError

HELP = "leave-one-out BRDF recovery over a library (Sec. 3.2, Fig. 3)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from uvbrdf.sampling.loo import ALPHA_GRID
    from uvbrdf.sampling.operators import METHODS, RANDOM_METHODS
    from uvbrdf.sampling.priors import PRIORS
    from uvbrdf.sampling.recover import FIT_SPACES

    known = list(METHODS) + [m for m in RANDOM_METHODS if m not in METHODS]
    src = parser.add_mutually_exclusive_group()
    src.add_argument("--library", default="merl-nbrdf",
                     help="synthetic | merl-nbrdf | merl, or a Neural-BRDF .zip / .npz table "
                          "(default merl-nbrdf)")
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
    parser.add_argument("--targets", default=None, metavar="SPEC",
                        help="cross-library: recover the materials of SPEC (synthetic | "
                             "merl-nbrdf | merl | a Neural-BRDF .zip | an .npz table) with the "
                             "library as a fixed dictionary")
    parser.add_argument("--priors", default="none,robust,safe",
                        help="cross-library: comma-separated recovery options from "
                             f"{', '.join(PRIORS)} (default none,robust,safe); the one to use "
                             "is recommended by leave-one-cluster-out inside the dictionary")
    parser.add_argument("--choose", default="none",
                        choices=("none", "split", "in-database", "cluster"),
                        help="cross-library: choose the options' parameters on the declared "
                             "choice half of the targets (split), by leave-one-out inside "
                             "the dictionary (in-database) or by leave-one-cluster-out inside "
                             "it (cluster, also safe's); default none = the defaults")
    parser.add_argument("--out", type=Path, default=Path("results"),
                        help="output folder (default results/)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def read_table(path: Path):
    """Read a user's library ``.npz``: returns (table (M, N, 3) float32, Grid, names)."""
    import numpy as np

    from uvbrdf.library.core import read_table_npz

    lib = read_table_npz(path)
    table, grid, names = lib.table, lib.grid, lib.names
    if table.shape[0] < 2:
        raise UvbrdfError(f"{path}: leave-one-out needs at least 2 materials, the table holds "
                          f"{table.shape[0]}; add materials")
    measured = np.all(table >= 0, axis=(0, 2))
    if not measured.any():
        raise UvbrdfError(f"{path}: no bin is measured (>= 0) in every material; leave-one-out "
                          "samples bins that all materials measured: drop the materials "
                          "without data")
    return table, grid, names


def _label(spec: str) -> str:
    p = Path(spec)
    return p.stem if p.suffix in (".zip", ".npz") else spec


def _run_transfer(args: argparse.Namespace, methods: tuple[str, ...], alpha: float | str,
                  table, grid, names, label: str, folder: Path) -> int:  # noqa: ANN001
    """Cross-library and in-database recovery (``--targets``), written into ``folder`` (the
    output transaction's)."""
    import json

    from uvbrdf.library.core import load_source
    from uvbrdf.sampling.transfer import (
        CHOICE_GRID,
        SAFE_CHOICE_GRID,
        choose_parameters,
        cross_library,
        in_database,
        leave_one_cluster_out,
        prepare_transfer,
        recommend_option,
        transfer_table,
    )

    if alpha == "cv":
        alpha = 0.0     # chapter 02's cross-validation picks 0 for univariate samples
    priors = tuple(p.strip() for p in args.priors.split(",") if p.strip())
    if not priors:
        raise UvbrdfError("--priors: give at least one recovery option")
    tgt = load_source(args.targets, grid, data_dir=args.data_dir,
                      progress=not args.no_progress)
    if tgt.grid != grid:
        raise UvbrdfError(f"--targets {args.targets}: grid {tgt.grid.shape} differs from the "
                          f"dictionary's {grid.shape}; tabulate both on one grid "
                          "(--resolution)")
    tlabel = _label(args.targets)
    print(f"targets {tlabel}: {len(tgt)} materials")
    ts = prepare_transfer(table, tgt.table, grid, dictionary_names=names,
                          target_names=tgt.names, dictionary_label=label,
                          target_label=tlabel, progress=not args.no_progress)
    kw = dict(methods=methods, priors=priors, n_samples=args.samples, trials=args.trials,
              alpha=float(alpha), noise=args.noise, fit_space=args.fit_space,
              baselines=not args.no_baselines, seed=args.seed, progress=not args.no_progress)
    choice = None
    if args.choose != "none":
        grid_c = CHOICE_GRID + (SAFE_CHOICE_GRID if args.choose == "cluster" else ())
        params, choice = choose_parameters(ts, on=args.choose, n_samples=args.samples,
                                           trials=args.trials, fit_space=args.fit_space,
                                           alpha=float(alpha), seed=args.seed + 1,
                                           grid=grid_c)
        kw["params"] = params
        print(f"parameters chosen {args.choose}: {choice['params']}")
    cross = cross_library(ts, **kw)
    indb = in_database(ts, **kw)
    loco = leave_one_cluster_out(ts, **{**kw, "methods": ("univariate",)})
    cols = {f"in-database ({label})": indb,
            f"leave-one-cluster-out ({label})": loco, f"{label} -> {tlabel}": cross}
    print("median cosine error (share of trials worse than predicting zero):")
    print(transfer_table(cols))
    rec = recommend_option(loco, options=priors)
    print(rec["line"])
    nh, nd, npd = grid.shape
    name = f"transfer_{label}_to_{tlabel}_{nh}x{nd}x{npd}.json"
    (folder / name).write_text(json.dumps({"cross_library": cross.to_dict(),
                                           "in_database": indb.to_dict(),
                                           "leave_one_cluster_out": loco.to_dict(),
                                           "recommended": rec, "choice": choice},
                                          indent=1))
    print(f"wrote {args.out / name}")
    return 0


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
    from uvbrdf.sampling.loo import leave_one_out
    from uvbrdf.sampling.loo_errors import prepare
    from uvbrdf.sampling.loo_result import figure_errors

    t0 = time.time()
    if args.table is not None:
        table, grid, names = read_table(args.table)
        label = args.table.stem
    else:
        from uvbrdf.library.core import load_source

        lib = load_source(args.library, args.resolution, data_dir=args.data_dir,
                          progress=not args.no_progress)
        table, grid, names, label = lib.table, lib.grid, lib.names, _label(args.library)
    print(f"{label}: {table.shape[0]} materials on grid {grid.shape} "
          f"({time.time() - t0:.1f} s to load)")
    if args.samples > grid.size:
        raise UvbrdfError(f"--samples {args.samples}: more than the {grid.size:,} bins of the "
                          f"grid {grid.shape}; the paper uses 20")
    # per trial and method: the sampled dictionary (materials x samples x RGB, float64) for every
    # left-out material, and its regularisation path
    check_bytes(64.0 * table.shape[0] ** 2 * args.samples * 3, f"--samples {args.samples} with "
                f"{table.shape[0]} materials", "use fewer --samples (the paper uses 20)")
    if args.targets is not None:
        return _run_transfer(args, methods, alpha, table, grid, names, label, folder)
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
