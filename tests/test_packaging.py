"""Packaging: the dataset manifests reach a non-editable install, and manifest_dir() finds them.

The wheel is built (``pip wheel --no-deps``, isolated build backend from the package index) from
a copy of the checkout's packaging inputs in a temporary folder, so the build leaves no
``build/`` or ``*.egg-info`` behind in the shared working tree.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from uvbrdf.errors import UvbrdfError
from uvbrdf.library import data

PROJECT_ROOT = Path(__file__).resolve().parents[1]
NETWORK_HINTS = ("No matching distribution found for setuptools", "NewConnectionError",
                 "Failed to establish a new connection", "Temporary failure in name resolution",
                 "Could not fetch URL")


# ---------------------------------------------------------------------------------------------
# lookup order, with monkeypatched locations
# ---------------------------------------------------------------------------------------------
def _manifests(folder: Path, *names: str) -> Path:
    folder.mkdir(parents=True)
    for n in names:
        (folder / f"{n}.json").write_text(json.dumps({"name": n}))
    return folder


@pytest.fixture
def places(tmp_path, monkeypatch):
    """A fake checkout root and a fake installed package root, neither holding manifests yet."""
    checkout = tmp_path / "checkout"
    package = tmp_path / "site-packages" / "uvbrdf"
    checkout.mkdir()
    package.mkdir(parents=True)
    monkeypatch.setattr(data, "_CHECKOUT_ROOT", checkout)
    monkeypatch.setattr(data, "_PACKAGE_ROOT", package)
    monkeypatch.delenv("UVBRDF_MANIFEST_DIR", raising=False)
    return checkout, package


def test_manifest_dir_lookup_order(places, tmp_path, monkeypatch):
    checkout, package = places
    installed = _manifests(package / "data_manifest", "only-installed")
    assert data.manifest_dir() == installed
    assert data.list_manifests() == ["only-installed"]
    # a data_manifest/ folder beside uvbrdf/ counts as a checkout only with a pyproject.toml
    source = _manifests(checkout / "data_manifest", "in-checkout")
    assert data.manifest_dir() == installed
    (checkout / "pyproject.toml").write_text("[project]\nname = 'uvbrdf'\n")
    assert data.manifest_dir() == source
    assert data.list_manifests() == ["in-checkout"]
    # the environment variable wins over both
    env = _manifests(tmp_path / "mine", "b-mine", "a-mine")
    monkeypatch.setenv("UVBRDF_MANIFEST_DIR", str(env))
    assert data.manifest_dir() == env
    assert data.list_manifests() == ["a-mine", "b-mine"]
    # an empty value is the same as unset
    monkeypatch.setenv("UVBRDF_MANIFEST_DIR", "")
    assert data.manifest_dir() == source


def test_manifest_dir_env_must_be_a_folder(places, tmp_path, monkeypatch):
    checkout, package = places
    _manifests(package / "data_manifest", "x")
    missing = tmp_path / "no-such-folder"
    monkeypatch.setenv("UVBRDF_MANIFEST_DIR", str(missing))
    with pytest.raises(UvbrdfError, match="UVBRDF_MANIFEST_DIR") as e:
        data.manifest_dir()
    assert str(missing) in str(e.value) and "not a folder" in str(e.value)
    with pytest.raises(UvbrdfError, match="not a folder"):
        data.read_manifest("x")


def test_manifest_dir_nowhere_names_every_place(places):
    checkout, package = places
    with pytest.raises(UvbrdfError) as e:
        data.manifest_dir()
    msg = str(e.value)
    assert "UVBRDF_MANIFEST_DIR" in msg
    assert str(checkout / "data_manifest") in msg and str(package / "data_manifest") in msg
    assert "reinstall" in msg
    with pytest.raises(UvbrdfError, match="no dataset manifest folder"):
        data.list_manifests()


def test_this_checkout_reads_the_root_folder(monkeypatch):
    monkeypatch.delenv("UVBRDF_MANIFEST_DIR", raising=False)
    assert data.manifest_dir() == PROJECT_ROOT / "data_manifest"


# ---------------------------------------------------------------------------------------------
# the wheel
# ---------------------------------------------------------------------------------------------
def _copy_packaging_inputs(dst: Path) -> None:
    """The top-level files (pyproject.toml, README.md, ...), uvbrdf/ and data_manifest/."""
    dst.mkdir()
    for p in PROJECT_ROOT.iterdir():
        if p.is_file():
            shutil.copy2(p, dst / p.name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    for folder in ("uvbrdf", "data_manifest"):
        shutil.copytree(PROJECT_ROOT / folder, dst / folder, ignore=ignore)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    _copy_packaging_inputs(src)
    out = tmp / "dist"
    env = {**os.environ, "PIP_NO_INPUT": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1"}
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet", "-w", str(out), str(src)],
        capture_output=True, text=True, timeout=600, env=env, cwd=tmp)
    if r.returncode != 0:
        log = r.stdout + r.stderr
        if any(h in log for h in NETWORK_HINTS):
            pytest.skip(f"cannot build a wheel: the package index is unreachable ({log[-300:]})")
        pytest.fail(f"pip wheel failed (exit {r.returncode}):\n{log[-3000:]}")
    (whl,) = out.glob("uvbrdf-*.whl")
    return whl


def test_wheel_ships_every_manifest_and_every_package(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        sources = sorted((PROJECT_ROOT / "data_manifest").glob("*.json"))
        assert len(sources) >= 2
        for p in sources:
            arc = f"uvbrdf/data_manifest/{p.name}"
            assert arc in names, f"{arc} missing from {wheel.name}"
            assert z.read(arc) == p.read_bytes()
    assert not [n for n in names if n.startswith("data_manifest/")]       # not at top level
    # the explicit package list in pyproject.toml misses no module of the source tree
    modules = {p.relative_to(PROJECT_ROOT).as_posix()
               for p in (PROJECT_ROOT / "uvbrdf").rglob("*.py") if "__pycache__" not in p.parts}
    assert modules and modules <= names, f"not in the wheel: {sorted(modules - names)}"


def test_installed_wheel_finds_its_manifests(wheel, tmp_path):
    """Unpack the wheel as a site-packages folder and use it from a fresh interpreter."""
    site = tmp_path / "site-packages"
    with zipfile.ZipFile(wheel) as z:
        z.extractall(site)
    code = (
        "import json, uvbrdf.library.data as d\n"
        "m = d.read_manifest('merl-nbrdf')\n"
        "print(json.dumps([d.__file__, str(d.manifest_dir()), d.list_manifests(),"
        " m['files'][0]['size']]))\n"
    )
    env = {k: v for k, v in os.environ.items()
           if k not in ("UVBRDF_MANIFEST_DIR", "PYTHONPATH")}
    env["PYTHONPATH"] = str(site)        # sys.path comes before the editable-install finder
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=env, cwd=tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    mod, mdir, names, size = json.loads(r.stdout.strip().splitlines()[-1])
    assert Path(mod).parents[1] == site / "uvbrdf"
    assert Path(mdir) == site / "uvbrdf" / "data_manifest"
    assert names == sorted(p.stem for p in (PROJECT_ROOT / "data_manifest").glob("*.json"))
    assert size == json.loads((PROJECT_ROOT / "data_manifest" / "merl-nbrdf.json")
                              .read_text())["files"][0]["size"]
