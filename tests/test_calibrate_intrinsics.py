"""Camera intrinsics: truth recovered from exact, noisy and rendered views; bad input explained."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pointdata.calibrate import CalibrationError, calibrate_intrinsics, iter_images, parse_board
from pointdata.calibrate.intrinsics import calibrate_views, image_coverage
from pointdata.calibrate.report import intrinsics_figure, write_report
from pointdata.session import CameraIntrinsics
from pointdata.synth.calibration import (
    BoardRenderer,
    CalibSynthConfig,
    intrinsic_view_poses,
    simulate_intrinsic_views,
    synthesize_calibration,
    with_camera,
)

CAM = CalibSynthConfig().camera  # 640x480, fx 610, k1 -0.12, k2 0.05
CHARUCO = parse_board("charuco:7x5:0.04:0.03:DICT_5X5_100")
SMALL = "checkerboard:7x5:0.03"


def test_parse_board_specs():
    b = parse_board("checkerboard:9x6:0.025")
    assert (b.kind, b.cols, b.rows, b.square_m, b.n_corners) == ("checkerboard", 9, 6, 0.025, 54)
    assert np.allclose(b.object_points()[10], [0.025, 0.025, 0.0])  # corner 10 = column 1, row 1
    c = parse_board("charuco:7x5:0.04:0.03")
    assert (c.kind, c.dictionary, c.n_corners) == ("charuco", "DICT_5X5_100", 24)
    assert str(parse_board(str(c))) == str(c)
    for bad in ("checkerboard:9x6", "charuco:7x5:0.04", "charuco:7x5:0.04:0.05", "circles:4x4:0.02",
                "charuco:7x5:0.04:0.03:DICT_NOPE", "checkerboard:1x6:0.02"):
        with pytest.raises(CalibrationError, match="--board"):
            parse_board(bad)


def test_exact_corners_recover_truth_to_a_thousandth_px():
    views = simulate_intrinsic_views(CHARUCO, CAM, 10, np.random.default_rng(1))
    res = calibrate_views(views, CHARUCO, (CAM.width, CAM.height))
    c = res.camera
    for key in ("fx", "fy", "cx", "cy"):
        assert getattr(c, key) == pytest.approx(getattr(CAM, key), abs=1e-3), key
    assert np.allclose(c.distortion[:2], CAM.distortion[:2], atol=1e-5)
    assert res.rms_px < 1e-3
    assert (c.width, c.height) == (640, 480)


def test_corner_noise_03px_stays_within_1_percent():
    views = simulate_intrinsic_views(CHARUCO, CAM, 12, np.random.default_rng(2), corner_noise_px=0.3)
    res = calibrate_views(views, CHARUCO, (CAM.width, CAM.height))
    assert abs(res.camera.fx - CAM.fx) < 0.01 * CAM.fx
    assert abs(res.camera.cx - CAM.cx) < 8 and abs(res.camera.cy - CAM.cy) < 8
    assert res.rms_px == pytest.approx(0.3 * np.sqrt(2), rel=0.2)  # 2D RMS of 0.3 px per axis
    # OpenCV's 1-sigma is honest: the error is within 4 sigma
    assert abs(res.camera.fx - CAM.fx) < 4 * res.std["fx"]


def test_face_on_views_are_rejected_as_degenerate():
    views = simulate_intrinsic_views(CHARUCO, CAM, 8, np.random.default_rng(3), tilt=False)
    with pytest.raises(CalibrationError, match="squarely.*tilted"):
        calibrate_views(views, CHARUCO, (CAM.width, CAM.height))


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """10 sharp + 2 blurred checkerboard views at 320x240, plus one image without a board."""
    out = tmp_path_factory.mktemp("intr") / "cal"
    cfg = with_camera(CalibSynthConfig(board=SMALL, intrinsic_views=10, blurred_views=2), 320, 240)
    synthesize_calibration(out, cfg, parts=("intrinsics",))
    cv2.imwrite(str(out / "intrinsics" / "view_999.png"), np.full((240, 320), 128, np.uint8))
    return out, cfg.camera


def test_rendered_views_recover_truth_and_screen_bad_views(rendered, tmp_path):
    out, truth = rendered
    res = calibrate_intrinsics(iter_images(out / "intrinsics"), parse_board(SMALL))
    status = {v.name: v.status for v in res.views}
    assert status["view_010.png"] == status["view_011.png"] == "blurred"
    assert status["view_999.png"] == "no board"
    assert len(res.used) == 10
    c = res.camera
    assert abs(c.fx - truth.fx) < 0.01 * truth.fx and abs(c.fy - truth.fy) < 0.01 * truth.fy
    assert abs(c.cx - truth.cx) < 3 and abs(c.cy - truth.cy) < 3
    assert res.rms_px < 0.3
    assert 0.5 < res.coverage <= 1.0
    used = res.used[0]
    assert used.blur_px < 3.0 and 0 < used.tilt_deg < 60
    paths = write_report(tmp_path, "intrinsics", res.to_dict(), intrinsics_figure(res))
    png = cv2.imread(str(paths[1]))
    assert png is not None and png.shape[1] >= 640


def test_too_few_views_says_what_to_record(rendered, tmp_path):
    out, _ = rendered
    files = sorted((out / "intrinsics").glob("view_00[0-2].png"))
    with pytest.raises(CalibrationError, match=r"only 3 of 3 .*record 10\+ sharp views"):
        calibrate_intrinsics(iter_images(files), parse_board(SMALL))


def test_board_not_found_anywhere(tmp_path):
    for i in range(3):
        cv2.imwrite(str(tmp_path / f"blank_{i}.png"), np.full((120, 160), 90 + i, np.uint8))
    with pytest.raises(CalibrationError, match="only 0 of 3 .*no board: 3"):
        calibrate_intrinsics(iter_images(tmp_path), parse_board(SMALL))


def test_mixed_image_sizes_are_an_error(tmp_path):
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((120, 160), np.uint8))
    cv2.imwrite(str(tmp_path / "b.png"), np.zeros((240, 320), np.uint8))
    with pytest.raises(CalibrationError, match=r"b.png.*320x240 but the first was 160x120"):
        calibrate_intrinsics(iter_images(tmp_path), parse_board(SMALL))


def test_charuco_detection_matches_projection():
    """OpenCV 5's CharucoDetector finds the rendered corners where the camera model puts them."""
    cam = CameraIntrinsics(320, 240, 305.0, 306.0, 159.0, 120.875, (-0.12, 0.05, 0.0, 0.0, 0.0))
    board = parse_board("charuco:5x4:0.05:0.037:DICT_4X4_50")
    rng = np.random.default_rng(4)
    r, t = intrinsic_view_poses(board, cam, 1, rng)[0]
    img = BoardRenderer(cam, board).render(r.as_matrix(), t, rng, noise=1.0)
    det = board.detect(img)
    assert det is not None and len(det.ids) == board.n_corners
    uv, _ = cv2.projectPoints(board.object_points()[det.ids], r.as_rotvec(), t, cam.matrix, np.array(cam.distortion))
    assert np.sqrt(np.mean(np.sum((uv.reshape(-1, 2) - det.uv) ** 2, axis=1))) < 0.3


def test_coverage_counts_grid_cells():
    corners = np.array([[0.0, 0.0], [639.0, 479.0]])
    assert image_coverage([corners], (640, 480)) == pytest.approx(2 / 48)


def test_reads_video_and_every_nth_frame(rendered, tmp_path):
    out, _ = rendered
    video = tmp_path / "calib.avi"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 5, (320, 240), False)
    assert w.isOpened()
    for f in sorted((out / "intrinsics").glob("view_00*.png")):
        w.write(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE))
    w.release()
    names = [n for n, _ in iter_images(video, every=3)]
    assert names == ["calib.avi#0", "calib.avi#3", "calib.avi#6", "calib.avi#9"]
    res = calibrate_intrinsics(iter_images(video), parse_board(SMALL), min_views=6)
    assert len(res.used) == 10  # MJPG frames still detected and sharp


def test_unknown_input_kind(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(CalibrationError, match=r"notes.txt.*unknown input '.txt'"):
        list(iter_images(tmp_path / "notes.txt"))
