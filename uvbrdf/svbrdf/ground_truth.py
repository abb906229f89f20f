"""A reconstruction scored against the simulator's ground truth (chapter 04's measurements).

Hui et al. (2017) judge Sec. 4 by normal maps, relit images under lights the capture never used
(their Fig. 5d-e) and photos held out of the fit. With a simulated capture
(:func:`uvbrdf.capture.simulator.simulate.simulate_rectified_stack`) all three have exact
references, and this module measures them the same way for every variant of the method:

* :func:`normal_errors` - angular error of the normals (degrees);
* :func:`novel_light_errors` - re-renderings under the simulator's novel lights, as the linear
  relative RMSE *and* after the tone curve a viewer sees
  (:func:`uvbrdf.common.metrics.tonemapped_rmse`): a glint a
  fraction of a degree off its pixel dominates the first and barely shows in the second;
* :func:`oracle_floor` - what the true BRDFs score at normals as wrong as the estimate's: the
  floor no BRDF estimate can beat at that normal accuracy;
* :func:`heldout_error` - photos of the capture that the fit did not see;
* :func:`evaluate` - all of them for one reconstruction, as one dictionary (the rows of the
  chapter's tables and of ``benchmarks/ablation.py``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.capture.simulator.ground_truth import GroundTruth
from uvbrdf.capture.stack import AlignedStack
from uvbrdf.common.metrics import angular_error, relative_rmse, tonemapped_rmse
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.dictionary import Dictionary
from uvbrdf.svbrdf.evaluation import RendersPhotos, render_photos
from uvbrdf.svbrdf.result import Reconstruction, perturb_normals

__all__ = [
    "truth_normals_at",
    "normal_errors",
    "novel_light_errors",
    "oracle_reconstruction",
    "oracle_floor",
    "heldout_error",
    "evaluate",
]


def truth_normals_at(truth: GroundTruth, world_points: ArrayLike) -> NDArray[np.float32]:
    """The simulated sample's true normals at arbitrary points of the sample plane (nearest
    grid point): the truth for a stack aligned from photos, whose pixel grid is not the scene's.

    Examples
    --------
    >>> import types
    >>> n = np.zeros((4, 4, 3)); n[..., 2] = 1; n[0, 0] = [0.6, 0, 0.8]
    >>> xs = np.arange(4) * 1e-3
    >>> scene = types.SimpleNamespace(normals=n,
    ...     world_points=lambda: np.stack([*np.meshgrid(xs, xs), np.zeros((4, 4))], -1))
    >>> truth_normals_at(types.SimpleNamespace(scene=scene), [[0.0002, 0.0001, 0.0]]).tolist()
    [[0.6000000238418579, 0.0, 0.800000011920929]]
    """
    wp = truth.scene.world_points()
    x, y = wp[0, :, 0], wp[:, 0, 1]
    pts = np.asarray(world_points, dtype=np.float64)
    j = np.clip(np.rint((pts[..., 0] - x[0]) / (x[1] - x[0])), 0, len(x) - 1).astype(int)
    i = np.clip(np.rint((pts[..., 1] - y[0]) / (y[1] - y[0])), 0, len(y) - 1).astype(int)
    return np.asarray(truth.scene.normals, np.float32)[i, j]


def normal_errors(result: Reconstruction, truth: GroundTruth) -> NDArray[np.float64]:
    """Per-pixel angle (degrees) between the reconstructed and the true normals.

    Examples
    --------
    >>> import types
    >>> n = np.zeros((2, 2, 3)); n[..., 2] = 1
    >>> r, t = types.SimpleNamespace(normals=n), types.SimpleNamespace(normals=n)
    >>> float(normal_errors(r, t).max())
    0.0
    """
    return np.degrees(angular_error(result.normals, truth.normals))


def novel_light_errors(result: Reconstruction, truth: GroundTruth) -> dict[str, list[float]]:
    """Re-render the sample under the simulator's novel lights (Sec. 5.1, Fig. 5d-e).

    Returns ``{"linear": [...], "tonemapped": [...]}``, one value per novel image: the relative
    RMSE of the linear images (``relative_rmse``) and
    :func:`~uvbrdf.common.metrics.tonemapped_rmse`.
    """
    lin, tm = [], []
    for i in range(len(truth.novel_images)):
        img = result.render(truth.novel_camera_positions[i], truth.novel_light_positions[i],
                            truth.novel_light_intensities[i])
        lin.append(relative_rmse(img, truth.novel_images[i]))
        tm.append(tonemapped_rmse(img, truth.novel_images[i]))
    return {"linear": lin, "tonemapped": tm}


def oracle_reconstruction(result: Reconstruction, truth: GroundTruth, library: Dictionary
                          ) -> Reconstruction:
    """``result`` with the truth put in: true normals, the true materials as its exemplars
    (from ``library``, which must hold them) and the true abundances (the same in R, G, B).

    Rendering it isolates what the renderer itself gives away (every pixel on the plane
    z = 0 instead of at its true height).
    """
    names = list(truth.material_names)
    missing = [n for n in names if n not in library.names]
    if missing:
        raise UvbrdfError(f"oracle_reconstruction: the library lacks the true materials "
                          f"{missing}; pass the library the capture was simulated from")
    rows = [library.names.index(n) for n in names]
    ab = np.repeat(np.asarray(truth.abundances, np.float32)[..., None], 3, axis=-1)
    return dataclasses.replace(result, normals=np.asarray(truth.normals, np.float32),
                               abundances=ab, exemplar_names=names,
                               exemplar_table=np.asarray(library.table)[rows])


def oracle_floor(result: Reconstruction, truth: GroundTruth, library: Dictionary, draws: int = 3,
                 seed: int = 0) -> dict[str, list[float]]:
    """The novel-light errors of the *true* BRDFs at normals as wrong as the estimate's.

    Every true normal is tilted by the reconstruction's own angular error at that pixel, in a
    random direction (``draws`` draws, averaged), and the true materials are rendered there
    (:func:`oracle_reconstruction`). No BRDF estimate can be expected to beat this floor at the
    estimate's normal accuracy; the ratio of the estimate's error to it says how much the BRDF
    half loses.
    """
    oracle = oracle_reconstruction(result, truth, library)
    err = np.radians(normal_errors(result, truth))[..., None]
    rng = np.random.default_rng(seed)
    runs = [novel_light_errors(dataclasses.replace(
        oracle, normals=perturb_normals(truth.normals, err, seed=rng)), truth)
        for _ in range(draws)]
    return {k: list(np.mean([r[k] for r in runs], axis=0)) for k in ("linear", "tonemapped")}


def heldout_error(model: RendersPhotos, stack: AlignedStack,
                  photos: Sequence[int] | NDArray[np.int64]) -> float:
    """Relative RMSE (valid pixels) of re-rendering the ``photos`` of ``stack`` with ``model``.

    ``model`` is a :class:`~uvbrdf.svbrdf.result.Reconstruction` or a baseline with the same
    ``render(camera, light, intensity, axis, falloff)`` signature
    (:class:`~uvbrdf.svbrdf.baseline.LambertLobeBaseline`); the photos must not have been
    fitted.
    """
    q = np.asarray(photos, dtype=np.int64)
    if q.size == 0:
        raise UvbrdfError("heldout_error: no held-out photos given")
    return relative_rmse(render_photos(model, stack, q), stack.intensities[q], stack.valid[q])


def evaluate(result: Reconstruction, truth: GroundTruth, stack_all: AlignedStack,
             heldout: Sequence[int] | NDArray[np.int64], library: Dictionary | None = None
             ) -> dict[str, Any]:
    """Every measurement of a reconstruction of a simulated capture, in one dictionary.

    Parameters
    ----------
    result : Reconstruction
        Fitted to the photos of ``stack_all`` not in ``heldout``.
    truth : GroundTruth
    stack_all : AlignedStack
        All photos, the held-out ones included.
    heldout : sequence of int
    library : Library, optional
        The library the capture was simulated from: adds the oracle floor.

    Returns
    -------
    dict
        ``normals_mean``, ``normals_p95`` (deg), ``heldout``, ``novel_linear``,
        ``novel_tonemapped`` (lists), ``in_sample`` and, with ``library``, ``floor_linear``,
        ``floor_tonemapped``.
    """
    e = normal_errors(result, truth)
    nov = novel_light_errors(result, truth)
    out = {"normals_mean": float(e.mean()), "normals_p95": float(np.percentile(e, 95)),
           "heldout": heldout_error(result, stack_all, heldout),
           "novel_linear": nov["linear"], "novel_tonemapped": nov["tonemapped"],
           "in_sample": float(result.meta.get("in_sample_error", np.nan))}
    if library is not None:
        floor = oracle_floor(result, truth, library)
        out["floor_linear"], out["floor_tonemapped"] = floor["linear"], floor["tonemapped"]
    return out
