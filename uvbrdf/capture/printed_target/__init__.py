"""The printable calibration target: four checkerboards framing the sample window (Hui et al.
2017, Sec. 4).

:mod:`~uvbrdf.capture.printed_target.target_layout` (its geometry: boards, window, paper, the
``target.json`` file), :mod:`~uvbrdf.capture.printed_target.target_pattern` (its printed
reflectance) and :mod:`~uvbrdf.capture.printed_target.target` (the sheet: PDF and PNG,
``uvbrdf target``).
"""
