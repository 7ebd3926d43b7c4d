"""The one table formatter of every report: Markdown tables (the benchmark's summary, the
leaderboard, the robustness grid, the reproduction, the physics study) and the aligned
plain-text listings of the command line."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

TEXT_GAP = "  "  # between the columns of a plain-text listing


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    """A Markdown table: ``header``, a ``|---|`` rule and one line per row, no final newline.

    Cells are written with ``str`` as they are (no padding, no escaping: a cell holding
    ``|`` would split its row). ValueError if a row has another number of cells than the
    header.
    """
    body = _same_width(rows, len(header))
    lines = [_markdown_row(header), "|" + "---|" * len(header)]
    return "\n".join(lines + [_markdown_row(row) for row in body])


def text_table(rows: Iterable[Sequence[str]]) -> list[str]:
    """Plain-text lines of ``rows``: every column but the last padded to its widest cell and
    followed by :data:`TEXT_GAP` (the last is not padded, so no line ends in blanks).
    ValueError if the rows have different numbers of cells."""
    rows = [list(r) for r in rows]
    _same_width(rows, len(rows[0]) if rows else 0)
    widths = [max(len(c) for c in column) for column in zip(*rows, strict=True)]
    return [
        TEXT_GAP.join([*(c.ljust(w) for c, w in zip(r[:-1], widths, strict=False)), r[-1]])
        for r in rows
    ]


def _same_width(rows: Iterable[Sequence[object]], columns: int) -> list[Sequence[object]]:
    rows = list(rows)
    for i, row in enumerate(rows):
        if len(row) != columns:
            raise ValueError(
                f"table row {i} has {len(row)} cells for {columns} columns: give every row "
                "one cell per column"
            )
    return rows


def _markdown_row(cells: Sequence[object]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"
