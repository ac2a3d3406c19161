"""``colman emissions``: the measured energy and CO2eq of runs (the paper's Table III)."""

from __future__ import annotations

import shutil
from pathlib import Path

import typer

from colman.tracking.emissions_report import FORMATS, ICE_CAR_KG_CO2EQ_PER_KM, emissions_report

emissions_app = typer.Typer(help="Energy and CO2eq of runs, measured with CodeCarbon.", no_args_is_help=True)


@emissions_app.command(
    "report",
    help="Table III: one row per run (experiment name from its config), hours, kWh (CPU, GPU, RAM), kg CO2eq and km "
    "of an average ICE car, grouped static / dynamic. Runs without emissions data are listed on stderr with the "
    "reason; the others are still reported.",
)
def report(
    runs: list[Path] = typer.Argument(  # noqa: B008
        None, help="Run directories, or folders of runs (default: runs).", show_default=False
    ),
    fmt: str = typer.Option("table", "--format", "-f", help=f"Output format: {', '.join(FORMATS)}."),
    plot: Path | None = typer.Option(None, "--plot", help="Also write a bar chart (.png, .pdf or .svg)."),
    output: Path | None = typer.Option(None, "--output", "-o", help="Write the report to this file instead of stdout."),
    car_kg_per_km: float = typer.Option(
        ICE_CAR_KG_CO2EQ_PER_KM,
        "--car-kg-per-km",
        help="kg CO2 per km of the reference car (default: US EPA 2023 average passenger vehicle, ~400 g/mile).",
        show_default=f"{ICE_CAR_KG_CO2EQ_PER_KM:.4f}",
    ),
) -> None:
    width = shutil.get_terminal_size((120, 24)).columns  # COLUMNS, else the terminal's, else 120 (pipes, files)
    text, notes = emissions_report(
        runs or [Path("runs")], fmt=fmt, plot=plot, output=output, car_kg_per_km=car_kg_per_km, width=width
    )
    for note in notes:
        typer.echo(note, err=True)
    if output is None:
        typer.echo(text, nl=False)
    else:
        typer.echo(f"wrote {output}", err=True)
    if plot is not None:
        typer.echo(f"wrote {plot}", err=True)


def register(app: typer.Typer) -> None:
    app.add_typer(emissions_app, name="emissions")
