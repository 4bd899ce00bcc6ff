"""Faults: a real ingest process killed mid-way leaves the dataset intact; rerunning finishes the work."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from pointdata.dataset import validate
from pointdata.dataset.reader import read_samples
from pointdata.ingest import ingest
from tests.factories import make_session

ROOT = Path(__file__).resolve().parents[1]


def _start_ingest(sessions: list[Path], out: Path) -> subprocess.Popen:
    code = "from pointdata.cli import main; main()"
    args = [sys.executable, "-c", code, "ingest", *map(str, sessions), "--out", str(out), "--jobs", "1", "-q"]
    return subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})


def _wait_for_staged_images(parent: Path, pattern: str, n: int, proc: subprocess.Popen, timeout: float = 60) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            pytest.fail(f"ingest finished before it could be interrupted: {proc.communicate()}")
        if sum(1 for _ in parent.glob(pattern)) >= n:
            return
        time.sleep(0.01)
    pytest.fail("ingest did not start writing images")


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    root = tmp_path_factory.mktemp("faults")
    a = make_session(root, "a", seconds=1.0, seed=1)
    b = make_session(root, "b", seconds=6.0, seed=2)  # long enough to be caught mid-way
    return root, a, b


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT])
def test_killed_ingest_leaves_the_dataset_intact_and_a_rerun_finishes(tmp_path, sessions, sig):
    _, a, b = sessions
    ds = tmp_path / "ds"
    ingest([a], ds, progress=False, jobs=1)
    before = read_samples(ds)
    info_before = json.loads((ds / "pointdata.json").read_text())

    proc = _start_ingest([a, b], ds)
    _wait_for_staged_images(ds, ".staging-*/images/b/*.jpg", 10, proc)  # early: b has 170 frames to go
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    if sig == signal.SIGINT:
        assert proc.returncode == 130 and "interrupted" in err
        assert not list(ds.glob(".staging-*"))  # cleaned up on Ctrl-C
    else:
        assert proc.returncode == -signal.SIGKILL
        assert len(list(ds.glob(".staging-*"))) == 1  # the killed writer's leftovers...

    after = read_samples(ds)  # intact: same rows, same metadata, still valid
    pd.testing.assert_frame_equal(before, after)
    assert json.loads((ds / "pointdata.json").read_text()) == info_before
    assert validate(ds) == []
    assert not (ds / "images" / "b").exists()

    proc = _start_ingest([a, b], ds)  # the same command again finishes the work
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert not list(ds.glob(".staging-*"))  # ...are removed by the next writer (their owner is gone)
    final = read_samples(ds)
    assert final["sample_id"].is_unique
    assert sorted(final["session"].unique()) == ["a", "b"]
    assert (final["session"] == "a").sum() == len(before)
    assert validate(ds) == []


def test_interrupted_new_dataset_leaves_nothing(tmp_path, sessions):
    _, a, b = sessions
    ds = tmp_path / "new"
    proc = _start_ingest([b], ds)
    _wait_for_staged_images(tmp_path, ".new.staging-*/images/b/*.jpg", 20, proc)
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert not ds.exists() and not list(tmp_path.glob(".new.staging-*"))


def test_parallel_jobs_give_the_same_dataset(tmp_path, sessions):
    root, a, b = sessions
    c = make_session(root, "c", seconds=1.0, seed=3) if not (root / "c").exists() else root / "c"
    ingest([a, c], tmp_path / "one", progress=False, jobs=1)
    rep = ingest([a, c], tmp_path / "two", progress=False, jobs=2)
    one = read_samples(tmp_path / "one").sort_values("sample_id").reset_index(drop=True)
    two = read_samples(tmp_path / "two").sort_values("sample_id").reset_index(drop=True)
    pd.testing.assert_frame_equal(one, two)
    assert [s.session for s in rep.sessions] == ["a", "c"]
    assert validate(tmp_path / "two") == []


def test_truncated_mcap_is_read_up_to_the_damage_with_on_error_skip(tmp_path):
    from typer.testing import CliRunner

    from pointdata.cli import app

    s = make_session(tmp_path, "cut", seconds=2.0, seed=6)
    mcap = s / "recording.mcap"
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * 0.6)])
    ds = tmp_path / "ds"
    res = CliRunner().invoke(app, ["ingest", str(s), "--out", str(ds), "-q", "--jobs", "1"])
    assert res.exit_code == 1 and "truncated or corrupt MCAP" in res.output  # the default stays an error
    res = CliRunner().invoke(app, ["ingest", str(s), "--out", str(ds), "-q", "--jobs", "1", "--on-error", "skip"])
    assert res.exit_code == 0, res.output
    # the library's warning, printed by the CLI as one line (not Python's "file:line: UserWarning: ...")
    assert "warning: " in res.output and "damaged MCAP read up to byte" in res.output and "UserWarning" not in res.output
    assert "WARNING damaged recording read up to byte" in res.output
    df = read_samples(ds)
    truth = pd.read_parquet(s / "truth.parquet")
    assert 0 < len(df) < len(truth)
    assert (df["frame_index"].to_numpy() == range(len(df))).all()  # the frames before the damage, in order
    info = json.loads((ds / "pointdata.json").read_text())["sessions"]["cut"]
    dmg = info["damaged_recording"]
    assert 0 < dmg["stopped_at_byte"] <= int(len(data) * 0.6) and dmg["messages"] > 0
    assert info["source_path"] == str(mcap)
    assert validate(ds) == []
    mcap.write_bytes(b"\x89MCAP0\r\n" + b"garbage" * 50)  # corrupt from the start: still a clear error
    res = CliRunner().invoke(app, ["ingest", str(s), "--out", str(tmp_path / "ds2"), "-q", "--on-error", "skip"])
    assert res.exit_code == 1 and "truncated or corrupt MCAP" in res.output
