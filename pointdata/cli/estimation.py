"""predict-masks, predict, study: argument parsing only; the work is in pointdata.estimation."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import friendly


def register(app: typer.Typer) -> None:
    @app.command("predict-masks")
    @friendly
    def predict_masks_cmd(
        run_s: Annotated[Path, typer.Argument(help="A trained segmentation run (pointdata train).")],
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        where: Annotated[Optional[str], typer.Option(help="Sample query (pointdata.query); default: every sample.")] = None,
        force: Annotated[bool, typer.Option("--force", help="Recompute (and replace another run's masks).")] = False,
        checkpoint: Annotated[str, typer.Option(help="best | last | a .pt file of the run.")] = "best",
        device: Annotated[Optional[str], typer.Option(help="torch device (default: cuda when present).")] = None,
    ):
        """Store PointingNet-S masks beside the annotated ones (masks-predicted/, column mask_predicted)."""
        from ..estimation.predict_masks import predict_masks

        typer.echo(predict_masks(run_s, dataset, where=where, force=force, checkpoint=checkpoint, device=device,
                                 progress=True).summary())

    @app.command("predict")
    @friendly
    def predict_cmd(
        run_s: Annotated[Path, typer.Argument(help="Segmentation run (PointingNet-S).")],
        run_h: Annotated[Path, typer.Argument(help="Recognition run.")],
        run_e: Annotated[Path, typer.Argument(help="Estimation run (PointingNet-E).")],
        source: Annotated[Path, typer.Argument(metavar="INPUT", help="Video file, image folder, session folder or dataset.")],
        out: Annotated[Path, typer.Option("--out", help="Output table (.parquet; a .json with fps and the score beside it).")],
        camera_height: Annotated[Optional[float], typer.Option(help="Camera height above the floor, m: adds the floor target.")] = None,
        where: Annotated[Optional[str], typer.Option(help="Dataset input: sample query.")] = None,
        depth_provider: Annotated[Optional[str], typer.Option(help="Depth for E runs that read D, where the input has none stored.")] = None,
        repo: Annotated[Optional[Path], typer.Option(help="midas: local repository.")] = None,
        model: Annotated[Optional[str], typer.Option(help="midas: hub entry point.")] = None,
        weights: Annotated[Optional[Path], typer.Option(help="midas: weights file.")] = None,
        model_dir: Annotated[Optional[Path], typer.Option(help="depth-anything: model folder.")] = None,
        device: Annotated[Optional[str], typer.Option(help="torch device.")] = None,
        rrd: Annotated[Optional[Path], typer.Option(help="Also log predictions (and truth) to this Rerun .rrd file.")] = None,
        overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace OUT.")] = False,
    ):
        """Per frame: S -> arm crop -> recognition -> (if pointing) E -> floor target; rows for every frame."""
        from ..estimation.pipeline import predict_pipeline

        res = predict_pipeline(run_s, run_h, run_e, source, out=out, camera_height_m=camera_height, where=where,
                               depth_provider=depth_provider, depth_options={"repo": repo, "model": model,
                                                                             "weights": weights, "model_dir": model_dir},
                               device=device, overwrite=overwrite, rrd=rrd, progress=True)
        typer.echo(res.summary())

    @app.command("study")
    @friendly
    def study_cmd(
        s_recipe: Annotated[Path, typer.Argument(help="Segmentation recipe (PointingNet-S).")],
        e_recipe: Annotated[Path, typer.Argument(help="Estimation recipe reading predicted masks (inputs I+B or C).")],
        dataset: Annotated[Path, typer.Option("--dataset", help="Dataset folder.")],
        split: Annotated[str, typer.Option("--split", help="Split name.")],
        ns: Annotated[str, typer.Option("--ns", help="Comma-separated N_s (0 = all S samples of the train side).")],
        np_: Annotated[str, typer.Option("--np", help="Comma-separated N_p (0 = all P samples of the train side).")],
        out: Annotated[Path, typer.Option("--out", help="Output folder (new).")],
        seed: Annotated[int, typer.Option(help="Seed of the subsets.")] = 0,
    ):
        """Data-size study (paper Figures 15-17): N_s x N_p grid of S + E trainings, heatmaps of the E errors."""
        from ..estimation.study import run_study

        def ints(s: str, what: str) -> list[int]:
            try:
                return [int(x) for x in s.split(",") if x.strip()]
            except ValueError:
                from ._common import fail

                fail(f"[{what}]: expected comma-separated integers, got {s!r}")

        t = run_study(s_recipe, e_recipe, dataset, split, ns=ints(ns, "--ns"), np_=ints(np_, "--np"), out=out, seed=seed,
                      progress=True)
        typer.echo(t[["n_s", "n_p", "position_rmse_mm", "yaw_mae_deg", "pitch_mae_deg"]].to_string(index=False))
        typer.echo(f"wrote {out}/study.csv, study.json, heatmap_yaw.png, heatmap_pitch.png, heatmap_position.png")
