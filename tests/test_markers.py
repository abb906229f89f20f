"""The `slow` marker: registered, and every entry of tests/slow_tests.txt names a real test."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from conftest import PROJECT_ROOT, _slow_ids


def test_slow_marker_is_registered(pytestconfig: pytest.Config) -> None:
    assert any(m.startswith("slow:") for m in pytestconfig.getini("markers"))


def test_every_listed_slow_test_exists() -> None:
    ids = _slow_ids()
    assert ids, "tests/slow_tests.txt lists no test"
    for nodeid in ids:
        path, _, name = nodeid.partition("::")
        file = PROJECT_ROOT / path
        assert file.is_file(), f"slow_tests.txt: {path} does not exist"
        func = name.split("[", 1)[0]
        assert re.search(rf"^def {re.escape(func)}\(", Path(file).read_text(), re.M), \
            f"slow_tests.txt: no test {func} in {path}; remove or rename the entry"
