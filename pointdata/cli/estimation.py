"""predict-masks, predict, study: argument parsing only; the work is in pointdata.estimation."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import friendly


def register(app: typer.Typer) -> None:
    @app.command("predict-masks")
    @friendly
    def predict_masks_cmd(
        run_s: Annotated[Path, typer.Argument(help="A trained segmentation run (pointdata train).")],
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        where: Annotated[Optional[str], typer.Option(help="Sample query (pointdata.query); default: every sample.")] = None,
        force: Annotated[bool, typer.Option("--force", help="Recompute (and replace another run's masks).")] = False,
        checkpoint: Annotated[str, typer.Option(help="best | last | a .pt file of the run.")] = "best",
        device: Annotated[Optional[str], typer.Option(help="torch device (default: cuda when present).")] = None,
    ):
        """Store PointingNet-S masks beside the annotated ones (masks-predicted/, column mask_predicted)."""
        from ..estimation.predict_masks import predict_masks

        typer.echo(predict_masks(run_s, dataset, where=where, force=force, checkpoint=checkpoint, device=device,
                                 progress=True).summary())
