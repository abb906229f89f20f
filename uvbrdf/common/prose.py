"""Sentences with computed numbers, for the chapters' text.

A chapter's prose quotes only numbers that a cell computed: a code cell renders the sentence
(:func:`say`) as Markdown output, so the number a reader sees is the one the run produced and
``tests/test_chapter_prose.py`` can check every other number in the prose against the outputs.
"""

from __future__ import annotations

import textwrap


def paragraph(text: str) -> str:
    """``text`` dedented, with its lines joined into paragraphs (blank lines and list items
    kept), as Markdown.

    >>> paragraph('''
    ...     One line
    ...     and the next.
    ...
    ...     * an item
    ...       continued''')
    'One line and the next.\\n\\n* an item continued'
    """
    out: list[str] = []
    for block in textwrap.dedent(text).strip("\n").split("\n\n"):
        items: list[str] = []
        for line in block.splitlines():
            if line.lstrip().startswith(("* ", "- ", "| ")) or not items:
                items.append(line.strip() if not line.lstrip().startswith("|") else line)
            else:
                items[-1] += " " + line.strip()
        out.append("\n".join(items))
    return "\n\n".join(out)


def say(text: str) -> None:
    """Display ``text`` (an f-string with the computed numbers) as Markdown in a notebook (the
    cell's output is then the sentence, and nothing else), or print it outside one.

    >>> say("median error 0.491")
    median error 0.491
    """
    md = paragraph(text)
    try:
        from IPython import get_ipython
        from IPython.display import Markdown, display
    except ImportError:  # pragma: no cover - IPython is a notebooks extra
        get_ipython = None
    if get_ipython is not None and get_ipython() is not None:
        display(Markdown(md))
    else:
        print(md)
