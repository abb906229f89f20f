r"""A physically based simulator of hand-held flash captures, with ground truth.

Hui et al. (ICCV 2017), Sec. 4: "a nearly-collocated camera and light source ... We acquire Q
(typically, about 100) images at different viewpoints of a target ... the four checker board
patterns attached to the corners of the target [give] the homography".  This module renders
such captures of a synthetic :class:`uvbrdf.capture.simulator.scene.Scene` made of library
materials, in two forms:

* :func:`simulate_rectified_stack` -- directly on the sample grid, as an
  :class:`~uvbrdf.capture.stack.AlignedStack` (what perfect alignment would give), for
  reconstruction
  experiments without the camera;
* :func:`simulate_capture` -- real camera photos of the printed target
(:mod:`uvbrdf.capture.printed_target.target`)
  with the sample in its window, written as a capture directory
  (:mod:`uvbrdf.capture.files.capture_io`) that
  :mod:`uvbrdf.capture.alignment.align` turns into a stack.

Image formation (shared with the reconstruction through :mod:`uvbrdf.capture.shading`)
-----------------------------------------------------------------------------
Photo :math:`q` has camera centre :math:`\mathbf C_q`, rotation :math:`R_q` (world to camera,
OpenCV frame: x right, y down, z forward) and a flash at :math:`\mathbf L_q = \mathbf C_q +
R_q^\top \mathbf o` (``flash_offset_m`` :math:`\mathbf o` in the camera frame, default 1 cm to
the right of the lens) whose axis is the optical axis.  A surface point :math:`\mathbf x` with
normal :math:`\mathbf n` records

.. math::
    I = \frac{E_q \cos^k\alpha}{\lVert\mathbf L_q - \mathbf x\rVert^2}\;
        \rho(\theta_h, \theta_d, \phi_d)\; \max(\mathbf n\cdot\mathbf l, 0)

(inverse-square law, cosine term, :math:`\cos^k` angular falloff of the flash about its axis),
with :math:`\rho = \sum_m c_m \rho_m` for the sample and :math:`\rho = a/\pi` (Lambertian paper
and ink, :func:`uvbrdf.capture.printed_target.target.albedo_at`) for the target.  Intensities are
in units of the sensor's full scale (1.0 = saturation).  :math:`E_q = P\,t_q\,\mathrm{ISO}_q/100`
(flash power
:data:`FLASH_POWER` times exposure time and gain) is chosen per photo by an *auto-exposure* that
puts white paper at the look-at point at ``exposure_level`` of full scale, with a log-normal error
(``exposure_jitter``); the exact :math:`E_q` is recorded.

Sensor: shot noise with variance ``noise**2 * I`` (Gaussian approximation of Poisson statistics
of ``1 / noise**2`` electrons at full scale, i.e. ``noise`` is the relative noise of a
full-scale pixel), read noise of ``read_noise_e`` electrons, clipping at full scale; saturated
pixels (any channel) are invalid in the stack.  Photos are written as 16-bit linear PNG (white
level 65535) or 8-bit sRGB.

Poses: hand-held, 15-40 cm from the look-at point (near the sample centre, jittered by 1.5 cm),
from directions uniform over a cap of ``max_polar_deg`` about the zenith, looking at that point,
the image's long side roughly along the target's long side (roll 90 degrees +- 15).  For camera
captures, poses that do not see every board (with a one-square quiet zone) and the window are
redrawn: with the default A4 target and the 60-degree phone camera that leaves 20-40 cm.

Geometry and what is simplified
-------------------------------
* The sample's true surface is :math:`z = h(x, y)`; the stack's ``world_points`` lie on
  :math:`z = 0`, as homography alignment gives.  :func:`simulate_rectified_stack` renders each
  stack pixel at its *true* point :math:`(x, y, h(x, y))` with the true normal.  The stack's
  geometry (computed from :math:`z = 0`) is then slightly off: for relief :math:`h` at distance
  :math:`r` the light/view directions differ by about :math:`h\sin\theta/r` (0.1 degree for
  1 mm at 30 cm) and :math:`r^2` by a factor :math:`1 - 2h\cos\theta/r` (0.7 % for 1 mm) --
  the same small error a real capture of a near-planar sample has.  With ``parallax=True`` the
  stack instead holds what homography alignment of camera photos gives: pixel :math:`(x, y, 0)`
  shows the surface point where the camera ray through it meets the height field (a shift of
  about :math:`h\tan\theta_v`).
* Camera photos (:class:`CameraRenderer`): every sub-pixel ray is intersected with the plane
  :math:`z = 0`; over the sample it is then intersected with the height field by fixed-point
  iteration (``heightfield_iterations``; the first intersection along the ray is not searched
  for, so relief steep enough to occlude itself is not modelled).  The sample's radiance towards
  the camera is rendered per photo on the sample grid (true points and normals) and read
  bilinearly at the hit points; the target's printed reflectance is evaluated exactly
  (:func:`~uvbrdf.capture.printed_target.target.albedo_at`) at every sub-pixel hit and multiplied
  by the flash geometry
  at the pixel centre (second-order accurate over a pixel's footprint).  ``supersample`` x
  ``supersample`` stratified, jittered rays per pixel (the same jitter in every photo)
  box-filter the result: no aliasing at board edges.  No cast shadows, inter-reflections,
  ambient light or vignetting; the sample does not shadow the paper.
* Reads of the sample's per-photo radiance and height use OpenCV's bilinear :func:`cv2.remap`
  (weights quantised to 1/32 texel).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.alignment.pose import Poses, look_at, project_with_depth
from uvbrdf.capture.files.capture_io import CameraModel, write_capture
from uvbrdf.capture.files.photo_io import write_photo
from uvbrdf.capture.geometry import CaptureGeometry
from uvbrdf.capture.printed_target.target_layout import TargetLayout, default_layout
from uvbrdf.capture.shading import INTERPOLATIONS, render_points
from uvbrdf.capture.simulator.ground_truth import GroundTruth
from uvbrdf.capture.simulator.hand_held import (
    add_sensor_noise,
    flash_exposure,
    flash_lights,
    novel_lighting,
    offset3,
    phone_camera,
    sample_poses,
)
from uvbrdf.capture.simulator.photo_render import CameraRenderer, SceneTexture, heightfield_hits
from uvbrdf.capture.simulator.scene import Scene, make_scene
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.common.moved import moved_names
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.dictionary import Dictionary

# the simulator's parts live in hand_held, pose, photo_render and ground_truth, and are
# imported from there
__all__ = ["simulate_rectified_stack", "simulate_capture"]

#: names this module used to re-export, each now imported from where it is defined (a
#: DeprecationWarning on first use here; they go in the next release)
__getattr__ = moved_names(__name__, {
    "FLASH_POWER": "uvbrdf.capture.simulator.hand_held.FLASH_POWER",
    "parse_size": "uvbrdf.capture.simulator.hand_held.parse_size",
    "PHONE_DISTORTION": "uvbrdf.capture.simulator.hand_held.PHONE_DISTORTION",
})

F32 = np.float32


# --------------------------------------------------------------------------------------------
# rectified stack
# --------------------------------------------------------------------------------------------
def _scene_table(library: Dictionary, scene: Scene) -> tuple[NDArray[np.float32], Any]:
    for attr in ("names", "table", "grid"):
        if not hasattr(library, attr):
            raise UvbrdfError("library: expected a uvbrdf.library.core.Library "
                              "(names, table, grid), "
                              f"got {type(library).__name__}")
    rows = scene.table_rows(library.names)
    return np.asarray(library.table)[rows].astype(F32), library.grid


def _check_common(n_photos: int, noise: float, interpolation: str) -> None:
    if isinstance(n_photos, bool) or int(n_photos) != n_photos or n_photos < 1:
        raise UvbrdfError(f"n_photos must be an integer >= 1, got {n_photos!r}")
    if not (isinstance(noise, (int, float, np.floating)) and noise >= 0):
        raise UvbrdfError(f"noise must be a number >= 0, got {noise!r}")
    if interpolation not in INTERPOLATIONS:
        raise UvbrdfError(f"interpolation must be one of {INTERPOLATIONS}, got "
                          f"{interpolation!r}")


def _render_novel(table: NDArray, grid: Any, scene: Scene, n_novel: int,
                  interpolation: str) -> dict[str, NDArray]:
    nl = novel_lighting(n_novel)
    if n_novel > 0:
        imgs = render_points(table, grid, scene.surface_points(), scene.normals,
                             scene.abundances, nl["camera_positions"], nl["light_positions"],
                             nl["light_intensities"], None, 0.0, interpolation)
    else:
        imgs = np.zeros((0,) + scene.shape + (3,), F32)
    nl["images"] = np.asarray(imgs, dtype=F32)
    return nl


def simulate_rectified_stack(
    library: Dictionary,
    scene: Scene | None = None,
    n_photos: int = 100,
    noise: float = 0.01,
    flash_offset_m: float | ArrayLike = 0.01,
    *,
    camera: CameraModel | None = None,
    distance_range: tuple[float, float] = (0.15, 0.40),
    max_polar_deg: float = 35.0,
    falloff_exponent: float = 2.0,
    exposure_level: float = 0.25,
    exposure_jitter: float = 0.1,
    read_noise_e: float = 3.0,
    saturation: float = 1.0,
    flash_color: ArrayLike = (1.0, 1.0, 1.0),
    parallax: bool = False,
    n_novel: int = 4,
    scene_preset: str = "default",
    scene_resolution: int = 200,
    interpolation: str = "trilinear",
    seed: int = 0,
    progress: bool = False,
) -> tuple[AlignedStack, GroundTruth]:
    """Render a hand-held flash capture directly on the sample grid (Hui et al. 2017, Sec. 4).

    The result is what perfect alignment of ``n_photos`` phone photos would give: an
    :class:`~uvbrdf.capture.stack.AlignedStack` with the true camera and flash positions, the exact
    :math:`E_q`, the flash's axis and falloff exponent, and a validity mask (in view, lit and
    seen: :math:`\\mathbf n\\cdot\\mathbf l > 0`, :math:`\\mathbf n\\cdot\\mathbf v > 0`, not
    saturated).  Each pixel is rendered at its true surface point (see the module docstring on
    parallax).

    Parameters
    ----------
    library
        A :class:`uvbrdf.library.core.Library` (``names``, ``table``, ``grid``) holding the scene's
        materials.
    scene : Scene, optional
        Default: ``make_scene(scene_preset, library, resolution=scene_resolution, seed=seed)``.
    n_photos : int
    noise : float
        Relative shot noise at full scale (see :func:`add_sensor_noise`); 0 = noise-free.
    flash_offset_m : float or (3,)
        Flash position in the camera frame (a number means that many metres along +x).
    camera : CameraModel, optional
        Used for the field of view (default :func:`phone_camera`): poses see the whole sample.
    distance_range, max_polar_deg
        Pose distribution (:func:`sample_poses`).
    falloff_exponent : float
        k of the flash's cos^k angular falloff.
    exposure_level, exposure_jitter, flash_color
        Auto-exposure (:func:`flash_exposure`).
    read_noise_e, saturation
        Sensor (:func:`add_sensor_noise`).
    parallax : bool
        Emulate homography alignment (each stack pixel shows where the camera ray through
        (x, y, 0) meets the height field) instead of rendering the point above the pixel.
    n_novel : int
        Number of novel-lighting renderings in the ground truth.
    scene_preset, scene_resolution
        The default scene when ``scene`` is None.
    interpolation : {"trilinear", "nearest"}
        Table interpolation (:func:`uvbrdf.capture.shading.eval_table`).
    seed : int
        Same seed, same bytes.  Poses, exposures and noise use independent streams.
    progress : bool

    Returns
    -------
    stack : AlignedStack
    gt : GroundTruth

    Examples
    --------
    >>> from uvbrdf.capture.simulator.scene import _toy_library
    >>> st, gt = simulate_rectified_stack(_toy_library(4), n_photos=3, scene_resolution=24)
    >>> st.intensities.shape, st.valid.dtype, gt.abundances.shape
    ((3, 24, 24, 3), dtype('bool'), (24, 24, 4))
    """
    _check_common(n_photos, noise, interpolation)
    streams = np.random.SeedSequence(int(seed)).spawn(4)
    rng_pose, rng_exp, rng_noise, rng_scene = (np.random.default_rng(s) for s in streams)
    if scene is None:
        scene = make_scene(scene_preset, library, resolution=scene_resolution, seed=rng_scene)
    table, grid = _scene_table(library, scene)
    cam = camera if camera is not None else phone_camera()
    w, h = scene.size
    corners = np.array([[-w / 2, -h / 2, 0], [w / 2, -h / 2, 0], [w / 2, h / 2, 0],
                        [-w / 2, h / 2, 0]])
    poses = sample_poses(int(n_photos), rng_pose, cam, distance_range, max_polar_deg,
                         visible_points=corners)
    offset = offset3(flash_offset_m)
    L, axes = flash_lights(poses, offset)
    E, t_exp, iso = flash_exposure(L, axes, poses.look_points, falloff_exponent, rng_exp,
                                  exposure_level, exposure_jitter, flash_color=flash_color)
    pts = scene.surface_points()
    clean, cos_i, cos_o = render_points(table, grid, pts, scene.normals, scene.abundances,
                                        poses.centres, L, E, axes, falloff_exponent,
                                        interpolation, return_cosines=True, progress=progress)
    plane = scene.world_points().astype(np.float64)
    if parallax:
        clean, cos_i, cos_o = _apply_parallax(scene, poses, clean, cos_i, cos_o)
        seen = plane
    else:
        seen = pts
    in_view = np.zeros(cos_i.shape, dtype=bool)
    for q in range(len(poses)):
        uv, z = project_with_depth(cam, poses.rotations[q], poses.translations[q],
                               seen.reshape(-1, 3))
        ok = (z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] <= cam.width - 0.5)
        ok &= (uv[:, 1] >= -0.5) & (uv[:, 1] <= cam.height - 0.5)
        in_view[q] = ok.reshape(scene.shape)
    noisy, sat = add_sensor_noise(clean, float(noise), rng_noise, read_noise_e, saturation)
    valid = in_view & (cos_i > 0) & (cos_o > 0) & ~sat
    noisy[~in_view] = 0.0
    meta = {
        "source": "uvbrdf.capture.simulate.simulate_rectified_stack",
        "seed": int(seed), "noise": float(noise), "read_noise_e": float(read_noise_e),
        "saturation": float(saturation), "parallax": bool(parallax),
        "scene": scene.name, "materials": list(scene.material_names),
        "note": "world_points on z = 0; pixels rendered at the true surface points (x, y, h)"
                if not parallax else "pixels show the camera ray's height-field hit (parallax)",
        "exposures_s": t_exp.tolist(), "isos": iso.tolist(),
        "saturated_fraction": float(sat.mean()),
    }
    geometry = CaptureGeometry(plane.astype(F32), poses.centres, L, E, scene.pixel_size,
                               light_axes=axes, falloff_exponent=falloff_exponent)
    stack = AlignedStack(noisy, valid, meta=meta, capture_geometry=geometry)
    nl = _render_novel(table, grid, scene, int(n_novel), interpolation)
    gt = GroundTruth(scene, poses.rotations, poses.translations, poses.centres, L, axes, E,
                     t_exp, iso, cam.K, cam.dist, (cam.width, cam.height), offset,
                     float(falloff_exponent), nl["images"], nl["camera_positions"],
                     nl["light_positions"], nl["light_intensities"],
                     {k: v for k, v in meta.items() if k not in ("exposures_s", "isos")})
    return stack, gt


def _apply_parallax(scene: Scene, poses: Poses, clean: NDArray, cos_i: NDArray,
                    cos_o: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Resample per-photo renderings at the height-field hits of rays through (x, y, 0)."""
    plane = scene.world_points().astype(np.float64)
    hz = SceneTexture.of_scene(scene, scene.height, "constant")
    out = np.empty_like(clean)
    ci = np.empty_like(cos_i)
    co = np.empty_like(cos_o)
    for q in range(len(poses)):
        c = poses.centres[q]
        d = plane - c
        x, y = heightfield_hits(c, d[..., 0], d[..., 1], d[..., 2], hz, 4)
        out[q] = SceneTexture.of_scene(scene, clean[q]).read(x, y)
        # validity follows the nearest rendered pixel's cosines
        ci[q] = SceneTexture.of_scene(scene, cos_i[q]).read(x, y)
        co[q] = SceneTexture.of_scene(scene, cos_o[q]).read(x, y)
    return out, ci, co


def _target_outline(layout: TargetLayout) -> NDArray[np.float64]:
    """Points a photo must see for the boards to be detectable: every board's outer corners
    expanded by a one-square quiet zone, and the window's corners."""
    pts = []
    for b in layout.boards:
        x0, x1, y0, y1 = b.bounds()
        s = b.square
        pts += [[x0 - s, y0 - s, 0], [x1 + s, y0 - s, 0], [x1 + s, y1 + s, 0], [x0 - s, y1 + s, 0]]
    ww, wh = layout.window_size
    pts += [[-ww / 2, -wh / 2, 0], [ww / 2, -wh / 2, 0], [ww / 2, wh / 2, 0], [-ww / 2, wh / 2, 0]]
    return np.array(pts, dtype=np.float64)


class _LazyPhotos(Sequence):
    """Renders photo i on demand (so write_capture never holds all photos in memory); with
    ``workers > 1`` the next photos are rendered ahead in threads (numpy and OpenCV release the
    GIL), each with its own random stream, so the bytes do not depend on ``workers``."""

    def __init__(self, n: int, make: Any, progress: Any, workers: int = 1) -> None:
        self.n, self.make, self.progress = n, make, progress
        self.workers = max(1, int(workers))
        self._pool: Any = None
        self._futures: dict[int, Any] = {}

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> NDArray[np.float32]:  # type: ignore[override]
        if not 0 <= i < self.n:
            raise IndexError(i)
        if self.workers == 1:
            img = self.make(i)
        else:
            if self._pool is None:
                from concurrent.futures import ThreadPoolExecutor

                self._pool = ThreadPoolExecutor(self.workers)
            for j in range(i, min(self.n, i + self.workers)):
                if j not in self._futures:
                    self._futures[j] = self._pool.submit(self.make, j)
            img = self._futures.pop(i).result()
            if i == self.n - 1:
                self.close()
        if self.progress is not None:
            self.progress.update(1)
        return img

    def close(self) -> None:
        if self._pool is not None:
            for f in self._futures.values():
                f.cancel()
            self._pool.shutdown(wait=True)
            self._pool = None
            self._futures.clear()


def simulate_capture(
    out_dir: str | Path,
    library: Dictionary,
    scene: Scene | None = None,
    n_photos: int = 100,
    width: int = 640,
    height: int = 480,
    noise: float = 0.01,
    flash_offset_m: float | ArrayLike = 0.01,
    *,
    encoding: str = "linear16",
    layout: TargetLayout | None = None,
    camera: CameraModel | None = None,
    distortion: Sequence[float] | None = None,
    supersample: int = 3,
    distance_range: tuple[float, float] = (0.15, 0.40),
    max_polar_deg: float = 35.0,
    falloff_exponent: float = 2.0,
    exposure_level: float = 0.25,
    exposure_jitter: float = 0.1,
    read_noise_e: float = 3.0,
    saturation: float = 1.0,
    flash_color: ArrayLike = (1.0, 1.0, 1.0),
    background_albedo: float = 0.05,
    heightfield_iterations: int = 3,
    n_novel: int = 4,
    scene_preset: str = "default",
    scene_resolution: int = 200,
    interpolation: str = "trilinear",
    seed: int = 0,
    workers: int = 1,
    progress: bool = False,
) -> Path:
    """Simulate a hand-held phone capture of the target and sample; write a capture directory.

    Writes ``out_dir/capture.json`` and ``out_dir/photos/NNNN.png``
    (:func:`uvbrdf.capture.files.capture_io.
    write_capture`, ``kind: "photos"``, the target layout in ``target.json``, the camera
    intrinsics, flash offset and falloff, per-photo exposure time and ISO), the ground truth
    ``out_dir/gt.npz`` (:class:`GroundTruth`: poses, intrinsics, flash, normals, height,
    labels, abundances, material names, rectified novel-lighting renderings) and
    ``out_dir/novel/NNNN.png`` + ``novel/novel.json``: camera photos from a fixed pose under
    the novel lights (same encoding, noise-free), with their poses and light intensities.
    Nothing is left behind on failure.

    Parameters
    ----------
    out_dir : path
        The capture directory (replaced if it already holds a capture).
    library, scene, n_photos, noise, flash_offset_m
        As in :func:`simulate_rectified_stack`.
    width, height : int
        Image size (default 640 x 480; the paper's iPhone 6s: 2016 x 1512).
    encoding : {"linear16", "srgb8"}
    layout : TargetLayout, optional
        Default :func:`uvbrdf.capture.printed_target.target.default_layout` (A4, 100 mm window).
    camera : CameraModel, optional
        Overrides ``width``, ``height`` and ``distortion`` (default :func:`phone_camera`).
    distortion : (5,), optional
        OpenCV distortion coefficients (e.g. :data:`PHONE_DISTORTION`); default none.
    supersample : int
        Jittered rays per pixel side (3 = 9 rays per pixel).
    distance_range, max_polar_deg, falloff_exponent, exposure_level, exposure_jitter,
    read_noise_e, saturation, flash_color, n_novel, scene_preset, scene_resolution,
    interpolation, seed, progress
        As in :func:`simulate_rectified_stack`; poses must see every board with a one-square
        quiet zone around it (poses that do not are redrawn).
    background_albedo, heightfield_iterations
        As in :class:`CameraRenderer`.
    workers : int
        Photos rendered concurrently in threads (2 uses both cores of a 2-core machine; the
        output is byte-identical for any value).

    Returns
    -------
    Path of the capture directory.

    Examples
    --------
    >>> import tempfile
    >>> from uvbrdf.capture.simulator.scene import _toy_library
    >>> from uvbrdf.capture.files.capture_io import read_capture
    >>> d = simulate_capture(Path(tempfile.mkdtemp()) / "cap", _toy_library(4), n_photos=1,
    ...                      width=96, height=72, supersample=1, scene_resolution=32,
    ...                      n_novel=1, layout=default_layout("A5"),
    ...                      distance_range=(0.3, 0.4))
    >>> cap = read_capture(d)
    >>> len(cap), cap.read_photo(0).shape, (d / "gt.npz").is_file()
    (1, (72, 96, 3), True)
    """
    _check_common(n_photos, noise, interpolation)
    if encoding not in ("linear16", "srgb8"):
        raise UvbrdfError(f"encoding must be 'linear16' or 'srgb8', got {encoding!r}")
    if camera is None:
        if isinstance(width, bool) or int(width) != width or int(height) != height:
            raise UvbrdfError(f"width/height must be integers, got {width!r} x {height!r}")
        cam = phone_camera(int(width), int(height), dist=distortion)
    else:
        cam = camera
    lay = layout if layout is not None else default_layout()
    streams = np.random.SeedSequence(int(seed)).spawn(6)
    rng_pose, rng_exp, rng_noise, rng_scene, rng_jit, _ = (np.random.default_rng(s)
                                                          for s in streams)
    if scene is None:
        ww, wh = lay.window_size
        scene = make_scene(scene_preset, library, size_mm=(ww * 1e3, wh * 1e3),
                           resolution=scene_resolution, seed=rng_scene)
    table, grid = _scene_table(library, scene)
    renderer = CameraRenderer(cam, lay, scene, supersample, background_albedo,
                              heightfield_iterations, seed=int(rng_jit.integers(2**31)))
    ww, wh = lay.window_size
    must_see = _target_outline(lay)
    poses = sample_poses(int(n_photos), rng_pose, cam, distance_range, max_polar_deg,
                         visible_points=must_see, margin_px=max(4.0, 0.01 * cam.width))
    offset = offset3(flash_offset_m)
    L, axes = flash_lights(poses, offset)
    E, t_exp, iso = flash_exposure(L, axes, poses.look_points, falloff_exponent, rng_exp,
                                  exposure_level, exposure_jitter, flash_color=flash_color)
    pts = scene.surface_points()
    noise_seeds = rng_noise.integers(0, 2**62, size=int(n_photos))

    def make(i: int) -> NDArray[np.float32]:
        rad = render_points(table, grid, pts, scene.normals, scene.abundances,
                            poses.centres[i:i + 1], L[i:i + 1], E[i:i + 1], axes[i:i + 1],
                            falloff_exponent, interpolation)[0]
        img = renderer.render(poses.rotations[i], poses.translations[i], L[i], axes[i], E[i],
                              falloff_exponent, rad)
        noisy, _ = add_sensor_noise(img, float(noise), np.random.default_rng(noise_seeds[i]),
                                    read_noise_e, saturation)
        return noisy / F32(saturation)

    bar = progress_bar(total=int(n_photos), desc="simulate", show=progress, unit="photo")
    out = Path(out_dir)
    nl = _render_novel(table, grid, scene, int(n_novel), interpolation)
    meta = {
        "source": "uvbrdf.capture.simulate.simulate_capture", "seed": int(seed),
        "noise": float(noise),
        "read_noise_e": float(read_noise_e), "saturation": float(saturation),
        "supersample": int(supersample), "scene": scene.name,
        "materials": list(scene.material_names), "encoding": encoding,
        "background_albedo": float(background_albedo),
    }
    gt = GroundTruth(scene, poses.rotations, poses.translations, poses.centres, L, axes, E,
                     t_exp, iso, cam.K, cam.dist, (cam.width, cam.height), offset,
                     float(falloff_exponent), nl["images"], nl["camera_positions"],
                     nl["light_positions"], nl["light_intensities"], meta)
    extra = {"ground_truth": {"file": "gt.npz", "novel": "novel/novel.json",
                              "simulator": meta,
                              "light_intensities": E.tolist()}}
    if int(workers) < 1:
        raise UvbrdfError(f"workers must be >= 1, got {workers!r}")
    photos = _LazyPhotos(int(n_photos), make, bar, int(workers))
    try:
        write_capture(out, photos, target=lay, camera=cam,
                      flash_offset_m=offset, falloff_exponent=float(falloff_exponent),
                      encoding=encoding, exposures_s=t_exp.tolist(), isos=iso.tolist(),
                      extra=extra)
    finally:
        photos.close()
        if bar is not None:
            bar.close()
    try:
        gt.save(out / "gt.npz")
        _write_novel(out, renderer, table, grid, scene, nl, encoding, interpolation)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    return out


def _write_novel(out: Path, renderer: CameraRenderer, table: NDArray, grid: Any, scene: Scene,
                 nl: dict[str, NDArray], encoding: str, interpolation: str) -> None:
    """Camera photos under the novel lights into out/novel (temporary folder, then rename)."""
    n = len(nl["light_positions"])
    tmp = out / "novel.partial"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    entries = []
    pts = scene.surface_points()
    for i in range(n):
        c = nl["camera_positions"][i]
        R = look_at(c, [0.0, 0.0, 0.0], np.pi / 2)
        t = -R @ c
        lp = nl["light_positions"][i][None]
        e = nl["light_intensities"][i][None]
        rad = render_points(table, grid, pts, scene.normals, scene.abundances, c[None], lp, e,
                            None, 0.0, interpolation)[0]
        img = renderer.render(R, t, lp[0], [0.0, 0.0, -1.0], e[0], 0.0, rad)
        name = f"{i:04d}.png"
        write_photo(tmp / name, np.clip(img, 0, 1), encoding)
        entries.append({"file": name, "R": R.tolist(), "t": t.tolist(),
                        "camera_position": c.tolist(), "light_position": lp[0].tolist(),
                        "light_intensity": e[0].tolist(), "falloff_exponent": 0.0})
    doc = {"format": "uvbrdf-novel-lighting/1", "encoding": encoding,
           "note": "noise-free photos from a fixed camera under isotropic point lights moved "
                   "away from the lens (held-out relighting checks); K as in capture.json",
           "photos": entries}
    (tmp / "novel.json").write_text(json.dumps(doc, indent=1) + "\n")
    final = out / "novel"
    if final.exists():
        shutil.rmtree(final)
    tmp.rename(final)
