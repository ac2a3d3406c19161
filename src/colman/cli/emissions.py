"""``colman emissions``: the measured energy and CO2eq of runs (the paper's Table III)."""

from __future__ import annotations

import typer

from colman.errors import NotBuiltError

emissions_app = typer.Typer(help="Energy and CO2eq of runs, measured with CodeCarbon.", no_args_is_help=True)


@emissions_app.command("report", help="Table III: hours, kWh, kg CO2eq and car-km per run. Not built yet.")
def report() -> None:
    raise NotBuiltError("colman emissions report is not built yet (see the emissions issue)")


def register(app: typer.Typer) -> None:
    app.add_typer(emissions_app, name="emissions")
