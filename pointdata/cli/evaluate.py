"""evaluate, report: argument parsing only; the work is in pointdata.evaluate."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import Side, fail, friendly
from .train import command_line


def register(app: typer.Typer) -> None:
    @app.command()
    @friendly
    def evaluate(
        ctx: typer.Context,
        run: Annotated[Optional[Path], typer.Argument(help="Run folder (pointdata train).")] = None,
        dataset: Annotated[Path, typer.Option("--dataset", help="Dataset folder.")] = Path("."),
        split: Annotated[str, typer.Option("--split", help="Split name.")] = "",
        side: Annotated[Side, typer.Option("--side", help="Side of the split.")] = Side.test,
        out: Annotated[Optional[Path], typer.Option("--out", help="Evaluation folder to create.")] = None,
        predictions: Annotated[Optional[Path], typer.Option("--predictions", help="Score this predictions file (parquet/CSV) instead of a run.")] = None,
        task: Annotated[Optional[str], typer.Option("--task", help="Task of --predictions (default: from its columns).")] = None,
        checkpoint: Annotated[str, typer.Option(help="best | last | a .pt file of the run.")] = "best",
        label: Annotated[str, typer.Option(help="Row name in `pointdata report` (default: recipe name / file stem).")] = "",
        where: Annotated[str, typer.Option(help="Only samples matching this query (with --predictions).")] = "",
        device: Annotated[Optional[str], typer.Option(help="cpu | cuda")] = None,
        overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing evaluation folder.")] = False,
        quiet: Annotated[bool, typer.Option("--quiet", "-q")] = False,
    ):
        """Score a run (or --predictions FILE) on a split side: EVAL/metrics.json, predictions.parquet, report.md."""
        from ..evaluate import evaluate_predictions, evaluate_run

        if out is None or not split:
            fail("give --dataset DS --split NAME --out EVAL")
        if (run is None) == (predictions is None):
            fail("give either RUN or --predictions FILE")
        if predictions is not None:
            res = evaluate_predictions(predictions, dataset, split, side=side.value, out=out, task=task, label=label,
                                       command=command_line(ctx), where=where, overwrite=overwrite)
        else:
            res = evaluate_run(run, dataset, split, side=side.value, out=out, checkpoint=checkpoint, device=device,
                               progress=not quiet and sys.stderr.isatty(), command=command_line(ctx), label=label,
                               overwrite=overwrite)
        typer.echo(res.summary())

    @app.command()
    @friendly
    def report(
        evals: Annotated[list[Path], typer.Argument(help="Evaluation folders (pointdata evaluate).")],
        out: Annotated[Path, typer.Option("--out", help="Folder for report.md and the table PNGs.")] = Path("report"),
        title: Annotated[str, typer.Option(help="Report title.")] = "pointdata report",
    ):
        """Put evaluations side by side as the paper's tables (markdown + PNG), each row with its command."""
        from ..evaluate.report import make_report

        typer.echo(make_report(evals, out, title=title).summary())
