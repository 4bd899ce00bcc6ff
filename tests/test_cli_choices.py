"""Options with a fixed set of values are typer choices: --help lists them, a wrong one is a usage error."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from pointdata.cli import app

runner = CliRunner()


def _values(constant) -> list[str]:
    return list(constant)


@pytest.mark.parametrize("command,option,values", [
    (["stats"], "--by", "pointdata.curation.stats:BY"),
    (["crops"], "--empty", ["skip", "full"]),
    (["masks", "export"], "--format", "pointdata.curation.masks:EXPORT_FORMATS"),
    (["masks", "import"], "--format", "pointdata.curation.masks:FORMATS"),
    (["labels", "import"], "--format", "pointdata.curation.labels:FORMATS"),
    (["calibrate", "intrinsics"], "--model", "pointdata.calibrate.intrinsics:MODELS"),
    (["synth-calibration"], "--motion", "pointdata.synth.calibration:MOTIONS"),
    (["synth-calibration"], "--image-encoding", ["png", "jpeg"]),
    (["synth"], "--mode", ["recording", "markers"]),  # calibration data: synth-calibration, the one command
    (["synth"], "--dropout-mode", "pointdata.synth.session:DROPOUT_MODES"),
    (["synth"], "--image-encoding", "pointdata.synth.session:IMAGE_ENCODINGS"),
    (["synth"], "--marker-format", "pointdata.synth.markers:MARKER_FORMATS"),
    (["synth"], "--pointing", "pointdata.synth.markers:POINTING_SELECTIONS"),
    (["ingest"], "--on-error", ["raise", "skip"]),
    (["inspect"], "--world-up", "pointdata.inspect.world:WORLD_UP"),
    (["evaluate"], "--side", "pointdata.splits:SIDES"),
    (["baseline", "skeleton"], "--side", "pointdata.splits:SIDES"),
])
def test_help_lists_the_values_the_library_takes(command, option, values):
    if isinstance(values, str):  # the library's own list: the CLI offers exactly what it accepts
        import importlib

        module, name = values.split(":")
        values = _values(getattr(importlib.import_module(module), name))
    res = runner.invoke(app, [*command, "--help"], env={"COLUMNS": "250"})
    assert res.exit_code == 0, res.output
    line = next(ln for ln in res.output.splitlines() if f" {option} " in ln)
    assert f"<{'|'.join(values)}>" in line or f"[{'|'.join(values)}]" in line, line
    res = runner.invoke(app, [*command, "x", "y", option, "no-such-value"], env={"COLUMNS": "250"})
    assert res.exit_code == 2 and "no-such-value" in res.output and "is not one of" in res.output, res.output
