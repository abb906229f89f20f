"""``uvbrdf surface``: integrate a reconstruction's normals into a 3-D surface (Sec. 5.1).

Writes, into ``--out``: ``height.npy`` (H x W float64 metres, zero mean, the reconstruction's
pixel order), ``surface.ply`` (triangle mesh in metres with albedo vertex colours; ``--formats``
adds OBJ / STL / VTK), ``albedo.png`` (the directional-albedo texture, sRGB) and ``surface.png``
(an off-screen pyvista picture; needs OpenGL, skip with ``--no-image``); ``--pbr`` adds
metallic-roughness maps under ``pbr/``.

Examples::

    uvbrdf surface results/rec/reconstruction.npz --out results/surface
    uvbrdf surface results/rec --out results/surface --weights none --formats ply stl
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from uvbrdf.errors import UvbrdfError

HELP = "integrate a reconstruction's normals into a 3-D surface (Sec. 5.1)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("reconstruction", type=Path,
                        help="reconstruction file (.npz from `uvbrdf reconstruct`) or its folder")
    parser.add_argument("--out", required=True, type=Path, help="output folder")
    parser.add_argument("--weights", choices=("confidence", "none"), default="confidence",
                        help="per-pixel confidence weighting of the Poisson integration "
                             "(default confidence)")
    parser.add_argument("--solver", choices=("amg", "direct", "cg"), default="amg",
                        help="solver of the weighted integration: multigrid-preconditioned CG "
                             "(default), sparse direct, or plain CG")
    parser.add_argument("--formats", nargs="+", default=["ply"],
                        help="mesh formats to write: ply obj stl vtk vtp (default ply)")
    parser.add_argument("--z-scale", default="auto",
                        help="relief exaggeration of surface.png (default auto)")
    parser.add_argument("--no-image", action="store_true",
                        help="do not render surface.png (no OpenGL needed)")
    parser.add_argument("--pbr", action="store_true",
                        help="also write quick PBR maps (base colour, metallic, roughness from "
                             "the lobe width, normal) in OUT/pbr; metallic needs --traits "
                             "(`uvbrdf export` fits the full glTF material instead)")
    parser.add_argument("--traits", default=None, metavar="LIBRARY",
                        help="library of the exemplars (name or saved .npz) for the metallic "
                             "map of --pbr")


def run(args: argparse.Namespace) -> int:
    from uvbrdf.common.outputs import OutputTransaction
    from uvbrdf.surface.mesh import MESH_FORMATS
    from uvbrdf.svbrdf.result import Reconstruction

    fmts = [f if f.startswith(".") else "." + f for f in (s.lower() for s in args.formats)]
    bad = [f for f in fmts if f not in MESH_FORMATS]
    if bad:
        raise UvbrdfError(f"--formats: unknown mesh format(s) {bad}; use "
                          f"{' '.join(m[1:] for m in MESH_FORMATS)}")
    z_scale: float | str = args.z_scale
    if z_scale != "auto":
        try:
            z_scale = float(z_scale)
        except ValueError:
            raise UvbrdfError(f"--z-scale must be 'auto' or a number, got {z_scale!r}") from None
        if not 0 < z_scale < float("inf"):
            raise UvbrdfError(f"--z-scale must be a positive number, got {z_scale}")
    t0 = time.perf_counter()
    with OutputTransaction(force=args.force) as tx:
        out = tx.folder(args.out)
        rec = Reconstruction.load(args.reconstruction)
        n_written, relief_mm, rms_mm = _surface(args, rec, out, fmts, z_scale)
    print(f"surface: {rec.shape[0]}x{rec.shape[1]} pixels, relief range {relief_mm:.3f} mm "
          f"(RMS {rms_mm:.3f} mm); wrote {n_written} files to {args.out} in "
          f"{time.perf_counter() - t0:.1f} s")
    return 0


def _surface(args: argparse.Namespace, rec: Any, out: Path, fmts: list[str],
             z_scale: float | str) -> tuple[int, float, float]:
    """Write the surface files into ``out`` with a progress bar over the stages; returns
    (files written, relief and RMS in mm)."""
    import numpy as np

    from uvbrdf.common.colour import linear_to_srgb8, write_png
    from uvbrdf.common.progress import progress_bar
    from uvbrdf.surface.mesh import (
        albedo_map,
        pbr_maps,
        save_mesh,
        save_pbr_maps,
        surface_from_reconstruction,
        surface_image,
        surface_mesh,
    )

    stages = ["integrate", "mesh files", "albedo"] + ([] if args.no_image else ["picture"]) + \
        (["PBR maps"] if args.pbr else [])
    bar = progress_bar(total=len(stages), desc="surface", unit="stage")

    def stage(name: str) -> None:
        bar.set_postfix_str(name)

    try:
        stage("integrate")
        height = surface_from_reconstruction(
            rec, None if args.weights == "none" else "confidence", solver=args.solver,
            progress=True)
        if not np.isfinite(height).any():
            raise UvbrdfError(f"{args.reconstruction}: the integrated height is NaN everywhere "
                              "(no usable normal); re-run `uvbrdf reconstruct`")
        bar.update(1)
        stage("mesh files")
        np.save(out / "height.npy", height)
        written = [out / "height.npy"]
        mesh = surface_mesh(rec, height, "albedo")
        for f in fmts:
            written.append(save_mesh(mesh, out / f"surface{f}"))
        bar.update(1)
        stage("albedo")
        written.append(write_png(out / "albedo.png", linear_to_srgb8(albedo_map(rec))))
        bar.update(1)
        if not args.no_image:
            stage("picture")
            written.append(write_png(out / "surface.png",
                                     surface_image(rec, height, "albedo", z_scale=z_scale)))
            bar.update(1)
        if args.pbr:
            stage("PBR maps")
            metallic = None
            if args.traits:
                from uvbrdf.apply.traits import trait_maps
                from uvbrdf.library.synthetic import TRAITS

                from .relight import load_trait_library

                metallic = trait_maps(rec, load_trait_library(args.traits, rec))[
                    ..., list(TRAITS).index("metal+metallic-paint")]
            written += save_pbr_maps(pbr_maps(rec, metallic), out / "pbr")
            bar.update(1)
    finally:
        bar.close()
    return (len(written), float(np.nanmax(height) - np.nanmin(height)) * 1e3,
            float(np.nanstd(height)) * 1e3)
