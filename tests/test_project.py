"""Project-level checks: environment.yml agrees with pyproject.toml, the README's two commands."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import yaml

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10: pip vendors the same parser
    from pip._vendor import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]


def _split(spec: str) -> tuple[str, str]:
    m = re.match(r"^\s*([A-Za-z0-9_.\-]+)\s*(.*)$", spec)
    assert m, spec
    return m.group(1).lower().replace("_", "-"), m.group(2).replace(" ", "")


def test_environment_yml_matches_pyproject() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wanted = dict(_split(s) for s in project["dependencies"])
    for extra in ("notebooks", "test"):
        wanted.update(_split(s) for s in project["optional-dependencies"][extra])
    env = yaml.safe_load((ROOT / "environment.yml").read_text())
    have: dict[str, str] = {}
    for dep in env["dependencies"]:
        if isinstance(dep, dict):
            for p in dep["pip"]:
                if not p.startswith("-e"):
                    have.update([_split(p)])
        else:
            have.update([_split(dep)])
    have.pop("pip", None)
    python = have.pop("python")
    assert python == project["requires-python"].replace(" ", "")
    assert have == wanted


def test_readme_has_exactly_the_two_setup_commands() -> None:
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```(?:bash|sh|console)?\n(.*?)```", text, flags=re.S)
    setup = [b for b in blocks if "make " in b and "make demo" in b or "make test" in b]
    assert setup, "README needs a code block with `make demo` and `make test`"
    commands = {line.strip() for b in setup for line in b.splitlines() if line.strip()}
    assert {"make demo", "make test"} <= commands


def test_console_script_lists_subcommands() -> None:
    out = subprocess.run([sys.executable, "-m", "uvbrdf.cli.main", "--help"], capture_output=True,
                         text=True, check=True).stdout
    from uvbrdf.cli.main import _available

    for name in _available():
        assert name in out


def test_core_library_imports_without_the_notebook_and_test_extras() -> None:
    """`pip install uvbrdf` without extras: every layer up to the CLI imports."""
    blocked = ["jupyterlab", "ipykernel", "ipywidgets", "nbclient", "nbformat", "jupytext",
               "nbval", "trame", "trame_pyvista", "pytest", "hypothesis", "IPython"]
    code = (
        "import importlib.abc, sys\n"
        f"BLOCKED = {blocked!r}\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path, target=None):\n"
        "        if name.split('.')[0] in BLOCKED:\n"
        "            raise ImportError('blocked: ' + name)\n"
        "sys.meta_path.insert(0, Block())\n"
        "import uvbrdf, uvbrdf.cli.main, uvbrdf.svbrdf.pipeline, uvbrdf.apply.run\n"
        "import uvbrdf.apply.explore, uvbrdf.apply.gltf, uvbrdf.capture.ingest.intake\n"
        "print(uvbrdf.reconstruct.__module__)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=ROOT)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "uvbrdf.svbrdf.pipeline"


def test_make_venv_compiles_the_kernels_once_and_leaves_nothing(tmp_path: Path) -> None:
    """The README's promise: the environment step builds the compiled kernels (cached beside their
    source), so no command or test pays for numba's first compile; the script writes only there."""
    make = (ROOT / "Makefile").read_text()
    stamp_rule = make.split("$(STAMP): pyproject.toml", 1)[1].split("\n\n", 1)[0]
    assert "tools/compile_kernels.py" in stamp_rule
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "compile_kernels.py")],
                         capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "compiled the reconstruction kernels" in out.stdout
    assert list(tmp_path.iterdir()) == []
    cache = ROOT / "uvbrdf" / "svbrdf" / "__pycache__"
    for module in ("kernel", "few_photo_kernel"):
        assert list(cache.glob(f"{module}.*.nbi")), module
