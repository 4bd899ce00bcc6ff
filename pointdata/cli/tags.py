"""tags add|remove|list: argument parsing only; the work is in pointdata.curation.tags."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import fail, friendly

WHERE_HELP = "Sample selection, e.g. \"session == 'park-P03' and frame_index > 100\" (docs/query.md)."


def register(app: typer.Typer) -> None:
    tags = typer.Typer(help="Edge-case tags (gloves, out-of-frame, occlusion, ...): add, remove, list.", no_args_is_help=True)
    app.add_typer(tags, name="tags")

    def _edit(action: str, dataset: Path, tag: list[str], where: Optional[str], all_: bool, dry_run: bool) -> None:
        from ..curation.tags import edit_tags

        if not where and not all_:
            fail("give --where QUERY to select samples (or --all for every sample)")
        typer.echo(edit_tags(dataset, action, tag, where=where, dry_run=dry_run).summary())

    @tags.command("add")
    @friendly
    def add(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        tag: Annotated[list[str], typer.Option("--tag", "-t", help="Tag(s); repeat or comma-separate.")],
        where: Annotated[Optional[str], typer.Option("--where", "-w", help=WHERE_HELP)] = None,
        all_: Annotated[bool, typer.Option("--all", help="Every sample.")] = False,
        dry_run: Annotated[bool, typer.Option("--dry-run", help="Count; write nothing.")] = False,
    ):
        """Add tags to the selected samples."""
        _edit("add", dataset, tag, where, all_, dry_run)

    @tags.command("remove")
    @friendly
    def remove(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        tag: Annotated[list[str], typer.Option("--tag", "-t", help="Tag(s); repeat or comma-separate.")],
        where: Annotated[Optional[str], typer.Option("--where", "-w", help=WHERE_HELP)] = None,
        all_: Annotated[bool, typer.Option("--all", help="Every sample.")] = False,
        dry_run: Annotated[bool, typer.Option("--dry-run", help="Count; write nothing.")] = False,
    ):
        """Remove tags from the selected samples."""
        _edit("remove", dataset, tag, where, all_, dry_run)

    @tags.command("list")
    @friendly
    def list_(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        where: Annotated[Optional[str], typer.Option("--where", "-w", help=WHERE_HELP)] = None,
    ):
        """Samples per tag; the known tags and their meaning."""
        from ..curation.tags import KNOWN_TAGS, tag_counts
        from ..dataset.reader import read_samples
        from ..query import select

        df = select(read_samples(dataset), where)
        counts = tag_counts(df)
        w = max(len(t) for t in counts)
        typer.echo(f"{len(df)} samples")
        for t, n in counts.items():
            typer.echo(f"  {t:<{w}}  {n:>7}  {KNOWN_TAGS.get(t, '(not a known tag)')}")
