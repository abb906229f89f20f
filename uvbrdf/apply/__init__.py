"""Sec. 5's applications of a reconstruction: relighting, editing, traits, exports and the report.

:mod:`~uvbrdf.apply.relight` (novel lights, orbits, contact sheets), :mod:`~uvbrdf.apply.edit`
(material editing, Fig. 6), :mod:`~uvbrdf.apply.traits` (material-trait maps, Fig. 7),
:mod:`~uvbrdf.apply.explore` (one pixel's observations against its fit, a movable light),
:mod:`~uvbrdf.apply.pbr` (a glTF metallic-roughness material fitted per pixel) and
:mod:`~uvbrdf.apply.gltf` (the .glb, OBJ + MTL and PNG texture exports);
:mod:`~uvbrdf.apply.run` chains the whole capture pipeline (``uvbrdf run``) and
:mod:`~uvbrdf.apply.report` writes its self-contained HTML report, from the building blocks of
:mod:`~uvbrdf.apply.report_html` and the per-stage sections of
:mod:`~uvbrdf.apply.report_sections`.
"""
