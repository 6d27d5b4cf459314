"""Tables and text for every command: rich on a terminal, plain and full width elsewhere.

Off a terminal (a pipe, a log, CI) rich would wrap at 80 columns and cut long ids with an
ellipsis. There a table is plain text instead: one line per row, columns aligned with spaces,
no box drawing, no colour, nothing cut. On a terminal rich draws it, folding (never eliding)
a cell that does not fit, and keeping the first column, which names the row, whole. Rich
honours NO_COLOR (https://no-color.org) by itself.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import TextIO

# Wide enough that rich never wraps a line written off a terminal.
_PLAIN_WIDTH = 1 << 16


def is_terminal(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # closed, or not a real file
        return False


def console(stderr: bool = False):
    """A rich Console for ``print``-like output: no markup (clip names and failure reasons
    are text, not markup), no highlighting, and off a terminal no colour and no wrapping."""
    from rich.console import Console

    stream = sys.stderr if stderr else sys.stdout
    if is_terminal(stream):
        return Console(stderr=stderr, markup=False, highlight=False, emoji=False)
    return Console(
        stderr=stderr,
        width=_PLAIN_WIDTH,
        no_color=True,
        color_system=None,
        markup=False,
        highlight=False,
        emoji=False,
        soft_wrap=True,
    )


class Table:
    """Rows of text cells under column headings, printed by ``show``."""

    def __init__(self, *columns: str, title: str | None = None):
        self.columns = [str(c) for c in columns]
        self.title = title
        self.rows: list[list[str]] = []

    def add_row(self, *cells: object) -> None:
        if len(cells) != len(self.columns):
            raise ValueError(f"{len(cells)} cells for {len(self.columns)} columns")
        self.rows.append(["" if c is None else str(c) for c in cells])


def show(table: Table, stream: TextIO | None = None) -> None:
    """Print ``table``: drawn by rich on a terminal, as plain aligned text otherwise."""
    stream = stream or sys.stdout
    if is_terminal(stream):
        from rich.table import Table as RichTable

        t = RichTable(title=table.title)
        for i, c in enumerate(table.columns):
            # The first column names the row (a clip id, a target, a file): kept whole on one line.
            t.add_column(c, overflow="fold", no_wrap=i == 0)
        for row in table.rows:
            t.add_row(*row)
        console(stderr=stream is sys.stderr).print(t)
        return
    for line in plain_lines(table):
        print(line, file=stream)


def plain_lines(table: Table) -> Iterable[str]:
    """The table as plain lines: the title, the headings, then one line per row; columns
    two spaces apart, the last one not padded. Control characters (a newline in a file
    name, say) are escaped so that each row stays one line."""
    from rich.cells import cell_len

    rows = [table.columns, *([plain_text(c) for c in row] for row in table.rows)]
    widths = [max(cell_len(r[i]) for r in rows) for i in range(len(table.columns))]
    if table.title:
        yield plain_text(table.title)
    for r in rows:
        cells = [c + " " * (w - cell_len(c)) for c, w in zip(r[:-1], widths, strict=False)]
        yield "  ".join([*cells, r[-1]]).rstrip()


def plain_text(text: str) -> str:
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in text)
