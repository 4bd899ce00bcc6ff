"""The one sample-selection syntax, shared by every command that takes ``--where``.

A query is a pandas expression (``DataFrame.query``, python engine) over the columns of
samples.parquet plus three derived booleans ``S``, ``H``, ``P`` (set membership,
docs/CONVENTIONS.md). Examples::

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


# A query selects; it never writes or runs code. pandas evaluates attribute access and method calls, so the
# parsed expression is checked against an allow-list of syntax before pandas sees it: anything not
# listed here is refused.
FUNCTIONS = frozenset({"has_tag", "abs"})  # called by name: has_tag(...), abs(...)
METHODS = frozenset({"isin", "between", "isna", "notna", "isnull", "notnull", "abs"})  # column.method(...)
STR_METHODS = frozenset({"contains", "startswith", "endswith", "match", "fullmatch", "len", "lower", "upper",
                         "strip"})  # column.str.method(...)
# the ast node types a query may be made of (names, so that the module needs no ast import)
_SYNTAX = frozenset({
    "Expression", "BoolOp", "UnaryOp", "BinOp", "Compare", "Name", "Constant", "List", "Tuple", "Load",
    "And", "Or", "Not", "Invert", "USub", "UAdd",  # and or not ~ - +
    "BitAnd", "BitOr", "BitXor",  # & | ^ (pandas' element-wise and / or)
    "Add", "Sub", "Mult", "Div", "FloorDiv", "Mod", "Pow",
    "Eq", "NotEq", "Lt", "LtE", "Gt", "GtE", "In", "NotIn",
})


class _Refused(Exception):
    """One part of a --where expression outside the allowed syntax (the message names it)."""


def _backticks_to_names(where: str) -> str:
    """Each back-quoted column name (pandas' quoting of odd names) -> a plain name; string literals left alone."""
    out, i, n, quote = [], 0, 0, ""
    while i < len(where):
        ch = where[i]
        if quote:
            out.append(ch)
            if ch == "\\" and i + 1 < len(where):
                out.append(where[i + 1])
                i += 1
            elif ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
            out.append(ch)
        elif ch == "`":
            end = where.find("`", i + 1)
            if end < 0:
                raise _Refused("an unclosed ` quote")
            out.append(f"backtick_quoted_{n}")
            n, i = n + 1, end
        else:
            out.append(ch)
        i += 1
    return "".join(out)


def _describe(node) -> str:
    import ast

    if isinstance(node, ast.Attribute):
        return f".{node.attr}"
    if isinstance(node, ast.Lambda):
        return "lambda"
    if isinstance(node, ast.MatMult):
        return "'@' (local variables)"
    text = type(node).__name__
    return {"Subscript": "indexing [...]", "Starred": "*", "Dict": "a dict", "IfExp": "if ... else",
            "NamedExpr": ":=", "JoinedStr": "an f-string", "ListComp": "a comprehension",
            "GeneratorExp": "a comprehension", "SetComp": "a comprehension", "Set": "a set {...}"}.get(text, text)


def _check_node(node) -> None:
    """Raise :class:`_Refused` for the first part of ``node`` (an ast node) outside the allowed syntax."""
    import ast

    if isinstance(node, ast.Call):
        func = node.func
        if isinstance(func, ast.Name):
            if func.id not in FUNCTIONS:
                raise _Refused(f"calling {func.id!r}")
        elif isinstance(func, ast.Attribute):
            recv = func.value
            if isinstance(recv, ast.Attribute) and recv.attr == "str":
                if func.attr not in STR_METHODS:
                    raise _Refused(f".str.{func.attr}(...)")
                recv = recv.value
            elif func.attr not in METHODS:
                raise _Refused(f".{func.attr}(...)")
            _check_node(recv)
        else:
            raise _Refused(f"calling {_describe(func)}")
        for arg in node.args:
            _check_node(arg)
        for kw in node.keywords:
            if kw.arg is None:
                raise _Refused("**")
            _check_node(kw.value)
        return
    if type(node).__name__ not in _SYNTAX:
        raise _Refused(_describe(node))
    if isinstance(node, ast.Name) and node.id.startswith("__"):
        raise _Refused(f"the name {node.id!r}")
    if isinstance(node, ast.Constant) and not isinstance(node.value, (str, int, float, bool, type(None))):
        raise _Refused(f"the constant {node.value!r}")
    for child in ast.iter_child_nodes(node):
        _check_node(child)


def _check_safe(where: str) -> None:
    """Refuse ``where`` unless it is made only of column names, literals, lists, comparisons, boolean and
    arithmetic operators, and calls of :data:`FUNCTIONS`, ``column.``:data:`METHODS` and
    ``column.str.``:data:`STR_METHODS`."""
    import ast

    allowed = ", ".join(["column names, literals, lists, comparisons, and/or/not, arithmetic",
                         *(f"{f}(...)" for f in sorted(FUNCTIONS)), *(f".{m}()" for m in sorted(METHODS)),
                         *(f".str.{m}()" for m in sorted(STR_METHODS))])
    try:
        tree = ast.parse(_backticks_to_names(where).strip(), mode="eval")
        _check_node(tree)
    except SyntaxError as err:
        if "@" in where:
            raise PointdataError(f"--where expression {where!r}: '@' (local variables) is not allowed") from None
        raise PointdataError(f"bad --where expression {where!r}: SyntaxError: {err.msg}") from None
    except _Refused as err:
        raise PointdataError(f"--where expression {where!r}: {err} is not allowed (a query selects rows; it "
                             f"cannot write files or run functions; allowed: {allowed})") from None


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
