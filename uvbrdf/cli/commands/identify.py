"""``uvbrdf identify``: fit an analytic BRDF model to univariate samples (Sec. 3.1).

Reads a CSV file with a header row and the columns ``theta_h_deg, r, g, b`` and optionally
``theta_d_deg`` (the fixed, known flash/lens offset: one value for every row), fits the model with
:func:`uvbrdf.sampling.identify.fit_univariate`, and prints the parameters per channel, the RMS
residual and
the identifiability verdict. Exit status 0 when identified, 1 when the samples do not identify the
model (the message says which parameters and why), 2 on bad input.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
from pathlib import Path

import numpy as np

from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.identify import MODEL_NAMES, UnivariateFit, fit_univariate

HELP = "fit an analytic BRDF model to univariate samples (Sec. 3.1)"

REQUIRED = ("theta_h_deg", "r", "g", "b")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("samples", metavar="SAMPLES.csv",
                        help="CSV with columns theta_h_deg, r, g, b [, theta_d_deg]")
    parser.add_argument("--model", default="cook-torrance", choices=MODEL_NAMES,
                        help="analytic model to fit (default: cook-torrance)")
    parser.add_argument("--fresnel", default="constant", choices=("constant", "schlick", "exact"),
                        help="Cook-Torrance Fresnel form, used when theta_d > 0 "
                             "(default: constant, the paper's)")
    parser.add_argument("--theta-d", type=float, default=None, metavar="DEG",
                        help="fixed flash/lens offset theta_d in degrees (default: the "
                             "theta_d_deg column, else 0)")
    parser.add_argument("--noise", default="relative", choices=("relative", "absolute"),
                        help="noise model of the least squares (default: relative)")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT.json",
                        help="also write the fit as JSON")


def read_samples(path: Path) -> tuple[np.ndarray, np.ndarray, float | None]:
    """Read a samples CSV: (theta_h radians (N,), values (N, 3), theta_d radians or None)."""
    if not path.is_file():
        raise UvbrdfError(f"{path}: no such file; give a CSV with columns "
                          f"{', '.join(REQUIRED)} [, theta_d_deg]")
    with path.open(newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise UvbrdfError(f"{path}: empty file; expected a header {', '.join(REQUIRED)}")
    header = [h.strip().lower() for h in rows[0]]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise UvbrdfError(f"{path}: missing column(s) {', '.join(missing)} in the header "
                          f"{rows[0]}; expected {', '.join(REQUIRED)} [, theta_d_deg]")
    cols = list(REQUIRED) + (["theta_d_deg"] if "theta_d_deg" in header else [])
    idx = [header.index(c) for c in cols]
    data = []
    for line, r in enumerate(rows[1:], start=2):
        try:
            data.append([float(r[i]) for i in idx])
        except (ValueError, IndexError):
            raise UvbrdfError(f"{path}, line {line}: expected numbers in columns "
                              f"{', '.join(cols)}, got {r}") from None
    if not data:
        raise UvbrdfError(f"{path}: no samples after the header")
    a = np.array(data, dtype=np.float64)
    theta_d = None
    if a.shape[1] == 5:
        td = a[:, 4]
        if np.ptp(td) > 1e-9:
            raise UvbrdfError(
                f"{path}: theta_d_deg varies ({td.min():.4g} to {td.max():.4g}); univariate "
                "samples have one fixed flash/lens offset: split the file by offset")
        theta_d = float(np.radians(td[0]))
    return np.radians(a[:, 0]), a[:, 1:4], theta_d


def _table(fit: UnivariateFit) -> str:
    lines = [f"{'parameter':<12}{'r':>14}{'g':>14}{'b':>14}"]
    for k, v in fit.params.items():
        lines.append(f"{k:<12}" + "".join(f"{x:>14.6g}" for x in v))
    lines.append(f"{'residual':<12}" + "".join(f"{x:>14.3g}" for x in fit.residual))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    theta_h, values, td_file = read_samples(Path(args.samples))
    if args.theta_d is not None:
        td = float(np.radians(args.theta_d))
        if td_file is not None and abs(td - td_file) > 1e-9:
            raise UvbrdfError(
                f"--theta-d {args.theta_d} disagrees with the theta_d_deg column of "
                f"{args.samples} ({np.degrees(td_file):.4g}); give one of them")
    else:
        td = td_file if td_file is not None else 0.0
    fit = fit_univariate(args.model, theta_h, values, td, fresnel=args.fresnel,
                         noise=args.noise)
    print(f"model {args.model}"
          + (f" (fresnel {args.fresnel})" if args.model == "cook-torrance" else "")
          + f", {len(theta_h)} samples, theta_d = {np.degrees(td):.3g} deg")
    print(_table(fit))
    print(("identified: " if fit.identifiable else "NOT IDENTIFIABLE: ") + fit.message)
    if args.json is not None:
        out = {
            "model": fit.model,
            "fresnel": args.fresnel,
            "theta_d_deg": float(np.degrees(td)),
            "params": {k: v.tolist() for k, v in fit.params.items()},
            "rel_std": {k: [float(x) if np.isfinite(x) else None for x in v]
                        for k, v in fit.rel_std.items()},
            "residual": fit.residual.tolist(),
            "identifiable": fit.identifiable,
            "message": fit.message,
        }
        tmp = args.json.with_name(args.json.name + ".partial")
        try:
            tmp.write_text(json.dumps(out, indent=2))
            os.replace(tmp, args.json)
        except OSError as e:
            raise UvbrdfError(f"--json {args.json}: cannot write ({e.strerror})") from None
    return 0 if fit.identifiable else 1
