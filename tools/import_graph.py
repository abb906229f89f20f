"""Draw the package's import graph by layer and write the module table of docs/architecture.md.

Usage: ``python tools/import_graph.py [--check]``. Writes ``docs/figures/import_graph.png`` (one
column per layer of :data:`uvbrdf.layers.LAYERS`, an arrow per import between modules, red where an
import points downstream) and rewrites the table between the ``<!-- modules -->`` markers of
``docs/architecture.md``. With ``--check`` it writes nothing and exits 1 when the table is stale
(``tests/test_layers.py`` runs that check).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from uvbrdf.layers import LAYERS, import_graph, layer_of, may_import  # noqa: E402

DOC = ROOT / "docs" / "architecture.md"
FIGURE = ROOT / "docs" / "figures" / "import_graph.png"
BEGIN, END = "<!-- modules -->", "<!-- /modules -->"


def _summary(module: str) -> str:
    parts = module.split(".")
    path = ROOT.joinpath(*parts).with_suffix(".py")
    if not path.exists():
        path = ROOT.joinpath(*parts, "__init__.py")
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    first = doc.strip().split("\n\n")[0].replace("\n", " ")
    return first.replace("|", "\\|")


def module_table(graph: dict[str, set[str]]) -> str:
    rows = ["| layer | module | what it is |", "| --- | --- | --- |"]
    order = ["base", *LAYERS]
    mods = sorted((m for m in graph if m != "uvbrdf" and not m.endswith("__main__")),
                  key=lambda m: (order.index(layer_of(m)), m))
    for m in mods:
        rows.append(f"| {layer_of(m)} | `{m}` | {_summary(m)} |")
    return "\n".join(rows)


def draw(graph: dict[str, set[str]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = ["base", *LAYERS]
    hidden = {"uvbrdf.errors", *(f"uvbrdf.{c}" for c in LAYERS), "uvbrdf.cli.commands"}
    members = {c: sorted(m for m in graph if m != "uvbrdf" and layer_of(m) == c
                         and m not in hidden and not m.endswith("__main__")) for c in cols}
    members["base"] = ["uvbrdf.layers"]

    def label(m: str) -> str:
        return m.split(".", 2)[-1].replace("commands.", "") if "." in m[7:] else m[7:]

    step = 2.2
    pos, width = {}, {}
    for i, c in enumerate(cols):
        for j, m in enumerate(members[c]):
            pos[m], width[m] = (i * step, -j), 0.075 * len(label(m)) + 0.15
    height = max(len(v) for v in members.values()) + 1
    fig, ax = plt.subplots(figsize=(2.0 * len(cols) + 1, 0.42 * height + 1.5))
    for src, targets in graph.items():
        for dst in targets:
            # package-level imports (``from uvbrdf.x import y``) drawn to the module they name
            if dst not in pos and dst in hidden:
                continue
            if src not in pos or dst not in pos or src == dst:
                continue
            bad = not may_import(src, dst)
            (x0, y0), (x1, y1) = pos[src], pos[dst]
            same = layer_of(src) == layer_of(dst)
            start = (x0 + width[src], y0) if same else (x0, y0)
            end = (x1 + width[dst], y1)
            ax.annotate("", xy=end, xytext=start,
                        arrowprops=dict(arrowstyle="-|>", lw=1.6 if bad else 0.5,
                                        alpha=0.9 if bad else 0.35,
                                        color="red" if bad else ("#b5651d" if same else "0.3"),
                                        connectionstyle=f"arc3,rad={-0.6 if same else 0.08}",
                                        shrinkA=1, shrinkB=1))
    for i, c in enumerate(cols):
        ax.text(i * step + 0.45, 0.8, c, ha="center", va="bottom", fontsize=11, weight="bold")
        for m in members[c]:
            x, y = pos[m]
            ax.text(x, y, label(m), ha="left", va="center", fontsize=8,
                    bbox=dict(boxstyle="round,pad=0.2", fc="#eef3fb", ec="#5a7bb5", lw=0.6))
    ax.set_xlim(-0.3, step * len(cols))
    ax.set_ylim(-height + 0.5, 1.5)
    ax.axis("off")
    ax.set_title("uvbrdf import graph, generated from the code: one column per layer, upstream "
                 "on the "
                 "left; an arrow from a module to each module it imports\n(grey: from an earlier "
                 "layer, brown: within the layer, red: from a later layer - none allowed; "
                 "uvbrdf.errors, imported by nearly all, is left out)", fontsize=10)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")


def main(argv: list[str]) -> int:
    graph = import_graph(ROOT / "uvbrdf")
    table = module_table(graph)
    text = DOC.read_text()
    a, b = text.index(BEGIN) + len(BEGIN), text.index(END)
    fresh = text[:a] + "\n" + table + "\n" + text[b:]
    if "--check" in argv:
        if fresh != text:
            print(f"{DOC.relative_to(ROOT)}: the module table is stale; run "
                  "`python tools/import_graph.py`")
            return 1
        return 0
    DOC.write_text(fresh)
    draw(graph, FIGURE)
    print(f"wrote {DOC.relative_to(ROOT)} and {FIGURE.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
