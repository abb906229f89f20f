"""``uvbrdf recover``: a whole BRDF from univariate samples and a dictionary (Sec. 3.2, Eq. 3).

Reads the samples CSV of ``uvbrdf identify`` (columns ``theta_h_deg, r, g, b`` and optionally
``theta_d_deg``, one fixed flash/lens offset), recovers the whole table with the library as
the dictionary (:func:`uvbrdf.sampling.recover.recover`; default option ``safe``, the one
``uvbrdf loo --targets`` recommends, chosen by leave-one-cluster-out inside MERL; ``--prior
none`` is the paper's Eq. 3) and writes it: ``.binary`` as a MERL file (resampled to MERL's
90 x 90 x 180 grid), ``.npz`` as a table on the library's grid (``table`` (1, N, 3), ``grid``,
``names``: readable by ``uvbrdf loo --table/--targets``).

It also says how far the samples lie from the dictionary's span
(:func:`uvbrdf.sampling.span.span_check`): the samples' held-out residual under Eq. (3) against
the same residual of the dictionary's own materials recovered without themselves and without
their whole family, with a warning when the material looks like one the dictionary never saw.
Exit status 0, or 2 on bad input (one line).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from uvbrdf.errors import UvbrdfError

HELP = "recover a whole BRDF from univariate samples with a dictionary (Sec. 3.2, Eq. 3)"

OUT_SUFFIXES = (".binary", ".npz")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from uvbrdf.sampling.priors import PRIORS

    parser.add_argument("samples", metavar="SAMPLES.csv",
                        help="CSV with columns theta_h_deg, r, g, b [, theta_d_deg] (as for "
                             "uvbrdf identify)")
    parser.add_argument("--library", default="merl-nbrdf",
                        help="the dictionary: synthetic | merl-nbrdf | merl, a Neural-BRDF "
                             ".zip or an .npz table (default merl-nbrdf)")
    parser.add_argument("--resolution", default="medium",
                        help="grid of a built-in library (default medium)")
    parser.add_argument("--data-dir", default=None,
                        help="folder with the library's source data (default $UVBRDF_DATA_DIR)")
    parser.add_argument("--prior", default="safe", choices=PRIORS,
                        help="recovery option (default safe; none = the paper's Eq. 3)")
    parser.add_argument("--theta-d", type=float, default=None, metavar="DEG",
                        help="fixed flash/lens offset theta_d in degrees (default: the "
                             "theta_d_deg column, else 0)")
    parser.add_argument("--out", type=Path, default=Path("recovered.npz"),
                        help="output: .binary (MERL file) or .npz (table on the library's "
                             "grid); default recovered.npz")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from uvbrdf.cli.commands.identify import read_samples, resolve_theta_d
    from uvbrdf.common.outputs import OutputTransaction

    out = Path(args.out)
    if out.is_dir():
        raise UvbrdfError(f"--out {out}: is a folder, where the recovered BRDF's file is "
                          f"expected; give a file name, e.g. --out {out / 'recovered.npz'}")
    if out.suffix not in OUT_SUFFIXES:
        raise UvbrdfError(f"--out {out}: give a .binary (MERL file) or .npz (table) path")
    theta_h, values, td_file = read_samples(Path(args.samples))
    td = resolve_theta_d(args.theta_d, td_file, args.samples)
    if len(theta_h) < 5:
        raise UvbrdfError(f"{args.samples}: {len(theta_h)} samples; the held-out check needs "
                          "at least 5 (the paper uses 20)")
    if np.any(values < 0):
        raise UvbrdfError(f"{args.samples}: negative BRDF values; give measured reflectance "
                          "(1/sr) >= 0")
    with OutputTransaction(force=getattr(args, "force", False)) as tx:
        tmp = tx.file(out, what="--out")
        return _recover(args, theta_h, values, td, tmp)


def _recover(args: argparse.Namespace, theta_h: np.ndarray, values: np.ndarray, td: float,
             tmp: Path) -> int:
    from uvbrdf.brdf.grid import MERL_GRID
    from uvbrdf.brdf.merl import write_merl
    from uvbrdf.brdf.tabulated import TabulatedBRDF
    from uvbrdf.library.core import load_source
    from uvbrdf.sampling.clusters import library_clusters
    from uvbrdf.sampling.recover import recover
    from uvbrdf.sampling.samples import at_angles
    from uvbrdf.sampling.span import span_check

    lib = load_source(args.library, args.resolution, data_dir=args.data_dir,
                      progress=not args.no_progress)
    grid = lib.grid
    S = at_angles(grid, theta_h, np.full_like(theta_h, td), np.zeros_like(theta_h))
    D = np.maximum(lib.table, 0.0)
    rec = recover(S, values, D, alpha=0.0, space="log", prior=args.prior)
    table = rec.table(D)
    labels, how = library_clusters(lib.names, lib.table, grid)
    chk = span_check(S, values, D, labels)
    name = Path(args.samples).stem
    if tmp.suffix == ".binary":
        write_merl(tmp, TabulatedBRDF(grid, table.astype(np.float64)).resample(MERL_GRID))
    else:
        np.savez(tmp, table=table[None].astype(np.float32), grid=np.array(grid.shape),
                 names=np.array([name]), format=np.array("uvbrdf-recovered-table/1"))
    print(f"{len(theta_h)} samples, theta_d = {np.degrees(td):.3g} deg; dictionary "
          f"{Path(args.library).stem if args.library.endswith(('.zip', '.npz')) else args.library}"
          f" ({len(lib.names)} materials, grid {grid.shape}, {len(set(labels))} clusters by "
          f"{how}); option {args.prior}")
    print(chk.message())
    print(f"wrote {args.out}")
    return 0
