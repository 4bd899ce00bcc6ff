"""--where is checked against an allow-list of syntax: every documented query runs, every bypass is refused."""

from __future__ import annotations

import os

import numpy as np
import pytest

from pointdata.errors import PointdataError
from pointdata.query import select
from tests.factories import synthetic_samples


@pytest.fixture()
def df():
    d = synthetic_samples(40)
    d["x_m"] = np.linspace(-1, 1, len(d))
    d["my column"] = np.arange(len(d))
    d["tags"] = [["gloves"] if i % 4 == 0 else [] for i in range(len(d))]
    return d


# the queries of docs/query.md and the README, with what they must select
ALLOWED = {
    "P and participant in ['P01', 'P02'] and abs(yaw_deg) < 90":
        lambda d: d.label_ok & d.participant.isin(["P01", "P02"]) & (d.yaw_deg.abs() < 90),
    "participant == 'P03' or frame_index >= 30": lambda d: (d.participant == "P03") | (d.frame_index >= 30),
    "environment not in ['env-1'] and not P": lambda d: (d.environment != "env-1") & ~d.label_ok,
    "0.5 <= distance_m <= 5": lambda d: (d.distance_m >= 0.5) & (d.distance_m <= 5),
    "distance_m.between(0.5, 5, inclusive='left')": lambda d: (d.distance_m >= 0.5) & (d.distance_m < 5),
    "environment.str.startswith('env-1') | sample_id.str.contains('P02', regex=False)":
        lambda d: d.environment.str.startswith("env-1") | d.sample_id.str.contains("P02"),
    "sample_id.str.lower().str.endswith('7')": lambda d: d.sample_id.str.endswith("7"),
    "mask.isna() & label_issue.isnull()": lambda d: d["mask"].isna() & d.label_issue.isna(),
    "has_tag('gloves') and not has_tag('outdoor', 'sitting')": lambda d: d.frame_index % 4 == 0,
    "tags.str.len() == 0": lambda d: d.frame_index % 4 != 0,
    "frame_index % 10 == 0": lambda d: d.frame_index % 10 == 0,
    "`my column` > 3 and -x_m ** 2 < -0.25": lambda d: (d["my column"] > 3) & (d.x_m ** 2 > 0.25),
    "participant.isin(['P01']) and x_m.abs() > 0.5": lambda d: (d.participant == "P01") & (d.x_m.abs() > 0.5),
    "sample_id == 'a@b `c`'": lambda d: d.sample_id == "a@b `c`",  # '@' and back-quotes inside a string
}


@pytest.mark.parametrize("query", list(ALLOWED))
def test_documented_queries_run(df, query):
    want = ALLOWED[query](df)
    assert list(select(df, query).index) == list(df.index[want.to_numpy(bool)])


BYPASSES = [
    ("x_m.values.tofile('{out}')", ".tofile(...)"),  # the reported one: wrote a file
    ("x_m.values.tofile('{out}') == 0 or P", ".tofile(...)"),
    ("`x_m`.values.tofile('{out}')", ".tofile(...)"),  # hidden behind pandas' back-quotes
    ("x_m.abs().values.tofile('{out}')", ".tofile(...)"),
    ("sample_id.str.contains('a').values.tofile('{out}')", ".tofile(...)"),
    ("sample_id.to_csv('{out}') == 1", ".to_csv(...)"),
    ("x_m.values.dump('{out}')", ".dump(...)"),
    ("yaw_deg.__class__ == 1", ".__class__"),
    ("x_m.values == 1", ".values"),  # an attribute chain, not a call of an allowed method
    ("sample_id.str.__class__", ".__class__"),
    ("sample_id.str.cat(sep='{out}') == 1", ".str.cat(...)"),
    ("yaw_deg > @limit", "'@' (local variables)"),
    ("@locals()", "'@' (local variables)"),
    ("x_m @ x_m", "'@' (local variables)"),
    ("tags.apply(lambda t: 1) == 1", ".apply(...)"),
    ("(lambda: 1)() == 1", "calling lambda"),
    ("open('{out}', 'w')", "calling 'open'"),
    ("__import__('os').system('touch {out}')", ".system(...)"),
    ("abs(__import__('os')) == 1", "calling '__import__'"),
    ("eval('1') == 1", "calling 'eval'"),
    ("getattr(x_m, 'values') == 1", "calling 'getattr'"),
    ("__builtins__ == 1", "the name '__builtins__'"),
    ("x_m[0] == 1", "indexing [...]"),
    ("sample_id.str.contains(**{{'pat': 'a'}})", "**"),
    ("[open('{out}') for _ in [1]]", "a comprehension"),
    ("f'{{x_m}}' == 'a'", "an f-string"),
    ("(y := 1) == 1", ":="),
    ("x_m if P else 1", "if ... else"),
    ("`x_m > 1", "an unclosed ` quote"),
]


@pytest.mark.parametrize("query,part", BYPASSES)
def test_bypasses_are_refused_before_pandas_sees_them(df, tmp_path, query, part):
    out = tmp_path / "out.bin"
    q = query.format(out=out)
    with pytest.raises(PointdataError, match="is not allowed") as err:
        select(df, q)
    assert f": {part} is not allowed" in str(err.value)
    assert not out.exists() and os.listdir(tmp_path) == []


def test_a_syntax_error_is_a_bad_expression(df):
    with pytest.raises(PointdataError, match=r"bad --where expression 'frame_index >': SyntaxError"):
        select(df, "frame_index >")
