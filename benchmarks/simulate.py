"""Benchmark of the capture simulator: the default camera capture and the rectified stack.

Times :func:`uvbrdf.capture.simulator.simulate.simulate_capture` (640 x 480, 100 photos, 3 x 3 rays
per pixel, 16-bit PNG, ground truth and novel lighting) and
:func:`uvbrdf.capture.simulator.simulate.simulate_rectified_stack`
(100 photos on the 200 x 200 default sample grid), and the capture again with two worker
threads, each with its wall and CPU time, its Python-heap peak
(:mod:`tracemalloc`, numpy's buffers included) and the process's peak resident size.  Writes
``benchmarks/results/simulate.json``.

Usage::

    .venv/bin/python benchmarks/simulate.py            # the defaults above
    .venv/bin/python benchmarks/simulate.py --quick    # 10 photos each (a smoke test)
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # the sibling _common, also when imported or run with -m
from _common import machine_info, measure, write_json  # noqa: E402

RESULTS = HERE / "results" / "simulate.json"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="10 photos per job")
    ap.add_argument("--out", type=Path, default=RESULTS, help="result JSON")
    args = ap.parse_args(argv)

    from uvbrdf.capture.simulator.simulate import simulate_capture, simulate_rectified_stack
    from uvbrdf.library.core import load_library

    n = 10 if args.quick else 100
    t0 = time.perf_counter()
    lib = load_library("synthetic", "medium", progress=False)
    lib_s = time.perf_counter() - t0
    results: dict[str, object] = {
        "benchmark": "simulate",
        **machine_info(),
        "library_load_seconds": round(lib_s, 2),
    }
    _, m = measure(simulate_rectified_stack, lib, n_photos=n, seed=0)
    results["rectified_stack"] = {"photos": n, "grid": [200, 200], **m}
    print(f"rectified stack, {n} photos 200x200: {m['seconds']} s, "
          f"peak {m['peak_traced_mib']} MiB traced", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        out, m = measure(simulate_capture, Path(tmp) / "cap", lib, n_photos=n, seed=0)
        size = sum(f.stat().st_size for f in Path(out).rglob("*") if f.is_file())
    results["capture"] = {"photos": n, "size": [640, 480], "supersample": 3,
                          "encoding": "linear16", "bytes_written": size, **m,
                          "seconds_per_photo": round(m["seconds"] / n, 3)}
    print(f"capture, {n} photos 640x480: {m['seconds']} s "
          f"({m['seconds'] / n:.2f} s/photo), peak {m['peak_traced_mib']} MiB traced, "
          f"{size / 2**20:.0f} MiB written", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        _, m = measure(simulate_capture, Path(tmp) / "cap", lib, n_photos=n, seed=0, workers=2)
    results["capture_2_workers"] = {"photos": n, "workers": 2, **m}
    print(f"capture, {n} photos 640x480, 2 worker threads: {m['seconds']} s", flush=True)
    results["load_average_1min_after"] = round(os.getloadavg()[0], 2)
    write_json(args.out, results)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
