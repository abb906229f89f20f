"""The ablation of Sec. 4's reconstruction: the paper's algorithm, each addition alone, all of them.

Hui et al. (2017, Sec. 4, Eqs. 4-7) publish one algorithm: exemplars by summed abundances on
flat normals, the coarse-to-fine (theta, phi) grid of Eq. (6) with the abundances held fixed,
per-channel NNLS (:func:`~uvbrdf.svbrdf.options.paper_options`). The package adds six changes
to it (:data:`ADDITIONS`, the sections 3.1-3.6 of chapter 04). This module runs one
configuration on a simulated capture and scores it against the truth
(:func:`~uvbrdf.svbrdf.ground_truth.evaluate`), in the dictionary and with the capture's true
materials left out of it, so that ``benchmarks/ablation.py`` and chapter 04 measure every row
the same way:

* :data:`ADDITIONS` - the option overrides of each addition, switched on alone;
* :func:`configurations` - the rows: ``"paper"``, each addition, ``"all (the defaults)"``;
* :func:`ablation_capture` - a simulated capture with held-out photos (chapter 04's by default);
* :func:`run_configuration` - reconstruct and score one row, in or out of the dictionary;
* :func:`summarise` - mean and median of every score over several captures.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from uvbrdf.capture.simulator.ground_truth import GroundTruth
from uvbrdf.capture.simulator.scene import make_scene
from uvbrdf.capture.simulator.simulate import simulate_rectified_stack
from uvbrdf.capture.stack import AlignedStack, photo_subset
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.dictionary import Library
from uvbrdf.svbrdf import ground_truth as gtm
from uvbrdf.svbrdf.options import ReconstructOptions, paper_options
from uvbrdf.svbrdf.pipeline import reconstruct

__all__ = [
    "ADDITIONS",
    "PAPER",
    "ALL",
    "SCORES",
    "AblationCapture",
    "configurations",
    "ablation_capture",
    "run_configuration",
    "summarise",
]

#: The package's additions to the paper's algorithm, each as the overrides of
#: :func:`~uvbrdf.svbrdf.options.paper_options` that switch it on alone (chapter 04, Sec. 3).
ADDITIONS: dict[str, dict[str, Any]] = {
    "peak start + restarts": dict(start="peak", restarts=5),
    "scale refit of candidates": dict(refit="scale"),
    "RGB-gain abundances": dict(channels="gain"),
    "exemplar reselection": dict(reselect=True, exemplar_method="l1"),
    "polish + unseen-lobe pruning": dict(polish_levels=1, unseen_rise=10.0),
    "Levenberg-Marquardt refinement": dict(refine_iterations=20),
}

#: the name of the paper's algorithm's row and of the defaults' row
PAPER, ALL = "paper", "all (the defaults)"

#: the scalar scores of one row: normal error (deg), held-out photos, worst novel light
#: (linear and tone-mapped relative RMSE)
SCORES: tuple[str, ...] = ("normals_mean", "normals_p95", "heldout", "novel_linear_max",
                           "novel_tonemapped_max")


def configurations() -> dict[str, ReconstructOptions]:
    """The rows of the ablation: the paper's algorithm, each addition alone, all together.

    Examples
    --------
    >>> rows = configurations()
    >>> list(rows)[0], list(rows)[-1], len(rows)
    ('paper', 'all (the defaults)', 8)
    >>> rows["RGB-gain abundances"].channels, rows["paper"].channels
    ('gain', 'independent')
    """
    rows = {PAPER: paper_options()}
    rows.update({name: paper_options(**change) for name, change in ADDITIONS.items()})
    rows[ALL] = ReconstructOptions()
    return rows


@dataclass
class AblationCapture:
    """A simulated capture for the ablation: the fitted photos, all photos, the truth.

    Attributes
    ----------
    name : str
        A label (``"<preset> seed <seed>"``).
    stack : AlignedStack
        The photos the reconstructions fit.
    stack_all : AlignedStack
        All photos, the held-out ones last.
    truth : GroundTruth
    heldout : (n,) int array
        Indices of the held-out photos in ``stack_all``.
    """

    name: str
    stack: AlignedStack
    stack_all: AlignedStack
    truth: GroundTruth
    heldout: np.ndarray


def ablation_capture(library: Library, preset: str = "default", seed: int = 1,
                     resolution: int = 96, size_mm: float = 40.0, n_photos: int = 100,
                     n_heldout: int = 6, noise: float = 0.01) -> AblationCapture:
    """Simulate a capture as chapter 04 does (Sec. 4): ``n_photos`` fitted plus ``n_heldout``.

    The defaults are chapter 04's capture: the ``"default"`` sample (four materials, relief) of
    40 mm on 96 x 96 px, 106 photos with 1 % noise, scene and photos drawn with ``seed`` = 1
    (:func:`~uvbrdf.capture.simulator.scene.make_scene`,
    :func:`~uvbrdf.capture.simulator.simulate.simulate_rectified_stack`).

    Examples
    --------
    >>> from uvbrdf.library.core import load_library
    >>> lib = load_library("synthetic", "coarse", progress=False)
    >>> cap = ablation_capture(lib, resolution=8, n_photos=10, n_heldout=2)
    >>> cap.stack.n_photos, cap.stack_all.n_photos, cap.heldout.tolist(), cap.name
    (10, 12, [10, 11], 'default seed 1')
    """
    if n_photos < 1 or n_heldout < 1:
        raise UvbrdfError(f"ablation_capture: n_photos ({n_photos}) and n_heldout ({n_heldout}) "
                          "must both be at least 1")
    scene = make_scene(preset, library, size_mm=size_mm, resolution=resolution, seed=seed)
    stack_all, truth = simulate_rectified_stack(library, scene, n_photos=n_photos + n_heldout,
                                                noise=noise, seed=seed)
    return AblationCapture(name=f"{preset} seed {seed}",
                           stack=photo_subset(stack_all, np.arange(n_photos)),
                           stack_all=stack_all, truth=truth,
                           heldout=np.arange(n_photos, n_photos + n_heldout))


def run_configuration(capture: AblationCapture, library: Library,
                      options: ReconstructOptions, out_of_dictionary: bool = False,
                      progress: bool = False) -> dict[str, Any]:
    """Reconstruct ``capture`` with ``options`` and score it against the truth (Sec. 4, 5.1).

    Parameters
    ----------
    capture : AblationCapture
    library : Library
        The library the capture was simulated from.
    options : ReconstructOptions
        One row of :func:`configurations`.
    out_of_dictionary : bool
        Leave the capture's true materials out of the dictionary (the method's real use).
    progress : bool
        Progress bar of the reconstruction.

    Returns
    -------
    dict
        The scores of :data:`SCORES`, the per-image lists ``novel_linear`` and
        ``novel_tonemapped``, ``in_sample``, ``seconds`` (wall time of the reconstruction) and
        ``exemplars`` (the names kept).

    Examples
    --------
    >>> from uvbrdf.library.core import load_library
    >>> lib = load_library("synthetic", "coarse", progress=False)
    >>> cap = ablation_capture(lib, resolution=8, n_photos=12, n_heldout=2)
    >>> s = run_configuration(cap, lib, paper_options(k=3), out_of_dictionary=True)
    >>> s["normals_mean"] >= 0 and s["heldout"] > 0, len(s["exemplars"])
    (True, 3)
    >>> any(n in cap.truth.material_names for n in s["exemplars"])
    False
    """
    dictionary = library.without(list(capture.truth.material_names)) if out_of_dictionary \
        else library
    t0 = time.perf_counter()
    result = reconstruct(capture.stack, dictionary, options, progress=progress)
    seconds = time.perf_counter() - t0
    ev = gtm.evaluate(result, capture.truth, capture.stack_all, capture.heldout)
    ev["novel_linear_max"] = float(max(ev["novel_linear"]))
    ev["novel_tonemapped_max"] = float(max(ev["novel_tonemapped"]))
    ev["novel_linear"] = [float(v) for v in ev["novel_linear"]]
    ev["novel_tonemapped"] = [float(v) for v in ev["novel_tonemapped"]]
    ev["seconds"] = round(seconds, 2)
    ev["exemplars"] = list(result.exemplar_names)
    return ev


def summarise(per_capture: Sequence[Mapping[str, Mapping[str, Mapping[str, float]]]]
              ) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """Mean and median of every score of :data:`SCORES` over captures.

    Parameters
    ----------
    per_capture : sequence of ``{row: {"in" | "out": scores}}``
        One mapping per capture (the output of :func:`run_configuration` by row and by
        dictionary); rows or dictionaries missing from some capture are summarised over the
        captures that have them, with their count ``n``.

    Returns
    -------
    dict
        ``{row: {"in" | "out": {score: {"mean", "median", "n"}}}}``.

    Examples
    --------
    >>> caps = [{"paper": {"in": {s: 1.0 for s in SCORES}}},
    ...         {"paper": {"in": {s: 3.0 for s in SCORES}}}]
    >>> summarise(caps)["paper"]["in"]["heldout"]
    {'mean': 2.0, 'median': 2.0, 'n': 2}
    """
    rows: list[str] = []
    for cap in per_capture:
        rows += [r for r in cap if r not in rows]
    out: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for row in rows:
        for where in ("in", "out"):
            runs = [cap[row][where] for cap in per_capture
                    if row in cap and where in cap[row]]
            if not runs:
                continue
            out.setdefault(row, {})[where] = {
                s: {"mean": float(np.mean([r[s] for r in runs])),
                    "median": float(np.median([r[s] for r in runs])), "n": len(runs)}
                for s in SCORES}
    return out
