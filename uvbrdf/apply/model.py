r"""The fitted model as the run's stages see it: one interface for the dictionary fit and the
few-photo model.

:func:`uvbrdf.apply.run.run_capture` makes a surface, relit images, material traits, a glTF
material and a report from whatever model the reconstruct stage fitted.  Two kinds exist: the
per-pixel dictionary fit of Hui et al. (2017, Sec. 4; :class:`~uvbrdf.svbrdf.result.Reconstruction`,
for the paper's ~100 photos) and the nested few-photo model
(:class:`~uvbrdf.svbrdf.few_photo.FewPhotoModel`, for captures of at most
:data:`~uvbrdf.svbrdf.few_photo.FEW_PHOTOS` photos).  Both are *maps over the sample's pixels
that render*: what the stages read is :class:`RunModel` -- the normals, the capture geometry
of the photos it was fitted to, the valid-photo count, ``render`` and ``render_photo``.
:class:`FewPhotoResult` gives a :class:`~uvbrdf.svbrdf.few_photo.FewPhotoModel` that interface
(a Reconstruction has it already).  What differs between the two kinds is how a model turns
into an albedo texture, glTF maps, trait fractions and surface weights; those four are the
functions of this module, each with one branch per kind.

The few-photo model's reflectance is :math:`\rho = a/\pi + k_s D(\theta_h; \alpha)/(4\cos\theta_i
\cos\theta_o)` (a GGX or Beckmann :math:`D`, Walter et al. 2007, Eq. 33).  Its glTF 2.0
metallic-roughness maps (:func:`gltf_maps`) match, at normal incidence, the diffuse
reflectance and the lobe's strength of glTF's mix of a dielectric (diffuse base colour,
Fresnel :math:`F_0 = 0.04`) and a metal (no diffuse term, :math:`F_0` = base colour; Khronos
glTF 2.0 specification, Appendix B): with :math:`u = 1 - \text{metallic}`, the diffuse
:math:`d = u\,b` and the specular :math:`k = 0.04\,u + (1-u)\,b` give
:math:`0.04u^2 - (d + k)u + d = 0`, whose root in (0, 1] is the metallic's complement; the
roughness is :math:`\sqrt\alpha` (glTF's perceptual roughness, :math:`\alpha = r^2`).

The few-photo model's flash power is unknown: its albedo and lobe strength carry one unknown
factor (:func:`uvbrdf.svbrdf.few_photo.fit_few_photo`).  Absolute maps need that factor, and
:func:`export_scale` fixes it with one assumption, stated in the report: the sample's median
glossy lobe is a dielectric's (:math:`F_0` = :data:`DIELECTRIC_F0`, as for most real
materials), unless that would push its bright albedo above 1.  :class:`FewPhotoResult`
carries the factor (maps times it, light intensities divided by it), so it renders exactly
what the model renders.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.geometry import CaptureGeometry, HoldsCaptureGeometry
from uvbrdf.svbrdf.few_photo import FewPhotoModel
from uvbrdf.svbrdf.few_photo_levels import MIN_OBSERVATIONS

__all__ = ["RunModel", "FewPhotoResult", "export_scale", "is_few_photo", "few_photo_line",
           "albedo_texture", "gltf_maps",
           "model_traits", "surface_weights_of", "DIELECTRIC_F0"]

F32 = np.float32
#: Fresnel reflectance at normal incidence of glTF's dielectric branch (Khronos glTF 2.0, App. B).
DIELECTRIC_F0 = 0.04


class RunModel(Protocol):
    """What the run's stages read from a fitted model (both kinds; module text)."""

    normals: Any
    meta: dict[str, Any]

    @property
    def shape(self) -> tuple[int, int]: ...
    @property
    def world_points(self) -> NDArray[np.float32]: ...
    @property
    def pixel_size(self) -> float: ...
    @property
    def camera_positions(self) -> NDArray[np.float64]: ...
    @property
    def light_positions(self) -> NDArray[np.float64]: ...
    @property
    def light_intensities(self) -> NDArray[np.float64]: ...
    @property
    def light_axes(self) -> NDArray[np.float64]: ...
    @property
    def falloff_exponent(self) -> float: ...

    def render(self, camera_position: ArrayLike, light_position: ArrayLike,
               light_intensity: ArrayLike = 1.0, light_axis: ArrayLike | None = None,
               falloff_exponent: float | None = None, progress: bool = False
               ) -> NDArray[np.float32]: ...

    def render_photo(self, q: int) -> NDArray[np.float32]: ...


@dataclass
class FewPhotoResult(HoldsCaptureGeometry):
    """A :class:`~uvbrdf.svbrdf.few_photo.FewPhotoModel` with the geometry of the photos it was
    fitted to: the :class:`RunModel` interface.

    ``render`` uses the model's own fitted fall-off (``falloff_exponent`` is ignored: it is part
    of the model); without ``light_axis`` the light points at the sample's centre.

    Examples
    --------
    >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    >>> from uvbrdf.svbrdf.few_photo import fit_level
    >>> st, _ = fewphoto_scene("lid", resolution=12, seed=0)
    >>> r = FewPhotoResult(fit_level(st, "baseline"), st.capture_geometry)
    >>> r.shape, r.render_photo(0).shape, r.valid_count.shape
    ((12, 12), (12, 12, 3), (12, 12))
    """

    model: FewPhotoModel
    capture_geometry: CaptureGeometry
    meta: dict[str, Any] = field(default_factory=dict)
    scale: float = 1.0

    def __post_init__(self) -> None:
        if not self.meta:
            self.meta = self.model.meta
        if self.scale != 1.0:
            self.capture_geometry = self.capture_geometry.with_flash_scale(1.0 / self.scale)

    @property
    def albedo(self) -> NDArray[np.float32]:
        """(H, W, 3) Lambert albedo :math:`a` in the result's units (the model's times
        :attr:`scale`)."""
        return (np.nan_to_num(np.asarray(self.model.albedo, F32)) * F32(self.scale))

    @property
    def ks(self) -> NDArray[np.float32]:
        """(H, W, 3) lobe strength :math:`k_s` in the result's units."""
        return (np.nan_to_num(np.asarray(self.model.ks, F32)) * F32(self.scale))

    @property
    def normals(self) -> NDArray[np.float32]:
        return self.model.normals

    @property
    def shape(self) -> tuple[int, int]:
        return self.model.shape

    @property
    def valid_count(self) -> NDArray[np.int16] | None:
        """Photos that saw each pixel validly (the model's ``n_valid``)."""
        return self.model.n_valid

    def render(self, camera_position: ArrayLike, light_position: ArrayLike,
               light_intensity: ArrayLike = 1.0, light_axis: ArrayLike | None = None,
               falloff_exponent: float | None = None, progress: bool = False
               ) -> NDArray[np.float32]:
        """Linear RGB (H, W, 3) for one camera and point light (:meth:`FewPhotoModel.render`)."""
        lp = np.asarray(light_position, np.float64)
        ax = -lp / np.linalg.norm(lp) if light_axis is None else light_axis
        e = np.asarray(light_intensity, np.float64) * self.scale
        return self.model.render(camera_position, lp, e, ax)

    def render_photo(self, q: int) -> NDArray[np.float32]:
        """Re-render photo ``q`` of the photos the model was fitted to."""
        return self.render(self.camera_positions[q], self.light_positions[q],
                           self.light_intensities[q], self.light_axes[q])


def export_scale(model: FewPhotoModel) -> float:
    """The factor that puts the few-photo model's albedo and lobe strength in absolute units
    (module text): the median lobe strength (RGB mean, over pixels with a lobe) becomes
    :data:`DIELECTRIC_F0`, capped so that the albedo's 99th percentile stays at most 1.

    Examples
    --------
    >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    >>> from uvbrdf.svbrdf.few_photo import fit_level
    >>> st, _ = fewphoto_scene("card", resolution=12, seed=0)
    >>> export_scale(fit_level(st, "segments")) > 0
    True
    """
    ks = np.nan_to_num(np.asarray(model.ks, np.float64)).mean(-1)
    a = np.nan_to_num(np.asarray(model.albedo, np.float64))
    lobe = ks[ks > 0]
    s = DIELECTRIC_F0 / float(np.median(lobe)) if lobe.size else 1.0
    a99 = float(np.percentile(a, 99)) if a.size else 0.0
    if a99 > 0:
        s = min(s, 1.0 / a99)
    return float(s) if np.isfinite(s) and s > 0 else 1.0


def is_few_photo(rec: Any) -> bool:
    """Whether a run's model is the few-photo model (else the dictionary fit).

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> is_few_photo(_doc_reconstruction())
    False
    """
    return isinstance(rec, FewPhotoResult)


def albedo_texture(rec: Any) -> NDArray[np.float32]:
    """(H, W, 3) linear diffuse-like colour for textures: the dictionary fit's directional
    albedo (:func:`uvbrdf.surface.mesh.albedo_map`), the few-photo model's Lambert albedo
    :math:`a` (relative when the flash is uncalibrated).

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> round(float(albedo_texture(_doc_reconstruction())[0, 0, 0]), 3)
    0.8
    """
    if is_few_photo(rec):
        return rec.albedo
    from uvbrdf.surface.mesh import albedo_map

    return albedo_map(rec)


def _few_photo_gltf(rec: FewPhotoResult) -> dict[str, NDArray[np.float32]]:
    """glTF base colour, metallic and roughness of the few-photo model (module text)."""
    model = rec.model
    d = np.clip(np.asarray(rec.albedo, np.float64), 0, None)
    k = np.clip(np.asarray(rec.ks, np.float64), 0, None)
    dm, km = d.mean(-1), k.mean(-1)
    s = dm + km
    disc = np.sqrt(np.clip(s**2 - 4 * DIELECTRIC_F0 * dm, 0, None))
    u = np.where(km <= DIELECTRIC_F0, 1.0, (s - disc) / (2 * DIELECTRIC_F0))
    u = np.clip(np.nan_to_num(u, nan=1.0), 0.0, 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        from_diffuse = d / u[..., None]
        from_spec = (k - DIELECTRIC_F0 * u[..., None]) / (1 - u[..., None])
    base = np.where((u >= 0.5)[..., None], from_diffuse, from_spec)
    alpha = np.clip(np.nan_to_num(np.asarray(model.roughness, np.float64), nan=1.0), 1e-3, 1)
    return {"base_color": np.clip(np.nan_to_num(base), 0, 1).astype(F32),
            "metallic": (1 - u).astype(F32), "roughness": np.sqrt(alpha).astype(F32),
            "fit_error": np.zeros(model.shape, F32)}


def gltf_maps(rec: Any, progress: bool = False) -> dict[str, NDArray[np.float32]]:
    """glTF 2.0 metallic-roughness maps (``base_color``, ``metallic``, ``roughness``,
    ``fit_error``) of a run's model: the per-pixel fit to the tabulated BRDF
    (:func:`uvbrdf.apply.pbr.fit_gltf_material`), or the few-photo model's parameters mapped
    in closed form (module text; ``fit_error`` 0: the lobe shapes are the same family).

    Examples
    --------
    >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    >>> from uvbrdf.svbrdf.few_photo import fit_level
    >>> st, _ = fewphoto_scene("card", resolution=12, seed=0)
    >>> m = gltf_maps(FewPhotoResult(fit_level(st, "segments"), st.capture_geometry))
    >>> sorted(m), bool(0 <= m["metallic"].min() and m["metallic"].max() <= 1)
    (['base_color', 'fit_error', 'metallic', 'roughness'], True)
    """
    if is_few_photo(rec):
        return _few_photo_gltf(rec)
    from uvbrdf.apply.pbr import fit_gltf_material

    return fit_gltf_material(rec, progress=progress)


def model_traits(rec: Any, library: Any) -> NDArray[np.float32]:
    r"""Material-trait fractions (H, W, 3) over :data:`uvbrdf.library.core.TRAITS` (Sec. 5.2).

    The dictionary fit: the energy share of each trait's exemplars
    (:func:`uvbrdf.apply.traits.trait_maps`).  The few-photo model has no library labels; its
    fractions come from its physical parameters: *metal* is the glTF metallic of
    :func:`gltf_maps` (a surface without a diffuse body is a conductor), and the dielectric rest
    splits into *acrylic + plastic* and *fabric + diffuse paint* by glTF's perceptual smoothness
    :math:`1 - \sqrt\alpha` (a smooth dielectric is a plastic or glaze, a rough one a paint or
    fabric).

    Examples
    --------
    >>> from uvbrdf.capture.simulator.fewphoto_scenes import fewphoto_scene
    >>> from uvbrdf.svbrdf.few_photo import fit_level
    >>> st, _ = fewphoto_scene("tile", resolution=12, seed=0)
    >>> t = model_traits(FewPhotoResult(fit_level(st, "segments"), st.capture_geometry), None)
    >>> t.shape, bool(np.allclose(t.sum(-1), 1, atol=1e-5))
    ((12, 12, 3), True)
    """
    from uvbrdf.library.synthetic import TRAITS

    if not is_few_photo(rec):
        from uvbrdf.apply.traits import trait_maps

        return trait_maps(rec, library)
    g = _few_photo_gltf(rec)
    metal = g["metallic"].astype(np.float64)
    smooth = 1 - g["roughness"].astype(np.float64)
    part = {"metal+metallic-paint": metal, "acrylic+plastic": (1 - metal) * smooth,
            "fabric+diffuse-paint": (1 - metal) * (1 - smooth)}
    return np.stack([part[t] for t in TRAITS], -1).astype(F32)


def surface_weights_of(rec: Any) -> str | NDArray[np.float64]:
    """The weights of the Poisson integration
    (:func:`uvbrdf.surface.mesh.surface_from_reconstruction`): ``"confidence"`` for the
    dictionary fit (its normal uncertainty); for the few-photo model 1 where at least
    :data:`~uvbrdf.svbrdf.few_photo.MIN_OBSERVATIONS` photos saw the pixel validly
    and 0.001 elsewhere (under-observed pixels follow their neighbours).

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> surface_weights_of(_doc_reconstruction())
    'confidence'
    """
    if not is_few_photo(rec):
        return "confidence"
    nv = rec.valid_count
    if nv is None:
        return np.ones(rec.shape)
    return np.where(np.asarray(nv) >= MIN_OBSERVATIONS, 1.0, 1e-3)


def few_photo_line(meta: dict[str, Any], ours: float | None = None,
                   baseline: float | None = None) -> str:
    """One line on a few-photo model: its level shares and its held-out error against the
    baseline's -- of a held-out photo when ``ours`` / ``baseline`` are given (``uvbrdf run``),
    else of the leave-one-photo-out choice (the chosen level's and the baseline level's mean,
    ``meta["cv"]``; ``uvbrdf reconstruct --model auto``).

    Examples
    --------
    >>> meta = {"level_share": {"baseline": 0.25, "segments": 0.75, "normals": 0.0},
    ...         "levels": ["baseline", "segments"], "chosen": "segments",
    ...         "cv": {"heldout_mean": [0.5, 0.4]}}
    >>> few_photo_line(meta)[-66:]
    'leave-one-photo-out error 40.0 % (segments) vs the baseline 50.0 %'
    >>> few_photo_line(meta, 0.3, 0.45)[-50:]
    'held-out photo error 30.0 % vs the baseline 45.0 %'
    """
    shares = ", ".join(f"{k} {100 * v:.0f} %" for k, v in (meta.get("level_share") or {}).items()
                       if v > 0)
    out = f"few-photo model, level per region: {shares or 'none'} of the pixels; "
    if ours is not None and baseline is not None:
        return out + (f"held-out photo error {100 * ours:.1f} % vs the baseline "
                      f"{100 * baseline:.1f} %")
    levels = list(meta.get("levels") or [])
    mean = list((meta.get("cv") or {}).get("heldout_mean") or [])
    ch = meta.get("chosen")
    if ch in levels and len(mean) == len(levels) and np.isfinite(mean[0]):
        return out + (f"leave-one-photo-out error {100 * mean[levels.index(ch)]:.1f} % ({ch}) "
                      f"vs the baseline {100 * mean[0]:.1f} %")
    return out + "no leave-one-photo-out choice (too few photos)"
