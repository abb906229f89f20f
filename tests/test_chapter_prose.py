"""Every number in a chapter's prose comes from a visible cell.

A markdown cell of an executed chapter (notebooks/NN_name.ipynb) may hold integers of at most two
significant digits and one-digit decimals freely (grid sizes, budgets, thresholds of a rule). Any
other number (three or more significant digits, or a decimal of two, such as a quoted error
0.49) must be one that an output of the same chapter shows (printed, or rendered into the text
by a code cell; matched after rounding to the prose's decimals), or be one of:

* a year (1900-2039: the citations), or a section, figure or equation number (Sec. 3.2,
  a heading's 3.2);
* inside a quotation of the paper ("..."), or marked as the paper's figure with ``(paper: ...)``;
* inside an equation ($...$), on the allow-list of equation constants below;
* inside inline code or a link (paths, file names, identifiers).
"""

from __future__ import annotations

import re
from pathlib import Path

import nbformat
import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("[0-9]*.ipynb"))

# constants of the equations the chapters write out (value -> what it is)
EQUATION_CONSTANTS = {
    "0.0031308": "the sRGB transfer function's linear segment",
    "12.92": "the sRGB transfer function's linear slope",
    "1.055": "the sRGB transfer function's scale",
    "0.055": "the sRGB transfer function's offset",
    "2.4": "the sRGB transfer function's exponent",
}

_NUMBER = re.compile(r"(?<![A-Za-z_\d.,\-/])(\d{1,3}(?:,\d{3})+|\d+)(?:\.(\d+))?"
                     r"(?![A-Za-wyz_\d])")
_CODE = re.compile(r"```.*?```|`[^`]*`", re.S)
_LINK = re.compile(r"\]\([^)]*\)|https?://\S+")
_MATH = re.compile(r"\$\$.*?\$\$|\$[^$]*\$", re.S)
_REFERENCE = re.compile(r"(?:Secs?\.|Sections?|§|Figs?\.|Eqs?\.)\s*\(?[\d.]+\)?"
                        r"(?:\s*(?:-|–|,|/|and|or)\s*[\d.]+)*"
                        r"|^#+\s*[\d.]+", re.M)
_PAPER = re.compile(r"\"[^\"]*\"|“[^”]*”|\(paper: [^)]*\)")


def significant_digits(integer: str, fraction: str | None) -> int:
    """Significant digits of a written number (trailing zeros of an integer do not count).

    >>> significant_digits("0", "102"), significant_digits("100", None)
    (3, 1)
    >>> significant_digits("1,060", None)
    3
    >>> significant_digits("0", "90"), significant_digits("14", None)
    (2, 2)
    """
    integer = integer.replace(",", "")
    if fraction is None:
        return len(integer.lstrip("0").rstrip("0"))
    return len((integer + fraction).lstrip("0"))


def prose_numbers(markdown: str) -> list[tuple[str, float, int]]:
    """The numbers a markdown text holds that must be shown by an output (the module's rules):
    (as written, value, decimals).

    >>> prose_numbers('median 0.491 of 100; "0.123" and (paper: 0.456); `x_0.789`; in 2017')
    [('0.491', 0.491, 3)]
    >>> prose_numbers("Sec. 3.2 gives 0.49 at 20 samples and 1.5 deg")
    [('0.49', 0.49, 2), ('1.5', 1.5, 1)]
    >>> prose_numbers("$a = 0.0031308$ and $b = 1.234$ and 1,062 s")
    [('1.234', 1.234, 3), ('1,062', 1062.0, 0)]
    """
    text = _LINK.sub(" ", _CODE.sub(" ", markdown))
    text = _REFERENCE.sub(" ", _PAPER.sub(" ", text))
    text = _MATH.sub(lambda m: re.sub(r"\d+(?:\.\d+)?", lambda n: " " if n.group(0)
                                      in EQUATION_CONSTANTS else n.group(0), m.group(0)), text)
    out = []
    for m in _NUMBER.finditer(text):
        integer, fraction = m.group(1), m.group(2)
        digits = significant_digits(integer, fraction)
        if digits < 2 or (digits == 2 and fraction is None):
            continue
        if fraction is None and 1900 <= int(integer.replace(",", "")) <= 2039:
            continue
        value = float(integer.replace(",", "") + ("." + fraction if fraction else ""))
        out.append((m.group(0), value, len(fraction or "")))
    return out


def output_text(nb) -> str:
    """All text a chapter's code cells show: streams, plain text, markdown and HTML outputs."""
    parts = []
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        for out in cell.get("outputs", []):
            if "text" in out:
                parts.append(out["text"])
            for key in ("text/plain", "text/markdown", "text/html"):
                if key in out.get("data", {}):
                    parts.append(out["data"][key])
    return "\n".join(parts)


def shown_values(text: str) -> list[float]:
    """Every number in a text (thousands separators allowed, signs ignored).

    >>> shown_values("error 0.504 (1,062 s), 13%")
    [0.504, 1062.0, 13.0]
    """
    return [float(m.group(1).replace(",", "") + ("." + m.group(2) if m.group(2) else ""))
            for m in re.finditer(r"(\d{1,3}(?:,\d{3})+|\d+)(?:\.(\d+))?", text)]


def unshown(nb) -> list[tuple[int, str]]:
    """(cell index, number as written) for each prose number no output of the chapter shows."""
    values = shown_values(output_text(nb))
    shown = {}
    missing = []
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "markdown":
            continue
        for written, value, decimals in prose_numbers(cell.source):
            rounded = shown.setdefault(decimals, {round(v, decimals) for v in values})
            if round(value, decimals) not in rounded:
                missing.append((i, written))
    return missing


def test_the_scanner_finds_an_unshown_number_and_accepts_a_shown_one():
    nb = nbformat.v4.new_notebook(cells=[
        nbformat.v4.new_markdown_cell("the median is 0.896, and 0.123 too"),
        nbformat.v4.new_code_cell("print(x)", outputs=[nbformat.v4.new_output(
            "stream", name="stdout", text="median 0.8962\n")])])
    assert unshown(nb) == [(0, "0.123")]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_every_prose_number_is_shown_by_a_cell(path):
    nb = nbformat.read(path, as_version=4)
    missing = unshown(nb)
    assert not missing, (f"{path.name}: numbers in the prose that no output shows (cell index, "
                         f"number): {missing}")
