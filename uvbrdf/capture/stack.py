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
falloff about its axis (``light_axes``, exponent ``falloff_exponent``; 0 means isotropic): the
model of :mod:`uvbrdf.capture.image_formation`, which :meth:`AlignedStack.geometry` evaluates.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.geometry import CaptureGeometry, HoldsCaptureGeometry
from uvbrdf.capture.image_formation import LightViewGeometry
from uvbrdf.common.npzio import json_field, load_npz, save_npz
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

#: arrays a stack file must hold
_REQUIRED = ("intensities", "valid", "world_points", "camera_positions", "light_positions",
             "light_intensities", "light_axes", "pixel_size", "falloff_exponent", "meta")


#: The per photo and pixel light/view geometry of (a tile of) an :class:`AlignedStack`
#: (:class:`uvbrdf.capture.image_formation.LightViewGeometry`, arrays (Q, H, W, ...)).
StackGeometry = LightViewGeometry


#: The geometry fields of a stack, readable (and given to the constructor) as before they moved
#: into :class:`~uvbrdf.capture.geometry.CaptureGeometry`.
_GEOMETRY_ARGS = ("world_points", "camera_positions", "light_positions", "light_intensities",
                  "pixel_size", "light_axes", "falloff_exponent")


@dataclass(init=False)
class AlignedStack(HoldsCaptureGeometry):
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
    capture_geometry : CaptureGeometry, optional
        The geometry as one object (instead of, or updated by, the seven fields above).

    The seven geometry fields live in one :class:`~uvbrdf.capture.geometry.CaptureGeometry`
    (``stack.capture_geometry``, shared with the reconstruction); they stay readable as
    attributes, and ``dataclasses.replace(stack, world_points=...)`` updates them.

    Examples
    --------
    >>> q, h, w = 2, 3, 4
    >>> yy, xx = np.mgrid[0:h, 0:w] * 1e-3
    >>> pts = np.stack([xx, yy, np.zeros_like(xx)], -1)
    >>> s = AlignedStack(np.ones((q, h, w, 3)), np.ones((q, h, w), bool), pts,
    ...                  np.array([[0, 0, .3], [.05, 0, .3]]), np.array([[0, 0, .3], [.05, 0, .3]]),
    ...                  np.ones((q, 3)), 1e-3)
    >>> s.n_photos, s.shape, s.capture_geometry.n_photos
    (2, (3, 4), 2)
    >>> s2 = AlignedStack(s.intensities[:1], s.valid[:1],
    ...                   capture_geometry=s.capture_geometry.photos([0]))
    >>> s2.camera_positions.tolist()
    [[0.0, 0.0, 0.3]]
    """

    intensities: NDArray[np.float32]
    valid: NDArray[np.bool_]
    capture_geometry: CaptureGeometry
    meta: dict[str, Any] = field(default_factory=dict)

    def __init__(
        self,
        intensities: ArrayLike,
        valid: ArrayLike,
        world_points: ArrayLike | None = None,
        camera_positions: ArrayLike | None = None,
        light_positions: ArrayLike | None = None,
        light_intensities: ArrayLike | None = None,
        pixel_size: float | None = None,
        light_axes: ArrayLike | None = None,
        falloff_exponent: float | None = None,
        meta: dict[str, Any] | None = None,
        *,
        capture_geometry: CaptureGeometry | None = None,
    ) -> None:
        args = dict(world_points=world_points, camera_positions=camera_positions,
                    light_positions=light_positions, light_intensities=light_intensities,
                    pixel_size=pixel_size, light_axes=light_axes,
                    falloff_exponent=falloff_exponent)
        given: dict[str, Any] = {k: v for k, v in args.items() if v is not None}
        if capture_geometry is None:
            missing = [k for k in _GEOMETRY_ARGS[:5] if k not in given]
            if missing:
                raise UvbrdfError(f"AlignedStack: {', '.join(missing)} missing; pass them or a "
                                  "capture_geometry")
            capture_geometry = CaptureGeometry(**given)
        elif given:
            capture_geometry = replace(capture_geometry, **given)
        self.intensities = np.asarray(intensities, dtype=np.float32)
        self.valid = np.asarray(valid, dtype=bool)
        self.capture_geometry = capture_geometry
        self.meta = {} if meta is None else meta
        self.validate()

    # the capture geometry's fields are attributes (HoldsCaptureGeometry)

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
        if self.valid.shape != (q, h, w):
            raise UvbrdfError(f"{source}: valid has shape {self.valid.shape}, expected "
                              f"{(q, h, w)}")
        self.capture_geometry.validate(source, n_photos=q, shape=(h, w))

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
        """Light/view directions, distances and irradiance factors :math:`E_q a_q(p)/r_{pq}^2`
        of a tile, (Q, h, w, ...) float32 (:meth:`CaptureGeometry.light_view`, the model of
        :func:`uvbrdf.capture.image_formation.light_view_geometry` at the plane points).

        Examples
        --------
        >>> pts = np.zeros((1, 1, 3))
        >>> s = AlignedStack(np.ones((1, 1, 1, 3)), np.ones((1, 1, 1), bool), pts,
        ...                  [[0, 0, 0.5]], [[0, 0, 0.5]], [[1.0, 1.0, 1.0]], 1e-3)
        >>> g = s.geometry(slice(0, 1), slice(0, 1))
        >>> g.light_dirs.shape, float(g.irradiance[0, 0, 0, 0])
        ((1, 1, 1, 3), 4.0)
        """
        return self.capture_geometry.light_view(rows, cols, photos)

    # -- I/O --------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write the stack to one ``.npz`` file (written to a temporary name, then renamed)."""
        return save_npz(path, {
            "intensities": self.intensities,
            "valid": self.valid,
            **self.capture_geometry.to_arrays(),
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
            float(data["pixel_size"]), float(data["falloff_exponent"])
        except (TypeError, ValueError):
            raise UvbrdfError(f"{path}: pixel_size and falloff_exponent must be single numbers; "
                              f"{fix}") from None
        try:
            stack = cls.__new__(cls)
            stack.intensities = np.asarray(data["intensities"], np.float32)
            stack.valid = np.asarray(data["valid"], bool)
            stack.capture_geometry = CaptureGeometry.from_arrays(data)
            stack.meta = meta
            stack.validate(str(path))
        except UvbrdfError as e:
            msg = str(e) if str(path) in str(e) else f"{path}: {e}"
            raise UvbrdfError(f"{msg}; {fix}") from None
        ok = stack.valid[..., None] & ~np.isfinite(stack.intensities)
        if ok.any():
            raise UvbrdfError(f"{path}: {int(ok.any(-1).sum())} valid pixel(s) have NaN or "
                              f"infinite intensities (mark them invalid); {fix}")
        return stack


# ------------------------------------------------------------------------------------------------
# stack operations (sub-stacks of pixels or photos, capture-wide queries)
# ------------------------------------------------------------------------------------------------
def crop_stack(stack: AlignedStack, rows: slice, cols: slice) -> AlignedStack:
    """A sub-stack of pixel rows/cols (all photos).

    Examples
    --------
    >>> s = AlignedStack(np.ones((1, 4, 5, 3)), np.ones((1, 4, 5), bool), np.zeros((4, 5, 3)),
    ...                  [[0, 0, 0.3]], [[0, 0, 0.3]], [1.0], 1e-3)
    >>> crop_stack(s, slice(0, 2), slice(1, 4)).shape
    (2, 3)
    """
    return AlignedStack(stack.intensities[:, rows, cols], stack.valid[:, rows, cols],
                        meta=dict(stack.meta),
                        capture_geometry=stack.capture_geometry.crop(rows, cols))


def pixel_sample(stack: AlignedStack, rows: NDArray[np.int64], cols: NDArray[np.int64]
                 ) -> AlignedStack:
    """A 1 x N stack of scattered pixels (all photos), for per-pixel work on a sample."""
    geo = replace(stack.capture_geometry, world_points=stack.world_points[rows, cols][None])
    return AlignedStack(stack.intensities[:, rows, cols][:, None],
                        stack.valid[:, rows, cols][:, None], meta=dict(stack.meta),
                        capture_geometry=geo)


def photo_subset(stack: AlignedStack, photos: Sequence[int] | NDArray[np.int64]) -> AlignedStack:
    """A stack with only some photos (e.g. the training photos of a held-out test)."""
    p = np.asarray(photos, dtype=np.int64)
    if p.size == 0:
        raise UvbrdfError("photo_subset: no photos selected")
    if p.min() < 0 or p.max() >= stack.n_photos:
        raise UvbrdfError(f"photo_subset: photo indices must lie in 0..{stack.n_photos - 1}")
    return AlignedStack(stack.intensities[p], stack.valid[p], meta=dict(stack.meta),
                        capture_geometry=stack.capture_geometry.photos(p))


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


class HasMeta(Protocol):
    """Anything with a capture's ``meta`` dictionary (an aligned stack, a chunked one)."""

    @property
    def meta(self) -> Mapping[str, Any] | None: ...


def is_calibrated(stack: HasMeta, override: bool | None = None) -> bool:
    """Whether the stack's light intensities are absolute (radiometrically calibrated).

    ``override`` wins; else ``stack.meta["radiometrically_calibrated"]`` (bool) or
    ``stack.meta["radiometric_calibration"]`` (``"calibrated"`` / ``"absolute"`` vs anything
    else); else False when ``stack.meta["light_intensity_known"]`` is False (a rectified capture
    without ``light_intensity``); default True.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> is_calibrated(SimpleNamespace(meta={"light_intensity_known": False}))
    False
    """
    if override is not None:
        return bool(override)
    m = stack.meta or {}
    if "radiometrically_calibrated" in m:
        return bool(m["radiometrically_calibrated"])
    if "radiometric_calibration" in m:
        v = m["radiometric_calibration"]
        return bool(v) if isinstance(v, bool) else str(v).lower() in ("calibrated", "absolute")
    if m.get("light_intensity_known") is False:
        return False
    return True
