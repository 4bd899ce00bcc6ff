"""`pointdata synth --mode calibration` writes the calibration recordings of the same rig."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from pointdata.cli import app
from pointdata.synth.rig import Rig

runner = CliRunner()


def test_synth_calibration_mode_writes_the_recordings_of_the_same_rig(tmp_path):
    res = runner.invoke(app, ["synth", str(tmp_path / "cal"), "--mode", "calibration", "--seed", "3"])
    assert res.exit_code == 0, res.output
    for name in ("extrinsic.mcap", "pivot.mcap", "pointing.mcap", "truth.json"):
        assert (tmp_path / "cal" / name).is_file()
    assert any((tmp_path / "cal" / "intrinsics").iterdir())
    truth = json.loads((tmp_path / "cal" / "truth.json").read_text())
    text = json.dumps(truth)
    rig = Rig.from_seed(3)
    # the truth names the same fingertip offset as `pointdata synth --seed 3` uses
    assert any(np.allclose(v, rig.fingertip_offset_m) for v in _lists(truth)), text[:500]
    res = runner.invoke(app, ["synth", str(tmp_path / "x"), "--mode", "board"])
    assert res.exit_code == 1 and "--mode must be 'recording' or 'calibration'" in res.output


def _lists(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _lists(v)
    elif isinstance(obj, list) and len(obj) == 3 and all(isinstance(x, (int, float)) for x in obj):
        yield obj
    elif isinstance(obj, list):
        for v in obj:
            yield from _lists(v)
