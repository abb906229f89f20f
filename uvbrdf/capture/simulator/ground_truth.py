r"""The simulator's ground truth: everything a simulated capture knows and a real one does not.

:class:`GroundTruth` holds the sample (:class:`~uvbrdf.capture.simulator.scene.Scene`: true normals,
heights, materials and abundances), the true camera poses, flash positions, axes and
intensities, exposures, intrinsics and the novel-lighting images, in one ``.npz``.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.capture.simulator.scene import Scene
from uvbrdf.common.npzio import load_npz, save_npz
from uvbrdf.errors import UvbrdfError

__all__ = ["GroundTruth", "GT_FORMAT"]

GT_FORMAT = "uvbrdf-ground-truth/1"
F32 = np.float32


@dataclass
class GroundTruth:
    """Everything the simulator knows: the sample, the poses, the camera, the flash and
    held-out renderings under novel lighting.

    The sample's arrays are those of :attr:`scene` (:class:`uvbrdf.capture.simulator.scene.Scene`)
    and are also
    exposed directly: :attr:`normals` (H, W, 3), :attr:`height` (H, W) metres, :attr:`labels`,
    :attr:`abundances` (H, W, M), :attr:`material_names`.

    Attributes
    ----------
    scene : Scene
    rotations, translations, camera_positions : (Q, 3, 3), (Q, 3), (Q, 3)
        World-to-camera poses (OpenCV frame) and camera centres.
    light_positions, light_axes, light_intensities : (Q, 3)
    exposures_s, isos : (Q,)
    K : (3, 3), dist : (n,), image_size : (width, height)
        Intrinsics of the simulated camera.
    flash_offset : (3,)
        Flash position in the camera frame (metres).
    falloff_exponent : float
    novel_images : (N, H, W, 3) float32
        Noise-free, unclipped renderings of the sample grid (true points) for
        ``novel_camera_positions`` / ``novel_light_positions`` / ``novel_light_intensities``
        (isotropic point lights, no angular falloff).
    meta : dict
        Simulator parameters (seed, noise, ...).
    """

    scene: Scene
    rotations: NDArray[np.float64]
    translations: NDArray[np.float64]
    camera_positions: NDArray[np.float64]
    light_positions: NDArray[np.float64]
    light_axes: NDArray[np.float64]
    light_intensities: NDArray[np.float64]
    exposures_s: NDArray[np.float64]
    isos: NDArray[np.float64]
    K: NDArray[np.float64]
    dist: NDArray[np.float64]
    image_size: tuple[int, int]
    flash_offset: NDArray[np.float64]
    falloff_exponent: float
    novel_images: NDArray[np.float32]
    novel_camera_positions: NDArray[np.float64]
    novel_light_positions: NDArray[np.float64]
    novel_light_intensities: NDArray[np.float64]
    meta: dict[str, Any] = field(default_factory=dict)

    # -- the sample ----------------------------------------------------------------------------
    @property
    def normals(self) -> NDArray[np.float32]:
        return self.scene.normals

    @property
    def height(self) -> NDArray[np.float32]:
        return self.scene.height

    @property
    def labels(self) -> NDArray[np.int16]:
        return self.scene.labels

    @property
    def abundances(self) -> NDArray[np.float32]:
        return self.scene.abundances

    @property
    def material_names(self) -> tuple[str, ...]:
        return self.scene.material_names

    @property
    def pixel_size(self) -> float:
        return self.scene.pixel_size

    @property
    def n_photos(self) -> int:
        return int(len(self.camera_positions))

    # -- I/O -----------------------------------------------------------------------------------
    _ARRAYS = ("rotations", "translations", "camera_positions", "light_positions", "light_axes",
               "light_intensities", "exposures_s", "isos", "K", "dist", "flash_offset",
               "novel_images", "novel_camera_positions", "novel_light_positions",
               "novel_light_intensities")

    def save(self, path: str | Path) -> Path:
        """Write ``gt.npz`` (temporary name, then rename).

        Examples
        --------
        >>> import tempfile
        >>> from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
        >>> from uvbrdf.capture.simulator.scene import _toy_library
        >>> st, gt = simulate_rectified_stack(_toy_library(4), n_photos=2, scene_resolution=16,
        ...                                  n_novel=1)
        >>> p = gt.save(Path(tempfile.mkdtemp()) / "gt.npz")
        >>> g2 = GroundTruth.load(p)
        >>> bool(np.array_equal(g2.normals, gt.normals)), g2.material_names == gt.material_names
        (True, True)
        """
        arrays = {k: getattr(self, k) for k in self._ARRAYS}
        arrays.update(self.scene.to_arrays("scene_"))
        # convenience copies under the names readers look for first
        arrays.update(normals=self.normals, height=self.height, labels=self.labels,
                      abundances=self.abundances, material_names=np.array(self.material_names),
                      image_size=np.array(self.image_size, dtype=np.int64),
                      falloff_exponent=np.array(self.falloff_exponent),
                      meta=np.array(json.dumps(self.meta)))
        return save_npz(path, arrays, fmt=GT_FORMAT)

    @classmethod
    def load(cls, path: str | Path) -> GroundTruth:
        """Read a ``gt.npz`` written by :meth:`save`."""
        z = load_npz(path, GT_FORMAT, "ground-truth", "simulate a capture first")
        try:
            scene = Scene.from_arrays(z, "scene_", str(path))
            kw = {k: z[k] for k in cls._ARRAYS}
            w, h = (int(v) for v in z["image_size"])
        except KeyError as e:
            raise UvbrdfError(f"{path}: ground truth lacks field {e}; re-run the simulator") from e
        return cls(scene=scene, image_size=(w, h), falloff_exponent=float(z["falloff_exponent"]),
                   meta=json.loads(str(z["meta"])), **kw)
