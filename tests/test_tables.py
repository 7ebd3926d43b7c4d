"""The one table formatter: it writes every committed report table back to the byte, and
refuses a row that does not fit its header."""

from __future__ import annotations

from pathlib import Path

import pytest

from wipcart.core.tables import TEXT_GAP, markdown_table, text_table

DOCS = Path(__file__).parents[1] / "docs"
# The files the reports write, wherever docs/ keeps them (the others are written by hand).
WRITTEN = sorted(
    path
    for name in ("leaderboard", "summary", "robustness", "reproduction", "convergence")
    for path in DOCS.glob(f"**/{name}.md")
)


def _tables(text: str) -> list[list[str]]:
    """The Markdown tables of ``text``: runs of lines that start with ``|``."""
    tables, run = [], []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            run.append(line)
        elif run:
            tables.append(run)
            run = []
    return tables


def _cells(line: str) -> list[str]:
    return line[2:-2].split(" | ")


@pytest.mark.parametrize("path", WRITTEN, ids=lambda p: str(p.relative_to(DOCS)))
def test_every_committed_report_table_is_its_cells_formatted_again(path):
    tables = _tables(path.read_text())
    assert tables, path
    for lines in tables:
        header, rule, *rows = lines
        assert rule == "|" + "---|" * len(_cells(header))
        again = markdown_table(_cells(header), [_cells(r) for r in rows])
        assert again == "\n".join(lines)


def test_a_row_with_another_number_of_cells_is_refused_and_says_which():
    with pytest.raises(ValueError, match="table row 1 has 3 cells for 2 columns"):
        markdown_table(["a", "b"], [[1, 2], [1, 2, 3]])
    with pytest.raises(ValueError, match="table row 1 has 1 cells for 2 columns"):
        text_table([["a", "b"], ["c"]])


def test_text_columns_start_where_the_widest_cell_before_them_ends():
    rows = [("lqr", "plain", "LQR"), ("lqr_dob_ff", "paper", "the paper's controller")]
    lines = text_table(rows)
    for i, width in ((1, len("lqr_dob_ff")), (2, len("lqr_dob_ff") + len(TEXT_GAP) + 5)):
        starts = {line.index(row[i]) for line, row in zip(lines, rows, strict=True)}
        assert starts == {width + len(TEXT_GAP)}
    assert all(line == line.rstrip() for line in lines) and text_table([]) == []
