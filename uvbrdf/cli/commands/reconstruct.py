"""``uvbrdf reconstruct CAPTURE_OR_STACK --out DIR``: per-pixel normals and SV-BRDFs (Sec. 4).

The input is a capture directory (raw photos with the target, or a pre-rectified capture; aligned
with :func:`uvbrdf.capture.align.align_capture`) or a saved aligned stack (``.npz``).  Writes
``DIR/reconstruction.npz`` (load with :meth:`uvbrdf.svbrdf.result.Reconstruction.load`), PNG maps
(normals, abundances, residual, theta_h coverage, normal uncertainty) and ``DIR/summary.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

HELP = "estimate per-pixel normals and SV-BRDFs (Sec. 4)"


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
                        help="dictionary: the per-pixel dictionary fit of Sec. 4 (default); "
                             "auto: the few-photo family (baseline -> segment lobes -> normals "
                             "-> per-pixel lobes) chosen by leave-one-photo-out, which falls "
                             "back to the flat Lambert + lobe baseline when the photos are few")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def _load_stack(path: Path, mm_per_pixel: float, progress: bool):  # -> AlignedStack
    from uvbrdf.capture.stack import AlignedStack
    from uvbrdf.errors import UvbrdfError

    if path.is_dir():
        if not (path / "capture.json").is_file():
            if (path / "stack.npz").is_file():      # e.g. `uvbrdf simulate --rectified`
                return AlignedStack.load(path / "stack.npz")
            raise UvbrdfError(f"{path}: a directory must be a capture (holding capture.json) "
                              "or hold a stack.npz")
        from uvbrdf.capture.align import align_capture

        return align_capture(path, mm_per_pixel * 1e-3, progress=progress, verbose=False)
    if path.is_file():
        return AlignedStack.load(path)
    raise UvbrdfError(f"{path}: no such capture directory or stack file")


def run(args: argparse.Namespace) -> int:
    from uvbrdf.errors import UvbrdfError
    from uvbrdf.library.core import load_library
    from uvbrdf.svbrdf.pipeline import reconstruct

    reg: float | str = args.regularization
    if reg != "cv":
        try:
            reg = float(reg)
        except ValueError:
            raise UvbrdfError(f"--regularization must be a number or 'cv', got {reg!r}") from None
    if args.exemplars < 1:
        raise UvbrdfError(f"--exemplars must be >= 1, got {args.exemplars}")
    progress = not args.no_progress
    stack = _load_stack(Path(args.input), args.mm_per_pixel, progress)
    if args.model == "auto":
        return _run_auto(stack, Path(args.out), progress)
    lib = load_library(args.library, args.resolution, progress=progress)
    if args.exclude:
        missing = [n for n in args.exclude if n not in lib.names]
        if missing:
            raise UvbrdfError(f"--exclude: not in the {args.library} library: {missing}")
        lib = lib.without(args.exclude)
    res = reconstruct(stack, lib, progress=progress, k=args.exemplars, regularization=reg,
                      calibrated=False if args.uncalibrated else None)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = res.save(out / "reconstruction.npz")
    maps = res.save_maps(out)
    summary = {k: res.meta.get(k) for k in ("strength", "cv", "in_sample_error",
                                            "in_sample_error_all", "in_sample_pixels",
                                            "flash_scale", "calibrated", "timing_s")}
    summary["exemplars"] = res.exemplar_names
    tmp = out / "summary.json.partial"
    tmp.write_text(json.dumps(summary, indent=2, default=str))
    tmp.replace(out / "summary.json")
    h, w = res.shape
    print(f"wrote {path} ({w} x {h} pixels, {stack.n_photos} photos) and {len(maps)} maps; "
          f"in-sample error {100 * res.meta['in_sample_error']:.2f} % over valid pixels, "
          f"{100 * res.meta.get('in_sample_error_all', float('nan')):.2f} % over all pixels; "
          f"{'calibrated' if res.meta['calibrated'] else 'uncalibrated (flash scale estimated)'}"
          "; exemplars "
          f"{', '.join(res.exemplar_names[:4])}{' ...' if res.n_exemplars > 4 else ''}")
    if res.meta.get("cv"):
        cv = res.meta["cv"]
        print(f"  prior strength {res.meta['strength']:g} by {cv['folds']}-fold photo CV; "
              f"held-out error {100 * min(cv['heldout_error']):.2f} %")
    return 0


def _run_auto(stack, out: Path, progress: bool) -> int:  # noqa: ANN001
    import warnings

    from uvbrdf.svbrdf.few_photo import fit_few_photo

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = fit_few_photo(stack, progress=progress)
    out.mkdir(parents=True, exist_ok=True)
    path = model.save(out / "few_photo.npz")
    m = model.meta
    summary = {k: m[k] for k in ("chosen", "level_share", "regions", "fell_back", "cv",
                                 "falloff_exponent", "flash_scale", "timing_s")}
    tmp = out / "summary.json.partial"
    tmp.write_text(json.dumps(summary, indent=2, default=str))
    tmp.replace(out / "summary.json")
    h, w = model.shape
    cv = m["cv"]
    print(f"wrote {path} ({w} x {h} pixels, {stack.n_photos} photos): level {m['chosen']} by "
          f"{cv['folds']}-fold leave-one-photo-out (one-standard-error rule)")
    for lv, mean, se in zip(m["levels"], cv["heldout_mean"], cv["heldout_se"], strict=True):
        print(f"  {lv:9s} held-out error {100 * mean:.1f} +- {100 * se:.1f} %")
    shares = ", ".join(f"{k} {100 * v:.0f} %" for k, v in m["level_share"].items() if v > 0)
    print(f"  level per region: {shares} of the pixels")
    for wmsg in caught:
        print(f"  warning: {wmsg.message}")
    return 0
