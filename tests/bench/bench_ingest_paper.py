"""A paper-size ingest, end to end: many sessions, time and peak memory; then the same ingest killed
(kill -9) halfway and run again.

    nice -n 15 .venv/bin/python tests/bench/bench_ingest_paper.py --sessions 20 --seconds 60 --bases 2
    pytest -m bench tests/bench/bench_ingest_paper.py -s        (a small run: 4 sessions x 10 s)

``--bases`` synthetic sessions (640x480 JPEG in ROS 2 MCAP, 30 fps, MoCap 120 Hz) are made once;
``--sessions`` session folders are made from them (the recording hard-linked, each with its own
session name and participant), as many sessions of a study would be. Then three fresh
``pointdata ingest SESSIONS --out DS`` processes (default ``--jobs``: the core count):

1. a full ingest into a new dataset: wall time, peak memory (the largest sum of the RSS of the
   ingest process and its worker processes, polled every 0.2 s);
2. the same into another new dataset, killed with SIGKILL when half the frames are staged;
   the folder must then hold no dataset (nothing half-written: a new dataset appears in one rename);
3. the same command again: it must finish, and give the same samples as (1).

The PointingNet paper's set P has about 186,000 frames: ``--sessions 103 --seconds 60`` (185,400
frames, about 7 GB of dataset, over an hour on a shared 2-core machine) is that size, measured in
docs/scale.md. The default (36,000 frames) fits in less time; below paper size the report adds a
linear extrapolation, said so.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def _tree_rss_kib(pid: int) -> int:
    """RSS of ``pid`` and its descendants (KiB)."""
    total = 0
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
            kids = Path(f"/proc/{p}/task/{p}/children").read_text().split()
            todo += [int(k) for k in kids]
        except OSError:
            pass
    return total


def make_sessions(root: Path, n_sessions: int, seconds: float, bases: int) -> list[Path]:
    from pointdata.synth import SynthConfig, synthesize

    base_dirs = []
    for b in range(bases):
        d = root / "bases" / f"b{b}"
        synthesize(d, SynthConfig(seconds=seconds, session=f"b{b}", seed=b + 1))
        base_dirs.append(d)
    out = []
    for i in range(n_sessions):
        src = base_dirs[i % bases]
        d = root / "sessions" / f"P{i // 2 + 1:02d}-s{i % 2}"
        d.mkdir(parents=True)
        os.link(src / "recording.mcap", d / "recording.mcap")
        text = (src / "session.toml").read_text()
        text = text.replace(f'session = "{src.name}"', f'session = "{d.name}"')
        text = text.replace('participant = "P01"', f'participant = "P{i // 2 + 1:02d}"')
        (d / "session.toml").write_text(text)
        out.append(d)
    return out


def ingest_proc(sessions: list[Path], out: Path, kill_at_frames: int | None = None) -> dict:
    code = "from pointdata.cli import main; main()"
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", code, "ingest", *map(str, sessions), "--out", str(out), "-q",
                             "--allow-duplicate"],  # the sessions share a few base recordings (hard links)
                            cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    peak, killed = 0, False
    stage_glob = f".{out.name}.staging-*/images/*/*.jpg"
    while proc.poll() is None:
        peak = max(peak, _tree_rss_kib(proc.pid))
        if kill_at_frames is not None and sum(1 for _ in out.parent.glob(stage_glob)) >= kill_at_frames:
            proc.send_signal(signal.SIGKILL)
            killed = True
            break
        time.sleep(0.2 if kill_at_frames is None else 1.0)  # counting staged frames costs CPU: less often
    _, err = proc.communicate()
    wall = time.perf_counter() - t0
    if not killed and proc.returncode != 0:
        raise RuntimeError(f"ingest failed ({proc.returncode}): {err[-2000:]}")
    return {"wall_s": wall, "peak_rss_mib": peak / 1024, "killed": killed}


def _say(msg: str) -> None:
    """Each phase's figures as soon as it ends (a long run cut short still tells what it measured)."""
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def run(n_sessions: int, seconds: float, bases: int, verbose: bool = False) -> dict:
    import pandas as pd

    from pointdata.dataset import read_samples, validate

    with tempfile.TemporaryDirectory(prefix="pointdata-paper-") as tmp:
        root = Path(tmp)
        t = time.perf_counter()
        sessions = make_sessions(root, n_sessions, seconds, bases)
        synth_s = time.perf_counter() - t
        if verbose:
            _say(f"made {n_sessions} sessions from {bases} bases in {synth_s:.0f} s")
        full = ingest_proc(sessions, root / "full")
        df = read_samples(root / "full")
        frames = len(df)
        if verbose:
            _say(f"full ingest: {frames} frames in {full['wall_s']:.0f} s "
                 f"({frames / full['wall_s']:.1f} frames/s), peak RSS {full['peak_rss_mib']:.0f} MiB")
        assert validate(root / "full", check_images=False) == []
        half = ingest_proc(sessions, root / "again", kill_at_frames=frames // 2)
        left = {"dataset_exists": (root / "again" / "pointdata.json").exists(),
                "staging_left": len(list(root.glob(".again.staging-*")))}
        if verbose:
            _say(f"killed at half the frames after {half['wall_s']:.0f} s (peak RSS {half['peak_rss_mib']:.0f} "
                 f"MiB): {left}")
        rerun = ingest_proc(sessions, root / "again")
        if verbose:
            _say(f"re-run: {rerun['wall_s']:.0f} s, peak RSS {rerun['peak_rss_mib']:.0f} MiB")
        same = read_samples(root / "again").sort_values("sample_id").reset_index(drop=True)
        ref = df.sort_values("sample_id").reset_index(drop=True)
        pd.testing.assert_frame_equal(same, ref)
        assert validate(root / "again", check_images=False) == []
        staging_after = len(list(root.glob(".again.staging-*")))
        size_mb = sum(p.stat().st_size for p in (root / "full").rglob("*") if p.is_file()) / 1e6
        shutil.rmtree(root / "full", ignore_errors=True)
    return {"sessions": n_sessions, "frames": frames, "synth_s": synth_s, "full": full, "killed": half,
            "after_kill": left, "rerun": rerun, "staging_after_rerun": staging_after, "dataset_mb": size_mb,
            "cores": len(os.sched_getaffinity(0))}


def report(r: dict) -> str:
    f = r["frames"]
    per = r["full"]["wall_s"] / f
    lines = [
        f"sessions {r['sessions']}, frames {f}, cores {r['cores']}, dataset {r['dataset_mb']:.0f} MB",
        f"full ingest: {r['full']['wall_s']:.0f} s ({f / r['full']['wall_s']:.0f} frames/s), "
        f"peak RSS {r['full']['peak_rss_mib']:.0f} MiB",
        f"killed at half the frames after {r['killed']['wall_s']:.0f} s: dataset written: "
        f"{r['after_kill']['dataset_exists']}, staging folders left: {r['after_kill']['staging_left']}",
        f"re-run: {r['rerun']['wall_s']:.0f} s, peak RSS {r['rerun']['peak_rss_mib']:.0f} MiB, same samples as the "
        f"full ingest: yes, staging left after: {r['staging_after_rerun']}",
        f"extrapolated to 186,000 frames at this rate: {per * 186_000 / 60:.0f} min "
        f"(+ {per * 186_000 / 2 / 60:.0f} min lost to a kill halfway)",
    ]
    if f >= 0.95 * 186_000:  # measured at paper size: nothing to extrapolate
        lines.pop()
    return "\n".join(lines)


@pytest.mark.bench
def test_bench_ingest_paper_small():
    r = run(4, 10.0, 2)
    print("\n" + report(r))
    assert not r["after_kill"]["dataset_exists"] and r["staging_after_rerun"] == 0


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sessions", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--bases", type=int, default=2)
    ap.add_argument("--verbose", action="store_true", help="print each phase's figures as it ends")
    a = ap.parse_args()
    print(report(run(a.sessions, a.seconds, a.bases, a.verbose)), flush=True)
