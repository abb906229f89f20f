r"""Read and write MERL ``.binary`` BRDF files, and evaluate them the way MERL's reader does.

The MERL database (Matusik, Pfister, Brand, McMillan, "A data-driven reflectance model",
ACM TOG 22(3), 2003) stores each isotropic material as one little-endian file:

* a header of three ``int32``: ``(90, 90, 180)`` = (n_theta_h, n_theta_d, n_phi_d);
* ``3 x 1,458,000`` ``float64``, **channel-major** (all red, then all green, then all blue), each
  channel flat with ``phi_d`` fastest: index ``i_phid + 180 * i_thetad + 16200 * i_thetah``
  (the layout of :data:`uvbrdf.brdf.grid.MERL_GRID`);
* 34,992,012 bytes in all.

A stored value times the channel scale (red 1/1500, green 1.15/1500, blue 1.66/1500,
:data:`MERL_SCALE`) is the BRDF in 1/sr. Negative values mark unmeasured cells.

:func:`read_merl` returns a :class:`~uvbrdf.brdf.tabulated.TabulatedBRDF` already in BRDF units;
:func:`write_merl` writes one back (atomically); :func:`merl_lookup` reproduces the evaluation of
MERL's reference reader ``BRDFRead.cpp`` (``lookup_brdf_val``) bit for bit in its index rules.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import MERL_GRID
from uvbrdf.brdf.tabulated import TabulatedBRDF
from uvbrdf.errors import UvbrdfError

__all__ = [
    "MERL_HEADER",
    "MERL_N",
    "MERL_FILE_SIZE",
    "MERL_SCALE",
    "validate_merl_file",
    "read_merl",
    "write_merl",
    "merl_half_diff",
    "merl_index",
    "merl_lookup",
]

#: The header of every MERL file: (n_theta_h, n_theta_d, n_phi_d).
MERL_HEADER: tuple[int, int, int] = (90, 90, 180)
#: Samples per channel, 90 * 90 * 180.
MERL_N: int = 1_458_000
#: Exact size of a MERL ``.binary`` file in bytes: 12 + 3 * 8 * MERL_N.
MERL_FILE_SIZE: int = 12 + 3 * 8 * MERL_N
#: Stored value x MERL_SCALE = BRDF (1/sr), per channel (r, g, b), from MERL's BRDFRead.cpp.
MERL_SCALE: NDArray[np.float64] = np.array([1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0])
MERL_SCALE.setflags(write=False)

_HEADER_DTYPE = np.dtype("<i4")
_VALUE_DTYPE = np.dtype("<f8")


def _check_path(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if not p.exists():
        raise UvbrdfError(f"{p}: MERL file not found; check the path or fetch the material first")
    if not p.is_file():
        raise UvbrdfError(f"{p}: not a file (a MERL material is one .binary file)")
    return p


def validate_merl_file(path: str | os.PathLike[str]) -> Path:
    """Cheaply check that ``path`` looks like a MERL ``.binary`` file (size and header only).

    Meant for directory scans: it reads 12 bytes, not 35 MB. :func:`read_merl` additionally
    checks the values.

    Parameters
    ----------
    path : path-like
        The file to check.

    Returns
    -------
    Path
        The path, for chaining.

    Raises
    ------
    UvbrdfError
        If the file is missing, is not a file, has the wrong size (e.g. a truncated download) or
        a header other than (90, 90, 180). The message names the file.

    Examples
    --------
    >>> import tempfile, os
    >>> d = tempfile.mkdtemp()
    >>> p = os.path.join(d, "short.binary")
    >>> _ = open(p, "wb").write(b"\\x00" * 100)
    >>> try:
    ...     validate_merl_file(p)
    ... except UvbrdfError as e:
    ...     print(str(e).split(": ", 1)[1][:62])
    wrong size: expected 34,992,012 bytes, found 100 bytes (trunca
    """
    p = _check_path(path)
    size = p.stat().st_size
    if size != MERL_FILE_SIZE:
        hint = "truncated or interrupted download?" if size < MERL_FILE_SIZE else "not MERL data?"
        raise UvbrdfError(
            f"{p}: wrong size: expected {MERL_FILE_SIZE:,} bytes, found {size:,} bytes ({hint}); "
            "re-download the material"
        )
    with open(p, "rb") as fh:
        header = np.frombuffer(fh.read(12), dtype=_HEADER_DTYPE)
    if tuple(int(x) for x in header) != MERL_HEADER:
        raise UvbrdfError(
            f"{p}: wrong header: expected dims {MERL_HEADER}, found {tuple(int(x) for x in header)}"
            "; this is not a MERL isotropic .binary file"
        )
    return p


def read_merl(
    path: str | os.PathLike[str],
    dtype: type | np.dtype = np.float64,
    name: str | None = None,
) -> TabulatedBRDF:
    """Read a MERL ``.binary`` file into a :class:`~uvbrdf.brdf.tabulated.TabulatedBRDF`.

    Implements the file layout of Matusik et al. (2003) / MERL's ``BRDFRead.cpp`` ``read_brdf``
    and the colour scales of its ``lookup_brdf_val``.

    Parameters
    ----------
    path : path-like
        The ``.binary`` file.
    dtype : float64 (default) or float32
        dtype of the returned values. float64 keeps the file's precision (exact round trip
        through :func:`write_merl`); float32 halves the memory (17.5 MB per material).
    name : str, optional
        Material name; defaults to the file name without its suffix.

    Returns
    -------
    TabulatedBRDF
        On :data:`~uvbrdf.brdf.grid.MERL_GRID`, ``values`` of shape (1458000, 3) in BRDF units
        (stored
        value x :data:`MERL_SCALE`). Unmeasured cells stay negative (see ``.measured``).

    Raises
    ------
    UvbrdfError
        Missing file, not a file, wrong size, wrong header, NaN/inf values or no measured cell
        (naming the file).

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "grey.binary")
    >>> write_merl(p, np.full((MERL_N, 3), 0.1))
    >>> b = read_merl(p)
    >>> b.name, b.values.shape, bool(np.allclose(b.values, 0.1, rtol=1e-15))
    ('grey', (1458000, 3), True)
    """
    p = validate_merl_file(path)
    dtype = np.dtype(dtype)
    if dtype not in (np.dtype(np.float32), np.dtype(np.float64)):
        raise UvbrdfError(f"read_merl: dtype must be float32 or float64, got {dtype}")
    raw = np.fromfile(p, dtype=_VALUE_DTYPE, count=3 * MERL_N, offset=12)
    if raw.size != 3 * MERL_N:  # the file changed under us
        raise UvbrdfError(f"{p}: could only read {raw.size:,} of {3 * MERL_N:,} values")
    bad = ~np.isfinite(raw)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise UvbrdfError(
            f"{p}: {int(bad.sum()):,} NaN/inf values (first in channel {'RGB'[first // MERL_N]} at "
            f"index {first % MERL_N}); the file is corrupt, re-download it"
        )
    chans = raw.reshape(3, MERL_N)
    if not np.any(np.all(chans >= 0, axis=0)):
        raise UvbrdfError(
            f"{p}: 0 % of the cells are measured (every value is negative, MERL's mark for "
            "unmeasured): the file is corrupt or holds no measurement; re-download the material"
        )
    values = np.empty((MERL_N, 3), dtype=dtype)
    for c in range(3):
        values[:, c] = chans[c] * MERL_SCALE[c]
    return TabulatedBRDF(MERL_GRID, values, name=p.stem if name is None else name)


def write_merl(path: str | os.PathLike[str], brdf: TabulatedBRDF | ArrayLike) -> None:
    """Write a BRDF on the MERL grid as a MERL ``.binary`` file (atomically).

    The inverse of :func:`read_merl`: values are divided by :data:`MERL_SCALE` and written as
    little-endian float64, channel-major, after the (90, 90, 180) header. The data goes to a
    temporary file in the same folder that is renamed onto ``path`` only when complete.

    Parameters
    ----------
    path : path-like
        Output file (its folder must exist).
    brdf : TabulatedBRDF or array_like (1458000, 3)
        Values in BRDF units; negative values (unmeasured) are kept negative.

    Raises
    ------
    UvbrdfError
        If the BRDF is on another grid (resample it first with ``brdf.resample(MERL_GRID)``), the
        array has the wrong shape, holds NaN/inf, or the folder does not exist.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "m.binary")
    >>> write_merl(p, np.zeros((MERL_N, 3)))
    >>> os.path.getsize(p)
    34992012
    """
    p = Path(path)
    if isinstance(brdf, TabulatedBRDF):
        if brdf.grid != MERL_GRID:
            raise UvbrdfError(
                f"write_merl({p.name}): the BRDF is on grid {brdf.grid.shape}, MERL files need "
                f"{MERL_GRID.shape}; convert it first with brdf.resample(MERL_GRID)"
            )
        values = brdf.values
    else:
        values = np.asarray(brdf)
        if values.shape != (MERL_N, 3):
            raise UvbrdfError(
                f"write_merl({p.name}): values must have shape ({MERL_N}, 3), got {values.shape}"
            )
    if not np.isfinite(values).all():
        raise UvbrdfError(f"write_merl({p.name}): values contain NaN/inf; refusing to write")
    if not p.parent.is_dir():
        raise UvbrdfError(f"write_merl: folder {p.parent} does not exist; create it first")
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(np.asarray(MERL_HEADER, dtype=_HEADER_DTYPE).tobytes())
            for c in range(3):
                chan = np.asarray(values[:, c], dtype=np.float64) / MERL_SCALE[c]
                fh.write(chan.astype(_VALUE_DTYPE, copy=False).tobytes())
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


# -- MERL's reference reader (BRDFRead.cpp) ----------------------------------------------------


def merl_half_diff(
    theta_in: ArrayLike, phi_in: ArrayLike, theta_out: ArrayLike, phi_out: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    r"""MERL's ``std_coords_to_half_diff_coords``: spherical light/view angles to half/diff angles.

    Same conversion as :func:`uvbrdf.brdf.coords.dirs_to_half_diff` (Rusinkiewicz 1998) but with the
    reference reader's arithmetic: :math:`\theta_h = \arccos h_z`, :math:`\theta_d = \arccos d_z`,
    :math:`\phi = \operatorname{atan2}` (so :math:`\phi_d \in (-\pi, \pi]`).

    Parameters
    ----------
    theta_in, phi_in, theta_out, phi_out : array_like
        Polar angle and azimuth (radians) of the light and of the view direction.

    Returns
    -------
    theta_h, phi_h, theta_d, phi_d : ndarray

    Examples
    --------
    >>> th, ph, td, pd = merl_half_diff(0.5, 0.0, 0.5, np.pi)   # mirror pair about the normal
    >>> round(float(th), 12), round(float(td), 12)
    (0.0, 0.5)
    """
    ti, pi_, to, po = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (theta_in, phi_in, theta_out, phi_out))
    )

    def vec(t: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
        v = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1)
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    wi, wo = vec(ti, pi_), vec(to, po)
    h = (wi + wo) / 2.0
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    theta_h = np.arccos(np.clip(h[..., 2], -1.0, 1.0))
    phi_h = np.arctan2(h[..., 1], h[..., 0])
    # rotate_vector(in, normal, -phi_h) then rotate_vector(temp, binormal, -theta_h) (Rodrigues)
    c, s = np.cos(-phi_h), np.sin(-phi_h)
    tx = wi[..., 0] * c - wi[..., 1] * s
    ty = wi[..., 0] * s + wi[..., 1] * c
    tz = wi[..., 2]
    c, s = np.cos(-theta_h), np.sin(-theta_h)
    dx = tx * c + tz * s
    dy = ty
    dz = tz * c - tx * s
    theta_d = np.arccos(np.clip(dz, -1.0, 1.0))
    phi_d = np.arctan2(dy, dx)
    return theta_h, phi_h, theta_d, phi_d


def merl_index(theta_h: ArrayLike, theta_d: ArrayLike, phi_d: ArrayLike) -> NDArray[np.int64]:
    r"""Flat MERL cell index with the reference reader's rules (``theta_half_index`` etc.).

    * :math:`i_{\theta_h} = \lfloor\sqrt{(\theta_h/(\pi/2)\cdot 90)\cdot 90}\rfloor`, 0 for
      :math:`\theta_h \le 0`, at most 89;
    * :math:`i_{\theta_d} = \lfloor\theta_d/(\pi/2)\cdot 90\rfloor` clamped to [0, 89];
    * :math:`\phi_d < 0` gains :math:`\pi`, then :math:`i_{\phi_d} = \lfloor\phi_d/\pi\cdot
      360/2\rfloor` clamped to [0, 179] (so :math:`\phi_d = \pi` is bin 179, not 0);
    * index ``i_phid + 180 * i_thetad + 16200 * i_thetah``.

    The operations are done in the reader's order so that bin edges round the same way.
    (:meth:`uvbrdf.brdf.grid.Grid.nearest_index` is the same rule on any grid, but wraps
    :math:`\phi_d = \pi` to 0.)

    Examples
    --------
    >>> int(merl_index(0.0, 0.0, 0.0)), int(merl_index(np.pi / 2, np.pi / 2, np.pi))
    (0, 1457999)
    >>> int(merl_index(0.0, 0.0, -0.5 * np.pi / 180))   # folded to 179.5 degrees
    179
    """
    th, td, pd = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (theta_h, theta_d, phi_d))
    )
    n_h, n_d, n_p2 = MERL_HEADER[0], MERL_HEADER[1], MERL_HEADER[2]
    n_p = 2 * n_p2  # BRDF_SAMPLING_RES_PHI_D = 360 in the reader
    with np.errstate(invalid="ignore"):
        tmp = np.sqrt(np.maximum(th / (np.pi / 2.0) * n_h, 0.0) * n_h)
    i_h = np.where(th <= 0.0, 0, np.clip(np.trunc(tmp), 0, n_h - 1)).astype(np.int64)
    i_d = np.clip(np.trunc(td / (np.pi * 0.5) * n_d), 0, n_d - 1).astype(np.int64)
    pd = np.where(pd < 0.0, pd + np.pi, pd)
    i_p = np.clip(np.trunc(pd / np.pi * n_p / 2), 0, n_p2 - 1).astype(np.int64)
    return i_p + n_p2 * i_d + n_p2 * n_d * i_h


def merl_lookup(
    brdf: TabulatedBRDF | ArrayLike,
    theta_in: ArrayLike,
    phi_in: ArrayLike,
    theta_out: ArrayLike,
    phi_out: ArrayLike,
) -> NDArray[np.float64]:
    """Evaluate a MERL table exactly as MERL's ``BRDFRead.cpp`` ``lookup_brdf_val`` does.

    Half/difference conversion (:func:`merl_half_diff`), nearest cell with ``floor``
    (:func:`merl_index`), no interpolation, no horizon test. Unmeasured cells come back
    negative, as in the reference reader (which only prints "Below horizon.").

    Parameters
    ----------
    brdf : TabulatedBRDF on MERL_GRID, or array_like (1458000, 3)
        Values in BRDF units (i.e. already scaled, as returned by :func:`read_merl`).
    theta_in, phi_in, theta_out, phi_out : array_like
        Spherical angles (radians) of light and view; broadcast together.

    Returns
    -------
    ndarray, shape (..., 3)
        RGB BRDF values.

    Examples
    --------
    >>> vals = np.zeros((MERL_N, 3)); vals[0] = (1.0, 2.0, 3.0)
    >>> merl_lookup(vals, 0.0, 0.0, 0.0, 0.0)   # normal incidence: cell 0
    array([1., 2., 3.])
    """
    if isinstance(brdf, TabulatedBRDF):
        if brdf.grid != MERL_GRID:
            raise UvbrdfError(
                f"merl_lookup: BRDF {brdf.name!r} is on grid {brdf.grid.shape}, not MERL's "
                f"{MERL_GRID.shape}; use brdf.eval_angles or brdf.resample(MERL_GRID)"
            )
        values = brdf.values
    else:
        values = np.asarray(brdf)
        if values.shape != (MERL_N, 3):
            raise UvbrdfError(f"merl_lookup: values must be ({MERL_N}, 3), got {values.shape}")
    theta_h, _, theta_d, phi_d = merl_half_diff(theta_in, phi_in, theta_out, phi_out)
    return np.asarray(values[merl_index(theta_h, theta_d, phi_d)], dtype=np.float64)
