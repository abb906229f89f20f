"""Sec. 4's capture: the printable target, the capture format, the simulator and alignment.

:mod:`~uvbrdf.capture.target` (the four-board target), :mod:`~uvbrdf.capture.capture_io`
(capture directories, photos, RAW, EXIF), :mod:`~uvbrdf.capture.scene` (synthetic samples),
:mod:`~uvbrdf.capture.shading` (the image-formation model), :mod:`~uvbrdf.capture.simulate`
(ground-truth captures), :mod:`~uvbrdf.capture.align` (boards -> homographies -> poses ->
rectified stack), :mod:`~uvbrdf.capture.radiometry` (response curves, flash falloff) and
:mod:`~uvbrdf.capture.stack` (:class:`~uvbrdf.capture.stack.AlignedStack`).
"""
