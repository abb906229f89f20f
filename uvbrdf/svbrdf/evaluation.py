"""Evaluating a reconstruction: photo errors, held-out photos, BRDF errors, degraded stacks.

:func:`relative_rmse` (the error measure of every fit and held-out test),
:func:`heldout_photo_error` (reconstruct without some photos, re-render them),
:func:`brdf_relative_error` against a simulator's ground truth, and the robustness helpers
:func:`degrade_srgb8` (an 8-bit sRGB camera) and :func:`misregister` (residual misalignment).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.stack import AlignedStack, photo_subset
from uvbrdf.common.colour import linear_to_srgb, srgb_to_linear
from uvbrdf.common.metrics import relative_error, relative_rmse
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.dictionary import Dictionary
from uvbrdf.svbrdf.options import ReconstructOptions
from uvbrdf.svbrdf.pipeline import reconstruct
from uvbrdf.svbrdf.result import Reconstruction

__all__ = [
    "RendersPhotos",
    "render_photos",
    "heldout_photo_error",
    "degrade_srgb8",
    "misregister",
    "brdf_relative_error",
]



class RendersPhotos(Protocol):
    """A model that renders a photo for one camera and flash, as
    :meth:`~uvbrdf.svbrdf.result.Reconstruction.render` does (the baselines too)."""

    def render(self, camera_position: ArrayLike, light_position: ArrayLike,
               light_intensity: ArrayLike = 1.0, light_axis: ArrayLike | None = None,
               falloff_exponent: float = 0.0) -> NDArray[np.float32]: ...


def render_photos(model: RendersPhotos, stack: AlignedStack,
                  photos: Sequence[int] | NDArray[np.int64],
                  scale: ArrayLike | None = None) -> NDArray[np.float32]:
    """Render photos of ``stack`` (its cameras, flashes, intensities times ``scale`` and falloff)
    with ``model``: a :class:`~uvbrdf.svbrdf.result.Reconstruction` or any model with the same
    ``render(camera, light, intensity, axis, falloff)`` (the flat Lambert baseline).

    Examples
    --------
    >>> # render_photos(rec, stack_all, [100, 101]).shape == (2, H, W, 3)
    """
    s = np.ones(3) if scale is None else np.asarray(scale, np.float64)
    return np.stack([model.render(stack.camera_positions[q], stack.light_positions[q],
                                  stack.light_intensities[q] * s, stack.light_axes[q],
                                  stack.falloff_exponent) for q in photos])


def heldout_photo_error(
    stack: AlignedStack,
    library: Dictionary,
    heldout: Sequence[int] | NDArray[np.int64],
    options: ReconstructOptions | None = None,
    **overrides: Any,
) -> dict[str, Any]:
    """Reconstruct without the ``heldout`` photos, then re-render them (full 3-D tables).

    Returns ``{"train_error", "heldout_error", "result"}``: relative RMSEs (valid pixels) of the
    in-sample fit and of the held-out photos, and the reconstruction.
    """
    held = np.asarray(heldout, dtype=np.int64)
    train = np.setdiff1d(np.arange(stack.n_photos), held)
    if held.size == 0 or train.size == 0:
        raise UvbrdfError("heldout_photo_error: need at least one held-out and one training photo")
    res = reconstruct(photo_subset(stack, train), library, options, **overrides)
    preds = np.stack([res.render_photo(int(q), stack.capture_geometry) for q in held])
    err = relative_rmse(preds, stack.intensities[held], stack.valid[held])
    return {"train_error": float(res.meta["in_sample_error"]), "heldout_error": err,
            "result": res}


def degrade_srgb8(stack: AlignedStack, gain: float = 1.0, clip: float = 254.0 / 255.0
                  ) -> AlignedStack:
    """The stack as an 8-bit sRGB camera would deliver it: ``gain`` times the linear values,
    sRGB-encoded, quantised to 8 bits and clipped, decoded back to linear (divided by ``gain``);
    clipped values are masked.

    Examples
    --------
    >>> # degrade_srgb8(stack, gain=2.0): over-exposed by one stop, highlights clipped
    """
    x = np.nan_to_num(stack.intensities) * np.float32(gain)
    code = np.round(linear_to_srgb(x) * 255.0) / 255.0
    sat = np.any(code >= clip, axis=-1) | np.any(x >= 1.0, axis=-1)
    lin = srgb_to_linear(code) / np.float32(gain)
    meta = dict(stack.meta)
    meta["degraded"] = {"srgb8": True, "gain": float(gain), "clipped_fraction": float(sat.mean())}
    return AlignedStack(lin, stack.valid & ~sat, meta=meta,
                        capture_geometry=stack.capture_geometry)


def misregister(stack: AlignedStack, max_shift_px: float, seed: int = 0) -> AlignedStack:
    """Shift every photo by a random sub-pixel translation of up to ``max_shift_px`` (bilinear
    resampling, edge pixels masked): the residual misregistration of an imperfect alignment."""
    from scipy.ndimage import shift as nd_shift

    rng = np.random.default_rng(seed)
    out = np.empty_like(stack.intensities)
    valid = stack.valid.copy()
    m = int(np.ceil(max_shift_px))
    for q in range(stack.n_photos):
        ang = rng.uniform(0, 2 * np.pi)
        r = max_shift_px * np.sqrt(rng.uniform(0, 1))
        d = (r * np.sin(ang), r * np.cos(ang))
        for c in range(3):
            out[q, ..., c] = nd_shift(np.nan_to_num(stack.intensities[q, ..., c]), d, order=1,
                                      mode="nearest")
        if m:
            valid[q, :m] = valid[q, -m:] = False
            valid[q, :, :m] = valid[q, :, -m:] = False
    meta = dict(stack.meta)
    meta["degraded"] = {"misregistration_px": float(max_shift_px), "seed": seed}
    return AlignedStack(out, valid, meta=meta, capture_geometry=stack.capture_geometry)


def brdf_relative_error(result: Reconstruction, table: NDArray, abundances: NDArray,
                        pixels: Sequence[tuple[int, int]]) -> NDArray[np.float64]:
    r"""Relative BRDF error :math:`\lVert\hat\rho_p-\rho_p\rVert/\lVert\rho_p\rVert` over the cells
    measured in both, for some pixels.

    ``table`` (M, G, 3) holds the true materials on the result's grid and ``abundances``
    (H, W, M) their true per-pixel weights (a simulator's ground truth).
    """
    t = np.asarray(table, np.float64)
    out = []
    for r, c in pixels:
        est = result.brdf_at(int(r), int(c)).values
        true = np.einsum("mgc,m->gc", np.maximum(t, 0), np.asarray(abundances[r, c], float))
        ok = np.all(est >= 0, axis=-1) & np.all(t >= 0, axis=(0, 2))
        out.append(relative_error(est[ok], true[ok]))
    return np.asarray(out, dtype=np.float64)
