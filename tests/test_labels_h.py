"""H labels: import from CSV / class folders / Label Studio, matching and the report, set / unset."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.curation.labels import LabelImportError, import_labels, parse_pointing, set_labels
from pointdata.dataset import read_samples, validate
from pointdata.dataset.schema import SAMPLES_FILE
from pointdata.dataset.writer import write_samples
from tests.factories import make_dataset


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """One session (unique image basenames 000000.jpg ...), 8 frames; a few carry an original_name."""
    root = tmp_path_factory.mktemp("labels")
    ds = make_dataset(root, {"s1": {"participant": "P01", "seconds": 8 / 30}})
    df = read_samples(ds)
    df["original_name"] = [None] * len(df)
    df.loc[5, "original_name"] = "IMG_0005.JPG"
    df.loc[6, "original_name"] = "IMG_0006.jpg"
    df.loc[6, "original_path"] = "/phone-a/IMG_0006.jpg"
    df.loc[7, "original_name"] = "IMG_0006.jpg"  # same name from another folder
    df.loc[7, "original_path"] = "/phone-b/IMG_0006.jpg"
    df["my_note"] = "keep me"  # a column pointdata does not know: must survive every write
    write_samples(ds / SAMPLES_FILE, df)
    return ds


@pytest.fixture
def ds(base, tmp_path) -> Path:
    return Path(shutil.copytree(base, tmp_path / "ds"))


def _pointing(ds: Path) -> dict[str, object]:
    df = read_samples(ds)
    return {s: (None if pd.isna(v) else bool(v)) for s, v in zip(df["sample_id"], df["pointing"])}


@pytest.mark.parametrize("value, expected", [
    ("1", True), ("0", False), ("true", True), ("FALSE", False), ("Pointing", True), ("not_pointing", False),
    ("Not Pointing", False), ("non-pointing", False), ("yes", True), (True, True), ("maybe", None), ("", None),
])
def test_parse_pointing(value, expected):
    assert parse_pointing(value) is expected


def test_csv_import_matches_and_reports_every_problem(ds, tmp_path):
    csv = tmp_path / "labels.csv"
    csv.write_text(
        "file,pointing\n"
        "000000.jpg,1\n"            # stored image basename
        "s1:000001,not_pointing\n"  # sample_id
        "IMG_0005.png,true\n"       # original_name by stem (exported as png)
        "nothing.jpg,0\n"           # unmatched
        "s1:000002,maybe\n"         # invalid value
        "s1:000003,1\n"
        "000003.jpg,0\n"            # conflict with the row above (same sample)
        "s1:000004,1\n"
        "000004.jpg,yes\n"          # duplicate, same label
        "IMG_0006.jpg,1\n"          # two samples carry that original name: ambiguous
        "phone-b/IMG_0006.jpg,0\n",  # ... but the path picks one
        encoding="utf-8",
    )
    rep = import_labels(ds, csv, "csv")
    got = _pointing(ds)
    assert got["s1:000000"] is True and got["s1:000001"] is False and got["s1:000005"] is True
    assert got["s1:000004"] is True and got["s1:000007"] is False
    assert got["s1:000003"] is None and got["s1:000002"] is None and got["s1:000006"] is None
    assert rep.imported == 5 and rep.pointing == 3 and rep.not_pointing == 2
    assert [u["key"] for u in rep.unmatched] == ["nothing.jpg"]
    assert [u["where"] for u in rep.invalid] == ["labels.csv:6"]
    assert [c["key"] for c in rep.conflicting] == ["s1:000003"]
    assert [d["key"] for d in rep.duplicates] == ["s1:000004"]
    assert [a["key"] for a in rep.ambiguous] == ["IMG_0006.jpg"]
    assert "s1:000006" in rep.ambiguous[0]["detail"] and "s1:000007" in rep.ambiguous[0]["detail"]
    # the report is saved next to the data, and lists the same problems
    saved = json.loads(Path(rep.report_path).read_text())
    assert Path(rep.report_path).parent == ds / "reports"
    assert saved["unmatched"][0]["key"] == "nothing.jpg" and saved["imported"] == 5
    # one report type for masks and labels: the issues by kind, as masks import writes them
    from pointdata.curation.reports import ImportReport

    assert isinstance(rep, ImportReport) and rep.problems == len(rep.issues) == 4
    assert saved["issues_by_kind"] == {"ambiguous-match": 1, "conflict": 1, "invalid": 1, "no-match": 1}
    assert {(i["kind"], i["item"], i["key"]) for i in saved["issues"]} >= {("no-match", "labels.csv:5", "nothing.jpg")}
    # contract kept: unknown column survives, dataset still valid
    df = read_samples(ds)
    assert (df["my_note"] == "keep me").all()
    assert pq.read_schema(ds / SAMPLES_FILE).field("pointing").type == "bool"
    assert validate(ds, check_images=False) == []


def test_csv_semicolon_and_sample_id_column(ds, tmp_path):
    csv = tmp_path / "l.csv"
    csv.write_text("sample_id;label\ns1:000000;0\n000001.jpg;1\n", encoding="utf-8")
    rep = import_labels(ds, csv, "csv")
    # a sample_id column only matches ids, never file names
    assert rep.imported == 1 and [u["key"] for u in rep.unmatched] == ["000001.jpg"]
    assert _pointing(ds)["s1:000000"] is False


def test_csv_without_label_column_names_the_file(ds, tmp_path):
    csv = tmp_path / "bad.csv"
    csv.write_text("file,score\n000000.jpg,0.9\n", encoding="utf-8")
    with pytest.raises(LabelImportError, match=r"bad\.csv.*label column"):
        import_labels(ds, csv, "csv")


def test_folders_import(ds, tmp_path):
    root = tmp_path / "classes"
    for cls, names in {"pointing": ["000000.jpg", "sub/000001.jpg"], "not_pointing": ["000002.png", "unknown.jpg"],
                       "unsure": ["000003.jpg"]}.items():
        for n in names:
            (root / cls / n).parent.mkdir(parents=True, exist_ok=True)
            (root / cls / n).write_bytes(b"")
    rep = import_labels(ds, root, "folders")
    got = _pointing(ds)
    assert (got["s1:000000"], got["s1:000001"], got["s1:000002"]) == (True, True, False)
    assert got["s1:000003"] is None
    assert [u["key"] for u in rep.unmatched] == ["unknown.jpg"]
    assert rep.invalid and rep.invalid[0]["key"] == "unsure" and "1 images" in rep.invalid[0]["detail"]


def _ls_task(tid, image, *choices_per_annotation, cancelled=()):
    anns = []
    for i, ch in enumerate(choices_per_annotation):
        res = [{"from_name": "pointing", "to_name": "image", "type": "choices", "value": {"choices": [ch]}}] if ch else []
        anns.append({"id": 100 + i, "result": res, "was_cancelled": i in cancelled})
    return {"id": tid, "data": {"image": image}, "annotations": anns, "predictions": []}


def test_labelstudio_names_are_read_as_masks_import_reads_them(ds, tmp_path):
    """One matcher (curation/matching.py) for masks and labels. defect: labels took everything after
    ``?d=`` as the file name, so a local-files URL with another parameter matched no sample; and a
    ``data.image`` that is no file name (``/image2``) now falls back to ``file_upload`` as for masks."""
    tasks = [_ls_task(1, "/data/local-files/?d=frames/000001.jpg&x=1", "Pointing"),
             {**_ls_task(2, "/image2", "Not pointing"), "file_upload": "e97d4735-000002.jpg"}]
    f = tmp_path / "ls.json"
    f.write_text(json.dumps(tasks))
    rep = import_labels(ds, f, "labelstudio")
    assert rep.imported == 2 and rep.unmatched == [], rep.summary()
    got = _pointing(ds)
    assert (got["s1:000001"], got["s1:000002"]) == (True, False)


def test_labelstudio_export(ds, tmp_path):
    tasks = [
        _ls_task(1, "/data/upload/3/1a2b3c4d-000000.jpg", "Pointing"),      # upload prefix stripped
        _ls_task(2, "/data/local-files/?d=frames/000001.jpg", "Not pointing"),
        _ls_task(3, "s3://bucket/000002.jpg", "Pointing", "Not pointing"),  # annotators disagree
        _ls_task(4, "/data/upload/3/000003.jpg", "Pointing", "Not pointing", cancelled=(1,)),  # cancelled ignored
        _ls_task(5, "/data/upload/3/000004.jpg", None),                      # no choice made
    ]
    f = tmp_path / "project-1-at-2025.json"
    f.write_text(json.dumps(tasks), encoding="utf-8")
    rep = import_labels(ds, f, "labelstudio")
    got = _pointing(ds)
    assert (got["s1:000000"], got["s1:000001"], got["s1:000003"]) == (True, False, True)
    assert got["s1:000002"] is None and [c["key"] for c in rep.conflicting] == ["s1:000002"]
    assert [i["where"] for i in rep.invalid] == ["project-1-at-2025.json task 5"]


def test_labelstudio_json_min(ds, tmp_path):
    f = tmp_path / "min.json"
    f.write_text(json.dumps([{"image": "/data/upload/1/000005.jpg", "id": 1, "choice": "not_pointing"},
                             {"image": "/data/upload/1/IMG_0005.JPG", "id": 2, "choice": "not_pointing"}]))
    rep = import_labels(ds, f, "labelstudio")
    assert rep.imported == 1 and rep.duplicates  # both name sample 5 (stored name and original name)
    assert _pointing(ds)["s1:000005"] is False


def test_dry_run_writes_nothing(ds, tmp_path):
    before = (ds / SAMPLES_FILE).read_bytes()
    csv = tmp_path / "l.csv"
    csv.write_text("file,pointing\n000000.jpg,1\n")
    rep = import_labels(ds, csv, "csv", dry_run=True)
    assert rep.imported == 1 and rep.report_path is None
    assert (ds / SAMPLES_FILE).read_bytes() == before and not (ds / "reports").exists()


def test_set_and_unset_by_query(ds):
    e = set_labels(ds, "frame_index < 3", True)
    assert (e.selected, e.changed) == (3, 3)
    assert set_labels(ds, "frame_index < 3", True).changed == 0  # idempotent
    e = set_labels(ds, "H and frame_index == 0", None)
    assert (e.selected, e.changed) == (1, 1)
    got = _pointing(ds)
    assert [got[f"s1:{i:06d}"] for i in range(4)] == [None, True, True, None]
    assert (read_samples(ds)["my_note"] == "keep me").all()


def test_cli_labels(ds, tmp_path):
    r = CliRunner()
    csv = tmp_path / "l.csv"
    csv.write_text("file,pointing\n000000.jpg,1\nmissing.jpg,0\n")
    res = r.invoke(app, ["labels", "import", str(ds), str(csv), "--format", "csv"])
    assert res.exit_code == 0, res.output
    assert "unmatched: 1" in res.output and "missing.jpg" in res.output and "report:" in res.output
    res = r.invoke(app, ["labels", "import", str(ds), str(csv), "--strict"])
    assert res.exit_code == 3
    res = r.invoke(app, ["labels", "set", str(ds), "--where", "frame_index >= 6", "--pointing", "false"])
    assert res.exit_code == 0 and "2 of 2" in res.output
    res = r.invoke(app, ["labels", "unset", str(ds)])
    assert res.exit_code != 0 and "--where" in res.output and "Traceback" not in res.output
    res = r.invoke(app, ["labels", "import", str(ds), str(tmp_path / "nope.csv")])
    assert res.exit_code == 1 and "nope.csv" in res.output and "Traceback" not in res.output
    res = r.invoke(app, ["labels", "set", str(ds), "--where", "frame_index >", "--pointing", "true"])
    assert res.exit_code == 1 and "bad --where" in res.output
    got = _pointing(ds)
    assert got["s1:000000"] is True and got["s1:000006"] is False and got["s1:000007"] is False
    assert np.sum([v is not None for v in got.values()]) == 3


def test_labelstudio_from_name_and_json_min_multichoice(ds, tmp_path):
    task = {"id": 1, "data": {"image": "/data/upload/1/000000.jpg"}, "annotations": [{"result": [
        {"from_name": "quality", "to_name": "image", "type": "choices", "value": {"choices": ["blurry"]}},
        {"from_name": "pointing", "to_name": "image", "type": "choices", "value": {"choices": ["Pointing"]}},
    ]}]}
    f = tmp_path / "two-controls.json"
    f.write_text(json.dumps([task]))
    rep = import_labels(ds, f, "labelstudio")  # every control read: 'blurry' is reported, not guessed
    assert rep.imported == 1 and [i["key"] for i in rep.invalid] == ["/data/upload/1/000000.jpg"]
    rep = import_labels(ds, f, "labelstudio", from_name="pointing")
    assert rep.imported == 1 and rep.invalid == []
    f2 = tmp_path / "min.json"  # JSON-MIN names the key after the control; several choices are a dict
    f2.write_text(json.dumps([{"image": "/data/upload/1/000001.jpg", "gesture": {"choices": ["not pointing"]}}]))
    assert import_labels(ds, f2, "labelstudio", from_name="gesture").not_pointing == 1
    assert _pointing(ds)["s1:000001"] is False


def test_images_added_with_add_images_match_by_original_name(tmp_path):
    import cv2

    from pointdata.curation.images import add_images, scan_folder

    src = tmp_path / "phone"
    for rel in ("a/IMG_1.jpg", "b/IMG_1.jpg", "IMG_2.png"):
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(src / rel), np.full((48, 64, 3), 90, np.uint8))
    ds = tmp_path / "still"
    add_images(scan_folder(src, participant="P03", environment="park-b"), ds)
    csv = tmp_path / "l.csv"
    csv.write_text("file,pointing\na/IMG_1.jpg,1\nb/IMG_1.jpg,0\nIMG_2.PNG,true\nIMG_1.jpg,1\n")
    rep = import_labels(ds, csv, "csv")
    df = read_samples(ds).set_index("original_name")
    assert df.loc["a/IMG_1.jpg", "pointing"] == True and df.loc["b/IMG_1.jpg", "pointing"] == False  # noqa: E712
    assert [a["key"] for a in rep.ambiguous] == ["IMG_1.jpg"]  # two samples have that file name
    # IMG_2.PNG: exact name differs in case, the stem matches
    assert df.loc["IMG_2.png", "pointing"] == True  # noqa: E712
    assert validate(ds, check_images=False) == []


def test_csv_tags_column_adds_edge_case_tags(ds, tmp_path):
    csv = tmp_path / "l.csv"
    csv.write_text("file,pointing,tags\n000000.jpg,1,gloves;sitting\n000001.jpg,0,\n000002.jpg,1,Bad Tag\n")
    rep = import_labels(ds, csv, "csv")
    df = read_samples(ds)
    assert list(df.loc[0, "tags"]) == ["gloves", "sitting"] and list(df.loc[1, "tags"]) == []
    assert rep.imported == 2 and rep.tagged == 1 and "1 got new tags" in rep.summary()
    assert [i["where"] for i in rep.invalid] == ["l.csv:4"] and "bad tag name" in rep.invalid[0]["detail"]
    assert pd.isna(df.loc[2, "pointing"])  # the whole entry is refused, not half imported
