"""train, models: argument parsing only; the work is in pointdata.train and pointdata.models."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import fail, friendly


def command_line(ctx: typer.Context | None = None) -> str:
    """The command being run, rebuilt from the parsed parameters (so it is right under CliRunner too)."""
    if ctx is None:
        return "pointdata " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    words = ["pointdata " + ctx.info_name if ctx.info_name else "pointdata"]
    for p in ctx.command.params:
        v = ctx.params.get(p.name)
        if v is None or v == p.default or (isinstance(v, (list, tuple)) and not v):
            continue
        if getattr(p, "param_type_name", "") == "argument":
            words += [str(x) for x in (v if isinstance(v, (list, tuple)) else [v])]
        elif isinstance(v, bool):
            words.append(p.opts[0])
        else:
            for x in (v if isinstance(v, (list, tuple)) else [v]):
                words += [p.opts[0], str(x)]
    return " ".join(shlex.quote(w) if w != words[0] else w for w in words)


def register(app: typer.Typer) -> None:
    @app.command()
    @friendly
    def train(
        ctx: typer.Context,
        recipe: Annotated[Optional[Path], typer.Argument(help="Recipe TOML (recipes/*.toml).")] = None,
        dataset: Annotated[Optional[Path], typer.Option("--dataset", help="Dataset folder.")] = None,
        split: Annotated[Optional[str], typer.Option("--split", help="Split name (pointdata split).")] = None,
        out: Annotated[Optional[Path], typer.Option("--out", help="Run folder to create.")] = None,
        resume: Annotated[Optional[Path], typer.Option("--resume", help="Continue this run folder from its last checkpoint.")] = None,
        device: Annotated[Optional[str], typer.Option(help="cpu | cuda (default: cuda when present).")] = None,
        quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
    ):
        """Train a recipe on a split: RUN/recipe.toml, run.json, metrics.csv, checkpoints/last.pt and best.pt.

        Under `torchrun --nproc-per-node N` the same command trains with DistributedDataParallel.
        """
        from ..train.engine import train as run_train

        if resume is not None:
            if recipe is not None or out is not None:
                fail("--resume RUN takes no RECIPE or --out (the run folder holds its recipe)")
            res = run_train(None, dataset, split, resume, resume=True, progress=not quiet and sys.stderr.isatty(),
                            device=device, command=command_line(ctx))
        else:
            if recipe is None or dataset is None or split is None or out is None:
                fail("give RECIPE --dataset DS --split NAME --out RUN (or --resume RUN)")
            res = run_train(recipe, dataset, split, out, progress=not quiet and sys.stderr.isatty(), device=device,
                            command=command_line(ctx))
        import os

        if int(os.environ.get("RANK", "0")) == 0:
            typer.echo(res.summary())

    @app.command("models")
    @friendly
    def models_cmd():
        """List the registered models and tasks with their recipe parameters."""
        from ..models import models
        from ..tasks import tasks

        for t in tasks().values():
            typer.echo(f"task {t.name} (set {t.set}): predicts {', '.join(t.prediction_columns)}; best by {t.metric}")
        for m in models().values():
            params = ", ".join(f"{k}={v!r}" for k, v in m.params().items())
            typer.echo(f"{m.name:16s} [{m.task}] {m.description}\n{'':17s}params: {params or '-'}")
