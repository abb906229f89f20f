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
    """Options of :func:`reconstruct` (all have working defaults).

    Attributes
    ----------
    k : number of exemplars (the paper: 10).
    exemplar_method : ``"l1"`` (energy-normalised, default) or ``"raw-l1"`` (the paper verbatim).
    exemplar_lam : l1 weight of the exemplar step (relative to each pixel's signal).
    exemplar_pixels : pixels sampled for the exemplar step.
    schedule : coarse-to-fine levels of Eq. (6) (default: the paper's without its last level,
        :data:`uvbrdf.svbrdf.search.DEFAULT_SCHEDULE`; ``PAPER_SCHEDULE`` for all of it).
    max_iter : cap on search iterations (each: candidate scan of the pixels still searching +
        abundance update of those that moved).
    level_repeats : a pixel stays at its level while it moves, at most this many times, then
        descends (so tilts beyond the sum of the thresholds are reached).
    refit : ``"scale"`` (per-candidate 1-D NNLS refit along c, default) or ``"none"`` (Eq. 6).
    l1 : weight of Eq. (4)'s l1 prior in the abundance updates, on energy-normalised atoms
        (each atom's weight is the RMS of its whole collocated slice): an atom whose lobe a pixel
        never saw costs what its lobe weighs.  Off by default: measured on the default capture
        it also suppressed the true sharp metal (in-sample error 3 % -> 27 % at 0.01).
    channels : ``"gain"`` (default: one abundance vector per pixel times an RGB gain, so every
        lobe has the same shape in all channels) or ``"independent"`` (abundances per channel).
    full_refit_levels, hard_factor : on the first levels, pixels whose relative cost exceeds
        ``hard_factor`` times the median get a full NNLS fit of c for every candidate (variable
        projection).  Off by default: with the brightness-peak start and the restarts it no
        longer changed the result (notebook 04's captures) and took a third of the time.
    polish_levels, polish_rise : without priors, the last levels of the schedule are searched
        again with variable projection for the pixels that mix exemplars one of which rises by
        more than ``polish_rise`` where the pixel never looked (:func:`_polish`; 0: every
        mixture).
    refine_iterations, refine_tolerance : without priors, every pixel's normal is then refined
        by at most ``refine_iterations`` Levenberg-Marquardt steps with the abundances refitted
        for every normal tried (:func:`uvbrdf.svbrdf.kernel.refine_at`; a pixel stops when a
        step lowers its cost by less than ``refine_tolerance``, relative; 0 iterations: off).
        The grid of Eq. (6) leaves a sharp lobe seen only on its flank 2-3 deg off in a
        narrow valley where every axis-aligned move goes uphill (measured on notebook 04's
        capture without noise, the true materials as the dictionary: copper normals 0.44 ->
        0.03 deg mean); on four default captures with 1 % noise normals 0.372 / 0.987 ->
        0.309 / 0.879 deg, held-out photos 0.062 -> 0.059, worst novel-lighting image 0.122 ->
        0.066 (geometric mean), with ``polish_levels`` 2 -> 1 at the same time.
    unseen_rise, unseen_tolerance : after the search, an exemplar whose lobe rises by more
        than ``unseen_rise`` between the smallest half-angle a pixel saw and theta_h = 0 is
        dropped from that pixel when the fit's residual grows by less than
        ``unseen_tolerance`` (relative) without it (:func:`_prune_unseen_peaks`; 0 disables).
    regularization : strength s, or ``"cv"`` to choose the model (K' exemplars, s) from
        ``cv_models`` by cross-validation over photos.
    tilt_prior, normal_smoothness, abundance_smoothness : base weights (times s) of the three
        priors (tilt in relative-squared-residual units per radian; the others per unit squared
        deviation).
    cv_models, cv_folds, cv_crop, cv_max_iter : the candidate models (number of exemplars, taken
        best-first, and prior strength), number of photo folds (leave-one-photo-out when the
        capture has at most ``loo_max`` photos), crop size in pixels and search iterations of
        the cross-validation fits.  ``cv_models`` is searched when the capture has at most
        ``loo_max`` photos; with more photos the data pin the per-pixel parameters down and
        ``cv_models_many`` (default: only the paper's K = 10 without priors) is used, the
        k-fold CV then only *reports* its held-out error (a held-out RMSE dominated by a few
        highlights is too noisy to choose priors that 100 photos do not need).  The few-photo
        candidates are all regularised: with 9 photos an unregularised K = 10 fit has about as
        many unknowns per pixel as observations of its highlight, and leave-one-photo-out does
        not see it fail (measured on notebook 04's 9-photo capture: LOO rated it best, 0.17,
        while on six new photos it was the worst, 0.57, against 0.24 for the chosen model).
    calibrated : radiometric calibration known (None: from ``stack.meta``; default calibrated).
    saturation : intensities at or above this value are masked (None: keep the stack's mask).
    tile_elements : (pixel x candidate x photo) elements per tile (bounds memory).
    cache_bytes : per-pixel geometry is kept between iterations when it takes less than this.
    continue_level, continue_tolerance : after a reselection the final search (without
        priors) continues from the first search's normals at level ``continue_level`` of the
        schedule (its coarser levels and restarts are done), for the pixels whose cost at
        those normals the new exemplars change by more than ``continue_tolerance``
        (relative; the others keep the first search's normals with the new exemplars' fit;
        measured on four captures: the same errors to within 1 %, 57 % of the 256^2
        benchmark's pixels skipped).
    restarts, restart_factor, restart_level, restart_finish_levels : pixels whose cost ends
        above ``restart_factor`` times the median are searched again from the half vectors
        of their ``restarts`` brightest photos, from level ``restart_level`` of the schedule
        on (a half vector is already within a lobe's width of the peak; measured on four
        captures level 1 was as accurate as level 0); the best end point wins.  The tries
        stop ``restart_finish_levels`` levels before the end of the schedule and only a
        winning try walks the finest levels (0: every try walks them all; only with more
        than ``loo_max`` photos and without priors).
    gain_alternations : alternations of the RGB-gain abundance fit per update (warm-started).
    coverage_bins_deg : edges of the theta_h histogram, degrees.
    reselect, reselect_rounds : select the exemplars again with the estimated normals (at most
        ``reselect_rounds`` times, until the set is stable).
    start : starting normals of the search: ``"peak"`` (default: per pixel the better fitting
        of where its brightness peaks over the photos, :func:`uvbrdf.svbrdf.search.peak_normals`,
        and the flat normal) or ``"flat"`` (the paper: the mean plane's normal).
    workers : threads over tiles in the normal search (0: one per CPU, at most 4; results do
        not depend on it).
    seed : seed of the pixel sampling.
    """

    k: int = 10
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
    base = dict(exemplar_method="raw-l1", reselect=False, start="flat", restarts=0,
                schedule=PAPER_SCHEDULE, refit="none", channels="independent",
                regularization=0.0, polish_levels=0, unseen_rise=0.0, refine_iterations=0,
                full_refit_levels=0)
    base.update(overrides)
    return ReconstructOptions(**base)
