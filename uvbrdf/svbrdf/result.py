r"""The result of Sec. 4: per-pixel normals and SV-BRDFs, saved as one file plus PNG maps.

A :class:`Reconstruction` holds the normal map, the K exemplars :math:`\hat D` (full 3-D tables on
their grid) with per-pixel, per-channel abundance maps :math:`\hat{\mathbf c}_p`, the in-sample
residual, a :math:`\theta_h`-coverage histogram per pixel (which part of the specular lobe each
pixel actually saw: the confidence of its BRDF), a normal-uncertainty map, and the geometry of the
capture.  The per-pixel BRDF :math:`\hat\rho_p = \hat D\hat{\mathbf c}_p` (Sec. 4, last line) is
built on demand (:meth:`Reconstruction.brdf_at`); it is never materialised for all pixels.
:meth:`Reconstruction.render` re-renders the sample for any camera and light position (collocated or
not) with the full tables through :func:`uvbrdf.capture.shading.render_points`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.brdf.grid import Grid
from uvbrdf.brdf.tabulated import TabulatedBRDF
from uvbrdf.capture.geometry import CaptureGeometry, HoldsCaptureGeometry
from uvbrdf.common.colour import write_png
from uvbrdf.common.moved import moved_names
from uvbrdf.common.npzio import json_field, load_npz, save_npz
from uvbrdf.errors import UvbrdfError

__all__ = [
    "Reconstruction",
    "RESULT_FORMAT",
    "RUN_KEYS",
    "normal_key",
    "normals_to_rgb",
    "perturb_normals",
]

#: names this module used to re-export, each now imported from where it is defined (a
#: DeprecationWarning on first use here; they go in the next release)
__getattr__ = moved_names(__name__, {
    "angular_error": "uvbrdf.common.metrics.angular_error",
})

RESULT_FORMAT = "uvbrdf-reconstruction/1"

#: keys of ``meta`` that depend on the run, not on the input and seed (timings): kept in memory
#: and written by the command line to ``run.json``, never into ``reconstruction.npz``, so that the
#: same input and seed give a byte-identical file
RUN_KEYS: tuple[str, ...] = ("timing_s",)

#: arrays a reconstruction file must hold
_REQUIRED = ("normals", "abundances", "exemplar_names", "exemplar_table", "grid", "residual",
             "coverage", "coverage_edges", "normal_uncertainty", "world_points", "pixel_size",
             "camera_positions", "light_positions", "light_intensities", "light_axes",
             "falloff_exponent", "valid_count", "meta")
F32 = np.float32


def normals_to_rgb(normals: ArrayLike) -> NDArray[np.uint8]:
    """False-colour normal map (the paper's Fig. 5b convention): RGB = (n + 1) / 2.

    Examples
    --------
    >>> normals_to_rgb(np.array([[[0.0, 0.0, 1.0]]])).tolist()
    [[[128, 128, 255]]]
    """
    n = np.asarray(normals, dtype=np.float64)
    return np.clip(np.round((n + 1) * 127.5), 0, 255).astype(np.uint8)


def normal_key(size: int = 128) -> NDArray[np.uint8]:
    """The colour key of :func:`normals_to_rgb`: the hemisphere of unit normals seen from above,
    (size, size, 3), x to the right and y up over [-1, 1]^2 (show it with
    ``extent=[-1, 1, -1, 1]``), white outside the unit disc.

    Examples
    --------
    >>> k = normal_key(5)
    >>> k[2, 2].tolist(), k[0, 0].tolist()     # the centre: n = (0, 0, 1); a corner: outside
    ([128, 128, 255], [255, 255, 255])
    """
    y, x = np.mgrid[1:-1:size * 1j, -1:1:size * 1j]
    r2 = x**2 + y**2
    rgb = normals_to_rgb(np.stack([x, y, np.sqrt(np.clip(1 - r2, 0, 1))], -1))
    rgb[r2 > 1] = 255
    return rgb


def perturb_normals(normals: ArrayLike, angle: float | ArrayLike,
                    seed: int | np.random.Generator = 0) -> NDArray[np.float32]:
    """Every unit normal (..., 3) tilted by exactly ``angle`` (radians) in a random direction
    (uniform over the circle of directions perpendicular to it): the normal errors of a
    sensitivity study, e.g. how much of a re-rendering error a given normal accuracy costs.

    Examples
    --------
    >>> from uvbrdf.common.metrics import angular_error
    >>> n = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8]])
    >>> p = perturb_normals(n, np.radians(0.5), seed=1)
    >>> np.round(np.degrees(angular_error(n, p)), 4).tolist()
    [0.5, 0.5]
    """
    rng = np.random.default_rng(seed)
    n = np.asarray(normals, dtype=np.float64)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    t = rng.normal(size=n.shape)
    t -= np.sum(t * n, axis=-1, keepdims=True) * n
    t /= np.maximum(np.linalg.norm(t, axis=-1, keepdims=True), 1e-300)
    return (n * np.cos(angle) + t * np.sin(angle)).astype(np.float32)


@dataclass(init=False)
class Reconstruction(HoldsCaptureGeometry):
    """Per-pixel normals and SV-BRDF of a near-planar sample (Hui et al. 2017, Sec. 4).

    Parameters
    ----------
    normals : (H, W, 3) float32
        Unit normals, world frame (+z towards the camera).
    abundances : (H, W, K, 3) float32
        Non-negative per-channel abundances of the exemplars.
    exemplar_names : list of str
        The K exemplars, in the order of the abundance axis.
    exemplar_table : (K, grid.size, 3) float32
        Their full tables (negative = unmeasured).
    grid : Grid
    residual : (H, W) float32
        In-sample relative RMS residual per pixel, :math:`\\lVert I-\\hat I\\rVert/\\lVert I\\rVert`
        over the valid photos (NaN where a pixel had no valid photo).
    coverage : (H, W, B) uint16
        Histogram of the :math:`\\theta_h` each pixel saw (valid photos, final normal) over
        ``coverage_edges`` (B + 1 edges, radians).
    coverage_edges : (B + 1,) float64
    normal_uncertainty : (H, W) float32
        Standard deviation (radians) of the normal from the curvature of the data cost at the
        solution with the abundances held fixed (Laplace approximation); large where the
        photos do not pin the normal down.  Holding the BRDF fixed makes it a lower bound: on
        notebook 04's capture the errors are a median 2.4 times it (much more at glint pixels,
        where a share of a sharp exemplar trades against the normal); it ranks pixels rather
        than calibrates them.
    world_points : (H, W, 3) float32
    pixel_size : float
    camera_positions, light_positions, light_intensities, light_axes : (Q, 3)
        The capture's geometry (light intensities include the estimated flash scale).
    falloff_exponent : float
    valid_count : (H, W) int16
        Number of valid photos per pixel.
    meta : dict
        Options, timings, exemplar scores, flash scale, cross-validation, in-sample and
        held-out errors.
    capture_geometry : CaptureGeometry, optional
        The capture's geometry as one object (instead of, or updated by, the seven geometry
        fields above): the stack's, with the estimated flash scale
        (:attr:`~uvbrdf.capture.geometry.CaptureGeometry.flash_scale`).

    The geometry fields live in ``capture_geometry`` (the same type the
    :class:`~uvbrdf.capture.stack.AlignedStack` holds) and stay readable as attributes;
    ``light_intensities`` includes the flash scale.  ``dataclasses.replace(result,
    normals=...)`` works as for any dataclass (geometry fields included).
    """

    normals: NDArray[np.float32]
    abundances: NDArray[np.float32]
    exemplar_names: list[str]
    exemplar_table: NDArray[np.float32]
    grid: Grid
    residual: NDArray[np.float32]
    coverage: NDArray[np.uint16]
    coverage_edges: NDArray[np.float64]
    normal_uncertainty: NDArray[np.float32]
    capture_geometry: CaptureGeometry
    valid_count: NDArray[np.int16] | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __init__(
        self,
        normals: ArrayLike,
        abundances: ArrayLike,
        exemplar_names: list[str],
        exemplar_table: ArrayLike,
        grid: Grid,
        residual: ArrayLike,
        coverage: ArrayLike,
        coverage_edges: ArrayLike,
        normal_uncertainty: ArrayLike,
        world_points: ArrayLike | None = None,
        pixel_size: float | None = None,
        camera_positions: ArrayLike | None = None,
        light_positions: ArrayLike | None = None,
        light_intensities: ArrayLike | None = None,
        light_axes: ArrayLike | None = None,
        falloff_exponent: float | None = None,
        valid_count: ArrayLike | None = None,
        meta: dict[str, Any] | None = None,
        *,
        capture_geometry: CaptureGeometry | None = None,
    ) -> None:
        given: dict[str, Any] = {k: v for k, v in dict(
            world_points=world_points, pixel_size=pixel_size, camera_positions=camera_positions,
            light_positions=light_positions, light_intensities=light_intensities,
            light_axes=light_axes, falloff_exponent=falloff_exponent).items() if v is not None}
        if capture_geometry is None:
            missing = [k for k in ("world_points", "pixel_size", "camera_positions",
                                   "light_positions", "light_intensities") if k not in given]
            if missing:
                raise UvbrdfError(f"Reconstruction: {', '.join(missing)} missing; pass them or "
                                  "a capture_geometry")
            capture_geometry = CaptureGeometry(**given)
        elif given:
            capture_geometry = replace(capture_geometry, **given)
        self.normals = normals  # type: ignore[assignment]
        self.abundances = abundances  # type: ignore[assignment]
        self.exemplar_names = exemplar_names
        self.exemplar_table = exemplar_table  # type: ignore[assignment]
        self.grid = grid
        self.residual = residual  # type: ignore[assignment]
        self.coverage = coverage  # type: ignore[assignment]
        self.coverage_edges = coverage_edges  # type: ignore[assignment]
        self.normal_uncertainty = normal_uncertainty  # type: ignore[assignment]
        self.capture_geometry = capture_geometry
        self.valid_count = valid_count  # type: ignore[assignment]
        self.meta = {} if meta is None else meta
        self.__post_init__()

    # the capture geometry's fields are attributes (HoldsCaptureGeometry)

    @property
    def flash_scale(self) -> NDArray[np.float64]:
        """(3,) the global RGB scale of the light intensities estimated by the reconstruction
        (ones for a calibrated capture)."""
        assert self.capture_geometry.flash_scale is not None
        return self.capture_geometry.flash_scale

    def __post_init__(self) -> None:
        self.normals = np.asarray(self.normals, F32)
        self.abundances = np.asarray(self.abundances, F32)
        self.exemplar_table = np.asarray(self.exemplar_table, F32)
        self.exemplar_names = [str(s) for s in self.exemplar_names]
        h, w = self.normals.shape[:2]
        k = len(self.exemplar_names)
        if self.abundances.shape != (h, w, k, 3):
            raise UvbrdfError(f"Reconstruction: abundances {self.abundances.shape} do not match "
                              f"normals {self.normals.shape} and {k} exemplars")
        if self.exemplar_table.shape != (k, self.grid.size, 3):
            raise UvbrdfError(f"Reconstruction: exemplar_table {self.exemplar_table.shape}, "
                              f"expected {(k, self.grid.size, 3)}")
        if self.valid_count is None:
            self.valid_count = np.zeros((h, w), np.int16)

    # -- shape ------------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.normals.shape[0]), int(self.normals.shape[1]))

    @property
    def n_exemplars(self) -> int:
        return len(self.exemplar_names)

    # -- the per-pixel BRDF, on demand ------------------------------------------------------
    def brdf_at(self, row: int, col: int) -> TabulatedBRDF:
        r"""The pixel's BRDF :math:`\hat\rho_p = \hat D\hat{\mathbf c}_p` as a TabulatedBRDF.

        Cells unmeasured in an exemplar with non-zero abundance are unmeasured in the result.
        """
        h, w = self.shape
        if not (0 <= row < h and 0 <= col < w):
            raise UvbrdfError(f"brdf_at: pixel ({row}, {col}) outside the {h} x {w} map")
        c = self.abundances[row, col].astype(np.float64)  # K, 3
        t = self.exemplar_table.astype(np.float64)
        used = np.any(c > 0, axis=1)
        vals = np.einsum("kgc,kc->gc", np.maximum(t, 0), c)
        unmeasured = np.any(np.any(t[used] < 0, axis=-1), axis=0) if used.any() else \
            np.zeros(self.grid.size, bool)
        vals[unmeasured] = -1.0
        return TabulatedBRDF(self.grid, vals, f"pixel ({row}, {col})")

    def univariate_at(self, row: int, col: int, theta_h: ArrayLike) -> NDArray[np.float64]:
        """The pixel's collocated slice rho(theta_h, 0, 0) at the given angles, (..., 3)."""
        return np.asarray(self.brdf_at(row, col).univariate(theta_h), dtype=np.float64)

    # -- rendering --------------------------------------------------------------------------
    def render(
        self,
        camera_position: ArrayLike,
        light_position: ArrayLike,
        light_intensity: ArrayLike = 1.0,
        light_axis: ArrayLike | None = None,
        falloff_exponent: float | None = None,
        progress: bool = False,
    ) -> NDArray[np.float32]:
        r"""Linear RGB image (H, W, 3) on the sample plane for one camera and point light.

        :math:`I_p = E\,a/r^2\;\hat\rho_p(\theta_h,\theta_d,\phi_d)\,(\mathbf n_p\cdot\mathbf l)^+`
        with the full 3-D exemplar tables (trilinear), so non-collocated lights are rendered
        with the BRDF's :math:`\theta_d, \phi_d` dependence.  ``light_axis`` / ``falloff_exponent``
        model the flash's angular falloff (default: isotropic unless an axis is given, then the
        capture's exponent).

        Examples
        --------
        A 1 x 2 Lambertian sample (albedo 0.5) seen and lit from 0.5 m straight above:
        :math:`E\,\rho\cos\theta / r^2 = 1 \cdot (0.5/\pi) \cdot 1 / 0.25`.

        >>> g = Grid(4, 2, 2)
        >>> r = Reconstruction(np.tile([0, 0, 1.0], (1, 2, 1)), np.ones((1, 2, 1, 3)), ["white"],
        ...                    np.full((1, g.size, 3), 0.5 / np.pi), g, np.zeros((1, 2)),
        ...                    np.zeros((1, 2, 1), np.uint16), np.radians([0.0, 90.0]),
        ...                    np.zeros((1, 2)), np.zeros((1, 2, 3)), 1e-3, [[0, 0, 0.5]],
        ...                    [[0, 0, 0.5]], [[1.0, 1.0, 1.0]])
        >>> img = r.render(camera_position=[0, 0, 0.5], light_position=[0, 0, 0.5])
        >>> img.shape, round(float(img[0, 0, 0]), 4)
        ((1, 2, 3), 0.6366)
        """
        from uvbrdf.capture.shading import render_points

        cam = np.asarray(camera_position, dtype=np.float64).reshape(1, 3)
        lig = np.asarray(light_position, dtype=np.float64).reshape(1, 3)
        e = np.broadcast_to(np.asarray(light_intensity, dtype=np.float64), (3,)).reshape(1, 3)
        if not (np.all(np.isfinite(cam)) and np.all(np.isfinite(lig)) and np.all(np.isfinite(e))):
            raise UvbrdfError("render: camera_position, light_position and light_intensity must "
                              "be finite")
        axes = None if light_axis is None else np.asarray(light_axis, float).reshape(1, 3)
        k = (self.falloff_exponent if falloff_exponent is None else float(falloff_exponent)) \
            if axes is not None else 0.0
        img = render_points(self.exemplar_table, self.grid, self.world_points, self.normals,
                            self.abundances, cam, lig, e, light_axes=axes, falloff_exponent=k,
                            progress=progress)
        return np.asarray(img[0], dtype=F32)

    def render_photo(self, q: int, geometry: CaptureGeometry | None = None
                     ) -> NDArray[np.float32]:
        """Re-render photo ``q`` of the capture (its camera, flash, intensity and falloff).

        ``geometry`` renders photo ``q`` of another capture of the same sample instead (e.g.
        the held-out photos of a stack), its light intensities brought to this result's flash
        scale.
        """
        if geometry is None:
            geo = self.capture_geometry
        else:
            assert geometry.flash_scale is not None
            geo = geometry.with_flash_scale(self.flash_scale / geometry.flash_scale)
        if not 0 <= q < geo.n_photos:
            raise UvbrdfError(f"render_photo: photo {q} out of range 0..{geo.n_photos - 1}")
        assert geo.light_axes is not None
        return self.render(geo.camera_positions[q], geo.light_positions[q],
                           geo.light_intensities[q], geo.light_axes[q], geo.falloff_exponent)

    # -- maps -------------------------------------------------------------------------------
    def theta_h_min(self) -> NDArray[np.float32]:
        """Smallest theta_h (radians) each pixel saw: how close it came to the specular peak."""
        edges = self.coverage_edges
        seen = self.coverage > 0
        first = np.argmax(seen, axis=-1)
        out = edges[first].astype(F32)
        out[~seen.any(axis=-1)] = np.nan
        return out

    def save_maps(self, folder: str | Path) -> list[Path]:
        """Write PNG maps: normals (false colour), each exemplar's abundance (grey, RGB mean),
        residual, theta_h coverage (min theta_h seen), normal uncertainty."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        out = []

        def put(name: str, img: NDArray[np.uint8]) -> None:
            p = folder / name
            write_png(p, img)
            out.append(p)

        put("normals.png", normals_to_rgb(self.normals))
        ab = self.abundances.mean(axis=-1)
        top = np.nanpercentile(ab, 99) if np.isfinite(ab).any() else 1.0
        top = float(top) if top > 0 else 1.0
        for k, name in enumerate(self.exemplar_names):
            safe = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in name)
            put(f"abundance_{k:02d}_{safe}.png",
                np.clip(np.nan_to_num(ab[..., k]) / top * 255, 0, 255).astype(np.uint8))

        def grey(x: NDArray, hi: float) -> NDArray[np.uint8]:
            return np.clip(np.nan_to_num(x, nan=hi) / hi * 255, 0, 255).astype(np.uint8)

        put("residual.png", grey(self.residual, 0.2))
        put("theta_h_min.png", grey(np.degrees(self.theta_h_min()), 30.0))
        put("normal_uncertainty.png", grey(np.degrees(self.normal_uncertainty), 5.0))
        return out

    # -- I/O --------------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write everything to one ``.npz`` (``.npz`` added; temporary name, then rename).

        Examples
        --------
        >>> import tempfile
        >>> r = Reconstruction(np.tile([0, 0, 1.0], (1, 2, 1)), np.ones((1, 2, 1, 3)), ["white"],
        ...                    np.full((1, Grid(2, 2, 2).size, 3), 0.3), Grid(2, 2, 2),
        ...                    np.zeros((1, 2)), np.zeros((1, 2, 2), np.uint16),
        ...                    np.radians([0.0, 10, 20]), np.zeros((1, 2)), np.zeros((1, 2, 3)),
        ...                    1e-3, *np.ones((4, 1, 3)))
        >>> back = Reconstruction.load(r.save(Path(tempfile.mkdtemp()) / "r"))
        >>> back.exemplar_names, back.grid.shape, back.normals.shape
        (['white'], (2, 2, 2), (1, 2, 3))
        """
        return save_npz(path, dict(
            normals=self.normals, abundances=self.abundances,
            exemplar_names=np.array(json.dumps(self.exemplar_names)),
            exemplar_table=self.exemplar_table,
            grid=np.array(self.grid.shape),
            residual=self.residual, coverage=self.coverage, coverage_edges=self.coverage_edges,
            normal_uncertainty=self.normal_uncertainty, **self.capture_geometry.to_arrays(),
            valid_count=self.valid_count,
            meta=np.array(json.dumps({k: v for k, v in self._meta_out().items()
                                      if k not in RUN_KEYS}, default=str)),
        ), fmt=RESULT_FORMAT)

    def _meta_out(self) -> dict[str, Any]:
        """``meta`` as written: with the geometry's flash scale when it is not one."""
        fs = self.flash_scale
        if "flash_scale" in self.meta or np.all(fs == 1.0):
            return self.meta
        return {**self.meta, "flash_scale": fs.tolist()}

    @classmethod
    def load(cls, path: str | Path) -> Reconstruction:
        """Read a file written by :meth:`save` (a folder means its ``reconstruction.npz``).

        The flash scale the stored light intensities include is ``meta["flash_scale"]``."""
        path = Path(path)
        if path.is_dir():
            path = path / "reconstruction.npz"
        fix = "run `uvbrdf reconstruct`"
        d = load_npz(path, RESULT_FORMAT, "reconstruction", fix, required=_REQUIRED)
        names = json_field(d, "exemplar_names", path, fix)
        meta = json_field(d, "meta", path, fix)
        if not isinstance(names, list) or not isinstance(meta, dict):
            raise UvbrdfError(f"{path}: 'exemplar_names' must be a JSON list and 'meta' a JSON "
                              f"object; {fix}")
        grid = np.asarray(d["grid"]).ravel()
        if grid.size != 3 or not np.all(grid >= 1):
            raise UvbrdfError(f"{path}: 'grid' must be 3 positive integers, got {grid.tolist()}; "
                              f"{fix}")
        try:
            fs = meta.get("flash_scale")
            rec = cls(
                normals=d["normals"], abundances=d["abundances"], exemplar_names=names,
                exemplar_table=d["exemplar_table"], grid=Grid(*(int(v) for v in grid)),
                residual=d["residual"], coverage=d["coverage"],
                coverage_edges=d["coverage_edges"],
                normal_uncertainty=d["normal_uncertainty"],
                valid_count=d["valid_count"], meta=meta,
                capture_geometry=CaptureGeometry.from_arrays(d, fs),
            )
        except (TypeError, ValueError) as e:
            if isinstance(e, UvbrdfError):
                raise UvbrdfError(f"{path}: {str(e).removeprefix('Reconstruction: ')}; "
                                  f"{fix}") from None
            raise UvbrdfError(f"{path}: inconsistent arrays ({e}); {fix}") from None
        rec.validate(str(path))
        return rec

    def validate(self, source: str = "Reconstruction") -> None:
        """Check shapes and values: (H, W, 3) unit normals (NaN only where nothing was seen),
        finite non-negative abundances, geometry arrays (Q, 3) with cameras and lights above
        the sample plane; raises :class:`UvbrdfError` naming ``source`` and the fix.

        Examples
        --------
        >>> r = Reconstruction(np.full((1, 1, 3), np.nan), np.zeros((1, 1, 1, 3)), ["a"],
        ...                    np.zeros((1, 8, 3)), Grid(2, 2, 2), np.zeros((1, 1)),
        ...                    np.zeros((1, 1, 2), np.uint16), np.zeros(3), np.zeros((1, 1)),
        ...                    np.zeros((1, 1, 3)), 1e-3, *np.ones((4, 1, 3)))
        >>> try:
        ...     r.validate("r.npz")
        ... except UvbrdfError as e:
        ...     print(str(e)[:45])
        r.npz: every normal is NaN (nothing was recon
        """
        fix = "re-run `uvbrdf reconstruct`"
        h, w = self.shape
        n = self.normals
        if n.ndim != 3 or n.shape[-1] != 3 or h == 0 or w == 0:
            raise UvbrdfError(f"{source}: normals have shape {n.shape}, expected (H, W, 3); {fix}")
        for name, arr, shape in (("residual", self.residual, (h, w)),
                                 ("normal_uncertainty", self.normal_uncertainty, (h, w)),
                                 ("world_points", self.world_points, (h, w, 3)),
                                 ("valid_count", self.valid_count, (h, w))):
            if np.shape(arr) != shape:  # type: ignore[arg-type]
                raise UvbrdfError(f"{source}: {name} has shape {np.shape(arr)}, "  # type: ignore[arg-type]
                                  f"expected {shape} "
                                  f"like the normals; {fix}")
        if np.ndim(self.coverage) != 3 or np.shape(self.coverage)[:2] != (h, w) or \
                np.shape(self.coverage_edges) != (np.shape(self.coverage)[-1] + 1,):
            raise UvbrdfError(f"{source}: coverage {np.shape(self.coverage)} / coverage_edges "
                              f"{np.shape(self.coverage_edges)} do not match the {h} x {w} "
                              f"normals; {fix}")
        q = np.shape(self.camera_positions)[0] if np.ndim(self.camera_positions) == 2 else -1
        for name in ("camera_positions", "light_positions", "light_intensities", "light_axes"):
            arr = np.asarray(getattr(self, name))
            if arr.shape != (q, 3) or q < 1:
                raise UvbrdfError(f"{source}: {name} has shape {arr.shape}, expected (photos, 3)"
                                  f"; {fix}")
            if not np.all(np.isfinite(arr)):
                raise UvbrdfError(f"{source}: {name} contains NaN or infinite values; {fix}")
        for name in ("camera_positions", "light_positions"):
            z = np.asarray(getattr(self, name))[:, 2]
            if np.any(z <= 0):
                raise UvbrdfError(f"{source}: {name} has {int(np.sum(z <= 0))} point(s) on or "
                                  "below the sample plane (z <= 0; +z points towards the camera)"
                                  f"; {fix}")
        if not np.all(np.isfinite(self.world_points)):
            raise UvbrdfError(f"{source}: world_points contain NaN or infinite values; {fix}")
        if not (self.pixel_size > 0 and np.isfinite(self.pixel_size)):
            raise UvbrdfError(f"{source}: pixel_size must be positive, got {self.pixel_size}; "
                              f"{fix}")
        fin = np.all(np.isfinite(n), axis=-1)
        if not fin.any():
            raise UvbrdfError(f"{source}: every normal is NaN (nothing was reconstructed); {fix}")
        length = np.linalg.norm(n[fin].astype(np.float64), axis=-1)
        bad = np.abs(length - 1.0) > 1e-3
        if bad.any():
            raise UvbrdfError(f"{source}: {int(bad.sum())} normal(s) are not unit vectors "
                              f"(length {float(length[bad][0]):.3g}); {fix}")
        ab = self.abundances
        if not np.isfinite(ab).any():
            raise UvbrdfError(f"{source}: every abundance is NaN (no BRDF was reconstructed); "
                              f"{fix}")
        if np.any(ab[np.isfinite(ab)] < 0):
            raise UvbrdfError(f"{source}: abundances must be non-negative; {fix}")
        if not np.all(np.isfinite(self.exemplar_table)):
            raise UvbrdfError(f"{source}: exemplar_table contains NaN or infinite values; {fix}")
