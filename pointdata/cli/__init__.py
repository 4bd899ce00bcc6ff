"""The ``pointdata`` command: a thin typer layer; each module registers one group of commands."""

from __future__ import annotations

import typer

from . import core
from . import inspect as inspect_cmd
from . import labels, stats, tags
from . import images, masks
from . import split as split_cmd
from . import calibrate
from . import dataset as dataset_cmd
from . import train as train_cmd
from . import evaluate as evaluate_cmd
from . import depth as depth_cmd
from . import estimation as estimation_cmd
from . import measures
from . import baseline

app = typer.Typer(
    name="pointdata",
    help="Build finger-pointing datasets: MoCap + webcam recordings -> labelled, validated, split datasets.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        from .. import __version__

        typer.echo(f"pointdata {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="Print the version and exit.")) -> None:
    """Build finger-pointing datasets: MoCap + webcam recordings -> labelled, validated, split datasets."""


core.register(app)
inspect_cmd.register(app)
labels.register(app)
tags.register(app)
stats.register(app)
images.register(app)
masks.register(app)
split_cmd.register(app)
calibrate.register(app)
dataset_cmd.register(app)
train_cmd.register(app)
evaluate_cmd.register(app)
depth_cmd.register(app)
estimation_cmd.register(app)
measures.register(app)
baseline.register(app)


def main() -> None:
    app()
