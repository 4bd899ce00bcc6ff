"""masks import / masks export: argument parsing only; the work is in pointdata.curation.masks."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import EXIT_PROBLEMS, fail, friendly, items_not_imported


class ImportFormat(str, Enum):
    """``masks import --format`` (pointdata.curation.masks.FORMATS; tests/test_cli_choices.py keeps them equal)."""

    coco = "coco"
    cvat_xml = "cvat-xml"
    cvat_png = "cvat-png"
    labelstudio = "labelstudio"
    png = "png"


class ExportFormat(str, Enum):
    """``masks export --format`` (pointdata.curation.masks.EXPORT_FORMATS)."""

    coco = "coco"
    cvat_xml = "cvat-xml"


def register(app: typer.Typer) -> None:
    masks = typer.Typer(help="Arm masks (dataset S): import from annotation tools, export for correction.",
                        no_args_is_help=True)
    app.add_typer(masks, name="masks")

    @masks.command("import")
    @friendly
    def import_(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        source: Annotated[Path, typer.Argument(help="Annotation file, or export folder.")],
        fmt: Annotated[ImportFormat, typer.Option("--format", "-f", help="Annotation format of SOURCE.")],
        label: Annotated[Optional[list[str]], typer.Option("--label", help="Annotation label that is an arm (repeat; default: every label drawn as an area in the file).")] = None,
        strict: Annotated[bool, typer.Option("--strict", help=f"On any bad input: write nothing, exit {EXIT_PROBLEMS}.")] = False,
        empty_ok: Annotated[bool, typer.Option("--empty-ok", help="The file has no arm shape at all and that is right: "
                                               "every image it lists is confirmed 'no arm' (default: refused, as it "
                                               "is usually not a segmentation export).")] = False,
    ):
        """Import arm masks; bad input is listed (and saved in DATASET/reports/), the rest imported."""
        from ..curation.masks import import_masks

        rep = import_masks(dataset, source, fmt=fmt.value, labels=label or None, strict=strict, empty_ok=empty_ok)
        typer.echo(rep.summary())
        items_not_imported(len(rep.issues), "items", rep.report_path)

    @masks.command("export")
    @friendly
    def export(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        out: Annotated[Path, typer.Argument(help="Output file (.json for coco, .xml for cvat-xml) or folder.")],
        fmt: Annotated[ExportFormat, typer.Option("--format", "-f", help="Annotation format to write.")],
        where: Annotated[Optional[str], typer.Option(help="Sample query (pointdata.query), e.g. \"S and environment == 'park-b'\".")] = None,
        label: Annotated[str, typer.Option(help="Label name written for the arm.")] = "arm",
        with_images: Annotated[bool, typer.Option("--with-images", help="Also write the images (originals where present) to OUT's folder/images/.")] = False,
        overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace OUT if it is an existing file.")] = False,
    ):
        """Export masks at the original image size, for correction in the annotation tool and re-import."""
        from ..curation.masks import export_masks

        if out.is_file() and not overwrite:
            fail(f"{out}: exists (it may be the annotations you imported); give another path or --overwrite")

        typer.echo(export_masks(dataset, out, fmt=fmt.value, where=where, label=label, with_images=with_images).summary())
