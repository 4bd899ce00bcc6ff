"""masks export -> import gives identical stored masks (COCO and CVAT XML), at the originals' size."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.curation.images import add_images, scan_folder
from pointdata.curation.masks import export_masks, import_masks
from pointdata.dataset import read_samples
from tests.test_add_images import make_images
from tests.test_masks_formats import stored


@pytest.fixture(params=[(160, 120), (56, 42)], ids=["5x", "1.75x"])
def ds_masked(tmp_path, request):
    """Originals larger than the stored 24x32 by an integer and a non-integer factor, with random masks."""
    w, h = request.param
    src = make_images(tmp_path / "shots", names=[f"im{i}.jpg" for i in range(5)], size_wh=(w, h))
    ds = tmp_path / "ds"
    add_images(scan_folder(src, participant="P01", environment="lab"), ds, size_hw=(24, 32))
    rng = np.random.default_rng(0)
    f = tmp_path / "pngs"
    f.mkdir()
    for i in range(5):
        m = np.zeros((h, w), np.uint8)
        if i:  # im0 has no arm
            for _ in range(i):
                x, y = rng.integers(0, w - 10), rng.integers(0, h - 10)
                cv2.circle(m, (int(x), int(y)), int(rng.integers(3, 12)), 255, -1)
        cv2.imwrite(str(f / f"im{i}.png"), m)
    import_masks(ds, f, fmt="png")
    return ds


@pytest.mark.parametrize("fmt", ["coco", "cvat-xml"])
def test_export_import_identical(ds_masked, tmp_path, fmt):
    before = stored(ds_masked)
    out = tmp_path / ("out.json" if fmt == "coco" else "out.xml")
    rep = export_masks(ds_masked, out, fmt=fmt)
    assert rep.exported == 5
    df = read_samples(ds_masked).set_index("original_name")
    if fmt == "coco":
        doc = json.loads(out.read_text())
        assert {(i["width"], i["height"]) for i in doc["images"]} == {(int(df["original_width"].iloc[0]), int(df["original_height"].iloc[0]))}
        assert len(doc["annotations"]) == 4  # im0: listed, no annotation
    else:
        root = ET.parse(out).getroot()
        assert len(root.findall("image")) == 5 and len(root.findall("image/mask")) == 4
    # wipe the masks, import the export back
    for p in (ds_masked / "masks").rglob("*.png"):
        cv2.imwrite(str(p), np.zeros_like(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)))
    back = import_masks(ds_masked, out, fmt=fmt)
    assert back.issues == [] and back.imported == 5 and back.empty == 1
    after = stored(ds_masked)
    assert set(after) == set(before)
    for n in before:
        assert np.array_equal(after[n], before[n]), n


def test_export_where_and_cli(ds_masked, tmp_path):
    out = tmp_path / "sub.json"
    r = CliRunner().invoke(app, ["masks", "export", str(ds_masked), str(out), "--format", "coco",
                                 "--where", "original_name in ['im1.jpg', 'im2.jpg']"])
    assert r.exit_code == 0, r.output
    assert [i["file_name"] for i in json.loads(out.read_text())["images"]] == ["im1.jpg", "im2.jpg"]
    r = CliRunner().invoke(app, ["masks", "export", str(ds_masked), str(out), "--format", "v7"])
    assert r.exit_code == 2 and "'v7' is not one of" in r.output  # a usage error, as typer makes it


def test_export_with_images_copies_originals(ds_masked, tmp_path):
    out = tmp_path / "exp" / "annotations.xml"
    export_masks(ds_masked, out, fmt="cvat-xml", with_images=True)
    df = read_samples(ds_masked)
    for name, orig in zip(df["original_name"], df["original_path"]):
        assert (tmp_path / "exp" / "images" / name).read_bytes() == open(orig, "rb").read()


def test_roundtrip_ingested_frames(tmp_path):
    """MoCap frames (no original file) export under their stored names at source size and come back."""
    from tests.factories import make_dataset

    ds = make_dataset(tmp_path, {"sess-a": {"participant": "P01", "seconds": 0.2}})
    df = read_samples(ds)
    w, h = int(df["source_width"].iloc[0]), int(df["source_height"].iloc[0])
    f = tmp_path / "pngs"
    for i, name in enumerate(df["image"].str.removeprefix("images/")):
        m = np.zeros((h, w), np.uint8)
        cv2.circle(m, (w // 2, h // 2), 20 + 10 * i, 255, -1)
        (f / name).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(f / name).replace(".jpg", ".png"), m)
    assert import_masks(ds, f, fmt="png").imported == len(df)
    before = {k: cv2.imread(str(ds / v), 0) for k, v in zip(read_samples(ds)["sample_id"], read_samples(ds)["mask"])}
    export_masks(ds, tmp_path / "out.json", fmt="coco", with_images=True)
    doc = json.loads((tmp_path / "out.json").read_text())
    assert doc["images"][0]["file_name"] == "sess-a/000000.jpg" and doc["images"][0]["width"] == w
    assert cv2.imread(str(tmp_path / "images" / "sess-a" / "000000.jpg")).shape == (h, w, 3)
    for p in (ds / "masks").rglob("*.png"):
        p.unlink()
    assert import_masks(ds, tmp_path / "out.json", fmt="coco").issues == []
    after = {k: cv2.imread(str(ds / v), 0) for k, v in zip(read_samples(ds)["sample_id"], read_samples(ds)["mask"])}
    assert all(np.array_equal(before[k], after[k]) for k in before)


def test_export_refuses_to_overwrite_a_file(tmp_path):
    from typer.testing import CliRunner

    from pointdata.cli import app
    from tests.factories import make_dataset

    ds = make_dataset(tmp_path, {"sx": {"seconds": 0.2}})
    precious = tmp_path / "annotations.json"
    precious.write_text("precious")
    runner = CliRunner()
    res = runner.invoke(app, ["masks", "export", str(ds), str(precious), "--format", "coco"])
    assert res.exit_code == 1 and "exists" in res.output and precious.read_text() == "precious"
    res = runner.invoke(app, ["masks", "export", str(ds), str(precious), "--format", "coco", "--overwrite"])
    assert res.exit_code == 0 and precious.read_text() != "precious"
