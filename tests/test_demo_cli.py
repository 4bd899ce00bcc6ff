"""The demo and probe commands, end to end."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from pointdata.cli import app
from tests.factories import make_session

runner = CliRunner()


def test_demo_runs_and_reports_label_error(tmp_path):
    res = runner.invoke(app, ["demo", "--out", str(tmp_path / "demo"), "-q"])
    assert res.exit_code == 0, res.output
    assert "validate OK" in res.output and "agrees with the truth on 600/600 frames" in res.output
    for p in ("P02", "P03", "P04"):
        assert f"demo-{p}: agrees 120/120" in res.output
    assert "check: OK" in res.output and (tmp_path / "demo" / "dataset" / "splits" / "demo.parquet").is_file()
    # S and H came in through masks import / labels import, and the split shows them
    assert "960 masks from 4 truth/masks.json, 960 pointing labels" in res.output
    split = json.loads((tmp_path / "demo" / "dataset" / "splits" / "demo.json").read_text())
    assert all(split["sides"][s]["S"] > 0 and split["sides"][s]["H"] > 0 for s in ("train", "val", "test"))
    assert 0 < split["sides"]["train"]["pointing_yes"] < split["sides"]["train"]["H"]
    assert (tmp_path / "demo" / "demo.rrd").stat().st_size > 1_000_000 and "rerun " in res.output
    # a folder the demo did not make is refused, and left as it was
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "x").write_text("keep")
    res = runner.invoke(app, ["demo", "--out", str(tmp_path / "mine"), "-q"])
    assert res.exit_code == 1 and (tmp_path / "mine" / "x").read_text() == "keep"


def test_probe_json_and_table(tmp_path):
    s = make_session(tmp_path, "s", seconds=1.0)
    res = runner.invoke(app, ["probe", str(s / "recording.mcap"), "--json"])
    assert res.exit_code == 0
    info = json.loads(res.output)
    topics = {t["topic"]: t for t in info["topics"]}
    assert topics["/camera/image/compressed"]["count"] == 30
    assert topics["/mocap/finger/pose"]["rate_hz"] == 120.0
    res = runner.invoke(app, ["probe", str(s)])  # a session folder probes its recording
    assert res.exit_code == 0 and "sensor_msgs/msg/CompressedImage" in res.output and "30.00 Hz" in res.output
    res = runner.invoke(app, ["probe", str(tmp_path / "x.bagz")])
    assert res.exit_code == 1 and "no such file" in res.output
