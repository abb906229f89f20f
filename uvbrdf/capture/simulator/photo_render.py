r"""Rendering a photo of the target and the sample through a camera (the capture simulator).

:class:`CameraRenderer` renders noise-free linear photos: the printed target (Lambertian paper
and ink under the flash, with the model of :mod:`uvbrdf.capture.image_formation`) and the sample
seen through its height field (:func:`heightfield_hits`), its radiance read from the per-photo
rendering of :func:`uvbrdf.capture.shading.render_points` with bilinear texture reads
(:class:`SceneTexture`, :func:`cv2.remap`).
"""
from __future__ import annotations

from typing import cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.files.capture_io import CameraModel
from uvbrdf.capture.image_formation import light_view_geometry
from uvbrdf.capture.printed_target.target_layout import TargetLayout
from uvbrdf.capture.printed_target.target_pattern import albedo_at
from uvbrdf.capture.simulator.scene import Scene
from uvbrdf.errors import UvbrdfError

__all__ = ["CameraRenderer", "SceneTexture", "heightfield_hits"]

F32 = np.float32


class SceneTexture:
    """A 2-D array laid on the world plane: texel (i, j) centred at x0 + (j + 1/2) s,
    y1 - (i + 1/2) s, read bilinearly at world (x, y) with cv2.remap."""

    def __init__(self, data: NDArray, x0: float, y1: float, texel: float, border: str,
                 value: float = 0.0) -> None:
        import cv2

        self.data = np.ascontiguousarray(data, dtype=F32)
        self.x0, self.y1, self.s = float(x0), float(y1), float(texel)
        self.border = cv2.BORDER_REPLICATE if border == "replicate" else cv2.BORDER_CONSTANT
        self.value = float(value)

    @classmethod
    def of_scene(cls, scene: Scene, data: NDArray, border: str = "replicate") -> SceneTexture:
        w, h = scene.size
        return cls(data, -w / 2, h / 2, scene.pixel_size, border)

    def read(self, x: NDArray, y: NDArray) -> NDArray[np.float32]:
        import cv2

        shape = x.shape
        if x.size == 0:
            return np.zeros(shape + self.data.shape[2:], F32)
        col = (x - F32(self.x0)) * F32(1.0 / self.s) - F32(0.5)
        row = (F32(self.y1) - y) * F32(1.0 / self.s) - F32(0.5)
        col = np.clip(col, -1e6, 1e6, out=np.asarray(col, dtype=F32)).ravel()
        row = np.clip(row, -1e6, 1e6, out=np.asarray(row, dtype=F32)).ravel()
        col[np.isnan(col)] = -1e6
        row[np.isnan(row)] = -1e6
        n = col.size
        width = 4096
        pad = (-n) % width
        if pad:
            col = np.concatenate([col, np.full(pad, -1e6, F32)])
            row = np.concatenate([row, np.full(pad, -1e6, F32)])
        chans = self.data.shape[2] if self.data.ndim == 3 else 1
        border_value = (self.value,) * min(4, chans)
        out = cv2.remap(self.data, col.reshape(-1, width), row.reshape(-1, width),
                        cv2.INTER_LINEAR, borderMode=self.border, borderValue=border_value)
        out = out.reshape((-1,) + self.data.shape[2:])[:n]
        return cast(NDArray[np.float32], out.reshape(shape + self.data.shape[2:]))


def heightfield_hits(origin: NDArray, dx: NDArray, dy: NDArray, dz: NDArray,
                      height: SceneTexture, iterations: int) -> tuple[NDArray, NDArray]:
    """(x, y) where rays origin + t d meet z = h(x, y), by fixed-point iteration from z = 0."""
    t = -origin[2] / dz
    for _ in range(int(iterations)):
        x = origin[0] + t * dx
        y = origin[1] + t * dy
        t = (height.read(x, y) - origin[2]) / dz
    return origin[0] + t * dx, origin[1] + t * dy


class CameraRenderer:
    """Renders noise-free linear photos of the target with the sample in its window.

    Precomputes the sub-pixel rays of ``camera`` (undistorted with its distortion) and the
    target's reflectance texture; :meth:`render` then makes one photo for a pose, flash and
    (optionally) the sample's per-photo radiance on its grid.  See the module docstring for the
    model and its simplifications.

    Parameters
    ----------
    camera : CameraModel
    layout : TargetLayout
    scene : Scene, optional
        Must fit inside the window.  None renders the bare target (window shows paper).
    supersample : int
        Rays per pixel side (stratified, jittered; 1 = one ray through each pixel centre).
    background_albedo : float
        Lambertian albedo of the table around the paper.
    heightfield_iterations : int
        Fixed-point iterations of the ray/height-field intersection.
    seed : int
        Seed of the sub-pixel jitter.
    band_rows : int, optional
        Image rows per processing band (bounds memory; default ~150k sub-rays per band).

    Examples
    --------
    >>> from uvbrdf.capture.simulator.hand_held import phone_camera
    >>> from uvbrdf.capture.alignment.pose import look_at
    >>> from uvbrdf.capture.printed_target.target_layout import default_layout
    >>> cam = phone_camera(64, 48)
    >>> r = CameraRenderer(cam, default_layout("A5"), supersample=2)
    >>> R = look_at([0, 0, 0.5], [0, 0, 0]); t = -R @ [0, 0, 0.5]
    >>> img = r.render(R, t, [0, 0, 0.5], [0, 0, -1], [1.0, 1.0, 1.0], 0.0)
    >>> img.shape, img.dtype, bool(img.max() <= 0.85 / np.pi / 0.25 + 1e-6)
    ((48, 64, 3), dtype('float32'), True)
    """

    def __init__(self, camera: CameraModel, layout: TargetLayout, scene: Scene | None = None,
                 supersample: int = 3, background_albedo: float = 0.05,
                 heightfield_iterations: int = 3, seed: int = 0,
                 band_rows: int | None = None) -> None:
        if int(supersample) != supersample or supersample < 1:
            raise UvbrdfError(f"supersample must be an integer >= 1, got {supersample!r}")
        self.camera = camera
        self.layout = layout
        self.scene = scene
        self.supersample = int(supersample)
        self.heightfield_iterations = int(heightfield_iterations)
        if scene is not None:
            sw, sh = scene.size
            ww, wh = layout.window_size
            if sw > ww * (1 + 1e-9) or sh > wh * (1 + 1e-9):
                raise UvbrdfError(
                    f"scene: the sample ({sw * 1e3:.1f} x {sh * 1e3:.1f} mm) does not fit the "
                    f"target window ({ww * 1e3:.1f} x {wh * 1e3:.1f} mm); make a smaller scene "
                    "(size_mm) or a target with a larger window"
                )
            self._height = SceneTexture.of_scene(scene, scene.height, "constant")
            # how far outside the sample's edge a ray can still meet its relief (rays up to
            # 72 degrees from the vertical), plus two texels
            self._margin = float(np.abs(scene.height).max()) * 3.0 + 2 * scene.pixel_size
        self.background_albedo = float(background_albedo)
        # sub-pixel rays (normalised, undistorted camera coordinates), fixed jitter
        rng = np.random.default_rng(seed)
        n = self.supersample
        h, w = camera.height, camera.width
        vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
        # filled one sub-ray at a time in float32 (the float64 list and its stack would take
        # three times the rays' own size: 4.9 GiB at 4032 x 3024 with supersample 3)
        self._rays = np.empty((n * n, h, w, 2), F32)  # (S, H, W, 2)
        for a in range(n):
            for b in range(n):
                ju = (b + rng.random((h, w))) / n - 0.5 if n > 1 else np.zeros((h, w))
                jv = (a + rng.random((h, w))) / n - 0.5 if n > 1 else np.zeros((h, w))
                self._rays[a * n + b] = self._undistort(uu + ju, vv + jv)
        self._centre = self._undistort(uu, vv).astype(F32)  # (H, W, 2)
        s_rays = n * n
        self.band_rows = int(band_rows) if band_rows else max(1, 150_000 // (s_rays * w))

    def _undistort(self, u: NDArray, v: NDArray) -> NDArray[np.float64]:
        import cv2

        K = self.camera.K
        if not np.any(self.camera.dist):
            return np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]], -1)
        pts = np.stack([u.ravel(), v.ravel()], -1).reshape(-1, 1, 2)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
        und = cv2.undistortPoints(pts, K, self.camera.dist, R=None, P=None, criteria=crit)
        return cast(NDArray[np.float64], und.reshape(u.shape + (2,)))

    def _albedo(self, x: NDArray, y: NDArray) -> NDArray[np.float32]:
        """Printed reflectance at plane points, exact
        (:func:`uvbrdf.capture.printed_target.target.albedo_at`), with
        the table's albedo off the paper."""
        pw, ph = self.layout.paper_size
        a = albedo_at(self.layout, np.stack([x, y], -1)).astype(F32)
        on = (np.abs(x) <= pw / 2) & (np.abs(y) <= ph / 2)
        return np.where(on, a, F32(self.background_albedo))

    def sample_radiance_points(self) -> NDArray[np.float64]:
        """The sample's true surface points (H_s, W_s, 3) at which :meth:`render` expects its
        ``sample_radiance``."""
        if self.scene is None:
            raise UvbrdfError("CameraRenderer: no scene")
        return self.scene.surface_points()

    def render(self, R: ArrayLike, t: ArrayLike, light_position: ArrayLike,
               light_axis: ArrayLike, light_intensity: ArrayLike, falloff_exponent: float,
               sample_radiance: ArrayLike | None = None) -> NDArray[np.float32]:
        """One noise-free linear photo (H, W, 3) float32.

        Parameters
        ----------
        R, t : world-to-camera rotation (3, 3) and translation (3,)
        light_position, light_axis : (3,)
        light_intensity : (3,) :math:`E_q`
        falloff_exponent : float
        sample_radiance : (H_s, W_s, 3), optional
            Radiance of the sample's surface points towards this camera under this flash
            (:func:`uvbrdf.capture.shading.render_points` for one photo); required with a scene.
        """
        R = np.asarray(R, dtype=np.float64)
        t = np.asarray(t, dtype=np.float64).ravel()
        c = -R.T @ t
        L = np.asarray(light_position, dtype=np.float64).ravel()
        ax = np.asarray(light_axis, dtype=np.float64).ravel()
        ax = ax / np.linalg.norm(ax)
        E = np.asarray(light_intensity, dtype=np.float64).ravel()
        E = np.repeat(E, 3) if E.size == 1 else E
        if self.scene is not None:
            if sample_radiance is None:
                raise UvbrdfError("CameraRenderer.render: a scene needs its sample_radiance")
            rad = SceneTexture.of_scene(self.scene, np.asarray(sample_radiance, F32), "replicate")
        h, w = self.camera.height, self.camera.width
        out = np.empty((h, w, 3), F32)
        k = float(falloff_exponent)
        Rt = R.T.astype(F32)
        cf = c.astype(F32)
        sw, sh = self.scene.size if self.scene is not None else (0.0, 0.0)
        for r0 in range(0, h, self.band_rows):
            sl = slice(r0, min(h, r0 + self.band_rows))
            # pixel-centre rays: the flash geometry of the (Lambertian) target
            xn, yn = self._centre[sl, :, 0], self._centre[sl, :, 1]
            dx = Rt[0, 0] * xn + Rt[0, 1] * yn + Rt[0, 2]
            dy = Rt[1, 0] * xn + Rt[1, 1] * yn + Rt[1, 2]
            dz = Rt[2, 0] * xn + Rt[2, 1] * yn + Rt[2, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                tc = np.where(dz < 0, -c[2] / dz, np.nan)
            pts = np.stack([c[0] + tc * dx, c[1] + tc * dy, np.zeros_like(tc)], -1)
            g = light_view_geometry(pts, c[None], L[None], np.ones((1, 3)), ax[None], k,
                                    dtype=np.float64)
            cos_t = np.clip(g.light_dirs[0, ..., 2], 0.0, 1.0)
            geo = np.nan_to_num(g.irradiance[0, ..., 0] * cos_t / np.pi, nan=0.0)
            # sub-pixel rays: reflectance of the target and radiance of the sample
            xs, ys = self._rays[:, sl, :, 0], self._rays[:, sl, :, 1]
            dx = Rt[0, 0] * xs + Rt[0, 1] * ys + Rt[0, 2]
            dy = Rt[1, 0] * xs + Rt[1, 1] * ys + Rt[1, 2]
            dz = Rt[2, 0] * xs + Rt[2, 1] * ys + Rt[2, 2]
            dz = np.where(dz < 0, dz, F32(-1e-9))  # rays above the horizon go far away
            t0 = -cf[2] / dz
            X = cf[0] + t0 * dx
            Y = cf[1] + t0 * dy
            if self.scene is None:
                refl = self._albedo(X, Y).mean(axis=0)
                out[sl] = (geo * refl)[..., None] * E.astype(F32)
                continue
            # only rays that may meet the sample go through the height field
            near = np.flatnonzero((np.abs(X) <= F32(sw / 2 + self._margin))
                                  & (np.abs(Y) <= F32(sh / 2 + self._margin)))
            flat = X.size
            inside = np.zeros(flat, dtype=bool)
            samp = np.zeros((flat, 3), F32)
            if near.size:
                hx, hy = heightfield_hits(cf, dx.ravel()[near], dy.ravel()[near],
                                           dz.ravel()[near], self._height,
                                           self.heightfield_iterations)
                ins = (np.abs(hx) <= F32(sw / 2)) & (np.abs(hy) <= F32(sh / 2))
                inside[near] = ins
                samp[near[ins]] = rad.read(hx[ins], hy[ins])
            refl = np.zeros(flat, F32)
            outside = np.flatnonzero(~inside)
            refl[outside] = self._albedo(X.ravel()[outside], Y.ravel()[outside])
            refl = refl.reshape(X.shape).mean(axis=0)
            samp = samp.reshape(X.shape + (3,)).mean(axis=0)
            out[sl] = (geo * refl)[..., None] * E.astype(F32) + samp
        return out
