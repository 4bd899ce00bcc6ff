"""Calibration of the rig's constants (docs/CONVENTIONS.md): camera intrinsics, ``optical_in_camera_body``,
``fingertip_offset_m`` and ``finger_axis``, with reports, written into session.toml.

Notebook use::

    from pointdata.calibrate import parse_board, iter_images, calibrate_intrinsics, update_session_toml
    res = calibrate_intrinsics(iter_images("calib/intrinsics"), parse_board("checkerboard:9x6:0.025"))
    print(res.summary()); update_session_toml("sessions/s01", camera=res.camera)
"""

from .board import BoardSpec, Detection, parse_board
from .errors import CalibrationError
from .extrinsic import ExtrinsicConfig, ExtrinsicResult, calibrate_extrinsic
from .fingertip import AxisResult, PivotResult, axis_from_pointing, offset_from_tip_marker, pivot_calibration
from .images import iter_images
from .intrinsics import IntrinsicsResult, ViewResult, calibrate_intrinsics
from .recording import read_pose_topic
from .toml_update import update_session_toml

__all__ = [
    "AxisResult",
    "BoardSpec",
    "CalibrationError",
    "Detection",
    "ExtrinsicConfig",
    "ExtrinsicResult",
    "IntrinsicsResult",
    "PivotResult",
    "ViewResult",
    "axis_from_pointing",
    "calibrate_extrinsic",
    "calibrate_intrinsics",
    "iter_images",
    "offset_from_tip_marker",
    "parse_board",
    "pivot_calibration",
    "read_pose_topic",
    "update_session_toml",
]
