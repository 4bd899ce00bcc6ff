"""The runnable examples run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_quickstart_example(tmp_path):
    p = subprocess.run([sys.executable, str(ROOT / "examples" / "quickstart.py"), str(tmp_path / "out")],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "P01-take1: position max" in p.stdout and "dataset" in p.stdout


def test_cli_workflow_example(tmp_path):
    import os

    env = {**os.environ, "POINTDATA": str(Path(sys.executable).with_name("pointdata"))}
    p = subprocess.run(["bash", str(ROOT / "examples" / "workflow.sh"), str(tmp_path / "wf")], capture_output=True,
                       text=True, timeout=600, env=env)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    assert "ds: OK" in p.stdout and "split main: OK" in p.stdout and "workflow done" in p.stdout
    assert (tmp_path / "wf" / "P01.rrd").stat().st_size > 100_000 and (tmp_path / "wf" / "stats.png").is_file()
