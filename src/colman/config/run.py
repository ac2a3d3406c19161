"""Run directories and emissions tracking, shared by every long job."""

from __future__ import annotations

from dataclasses import dataclass

from colman.config.core import ConfigBase, option


@dataclass(frozen=True)
class RunConfig(ConfigBase):
    section = "run"

    name: str | None = option(
        None, "Run name; the run lives in RUNS_DIR/NAME (default: generated from the experiment and the time)."
    )
    runs_dir: str = option("runs", "Folder that holds the run directories.")
    seed: int = option(1, "Master random seed of the run.", min=0)


@dataclass(frozen=True)
class EmissionsConfig(ConfigBase):
    section = "emissions"

    emissions: bool = option(True, "Measure energy and CO2eq with CodeCarbon's offline tracker (--no-emissions: off).")
    country_iso_code: str = option(
        "DEU", "ISO 3166 alpha-3 country code whose energy mix converts kWh to CO2eq (env COLMAN_COUNTRY_ISO_CODE)."
    )
    pue: float = option(
        1.0, "Power usage effectiveness of the data centre (1.0 = no overhead; env COLMAN_PUE).", min=1.0, max=5.0
    )
    measure_secs: float = option(
        15.0, "Seconds between CodeCarbon power measurements (env COLMAN_MEASURE_SECS).", min=0.5, max=3600.0
    )
