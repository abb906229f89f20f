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
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.common.npzio import load_npz, save_npz
from uvbrdf.errors import UvbrdfError

__all__ = [
    "AlignedStack",
    "StackGeometry",
    "capture_theta_d_max",
    "crop_stack",
    "is_calibrated",
    "photo_subset",
    "pixel_sample",
]

STACK_FORMAT = "uvbrdf-aligned-stack/1"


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
        for name in ("camera_positions", "light_positions", "light_intensities", "world_points"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise UvbrdfError(f"{source}: {name} contains NaN or infinite values")
        if not self.pixel_size > 0:
            raise UvbrdfError(f"{source}: pixel_size must be positive, got {self.pixel_size}")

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
        data = load_npz(path, STACK_FORMAT, "aligned stack", "run `uvbrdf align` first")
        return cls(
            intensities=data["intensities"],
            valid=data["valid"],
            world_points=data["world_points"],
            camera_positions=data["camera_positions"],
            light_positions=data["light_positions"],
            light_intensities=data["light_intensities"],
            light_axes=data["light_axes"],
            pixel_size=float(data["pixel_size"]),
            falloff_exponent=float(data["falloff_exponent"]),
            meta=json.loads(str(data["meta"])),
        )


# ------------------------------------------------------------------------------------------------
# stack operations (sub-stacks of pixels or photos, capture-wide queries)
# ------------------------------------------------------------------------------------------------
def crop_stack(stack: AlignedStack, rows: slice, cols: slice) -> AlignedStack:
    """A sub-stack of pixel rows/cols (all photos).

    Examples
    --------
    >>> # crop_stack(stack, slice(0, 16), slice(8, 24)).shape == (16, 16)
    """
    return AlignedStack(stack.intensities[:, rows, cols], stack.valid[:, rows, cols],
                        stack.world_points[rows, cols], stack.camera_positions,
                        stack.light_positions, stack.light_intensities, stack.pixel_size,
                        stack.light_axes, stack.falloff_exponent, dict(stack.meta))


def pixel_sample(stack: AlignedStack, rows: NDArray[np.int64], cols: NDArray[np.int64]
                 ) -> AlignedStack:
    """A 1 x N stack of scattered pixels (all photos), for per-pixel work on a sample."""
    return AlignedStack(stack.intensities[:, rows, cols][:, None],
                        stack.valid[:, rows, cols][:, None], stack.world_points[rows, cols][None],
                        stack.camera_positions, stack.light_positions, stack.light_intensities,
                        stack.pixel_size, stack.light_axes, stack.falloff_exponent,
                        dict(stack.meta))


def photo_subset(stack: AlignedStack, photos: Sequence[int] | NDArray[np.int64]) -> AlignedStack:
    """A stack with only some photos (e.g. the training photos of a held-out test)."""
    p = np.asarray(photos, dtype=np.int64)
    if p.size == 0:
        raise UvbrdfError("photo_subset: no photos selected")
    if p.min() < 0 or p.max() >= stack.n_photos:
        raise UvbrdfError(f"photo_subset: photo indices must lie in 0..{stack.n_photos - 1}")
    return AlignedStack(stack.intensities[p], stack.valid[p], stack.world_points,
                        stack.camera_positions[p], stack.light_positions[p],
                        stack.light_intensities[p], stack.pixel_size, stack.light_axes[p],
                        stack.falloff_exponent, dict(stack.meta))


def capture_theta_d_max(stack: AlignedStack) -> float:
    """Largest theta_d (half the light-view angle) over all photos and the sample's corners."""
    h, w = stack.shape
    pts = stack.world_points[[0, 0, h - 1, h - 1, h // 2], [0, w - 1, 0, w - 1, w // 2]]
    lv = stack.light_positions[:, None] - pts[None]
    vv = stack.camera_positions[:, None] - pts[None]
    lv /= np.linalg.norm(lv, axis=-1, keepdims=True)
    vv /= np.linalg.norm(vv, axis=-1, keepdims=True)
    td = np.arctan2(np.linalg.norm(lv - vv, axis=-1), np.linalg.norm(lv + vv, axis=-1))
    return float(td.max())


def is_calibrated(stack: AlignedStack, override: bool | None = None) -> bool:
    """Whether the stack's light intensities are absolute (radiometrically calibrated).

    ``override`` wins; else ``stack.meta["radiometrically_calibrated"]`` (bool) or
    ``stack.meta["radiometric_calibration"]`` (``"calibrated"`` / ``"absolute"`` vs anything
    else); default True.
    """
    if override is not None:
        return bool(override)
    m = stack.meta or {}
    if "radiometrically_calibrated" in m:
        return bool(m["radiometrically_calibrated"])
    if "radiometric_calibration" in m:
        v = m["radiometric_calibration"]
        return bool(v) if isinstance(v, bool) else str(v).lower() in ("calibrated", "absolute")
    return True
