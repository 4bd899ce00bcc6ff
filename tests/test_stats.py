"""pointdata stats: set / group counts, H balance, coverage of the paper's ranges, the figure, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.curation.stats import StatsError, compute_stats, plot_stats
from pointdata.dataset import read_samples
from pointdata.dataset.schema import SAMPLES_FILE
from pointdata.dataset.writer import write_samples
from tests.factories import make_dataset, synthetic_samples


def _table() -> pd.DataFrame:
    df = synthetic_samples(200, participants=4, seed=3)
    df["pitch_deg"] = np.linspace(-40, 40, len(df))
    df["mask"] = [f"m{i}.png" if i % 4 == 0 else None for i in range(len(df))]
    df["pointing"] = [None if i % 2 else bool(i % 3 == 0) for i in range(len(df))]
    df["tags"] = [["gloves"] if i % 10 == 0 else (["gloves", "outdoor"] if i % 10 == 1 else []) for i in range(len(df))]
    return df


def test_sets_balance_and_groups():
    df = _table()
    st = compute_stats(df, by="participant")
    h = df["pointing"].notna()
    assert st.sets == {"S": 50, "H": int(h.sum()), "P": int(df["label_ok"].sum())}
    assert st.balance["pointing"] == int(df.loc[h, "pointing"].astype(bool).sum())
    assert st.balance["pointing"] + st.balance["not_pointing"] == st.sets["H"]
    assert [g.group for g in st.groups] == sorted(df["participant"].unique())
    assert sum(g.samples for g in st.groups) == 200 and sum(g.P for g in st.groups) == st.sets["P"]
    p01 = next(g for g in st.groups if g.group == "P01")
    assert p01.samples == int((df["participant"] == "P01").sum())


def test_by_tag_counts_a_sample_once_per_tag():
    st = compute_stats(_table(), by="tag")
    groups = {g.group: g.samples for g in st.groups}
    assert groups == {"gloves": 40, "outdoor": 20, "(untagged)": 160}
    assert st.tags["gloves"] == 40 and st.tags["occlusion"] == 0


def test_by_set():
    st = compute_stats(_table(), by="set")
    g = {x.group: x for x in st.groups}
    assert g["S"].samples == 50 and g["S"].S == 50 and g["H"].H == g["H"].samples
    with pytest.raises(StatsError, match="unknown --by"):
        compute_stats(_table(), by="colour")


def test_coverage_of_the_papers_ranges():
    df = _table()
    st = compute_stats(df)
    cov = {c.label: c for c in st.coverage}
    p = df[df["label_ok"]]
    d, y = p["distance_m"].astype(float), p["yaw_deg"].astype(float)
    assert cov["distance_m"].inside == int(((d >= 0.5) & (d <= 5)).sum())
    assert cov["yaw_deg"].fraction == pytest.approx(((y >= -125) & (y <= 125)).mean())
    assert cov["distance and yaw"].inside == int(((d >= 0.5) & (d <= 5) & (y >= -125) & (y <= 125)).sum())
    assert cov["distance_m"].gaps == []  # uniform over [0.4, 5.5]: every 0.5 m bin holds samples
    # a recording that never went beyond 2 m leaves the far bins empty
    near = df.assign(distance_m=np.linspace(0.6, 1.9, len(df)))
    gaps = {c.label: c.gaps for c in compute_stats(near).coverage}["distance_m"]
    assert gaps == [(2.0, 2.5), (2.5, 3.0), (3.0, 3.5), (3.5, 4.0), (4.0, 4.5), (4.5, 5.0)]
    hist = st.histograms["yaw_deg"]
    assert sum(hist["counts"]) == st.sets["P"] and len(hist["edges"]) == len(hist["counts"]) + 1


def test_figure(tmp_path):
    out = plot_stats(_table(), tmp_path / "stats.png")
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > 400 and img.shape[1] > 600


def test_empty_selection_does_not_crash(tmp_path):
    st = compute_stats(_table().iloc[:0], by="tag")
    assert st.samples == 0 and st.coverage[0].n == 0
    assert "0 samples" in st.format()
    plot_stats(_table().iloc[:0], tmp_path / "e.png")


@pytest.fixture(scope="module")
def ds(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("stats")
    ds = make_dataset(root, {"a": {"participant": "P01", "seconds": 0.3},
                             "b": {"participant": "P02", "seconds": 0.3, "seed": 1, "tags": ("gloves",)}})
    df = read_samples(ds)
    df["pointing"] = [bool(i % 2) for i in range(len(df))]
    write_samples(ds / SAMPLES_FILE, df)
    return ds


def test_cli_stats(ds, tmp_path):
    r = CliRunner()
    png = tmp_path / "s.png"
    res = r.invoke(app, ["stats", str(ds), "--by", "participant", "--png", str(png)])
    assert res.exit_code == 0, res.output
    assert "P01" in res.output and "P02" in res.output and "coverage" in res.output
    # the figure is the data: 11 x 7.5 in at 110 dpi, histogram bars in the top-left (distance) panel, and
    # none there for a selection without P samples
    img = cv2.imread(str(png))
    assert img is not None and img.shape == (825, 1210, 3)

    def bar_pixels(image) -> int:
        panel = image[: image.shape[0] // 2, : image.shape[1] // 2].astype(int)
        return int((panel[..., 0] - panel[..., 2] > 60).sum())  # the bars' blue (#4c72b0, under the range's tint)

    assert bar_pixels(img) > 500
    res = r.invoke(app, ["stats", str(ds), "--where", "not P", "--png", str(tmp_path / "none.png")])
    assert res.exit_code == 0, res.output
    assert bar_pixels(cv2.imread(str(tmp_path / "none.png"))) == 0
    res = r.invoke(app, ["stats", str(ds), "--json", "--where", "has_tag('gloves')", "--by", "tag"])
    data = json.loads(res.output)
    n_b = int((read_samples(ds)["session"] == "b").sum())
    assert data["samples"] == n_b and data["groups"][0]["group"] == "gloves"
    res = r.invoke(app, ["stats", str(ds), "--by", "nope"])
    assert res.exit_code == 2 and "'nope' is not one of" in res.output  # a usage error, as typer makes it
    res = r.invoke(app, ["stats", str(tmp_path / "none")])
    assert res.exit_code == 1 and "error:" in res.output
