"""``pointdata calibrate intrinsics|extrinsic|fingertip`` and ``pointdata synth-calibration``: arguments only."""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import Annotated, Optional

import typer

from ._common import fail, friendly, parse_size_hw

calibrate_app = typer.Typer(
    help="Calibrate the rig: camera intrinsics, optical_in_camera_body, fingertip offset and finger axis; "
         "results go into session.toml, reports into a folder.",
    no_args_is_help=True,
)

class Model(str, Enum):
    """``calibrate intrinsics --model`` (pointdata.calibrate.intrinsics.MODELS)."""

    pinhole = "pinhole"
    k1 = "k1"
    k1k2 = "k1k2"
    k1k2p1p2 = "k1k2p1p2"
    k1k2p1p2k3 = "k1k2p1p2k3"
    rational = "rational"


class Motion(str, Enum):
    """``synth-calibration --motion`` (pointdata.synth.calibration.MOTIONS)."""

    full = "full"
    one_axis = "one-axis"


class Encoding(str, Enum):
    """``synth-calibration --image-encoding`` (CompressedImage formats)."""

    png = "png"
    jpeg = "jpeg"


SessionOpt = Annotated[Optional[Path], typer.Option(
    "--session", help="Session folder or session.toml to write the result into (and read intrinsics/sync from).")]
ReportOpt = Annotated[Optional[Path], typer.Option(
    help="Folder for the report (JSON + PNG). Default: SESSION/calibration, or ./calibration without --session.")]
NoWriteOpt = Annotated[bool, typer.Option("--no-write", help="Report only; do not touch session.toml.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print the result as JSON.")]


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        v = tuple(float(x) for x in text.replace(" ", "").split(","))
    except ValueError:
        v = ()
    if len(v) != n:
        raise typer.BadParameter(f"{what}: expected {n} comma-separated numbers, got {text!r}")
    return v


def _window(text: Optional[str]) -> tuple[float, float] | None:
    if text is None:
        return None
    try:
        a, b = (float(x) for x in text.split(":"))
        return a, b
    except ValueError:
        raise typer.BadParameter(f"expected START:END in seconds from the recording start, got {text!r}") from None


def _session_dir(p: Path) -> Path:
    return p.parent if p.suffix == ".toml" else p


def _report_dir(report_dir: Optional[Path], session: Optional[Path]) -> Path:
    if session is not None and not _session_dir(session).is_dir():
        fail(f"{session}: no such session folder (create it, or give an existing one with --session)")
    if report_dir is not None:
        return report_dir
    return _session_dir(session) / "calibration" if session is not None else Path("calibration")


def _read_camera_sync(path: Path):
    """(CameraIntrinsics, SyncConfig) from a session folder / toml that may be partial (no [sync]: defaults)."""
    from ..calibrate.errors import CalibrationError
    from ..calibrate.toml_update import session_toml_path
    from ..session import SyncConfig, load_camera_and_sync

    file = session_toml_path(path)
    if not file.is_file():
        raise CalibrationError("no session.toml", path=file)
    camera, sync = load_camera_and_sync(file)
    if camera is None:
        raise CalibrationError("no [camera] table: run `pointdata calibrate intrinsics` first", path=file)
    return camera, sync or SyncConfig(clock_offset_s=0.0, latency_s=0.0, max_gap_s=0.05)


def _sync_value(given: Optional[float], value: float, auto: bool, key: str, option: Optional[str]) -> float:
    """An option, else the session's [sync] value; an "auto" value (estimated at ingest) counts as 0 here."""
    if given is not None:
        return given
    if auto:
        unit = "ppm" if key.endswith("_ppm") else "s"
        hint = f"; give {option} to set it" if option else ""
        typer.echo(f'{key} is "auto" in [sync]: using 0 {unit} (only still frames are used, so a latency error does '
                   f"not enter{hint})")
        return 0.0
    return value


def _write(session: Optional[Path], no_write: bool, **values) -> None:
    from ..calibrate.toml_update import update_session_toml

    if no_write:
        typer.echo("not written (--no-write)")
        return
    if session is None:
        typer.echo("not written: pass --session SESSION_DIR to write the result into its session.toml")
        return
    file = update_session_toml(session, **values)
    typer.echo(f"wrote {', '.join(k for k, v in values.items() if v is not None and k != 'note')} to {file}")


@calibrate_app.command()
@friendly
def intrinsics(
    inputs: Annotated[list[Path], typer.Argument(help="Image files or folders, videos, .mcap / .bag recordings or a "
                                                      "session folder.")],
    board: Annotated[str, typer.Option(help="checkerboard:COLSxROWS:SQUARE_M (inner corners) or "
                                            "charuco:SXxSY:SQUARE_M:MARKER_M[:DICT] (squares).")],
    session: SessionOpt = None,
    model: Annotated[Model, typer.Option(help="Distortion model (coefficients solved).")] = Model.k1k2p1p2,
    every: Annotated[int, typer.Option(help="Use every n-th image / video frame.")] = 1,
    max_views: Annotated[int, typer.Option(help="Most views to calibrate with (spread evenly).")] = 40,
    min_views: Annotated[int, typer.Option(help="Fewest usable views accepted.")] = 6,
    max_blur_px: Annotated[float, typer.Option(help="Reject views whose board edges are wider than this.")] = 3.0,
    image_topic: Annotated[Optional[str], typer.Option(help="Image topic of an .mcap / .bag input.")] = None,
    report_dir: ReportOpt = None,
    no_write: NoWriteOpt = False,
    as_json: JsonOpt = False,
):
    """Camera intrinsics from views of a board; writes the camera table of session.toml."""
    from ..calibrate import calibrate_intrinsics, iter_images, parse_board
    from ..calibrate.report import intrinsics_figure, write_report

    spec = parse_board(board)
    if session is None and len(inputs) == 1 and (inputs[0] / "session.toml").is_file():
        session = inputs[0]
    res = calibrate_intrinsics(iter_images(inputs, every=every, image_topic=image_topic), spec, model=model.value,
                               max_blur_px=max_blur_px, min_views=min_views, max_views=max_views)
    paths = write_report(_report_dir(report_dir, session), "intrinsics", res.to_dict(), intrinsics_figure(res))
    typer.echo(json.dumps(res.to_dict(), indent=2) if as_json else res.summary())
    typer.echo(f"report: {', '.join(str(p) for p in paths)}")
    _write(session, no_write, camera=res.camera,
           note=f"{spec}, {len(res.used)} views, RMS {res.rms_px:.3f} px, coverage {100 * res.coverage:.0f}%")


@calibrate_app.command()
@friendly
def extrinsic(
    recording: Annotated[Path, typer.Argument(help="An .mcap / .bag recording, or a session folder (any source kind).")],
    board: Annotated[str, typer.Option(help="Board spec, as for intrinsics.")],
    session: SessionOpt = None,
    intrinsics_from: Annotated[Optional[Path], typer.Option(
        "--intrinsics", help="Session folder / toml to take the camera intrinsics from (default: --session).")] = None,
    image_topic: Annotated[Optional[str], typer.Option(help="Image topic (default: the only one).")] = None,
    camera_topic: Annotated[Optional[str], typer.Option(
        help="Camera rigid body pose topic (default: the session's, else /mocap/camera/pose).")] = None,
    board_topic: Annotated[Optional[str], typer.Option(
        help="Board rigid body pose topic (default /mocap/board/pose).")] = None,
    static_board: Annotated[bool, typer.Option(help="The board is fixed in the MoCap world and not tracked.")] = False,
    board_in_body: Annotated[Optional[str], typer.Option(
        help="Known board_in_board_body 'tx,ty,tz,qx,qy,qz,qw' (m, xyzw): only X is solved.")] = None,
    latency_s: Annotated[Optional[float], typer.Option(help="Camera latency (default: the session's sync table).")] = None,
    clock_offset_s: Annotated[Optional[float], typer.Option(help="Camera - MoCap clock (default: the session's sync table).")] = None,
    every: Annotated[int, typer.Option(help="Look at every n-th frame.")] = 1,
    max_views: Annotated[int, typer.Option()] = 40,
    max_speed_deg_s: Annotated[float, typer.Option(help="Skip frames turning faster than this (relative).")] = 5.0,
    max_speed_m_s: Annotated[float, typer.Option(help="Skip frames moving faster than this (relative).")] = 0.02,
    mocap_sigma_mm: Annotated[float, typer.Option(help="Noise model: MoCap position noise (1-sigma).")] = 0.2,
    mocap_sigma_deg: Annotated[float, typer.Option(help="Noise model: MoCap rotation noise (1-sigma).")] = 0.1,
    corner_sigma_px: Annotated[float, typer.Option(help="Noise model: corner detection noise (1-sigma).")] = 0.3,
    report_dir: ReportOpt = None,
    no_write: NoWriteOpt = False,
    as_json: JsonOpt = False,
):
    """optical_in_camera_body from a board seen by the camera and tracked by the MoCap."""
    from ..calibrate import ExtrinsicConfig, calibrate_extrinsic, parse_board
    from ..calibrate.recording import CalibrationRecording
    from ..calibrate.report import extrinsic_figure, write_report
    from ..session import RigidTransform

    spec = parse_board(board)
    rec = CalibrationRecording(recording)
    if session is None and rec.session is not None:
        session = recording
    src = intrinsics_from or session
    if src is None:
        fail("give the camera intrinsics: --session SESSION (with a calibrated [camera]) or --intrinsics FILE")
    camera, sync = _read_camera_sync(src)
    known = None
    if board_in_body is not None:
        v = _floats(board_in_body, 7, "--board-in-body")
        known = RigidTransform(v[:3], v[3:])  # type: ignore[arg-type]
    cfg = ExtrinsicConfig(
        latency_s=_sync_value(latency_s, sync.latency_s, sync.latency_auto, "latency_s", "--latency-s"),
        clock_offset_s=_sync_value(clock_offset_s, sync.clock_offset_s, sync.clock_offset_auto, "clock_offset_s",
                                   "--clock-offset-s"),
        clock_drift_ppm=_sync_value(None, sync.clock_drift_ppm, sync.drift_auto, "clock_drift_ppm", None),
        max_gap_s=sync.max_gap_s, every=every, max_views=max_views,
        max_speed_deg_s=max_speed_deg_s, max_speed_m_s=max_speed_m_s, board_in_body=known,
        mocap_sigma_mm=mocap_sigma_mm, mocap_sigma_deg=mocap_sigma_deg, corner_sigma_px=corner_sigma_px,
    )
    cam_track = rec.pose(camera_topic, "camera")
    board_track = None if static_board else rec.pose(board_topic, "board")
    res = calibrate_extrinsic(rec.frames(image_topic), cam_track, board_track, spec, camera, cfg)
    mid = res.views[len(res.views) // 2].frame
    frame_img = next((f.decode() for f in rec.frames(image_topic) if f.index == mid), None)
    rec.close()
    paths = write_report(_report_dir(report_dir, session), "extrinsic", res.to_dict(),
                         extrinsic_figure(res, spec, camera, frame_img))
    typer.echo(json.dumps(res.to_dict(), indent=2) if as_json else res.summary())
    typer.echo(f"report: {', '.join(str(p) for p in paths)}")
    _write(session, no_write, optical_in_camera_body=res.optical_in_camera_body,
           note=f"{len(res.views)} views, reprojection RMS {res.rms_px:.3f} px, board {res.board_rms_mm:.2f} mm")


@calibrate_app.command()
@friendly
def fingertip(
    recording: Annotated[Path, typer.Argument(help="Pivot recording (.mcap / .bag or session folder).")],
    finger_topic: Annotated[Optional[str], typer.Option(
        help="Finger rigid body pose topic (default: the session's, else /mocap/finger/pose).")] = None,
    window: Annotated[Optional[str], typer.Option(help="Pivot part START:END (s from the recording start).")] = None,
    tip_topic: Annotated[Optional[str], typer.Option(
        help="A marker at the fingertip tracked on its own: offset from it instead of a pivot.")] = None,
    axis_recording: Annotated[Optional[Path], typer.Option(
        help="Pointing recording for the finger axis (default: RECORDING, with --axis-window).")] = None,
    target_topic: Annotated[Optional[str], typer.Option(help="Pose topic of the target pointed at.")] = None,
    target: Annotated[Optional[str], typer.Option(help="Or a fixed target 'x,y,z' in the MoCap world (m).")] = None,
    axis_window: Annotated[Optional[str], typer.Option(help="Pointing part START:END (s).")] = None,
    session: SessionOpt = None,
    report_dir: ReportOpt = None,
    no_write: NoWriteOpt = False,
    as_json: JsonOpt = False,
):
    """fingertip_offset_m from a pivot (or a tip marker) and finger_axis from pointing at a target."""
    import numpy as np

    from ..calibrate import axis_from_pointing, offset_from_tip_marker, pivot_calibration
    from ..calibrate.recording import CalibrationRecording
    from ..calibrate.report import fingertip_figure, write_report

    rec = CalibrationRecording(recording)
    if session is None and rec.session is not None:
        session = recording
    finger = rec.pose(finger_topic, "finger")
    if tip_topic:
        piv = offset_from_tip_marker(finger, rec.pose(tip_topic, "tip"))
    else:
        piv = pivot_calibration(finger, window_s=_window(window))
    out = [piv.summary()]
    axis = None
    if target_topic or target:
        arec = CalibrationRecording(axis_recording) if axis_recording else rec
        afinger = arec.pose(finger_topic, "finger") if axis_recording else finger
        tgt = arec.pose(target_topic, "target") if target_topic else np.array(_floats(target, 3, "--target"))
        axis = axis_from_pointing(afinger, tgt, piv.fingertip_offset_m, window_s=_window(axis_window))
        out.append(axis.summary())
    else:
        out.append("finger axis not calibrated: give --target-topic or --target (and --axis-recording) to measure it")
    record = {"pivot": piv.to_dict(), "axis": axis.to_dict() if axis else None}
    paths = write_report(_report_dir(report_dir, session), "fingertip", record, fingertip_figure(piv, axis))
    typer.echo(json.dumps(record, indent=2) if as_json else "\n".join(out))
    typer.echo(f"report: {', '.join(str(p) for p in paths)}")
    note = f"pivot RMS {piv.rms_mm:.3f} mm" + (f", aim RMS {axis.rms_deg:.2f} deg" if axis else "")
    _write(session, no_write, fingertip_offset_m=piv.fingertip_offset_m,
           finger_axis=axis.finger_axis if axis else None, note=note)


def register(app: typer.Typer) -> None:
    app.add_typer(calibrate_app, name="calibrate")

    @app.command("synth-calibration")
    @friendly
    def synth_calibration(
        out_dir: Annotated[Path, typer.Argument(help="Folder to create (must be new or empty).")],
        seed: Annotated[int, typer.Option(help="Same seed as `pointdata synth`: same rig constants.")] = 0,
        board: Annotated[str, typer.Option(help="Board spec.")] = "charuco:7x5:0.04:0.03:DICT_5X5_100",
        size: Annotated[str, typer.Option(help="Image HEIGHTxWIDTH, as every --size (the true intrinsics scale with it).")] = "480x640",
        views: Annotated[int, typer.Option(help="Intrinsics views.")] = 12,
        blurred: Annotated[int, typer.Option(help="Extra blurred intrinsics views (to be rejected).")] = 0,
        stations: Annotated[int, typer.Option(help="Still camera poses in the extrinsic recording.")] = 10,
        fps: Annotated[float, typer.Option(help="Frame rate of the extrinsic recording.")] = 5.0,
        mocap_noise_mm: Annotated[float, typer.Option(help="1-sigma MoCap position noise.")] = 0.0,
        mocap_noise_deg: Annotated[float, typer.Option(help="1-sigma MoCap rotation noise.")] = 0.0,
        image_noise: Annotated[float, typer.Option(help="1-sigma image noise (grey levels).")] = 2.0,
        motion: Annotated[Motion, typer.Option(help="full, or one-axis (degenerate, for testing errors).")] = Motion.full,
        image_encoding: Annotated[Encoding, typer.Option(help="Image format of the recordings.")] = Encoding.png,
    ):
        """Write synthetic calibration recordings with known truth (intrinsics/, extrinsic.mcap, pivot.mcap,
        pointing.mcap, session.toml, truth.json)."""
        from ..synth.calibration import CalibSynthConfig, synthesize_calibration, with_camera

        h, w = parse_size_hw(size)
        cfg = with_camera(CalibSynthConfig(
            seed=seed, board=board, intrinsic_views=views, blurred_views=blurred, extrinsic_stations=stations,
            fps=fps, mocap_noise_mm=mocap_noise_mm, mocap_noise_deg=mocap_noise_deg, image_noise=image_noise,
            motion=motion.value, image_encoding=image_encoding.value), w, h)
        synthesize_calibration(out_dir, cfg)
        typer.echo(f"wrote {out_dir}/: intrinsics/ ({views + blurred} images, {h}x{w} HxW), extrinsic.mcap, pivot.mcap, "
                   "pointing.mcap, session.toml (placeholders), truth.json")
