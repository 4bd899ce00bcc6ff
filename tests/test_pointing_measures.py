"""pointing-measures: e_FA / e_IF / e_EF against the exact geometry of synthetic marker recordings,
the real marker fixtures read through it, and bad input as one-line errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.errors import PointdataError, SessionError
from pointdata.geometry import pointing_error as line_distance
from pointdata.pointing_measures import MeasureError, load_marker_session, measure_session, pointing_measures, summarize
from pointdata.synth.markers import MarkerSynthConfig, synthesize_markers


def _joined(frames: pd.DataFrame, session_dir: Path) -> pd.DataFrame:
    truth = pd.read_parquet(session_dir / "truth.parquet")
    return frames.merge(truth, on="frame", suffixes=("", "_true"))


def test_line_distance_is_the_paper_formula():
    g = np.array([[0.0, 0.0, 0.0]])
    # a line along x through (1, 1, 0) passes 1 m from the origin, whatever |v| and its sign
    for v in ([1.0, 0, 0], [-3.0, 0, 0], [0.5, 0, 0]):
        assert line_distance(g, np.array([[1.0, 1.0, 0.0]]), np.array([v]))[0] == pytest.approx(1.0)
    # a line through the target: zero; a point on the line's far side: still the perpendicular distance
    assert line_distance(g, np.array([[2.0, 0, 0]]), np.array([[1.0, 0, 0]]))[0] == pytest.approx(0.0)
    p, v = np.array([[0.0, 2.0, 0.0]]), np.array([[1.0, 1.0, 0.0]])
    assert line_distance(g, p, v)[0] == pytest.approx(np.sqrt(2.0))


@pytest.mark.parametrize("fmt", ["motive", "c3d"])
def test_errors_match_the_synthetic_geometry_exactly(tmp_path, fmt):
    s = synthesize_markers(tmp_path / fmt, MarkerSynthConfig(seconds=12, format=fmt, seed=3))
    res = measure_session(load_marker_session(s))
    truth = pd.read_parquet(s / "truth.parquet")
    j = _joined(res.frames, s)
    assert j["pointing"].all() and len(j) == len(res.frames)
    tol = 1e-3 if fmt == "motive" else 0.02  # Motive: 6 decimals of mm; C3D: float32 mm
    for k in ("fa", "if", "ef"):
        assert np.abs(j[f"err_{k}_mm"] - j[f"err_{k}_mm_true"]).max() < tol
    assert np.abs(j["distance_m"] - j["distance_m_true"]).max() < 1e-5
    # every true pointing frame is either measured or skipped for the knuckle dropout, nothing else
    dropped = int((truth["pointing"] & ~truth["all_seen"]).sum())
    assert dropped > 0 and res.skipped == {"knuckle not seen": dropped}
    assert len(res.frames) + dropped == int(truth["pointing"].sum()) == res.pointing_frames
    assert res.events == truth.loc[truth["pointing"], "event"].nunique()
    # the three methods really differ: the analysis can tell them apart
    assert j["err_fa_mm"].mean() > j["err_if_mm"].mean() > j["err_ef_mm"].mean()


def test_quasi_static_detector_finds_the_holds(tmp_path):
    s = synthesize_markers(tmp_path / "d", MarkerSynthConfig(seconds=20, format="c3d", selection="detector",
                                                             noise_mm=1.0, dropout=False, seed=5))
    res = measure_session(load_marker_session(s))
    j = _joined(res.frames, s)
    truth = pd.read_parquet(s / "truth.parquet")
    assert j["pointing"].all()  # nothing outside a hold (arm moving, arm down) is taken as pointing
    assert res.events == truth.loc[truth["pointing"], "event"].nunique()
    assert len(res.frames) >= 0.8 * truth["pointing"].sum()
    # 1 mm marker noise turns a segment of length L by ~1.4 mm / L: at 5 m that is ~11 mm for EF
    # (L = 62 cm) but ~80 mm for IF (L = 8.5 cm): the short finger segment is the noisy measure
    dev = (j["err_ef_mm"] - j["err_ef_mm_true"]).abs()
    assert dev.median() < 12 and dev.max() < 60
    assert (j["err_if_mm"] - j["err_if_mm_true"]).abs().median() > dev.median()


def test_cli_writes_table_figure_and_summary_by_distance(tmp_path):
    sessions = [synthesize_markers(tmp_path / f"P0{i}", MarkerSynthConfig(seconds=8, participant=f"P0{i}", seed=i))
                for i in (1, 2)]
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["pointing-measures", *map(str, sessions), "--out", str(out), "--bin-m", "2"])
    assert r.exit_code == 0, r.output
    assert "FA mean" in r.output and "knuckle not seen" in r.output
    frames = pd.read_parquet(out / "errors.parquet")
    assert set(frames["participant"]) == {"P01", "P02"}
    summary = pd.read_csv(out / "summary.csv")
    allrow = summary[summary["bin"] == "all"].iloc[0]
    assert allrow["n"] == len(frames)
    assert allrow["IF_mean_mm"] == pytest.approx(frames["err_if_mm"].mean(), abs=1e-3)
    assert allrow["EF_std_mm"] == pytest.approx(frames["err_ef_mm"].std(ddof=0), abs=1e-3)
    bins = summary[summary["bin"] != "all"]
    assert bins["n"].sum() == len(frames) and (bins["distance_hi_m"] - bins["distance_lo_m"] == 2).all()
    for _, b in bins.iterrows():
        sel = frames[(frames["distance_m"] >= b["distance_lo_m"]) & (frames["distance_m"] < b["distance_hi_m"])]
        assert b["n"] == len(sel) and b["FA_mean_mm"] == pytest.approx(sel["err_fa_mm"].mean(), abs=1e-3)
    js = json.loads((out / "summary.json").read_text())
    assert [s["participant"] for s in js["sessions"]] == ["P01", "P02"]
    png = (out / "figure3.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_synth_cli_markers_mode(tmp_path):
    r = CliRunner().invoke(app, ["synth", str(tmp_path / "m"), "--mode", "markers", "--seconds", "4",
                                 "--marker-format", "c3d", "--pointing", "detector"])
    assert r.exit_code == 0, r.output
    s = load_marker_session(tmp_path / "m")
    assert s.kind == "c3d" and s.pointing.detector == "quasi-static" and (tmp_path / "m" / "take.c3d").is_file()
    # ingest of a marker recording says what to run instead of only "missing [camera]"
    r = CliRunner().invoke(app, ["ingest", str(tmp_path / "m"), "--out", str(tmp_path / "ds")])
    assert r.exit_code == 1 and "marker recording" in r.output and "pointdata pointing-measures" in r.output
    assert not (tmp_path / "ds").exists()


# --------------------------------------------------------------------------------------- bad input

def _edit(session: Path, old: str, new: str) -> None:
    p = session / "session.toml"
    text = p.read_text()
    assert old in text
    p.write_text(text.replace(old, new))


def _cli_error(args: list[str]) -> str:
    r = CliRunner().invoke(app, args)
    assert r.exit_code != 0
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert lines[-1].startswith("error: ")
    return lines[-1]


def test_missing_role_and_missing_marker_are_one_line_errors(tmp_path):
    s = synthesize_markers(tmp_path / "s", MarkerSynthConfig(seconds=4))
    _edit(s, 'knuckle = "finger:knuckle"\n', "")
    msg = _cli_error(["pointing-measures", str(s), "--out", str(tmp_path / "o")])
    assert "roles.knuckle" in msg and "not mapped" in msg and "session.toml" in msg
    _edit(s, 'finger_tip = "finger:tip"', 'finger_tip = "finger:tip"\nknuckle = "finger:MCP2"')
    msg = _cli_error(["pointing-measures", str(s), "--out", str(tmp_path / "o")])
    assert "'finger:MCP2'" in msg and "roles.knuckle" in msg and "take.csv" in msg
    assert not (tmp_path / "o").exists()  # nothing half-written


def test_target_that_never_appears(tmp_path):
    s = synthesize_markers(tmp_path / "s", MarkerSynthConfig(seconds=4))
    text = (s / "take.csv").read_text()
    rows = [r for r in csv.reader(text.splitlines())]
    names = rows[3]
    hide = {i for i, n in enumerate(names) if n.startswith("target:")}
    rows = rows[:7] + [[("" if i in hide else c) for i, c in enumerate(r)] for r in rows[7:]]
    (s / "take.csv").write_text("\r\n".join(",".join(r) for r in rows) + "\r\n")
    with pytest.raises(MeasureError, match="target .* is never seen"):
        pointing_measures([s])
    msg = _cli_error(["pointing-measures", str(s), "--out", str(tmp_path / "o")])
    assert "roles.target" in msg


def test_other_bad_sessions(tmp_path):
    s = synthesize_markers(tmp_path / "s", MarkerSynthConfig(seconds=4))
    _edit(s, "ranges_s = [", "detector = \"quasi-static\"\nranges_s = [")
    with pytest.raises(SessionError, match="either ranges_s or detector"):
        load_marker_session(s)
    text = (s / "session.toml").read_text().replace('detector = "quasi-static"\n', "")
    start = text.index("ranges_s = [")
    (s / "session.toml").write_text(text[:start] + "ranges_s = [[1.0, 2.0], [100.0, 101.0]]\n")
    with pytest.raises(MeasureError, match=r"ranges_s\[1\].*holds no frame \(the recording spans 0 .. 4.69"):
        pointing_measures([s])
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "session.toml").write_text('participant = "P"\nenvironment = "e"\n')
    with pytest.raises(SessionError, match=r"not a marker recording: no \[roles\]"):
        load_marker_session(tmp_path / "plain")


# ----------------------------------------------------------------------------- real marker fixtures

def _write_session(d: Path, source: str, roles: dict[str, list[str]], ranges: str) -> Path:
    d.mkdir()
    lines = ['participant = "real"', 'environment = "fixture"', "", "[source]", source, "", "[roles]"]
    lines += [f"{r} = [" + ", ".join(json.dumps(n) for n in names) + "]" for r, names in roles.items()]
    lines += ["", "[pointing]", f"ranges_s = {ranges}"]
    (d / "session.toml").write_text("\n".join(lines) + "\n")
    return d


def _expected(points: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """e_k straight from the formula, one frame at a time (an independent loop, no shared code)."""
    out = {k: [] for k in ("FA", "IF", "EF")}
    for f in range(len(points["target"])):
        g = points["target"][f]
        for k, (a, b) in {"FA": ("elbow", "wrist"), "IF": ("knuckle", "finger_tip"),
                          "EF": ("nose_root", "finger_tip")}.items():
            p, v = points[b][f], points[b][f] - points[a][f]
            out[k].append(float(np.linalg.norm(np.cross(g - p, v)) / np.linalg.norm(v)))
    return {k: np.array(v) * 1000.0 for k, v in out.items()}


def test_real_vicon_c3d_arm_markers(fixtures_dir, tmp_path):
    """Vicon Nexus upper-limb take: the box is the target, epicondyles / styloids / hand markers the arm."""
    import ezc3d

    path = fixtures_dir / "c3d_ezc3d_testfiles" / "Vicon.c3d"
    roles = {"target": [f"boite:{n}" for n in ("gauche_ext", "gauche_int", "droite_int", "droite_ext", "avant_gauche",
                                               "avant_droit", "arriere_droit", "arriere_gauche")],
             "finger_tip": ["Daphnee:INDEX"], "knuckle": ["Daphnee:LASTC"], "wrist": ["Daphnee:STYLr", "Daphnee:STYLu"],
             "elbow": ["Daphnee:EPICl", "Daphnee:EPICm"], "nose_root": ["Daphnee:T1"]}
    s = _write_session(tmp_path / "vicon", f'kind = "c3d"\nc3d = "{path}"', roles, "[[1.0, 4.0]]")
    res = measure_session(load_marker_session(s))
    # independent reading: ezc3d's raw points, residual < 0 = not seen, mm -> m
    c = ezc3d.c3d(str(path))
    labels = list(c["parameters"]["POINT"]["LABELS"]["value"])
    raw = np.asarray(c["data"]["points"])[:3].transpose(2, 1, 0) / 1000.0
    res_ = np.asarray(c["data"]["meta_points"]["residuals"])[0].T
    raw[res_ < 0] = np.nan
    pts = {r: np.mean([raw[:, labels.index(n)] for n in names], axis=0) for r, names in roles.items()}
    frames = np.arange(100, 401)  # 1.0 .. 4.0 s at 100 Hz
    seen = np.all([np.isfinite(pts[r][frames]).all(axis=1) for r in roles], axis=0)
    assert res.pointing_frames == len(frames)
    assert list(res.frames["frame"]) == list(frames[seen]) and sum(res.skipped.values()) == (~seen).sum()
    exp = _expected({r: p[frames[seen]] for r, p in pts.items()})
    for k in ("FA", "IF", "EF"):
        np.testing.assert_allclose(res.frames[f"err_{k.lower()}_mm"], exp[k], rtol=1e-9, atol=1e-6)
    assert 0.3 < res.frames["distance_m"].median() < 2.0  # the box is within reach of a seated person


def test_real_motive_csv_markers_with_dropouts(fixtures_dir, tmp_path):
    """Motive 3 export, 360 Hz, millimetres, 18 unlabelled markers with empty cells."""
    path = fixtures_dir / "motive_csv_ha5dzs" / "test_markers_enabled.csv"
    rows = list(csv.reader(path.read_text(encoding="utf-8-sig").splitlines()))
    frame_row = next(i for i, r in enumerate(rows) if r and r[0] == "Frame")
    names_row = next(r for r in rows[:frame_row] if len(r) > 1 and r[1] == "Name")
    types_row = next(r for r in rows[:frame_row] if len(r) > 1 and r[1] == "Type")
    names = [n for i, n in enumerate(names_row) if i >= 2 and types_row[i] == "Marker"]
    names = list(dict.fromkeys(names))
    # the last markers of this take have gaps (1051, 1052: ~74% of the frames): they make the arm
    pick = dict(zip(["target", "finger_tip", "knuckle", "wrist", "elbow", "nose_root"], names[:4] + names[-3:-1]))
    s = _write_session(tmp_path / "motive", f'kind = "motive"\ncsv = "{path}"', {r: [n] for r, n in pick.items()},
                       "[[0.0, 100.0]]")
    res = measure_session(load_marker_session(s))
    # independent reading: the name row, the axis row, empty cell = not seen, mm -> m
    data = rows[frame_row + 1:]
    pts = {}
    for role, name in pick.items():
        cols = [i for i, n in enumerate(names_row) if n == name and types_row[i] == "Marker"][:3]
        pts[role] = np.array([[float(r[c]) / 1000.0 if c < len(r) and r[c] != "" else np.nan for c in cols]
                              for r in data])
    seen = np.all([np.isfinite(p).all(axis=1) for p in pts.values()], axis=0)
    assert res.pointing_frames == len(data) == 1353  # the whole take
    assert 0 < seen.sum() < len(data)  # some frames have every marker, some do not
    assert list(res.frames["frame"]) == list(np.flatnonzero(seen))
    exp = _expected({r: p[seen] for r, p in pts.items()})
    for k in ("FA", "IF", "EF"):
        np.testing.assert_allclose(res.frames[f"err_{k.lower()}_mm"], exp[k], rtol=1e-9, atol=1e-6)


def test_summarize_refuses_nothing_silently():
    frames = pd.DataFrame({"distance_m": [0.5, 1.5, 1.7], "err_fa_mm": [1.0, 2.0, 4.0], "err_if_mm": [0.0] * 3,
                           "err_ef_mm": [3.0] * 3})
    s = summarize(frames, 1.0)
    assert list(s["bin"]) == ["all", "0-1 m", "1-2 m"] and list(s["n"]) == [3, 1, 2]
    assert s.loc[2, "FA_mean_mm"] == 3.0 and s.loc[2, "FA_std_mm"] == 1.0
    assert isinstance(MeasureError("x"), PointdataError)
