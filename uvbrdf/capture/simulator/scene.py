r"""Synthetic near-planar samples: a height field with relief and a map of library materials.

The simulator's ground truth for Hui et al. (ICCV 2017), Sec. 4-5: the paper scans "near-planar
(wrt depth) targets" and estimates per-pixel normals and SV-BRDFs (abundances of library
exemplars, Eq. 5).  A :class:`Scene` is such a target, defined on its own metric grid:

* ``height`` :math:`h(x, y)` in metres above the plane :math:`z = 0` (bumps, ridges, embossed
  lettering, a slight bow; amplitudes from a tenth of a millimetre to a few millimetres);
* ``normals`` :math:`\mathbf n \propto (-\partial_x h, -\partial_y h, 1)` from central finite
  differences of ``height`` at the sample resolution (:func:`normals_from_height`) -- the
  discrete surface's exact normals, so that integrating them gives ``height`` back up to the
  differencing scheme;
* ``abundances`` (H, W, M), non-negative and summing to 1 per pixel, over ``material_names``
  (rows of a library): regions of single materials plus smooth blends of two materials across
  gradient bands; ``labels`` is their arg-max.

Grid convention (shared with :mod:`uvbrdf.capture.printed_target.target` and
:class:`uvbrdf.capture.stack.AlignedStack`): the
sample is centred on the world origin, :math:`x` grows with the column, :math:`y` *decreases*
with the row (row 0 is the top edge, like a page), +z points towards the camera.  Pixel
``(i, j)`` has centre :math:`x = (j + \tfrac12)\,s - W s/2`, :math:`y = H s/2 - (i + \tfrac12)\,s`
with ``s = pixel_size``.

Scenes are made by :func:`make_scene` from named presets (:data:`SCENE_PRESETS`) and are
deterministic by seed.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.common.npzio import load_npz, save_npz
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.dictionary import Dictionary, Library
from uvbrdf.library.synthetic import TRAITS

__all__ = [
    "Scene",
    "SCENE_PRESETS",
    "make_scene",
    "default_scene",
    "normals_from_height",
    "pick_materials",
    "text_mask",
    "specularity",
]

SCENE_FORMAT = "uvbrdf-scene/1"
F32 = np.float32


# --------------------------------------------------------------------------------------------
# the data type
# --------------------------------------------------------------------------------------------
@dataclass
class Scene:
    """A near-planar sample: height field, normals and material abundances on a metric grid.

    Parameters
    ----------
    height : (H, W) float32
        Height above the plane z = 0, metres.
    normals : (H, W, 3) float32
        Unit normals (world frame, +z up).
    abundances : (H, W, M) float32
        Non-negative material weights summing to 1 per pixel.
    material_names : tuple of str
        The M library materials, in the order of the last axis of ``abundances``.
    pixel_size : float
        Metres per pixel (square pixels).
    name : str
        Preset name, for provenance.
    meta : dict
        JSON-serialisable parameters (seed, amplitudes, regions).

    Examples
    --------
    >>> h = np.zeros((4, 6), np.float32)
    >>> s = Scene(h, normals_from_height(h, 1e-3), np.ones((4, 6, 1), np.float32), ("a",), 1e-3)
    >>> s.shape, [round(v * 1000, 3) for v in s.size], s.labels.max()
    ((4, 6), [6.0, 4.0], np.int16(0))
    >>> np.round(s.world_points()[0, 0] * 1000, 3).tolist()
    [-2.5, 1.5, 0.0]
    """

    height: NDArray[np.float32]
    normals: NDArray[np.float32]
    abundances: NDArray[np.float32]
    material_names: tuple[str, ...]
    pixel_size: float
    name: str = "custom"
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.height = np.asarray(self.height, dtype=F32)
        self.normals = np.asarray(self.normals, dtype=F32)
        self.abundances = np.asarray(self.abundances, dtype=F32)
        self.material_names = tuple(str(n) for n in self.material_names)
        self.pixel_size = float(self.pixel_size)
        h, w = self.height.shape if self.height.ndim == 2 else (0, 0)
        if self.height.ndim != 2 or h < 2 or w < 2:
            raise UvbrdfError(f"Scene: height must be (H, W) with H, W >= 2, got "
                              f"{self.height.shape}")
        if self.normals.shape != (h, w, 3):
            raise UvbrdfError(f"Scene: normals {self.normals.shape} must be {(h, w, 3)}")
        m = len(self.material_names)
        if self.abundances.shape != (h, w, m):
            raise UvbrdfError(
                f"Scene: abundances {self.abundances.shape} must be {(h, w, m)} for materials "
                f"{list(self.material_names)}"
            )
        if not self.pixel_size > 0:
            raise UvbrdfError(f"Scene: pixel_size must be positive, got {self.pixel_size}")
        if m == 0 or len(set(self.material_names)) != m:
            raise UvbrdfError(f"Scene: need distinct material names, got "
                              f"{list(self.material_names)}")

    # -- shape and coordinates ----------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.height.shape[0]), int(self.height.shape[1]))

    @property
    def size(self) -> tuple[float, float]:
        """(width, height) of the sample in metres."""
        h, w = self.shape
        return (w * self.pixel_size, h * self.pixel_size)

    @property
    def labels(self) -> NDArray[np.int16]:
        """(H, W) index of the dominant material (arg-max of the abundances)."""
        return np.argmax(self.abundances, axis=-1).astype(np.int16)

    def xy(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World x (W,) of the columns and y (H,) of the rows of pixel centres (metres)."""
        h, w = self.shape
        s = self.pixel_size
        x = (np.arange(w) + 0.5) * s - w * s / 2
        y = h * s / 2 - (np.arange(h) + 0.5) * s
        return x, y

    def world_points(self) -> NDArray[np.float32]:
        """(H, W, 3) pixel centres on the plane z = 0 (what alignment gives)."""
        x, y = self.xy()
        xx, yy = np.meshgrid(x, y)
        return np.stack([xx, yy, np.zeros_like(xx)], axis=-1).astype(F32)

    def surface_points(self) -> NDArray[np.float64]:
        """(H, W, 3) true surface points (x, y, h(x, y)) in metres, float64."""
        p = self.world_points().astype(np.float64)
        p[..., 2] = self.height
        return p

    def contains(self, xy: NDArray[np.float64]) -> NDArray[np.bool_]:
        """True for world points (..., 2+) over the sample (inside its outer edge)."""
        w, h = self.size
        p = np.asarray(xy)
        return (np.abs(p[..., 0]) <= w / 2) & (np.abs(p[..., 1]) <= h / 2)

    # -- materials -----------------------------------------------------------------------------
    def table_rows(self, names: Sequence[str], source: str = "library") -> NDArray[np.int64]:
        """Row of each scene material in a library's ``names`` (UvbrdfError if one is absent)."""
        lookup = {str(n): i for i, n in enumerate(names)}
        missing = [n for n in self.material_names if n not in lookup]
        if missing:
            raise UvbrdfError(
                f"{source}: has no material {missing[0]!r} used by scene {self.name!r}; load the "
                "library the scene was made with"
            )
        return np.array([lookup[n] for n in self.material_names], dtype=np.int64)

    def abundances_for(self, names: Sequence[str]) -> NDArray[np.float32]:
        """Abundances (H, W, len(names)) in another material ordering (e.g. a whole library).

        Examples
        --------
        >>> s = _doc_scene()
        >>> a = s.abundances_for(["x"] + list(s.material_names))
        >>> a.shape[-1], float(a[..., 0].max()), bool(np.allclose(a.sum(-1), 1))
        (3, 0.0, True)
        """
        rows = self.table_rows(names, "names")
        out = np.zeros(self.shape + (len(names),), dtype=F32)
        out[..., rows] = self.abundances
        return out

    # -- I/O -----------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the scene to one ``.npz`` (temporary name, then rename)."""
        return save_npz(path, self.to_arrays())

    def to_arrays(self, prefix: str = "") -> dict[str, NDArray[Any]]:
        """The scene as a dict of arrays (keys optionally prefixed), for npz files."""
        return {
            prefix + "format": np.array(SCENE_FORMAT),
            prefix + "height": self.height,
            prefix + "normals": self.normals,
            prefix + "abundances": self.abundances,
            prefix + "material_names": np.array(self.material_names),
            prefix + "pixel_size": np.array(self.pixel_size),
            prefix + "name": np.array(self.name),
            prefix + "meta": np.array(json.dumps(self.meta)),
        }

    @classmethod
    def from_arrays(cls, d: Any, prefix: str = "", source: str = "scene") -> Scene:
        """Inverse of :meth:`to_arrays`."""
        try:
            fmt = str(d[prefix + "format"])
            if fmt != SCENE_FORMAT:
                raise UvbrdfError(f"{source}: not a scene (format {fmt!r}, expected "
                                  f"{SCENE_FORMAT!r})")
            return cls(
                height=d[prefix + "height"],
                normals=d[prefix + "normals"],
                abundances=d[prefix + "abundances"],
                material_names=tuple(str(n) for n in d[prefix + "material_names"]),
                pixel_size=float(d[prefix + "pixel_size"]),
                name=str(d[prefix + "name"]),
                meta=json.loads(str(d[prefix + "meta"])),
            )
        except KeyError as e:
            raise UvbrdfError(f"{source}: missing scene field {e}; rewrite the file") from e

    @classmethod
    def load(cls, path: str | Path) -> Scene:
        """Read a scene written by :meth:`save`."""
        return cls.from_arrays(load_npz(path, SCENE_FORMAT, "scene", "save the scene again"),
                               source=str(path))


# --------------------------------------------------------------------------------------------
# building blocks
# --------------------------------------------------------------------------------------------
def normals_from_height(height: NDArray[Any], pixel_size: float) -> NDArray[np.float32]:
    r"""Unit normals :math:`(-h_x, -h_y, 1)/\lVert\cdot\rVert` of a height field (H, W).

    Central differences inside, one-sided at the border (:func:`numpy.gradient`); rows run
    along :math:`-y` (the module's grid convention), so :math:`h_y = -\partial h/\partial i / s`.

    Examples
    --------
    >>> s = 1e-3
    >>> yy, xx = np.mgrid[0:5, 0:5] * s
    >>> n = normals_from_height(0.1 * xx, s)          # a plane rising along +x with slope 0.1
    >>> bool(np.allclose(n[2, 2], np.array([-0.1, 0, 1]) / np.hypot(0.1, 1)))
    True
    """
    h = np.asarray(height, dtype=np.float64)
    d_row, d_col = np.gradient(h, float(pixel_size))
    hx, hy = d_col, -d_row
    n = np.stack([-hx, -hy, np.ones_like(h)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n.astype(F32)


def text_mask(text: str, shape: tuple[int, int], height_frac: float = 0.45,
              thickness_frac: float = 0.12) -> NDArray[np.float32]:
    """A (H, W) mask in [0, 1] of ``text`` drawn centred with OpenCV's Hershey font.

    ``height_frac`` is the letter height as a fraction of H, ``thickness_frac`` the stroke
    width as a fraction of the letter height.  Drawn at 4x and area-averaged (antialiased).

    Examples
    --------
    >>> m = text_mask("UV", (40, 60))
    >>> m.shape, 0.05 < float(m.mean()) < 0.5, float(m[0, 0])
    ((40, 60), True, 0.0)
    """
    import cv2

    h, w = shape
    ss = 4
    big = np.zeros((h * ss, w * ss), dtype=np.uint8)
    font = cv2.FONT_HERSHEY_DUPLEX
    target_h = height_frac * h * ss
    (tw, th), _ = cv2.getTextSize(text, font, 1.0, 1)
    scale = target_h / max(th, 1)
    thick = max(1, int(round(thickness_frac * target_h)))
    (tw, th), base = cv2.getTextSize(text, font, scale, thick)
    if tw > 0.9 * w * ss:  # keep it inside the sample
        scale *= 0.9 * w * ss / tw
        thick = max(1, int(round(thick * 0.9 * w * ss / tw)))
        (tw, th), base = cv2.getTextSize(text, font, scale, thick)
    org = (int(round((w * ss - tw) / 2)), int(round((h * ss + th) / 2)))
    cv2.putText(big, text, org, font, scale, 255, thick, lineType=cv2.LINE_AA)
    small = cv2.resize(big.astype(np.float32) / 255.0, (w, h), interpolation=cv2.INTER_AREA)
    return np.clip(small, 0.0, 1.0).astype(F32)


def _smooth(a: NDArray[Any], sigma_px: float) -> NDArray[np.float64]:
    from scipy.ndimage import gaussian_filter

    if sigma_px <= 0:
        return np.asarray(a, dtype=np.float64)
    return gaussian_filter(np.asarray(a, dtype=np.float64), sigma_px, mode="nearest")


def _ramp(t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Smoothstep from 0 (t <= 0) to 1 (t >= 1)."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def specularity(library: Dictionary) -> NDArray[np.float64]:
    r"""Peak-to-diffuse ratio of each library material on the univariate slice.

    :math:`\bar\rho(\theta_h = 0) / \operatorname{median}_{40^\circ\le\theta_h\le 60^\circ}
    \bar\rho(\theta_h)` of the channel mean at :math:`\theta_d = \phi_d = 0`; unmeasured cells are
    ignored.  Used to choose a spread of materials (diffuse to shiny) for a scene.

    Examples
    --------
    >>> lib = _toy_library()
    >>> bool(specularity(lib)[1] > specularity(lib)[0])
    True
    """
    grid = library.grid
    uni = np.asarray(library.table)[:, grid.univariate_indices(), :].astype(np.float64)
    uni = np.where(uni >= 0, uni, np.nan).mean(axis=-1)  # (M, n_theta_h)
    th = grid.theta_h_nodes()
    band = (th >= np.radians(40)) & (th <= np.radians(60))
    if not band.any():
        band = th >= th[len(th) // 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        diffuse = np.nanmedian(uni[:, band], axis=1)
        peak = uni[:, 0]
        r = peak / np.maximum(diffuse, 1e-9)
    return np.nan_to_num(r, nan=1.0, posinf=1e9)


def pick_materials(library: Dictionary, n: int, rng: np.random.Generator,
                   materials: Sequence[str] | None = None) -> list[str]:
    """``n`` library materials spread from diffuse to shiny (sorted by :func:`specularity`).

    The materials are sorted by specularity and one is drawn (with ``rng``) from each of ``n``
    equal strata, so a scene gets a spread of behaviours.  An explicit ``materials`` list is
    validated against ``library.names`` and returned in the given order instead.

    Examples
    --------
    >>> lib = _toy_library()
    >>> pick_materials(lib, 2, np.random.default_rng(0))
    ['matte', 'shiny']
    """
    names = [str(x) for x in library.names]
    if materials is not None:
        mats = [str(m) for m in materials]
        bad = [m for m in mats if m not in names]
        if bad:
            raise UvbrdfError(f"materials: {bad[0]!r} is not in the library; choose from "
                              f"{names[:8]}{' ...' if len(names) > 8 else ''}")
        if len(mats) != n:
            raise UvbrdfError(f"materials: this scene preset needs {n} materials, got {len(mats)}")
        if len(set(mats)) != n:
            raise UvbrdfError(f"materials: names must be distinct, got {mats}")
        return mats
    if len(names) < n:
        raise UvbrdfError(f"library: the scene needs {n} materials but the library has "
                          f"{len(names)}; use a larger library")
    order = np.argsort(specularity(library), kind="stable")
    edges = np.linspace(0, len(order), n + 1)
    out = []
    for k in range(n):
        lo = int(np.floor(edges[k]))
        hi = max(lo + 1, int(np.floor(edges[k + 1])))
        out.append(names[order[int(rng.integers(lo, hi))]])
    return out


# --------------------------------------------------------------------------------------------
# presets
# --------------------------------------------------------------------------------------------
@dataclass
class _Canvas:
    """Coordinates of a scene grid during construction."""

    x: NDArray[np.float64]  # (H, W)
    y: NDArray[np.float64]
    w: float  # metres
    h: float
    ps: float
    rng: np.random.Generator

    @property
    def shape(self) -> tuple[int, int]:
        return self.x.shape


def _bow(c: _Canvas, sag: float, tilt_deg: float) -> NDArray[np.float64]:
    """A slight paraboloid bow (``sag`` metres at the corners) plus a small random tilt."""
    r2 = (c.x**2 + c.y**2) / ((c.w / 2) ** 2 + (c.h / 2) ** 2)
    az = c.rng.uniform(0, 2 * np.pi)
    t = np.tan(np.radians(tilt_deg))
    return sag * r2 + t * (np.cos(az) * c.x + np.sin(az) * c.y)


def _bumps(c: _Canvas, n: int, amp: tuple[float, float], sigma: tuple[float, float],
           mask: NDArray[np.float64] | None = None) -> tuple[NDArray[np.float64], list[dict]]:
    """Gaussian bumps and dents at random places (well inside the sample)."""
    out = np.zeros(c.shape)
    info = []
    for _ in range(n):
        s = c.rng.uniform(*sigma)
        a = c.rng.uniform(*amp) * (1 if c.rng.random() < 0.75 else -1)
        x0 = c.rng.uniform(-c.w / 2 + 2 * s, c.w / 2 - 2 * s)
        y0 = c.rng.uniform(-c.h / 2 + 2 * s, c.h / 2 - 2 * s)
        out += a * np.exp(-((c.x - x0) ** 2 + (c.y - y0) ** 2) / (2 * s * s))
        info.append({"x_mm": x0 * 1e3, "y_mm": y0 * 1e3, "sigma_mm": s * 1e3, "amp_mm": a * 1e3})
    if mask is not None:
        out *= mask
    return out, info


def _ridges(c: _Canvas, amp: float, period: float, angle: float,
            region: NDArray[np.float64]) -> NDArray[np.float64]:
    """Sinusoidal ridges of ``period`` metres along direction ``angle``, windowed by ``region``."""
    u = np.cos(angle) * c.x + np.sin(angle) * c.y
    return amp * 0.5 * (1 - np.cos(2 * np.pi * u / period)) * region


def _disc(c: _Canvas, x0: float, y0: float, r: float, soft: float) -> NDArray[np.float64]:
    d = np.hypot(c.x - x0, c.y - y0)
    return 1.0 - _ramp((d - r) / max(soft, 1e-12) + 0.5)


def _finish(c: _Canvas, name: str, height: NDArray[np.float64], weights: NDArray[np.float64],
            names: list[str], meta: dict[str, Any]) -> Scene:
    wsum = weights.sum(axis=-1, keepdims=True)
    ab = weights / np.maximum(wsum, 1e-12)
    h32 = height.astype(F32)
    return Scene(h32, normals_from_height(h32, c.ps), ab.astype(F32), tuple(names), c.ps,
                 name, meta)


def _preset_default(c: _Canvas, library: Dictionary, materials: Sequence[str] | None,
                    relief: float) -> Scene:
    """Four materials (two background regions blended across a band, shiny embossed "UV"
    letters, a bumpy disc) on a relief of bumps, ridges, lettering and a slight bow."""
    names = pick_materials(library, 4, c.rng, materials)
    # roles by specularity order of the picks: diffuse-most -> left background, shiniest -> text
    if materials is None:
        spec = dict(zip([str(n) for n in library.names], specularity(library), strict=True))
        names = sorted(names, key=lambda n: spec[n])
    left, disc_mat, right, letters = names[0], names[1], names[2], names[3]
    u = c.x / c.w + 0.5  # 0..1 across
    v = 0.5 - c.y / c.h  # 0..1 down
    band_c = c.rng.uniform(0.45, 0.6)
    band_w = 0.18
    w_right = _ramp((u - (band_c - band_w / 2)) / band_w)
    # the lettering occupies the lower-middle, the disc the upper-left
    tm = np.zeros(c.shape)
    hh, ww = c.shape
    r0, r1 = int(0.52 * hh), int(0.92 * hh)
    c0, c1 = int(0.12 * ww), int(0.88 * ww)
    tm[r0:r1, c0:c1] = text_mask("UV", (r1 - r0, c1 - c0), height_frac=0.75)
    sharp_text = tm
    text_soft = _smooth(sharp_text, 0.5e-3 / c.ps)
    dx, dy = -0.22 * c.w, 0.22 * c.h
    dr = 0.15 * min(c.w, c.h)
    disc = _disc(c, dx, dy, dr, 1.5 * c.ps)
    bg = 1.0 - np.clip(text_soft * 1.6, 0, 1)
    weights = np.zeros(c.shape + (4,))
    weights[..., 0] = bg * (1 - disc) * (1 - w_right)
    weights[..., 2] = bg * (1 - disc) * w_right
    weights[..., 1] = bg * disc
    weights[..., 3] = 1.0 - bg
    # relief
    a = relief
    text_h = 1.0e-3 * a * _smooth(sharp_text, 0.6e-3 / c.ps)
    bumps, info = _bumps(c, 6, (0.3e-3 * a, 1.2e-3 * a), (2.5e-3, 6e-3),
                         mask=1 - np.clip(_smooth(sharp_text, 3e-3 / c.ps) * 3, 0, 1))
    ridge_region = _ramp((v - 0.05) / 0.08) * _ramp((0.42 - v) / 0.08) * _ramp((u - 0.55) / 0.08)
    ridges = _ridges(c, 0.25e-3 * a, 5e-3, c.rng.uniform(0, np.pi), ridge_region)
    dome = 0.8e-3 * a * np.clip(1 - (np.hypot(c.x - dx, c.y - dy) / dr) ** 2, 0, None) ** 2
    height = _bow(c, 0.2e-3 * a, 0.15) + text_h + bumps + ridges + dome
    meta = {"relief": relief, "bumps": info, "blend_band_u": [band_c - band_w / 2,
                                                              band_c + band_w / 2],
            "roles": {"left": left, "disc": disc_mat, "right": right, "letters": letters}}
    return _finish(c, "default", height, weights, [left, disc_mat, right, letters], meta)


def _preset_flat_two(c: _Canvas, library: Dictionary, materials: Sequence[str] | None,
                     relief: float) -> Scene:
    """A flat sample: two materials, left and right halves blended across a central band."""
    names = pick_materials(library, 2, c.rng, materials)
    u = c.x / c.w + 0.5
    band_w = 0.2
    w1 = _ramp((u - (0.5 - band_w / 2)) / band_w)
    weights = np.stack([1 - w1, w1], axis=-1)
    meta = {"blend_band_u": [0.5 - band_w / 2, 0.5 + band_w / 2]}
    return _finish(c, "flat-two-materials", np.zeros(c.shape), weights, names, meta)


def _preset_flat(c: _Canvas, library: Dictionary, materials: Sequence[str] | None,
                 relief: float) -> Scene:
    """A flat sample of one material."""
    names = pick_materials(library, 1, c.rng, materials)
    return _finish(c, "flat", np.zeros(c.shape), np.ones(c.shape + (1,)), names, {})


def _preset_embossed(c: _Canvas, library: Dictionary, materials: Sequence[str] | None,
                     relief: float) -> Scene:
    """Embossed "UV" lettering (1.5 mm x relief) of one material on a background of another."""
    names = pick_materials(library, 2, c.rng, materials)
    tm = text_mask("UV", c.shape, height_frac=0.55)
    height = 1.5e-3 * relief * _smooth(tm, 0.7e-3 / c.ps)
    lw = np.clip(_smooth(tm, 0.4e-3 / c.ps) * 1.5, 0, 1)
    weights = np.stack([1 - lw, lw], axis=-1)
    return _finish(c, "embossed", height, weights, names, {"relief": relief, "text": "UV"})


def _preset_bumps(c: _Canvas, library: Dictionary, materials: Sequence[str] | None,
                  relief: float) -> Scene:
    """One material on Gaussian bumps and dents (0.5-2 mm x relief): a normal-recovery test."""
    names = pick_materials(library, 1, c.rng, materials)
    bumps, info = _bumps(c, 10, (0.5e-3 * relief, 2.0e-3 * relief), (3e-3, 8e-3))
    return _finish(c, "bumps", bumps, np.ones(c.shape + (1,)), names, {"bumps": info})


#: preset name -> (builder, number of materials, one-line description)
SCENE_PRESETS: dict[str, tuple[Callable[..., Scene], int, str]] = {
    "default": (_preset_default, 4, "4 materials, blend band, embossed 'UV', bumps, ridges"),
    "flat-two-materials": (_preset_flat_two, 2, "flat, two materials blended across a band"),
    "flat": (_preset_flat, 1, "flat, one material"),
    "embossed": (_preset_embossed, 2, "embossed 'UV' letters of a second material"),
    "bumps": (_preset_bumps, 1, "one material on Gaussian bumps and dents"),
}


def make_scene(
    preset: str,
    library: Dictionary,
    size_mm: float | tuple[float, float] = 100.0,
    resolution: int = 200,
    seed: int | np.random.Generator = 0,
    materials: Sequence[str] | None = None,
    relief: float = 1.0,
) -> Scene:
    """Build a named sample (see :data:`SCENE_PRESETS`), deterministic by seed.

    Parameters
    ----------
    preset : str
        A key of :data:`SCENE_PRESETS`.
    library : :class:`uvbrdf.library.core.Dictionary`
        ``names``, ``table`` (M, grid.size, 3) and ``grid`` (a
        :class:`uvbrdf.library.core.Library` or a :meth:`~uvbrdf.library.core.Library.subset`
        of one); materials are picked from it
        (:func:`pick_materials`) unless ``materials`` names them.
    size_mm : float or (float, float)
        Sample width (and height) in millimetres (default: the 100 mm target window).
    resolution : int
        Pixels along the width; the pixel size is ``width / resolution``.
    seed : int or Generator
    materials : sequence of str, optional
        Library materials to use, in the preset's role order.
    relief : float
        Scale of every height amplitude (0 gives a flat sample with the same materials).

    Examples
    --------
    >>> s = make_scene("embossed", _toy_library(), size_mm=40, resolution=80, seed=1)
    >>> s.shape, s.material_names, 1.0e-3 < float(s.height.max()) <= 1.5e-3
    ((80, 80), ('matte', 'shiny'), True)
    >>> try:
    ...     make_scene("nope", _toy_library())
    ... except UvbrdfError as e:
    ...     print(str(e)[:47])
    unknown scene preset 'nope'; choose one of ['bu
    """
    if preset not in SCENE_PRESETS:
        raise UvbrdfError(f"unknown scene preset {preset!r}; choose one of "
                          f"{sorted(SCENE_PRESETS)}")
    if isinstance(size_mm, (int, float, np.integer, np.floating)):
        wmm = hmm = float(size_mm)
    else:
        try:
            wmm, hmm = (float(v) for v in size_mm)
        except (TypeError, ValueError):
            raise UvbrdfError(f"size_mm must be a number or (width, height), got "
                              f"{size_mm!r}") from None
    if not (wmm > 0 and hmm > 0):
        raise UvbrdfError(f"size_mm must be positive, got {size_mm!r}")
    if int(resolution) != resolution or resolution < 8:
        raise UvbrdfError(f"resolution must be an integer >= 8 (pixels across), got "
                          f"{resolution!r}")
    if not relief >= 0:
        raise UvbrdfError(f"relief must be >= 0, got {relief}")
    for attr in ("names", "table", "grid"):
        if not hasattr(library, attr):
            raise UvbrdfError(f"library: expected an object with 'names', 'table' and 'grid' "
                              f"(uvbrdf.library.core.load_library), got {type(library).__name__}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    w, h = wmm / 1000.0, hmm / 1000.0
    nx = int(resolution)
    ps = w / nx
    ny = max(8, int(round(h / ps)))
    xs = (np.arange(nx) + 0.5) * ps - nx * ps / 2
    ys = ny * ps / 2 - (np.arange(ny) + 0.5) * ps
    xx, yy = np.meshgrid(xs, ys)
    canvas = _Canvas(xx, yy, nx * ps, ny * ps, ps, rng)
    build = SCENE_PRESETS[preset][0]
    scene = build(canvas, library, materials, float(relief))
    scene.meta.update({"preset": preset, "size_mm": [wmm, hmm], "resolution": nx,
                       "seed": seed if isinstance(seed, int) else None})
    return scene


def default_scene(library: Dictionary, size_mm: float | tuple[float, float] = 100.0,
                  resolution: int = 200, seed: int | np.random.Generator = 0,
                  **kwargs: Any) -> Scene:
    """The default sample: ``make_scene("default", ...)``.

    Examples
    --------
    >>> s = default_scene(_toy_library(4), size_mm=50, resolution=64)
    >>> len(s.material_names), s.shape, bool(np.allclose(s.abundances.sum(-1), 1, atol=1e-6))
    (4, (64, 64), True)
    """
    return make_scene("default", library, size_mm, resolution, seed, **kwargs)


# --------------------------------------------------------------------------------------------
# a tiny library for doctests (two or more analytic materials on a coarse grid)
# --------------------------------------------------------------------------------------------
def _toy_library(n: int = 2) -> Library:
    """A small library of analytic materials on a coarse grid (doctests only)."""
    from uvbrdf.brdf.grid import Grid
    from uvbrdf.brdf.models import CookTorrance, Lambert

    g = Grid(16, 8, 8)
    th, td, pd = g.angles()
    mats = {"matte": Lambert(albedo=(0.6, 0.5, 0.4)),
            "shiny": CookTorrance(rho_d=0.05, F0=0.6, m=0.15)}
    traits = [TRAITS[1], TRAITS[0]]
    extra = [("satin", CookTorrance(rho_d=0.1, F0=0.3, m=0.35), TRAITS[2]),
             ("blue", Lambert(albedo=(0.1, 0.2, 0.6)), TRAITS[1]),
             ("glossy", CookTorrance(0.02, 0.8, 0.1), TRAITS[2])]
    for name, m, trait in extra[: max(0, n - 2)]:
        mats[name] = m
        traits.append(trait)
    table = np.stack([m.eval_angles(th, td, pd) for m in mats.values()]).astype(np.float32)
    return Library(list(mats), table, g, traits, {"library": "toy"})


def _doc_scene() -> Scene:
    """A 16 x 16 two-material flat scene (used by doctests)."""
    return make_scene("flat-two-materials", _toy_library(), size_mm=16, resolution=16)
