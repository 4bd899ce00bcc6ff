"""baseline skeleton: MediaPipe forearm / index-finger directions as predictions.parquet (Table 5)."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Annotated

import typer

from ._common import Side, friendly


def register(app: typer.Typer) -> None:
    group = typer.Typer(help="Reference baselines (run in their own environments: ./run.sh baselines).",
                        no_args_is_help=True)
    app.add_typer(group, name="baseline")

    @group.command("skeleton")
    @friendly
    def skeleton(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        split: Annotated[str, typer.Option(help="Split name.")],
        out: Annotated[Path, typer.Option("--out", "-o", help="Folder: <method>/predictions.parquet, landmarks.json, baseline.json.")],
        side: Annotated[Side, typer.Option(help="Side of the split: train, val or test.")] = Side.test,
    ):
        """MediaPipe 0.10.21 pose + hand landmarks -> forearm and index-finger directions per P sample."""
        side = side.value
        from tqdm.auto import tqdm

        from ..baselines.skeleton import baselines_python, skeleton_baseline

        baselines_python()  # the environment first: a clear error before reading anything
        cmd = " ".join(["pointdata baseline skeleton", shlex.quote(str(dataset)), "--split", shlex.quote(split),
                        "--side", shlex.quote(side), "--out", shlex.quote(str(out))])
        with tqdm(unit="image", desc="mediapipe", disable=None) as bar:
            rep = skeleton_baseline(dataset, split, out, side=side, progress=bar.update, command=cmd)
        typer.echo(rep.text())
        if not rep.evaluations:  # this install has no `pointdata evaluate`: say how to score them
            for m, path in rep.predictions.items():
                typer.echo(f"score with: pointdata evaluate --predictions {path} --dataset {dataset} --split {split} "
                           f"--side {side} --out {out / m}")
