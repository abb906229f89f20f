"""Layer 0 helpers every layer may use: containers, NNLS, colour, metrics, outputs, tasks.

:mod:`~uvbrdf.common.npzio` (one-file ``.npz`` containers), :mod:`~uvbrdf.common.nnls` (the
package's non-negative least squares), :mod:`~uvbrdf.common.colour` (sRGB, tone mapping, PNGs),
:mod:`~uvbrdf.common.metrics` (error measures), :mod:`~uvbrdf.common.outputs` (the output
transaction of every command), :mod:`~uvbrdf.common.budget` (size checks before large
allocations), :mod:`~uvbrdf.common.progress` (progress bars) and :mod:`~uvbrdf.common.tasks`
(independent tasks in this process or on a dask cluster).  Nothing here knows about BRDFs or
captures; the modules are plain functions on numpy arrays.
"""
