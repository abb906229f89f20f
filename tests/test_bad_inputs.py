"""A catalogue of bad and edge inputs, tried as a new user would, across every sub-command.

Each case runs the command line in-process and asserts its exit status, that standard error holds
exactly one ``uvbrdf CMD: error: ...`` line (no traceback) naming the file or argument and the
fix, and that no output is left behind (nothing at ``--out``, no temporary sibling; a file that
was there before is untouched).  Cases that need a real capture result share one tiny simulated
stack (8 x 8 pixels, 5 photos) and its reconstruction, built once per session.  A second table
tries the library's file readers directly.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from uvbrdf.cli.main import main
from uvbrdf.errors import UvbrdfError

COARSE = ["--resolution", "coarse"]
REC = ["--resolution", "coarse", "-k", "3", "--regularization", "0", "--no-progress"]
SIM = ["--library-resolution", "coarse", "--scene-resolution", "8", "--photos", "2",
       "--novel", "0", "--supersample", "1", "--size", "64x48"]


# ------------------------------------------------------------------------------------------------
# session inputs: one tiny simulated stack, its reconstruction, a few captures
# ------------------------------------------------------------------------------------------------
@dataclass
class Base:
    root: Path
    stack: Path
    rec: Path
    arrays: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)

    def npz(self, which: str, dst: Path, **changes: Any) -> Path:
        """A copy of the stack or reconstruction file with arrays replaced (None = removed)."""
        data = dict(self.arrays[which])
        for k, v in changes.items():
            if v is None:
                data.pop(k, None)
            else:
                data[k] = v
        dst.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(dst, **data)
        return dst


@pytest.fixture(scope="session")
def base(tmp_path_factory: pytest.TempPathFactory) -> Base:
    root = tmp_path_factory.mktemp("bad-inputs")
    assert main(["simulate", "--rectified", "--out", str(root / "sim"), "--photos", "5",
                 "--scene-resolution", "8", "--library-resolution", "coarse", "--novel",
                 "0"]) == 0
    stack = root / "sim" / "stack.npz"
    assert main(["reconstruct", str(stack), "--out", str(root / "rec"), *REC]) == 0
    b = Base(root, stack, root / "rec" / "reconstruction.npz")
    for k, p in (("stack", b.stack), ("rec", b.rec)):
        with np.load(p) as z:
            b.arrays[k] = {n: z[n] for n in z.files}
    return b


def _write_capture(d: Path, n: int, kind: str = "rectified", grey: bool = False,
                   below: bool = False) -> Path:
    from uvbrdf.capture.files.capture_io import write_capture

    rng = np.random.default_rng(0)
    if kind == "photos":
        imgs = [np.full((48, 64, 3), 0.3, np.float32) for _ in range(n)]
        from uvbrdf.capture.printed_target.target_layout import default_layout

        return write_capture(d, imgs, target=default_layout("A4"))
    imgs = [rng.uniform(0.05, 0.5, (8, 8, 3)).astype(np.float32) for _ in range(n)]
    if grey:
        imgs = [np.repeat(im[..., :1], 3, axis=-1) for im in imgs]
    cps = np.array([[0.01 * i, 0, 0.3] for i in range(n)])
    if below:
        cps[0, 2] = -0.3
    return write_capture(d, imgs, kind="rectified", plane=(0.04, 0.04), camera_positions=cps,
                         light_positions=cps + [0.01, 0, 0])


# ------------------------------------------------------------------------------------------------
# the catalogue
# ------------------------------------------------------------------------------------------------
@dataclass
class Case:
    id: str
    argv: Callable[[Base, Path], list[str]]
    expect: tuple[str, ...]           # fragments of the one message line
    status: int = 2
    out: str | None = "out"           # what must not be left (relative to the case folder)
    before: Callable[[Path], None] | None = None   # creates a file that must stay untouched


def _text(path: Path, text: str = "mine") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def _pickled(path: Path) -> Path:
    np.savez(path, format=np.array("uvbrdf-aligned-stack/1"),
             intensities=np.array([{"a": 1}], dtype=object))
    return path


def _nan_normals(b: Base, w: Path) -> Path:
    n = b.arrays["rec"]["normals"].copy()
    n[:] = np.nan
    return b.npz("rec", w / "r.npz", normals=n)


def _zero_normals(b: Base, w: Path) -> Path:
    n = b.arrays["rec"]["normals"].copy()
    n[2, 3] = 0.0
    return b.npz("rec", w / "r.npz", normals=n)


def _nan_abundances(b: Base, w: Path) -> Path:
    return b.npz("rec", w / "r.npz", abundances=np.full_like(b.arrays["rec"]["abundances"],
                                                              np.nan))


def _stack_with(b: Base, w: Path, **changes: Any) -> Path:
    return b.npz("stack", w / "s.npz", **changes)


def _few_photos(b: Base, w: Path, q: int) -> Path:
    a = b.arrays["stack"]
    return _stack_with(b, w, **{k: a[k][:q] for k in (
        "intensities", "valid", "camera_positions", "light_positions", "light_intensities",
        "light_axes")})


def _below(b: Base, w: Path, which: str) -> Path:
    a = b.arrays[which]["camera_positions"].copy()
    a[1, 2] = -abs(a[1, 2])
    return b.npz(which, w / ("s.npz" if which == "stack" else "r.npz"), camera_positions=a)


def _nan_intensity(b: Base, w: Path) -> Path:
    i = b.arrays["stack"]["intensities"].copy()
    i[0, 1, 1] = np.nan
    v = b.arrays["stack"]["valid"].copy()
    v[0, 1, 1] = True
    return _stack_with(b, w, intensities=i, valid=v)


def _table(w: Path, fill: float, m: int = 3) -> Path:
    t = np.full((m, 4 * 3 * 2, 3), fill, np.float32)
    np.savez(w / "t.npz", table=t, grid=np.array([4, 3, 2]))
    return w / "t.npz"


def _csv(w: Path, rows: list[str], header: str = "theta_h_deg,r,g,b") -> Path:
    return _text(w / "s.csv", "\n".join([header, *rows]) + "\n")


GOOD_ROWS = [f"{t},{0.1 + 2 * np.exp(-t / 5):.5f},{0.1 + 2 * np.exp(-t / 5):.5f},"
             f"{0.1 + 2 * np.exp(-t / 5):.5f}" for t in range(0, 80, 5)]
RAD_ROWS = [f"{np.radians(t):.5f},0.5,0.5,0.5" for t in range(0, 80, 5)]

S = str
CASES: list[Case] = [
    # ---- target ------------------------------------------------------------------------------
    Case("target-dpi-0", lambda b, w: ["target", "--out", S(w / "out.pdf"), "--dpi", "0"],
         ("--dpi", "positive"), out="out.pdf"),
    Case("target-dpi-negative", lambda b, w: ["target", "--out", S(w / "out.pdf"), "--dpi",
                                              "-5"], ("--dpi",), out="out.pdf"),
    Case("target-dpi-nan", lambda b, w: ["target", "--out", S(w / "out.pdf"), "--dpi", "nan"],
         ("--dpi",), out="out.pdf"),
    Case("target-dpi-200000", lambda b, w: ["target", "--out", S(w / "out.pdf"), "--dpi",
                                            "200000"],
         ("--dpi 200000", "needs about", "TiB", "UVBRDF_MAX_BYTES", "smaller --dpi"),
         out="out.pdf"),
    Case("target-out-under-a-file", lambda b, w: ["target", "--out", S(_text(w / "f") / "t.pdf")],
         ("--out", "is a file"), out="f/t.pdf"),
    Case("target-out-existing-file", lambda b, w: ["target", "--out", S(w / "out.pdf")],
         ("--out", "out.pdf", "exists", "--force"), out=None,
         before=lambda w: _text(w / "out.pdf") and None),
    Case("target-out-is-a-folder", lambda b, w: ["target", "--out",
                                                 S(_mkdir(w / "out.pdf"))],
         ("--out", "is a folder"), out=None),
    Case("target-out-unwritable", lambda b, w: ["target", "--out", "/proc/uvbrdf/t.pdf"],
         ("--out", "/proc/uvbrdf", "choose a writable place"), out=None),
    Case("target-window-too-big", lambda b, w: ["target", "--out", S(w / "out.pdf"),
                                                "--window-mm", "500", "500"],
         ("do not fit", "--window-mm"), out="out.pdf"),
    Case("target-square-negative", lambda b, w: ["target", "--out", S(w / "out.pdf"),
                                                 "--square-mm", "-1"],
         ("must be positive",), out="out.pdf"),
    Case("target-unknown-paper", lambda b, w: ["target", "--out", S(w / "out.pdf"), "--paper",
                                               "B5"], ("--paper", "invalid choice"),
         out="out.pdf"),
    # ---- simulate ----------------------------------------------------------------------------
    Case("simulate-novel-negative", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM,
                                                  "--novel", "-2"], ("--novel", ">= 0")),
    Case("simulate-falloff-negative", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM,
                                                    "--falloff", "-2"], ("--falloff", ">= 0")),
    Case("simulate-falloff-nan", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM,
                                               "--falloff", "nan"], ("--falloff",)),
    Case("simulate-size-200000", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM,
                                               "--size", "200000x200000"],
         ("--size 200000x200000", "needs about", "smaller --size")),
    Case("simulate-scene-resolution-huge", lambda b, w: ["simulate", "--out", S(w / "out"),
                                                         *SIM, "--scene-resolution", "2000000"],
         ("--scene-resolution 2000000", "needs about")),
    Case("simulate-rectified-photos-2e9", lambda b, w: ["simulate", "--out", S(w / "out"),
                                                        *SIM, "--rectified", "--photos",
                                                        "2000000000"],
         ("--photos 2000000000", "needs about", "fewer --photos")),
    Case("simulate-photos-0", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM,
                                            "--photos", "0"], ("--photos", ">= 1")),
    Case("simulate-noise-negative", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM,
                                                  "--noise", "-1"], ("--noise",)),
    Case("simulate-supersample-0", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM,
                                                 "--supersample", "0"], ("--supersample",)),
    Case("simulate-size-garbage", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM,
                                                "--size", "big"], ("WIDTHxHEIGHT",)),
    Case("simulate-scene-unknown", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM,
                                                 "--scene", "marble"], ("--scene", "marble")),
    Case("simulate-scene-resolution-4", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM,
                                                      "--scene-resolution", "4"],
         ("--scene-resolution", ">= 8")),
    Case("simulate-workers-0", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM,
                                             "--workers", "0"], ("--workers",)),
    Case("simulate-flash-offset-nan", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM,
                                                    "--flash-offset-mm", "nan"],
         ("--flash-offset-mm",)),
    Case("simulate-out-is-a-file", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM],
         ("--out", "is a file", "--force"), out=None, before=lambda w: _text(w / "out") and None),
    Case("simulate-rectified-into-foreign-folder",
         lambda b, w: ["simulate", "--rectified", "--out", S(w / "out"), *SIM],
         ("--out", "not empty", "--force"), out=None,
         before=lambda w: _text(w / "out" / "notes.txt") and None),
    Case("simulate-out-unwritable", lambda b, w: ["simulate", "--out", "/proc/uvbrdf-sim",
                                                  *SIM], ("--out", "/proc/uvbrdf-sim"),
         out=None),
    Case("simulate-unknown-library", lambda b, w: ["simulate", "--out", S(w / "out"), *SIM,
                                                   "--library", "nosuch"], ("nosuch",)),
    # ---- align -------------------------------------------------------------------------------
    Case("align-missing-capture", lambda b, w: ["align", S(w / "nope"), "--out",
                                                S(w / "out.npz")], ("nope",), out="out.npz"),
    Case("align-folder-without-capture-json", lambda b, w: ["align", S(_mkdir(w / "empty")),
                                                            "--out", S(w / "out.npz")],
         ("empty", "capture.json"), out="out.npz"),
    Case("align-capture-json-garbage",
         lambda b, w: ["align", S(_text(w / "c" / "capture.json", "{oops").parent), "--out",
                       S(w / "out.npz")], ("capture.json",), out="out.npz"),
    Case("align-mm-per-pixel-0", lambda b, w: ["align", S(w), "--out", S(w / "out.npz"),
                                               "--mm-per-pixel", "0"],
         ("--mm-per-pixel", "positive"), out="out.npz"),
    Case("align-mm-per-pixel-negative", lambda b, w: ["align", S(w), "--out", S(w / "out.npz"),
                                                      "--mm-per-pixel", "-1"],
         ("--mm-per-pixel",), out="out.npz"),
    Case("align-mm-per-pixel-tiny",
         lambda b, w: ["align", S(_write_capture(w / "cap", 2, "photos")), "--out",
                       S(w / "out.npz"), "--mm-per-pixel", "0.00001"],
         ("--mm-per-pixel 1e-05", "needs about", "larger --mm-per-pixel"), out="out.npz"),
    Case("align-min-photos-0", lambda b, w: ["align", S(w), "--out", S(w / "out.npz"),
                                             "--min-photos", "0"], ("--min-photos",),
         out="out.npz"),
    Case("align-out-existing-foreign-file",
         lambda b, w: ["align", S(_write_capture(w / "cap", 3)), "--out", S(w / "out.npz")],
         ("--out", "out.npz", "exists", "--force"), out=None,
         before=lambda w: _text(w / "out.npz") and None),
    Case("align-out-is-a-folder",
         lambda b, w: ["align", S(_write_capture(w / "cap", 3)), "--out",
                       S(_mkdir(w / "o.npz"))], ("--out", "is a folder"), out=None),
    Case("align-out-under-a-file",
         lambda b, w: ["align", S(_write_capture(w / "cap", 3)), "--out",
                       S(_text(w / "f") / "s.npz")], ("--out", "is a file"), out="f/s.npz"),
    Case("align-out-unwritable",
         lambda b, w: ["align", S(_write_capture(w / "cap", 3)), "--out", "/proc/uvbrdf/s.npz"],
         ("--out", "/proc/uvbrdf"), out=None),
    Case("align-two-blank-photos",
         lambda b, w: ["align", S(_write_capture(w / "cap", 2, "photos")), "--out",
                       S(w / "out.npz"), "--no-progress"],
         ("cap", "usable photos", "need >= 3", "no board of the target found in 2 photos "
          "(0000.png, 0001.png)", "not in view", "too dark", "too small in the frame"),
         out="out.npz"),
    Case("align-one-rectified-photo",
         lambda b, w: ["align", S(_write_capture(w / "cap", 1)), "--out", S(w / "out.npz")],
         ("only 1 usable photo (need >= 3)", "take more photos"), out="out.npz"),
    Case("align-two-rectified-photos",
         lambda b, w: ["align", S(_write_capture(w / "cap", 2)), "--out", S(w / "out.npz")],
         ("only 2 usable photos (need >= 3)", "take more photos"), out="out.npz"),
    Case("align-camera-below-plane",
         lambda b, w: ["align", S(_write_capture(w / "cap", 3, below=True)), "--out",
                       S(w / "out.npz")], ("capture.json", "above the plane"), out="out.npz"),
    # ---- reconstruct -------------------------------------------------------------------------
    Case("reconstruct-missing-input", lambda b, w: ["reconstruct", S(w / "nope.npz"), "--out",
                                                    S(w / "out"), *REC], ("nope.npz",)),
    Case("reconstruct-text-named-npz",
         lambda b, w: ["reconstruct", S(_text(w / "s.npz", "hello")), "--out", S(w / "out"),
                       *REC], ("s.npz", "not an .npz archive")),
    Case("reconstruct-pickled-arrays",
         lambda b, w: ["reconstruct", S(_pickled(w / "s.npz")), "--out", S(w / "out"), *REC],
         ("s.npz", "pickled", "never loads")),
    Case("reconstruct-stack-missing-array",
         lambda b, w: ["reconstruct", S(_stack_with(b, w, light_positions=None)), "--out",
                       S(w / "out"), *REC], ("s.npz", "'light_positions'", "uvbrdf align")),
    Case("reconstruct-stack-corrupt-meta",
         lambda b, w: ["reconstruct", S(_stack_with(b, w, meta=np.array("{broken"))), "--out",
                       S(w / "out"), *REC], ("s.npz", "'meta' is not valid JSON")),
    Case("reconstruct-stack-meta-not-text",
         lambda b, w: ["reconstruct", S(_stack_with(b, w, meta=np.zeros(3))), "--out",
                       S(w / "out"), *REC], ("s.npz", "'meta' must be one JSON string")),
    Case("reconstruct-camera-below-plane",
         lambda b, w: ["reconstruct", S(_below(b, w, "stack")), "--out", S(w / "out"), *REC],
         ("s.npz", "camera_positions", "below the sample plane")),
    Case("reconstruct-one-photo",
         lambda b, w: ["reconstruct", S(_few_photos(b, w, 1)), "--out", S(w / "out"), *REC],
         ("1 photo,", "need >= 3", "capture more photos")),
    Case("reconstruct-two-photos",
         lambda b, w: ["reconstruct", S(_few_photos(b, w, 2)), "--out", S(w / "out"), *REC],
         ("2 photos", "need >= 3")),
    Case("reconstruct-nan-cameras",
         lambda b, w: ["reconstruct", S(_stack_with(b, w, camera_positions=np.full((5, 3),
                                                                                    np.nan))),
                       "--out", S(w / "out"), *REC], ("s.npz", "camera_positions", "NaN")),
    Case("reconstruct-nan-valid-intensity",
         lambda b, w: ["reconstruct", S(_nan_intensity(b, w)), "--out", S(w / "out"), *REC],
         ("s.npz", "NaN or infinite intensities")),
    Case("reconstruct-intensities-3d",
         lambda b, w: ["reconstruct", S(_stack_with(b, w, intensities=np.ones((5, 8, 8)))),
                       "--out", S(w / "out"), *REC], ("s.npz", "intensities must be")),
    Case("reconstruct-valid-not-bool",
         lambda b, w: ["reconstruct", S(_stack_with(b, w, valid=np.array(["x"] * 320).reshape(
             5, 8, 8))), "--out", S(w / "out"), *REC], ("s.npz", "valid", "dtype")),
    Case("reconstruct-reconstruction-given-as-stack",
         lambda b, w: ["reconstruct", S(b.rec), "--out", S(w / "out"), *REC],
         ("reconstruction.npz", "not a aligned stack")),
    Case("reconstruct-out-is-a-file",
         lambda b, w: ["reconstruct", S(b.stack), "--out", S(w / "out"), *REC],
         ("--out", "is a file"), out=None, before=lambda w: _text(w / "out") and None),
    Case("reconstruct-out-foreign-folder",
         lambda b, w: ["reconstruct", S(b.stack), "--out", S(w / "out"), *REC],
         ("--out", "not empty"), out=None,
         before=lambda w: _text(w / "out" / "holiday.jpg") and None),
    Case("reconstruct-out-unwritable",
         lambda b, w: ["reconstruct", S(b.stack), "--out", "/proc/uvbrdf-rec", *REC],
         ("--out", "/proc/uvbrdf-rec"), out=None),
    Case("reconstruct-regularization-garbage",
         lambda b, w: ["reconstruct", S(b.stack), "--out", S(w / "out"), *REC,
                       "--regularization", "x"], ("--regularization",)),
    Case("reconstruct-regularization-negative",
         lambda b, w: ["reconstruct", S(b.stack), "--out", S(w / "out"), *REC,
                       "--regularization", "-1"], ("--regularization", ">= 0")),
    Case("reconstruct-exemplars-0",
         lambda b, w: ["reconstruct", S(b.stack), "--out", S(w / "out"), *REC, "-k", "0"],
         ("--exemplars",)),
    Case("reconstruct-exclude-unknown",
         lambda b, w: ["reconstruct", S(b.stack), "--out", S(w / "out"), *REC, "--exclude",
                       "unobtainium"], ("--exclude", "unobtainium")),
    Case("reconstruct-folder-without-stack",
         lambda b, w: ["reconstruct", S(_mkdir(w / "d")), "--out", S(w / "out"), *REC],
         ("capture.json", "stack.npz")),
    Case("reconstruct-unknown-library",
         lambda b, w: ["reconstruct", S(b.stack), "--out", S(w / "out"), *REC, "--library",
                       "nosuch"], ("nosuch",)),
    Case("reconstruct-mm-per-pixel-0",
         lambda b, w: ["reconstruct", S(b.stack), "--out", S(w / "out"), *REC,
                       "--mm-per-pixel", "0"], ("--mm-per-pixel",)),
    Case("reconstruct-capture-mm-per-pixel-tiny",
         lambda b, w: ["reconstruct", S(_write_capture(w / "cap", 2, "photos")), "--out",
                       S(w / "out"), *REC, "--mm-per-pixel", "0.00001"],
         ("--mm-per-pixel 1e-05", "needs about")),
    # ---- surface -----------------------------------------------------------------------------
    Case("surface-missing", lambda b, w: ["surface", S(w / "nope.npz"), "--out", S(w / "out")],
         ("nope.npz", "no such reconstruction", "uvbrdf reconstruct")),
    Case("surface-folder-without-reconstruction",
         lambda b, w: ["surface", S(_mkdir(w / "d")), "--out", S(w / "out")],
         ("reconstruction.npz", "no such")),
    Case("surface-text-named-npz",
         lambda b, w: ["surface", S(_text(w / "r.npz", "x")), "--out", S(w / "out")],
         ("r.npz", "not an .npz archive")),
    Case("surface-normals-wrong-shape",
         lambda b, w: ["surface", S(b.npz("rec", w / "r.npz", normals=np.zeros((8, 8, 2)))),
                       "--out", S(w / "out")], ("r.npz", "normals have shape")),
    Case("surface-normals-all-nan",
         lambda b, w: ["surface", S(_nan_normals(b, w)), "--out", S(w / "out")],
         ("r.npz", "every normal is NaN")),
    Case("surface-normals-zero-length",
         lambda b, w: ["surface", S(_zero_normals(b, w)), "--out", S(w / "out")],
         ("r.npz", "not unit vectors")),
    Case("surface-abundances-all-nan",
         lambda b, w: ["surface", S(_nan_abundances(b, w)), "--out", S(w / "out")],
         ("r.npz", "every abundance is NaN")),
    Case("surface-corrupt-exemplar-names",
         lambda b, w: ["surface", S(b.npz("rec", w / "r.npz",
                                          exemplar_names=np.array("[oops"))),
                       "--out", S(w / "out")], ("r.npz", "'exemplar_names' is not valid JSON")),
    Case("surface-corrupt-meta",
         lambda b, w: ["surface", S(b.npz("rec", w / "r.npz", meta=np.array("{"))), "--out",
                       S(w / "out")], ("r.npz", "'meta' is not valid JSON")),
    Case("surface-missing-normals",
         lambda b, w: ["surface", S(b.npz("rec", w / "r.npz", normals=None)), "--out",
                       S(w / "out")], ("r.npz", "'normals'")),
    Case("surface-camera-below-plane",
         lambda b, w: ["surface", S(_below(b, w, "rec")), "--out", S(w / "out")],
         ("r.npz", "below the sample plane")),
    Case("surface-stack-given", lambda b, w: ["surface", S(b.stack), "--out", S(w / "out")],
         ("stack.npz", "not a reconstruction")),
    Case("surface-out-is-a-file", lambda b, w: ["surface", S(b.rec), "--out", S(w / "out")],
         ("--out", "is a file"), out=None, before=lambda w: _text(w / "out") and None),
    Case("surface-out-unwritable", lambda b, w: ["surface", S(b.rec), "--out", "/proc/uvbrdf-s"],
         ("--out", "/proc/uvbrdf-s"), out=None),
    Case("surface-out-foreign-folder", lambda b, w: ["surface", S(b.rec), "--out", S(w / "out")],
         ("--out", "not empty"), out=None, before=lambda w: _text(w / "out" / "a.txt") and None),
    Case("surface-unknown-format", lambda b, w: ["surface", S(b.rec), "--out", S(w / "out"),
                                                 "--formats", "xyz"], ("--formats", "xyz")),
    Case("surface-z-scale-negative", lambda b, w: ["surface", S(b.rec), "--out", S(w / "out"),
                                                   "--z-scale", "-1"], ("--z-scale",)),
    Case("surface-z-scale-garbage", lambda b, w: ["surface", S(b.rec), "--out", S(w / "out"),
                                                  "--z-scale", "tall"], ("--z-scale", "tall")),
    Case("surface-pbr-unknown-traits",
         lambda b, w: ["surface", S(b.rec), "--out", S(w / "out"), "--no-image", "--pbr",
                       "--traits", "nosuch"], ("--traits", "nosuch")),
    # ---- relight -----------------------------------------------------------------------------
    Case("relight-orbit-huge", lambda b, w: ["relight", S(b.rec), "--out", S(w / "out"),
                                             "--orbit", "10000000"],
         ("--orbit 10000000", "needs about", "fewer --orbit")),
    Case("relight-orbit-negative", lambda b, w: ["relight", S(b.rec), "--out", S(w / "out"),
                                                 "--orbit", "-1"], ("--orbit",)),
    Case("relight-orbit-radius-0", lambda b, w: ["relight", S(b.rec), "--out", S(w / "out"),
                                                 "--orbit-radius-mm", "0"],
         ("--orbit-radius-mm",)),
    Case("relight-light-below", lambda b, w: ["relight", S(b.rec), "--out", S(w / "out"),
                                              "--light-mm", "0", "0", "-100"],
         ("--light-mm", "above the sample")),
    Case("relight-camera-nan", lambda b, w: ["relight", S(b.rec), "--out", S(w / "out"),
                                             "--camera-mm", "nan", "0", "300"],
         ("--camera-mm", "finite")),
    Case("relight-intensity-0", lambda b, w: ["relight", S(b.rec), "--out", S(w / "out"),
                                              "--intensity", "0"], ("--intensity",)),
    Case("relight-exposure-negative", lambda b, w: ["relight", S(b.rec), "--out", S(w / "out"),
                                                    "--exposure", "-1"], ("--exposure",)),
    Case("relight-unknown-traits", lambda b, w: ["relight", S(b.rec), "--out", S(w / "out"),
                                                 "--traits", "nosuch"], ("--traits", "nosuch")),
    Case("relight-abundances-all-nan",
         lambda b, w: ["relight", S(_nan_abundances(b, w)), "--out", S(w / "out")],
         ("r.npz", "every abundance is NaN")),
    Case("relight-normals-all-nan",
         lambda b, w: ["relight", S(_nan_normals(b, w)), "--out", S(w / "out")],
         ("r.npz", "every normal is NaN")),
    Case("relight-out-is-a-file", lambda b, w: ["relight", S(b.rec), "--out", S(w / "out")],
         ("--out", "is a file"), out=None, before=lambda w: _text(w / "out") and None),
    Case("relight-out-unwritable", lambda b, w: ["relight", S(b.rec), "--out", "/proc/uvbrdf-l"],
         ("--out", "/proc/uvbrdf-l"), out=None),
    Case("relight-traits-missing-file",
         lambda b, w: ["relight", S(b.rec), "--out", S(w / "out"), "--traits",
                       S(w / "lib.npz")], ("--traits", "lib.npz")),
    Case("relight-traits-text-file",
         lambda b, w: ["relight", S(b.rec), "--out", S(w / "out"), "--traits",
                       S(_text(w / "lib.npz"))], ("lib.npz", "not a readable uvbrdf library")),
    # ---- loo ---------------------------------------------------------------------------------
    Case("loo-samples-1e8", lambda b, w: ["loo", "--library", "synthetic", *COARSE, "--out",
                                          S(w / "out"), "--samples", "100000000"],
         ("--samples 100000000", "bins", "the paper uses 20")),
    Case("loo-samples-0", lambda b, w: ["loo", "--out", S(w / "out"), "--samples", "0"],
         ("--samples",)),
    Case("loo-trials-0", lambda b, w: ["loo", "--out", S(w / "out"), "--trials", "0"],
         ("--trials",)),
    Case("loo-noise-negative", lambda b, w: ["loo", "--out", S(w / "out"), "--noise", "-1"],
         ("--noise",)),
    Case("loo-alpha-garbage", lambda b, w: ["loo", "--out", S(w / "out"), "--alpha", "lots"],
         ("--alpha", "lots")),
    Case("loo-alpha-negative", lambda b, w: ["loo", "--out", S(w / "out"), "--alpha", "-1"],
         ("--alpha",)),
    Case("loo-no-methods", lambda b, w: ["loo", "--out", S(w / "out"), "--methods", ","],
         ("--methods",)),
    Case("loo-table-missing", lambda b, w: ["loo", "--table", S(w / "t.npz"), "--out",
                                            S(w / "out")], ("t.npz", "no such file")),
    Case("loo-table-text", lambda b, w: ["loo", "--table", S(_text(w / "t.npz")), "--out",
                                         S(w / "out")], ("t.npz", "not an .npz archive")),
    Case("loo-table-pickled", lambda b, w: ["loo", "--table", S(_pickled(w / "t.npz")), "--out",
                                            S(w / "out")], ("t.npz",)),
    Case("loo-table-all-nan", lambda b, w: ["loo", "--table", S(_table(w, np.nan)), "--out",
                                            S(w / "out")], ("t.npz", "NaN", "negative")),
    Case("loo-table-all-unmeasured", lambda b, w: ["loo", "--table", S(_table(w, -1.0)),
                                                   "--out", S(w / "out")],
         ("t.npz", "no bin is measured")),
    Case("loo-table-one-material", lambda b, w: ["loo", "--table", S(_table(w, 0.5, m=1)),
                                                 "--out", S(w / "out")],
         ("t.npz", "at least 2 materials")),
    Case("loo-table-wrong-shape",
         lambda b, w: ["loo", "--table", S(_saved(w / "t.npz", table=np.ones((3, 5, 3)),
                                                  grid=np.array([4, 3, 2]))), "--out",
                       S(w / "out")], ("t.npz", "expected (M, 24, 3)")),
    Case("loo-out-is-a-file", lambda b, w: ["loo", "--table", S(_table(w, 0.5)), "--out",
                                            S(w / "out")], ("--out", "is a file"), out=None,
         before=lambda w: _text(w / "out") and None),
    Case("loo-table-names-mismatch",
         lambda b, w: ["loo", "--table", S(_saved(w / "t.npz", table=np.ones((3, 24, 3)),
                                                  grid=np.array([4, 3, 2]),
                                                  names=np.array(["a", "b"]))), "--out",
                       S(w / "out")], ("t.npz", "2 names for 3 materials")),
    Case("loo-out-unwritable", lambda b, w: ["loo", "--table", S(_table(w, 0.5)), "--out",
                                             "/proc/uvbrdf-loo"], ("--out", "/proc/uvbrdf-loo"),
         out=None),
    # ---- identify ----------------------------------------------------------------------------
    Case("identify-radians-in-degree-column",
         lambda b, w: ["identify", S(_csv(w, RAD_ROWS)), "--json", S(w / "out.json")],
         ("s.csv", "theta_h_deg", "radians", "degrees"), out="out.json"),
    Case("identify-missing-file", lambda b, w: ["identify", S(w / "nope.csv")],
         ("nope.csv", "no such file"), out=None),
    Case("identify-missing-column", lambda b, w: ["identify", S(_csv(w, ["1,2,3"],
                                                                      "theta_h_deg,r,g"))],
         ("s.csv", "missing column(s) b"), out=None),
    Case("identify-angle-over-90", lambda b, w: ["identify", S(_csv(w, GOOD_ROWS + [
        "95,0.1,0.1,0.1"]))], ("s.csv", "[0, 90)"), out=None),
    Case("identify-nan-row", lambda b, w: ["identify", S(_csv(w, GOOD_ROWS + [
        "50,nan,0.1,0.1"]))], ("s.csv", "line", "NaN"), out=None),
    Case("identify-theta-d-95", lambda b, w: ["identify", S(_csv(w, GOOD_ROWS)), "--theta-d",
                                              "95"], ("--theta-d",), out=None),
    Case("identify-negative-value", lambda b, w: ["identify", S(_csv(w, GOOD_ROWS + [
        "77,-0.5,0.1,0.1"]))], ("negative",), out=None),
    Case("identify-json-is-a-folder",
         lambda b, w: ["identify", S(_csv(w, GOOD_ROWS)), "--json", S(_mkdir(w / "o.json"))],
         ("--json", "is a folder"), out=None),
    Case("identify-json-foreign-file",
         lambda b, w: ["identify", S(_csv(w, GOOD_ROWS)), "--json", S(w / "out.json")],
         ("--json", "exists", "--force"), out=None,
         before=lambda w: _text(w / "out.json", '{"mine": 1}') and None),
    Case("identify-json-unwritable",
         lambda b, w: ["identify", S(_csv(w, GOOD_ROWS)), "--json", "/proc/uvbrdf/fit.json"],
         ("--json", "/proc/uvbrdf"), out=None),
    # ---- recover -----------------------------------------------------------------------------
    Case("recover-missing-file", lambda b, w: ["recover", S(w / "nope.csv")],
         ("nope.csv", "no such file"), out=None),
    Case("recover-missing-column", lambda b, w: ["recover", S(_csv(w, ["1,2,3"],
                                                                    "theta_h_deg,r,g"))],
         ("s.csv", "missing column(s) b"), out=None),
    Case("recover-out-suffix", lambda b, w: ["recover", S(_csv(w, GOOD_ROWS)), "--out",
                                             S(w / "out.txt")], ("--out", ".binary", ".npz"),
         out="out.txt"),
    Case("recover-too-few-samples", lambda b, w: ["recover", S(_csv(w, GOOD_ROWS[:3])),
                                                  "--out", S(w / "out.npz")],
         ("s.csv", "at least 5"), out="out.npz"),
    Case("recover-negative-value", lambda b, w: ["recover", S(_csv(w, GOOD_ROWS + [
        "77,-0.5,0.1,0.1"])), "--out", S(w / "out.npz")], ("negative",), out="out.npz"),
    Case("recover-out-foreign-file",
         lambda b, w: ["recover", S(_csv(w, GOOD_ROWS)), "--out", S(w / "mine.npz")],
         ("--out", "exists", "--force"), out=None,
         before=lambda w: _text(w / "mine.npz") and None),
    # ---- library / fetch ---------------------------------------------------------------------
    Case("library-merl-empty-folder",
         lambda b, w: ["library", "merl", "--data-dir", S(_mkdir(w / "merl")), "--out",
                       S(w / "out"), "--no-progress", "--no-cache"], ("merl",)),
    Case("library-merl-all-negative",
         lambda b, w: ["library", "merl", "--data-dir",
                       S(_merl_all_negative(_mkdir(w / "m")).parent), "--out", S(w / "out"),
                       "--no-progress", "--no-cache"],
         ("dark.binary", "0 % of the cells are measured")),
    Case("library-bad-resolution", lambda b, w: ["library", "synthetic", "--resolution",
                                                 "enormous", "--out", S(w / "out")],
         ("enormous",)),
    Case("library-out-is-a-file", lambda b, w: ["library", "synthetic", "--out", S(w / "out")],
         ("--out", "is a file"), out=None, before=lambda w: _text(w / "out") and None),
    Case("fetch-unknown", lambda b, w: ["fetch", "nosuch", "--dest", S(w / "out")],
         ("nosuch",)),
    Case("fetch-no-name", lambda b, w: ["fetch"], ("give a dataset NAME",), out=None),
    # -- init, calibrate, run, export, import -----------------------------------------------
    Case("init-empty-folder", lambda b, w: ["init", S(_mkdir(w / "photos")), "--out", S(w / "out")],
         ("photos", "no photos here", "put the capture's photos")),
    Case("init-missing-folder", lambda b, w: ["init", S(w / "nope"), "--out", S(w / "out")],
         ("nope", "no such folder or video")),
    Case("init-existing-output",
         lambda b, w: ["init", S(_mkdir(w / "photos")), "--out", S(w / "done")],
         ("done", "already exists", "--force"), out=None,
         before=lambda w: _text(w / "done" / "capture.json", "{}") and None),
    Case("calibrate-missing", lambda b, w: ["calibrate", S(w / "nope"), "--board",
                                            "checkerboard", "--square-mm", "25", "--out",
                                            S(w / "i.json")],
         ("nope", "no such photo or folder"), out="i.json"),
    Case("calibrate-empty", lambda b, w: ["calibrate", S(_mkdir(w / "p")), "--board",
                                          "checkerboard", "--square-mm", "25", "--out",
                                          S(w / "i.json")],
         ("no photos to calibrate from",), out="i.json"),
    Case("calibrate-no-square-mm", lambda b, w: ["calibrate", S(_mkdir(w / "p")), "--board",
                                                 "checkerboard", "--pattern", "9", "6", "--out",
                                                 S(w / "i.json")],
         ("--square-mm is required", "ruler", "wrong metric scale"), out="i.json"),
    Case("calibrate-out-is-a-folder",
         lambda b, w: ["calibrate", S(_mkdir(w / "p")), "--board", "checkerboard",
                       "--square-mm", "25", "--out", S(_mkdir(w / "cal"))],
         ("--out", "is a folder", "e.g. --out", "intrinsics.json"), out=None),
    Case("target-out-existing-folder",
         lambda b, w: ["target", "--out", S(_mkdir(w / "prints")), "--dpi", "20"],
         ("--out", "prints: is a folder", "e.g. --out", "prints/target.pdf"), out=None),
    Case("align-out-existing-folder",
         lambda b, w: ["align", S(_write_capture(w / "cap", 3)), "--out", S(_mkdir(w / "st"))],
         ("--out", "st: is a folder", "e.g. --out", "st/stack.npz"), out=None),
    Case("simulate-over-an-existing-capture",
         lambda b, w: ["simulate", "--out", S(w / "out"), *SIM],
         ("--out", "already holds a uvbrdf output", "--force"), out=None,
         before=lambda w: _text(w / "out" / "capture.json", "{}") and None),
    Case("init-truncated-photos-leave-too-few",
         lambda b, w: ["init", S(_tiny_photos(w, 3, truncate=0)), "--out", S(w / "out"),
                       "--no-progress"],
         ("only 2 of 3 photos can be read (need >= 3)", "0.jpg: truncated or corrupt")),
    Case("calibrate-unknown-board", lambda b, w: ["calibrate", S(_mkdir(w / "p")), "--board",
                                                  "hexagon", "--out", S(w / "i.json")],
         ("--board", "invalid choice", "hexagon"), out="i.json"),
    Case("run-missing", lambda b, w: ["run", S(w / "nope"), "--out", S(w / "out")],
         ("nope", "no such capture folder")),
    Case("run-folder-without-photos", lambda b, w: ["run", S(_mkdir(w / "p")), "--out",
                                                    S(w / "out")],
         ("no photos here",)),
    Case("export-missing", lambda b, w: ["export", S(w / "nope.npz"), "--out", S(w / "out")],
         ("nope.npz", "no such reconstruction", "uvbrdf reconstruct")),
    Case("export-text-named-npz",
         lambda b, w: ["export", S(_text(w / "r.npz", "x")), "--out", S(w / "out")],
         ("r.npz", "not an .npz archive")),
    Case("export-unknown-format",
         lambda b, w: ["export", S(b.rec), "--format", "gif", "--out", S(w / "out")],
         ("--format", "invalid choice", "gif")),
    Case("import-missing", lambda b, w: ["import", "materialgan", S(w / "nope"), "--out",
                                         S(w / "out")],
         ("nope", "no such MaterialGAN capture folder")),
    Case("import-folder-without-photos",
         lambda b, w: ["import", "materialgan", S(_mkdir(w / "mg")), "--out", S(w / "out")],
         ("mg", "no photos named 00.png")),
    Case("import-unknown-format",
         lambda b, w: ["import", "foo", S(_mkdir(w / "mg")), "--out", S(w / "out")],
         ("invalid choice", "foo")),
]


def _mkdir(p: Path) -> Path:
    p.mkdir(parents=True, exist_ok=True)
    return p


def _saved(p: Path, **arrays: Any) -> Path:
    np.savez(p, **arrays)
    return p


def _snapshot(w: Path) -> dict[str, bytes | None]:
    return {str(p.relative_to(w)): (p.read_bytes() if p.is_file() else None)
            for p in sorted(w.rglob("*"))}


def _message_lines(err: str, command: str) -> list[str]:
    lines = [s.strip() for s in err.replace("\r", "\n").splitlines()]
    return [s for s in lines if s.startswith(f"uvbrdf {command}:")]


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_catalogue(case: Case, base: Base, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    w = tmp_path / "case"
    w.mkdir()
    if case.before is not None:
        case.before(w)
    argv = case.argv(base, w)
    before = _snapshot(w)
    try:
        status = main(argv)
    except SystemExit as e:          # argparse's own usage errors
        status = int(e.code or 0)
    err = capsys.readouterr().err
    assert status == case.status, err
    assert "Traceback" not in err
    lines = _message_lines(err, argv[0])
    errors = [s for s in lines if not s.startswith(f"uvbrdf {argv[0]}: warning: ")]
    assert len(errors) == 1, err        # one error line; warnings (one line each) may precede it
    line = errors[0]
    assert line.startswith(f"uvbrdf {argv[0]}: error: ")
    for frag in case.expect:
        assert frag in line, (frag, line)
    assert "allow_pickle" not in line
    # nothing left behind: no output, no temporary sibling, files that were there untouched
    after = _snapshot(w)
    created = sorted(set(after) - set(before))
    assert not created, created
    if case.out is not None:
        assert not (w / case.out).exists()
    assert {k: before[k] for k in before} == {k: after.get(k) for k in before}
    assert not list(tmp_path.glob(".*partial*"))


def test_catalogue_covers_every_command() -> None:
    from uvbrdf.cli.main import COMMANDS

    counts: dict[str, int] = {}
    for c in CASES:
        counts[c.id.split("-")[0]] = counts.get(c.id.split("-")[0], 0) + 1
    assert len(CASES) >= 80
    assert set(COMMANDS) - {"demo"} <= set(counts), counts


# ------------------------------------------------------------------------------------------------
# the guard itself: warnings, interrupts, unexpected errors, --force
# ------------------------------------------------------------------------------------------------
def test_grey_photos_warn_in_one_line(base: Base, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    cap = _write_capture(tmp_path / "cap", 3, grey=True)
    assert main(["align", str(cap), "--out", str(tmp_path / "s.npz")]) == 0
    err = capsys.readouterr().err
    lines = _message_lines(err, "align")
    assert len(lines) == 1 and lines[0].startswith("uvbrdf align: warning: the photos are "
                                                   "grey-scale"), err
    assert ".py" not in err and "UserWarning" not in err
    assert (tmp_path / "s.npz").is_file()


def test_interrupt_leaves_nothing(base: Base, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                  capsys: pytest.CaptureFixture[str]) -> None:
    """Ctrl-C after reconstruction.npz and a first map were written: nothing stays."""
    import uvbrdf.svbrdf.pipeline as pipeline
    from uvbrdf.svbrdf.result import Reconstruction

    done = Reconstruction.load(base.rec)
    monkeypatch.setattr(pipeline, "reconstruct", lambda *a, **k: done)
    real_maps = Reconstruction.save_maps

    def interrupted(self: Reconstruction, folder: Path) -> Any:
        real_maps(self, folder)
        assert (Path(folder) / "reconstruction.npz").is_file()
        raise KeyboardInterrupt

    monkeypatch.setattr(Reconstruction, "save_maps", interrupted)
    assert main(["reconstruct", str(base.stack), "--out", str(tmp_path / "out"), *REC]) == 130
    assert "uvbrdf reconstruct: interrupted; nothing was written" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_interrupted_simulation_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    """Ctrl-C while the rectified stack is being written: no folder, no temporary sibling."""
    from uvbrdf.capture.stack import AlignedStack

    def interrupted(self: AlignedStack, path: Path) -> Any:
        _text(Path(path).parent / "half-written")
        raise KeyboardInterrupt

    monkeypatch.setattr(AlignedStack, "save", interrupted)
    assert main(["simulate", "--rectified", "--out", str(tmp_path / "out"), *SIM]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_unexpected_error_one_line_and_debug(base: Base, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    import uvbrdf.surface.mesh as mesh

    def broken(*a: Any, **k: Any) -> Any:
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(mesh, "surface_from_reconstruction", broken)
    out = tmp_path / "out"
    assert main(["surface", str(base.rec), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    # one message line (the stage progress bar aside)
    assert _message_lines(err, "surface") == [
        "uvbrdf surface: internal error: ZeroDivisionError: a bug (rerun with --debug for the "
        "traceback)"]
    assert main(["surface", str(base.rec), "--out", str(out), "--debug"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and err.strip().endswith("ZeroDivisionError: a bug")
    assert not out.exists() and not list(tmp_path.iterdir())


def test_memory_limit_is_configurable(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("UVBRDF_MAX_BYTES", "1M")
    assert main(["target", "--paper", "A5", "--out", str(tmp_path / "t.pdf")]) == 2
    assert "over the memory limit 1.0 MiB ($UVBRDF_MAX_BYTES)" in capsys.readouterr().err
    monkeypatch.setenv("UVBRDF_MAX_BYTES", "lots")
    assert main(["target", "--paper", "A5", "--out", str(tmp_path / "t.pdf")]) == 2
    assert "$UVBRDF_MAX_BYTES='lots'" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------------------------------------
# determinism: timings go to run.json, the result files are byte-identical per input and seed
# ------------------------------------------------------------------------------------------------
def test_same_input_same_bytes(base: Base, tmp_path: Path) -> None:
    out = tmp_path / "again"
    assert main(["reconstruct", str(base.stack), "--out", str(out), *REC]) == 0
    first = base.rec.parent
    names = sorted(p.name for p in first.iterdir())
    assert names == sorted(p.name for p in out.iterdir()) and "run.json" in names
    for n in names:
        if n != "run.json":
            assert (first / n).read_bytes() == (out / n).read_bytes(), n
    run = json.loads((out / "run.json").read_text())
    assert run["timing_s"]["total"] > 0
    with np.load(out / "reconstruction.npz") as z:
        assert "timing_s" not in json.loads(str(z["meta"]))


# ------------------------------------------------------------------------------------------------
# the library's readers, called directly
# ------------------------------------------------------------------------------------------------
def _merl_all_negative(w: Path) -> Path:
    from uvbrdf.brdf.merl import MERL_N, write_merl

    p = w / "dark.binary"
    write_merl(p, np.full((MERL_N, 3), -1.0))
    return p


def _zip_without_h5(w: Path) -> Path:
    p = w / "nets.zip"
    with zipfile.ZipFile(p, "w") as z:
        z.writestr("readme.txt", "no networks")
    return p


def _call(name: str, w: Path) -> Any:
    from uvbrdf.brdf.merl import read_merl
    from uvbrdf.brdf.nbrdf import read_nbrdf_zip
    from uvbrdf.capture.printed_target.target_layout import TargetLayout
    from uvbrdf.capture.stack import AlignedStack
    from uvbrdf.common.npzio import load_npz
    from uvbrdf.sampling.identify import fit_univariate
    from uvbrdf.svbrdf.result import Reconstruction

    th = np.radians(np.radians(np.linspace(0, 80, 20)))   # converted twice
    calls: dict[str, Callable[[], Any]] = {
        "merl-all-negative": lambda: read_merl(_merl_all_negative(w)),
        "merl-short": lambda: read_merl(_text(w / "m.binary", "short")),
        "nbrdf-not-a-zip": lambda: read_nbrdf_zip(_text(w / "n.zip")),
        "nbrdf-no-networks": lambda: read_nbrdf_zip(_zip_without_h5(w)),
        "layout-not-json": lambda: TargetLayout.load(_text(w / "target.json", "{")),
        "layout-wrong-format": lambda: TargetLayout.load(_text(w / "target.json",
                                                               '{"format": "x"}')),
        "npz-text": lambda: load_npz(_text(w / "x.npz"), "uvbrdf-aligned-stack/1", "stack"),
        "npz-pickled": lambda: load_npz(_pickled(w / "x.npz"), "uvbrdf-aligned-stack/1",
                                        "stack"),
        "stack-missing": lambda: AlignedStack.load(w / "none.npz"),
        "reconstruction-missing": lambda: Reconstruction.load(w / "none.npz"),
        "fit-double-radians": lambda: fit_univariate("cook-torrance", th,
                                                     np.full((20, 3), 0.2)),
    }
    return calls[name]()


LIBRARY_CASES = {
    "merl-all-negative": ("dark.binary", "0 % of the cells are measured", "re-download"),
    "merl-short": ("m.binary", "wrong size", "re-download"),
    "nbrdf-not-a-zip": ("n.zip", "not a valid zip", "re-download"),
    "nbrdf-no-networks": ("nets.zip", "no <material>.h5"),
    "layout-not-json": ("target.json", "not valid JSON"),
    "layout-wrong-format": ("target.json", "uvbrdf target"),
    "npz-text": ("x.npz", "not an .npz archive"),
    "npz-pickled": ("x.npz", "pickled", "never loads"),
    "stack-missing": ("none.npz", "no such aligned stack file", "uvbrdf align"),
    "reconstruction-missing": ("none.npz", "no such reconstruction file"),
    "fit-double-radians": ("theta_h", "radians converted to radians a second time",
                           "numpy.radians once"),
}


@pytest.mark.parametrize("name", sorted(LIBRARY_CASES))
def test_library_readers(name: str, tmp_path: Path) -> None:
    with pytest.raises(UvbrdfError) as e:
        _call(name, tmp_path)
    msg = str(e.value)
    assert "\n" not in msg and "allow_pickle" not in msg
    for frag in LIBRARY_CASES[name]:
        assert frag in msg, (frag, msg)


# ------------------------------------------------------------------------------------------------
# the promises of every writing command, checked by walking the parser
# ------------------------------------------------------------------------------------------------
def _uvbrdf_json(path: Path) -> Path:
    return _text(path, json.dumps({"format": "uvbrdf-test/1"}))


def _tiny_photos(w: Path, n: int = 3, truncate: int | None = None) -> Path:
    import cv2

    d = _mkdir(w / "photos")
    for i in range(n):
        cv2.imwrite(str(d / f"{i}.jpg"), np.full((48, 64, 3), 90 + 10 * i, np.uint8))
    if truncate is not None:
        p = d / f"{truncate}.jpg"
        p.write_bytes(p.read_bytes()[:200])
    return d


#: command -> (argv writing OUT, what OUT is: "file" or "folder"); the argv must be valid so that
#: only the output is refused.  Every sub-command that writes is here (test_every_writer_listed).
WRITERS: dict[str, tuple[Callable[[Base, Path, Path], list[str]], str]] = {
    "demo": (lambda b, w, o: ["demo", "--out", S(o), "--photos", "3", "--resolution", "coarse",
                              "--no-progress"], "folder"),
    "library": (lambda b, w, o: ["library", "synthetic", *COARSE, "--out", S(o),
                                 "--no-progress"], "folder"),
    "loo": (lambda b, w, o: ["loo", "--table", S(_table(_mkdir(w / "in"), 0.5)), "--samples",
                             "4", "--trials", "1", "--no-baselines", "--priors", "none",
                             "--out", S(o), "--no-progress"], "folder"),
    "identify": (lambda b, w, o: ["identify", S(_csv(_mkdir(w / "in"), GOOD_ROWS)), "--json",
                                  S(o)], "file"),
    "target": (lambda b, w, o: ["target", "--paper", "A5", "--dpi", "20", "--out", S(o)],
               "file"),
    "recover": (lambda b, w, o: ["recover", S(_csv(_mkdir(w / "in"), GOOD_ROWS)), "--library",
                                 "synthetic", *COARSE, "--out", S(o), "--no-progress"], "file"),
    "init": (lambda b, w, o: ["init", S(_tiny_photos(_mkdir(w / "in"))), "--out", S(o),
                              "--no-progress"], "folder"),
    "calibrate": (lambda b, w, o: ["calibrate", S(_tiny_photos(_mkdir(w / "in"))), "--board",
                                   "checkerboard", "--pattern", "9", "6", "--square-mm", "25",
                                   "--out", S(o)], "file"),
    "simulate": (lambda b, w, o: ["simulate", "--out", S(o), *SIM, "--rectified",
                                  "--no-progress"], "folder"),
    "import": (lambda b, w, o: ["import", "materialgan", S(_materialgan(w / "in")), "--out",
                                S(o)], "folder"),
    "align": (lambda b, w, o: ["align", S(_write_capture(w / "in" / "cap", 3)), "--out", S(o)],
              "file"),
    "reconstruct": (lambda b, w, o: ["reconstruct", S(b.stack), "--out", S(o), *REC], "folder"),
    "surface": (lambda b, w, o: ["surface", S(b.rec), "--out", S(o), "--no-image"], "folder"),
    "relight": (lambda b, w, o: ["relight", S(b.rec), "--out", S(o)], "folder"),
    "export": (lambda b, w, o: ["export", S(b.rec), "--out", S(o), "--format", "png"], "folder"),
    "run": (lambda b, w, o: ["run", S(_write_capture(w / "in" / "cap", 8)), "--out", S(o),
                             *COARSE, "--no-image", "--no-progress"], "folder"),
}
#: sub-commands that write nothing the user names as an output, and why
NOT_WRITERS = {"fetch": "downloads a dataset into the data folder, checked by its sha256 (a "
                        "file that is there and matches is kept, not replaced)"}


def _materialgan(d: Path) -> Path:
    from uvbrdf.capture.files.photo_io import write_grey_photos

    _mkdir(d)
    write_grey_photos(d, 3, (16, 16), 100)
    (d / "camera_pos.txt").write_text("0,0,30\n3,0,30\n0,3,30\n")
    (d / "image_size.txt").write_text("12.0\n")
    return d


def _subparsers() -> dict[str, Any]:
    import argparse

    from uvbrdf.cli.main import build_parser

    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def test_every_writer_listed_with_one_force_spelling() -> None:
    """The parser walk: every sub-command has --force (and --overwrite only as import's
    deprecated alias), and every one with an output option is checked below."""
    from uvbrdf.cli.main import COMMANDS

    subs = _subparsers()
    assert set(subs) == set(COMMANDS)
    for name, sp in subs.items():
        opts = sp._option_string_actions
        assert "--force" in opts, name
        if name == "import":
            assert "deprecated" in opts["--overwrite"].help
        else:
            assert "--overwrite" not in opts, name
        writes = bool({"--out", "--json"} & set(opts))
        assert (name in WRITERS) == writes or name in NOT_WRITERS, name
    assert set(WRITERS) | set(NOT_WRITERS) == set(COMMANDS)


def _one_error(err: str, command: str) -> str:
    lines = [s for s in _message_lines(err, command)
             if not s.startswith(f"uvbrdf {command}: warning: ")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("command", sorted(WRITERS))
def test_every_writer_refuses_an_existing_output(command: str, base: Base, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str],
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """An existing uvbrdf output is refused without --force; the one line says --force."""
    monkeypatch.chdir(tmp_path)
    argv, kind = WRITERS[command]
    w = _mkdir(tmp_path / "w")
    if command in ("library", "loo"):           # shared results folders: the figure's own name
        out = w / "results"
        assert main(argv(base, w, out)) == 0, capsys.readouterr().err
        capsys.readouterr()
    elif kind == "file":
        suffix = {"target": ".pdf", "align": ".npz", "recover": ".npz"}.get(command, ".json")
        out = w / f"out{suffix}"
        _uvbrdf_json(out.with_suffix(".json"))
        if suffix == ".npz":
            np.savez(out, format=np.array("uvbrdf-aligned-stack/1"))
        elif suffix == ".pdf":
            _text(out, "%PDF- a previous target")
    else:
        out = w / "out"
        _uvbrdf_json(out / "summary.json")
        (out / "capture.json").write_text("{}")
    args = argv(base, w, out)
    before = _snapshot(w)
    status = main(args)
    line = _one_error(capsys.readouterr().err, command)
    assert status == 2 and "--force" in line and ("exist" in line or "already" in line), line
    after = _snapshot(w)
    assert {k: after.get(k) for k in before} == before
    assert not [k for k in after if "partial" in k]


@pytest.mark.parametrize("command", sorted(c for c in WRITERS if c not in ("library", "loo")))
def test_every_writer_refuses_the_wrong_kind_of_path(command: str, base: Base, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str],
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """A folder where a file is expected (and a file where a folder is) names the fix."""
    monkeypatch.chdir(tmp_path)
    argv, kind = WRITERS[command]
    w = _mkdir(tmp_path / "w")
    out = w / "out"
    if kind == "file":
        _mkdir(out)
    else:
        _text(out, "a file of mine")
    args = argv(base, w, out)
    before = _snapshot(w)
    status = main(args)
    line = _one_error(capsys.readouterr().err, command)
    assert status == 2, line
    if kind == "file":
        assert "is a folder" in line and f"e.g. --{'json' if command == 'identify' else 'out'} " \
            f"{out}/" in line, line
    else:
        assert "is a file" in line, line
    assert _snapshot(w) == before


def test_force_replaces_and_a_previous_output_needs_it(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    pdf = tmp_path / "t.pdf"
    pdf.write_text("mine")
    assert main(["target", "--paper", "A5", "--out", str(pdf), "--dpi", "30"]) == 2
    assert pdf.read_text() == "mine"
    assert main(["target", "--paper", "A5", "--out", str(pdf), "--dpi", "30", "--force"]) == 0
    assert pdf.read_bytes().startswith(b"%PDF")
    capsys.readouterr()
    # a uvbrdf output, too, is replaced only with --force
    assert main(["target", "--paper", "A5", "--out", str(pdf), "--dpi", "30"]) == 2
    assert "exists (a uvbrdf output); choose another name, or pass --force" in \
        capsys.readouterr().err
    assert main(["target", "--paper", "A5", "--out", str(pdf), "--dpi", "30", "--force"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.json", "t.pdf", "t.png"]


def test_import_overwrite_is_a_deprecated_force(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    src = _materialgan(tmp_path / "mg")
    out = tmp_path / "cap"
    assert main(["import", "materialgan", str(src), "--out", str(out)]) == 0
    assert main(["import", "materialgan", str(src), "--out", str(out)]) == 2
    assert "a capture already exists there; choose another --out or pass --force" in \
        capsys.readouterr().err
    assert main(["import", "materialgan", str(src), "--out", str(out), "--overwrite"]) == 0
    assert "uvbrdf import: warning: --overwrite is deprecated and will be removed; use --force" \
        in capsys.readouterr().err
    assert main(["import", "materialgan", str(src), "--out", str(out), "--force"]) == 0
    assert "deprecated" not in capsys.readouterr().err


# ------------------------------------------------------------------------------------------------
# photos: decoded whole at init, boards looked for at init and before run's alignment
# ------------------------------------------------------------------------------------------------
def test_init_drops_a_truncated_jpeg_by_name(tmp_path: Path,
                                             capfd: pytest.CaptureFixture[str]) -> None:
    src = _tiny_photos(tmp_path, 4, truncate=2)
    assert main(["init", str(src), "--out", str(tmp_path / "cap"), "--no-progress"]) == 0
    out, err = capfd.readouterr()
    assert "warning: 2.jpg: dropped (truncated or corrupt: the file ends before the image " \
           "does (copy it again from the camera, or remove it))" in out
    assert "Premature end of JPEG file" not in err + out     # found before libjpeg sees it
    doc = json.loads((tmp_path / "cap" / "capture.json").read_text())
    assert [p["source"] for p in doc["photos"]] == ["0.jpg", "1.jpg", "3.jpg"]
    ws = doc["intake"]["warnings"]
    assert any(w.startswith("2.jpg: dropped (truncated") for w in ws)
    assert any("show no board at a quick look" in w for w in ws)
    assert any("EXIF holds no exposure time" in w and "may vary between photos" in w for w in ws)
    assert doc["radiometric_calibration"] == "calibrated"


def test_init_refuses_when_too_few_photos_can_be_read(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    src = _tiny_photos(tmp_path, 3, truncate=1)
    assert main(["init", str(src), "--out", str(tmp_path / "cap"), "--no-progress"]) == 2
    line = _one_error(capsys.readouterr().err, "init")
    assert "only 2 of 3 photos can be read (need >= 3); 1.jpg: truncated or corrupt" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["photos"]


def test_run_stops_early_when_the_first_photos_show_no_board(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]
                                                             ) -> None:
    from uvbrdf.capture.files.capture_io import write_capture
    from uvbrdf.capture.printed_target.target_layout import default_layout

    imgs = [np.full((240, 320, 3), 0.002, np.float32) for _ in range(8)]   # a dark room
    cap = write_capture(tmp_path / "cap", imgs, target=default_layout("A4"))
    assert main(["run", str(cap), "--out", str(tmp_path / "res"), "--no-progress"]) == 2
    line = _one_error(capsys.readouterr().err, "run")
    assert "the first 6 photos show no board, so the run stopped before aligning" in line
    assert "photos/0000.png" not in line and "0000.png, 0001.png, 0002.png" in line
    assert "too dark (median grey level" in line.split("likely causes: ")[1][:30]
    assert "the target is not in view" in line and "too small in the frame" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap"]


# ------------------------------------------------------------------------------------------------
# calibration state and the in-sample errors
# ------------------------------------------------------------------------------------------------
def test_a_capture_without_radiometric_calibration_is_uncalibrated_and_says_so(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cap = _write_capture(tmp_path / "cap", 6)
    doc = json.loads((cap / "capture.json").read_text())
    assert doc["radiometric_calibration"] == "uncalibrated"      # no light_intensity given
    doc = dict(doc)
    for p in doc["photos"]:
        p["light_intensity"] = [50.0, 50.0, 50.0]
    doc.pop("radiometric_calibration")
    (cap / "capture.json").write_text(json.dumps(doc))
    assert main(["reconstruct", str(cap), "--out", str(tmp_path / "rec"), *REC]) == 0
    out, err = capsys.readouterr()
    assert 'states no "radiometric_calibration": assuming "uncalibrated" (the flash\'s scale ' \
           "and white balance are estimated from the photos)" in err
    assert "over the valid pixels (those the fit used)" in out and "over all pixels" in out
    assert "uncalibrated (flash scale estimated)" in out
    summary = json.loads((tmp_path / "rec" / "summary.json").read_text())
    assert summary["calibrated"] is False
    assert summary["in_sample_error_all"] >= summary["in_sample_error"] * 0.999
    assert summary["in_sample_error_all"] < 1.0                  # not the 17183 % of before


def test_run_json_has_both_in_sample_errors_and_the_capture_warnings(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cap = _write_capture(tmp_path / "cap", 8)
    doc = json.loads((cap / "capture.json").read_text())
    doc["intake"] = {"warnings": ["exposure time varies between photos (0.01-0.02 s)"]}
    (cap / "capture.json").write_text(json.dumps(doc))
    assert main(["run", str(cap), "--out", str(tmp_path / "res"), *COARSE, "--no-image",
                 "--no-progress", "--holdout", "0"]) == 0
    out = capsys.readouterr().out
    run = json.loads((tmp_path / "res" / "run.json").read_text())
    rec = run["reconstruct"]
    assert rec["in_sample_error_all"] >= rec["in_sample_error"] * 0.999
    assert rec["calibrated"] is False and "valid pixels" in rec["in_sample_pixels"]
    assert run["capture_warnings"] == ["exposure time varies between photos (0.01-0.02 s)"]
    assert f"in-sample error {100 * rec['in_sample_error']:.1f} % over the valid pixels " \
           f"(those the fit used), {100 * rec['in_sample_error_all']:.1f} % over all pixels" in out


# ------------------------------------------------------------------------------------------------
# calibrate: the square size, one camera at a time
# ------------------------------------------------------------------------------------------------
CAL = ["--board", "checkerboard", "--pattern", "9", "6"]


def test_calibrate_needs_the_square_size(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    src = _tiny_photos(tmp_path, 3)
    assert main(["calibrate", str(src), *CAL, "--out", str(tmp_path / "i.json")]) == 2
    line = _one_error(capsys.readouterr().err, "calibrate")
    assert "--square-mm is required with --board checkerboard: measure one square of the " \
           "printed board with a ruler (e.g. --square-mm 25)" in line
    assert not (tmp_path / "i.json").exists()


def test_calibrate_refuses_photos_of_two_camera_models(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    from PIL import Image

    src = _mkdir(tmp_path / "p")
    for i, model in enumerate(["Pixel 7", "Pixel 7", "iPhone 13"]):
        ex = Image.Exif()
        ex[0x010F], ex[0x0110] = "Maker", model
        Image.new("RGB", (64, 48), (90, 90, 90)).save(src / f"{i}.jpg", exif=ex)
    assert main(["calibrate", str(src), *CAL, "--square-mm", "25", "--out",
                 str(tmp_path / "i.json")]) == 2
    line = _one_error(capsys.readouterr().err, "calibrate")
    assert "photos come from different cameras (0.jpg is from Maker Pixel 7; 2.jpg is from " \
           "Maker iPhone 13, by their EXIF); calibrate one camera at a time" in line


@pytest.mark.shared
def test_calibrate_refuses_a_stereo_pair_of_cameras(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    import os

    d = Path(os.environ.get("UVBRDF_SHARED_DIR", "")) / "real_photos" / "checkerboards"
    if not (d / "left01.jpg").is_file():
        pytest.skip("needs the shared checkerboard photos ($UVBRDF_SHARED_DIR)")
    assert main(["calibrate", str(d), *CAL, "--square-mm", "25", "--out",
                 str(tmp_path / "i.json"), "--no-progress"]) == 2
    line = _one_error(capsys.readouterr().err, "calibrate")
    assert "the photos look like two cameras: calibrated apart, left01.jpg, left02.jpg ... " \
           "(13 photos) and right01.jpg, right02.jpg ... (13 photos)" in line
    assert "calibrate each camera on its own" in line
    left = _mkdir(tmp_path / "left")
    for p in sorted(d.glob("left*.jpg")):
        (left / p.name).write_bytes(p.read_bytes())
    assert main(["calibrate", str(left), *CAL, "--square-mm", "25", "--out",
                 str(tmp_path / "i.json"), "--no-progress"]) == 0
    assert json.loads((tmp_path / "i.json").read_text())["board"]["square_mm"] == 25


def test_simulate_no_progress_writes_no_bars(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--out", str(tmp_path / "s"), *SIM, "--rectified",
                 "--no-progress"]) == 0
    out, err = capsys.readouterr()
    assert "\r" not in out + err and "it/s" not in err
