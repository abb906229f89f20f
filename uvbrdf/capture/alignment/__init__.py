"""Alignment: from a capture's photos to an aligned stack (Hui et al. 2017, Sec. 4).

:mod:`~uvbrdf.capture.alignment.detect` (the target's boards in a photo) ->
:mod:`~uvbrdf.capture.alignment.pose` (homographies, camera poses) ->
:mod:`~uvbrdf.capture.alignment.rectify` (rectification onto the sample plane, light
intensities), run by the pipeline :mod:`~uvbrdf.capture.alignment.align` in memory or by
:mod:`~uvbrdf.capture.alignment.chunked` one photo at a time into a chunked stack on disk;
:mod:`~uvbrdf.capture.alignment.calibrate` (a phone's camera from photos of a board) and
:mod:`~uvbrdf.capture.alignment.radiometry` (response curves, flash fall-off).
"""
