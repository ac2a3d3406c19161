"""Turn config dataclasses into typer options.

Each command names the config classes it reads; every documented field becomes one ``--option`` whose help
text is the field's help text (documented once, in the config). CLI values override ``--config FILE`` values,
which override the defaults. Options default to "not given" so that a config file value is never clobbered
by a CLI default.
"""

from __future__ import annotations

import dataclasses
import inspect
import typing
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import typer

from colman.cli.help import ConfigCommand
from colman.config.core import (
    ConfigBase,
    _strip_optional,
    build_configs,
    dump_toml,
    field_default,
    field_types,
    load_config_file,
)
from colman.errors import ConfigError

Configs = dict[str, ConfigBase]
Given = dict[str, set[str]]  # {section: field names} set on the command line or in the --config file


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


#: Help panel titles of the config sections (a field's own ``panel`` metadata wins: the AI2-THOR options).
PANEL_TITLES = {
    "run": "Run",
    "sim": "Simulator",
    "task": "Task (FurnLift rules)",
    "model": "Model",
    "train": "A3C training",
    "dagger": "DAgger warm start",
    "eval": "Evaluation",
    "record": "Recordings",
    "emissions": "Emissions (CodeCarbon)",
    "collect": "Collection",
    "finetune": "CLIP fine-tuning",
    "hpc": "Cluster bundle",
}
COMMON_PANEL = "Common options"
#: Choices longer than this are listed in the help text instead of the value column (which would squeeze the help).
_METAVAR_MAX = 48


def _shown(default: Any) -> str | None:
    """A default as the user would type it (None: no default to show)."""
    if default is None:
        return None
    if isinstance(default, bool):
        return "true" if default else "false"
    if isinstance(default, list | tuple):
        return ",".join(map(str, default)) if default else None
    return str(default)


def _option_for(f: dataclasses.Field, tp: Any, panel: str | None = None) -> tuple[str, Any, Any]:
    """(parameter name, annotation, typer.Option) for one config field.

    The value column shows a field's choices (``sync|central|marginal``) and nothing for a flag; the default is
    shown as a value at the end of the help text (``[default: sync]``), while the option itself defaults to "not
    given" so that a --config file value is never clobbered.
    """
    meta = f.metadata
    cli_name = meta.get("cli") or f.name
    base, _ = _strip_optional(tp)
    default = field_default(f)
    help_text = meta.get("help", "")
    metavar: str | None = None
    choices = meta.get("choices")
    if choices:
        listed = "|".join(map(str, choices)) + ("|MODULE:FACTORY" if meta.get("or_factory") else "")
        if len(listed) <= _METAVAR_MAX and " " not in listed:
            metavar = listed
        else:
            help_text += f" Choices: {', '.join(repr(c) if ' ' in str(c) else str(c) for c in choices)}."
    decls: list[str]
    if base is bool:
        decls = [f"{_flag(cli_name)}/--no-{cli_name.replace('_', '-')}"]
        annotation: Any = bool | None
        metavar = ""
    elif typing.get_origin(base) in (list, tuple):
        decls = [_flag(cli_name)]
        (elem,) = typing.get_args(base)[:1] or (str,)
        annotation = list[elem] | None  # type: ignore[valid-type]
        help_text += " (repeat the option for several values)"
    else:
        decls = [_flag(cli_name)]
        annotation = base | None
    if meta.get("short"):
        decls.append(meta["short"])
    shown = _shown(default)
    if shown is not None:
        help_text += f" [default: {shown}]"
    opt = typer.Option(
        None,
        *decls,
        help=help_text,  # shown as plain text by colman.cli.help (typer's rich markup would eat '[default: x]')
        show_default=False,
        metavar=metavar,
        hidden=meta.get("cli_hidden", False),
        rich_help_panel=meta.get("panel") or panel,
    )
    return cli_name, annotation, opt


def config_command(
    app: typer.Typer,
    name: str,
    sections: Sequence[type[ConfigBase]],
    *,
    help: str,
    extra: Sequence[inspect.Parameter] = (),
    hidden_fields: Sequence[str] = (),
    common: Sequence[str] = (),
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Register ``fn(configs, **extra)`` as command ``name`` with one option per config field.

    ``extra`` are additional typer parameters (arguments or options that are not config fields, such as
    ``--resume``); they are passed to ``fn`` by name. ``hidden_fields`` are config field names to leave off
    this command's CLI (they stay settable through ``--config``). ``common`` names the options (as typed, without
    dashes) shown first in ``--help``, in their own panel. If ``fn`` takes a ``given`` parameter it
    receives {section: field names} that the command line or the ``--config`` file set, whatever their value
    (a resume must honour ``--episodes 100000`` although that is the default).
    """

    def decorate(fn: Callable[..., Any]) -> Callable[..., Any]:
        params: list[inspect.Parameter] = []
        where: dict[str, tuple[str, str]] = {}
        for cls in sections:
            hints = field_types(cls)
            for f in dataclasses.fields(cls):
                if f.metadata.get("cli") == "" or f.name in hidden_fields:
                    continue
                panel = COMMON_PANEL if (f.metadata.get("cli") or f.name) in common else None
                pname, ann, opt = _option_for(
                    f, hints[f.name], panel or getattr(cls, "panel", None) or PANEL_TITLES.get(cls.section, cls.section)
                )
                if panel:
                    opt.rich_help_panel = COMMON_PANEL
                if pname in where:
                    raise RuntimeError(f"option --{pname} of '{name}' is defined by two configs")  # programming error
                where[pname] = (cls.section, f.name)
                params.append(inspect.Parameter(pname, inspect.Parameter.KEYWORD_ONLY, default=opt, annotation=ann))
        params.append(
            inspect.Parameter(
                "config_file",
                inspect.Parameter.KEYWORD_ONLY,
                default=typer.Option(
                    None,
                    "--config",
                    help="TOML or JSON config file (or a run's config.json, to rerun it); options override it.",
                    rich_help_panel=COMMON_PANEL,
                ),
                annotation=Path | None,
            )
        )
        params.append(
            inspect.Parameter(
                "print_config",
                inspect.Parameter.KEYWORD_ONLY,
                default=typer.Option(
                    False,
                    "--print-config",
                    help="Print the resolved configuration (defaults <- --config <- options) as TOML, a valid "
                    "--config file, and exit without running.",
                    metavar="",
                    rich_help_panel=COMMON_PANEL,
                ),
                annotation=bool,
            )
        )
        extra_names = [p.name for p in extra]
        wants_given = "given" in inspect.signature(fn).parameters
        for p in extra:  # the command's own options: with the common ones, and flags without a '<bool>' label
            info = p.default
            if getattr(info, "rich_help_panel", "") is None and p.kind == inspect.Parameter.KEYWORD_ONLY:
                info.rich_help_panel = COMMON_PANEL
            if p.annotation in (bool, "bool") and getattr(info, "metavar", "") is None:
                info.metavar = ""
        first = [p for p in params if getattr(p.default, "rich_help_panel", None) == COMMON_PANEL]
        order = {n: i for i, n in enumerate(common)}
        first.sort(key=lambda p: order.get(p.name, len(order)))
        params = (
            [p for p in extra if p.kind != inspect.Parameter.KEYWORD_ONLY]
            + first
            + [p for p in extra if p.kind == inspect.Parameter.KEYWORD_ONLY]
            + [p for p in params if p not in first]
        )
        params = [p.replace(kind=inspect.Parameter.KEYWORD_ONLY) for p in params]

        def command(**kwargs: Any) -> Any:
            config_file = kwargs.pop("config_file", None)
            print_config = kwargs.pop("print_config", False)
            extras = {k: kwargs.pop(k) for k in extra_names}
            overrides: dict[str, dict[str, Any]] = {}
            for pname, value in kwargs.items():
                if value is None:
                    continue
                section, field_name = where[pname]
                overrides.setdefault(section, {})[field_name] = list(value) if isinstance(value, tuple) else value
            file_data = load_config_file(config_file) if config_file else None
            configs = build_configs(sections, file_data, overrides, source=str(config_file or "config"))
            if print_config:
                typer.echo(dump_toml(configs, header=f"colman {name}: resolved configuration (use it with --config)"))
                return None
            if wants_given:
                given: dict[str, set[str]] = {s: set(f) for s, f in overrides.items()}
                for section, fields in (file_data or {}).items():
                    if isinstance(fields, dict):
                        given.setdefault(section, set()).update(fields)
                extras["given"] = given
            return fn(configs, **extras)

        command.__signature__ = inspect.Signature(params)  # type: ignore[attr-defined]
        command.__name__ = fn.__name__
        command.__doc__ = help
        app.command(name, help=help, cls=ConfigCommand)(command)
        return fn

    return decorate


def require(condition: bool, message: str) -> None:
    """Raise a ConfigError (one line, exit 2) when ``condition`` is false."""
    if not condition:
        raise ConfigError(message)
