r"""The scanned material for artists and engines: glTF 2.0 binary (.glb), OBJ + MTL, PNG textures.

:func:`export_material` fits the glTF metallic-roughness material per pixel
(:func:`uvbrdf.apply.pbr.fit_gltf_material`), integrates the surface (Hui et al. 2017, Sec. 5.1;
:func:`uvbrdf.surface.mesh.surface_from_reconstruction`) and writes

* ``material.glb``: one glTF 2.0 binary (Khronos, *glTF 2.0 Specification*, Sec. 4.4 "GLB File
  Format") with the height-field mesh in metres (positions, normals, tangents, ``TEXCOORD_0``,
  triangle indices; glTF's +Y up frame is the sample's plane frame: the sample faces +Z, the
  viewer, like a picture), one material with ``baseColorTexture`` (sRGB), ``metallicRoughness
  Texture`` (linear; G = roughness, B = metallic, as glTF requires; R unused, 255) and
  ``normalTexture`` (tangent space), the PNGs embedded;
* ``material.obj`` + ``material.mtl``: the same mesh with ``vt`` / ``vn``, the material with
  ``map_Kd`` and the PBR extension of the MTL format (``Pr`` / ``Pm``, ``map_Pr`` /
  ``map_Pm``, ``norm``), referring to the PNGs beside it;
* the PNG textures: ``base_color.png``, ``metallic_roughness.png``, ``roughness.png``,
  ``metallic.png``, ``normal.png``;
* ``material.json``: the fit's errors (:func:`uvbrdf.apply.pbr.fit_report`, under the capture's
  flashes and novel lights, beside the lobe-width approximation
  :func:`uvbrdf.surface.mesh.pbr_maps`) and what was written, and ``fit_comparison.png``
  (:func:`uvbrdf.apply.pbr.fit_figure`: both renderings side by side).

Texture layout: row 0 of every texture is the sample's top (+y), columns run along +x; UV
(0, 0) is the top-left corner (glTF's convention) and vertex ``(i, j)`` sits at the centre of
texel ``(i, j)``.  The mesh carries the integrated relief, so the normal texture holds what the
mesh does not: the reconstruction's normal expressed in the frame of the mesh's own smooth
normal :math:`\mathbf N`, tangent :math:`\mathbf T` (along +u, +x) and bitangent
:math:`\mathbf B = \mathbf N\times\mathbf T` (up the image; tangent ``w`` = +1), stored as
:math:`(\mathbf n + 1) / 2` (glTF Sec. 3.9.3, +Y up, the OpenGL convention).
"""

from __future__ import annotations

import json
import struct
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvbrdf.common.colour import linear_to_srgb8, png_bytes, write_png
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError
from uvbrdf.surface.mesh import axis_signs, pbr_maps, surface_from_reconstruction
from uvbrdf.svbrdf.result import Reconstruction

__all__ = [
    "EXPORT_FORMATS",
    "texture_layout",
    "material_mesh",
    "tangent_space_normals",
    "material_textures",
    "write_glb",
    "read_glb",
    "write_obj",
    "export_material",
]

#: what :func:`export_material` writes
EXPORT_FORMATS = ("glb", "obj", "png")

_FLOAT, _UINT32 = 5126, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_LINEAR, _LINEAR_MIPMAP_LINEAR, _CLAMP = 9729, 9987, 33071


def texture_layout(rec: Reconstruction, img: ArrayLike) -> NDArray:
    """Reorder an (H, W, ...) map of the reconstruction so that row 0 is the sample's top (+y)
    and columns run along +x: the layout of an image shown the right way up.

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> rec = _doc_reconstruction()                      # rows already run along -y
    >>> a = np.arange(24).reshape(4, 6)
    >>> bool(np.array_equal(texture_layout(rec, a), a))
    True
    """
    sx, sy = axis_signs(rec)
    out = np.asarray(img)
    out = out[::-1] if sy > 0 else out
    return np.ascontiguousarray(out[:, ::-1] if sx < 0 else out)


def material_mesh(rec: Reconstruction, height: ArrayLike) -> dict[str, NDArray]:
    r"""The height-field mesh of the material, in texture layout (:func:`texture_layout`).

    One vertex per pixel, at the pixel's world point lifted to its height (metres); normals
    :math:`\propto(-\partial_x h, -\partial_y h, 1)` (central differences), tangents along +x
    on the surface, orthogonal to the normal, ``w`` = +1; UVs at texel centres; two
    counter-clockwise triangles (seen from +z) per grid cell.

    Returns
    -------
    dict with ``positions``, ``normals`` (N, 3) float32, ``tangents`` (N, 4) float32, ``uv``
    (N, 2) float32, ``indices`` (T, 3) uint32 and ``shape`` (H, W).

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> rec = _doc_reconstruction()
    >>> m = material_mesh(rec, np.zeros(rec.shape))
    >>> m["positions"].shape, m["indices"].shape, np.round(m["uv"][0] * 24).tolist()
    ((24, 3), (30, 3), [2.0, 3.0])
    """
    h = np.asarray(height, np.float64)
    if h.shape != rec.shape or not np.all(np.isfinite(h)):
        raise UvbrdfError(f"material_mesh: height must be finite and {rec.shape}, got {h.shape}")
    ht = texture_layout(rec, h)
    wp = texture_layout(rec, np.asarray(rec.world_points, np.float64))
    rows, cols = ht.shape
    ps = float(rec.pixel_size)
    hx = np.gradient(ht, ps, axis=1)
    hy = -np.gradient(ht, ps, axis=0)  # rows run along -y
    n = np.stack([-hx, -hy, np.ones_like(ht)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    t = np.stack([np.ones_like(ht), np.zeros_like(ht), hx], -1)
    t -= np.sum(t * n, -1, keepdims=True) * n
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    pos = np.concatenate([wp[..., :2], ht[..., None]], -1)
    jj, ii = np.meshgrid(np.arange(cols), np.arange(rows))
    uv = np.stack([(jj + 0.5) / cols, (ii + 0.5) / rows], -1)
    idx = np.arange(rows * cols).reshape(rows, cols)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
    tri = np.concatenate([np.stack([a, b, c], 1), np.stack([c, b, d], 1)])
    tang = np.concatenate([t, np.ones(t.shape[:-1] + (1,))], -1)
    return {"positions": pos.reshape(-1, 3).astype(np.float32),
            "normals": n.reshape(-1, 3).astype(np.float32),
            "tangents": tang.reshape(-1, 4).astype(np.float32),
            "uv": uv.reshape(-1, 2).astype(np.float32), "indices": tri.astype(np.uint32),
            "shape": np.array([rows, cols])}


def tangent_space_normals(normals: ArrayLike, mesh: dict[str, NDArray]) -> NDArray[np.float64]:
    r"""World normals (H, W, 3) in texture layout, expressed in the mesh's tangent frames.

    :math:`(\mathbf n\cdot\mathbf T, \mathbf n\cdot\mathbf B, \mathbf n\cdot\mathbf N)` with
    :math:`\mathbf B = \mathbf N\times\mathbf T\,w` (glTF 2.0 Sec. 3.7.2.1); unit vectors, NaN
    normals become (0, 0, 1).

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> rec = _doc_reconstruction()
    >>> m = material_mesh(rec, np.zeros(rec.shape))            # a flat mesh: T = x, B = y
    >>> tangent_space_normals(texture_layout(rec, rec.normals), m)[0, 0].round(4).tolist()
    [-0.0995, 0.0, 0.995]
    """
    rows, cols = (int(v) for v in mesh["shape"])
    n = np.asarray(normals, np.float64).reshape(-1, 3)
    if n.shape[0] != rows * cols:
        raise UvbrdfError(f"tangent_space_normals: {n.shape[0]} normals for a {rows} x {cols} "
                          f"mesh")
    n = np.where(np.all(np.isfinite(n), -1, keepdims=True), n, [0.0, 0.0, 1.0])
    nn = mesh["normals"].astype(np.float64)
    tt = mesh["tangents"][:, :3].astype(np.float64)
    bb = np.cross(nn, tt) * mesh["tangents"][:, 3:4]
    out = np.stack([np.sum(n * tt, -1), np.sum(n * bb, -1), np.sum(n * nn, -1)], -1)
    out[:, 2] = np.maximum(out[:, 2], 1e-3)  # a normal-map normal points out of the surface
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return out.reshape(rows, cols, 3)


def material_textures(rec: Reconstruction, maps: dict[str, NDArray], mesh: dict[str, NDArray]
                      ) -> dict[str, NDArray[np.uint8]]:
    """8-bit textures in texture layout: ``base_color`` (sRGB), ``metallic_roughness`` (linear;
    R = 255, G = roughness, B = metallic), ``roughness``, ``metallic`` (grey) and ``normal``
    (tangent space, (n + 1) / 2).

    Examples
    --------
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> from uvbrdf.apply.pbr import fit_gltf_material
    >>> rec = _doc_reconstruction()
    >>> tex = material_textures(rec, fit_gltf_material(rec), material_mesh(rec, np.zeros((4, 6))))
    >>> sorted(tex), tex["metallic_roughness"].shape
    (['base_color', 'metallic', 'metallic_roughness', 'normal', 'roughness'], (4, 6, 3))
    """
    def grey(x: ArrayLike) -> NDArray[np.uint8]:
        return np.round(np.clip(np.asarray(x, np.float64), 0, 1) * 255).astype(np.uint8)

    rough = grey(texture_layout(rec, maps["roughness"]))
    metal = grey(texture_layout(rec, maps["metallic"]))
    mr = np.stack([np.full_like(rough, 255), rough, metal], -1)
    nts = tangent_space_normals(texture_layout(rec, rec.normals), mesh)
    return {"base_color": linear_to_srgb8(texture_layout(rec, maps["base_color"])),
            "metallic_roughness": mr, "roughness": rough, "metallic": metal,
            "normal": grey((nts + 1) / 2)}


def write_glb(path: str | Path, mesh: dict[str, NDArray], textures: dict[str, NDArray[np.uint8]],
              name: str = "uvbrdf material", extras: dict[str, Any] | None = None) -> Path:
    """Write a glTF 2.0 binary: the mesh of :func:`material_mesh`, one metallic-roughness
    material with the ``base_color``, ``metallic_roughness`` and ``normal`` textures of
    :func:`material_textures` embedded as PNG (temporary name, then rename).

    Examples
    --------
    >>> import tempfile
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> from uvbrdf.apply.pbr import fit_gltf_material
    >>> rec = _doc_reconstruction()
    >>> m = material_mesh(rec, np.zeros(rec.shape))
    >>> p = write_glb(Path(tempfile.mkdtemp()) / "m.glb", m,
    ...               material_textures(rec, fit_gltf_material(rec), m))
    >>> p.read_bytes()[:4], read_glb(p)["positions"].shape
    (b'glTF', (24, 3))
    """
    path = Path(path)
    need = ("base_color", "metallic_roughness", "normal")
    if any(k not in textures for k in need):
        raise UvbrdfError(f"write_glb: textures need {need}; build them with material_textures()")
    blob = bytearray()
    views: list[dict[str, Any]] = []

    def add_view(data: bytes, target: int | None) -> int:
        while len(blob) % 4:
            blob.append(0)
        v: dict[str, Any] = {"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)}
        if target is not None:
            v["target"] = target
        blob.extend(data)
        views.append(v)
        return len(views) - 1

    accessors: list[dict[str, Any]] = []

    def add_accessor(arr: NDArray, kind: str, target: int, minmax: bool = False) -> int:
        a = np.ascontiguousarray(arr)
        comp = _UINT32 if a.dtype == np.uint32 else _FLOAT
        acc: dict[str, Any] = {"bufferView": add_view(a.tobytes(), target),
                               "componentType": comp, "count": int(a.shape[0]), "type": kind}
        if minmax:
            acc["min"] = [float(v) for v in a.min(0)]
            acc["max"] = [float(v) for v in a.max(0)]
        accessors.append(acc)
        return len(accessors) - 1

    pos = mesh["positions"].astype(np.float32)
    attrs = {"POSITION": add_accessor(pos, "VEC3", _ARRAY_BUFFER, True),
             "NORMAL": add_accessor(mesh["normals"].astype(np.float32), "VEC3", _ARRAY_BUFFER),
             "TANGENT": add_accessor(mesh["tangents"].astype(np.float32), "VEC4", _ARRAY_BUFFER),
             "TEXCOORD_0": add_accessor(mesh["uv"].astype(np.float32), "VEC2", _ARRAY_BUFFER)}
    ind = add_accessor(mesh["indices"].astype(np.uint32).ravel(), "SCALAR", _ELEMENT_ARRAY_BUFFER)
    images = [{"bufferView": add_view(png_bytes(textures[k]), None), "mimeType": "image/png",
               "name": k} for k in need]
    doc: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "uvbrdf (Hui et al. 2017 reflectance capture)"},
        "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": name}],
        "meshes": [{"name": name, "primitives": [{"attributes": attrs, "indices": ind,
                                                  "material": 0, "mode": 4}]}],
        "materials": [{"name": name, "pbrMetallicRoughness": {
            "baseColorTexture": {"index": 0}, "metallicRoughnessTexture": {"index": 1},
            "metallicFactor": 1.0, "roughnessFactor": 1.0},
            "normalTexture": {"index": 2, "scale": 1.0}}],
        "samplers": [{"magFilter": _LINEAR, "minFilter": _LINEAR_MIPMAP_LINEAR,
                      "wrapS": _CLAMP, "wrapT": _CLAMP}],
        "textures": [{"sampler": 0, "source": i} for i in range(3)],
        "images": images, "accessors": accessors, "bufferViews": views,
    }
    while len(blob) % 4:
        blob.append(0)
    doc["buffers"] = [{"byteLength": len(blob)}]
    if extras:
        doc["asset"]["extras"] = extras
    js = json.dumps(doc, separators=(",", ":")).encode()
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    data = (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
            + struct.pack("<I4s", len(blob), b"BIN\x00") + bytes(blob))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial.glb")
    tmp.write_bytes(data)
    tmp.replace(path)
    return path


def read_glb(path: str | Path) -> dict[str, Any]:
    """Read back a .glb written by :func:`write_glb` with pygltflib: the first primitive's
    ``positions``, ``normals``, ``tangents``, ``uv``, ``indices``, the ``material`` (its glTF
    dict) and the decoded ``images`` (name -> uint8 array).

    Examples
    --------
    >>> # read_glb("out/material.glb")["images"]["metallic_roughness"][..., 1]  # roughness
    """
    import imageio.v3 as iio
    import pygltflib

    path = Path(path)
    try:
        g = pygltflib.GLTF2().load(str(path))
    except Exception as e:  # pygltflib raises assorted errors on a broken file
        raise UvbrdfError(f"{path}: not a readable glTF binary ({e})") from e
    if g is None or not g.meshes:
        raise UvbrdfError(f"{path}: no mesh in this glTF file")
    blob = g.binary_blob()
    kinds = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}

    def view_bytes(i: int) -> bytes:
        v = g.bufferViews[i]
        return blob[v.byteOffset or 0:(v.byteOffset or 0) + v.byteLength]

    def accessor(i: int) -> NDArray:
        a = g.accessors[i]
        dt = np.uint32 if a.componentType == _UINT32 else np.float32
        raw = np.frombuffer(view_bytes(a.bufferView), dt, count=a.count * kinds[a.type],
                            offset=a.byteOffset or 0)
        return raw.reshape(a.count, kinds[a.type]) if kinds[a.type] > 1 else raw

    prim = g.meshes[0].primitives[0]
    at = prim.attributes
    out: dict[str, Any] = {"positions": accessor(at.POSITION), "normals": accessor(at.NORMAL),
                           "tangents": accessor(at.TANGENT), "uv": accessor(at.TEXCOORD_0),
                           "indices": accessor(prim.indices).reshape(-1, 3)}
    out["material"] = json.loads(g.materials[prim.material].to_json())
    out["images"] = {im.name or str(k): iio.imread(view_bytes(im.bufferView), extension=".png")
                     for k, im in enumerate(g.images)}
    return out


def _rows(fmt: str, values: NDArray) -> str:
    """``fmt`` filled row by row with ``values`` (N, K): one printf-style formatting of all
    rows at once (the same text as formatting each row, without a Python loop per row)."""
    v = np.asarray(values)
    return (fmt * v.shape[0]) % tuple(v.ravel().tolist()) if v.size else ""


def write_obj(path: str | Path, mesh: dict[str, NDArray], texture_files: dict[str, str],
              name: str = "uvbrdf_material") -> list[Path]:
    """Write the mesh as Wavefront OBJ with ``vt`` / ``vn`` and its ``.mtl`` beside it
    (``map_Kd``, ``map_Pr``, ``map_Pm``, ``norm`` and ``map_Bump`` naming the PNGs in
    ``texture_files``: base_color, roughness, metallic, normal), temporary names then rename.

    OBJ's ``vt`` has v = 0 at the image's bottom, so v is written as 1 - v(glTF).

    Examples
    --------
    >>> import tempfile
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> rec = _doc_reconstruction()
    >>> files = write_obj(Path(tempfile.mkdtemp()) / "m.obj", material_mesh(rec, np.zeros((4, 6))),
    ...                   {"base_color": "b.png", "roughness": "r.png", "metallic": "m.png",
    ...                    "normal": "n.png"})
    >>> [f.name for f in files], files[0].read_text().count("\\nf ")
    (['m.obj', 'm.mtl'], 30)
    """
    path = Path(path)
    mtl = path.with_suffix(".mtl")
    need = ("base_color", "roughness", "metallic", "normal")
    if any(k not in texture_files for k in need):
        raise UvbrdfError(f"write_obj: texture_files need {need}")
    pos, nrm, uv = mesh["positions"], mesh["normals"], mesh["uv"]
    uv_obj = np.stack([uv[:, 0], 1.0 - uv[:, 1]], -1)
    tri = mesh["indices"].astype(np.int64) + 1
    lines = [f"# uvbrdf: scanned material, metres; {len(pos)} vertices, {len(tri)} triangles",
             f"mtllib {mtl.name}", f"o {name}"]
    body = "\n".join(lines) + "\n"
    body += _rows("v %.7g %.7g %.7g\n", pos)
    body += _rows("vt %.7g %.7g\n", uv_obj)
    body += _rows("vn %.6f %.6f %.6f\n", nrm)
    body += f"usemtl {name}\ns 1\n"
    body += _rows("f %d/%d/%d %d/%d/%d %d/%d/%d\n", np.repeat(tri, 3, axis=1))
    t = texture_files
    mtl_text = (f"# uvbrdf: glTF metallic-roughness material fitted to the scan\n"
                f"newmtl {name}\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 2\n"
                f"Pr 1\nPm 1\nmap_Kd {t['base_color']}\nmap_Pr {t['roughness']}\n"
                f"map_Pm {t['metallic']}\nnorm {t['normal']}\nmap_Bump -bm 1 {t['normal']}\n")
    path.parent.mkdir(parents=True, exist_ok=True)
    out = []
    for p, text in ((path, body), (mtl, mtl_text)):
        tmp = p.with_name(p.stem + ".partial" + p.suffix)
        tmp.write_text(text)
        tmp.replace(p)
        out.append(p)
    return out


def _jsonable(d: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k != "images"}


def export_material(reconstruction: Reconstruction, out_dir: str | Path,
                    formats: Sequence[str] = EXPORT_FORMATS, *, height: ArrayLike | None = None,
                    maps: dict[str, NDArray] | None = None, report: bool = True,
                    progress: bool = False) -> dict[str, Path]:
    """Fit the glTF material and write it for artists and engines (see the module text).

    Parameters
    ----------
    reconstruction : Reconstruction
        Or any model with its normals, capture geometry, ``render`` and ``render_photo``
        (:class:`uvbrdf.apply.model.RunModel`) when ``maps`` is given.
    out_dir : folder to write into (created; files are written under temporary names and
        renamed, so a file is either complete or absent).
    formats : any of ``"glb"``, ``"obj"``, ``"png"`` (``obj`` also writes the PNGs it names).
    height : (H, W) metres, optional; default :func:`surface_from_reconstruction`.
    maps : optional result of :func:`uvbrdf.apply.pbr.fit_gltf_material` (fitted if absent).
    report : score the fit (:func:`uvbrdf.apply.pbr.fit_report`) into ``material.json``.
    progress : progress bars.

    Returns
    -------
    dict name -> Path: ``glb``, ``obj``, ``mtl``, each texture by name, ``json``.

    Examples
    --------
    >>> import tempfile
    >>> from uvbrdf.apply.edit import _doc_reconstruction
    >>> files = export_material(_doc_reconstruction(), tempfile.mkdtemp(), ("glb",))
    >>> sorted(files)
    ['fit_comparison', 'glb', 'json']
    """
    from uvbrdf.apply.pbr import fit_gltf_material, fit_report

    fmts = [str(f).lower().lstrip(".") for f in formats]
    bad = [f for f in fmts if f not in EXPORT_FORMATS]
    if bad or not fmts:
        raise UvbrdfError(f"export: unknown format(s) {bad or fmts}; use "
                          f"{', '.join(EXPORT_FORMATS)}")
    rec = reconstruction
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise UvbrdfError(f"{out}: exists and is not a folder; choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    steps = ["fit", "surface", "files"] + (["report"] if report else [])
    bar = progress_bar(total=len(steps), desc="export", show=progress, unit="step")

    def done(next_step: str | None) -> None:
        if bar is not None:
            bar.update(1)
            if next_step:
                bar.set_postfix_str(next_step)

    try:
        if bar is not None:
            bar.set_postfix_str("fit")
        m = fit_gltf_material(rec, progress=progress) if maps is None else maps
        done("surface")
        h = surface_from_reconstruction(rec, progress=progress) if height is None else \
            np.asarray(height, np.float64)
        mesh = material_mesh(rec, h)
        done("files")
        tex = material_textures(rec, m, mesh)
        files: dict[str, Path] = {}
        names = {"base_color": "base_color.png", "metallic_roughness": "metallic_roughness.png",
                 "roughness": "roughness.png", "metallic": "metallic.png",
                 "normal": "normal.png"}
        if "png" in fmts or "obj" in fmts:
            for k, fn in names.items():
                files[k] = write_png(out / fn, tex[k])
        if "obj" in fmts:
            files["obj"], files["mtl"] = write_obj(out / "material.obj", mesh, names)
        summary: dict[str, Any] = {
            "format": "uvbrdf-material/1",
            "model": "glTF 2.0 metallic-roughness (Lambert + GGX, Schlick Fresnel)",
            "size_px": list(rec.shape), "pixel_size_m": rec.pixel_size,
            "size_m": [rec.shape[1] * rec.pixel_size, rec.shape[0] * rec.pixel_size],
            "relief_range_m": float(np.ptp(h)),
            "metallic_mean": float(np.mean(m["metallic"])),
            "roughness_median": float(np.median(m["roughness"])),
        }
        if "glb" in fmts:
            files["glb"] = write_glb(out / "material.glb", mesh, tex,
                                     extras={"uvbrdf": summary})
        done("report" if report else None)
        if report:
            import matplotlib.pyplot as plt

            from uvbrdf.apply.pbr import fit_figure

            # the lobe-width maps exist only for a tabulated (dictionary) BRDF
            rep = fit_report(rec, m, baseline=pbr_maps(rec)
                             if isinstance(rec, Reconstruction) else None)
            summary["fit"] = _jsonable(rep)
            fig = fit_figure(rec, rep)
            fp = out / "fit_comparison.png"
            tmp_png = out / "fit_comparison.partial.png"
            fig.savefig(tmp_png, dpi=110)
            plt.close(fig)
            tmp_png.replace(fp)
            files["fit_comparison"] = fp
            done(None)
        summary["files"] = sorted(p.name for p in files.values())
        jp = out / "material.json"
        tmp = out / "material.partial.json"
        tmp.write_text(json.dumps(summary, indent=1) + "\n")
        tmp.replace(jp)
        files["json"] = jp
    finally:
        if bar is not None:
            bar.close()
    return files
