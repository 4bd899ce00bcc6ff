"""pointing-measures: the forearm / index-finger / eye-finger analysis of marker recordings."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ._common import friendly


def register(app: typer.Typer) -> None:
    @app.command("pointing-measures")
    @friendly
    def pointing_measures(
        sessions: Annotated[list[Path], typer.Argument(help="Marker-recording session folders (session.toml with [roles]).")],
        out: Annotated[Path, typer.Option("--out", "-o", help="Folder for errors.parquet, summary.csv/.md/.json, figure3.png.")],
        bin_m: Annotated[float, typer.Option(help="Width of the distance bins (participant to target), metres.")] = 1.0,
    ):
        """Pointing error e_k of the forearm (FA), index finger (IF) and eye-finger (EF) lines, as the paper's Figure 3."""
        from tqdm.auto import tqdm

        from ..pointing_measures import pointing_measures as run

        with tqdm(total=len(sessions), unit="session", desc="pointing-measures", disable=None) as bar:
            report = run(sessions, out, bin_m=bin_m, progress=bar.update)
        typer.echo(report.text())
        typer.echo(f"wrote {out}/errors.parquet, summary.csv, summary.md, summary.json, figure3.png")
