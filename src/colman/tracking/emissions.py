"""Energy and CO2eq of a job, measured with CodeCarbon's *offline* tracker (the online one reaches the network).

The tracker writes ``emissions.csv`` into the run directory: periodically while the job runs (CodeCarbon's
``save_to_file`` at each measurement) and once more when the job ends, however it ends.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from colman.config.run import EmissionsConfig


def _env_overrides(cfg: EmissionsConfig) -> EmissionsConfig:
    changes: dict[str, Any] = {}
    if os.environ.get("COLMAN_COUNTRY_ISO_CODE"):
        changes["country_iso_code"] = os.environ["COLMAN_COUNTRY_ISO_CODE"]
    if os.environ.get("COLMAN_PUE"):
        changes["pue"] = float(os.environ["COLMAN_PUE"])
    if os.environ.get("COLMAN_MEASURE_SECS"):
        changes["measure_secs"] = float(os.environ["COLMAN_MEASURE_SECS"])
    return cfg.replace(**changes) if changes else cfg


@contextlib.contextmanager
def track_emissions(run_dir: str | Path, cfg: EmissionsConfig, *, project_name: str = "colman") -> Iterator[Any]:
    """Track the block with ``OfflineEmissionsTracker``; ``emissions.csv`` lands in ``run_dir``."""
    cfg = _env_overrides(cfg)
    logging.getLogger("codecarbon").setLevel(logging.ERROR)
    from codecarbon import OfflineEmissionsTracker

    tracker = OfflineEmissionsTracker(
        country_iso_code=cfg.country_iso_code,
        output_dir=str(run_dir),
        output_file="emissions.csv",
        project_name=project_name,
        measure_power_secs=cfg.measure_secs,
        pue=cfg.pue,
        log_level="error",
        save_to_file=True,
        allow_multiple_runs=True,
    )
    tracker.start()
    try:
        yield tracker
    finally:
        tracker.stop()
