"""Shared fixtures: where the read-only reference data lives, and a headless setup."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[1]

os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
os.environ.setdefault("MPLBACKEND", "Agg")


def shared_path() -> Path:
    """The reference-data folder: $UVBRDF_SHARED_DIR, else <project>/../shared."""
    return Path(os.environ.get("UVBRDF_SHARED_DIR", PROJECT_ROOT.parent / "shared")).resolve()


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """Path of the read-only reference data (../shared); skips the test when it is absent."""
    p = shared_path()
    if not (p / "README.md").is_file():
        pytest.skip(f"reference data not found at {p} (set UVBRDF_SHARED_DIR)")
    return p


@pytest.fixture
def cache_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh, empty uvbrdf cache directory for tests that must not see the user's cache."""
    d = tmp_path / "uvbrdf-cache"
    monkeypatch.setenv("UVBRDF_CACHE_DIR", str(d))
    return d
