"""The printable target: layout, JSON, reflectance model, printable files, CLI."""

from __future__ import annotations

import json
import re
import zlib
from pathlib import Path

import numpy as np
import pytest

from uvbrdf.capture.printed_target.target import (
    annotation_keepout,
    render_annotations,
    render_target,
    write_target,
)
from uvbrdf.capture.printed_target.target_layout import (
    OUTLINE_MM,
    PAPER_SIZES_MM,
    PRINT_MARGIN_MM,
    TARGET_FORMAT,
    Board,
    TargetLayout,
    default_layout,
    validate_layout,
)
from uvbrdf.capture.printed_target.target_pattern import albedo_at, inside_window, white_points
from uvbrdf.cli.main import main as cli_main
from uvbrdf.errors import UvbrdfError


@pytest.mark.parametrize("paper", ["A4", "Letter", "A5"])
def test_default_layout_is_identifiable_and_fits(paper: str) -> None:
    lay = default_layout(paper)
    assert lay.board_ids == ["TL", "TR", "BL", "BR"]
    pats = [tuple(sorted(b.pattern)) for b in lay.boards]
    assert len(set(pats)) == 4, "patterns must differ as unordered pairs (rotation-proof)"
    assert all((b.cols + b.rows) % 2 == 1 for b in lay.boards), "180-degree turn must show"
    x0, x1, y0, y1 = lay.extent()
    pw, ph = (v / 1000 for v in PAPER_SIZES_MM[paper])
    assert -pw / 2 < x0 < x1 < pw / 2 and -ph / 2 < y0 < y1 < ph / 2
    # boards are outside the window by at least one square, TL/TR above, BL/BR below
    w, h = lay.window_size
    for b in lay.boards:
        bx0, bx1, by0, by1 = b.bounds()
        if b.id.startswith("T"):
            assert by0 >= h / 2 + b.square - 1e-9
        else:
            assert by1 <= -h / 2 - b.square + 1e-9
    assert 0.006 <= lay.boards[0].square <= 0.008 if paper != "A5" else True


def test_corner_order_is_canonical() -> None:
    b = Board("X", 4, 3, 0.01, (0.0, 0.0))
    c = b.corners()
    assert c.shape == (12, 3)
    np.testing.assert_allclose(c[0], [0.01, -0.01, 0.0])  # top-left inner corner
    np.testing.assert_allclose(c[1], [0.02, -0.01, 0.0])  # along +x first
    np.testing.assert_allclose(c[4], [0.01, -0.02, 0.0])  # then down the page (-y)
    np.testing.assert_allclose(c[-1], [0.04, -0.03, 0.0])
    # square (0, 0) is black, squares alternate
    blk, wht = b.square_centres(True), b.square_centres(False)
    assert len(blk) + len(wht) == 20
    np.testing.assert_allclose(blk[0], [0.005, -0.005, 0.0])


def test_json_round_trip_and_file(tmp_path: Path) -> None:
    for lay in (default_layout("A4"), default_layout("A5", charuco=True)):
        d = lay.to_json()
        assert d["format"] == TARGET_FORMAT
        assert TargetLayout.from_json(json.loads(json.dumps(d))) == lay
        p = lay.save(tmp_path / "t.json")
        assert TargetLayout.load(p) == lay
        np.testing.assert_allclose(np.asarray(d["boards"][0]["corners_mm"]) / 1000,
                                   lay.boards[0].corners()[:, :2], atol=1e-9)


def test_json_errors_name_the_field(tmp_path: Path) -> None:
    d = default_layout().to_json()
    with pytest.raises(UvbrdfError, match="format"):
        TargetLayout.from_json({**d, "format": "nope"})
    bad = json.loads(json.dumps(d))
    del bad["boards"][1]["square_mm"]
    with pytest.raises(UvbrdfError, match="board 'TR'.*square_mm"):
        TargetLayout.from_json(bad)
    bad = json.loads(json.dumps(d))
    bad["boards"][0]["corners_mm"][3][0] += 1.0
    with pytest.raises(UvbrdfError, match="corners_mm"):
        TargetLayout.from_json(bad)
    bad = json.loads(json.dumps(d))
    bad["boards"][0]["pattern"] = [4, 3]  # same as TR
    with pytest.raises(UvbrdfError, match="not distinct"):
        TargetLayout.from_json({**bad, "boards": [{k: v for k, v in b.items() if k != "corners_mm"}
                                                  for b in bad["boards"]]})
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(UvbrdfError, match="bad.json"):
        TargetLayout.load(tmp_path / "bad.json")
    with pytest.raises(UvbrdfError, match="no such target"):
        TargetLayout.load(tmp_path / "missing.json")


def test_layout_errors() -> None:
    with pytest.raises(UvbrdfError, match="paper"):
        default_layout("A3")
    with pytest.raises(UvbrdfError, match="closer than one square"):
        default_layout("A4", window_mm=(60, 60))
    with pytest.raises(UvbrdfError, match="do not fit"):
        default_layout("A5", window_mm=(140, 140))
    with pytest.raises(UvbrdfError, match="square"):
        validate_layout(TargetLayout("A4", (0.21, 0.297), (0.1, 0.1),
                                     (Board("S", 4, 4, 0.007, (-0.05, 0.09)),)))


def test_albedo_model() -> None:
    lay = default_layout()
    wv, bk = lay.albedo_white, lay.albedo_black
    assert (wv, bk) == (0.85, 0.04)
    for b in lay.boards:
        assert np.all(albedo_at(lay, b.square_centres(True)) == bk)
        assert np.all(albedo_at(lay, b.square_centres(False)) == wv)
        # the quiet zone half a square outside each board is paper
        x0, x1, y0, y1 = b.bounds()
        ring = np.array([[x0 - b.square / 2, (y0 + y1) / 2], [x1 + b.square / 2, (y0 + y1) / 2],
                         [(x0 + x1) / 2, y0 - b.square / 2], [(x0 + x1) / 2, y1 + b.square / 2]])
        assert np.all(albedo_at(lay, ring) == wv)
    w, h = lay.window_size
    assert albedo_at(lay, [0.0, 0.0]) == wv and inside_window(lay, [0.0, 0.0])
    t = OUTLINE_MM / 1000
    assert albedo_at(lay, [w / 2 + t / 2, 0.0]) == bk  # the guide line
    assert not inside_window(lay, [w / 2 + t / 2, 0.0])
    assert albedo_at(lay, [0.0, 0.2]) == 0.0  # off the paper
    # inner corners are where four squares meet: two black, two white around each
    c = lay.boards[0].corners()[:, :2]
    e = lay.boards[0].square * 0.25
    around = np.stack([albedo_at(lay, c + [sx, sy]) for sx in (-e, e) for sy in (-e, e)], -1)
    assert np.all(np.sort(around, -1) == [bk, bk, wv, wv])
    assert np.all(albedo_at(lay, white_points(lay)) == wv)


def test_render_target_ink_area() -> None:
    lay = default_layout("A5")
    dpi = 150
    img = render_target(lay, dpi=dpi, supersample=2)
    pw, ph = lay.paper_size
    assert img.shape == (round(ph / 0.0254 * dpi), round(pw / 0.0254 * dpi))
    px_area = (0.0254 / dpi) ** 2
    ink = (255 - img.astype(np.float64)).sum() / 255 * px_area
    black = sum(len(b.square_centres(True)) * b.square**2 for b in lay.boards)
    w, h = lay.window_size
    t = OUTLINE_MM / 1000
    outline = (w + 2 * t) * (h + 2 * t) - w * h
    assert ink == pytest.approx(black + outline, rel=0.01)
    # row 0 is the top of the page: the TL board's black square (0, 0) at the expected pixel
    b = lay.board("TL")
    cx, cy = b.square_centres(True)[0][:2]
    col = int((cx + pw / 2) / (0.0254 / dpi))
    row = int((ph / 2 - cy) / (0.0254 / dpi))
    assert img[row, col] == 0 and img[row, col + int(b.square / (0.0254 / dpi))] == 255


def _pdf_stream(path: Path) -> bytes:
    data = path.read_bytes()
    out = b""
    for m in re.finditer(rb"stream\r?\n(.*?)endstream", data, re.S):
        try:
            out += zlib.decompress(m.group(1))
        except zlib.error:
            continue
    return out


def test_write_target_physical_size(tmp_path: Path) -> None:
    lay = default_layout("A4")
    paths = write_target(lay, tmp_path / "sub" / "target", dpi=100)
    assert paths["pdf"].suffix == ".pdf" and all(p.is_file() for p in paths.values())
    assert not list(tmp_path.rglob("*partial*"))
    pdf = paths["pdf"].read_bytes()
    box = [float(v) for v in re.search(rb"/MediaBox \[ *([\d. ]+)\]", pdf).group(1).split()]
    assert box[2] == pytest.approx(210 / 25.4 * 72, abs=0.01)
    assert box[3] == pytest.approx(297 / 25.4 * 72, abs=0.01)
    # every black square is drawn as a 7 mm rectangle at its position on the page
    rects = re.findall(rb"([\d.]+) ([\d.]+) m\n([\d.]+) [\d.]+ l\n[\d.]+ ([\d.]+) l\n",
                       _pdf_stream(paths["pdf"]))
    mm = [tuple(float(v) / 72 * 25.4 for v in r) for r in rects]
    squares = [(x0, y0) for x0, y0, x1, y1 in mm if abs(x1 - x0 - 7.0) < 1e-3
               and abs(y1 - y0 - 7.0) < 1e-3]
    assert len(squares) == sum(len(b.square_centres(True)) for b in lay.boards)
    b = lay.board("TL")
    want = (105 + b.origin[0] * 1000, 148.5 + b.origin[1] * 1000 - 7.0)
    assert min(np.hypot(x - want[0], y - want[1]) for x, y in squares) < 1e-3
    from PIL import Image

    with Image.open(paths["png"]) as im:
        assert im.size == (round(210 / 25.4 * 100), round(297 / 25.4 * 100))
        assert round(im.info["dpi"][0]) == 100
    assert TargetLayout.load(paths["json"]) == lay


def test_charuco_layout_matches_opencv() -> None:
    import cv2

    from uvbrdf.capture.alignment.detect import detect_charuco
    from uvbrdf.capture.printed_target.target_pattern import charuco_board

    lay = default_layout("A4", charuco=True)
    ids = [int(i) for b in lay.boards for i in charuco_board(b).getIds()]
    assert len(set(ids)) == len(ids) and max(ids) < 250  # disjoint marker ids, DICT_6X6_250
    b = lay.board("BR")
    pps = 64  # rasterise the board with albedo_at and compare with OpenCV's own image
    v, u = np.mgrid[0:(b.rows + 1) * pps, 0:(b.cols + 1) * pps] + 0.5
    xy = np.stack([b.origin[0] + u / pps * b.square, b.origin[1] - v / pps * b.square], -1)
    mine = albedo_at(lay, xy) > 0.4
    ref = charuco_board(b).generateImage(((b.cols + 1) * pps, (b.rows + 1) * pps),
                                         marginSize=0, borderBits=1) > 127
    assert np.mean(mine == ref) > 0.995
    page = render_target(lay, dpi=200)
    found = 0
    for bb in lay.boards:
        r = detect_charuco(page, charuco_board(bb))
        assert r is not None, bb.id
        found += len(r[1]) == bb.n_corners
    assert found == 4
    assert cv2.aruco.DICT_6X6_250 is not None
    from uvbrdf.capture.alignment.detect import detect_boards

    page = render_target(lay, dpi=200, supersample=3)
    det = detect_boards(page, lay)  # ChArUco layouts are detected by marker ids
    assert sorted(det) == ["BL", "BR", "TL", "TR"]
    pw, ph = lay.paper_size
    hpx, wpx = page.shape
    for bid, d in det.items():
        assert len(d.image_points) == lay.board(bid).n_corners
        # image position of each corner = its world position on the page raster
        want = np.c_[(d.object_points[:, 0] + pw / 2) / (pw / wpx) - 0.5,
                     (ph / 2 - d.object_points[:, 1]) / (ph / hpx) - 0.5]
        assert np.max(np.abs(d.image_points - want)) < 0.3, bid


def test_cli_target(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "t.pdf"
    assert cli_main(["target", "--paper", "A5", "--out", str(out), "--dpi", "60"]) == 0
    assert out.is_file() and out.with_suffix(".json").is_file()
    assert "TL 5x4" in capsys.readouterr().out
    assert cli_main(["target", "--paper", "A4", "--out", str(tmp_path / "b.pdf"),
                     "--window-mm", "50", "50"]) == 2
    assert "closer than one square" in capsys.readouterr().err
    assert cli_main(["target", "--charuco", "--out", str(tmp_path / "c.pdf"), "--dpi", "60"]) == 0
    assert TargetLayout.load(tmp_path / "c.json").is_charuco


def _annotation_texts(lay: TargetLayout) -> str:
    from uvbrdf.capture.printed_target.target import _annotations

    return " | ".join(e["s"] for e in _annotations(lay) if e["kind"] == "text")


@pytest.mark.parametrize("paper, charuco", [("A4", False), ("Letter", False), ("A5", False),
                                            ("A4", True)])
def test_annotations_are_printed_outside_boards_and_window(paper: str, charuco: bool) -> None:
    from uvbrdf.capture.printed_target.target import _annotations

    lay = default_layout(paper, charuco=charuco)
    kinds = [e["kind"] for e in _annotations(lay)]
    assert kinds.count("scale") == 1 and kinds.count("arrow") == 1
    text = _annotation_texts(lay)
    for want in ("uvbrdf reflectance target", "TOP", "PRINT AT 100 %", "mm",
                 *(f"{b.id}\n{b.cols}x{b.rows}" for b in lay.boards)):
        assert want in text, want
    dpi = 100
    ann = render_annotations(lay, dpi=dpi)
    assert ann.shape == render_target(lay, dpi=20 * 5).shape
    ink = ann < 250
    assert ink.sum() > 2000  # something is printed
    pw, ph = lay.paper_size
    px = 0.0254 / dpi
    rows, cols = np.nonzero(ink)
    x = -pw / 2 + (cols + 0.5) * px
    y = ph / 2 - (rows + 0.5) * px
    for x0, x1, y0, y1 in annotation_keepout(lay):  # one pixel of antialiasing allowed
        inside = (x > x0 + px) & (x < x1 - px) & (y > y0 + px) & (y < y1 - px)
        assert not inside.any(), (x0, x1, y0, y1)
    m = PRINT_MARGIN_MM / 1000 - px
    assert np.all((np.abs(x) < pw / 2 - m) & (np.abs(y) < ph / 2 - m))


def test_annotated_page_still_detects_and_scale_bar_is_true_to_size() -> None:
    from uvbrdf.capture.alignment.detect import detect_boards

    lay = default_layout("A5")  # the tightest page: its scale bar runs beside the window
    page = np.minimum(render_target(lay, dpi=100), render_annotations(lay, dpi=100))
    assert sorted(detect_boards(page, lay)) == ["BL", "BR", "TL", "TR"]
    # A4: a 100 mm bar below the boards, 0.2 mm thick; measure its ink at 400 dpi
    lay = default_layout("A4")
    dpi = 400
    ann = render_annotations(lay, dpi=dpi)
    from uvbrdf.capture.printed_target.target import _annotations

    bar = next(e for e in _annotations(lay) if e["kind"] == "scale")
    assert bar["length"] == 100 and not bar["vertical"]
    pw, ph = lay.paper_size
    row = int(round((ph / 2 - bar["y"] / 1000) / (0.0254 / dpi) - 0.5))
    line = np.r_[False, ann[row - 1: row + 2].min(axis=0) < 128, False]
    edges = np.flatnonzero(np.diff(line.astype(int)))
    runs = edges[1::2] - edges[::2]  # contiguous ink along the bar's row: the bar is the longest
    length_mm = runs.max() * 25.4 / dpi
    assert length_mm == pytest.approx(100.0 + 0.2, abs=0.15)  # ticks are 0.2 mm wide


def test_write_target_carries_the_annotations(tmp_path: Path) -> None:
    lay = default_layout("A5")
    paths = write_target(lay, tmp_path / "t.pdf", dpi=60)
    from PIL import Image

    with Image.open(paths["png"]) as im:
        png = np.asarray(im)
    plain = render_target(lay, dpi=60)
    assert png.shape == plain.shape and (png < plain).sum() > 200  # annotations added
    assert np.array_equal(np.maximum(png, plain), plain)  # nothing of the target removed
    pdf = paths["pdf"].read_bytes()
    assert pdf.count(b"/Type /Font") >= 1 or b"/Font" in pdf
