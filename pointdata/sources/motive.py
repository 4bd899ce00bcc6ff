"""OptiTrack Motive CSV exports (Format Version 1.21 .. 1.25) plus a video file.

Bodies are the take's rigid bodies (``camera_body`` / ``finger_body``), or marker clusters fitted as
rigid bodies (``<body>_markers``; for takes exported without rigid bodies, Motive 3's default).

The CSV layout (see ../shared/fixtures/MOTIVE_CSV_FORMAT.md): line 1 holds ``key,value`` pairs of
metadata; line 2 is empty; then header rows Type / Name / ID (/ Parent) / component (Rotation,
Position, Mean Marker Error, ...) whose first cells may or may not carry those labels; then the
``Frame,Time...`` axis row; then one row per exported frame. Empty cells mean "not tracked".

Conventions:
- Positions are converted from ``Length Units`` (Meters, Centimeters, Millimeters) to metres; the
  mean marker error too. Quaternions are x, y, z, w as Motive writes them (not re-signed).
- Euler rotation types (XYZ, XZY, YXZ, YZX, ZXY, ZYX; degrees, one column per axis) are read as
  intrinsic rotations in that order (scipy's upper-case sequences). Prefer Quaternion exports.
- The MoCap clock of a take is ``(Frame - first Frame) / Export Frame Rate`` seconds, 0 at the first
  exported frame. The ``Time`` column is not used: Motive 3 rounds it to 1 ms.
- The world frame is whatever the take uses (Y-up or Z-up): labels do not depend on it.
"""

from __future__ import annotations

import csv
import warnings
from dataclasses import dataclass, field, replace
from datetime import datetime
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from ..errors import SourceError
from ..session import source_items
from .base import PoseTrack, ProbeReport, TopicInfo
from .registry import SourceFormat, register
from .video import BODY_DEFAULTS, BODY_KEYS, TakeWithVideo, load_take_config

LENGTH_UNITS = {"meters": 1.0, "centimeters": 0.01, "millimeters": 0.001}
EULER_ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
ERROR_COMPONENTS = ("Mean Marker Error", "Error Per Marker")
HEADER_LABELS = ("Type", "Name", "ID", "Parent")
TIME_WARN_S = 1e-3


@dataclass(frozen=True)
class MotiveSourceConfig:
    """``kind = "motive"``: an OptiTrack Motive CSV export plus a video file.

    ``camera_body`` / ``finger_body``: rigid body names as in the take; or, for takes exported
    without rigid bodies (Motive 3's default), ``<body>_markers`` (and optionally
    ``<body>_marker_positions_m``) name a marker cluster fitted as in the ``c3d`` kind.
    ``frame_times``: optional CSV ``frame_index,t_ns`` (camera clock); without it the video
    container's timestamps are used.
    """

    csv: str
    video: str
    camera_body: str | None = None
    finger_body: str | None = None
    frame_times: str | None = None
    kind: str = "motive"
    camera_markers: tuple[str, ...] = ()
    finger_markers: tuple[str, ...] = ()
    camera_marker_positions_m: tuple[tuple[float, float, float], ...] | None = None
    finger_marker_positions_m: tuple[tuple[float, float, float], ...] | None = None

    @property
    def path(self) -> str:
        """The MoCap file (what ``Session.source_path`` resolves)."""
        return self.csv

    @property
    def image_topic(self) -> str:
        """Where the images come from, for messages."""
        return self.video

    def toml_items(self) -> dict[str, Any]:
        """The ``[source]`` keys as written to session.toml (optional keys at their default left out)."""
        return source_items(self, ("csv", "video", *BODY_KEYS), BODY_DEFAULTS)


@dataclass(frozen=True)
class MotiveColumn:
    """What one data column holds: e.g. ("Rigid Body", "finger", "Rotation", "W")."""

    index: int
    type: str
    name: str
    id: str
    component: str
    axis: str


@dataclass
class MotiveTake:
    """A parsed Motive CSV. ``values``: (frames, columns) float, NaN where the cell is empty.

    ``t_ns``: (frames,) int64 MoCap clock (Frame / Export Frame Rate, 0 at the first exported frame).
    """

    path: Path
    metadata: dict[str, str]
    export_rate_hz: float
    length_scale: float  # length unit -> metres
    rotation_type: str
    frame: np.ndarray
    t_ns: np.ndarray
    time_s: np.ndarray  # the file's Time column, as written (rounded by Motive 3)
    columns: list[MotiveColumn]  # the loaded columns; ``index`` is the column in ``values``
    values: np.ndarray = field(repr=False)
    header_columns: list[MotiveColumn] = field(default_factory=list, repr=False)  # every column; index in the file

    @property
    def format_version(self) -> str:
        return self.metadata.get("Format Version", "")

    @property
    def capture_start(self) -> datetime | None:
        """``Capture Start Time`` as a naive local datetime (no timezone in the file), or None.

        The AM/PM token is localised by Windows ("PM", "P.M.", "下午", "DU." ...); unknown tokens give None.
        """
        return parse_capture_start(self.metadata.get("Capture Start Time", ""))

    def names(self, type_: str) -> list[str]:
        """Asset names of one column type, in file order ("Rigid Body", "Marker", "Rigid Body Marker")."""
        out: list[str] = []
        for c in self.header_columns or self.columns:
            if c.type == type_ and c.name not in out:
                out.append(c.name)
        return out

    @property
    def rigid_bodies(self) -> list[str]:
        return self.names("Rigid Body")

    @property
    def markers(self) -> list[str]:
        return self.names("Marker")

    def _cols(self, type_: str, name: str) -> dict[tuple[str, str], int]:
        return {(c.component, c.axis): c.index for c in self.columns if c.type == type_ and c.name == name}

    def rigid_body(self, name: str) -> PoseTrack:
        """Poses of one rigid body (metres, xyzw); untracked frames are NaN rows; ``error_m`` if exported."""
        cols = self._cols("Rigid Body", name)
        if not cols and name in self.rigid_bodies:
            raise SourceError(f"rigid body {name!r} was not loaded (read_motive_csv(..., assets=...))", path=self.path)
        if not cols:
            have = ", ".join(repr(n) for n in self.rigid_bodies) or "none"
            extra = f"; it has {len(self.markers)} markers" if not self.rigid_bodies else ""
            raise SourceError(f"rigid body {name!r} not in the take; rigid bodies: {have}{extra}", path=self.path)
        pos = self._take(cols, "Position", "XYZ", name) * self.length_scale
        if self.rotation_type == "Quaternion":
            rot = self._take(cols, "Rotation", "XYZW", name)
        else:
            ang = self._take(cols, "Rotation", "XYZ", name)
            order = self.rotation_type
            ang = ang[:, ["XYZ".index(a) for a in order]]
            rot = np.full((len(ang), 4), np.nan)
            ok = np.isfinite(ang).all(axis=1)
            if ok.any():
                rot[ok] = Rotation.from_euler(order, ang[ok], degrees=True).as_quat()
        err = None
        for comp in ERROR_COMPONENTS:
            if (comp, "") in cols:
                err = self.values[:, cols[(comp, "")]] * self.length_scale
                break
        from .mcap import make_track

        track = make_track(name, self.t_ns.copy(), pos, rot, self.path)
        if err is not None:  # make_track keeps the order (t is sorted): carry the error along
            err = np.where(track.valid, err, np.nan)
            track = PoseTrack(track.name, track.t_ns, track.position_m, track.rotation_xyzw, err)
        return track

    def marker(self, name: str) -> np.ndarray:
        """(frames, 3) positions in metres of a marker (Type "Marker"), NaN where not seen."""
        cols = self._cols("Marker", name)
        if not cols and name in self.markers:
            raise SourceError(f"marker {name!r} was not loaded (read_motive_csv(..., assets=...))", path=self.path)
        if not cols:
            have = ", ".join(repr(n) for n in self.markers[:20]) or "none"
            raise SourceError(f"marker {name!r} not in the take; markers: {have}", path=self.path)
        return self._take(cols, "Position", "XYZ", name) * self.length_scale

    def cluster(self, markers: tuple[str, ...], positions_m: tuple[tuple[float, float, float], ...] | None,
                name: str) -> PoseTrack:
        """A rigid body fitted to labelled markers (Type "Marker"), for takes exported without rigid
        bodies; same rules and ``error_m`` (RMS residual) as :func:`pointdata.sources.c3d.cluster_track`."""
        from .c3d import cluster_track

        obs = np.stack([self.marker(m) for m in markers], axis=1)
        return cluster_track(name, self.t_ns.copy(), obs, markers, positions_m, self.path)

    def _take(self, cols: dict[tuple[str, str], int], component: str, axes: str, name: str) -> np.ndarray:
        try:
            return self.values[:, [cols[(component, a)] for a in axes]]
        except KeyError:
            have = ", ".join(sorted({f"{c} {a}".strip() for c, a in cols})) or "none"
            raise SourceError(f"{name!r} has no {component} {'/'.join(axes)} columns (has: {have})",
                              path=self.path) from None


PM_TOKENS = {"pm", "p.m.", "下午", "du.", "nachm.", "μμ"}
AM_TOKENS = {"am", "a.m.", "上午", "de.", "vorm.", "πμ", ""}


def parse_capture_start(text: str) -> datetime | None:
    """'2016-01-05 03.49.50.755 PM' -> datetime(2016, 1, 5, 15, 49, 50, 755000); None if unreadable."""
    parts = text.strip().split(" ", 2)
    if len(parts) < 2:
        return None
    token = parts[2].strip().lower() if len(parts) > 2 else ""
    try:
        t = datetime.strptime(f"{parts[0]} {parts[1]}", "%Y-%m-%d %H.%M.%S.%f")
    except ValueError:
        return None
    if token in PM_TOKENS and t.hour < 12:
        return t.replace(hour=t.hour + 12)
    if token in AM_TOKENS:
        return t.replace(hour=0) if t.hour == 12 and token else t
    return t if token in PM_TOKENS else None


def _parse_metadata(line: list[str], path: Path) -> dict[str, str]:
    if len(line) < 2 or line[0].strip() != "Format Version":
        raise SourceError("not a Motive CSV export: line 1 does not start with 'Format Version'", path=path,
                          item="line 1")
    # pairs are positional: an empty value (Take Notes,,) is still a value
    return {line[i].strip(): (line[i + 1].strip() if i + 1 < len(line) else "") for i in range(0, len(line), 2)
            if line[i].strip()}


def _header_rows(rows: list[list[str]], path: Path) -> dict[str, list[str]]:
    """Map the rows between line 2 and the Frame row to Type / Name / ID / Parent / Component."""
    labelled = any(len(r) > 1 and r[0] == "" and r[1].strip() in HEADER_LABELS for r in rows)
    out: dict[str, list[str]] = {}
    if labelled:
        for r in rows:
            key = r[1].strip() if len(r) > 1 else ""
            out[key if key in HEADER_LABELS else "Component"] = r
    else:  # format 1.21: no labels; Type, Name, ID, (Parent), Component by position
        keys = ["Type", "Name", "ID", "Parent", "Component"] if len(rows) == 5 else ["Type", "Name", "ID", "Component"]
        if len(rows) != len(keys):
            raise SourceError(f"expected 4 or 5 header rows before the 'Frame' row, found {len(rows)}", path=path)
        out = dict(zip(keys, rows))
    for need in ("Type", "Name"):
        if need not in out:
            raise SourceError(f"header row {need!r} not found", path=path)
    return out


def _last_row_cut(path: Path, width: int) -> bool:
    """Motive writes full-width rows ending in a newline: a last row without either was cut off."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        f.seek(max(0, size - 65536))
        tail = f.read()
    stripped = tail.rstrip(b"\r\n")
    last = stripped[stripped.rfind(b"\n") + 1:]
    return bool(stripped) and (not tail.endswith(b"\n") or last.count(b",") + 1 < width)


def _read_values(path: Path, skip: int, width: int, usecols: list[int]) -> np.ndarray:
    """The data rows as floats (empty cell -> NaN), only ``usecols``, parsed by pandas' C reader."""
    kw = dict(header=None, skiprows=skip, names=range(width), usecols=usecols, engine="c", skip_blank_lines=True,
              encoding="utf-8-sig")
    try:
        try:
            df = pd.read_csv(path, dtype=np.float64, **kw)
        except ValueError:  # a non-numeric cell somewhere: parse as text, coerce it to NaN
            df = pd.read_csv(path, dtype=str, keep_default_na=False, **kw).apply(pd.to_numeric, errors="coerce")
    except pd.errors.EmptyDataError:
        return np.zeros((0, len(usecols)))
    except pd.errors.ParserError as err:
        raise SourceError(f"a data row has more cells than the header's {width} ({err})", path=path) from err
    return df[usecols].to_numpy(dtype=float)


def _read_header(p: Path) -> tuple[dict[str, str], dict[str, list[str]], list[str], int]:
    """Read the lines up to the 'Frame,Time,...' row: (metadata, header label rows, axis row, its line number)."""
    if not p.is_file():
        raise SourceError("Motive CSV not found", path=p)
    with open(p, "r", encoding="utf-8-sig", newline="") as f:
        reader = csv.reader(f)
        head: list[list[str]] = []
        frame_line = None
        for n, row in enumerate(reader, start=1):
            head.append(row)
            if row and row[0].strip() == "Frame":
                frame_line = n
                break
            if n > 12:
                break
    if not head:
        raise SourceError("empty file", path=p)
    meta = _parse_metadata(head[0], p)
    if frame_line is None:
        raise SourceError("no 'Frame,Time,...' header row in the first 12 lines", path=p)
    hdr = _header_rows([r for r in head[1:-1] if r and any(c.strip() for c in r)], p)
    return meta, hdr, head[-1], frame_line


def _take_settings(meta: dict[str, str], p: Path) -> tuple[float, float, str]:
    """The checked frame rate, length scale (to metres) and rotation type from the metadata."""
    try:
        rate = float(meta.get("Export Frame Rate") or meta["Capture Frame Rate"])
    except (KeyError, ValueError):
        raise SourceError("metadata has no usable 'Export Frame Rate'", path=p, item="line 1") from None
    if not rate > 0:
        raise SourceError(f"Export Frame Rate must be > 0, got {rate}", path=p, item="line 1")
    units = meta.get("Length Units", "")
    scale = LENGTH_UNITS.get(units.lower())
    if scale is None:
        raise SourceError(f"unsupported Length Units {units!r} (supported: Meters, Centimeters, Millimeters)", path=p,
                          item="Length Units")
    rot_type = meta.get("Rotation Type", "Quaternion")
    if rot_type != "Quaternion" and rot_type.upper() not in EULER_ORDERS:
        raise SourceError(f"unsupported Rotation Type {rot_type!r} (supported: Quaternion, {', '.join(EULER_ORDERS)})",
                          path=p, item="Rotation Type")
    rot_type = rot_type if rot_type == "Quaternion" else rot_type.upper()
    return rate, scale, rot_type


def _select_columns(hdr: dict[str, list[str]], axis_row: list[str], assets: Iterable[str] | None
                    ) -> tuple[list[int], list[MotiveColumn], list[MotiveColumn]]:
    """The file columns to read, every typed header column, and the kept ones indexed into the read array."""
    width = len(axis_row)
    cell = lambda row, c: row[c].strip() if row is not None and c < len(row) else ""  # noqa: E731
    wanted = None if assets is None else set(assets)
    keep = [c for c in range(2, width)
            if cell(hdr["Type"], c) and (wanted is None or cell(hdr["Name"], c) in wanted)]  # TimeCode: no type
    usecols = [0, 1][: width] + keep
    header_columns = [
        MotiveColumn(c, cell(hdr["Type"], c), cell(hdr["Name"], c), cell(hdr.get("ID"), c).strip('"'),
                     cell(hdr.get("Component"), c), cell(axis_row, c))
        for c in range(2, width) if cell(hdr["Type"], c)
    ]
    pos = {c: i for i, c in enumerate(usecols)}
    columns = [replace(col, index=pos[col.index]) for col in header_columns if col.index in pos]
    return usecols, header_columns, columns


def _read_data(p: Path, frame_line: int, width: int, usecols: list[int]) -> np.ndarray:
    """Read the value rows, dropping (with a warning) a last row that was cut off."""
    data = _read_values(p, frame_line, width, usecols)
    if len(data) and _last_row_cut(p, width):
        warnings.warn(f"{p}: truncated: the last row (line {frame_line + len(data)}) is incomplete and was dropped; "
                      f"read {len(data) - 1} frames", stacklevel=3)
        data = data[:-1]
    return data


def _frame_numbers(data: np.ndarray, p: Path, frame_line: int) -> np.ndarray:
    """The Frame column as int64; SourceError when one is not a number or they do not increase."""
    frame_col = data[:, 0]
    if np.isnan(frame_col).any():
        bad = int(np.flatnonzero(np.isnan(frame_col))[0])
        raise SourceError("frame number is not a number", path=p, item=f"line {frame_line + 1 + bad}")
    frame = frame_col.astype(np.int64)
    if frame.size and np.any(np.diff(frame) <= 0):
        bad = int(np.flatnonzero(np.diff(frame) <= 0)[0]) + 1
        raise SourceError("frame numbers must increase", path=p, item=f"line {frame_line + 1 + bad}")
    return frame


def _warn_time_deviation(p: Path, time_s: np.ndarray, rel: np.ndarray, rate: float) -> None:
    """Warn when the Time column differs from Frame / rate by more than TIME_WARN_S."""
    if rel.size:
        dev = np.nanmax(np.abs(time_s - rel / rate)) if np.isfinite(time_s).any() else 0.0
        if dev > TIME_WARN_S:
            warnings.warn(f"{p}: the Time column differs from Frame / Export Frame Rate by up to {dev * 1e3:.1f} ms; "
                          "using Frame / Export Frame Rate", stacklevel=3)


def read_motive_csv(path: str | Path, *, assets: Iterable[str] | None = None) -> MotiveTake:
    """Parse a Motive CSV export (any of format 1.21 .. 1.25, with or without header labels).

    ``assets``: keep only the columns of these rigid bodies / markers (by Name), to keep memory
    small on long takes; None keeps every column. A last row that was cut off (a truncated file)
    is dropped with a warning that says where the data stops.
    """
    p = Path(path)
    meta, hdr, axis_row, frame_line = _read_header(p)
    rate, scale, rot_type = _take_settings(meta, p)
    width = len(axis_row)
    usecols, header_columns, columns = _select_columns(hdr, axis_row, assets)
    data = _read_data(p, frame_line, width, usecols)
    frame = _frame_numbers(data, p, frame_line)
    rel = frame - (frame[0] if frame.size else 0)
    t_ns = np.round(rel * (1e9 / rate)).astype(np.int64)
    time_s = data[:, 1] if width > 1 else np.full(len(frame), np.nan)
    _warn_time_deviation(p, time_s, rel, rate)
    return MotiveTake(p, meta, rate, scale, rot_type, frame, t_ns, time_s, columns, data, header_columns)


class MotiveRecording(TakeWithVideo):
    """``kind = "motive"``: rigid-body poses from a Motive CSV, frames from a video (see module docstring)."""

    def __init__(self, path: str | Path, config: MotiveSourceConfig, *, directory: str | Path | None = None):
        names = [n for b in ("camera", "finger") for n in
                 ([getattr(config, f"{b}_body")] if getattr(config, f"{b}_body") else getattr(config, f"{b}_markers"))]
        super().__init__(path, config, read_motive_csv(path, assets=names), directory=directory)


def probe_motive(path: str | Path) -> ProbeReport:
    """Rigid bodies and markers of a Motive CSV: tracked-frame counts and spans (MoCap clock)."""
    take = read_motive_csv(path)
    topics = []
    for type_ in ("Rigid Body", "Rigid Body Marker", "Marker"):
        for name in take.names(type_):
            pos = [c.index for c in take.columns if c.type == type_ and c.name == name and c.component == "Position"]
            seen = np.isfinite(take.values[:, pos]).all(axis=1) if pos else np.zeros(len(take.t_ns), bool)
            t = take.t_ns[seen]
            topics.append(TopicInfo(name, type_, take.metadata.get("Length Units", ""), int(seen.sum()),
                                    int(t[0]) if t.size else None, int(t[-1]) if t.size else None,
                                    nominal_rate_hz=take.export_rate_hz,
                                    tracked_share=float(seen.mean()) if seen.size else 0.0))
    n = len(take.t_ns)
    return ProbeReport(
        path=str(path),
        format=f"motive csv (format {take.format_version})",
        size_bytes=Path(path).stat().st_size,
        start_ns=int(take.t_ns[0]) if n else None,
        end_ns=int(take.t_ns[-1]) if n else None,
        message_count=n,
        topics=tuple(topics),
        details={**take.metadata, "frames": n, "rigid_bodies": take.rigid_bodies, "markers": len(take.markers),
                 "capture_start": take.capture_start.isoformat() if take.capture_start else None},
    )


register(SourceFormat(
    "motive", config=MotiveSourceConfig, open=MotiveRecording, probe=probe_motive, suffixes=(".csv",),
    load_config=lambda src: load_take_config(src, MotiveSourceConfig, "csv", "a rigid body of the take")))
