"""A recording format is one module that registers itself: here a toy format defined in this test alone
(poses and JPEG frames in one .npz) is loaded from session.toml, written back, probed and ingested,
and gives the same labels as the MCAP session it was copied from."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pytest

from pointdata.errors import SessionError, SourceError
from pointdata.session import Table, load_session, session_toml, source_items
from pointdata.sources import Frame, PoseTrack, ProbeReport, TopicInfo, open_recording, probe
from pointdata.sources.registry import SourceFormat, formats, register, session_kinds, unregister
from tests.source_factories import base_session, compare_to_truth


@dataclass(frozen=True)
class NpzSourceConfig:
    npz: str
    scale: float = 1.0  # an optional key: left out of session.toml at its default
    kind: str = "npz"

    @property
    def path(self) -> str:
        return self.npz

    @property
    def image_topic(self) -> str:
        return "jpeg"

    def toml_items(self) -> dict[str, Any]:
        return source_items(self, ("npz", "scale"), {"scale": 1.0})


def _load(src: Table) -> NpzSourceConfig:
    scale = src.get("scale", float, required=False, default=1.0)
    if not scale > 0:
        raise SessionError("must be > 0", path=src.path, item=src.key("scale"))
    return NpzSourceConfig(npz=src.get("npz", str), scale=scale)


class NpzRecording:
    def __init__(self, path: Path, config: NpzSourceConfig, *, directory: Path | None = None):
        self.path, self.config = Path(path), config
        self.data = dict(np.load(self.path, allow_pickle=False))

    def pose_track(self, body: str) -> PoseTrack:
        d = self.data
        return PoseTrack(body, d["t_ns"], d[f"{body}_p"] * self.config.scale, d[f"{body}_q"])

    def frame_count(self) -> int | None:
        return len(self.data["stamps"])

    def frames(self) -> Iterator[Frame]:
        d = self.data
        for i, (t, n) in enumerate(zip(d["stamps"], d["sizes"])):
            start = int(d["sizes"][:i].sum())
            yield Frame(i, int(t), "compressed", d["jpegs"][start:start + int(n)].tobytes(), fmt="jpeg",
                        origin=str(self.path))

    def close(self) -> None:
        pass

    def __enter__(self) -> NpzRecording:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _probe(path: Path) -> ProbeReport:
    d = np.load(path)
    n = len(d["stamps"])
    return ProbeReport(str(path), "npz (toy)", path.stat().st_size, int(d["stamps"][0]), int(d["stamps"][-1]), n,
                       (TopicInfo("jpeg", "frames", "jpeg", n, int(d["stamps"][0]), int(d["stamps"][-1])),))


@pytest.fixture
def npz_kind():
    assert "npz" not in session_kinds()
    register(SourceFormat("npz", config=NpzSourceConfig, load_config=_load, open=NpzRecording, probe=_probe,
                          suffixes=(".npz",)))
    yield
    unregister("npz")
    assert "npz" not in session_kinds()


def test_a_kind_registered_in_a_test_loads_writes_probes_and_ingests(npz_kind, tmp_path):
    from pointdata.ingest import ingest

    base = base_session(tmp_path, seconds=0.4)
    out = tmp_path / "toy"
    out.mkdir()
    np.savez(out / "take.npz", t_ns=base.mocap_ns, camera_p=base.camera_p / 1000, camera_q=base.camera_q,
             finger_p=base.finger_p / 1000, finger_q=base.finger_q, stamps=base.stamps_ns,
             sizes=np.array([len(j) for j in base.jpegs]), jpegs=np.frombuffer(b"".join(base.jpegs), np.uint8))
    text = session_toml(replace(base.session, name="toy", directory=out, source=NpzSourceConfig("take.npz", 1000.0)))
    assert '[source]\nkind = "npz"\nnpz = "take.npz"\nscale = 1000.0\n' in text
    (out / "session.toml").write_text(text, encoding="utf-8")

    s = load_session(out)
    assert s.source == NpzSourceConfig("take.npz", 1000.0) and s.source_path == out / "take.npz"
    assert session_toml(s) == text  # written back as it was read
    assert probe(out).format == "npz (toy)" and probe(out / "take.npz").message_count == len(base.stamps_ns)
    with open_recording(s) as rec:
        assert isinstance(rec, NpzRecording) and rec.frame_count() == len(base.jpegs)
    ingest([out], tmp_path / "ds", progress=False)
    r = compare_to_truth(tmp_path / "ds", base, "toy")
    assert r["agree"] == 1.0 and r["both_ok"] == r["truth_ok"] > 0 and r["pos_mm"] < 1e-3

    # the kind's own loader checks its keys, and the table still refuses unknown ones
    (out / "session.toml").write_text(text.replace("scale = 1000.0", "scale = -1.0"), encoding="utf-8")
    with pytest.raises(SessionError, match=r"source\.scale.*must be > 0"):
        load_session(out)
    (out / "session.toml").write_text(text.replace("scale = 1000.0", "scael = 2.0"), encoding="utf-8")
    with pytest.raises(SessionError, match=r"source\.scael.*did you mean 'scale'"):
        load_session(out)


def test_unknown_kind_and_suffix_name_what_is_registered(tmp_path):
    kinds = session_kinds()
    assert {"mcap", "rosbag1", "motive", "c3d"} <= set(kinds) and "video" not in kinds  # video: probed only
    assert {f.kind for f in formats()} >= {"video"}
    (tmp_path / "x.zarr").write_bytes(b"")
    with pytest.raises(SourceError, match=r"unknown recording format '\.zarr' \(supported: .*\.mcap.*\.bag.*\.mp4"):
        probe(tmp_path / "x.zarr")
    with pytest.raises(ValueError, match="together"):
        register(SourceFormat("half", config=NpzSourceConfig, load_config=_load))
