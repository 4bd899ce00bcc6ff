"""C3D files (Vicon, Qualisys, Motive, Theia3D, BTS ...) read with ezc3d, plus a video file.

A body's pose comes from either

- the ROTATION group (``<body>_body = "label"``): 4x4 homogeneous ``segment_in_world`` matrices per
  frame, translation in POINT:UNITS (Theia3D writes these; a label may be given without its
  ``_4X4`` suffix), or
- a marker cluster (``<body>_markers = [labels]``): a least-squares rigid fit (Kabsch) of the
  cluster's body-frame marker positions to the observed markers in each frame, with the RMS fit
  residual (metres) as the sample's ``error_m``. Frames with fewer than 3 seen markers, or with
  the seen markers (nearly) collinear, are untracked (NaN).

The cluster's body frame is ``<body>_marker_positions_m`` when given (one [x, y, z] in metres per
marker, in the order of ``<body>_markers``), else: origin at the markers' centroid, axes parallel
to the world axes, in the first frame where every marker is seen.

Clock: frame i of the file (0-based) is at ``i / POINT:RATE`` seconds (0 at the first frame stored,
whatever ``first_frame`` the header gives). Positions: POINT:UNITS (mm, cm, m) -> metres.
Points with a negative residual (the C3D "invalid" flag) or NaN are not seen.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import SourceError
from ..session import source_items
from .base import PoseTrack, ProbeReport, TopicInfo
from .registry import SourceFormat, register
from .video import BODY_DEFAULTS, BODY_KEYS, TakeWithVideo, load_take_config

UNITS = {"mm": 0.001, "cm": 0.01, "m": 1.0, "meters": 1.0, "millimeters": 0.001}
COLLINEAR_TOL = 1e-3  # second singular value / first, below which a cluster gives no rotation


@dataclass(frozen=True)
class C3dSourceConfig:
    """``kind = "c3d"``: a C3D file (read with ezc3d) plus a video file.

    Each body comes either from the C3D ROTATION group (``<body>_body = "label"``) or is fitted to a
    marker cluster (``<body>_markers = [labels]``, least-squares rigid fit). The cluster's body frame
    is ``<body>_marker_positions_m`` (one [x, y, z] per marker, metres) when given, else the markers'
    centroid with the world axes, shaped by the first frame where every marker is seen.
    """

    c3d: str
    video: str
    camera_body: str | None = None
    finger_body: str | None = None
    camera_markers: tuple[str, ...] = ()
    finger_markers: tuple[str, ...] = ()
    camera_marker_positions_m: tuple[tuple[float, float, float], ...] | None = None
    finger_marker_positions_m: tuple[tuple[float, float, float], ...] | None = None
    frame_times: str | None = None
    kind: str = "c3d"

    @property
    def path(self) -> str:
        return self.c3d

    @property
    def image_topic(self) -> str:
        return self.video

    def toml_items(self) -> dict[str, Any]:
        """The ``[source]`` keys as written to session.toml (optional keys at their default left out)."""
        return source_items(self, ("c3d", "video", *BODY_KEYS), BODY_DEFAULTS)


@dataclass
class C3dTake:
    """A C3D file's points and rigid bodies, in metres, indexed (frame, item).

    ``points``: (F, P, 3), NaN where not seen. ``residuals``: (F, P) in metres (NaN where not seen).
    ``rotations``: (F, R, 4, 4) ``segment_in_world`` with translations in metres, or None.
    """

    path: Path
    rate_hz: float
    first_frame: int
    length_scale: float
    labels: list[str]
    points: np.ndarray = field(repr=False)
    residuals: np.ndarray = field(repr=False)
    rotation_labels: list[str] = field(default_factory=list)
    rotations: np.ndarray | None = field(default=None, repr=False)
    manufacturer: str = ""

    @property
    def n_frames(self) -> int:
        return self.points.shape[0] if self.points.size else (0 if self.rotations is None else self.rotations.shape[0])

    @property
    def t_ns(self) -> np.ndarray:
        return np.round(np.arange(self.n_frames) * (1e9 / self.rate_hz)).astype(np.int64)

    def marker(self, label: str) -> np.ndarray:
        return self.points[:, self._index(label), :]

    def _index(self, label: str) -> int:
        if label in self.labels:
            return self.labels.index(label)
        stripped = [lab.strip() for lab in self.labels]
        if label.strip() in stripped:
            return stripped.index(label.strip())
        have = ", ".join(repr(lab) for lab in self.labels[:40]) or "none"
        more = f" (+{len(self.labels) - 40} more)" if len(self.labels) > 40 else ""
        raise SourceError(f"marker {label!r} not in the C3D file; markers: {have}{more}", path=self.path)

    def rigid_body(self, label: str) -> PoseTrack:
        """Poses of a ROTATION-group segment (metres, xyzw); NaN rows where the matrix is NaN."""
        names = [label, f"{label}_4X4"]
        idx = next((self.rotation_labels.index(n) for n in names if n in self.rotation_labels), None)
        if idx is None:
            have = ", ".join(repr(n) for n in self.rotation_labels) or "none (the file has no ROTATION group)"
            raise SourceError(f"rigid body {label!r} not in the C3D ROTATION group; rigid bodies: {have}",
                              path=self.path)
        m = self.rotations[:, idx]  # type: ignore[index]
        ok = np.isfinite(m[:, :3, :4]).all(axis=(1, 2))
        pos = np.full((len(m), 3), np.nan)
        quat = np.full((len(m), 4), np.nan)
        if ok.any():
            r = m[ok, :3, :3]
            det = np.linalg.det(r)
            if np.any(np.abs(det - 1.0) > 1e-2):
                i = int(np.flatnonzero(ok)[np.argmax(np.abs(det - 1.0))])
                raise SourceError(f"ROTATION matrix is not a rotation (det {np.linalg.det(m[i, :3, :3]):.4f})",
                                  path=self.path, item=f"{self.rotation_labels[idx]} frame {i}")
            pos[ok] = m[ok, :3, 3]
            quat[ok] = Rotation.from_matrix(r).as_quat()
        from .mcap import make_track

        return make_track(self.rotation_labels[idx], self.t_ns, pos, quat, self.path)

    def cluster(self, markers: tuple[str, ...], positions_m: tuple[tuple[float, float, float], ...] | None,
                name: str) -> PoseTrack:
        """Rigid fit of a marker cluster in every frame (see module docstring); ``error_m`` = RMS residual."""
        obs = self.points[:, [self._index(m) for m in markers], :]
        return cluster_track(name, self.t_ns, obs, markers, positions_m, self.path)


def cluster_track(name: str, t_ns: np.ndarray, obs: np.ndarray, markers: tuple[str, ...],
                  positions_m: tuple[tuple[float, float, float], ...] | None, path: Path) -> PoseTrack:
    """A :class:`PoseTrack` fitted to observed markers ``obs`` (F, M, 3), NaN where not seen.

    The body frame is ``positions_m`` (M points, metres) when given, else the markers' centroid with
    the world axes in the first frame that sees every marker. ``error_m``: the RMS fit residual.
    """
    if positions_m is not None:
        ref = np.asarray(positions_m, dtype=float)
    else:
        full = np.flatnonzero(np.isfinite(obs).all(axis=(1, 2)))
        if not full.size:
            raise SourceError(f"no frame sees all of {', '.join(markers)}: give {name}_marker_positions_m",
                              path=path)
        ref = obs[full[0]] - obs[full[0]].mean(axis=0)
    pos, quat, rms = rigid_fit(ref, obs)
    from .mcap import make_track

    track = make_track(f"{name} markers", t_ns, pos, quat, path)
    return PoseTrack(track.name, track.t_ns, track.position_m, track.rotation_xyzw, np.where(track.valid, rms, np.nan))


def rigid_fit(ref: np.ndarray, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares rigid fits (Kabsch) of body-frame points to observations, frame by frame.

    ``ref``: (M, 3) marker positions in the body frame. ``obs``: (F, M, 3) observed world positions,
    NaN where not seen. Returns ``body_in_world`` as positions (F, 3), quaternions (F, 4) xyzw and
    the RMS residual (F,), all NaN where fewer than 3 markers are seen or they are collinear.
    Convention: ``obs ~= R @ ref + t`` with R = rotation(quaternion), t = position.
    """
    f, m, _ = obs.shape
    seen = np.isfinite(obs).all(axis=2)  # (F, M)
    pos = np.full((f, 3), np.nan)
    quat = np.full((f, 4), np.nan)
    rms = np.full(f, np.nan)
    patterns, inverse = np.unique(seen, axis=0, return_inverse=True)
    for k, pat in enumerate(patterns):
        if pat.sum() < 3:
            continue
        rows = np.flatnonzero(inverse.reshape(-1) == k)
        a = ref[pat]  # (K, 3)
        b = obs[np.ix_(rows, np.flatnonzero(pat))]  # (n, K, 3)
        ca, cb = a.mean(axis=0), b.mean(axis=1, keepdims=True)
        h = np.einsum("ki,nkj->nij", a - ca, b - cb)  # (n, 3, 3)
        u, s, vt = np.linalg.svd(h)
        good = s[:, 1] > COLLINEAR_TOL * np.maximum(s[:, 0], 1e-12)
        d = np.sign(np.linalg.det(np.einsum("nji,nkj->nik", vt, u)))  # det(V U^T)
        dd = np.zeros((len(rows), 3, 3))
        dd[:, 0, 0] = dd[:, 1, 1] = 1.0
        dd[:, 2, 2] = np.where(d == 0, 1.0, d)
        r = np.einsum("nji,njk,nlk->nil", vt, dd, u)  # V D U^T
        t = cb[:, 0, :] - np.einsum("nij,j->ni", r, ca)
        fitted = np.einsum("nij,kj->nki", r, a) + t[:, None, :]
        res = np.sqrt(np.mean(np.sum((fitted - b) ** 2, axis=2), axis=1))
        sel = rows[good]
        pos[sel] = t[good]
        quat[sel] = Rotation.from_matrix(r[good]).as_quat()
        rms[sel] = res[good]
    return pos, quat, rms


def _param(c, group: str, name: str, default=None):
    try:
        return c["parameters"][group][name]["value"]
    except KeyError:
        return default


def read_c3d(path: str | Path) -> C3dTake:
    """Read a C3D file's points, residuals and ROTATION group with ezc3d (converted to metres)."""
    p = Path(path)
    if not p.is_file():
        raise SourceError("C3D file not found", path=p)
    try:
        import ezc3d
    except ImportError as err:  # pragma: no cover - ezc3d is a dependency
        raise SourceError("reading C3D needs the 'ezc3d' package (pip install ezc3d)", path=p) from err
    try:
        c = ezc3d.c3d(str(p))
    except Exception as err:
        raise SourceError(f"truncated or corrupt C3D file ({type(err).__name__}: {err})", path=p) from err
    units = (_param(c, "POINT", "UNITS", ["mm"]) or ["mm"])[0].strip()
    scale = UNITS.get(units.lower())
    if scale is None:
        raise SourceError(f"unsupported POINT:UNITS {units!r} (supported: mm, cm, m)", path=p, item="POINT:UNITS")
    rate = float(c["header"]["points"]["frame_rate"] or (_param(c, "POINT", "RATE", [0]) or [0])[0])
    if not rate > 0:
        raise SourceError(f"POINT rate must be > 0, got {rate}", path=p, item="POINT:RATE")
    pts = np.asarray(c["data"]["points"], dtype=float)[:3].transpose(2, 1, 0) * scale  # (F, P, 3)
    res = np.asarray(c["data"]["meta_points"]["residuals"], dtype=float)
    res = res[0].T if res.size else np.zeros(pts.shape[:2])
    invalid = (res < 0) | ~np.isfinite(pts).all(axis=2)
    pts[invalid] = np.nan
    res = np.where(invalid, np.nan, res * scale)
    labels = list(_param(c, "POINT", "LABELS", []) or [])[: pts.shape[1]]
    labels += [f"point{i}" for i in range(len(labels), pts.shape[1])]
    rot_labels, rots = [], None
    if "rotations" in c["data"] and np.asarray(c["data"]["rotations"]).size:
        r = np.asarray(c["data"]["rotations"], dtype=float).transpose(3, 2, 0, 1).copy()  # (F, R, 4, 4)
        r[:, :, :3, 3] *= scale
        rots = r
        rot_labels = list(_param(c, "ROTATION", "LABELS", []) or [])[: r.shape[1]]
        rot_labels += [f"rotation{i}" for i in range(len(rot_labels), r.shape[1])]
    maker = _param(c, "MANUFACTURER", "SOFTWARE", None) or _param(c, "MANUFACTURER", "COMPANY", None) or [""]
    return C3dTake(p, rate, int(c["header"]["points"]["first_frame"]), scale, labels, pts, res, rot_labels, rots,
                   str(maker[0]).strip() if maker else "")


class C3dRecording(TakeWithVideo):
    """``kind = "c3d"``: poses from a C3D file (ROTATION group or marker clusters), frames from a video."""

    def __init__(self, path: str | Path, config: C3dSourceConfig, *, directory: str | Path | None = None):
        super().__init__(path, config, read_c3d(path), directory=directory)


def probe_c3d(path: str | Path) -> ProbeReport:
    """Markers (seen-frame counts) and ROTATION segments of a C3D file."""
    take = read_c3d(path)
    t = take.t_ns
    topics = []
    for i, lab in enumerate(take.labels):
        seen = np.isfinite(take.points[:, i]).all(axis=1)
        ts = t[seen]
        topics.append(TopicInfo(lab, "marker", "c3d point", int(seen.sum()), int(ts[0]) if ts.size else None,
                                int(ts[-1]) if ts.size else None, nominal_rate_hz=take.rate_hz,
                                tracked_share=float(seen.mean()) if seen.size else 0.0))
    for i, lab in enumerate(take.rotation_labels):
        seen = np.isfinite(take.rotations[:, i, :3, :4]).all(axis=(1, 2))  # type: ignore[index]
        ts = t[seen]
        topics.append(TopicInfo(lab, "rotation", "c3d 4x4", int(seen.sum()), int(ts[0]) if ts.size else None,
                                int(ts[-1]) if ts.size else None, nominal_rate_hz=take.rate_hz,
                                tracked_share=float(seen.mean()) if seen.size else 0.0))
    n = take.n_frames
    return ProbeReport(
        path=str(path), format=f"c3d ({take.manufacturer or 'unknown software'})", size_bytes=Path(path).stat().st_size,
        start_ns=int(t[0]) if n else None, end_ns=int(t[-1]) if n else None, message_count=n, topics=tuple(topics),
        details={"rate_hz": take.rate_hz, "first_frame": take.first_frame, "units_to_m": take.length_scale,
                 "points": len(take.labels), "rigid_bodies": take.rotation_labels},
    )


register(SourceFormat(
    "c3d", config=C3dSourceConfig, open=C3dRecording, probe=probe_c3d, suffixes=(".c3d",),
    load_config=lambda src: load_take_config(src, C3dSourceConfig, "c3d", "a ROTATION group label")))
