"""The ``pointdata`` command: a thin typer layer; each module registers one group of commands."""

from __future__ import annotations

import typer

from . import core
from . import inspect as inspect_cmd
from . import labels, stats, tags
from . import images, masks
from . import split as split_cmd
from . import calibrate
from . import measures
from . import baseline

app = typer.Typer(
    name="pointdata",
    help="Build finger-pointing datasets: MoCap + webcam recordings -> labelled, validated, split datasets.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
core.register(app)
inspect_cmd.register(app)
labels.register(app)
tags.register(app)
stats.register(app)
images.register(app)
masks.register(app)
split_cmd.register(app)
calibrate.register(app)
measures.register(app)
baseline.register(app)


def main() -> None:
    app()
