"""Tables and text for every command: rich on a terminal, plain and full width elsewhere.

Off a terminal (a pipe, a log, CI) rich would wrap at 80 columns and cut long ids with an
ellipsis. There a table is plain text instead: one line per row, columns aligned with spaces,
no box drawing, no colour, nothing cut. On a terminal rich draws it in the terminal's width,
with the column widths chosen here (``fit``): an id column (a clip id, a run id, a list of
them) is as wide as its longest id, so each id stays whole on one line; no column is narrower
than the longest word of its heading; other text folds (never elides) in what is left; and
when even that does not fit, the columns the command names as least important are left out,
and a line says which. Rich honours NO_COLOR (https://no-color.org) by itself.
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


# Text columns fold in what is left, but not below this (or their longest heading word):
# a number or a status stays whole, a long name or tag list folds.
_MIN_TEXT = 12


class Table:
    """Rows of text cells under column headings, printed by ``show``.

    ``ids``: the columns that hold ids (one, or several apart by spaces), each id printed whole
    on one line at any width. ``drop``: the columns that may be left out on a narrow terminal,
    the first to go first (any other column goes, last first, only if the table would not fit
    without it; never an id)."""

    def __init__(self, *columns: str, title: str | None = None, ids: Iterable[str] = (), drop: Iterable[str] = ()):
        self.columns = [str(c) for c in columns]
        self.title = title
        self.ids = [c for c in self.columns if c in set(ids)]
        self.drop = [c for c in drop if c in self.columns and c not in self.ids]
        self.rows: list[list[str]] = []

    def add_row(self, *cells: object) -> None:
        if len(cells) != len(self.columns):
            raise ValueError(f"{len(cells)} cells for {len(self.columns)} columns")
        self.rows.append(["" if c is None else str(c) for c in cells])


def chrome(n_columns: int) -> int:
    """Characters rich's table adds around ``n_columns`` cells of a row: a space either side
    of each cell and a rule between and outside them."""
    return 3 * n_columns + 1


def fit(table: Table, width: int) -> tuple[list[int], list[int]]:
    """The columns shown in ``width`` characters (their indices) and each one's width.

    Each column needs: an id column its longest id (word of a cell); any other the longest
    word of its heading, and its longest cell up to ``_MIN_TEXT``. Columns are left out (``table.drop``
    first, then the others from the right, never an id) until what the rest need fits; what
    is left over widens the columns that fold, a character at a time in turn, up to their
    longest cell."""
    from rich.cells import cell_len

    n = len(table.columns)
    cells = [[plain_text(r[i]) for r in table.rows] for i in range(n)]
    natural = [max([cell_len(table.columns[i]), *(cell_len(c) for c in cells[i])]) for i in range(n)]
    need = []
    for i, head in enumerate(table.columns):
        word = max((cell_len(w) for w in head.split()), default=1)
        if head in table.ids:  # rich wraps at spaces: a line for each id that does not fit beside another
            need.append(max([word, *(cell_len(w) for c in cells[i] for w in c.split())]))
        else:
            need.append(max(word, min(natural[i], _MIN_TEXT)))
    shown = list(range(n))
    order = [table.columns.index(c) for c in table.drop]
    order += [i for i in reversed(range(n)) if i not in order and table.columns[i] not in table.ids]
    for i in order:
        if sum(need[k] for k in shown) + chrome(len(shown)) <= width or len(shown) == 1:
            break
        shown.remove(i)
    widths = {k: need[k] for k in shown}
    spare = width - chrome(len(shown)) - sum(widths.values())
    while spare > 0:
        short = [k for k in shown if widths[k] < natural[k]]
        if not short:
            break
        for k in short[:spare]:
            widths[k] += 1
        spare -= min(spare, len(short))
    return shown, [widths[k] for k in shown]


def show(table: Table, stream: TextIO | None = None) -> None:
    """Print ``table``: drawn by rich on a terminal, as plain aligned text otherwise."""
    stream = stream or sys.stdout
    if not is_terminal(stream):
        for line in plain_lines(table):
            print(line, file=stream)
        return
    from rich.table import Table as RichTable

    con = console(stderr=stream is sys.stderr)
    shown, widths = fit(table, con.width)
    t = RichTable(title=table.title)
    for k, w in zip(shown, widths, strict=True):
        name = table.columns[k]
        t.add_column(name, width=w, overflow="fold")  # an id column is as wide as its longest id
    for row in table.rows:
        t.add_row(*(row[k] for k in shown))
    con.print(t)
    left_out = [c for k, c in enumerate(table.columns) if k not in shown]
    if left_out:
        con.print(f"(not shown at {con.width} columns: {', '.join(left_out)})")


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
