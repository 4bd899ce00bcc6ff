"""``pointdata split``: make, check and list group-disjoint splits (argument parsing only).

    pointdata split DATASET --name NAME [options]     make (or update) a split
    pointdata split check DATASET NAME [--images]     the leakage audit (exit 3 on problems)
    pointdata split list DATASET                      the splits of a dataset
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer
from typer.core import TyperGroup

from ._common import EXIT_PROBLEMS, fail, friendly


class _DefaultMake(TyperGroup):
    """``pointdata split DATASET ...`` means ``pointdata split make DATASET ...``."""

    def parse_args(self, ctx, args):  # type: ignore[override]
        if args and args[0] not in self.commands and args[0] not in ("--help", "-h"):
            args = ["make", *args]
        return super().parse_args(ctx, args)


def _csv(value: Optional[str]) -> tuple[str, ...]:
    return tuple(v.strip() for v in (value or "").split(",") if v.strip())


def _print_problems(label: str, problems, by: tuple[str, ...] | list[str], images: bool = False) -> None:
    if not problems:
        keys = ", ".join([k for k in ("participant", "environment") if k in by] + ["session"])
        typer.echo(f"{label}: OK (no {keys} on two sides; no near-duplicate frames"
                   + ("; no look-alike images" if images else "") + ")")
        return
    typer.echo(f"{label}: {len(problems)} problems")
    for p in problems:
        typer.echo(f"  {p}")


def register(app: typer.Typer) -> None:
    split_app = typer.Typer(cls=_DefaultMake, no_args_is_help=True, add_completion=False,
                            help="Participant / environment-disjoint splits and the leakage audit. "
                                 "`pointdata split DATASET --name NAME ...` is short for `pointdata split make DATASET ...`.")
    app.add_typer(split_app, name="split")

    @split_app.command("make")
    @friendly
    def make(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        name: Annotated[str, typer.Option("--name", "-n", help="Split name: writes splits/NAME.parquet and NAME.json.")],
        test_participants: Annotated[Optional[str], typer.Option(help="Comma-separated test participants, e.g. P10,P11,P12.")] = None,
        test_fraction: Annotated[Optional[float], typer.Option(help="Fraction of the groups (participants) for test, chosen with --seed (default 0.25).")] = None,
        val_fraction: Annotated[float, typer.Option(help="Fraction of the groups for validation, disjoint the same way.")] = 0.0,
        by: Annotated[str, typer.Option(help="What must be disjoint: 'participant' or 'participant,environment' (session is always).")] = "participant",
        seed: Annotated[int, typer.Option(help="Seed for choosing groups: same seed, same split, on any machine.")] = 0,
        folds: Annotated[Optional[str], typer.Option(help="Cross-validation over the non-test groups: K folds, or 'loo' (leave one participant out).")] = None,
        test_tags: Annotated[Optional[str], typer.Option(help="Comma-separated edge-case tags (occlusion,gloves,...): test-only subsets; their groups go to test.")] = None,
        where: Annotated[Optional[str], typer.Option(help="Only split the samples matching this query (pointdata's --where syntax).")] = None,
        drop_crossing: Annotated[bool, typer.Option("--drop-crossing", help="With --by participant,environment and no clean cut: leave out the samples that cross.")] = False,
        no_balance: Annotated[bool, typer.Option("--no-balance", help="Balance sample counts only, not S/H/P, pointing, distance and yaw.")] = False,
        rebuild: Annotated[bool, typer.Option("--rebuild", help="Reshuffle an existing split (default: keep existing samples on their side, assign new groups only).")] = False,
        as_json: Annotated[bool, typer.Option("--json", help="Print the split's JSON document.")] = False,
    ):
        """Make (or update) a split where no participant (and, if asked, environment) is on two sides."""
        from ..splits import SplitConfig, make_split
        from ..splits.store import split_json

        k: int | None = None
        loo = False
        if folds is not None:
            if folds.strip().lower() in ("loo", "leave-one-out", "lopo"):
                loo = True
            else:
                try:
                    k = int(folds)
                except ValueError:
                    fail(f"--folds must be a number of folds or 'loo', not {folds!r}")
        cfg = SplitConfig(by=by, test_participants=_csv(test_participants), test_fraction=test_fraction,
                          val_fraction=val_fraction, folds=k, leave_one_out=loo, test_tags=_csv(test_tags),
                          where=where, seed=seed, drop_crossing=drop_crossing, balance=not no_balance)
        from ..splits.check import side_warnings

        res = make_split(dataset, name, cfg, rebuild=rebuild)
        doc = split_json(res)
        if as_json:
            typer.echo(json.dumps(doc, indent=2))
        else:
            typer.echo(res.summary())
            typer.echo(f"wrote {res.paths[0]} and {res.paths[1].name}")
            _print_problems("check", res.problems, res.config.by)
            for w in side_warnings(doc):
                typer.echo(f"warning: {w}")
        if res.problems:
            raise typer.Exit(EXIT_PROBLEMS)

    @split_app.command("check")
    @friendly
    def check(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        name: Annotated[str, typer.Argument(help="Split name.")],
        images: Annotated[bool, typer.Option("--images", help="Also compare perceptual hashes (dHash) of the stored images across sides (reads every image).")] = False,
        near_frames: Annotated[int, typer.Option(help="Flag frames of one session on two sides within this many frames (0: off).")] = 30,
        max_distance: Annotated[int, typer.Option(help="dHash bits (of 64) within which two images count as near-duplicates.")] = 4,
        as_json: Annotated[bool, typer.Option("--json", help="Print problems as JSON.")] = False,
    ):
        """Audit a split for leaks; exit 3 and list the offending groups if any."""
        from ..dataset.validate import problems_json
        from ..splits import check_split, read_split

        problems = check_split(dataset, name, near_frames=near_frames, images=images, max_distance=max_distance)
        if as_json:
            typer.echo(problems_json(problems))
        else:
            from ..splits.check import side_warnings

            try:
                doc = read_split(dataset, name)[1]
                by = doc.get("config", {}).get("by", ["participant"])
            except Exception:  # the problems already say what is wrong with the files
                doc, by = {}, ["participant"]
            _print_problems(f"{dataset} split {name}", problems, by, images)
            for w in side_warnings(doc):
                typer.echo(f"warning: {w}")
        if problems:
            raise typer.Exit(EXIT_PROBLEMS)

    @split_app.command("list")
    @friendly
    def list_(dataset: Annotated[Path, typer.Argument(help="Dataset folder.")]):
        """List the splits of a dataset with their sizes per side."""
        from ..splits import list_splits, read_split

        from ..dataset import DatasetInfo

        DatasetInfo.load(dataset)  # a clear error when it is not a dataset
        names = list_splits(dataset)
        if not names:
            typer.echo(f"{dataset}: no splits")
        from ..splits.check import split_status

        for n in names:
            _, doc = read_split(dataset, n)
            sides = ", ".join(f"{s} {v['samples']}" for s, v in doc["sides"].items() if v["samples"])
            uncovered, gone = split_status(dataset, n)
            stale = [t for t in (f"{uncovered} samples on no side" if uncovered else "",
                                 f"{gone} samples no longer in the dataset" if gone else "") if t]
            typer.echo(f"{n}: by {','.join(doc['config']['by'])}, {sides}" + (f", {len(doc['folds'])} folds" if "folds" in doc else "")
                       + (f"  OUT OF DATE: {'; '.join(stale)} (run `pointdata split {dataset} --name {n}` with its "
                          "arguments to update it)" if stale else ""))
