"""The output transaction (uvbrdf.common.outputs) and the size budget (uvbrdf.common.budget)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uvbrdf.common.budget import check_bytes, max_bytes
from uvbrdf.common.outputs import OutputTransaction, is_project_file, is_project_folder
from uvbrdf.errors import UvbrdfError


def test_folder_merges_into_a_project_folder_and_keeps_other_files(tmp_path: Path) -> None:
    out = tmp_path / "rec"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    (out / "mine.txt").write_text("keep")
    with OutputTransaction() as tx:
        d = tx.folder(out)
        (d / "summary.json").write_text('{"new": 1}')
        assert not (out / "summary.json").read_text().startswith('{"new"')  # not yet moved
    assert (out / "summary.json").read_text() == '{"new": 1}'
    assert (out / "mine.txt").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec"]


def test_replace_swaps_the_whole_folder(tmp_path: Path) -> None:
    out = tmp_path / "cap"
    out.mkdir()
    (out / "capture.json").write_text("{}")
    (out / "old.png").write_text("x")
    with OutputTransaction() as tx:
        d = tx.folder(out, replace=True)
        (d / "capture.json").write_text('{"v": 2}')
    assert sorted(p.name for p in out.iterdir()) == ["capture.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap"]


def test_failure_removes_temporaries_and_created_parents(tmp_path: Path) -> None:
    deep = tmp_path / "a" / "b" / "out.npz"
    with pytest.raises(RuntimeError), OutputTransaction() as tx:
        f = tx.file(deep)
        np.savez(f, x=np.arange(3))
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_files_in_a_shared_folder(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with OutputTransaction() as tx:
        d = tx.files_in(tmp_path, ["fig.png"])
        (d / "fig.png").write_bytes(b"png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig.png", "notes.txt"]
    (tmp_path / "table.csv").write_text("user data")
    with pytest.raises(UvbrdfError, match="table.csv: exists and is not a uvbrdf output"):
        OutputTransaction().files_in(tmp_path, ["table.csv"])
    with OutputTransaction(force=True) as tx:
        (tx.files_in(tmp_path, ["table.csv"]) / "table.csv").write_text("ours")
    assert (tmp_path / "table.csv").read_text() == "ours"


def test_force_replaces_a_file_by_a_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.write_text("a file")
    with pytest.raises(UvbrdfError, match="is a file"):
        OutputTransaction().folder(out)
    with OutputTransaction(force=True) as tx:
        (tx.folder(out) / "a.txt").write_text("x")
    assert (out / "a.txt").is_file()


def test_project_outputs_are_recognised(tmp_path: Path) -> None:
    np.savez(tmp_path / "s.npz", format=np.array("uvbrdf-aligned-stack/1"))
    np.savez(tmp_path / "plain.npz", x=np.zeros(2))
    (tmp_path / "t.npz").write_text("text")
    assert is_project_file(tmp_path / "s.npz")
    assert not is_project_file(tmp_path / "plain.npz") and not is_project_file(tmp_path / "t.npz")
    assert is_project_folder(tmp_path)
    (tmp_path / "s.npz").unlink()
    assert not is_project_folder(tmp_path)


def test_budget_limit_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("UVBRDF_MAX_BYTES", "1.5G")
    assert max_bytes() == int(1.5 * 1024**3)
    check_bytes(1024**3, "--x", "smaller")
    with pytest.raises(UvbrdfError, match=r"--x: needs about 2\.0 GiB, over the memory limit "
                                          r"1\.5 GiB \(\$UVBRDF_MAX_BYTES\); smaller, or raise"):
        check_bytes(2 * 1024**3, "--x", "smaller")
    with pytest.raises(UvbrdfError, match="--x"):
        check_bytes(float("nan"), "--x", "smaller")
    monkeypatch.delenv("UVBRDF_MAX_BYTES")
    assert max_bytes() > 0
