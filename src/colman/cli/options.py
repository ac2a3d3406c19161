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

from colman.config.core import ConfigBase, _strip_optional, build_configs, dump_toml, field_types, load_config_file
from colman.errors import ConfigError

Configs = dict[str, ConfigBase]
Given = dict[str, set[str]]  # {section: field names} set on the command line or in the --config file


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _option_for(f: dataclasses.Field, tp: Any, panel: str | None = None) -> tuple[str, Any, Any]:
    """(parameter name, annotation, typer.Option) for one config field."""
    meta = f.metadata
    cli_name = meta.get("cli") or f.name
    base, _ = _strip_optional(tp)
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
    help_text = meta.get("help", "")
    if meta.get("choices"):
        help_text += f" [{'|'.join(map(str, meta['choices']))}]"
    decls: list[str]
    if base is bool:
        decls = [f"{_flag(cli_name)}/--no-{cli_name.replace('_', '-')}"]
        annotation: Any = bool | None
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
    shown = (
        "none"
        if default is None
        else (
            ", ".join(map(str, default))
            if isinstance(default, list | tuple)
            else str(default).lower()
            if isinstance(default, bool)
            else str(default)
        )
    )
    opt = typer.Option(
        None, *decls, help=help_text, show_default=shown, hidden=meta.get("cli_hidden", False), rich_help_panel=panel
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
) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Register ``fn(configs, **extra)`` as command ``name`` with one option per config field.

    ``extra`` are additional typer parameters (arguments or options that are not config fields, such as
    ``--resume``); they are passed to ``fn`` by name. ``hidden_fields`` are config field names to leave off
    this command's CLI (they stay settable through ``--config``). If ``fn`` takes a ``given`` parameter it
    receives {section: field names} that the command line or the ``--config`` file set, whatever their value
    (a resume must honour ``--episodes 100000`` although that is the default).
    """

    def decorate(fn: Callable[..., Any]) -> Callable[..., Any]:
        params: list[inspect.Parameter] = []
        where: dict[str, tuple[str, str]] = {}
        for cls in sections:
            hints = field_types(cls)
            for f in dataclasses.fields(cls):  # type: ignore[arg-type]
                if f.metadata.get("cli") == "" or f.name in hidden_fields:
                    continue
                pname, ann, opt = _option_for(f, hints[f.name], getattr(cls, "panel", None) or cls.section)
                if pname in where:
                    raise RuntimeError(f"option --{pname} of '{name}' is defined by two configs")  # programming error
                where[pname] = (cls.section, f.name)
                params.append(inspect.Parameter(pname, inspect.Parameter.KEYWORD_ONLY, default=opt, annotation=ann))
        params.append(
            inspect.Parameter(
                "config_file",
                inspect.Parameter.KEYWORD_ONLY,
                default=typer.Option(
                    None, "--config", help="TOML or JSON config file; command-line options override it."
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
                ),
                annotation=bool,
            )
        )
        extra_names = [p.name for p in extra]
        wants_given = "given" in inspect.signature(fn).parameters
        params = (
            [p for p in extra if p.kind != inspect.Parameter.KEYWORD_ONLY]
            + params
            + [p for p in extra if p.kind == inspect.Parameter.KEYWORD_ONLY]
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
        app.command(name, help=help)(command)
        return fn

    return decorate


def require(condition: bool, message: str) -> None:
    """Raise a ConfigError (one line, exit 2) when ``condition`` is false."""
    if not condition:
        raise ConfigError(message)
