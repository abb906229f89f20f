"""The simulator: a capture device that knows the truth.

:mod:`~uvbrdf.capture.simulator.scene` (synthetic near-planar samples),
:mod:`~uvbrdf.capture.simulator.ground_truth` (what a simulated capture knows),
:mod:`~uvbrdf.capture.simulator.hand_held` (the phone: camera, poses, flash, exposure, noise),
:mod:`~uvbrdf.capture.simulator.photo_render` (a photo of the target and the sample through a
camera), :mod:`~uvbrdf.capture.simulator.simulate` (hand-held flash captures and rectified
stacks) and :mod:`~uvbrdf.capture.simulator.fewphoto_scenes` (realistic few-photo captures like
the public real ones).
"""
