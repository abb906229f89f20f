r"""Neural-BRDF networks of the 100 MERL materials (Sztrajman et al. 2021), evaluated with numpy.

A. Sztrajman, G. Rainer, T. Ritschel, T. Weyrich, "Neural BRDF Representation and Importance
Sampling", Computer Graphics Forum 40(6), 2021 (code and weights: github.com/asztr/Neural-BRDF,
MIT; the networks are derived from the MERL data, CC-BY-SA-4.0). Each material is a 675-weight
MLP fitted to the real MERL file; with no MERL ``.binary`` at hand they are the closest thing to
measured data (``merl_nbrdf.zip``, 461 KB).

The network, per material: input
:math:`x = (h_x, h_y, h_z, d_x, d_y, d_z)` with :math:`\mathbf h = (\sin\theta_h, 0,
\cos\theta_h)` (half vector at :math:`\phi_h = 0`) and :math:`\mathbf d = (\sin\theta_d\cos\phi_d,
\sin\theta_d\sin\phi_d, \cos\theta_d)`;

.. math::
    y_1 = \mathrm{ReLU}(x W_1 + b_1)\ (21),\quad y_2 = \mathrm{ReLU}(y_1 W_2 + b_2)\ (21),\quad
    z = y_2 W_3 + b_3\ (3),\qquad f_r = e^{z} - 1 ,

already on MERL's scaled RGB scale (1/sr). The network was trained on :math:`\phi_d \in
[0, 2\pi)`, so it is not exactly symmetric under :math:`\phi_d \to \phi_d + \pi`; we evaluate it
as given (grids use :math:`\phi_d \in [0, \pi)`).

:func:`read_nbrdf_zip` reads the Keras ``.h5`` weight files straight from the zip;
:class:`NBRDFNetwork` evaluates one material, :class:`NBRDFStack` (:func:`stack_networks`) all
of them at once with batched matrix products in float32.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import re
import zipfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.coords import dirs_to_half_diff
from uvbrdf.brdf.grid import Grid, as_grid
from uvbrdf.brdf.tabulated import TabulatedBRDF
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError

__all__ = [
    "NBRDFNetwork",
    "NBRDFStack",
    "nbrdf_inputs",
    "read_nbrdf_h5",
    "read_nbrdf_zip",
    "stack_networks",
]

#: Points per chunk (temporaries ~ chunk x 21 float32 = 11 MB each at 2^17).
_CHUNK = 1 << 17


def nbrdf_inputs(
    theta_h: ArrayLike, theta_d: ArrayLike, phi_d: ArrayLike, dtype: type | np.dtype = np.float32
) -> NDArray[np.floating]:
    r"""The 6-D network input :math:`(\mathbf h, \mathbf d)` of Sztrajman et al. (2021).

    :math:`\mathbf h = (\sin\theta_h, 0, \cos\theta_h)`, :math:`\mathbf d = (\sin\theta_d
    \cos\phi_d, \sin\theta_d\sin\phi_d, \cos\theta_d)`. Trigonometry in float64, result cast
    to ``dtype``.

    Returns
    -------
    ndarray, shape (..., 6)

    Examples
    --------
    >>> nbrdf_inputs(0.0, 0.0, 0.0)
    array([0., 0., 1., 0., 0., 1.], dtype=float32)
    """
    th, td, pd = np.broadcast_arrays(
        *(np.asarray(a, dtype=np.float64) for a in (theta_h, theta_d, phi_d))
    )
    std = np.sin(td)
    x = np.stack(
        [np.sin(th), np.zeros_like(th), np.cos(th), std * np.cos(pd), std * np.sin(pd),
         np.cos(td)],
        axis=-1,
    )
    return x.astype(dtype, copy=False)


@functools.lru_cache(maxsize=1)
def _openblas_thread_api() -> tuple[Callable[[], int], Callable[[int], None]] | None:
    """(get, set) of the thread count of the OpenBLAS that numpy uses, or None if not found."""
    import ctypes

    here = Path(np.__file__).resolve().parent
    candidates = [*here.parent.glob("numpy.libs/*openblas*"), *here.glob(".dylibs/*openblas*")]
    names = [("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
             ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
             ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
             ("openblas_get_num_threads", "openblas_set_num_threads")]
    for c in candidates:
        try:
            lib = ctypes.CDLL(str(c))
        except OSError:
            continue
        for g, s_ in names:
            if hasattr(lib, g) and hasattr(lib, s_):
                get, set_ = getattr(lib, g), getattr(lib, s_)
                get.restype = ctypes.c_int
                set_.argtypes = [ctypes.c_int]
                return get, set_
    return None


@contextlib.contextmanager
def _single_threaded_blas() -> Iterator[None]:
    """Run the block with numpy's OpenBLAS on one thread, then restore its thread count.

    The networks' products are skinny ((n, 21) @ (21, 21)); OpenBLAS's threading costs more
    than it gains on them (docs/reconstruction_notes.md, "Elsewhere in the package"). Best
    effort: a no-op when numpy's BLAS is not a findable OpenBLAS.
    """
    api = _openblas_thread_api()
    if api is None:
        yield
        return
    get, set_ = api
    before = int(get())
    set_(1)
    try:
        yield
    finally:
        set_(before)


def _forward(
    x: NDArray[np.float32], weights: Sequence[NDArray[np.float32]], out: NDArray[np.float32]
) -> None:
    """One network on one chunk: out (n, 3) = max(0, expm1(relu(relu(x W1 + b1) W2 + b2) W3 + b3)).

    Materials are evaluated one at a time on big chunks rather than as one batched (M, n, 21)
    product: the per-call matrices are then large enough for BLAS, and the temporaries stay
    at chunk x 21 floats.
    """
    w1, b1, w2, b2, w3, b3 = weights
    y = x @ w1
    y += b1
    np.maximum(y, 0, out=y)
    y = y @ w2
    y += b2
    np.maximum(y, 0, out=y)
    z = y @ w3
    z += b3
    np.expm1(z, out=z)
    np.maximum(z, 0, out=out)


def _check_weights(
    weights: Sequence[ArrayLike], what: str
) -> tuple[NDArray[np.float32], ...]:
    if len(weights) != 6:
        raise UvbrdfError(f"{what}: expected 6 arrays (W1, b1, W2, b2, W3, b3), got {len(weights)}")
    w = tuple(np.asarray(a, dtype=np.float32) for a in weights)
    w1, b1, w2, b2, w3, b3 = w
    ok = (
        w1.ndim == 2 and w1.shape[0] == 6 and b1.shape == (w1.shape[1],)
        and w2.ndim == 2 and w2.shape[0] == w1.shape[1] and b2.shape == (w2.shape[1],)
        and w3.ndim == 2 and w3.shape == (w2.shape[1], 3) and b3.shape == (3,)
    )
    if not ok:
        raise UvbrdfError(
            f"{what}: unexpected weight shapes {[a.shape for a in w]}; expected "
            "(6, H1), (H1,), (H1, H2), (H2,), (H2, 3), (3,) (Neural-BRDF: H1 = H2 = 21)"
        )
    if not all(np.isfinite(a).all() for a in w):
        raise UvbrdfError(f"{what}: weights contain NaN/inf; the file is corrupt")
    return w


@dataclass(eq=False)
class NBRDFNetwork:
    """One material's Neural-BRDF network.

    Parameters
    ----------
    name : str
        Material name.
    weights : tuple of 6 float32 arrays
        ``(W1, b1, W2, b2, W3, b3)`` with shapes (6, 21), (21,), (21, 21), (21,), (21, 3), (3,);
        kernels are indexed in -> out (``x @ W``), as Keras stores them.

    Examples
    --------
    >>> z = [np.zeros((6, 2)), np.zeros(2), np.zeros((2, 2)), np.zeros(2), np.zeros((2, 3)),
    ...      np.log1p([0.5, 0.25, 0.125])]
    >>> net = NBRDFNetwork("const", tuple(z))       # constant output exp(b3) - 1
    >>> np.round(net.eval_angles(0.1, 0.2, 0.3), 6)
    array([0.5  , 0.25 , 0.125], dtype=float32)
    """

    name: str
    weights: tuple[NDArray[np.float32], ...]

    def __post_init__(self) -> None:
        self.weights = _check_weights(self.weights, f"NBRDFNetwork {self.name!r}")

    def eval_angles(
        self, theta_h: ArrayLike, theta_d: ArrayLike, phi_d: ArrayLike, chunk: int = _CHUNK
    ) -> NDArray[np.float32]:
        r"""Network value :math:`\max(0, e^{z} - 1)` at half/difference angles (radians).

        The clip at 0: a BRDF is non-negative, but :math:`e^z - 1` goes slightly negative where
        the fit undershoots a near-black value (the training loss, on :math:`\ln(1 + f\cos
        \theta_i)`, does not forbid it); the negative part carries no information and would
        read as "unmeasured" in a :class:`~uvbrdf.brdf.tabulated.TabulatedBRDF`.

        Returns
        -------
        ndarray, shape (..., 3), float32

        Examples
        --------
        >>> z = [np.zeros((6, 2)), np.zeros(2), np.zeros((2, 2)), np.zeros(2), np.zeros((2, 3)),
        ...      np.array([-1.0, 0.0, 1.0])]
        >>> NBRDFNetwork("n", tuple(z)).eval_angles([0.0, 0.5], 0.0, 0.0)[:, 0]  # clipped
        array([0., 0.], dtype=float32)
        """
        x = nbrdf_inputs(theta_h, theta_d, phi_d)
        shape = x.shape[:-1]
        x = x.reshape(-1, 6)
        out = np.empty((x.shape[0], 3), dtype=np.float32)
        with _single_threaded_blas():
            for s in range(0, x.shape[0], chunk):
                _forward(x[s:s + chunk], self.weights, out[s:s + chunk])
        return out.reshape(*shape, 3)

    def eval(self, wi: ArrayLike, wo: ArrayLike) -> NDArray[np.float32]:
        r"""Evaluate :math:`\rho(\omega_i, \omega_o)` for unit local-frame directions (..., 3).

        Converted with :func:`uvbrdf.brdf.coords.dirs_to_half_diff`; 0 when either direction is at
        or below the horizon.

        Examples
        --------
        >>> z = [np.zeros((6, 2)), np.zeros(2), np.zeros((2, 2)), np.zeros(2), np.zeros((2, 3)),
        ...      np.log1p([0.5, 0.5, 0.5])]
        >>> net = NBRDFNetwork("c", tuple(z))
        >>> np.round(net.eval([[0, 0, 1.0], [0, 0, 1.0]], [[0, 0.6, 0.8], [0, 0.6, -0.8]]), 6)[:, 0]
        array([0.5, 0. ], dtype=float32)
        """
        wi, wo = np.broadcast_arrays(np.asarray(wi, dtype=np.float64),
                                     np.asarray(wo, dtype=np.float64))
        theta_h, _, theta_d, phi_d = dirs_to_half_diff(wi, wo)
        out = self.eval_angles(theta_h, theta_d, phi_d)
        out[~((wi[..., 2] > 0) & (wo[..., 2] > 0))] = 0
        return out

    def tabulate(
        self, grid: Grid | str | tuple[int, int, int], progress: bool = False
    ) -> TabulatedBRDF:
        """Tabulate on a grid (float32; below-horizon nodes -1), via
        :meth:`TabulatedBRDF.from_function`.

        Examples
        --------
        >>> z = [np.zeros((6, 2)), np.zeros(2), np.zeros((2, 2)), np.zeros(2), np.zeros((2, 3)),
        ...      np.log1p([0.5, 0.5, 0.5])]
        >>> t = NBRDFNetwork("c", tuple(z)).tabulate((4, 4, 4))
        >>> t.name, t.values.dtype, round(float(t.values[0, 0]), 6)
        ('c', dtype('float32'), 0.5)
        """
        return TabulatedBRDF.from_function(
            self.eval_angles, grid, name=self.name, dtype=np.float32, progress=progress
        )


@dataclass(eq=False)
class NBRDFStack:
    """Many Neural-BRDF networks (same layer widths) stacked for evaluation all at once.

    Parameters
    ----------
    names : list of str
        Material names, in stack order.
    w1, b1, w2, b2, w3, b3 : float32 arrays
        Shapes (M, 6, H1), (M, H1), (M, H1, H2), (M, H2), (M, H2, 3), (M, 3).

    Examples
    --------
    >>> def net(v):
    ...     return NBRDFNetwork(str(v), (np.zeros((6, 2)), np.zeros(2), np.zeros((2, 2)),
    ...                                  np.zeros(2), np.zeros((2, 3)), np.log1p([v] * 3)))
    >>> st = stack_networks([net(0.5), net(2.0)])
    >>> np.round(st.eval_angles([0.1, 0.2, 0.3], 0.0, 0.0)[:, 0, 0], 6)
    array([0.5, 2. ], dtype=float32)
    """

    names: list[str]
    w1: NDArray[np.float32]
    b1: NDArray[np.float32]
    w2: NDArray[np.float32]
    b2: NDArray[np.float32]
    w3: NDArray[np.float32]
    b3: NDArray[np.float32]

    def __len__(self) -> int:
        return len(self.names)

    def _eval_x(self, x: NDArray[np.float32], out: NDArray[np.float32]) -> None:
        """x (n, 6) float32 -> out (M, n, 3), one chunk, material by material."""
        with _single_threaded_blas():
            for m in range(len(self.names)):
                _forward(x, (self.w1[m], self.b1[m], self.w2[m], self.b2[m], self.w3[m],
                             self.b3[m]), out[m])

    def eval_angles(
        self, theta_h: ArrayLike, theta_d: ArrayLike, phi_d: ArrayLike
    ) -> NDArray[np.float32]:
        """All networks at the given angles (radians): (M, ..., 3) float32, clipped at >= 0.

        Same values as :meth:`NBRDFNetwork.eval_angles` of each member (float32 matrix
        products, material by material on chunks of 2^17 points).
        """
        x = nbrdf_inputs(theta_h, theta_d, phi_d)
        shape = x.shape[:-1]
        x = x.reshape(-1, 6)
        m = len(self.names)
        out = np.empty((m, x.shape[0], 3), dtype=np.float32)
        step = _CHUNK
        for s in range(0, x.shape[0], step):
            e = min(x.shape[0], s + step)
            self._eval_x(x[s:e], out[:, s:e])
        return out.reshape(m, *shape, 3)

    def tabulate(
        self,
        grid: Grid | str | tuple[int, int, int],
        out: NDArray[np.float32] | None = None,
        progress: bool = False,
    ) -> NDArray[np.float32]:
        """Tabulate every network on a grid: (M, grid.size, 3) float32, -1 below the horizon.

        Same convention as :meth:`TabulatedBRDF.from_function` (nodes with light or view below
        the horizon, :meth:`Grid.above_horizon`, are -1). Pass ``out`` (e.g. a
        ``numpy.memmap`` of that shape) to stream a big table (100 materials on MERL_GRID is
        1.75 GB) to disk.

        Examples
        --------
        >>> def net(v):
        ...     return NBRDFNetwork(str(v), (np.zeros((6, 2)), np.zeros(2), np.zeros((2, 2)),
        ...                                  np.zeros(2), np.zeros((2, 3)), np.log1p([v] * 3)))
        >>> t = stack_networks([net(0.5), net(2.0)]).tabulate((4, 4, 4))
        >>> t.shape, float(t[1, 0, 0]), float(t.min())
        ((2, 64, 3), 2.0, -1.0)
        """
        grid = as_grid(grid)
        m = len(self.names)
        if out is None:
            out = np.empty((m, grid.size, 3), dtype=np.float32)
        elif out.shape != (m, grid.size, 3):
            raise UvbrdfError(
                f"NBRDFStack.tabulate: out must have shape {(m, grid.size, 3)}, got {out.shape}"
            )
        above = grid.above_horizon()
        th_n, td_n, pd_n = grid.theta_h_nodes(), grid.theta_d_nodes(), grid.phi_d_nodes()
        per_h = grid.n_theta_d * grid.n_phi_d
        step = _CHUNK
        bar = progress_bar(total=grid.size, desc=f"tabulate {m} NBRDF materials", show=progress,
                           unit="node")
        for s in range(0, grid.size, step):
            e = min(grid.size, s + step)
            k = np.arange(s, e)
            ih, rem = np.divmod(k, per_h)
            jd, kp = np.divmod(rem, grid.n_phi_d)
            self._eval_x(nbrdf_inputs(th_n[ih], td_n[jd], pd_n[kp]), out[:, s:e])
            out[:, s:e][:, ~above[s:e]] = -1
            if bar is not None:
                bar.update(e - s)
        if bar is not None:
            bar.close()
        return out

    def network(self, i: int | str) -> NBRDFNetwork:
        """Member ``i`` (index or name) as a single :class:`NBRDFNetwork`."""
        if isinstance(i, str):
            try:
                i = self.names.index(i)
            except ValueError:
                raise UvbrdfError(f"NBRDFStack: no material {i!r}; have {self.names}") from None
        return NBRDFNetwork(
            self.names[i],
            (self.w1[i], self.b1[i], self.w2[i], self.b2[i], self.w3[i], self.b3[i]),
        )


def stack_networks(networks: Iterable[NBRDFNetwork] | dict[str, NBRDFNetwork]) -> NBRDFStack:
    """Stack networks with equal layer widths into an :class:`NBRDFStack` (order kept).

    Examples
    --------
    >>> z = (np.zeros((6, 21)), np.zeros(21), np.zeros((21, 21)), np.zeros(21),
    ...      np.zeros((21, 3)), np.zeros(3))
    >>> st = stack_networks({"a": NBRDFNetwork("a", z), "b": NBRDFNetwork("b", z)})
    >>> st.names, st.w2.shape
    (['a', 'b'], (2, 21, 21))
    """
    nets = list(networks.values()) if isinstance(networks, dict) else list(networks)
    if not nets:
        raise UvbrdfError("stack_networks: no networks given")
    shapes = {tuple(a.shape for a in n.weights) for n in nets}
    if len(shapes) != 1:
        raise UvbrdfError(f"stack_networks: networks have different layer shapes: {shapes}")
    parts = [np.stack([n.weights[j] for n in nets]).astype(np.float32) for j in range(6)]
    return NBRDFStack([n.name for n in nets], *parts)


# -- reading the Keras .h5 files ----------------------------------------------------------------


def _natural_key(s: str) -> list[object]:
    return [(0, int(t)) if t.isdigit() else (1, t) for t in re.split(r"(\d+)", s) if t]


def _names(attr: Any) -> list[str]:
    return [n.decode() if isinstance(n, bytes) else str(n) for n in np.atleast_1d(attr)]


def read_nbrdf_h5(source: str | os.PathLike[str] | bytes, name: str, where: str = "") -> (
    NBRDFNetwork
):
    """Read one Keras 2 ``.h5`` weight file of Neural-BRDF into an :class:`NBRDFNetwork`.

    The HDF5 tree is walked for datasets named ``kernel:0`` / ``bias:0`` (Keras stores
    ``dense_1/dense_1/kernel:0``, full-model files ``model_weights/dense_1/...``; the exact
    nesting does not matter), grouped by their parent group and ordered by the ``layer_names``
    attribute when present (else natural name order, ``dense_2`` before ``dense_10``).
    Exactly three dense layers of shapes (6, H1), (H1, H2), (H2, 3) are required.

    Parameters
    ----------
    source : path or bytes
        The ``.h5`` file, or its contents.
    name : str
        Material name for the network.
    where : str
        How to name the source in error messages (e.g. ``"merl_nbrdf.zip:merl_nbrdf/x.h5"``).
    """
    import h5py

    what = where or (f"{name}.h5" if isinstance(source, bytes) else str(source))
    found: dict[str, dict[str, np.ndarray]] = {}
    order: list[str] = []
    try:
        fobj = io.BytesIO(source) if isinstance(source, bytes) else source
        with h5py.File(fobj, "r") as f:

            def visit(path: str, obj: object) -> None:
                if isinstance(obj, h5py.Dataset):
                    group, _, leaf = path.rpartition("/")
                    kind = leaf.split(":")[0]
                    if kind in ("kernel", "bias"):
                        found.setdefault(group, {})[kind] = obj[()]
                elif isinstance(obj, h5py.Group) and "layer_names" in obj.attrs and not order:
                    order.extend(_names(obj.attrs["layer_names"]))

            if "layer_names" in f.attrs:
                order.extend(_names(f.attrs["layer_names"]))
            f.visititems(visit)
    except (OSError, ValueError, KeyError) as e:
        raise UvbrdfError(f"{what}: not a readable HDF5 weight file ({e}); re-fetch it") from None

    def rank(group: str) -> tuple[int, list[object]]:
        hits = [order.index(c) for c in group.split("/") if c in order]
        return (hits[0] if hits else len(order), _natural_key(group))

    layers = sorted(found, key=rank)
    if len(layers) != 3 or any(set(found[n]) != {"kernel", "bias"} for n in layers):
        raise UvbrdfError(
            f"{what}: expected 3 dense layers with kernel and bias, found "
            f"{ {n: sorted(found[n]) for n in layers} }"
        )
    weights = []
    for n in layers:
        weights += [found[n]["kernel"], found[n]["bias"]]
    return NBRDFNetwork(name, tuple(_check_weights(weights, what)))


def read_nbrdf_zip(
    path: str | os.PathLike[str], materials: Iterable[str] | None = None
) -> dict[str, NBRDFNetwork]:
    """Read the Neural-BRDF networks from ``merl_nbrdf.zip`` (Sztrajman et al. 2021).

    Every member ``<folder>/<material>.h5`` (or ``<material>.h5`` at the top) is read with
    :func:`read_nbrdf_h5` straight from the zip (nothing is extracted); deeper members such as
    ``merl_nbrdf/npy/*.npy`` and the ``.json`` model descriptions are ignored.

    Parameters
    ----------
    path : path-like
        The zip file.
    materials : iterable of str, optional
        Only these materials (all must be present); default all.

    Returns
    -------
    dict
        Material name -> :class:`NBRDFNetwork`, sorted by name.

    Raises
    ------
    UvbrdfError
        Missing file, not a zip, no ``.h5`` members, a requested material absent, or a member
        with unexpected content (the message names the member).
    """
    p = Path(path)
    if not p.is_file():
        raise UvbrdfError(
            f"{p}: Neural-BRDF zip not found{' (it is a folder)' if p.is_dir() else ''}; "
            "fetch merl_nbrdf.zip (github.com/asztr/Neural-BRDF, data/merl_nbrdf.zip)"
        )
    try:
        zf = zipfile.ZipFile(p)
    except (zipfile.BadZipFile, OSError) as e:
        raise UvbrdfError(f"{p}: not a valid zip file ({e}); re-download it") from None
    with zf:
        members: dict[str, str] = {}
        for info in zf.infolist():
            pp = PurePosixPath(info.filename)
            if info.is_dir() or pp.suffix != ".h5" or len(pp.parts) > 2:
                continue
            if pp.stem in members:
                raise UvbrdfError(f"{p}: material {pp.stem!r} appears twice "
                                  f"({members[pp.stem]}, {info.filename})")
            members[pp.stem] = info.filename
        if not members:
            raise UvbrdfError(f"{p}: no <material>.h5 members; is this merl_nbrdf.zip?")
        names = sorted(members)
        if materials is not None:
            wanted = list(materials)
            missing = [m for m in wanted if m not in members]
            if missing:
                raise UvbrdfError(f"{p}: no network for {missing}; available: {names}")
            names = sorted(set(wanted))
        out: dict[str, NBRDFNetwork] = {}
        for n in names:
            where = f"{p.name}:{members[n]}"
            try:
                data = zf.read(members[n])
            except (zipfile.BadZipFile, OSError, EOFError) as e:
                raise UvbrdfError(f"{where}: corrupt zip member ({e}); re-download it") from None
            out[n] = read_nbrdf_h5(data, n, where)
        return out
