"""masks import per format, on the hand-written examples in tests/data/masks (see its README)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from pointdata.curation.images import add_images, scan_folder
from pointdata.curation.masks import MaskError, import_masks, read_annotations
from pointdata.curation.masks.coco import mask_to_rle, rle_decode, segmentation_to_mask, string_to_counts
from pointdata.curation.masks.cvat import cvat_rle_decode, cvat_rle_encode
from pointdata.curation.masks.labelstudio import brush_decode, brush_encode, mask_to_brush
from pointdata.dataset import read_samples, validate
from tests.test_add_images import make_images

DATA = Path(__file__).parent / "data" / "masks"
NAMES = ("img_a.jpg", "img_b.jpg", "img_c.jpg", "img_empty.jpg")


@pytest.fixture
def ds(tmp_path) -> Path:
    """A dataset of the four 40x30 example images, stored at 40x30 too (so masks compare pixel for pixel)."""
    src = make_images(tmp_path / "shots", names=NAMES, size_wh=(40, 30))
    add_images(scan_folder(src, participant="P01", environment="lab"), tmp_path / "ds", size_hw=(30, 40))
    return tmp_path / "ds"


def stored(ds: Path) -> dict[str, np.ndarray]:
    df = read_samples(ds)
    return {n: cv2.imread(str(ds / m), cv2.IMREAD_UNCHANGED) for n, m in zip(df["original_name"], df["mask"]) if isinstance(m, str)}


def rect(x0, y0, x1, y1) -> np.ndarray:
    m = np.zeros((30, 40), np.uint8)
    m[y0:y1, x0:x1] = 255
    return m


# --- codecs against pycocotools and the documented layouts -------------------------------------------

def test_coco_rle_matches_pycocotools():
    """Export encodes with pycocotools; the validating decoder reads what pycocotools writes."""
    mu = pytest.importorskip("pycocotools.mask")
    rng = np.random.default_rng(1)
    for _ in range(50):
        h, w = rng.integers(1, 30, 2)
        m = rng.uniform(size=(h, w)) < rng.uniform()
        ref = mu.encode(np.asfortranarray(m.astype(np.uint8)))
        rle = mask_to_rle(m)
        assert rle["size"] == [h, w] and isinstance(rle["counts"], str)
        assert np.array_equal(segmentation_to_mask(rle, int(w), int(h)), m)  # a JSON round trip of the export
        counts = string_to_counts(ref["counts"])
        assert np.array_equal(rle_decode(counts, h, w), m)
        un = mu.frPyObjects({"size": [int(h), int(w)], "counts": counts}, int(h), int(w))  # uncompressed form
        assert np.array_equal(mu.decode(un).astype(bool), m)


def test_convention_coco_rle_is_column_major():
    m = rle_decode([1, 2, 3], 2, 3)  # 2 rows x 3 cols; runs down the columns
    assert m.tolist() == [[False, True, False], [True, False, False]]


def test_convention_cvat_rle_is_row_major_background_first():
    assert cvat_rle_decode([0, 2, 4], 3, 2).tolist() == [[True, True, False], [False, False, False]]
    assert cvat_rle_encode(np.array([[1, 1, 0], [0, 0, 0]], bool)) == [0, 2, 4]


def test_labelstudio_brush_bitstream_by_hand():
    # 2 values: 32-bit count=2, word size 8 (00111), run sizes 3,4,8,16 (0010 0011 0111 1111),
    # then one run chunk: flag 1, size index 00, length-1 = 001 (3 bits), value 255.
    bits = f"{2:032b}" + "00111" + "0010" + "0011" + "0111" + "1111" + "1" + "00" + "001" + "11111111"
    bits += "0" * (8 - len(bits) % 8)  # the converter pads 1..8 bits
    raw = [int(bits[i:i + 8], 2) for i in range(0, len(bits), 8)]
    assert brush_decode(raw).tolist() == [255, 255]
    assert brush_encode(np.array([255, 255], np.uint8)) == raw
    rng = np.random.default_rng(0)
    v = np.repeat(rng.integers(0, 3, 500).astype(np.uint8) * 100, rng.integers(1, 300, 500))
    assert np.array_equal(brush_decode(brush_encode(v)), v)


# --- formats -----------------------------------------------------------------------------------------

def test_coco_polygons_uncompressed_and_compressed_rle(ds):
    rep = import_masks(ds, DATA / "coco" / "instances.json", fmt="coco", labels=["arm"])
    assert rep.issues == [] and rep.imported == 4 and rep.empty == 1 and rep.ignored_labels == 1
    got = stored(ds)
    assert np.array_equal(got["img_a.jpg"], rect(10, 5, 25, 15) | rect(30, 20, 34, 24))
    assert np.array_equal(got["img_b.jpg"], rect(2, 20, 6, 28))
    assert np.array_equal(got["img_c.jpg"], rect(10, 5, 25, 15))
    assert not got["img_empty.jpg"].any()  # listed with no annotation: a label, all zero
    df = read_samples(ds).set_index("original_name")
    assert df["mask_instances"].to_dict() == {"img_a.jpg": 2, "img_b.jpg": 1, "img_c.jpg": 1, "img_empty.jpg": 0}
    assert validate(ds) == []


def test_coco_all_labels_by_default(ds):
    import_masks(ds, DATA / "coco" / "instances.json", fmt="coco")
    assert stored(ds)["img_c.jpg"][0:2, 0:2].all()  # the "phone" square counts when no --label given


def test_cvat_xml_polygon_and_mask(ds):
    rep = import_masks(ds, DATA / "cvat-xml", fmt="cvat-xml", labels=["arm"])
    assert rep.issues == [] and rep.imported == 3 and rep.ignored_labels == 1
    got = stored(ds)
    assert np.array_equal(got["img_a.jpg"], rect(10, 5, 25, 15))
    exp = np.zeros((30, 40), np.uint8)
    exp[20, 2:5] = 255
    exp[21, 3:5] = 255
    exp[22, 4] = 255
    exp[1, 31:33] = 255
    assert np.array_equal(got["img_b.jpg"], exp)
    assert not got["img_empty.jpg"].any()


def test_cvat_png_segmentation_mask(ds, tmp_path):
    exp = tmp_path / "smask"
    (exp / "SegmentationClass").mkdir(parents=True)
    (exp / "labelmap.txt").write_text((DATA / "cvat-png" / "labelmap.txt").read_text())
    rgb = np.zeros((30, 40, 3), np.uint8)
    rgb[5:15, 10:25] = (250, 50, 83)  # arm
    rgb[0:3, 0:3] = (61, 245, 61)  # phone
    cv2.imwrite(str(exp / "SegmentationClass" / "img_a.png"), rgb[:, :, ::-1])
    cv2.imwrite(str(exp / "SegmentationClass" / "img_empty.png"), np.zeros((30, 40, 3), np.uint8))
    bad = rgb.copy()
    bad[29, 39] = (1, 2, 3)  # not a labelmap colour
    cv2.imwrite(str(exp / "SegmentationClass" / "img_b.png"), bad[:, :, ::-1])
    rep = import_masks(ds, exp, fmt="cvat-png")  # arm = every label but background
    assert rep.imported == 2 and [i.kind for i in rep.issues] == ["bad-values"]
    got = stored(ds)
    assert np.array_equal(got["img_a.jpg"], rect(10, 5, 25, 15) | rect(0, 0, 3, 3))
    import_masks(ds, exp, fmt="cvat-png", labels=["arm"])
    assert np.array_equal(stored(ds)["img_a.jpg"], rect(10, 5, 25, 15))


def test_labelstudio_brush_and_polygon(ds, tmp_path):
    doc = json.loads((DATA / "labelstudio" / "polygons.json").read_text())
    m = rect(2, 20, 6, 28) > 0
    doc.append({"id": 4, "data": {"image": "/data/upload/1/deadbeef-img_b.jpg"}, "annotations": [{"id": 104, "result": [
        {"type": "brushlabels", "original_width": 40, "original_height": 30,
         "value": {"format": "rle", "rle": mask_to_brush(m), "brushlabels": ["arm"]}}]}]})
    p = tmp_path / "ls.json"
    p.write_text(json.dumps(doc))
    rep = import_masks(ds, p, fmt="labelstudio")
    assert rep.imported == 3
    assert [(i.kind, i.item.split()[1]) for i in rep.issues] == [("not-annotated", "id=3")]
    got = stored(ds)
    assert np.array_equal(got["img_a.jpg"], rect(10, 5, 25, 15))
    assert np.array_equal(got["img_b.jpg"], rect(2, 20, 6, 28))
    assert not got["img_empty.jpg"].any()


def test_png_folder_matched_by_file_name(ds, tmp_path):
    f = tmp_path / "pngs"
    f.mkdir()
    cv2.imwrite(str(f / "img_a.png"), rect(10, 5, 25, 15))
    cv2.imwrite(str(f / "img_b.png"), (rect(2, 20, 6, 28) > 0).astype(np.uint8))  # 0/1 accepted
    cv2.imwrite(str(f / "img_c.png"), np.full((30, 40), 128, np.uint8))  # not binary: refused
    cv2.imwrite(str(f / "stranger.png"), rect(0, 0, 1, 1))
    rep = import_masks(ds, f, fmt="png")
    assert rep.imported == 2
    assert sorted(i.kind for i in rep.issues) == ["bad-values", "no-match"]
    got = stored(ds)
    assert np.array_equal(got["img_b.jpg"], rect(2, 20, 6, 28))
    assert "img_c.jpg" not in got


def test_resized_to_stored_size_nearest(tmp_path):
    src = make_images(tmp_path / "hd", names=("big.jpg",), size_wh=(160, 120))
    add_images(scan_folder(src, participant="P01", environment="lab"), tmp_path / "ds", size_hw=(30, 40))
    f = tmp_path / "m"
    f.mkdir()
    big = np.zeros((120, 160), np.uint8)
    big[40:80, 40:120] = 255
    cv2.imwrite(str(f / "big.png"), big)
    import_masks(tmp_path / "ds", f, fmt="png")
    got = stored(tmp_path / "ds")["big.jpg"]
    assert got.shape == (30, 40) and set(np.unique(got)) == {0, 255}
    assert np.array_equal(got, rect(10, 10, 30, 20))
    assert validate(tmp_path / "ds") == []


def test_unknown_format_and_missing_file(ds):
    with pytest.raises(MaskError, match="unknown mask format"):
        import_masks(ds, DATA / "coco" / "instances.json", fmt="v7")
    with pytest.raises(MaskError, match="no such file"):
        read_annotations(DATA / "nope.json", "coco")


def test_labelstudio_brush_matches_label_studio_converter():
    """Byte-identical to label-studio-converter's brush.py (mask2rle / decode_rle) when it is installed."""
    import importlib.util

    spec = importlib.util.find_spec("label_studio_converter")
    if spec is None or not spec.submodule_search_locations:
        pytest.skip("label-studio-converter not installed (pip install --no-deps label-studio-converter to run)")
    path = Path(list(spec.submodule_search_locations)[0]) / "brush.py"
    mod_spec = importlib.util.spec_from_file_location("_ls_brush", path)  # brush.py alone: the package pulls in the SDK
    ref = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(ref)
    rng = np.random.default_rng(2)
    for t in range(20):
        h, w = rng.integers(1, 50, 2)
        m = (rng.uniform(size=(h, w)) < rng.uniform()).astype(np.uint8) * 255
        assert mask_to_brush(m > 0) == ref.mask2rle(m)
        assert np.array_equal(brush_decode(ref.mask2rle(m)), ref.decode_rle(ref.mask2rle(m)))
    full = np.full((300, 300), 255, np.uint8)  # a run longer than 2**16 values
    assert mask_to_brush(full > 0) == ref.mask2rle(full)


def test_cvat_rle_matches_cvats_own_conversion():
    """CVAT's MaskConverter.cvat_rle_to_dm_rle reads the box RLE as COCO counts of size [w, h] and
    transposes; doing exactly that with pycocotools must give our decoding."""
    mu = pytest.importorskip("pycocotools.mask")
    rng = np.random.default_rng(3)
    for _ in range(30):
        bh, bw = (int(v) for v in rng.integers(1, 20, 2))
        box = rng.uniform(size=(bh, bw)) < 0.5
        counts = cvat_rle_encode(box)
        rle = mu.frPyObjects([{"counts": counts, "size": [bw, bh]}], h=bh, w=bw)[0]
        cvat_way = mu.decode(rle).transpose().astype(bool)
        assert np.array_equal(cvat_rle_decode(counts, bw, bh), cvat_way)
        assert np.array_equal(cvat_way, box)
