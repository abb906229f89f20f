r"""The result of a leave-one-out evaluation and its figure (Sec. 3.2, Fig. 3).

:class:`LooResult` holds the relative error of every method on every held-out material and trial
(with the penalties used, the configuration and the timings), summarises it per method (mean,
median, win rate, a Markdown table) and saves / loads it as JSON; :func:`figure_errors` draws the
paper's Fig. 3 from it: per-material errors of every method, each sorted, with its mean.
Results are produced by :func:`uvbrdf.sampling.loo.leave_one_out`.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.errors import UvbrdfError
from uvbrdf.sampling.loo_errors import HEADLINE

__all__ = ["LooResult", "STYLE", "figure_errors"]


@dataclass
class LooResult:
    """Errors of every method on every held-out material.

    Attributes
    ----------
    names : tuple of str
    metrics : tuple of str
    errors : dict
        method -> (M, trials, len(metrics)) relative errors (trials = 1 for deterministic
        methods and the whole-table baselines).
    alphas : dict
        sampled method -> (M,) the dimensionless penalty used for each held-out material.
    config : dict
    timings : dict
        Seconds per stage.
    """

    names: tuple[str, ...]
    metrics: tuple[str, ...]
    errors: dict[str, NDArray[np.float64]]
    alphas: dict[str, NDArray[np.float64]] = field(default_factory=dict)
    config: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def methods(self) -> list[str]:
        return list(self.errors)

    def per_material(self, method: str, metric: str = HEADLINE) -> NDArray[np.float64]:
        """(M,) error of each held-out material, averaged over trials (as the paper does)."""
        if method not in self.errors:
            raise UvbrdfError(f"no method {method!r} in this result; have {self.methods}")
        if metric not in self.metrics:
            raise UvbrdfError(f"no metric {metric!r} in this result; have {self.metrics}")
        return self.errors[method][:, :, self.metrics.index(metric)].mean(axis=1)

    def summary(self) -> list[dict[str, Any]]:
        """One row per method: mean and median (over materials) of every metric."""
        out = []
        for m in self.methods:
            row: dict[str, Any] = {"method": m}
            for met in self.metrics:
                e = self.per_material(m, met)
                row[f"{met}_mean"] = float(e.mean())
                row[f"{met}_median"] = float(np.median(e))
            out.append(row)
        return out

    def markdown(self, digits: int = 3) -> str:
        """The summary as a Markdown table (median / mean per metric)."""
        head = "| method | " + " | ".join(f"{m} median | {m} mean" for m in self.metrics) + " |"
        sep = "|---" * (1 + 2 * len(self.metrics)) + "|"
        lines = [head, sep]
        for row in self.summary():
            cells = [f"{row[f'{m}_median']:.{digits}f} | {row[f'{m}_mean']:.{digits}f}"
                     for m in self.metrics]
            lines.append(f"| {row['method']} | " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def win_rate(self, a: str, b: str, metric: str = HEADLINE) -> float:
        """Fraction of materials on which method ``a`` has a lower error than ``b``."""
        return float(np.mean(self.per_material(a, metric) < self.per_material(b, metric)))

    def to_dict(self) -> dict[str, Any]:
        return {
            "names": list(self.names), "metrics": list(self.metrics),
            "errors": {k: v.tolist() for k, v in self.errors.items()},
            "alphas": {k: v.tolist() for k, v in self.alphas.items()},
            "config": self.config, "timings": self.timings, "summary": self.summary(),
        }

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the result as JSON (atomically: a temporary name, then rename)."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=p.name, suffix=".partial")
        with os.fdopen(fd, "w") as fh:
            json.dump(self.to_dict(), fh, indent=1)
        os.replace(tmp, p)
        return p

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> LooResult:
        """Read a result written by :meth:`save`."""
        try:
            d = json.loads(Path(path).read_text())
            return cls(tuple(d["names"]), tuple(d["metrics"]),
                       {k: np.asarray(v, dtype=np.float64) for k, v in d["errors"].items()},
                       {k: np.asarray(v, dtype=np.float64) for k, v in d["alphas"].items()},
                       d.get("config", {}), d.get("timings", {}))
        except (OSError, ValueError, KeyError) as e:
            raise UvbrdfError(f"{path}: not a leave-one-out result ({e}); re-run `uvbrdf loo`"
                              ) from None


#: Colours and line styles of the methods in :func:`figure_errors`.
STYLE: dict[str, tuple[str, str]] = {
    "univariate": ("C3", "-"), "univariate-stratified": ("C1", "-"),
    "bivariate": ("C0", "-"), "isotropic": ("C2", "-"), "isotropic-grid": ("C2", "--"),
    "optimal": ("C4", "-"), "dictionary-floor": ("k", ":"), "cook-torrance": ("C5", "-."),
    "bivariate-model": ("C7", "-."),
}


def figure_errors(result: LooResult, metric: str = HEADLINE, *, methods: list[str] | None = None,
                  ax: Any = None, path: str | os.PathLike[str] | None = None,
                  log: bool = True, dpi: int = 80) -> Any:
    """Fig. 3 of the paper: per-material errors of every method, each sorted, with its mean.

    Parameters
    ----------
    result : LooResult
    metric : str
    methods : list of str, optional (default: all in the result)
    ax : matplotlib Axes, optional
    path : where to save the figure (PNG/PDF by suffix, written atomically), optional
    log : log-scaled error axis

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    methods = result.methods if methods is None else methods
    if ax is None:
        fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=dpi)
    else:
        fig = ax.figure
    x = np.arange(1, len(result.names) + 1)
    for m in methods:
        e = np.sort(result.per_material(m, metric))
        col, ls = STYLE.get(m, ("C9", "-"))
        ax.plot(x, e, color=col, ls=ls, lw=1.4, label=f"{m} (mean {e.mean():.2f})")
        ax.axhline(e.mean(), color=col, ls=ls, lw=0.6, alpha=0.5)
    ax.set_xlabel("materials, sorted by error (per method)")
    ax.set_ylabel(f"relative BRDF error ({metric})")
    if log:
        ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, loc="upper left")
    cfg = result.config
    ax.set_title(f"leave-one-out, {cfg.get('n_materials', '?')} materials, "
                 f"{cfg.get('n_samples', '?')} samples, {cfg.get('fit_space', '?')} fit",
                 fontsize=9)
    if path is not None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.stem + ".partial" + p.suffix)
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight")
        os.replace(tmp, p)
    return fig
