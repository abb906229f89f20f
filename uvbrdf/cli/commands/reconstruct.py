"""``uvbrdf reconstruct CAPTURE_OR_STACK --out DIR``: per-pixel normals and SV-BRDFs (Sec. 4).

The input is a capture directory (raw photos with the target, or a pre-rectified capture; aligned
with :func:`uvbrdf.capture.alignment.align.align_capture`), a saved aligned stack (``.npz``) or a
chunked stack (a ``.zarr`` folder from ``uvbrdf align --out S.zarr``).  A chunked stack, or any of
``--tile``, ``--workers`` and ``--scheduler``, reconstructs tile by tile
(:func:`uvbrdf.svbrdf.tiled.reconstruct_tiled`) into a resumable store (``--tiles``, default
``OUT.tiles.zarr`` beside ``--out``): a re-run after an interruption resumes from the finished
tiles (``--restart`` starts over); the tiles run in this process, on a local cluster of
``--workers N`` processes or on the dask cluster at ``--scheduler ADDRESS`` (docs/cluster.md).
Writes
``DIR/reconstruction.npz`` (load with :meth:`uvbrdf.svbrdf.result.Reconstruction.load`), PNG maps
(normals, abundances, residual, theta_h coverage, normal uncertainty), ``DIR/summary.json`` and
``DIR/run.json`` (timings: the only run-dependent values, kept out of the result files so that
the same input and seed give byte-identical results).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = "estimate per-pixel normals and SV-BRDFs (Sec. 4)"

#: fewer photos cannot separate a pixel's normal from its BRDF (the paper uses about 100)
MIN_PHOTOS = 3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("input", help="capture directory (with capture.json, raw or rectified "
                                      "photos), a folder holding stack.npz, or a stack .npz")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--library", default="synthetic",
                        help="dictionary: synthetic, merl-nbrdf or merl (default synthetic)")
    parser.add_argument("--resolution", default="medium", help="library grid (default medium)")
    parser.add_argument("--exclude", action="append", default=[],
                        help="leave this library material out of the dictionary (repeatable)")
    parser.add_argument("-k", "--exemplars", type=int, default=10, help="K exemplars (default 10)")
    parser.add_argument("--regularization", default="cv",
                        help="prior strength, or 'cv' to choose it by leave-one-photo-out CV")
    parser.add_argument("--uncalibrated", action="store_true",
                        help="estimate the global flash scale and white balance")
    parser.add_argument("--mm-per-pixel", type=float, default=0.5,
                        help="rectified pixel size when aligning a capture directory (mm)")
    parser.add_argument("--model", default="dictionary", choices=["dictionary", "auto"],
                        help="dictionary: the per-pixel dictionary fit of Sec. 4 (default, for "
                             "the paper's ~100 photos); auto: the few-photo family (baseline "
                             "-> segment GGX lobes -> normals -> per-pixel lobes) chosen by "
                             "leave-one-photo-out, which falls back to the flat Lambert + lobe "
                             "baseline where the photos support nothing more. Use auto for a "
                             "real capture of <= 12 photos: on the realistic few-photo suite "
                             "no dictionary (synthetic, merl-nbrdf, both, with analytic atoms) "
                             "beat that baseline on every scene and the few-photo model did "
                             "(benchmarks/results/fewphoto_dictionary.json, few_photo.json)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_tile_arguments(parser)


def add_tile_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of the tiled, resumable, distributed reconstruction (shared with ``run``)."""
    g = parser.add_argument_group("tiles and clusters (chunked stacks, docs/cluster.md)")
    g.add_argument("--tile", type=int, default=None, metavar="PX",
                   help="reconstruct tile by tile, PX pixels a side (default 128 for a chunked "
                        "stack)")
    g.add_argument("--halo", type=int, default=4, metavar="PX",
                   help="pixels of context around each tile for the spatial priors (default 4)")
    g.add_argument("--tiles", default=None, metavar="PATH",
                   help="the resumable tile store (default OUT.tiles.zarr beside --out)")
    g.add_argument("--restart", action="store_true",
                   help="start the tile store over instead of resuming its finished tiles")
    g.add_argument("--workers", type=int, default=0, metavar="N",
                   help="run the tiles on a local dask cluster of N worker processes")
    g.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the tiles on the dask cluster at this address (tcp://HOST:8786)")


def is_tiled(args: argparse.Namespace) -> bool:
    """Whether the arguments ask for the tiled reconstruction (a chunked input or a tile,
    worker or scheduler option)."""
    from uvbrdf.capture.alignment.chunked import is_chunked_stack

    return (is_chunked_stack(args.input) or args.tile is not None or args.workers > 0
            or args.scheduler is not None)


def tile_store(args: argparse.Namespace) -> Path:
    """``--tiles``, else ``OUT.tiles.zarr`` beside ``--out``."""
    if args.tiles:
        return Path(args.tiles)
    out = Path(args.out)
    return out.parent / f"{out.name}.tiles.zarr"


def _load_stack(path: Path, mm_per_pixel: float, progress: bool):  # -> AlignedStack
    from uvbrdf.capture.stack import AlignedStack
    from uvbrdf.errors import UvbrdfError

    if path.is_dir():
        from uvbrdf.capture.alignment.chunked import is_chunked_stack, open_chunked_stack

        if is_chunked_stack(path) or (path / "zarr.json").is_file():
            return open_chunked_stack(path)         # a foreign zarr store: its clear error
        if not (path / "capture.json").is_file():
            if (path / "stack.npz").is_file():      # e.g. `uvbrdf simulate --rectified`
                return AlignedStack.load(path / "stack.npz")
            raise UvbrdfError(f"{path}: a directory must be a capture (holding capture.json) "
                              "or hold a stack.npz")
        from uvbrdf.capture.alignment.align import align_capture
        from uvbrdf.capture.files.capture_io import read_capture

        from .align import check_align_budget

        check_align_budget(read_capture(path), mm_per_pixel)
        return align_capture(path, mm_per_pixel * 1e-3, progress=progress, verbose=False)
    if path.is_file():
        return AlignedStack.load(path)
    raise UvbrdfError(f"{path}: no such capture directory or stack file")


def run(args: argparse.Namespace) -> int:
    from uvbrdf.common.outputs import OutputTransaction

    with OutputTransaction(force=args.force) as tx:
        folder = tx.folder(args.out)
        return _reconstruct(args, folder)


def _reconstruct(args: argparse.Namespace, out: Path) -> int:
    from uvbrdf.errors import UvbrdfError
    from uvbrdf.library.core import load_library
    from uvbrdf.svbrdf.pipeline import reconstruct
    from uvbrdf.svbrdf.result import RUN_KEYS

    reg: float | str = args.regularization
    if reg != "cv":
        try:
            reg = float(reg)
        except ValueError:
            raise UvbrdfError(f"--regularization must be a number or 'cv', got {reg!r}") from None
        if not 0 <= reg < float("inf"):
            raise UvbrdfError(f"--regularization must be a finite number >= 0 or 'cv', got "
                              f"{args.regularization}")
    if args.exemplars < 1:
        raise UvbrdfError(f"--exemplars must be >= 1, got {args.exemplars}")
    if not 0 < args.mm_per_pixel < float("inf"):
        raise UvbrdfError(f"--mm-per-pixel must be a positive number, got {args.mm_per_pixel}")
    progress = not args.no_progress
    stack = _load_stack(Path(args.input), args.mm_per_pixel, progress)
    if stack.n_photos < MIN_PHOTOS:
        raise UvbrdfError(f"{args.input}: the stack holds {stack.n_photos} photo"
                          f"{'' if stack.n_photos == 1 else 's'}, too few to separate normal and "
                          f"BRDF (need >= {MIN_PHOTOS}); capture more photos (10-150)")
    if args.model == "auto":
        if is_tiled(args):
            raise UvbrdfError("--model auto runs on an in-memory stack: leave out --tile, "
                              "--workers and --scheduler, or give a .npz stack")
        return _run_auto(stack, out, Path(args.out), progress)
    _warn_few_photos(stack)
    lib = load_library(args.library, args.resolution, progress=progress)
    if args.exclude:
        missing = [n for n in args.exclude if n not in lib.names]
        if missing:
            raise UvbrdfError(f"--exclude: not in the {args.library} library: {missing}")
        lib = lib.without(args.exclude)
    calibrated = False if args.uncalibrated else None
    if is_tiled(args):
        res = _reconstruct_tiled(args, stack, lib, progress, k=args.exemplars,
                                 regularization=reg, calibrated=calibrated)
    else:
        res = reconstruct(stack, lib, progress=progress, k=args.exemplars, regularization=reg,
                          calibrated=calibrated)
    path = res.save(out / "reconstruction.npz")
    maps = res.save_maps(out)
    summary = {k: res.meta.get(k) for k in ("strength", "cv", "in_sample_error",
                                            "in_sample_error_all", "in_sample_pixels",
                                            "flash_scale", "calibrated")}
    summary["exemplars"] = res.exemplar_names
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    # run-dependent values (timings) apart from the results, which are byte-identical per seed
    run_info = {k: res.meta[k] for k in RUN_KEYS if k in res.meta}
    (out / "run.json").write_text(json.dumps(run_info, indent=2, default=str))
    h, w = res.shape
    print(f"wrote {Path(args.out) / path.name} ({w} x {h} pixels, {stack.n_photos} photos) and "
          f"{len(maps)} maps; in-sample error {100 * res.meta['in_sample_error']:.2f} % over "
          "the valid pixels (those the fit used), "
          f"{100 * res.meta.get('in_sample_error_all', float('nan')):.2f} % over all pixels "
          "(masked ones included); "
          f"{'calibrated' if res.meta['calibrated'] else 'uncalibrated (flash scale estimated)'}"
          "; exemplars "
          f"{', '.join(res.exemplar_names[:4])}{' ...' if res.n_exemplars > 4 else ''}")
    if res.meta.get("cv"):
        cv = res.meta["cv"]
        print(f"  prior strength {res.meta['strength']:g} by {cv['folds']}-fold photo CV; "
              f"held-out error {100 * min(cv['heldout_error']):.2f} %")
    return 0


def _reconstruct_tiled(args: argparse.Namespace, stack, lib, progress: bool,  # noqa: ANN001
                       **options):  # noqa: ANN003 -> Reconstruction
    """The tiled reconstruction of ``stack`` with the tile, store and cluster arguments."""
    from uvbrdf.common.tasks import connect
    from uvbrdf.svbrdf.tiled import DEFAULT_TILE, reconstruct_tiled

    tile = DEFAULT_TILE if args.tile is None else args.tile
    with connect(args.workers, args.scheduler) as client:
        return reconstruct_tiled(stack, lib, out=tile_store(args), tile=tile, halo=args.halo,
                                 client=client, restart=args.restart, progress=progress,
                                 verbose=True, **options)


def _warn_few_photos(stack) -> None:  # noqa: ANN001
    """A warning when a dictionary fit is asked for in the few-photo regime."""
    import warnings

    from uvbrdf.svbrdf.few_photo import FEW_PHOTOS

    if stack.n_photos <= FEW_PHOTOS:
        warnings.warn(f"{stack.n_photos} photos: with <= {FEW_PHOTOS} photos the few-photo "
                      "model (--model auto) re-rendered left-out photos better than every "
                      "dictionary on the realistic suite (benchmarks/results/"
                      "fewphoto_dictionary.json)", stacklevel=2)


def _run_auto(stack, out: Path, final: Path, progress: bool) -> int:  # noqa: ANN001
    """The few-photo model (``--model auto``), written into the transaction's folder ``out``."""
    from uvbrdf.svbrdf.few_photo import fit_few_photo

    model = fit_few_photo(stack, progress=progress)
    path = model.save(out / "few_photo.npz")
    m = model.meta
    summary = {k: m[k] for k in ("chosen", "level_share", "regions", "fell_back", "cv",
                                 "falloff_exponent", "flash_scale", "timing_s")}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    h, w = model.shape
    cv = m["cv"]
    print(f"wrote {final / path.name} ({w} x {h} pixels, {stack.n_photos} photos): level "
          f"{m['chosen']} by "
          f"{cv['folds']}-fold leave-one-photo-out (one-standard-error rule)")
    for lv, mean, se in zip(m["levels"], cv["heldout_mean"], cv["heldout_se"], strict=True):
        print(f"  {lv:9s} held-out error {100 * mean:.1f} +- {100 * se:.1f} %")
    from uvbrdf.apply.model import few_photo_line

    print("  " + few_photo_line(m))
    return 0
