"""masks import: bad input is reported with file and item, the rest imported; --strict; the report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.curation.masks import MaskError, import_masks
from pointdata.dataset import read_samples, validate
from tests.test_masks_formats import DATA, ds, stored  # noqa: F401  (fixture)


def coco_doc() -> dict:
    return json.loads((DATA / "coco" / "instances.json").read_text())


def write(tmp_path: Path, doc: dict) -> Path:
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(doc))
    return p


def test_each_bad_item_reported_rest_imported(ds, tmp_path):  # noqa: F811
    doc = coco_doc()
    doc["images"].append({"id": 9, "file_name": "not_in_dataset.jpg", "width": 40, "height": 30})
    doc["annotations"][0]["segmentation"] = [[10, 5, 55, 5, 55, 15, 10, 15]]  # img_a: x up to 55 > 40
    doc["annotations"][2]["segmentation"]["counts"] = [80, 8, 22]  # img_b: counts sum to 110, not 1200
    doc["images"].append({"id": 5, "file_name": "img_c.jpg", "width": 40, "height": 30})  # img_c twice
    p = write(tmp_path, doc)
    rep = import_masks(ds, p, fmt="coco", labels=["arm"])
    kinds = {i.kind: i for i in rep.issues}
    assert set(kinds) == {"no-match", "outside-image", "bad-rle", "duplicate"}
    assert "not_in_dataset.jpg" in kinds["no-match"].message
    assert "annotation id=10" in kinds["outside-image"].item and "img_a.jpg" in kinds["outside-image"].item
    assert "sum to 110" in kinds["bad-rle"].message and "annotation id=12" in kinds["bad-rle"].item
    assert kinds["duplicate"].item == "img_c.jpg"
    assert all(i.file == str(p) for i in rep.issues)
    assert rep.imported == 1 and set(stored(ds)) == {"img_empty.jpg"}  # only the good one
    saved = json.loads(Path(rep.report_path).read_text())
    assert Path(rep.report_path).parent == ds / "reports" and saved["issues_by_kind"]["bad-rle"] == 1
    assert "4 not imported" in rep.summary()


def test_issue_kind_comes_from_the_error_type_not_its_wording(ds, tmp_path):  # noqa: F811
    """defect: kinds were read off the message, so a segmentation that is neither a polygon nor an RLE
    (its message names "RLE") was reported as bad-rle."""
    doc = coco_doc()
    doc["annotations"][0]["segmentation"] = "not a shape"
    doc["annotations"][2]["segmentation"] = [[1, 1, 5, 1]]  # 2 vertices: too few points
    rep = import_masks(ds, write(tmp_path, doc), fmt="coco", labels=["arm"])
    by_item = {i.item.split(" (")[0]: i.kind for i in rep.issues}
    assert by_item == {"annotation id=10": "bad-annotation", "annotation id=12": "bad-annotation"}


def test_coco_image_id_listed_twice_says_neither_is_imported(ds, tmp_path):  # noqa: F811
    doc = coco_doc()
    first = doc["images"][0]
    doc["images"].append({"id": first["id"], "file_name": "img_c.jpg", "width": 40, "height": 30})
    rep = import_masks(ds, write(tmp_path, doc), fmt="coco", labels=["arm"])
    (dup,) = [i for i in rep.issues if i.kind == "duplicate"]
    assert dup.item == f"image id={first['id']}" and "neither imported" in dup.message
    assert repr(first["file_name"]) in dup.message and "'img_c.jpg'" in dup.message
    assert first["file_name"] not in stored(ds)  # what the message says: the first is not imported either


def test_strict_fails_and_writes_nothing(ds, tmp_path):  # noqa: F811
    doc = coco_doc()
    doc["annotations"][2]["segmentation"]["counts"] = [80, 8, 22]
    before = (ds / "samples.parquet").read_bytes()
    with pytest.raises(MaskError, match="strict.*bad-rle"):
        import_masks(ds, write(tmp_path, doc), fmt="coco", strict=True)
    assert (ds / "samples.parquet").read_bytes() == before and not (ds / "masks").exists()


def test_size_mismatch_and_cvat_errors(ds, tmp_path):  # noqa: F811
    xml = (DATA / "cvat-xml" / "annotations.xml").read_text()
    xml = xml.replace('name="img_empty.jpg" width="40"', 'name="img_empty.jpg" width="80"')
    xml = xml.replace('rle="4, 2"', 'rle="4, 3"')
    p = tmp_path / "annotations.xml"
    p.write_text(xml)
    rep = import_masks(ds, p, fmt="cvat-xml", labels=["arm"])
    kinds = sorted(i.kind for i in rep.issues)
    assert kinds == ["bad-rle", "size-mismatch"]
    assert rep.imported == 1  # img_a only


def test_duplicate_labelstudio_annotations(ds, tmp_path):  # noqa: F811
    doc = json.loads((DATA / "labelstudio" / "polygons.json").read_text())
    doc[0]["annotations"].append(dict(doc[0]["annotations"][0], id=999))
    rep = import_masks(ds, write(tmp_path, doc), fmt="labelstudio")
    dup = [i for i in rep.issues if i.kind == "duplicate"]
    assert len(dup) == 1 and "101, 999" in dup[0].message


def test_reimport_replaces_and_keeps_other_masks(ds, tmp_path):  # noqa: F811
    import_masks(ds, DATA / "coco" / "instances.json", fmt="coco", labels=["arm"])
    first = stored(ds)
    rep = import_masks(ds, DATA / "cvat-xml", fmt="cvat-xml", labels=["arm"])  # img_a, img_b, img_empty
    assert rep.replaced == 3
    now = stored(ds)
    assert np.array_equal(now["img_c.jpg"], first["img_c.jpg"])  # untouched by the second import
    assert not np.array_equal(now["img_b.jpg"], first["img_b.jpg"])
    assert validate(ds) == []
    assert not [p for p in ds.iterdir() if p.name.startswith(".staging")]


def test_masks_import_finishes_a_killed_writers_commit(ds, tmp_path):  # noqa: F811
    """masks import writes through the one StagedWrite: a staging folder left by a killed writer is
    cleaned up, and one whose journalled commit had begun is rolled forward first."""
    import json as _json

    from pointdata.dataset.writer import JOURNAL_FILE, OWNER_FILE

    dead = 2 ** 22 + 12345  # beyond pid_max on Linux: no such process
    junk = ds / ".staging-left"
    junk.mkdir()
    (junk / OWNER_FILE).write_text(f"{dead}\n")
    (junk / "half.png").write_bytes(b"x")
    begun = ds / ".staging-begun"
    (begun / "notes").mkdir(parents=True)
    (begun / "notes" / "a.txt").write_text("published by the roll-forward")
    (begun / OWNER_FILE).write_text(f"{dead}\n")
    (begun / JOURNAL_FILE).write_text(_json.dumps({"replace": ["notes"], "remove": []}))
    import_masks(ds, DATA / "coco" / "instances.json", fmt="coco", labels=["arm"])
    assert not [p for p in ds.iterdir() if p.name.startswith(".staging")]
    assert (ds / "notes" / "a.txt").read_text() == "published by the roll-forward"
    assert validate(ds) == []


def test_cli_masks_import_exit_codes(ds, tmp_path):  # noqa: F811
    r = CliRunner().invoke(app, ["masks", "import", str(ds), str(DATA / "coco" / "instances.json"), "--format", "coco",
                                 "--label", "arm"])
    assert r.exit_code == 0, r.output
    assert "4 masks imported (1 with no arm" in r.output and "report:" in r.output
    doc = coco_doc()
    doc["images"].append({"id": 9, "file_name": "zzz.jpg", "width": 40, "height": 30})
    r = CliRunner().invoke(app, ["masks", "import", str(ds), str(write(tmp_path, doc)), "-f", "coco"])
    assert r.exit_code == 0 and "no-match" in r.output and "zzz.jpg" in r.output  # the rule: docs/exit-codes.md
    assert "warning: 1 items not imported" in r.output
    r = CliRunner().invoke(app, ["masks", "import", str(ds), str(write(tmp_path, doc)), "-f", "coco", "--strict"])
    assert r.exit_code == 3 and r.output.startswith("error:")
    r = CliRunner().invoke(app, ["masks", "import", str(ds), str(tmp_path / "nothing.json"), "-f", "coco"])
    assert r.exit_code == 1 and "error:" in r.output and "nothing.json" in r.output
    assert len(read_samples(ds)) == 4


def test_ingested_samples_matched_by_sample_id_and_stored_name(tmp_path):
    from tests.factories import make_dataset

    ds = make_dataset(tmp_path, {"sess-a": {"participant": "P01", "seconds": 0.2}})
    df = read_samples(ds)
    w, h = int(df["source_width"].iloc[0]), int(df["source_height"].iloc[0])
    sid, stored_name = df["sample_id"].iloc[1], df["image"].iloc[2].removeprefix("images/")
    doc = {"images": [{"id": 1, "file_name": sid, "width": w, "height": h},
                      {"id": 2, "file_name": stored_name, "width": w, "height": h}],
           "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "segmentation": [[0, 0, w / 2, 0, w / 2, h, 0, h]]}],
           "categories": [{"id": 1, "name": "arm"}]}
    rep = import_masks(ds, write(tmp_path, doc), fmt="coco")
    assert rep.issues == [] and rep.imported == 2
    got = read_samples(ds).set_index("sample_id")
    m = __import__("cv2").imread(str(ds / got.loc[sid, "mask"]), 0)
    assert m.shape == (int(got.loc[sid, "height"]), int(got.loc[sid, "width"]))
    assert m[:, : m.shape[1] // 2 - 1].all() and not m[:, m.shape[1] // 2 + 1:].any()
    assert got["mask"].notna().sum() == 2 and validate(ds) == []


def test_zip_export_accepted(ds, tmp_path):  # noqa: F811
    import zipfile

    z = tmp_path / "task_1-cvat.zip"
    xml = (DATA / "cvat-xml" / "annotations.xml").read_text().replace('rle="4, 2"', 'rle="4, 3"')
    with zipfile.ZipFile(z, "w") as f:
        f.writestr("annotations.xml", xml)
    rep = import_masks(ds, z, fmt="cvat-xml", labels=["arm"])
    assert rep.imported == 2 and [i.file for i in rep.issues] == [f"{z}!annotations.xml"]
    evil = tmp_path / "evil.zip"
    with zipfile.ZipFile(evil, "w") as f:
        f.writestr("../outside.xml", "<annotations/>")
    with pytest.raises(MaskError, match="unsafe"):
        import_masks(ds, evil, fmt="cvat-xml")


def test_png_named_by_sample_id_matches(tmp_path):
    import cv2
    import numpy as np

    from pointdata.curation.masks import import_masks
    from pointdata.dataset import read_samples
    from tests.factories import make_dataset

    ds = make_dataset(tmp_path, {"sx": {"seconds": 0.3}})
    sid = read_samples(ds)["sample_id"].iloc[3]
    (tmp_path / "m").mkdir()
    mask = np.zeros((480, 640), np.uint8)
    mask[100:200, 300:400] = 255
    cv2.imwrite(str(tmp_path / "m" / f"{sid}.png"), mask)
    rep = import_masks(ds, tmp_path / "m", fmt="png")
    assert not rep.issues
    stored = read_samples(ds).set_index("sample_id").loc[sid, "mask"]
    got = cv2.imread(str(ds / stored), cv2.IMREAD_UNCHANGED)
    assert got.shape == (288, 384) and got[90, 200] == 255 and got[10, 10] == 0
