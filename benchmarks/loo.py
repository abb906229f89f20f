"""Benchmark of the leave-one-out evaluation (Sec. 3.2, Fig. 3): the chapter's full run, timed.

Loads ``merl-nbrdf`` at the notebook's resolution (90 x 45 x 45) when its data is found
(``$UVBRDF_DATA_DIR``; else the ``synthetic`` library), and times, with wall and CPU seconds:

* ``prepare``: the per-metric Gram matrices every fold shares;
* the full leave-one-out of the notebook: 100 materials x 5 trials x the methods of Fig. 3
  (univariate, univariate-stratified, bivariate, isotropic, isotropic-grid, optimal), 20
  samples, log-space recovery with lambda cross-validated per group (1 trial per inner fold),
  all three metrics, and the whole-table baselines; per stage;
* the solver alone: problems per second of :func:`uvbrdf.common.nnls.nnls_l1` on the univariate
  folds (100 materials x 5 trials x 3 channels, 99 atoms, 20 samples).

Also records the summary table of that run. Writes ``benchmarks/results/loo.json``.

Usage::

    .venv/bin/python benchmarks/loo.py            # the full run
    .venv/bin/python benchmarks/loo.py --quick    # coarse grid, 2 trials (a smoke test)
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

# as in the notebook: one OpenBLAS thread (many small batched calls; threads oversubscribe a
# shared 2-core machine). Set OPENBLAS_NUM_THREADS yourself to measure otherwise.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "loo.json"
sys.path.insert(0, str(HERE.parent))

METHODS = ("univariate", "univariate-stratified", "bivariate", "isotropic", "isotropic-grid",
           "optimal")


def _timed(fn, *args, **kwargs):  # noqa: ANN001, ANN202
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn(*args, **kwargs)
    return out, {"seconds": round(time.perf_counter() - t0, 2),
                 "cpu_seconds": round(time.process_time() - c0, 2)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="coarse grid, 2 trials")
    ap.add_argument("--out", type=Path, default=RESULTS, help="result JSON")
    args = ap.parse_args(argv)

    from uvbrdf.common.nnls import nnls_l1
    from uvbrdf.errors import UvbrdfError
    from uvbrdf.library.core import load_library
    from uvbrdf.sampling.loo import leave_one_out
    from uvbrdf.sampling.loo_errors import prepare
    from uvbrdf.sampling.operators import univariate
    from uvbrdf.sampling.penalty import lambda_rule
    from uvbrdf.sampling.recover import fit_weights
    from uvbrdf.sampling.samples import design_matrix

    resolution = "coarse" if args.quick else "medium"
    trials = 2 if args.quick else 5
    try:
        lib, t_load = _timed(load_library, "merl-nbrdf", resolution, progress=False)
        name = "merl-nbrdf"
    except UvbrdfError as e:
        print(f"merl-nbrdf not available ({e}); using the synthetic library", file=sys.stderr)
        lib, t_load = _timed(load_library, "synthetic", resolution, progress=False)
        name = "synthetic"
    setup, t_prep = _timed(prepare, lib.table, lib.grid, lib.names)
    res, t_loo = _timed(leave_one_out, setup, methods=METHODS, n_samples=20, trials=trials,
                        fit_space="log", alpha="cv", cv_trials=1, progress=True)

    # the solver alone on the univariate folds
    M = setup.n_materials
    ar = np.arange(M)
    S = univariate(lib.grid, 20, shape=(M, trials), rng=0)
    A = design_matrix(setup.table, S)
    y = A[ar, :, :, ar, :]
    w = fit_weights(S, y, "log")
    A = (A * w[..., None, :]).transpose(0, 1, 4, 2, 3)
    y = (y * w).transpose(0, 1, 3, 2)
    allowed = np.broadcast_to((ar[:, None] != ar[None, :])[:, None, None, :], A.shape[:3] + (M,))
    lam = lambda_rule(A, y, 1e-3, allowed=allowed)
    (c, it), t_solve = _timed(nnls_l1, A, y, lam[..., None], allowed=allowed,
                              return_iterations=True)
    n_prob = int(np.prod(A.shape[:3]))
    t_solve["problems"] = n_prob
    t_solve["problems_per_second"] = round(n_prob / max(t_solve["seconds"], 1e-9), 1)
    t_solve["iterations_max"] = int(it.max())
    t_solve["iterations_mean"] = round(float(it.mean()), 1)
    t_solve["nonzeros_mean"] = round(float((c > 0).sum(-1).mean()), 1)

    results = {
        "benchmark": "loo",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "cpus": os.cpu_count(),
        "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "library": name,
        "materials": M,
        "grid": list(lib.grid.shape),
        "evaluation_bins": int(setup.rows.size),
        "methods": list(METHODS),
        "samples": 20,
        "trials": trials,
        "fit_space": "log",
        "alpha": "cv",
        "load_library": t_load,
        "prepare": t_prep,
        "leave_one_out": t_loo,
        "leave_one_out_stages_seconds": {k: round(v, 2) for k, v in res.timings.items()},
        "solver_univariate_folds": t_solve,
        "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
        "summary": [{k: (round(v, 4) if isinstance(v, float) else v) for k, v in row.items()}
                    for row in res.summary()],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(args.out.name + ".tmp")
    tmp.write_text(json.dumps(results, indent=1) + "\n")
    tmp.replace(args.out)
    print(res.markdown())
    print(json.dumps({k: v for k, v in results.items() if k != "summary"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
