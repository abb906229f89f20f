"""The one-way flow of the package: no module imports from a later layer (uvbrdf.layers)."""

from __future__ import annotations

from pathlib import Path

import pytest

from uvbrdf.layers import LAYERS, layer_of, may_import, module_imports, module_name

PKG = Path(__file__).resolve().parents[1] / "uvbrdf"


MODULES = sorted(p for p in PKG.rglob("*.py"))


def test_every_module_is_in_a_layer():
    for path in MODULES:
        layer_of(module_name(path, PKG.parent))  # raises for a module in no layer


def test_every_layer_is_a_subpackage():
    for layer in LAYERS:
        assert (PKG / layer / "__init__.py").is_file(), layer


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PKG)))
def test_no_module_imports_downstream(path):
    me = module_name(path, PKG.parent)
    bad = [f"line {line}: {name} ({layer_of(name)})"
           for line, name in module_imports(path, PKG.parent) if not may_import(me, name)]
    assert not bad, f"{me} ({layer_of(me)}) imports from a later layer: " + "; ".join(bad)


def test_the_checker_catches_a_downstream_import(tmp_path):
    pkg = tmp_path / "uvbrdf" / "brdf"
    pkg.mkdir(parents=True)
    bad = pkg / "bad.py"
    bad.write_text("def f():\n    from ..svbrdf.result import Reconstruction\n")
    (name,) = [n for _, n in module_imports(bad, tmp_path)]
    assert name == "uvbrdf.svbrdf.result"
    assert not may_import(module_name(bad, tmp_path), name)
    assert not may_import("uvbrdf.brdf.grid", "uvbrdf.svbrdf.result")
    assert not may_import("uvbrdf.common.npzio", "uvbrdf.brdf.grid")
    assert may_import("uvbrdf.cli.main", "uvbrdf.apply.traits")


def test_architecture_module_table_is_current():
    """docs/architecture.md lists every module, as tools/import_graph.py generates it."""
    import subprocess
    import sys

    tool = PKG.parent / "tools" / "import_graph.py"
    out = subprocess.run([sys.executable, str(tool), "--check"], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
