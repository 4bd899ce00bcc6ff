"""sessions, remove, export, merge: whole-dataset operations (argument parsing only; pointdata.dataset.ops)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import friendly


def register(app: typer.Typer) -> None:
    @app.command()
    @friendly
    def sessions(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        as_json: Annotated[bool, typer.Option("--json", help="Print JSON.")] = False,
    ):
        """List the sessions of a dataset: kind, participant, environment, samples, S/H/P, source."""
        from ..dataset.ops import list_sessions

        table = list_sessions(dataset)
        if as_json:
            typer.echo(json.dumps(table.to_dict(orient="records"), indent=2))
            return
        if table.empty:
            typer.echo(f"{dataset}: no sessions")
            return
        cols = ["session", "kind", "participant", "environment", "samples", "S", "H", "P", "source"]
        text = table[cols].astype(str)
        w = {c: max(len(c), text[c].str.len().max()) for c in cols}
        typer.echo("  ".join(f"{c:<{w[c]}}" for c in cols).rstrip())
        for _, r in text.iterrows():
            typer.echo("  ".join(f"{r[c]:<{w[c]}}" for c in cols).rstrip())
        typer.echo(f"{len(table)} sessions, {int(table['samples'].sum())} samples")

    @app.command()
    @friendly
    def remove(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        session: Annotated[list[str], typer.Option("--session", "-s", help="Session to remove (repeat for several).")],
        dry_run: Annotated[bool, typer.Option("--dry-run", help="Say what would go; change nothing.")] = False,
    ):
        """Remove sessions: their samples, images, masks, labels and tags (splits holding them become out of date)."""
        from ..dataset.ops import remove_sessions

        rep = remove_sessions(dataset, session, dry_run=dry_run)
        typer.echo(rep.summary() + ("\n(dry run: nothing removed)" if dry_run else ""))

    @app.command()
    @friendly
    def export(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        out: Annotated[Path, typer.Option("--out", "-o", help="New folder for the sub-dataset.")],
        where: Annotated[Optional[str], typer.Option("--where", "-w", help="Samples to export (docs/query.md); default all.")] = None,
        copy: Annotated[bool, typer.Option("--copy", help="Copy files (default: hard links where possible).")] = False,
    ):
        """Write the selected samples as a new dataset (images, masks, labels, tags) that validates on its own."""
        from ..dataset.ops import export_dataset

        typer.echo(export_dataset(dataset, out, where=where, copy=copy).summary())

    @app.command()
    @friendly
    def merge(
        datasets: Annotated[list[Path], typer.Argument(help="Datasets to merge (two or more).")],
        out: Annotated[Path, typer.Option("--out", "-o", help="New folder for the merged dataset.")],
        copy: Annotated[bool, typer.Option("--copy", help="Copy files (default: hard links where possible).")] = False,
    ):
        """Merge datasets into a new one; refuses sessions of the same name or the same recording twice."""
        from ..dataset.ops import merge_datasets

        typer.echo(merge_datasets(datasets, out, copy=copy).summary())
