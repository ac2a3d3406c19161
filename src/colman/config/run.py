"""Run directories and emissions tracking, shared by every long job."""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from colman.config.core import ConfigBase, field_types, option
from colman.errors import ConfigError
from colman.paths import folder_target


@dataclass(frozen=True)
class RunConfig(ConfigBase):
    section = "run"

    name: str | None = option(
        None, "Run name; the run lives in RUNS_DIR/NAME (default: generated from the experiment and the time)."
    )
    runs_dir: str = option("runs", "Folder that holds the run directories.")
    seed: int = option(1, "Master random seed of the run.", min=0)
    tracker: str = option(
        "none",
        "Also log the run to wandb (offline unless WANDB_MODE says otherwise; the colman[wandb] extra).",
        choices=("none", "wandb"),
    )

    def validate(self) -> None:
        # Checked here, when the command line is parsed, because creating the run directory under a file fails
        # only later, with an OSError that is not a user error (an "internal error" line instead of exit 2).
        folder_target(Path(self.runs_dir).expanduser(), "run.runs_dir (--runs-dir)")
        if self.tracker == "wandb" and importlib.util.find_spec("wandb") is None:  # before a run directory exists
            raise ConfigError("--tracker wandb needs the wandb package: pip install -c constraints.txt 'colman[wandb]'")


@dataclass(frozen=True)
class EmissionsConfig(ConfigBase):
    """How a job's energy and CO2eq are measured (CodeCarbon's offline tracker; see docs/emissions.md).

    Every field can also come from an environment variable (``COLMAN_EMISSIONS``, ``COLMAN_COUNTRY_ISO_CODE``,
    ``COLMAN_PUE``, ``COLMAN_MEASURE_SECS``, ``COLMAN_TRACKING_MODE``), so that a cluster's job script can set
    the site's grid and PUE once. Precedence: command line > ``--config`` file > environment > default. The
    environment is read when the config is built from a mapping (:meth:`from_dict`, which the CLI uses), so the
    ``config.json`` of a run records the values that were actually used.
    """

    section = "emissions"

    emissions: bool = option(
        True, "Measure energy and CO2eq with CodeCarbon's offline tracker (--no-emissions: off; env COLMAN_EMISSIONS)."
    )
    country_iso_code: str = option(
        "DEU", "ISO 3166 alpha-3 country code whose energy mix converts kWh to CO2eq (env COLMAN_COUNTRY_ISO_CODE)."
    )
    pue: float = option(
        1.0, "Power usage effectiveness of the data centre (1.0 = no overhead; env COLMAN_PUE).", min=1.0, max=5.0
    )
    measure_secs: float = option(
        15.0,
        "Seconds between CodeCarbon power measurements; emissions.csv is rewritten at "
        "each one (env COLMAN_MEASURE_SECS).",
        min=0.1,
        max=3600.0,
    )
    tracking_mode: str = option(
        "machine",
        "machine: the whole machine's CPU/RAM/GPU power (one job per node, as on a "
        "cluster); process: this job's share (and its children's) of CPU and RAM (env "
        "COLMAN_TRACKING_MODE).",
        choices=("machine", "process"),
    )

    def validate(self) -> None:
        code = self.country_iso_code.strip().upper()
        object.__setattr__(self, "country_iso_code", code)
        known = _known_countries()
        if known and code not in known:
            raise ConfigError(
                f"emissions.country_iso_code = {code!r} is not a country CodeCarbon has an energy mix for; pass "
                "--country-iso-code with an ISO 3166 alpha-3 code such as DEU, FRA, USA"
            )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None = None, **overrides: Any) -> EmissionsConfig:
        """Defaults <- environment (``COLMAN_<FIELD>``) <- ``data`` (a config file table) <- ``overrides`` (CLI)."""
        env = _from_environment()
        try:
            return super().from_dict({**env, **dict(data or {})}, **overrides)
        except ConfigError as e:
            # A value from the environment was set in a job script or a shell profile: say so, or the user looks
            # for it on the command line ("pass --pue ...") in vain.
            used = [k for k in env if k not in (data or {}) and k not in overrides]
            culprit = [k for k in used if f"emissions.{k} " in str(e) or f"{_env_name(k)}=" in str(e)]
            if culprit and _env_name(culprit[0]) not in str(e):
                raise ConfigError(f"{e} (the value comes from environment variable {_env_name(culprit[0])})") from None
            raise


def _env_name(field_name: str) -> str:
    return "COLMAN_" + field_name.upper()


def _from_environment() -> dict[str, Any]:
    """The EmissionsConfig values set in the environment, parsed; a bad value names its variable."""
    out: dict[str, Any] = {}
    hints = field_types(EmissionsConfig)
    for f in dataclasses.fields(EmissionsConfig):
        name = _env_name(f.name)
        raw = os.environ.get(name, "").strip()
        if not raw:
            continue
        tp = hints[f.name]
        if tp is bool:
            low = raw.lower()
            if low not in _TRUE | _FALSE:
                raise ConfigError(f"environment variable {name}={raw!r} must be 1/0, true/false, yes/no or on/off")
            out[f.name] = low in _TRUE
        elif tp is float:
            try:
                out[f.name] = float(raw)
            except ValueError:
                raise ConfigError(f"environment variable {name}={raw!r} must be a number; fix or unset it") from None
        else:
            out[f.name] = raw
    return out


_TRUE = frozenset({"1", "true", "yes", "on"})
_FALSE = frozenset({"0", "false", "no", "off"})


@functools.cache
def _known_countries() -> frozenset[str]:
    """ISO alpha-3 codes in CodeCarbon's energy-mix table, read without importing CodeCarbon (which is slow).

    Empty when the table cannot be found (another CodeCarbon layout): then any code is accepted and CodeCarbon
    itself reports an unknown one.
    """
    spec = importlib.util.find_spec("codecarbon")
    for root in (spec.submodule_search_locations or []) if spec else []:
        table = Path(root) / "data" / "private_infra" / "global_energy_mix.json"
        try:
            return frozenset(json.loads(table.read_text(encoding="utf-8")))
        except (OSError, ValueError):
            continue
    return frozenset()
