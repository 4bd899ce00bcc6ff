"""The one sample-selection syntax, shared by every command that takes ``--where``.

A query is a pandas expression (``DataFrame.query``, python engine) over the columns of
samples.parquet plus three derived booleans ``S``, ``H``, ``P`` (set membership,
CONVENTIONS.md). Examples::

    P and participant in ['P01', 'P02']
    session == 'demo-P01' and label_ok and abs(yaw_deg) < 90
    S and not P
    environment.str.startswith('lab')
"""

from __future__ import annotations

import pandas as pd

from .dataset.reader import sets
from .errors import PointdataError


def select(samples: pd.DataFrame, where: str | None) -> pd.DataFrame:
    """Rows of ``samples`` matching ``where`` (all rows when None or empty). Index preserved."""
    if not where or not where.strip():
        return samples
    frame = pd.concat([samples, sets(samples)], axis=1) if "S" not in samples else samples
    try:
        picked = frame.query(where, engine="python")
    except Exception as err:  # pandas raises many types for a bad expression
        cols = ", ".join(list(samples.columns) + ["S", "H", "P"])
        raise PointdataError(f"bad --where expression {where!r}: {type(err).__name__}: {err} (columns: {cols})") from err
    if not isinstance(picked, pd.DataFrame):
        raise PointdataError(f"--where expression {where!r} did not give a row filter")
    return samples.loc[picked.index]
