"""Which body vector do people point along? The forearm / index-finger / eye-finger analysis.

The PointingNet paper (Section 3, Figure 3) compares three ways of measuring a pointing direction
from markers: FA (elbow -> wrist, through the wrist), IF (knuckle -> tip, through the tip) and EF
(nose root -> tip, through the tip). For each frame marked as pointing, the error of method k is
the shortest distance between the target centre g and the line through the key point p_k along v_k:

    e_k = |(g - p_k) x v_k| / |v_k|

This module reads a *marker recording* session (a Motive CSV with markers or a C3D file, plus a
session.toml that maps marker names to roles), picks the pointing frames (time ranges given in
session.toml, or a quasi-static detector), and computes e_k per frame, summarised per method overall
and by the participant's distance to the target (the nose root to the target centre).

session.toml of a marker recording (no camera, calibration or sync: there are no images)::

    participant = "P01"
    environment = "lab"

    [source]
    kind = "motive"            # or "c3d" (then: c3d = "take.c3d")
    csv = "take.csv"

    [roles]                    # a marker name, or a list of names whose mean is the point
    target = ["target:1", "target:2", "target:3", "target:4"]
    finger_tip = "finger:tip"
    knuckle = "finger:knuckle"
    wrist = ["wrist:radial", "wrist:ulnar"]
    elbow = ["elbow:lateral", "elbow:medial"]
    nose_root = ["glasses:left", "glasses:right"]   # eyeglasses markers: their mean is the nose root

    [pointing]                 # either time ranges (seconds on the MoCap clock, 0 at the first frame)
    ranges_s = [[1.0, 2.5], [4.0, 5.5]]
    # or the quasi-static detector:
    # detector = "quasi-static"
    # max_speed_m_s = 0.05     # finger tip and wrist speed below this ...
    # min_duration_s = 0.5     # ... for at least this long ...
    # max_angle_deg = 60.0     # ... with elbow -> tip within this angle of elbow -> target (arm raised toward it)
    # speed_window_s = 0.1     # speed = displacement over +-0.1 s (1 mm marker jitter gives ~7 mm/s)

A role given as a list is the mean of its markers in frames where *all* of them are seen (a mean of
a subset would move the point); a frame where any role is not seen is skipped with that reason.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from .errors import PointdataError, SessionError
from .geometry import pointing_error
from .session import SESSION_FILE, SESSION_NAME_RE, Table

ROLES = ("target", "finger_tip", "knuckle", "wrist", "elbow", "nose_root")
METHODS = ("FA", "IF", "EF")
METHOD_NAMES = {"FA": "forearm (elbow -> wrist)", "IF": "index finger (knuckle -> tip)",
                "EF": "eye-finger (nose root -> tip)"}
# (line origin role, point on the line the direction goes to): v_k = p[to] - p[from], through p[to]
METHOD_ROLES = {"FA": ("elbow", "wrist"), "IF": ("knuckle", "finger_tip"), "EF": ("nose_root", "finger_tip")}
DETECTOR = "quasi-static"
PAPER_MEAN_MM = {"FA": 491.9, "IF": 333.3, "EF": 157.8}  # the paper's overall means (Figure 3)


class MeasureError(PointdataError):
    """A marker recording cannot be analysed as asked (missing role, target never seen, ...)."""


@dataclass(frozen=True)
class PointingSelection:
    """[pointing]: which frames are pointing. ``ranges_s`` (MoCap clock) or the quasi-static detector."""

    ranges_s: tuple[tuple[float, float], ...] = ()
    detector: str | None = None
    max_speed_m_s: float = 0.05
    min_duration_s: float = 0.5
    max_angle_deg: float = 60.0
    speed_window_s: float = 0.1  # speeds are displacements over +-this, so marker jitter does not count


@dataclass(frozen=True)
class MarkerSession:
    """A marker recording: who, where, the file, marker roles and the pointing selection."""

    name: str
    participant: str
    environment: str
    tags: tuple[str, ...]
    kind: str  # "motive" or "c3d"
    path: str  # the recording, relative to ``directory``
    roles: dict[str, tuple[str, ...]]
    pointing: PointingSelection
    directory: Path = field(compare=False)

    @property
    def source_path(self) -> Path:
        return (self.directory / self.path).resolve()


# --------------------------------------------------------------------------- session.toml


def _role_names(tab: Table, role: str) -> tuple[str, ...]:
    value = tab.get(role, (str, list), required=False)
    if value is None:
        raise MeasureError(f"marker role {role!r} is not mapped (roles: {', '.join(ROLES)})", path=tab.path,
                           item=f"roles.{role}")
    names = (value,) if isinstance(value, str) else tuple(value)
    if not names or not all(isinstance(n, str) and n for n in names):
        raise SessionError(f"expected a marker name or a list of names, got {value!r}", path=tab.path,
                           item=f"roles.{role}")
    if len(set(names)) != len(names):
        raise SessionError("marker named twice", path=tab.path, item=f"roles.{role}")
    return names


def _load_pointing(top: Table, path: Path) -> PointingSelection:
    if "pointing" not in top.data:
        raise SessionError("missing [pointing]: give ranges_s = [[start, end], ...] or detector = "
                           f"\"{DETECTOR}\"", path=path, item="pointing")
    tab = top.table("pointing")
    ranges = tab.get("ranges_s", list, required=False, default=None)
    detector = tab.get("detector", str, required=False, default=None)
    if (ranges is None) == (detector is None):
        raise SessionError("give either ranges_s or detector, not " + ("both" if ranges else "neither"), path=path,
                           item="pointing.ranges_s")
    kw: dict[str, Any] = {}
    if ranges is not None:
        out = []
        for k, r in enumerate(ranges):
            ok = (isinstance(r, list) and len(r) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                               for v in r) and r[1] > r[0])
            if not ok:
                raise SessionError(f"expected [start, end] seconds with end > start, got {r!r}", path=path,
                                   item=f"pointing.ranges_s[{k}]")
            out.append((float(r[0]), float(r[1])))
        if not out:
            raise SessionError("no time range given", path=path, item="pointing.ranges_s")
        kw["ranges_s"] = tuple(out)
    else:
        if detector != DETECTOR:
            raise SessionError(f"unknown detector {detector!r} (supported: {DETECTOR!r})", path=path,
                               item="pointing.detector")
        kw["detector"] = detector
        for key in ("max_speed_m_s", "min_duration_s", "max_angle_deg", "speed_window_s"):
            v = tab.get(key, float, required=False, default=None)
            if v is not None:
                if not (v > 0 and math.isfinite(v)):
                    raise SessionError(f"must be finite and > 0, got {v}", path=path, item=f"pointing.{key}")
                kw[key] = v
    tab.finish()
    return PointingSelection(**kw)


def load_marker_session(session_dir: str | Path) -> MarkerSession:
    """Load a marker recording's ``session.toml`` (see the module docstring for its keys)."""
    p = Path(session_dir)
    path = p if p.suffix == ".toml" else p / SESSION_FILE
    if not path.is_file():
        raise SessionError("session folder has no session.toml" if p.is_dir() else "no such session folder",
                           path=path if p.is_dir() else p)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise SessionError(f"not valid TOML: {err}", path=path) from err
    if "roles" not in raw:
        raise SessionError("not a marker recording: no [roles] table mapping marker names to "
                           f"{', '.join(ROLES)}", path=path, item="roles")
    top = Table(raw, "", path)
    name = top.get("session", str, required=False, default=path.parent.resolve().name)
    if not SESSION_NAME_RE.match(name):
        raise SessionError(f"session name {name!r} must be letters, digits, '.', '_' or '-'", path=path,
                           item="session")
    participant = top.get("participant", str)
    environment = top.get("environment", str)
    tags = top.get("tags", list, required=False, default=[])
    if not all(isinstance(t, str) for t in tags):
        raise SessionError(f"expected a list of strings, got {tags!r}", path=path, item="tags")
    src = top.table("source")
    kind = src.get("kind", str)
    if kind not in ("motive", "c3d"):
        raise SessionError(f"unsupported marker source kind {kind!r} (supported: 'motive', 'c3d')", path=path,
                           item="source.kind")
    file = src.get("csv" if kind == "motive" else "c3d", str)
    src.finish()
    roles_tab = top.table("roles")
    roles = {r: _role_names(roles_tab, r) for r in ROLES}
    roles_tab.finish()
    pointing = _load_pointing(top, path)
    top.finish()
    return MarkerSession(name, participant, environment, tuple(tags), kind, file, roles, pointing,
                         path.parent.resolve())


# --------------------------------------------------------------------------- reading the roles


@dataclass
class RoleTracks:
    """Per-frame role points (metres, the recording's world frame), NaN where not seen."""

    t_s: np.ndarray  # (F,) MoCap clock, 0 at the first frame
    points: dict[str, np.ndarray]  # role -> (F, 3)
    rate_hz: float


def read_roles(session: MarkerSession) -> RoleTracks:
    """Read the recording and turn each role's markers into one point per frame."""
    path = session.source_path
    if session.kind == "motive":
        from .sources.motive import read_motive_csv

        names = sorted({n for ns in session.roles.values() for n in ns})
        take = read_motive_csv(path, assets=names)
        have = set(take.markers)
        get = take.marker
        t_ns, rate = take.t_ns, take.export_rate_hz
    else:
        from .sources.c3d import read_c3d

        take = read_c3d(path)
        have = set(take.labels) | {lab.strip() for lab in take.labels}
        get = take.marker
        t_ns, rate = take.t_ns, take.rate_hz
    points = {}
    for role, names in session.roles.items():
        missing = [n for n in names if n not in have]
        if missing:
            listing = sorted(have)
            shown = ", ".join(repr(n) for n in listing[:30]) + (f" (+{len(listing) - 30} more)" if len(listing) > 30 else "")
            raise MeasureError(f"marker {missing[0]!r} of role {role!r} is not in the recording; markers: "
                               f"{shown or 'none'}", path=path, item=f"roles.{role}")
        stack = np.stack([get(n) for n in names], axis=0)  # (M, F, 3)
        seen = np.isfinite(stack).all(axis=(0, 2))
        pt = np.full(stack.shape[1:], np.nan)
        pt[seen] = stack[:, seen].mean(axis=0)
        points[role] = pt
    if not np.isfinite(points["target"]).all(axis=1).any():
        raise MeasureError(f"the target ({', '.join(session.roles['target'])}) is never seen in the recording",
                           path=path, item="roles.target")
    return RoleTracks(np.asarray(t_ns, dtype=np.int64) / 1e9, points, float(rate))


# --------------------------------------------------------------------------- pointing frames


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index runs where mask is True."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _speed(p: np.ndarray, t: np.ndarray, window_s: float) -> np.ndarray:
    """|p(t + w) - p(t - w)| / 2w with w = ``window_s`` (robust to marker jitter); NaN near the ends or
    where either sample is unseen."""
    n = len(p)
    k = max(1, int(round(window_s / np.median(np.diff(t))))) if n > 1 else 1
    v = np.full(n, np.nan)
    if n > 2 * k:
        v[k:n - k] = np.linalg.norm(p[2 * k:] - p[:n - 2 * k], axis=1) / (t[2 * k:] - t[:n - 2 * k])
    return v


def quasi_static(tracks: RoleTracks, sel: PointingSelection) -> np.ndarray:
    """The detector: tip and wrist slower than ``max_speed_m_s``, the arm raised toward the target
    (elbow -> tip within ``max_angle_deg`` of elbow -> target), for at least ``min_duration_s``."""
    p, t = tracks.points, tracks.t_s
    w = sel.speed_window_s
    slow = (_speed(p["finger_tip"], t, w) < sel.max_speed_m_s) & (_speed(p["wrist"], t, w) < sel.max_speed_m_s)
    a, b = p["finger_tip"] - p["elbow"], p["target"] - p["elbow"]
    cos = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    with np.errstate(invalid="ignore"):
        raised = np.degrees(np.arccos(np.clip(cos, -1, 1))) < sel.max_angle_deg
    ok = slow & raised  # NaN compares False
    out = np.zeros(len(t), bool)
    for s, e in _runs(ok):
        if t[e - 1] - t[s] + 1.0 / tracks.rate_hz >= sel.min_duration_s - 1e-9:
            out[s:e] = True
    return out


def pointing_events(tracks: RoleTracks, sel: PointingSelection) -> np.ndarray:
    """(F,) int: the pointing event of each frame (0, 1, ...), -1 where the frame is not pointing."""
    t = tracks.t_s
    event = np.full(len(t), -1, dtype=np.int64)
    if sel.detector is None:
        for k, (a, b) in enumerate(sel.ranges_s):
            inside = (t >= a - 1e-9) & (t <= b + 1e-9)
            if not inside.any():
                end = float(t[-1]) if len(t) else 0.0
                raise MeasureError(f"[{a:g}, {b:g}] s holds no frame (the recording spans 0 .. {end:.3f} s)",
                                   item=f"pointing.ranges_s[{k}]")
            event[inside & (event < 0)] = k
    else:
        for k, (s, e) in enumerate(_runs(quasi_static(tracks, sel))):
            event[s:e] = k
    return event


# --------------------------------------------------------------------------- the measure


def method_errors(points: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """e_k in metres for k in FA, IF, EF, frame by frame (NaN where a role is unseen);
    :func:`pointdata.geometry.pointing_error` is the paper's e_k = |(g - p_k) x v_k| / |v_k|."""
    g = points["target"]
    out = {}
    for k, (a, b) in METHOD_ROLES.items():
        out[k] = pointing_error(g, points[b], points[b] - points[a])
    return out


@dataclass
class SessionMeasures:
    """One session's per-frame errors (pointing frames only) and the frames it could not measure."""

    session: MarkerSession
    frames: pd.DataFrame  # session, participant, frame, t_s, event, distance_m, err_fa_mm, err_if_mm, err_ef_mm
    pointing_frames: int
    skipped: dict[str, int]  # reason -> pointing frames not measured
    events: int


def measure_session(session: MarkerSession, tracks: RoleTracks | None = None) -> SessionMeasures:
    """Per pointing frame: e_FA, e_IF, e_EF (mm) and the nose-root-to-target distance (m)."""
    tracks = tracks or read_roles(session)
    try:
        event = pointing_events(tracks, session.pointing)
    except MeasureError as err:
        raise MeasureError(err.detail, path=session.directory / SESSION_FILE, item=err.item) from None
    pointing = event >= 0
    seen = {r: np.isfinite(p).all(axis=1) for r, p in tracks.points.items()}
    skipped: dict[str, int] = {}
    left = pointing.copy()
    for role in ROLES:  # the first unseen role is the reason
        miss = left & ~seen[role]
        if miss.any():
            skipped[f"{role} not seen"] = int(miss.sum())
        left &= seen[role]
    err = method_errors(tracks.points)
    idx = np.flatnonzero(left)
    dist = np.linalg.norm(tracks.points["target"] - tracks.points["nose_root"], axis=1)
    frames = pd.DataFrame({
        "session": session.name, "participant": session.participant,
        "frame": idx.astype(np.int64), "t_s": tracks.t_s[idx], "event": event[idx],
        "distance_m": dist[idx],
        **{f"err_{k.lower()}_mm": err[k][idx] * 1000.0 for k in METHODS},
    })
    n_events = len(np.unique(event[pointing])) if pointing.any() else 0
    return SessionMeasures(session, frames, int(pointing.sum()), skipped, n_events)


def distance_bins(distance_m: np.ndarray, bin_m: float) -> np.ndarray:
    """Lower edge of each value's bin of width ``bin_m`` (0, bin_m, 2 bin_m, ...)."""
    return np.floor(np.asarray(distance_m) / bin_m + 1e-9) * bin_m


def summarize(frames: pd.DataFrame, bin_m: float = 1.0) -> pd.DataFrame:
    """Mean and std (ddof 0) of e_k in mm per method, overall and by distance bin.

    Columns: ``bin`` ("all" or "a-b m"), ``distance_lo_m``, ``distance_hi_m``, ``n``, then
    ``<k>_mean_mm`` and ``<k>_std_mm`` for k in FA, IF, EF.
    """
    rows = []

    def row(label: str, lo: float, hi: float, d: pd.DataFrame) -> dict[str, Any]:
        r: dict[str, Any] = {"bin": label, "distance_lo_m": lo, "distance_hi_m": hi, "n": len(d)}
        for k in METHODS:
            v = d[f"err_{k.lower()}_mm"].to_numpy()
            r[f"{k}_mean_mm"] = float(v.mean()) if len(v) else math.nan
            r[f"{k}_std_mm"] = float(v.std()) if len(v) else math.nan
        return r

    rows.append(row("all", float(frames["distance_m"].min()) if len(frames) else math.nan,
                    float(frames["distance_m"].max()) if len(frames) else math.nan, frames))
    if len(frames):
        lo = distance_bins(frames["distance_m"].to_numpy(), bin_m)
        for edge in sorted(np.unique(lo)):
            d = frames[np.isclose(lo, edge)]
            rows.append(row(f"{edge:g}-{edge + bin_m:g} m", float(edge), float(edge + bin_m), d))
    return pd.DataFrame(rows)


def summary_markdown(summary: pd.DataFrame) -> str:
    head = "| distance | frames | " + " | ".join(f"{k} mean ± std (mm)" for k in METHODS) + " |"
    lines = [head, "| --- | ---: | " + " | ".join("---:" for _ in METHODS) + " |"]
    for _, r in summary.iterrows():
        cells = [f"{r[f'{k}_mean_mm']:.1f} ± {r[f'{k}_std_mm']:.1f}" for k in METHODS]
        lines.append(f"| {r['bin']} | {int(r['n'])} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_figure3(summary: pd.DataFrame, path: Path, title: str = "") -> None:
    """The paper's Figure 3: mean ± std of e_k against the distance to the target, per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bins = summary[summary["bin"] != "all"]
    x = (bins["distance_lo_m"] + bins["distance_hi_m"]).to_numpy() / 2
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    width = 0.8 * (bins["distance_hi_m"] - bins["distance_lo_m"]).min() / len(METHODS) if len(bins) else 0.25
    for j, k in enumerate(METHODS):
        off = (j - 1) * width
        ax.bar(x + off, bins[f"{k}_mean_mm"], width, yerr=bins[f"{k}_std_mm"], capsize=3,
               label=f"{k}: {METHOD_NAMES[k]}")
    ax.set_xlabel("distance from the target (m)")
    ax.set_ylabel("pointing error $e_k$ (mm)")
    ax.set_xticks(x, [str(b) for b in bins["bin"]])
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    if title:
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


@dataclass
class MeasuresReport:
    sessions: list[SessionMeasures]
    frames: pd.DataFrame
    summary: pd.DataFrame
    bin_m: float

    def text(self) -> str:
        lines = []
        for s in self.sessions:
            skip = ", ".join(f"{k}: {v}" for k, v in s.skipped.items()) or "none"
            lines.append(f"{s.session.name} ({s.session.participant}): {s.pointing_frames} pointing frames in "
                         f"{s.events} events, {len(s.frames)} measured; skipped: {skip}")
        lines.append(summary_markdown(self.summary).rstrip())
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        def clean(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v

        return {
            "bin_m": self.bin_m,
            "methods": METHOD_NAMES,
            "sessions": [{"session": s.session.name, "participant": s.session.participant,
                          "recording": str(s.session.source_path), "pointing_frames": s.pointing_frames,
                          "events": s.events, "measured_frames": len(s.frames), "skipped": s.skipped,
                          "selection": ("ranges_s" if s.session.pointing.detector is None else DETECTOR)}
                         for s in self.sessions],
            "summary": [{k: clean(v) for k, v in r.items()} for r in self.summary.to_dict(orient="records")],
        }


def pointing_measures(sessions: list[str | Path], out: str | Path | None = None, *, bin_m: float = 1.0,
                      progress: Callable[[int], None] | None = None) -> MeasuresReport:
    """Analyse marker-recording sessions; with ``out``, write errors.parquet, summary.csv / .md / .json
    and figure3.png there (everything is computed before anything is written)."""
    if not sessions:
        raise MeasureError("no session given")
    if not (bin_m > 0 and math.isfinite(bin_m)):
        raise MeasureError(f"--bin-m must be > 0, got {bin_m}")
    results = []
    for s in sessions:
        ms = load_marker_session(s)
        res = measure_session(ms)
        if res.pointing_frames == 0:
            how = ("no frame lies in ranges_s" if ms.pointing.detector is None
                   else "the quasi-static detector found no pointing frame")
            raise MeasureError(how, path=ms.directory / SESSION_FILE, item="pointing")
        if len(res.frames) == 0:
            reasons = ", ".join(f"{k}: {v}" for k, v in res.skipped.items())
            raise MeasureError(f"no pointing frame has every role seen ({reasons})", path=ms.source_path)
        results.append(res)
        if progress:
            progress(1)
    frames = pd.concat([r.frames for r in results], ignore_index=True)
    summary = summarize(frames, bin_m)
    report = MeasuresReport(results, frames, summary, bin_m)
    if out is not None:
        o = Path(out)
        o.mkdir(parents=True, exist_ok=True)
        frames.to_parquet(o / "errors.parquet", index=False)
        summary.to_csv(o / "summary.csv", index=False, float_format="%.3f")
        (o / "summary.md").write_text(summary_markdown(summary), encoding="utf-8")
        (o / "summary.json").write_text(json.dumps(report.to_dict(), indent=2), encoding="utf-8")
        names = ", ".join(sorted({r.session.participant for r in results}))
        plot_figure3(summary, o / "figure3.png", title=f"{len(frames)} pointing frames; participants {names}")
    return report
