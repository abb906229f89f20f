"""Intake: a folder of phone photos, or a torch-lit video, to a capture folder (``uvbrdf init``).

:mod:`~uvbrdf.capture.ingest.video_frames` (the sharpest frames of a video in which every board
is found) and :mod:`~uvbrdf.capture.ingest.intake` (photos or a video, EXIF and intrinsics, the
boards checked, a ``uvbrdf-capture/1`` folder written). It comes after alignment because it
keeps only what alignment can use.
"""
