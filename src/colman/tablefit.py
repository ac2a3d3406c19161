"""Tables and progress bars that fit the terminal without cutting a number (and :func:`duration`: a wait in words).

rich shrinks a table wider than the console by cutting cells (``5.16e-…``, run names ending in ``…``). Here a
table is laid out to fit instead: first as it is; then with its cells folded (a two-line variant the caller gives,
such as the 95% CI under the mean); then split into several tables, one below the other, each repeating the key
columns (the row names), so every value is printed whole. Cells never overflow with an ellipsis: a cell that
cannot fit even alone wraps onto a second line.

A progress bar is one such table row too: :func:`fitting_progress` lays out a rich Progress whose counts, rates and
times are never cut; in a narrow terminal the bar and the words (:class:`Words` cut with an ellipsis) give way instead.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Column, Table
from rich.text import Text

Rows = list[list[str]]


def _table(title: str | None, headers: Sequence[str], justify: Sequence[str], rows: Rows, ends: Sequence[bool],
           cols: Sequence[int], styles: Sequence[str | None]) -> Any:  # fmt: skip
    t = Table(title=title, title_justify="left")
    for c in cols:
        t.add_column(headers[c], justify=justify[c], overflow="fold")  # type: ignore[arg-type]
    for r, end, style in zip(rows, ends, styles, strict=True):
        t.add_row(*(r[c] for c in cols), end_section=end, style=style)
    return t


def natural_width(renderable: Any) -> int:
    """The width ``renderable`` takes when nothing limits it."""
    console = Console(width=100_000, color_system=None, legacy_windows=False)
    return console.measure(renderable).maximum


def fit_tables(
    title: str | None,
    headers: Sequence[str],
    rows: Rows,
    width: int,
    *,
    justify: Sequence[str] | None = None,
    keys: int = 1,
    ends: Sequence[bool] | None = None,
    styles: Sequence[str | None] | None = None,
    fold: Callable[[Rows], Rows] | None = None,
    narrow: tuple[Sequence[str], Rows, int] | None = None,
) -> list[Any]:
    """rich renderables (the title line, then one or more tables) showing every cell of ``rows`` whole within
    ``width`` columns.

    keys: how many leading columns name a row (repeated on every part). ends: end a section after each row.
    fold: the same rows in a narrower form (multi-line cells), tried before splitting the columns.
    narrow: (headers, rows, keys) of a narrower layout still (key columns merged into one), folded and split too.
    """
    ends = list(ends or [False] * len(rows))
    styles = list(styles or [None] * len(rows))
    variants = [(list(headers), rows, keys)]
    if fold is not None:
        variants.append((list(headers), fold(rows), keys))
    if narrow is not None:
        variants.append((list(narrow[0]), fold(narrow[1]) if fold is not None else narrow[1], narrow[2]))
    for hs, rs, nk in variants:
        js = list(justify or ["left"] * keys + ["right"] * (len(headers) - keys))
        if len(hs) != len(headers):
            js = ["left"] * nk + js[keys:]
        t = _table(None, hs, js, rs, ends, list(range(len(hs))), styles)
        if natural_width(t) <= width:
            return [*_title(title), t]
    hs, rs, nk = variants[-1]
    key_cols, rest = list(range(nk)), list(range(nk, len(hs)))
    parts: list[list[int]] = []
    for c in rest:
        if parts and natural_width(_table(None, hs, js, rs, ends, key_cols + parts[-1] + [c], styles)) <= width:
            parts[-1].append(c)
        else:
            parts.append([c])
    return [
        *_title(title),
        *(_table(f"({k + 1}/{len(parts)})", hs, js, rs, ends, key_cols + p, styles) for k, p in enumerate(parts)),
    ]


def _title(title: str | None) -> list[Any]:
    """The title as its own line (a table's title would wrap at the table's width)."""
    return [Text(title, style="italic")] if title else []


def fold_ci(rows: Rows, keys: int = 1, sep: str = "±") -> Rows:
    """'0.312±0.051' -> '0.312\\n±0.051': the CI under its mean, halving the column's width."""
    under = "\n" + sep.lstrip()
    return [r[:keys] + [c.replace(sep, under, 1) if sep in c else c for c in r[keys:]] for r in rows]


def duration(seconds: float) -> str:
    """'45 s', '3 min 20 s', '2 h 05 min': a wait, as the commands announce it."""
    s = round(seconds)
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class Words(ProgressColumn):
    """A progress bar's text from a template (``{task.description}``, ``"{task.fields[sps]} agent-steps/s"``): kept
    whole, or with ``cut`` the part that gives way with an ellipsis when the terminal is narrow."""

    def __init__(self, template: str, *, cut: bool = False) -> None:
        super().__init__(table_column=Column(min_width=4) if cut else Column(no_wrap=True))
        self.template, self.cut = template, cut

    def render(self, task: Any) -> Text:
        return Text(self.template.format(task=task), no_wrap=True, overflow="ellipsis" if self.cut else "fold")


def fitting_progress(console: Console, label: str, *middle: str | Words, **kwargs: Any) -> Progress:
    """``label``, the bar, ``done/total``, then each of ``middle``, the elapsed time and the ETA.

    The count, the times and each ``middle`` template stay whole; the label, the bar and a ``Words(..., cut=True)``
    give way: at 80 columns the numbers stay readable.
    """
    whole = {"table_column": Column(no_wrap=True)}
    return Progress(
        Words(label, cut=True),
        BarColumn(bar_width=None, table_column=Column(ratio=1)),  # the room the numbers and words leave
        MofNCompleteColumn(**whole),
        *(m if isinstance(m, Words) else Words(m) for m in middle),
        TimeElapsedColumn(**whole),
        TimeRemainingColumn(**whole),
        console=console,
        expand=True,  # (the bar's ratio only counts in a table as wide as the terminal)
        **kwargs,
    )
