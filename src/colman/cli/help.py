"""``--help`` of the config commands: panels in order (common options first), every option name whole.

typer's own layout squeezes four columns (option, its --no- form, value, help) into the terminal and cuts the
longest names (``--visibility-dis…``); a command with a hundred options ran to 350 lines at 80 columns. Here each
option is one entry ``--[no-]flag`` or ``--name VALUE`` (choices as ``a|b|c``), its help beside it when the entry
is short and below it when not, under a heading per panel; no name, value or default is ever cut.
"""

from __future__ import annotations

import typing
from pathlib import Path
from typing import Any

import typer.core

#: Entries up to this wide keep the help on their line; longer ones put it on the next line.
_ENTRY = 26


def _entry(param: Any) -> str:
    opts = list(param.opts)
    secondary = list(getattr(param, "secondary_opts", []) or [])
    longs = [o for o in opts if o.startswith("--")]
    shorts = [o for o in opts if not o.startswith("--")]
    name = longs[0] if longs else opts[0]
    if secondary == ["--no-" + name[2:]]:
        name = "--[no-]" + name[2:]
    elif secondary:
        name += "/" + "/".join(secondary)
    text = ", ".join([*shorts, name])
    if getattr(param, "is_flag", False) or param.metavar == "":
        return text
    return f"{text} {param.metavar or _type_name(param)}"


def _type_name(param: Any) -> str:
    """INT, FLOAT, PATH, TEXT for the annotation of a typer option (click's type, where there is one)."""
    tp = getattr(getattr(param, "type_descriptor", None), "annotation", None)
    if typing.get_origin(tp) in (list, tuple):
        tp = (typing.get_args(tp) or (str,))[0]
    names = {int: "INT", float: "FLOAT", str: "TEXT", Path: "PATH"}
    if tp in names:
        return names[tp]
    click_type = getattr(param, "type", None)
    return str(getattr(click_type, "name", "value")).upper()


def _help(param: Any) -> str:
    text = (getattr(param, "help", None) or "").strip()
    show = getattr(param, "show_default", False)
    if isinstance(show, str):  # options declared outside the configs (--car-kg-per-km)
        text += f" [default: {show}]"
    return text


def _grid() -> Any:
    from rich.table import Table  # start-up time: only a --help page draws with rich

    grid = Table.grid(padding=(0, 2))
    grid.add_column(no_wrap=True, width=_ENTRY + 1)
    grid.add_column(overflow="fold")
    return grid


def render(command: Any, ctx: Any) -> None:
    """Print the help of ``command`` (a click command whose options carry typer's ``rich_help_panel``)."""
    from rich.console import Console  # start-up time: only a --help page draws with rich
    from rich.markup import escape  # start-up time: only a --help page draws with rich
    from rich.text import Text  # start-up time: only a --help page draws with rich

    console = Console(highlight=False)
    pieces = " ".join(command.collect_usage_pieces(ctx))
    console.print(f"\n [bold]Usage:[/] {escape(ctx.command_path)} {escape(pieces)}\n")
    if command.help:
        from rich.padding import Padding  # start-up time: only a --help page draws with rich

        console.print(Padding(Text(command.help.strip().split("\n\n")[0]), (0, 1, 1, 1)))
    panels: dict[str, list[Any]] = {}
    for param in command.get_params(ctx):
        if getattr(param, "hidden", False):
            continue
        panel = getattr(param, "rich_help_panel", None) or (
            "Arguments" if param.param_type_name == "argument" else "Options"
        )
        panels.setdefault(panel, []).append(param)
    if "Options" in panels:  # --help itself: last
        panels["Options"] = panels.pop("Options")
    for title, params in panels.items():
        console.print(f"[bold]{escape(title)}[/]")
        grid = _grid()
        for p in params:
            entry = _entry(p) if p.param_type_name == "option" else (p.metavar or p.name.upper())
            if len(entry) <= _ENTRY:
                grid.add_row(Text(" " + entry, style="cyan"), Text(_help(p)))
                continue
            console.print(grid)  # a long entry on a line of its own, its help below it
            console.print(Text(" " + entry, style="cyan"))
            grid = _grid()
            grid.add_row("", Text(_help(p)))
        console.print(grid)
        console.print()


class ConfigCommand(typer.core.TyperCommand):
    """A typer command whose ``--help`` is :func:`render`."""

    def format_help(self, ctx: Any, formatter: Any) -> None:
        render(self, ctx)
