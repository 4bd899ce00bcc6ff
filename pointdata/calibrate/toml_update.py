"""Write calibration results into session.toml in place, keeping everything else (comments included).

Only the keys a tool calibrated change; a comment line above them says which command wrote them,
when, and with what residual. The file is written atomically (temporary file + rename), and when
it was a valid session before, it is checked to still load afterwards.
"""

from __future__ import annotations

import os
from datetime import datetime, timezone
from pathlib import Path

import tomlkit
from tomlkit.items import Table

from .. import _fs
from ..errors import PointdataError
from ..session import SESSION_FILE, CameraIntrinsics, RigidTransform, load_session
from .errors import CalibrationError


def session_toml_path(path: str | Path) -> Path:
    p = Path(path)
    return p if p.suffix == ".toml" else p / SESSION_FILE


def _floats(values) -> tomlkit.items.Array:
    arr = tomlkit.array()
    arr.extend([float(v) for v in values])
    return arr


def _table(doc, dotted: str) -> Table:
    node = doc
    for key in dotted.split("."):
        if key not in node:
            node.add(key, tomlkit.table())
        node = node[key]
        if not isinstance(node, (Table, tomlkit.items.Table, dict)):
            raise CalibrationError(f"[{dotted}] is not a table", item=dotted)
    return node  # type: ignore[return-value]


def _stamp(what: str, note: str) -> str:
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return f"{what} by `pointdata calibrate` on {when}: {note}"


def _set(table: Table, values: dict, comment: str) -> None:
    first = True
    for key, value in values.items():
        if key in table:
            table[key] = value
        else:
            table.add(key, value)
        if first:
            try:
                table[key].comment(comment)
            except AttributeError:  # plain values have no comment slot
                pass
            first = False


def update_session_toml(path: str | Path, *, camera: CameraIntrinsics | None = None,
                        optical_in_camera_body: RigidTransform | None = None,
                        fingertip_offset_m=None, finger_axis=None, note: str = "") -> Path:
    """Set the given calibration values in ``path`` (a session folder or toml file). Returns the file.

    Creates the file (with just these tables) when it does not exist.
    """
    from ..dataset.lock import writer_lock

    file = session_toml_path(path)
    with writer_lock(file.parent, "calibrate (session.toml update)"):
        return _update(file, camera, optical_in_camera_body, fingertip_offset_m, finger_axis, note)


def _update(file: Path, camera, optical_in_camera_body, fingertip_offset_m, finger_axis, note: str) -> Path:
    was_valid = False
    if file.is_file():
        text = file.read_text(encoding="utf-8")
        try:
            doc = tomlkit.parse(text)
        except Exception as err:  # tomlkit raises its own ParseError subclasses
            raise CalibrationError(f"not valid TOML: {err}", path=file) from err
        try:
            load_session(file)
            was_valid = True
        except PointdataError:
            was_valid = False
    else:
        if not file.parent.is_dir():
            raise CalibrationError("folder does not exist", path=file.parent)
        doc = tomlkit.document()
    if camera is not None:
        cam = _table(doc, "camera")
        _set(cam, {"width": int(camera.width), "height": int(camera.height), "fx": float(camera.fx),
                   "fy": float(camera.fy), "cx": float(camera.cx), "cy": float(camera.cy),
                   "distortion": _floats(camera.distortion)}, _stamp("intrinsics", note))
    if fingertip_offset_m is not None or finger_axis is not None:
        cal = _table(doc, "calibration")
        vals = {}
        if fingertip_offset_m is not None:
            vals["fingertip_offset_m"] = _floats(fingertip_offset_m)
        if finger_axis is not None:
            vals["finger_axis"] = _floats(finger_axis)
        _set(cal, vals, _stamp("fingertip", note))
    if optical_in_camera_body is not None:
        oic = _table(doc, "calibration.optical_in_camera_body")
        _set(oic, {"translation_m": _floats(optical_in_camera_body.translation_m),
                   "rotation_xyzw": _floats(optical_in_camera_body.rotation_xyzw)}, _stamp("extrinsic", note))
    out = tomlkit.dumps(doc)
    fd, tmp = _fs.mkstemp(prefix=".session-", suffix=".toml", dir=file.parent)
    try:
        if file.exists():  # the rewritten file keeps the original's mode
            os.fchmod(fd, file.stat().st_mode & 0o7777)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(out)
        if was_valid:
            try:
                load_session(tmp)
            except PointdataError as err:
                raise CalibrationError(f"the updated file would not load ({err}); nothing written", path=file) from err
        os.replace(tmp, file)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return file
