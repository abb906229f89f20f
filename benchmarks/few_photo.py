"""Benchmark of the few-photo model on the realistic suite: held-out photos, novel lights, normals.

Each scene of :mod:`uvbrdf.capture.simulator.fewphoto_scenes` is run as it was first built
(``realism="ideal"``: card with metallic ink, embossed lid, glossy tile with grout; 9 photos,
8-bit gamma, ~4 % clipped, 0.5-1 px misregistration, vignetting) and with what real captures get
wrong (``realism="real"``: an unknown 5-15 mm flash offset, recorded camera positions off by
2-15 mm, per-photo exposure jitter, a cos^2 flash profile, a black-level clamp), plus the two
harder scenes (``grazing``: camera ~10 cm above a 10 cm glossy tile, about a fifth of the pixels
valid in at most one photo; ``relief``: normals tilted by tens of degrees).  For the project's
flat-normal Lambert + global-lobe baseline (:func:`uvbrdf.svbrdf.baseline.fit_baseline`) and the
few-photo model (:func:`uvbrdf.svbrdf.few_photo.fit_few_photo` with its defaults, its level chosen
inside every fit) it reports:

* **leave-one-photo-out**: each photo held out in turn, both fitted on the other 8 (the model's
  own choice re-run inside, nested), the held-out photo re-rendered at its *recorded* camera and
  light; relative linear RMSE after one global scale, clipped pixels as lower bounds
  (:func:`uvbrdf.common.metrics.heldout_scaled_error`), mean over the 9 folds and the folds
  where the model is worse (by more than :data:`TIE`); a scene is **broken** when its mean
  held-out error is >= 0.95 (no better than predicting zero);
* **oracle and headroom**: the true sample
  (:func:`uvbrdf.capture.simulator.fewphoto_scenes.render_photo_truth`: the true maps, the
  simulator's vignetting, flash profile and exposure, no shift, noise or coding) scored with the
  same metric on the same held-out photos, rendered at the photo's true pose (``oracle_true``),
  at its recorded camera and light, where a held-out photo is re-rendered and no fit may refine
  it (``oracle_recorded``), and at the recorded camera with the true flash offset, the best a
  fit that learns the offset could do (``oracle_recorded_offset``); ``headroom`` = 1 -
  ``oracle_recorded_offset`` / baseline is the gain a perfect material estimate would show,
  beside the model's gain and the 30 % target in each summary.  The photos are misregistered
  by 0.5-1 px, which no fit can know for a held-out photo: ``oracle_true_shifted`` (the
  photo's own shift applied) shows what noise and coding alone leave, and
  ``oracle_recorded_offset_blurred`` (``headroom_blurred``) the truth filtered by the expected
  shift, the best prediction of a photo whose shift is unknown; a blurred estimate can score
  better than the sharp truth, so these are what the exact material gives, not bounds;
* **in-sample**: fitted on all 9 photos, the same metric on each of them, mean;
* **level shares** of the fit on all 9 photos and of every fold;
* **novel lights**: fitted on all 9 photos, rendered at 6 collocated flash positions none of the
  photos used, against the true sample (same vignetting and flash profile), same metric without
  clipping;
* **normals**: mean angular error against the true normals (the baseline's are flat);
* **timing**: the model on 256 x 256 x 9 photos including its model choice, beside the baseline
  on the same stack (the reference of the ratio).

Writes ``benchmarks/results/few_photo.json`` with the table: ``rows`` the first suite as built
(``realism="ideal"``), ``rows_real`` the scenes with real flaws and the harder scenes, a summary
of each.

Usage::

    .venv/bin/python benchmarks/few_photo.py            # 128 px study + 256 px timing
    .venv/bin/python benchmarks/few_photo.py --quick    # 16 px, 2 folds, no timing (smoke test)
    .venv/bin/python benchmarks/few_photo.py --oracle-only --resolution 64   # add the oracle
                                                        # columns to an existing result, no fits
    # the committed suite (results/few_photo.json): 64 px, the rows in two processes, the
    # earlier model's rows kept beside the new ones as ``previous_model``
    .venv/bin/python benchmarks/few_photo.py --resolution 64 --no-timing --jobs 2 --previous
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))  # the sibling _common, also when imported or run with -m
from _common import (  # noqa: E402
    load_average,
    machine_info,
    reference_seconds,
    timed,
    write_json,
)

RESULTS = HERE / "results" / "few_photo.json"


#: (scene, realism) rows of the study: the first suite as built, then with real flaws, then the
#: harder scenes (with real flaws).
ROWS = (("card", "ideal"), ("lid", "ideal"), ("tile", "ideal"), ("card", "real"),
        ("lid", "real"), ("tile", "real"), ("grazing", "real"), ("relief", "real"))
BROKEN = 0.95
#: A fold (and a row, on its mean) counts as worse when the model's held-out error exceeds the
#: baseline's by more than this (below the table's 4 decimals: a region that falls back
#: re-renders as the baseline up to float32 rounding).
TIE = 5e-5


#: The issue's target for the mean held-out gain over the baseline.
TARGET_GAIN = 0.30
#: Oracle columns: the row's key, where :func:`render_photo_truth` puts camera and flash and
#: what it does about the photo's misregistration.
ORACLES = (("oracle_true", "true", "none"), ("oracle_recorded", "recorded", "none"),
           ("oracle_recorded_offset", "recorded_offset", "none"),
           ("oracle_true_shifted", "true", "photo"),
           ("oracle_recorded_offset_blurred", "recorded_offset", "expected"))
#: Headroom columns: 1 - oracle / loo_baseline for these oracles.
HEADROOMS = (("headroom", "oracle_recorded_offset"), ("headroom_recorded", "oracle_recorded"),
             ("headroom_true", "oracle_true"),
             ("headroom_blurred", "oracle_recorded_offset_blurred"))


def _r(x: float) -> float:
    return round(float(x), 4)


def clipped_pixels(st) -> np.ndarray:  # noqa: ANN001
    """(Q, H, W) pixels the metric takes as lower bounds: invalid and at the white level."""
    return ~st.valid & np.any(st.intensities >= 0.98, -1)


def oracle_columns(st, gt, photos: int, loo_baseline: float) -> dict:  # noqa: ANN001
    """The held-out metric of the *true* sample on the first ``photos`` photos (the folds):
    :func:`render_photo_truth` at the true pose, at the recorded one (what a held-out photo is
    re-rendered at) and at the recorded camera with the true flash offset (what a fit that
    learns the offset could reach), each scored like a held-out re-render; besides, at the true
    pose with the photo's own shift (what noise and coding leave) and at the recorded camera
    with the true offset filtered by the expected misregistration (the best prediction of a
    photo whose shift is unknown).  ``headroom`` is the gain over the baseline that the
    recorded-camera, true-offset oracle gives, ``1 - oracle_recorded_offset / loo_baseline``
    (the others in :data:`HEADROOMS` likewise)."""
    from uvbrdf.capture.simulator.fewphoto_scenes import render_photo_truth
    from uvbrdf.common.metrics import heldout_scaled_error

    clipped = clipped_pixels(st)
    per: dict[str, list[float]] = {}
    for key, pose, shift in ORACLES:
        per[key] = [heldout_scaled_error(render_photo_truth(gt, st, k, pose, shift),
                                         st.intensities[k], st.valid[k], clipped[k])[0]
                    for k in range(photos)]
    out: dict = {key: _r(np.mean(v)) for key, v in per.items()}
    for key, oracle in HEADROOMS:
        out[key] = _r(1 - np.mean(per[oracle]) / loo_baseline)
    out["oracle_per_fold"] = {key: [_r(x) for x in v] for key, v in per.items()}
    return out


def scene_row(name: str, resolution: int, seed: int, realism: str = "ideal",
              folds: int | None = None) -> dict:
    from uvbrdf.capture.simulator.fewphoto_scenes import (
        fewphoto_scene,
        lens_vignetting,
        novel_lights,
        render_truth,
    )
    from uvbrdf.capture.stack import photo_subset
    from uvbrdf.common.metrics import angular_error, heldout_scaled_error
    from uvbrdf.svbrdf.baseline import fit_baseline
    from uvbrdf.svbrdf.few_photo import fit_few_photo

    st, gt = fewphoto_scene(name, realism=realism, resolution=resolution, seed=seed)
    q = st.n_photos
    clipped = clipped_pixels(st)

    def err(pred: np.ndarray, k: int) -> float:
        return heldout_scaled_error(pred, st.intensities[k], st.valid[k], clipped[k])[0]

    loo_b, loo_m, chosen, refined = [], [], [], []
    for hq in range(q if folds is None else min(folds, q)):
        tr = np.setdiff1d(np.arange(q), [hq])
        sub = photo_subset(st, tr)
        b = fit_baseline(sub)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            m = fit_few_photo(sub)
        cp, lp = st.camera_positions[hq], st.light_positions[hq]
        loo_b.append(err(b.render(cp, lp), hq))
        loo_m.append(err(m.render_photo(st, hq), hq))   # recorded pose + learned flash offset
        chosen.append({k: round(v, 3) for k, v in m.meta["level_share"].items()})
        refined.append(m.meta["refinement"]["used"])
    b = fit_baseline(st)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = fit_few_photo(st)
    ins_b = [err(b.render(st.camera_positions[k], st.light_positions[k]), k) for k in range(q)]
    ins_m = [err(m.render_photo(st, k), k) for k in range(q)]
    nl_b, nl_m = [], []
    ones = np.ones(gt.normals.shape[:2], bool)
    size = float(np.ptp(gt.world_points[..., 0])) + st.pixel_size
    for lp in novel_lights(size):
        truth = render_truth(gt, lp, lp, 1.0, -lp / np.linalg.norm(lp),
                             gt.flash_profile) * lens_vignetting(gt.world_points, lp,
                                                                 st.meta["vignetting"])
        nl_b.append(heldout_scaled_error(b.render(lp, lp), truth, ones)[0])
        nl_m.append(heldout_scaled_error(m.render(lp, lp), truth, ones)[0])
    flat = np.zeros_like(gt.normals)
    flat[..., 2] = 1
    lb, lm = float(np.mean(loo_b)), float(np.mean(loo_m))
    return {
        "scene": name, "realism": realism, "resolution": resolution, "seed": seed, "photos": q,
        "folds": len(loo_m),
        "clipped_fraction": _r(gt.clipped_fraction),
        "under_observed_fraction": _r(gt.under_observed_fraction),
        "flash_offset_mm": (None if gt.flash_offset_camera is None
                            else round(float(np.linalg.norm(gt.flash_offset_camera)) * 1e3, 2)),
        "flash_offset_known": gt.flash_offset_known,
        "pose_error_mm": [round(float(x) * 1e3, 2) for x in np.linalg.norm(gt.pose_errors, axis=1)],
        "exposure_gains": [round(float(x), 3) for x in gt.exposure_gains],
        "flash_profile_k": gt.flash_profile,
        "loo_baseline": _r(lb), "loo_model": _r(lm), "loo_gain": _r(1 - lm / lb),
        **oracle_columns(st, gt, len(loo_b), _r(lb)),
        "broken_model": lm >= BROKEN, "broken_baseline": lb >= BROKEN,
        "model_above_baseline": lm > lb + TIE,       # as a fold: beyond float32 rounding
        "loo_folds_model_worse": int(np.sum(np.array(loo_m) > np.array(loo_b) + TIE)),
        "loo_per_fold_baseline": [_r(x) for x in loo_b],
        "loo_per_fold_model": [_r(x) for x in loo_m],
        "in_sample_baseline": _r(np.mean(ins_b)), "in_sample_model": _r(np.mean(ins_m)),
        "novel_baseline": _r(np.mean(nl_b)), "novel_model": _r(np.mean(nl_m)),
        "normals_baseline_deg": round(float(np.degrees(np.mean(angular_error(flat, gt.normals)))),
                                      3),
        "normals_model_deg": round(float(np.degrees(np.mean(angular_error(m.normals,
                                                                          gt.normals)))), 3),
        "chosen_all_photos": m.meta["chosen"],
        "level_share_all_photos": {k: round(v, 3) for k, v in m.meta["level_share"].items()},
        "fell_back_all_photos": m.meta["fell_back"],
        "falloff_exponent": m.meta["falloff_exponent"],
        "albedo_max": _r(np.max(m.albedo)), "ks_max": _r(np.max(m.ks)),
        "cv_heldout_mean": [round(x, 4) for x in m.meta["cv"]["heldout_mean"]],
        "cv_heldout_se": [round(x, 4) for x in m.meta["cv"]["heldout_se"]],
        "level_share_per_fold": chosen,
        "refinements_per_fold": refined,
        "refinement_all_photos": {k: v for k, v in m.meta["refinement"].items()
                                  if k != "leave_one_photo_out"},
        "refinement_gain_all_photos": {k: {"gain": _r(v["gain"]), "gain_se": _r(v["gain_se"]),
                                           "kept": v["kept"]}
                                       for k, v in m.meta["refinement"]
                                       ["leave_one_photo_out"].items()},
        "flash_offset_true_camera_mm": (None if gt.flash_offset_camera is None else
                                        [round(float(x) * 1e3, 2)
                                         for x in gt.flash_offset_camera[:2]]),
        "timing_all_photos_s": round(float(m.meta["timing_s"]), 2),
        "warnings": [str(w.message) for w in caught],
    }


def row_summary(sel: list[dict]) -> dict:
    """A summary of result rows: the mean held-out errors and gain, the broken rows and the
    rows above the baseline, and the oracle means (:func:`headroom_summary`)."""
    if not sel:
        return {}
    return {"rows": [f"{r['scene']}/{r['realism']}" for r in sel],
            "mean_loo_baseline": _r(np.mean([r["loo_baseline"] for r in sel])),
            "mean_loo_model": _r(np.mean([r["loo_model"] for r in sel])),
            "mean_loo_gain": _r(np.mean([r["loo_gain"] for r in sel])),
            "broken": [f"{r['scene']}/{r['realism']}" for r in sel if r["broken_model"]],
            "above_baseline": [f"{r['scene']}/{r['realism']}" for r in sel
                               if r["model_above_baseline"]],
            **headroom_summary(sel)}


def headroom_summary(sel: list[dict]) -> dict:
    """Means over rows of the oracle columns and headrooms, beside the target gain."""
    out = {f"mean_{key}": _r(np.mean([r[key] for r in sel]))
           for key in [o[0] for o in ORACLES] + [h[0] for h in HEADROOMS]}
    out["target_gain"] = TARGET_GAIN
    out["target_within_headroom"] = bool(out["mean_headroom"] >= TARGET_GAIN)
    out["target_within_headroom_blurred"] = bool(out["mean_headroom_blurred"] >= TARGET_GAIN)
    return out


#: What the oracle columns are (written beside them).
ORACLE_NOTE = ("oracle_*: the same held-out metric for the true sample (render_photo_truth: true "
               "maps, vignetting, flash profile, exposure; no shift, noise, black level or "
               "coding) re-rendered at the photo's true pose, at its recorded camera and light, "
               "and at the recorded camera with the true flash offset, mean over the held-out "
               "photos; oracle_true_shifted also with the photo's own sub-pixel shift (what "
               "noise and coding leave), oracle_recorded_offset_blurred filtered by the "
               "expected shift (the best prediction when the shift is unknown); headroom = 1 - "
               "oracle_recorded_offset / loo_baseline (headroom_recorded, headroom_true, "
               "headroom_blurred likewise): the gain a perfect material estimate would show")


def _split(rows: list[dict]) -> dict[str, list[dict]]:
    ideal = [r for r in rows if r["realism"] == "ideal"]
    real = [r for r in rows if r["realism"] == "real"]
    return {"summary_ideal": ideal, "summary_real": real, "summary_all": ideal + real}


def add_oracles(path: Path, resolution: int, seed: int) -> str | None:
    """Add the oracle columns and headrooms to the rows and summaries of the result JSON
    ``path`` without refitting: render the scenes at ``resolution`` and ``seed``, after
    checking that the file's rows were run with them (resolution, photo count and, from the
    scene, the clipped and under-observed fractions, exposure gains and pose errors; the seed
    when recorded).  Returns the error line (and writes nothing) when they were not."""
    from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene

    if not path.is_file():
        return (f"few_photo.py: --oracle-only updates an existing result, and {path} does not "
                "exist: run without --oracle-only first")
    out = json.loads(path.read_text())
    rows = out.get("rows", []) + out.get("rows_real", [])
    if not rows:
        return f"few_photo.py: {path} has no rows to add oracle columns to"
    for r in rows:
        tag = f"{r['scene']}/{r['realism']}"
        if r["resolution"] != resolution:
            return (f"few_photo.py: {path} row {tag} was run at {r['resolution']} px, not "
                    f"{resolution} px: pass --resolution {r['resolution']}")
        if r.get("seed", seed) != seed:
            return (f"few_photo.py: {path} row {tag} was run with seed {r['seed']}, not {seed}: "
                    f"pass --seed {r['seed']}")
    scenes = []
    for r in rows:
        st, gt = fewphoto_scene(r["scene"], realism=r["realism"], resolution=resolution,
                                seed=seed)
        rendered = {"photos": st.n_photos, "clipped_fraction": _r(gt.clipped_fraction),
                    "under_observed_fraction": _r(gt.under_observed_fraction),
                    "exposure_gains": [round(float(x), 3) for x in gt.exposure_gains],
                    "pose_error_mm": [round(float(x) * 1e3, 2)
                                      for x in np.linalg.norm(gt.pose_errors, axis=1)]}
        for key, val in rendered.items():
            if r.get(key, val) != val:
                return (f"few_photo.py: {path} row {r['scene']}/{r['realism']} does not match "
                        f"the scene at seed {seed}, {resolution} px ({key} {r[key]} in the file, "
                        f"{val} rendered): pass the --seed it was run with")
        scenes.append((st, gt))
    for r, (st, gt) in zip(rows, scenes, strict=True):
        r.update(oracle_columns(st, gt, r["folds"], r["loo_baseline"]))
        _print_oracle(r)
    for key, sel in _split(rows).items():
        if out.get(key) and sel:
            out[key].update(headroom_summary(sel))
    out["oracle_note"] = ORACLE_NOTE
    write_json(path, out)
    _print_summaries(out)
    return None


TABLE_COLUMNS = (("baseline", "loo_baseline"), ("truth at true pose", "oracle_true"),
                 ("+ its own shift", "oracle_true_shifted"),
                 ("at recorded pose", "oracle_recorded"),
                 ("recorded camera, true offset", "oracle_recorded_offset"),
                 ("the same, blurred", "oracle_recorded_offset_blurred"))


def headroom_table(result: dict) -> str:
    """The markdown table of a result's rows: baseline, model (gain), the oracle columns and
    the headrooms, with a mean row (the table of ``docs/reconstruction_notes.md``)."""
    rows = result.get("rows", []) + result.get("rows_real", [])
    if not rows:
        return ""
    res = rows[0]["resolution"]
    head = [f"{res} px", "baseline", "model (gain)", *(c for c, _ in TABLE_COLUMNS[1:]),
            "headroom", "headroom, blurred"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]

    def pct(x: float) -> str:
        return f"{100 * x:+.0f} %"

    for r in rows:
        cells = [f"{r['scene']}/{r['realism']}", f"{r['loo_baseline']:.3f}",
                 f"{r['loo_model']:.3f} ({pct(r['loo_gain'])})",
                 *(f"{r[k]:.3f}" for _, k in TABLE_COLUMNS[1:]), pct(r["headroom"]),
                 pct(r["headroom_blurred"])]
        lines.append("| " + " | ".join(cells) + " |")
    sm = row_summary(rows)               # its means include the headrooms'
    lines.append(f"| **mean** | {sm['mean_loo_baseline']:.3f} | {sm['mean_loo_model']:.3f} "
                 f"({pct(sm['mean_loo_gain'])}) |" + " |" * (len(TABLE_COLUMNS) - 1)
                 + f" **{pct(sm['mean_headroom'])}** | **{pct(sm['mean_headroom_blurred'])}** |")
    return "\n".join(lines)


def _print_oracle(r: dict) -> None:
    print(f"{r['scene']:7s} {r['realism']:5s} oracle true {r['oracle_true']:.3f} recorded "
          f"{r['oracle_recorded']:.3f} recorded+offset {r['oracle_recorded_offset']:.3f} "
          f"(blurred {r['oracle_recorded_offset_blurred']:.3f}; true pose and shift "
          f"{r['oracle_true_shifted']:.3f}); baseline {r['loo_baseline']:.3f} model "
          f"{r['loo_model']:.3f}; headroom {100 * r['headroom']:+.0f} % (blurred "
          f"{100 * r['headroom_blurred']:+.0f} %, true pose {100 * r['headroom_true']:+.0f} %), "
          f"gain {100 * r['loo_gain']:+.0f} %", flush=True)


def _print_summaries(out: dict) -> None:
    for key in ("summary_ideal", "summary_real", "summary_all"):
        sm = out.get(key)
        if not sm:
            continue
        print(f"{key}: mean LOO baseline {sm['mean_loo_baseline']:.3f} model "
              f"{sm['mean_loo_model']:.3f} (mean gain {100 * sm['mean_loo_gain']:.0f} %, "
              f"headroom {100 * sm['mean_headroom']:.0f} %, blurred "
              f"{100 * sm['mean_headroom_blurred']:.0f} %, at the true pose "
              f"{100 * sm['mean_headroom_true']:.0f} %; target "
              f"{100 * sm['target_gain']:.0f} %); broken {sm['broken'] or 'none'}; above "
              f"baseline {sm['above_baseline'] or 'none'}")


def _row_job(job: tuple[str, str, int, int, int | None]) -> dict:
    name, realism, resolution, seed, folds = job
    return scene_row(name, resolution, seed, realism, folds)


def run_rows(todo: list[tuple[str, str]], resolution: int, seed: int, folds: int | None,
             jobs: int = 1) -> list[dict]:
    """:func:`scene_row` of every (scene, realism) of ``todo``, in ``jobs`` processes (each
    row is independent and deterministic for its seed, so the rows are the same as in one
    process), in the order of ``todo``."""
    work = [(name, realism, resolution, seed, folds) for name, realism in todo]
    if jobs <= 1 or len(work) <= 1:
        return [_row_job(w) for w in work]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(min(jobs, len(work)), mp_context=mp.get_context("spawn")) as ex:
        return list(ex.map(_row_job, work))


def git_commit() -> str | None:
    """The commit of the checkout the benchmark ran from (with ``+`` when it has changes)."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=HERE,
                              capture_output=True, text=True, timeout=10, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=HERE, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+" if dirty.stdout.strip() else "")


def timing_256(seed: int, resolution: int = 256) -> dict:
    """The few-photo model with its model choice on the card at 256 x 256 x 9 (or
    ``resolution``), beside the baseline (the reference of the ratio), with the load average
    around it and the fixed reference of the same run."""
    from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    from uvbrdf.svbrdf.baseline import fit_baseline
    from uvbrdf.svbrdf.few_photo import fit_few_photo

    load0 = load_average()
    st, _ = fewphoto_scene("card", resolution=resolution, seed=seed)
    _, tb = timed(fit_baseline, st)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, tm = timed(fit_few_photo, st)
    t = {"resolution": [resolution, resolution], "photos": st.n_photos,
         "model_with_choice": tm, "baseline_reference": tb,
         "ratio": round(tm["seconds"] / max(tb["seconds"], 1e-9), 2),
         "ratio_cpu": round(tm["cpu_seconds"] / max(tb["cpu_seconds"], 1e-9), 2),
         "target_s": 10.0, "load_average": [load0, load_average()],
         "reference_s": reference_seconds()}
    print(f"timing {resolution} x {resolution} x {st.n_photos}: model {tm['seconds']:.1f} s "
          f"({tm['cpu_seconds']:.1f} CPU s; baseline {tb['seconds']:.1f} s, "
          f"{tb['cpu_seconds']:.1f} CPU s, ratio {t['ratio']})")
    return t


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="16 px, 2 folds, no 256 px timing")
    ap.add_argument("--resolution", type=int, default=128, help="pixels of the study (128)")
    ap.add_argument("--folds", type=int, default=None, help="leave out only the first N photos")
    ap.add_argument("--rows", nargs="*", default=None,
                    help="scene/realism rows to run (default all, e.g. card/real grazing/real)")
    ap.add_argument("--no-timing", action="store_true", help="skip the 256 px timing")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=RESULTS, help="result JSON")
    ap.add_argument("--timing-only", action="store_true",
                    help="re-measure only the 256 px timing and update it in --out")
    ap.add_argument("--table", action="store_true",
                    help="print the markdown table of --out (rows, oracle, headroom) and exit")
    ap.add_argument("--jobs", type=int, default=1,
                    help="run the rows in this many processes (one file is written)")
    ap.add_argument("--previous", action="store_true",
                    help="keep the rows of the existing --out as previous_model, for comparison")
    ap.add_argument("--oracle-only", action="store_true",
                    help="add the oracle columns and headrooms to --out without refitting "
                         "(its rows must have been run at --resolution and --seed)")
    args = ap.parse_args(argv)
    res = 16 if args.quick else args.resolution
    if args.table:
        if not args.out.is_file():
            print(f"few_photo.py: --table prints the table of an existing result, and "
                  f"{args.out} does not exist", file=sys.stderr)
            return 2
        print(headroom_table(json.loads(args.out.read_text())))
        return 0
    if args.oracle_only:
        msg = add_oracles(args.out, res, args.seed)
        if msg:
            print(msg, file=sys.stderr)
            return 2
        print(f"wrote {args.out}")
        return 0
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

    folds = 2 if args.quick else args.folds
    load0 = load_average()
    t0 = time.perf_counter()
    unknown = sorted(set(args.rows or ()) - {f"{a}/{b}" for a, b in ROWS})
    if unknown:
        print(f"few_photo.py: unknown --rows {' '.join(unknown)}; the rows are "
              f"{' '.join(f'{a}/{b}' for a, b in ROWS)}", file=sys.stderr)
        return 2
    previous = None
    if args.previous:
        if not args.out.is_file():
            print(f"few_photo.py: --previous keeps the rows of {args.out} beside the new ones, "
                  "and that file does not exist: run without --previous", file=sys.stderr)
            return 2
        old = json.loads(args.out.read_text())
        previous = {k: old[k] for k in ("rows", "rows_real", "summary_all", "run")
                    if k in old}
    todo = [r for r in ROWS if args.rows is None or f"{r[0]}/{r[1]}" in args.rows]
    rows = run_rows(todo, res, args.seed, folds, max(1, args.jobs))
    for r in rows:
        name, realism = r["scene"], r["realism"]
        flag = " BROKEN" if r["broken_model"] else (" above baseline" if r[
            "model_above_baseline"] else "")
        print(f"{name:7s} {realism:5s} LOO baseline {r['loo_baseline']:.3f} model "
              f"{r['loo_model']:.3f} ({100 * r['loo_gain']:+.0f} %, worse on "
              f"{r['loo_folds_model_worse']}/{r['folds']}){flag}; in-sample "
              f"{r['in_sample_baseline']:.3f} / {r['in_sample_model']:.3f}; novel "
              f"{r['novel_baseline']:.3f} / {r['novel_model']:.3f}; normals "
              f"{r['normals_baseline_deg']:.1f} / {r['normals_model_deg']:.1f} deg; "
              f"{r['chosen_all_photos']} {r['level_share_all_photos']}", flush=True)
        _print_oracle(r)

    groups = _split(rows)
    ideal, real = groups["summary_ideal"], groups["summary_real"]
    # "rows" keeps the first suite as built (chapter 04 reads it); the flawed and harder
    # scenes are "rows_real"
    out = {"machine": machine_info(), "quick": bool(args.quick), "seed": args.seed,
           "rows": ideal, "rows_real": real,
           **{key: row_summary(sel) for key, sel in groups.items()},
           "mean_loo_gain": _r(np.mean([r["loo_gain"] for r in ideal])) if ideal else None,
           "load_average": [load0, load_average()], "reference_s": reference_seconds(),
           "broken_threshold": BROKEN,
           "metric": "relative linear RMSE after one global scale; clipped pixels as lower "
                     "bounds (held-out photos, at their recorded camera and light); novel lights "
                     "against the true sample",
           "oracle_note": ORACLE_NOTE,
           "run": {"argv": list(sys.argv[1:] if argv is None else argv), "jobs": args.jobs,
                   "commit": git_commit(), "seconds": round(time.perf_counter() - t0, 1)}}
    if previous is not None:
        out["previous_model"] = previous
    if not args.quick and not args.no_timing:
        out["timing_256x256x9"] = timing_256(args.seed)
    _print_summaries(out)
    write_json(args.out, out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
