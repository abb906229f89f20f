"""``uvbrdf export``: the scanned material as glTF 2.0 binary, OBJ + MTL and PNG textures.

Fits the glTF metallic-roughness material (Lambert + GGX) to every pixel's recovered BRDF
(:func:`uvbrdf.apply.pbr.fit_gltf_material`), integrates the surface and writes, into
``--out``: ``material.glb`` (mesh with UVs and the three glTF textures embedded),
``material.obj`` + ``material.mtl``, the PNG textures and ``material.json`` (the fit's error under
the capture's flashes and under novel lights); see :func:`uvbrdf.apply.gltf.export_material`.

The output is written into a temporary sibling folder and moved into place at the end, so an
interrupted run leaves nothing half-written; an existing ``--out`` is refused unless ``--force``.

Examples::

    uvbrdf export results/rec/reconstruction.npz --out results/material
    uvbrdf export results/rec --format glb --out results/material --force
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from uvbrdf.errors import UvbrdfError

HELP = "export the material as glTF 2.0 (.glb), OBJ + MTL and PNG textures"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("reconstruction", type=Path,
                        help="reconstruction file (.npz from `uvbrdf reconstruct`) or its folder")
    parser.add_argument("--out", required=True, type=Path, help="output folder (must not exist "
                        "unless --force)")
    parser.add_argument("--format", nargs="+", default=["glb", "obj", "png"],
                        choices=("glb", "obj", "png"), dest="formats",
                        help="what to write (default: all three)")
    parser.add_argument("--height", type=Path, default=None,
                        help="height.npy from `uvbrdf surface` (default: integrate the normals)")
    parser.add_argument("--no-report", action="store_true",
                        help="skip the renderings that score the fit (faster)")
    parser.add_argument("--force", action="store_true", help="replace an existing --out")


def run(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from uvbrdf.apply.gltf import export_material
    from uvbrdf.svbrdf.result import Reconstruction

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UvbrdfError(f"--out {out}: is a file, not a folder; choose another path")
    if out.exists() and not args.force:
        raise UvbrdfError(f"--out {out} already exists; choose another folder or add --force")
    t0 = time.perf_counter()
    rec = Reconstruction.load(args.reconstruction)
    height = None
    if args.height is not None:
        try:
            height = np.load(args.height)
        except (OSError, ValueError) as e:
            raise UvbrdfError(f"--height {args.height}: cannot read it ({e}); give the "
                              "height.npy written by `uvbrdf surface`") from None
        if height.shape != rec.shape:
            raise UvbrdfError(f"--height {args.height}: shape {height.shape} does not match the "
                              f"{rec.shape} reconstruction")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        files = export_material(rec, tmp, args.formats, height=height,
                                report=not args.no_report, progress=True)
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    summary = json.loads((out / "material.json").read_text())
    fit = summary.get("fit", {})
    err = ""
    if fit:
        err = (f"; renders within {100 * fit['capture']['rel_rmse']:.1f} % (capture flashes) / "
               f"{100 * fit['novel']['rel_rmse']:.1f} % (novel lights) of the reconstruction's")
    size = sum(p.stat().st_size for p in out.iterdir()) / 2**20
    print(f"export: {rec.shape[0]}x{rec.shape[1]} px glTF material{err}; wrote {len(files)} "
          f"files ({size:.1f} MiB) to {out} in {time.perf_counter() - t0:.1f} s")
    return 0
