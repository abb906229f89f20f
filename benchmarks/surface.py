"""Benchmark of the weighted Poisson integration (Sec. 5.1 surface): 1 megapixel, three solvers.

Builds a 1024 x 1024 normal map of a relief (a Gaussian bump and a ripple, 0.1 mm pixels) with
normal noise, and confidence weights like a reconstruction's (a smooth random field over three
decades, 1e-3 .. 1, and a 100 x 250 px hole at the floor), then times
:func:`uvbrdf.surface.integrate.integrate_normals` with each solver:

* ``amg``: CG preconditioned by smoothed-aggregation multigrid (the default; target < 5 s);
* ``direct``: sparse LU (SuperLU, minimum-degree ordering);
* ``cg``: the former unpreconditioned CG (rtol 1e-8, at most 2000 iterations), the fixed reference
  timed in the same run so that the ratio travels between machines.

Each with its Python-heap peak, and the largest height difference to the direct solution
(relative to the relief).  Writes ``benchmarks/results/surface.json``.  ``cpu_seconds`` is the
process's CPU time: on a shared machine it is the better estimate of an unloaded wall time.

Usage::

    .venv/bin/python benchmarks/surface.py            # 1024 x 1024
    .venv/bin/python benchmarks/surface.py --size 256 # a smoke test
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # the sibling _common, also when imported or run with -m
from _common import machine_info, measure, write_json  # noqa: E402

RESULTS = HERE / "results" / "surface.json"


def case(n: int, seed: int = 0) -> tuple[np.ndarray, float, np.ndarray]:
    """Noisy normals (n, n, 3), pixel size (m) and confidence weights (n, n) of a relief."""
    from scipy import ndimage

    from uvbrdf.surface.integrate import height_to_normals

    d = 1e-4
    yy, xx = np.mgrid[0:n, 0:n] * d
    c = n * d / 2
    h = 1e-3 * np.exp(-((xx - c) ** 2 + (yy - 0.7 * c) ** 2) / (2 * (0.2 * c) ** 2))
    h += 3e-4 * np.sin(2 * np.pi * xx / (0.5 * n * d))
    rng = np.random.default_rng(seed)
    nrm = height_to_normals(h, d) + rng.normal(0, 0.02, (n, n, 3))
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    field = ndimage.gaussian_filter(rng.normal(0, 1, (n, n)), 3)
    w = np.clip(np.exp(field / field.std() * 1.5), 1e-3, 1.0)
    w[n // 3:n // 3 + n // 10, n // 4:n // 2] = 1e-3
    return nrm, d, w


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024, help="grid side in pixels (default 1024)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of the fast solver (best kept)")
    ap.add_argument("--out", type=Path, default=RESULTS, help="result JSON")
    args = ap.parse_args(argv)
    from uvbrdf.surface.integrate import integrate_normals

    nrm, d, w = case(args.size)
    import os

    import pyamg
    import scipy

    out: dict = {"size": [args.size, args.size], "pixels": args.size**2,
                 "machine": machine_info(), "scipy": scipy.__version__,
                 "pyamg": pyamg.__version__, "load_average_1min": os.getloadavg()[0],
                 "solvers": {}}
    heights = {}
    for solver, repeats in (("amg", args.repeats), ("direct", 1), ("cg", 1)):
        runs = []
        for _ in range(max(1, repeats)):
            z, m = measure(integrate_normals, nrm, d, w, solver=solver)
            runs.append(m)
        best = min(runs, key=lambda r: r["seconds"])
        best["all_seconds"] = [r["seconds"] for r in runs]
        heights[solver] = z
        out["solvers"][solver] = best
        print(f"{solver}: {best['seconds']} s wall, {best['cpu_seconds']} s CPU", flush=True)
    relief = float(np.ptp(heights["direct"]))
    for solver, z in heights.items():
        out["solvers"][solver]["max_height_diff_to_direct_rel"] = float(
            np.abs(z - heights["direct"]).max() / relief)
    ref = out["solvers"]["cg"]
    for solver in ("amg", "direct"):
        s = out["solvers"][solver]
        s["speedup_vs_cg_wall"] = round(ref["seconds"] / max(s["seconds"], 1e-9), 1)
        s["speedup_vs_cg_cpu"] = round(ref["cpu_seconds"] / max(s["cpu_seconds"], 1e-9), 1)
    out["relief_m"] = relief
    out["target"] = "amg under 5 s for 1024 x 1024"
    write_json(args.out, out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
