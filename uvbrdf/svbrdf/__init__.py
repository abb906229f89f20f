"""Sec. 4's reconstruction: per-pixel normals and spatially varying BRDFs from an aligned stack.

:mod:`~uvbrdf.svbrdf.exemplars` (the BRDF exemplars of a sample), :mod:`~uvbrdf.svbrdf.search`
(batched solvers and the coarse-to-fine normal search of Eq. 6), :mod:`~uvbrdf.svbrdf.kernel`
(its compiled per-pixel kernels), :mod:`~uvbrdf.svbrdf.options` (the options of the
reconstruction), :mod:`~uvbrdf.svbrdf.solver` (the per-tile search),
:mod:`~uvbrdf.svbrdf.cross_validation` (model choice over photos), :mod:`~uvbrdf.svbrdf.pipeline`
(the whole reconstruction, :func:`~uvbrdf.svbrdf.pipeline.reconstruct`),
:mod:`~uvbrdf.svbrdf.evaluation` (photo and BRDF errors, held-out photos, degraded stacks),
:mod:`~uvbrdf.svbrdf.result` (:class:`~uvbrdf.svbrdf.result.Reconstruction`) and
:mod:`~uvbrdf.svbrdf.baseline` (the flat-normal Lambert + one-lobe baseline).
"""
