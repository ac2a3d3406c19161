"""Typed configuration: one frozen dataclass per concern, each field documented once.

A field is declared with :func:`option`, which records its help text, CLI name, allowed choices and range.
That one help text is what ``colman <cmd> --help`` shows, so the documentation lives in exactly one place.

Values are checked when a config is built (``__post_init__``): wrong types, values outside their range,
unknown choices and unknown keys in a config file raise :class:`~colman.errors.ConfigError` at once, with a
message that names the field and what would be accepted, never deep inside a training loop.

Config files are TOML (or JSON) with one table per concern, named by the class's ``section``::

    [sim]
    size = 84
    [task]
    scene_type = "dynamic"
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar, TypeVar

from colman.errors import ConfigError, did_you_mean

T = TypeVar("T", bound="ConfigBase")

_MISSING = dataclasses.MISSING
#: ``package.module:factory`` (a dotted attribute path after the colon is allowed too).
_FACTORY = __import__("re").compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")


def option(
    default: Any = _MISSING,
    help: str = "",
    *,
    choices: typing.Sequence[Any] | None = None,
    min: float | None = None,
    max: float | None = None,
    cli: str | None = None,
    cli_hidden: bool = False,
    short: str | None = None,
    panel: str | None = None,
    or_factory: bool = False,
) -> Any:
    """Declare a config field.

    default: the default value (lists and dicts are copied per instance).
    help: the one sentence that documents the field; it becomes the ``--help`` text.
    choices: allowed values. min / max: inclusive numeric bounds (for lists: bounds on each element).
    cli: the option name on the command line (default: the field name with dashes); ``cli=""`` keeps it off the CLI.
    short: an optional one-letter alias such as ``-o``.
    panel: the ``--help`` panel of the option (default: its config's).
    or_factory: besides the choices, accept ``module:factory`` (a Python object to import: ``--agent``).
    """
    meta = {"help": help, "choices": tuple(choices) if choices else None, "min": min, "max": max, "cli": cli}
    meta["cli_hidden"] = cli_hidden
    meta["short"] = short
    meta["panel"] = panel
    meta["or_factory"] = or_factory
    if isinstance(default, list | dict | set):
        value = default
        return dataclasses.field(default_factory=lambda: type(value)(value), metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _strip_optional(tp: Any) -> tuple[Any, bool]:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


def field_default(f: dataclasses.Field[Any]) -> Any:
    """A config field's default value (every config field has a default or a default factory)."""
    if callable(f.default_factory):  # (dataclasses.MISSING is not callable)
        return f.default_factory()
    return f.default


def field_types(cls: type) -> dict[str, Any]:
    """Resolved annotations of a config class (handles ``from __future__ import annotations``)."""
    return typing.get_type_hints(cls)


def _coerce(name: str, tp: Any, value: Any, section: str) -> Any:
    """Check (and gently coerce) one value against its annotation; raise ConfigError naming the field."""
    where = f"{section}.{name}" if section else name
    base, optional = _strip_optional(tp)
    if value is None:
        if optional:
            return None
        raise ConfigError(f"config value {where} must not be empty; give a {getattr(base, '__name__', base)}")
    origin = typing.get_origin(base)
    if origin in (list, tuple):
        (elem,) = typing.get_args(base)[:1] or (Any,)
        if isinstance(value, str):
            value = [v for v in (s.strip() for s in value.split(",")) if v]
        if not isinstance(value, list | tuple):
            raise ConfigError(f"config value {where} must be a list, got {value!r}")
        out = [_coerce(name, elem, v, section) for v in value]
        return tuple(out) if origin is tuple else out
    if base is Any:
        return value
    if base is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"config value {where} must be true or false, got {value!r}")
    if base is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"config value {where} must be a whole number, got {value!r}")
        return value
    if base is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"config value {where} must be a number, got {value!r}")
        if value != value:  # NaN passes every min/max comparison, so it would slip through the bounds
            raise ConfigError(f"config value {where} is NaN (not a number); give a number")
        return float(value)
    if base is str:
        if not isinstance(value, str):
            raise ConfigError(f"config value {where} must be a string, got {value!r}")
        return value
    return value


class ConfigBase:
    """Mixin for config dataclasses: validation on construction, dict/TOML round trips, overrides."""

    section: ClassVar[str] = ""
    #: Set by ``@dataclass`` on every subclass; declared so that type checkers see a config as a dataclass.
    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]

    def __post_init__(self) -> None:
        hints = field_types(type(self))
        for f in dataclasses.fields(self):
            value = _coerce(f.name, hints[f.name], getattr(self, f.name), self.section)
            object.__setattr__(self, f.name, value)
            self._check_bounds(f, value)
        self.validate()

    def _check_bounds(self, f: dataclasses.Field, value: Any) -> None:
        where = f"{self.section}.{f.name}" if self.section else f.name
        flag = "--" + (f.metadata.get("cli") or f.name).replace("_", "-")
        values = value if isinstance(value, list | tuple) else [value]
        choices = f.metadata.get("choices")
        lo, hi = f.metadata.get("min"), f.metadata.get("max")
        for v in values:
            if v is None:
                continue
            if choices and v not in choices and not (f.metadata.get("or_factory") and _FACTORY.match(str(v))):
                if f.metadata.get("or_factory"):
                    choices = (*choices, "module:factory")
                allowed = ", ".join(map(str, choices))
                hint = did_you_mean(v, choices)
                raise ConfigError(f"{where} = {v!r} is not one of {allowed}{hint}; pass {flag} with one of those")
            if lo is not None and v < lo:
                raise ConfigError(f"{where} = {v!r} is below its minimum {lo}; pass {flag} >= {lo}")
            if hi is not None and v > hi:
                raise ConfigError(f"{where} = {v!r} is above its maximum {hi}; pass {flag} <= {hi}")

    def validate(self) -> None:
        """Cross-field checks; override in subclasses and raise ConfigError."""

    def derived_fields(self) -> frozenset[str]:
        """Fields left at an "auto" default that :meth:`validate` replaced by what it means for this config (the
        other fields decide it): their values are not the user's, though they differ from the class default."""
        return getattr(self, "_derived", frozenset())

    def _derive(self, **values: Any) -> None:
        """Set fields from their "auto" defaults (in :meth:`validate`), remembering which (:meth:`derived_fields`)."""
        for name, value in values.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "_derived", self.derived_fields() | set(values))

    # ---- construction -------------------------------------------------------------------------
    @classmethod
    def from_dict(cls: type[T], data: Mapping[str, Any] | None = None, **overrides: Any) -> T:
        """Build from a mapping (e.g. one TOML table) plus overrides; unknown keys are an error."""
        merged = dict(data or {})
        merged.update({k: v for k, v in overrides.items()})
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(merged) - names)
        if unknown:
            where = f"[{cls.section}]" if cls.section else cls.__name__
            hints = "".join(did_you_mean(u, names) for u in unknown)
            raise ConfigError(
                f"unknown config key {where} {', '.join(unknown)}{hints}; known keys: {', '.join(sorted(names))}"
            )
        return cls(**merged)

    @classmethod
    def upgrade_recorded(cls, data: Mapping[str, Any]) -> dict[str, Any]:
        """A section as an older colman recorded it in a run or checkpoint (a whole ``to_dict()``), with the fields
        added since set to what that run used where that is not the default. Not for config files a user writes,
        where a missing key means the default. Subclasses override it; this one changes nothing."""
        return dict(data)

    @classmethod
    def from_recorded(cls: type[T], data: Mapping[str, Any] | None = None, **overrides: Any) -> T:
        """Build from a section a run or checkpoint recorded (see :meth:`upgrade_recorded`)."""
        return cls.from_dict(cls.upgrade_recorded(data or {}), **overrides)

    def to_dict(self) -> dict[str, Any]:
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    def replace(self: T, **changes: Any) -> T:
        return self.from_dict(self.to_dict(), **changes)


def load_config_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """Read a TOML or JSON config file into {section: {key: value}}; errors name the file and the fix."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"config file {p} is a folder, not a file; give --config a .toml or .json file")
    if not p.is_file():
        raise ConfigError(f"config file {p} does not exist; check the path given to --config")
    kind = "JSON" if p.suffix == ".json" else "TOML"
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ConfigError(f"config file {p} is not UTF-8 text; give --config a {kind} file") from None
    except OSError as e:
        raise ConfigError(
            f"config file {p} cannot be read ({e.strerror or e}); check the path given to --config"
        ) from None
    try:
        data = json.loads(text) if kind == "JSON" else tomllib.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
        raise ConfigError(f"config file {p} is not valid {kind}: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f'config file {p} must hold tables such as {{"sim": {{...}}}}, not a {type(data).__name__}')
    tables = run_config_tables(data) if kind == "JSON" else None
    if tables is not None:  # a run's own config.json (colman <cmd> --config runs/R/config.json reruns R)
        data = tables
    flat = any(not isinstance(v, dict) for v in data.values())
    if flat and not set(data) & _colman_names():  # another tool's file: say so, not which key is no table
        looks = " (it looks like an open_clip model config)" if {"embed_dim", "vision_cfg"} <= set(data) else ""
        raise ConfigError(
            f"config file {p} is not a colman config{looks}: none of its top-level keys "
            f"({', '.join(list(data)[:4])}{', ...' if len(data) > 4 else ''}) is a colman section or option; give "
            "--config a file with tables such as [task] or [model], like the one 'colman <command> --print-config' "
            "writes"
        )
    for key, value in data.items():
        if not isinstance(value, dict):
            raise ConfigError(f"config file {p}: top-level key {key!r} must be a table such as [{key}]")
    return data


def _colman_names() -> set[str]:
    """The section and field names of every config class (``colman.config`` imports them all)."""
    out, todo = set(), list(ConfigBase.__subclasses__())
    while todo:
        cls = todo.pop()
        out |= {str(getattr(cls, "section", "")), *(f.name for f in dataclasses.fields(cls))}
        todo += cls.__subclasses__()
    return out - {""}


def build_configs(
    classes: typing.Sequence[type[ConfigBase]],
    file_data: Mapping[str, Mapping[str, Any]] | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    *,
    source: str = "config file",
) -> dict[str, ConfigBase]:
    """Build one config per class: defaults <- file tables <- overrides (CLI). Returns {section: config}."""
    file_data = dict(file_data or {})
    overrides = overrides or {}
    sections = {c.section for c in classes}
    extra = sorted(set(file_data) - sections)
    if extra:
        hints = "".join(did_you_mean(e, sections) for e in extra)
        raise ConfigError(
            f"{source} has table(s) {', '.join('[' + e + ']' for e in extra)}{hints} that this command does not use; "
            f"it reads {', '.join('[' + s + ']' for s in sorted(sections))}"
        )
    return {c.section: c.from_dict(file_data.get(c.section), **(overrides.get(c.section) or {})) for c in classes}


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v > 0 else "-inf") if v in (float("inf"), float("-inf")) else repr(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # a JSON string is a TOML basic string
    return str(v)


def dump_toml(configs: Mapping[str, ConfigBase], header: str = "") -> str:
    """Write configs as TOML tables that ``--config`` reads back to the same configs (``--print-config``).

    Unset optional values (None) have no TOML form: they are written as comments, and leaving them out gives None.
    """
    lines: list[str] = [f"# {line}" for line in header.splitlines()]
    for section, cfg in configs.items():
        if lines:
            lines.append("")
        lines.append(f"[{section}]")
        for k, v in cfg.to_dict().items():
            lines.append(f"# {k} = (not set)" if v is None else f"{k} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"


def run_config_tables(data: Mapping[str, Any]) -> dict[str, Any] | None:
    """The config tables of a run's ``config.json`` (None if ``data`` is not one), for a new run with its settings.

    The run's name is left out: a new run gets a new name (reusing the old one is refused) unless --name is given.
    """
    if not (isinstance(data.get("configs"), dict) and isinstance(data.get("kind"), str)):
        return None
    tables = {s: dict(v) if isinstance(v, dict) else v for s, v in data["configs"].items()}
    if isinstance(tables.get("run"), dict):
        tables["run"].pop("name", None)
    return tables
