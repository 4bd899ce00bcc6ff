"""Results that used to be silently wrong in splits and curation: each is now right or an error."""

from __future__ import annotations

import os
import shutil
import stat
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pointdata.dataset.reader import read_samples
from pointdata.errors import PointdataError
from pointdata.ingest import ingest
from pointdata.query import EmptySelection, select
from pointdata.splits import SplitConfig, SplitError, check_split, make_split
from tests.factories import make_dataset, make_session

runner = CliRunner()


def cli(*args):
    from pointdata.cli import app

    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("silent")
    return make_dataset(root, {
        "s-P05-lab-a": {"participant": "P05", "environment": "lab-a", "seed": 5, "seconds": 0.5},
        "s-P05-lab-b": {"participant": "P05", "environment": "lab-b", "seed": 9, "seconds": 0.5},
        "s-P06-lab-b": {"participant": "P06", "environment": "lab-b", "seed": 6, "seconds": 0.5},
        "s-P07-lab-c": {"participant": "P07", "environment": "lab-c", "seed": 8, "seconds": 0.5},
    })


@pytest.fixture
def ds(base, tmp_path) -> Path:
    return Path(shutil.copytree(base, tmp_path / "ds"))


# 1. --by environment alone let a participant onto two folds, and check said OK
def test_by_without_participant_is_refused_and_check_always_audits_participants(ds):
    with pytest.raises(SplitError, match="participants are always kept disjoint"):
        SplitConfig(by="environment")
    r = cli("split", ds, "--name", "f", "--by", "environment", "--folds", "3", "--test-fraction", "0")
    assert r.exit_code == 1 and "participant" in r.output and not (ds / "splits" / "f.json").exists()
    # a split grouped by environment (written by an older pointdata): the audit still finds P05 in two folds
    res = make_split(ds, "f", folds=2, test_fraction=0.0)
    t = res.assignment.copy()
    t["fold"] = np.where(t["sample_id"].str.startswith("s-P05-lab-a"), 0, 1)
    t.loc[t["sample_id"].str.startswith("s-P06"), "fold"] = 0
    res.assignment = t.astype({"fold": "Int32"})
    from pointdata.splits import write_split

    write_split(ds, res)
    leaks = [str(p) for p in check_split(ds, "f") if p.check == "leak"]
    assert any("participant in two folds" in s and "P05" in s for s in leaks), leaks
    # a split file that says it was grouped by environment alone is not passed either
    import json

    js = ds / "splits" / "f.json"
    doc = json.loads(js.read_text())
    doc["config"]["by"] = ["environment"]
    js.write_text(json.dumps(doc))
    assert check_split(ds, "f") and cli("split", "check", ds, "f").exit_code == 3


# 2. a crop view handed out the H label it was built with
def test_crop_view_reads_current_labels_and_refuses_stale_masks(ds):
    from pointdata.curation.crops import CropError, CropView, build_crops
    from pointdata.curation.labels import set_labels

    samples = read_samples(ds)
    masks = ds / "masks"
    sid = samples["sample_id"].iloc[:4]
    rel = []
    for i, s in enumerate(sid):
        m = np.zeros((288, 384), np.uint8)
        m[100:150, 50 + 10 * i:120 + 10 * i] = 255
        p = masks / f"m{i}.png"
        p.parent.mkdir(exist_ok=True)
        cv2.imwrite(str(p), m)
        rel.append(f"masks/m{i}.png")
    samples.loc[samples.index[:4], "mask"] = rel
    samples["pointing"] = pd.Series([True] * 4 + [None] * (len(samples) - 4), dtype=object)
    from pointdata.dataset.writer import write_samples

    write_samples(ds / "samples.parquet", samples)
    build_crops(ds, "arm")
    assert CropView(ds, "arm")[0].pointing is True
    set_labels(ds, f"sample_id == '{sid.iloc[0]}'", False)
    assert CropView(ds, "arm")[0].pointing is False  # the label as it is now, not as it was
    m = np.zeros((288, 384), np.uint8)
    m[10:20, 10:20] = 255
    os.utime(masks / "m1.png", ns=(1, 1))  # a rewritten mask: the view's box for it is wrong
    with pytest.raises(CropError, match="out of date.*--overwrite"):
        CropView(ds, "arm")


# 3. the same recording under two session names went in without a word
def test_the_same_recording_twice_is_refused_and_split_check_finds_it(ds, tmp_path):
    src = make_session(tmp_path, "again", participant="P09", environment="lab-d", seed=5, seconds=0.5)
    with pytest.raises(PointdataError, match="same recording that the dataset already holds as session .s-P05-lab-a.*--allow-duplicate"):
        ingest([src], ds, progress=False)
    ingest([src], ds, progress=False, allow_duplicate=True)
    res = make_split(ds, "m", test_participants=("P09",))
    dup = [p for p in res.problems if p.check == "duplicate"]
    assert dup and "again (test)" in dup[0].items[0] and "s-P05-lab-a (train)" in dup[0].items[0]


# 4. samples added after a split were on no side, and check passed
def test_samples_added_after_a_split_are_reported(ds, tmp_path):
    make_split(ds, "m", test_participants=("P07",))
    assert check_split(ds, "m") == []
    ingest([make_session(tmp_path, "late", participant="P10", seed=21, seconds=0.5)], ds, progress=False)
    probs = [p for p in check_split(ds, "m") if p.check == "uncovered"]
    assert probs and probs[0].count == 15 and probs[0].items == ("late (15)",)
    r = cli("split", "list", ds)
    assert "OUT OF DATE: 15 samples on no side" in r.output
    make_split(ds, "m", test_participants=("P07",))  # the same arguments assign the new samples
    assert check_split(ds, "m") == [] and "OUT OF DATE" not in cli("split", "list", ds).output


# 5. [quality] rejected frames kept their label values
def test_quality_rejected_frames_have_no_label_values(tmp_path):
    d = make_session(tmp_path, "fast", seconds=2.0, seed=1)
    (d / "session.toml").write_text((d / "session.toml").read_text() + "\n[quality]\nmax_speed_m_s = 0.3\n")
    ingest([d], tmp_path / "q", progress=False)
    df = read_samples(tmp_path / "q")
    rejected = df[df["label_issue"].fillna("").str.contains("fast speed")]
    assert len(rejected) and rejected[["x_m", "y_m", "z_m", "yaw_deg", "pitch_deg", "distance_m"]].isna().all().all()
    picked = select(df, "abs(yaw_deg) < 90")
    assert picked["label_ok"].all() and len(picked) == int((df["label_ok"] & (df["yaw_deg"].abs() < 90)).sum())
    # reason codes are fixed, numbers go to label_issue_detail: GROUP BY gives one row per reason
    assert set(rejected["label_issue"]) == {"fast speed"}
    assert rejected["label_issue_detail"].str.match(r"fast speed \d+\.\d\d m/s > 0\.3").all()


# 6. nullable booleans in --where
def test_nullable_booleans_in_where_null_never_selects():
    df = pd.DataFrame({"sample_id": list("abcd"), "label_ok": [True, True, False, False], "mask": None,
                       "pointing": pd.Series([True, None, False, None], dtype=object),
                       "quasi_static": pd.Series([True, False, None, None], dtype=object),
                       "tags": [[], [], [], []]})
    assert select(df, "quasi_static")["sample_id"].tolist() == ["a"]
    assert select(df, "not quasi_static")["sample_id"].tolist() == ["b"]
    assert select(df, "quasi_static.isna()")["sample_id"].tolist() == ["c", "d"]
    assert select(df, "not pointing")["sample_id"].tolist() == ["c"]  # unlabelled is not "not pointing"
    assert select(df, "quasi_static or label_ok")["sample_id"].tolist() == ["a", "b"]


# 7. a side with no P samples passed without a word
def test_a_side_lacking_a_set_is_warned_about():
    from pointdata.splits.check import side_warnings

    doc = {"sides": {"train": {"samples": 90, "S": 0, "H": 3, "P": 80}, "val": {"samples": 6, "S": 6, "H": 0, "P": 0},
                     "test": {"samples": 30, "S": 0, "H": 0, "P": 30}}}
    w = side_warnings(doc)
    assert "val has no P samples (train 80, test 30)" in w
    assert any(s.startswith("train, test have no S") for s in w)
    assert side_warnings({"sides": {"train": {"samples": 5, "P": 5}, "test": {"samples": 5, "P": 5}}}) == []


# 8. empty selections succeeded quietly
def test_empty_selections_are_errors_with_the_nearest_values(ds):
    r = cli("labels", "set", ds, "--where", "participant == 'P5'", "--pointing", "true")
    assert r.exit_code == 1 and "selects none" in r.output and "no sample has participant 'P5'" in r.output
    assert "P05" in r.output
    with pytest.raises(EmptySelection, match="no sample has tag 'glove'"):
        select(read_samples(ds), "has_tag('glove')", require=True)
    r = cli("tags", "add", ds, "--tag", "x", "--where", "environment in ['lab-z', 'lab-a'] and frame_index > 999")
    assert r.exit_code == 1 and "no sample has environment 'lab-z'" in r.output
    assert "has environment 'lab-a'" not in r.output  # it occurs: only the frame_index test selects nothing
    assert read_samples(ds)["tags"].map(len).sum() == 0  # nothing written


# 10. folders 700 and split files 600 under umask 022
def test_dataset_and_split_files_honour_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        ds = make_dataset(tmp_path, {"u": {"participant": "P01", "seconds": 0.2}, "v": {"participant": "P02", "seed": 3,
                                                                                      "seconds": 0.2}})
        make_split(ds, "m", test_participants=("P02",))
    finally:
        os.umask(old)
    mode = lambda p: stat.S_IMODE(p.stat().st_mode)  # noqa: E731
    assert mode(ds) == 0o755 and mode(ds / "images" / "u") == 0o755 and mode(tmp_path / "u") == 0o755
    assert mode(ds / "splits" / "m.json") == 0o644 and mode(ds / "splits" / "m.parquet") == 0o644
    assert mode(ds / "samples.parquet") == 0o644
