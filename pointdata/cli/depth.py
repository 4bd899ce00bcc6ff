"""``pointdata depth``: argument parsing only; the work is in pointdata.depth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import friendly


def register(app: typer.Typer) -> None:
    @app.command("depth")
    @friendly
    def depth(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        provider: Annotated[str, typer.Option("--provider", help="truth | midas | depth-anything (or a registered plugin).")],
        force: Annotated[bool, typer.Option("--force", help="Recompute (and replace another provider's depth).")] = False,
        where: Annotated[Optional[str], typer.Option(help="Sample query (pointdata.query); default: every sample.")] = None,
        repo: Annotated[Optional[Path], typer.Option(help="midas: local MiDaS repository (with hubconf.py).")] = None,
        model: Annotated[Optional[str], typer.Option(help="midas: hub entry point (MiDaS_small, DPT_Hybrid, DPT_Large, ...).")] = None,
        weights: Annotated[Optional[Path], typer.Option(help="midas: local weights file (state dict).")] = None,
        input_size: Annotated[Optional[int], typer.Option(help="midas: network input size (default 256 small / 384 DPT).")] = None,
        model_dir: Annotated[Optional[Path], typer.Option(help="depth-anything: local transformers model folder.")] = None,
        device: Annotated[Optional[str], typer.Option(help="torch device (default: cuda when present, else cpu).")] = None,
    ):
        """Compute a depth map per sample and store it in the dataset (depth/<session>/<frame>.png, uint16)."""
        from ..depth import compute_depth

        opts = {"repo": repo, "model": model, "weights": weights, "input_size": input_size, "model_dir": model_dir,
                "device": device}
        rep = compute_depth(dataset, provider, force=force, where=where, progress=True, **opts)
        typer.echo(rep.summary())
