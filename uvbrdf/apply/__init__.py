"""Sec. 5's applications of a reconstruction: relighting, material editing and trait maps.

:mod:`~uvbrdf.apply.relight` (novel lights, orbits), :mod:`~uvbrdf.apply.edit` (material
editing, Fig. 6) and :mod:`~uvbrdf.apply.traits` (material-trait maps, Fig. 7);
:mod:`~uvbrdf.apply.run` chains the whole capture pipeline (``uvbrdf run``) and
:mod:`~uvbrdf.apply.report` writes its self-contained HTML report.
"""
