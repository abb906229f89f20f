"""Former import addresses of names that live elsewhere now: they keep working for one release,
with a ``DeprecationWarning`` naming the one address to use.

A module that used to re-export a name (``uvbrdf.brdf.render.linear_to_srgb8``, defined in
:mod:`uvbrdf.common.colour`) drops the import and sets ``__getattr__ = moved_names(__name__,
{...})`` (PEP 562): the first access of each name warns and is then served from the module's
namespace, so the warning comes once per name and process.

Examples
--------
>>> import types, warnings
>>> m = types.ModuleType("uvbrdf.example")
>>> m.__getattr__ = moved_names("uvbrdf.example", {"tau": "math.tau"})
>>> import sys; sys.modules["uvbrdf.example"] = m
>>> with warnings.catch_warnings(record=True) as caught:
...     warnings.simplefilter("always")
...     from uvbrdf.example import tau
>>> round(tau, 3), str(caught[0].message).split(";")[0]
(6.283, 'uvbrdf.example.tau is math.tau')
>>> del sys.modules["uvbrdf.example"]
"""

from __future__ import annotations

import importlib
import sys
import warnings
from collections.abc import Callable

__all__ = ["moved_names"]


def moved_names(module: str, names: dict[str, str]) -> Callable[[str], object]:
    """A module ``__getattr__`` (PEP 562) serving ``names`` (former name -> the dotted address of
    the object now, ``"package.module.name"``) with a ``DeprecationWarning`` on first access.

    Parameters
    ----------
    module : str
        The dotted name of the module that held the names (its ``__name__``).
    names : dict of str to str
        Former name -> ``"uvbrdf.x.y.name"``, where the object is defined (its name there may
        differ: a former alias).
    """

    def __getattr__(name: str) -> object:
        if name not in names:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        home, _, attr = names[name].rpartition(".")
        warnings.warn(f"{module}.{name} is {names[name]}; import it from there (the former "
                      "address goes in the next release)", DeprecationWarning, stacklevel=2)
        value = getattr(importlib.import_module(home), attr)
        setattr(sys.modules[module], name, value)
        return value

    __getattr__.moved = dict(names)  # type: ignore[attr-defined]  # what test_layers checks
    return __getattr__
