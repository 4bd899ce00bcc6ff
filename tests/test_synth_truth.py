"""Synthetic S / H / depth truth: written in the formats users import, and right about the scene."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pandas as pd

from pointdata.synth import SynthConfig, synthesize
from pointdata.synth.sets import small_camera

CAM = small_camera(160, 120)


def _images(session_dir):
    from mcap_ros2.reader import read_ros2_messages

    return [bytes(m.ros_msg.data) for m in read_ros2_messages(str(session_dir / "recording.mcap"),
                                                              topics=["/camera/image/compressed"])]


def test_truth_does_not_change_the_recording_and_depth_is_where_the_finger_is(tmp_path):
    cfg = SynthConfig(seconds=8.0, fps=5, seed=1, camera=CAM, scenes=True, session="s")
    a = synthesize(tmp_path / "a", cfg).directory
    b = synthesize(tmp_path / "b", replace(cfg, truth=False)).directory
    assert _images(a) == _images(b) and not (b / "truth").exists()
    truth = pd.read_parquet(a / "truth.parquet")
    depth_files = sorted((a / "truth" / "depth").glob("*.png"))
    assert [f.name for f in depth_files] == [f"{i:06d}.png" for i in truth["frame_index"]]
    errs = []
    for f, (_, t) in zip(depth_files, truth.iterrows()):
        d = cv2.imread(str(f), cv2.IMREAD_UNCHANGED)
        assert d.dtype == np.uint16 and d.shape == (CAM.height, CAM.width) and (d > 0).all()
        u, v = int(round(t["u_px"])), int(round(t["v_px"]))
        if 0 <= u < CAM.width and 0 <= v < CAM.height:
            errs.append(abs(d[v, u] / 1000.0 - t["x_m"]))  # x_m of the camera frame = z of the optical frame
    assert len(errs) > 10 and np.median(errs) < 0.03  # the fingertip pixel holds the fingertip's depth


def test_masks_and_labels_import_through_the_users_importers(tmp_path):
    from pointdata.curation.labels import import_labels
    from pointdata.curation.masks import import_masks
    from pointdata.dataset import Dataset
    from pointdata.ingest import ingest

    d = synthesize(tmp_path / "s", SynthConfig(seconds=12.0, fps=5, seed=2, camera=CAM, scenes=True)).directory
    ingest([d], tmp_path / "ds", size_hw=(60, 80), progress=False)
    rep = import_masks(tmp_path / "ds", d / "truth" / "masks.json", fmt="coco")
    assert rep.imported == 60 and not rep.issues
    lr = import_labels(tmp_path / "ds", d / "truth" / "labels.csv", "csv")
    assert lr.imported == 60
    s = Dataset.open(tmp_path / "ds").samples.set_index("frame_index")
    truth = pd.read_parquet(d / "truth.parquet").set_index("frame_index")
    assert (s["pointing"].astype(bool) == truth["pointing"]).all()
    assert truth["pointing"].any() and not truth["pointing"].all() and truth["phase"].nunique() >= 3
    # a pointing frame's mask holds the arm at the fingertip; "arm down" frames with no lifted arm have an empty mask
    hits = []
    for i, row in s.iterrows():
        m = cv2.imread(str(tmp_path / "ds" / row["mask"]), cv2.IMREAD_GRAYSCALE)
        if truth.at[i, "phase"] == "down" and not truth.at[i, "second_person"]:
            continue
        if truth.at[i, "pointing"]:
            u, v = truth.at[i, "u_px"] * 80 / 160, truth.at[i, "v_px"] * 60 / 120
            if 1 <= u < 79 and 1 <= v < 59:
                hits.append(m[int(v) - 1:int(v) + 2, int(u) - 1:int(u) + 2].max() == 255)
    assert len(hits) > 5 and np.mean(hits) > 0.8
    tags = set(t for ts in s["tags"] for t in ts)
    assert tags & {"multi-user", "sitting", "dual-arm", "gloves", "out-of-frame"}
