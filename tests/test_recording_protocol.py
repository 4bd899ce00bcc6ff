"""Every recording format is a context manager: ``with open_recording(s) as rec:`` releases its files."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from pointdata.session import load_session
from pointdata.sources import Recording, open_recording
from tests.source_factories import base_session, write_c3d, write_motive, write_rosbag1


def _open_files_under(folder: Path) -> list[str]:
    """Files under ``folder`` this process holds open (Linux /proc)."""
    out = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith(str(folder.resolve())):
            out.append(target)
    return out


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("protocol")
    base = base_session(root, seconds=0.4)
    return {"mcap": base.dir, "motive": write_motive(root / "motive", base), "c3d": write_c3d(root / "c3d", base),
            "rosbag1": write_rosbag1(root / "bag", base)}


def test_the_protocol_declares_close_and_the_context_manager():
    for name in ("close", "__enter__", "__exit__", "pose_track", "frames", "frame_count"):
        assert callable(getattr(Recording, name, None)), name


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs Linux /proc")
@pytest.mark.parametrize("kind", ["mcap", "motive", "c3d", "rosbag1"])
def test_with_open_recording_closes_its_files(folders, kind):
    folder = folders[kind]
    session = load_session(folder)
    assert session.source.kind == kind
    with open_recording(session) as rec:
        assert rec.pose_track("finger").valid.any()
        assert next(iter(rec.frames())).decode().ndim == 3
        if kind in ("mcap", "rosbag1"):  # held open while reading (the check below can see an open file)
            assert _open_files_under(folder)
    assert _open_files_under(folder) == []
    rec.close()  # closing again is harmless
    # and an exception inside the block still closes it
    with pytest.raises(RuntimeError), open_recording(session) as rec:
        rec.pose_track("camera")
        raise RuntimeError("stop")
    assert _open_files_under(folder) == []
