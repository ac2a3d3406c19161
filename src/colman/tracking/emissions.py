"""Energy and CO2eq of a job, measured with CodeCarbon's *offline* tracker (the online one reaches the network).

:func:`track_emissions` wraps a job (``open_run`` calls it for every run whose configs hold an enabled
``[emissions]`` section) and keeps ``emissions.csv`` in the run directory up to date:

- at every measurement (every ``measure_secs``), the row of the current session is rewritten, so a job that is
  killed outright (SIGKILL, a node failure, the OOM killer) still leaves its emissions up to its last measurement;
- on SIGINT/SIGTERM (Ctrl-C, ``scancel``, SLURM's pre-emption signal) the row is written at once, before the
  job's own clean-up (checkpoints) runs, so a clean-up cut short by the scheduler's SIGKILL loses nothing;
- when the job ends, however it ends, the final row is written.

One row per tracking session (CodeCarbon ``run_id``): a resumed run adds a row and keeps the earlier ones, and
``colman emissions report`` sums them. Every write goes through :mod:`colman.tracking.atomic`: the file is
never half-written. CodeCarbon's own CSV writer is not used because it rewrites the file in place.

No network, ever: only ``OfflineEmissionsTracker`` is used, and every CodeCarbon setting that could make it talk to
a server (API, HTTP endpoint, Prometheus/Logfire, an Electricity Maps token from ``~/.codecarbon.config`` or
``CODECARBON_*`` variables) is pinned off here.
"""

from __future__ import annotations

import contextlib
import csv
import datetime as _dt
import io
import json
import logging
import os
import signal
import threading
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from colman.config.run import EmissionsConfig
from colman.tracking.atomic import atomic_write_json, atomic_write_text

EMISSIONS_CSV = "emissions.csv"
EMISSIONS_META = "emissions.json"

_log = logging.getLogger(__name__)


def _read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """Header and rows of an existing emissions.csv; a damaged file is kept aside and treated as empty."""
    if not path.is_file() or path.stat().st_size == 0:
        return [], []
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            rows = [dict(r) for r in reader]
            header = list(reader.fieldnames or [])
        if "run_id" not in header:
            raise ValueError("no run_id column")
        return header, rows
    except (OSError, ValueError, csv.Error) as e:
        aside = path.with_name(f"{path.name}.damaged-{_dt.datetime.now().strftime('%Y%m%d-%H%M%S')}")
        os.replace(path, aside)
        _log.warning("emissions: %s was unreadable (%s); kept as %s, starting a new file", path, e, aside.name)
        return [], []


class AtomicCsvOutput:
    """A CodeCarbon output handler that keeps one row per session in ``emissions.csv``, written atomically.

    CodeCarbon calls :meth:`live_out` after every measurement (we set ``api_call_interval=1``) and :meth:`out`
    on ``flush()``/``stop()``; both rewrite the file with the earlier sessions' rows plus this session's latest.
    The columns are CodeCarbon's own (``EmissionsData``), so the file reads like the one CodeCarbon writes.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        # Reentrant: a signal handler may flush while the main thread is inside a write.
        self._lock = threading.RLock()
        self._header, self._previous = _read_rows(self.path)
        self.writes = 0
        # Worker processes forked during the job inherit a copy of the tracker: only the job's process writes.
        self._pid = os.getpid()

    def _write(self, total: Any) -> None:
        if os.getpid() != self._pid:
            return
        values = {k: ("" if v is None else v) for k, v in dict(total.values).items()}
        with self._lock:
            header = list(self._header) + [k for k in values if k not in self._header]
            rows = [r for r in self._previous if r.get("run_id") != str(values.get("run_id"))]
            buf = io.StringIO()
            writer = csv.DictWriter(buf, fieldnames=header, restval="", extrasaction="ignore", lineterminator="\n")
            writer.writeheader()
            writer.writerows(rows)
            writer.writerow(values)
            atomic_write_text(self.path, buf.getvalue())
            self.writes += 1

    # the BaseOutput interface (duck-typed: CodeCarbon only calls these methods)
    def out(self, total: Any, delta: Any) -> None:
        self._write(total)

    def live_out(self, total: Any, delta: Any) -> None:
        self._write(total)

    def task_out(self, data: Any, experiment_name: str) -> None:  # colman does not use CodeCarbon tasks
        pass

    def exit(self) -> None:
        pass


def _quiet_codecarbon() -> None:
    """CodeCarbon logs a dozen INFO/WARNING lines per job; colman keeps only its errors (docs/emissions.md)."""
    logging.getLogger("codecarbon").setLevel(logging.ERROR)


def make_tracker(run_dir: str | Path, cfg: EmissionsConfig, *, project_name: str = "colman") -> Any:
    """An ``OfflineEmissionsTracker`` writing ``run_dir/emissions.csv`` through :class:`AtomicCsvOutput`."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from codecarbon import OfflineEmissionsTracker  # start-up time: CodeCarbon is slow to import

        _quiet_codecarbon()  # after the import, which sets CodeCarbon's logger up, before its constructor logs
        return OfflineEmissionsTracker(
            country_iso_code=cfg.country_iso_code,
            output_dir=str(run_dir),
            project_name=project_name,
            measure_power_secs=cfg.measure_secs,
            pue=cfg.pue,
            tracking_mode=cfg.tracking_mode,
            log_level="error",
            allow_multiple_runs=True,  # runs may nest (an eval inside a training run); no global lock file
            # write through our atomic handler after every measurement, and nowhere else:
            output_methods=[],
            output_handlers=[AtomicCsvOutput(Path(run_dir) / EMISSIONS_CSV)],
            api_call_interval=1,
            # pinned off so that no config file or CODECARBON_* variable can send anything anywhere:
            emissions_endpoint=None,
            electricitymaps_api_token="",
        )


def _write_meta(run_dir: Path, tracker: Any, cfg: EmissionsConfig) -> None:
    """Record how this session was measured (``emissions.json``): which meter stood behind each figure."""
    path = run_dir / EMISSIONS_META
    try:
        meta = json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}
    except (OSError, ValueError):
        meta = {}
    if not isinstance(meta, dict):
        meta = {}
    conf: Mapping[str, Any] = getattr(tracker, "_conf", {})  # CodeCarbon keeps its resolved settings here
    sessions = meta.setdefault("sessions", {})
    sessions[str(tracker.run_id)] = {
        "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "tracker": "codecarbon.OfflineEmissionsTracker",
        "codecarbon_version": conf.get("codecarbon_version"),
        "settings": cfg.to_dict(),
        "hardware": conf.get("hardware"),
        "detected": {k: conf.get(k) for k in ("cpu_model", "cpu_count", "gpu_model", "gpu_count", "ram_total_size")},
    }
    atomic_write_json(path, meta)


def _started(tracker: Any) -> bool:
    # CodeCarbon's start() swallows its own exceptions; it sets _start_time only when it really started.
    return getattr(tracker, "_start_time", None) is not None


@contextlib.contextmanager
def _flush_on_signals(tracker: Any) -> Iterator[None]:
    """On SIGINT/SIGTERM write the row first, then do what the previous handler would have done.

    The previous handler is typically ``open_run``'s (SIGTERM -> :class:`~colman.tracking.run.Interrupted`)
    or Python's (SIGINT -> KeyboardInterrupt), so the job still unwinds through its ``finally`` blocks.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous: dict[int, Any] = {}
    owner = os.getpid()

    def handler(signum: int, frame: Any) -> None:
        if os.getpid() == owner:  # not in a forked worker, which inherits this handler and a copy of the tracker
            with contextlib.suppress(Exception):
                tracker.flush()
        prev = previous.get(signum)
        if callable(prev):
            prev(signum, frame)
        elif prev == signal.SIG_IGN:
            return
        elif signum == signal.SIGINT:
            raise KeyboardInterrupt
        else:  # SIG_DFL for SIGTERM: die by the signal, as the job would have without us
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, handler)
    try:
        yield
    finally:
        for sig, prev in previous.items():
            signal.signal(sig, prev if prev is not None else signal.SIG_DFL)


@contextlib.contextmanager
def track_emissions(run_dir: str | Path, cfg: EmissionsConfig, *, project_name: str = "colman") -> Iterator[Any]:
    """Track the block with ``OfflineEmissionsTracker``; ``emissions.csv`` lands in ``run_dir``.

    Yields the tracker (``None`` when ``cfg.emissions`` is off or CodeCarbon could not start: the job runs
    anyway, emissions are never a reason for a job to fail).
    """
    if not cfg.emissions:
        yield None
        return
    run_dir = Path(run_dir)
    try:
        tracker = make_tracker(run_dir, cfg, project_name=project_name)
        tracker.start()
    except Exception as e:  # CodeCarbon failing must not take the job down
        _log.warning(
            "emissions: CodeCarbon could not start (%s: %s); the job runs without tracking", type(e).__name__, e
        )
        tracker = None
    if tracker is None or not _started(tracker):
        _log.warning("emissions: CodeCarbon did not start; the job runs without tracking (no %s)", EMISSIONS_CSV)
        yield None
        return
    with contextlib.suppress(Exception):
        _write_meta(run_dir, tracker, cfg)
    try:
        with _flush_on_signals(tracker):
            yield tracker
    finally:
        tracker.stop()
