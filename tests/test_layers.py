"""The one-way flow of the package: no module imports from a later layer (uvbrdf.layers)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from uvbrdf.layers import LAYERS, layer_of, may_import

PKG = Path(__file__).resolve().parents[1] / "uvbrdf"


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> list[tuple[int, str]]:
    """Every uvbrdf module a file imports (top level and inside functions), with line numbers."""
    tree = ast.parse(path.read_text(), filename=str(path))
    me = _module_name(path)
    package = me if path.name == "__init__.py" else me.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("uvbrdf")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.startswith("uvbrdf"):
                out.append((node.lineno, name))
    return out


MODULES = sorted(p for p in PKG.rglob("*.py"))


def test_every_module_is_in_a_layer():
    for path in MODULES:
        layer_of(_module_name(path))  # raises for a module in no layer


def test_every_layer_is_a_subpackage():
    for layer in LAYERS:
        assert (PKG / layer / "__init__.py").is_file(), layer


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PKG)))
def test_no_module_imports_downstream(path):
    me = _module_name(path)
    bad = [f"line {line}: {name} ({layer_of(name)})" for line, name in _imports(path)
           if not may_import(me, name)]
    assert not bad, f"{me} ({layer_of(me)}) imports from a later layer: " + "; ".join(bad)


def test_the_checker_catches_a_downstream_import(tmp_path):
    assert not may_import("uvbrdf.brdf.grid", "uvbrdf.svbrdf.result")
    assert not may_import("uvbrdf.common.npzio", "uvbrdf.brdf.grid")
    assert may_import("uvbrdf.cli.main", "uvbrdf.apply.traits")
