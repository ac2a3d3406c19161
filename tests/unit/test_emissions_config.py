"""EmissionsConfig (file, option, environment) and the tracker colman builds from it (offline, atomic CSV)."""

from __future__ import annotations

import csv
import dataclasses

import pytest

from colman.config import EmissionsConfig, build_configs
from colman.errors import ConfigError
from colman.tracking.emissions import EMISSIONS_CSV, AtomicCsvOutput, make_tracker, track_emissions

ENV = ("COLMAN_EMISSIONS", "COLMAN_COUNTRY_ISO_CODE", "COLMAN_PUE", "COLMAN_MEASURE_SECS", "COLMAN_TRACKING_MODE")


@pytest.fixture(autouse=True)
def clean_env(monkeypatch):
    for name in ENV:
        monkeypatch.delenv(name, raising=False)


def test_environment_sits_between_defaults_and_file_and_cli(monkeypatch):
    monkeypatch.setenv("COLMAN_COUNTRY_ISO_CODE", "fra")
    monkeypatch.setenv("COLMAN_PUE", "1.4")
    monkeypatch.setenv("COLMAN_MEASURE_SECS", "30")
    monkeypatch.setenv("COLMAN_EMISSIONS", "off")
    monkeypatch.setenv("COLMAN_TRACKING_MODE", "process")
    env_only = build_configs([EmissionsConfig])["emissions"]
    assert (env_only.country_iso_code, env_only.pue, env_only.measure_secs) == ("FRA", 1.4, 30.0)
    assert env_only.emissions is False and env_only.tracking_mode == "process"
    cfg = build_configs([EmissionsConfig], {"emissions": {"pue": 1.2}}, {"emissions": {"country_iso_code": "USA"}})
    assert cfg["emissions"].country_iso_code == "USA"  # CLI beats environment
    assert cfg["emissions"].pue == 1.2  # file beats environment
    assert cfg["emissions"].measure_secs == 30.0  # environment beats default
    # replace() (a config that already exists) is not re-read from the environment
    assert EmissionsConfig().replace(pue=1.1).country_iso_code == "DEU"


@pytest.mark.parametrize(
    "name, value, fragment",
    [
        ("COLMAN_PUE", "high", "COLMAN_PUE='high' must be a number"),
        ("COLMAN_EMISSIONS", "maybe", "COLMAN_EMISSIONS='maybe' must be 1/0"),
        ("COLMAN_PUE", "9", "emissions.pue = 9.0 is above its maximum"),
        ("COLMAN_COUNTRY_ISO_CODE", "XXX", "'XXX' is not a country CodeCarbon has an energy mix for"),
        ("COLMAN_TRACKING_MODE", "gpu", "is not one of machine, process"),
        ("COLMAN_MEASURE_SECS", "nan", "is NaN"),
    ],
)
def test_bad_environment_values_are_config_errors(monkeypatch, name, value, fragment):
    monkeypatch.setenv(name, value)
    with pytest.raises(ConfigError) as e:
        build_configs([EmissionsConfig])
    assert fragment in str(e.value)
    assert name in str(e.value)  # the user set it in a job script, not on the command line: say where it came from
    assert "\n" not in str(e.value)


def test_country_code_is_checked_and_normalised():
    assert EmissionsConfig(country_iso_code=" che ").country_iso_code == "CHE"
    with pytest.raises(ConfigError, match="--country-iso-code"):
        EmissionsConfig(country_iso_code="Germany")


def test_the_tracker_is_offline_whatever_codecarbon_config_says(monkeypatch, tmp_path):
    # settings CodeCarbon reads from CODECARBON_* variables (and ~/.codecarbon.config) that would reach a server
    monkeypatch.setenv("CODECARBON_OUTPUT_METHODS", "api")
    monkeypatch.setenv("CODECARBON_SAVE_TO_API", "true")
    monkeypatch.setenv("CODECARBON_EMISSIONS_ENDPOINT", "http://192.0.2.1/emissions")
    monkeypatch.setenv("CODECARBON_ELECTRICITYMAPS_API_TOKEN", "token")
    monkeypatch.setenv("CODECARBON_CO2_SIGNAL_API_TOKEN", "old-token")
    tracker = make_tracker(tmp_path, EmissionsConfig(pue=1.5, tracking_mode="process", country_iso_code="FRA"))
    from codecarbon import OfflineEmissionsTracker

    assert type(tracker) is OfflineEmissionsTracker
    assert [type(h) for h in tracker._output_handlers] == [AtomicCsvOutput]
    assert not tracker._electricitymaps_api_token and tracker._emissions_endpoint is None
    assert tracker._pue == 1.5 and tracker._conf["tracking_mode"] == "process"


def test_tracking_off_writes_nothing(tmp_path):
    with track_emissions(tmp_path, EmissionsConfig(emissions=False)) as tracker:
        assert tracker is None
    assert list(tmp_path.iterdir()) == []


def _data(run_id: str, duration: float, energy: float):
    from codecarbon.output_methods.emissions_data import EmissionsData

    values = {f.name: (0.0 if f.type in (float, "float") else "") for f in dataclasses.fields(EmissionsData)}
    values.update(run_id=run_id, duration=duration, energy_consumed=energy, emissions=energy * 0.38)
    return EmissionsData(**values)


def _read(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_csv_output_keeps_one_row_per_session(tmp_path):
    path = tmp_path / EMISSIONS_CSV
    first = AtomicCsvOutput(path)
    first.live_out(_data("a", 1.0, 0.1), None)
    first.live_out(_data("a", 2.0, 0.2), None)  # the same session: its row is replaced
    first.out(_data("a", 3.0, 0.3), None)
    assert [(r["run_id"], r["duration"]) for r in _read(path)] == [("a", "3.0")]
    resumed = AtomicCsvOutput(path)  # a resumed run: a second session beside the first
    resumed.live_out(_data("b", 0.5, 0.05), None)
    rows = _read(path)
    assert [(r["run_id"], r["energy_consumed"]) for r in rows] == [("a", "0.3"), ("b", "0.05")]
    assert list(rows[0])[:5] == ["timestamp", "project_name", "run_id", "experiment_id", "duration"]  # CodeCarbon's
    assert not [p for p in tmp_path.iterdir() if p.name != EMISSIONS_CSV]  # no temporary files left behind


def test_csv_output_sets_a_damaged_file_aside(tmp_path):
    path = tmp_path / EMISSIONS_CSV
    path.write_text("this is not\x00 a csv\n")
    AtomicCsvOutput(path).out(_data("a", 1.0, 0.1), None)
    assert [r["run_id"] for r in _read(path)] == ["a"]
    (aside,) = [p for p in tmp_path.iterdir() if p.name.startswith(f"{EMISSIONS_CSV}.damaged-")]
    assert aside.read_text() == "this is not\x00 a csv\n"


def test_a_forked_worker_never_writes_the_jobs_csv(tmp_path):
    import os

    path = tmp_path / EMISSIONS_CSV
    output = AtomicCsvOutput(path)
    output.out(_data("job", 1.0, 0.1), None)
    pid = os.fork()
    if pid == 0:  # a worker forked during the job, with its inherited copy of the tracker's output
        output.out(_data("job", 99.0, 9.9), None)
        os._exit(0)
    os.waitpid(pid, 0)
    assert [(r["run_id"], r["duration"]) for r in _read(path)] == [("job", "1.0")]
