"""Benchmark of the NNLS solvers: why the compiled search keeps its own single-problem solver.

The same random problems (near-collinear, non-negative atoms, as the per-pixel fits of Eq. 7 and
the exemplar fits of Eq. 4 are), solved by

* ``scipy``: :func:`scipy.optimize.nnls` in a Python loop -- the fixed reference, so the ratios
  travel between machines;
* ``batched``: :func:`uvbrdf.common.nnls.nnls_l1_gram`, all problems in one call (how the package
  fits pixels, exemplars and leave-one-out folds);
* ``one_at_a_time``: the same function called once per problem (the call pattern of the
  per-pixel search, which fits one pixel's problem inside its compiled loop);
* ``compiled``: :func:`uvbrdf.svbrdf.kernel.nnls_gram` (numba) in a compiled loop over the
  problems, the solver the search kernel calls (compilation excluded).

Each is timed (best of ``--repeat``) and checked against scipy's objective.  Writes
``benchmarks/results/nnls.json``.

Usage::

    .venv/bin/python benchmarks/nnls.py
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results" / "nnls.json"
sys.path.insert(0, str(HERE.parent))


def _problems(n: int, q: int, k: int, seed: int):  # noqa: ANN202
    rng = np.random.default_rng(seed)
    a = rng.random((n, q, k))
    a[:, :, 1] = 0.98 * a[:, :, 0] + 0.02 * a[:, :, 1]        # near-collinear atoms
    x = np.maximum(rng.normal(size=(n, k)), 0)
    y = np.einsum("nqk,nk->nq", a, x) + 0.05 * rng.normal(size=(n, q))
    g = np.einsum("nqk,nql->nkl", a, a)
    g = g + 1e-12 * (np.trace(g, axis1=1, axis2=2) / k)[:, None, None] * np.eye(k)
    b = np.einsum("nqk,nq->nk", a, y)
    return a, y, g, b


def _best(fn, repeat: int) -> tuple[float, object]:  # noqa: ANN001
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _case(n: int, q: int, k: int, repeat: int, compiled_loop) -> dict:  # noqa: ANN001
    from scipy.optimize import nnls

    from uvbrdf.common.nnls import nnls_l1_gram

    a, y, g, b = _problems(n, q, k, seed=k)
    compiled_loop(g[:2], b[:2])                                  # compile outside the timing
    n_one = min(n, 200)
    t_ref, ref = _best(lambda: np.array([nnls(a[i], y[i])[0] for i in range(n)]), 1)
    t_bat, xb = _best(lambda: nnls_l1_gram(g, b, ridge=0.0, tol=1e-9), repeat)
    t_one, _ = _best(lambda: [nnls_l1_gram(g[i], b[i], ridge=0.0, tol=1e-9)
                              for i in range(n_one)], repeat)
    t_cmp, xc = _best(lambda: compiled_loop(g, b), repeat)
    t_one_all = t_one * n / n_one

    def obj(x: np.ndarray) -> np.ndarray:
        return np.sum((y - np.einsum("nqk,nk->nq", a, x)) ** 2, axis=1)

    f_ref = obj(ref)
    return {
        "problems": n, "samples": q, "atoms": k,
        "seconds": {"scipy": round(t_ref, 4), "batched": round(t_bat, 4),
                    "one_at_a_time": round(t_one_all, 4), "compiled": round(t_cmp, 4)},
        "microseconds_per_problem": {
            "scipy": round(1e6 * t_ref / n, 2), "batched": round(1e6 * t_bat / n, 2),
            "one_at_a_time": round(1e6 * t_one / n_one, 2),
            "compiled": round(1e6 * t_cmp / n, 2)},
        "speedup_over_scipy": {"batched": round(t_ref / t_bat, 1),
                               "one_at_a_time": round(t_ref / t_one_all, 2),
                               "compiled": round(t_ref / t_cmp, 1)},
        "objective_excess_over_scipy_max": {
            "batched": float(np.max((obj(xb) - f_ref) / f_ref)),
            "compiled": float(np.max((obj(xc) - f_ref) / f_ref))},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--problems", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)

    from numba import njit

    from uvbrdf.svbrdf.kernel import nnls_gram

    @njit(cache=False)
    def compiled_loop(g, b):  # noqa: ANN001, ANN202
        out = np.zeros_like(b)
        x0 = np.zeros(b.shape[1])
        for i in range(b.shape[0]):
            out[i] = nnls_gram(g[i], b[i], x0, False)
        return out

    cases = []
    for q, k in ((40, 10), (60, 32)):
        row = _case(args.problems, q, k, args.repeat, compiled_loop)
        cases.append(row)
        print(json.dumps(row))
    results = {"benchmark": "nnls", "python": platform.python_version(),
               "numpy": np.__version__, "cpus": os.cpu_count(),
               "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "cases": cases}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_name(args.out.name + ".tmp")
    tmp.write_text(json.dumps(results, indent=1) + "\n")
    tmp.replace(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
