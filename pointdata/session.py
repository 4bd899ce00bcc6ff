"""session.toml as typed dataclasses: load, validate, clear errors.

The keys below are the public contract (see README "session.toml"). Unknown keys, missing
required keys and wrong types are errors naming the key and the file. The ``[source]`` table is
read by the format its ``kind`` names: each format's config dataclass and loader live in its module
of :mod:`pointdata.sources`, which registers them (:mod:`pointdata.sources.registry`).
"""

from __future__ import annotations

import difflib
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .errors import SessionError

SESSION_FILE = "session.toml"
SESSION_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
QUATERNION_TOLERANCE = 1e-3  # |norm - 1| allowed before a quaternion is called non-unit


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of the recorded images (pixels, OpenCV convention)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)  # OpenCV k1 k2 p1 p2 k3

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])


@dataclass(frozen=True)
class RigidTransform:
    """A pose ``A_in_B``: translation in metres, rotation as a unit quaternion xyzw."""

    translation_m: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]


@dataclass(frozen=True)
class Calibration:
    fingertip_offset_m: tuple[float, float, float]
    finger_axis: tuple[float, float, float]  # unit, normalised on load
    optical_in_camera_body: RigidTransform


AUTO = "auto"


@dataclass(frozen=True)
class SyncConfig:
    """[sync]: how camera stamps map to exposure times in the MoCap clock (docs/sync.md).

    ``latency_s`` / ``clock_offset_s`` / ``clock_drift_ppm`` may be "auto" in session.toml: the
    value fields then hold 0 and the ``*_auto`` flags are set until ingest estimates them
    (:func:`pointdata.sync.resolve_sync`); :meth:`exposure_ns` refuses unresolved values.
    """

    clock_offset_s: float  # camera clock = MoCap clock + offset
    latency_s: float  # camera stamp - exposure time
    max_gap_s: float
    latency_auto: bool = False
    clock_offset_auto: bool = False
    clock_drift_ppm: float = 0.0  # camera clock rate - MoCap clock rate, parts per million
    drift_auto: bool = False
    drift_ref_ns: int | None = None  # stamp where the drift term is zero (None: the first frame's stamp)
    search_s: tuple[float, float] | None = None  # range of latency + offset searched by "auto"
    estimated: bool = False  # the values came from the data (pointdata.json has the estimate)

    @property
    def needs_estimate(self) -> bool:
        return self.latency_auto or self.clock_offset_auto or self.drift_auto

    def exposure_ns(self, stamp_ns: np.ndarray) -> np.ndarray:
        """Camera stamps (camera clock, ns) -> exposure times in the MoCap clock (ns).

        Convention: t = t_stamp - latency_s - clock_offset_s - clock_drift_ppm * 1e-6 * (t_stamp - drift_ref_ns).
        """
        if self.latency_auto or self.clock_offset_auto or self.drift_auto:
            from .errors import SyncError

            raise SyncError("sync values are 'auto' and have not been estimated yet (ingest estimates them)")
        stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
        shift = int(round((self.latency_s + self.clock_offset_s) * 1e9))
        out = stamp_ns - shift
        if self.clock_drift_ppm and len(stamp_ns):
            ref = self.drift_ref_ns if self.drift_ref_ns is not None else int(stamp_ns.min())
            out = out - np.round((stamp_ns - ref).astype(np.float64) * self.clock_drift_ppm * 1e-6).astype(np.int64)
        return out


@dataclass(frozen=True)
class QualityConfig:
    """[quality]: per-label thresholds folded into ``label_ok`` (docs/quality.md). None = not checked.

    The defaults check nothing beyond the core rules (pose present, gap <= max_gap_s), so a clean
    recording keeps every frame it can interpolate; ``quasi_static_*`` only set the ``quasi_static`` column.
    """

    max_angular_speed_deg_s: float | None = None  # pointing direction's angular speed in the camera frame
    max_speed_m_s: float | None = None  # fingertip speed in the camera frame
    max_mocap_error_m: float | None = None  # source's residual / mean marker error, where it has one
    require_in_view: bool = False
    require_in_range: bool = False
    quasi_static_deg_s: float = 5.0
    quasi_static_m_s: float = 0.02


# --------------------------------------------------------------------------- [source] configs


class SourceConfig(Protocol):
    """What the session needs of a ``[source]`` config. Each kind's frozen dataclass lives in its own
    module of :mod:`pointdata.sources` and registers itself there (:mod:`pointdata.sources.registry`)."""

    kind: str

    @property
    def path(self) -> str:
        """The recording file, relative to the session folder (what :attr:`Session.source_path` resolves)."""
        ...

    @property
    def image_topic(self) -> str:
        """Where the images come from, for messages."""
        ...

    def toml_items(self) -> dict[str, Any]:
        """The ``[source]`` keys as written to session.toml (optional keys at their default left out)."""
        ...


def toml_plain(v: Any) -> Any:
    """A config value as the plain TOML value tomlkit writes (tuples -> lists, numpy scalars -> Python)."""
    if isinstance(v, (tuple, list)):
        return [toml_plain(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    return v


def source_items(cfg: Any, keys: tuple[str, ...], defaults: dict[str, Any]) -> dict[str, Any]:
    """``kind`` and ``keys`` of a source config, leaving out optional keys at their default."""
    out: dict[str, Any] = {"kind": cfg.kind}
    for k in keys:
        v = getattr(cfg, k)
        if k in defaults and v == defaults[k]:
            continue
        out[k] = toml_plain(v)
    return out


def _toml_table(items: dict[str, Any]) -> Any:
    import tomlkit

    table = tomlkit.table()
    for k, v in items.items():
        table.add(k, v)
    return table


def __getattr__(name: str) -> Any:
    """The config classes of the registered source kinds, by class name (``from pointdata.session import
    McapSourceConfig`` as before they moved to their modules); nothing is listed here."""
    if name.endswith("SourceConfig"):
        from .sources.registry import formats

        for fmt in formats():
            if fmt.config is not None and fmt.config.__name__ == name:
                return fmt.config
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class Session:
    """One recording session: who, where, the rig's constants, and where the data is."""

    name: str
    participant: str
    environment: str
    tags: tuple[str, ...]
    camera: CameraIntrinsics
    calibration: Calibration
    sync: SyncConfig
    source: SourceConfig
    directory: Path = field(compare=False)
    quality: QualityConfig = field(default_factory=QualityConfig)

    @property
    def source_path(self) -> Path:
        return (self.directory / self.source.path).resolve()

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready record of the session (stored in pointdata.json)."""
        from dataclasses import asdict

        d = asdict(self)
        d["directory"] = str(self.directory)
        return d


# --------------------------------------------------------------------------- loading


class Table:
    """Reads one TOML table, tracking which keys were used so unknown keys can be reported.

    Each source kind's ``load_config`` gets its ``[source]`` table as one of these: ``get`` / ``floats`` /
    ``str_list`` / ``points`` check a key's type; ``key(k)`` is its dotted name for an error's item.
    """

    def __init__(self, data: dict, where: str, path: Path):
        self.data, self.where, self.path = data, where, path
        self.used: set[str] = set()

    def key(self, key: str) -> str:
        """``key`` with the table's dotted name (``source.csv``), as errors name it."""
        return f"{self.where}.{key}" if self.where else key

    def get(self, key: str, kind: type | tuple[type, ...], *, required: bool = True, default: Any = None) -> Any:
        self.used.add(key)
        if key not in self.data:
            if required:
                near = difflib.get_close_matches(key, [k for k in self.data if k not in self.used], n=1, cutoff=0.6)
                hint = f" (the table has an unknown key {near[0]!r}: a typo for {key!r}?)" if near else ""
                raise SessionError("missing required key" + hint, path=self.path, item=self.key(key))
            return default
        value = self.data[key]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(value, bool) and kind is not bool or not isinstance(value, kind):
            want = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
            raise SessionError(
                f"expected {want}, got {type(value).__name__} {value!r}", path=self.path, item=self.key(key)
            )
        return value

    def floats(self, key: str, n: int, *, required: bool = True, default: Any = None) -> tuple[float, ...] | None:
        value = self.get(key, list, required=required, default=default)
        if value is None or value is default:
            return default
        ok = len(value) == n and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        if not ok:
            raise SessionError(f"expected a list of {n} numbers, got {value!r}", path=self.path, item=self.key(key))
        out = tuple(float(v) for v in value)
        if not all(np.isfinite(out)):
            raise SessionError(f"values must be finite, got {value!r}", path=self.path, item=self.key(key))
        return out

    def table(self, key: str) -> Table:
        value = self.get(key, dict)
        return Table(value, self.key(key), self.path)

    def str_list(self, key: str) -> tuple[str, ...]:
        """An optional list of non-empty names (``()`` when absent)."""
        value = self.get(key, list, required=False, default=[])
        if not all(isinstance(v, str) and v for v in value):
            raise SessionError(f"expected a list of names, got {value!r}", path=self.path, item=self.key(key))
        return tuple(value)

    def points(self, key: str, n: int) -> tuple[tuple[float, float, float], ...] | None:
        """An optional list of ``n`` points ``[x, y, z]`` (None when absent)."""
        value = self.get(key, list, required=False, default=None)
        if value is None:
            return None
        ok = len(value) == n and all(
            isinstance(p, list) and len(p) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                        for v in p)
            for p in value
        )
        if not ok:
            raise SessionError(f"expected {n} points [x, y, z] (one per marker), got {value!r}", path=self.path,
                               item=self.key(key))
        return tuple(tuple(float(v) for v in p) for p in value)  # type: ignore[misc]

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            near = difflib.get_close_matches(unknown[0], sorted(self.used - set(self.data)) or sorted(self.used), n=1,
                                             cutoff=0.6)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise SessionError(
                f"unknown key ({hint}known: {', '.join(sorted(self.used))})", path=self.path, item=self.key(unknown[0])
            )




def _positive(value: float, path: Path, item: str) -> float:
    if not (value > 0 and np.isfinite(value)):
        raise SessionError(f"must be finite and > 0, got {value}", path=path, item=item)
    return value


def _finite(value: float, path: Path, item: str) -> float:
    if not np.isfinite(value):
        raise SessionError(f"must be finite, got {value}", path=path, item=item)
    return value


def _normalised(v: tuple[float, ...], n: float) -> tuple[float, ...]:
    """``v / n``, but ``v`` itself when it is already unit to rounding, so that loading a written file
    again gives the same values (a vector divided by its norm once is not always a fixed point)."""
    if abs(n - 1.0) <= 4 * np.finfo(float).eps:
        return tuple(float(x) for x in v)
    return tuple(float(x) / n for x in v)


def _unit_quaternion(q: tuple[float, ...], path: Path, item: str) -> tuple[float, float, float, float]:
    n = float(np.linalg.norm(q))
    if abs(n - 1.0) > QUATERNION_TOLERANCE:
        raise SessionError(f"not a unit quaternion (norm {n:.6f}); give x, y, z, w with norm 1", path=path, item=item)
    return _normalised(q, n)  # type: ignore[return-value]


def _load_source(src: Table) -> SourceConfig:
    """``[source]``: ``kind`` picks the registered format, whose loader reads and checks its keys."""
    from .sources.registry import source_format, session_kinds

    kind = src.get("kind", str)
    fmt = source_format(kind)
    if fmt is None or fmt.load_config is None:
        supported = ", ".join(repr(k) for k in session_kinds())
        raise SessionError(f"unsupported source kind {kind!r} (supported: {supported})", path=src.path,
                           item="source.kind")
    cfg = fmt.load_config(src)
    src.finish()
    return cfg


def _sync_seconds(table: Table, key: str, *, required: bool = True, default: float = 0.0) -> tuple[float, bool]:
    """A [sync] value in seconds (or ppm), or the string "auto": (value, is_auto)."""
    value = table.get(key, (float, int, str), required=required, default=default)
    if isinstance(value, str):
        if value.strip().lower() != AUTO:
            raise SessionError(f"expected a number of seconds or \"auto\", got {value!r}", path=table.path, item=table.key(key))
        return 0.0, True
    if not np.isfinite(value):
        raise SessionError("must be finite", path=table.path, item=table.key(key))
    return float(value), False


def _load_sync(sy: Table, path: Path) -> SyncConfig:
    offset, offset_auto = _sync_seconds(sy, "clock_offset_s")
    latency, latency_auto = _sync_seconds(sy, "latency_s")
    drift, drift_auto = _sync_seconds(sy, "clock_drift_ppm", required=False)
    search = sy.floats("search_s", 2, required=False, default=None)
    if search is not None and not search[1] > search[0]:
        raise SessionError(f"expected [low, high] with high > low, got {list(search)}", path=path, item="sync.search_s")
    sync = SyncConfig(
        clock_offset_s=offset,
        latency_s=latency,
        max_gap_s=_positive(sy.get("max_gap_s", float), path, "sync.max_gap_s"),
        latency_auto=latency_auto,
        clock_offset_auto=offset_auto,
        clock_drift_ppm=drift,
        drift_auto=drift_auto,
        search_s=search,  # type: ignore[arg-type]
    )
    if drift_auto and not (latency_auto or offset_auto):
        raise SessionError('"auto" drift is estimated together with the shift: set latency_s or clock_offset_s '
                           'to "auto" too', path=path, item="sync.clock_drift_ppm")
    sy.finish()
    return sync


def _load_quality(top: Table, path: Path) -> QualityConfig:
    if "quality" not in top.data:
        top.used.add("quality")
        return QualityConfig()
    q = top.table("quality")

    def opt(key: str) -> float | None:
        v = q.get(key, float, required=False, default=None)
        return None if v is None else _positive(v, path, f"quality.{key}")

    cfg = QualityConfig(
        max_angular_speed_deg_s=opt("max_angular_speed_deg_s"),
        max_speed_m_s=opt("max_speed_m_s"),
        max_mocap_error_m=opt("max_mocap_error_m"),
        require_in_view=q.get("require_in_view", bool, required=False, default=False),
        require_in_range=q.get("require_in_range", bool, required=False, default=False),
        quasi_static_deg_s=opt("quasi_static_deg_s") or QualityConfig.quasi_static_deg_s,
        quasi_static_m_s=opt("quasi_static_m_s") or QualityConfig.quasi_static_m_s,
    )
    q.finish()
    return cfg


def _load_camera(cam: Table, path: Path) -> CameraIntrinsics:
    distortion = cam.get("distortion", list, required=False, default=None)
    if distortion is not None:
        if not (len(distortion) in (4, 5, 8, 12, 14) and all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in distortion)):
            raise SessionError(
                f"expected 4, 5, 8, 12 or 14 OpenCV coefficients, got {distortion!r}", path=path, item="camera.distortion"
            )
        distortion = tuple(float(v) for v in distortion)
    camera = CameraIntrinsics(
        width=cam.get("width", int),
        height=cam.get("height", int),
        fx=_positive(cam.get("fx", float), path, "camera.fx"),
        fy=_positive(cam.get("fy", float), path, "camera.fy"),
        cx=_finite(cam.get("cx", float), path, "camera.cx"),
        cy=_finite(cam.get("cy", float), path, "camera.cy"),
        distortion=distortion or (0.0, 0.0, 0.0, 0.0, 0.0),
    )
    for key in ("width", "height"):
        if getattr(camera, key) <= 0:
            raise SessionError("must be > 0", path=path, item=f"camera.{key}")
    cam.finish()
    return camera


def _session_toml_path(session_dir: str | Path) -> Path:
    """The session.toml of a session folder (or the toml path itself); SessionError, with a hint, if missing."""
    p = Path(session_dir)
    path = p if p.suffix == ".toml" else p / SESSION_FILE
    if not path.is_file():
        what = "session folder has no session.toml" if p.is_dir() else "no such session folder"
        if p.is_dir():
            if (p / "pointdata.json").is_file():
                what += " (it is a pointdata dataset: `pointdata sessions DIR` lists its sessions)"
            else:
                inner = sorted(d.name for d in p.iterdir() if (d / SESSION_FILE).is_file())
                if inner:
                    what += (f"; it holds {len(inner)} session folders ({', '.join(inner[:3])}"
                             f"{', ...' if len(inner) > 3 else ''}): give them all with {str(p).rstrip('/')}/*")
        raise SessionError(what, path=p)
    return path


def _read_session_toml(path: Path) -> dict[str, Any]:
    """Parse session.toml; SessionError when it is not valid TOML (or not UTF-8)."""
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise SessionError(f"not valid TOML: {err}", path=path) from err


def _load_identity(top: Table, path: Path) -> tuple[str, str, str, list[str]]:
    """The checked session name, participant, environment and tags."""
    name = top.get("session", str, required=False, default=path.parent.resolve().name)
    if not SESSION_NAME_RE.match(name):
        raise SessionError(
            f"session name {name!r} must be letters, digits, '.', '_' or '-' (set `session = \"...\"`)",
            path=path,
            item="session",
        )
    participant = top.get("participant", str)
    environment = top.get("environment", str)
    for key, v in (("participant", participant), ("environment", environment)):
        if not v.strip():
            raise SessionError("must not be empty", path=path, item=key)
    tags = top.get("tags", list, required=False, default=[])
    if not all(isinstance(t, str) for t in tags):
        raise SessionError(f"expected a list of strings, got {tags!r}", path=path, item="tags")
    return name, participant, environment, tags


def _refuse_marker_recording(raw: dict[str, Any], path: Path) -> None:
    """SessionError pointing to pointing-measures when the toml is a marker recording (no camera)."""
    if "camera" not in raw and ("roles" in raw or "pointing" in raw):
        raise SessionError(
            "missing required key: this is a marker recording ([roles] / [pointing], no camera); "
            f"measure it with `pointdata pointing-measures {path.parent} --out OUT`, not ingest",
            path=path, item="camera")


def _load_calibration(cal: Table, path: Path) -> Calibration:
    """The [calibration] table: fingertip offset, unit finger axis, optical frame in the camera body."""
    axis = cal.floats("finger_axis", 3)
    norm = float(np.linalg.norm(axis))
    if norm < 1e-9:
        raise SessionError("must not be the zero vector", path=path, item="calibration.finger_axis")
    oic = cal.table("optical_in_camera_body")
    optical = RigidTransform(
        translation_m=oic.floats("translation_m", 3),  # type: ignore[arg-type]
        rotation_xyzw=_unit_quaternion(
            oic.floats("rotation_xyzw", 4), path, "calibration.optical_in_camera_body.rotation_xyzw"
        ),
    )
    oic.finish()
    calibration = Calibration(
        fingertip_offset_m=cal.floats("fingertip_offset_m", 3),  # type: ignore[arg-type]
        finger_axis=_normalised(axis, norm),  # type: ignore[arg-type]
        optical_in_camera_body=optical,
    )
    cal.finish()
    return calibration


def load_session(session_dir: str | Path) -> Session:
    """Load ``SESSION_DIR/session.toml`` (or a path to the toml itself) into a :class:`Session`."""
    path = _session_toml_path(session_dir)
    raw = _read_session_toml(path)
    top = Table(raw, "", path)
    name, participant, environment, tags = _load_identity(top, path)
    _refuse_marker_recording(raw, path)
    camera = _load_camera(top.table("camera"), path)
    calibration = _load_calibration(top.table("calibration"), path)

    sync = _load_sync(top.table("sync"), path)
    quality = _load_quality(top, path)

    source = _load_source(top.table("source"))
    top.finish()
    return Session(
        name=name,
        participant=participant,
        environment=environment,
        tags=tuple(tags),
        camera=camera,
        calibration=calibration,
        sync=sync,
        source=source,
        directory=path.parent.resolve(),
        quality=quality,
    )


def load_camera_and_sync(session_dir: str | Path) -> tuple[CameraIntrinsics | None, SyncConfig | None]:
    """``[camera]`` and ``[sync]`` of a session.toml that may not be complete yet (calibration fills it in).

    Each table present is checked as :func:`load_session` checks it (``"auto"`` sync values included);
    a table that is absent is None.
    """
    p = Path(session_dir)
    path = p if p.suffix == ".toml" else p / SESSION_FILE
    if not path.is_file():
        raise SessionError("no such file", path=path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise SessionError(f"not valid TOML: {err}", path=path) from err
    top = Table(raw, "", path)
    camera = _load_camera(top.table("camera"), path) if "camera" in raw else None
    sync = _load_sync(top.table("sync"), path) if "sync" in raw else None
    return camera, sync


def session_toml(session: Session) -> str:
    """Render a :class:`Session` back to session.toml text, the inverse of :func:`load_session`.

    Written through tomlkit, so any string (quotes, backslashes, newlines, unicode) loads back as it was.
    ``"auto"`` sync values are written as "auto"; optional keys at their default are left out.
    """
    import tomlkit

    c, cal, oic = session.camera, session.calibration, session.calibration.optical_in_camera_body
    doc = tomlkit.document()
    for k, v in (("session", session.name), ("participant", session.participant),
                 ("environment", session.environment), ("tags", list(session.tags))):
        doc.add(k, v)
    doc.add(tomlkit.nl())
    doc.add("camera", _toml_table({
        "width": int(c.width), "height": int(c.height), "fx": float(c.fx), "fy": float(c.fy),
        "cx": float(c.cx), "cy": float(c.cy), "distortion": toml_plain(c.distortion)}))
    calibration = _toml_table({"fingertip_offset_m": toml_plain(cal.fingertip_offset_m),
                               "finger_axis": toml_plain(cal.finger_axis)})
    calibration.add(tomlkit.nl())
    calibration.add("optical_in_camera_body", _toml_table({
        "translation_m": toml_plain(oic.translation_m), "rotation_xyzw": toml_plain(oic.rotation_xyzw)}))
    doc.add("calibration", calibration)
    doc.add("sync", _toml_table(_sync_items(session.sync)))
    quality = _quality_items(session.quality)
    if quality:
        doc.add("quality", _toml_table(quality))
    doc.add("source", _toml_table(session.source.toml_items()))
    return tomlkit.dumps(doc)


def _sync_items(s: SyncConfig) -> dict[str, Any]:
    def val(v: float, auto: bool) -> str | float:
        return AUTO if auto else float(v)

    out: dict[str, Any] = {"clock_offset_s": val(s.clock_offset_s, s.clock_offset_auto),
                           "latency_s": val(s.latency_s, s.latency_auto), "max_gap_s": float(s.max_gap_s)}
    if s.clock_drift_ppm or s.drift_auto:
        out["clock_drift_ppm"] = val(s.clock_drift_ppm, s.drift_auto)
    if s.search_s is not None:
        out["search_s"] = [float(s.search_s[0]), float(s.search_s[1])]
    return out


def _quality_items(q: QualityConfig) -> dict[str, Any]:
    """The [quality] keys that differ from the defaults (an empty dict: no [quality] table)."""
    return {k: toml_plain(v) for k, v in q.__dict__.items() if v is not None and v != getattr(QualityConfig, k)}
