"""The options of :func:`uvbrdf.svbrdf.pipeline.reconstruct` (Hui et al. 2017, Sec. 4, Eqs. 4-7).

One dataclass, :class:`ReconstructOptions`, with working defaults for every field.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from uvbrdf.errors import UvbrdfError
from uvbrdf.svbrdf.exemplars import EXEMPLAR_METHODS
from uvbrdf.svbrdf.search import DEFAULT_SCHEDULE, PAPER_SCHEDULE, SearchLevel

__all__ = ["ReconstructOptions"]


@dataclass
class ReconstructOptions:
    """Options of :func:`~uvbrdf.svbrdf.pipeline.reconstruct` (all have working defaults).

    One line per field, by step of the pipeline; the measurements behind the defaults are in
    ``docs/reconstruction_notes.md``.

    Attributes
    ----------
    k : number of exemplars K (the paper: 10).
    exemplars : library names of given exemplars, in order (None: selected from the data, the
        default).  Given, the selection and reselection are skipped (K is their number; with a
        number as ``regularization`` no cross-validation runs either): how the tiles of
        :func:`uvbrdf.svbrdf.tiled.reconstruct_tiled` share exemplars chosen once.
    exemplar_method : ``"l1"`` (energy-normalised atoms, default) or ``"raw-l1"`` (the paper).
    exemplar_lam : l1 weight of the exemplar step, relative to each pixel's signal.
    exemplar_pixels : pixels sampled for the exemplar step.
    reselect : select the exemplars again with the estimated normals.
    reselect_rounds : at most this many reselections (until the set is stable).
    start : starting normals, ``"peak"`` (the better of brightness peak and flat) or ``"flat"``.
    schedule : coarse-to-fine levels of Eq. (6) (:data:`~uvbrdf.svbrdf.search.DEFAULT_SCHEDULE`).
    max_iter : cap on search iterations (candidate scan + abundance update of moved pixels).
    level_repeats : a pixel stays at its level while it moves, at most this many times.
    refit : ``"scale"`` (1-D NNLS refit along c per candidate, default) or ``"none"`` (Eq. 6).
    l1 : weight of Eq. (4)'s l1 prior in the abundance updates (energy-normalised; 0: off).
    channels : ``"gain"`` (one abundance vector times an RGB gain) or ``"independent"``.
    full_refit_levels : first levels on which hard pixels get a full NNLS per candidate (0: off).
    hard_factor : a pixel is hard when its relative cost exceeds this times the median.
    regularization : prior strength s, or ``"cv"`` to choose (K', s) by cross-validation.
    tilt_prior : weight (times s) of the Laplace prior on the tilt from the mean plane.
    normal_smoothness : weight (times s) of the edge-aware coherence of normals.
    abundance_smoothness : weight (times s) of the edge-aware coherence of abundances.
    cv_models : candidate models (K', s) searched with at most ``loo_max`` photos.
    cv_models_many : candidate models with more photos (default: K = 10 without priors).
    cv_max_iter : search iterations of each cross-validation fit.
    cv_folds : photo folds when the capture has more than ``loo_max`` photos.
    loo_max : up to this many photos the CV leaves one photo out at a time.
    cv_crop : side (pixels) of the strided sub-image the cross-validation fits.
    calibrated : radiometric calibration known (None: from ``stack.meta``; default calibrated).
    saturation : intensities at or above this value are masked (None: keep the stack's mask).
    tile_elements : (pixel x candidate x photo) elements per tile (bounds memory).
    cache_bytes : per-pixel geometry is kept between iterations when it takes less than this.
    restarts : hard pixels are searched again from their this-many brightest half vectors.
    polish_levels : last levels searched again with variable projection (no priors; 0: off).
    refine_iterations : Levenberg-Marquardt steps refining each normal (no priors; 0: off).
    refine_tolerance : a pixel's refinement stops below this relative cost decrease.
    polish_rise : only mixtures with an exemplar rising by more than this where unseen are
        polished (0: every mixture).
    unseen_rise : an exemplar rising by more than this where a pixel never looked may be
        dropped from it (0: never).
    unseen_tolerance : ... when the pixel's residual grows by less than this (relative).
    continue_level : after a reselection the final search starts at this level (0: from the
        start).
    continue_tolerance : ... only for pixels whose cost the new exemplars change by more than
        this (relative).
    restart_factor : pixels whose cost ends above this times the median are restarted.
    restart_level : level of the schedule the restarts start at.
    restart_finish_levels : restarts stop this many levels early; only a winning try finishes.
    gain_alternations : alternations of the RGB-gain abundance fit per update (warm-started).
    coverage_bins_deg : edges of the per-pixel theta_h histogram, degrees.
    workers : threads over tiles in the search (0: one per CPU, at most 4; same results).
    seed : seed of the pixel sampling.

    Examples
    --------
    >>> o = ReconstructOptions(k=5, regularization=0.0)
    >>> o.check()
    >>> o.k, o.restarts
    (5, 5)
    >>> ReconstructOptions(start="middle").check()
    Traceback (most recent call last):
    ...
    uvbrdf.errors.UvbrdfError: reconstruct: start must be 'peak' or 'flat', got 'middle'
    """

    k: int = 10
    exemplars: tuple[str, ...] | None = None
    exemplar_method: str = "l1"
    exemplar_lam: float = 0.01
    exemplar_pixels: int = 768
    schedule: tuple[SearchLevel, ...] = DEFAULT_SCHEDULE
    max_iter: int = 40
    level_repeats: int = 4
    refit: str = "scale"
    l1: float = 0.0
    channels: str = "gain"
    full_refit_levels: int = 0
    hard_factor: float = 3.0
    regularization: float | str = "cv"
    tilt_prior: float = 5e-3
    normal_smoothness: float = 0.3
    abundance_smoothness: float = 1e-2
    cv_models: tuple[tuple[int, float], ...] = ((10, 1.0), (10, 10.0), (5, 1.0), (3, 1.0),
                                                (2, 1.0), (1, 1.0))
    cv_models_many: tuple[tuple[int, float], ...] = ((10, 0.0),)
    cv_max_iter: int = 16
    cv_folds: int = 4
    loo_max: int = 12
    cv_crop: int = 24
    calibrated: bool | None = None
    saturation: float | None = None
    tile_elements: int = 1_500_000
    cache_bytes: float = 2e9
    restarts: int = 5
    polish_levels: int = 1
    refine_iterations: int = 20
    refine_tolerance: float = 1e-4
    polish_rise: float = 1.5
    unseen_rise: float = 10.0
    unseen_tolerance: float = 0.5
    continue_level: int = 3
    continue_tolerance: float = 0.01
    restart_factor: float = 1.5
    restart_level: int = 1
    restart_finish_levels: int = 2
    gain_alternations: int = 2
    coverage_bins_deg: tuple[float, ...] = (0, 1, 2, 3, 5, 7.5, 10, 15, 20, 30, 45, 60, 90)
    reselect: bool = True
    reselect_rounds: int = 1
    start: str = "peak"
    workers: int = 0
    seed: int = 0

    def check(self) -> None:
        """Raise :class:`~uvbrdf.errors.UvbrdfError` naming the first invalid option."""
        if self.k < 1:
            raise UvbrdfError(f"reconstruct: k must be >= 1, got {self.k}")
        if self.exemplar_method not in EXEMPLAR_METHODS:
            raise UvbrdfError(f"reconstruct: exemplar_method must be one of {EXEMPLAR_METHODS}")
        if self.channels not in ("gain", "independent"):
            raise UvbrdfError(f"reconstruct: channels must be 'gain' or 'independent', got "
                              f"{self.channels!r}")
        if self.refit not in ("scale", "none"):
            raise UvbrdfError(f"reconstruct: refit must be 'scale' or 'none', got {self.refit!r}")
        if not (isinstance(self.regularization, str) and self.regularization == "cv"):
            try:
                ok = float(self.regularization) >= 0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise UvbrdfError("reconstruct: regularization must be 'cv' or a number >= 0, "
                                  f"got {self.regularization!r}")
        if self.start not in ("peak", "flat"):
            raise UvbrdfError(f"reconstruct: start must be 'peak' or 'flat', got {self.start!r}")
        if self.refine_iterations < 0 or not self.refine_tolerance >= 0:
            raise UvbrdfError("reconstruct: refine_iterations and refine_tolerance must be >= 0, "
                              f"got {self.refine_iterations} and {self.refine_tolerance}")
        if len(self.schedule) == 0 or self.max_iter < 1:
            raise UvbrdfError("reconstruct: the schedule must have a level and max_iter >= 1")


def paper_options(**overrides: Any) -> ReconstructOptions:
    """The options that run Sec. 4 of Hui et al. (2017) as published, and nothing else.

    Exemplars by the summed abundances of Eq. (4) on flat normals (``exemplar_method="raw-l1"``,
    no reselection), then from the flat normal the coarse-to-fine grid of Eq. (6) over the
    paper's whole schedule (:math:`T_\\theta` 5 to 0.1 deg, :math:`T_\\phi` 50 to 1 deg) with
    the abundances held fixed while the candidates are scored (``refit="none"``), alternating
    with the NNLS update of Eq. (7), per colour channel, without priors. None of the project's
    additions (brightness-peak start, restarts, scale refit, RGB gain, polish, unseen-lobe
    pruning, Levenberg-Marquardt refinement, cross-validated priors) is on; ``overrides``
    switch them back one at a time.

    Examples
    --------
    >>> opts = paper_options()
    >>> opts.start, opts.refit, opts.refine_iterations, len(opts.schedule)
    ('flat', 'none', 0, 7)
    >>> paper_options(start="peak").start
    'peak'
    """
    base: dict[str, Any] = dict(
        exemplar_method="raw-l1", reselect=False, start="flat", restarts=0,
        schedule=PAPER_SCHEDULE, refit="none", channels="independent", regularization=0.0,
        polish_levels=0, unseen_rise=0.0, refine_iterations=0, full_refit_levels=0)
    base.update(overrides)
    return ReconstructOptions(**base)
