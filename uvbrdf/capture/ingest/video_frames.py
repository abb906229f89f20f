"""Frames of a torch-lit video as capture photos: the sharpest frame with all boards per stretch.

An alternative to Hui et al.'s (ICCV 2017, Sec. 4) ~100 hand-held flash photos: a video filmed
with the phone's torch on, decoded with PyAV (FFmpeg).  The video is cut into ``n_frames`` equal
stretches of time and from each the sharpest frame (variance of the Laplacian, Pech-Pacheco et
al. 2000; :func:`uvbrdf.capture.alignment.align.blur_metric`) in which every board of the target is
found is kept, so that the frames spread over the camera path the way separate photos would.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from uvbrdf.capture.printed_target.target_layout import TargetLayout
from uvbrdf.common.colour import png_bytes
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError

__all__ = ["VIDEO_SUFFIXES", "select_video_frames"]

#: Video file suffixes (lower case).
VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".avi", ".mkv", ".webm", ".3gp")


# -- video ------------------------------------------------------------------------------------
def _open_video(path: Path) -> Any:
    try:
        import av
    except ImportError as e:
        raise UvbrdfError(f"{path}: reading video needs PyAV (pip install av)") from e
    try:
        c = av.open(str(path))
    except Exception as e:
        raise UvbrdfError(f"{path}: cannot open as a video ({e})") from e
    if not c.streams.video:
        c.close()
        raise UvbrdfError(f"{path}: holds no video stream")
    return c


def _frames(path: Path) -> Any:
    """(index, time_s, upright uint8 RGB) for every frame of the first video stream."""
    c = _open_video(path)
    try:
        s = c.streams.video[0]
        s.thread_type = "AUTO"
        for i, fr in enumerate(c.decode(s)):
            img = fr.to_ndarray(format="rgb24")
            rot = int(getattr(fr, "rotation", 0) or 0) % 360
            if rot:  # the display matrix: counter-clockwise degrees to display upright
                img = np.ascontiguousarray(np.rot90(img, rot // 90))
            t = float(fr.time) if fr.time is not None else float(i)
            yield i, t, img
    except UvbrdfError:
        raise
    except Exception as e:
        raise UvbrdfError(f"{path}: cannot decode the video ({e})") from e
    finally:
        c.close()


def select_video_frames(
    video: str | Path,
    layout: TargetLayout,
    n_frames: int = 40,
    *,
    blur_ratio: float = 0.5,
    candidates_per_stretch: int = 3,
    progress: bool = True,
) -> list[tuple[float, float, tuple[int, int], bytes]]:
    """Pick sharp frames of a torch-lit video in which every board of the target is found.

    Pass 1 scores every frame's sharpness (variance of the Laplacian on a 320-pixel-wide grey
    copy, Pech-Pacheco et al. 2000); frames below ``blur_ratio`` x the median are motion-blurred
    and skipped.  The video is cut into ``n_frames`` equal stretches of frames; pass 2 runs the
    board detector on the ``candidates_per_stretch`` sharpest frames of each stretch and keeps
    the sharpest one with all boards.

    Returns
    -------
    list of (time_s, sharpness, (width, height), PNG bytes), in time order
        The frames PNG-encoded (RGB, lossless), so that 40 frames of a 4K video take tens of
        megabytes, not a gigabyte.

    Raises
    ------
    UvbrdfError
        No frame decodes, or no frame shows all boards.

    Examples
    --------
    >>> # see tests/test_intake.py (a short video of the target written with PyAV)
    """
    import cv2

    from uvbrdf.capture.alignment.detect import detect_boards

    video = Path(video)
    if n_frames < 1:
        raise UvbrdfError(f"n_frames must be >= 1, got {n_frames}")
    sharp: list[float] = []
    for _i, _t, img in progress_bar(_frames(video), None, "scoring video frames", progress,
                                    leave=False):
        g = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        if g.shape[1] > 320:
            g = cv2.resize(g, (320, max(1, round(g.shape[0] * 320 / g.shape[1]))),
                           interpolation=cv2.INTER_AREA)
        sharp.append(float(cv2.Laplacian(g, cv2.CV_64F).var()))
    if not sharp:
        raise UvbrdfError(f"{video}: no frame could be decoded")
    s = np.asarray(sharp)
    ok = s >= blur_ratio * float(np.median(s))
    edges = np.linspace(0, len(s), min(n_frames, len(s)) + 1).round().astype(int)
    want: dict[int, int] = {}  # frame index -> stretch
    for k in range(len(edges) - 1):
        idx = np.arange(edges[k], edges[k + 1])
        idx = idx[ok[idx]]
        for i in idx[np.argsort(-s[idx])][:candidates_per_stretch]:
            want[int(i)] = k
    best: dict[int, tuple[float, float, tuple[int, int], bytes]] = {}
    need = set(layout.board_ids)
    checked = 0
    for i, t, img in progress_bar(_frames(video), len(s), "finding boards in frames", progress,
                                    leave=False):
        stretch = want.get(i)
        if stretch is None or (stretch in best and best[stretch][1] >= s[i]):
            continue
        checked += 1
        if set(detect_boards(img, layout)) >= need:
            # zlib level 1, as fast as OpenCV's default: frames are encoded as they are found
            png = png_bytes(np.asarray(img, np.uint8), compress_level=1)
            best[stretch] = (t, float(s[i]), (img.shape[1], img.shape[0]), png)
    if not best:
        raise UvbrdfError(
            f"{video}: no usable frame: none of the {checked} sharpest frames (of {len(s)}) "
            f"shows all {len(need)} boards ({', '.join(sorted(need))}); film the whole target "
            "slowly, torch on, boards in view")
    return [best[k] for k in sorted(best)]


