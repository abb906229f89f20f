"""Sec. 4's capture: the printable target, the capture format, the simulator and alignment.

:mod:`~uvbrdf.capture.image_formation` (the image-formation model, written once),
:mod:`~uvbrdf.capture.geometry` (:class:`~uvbrdf.capture.geometry.CaptureGeometry`, held by the
stack and the reconstruction), :mod:`~uvbrdf.capture.target` (the four-board target),
:mod:`~uvbrdf.capture.capture_io` (capture directories, photos, RAW, EXIF),
:mod:`~uvbrdf.capture.scene` (synthetic samples), :mod:`~uvbrdf.capture.shading` (rendering
tabulated SV-BRDFs with the model), the simulator (:mod:`~uvbrdf.capture.simulate` with
:mod:`~uvbrdf.capture.hand_held` -- camera, poses, flash, exposure, noise --,
:mod:`~uvbrdf.capture.photo_render` and :mod:`~uvbrdf.capture.ground_truth`), the alignment
(:mod:`~uvbrdf.capture.detect` boards -> :mod:`~uvbrdf.capture.pose` homographies, poses,
calibration -> :mod:`~uvbrdf.capture.rectify` rectification and light intensities, the
pipeline :mod:`~uvbrdf.capture.align`), :mod:`~uvbrdf.capture.radiometry` (response curves,
flash falloff) and :mod:`~uvbrdf.capture.stack` (:class:`~uvbrdf.capture.stack.AlignedStack`).
"""
