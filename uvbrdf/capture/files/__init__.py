"""The capture format and the files it is made of.

:mod:`~uvbrdf.capture.files.capture_io` (capture folders, ``uvbrdf-capture/1``: cameras,
lights, photos), :mod:`~uvbrdf.capture.files.capture_schema` (their JSON Schema, shipped
beside it), :mod:`~uvbrdf.capture.files.photo_io` (photo files as linear RGB),
:mod:`~uvbrdf.capture.files.source_photos` (a phone's files as they are),
:mod:`~uvbrdf.capture.files.exif` (EXIF and the intrinsics it implies) and
:mod:`~uvbrdf.capture.files.materialgan` (public rectified captures in MaterialGAN's layout).
"""
