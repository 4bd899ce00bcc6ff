"""The one sample-selection syntax, shared by every command that takes ``--where``.

A query is a pandas expression (``DataFrame.query``, python engine) over the columns of
samples.parquet plus three derived booleans ``S``, ``H``, ``P`` (set membership,
CONVENTIONS.md). Examples::

    P and participant in ['P01', 'P02']
    session == 'demo-P01' and label_ok and abs(yaw_deg) < 90
    S and not P
    environment.str.startswith('lab')
    has_tag('gloves') and not has_tag('outdoor', 'sitting')

``has_tag(name, ...)`` is true for samples carrying any of the given tags (the ``tags``
list column). The full syntax, with examples per command: docs/query.md.
"""

from __future__ import annotations

import pandas as pd

from .dataset.reader import sets
from .errors import PointdataError


def _functions(frame: pd.DataFrame) -> dict:
    """Functions a query may call, bound to ``frame``: ``has_tag(name, ...)``."""
    tags = frame["tags"] if "tags" in frame else pd.Series([()] * len(frame), index=frame.index, dtype=object)

    def has_tag(*names: str) -> pd.Series:
        want = set(names)
        return tags.map(lambda t: t is not None and not isinstance(t, float) and not want.isdisjoint(t)).astype(bool)

    return {"has_tag": has_tag}


# A query selects; it never writes. pandas evaluates method calls, so calls that write files or run
# arbitrary code, private attributes and local-variable references are refused before evaluation.
_REFUSED_METHODS = frozenset({"apply", "applymap", "map", "pipe", "transform", "agg", "aggregate", "eval", "query"})


def _check_safe(where: str) -> None:
    import ast

    try:
        tree = ast.parse(where.replace("@", ""), mode="eval")
    except SyntaxError:
        return  # pandas reports the syntax error with its own message
    if "@" in where:
        raise PointdataError(f"--where expression {where!r}: '@' (local variables) is not allowed")
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and (node.attr.startswith("_") or node.attr.startswith("to_")
                                                or node.attr in _REFUSED_METHODS):
            raise PointdataError(f"--where expression {where!r}: .{node.attr} is not allowed (a query selects rows; "
                                 "it cannot write files or run functions)")
        if isinstance(node, ast.Lambda):
            raise PointdataError(f"--where expression {where!r}: lambda is not allowed")


def select(samples: pd.DataFrame, where: str | None) -> pd.DataFrame:
    """Rows of ``samples`` matching ``where`` (all rows when None or empty). Index preserved."""
    if not where or not where.strip():
        return samples
    _check_safe(where)
    frame = pd.concat([samples, sets(samples)], axis=1) if "S" not in samples else samples
    try:
        picked = frame.query(where, engine="python", resolvers=(_functions(frame),))
    except Exception as err:  # pandas raises many types for a bad expression
        cols = ", ".join(list(samples.columns) + ["S", "H", "P"])
        raise PointdataError(f"bad --where expression {where!r}: {type(err).__name__}: {err} (columns: {cols})") from err
    if not isinstance(picked, pd.DataFrame):
        raise PointdataError(f"--where expression {where!r} did not give a row filter")
    return samples.loc[picked.index]
