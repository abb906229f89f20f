"""``uvbrdf demo``: the main job on the embedded default data (no download needed).

1. Tabulates the project's synthetic material library (cached) and writes a figure of its
   materials' univariate slices and collocated spheres (``library.png``).
2. Writes ``report.json`` with what was run.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

HELP = "run the main job on the embedded default data, writing figures to results/"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="results", help="output folder (default results/)")
    parser.add_argument("--resolution", default="medium", help="library grid (default medium)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from ..library import load_library
    from ..render import library_figure

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    report: dict = {"started": time.strftime("%Y-%m-%d %H:%M:%S")}
    t0 = time.time()
    lib = load_library("synthetic", args.resolution, progress=not args.no_progress)
    report["library"] = {"name": "synthetic", "materials": len(lib), "grid": list(lib.grid.shape),
                         "seconds": round(time.time() - t0, 2)}
    fig = library_figure(lib, path=out / "library.png")
    fig.clf()
    print(f"library: {len(lib)} synthetic materials, grid {lib.grid.shape} "
          f"-> {out / 'library.png'}")
    (out / "report.json").write_text(json.dumps(report, indent=2))
    print(f"report -> {out / 'report.json'}")
    return 0

