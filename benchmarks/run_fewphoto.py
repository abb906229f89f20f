"""``uvbrdf run`` on a 9-photo capture: the few-photo model end to end, timed per stage.

A real phone capture as MaterialGAN-style datasets give it (nine rectified, gamma-encoded flash
photos of a near-planar sample, camera = flash positions in capture.json, unknown flash power)
is simulated by :func:`uvbrdf.capture.simulator.fewphoto_scenes.fewphoto_scene` ("card") at the
import's own resolution, written as a capture folder and run through
:func:`uvbrdf.apply.run.run_capture` twice: with the few-photo model (its default for <= 12
photos: the level chosen by leave-one-photo-out) and with its baseline level alone (the flat
Lambert + global-lobe fit, no choice), which every few-photo run contains.  Each run's stage
times come from run.json's ``timings_s``; the ratio of the two totals is what the model's choice
and refinement cost over the baseline.  Target: <= 120 s for 1024 x 1024 x 9 on a quiet machine.

A second section times the model's fit alone, with its level choice, on the card at
256 x 256 x 9 beside the baseline's fit on the same stack (``few_photo.timing_256``; target
<= 10 s).  Wall and CPU seconds are both recorded (the machine is shared: CPU seconds are
what a quiet machine would take, within the cost of the contention; no :mod:`tracemalloc`,
which would slow the timed code), with a fixed reference
(:func:`_common.reference_seconds`), the load averages and ``uptime`` around each part, all in
the same run.  The compiled kernels of the model (numba) are loaded from their cache by the
first run, as a user's ``uvbrdf run`` does.

Usage::

    .venv/bin/python benchmarks/run_fewphoto.py                 # 1024 x 1024 x 9 + 256 px fit
    .venv/bin/python benchmarks/run_fewphoto.py --quick         # 32 px and 16 px (smoke test)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _common  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "run_fewphoto.json"
TARGET_S = 120.0


def write_capture_folder(folder: Path, resolution: int, scene: str = "card") -> Path:
    """The simulated 9-photo rectified capture as a capture folder (PNG photos, gamma 2.2)."""
    from uvbrdf.capture.simulator.fewphoto_scenes import write_fewphoto_capture

    return write_fewphoto_capture(folder, scene, resolution)


def one_run(capture: Path, out: Path, pixel_size_m: float, few_photo: dict) -> dict:
    """``run_capture`` on ``capture``; its stage times (run.json) and its results' numbers."""
    from uvbrdf.apply.run import RunOptions, run_capture

    opts = RunOptions(pixel_size_m=pixel_size_m, resolution="coarse", surface_image=False,
                      progress=False, few_photo=few_photo)
    load0 = _common.load_average()
    t0 = time.perf_counter()
    ctx, mem = _common.timed(run_capture, capture, out, opts)
    wall = time.perf_counter() - t0
    rj = json.loads((out / "run.json").read_text())
    r, ho = rj["reconstruct"], rj.get("heldout", {})
    return {"stages_s": rj["timings_s"], "total_s": rj["timings_s"]["total"],
            "wall_s": round(wall, 2), "cpu_s": mem["cpu_seconds"],
            "peak_rss_mib": mem["peak_rss_mib"], "level_share": r.get("level_share"),
            "chosen": r.get("chosen"), "heldout_error": ho.get("ours"),
            "baseline_heldout_error": ho.get("baseline"),
            "load_average": [load0, _common.load_average()], "warnings": rj["warnings"]}


def uptime() -> str:
    """The ``uptime`` line (the load of the shared machine), '' where there is no such command."""
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, timeout=10,
                              check=False).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--resolution", type=int, default=1024)
    ap.add_argument("--quick", action="store_true",
                    help="32 px run, 16 px fit (smoke test, not a measurement)")
    ap.add_argument("--fit-resolution", type=int, default=256,
                    help="pixels a side of the fit-with-choice section (256)")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    res = 32 if args.quick else args.resolution
    ref = _common.reference_seconds()
    up0 = uptime()
    with tempfile.TemporaryDirectory(prefix="uvbrdf-run-fewphoto-") as tmp:
        t = Path(tmp)
        t0 = time.perf_counter()
        cap = write_capture_folder(t / "capture", res)
        simulate_s = round(time.perf_counter() - t0, 2)
        px = 0.08 / res
        model = one_run(cap, t / "model", px, {})
        base = one_run(cap, t / "baseline", px, {"levels": ("baseline",)})
    ratio = round(model["total_s"] / max(base["total_s"], 1e-9), 2)
    up1 = uptime()
    import few_photo

    fit = few_photo.timing_256(0, 16 if args.quick else args.fit_resolution)
    fit["uptime"] = [up1, uptime()]
    out = {
        "what": "uvbrdf run (run_capture) on a 9-photo rectified capture folder, few-photo "
                "model vs its baseline level alone; stage times from run.json",
        "resolution": [res, res], "photos": 9, "quick": bool(args.quick),
        "simulate_and_write_s": simulate_s, "few_photo_model": model,
        "baseline_only": base, "ratio_to_baseline": ratio,
        "ratio_to_baseline_cpu": round(model["cpu_s"] / max(base["cpu_s"], 1e-9), 2),
        "target_s": TARGET_S,
        "meets_target": bool(model["total_s"] <= TARGET_S) if not args.quick else None,
        "meets_target_cpu": bool(model["cpu_s"] <= TARGET_S) if not args.quick else None,
        "reference_s": ref, "reference_s_after": _common.reference_seconds(),
        "model_over_reference": round(model["total_s"] / ref, 1),
        "model_cpu_over_reference": round(model["cpu_s"] / ref, 1),
        "uptime": [up0, up1],
        "fit_with_choice": fit,
        "fit_meets_target": (bool(fit["model_with_choice"]["seconds"] <= fit["target_s"])
                             if not args.quick else None),
        "fit_meets_target_cpu": (bool(fit["model_with_choice"]["cpu_seconds"]
                                      <= fit["target_s"]) if not args.quick else None),
        "machine": _common.machine_info(),
    }
    _common.write_json(args.out, out)
    print(f"run_fewphoto: {res} x {res} x 9: few-photo run {model['total_s']:.1f} s "
          f"({model['cpu_s']:.1f} CPU s; reconstruct {model['stages_s'].get('reconstruct', 0):.1f}"
          f" s), baseline-only {base['total_s']:.1f} s ({base['cpu_s']:.1f} CPU s), ratio "
          f"{ratio}; reference {ref} s; load {model['load_average'][0]} -> "
          f"{base['load_average'][1]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
