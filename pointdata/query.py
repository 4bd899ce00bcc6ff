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
list column). Nullable boolean columns (``pointing``, ``quasi_static``) follow three-valued
logic and a null never selects a row: ``quasi_static`` and ``not quasi_static`` both leave out
samples where it is null (select those with ``quasi_static.isna()``). The full syntax, with
examples per command: docs/query.md.

Commands that change samples call :func:`select` with ``require=True``: a query that selects
nothing is an error (:class:`EmptySelection`) naming the values it compared against that do not
occur and the nearest ones that do.
"""

from __future__ import annotations

import difflib

import numpy as np
import pandas as pd

from .dataset.reader import sets
from .errors import PointdataError


class EmptySelection(PointdataError):
    """A --where query that selects no sample where some were needed."""


def _nullable_booleans(frame: pd.DataFrame) -> pd.DataFrame:
    """Object columns holding only booleans and nulls (parquet's nullable bool) -> pandas' ``boolean``.

    pandas cannot mask with an object column that holds None; ``boolean`` gives Kleene logic and
    a row whose result is null is not selected.
    """
    out = {}
    for c in frame.columns:
        col = frame[c]
        if col.dtype != object:
            continue
        nn = col[col.notna()]
        if len(nn) == 0 or not isinstance(nn.iloc[0], (bool, np.bool_)):
            continue
        if nn.map(lambda v: isinstance(v, (bool, np.bool_))).all():
            out[c] = col.astype("boolean")
    return frame.assign(**out) if out else frame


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


def select(samples: pd.DataFrame, where: str | None, *, require: bool = False) -> pd.DataFrame:
    """Rows of ``samples`` matching ``where`` (all rows when None or empty). Index preserved.

    ``require``: raise :class:`EmptySelection` (saying which compared values do not occur, and the
    nearest that do) when ``where`` selects nothing.
    """
    if not where or not where.strip():
        if require and samples.empty:
            raise EmptySelection("the dataset has no samples")
        return samples
    _check_safe(where)
    frame = pd.concat([samples, sets(samples)], axis=1) if "S" not in samples else samples
    frame = _nullable_booleans(frame)
    try:
        picked = frame.query(where, engine="python", resolvers=(_functions(frame),))
    except Exception as err:  # pandas raises many types for a bad expression
        cols = ", ".join(list(samples.columns) + ["S", "H", "P"])
        raise PointdataError(f"bad --where expression {where!r}: {type(err).__name__}: {err} (columns: {cols})") from err
    if not isinstance(picked, pd.DataFrame):
        raise PointdataError(f"--where expression {where!r} did not give a row filter")
    if require and picked.empty:
        raise EmptySelection(f"--where {where!r} selects none of the {len(samples)} samples"
                             + "".join(f"; {h}" for h in explain_empty(samples, where)))
    return samples.loc[picked.index]


def _literals(node) -> list[str]:
    import ast

    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, (ast.List, ast.Tuple, ast.Set)):
        return [v for e in node.elts for v in _literals(e)]
    return []


def nearest(value: str, known: list[str], n: int = 3) -> list[str]:
    """Up to ``n`` of ``known`` closest to ``value``: those containing it (or contained in it, any case) first,
    then by similarity."""
    low = value.lower()
    near = [k for k in known if low in k.lower() or k.lower() in low]
    near += [k for k in difflib.get_close_matches(value, known, n=n, cutoff=0.5) if k not in near]
    return near[:n]


def explain_empty(samples: pd.DataFrame, where: str) -> list[str]:
    """Why ``where`` may select nothing: each string it compares a column with (``col == 'x'``,
    ``col in [...]``) or names in ``has_tag(...)`` that no sample has, with the nearest values that occur."""
    import ast

    try:
        tree = ast.parse(where, mode="eval")
    except SyntaxError:
        return []
    hints: list[str] = []
    tags: list[str] | None = None
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare) and isinstance(node.left, ast.Name) and node.left.id in samples:
            col = node.left.id
            wanted = [v for c in node.comparators for v in _literals(c)]
            if not wanted or samples[col].dtype == bool:
                continue
            known = sorted({str(v) for v in samples[col].dropna().unique().tolist()})
            for v in wanted:
                if v not in known:
                    near = nearest(v, known)
                    hints.append(f"no sample has {col} {v!r}" + (f" (nearest: {', '.join(near)})" if near else
                                 f" ({col} values: {', '.join(known[:8])}{', ...' if len(known) > 8 else ''})"))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "has_tag":
            if tags is None:
                tags = sorted({str(t) for v in samples.get("tags", pd.Series(dtype=object))
                               if isinstance(v, (list, tuple, np.ndarray)) for t in v})
            for a in node.args:
                for v in _literals(a):
                    if v not in tags:
                        near = nearest(v, tags)
                        hints.append(f"no sample has tag {v!r}" + (f" (nearest: {', '.join(near)})" if near else
                                     (f" (tags: {', '.join(tags[:8])}{', ...' if len(tags) > 8 else ''})" if tags
                                      else " (no sample has any tag)")))
    return hints
