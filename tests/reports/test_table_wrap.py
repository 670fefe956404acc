"""A table cell's text stays inside its column on the page: long configs wrap, nothing is cut off."""

from __future__ import annotations

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.table import Table

from reports.pages import AGENT_COLUMNS, AGENT_WIDTHS, TABLE_ROWS, table_pages

LONG = "ccil K=inf q=0.85 sel=quantile gen=backtrack expert_epochs=70.0 train_steps=24000 soft_lipschitz=2"


def _cells_overflowing(fig) -> list[str]:
    """The texts of table cells whose drawn text runs past their cell's right edge."""
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)
    table = next(a for ax in fig.axes for a in ax.get_children() if isinstance(a, Table))
    out = []
    for cell in table.get_celld().values():
        text = cell.get_text()
        if text.get_text() and text.get_window_extent(renderer).x1 > cell.get_window_extent(renderer).x1 + 0.5:
            out.append(text.get_text())
    return out


def test_a_long_config_wraps_inside_its_column_and_keeps_every_setting() -> None:
    row = [LONG, "100", "0", "24/48", "50%", "36%-64%", "0.5 ns", "0.6 ns", "1 ns", "+25 pts", "0.0192 flat"]
    pages = table_pages("Results", AGENT_COLUMNS, [row] * 3, ["a note"], AGENT_WIDTHS)
    assert len(pages) == 1 and _cells_overflowing(pages[0]) == []
    table = next(a for ax in pages[0].axes for a in ax.get_children() if isinstance(a, Table))
    shown = table.get_celld()[(1, 0)].get_text().get_text()
    assert "\n" in shown and shown.replace("\n", " ") == LONG  # wrapped at spaces, nothing lost


def test_wrapped_rows_take_their_lines_from_the_page() -> None:
    """A page holds TABLE_ROWS lines: rows of two lines each make twice as many pages."""
    row = [LONG[:60], *["x"] * (len(AGENT_COLUMNS) - 1)]
    assert len(table_pages("Results", AGENT_COLUMNS, [row] * TABLE_ROWS, [], AGENT_WIDTHS)) >= 2


def test_long_notes_push_rows_to_the_next_page_instead_of_under_the_table() -> None:
    """The claims page's notes run to a dozen lines: a full page of rows would reach into them (page 2 of the
    paper record's report did), so such a table takes fewer rows a page."""
    from reports.pages import _notes_overlap, _table_page, _wrap_cells

    rows = [[LONG, *["x"] * (len(AGENT_COLUMNS) - 1)] for _ in range(TABLE_ROWS // 2)]
    notes = ["a long note that wraps over several lines of the page " * 12] * 6
    wrapped = [_wrap_cells(row, AGENT_WIDTHS) for row in rows]
    full_page = _table_page("t", _wrap_cells(AGENT_COLUMNS, AGENT_WIDTHS), wrapped, notes, AGENT_WIDTHS)
    assert _notes_overlap(full_page)  # all TABLE_ROWS lines on one page reach into the notes
    pages = table_pages("t", AGENT_COLUMNS, rows, notes, AGENT_WIDTHS)
    assert not any(_notes_overlap(p) for p in pages) and len(pages) > 1
