"""Arm crops: boxes from masks (ground truth or predicted), margins, empty masks, the view and its reader."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.curation.crops import (
    CropConfig,
    CropError,
    CropView,
    build_crops,
    expand_box,
    iter_crops,
    mask_box,
    view_path,
)
from pointdata.dataset import read_samples
from pointdata.dataset.schema import SAMPLES_FILE
from pointdata.dataset.writer import write_samples
from tests.factories import make_dataset

H, W = 288, 384
# frame -> arm rectangle (x0, y0, x1, y1) in its mask; None: all-zero mask (no arm); "-": no mask
MASKS = {0: (100, 50, 160, 130), 1: (0, 0, 40, 30), 2: None, 3: (300, 200, 384, 288), 4: "-", 5: (10, 10, 11, 11)}


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("crops")
    ds = make_dataset(root, {"c1": {"participant": "P01", "seconds": 7 / 30}})
    df = read_samples(ds)
    (ds / "masks").mkdir()
    for i, rect in MASKS.items():
        if rect == "-":
            continue
        m = np.zeros((H, W), np.uint8)
        if rect is not None:
            x0, y0, x1, y1 = rect
            m[y0:y1, x0:x1] = 255
        rel = f"masks/c1_{i:06d}.png"
        cv2.imwrite(str(ds / rel), m)
        df.loc[i, "mask"] = rel
    df["pointing"] = [True, False, False, True, True, False, None]  # frame 6 is not in H
    df["extra"] = 1
    write_samples(ds / SAMPLES_FILE, df)
    return ds


@pytest.fixture
def ds(base, tmp_path) -> Path:
    return Path(shutil.copytree(base, tmp_path / "ds"))


def test_mask_box_is_tight_and_exclusive():
    m = np.zeros((20, 30), np.uint8)
    m[5:9, 10:17] = 255
    assert mask_box(m) == (10, 5, 17, 9)
    assert mask_box(np.zeros((4, 4), np.uint8)) is None
    soft = np.zeros((10, 10), np.uint8)
    soft[2, 3], soft[7, 8] = 200, 100  # predicted probabilities: only >= threshold counts
    assert mask_box(soft, threshold=128) == (3, 2, 4, 3)
    assert mask_box(soft, threshold=50) == (3, 2, 9, 8)


def test_expand_box_margin_square_clip():
    # 60 x 80 box, 10 % margin each side -> 72 x 96, same centre
    assert expand_box((100, 50, 160, 130), W, H, CropConfig(margin=0.1)) == (94, 42, 166, 138)
    x0, y0, x1, y1 = expand_box((100, 50, 160, 130), W, H, CropConfig(margin=0.0, square=True))
    assert (x1 - x0, y1 - y0) == (80, 80) and (x0 + x1) / 2 == 130
    assert expand_box((0, 0, 40, 30), W, H, CropConfig(margin=0.5)) == (0, 0, 60, 45)  # clipped at the corner
    x0, y0, x1, y1 = expand_box((10, 10, 11, 11), W, H, CropConfig(margin=0.0, min_size_px=8))
    assert (x1 - x0, y1 - y0) == (8, 8)
    with pytest.raises(CropError):
        CropConfig(empty="drop")  # type: ignore[arg-type]


def test_build_crops_from_ground_truth(ds):
    rep = build_crops(ds, "arm", config=CropConfig(margin=0.1))
    assert rep.selected == 6  # H only
    assert rep.no_arm == ["c1:000002"] and rep.no_mask == ["c1:000004"] and rep.cropped == 4
    view = pq.read_table(view_path(ds, "arm")).to_pandas().set_index("sample_id")
    assert list(view.index) == ["c1:000000", "c1:000001", "c1:000003", "c1:000005"]
    assert tuple(view.loc["c1:000000", ["x0", "y0", "x1", "y1"]]) == (94, 42, 166, 138)
    assert tuple(view.loc["c1:000003", ["x0", "y0", "x1", "y1"]]) == (292, 191, 384, 288)  # clipped
    assert view.loc["c1:000001", "pointing"] == False  # noqa: E712
    assert view["has_arm"].all() and view.loc["c1:000000", "image"] == "images/c1/000000.jpg"
    # every box holds its whole mask
    for sid, r in view.iterrows():
        i = int(sid.split(":")[1])
        x0, y0, x1, y1 = MASKS[i]
        assert r.x0 <= x0 and r.y0 <= y0 and r.x1 >= x1 and r.y1 >= y1
    # nothing copied: the view is a table of boxes, the images folder is unchanged
    assert not any((ds / "views").glob("*.jpg"))


def test_empty_full_keeps_no_arm_samples(ds):
    rep = build_crops(ds, "arm", config=CropConfig(empty="full"))
    assert rep.cropped == 5 and rep.no_arm == ["c1:000002"]
    view = pq.read_table(view_path(ds, "arm")).to_pandas().set_index("sample_id")
    r = view.loc["c1:000002"]
    assert (r.x0, r.y0, r.x1, r.y1, bool(r.has_arm)) == (0, 0, W, H, False)


def test_where_and_overwrite(ds):
    build_crops(ds, "p", where="pointing == True")
    assert set(pq.read_table(view_path(ds, "p")).column("sample_id").to_pylist()) == {"c1:000000", "c1:000003"}
    with pytest.raises(CropError, match="exists"):
        build_crops(ds, "p")
    assert build_crops(ds, "p", overwrite=True, h_only=False).selected == 7


def test_wrong_size_ground_truth_mask_is_reported(ds):
    cv2.imwrite(str(ds / "masks/c1_000000.png"), np.full((10, 10), 255, np.uint8))
    rep = build_crops(ds, "arm")
    assert len(rep.bad_mask) == 1 and rep.bad_mask[0].startswith("c1:000000") and "10x10" in rep.bad_mask[0]


def test_predicted_masks_folder(ds, tmp_path):
    pred = tmp_path / "pred"
    (pred / "c1").mkdir(parents=True)
    m = np.zeros((H // 2, W // 2), np.uint8)  # half-size soft prediction: resized to the stored size
    m[25:65, 50:80] = 180
    cv2.imwrite(str(pred / "c1" / "000000.png"), m)          # <session>/<frame>.png
    cv2.imwrite(str(pred / "c1_000001.png"), np.zeros((H, W), np.uint8))  # <sample_id>.png, no arm
    rep = build_crops(ds, "pred", masks=pred, config=CropConfig(margin=0.0))
    assert rep.cropped == 1 and rep.no_arm == ["c1:000001"] and len(rep.no_mask) == 4
    view = pq.read_table(view_path(ds, "pred")).to_pandas()
    assert tuple(view.loc[0, ["x0", "y0", "x1", "y1"]]) == (100, 50, 160, 130)
    assert view.loc[0, "mask"] == str((pred / "c1" / "000000.png").resolve())
    with pytest.raises(CropError, match="not found"):
        build_crops(ds, "x", masks=tmp_path / "missing")


def test_reader_yields_crops_of_the_stored_image(ds):
    build_crops(ds, "arm", config=CropConfig(margin=0.1))
    view = CropView(ds, "arm")
    assert len(view) == 4 and view.meta["config"]["margin"] == 0.1
    c = view[0]
    img = cv2.imread(str(ds / "images/c1/000000.jpg"))
    assert c.sample_id == "c1:000000" and c.pointing is True and c.box == (94, 42, 166, 138)
    np.testing.assert_array_equal(c.image, img[42:138, 94:166])
    rgb = CropView(ds, "arm", size=(64, 48), rgb=True)[0].image
    assert rgb.shape == (64, 48, 3)
    np.testing.assert_array_equal(rgb[..., ::-1], cv2.resize(img[42:138, 94:166], (48, 64), interpolation=cv2.INTER_LINEAR))
    assert [c.sample_id for c in iter_crops(ds, "arm")] == list(view.rows["sample_id"])
    with pytest.raises(CropError, match="no such crop view"):
        CropView(ds, "nope")
    with pytest.raises(CropError, match="bad view name"):
        view_path(ds, "../x")


def test_cli_crops(ds):
    r = CliRunner()
    res = r.invoke(app, ["crops", str(ds), "--name", "arm", "--margin", "0.2"])
    assert res.exit_code == 0, res.output
    assert "4 crops of 6" in res.output and "no arm (all-zero mask): 1 left out" in res.output and "no mask: 1" in res.output
    res = r.invoke(app, ["crops", str(ds), "--name", "arm"])
    assert res.exit_code == 1 and "--overwrite" in res.output
    res = r.invoke(app, ["crops", str(ds), "--empty", "nope"])
    assert res.exit_code == 2 and "--empty" in res.output and "'nope' is not one of" in res.output


@settings(max_examples=200, deadline=None)
@given(x0=st.integers(0, W - 1), y0=st.integers(0, H - 1), bw=st.integers(1, W), bh=st.integers(1, H),
       margin=st.floats(0, 1), square=st.booleans())
def test_convention_box_holds_the_mask_and_stays_in_the_image(x0, y0, bw, bh, margin, square):
    x1, y1 = min(x0 + bw, W), min(y0 + bh, H)
    cfg = CropConfig(margin=margin, square=square)
    m = np.zeros((H, W), np.uint8)
    m[y0:y1, x0:x1] = 255
    box = mask_box(m)
    assert box == (x0, y0, x1, y1)
    a0, b0, a1, b1 = expand_box(box, W, H, cfg)
    assert 0 <= a0 <= x0 and 0 <= b0 <= y0 and x1 <= a1 <= W and y1 <= b1 <= H
    # the margin is there unless the image border cuts it
    want_w, want_h = (x1 - x0) * (1 + 2 * margin), (y1 - y0) * (1 + 2 * margin)
    if square:
        want_w = want_h = max(want_w, want_h)
    if 0 < a0 and a1 < W:
        assert a1 - a0 >= want_w - 1e-6
    if 0 < b0 and b1 < H:
        assert b1 - b0 >= want_h - 1e-6
