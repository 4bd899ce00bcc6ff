"""One exit-code rule for every import command (docs/exit-codes.md): items not imported are listed and
the command exits 0 with a warning on stderr; --strict writes nothing and exits 3; errors exit 1."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.dataset import read_samples, validate
from tests.factories import make_session

runner = CliRunner()


def _corrupt_one_frame(session: Path, index: int) -> None:
    """Rewrite the session's MCAP with image ``index``'s JPEG start marker zeroed (undecodable)."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    src = session / "recording.mcap"
    dst = session / "bad.mcap"
    with open(src, "rb") as f, open(dst, "wb") as g:
        r = make_reader(f)
        w = Writer(g)
        w.start()
        schemas, channels, n = {}, {}, 0
        for schema, channel, message in r.iter_messages():
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding, schemas[schema.id])
            data = message.data
            if "image" in channel.topic:
                if n == index:
                    k = bytes(data).index(b"\xff\xd8")
                    data = data[:k] + b"\x00\x00" + data[k + 2:]
                n += 1
            w.add_message(channels[channel.id], message.log_time, data, message.publish_time)
        w.finish()
    dst.replace(src)


@pytest.fixture()
def ds(tmp_path):
    shots = tmp_path / "shots"
    shots.mkdir()
    for n in ("a.png", "b.png"):
        cv2.imwrite(str(shots / n), np.full((30, 40, 3), 100, np.uint8))
    ds = tmp_path / "ds"
    res = runner.invoke(app, ["add-images", str(shots), "--dataset", str(ds), "--participant", "P01", "--environment", "lab"])
    assert res.exit_code == 0, res.output
    return tmp_path, ds


def _cases(tmp_path: Path, ds: Path) -> dict[str, list[str]]:
    shots = tmp_path / "shots"
    (shots / "broken.png").write_bytes(b"not an image")
    (tmp_path / "labels.csv").write_text("original_name,pointing\na.png,true\nmissing.png,false\n")
    masks = tmp_path / "masks"
    masks.mkdir(exist_ok=True)
    cv2.imwrite(str(masks / "a.png"), np.full((30, 40), 255, np.uint8))
    cv2.imwrite(str(masks / "nomatch.png"), np.full((30, 40), 255, np.uint8))
    s = make_session(tmp_path / "rec", "take", seconds=0.5)
    _corrupt_one_frame(s, 3)
    return {
        "add-images": ["add-images", str(shots), "--dataset", str(ds), "--participant", "P01", "--environment", "lab"],
        "labels import": ["labels", "import", str(ds), str(tmp_path / "labels.csv")],
        "masks import": ["masks", "import", str(ds), str(masks), "--format", "png"],
        "ingest": ["ingest", str(s), "--out", str(ds), "-q", "--on-error", "skip"],
    }


def test_items_reported_exit_0_with_a_warning_and_strict_writes_nothing_exit_3(ds):
    tmp_path, ds = ds
    cases = _cases(tmp_path, ds)
    for name, args in cases.items():
        if name != "ingest":  # ingest's strict form is its default, --on-error raise: an error, exit 1
            before = read_samples(ds)
            res = runner.invoke(app, [*args, "--strict"])
            assert res.exit_code == 3, (name, res.output)
            assert res.stderr.startswith("error: ") and "strict; nothing written" in res.stderr, (name, res.stderr)
            assert read_samples(ds).equals(before), name
        res = runner.invoke(app, args)
        assert res.exit_code == 0, (name, res.output)
        warn = [x for x in res.stderr.splitlines() if x.startswith("warning: ")]
        assert len(warn) == 1 and warn[0].startswith("warning: 1 ") and "not imported" in warn[0], (name, res.stderr)
        assert "--strict" in warn[0]
    default = runner.invoke(app, [*cases["ingest"][:-2]])  # on-error raise
    assert default.exit_code == 1 and default.stderr.startswith("error: ")
    df = read_samples(ds)
    assert (df["session"] == "take").sum() == 14  # 15 frames, one undecodable: skipped and listed
    info = json.loads((ds / "pointdata.json").read_text())
    assert [f["frame_index"] for f in info["sessions"]["take"]["skipped_frames"]] == [3]
    assert validate(ds) == []
