"""Sec. 4's capture: the capture format and intake, the printable target, alignment, the simulator.

- **The image-formation model**, written once: :mod:`~uvbrdf.capture.image_formation`, with
  :mod:`~uvbrdf.capture.shading` (rendering tabulated SV-BRDFs with it) and
  :mod:`~uvbrdf.capture.geometry` (:class:`~uvbrdf.capture.geometry.CaptureGeometry`, held by
  the stack and the reconstruction).
- **The capture format and intake**: :mod:`~uvbrdf.capture.capture_io` (capture directories),
  :mod:`~uvbrdf.capture.capture_schema` (their JSON Schema), :mod:`~uvbrdf.capture.photo_io`
  (photo files as linear RGB), :mod:`~uvbrdf.capture.source_photos` (a phone's files as they
  are), :mod:`~uvbrdf.capture.exif` (EXIF and the intrinsics it implies),
  :mod:`~uvbrdf.capture.video_frames` (frames of a torch-lit video),
  :mod:`~uvbrdf.capture.intake` (a folder of photos to a capture: ``uvbrdf init``),
  :mod:`~uvbrdf.capture.materialgan` (public rectified captures) and
  :mod:`~uvbrdf.capture.chunked` (an aligned stack on disk in chunks).
- **The target**: :mod:`~uvbrdf.capture.target_layout` (its geometry),
  :mod:`~uvbrdf.capture.target_pattern` (its printed reflectance) and
  :mod:`~uvbrdf.capture.target` (the printable four-board target).
- **Alignment**: :mod:`~uvbrdf.capture.detect` (boards) -> :mod:`~uvbrdf.capture.pose`
  (homographies, poses) -> :mod:`~uvbrdf.capture.rectify` (rectification and light
  intensities), the pipeline :mod:`~uvbrdf.capture.align`, :mod:`~uvbrdf.capture.calibrate`
  (a phone's camera from photos of a board), :mod:`~uvbrdf.capture.radiometry` (response
  curves, flash falloff) and :mod:`~uvbrdf.capture.stack`
  (:class:`~uvbrdf.capture.stack.AlignedStack`).
- **The simulator**: :mod:`~uvbrdf.capture.scene` (synthetic samples),
  :mod:`~uvbrdf.capture.simulate` with :mod:`~uvbrdf.capture.hand_held` (camera, poses, flash,
  exposure, noise) and :mod:`~uvbrdf.capture.photo_render`, :mod:`~uvbrdf.capture.ground_truth`
  (what a simulated capture knows) and :mod:`~uvbrdf.capture.fewphoto_scenes` (realistic
  few-photo captures like the public real ones).
"""
