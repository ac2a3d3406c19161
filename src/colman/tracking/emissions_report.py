"""``colman emissions report``: the measured energy and CO2eq of runs, laid out like the paper's Table III.

The paper estimated its emissions after the fact with an online calculator (its Table III: hours, kg CO2eq and
"equivalence in ICE drive (km)" per experiment, grouped by static / dynamic scenes). colman reads what CodeCarbon
measured during each run (``emissions.csv``, see :mod:`colman.tracking.emissions`), one row per run:
hours, kWh split into CPU / GPU / RAM, kg CO2eq and km of an average combustion-engine car.

Reading and adding up are pure functions (:func:`session_totals`) tested against hand-computed sums; the
formats (rich table, CSV, Markdown, JSON) and the bar chart are views of one :class:`EmissionsReport`
(:mod:`colman.tracking.emissions_views`).
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from colman.config.settings import TrainSettings
from colman.errors import ColmanError, ConfigError, DataError
from colman.tracking.atomic import atomic_write_text
from colman.tracking.emissions import EMISSIONS_CSV
from colman.tracking.run import read_run_config

ICE_CAR_KG_CO2EQ_PER_KM: float = 0.400 / 1.609344
"""kg CO2 per km driven by an average internal-combustion passenger car: 0.2485.

Source: US EPA, "Greenhouse Gas Emissions from a Typical Passenger Vehicle", EPA-420-F-23-014 (June 2023):
about 400 g CO2 per mile (8,887 g CO2 per gallon of gasoline at 22.2 mpg), i.e. 0.400 kg / 1.609344 km.
The paper's Table III implies 0.247-0.248 kg per km (4 kg -> 16.1 km, 4.64 kg -> 18.7 km, 3.35 kg -> 13.5 km);
with this factor colman's km agree with the paper's to within 1 %. Tailpipe CO2 only, as in the paper's
calculator; pass ``--car-kg-per-km`` for another reference (e.g. a European fleet average).
"""

CAR_FACTOR_SOURCE = (
    "US EPA, Greenhouse Gas Emissions from a Typical Passenger Vehicle (EPA-420-F-23-014, 2023): ~400 g CO2/mile"
)

FORMATS = ("table", "csv", "markdown", "json")
PLOT_SUFFIXES = (".png", ".pdf", ".svg")

# Columns CodeCarbon writes that the report needs (kg, kWh, seconds).
_NEEDED = ("duration", "emissions", "energy_consumed", "cpu_energy", "gpu_energy", "ram_energy")

_GROUP_ORDER = ("static", "dynamic", "train", "collect", "finetune-clip", "eval")
_GROUP_TITLES = {"static": "Static scenes", "dynamic": "Dynamic scenes"}


def experiment_name(configs: Mapping[str, Mapping[str, Any]]) -> str:
    """The paper's name of an experiment, from a run's ``configs`` (``config.json["configs"]``).

    CNN-S, CNN-D, CLIP-S-WOT, CLIP-D-WOT, CLIP-D-WT: encoder, scene type (S/D), and for CLIP with (WT) or without
    (WOT) text features. Variants the paper did not run get a suffix (``-marginal``, ``-central``, ``-nocomm``,
    ``-noimplicit`` for ``--no-visible-agents``),
    so that they are never confused with its five experiments. Missing sections leave their part out.
    """
    model = configs.get("model") or {}
    task = configs.get("task") or {}
    encoder = str(model.get("encoder", "")).lower()
    parts = [encoder.upper()] if encoder else []
    scene = str(task.get("scene_type", "")).lower()
    if scene in ("static", "dynamic"):
        parts.append(scene[0].upper())
    if encoder == "clip":
        parts.append("WT" if model.get("text") else "WOT")
    head = model.get("head")
    if head and head != "sync":
        parts.append(str(head))
    if model.get("comm") is False:
        parts.append("nocomm")
    if (configs.get("sim") or {}).get("visible_agents") is False:
        parts.append("noimplicit")  # Cordial Sync's name for agents that cannot see each other
    return "-".join(parts)


def default_run_name(settings: TrainSettings) -> str:
    """The paper's experiment name (CNN-S, CNN-D, CLIP-S-WOT, CLIP-D-WOT, CLIP-D-WT; other heads suffixed) of a
    training run's settings, ``train`` when it has none, ``toy`` for the trainer tests' problem: what ``colman
    train`` names a run without ``--name``, and what ``colman eval --plot`` labels it with."""
    if settings.train.problem == "toy":
        return "toy"
    return experiment_name({k: v.to_dict() for k, v in settings.items()}) or "train"


@dataclass(frozen=True)
class Totals:
    """Sums over tracking sessions or runs: hours, energy (kWh) by component, kg CO2eq."""

    hours: float = 0.0
    cpu_kwh: float = 0.0
    gpu_kwh: float = 0.0
    ram_kwh: float = 0.0
    kwh: float = 0.0
    kg_co2eq: float = 0.0

    def __add__(self, other: Totals) -> Totals:
        return Totals(*(a + b for a, b in zip(dataclasses.astuple(self), dataclasses.astuple(other), strict=True)))

    def as_dict(self, car_kg_per_km: float) -> dict[str, float]:
        return {**dataclasses.asdict(self), "car_km": self.kg_co2eq / car_kg_per_km}


def total_of(items: Iterable[Totals]) -> Totals:
    out = Totals()
    for t in items:
        out = out + t
    return out


def _number(row: Mapping[str, str], column: str, where: str) -> float:
    raw = (row.get(column) or "").strip()
    if not raw:
        return 0.0
    try:
        return float(raw)
    except ValueError:
        raise DataError(f"{where}: column {column} is {raw!r}, not a number") from None


def session_totals(rows: Sequence[Mapping[str, str]], where: str = EMISSIONS_CSV) -> tuple[Totals, int]:
    """Totals of one run's emissions.csv rows, and the number of tracking sessions.

    Each CodeCarbon row is cumulative for its session (``run_id``); a file may hold several rows of one session
    (CodeCarbon's own appending writer) and one row per resumed session. So: the latest (longest) row of each
    session, summed over sessions.
    """
    latest: dict[str, tuple[float, Mapping[str, str]]] = {}
    for i, row in enumerate(rows):
        key = (row.get("run_id") or "").strip() or f"row-{i}"
        duration = _number(row, "duration", f"{where} row {i + 1}")
        if key not in latest or duration >= latest[key][0]:
            latest[key] = (duration, row)
    total = Totals()
    for i, (duration, row) in enumerate(latest.values()):
        w = f"{where} session {i + 1}"
        total = total + Totals(
            hours=duration / 3600.0,
            cpu_kwh=_number(row, "cpu_energy", w),
            gpu_kwh=_number(row, "gpu_energy", w),
            ram_kwh=_number(row, "ram_energy", w),
            kwh=_number(row, "energy_consumed", w),
            kg_co2eq=_number(row, "emissions", w),
        )
    return total, len(latest)


@dataclass(frozen=True)
class RunEmissions:
    name: str
    path: Path
    kind: str
    experiment: str
    group: str
    sessions: int
    totals: Totals
    countries: tuple[str, ...] = ()
    # `train --distributed`: only rank 0 tracks (docs/distributed.md), so over several nodes this is one node's share
    distributed: bool = False


@dataclass(frozen=True)
class Skipped:
    path: Path
    reason: str


def group_key(group: str) -> tuple[int, str]:
    return (_GROUP_ORDER.index(group), "") if group in _GROUP_ORDER else (len(_GROUP_ORDER), group)


def _experiment_key(run: RunEmissions) -> tuple[int, str, str]:
    exp = run.experiment
    rank = (
        0
        if exp.startswith("CNN")
        else 2
        if exp.startswith("CLIP") and "-WT" in exp
        else 1
        if exp.startswith("CLIP")
        else 3
    )
    return rank, exp, run.name


def group_title(group: str) -> str:
    return _GROUP_TITLES.get(group, f"{group} runs")


@dataclass
class EmissionsReport:
    runs: list[RunEmissions]
    skipped: list[Skipped] = field(default_factory=list)
    car_kg_per_km: float = ICE_CAR_KG_CO2EQ_PER_KM

    @property
    def total(self) -> Totals:
        return total_of(r.totals for r in self.runs)

    def groups(self) -> list[tuple[str, list[RunEmissions], Totals]]:
        """(group, runs in Table III's order, their totals), groups in Table III's order (static, dynamic, others)."""
        by: dict[str, list[RunEmissions]] = {}
        for r in self.runs:
            by.setdefault(r.group, []).append(r)
        out = []
        for g in sorted(by, key=group_key):
            runs = sorted(by[g], key=_experiment_key)
            out.append((g, runs, total_of(r.totals for r in runs)))
        return out

    def notes(self) -> list[str]:
        return [f"note: skipped {s.path}: {s.reason}" for s in self.skipped] + [
            f"note: {r.path} is a distributed training run: CodeCarbon ran on rank 0 only, so over several nodes "
            "its figures are rank 0's node alone"
            for r in self.runs
            if r.distributed
        ]


# ---- reading runs ---------------------------------------------------------------------------------------------
def _why_no_csv(configs: Mapping[str, Any]) -> str:
    em = configs.get("emissions")
    if not isinstance(em, Mapping):
        return "this job does not track emissions (its config has no [emissions] section)"
    if em.get("emissions") is False:
        return "tracking was off for this run (--no-emissions)"
    return (
        f"no {EMISSIONS_CSV} although tracking was on: CodeCarbon could not start, or the run directory was "
        "copied without it"
    )


def read_run(run_dir: Path) -> RunEmissions | Skipped:
    """One run's emissions, or why it has none."""
    try:
        described = read_run_config(run_dir)
    except ColmanError as e:
        return Skipped(run_dir, f"unreadable run description ({e})")
    configs = described.get("configs") if isinstance(described.get("configs"), Mapping) else {}
    kind = str(described.get("kind") or "unknown")
    path = run_dir / EMISSIONS_CSV
    if not path.is_file():
        return Skipped(run_dir, _why_no_csv(configs))
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            rows = list(reader)
            header = set(reader.fieldnames or [])
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        return Skipped(run_dir, f"{EMISSIONS_CSV} is unreadable ({e})")
    missing = [c for c in _NEEDED if c not in header]
    if missing:
        return Skipped(run_dir, f"{EMISSIONS_CSV} lacks column(s) {', '.join(missing)}; it is not CodeCarbon's")
    if not rows:
        return Skipped(run_dir, f"{EMISSIONS_CSV} has no rows (the job stopped before its first measurement)")
    for i, r in enumerate(rows):
        # csv gives None for the fields a short row lacks (and a None key for extra ones): never count them as 0
        if None in r or any(r.get(c) is None for c in _NEEDED):
            return Skipped(
                run_dir,
                f"{EMISSIONS_CSV} row {i + 1} is truncated or has extra fields (its writer was cut short); fix or "
                "remove that row",
            )
    try:
        totals, sessions = session_totals(rows, str(path))
    except DataError as e:
        return Skipped(run_dir, str(e))
    scene = (configs.get("task") or {}).get("scene_type") if isinstance(configs.get("task"), Mapping) else None
    if kind == "train":
        experiment = experiment_name(configs) or kind
        group = scene if scene in ("static", "dynamic") else kind
    else:
        experiment, group = kind, kind
    countries = tuple(sorted({r.get("country_iso_code", "") for r in rows} - {""}))
    train = configs.get("train")
    distributed = kind == "train" and isinstance(train, Mapping) and train.get("distributed") is True
    return RunEmissions(run_dir.name, run_dir, kind, experiment, group, sessions, totals, countries, distributed)


def find_runs(paths: Sequence[str | Path]) -> tuple[list[Path], list[Skipped]]:
    """Run directories named by ``paths``: a run itself, or a folder of runs (such as ``runs/``)."""
    found: list[Path] = []
    skipped: list[Skipped] = []
    for raw in paths:
        p = Path(raw)
        if p.is_file() and p.name == EMISSIONS_CSV:
            p = p.parent
        if not p.exists():
            raise DataError(f"{p} does not exist; give run directories or a folder of runs such as runs/")
        if not p.is_dir():
            raise DataError(f"{p} is a file; give a run directory or a folder of runs such as runs/")
        if (p / "config.json").is_file():
            found.append(p)
            continue
        children = sorted(c for c in p.iterdir() if c.is_dir() and not c.name.startswith("."))
        if not children:
            skipped.append(Skipped(p, "not a colman run (no config.json) and holds no runs"))
        for c in children:
            if (c / "config.json").is_file():
                found.append(c)
            else:
                skipped.append(Skipped(c, "not a colman run (no config.json)"))
    unique: dict[Path, Path] = {}
    for f in found:
        unique.setdefault(f.resolve(), f)
    return list(unique.values()), skipped


def build_report(paths: Sequence[str | Path], *, car_kg_per_km: float = ICE_CAR_KG_CO2EQ_PER_KM) -> EmissionsReport:
    if not car_kg_per_km > 0:
        raise ConfigError(f"--car-kg-per-km must be above 0, got {car_kg_per_km}")
    dirs, skipped = find_runs(paths)
    runs: list[RunEmissions] = []
    for d in dirs:
        got = read_run(d)
        (runs if isinstance(got, RunEmissions) else skipped).append(got)  # type: ignore[arg-type]
    return EmissionsReport(runs, skipped, car_kg_per_km)


def check_target(target: Path, flag: str, run_dirs: Sequence[Path]) -> None:
    """Refuse an output file that would replace a run's own file, or that cannot be a file (before writing).

    ``-o runs/x/emissions.csv`` would otherwise replace the measurements the report is made from.
    """
    if target.is_dir():
        raise ConfigError(f"{flag} {target} is a folder; give a file name such as {target / 'emissions.md'}")
    for p in target.parents:
        if p.exists():
            if not p.is_dir():
                raise ConfigError(f"{flag} {target} cannot be written: {p} is a file, not a folder")
            break
    if not target.exists():
        return
    resolved = target.resolve()
    for d in run_dirs:
        if d.resolve() in resolved.parents:
            raise ConfigError(
                f"{flag} {target} is a file of run {d}; colman never overwrites a run's files: write the report "
                "elsewhere"
            )
    if (target.parent / "config.json").is_file() and target.name in (EMISSIONS_CSV, "emissions.json", "config.json"):
        raise ConfigError(f"{flag} {target} is a file of run {target.parent}; write the report elsewhere")


def emissions_report(
    paths: Sequence[str | Path],
    *,
    fmt: str = "table",
    plot: str | Path | None = None,
    output: str | Path | None = None,
    car_kg_per_km: float = ICE_CAR_KG_CO2EQ_PER_KM,
    width: int = 120,
) -> tuple[str, list[str]]:
    """Build, render and (optionally) save the report; returns (text, notes on skipped runs).

    Nothing is written unless at least one run has emissions data: a bad call leaves existing files alone.
    """
    if fmt not in FORMATS:
        raise ConfigError(f"--format {fmt!r} is not one of {', '.join(FORMATS)}; pass one of those")
    if plot is not None and Path(plot).suffix.lower() not in PLOT_SUFFIXES:
        raise ConfigError(f"--plot {plot} must end in {', '.join(PLOT_SUFFIXES)}")
    if plot is not None and output is not None and Path(plot).absolute() == Path(output).absolute():
        raise ConfigError(f"-o and --plot name the same file {output}; give two different files")
    report = build_report(paths, car_kg_per_km=car_kg_per_km)
    run_dirs = [r.path for r in report.runs] + [s.path for s in report.skipped if (s.path / "config.json").is_file()]
    for flag, target in (("-o", output), ("--plot", plot)):
        if target is not None:
            check_target(Path(target), flag, run_dirs)
    if not report.runs:
        why = "; ".join(f"{s.path.name or s.path}: {s.reason}" for s in report.skipped[:5]) or "nothing found"
        more = f" (and {len(report.skipped) - 5} more)" if len(report.skipped) > 5 else ""
        raise DataError(f"no emissions data in {', '.join(map(str, paths))}: {why}{more}")
    # import cycle: emissions_views imports this module
    from colman.tracking.emissions_views import format_report, plot_report

    text = format_report(report, fmt, width=width)
    if plot is not None:
        plot_report(report, plot)
    if output is not None:
        atomic_write_text(output, text)
    return text, report.notes()
