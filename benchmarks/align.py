"""Benchmark of alignment: a default simulated capture -> AlignedStack, timed, with its accuracy.

Simulates the default camera capture (:func:`uvbrdf.capture.simulator.simulate.simulate_capture`:
640 x 480, 100 photos, 3 x 3 rays per pixel, 16-bit PNG; not timed here, see
``benchmarks/simulate.py``),
then times :func:`uvbrdf.capture.alignment.align.align_capture` at 0.5 mm per pixel with the
intrinsics of ``capture.json`` and once more with them removed (self-calibration from the boards),
each with
its Python-heap peak (:mod:`tracemalloc`) and the process's peak resident size, and the accuracy
against the simulator's ground truth (:func:`uvbrdf.capture.alignment.align.alignment_errors`).
Writes ``benchmarks/results/align.json``.

Usage::

    .venv/bin/python benchmarks/align.py            # the defaults above
    .venv/bin/python benchmarks/align.py --quick    # 10 photos (a smoke test)
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # the sibling _common, also when imported or run with -m
from _common import machine_info, measure, write_json  # noqa: E402

RESULTS = HERE / "results" / "align.json"


def _summary(err: dict[str, np.ndarray]) -> dict[str, float]:
    out = {}
    for k, scale, unit in (("centre_mm", 1, "mm"), ("rotation_deg", 1, "deg"),
                           ("registration_px", 1, "px"), ("light_rel", 100, "pct"),
                           ("white_rel", 100, "pct")):
        v = np.asarray(err[k]) * scale
        name = k.rsplit("_", 1)[0]
        out[f"{name}_median_{unit}"] = round(float(np.median(v)), 4)
        out[f"{name}_max_{unit}"] = round(float(np.max(v)), 4)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="10 photos")
    ap.add_argument("--out", type=Path, default=RESULTS, help="result JSON")
    args = ap.parse_args(argv)

    from uvbrdf.capture.alignment.align import align_capture, alignment_errors
    from uvbrdf.capture.simulator.ground_truth import GroundTruth
    from uvbrdf.capture.simulator.simulate import simulate_capture
    from uvbrdf.library.core import load_library

    n = 10 if args.quick else 100
    lib = load_library("synthetic", "medium", progress=False)
    results: dict[str, object] = {
        "benchmark": "align", **machine_info(), "photos": n, "size": [640, 480],
        "mm_per_pixel": 0.5,
    }
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        cap = simulate_capture(Path(tmp) / "cap", lib, n_photos=n, seed=0)
        results["simulate_seconds"] = round(time.perf_counter() - t0, 1)
        gt = GroundTruth.load(cap / "gt.npz")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            stack, m = measure(align_capture, cap, 0.5e-3, progress=False, verbose=False)
        results["known_intrinsics"] = {
            **m, "seconds_per_photo": round(m["seconds"] / n, 3), "kept": stack.n_photos,
            "grid": list(stack.shape), **_summary(alignment_errors(stack, gt))}
        print(f"align {n} photos (known K): {m['seconds']} s ({m['seconds'] / n:.2f} s/photo), "
              f"kept {stack.n_photos}", flush=True)
        cj = cap / "capture.json"
        j = json.loads(cj.read_text())
        del j["camera"]
        cj.write_text(json.dumps(j))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            stack, m = measure(align_capture, cap, 0.5e-3, progress=False, verbose=False)
        cam = stack.meta["camera"]
        results["self_calibrated"] = {
            **m, "seconds_per_photo": round(m["seconds"] / n, 3), "kept": stack.n_photos,
            "calibration_rms_px": round(cam["calibration_rms_px"], 4),
            "focal_error_px": round(abs(cam["K"][0][0] - float(gt.K[0, 0])), 3),
            **_summary(alignment_errors(stack, gt))}
        print(f"align {n} photos (self-calibrated): {m['seconds']} s", flush=True)
    write_json(args.out, results)
    print(json.dumps(results, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
