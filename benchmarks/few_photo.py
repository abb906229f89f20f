"""Benchmark of the few-photo model on the realistic suite: held-out photos, novel lights, normals.

For each scene of :mod:`uvbrdf.capture.fewphoto_scenes` (card with metallic ink, embossed lid,
glossy tile with grout; 9 photos, 8-bit gamma, ~4 % clipped, 0.5-1 px misregistration,
vignetting) it reports, for the project's flat-normal Lambert + global-lobe baseline
(:func:`uvbrdf.svbrdf.baseline.fit_baseline`) and the few-photo model
(:func:`uvbrdf.svbrdf.few_photo.fit_few_photo`, its level chosen inside every fit):

* **leave-one-photo-out**: each photo held out in turn, both fitted on the other 8 (the model's
  own choice re-run inside, nested), the held-out photo re-rendered; relative linear RMSE after
  one global scale, clipped pixels as lower bounds (:func:`uvbrdf.svbrdf.few_photo.
  heldout_scaled_error`), mean over the 9 folds and the folds where the model is worse;
* **novel lights**: fitted on all 9 photos, rendered at 6 collocated flash positions none of the
  photos used, against the true sample (same vignetting), same metric without clipping;
* **normals**: mean angular error against the true normals (the baseline's are flat);
* **timing**: the model on 256 x 256 x 9 photos including its model choice, beside the baseline
  on the same stack (the reference of the ratio).

Writes ``benchmarks/results/few_photo.json`` with the table.

Usage::

    .venv/bin/python benchmarks/few_photo.py            # 128 px study + 256 px timing
    .venv/bin/python benchmarks/few_photo.py --quick    # 40 px, no 256 px timing (smoke test)
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # the sibling _common, also when imported or run with -m
from _common import (  # noqa: E402
    load_average,
    machine_info,
    measure,
    reference_seconds,
    write_json,
)

RESULTS = HERE / "results" / "few_photo.json"


def _vignette(gt, cam):  # noqa: ANN001, ANN202
    ray = gt.world_points.astype(np.float64) - cam
    ray /= np.linalg.norm(ray, axis=-1, keepdims=True)
    ax = -np.asarray(cam) / np.linalg.norm(cam)
    return (np.clip(ray @ ax, 0, 1) ** 4)[..., None]


def scene_row(name: str, resolution: int, seed: int) -> dict:
    from uvbrdf.capture.fewphoto_scenes import fewphoto_scene, novel_lights, render_truth
    from uvbrdf.capture.stack import photo_subset
    from uvbrdf.svbrdf.baseline import fit_baseline
    from uvbrdf.svbrdf.few_photo import fit_few_photo, heldout_scaled_error
    from uvbrdf.svbrdf.result import angular_error

    st, gt = fewphoto_scene(name, resolution=resolution, seed=seed)
    q = st.n_photos
    clipped = ~st.valid & np.any(st.intensities >= 0.98, -1)
    loo_b, loo_m, chosen = [], [], []
    for hq in range(q):
        tr = np.setdiff1d(np.arange(q), [hq])
        sub = photo_subset(st, tr)
        b = fit_baseline(sub)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = fit_few_photo(sub)
        cp, lp = st.camera_positions[hq], st.light_positions[hq]
        loo_b.append(heldout_scaled_error(b.render(cp, lp), st.intensities[hq], st.valid[hq],
                                          clipped[hq])[0])
        loo_m.append(heldout_scaled_error(m.render(cp, lp, 1.0, st.light_axes[hq]),
                                          st.intensities[hq], st.valid[hq], clipped[hq])[0])
        chosen.append(m.meta["level_share"])
    b = fit_baseline(st)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = fit_few_photo(st)
    nl_b, nl_m = [], []
    ones = np.ones(gt.normals.shape[:2], bool)
    for lp in novel_lights(0.08):
        truth = render_truth(gt, lp, lp) * _vignette(gt, lp)
        nl_b.append(heldout_scaled_error(b.render(lp, lp), truth, ones)[0])
        nl_m.append(heldout_scaled_error(m.render(lp, lp), truth, ones)[0])
    flat = np.zeros_like(gt.normals)
    flat[..., 2] = 1
    return {
        "scene": name, "resolution": resolution, "photos": q,
        "clipped_fraction": round(float(gt.clipped_fraction), 4),
        "loo_baseline": round(float(np.mean(loo_b)), 4),
        "loo_model": round(float(np.mean(loo_m)), 4),
        "loo_gain": round(float(1 - np.mean(loo_m) / np.mean(loo_b)), 4),
        "loo_folds_model_worse": int(np.sum(np.array(loo_m) > np.array(loo_b))),
        "loo_per_fold_baseline": [round(float(x), 4) for x in loo_b],
        "loo_per_fold_model": [round(float(x), 4) for x in loo_m],
        "novel_baseline": round(float(np.mean(nl_b)), 4),
        "novel_model": round(float(np.mean(nl_m)), 4),
        "normals_baseline_deg": round(float(np.degrees(np.mean(angular_error(flat, gt.normals)))),
                                      3),
        "normals_model_deg": round(float(np.degrees(np.mean(angular_error(m.normals,
                                                                          gt.normals)))), 3),
        "chosen_all_photos": m.meta["chosen"],
        "level_share_all_photos": {k: round(v, 3) for k, v in m.meta["level_share"].items()},
        "fell_back_all_photos": m.meta["fell_back"],
        "falloff_exponent": m.meta["falloff_exponent"],
        "cv_heldout_mean": [round(x, 4) for x in m.meta["cv"]["heldout_mean"]],
        "cv_heldout_se": [round(x, 4) for x in m.meta["cv"]["heldout_se"]],
        "level_share_per_fold": chosen,
        "warnings": [str(w.message) for w in caught],
    }


def timing_256(seed: int) -> dict:
    """The few-photo model with its model choice on the card at 256 x 256 x 9, beside the
    baseline (the fixed reference of the same run), with the load average around it."""
    from uvbrdf.capture.fewphoto_scenes import fewphoto_scene
    from uvbrdf.svbrdf.baseline import fit_baseline
    from uvbrdf.svbrdf.few_photo import fit_few_photo

    load0 = load_average()
    st, _ = fewphoto_scene("card", resolution=256, seed=seed)
    _, tb = measure(fit_baseline, st)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, tm = measure(fit_few_photo, st)
    t = {"model_with_choice": tm, "baseline_reference": tb,
         "ratio": round(tm["seconds"] / max(tb["seconds"], 1e-9), 2), "target_s": 20.0,
         "load_average": [load0, load_average()], "reference_s": reference_seconds()}
    print(f"timing 256 x 256 x 9: model {tm['seconds']:.1f} s (baseline {tb['seconds']:.1f} s, "
          f"ratio {t['ratio']})")
    return t


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="40 px, no 256 px timing")
    ap.add_argument("--resolution", type=int, default=128, help="pixels of the study (128)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=RESULTS, help="result JSON")
    ap.add_argument("--timing-only", action="store_true",
                    help="re-measure only the 256 px timing and update it in --out")
    args = ap.parse_args(argv)
    if args.timing_only:
        if not args.out.is_file():
            print(f"few_photo.py: --timing-only updates an existing result, and {args.out} "
                  "does not exist: run without --timing-only first", file=sys.stderr)
            return 2
        out = json.loads(args.out.read_text())
        out["timing_256x256x9"] = timing_256(args.seed)
        out["timing_256x256x9"]["machine"] = machine_info()
        write_json(args.out, out)
        print(f"wrote {args.out}")
        return 0

    from uvbrdf.capture.fewphoto_scenes import SCENES

    res = 40 if args.quick else args.resolution
    rows = []
    for name in SCENES:
        rows.append(scene_row(name, res, args.seed))
        r = rows[-1]
        print(f"{name:5s} LOO baseline {r['loo_baseline']:.3f} model {r['loo_model']:.3f} "
              f"({100 * r['loo_gain']:+.0f} %, worse on {r['loo_folds_model_worse']}/9); novel "
              f"{r['novel_baseline']:.3f} / {r['novel_model']:.3f}; normals "
              f"{r['normals_baseline_deg']:.1f} / {r['normals_model_deg']:.1f} deg; "
              f"{r['chosen_all_photos']}", flush=True)
    out = {"machine": machine_info(), "rows": rows,
           "mean_loo_gain": round(float(np.mean([r["loo_gain"] for r in rows])), 4),
           "metric": "relative linear RMSE after one global scale; clipped pixels as lower "
                     "bounds (held-out photos); novel lights against the true sample"}
    if not args.quick:
        out["timing_256x256x9"] = timing_256(args.seed)
    print(f"mean leave-one-photo-out gain over the baseline: {100 * out['mean_loo_gain']:.0f} %")
    write_json(args.out, out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
