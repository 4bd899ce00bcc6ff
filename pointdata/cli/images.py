"""add-images: argument parsing only; the work is in pointdata.curation.images."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import EXIT_PROBLEMS, fail, friendly, items_not_imported


def register(app: typer.Typer) -> None:
    @app.command("add-images")
    @friendly
    def add_images(
        dataset: Annotated[Path, typer.Option("--dataset", "-d", help="Dataset folder (created if absent).")],
        folder: Annotated[Optional[Path], typer.Argument(help="Folder of images (searched recursively).")] = None,
        manifest: Annotated[Optional[Path], typer.Option(help="CSV: path[,participant,environment,tags,session] per image.")] = None,
        participant: Annotated[Optional[str], typer.Option(help="Participant id (manifest cells override it).")] = None,
        environment: Annotated[Optional[str], typer.Option(help="Environment (manifest cells override it).")] = None,
        tags: Annotated[str, typer.Option(help="Comma-separated edge-case tags for every image.")] = "",
        session: Annotated[Optional[str], typer.Option(help="Session name (default: the folder / manifest name).")] = None,
        size: Annotated[Optional[str], typer.Option(help="HEIGHTxWIDTH of a new dataset (default 288x384).")] = None,
        jpeg_quality: Annotated[int, typer.Option(help="JPEG quality of the stored images.")] = 95,
        strict: Annotated[bool, typer.Option("--strict", help=f"If any image is unreadable: write nothing, exit {EXIT_PROBLEMS}.")] = False,
    ):
        """Add an image collection without MoCap (for S and H) as one session of a dataset."""
        from ..curation.images import add_images as run, read_manifest, scan_folder

        if (folder is None) == (manifest is None):
            fail("give a FOLDER or --manifest CSV (one of them)")
        tag_list = tuple(t.strip() for t in tags.split(",") if t.strip())
        size_hw = None
        if size:
            from ._common import parse_size_hw

            size_hw = parse_size_hw(size)
        if manifest is not None:
            entries = read_manifest(manifest, participant=participant, environment=environment, tags=tag_list, session=session)
        else:
            if not participant or not environment:
                fail("--participant and --environment are required with a FOLDER")
            entries = scan_folder(folder, participant=participant, environment=environment, tags=tag_list, session=session)
        rep = run(entries, dataset, size_hw=size_hw, jpeg_quality=jpeg_quality, strict=strict)
        typer.echo(rep.summary())
        items_not_imported(len(rep.skipped), "images", rep.report_path)
