r"""Tabulating the three named libraries on a grid: ``synthetic``, ``merl-nbrdf``, ``merl``.

The project's analytic materials (:mod:`uvbrdf.library.synthetic`) evaluated at every grid node
(:func:`tabulate_synthetic`); the 100 MERL materials as Neural-BRDF networks (Sztrajman et al.
2021, :mod:`uvbrdf.brdf.nbrdf`) evaluated on the grid; and real MERL ``.binary`` files
(Matusik et al. 2003), size/header-checked and box-averaged onto the grid. Each material gets its
trait label of Hui et al. (2017), Sec. 5.2 (:data:`MERL_TRAITS`). The results are
:class:`~uvbrdf.library.dictionary.Library` objects; :func:`uvbrdf.library.core.load_library`
caches them.
"""

from __future__ import annotations

import hashlib
import os
import warnings
from pathlib import Path

import numpy as np

from uvbrdf.brdf.grid import Grid, as_grid
from uvbrdf.common.progress import progress_bar
from uvbrdf.errors import UvbrdfError
from uvbrdf.library.dictionary import Library, table_hash
from uvbrdf.library.synthetic import TRAITS, definition_hash, geometry, synthetic_materials

__all__ = ["MERL_TRAITS", "tabulate_synthetic"]

_M, _F, _A = TRAITS  # "metal+metallic-paint", "fabric+diffuse-paint", "acrylic+plastic"

#: Trait labels of the 100 public MERL materials (Hui et al. 2017, Sec. 5.2, three groups chosen
#: "by visual inspection"). Materials outside the named families go to the closest group:
#: metallic minerals and effect (pearl, colour-changing) paints -> metal + metallic paint;
#: matte ceramics, foams and the diffuse standard -> fabric + diffuse paint; finished woods,
#: phenolics, rubbers, polymers (delrin, nylon, pvc, teflon, polyethylene), polished stones and
#: glossy ceramics (a coloured body under a dielectric gloss) -> acrylic + plastic.
MERL_TRAITS: dict[str, str] = {
    "alum-bronze": _M, "alumina-oxide": _F, "aluminium": _M, "aventurnine": _A,
    "beige-fabric": _F, "black-fabric": _F, "black-obsidian": _A, "black-oxidized-steel": _M,
    "black-phenolic": _A, "black-soft-plastic": _A, "blue-acrylic": _A, "blue-fabric": _F,
    "blue-metallic-paint": _M, "blue-metallic-paint2": _M, "blue-rubber": _A, "brass": _M,
    "cherry-235": _A, "chrome": _M, "chrome-steel": _M, "colonial-maple-223": _A,
    "color-changing-paint1": _M, "color-changing-paint2": _M, "color-changing-paint3": _M,
    "dark-blue-paint": _F, "dark-red-paint": _F, "dark-specular-fabric": _F, "delrin": _A,
    "fruitwood-241": _A, "gold-metallic-paint": _M, "gold-metallic-paint2": _M,
    "gold-metallic-paint3": _M, "gold-paint": _M, "gray-plastic": _A,
    "grease-covered-steel": _M, "green-acrylic": _A, "green-fabric": _F, "green-latex": _A,
    "green-metallic-paint": _M, "green-metallic-paint2": _M, "green-plastic": _A,
    "hematite": _M, "ipswich-pine-221": _A, "light-brown-fabric": _F, "light-red-paint": _F,
    "maroon-plastic": _A, "natural-209": _A, "neoprene-rubber": _A, "nickel": _M,
    "nylon": _A, "orange-paint": _F, "pearl-paint": _M, "pickled-oak-260": _A,
    "pink-fabric": _F, "pink-fabric2": _F, "pink-felt": _F, "pink-jasper": _A,
    "pink-plastic": _A, "polyethylene": _A, "polyurethane-foam": _F, "pure-rubber": _A,
    "purple-paint": _F, "pvc": _A, "red-fabric": _F, "red-fabric2": _F,
    "red-metallic-paint": _M, "red-phenolic": _A, "red-plastic": _A,
    "red-specular-plastic": _A, "silicon-nitrade": _A, "silver-metallic-paint": _M,
    "silver-metallic-paint2": _M, "silver-paint": _M, "special-walnut-224": _A,
    "specular-black-phenolic": _A, "specular-blue-phenolic": _A,
    "specular-green-phenolic": _A, "specular-maroon-phenolic": _A,
    "specular-orange-phenolic": _A, "specular-red-phenolic": _A,
    "specular-violet-phenolic": _A, "specular-white-phenolic": _A,
    "specular-yellow-phenolic": _A, "ss440": _M, "steel": _M, "teflon": _A,
    "tungsten-carbide": _M, "two-layer-gold": _M, "two-layer-silver": _M,
    "violet-acrylic": _A, "violet-rubber": _A, "white-acrylic": _A,
    "white-diffuse-bball": _F, "white-fabric": _F, "white-fabric2": _F, "white-marble": _A,
    "white-paint": _F, "yellow-matte-plastic": _A, "yellow-paint": _F,
    "yellow-phenolic": _A, "yellow-plastic": _A,
}

#: Trait of a material whose name is not in :data:`MERL_TRAITS` (e.g. a renamed MERL file).
UNLABELLED = "unlabelled"



# --------------------------------------------------------------------------------------------
# building the libraries
# --------------------------------------------------------------------------------------------
def tabulate_synthetic(grid: Grid | str | tuple[int, int, int] = "medium",
                       progress: bool = False, chunk: int = 1 << 15) -> Library:
    """Tabulate the synthetic materials (:func:`uvbrdf.library.synthetic.synthetic_materials`) on a
    grid.

    Nodes are processed in chunks: the light/view geometry of a chunk is computed once and
    shared by all materials; nodes below the horizon (:meth:`Grid.above_horizon`) are -1.

    Examples
    --------
    >>> lib = tabulate_synthetic((6, 3, 3))
    >>> lib.table.shape[1:], lib.table.dtype, len(lib) > 90
    ((54, 3), dtype('float32'), True)
    """
    from uvbrdf.brdf.coords import half_diff_to_dirs

    grid = as_grid(grid)
    mats = synthetic_materials()
    table = np.full((len(mats), grid.size, 3), -1.0, dtype=np.float32)
    above = np.flatnonzero(grid.above_horizon())
    th_n, td_n, pd_n = grid.theta_h_nodes(), grid.theta_d_nodes(), grid.phi_d_nodes()
    per_h = grid.n_theta_d * grid.n_phi_d
    bar = progress_bar(total=above.size * len(mats), desc=f"tabulate synthetic {grid.shape}",
                       show=progress, unit="node", unit_scale=True)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        for s in range(0, above.size, chunk):
            k = above[s:s + chunk]
            ih, rem = np.divmod(k, per_h)
            jd, kp = np.divmod(rem, grid.n_phi_d)
            wi, wo = half_diff_to_dirs(th_n[ih], td_n[jd], pd_n[kp])
            g = geometry(wi, wo)
            for m, mat in enumerate(mats):
                f = mat.eval_geometry(g)
                table[m, k] = np.where(np.isfinite(f), np.maximum(f, 0.0), 0.0)
                if bar is not None:
                    bar.update(k.size)
    if bar is not None:
        bar.close()
    names = [m.name for m in mats]
    prov = {
        "library": "synthetic",
        "source": "uvbrdf.library.synthetic (analytic lobes defined by the project)",
        "licence": "MIT (generated by uvbrdf)",
        "citation": f"uvbrdf synthetic library v{_synthetic_version()}; models: Walter et al. "
                    "2007 (GGX), Oren & Nayar 1994, Estevez & Kulla 2017 (sheen), Cook & "
                    "Torrance 1982 (Fresnel)",
        "method": f"analytic evaluation at the nodes of grid {grid.shape} (MERL warps, nodes at "
                  "bin lower edges); below-horizon nodes -1; float32",
        "definition_sha256": definition_hash(),
        "grid": list(grid.shape),
        "families": {m.name: m.family for m in mats},
    }
    prov["sha256"] = table_hash(names, table)
    return Library(names, table, grid, [m.trait for m in mats], prov)


def _synthetic_version() -> int:
    from uvbrdf.library.synthetic import SYNTHETIC_VERSION

    return SYNTHETIC_VERSION


def nbrdf_zip(data_dir: str | os.PathLike[str] | None) -> Path:
    """Locate a verified ``merl_nbrdf.zip``: data_dir, $UVBRDF_DATA_DIR, the fetch cache."""
    from uvbrdf.library.data import dataset_cache_dir, find_local_file, read_manifest

    m = read_manifest("merl-nbrdf")
    entry = m["files"][0]
    p = find_local_file("merl-nbrdf", entry["name"], [data_dir] if data_dir else [])
    if p is not None:
        return p
    looked = [str(Path(data_dir))] if data_dir else []
    if os.environ.get("UVBRDF_DATA_DIR"):
        looked.append(f"$UVBRDF_DATA_DIR={os.environ['UVBRDF_DATA_DIR']} (and merl_fits/)")
    looked.append(str(dataset_cache_dir("merl-nbrdf")))
    raise UvbrdfError(
        f"merl-nbrdf: {entry['name']} (size {entry['size']}, sha256 {entry['sha256']}) not found "
        f"in {', '.join(looked)}. Run `uvbrdf fetch merl-nbrdf`, or download "
        f"{entry['urls'][0]} by hand and put it in a folder given as data_dir / "
        "$UVBRDF_DATA_DIR")


def tabulate_nbrdf(zip_path: Path, grid: Grid, progress: bool) -> Library:
    """The Neural-BRDF networks of ``zip_path`` (Sztrajman et al. 2021) tabulated on ``grid``."""
    from uvbrdf.brdf.nbrdf import read_nbrdf_zip, stack_networks
    from uvbrdf.library.data import read_manifest

    nets = read_nbrdf_zip(zip_path)
    st = stack_networks(nets)
    table = st.tabulate(grid, progress=progress)
    names = list(st.names)
    m = read_manifest("merl-nbrdf")
    prov = {
        "library": "merl-nbrdf",
        "source": f"{m['files'][0]['urls'][0]} (sha256 {m['files'][0]['sha256']})",
        "licence": m["licence"]["spdx"] + (" - " + m["licence"].get("notes", "")),
        "citation": m["citation"]["text"] + " Data: " + read_manifest("merl-100")["citation"][
            "text"],
        "method": f"Neural-BRDF networks (uvbrdf.brdf.nbrdf) evaluated at the nodes of grid "
                  f"{grid.shape}, max(0, exp(z) - 1); below-horizon nodes -1; float32",
        "grid": list(grid.shape),
    }
    traits = [MERL_TRAITS.get(n, UNLABELLED) for n in names]
    prov["sha256"] = table_hash(names, table)
    return Library(names, table, grid, traits, prov)


def merl_dir(data_dir: str | os.PathLike[str] | None) -> Path:
    """The folder of MERL ``.binary`` files: ``data_dir``, $UVBRDF_MERL_DIR, else the dataset
    cache."""
    d = data_dir if data_dir is not None else os.environ.get("UVBRDF_MERL_DIR")
    if d is None:
        from uvbrdf.library.data import dataset_cache_dir

        fetched = dataset_cache_dir("merl-100")
        if fetched.is_dir() and any(fetched.glob("*.binary")):
            return fetched
        raise UvbrdfError(
            "merl: no folder of MERL .binary files given; pass data_dir=... (CLI: --data-dir) or "
            "set UVBRDF_MERL_DIR (get the files with `uvbrdf fetch merl-100`, see "
            "data_manifest/merl-100.json)")
    p = Path(d).expanduser()
    if not p.is_dir():
        raise UvbrdfError(f"merl: {p} is not a folder of MERL .binary files")
    return p


def merl_files(folder: Path) -> list[Path]:
    """The MERL ``.binary`` files in ``folder`` (or its ``merl-100`` sub-folder), sorted."""
    files = sorted(folder.glob("*.binary"))
    if not files:
        sub = folder / "merl-100"
        if sub.is_dir():
            files = sorted(sub.glob("*.binary"))
    if not files:
        raise UvbrdfError(f"merl: no *.binary files in {folder}")
    return files


def merl_source_key(files: list[Path]) -> str:
    """A cache key of MERL files: SHA-256 of their names, sizes and modification times."""
    h = hashlib.sha256()
    for f in files:
        st = f.stat()
        h.update(f"{f.name}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def tabulate_merl(folder: Path, grid: Grid, progress: bool) -> Library:
    """The MERL materials in ``folder`` tabulated on ``grid`` (unreadable files left out with a
    warning)."""
    from uvbrdf.brdf.merl import read_merl, validate_merl_file

    files = merl_files(folder)
    good: list[Path] = []
    bad: list[str] = []
    for f in files:
        try:
            validate_merl_file(f)
            good.append(f)
        except UvbrdfError as e:
            bad.append(str(e))
    if bad:
        warnings.warn("merl: skipping invalid files: " + " | ".join(bad), stacklevel=3)
    if not good:
        raise UvbrdfError(f"merl: no valid MERL .binary file in {folder} ({len(bad)} invalid)")
    table = np.empty((len(good), grid.size, 3), dtype=np.float32)
    bar = progress_bar(total=len(good), desc=f"read MERL files -> {grid.shape}", show=progress,
                       unit="file", unit_scale=True)
    from uvbrdf.brdf.grid import MERL_GRID

    names = []
    for i, f in enumerate(good):
        b = read_merl(f, dtype=np.float32)
        if grid != MERL_GRID:
            coarser = all(a >= c for a, c in zip(MERL_GRID.shape, grid.shape, strict=True))
            b = b.resample(grid, "box" if coarser else "trilinear")
        v = b.values
        table[i] = np.where(np.all(v >= 0, axis=-1, keepdims=True), v, -1.0)
        names.append(f.stem)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    from uvbrdf.library.data import read_manifest

    m = read_manifest("merl-100")
    prov = {
        "library": "merl",
        "source": f"MERL .binary files in {folder}: " + ", ".join(f.name for f in good),
        "skipped": bad,
        "licence": m["licence"]["spdx"],
        "citation": m["citation"]["text"],
        "method": f"uvbrdf.brdf.merl.read_merl, box-averaged onto grid {grid.shape} "
                  f"(identity on the "
                  "MERL grid, trilinear if finer); unmeasured cells -1; float32",
        "grid": list(grid.shape),
    }
    traits = [MERL_TRAITS.get(n, UNLABELLED) for n in names]
    prov["sha256"] = table_hash(names, table)
    return Library(names, table, grid, traits, prov)
