r"""Import of public rectified flash captures in the MaterialGAN layout as ``uvbrdf`` captures.

MaterialGAN (Guo, Smith, Hašan, Sunkavalli & Zhao, "MaterialGAN: Reflectance Capture using a
Generative SVBRDF Model", SIGGRAPH Asia 2020) and its successor renderer publish real hand-held
flash captures of near-planar samples as a folder of N square 8-bit PNGs ``00.png, 01.png, ...``,
already rectified to the sample plane and encoded with a pure 2.2 gamma (linear = v^2.2), with the
geometry either as text files

* ``camera_pos.txt`` and ``light_pos.txt``: N lines ``x,y,z``;
* ``image_size.txt``: the side of the square crop;
* ``light_power.txt``: ``r,g,b`` (or one number),

or as one JSON file, ``optim.json`` (keys ``im_size``, ``idx``, ``camera_pos``, ``light_pos``,
``light_pow``) or ``parameters.json`` (``image_size``, ``idx``, ``camera_pos``, ``light_pos``,
``light_pow``); ``idx`` names the photos used (by the number of their file name).  Units are
centimetres; the world origin is the crop's centre, z the plane's normal towards the camera, x to
the right and y **up** (image rows grow downward) -- the convention of
:func:`uvbrdf.capture.alignment.align.rectification_grid`, so positions only change units.  The
flash is collocated with the camera (``light_pos`` may be absent: then it is the camera position).
Their
renderer forms an image as

.. math::
    v = \mathrm{clip}\Big(P\,\frac{f_r(\mathbf l, \mathbf v)\,\cos\theta_i}{d^2}\Big)^{1/2.2},

with :math:`d` in centimetres and an uncalibrated power :math:`P`; in the stack's model
(:mod:`uvbrdf.capture.stack`, :math:`d` in metres) that is a light intensity
:math:`E = 10^{-4} P`, recorded per photo but marked ``"radiometric_calibration":
"uncalibrated"``: the scale (and white balance) are still estimated by the reconstruction.

:func:`import_materialgan` writes a ``kind: "rectified"`` capture (``encoding: "gamma2.2"``, the
PNGs copied byte for byte) that ``uvbrdf align`` / ``uvbrdf reconstruct`` read.
"""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvbrdf.capture.files.capture_io import CAPTURE_FORMAT, read_capture
from uvbrdf.common.outputs import partial_path, sweep_stale_partials
from uvbrdf.errors import UvbrdfError

__all__ = ["MaterialGANFolder", "read_materialgan", "import_materialgan"]

CM = 1e-2
_NUM = re.compile(r"^\d+$")


@dataclass
class MaterialGANFolder:
    """The parsed content of a MaterialGAN capture folder (metres, world frame of the module text).

    Attributes
    ----------
    root : Path
    files : list of Path
        The photos, in the order of the positions.
    camera_positions, light_positions : (N, 3) float64
        Metres (converted from centimetres).
    size_m : float
        Side of the square crop (metres).
    light_power : (3,) float64
        The renderer's uncalibrated power :math:`P` (per channel).
    layout : str
        ``"text"``, ``"optim.json"`` or ``"parameters.json"``.
    pixels : int
        Side of the photos in pixels.
    notes : list of str
        What was assumed (e.g. light = camera).
    """

    root: Path
    files: list[Path]
    camera_positions: NDArray[np.float64]
    light_positions: NDArray[np.float64]
    size_m: float
    light_power: NDArray[np.float64]
    layout: str
    pixels: int
    notes: list[str] = field(default_factory=list)


def _positions(v: Any, where: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise UvbrdfError(f"{where}: must be a list of x,y,z positions ({e})") from e
    if a.ndim == 1 and a.size == 3:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != 3 or not np.all(np.isfinite(a)):
        raise UvbrdfError(f"{where}: must hold N rows of 3 finite numbers x,y,z (centimetres), "
                          f"got shape {a.shape}")
    return a


def _power(v: Any, where: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(v, dtype=np.float64).ravel()
    except (TypeError, ValueError) as e:
        raise UvbrdfError(f"{where}: must be one number or r,g,b ({e})") from e
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.size != 3 or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise UvbrdfError(f"{where}: must be one positive number or three (r,g,b), got {v!r}")
    return a


def _loadtxt(path: Path) -> NDArray[np.float64]:
    try:
        text = path.read_text()
        rows = [[float(x) for x in re.split(r"[,\s]+", ln.strip()) if x]
                for ln in text.splitlines() if ln.strip()]
        return np.asarray(rows, dtype=np.float64) if len({len(r) for r in rows}) == 1 else \
            np.asarray([x for r in rows for x in r])
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise UvbrdfError(f"{path}: cannot read numbers ({e}); expected lines 'x,y,z'") from e


def _photos(root: Path) -> dict[int, Path]:
    out: dict[int, Path] = {}
    for p in sorted(root.iterdir()):
        if p.suffix.lower() == ".png" and _NUM.match(p.stem):
            if int(p.stem) in out:
                raise UvbrdfError(f"{p}: two photos numbered {int(p.stem)} in {root}")
            out[int(p.stem)] = p
    return out


def read_materialgan(src: str | Path) -> MaterialGANFolder:
    """Parse a MaterialGAN capture folder (both layouts of the module text) without copying it.

    Parameters
    ----------
    src : path
        The folder holding ``00.png ...`` and either the text files or ``optim.json`` /
        ``parameters.json``.

    Returns
    -------
    MaterialGANFolder
        Positions in metres, the crop's side in metres, the photos in position order.

    Examples
    --------
    >>> import tempfile
    >>> from uvbrdf.capture.files.photo_io import write_grey_photos
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = write_grey_photos(d, 2)
    >>> _ = (d / "optim.json").write_text(json.dumps({"im_size": 10.0, "idx": [0, 1],
    ...     "camera_pos": [[0, 0, 30], [2, 0, 30]], "light_pow": 1500}))
    >>> f = read_materialgan(d)
    >>> f.layout, f.size_m, f.camera_positions[1].tolist(), f.light_power.tolist()
    ('optim.json', 0.1, [0.02, 0.0, 0.3], [1500.0, 1500.0, 1500.0])
    """
    import cv2

    root = Path(src)
    if not root.is_dir():
        raise UvbrdfError(f"{root}: no such MaterialGAN capture folder")
    numbered = _photos(root)
    if not numbered:
        raise UvbrdfError(f"{root}: no photos named 00.png, 01.png, ... in this folder")
    notes: list[str] = []
    idx: list[int] | None = None
    if (root / "optim.json").is_file() or (root / "parameters.json").is_file():
        layout = "optim.json" if (root / "optim.json").is_file() else "parameters.json"
        jp = root / layout
        try:
            d = json.loads(jp.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise UvbrdfError(f"{jp}: not valid JSON ({e})") from e
        if not isinstance(d, dict):
            raise UvbrdfError(f"{jp}: must hold a JSON object")
        size_key = "im_size" if layout == "optim.json" else "image_size"
        for key in (size_key, "camera_pos"):
            if key not in d:
                raise UvbrdfError(f"{jp}: missing {key!r} (the MaterialGAN layout needs "
                                  f"{size_key}, idx, camera_pos, light_pos, light_pow)")
        size_v = d[size_key]
        cams = _positions(d["camera_pos"], f"{jp}: camera_pos")
        lights = _positions(d["light_pos"], f"{jp}: light_pos") if d.get("light_pos") is not None \
            else None
        power = _power(d.get("light_pow", 1.0), f"{jp}: light_pow")
        if "light_pow" not in d:
            notes.append("no light_pow: power 1")
        if d.get("idx") is not None:
            try:
                idx = [int(i) for i in np.asarray(d["idx"]).ravel()]
            except (TypeError, ValueError) as e:
                raise UvbrdfError(f"{jp}: idx must be a list of photo numbers ({e})") from e
        where = str(jp)
    else:
        layout = "text"
        need = ("camera_pos.txt", "image_size.txt")
        missing = [n for n in need if not (root / n).is_file()]
        if missing:
            raise UvbrdfError(f"{root}: missing {', '.join(missing)}: a MaterialGAN folder holds "
                              "camera_pos.txt, light_pos.txt, image_size.txt, light_power.txt "
                              "or one optim.json / parameters.json")
        cams = _positions(_loadtxt(root / "camera_pos.txt"), f"{root / 'camera_pos.txt'}")
        lights = _positions(_loadtxt(root / "light_pos.txt"), f"{root / 'light_pos.txt'}") \
            if (root / "light_pos.txt").is_file() else None
        size_v = _loadtxt(root / "image_size.txt").ravel()
        if (root / "light_power.txt").is_file():
            power = _power(_loadtxt(root / "light_power.txt"), f"{root / 'light_power.txt'}")
        else:
            power = np.ones(3)
            notes.append("no light_power.txt: power 1")
        where = str(root / "camera_pos.txt")
    try:
        size_cm = float(np.asarray(size_v, dtype=np.float64).ravel()[0])
    except (TypeError, ValueError, IndexError) as e:
        raise UvbrdfError(f"{root}: the crop's size must be a number of centimetres ({e})") from e
    if not (np.isfinite(size_cm) and size_cm > 0):
        raise UvbrdfError(f"{root}: the crop's size must be positive (centimetres), got {size_cm}")
    if lights is None:
        lights = cams.copy()
        notes.append("no light positions: light = camera (collocated flash)")
    if lights.shape != cams.shape:
        raise UvbrdfError(f"{root}: {len(cams)} camera positions but {len(lights)} light positions")
    # which photo goes with which position
    if idx is not None:
        absent = [i for i in idx if i not in numbered]
        if absent:
            raise UvbrdfError(f"{where}: idx names photos {absent} that are not in {root}")
        files = [numbered[i] for i in idx]
        if len(cams) == len(idx):
            pass
        elif len(cams) > max(idx):
            cams, lights = cams[idx], lights[idx]
        else:
            raise UvbrdfError(f"{where}: {len(cams)} positions cannot be matched to idx {idx}")
    else:
        files = [numbered[i] for i in sorted(numbered)]
        if len(cams) != len(files):
            raise UvbrdfError(f"{where}: {len(cams)} positions for {len(files)} photos; give one "
                              "x,y,z line per photo (or an idx list)")
    if np.any(cams[:, 2] <= 0) or np.any(lights[:, 2] <= 0):
        raise UvbrdfError(f"{where}: camera/light must be above the plane (z > 0, centimetres)")
    side = None
    for p in files:
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise UvbrdfError(f"{p}: cannot decode the image (corrupt or not a PNG)")
        h, w = img.shape[:2]
        if h != w:
            raise UvbrdfError(f"{p}: {w} x {h} pixels; MaterialGAN photos are square crops")
        if side is None:
            side = h
        elif h != side:
            raise UvbrdfError(f"{p}: {h} pixels square, the first photo has {side}")
        if img.dtype != np.uint8:
            notes.append(f"{p.name}: {img.dtype} pixels (the format is 8-bit)")
    assert side is not None
    return MaterialGANFolder(root, files, cams * CM, lights * CM, size_cm * CM, power, layout,
                             int(side), notes)


def import_materialgan(src: str | Path, out: str | Path, *, overwrite: bool = False
                       ) -> Path:
    """Write a MaterialGAN folder as a ``uvbrdf-capture/1`` rectified capture.

    The PNGs are copied unchanged into ``out/photos/`` with ``"encoding": "gamma2.2"``; the
    positions become metres, the plane the square crop (``size x size``, centred on the origin,
    row 0 at +y), every photo's ``light_intensity`` the renderer's :math:`10^{-4} P` (module
    text) with ``"radiometric_calibration": "uncalibrated"``; the source and what was assumed
    go to the ``"source"`` key.  Written to a temporary sibling, then moved into place.

    Parameters
    ----------
    src : path
        A MaterialGAN capture folder (:func:`read_materialgan`).
    out : path
        The capture directory to write; an existing capture directory is replaced only with
        ``overwrite``.

    Returns
    -------
    Path of the capture directory.

    Examples
    --------
    >>> import tempfile
    >>> from uvbrdf.capture.files.photo_io import write_grey_photos
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = write_grey_photos(d, 3)
    >>> _ = (d / "camera_pos.txt").write_text("0,0,30\\n3,0,30\\n0,3,30\\n")
    >>> _ = (d / "image_size.txt").write_text("12.0\\n")
    >>> cap = read_capture(import_materialgan(d, d / "capture"))
    >>> cap.kind, cap.encoding, cap.plane, cap.photos[2].camera_position.tolist()
    ('rectified', 'gamma2.2', (0.12, 0.12), [0.0, 0.03, 0.3])
    """
    f = read_materialgan(src)
    out = Path(out)
    if out.exists():
        if not (out / "capture.json").is_file() and any(out.iterdir()):
            raise UvbrdfError(f"{out}: exists and is not a capture directory; choose another "
                              "--out or empty it")
        if (out / "capture.json").is_file() and not overwrite:
            raise UvbrdfError(f"{out}: a capture already exists there; choose another --out or "
                              "pass --force")
    e = f.light_power * 1e-4          # P / d_cm^2 = 1e-4 P / d_m^2
    photos = []
    for i, (p, cp, lp) in enumerate(zip(f.files, f.camera_positions, f.light_positions,
                                        strict=True)):
        photos.append({"file": f"photos/{i:04d}.png", "camera_position": cp.tolist(),
                       "light_position": lp.tolist(), "light_intensity": e.tolist(),
                       "source_file": p.name})
    d: dict[str, Any] = {
        "format": CAPTURE_FORMAT, "kind": "rectified", "encoding": "gamma2.2",
        "flash": {"offset_m": [0.0, 0.0, 0.0], "falloff_exponent": 0.0},
        "plane": {"width_m": f.size_m, "height_m": f.size_m},
        "photos": photos,
        "radiometric_calibration": "uncalibrated",
        "source": {"format": "materialgan", "folder": str(f.root.resolve()), "layout": f.layout,
                   "units": "cm", "light_power": f.light_power.tolist(), "pixels": f.pixels,
                   "notes": f.notes},
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_partials(out)
    tmp = partial_path(out)
    tmp.mkdir()
    try:
        (tmp / "photos").mkdir()
        for p, ph in zip(f.files, photos, strict=True):
            shutil.copyfile(p, tmp / ph["file"])
        (tmp / "capture.json").write_text(json.dumps(d, indent=1) + "\n")
        tmp.chmod(0o755)
        read_capture(tmp)                   # the written capture must read back
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
