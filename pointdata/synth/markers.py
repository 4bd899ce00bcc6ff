"""A synthetic marker recording whose person points with known FA / IF / EF geometry.

``pointdata synth OUT --mode markers`` writes a Motive CSV (format 1.23, markers only, millimetres)
or a C3D file with markers on a target plate, the index finger (tip, knuckle), the wrist (radial,
ulnar), the elbow (lateral, medial) and eyeglasses (left, right: their mean is the nose root), plus
a session.toml mapping them to roles and a truth.parquet with the exact e_FA, e_IF, e_EF of every
pointing frame.

Each pointing event: the person stands (or sits, or crouches) at a new place 1 .. 5 m from the
target with the arm down, raises the arm at constant speed, holds it still for ``hold_s`` and lowers
it. The held pose is built backwards from the wanted errors: the EF line (nose root -> tip) is
turned away from the target centre by asin(e_EF / |g - nose root|), so the distance from g to the
line is exactly e_EF; the knuckle is then placed so the IF line through the tip misses g by e_IF,
and the elbow so the FA line through the wrist misses g by e_FA. World frame: Y up (Motive's
default), metres in truth.parquet.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import DatasetError

MARKERS = {
    "target": ("target:1", "target:2", "target:3", "target:4"),
    "finger_tip": ("finger:tip",),
    "knuckle": ("finger:knuckle",),
    "wrist": ("wrist:radial", "wrist:ulnar"),
    "elbow": ("elbow:lateral", "elbow:medial"),
    "nose_root": ("glasses:left", "glasses:right"),
}
STANCES = {"standing": 1.62, "sitting": 1.22, "crouching": 0.98}  # nose-root height, metres
MEAN_ERR_M = {"FA": 0.492, "IF": 0.333, "EF": 0.158}  # the paper's overall means, for plausible draws
REST_S, MOVE_S = 1.0, 0.6
TARGET_CENTRE = np.array([0.0, 1.0, 0.0])
MARKER_FORMATS = ("motive", "c3d")  # Motive CSV export, C3D
POINTING_SELECTIONS = ("ranges", "detector")  # session.toml [pointing]: the true holds, or the quasi-static detector


@dataclass(frozen=True)
class MarkerSynthConfig:
    seconds: float = 20.0  # one event per REST_S + 2 MOVE_S + hold_s
    rate_hz: float = 120.0
    hold_s: float = 1.5
    distances_m: tuple[float, ...] = (1.0, 2.0, 3.0, 4.0, 5.0)
    format: str = "motive"  # or "c3d"
    selection: str = "ranges"  # session.toml [pointing]: "ranges" (the true holds) or "detector"
    dropout: bool = True  # the knuckle marker unseen for 0.2 s in the first hold
    noise_mm: float = 0.0
    participant: str = "P01"
    environment: str = "synth-lab"
    seed: int = 0

    @property
    def event_s(self) -> float:
        return REST_S + 2 * MOVE_S + self.hold_s


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _perp(w: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    u = np.cross(w, rng.normal(size=3))
    return _unit(u)


def _miss(origin: np.ndarray, g: np.ndarray, err: float, rng: np.random.Generator) -> np.ndarray:
    """A unit direction from ``origin`` whose line passes exactly ``err`` from ``g``."""
    w = _unit(g - origin)
    theta = np.arcsin(err / np.linalg.norm(g - origin))
    return np.cos(theta) * w + np.sin(theta) * _perp(w, rng)


def held_pose(nose: np.ndarray, g: np.ndarray, err: dict[str, float], rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Role points of a held pointing pose with e_FA, e_IF, e_EF = ``err`` (metres) exactly."""
    tip = nose + 0.62 * _miss(nose, g, err["EF"], rng)
    d_if = _miss(tip, g, err["IF"], rng)
    knuckle = tip - 0.085 * d_if
    wrist = knuckle - 0.09 * _unit(d_if + 0.15 * _perp(d_if, rng))  # the hand is not quite in line
    elbow = wrist - 0.26 * _miss(wrist, g, err["FA"], rng)
    return {"finger_tip": tip, "knuckle": knuckle, "wrist": wrist, "elbow": elbow, "nose_root": nose}


def rest_pose(nose: np.ndarray, facing: np.ndarray) -> dict[str, np.ndarray]:
    """Arm hanging by the side of a person whose nose root is ``nose``, facing ``facing`` (horizontal)."""
    up = np.array([0.0, 1.0, 0.0])
    side = _unit(np.cross(facing, up))
    shoulder = nose - 0.25 * up + 0.19 * side
    elbow = shoulder - 0.29 * up
    wrist = elbow - 0.26 * up + 0.02 * facing
    knuckle = wrist - 0.09 * up
    return {"finger_tip": knuckle - 0.085 * up, "knuckle": knuckle, "wrist": wrist, "elbow": elbow, "nose_root": nose}


def _marker_offsets(role: str, pose: dict[str, np.ndarray], facing: np.ndarray) -> list[np.ndarray]:
    """Marker positions of a role; symmetric pairs / plates so their mean is the role point exactly."""
    up = np.array([0.0, 1.0, 0.0])
    side = _unit(np.cross(facing, up))
    p = pose[role]
    if role in ("wrist", "elbow"):
        a = _unit(pose["knuckle"] - pose["wrist"] if role == "wrist" else pose["wrist"] - pose["elbow"])
        h = _unit(np.cross(a, up if abs(a @ up) < 0.95 else side))
        r = 0.025 if role == "wrist" else 0.035
        return [p + r * h, p - r * h]
    if role == "nose_root":
        return [p + 0.07 * side, p - 0.07 * side]
    return [p]


_ROLES = ("finger_tip", "knuckle", "wrist", "elbow", "nose_root")


def _check_marker_args(out: Path, cfg: MarkerSynthConfig) -> None:
    """Refuse a non-empty output folder and unknown marker formats or pointing selections."""
    if out.exists() and any(out.iterdir()):
        raise DatasetError("output folder exists and is not empty", path=out)
    if cfg.format not in MARKER_FORMATS:
        raise DatasetError(f"marker format must be 'motive' or 'c3d', not {cfg.format!r}")
    if cfg.selection not in POINTING_SELECTIONS:
        raise DatasetError(f"pointing selection must be 'ranges' or 'detector', not {cfg.selection!r}")


def _fill(pos: dict[str, np.ndarray], facing_t: np.ndarray, i0: int, i1: int, a: dict, b: dict,
          fa: np.ndarray, fb: np.ndarray) -> None:
    """Interpolate the joint positions and facing linearly from (a, fa) to (b, fb) over frames i0..i1."""
    s = (np.arange(i0, i1) - i0) / max(i1 - i0, 1)
    for r in _ROLES:
        pos[r][i0:i1] = a[r] + s[:, None] * (b[r] - a[r])
    facing_t[i0:i1] = fa + s[:, None] * (fb - fa)


def _draw_event(k: int, cfg: MarkerSynthConfig, rng: np.random.Generator) -> tuple:
    """Draw event k's place and errors: (stance, distance to the target, errors in m, held pose, rest pose, facing)."""
    g = TARGET_CENTRE
    stance_names = list(STANCES)
    dist = cfg.distances_m[k % len(cfg.distances_m)]
    stance = stance_names[(k // len(cfg.distances_m)) % len(STANCES)]
    az = rng.uniform(-np.pi / 3, np.pi / 3)
    horiz = dist * np.array([np.sin(az), 0.0, np.cos(az)])
    nose = np.array([horiz[0], STANCES[stance], horiz[2]])
    facing = _unit(np.array([-horiz[0], 0.0, -horiz[2]]))
    dn = np.linalg.norm(g - nose)
    err = {m: float(min(MEAN_ERR_M[m] * (dn / 3.0) * rng.uniform(0.5, 1.5), 0.5 * dn)) for m in MEAN_ERR_M}
    held = held_pose(nose, g, err, rng)
    rest = rest_pose(nose, facing)
    return stance, dn, err, held, rest, facing


def _simulate_joints(cfg: MarkerSynthConfig, rng: np.random.Generator, n: int, n_events: int, t: np.ndarray):
    """Move the arm through the events: (joint tracks, facing, truth columns, event per frame, ranges, events)."""
    pos = {r: np.full((n, 3), np.nan) for r in _ROLES}
    facing_t = np.zeros((n, 3))
    truth = {k: np.full(n, np.nan) for k in ("err_fa_mm", "err_if_mm", "err_ef_mm", "distance_m")}
    event = np.full(n, -1, dtype=np.int64)
    ranges: list[tuple[float, float]] = []
    events = []
    prev_rest = None
    i = 0
    for k in range(n_events):
        stance, dn, err, held, rest, facing = _draw_event(k, cfg, rng)
        r_end = i + int(round(REST_S * cfg.rate_hz))
        up_end = r_end + int(round(MOVE_S * cfg.rate_hz))
        h_end = up_end + int(round(cfg.hold_s * cfg.rate_hz))
        down_end = h_end + int(round(MOVE_S * cfg.rate_hz))
        prev = prev_rest or (rest, facing)
        _fill(pos, facing_t, i, r_end, prev[0], rest, prev[1], facing)  # walk to the new place with the arm down
        _fill(pos, facing_t, r_end, up_end, rest, held, facing, facing)
        _fill(pos, facing_t, up_end, h_end, held, held, facing, facing)
        _fill(pos, facing_t, h_end, down_end, held, rest, facing, facing)
        event[up_end:h_end] = k
        for m in MEAN_ERR_M:
            truth[f"err_{m.lower()}_mm"][up_end:h_end] = err[m] * 1000.0
        truth["distance_m"][up_end:h_end] = dn
        ranges.append((round(float(t[up_end]), 6), round(float(t[h_end - 1]), 6)))
        events.append({"event": k, "stance": stance, "distance_m": dn,
                       **{f"err_{m.lower()}_mm": err[m] * 1000.0 for m in MEAN_ERR_M}})
        prev_rest = (rest, facing)
        i = down_end
    _fill(pos, facing_t, i, n, prev_rest[0], prev_rest[0], prev_rest[1], prev_rest[1])  # type: ignore[index]
    return pos, facing_t, truth, event, ranges, events


def _marker_tracks(pos: dict[str, np.ndarray], facing_t: np.ndarray, n: int) -> dict[str, np.ndarray]:
    """Place the target plate's and every body marker's position in each frame."""
    markers: dict[str, np.ndarray] = {}
    plate = [np.array(v) for v in ((0.05, 0.05, 0.0), (-0.05, 0.05, 0.0), (-0.05, -0.05, 0.0), (0.05, -0.05, 0.0))]
    for name, off in zip(MARKERS["target"], plate):
        markers[name] = np.tile(TARGET_CENTRE + off, (n, 1))
    for f in range(n):
        pose_f = {r: pos[r][f] for r in _ROLES}
        for r in _ROLES:
            for name, p in zip(MARKERS[r], _marker_offsets(r, pose_f, facing_t[f])):
                markers.setdefault(name, np.full((n, 3), np.nan))[f] = p
    return markers


def _degrade_markers(markers: dict[str, np.ndarray], cfg: MarkerSynthConfig, rng: np.random.Generator,
                     event: np.ndarray, n: int, n_events: int) -> np.ndarray:
    """Drop the knuckle marker briefly in the first event and add noise; return the all-markers-seen flags."""
    seen_all = np.ones(n, bool)
    if cfg.dropout and n_events:
        a = int(np.flatnonzero(event == 0)[0]) + int(0.3 * cfg.rate_hz)
        b = a + int(0.2 * cfg.rate_hz)
        markers["finger:knuckle"][a:b] = np.nan
        seen_all[a:b] = False
    if cfg.noise_mm > 0:
        for name in markers:
            markers[name] = markers[name] + rng.normal(scale=cfg.noise_mm / 1000.0, size=(n, 3))
    return seen_all


def _write_recording(out: Path, markers: dict[str, np.ndarray], cfg: MarkerSynthConfig) -> str:
    """Write take.csv (Motive) or take.c3d; return the session.toml [source] table for it."""
    if cfg.format == "motive":
        (out / "take.csv").write_text(motive_markers_csv(markers, cfg.rate_hz), encoding="utf-8")
        return '[source]\nkind = "motive"\ncsv = "take.csv"\n'
    write_markers_c3d(out / "take.c3d", markers, cfg.rate_hz)
    return '[source]\nkind = "c3d"\nc3d = "take.c3d"\n'


def _write_session_toml(out: Path, cfg: MarkerSynthConfig, source: str, ranges: list[tuple[float, float]]) -> None:
    """Write session.toml: names, the [source] table, the marker roles and the pointing selection."""
    role_lines = "\n".join(
        f"{r} = " + (f'"{v[0]}"' if len(v) == 1 else "[" + ", ".join(f'"{x}"' for x in v) + "]")
        for r, v in MARKERS.items())
    if cfg.selection == "ranges":
        pointing = "ranges_s = [" + ", ".join(f"[{a}, {b}]" for a, b in ranges) + "]\n"
    else:
        pointing = 'detector = "quasi-static"\n'
    name = f"markers-{cfg.participant}"
    (out / "session.toml").write_text(
        f"# A synthetic marker recording (pointdata synth --mode markers --seed {cfg.seed}).\n"
        f'session = "{name}"\nparticipant = "{cfg.participant}"\nenvironment = "{cfg.environment}"\n\n'
        f"{source}\n[roles]\n{role_lines}\n\n[pointing]\n{pointing}", encoding="utf-8")


def synthesize_markers(out_dir: str | Path, cfg: MarkerSynthConfig = MarkerSynthConfig()) -> Path:
    """Write session.toml, the recording (take.csv or take.c3d), truth.parquet and truth.json."""
    out = Path(out_dir)
    _check_marker_args(out, cfg)
    rng = np.random.default_rng(cfg.seed)
    n_events = max(1, int(cfg.seconds // cfg.event_s))
    n = int(round(n_events * cfg.event_s * cfg.rate_hz)) + int(REST_S * cfg.rate_hz)
    t = np.arange(n) / cfg.rate_hz
    pos, facing_t, truth, event, ranges, events = _simulate_joints(cfg, rng, n, n_events, t)
    markers = _marker_tracks(pos, facing_t, n)
    seen_all = _degrade_markers(markers, cfg, rng, event, n, n_events)

    out.mkdir(parents=True, exist_ok=True)
    source = _write_recording(out, markers, cfg)
    _write_session_toml(out, cfg, source, ranges)
    pd.DataFrame({"frame": np.arange(n), "t_s": t, "pointing": event >= 0, "event": event, "all_seen": seen_all,
                  **truth}).to_parquet(out / "truth.parquet", index=False)
    (out / "truth.json").write_text(json.dumps({"events": events, "ranges_s": ranges, "rate_hz": cfg.rate_hz,
                                                "up_axis": "Y"}, indent=2), encoding="utf-8")
    return out


def motive_markers_csv(markers: dict[str, np.ndarray], rate_hz: float) -> str:
    """A Motive 2.x CSV export (format 1.23, millimetres) of labelled markers (Type ``Marker``)."""
    n = len(next(iter(markers.values())))
    meta = [("Format Version", "1.23"), ("Take Name", "synth markers"), ("Take Notes", ""),
            ("Capture Frame Rate", f"{rate_hz:.6f}"), ("Export Frame Rate", f"{rate_hz:.6f}"),
            ("Capture Start Time", "2026-01-05 03.49.50.755 PM"), ("Total Frames in Take", str(n)),
            ("Total Exported Frames", str(n)), ("Rotation Type", "Quaternion"), ("Length Units", "Millimeters"),
            ("Coordinate Space", "Global")]
    types, names, ids, comps, axes, cols = [], [], [], [], [], []
    for k, (name, m) in enumerate(markers.items()):
        for j, a in enumerate("XYZ"):
            types.append("Marker"), names.append(name), ids.append(f"{0x5A00 + k:X}"), comps.append("Position")
            axes.append(a), cols.append(m[:, j] * 1000.0)
    lines = [",".join(f"{a},{b}" for a, b in meta), "", ",Type," + ",".join(types), ",Name," + ",".join(names),
             ",ID," + ",".join(ids), ",," + ",".join(comps), "Frame,Time (Seconds)," + ",".join(axes)]
    data = np.stack(cols, axis=1)
    for i in range(n):
        vals = ["" if not np.isfinite(v) else f"{v:.6f}" for v in data[i]]
        lines.append(f"{i},{i / rate_hz:.6f}," + ",".join(vals))
    return "\r\n".join(lines) + "\r\n"


def write_markers_c3d(path: Path, markers: dict[str, np.ndarray], rate_hz: float) -> None:
    """A C3D file (ezc3d, millimetres) of the markers; unseen points have residual -1."""
    import ezc3d

    labels = list(markers)
    pts = np.stack([markers[k] for k in labels], axis=0) * 1000.0  # (P, F, 3)
    arr = np.ones((4, len(labels), pts.shape[1]))
    arr[:3] = pts.transpose(2, 0, 1)
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [rate_hz]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(labels)
    c.add_parameter("POINT", "UNITS", "mm")
    c["data"]["points"] = arr
    c.write(str(path))
