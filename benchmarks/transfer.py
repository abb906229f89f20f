"""Benchmark of the cross-library evaluation: a fixed dictionary scored on another database.

Loads ``merl-nbrdf`` and ``synthetic`` at the chapter's resolution (90 x 45 x 45; needs
``$UVBRDF_DATA_DIR`` with ``merl_nbrdf.zip``) and runs, in both directions
(merl-nbrdf -> synthetic, synthetic -> merl-nbrdf), :func:`uvbrdf.sampling.transfer.
cross_library` over **all targets x the six sampling methods of Fig. 3 x 5 trials** x the
recovery options of :data:`PRIORS` but ``safe`` (20 samples, log-space fit, Eq. (3)'s
alpha = 0, the plain and cosine metrics from the Gram matrices; ``fit`` and ``select`` on the
two univariate methods, for which they are made), with the whole-table baselines, and the same
options in-database (:func:`uvbrdf.sampling.transfer.in_database`, all six methods). The options'
parameters are chosen per direction by :func:`uvbrdf.sampling.transfer.choose_parameters` on
the declared choice half of the targets (even positions; draws of seed 1, the reported runs use
seed 0); the file records the choice and the split, so every table can be read on the report
half alone. The stand-in for materials no dictionary saw (``unseen``): over the merl-nbrdf
dictionary, the leave-one-cluster-out run (MERL's families held out whole,
:func:`uvbrdf.sampling.transfer.leave_one_cluster_out`) beside its in-database run, both with
the error and the recovered-to-true energy ratio per theta_d band, under the default
parameters plus ``safe``'s chosen inside the dictionary
(:func:`uvbrdf.sampling.transfer.choose_safe_candidate` on leave-one-cluster-out and
in-database runs with draws of seed 1); the option :func:`uvbrdf.sampling.transfer.recommend_option`
picks there, and that option from merl-nbrdf to the synthetic library. Times every
stage (wall and CPU seconds) and, in the same run, two references: the scale benchmarks' fixed
one (:func:`_common.reference_seconds`, 400 small NNLS problems, timed before and after, with
the load averages at both ends and the machine) and the univariate leave-one-out of
:func:`uvbrdf.sampling.loo.leave_one_out` over merl-nbrdf (5 trials, alpha = 0, plain + cosine,
no baselines), so the ratios travel between machines and loads (``whole_benchmark_in_reference``
is the whole run's wall time in units of the fixed reference).

Writes ``benchmarks/results/transfer.json`` with the timings and every result (chapter 02
reads its tables from there when it is present). Usage::

    .venv/bin/python benchmarks/transfer.py            # the full run (target: < 5 minutes)
    .venv/bin/python benchmarks/transfer.py --quick    # smoke test: 1 trial, half the materials
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "transfer.json"
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
import _common  # noqa: E402

METHODS = ("univariate", "univariate-stratified", "bivariate", "isotropic", "isotropic-grid",
           "optimal")
PRIORS_RUN = ("none", "analytic", "hybrid", "unseen-energy", "robust", "gated", "fit",
              "select")
#: the options made for univariate samples (fit, select: several refits each) run on the
#: univariate methods only; the other methods get the linear options
UNIVARIATE = ("univariate", "univariate-stratified")
PRIORS_OTHER = PRIORS_RUN[:6]
#: the options of the leave-one-cluster-out run (the recommendation chooses among them)
PRIORS_UNSEEN = ("none", "robust", "fit", "select", "safe")
#: theta_d band edges (degrees) of the error analysis
BANDS = (0.0, 20.0, 40.0, 60.0, 75.0, 90.0)


def _both(fn, ts, baselines, **kw):  # noqa: ANN001, ANN202
    """One result over every method: all options on the univariate methods, the linear ones
    on the others."""
    from uvbrdf.sampling.loo_result import LooResult

    a = fn(ts, methods=UNIVARIATE, priors=PRIORS_RUN, baselines=baselines, **kw)
    b = fn(ts, methods=tuple(m for m in METHODS if m not in UNIVARIATE), priors=PRIORS_OTHER,
           baselines=False, **kw)
    config = dict(a.config, methods=list(METHODS), priors=list(PRIORS_RUN),
                  priors_other_methods=list(PRIORS_OTHER))
    return LooResult(a.names, a.metrics, {**a.errors, **b.errors}, {}, config,
                     {**a.timings, **b.timings, "total": a.timings["total"] + b.timings["total"]})


def _unseen(ts, trials):  # noqa: ANN001, ANN202
    """The stand-in for materials the dictionary never saw: leave-one-cluster-out over the
    dictionary (MERL's families), beside its in-database run, with the theta_d bands; the
    options' parameters are the defaults plus safe's, chosen inside the dictionary
    (leave-one-cluster-out and in-database, draws of seed 1); the recommended option; and that
    option from the dictionary to the targets."""
    from uvbrdf.sampling.priors import PriorParams
    from uvbrdf.sampling.transfer import (
        SAFE_CHOICE_GRID,
        choose_parameters,
        cross_library,
        in_database,
        leave_one_cluster_out,
        recommend_option,
    )

    kw = dict(methods=("univariate",), priors=PRIORS_UNSEEN, n_samples=20, trials=trials,
              fit_space="log", alpha=0.0, metrics=("plain", "cosine"), progress=False,
              bands=BANDS)
    (params, choice), t_choose = _timed(choose_parameters, ts, on="cluster",
                                        grid=SAFE_CHOICE_GRID, trials=trials,
                                        start=PriorParams())
    indb, t_indb = _timed(in_database, ts, baselines=False, params=params, **kw)
    loco, t_loco = _timed(leave_one_cluster_out, ts, params=params, **kw)
    rec = recommend_option(loco, options=PRIORS_UNSEEN)
    cross, t_cross = _timed(cross_library, ts, params=params, baselines=False,
                            **{**kw, "priors": ("none", rec["option"])})
    print(f"unseen: {rec['line']}", flush=True)
    return {"choice": choice, "recommended": rec, "in_db": indb.to_dict(),
            "loco": loco.to_dict(), "cross": cross.to_dict(),
            "timings": {"choose": t_choose, "in_database": t_indb,
                        "leave_one_cluster_out": t_loco, "cross_library": t_cross}}


def _timed(fn, *args, **kwargs):  # noqa: ANN001, ANN202
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args, **kwargs)
    return out, {"seconds": round(time.perf_counter() - t0, 2),
                 "cpu_seconds": round(time.process_time() - c0, 2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="coarse grid, 1 trial, every other material (a smoke test)")
    ap.add_argument("--out", type=Path, default=RESULTS, help="result JSON")
    args = ap.parse_args(argv)

    from uvbrdf.library.core import load_library
    from uvbrdf.sampling.loo import leave_one_out
    from uvbrdf.sampling.loo_errors import prepare
    from uvbrdf.sampling.transfer import (
        choice_split,
        choose_parameters,
        cross_library,
        in_database,
        prepare_transfer,
    )

    load_start = _common.load_average()
    ref_before = _common.reference_seconds()
    resolution = "coarse" if args.quick else "medium"
    trials = 1 if args.quick else 5
    merl, t_merl = _timed(load_library, "merl-nbrdf", resolution, progress=False)
    syn, t_syn = _timed(load_library, "synthetic", resolution, progress=False)
    if args.quick:
        # a smoke test: every other material of each library (every family keeps members)
        merl = merl.subset(range(0, len(merl.names), 2))
        syn = syn.subset(range(0, len(syn.names), 2))
    out: dict = {"benchmark": "transfer", "python": platform.python_version(),
                 "numpy": np.__version__, "cpus": os.cpu_count(),
                 "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
                 "grid": list(merl.grid.shape), "methods": list(METHODS),
                 "priors": list(PRIORS_RUN), "samples": 20, "trials": trials,
                 "fit_space": "log", "alpha": 0.0, "metrics": ["plain", "cosine"],
                 "load": {"merl-nbrdf": t_merl, "synthetic": t_syn}, "runs": {}}
    kw = dict(n_samples=20, trials=trials, fit_space="log", alpha=0.0,
              metrics=("plain", "cosine"), progress=False)
    cross_seconds = 0.0
    cross_cpu = 0.0
    reuse = {}                       # Cook-Torrance rows per material set (fitted once each)
    for dname, D, tname, T in (("merl-nbrdf", merl, "synthetic", syn),
                               ("synthetic", syn, "merl-nbrdf", merl)):
        ts, t_prep = _timed(prepare_transfer, D.table, T.table, D.grid,
                            dictionary_names=D.names, target_names=T.names,
                            dictionary_label=dname, target_label=tname)
        # the options' parameters: chosen on the declared choice half of the targets, with
        # draws of their own seed; the runs below report all targets and each half
        (params, choice), t_choose = _timed(choose_parameters, ts, on="split", trials=trials)
        cross, t_cross = _timed(_both, cross_library, ts, reuse.get(tname, True),
                                params=params, **kw)
        indb, t_indb = _timed(_both, in_database, ts, reuse.get(dname, True), params=params,
                              **kw)
        reuse.setdefault(tname, cross)
        reuse.setdefault(dname, indb)
        cross_seconds += t_prep["seconds"] + t_choose["seconds"] + t_cross["seconds"]
        cross_cpu += t_prep["cpu_seconds"] + t_choose["cpu_seconds"] + t_cross["cpu_seconds"]
        halves = [h.tolist() for h in choice_split(ts.n_targets)]
        out["runs"][f"{dname}->{tname}"] = {"prepare": t_prep, "choose": t_choose,
                                            "cross_library": t_cross,
                                            "in_database": t_indb,
                                            "choice": choice,
                                            "split": {"choose": halves[0],
                                                      "report": halves[1]},
                                            "cross": cross.to_dict(),
                                            "in_db": indb.to_dict()}
        if dname == "merl-nbrdf":
            out["unseen"] = _unseen(ts, trials)
        del ts
        print(f"{dname} -> {tname}: prepare {t_prep['seconds']} s, choice {t_choose['seconds']}"
              f" s, cross-library {t_cross['seconds']} s, in-database {t_indb['seconds']} s",
              flush=True)
    # the fixed reference, timed in the same run
    setup = prepare(merl.table, merl.grid, merl.names)
    _, t_ref = _timed(leave_one_out, setup, methods=("univariate",), trials=trials, alpha=0.0,
                      fit_space="log", baselines=False, metrics=("plain", "cosine"),
                      progress=False)
    out["reference_loo_univariate"] = t_ref
    out["cross_library_both_directions"] = {"seconds": round(cross_seconds, 2),
                                            "cpu_seconds": round(cross_cpu, 2)}
    total = {k: round(sum(r[s][k] for r in out["runs"].values()
                          for s in ("prepare", "choose", "cross_library", "in_database"))
                      + sum(v[k] for v in out["load"].values())
                      + sum(v[k] for v in out["unseen"]["timings"].values()), 2)
             for k in ("seconds", "cpu_seconds")}
    ref_after = _common.reference_seconds()
    out["machine"] = _common.machine_info()
    out["reference_seconds"] = {"before": ref_before, "after": ref_after,
                                "what": "_common.reference_seconds (400 NNLS 60 x 32, best of 3)"}
    out["load_average_start"] = load_start
    out["load_average_end"] = _common.load_average()
    out["whole_benchmark"] = total
    out["whole_benchmark_in_reference"] = round(total["seconds"] / max(
        0.5 * (ref_before + ref_after), 1e-9), 1)
    out["load_average_1min"] = out["load_average_end"][0]
    out["ratio_to_reference"] = round(cross_seconds / max(t_ref["seconds"], 1e-9), 2)
    out["cpu_ratio_to_reference"] = round(cross_cpu / max(t_ref["cpu_seconds"], 1e-9), 2)
    out["target_seconds"] = 300
    out["peak_rss_gb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6, 2)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(args.out.name + ".partial")
    tmp.write_text(json.dumps(out, indent=1))
    tmp.replace(args.out)
    print(f"whole benchmark {total['seconds']:.0f} s wall ({total['cpu_seconds']:.0f} s CPU, "
          f"target {out['target_seconds']} s); fixed reference {ref_before} / {ref_after} s; "
          f"load {load_start} -> {out['load_average_end']}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
