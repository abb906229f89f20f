"""Faults a user's machine makes, tried on the command line: stop signals, SIGKILL, a full disk,
two commands writing one output at once.

Each test runs the CLI in a child process (``python -m uvbrdf.cli``) where a real signal has to
be delivered, on tiny inputs (a rectified simulation of a few 8 x 8 photos).  A child that must
be stopped at a known moment runs the CLI with the stack writer replaced by one that writes half
a file, says ``READY`` and waits: the signal then arrives while an output is half-written, the
moment that matters.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from uvbrdf.cli.main import main

SIM = ["--rectified", "--photos", "3", "--scene-resolution", "8", "--library-resolution",
       "coarse", "--novel", "0", "--no-progress"]

#: the CLI with AlignedStack.save stalled half-way (prints READY, then waits to be stopped)
STALLED = textwrap.dedent("""
    import sys, time
    from pathlib import Path
    from uvbrdf.capture.stack import AlignedStack

    def stalled(self, path):
        Path(path).write_bytes(b"half a stack")
        print("READY", flush=True)
        time.sleep(120)

    AlignedStack.save = stalled
    from uvbrdf.cli.main import main
    sys.exit(main(sys.argv[1:]))
""")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _stalled(argv: list[str], cwd: Path) -> subprocess.Popen[str]:
    p = subprocess.Popen([sys.executable, "-c", STALLED, *argv], cwd=cwd, env=_env(),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout is not None
    line = p.stdout.readline()        # blocks until the stack is half-written
    if "READY" not in line:
        p.kill()
        raise AssertionError(f"the child did not reach the stack writer: {line!r} "
                             f"{p.communicate()[1]}")
    return p


def _left(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("sig, status", [(signal.SIGTERM, 143), (signal.SIGHUP, 129)])
def test_stop_signal_leaves_nothing(tmp_path: Path, sig: signal.Signals, status: int) -> None:
    p = _stalled(["simulate", "--out", str(tmp_path / "out"), *SIM], tmp_path)
    assert any(n.startswith(".out.partial-") for n in _left(tmp_path))
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    assert p.returncode == status, err
    assert f"uvbrdf simulate: stopped by {sig.name}; nothing was written" in err
    assert "Traceback" not in err
    assert _left(tmp_path) == []


def test_sigkill_partial_is_swept_by_the_next_command(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    p = _stalled(["simulate", "--out", str(tmp_path / "out"), *SIM], tmp_path)
    p.kill()                                   # SIGKILL: no clean-up possible
    p.communicate(timeout=60)
    stale = [n for n in _left(tmp_path) if n.startswith(".out.partial-")]
    assert len(stale) == 1 and stale[0].startswith(f".out.partial-{p.pid}-")
    # a running command's partial beside it is not touched
    alive = tmp_path / f".out.partial-{os.getppid()}-0-0"
    alive.mkdir()
    assert main(["simulate", "--out", str(tmp_path / "out"), *SIM]) == 0
    err = capsys.readouterr().err
    lines = [s for s in err.splitlines() if "stale partial" in s]
    assert lines == [f"uvbrdf simulate: warning: removed 1 stale partial output of stopped "
                     f"commands beside {tmp_path / 'out'} ({stale[0]})"]
    assert _left(tmp_path) == [alive.name, "out"]
    assert (tmp_path / "out" / "stack.npz").is_file()


def _mount_tmpfs(where: Path, size: str) -> bool:
    where.mkdir()
    if os.geteuid() != 0:
        return False
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                       capture_output=True)
    return r.returncode == 0


def test_full_disk_one_line_and_nothing_left(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """A real full disk: a 16 KiB tmpfs, too small for the target's PDF."""
    disk = tmp_path / "disk"
    if not _mount_tmpfs(disk, "16k"):
        pytest.skip("cannot mount a tmpfs here (not root); test_full_disk_during_a_stack "
                    "raises ENOSPC from the writer instead")
    try:
        status = main(["target", "--out", str(disk / "t.pdf"), "--dpi", "150"])
        err = capsys.readouterr().err
        assert status == 2, err
        lines = [s for s in err.splitlines() if s.startswith("uvbrdf target:")]
        assert len(lines) == 1 and "no space left on the device" in lines[0], err
        assert "free some space" in lines[0] and "Traceback" not in err
        assert _left(disk) == []
    finally:
        import gc

        gc.collect()                   # a writer that failed may still hold its file open
        subprocess.run(["umount", "-l", str(disk)], check=False)


def test_full_disk_during_a_stack(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    """ENOSPC raised while the stack's archive is written (a write that fails as on a full
    disk, where a tmpfs cannot be mounted or would not be reached at this size): one line."""
    import errno
    import zipfile

    real_open = zipfile.ZipFile.open

    def full(self: zipfile.ZipFile, name: object, mode: str = "r", **k: object) -> object:
        if mode == "w":
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_open(self, name, mode, **k)  # type: ignore[arg-type]

    monkeypatch.setattr(zipfile.ZipFile, "open", full)
    assert main(["simulate", "--out", str(tmp_path / "out"), *SIM]) == 2
    err = capsys.readouterr().err
    assert [s for s in err.splitlines() if s.startswith("uvbrdf simulate: error")] == [
        "uvbrdf simulate: error: no space left on the device; nothing was written: free some "
        "space or choose an --out on another disk"]
    assert _left(tmp_path) == []


def test_two_commands_onto_one_out(tmp_path: Path) -> None:
    """Both start before either finishes: one output wins whole, the other fails clearly."""
    argv = [sys.executable, "-m", "uvbrdf.cli", "simulate", "--out", str(tmp_path / "out"), *SIM]
    procs = [subprocess.Popen(argv, cwd=tmp_path, env=_env(), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    res = [(p.wait(timeout=110), p.communicate()[1]) for p in procs]
    codes = sorted(r[0] for r in res)
    assert codes in ([0, 0], [0, 2]), res
    for code, err in res:
        if code == 2:
            msg = [s for s in err.splitlines() if s.startswith("uvbrdf simulate: error")]
            assert len(msg) == 1 and "--force" in msg[0], err
            assert ("another command wrote it while this one ran" in msg[0]
                    or "already holds a uvbrdf output" in msg[0]), msg
    assert _left(tmp_path) == ["out"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["gt.npz", "stack.npz"]
    from uvbrdf.capture.stack import AlignedStack

    assert AlignedStack.load(tmp_path / "out" / "stack.npz").n_photos == 3
