r"""The aligned stack: every photo of a capture, rectified onto the sample plane.

This is the one object passed from capture/alignment to reconstruction (Hui et al. 2017, Sec. 4,
"Acquisition setup and calibration": "we align pixels across different images and find world
coordinates of all pixels. We now have a stack of intensity observations under known lighting and
viewing directions for each pixel").

World frame: the sample plane is z = 0, +z towards the camera, metres.  Photo ``q`` sees pixel
``p`` with linear intensity

.. math::
    I_p^q = \frac{E_q\, a_q(p)}{r_{pq}^2}\, \rho(\mathbf n_p, \mathbf l_p^q, \mathbf v_p^q)\,
            (\mathbf n_p\cdot\mathbf l_p^q),

where :math:`E_q` (``light_intensities``, RGB) folds flash power, exposure and gain,
:math:`r_{pq}` is the light-to-point distance and :math:`a_q(p) = \cos^k\alpha` the flash's angular
falloff about its axis (``light_axes``, exponent ``falloff_exponent``; 0 means isotropic).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.common.npzio import json_field, load_npz, save_npz
from uvbrdf.errors import UvbrdfError

__all__ = ["AlignedStack", "StackGeometry"]

STACK_FORMAT = "uvbrdf-aligned-stack/1"

#: arrays a stack file must hold
_REQUIRED = ("intensities", "valid", "world_points", "camera_positions", "light_positions",
             "light_intensities", "light_axes", "pixel_size", "falloff_exponent", "meta")


@dataclass
class StackGeometry:
    """Per photo and pixel light/view geometry of (a tile of) an :class:`AlignedStack`.

    All arrays are (Q, H, W, ...) float32: unit light and view directions in the world frame,
    distances in metres, and the irradiance factor :math:`E_q a_q(p) / r_{pq}^2` (Q, H, W, 3).
    """

    light_dirs: NDArray[np.float32]
    view_dirs: NDArray[np.float32]
    light_dist: NDArray[np.float32]
    view_dist: NDArray[np.float32]
    irradiance: NDArray[np.float32]


@dataclass
class AlignedStack:
    r"""Linear photos of a near-planar sample on a common metric grid, with known lights and views.

    Parameters
    ----------
    intensities : (Q, H, W, 3) float32
        Linear RGB, already divided by nothing: the raw linear sensor values of each photo,
        resampled onto the sample grid.
    valid : (Q, H, W) bool
        False where a pixel is outside the photo, saturated, in shadow or otherwise unusable.
    world_points : (H, W, 3) float32
        The 3-D point of each sample pixel on the plane z = 0 (metres).
    camera_positions, light_positions : (Q, 3) float64
        Camera centres and flash positions in the world frame (metres).
    light_intensities : (Q, 3) float64
        :math:`E_q` per photo and channel (see the module docstring).
    pixel_size : float
        Metres per sample pixel.
    light_axes : (Q, 3) float64, optional
        Unit flash axis per photo (the camera's optical axis); default straight down (-z).
    falloff_exponent : float
        Angular falloff exponent k of the flash, :math:`\cos^k` about its axis.
    meta : dict
        JSON-serialisable provenance: photo names, what was dropped and why, units, etc.

    Examples
    --------
    >>> q, h, w = 2, 3, 4
    >>> yy, xx = np.mgrid[0:h, 0:w] * 1e-3
    >>> pts = np.stack([xx, yy, np.zeros_like(xx)], -1)
    >>> s = AlignedStack(np.ones((q, h, w, 3)), np.ones((q, h, w), bool), pts,
    ...                  np.array([[0, 0, .3], [.05, 0, .3]]), np.array([[0, 0, .3], [.05, 0, .3]]),
    ...                  np.ones((q, 3)), 1e-3)
    >>> s.n_photos, s.shape
    (2, (3, 4))
    """

    intensities: NDArray[np.float32]
    valid: NDArray[np.bool_]
    world_points: NDArray[np.float32]
    camera_positions: NDArray[np.float64]
    light_positions: NDArray[np.float64]
    light_intensities: NDArray[np.float64]
    pixel_size: float
    light_axes: NDArray[np.float64] | None = None
    falloff_exponent: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.intensities = np.asarray(self.intensities, dtype=np.float32)
        self.valid = np.asarray(self.valid, dtype=bool)
        self.world_points = np.asarray(self.world_points, dtype=np.float32)
        self.camera_positions = np.asarray(self.camera_positions, dtype=np.float64)
        self.light_positions = np.asarray(self.light_positions, dtype=np.float64)
        li = np.asarray(self.light_intensities, dtype=np.float64)
        if li.ndim == 1:
            li = np.repeat(li[:, None], 3, axis=1)
        self.light_intensities = li
        if self.light_axes is None:
            self.light_axes = np.tile([0.0, 0.0, -1.0], (len(self.camera_positions), 1))
        self.light_axes = np.asarray(self.light_axes, dtype=np.float64)
        self.pixel_size = float(self.pixel_size)
        self.falloff_exponent = float(self.falloff_exponent)
        self.validate()

    # -- checks -------------------------------------------------------------------------------
    def validate(self, source: str = "AlignedStack") -> None:
        """Raise :class:`UvbrdfError` naming the first inconsistent field."""
        if self.intensities.ndim != 4 or self.intensities.shape[-1] != 3:
            raise UvbrdfError(
                f"{source}: intensities must be (photos, H, W, 3), got {self.intensities.shape}"
            )
        q, h, w, _ = self.intensities.shape
        if q == 0:
            raise UvbrdfError(f"{source}: the stack holds no photos; capture or keep more photos")
        expect = {
            "valid": (self.valid, (q, h, w)),
            "world_points": (self.world_points, (h, w, 3)),
            "camera_positions": (self.camera_positions, (q, 3)),
            "light_positions": (self.light_positions, (q, 3)),
            "light_intensities": (self.light_intensities, (q, 3)),
            "light_axes": (self.light_axes, (q, 3)),
        }
        for name, (arr, shape) in expect.items():
            if arr.shape != shape:
                raise UvbrdfError(f"{source}: {name} has shape {arr.shape}, expected {shape}")
        for name in ("camera_positions", "light_positions", "light_intensities", "world_points",
                     "light_axes"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise UvbrdfError(f"{source}: {name} contains NaN or infinite values")
        for name in ("camera_positions", "light_positions"):
            z = getattr(self, name)[:, 2]
            if np.any(z <= 0):
                k = int(np.flatnonzero(z <= 0)[0])
                raise UvbrdfError(
                    f"{source}: {name} of photo {k} is on or below the sample plane (z = "
                    f"{z[k]:.4g} m; the world frame has +z towards the camera): fix the "
                    "capture's positions or their sign")
        if np.any(self.light_intensities < 0):
            raise UvbrdfError(f"{source}: light_intensities must be >= 0")
        if not (self.pixel_size > 0 and np.isfinite(self.pixel_size)):
            raise UvbrdfError(f"{source}: pixel_size must be positive, got {self.pixel_size}")
        if not (np.isfinite(self.falloff_exponent) and self.falloff_exponent >= 0):
            raise UvbrdfError(f"{source}: falloff_exponent must be a finite number >= 0, got "
                              f"{self.falloff_exponent}")

    # -- shape ------------------------------------------------------------------------------
    @property
    def n_photos(self) -> int:
        return int(self.intensities.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.intensities.shape[1]), int(self.intensities.shape[2]))

    # -- geometry ---------------------------------------------------------------------------
    def geometry(
        self, rows: slice = slice(None), cols: slice = slice(None), photos: Any = slice(None)
    ) -> StackGeometry:
        """Light/view directions, distances and irradiance factors for a tile.

        Examples
        --------
        >>> # see the class example; geometry() of a 1 x 1 tile:
        >>> # s.geometry(slice(0, 1), slice(0, 1)).light_dirs.shape == (Q, 1, 1, 3)
        """
        p = self.world_points[rows, cols].astype(np.float64)[None]  # 1,h,w,3
        lp = self.light_positions[photos][:, None, None, :]
        cp = self.camera_positions[photos][:, None, None, :]
        lvec = lp - p
        vvec = cp - p
        ld = np.linalg.norm(lvec, axis=-1)
        vd = np.linalg.norm(vvec, axis=-1)
        l_dir = lvec / ld[..., None]
        v_dir = vvec / vd[..., None]
        axes = self.light_axes[photos][:, None, None, :]
        cos_a = np.clip(np.sum(-l_dir * axes, axis=-1), 0.0, 1.0)
        fall = cos_a ** self.falloff_exponent if self.falloff_exponent else np.ones_like(cos_a)
        e = self.light_intensities[photos][:, None, None, :]
        irr = e * (fall / ld**2)[..., None]
        f32 = np.float32
        return StackGeometry(l_dir.astype(f32), v_dir.astype(f32), ld.astype(f32),
                             vd.astype(f32), irr.astype(f32))

    # -- I/O --------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the stack to one ``.npz`` file (written to a temporary name, then renamed)."""
        return save_npz(path, {
            "intensities": self.intensities,
            "valid": self.valid,
            "world_points": self.world_points,
            "camera_positions": self.camera_positions,
            "light_positions": self.light_positions,
            "light_intensities": self.light_intensities,
            "light_axes": self.light_axes,
            "pixel_size": np.array(self.pixel_size),
            "falloff_exponent": np.array(self.falloff_exponent),
            "meta": np.array(json.dumps(self.meta)),
        }, fmt=STACK_FORMAT)

    @classmethod
    def load(cls, path: str | Path) -> AlignedStack:
        """Read a stack written by :meth:`save`, with a clear error for anything else."""
        fix = "re-create it with `uvbrdf align` (or `uvbrdf simulate --rectified`)"
        data = load_npz(path, STACK_FORMAT, "aligned stack", fix, required=_REQUIRED)
        meta = json_field(data, "meta", path, fix)
        if not isinstance(meta, dict):
            raise UvbrdfError(f"{path}: 'meta' must be a JSON object; {fix}")
        for name in ("intensities", "valid", "world_points", "camera_positions",
                     "light_positions", "light_intensities", "light_axes"):
            kind = data[name].dtype.kind
            if kind not in ("b" if name == "valid" else "fiu"):
                raise UvbrdfError(f"{path}: {name} has dtype {data[name].dtype}, expected "
                                  f"{'bool' if name == 'valid' else 'numbers'}; {fix}")
        try:
            pixel_size = float(data["pixel_size"])
            falloff = float(data["falloff_exponent"])
        except (TypeError, ValueError):
            raise UvbrdfError(f"{path}: pixel_size and falloff_exponent must be single numbers; "
                              f"{fix}") from None
        try:
            stack = cls.__new__(cls)
            stack.intensities = np.asarray(data["intensities"], np.float32)
            stack.valid = np.asarray(data["valid"], bool)
            stack.world_points = np.asarray(data["world_points"], np.float32)
            stack.camera_positions = np.asarray(data["camera_positions"], np.float64)
            stack.light_positions = np.asarray(data["light_positions"], np.float64)
            stack.light_intensities = np.asarray(data["light_intensities"], np.float64)
            stack.light_axes = np.asarray(data["light_axes"], np.float64)
            stack.pixel_size, stack.falloff_exponent, stack.meta = pixel_size, falloff, meta
            stack.validate(str(path))
        except UvbrdfError as e:
            raise UvbrdfError(f"{e}; {fix}") from None
        ok = stack.valid[..., None] & ~np.isfinite(stack.intensities)
        if ok.any():
            raise UvbrdfError(f"{path}: {int(ok.any(-1).sum())} valid pixel(s) have NaN or "
                              f"infinite intensities (mark them invalid); {fix}")
        return stack
