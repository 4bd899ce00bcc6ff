"""stats: argument parsing only; the work is in pointdata.curation.stats."""

from __future__ import annotations

import json
import math
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import friendly


class By(str, Enum):
    """``--by``: the groups of the counts (pointdata.curation.stats.BY)."""

    participant = "participant"
    environment = "environment"
    session = "session"
    tag = "tag"
    set = "set"


def _nan_to_none(obj):
    if isinstance(obj, float) and math.isnan(obj):
        return None
    if isinstance(obj, dict):
        return {k: _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_nan_to_none(v) for v in obj]
    return obj


def register(app: typer.Typer) -> None:
    @app.command()
    @friendly
    def stats(
        dataset: Annotated[Path, typer.Argument(help="Dataset folder.")],
        by: Annotated[Optional[By], typer.Option("--by", help="Count per group of this kind.")] = None,
        where: Annotated[Optional[str], typer.Option("--where", "-w", help="Sample selection (docs/query.md).")] = None,
        png: Annotated[Optional[Path], typer.Option("--png", help="Write the histogram figure here.")] = None,
        as_json: Annotated[bool, typer.Option("--json", help="Print JSON (NaN as null).")] = False,
        min_per_bin: Annotated[int, typer.Option(help="Coverage: bins of the paper's ranges with fewer P samples are gaps.")] = 1,
    ):
        """Counts per set (S/H/P) and group, H balance, and P coverage of the paper's ranges."""
        from ..curation.stats import compute_stats, plot_stats
        from ..dataset.reader import Dataset
        from ..query import select

        ds = Dataset.open(dataset)
        df = select(ds.samples, where)
        st = compute_stats(df, by=by.value if by else None, where=where, min_per_bin=min_per_bin)
        if png is not None:
            plot_stats(df, png, stats=st, title=f"{dataset.name}: {st.samples} samples" + (f" ({where})" if where else ""))
        if as_json:
            typer.echo(json.dumps(_nan_to_none(st.to_dict()), indent=2))
        else:
            typer.echo(st.format())
            if png is not None:
                typer.echo(f"\nfigure: {png}")
