"""Sec. 4's reconstruction: per-pixel normals and spatially varying BRDFs from an aligned stack.

- **The engines**, upstream first: :mod:`~uvbrdf.svbrdf.options` (the options of the
  reconstruction), :mod:`~uvbrdf.svbrdf.kernel` (the compiled per-pixel kernels),
  :mod:`~uvbrdf.svbrdf.search` (the exemplars' slices, the abundance fits and the normal
  candidates of Eq. 6), :mod:`~uvbrdf.svbrdf.exemplars` (the BRDF exemplars of a sample),
  :mod:`~uvbrdf.svbrdf.solver` (the per-tile search), :mod:`~uvbrdf.svbrdf.cross_validation`
  (model choice over photos); each has a documented public face (``__all__``).
- **The reconstruction**: :mod:`~uvbrdf.svbrdf.pipeline`
  (:func:`~uvbrdf.svbrdf.pipeline.reconstruct`), :mod:`~uvbrdf.svbrdf.tiled` (the same tile by
  tile: larger than memory, resumable, distributed) and :mod:`~uvbrdf.svbrdf.result`
  (:class:`~uvbrdf.svbrdf.result.Reconstruction`).
- **Few photos**: :mod:`~uvbrdf.svbrdf.few_photo` (a nested family of models chosen by
  held-out error) and :mod:`~uvbrdf.svbrdf.baseline` (the flat-normal Lambert + one-lobe
  baseline).
- **Evaluation**: :mod:`~uvbrdf.svbrdf.evaluation` (photo and BRDF errors, held-out photos,
  degraded stacks), :mod:`~uvbrdf.svbrdf.ground_truth` (a reconstruction against the
  simulator's truth) and :mod:`~uvbrdf.svbrdf.ablation` (the paper's algorithm, each addition
  alone, all of them).
"""
