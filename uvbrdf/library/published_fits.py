"""Ngan et al.'s published Cook-Torrance fits of the MERL materials, read from a data folder.

Ngan, Durand and Matusik, "Experimental analysis of BRDF models", EGSR 2005, fitted
$f_r = \\rho_d/\\pi + \\rho_s F_S(F_0) D G / (4\\cos\\theta_i\\cos\\theta_o)$ (Beckmann $D$) to
each MERL material; Hui et al. (ICCV 2017, Sec. 3.2) use these parameters as Fig. 3's
Cook-Torrance baseline. The table is not part of the project: it is looked up as
``ngan2005_cook_torrance.csv`` in ``$UVBRDF_DATA_DIR`` or its ``merl_fits/`` (the folder the
``merl-nbrdf`` manifest searches), and only the rows flagged ``ok`` are read (the others are
placeholder copies in the source).
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from uvbrdf.errors import UvbrdfError
from uvbrdf.library.data import data_dir

FILE = "ngan2005_cook_torrance.csv"
COLUMNS = ("material", "rho_d_r", "rho_d_g", "rho_d_b", "rho_s_r", "rho_s_g", "rho_s_b", "F0",
           "m", "flag")


@dataclass(frozen=True)
class PublishedFits:
    """Per-material published Cook-Torrance parameters (rows flagged ``ok`` only).

    Attributes
    ----------
    names : tuple of str
    rho_d, rho_s : ndarray, (M, 3)
    F0, m : ndarray, (M,)
    source : Path
    """

    names: tuple[str, ...]
    rho_d: NDArray[np.float64]
    rho_s: NDArray[np.float64]
    F0: NDArray[np.float64]
    m: NDArray[np.float64]
    source: Path


def find_published_fits(folder: str | os.PathLike[str] | None = None) -> Path | None:
    """The path of the published fits' CSV in ``folder`` (default ``$UVBRDF_DATA_DIR``) or its
    ``merl_fits/``, or None.

    >>> find_published_fits("/nonexistent") is None
    True
    """
    root = Path(folder) if folder is not None else data_dir()
    if root is None:
        return None
    for cand in (root / FILE, root / "merl_fits" / FILE):
        if cand.is_file():
            return cand
    return None


def read_published_fits(path: str | os.PathLike[str]) -> PublishedFits:
    """Read Ngan et al.'s Cook-Torrance table (only the rows flagged ``ok``).

    Raises
    ------
    UvbrdfError
        A missing column or a value that is not a number (file and row named).

    Examples
    --------
    >>> import tempfile
    >>> p = Path(tempfile.mkdtemp()) / FILE
    >>> _ = p.write_text("material,rho_d_r,rho_d_g,rho_d_b,rho_s_r,rho_s_g,rho_s_b,F0,m,flag\\n"
    ...                  "nickel,0.1,0.1,0.1,0.5,0.5,0.5,0.9,0.05,ok\\n"
    ...                  "gold,0,0,0,0,0,0,0,0,copy\\n")
    >>> fits = read_published_fits(p)
    >>> fits.names, fits.rho_s.shape, float(fits.m[0])
    (('nickel',), (1, 3), 0.05)
    """
    path = Path(path)
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise UvbrdfError(f"{path}: not Ngan et al.'s Cook-Torrance table (no column(s) "
                              f"{', '.join(missing)})")
        rows = [r for r in reader if r["flag"] == "ok"]
    try:
        vals = np.array([[float(r[c]) for c in COLUMNS[1:-1]] for r in rows], np.float64)
    except ValueError as exc:
        raise UvbrdfError(f"{path}: a parameter is not a number ({exc}); fix or re-fetch the "
                          "file") from None
    vals = vals.reshape(len(rows), len(COLUMNS) - 2)
    return PublishedFits(tuple(r["material"] for r in rows), vals[:, 0:3], vals[:, 3:6],
                         vals[:, 6], vals[:, 7], path)
