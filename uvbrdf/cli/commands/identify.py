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
from pathlib import Path

import numpy as np

from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.identify import UnivariateFit, fit_univariate
from uvbrdf.sampling.identify_slices import MODEL_NAMES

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
    if not np.all(np.isfinite(a)):
        k = int(np.flatnonzero(~np.all(np.isfinite(a), axis=1))[0])
        raise UvbrdfError(f"{path}, line {k + 2}: NaN or infinite value; drop or repair that "
                          "sample")
    th = a[:, 0]
    if th.min() < 0 or th.max() >= 90:
        raise UvbrdfError(f"{path}: theta_h_deg must be in [0, 90) degrees, got {th.min():.4g} "
                          f"to {th.max():.4g}")
    if len(th) >= 3 and th.max() <= np.pi / 2 + 1e-9:
        raise UvbrdfError(f"{path}: every theta_h_deg is within [0, {np.pi / 2:.4f}] (max "
                          f"{th.max():.4g}): these look like radians; convert the column to "
                          "degrees (numpy.degrees)")
    theta_d = None
    if a.shape[1] == 5:
        td = a[:, 4]
        if np.ptp(td) > 1e-9:
            raise UvbrdfError(
                f"{path}: theta_d_deg varies ({td.min():.4g} to {td.max():.4g}); univariate "
                "samples have one fixed flash/lens offset: split the file by offset")
        if not 0 <= td[0] < 90:
            raise UvbrdfError(f"{path}: theta_d_deg must be in [0, 90) degrees, got {td[0]:.4g}")
        theta_d = float(np.radians(td[0]))
    return np.radians(a[:, 0]), a[:, 1:4], theta_d


def _table(fit: UnivariateFit) -> str:
    lines = [f"{'parameter':<12}{'r':>14}{'g':>14}{'b':>14}"]
    for k, v in fit.params.items():
        lines.append(f"{k:<12}" + "".join(f"{x:>14.6g}" for x in v))
    lines.append(f"{'residual':<12}" + "".join(f"{x:>14.3g}" for x in fit.residual))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from uvbrdf.common.outputs import OutputTransaction

    with OutputTransaction(force=getattr(args, "force", False)) as tx:
        tmp = None if args.json is None else tx.file(args.json, what="--json", ours=_is_fit)
        return _identify(args, tmp)


def _is_fit(path: Path) -> bool:
    """Whether ``path`` is a fit written by ``uvbrdf identify --json`` (replaced silently)."""
    try:
        d = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(d, dict) and {"model", "params", "identifiable"} <= set(d)


def resolve_theta_d(theta_d_deg: float | None, td_file: float | None, samples: str) -> float:
    """The samples' theta_d in radians: ``--theta-d`` (degrees), else the file's column, else 0;
    the two must agree when both are given."""
    if theta_d_deg is None:
        return td_file if td_file is not None else 0.0
    if not 0 <= theta_d_deg < 90:
        raise UvbrdfError(f"--theta-d must be in [0, 90) degrees, got {theta_d_deg:g}")
    td = float(np.radians(theta_d_deg))
    if td_file is not None and abs(td - td_file) > 1e-9:
        raise UvbrdfError(
            f"--theta-d {theta_d_deg} disagrees with the theta_d_deg column of "
            f"{samples} ({np.degrees(td_file):.4g}); give one of them")
    return td


def _identify(args: argparse.Namespace, json_tmp: Path | None) -> int:
    theta_h, values, td_file = read_samples(Path(args.samples))
    td = resolve_theta_d(args.theta_d, td_file, args.samples)
    fit = fit_univariate(args.model, theta_h, values, td, fresnel=args.fresnel,
                         noise=args.noise)
    print(f"model {args.model}"
          + (f" (fresnel {args.fresnel})" if args.model == "cook-torrance" else "")
          + f", {len(theta_h)} samples, theta_d = {np.degrees(td):.3g} deg")
    print(_table(fit))
    print(("identified: " if fit.identifiable else "NOT IDENTIFIABLE: ") + fit.message)
    if json_tmp is not None:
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
        json_tmp.write_text(json.dumps(out, indent=2))
    return 0 if fit.identifiable else 1
