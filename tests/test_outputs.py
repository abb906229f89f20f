"""The output transaction (uvbrdf.common.outputs) and the size budget (uvbrdf.common.budget)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uvbrdf.common.budget import check_bytes, max_bytes
from uvbrdf.common.outputs import OutputTransaction, is_project_file, is_project_folder
from uvbrdf.errors import UvbrdfError


def test_an_existing_output_needs_force_then_merges_and_keeps_other_files(tmp_path: Path
                                                                          ) -> None:
    out = tmp_path / "rec"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    (out / "mine.txt").write_text("keep")
    with pytest.raises(UvbrdfError, match="rec: already holds a uvbrdf output; .*--force"):
        OutputTransaction().folder(out)
    with OutputTransaction(force=True) as tx:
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
    with pytest.raises(UvbrdfError, match="--force"):
        OutputTransaction().folder(out, replace=True)
    with OutputTransaction(force=True) as tx:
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


def test_an_existing_project_file_needs_force_and_a_folder_names_the_fix(tmp_path: Path) -> None:
    np.savez(tmp_path / "s.npz", format=np.array("uvbrdf-aligned-stack/1"))
    with pytest.raises(UvbrdfError, match=r"s\.npz: exists \(a uvbrdf output\); .*--force"):
        OutputTransaction().file(tmp_path / "s.npz")
    (tmp_path / "d.npz").mkdir()
    with pytest.raises(UvbrdfError, match=r"a file is expected; .*d\.npz/d\.npz"):
        OutputTransaction().file(tmp_path / "d.npz")
    with OutputTransaction(force=True) as tx:
        np.savez(tx.file(tmp_path / "s.npz"), format=np.array("uvbrdf-aligned-stack/1"), x=1)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.npz", "s.npz"]


def test_partials_name_their_owner_and_stale_ones_are_swept(tmp_path: Path,
                                                           recwarn: pytest.WarningsRecorder
                                                           ) -> None:
    import os

    from uvbrdf.common.outputs import final_name, partial_path, sweep_stale_partials

    tmp = partial_path(tmp_path / "scan")
    assert tmp.name.startswith(f".scan.partial-{os.getpid()}-")
    assert final_name(tmp / "maps" / "n.png") == str(tmp_path / "scan" / "maps" / "n.png")
    dead = tmp_path / ".scan.partial-999999999-5-0"        # no such process
    reused = tmp_path / f".scan.partial-{os.getpid()}-1-0"   # this pid, another start time
    legacy = tmp_path / ".scan.partial-abc123"              # records no owner: kept
    mine = tmp
    for d in (dead, reused, legacy, mine):
        d.mkdir()
    (dead / "big.npy").write_bytes(b"x" * 100)
    (tmp_path / ".stack.partial-999999999-5-0.npz").write_bytes(b"half")
    nested = tmp_path / "..scan.partial-999999999-5-0.partial-999999999-5-1"  # a writer's own
    nested.mkdir()
    other = tmp_path / ".other.partial-999999999-5-0"       # another output's: not ours to sweep
    other.mkdir()
    removed = sweep_stale_partials(tmp_path / "scan")
    assert sorted(p.name for p in removed) == sorted([dead.name, reused.name, nested.name])
    assert legacy.is_dir() and mine.is_dir() and other.is_dir()
    assert [str(w.message) for w in recwarn][-1].startswith("removed 3 stale partial outputs of "
                                                            "stopped commands beside")
    assert [p.name for p in sweep_stale_partials(tmp_path / "stack.npz", say=False)] == [
        ".stack.partial-999999999-5-0.npz"]


def test_a_second_writer_loses_the_race_and_keeps_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    tx = OutputTransaction()
    mine = tx.folder(out)
    (mine / "a.txt").write_text("mine")
    out.mkdir()                                   # another command finished first
    (out / "a.txt").write_text("theirs")
    with pytest.raises(UvbrdfError, match="another command wrote it while this one ran; its "
                                          "output is kept"):
        tx.commit()
    assert (out / "a.txt").read_text() == "theirs"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    f = tmp_path / "s.npz"
    tx = OutputTransaction()
    (tmp := tx.file(f)).write_bytes(b"mine")
    f.write_bytes(b"theirs")
    with pytest.raises(UvbrdfError, match="another command wrote it"):
        tx.commit()
    assert f.read_bytes() == b"theirs" and not tmp.exists()
