"""The benchmark policy of a real few-photo capture: which dictionaries are candidates, how one
is built, and which model a real capture should use given the suite's held-out errors.

Used by ``benchmarks/fewphoto_dictionary.py`` (which measures the candidates on the realistic
suite of :mod:`uvbrdf.capture.simulator.fewphoto_scenes`) and by the tests that check the documented
default :data:`uvbrdf.svbrdf.few_photo.REAL_CAPTURE_MODEL` against its result file.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from uvbrdf.errors import UvbrdfError

__all__ = ["DICTIONARIES", "real_capture_dictionary", "choose_real_capture_model"]

#: The candidate dictionaries of a real few-photo capture: the libraries of
#: :func:`uvbrdf.library.core.load_library`, their union, and each with the analytic Lambert +
#: GGX atoms of :func:`uvbrdf.sampling.priors.analytic_atoms` appended.
DICTIONARIES: tuple[str, ...] = ("synthetic", "merl-nbrdf", "synthetic+merl-nbrdf",
                                 "synthetic+analytic", "merl-nbrdf+analytic",
                                 "synthetic+merl-nbrdf+analytic")
_ATOM_TRAITS = {"lambert": "fabric+diffuse-paint", "F1": "metal+metallic-paint",
                "F0": "acrylic+plastic"}


def real_capture_dictionary(spec: str, resolution: str = "medium", *, progress: bool = False
                            ) -> Any:
    """The dictionary named by ``spec``: library names joined by ``+``, ``analytic`` for the
    physically based atoms (a Lambertian and GGX lobes at two Fresnel ends, Walter et al. 2007;
    :func:`uvbrdf.sampling.priors.analytic_atoms`).

    Parameters
    ----------
    spec : str
        E.g. ``"synthetic"``, ``"synthetic+merl-nbrdf"`` or ``"merl-nbrdf+analytic"`` (one of
        :data:`DICTIONARIES`, or any ``+``-join of library names and ``analytic``).
    resolution : str
        The library grid (:func:`uvbrdf.library.core.load_library`).
    progress : bool

    Returns
    -------
    uvbrdf.library.dictionary.Library

    Examples
    --------
    >>> lib = real_capture_dictionary("synthetic+analytic", "coarse")
    >>> lib.names[-1], len(lib) == 109 + 21
    ('ggx-a0.7-F0', True)
    """
    from uvbrdf.library.core import load_library
    from uvbrdf.library.dictionary import Library
    from uvbrdf.sampling.priors import analytic_atoms

    parts = [p.strip() for p in str(spec).split("+")]
    if not parts or any(not p for p in parts) or parts == ["analytic"] \
            or len(set(parts)) != len(parts):
        raise UvbrdfError(f"dictionary {spec!r}: name one or more libraries joined by '+', "
                          f"optionally with 'analytic' (e.g. {DICTIONARIES[3]!r})")
    libs = [load_library(p, resolution, progress=progress) for p in parts if p != "analytic"]
    grid = libs[0].grid
    names = [n for lib in libs for n in lib.names]
    tables = [np.asarray(lib.table) for lib in libs]
    traits = [t for lib in libs for t in lib.traits]
    if "analytic" in parts:
        an, at = analytic_atoms(grid)
        names += list(an)
        tables.append(at)
        traits += [_ATOM_TRAITS["lambert" if n == "lambert" else n.rsplit("-", 1)[1]]
                   for n in an]
    if len(libs) == 1 and "analytic" not in parts:
        return libs[0]
    if len(set(names)) != len(names):
        raise UvbrdfError(f"dictionary {spec!r}: the libraries share material names")
    prov = {"source": f"benchmarks._few_photo_policy.real_capture_dictionary({spec!r})",
            "parts": {lib.provenance.get("source", p): len(lib) for p, lib in
                      zip([p for p in parts if p != "analytic"], libs, strict=True)}}
    return Library(names, np.concatenate(tables, 0), grid, traits, prov)


def choose_real_capture_model(errors: dict[str, dict[str, float]], baseline: dict[str, float],
                              nested: str = "few-photo") -> tuple[str, str]:
    """The model a real few-photo capture should use, from held-out errors on a suite.

    ``errors[candidate][scene]`` is a candidate's mean leave-one-photo-out error on a scene
    (relative RMSE after one global scale, :func:`uvbrdf.common.metrics.heldout_scaled_error`):
    the dictionary fits and the nested few-photo model (key ``nested``); ``baseline[scene]`` the
    flat Lambert + lobe baseline's on the same folds.  Candidates missing a scene are not
    considered.  A dictionary qualifies only when it is below the baseline on **every** scene;
    the best qualifying one (largest mean relative gain :math:`1 - e/e_\\text{baseline}`) is
    chosen unless the nested model gains at least as much.  When no dictionary qualifies the
    nested model is chosen: it contains the baseline (its level 0) and falls back to it where
    the photos support nothing more.  Returns ``(candidate, reason)``.

    Examples
    --------
    >>> base = {"a": 0.5, "b": 0.4}
    >>> choose_real_capture_model({"few-photo": {"a": 0.3, "b": 0.35},
    ...                            "synthetic": {"a": 0.2, "b": 0.45}}, base)[0]
    'few-photo'
    >>> choose_real_capture_model({"few-photo": {"a": 0.45, "b": 0.39},
    ...                            "synthetic": {"a": 0.2, "b": 0.3}}, base)[0]
    'synthetic'
    """
    scenes = sorted(baseline)
    if not scenes:
        raise UvbrdfError("choose_real_capture_model: no scenes in the baseline's errors")

    def gain(c: str) -> float:
        return float(np.mean([1 - errors[c][s] / baseline[s] for s in scenes]))

    full = [c for c, row in errors.items()
            if all(s in row and np.isfinite(row[s]) for s in scenes)]
    dicts = [c for c in full if c != nested]
    ok = sorted(c for c in dicts if all(errors[c][s] < baseline[s] for s in scenes))
    if not ok:
        return nested, (f"no dictionary ({', '.join(sorted(dicts)) or 'none measured'}) "
                        "re-rendered left-out photos better than the flat Lambert + lobe "
                        "baseline on every scene; the nested model contains the baseline and "
                        "falls back to it where the photos support nothing more")
    best = max(ok, key=gain)
    if nested in full and gain(nested) >= gain(best):
        return nested, (f"its mean gain over the baseline ({100 * gain(nested):.0f} %) is at "
                        f"least the best dictionary's ({best}, {100 * gain(best):.0f} %)")
    return best, (f"below the baseline on every scene with the largest mean gain "
                  f"({100 * gain(best):.0f} %)")
