"""The JSON Schema of the capture directory format ``uvbrdf-capture/1`` and its validator.

Hui et al. (ICCV 2017), Sec. 4: a capture is a set of hand-held flash photos of a planar target
with known intrinsics; :mod:`uvbrdf.capture.files.capture_io` reads its ``capture.json``.  This
module holds the JSON Schema (draft 2020-12) shipped as package data (``capture_schema.json``) and
the
check every ``capture.json`` passes when read or written: a key the format does not define is one
error naming the key and the closest known one (``"flahs"`` -> did you mean ``"flash"``).
"""

from __future__ import annotations

import difflib
import json
import re
from collections.abc import Sequence
from typing import Any

from uvbrdf.errors import UvbrdfError

__all__ = ["capture_schema", "validate_capture_json"]

# -- the JSON Schema ----------------------------------------------------------------------------
_SCHEMA: dict[str, Any] | None = None


def capture_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of ``uvbrdf-capture/1``, shipped as package data.

    Examples
    --------
    >>> s = capture_schema()
    >>> s["title"], s["properties"]["encoding"]["enum"]
    ('uvbrdf-capture/1', ['linear16', 'srgb8', 'raw', 'gamma2.2'])
    """
    global _SCHEMA
    if _SCHEMA is None:
        from importlib import resources

        text = resources.files("uvbrdf.capture.files").joinpath("capture_schema.json").read_text()
        _SCHEMA = json.loads(text)
    return _SCHEMA


def _json_path(path: Sequence[Any]) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def _schema_at(schema: dict[str, Any], path: Sequence[Any]) -> dict[str, Any]:
    """The sub-schema that describes the object at ``path`` (follows properties and items)."""
    s = schema
    for p in path:
        if isinstance(p, int):
            s = s.get("items", {})
        else:
            s = s.get("properties", {}).get(p, {})
        if "$ref" in s:
            s = schema["$defs"][s["$ref"].rsplit("/", 1)[1]]
    return s


def validate_capture_json(d: Any, source: str = "capture.json") -> None:
    """Check a parsed ``capture.json`` against :func:`capture_schema`; one clear error.

    An unknown key names the closest key the format defines (:func:`difflib.get_close_matches`).
    Other problems name the field (``photos[3].exposure_s``) and what it must be.

    Raises
    ------
    UvbrdfError
        ``"<source>: <field>: <problem>"`` for the first problem found.

    Examples
    --------
    >>> good = {"format": "uvbrdf-capture/1", "photos": ["photos/0000.png"]}
    >>> validate_capture_json(good)
    >>> try:
    ...     validate_capture_json(dict(good, flahs={}))
    ... except UvbrdfError as e:
    ...     print(e)
    capture.json: unknown key 'flahs' at the top level; did you mean 'flash'?
    """
    import jsonschema

    schema = capture_schema()
    validator = jsonschema.Draft202012Validator(schema)
    errors = list(validator.iter_errors(d))
    if not errors:
        return
    # an unknown key first (the most common slip), then the most relevant error
    unknown = [e for e in errors if e.validator == "additionalProperties"]
    if unknown:
        e = unknown[0]
        sub = _schema_at(schema, list(e.absolute_path))
        allowed = sorted(sub.get("properties", {}))
        keys = [k for k in e.instance if k not in allowed and not any(
            re.match(p, k) for p in sub.get("patternProperties", {}))]
        key = keys[0] if keys else "?"
        where = _json_path(list(e.absolute_path))
        where = "the top level" if where == "(top level)" else where
        close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
        hint = (f"did you mean {close[0]!r}?" if close else
                f"known keys: {', '.join(allowed)}")
        if not e.absolute_path and not close:
            hint += " (keys of your own must start with 'x-')"
        raise UvbrdfError(f"{source}: unknown key {key!r} at {where}; {hint}")
    e = jsonschema.exceptions.best_match(errors)
    where = _json_path(list(e.absolute_path))
    v, inst = e.validator, e.instance
    shown = json.dumps(inst)
    shown = shown if len(shown) <= 60 else shown[:57] + "..."
    if v == "const":
        msg = f"is {shown}, expected {json.dumps(e.validator_value)}"
    elif v == "enum":
        msg = f"must be one of {', '.join(json.dumps(x) for x in e.validator_value)}, got {shown}"
    elif v == "required":
        missing = [k for k in e.validator_value if k not in inst]
        msg = f"missing field {missing[0]!r}" if missing else e.message
    elif v == "type":
        t = e.validator_value
        t = " or ".join(t) if isinstance(t, list) else t
        msg = f"must be of type {t}, got {shown}"
    elif v in ("minItems", "maxItems"):
        n = e.validator_value
        if n == 1 and v == "minItems":
            msg = f"must not be empty, got {shown}"
        else:
            msg = f"must have {'at least' if v == 'minItems' else 'at most'} {n} entries, " \
                  f"got {shown}"
    elif v in ("minimum", "exclusiveMinimum"):
        op = ">=" if v == "minimum" else ">"
        msg = f"must be {op} {e.validator_value}, got {shown}"
    elif v == "minLength":
        msg = "must not be empty"
    else:
        msg = e.message
    raise UvbrdfError(f"{source}: {where}: {msg}")
