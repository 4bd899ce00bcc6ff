"""masks import on real exports (tests/data/annotations, PROVENANCE.md there), checked against an
independent decode: pycocotools' own COCO reader, and label-studio-converter's brush decoder when it
is installed. The two large exports are read in place from ../shared/fixtures (skipped without it).
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import warnings
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.curation.images import add_images, scan_folder
from pointdata.curation.masks import export_masks, import_masks, read_annotations, read_instances
from pointdata.curation.masks.common import resize_nearest
from pointdata.dataset import read_samples, validate

HERE = Path(__file__).parent / "data" / "annotations"
SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "fixtures" / "annotations"


def fixture(name: str) -> Path:
    for base in (HERE, SHARED):
        if (base / name).is_dir():
            return base / name
    pytest.skip(f"{name}: real export not copied into tests/data/annotations and ../shared/fixtures is absent")


def placeholders(folder: Path, sizes: dict[str, tuple[int, int]]) -> Path:
    """Blank images of the names and (width, height) an export states (the repositories ship none)."""
    for name, (w, h) in sizes.items():
        p = folder / name
        p.parent.mkdir(parents=True, exist_ok=True)
        assert cv2.imwrite(str(p), np.zeros((h, w, 3), np.uint8))
    return folder


def dataset(tmp_path: Path, images: Path, size_hw=(48, 64)) -> Path:
    ds = tmp_path / "ds"
    add_images(scan_folder(images, participant="P01", environment="lab"), ds, size_hw=size_hw, save=False)
    return ds


def masks_by_name(ds: Path) -> dict[str, tuple[np.ndarray, int, np.ndarray | None]]:
    df = read_samples(ds)
    out = {}
    for n, m, k in zip(df["original_name"], df["mask"], df["mask_instances"]):
        if isinstance(m, str):
            out[n] = (cv2.imread(str(ds / m), cv2.IMREAD_UNCHANGED) > 0, int(k), read_instances(ds, m))
    return out


def coco_reference(path: Path) -> dict[str, list[np.ndarray]]:
    """Per image file name, every annotation's mask as pycocotools' COCO API decodes it."""
    from pycocotools.coco import COCO

    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        coco = COCO(str(path))
        out = {}
        for iid, im in coco.imgs.items():
            anns = coco.loadAnns(coco.getAnnIds(imgIds=[iid], iscrowd=None))
            out[im["file_name"]] = [coco.annToMask(a).astype(bool) for a in sorted(anns, key=lambda a: a["id"])]
    return out


def check_stored(ds: Path, expected: dict[str, list[np.ndarray]]) -> None:
    """The stored mask is the or of the expected instances, resized; instances kept one by one."""
    got = masks_by_name(ds)
    assert set(got) == set(expected)
    df = read_samples(ds).set_index("original_name")
    for name, inst in expected.items():
        m, k, planes = got[name]
        sw, sh = int(df.loc[name, "width"]), int(df.loc[name, "height"])
        assert k == len(inst), name
        merged = np.logical_or.reduce(inst) if inst else np.zeros((sh, sw), bool)
        assert np.array_equal(m, resize_nearest(merged.astype(np.uint8), sw, sh) > 0), name
        if len(inst) > 1:
            assert planes is not None and len(planes) == len(inst)
            for p, i in zip(planes, inst):
                assert np.array_equal(p, resize_nearest(i.astype(np.uint8), sw, sh) > 0), name
        else:
            assert planes is None


# --- COCO ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("folder,fname", [("coco_val2017_1img", "instances_val2017_1img-sample.json"),
                                          ("coco_panopticapi", "panoptic_coco_detection_format.json")])
def test_coco_official_files_match_pycocotools(tmp_path, folder, fname):
    """val2017 sample: 15 polygons + an iscrowd uncompressed RLE; panopticapi: 50 compressed RLEs."""
    src = fixture(folder) / fname
    doc = json.loads(src.read_text())
    ref = coco_reference(src)
    dec = read_annotations(src, "coco")
    assert dec.issues == [] and dec.non_area == {}
    by_name = {a.name: a.instances for a in dec.annotations}
    assert by_name.keys() == ref.keys()
    for name, inst in ref.items():  # every instance, to the pixel, in file order
        assert len(by_name[name]) == len(inst) and all(np.array_equal(a, b) for a, b in zip(by_name[name], inst))
    sizes = {im["file_name"]: (im["width"], im["height"]) for im in doc["images"]}
    w, h = next(iter(sizes.values()))
    ds = dataset(tmp_path, placeholders(tmp_path / "img", sizes), size_hw=(h, w))  # the first at full size
    rep = import_masks(ds, src, fmt="coco")
    assert rep.issues == [] and rep.imported == len(ref) and rep.instances == len(doc["annotations"])
    check_stored(ds, ref)
    assert validate(ds) == []


def test_coco_cvat_export_138_real_images(tmp_path):
    """CVAT "COCO 1.0" export with its images, as a zip (annotations/instances_default.json + images/)."""
    src = fixture("coco_cvat_dental")
    ref = coco_reference(src / "instances_default.json")
    z = tmp_path / "task_7-coco 1.0.zip"
    with zipfile.ZipFile(z, "w") as f:
        f.write(src / "instances_default.json", "annotations/instances_default.json")
        for p in sorted((src / "images").iterdir()):
            f.write(p, f"images/{p.name}")
    ds = dataset(tmp_path, src / "images", size_hw=(64, 64))
    rep = import_masks(ds, z, fmt="coco")
    assert rep.issues == [] and rep.imported == 138 and rep.instances == 174 and rep.warnings == []
    check_stored(ds, ref)
    rep = import_masks(ds, z, fmt="coco", labels=["CShaped"])
    n = sum(1 for a in json.loads((src / "instances_default.json").read_text())["annotations"] if a["category_id"] == 1)
    assert rep.instances == n and rep.ignored_labels == 174 - n


# --- CVAT for images 1.1, project export with subsets ----------------------------------------------

def test_cvat_project_export_with_subsets(tmp_path):
    src = fixture("cvat_xml_datumaro")
    ds = dataset(tmp_path, src / "images")  # original_name Train/img0.jpg ...
    rep = import_masks(ds, src, fmt="cvat-xml")
    # label1 is drawn as polygons (img1) and as boxes (img0); label2 only as polylines and points.
    assert rep.imported == 3 and rep.non_area == {"box": 3, "points": 3, "polyline": 3}
    assert sorted((i.kind, i.item.split("'")[1]) for i in rep.issues) == [
        ("no-area", "Test/img0.jpg"), ("no-area", "Train/img0.jpg"), ("no-area", "Validation/img0.jpg")]
    assert "9 shapes that are not areas ignored" in rep.summary()
    from pycocotools import mask as mu

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        tri = mu.decode(mu.frPyObjects([[1, 2, 3, 4, 6, 5]], 10, 10))[:, :, 0].astype(bool)
    check_stored(ds, {f"{s}/img1.jpg": [tri] for s in ("Test", "Train", "Validation")})
    with pytest.raises(Exception, match="label 'label2' has only 3 points, 3 polyline"):
        import_masks(ds, src, fmt="cvat-xml", labels=["label2"])


def test_cvat_subset_must_match_the_folder_or_session(tmp_path):
    """One subset added as its own session: its images match by <session>/<name>; the other
    subsets' images of the same file names are not taken for them."""
    src = fixture("cvat_xml_datumaro")
    shutil.copytree(src / "images" / "Train", tmp_path / "Train")
    ds = dataset(tmp_path, tmp_path / "Train")  # session "Train", original_name img1.jpg
    rep = import_masks(ds, src, fmt="cvat-xml", labels=["label1"])
    assert rep.imported == 1 and set(masks_by_name(ds)) == {"img1.jpg"}
    miss = sorted(i.item for i in rep.issues if i.kind == "no-match")
    assert miss == ["image id=1 'Test/img1.jpg'", "image id=1 'Validation/img1.jpg'"]
    assert all("not under a folder or session named" in i.message for i in rep.issues if i.kind == "no-match")


def test_cvat_project_export_zip_with_images(tmp_path):
    """The zip as CVAT downloads a project export: annotations.xml + images/<Subset>/."""
    src = fixture("cvat_xml_datumaro")
    z = tmp_path / "project_3_dataset_cvat.zip"
    with zipfile.ZipFile(z, "w") as f:
        for p in sorted(src.rglob("*")):
            if p.is_file():
                f.write(p, p.relative_to(src).as_posix())
    ds = dataset(tmp_path, src / "images")
    rep = import_masks(ds, z, fmt="cvat-xml", labels=["label1"])
    assert rep.imported == 3 and {i.file for i in rep.issues} == {f"{z}!annotations.xml"}


# --- Label Studio ----------------------------------------------------------------------------------

def ls_polygon_reference(path: Path) -> dict[str, list[np.ndarray]]:
    """Percent vertices -> pixels as label-studio-converter's COCO export does (x * w / 100), then pycocotools."""
    from pycocotools import mask as mu

    out = {}
    for task in json.loads(path.read_text()):
        name = task["file_upload"].split("-", 1)[1] if task["data"]["image"] == "/image2" else Path(task["data"]["image"]).name
        inst = []
        for r in task["annotations"][0]["result"]:
            if r["type"] == "polygonlabels":
                w, h = r["original_width"], r["original_height"]
                xy = [v for x, y in r["value"]["points"] for v in (x * w / 100, y * h / 100)]
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", DeprecationWarning)
                    inst.append(mu.decode(mu.frPyObjects([xy], h, w))[:, :, 0].astype(bool))
        out[name] = inst
    return out


@pytest.mark.parametrize("folder,fname,name,size,non_area", [
    ("ls_sdk_polygon", "data.json", "test_image1.jpg", (500, 320), {"keypointlabels": 2, "rectanglelabels": 1}),
    ("ls_conv_polygon", "data_polygons.json", "000000000025.jpg", (640, 426), {}),  # data.image "/image2": file_upload
    ("ls_conv_jsonmin", "data.json", "example.png", (128, 128), {}),  # /data/upload/29/example.png
])
def test_labelstudio_polygon_exports(tmp_path, folder, fname, name, size, non_area):
    src = fixture(folder) / fname
    ds = dataset(tmp_path, placeholders(tmp_path / "img", {name: size}), size_hw=(size[1], size[0]))
    rep = import_masks(ds, src, fmt="labelstudio")
    assert rep.issues == [] and rep.imported == 1 and rep.instances == 1 and rep.non_area == non_area
    check_stored(ds, ls_polygon_reference(src))
    if non_area:
        assert "3 shapes that are not areas ignored: 2 keypointlabels, 1 rectanglelabels" in rep.summary()
        with pytest.raises(Exception, match="label 'rectangle_label' has only 1 rectanglelabels"):
            import_masks(ds, src, fmt="labelstudio", labels=["rectangle_label"])


def test_labelstudio_file_upload_name_kept_as_alternative(tmp_path):
    """A sample named as uploaded (hash prefix and all) still matches."""
    src = fixture("ls_conv_polygon") / "data_polygons.json"
    ds = dataset(tmp_path, placeholders(tmp_path / "img", {"e97d4735-000000000025.jpg": (640, 426)}))
    assert import_masks(ds, src, fmt="labelstudio").imported == 1


def test_labelstudio_image_names_from_urls():
    """The file name of each kind of data.image Label Studio writes; a signed cloud URL's query is not a name."""
    from pointdata.curation.masks.labelstudio import task_image_names

    cases = {
        "/data/upload/3/1a2b3c4d-arm_01.jpg": ("arm_01.jpg", "1a2b3c4d-arm_01.jpg"),
        "/data/local-files/?d=shots/arm%2002.jpg": ("arm 02.jpg",),
        "/data/local-files/?d=shots/arm_03.jpg&x=1": ("arm_03.jpg",),
        "/data/local-files/?d=shots/arm+07.jpg": ("arm+07.jpg",),
        "https://storage.googleapis.com/b/arm_04.jpg?GoogleAccessId=svc%40p.iam&Expires=9&Signature=ab%3D": ("arm_04.jpg",),
        "s3://bucket/dir/arm_05.jpg": ("arm_05.jpg",),
        "https://b.s3.amazonaws.com/arm_06.jpg?X-Amz-Credential=a%2Fb&X-Amz-SignedHeaders=host&id=7": ("arm_06.jpg",),
    }
    for url, names in cases.items():
        assert task_image_names({"data": {"image": url}}) == names, url
    assert task_image_names({"data": {"image": "/image2"}, "file_upload": "e97d4735-000000000025.jpg"}) == \
        ("000000000025.jpg", "e97d4735-000000000025.jpg")


def _converter_brush():
    spec = importlib.util.find_spec("label_studio_converter")
    if spec is None or not spec.submodule_search_locations:
        return None
    s = importlib.util.spec_from_file_location("_ls_brush", Path(list(spec.submodule_search_locations)[0]) / "brush.py")
    mod = importlib.util.module_from_spec(s)
    s.loader.exec_module(mod)
    return mod


def test_labelstudio_magic_wand_with_sibling_labels(tmp_path):
    """``magicwand`` results whose labels are in a ``labels`` result of the same id: two instances."""
    src = fixture("ls_frontend_brush") / "image_magic_wand_annotations_1.json"
    task = json.loads(src.read_text())
    name = Path(task["data"]["image"]).name
    ds = dataset(tmp_path, placeholders(tmp_path / "img", {name: (3000, 2860)}))
    rep = import_masks(ds, src, fmt="labelstudio")
    assert rep.issues == [] and rep.imported == 1 and rep.instances == 2 and rep.empty == 0
    ref = _converter_brush()
    if ref is not None:  # the converter's own decoder, alpha channel
        inst = [ref.decode_rle(r["value"]["rle"]).reshape(2860, 3000, 4)[:, :, 3] > 0
                for r in task["annotations"][0]["result"] if r["type"] == "magicwand"]
        check_stored(ds, {name: inst})
    rep = import_masks(ds, src, fmt="labelstudio", labels=["Cloud Shadow"])
    assert rep.instances == 1 and rep.ignored_labels == 1


def test_labelstudio_brush_2021_without_image_size(tmp_path):
    """An old brushlabels export with no original_width/height: shaped by the sample's original size."""
    src = fixture("ls_frontend_brush") / "image_segmentation_annotations_1.json"
    task = json.loads(src.read_text())
    name = Path(task["data"]["image"]).name
    ds = dataset(tmp_path, placeholders(tmp_path / "img", {name: (2242, 2802)}), size_hw=(64, 48))
    rep = import_masks(ds, src, fmt="labelstudio", labels=["Planet"])
    assert rep.issues == [] and rep.imported == 1 and rep.instances == 1
    m, _, _ = masks_by_name(ds)[name]
    assert 0 < m.mean() < 0.2
    ref = _converter_brush()
    if ref is None:
        pytest.skip("label-studio-converter not installed (pip install --no-deps label-studio-converter): no independent decode")
    flat = ref.decode_rle(task["annotations"][0]["result"][0]["value"]["rle"])
    check_stored(ds, {name: [flat.reshape(2802, 2242, 4)[:, :, 3] > 0]})
    # an image of another size is refused with both sizes named
    ds2 = dataset(tmp_path / "b", placeholders(tmp_path / "img2", {name: (2000, 2802)}))
    rep = import_masks(ds2, src, fmt="labelstudio")
    assert [i.kind for i in rep.issues] == ["size-mismatch"] and "2000x2802" in rep.issues[0].message


def test_labelstudio_tasks_without_annotations(tmp_path):
    src = fixture("ls_frontend_brush") / "image_segmentation_tasks.json"
    names = [Path(t["data"]["image"]).name for t in json.loads(src.read_text())]
    ds = dataset(tmp_path, placeholders(tmp_path / "img", {n: (32, 24) for n in names}))
    rep = import_masks(ds, src, fmt="labelstudio")
    assert rep.imported == 0 and [i.kind for i in rep.issues] == ["not-annotated"] * 3


# --- instances survive export -> import ------------------------------------------------------------

@pytest.mark.parametrize("fmt", ["coco", "cvat-xml"])
def test_instances_round_trip_on_real_coco(tmp_path, fmt):
    """panopticapi: 18 and 32 instances per image come back as 18 and 32, plane for plane."""
    src = fixture("coco_panopticapi") / "panoptic_coco_detection_format.json"
    sizes = {im["file_name"]: (im["width"], im["height"]) for im in json.loads(src.read_text())["images"]}
    ds = dataset(tmp_path, placeholders(tmp_path / "img", sizes))  # stored 64x48, originals 640 wide
    import_masks(ds, src, fmt="coco")
    before = masks_by_name(ds)
    assert sorted(k for _, k, _ in before.values()) == [18, 32]
    out = tmp_path / ("out.json" if fmt == "coco" else "out.xml")
    export_masks(ds, out, fmt=fmt)
    for p in (ds / "masks").rglob("*"):
        if p.is_file():
            p.unlink()
    rep = import_masks(ds, out, fmt=fmt)
    after = masks_by_name(ds)
    assert rep.issues == [] and rep.instances == sum(int((pl.any(axis=(1, 2))).sum()) for _, _, pl in before.values())
    for n, (m, k, planes) in before.items():
        keep = planes[planes.any(axis=(1, 2))]  # an instance too small for the stored size has no pixel left
        assert np.array_equal(after[n][0], m) and after[n][1] == len(keep)
        assert np.array_equal(after[n][2], keep)


def test_cli_reports_non_area_shapes_and_exit_codes(tmp_path):
    src = fixture("ls_sdk_polygon") / "data.json"
    ds = dataset(tmp_path, placeholders(tmp_path / "img", {"test_image1.jpg": (500, 320)}))
    r = CliRunner().invoke(app, ["masks", "import", str(ds), str(src), "-f", "labelstudio"])
    assert r.exit_code == 0, r.output
    assert "1 masks imported" in r.output and "3 shapes that are not areas ignored" in r.output
    r = CliRunner().invoke(app, ["masks", "import", str(ds), str(src), "-f", "labelstudio", "--label", "keypoint_label1"])
    assert r.exit_code == 1 and r.output.startswith("error:") and "keypoint_label1" in r.output
