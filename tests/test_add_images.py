"""add-images: image collections become samples (stored size, originals recorded, stable ids)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.curation.images import ImagesError, add_images, read_manifest, scan_folder
from pointdata.dataset import DatasetInfo, read_samples, validate


def make_images(folder: Path, names=("img_a.jpg", "img_b.jpg", "img_c.png"), size_wh=(40, 30), seed=0) -> Path:
    """A folder of small noisy images (JPEG / PNG by extension)."""
    rng = np.random.default_rng(seed)
    for n in names:
        p = folder / n
        p.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(p), rng.integers(0, 255, (size_wh[1], size_wh[0], 3), dtype=np.uint8))
    return folder


def test_add_folder_creates_valid_dataset(tmp_path):
    src = make_images(tmp_path / "park-shoot", size_wh=(64, 48))
    (src / "sub").mkdir()
    make_images(src / "sub", names=("img_a.jpg",), size_wh=(64, 48))
    rep = add_images(scan_folder(src, participant="P03", environment="park-b", tags=("gloves",)), tmp_path / "ds")
    ds = tmp_path / "ds"
    df = read_samples(ds).sort_values("frame_index")
    assert len(df) == 4 and rep.total_samples == 4
    assert set(df["session"]) == {"park-shoot"}
    assert df["original_name"].tolist() == ["img_a.jpg", "img_b.jpg", "img_c.png", "sub/img_a.jpg"]
    assert (df["original_width"] == 64).all() and (df["original_height"] == 48).all()
    assert df["original_path"].map(lambda p: Path(p).is_file()).all()
    assert (~df["label_ok"]).all() and (df["label_issue"] == "no mocap (still image)").all()
    assert df["fx"].isna().all() and df["t_ns"].isna().all()
    assert df["tags"].map(list).tolist() == [["gloves"]] * 4
    info = DatasetInfo.load(ds)
    for rel in df["image"]:
        img = cv2.imread(str(ds / rel))
        assert img.shape == (info.image_height, info.image_width, 3) == (288, 384, 3)
        assert rel.startswith("images/park-shoot/") and rel.endswith(".jpg")
    assert validate(ds) == []
    assert Path(rep.report_path).parent == ds / "reports"
    rec = info.sessions["park-shoot"]
    assert (rec.kind, rec.name, rec.tags, rec.frames, rec.next_frame_index) == ("images", "park-shoot", ["gloves"], 4, 4)
    # defect: add-images wrote its tags as `given_tags`, so `inspect` (which reads `tags`) showed none
    from pointdata.inspect import FrameSelection
    from pointdata.inspect.dataset import session_properties
    props = session_properties(rec.to_dict(), dataset=ds, selection=FrameSelection(), where=None)
    assert props["session"]["tags"] == ["gloves"] and props["session"]["name"] == "park-shoot"


def test_old_pointdata_json_keys_are_read(tmp_path):
    """pointdata.json written before SessionRecord (add-images: `given_tags`, `session`, `added_at`;
    ingest: `ingested_at`) reads as the same record, and is written back with the current keys."""
    import json

    from pointdata.dataset.writer import write_info

    src = make_images(tmp_path / "coll")
    ds = tmp_path / "ds"
    add_images(scan_folder(src, participant="P01", environment="lab", tags=("gloves",)), ds)
    raw = json.loads((ds / "pointdata.json").read_text())
    rec = raw["sessions"]["coll"]
    rec["given_tags"] = rec.pop("tags")
    rec["session"] = rec.pop("name")
    raw["sessions"]["rec"] = {"name": "rec", "participant": "P02", "environment": "lab", "tags": ["sitting"],
                              "ingested_at": "2026-01-01T00:00:00Z", "camera": {"fx": 100.0}, "frames": 0}
    (ds / "pointdata.json").write_text(json.dumps(raw))
    info = DatasetInfo.load(ds)
    old = info.sessions["coll"]
    assert (old.name, old.tags, old.kind) == ("coll", ["gloves"], "images")
    r = info.sessions["rec"]
    assert (r.kind, r.added_at, r.settings, r["camera"], r.get("given_tags")) == (
        "recording", "2026-01-01T00:00:00Z", {"camera": {"fx": 100.0}}, {"fx": 100.0}, ["sitting"])
    write_info(ds, info)
    again = json.loads((ds / "pointdata.json").read_text())["sessions"]
    assert "given_tags" not in again["coll"] and again["coll"]["tags"] == ["gloves"]
    assert again["rec"]["added_at"] == "2026-01-01T00:00:00Z" and "ingested_at" not in again["rec"]
    assert DatasetInfo.load(ds).sessions == info.sessions
    # tags given with the old record still follow a re-add (dropped here: not given this time)
    add_images(scan_folder(src, participant="P01", environment="lab"), ds)
    assert read_samples(ds)["tags"].map(list).tolist() == [[]] * 3


def test_readding_keeps_ids_and_annotations(tmp_path):
    src = make_images(tmp_path / "coll")
    ds = tmp_path / "ds"
    add_images(scan_folder(src, participant="P01", environment="lab"), ds)
    first = read_samples(ds).set_index("original_name")["sample_id"].to_dict()
    # annotate one sample, then add a file and remove another, and re-add the folder
    df = read_samples(ds)
    df["pointing"] = pd.Series([True] + [None] * (len(df) - 1), dtype=object)
    from pointdata.dataset.writer import write_samples
    write_samples(ds / "samples.parquet", df)
    pointed = df.loc[0, "original_name"]
    make_images(src, names=("img_0new.jpg",), seed=3)
    removed = next(n for n in first if n != pointed)
    (src / removed).unlink()
    rep = add_images(scan_folder(src, participant="P01", environment="lab"), ds)
    after = read_samples(ds).set_index("original_name")
    assert len(after) == 3  # never duplicated
    for n in set(first) - {removed}:
        assert after.loc[n, "sample_id"] == first[n]
    assert after.loc[pointed, "pointing"] == True  # noqa: E712
    assert after.loc["img_0new.jpg", "sample_id"] not in first.values()
    assert rep.sessions["coll"] == {"images": 3, "new": 1, "kept": 2, "removed": 1}
    assert validate(ds) == []


def test_readding_keeps_columns_later_tools_set(tmp_path):
    """defect: re-adding a collection dropped the `depth` / `mask_predicted` of the pictures it kept
    (re-ingest kept them); both now keep the columns later tools set (schema.TOOL_COLUMNS)."""
    from pointdata.dataset.writer import write_samples

    src = make_images(tmp_path / "coll")
    ds = tmp_path / "ds"
    add_images(scan_folder(src, participant="P01", environment="lab"), ds)
    df = read_samples(ds)
    df["depth"] = pd.Series(["depth/coll/000000.png"] + [None] * (len(df) - 1), dtype=object)
    df["mask_predicted"] = pd.Series([None, "masks_predicted/coll/000001.png"] + [None] * (len(df) - 2), dtype=object)
    write_samples(ds / "samples.parquet", df)
    add_images(scan_folder(src, participant="P01", environment="lab"), ds)
    after = read_samples(ds).set_index("frame_index")
    assert after.loc[0, "depth"] == "depth/coll/000000.png"
    assert after.loc[1, "mask_predicted"] == "masks_predicted/coll/000001.png"


def test_manifest_per_image_metadata(tmp_path):
    src = make_images(tmp_path / "shots")
    csv = tmp_path / "shots" / "manifest.csv"
    csv.write_text("path,participant,environment,tags\nimg_a.jpg,P01,park,\"gloves,sitting\"\n"
                   "img_b.jpg,P02,,outdoor\nimg_c.png,,office,\n")
    entries = read_manifest(csv, participant="P09", environment="lab", session="batch1")
    add_images(entries, tmp_path / "ds")
    df = read_samples(tmp_path / "ds").set_index("original_name")
    assert df.loc["img_a.jpg", "participant"] == "P01" and list(df.loc["img_a.jpg", "tags"]) == ["gloves", "sitting"]
    assert df.loc["img_b.jpg", "environment"] == "lab" and list(df.loc["img_b.jpg", "tags"]) == ["outdoor"]
    assert df.loc["img_c.png", "participant"] == "P09" and df.loc["img_c.png", "environment"] == "office"
    assert set(df["session"]) == {"batch1"}


def test_unreadable_image_reported_rest_added(tmp_path):
    src = make_images(tmp_path / "c")
    (src / "broken.jpg").write_bytes(b"not a jpeg")
    rep = add_images(scan_folder(src, participant="P01", environment="lab"), tmp_path / "ds")
    assert len(read_samples(tmp_path / "ds")) == 3
    assert [s["item"] for s in rep.skipped] == ["broken.jpg"]
    with pytest.raises(ImagesError, match="broken.jpg"):
        add_images(scan_folder(src, participant="P01", environment="lab"), tmp_path / "ds2", strict=True)
    assert not (tmp_path / "ds2").exists()  # strict failure leaves nothing behind


def test_cli_add_images(tmp_path):
    src = make_images(tmp_path / "park")
    r = CliRunner().invoke(app, ["add-images", str(src), "--dataset", str(tmp_path / "ds"), "--participant", "P03",
                                 "--environment", "park-b", "--tags", "gloves,sitting"])
    assert r.exit_code == 0, r.output
    assert "park: 3 images (3 new" in r.output
    r = CliRunner().invoke(app, ["add-images", str(tmp_path / "nope"), "--dataset", str(tmp_path / "ds"),
                                 "--participant", "P03", "--environment", "x"])
    assert r.exit_code == 1 and "error:" in r.output and "nope" in r.output
    r = CliRunner().invoke(app, ["validate", str(tmp_path / "ds")])
    assert r.exit_code == 0, r.output


def test_removed_image_id_never_reused(tmp_path):
    src = make_images(tmp_path / "coll", names=("a.jpg", "b.jpg", "c.jpg"))
    ds = tmp_path / "ds"
    add_images(scan_folder(src, participant="P01", environment="lab"), ds)
    df = read_samples(ds)
    df["pointing"] = pd.Series([n == "c.jpg" for n in df["original_name"]], dtype=object)  # c has the largest index
    from pointdata.dataset.writer import write_samples
    write_samples(ds / "samples.parquet", df)
    old_c = df.set_index("original_name").loc["c.jpg", "sample_id"]
    (src / "c.jpg").unlink()
    add_images(scan_folder(src, participant="P01", environment="lab"), ds)
    make_images(src, names=("d.jpg",), seed=5)
    add_images(scan_folder(src, participant="P01", environment="lab"), ds)
    after = read_samples(ds).set_index("original_name")
    assert after.loc["d.jpg", "sample_id"] != old_c  # c's id (and its label) do not pass to d
    assert pd.isna(after.loc["d.jpg", "pointing"])
    assert after.loc["a.jpg", "pointing"] == False  # noqa: E712  (kept)


def test_readding_with_an_unreadable_image_keeps_its_sample_and_later_tags(tmp_path):
    from pointdata.dataset.writer import write_samples

    src = make_images(tmp_path / "coll")
    ds = tmp_path / "ds"
    add_images(scan_folder(src, participant="P01", environment="lab", tags=("outdoor",)), ds)
    df = read_samples(ds)
    a = df.index[df["original_name"] == "img_a.jpg"][0]
    df["pointing"] = pd.Series([None] * len(df), dtype=object)
    df.loc[a, "pointing"] = True
    df["tags"] = [list(t) + (["occlusion"] if i == a else []) for i, t in zip(df.index, df["tags"])]
    write_samples(ds / "samples.parquet", df)
    stored = (ds / df.loc[a, "image"]).read_bytes()
    (src / "img_a.jpg").write_bytes(b"junk")  # still there, unreadable now
    rep = add_images(scan_folder(src, participant="P01", environment="lab"), ds)  # "outdoor" no longer given
    after = read_samples(ds).set_index("original_name")
    assert len(after) == 3 and after.loc["img_a.jpg", "sample_id"] == df.loc[a, "sample_id"]
    assert after.loc["img_a.jpg", "pointing"] == True  # noqa: E712
    assert (ds / after.loc["img_a.jpg", "image"]).read_bytes() == stored
    assert list(after.loc["img_a.jpg", "tags"]) == ["outdoor", "occlusion"]  # the old row, as it was
    assert list(after.loc["img_b.jpg", "tags"]) == []  # the given tag follows the command
    assert rep.sessions["coll"]["removed"] == 0 and "kept" in rep.skipped[0]["reason"]
    # a tag added later survives a re-add of a readable image
    df = read_samples(ds)
    b = df.index[df["original_name"] == "img_b.jpg"][0]
    df["tags"] = [list(t) + (["sitting"] if i == b else []) for i, t in zip(df.index, df["tags"])]
    write_samples(ds / "samples.parquet", df)
    add_images(scan_folder(src, participant="P01", environment="lab"), ds)
    assert list(read_samples(ds).set_index("original_name").loc["img_b.jpg", "tags"]) == ["sitting"]
    assert validate(ds) == []


def test_same_folder_name_from_another_place_is_refused_not_merged(tmp_path):
    """Issue 10: `g1/images` then `g2/images` (same folder name, same file names, other pictures) used to
    replace P01's samples by P02's and hand P01's ids (and masks / labels) to P02's pictures."""
    g1 = make_images(tmp_path / "g1" / "images", names=("img_000.png", "img_001.png"), seed=1)
    g2 = make_images(tmp_path / "g2" / "images", names=("img_000.png", "img_001.png"), seed=2)
    ds = tmp_path / "ds"
    runner = CliRunner()
    res = runner.invoke(app, ["add-images", str(g1), "--dataset", str(ds), "--participant", "P01", "--environment", "lab"])
    assert res.exit_code == 0, res.output
    before = read_samples(ds)
    res = runner.invoke(app, ["add-images", str(g2), "--dataset", str(ds), "--participant", "P02", "--environment", "lab"])
    assert res.exit_code == 1
    assert "session 'images'" in res.output and str(g1.resolve()) in res.output and "--session" in res.output
    pd.testing.assert_frame_equal(read_samples(ds), before)  # nothing replaced
    res = runner.invoke(app, ["add-images", str(g2), "--dataset", str(ds), "--participant", "P02", "--environment", "lab",
                              "--session", "images-P02"])
    assert res.exit_code == 0, res.output
    df = read_samples(ds)
    assert sorted(df.groupby("session")["participant"].first().items()) == [("images", "P01"), ("images-P02", "P02")]
    assert validate(ds) == []


def test_readding_tells_images_apart_by_content_not_name(tmp_path):
    """A file replaced by another picture under the same name gets a new id (its old mask / label do not
    follow it); a file renamed keeps its id and annotations."""
    src = make_images(tmp_path / "coll", names=("a.jpg", "b.jpg", "c.jpg"), seed=3)
    ds = tmp_path / "ds"
    add_images(scan_folder(src, participant="P01", environment="lab"), ds)
    df = read_samples(ds)
    ids = df.set_index("original_name")["sample_id"].to_dict()
    df["pointing"] = pd.Series([True, False, True], dtype=object)
    from pointdata.dataset.writer import write_samples
    write_samples(ds / "samples.parquet", df)
    labels = df.set_index("sample_id")["pointing"].to_dict()
    make_images(src, names=("a.jpg",), seed=99)  # a.jpg is now another picture
    (src / "b.jpg").rename(src / "b-renamed.jpg")  # b only renamed
    add_images(scan_folder(src, participant="P01", environment="lab"), ds)
    new = read_samples(ds).set_index("original_name")
    assert new.at["a.jpg", "sample_id"] != ids["a.jpg"] and pd.isna(new.at["a.jpg", "pointing"])
    assert new.at["b-renamed.jpg", "sample_id"] == ids["b.jpg"] and new.at["b-renamed.jpg", "pointing"] == labels[ids["b.jpg"]]
    assert new.at["c.jpg", "sample_id"] == ids["c.jpg"] and new.at["c.jpg", "pointing"] == labels[ids["c.jpg"]]
    assert ids["a.jpg"] not in set(new["sample_id"])  # the old picture's id is retired, never reused
    assert new["original_sha256"].str.len().eq(64).all()
    assert validate(ds) == []
