r"""The univariate slices of the four analytic models as rho = a g0 + b g1(s) (Sec. 3.1).

On the collocated slice of Hui et al. (2017), Sec. 3.1, every model fitted by
:mod:`uvbrdf.sampling.identify` is separable in a known *floor* basis :math:`g_0`, a known *lobe*
shape :math:`g_1(\theta_h; s)` and three unknowns :math:`(a, b, s)`; this module holds that form
for Cook-Torrance (Eq. 1), Blinn-Phong, Ward and Ashikhmin-Shirley (with the conversion to and
from each model's natural parameters in :mod:`uvbrdf.brdf.models`), the model and parameter
names (:data:`MODEL_NAMES`, :data:`PARAM_NAMES`) and the checks of the sample arrays every fit
takes.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

import uvbrdf.brdf.models as models
from uvbrdf.errors import UvbrdfError

__all__ = ["MODEL_NAMES", "PARAM_NAMES", "TINY", "Slice", "SLICES", "make_slice", "check_theta_d",
           "check_batch", "check_channels"]

Array = NDArray[np.float64]
#: cos(theta_d): one number for a single-theta_d slice, or an array broadcasting with ch
Cos = Array | float
HALF_PI = np.pi / 2
#: floor of squared cosines and logs (keeps tan^2 and ratios finite at theta_h = pi/2)
TINY = 1e-300


# --------------------------------------------------------------------------------------------
# the univariate slices of the four models, as  rho = a g0 + b g1(s)
# --------------------------------------------------------------------------------------------
def _tan2(ch: Array) -> Array:
    c2 = np.maximum(ch**2, TINY)
    return (1.0 - c2) / c2


class Slice:
    """One model's univariate slice in the separable form rho = a g0 + b g1(theta_h; s)."""

    name: str = ""
    names: tuple[str, str, str] = ("", "", "")
    #: abscissa of the straight line of Eq. (2): "tan2" (tan^2 theta_h) or "logcos"
    x_kind: str = "tan2"
    #: range of the width parameter s (for the initial scan and the LM box)
    s_range: tuple[float, float] = (1e-3, 10.0)
    #: parameter domain (natural), for the physical-validity check
    bounds: tuple[tuple[float, float], ...] = ((0.0, 1.0), (0.0, 1.0), (0.0, np.inf))

    def __init__(self, fresnel: str = "constant") -> None:
        self.fresnel = fresnel

    # -- bases -----------------------------------------------------------------------------
    def g0(self, ch: Array, cd: Cos) -> Array:
        return np.ones_like(ch)

    def g1(self, ch: Array, cd: Cos, s: Array) -> Array:
        raise NotImplementedError

    def dlog_g1(self, ch: Array, cd: Cos, s: Array) -> Array:
        """d log g1 / d log s."""
        raise NotImplementedError

    def h(self, ch: Array, cd: Cos) -> Array:
        """(rho - a g0) / h = exp(intercept + slope x): the known factor removed by Eq. (2)."""
        raise NotImplementedError

    def x(self, ch: Array) -> Array:
        if self.x_kind == "tan2":
            return _tan2(ch)
        return np.log(np.maximum(ch, TINY))

    def from_line(self, slope: Array, intercept: Array) -> tuple[Array, Array]:
        """(b, s) from the slope and intercept of the straight line (NaN when impossible)."""
        raise NotImplementedError

    # -- parameters ------------------------------------------------------------------------
    def natural(self, a: Array, b: Array, s: Array, cd: float) -> tuple[Array, Array, Array]:
        return a, b, s

    def internal(self, p0: Array, p1: Array, p2: Array, cd: float) -> tuple[Array, Array, Array]:
        return p0, p1, p2

    def brdf(self, p: dict[str, Array]) -> models.AnalyticBRDF:
        cls = models.MODELS[self.name]
        return cls(**p)


class _TanSquaredLobe(Slice):
    r"""Lobes :math:`g_1 = h(\theta_h, \theta_d)\exp(-\tan^2\theta_h/s^2)/s^2`: Beckmann
    (Cook-Torrance, Eq. 2, s = m) and isotropic Ward (s = alpha).  The line of Eq. (2) is then
    :math:`\log(b/s^2) - \tan^2\theta_h/s^2`; each model supplies its ``h``."""

    x_kind = "tan2"

    def g1(self, ch: Array, cd: Cos, s: Array) -> Array:
        s2 = s**2
        with np.errstate(over="ignore", divide="ignore", invalid="ignore", under="ignore"):
            out = self.h(ch, cd) * np.exp(-_tan2(ch) / s2) / s2
        return np.nan_to_num(out, nan=0.0, posinf=0.0)

    def dlog_g1(self, ch: Array, cd: Cos, s: Array) -> Array:
        return 2.0 * _tan2(ch) / s**2 - 2.0

    def from_line(self, slope: Array, intercept: Array) -> tuple[Array, Array]:
        ok = slope < 0
        s = np.where(ok, 1.0 / np.sqrt(np.where(ok, -slope, 1.0)), np.nan)
        with np.errstate(over="ignore"):
            b = s**2 * np.exp(np.minimum(intercept, 700.0))
        return b, s


class _CookTorrance(_TanSquaredLobe):
    name = "cook-torrance"
    names = ("rho_d", "F0", "m")
    s_range = (2e-3, 5.0)
    bounds = ((0.0, 1.0), (0.0, 1.0), (0.0, np.inf))

    def h(self, ch: Array, cd: Cos) -> Array:
        g = np.minimum(1.0, 2.0 * ch**2)
        with np.errstate(divide="ignore", over="ignore"):
            return g / (np.pi * ch**6 * cd**2)

    def fresnel_of(self, f0: Array, cd: float) -> Array:
        if self.fresnel == "constant":
            return np.asarray(f0, float)
        if self.fresnel == "schlick":
            return models.schlick_fresnel(f0, cd)
        return models.dielectric_fresnel(models.ior_from_f0(f0), cd)

    def f0_of(self, f: Array, cd: float) -> Array:
        """Invert the Fresnel factor F(theta_d) for F0 (monotone in F0)."""
        f = np.asarray(f, float)
        if self.fresnel == "constant":
            return f
        if self.fresnel == "schlick":
            x = (1.0 - cd) ** 5
            return (f - x) / (1.0 - x)
        lo = np.zeros_like(f)
        hi = np.full_like(f, 0.999999)
        for _ in range(60):  # bisection: exact to ~1e-18 in F0
            mid = 0.5 * (lo + hi)
            big = self.fresnel_of(mid, cd) > f
            hi = np.where(big, mid, hi)
            lo = np.where(big, lo, mid)
        return 0.5 * (lo + hi)

    def natural(self, a: Array, b: Array, s: Array, cd: float) -> tuple[Array, Array, Array]:
        with np.errstate(divide="ignore", invalid="ignore"):
            f = b / (1.0 - a)
        return a, self.f0_of(f, cd), s

    def internal(self, p0: Array, p1: Array, p2: Array, cd: float) -> tuple[Array, Array, Array]:
        p0 = np.asarray(p0, float)
        return p0, (1.0 - p0) * self.fresnel_of(p1, cd), np.asarray(p2, float)

    def brdf(self, p: dict[str, Array]) -> models.AnalyticBRDF:
        return models.CookTorrance(**p, fresnel=self.fresnel)


class _Ward(_TanSquaredLobe):
    name = "ward"
    names = ("rho_d", "rho_s", "alpha")
    s_range = (2e-3, 5.0)
    bounds = ((0.0, 1.0), (0.0, np.inf), (0.0, np.inf))

    def g0(self, ch: Array, cd: Cos) -> Array:
        return np.full_like(ch, 1.0 / np.pi)

    def h(self, ch: Array, cd: Cos) -> Array:
        with np.errstate(divide="ignore"):
            return 1.0 / (4.0 * np.pi * ch * cd)


class _BlinnPhong(Slice):
    name = "blinn-phong"
    names = ("rho_d", "rho_s", "n")
    x_kind = "logcos"
    s_range = (0.05, 1e5)
    bounds = ((0.0, 1.0), (0.0, np.inf), (0.0, np.inf))

    def g0(self, ch: Array, cd: Cos) -> Array:
        return np.full_like(ch, 1.0 / np.pi)

    def g1(self, ch: Array, cd: Cos, s: Array) -> Array:
        with np.errstate(under="ignore"):
            return (s + 2.0) / (2.0 * np.pi) * np.maximum(ch, 0.0) ** s

    def dlog_g1(self, ch: Array, cd: Cos, s: Array) -> Array:
        return s / (s + 2.0) + s * np.log(np.maximum(ch, TINY))

    def h(self, ch: Array, cd: Cos) -> Array:
        return np.full_like(ch, 1.0 / (2.0 * np.pi))

    def from_line(self, slope: Array, intercept: Array) -> tuple[Array, Array]:
        s = np.where(slope > 0, slope, np.nan)
        with np.errstate(over="ignore"):
            return np.exp(np.minimum(intercept, 700.0)) / (s + 2.0), s


class _AshikhminShirley(Slice):
    name = "ashikhmin-shirley"
    names = ("R_d", "R_s", "n")
    x_kind = "logcos"
    s_range = (0.05, 1e5)
    bounds = ((0.0, 1.0), (0.0, 1.0), (0.0, np.inf))

    def g0(self, ch: Array, cd: Cos) -> Array:
        c = ch * cd
        return 28.0 / (23.0 * np.pi) * (1.0 - (1.0 - c / 2.0) ** 5) ** 2

    def g1(self, ch: Array, cd: Cos, s: Array) -> Array:
        with np.errstate(under="ignore", divide="ignore", over="ignore", invalid="ignore"):
            out = (s + 1.0) * np.maximum(ch, TINY) ** (s - 1.0) / (8.0 * np.pi * cd**2)
        return np.nan_to_num(out, nan=0.0, posinf=0.0)

    def dlog_g1(self, ch: Array, cd: Cos, s: Array) -> Array:
        return s / (s + 1.0) + s * np.log(np.maximum(ch, TINY))

    def h(self, ch: Array, cd: Cos) -> Array:
        return np.full_like(ch, 1.0) / (8.0 * np.pi * cd**2)

    def from_line(self, slope: Array, intercept: Array) -> tuple[Array, Array]:
        s = np.where(slope > -1.0, slope + 1.0, np.nan)
        with np.errstate(over="ignore"):
            return np.exp(np.minimum(intercept, 700.0)) / (s + 1.0), s

    def natural(self, a: Array, b: Array, s: Array, cd: float) -> tuple[Array, Array, Array]:
        x = (1.0 - cd) ** 5
        rs = (b - x) / (1.0 - x)
        with np.errstate(divide="ignore", invalid="ignore"):
            rd = a / (1.0 - rs)
        return rd, rs, s

    def internal(self, p0: Array, p1: Array, p2: Array, cd: float) -> tuple[Array, Array, Array]:
        x = (1.0 - cd) ** 5
        p1 = np.asarray(p1, float)
        return np.asarray(p0, float) * (1.0 - p1), p1 + (1.0 - p1) * x, np.asarray(p2, float)


SLICES: dict[str, type[Slice]] = {
    c.name: c for c in (_CookTorrance, _BlinnPhong, _Ward, _AshikhminShirley)
}

#: the models :func:`fit_univariate` knows
MODEL_NAMES: tuple[str, ...] = tuple(SLICES)
#: their natural parameter names, in the order (floor, lobe, width)
PARAM_NAMES: dict[str, tuple[str, str, str]] = {k: v.names for k, v in SLICES.items()}


def make_slice(model: str, fresnel: str) -> Slice:
    """The univariate slice of ``model`` (Sec. 3.1, Eqs. 1-2) with its Fresnel option, checked.

    Examples
    --------
    >>> make_slice("ward", "constant").name
    'ward'
    >>> make_slice("ward", "schlick")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    uvbrdf.errors.UvbrdfError: fresnel: only the cook-torrance model has a Fresnel option, ...
    """
    if model not in SLICES:
        raise UvbrdfError(
            f"model: unknown model {model!r}; choose one of {', '.join(MODEL_NAMES)}"
        )
    if fresnel not in ("constant", "schlick", "exact"):
        raise UvbrdfError(
            f"fresnel: must be 'constant', 'schlick' or 'exact', got {fresnel!r}"
        )
    if fresnel != "constant" and model != "cook-torrance":
        raise UvbrdfError(
            f"fresnel: only the cook-torrance model has a Fresnel option, not {model!r} "
            "(Ashikhmin-Shirley always uses Schlick's factor); leave fresnel='constant'"
        )
    return SLICES[model](fresnel)


# --------------------------------------------------------------------------------------------
# input checks
# --------------------------------------------------------------------------------------------
def check_theta_d(theta_d: float) -> float:
    """The flash/lens offset theta_d (radians) as a float in [0, pi/2), or one clear error.

    Examples
    --------
    >>> check_theta_d(0.1)
    0.1
    """
    try:
        td = float(theta_d)
    except (TypeError, ValueError):
        raise UvbrdfError(
            f"theta_d: the flash/lens offset must be one number (radians), got {theta_d!r}"
        ) from None
    if not np.isfinite(td) or td < 0 or td >= HALF_PI:
        raise UvbrdfError(
            f"theta_d: must be a finite angle in [0, pi/2) radians, got {td!r}"
        )
    return td


def check_batch(theta_h: ArrayLike, values: ArrayLike) -> tuple[Array, Array]:
    """theta_h (N,) or (B, N) and values (B, N) -> both (B, N), validated.

    Examples
    --------
    >>> [a.shape for a in check_batch([0.1, 0.2, 0.3, 0.4], np.ones((2, 4)))]
    [(2, 4), (2, 4)]
    """
    th = np.asarray(theta_h, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    if y.ndim != 2:
        raise UvbrdfError(f"values: expected shape (batch, N), got {y.shape}")
    if th.ndim == 1:
        th = np.broadcast_to(th, y.shape)
    if th.shape != y.shape:
        raise UvbrdfError(
            f"theta_h: shape {np.shape(theta_h)} does not match values {y.shape}; give one "
            "theta_h per sample"
        )
    if not np.all(np.isfinite(th)):
        raise UvbrdfError("theta_h: contains NaN or infinite angles; drop those samples")
    if np.any(th < 0):
        raise UvbrdfError(
            f"theta_h: angles must be >= 0 (got min {th.min():.4g}); theta_h is an elevation"
        )
    if np.any(th > HALF_PI + 1e-9):
        raise UvbrdfError(
            f"theta_h: angles must be radians in [0, pi/2), got max {th.max():.4g}; did you pass "
            "degrees? use numpy.radians"
        )
    if np.any(th >= HALF_PI - 1e-9):
        raise UvbrdfError(
            "theta_h: a sample at theta_h = pi/2 cannot be observed (light and view at grazing; "
            "Hui et al. 2017, footnote 1); sample close to pi/2 instead"
        )
    if not np.all(np.isfinite(y)):
        bad = np.argwhere(~np.isfinite(y))[0]
        raise UvbrdfError(
            f"values: NaN or infinite BRDF value at sample {tuple(int(i) for i in bad)}; drop or "
            "repair those samples"
        )
    if np.any(y < 0):
        bad = np.argwhere(y < 0)[0]
        raise UvbrdfError(
            f"values: negative BRDF value {y[tuple(bad)]:.4g} at sample "
            f"{tuple(int(i) for i in bad)}; a BRDF is non-negative (clip or drop noisy "
            "dark samples, or subtract the dark level correctly)"
        )
    n_distinct = int(np.min(np.sum(np.diff(np.sort(th, axis=1), axis=1) > 1e-12, axis=1) + 1))
    if n_distinct < 4:
        raise UvbrdfError(
            f"theta_h: only {n_distinct} distinct angles; the models have 3 parameters, so at "
            "least 4 samples at distinct theta_h are needed (and more for noisy data)"
        )
    if np.any(np.max(y, axis=1) <= 0):
        raise UvbrdfError(
            "values: all BRDF values are zero for a channel; nothing to fit (check the exposure "
            "or the channel order)"
        )
    return np.ascontiguousarray(th), y


def check_channels(theta_h: ArrayLike, values: ArrayLike) -> tuple[Array, Array, bool]:
    """values (N,) or (N, 3) -> validated theta_h and values as rows (1 or 3, N), and whether
    ``values`` was one channel (for results shaped like ``values``).

    Examples
    --------
    >>> th, y, single = check_channels([0.1, 0.2, 0.3, 0.4], np.ones(4))
    >>> y.shape, single
    ((1, 4), True)
    """
    y = np.asarray(values, float)
    single = y.ndim == 1
    th, yb = check_batch(theta_h, y[None] if single else y.T)
    return th, yb, single
