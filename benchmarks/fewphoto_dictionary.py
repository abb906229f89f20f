"""Benchmark: which dictionary a real few-photo capture should use, on the realistic suite.

For each scene of :mod:`uvbrdf.capture.simulator.fewphoto_scenes` (card with metallic ink, embossed
lid, glossy tile with grout; 9 photos, 8-bit gamma, ~4 % clipped, misregistration, vignetting) and
each dictionary of :data:`_few_photo_policy.DICTIONARIES` (``synthetic``, ``merl-nbrdf``,
their union, and each with the analytic Lambert + GGX atoms), the dictionary reconstruction of
Sec. 4 (:func:`uvbrdf.reconstruct` with its defaults: cross-validated priors, the capture
uncalibrated as its metadata says) is fitted with one photo left out and re-renders it; beside
it, on the same folds, the flat-normal Lambert + global-lobe baseline
(:func:`uvbrdf.svbrdf.baseline.fit_baseline`) and the nested few-photo model
(:func:`uvbrdf.svbrdf.few_photo.fit_few_photo`).  The metric is the benchmark
``few_photo.py``'s: relative linear RMSE after one global scale, clipped pixels as lower bounds
(:func:`uvbrdf.common.metrics.heldout_scaled_error`).

A dictionary fit takes minutes even at 12 px on this machine (its cross-validation and exemplar
selection have a fixed cost), so the study runs at 24 px and on one fold by default
(``--folds``, default photo 4; more folds multiply the time); the JSON says which folds and
which dictionaries were measured (it is written after every fit).  The choice
(:func:`_few_photo_policy.choose_real_capture_model`) is written into the JSON.

Writes ``benchmarks/results/fewphoto_dictionary.json`` after every fit (a stopped run keeps what
it measured); ``--models-only`` refreshes the baseline and few-photo rows and keeps the
dictionary rows of an existing file.

Usage::

    .venv/bin/python benchmarks/fewphoto_dictionary.py                 # 24 px, photo 4 left out
    .venv/bin/python benchmarks/fewphoto_dictionary.py --folds 1 4 7 --resolution 32
    .venv/bin/python benchmarks/fewphoto_dictionary.py --quick   # 12 px, synthetic only (smoke)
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
from _common import machine_info, write_json  # noqa: E402
from _few_photo_policy import (  # noqa: E402
    DICTIONARIES,
    choose_real_capture_model,
    real_capture_dictionary,
)

RESULTS = HERE / "results" / "fewphoto_dictionary.json"


def _score(model, st, hq: int, clipped) -> float:  # noqa: ANN001
    from uvbrdf.common.metrics import heldout_scaled_error

    pred = model.render(st.camera_positions[hq], st.light_positions[hq], 1.0, st.light_axes[hq])
    return float(heldout_scaled_error(pred, st.intensities[hq], st.valid[hq], clipped[hq])[0])


def _summary(out: dict) -> None:
    base = {s: float(np.mean(v)) for s, v in out["per_fold"]["baseline"].items()}
    errors = {c: {s: float(np.mean(v)) for s, v in rows.items() if len(v) == len(out["folds"])}
              for c, rows in out["per_fold"].items() if c != "baseline"}
    out["mean"] = {c: {s: round(e, 4) for s, e in rows.items()} for c, rows in errors.items()}
    out["mean"]["baseline"] = {s: round(e, 4) for s, e in base.items()}
    out["gain_over_baseline"] = {c: {s: round(1 - e / base[s], 4) for s, e in rows.items()}
                                 for c, rows in errors.items()}
    dicts = {c: r for c, r in errors.items() if c.startswith("dictionary:") and set(r) >= set(base)}
    choice, why = choose_real_capture_model(errors, base)
    # the dictionary to use when a dictionary fit is asked for: the lowest mean error relative
    # to the baseline's
    rel = {c: float(np.mean([dicts[c][s] / base[s] for s in base])) for c in dicts}
    least = min(rel, key=rel.get) if rel else ""
    out["choice"] = {"model": choice, "reason": why,
                     "dictionary": least.removeprefix("dictionary:"),
                     "dictionary_error_over_baseline": round(rel[least], 3) if rel else None}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--resolution", type=int, default=24, help="pixels of the study (24)")
    ap.add_argument("--folds", type=int, nargs="+", default=[4],
                    help="photos left out, one fold each (default 4)")
    ap.add_argument("--dictionaries", nargs="+", default=None,
                    help="subset of _few_photo_policy.DICTIONARIES (default all)")
    ap.add_argument("--models-only", action="store_true",
                    help="refresh the baseline and few-photo rows, keep the dictionary rows")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=RESULTS, help="result JSON")
    ap.add_argument("--quick", action="store_true",
                    help="a smoke test: 12 px, the synthetic dictionaries only")
    args = ap.parse_args(argv)
    if args.quick:
        args.resolution = 12
        args.dictionaries = args.dictionaries or ["synthetic", "synthetic+analytic"]

    from uvbrdf.capture.simulator.fewphoto_scenes import SCENES, fewphoto_scene
    from uvbrdf.capture.stack import photo_subset
    from uvbrdf.svbrdf.baseline import fit_baseline
    from uvbrdf.svbrdf.few_photo import fit_few_photo
    from uvbrdf.svbrdf.pipeline import reconstruct

    # the libraries and their union first, the analytic atoms after (a stopped run keeps those)
    dicts = list(args.dictionaries or sorted(DICTIONARIES, key=lambda d: ("analytic" in d,
                                                                          d.count("+"))))
    out: dict = {"machine": machine_info(), "resolution": args.resolution,
                 "photos": 9, "folds": list(args.folds), "seed": args.seed,
                 "metric": "relative linear RMSE after one global scale; clipped pixels as lower "
                           "bounds; the photo of each fold left out of every fit",
                 "reconstruct": "uvbrdf.reconstruct(stack, library) with its defaults "
                                "(regularization 'cv', K = 10, uncalibrated from the metadata)",
                 "per_fold": {"baseline": {}, "few-photo": {}}, "seconds": {}}
    if args.models_only and args.out.is_file():
        old = json.loads(args.out.read_text())
        if old.get("resolution") != args.resolution or old.get("folds") != list(args.folds):
            raise SystemExit(f"{args.out}: made at another resolution or folds; rerun in full")
        out["per_fold"].update({k: v for k, v in old["per_fold"].items()
                                if k.startswith("dictionary:")})
        out["seconds"].update({k: v for k, v in old["seconds"].items()
                               if k.startswith("dictionary:")})
        dicts = []
    stacks = {}
    for name in SCENES:
        st, _ = fewphoto_scene(name, resolution=args.resolution, seed=args.seed)
        clipped = ~st.valid & np.any(st.intensities >= 0.98, -1)
        stacks[name] = (st, clipped)
        for key in ("baseline", "few-photo"):
            out["per_fold"][key][name] = []
        for hq in args.folds:
            sub = photo_subset(st, np.setdiff1d(np.arange(st.n_photos), [hq]))
            out["per_fold"]["baseline"][name].append(round(_score(fit_baseline(sub), st, hq,
                                                                  clipped), 4))
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                m = fit_few_photo(sub)
            out["seconds"].setdefault("few-photo", []).append(round(time.perf_counter() - t0, 1))
            out["per_fold"]["few-photo"][name].append(round(_score(m, st, hq, clipped), 4))
        print(f"{name:5s} baseline {np.mean(out['per_fold']['baseline'][name]):.3f} few-photo "
              f"{np.mean(out['per_fold']['few-photo'][name]):.3f}", flush=True)
    _summary(out)
    write_json(args.out, out)
    for spec in dicts:
        lib = real_capture_dictionary(spec, progress=False)
        key = f"dictionary:{spec}"
        out["per_fold"][key] = {}
        for name in SCENES:
            st, clipped = stacks[name]
            out["per_fold"][key][name] = []
            for hq in args.folds:
                sub = photo_subset(st, np.setdiff1d(np.arange(st.n_photos), [hq]))
                t0 = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    rec = reconstruct(sub, lib)
                out["seconds"].setdefault(key, []).append(round(time.perf_counter() - t0, 1))
                out["per_fold"][key][name].append(round(_score(rec, st, hq, clipped), 4))
                _summary(out)
                write_json(args.out, out)
            print(f"{name:5s} {spec}: {np.mean(out['per_fold'][key][name]):.3f} "
                  f"({len(lib)} materials)", flush=True)
    _summary(out)
    write_json(args.out, out)
    c = out["choice"]
    print(f"choice: {c['model']} ({c['reason']}); the least bad dictionary {c['dictionary']} "
          f"(error {c['dictionary_error_over_baseline']} x the baseline's)")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
