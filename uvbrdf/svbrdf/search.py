r"""The numerical workhorses of Sec. 4: the sampled slices of the exemplars, the per-pixel
abundance fits (Eq. 7, on :func:`uvbrdf.common.nnls.nnls_l1_gram`) and the coarse-to-fine local
normal search of Eq. (6).

Image formation (Hui et al. 2017, Sec. 4): photo ``q`` sees pixel ``p`` (channel ``c``) as

.. math::
    I_{pqc} = \frac{E_{qc}\,a_q(p)}{r_{pq}^2}\,(\mathbf n_p\cdot\mathbf l_{pq})\,
              \sum_k \hat D_{kc}(\theta_h, \theta_d, \phi_d)\, c_{pkc},
    \qquad \mathbf c_{p} \ge 0,

i.e. :math:`\mathbf I_p = \hat B(\mathbf n_p, \mathbf l_p, \mathbf v_p)\,\mathbf c_p` (Eq. 5) with
one normal per pixel and abundances per channel.

**The angles a capture actually samples.**  :math:`\theta_d` is half the angle between light and
view, so it does not depend on the normal; for a nearly collocated flash it is a degree or two.
By reciprocity an isotropic BRDF is even in :math:`\phi_d \mapsto \phi_d+\pi`, so its dependence on
:math:`\phi_d` at small :math:`\theta_d` is of second order in :math:`\theta_d`.  We therefore
precompute, once per reconstruction, each exemplar's table averaged over :math:`\phi_d` on the few
:math:`\theta_d` nodes the capture reaches (:class:`SliceBank`): a (K, n_theta_h, J, 3) array that
is evaluated bilinearly in (:math:`\sqrt{\theta_h}`, :math:`\theta_d`) exactly like the grid's own
interpolation.  Novel, non-collocated renderings use the full 3-D tables instead
(:meth:`uvbrdf.svbrdf.result.Reconstruction.render`).

**The search** (Eq. 6): a grid of (:math:`\tilde\theta, \tilde\phi`) candidates with
:math:`|\tilde\theta-\theta^{(j-1)}|\le T_\theta`, :math:`|\tilde\phi-\phi^{(j-1)}|\le T_\phi`,
coarse to fine (:data:`PAPER_SCHEDULE`: :math:`T_\theta` 5 to 0.1 degrees, :math:`T_\phi` 50 to 1
degree; :data:`DEFAULT_SCHEDULE` leaves the last level to the refinement that follows).  All
candidates of all pixels of a tile are scored at once; the per-pixel BRDF
:math:`\hat D\mathbf c_p` is collapsed into a per-pixel slice along :math:`\theta_h` first, so
scoring a candidate costs two gathers per photo and channel.  With ``refit="scale"`` every
candidate gets the exact one-dimensional NNLS refit of the abundances along
:math:`\mathbf c_p^{(j-1)}` (a per-channel scale), which lets brightness changes
caused by the tilt be absorbed without a full NNLS per candidate; ``refit="none"`` is Eq. (6)
verbatim.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.common.nnls import nnls_l1_gram, spd_solve_batch
from uvbrdf.errors import UvbrdfError

__all__ = [
    "SearchLevel",
    "DEFAULT_SCHEDULE",
    "PAPER_SCHEDULE",
    "MAX_CANDIDATE_TILT",
    "make_schedule",
    "candidate_normals",
    "normal_angles",
    "peak_normals",
    "SliceBank",
    "slice_bank",
    "score_candidates",
    "design_matrix",
    "fit_abundances",
    "channel_grams",
]

F32 = np.float32
HALF_PI = np.pi / 2


# ------------------------------------------------------------------------------------------------
# the search schedule and candidate normals
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class SearchLevel:
    """One level of the coarse-to-fine search of Eq. (6).

    ``t_theta``, ``t_phi`` are the thresholds :math:`T_\\theta, T_\\phi` (radians); the candidate
    grid has ``n_theta`` x ``n_phi`` nodes spanning :math:`\\pm T` (odd numbers keep the current
    normal a candidate).
    """

    t_theta: float
    t_phi: float
    n_theta: int = 5
    n_phi: int = 5


def make_schedule(
    t_theta_deg: Sequence[float] = (5.0, 2.5, 1.25, 0.6, 0.3, 0.15, 0.1),
    t_phi_deg: Sequence[float] = (50.0, 25.0, 12.5, 6.0, 3.0, 1.5, 1.0),
    n_theta: int = 3,
    n_phi: int = 3,
) -> tuple[SearchLevel, ...]:
    """A coarse-to-fine schedule from thresholds in degrees (the paper: 5 -> 0.1 and 50 -> 1 deg).

    Examples
    --------
    >>> s = make_schedule()
    >>> len(s), round(float(np.degrees(s[0].t_theta)), 6), round(float(np.degrees(s[-1].t_phi)), 6)
    (7, 5.0, 1.0)
    """
    if len(t_theta_deg) != len(t_phi_deg) or len(t_theta_deg) == 0:
        raise UvbrdfError(
            "make_schedule: t_theta_deg and t_phi_deg must be non-empty and of equal length, got "
            f"{len(t_theta_deg)} and {len(t_phi_deg)}"
        )
    if n_theta < 1 or n_phi < 1:
        raise UvbrdfError(f"make_schedule: n_theta, n_phi must be >= 1, got {n_theta}, {n_phi}")
    return tuple(SearchLevel(float(np.radians(a)), float(np.radians(b)), n_theta, n_phi)
                 for a, b in zip(t_theta_deg, t_phi_deg, strict=True))


#: The paper's thresholds, T_theta 5 -> 0.1 deg and T_phi 50 -> 1 deg, halving per level, with
#: 3 x 3 candidates per level (a level is repeated while many normals still move, so the search
#: reaches tilts beyond the sum of the thresholds).
PAPER_SCHEDULE = make_schedule()

#: The schedule :func:`uvbrdf.svbrdf.pipeline.reconstruct` walks: the paper's without its last level
#: (0.1 / 1 deg).  Without priors the search's end point is refined by Levenberg-Marquardt steps
#: (:func:`uvbrdf.svbrdf.kernel.refine_at`), which go below any grid, so the last level only
#: costs time (the errors with and without it: docs/reconstruction_notes.md, "Refinement of
#: the grid's end point").
DEFAULT_SCHEDULE = PAPER_SCHEDULE[:-1]

#: Candidate normals are tilted at most this far from the mean plane's normal (radians).
MAX_CANDIDATE_TILT = float(np.radians(80.0))


def normal_angles(n: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Polar angle from +z and azimuth of unit normals (..., 3).

    Examples
    --------
    >>> th, ph = normal_angles([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]])
    >>> np.round(np.degrees(th), 6).tolist()
    [0.0, 45.0]
    """
    n = np.asarray(n, dtype=np.float64)
    return np.arctan2(np.hypot(n[..., 0], n[..., 1]), n[..., 2]), np.arctan2(n[..., 1], n[..., 0])


def peak_normals(
    half: NDArray,
    irradiance: NDArray,
    intensity: NDArray,
    weight: NDArray,
    max_tilt: float = np.radians(60.0),
    passes: int = 2,
) -> NDArray[np.float32]:
    r"""Starting normals from where each pixel's brightness peaks over the photos.

    With the light next to the lens, :math:`\theta_h` is the angle between the normal and the
    half vector, and the observed radiance factor
    :math:`y_q = I_q / (E_q a_q / r_q^2) = \rho(\theta_h)\,\cos\theta_i` of *any* isotropic
    BRDF whose collocated slice decreases away from the specular peak (Lambert included: then
    :math:`y = \cos\theta_h`) is largest where :math:`\mathbf h_q = \mathbf n`, and it is
    radially symmetric about that point.  Near the peak :math:`\log y` is therefore a radially
    symmetric quadratic in the half vector's projection :math:`\mathbf x_q = (h_x, h_y)`,

    .. math:: \log y_q \approx a + \mathbf b\cdot\mathbf x_q + c\,\lVert\mathbf x_q
              \rVert^2, \qquad (n_x, n_y) = -\mathbf b / 2c \quad (c < 0),

    fitted by weighted least squares (weights: brightness, then a window around the previous
    peak of four times the fitted lobe's width).  This is the starting point of the local search
    of Eq. (6) (the paper starts from the flat normal, which for tilts beyond the first
    threshold lets sharp lobes be explained by the wrong exemplars).  Pixels without a peak
    (:math:`c \ge 0`) start flat; tilts are capped at ``max_tilt``.

    Parameters
    ----------
    half : (P, Q, 3) unit half vectors
    irradiance, intensity : (P, Q, 3)
    weight : (P, Q) validity weights
    max_tilt : float, radians
    passes : int, number of windowed refits

    Returns
    -------
    (P, 3) float32 unit normals.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> h = rng.normal(size=(1, 40, 3)) * [0.2, 0.2, 0] + [0, 0, 1]
    >>> h /= np.linalg.norm(h, axis=-1, keepdims=True)
    >>> n = np.array([np.sin(0.1), 0, np.cos(0.1)])
    >>> y = np.repeat(np.clip(h @ n, 0, None)[..., None], 3, -1)     # Lambert, collocated
    >>> est = peak_normals(h, np.ones_like(y), y, np.ones((1, 40)))
    >>> bool(np.degrees(np.arccos(est[0] @ n)) < 0.5)   # from 5.7 deg (flat)
    True
    """
    y = np.sum(intensity, axis=-1, dtype=np.float64) / np.maximum(
        np.sum(irradiance, axis=-1, dtype=np.float64), 1e-30)
    ok = (np.asarray(weight) > 0) & (y > 0) & np.isfinite(y)
    ymax = np.max(np.where(ok, y, 0.0), axis=1, keepdims=True)
    rel = np.where(ok, y / np.where(ymax > 0, ymax, 1.0), 0.0)
    ly = np.log(np.where(ok, rel, 1.0))
    x = np.asarray(half[..., 0], np.float64)
    z = np.asarray(half[..., 1], np.float64)
    design = np.stack([np.ones_like(x), x, z, x * x + z * z], axis=-1)
    wt = rel
    peak = np.zeros((y.shape[0], 2))
    good = np.zeros(y.shape[0], bool)
    for _ in range(max(1, int(passes))):
        dw = np.swapaxes(design * wt[..., None], 1, 2)                    # (P, 4, Q)
        g = np.matmul(dw, design) + 1e-9 * np.eye(4)
        beta = spd_solve_batch(g, np.matmul(dw, ly[..., None])[..., 0])
        c = beta[:, 3]
        good = (c < -1e-6) & (np.sum(wt > 0, axis=1) >= 4)
        cs = np.where(good, c, -1.0)
        peak = np.where(good[:, None], -beta[:, 1:3] / (2 * cs)[:, None], 0.0)
        width2 = np.maximum(-1.0 / (2 * cs), np.sin(np.radians(5.0)) ** 2)
        d2 = (x - peak[:, :1]) ** 2 + (z - peak[:, 1:]) ** 2
        wt = np.where(ok, np.exp(-d2 / (8 * width2[:, None])) * np.sqrt(rel), 0.0)
    r = np.hypot(peak[:, 0], peak[:, 1])
    peak *= np.minimum(1.0, np.sin(max_tilt) / np.maximum(r, 1e-12))[:, None]
    nz = np.sqrt(np.maximum(1.0 - np.sum(peak**2, axis=-1), 0.0))
    return np.concatenate([peak, nz[:, None]], axis=-1).astype(F32)


def candidate_normals(
    normals: ArrayLike, level: SearchLevel, max_tilt: float = MAX_CANDIDATE_TILT,
    t_theta: ArrayLike | None = None, t_phi: ArrayLike | None = None,
) -> NDArray[np.float32]:
    r"""Candidate set :math:`\mathcal N^{(j)}` of Eq. (6) around the current normals.

    :math:`\tilde\theta \in \theta^{(j-1)} + [-T_\theta, T_\theta]`,
    :math:`\tilde\phi \in \phi^{(j-1)} + [-T_\phi, T_\phi]`, on an ``n_theta`` x ``n_phi`` grid,
    :math:`\tilde{\mathbf n} = (\sin\tilde\theta\cos\tilde\phi, \sin\tilde\theta\sin\tilde\phi,
    \cos\tilde\theta)`.  Where the window reaches the pole
    (:math:`\theta^{(j-1)} \le T_\theta`) every
    azimuth is within :math:`T_\theta` of the current normal, so there the azimuths span the full
    circle (the pole plus ``n_theta - 1`` rings up to :math:`\theta^{(j-1)}+T_\theta`, same
    number of candidates).  Tilts are capped at ``max_tilt``.  The current normal is always
    candidate 0.  ``t_theta`` / ``t_phi`` (P,) give every pixel its own thresholds (a
    pixel-wise schedule); the grid size comes from ``level``.

    Returns
    -------
    (P, C, 3) float32 unit vectors, C = 1 + n_theta * n_phi (duplicates are harmless).

    Examples
    --------
    >>> c = candidate_normals(np.array([[0.0, 0.0, 1.0]]), SearchLevel(np.radians(5), 1.0, 3, 3))
    >>> c.shape, float(c[0, 0, 2])
    ((1, 10, 3), 1.0)
    >>> round(float(np.degrees(np.arccos(c[0, :, 2].min()))), 4)
    5.0
    """
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    th0, ph0 = normal_angles(n)
    nt, nph = level.n_theta, level.n_phi
    m = nt * nph
    tt = np.broadcast_to(np.asarray(level.t_theta if t_theta is None else t_theta, float),
                         th0.shape)
    tp = np.broadcast_to(np.asarray(level.t_phi if t_phi is None else t_phi, float), th0.shape)
    ut = np.linspace(-1.0, 1.0, nt) if nt > 1 else np.zeros(1)
    up = np.linspace(-1.0, 1.0, nph) if nph > 1 else np.zeros(1)
    dt = tt[:, None, None] * ut[None, :, None]
    dp = tp[:, None, None] * up[None, None, :]
    th_reg = (th0[:, None, None] + dt + 0 * dp).reshape(len(n), m)
    ph_reg = (ph0[:, None, None] + 0 * dt + dp).reshape(len(n), m)
    # polar windows: the pole plus rings up to th0 + T, spread over the full azimuth circle
    rings = max(nt - 1, 1)
    per = max(int(np.ceil((m - 1) / rings)), 1)
    rt = np.repeat(np.arange(1, rings + 1) / rings, per)
    rp = np.tile(np.arange(per) / per * 2 * np.pi, rings) + np.repeat(np.arange(rings), per) \
        * (np.pi / per)
    ft = np.concatenate([[0.0], rt])[:m]
    fp = np.concatenate([[0.0], rp])[:m]
    if ft.size < m:
        ft = np.pad(ft, (0, m - ft.size))
        fp = np.pad(fp, (0, m - fp.size))
    th_pol = (th0 + tt)[:, None] * ft[None, :]
    ph_pol = ph0[:, None] + fp[None, :]
    polar = (th0 <= tt)[:, None]
    th = np.where(polar, th_pol, th_reg)
    ph = np.where(polar, ph_pol, ph_reg)
    ph = np.where(th < 0, ph + np.pi, ph)        # a negative tilt is the opposite azimuth
    th = np.clip(np.abs(th), 0.0, max_tilt)
    st = np.sin(th)
    cand = np.stack([st * np.cos(ph), st * np.sin(ph), np.cos(th)], axis=-1)
    nn = n / np.linalg.norm(n, axis=-1, keepdims=True)
    if nt % 2 == 1 and nph % 2 == 1:
        # the window's centre is the current normal itself: make it an exact copy (the compiled
        # search skips exact copies of candidate 0)
        centre = (nt // 2) * nph + nph // 2
        cand[:, centre] = np.where(polar, cand[:, centre], nn)
    return np.concatenate([nn[:, None, :], cand], axis=1).astype(F32)


# ------------------------------------------------------------------------------------------------
# the exemplars as sampled by the capture
# ------------------------------------------------------------------------------------------------
@dataclass
class SliceBank:
    r"""Exemplar tables reduced to the (theta_h, theta_d) slice a near-collocated capture samples.

    ``values[k, i, j, c]`` is exemplar ``k``'s table at theta_h node ``i`` and theta_d node ``j``,
    averaged over the measured phi_d cells (unmeasured cells filled from the nearest measured
    theta_d node below, then from the theta_h node below, then 0).

    Examples
    --------
    >>> g = Grid(8, 4, 4)
    >>> bank = slice_bank(np.full((2, g.size, 3), 0.5, np.float32), g, np.radians(5))
    >>> bank.values.shape, float(bank.eval(np.array([0.2]), np.array([0.01]))[0, 1, 2])
    ((2, 8, 2, 3), 0.5)
    """

    values: NDArray[np.float32]  # (K, n_h, J, 3)
    grid: Grid

    @property
    def n_exemplars(self) -> int:
        return int(self.values.shape[0])

    @property
    def n_td(self) -> int:
        return int(self.values.shape[2])

    def coords(
        self, theta_h: NDArray, theta_d: NDArray
    ) -> tuple[NDArray[np.int64], NDArray[np.float32], NDArray[np.int64], NDArray[np.float32]]:
        """Lower node index and fraction along sqrt-theta_h and along theta_d (bilinear)."""
        nh = self.grid.n_theta_h
        u = np.sqrt(np.clip(theta_h, 0.0, HALF_PI).astype(F32) * F32(1 / HALF_PI)) * F32(nh)
        u = np.minimum(u, F32(nh - 1))
        i = np.minimum(u.astype(np.int64), max(nh - 2, 0))
        f = (u - i).astype(F32)
        v = np.clip(np.asarray(theta_d, F32) * F32(self.grid.n_theta_d / HALF_PI), 0,
                    self.n_td - 1)
        j = np.minimum(v.astype(np.int64), max(self.n_td - 2, 0))
        gf = (v - j).astype(F32)
        return i, f, j, gf

    def eval(self, theta_h: ArrayLike, theta_d: ArrayLike) -> NDArray[np.float32]:
        """Exemplar values at the given angles, (..., K, 3) float32, bilinear.

        Examples
        --------
        >>> g = Grid(4, 2, 2)
        >>> t = np.zeros((1, g.size, 3), np.float32); t[0, g.flat_index(1, 0, [0, 1])] = 1
        >>> b = slice_bank(t, g, 0.0)
        >>> float(b.eval(np.array([(0.5 / 4) ** 2 * np.pi / 2]), np.array([0.0]))[0, 0, 0])
        0.5
        """
        th = np.asarray(theta_h)
        td = np.broadcast_to(np.asarray(theta_d), th.shape)
        i, f, j, gf = self.coords(th, td)
        k = self.n_exemplars
        nj = self.n_td
        flat = self._padded().reshape(-1, k * 3)              # (n_h * J, K * 3) rows
        base = (i * nj + j).ravel()
        jn = np.minimum(j + 1, nj - 1).ravel() - j.ravel()    # 0 or 1
        fe = f.reshape(-1, 1)
        ge = gf.reshape(-1, 1)
        lo = np.take(flat, base, axis=0)
        hi = np.take(flat, base + nj, axis=0)
        lo += ge * (np.take(flat, base + jn, axis=0) - lo)
        hi += ge * (np.take(flat, base + nj + jn, axis=0) - hi)
        lo += fe * (hi - lo)
        return lo.reshape(*th.shape, k, 3)

    def hjkc(self) -> NDArray[np.float32]:
        """The values as a contiguous (n_h, J, K, 3) float32 array, the layout of the compiled
        kernels (:mod:`uvbrdf.svbrdf.kernel`); built once."""
        return self._padded()[:-1]

    def _padded(self) -> NDArray[np.float32]:
        """(n_h + 1, J, K, 3): the values with the last theta_h row repeated (``eval``'s i + 1)."""
        cached = getattr(self, "_padded_cache", None)
        if cached is None:
            v = np.moveaxis(self.values, 0, 2)
            cached = np.ascontiguousarray(np.concatenate([v, v[-1:]], axis=0), dtype=F32)
            self._padded_cache = cached
        return cached

    def energy_weights(self, theta_max: float = np.radians(60.0)) -> NDArray[np.float64]:
        """(K, 3) RMS of each exemplar's collocated slice over theta_h in [0, theta_max], divided
        by the median over the exemplars: the weights of the energy-normalised l1 prior."""
        th = self.grid.theta_h_nodes()
        v = self.values[:, th <= theta_max, 0, :].astype(np.float64)
        e = np.sqrt(np.mean(v**2, axis=1))
        med = np.median(e, axis=0)
        return e / np.where(med > 0, med, 1.0)

    def pixel_tables(self, abundances: ArrayLike, theta_d: ArrayLike) -> NDArray[np.float32]:
        r"""Per-pixel slice of :math:`\hat D \mathbf c_p` along theta_h at the pixel's mean theta_d.

        Returns (3, P * n_h) float32 planes: channel c of pixel p at theta_h node i is at
        ``[c, p * n_h + i]``.  (theta_d varies by a few tenths of a degree between the photos of a
        pixel; the BRDF's dependence on it is of second order, so the candidate search uses the
        pixel's mean theta_d while the abundance fit uses every photo's own.)
        """
        c = np.asarray(abundances, dtype=F32)
        td = np.asarray(theta_d, F32)
        v = np.clip(td * F32(self.grid.n_theta_d / HALF_PI), 0, self.n_td - 1)
        j = np.minimum(v.astype(np.int64), max(self.n_td - 2, 0))
        g = (v - j).astype(F32)
        j1 = np.minimum(j + 1, self.n_td - 1)
        vals = self.values                                          # K, n_h, J, 3
        lo = np.moveaxis(vals, 2, 0)[j]                             # P, K, n_h, 3
        hi = np.moveaxis(vals, 2, 0)[j1]
        sl = lo + g[:, None, None, None] * (hi - lo)
        r = np.einsum("pkc,pkic->cpi", c, sl, optimize=True)       # 3, P, n_h
        return np.ascontiguousarray(r.reshape(3, -1), dtype=F32)


def slice_bank(table: ArrayLike, grid: Grid, theta_d_max: float) -> SliceBank:
    """Build a :class:`SliceBank` covering theta_d in [0, theta_d_max] (radians).

    ``table`` is (K, grid.size, 3) with negative values marking unmeasured cells.
    """
    t = np.asarray(table)
    if t.ndim != 3 or t.shape[1] != grid.size or t.shape[2] != 3:
        raise UvbrdfError(
            f"slice_bank: table must be (K, {grid.size}, 3) for grid {grid.shape}, got {t.shape}"
        )
    jmax = int(np.floor(max(float(theta_d_max), 0.0) / HALF_PI * grid.n_theta_d)) + 2
    jn = min(grid.n_theta_d, max(jmax, 2))
    k = t.shape[0]
    v = t.reshape(k, grid.n_theta_h, grid.n_theta_d, grid.n_phi_d, 3)[:, :, :jn]
    meas = np.all(v >= 0, axis=-1)  # K, h, j, p
    cnt = meas.sum(axis=3)
    s = np.where(meas[..., None], v, 0).sum(axis=3, dtype=np.float64)
    out = np.divide(s, cnt[..., None], out=np.zeros_like(s), where=cnt[..., None] > 0)
    ok = cnt > 0
    for j in range(1, jn):  # fill from the theta_d node below
        fill = ~ok[:, :, j] & ok[:, :, j - 1]
        out[:, :, j][fill] = out[:, :, j - 1][fill]
        ok[:, :, j] |= fill
    for i in range(1, grid.n_theta_h):  # then from the theta_h node below
        fill = ~ok[:, i] & ok[:, i - 1]
        out[:, i][fill] = out[:, i - 1][fill]
        ok[:, i] |= fill
    if jn == 1:
        out = np.concatenate([out, out], axis=2)
    return SliceBank(out.astype(F32), grid)


# ------------------------------------------------------------------------------------------------
# scoring candidates (Eq. 6) and fitting abundances (Eq. 7)
# ------------------------------------------------------------------------------------------------
def score_candidates(
    cand: NDArray[np.float32],
    pixel_tables: NDArray[np.float32],
    bank: SliceBank,
    half: NDArray[np.float32],
    light: NDArray[np.float32],
    view: NDArray[np.float32],
    irradiance: NDArray[np.float32],
    intensity: NDArray[np.float32],
    weight: NDArray[np.float32],
    refit: str = "scale",
) -> NDArray[np.float32]:
    r"""Data cost :math:`\lVert \mathbf I_p - \hat B(\tilde{\mathbf n})\mathbf c_p\rVert^2_W` of
    every
    candidate (Eq. 6), summed over channels.

    Parameters
    ----------
    cand : (P, C, 3) candidate normals
    pixel_tables : (3, P * n_h) from :meth:`SliceBank.pixel_tables`
    half, light, view : (P, Q, 3) unit half, light and view vectors (world frame)
    irradiance : (P, Q, 3), intensity : (P, Q, 3), weight : (P, Q)
    refit : ``"none"`` (Eq. 6 as printed) or ``"scale"`` (exact NNLS of a per-channel scale of
        :math:`\mathbf c_p` for each candidate)

    Returns
    -------
    (P, C) float32 weighted squared residuals.
    """
    if refit not in ("none", "scale"):
        raise UvbrdfError(f"score_candidates: refit must be 'none' or 'scale', got {refit!r}")
    p = cand.shape[0]
    nh_ = bank.grid.n_theta_h
    cos_h = np.matmul(cand, np.swapaxes(half, 1, 2))           # P, C, Q
    cos_l = np.matmul(cand, np.swapaxes(light, 1, 2))
    cos_v = np.matmul(cand, np.swapaxes(view, 1, 2))
    shade = np.where((cos_l > 0) & (cos_v > 0), cos_l, F32(0))
    del cos_l, cos_v
    np.clip(cos_h, -1.0, 1.0, out=cos_h)
    u = np.arccos(cos_h)
    del cos_h
    np.minimum(u, F32(HALF_PI), out=u)
    u *= F32(1 / HALF_PI)
    np.sqrt(u, out=u)
    u *= F32(nh_)
    np.minimum(u, F32(nh_ - 1), out=u)
    i = np.minimum(u.astype(np.int32), nh_ - 2)
    f = u
    f -= i
    i += (np.arange(p, dtype=np.int32) * nh_)[:, None, None]
    w = weight.astype(F32)
    total = np.zeros(cand.shape[:2], np.float64)
    for ch in range(3):
        tab = pixel_tables[ch]
        a = np.take(tab, i)
        b = np.take(tab, i + 1)
        b -= a
        b *= f
        a += b                                                    # rho, P, C, Q
        a *= shade
        a *= irradiance[:, None, :, ch]                           # prediction
        wy = (w * intensity[:, :, ch])[:, :, None]                # P, Q, 1
        yp = np.matmul(a, wy)[..., 0]                             # P, C
        a *= a
        pp = np.matmul(a, w[:, :, None])[..., 0]
        yy = np.sum(wy[..., 0] * intensity[:, :, ch], axis=1)[:, None]
        if refit == "none":
            total += yy - 2 * yp + pp
        else:
            sc = np.where(pp > 0, np.maximum(yp, 0) / np.where(pp > 0, pp, 1), 0)
            total += yy - sc * yp
    return np.maximum(total, 0).astype(F32)


def design_matrix(
    normals: NDArray,
    bank: SliceBank,
    half: NDArray,
    light: NDArray,
    view: NDArray,
    theta_d: NDArray,
    irradiance: NDArray,
) -> NDArray[np.float32]:
    r""":math:`\hat B(\mathbf n_p, \mathbf l_p, \mathbf v_p)` of Eq. (5): (P, Q, K, 3) float32.

    Entry (p, q, k, c) is exemplar k's channel-c contribution to photo q at pixel p per unit
    abundance: :math:`E_{qc} a_q / r^2\,(\mathbf n\cdot\mathbf l)^+ \hat D_{kc}(\theta_h,\theta_d)`.
    """
    n = np.asarray(normals, F32)
    cos_h = np.einsum("px,pqx->pq", n, half)
    cos_l = np.einsum("px,pqx->pq", n, light)
    cos_v = np.einsum("px,pqx->pq", n, view)
    th = np.arccos(np.clip(cos_h, -1.0, 1.0))
    dk = bank.eval(th, theta_d)                                   # P, Q, K, 3
    shade = np.where((cos_l > 0) & (cos_v > 0), cos_l, 0).astype(F32)
    return (dk * (shade[..., None] * irradiance)[:, :, None, :]).astype(F32)


def fit_abundances(
    design: NDArray[np.float32],
    intensity: NDArray[np.float32],
    weight: NDArray[np.float32],
    x0: NDArray | None = None,
    ridge: float | NDArray = 0.0,
    prior: NDArray | None = None,
    l1: float = 0.0,
    l1_weights: NDArray | None = None,
    channels: str = "independent",
    n_alt: int = 3,
) -> NDArray[np.float32]:
    r"""Per-pixel, per-channel NNLS of Eq. (7): :math:`\min_{c\ge0}\lVert I - \hat B c\rVert_W^2
    + \mu\lVert c - \bar c\rVert^2`.

    ``ridge`` :math:`\mu` is relative: it is multiplied by mean(diag G) of each problem, so it is
    dimensionless (scalar or (P,)); ``prior`` :math:`\bar c` (P, K, 3) is the value the ridge pulls
    towards (0 when None).  ``l1`` adds Eq. (4)'s prior :math:`\lambda\sum_k w_k c_k` with
    per-atom weights ``l1_weights`` (K, 3) (also relative to mean(diag G)).

    ``channels="independent"`` fits one abundance vector per channel (3K unknowns);
    ``channels="gain"`` fits one abundance vector shared by the channels times a per-pixel RGB
    gain, :math:`c_{pkc} = a_{pk}\,g_{pc}` (K + 2 unknowns; ``n_alt`` alternations of an NNLS for
    :math:`a` on the stacked RGB observations and a closed-form least-squares gain).  The gain
    model keeps every lobe the same in all channels up to the pixel's colour, so a channel cannot
    borrow a lobe the others do not have (unseen, colour-inconsistent highlights).

    Returns (P, K, 3) float32.
    """
    if channels not in ("independent", "gain"):
        raise UvbrdfError(f"fit_abundances: channels must be 'independent' or 'gain', "
                          f"got {channels!r}")
    gram, rhs = channel_grams(design, intensity, weight)          # (P, 3, K, K), (P, 3, K)
    if channels == "gain":
        return _fit_gain(gram, rhs, x0, ridge, prior, n_alt)
    k = design.shape[2]
    mu = np.asarray(ridge, dtype=np.float64)
    if np.any(mu > 0):
        unit = np.trace(gram, axis1=2, axis2=3) / k + 1e-30          # P, 3
        mu_p = (mu.reshape(-1, 1) if mu.ndim else mu) * unit
        gram = gram + mu_p[..., None, None] * np.eye(k)
        if prior is not None:
            rhs = rhs + mu_p[..., None] * np.moveaxis(np.asarray(prior, np.float64), 2, 1)
    else:
        gram = gram + (1e-12 * np.trace(gram, axis1=2, axis2=3) / k)[..., None, None] * np.eye(k)
    if l1 > 0:
        unit = np.trace(gram, axis1=2, axis2=3) / k                    # P, 3
        wk = np.ones((k, 3)) if l1_weights is None else np.asarray(l1_weights, np.float64)
        rhs = rhs - l1 * unit[..., None] * wk.T[None]
    start = None if x0 is None else np.moveaxis(np.asarray(x0), 2, 1)
    # the caller's relative ridge (above) keeps the fits definite: no solver ridge on top
    c = nnls_l1_gram(gram, rhs, x0=start, ridge=0.0, tol=1e-9)
    return np.moveaxis(c, 1, 2).astype(F32)


def channel_grams(design: NDArray, intensity: NDArray, weight: NDArray
                  ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    r"""Per-channel normal equations of Eq. (7): :math:`G_c = \hat B_c^\top W \hat B_c` and
    :math:`\mathbf b_c = \hat B_c^\top W \mathbf I_c`, (P, 3, K, K) and (P, 3, K).

    One batched matrix product per channel (the products of a pixel's Q photos are summed in
    BLAS), in float64: the normal equations square the condition number of near-collinear
    exemplars, which float32 does not survive.

    Examples
    --------
    >>> b = np.ones((1, 4, 2, 3), np.float32); y = np.ones((1, 4, 3), np.float32)
    >>> g, r = channel_grams(b, y, np.ones((1, 4), np.float32))
    >>> g.shape, float(g[0, 0, 0, 1]), float(r[0, 2, 1])
    ((1, 3, 2, 2), 4.0, 4.0)
    """
    sw = np.sqrt(np.maximum(np.asarray(weight, np.float64), 0))   # P, Q
    p, _, k, _ = design.shape
    gram = np.empty((p, 3, k, k))
    rhs = np.empty((p, 3, k))
    for ch in range(3):
        x = np.swapaxes(design[..., ch], 1, 2) * sw[:, None, :]                  # P, K, Q
        yw = (np.asarray(intensity[..., ch], np.float64) * sw)[:, :, None]        # P, Q, 1
        gram[:, ch] = np.matmul(x, np.swapaxes(x, 1, 2))
        rhs[:, ch] = np.matmul(x, yw)[..., 0]
    return gram, rhs


def _fit_gain(gram: NDArray[np.float64], rhs: NDArray[np.float64], x0: NDArray | None,
              ridge: float | NDArray, prior: NDArray | None, n_alt: int) -> NDArray[np.float32]:
    r"""c = a g^T per pixel: alternate an NNLS for a and a closed-form gain g, in K-space.

    With :math:`c_{kc} = a_k g_c` the stacked-RGB normal equations are
    :math:`G(g) = \sum_c g_c^2 G_c`, :math:`\mathbf b(g) = \sum_c g_c \mathbf b_c`, and the
    least-squares gain for fixed :math:`a` is :math:`g_c = a^\top\mathbf b_c / a^\top G_c a`,
    so every alternation costs O(K^2) per pixel once the per-channel Grams are known.
    """
    p, _, k, _ = gram.shape
    if x0 is not None:
        x = np.asarray(x0, np.float64)
        g = x.sum(axis=1)
        g = g / np.maximum(g.mean(axis=1, keepdims=True), 1e-30)
        g = np.where(g.sum(axis=1, keepdims=True) > 0, g, 1.0)
        a_prev = x.mean(axis=2)
    else:
        g = np.ones((p, 3))
        a_prev = None
    mu = np.asarray(ridge, dtype=np.float64)
    pri = None if prior is None else np.asarray(prior, np.float64).mean(axis=2)
    a = np.zeros((p, k))
    for _ in range(max(1, n_alt)):
        gm = np.einsum("pc,pckl->pkl", g * g, gram)
        rm = np.einsum("pc,pck->pk", g, rhs)
        unit = np.trace(gm, axis1=1, axis2=2) / k + 1e-30
        if np.any(mu > 0):
            mu_p = (mu.reshape(-1) if mu.ndim else mu) * unit
            gm = gm + mu_p[:, None, None] * np.eye(k)
            if pri is not None:
                rm = rm + mu_p[:, None] * pri
        else:
            gm = gm + (1e-12 * unit)[:, None, None] * np.eye(k)
        a = nnls_l1_gram(gm, rm, x0=a_prev, ridge=0.0, tol=1e-9)
        a_prev = a
        num = np.einsum("pk,pck->pc", a, rhs)
        den = np.einsum("pk,pckl,pl->pc", a, gram, a)
        g_new = np.where(den > 0, np.maximum(num, 0) / np.where(den > 0, den, 1), 0.0)
        m = g_new.mean(axis=1, keepdims=True)
        g = np.where(m > 0, g_new / np.where(m > 0, m, 1), 1.0)
    # final scale of a for the normalised gains
    num = np.einsum("pc,pk,pck->p", g, a, rhs)
    den = np.einsum("pc,pk,pckl,pl->p", g * g, a, gram, a)
    sc = np.where(den > 0, np.maximum(num, 0) / np.where(den > 0, den, 1), 0.0)
    return (a[:, :, None] * g[:, None, :] * sc[:, None, None]).astype(F32)
