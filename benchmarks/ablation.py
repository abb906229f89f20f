"""Four-capture ablation of Sec. 4's reconstruction, in and out of the dictionary.

For every row of chapter 04's table (the paper's algorithm as published, each of the package's
additions alone on top of it, all of them = the defaults; :mod:`uvbrdf.svbrdf.ablation`) and
for four simulated captures (chapter 04's, 96 px, 100 + 6 held-out photos, and three more
samples of other seeds and scene kinds, so that a gain is not one capture's accident), this
reconstructs the capture twice: with the full synthetic library as the dictionary, and with the
capture's true materials left out of it. Each run is scored on normals (mean / 95th percentile,
deg), the held-out photos and the worst of four novel lights (linear and tone-mapped relative
RMSE). Writes ``benchmarks/results/ablation.json`` after every run (per capture, and the mean
and median over captures); ``--resume`` skips the runs a previous, interrupted run wrote.

Reconstruction times depend on the machine's load: the file records the 1-minute load average
before and after, and the time of a fixed reference (the paper's algorithm on a 24 px capture)
at both ends, so times can be compared as ratios.

Usage: ``python benchmarks/ablation.py [--quick] [--resume] [--captures N]``
(``--quick``: 12 px captures with 20 photos and the coarse library, a smoke test of a minute).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from tqdm.auto import tqdm

from uvbrdf.library.core import load_library
from uvbrdf.svbrdf.ablation import (
    ALL,
    PAPER,
    ablation_capture,
    configurations,
    run_configuration,
    summarise,
)
from uvbrdf.svbrdf.options import paper_options

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine_info, write_json  # noqa: E402

#: (scene preset, seed): chapter 04's capture first, then three other samples
CAPTURES: tuple[tuple[str, int], ...] = (("default", 1), ("default", 2), ("embossed", 3),
                                         ("bumps", 4))


def reference_seconds(lib) -> float:
    """Wall time of a fixed job: the paper's algorithm on a 24 px, 40-photo capture (seed 0)."""
    cap = ablation_capture(lib, "default", seed=0, resolution=24, n_photos=40, n_heldout=1)
    t0 = time.perf_counter()
    run_configuration(cap, lib, paper_options())
    return round(time.perf_counter() - t0, 2)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny captures: a smoke test")
    ap.add_argument("--resume", action="store_true",
                    help="keep the runs already in --out and do only the missing ones")
    ap.add_argument("--captures", type=int, default=len(CAPTURES),
                    help=f"use the first N captures (default {len(CAPTURES)})")
    ap.add_argument("--out", default=None,
                    help="results file (default benchmarks/results/ablation.json, "
                         "ablation_quick.json with --quick)")
    args = ap.parse_args(argv)
    out_path = Path(args.out) if args.out else (
        ROOT / "benchmarks" / "results" / ("ablation_quick.json" if args.quick else
                                            "ablation.json"))
    size = dict(resolution=12, n_photos=20, n_heldout=3) if args.quick else \
        dict(resolution=96, n_photos=100, n_heldout=6)
    lib = load_library("synthetic", "coarse" if args.quick else "medium", progress=False)
    rows = configurations()
    captures = CAPTURES[:args.captures]

    old = json.loads(out_path.read_text()) if args.resume and out_path.is_file() else {}
    per_capture: dict[str, dict] = old.get("captures", {})
    data = {"machine": machine_info(),
            "library": f"synthetic {'coarse' if args.quick else 'medium'} ({len(lib.names)})",
            "capture_settings": {**size, "size_mm": 40.0, "noise": 0.01,
                                 "captures": [f"{p} seed {s}" for p, s in captures]},
            "rows": list(rows),
            "load_average_start": os.getloadavg()[0],
            "reference_s_start": reference_seconds(lib)}

    # the paper's row and the defaults' first (over every capture), then the additions: an
    # interrupted run has the comparison that matters most over all four captures
    order = [PAPER, ALL] + [r for r in rows if r not in (PAPER, ALL)]
    todo = [(p, s, row, where) for row in order for p, s in captures for where in ("in", "out")
            if row not in per_capture.get(f"{p} seed {s}", {}).get("rows", {})
            or where not in per_capture[f"{p} seed {s}"]["rows"][row]]
    caps = {}
    for preset, seed, row, where in tqdm(todo, desc="ablation runs", unit="run"):
        name = f"{preset} seed {seed}"
        if name not in caps:
            caps[name] = ablation_capture(lib, preset, seed=seed, **size)
            per_capture.setdefault(name, {"materials": list(caps[name].truth.material_names),
                                          "rows": {}})
        cap = caps[name]
        scores = run_configuration(cap, lib, rows[row], out_of_dictionary=(where == "out"))
        per_capture[name]["rows"].setdefault(row, {})[where] = scores
        tqdm.write(f"{name:17s} {row:32s} {where:3s}: normals {scores['normals_mean']:.2f} / "
                   f"{scores['normals_p95']:.2f} deg, held-out {scores['heldout']:.3f}, novel "
                   f"{scores['novel_linear_max']:.3f} / {scores['novel_tonemapped_max']:.3f} "
                   f"(tone-mapped), {scores['seconds']:.0f} s")
        data["captures"] = per_capture
        data["summary"] = summarise([c["rows"] for c in per_capture.values()])
        write_json(out_path, data)

    data["captures"] = per_capture
    data["summary"] = summarise([c["rows"] for c in per_capture.values()])
    data["load_average_end"] = os.getloadavg()[0]
    data["reference_s_end"] = reference_seconds(lib)
    print(f"wrote {write_json(out_path, data)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
