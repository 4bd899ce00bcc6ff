"""One writer at a time per dataset (pointdata/dataset/lock.py): every writing command refuses while
another holds the lock, with the holder in a one-line message; readers never block; a lock left by a
killed writer is taken over."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.dataset import read_samples, validate
from pointdata.dataset.lock import DatasetLockedError, lock_path, read_holder, writer_lock
from pointdata.ingest import ingest
from tests.factories import make_session

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()

HOLD = """
import sys, time
from pathlib import Path
from pointdata.dataset.lock import writer_lock
with writer_lock(Path(sys.argv[1]), sys.argv[2]):
    print("held", flush=True)
    time.sleep(60)
"""


def _hold(root: Path, command: str = "labels set") -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(root), command], cwd=ROOT, stdout=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.stdout.readline().strip() == "held"
    return proc


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("lock")
    s = make_session(root, "s", seconds=0.5)
    shots = root / "shots"
    shots.mkdir()
    cv2.imwrite(str(shots / "a.png"), np.full((30, 40, 3), 90, np.uint8))
    ds = root / "ds"
    ingest([s], ds, progress=False)
    runner.invoke(app, ["add-images", str(shots), "--dataset", str(ds), "--participant", "P02", "--environment", "lab"])
    (root / "labels.csv").write_text("original_name,pointing\na.png,true\n")
    mask = root / "masks"
    mask.mkdir()
    cv2.imwrite(str(mask / "a.png"), np.full((30, 40), 255, np.uint8))
    return root, s, ds


def test_every_writing_command_refuses_while_another_writes_and_readers_do_not_block(dataset):
    root, s, ds = dataset
    before = read_samples(ds)
    proc = _hold(ds, "labels set")
    try:
        writers = [
            ["ingest", str(s), "--out", str(ds), "-q"],
            ["add-images", str(root / "shots"), "--dataset", str(ds), "--participant", "P02", "--environment", "lab"],
            ["masks", "import", str(ds), str(root / "masks"), "--format", "png"],
            ["labels", "import", str(ds), str(root / "labels.csv")],
            ["labels", "set", str(ds), "--all", "--pointing", "true"],
            ["labels", "unset", str(ds), "--all"],
            ["tags", "add", str(ds), "--tag", "gloves", "--all"],
            ["crops", str(ds), "--name", "arm", "--all-samples"],
            ["split", str(ds), "--name", "main", "--test-fraction", "0.5"],
        ]
        for args in writers:
            res = runner.invoke(app, args)
            assert res.exit_code == 1, (args, res.output)
            line = res.output.strip().splitlines()[-1]
            assert line.startswith("error: ") and "being written by `pointdata labels set`" in line, (args, line)
            assert f"pid {proc.pid} on {socket.gethostname()}, since 20" in line
        # readers: not blocked
        assert validate(ds) == []
        assert runner.invoke(app, ["validate", str(ds)]).exit_code == 0
        assert runner.invoke(app, ["stats", str(ds)]).exit_code == 0
        assert runner.invoke(app, ["tags", "add", str(ds), "--tag", "gloves", "--all", "--dry-run"]).exit_code == 0
    finally:
        proc.kill()
        proc.wait()
    assert read_samples(ds).equals(before)
    res = runner.invoke(app, ["tags", "add", str(ds), "--tag", "gloves", "--all"])  # the holder is gone
    assert res.exit_code == 0, res.output


def test_calibrate_update_of_a_session_toml_is_locked_too(tmp_path):
    from pointdata.calibrate.toml_update import update_session_toml

    s = make_session(tmp_path, "s", seconds=0.3)
    proc = _hold(s, "calibrate intrinsics")
    try:
        with pytest.raises(DatasetLockedError, match="calibrate intrinsics"):
            update_session_toml(s, fingertip_offset_m=[0.0, 0.0, 0.01])
    finally:
        proc.kill()
        proc.wait()
    update_session_toml(s, fingertip_offset_m=[0.0, 0.0, 0.01])


def test_a_killed_writers_lock_is_taken_over(tmp_path):
    ds = tmp_path / "ds"
    proc = _hold(ds, "ingest")
    path = lock_path(ds)
    assert read_holder(path)["pid"] == proc.pid and read_holder(path)["command"] == "ingest"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert path.exists()  # left behind by kill -9 ...
    with writer_lock(ds, "tags"):  # ... and taken over
        h = read_holder(path)
        assert h["pid"] == os.getpid() and h["took_over_from"]["pid"] == proc.pid
        with writer_lock(ds, "tags"):  # re-entrant within a process
            pass
        assert path.exists()
    assert not path.exists()  # released: removed


def test_a_lock_kept_open_by_an_orphan_of_a_dead_writer_is_taken_over(tmp_path):
    """The flock is held (a child inherited the file), but the pid recorded is dead on this host."""
    ds = tmp_path / "ds"
    path = lock_path(ds)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    code = ("import fcntl, json, os, sys, time\n"
            "fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)\n"
            "fcntl.flock(fd, fcntl.LOCK_EX)\n"
            "os.write(fd, json.dumps({'command': 'ingest', 'pid': int(sys.argv[2]), 'host': sys.argv[3]}).encode())\n"
            "print('held', flush=True); time.sleep(60)\n")
    orphan = subprocess.Popen([sys.executable, "-c", code, str(path), str(dead.pid), socket.gethostname()],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert orphan.stdout.readline().strip() == "held"
        with writer_lock(ds, "split"):
            assert read_holder(path)["pid"] == os.getpid()
    finally:
        orphan.kill()
        orphan.wait()


def test_writers_started_together_never_overlap(tmp_path):
    ds = tmp_path / "ds"
    code = ("import sys, time\nfrom pathlib import Path\nfrom pointdata.dataset.lock import writer_lock, DatasetLockedError\n"
            "time.sleep(max(0, float(sys.argv[2]) - time.time()))\n"
            "try:\n    with writer_lock(Path(sys.argv[1]), 'x'):\n        a = time.time(); time.sleep(0.8); print('won', a, time.time())\n"
            "except DatasetLockedError as e:\n    print('lost')\n")
    start = time.time() + 1.5
    procs = [subprocess.Popen([sys.executable, "-c", code, str(ds), str(start)], cwd=ROOT, stdout=subprocess.PIPE,
                              text=True, env={**os.environ, "PYTHONPATH": str(ROOT)}) for _ in range(3)]
    outs = [p.communicate(timeout=60)[0].split() for p in procs]
    held = sorted((float(o[1]), float(o[2])) for o in outs if o[0] == "won")
    assert held and all(a[1] <= b[0] for a, b in zip(held, held[1:]))  # one at a time
    assert not lock_path(ds).exists()


def test_the_lock_is_one_file_whatever_path_names_the_dataset(tmp_path):
    (tmp_path / "real").mkdir()
    os.symlink(tmp_path / "real", tmp_path / "link")
    assert lock_path(tmp_path / "link") == lock_path(tmp_path / "real") == tmp_path / ".real.lock"
