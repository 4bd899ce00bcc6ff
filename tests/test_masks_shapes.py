"""Which shapes are arms: non-area shapes beside masks, boxes-only labels, tags-only exports, mostly
empty files; per-instance masks kept; zipped exports as the tools download them."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.curation.images import add_images, scan_folder
from pointdata.curation.masks import MaskError, export_masks, import_masks, instances_path, read_instances
from pointdata.dataset import read_samples, validate
from tests.test_add_images import make_images
from tests.test_masks_formats import DATA, ds, rect, stored  # noqa: F401  (fixture)


def cvat_xml(tmp_path: Path, images: dict[str, str], name="annotations.xml") -> Path:
    body = "\n".join(f'  <image id="{i}" name="{n}" width="40" height="30">\n{s}\n  </image>'
                     for i, (n, s) in enumerate(images.items()))
    p = tmp_path / name
    p.write_text(f'<?xml version="1.0" encoding="utf-8"?>\n<annotations>\n  <version>1.1</version>\n{body}\n</annotations>\n')
    return p


ARM = '<polygon label="arm" occluded="0" points="10,5;25,5;25,15;10,15" z_order="0"></polygon>'
CAR = '<box label="car" occluded="0" xtl="1" ytl="1" xbr="8" ybr="6" z_order="0"></box>'


@pytest.fixture
def ds20(tmp_path) -> Path:
    names = [f"f{i:02d}.jpg" for i in range(20)]
    src = make_images(tmp_path / "shots", names=names, size_wh=(40, 30))
    add_images(scan_folder(src, participant="P01", environment="lab"), tmp_path / "ds20", size_hw=(30, 40), save=False)
    return tmp_path / "ds20"


def test_boxes_of_other_labels_beside_masks(ds20, tmp_path):
    """13 of 20 images have a car box (alone or beside the arm): all 20 imported, the boxes counted."""
    imgs = {f"f{i:02d}.jpg": (ARM if i % 2 == 0 else "") + (CAR if i < 13 else "") for i in range(20)}
    p = cvat_xml(tmp_path, imgs)
    for labels in (None, ["arm"]):
        rep = import_masks(ds20, p, fmt="cvat-xml", labels=labels)
        assert rep.issues == [] and rep.imported == 20 and rep.empty == 10 and rep.non_area == {"box": 13}
        assert "13 shapes that are not areas ignored: 13 box" in rep.summary()
    got = stored(ds20)
    assert np.array_equal(got["f00.jpg"], rect(10, 5, 25, 15)) and not got["f01.jpg"].any()
    with pytest.raises(MaskError, match="label 'car' has only 13 box"):
        import_masks(ds20, p, fmt="cvat-xml", labels=["car"])
    with pytest.raises(MaskError, match="label 'car' has only 13 box"):  # naming it beside a real one too
        import_masks(ds20, p, fmt="cvat-xml", labels=["arm", "car"])


def test_arm_drawn_only_as_a_box_is_not_no_arm(ds, tmp_path):  # noqa: F811
    """A box of the arm label says there is an arm but not where: that image is not imported
    (never an all-zero "no arm" mask); beside an arm polygon the box is only counted."""
    arm_box = CAR.replace('"car"', '"arm"')
    p = cvat_xml(tmp_path, {"img_a.jpg": ARM + arm_box, "img_b.jpg": arm_box, "img_empty.jpg": ""})
    rep = import_masks(ds, p, fmt="cvat-xml")
    assert rep.imported == 2 and rep.non_area == {"box": 2}
    assert [(i.kind, i.item) for i in rep.issues] == [("no-area", "image id=1 'img_b.jpg'")]
    assert "'arm' are drawn here only as 1 box" in rep.issues[0].message
    assert set(stored(ds)) == {"img_a.jpg", "img_empty.jpg"}


def test_project_export_default_subset_matches_plain_names(ds, tmp_path):  # noqa: F811
    """A project whose tasks have no subset exports subset="default": unique names match as usual."""
    p = cvat_xml(tmp_path, {"img_a.jpg": ARM, "img_b.jpg": ""})
    p.write_text(p.read_text().replace('width="40"', 'subset="default" task_id="4" width="40"'))
    rep = import_masks(ds, p, fmt="cvat-xml")
    assert rep.issues == [] and rep.imported == 2 and np.array_equal(stored(ds)["img_a.jpg"], rect(10, 5, 25, 15))


def test_tags_only_export_is_an_error(ds, tmp_path):  # noqa: F811
    """A CVAT classification task (only <tag>) is not a segmentation export: nothing written, rc 1."""
    p = cvat_xml(tmp_path, {n: '<tag label="outdoor" source="manual"></tag>' for n in ("img_a.jpg", "img_b.jpg", "img_c.jpg")})
    before = (ds / "samples.parquet").read_bytes()
    with pytest.raises(MaskError, match=r"no image has an area shape .*3 images listed, found only 3 tag"):
        import_masks(ds, p, fmt="cvat-xml")
    with pytest.raises(MaskError, match="label 'outdoor' has only 3 tag"):
        import_masks(ds, p, fmt="cvat-xml", labels=["outdoor"])
    r = CliRunner().invoke(app, ["masks", "import", str(ds), str(p), "-f", "cvat-xml"])
    assert r.exit_code == 1 and r.output.startswith("error:") and "annotations.xml" in r.output
    assert (ds / "samples.parquet").read_bytes() == before and not (ds / "masks").exists()
    coco = {"images": [{"id": 1, "file_name": "img_a.jpg", "width": 40, "height": 30}],
            "annotations": [{"id": 1, "image_id": 1, "category_id": 1, "bbox": [1, 1, 5, 5], "segmentation": []}],
            "categories": [{"id": 1, "name": "arm"}]}
    (tmp_path / "det.json").write_text(json.dumps(coco))
    with pytest.raises(MaskError, match="found only 1 bbox"):  # a detection-only COCO file
        import_masks(ds, tmp_path / "det.json", fmt="coco")
    with pytest.raises(MaskError, match="of the label\\(s\\) 'hand'"):  # a label named that is not there
        import_masks(ds, DATA / "coco" / "instances.json", fmt="coco", labels=["hand"])


def test_labelstudio_tools_with_a_separate_labels_control(ds, tmp_path):  # noqa: F811
    """<Brush>, <Polygon>, <Rectangle> tools beside one <Labels>: each region is a tool result plus a
    ``labels`` result of the same id; the label comes from the sibling, the region is counted once."""
    from pointdata.curation.masks.labelstudio import mask_to_brush

    def pair(rid, typ, value, label):
        base = {"id": rid, "to_name": "image", "original_width": 40, "original_height": 30, "image_rotation": 0}
        return [dict(base, type=typ, from_name=f"{typ}_tool", value=value),
                dict(base, type="labels", from_name="labels", value=dict(value, labels=[label]))]

    brush = {"format": "rle", "rle": mask_to_brush(rect(2, 20, 6, 28) > 0)}
    poly = {"points": [[25.0, 100 / 6], [62.5, 100 / 6], [62.5, 50.0], [25.0, 50.0]], "closed": True}
    box = {"x": 0, "y": 0, "width": 10, "height": 10, "rotation": 0}
    doc = [{"id": 1, "data": {"image": "/data/upload/3/0123abcd-img_a.jpg"},
            "annotations": [{"id": 11, "result": pair("b1", "brush", brush, "arm") + pair("p1", "polygon", poly, "arm")
                             + pair("r1", "rectangle", box, "phone")}]}]
    p = tmp_path / "ls.json"
    p.write_text(json.dumps(doc))
    rep = import_masks(ds, p, fmt="labelstudio")
    assert rep.issues == [] and rep.instances == 2 and rep.non_area == {"rectangle": 1}
    assert np.array_equal(stored(ds)["img_a.jpg"], rect(2, 20, 6, 28) | rect(10, 5, 25, 15))
    assert import_masks(ds, p, fmt="labelstudio", labels=["arm"]).instances == 2
    with pytest.raises(MaskError, match="label 'phone' has only 1 rectangle"):
        import_masks(ds, p, fmt="labelstudio", labels=["phone"])


def test_mostly_empty_file_warns_with_counts(ds20, tmp_path):
    p = cvat_xml(tmp_path, {f"f{i:02d}.jpg": ARM if i < 3 else "" for i in range(20)})
    rep = import_masks(ds20, p, fmt="cvat-xml")
    assert rep.imported == 20 and rep.issues == []
    assert rep.warnings == ["17 of 20 listed images have no arm shape and are imported as 'no arm' (all-zero "
                            "masks): check the labels (--label) and that this is the segmentation export"]
    r = CliRunner().invoke(app, ["masks", "import", str(ds20), str(p), "-f", "cvat-xml"])
    assert r.exit_code == 0 and "warning: 17 of 20 listed images" in r.output  # a warning keeps exit 0
    p = cvat_xml(tmp_path, {f"f{i:02d}.jpg": ARM if i < 10 else "" for i in range(20)})
    assert import_masks(ds20, p, fmt="cvat-xml").warnings == []  # half: no warning


def test_instances_stored_exported_and_replaced(ds, tmp_path):  # noqa: F811
    """Six arm instances come back as six after export -> import; a class-mask re-import drops them."""
    boxes = [(0, 0, 5, 5), (6, 0, 12, 5), (14, 0, 20, 8), (0, 20, 9, 29), (20, 20, 39, 29), (10, 10, 30, 18)]
    doc = {"images": [{"id": 1, "file_name": "img_a.jpg", "width": 40, "height": 30}],
           "annotations": [{"id": k + 1, "image_id": 1, "category_id": 1,
                            "segmentation": [[x0, y0, x1, y0, x1, y1, x0, y1]]} for k, (x0, y0, x1, y1) in enumerate(boxes)],
           "categories": [{"id": 1, "name": "arm"}]}
    (tmp_path / "six.json").write_text(json.dumps(doc))
    rep = import_masks(ds, tmp_path / "six.json", fmt="coco")
    assert rep.instances == 6
    row = read_samples(ds).set_index("original_name").loc["img_a.jpg"]
    planes = read_instances(ds, row["mask"])
    assert int(row["mask_instances"]) == 6 and planes.shape == (6, 30, 40)
    assert np.array_equal(planes.any(axis=0), stored(ds)["img_a.jpg"] > 0)
    assert np.array_equal(planes[1], rect(6, 0, 12, 5) > 0)
    assert validate(ds) == []
    for fmt, out in (("coco", tmp_path / "e.json"), ("cvat-xml", tmp_path / "e.xml")):
        export_masks(ds, out, fmt=fmt)
        (ds / instances_path(row["mask"])).unlink()
        rep = import_masks(ds, out, fmt=fmt)
        assert rep.instances == 6 and np.array_equal(read_instances(ds, row["mask"]), planes)
    # the mask edited by hand after import: the instance file no longer fits; exported as one instance
    m = stored(ds)["img_a.jpg"].copy()
    m[29, 0] = 255
    cv2.imwrite(str(ds / row["mask"]), m)
    rep = export_masks(ds, tmp_path / "edited.json", fmt="coco")
    assert rep.stale_instances == 1 and "1 masks differ from their instance file" in rep.summary()
    assert len(json.loads((tmp_path / "edited.json").read_text())["annotations"]) == 1
    # re-imported from a class-mask folder (one instance): the old instance file goes
    (tmp_path / "png").mkdir()
    cv2.imwrite(str(tmp_path / "png" / "img_a.png"), rect(10, 5, 25, 15))
    import_masks(ds, tmp_path / "png", fmt="png")
    assert read_instances(ds, row["mask"]) is None and not (ds / instances_path(row["mask"])).exists()


def test_zipped_exports_as_downloaded(ds, tmp_path):  # noqa: F811
    """CVAT for images 1.1, Segmentation mask 1.1 and COCO 1.0, zipped with the folders CVAT puts in."""
    cvat = tmp_path / "task_1_annotations_cvat for images 1.1.zip"
    with zipfile.ZipFile(cvat, "w") as f:
        f.write(DATA / "cvat-xml" / "annotations.xml", "annotations.xml")
        f.writestr("images/img_a.jpg", b"")  # CVAT zips the images beside it when asked
    rep = import_masks(ds, cvat, fmt="cvat-xml", labels=["arm"])
    assert rep.imported == 3 and rep.issues == []
    coco = tmp_path / "task_1_annotations_coco 1.0.zip"
    with zipfile.ZipFile(coco, "w") as f:
        f.write(DATA / "coco" / "instances.json", "annotations/instances_default.json")
    rep = import_masks(ds, coco, fmt="coco", labels=["arm"])
    assert rep.imported == 4 and rep.issues == [] and np.array_equal(stored(ds)["img_b.jpg"], rect(2, 20, 6, 28))
    smask = tmp_path / "task_1_annotations_segmentation mask 1.1.zip"
    rgb = np.zeros((30, 40, 3), np.uint8)
    rgb[5:15, 10:25] = (250, 50, 83)  # arm in labelmap.txt
    ok, png = cv2.imencode(".png", rgb[:, :, ::-1])
    ok, empty = cv2.imencode(".png", np.zeros((30, 40, 3), np.uint8))
    with zipfile.ZipFile(smask, "w") as f:
        f.write(DATA / "cvat-png" / "labelmap.txt", "labelmap.txt")
        f.writestr("ImageSets/Segmentation/default.txt", "img_a\nimg_empty\n")
        f.writestr("SegmentationClass/img_a.png", png.tobytes())
        f.writestr("SegmentationClass/img_empty.png", empty.tobytes())
        f.writestr("SegmentationObject/img_a.png", png.tobytes())
    rep = import_masks(ds, smask, fmt="cvat-png")
    assert rep.imported == 2 and rep.issues == [] and rep.instances == 1
    assert np.array_equal(stored(ds)["img_a.jpg"], rect(10, 5, 25, 15)) and not stored(ds)["img_empty.jpg"].any()


def test_damaged_or_disagreeing_instance_files_are_reported(ds, tmp_path):  # noqa: F811
    """validate checks the .instances.npz files; export names a damaged one (file and sample) in one line."""
    doc = {"images": [{"id": 1, "file_name": "img_a.jpg", "width": 40, "height": 30}],
           "annotations": [{"id": k + 1, "image_id": 1, "category_id": 1,
                            "segmentation": [[x0, y0, x1, y0, x1, y1, x0, y1]]}
                           for k, (x0, y0, x1, y1) in enumerate([(0, 0, 5, 5), (6, 0, 12, 5), (20, 20, 39, 29)])],
           "categories": [{"id": 1, "name": "arm"}]}
    (tmp_path / "three.json").write_text(json.dumps(doc))
    import_masks(ds, tmp_path / "three.json", fmt="coco")
    row = read_samples(ds).set_index("original_name").loc["img_a.jpg"]
    npz = ds / instances_path(row["mask"])
    planes = read_instances(ds, row["mask"])
    assert planes.shape == (3, 30, 40) and validate(ds) == []

    def problems():
        return [str(p) for p in validate(ds) if "instance" in str(p)]

    npz.write_bytes(b"not an npz")
    (msg,) = problems()
    assert "not a readable" in msg and row["sample_id"] in msg
    with pytest.raises(MaskError, match=r"instances\.npz \[" + row["sample_id"] + r"\]: instance file unreadable"):
        export_masks(ds, tmp_path / "e.json", fmt="coco")
    r = CliRunner().invoke(app, ["masks", "export", str(ds), str(tmp_path / "e2.json"), "-f", "coco"])
    assert r.exit_code == 1 and r.output.startswith("error: ") and "instance file unreadable" in r.output
    assert "Traceback" not in r.output and len(r.output.strip().splitlines()) == 1
    np.savez_compressed(npz, instances=np.ones((3, 10, 10), bool))
    (msg,) = problems()
    assert "size differs" in msg and "is 10x10" in msg
    np.savez_compressed(npz, instances=planes[:2])
    msgs = problems()
    assert any("count differs" in m and "has 2, mask_instances 3" in m for m in msgs)
    assert any("does not merge to the mask" in m for m in msgs)  # the third instance's pixels are in the mask
    np.savez_compressed(npz, instances=planes)
    assert validate(ds) == []


def test_an_export_with_no_arm_at_all_is_refused_unless_empty_ok(tmp_path):
    # a COCO file listing images with no annotation at all: refused (not a segmentation export),
    # accepted with empty_ok as "no arm" on every listed image
    import json

    from pointdata.curation.masks import read_annotations
    from pointdata.curation.masks.common import MaskError

    f = tmp_path / "coco.json"
    f.write_text(json.dumps({"images": [{"id": 1, "file_name": "a.png", "width": 8, "height": 6}],
                             "annotations": [], "categories": [{"id": 1, "name": "arm"}]}))
    with pytest.raises(MaskError, match="no image has an area shape"):
        read_annotations(f, "coco", labels=["arm"])
    dec = read_annotations(f, "coco", labels=["arm"], empty_ok=True)
    assert len(dec.annotations) == 1 and not dec.annotations[0].instances
