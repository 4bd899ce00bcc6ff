"""labels import|set|unset, crops: argument parsing only; the work is in pointdata.curation."""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import EXIT_PROBLEMS, fail, friendly, items_not_imported

class LabelFormat(str, Enum):
    """``labels import --format`` (pointdata.curation.labels.FORMATS; tests/test_cli_choices.py keeps them equal)."""

    csv = "csv"
    folders = "folders"
    labelstudio = "labelstudio"


class Empty(str, Enum):
    """``crops --empty``: what a sample whose mask has no arm gets (pointdata.curation.crops.CropConfig.empty)."""

    skip = "skip"
    full = "full"


WHERE_HELP = "Sample selection, e.g. \"participant == 'P03' and has_tag('gloves')\" (docs/query.md)."


def _bool(value: str) -> bool:
    from ..curation.labels import parse_pointing

    v = parse_pointing(value)
    if v is None:
        raise typer.BadParameter(f"expected true/false (or pointing/not_pointing, 1/0), got {value!r}")
    return v


def _where(where: Optional[str], all_: bool) -> Optional[str]:
    if not where and not all_:
        fail("give --where QUERY to select samples (or --all for every sample)")
    return None if all_ and not where else where


def register(app: typer.Typer) -> None:
    labels = typer.Typer(help="H labels: pointing / not pointing (import, set, unset).", no_args_is_help=True)
    app.add_typer(labels, name="labels")

    @labels.command("import")
    @friendly
    def import_(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        file: Annotated[Path, typer.Argument(help="Label file (csv, labelstudio) or folder (folders).")],
        fmt: Annotated[Optional[LabelFormat], typer.Option("--format", "-f", help="Label file format (default: from "
                                                           "the content: a folder, JSON, or CSV).")] = None,
        from_name: Annotated[Optional[str], typer.Option("--from-name", help="Label Studio: the <Choices name=...> to read.")] = None,
        dry_run: Annotated[bool, typer.Option("--dry-run", help="Match and report; write nothing.")] = False,
        strict: Annotated[bool, typer.Option("--strict", help=f"If any entry cannot be imported: write nothing, exit {EXIT_PROBLEMS}.")] = False,
        as_json: Annotated[bool, typer.Option("--json", help="Print the report as JSON.")] = False,
    ):
        """Import pointing / not-pointing labels, matched by original file name or sample_id."""
        from ..curation.labels import import_labels

        rep = import_labels(dataset, file, fmt.value if fmt else None, dry_run=dry_run, from_name=from_name, strict=strict)
        typer.echo(json.dumps(rep.to_dict(), indent=2) if as_json else rep.summary())
        items_not_imported(rep.problems, "entries", rep.report_path)

    @labels.command("set")
    @friendly
    def set_(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        pointing: Annotated[str, typer.Option("--pointing", help="true | false")],
        where: Annotated[Optional[str], typer.Option("--where", "-w", help=WHERE_HELP)] = None,
        all_: Annotated[bool, typer.Option("--all", help="Every sample.")] = False,
        dry_run: Annotated[bool, typer.Option("--dry-run", help="Count; write nothing.")] = False,
    ):
        """Set the pointing label of the selected samples (they join H)."""
        from ..curation.labels import set_labels

        typer.echo(set_labels(dataset, _where(where, all_), _bool(pointing), dry_run=dry_run).summary())

    @labels.command("unset")
    @friendly
    def unset(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        where: Annotated[Optional[str], typer.Option("--where", "-w", help=WHERE_HELP)] = None,
        all_: Annotated[bool, typer.Option("--all", help="Every sample.")] = False,
        dry_run: Annotated[bool, typer.Option("--dry-run", help="Count; write nothing.")] = False,
    ):
        """Remove the pointing label of the selected samples (they leave H)."""
        from ..curation.labels import set_labels

        typer.echo(set_labels(dataset, _where(where, all_), None, dry_run=dry_run).summary())

    @app.command()
    @friendly
    def crops(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        name: Annotated[str, typer.Option("--name", "-n", help="View name: DATASET/views/<name>.parquet.")] = "arm-crops",
        masks: Annotated[Optional[Path], typer.Option("--masks", help="Folder of predicted masks (default: the mask column).")] = None,
        margin: Annotated[float, typer.Option(help="Added on each side, as a fraction of the box's width / height.")] = 0.15,
        square: Annotated[bool, typer.Option("--square/--no-square", help="Grow the box to a square.")] = False,
        empty: Annotated[Empty, typer.Option(help="Samples whose mask has no arm: skip (left out) or full (whole image).")] = Empty.skip,
        where: Annotated[Optional[str], typer.Option("--where", "-w", help=WHERE_HELP)] = None,
        all_samples: Annotated[bool, typer.Option("--all-samples", help="Not only H samples.")] = False,
        overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing view of that name.")] = False,
    ):
        """Crop boxes around the arm mask of each H image, as a view that training code reads (no copies)."""
        from ..curation.crops import CropConfig, build_crops

        cfg = CropConfig(margin=margin, square=square, empty=empty.value)  # type: ignore[arg-type]
        rep = build_crops(dataset, name, masks=masks, where=where, config=cfg, h_only=not all_samples, overwrite=overwrite)
        typer.echo(rep.summary())
