"""``uvbrdf relight``: re-render a reconstruction under a novel light and map material traits.

Writes, into ``--out``: ``relit.png`` (sRGB, auto exposure unless ``--exposure``) and
``relit.npy`` (linear float32) for the camera and light given in millimetres; with ``--orbit N``
also ``orbit.png``, a contact sheet of N lights on a circle; with ``--traits LIBRARY`` the
material-trait maps of Sec. 5.2: ``traits.npy`` (H x W x 3 energy fractions, groups as in
``traits.json``), ``traits.png`` (false colour), ``trait_<group>.png`` (grey, one per group),
``trait_segmentation.png`` and ``traits.json`` (area fractions).

Examples::

    uvbrdf relight results/rec/reconstruction.npz --out results/relit --light-mm 100 0 300
    uvbrdf relight results/rec --out results/relit --orbit 8 --traits synthetic
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from uvbrdf.errors import UvbrdfError

HELP = "re-render, edit materials and map material traits (Sec. 5.2)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("reconstruction", type=Path,
                        help="reconstruction file (.npz from `uvbrdf reconstruct`) or its folder")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--camera-mm", nargs=3, type=float, default=[0.0, 0.0, 300.0],
                        metavar=("X", "Y", "Z"),
                        help="camera position in mm, sample frame (default 0 0 300)")
    parser.add_argument("--light-mm", nargs=3, type=float, default=[100.0, 0.0, 300.0],
                        metavar=("X", "Y", "Z"),
                        help="point-light position in mm, sample frame (default 100 0 300)")
    parser.add_argument("--intensity", type=float, default=None,
                        help="light intensity E (default: the capture's median flash intensity)")
    parser.add_argument("--exposure", type=float, default=None,
                        help="exposure of the PNGs (default: auto, 99th percentile -> white)")
    parser.add_argument("--orbit", type=int, default=0, metavar="N",
                        help="also render N lights on a circle (contact sheet orbit.png)")
    parser.add_argument("--orbit-radius-mm", type=float, default=100.0,
                        help="radius of the light orbit, mm (default 100), at the light's height")
    parser.add_argument("--traits", default=None, metavar="LIBRARY",
                        help="write material-trait maps using the trait labels of this library "
                             "(a name: synthetic, merl-nbrdf, merl; or a saved library .npz)")
    parser.add_argument("--weighting", choices=("energy", "none"), default="energy",
                        help="trait fractions of reflected energy (default) or raw abundances")


def load_trait_library(spec: str, rec: Any) -> Any:
    """A library for trait labels: a saved library file, or a name loaded on ``rec``'s grid."""
    from uvbrdf.library.core import LIBRARIES, load_library
    from uvbrdf.library.dictionary import Library

    p = Path(spec)
    if p.suffix == ".npz" or p.exists():
        if not p.is_file():
            raise UvbrdfError(f"--traits: no such library file {p}")
        return Library.load(p)
    if spec not in LIBRARIES:
        raise UvbrdfError(f"--traits: {spec!r} is neither a library file nor one of "
                          f"{', '.join(LIBRARIES)}")
    return load_library(spec, rec.grid, progress=True)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from uvbrdf.svbrdf.result import Reconstruction

    cam = np.asarray(args.camera_mm, float) / 1000.0
    light = np.asarray(args.light_mm, float) / 1000.0
    if not (np.all(np.isfinite(cam)) and np.all(np.isfinite(light))):
        raise UvbrdfError("--camera-mm / --light-mm must be finite numbers")
    if cam[2] <= 0 or light[2] <= 0:
        raise UvbrdfError("--camera-mm / --light-mm: Z must be above the sample (> 0 mm)")
    if args.intensity is not None and not args.intensity > 0:
        raise UvbrdfError(f"--intensity must be positive, got {args.intensity}")
    if args.exposure is not None and not args.exposure > 0:
        raise UvbrdfError(f"--exposure must be positive, got {args.exposure}")
    if args.orbit < 0:
        raise UvbrdfError(f"--orbit must be >= 0, got {args.orbit}")
    if not 0 < args.orbit_radius_mm < float("inf"):
        raise UvbrdfError(f"--orbit-radius-mm must be a positive number, got "
                          f"{args.orbit_radius_mm}")
    from uvbrdf.common.budget import check_bytes
    from uvbrdf.common.outputs import OutputTransaction

    t0 = time.perf_counter()
    with OutputTransaction(force=args.force) as tx:
        out = tx.folder(args.out)
        rec = Reconstruction.load(args.reconstruction)
        h, w = rec.shape
        # every orbit frame (float32 RGB) is held for the contact sheet
        check_bytes(2.0 * args.orbit * h * w * 3 * 4, f"--orbit {args.orbit} ({h} x {w} "
                    "pixels each)", "use fewer --orbit lights (8-16 make a good contact sheet)")
        lib = load_trait_library(args.traits, rec) if args.traits else None
        written = _relight(args, rec, lib, cam, light, out)
    print(f"relight: {rec.shape[0]}x{rec.shape[1]} pixels, light at "
          f"{' '.join(f'{v:g}' for v in args.light_mm)} mm; wrote {written} files to "
          f"{args.out} in {time.perf_counter() - t0:.1f} s")
    return 0


def _relight(args: argparse.Namespace, rec: Any, lib: Any, cam: Any, light: Any,
             out: Path) -> int:
    """Write the relit images (and trait maps) into ``out``; returns the number of files."""
    import numpy as np

    from uvbrdf.apply.relight import contact_sheet, light_orbit, relight, relight_sequence
    from uvbrdf.common.colour import linear_to_srgb8, percentile_exposure, write_png

    written = []
    img = relight(rec, cam, light, args.intensity, progress=True)
    if not np.isfinite(img).any():
        raise UvbrdfError(f"{args.reconstruction}: the relit image is NaN everywhere (no usable "
                          "normal or abundance); re-run `uvbrdf reconstruct`")
    e = args.exposure if args.exposure is not None else percentile_exposure(img)
    np.save(out / "relit.npy", img)
    written += [out / "relit.npy", write_png(out / "relit.png", linear_to_srgb8(img * e))]
    if args.orbit:
        orb = light_orbit(args.orbit, radius=args.orbit_radius_mm / 1000.0, height=light[2],
                          camera_height=cam[2], centre=cam[:2])
        frames = relight_sequence(rec, orb["camera_positions"], orb["light_positions"],
                                  args.intensity, progress=True)
        written.append(write_png(out / "orbit.png", contact_sheet(
            frames, columns=min(4, args.orbit),
            exposure="auto" if args.exposure is None else args.exposure)))
    if lib is not None:
        from uvbrdf.apply.traits import trait_false_colour, trait_maps, trait_segmentation
        from uvbrdf.library.synthetic import TRAITS

        m = trait_maps(rec, lib, weighting=args.weighting)
        seg = trait_segmentation(m)
        np.save(out / "traits.npy", m)
        written += [out / "traits.npy", write_png(out / "traits.png", trait_false_colour(m))]
        for i, g in enumerate(TRAITS):
            slug = g.replace("+", "_")
            written.append(write_png(out / f"trait_{slug}.png",
                                     np.round(np.clip(m[..., i], 0, 1) * 255).astype(np.uint8)))
        onehot = np.zeros_like(m)
        ok = seg >= 0
        onehot[ok, seg[ok]] = 1.0
        written.append(write_png(out / "trait_segmentation.png", trait_false_colour(onehot)))
        summary = {"groups": list(TRAITS), "weighting": args.weighting,
                   "mean_fraction": [float(v) for v in m.reshape(-1, len(TRAITS)).mean(0)],
                   "area_fraction": [float(np.mean(seg == i)) for i in range(len(TRAITS))],
                   "exemplars": rec.exemplar_names}
        (out / "traits.json").write_text(json.dumps(summary, indent=1))
        written.append(out / "traits.json")
    return len(written)
