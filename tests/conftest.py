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


def random_cook_torrance(n: int, seed: int, grid):  # noqa: ANN001, ANN201
    """``n`` seeded random Cook-Torrance tables on ``grid`` (Schlick Fresnel), float32, -1 below
    the horizon (MERL's convention): a measured-like library for the recovery tests."""
    import numpy as np

    from uvbrdf.brdf.models import CookTorrance

    rng = np.random.default_rng(seed)
    th, td, pd = grid.angles()
    up = grid.above_horizon()
    out = []
    for _ in range(n):
        ct = CookTorrance(rho_d=rng.uniform(0.02, 0.3, 3), F0=rng.uniform(0.05, 0.9, 3),
                          m=rng.uniform(0.08, 0.5), fresnel="schlick")
        out.append(np.where(up[:, None], ct.eval_angles(th, td, pd), -1.0))
    return np.stack(out).astype(np.float32)


@pytest.fixture(scope="session")
def ct_library():  # noqa: ANN201
    """:func:`random_cook_torrance`, for tests: ``ct_library(n, seed, grid)``."""
    return random_cook_torrance


# -- the `slow` marker ----------------------------------------------------------------------------
#: Tests measured at more than ~3 s on the 2-core development machine, one pytest node id (or
#: id prefix, covering every parametrisation) a line in ``tests/slow_tests.txt``; they, and every
#: notebook cell, get the ``slow`` marker, so ``pytest -m "not slow"`` is the fast suite (``make
#: test`` still runs everything).
SLOW_LIST = Path(__file__).with_name("slow_tests.txt")


def _slow_ids() -> tuple[str, ...]:
    if not SLOW_LIST.is_file():
        return ()
    lines = (ln.split("#", 1)[0].strip() for ln in SLOW_LIST.read_text().splitlines())
    return tuple(ln for ln in lines if ln)


# -- parallel workers (pytest-xdist, ``make test``: ``-n 2 --dist loadgroup``) -------------------
#: files whose tests are independent runs (each its own subprocess, no shared expensive
#: fixture), handed to the workers one test at a time; every other file's tests stay together
#: on one worker, so that a notebook's cells run in order in one kernel and a module-scoped
#: fixture is built once
SPREAD_FILES = ("tests/test_benchmarks.py",)


@pytest.hookimpl(tryfirst=True)  # before `-m` deselects by marker
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark the tests listed in ``slow_tests.txt`` and all notebook cells ``slow``; group each
    file's tests for the parallel workers (:data:`SPREAD_FILES` excepted)."""
    slow = _slow_ids()
    for item in items:
        nodeid = item.nodeid
        file = nodeid.split("::", 1)[0]
        if file.endswith(".ipynb") or any(
                nodeid == s or nodeid.startswith(s + "[") for s in slow):
            item.add_marker(pytest.mark.slow)
        if file not in SPREAD_FILES:
            item.add_marker(pytest.mark.xdist_group(file))
