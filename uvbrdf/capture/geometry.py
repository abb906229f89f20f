r"""The geometry of a capture, held once by the aligned stack and by the reconstruction.

Hui et al. (ICCV 2017), Sec. 4, "Acquisition setup and calibration": after the alignment every
pixel has a world point and every photo a known camera and flash.  :class:`CaptureGeometry`
holds exactly that: the sample's world points (the plane z = 0, metres) and pixel size, per photo
the camera centre, flash position, flash axis and light intensity :math:`E_q`, the flash's
angular falloff exponent :math:`k`, and the global flash scale that the reconstruction estimates
when the capture is not radiometrically calibrated.  Both
:class:`~uvbrdf.capture.stack.AlignedStack` and :class:`~uvbrdf.svbrdf.result.Reconstruction`
hold one; sub-stacks, photo subsets and the result's geometry are made from it by its methods
(:meth:`CaptureGeometry.photos`, :meth:`CaptureGeometry.crop`,
:meth:`CaptureGeometry.with_flash_scale`), and the light/view geometry of its pixels is
:meth:`CaptureGeometry.light_view` (the model of :mod:`uvbrdf.capture.image_formation`).

The flash scale: :math:`E_q` of an uncalibrated capture is known only up to one RGB factor
:math:`s` (flash power, white balance) that the reconstruction estimates.
``light_intensities`` are always what the image formation uses (:math:`s\,E_q` once a scale is
applied) and ``flash_scale`` records the factor they include (ones for a capture);
:meth:`CaptureGeometry.with_flash_scale` applies one, so nobody multiplies it in by hand.  On
disk the geometry keeps the keys of the files written before it existed (the flash scale of a
reconstruction is in its ``meta``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.image_formation import LightViewGeometry, light_view_geometry
from uvbrdf.errors import UvbrdfError

__all__ = ["CaptureGeometry", "GEOMETRY_FIELDS", "HoldsCaptureGeometry"]

#: The fields of a :class:`CaptureGeometry` stored on disk, in order (the keys of the files
#: written before it existed).
GEOMETRY_FIELDS: tuple[str, ...] = (
    "world_points", "camera_positions", "light_positions", "light_intensities", "pixel_size",
    "light_axes", "falloff_exponent",
)


@dataclass
class CaptureGeometry:
    r"""World points, cameras, flashes and light intensities of a capture (metres, radians).

    Parameters
    ----------
    world_points : (H, W, 3) float32
        The 3-D point of each sample pixel (the plane z = 0, +z towards the camera).
    camera_positions, light_positions : (Q, 3) float64
        Camera centres and flash positions in the world frame.
    light_intensities : (Q, 3) or (Q,) float64
        :math:`E_q` per photo (and channel), as the image formation uses it (including
        ``flash_scale``).
    pixel_size : float
        Metres per sample pixel.
    light_axes : (Q, 3) float64, optional
        Unit flash axis per photo (the camera's optical axis); default straight down (-z).
    falloff_exponent : float
        k of the flash's :math:`\cos^k` falloff about its axis (0 = isotropic).
    flash_scale : (3,) float64, optional
        The global RGB factor estimated by the reconstruction that ``light_intensities``
        include (default ones: the capture's own values).

    Examples
    --------
    >>> yy, xx = np.mgrid[0:2, 0:3] * 1e-3
    >>> g = CaptureGeometry(np.stack([xx, yy, 0 * xx], -1), [[0, 0, .3], [.05, 0, .3]],
    ...                     [[0, 0, .3], [.05, 0, .3]], [1.0, 2.0], 1e-3)
    >>> g.n_photos, g.shape, g.light_intensities[1].tolist()
    (2, (2, 3), [2.0, 2.0, 2.0])
    >>> g.photos([1]).n_photos, g.crop(slice(0, 1), slice(0, 2)).shape
    (1, (1, 2))
    >>> s = g.with_flash_scale([2.0, 1.0, 0.5])
    >>> s.light_intensities[0].tolist(), s.capture_light_intensities[0].tolist()
    ([2.0, 1.0, 0.5], [1.0, 1.0, 1.0])
    """

    world_points: NDArray[np.float32]
    camera_positions: NDArray[np.float64]
    light_positions: NDArray[np.float64]
    light_intensities: NDArray[np.float64]
    pixel_size: float
    light_axes: NDArray[np.float64] | None = None
    falloff_exponent: float = 0.0
    flash_scale: NDArray[np.float64] | None = field(default=None)

    def __post_init__(self) -> None:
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
        fs = np.ones(3) if self.flash_scale is None else self.flash_scale
        self.flash_scale = np.broadcast_to(np.asarray(fs, dtype=np.float64), (3,)).copy()

    # -- checks -------------------------------------------------------------------------------
    def validate(self, source: str = "CaptureGeometry", n_photos: int | None = None,
                 shape: tuple[int, int] | None = None) -> None:
        """Raise :class:`UvbrdfError` naming the first inconsistent field.

        ``n_photos`` and ``shape`` (H, W), when given, are what the holder's images need.

        Examples
        --------
        >>> g = CaptureGeometry(np.zeros((1, 1, 3)), [[0, 0, 1.0]], [[0, 0, 1.0]], [1.0], 1e-3)
        >>> g.validate("stack", n_photos=2)
        Traceback (most recent call last):
        ...
        uvbrdf.errors.UvbrdfError: stack: camera_positions has shape (1, 3), expected (2, 3)
        """
        q = self.n_photos if n_photos is None else int(n_photos)
        h, w = self.world_points.shape[:2] if shape is None else shape
        expect: dict[str, tuple[NDArray[Any] | None, tuple[int, ...]]] = {
            "world_points": (self.world_points, (h, w, 3)),
            "camera_positions": (self.camera_positions, (q, 3)),
            "light_positions": (self.light_positions, (q, 3)),
            "light_intensities": (self.light_intensities, (q, 3)),
            "light_axes": (self.light_axes, (q, 3)),
        }
        for name, (arr, shp) in expect.items():
            if arr is None or arr.shape != shp:
                got = None if arr is None else arr.shape
                raise UvbrdfError(f"{source}: {name} has shape {got}, expected {shp}")
        for name in ("camera_positions", "light_positions", "light_intensities", "world_points",
                     "light_axes", "flash_scale"):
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

    # -- shape --------------------------------------------------------------------------------
    @property
    def n_photos(self) -> int:
        """Number of photos Q."""
        return int(self.camera_positions.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the sample grid."""
        return (int(self.world_points.shape[0]), int(self.world_points.shape[1]))

    @property
    def capture_light_intensities(self) -> NDArray[np.float64]:
        r""":math:`E_q` (Q, 3) without the flash scale: the capture's own values."""
        assert self.flash_scale is not None
        return self.light_intensities / self.flash_scale[None, :]

    # -- derived geometries -------------------------------------------------------------------
    def photos(self, index: Sequence[int] | NDArray[np.int64] | slice) -> CaptureGeometry:
        """The geometry of some photos (all pixels)."""
        assert self.light_axes is not None
        return replace(self, camera_positions=self.camera_positions[index],
                       light_positions=self.light_positions[index],
                       light_intensities=self.light_intensities[index],
                       light_axes=self.light_axes[index])

    def crop(self, rows: Any, cols: Any) -> CaptureGeometry:
        """The geometry of a sub-grid of pixels (``world_points[rows, cols]``; all photos)."""
        return replace(self, world_points=self.world_points[rows, cols])

    def with_flash_scale(self, scale: ArrayLike) -> CaptureGeometry:
        """The same geometry with the light intensities (and the recorded flash scale)
        multiplied by ``scale`` (3,) or a scalar."""
        assert self.flash_scale is not None
        s = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,))
        return replace(self, light_intensities=self.light_intensities * s[None, :],
                       flash_scale=self.flash_scale * s)

    def light_view(self, rows: Any = slice(None), cols: Any = slice(None),
                   photos: Any = slice(None)) -> LightViewGeometry:
        r"""Light/view directions, distances and irradiance factors :math:`E_q a_q/r^2` of a
        tile (Q, h, w, ...), :func:`uvbrdf.capture.image_formation.light_view_geometry`.

        Examples
        --------
        >>> g = CaptureGeometry(np.zeros((1, 1, 3)), [[0, 0, 0.5]], [[0, 0, 0.5]], [1.0], 1e-3)
        >>> float(g.light_view().irradiance[0, 0, 0, 0])
        4.0
        """
        assert self.light_axes is not None
        return light_view_geometry(self.world_points[rows, cols], self.camera_positions[photos],
                                   self.light_positions[photos], self.light_intensities[photos],
                                   self.light_axes[photos], self.falloff_exponent)

    # -- I/O ----------------------------------------------------------------------------------
    def to_arrays(self) -> dict[str, NDArray[Any]]:
        """The fields of :data:`GEOMETRY_FIELDS` as arrays, for an ``.npz`` (the flash scale is
        not among them: the light intensities include it)."""
        return {name: np.asarray(getattr(self, name)) for name in GEOMETRY_FIELDS}

    @classmethod
    def from_arrays(cls, data: Any, flash_scale: ArrayLike | None = None) -> CaptureGeometry:
        """Read the fields written by :meth:`to_arrays`; ``flash_scale`` is the factor the
        stored light intensities include, when the holder recorded it (default ones)."""
        return cls(world_points=data["world_points"], camera_positions=data["camera_positions"],
                   light_positions=data["light_positions"],
                   light_intensities=data["light_intensities"],
                   pixel_size=float(data["pixel_size"]), light_axes=data["light_axes"],
                   falloff_exponent=float(data["falloff_exponent"]),
                   flash_scale=None if flash_scale is None else np.asarray(flash_scale))


class HoldsCaptureGeometry:
    """The fields of a held :class:`CaptureGeometry` (``self.capture_geometry``) as read-only
    attributes: what :class:`~uvbrdf.capture.stack.AlignedStack` and
    :class:`~uvbrdf.svbrdf.result.Reconstruction` share, written once.

    Examples
    --------
    >>> class Holder(HoldsCaptureGeometry):
    ...     def __init__(self, g):
    ...         self.capture_geometry = g
    >>> g = CaptureGeometry(np.zeros((1, 1, 3)), [[0, 0, 1.0]], [[0, 0, 1.0]], [1.0], 1e-3)
    >>> Holder(g).pixel_size, Holder(g).camera_positions.shape
    (0.001, (1, 3))
    """

    capture_geometry: CaptureGeometry

    @property
    def world_points(self) -> NDArray[np.float32]:
        """(H, W, 3) world point of each pixel (metres)."""
        return self.capture_geometry.world_points

    @property
    def pixel_size(self) -> float:
        """Metres per sample pixel."""
        return self.capture_geometry.pixel_size

    @property
    def camera_positions(self) -> NDArray[np.float64]:
        """(Q, 3) camera centres of the capture (metres)."""
        return self.capture_geometry.camera_positions

    @property
    def light_positions(self) -> NDArray[np.float64]:
        """(Q, 3) flash positions of the capture (metres)."""
        return self.capture_geometry.light_positions

    @property
    def light_intensities(self) -> NDArray[np.float64]:
        r"""(Q, 3) :math:`E_q` per photo and channel (for a reconstruction: times its estimated
        flash scale)."""
        return self.capture_geometry.light_intensities

    @property
    def light_axes(self) -> NDArray[np.float64]:
        """(Q, 3) unit flash axes."""
        assert self.capture_geometry.light_axes is not None
        return self.capture_geometry.light_axes

    @property
    def falloff_exponent(self) -> float:
        r"""k of the flash's :math:`\cos^k` falloff."""
        return self.capture_geometry.falloff_exponent
