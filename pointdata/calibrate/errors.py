"""Errors of the calibration tools."""

from __future__ import annotations

from ..errors import PointdataError


class CalibrationError(PointdataError):
    """Calibration cannot be done with this input; the message says what to record instead."""
